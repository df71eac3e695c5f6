"""Fast (geometric) placement: the comparator of the paper's FEM deployment.

The paper's fast-placement reconstructions position the device in the dome
and deform it (Blender's lattice modifier) until it visually approximates the
wall. :func:`fast_placement` does the same reproducibly and without
mechanics:

1. the undeployed braid is moved rigidly so that its axis lies on the neck
   axis (distal pole towards the dome) and its centre at the *morph centre*
   ``m = neck_center + fraction * dome_height * neck_normal``;
2. every braid point is moved along its ray from ``m`` by the factor
   ``s(d) = fill * rho_avail(d) / rho_device(beta)``, where
   ``rho_avail(d)`` is the distance from ``m`` to the sac wall along the
   direction ``d`` less the clearance, capped by the neck plane (so the
   proximal face of the device lands on the neck plane and the hub at the neck
   centre), and
   ``rho_device(beta)`` the radius of the undeployed braid's outer surface at
   polar angle ``beta`` from its axis. The outer surface thus maps onto the
   wall offset by the clearance (default: wire radius plus half the wall
   thickness, i.e. touching the wall's surface), the inner layer follows.

A radial morph keeps each point's direction from ``m``, so the braid's crossing
structure survives and the braid diagnostics still apply to the result.

:func:`placement_report` measures the result with the same neck metrics as
the FEM deployment and lists what a mechanical solution excludes by
construction and a geometric one does not: wire stretch, wall penetration and
wire-wire interpenetration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import nearest_ray_hits
from contour_fenicsx.meshes.braid import BraidGeometry, RigidTransform
from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics
from contour_fenicsx.metrics import neck_coverage, neck_porosity_metrics, rim_contact_indicator, rim_patches


@dataclass(frozen=True)
class FastPlacementParameters:
    """Options of the geometric placement.

    Attributes:
        fill: Fraction of the available (wall minus clearance) distance the
            device's outer surface reaches in every direction (1 = touching).
        centre_fraction: Morph centre on the neck axis, as a fraction of the
            dome height above the neck plane.
        clearance_mm: Gap between the wall's mid-surface and the wire axes of
            the outer layer; ``None``: wire radius plus half the wall thickness.
        wall_thickness_mm: Wall thickness for the default clearance.
        directions: Angular resolution of the wall distance table
            (polar x azimuthal samples).
    """

    fill: float = 1.0
    centre_fraction: float = 0.45
    clearance_mm: float | None = None
    wall_thickness_mm: float = 0.5
    directions: tuple[int, int] = (90, 180)

    def __post_init__(self) -> None:
        if not (0.2 <= self.fill <= 1.2):
            raise InputError(f"fill must lie in [0.2, 1.2], got {self.fill}")
        if not (0.1 <= self.centre_fraction <= 0.9):
            raise InputError(f"centre_fraction must lie in [0.1, 0.9], got {self.centre_fraction}")
        if self.clearance_mm is not None and not (math.isfinite(self.clearance_mm) and self.clearance_mm >= 0):
            raise InputError(f"clearance_mm must be >= 0, got {self.clearance_mm}")
        if not self.wall_thickness_mm > 0:
            raise InputError(f"wall_thickness_mm must be positive, got {self.wall_thickness_mm}")
        if min(self.directions) < 8:
            raise InputError(f"directions must be at least (8, 8), got {self.directions}")


@dataclass
class Placement:
    """Result of :func:`fast_placement`.

    Attributes:
        geometry: The placed braid (a ``BraidGeometry`` with moved points,
            centre = morph centre, axis = -neck normal).
        scale: Radial scale factor applied to each vertex.
        centre: The morph centre (mm).
        info: Summary numbers (JSON-ready).
    """

    geometry: BraidGeometry
    scale: np.ndarray
    centre: np.ndarray
    transform: RigidTransform | None = None
    info: dict = field(default_factory=dict)


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _spherical(points_rel: np.ndarray, axis: np.ndarray, e1: np.ndarray, e2: np.ndarray):
    r = np.linalg.norm(points_rel, axis=1)
    u = points_rel / np.where(r > 0, r, 1.0)[:, None]
    beta = np.arccos(np.clip(u @ axis, -1.0, 1.0))
    phi = np.mod(np.arctan2(u @ e2, u @ e1), 2 * math.pi)
    return r, beta, phi


def fast_placement(geometry, anatomy, *, params: FastPlacementParameters | None = None) -> Placement:
    """Place and morph the undeployed braid into the sac (no mechanics).

    Args:
        geometry: The undeployed braid (``BraidGeometry``, axis distal -> proximal).
        anatomy: An :class:`~contour_fenicsx.anatomy.Anatomy` with a neck.
        params: Placement options.

    Returns:
        The placed braid and its scale factors.
    """
    params = params or FastPlacementParameters()
    neck = getattr(anatomy, "neck", None)
    if neck is None:
        raise InputError("fast placement needs an anatomy with a neck (neck plane and dome point)")
    n = np.asarray(neck.normal, dtype=float)
    n /= np.linalg.norm(n)
    c = np.asarray(neck.center, dtype=float)
    dome_height = float((np.asarray(neck.dome_point, dtype=float) - c) @ n)
    if not dome_height > 0:
        raise InputError("the dome point does not lie on the sac side of the neck plane")
    m = c + params.centre_fraction * dome_height * n
    # 1. rigid placement: device axis (distal -> proximal) along -n, centre at m
    T = RigidTransform.aligning(geometry.axis, -n)
    T = RigidTransform(T.rotation, m - T.rotation @ geometry.centre)
    placed = geometry.transformed(T)
    axis = -n  # towards the neck (proximal)
    e1, e2 = _frame(axis)
    # 2. wall distance table around m (sac triangles, capped by the neck plane)
    pts = np.asarray(anatomy.points, dtype=float)
    tris = np.asarray(anatomy.triangles, dtype=np.int64)
    nb, nphi = params.directions
    b_grid = np.linspace(0.0, math.pi, nb)
    p_grid = np.linspace(0.0, 2 * math.pi, nphi, endpoint=False)
    B, Phi = np.meshgrid(b_grid, p_grid, indexing="ij")
    dirs = (np.cos(B)[..., None] * axis + (np.sin(B) * np.cos(Phi))[..., None] * e1
            + (np.sin(B) * np.sin(Phi))[..., None] * e2).reshape(-1, 3)
    rho = nearest_ray_hits(m, dirs, pts[tris])
    dn = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = np.where(dn < -1e-12, ((c - m) @ n) / dn, np.inf)
    r_wire = 0.5 * geometry.params.wire_diameter_mm
    clearance = params.clearance_mm if params.clearance_mm is not None else r_wire + 0.5 * params.wall_thickness_mm
    # the wall keeps the clearance, the neck plane does not (the device face covers the neck)
    rho = np.minimum(rho - clearance, t_plane).reshape(nb, nphi)
    if not np.all(np.isfinite(rho)):
        raise InputError("fast placement: some rays from the morph centre leave the sac without hitting the wall; "
                         "the neck plane or dome point does not describe a closed sac")
    # 3. device outer-surface radius as a function of the polar angle
    rel = placed.x - m
    r, beta, phi = _spherical(rel, axis, e1, e2)
    outer = placed.vertex_layer == 0
    nbins = 60
    bins = np.minimum((beta / math.pi * nbins).astype(int), nbins - 1)
    prof = np.zeros(nbins)
    np.maximum.at(prof, bins[outer], r[outer])
    centres = (np.arange(nbins) + 0.5) * math.pi / nbins
    filled = prof > 0
    prof = np.interp(centres, centres[filled], prof[filled])
    rho_dev = np.interp(beta, centres, prof)
    # 4. scale along the rays (bilinear in the direction table)
    fb = beta / math.pi * (nb - 1)
    i0 = np.clip(np.floor(fb).astype(int), 0, nb - 2)
    wb = fb - i0
    fp = phi / (2 * math.pi) * nphi
    j0 = np.floor(fp).astype(int) % nphi
    j1 = (j0 + 1) % nphi
    wp = fp - np.floor(fp)
    rs = ((1 - wb) * ((1 - wp) * rho[i0, j0] + wp * rho[i0, j1])
          + wb * ((1 - wp) * rho[i0 + 1, j0] + wp * rho[i0 + 1, j1]))
    scale = params.fill * rs / np.maximum(rho_dev, 1e-9)
    if np.any(scale <= 0):
        raise InputError("fast placement: the sac is smaller than the clearance in some direction")
    x_new = m + rel * scale[:, None]
    mid_rel = placed.midpoint_x - m
    mr, mb, mp = _spherical(mid_rel, axis, e1, e2)
    # midpoints: same scale as the nearer end vertex of their cell
    cell_scale = 0.5 * (scale[placed.cells[:, 0]] + scale[placed.cells[:, 1]])
    out = replace(placed, x=x_new, midpoint_x=m + mid_rel * cell_scale[:, None], centre=m.copy(), axis=axis.copy())
    info = {
        "morph_centre": m.tolist(),
        "fill": params.fill,
        "clearance_mm": clearance,
        "scale_min": float(scale.min()),
        "scale_max": float(scale.max()),
        "scale_mean": float(scale.mean()),
        "available_distance_mm": {"min": float(rho.min()), "max": float(rho.max())},
    }
    return Placement(geometry=out, scale=scale, centre=m, transform=T, info=info)


def wall_gaps(points: np.ndarray, anatomy, *, wire_radius_mm: float, wall_thickness_mm: float) -> np.ndarray:
    """Gap of each point's wire surface to the wall surface, mm.

    The distance to the mid-surface minus ``r_wire + t/2``; negative = penetration.
    """
    from contour_fenicsx.contact import _kernels as K  # lazy: the contact package loads dolfinx and numba

    P = np.ascontiguousarray(anatomy.points, dtype=float)
    T = np.ascontiguousarray(anatomy.triangles, dtype=np.int64)
    tri = P[T]
    cen = tri.mean(axis=1)
    rad = np.max(np.linalg.norm(tri - cen[:, None, :], axis=2))
    tree = cKDTree(cen)
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
    d0, _ = tree.query(pts)
    cand = tree.query_ball_point(pts, d0 + rad)
    pairs = np.array([(i, k) for i, ks in enumerate(cand) for k in ks], dtype=np.int64).reshape(-1, 2)
    dist, _, _ = K.points_to_triangles(pts, P, T, pairs)
    return np.abs(dist) - wire_radius_mm - 0.5 * wall_thickness_mm


def wire_lengths(geometry, x: np.ndarray | None = None) -> np.ndarray:
    """Polyline length of each wire (vertex order of ``geometry``; ``x`` default: its own points)."""
    x = geometry.x if x is None else x
    seg = np.linalg.norm(x[geometry.cells[:, 1]] - x[geometry.cells[:, 0]], axis=1)
    return np.bincount(geometry.cell_wire, weights=seg, minlength=geometry.params.n_wires)


def placement_report(
    placement: Placement,
    reference,
    anatomy,
    *,
    wall_thickness_mm: float = 0.5,
    rim_tolerance_mm: float = 0.05,
) -> dict:
    """What the geometric placement gets right and what it cannot guarantee.

    The same neck metrics as the FEM deployment (eqs. 16-18, with the same
    rim contact criterion), plus the violations a mechanical solution
    excludes by construction: wire stretch (Nitinol wires are practically
    inextensible: the FEM wires change length by ~EA^-1 N, i.e. < 0.1 %),
    wall penetration (negative wire-wall gaps) and wire-wire interpenetration.

    Args:
        placement: Result of :func:`fast_placement`.
        reference: The undeployed braid it was made from.
        anatomy: The anatomy.
        wall_thickness_mm: Wall thickness (gap convention of the contact engine).
        rim_tolerance_mm: Gap still counted as contact on the rim.
    """
    geo = placement.geometry
    r = 0.5 * geo.params.wire_diameter_mm
    L0 = wire_lengths(reference)
    L1 = wire_lengths(geo)
    stretch = L1 / L0 - 1.0
    seg0 = np.linalg.norm(reference.x[reference.cells[:, 1]] - reference.x[reference.cells[:, 0]], axis=1)
    seg1 = np.linalg.norm(geo.x[geo.cells[:, 1]] - geo.x[geo.cells[:, 0]], axis=1)
    local = seg1 / seg0 - 1.0
    gaps = wall_gaps(geo.x, anatomy, wire_radius_mm=r, wall_thickness_mm=wall_thickness_mm)
    diag = braid_diagnostics(geo)
    out = {
        "wire_stretch": {"min": float(stretch.min()), "mean": float(stretch.mean()), "max": float(stretch.max())},
        "element_stretch": {"min": float(local.min()), "max": float(local.max())},
        "wall_gap_mm": {"min": float(gaps.min()), "median": float(np.median(gaps))},
        "fraction_vertices_penetrating_wall": float(np.mean(gaps < 0.0)),
        "min_wire_clearance_mm": float(diag.min_clearance_mm),
        "n_interpenetrating_crossings": int(diag.n_interpenetrating_crossings),
    }
    if anatomy.neck is not None:
        c = geo.cells
        tri = np.asarray(anatomy.triangles)
        patches = [anatomy.points[tri[t]] for t in rim_patches(tri, anatomy.neck.rim_vertices)]
        chi = rim_contact_indicator(anatomy.rim_points, geo.x[c[:, 0]], geo.x[c[:, 1]], wire_radius_mm=r,
                                    wall_thickness_mm=wall_thickness_mm, tolerance_mm=rim_tolerance_mm,
                                    patches=patches)
        m = neck_coverage(anatomy.rim_points, chi)
        out.update({"eta_cov": m["eta_cov"], "g_max_mm": m["g_max"], "A_neck_eq_mm2": m["A_neck_eq"],
                    "A_contact_eq_mm2": m["A_contact_eq"], "rim_tolerance_mm": rim_tolerance_mm})
        out.update(neck_porosity_metrics(anatomy.rim_points, geo.x[c[:, 0]], geo.x[c[:, 1]], wire_radius_mm=r,
                                         normal=anatomy.neck.normal, origin=anatomy.neck.center))
    return out
