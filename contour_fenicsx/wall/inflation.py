"""Volume-controlled inflation: follow an inflation curve through pressure peaks.

Under pressure control Newton cannot pass a pressure maximum (the tangent is
singular there and the branch beyond is unstable). Prescribing the enclosed
volume instead and treating the pressure as the unknown multiplier gives the
bordered system

    [ K   -f ] [du]   [ -R        ]
    [ f^T  0 ] [dp] = [ V* - V(u) ]

with ``R = F_int(u) - p f(u)``, ``f = dV/du`` the unit follower-pressure load
and ``K = dR/du``. It is solved with two back-substitutions through one
factorization of ``K`` (``K`` may be indefinite past the peak; it is singular
only exactly at the peak).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.errors import ConvergenceError
from contour_fenicsx.solvers.nonlinear import JIT_WAIT, MUMPS_ICNTL
from contour_fenicsx.wall.model import WallModel


@dataclass
class InflationPoint:
    """One converged point of the inflation curve."""

    volume: float
    pressure: float
    iterations: int
    residual: float


@dataclass
class VolumeControl:
    """Bordered Newton for a :class:`WallModel` at prescribed enclosed volume.

    Args:
        model: The wall; its pressure is the multiplier (``pressure_direction``
            must push outward so that the unit load is ``dV/du``).
        volume_form: Enclosed-volume functional of the model's state
            (:meth:`WallModel.enclosed_volume_form`).
        atol: Residual 2-norm tolerance (N).
        vtol: Relative tolerance on the volume.
        max_iterations: Newton iterations per point.
    """

    model: WallModel
    volume_form: ufl.Form
    atol: float = 1e-10
    vtol: float = 1e-12
    max_iterations: int = 30
    history: list[InflationPoint] = field(default_factory=list)

    def __post_init__(self) -> None:
        m = self.model
        self._F = dolfinx.fem.form(m.F_static, jit_options=JIT_WAIT)
        self._J = dolfinx.fem.form(m.J_static, jit_options=JIT_WAIT)
        self._f = dolfinx.fem.form(m.F_pressure_unit, jit_options=JIT_WAIT)
        self._V = dolfinx.fem.form(self.volume_form, jit_options=JIT_WAIT)
        self._A = dolfinx.fem.petsc.create_matrix(self._J)
        self._R = dolfinx.fem.petsc.create_vector(m.W)
        self._fv = dolfinx.fem.petsc.create_vector(m.W)
        self._a = dolfinx.fem.petsc.create_vector(m.W)
        self._b = dolfinx.fem.petsc.create_vector(m.W)
        self._ksp = PETSc.KSP().create(m.comm)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        self._ksp.setOperators(self._A)
        pc.setFactorSetUpSolverType()
        factor = pc.getFactorMatrix()
        for k, v in MUMPS_ICNTL.items():  # as in NonlinearSolver
            factor.setMumpsIcntl(k, v)

    def volume(self) -> float:
        """Current enclosed volume."""
        return self.model.comm.allreduce(dolfinx.fem.assemble_scalar(self._V), op=MPI.SUM)

    def _vector(self, form, vec) -> None:
        with vec.localForm() as loc:
            loc.set(0.0)
        dolfinx.fem.petsc.assemble_vector(vec, form)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(vec, self.model.bcs, x0=self.model.U.x.petsc_vec, alpha=-1.0)

    def _linear_solves(self) -> None:
        """``K a = R`` and ``K b = f_v``; a failed factorization is retried once with twice the workspace.

        MUMPS reports too small a workspace estimate (INFOG(1) = -8, -9, -17
        ... in parallel runs with delayed pivots) as a failed factorization;
        its documented remedy is a larger ICNTL(14). Any other failure, or a
        second one, raises with the MUMPS codes.
        """
        for attempt in (0, 1):
            self._ksp.solve(self._R, self._a)
            self._ksp.solve(self._fv, self._b)
            reason: int = self._ksp.getConvergedReason()  # type: ignore[assignment]  # stubs: reasons are int
            if reason >= 0:
                return
            factor = self._ksp.getPC().getFactorMatrix()
            infog = (factor.getMumpsInfog(1), factor.getMumpsInfog(2))
            if attempt == 0 and infog[0] in (-8, -9, -11, -12, -13, -14, -15, -17, -19, -20):
                factor.setMumpsIcntl(14, 2 * MUMPS_ICNTL[14])
                self._A.assemble()  # a new object state: the PC factorizes again, with the larger workspace
                continue
            raise ConvergenceError(
                f"volume-controlled inflation: the linear solve failed (KSP reason {reason}, MUMPS INFOG(1:2) = "
                f"{infog}); take smaller volume steps or check the constraints against rigid motion",
                diagnostics={"ksp_reason": int(reason), "mumps_infog": [int(i) for i in infog]})

    def solve(self, target_volume: float) -> InflationPoint:
        """Newton to the state of enclosed volume ``target_volume`` from the current one."""
        m = self.model
        U = m.U.x.petsc_vec
        res = np.inf
        for it in range(1, self.max_iterations + 1):
            m.update_thickness_stretch()
            self._vector(self._F, self._R)
            self._vector(self._f, self._fv)
            res = float(self._R.norm())  # type: ignore[arg-type]  # a 2-norm is one float
            V = self.volume()
            if not np.isfinite(res):
                break
            if it > 1 and res <= self.atol and abs(V - target_volume) <= self.vtol * abs(target_volume):
                pt = InflationPoint(volume=V, pressure=m.pressure, iterations=it - 1, residual=res)
                self.history.append(pt)
                return pt
            self._A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(self._A, self._J, bcs=m.bcs, diag=1.0)  # type: ignore[arg-type, misc]  # singledispatch: into A
            self._A.assemble()
            self._ksp.setOperators(self._A)
            self._linear_solves()
            fa = cast(float, self._fv.dot(self._a))  # real-scalar PETSc
            fb = cast(float, self._fv.dot(self._b))
            dp = (target_volume - V + fa) / fb
            U.axpy(-1.0, self._a)
            U.axpy(dp, self._b)
            U.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
            m.set_pressure(m.pressure + dp)
        raise ConvergenceError(
            f"volume-controlled inflation did not converge to V = {target_volume:.6g} mm^3 in "
            f"{self.max_iterations} iterations (residual {res:.3e}); take smaller volume steps",
            diagnostics={"target_volume": target_volume, "residual": float(res)})

    def destroy(self) -> None:
        """Free the PETSc objects."""
        for o in (self._ksp, self._A, self._R, self._fv, self._a, self._b):
            o.destroy()


__all__ = ["InflationPoint", "VolumeControl"]
