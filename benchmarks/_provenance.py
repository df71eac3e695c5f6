"""Provenance shared by the benchmark scripts: the commit they ran on."""

from __future__ import annotations

import subprocess
from pathlib import Path


def git_commit(*, short: bool = False) -> str | None:
    """``git rev-parse [--short] HEAD`` of this checkout, or ``None`` outside git.

    Long scripts call it when they start: the commit is that of the code they loaded, and HEAD may move
    while they run.
    """
    cmd = ["git", "rev-parse", *(["--short"] if short else []), "HEAD"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parent, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None
