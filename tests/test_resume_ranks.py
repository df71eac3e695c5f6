"""A deployment stopped on one number of ranks resumes on another (issue 29).

The reduced deployment of ``test_deploy_run.py`` (2 x 4 wires, up to the approach). Child processes run the
command under ``mpiexec -n 2`` (and ``-n 1``) from a serial test; the resumed run must end within the
documented one-rank/two-rank tolerance (``test_deploy_run.PARALLEL_TOLERANCE``) of the uninterrupted
one-rank run. Fast: a stop inside the crimp on two ranks resumed on one, a stop at a stage boundary on one
rank resumed on two. Slow: stops inside the settling and the approach (partial checkpoints), both ways.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mpi4py import MPI
from test_deploy_run import ARGS, PARALLEL_TOLERANCE, _anatomy, _deploy, _serial_environment

MPIEXEC = Path(sys.executable).parent / "mpiexec"
CHILD = "import sys; from contour_fenicsx.cli import main; sys.exit(main(sys.argv[1:]))"
#: What the runs are compared on (PARALLEL_TOLERANCE's keys) and the stages they have to agree on.
KEYS = tuple(PARALLEL_TOLERANCE)
STAGES = ("crimp", "settle", "approach")

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="starts its own MPI runs in child processes")


def run_child(ranks: int, out: Path, anatomy: Path, *extra: str, timeout: float = 900) -> int:
    """The deploy command under ``mpiexec -n ranks`` in a child process; its exit status."""
    cmd = [str(MPIEXEC), "-n", str(ranks), sys.executable, "-c", CHILD, "deploy", "--anatomy", str(anatomy), *ARGS,
           "--out", str(out), *extra]
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=timeout,
                          env=_serial_environment())
    assert proc.returncode in (0, 75), proc.stderr[-4000:]
    return proc.returncode


def agree(m: dict, ref: dict) -> None:
    """``m`` ends within the one-rank/two-rank tolerance of ``ref`` and resumed (stage by stage)."""
    assert m["resumed"] is True
    for key, tol in PARALLEL_TOLERANCE.items():
        assert m[key] == pytest.approx(ref[key], abs=tol), key
    for s in STAGES:
        assert m["stages"][s]["t_end"] == pytest.approx(ref["stages"][s]["t_end"], rel=1e-12), s


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """(root, anatomy, metrics) of the uninterrupted one-rank run up to the approach."""
    root = tmp_path_factory.mktemp("ranks")
    anatomy = _anatomy(MPI.COMM_SELF, root / "anatomy")
    return root, anatomy, _deploy(root / "ref", anatomy, "--stop-after", "approach")


@pytest.mark.timeout(1800)
def test_a_stop_inside_the_crimp_on_two_ranks_resumes_on_one(reference):
    root, anatomy, ref = reference
    run = root / "two-then-one"
    assert run_child(2, run, anatomy, "--stop-after", "approach", "--max-wall-time", "0") == 75
    ck = run / "checkpoints"
    part = json.loads((ck / "crimp.partial.json").read_text())
    assert part["ranks"] == 2 and (ck / "crimp.partial.state.npz").is_file()
    agree(_deploy(run, anatomy, "--stop-after", "approach", "--resume"), ref)


@pytest.mark.timeout(1800)
def test_a_stop_at_a_stage_boundary_on_one_rank_resumes_on_two(reference):
    root, anatomy, ref = reference
    run = root / "one-then-two"
    assert _deploy(run, anatomy, "--stop-after", "settle")["stopped_after"] == "settle"
    assert json.loads((run / "checkpoints" / "settle.json").read_text())["ranks"] == 1
    assert run_child(2, run, anatomy, "--stop-after", "approach", "--resume") == 0
    agree(json.loads((run / "metrics.json").read_text()), ref)


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("first, then, stage", [(1, 2, "settle"), (2, 1, "approach"), (1, 2, "approach"),
                                                (2, 1, "settle")])
def test_a_stop_inside_a_stage_resumes_on_the_other_rank_count(reference, first, then, stage):
    """Stopped after every step (``--max-wall-time 0``) until a partial checkpoint of ``stage`` is there."""
    root, anatomy, ref = reference
    run = root / f"{first}-{then}-{stage}"
    ck = run / "checkpoints"
    before = STAGES[STAGES.index(stage) - 1]
    run_child(first, run, anatomy, "--stop-after", before)
    assert run_child(first, run, anatomy, "--stop-after", "approach", "--max-wall-time", "0", "--resume") == 75
    part = json.loads((ck / f"{stage}.partial.json").read_text())
    assert part["ranks"] == first and part["record"]["steps"] >= 1
    assert run_child(then, run, anatomy, "--stop-after", "approach", "--resume") == 0
    agree(json.loads((run / "metrics.json").read_text()), ref)
