"""The staged deployment (issue 7) of a reduced braid into a sphere-on-tube aneurysm, through the CLI.

2 x 4 wires into a sphere of radius 3 mm on a tube of radius 1.5 mm (a terminal aneurysm: the catheter
runs along the tube), release height 1 mm, pole release with friction mu = 1 (p1).

Fast (CI, serially and under ``mpiexec -n 2``): the stages up to the approach (``--stop-after
approach``: crimp into the catheter, settling, approach to the release height) with their outputs and
checkpoints, resuming reproduces the approach, and the rules of ``--resume``; bad input.

Slow (``tools/test --all``), serially and under ``mpiexec -n 2``: the whole deployment, which must end
inside the sac, in equilibrium (every part of the criterion that ``metrics.json`` states), with its largest
penetration below half a wire radius; resuming from the blooming checkpoint reproduces the final state. Serially also the pole release under each friction case of the paper from one
blooming (the frictionless one too, since the distal pole tie). Under ``mpiexec -n 2``
also: the two-rank deployment agrees with a one-rank run of the same command (run by rank 0 in a child
process) within stated tolerances. A failing deployment through the command line aborts every rank under
MPI (by design of the CLI), so a failure there ends the MPI run with the diagnostic.
"""

from __future__ import annotations

import csv
import gzip
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy, save_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.resume import prepare_checkpoint_folder
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube

SPHERE_R, TUBE_R, TUBE_L = 3.0, 1.5, 5.0
#: The reduced deployment of the tests (the quick preset with 2 x 4 wires and these changes).
TEST_SETTINGS = ["crimp_settle_time_s=0.0005"]
ARGS = ["--preset", "quick", "--wires-per-layer", "4", "--release-height", "1.0", "--friction", "p1"] + \
    [a for s in TEST_SETTINGS for a in ("--set", s)]


def _anatomy(comm, folder: Path) -> Path:
    an = generate_sphere_on_tube(tube_radius_mm=TUBE_R, tube_length_mm=TUBE_L, sphere_radius_mm=SPHERE_R,
                                 edge_length_mm=0.6) if comm.rank == 0 else None
    if comm.rank == 0:
        save_anatomy(an, folder)
    comm.barrier()
    return folder


