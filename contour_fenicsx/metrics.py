"""Deployment metrics of the paper (eqs. 16-18) and the rim contact criterion.

The neck rim is an ordered closed polyline ``rim_points`` of shape (n, 3)
(the last point connects back to the first). Each rim point carries an arc
length weight: half the length of each of its two adjacent rim segments, so
that the weights add up to the rim length ``L_neck``. With ``chi_i`` = 1 where
the device is in contact at rim point ``i``:

* rim coverage (eq. 16): ``eta_cov = sum_i chi_i w_i / L_neck``;
* largest uncovered continuous arc (eq. 17): the largest sum of ``w_i`` over a
  maximal run of consecutive uncovered points; runs wrap across the start of
  the polyline;
* equivalent areas (eq. 18): ``A_neck_eq = L_neck^2 / (4 pi)`` and
  ``A_contact_eq = eta_cov A_neck_eq``;
* neck porosity (:func:`neck_porosity_metrics`, method in
  :mod:`contour_fenicsx.porosity`): the fraction of the orifice shaded by the
  wires projected along the neck normal, the pores per mm^2 and their mean
  hydraulic diameter.

Contact criterion (:func:`rim_contact_indicator`): a rim point is a vertex of
the wall mesh, so the device is in contact there when the rim *vertex* is in
contact, i.e. when the surface of some wire comes within the contact tolerance
of the wall's surface on the triangles that share the vertex (its patch). That
is when the wall's finite element model gives the vertex a contact force: the
force of a wire-wall contact point on a triangle is shared by the triangle's
three vertices. The gap convention is the contact pairs' (gap = distance to
the wall's mid-surface - r_wire - t/2).

Without the patches the criterion falls back to the rim point itself (the
wire must come within the tolerance of the rim point): a stricter test that a
braid can fail everywhere while it presses on the wall all around the rim,
because a rim point usually lies in a pore of the braid, a fraction of a
millimetre beside the nearest wire (docs/deploy.md gives both on the Case I
seats).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from contour_fenicsx.errors import InputError
from contour_fenicsx.porosity import neck_porosity


def _rim_weights(rim_points: np.ndarray) -> tuple[np.ndarray, float]:
    p = np.asarray(rim_points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise InputError(f"rim_points must be an ordered closed polyline of shape (n >= 3, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("rim_points contain NaN or infinite coordinates")
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)  # segment i: p_i -> p_{i+1}
    L = float(seg.sum())
    if L <= 0.0:
        raise InputError("the neck rim has zero length")
    w = 0.5 * (seg + np.roll(seg, 1))
    return w, L


def neck_coverage(rim_points: np.ndarray, in_contact: np.ndarray) -> dict[str, float]:
    """Rim coverage metrics of the paper (eqs. 16-18).

    Args:
        rim_points: Ordered closed polyline (n, 3), mm; the first point is
            not repeated at the end.
        in_contact: Boolean per rim point: is the device in contact there.

    Returns:
        ``eta_cov`` (-), ``g_max`` (mm, largest uncovered arc length),
        ``A_neck_eq`` and ``A_contact_eq`` (mm^2), and ``L_neck`` (mm).
    """
    w, L = _rim_weights(rim_points)
    chi = np.asarray(in_contact)
    if chi.shape != (len(w),):
        raise InputError(f"in_contact must have one entry per rim point ({len(w)}), got shape {chi.shape}")
    chi = chi.astype(bool)
    # (a whole rim covered is 1 exactly, not the round-off of its weights' sum over their total)
    eta = 1.0 if np.all(chi) else min(1.0, float(np.sum(w[chi]) / L))
    if np.all(chi):
        g_max = 0.0
    elif not np.any(chi):
        g_max = L
    else:
        # rotate so that the polyline starts at a covered point: runs cannot wrap
        start = int(np.flatnonzero(chi)[0])
        c = np.roll(chi, -start)
        ww = np.roll(w, -start)
        g_max = 0.0
        run = 0.0
        for covered, wi in zip(c, ww):
            if covered:
                g_max = max(g_max, run)
                run = 0.0
            else:
                run += wi
        g_max = max(g_max, run)
    A_neck = L * L / (4.0 * math.pi)
    return {
        "eta_cov": eta,
        "g_max": float(g_max),
        "A_neck_eq": A_neck,
        "A_contact_eq": eta * A_neck,
        "L_neck": L,
    }


def neck_porosity_metrics(
    rim_points: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    *,
    wire_radius_mm: float,
    normal: np.ndarray,
    origin: np.ndarray | None = None,
) -> dict[str, float]:
    """The neck porosity keys of ``metrics.json`` (:func:`contour_fenicsx.porosity.neck_porosity`).

    Args:
        rim_points: The neck rim (n, 3), mm; on the neck plane it is the orifice.
        seg_a: First end points of the device's wire segments, mm.
        seg_b: Their second end points, mm.
        wire_radius_mm: Wire radius.
        normal: Neck normal (into the sac), the projection direction.
        origin: A point of the neck plane (default: the rim's mean).

    Returns:
        ``neck_metal_coverage`` (-), ``neck_pore_density_per_mm2`` and
        ``neck_mean_pore_diameter_mm`` (mean hydraulic diameter of the pores);
        NaN where a coordinate is not finite.
    """
    if not (np.all(np.isfinite(np.asarray(seg_a, dtype=float))) and np.all(np.isfinite(np.asarray(seg_b, dtype=float)))
            and np.all(np.isfinite(np.asarray(rim_points, dtype=float)))):
        nan = float("nan")  # a state that went non-finite has no porosity (the other metrics say why)
        return {"neck_metal_coverage": nan, "neck_pore_density_per_mm2": nan, "neck_mean_pore_diameter_mm": nan}
    p = neck_porosity(rim_points, seg_a, seg_b, wire_radius_mm=wire_radius_mm, normal=normal, origin=origin)
    return {
        "neck_metal_coverage": p.metal_coverage,
        "neck_pore_density_per_mm2": p.pore_density_per_mm2,
        "neck_mean_pore_diameter_mm": p.mean_pore_diameter_mm,
    }


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(den > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[:, None] * ab
    return np.linalg.norm(p - q, axis=1)


def distance_to_segments(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest of the segments ``seg_a[k] -> seg_b[k]``."""
    pts = np.asarray(points, dtype=float)
    a = np.asarray(seg_a, dtype=float)
    b = np.asarray(seg_b, dtype=float)
    if len(a) == 0:
        return np.full(len(pts), np.inf)
    mid = 0.5 * (a + b)
    half = 0.5 * np.linalg.norm(b - a, axis=1)
    tree = cKDTree(mid)
    out = np.full(len(pts), np.inf)
    # the nearest segment's midpoint lies within d_nearest_mid + max half-length
    d0, _ = tree.query(pts)
    hmax = float(half.max())
    for i, p in enumerate(pts):
        cand = tree.query_ball_point(p, d0[i] + hmax)
        cand = np.asarray(cand, dtype=np.int64)
        d = _point_segment_distance(np.broadcast_to(p, (len(cand), 3)), a[cand], b[cand])
        out[i] = d.min()
    return out


def point_triangle_distance(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distance from ``points[k]`` (m, 3) to the triangle ``triangles[k]`` (m, 3, 3), for each k.

    The point's projection on the triangle's plane when it falls inside the
    triangle, else the nearest of the three edges. A degenerate triangle
    (zero area) is measured by its edges.
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=float)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 0
    safe = np.where(ok, nn, 1.0)
    h = np.einsum("ij,ij->i", p - a, n) / safe
    q = p - h[:, None] * n  # projection on the plane
    # barycentric signs: q is inside when it lies on the inner side of every edge
    inside = ok.copy()
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, q - u), n) >= 0.0
    d_plane = np.abs(h) * np.sqrt(safe)
    d_edge = np.minimum(np.minimum(_point_segment_distance(p, a, b), _point_segment_distance(p, b, c)),
                        _point_segment_distance(p, c, a))
    return np.where(inside, d_plane, d_edge)


