"""Running the stages of the release; in this version stage 0, the crimp.

:class:`Deployment` builds the device (beams on the merged-hub braid), the
catheter and the contact laws from :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters`,
runs a stage with adaptive steps (:class:`~contour_fenicsx.solvers.AdaptiveStepper`
over a :class:`~contour_fenicsx.deploy.system.DeviceSystem`), records the
history row of every accepted step and the figures of the stage
(:class:`StageRecord`), and passes both to an optional output sink.

Stage 0 (:meth:`Deployment.crimp`) runs in the braid's own frame (axis
``+y``, hub at the proximal pole) and writes the crimped-state file, which
loads onto the braid after any rigid placement
(:func:`~contour_fenicsx.deploy.state.load_beam_state`). The stages after it
(settle, approach, blooming, pole release) are not here yet: the implicit
release after the crimp is measured in docs/deploy.md.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WALL, WIRE_WIRE, CatheterLumen, default_laws
from contour_fenicsx.deploy.crimp import CrimpTarget, drive_onto_crimped_shape
from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.deploy.state import save_beam_state
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import ConvergenceError
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions

#: Clearance (mm) of the catheter tip in front of the crimped device's distal fold.
TIP_CLEARANCE_MM = 0.15


@dataclass
class StageRecord:
    """Time span, steps and Newton iterations of one stage."""

    name: str
    t_start: float
    t_end: float = 0.0
    steps: int = 0
    cuts: int = 0
    newton_iterations: int = 0
    wall_time_s: float = 0.0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class Deployment:
    """The stages of one deployment of the braid (this version: stage 0, :meth:`crimp`).

    Args:
        params: Deployment parameters (a preset, possibly changed).
        comm: Communicator.
        sink: Receives ``step(stage, row)`` after every accepted step and
            ``stage_done(record)`` at the end of a stage (output writers); optional.
    """

    def __init__(self, params: DeploymentParameters, *, comm, sink=None) -> None:
        self.p = params
        self.comm = comm
        self.sink = sink
        self.log = get_logger("deploy")
        self.braid_params = BraidParameters(wires_per_layer=params.wires_per_layer,
                                            max_element_length_mm=params.max_element_length_mm,
                                            proximal_zone_half_angle_deg=params.proximal_zone_half_angle_deg)
        self.r_wire = 0.5 * self.braid_params.wire_diameter_mm
        self.records: list[StageRecord] = []
        self.history: list[dict] = []
        self.t = 0.0
        self.system: DeviceSystem | None = None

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

    def _solver_options(self, beam):
        o = DeviceSystem.options_for(beam)
        return dataclasses.replace(o, atol=self.p.newton_atol_N, rtol=self.p.newton_rtol)

    # ------------------------------------------------------------------ stepping
    def _run_stage(self, name: str, t1: float, dt_max: float, *, dt_initial: float | None = None,
                   record: StageRecord | None = None) -> StageRecord:
        """Step the system from ``self.t`` to ``t1``; the figures go into ``record`` (appended to
        :attr:`records` and reported to the sink) or, if given, are added to it (the caller finishes it)."""
        system = self.system
        rec = record if record is not None else StageRecord(name=name, t_start=self.t)
        span = t1 - self.t
        dt_max = min(dt_max, span)
        opts = StepperOptions(dt_initial=min(dt_initial or dt_max, dt_max), dt_min=min(self.p.dt_min_s, dt_max),
                              dt_max=dt_max, grow=1.5, shrink=0.5, easy_iterations=6)
        tic = time.perf_counter()
        n0 = system.newton_iterations
        last_log = [time.perf_counter()]

        def on_step(r):
            info = system.info(r)
            row = self._history_row(name, info)
            self.history.append(row)
            rec.steps += 1
            rec.cuts += r.cuts
            if self.sink is not None:
                self.sink.step(name, row)
            now = time.perf_counter()
            if now - last_log[0] > 10.0:
                last_log[0] = now
                self.log.info("deploy %s: t=%.4g/%.4g, %d steps, dt=%.2e, %d Newton its, A_contact=%.3g mm^2, "
                              "penetration %.2e mm", name, r.t, t1, rec.steps, r.dt, r.iterations,
                              row["A_contact_mm2"], row["max_penetration_mm"])

        stepper = AdaptiveStepper(system, opts, label=f"deploy {name}", on_step=on_step)
        try:
            stepper.run(self.t, t1)
        except ConvergenceError as exc:
            raise ConvergenceError(
                f"deployment stage {name!r} diverged at t={system.beam.t:.6g} s: {exc}. Try more device damping "
                f"(rayleigh_alpha_per_s), a larger contact smoothing (contact_smoothing_wire_radii) or a smaller "
                f"dt_min_s", diagnostics=exc.diagnostics) from exc
        self.t = t1
        rec.t_end = t1
        rec.newton_iterations += system.newton_iterations - n0
        rec.wall_time_s += time.perf_counter() - tic
        if record is None:
            self._finish(rec)
        return rec

    def _finish(self, rec: StageRecord) -> None:
        self.records.append(rec)
        self.log.info("deploy %s done: %d steps (%d cuts), %d Newton its, %.1f s", rec.name, rec.steps, rec.cuts,
                      rec.newton_iterations, rec.wall_time_s)
        if self.sink is not None:
            self.sink.stage_done(rec)

    def _history_row(self, stage: str, info) -> dict:
        return {"time_s": info.t, "stage": stage, "A_contact_mm2": info.contact_area_mm2,
                "hub_position_mm": [float(v) for v in info.hub_position],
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
        rec = StageRecord(name="crimp", t_start=0.0)
        tic = time.perf_counter()
        T = p.crimp_time_s
        path_records = drive_onto_crimped_shape(beam, target, t0=0.0, duration=T)
        rec.steps += len(path_records)
        rec.cuts += sum(r.cuts for r in path_records)
        rec.newton_iterations += sum(r.iterations for r in path_records)
        rec.wall_time_s += time.perf_counter() - tic
        self.log.info("deploy crimp: on the crimped shape (length %.2f mm) after %d steps, %d Newton its, %.1f s",
                      target.length_mm, rec.steps, rec.newton_iterations, rec.wall_time_s)
        hub, d = target.hub, target.direction
        tip = 1.0 + target.length_mm + TIP_CLEARANCE_MM
        cath = CatheterLumen(hub - d, d, p.catheter_radius_mm, tip, wall_thickness_mm=p.catheter_wall_mm)
        system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=self.r_wire,
                              catheter=cath, laws=self._laws(), hub_path=lambda t: np.zeros(3),
                              catheter_path=lambda t: (p.catheter_radius_mm, tip),
                              max_penetration_mm=p.max_penetration_wire_radii * self.r_wire,
                              solver_options=self._solver_options(beam))
        self.system = system
        self.t = T
        self._run_stage("crimp", T + p.crimp_settle_time_s, p.crimp_settle_time_s / 10,
                        dt_initial=p.crimp_settle_time_s / 100, record=rec)
        rec.wall_time_s = time.perf_counter() - tic  # the whole stage, building the coupled system included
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
        self.system = None
        return meta
