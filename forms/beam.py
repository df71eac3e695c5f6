"""Geometrically exact (Simo-Reissner) beam: strains, energy, inertia, loads (pure UFL).

Kinematics (paper eqs. 6-8). The centreline is ``r = X + u`` (``X`` the
reference centreline, the mesh) and the cross-section triad is
``Lambda in SO(3)``; with ``s`` the reference arc length,

    Gamma = Lambda^T r_s - e1,        K = axl(Lambda^T Lambda_s) - K_0,

and the strain energy per unit length is
``1/2 (Gamma - Gamma_p) . C_N (Gamma - Gamma_p) + 1/2 (K - K_p) . C_M (K - K_p)``
with ``C_N = diag(EA, GA_2, GA_3)``, ``C_M = diag(GJ, EI_2, EI_3)`` (or any
UFL expressions, e.g. quadrature fields of a phase fraction) and inelastic
strains ``Gamma_p, K_p`` (zero for an elastic wire).

Incremental rotations. The triad is never parametrized by a total rotation
vector (singular at ``|theta| = 2 pi``). At the quadrature points the last
committed triad ``Lambda_n`` and curvature change ``kappa_n = K_n - K_0`` are
stored; the unknown is the *spatial incremental* rotation vector ``dtheta``
(a nodal field), and

    Lambda = R(dtheta) Lambda_n,
    K - K_0 = Lambda_n^T T(dtheta)^T dtheta_s + kappa_n,

which is exact: ``axl(Lambda^T Lambda_s) = Lambda_n^T axl(R^T R_s) +
axl(Lambda_n^T Lambda_{n,s})`` and ``axl(R^T R_s) = T^T dtheta_s``. After each
converged step the caller stores ``Lambda`` and ``K - K_0`` as the new
``Lambda_n, kappa_n`` and resets ``dtheta = 0``. The reference curvature
``K_0`` itself never appears (only changes of curvature carry energy), so the
unloaded reference state, ``dtheta = 0, u = 0, Lambda_n = Lambda_0,
kappa_n = 0``, has zero strains whatever the shape of the wire: its residual
is zero to round-off.

Derivatives along the wire. On a 1D mesh in 3D ``ufl.grad`` is the tangential
gradient; ``d/ds f = grad(f) t0`` with ``t0`` the unit reference tangent
(``t0 = Lambda_0 e1``). Cells may be oriented either way: flipping ``t0`` in a
cell (with the reference triad ``Lambda_0 diag(-1, 1, -1)``) flips the sign of
the shear and one bending component of the strains and leaves the energy of
a section whose stiffness is diagonal unchanged.
"""

from __future__ import annotations

from typing import cast

import dolfinx
import ufl
from ufl.core.expr import Expr

from contour_fenicsx.forms.dynamics import newmark_acceleration, newmark_velocity
from contour_fenicsx.forms.rotations import rotation_matrix, tangent_operator

E1 = ufl.as_vector([1.0, 0.0, 0.0])


def split_unknown(w: Expr) -> tuple[Expr, Expr]:
    """``(u, dtheta)`` from a 6-component beam unknown (or test/trial function)."""
    return ufl.as_vector([w[0], w[1], w[2]]), ufl.as_vector([w[3], w[4], w[5]])


def d_ds(f: Expr, t0: Expr) -> Expr:
    """Derivative along the reference arc length, ``grad(f) . t0`` (UFL)."""
    return ufl.dot(ufl.grad(f), t0)


def unit_tangent(mesh: dolfinx.mesh.Mesh) -> Expr:
    """Unit tangent of a 1D mesh cell, pointing from its local vertex 0 to 1 (UFL)."""
    J = ufl.Jacobian(mesh)
    t = ufl.as_vector([J[0, 0], J[1, 0], J[2, 0]])
    return t / ufl.sqrt(ufl.dot(t, t))


def current_triad(dtheta: Expr, Lambda_n: Expr) -> Expr:
    """``Lambda = R(dtheta) Lambda_n`` (UFL)."""
    return rotation_matrix(dtheta) * Lambda_n


def beam_strains(u: Expr, dtheta: Expr, t0: Expr, Lambda_n: Expr, kappa_n: Expr) -> tuple[Expr, Expr, Expr]:
    """Strains ``(Gamma, K - K_0, Lambda)`` of the incremental formulation (UFL).

    Args:
        u: Total displacement of the centreline.
        dtheta: Spatial rotation increment since the committed state.
        t0: Unit reference tangent (the derivative direction).
        Lambda_n: Committed triad at the quadrature points.
        kappa_n: Committed curvature change ``K_n - K_0``.
    """
    Lam = current_triad(dtheta, Lambda_n)
    r_s = t0 + d_ds(u, t0)
    Gamma = Lam.T * r_s - E1
    K = Lambda_n.T * (tangent_operator(dtheta).T * d_ds(dtheta, t0)) + kappa_n
    return Gamma, K, Lam


def _quadratic(C: Expr, e: Expr) -> Expr:
    """``e . C e`` for a diagonal given as a 3-vector or a full 3x3 tensor."""
    if len(C.ufl_shape) == 1:
        return cast(Expr, sum(C[i] * e[i] ** 2 for i in range(3)))  # (a UFL sum: the 0 start drops out)
    return ufl.dot(e, C * e)


def _apply(C: Expr, e: Expr) -> Expr:
    if len(C.ufl_shape) == 1:
        return ufl.as_vector([C[i] * e[i] for i in range(3)])
    return C * e


