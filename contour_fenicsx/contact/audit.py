"""An independent check of wire-wire penetration: centreline distances, segment by segment.

The contact engine measures wire-wire gaps on its C1 spline centreline
(:mod:`._pieces`) at its contact points (closest points, Gauss points). This
module measures them again without any of the engine's kernels, with a grid
broad phase and closest points of its own: every pair of straight segments of
the wires' polyline (the beam elements) closer than the sum of the radii
(:func:`centreline_overlaps`), and the same on the spline, rebuilt from its
definition and cut into fine chords (:func:`spline_overlaps`).
:func:`compare_with_engine` puts either next to what the engine reports
(:class:`~contour_fenicsx.contact.output.ContactState`, :func:`engine_depths`),
by whether wire-wire contact is on there. Serial numpy and small private Numba
kernels: call it with the whole wire geometry (every rank holds the engine's
positions ``ContactContribution.x``). See docs/contact.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from contour_fenicsx.errors import InputError

#: :attr:`EngineDepths.source` codes.
SOURCE_POINT, SOURCE_LINE, SOURCE_DEEPEST = 0, 1, 2


@dataclass(frozen=True)
class Overlaps:
    """Pairs of wire segments (or spline pieces) whose centrelines come closer than the sum of their radii.

    One row per pair ``(seg_a, seg_b)`` with ``seg_a < seg_b``.

    Attributes:
        seg_a: First item: a segment (index into the segments given, :func:`centreline_overlaps`) or a
            spline piece (index into :attr:`SplineCentreline.piece_nodes`, :func:`spline_overlaps`).
        seg_b: Second item.
        wire_a: Wire of ``seg_a``.
        wire_b: Wire of ``seg_b``.
        distance_mm: Distance of the two segments.
        overlap_mm: ``r_a + r_b - distance`` (> 0).
        angle_deg: Crossing angle of the two segments, in [0, 90] degrees.
        s: Parameter of the closest point on ``seg_a`` (0 at its first node).
        t: Parameter of the closest point on ``seg_b``.
        point_a: Closest point on ``seg_a``, ``(n, 3)``.
        point_b: Closest point on ``seg_b``, ``(n, 3)``.
        support_a: ``(n, 3)`` the input nodes that define ``seg_a`` (a segment's two nodes, the second
            repeated; a piece's three control points).
        support_b: The same for ``seg_b``.
    """

    seg_a: np.ndarray
    seg_b: np.ndarray
    wire_a: np.ndarray
    wire_b: np.ndarray
    distance_mm: np.ndarray
    overlap_mm: np.ndarray
    angle_deg: np.ndarray
    s: np.ndarray
    t: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    support_a: np.ndarray
    support_b: np.ndarray

    def __len__(self) -> int:
        return len(self.seg_a)

    def subset(self, mask: np.ndarray) -> Overlaps:
        """The rows selected by a boolean mask or index array."""
        return Overlaps(**{k: getattr(self, k)[mask] for k in self.__dataclass_fields__})

    @property
    def midpoint(self) -> np.ndarray:
        """Midpoint of the two closest points, ``(n, 3)``."""
        return 0.5 * (self.point_a + self.point_b)


# ----------------------------------------------------------------------------------------------- kernels
@njit(cache=True)
def _closest(p0, p1, q0, q1):
    """Closest points of segments [p0, p1] and [q0, q1]: (s, t, distance).

    Minimises |p(s) - q(t)|^2 over the unit square: the interior stationary
    point when it exists, else the best point of the four edges. For parallel
    segments (a whole interval of closest points) the middle of the overlap
    of their projections is taken.
    """
    u = p1 - p0
    v = q1 - q0
    w = p0 - q0
    a = u @ u
    b = u @ v
    c = v @ v
    d = u @ w
    e = v @ w
    tiny = 1e-300
    if a <= tiny and c <= tiny:
        return 0.0, 0.0, math.sqrt(w @ w)
    den = a * c - b * b
    if a > tiny and c > tiny and den > 1e-12 * a * c:
        s = (b * e - c * d) / den
        t = (a * e - b * d) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            r = w + s * u - t * v
            return s, t, math.sqrt(r @ r)
    best_s = 0.0
    best_t = 0.0
    best = np.inf
    for k in range(4):
        if k < 2:  # s fixed on an edge
            s = float(k)
            t = min(1.0, max(0.0, (e + b * s) / c)) if c > tiny else 0.0
        else:
            t = float(k - 2)
            s = min(1.0, max(0.0, (b * t - d) / a)) if a > tiny else 0.0
        r = w + s * u - t * v
        dd = r @ r
        if dd < best:
            best, best_s, best_t = dd, s, t
    if a > tiny and c > tiny and den <= 1e-12 * a * c:
        # parallel: the s for which the projection on q lies in [0, 1], intersected with [0, 1]
        s0 = -d / a
        s1 = (b - d) / a
        lo = max(0.0, min(s0, s1))
        hi = min(1.0, max(s0, s1))
        if lo <= hi:
            s = 0.5 * (lo + hi)
            t = min(1.0, max(0.0, (e + b * s) / c))
            r = w + s * u - t * v
            dd = r @ r
            if dd <= best * (1.0 + 1e-12) + 1e-300:
                best, best_s, best_t = dd, s, t
    return best_s, best_t, math.sqrt(best)


@njit(cache=True)
def _box_pairs(lo, hi, cell):
    """All pairs i < j of overlapping boxes [lo_i, hi_i], [lo_j, hi_j], each once (uniform grid)."""
    n = lo.shape[0]
    origin = np.empty(3)
    dims = np.empty(3, dtype=np.int64)
    for k in range(3):
        origin[k] = lo[:, k].min()
        dims[k] = int(math.floor((hi[:, k].max() - origin[k]) / cell)) + 1
    lo_i = np.empty((n, 3), dtype=np.int64)
    hi_i = np.empty((n, 3), dtype=np.int64)
    m = 0
    for i in range(n):
        c = 1
        for k in range(3):
            lo_i[i, k] = int(math.floor((lo[i, k] - origin[k]) / cell))
            hi_i[i, k] = min(int(math.floor((hi[i, k] - origin[k]) / cell)), dims[k] - 1)
            c *= hi_i[i, k] - lo_i[i, k] + 1
        m += c
    key = np.empty(m, dtype=np.int64)
    box = np.empty(m, dtype=np.int64)
    p = 0
    for i in range(n):
        for ix in range(lo_i[i, 0], hi_i[i, 0] + 1):
            for iy in range(lo_i[i, 1], hi_i[i, 1] + 1):
                for iz in range(lo_i[i, 2], hi_i[i, 2] + 1):
                    key[p] = (ix * dims[1] + iy) * dims[2] + iz
                    box[p] = i
                    p += 1
    order = np.argsort(key, kind="mergesort")
    key = key[order]
    box = box[order]
    cap = max(16, 8 * n)
    out = np.empty((cap, 2), dtype=np.int64)
    n_out = 0
    r0 = 0
    while r0 < m:
        r1 = r0
        while r1 < m and key[r1] == key[r0]:
            r1 += 1
        kc = key[r0]
        cz = kc % dims[2]
        cy = (kc // dims[2]) % dims[1]
        cx = kc // (dims[1] * dims[2])
        for q in range(r0, r1):
            i = box[q]
            for qq in range(q + 1, r1):
                j = box[qq]
                ok = True
                for k in range(3):
                    if lo[i, k] > hi[j, k] or lo[j, k] > hi[i, k]:
                        ok = False
                        break
                if not ok:
                    continue
                # count the pair only in the cell of the lower corner of the boxes' intersection
                if (max(lo_i[i, 0], lo_i[j, 0]) != cx or max(lo_i[i, 1], lo_i[j, 1]) != cy
                        or max(lo_i[i, 2], lo_i[j, 2]) != cz):
                    continue
                if n_out == cap:
                    cap *= 2
                    tmp = np.empty((cap, 2), dtype=np.int64)
                    tmp[:n_out] = out[:n_out]
                    out = tmp
                out[n_out, 0] = min(i, j)
                out[n_out, 1] = max(i, j)
                n_out += 1
        r0 = r1
    return out[:n_out]


@njit(cache=True)
def _narrow(x, seg, rad, pairs):
    """Distances of the segment pairs below the sum of radii: (keep, s, t, distance) per pair."""
    n = pairs.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    s_out = np.zeros(n)
    t_out = np.zeros(n)
    d_out = np.zeros(n)
    for k in range(n):
        i = pairs[k, 0]
        j = pairs[k, 1]
        s, t, d = _closest(x[seg[i, 0]], x[seg[i, 1]], x[seg[j, 0]], x[seg[j, 1]])
        if d < rad[i] + rad[j]:
            keep[k] = True
            s_out[k] = s
            t_out[k] = t
            d_out[k] = d
    return keep, s_out, t_out, d_out


# ----------------------------------------------------------------------------------------------- audit
def _wire_chains(segments: np.ndarray, wire_ids: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray, bool]]:
    """Each wire's nodes and segments in order along it: ``(wire, nodes, segments, closed)``.

    An open wire of ``n`` segments has ``n + 1`` nodes; a closed one ``n`` (its first node is not repeated).
    """
    seg = np.asarray(segments, dtype=np.int64)
    wid = np.asarray(wire_ids, dtype=np.int64)
    order = np.argsort(wid, kind="stable")
    bounds = np.flatnonzero(np.diff(wid[order])) + 1
    chains = []
    for group in np.split(order, bounds):
        if len(group) == 0:
            continue
        nodes = seg[group]
        adj: dict[int, list[int]] = {}
        for k, (a, b) in enumerate(nodes):
            adj.setdefault(int(a), []).append(k)
            adj.setdefault(int(b), []).append(k)
        ends = [v for v, ks in adj.items() if len(ks) == 1]
        if any(len(ks) > 2 for ks in adj.values()) or len(ends) not in (0, 2):
            raise InputError(f"wire {int(wid[group[0]])}: its segments do not form one chain or loop")
        v = ends[0] if ends else int(nodes[0, 0])
        prev = -1
        walk_nodes = [v]
        walk_segs = []
        for _ in range(len(group)):
            k = next(kk for kk in adj[v] if kk != prev)
            walk_segs.append(int(group[k]))
            v = int(nodes[k, 1] if nodes[k, 0] == v else nodes[k, 0])
            walk_nodes.append(v)
            prev = k
        if len(set(walk_segs)) != len(group):
            raise InputError(f"wire {int(wid[group[0]])}: its segments do not form one chain or loop")
        closed = not ends
        if closed:
            walk_nodes.pop()
        chains.append((int(wid[group[0]]), np.array(walk_nodes, dtype=np.int64), np.array(walk_segs, dtype=np.int64),
                       closed))
    return chains


def segment_arc(x: np.ndarray, segments: np.ndarray, wire_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length position of every segment along its wire, from the polyline itself.

    Args:
        x: ``(n_nodes, 3)`` node positions.
        segments: ``(n_seg, 2)`` node indices of each segment.
        wire_ids: ``(n_seg,)`` wire of each segment; a wire's segments form a chain or a loop.

    Returns:
        ``(arc (n_seg, 2), period (n_seg,))``: the arc coordinates of each segment's ends along its wire
        (ascending) and the wire's length for a closed wire (0 for an open one).
    """
    seg = np.asarray(segments, dtype=np.int64)
    length = np.linalg.norm(x[seg[:, 1]] - x[seg[:, 0]], axis=1)
    arc = np.zeros((len(seg), 2))
    period = np.zeros(len(seg))
    for _, _, segs, closed in _wire_chains(seg, wire_ids):
        ends = np.cumsum(length[segs])
        arc[segs, 0] = ends - length[segs]
        arc[segs, 1] = ends
        if closed:
            period[segs] = ends[-1]
    return arc, period


@dataclass(frozen=True)
class SplineCentreline:
    """The C1 quadratic B-spline of the wires' polylines, as a fine polyline.

    The spline of a wire with nodes v_0 .. v_n has the polyline as its control
    polygon: one quadratic Bezier piece per interior node v_i, from the midpoint
    of (v_{i-1}, v_i) over the control point v_i to the midpoint of
    (v_i, v_{i+1}); straight half segments at the ends of an open wire (a
    closed wire has a piece at every node). Each piece is cut into chords
    short enough that the curve lies within ``sag_bound_mm`` of them.

    Attributes:
        points: ``(n_points, 3)``: the input nodes first (the ends of open wires are on the curve and keep
            their index, so that wires joined there, e.g. at a merged hub, share it), then the new points.
        segments: ``(m, 2)`` chords of the fine polyline (indices into ``points``).
        wire: ``(m,)`` wire of each chord.
        piece: ``(m,)`` piece of each chord (index into ``piece_nodes``).
        piece_nodes: ``(n_pieces, 3)`` the input nodes that define each piece (its control points; an end
            half segment repeats its inner node).
        arc: ``(m, 2)`` arc coordinates of each chord's ends along its wire (as :func:`segment_arc`).
        period: ``(m,)`` the wire's length for a closed wire, 0 for an open one.
        sag_bound_mm: The largest distance of the curve from its chords.
    """

    points: np.ndarray
    segments: np.ndarray
    wire: np.ndarray
    piece: np.ndarray
    piece_nodes: np.ndarray
    arc: np.ndarray
    period: np.ndarray
    sag_bound_mm: float


def spline_centreline(x: np.ndarray, segments: np.ndarray, wire_ids: np.ndarray, *, tol_mm: float = 1e-5,
                      max_chords: int = 256) -> SplineCentreline:
    """The wires' C1 quadratic B-spline centreline (see :class:`SplineCentreline`), cut into chords.

    Args:
        x: ``(n_nodes, 3)`` node positions, mm.
        segments: ``(n_seg, 2)`` node indices of each straight segment.
        wire_ids: ``(n_seg,)`` wire of each segment.
        tol_mm: The curve stays within this distance of its chords (a piece with second derivative
            ``B''`` is cut into ``ceil(sqrt(|B''| / (8 tol)))`` chords).
        max_chords: At most this many chords per piece (the bound is then what that gives).

    Returns:
        The fine polyline.
    """
    x = np.asarray(x, dtype=float)
    pts: list[np.ndarray] = [x]
    n_pts = len(x)
    segs: list[np.ndarray] = []
    wires: list[np.ndarray] = []
    pieces: list[np.ndarray] = []
    closed_flags: list[np.ndarray] = []
    piece_nodes: list[tuple[int, int, int]] = []
    sag = 0.0
    for w, nodes, _, closed in _wire_chains(segments, wire_ids):
        n = len(nodes)
        # control points (p0, p1, p2) of each piece and the nodes that define it
        if closed:
            ctrl = [(nodes[(i - 1) % n], nodes[i], nodes[(i + 1) % n]) for i in range(n)]
            parts = [(0.5 * (x[a] + x[b]), x[b], 0.5 * (x[b] + x[c])) for a, b, c in ctrl]
            defs = ctrl
        else:
            inner = [(nodes[i - 1], nodes[i], nodes[i + 1]) for i in range(1, n - 1)]
            h0, h1 = 0.5 * (x[nodes[0]] + x[nodes[1]]), 0.5 * (x[nodes[-2]] + x[nodes[-1]])
            parts = ([(x[nodes[0]], 0.5 * (x[nodes[0]] + h0), h0)]  # straight: its middle as control point
                     + [(0.5 * (x[a] + x[b]), x[b], 0.5 * (x[b] + x[c])) for a, b, c in inner]
                     + [(h1, 0.5 * (h1 + x[nodes[-1]]), x[nodes[-1]])])
            defs = [(nodes[0], nodes[1], nodes[1])] + inner + [(nodes[-2], nodes[-1], nodes[-1])]
        # points of the fine polyline along the wire: the start, then each piece's chords' ends
        chain: list[int] = []
        chain_piece: list[int] = []
        start = int(nodes[0]) if not closed else -1
        if closed:
            pts.append(parts[0][0][None, :])
            start = n_pts
            n_pts += 1
        chain.append(start)
        for k, (p0, p1, p2) in enumerate(parts):
            curv = float(np.linalg.norm(2.0 * (p0 - 2.0 * p1 + p2)))
            m = int(min(max_chords, max(1, math.ceil(math.sqrt(curv / (8.0 * tol_mm))))))
            sag = max(sag, curv / (8.0 * m * m))
            u = np.arange(1, m + 1, dtype=float) / m
            c = ((1 - u) ** 2)[:, None] * p0 + (2 * u * (1 - u))[:, None] * p1 + (u ** 2)[:, None] * p2
            last = k == len(parts) - 1
            new = c[:-1] if last else c  # the last point is the wire's end (or, closed, its start)
            pts.append(new)
            ids = list(range(n_pts, n_pts + len(new)))
            n_pts += len(new)
            if last:
                ids.append(start if closed else int(nodes[-1]))
            chain.extend(ids)
            chain_piece.extend([len(piece_nodes) + k] * m)
        piece_nodes.extend(defs)
        ch = np.array(chain, dtype=np.int64)
        segs.append(np.stack([ch[:-1], ch[1:]], axis=1))
        closed_flags.append(np.full(len(ch) - 1, closed))
        wires.append(np.full(len(ch) - 1, w, dtype=np.int64))
        pieces.append(np.array(chain_piece, dtype=np.int64))
    points, fine, fine_wire = np.concatenate(pts), np.concatenate(segs), np.concatenate(wires)
    # arc lengths: each wire's chords are consecutive and in order along it
    length = np.linalg.norm(points[fine[:, 1]] - points[fine[:, 0]], axis=1)
    ends = np.cumsum(length)
    first = np.flatnonzero(np.concatenate([[True], fine_wire[1:] != fine_wire[:-1]]))
    runs = np.diff(np.concatenate([first, [len(fine)]]))
    base = np.repeat(ends[first] - length[first], runs)
    total = np.repeat(ends[first + runs - 1] - base[first], runs)
    arc = np.stack([ends - length - base, ends - base], axis=1)
    period = np.where(np.concatenate(closed_flags), total, 0.0)
    return SplineCentreline(points=points, segments=fine, wire=fine_wire, piece=np.concatenate(pieces),
                            piece_nodes=np.array(piece_nodes, dtype=np.int64), arc=arc, period=period,
                            sag_bound_mm=sag)


def centreline_overlaps(x: np.ndarray, segments: np.ndarray, wire_ids: np.ndarray, radius: float | np.ndarray, *,
                        same_wire_min_arc_mm: float | None = None, cell_mm: float | None = None) -> Overlaps:
    """Every pair of non-adjacent straight segments closer than the sum of their radii.

    Pairs that share a node are skipped (on one wire: neighbours; at a joint such as a merged hub: the
    joint), and so are pairs of one wire whose distance along it (the length of the wire between them)
    is below ``same_wire_min_arc_mm``.

    Args:
        x: ``(n_nodes, 3)`` node positions (deformed), mm.
        segments: ``(n_seg, 2)`` node indices of each straight segment.
        wire_ids: ``(n_seg,)`` wire of each segment.
        radius: Wire radius, mm: one value or one per segment.
        same_wire_min_arc_mm: Pairs of one wire closer than this along the wire are not contact
            (default: four times the largest contact distance, i.e. eight wire radii).
        cell_mm: Broad-phase grid cell (default: the largest grown segment box).

    Returns:
        The overlapping pairs, ordered by decreasing overlap.
    """
    x = np.ascontiguousarray(np.asarray(x, dtype=float))
    seg = np.ascontiguousarray(np.asarray(segments, dtype=np.int64))
    wid = np.asarray(wire_ids, dtype=np.int64)
    if x.ndim != 2 or x.shape[1] != 3 or seg.ndim != 2 or seg.shape[1] != 2 or wid.shape != (len(seg),):
        raise InputError("centreline_overlaps: x must be (n, 3), segments (m, 2) and wire_ids (m,)")
    rad = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=float), (len(seg),)).copy())
    if not np.all(rad > 0):
        raise InputError("centreline_overlaps: radii must be positive")
    if len(seg) == 0:
        return _empty()
    min_arc = 8.0 * float(rad.max()) if same_wire_min_arc_mm is None else float(same_wire_min_arc_mm)
    a, b = x[seg[:, 0]], x[seg[:, 1]]
    lo = np.ascontiguousarray(np.minimum(a, b) - rad[:, None])
    hi = np.ascontiguousarray(np.maximum(a, b) + rad[:, None])
    cell = float(cell_mm) if cell_mm is not None else float(np.max(hi - lo))
    ext = hi.max(axis=0) - lo.min(axis=0)
    cell = max(cell, float(np.prod(ext)) ** (1.0 / 3.0) * 1e-6)  # at most ~1e18 grid cells (int64 keys)
    pairs = _box_pairs(lo, hi, cell)
    i, j = pairs[:, 0], pairs[:, 1]
    shared = ((seg[i, 0] == seg[j, 0]) | (seg[i, 0] == seg[j, 1]) | (seg[i, 1] == seg[j, 0])
              | (seg[i, 1] == seg[j, 1]))
    pairs = pairs[~shared]
    same = wid[pairs[:, 0]] == wid[pairs[:, 1]]
    if same.any():
        arc, period = segment_arc(x, seg, wid)
        near = _along_wire_gap(arc[:, 0], arc[:, 1], period, pairs[same, 0], pairs[same, 1]) < min_arc
        pairs = np.delete(pairs, np.flatnonzero(same)[near], axis=0)
    pairs = np.ascontiguousarray(pairs)
    keep, s, t, d = _narrow(x, seg, rad, pairs)
    i, j = pairs[keep, 0], pairs[keep, 1]
    return _result(i, j, wid[i], wid[j], a[i], b[i], a[j], b[j], s[keep], t[keep], d[keep], rad[i] + rad[j],
                   seg[i][:, [0, 1, 1]], seg[j][:, [0, 1, 1]])


