"""Pieces shared by the study scripts (``study_friction.py``, ``study_release_height.py``): each study runs
``contour-fenicsx deploy`` in-process once per case and reads back the run folders."""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import json
from pathlib import Path

from mpi4py import MPI

from contour_fenicsx.cli import main as cli


def run_metrics(folder: Path) -> dict | None:
    """The run's ``metrics.json``, or ``None`` when it has not written one."""
    f = folder / "metrics.json"
    return json.loads(f.read_text()) if f.is_file() else None


def deploy(cmd: list[str], comm) -> int:
    """``contour-fenicsx <cmd>`` in this process (collective); the largest exit status over the ranks."""
    code = cli(cmd)
    return int(comm.allreduce(code, op=MPI.MAX))


def log_tail(folder: Path, n: int = 5) -> list[str]:
    """The last ``n`` lines of the run's ``deploy.log`` (empty when there is none)."""
    f = folder / "deploy.log"
    return f.read_text().splitlines()[-n:] if f.is_file() else []
