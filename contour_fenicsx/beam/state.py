"""The committed state of :class:`~contour_fenicsx.beam.BeamModel`: commit, snapshot and restore, accelerations.

After a converged step, :meth:`BeamCommittedState.commit` stores
``Lambda = R(dtheta) Lambda_n`` and ``K - K_0`` at the quadrature points (and
the nodal rotations used by follower loads and prescribed rotations), updates
velocities and accelerations in dynamics, and sets ``dtheta = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from petsc4py import PETSc

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.core import RayleighDamping
from contour_fenicsx.beam.equations import BeamEquations
from contour_fenicsx.beam.fields import flatten
from contour_fenicsx.errors import InputError
from contour_fenicsx.forms import beam as fb
from contour_fenicsx.forms.dynamics import newmark_update
from contour_fenicsx.solvers import JIT_WAIT


@dataclass
class BeamSnapshot:
    """Everything :meth:`BeamModel.restore` needs (arrays are copies)."""

    t: float
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    hooks: list[Any] = field(default_factory=list)


class BeamCommittedState(BeamEquations):
    """Commit, snapshot and restore of a beam model (a layer of :class:`~contour_fenicsx.beam.BeamModel`)."""

    def _commit_expression(self, key: str, expr) -> dolfinx.fem.Expression:
        if key not in self._commit_exprs:
            field_ = self.Lambda_nM if key == "inertia" else self.Lambda_n
            self._commit_exprs[key] = field_.expression(expr)
        return self._commit_exprs[key]

    def commit(self, t: float, dt: float) -> None:
        """Accept the solved state at ``t``: store triads and curvatures, update rates, reset ``dtheta``."""
        for hook in self._hooks:  # first: hooks read the solved strains from (Lambda_n, kappa_n, dtheta)
            hook.commit()
        G, K, Lam = self.strains()
        ex = self._commit_expression("static", flatten(Lam, K))
        vals = self.Lambda_n.evaluate(ex)
        nc, nq = vals.shape[:2]
        vals = vals.reshape(nc, nq, -1)
        if self.dynamics is not None:
            self._commit_dynamics(dt)
        self.Lambda_n.assign(_so3.orthonormalize(vals[..., :9].reshape(nc, nq, 3, 3)))
        self.kappa_n.assign(vals[..., 9:12])
        arr = self.w.x.array.reshape(-1, 6)
        self.Q_nodes = _so3.orthonormalize(_so3.expm(arr[: self.n_nodes, 3:]) @ self.Q_nodes)
        arr[:, 3:] = 0.0
        self.t = float(t)

    def _commit_dynamics(self, dt: float) -> None:
        if "dynamic" not in self._forms:
            self.forms("dynamic")
        p = self.dynamics
        assert p is not None  # (called for dynamic models only)
        mixed = self.Lambda_nM.evaluate(self._commit_expression("inertia", self._dyn_exprs["inertia"]))
        nc, nq = mixed.shape[:2]
        mixed = mixed.reshape(nc, nq, -1)
        rates = self.Lambda_n.evaluate(self._commit_expression("rates", self._dyn_exprs["rates"]))
        rates = rates.reshape(rates.shape[0], rates.shape[1], -1)
        self.Lambda_nM.assign(_so3.orthonormalize(mixed[..., :9].reshape(nc, nq, 3, 3)))
        dynamic = self.mode == "dynamic"
        names = ("Gamma_n", "Gdot_n", "Gddot_n", "Kdot_n", "Kddot_n")
        for k, name in enumerate(names):
            vals = rates[..., 3 * k: 3 * k + 3]
            self._rate_fields[name].assign(vals if (dynamic or name == "Gamma_n") else 0.0)
        u = self.w.x.array.reshape(-1, 6)[:, :3]
        if dynamic:
            self.A_n.assign(mixed[..., 9:12])
            self.W_n.assign(mixed[..., 12:15])
            un = self.u_n.x.array.reshape(-1, 6)[:, :3]
            vn = self.v_n.x.array.reshape(-1, 6)[:, :3]
            an = self.a_n.x.array.reshape(-1, 6)[:, :3]
            v_new, a_new = newmark_update(u - un, vn, an, dt, p.beta, p.gamma)
            vn[:] = v_new
            an[:] = a_new
        else:
            self.A_n.assign(0.0)
            self.W_n.assign(0.0)
            self.v_n.x.array[:] = 0.0
            self.a_n.x.array[:] = 0.0
        self.u_n.x.array.reshape(-1, 6)[:, :3] = u

    def _fields(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"w": self.w.x.array, "Lambda_n": self.Lambda_n.function.x.array,
               "kappa_n": self.kappa_n.function.x.array, "Gamma_p": self.Gamma_p.function.x.array,
               "K_p": self.K_p.function.x.array, "Q_nodes": self.Q_nodes}
        if self.dynamics is not None:
            out.update({"u_n": self.u_n.x.array, "v_n": self.v_n.x.array, "a_n": self.a_n.x.array,
                        "Lambda_nM": self.Lambda_nM.function.x.array, "W_n": self.W_n.function.x.array,
                        "A_n": self.A_n.function.x.array})
            out.update({k: f.function.x.array for k, f in self._rate_fields.items()})
        return out

    def snapshot(self) -> BeamSnapshot:
        """Copy of the committed state (for :class:`AdaptiveStepper`)."""
        return BeamSnapshot(t=self.t, arrays={k: np.array(v, copy=True) for k, v in self._fields().items()},
                            hooks=[h.snapshot() for h in self._hooks])

    def restore(self, snapshot: BeamSnapshot) -> None:
        """Return to a state taken by :meth:`snapshot`."""
        cur = self._fields()
        for k, v in snapshot.arrays.items():
            if k == "Q_nodes":
                self.Q_nodes = v.copy()
            else:
                cur[k][:] = v
        for h, hs in zip(self._hooks, snapshot.hooks):
            h.restore(hs)
        self.t = snapshot.t

    # -------------------------------------------------------------- dynamics
    def set_damping(self, damping: RayleighDamping) -> None:
        """Change the Rayleigh damping of a dynamic model in place (no recompilation)."""
        if self.dynamics is None:
            raise InputError("Rayleigh damping needs dynamics=NewmarkParameters(...)")
        if not isinstance(damping, RayleighDamping):
            raise InputError("damping must be a RayleighDamping")
        self.damping = damping
        self._alpha.value = float(damping.alpha_per_s)  # type: ignore[assignment]  # the setter takes any array-like
        self._beta_R.value = float(damping.beta_s)  # type: ignore[assignment]  # the setter takes any array-like

    def initialize_acceleration(self, t: float | None = None) -> None:
        """Set the committed accelerations from equilibrium, ``M a = f_ext(t) - f_int``.

        Newmark needs accelerations consistent with the committed state;
        after a static preload they are zero, which is wrong when loads jump
        at the start of the dynamic phase (a sudden release). Call this after
        changing the loads and before the first dynamic step. Translational
        accelerations are nodal; the angular ones ``alpha`` are interpolated
        from the nodes and stored as material vectors ``Lambda_n^T alpha``.
        Constrained dofs get zero acceleration.
        """
        if self.dynamics is None:
            raise InputError("initialize_acceleration needs dynamics=NewmarkParameters()")
        t = self.t if t is None else t
        if np.abs(self.w.x.array.reshape(-1, 6)[:, 3:]).max(initial=0.0) != 0.0:
            raise InputError("initialize_acceleration works on a committed state (dtheta = 0); commit first")
        self._update_loads(t)
        a = ufl.TrialFunction(self.V)
        du, dth = fb.split_unknown(self._v)
        da, dal = fb.split_unknown(a)
        LnM = self.Lambda_nM.function
        mass = (self._rhoA * ufl.dot(da, du)
                + ufl.dot(dth, LnM * fb._apply(self._rhoJ, LnM.T * dal))) * self.dx_inertia
        if getattr(self, "_mass_form", None) is None:
            self._mass_form = dolfinx.fem.form(mass, jit_options=JIT_WAIT)
            self._static_res_form = dolfinx.fem.form(self.forms("static")[0], jit_options=JIT_WAIT)
        A = dolfinx.fem.petsc.assemble_matrix(self._mass_form, bcs=self.bcs, diag=1.0)
        A.assemble()
        b = dolfinx.fem.petsc.assemble_vector(self._static_res_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)  # type: ignore[arg-type]  # stubs: enums are int; before any scaling
        b.scale(-1.0)
        dolfinx.fem.petsc.set_bc(b, self.bcs, alpha=0.0)  # zero acceleration on constrained dofs
        # masses of thin wires are ~1e-11 tonne: scale to O(1) (PETSc's LU takes
        # pivots below 1e-12 for zero)
        scale = 1.0 / max(self.section.rhoA_tonne_per_mm * self.h_min, 1e-300)
        A.scale(scale)
        b.scale(scale)
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOperators(A)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps" if self.comm.size > 1 else "petsc")
        acc = dolfinx.fem.Function(self.V)
        ksp.solve(b, acc.x.petsc_vec)
        acc.x.scatter_forward()
        ksp.destroy()
        A.destroy()
        b.destroy()
        self.a_n.x.array.reshape(-1, 6)[:, :3] = acc.x.array.reshape(-1, 6)[:, :3]
        _, alpha = fb.split_unknown(acc)
        ex = self.Lambda_nM.expression(LnM.T * alpha)
        self.A_n.assign(self.Lambda_nM.evaluate(ex))