def _deploy(out: Path, anatomy: Path, *extra: str) -> dict:
    code = main(["deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(out), *extra])
    assert code == 0
    return json.loads((out / "metrics.json").read_text())


def _fresh_run(tmp_path_factory, name: str, *extra: str):
    """(comm, root folder, anatomy folder, result folder, metrics) of a new deployment in a shared folder."""
    comm = MPI.COMM_WORLD
    root = Path(comm.bcast(str(tmp_path_factory.mktemp(name)) if comm.rank == 0 else None, root=0))
    anatomy = _anatomy(comm, root / "anatomy")
    out = root / "run"
    return comm, root, anatomy, out, _deploy(out, anatomy, *extra)


def _copy_before(out: Path, again: Path, stage: str) -> Path:
    """A copy of a run's folder without the checkpoint of ``stage`` (so ``--resume`` runs it again)."""
    comm = MPI.COMM_WORLD
    if comm.rank == 0:
        shutil.copytree(out, again)
        for f in (again / "checkpoints").glob(f"{stage}*"):
            f.unlink()
    comm.barrier()
    return again


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """Crimp, settle and approach (the fast variant of the whole deployment)."""
    return _fresh_run(tmp_path_factory, "staged", "--stop-after", "approach")


STAGES_FAST = ["crimp", "settle", "approach"]


def _output_files_and_history(out: Path) -> list[dict]:
    """Check that every output file of a run exists; return the rows of its history.csv."""
    for name in ("metrics.json", "history.csv", "parameters.json", "deploy.log", "manifest.json"):
        assert (out / name).is_file(), name
    for name in ("crimp.bp", "device.bp", "wall.bp"):
        assert (out / name).is_dir(), name
    with open(out / "history.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.mpi
def test_the_stages_up_to_the_approach_write_their_outputs_and_checkpoints(staged):
    comm, root, anatomy, out, m = staged
    assert m["stopped_after"] == "approach" and list(m["stages"]) == STAGES_FAST
    rows = _output_files_and_history(out)
    stages = [r["stage"] for r in rows]
    assert [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]] == STAGES_FAST
    assert m["n_steps"] == sum(m["stages"][s]["steps"] for s in STAGES_FAST)
    # the time in the system's parts, per stage and in total; the crimp's drive (the beam alone) is not timed
    parts = ("solve_s", "linear_s", "assembly_s", "contact_s", "commit_s")
    for s in STAGES_FAST:
        rec = m["stages"][s]
        assert sorted(rec["timers_s"]) == sorted(parts) and 0 < rec["timers_s"]["linear_s"] < rec["timers_s"]["solve_s"]
        assert 0 < rec["timers_s"]["solve_s"] <= rec["timed_wall_time_s"] <= rec["wall_time_s"]
    for k in parts:
        assert m["timers_s"][k] == pytest.approx(sum(m["stages"][s]["timers_s"][k] for s in STAGES_FAST))
    assert m["stages"]["crimp"]["timed_wall_time_s"] < m["stages"]["crimp"]["wall_time_s"]
    assert m["timed_wall_time_s"] == pytest.approx(sum(m["stages"][s]["timed_wall_time_s"] for s in STAGES_FAST))
    # this sitting's own: the last system's (built for the settling), so less than the total
    assert m["timers_this_run_s"]["solve_s"] < m["timers_s"]["solve_s"]
    for s in ("settle", "approach"):  # one row per step (the crimp's drive onto its shape has no rows)
        assert stages.count(s) == m["stages"][s]["steps"]
    assert 0 < stages.count("crimp") < m["stages"]["crimp"]["steps"]
    assert np.all(np.diff([float(r["time_s"]) for r in rows]) > 0)
    for s in STAGES_FAST:
        assert (out / "checkpoints" / f"{s}.json").is_file()
    # still crimped: nothing has left the catheter, whose tip is at the release height (1 mm into the sac)
    x = m["device_extent"]
    assert x["max_height_above_neck_mm"] < 1.0
    # the crimped device (about 12 mm long) reaches past the open end of the 5 mm tube: those points are beyond
    # the outlet, in the vessel's continuation, and no point is outside the lumen
    assert 0 < x["points_beyond_outlets"] < x["n_points"] and x["points_outside_lumen"] == 0
    assert m["A_contact_final_mm2"] == 0.0
    assert m["max_penetration_mm"] < 0.5 * 0.015
    # nothing touched the wall: it was frozen from the settling's second step attempt on (freeze_idle_wall)
    assert m["wall_thaws"] == 0 and m["wall_frozen_steps"] >= m["stages"]["approach"]["steps"] > 0
    # the crimped wires (within the 0.27 mm catheter lumen, on the neck axis) are about 1.0 mm from the rim
    # of the 1.5 mm tube all round: no rim contact, and the gap says how far
    g = m["rim_gap_mm"]
    assert m["rim_covered_points"] == 0 and 0.9 < g["min"] <= g["median"] <= g["max"] < 1.2
    # the pusher is about the crimped length behind the neck; u_tip is the remaining pusher travel
    assert 9.0 < m["u_tip_final_mm"] < 13.0
    assert "deploy approach done" in (out / "deploy.log").read_text()


def test_an_imported_crimped_state_replaces_stage_0(staged, tmp_path):
    """--crimped-state FILE: the crimp is not run again; the settling from the imported state is the one of the
    run that crimped it, and the imported state becomes the new run's checkpoint (resume needs no flag)."""
    comm, root, anatomy, out, m = staged
    src = out / "checkpoints" / "crimped_state.npz"
    new = tmp_path / "imported"
    m2 = _deploy(new, anatomy, "--crimped-state", str(src), "--stop-after", "settle")
    assert m2["crimped_state_imported"] == str(src.resolve())
    assert m2["stages"]["crimp"] == m["stages"]["crimp"]  # the record of the run that crimped
    assert "deploy crimp done" not in (new / "deploy.log").read_text()
    with open(out / "history.csv") as f:
        settle = [r for r in csv.DictReader(f) if r["stage"] == "settle"]
    assert m2["stages"]["settle"]["steps"] == len(settle)
    assert m2["u_tip_final_mm"] == pytest.approx(float(settle[-1]["u_tip_mm"]), rel=1e-8)  # (9 digits in the csv)
    assert (new / "checkpoints" / "crimped_state.npz").read_bytes() == src.read_bytes()
    m3 = _deploy(new, anatomy, "--resume", "--stop-after", "approach")
    assert m3["stages"]["approach"]["steps"] == m["stages"]["approach"]["steps"]

    assert main(["deploy", "--anatomy", str(anatomy), *ARGS, "--crimped-state", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "x")]) == 2


@pytest.mark.mpi
def test_resuming_reproduces_the_approach_and_follows_the_rules(staged, capsys):
    comm, root, anatomy, out, m = staged
    again = _copy_before(out, root / "resumed", "approach")
    m2 = _deploy(again, anatomy, "--resume", "--stop-after", "approach")
    assert m2["resumed"] is True and m2["stages"]["settle"] == m["stages"]["settle"]
    for key in ("u_tip_final_mm", "max_penetration_mm", "hub_height_above_neck_mm", "kinetic_energy_final"):
        assert m2[key] == pytest.approx(m[key], rel=1e-9, abs=1e-15), key
    assert m2["stages"]["approach"]["steps"] == m["stages"]["approach"]["steps"]
    # other parameters are refused; those of the pole release alone may change before it ran

    ck = again / "checkpoints"
    base = dict(wires_per_layer=4, release_height_mm=1.0, friction="p1", crimp_settle_time_s=0.0005)
    with pytest.raises(InputError, match="release_height_mm"):
        prepare_checkpoint_folder(ck, preset("quick", **dict(base, release_height_mm=1.5)), resume=True, comm=comm)
    prepare_checkpoint_folder(ck, preset("quick", **dict(base, friction="r")), resume=True, comm=comm)
    # so may the linear algebra's (no converged state changes) and the Newton safeguards (the iterates' path
    # alone), at any stage, with the physics checked still
    for key, value in (("mumps_ordering", "metis"), ("contact_tangent_chunk", 512),
                       ("max_translation_update_wire_radii", 0.5), ("free_translation_update_wire_radii", 2.0),
                       ("crimp_predictor", False), ("blooming_predictor", False)):
        prepare_checkpoint_folder(ck, preset("quick", **dict(base, friction="r", **{key: value})), resume=True, comm=comm)
    with pytest.raises(InputError, match="release_height_mm: 1.0 there, 1.5 now\\); use"):
        prepare_checkpoint_folder(ck, preset("quick", **dict(base, release_height_mm=1.5, mumps_ordering="amd")),
                             resume=True, comm=comm)
    prepare_checkpoint_folder(ck, preset("quick", **dict(base, friction="r")), resume=True, comm=comm)
    with pytest.raises(InputError, match="no checkpoints"):
        prepare_checkpoint_folder(root / "nothing", preset("quick", **base), resume=True, comm=comm)
    if comm.size == 1:  # through the command line (which aborts every rank on an error under MPI)
        code = main(["deploy", "--anatomy", str(anatomy), *ARGS, "--release-height", "1.5", "--out", str(again),
                     "--resume", "--stop-after", "approach"])
        assert code == 2
        err = capsys.readouterr().err
        assert "other parameters" in err and "release_height_mm" in err
        assert _deploy(again, anatomy, "--resume", "--stop-after", "approach", "--friction", "r")["friction"] == "r"


@pytest.mark.mpi
def test_each_stage_solves_with_its_own_predictor_and_hands_it_back_off(staged, monkeypatch):
    """The settling runs without its predictor (switched off on resuming) and the approach with the rigid one;
    no flag outlives its stage."""
    comm, root, anatomy, out, m = staged
    again = _copy_before(out, root / "predictors", "settle")
    if comm.rank == 0:  # (the settling and the approach run again)
        for f in (again / "checkpoints").glob("approach*"):
            f.unlink()
    comm.barrier()
    seen, left = [], []
    step, destroy = DeviceSystem.step, DeviceSystem.destroy

    def spy_step(self, t, dt):
        seen.append((t - 0.5 * dt, self.use_predictor, self.rigid_prediction))  # (t ends the step)
        return step(self, t, dt)

    def spy_destroy(self):
        left.append((self.use_predictor, self.rigid_prediction))
        return destroy(self)

    monkeypatch.setattr(DeviceSystem, "step", spy_step)
    monkeypatch.setattr(DeviceSystem, "destroy", spy_destroy)
    m2 = _deploy(again, anatomy, "--resume", "--stop-after", "approach", "--set", "settle_predictor=false")
    st = m2["stages"]
    flags = {name: {(u, r) for t, u, r in seen if st[name]["t_start"] < t < st[name]["t_end"]}
             for name in ("settle", "approach")}
    assert flags == {"settle": {(False, False)}, "approach": {(True, True)}}
    assert len(seen) >= m2["stages"]["settle"]["steps"] + m2["stages"]["approach"]["steps"]
    assert left and set(left) == {(False, False)}


def _deploy_code(out: Path, anatomy: Path, *extra: str) -> int:
    return main(["deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(out), *extra])


@pytest.mark.mpi
def test_a_run_stopped_inside_a_stage_resumes_from_its_partial_checkpoint(staged, capsys):
    """--max-wall-time 0 stops after every step, with a partial checkpoint (exit status 75): twice in the
    crimp's settling against the catheter, twice in the settling of stage 1. Resuming goes on with the same
    steps: the state, the stage records and the history are those of the uninterrupted run, and no partial
    checkpoint is left once the stages have finished."""
    comm, root, anatomy, out, m = staged
    run = root / "stopped"
    assert _deploy_code(run, anatomy, "--stop-after", "approach", "--max-wall-time", "0") == 75
    ck = run / "checkpoints"
    assert "continue with --resume" in capsys.readouterr().err or comm.rank != 0
    assert not (ck / "crimp.json").exists() and not (ck / "crimped_state.npz").exists()
    first = json.loads((ck / "crimp.partial.json").read_text())
    assert first["after"] is None and (ck / "crimp.partial.state.npz").is_file()
    # resumed inside the crimp: the drive onto the crimped shape is not run again, the settling goes on
    assert _deploy_code(run, anatomy, "--stop-after", "approach", "--max-wall-time", "0", "--resume") == 75
    second = json.loads((ck / "crimp.partial.json").read_text())
    assert second["record"]["steps"] == first["record"]["steps"] + 1
    # the stage's timers go on across the sittings
    assert second["record"]["timers_s"]["solve_s"] > first["record"]["timers_s"]["solve_s"] > 0
    assert second["record"]["timed_wall_time_s"] > first["record"]["timed_wall_time_s"]
    assert second["t"] > first["t"] and len(second["history"]) == len(first["history"]) + 1
    assert _deploy(run, anatomy, "--stop-after", "crimp", "--resume")["stopped_after"] == "crimp"
    assert (ck / "crimp.json").is_file() and not list(ck.glob("*.partial.*")) and not list(ck.glob("settle*"))
    for k in (1, 2):  # one settling step each
        assert _deploy_code(run, anatomy, "--stop-after", "approach", "--max-wall-time", "0", "--resume") == 75
        part = json.loads((ck / "settle.partial.json").read_text())
        assert part["record"]["steps"] == k and not (ck / "settle.json").exists()
        assert (ck / "settle.partial.state.npz").is_file() and not list(ck.glob("*.pkl"))
    # a resumed run told to stop before the stage of the partial checkpoint leaves it alone
    assert _deploy(run, anatomy, "--stop-after", "crimp", "--resume")["stopped_after"] == "crimp"
    assert json.loads((ck / "settle.partial.json").read_text())["record"]["steps"] == 2
    m2 = _deploy(run, anatomy, "--stop-after", "approach", "--resume")
    assert not list(ck.glob("*.partial.*"))
    # every sitting's time is counted, not only this one's
    for s in STAGES_FAST:
        assert m2["stages"][s]["timers_s"]["solve_s"] > 0
    assert m2["timers_s"]["solve_s"] == pytest.approx(sum(m2["stages"][s]["timers_s"]["solve_s"] for s in STAGES_FAST))
    assert m2["timers_s"]["solve_s"] > m2["timers_this_run_s"]["solve_s"] + m2["stages"]["crimp"]["timers_s"]["solve_s"] / 2
    with open(out / "history.csv") as f, open(run / "history.csv") as g:
        a, b = list(csv.DictReader(f)), list(csv.DictReader(g))
    if comm.size > 1:
        # MUMPS's parallel factorization is not bitwise reproducible: two fresh two-rank runs of this command
        # ended 1.9e-6 mm apart in u_tip, 1.6e-6 apart (relative) in kinetic energy and 6 % apart in the largest
        # penetration (measured); the resumed run must stay within that spread
        for key in ("u_tip_final_mm", "hub_height_above_neck_mm"):
            assert m2[key] == pytest.approx(m[key], abs=2e-5), key
        assert m2["kinetic_energy_final"] == pytest.approx(m["kinetic_energy_final"], rel=1e-3)
        assert [r["stage"] for r in b if r["stage"] == "crimp"] == [r["stage"] for r in a if r["stage"] == "crimp"]
        return
    for key in ("u_tip_final_mm", "max_penetration_mm", "hub_height_above_neck_mm", "kinetic_energy_final"):
        assert m2[key] == pytest.approx(m[key], rel=1e-9, abs=1e-15), key
    for s in STAGES_FAST:
        for key in ("steps", "cuts", "newton_iterations", "t_end"):
            assert m2["stages"][s][key] == m["stages"][s][key], (s, key)
    assert [r["time_s"] for r in a] == [r["time_s"] for r in b]
    assert [r["newton_iterations"] for r in a] == [r["newton_iterations"] for r in b]


@pytest.mark.mpi
def test_a_run_carried_elsewhere_resumes_from_its_newest_state_alone(staged, tmp_path, capsys):
    """``benchmarks/carry_run.py`` packs what a resume needs: with a partial checkpoint of the approach, that
    checkpoint's state files and the metadata, not the finished settling's state files. Unpacked into a new
    folder, the run resumes from the partial checkpoint alone and ends where the uninterrupted run did; a
    damaged pack is refused before anything is written."""
    # the tool is a script of benchmarks/, not a module of the package: load it from its file
    spec = importlib.util.spec_from_file_location("carry_run", Path(__file__).resolve().parents[1] / "benchmarks"
                                                  / "carry_run.py")
    assert spec is not None and spec.loader is not None
    carry_run = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(carry_run)

    comm, root, anatomy, out, m = staged
    base = Path(comm.bcast(str(tmp_path) if comm.rank == 0 else None, root=0))
    work = base / "work"
    if comm.rank == 0:
        work.mkdir()
    run = _copy_before(out, work / "run", "approach")
    assert _deploy_code(run, anatomy, "--stop-after", "approach", "--max-wall-time", "0", "--resume") == 75
    part = json.loads((run / "checkpoints" / "approach.partial.json").read_text())
    assert part["after"] == "settle" and part["record"]["steps"] == 1
    moved = base / "moved"
    if comm.rank == 0:
        carry_run.pack(work, base / "pack")
        carried = {e["path"] for e in json.loads((base / "pack" / carry_run.MANIFEST).read_text())["files"]}
        assert "run/checkpoints/approach.partial.state.npz" in carried
        assert "run/checkpoints/crimped_state.npz" in carried and "run/checkpoints/settle.json" in carried
        assert not any(c.endswith(".state.npz") and "partial" not in c for c in carried)  # no finished stage's state
        carry_run.unpack(base / "pack", moved)
        with pytest.raises(SystemExit, match="exists"):
            carry_run.unpack(base / "pack", moved)
        damaged = base / "damaged"
        shutil.copytree(base / "pack", damaged)
        gz = damaged / "run" / "checkpoints" / "settle.json.gz"

        gz.write_bytes(gzip.compress(b"{}"))
        with pytest.raises(SystemExit, match="damaged"):
            carry_run.unpack(damaged, base / "nowhere")
        assert not (base / "nowhere").exists()
    comm.barrier()
    m2 = _deploy(moved / "run", anatomy, "--stop-after", "approach", "--resume")
    assert m2["stages"]["approach"]["steps"] == m["stages"]["approach"]["steps"]
    tol = dict(rel=1e-9, abs=1e-15) if comm.size == 1 else dict(abs=2e-5)  # MUMPS in parallel: see above
    for key in ("u_tip_final_mm", "hub_height_above_neck_mm"):
        assert m2[key] == pytest.approx(m[key], **tol), key
    if comm.size > 1:  # (a failing command aborts every rank under MPI)
        return
    # the finished settling's state files are needed once no partial checkpoint continues it
    for f in (moved / "run" / "checkpoints").glob("approach*"):
        f.unlink()

    assert main(["deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(moved / "run"), "--stop-after",
                 "approach", "--resume"]) == 2
    assert "settle.state.npz does not exist" in capsys.readouterr().err


def test_sigterm_stops_the_run_after_its_step_with_a_checkpoint(staged, tmp_path):
    """What a batch scheduler sends before the time is up: the run stops after the step under way, keeps a
    partial checkpoint and exits with 75; --resume finishes it."""
    comm, root, anatomy, out, m = staged
    run = tmp_path / "sigterm"
    cmd = [sys.executable, "-c", "import sys; from contour_fenicsx.cli import main; sys.exit(main(sys.argv[1:]))",
           "deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(run), "--stop-after", "approach"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_serial_environment())
    log = run / "deploy.log"
    t0 = time.monotonic()
    while not (run / "checkpoints" / "crimp.json").is_file():
        assert proc.poll() is None and time.monotonic() - t0 < 600, "the crimp did not finish"
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)  # placing the device and the settling take seconds: it lands there
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 75, err
    assert "stopped on request" in err and "--resume" in err and "SIGTERM" in log.read_text()
    # on a loaded machine the signal may land before the crimp's own stop check, after crimp.json is written:
    # the run then stops after the crimp, and there is no partial checkpoint to keep
    partial = (run / "checkpoints" / "settle.partial.json").is_file()
    assert ("in stage 'settle'" in err and partial) or ("after the crimp" in err and not partial), err
    m2 = _deploy(run, anatomy, "--stop-after", "approach", "--resume")
    assert m2["u_tip_final_mm"] == pytest.approx(m["u_tip_final_mm"], rel=1e-9)


def test_a_partial_checkpoint_of_the_release_fixes_its_parameters(staged, tmp_path):
    """Like a finished release, a partial one refuses a resume with other friction (delete release.*)."""
    comm, root, anatomy, out, m = staged
    ck = tmp_path / "checkpoints"
    shutil.copytree(out / "checkpoints", ck)
    base = dict(wires_per_layer=4, release_height_mm=1.0, friction="p1", crimp_settle_time_s=0.0005)
    (ck / "release.partial.json").write_text("{}")
    with pytest.raises(InputError, match=r"friction.*release\.\*"):
        prepare_checkpoint_folder(ck, preset("quick", **dict(base, friction="r")), resume=True, comm=MPI.COMM_SELF)
    prepare_checkpoint_folder(ck, preset("quick", **base), resume=True, comm=MPI.COMM_SELF)


def test_bad_checkpoint_and_wall_time_options_are_refused(tmp_path):
    for kw in (dict(checkpoint_every_s=-1.0), dict(checkpoint_every_s=float("nan")), dict(max_wall_time_s=-5.0)):
        with pytest.raises(InputError, match="seconds"):
            Deployment(preset("quick"), None, comm=MPI.COMM_SELF, **kw)
    assert _deploy_code(tmp_path / "x", tmp_path, "--max-wall-time", "-1") == 2


#: The whole deployment (slow), serially and under MPI. Its fixture and the one-rank reference run of the
#: two-rank comparison take longer than the suite's default per-test timeout. (Before the hub's reaction
#: faded out at the pole release, one of three two-rank runs stopped at its first step, and these checks
#: ran serially only.)
FULL = [pytest.mark.slow, pytest.mark.timeout(5400), pytest.mark.mpi]


@pytest.fixture(scope="module")
def deployed(tmp_path_factory):
    """The whole deployment."""
    return _fresh_run(tmp_path_factory, "deploy")


@FULL[0]
@FULL[1]
@FULL[2]
def test_the_device_ends_in_the_sac_at_rest_without_deep_penetration(deployed):
    comm, root, anatomy, out, m = deployed
    r_wire = 0.015
    assert m["in_equilibrium"], m
    assert m["kinetic_energy_final"] <= m["kinetic_energy_tol_mJ"]
    assert all(part["value"] <= part["limit"] for part in m["equilibrium"].values()), m["equilibrium"]
    assert m["max_penetration_mm"] < 0.5 * r_wire
    assert m["max_penetration_history_mm"] <= 0.5 * r_wire + 1e-12
    # the device presses on the sac wall and covers part of the neck rim
    assert m["A_contact_final_mm2"] > 1.0
    assert 0.0 <= m["eta_cov"] <= 1.0 and m["g_max_mm"] <= 2 * np.pi * TUBE_R + 1e-9
    assert m["A_neck_eq_mm2"] == pytest.approx((2 * np.pi * TUBE_R) ** 2 / (4 * np.pi), rel=0.02)
    # the hub stays where the pusher let it go (0.3 mm proximal of the neck plane) within a fraction of a mm
    assert abs(m["hub_height_above_neck_mm"] + 0.3) < 0.3
    assert m["u_tip_final_mm"] < 0.3
    # every wire point ends in the lumen, above the neck plane except the hub's cone below it
    x = m["device_extent"]
    assert x["points_outside_lumen"] == 0
    assert x["min_height_above_neck_mm"] > -0.3 - 0.05
    assert x["fraction_above_neck"] > 0.8  # the rest: the wires converging on the hub, 0.3 mm below the neck
    assert x["max_height_above_neck_mm"] < TUBE_R + 2 * SPHERE_R  # below the dome
    assert set(m["stages"]) == {"crimp", "settle", "approach", "blooming", "release"}


@FULL[0]
@FULL[1]
@FULL[2]
def test_outputs_history_and_checkpoints(deployed):
    comm, root, anatomy, out, m = deployed
    rows = _output_files_and_history(out)
    stages = [r["stage"] for r in rows]
    assert stages[0] == "crimp" and stages[-1] == "release"
    assert [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]] == \
        ["crimp", "settle", "approach", "blooming", "release"]
    assert stages.count("release") == m["stages"]["release"]["steps"]
    t = np.array([float(r["time_s"]) for r in rows])
    assert np.all(np.diff(t) > 0)
    last = rows[-1]
    assert float(last["A_contact_mm2"]) == pytest.approx(m["A_contact_final_mm2"], rel=1e-6)
    assert float(last["u_tip_mm"]) == pytest.approx(m["u_tip_final_mm"], rel=1e-6)
    for col in ("kinetic_energy_mJ", "max_penetration_mm", "newton_iterations", "dt_s", "active_pairs"):
        assert col in last
    for s in ("crimp", "settle", "approach", "blooming", "release"):
        assert (out / "checkpoints" / f"{s}.json").is_file()
        assert m["stages"][s]["steps"] > 0 and m["stages"][s]["wall_time_s"] > 0
    log = (out / "deploy.log").read_text()
    assert "deploy release done" in log and "eta_cov" in log


@FULL[0]
@FULL[1]
@FULL[2]
def test_resume_from_the_blooming_checkpoint_reproduces_the_final_state(deployed):
    comm, root, anatomy, out, m = deployed
    again = _copy_before(out, root / "resumed", "release")
    m2 = _deploy(again, anatomy, "--resume")
    assert m2["resumed"] is True
    # one rank: to the digit. Two ranks: off-rank contributions are summed in the order they arrive, so sums
    # differ in the last bits from run to run and the release takes another path through its step cuts and
    # forced steps (measured spreads: benchmarks/journal). So two ranks must reproduce the seat within a
    # fraction of a wire radius.
    if comm.size == 1:
        rel, abs_ = 1e-9, 1e-12
        assert m2["stages"]["release"]["steps"] == m["stages"]["release"]["steps"]
    else:  # the rim coverage of 8 wires (16 rim samples) jumps by sixteenths: not compared (as below)
        rel, abs_ = 5e-2, 5e-3
    keys = ["A_contact_final_mm2", "u_tip_final_mm", "max_penetration_mm", "hub_height_above_neck_mm"]
    for key in keys + (["eta_cov", "g_max_mm"] if comm.size == 1 else []):
        assert m2[key] == pytest.approx(m[key], rel=rel, abs=abs_), key
    assert m2["in_equilibrium"]
    assert m2["stages"]["blooming"] == m["stages"]["blooming"]


#: A pole release in several settling periods (segments of the stage): 0.05 s each, until the equilibrium
#: criterion holds or 0.2 s have passed; its pole drift part is tightened to 0.1 um so that the release runs
#: all four periods.
SHORT_RELEASE = [a for s in ("release_time_s=0.05", "hub_release_time_s=0.05", "equilibrium_pole_drift_mm=1e-4",
                             "max_release_time_s=0.2") for a in ("--set", s)]


@FULL[0]
@FULL[1]
def test_a_release_stopped_after_every_step_resumes_to_the_same_state(deployed):
    """The pole release run one step per invocation (--max-wall-time 0, then --resume), through the partial
    checkpoints of each of its settling periods, ends exactly where the uninterrupted one did (one rank)."""
    comm, root, anatomy, out, m = deployed
    ref = _deploy(_copy_before(out, root / "release-short", "release"), anatomy, "--resume", *SHORT_RELEASE)
    again = _copy_before(out, root / "release-in-steps", "release")
    segments = set()
    for _ in range(4 * ref["stages"]["release"]["steps"] + 4):
        code = _deploy_code(again, anatomy, "--resume", "--max-wall-time", "0", *SHORT_RELEASE)
        if code == 0:
            break
        assert code == 75
        segments.add(json.loads((again / "checkpoints" / "release.partial.json").read_text())["segment"])
    else:
        pytest.fail("the release did not finish one step per invocation")
    m2 = json.loads((again / "metrics.json").read_text())
    assert len(segments) > 2  # stopped in several settling periods, not only the first
    for key in ("steps", "cuts", "newton_iterations", "t_end"):
        assert m2["stages"]["release"][key] == ref["stages"]["release"][key], key
    for key in ("A_contact_final_mm2", "u_tip_final_mm", "max_penetration_mm", "hub_height_above_neck_mm",
                "residual_norm_final", "kinetic_energy_final", "eta_cov"):
        assert m2[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-15), key
    assert not list((again / "checkpoints").glob("*.partial.*"))


#: Two ranks against one: the same deployment takes another path through its forced steps and step cuts
#: (sums in another order, which under MPI also varies from run to run), so its final state agrees within
#: these tolerances, not to the digit (the measured spreads are in the benchmarks' journal). The neck
#: coverage of 8 wires (16 rim samples) is not compared: the rim contact of so sparse a braid depends on
#: the path (docs/deploy.md).
PARALLEL_TOLERANCE = {"u_tip_final_mm": 0.1, "hub_height_above_neck_mm": 0.1}
PARALLEL_RTOL_CONTACT = 0.5


def _serial_environment() -> dict:
    """The environment without the MPI launcher's variables (a child started from one rank runs alone)."""
    launcher = ("PMI_", "PMIX_", "MPIR_", "HYDRA_", "MPICH_", "OMPI_", "I_MPI_")
    return {k: v for k, v in os.environ.items() if not k.startswith(launcher)}


@pytest.mark.slow
@pytest.mark.mpi
@pytest.mark.timeout(5400)
def test_two_ranks_agree_with_one_rank_within_tolerance(deployed):
    comm, root, anatomy, out, m = deployed
    if comm.size == 1:
        pytest.skip("compares a run under mpiexec with a one-rank run")
    ref = None
    if comm.rank == 0:
        cli = Path(sys.executable).with_name("contour-fenicsx")
        cmd = [str(cli), "deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(root / "serial")]
        proc = subprocess.run(cmd, env=_serial_environment(), capture_output=True, text=True, timeout=3 * 3600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        ref = json.loads((root / "serial" / "metrics.json").read_text())
    ref = comm.bcast(ref, root=0)
    assert ref["ranks"] == 1 and m["ranks"] == comm.size
    assert ref["in_equilibrium"] and m["in_equilibrium"]
    for key, tol in PARALLEL_TOLERANCE.items():
        assert abs(m[key] - ref[key]) <= tol, (key, m[key], ref[key])
    assert m["A_contact_final_mm2"] == pytest.approx(ref["A_contact_final_mm2"], rel=PARALLEL_RTOL_CONTACT)
    assert abs(m["device_extent"]["fraction_above_neck"] - ref["device_extent"]["fraction_above_neck"]) < 0.05
    assert m["device_extent"]["points_outside_lumen"] == ref["device_extent"]["points_outside_lumen"] == 0
    assert 0.0 <= m["eta_cov"] <= 1.0 and m["rim_points"] == ref["rim_points"]


def _release_again(root: Path, out: Path, anatomy: Path, name: str, friction: str) -> dict:
    return _deploy(_copy_before(out, root / name, "release"), anatomy, "--resume", "--friction", friction)


#: Without friction the seated device has sliding modes of almost no stiffness (rotation in the sac) and the
#: viscous-regularized release creeps along them: before the distal pole tie it ended serially above the
#: 5e-3 N residual threshold after max_release_time_s (then a strict expected failure). With the tie (on by
#: default) it ends in equilibrium (measured: 75 steps, residual 3.6e-3 N), so p0 is an ordinary case now.
@pytest.mark.parametrize("case", ["p0", "p1d1", "p3d1", "p5d1", "r"])
@pytest.mark.slow
@FULL[1]
def test_the_pole_release_runs_under_each_friction_case_from_one_blooming(deployed, case):
    """The paper's friction study: the release alone is repeated from the blooming checkpoint (serial only:
    five more releases; the fixture's release with mu = 1 (p1) is the variant that also runs under MPI).
    Without friction (p0) the released device has sliding modes of almost no stiffness and creeps to its
    seat over seconds of pseudo-time; under two ranks it did not get below the residual threshold within
    max_release_time_s (measured: 7.5e-3 N after 10 s), which is why the MPI variant uses p1."""
    comm, root, anatomy, out, m = deployed
    mc = _release_again(root, out, anatomy, f"friction-{case}", case)
    assert mc["friction"] == case and mc["stages"]["blooming"] == m["stages"]["blooming"]
    assert mc["in_equilibrium"], mc
    assert mc["max_penetration_mm"] < 0.5 * 0.015
    assert mc["device_extent"]["points_outside_lumen"] == 0


def test_a_release_height_outside_the_sac_is_refused_and_a_misfit_device_warned_about(comm):
    sphere = generate_sphere_on_tube(tube_radius_mm=TUBE_R, tube_length_mm=TUBE_L, sphere_radius_mm=SPHERE_R,
                                     edge_length_mm=0.8)
    depth = sphere.neck.dome_point[2] - TUBE_L  # the neck normal is +z
    for h in (-0.5, depth, depth + 2.0):
        with pytest.raises(InputError, match="outside the sac"):
            Deployment(preset("quick", wires_per_layer=4, release_height_mm=h), sphere, comm=comm)
    assert Deployment(preset("quick", wires_per_layer=4), sphere, comm=comm).size_warning is None
    # the bound is the wall ahead on the catheter's axis when that is nearer than the dome: Case III's dome
    # (its bleb side) is 7.3 mm high, but the axis meets the sac wall 6.0 mm from the neck centre

    case3 = get_anatomy("III", comm=comm)
    assert 5.9 < case3.axis_room_mm() < 6.2
    with pytest.raises(InputError, match="the wall is 6.0[0-9] mm ahead on the axis"):
        Deployment(preset("quick", wires_per_layer=4, release_height_mm=6.0), case3, comm=comm)
    small = generate_sphere_on_tube(tube_radius_mm=0.6, tube_length_mm=3.0, sphere_radius_mm=1.4, edge_length_mm=0.4)
    dep = Deployment(preset("quick", wires_per_layer=4, release_height_mm=0.5), small, comm=comm)
    assert dep.size_warning is not None and "too large" in dep.size_warning and "7 mm" in dep.size_warning
    assert "--scale 10" in dep.size_warning  # (a surface in cm that passed the import's unit check)


def test_bad_set_options_are_refused(tmp_path, capsys):
    for bad, msg in (("axial_step_mm", "NAME=VALUE"), ("warp_factor=3", "deployment parameters"),
                     ("axial_step_mm=fast", "not a valid"), ("axial_step_mm=-1", "positive")):
        code = main(["deploy", "--case", "I", "--set", bad, "--out", str(tmp_path / "x")])
        assert code == 2
        assert msg in capsys.readouterr().err
    # the wall resolution remeshes a bundled case; an anatomy folder keeps its mesh
    code = main(["deploy", "--anatomy", str(tmp_path / "anatomy"), "--set", "wall_edge_length_mm=0.5", "--out",
                 str(tmp_path / "y")])
    assert code == 2
    assert "bundled case only" in capsys.readouterr().err