def _along_wire_gap(start: np.ndarray, end: np.ndarray, period: np.ndarray, p: np.ndarray,
                    q: np.ndarray) -> np.ndarray:
    """Length of the wire between items ``p`` and ``q`` of one wire (arc intervals; on a loop either way round)."""
    gap = np.maximum(0.0, np.maximum(start[p], start[q]) - np.minimum(end[p], end[q]))
    other = period[p] - (np.maximum(end[p], end[q]) - np.minimum(start[p], start[q]))
    return np.where(period[p] > 0, np.minimum(gap, np.maximum(0.0, other)), gap)


def _result(i, j, wire_i, wire_j, a0, a1, b0, b1, s, t, d, contact, sup_i, sup_j) -> Overlaps:
    """The rows of closest points (s, t, distance d) of chords a0-a1, b0-b1, by decreasing overlap."""
    u, v = a1 - a0, b1 - b0
    cosang = np.abs(np.einsum("ij,ij->i", u, v)) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1),
                                                               1e-300)
    res = Overlaps(seg_a=i, seg_b=j, wire_a=wire_i, wire_b=wire_j, distance_mm=d, overlap_mm=contact - d,
                   angle_deg=np.degrees(np.arccos(np.clip(cosang, 0.0, 1.0))), s=s, t=t,
                   point_a=a0 + s[:, None] * u, point_b=b0 + t[:, None] * v, support_a=sup_i, support_b=sup_j)
    return res.subset(np.argsort(-res.overlap_mm, kind="stable"))


