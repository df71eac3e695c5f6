"""The physics of the deployment's stages: crimp, placement, settle, approach, blooming, pole release.

Geometry: stage 0 (:meth:`StagePhysics.crimp`) runs in the braid's own frame
(axis ``+y``, hub at the proximal pole); :meth:`StagePhysics.place` then puts
the crimped state rigidly on the neck axis of the anatomy with the catheter
tip ``APPROACH_MM`` proximal of its release position (positions and triads
rotate, strains do not: :func:`~contour_fenicsx.deploy.crimp.load_beam_state`).

Release (eq. 15, a time-dependent Dirichlet condition on a shrinking
boundary ``Gamma_D(t)``): the hub follows the pusher's prescribed path until
the pole release, and the crimped part still inside the catheter is held at
its crimped place by the catheter's grip
(:class:`~contour_fenicsx.deploy.grip.CatheterGrip`), which lets each vertex
go as the retracting tip passes it.

Each stage runs with adaptive steps (:class:`~contour_fenicsx.solvers.AdaptiveStepper`
over the :class:`~contour_fenicsx.deploy.system.DeviceSystem`), records the
history row of every accepted step and the figures of the stage
(:class:`~contour_fenicsx.deploy.resume.StageRecord`); its progress is a bar on
rank 0's terminal or a log line every ``PROGRESS_EVERY_S`` seconds
(:class:`~contour_fenicsx.progress.StageProgress`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from contour_fenicsx.anatomy import wall_mesh
from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WALL, WIRE_WIRE, CatheterLumen
from contour_fenicsx.contact.laws import FrictionCase
from contour_fenicsx.deploy.crimp import (
    CrimpTarget,
    drive_onto_crimped_shape,
    load_beam_state,
    read_crimped_state_meta,
    save_beam_state,
)
from contour_fenicsx.deploy.equilibrium import EquilibriumCriterion
from contour_fenicsx.deploy.grip import CatheterGrip
from contour_fenicsx.deploy.options import (
    contact_laws,
    contact_options,
    crimp_solver_options,
    solver_options,
    stepper_options,
)
from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.deploy.resume import CheckpointedRun, StageRecord
from contour_fenicsx.deploy.system import DeviceSystem, StepInfo
from contour_fenicsx.deploy.wire_material import WireMonitor, attach_wire_material
from contour_fenicsx.errors import ConvergenceError
from contour_fenicsx.meshes.braid import BraidParameters, RigidTransform, build_braid_mesh
from contour_fenicsx.progress import StageProgress
from contour_fenicsx.solvers import AdaptiveStepper, SolverOptions
from contour_fenicsx.tags import HUB
from contour_fenicsx.wall.model import WallModel

#: Distance (mm) the catheter and the crimped device travel in the approach stage.
APPROACH_MM = 1.0
#: Clearance (mm) of the catheter tip in front of the crimped device's distal fold.
TIP_CLEARANCE_MM = 0.15
#: Distance (mm) the catheter tip ends behind the hub's final position after the blooming.
TIP_BEHIND_HUB_MM = 1.0
#: Seconds of wall time between two progress lines of a stage.
PROGRESS_EVERY_S = 10.0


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
        return float(min(max((t - t0) / (t1 - t0), 0.0), 1.0))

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
        """JSON-friendly values (for the checkpoints)."""
        return {"axis": self.axis.tolist(), "tip_start_mm": self.tip_start_mm, "approach_mm": self.approach_mm,
                "blooming_hub_mm": self.blooming_hub_mm, "blooming_tip_mm": self.blooming_tip_mm,
                "t": {k: list(v) for k, v in self.t.items()}}


def device_beam(params: DeploymentParameters, bm: Any, *, wire_diameter_mm: float) -> BeamModel:
    """The wire model of a deployment on a (merged-hub) braid mesh: dynamic, with the device damping.

    The wires' material is ``params.wire_material``
    (:func:`~contour_fenicsx.deploy.wire_material.attach_wire_material`: superelastic Nitinol by default).

    Args:
        params: The deployment parameters (Rayleigh damping, wire material).
        bm: The braid mesh (``build_braid_mesh(..., merge_hub=True)``).
        wire_diameter_mm: The wire diameter.

    Returns:
        The beam model, in dynamic mode.
    """
    beam = BeamModel(bm.mesh, BeamSection.circular(wire_diameter_mm),
                     vertex_tags=bm.vertex_tags, cell_tags=bm.wire_tags, reference_normal=bm.normals,
                     dynamics=NewmarkParameters.from_spectral_radius(0.9),
                     damping=RayleighDamping(alpha_per_s=params.rayleigh_alpha_per_s, beta_s=params.rayleigh_beta_s),
                     max_rotation_increment=0.5,
                     prefix="deploy_beam_")
    attach_wire_material(beam, params.wire_material, wire_diameter_mm=wire_diameter_mm)
    beam.set_mode("dynamic")
    return beam


def free_model_solvers(model: Any) -> None:
    """Destroy the Newton solvers a beam or wall model made for itself (collective, in a fixed order)."""
    for key in sorted(getattr(model, "_solvers", {})):
        model._solvers.pop(key).destroy()


class StagePhysics(CheckpointedRun):
    """The stages of a deployment (the middle layer of :class:`~contour_fenicsx.deploy.driver.Deployment`)."""

    anatomy: Any
    braid_params: BraidParameters
    r_wire: float
    case: FrictionCase
    hub_release_point: np.ndarray | None
    crimp_length_mm: float
    braid: Any
    #: The wires' martensite fraction and strain (built with the beam, :meth:`_beam`).
    wire_monitor: WireMonitor
    #: The progress of the stage under way (:meth:`_stage_progress`).
    _progress: StageProgress | None = None

    # ------------------------------------------------------------------ building
    def _beam(self, bm: Any) -> BeamModel:
        beam = device_beam(self.p, bm, wire_diameter_mm=self.braid_params.wire_diameter_mm)
        self.wire_monitor = WireMonitor(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, centre=bm.centre,
                                        axis=bm.axis, wire_radius_mm=self.r_wire)
        return beam

    def _device_system(self, beam: BeamModel, bm: Any, *, catheter: CatheterLumen, wall: Any,
                       hub_path: Callable[[float], np.ndarray], catheter_path: Callable[[float], tuple],
                       options: SolverOptions | None = None, **kw: Any) -> DeviceSystem:
        p = self.p
        if options is None:
            options = solver_options(p, beam.default_solver_options(), wall=wall is not None)
        return DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=self.r_wire,
                            catheter=catheter, laws=contact_laws(p, wire_radius_mm=self.r_wire), wall=wall,
                            hub_path=hub_path, catheter_path=catheter_path,
                            max_penetration_mm=p.max_penetration_wire_radii * self.r_wire,
                            solver_options=options, contact_options=contact_options(p),
                            pole_tie_stiffness_N_per_mm=p.distal_pole_tie_stiffness_N_per_mm if p.distal_pole_tie
                            else 0.0, **kw)

    # ------------------------------------------------------------------ stepping
    def _stage_progress(self, name: str, t0: float, t1: float) -> StageProgress:
        """The progress of stage ``name`` from ``t0`` to at least ``t1``, begun by its first segment."""
        bar = self._progress
        if bar is not None and bar.name == f"deploy {name}":
            bar.extend(t1)
            return bar
        self._close_progress()
        self._progress = StageProgress(f"deploy {name}", t0, t1, comm=self.comm, every_s=PROGRESS_EVERY_S,
                                       logger=self.log)
        return self._progress

    def _close_progress(self) -> None:
        if self._progress is not None:
            self._progress.close()
            self._progress = None

    def _run_stage(self, name: str, t1: float, dt_max: float, *, record: StageRecord,
                   dt_initial: float | None = None, predictor: bool = False,
                   rigid_prediction: bool = False) -> StageRecord:
        """Step the system from ``self.t`` to ``t1``: one *segment* of the stage.

        The figures are added to the stage's ``record`` (the caller finishes it).

        ``predictor`` starts each step's Newton solve from the last increment and ``rigid_prediction``
        (with it) from a rigid translation by the hub's increment (:meth:`DeviceSystem.predict`); both hold
        for this call only and are off again when it returns or raises. A resumed run skips the segments
        that had ended before its partial checkpoint (:meth:`_enter_segment`).
        """
        system = self._system
        rec = record
        entry = self._enter_segment(name, t1, dt_initial)
        if entry is None:
            return rec
        seg, t_seg, dt_initial = entry
        span = t1 - t_seg
        dt_max = min(dt_max, span)
        opts = stepper_options(self.p, dt_max=dt_max, dt_initial=dt_initial)
        tic = time.perf_counter()
        n0 = system.newton_iterations
        timers0 = dict(system.timers)
        progress = self._stage_progress(name, rec.t_start, t1)

        def timers() -> dict:  # the stage's timers with this segment's share so far
            return {k: rec.timers_s.get(k, 0.0) + v - timers0.get(k, 0.0) for k, v in system.timers.items()}

        def on_step(r: Any) -> None:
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
            progress.update(r.t, rec.steps, rec.newton_iterations + system.newton_iterations - n0, line=lambda: (
                f"deploy {name}: t={r.t:.4g}/{t1:.4g} s, {rec.steps} steps, dt={r.dt:.2e}, {r.iterations} Newton "
                f"its, u_tip={row['u_tip_mm']:.3f} mm, A_contact={row['A_contact_mm2']:.3g} mm^2, penetration "
                f"{row['max_penetration_mm']:.2e} mm"))
            self._after_step(name, rec, t=r.t, segment=seg, t_segment_start=t_seg, t1=t1, dt_next=stepper.dt,
                             wall_s=time.perf_counter() - tic, newton=system.newton_iterations - n0,
                             timers=timers())

        stepper = AdaptiveStepper(system, opts, label=f"deploy {name}", on_step=on_step)
        system.use_predictor = bool(predictor)
        system.rigid_prediction = bool(predictor and rigid_prediction)
        try:
            stepper.run(self.t, t1)
        except ConvergenceError as exc:
            self._close_progress()
            last = (f"the checkpoint of the last finished stage or the last partial checkpoint in "
                    f"{self.checkpoint_dir}" if self.checkpoint_dir is not None
                    else "not kept (no checkpoint folder)")
            raise ConvergenceError(
                f"deployment stage {name!r} diverged at t={system.beam.t:.6g} s: {exc}. The last good state is "
                f"{last}. Try more device damping (rayleigh_alpha_per_s), a larger contact smoothing "
                f"(contact_smoothing_wire_radii) or a smaller dt_min_s", diagnostics=exc.diagnostics) from exc
        except BaseException:  # stopped (a partial checkpoint), interrupted: the bar ends before the message
            self._close_progress()
            raise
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

    def _finish(self, rec: StageRecord) -> None:
        self._close_progress()
        self.records.append(rec)
        self.log.info("deploy %s done: %d steps (%d cuts), %d Newton its, %.1f s", rec.name, rec.steps, rec.cuts,
                      rec.newton_iterations, rec.wall_time_s)
        if self.sink is not None:
            if self.wall is not None:
                self.sink.snapshot(rec.name, self.t, self)
            self.sink.stage_done(rec)

    def _history_row(self, stage: str, info: StepInfo) -> dict:
        hub = info.hub_position
        ref = self.hub_release_point
        u_tip = float(np.linalg.norm(hub - ref)) if ref is not None else 0.0
        u_ax = float((hub - ref) @ self._schedule().axis) if ref is not None else 0.0
        return {"time_s": info.t, "stage": stage, "A_contact_mm2": info.contact_area_mm2, "u_tip_mm": u_tip,
                "u_tip_axial_mm": u_ax,
                "hub_position_mm": [float(v) for v in hub],
                "active_pairs": info.active_pairs, "kinetic_energy_mJ": info.kinetic_energy_mJ,
                "max_penetration_mm": info.max_penetration_mm, "newton_iterations": info.iterations,
                "dt_s": info.dt, "residual_N": info.residual_N, "wall_contact_force_N": info.wall_contact_force_N,
                "active_wire_wire": info.active_by_type.get(WIRE_WIRE, 0),
                "active_wire_wall": info.active_by_type.get(WIRE_WALL, 0),
                "active_wire_catheter": info.active_by_type.get(WIRE_CATHETER, 0),
                **self.wire_monitor.maxima()}

    # ------------------------------------------------------------------ stages
    def crimp(self, path: Path | None) -> dict:
        """Stage 0 in the braid frame: onto the crimped shape, then settling against the catheter, hub held.

        Part one drives every wire along the crimp path onto the crimped
        shape (:mod:`contour_fenicsx.deploy.crimp`; prescribed centrelines,
        solved rotations); part two removes those conditions inside the rigid
        catheter of the preset's radius and lets the wires settle against it
        and against each other with contact (``crimp_settle_time_s``).

        Args:
            path: Where to write the crimped-state file (``None``: nowhere).

        Returns:
            Its metadata (crimp length, hub, axis, crimped shape, stage record).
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
        progress = self._stage_progress("crimp", rec.t_start, T + p.crimp_settle_time_s)
        if not resuming:
            done = [0, 0]  # the path's steps and Newton iterations so far

            def path_step(r: Any) -> None:
                done[0] += 1
                done[1] += r.iterations
                progress.update(r.t, rec.steps + done[0], rec.newton_iterations + done[1])

            try:
                path_records = drive_onto_crimped_shape(beam, target, t0=0.0, duration=T, on_step=path_step)
            except BaseException:
                self._close_progress()
                raise
            rec.steps += len(path_records)
            rec.cuts += sum(r.cuts for r in path_records)
            rec.newton_iterations += sum(r.iterations for r in path_records)
            rec.wall_time_s += time.perf_counter() - tic
            self.log.info("deploy crimp: on the crimped shape (length %.2f mm) after %d steps, %d Newton its, "
                          "%.1f s", target.length_mm, rec.steps, rec.newton_iterations, rec.wall_time_s)
        hub, d = target.hub, target.direction
        tip = 1.0 + target.length_mm + TIP_CLEARANCE_MM
        cath = CatheterLumen((hub - d).tolist(), d.tolist(), p.catheter_radius_mm, tip,
                             wall_thickness_mm=p.catheter_wall_mm)
        system = self._device_system(beam, bm, catheter=cath, wall=None, hub_path=lambda t: np.zeros(3),
                                     catheter_path=lambda t: (p.catheter_radius_mm, tip),
                                     options=crimp_solver_options(p, beam.default_solver_options()))
        self.system = system
        self.t = T
        # the prescribed centrelines' reactions (the wires held on the crimped shape) fade out over the first
        # half of the settling instead of coming free in its first step
        own = system.owned_vertices_except_hub()
        # resuming, the reactions come back with the state (the fading load is part of the checkpoint)
        reaction = np.zeros((len(own), 3)) if resuming else system.static_residual_beam()[beam.translation_dofs()[own]]
        system.fade_out_reactions(own, reaction, t=T, fade_time_s=0.5 * p.crimp_settle_time_s)
        if resuming:
            assert self._pending is not None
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
                "wire_material": p.wire_material,
                "records": [r.as_dict() for r in self.records]}
        if path is not None:
            save_beam_state(path, beam, meta=meta)
        system.destroy()
        free_model_solvers(beam)  # the drive onto the crimped shape solved with the beam's own solver
        self.system = None
        return meta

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

        Args:
            crimped: The crimped-state file.
        """
        p = self.p
        meta = read_crimped_state_meta(crimped, self.comm, braid=self.braid_params.as_dict(),
                                       catheter_radius_mm=p.catheter_radius_mm, wire_material=p.wire_material)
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
        sched = Schedule(axis=n, tip_start_mm=tip0, approach_mm=APPROACH_MM,
                         blooming_hub_mm=float((hub_final - hub_after_approach) @ n),
                         blooming_tip_mm=tip_final - (tip0 + APPROACH_MM))
        self.schedule = sched
        self.hub_release_point = hub_final
        cath = CatheterLumen(axis_point.tolist(), n.tolist(), p.catheter_radius_mm, tip0,
                             wall_thickness_mm=p.catheter_wall_mm)
        t0 = float(meta.get("t", p.crimp_time_s))
        grip = CatheterGrip(beam, stiffness_N_per_mm=p.grip_stiffness_N_per_mm, ramp_mm=p.grip_ramp_mm,
                            hub_displacement=sched.hub_displacement, exclude=bm.vertex_tags.find(HUB))
        grip.hold(t0)
        system = self._device_system(beam, bm, catheter=cath, wall=wall, hub_path=sched.hub_displacement,
                                     catheter_path=lambda t: (p.catheter_radius_mm, sched.tip(t)), grip=grip,
                                     max_translation_update_mm=p.max_translation_update_wire_radii * self.r_wire,
                                     free_translation_update_mm=p.free_translation_update_wire_radii * self.r_wire,
                                     translation_cap=p.translation_cap,
                                     freeze_idle_wall=p.freeze_idle_wall)
        self.system = system
        self.braid = bm
        self.t = t0
        beam.t = t0
        wall.time = t0
        for r in meta.get("records", []):
            if not any(x.name == r["name"] for x in self.records):
                self.records.append(StageRecord(**r))

    def _schedule(self) -> Schedule:
        if not isinstance(self.schedule, Schedule):
            raise RuntimeError("the deployment is not placed in the anatomy (place() first)")
        return self.schedule

    def settle(self) -> None:
        """Stage 1: the imported state settles in the catheter while the wall comes to rest."""
        s = self._schedule()
        rec = self._stage_record("settle")
        t1 = rec.t_start + self.p.settle_time_s
        s.t["settle"] = (rec.t_start, t1)
        self._run_stage("settle", t1, self.p.settle_time_s / 4, record=rec, predictor=self.p.settle_predictor)
        self._finish(rec)

    def approach(self) -> None:
        """Stage 2: catheter and device move along the neck axis until the tip is at the release height."""
        s = self._schedule()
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
        rest rather than one still driven.
        """
        s = self._schedule()
        T = self.p.blooming_time_s
        rec = self._stage_record("blooming")
        t0 = rec.t_start
        s.t["blooming"] = (t0, t0 + T)
        travel = abs(s.blooming_hub_mm - s.blooming_tip_mm)  # tip travel relative to the device
        self._stage_progress("blooming", t0, t0 + T + max(self.p.hold_time_s, 0.0))  # (the path and the hold)
        self._run_stage("blooming", t0 + T, self.p.axial_step_mm * T / travel,
                        dt_initial=0.1 * self.p.axial_step_mm * T / travel, record=rec,
                        predictor=self.p.blooming_predictor)
        if self.p.hold_time_s > 0:
            # the pusher stops at its final position; the device comes to rest with the hub held
            H = self.p.hold_time_s
            self._run_stage("blooming", t0 + T + H, 0.25 * H, dt_initial=0.005 * H, record=rec)
            self.log.info("deploy blooming: held %.3g s at the final pusher position, static residual %.2e N",
                          H, self._system.equilibrium_residual())
        self._finish(rec)

    def _release_hub(self, *, t: float | None = None) -> None:
        """Let the pusher go of the hub from time ``t`` (default: now), gradually over ``hub_release_time_s``."""
        p = self.p
        t = self.t if t is None else t
        self._schedule().t["release"] = (t, t + p.hub_release_time_s)
        self._system.release_hub(t=t, fade_time_s=p.hub_release_time_s)

    def _release_laws(self) -> None:
        """The pole release's contact laws: the case's friction on wire-wire and wire-wall pairs."""
        self._system.laws.apply_case(self.case, pair_types=[WIRE_WIRE, WIRE_WALL])

    def _prepare_restore(self, stage: str, meta: dict) -> None:
        """A checkpoint inside or after the release: the freed hub's fading load is part of the state."""
        if stage == "release":
            self._release_hub(t=float(meta["schedule"]["t"].get("release", [meta["t"]])[0]))
            self._release_laws()

    def release(self) -> None:
        """Stage 4: the hub condition is removed; the case's friction; settle to equilibrium.

        Runs ``release_time_s``, then more of it while the device is not in
        equilibrium (:mod:`~contour_fenicsx.deploy.equilibrium`: local and net
        force balance, kinetic energy, pole drift over the last period), up to
        ``max_release_time_s`` (times ``d1_damping_factor`` in the ``d1``
        cases: the damping sets the pseudo-time scale of the creep). The
        kinetic energy alone is not enough: with the device's strong viscous
        regularization a device still creeping towards its seat has little of it.
        """
        p = self.p
        system = self._system
        rec = self._stage_record("release")
        t_start = rec.t_start
        if not self._resuming("release"):  # (a resumed release has its hub freed and laws set on restoring)
            self._release_hub()
            self._release_laws()
        # (no predictor: Newton from the committed state; the last increment is the pusher's, a poor guess
        # once the hub is free, and a run resumed from the blooming checkpoint must take the same path)
        if self.case.added_damping:
            system.beam.set_damping(RayleighDamping(alpha_per_s=p.rayleigh_alpha_per_s * p.d1_damping_factor,
                                                    beta_s=p.rayleigh_beta_s))
        dt = p.release_time_s * p.release_max_step_fraction
        self._run_stage("release", t_start + p.release_time_s, dt, dt_initial=p.release_time_s / 200, record=rec)

        criterion = EquilibriumCriterion.from_parameters(p)

        def settling() -> bool:  # (not evaluated while segments a resumed run skips are passed over)
            if self._resuming("release"):
                return True
            check = system.equilibrium(criterion, history=self.history)
            if not check.met:
                self.log.info("deploy release: t=%.4g s, not yet in equilibrium: %s", self.t, check.describe_failing())
            return not check.met

        longest = p.release_limit_s()
        while self.t < t_start + longest - 1e-12 and settling():
            extra = min(p.release_time_s, t_start + longest - self.t)
            self._run_stage("release", self.t + extra, dt, record=rec)
        self._finish(rec)
