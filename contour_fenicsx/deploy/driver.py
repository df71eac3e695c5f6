"""The staged release: crimp, settle, approach, constrained blooming, pole release.

:class:`Deployment` builds the device (beams on the merged-hub braid), the
catheter, the wall and the contact laws from
:class:`~contour_fenicsx.deploy.protocol.DeploymentParameters`, runs each
stage with adaptive steps (:class:`~contour_fenicsx.solvers.AdaptiveStepper`
over a :class:`~contour_fenicsx.deploy.system.DeviceSystem`), records the
history row of every accepted step and the figures of each stage
(:class:`StageRecord`), writes a checkpoint after each stage and resumes from
the last one. Output files are written by a sink (see
:mod:`contour_fenicsx.io.deploy_output`); this module writes only the
checkpoints and the crimped-state file.

Geometry: stage 0 (:meth:`Deployment.crimp`) runs in the braid's own frame
(axis ``+y``, hub at the proximal pole); :meth:`Deployment.place` then puts
the crimped state rigidly on the neck axis of the anatomy with the catheter
tip ``APPROACH_MM`` proximal of its release position (positions and triads
rotate, strains do not: :func:`~contour_fenicsx.deploy.state.load_beam_state`).

Release (eq. 15, a time-dependent Dirichlet condition on a shrinking
boundary ``Gamma_D(t)``): the hub follows the pusher's prescribed path until
the pole release, and the crimped part still inside the catheter is held at
its crimped place by the catheter's grip
(:class:`~contour_fenicsx.deploy.grip.CatheterGrip`), which lets each vertex
go as the retracting tip passes it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WALL, WIRE_WIRE, CatheterLumen, ContactOptions, default_laws
from contour_fenicsx.contact.laws import friction_case
from contour_fenicsx.deploy.crimp import CrimpTarget, drive_onto_crimped_shape
from contour_fenicsx.deploy.grip import CatheterGrip
from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.deploy.state import (
    load_beam_state,
    load_stage_checkpoint,
    read_stage_meta,
    save_beam_state,
    save_stage_checkpoint,
)
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters, RigidTransform, build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions
from contour_fenicsx.tags import HUB

#: The stages, in order.
STAGES = ("crimp", "settle", "approach", "blooming", "release")
#: Distance (mm) the catheter and the crimped device travel in the approach stage.
APPROACH_MM = 1.0
#: Clearance (mm) of the catheter tip in front of the crimped device's distal fold.
TIP_CLEARANCE_MM = 0.15
#: Distance (mm) the catheter tip ends behind the hub's final position after the blooming.
TIP_BEHIND_HUB_MM = 1.0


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
        return dataclasses.asdict(self)


@dataclass
class Schedule:
    """Prescribed motions of the release in the anatomy frame (set when the crimped state is placed).

    Attributes:
        axis: Unit neck normal (into the sac): the catheter axis.
        tip_start_mm: Catheter tip, axial coordinate from the catheter's axis point, at placement.
        approach_mm: Travel of catheter and device in the approach stage.
        blooming_hub_mm: Hub travel along the axis during the blooming (the pusher).
        blooming_tip_mm: Tip travel during the blooming (negative: retraction).
        t: Stage name -> (t_start, t_end) of the stages scheduled so far.
    """

    axis: np.ndarray
    tip_start_mm: float
    approach_mm: float
    blooming_hub_mm: float
    blooming_tip_mm: float
    t: dict = field(default_factory=dict)

    def _s(self, stage: str, t: float) -> float:
        t0, t1 = self.t[stage]
        return min(max((t - t0) / (t1 - t0), 0.0), 1.0)

    def hub_displacement(self, t: float) -> np.ndarray:
        """Hub displacement since placement at time ``t`` (mm)."""
        d = 0.0
        if "approach" in self.t:
            d += self.approach_mm * self._s("approach", t)
        if "blooming" in self.t:
            d += self.blooming_hub_mm * self._s("blooming", t)
        return d * self.axis

    def tip(self, t: float) -> float:
        """Catheter tip position (axial coordinate) at time ``t``."""
        z = self.tip_start_mm
        if "approach" in self.t:
            z += self.approach_mm * self._s("approach", t)
        if "blooming" in self.t:
            z += self.blooming_tip_mm * self._s("blooming", t)
        return z

    def as_dict(self) -> dict:
        return {"axis": self.axis.tolist(), "tip_start_mm": self.tip_start_mm, "approach_mm": self.approach_mm,
                "blooming_hub_mm": self.blooming_hub_mm, "blooming_tip_mm": self.blooming_tip_mm,
                "t": {k: list(v) for k, v in self.t.items()}}


class Deployment:
    """One deployment of the braid into an anatomy.

    Args:
        params: Deployment parameters (a preset, possibly changed).
        anatomy: The anatomy (:class:`~contour_fenicsx.anatomy.Anatomy`, with a
            neck); ``None`` for a deployment that only crimps (:meth:`crimp`).
        comm: Communicator.
        checkpoint_dir: Folder of the stage checkpoints (``None``: none written).
        crimped_state: A crimped-state file to import instead of running stage 0.
        sink: Receives ``step(stage, row)`` after every accepted step,
            ``snapshot(stage, t, deployment)`` every ``output_every`` steps and
            at the end of each stage, and ``stage_done(record)`` (output
            writers); optional.
        checkpoint_every_s: Inside a stage, a partial checkpoint of the
            committed state is written when this much wall time has passed
            since the last one (0: after every step); a resumed run continues
            from it with the same steps. Needs ``checkpoint_dir``. In the crimp
            only its settling against the catheter writes them: the drive onto
            the crimped shape runs the beam alone (minutes for the full device)
            and a stop requested during it takes effect at the first settling
            step.
        max_wall_time_s: Stop after the first step that ends this long after
            the start (wall time, s), with a partial checkpoint
            (:class:`~contour_fenicsx.errors.RunStopped`); ``None``: no limit.
            For batch jobs with a time limit: resume in the next job.

    Stopping: :attr:`stop_requested` set to True (the command line does it on
    SIGTERM) stops the run in the same way after the current step.
    """

    def __init__(self, params: DeploymentParameters, anatomy=None, *, comm, checkpoint_dir: Path | None = None,
                 crimped_state: Path | None = None, sink=None, checkpoint_every_s: float = 600.0,
                 max_wall_time_s: float | None = None) -> None:
        self.check_timing(checkpoint_every_s=checkpoint_every_s, max_wall_time_s=max_wall_time_s)
        if anatomy is not None and anatomy.neck is None:
            raise InputError("the deployment needs an anatomy with a neck (neck plane and rim); import the surface "
                             "with `contour-fenicsx anatomy --neck-point ... --neck-normal ...`")
        self.p = params
        self.anatomy = anatomy
        self.comm = comm
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.crimped_state = None if crimped_state is None else Path(crimped_state)
        self.sink = sink
        self.log = get_logger("deploy")
        self.braid_params = BraidParameters(wires_per_layer=params.wires_per_layer,
                                            max_element_length_mm=params.max_element_length_mm,
                                            proximal_zone_half_angle_deg=params.proximal_zone_half_angle_deg)
        self.r_wire = 0.5 * self.braid_params.wire_diameter_mm
        self.case = friction_case(params.friction)
        self.records: list[StageRecord] = []
        self.history: list[dict] = []
        self.t = 0.0
        self.system: DeviceSystem | None = None
        self.wall = None
        self.schedule: Schedule | None = None
        #: Where the pusher lets the hub go (the monitored pole's reference, see :meth:`place`).
        self.hub_release_point: np.ndarray | None = None
        self.tic = time.perf_counter()
        self.checkpoint_every_s = float(checkpoint_every_s)
        self.max_wall_time_s = None if max_wall_time_s is None else float(max_wall_time_s)
        #: Set (e.g. by a SIGTERM handler) to stop after the current step with a partial checkpoint.
        self.stop_requested = False
        self._last_partial = time.perf_counter()
        self._segments: dict[str, int] = {}  # stage -> index of its last _run_stage call
        self._pending: dict | None = None  # the partial checkpoint being resumed (until its segment starts)
        self.size_warning: str | None = None
        if anatomy is not None:
            self.check_sizes()

    # ------------------------------------------------------------------ checks
    @staticmethod
    def check_timing(*, checkpoint_every_s: float, max_wall_time_s: float | None) -> None:
        """Refuse a checkpoint interval or wall-time limit that is not a number of seconds >= 0."""
        for name, v in (("checkpoint_every_s", checkpoint_every_s), ("max_wall_time_s", max_wall_time_s)):
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise InputError(f"{name} (--{name[:-2].replace('_', '-')}) must be a number of seconds >= 0, "
                                 f"got {v!r}")
    def check_sizes(self) -> None:
        """Refuse a release height outside the sac; warn when the device is far too large or small for it."""
        neck = self.anatomy.neck
        n = np.asarray(neck.normal, float)
        dome = float((np.asarray(neck.dome_point, float) - np.asarray(neck.center, float)) @ n)
        room = self.anatomy.axis_room_mm()  # the sac wall ahead of the catheter, on its axis
        if not np.isfinite(room):
            raise InputError("the neck axis (the catheter's path, along the neck normal from the neck centre) does not "
                             "reach the sac wall: check the neck plane and normal of this anatomy")
        depth = min(dome, room)
        h = self.p.release_height_mm
        if not (0.0 <= h < depth - 0.5):
            raise InputError(f"release height {h:g} mm is outside the sac: it must lie between the neck plane (0) and "
                             f"0.5 mm short of the sac wall ahead of the catheter ({depth - 0.5:.2f} mm along the neck "
                             f"normal; the wall is {room:.2f} mm ahead on the axis, the dome {dome:.2f} mm high); "
                             f"change --release-height")
        vol = self.anatomy.summary().get("sac_volume_mm3") or 0.0
        d_eq = (6.0 * vol / math.pi) ** (1.0 / 3.0) if vol > 0 else float("nan")
        D = self.braid_params.device_diameter_mm
        self.size_warning = None
        if math.isfinite(d_eq) and not (0.6 * d_eq <= D <= 1.6 * d_eq):
            self.size_warning = (f"device diameter {D:g} mm vs sac equivalent diameter {d_eq:.2f} mm "
                                 f"(volume {vol:.1f} mm^3): the device is far too "
                                 f"{'large' if D > d_eq else 'small'} for this sac"
                                 + (" (if the surface was in centimetres, import it again with --scale 10)"
                                    if D > d_eq else ""))
            self.log.warning("deploy: %s", self.size_warning)

    # ------------------------------------------------------------------ building
    def _beam(self, bm) -> BeamModel:
        p = self.p
        beam = BeamModel(bm.mesh, BeamSection.circular(self.braid_params.wire_diameter_mm),
                         vertex_tags=bm.vertex_tags, cell_tags=bm.wire_tags, reference_normal=bm.normals,
                         dynamics=NewmarkParameters.from_spectral_radius(0.9),
                         damping=RayleighDamping(alpha_per_s=p.rayleigh_alpha_per_s, beta_s=p.rayleigh_beta_s),
                         max_rotation_increment=0.5,
                         prefix="deploy_beam_")
        beam.set_mode("dynamic")
        return beam

    def _laws(self):
        p = self.p
        laws = default_laws(wire_radius_mm=self.r_wire, mu=p.early_mu)
        laws.scale_penalties(p.wire_wire_penalty_scale, pair_types=[WIRE_WIRE])
        laws.scale_penalties(p.catheter_penalty_scale, pair_types=[WIRE_CATHETER])
        laws.scale_penalties(p.wall_penalty_scale, pair_types=[WIRE_WALL])
        g0 = p.contact_smoothing_wire_radii * self.r_wire
        for k in laws.pair_types():
            laws.set(k, dataclasses.replace(laws[k], smoothing_mm=g0))
        return laws

    def _contact_options(self) -> ContactOptions:
        return ContactOptions(exclusion_ramp_mm=self.p.pole_contact_ramp_mm,
                              geometric_tangent=self.p.contact_geometric_tangent,
                              tangent_chunk=self.p.contact_tangent_chunk)

    def _solver_options(self, beam, *, wall: bool):
        """Newton options of the coupled system (``wall``: the wall is its second unknown)."""
        o = DeviceSystem.options_for(beam)
        return dataclasses.replace(o, atol=self.p.newton_atol_N, rtol=self.p.newton_rtol,
                                   line_search=self.p.newton_line_search,
                                   stagnation_atol=self.p.newton_stagnation_atol_N, break_cycles=True,
                                   extra_iterations=self.p.newton_extra_iterations,
                                   lagged_blocks=(1,) if wall and self.p.wall_tangent_per_step else (),
                                   mumps_ordering=self.p.mumps_ordering)

    @staticmethod
    def _free_model_solvers(model) -> None:
        """Destroy the Newton solvers a beam or wall model made for itself (collective, in a fixed order)."""
        for key in sorted(getattr(model, "_solvers", {})):
            model._solvers.pop(key).destroy()

    def close(self) -> None:
        """Free the PETSc objects of the coupled system and the models (collective).

        Call it on every rank at the end: left to the garbage collector, the
        collective destruction of MUMPS factorizations happens at different
        moments on different ranks (a 2-rank test run died with exit code 15
        in the module after a deployment).
        """
        if self.system is not None:
            self.system.destroy()
            self._free_model_solvers(self.system.beam)
            if self.wall is not None:
                self._free_model_solvers(self.wall)
            self.system = None

    # ------------------------------------------------------------------ stepping
    def _run_stage(self, name: str, t1: float, dt_max: float, *, record: StageRecord,
                   dt_initial: float | None = None, predictor: bool = False,
                   rigid_prediction: bool = False) -> StageRecord:
        """Step the system from ``self.t`` to ``t1``; the figures are added to the stage's ``record`` (the
        caller finishes it).

        ``predictor`` starts each step's Newton solve from the last increment and ``rigid_prediction``
        (with it) from a rigid translation by the hub's increment (:meth:`DeviceSystem.predict`); both hold
        for this call only and are off again when it returns or raises.

        The calls of one stage are its *segments* (the blooming: the pusher's path, then the hold). A run
        resumed from a partial checkpoint skips the segments that had ended before it was written (``self.t``
        jumps to their end) and continues the one it was written in with the step size it had then.
        """
        system = self.system
        rec = record
        seg = self._segments[name] = self._segments.get(name, -1) + 1
        t_seg = self.t
        pend = self._pending
        if pend is not None and pend["stage"] == name:
            if seg < pend["segment"]:
                self.t = t1  # this segment had ended before the partial checkpoint
                return rec
            if abs(t1 - pend["t1"]) > 1e-9 * max(1.0, abs(t1)):
                raise InputError(f"the partial checkpoint of stage {name!r} ends its segment at t={pend['t1']:.9g} s, "
                                 f"this run at {t1:.9g} s: it was written by other code; delete "
                                 f"{self.checkpoint_dir}/{name}.partial.* to rerun the stage from its start")
            t_seg, self.t, dt_initial = float(pend["t_segment_start"]), float(pend["t"]), float(pend["dt_next"])
            self._pending = None
        span = t1 - t_seg
        dt_max = min(dt_max, span)
        opts = StepperOptions(dt_initial=min(dt_initial or dt_max, dt_max), dt_min=min(self.p.dt_min_s, dt_max),
                              dt_max=dt_max, grow=1.5, shrink=0.5, easy_iterations=6,
                              accept_residual=self.p.forced_step_residual_N,
                              accept_below_dt=self.p.forced_step_below_s)
        tic = time.perf_counter()
        n0 = system.newton_iterations
        timers0 = dict(system.timers)
        last_log = [time.perf_counter()]

        def timers() -> dict:  # the stage's timers with this segment's share so far
            return {k: rec.timers_s.get(k, 0.0) + v - timers0.get(k, 0.0) for k, v in system.timers.items()}

        def on_step(r):
            info = system.info(r)
            row = self._history_row(name, info)
            row["forced"] = int(r.forced)
            self.history.append(row)
            rec.steps += 1
            rec.cuts += r.cuts
            rec.forced_steps += int(r.forced)
            if self.sink is not None:
                self.sink.step(name, row)
                if rec.steps % self.p.output_every == 0:
                    self.sink.snapshot(name, r.t, self)
            now = time.perf_counter()
            if now - last_log[0] > 10.0:
                last_log[0] = now
                self.log.info("deploy %s: t=%.4g/%.4g s, %d steps, dt=%.2e, %d Newton its, u_tip=%.3f mm, "
                              "A_contact=%.3g mm^2, penetration %.2e mm", name, r.t, t1, rec.steps, r.dt,
                              r.iterations, row["u_tip_mm"], row["A_contact_mm2"], row["max_penetration_mm"])
            self._after_step(name, rec, t=r.t, segment=seg, t_segment_start=t_seg, t1=t1, dt_next=stepper.dt,
                             wall_s=time.perf_counter() - tic, newton=system.newton_iterations - n0,
                             timers=timers())

        stepper = AdaptiveStepper(system, opts, label=f"deploy {name}", on_step=on_step)
        system.use_predictor = bool(predictor)
        system.rigid_prediction = bool(predictor and rigid_prediction)
        try:
            stepper.run(self.t, t1)
        except ConvergenceError as exc:
            last = (f"the checkpoint of the last finished stage or the last partial checkpoint in "
                    f"{self.checkpoint_dir}" if self.checkpoint_dir is not None
                    else "not kept (no checkpoint folder)")
            raise ConvergenceError(
                f"deployment stage {name!r} diverged at t={system.beam.t:.6g} s: {exc}. The last good state is "
                f"{last}. Try more device damping (rayleigh_alpha_per_s), a larger contact smoothing "
                f"(contact_smoothing_wire_radii) or a smaller dt_min_s", diagnostics=exc.diagnostics) from exc
        finally:
            system.use_predictor = system.rigid_prediction = False
        self.t = t1
        rec.t_end = t1
        rec.newton_iterations += system.newton_iterations - n0
        rec.timers_s = timers()
        elapsed = time.perf_counter() - tic
        rec.wall_time_s += elapsed
        rec.timed_wall_time_s += elapsed
        return rec

    # ------------------------------------------------------------ partial checkpoints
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
            save_stage_checkpoint(ck, f"{name}.partial", self.system, comm=self.comm, meta=meta)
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
        from contour_fenicsx.errors import RunStopped

        ck = self.checkpoint_dir
        why = "on request (signal)" if self.stop_requested else f"at the wall-time limit ({self.max_wall_time_s:g} s)"
        where = (f"the state is saved in {ck}; continue with --resume" if ck is not None
                 else "the state is not kept (no checkpoint folder)")
        raise RunStopped(f"deployment stopped {why} {why_stage} at t={t:.6g} s: {where}")

    def _drop_partials(self, names) -> None:
        """Remove the partial checkpoints of these stages (collective; the metadata file first)."""
        ck = self.checkpoint_dir
        if ck is None:
            return
        if self.comm.rank == 0:
            for n in names:
                (ck / f"{n}.partial.json").unlink(missing_ok=True)
        self.comm.barrier()
        for n in names:
            for f in ck.glob(f"{n}.partial.rank{self.comm.rank}of*.pkl"):
                f.unlink(missing_ok=True)
        self.comm.barrier()

    def _resuming(self, name: str) -> bool:
        """True while a partial checkpoint of stage ``name`` is being resumed (its segment not yet reached)."""
        return self._pending is not None and self._pending["stage"] == name

    def _stage_record(self, name: str) -> StageRecord:
        """The record of a stage starting now, or that of the partial checkpoint being resumed."""
        if self._resuming(name):
            return StageRecord(**self._pending["record"])
        return StageRecord(name=name, t_start=self.t)

    def _finish(self, rec: StageRecord) -> None:
        self.records.append(rec)
        self.log.info("deploy %s done: %d steps (%d cuts), %d Newton its, %.1f s", rec.name, rec.steps, rec.cuts,
                      rec.newton_iterations, rec.wall_time_s)
        if self.sink is not None:
            if self.wall is not None:
                self.sink.snapshot(rec.name, self.t, self)
            self.sink.stage_done(rec)

    def _history_row(self, stage: str, info) -> dict:
        hub = info.hub_position
        ref = self.hub_release_point
        u_tip = float(np.linalg.norm(hub - ref)) if ref is not None else 0.0
        u_ax = float((hub - ref) @ self.schedule.axis) if ref is not None else 0.0
        return {"time_s": info.t, "stage": stage, "A_contact_mm2": info.contact_area_mm2, "u_tip_mm": u_tip,
                "u_tip_axial_mm": u_ax,
                "hub_position_mm": [float(v) for v in hub],
                "active_pairs": info.active_pairs, "kinetic_energy_mJ": info.kinetic_energy_mJ,
                "max_penetration_mm": info.max_penetration_mm, "newton_iterations": info.iterations,
                "dt_s": info.dt, "residual_N": info.residual_N, "wall_contact_force_N": info.wall_contact_force_N,
                "active_wire_wire": info.active_by_type.get(WIRE_WIRE, 0),
                "active_wire_wall": info.active_by_type.get(WIRE_WALL, 0),
                "active_wire_catheter": info.active_by_type.get(WIRE_CATHETER, 0)}

    # ------------------------------------------------------------------ stages
    def crimp(self, path: Path | None) -> dict:
        """Stage 0 in the braid frame: onto the crimped shape, then settling against the catheter, hub held.

        Part one drives every wire along the crimp path onto the crimped
        shape (:mod:`contour_fenicsx.deploy.crimp`; prescribed centrelines,
        solved rotations); part two removes those conditions inside the rigid
        catheter of the preset's radius and lets the wires settle against it
        and against each other with contact (``crimp_settle_time_s``).
        Writes the crimped-state file to ``path`` (``None``: none) and returns
        its metadata (crimp length, hub, axis, crimped shape, stage record).
        """
        p = self.p
        bm = build_braid_mesh(self.braid_params, comm=self.comm, merge_hub=True, with_diagnostics=False)
        beam = self._beam(bm)
        target = CrimpTarget.from_braid(bm, lumen_radius_mm=p.catheter_radius_mm)
        resuming = self._resuming("crimp")
        rec = self._stage_record("crimp")
        wall0 = rec.wall_time_s  # a resumed crimp: the time its run before the partial checkpoint took
        tic = time.perf_counter()
        T = p.crimp_time_s
        if not resuming:
            path_records = drive_onto_crimped_shape(beam, target, t0=0.0, duration=T)
            rec.steps += len(path_records)
            rec.cuts += sum(r.cuts for r in path_records)
            rec.newton_iterations += sum(r.iterations for r in path_records)
            rec.wall_time_s += time.perf_counter() - tic
            self.log.info("deploy crimp: on the crimped shape (length %.2f mm) after %d steps, %d Newton its, "
                          "%.1f s", target.length_mm, rec.steps, rec.newton_iterations, rec.wall_time_s)
        hub, d = target.hub, target.direction
        tip = 1.0 + target.length_mm + TIP_CLEARANCE_MM
        cath = CatheterLumen(hub - d, d, p.catheter_radius_mm, tip, wall_thickness_mm=p.catheter_wall_mm)
        system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=self.r_wire,
                              catheter=cath, laws=self._laws(), hub_path=lambda t: np.zeros(3),
                              catheter_path=lambda t: (p.catheter_radius_mm, tip),
                              max_penetration_mm=p.max_penetration_wire_radii * self.r_wire,
                              solver_options=self._solver_options(beam, wall=False),
                              contact_options=self._contact_options())
        self.system = system
        self.t = T
        # the prescribed centrelines' reactions (the wires held on the crimped shape) fade out over the first
        # half of the settling instead of coming free in its first step
        own = system.owned_vertices_except_hub()
        # resuming, the reactions come back with the state (the fading load is part of the checkpoint)
        reaction = np.zeros((len(own), 3)) if resuming else system.static_residual_beam()[beam.translation_dofs()[own]]
        system.fade_out_reactions(own, reaction, t=T, fade_time_s=0.5 * p.crimp_settle_time_s)
        if resuming:
            self._resume_crimp(self._pending)
        self._run_stage("crimp", T + p.crimp_settle_time_s, p.crimp_settle_time_s / 10,
                        dt_initial=p.crimp_settle_time_s / 100, record=rec, predictor=p.crimp_predictor)
        # the whole stage, building the coupled system included
        rec.wall_time_s = wall0 + time.perf_counter() - tic
        self._finish(rec)
        z = (beam.vertex_positions() - hub) @ d  # the settled length (the wires relax along the lumen too)
        self.crimp_length_mm = self.comm.allreduce(float(z.max(initial=0.0)), op=MPI.MAX)
        meta = {"stage": "crimp", "t": self.t, "crimp_length_mm": self.crimp_length_mm,
                "braid": self.braid_params.as_dict(), "catheter_radius_mm": p.catheter_radius_mm,
                "crimped_shape": target.summary, "hub": hub.tolist(), "axis": d.tolist(),
                "records": [r.as_dict() for r in self.records]}
        if path is not None:
            save_beam_state(path, beam, meta=meta)
        system.destroy()
        self._free_model_solvers(beam)  # the drive onto the crimped shape solved with the beam's own solver
        self.system = None
        return meta

    def _resume_crimp(self, meta: dict) -> None:
        """Restore the crimp's settling from its partial checkpoint (collective; the system is built)."""
        load_stage_checkpoint(self.checkpoint_dir, "crimp.partial", self.system, comm=self.comm)
        self._adopt(meta)
        self.log.info("deploy: resumed inside stage crimp at t=%.6g s (partial checkpoint, %d steps of it done)",
                      self.t, meta["record"]["steps"])

    def place(self, crimped: Path) -> None:
        """Build the placed device, the wall and the coupled system from a crimped-state file.

        The crimped device is put on the neck axis (the neck normal, into the
        sac) with the catheter tip ``APPROACH_MM`` proximal of the release
        position ``neck centre + h n``; the schedule of the stages after it
        follows: the approach moves catheter and device ``APPROACH_MM`` along
        the axis, the blooming retracts the tip to ``TIP_BEHIND_HUB_MM``
        behind the hub's final position (``neck centre +
        hub_final_offset_mm n``) while the pusher drives the hub there.

        The monitored pole ``u_tip`` is the hub (the proximal pole, released
        last): its distance from that final pusher position, which falls to
        zero over the blooming and after the pole release measures how far
        the device moves once free (``u_tip_axial_mm``: the signed component
        along the neck normal, positive into the sac).
        """
        from contour_fenicsx.anatomy import wall_mesh
        from contour_fenicsx.wall.model import WallModel

        p = self.p
        meta = self._peek_meta(crimped)
        bm = build_braid_mesh(self.braid_params, comm=self.comm, merge_hub=True, with_diagnostics=False)
        hub_b = np.asarray(meta["hub"], float)
        d_b = np.asarray(meta["axis"], float)
        neck = self.anatomy.neck
        n = np.asarray(neck.normal, float)
        n = n / np.linalg.norm(n)
        c = np.asarray(neck.center, float)
        rot = RigidTransform.aligning(d_b, n).rotation
        L = float(meta["crimp_length_mm"])
        tip_release = c + p.release_height_mm * n
        tip_start = tip_release - APPROACH_MM * n
        hub_start = tip_start - (L + TIP_CLEARANCE_MM) * n
        bm.transform(RigidTransform(rot, hub_start - rot @ hub_b))
        beam = self._beam(bm)
        load_beam_state(crimped, beam, rotation=rot)
        self.crimp_length_mm = L
        wm = wall_mesh(self.anatomy, self.comm)
        wall = WallModel(wm.mesh, wm.cell_tags, wm.facet_tags)
        wall.start_dynamics()
        self.wall = wall
        axis_point = hub_start - 1.0 * n
        tip0 = float((tip_start - axis_point) @ n)
        hub_final = c + p.hub_final_offset_mm * n
        hub_after_approach = hub_start + APPROACH_MM * n
        tip_final = float((hub_final - axis_point) @ n) - TIP_BEHIND_HUB_MM
        self.schedule = Schedule(axis=n, tip_start_mm=tip0, approach_mm=APPROACH_MM,
                                 blooming_hub_mm=float((hub_final - hub_after_approach) @ n),
                                 blooming_tip_mm=tip_final - (tip0 + APPROACH_MM))
        self.hub_release_point = hub_final
        sched = self.schedule
        cath = CatheterLumen(axis_point, n, p.catheter_radius_mm, tip0, wall_thickness_mm=p.catheter_wall_mm)
        t0 = float(meta.get("t", p.crimp_time_s))
        grip = CatheterGrip(beam, stiffness_N_per_mm=p.grip_stiffness_N_per_mm, ramp_mm=p.grip_ramp_mm,
                            hub_displacement=sched.hub_displacement, exclude=bm.vertex_tags.find(HUB))
        grip.hold(t0)
        system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=self.r_wire,
                              catheter=cath, laws=self._laws(), wall=wall, hub_path=sched.hub_displacement,
                              catheter_path=lambda t: (p.catheter_radius_mm, sched.tip(t)),
                              max_penetration_mm=p.max_penetration_wire_radii * self.r_wire,
                              solver_options=self._solver_options(beam, wall=wall is not None), grip=grip,
                              contact_options=self._contact_options(),
                              max_translation_update_mm=p.max_translation_update_wire_radii * self.r_wire,
                              free_translation_update_mm=p.free_translation_update_wire_radii * self.r_wire,
                              freeze_idle_wall=p.freeze_idle_wall)
        self.system = system
        self.braid = bm
        self.t = t0
        beam.t = t0
        wall.time = t0
        for r in meta.get("records", []):
            if not any(x.name == r["name"] for x in self.records):
                self.records.append(StageRecord(**r))

    def _peek_meta(self, path: Path) -> dict:
        """The crimped-state file's metadata (rank 0 reads, all get it); checks braid and catheter."""
        p = self.p
        if self.comm.rank == 0:
            try:
                with np.load(path, allow_pickle=False) as data:
                    meta = json.loads(bytes(data["meta"]).decode())
            except Exception as exc:  # noqa: BLE001  (any unreadable file is the same input error)
                meta = {"error": f"crimped state {path} cannot be read ({exc}); crimp again (delete it)"}
        else:
            meta = None
        meta = self.comm.bcast(meta, root=0)
        if "error" in meta:
            raise InputError(meta["error"])
        if meta.get("braid") != self.braid_params.as_dict():
            raise InputError(f"crimped state {path} belongs to another braid (wires, resolution); crimp again or "
                             "choose the matching --preset/--wires-per-layer")
        if abs(float(meta.get("catheter_radius_mm", p.catheter_radius_mm)) - p.catheter_radius_mm) > 1e-9:
            raise InputError(f"crimped state {path} was crimped into a {meta['catheter_radius_mm']} mm lumen, this run "
                             f"uses {p.catheter_radius_mm} mm; crimp again or use the matching preset")
        return meta

    def settle(self) -> None:
        """Stage 1: the imported state settles in the catheter while the wall comes to rest."""
        s = self.schedule
        rec = self._stage_record("settle")
        t1 = rec.t_start + self.p.settle_time_s
        s.t["settle"] = (rec.t_start, t1)
        self._run_stage("settle", t1, self.p.settle_time_s / 4, record=rec, predictor=self.p.settle_predictor)
        self._finish(rec)

    def approach(self) -> None:
        """Stage 2: catheter and device move along the neck axis until the tip is at the release height."""
        s = self.schedule
        T = self.p.approach_time_s
        rec = self._stage_record("approach")
        s.t["approach"] = (rec.t_start, rec.t_start + T)
        self._run_stage("approach", rec.t_start + T, self.p.axial_step_mm * 10 * T / s.approach_mm, record=rec,
                        predictor=self.p.approach_predictor, rigid_prediction=True)
        self._finish(rec)

    def blooming(self) -> None:
        """Stage 3: sheath retraction while the hub follows the pusher's path (eq. 15), then a hold.

        After the path the hub stays held at its final position for
        ``hold_time_s``, so that the pole release starts from a device at
        rest rather than one still driven (measured: a two-rank blooming
        ended with a static residual of 1.55 N, and the release's first step
        failed at every step size).
        """
        s = self.schedule
        T = self.p.blooming_time_s
        rec = self._stage_record("blooming")
        t0 = rec.t_start
        s.t["blooming"] = (t0, t0 + T)
        travel = abs(s.blooming_hub_mm - s.blooming_tip_mm)  # tip travel relative to the device
        self._run_stage("blooming", t0 + T, self.p.axial_step_mm * T / travel,
                        dt_initial=0.1 * self.p.axial_step_mm * T / travel, record=rec,
                        predictor=self.p.blooming_predictor)
        if self.p.hold_time_s > 0:
            # the pusher stops at its final position; the device comes to rest with the hub held
            H = self.p.hold_time_s
            self._run_stage("blooming", t0 + T + H, 0.25 * H, dt_initial=0.005 * H, record=rec)
            self.log.info("deploy blooming: held %.3g s at the final pusher position, static residual %.2e N",
                          H, self.system.equilibrium_residual())
        self._finish(rec)

    def _release_hub(self, *, t: float | None = None) -> None:
        """Let the pusher go of the hub from time ``t`` (default: now), gradually over ``hub_release_time_s``."""
        p = self.p
        t = self.t if t is None else t
        self.schedule.t["release"] = (t, t + p.hub_release_time_s)
        self.system.release_hub(t=t, fade_time_s=p.hub_release_time_s)

    def _release_laws(self) -> None:
        """The pole release's contact laws: the case's friction on wire-wire and wire-wall pairs."""
        self.system.laws.apply_case(self.case, pair_types=[WIRE_WIRE, WIRE_WALL])

    def release(self) -> None:
        """Stage 4: the hub condition is removed; the case's friction; settle to equilibrium.

        Runs ``release_time_s``, then more of it while the kinetic energy is
        above ``kinetic_energy_tol_mJ`` or the static residual
        (:meth:`DeviceSystem.equilibrium_residual`) above
        ``equilibrium_residual_tol_N``, up to ``max_release_time_s``. Both are
        needed: with the device's strong viscous regularization a device still
        creeping towards its seat has little kinetic energy (measured on the
        2 x 4 braid: 5e-9 mJ while the static residual was 6.7e-3 N and the
        hub still moved 0.4 mm per pseudo-second).
        """
        p = self.p
        system = self.system
        rec = self._stage_record("release")
        t_start = rec.t_start
        if not self._resuming("release"):  # (a resumed release has its hub freed and laws set by run())
            self._release_hub()
            self._release_laws()
        # (no predictor: Newton from the committed state; the last increment is the pusher's, a poor guess
        # once the hub is free, and a run resumed from the blooming checkpoint must take the same path)
        if self.case.added_damping:
            system.beam.set_damping(RayleighDamping(alpha_per_s=p.rayleigh_alpha_per_s * p.d1_damping_factor,
                                                    beta_s=p.rayleigh_beta_s))
        dt = p.release_time_s * p.release_max_step_fraction
        self._run_stage("release", t_start + p.release_time_s, dt, dt_initial=p.release_time_s / 200, record=rec)

        def settling() -> bool:  # (not evaluated while segments a resumed run skips are passed over)
            return self._resuming("release") or (system.kinetic_energy() > p.kinetic_energy_tol_mJ
                                                 or system.equilibrium_residual() > p.equilibrium_residual_tol_N)

        while self.t < t_start + p.max_release_time_s - 1e-12 and settling():
            extra = min(p.release_time_s, t_start + p.max_release_time_s - self.t)
            self._run_stage("release", self.t + extra, dt, record=rec)
        self._finish(rec)

    # ------------------------------------------------------------------ driver
    def run(self, *, resume: bool = False, stop_after: str | None = None) -> dict:
        """Run (or resume) the stages; return the metrics (:func:`~contour_fenicsx.deploy.metrics.deployment_metrics`).

        ``stop_after``: the last stage to run (``None``: all); the metrics
        then describe the state after it (``"stopped_after"``), and a later
        ``resume=True`` run continues from its checkpoint.
        """
        if stop_after is not None and stop_after not in STAGES:
            raise InputError(f"stop_after must be one of {', '.join(STAGES)}, got {stop_after!r}")
        if self.anatomy is None:
            raise InputError("Deployment.run needs an anatomy (only crimp() works without one)")
        ck = self.checkpoint_dir
        done = set()
        if resume:
            if ck is None:
                raise InputError("resume needs the checkpoint folder of the earlier run")
            done = {s for s in STAGES if read_stage_meta(ck, s) is not None}
        crimp_file = self.crimped_state
        if crimp_file is None:
            crimp_file = (ck / "crimped_state.npz") if ck is not None else None
            if crimp_file is None:
                raise InputError("Deployment.run needs a checkpoint folder or a crimped-state file")
            if not ("crimp" in done and crimp_file.is_file()):
                done = set()  # nothing after a missing crimp can be trusted
                pend = self._read_partial("crimp", after=None) if resume else None
                self._drop_partials(STAGES if pend is None else STAGES[1:])
                self._pending = pend
                self.crimp(crimp_file)
                self._write_stage_meta("crimp")
                self._drop_partials(["crimp"])
                if self._due(partial=False)[1]:
                    self._stop("after the crimp", self.t)
        imported = False
        if self.crimped_state is not None and ck is not None and "crimp" not in done:
            # the imported state becomes this run's stage 0 (a later --resume needs no --crimped-state)
            from contour_fenicsx.io.results import atomic_write_bytes

            if self.comm.rank == 0:
                ck.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(ck / "crimped_state.npz", self.crimped_state.read_bytes())
            self.comm.barrier()
            self._drop_partials(["crimp"])  # a crimp of this folder's own, stopped half-way, is replaced
            crimp_file, imported = ck / "crimped_state.npz", True
        self.place(crimp_file)
        if imported:
            self._write_stage_meta("crimp")
        last = max((STAGES.index(s) for s in done if s != "crimp"), default=0)
        final = STAGES.index(stop_after) if stop_after is not None else len(STAGES) - 1
        pend = None
        if resume and last + 1 <= final:  # (a run told to stop before that stage leaves its partial alone)
            pend = self._read_partial(STAGES[last + 1], after=STAGES[last])
        if pend is not None:
            # the partial checkpoint holds the whole state, records and history: the finished stage's own
            # state files are not read (a run carried elsewhere needs only the newest state)
            self._load_checkpoint(f"{pend['stage']}.partial", pend)
            self._pending = pend
        elif last > 0:
            self._load_checkpoint(STAGES[last], read_stage_meta(ck, STAGES[last]))
        elif "crimp" in done:  # resumed after the crimp alone: its history rows
            self.history = list(read_stage_meta(ck, "crimp").get("history", []))
            if self.sink is not None:
                self.sink.resume(self.history)
        for k, name in enumerate(STAGES[1:], start=1):
            if k <= last or k > final:
                continue
            getattr(self, name)()
            if ck is not None:
                self._write_stage_meta(name, system=True)
                self._drop_partials(STAGES[k:])  # its own, and stale ones of later stages
        from contour_fenicsx.deploy.metrics import deployment_metrics

        m = deployment_metrics(self)
        m["stopped_after"] = STAGES[max(final, last)]
        return m

    def _load_checkpoint(self, name: str, meta: dict) -> None:
        """Restore the state, schedule, records and history of a stage or partial checkpoint (collective)."""
        ck = self.checkpoint_dir
        stage = name.split(".")[0]
        self.schedule.t = {k: tuple(v) for k, v in meta["schedule"]["t"].items()}
        if stage == "release":  # the freed hub's fading load is part of the state restored below
            self._release_hub(t=float(meta["schedule"]["t"].get("release", [meta["t"]])[0]))
            self._release_laws()
        load_stage_checkpoint(ck, name, self.system, comm=self.comm)
        self._adopt(meta)
        if name == stage:
            self.log.info("deploy: resumed after stage %s at t=%.6g s", name, self.t)
        else:
            self.log.info("deploy: resumed inside stage %s at t=%.6g s (partial checkpoint, %d steps of it done)",
                          stage, self.t, meta["record"]["steps"])

    def _adopt(self, meta: dict) -> None:
        """Take the time, records and history of a loaded checkpoint; set the system to its time."""
        self.t = float(meta["t"])
        self.records = [StageRecord(**r) for r in meta["records"]]
        self.history = list(meta.get("history", []))
        self.system.beam.t = self.t
        if self.wall is not None:
            self.wall.time = self.t
        self.system.prepare(self.t, float(self.history[-1]["dt_s"]) if self.history else 1e-3)
        self.system.catheter.commit()
        if self.sink is not None:
            self.sink.resume(self.history)

    def _read_partial(self, stage: str, *, after: str | None) -> dict | None:
        """The partial checkpoint of ``stage`` if it continues the finished stage ``after`` (``None``: the
        crimp's, which continues nothing) (collective).
        """
        meta = read_stage_meta(self.checkpoint_dir, f"{stage}.partial") if self.comm.rank == 0 else None
        meta = self.comm.bcast(meta, root=0)
        if meta is None:
            return None
        if after is None:
            if meta.get("after") is not None:
                self.log.warning("deploy: ignoring the partial checkpoint of stage %s (it follows stage %s)",
                                 stage, meta.get("after"))
                return None
            return dict(meta, stage=stage)
        prev = read_stage_meta(self.checkpoint_dir, after) if after != "crimp" else None
        after_t = None if prev is None else prev["t"]
        if after == "crimp":  # its record came with the crimped-state file
            after_t = next((r.t_end for r in self.records if r.name == "crimp"), None)
        if meta.get("after") != after or (after_t is not None and meta.get("after_t") is not None
                                         and abs(float(meta["after_t"]) - float(after_t)) > 1e-9):
            self.log.warning("deploy: ignoring the partial checkpoint of stage %s (it does not continue the "
                             "checkpoint of stage %s)", stage, after)
            return None
        return dict(meta, stage=stage)

    def _write_stage_meta(self, name: str, *, system: bool = False) -> None:
        """The checkpoint of a finished stage (collective); the metadata file goes last."""
        if self.checkpoint_dir is None:
            return
        meta = {"t": self.t, "records": [r.as_dict() for r in self.records],
                "schedule": None if self.schedule is None else self.schedule.as_dict(),
                "history": self.history}
        if system:
            save_stage_checkpoint(self.checkpoint_dir, name, self.system, comm=self.comm, meta=meta)
        else:
            from contour_fenicsx.io.results import atomic_write_json

            if self.comm.rank == 0:
                atomic_write_json(self.checkpoint_dir / f"{name}.json", dict(meta, stage=name, ranks=self.comm.size))
            self.comm.barrier()
