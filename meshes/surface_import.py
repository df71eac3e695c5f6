"""Import of real segmented lumen surfaces (mm) as tagged anatomies.

Pipeline (:func:`import_surface`):

1. read (STL, VTP, PLY, OBJ, VTK; mixed polygons are split into triangles)
   and scale;
2. clean: drop unreferenced points, refuse NaN, infinite or huge
   coordinates, merge duplicate points (within 1e-6 of the bounding-box
   diagonal), drop repeated and duplicated triangles, collapse the shortest
   edge of zero-area triangles, drop disconnected debris smaller than 1% of
   the area (a warning says so); refuse non-manifold edges and vertices,
   self-intersections, and several large pieces;
3. check units: a surface less than 4 mm across is refused as metres
   (< 0.2) or centimetres/inches, one more than 1000 mm across as
   micrometres;
4. orient the triangles consistently and outward (the lumen closed by flat
   caps at its open ends has a positive volume); trim triangles folded back
   at open ends (trimming artefacts, see :func:`trim_folded_ends`);
5. classify the boundary loops: each must be an open vessel end (an
   outlet), see :class:`ImportOptions` for the criterion; a hole in the wall
   is refused;
6. neck (optional): cut the surface along the zero level of
   ``f = (x - p) . n`` (neck plane) or of a surface through user-given rim
   points, take the closed cut loop around the neck point whose side without
   outlets is the sac, split the triangles along it; refuse a sac that no
   device size suits (:func:`~contour_fenicsx.meshes.surface_checks.check_sac_size`);
7. remesh with gmsh: the pieces become discrete surfaces and the rim and
   outlet loops discrete curves, reparametrized
   (``classifySurfaces(..., forReparametrization=True)`` and
   ``createGeometry``) and meshed with a uniform target edge length; the
   rim stays a chain of mesh edges, now in the neck plane to round-off.

The repairs made are listed, one sentence each, in the anatomy's
``source["repairs"]`` (``anatomy.json``), the counts in ``source["cleanup"]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from contour_fenicsx import tags
from contour_fenicsx.errors import InputError, require_positive
from contour_fenicsx.geometry import (
    boundary_loops,
    cone_closed_volume,
    dihedral_angles_deg,
    drop_unused_points,
    edge_topology,
    loop_vector_area,
    merge_close_points,
    nearest_point_distances,
    orient_outward,
    plane_basis,
    triangle_areas,
    triangle_components,
    triangle_quality,
    winding_number,
)
from contour_fenicsx.io.surfaces import read_surface
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.anatomy_data import Anatomy, assemble_anatomy
from contour_fenicsx.meshes.gmsh_session import gmsh_model, set_uniform_size
from contour_fenicsx.meshes.surface_checks import (
    check_coordinates,
    check_sac_size,
    check_self_intersections,
    check_surface,
    check_units,
    check_vertex_manifold,
)

log = get_logger(__name__)


@dataclass(frozen=True)
class NeckPlane:
    """Neck given as a plane: a point near the neck centre and the normal (into the sac).

    The rim is the closed loop in which the plane cuts the surface around
    ``point``. If ``normal`` points away from the sac it is reversed (with a
    warning).
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass(frozen=True)
class RimPoints:
    """Neck given as points along the rim, in order around it (at least 4, mm).

    They need not be planar, but must go once around their centroid as seen
    along their best-fit plane's normal. The rim follows the surface through
    (near) them: the surface is cut by the ruled surface that holds the
    points' heights above that plane constant along rays from the centroid.
    """

    points: np.ndarray


@dataclass(frozen=True)
class ImportOptions:
    """Options of :func:`import_surface`.

    Attributes:
        edge_length_mm: Target edge length of the remeshed wall, mm.
        scale: Factor applied to the coordinates first (1000 for metres).
        feature_angle_deg: Creases sharper than this (between neighbouring
            triangle normals) are kept as edges by the reparametrization.
        min_outlet_diameter_mm: Boundary loops smaller than this (equivalent
            diameter ``2 sqrt(A / pi)``) are holes, not outlets.
        max_outlet_alignment: A boundary loop is an open vessel end when the
            wall next to it runs *across* the loop's plane: the mean
            ``|n_wall . n_loop|`` over the triangles on the loop must not
            exceed this (0 for a tube cut square, ``(2/pi) sin a`` for a cut
            at angle ``a``: 0.7 accepts cuts up to about 80 degrees). A hole
            in the wall has the wall in its plane (alignment near 1).
        debris_area_fraction: Disconnected pieces smaller than this fraction
            of the total area are dropped (a warning says so); larger extra
            pieces are refused.
    """

    edge_length_mm: float = 0.5
    scale: float = 1.0
    feature_angle_deg: float = 60.0
    min_outlet_diameter_mm: float = 0.5
    max_outlet_alignment: float = 0.7
    debris_area_fraction: float = 0.01