def _empty() -> Overlaps:
    z, zi, z3, n3 = np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return _result(zi, zi, zi, zi, z3, z3, z3, z3, z, z, z, 0.0, n3, n3)


#: Chords per block of :func:`_piece_pairs_min`'s two-level search.
_BLOCK = 8


@njit(cache=True)
def _block_boxes(pts, seg, first, count):
    """Boxes of the blocks of ``_BLOCK`` consecutive chords of every piece: (lo, hi, block start per piece)."""
    nb = (count + _BLOCK - 1) // _BLOCK
    bstart = np.zeros(len(count) + 1, dtype=np.int64)
    for p in range(len(count)):
        bstart[p + 1] = bstart[p] + nb[p]
    lo = np.full((bstart[-1], 3), np.inf)
    hi = np.full((bstart[-1], 3), -np.inf)
    for p in range(len(count)):
        for i in range(count[p]):
            blk = bstart[p] + i // _BLOCK
            for e in range(2):
                for r in range(3):
                    v = pts[seg[first[p] + i, e], r]
                    lo[blk, r] = min(lo[blk, r], v)
                    hi[blk, r] = max(hi[blk, r], v)
    return lo, hi, bstart


@njit(cache=True)
def _piece_pairs_min(pts, seg, first, count, pairs, lim):
    """Per pair of pieces (runs of chords ``first .. first + count``): their closest chords, if closer than ``lim``.

    Two levels: blocks of ``_BLOCK`` chords, nearest boxes first, and the chords of those whose boxes come
    closer than the best distance so far (a box distance bounds its chords' distances from below). Returns
    (keep, chord_a, chord_b, s, t, distance) per pair.
    """
    n = pairs.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    ca = np.zeros(n, dtype=np.int64)
    cb = np.zeros(n, dtype=np.int64)
    s_out = np.zeros(n)
    t_out = np.zeros(n)
    d_out = np.zeros(n)
    blo, bhi, bstart = _block_boxes(pts, seg, first, count)
    gap = np.empty(0)
    which = np.empty((0, 2), dtype=np.int64)
    for k in range(n):
        p = pairs[k, 0]
        q = pairs[k, 1]
        nbp = bstart[p + 1] - bstart[p]
        nbq = bstart[q + 1] - bstart[q]
        if gap.shape[0] < nbp * nbq:
            gap = np.empty(nbp * nbq)
            which = np.empty((nbp * nbq, 2), dtype=np.int64)
        m = 0
        for bp in range(bstart[p], bstart[p + 1]):
            for bq in range(bstart[q], bstart[q + 1]):
                g2 = 0.0  # distance of the two blocks' boxes: a lower bound of their chords' distances
                for r in range(3):
                    e = max(0.0, blo[bp, r] - bhi[bq, r], blo[bq, r] - bhi[bp, r])
                    g2 += e * e
                if g2 < lim * lim:
                    gap[m] = math.sqrt(g2)
                    which[m, 0] = bp
                    which[m, 1] = bq
                    m += 1
        best = lim
        for o in np.argsort(gap[:m]):  # nearest blocks first: the best distance drops fast and prunes the rest
            if gap[o] >= best:
                break
            bp = which[o, 0]
            bq = which[o, 1]
            i0 = first[p] + (bp - bstart[p]) * _BLOCK
            j0 = first[q] + (bq - bstart[q]) * _BLOCK
            for i in range(i0, min(i0 + _BLOCK, first[p] + count[p])):
                a0 = pts[seg[i, 0]]
                a1 = pts[seg[i, 1]]
                for j in range(j0, min(j0 + _BLOCK, first[q] + count[q])):
                    s, t, d = _closest(a0, a1, pts[seg[j, 0]], pts[seg[j, 1]])
                    if d < best:
                        best = d
                        keep[k] = True
                        ca[k] = i
                        cb[k] = j
                        s_out[k] = s
                        t_out[k] = t
                        d_out[k] = d
    return keep, ca, cb, s_out, t_out, d_out


