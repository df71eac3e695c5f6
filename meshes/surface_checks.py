"""Checks of triangulated surfaces that refuse bad input (pure numpy).

Used by the anatomy import (raw segmentations), the anatomy container and
the wall model (before any assembly): degenerate triangles, non-manifold
edges and vertices, inconsistent orientation, self-intersections, damaged
coordinates, surfaces in the wrong unit and sacs that no device suits are
found here and reported with an :class:`~contour_fenicsx.errors.InputError`
that names the problem and where it is. The facts they rest on (edges,
orientation, areas) are in :mod:`contour_fenicsx.geometry`.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import (
    EdgeTopology,
    edge_topology,
    edge_triangle_pairs,
    orientation_components,
    self_intersections,
    triangle_areas,
)

#: Smallest extent (largest bounding-box side), in mm, of a surface taken as mm: the smallest Contour device
#: is 5 mm across, so a whole lumen surface (sac and vessels) smaller than this cannot hold one.
MIN_EXTENT_MM = 4.0

#: Smallest and largest Contour device diameters, mm.
DEVICE_DIAMETER_RANGE_MM = (5.0, 14.0)

#: A device of diameter D suits a sac of equivalent diameter d when ``lo d <= D <= hi d`` (the deployment's
#: size check warns outside this band).
DEVICE_TO_SAC_RATIO = (0.6, 1.6)

#: Coordinates larger than this (in any unit) are damage, not anatomy (1 km in mm, 1 m in micrometres).
MAX_COORDINATE = 1e6


def check_surface(
    points: np.ndarray,
    triangles: np.ndarray,
    *,
    what: str = "surface",
    min_area: float | None = None,
    require_consistent_orientation: bool = True,
) -> EdgeTopology:
    """Raise :class:`InputError` if the surface cannot carry a shell or contact.

    Checks: shapes and index range, degenerate triangles (repeated vertices
    or area below ``min_area``, default 1e-10 times the mean area),
    non-manifold edges (shared by more than two triangles), and consistent
    orientation of neighbouring triangles.

    Returns:
        The edge topology, for callers that need it next.
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{what}: points must have shape (n, 3), got {p.shape}")
    if len(t) == 0:
        raise InputError(f"{what}: the surface has no triangles")
    if t.ndim != 2 or t.shape[1] != 3:
        raise InputError(f"{what}: cells must be triangles (n, 3), got shape {t.shape}")
    if t.min() < 0 or t.max() >= len(p):
        raise InputError(f"{what}: triangle vertex indices outside 0..{len(p) - 1}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what}: points contain NaN or infinite coordinates")
    rep = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])
    areas = triangle_areas(p, t)
    tol = min_area if min_area is not None else 1e-10 * float(np.mean(areas))
    degenerate = np.flatnonzero(rep | (areas <= tol))
    if len(degenerate):
        i = int(degenerate[0])
        raise InputError(
            f"{what}: {len(degenerate)} degenerate triangle(s) (zero area or repeated vertex), first is #{i} "
            f"at {np.round(p[t[i]].mean(axis=0), 4).tolist()}; clean or remesh the surface"
        )
    topo = edge_topology(t)
    bad = np.flatnonzero(topo.face_count > 2)
    if len(bad):
        a, b = topo.edges[bad[0]]
        raise InputError(
            f"{what}: {len(bad)} non-manifold edge(s) shared by more than two triangles, first between "
            f"points {np.round(p[a], 4).tolist()} and {np.round(p[b], 4).tolist()}; the wall must be a manifold "
            "surface: repair the segmentation (remove internal faces or duplicated sheets)"
        )
    if require_consistent_orientation:
        flip, consistent = orientation_components(t)
        if not consistent:
            raise InputError(f"{what}: the surface is not orientable; it cannot be a vessel wall")
        if np.any(flip):
            i = int(np.flatnonzero(flip)[0])
            raise InputError(
                f"{what}: triangles are inconsistently oriented ({int(flip.sum())} disagree with their "
                f"neighbours, first #{i}); reorient them consistently (the anatomy import does this)"
            )
    return topo


def check_vertex_manifold(points: np.ndarray, triangles: np.ndarray, *, what: str = "surface") -> None:
    """Refuse vertices where two sheets touch (their triangles form more than one fan)."""
    t = np.asarray(triangles, dtype=np.int64)
    m = len(t)
    topo = edge_topology(t)
    inner, t0, t1 = edge_triangle_pairs(topo)
    rows, cols = [], []
    for k in (0, 1):  # both ends of each interior edge join the two triangles' corners there
        v = topo.edges[inner, k]
        c0 = 3 * t0 + np.argmax(t[t0] == v[:, None], axis=1)
        c1 = 3 * t1 + np.argmax(t[t1] == v[:, None], axis=1)
        rows.append(c0)
        cols.append(c1)
    r, c = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(len(r)), (r, c)), shape=(3 * m, 3 * m))
    _, lab = connected_components(g, directed=False)
    corner_vertex = t.reshape(-1)
    fans = np.unique(np.c_[corner_vertex, lab], axis=0)[:, 0]
    count = np.bincount(fans, minlength=len(points))
    bad = np.flatnonzero(count > 1)
    if len(bad):
        raise InputError(
            f"{what}: {len(bad)} non-manifold vertex(es) where separate sheets of the surface touch, first at "
            f"{np.round(points[bad[0]], 4).tolist()}; repair the segmentation so that the wall is one manifold surface"
        )


