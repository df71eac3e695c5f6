"""The wire model: a geometrically exact beam on a 1D mesh in 3D.

:class:`BeamModel` holds the unknown ``w = (u, dtheta)`` (one blocked
6-component Lagrange field: total centreline displacement and the spatial
rotation increment since the last committed step), the committed triads and
curvatures at the quadrature points, loads and boundary conditions, and
builds the residual/Jacobian forms of :mod:`contour_fenicsx.forms.beam` for
statics or Newmark dynamics. It implements the ``Steppable`` protocol of
:class:`~contour_fenicsx.solvers.AdaptiveStepper` (``snapshot``, ``restore``,
``step``, ``check``, ``commit``), so load and time stepping cut the step and
restore the state on failure.

Commit and reset. After a converged step, :meth:`BeamModel.commit` stores
``Lambda = R(dtheta) Lambda_n`` and ``K - K_0`` at the quadrature points (and
the nodal rotations used by follower loads and prescribed rotations), updates
velocities and accelerations in dynamics, and sets ``dtheta = 0``; ``u``
keeps the total displacement. Between commits ``dtheta`` must stay below
``max_rotation_increment`` (checked; the stepper cuts the step otherwise), so
the rotation formulas only ever see small increments while the total rotation
may grow without bound.

The class is built in layers, one module each: :mod:`~contour_fenicsx.beam.core`
(unknowns, committed fields, vertex maps), :mod:`~contour_fenicsx.beam.loads`
(loads and conditions), :mod:`~contour_fenicsx.beam.equations` (forms, solver,
one step), :mod:`~contour_fenicsx.beam.state` (commit, snapshot, restore) and
this module (the drivers and the outputs).
"""

from __future__ import annotations

from typing import Any

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from contour_fenicsx.beam.core import Amplitude, NewmarkParameters, RayleighDamping, VertexSelection, ramp
from contour_fenicsx.beam.fields import flatten
from contour_fenicsx.beam.state import BeamCommittedState, BeamSnapshot
from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.forms import beam as fb
from contour_fenicsx.solvers import JIT_WAIT, AdaptiveStepper, SolveReport, StepperOptions, StepRecord

__all__ = [
    "Amplitude",
    "BeamModel",
    "BeamSnapshot",
    "NewmarkParameters",
    "RayleighDamping",
    "VertexSelection",
    "ramp",
]


