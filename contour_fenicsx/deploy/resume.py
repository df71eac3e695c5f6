"""Checkpoints of a deployment and resuming from them.

The checkpoint folder (``--out DIR/checkpoints``) holds:

* ``parameters.json``: the parameters the checkpoints were written with
  (:func:`prepare_checkpoint_folder` checks a resumed run against them);
* ``crimped_state.npz``, the **crimped state** (stage 0, the imported
  preloaded configuration; written and read by
  :func:`~contour_fenicsx.deploy.crimp.save_beam_state` and
  :func:`~contour_fenicsx.deploy.crimp.load_beam_state`);
* **stage checkpoints** of the whole coupled system after each finished stage
  (beams, wall, contact history, activation flags): one data-only file
  ``STAGE.state.npz`` (arrays keyed by original indices, read with
  ``allow_pickle=False``; :meth:`~contour_fenicsx.deploy.system.DeviceSystem.checkpoint_data`,
  written by rank 0 through a synced temporary file and a rename) and the
  metadata ``STAGE.json`` written last, with the format version and the
  SHA-256 of the state's arrays, so a half-written checkpoint is never taken
  for a complete one and a damaged or foreign file is refused in one line.
  They resume on any number of ranks: every rank reads the file and takes its
  own entries by key;
* **partial checkpoints** ``STAGE.partial.*`` of the stage under way, written
  every ``checkpoint_every_s`` of wall time and when a run is stopped: the
  whole state, the records and the history, and where in the stage's
  segments it was written (a resumed run continues that segment with the
  step size it had).

:class:`CheckpointedRun` is the part of
:class:`~contour_fenicsx.deploy.driver.Deployment` that writes them, decides
what a resumed run starts from and restores it.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from mpi4py import MPI

from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import InputError, RunStopped
from contour_fenicsx.io.checkpoint import FORMAT_VERSION, StateArrays, read_npz, write_npz
from contour_fenicsx.io.results import atomic_write_bytes, atomic_write_json, atomic_write_text
from contour_fenicsx.log import get_logger

#: The stages, in order (also the names of their checkpoint files).
STAGES = ("crimp", "settle", "approach", "blooming", "release")
#: File in the checkpoint folder with the parameters the checkpoints were written with.
PARAMETERS_FILE = "parameters.json"
#: The crimped-state file of the checkpoint folder.
CRIMPED_STATE_FILE = "crimped_state.npz"
#: Parameters that only the pole release uses: a run resumed before the release may change them (the
#: paper's friction study: one blooming, then the release under each friction case).
RELEASE_ONLY = frozenset({"friction", "d1_damping_factor", "release_time_s", "max_release_time_s",
                          "release_max_step_fraction", "kinetic_energy_tol_mJ", "equilibrium_deflection_wire_radii",
                          "equilibrium_net_force_fraction", "equilibrium_pole_drift_mm", "hub_release_time_s"})
#: Parameters that no longer exist: a checkpoint folder's parameters.json may still hold them.
REMOVED = frozenset({"equilibrium_residual_tol_N"})
#: Parameters of the linear algebra alone (how the Newton systems are factorized, how the contact tangents are
#: evaluated): they change no converged state beyond round-off, so a run may resume with other values at any
#: stage.
LINEAR_ALGEBRA_ONLY = frozenset({"mumps_ordering", "contact_tangent_chunk", "contact_relative_rebuild"})
#: Safeguards and initial guesses of the Newton iterations (how far one iteration may move a wire vertex, where
#: it starts): they change the path of the iterates, not the equations that a converged step satisfies, so a run
#: may resume with other values at any stage. The change is logged.
NEWTON_PATH_ONLY = frozenset({"max_translation_update_wire_radii", "free_translation_update_wire_radii",
                              "translation_cap",
                              "crimp_predictor", "settle_predictor", "approach_predictor", "blooming_predictor",
                              "crimp_line_search"})

@dataclass
class StageRecord:
    """Time span, steps and Newton iterations of one stage.

    ``timers_s``: the coupled system's time in each part over the stage
    (the keys of :attr:`DeviceSystem.timers`: Newton solves, linear solves,
    assembly, contact, commits), summed over the sittings of a resumed run;
    ``timed_wall_time_s``: the wall time they cover (the crimp's drive onto
    the crimped shape solves the beam alone and is not covered; nor are the
    sittings of checkpoints written before these fields existed).
    """

    name: str
    t_start: float
    t_end: float = 0.0
    steps: int = 0
    cuts: int = 0
    newton_iterations: int = 0
    wall_time_s: float = 0.0
    forced_steps: int = 0
    timers_s: dict = field(default_factory=dict)
    timed_wall_time_s: float = 0.0

    def as_dict(self) -> dict:
        """JSON-friendly values."""
        return asdict(self)


# ---------------------------------------------------------------------------- stage checkpoints
def stage_checkpoint_paths(folder: Path, stage: str) -> tuple[Path, Path]:
    """(the state file, the metadata file) of a stage checkpoint (``stage``: e.g. ``"settle.partial"``)."""
    return folder / f"{stage}.state.npz", folder / f"{stage}.json"


def save_stage_checkpoint(folder: Path, stage: str, system: Any, *, comm: Any, meta: dict) -> Path:
    """Write the whole system state after ``stage`` (collective); the metadata file goes last.

    Args:
        folder: The checkpoint folder.
        stage: The checkpoint's name (a stage, or ``STAGE.partial``).
        system: The :class:`~contour_fenicsx.deploy.system.DeviceSystem`.
        comm: Communicator.
        meta: JSON-friendly metadata (``ranks``, ``stage``, ``format_version``
            and the state file's ``state_sha256`` are added).

    Returns:
        The metadata file.
    """
    folder.mkdir(parents=True, exist_ok=True)
    state, meta_path = stage_checkpoint_paths(folder, stage)
    arrays, scalars = system.checkpoint_data()
    if comm.rank == 0:
        sha = write_npz(state, arrays, {"stage": stage, "ranks": comm.size, "system": scalars})
        atomic_write_text(meta_path, json.dumps(dict(meta, ranks=comm.size, stage=stage, format_version=FORMAT_VERSION,
                                                     state_file=state.name, state_sha256=sha), indent=1))
    comm.barrier()
    return meta_path


def read_stage_meta(folder: Path, stage: str) -> dict | None:
    """Metadata of a complete stage checkpoint, or ``None``."""
    p = folder / f"{stage}.json"
    if not p.is_file():
        return None
    try:
        return dict(json.loads(p.read_text()))
    except (OSError, ValueError):
        return None


def load_stage_checkpoint(folder: Path, stage: str, system: Any, *, comm: Any) -> dict:
    """Restore ``system`` from a stage checkpoint written on any number of ranks; return its metadata.

    Every rank reads the state file, checks it against the metadata's
    checksum and takes its own entries.
    """
    meta = read_stage_meta(folder, stage)
    if meta is None:
        raise InputError(f"no complete checkpoint of stage {stage!r} in {folder}")
    state, meta_path = stage_checkpoint_paths(folder, stage)
    todo = f"delete {folder} to start again"
    if meta.get("format_version") != FORMAT_VERSION:
        raise InputError(f"checkpoint {meta_path} has format version {meta.get('format_version')!r}, this program "
                         f"reads {FORMAT_VERSION} (per-rank files of older versions: benchmarks/carry_run.py "
                         f"convert); {todo}")
    smeta, arrays = read_npz(state, todo=todo)
    if smeta.get("sha256") != meta.get("state_sha256"):
        raise InputError(f"checkpoint {state} is not the state that {meta_path} was written with; {todo}")
    try:
        system.restore_checkpoint_data(StateArrays(arrays, state), smeta["system"])
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        raise InputError(f"checkpoint {state} cannot be used ({type(exc).__name__}: {exc}); {todo}") from exc
    return meta


def drop_partial_checkpoints(folder: Path, stages: Iterable[str], comm: Any) -> None:
    """Remove the partial checkpoints of these stages (collective; the metadata file first)."""
    names = list(stages)
    if comm.rank == 0:
        for n in names:
            (folder / f"{n}.partial.json").unlink(missing_ok=True)
        for n in names:
            for f in (*folder.glob(f"{n}.partial.state.npz"), *folder.glob(f".{n}.partial.state.npz.*.tmp"),
                      *folder.glob(f"{n}.partial.rank*of*.pkl")):
                f.unlink(missing_ok=True)
    comm.barrier()


def prepare_checkpoint_folder(folder: Path, params: DeploymentParameters, *, resume: bool, comm: Any) -> None:
    """Start a fresh checkpoint folder, or check that a resumed one matches the parameters (collective).

    A resumed run may change the parameters of :data:`LINEAR_ALGEBRA_ONLY` and
    :data:`NEWTON_PATH_ONLY` at any stage, and those of :data:`RELEASE_ONLY`
    while the release has no checkpoint (partial ones included); any other
    change is refused.

    Args:
        folder: The checkpoint folder (deleted and created again when not resuming).
        params: The run's parameters.
        resume: Whether the run resumes from the folder.
        comm: Communicator.
    """
    error = None
    if comm.rank == 0:
        saved = folder / PARAMETERS_FILE
        if resume:
            if not saved.is_file():
                error = f"--resume: no checkpoints in {folder}; run without --resume to start"
            else:
                old = json.loads(saved.read_text())
                new = params.as_dict()
                # a removed parameter (REMOVED) is no difference: older folders resume
                diff = sorted(k for k in (set(old) | set(new)) - REMOVED if old.get(k) != new.get(k))
                physics = [k for k in diff if k not in LINEAR_ALGEBRA_ONLY | NEWTON_PATH_ONLY]
                release_done = (folder / "release.json").is_file() or (folder / "release.partial.json").is_file()
                if physics and (release_done or not set(physics) <= RELEASE_ONLY):
                    error = (f"--resume: the checkpoints in {folder} were written with other parameters ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in physics)
                             + "); use the same options or start again without --resume"
                             + (" (parameters of the pole release alone may change while the release has "
                                "no checkpoint, partial ones included: delete checkpoints/release.* to rerun it)"
                                if set(physics) <= RELEASE_ONLY else ""))
                elif diff:
                    get_logger("deploy").warning(
                        "deploy: resumed with other settings: "
                        + ", ".join(f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in diff))
                    atomic_write_json(saved, new)
        else:
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir(parents=True)
            atomic_write_json(saved, params.as_dict())
    error = comm.bcast(error, root=0)
    if error:
        raise InputError(error)


def saved_parameters(folder: Path, **overrides: Any) -> DeploymentParameters:
    """The parameters a checkpoint folder was written with (its ``parameters.json``), some replaced.

    Parameters since removed from the package (:data:`REMOVED`) are dropped, so folders of older runs
    still load.
    """
    saved = json.loads((Path(folder) / PARAMETERS_FILE).read_text())
    return DeploymentParameters(**{**{k: v for k, v in saved.items() if k not in REMOVED}, **overrides})


def check_timing(*, checkpoint_every_s: float, max_wall_time_s: float | None) -> None:
    """Refuse a checkpoint interval or wall-time limit that is not a number of seconds >= 0."""
    for name, v in (("checkpoint_every_s", checkpoint_every_s), ("max_wall_time_s", max_wall_time_s)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise InputError(f"{name} (--{name[:-2].replace('_', '-')}) must be a number of seconds >= 0, "
                             f"got {v!r}")


# ---------------------------------------------------------------------------- the resume state machine
class _Schedule(Protocol):
    t: dict

    def as_dict(self) -> dict: ...


class CheckpointedRun:
    """The checkpoints and the resume of a deployment (the base of :class:`~contour_fenicsx.deploy.driver.Deployment`).

    Holds the run's state that the checkpoints save (time, stage records,
    history, schedule) and, while a run resumes from a partial checkpoint,
    that checkpoint (``_pending``) until the stage segment it was written in
    starts again.
    """

    p: DeploymentParameters
    comm: Any
    log: logging.Logger
    sink: Any
    wall: Any
    schedule: _Schedule | None
    system: DeviceSystem | None

    def __init__(self, *, comm: Any, checkpoint_dir: Path | None, crimped_state: Path | None,
                 checkpoint_every_s: float, max_wall_time_s: float | None) -> None:
        check_timing(checkpoint_every_s=checkpoint_every_s, max_wall_time_s=max_wall_time_s)
        self.comm = comm
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.crimped_state = None if crimped_state is None else Path(crimped_state)
        self.records: list[StageRecord] = []
        self.history: list[dict] = []
        self.t = 0.0
        self.tic = time.perf_counter()
        self.checkpoint_every_s = float(checkpoint_every_s)
        self.max_wall_time_s = None if max_wall_time_s is None else float(max_wall_time_s)
        #: Set (e.g. by a SIGTERM handler) to stop after the current step with a partial checkpoint.
        self.stop_requested = False
        self._last_partial = time.perf_counter()
        self._segments: dict[str, int] = {}  # stage -> index of its last segment
        self._pending: dict | None = None  # the partial checkpoint being resumed (until its segment starts)

    @property
    def _system(self) -> DeviceSystem:
        """The coupled system (built by the crimp or the placement)."""
        if self.system is None:
            raise RuntimeError("the deployment has no coupled system (crimp or place it first)")
        return self.system

    def _prepare_restore(self, stage: str, meta: dict) -> None:
        """Hook: set up what a checkpoint of ``stage`` restores onto, before its state is loaded."""

    # ------------------------------------------------------------ what a run starts from
    def _finished_stages(self, resume: bool) -> set[str]:
        """The stages with a complete checkpoint (none unless resuming)."""
        if not resume:
            return set()
        ck = self.checkpoint_dir
        if ck is None:
            raise InputError("resume needs the checkpoint folder of the earlier run")
        return {s for s in STAGES if read_stage_meta(ck, s) is not None}

    def _crimp_file(self) -> Path:
        """The crimped-state file this run places: the imported one, or the checkpoint folder's."""
        if self.crimped_state is not None:
            return self.crimped_state
        if self.checkpoint_dir is None:
            raise InputError("Deployment.run needs a checkpoint folder or a crimped-state file")
        return self.checkpoint_dir / CRIMPED_STATE_FILE

    def _begin_crimp(self, *, resume: bool) -> None:
        """Before the crimp: its partial checkpoint to resume, if any; every stale one dropped."""
        pend = self._read_partial("crimp", after=None) if resume else None
        self._drop_partials(STAGES if pend is None else STAGES[1:])
        self._pending = pend

    def _crimp_finished(self) -> None:
        """After the crimp: its checkpoint; a stop requested during it takes effect here."""
        self._write_stage_meta("crimp")
        self._drop_partials(["crimp"])
        if self._due(partial=False)[1]:
            self._stop("after the crimp", self.t)

    def _import_crimped_state(self, done: set[str]) -> Path | None:
        """Copy an imported crimped state into the checkpoint folder as this run's stage 0.

        A later resume then needs no ``--crimped-state``. Returns the copy,
        or ``None`` when there is nothing to import.
        """
        ck = self.checkpoint_dir
        if self.crimped_state is None or ck is None or "crimp" in done:
            return None
        if self.comm.rank == 0:
            ck.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(ck / CRIMPED_STATE_FILE, self.crimped_state.read_bytes())
        self.comm.barrier()
        self._drop_partials(["crimp"])  # a crimp of this folder's own, stopped half-way, is replaced
        return ck / CRIMPED_STATE_FILE

    def _restore_latest(self, done: set[str], *, resume: bool, final: int) -> int:
        """Restore the newest state a resumed run continues from (collective).

        Returns the index of the last finished stage (0: the crimp alone).
        """
        ck = self.checkpoint_dir
        last = max((STAGES.index(s) for s in done if s != "crimp"), default=0)
        pend = None
        if resume and last + 1 <= final:  # (a run told to stop before that stage leaves its partial alone)
            pend = self._read_partial(STAGES[last + 1], after=STAGES[last])
        if pend is not None:
            # the partial checkpoint holds the whole state, records and history: the finished stage's own
            # state files are not read (a run carried elsewhere needs only the newest state)
            self._load_checkpoint(f"{pend['stage']}.partial", pend)
            self._pending = pend
        elif last > 0:
            assert ck is not None  # (done is empty without a checkpoint folder)
            meta = read_stage_meta(ck, STAGES[last])
            assert meta is not None
            self._load_checkpoint(STAGES[last], meta)
        elif "crimp" in done:  # resumed after the crimp alone: its history rows
            assert ck is not None
            self.history = list((read_stage_meta(ck, "crimp") or {}).get("history", []))
            if self.sink is not None:
                self.sink.resume(self.history)
        return last

    def _stage_finished(self, name: str) -> None:
        """After a stage of the anatomy: its checkpoint; its own partial ones and stale later ones dropped."""
        if self.checkpoint_dir is not None:
            self._write_stage_meta(name, system=True)
            self._drop_partials(STAGES[STAGES.index(name):])

    # ------------------------------------------------------------ restoring
    def _load_checkpoint(self, name: str, meta: dict) -> None:
        """Restore the state, schedule, records and history of a stage or partial checkpoint (collective)."""
        ck = self.checkpoint_dir
        assert ck is not None and self.schedule is not None
        stage = name.split(".")[0]
        self.schedule.t = {k: tuple(v) for k, v in meta["schedule"]["t"].items()}
        self._prepare_restore(stage, meta)
        load_stage_checkpoint(ck, name, self._system, comm=self.comm)
        self._adopt(meta)
        if name == stage:
            self.log.info("deploy: resumed after stage %s at t=%.6g s", name, self.t)
        else:
            self.log.info("deploy: resumed inside stage %s at t=%.6g s (partial checkpoint, %d steps of it done)",
                          stage, self.t, meta["record"]["steps"])

    def _resume_crimp(self, meta: dict) -> None:
        """Restore the crimp's settling from its partial checkpoint (collective; the system is built)."""
        assert self.checkpoint_dir is not None
        load_stage_checkpoint(self.checkpoint_dir, "crimp.partial", self._system, comm=self.comm)
        self._adopt(meta)
        self.log.info("deploy: resumed inside stage crimp at t=%.6g s (partial checkpoint, %d steps of it done)",
                      self.t, meta["record"]["steps"])

    def _adopt(self, meta: dict) -> None:
        """Take the time, records and history of a loaded checkpoint; set the system to its time."""
        system = self._system
        self.t = float(meta["t"])
        self.records = [StageRecord(**r) for r in meta["records"]]
        self.history = list(meta.get("history", []))
        system.beam.t = self.t
        if self.wall is not None:
            self.wall.time = self.t
        system.prepare(self.t, float(self.history[-1]["dt_s"]) if self.history else 1e-3)
        system.catheter.commit()
        if self.sink is not None:
            self.sink.resume(self.history)

    def _read_partial(self, stage: str, *, after: str | None) -> dict | None:
        """The partial checkpoint of ``stage`` if it continues the finished stage ``after`` (collective).

        ``after`` is ``None`` for the crimp's, which continues nothing.
        """
        ck = self.checkpoint_dir
        assert ck is not None
        meta = read_stage_meta(ck, f"{stage}.partial") if self.comm.rank == 0 else None
        meta = self.comm.bcast(meta, root=0)
        if meta is None:
            return None
        if after is None:
            if meta.get("after") is not None:
                self.log.warning("deploy: ignoring the partial checkpoint of stage %s (it follows stage %s)",
                                 stage, meta.get("after"))
                return None
            return dict(meta, stage=stage)
        prev = read_stage_meta(ck, after) if after != "crimp" else None
        after_t = None if prev is None else prev["t"]
        if after == "crimp":  # its record came with the crimped-state file
            after_t = next((r.t_end for r in self.records if r.name == "crimp"), None)
        if meta.get("after") != after or (after_t is not None and meta.get("after_t") is not None
                                         and abs(float(meta["after_t"]) - float(after_t)) > 1e-9):
            self.log.warning("deploy: ignoring the partial checkpoint of stage %s (it does not continue the "
                             "checkpoint of stage %s)", stage, after)
            return None
        return dict(meta, stage=stage)

    # ------------------------------------------------------------ inside a stage
    def _resuming(self, name: str) -> bool:
        """True while a partial checkpoint of stage ``name`` is being resumed (its segment not yet reached)."""
        return self._pending is not None and self._pending["stage"] == name

    def _stage_record(self, name: str) -> StageRecord:
        """The record of a stage starting now, or that of the partial checkpoint being resumed."""
        if self._pending is not None and self._pending["stage"] == name:
            return StageRecord(**self._pending["record"])
        return StageRecord(name=name, t_start=self.t)

    def _enter_segment(self, name: str, t1: float,
                       dt_initial: float | None) -> tuple[int, float, float | None] | None:
        """Start the next segment of stage ``name`` (a call of the stage's stepping, ending at ``t1``).

        Returns ``(segment index, its start time, its first step)``, or
        ``None`` when a resumed run skips it (it had ended before the partial
        checkpoint: ``self.t`` jumps to ``t1``). The segment the partial
        checkpoint was written in continues from its time with the step size
        it had then.
        """
        seg = self._segments[name] = self._segments.get(name, -1) + 1
        t_seg = self.t
        pend = self._pending
        if pend is not None and pend["stage"] == name:
            if seg < pend["segment"]:
                self.t = t1  # this segment had ended before the partial checkpoint
                return None
            if abs(t1 - pend["t1"]) > 1e-9 * max(1.0, abs(t1)):
                raise InputError(f"the partial checkpoint of stage {name!r} ends its segment at t={pend['t1']:.9g} s, "
                                 f"this run at {t1:.9g} s: it was written by other code; delete "
                                 f"{self.checkpoint_dir}/{name}.partial.* to rerun the stage from its start")
            t_seg, self.t, dt_initial = float(pend["t_segment_start"]), float(pend["t"]), float(pend["dt_next"])
            self._pending = None
        return seg, t_seg, dt_initial

    def _after_step(self, name: str, rec: StageRecord, *, t: float, segment: int, t_segment_start: float,
                    t1: float, dt_next: float, wall_s: float, newton: int, timers: dict) -> None:
        """After an accepted step: a partial checkpoint when one is due, and the stop (collective)."""
        ck = self.checkpoint_dir
        save, stop = self._due(partial=ck is not None)
        if ck is not None and (save or stop):
            r = rec.as_dict()
            r["wall_time_s"] += wall_s
            r["newton_iterations"] += newton
            r["timers_s"] = timers
            r["timed_wall_time_s"] += wall_s
            done = [x.name for x in self.records]
            meta = {"t": t, "segment": segment, "t_segment_start": t_segment_start, "t1": t1, "dt_next": dt_next,
                    "record": r, "after": done[-1] if done else None,
                    "after_t": self.records[-1].t_end if self.records else None,
                    "records": [x.as_dict() for x in self.records],
                    "schedule": None if self.schedule is None else self.schedule.as_dict(), "history": self.history}
            self._drop_partials([name])  # the metadata goes first: a half-written checkpoint is never read
            save_stage_checkpoint(ck, f"{name}.partial", self._system, comm=self.comm, meta=meta)
            self._last_partial = time.perf_counter()
        if stop:
            self._stop(f"in stage {name!r}", t)

    def _due(self, *, partial: bool) -> tuple[bool, bool]:
        """(a partial checkpoint is due, the run must stop), agreed by all ranks."""
        now = time.perf_counter()
        flags = np.array([partial and now - self._last_partial >= self.checkpoint_every_s,
                          self.stop_requested or (self.max_wall_time_s is not None
                                                  and now - self.tic >= self.max_wall_time_s)], dtype=np.int32)
        self.comm.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)
        return bool(flags[0]), bool(flags[1])

    def _stop(self, why_stage: str, t: float) -> None:
        """Raise :class:`~contour_fenicsx.errors.RunStopped` (the state at ``t`` is checkpointed, if anywhere)."""
        ck = self.checkpoint_dir
        why = "on request (signal)" if self.stop_requested else f"at the wall-time limit ({self.max_wall_time_s:g} s)"
        where = (f"the state is saved in {ck}; continue with --resume" if ck is not None
                 else "the state is not kept (no checkpoint folder)")
        raise RunStopped(f"deployment stopped {why} {why_stage} at t={t:.6g} s: {where}")

    def _drop_partials(self, names: Iterable[str]) -> None:
        """Remove the partial checkpoints of these stages (collective; the metadata file first)."""
        if self.checkpoint_dir is not None:
            drop_partial_checkpoints(self.checkpoint_dir, names, self.comm)

    def _write_stage_meta(self, name: str, *, system: bool = False) -> None:
        """The checkpoint of a finished stage (collective); the metadata file goes last."""
        if self.checkpoint_dir is None:
            return
        meta = {"t": self.t, "records": [r.as_dict() for r in self.records],
                "schedule": None if self.schedule is None else self.schedule.as_dict(),
                "history": self.history}
        if system:
            save_stage_checkpoint(self.checkpoint_dir, name, self._system, comm=self.comm, meta=meta)
        else:
            if self.comm.rank == 0:
                atomic_write_json(self.checkpoint_dir / f"{name}.json", dict(meta, stage=name, ranks=self.comm.size))
            self.comm.barrier()
