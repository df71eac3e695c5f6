"""Facts about triangulated surfaces and their repairs (numpy, with scipy's sparse graphs and k-d trees).

Everything the anatomy generation, the surface import, the anatomy container
and the wall meshes need to know about a triangle surface lives here, once:

* topology: unique edges and their incidences (:func:`edge_topology`), the
  interior edges with their two triangles, edge-connected components,
  boundary loops, loops along labelled interfaces;
* orientation: :func:`orientation_components` makes neighbours agree,
  :func:`orient_outward` then picks the outward side (its docstring states
  the one criterion used everywhere);
* measures: triangle areas and shape quality, dihedral angles, lengths,
  vector areas and centroids of loops, enclosed volumes;
* queries: ray-surface crossings, nearest hits of a bundle of rays, nearest
  points of a point cloud, triangles that pass through each other;
* repairs: merging duplicate points, dropping unused points.

No dolfinx or gmsh here: the functions take ``points`` (n, 3) and
``triangles`` (m, 3) arrays and can be used on any rank.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from contour_fenicsx.errors import InputError

# ---------------------------------------------------------------------------
# topology
# ---------------------------------------------------------------------------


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
    tri = np.asarray(triangles, dtype=np.int64)
    topo = edge_topology(tri)
    inner, t0, t1 = edge_triangle_pairs(topo)
    if cut_edges is not None:
        keep = ~np.asarray(cut_edges, dtype=bool)[inner]
        t0, t1 = t0[keep], t1[keep]
    g = coo_matrix((np.ones(len(t0)), (t0, t1)), shape=(len(tri), len(tri)))
    return connected_components(g, directed=False)[1]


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


def edge_loops(edges: np.ndarray) -> list[np.ndarray]:
    """Chain undirected edges (k, 2) into closed vertex loops; InputError if they do not close."""
    adj: dict[int, list[int]] = {}
    for a, b in np.asarray(edges, dtype=np.int64):
        adj.setdefault(int(a), []).append(int(b))
        adj.setdefault(int(b), []).append(int(a))
    bad = [v for v, nb in adj.items() if len(nb) != 2]
    if bad:
        raise InputError(f"the edges do not form simple closed loops (vertex {bad[0]} has {len(adj[bad[0]])} edges)")
    loops, seen = [], set()
    for start in sorted(adj):
        if start in seen:
            continue
        loop, prev, v = [start], -1, start
        seen.add(start)
        while True:
            a, b = adj[v]
            nxt = a if a != prev else b
            if nxt == start:
                break
            loop.append(nxt)
            seen.add(nxt)
            prev, v = v, nxt
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def interface_loops(triangles: np.ndarray, labels: np.ndarray, a: int, b: int) -> list[np.ndarray]:
    """Closed vertex loops along the edges shared by a triangle labelled ``a`` and one labelled ``b``."""
    t = np.asarray(triangles, dtype=np.int64)
    topo = edge_topology(t)
    lab = np.asarray(labels)
    inner, t0, t1 = edge_triangle_pairs(topo)
    sel = ((lab[t0] == a) & (lab[t1] == b)) | ((lab[t0] == b) & (lab[t1] == a))
    if not np.any(sel):
        return []
    return edge_loops(topo.edges[inner[sel]])


# ---------------------------------------------------------------------------
# orientation
# ---------------------------------------------------------------------------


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


def orient_outward(
    points: np.ndarray,
    triangles: np.ndarray,
    *,
    normal_hint: np.ndarray | tuple[float, float, float] | None = None,
    what: str = "surface",
) -> tuple[np.ndarray, int]:
    """A consistently oriented copy of ``triangles`` with its normals outward.

    Neighbouring triangles are first made to agree
    (:func:`orientation_components`); then the whole surface is reversed if
    it points inward. **Outward** means: the surface closed by flat fans over
    its boundary loops (:func:`enclosed_volume`) encloses a positive volume.
    This is the one criterion of the package, chosen because it is the
    definition of the lumen: it does not depend on an origin, it is the exact
    enclosed volume for a closed surface, and for a vessel tree with open ends
    it is the volume of the lumen capped at its outlets, so a short or
    strongly bent vessel piece is judged by its lumen and not by where its
    centroid happens to lie. A surface that encloses nothing (a disc, a flat
    sheet) has no outward side: pass ``normal_hint``, and the triangles are
    then turned so that the sum of their area vectors points along it.

    Args:
        points: (n, 3) coordinates.
        triangles: (m, 3) vertex indices.
        normal_hint: Direction the normals of an open sheet should follow
            (replaces the volume criterion).
        what: Name of the surface in error messages.

    Returns:
        (triangles, flipped): the oriented triangles (a new array) and the
        number of triangles whose orientation disagreed with their
        neighbours' (the smaller of the two groups).

    Raises:
        InputError: the surface is not orientable (a Moebius-like fold).
    """
    tri = np.array(triangles, dtype=np.int64)
    flip, consistent = orientation_components(tri)
    if not consistent:
        raise InputError(f"{what}: the surface is not orientable (a Moebius-like fold); it cannot be a vessel wall")
    tri[flip] = tri[flip][:, ::-1]
    flipped = int(min(flip.sum(), len(tri) - flip.sum()))
    p = np.asarray(points, dtype=float)
    if normal_hint is not None:
        n2 = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
        inward = float(np.sum(n2 @ np.asarray(normal_hint, dtype=float))) < 0
    else:
        inward = enclosed_volume(p, tri, boundary_loops(tri)) < 0
    if inward:
        tri = tri[:, ::-1].copy()
    return tri, flipped


# ---------------------------------------------------------------------------
# measures
# ---------------------------------------------------------------------------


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


def dihedral_angles_deg(
    points: np.ndarray, triangles: np.ndarray, topo: EdgeTopology
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Angle (degrees) between the normals of the two triangles of each interior edge.

    Returns:
        (edges, angles, t0, t1): the interior edges (indices into
        ``topo.edges``), their angles and their two triangles.
    """
    p, t = points, triangles
    nt = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    nt /= np.linalg.norm(nt, axis=1)[:, None]
    inner, t0, t1 = edge_triangle_pairs(topo)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", nt[t0], nt[t1]), -1.0, 1.0)))
    return inner, ang, t0, t1