def spline_overlaps(x: np.ndarray, segments: np.ndarray, wire_ids: np.ndarray, radius: float, *,
                    tol_mm: float = 1e-5, same_wire_min_arc_mm: float | None = None
                    ) -> tuple[Overlaps, SplineCentreline]:
    """The deepest overlap of every pair of spline pieces closer than ``2 radius`` (:func:`spline_centreline`).

    The wires' C1 quadratic spline, the centreline the contact engine's wire-wire contact uses, cut into
    chords; pairs of pieces whose chords' boxes, grown by the radius, overlap (grid broad phase) are
    searched chord against chord for their closest chords. Distances are exact to within twice the chords'
    sag bound. Skipped, as by :func:`centreline_overlaps`: pieces that share an end (consecutive pieces; the
    ends of open wires at a common node) and pieces of one wire closer along it (along the spline) than
    ``same_wire_min_arc_mm``.

    Args:
        x: ``(n_nodes, 3)`` node positions (deformed), mm.
        segments: ``(n_seg, 2)`` node indices of each straight segment.
        wire_ids: ``(n_seg,)`` wire of each segment.
        radius: The wire radius (one for all wires), mm.
        tol_mm: Sag bound of the chords (:func:`spline_centreline`).
        same_wire_min_arc_mm: As for :func:`centreline_overlaps` (default eight radii).

    Returns:
        ``(overlaps, centreline)``: one row per pair of pieces (``seg_a``, ``seg_b``: pieces; ``s``, ``t``:
        parameters on the closest chords; the angle is that of those chords, i.e. of the spline's tangents
        there), ordered by decreasing overlap; and the fine polyline.
    """
    c = spline_centreline(x, segments, wire_ids, tol_mm=tol_mm)
    r = float(radius)
    min_arc = 8.0 * r if same_wire_min_arc_mm is None else float(same_wire_min_arc_mm)
    n_piece = len(c.piece_nodes)
    count = np.bincount(c.piece, minlength=n_piece).astype(np.int64)
    first = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)  # a piece's chords are consecutive
    pts, seg = c.points, c.segments
    a, b = pts[seg[:, 0]], pts[seg[:, 1]]
    lo = np.full((n_piece, 3), np.inf)
    hi = np.full((n_piece, 3), -np.inf)
    np.minimum.at(lo, c.piece, np.minimum(a, b))
    np.maximum.at(hi, c.piece, np.maximum(a, b))
    lo, hi = np.ascontiguousarray(lo - r), np.ascontiguousarray(hi + r)
    pairs = _box_pairs(lo, hi, float(np.max(hi - lo)))
    start, end = seg[first, 0], seg[first + count - 1, 1]
    p, q = pairs[:, 0], pairs[:, 1]
    shared = (start[p] == start[q]) | (start[p] == end[q]) | (end[p] == start[q]) | (end[p] == end[q])
    pwire = np.zeros(n_piece, dtype=np.int64)
    pwire[c.piece] = c.wire
    same = pwire[p] == pwire[q]
    if same.any():
        gap = _along_wire_gap(c.arc[first, 0], c.arc[first + count - 1, 1], c.period[first], p[same], q[same])
        shared[np.flatnonzero(same)[gap < min_arc]] = True
    pairs = np.ascontiguousarray(pairs[~shared])
    keep, ca, cb, s, t, d = _piece_pairs_min(pts, seg, first, count, pairs, 2.0 * r)
    i, j, ca, cb = pairs[keep, 0], pairs[keep, 1], ca[keep], cb[keep]
    return _result(i, j, pwire[i], pwire[j], a[ca], b[ca], a[cb], b[cb], s[keep], t[keep], d[keep], 2.0 * r,
                   c.piece_nodes[i], c.piece_nodes[j]), c