# ---------------------------------------------------------------------------
# cleanup
# ---------------------------------------------------------------------------


def clean_surface(points: np.ndarray, triangles: np.ndarray, *, what: str = "surface") -> tuple[np.ndarray, np.ndarray, dict]:
    """Drop unreferenced points, merge duplicate points, drop repeated/duplicated/zero-area triangles.

    Zero-area triangles with three distinct corners (needles and caps) are
    removed by collapsing their shortest edge, which keeps the surface
    closed around them. Points no triangle uses are dropped first (so that a
    stray point cannot set the merge tolerance or fail the coordinate check).
    Returns the cleaned points, triangles and a report of what was changed
    (counts; :func:`repair_notes` words them).

    Raises:
        InputError: no triangles, vertex indices out of range, NaN, infinite
            or huge coordinates, or nothing left after the cleanup.
    """
    p = np.asarray(points, dtype=float)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) == 0:
        raise InputError(f"{what}: the surface has no triangles")
    if p.ndim != 2 or p.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
        raise InputError(f"{what}: expected points (n, 3) and triangles (m, 3), got {p.shape} and {t.shape}")
    if t.min() < 0 or t.max() >= len(p):
        raise InputError(f"{what}: triangle vertex indices outside 0..{len(p) - 1}; the file is damaged: export it again")
    report = {"input_points": int(len(p)), "input_triangles": int(len(t))}
    unused = int(len(p) - len(np.unique(t)))
    if unused:
        p, t = drop_unused_points(p, t)
    report["unreferenced_points"] = unused
    check_coordinates(p, what=what)
    diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    if diag == 0.0:
        raise InputError(f"{what}: all points coincide")
    p, t, merged = merge_close_points(p, t, 1e-6 * diag)
    report["merged_points"] = merged
    collapsed = 0
    repeated = -1
    for _ in range(20):
        rep = (t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 2] == t[:, 0])
        if repeated < 0:
            repeated = int(rep.sum())  # in the input (after merging), not made by the collapses below
        t = t[~rep]
        areas = triangle_areas(p, t)
        if len(t) == 0:
            raise InputError(f"{what}: every triangle is degenerate")
        flat = np.flatnonzero(areas <= 1e-10 * float(np.median(areas)) + 1e-300)
        if len(flat) == 0:
            break
        # collapse the shortest edge of each flat triangle (one per vertex per pass)
        parent = np.arange(len(p))
        touched = np.zeros(len(p), dtype=bool)
        for i in flat:
            a, b, c = t[i]
            cand = [(np.linalg.norm(p[a] - p[b]), a, b), (np.linalg.norm(p[b] - p[c]), b, c),
                    (np.linalg.norm(p[c] - p[a]), c, a)]
            _, u, v = min(cand)
            if touched[u] or touched[v]:
                continue
            touched[u] = touched[v] = True
            parent[v] = u
            collapsed += 1
        t = parent[t]
    else:
        raise InputError(f"{what}: zero-area triangles could not be removed; repair the surface")
    report["collapsed_edges"] = collapsed
    report["repeated_corner_triangles"] = repeated
    # duplicated triangles (same three corners)
    key = np.sort(t, axis=1)
    _, keep = np.unique(key, axis=0, return_index=True)
    report["duplicate_triangles"] = int(len(t) - len(keep))
    t = t[np.sort(keep)]
    p, t = drop_unused_points(p, t)
    report["removed_triangles"] = int(report["input_triangles"] - len(t))
    return p, t, report