def check_units(points: np.ndarray, *, what: str = "surface") -> None:
    """Refuse a surface whose size says it is not in mm.

    Less than 0.2 units across: metres (an aneurysm with its vessels is
    10-80 mm). From 0.2 to :data:`MIN_EXTENT_MM`: centimetres, since in mm
    it would be smaller than the smallest device (or inches: the message
    gives both factors). More than 1000 units:
    micrometres. A surface in centimetres that is 4-8 units across passes
    this check; the deployment's size check then warns that the device is
    far too large for the sac.
    """
    extent = float(np.max(np.ptp(points, axis=0)))
    if extent < 0.2:
        raise InputError(
            f"{what} is only {extent:.3g} units across: that looks like metres, not mm; scale by 1000 (--scale 1000)"
        )
    if extent < MIN_EXTENT_MM:
        raise InputError(
            f"{what} is only {extent:.3g} units across: as mm it could not hold the smallest (5 mm) device, so it "
            f"looks like centimetres or inches, not mm; scale by 10 (--scale 10) for centimetres, by 25.4 "
            f"(--scale 25.4) for inches"
        )
    if extent > 1000.0:
        raise InputError(
            f"{what} is {extent:.3g} units across: that looks like micrometres, not mm; scale by 0.001 (--scale 0.001)"
        )


def check_coordinates(points: np.ndarray, *, what: str = "surface") -> None:
    """Refuse NaN, infinite or huge (above :data:`MAX_COORDINATE`) coordinates, naming the first such point."""
    p = np.asarray(points, dtype=float)
    bad = ~np.all(np.isfinite(p), axis=1)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{what}: {int(bad.sum())} point(s) with NaN or infinite coordinates, first #{i} {p[i].tolist()}; "
            "repair the surface or export it again"
        )
    big = np.abs(p).max(axis=1) > MAX_COORDINATE
    if np.any(big):
        i = int(np.flatnonzero(big)[0])
        raise InputError(
            f"{what}: {int(big.sum())} point(s) with huge coordinates, first #{i} at {np.round(p[i], 3).tolist()} "
            f"(beyond {MAX_COORDINATE:g} in any unit): damaged points, not anatomy; repair the surface or export it again"
        )


def check_self_intersections(points: np.ndarray, triangles: np.ndarray, *, what: str = "surface") -> None:
    """Refuse a surface whose triangles pass through each other (see :func:`~contour_fenicsx.geometry.self_intersections`)."""
    pairs = self_intersections(points, triangles)
    if len(pairs):
        p, t = np.asarray(points, dtype=float), np.asarray(triangles, dtype=np.int64)
        i, j = (int(x) for x in pairs[0])
        where = np.round(0.5 * (p[t[i]].mean(axis=0) + p[t[j]].mean(axis=0)), 3).tolist()
        raise InputError(
            f"{what}: the surface intersects itself ({len(pairs)} pair(s) of triangles pass through each other, "
            f"the first near {where}); repair the segmentation so that the wall does not cross itself"
        )


def check_sac_size(volume_mm3: float, *, what: str = "surface") -> None:
    """Refuse a sac that no Contour device size suits (see :data:`DEVICE_DIAMETER_RANGE_MM`, :data:`DEVICE_TO_SAC_RATIO`).

    The sac's equivalent diameter is that of the sphere of its volume.
    """
    d = (6.0 * max(float(volume_mm3), 0.0) / np.pi) ** (1.0 / 3.0)
    (d_min, d_max), (lo, hi) = DEVICE_DIAMETER_RANGE_MM, DEVICE_TO_SAC_RATIO
    hint = ("check the units (--scale) and that the neck plane (--neck-point, --neck-normal) or the rim points cut "
            "off the whole sac")
    if hi * d < d_min:
        raise InputError(
            f"{what}: the sac (volume {volume_mm3:.3g} mm^3, equivalent diameter {d:.3g} mm) is too small for the "
            f"smallest device ({d_min:g} mm needs a sac of at least {d_min / hi:.3g} mm); {hint}"
        )
    if lo * d > d_max:
        raise InputError(
            f"{what}: the sac (volume {volume_mm3:.4g} mm^3, equivalent diameter {d:.3g} mm) is too large for the "
            f"largest device ({d_max:g} mm suits a sac of at most {d_max / lo:.3g} mm); {hint}"
        )


__all__ = [
    "DEVICE_DIAMETER_RANGE_MM",
    "DEVICE_TO_SAC_RATIO",
    "MAX_COORDINATE",
    "MIN_EXTENT_MM",
    "check_coordinates",
    "check_sac_size",
    "check_self_intersections",
    "check_surface",
    "check_units",
    "check_vertex_manifold",
]