def rim_patches(triangles: np.ndarray, rim_vertices: np.ndarray) -> list[np.ndarray]:
    """For each rim vertex, the indices of the wall triangles that share it (its patch).

    Args:
        triangles: (m, 3) vertex indices of the wall's triangles.
        rim_vertices: (n,) vertex indices of the rim, in rim order.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    rv = np.asarray(rim_vertices, dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3:
        raise InputError(f"triangles must have shape (m, 3), got {tri.shape}")
    flat = tri.ravel()
    order = np.argsort(flat, kind="stable")
    lo = np.searchsorted(flat[order], rv, side="left")
    hi = np.searchsorted(flat[order], rv, side="right")
    out = [np.unique(order[i:j] // 3) for i, j in zip(lo, hi)]
    missing = [int(v) for v, o in zip(rv, out) if len(o) == 0]
    if missing:
        raise InputError(f"rim vertices {missing[:5]} belong to no wall triangle")
    return out


def _rows3(x) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, dtype=float).reshape(-1, 3))


def segment_segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance between the segments ``p1[k] -> q1[k]`` and ``p2[k] -> q2[k]`` (each (m, 3)), for each k.

    The contact search's closest-point kernel
    (``segment_segment_closest`` of the contact kernels): robust for parallel
    segments; a segment of zero length is a point.
    """
    from contour_fenicsx.contact._kernels import segment_segment_distances  # lazy: contact loads numba and dolfinx

    return segment_segment_distances(_rows3(p1), _rows3(q1), _rows3(p2), _rows3(q2))