def trim_folded_ends(points: np.ndarray, triangles: np.ndarray, *, angle_deg: float) -> tuple[np.ndarray, int]:
    """Remove folded triangles at open ends (trimming artefacts of segmentations).

    A triangle is removed when it has a boundary edge and meets a neighbour
    across an edge *between two boundary vertices* at a dihedral angle above
    ``angle_deg``; repeated until none is left (at most 10 passes). Returns
    the triangles and how many were removed.
    """
    t = np.asarray(triangles, dtype=np.int64)
    removed = 0
    for _ in range(10):
        topo = edge_topology(t)
        bnd_edge = topo.face_count == 1
        on_bnd = np.zeros(len(points), dtype=bool)
        on_bnd[topo.edges[bnd_edge].ravel()] = True
        inner, ang, t0, t1 = dihedral_angles_deg(points, t, topo)
        sharp = (ang > angle_deg) & on_bnd[topo.edges[inner, 0]] & on_bnd[topo.edges[inner, 1]]
        if not np.any(sharp):
            break
        has_bnd = bnd_edge[topo.tri_edges].any(axis=1)
        drop = np.unique(np.r_[t0[sharp][has_bnd[t0[sharp]]], t1[sharp][has_bnd[t1[sharp]]]])
        if len(drop) == 0:
            break
        keep = np.ones(len(t), dtype=bool)
        keep[drop] = False
        t = t[keep]
        removed += len(drop)
    return t, removed


