"""A deployment killed with SIGKILL at any point resumes and ends as the uninterrupted run did (issue 29).

The reduced deployment of ``test_deploy_run.py`` up to the approach, one rank, a partial checkpoint after
every step (``--checkpoint-every 0``). Each sitting is a child process killed at a kill point: inside a
step, inside a checkpoint write (the test hook ``CONTOUR_FENICSX_TEST_CHECKPOINT_WRITE_DELAY_S`` holds the
writer between its temporary file and the rename), or just after a stage's checkpoint. After every kill,
each checkpoint whose metadata is there is complete and verifies (a temporary file may remain; it is never
read), and ``--resume`` goes on. The last sitting finishes, and the run ends where the uninterrupted one
did, to the digit (a one-rank resume repeats the same steps). Fast: two kill points. Slow: seven.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mpi4py import MPI
from test_deploy_run import ARGS, _anatomy, _deploy, _serial_environment

from contour_fenicsx.io.checkpoint import WRITE_DELAY_ENV, read_npz

CHILD = "import sys; from contour_fenicsx.cli import main; sys.exit(main(sys.argv[1:]))"
STAGES = ("crimp", "settle", "approach")

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="kills its own child processes")


def _start(out: Path, anatomy: Path, *, resume: bool, write_delay_s: float = 0.0) -> subprocess.Popen:
    env = _serial_environment()
    if write_delay_s > 0:
        env[WRITE_DELAY_ENV] = str(write_delay_s)
    cmd = [sys.executable, "-c", CHILD, "deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(out),
           "--stop-after", "approach", "--checkpoint-every", "0", *(["--resume"] if resume else [])]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)


def _newer(pattern: str, ck: Path, since: float) -> bool:
    return any(p.stat().st_mtime >= since for p in ck.glob(pattern))


def _kill_at(proc: subprocess.Popen, ck: Path, point: tuple[str, str], since: float) -> None:
    """SIGKILL ``proc`` at ``point``: (``"write"`` | ``"step"`` | ``"after"``, stage)."""
    kind, stage = point
    pattern = {"write": ".*.npz.*.tmp", "step": f"{stage}.partial.json", "after": f"{stage}.json"}[kind]
    t0 = time.monotonic()
    while not (ck.is_dir() and _newer(pattern, ck, since)):
        assert proc.poll() is None, f"the run ended before the kill point {point}"
        assert time.monotonic() - t0 < 900, f"kill point {point} not reached"
        time.sleep(0.01)
    if kind == "step":
        time.sleep(0.2)  # into the next step
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)


def _check_complete(ck: Path) -> None:
    """Every checkpoint with its metadata has its whole state; no temporary file is taken for one."""
    for meta_file in ck.glob("*.json"):
        meta = json.loads(meta_file.read_text())
        if "state_file" in meta:
            smeta, _ = read_npz(ck / meta["state_file"])
            assert smeta["sha256"] == meta["state_sha256"], meta_file
    if (ck / "crimped_state.npz").is_file():
        read_npz(ck / "crimped_state.npz")


def _killed_run(reference, name: str, points: list[tuple[str, str]]) -> dict:
    root, anatomy, _ = reference
    out = root / name
    ck = out / "checkpoints"
    for i, point in enumerate(points):
        since = time.time() - 0.01
        proc = _start(out, anatomy, resume=i > 0, write_delay_s=3.0 if point[0] == "write" else 0.0)
        _kill_at(proc, ck, point, since)
        assert proc.returncode == -signal.SIGKILL
        _check_complete(ck)
    return _deploy(out, anatomy, "--stop-after", "approach", "--checkpoint-every", "0", "--resume")


def _same(m: dict, ref: dict) -> None:
    for key in ("u_tip_final_mm", "max_penetration_mm", "hub_height_above_neck_mm", "kinetic_energy_final"):
        assert m[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-15), key
    for s in STAGES:
        for key in ("steps", "cuts", "newton_iterations", "t_end"):
            assert m["stages"][s][key] == ref["stages"][s][key], (s, key)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """(root, anatomy, metrics) of the uninterrupted run."""
    root = tmp_path_factory.mktemp("kill")
    anatomy = _anatomy(MPI.COMM_SELF, root / "anatomy")
    return root, anatomy, _deploy(root / "ref", anatomy, "--stop-after", "approach", "--checkpoint-every", "0")


@pytest.mark.timeout(1800)
def test_killed_inside_a_checkpoint_write_and_inside_a_step_the_run_resumes_to_the_same_state(reference):
    m = _killed_run(reference, "fast", [("write", "crimp"), ("step", "settle")])
    assert not list((reference[0] / "fast" / "checkpoints").glob("*.partial.*"))
    _same(m, reference[2])


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_killed_at_seven_points_the_run_resumes_to_the_same_state(reference):
    points = [("step", "crimp"), ("after", "crimp"), ("write", "settle"), ("step", "settle"), ("after", "settle"),
              ("write", "approach"), ("step", "approach")]
    m = _killed_run(reference, "slow", points)
    _same(m, reference[2])
    assert os.path.isdir(reference[0] / "slow" / "checkpoints")