def strain_energy_density(Gamma: Expr, K: Expr, C_N: Expr, C_M: Expr, Gamma_p: Expr | None = None,
                          K_p: Expr | None = None, C_NM: Expr | None = None) -> Expr:
    """Eq. 8 integrand ``1/2 Ge.C_N Ge + 1/2 Ke.C_M Ke`` with elastic strains ``Ge, Ke`` (UFL).

    ``C_N, C_M``: 3-vectors (diagonal) or 3x3 tensors, any UFL expression.
    ``Gamma_p, K_p``: inelastic strains (``None`` = zero).
    ``C_NM``: optional 3x3 coupling of force and moment (adds ``Ge.C_NM Ke``;
    zero for an elastic symmetric section, non-zero for an inelastic one).
    """
    Ge = Gamma if Gamma_p is None else Gamma - Gamma_p
    Ke = K if K_p is None else K - K_p
    W = 0.5 * _quadratic(C_N, Ge) + 0.5 * _quadratic(C_M, Ke)
    if C_NM is not None:
        W = W + ufl.dot(Ge, C_NM * Ke)
    return W


def material_stress_resultants(Gamma: Expr, K: Expr, C_N: Expr, C_M: Expr, Gamma_p: Expr | None = None,
                               K_p: Expr | None = None, C_NM: Expr | None = None) -> tuple[Expr, Expr]:
    """Material force and moment ``(N, M) = (C_N Ge + C_NM Ke, C_M Ke + C_NM^T Ge)`` (UFL)."""
    Ge = Gamma if Gamma_p is None else Gamma - Gamma_p
    Ke = K if K_p is None else K - K_p
    N, M = _apply(C_N, Ge), _apply(C_M, Ke)
    if C_NM is not None:
        N = N + C_NM * Ke
        M = M + C_NM.T * Ge
    return N, M


def point_load_work(dtheta: Expr, du_test: Expr, dtheta_test: Expr, force: Expr, moment: Expr) -> Expr:
    """Virtual work of a nodal force and moment (UFL, for a vertex measure).

    A spatial moment ``m`` works on the spin ``T(dtheta) delta dtheta``.
    """
    return ufl.dot(force, du_test) + ufl.dot(tangent_operator(dtheta).T * moment, dtheta_test)


def follower(dtheta: Expr, vector_n: Expr) -> Expr:
    """A vector carried by the section: ``R(dtheta) v_n`` with ``v_n`` its committed value (UFL)."""
    return rotation_matrix(dtheta) * vector_n


def material_rotation_increment(dtheta: Expr, Lambda_n: Expr) -> Expr:
    """``Lambda_n^T dtheta``: ``R(dtheta) Lambda_n = Lambda_n R(Lambda_n^T dtheta)`` (UFL)."""
    return Lambda_n.T * dtheta


def rotational_newmark(dtheta: Expr, Lambda_n: Expr, W_n: Expr, A_n: Expr, dt: Expr | float, beta: float,
                       gamma: float) -> tuple[Expr, Expr]:
    """Material angular acceleration and velocity at ``t_{n+1}`` (Simo & Vu-Quoc 1988).

    Newmark's formulas applied to the material rotation increment
    ``Lambda_n^T dtheta`` with the convected (material) angular velocity
    ``W_n`` and acceleration ``A_n`` of the committed state. Returns ``(A, W)``.
    """
    Theta = material_rotation_increment(dtheta, Lambda_n)
    A = newmark_acceleration(Theta, W_n, A_n, dt, beta)
    W = newmark_velocity(A, W_n, A_n, dt, gamma)
    return A, W


def inertia_work(u_acc: Expr, u_vel: Expr, rho_A: Expr, Lam: Expr, A: Expr, W: Expr, J_rho: Expr, alpha: Expr,
                 dtheta: Expr, du_test: Expr, dtheta_test: Expr) -> Expr:
    """Virtual work of inertia plus mass-proportional damping (UFL).

    Translational: ``rho_A (a + alpha v) . du``. Rotational: the spatial
    moment ``Lambda (J A + W x J W + alpha J W)`` on the spin
    ``T(dtheta) delta dtheta``; ``J_rho`` is the section's rotational inertia
    per unit length (3-vector diagonal or 3x3, material frame).
    """
    JW = _apply(J_rho, W)
    m_dyn = Lam * (_apply(J_rho, A) + ufl.cross(W, JW) + alpha * JW)
    return rho_A * ufl.dot(u_acc + alpha * u_vel, du_test) + ufl.dot(
        tangent_operator(dtheta) * dtheta_test, m_dyn
    )


def strain_rate_damping_work(beta_R: Expr, C_N: Expr, C_M: Expr, Gamma_rate: Expr, K_rate: Expr, dGamma: Expr,
                             dK: Expr) -> Expr:
    """Stiffness-proportional damping: ``beta (C_N Gamma_dot . dGamma + C_M K_dot . dK)`` (UFL).

    With Newmark-consistent strain rates this is ``beta K v`` of linear
    Rayleigh damping for small deformations, and objective for large ones.
    """
    return beta_R * (ufl.dot(_apply(C_N, Gamma_rate), dGamma) + ufl.dot(_apply(C_M, K_rate), dK))


def kinetic_energy_density(u_vel: Expr, rho_A: Expr, W: Expr, J_rho: Expr) -> Expr:
    """``1/2 rho_A v.v + 1/2 W.J W`` (UFL)."""
    return 0.5 * rho_A * ufl.dot(u_vel, u_vel) + 0.5 * ufl.dot(W, _apply(J_rho, W))


__all__ = [
    "E1",
    "beam_strains",
    "current_triad",
    "d_ds",
    "follower",
    "inertia_work",
    "kinetic_energy_density",
    "material_rotation_increment",
    "material_stress_resultants",
    "point_load_work",
    "rotational_newmark",
    "split_unknown",
    "strain_energy_density",
    "strain_rate_damping_work",
    "unit_tangent",
]
