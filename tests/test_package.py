"""Package layout, import order, command-line conventions and atomic output."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from contour_fenicsx.cli import SUBCOMMANDS
from contour_fenicsx.io import ResultDir, to_jsonable

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("contour-fenicsx")


def _run(*args, **kw):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=300, **kw)


def test_forms_and_meshes_are_installed_subpackages_and_import_order_is_safe():
    # dolfinx from this wheel cannot be imported before dolfinx_solver; importing
    # any part of the package first must make it importable.
    code = (
        "import contour_fenicsx.forms as f, contour_fenicsx.meshes as m, sys\n"
        "import dolfinx, dolfinx.fem.petsc, petsc4py\n"
        "assert 'dolfinx_solver' in sys.modules\n"
        "print(f.__file__); print(m.__file__)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert r.returncode == 0, r.stderr
    forms_file, meshes_file = r.stdout.split()
    assert Path(forms_file).parent == ROOT / "forms"
    assert Path(meshes_file).parent == ROOT / "meshes"


def test_cli_help_lists_every_subcommand_and_version():
    # build_parser skips a subcommand whose module is missing: a renamed module must not vanish silently
    r = _run("--help")
    assert r.returncode == 0
    for sub in SUBCOMMANDS:
        assert sub in r.stdout, sub
    r = _run("--version")
    assert r.returncode == 0 and "contour-fenicsx" in r.stdout


def test_tools_contour_runs_the_command_line_on_n_ranks_and_refuses_a_bad_count():
    tool = ROOT / "tools" / "contour"
    r = subprocess.run([str(tool), "-n", "2", "--version"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert [ln for ln in r.stdout.splitlines() if ln.startswith("contour-fenicsx")] == [r.stdout.splitlines()[0]] * 2
    r = subprocess.run([str(tool), "-n", "0", "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "positive number of MPI ranks" in r.stderr and r.stdout == ""


def test_cli_usage_error_is_one_line():
    r = _run("deploy", "--preset", "enormous", "--out", "x")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--preset" in lines[0] and "invalid choice" in lines[0]
    assert r.stdout == ""


def test_stdout_redirect_keeps_stdout_for_json_only(capfd):
    from contour_fenicsx.cli import _stdout_to_stderr

    with _stdout_to_stderr() as real:
        os.write(1, b"noise from C code\n")
        print("noise from python")
        real.write('{"a": 1}\n')
    out, err = capfd.readouterr()
    assert json.loads(out) == {"a": 1}
    assert "noise from C code" in err and "noise from python" in err


def test_result_dir_is_atomic(tmp_path):
    final = tmp_path / "res"
    with pytest.raises(RuntimeError):
        with ResultDir(final) as out:
            out.write_json("metrics.json", {"x": 1})
            raise RuntimeError("boom")
    assert final.exists() and list(final.iterdir()) == []
    out = ResultDir(final)
    out.write_json("metrics.json", {"x": 2.0})
    (out.file("sub") / "a.txt").parent.mkdir(exist_ok=True)
    (out.file("sub") / "a.txt").write_text("a")
    assert not (final / "metrics.json").exists()  # not visible before commit
    out.commit(summary={"x": 2})
    assert json.loads((final / "metrics.json").read_text()) == {"x": 2.0}
    assert (final / "sub" / "a.txt").read_text() == "a"
    manifest = json.loads((final / "manifest.json").read_text())
    assert manifest["files"] == ["metrics.json", "sub"] and manifest["summary"] == {"x": 2}
    assert not [p for p in final.iterdir() if p.name.startswith(".staging")]


def test_to_jsonable_handles_numpy_and_nonfinite():
    import numpy as np

    v = to_jsonable({"a": np.float64(1.5), "b": np.arange(3), "c": float("nan"), "d": np.bool_(True)})
    assert v == {"a": 1.5, "b": [0, 1, 2], "c": None, "d": True}
    json.dumps(v)


@pytest.mark.mpi
def test_result_dir_collective(comm, shared_tmp):
    out = ResultDir(shared_tmp / "r", comm=comm)
    p = out.file("data.txt")
    assert p.parent == out.staging
    if comm.rank == 0:
        p.write_text("ok")
    out.commit()
    assert (shared_tmp / "r" / "data.txt").read_text() == "ok"