class BeamModel(BeamCommittedState):
    """Geometrically exact beams on a dolfinx 1D mesh in 3D.

    Args:
        mesh: Mesh of the wires (``tdim = 1``, ``gdim = 3``); it is the
            stress-free reference configuration.
        section: Section stiffness and inertia (``BeamSection.circular(d)``).
        vertex_tags: Tags of vertices (dim 0) for loads and conditions.
        cell_tags: Tags of cells (dim 1) for distributed loads.
        reference_normal: The reference director ``d2`` (orthogonal to the
            tangent; it is projected if not): an array with one row per
            local geometry node (the rows of ``mesh.geometry.x``), a vector
            ``Function`` on the mesh, or ``f(x) -> (3, n)``. Default: a fixed
            axis projected onto the normal plane (fine for round sections,
            required for anisotropic ones).
        degree: Polynomial degree of ``(u, dtheta)``: 1 (reduced integration,
            one Gauss point per cell) or 2 (two Gauss points). Default: the
            mesh geometry degree.
        dynamics: Newmark parameters; ``None`` builds statics only.
        damping: Rayleigh damping for dynamics.
        solver_options: Newton/linear solver options (tolerances default to
            the section's force scale, see :meth:`default_solver_options`).
        max_rotation_increment: Largest accepted ``|dtheta|`` per step (rad).
        prefix: PETSc options prefix of this model's solvers.
    """

    # ----------------------------------------------------------- drivers
    def set_mode(self, mode: str) -> None:
        """``"static"`` (equilibrium, velocities zero at commit) or ``"dynamic"`` (Newmark)."""
        if mode == "dynamic" and self.dynamics is None:
            raise InputError("dynamic mode needs BeamModel(..., dynamics=NewmarkParameters())")
        if mode not in ("static", "dynamic"):
            raise InputError(f"mode must be 'static' or 'dynamic', got {mode!r}")
        self.mode = mode

    def solve_step(self, t: float) -> SolveReport:
        """One checked step from the committed state to ``t``; commits it.

        Raises:
            ConvergenceError: Newton failed or the step was rejected; the
                model is restored to its committed state.
        """
        dt = t - self.t
        snap = self.snapshot()
        report = self.step(t, dt)
        reason = None if report.converged else f"Newton {report.summary()}"
        if reason is None:
            reason = self.check(report)
        if reason is not None:
            self.restore(snap)
            raise ConvergenceError(
                f"beam step to t={t:.6g} (from t={self.t:.6g}) failed: {reason}. Try smaller steps "
                f"(solve_path with a smaller dt_initial/dt_min), more Newton iterations, or check that "
                f"every wire is held against rigid motion (a clamp or prescribed motion)",
                diagnostics={"t": t, "residual_norms": report.residual_norms, "reason": reason},
            )
        self.commit(t, dt)
        return report

    def solve_path(self, t1: float, options: StepperOptions | None = None, **kwargs: Any) -> list[StepRecord]:
        """Advance from the committed time/load factor to ``t1`` with adaptive steps.

        ``options`` default: 10 initial steps, down to 1e-4 of the range.
        Extra keyword arguments go to :class:`AdaptiveStepper`.
        """
        span = t1 - self.t
        if not span > 0:
            raise InputError(f"solve_path: t1={t1} must exceed the committed t={self.t}")
        if options is None:
            options = StepperOptions(dt_initial=span / 10, dt_min=span * 1e-4, dt_max=span / 2)
        stepper = AdaptiveStepper(self, options, label=kwargs.pop("label", "beam"), **kwargs)
        return stepper.run(self.t, t1)

    # ----------------------------------------------------------- outputs
    def strain_energy(self) -> float:
        """Strain energy (N mm) of the current state, summed over ranks."""
        if self._energy_form is None:
            self._energy_form = dolfinx.fem.form(self.strain_energy_density() * self.dx, jit_options=JIT_WAIT)
        local = dolfinx.fem.assemble_scalar(self._energy_form)
        return self.comm.allreduce(local, op=MPI.SUM)

    def kinetic_energy(self, *, translation_velocity: np.ndarray | None = None) -> float:
        """Kinetic energy (N mm) of the committed velocities (dynamics only).

        ``translation_velocity``: another velocity of the centreline,
        ``(n_local_nodes, 3)`` in mm/s (for example an increment over its
        step); its kinetic energy is the translational part ``1/2 rho A v.v``
        (the rotational inertia of a wire is smaller by its radius squared).
        """
        if self.dynamics is None:
            return 0.0
        vec3 = lambda f: ufl.as_vector([f[i] for i in range(3)])  # noqa: E731
        if translation_velocity is not None:
            if getattr(self, "_kinetic_form_v", None) is None:
                self._v_other = dolfinx.fem.Function(self.V, name="velocity")
                v = vec3(self._v_other)
                self._kinetic_form_v = dolfinx.fem.form(0.5 * self._rhoA * ufl.dot(v, v) * self.dx_inertia,
                                                         jit_options=JIT_WAIT)
            a = self._v_other.x.array.reshape(-1, 6)
            a[:, :3] = translation_velocity
            a[:, 3:] = 0.0
            return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._kinetic_form_v), op=MPI.SUM)
        if getattr(self, "_kinetic_form", None) is None:
            dens = fb.kinetic_energy_density(vec3(self.v_n), self._rhoA, self.W_n.function, self._rhoJ)
            self._kinetic_form = dolfinx.fem.form(dens * self.dx_inertia, jit_options=JIT_WAIT)
        return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._kinetic_form), op=MPI.SUM)

    def stress_resultants(self) -> tuple[np.ndarray, np.ndarray]:
        """Spatial force ``n`` (N) and moment ``m`` (N mm) at the stiffness quadrature points.

        Returns:
            ``(n, m)``, ``(cells, points, 3)`` each (local cells, owned first).
        """
        if self._stress_expr is None:
            G, K, Lam = self.strains()
            N, M = fb.material_stress_resultants(G, K, self.C_N, self.C_M, self.Gamma_p.function, self.K_p.function,
                                                 self.C_NM)
            self._stress_expr = self.Lambda_n.expression(flatten(Lam * N, Lam * M))
        vals = self.Lambda_n.evaluate(self._stress_expr)
        vals = vals.reshape(vals.shape[0], vals.shape[1], 6)
        return vals[..., :3], vals[..., 3:]

    def residual_array(self, mode: str | None = None) -> np.ndarray:
        """The residual vector (owned entries) at the current unknown, without boundary rows."""
        F, _ = self.forms(mode)
        key = f"_res_form_{mode or self.mode}"
        if getattr(self, key, None) is None:
            setattr(self, key, dolfinx.fem.form(F, jit_options=JIT_WAIT))
        prepared = self.t
        self._update_loads(prepared)
        b = dolfinx.fem.assemble_vector(getattr(self, key))
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        return b.array[: self.n_nodes_owned * 6].copy()