def loop_length(points: np.ndarray) -> float:
    """Length of a closed polyline (n, 3) (the last point connects to the first)."""
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())


def loop_vector_area(points: np.ndarray) -> np.ndarray:
    """Vector area ``1/2 sum x_i x x_{i+1}`` of a closed polyline (direction by its orientation)."""
    p = np.asarray(points, dtype=float)
    c = p.mean(axis=0)
    q = p - c
    return 0.5 * np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)


def loop_centroid(points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Area centroid of a closed polyline's polygon as seen along ``normal``.

    Exact for planar polygons (also non-convex ones); for a non-planar loop it
    is the area centroid of the fan from its vertex mean.
    """
    p = np.asarray(points, dtype=float)
    m = p.mean(axis=0)
    a, b = p - m, np.roll(p, -1, axis=0) - m
    w = 0.5 * np.cross(a, b) @ np.asarray(normal, dtype=float)
    if abs(w.sum()) < 1e-300:
        return m
    g = m + (a + b) / 3.0
    return (w[:, None] * g).sum(axis=0) / w.sum()


def cone_closed_volume(points: np.ndarray, triangles: np.ndarray, apex: np.ndarray) -> float:
    """Volume enclosed by outward triangles and the cone from ``apex`` over their boundary.

    ``1/6 sum (p0 - a) . ((p1 - a) x (p2 - a))``: cone triangles contain the
    apex and contribute nothing, so any closing cone from ``apex`` is implied
    (for a planar boundary with ``apex`` in its plane, the flat disc).
    """
    p = np.asarray(points, dtype=float) - np.asarray(apex, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) == 0:
        return 0.0
    return float(np.einsum("ij,ij->i", p[t[:, 0]], np.cross(p[t[:, 1]], p[t[:, 2]])).sum() / 6.0)


def enclosed_volume(points: np.ndarray, triangles: np.ndarray, loops: list[np.ndarray]) -> float:
    """Signed volume of the surface closed by fans over the boundary ``loops``.

    The loops must follow the triangles' orientation (as
    :func:`boundary_loops` returns them); positive when the triangles point
    outward.
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    origin = p.mean(axis=0)
    v = cone_closed_volume(p, t, origin)
    for loop in loops:
        c = p[loop].mean(axis=0) - origin
        a = p[np.roll(loop, -1)] - origin  # cap triangles (c, loop[i+1], loop[i])
        b = p[loop] - origin
        v += float(np.einsum("j,ij->i", c, np.cross(a, b)).sum() / 6.0)
    return v


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors that complete the unit vector ``n`` to a right-handed orthonormal frame."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def winding_number(poly2: np.ndarray, q: np.ndarray) -> float:
    """How many times the closed 2D polygon ``poly2`` (k, 2) winds around the point ``q``."""
    d = poly2 - q
    ang = np.arctan2(d[:, 1], d[:, 0])
    dif = np.diff(np.r_[ang, ang[:1]])
    dif = (dif + np.pi) % (2 * np.pi) - np.pi
    return float(dif.sum() / (2 * np.pi))