def segment_triangle_distance(a: np.ndarray, b: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distance from the segment ``a[k] -> b[k]`` (each (m, 3)) to the triangle ``triangles[k]`` (m, 3, 3).

    Zero where the segment crosses the triangle; else the nearest of its two
    end points to the triangle and of the segment to the triangle's three
    edges (the contact search's exact kernel,
    ``_segment_triangle_dist2`` of the contact kernels).
    """
    from contour_fenicsx.contact._kernels import segment_triangle_distances  # lazy: contact loads numba and dolfinx

    t = np.ascontiguousarray(np.asarray(triangles, dtype=float).reshape(-1, 3, 3))
    return segment_triangle_distances(_rows3(a), _rows3(b), t)


def rim_gaps(
    rim_points: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    *,
    wire_radius_mm: float,
    wall_thickness_mm: float,
    patches: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """The wire-wall gap at each rim point (mm; negative: pressed into the wall).

    Args:
        rim_points: (n, 3) rim on the wall mid-surface (deformed), mm.
        seg_a: First end points of the device's wire segments (deformed), mm.
        seg_b: Their second end points, mm.
        wire_radius_mm: Wire radius.
        wall_thickness_mm: Wall thickness (the rim is on the mid-surface).
        patches: Per rim point, the (k, 3, 3) corner coordinates of the wall
            triangles around it (:func:`rim_patches`): the gap is then the
            wires' gap to that patch (exact distances between the wire
            segments and the triangles). Without them, the gap to the rim
            point.
    """
    for name, v in (("wire_radius_mm", wire_radius_mm), ("wall_thickness_mm", wall_thickness_mm)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name} must be positive, got {v}")
    offset = wire_radius_mm + 0.5 * wall_thickness_mm
    pts = np.asarray(rim_points, dtype=float)
    d_point = distance_to_segments(pts, seg_a, seg_b)
    if patches is None:
        return d_point - offset
    if len(patches) != len(pts):
        raise InputError(f"patches must have one entry per rim point ({len(pts)}), got {len(patches)}")
    a = np.asarray(seg_a, dtype=float)
    b = np.asarray(seg_b, dtype=float)
    if len(a) == 0:
        return d_point - offset
    mid = 0.5 * (a + b)
    hmax = float(0.5 * np.linalg.norm(b - a, axis=1).max())
    tree = cKDTree(mid)
    out = np.empty(len(pts))
    for i, (x, tri) in enumerate(zip(pts, patches)):
        tri = np.asarray(tri, dtype=float).reshape(-1, 3, 3)
        R = float(np.linalg.norm(tri - x, axis=2).max())
        # a segment farther than d_point + R from the rim point cannot come closer to its patch than the
        # nearest segment does (the rim point is a corner of the patch)
        cand = np.asarray(tree.query_ball_point(x, d_point[i] + R + hmax), dtype=np.int64)
        ks = np.repeat(cand, len(tri))
        kt = np.tile(np.arange(len(tri)), len(cand))
        d = segment_triangle_distance(a[ks], b[ks], tri[kt])
        out[i] = min(float(d.min(initial=np.inf)), d_point[i])
    return out - offset


def rim_contact_indicator(
    rim_points: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    *,
    wire_radius_mm: float,
    wall_thickness_mm: float,
    tolerance_mm: float,
    patches: Sequence[np.ndarray] | None = None,
) -> np.ndarray:
    """Which rim points the device touches (see the module docstring): ``rim_gaps(...) <= tolerance_mm``.

    The arguments are those of :func:`rim_gaps` (with ``patches``, the vertex
    criterion; without, the stricter point criterion), and ``tolerance_mm``,
    the largest wire-wall gap still counted as contact (mm).
    """
    if not (math.isfinite(tolerance_mm) and tolerance_mm >= 0):
        raise InputError(f"tolerance_mm must be >= 0, got {tolerance_mm}")
    g = rim_gaps(rim_points, seg_a, seg_b, wire_radius_mm=wire_radius_mm, wall_thickness_mm=wall_thickness_mm,
                 patches=patches)
    return g <= tolerance_mm
