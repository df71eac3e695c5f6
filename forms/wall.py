"""Nearly incompressible Yeoh shell on a triangulated surface (pure UFL).

Energy (paper eq. 9), per unit reference volume,

    W = C10 (I1b - 3) + C20 (I1b - 3)^2 + C30 (I1b - 3)^3 + (J - 1)^2 / D1,

with ``I1b = J^(-2/3) I1`` the deviatoric first invariant. The shell is a
Kirchhoff-Love shell in the Hellan-Herrmann-Johnson (HHJ) mixed form of
Neunteufel and Schoeberl (2019):

* **membrane**: the exact Yeoh energy of the mid-surface stretch, times the
  thickness, in plane stress. The surface metrics give the in-plane part of
  ``C``; the through-thickness stretch ``lambda3`` closes it:
  ``I1 = tr(G^-1 a) + lambda3^2``, ``J = lambda3 sqrt(det a / det G)``.
  Incompressible: ``lambda3^2 = det G / det a`` and ``J = 1`` exactly.
  Nearly incompressible: ``lambda3`` is an unknown (one value per cell for
  P1); stationarity of the energy in ``lambda3`` is ``S33 = 0``.
* **bending**: a moment tensor ``sigma`` in the HHJ space (symmetric,
  normal-normal continuous) is paired with the distributional curvature of
  the mid-surface, which on flat triangles lives on the edges as the change
  of the hinge angle: ``<kappa(u), sigma> = sum_E int_E (theta - theta_ref)
  sigma_nn ds`` (+ an element term ``H_nu : sigma`` for degree >= 2), minus
  the complementary energy ``1/2 sigma : C_b^-1 : sigma`` with the
  small-strain plane-stress bending law of the Yeoh material
  (``mu = 2 C10``, ``K = 2 / D1``; incompressible: ``m = (t^3/12) 2 mu
  (kappa + tr(kappa) I)``). Eliminating ``sigma`` gives the Morley-type
  curvature of each triangle from its three edge angles: a consistent,
  convergent rotation-free bending on P1 displacements. Clamped edges add
  the rotation of the cell normal against its reference; free or simply
  supported edges have ``sigma_nn = 0`` (an essential condition).

:func:`hinge_bending_energy` is the classical discrete-shell hinge energy,
kept only as a measured counter-example (it does not converge on
unstructured meshes, see docs/wall.md).

All coefficients are UFL expressions (``dolfinx.fem.Constant`` in the model),
so changing a value never recompiles a form.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import dolfinx
import ufl
from ufl.core.expr import Expr

from contour_fenicsx.forms.shell_kinematics import (
    SurfaceKinematics,
    clamped_hinge_angle,
    interior_hinge_angle_change,
    normal_normal,
)


@dataclass(frozen=True)
class YeohShellCoefficients:
    """Material and section coefficients as UFL scalars.

    Attributes:
        C10, C20, C30: Yeoh coefficients (MPa).
        D1: Volumetric parameter (1/MPa), bulk modulus ``2 / D1``.
        thickness: Wall thickness (mm).
    """

    C10: ufl.core.expr.Expr
    C20: ufl.core.expr.Expr
    C30: ufl.core.expr.Expr
    D1: ufl.core.expr.Expr
    thickness: ufl.core.expr.Expr


def yeoh_energy(I1b: Expr, J: Expr | float, c: YeohShellCoefficients, *, incompressible: bool) -> Expr:
    """Yeoh strain energy per unit reference volume (MPa)."""
    x = I1b - 3
    W = c.C10 * x + c.C20 * x**2 + c.C30 * x**3
    if not incompressible:
        W = W + (J - 1) ** 2 / c.D1
    return W


def membrane_invariants(kin: SurfaceKinematics, lam3: Expr | None = None) -> tuple[Expr, Expr | float]:
    """``(I1b, J)`` of the plane-stress shell state.

    Args:
        kin: Mid-surface kinematics.
        lam3: Through-thickness stretch (nearly incompressible), or ``None``
            for the exact incompressible state ``lambda3 = sqrt(det G / det a)``.
    """
    i1_plane = ufl.tr(ufl.inv(kin.G) * kin.a)
    ratio = ufl.det(kin.a) / ufl.det(kin.G)
    if lam3 is None:
        return i1_plane + 1 / ratio, 1
    J = lam3 * ufl.sqrt(ratio)
    return J ** (-2.0 / 3.0) * (i1_plane + lam3**2), J


def membrane_energy(kin: SurfaceKinematics, c: YeohShellCoefficients, lam3: Expr | None = None) -> Expr:
    """Membrane energy per unit reference area: ``t W`` (N/mm)."""
    I1b, J = membrane_invariants(kin, lam3)
    return c.thickness * yeoh_energy(I1b, J, c, incompressible=lam3 is None)


def bending_lame(c: YeohShellCoefficients, *, incompressible: bool) -> tuple[Expr, Expr]:
    """``(mu, lambda*)``: shear modulus and plane-stress Lame constant of the bending law.

    ``lambda* = 2 mu lambda / (lambda + 2 mu)`` with ``lambda = K - 2 mu / 3``;
    incompressible: ``lambda* = 2 mu``.
    """
    mu = 2 * c.C10
    if incompressible:
        return mu, 2 * mu
    lam = 2 / c.D1 - 2 * mu / 3
    return mu, 2 * mu * lam / (lam + 2 * mu)


def bending_complementary_energy(sigma: Expr, c: YeohShellCoefficients, *, incompressible: bool) -> Expr:
    """``1/2 sigma : C_b^-1 : sigma`` per unit reference area (N/mm).

    ``C_b = (t^3 / 12) (2 mu I + lambda* I x I)`` on the tangent plane; the
    moment tensor ``sigma`` (N mm / mm) is tangent to the reference surface.
    """
    mu, lam_s = bending_lame(c, incompressible=incompressible)
    a = c.thickness**3 / 12
    return (ufl.inner(sigma, sigma) - lam_s / (2 * mu + 2 * lam_s) * ufl.tr(sigma) ** 2) / (4 * mu * a)


def element_curvature(kin: SurfaceKinematics, u: Expr) -> Expr:
    """``H_nu = sum_i nu_i grad(grad(u_i))``: curvature inside a cell (zero for P1).

    On flat reference cells the reference term vanishes.
    """
    return cast(Expr, sum(kin.normal[i] * ufl.grad(ufl.grad(u[i])) for i in range(3)))  # (a UFL sum)


def hhj_curvature_pairing(kin: SurfaceKinematics, u: Expr, sigma: Expr, conormal: Expr, *, dx: ufl.Measure,
                          dS: ufl.Measure, ds_clamped: ufl.Measure | None = None,
                          element_term: bool = False) -> ufl.Form:
    """``<kappa(u), sigma>``: the distributional curvature change tested with ``sigma``.

    Args:
        kin: Mid-surface kinematics of ``u``.
        u: Displacement (for the element term).
        sigma: Moment tensor (HHJ).
        conormal: ``ufl.FacetNormal(mesh)``.
        dx: Cell measure (with its quadrature degree).
        dS: Interior-facet measure (with its quadrature degree).
        ds_clamped: Exterior-facet measure restricted to clamped edges, or None.
        element_term: Add ``H_nu : sigma`` (needed for degree >= 2).
    """
    dth = interior_hinge_angle_change(kin, conormal)
    snn = normal_normal(sigma, conormal, "+")  # sigma_nn is continuous (HHJ): one side suffices
    form = dth * snn * dS
    if ds_clamped is not None:
        form += clamped_hinge_angle(kin, conormal) * normal_normal(sigma, conormal) * ds_clamped
    if element_term:
        form += ufl.inner(element_curvature(kin, u), sigma) * dx
    return form


def hhj_bending_lagrangian(kin: SurfaceKinematics, u: Expr, sigma: Expr, c: YeohShellCoefficients, conormal: Expr,
                           *, dx: ufl.Measure, dS: ufl.Measure, ds_clamped: ufl.Measure | None = None,
                           incompressible: bool, element_term: bool = False) -> ufl.Form:
    """Bending part of the shell Lagrangian: ``<kappa(u), sigma> - 1/2 sigma : C_b^-1 : sigma``."""
    return hhj_curvature_pairing(kin, u, sigma, conormal, dx=dx, dS=dS, ds_clamped=ds_clamped,
                                 element_term=element_term) - bending_complementary_energy(
        sigma, c, incompressible=incompressible) * dx


def plate_modulus(c: YeohShellCoefficients, *, incompressible: bool) -> Expr:
    """Bending stiffness ``D = t^3/12 (2 mu + lambda*)`` (N mm)."""
    mu, lam_s = bending_lame(c, incompressible=incompressible)
    return c.thickness**3 / 12 * (2 * mu + lam_s)


def hinge_bending_energy(kin: SurfaceKinematics, c: YeohShellCoefficients, mesh: dolfinx.mesh.Mesh, conormal: Expr,
                         *, dS: ufl.Measure, ds_clamped: ufl.Measure | None = None,
                         incompressible: bool) -> ufl.Form:
    """Discrete-shell hinge energy ``sum_E D (theta - theta_ref)^2 |E|^2 / (A+ + A-)``.

    The weight makes it exact for cylindrical bending of an equilateral mesh;
    it is *not* consistent on general meshes. For comparison only.
    """
    D = plate_modulus(c, incompressible=incompressible)
    area = ufl.CellVolume(mesh)
    length = ufl.FacetArea(mesh)
    dth = interior_hinge_angle_change(kin, conormal)
    form = D * dth**2 * length("+") / (area("+") + area("-")) * dS
    if ds_clamped is not None:
        form += D * clamped_hinge_angle(kin, conormal) ** 2 * length / (2 * area) * ds_clamped
    return form


def follower_pressure_work(kin: SurfaceKinematics, v: Expr, pressure: Expr, sign: float = 1.0) -> Expr:
    """Virtual work density of a pressure on the current surface: ``sign p n . v da/dA``.

    ``sign = +1`` pushes along the cell normals, ``-1`` against them. Its
    linearization is not symmetric.
    """
    return sign * pressure * ufl.dot(kin.area_vector, v)


def inertia_and_damping_work(acceleration: Expr, velocity: Expr, v: Expr, *, density: Expr, thickness: Expr,
                             alpha: Expr) -> Expr:
    """``rho t (a + alpha v) . v_test`` per unit reference area (mass-proportional Rayleigh part)."""
    return density * thickness * ufl.dot(acceleration + alpha * velocity, v)


__all__ = [
    "YeohShellCoefficients",
    "bending_complementary_energy",
    "bending_lame",
    "element_curvature",
    "follower_pressure_work",
    "hhj_bending_lagrangian",
    "hhj_curvature_pairing",
    "hinge_bending_energy",
    "inertia_and_damping_work",
    "membrane_energy",
    "membrane_invariants",
    "plate_modulus",
    "yeoh_energy",
]