# ----------------------------------------------------------------------------------------------- the engine
@dataclass(frozen=True)
class EngineDepths:
    """The wire-wire penetrations an engine state reports, one row per contact point or deepest point.

    Attributes:
        wire_a: Wire of the slave piece.
        wire_b: Wire of the master piece.
        point: ``(m, 3)`` the point on the slave centreline.
        penetration_mm: Penetration there (-gap), not scaled by the zone weight.
        zone_weight: The zone weight there (the summary's penetration is ``penetration_mm * zone_weight``).
        source: :data:`SOURCE_POINT` point contact record, :data:`SOURCE_LINE` line contact record (a Gauss
            point), :data:`SOURCE_DEEPEST` the deepest point of a pair.
    """

    wire_a: np.ndarray
    wire_b: np.ndarray
    point: np.ndarray
    penetration_mm: np.ndarray
    zone_weight: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return len(self.wire_a)


def engine_depths(state, piece_wire: np.ndarray, *, deepest: bool = True, comm=None) -> EngineDepths:
    """The wire-wire rows of a :class:`~contour_fenicsx.contact.output.ContactState`.

    Args:
        state: The state (``ContactContribution.state()``).
        piece_wire: The engine's wire of each centreline piece (``ContactContribution.piece_wire``).
        deepest: Include the deepest point of each overlapping pair (``state.deepest_*``); False: the
            contact points' records alone.
        comm: Gather the rows of every rank (collective); ``None``: this rank's rows.

    Returns:
        The rows.
    """
    m = np.asarray(state.pair_type == "wire-wire", dtype=bool)
    kind = np.asarray(state.kind)[m]
    parts = [(piece_wire[np.asarray(state.slave_segment)[m]], np.asarray(state.partner)[m], state.point[m],
              -np.asarray(state.gap_mm)[m], np.asarray(state.zone_weight)[m],
              np.where(kind == 0, SOURCE_POINT, SOURCE_LINE))]
    if deepest and state.deepest_pieces is not None:
        pcs = np.asarray(state.deepest_pieces, dtype=np.int64).reshape(-1, 2)
        parts.append((piece_wire[pcs[:, 0]], piece_wire[pcs[:, 1]], state.deepest_point,
                      state.deepest_penetration_mm, state.deepest_zone_weight, np.full(len(pcs), SOURCE_DEEPEST)))
    cols = [np.concatenate([p[c] for p in parts]) for c in range(6)]
    if comm is not None:
        cols = [np.concatenate(comm.allgather(c)) for c in cols]
    return EngineDepths(wire_a=cols[0].astype(np.int64), wire_b=cols[1].astype(np.int64),
                        point=np.asarray(cols[2], dtype=float).reshape(-1, 3), penetration_mm=cols[3].astype(float),
                        zone_weight=cols[4].astype(float), source=cols[5].astype(np.int64))


