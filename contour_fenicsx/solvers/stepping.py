"""Adaptive load or time stepping with state restore on failure.

A model that can be stepped implements :class:`Steppable`; the
:class:`AdaptiveStepper` drives it from ``t0`` to ``t1`` (time, or a load
factor for statics), cutting the step and restoring the saved state when a
solve fails or the model rejects the result, and growing it when Newton
converges easily. Nothing unconverged is ever committed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.log import get_logger
from contour_fenicsx.solvers.options import SolveReport


class Steppable(Protocol):
    """What :class:`AdaptiveStepper` needs from a model."""

    def snapshot(self) -> Any:
        """Return everything needed to restore the current committed state."""

    def restore(self, snapshot: Any) -> None:
        """Go back to a state returned by :meth:`snapshot`."""

    def step(self, t: float, dt: float) -> SolveReport:
        """Solve for the state at time (or load factor) ``t`` reached with step ``dt``."""

    def check(self, report: SolveReport) -> str | None:
        """After a converged solve: ``None`` to accept, or a reason to reject."""

    def commit(self, t: float, dt: float) -> None:
        """Make the solved state the new committed state (history variables)."""


@dataclass(frozen=True)
class StepperOptions:
    """Step size control.

    Attributes:
        dt_initial: First step (s, or load-factor increment).
        dt_min: Smallest step before giving up.
        dt_max: Largest step.
        grow: Factor applied after an easy step.
        shrink: Factor applied after a failed or rejected step.
        easy_iterations: A converged step with at most this many Newton
            iterations counts as easy.
        max_steps: Safety limit on accepted steps.
        accept_residual: If > 0, a step that Newton did not converge even at
            the smallest step size (or below ``accept_below_dt``) is
            accepted anyway when its final residual is at most this value
            and the model's checks pass: a *forced* step
            (``StepRecord.forced``, logged as a warning). For non-smooth
            problems whose Newton iterates cycle between contact states at
            every step size; 0 (default): such a step is an error.
        accept_below_dt: Steps of at most this size may be forced (with
            ``accept_residual``); 0: only the smallest one before ``dt_min``.
    """

    dt_initial: float
    dt_min: float
    dt_max: float
    grow: float = 1.5
    shrink: float = 0.5
    easy_iterations: int = 5
    max_steps: int = 100000
    accept_residual: float = 0.0
    accept_below_dt: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.accept_residual) and self.accept_residual >= 0):
            raise InputError(f"accept_residual must be >= 0 (0: off), got {self.accept_residual!r}")
        if not (0 < self.dt_min <= self.dt_initial <= self.dt_max):
            raise InputError(
                f"need 0 < dt_min <= dt_initial <= dt_max, got {self.dt_min}, {self.dt_initial}, {self.dt_max}"
            )
        if not (self.grow >= 1.0 and 0.0 < self.shrink < 1.0):
            raise InputError("need grow >= 1 and 0 < shrink < 1")


@dataclass
class StepRecord:
    """One accepted step."""

    t: float
    dt: float
    iterations: int
    residual: float
    cuts: int
    wall_time_s: float
    info: dict = field(default_factory=dict)
    forced: bool = False


class AdaptiveStepper:
    """Drive a :class:`Steppable` model from ``t0`` to ``t1``.

    Args:
        model: The model.
        options: Step size control.
        label: Name used in progress lines and error messages.
        on_step: Called after every accepted step with the record, once
            :attr:`dt` holds the size of the next step (a checkpoint written
            there resumes with the same steps).
    """

    def __init__(
        self,
        model: Steppable,
        options: StepperOptions,
        *,
        label: str = "steps",
        on_step: Callable[[StepRecord], None] | None = None,
    ) -> None:
        self.model = model
        self.options = options
        self.label = label
        self.on_step = on_step
        self.records: list[StepRecord] = []
        self.dt = options.dt_initial
        self.log = get_logger("stepping")

    def run(self, t0: float, t1: float) -> list[StepRecord]:
        """Advance from ``t0`` to ``t1``; return the records of this call.

        Raises:
            ConvergenceError: When the step would have to fall below
                ``dt_min``; the model is left in its last committed state.
        """
        o = self.options
        t = t0
        out: list[StepRecord] = []
        eps = 1e-12 * max(1.0, abs(t1))
        last_report: SolveReport | None = None
        while t < t1 - eps:
            if len(self.records) >= o.max_steps:
                raise ConvergenceError(
                    f"{self.label}: more than {o.max_steps} steps; raise max_steps or dt_min",
                    diagnostics={"t": t},
                )
            dt = min(self.dt, t1 - t)
            if t1 - (t + dt) < 0.05 * dt:  # avoid a sliver of a last step
                dt = t1 - t
            cuts = 0
            forced = False
            while True:
                snap = self.model.snapshot()
                tic = time.perf_counter()
                report = self.model.step(t + dt, dt)
                reason = None
                if not report.converged:
                    reason = f"Newton {report.summary()}"
                else:
                    reason = self.model.check(report)
                if reason is None:
                    break
                smallest = dt * o.shrink < o.dt_min * (1 - 1e-12) or dt <= o.accept_below_dt
                forced = (not report.converged and o.accept_residual > 0 and smallest
                          and report.final_residual <= o.accept_residual and self.model.check(report) is None)
                if forced:
                    self.log.warning(f"{self.label}: t={t + dt:.6g} accepted unconverged at the smallest step "
                                     f"(residual {report.final_residual:.3g} <= {o.accept_residual:.3g}; "
                                     f"{report.summary()})")
                    break
                self.model.restore(snap)
                last_report = report
                cuts += 1
                new_dt = dt * o.shrink
                self.log.info(f"{self.label}: t={t + dt:.6g} rejected ({reason}); dt {dt:.3g} -> {new_dt:.3g}")
                if new_dt < o.dt_min * (1 - 1e-12):
                    raise ConvergenceError(
                        f"{self.label}: step from t={t:.6g} failed down to dt={dt:.3g} < dt_min={o.dt_min:.3g}: "
                        f"{reason}. Try a smaller dt_min, a finer load path, more Newton iterations, "
                        f"or (for contact) a lower penalty or more damping",
                        diagnostics={
                            "t": t,
                            "dt": dt,
                            "reason": reason,
                            "residual_norms": last_report.residual_norms if last_report else [],
                        },
                    )
                dt = new_dt
            self.model.commit(t + dt, dt)
            t = t + dt
            rec = StepRecord(
                t=t, dt=dt, iterations=report.iterations, residual=report.final_residual, cuts=cuts,
                wall_time_s=time.perf_counter() - tic, forced=forced,
            )
            self.records.append(rec)
            out.append(rec)
            if cuts == 0 and report.iterations <= o.easy_iterations:
                self.dt = min(o.dt_max, dt * o.grow)
            elif cuts == 0:
                self.dt = min(o.dt_max, max(dt, self.dt if math.isfinite(self.dt) else dt))
            else:
                self.dt = dt
            if self.on_step is not None:  # after the step size update: the callback may save self.dt
                self.on_step(rec)
        return out
