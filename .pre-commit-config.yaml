# The same checks as tools/test runs before pytest, with the tools pinned in
# pyproject.toml's test extras (tools/bootstrap.sh installs them into .venv).
#   .venv/bin/pip install pre-commit && .venv/bin/pre-commit install
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy (contour_fenicsx, forms, meshes)
        entry: .venv/bin/mypy --config-file pyproject.toml
        language: system
        pass_filenames: false
        types: [python]