@dataclass(frozen=True)
class Comparison:
    """The audit's overlaps next to the engine's penetrations (:func:`compare_with_engine`).

    Attributes:
        overlaps: The audit's rows.
        zone: Per audit row: 2 where wire-wire contact is fully on at every node that defines either side,
            1 where it is partly on (a fade-in ramp), 0 where it is off at some node (an excluded zone).
        engine_mm: Per audit row: the largest unscaled engine penetration of the same two wires within
            ``match_mm`` of the audit's closest points (0: none).
        engine: The engine's rows.
        engine_zone: Per engine row: its zone weight is 1 (2, up to round-off), in (0, 1) (1) or 0 (0).
        audit_mm: Per engine row: the largest audit overlap of the same two wires within ``match_mm``.
        match_mm: The matching distance.
    """

    overlaps: Overlaps
    zone: np.ndarray
    engine_mm: np.ndarray
    engine: EngineDepths
    engine_zone: np.ndarray
    audit_mm: np.ndarray
    match_mm: float

    def summary(self, *, zone: int = 2, tol_mm: float = 1e-6) -> dict:
        """Counts and extremes of one zone class (2: contact fully on), as plain numbers.

        Args:
            zone: The class (see :attr:`zone`).
            tol_mm: A difference larger than this counts as a disagreement.

        Returns:
            ``pairs`` (audit rows), ``audit_max_mm``, ``engine_max_mm`` (the largest engine penetration of
            the class's engine rows, unscaled), ``engine_reported_max_mm`` (scaled by the zone weights),
            ``worst_shortfall_mm`` (largest audit overlap minus the engine's there), ``short_pairs`` (audit
            rows whose engine penetration falls short by more than ``tol_mm``), their crossing angles (min,
            max) and the deepest of them, and ``engine_excess_mm`` (largest engine penetration minus the
            audit's there).
        """
        m = self.zone == zone
        ov = self.overlaps.subset(m)
        short = ov.overlap_mm - self.engine_mm[m]
        bad = short > tol_mm
        em = self.engine_zone == zone
        excess = self.engine.penetration_mm[em] - self.audit_mm[em]
        return {
            "pairs": int(m.sum()),
            "audit_max_mm": float(ov.overlap_mm.max(initial=0.0)),
            "engine_max_mm": float(self.engine.penetration_mm[em].max(initial=0.0)),
            "engine_reported_max_mm": float((self.engine.penetration_mm * self.engine.zone_weight)[em].max(initial=0.0)),
            "worst_shortfall_mm": float(short.max(initial=0.0)),
            "short_pairs": int(bad.sum()),
            "short_pairs_angle_deg": [float(ov.angle_deg[bad].min(initial=90.0)),
                                      float(ov.angle_deg[bad].max(initial=0.0))] if bad.any() else [],
            "short_pairs_max_overlap_mm": float(ov.overlap_mm[bad].max(initial=0.0)),
            "engine_excess_mm": float(excess.max(initial=0.0)),
            "tol_mm": tol_mm,
        }