def prepare_surface(
    points: np.ndarray, triangles: np.ndarray, *, options: ImportOptions = ImportOptions(), what: str = "surface"
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Scale, clean, check and orient (outward) a raw triangle surface."""
    p = np.asarray(points, dtype=float) * float(options.scale)
    p, t, report = clean_surface(p, triangles, what=what)
    check_units(p, what=what)
    topo = edge_topology(t)
    if np.any(topo.face_count > 2):
        check_surface(p, t, what=what, require_consistent_orientation=False)  # raises: names the edge
    comp = triangle_components(t)
    areas = triangle_areas(p, t)
    comp_area = np.bincount(comp, weights=areas)
    main = int(np.argmax(comp_area))
    others = [c for c in range(len(comp_area)) if c != main]
    big = [c for c in others if comp_area[c] > options.debris_area_fraction * comp_area.sum()]
    if big:
        raise InputError(
            f"{what}: the surface has {len(others) + 1} separate pieces and {len(big)} of them are not small debris "
            f"(largest extra piece {comp_area[big].max():.3g} mm^2 of {comp_area.sum():.3g}); keep only the vessel "
            "tree with the aneurysm"
        )
    if others:
        log.warning("%s: dropped %d small disconnected piece(s) (%.3g mm^2 in all)", what, len(others),
                    float(comp_area[others].sum()))
        t = t[comp == main]
        p, t = drop_unused_points(p, t)
    report["dropped_pieces"] = len(others)
    check_surface(p, t, what=what, require_consistent_orientation=False)
    t, folded = trim_folded_ends(p, t, angle_deg=options.feature_angle_deg)
    report["trimmed_folded_triangles"] = folded
    if folded:
        p, t = drop_unused_points(p, t)
    check_vertex_manifold(p, t, what=what)
    check_self_intersections(p, t, what=what)
    t_in = t
    t, report["flipped_triangles"] = orient_outward(p, t, what=what)
    report["reoriented_triangles"] = int(np.sum(np.any(t != t_in, axis=1)))
    return p, t, report


def repair_notes(report: dict) -> list[str]:
    """The repairs a cleanup report (of :func:`prepare_surface`) records, one sentence each; empty if none."""
    r = report
    notes = []
    if r.get("unreferenced_points"):
        notes.append(f"dropped {r['unreferenced_points']} unreferenced point(s) (used by no triangle)")
    if r.get("merged_points"):
        notes.append(f"merged {r['merged_points']} duplicate point(s) (closer than 1e-6 of the diagonal)")
    if r.get("repeated_corner_triangles"):
        notes.append(f"dropped {r['repeated_corner_triangles']} triangle(s) with a repeated corner")
    if r.get("collapsed_edges"):
        notes.append(f"removed zero-area triangles by collapsing {r['collapsed_edges']} edge(s)")
    if r.get("duplicate_triangles"):
        notes.append(f"dropped {r['duplicate_triangles']} duplicate triangle(s)")
    if r.get("dropped_pieces"):
        notes.append(f"dropped {r['dropped_pieces']} small disconnected piece(s)")
    if r.get("trimmed_folded_triangles"):
        notes.append(f"trimmed {r['trimmed_folded_triangles']} folded triangle(s) at open ends")
    if r.get("reoriented_triangles"):
        notes.append(f"reoriented {r['reoriented_triangles']} triangle(s) consistently and outward "
                     f"({r.get('flipped_triangles', 0)} disagreed with their neighbours)")
    return notes


# ---------------------------------------------------------------------------
# outlets
# ---------------------------------------------------------------------------


def classify_boundary_loops(
    points: np.ndarray, triangles: np.ndarray, *, options: ImportOptions = ImportOptions(), what: str = "surface"
) -> list[dict]:
    """The open ends of an outward surface, each checked to be an outlet.

    Returns one dict per loop: ``vertices`` (ordered, following the
    triangles), ``center``, ``normal`` (out of the lumen), ``diameter_mm``,
    ``alignment`` (mean ``|n_wall . n_loop|``).

    Raises:
        InputError: a loop that is a hole in the wall (see
            :class:`ImportOptions`), or no open end at all.
    """
    p, t = points, triangles
    loops = boundary_loops(t)
    if not loops:
        raise InputError(f"{what}: the surface is closed; a vessel wall needs open ends (outlets) to clamp: trim the vessels")
    topo = edge_topology(t)
    # the triangle on each boundary edge
    e = topo.tri_edges.reshape(-1)
    bnd = topo.face_count[e] == 1
    btri = np.flatnonzero(bnd) // 3
    bedges = topo.edges[e[bnd]]
    key = {(int(a), int(b)): int(k) for (a, b), k in zip(bedges, btri)}
    nt = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    nt /= np.linalg.norm(nt, axis=1)[:, None]
    out = []
    for loop in loops:
        va = loop_vector_area(p[loop])
        area = float(np.linalg.norm(va))
        d = 2.0 * math.sqrt(area / math.pi)
        n = -va / area if area > 0 else np.zeros(3)
        adj = [key[_key(int(a), int(b))] for a, b in zip(loop, np.roll(loop, -1))]
        align = float(np.mean(np.abs(nt[adj] @ n))) if area > 0 else 1.0
        c = p[loop].mean(axis=0)
        where = f"at {np.round(c, 3).tolist()}"
        if d < options.min_outlet_diameter_mm:
            raise InputError(
                f"{what}: boundary loop {where} is {d:.3g} mm across, smaller than min_outlet_diameter_mm="
                f"{options.min_outlet_diameter_mm}: a hole in the wall, not an outlet; close it in the segmentation "
                "(fill holes) and import again"
            )
        if align > options.max_outlet_alignment:
            raise InputError(
                f"{what}: boundary loop {where} ({d:.3g} mm across) is a hole in the wall, not an open vessel end: "
                f"the wall around it lies in its plane (alignment {align:.2f} > {options.max_outlet_alignment}); "
                "close it in the segmentation (fill holes), or trim the vessel across its axis, and import again"
            )
        out.append({"vertices": loop, "center": c, "normal": n, "diameter_mm": d, "alignment": align})
    return out


# ---------------------------------------------------------------------------
# neck: level-set cut
# ---------------------------------------------------------------------------


def _rim_level_set(rim: np.ndarray):
    """(f, centre, normal) for rim points: f(x) = height above the fit plane minus the rim's height at x's angle."""
    r = np.asarray(rim, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or len(r) < 4:
        raise InputError(f"rim points must be an (n >= 4, 3) array in order around the neck, got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise InputError("rim points contain NaN or infinite coordinates")
    c = r.mean(axis=0)
    n = np.linalg.svd(r - c, full_matrices=False)[2][-1]
    e1, e2 = plane_basis(n)
    th = np.arctan2((r - c) @ e2, (r - c) @ e1)
    order = np.argsort(th)
    th_s = th[order]
    # the rim must be star-shaped around its centre: once around, angles monotone along the given order
    dth = (np.diff(np.r_[th, th[:1]]) + np.pi) % (2 * np.pi) - np.pi
    once = round(abs(winding_number(np.c_[(r - c) @ e1, (r - c) @ e2], np.zeros(2)))) == 1
    if not once or not (np.all(dth > 0) or np.all(dth < 0)):
        raise InputError(
            "the rim points do not run once around their centre in one direction (seen along their best-fit "
            "plane); give them in order around the neck"
        )
    hgt = ((r - c) @ n)[order]
    th_ext = np.r_[th_s[-1] - 2 * np.pi, th_s, th_s[0] + 2 * np.pi]
    h_ext = np.r_[hgt[-1], hgt, hgt[0]]

    def f(x: np.ndarray) -> np.ndarray:
        q = x - c
        ang = np.arctan2(q @ e2, q @ e1)
        return q @ n - np.interp(ang, th_ext, h_ext)

    return f, c, n


@dataclass(frozen=True)
class NeckCut:
    """The surface split along the neck: new points/triangles, per-triangle labels, the rim."""

    points: np.ndarray
    triangles: np.ndarray
    labels: np.ndarray  # SAC or PARENT_VESSEL
    rim: np.ndarray  # ordered vertex loop
    normal: np.ndarray  # into the sac
    center: np.ndarray  # neck point used to choose the loop
    reversed_normal: bool = False  # the given plane normal pointed away from the sac


def _cut_candidates(p: np.ndarray, t: np.ndarray, f: np.ndarray):
    """Crossing edges of the zero level of f, grouped into closed loops (ordered edge ids)."""
    topo = edge_topology(t)
    fe = f[topo.edges]
    cross = (fe[:, 0] > 0) != (fe[:, 1] > 0)
    cm = cross[topo.tri_edges]
    ct = np.flatnonzero(cm.sum(axis=1) == 2)
    if len(ct) == 0:
        return topo, []
    arcs = topo.tri_edges[ct][cm[ct]].reshape(-1, 2)
    adj: dict[int, list[tuple[int, int]]] = {}
    for tri, (a, b) in zip(ct, arcs):
        adj.setdefault(int(a), []).append((int(b), int(tri)))
        adj.setdefault(int(b), []).append((int(a), int(tri)))
    loops, seen = [], set()
    for start in sorted(adj):
        if start in seen:
            continue
        # walk the component; it is closed when every node has two arcs
        comp, stack = [], [start]
        seen.add(start)
        while stack:
            v = stack.pop()
            comp.append(v)
            for w, _ in adj[v]:
                if w not in seen:
                    seen.add(w)
                    stack.append(w)
        if any(len(adj[v]) != 2 for v in comp):
            continue  # an open cut (it runs into an outlet): not a rim
        order_e, order_t = [start], []
        prev_t, v = -1, start
        while True:
            (w0, t0), (w1, t1) = adj[v]
            w, tt = (w0, t0) if t0 != prev_t else (w1, t1)
            order_t.append(tt)
            if w == start:
                break
            order_e.append(w)
            prev_t, v = tt, w
        loops.append((np.array(order_e), np.array(order_t)))
    return topo, loops


def _split_along(p, t, f, topo, loop_edges, loop_tris):
    """Insert the crossing points of one loop and split its triangles; returns (points, triangles, rim)."""
    e = topo.edges[loop_edges]
    fa, fb = f[e[:, 0]], f[e[:, 1]]
    s = fa / (fa - fb)
    newp = p[e[:, 0]] + s[:, None] * (p[e[:, 1]] - p[e[:, 0]])
    n0 = len(p)
    vid = {int(k): n0 + i for i, k in enumerate(loop_edges)}
    pts = np.vstack([p, newp])
    keep = np.ones(len(t), dtype=bool)
    keep[loop_tris] = False
    new_tris = []
    for ti in loop_tris:
        a, b, c = (int(x) for x in t[ti])
        sg = [f[a] > 0, f[b] > 0, f[c] > 0]
        # rotate so that the lone vertex comes first (orientation kept)
        for _ in range(3):
            if sg[0] != sg[1] and sg[0] != sg[2]:
                break
            a, b, c = b, c, a
            sg = sg[1:] + sg[:1]
        ab = vid[int(topo.tri_edges[ti][list(_sides(t[ti])).index(_key(a, b))])]
        ac = vid[int(topo.tri_edges[ti][list(_sides(t[ti])).index(_key(c, a))])]
        new_tris.append((a, ab, ac))
        opt1 = [(ab, b, c), (ab, c, ac)]
        opt2 = [(ab, b, ac), (b, c, ac)]
        q1 = triangle_quality(pts, np.array(opt1)).min()
        q2 = triangle_quality(pts, np.array(opt2)).min()
        new_tris.extend(opt1 if q1 >= q2 else opt2)
    tri = np.vstack([t[keep], np.array(new_tris, dtype=np.int64)])
    rim = np.array([vid[int(k)] for k in loop_edges], dtype=np.int64)
    return pts, tri, rim


def _key(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a < b else (b, a)


def _sides(tri) -> tuple[tuple[int, int], ...]:
    a, b, c = (int(x) for x in tri)
    return (_key(a, b), _key(b, c), _key(c, a))


def _regions_across(t: np.ndarray, rim: np.ndarray) -> np.ndarray:
    """Edge-connected triangle regions when the rim edges are cut."""
    topo = edge_topology(t)
    is_rim = np.zeros(int(t.max()) + 1, dtype=bool)
    is_rim[rim] = True
    return triangle_components(t, cut_edges=is_rim[topo.edges[:, 0]] & is_rim[topo.edges[:, 1]])


def cut_neck(
    points: np.ndarray,
    triangles: np.ndarray,
    outlets: list[dict],
    neck: NeckPlane | RimPoints,
    *,
    what: str = "surface",
) -> NeckCut:
    """Split an outward surface along the neck; the side without outlets is the sac.

    Raises:
        InputError: the plane (or rim surface) does not cut a closed loop
            around the neck point, or every such loop has open ends on both
            sides (it cuts the parent vessel, not around a sac).
    """
    p = np.asarray(points, dtype=float).copy()
    t = np.asarray(triangles, dtype=np.int64)
    if isinstance(neck, NeckPlane):
        c = np.asarray(neck.point, dtype=float).reshape(3)
        n = np.asarray(neck.normal, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise InputError("the neck point and normal must be finite, the normal non-zero")
        n = n / np.linalg.norm(n)

        def fun(x):
            return (x - c) @ n

        desc = f"the neck plane through {np.round(c, 3).tolist()} with normal {np.round(n, 3).tolist()}"
        fix = "move the neck point (--neck-point) into the neck and turn the plane (--neck-normal) across the neck"
    elif isinstance(neck, RimPoints):
        fun, c, n = _rim_level_set(neck.points)
        tree_d = nearest_point_distances(p, np.asarray(neck.points, float))
        mean_edge = float(np.mean(np.linalg.norm(p[t[:, 1]] - p[t[:, 0]], axis=1)))
        far = np.flatnonzero(tree_d > max(1.0, 3 * mean_edge))
        if len(far):
            raise InputError(
                f"rim point {int(far[0])} at {np.round(neck.points[far[0]], 3).tolist()} is {tree_d[far[0]]:.3g} mm "
                "from the surface; give points on the wall along the neck"
            )
        desc = "the surface through the rim points"
        fix = "give rim points (--rim-points) on the wall, in order around the neck"
    else:
        raise InputError("neck must be a NeckPlane or RimPoints")
    f = fun(p)
    # keep vertices off the zero level: push those within 1% of an edge length along n
    edge = float(np.median(np.linalg.norm(p[t[:, 1]] - p[t[:, 0]], axis=1)))
    tol = 0.01 * edge
    near = np.abs(f) < tol
    if np.any(near):
        shift = np.where(f[near] >= 0, tol, -tol) - f[near]
        p[near] += shift[:, None] * n
        f = fun(p)
    topo, loops = _cut_candidates(p, t, f)
    e1, e2 = plane_basis(n)
    cand = []
    for le, lt in loops:
        ed = topo.edges[le]
        fa, fb = f[ed[:, 0]], f[ed[:, 1]]
        s = fa / (fa - fb)
        xy = p[ed[:, 0]] + s[:, None] * (p[ed[:, 1]] - p[ed[:, 0]]) - c
        poly = np.c_[xy @ e1, xy @ e2]
        if abs(winding_number(poly, np.zeros(2))) > 0.5:
            area = abs(0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
            cand.append((area, le, lt))
    if not cand:
        dist = float(nearest_point_distances(p, c[None, :])[0])
        raise InputError(
            f"{what}: {desc} does not cut the surface in a closed loop around the neck point "
            f"({dist:.3g} mm from the nearest surface point); {fix}"
        )
    cand.sort(key=lambda x: x[0])
    for _, le, lt in cand:
        pts, tri, rim = _split_along(p, t, f, topo, le, lt)
        region = _regions_across(tri, rim)
        if len(np.unique(region)) != 2:
            continue
        # which region holds each outlet
        with_outlet = set()
        vreg = np.full(len(pts), -1)
        vreg[tri.ravel()] = np.repeat(region, 3)
        for o in outlets:
            with_outlet.add(int(vreg[o["vertices"][0]]))
        free = [r for r in (0, 1) if r not in with_outlet]
        if len(free) != 1:
            continue
        sac = region == free[0]
        side = float(np.mean(fun(pts[np.unique(tri[sac])])))
        flipped = side < 0
        if flipped:
            if isinstance(neck, NeckPlane):
                log.warning("the neck normal pointed away from the sac; reversed it")
            n = -n
        labels = np.where(sac, tags.SAC, tags.PARENT_VESSEL).astype(np.int32)
        return NeckCut(points=pts, triangles=tri, labels=labels, rim=rim, normal=n, center=c,
                       reversed_normal=flipped and isinstance(neck, NeckPlane))
    raise InputError(
        f"{what}: {desc} does not cut a closed loop around a sac: every loop it cuts around the neck point has "
        f"open vessel ends on both sides (it cuts across the parent vessel); {fix}"
    )


# ---------------------------------------------------------------------------
# remeshing
# ---------------------------------------------------------------------------


def remesh(
    points: np.ndarray,
    triangles: np.ndarray,
    labels: np.ndarray,
    curves: list[np.ndarray],
    *,
    edge_length_mm: float,
    feature_angle_deg: float = 60.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Isotropic remesh with gmsh's discrete reparametrization.

    Each label becomes a discrete surface, each loop in ``curves`` (rim,
    outlets) a discrete curve that the new mesh keeps as a chain of edges.
    Returns the new points, triangles and per-triangle labels.
    """
    p, t, lab = np.asarray(points, float), np.asarray(triangles, np.int64), np.asarray(labels)
    values = sorted(set(lab.tolist()))
    with gmsh_model("surface-import") as gmsh:
        for k, v in enumerate(values, start=1):
            gmsh.model.addDiscreteEntity(2, k)
        gmsh.model.mesh.addNodes(2, 1, np.arange(1, len(p) + 1), p.ravel())
        for k, v in enumerate(values, start=1):
            gmsh.model.mesh.addElementsByType(k, 2, [], (t[lab == v] + 1).ravel())
        for k, loop in enumerate(curves, start=1):
            gmsh.model.addDiscreteEntity(1, k)
            gmsh.model.mesh.addElementsByType(k, 1, [], (np.c_[loop, np.roll(loop, -1)] + 1).ravel())
        gmsh.model.mesh.classifySurfaces(math.radians(feature_angle_deg), True, True, math.pi)
        gmsh.model.mesh.createGeometry()
        set_uniform_size(gmsh, edge_length_mm)
        gmsh.option.setNumber("Mesh.Algorithm", 1)  # MeshAdapt: best edge lengths and quality here
        try:
            gmsh.model.mesh.generate(2)
            gmsh.model.mesh.optimize("Relocate2D")
        except Exception as exc:
            raise InputError(f"remeshing failed in gmsh ({exc}); try another --edge-length or repair the surface") from None
        nt, xyz, _ = gmsh.model.mesh.getNodes()
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        nt = np.asarray(nt, np.int64)
        tris, surf = [], []
        for _, s in gmsh.model.getEntities(2):
            _, enodes = gmsh.model.mesh.getElementsByType(2, s)
            tt = np.asarray(enodes, np.int64).reshape(-1, 3)
            tris.append(tt)
            surf.append(np.full(len(tt), s))
    tri = np.concatenate(tris)
    surf_of = np.concatenate(surf)
    used = np.unique(tri)
    order = np.argsort(nt)
    new_p = xyz[order[np.searchsorted(nt[order], used)]]
    tri = np.searchsorted(used, tri)
    # each new surface takes the label of the old triangles it lies on
    _, idx = cKDTree(p[t].mean(axis=1)).query(new_p[tri].mean(axis=1))
    old = lab[idx]
    new_lab = np.empty(len(tri), dtype=lab.dtype)
    for s in np.unique(surf_of):
        m = surf_of == s
        vals, counts = np.unique(old[m], return_counts=True)
        new_lab[m] = vals[np.argmax(counts)]
        if counts.max() < 0.98 * m.sum():
            raise InputError("remeshing mixed sac and vessel triangles; use a smaller --edge-length")
    return new_p, tri, new_lab


# ---------------------------------------------------------------------------
# the whole import
# ---------------------------------------------------------------------------


def import_surface(
    source,
    *,
    neck: NeckPlane | RimPoints | None = None,
    options: ImportOptions = ImportOptions(),
    name: str | None = None,
) -> Anatomy:
    """Import a segmented lumen surface as a tagged, remeshed :class:`~contour_fenicsx.anatomy.Anatomy`.

    Serial (gmsh runs here; under MPI call it on rank 0 and broadcast, as
    :func:`contour_fenicsx.anatomy.get_anatomy` and the CLI do).

    Args:
        source: A file path (STL, VTP, PLY, OBJ, VTK) or a ``(points,
            faces)`` pair (faces (m, 3)).
        neck: :class:`NeckPlane`, :class:`RimPoints` or ``None`` (no neck:
            every triangle PARENT_VESSEL).
        options: :class:`ImportOptions` (edge length, scale, criteria).
        name: Label of the anatomy (default: the file name).

    Raises:
        InputError: for each bad input named in the module docstring.
    """
    h = float(options.edge_length_mm)
    require_positive("edge_length_mm", h, unit="mm")
    require_positive("scale", options.scale)
    if isinstance(source, (str, Path)):
        what = Path(source).name
        raw_p, raw_t = read_surface(source)
        src: dict[str, Any] = {"file": str(Path(source).resolve())}
    else:
        what = name or "surface"
        raw_p, raw_t = (np.asarray(x) for x in source)
        src = {"file": None}
    name = name or (Path(source).stem if isinstance(source, (str, Path)) else "surface")
    p, t, report = prepare_surface(raw_p, raw_t, options=options, what=what)
    outlets = classify_boundary_loops(p, t, options=options, what=what)
    dmin = min(o["diameter_mm"] for o in outlets)
    if h > math.pi * dmin / 6:
        raise InputError(
            f"edge length {h} mm is too coarse for the smallest outlet ({dmin:.3g} mm across: fewer than 6 edges "
            f"around it); use --edge-length {math.pi * dmin / 6:.2g} or less"
        )
    order = sorted(range(len(outlets)), key=lambda i: -outlets[i]["diameter_mm"])
    outlet_points = [outlets[i]["center"] for i in order]
    curves = [o["vertices"] for o in outlets]
    repairs = repair_notes(report)
    if neck is not None:
        cut = cut_neck(p, t, outlets, neck, what=what)
        check_sac_size(cone_closed_volume(cut.points, cut.triangles[cut.labels == tags.SAC], cut.center), what=what)
        if cut.reversed_normal:
            repairs.append("reversed the neck normal, which pointed away from the sac (into the parent vessel)")
        p, t, labels = cut.points, cut.triangles, cut.labels
        curves = [cut.rim] + curves
        normal = cut.normal if isinstance(neck, NeckPlane) else None
        neck_src = (
            {"kind": "plane", "point": list(map(float, neck.point)), "normal": list(map(float, neck.normal))}
            if isinstance(neck, NeckPlane)
            else {"kind": "rim-points", "points": np.asarray(neck.points, float).tolist()}
        )
    else:
        labels = np.full(len(t), tags.PARENT_VESSEL, dtype=np.int32)
        normal, neck_src = None, None
    new_p, new_t, new_lab = remesh(p, t, labels, curves, edge_length_mm=h, feature_angle_deg=options.feature_angle_deg)
    src.update({"scale": float(options.scale), "edge_length_mm": h, "neck": neck_src, "cleanup": report,
                "repairs": repairs, "feature_angle_deg": options.feature_angle_deg})
    a = assemble_anatomy(new_p, new_t, new_lab, neck_normal=normal, outlet_order=outlet_points, name=name, source=src)
    q = float(triangle_quality(a.points, a.triangles).min())
    if q < 0.2:
        log.warning("%s: the remeshed wall has a poor triangle (quality %.2f)", what, q)
    return a
