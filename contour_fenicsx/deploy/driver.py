"""The staged release: crimp, settle, approach, constrained blooming, pole release.

:class:`Deployment` builds the device (beams on the merged-hub braid), the
catheter, the wall and the contact laws from
:class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` and runs the
stages in order (:meth:`Deployment.run`), resuming from the last checkpoint
when asked. The parts:

* the stages' physics: :mod:`contour_fenicsx.deploy.stages`;
* the checkpoints and what a resumed run starts from:
  :mod:`contour_fenicsx.deploy.resume`;
* the solver, stepper and contact settings of the parameters:
  :mod:`contour_fenicsx.deploy.options`.

Output files are written by a sink (see :mod:`contour_fenicsx.io.deploy_output`);
the deployment writes only the checkpoints and the crimped-state file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from contour_fenicsx.contact.laws import friction_case
from contour_fenicsx.deploy.crimp_cache import CrimpCache
from contour_fenicsx.deploy.metrics import deployment_metrics
from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.deploy.resume import STAGES, StageRecord, check_timing
from contour_fenicsx.deploy.stages import (
    APPROACH_MM,
    TIP_BEHIND_HUB_MM,
    TIP_CLEARANCE_MM,
    Schedule,
    StagePhysics,
    free_model_solvers,
)
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import InputError
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters

__all__ = ["APPROACH_MM", "STAGES", "TIP_BEHIND_HUB_MM", "TIP_CLEARANCE_MM", "Deployment", "Schedule", "StageRecord"]


class Deployment(StagePhysics):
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
            the crimped shape runs the beam alone and a stop requested during
            it takes effect at the first settling step.
        max_wall_time_s: Stop after the first step that ends this long after
            the start (wall time, s), with a partial checkpoint
            (:class:`~contour_fenicsx.errors.RunStopped`); ``None``: no limit.
            For batch jobs with a time limit: resume in the next job.
        crimp_cache: Reuse the crimped state of an earlier run with the same
            braid, crimp parameters and code from this cache, and store this
            run's crimp there (:mod:`~contour_fenicsx.deploy.crimp_cache`);
            ``None``: crimp unless ``crimped_state`` is given.

    Stopping: :attr:`stop_requested` set to True (the command line does it on
    SIGTERM) stops the run in the same way after the current step.
    """

    def __init__(self, params: DeploymentParameters, anatomy: Any = None, *, comm: Any,
                 checkpoint_dir: Path | None = None, crimped_state: Path | None = None, sink: Any = None,
                 checkpoint_every_s: float = 600.0, max_wall_time_s: float | None = None,
                 crimp_cache: CrimpCache | None = None) -> None:
        super().__init__(comm=comm, checkpoint_dir=checkpoint_dir, crimped_state=crimped_state,
                         checkpoint_every_s=checkpoint_every_s, max_wall_time_s=max_wall_time_s)
        self.p = params
        self.anatomy = anatomy
        self.sink = sink
        self.log = get_logger("deploy")
        self.braid_params = BraidParameters(wires_per_layer=params.wires_per_layer,
                                            max_element_length_mm=params.max_element_length_mm,
                                            proximal_zone_half_angle_deg=params.proximal_zone_half_angle_deg)
        self.r_wire = 0.5 * self.braid_params.wire_diameter_mm
        self.case = friction_case(params.friction)
        self.system: DeviceSystem | None = None
        self.wall = None
        self.schedule: Schedule | None = None
        #: Where the pusher lets the hub go (the monitored pole's reference, see :meth:`place`).
        self.hub_release_point: np.ndarray | None = None
        self.size_warning: str | None = None
        self.crimp_cache = crimp_cache
        #: Whether the crimped state came from :attr:`crimp_cache` (set by :meth:`run`).
        self.crimp_from_cache = False
        if anatomy is not None:
            self.check_sizes()

    # ------------------------------------------------------------------ checks
    @staticmethod
    def check_timing(*, checkpoint_every_s: float, max_wall_time_s: float | None) -> None:
        """Refuse a checkpoint interval or wall-time limit that is not a number of seconds >= 0."""
        check_timing(checkpoint_every_s=checkpoint_every_s, max_wall_time_s=max_wall_time_s)

    def check_sizes(self) -> None:
        """Refuse parameters that contradict the anatomy; warn when the device is far too large or small for it.

        The refusals: :meth:`~contour_fenicsx.deploy.protocol.DeploymentParameters.check_against` (release
        height, catheter and parent vessel, crossing resolution).
        """
        self.p.check_against(self.anatomy, self.braid_params)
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

    def close(self) -> None:
        """Free the PETSc objects of the coupled system and the models (collective).

        Call it on every rank at the end: left to the garbage collector, the
        collective destruction of MUMPS factorizations happens at different
        moments on different ranks.
        """
        if self.system is not None:
            self.system.destroy()
            free_model_solvers(self.system.beam)
            if self.wall is not None:
                free_model_solvers(self.wall)
            self.system = None

    # ------------------------------------------------------------------ the sequence
    def run(self, *, resume: bool = False, stop_after: str | None = None) -> dict:
        """Run (or resume) the stages; return the metrics (:func:`~contour_fenicsx.deploy.metrics.deployment_metrics`).

        Args:
            resume: Continue from the checkpoints in ``checkpoint_dir`` (the
                newest partial checkpoint, else the last finished stage).
            stop_after: The last stage to run (``None``: all); the metrics
                then describe the state after it (``"stopped_after"``), and a
                later ``resume=True`` run continues from its checkpoint.

        Returns:
            The metrics of the state reached.
        """
        if stop_after is not None and stop_after not in STAGES:
            raise InputError(f"stop_after must be one of {', '.join(STAGES)}, got {stop_after!r}")
        if self.anatomy is None:
            raise InputError("Deployment.run needs an anatomy (only crimp() works without one)")
        done = self._finished_stages(resume)
        cache_key = self._look_up_crimp(done)
        crimp_file = self._crimp_file()
        if self.crimped_state is None and not ("crimp" in done and crimp_file.is_file()):
            done = set()  # nothing after a missing crimp can be trusted
            self._begin_crimp(resume=resume)
            self.crimp(crimp_file)
            self._crimp_finished()
            if cache_key is not None and self.crimp_cache is not None and self.comm.rank == 0:
                self.crimp_cache.store(cache_key, crimp_file)
        imported = self._import_crimped_state(done)
        self.place(imported or crimp_file)
        if imported is not None:
            self._write_stage_meta("crimp")
        final = STAGES.index(stop_after) if stop_after is not None else len(STAGES) - 1
        last = self._restore_latest(done, resume=resume, final=final)
        stages: dict[str, Callable[[], None]] = {"settle": self.settle, "approach": self.approach,
                                                 "blooming": self.blooming, "release": self.release}
        for k, name in enumerate(STAGES[1:], start=1):
            if last < k <= final:
                stages[name]()
                self._stage_finished(name)
        m = deployment_metrics(self)
        m["stopped_after"] = STAGES[max(final, last)]
        m["crimped_state_from_cache"] = self.crimp_from_cache
        return m

    def _look_up_crimp(self, done: set[str]) -> str | None:
        """Take the crimped state from the cache when it has this run's; return the cache key (collective).

        ``None`` when no cache is used: a crimped state was given, or this run's own crimp is done.
        """
        if self.crimp_cache is None or self.crimped_state is not None:
            return None
        if "crimp" in done and self.checkpoint_dir is not None and self._crimp_file().is_file():
            return None
        key = self.crimp_cache.key(self.p, self.braid_params)
        hit = self.crimp_cache.lookup(key) if self.comm.rank == 0 else None
        hit = self.comm.bcast(hit, root=0)
        if hit is not None:
            self.crimped_state = Path(hit)
            self.crimp_from_cache = True
            self.log.info("deploy: crimped state from the cache, %s (the crimp of this braid, catheter and code "
                          "was done before; --no-crimp-cache to crimp again)", hit)
        return key
