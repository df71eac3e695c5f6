"""Topology checks and repairs for triangulated surfaces (pure numpy).

Used by the anatomy import (raw segmentations) and by the wall model (before
any assembly): non-manifold edges, degenerate triangles, inconsistent
orientation and open boundaries are found here and reported with a message
that names the problem and where it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contour_fenicsx.errors import InputError


@dataclass(frozen=True)
class EdgeTopology:
    """Unique undirected edges of a triangle mesh and their incidences.

    Attributes:
        edges: (m, 2) sorted vertex pairs.
        face_count: (m,) number of triangles sharing each edge.
        tri_edges: (n, 3) edge index of each triangle side (v0v1, v1v2, v2v0).
    """

    edges: np.ndarray
    face_count: np.ndarray
    tri_edges: np.ndarray


def edge_topology(triangles: np.ndarray) -> EdgeTopology:
    """Unique edges of ``triangles`` (n, 3) and how many triangles share each."""
    tri = np.asarray(triangles, dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3:
        raise InputError(f"triangles must have shape (n, 3), got {tri.shape}")
    sides = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1).reshape(-1, 2)
    key = np.sort(sides, axis=1)
    edges, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return EdgeTopology(edges=edges, face_count=counts, tri_edges=inverse.reshape(-1, 3))


def triangle_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area of each triangle."""
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    return 0.5 * np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1)


def triangle_quality(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Shape quality 4 sqrt(3) A / (sum of squared edge lengths): 1 equilateral, 0 degenerate."""
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    a = triangle_areas(p, t)
    l2 = (
        np.sum((p[t[:, 1]] - p[t[:, 0]]) ** 2, axis=1)
        + np.sum((p[t[:, 2]] - p[t[:, 1]]) ** 2, axis=1)
        + np.sum((p[t[:, 0]] - p[t[:, 2]]) ** 2, axis=1)
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        q = 4.0 * np.sqrt(3.0) * a / l2
    return np.nan_to_num(q, nan=0.0)


def boundary_loops(triangles: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges used by one triangle), as ordered vertex arrays.

    The loops follow the triangles' orientation. Raises InputError if the
    boundary is not a union of simple closed loops (a vertex on more than
    two boundary edges).
    """
    tri = np.asarray(triangles, dtype=np.int64)
    topo = edge_topology(tri)
    bmask = topo.face_count == 1
    if not np.any(bmask):
        return []
    # directed boundary edges in triangle orientation
    sides = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1).reshape(-1, 2)
    is_b = bmask[topo.tri_edges.reshape(-1)]
    directed = sides[is_b]
    nxt: dict[int, int] = {}
    for a, b in directed:
        if a in nxt:
            raise InputError(
                f"surface boundary is not a set of simple loops: vertex {a} starts two boundary edges "
                "(two holes touch at a point); repair the surface so that open ends are separate"
            )
        nxt[int(a)] = int(b)
    loops = []
    seen: set[int] = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start:
            if v in seen or v not in nxt:
                raise InputError("surface boundary edges do not close into loops; the surface is broken")
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def orientation_components(triangles: np.ndarray) -> tuple[np.ndarray, bool]:
    """Propagate orientation over edge-connected triangles.

    Returns:
        (flip, consistent): ``flip[i]`` says whether triangle ``i`` must be
        reversed to agree with the first triangle of its connected component;
        ``consistent`` is False when that is impossible (a non-orientable
        surface such as a Moebius strip).
    """
    tri = np.asarray(triangles, dtype=np.int64)
    topo = edge_topology(tri)
    n = len(tri)
    # for each edge, the (triangle, side) uses; sign +1 if the triangle runs the edge low->high
    sides = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1).reshape(-1, 2)
    sign = np.where(sides[:, 0] < sides[:, 1], 1, -1)
    e = topo.tri_edges.reshape(-1)
    order = np.argsort(e, kind="stable")
    e_sorted = e[order]
    starts = np.searchsorted(e_sorted, np.arange(len(topo.edges)))
    ends = np.searchsorted(e_sorted, np.arange(len(topo.edges)), side="right")
    flip = np.zeros(n, dtype=bool)
    visited = np.zeros(n, dtype=bool)
    consistent = True
    for seed in range(n):
        if visited[seed]:
            continue
        visited[seed] = True
        stack = [seed]
        while stack:
            t = stack.pop()
            for s in range(3):
                k = 3 * t + s
                ei = e[k]
                for j in order[starts[ei]:ends[ei]]:
                    u = j // 3
                    if u == t:
                        continue
                    # neighbours agree when they run the shared edge in opposite directions
                    my = sign[k] * (-1 if flip[t] else 1)
                    want_flip = (sign[j] == my)
                    if not visited[u]:
                        visited[u] = True
                        flip[u] = want_flip
                        stack.append(u)
                    elif flip[u] != want_flip:
                        consistent = False
    return flip, consistent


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


def edge_triangle_pairs(topo: EdgeTopology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The interior (two-triangle) edges and their two triangles.

    Returns:
        (edges, t0, t1): indices into ``topo.edges`` of the edges shared by
        exactly two triangles, and those triangles.
    """
    e = topo.tri_edges.reshape(-1)
    order = np.argsort(e, kind="stable")
    start = np.searchsorted(e[order], np.arange(len(topo.edges)))
    inner = np.flatnonzero(topo.face_count == 2)
    return inner, order[start[inner]] // 3, order[start[inner] + 1] // 3


def triangle_components(triangles: np.ndarray, *, cut_edges: np.ndarray | None = None) -> np.ndarray:
    """Label of the edge-connected component of each triangle.

    Args:
        triangles: (n, 3) vertex indices.
        cut_edges: Optional boolean mask over ``edge_topology(triangles).edges``:
            triangles are not connected across these edges.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    tri = np.asarray(triangles, dtype=np.int64)
    topo = edge_topology(tri)
    inner, t0, t1 = edge_triangle_pairs(topo)
    if cut_edges is not None:
        keep = ~np.asarray(cut_edges, dtype=bool)[inner]
        t0, t1 = t0[keep], t1[keep]
    g = coo_matrix((np.ones(len(t0)), (t0, t1)), shape=(len(tri), len(tri)))
    return connected_components(g, directed=False)[1]


def ray_crossings(points: np.ndarray, triangles: np.ndarray, origin, direction) -> np.ndarray:
    """Sorted distances ``s > 0`` at which the ray ``origin + s d`` (``d`` the unit ``direction``) crosses the
    triangles (Moller-Trumbore; a crossing on or next to a shared edge is counted by both triangles).
    """
    d = np.asarray(direction, float)
    nd = float(np.linalg.norm(d))
    if not (np.isfinite(nd) and nd > 0):
        raise InputError(f"ray_crossings: the direction must be a nonzero vector, got {direction!r}")
    d = d / nd
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(tri) == 0:
        return np.zeros(0)
    v0, v1, v2 = (np.asarray(points, float)[tri[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.einsum("ij,ij->i", e1, e1) * np.einsum("ij,ij->i", e2, e2)
    ok = np.abs(det) > 1e-12 * np.sqrt(scale)  # not parallel to the triangle
    inv = np.zeros_like(det)
    inv[ok] = 1.0 / det[ok]
    s = np.asarray(origin, float) - v0
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * (q @ d)
    t = inv * np.einsum("ij,ij->i", e2, q)
    tol = 1e-10  # a ray through an edge or a vertex is not lost between its triangles to round-off
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t > 0)
    return np.sort(t[hit])