# ---------------------------------------------------------------------------
# queries
# ---------------------------------------------------------------------------


def ray_crossings(points: np.ndarray, triangles: np.ndarray, origin, direction) -> np.ndarray:
    """Sorted distances ``s > 0`` at which the ray ``origin + s d`` crosses the triangles.

    ``d`` is the unit ``direction`` (Moller-Trumbore; a crossing on or next to
    a shared edge is counted by both triangles).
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


def nearest_ray_hits(origin: np.ndarray, dirs: np.ndarray, tri_pts: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Nearest hit distance ``t > 1e-9`` of each ray ``origin + t d`` with the triangles (inf if none).

    Args:
        origin: (3,) common origin of the rays.
        dirs: (k, 3) directions (the distances are in units of their lengths).
        tri_pts: (m, 3, 3) corner coordinates of the triangles.
        chunk: Rays handled at once (memory ``chunk * m``).
    """
    v0, v1, v2 = tri_pts[:, 0], tri_pts[:, 1], tri_pts[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    s = origin[None, :] - v0  # (T, 3)
    out = np.full(len(dirs), np.inf)
    for a in range(0, len(dirs), chunk):
        d = dirs[a:a + chunk]  # (D, 3)
        p = np.cross(d[:, None, :], e2[None, :, :])  # (D, T, 3)
        det = np.einsum("dti,ti->dt", p, e1)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        u = np.einsum("dti,ti->dt", p, s) * inv
        q = np.cross(s, e1)  # (T, 3)
        v = np.einsum("di,ti->dt", d, q) * inv
        t = np.einsum("ti,ti->t", q, e2)[None, :] * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        t = np.where(hit, t, np.inf)
        out[a:a + chunk] = t.min(axis=1)
    return out


def _segments_cross_triangles(a: np.ndarray, b: np.ndarray, tri: np.ndarray, tol: float) -> np.ndarray:
    """Whether each segment ``a[i] b[i]`` passes through the inside of triangle ``tri[i]`` (k, 3, 3).

    Strictly: the crossing lies more than ``tol`` (relative) inside the
    segment and the triangle, so that touching at an edge or corner does not
    count.
    """
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0
    d = b - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    scale = np.sqrt(np.einsum("ij,ij->i", e1, e1) * np.einsum("ij,ij->i", e2, e2) * np.einsum("ij,ij->i", d, d))
    ok = np.abs(det) > 1e-9 * scale  # not parallel to the triangle
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a - v0
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, q)
    t = inv * np.einsum("ij,ij->i", e2, q)
    return ok & (u > tol) & (v > tol) & (u + v < 1 - tol) & (t > tol) & (t < 1 - tol)


