"""The equations of :class:`~contour_fenicsx.beam.BeamModel`: residual and Jacobian forms, Newton solver, step.

The static residual is the variation of the strain energy (eq. 8) minus the
work of the loads; dynamics adds Newmark inertia and Rayleigh damping on
Newmark-consistent strain rates. The forms depend on the load and condition
*sets*; their values are set by :meth:`BeamEquations.prepare` before a solve.
"""

from __future__ import annotations

import math

import numpy as np
import ufl
from mpi4py import MPI
from ufl.core.expr import Expr

from contour_fenicsx.beam.fields import flatten
from contour_fenicsx.beam.loads import BeamLoading
from contour_fenicsx.errors import InputError
from contour_fenicsx.forms import beam as fb
from contour_fenicsx.forms.dynamics import newmark_acceleration, newmark_velocity
from contour_fenicsx.solvers import NonlinearSolver, SolveReport, SolverOptions


class BeamEquations(BeamLoading):
    """Forms, solver and one step of a beam model (a layer of :class:`~contour_fenicsx.beam.BeamModel`)."""

    # ----------------------------------------------------------------- forms
    def strains(self) -> tuple[Expr, Expr, Expr]:
        """``(Gamma, K - K_0, Lambda)`` at the current unknown (UFL)."""
        u, th = fb.split_unknown(self.w)
        return fb.beam_strains(u, th, self.t0, self.Lambda_n.function, self.kappa_n.function)

    def strain_energy_density(self) -> Expr:
        """Eq. 8 integrand at the current unknown (UFL)."""
        G, K, _ = self.strains()
        return fb.strain_energy_density(G, K, self.C_N, self.C_M, self.Gamma_p.function, self.K_p.function, self.C_NM)

    def _static_residual(self):
        w, v = self.w, self._v
        u, th = fb.split_unknown(w)
        du, dth = fb.split_unknown(v)
        F = ufl.derivative(self.strain_energy_density() * self.dx, w, v)
        F -= ufl.dot(self._q, du) * self.dx
        pf, pl = self._p_fixed, self._p_follow
        force = ufl.as_vector([pf[i] for i in range(3)]) + fb.follower(th, ufl.as_vector([pl[i] for i in range(3)]))
        moment = ufl.as_vector([pf[i] for i in range(3, 6)]) + fb.follower(
            th, ufl.as_vector([pl[i] for i in range(3, 6)]))
        self._load_tags = self._load_vertex_tags()
        dP = ufl.Measure("dP", domain=self.mesh, subdomain_data=self._load_tags)
        F -= fb.point_load_work(th, du, dth, force, moment) * dP(1)
        return F

    def _dynamic_terms(self):
        """Inertia, mass- and stiffness-proportional damping (UFL), plus the commit expressions."""
        p = self.dynamics
        w, v = self.w, self._v
        u, th = fb.split_unknown(w)
        du, dth = fb.split_unknown(v)
        vec3 = lambda f: ufl.as_vector([f[i] for i in range(3)])  # noqa: E731
        acc = newmark_acceleration(u - vec3(self.u_n), vec3(self.v_n), vec3(self.a_n), self._dt, p.beta)
        vel = newmark_velocity(acc, vec3(self.v_n), vec3(self.a_n), self._dt, p.gamma)
        LnM = self.Lambda_nM.function
        A, W = fb.rotational_newmark(th, LnM, self.W_n.function, self.A_n.function, self._dt, p.beta, p.gamma)
        LamM = fb.current_triad(th, LnM)
        F = fb.inertia_work(acc, vel, self._rhoA, LamM, A, W, self._rhoJ, self._alpha, th, du, dth) * self.dx_inertia
        G, K, _ = self.strains()
        rf = {k: f.function for k, f in self._rate_fields.items()}
        Gdd = newmark_acceleration(G - rf["Gamma_n"], rf["Gdot_n"], rf["Gddot_n"], self._dt, p.beta)
        Gd = newmark_velocity(Gdd, rf["Gdot_n"], rf["Gddot_n"], self._dt, p.gamma)
        Kdd = newmark_acceleration(K - self.kappa_n.function, rf["Kdot_n"], rf["Kddot_n"], self._dt, p.beta)
        Kd = newmark_velocity(Kdd, rf["Kdot_n"], rf["Kddot_n"], self._dt, p.gamma)
        dG = ufl.derivative(G, w, v)
        dK = ufl.derivative(K, w, v)
        # stiffness-proportional damping with the section's elastic stiffness (constant): an inelastic law that
        # replaces C_N, C_M by its tangent (superelastic wires) leaves the damping operator, and so the consistency
        # of the Jacobian, as it is; for an elastic section it is the same stiffness
        C_N0, C_M0 = ufl.as_vector(self._C_N_const), ufl.as_vector(self._C_M_const)
        F += fb.strain_rate_damping_work(self._beta_R, C_N0, C_M0, Gd, Kd, dG, dK) * self.dx
        self._dyn_exprs = {"inertia": flatten(LamM, A, W), "rates": flatten(G, Gd, Gdd, Kd, Kdd), "vel": vel}
        return F

    def forms(self, mode: str | None = None) -> tuple[ufl.Form, ufl.Form]:
        """Residual and Jacobian ``(F, J)`` (UFL) for ``"static"`` or ``"dynamic"``.

        The forms depend on the current load and condition *sets* (not
        values); adding a load or condition rebuilds them.
        """
        mode = mode or self.mode
        if mode not in ("static", "dynamic"):
            raise InputError(f"mode must be 'static' or 'dynamic', got {mode!r}")
        if mode == "dynamic" and self.dynamics is None:
            raise InputError("dynamic mode needs BeamModel(..., dynamics=NewmarkParameters())")
        if mode not in self._forms:
            F = self._static_residual()
            if mode == "dynamic":
                F = F + self._dynamic_terms()
            J = ufl.derivative(F, self.w, self._dw)
            self._forms[mode] = (F, J)
        return self._forms[mode]

    def default_solver_options(self) -> SolverOptions:
        """Newton options scaled to this model.

        PETSc's LU with RCM ordering on a blocked (BAIJ, 6x6) matrix, the
        cheapest in ``benchmarks/bench_beam.py`` (MUMPS in parallel).
        ``rtol = 1e-9``; ``atol = 1e-15 (EA + max(EI, GJ) / h_min) sqrt(n_dofs)``,
        near the residual's round-off floor (measured 1e-16 to 2e-15 of that
        scale); and ``update_atol = 1e-12 L sqrt(n_dofs)`` with ``L`` the size
        of the mesh: slender wires (EA L^2/EI ~ 1e7) reach the residual floor
        long before ``rtol`` of a small step, while their Newton updates drop
        to ~1e-15 L (measured), so the update test ends such solves cleanly.
        """
        s = self.section
        scale = s.EA_N + max(s.C_M) / self.h_min
        n = 6 * self.V.dofmap.index_map.size_global
        return SolverOptions(linear_solver="lu", ordering="rcm", matrix_type="baij",
                             atol=1e-15 * scale * math.sqrt(n), rtol=1e-9,
                             update_atol=1e-12 * self.size * math.sqrt(n), max_iterations=25,
                             line_search="basic")

    def solver(self, mode: str | None = None) -> NonlinearSolver:
        """The (cached) Newton solver of this model alone."""
        mode = mode or self.mode
        if mode not in self._solvers:
            F, J = self.forms(mode)
            opts = self._options or self.default_solver_options()
            self._solvers[mode] = NonlinearSolver(
                F, self.w, J=[[J]], bcs=self.bcs, contributions=self.contributions(), options=opts,
                prefix=f"{self.prefix}{mode}_",
            )
        return self._solvers[mode]

    # --------------------------------------------------------------- stepping
    def prepare(self, t: float, dt: float) -> None:
        """Set loads, condition values and the time step for the state at ``t``.

        Call before any solve (the model's own or a coupled one).
        """
        if self.mode == "dynamic":
            if not dt > 0:
                raise InputError(f"dynamic step needs dt > 0, got {dt}")
            self._dt.value = float(dt)  # type: ignore[assignment]  # the setter takes any array-like
        _ = self.bcs
        self._update_loads(t)
        self._update_bc_values(t)

    def step(self, t: float, dt: float) -> SolveReport:
        """Solve for the state at ``t`` (from the committed state at ``t - dt``)."""
        self.prepare(t, dt)
        report = self.solver().solve()
        self._last_report = report
        return report

    def max_rotation_increment_now(self) -> float:
        """Largest nodal ``|dtheta|`` over all ranks."""
        th = self.w.x.array.reshape(-1, 6)[: self.n_nodes_owned, 3:]
        local = float(np.max(np.linalg.norm(th, axis=1))) if len(th) else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def check(self, report: SolveReport) -> str | None:
        """Reject a converged step whose rotation increment exceeds ``max_rotation_increment``."""
        if not np.all(np.isfinite(self.w.x.array)):
            return "non-finite values in the solution"
        m = self.max_rotation_increment_now()
        if m > self.max_rotation_increment:
            return f"rotation increment {m:.3g} rad > max_rotation_increment {self.max_rotation_increment:.3g}"
        return None