def compare_with_engine(overlaps: Overlaps, engine: EngineDepths, *, node_weight: np.ndarray | None = None,
                        match_mm: float = 0.3) -> Comparison:
    """Match every audit row with the engine's penetrations of the same two wires nearby, and back.

    Args:
        overlaps: The audit (:func:`centreline_overlaps` or :func:`spline_overlaps`), with node ids of the
            engine's numbering.
        engine: The engine's rows (:func:`engine_depths`).
        node_weight: The engine's wire-wire weight of each node (``ContactContribution.node_ww``: 0 in an
            excluded zone, rising to 1 over the fade-in ramp); ``None``: contact on everywhere.
        match_mm: An engine row and an audit row of the same two wires match when the engine's point is
            this close to the audit's closest points (a crossing's contact points lie within a piece of
            its deepest point; two crossings of one wire pair are much farther apart).

    Returns:
        The comparison (see :class:`Comparison`; :meth:`Comparison.summary` for the figures).
    """
    from scipy.spatial import cKDTree  # lazy: scipy's spatial module is needed by this check alone

    n = len(overlaps)
    if node_weight is None:
        zone = np.full(n, 2, dtype=np.int64)
    else:
        w = np.asarray(node_weight, dtype=float)
        lo = np.concatenate([w[overlaps.support_a], w[overlaps.support_b]], axis=1).min(axis=1, initial=1.0)
        zone = np.where(lo >= 1.0, 2, np.where(lo > 0.0, 1, 0))
    zw = engine.zone_weight  # interpolated node weights: 1 up to round-off where contact is fully on
    engine_zone = np.where(zw >= 1.0 - 1e-9, 2, np.where(zw > 0.0, 1, 0))
    key_a = np.minimum(overlaps.wire_a, overlaps.wire_b) * (1 << 31) + np.maximum(overlaps.wire_a, overlaps.wire_b)
    key_e = np.minimum(engine.wire_a, engine.wire_b) * (1 << 31) + np.maximum(engine.wire_a, engine.wire_b)
    best = np.zeros(n)
    back = np.zeros(len(engine))
    if n and len(engine):
        mid = overlaps.midpoint
        tree = cKDTree(engine.point)
        for i, hits in enumerate(tree.query_ball_point(mid, r=match_mm)):
            h = np.asarray(hits, dtype=np.int64)
            h = h[key_e[h] == key_a[i]]
            if len(h):
                best[i] = engine.penetration_mm[h].max()
        tree_a = cKDTree(mid)
        for j, hits in enumerate(tree_a.query_ball_point(engine.point, r=match_mm)):
            h = np.asarray(hits, dtype=np.int64)
            h = h[key_a[h] == key_e[j]]
            if len(h):
                back[j] = overlaps.overlap_mm[h].max()
    return Comparison(overlaps=overlaps, zone=zone, engine_mm=best, engine=engine, engine_zone=engine_zone,
                      audit_mm=back, match_mm=float(match_mm))
