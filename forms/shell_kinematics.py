"""Kinematics of a shell mid-surface on a triangulated 2D manifold in 3D (pure UFL).

The reference surface is the mesh itself (flat triangles for a P1 geometry).
No normal field is needed as input: everything derives from the Jacobian of
the coordinate map, ``Jm = ufl.Jacobian(mesh)`` (3 x 2), whose columns are the
covariant tangent vectors of each cell. With the mid-surface displacement
``u`` (any vector Lagrange degree) the surface deformation gradient is
``F = I + grad(u)`` (on a manifold ``grad`` is the tangential gradient), the
current covariant basis is ``g = F Jm`` and the metrics are ``G = Jm^T Jm``
(reference) and ``a = g^T g`` (current).

Normals follow each cell's vertex order (``Jm[:, 0] x Jm[:, 1]``), so the
cells must be consistently oriented (the wall model checks this before any
assembly).

Bending is measured on the edges: the signed angle between the normals of
the two triangles sharing an edge (the hinge angle) and its change from the
reference. :func:`hinge_angle` is positive when the surface bends towards
its normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import dolfinx
import ufl
from ufl.core.expr import Expr


def unit(v: Expr) -> Expr:
    """``v / |v|``."""
    return v / ufl.sqrt(ufl.dot(v, v))


@dataclass(frozen=True)
class SurfaceKinematics:
    """Reference and current geometry of the mid-surface (UFL expressions).

    Attributes:
        Jm: Reference covariant basis (3 x 2), the coordinate Jacobian.
        G: Reference metric ``Jm^T Jm`` (2 x 2).
        F: Surface deformation gradient ``I + grad(u)`` (3 x 3).
        g: Current covariant basis ``F Jm`` (3 x 2).
        a: Current metric ``g^T g`` (2 x 2).
        normal: Current unit normal (cell orientation).
        normal_ref: Reference unit normal (cell orientation).
        area_vector: Current area vector per unit reference area,
            ``n da / dA`` (not normalized).
        x: Current position ``X + u``.
    """

    Jm: ufl.core.expr.Expr
    G: ufl.core.expr.Expr
    F: ufl.core.expr.Expr
    g: ufl.core.expr.Expr
    a: ufl.core.expr.Expr
    normal: ufl.core.expr.Expr
    normal_ref: ufl.core.expr.Expr
    area_vector: ufl.core.expr.Expr
    x: ufl.core.expr.Expr


def surface_kinematics(mesh: dolfinx.mesh.Mesh, u: Expr) -> SurfaceKinematics:
    """Kinematics of the displacement ``u`` (3-vector) on the surface ``mesh`` (gdim 3)."""
    Jm = ufl.Jacobian(mesh)
    F = ufl.Identity(3) + ufl.grad(u)
    g = F * Jm
    c_ref = ufl.cross(Jm[:, 0], Jm[:, 1])
    c_cur = ufl.cross(g[:, 0], g[:, 1])
    return SurfaceKinematics(
        Jm=Jm,
        G=Jm.T * Jm,
        F=F,
        g=g,
        a=g.T * g,
        normal=unit(c_cur),
        normal_ref=unit(c_ref),
        area_vector=c_cur / ufl.sqrt(ufl.dot(c_ref, c_ref)),
        x=ufl.SpatialCoordinate(mesh) + u,
    )


def hinge_angle(n1: Expr, n2: Expr, tau: Expr) -> Expr:
    """Signed angle from normal ``n1`` to ``n2`` about the edge tangent ``tau``.

    ``tau`` is the edge direction as run by the cell of ``n1`` (``n1 x mu1``
    with ``mu1`` that cell's outward conormal). Positive when the surface
    bends towards ``n1``; exact for any angle in (-pi, pi).
    """
    return ufl.atan2(-ufl.dot(ufl.cross(n1, n2), tau), ufl.dot(n1, n2))


def edge_tangent(kin: SurfaceKinematics, conormal: Expr, side: str | None = None) -> tuple[Expr, Expr]:
    """Reference and current unit edge tangents seen from one cell.

    Args:
        kin: The kinematics.
        conormal: ``ufl.FacetNormal(mesh)``: on a manifold, the reference
            outward conormal of each cell (in the cell's plane).
        side: ``"+"`` or ``"-"`` on interior facets, ``None`` on exterior ones.

    Returns:
        ``(tau_ref, tau)``.
    """
    r = (lambda e: e(side)) if side else (lambda e: e)
    tau_ref = ufl.cross(r(kin.normal_ref), r(conormal))
    return tau_ref, unit(r(kin.F) * tau_ref)


def interior_hinge_angle_change(kin: SurfaceKinematics, conormal: Expr) -> Expr:
    """``theta - theta_ref`` on interior facets (use in ``dS`` integrals)."""
    tau_ref, tau = edge_tangent(kin, conormal, "+")
    theta = hinge_angle(kin.normal("+"), kin.normal("-"), tau)
    theta_ref = hinge_angle(kin.normal_ref("+"), kin.normal_ref("-"), tau_ref)
    return theta - theta_ref


def clamped_hinge_angle(kin: SurfaceKinematics, conormal: Expr) -> Expr:
    """Rotation of the cell normal about a clamped boundary edge (use in ``ds``).

    A clamped edge keeps the reference tangent plane of its cell: the angle
    is measured between the current and the reference normal of that cell.
    """
    _, tau = edge_tangent(kin, conormal)
    return hinge_angle(kin.normal, kin.normal_ref, tau)


def normal_normal(sigma: Expr, conormal: Expr, side: str | None = None) -> Expr:
    """``mu . sigma mu`` with the reference conormal of a cell (or of one side)."""
    if side:
        return ufl.dot(conormal(side), sigma(side) * conormal(side))
    return ufl.dot(conormal, sigma * conormal)


def enclosed_volume_density(kin: SurfaceKinematics, *, axis: Expr | None = None, origin: Expr | None = None) -> Expr:
    """Integrand (per reference area) of the volume enclosed by the current surface.

    For a closed surface with outward normals, ``V = (1/3) int x . n da``. For
    a tube along the unit vector ``axis`` whose end sections stay in their
    planes, ``V = (1/2) int x_perp . n da`` with ``x_perp`` the part of
    ``x - origin`` normal to the axis (the end caps add nothing). The sign is
    positive when the normals point away from the enclosed volume.
    """
    x = kin.x if origin is None else kin.x - origin
    if axis is None:
        return ufl.dot(x, kin.area_vector) / 3.0
    x_perp = x - ufl.dot(x, axis) * axis
    return ufl.dot(x_perp, kin.area_vector) / 2.0


__all__ = [
    "SurfaceKinematics",
    "clamped_hinge_angle",
    "edge_tangent",
    "enclosed_volume_density",
    "hinge_angle",
    "interior_hinge_angle_change",
    "normal_normal",
    "surface_kinematics",
    "unit",
]
