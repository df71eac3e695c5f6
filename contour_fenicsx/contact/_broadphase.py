"""Broad phase and narrow-phase filters of the contact search (Verlet candidate lists).

Boxes of segments, triangles and centreline pieces; all overlapping pairs of
two box sets from a uniform grid stored in a spatial hash
(:func:`grid_overlaps`); the filters that keep the candidate pairs closer
than the contact distance plus a skin.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contour_fenicsx.contact._closest import _segment_triangle_dist2, segment_segment_closest
from contour_fenicsx.contact._pieces import _chord


@njit(cache=True)
def _hash3(ix, iy, iz, mask):
    h = (ix * np.int64(73856093)) ^ (iy * np.int64(19349663)) ^ (iz * np.int64(83492791))
    return h & mask


@njit(cache=True)
def _cell_range(lo, hi, origin, inv):
    """Grid cells (lo0, lo1, lo2, hi0, hi1, hi2) spanned by the box [lo, hi] (cell size 1 / inv)."""
    return (int(np.floor((lo[0] - origin[0]) * inv)), int(np.floor((lo[1] - origin[1]) * inv)),
            int(np.floor((lo[2] - origin[2]) * inv)), int(np.floor((hi[0] - origin[0]) * inv)),
            int(np.floor((hi[1] - origin[1]) * inv)), int(np.floor((hi[2] - origin[2]) * inv)))


@njit(cache=True)
def grid_overlaps(q_lo, q_hi, t_lo, t_hi, cell):
    """All pairs (i, j) with box q_i overlapping box t_j (each pair once).

    A uniform grid of cell size ``cell`` is stored in a hash table
    (counting sort of (cell, box) entries); a pair is reported only from the
    grid cell that contains the lower corner of the two boxes' intersection,
    so it is found exactly once without a dedupe pass. Cost is linear in the
    number of boxes when ``cell`` is about the box size.
    """
    nt = t_lo.shape[0]
    nq = q_lo.shape[0]
    origin = np.empty(3)
    for k in range(3):
        m = np.inf
        for i in range(nt):
            m = min(m, t_lo[i, k])
        for i in range(nq):
            m = min(m, q_lo[i, k])
        origin[k] = m if np.isfinite(m) else 0.0
    inv = 1.0 / cell
    # count entries
    n_entries = 0
    for i in range(nt):
        c = 1
        for k in range(3):
            c *= int(np.floor((t_hi[i, k] - origin[k]) * inv)) - int(np.floor((t_lo[i, k] - origin[k]) * inv)) + 1
        n_entries += c
    size = 1
    while size < 2 * n_entries + 1:
        size *= 2
    mask = np.int64(size - 1)
    start = np.zeros(size + 1, dtype=np.int64)
    for i in range(nt):
        lo0, lo1, lo2, hi0, hi1, hi2 = _cell_range(t_lo[i], t_hi[i], origin, inv)
        for ix in range(lo0, hi0 + 1):
            for iy in range(lo1, hi1 + 1):
                for iz in range(lo2, hi2 + 1):
                    start[_hash3(ix, iy, iz, mask) + 1] += 1
    for h in range(size):
        start[h + 1] += start[h]
    fill = start[:-1].copy()
    item = np.empty(n_entries, dtype=np.int64)
    icell = np.empty((n_entries, 3), dtype=np.int64)
    for i in range(nt):
        lo0, lo1, lo2, hi0, hi1, hi2 = _cell_range(t_lo[i], t_hi[i], origin, inv)
        for ix in range(lo0, hi0 + 1):
            for iy in range(lo1, hi1 + 1):
                for iz in range(lo2, hi2 + 1):
                    h = _hash3(ix, iy, iz, mask)
                    p = fill[h]
                    item[p] = i
                    icell[p, 0] = ix
                    icell[p, 1] = iy
                    icell[p, 2] = iz
                    fill[h] += 1
    cap = max(16, 4 * nq)
    out = np.empty((cap, 2), dtype=np.int64)
    n = 0
    for a in range(nq):
        lo0, lo1, lo2, hi0, hi1, hi2 = _cell_range(q_lo[a], q_hi[a], origin, inv)
        for ix in range(lo0, hi0 + 1):
            for iy in range(lo1, hi1 + 1):
                for iz in range(lo2, hi2 + 1):
                    h = _hash3(ix, iy, iz, mask)
                    for p in range(start[h], start[h + 1]):
                        if icell[p, 0] != ix or icell[p, 1] != iy or icell[p, 2] != iz:
                            continue
                        b = item[p]
                        ok = True
                        for k in range(3):
                            if q_lo[a, k] > t_hi[b, k] or t_lo[b, k] > q_hi[a, k]:
                                ok = False
                                break
                        if not ok:
                            continue
                        # report from the cell holding the intersection's lower corner
                        c0 = int(np.floor((max(q_lo[a, 0], t_lo[b, 0]) - origin[0]) * inv))
                        c1 = int(np.floor((max(q_lo[a, 1], t_lo[b, 1]) - origin[1]) * inv))
                        c2 = int(np.floor((max(q_lo[a, 2], t_lo[b, 2]) - origin[2]) * inv))
                        if c0 != ix or c1 != iy or c2 != iz:
                            continue
                        if n == cap:
                            cap *= 2
                            tmp = np.empty((cap, 2), dtype=np.int64)
                            tmp[:n] = out[:n]
                            out = tmp
                        out[n, 0] = a
                        out[n, 1] = b
                        n += 1
    return out[:n]


@njit(cache=True)
def segment_boxes(x, seg_nodes, pad):
    """Axis-aligned boxes of segments grown by ``pad`` (per segment)."""
    m = seg_nodes.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for i in range(m):
        a = seg_nodes[i, 0]
        b = seg_nodes[i, 1]
        for k in range(3):
            lo[i, k] = min(x[a, k], x[b, k]) - pad[i]
            hi[i, k] = max(x[a, k], x[b, k]) + pad[i]
    return lo, hi


@njit(cache=True)
def _node_triple_boxes(x, nodes3, pad):
    """Axis-aligned boxes of the nodes ``nodes3`` (m, 3) of each item, grown by ``pad`` (per item)."""
    m = nodes3.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for i in range(m):
        for k in range(3):
            a = x[nodes3[i, 0], k]
            b = x[nodes3[i, 1], k]
            c = x[nodes3[i, 2], k]
            lo[i, k] = min(a, min(b, c)) - pad[i]
            hi[i, k] = max(a, max(b, c)) + pad[i]
    return lo, hi


@njit(cache=True)
def triangle_boxes(x, tri_nodes, pad):
    """Axis-aligned boxes of triangles grown by ``pad`` (scalar)."""
    return _node_triple_boxes(x, tri_nodes, np.full(tri_nodes.shape[0], pad))


@njit(cache=True)
def piece_boxes(x, piece_nodes, pad):
    """Boxes of pieces (their nodes' boxes contain the curve) grown by ``pad`` (per piece)."""
    return _node_triple_boxes(x, piece_nodes, pad)


@njit(cache=True)
def max_displacement2(x, x0):
    """max_i |x_i - x0_i|^2."""
    m = 0.0
    for i in range(x.shape[0]):
        d = 0.0
        for k in range(3):
            d += (x[i, k] - x0[i, k]) ** 2
        m = max(m, d)
    return m


# --------------------------------------------------------------------------
# narrow phase filters (Verlet candidate lists)
# --------------------------------------------------------------------------
@njit(cache=True)
def filter_wire_tri(pairs, queries, x, seg_nodes, seg_radius, seg_excl, tri_nodes, half_thickness, skin):
    """Keep (slave segment, triangle) candidates closer than r + t/2 + skin."""
    n = pairs.shape[0]
    out = np.empty((n, 2), dtype=np.int64)
    m = 0
    for k in range(n):
        s = queries[pairs[k, 0]]
        t = pairs[k, 1]
        if seg_excl[s]:
            continue
        a0 = x[seg_nodes[s, 0]]
        a1 = x[seg_nodes[s, 1]]
        t0 = x[tri_nodes[t, 0]]
        t1 = x[tri_nodes[t, 1]]
        t2 = x[tri_nodes[t, 2]]
        lim = seg_radius[s] + half_thickness + skin
        # distance segment-triangle: min over segment samples is not exact; use
        # the exact minimum of point-triangle distance along the segment
        # bracketed by endpoint and edge-segment tests.
        d2 = _segment_triangle_dist2(a0, a1, t0, t1, t2)
        if d2 < lim * lim:
            out[m, 0] = s
            out[m, 1] = t
            m += 1
    res = out[:m]
    order = np.argsort(res[:, 0] * (tri_nodes.shape[0] + 1) + res[:, 1])
    return res[order]


@njit(cache=True)
def filter_pieces(pairs, queries, x, piece_nodes, piece_coef, piece_wire, piece_ord, piece_period,
                  piece_radius, piece_excl, n_exclude, skin):
    """Candidate piece pairs (slave, master) for wire-wire contact.

    Slave rule: lower wire id, within a wire the lower piece id; pieces of
    one wire at most ``n_exclude`` apart (cyclically on closed wires) are
    skipped; kept if a lower bound of their distance (chords minus the
    curves' deviation from them) is below r1 + r2 + skin. Sorted by slave,
    master wire, master.
    """
    n = pairs.shape[0]
    out = np.empty((n, 2), dtype=np.int64)
    m = 0
    for k in range(n):
        s = queries[pairs[k, 0]]
        t = pairs[k, 1]
        if s == t:
            continue
        ws = piece_wire[s]
        wt = piece_wire[t]
        if ws > wt:
            continue
        if ws == wt:
            if s > t:
                continue
            dord = abs(piece_ord[s] - piece_ord[t])
            if piece_period[s] > 0:
                dord = min(dord, piece_period[s] - dord)
            if dord <= n_exclude:
                continue
        if piece_excl[s] or piece_excl[t]:
            continue
        a0, a1, ds = _chord(x, piece_nodes[s], piece_coef[s])
        b0, b1, dt = _chord(x, piece_nodes[t], piece_coef[t])
        _, _, d2 = segment_segment_closest(a0, a1, b0, b1)
        lim = piece_radius[s] + piece_radius[t] + skin + ds + dt
        if d2 < lim * lim:
            out[m, 0] = s
            out[m, 1] = t
            m += 1
    res = out[:m]
    ns = piece_nodes.shape[0] + 1
    nw = piece_wire.max() + 2 if piece_wire.shape[0] > 0 else 1
    sort_key = np.empty(m, dtype=np.int64)
    for k in range(m):
        sort_key[k] = (res[k, 0] * nw + piece_wire[res[k, 1]]) * ns + res[k, 1]
    order = np.argsort(sort_key)
    return res[order]