def self_intersections(points: np.ndarray, triangles: np.ndarray, *, chunk: int = 20_000) -> np.ndarray:
    """Pairs of triangles (k, 2) that pass through each other; triangles sharing a corner are not tested.

    Two triangles are reported when an edge of one crosses the inside of the
    other (coplanar overlaps are not looked for). Candidates are the pairs
    whose bounding spheres (about the centroids) overlap, found with a k-d
    tree, ``chunk`` triangles at a time; the few triangles much larger than
    the rest search farther, so that one long sliver does not widen every
    search.
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) < 2:
        return np.empty((0, 2), dtype=np.int64)
    corners = p[t]
    cen = corners.mean(axis=1)
    rad = np.linalg.norm(corners - cen[:, None, :], axis=2).max(axis=1)
    cut = 2.0 * float(np.median(rad))
    big = rad > cut
    small_r = float(rad[~big].max()) if np.any(~big) else cut
    # a small triangle meets the small ones within rad + small_r; a big one anything within rad + max(rad)
    reach = rad + np.where(big, max(small_r, float(rad.max())), small_r)
    tree = cKDTree(cen)
    found = []
    for k in range(0, len(t), chunk):
        ids = np.arange(k, min(k + chunk, len(t)))
        hits = tree.query_ball_point(cen[ids], reach[ids])
        counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(ids))
        if counts.sum() == 0:
            continue
        c = np.c_[np.repeat(ids, counts), np.concatenate([np.asarray(h, dtype=np.int64) for h in hits])]
        c = c[c[:, 0] != c[:, 1]]
        ta, tb = t[c[:, 0]], t[c[:, 1]]
        shared = (ta[:, :, None] == tb[:, None, :]).any(axis=(1, 2))
        near = np.linalg.norm(cen[c[:, 0]] - cen[c[:, 1]], axis=1) <= rad[c[:, 0]] + rad[c[:, 1]]
        c = c[~shared & near]
        if len(c) == 0:
            continue
        ca, cb = corners[c[:, 0]], corners[c[:, 1]]
        hit = np.zeros(len(c), dtype=bool)
        for i0, i1 in ((0, 1), (1, 2), (2, 0)):
            hit |= _segments_cross_triangles(ca[:, i0], ca[:, i1], cb, 1e-9)
            hit |= _segments_cross_triangles(cb[:, i0], cb[:, i1], ca, 1e-9)
        found.append(c[hit])
    if not found:
        return np.empty((0, 2), dtype=np.int64)
    return np.unique(np.sort(np.concatenate(found), axis=1), axis=0)


def nearest_point_distances(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Distance from each of ``queries`` (k, 3) to the nearest of ``points`` (n, 3)."""
    return cKDTree(points).query(queries)[0]


# ---------------------------------------------------------------------------
# repairs
# ---------------------------------------------------------------------------


def merge_close_points(points: np.ndarray, triangles: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge points closer than ``tol`` (transitively); returns points, triangles and how many were merged.

    Each cluster keeps its first point; the kept points stay in their order.
    """
    n = len(points)
    pairs = cKDTree(points).query_pairs(r=tol, output_type="ndarray")
    if len(pairs) == 0:
        return points, triangles, 0
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    # representative: the first point of each cluster, numbering by first occurrence
    _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_index = rank[inv]
    new_points = points[first[order]]
    return new_points, new_index[triangles], n - len(new_points)


def drop_unused_points(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points the triangles use (in their order) and the renumbered triangles."""
    used = np.unique(triangles)
    return points[used], np.searchsorted(used, triangles)


__all__ = [
    "EdgeTopology",
    "boundary_loops",
    "cone_closed_volume",
    "dihedral_angles_deg",
    "drop_unused_points",
    "edge_loops",
    "edge_topology",
    "edge_triangle_pairs",
    "enclosed_volume",
    "interface_loops",
    "loop_centroid",
    "loop_length",
    "loop_vector_area",
    "merge_close_points",
    "nearest_point_distances",
    "nearest_ray_hits",
    "orient_outward",
    "orientation_components",
    "plane_basis",
    "ray_crossings",
    "self_intersections",
    "triangle_areas",
    "triangle_components",
    "triangle_quality",
    "winding_number",
]
