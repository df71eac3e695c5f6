"""Wire topology and the C1 centreline pieces of wire-wire contact.

:func:`order_wires` orders the segments of each wire (open chains and closed
loops). For contact, a wire with nodes v_0 .. v_n is the C1 quadratic
B-spline whose control polygon is the polyline: the piece centred at an
interior node v_i runs from the midpoint of (v_{i-1}, v_i) to that of
(v_i, v_{i+1}); the end pieces are the straight half segments at the wire
ends. A piece is B(u) = sum_k (a_k + b_k u + e_k u^2) x_k over its three
nodes (coefficients ``coef[k] = (a_k, b_k, e_k)``). Closest points then move
continuously from piece to piece, which a polyline's kinks do not allow.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contour_fenicsx.contact._closest import _clamp01


@njit(cache=True)
def _other_segment(s, v, wire, seg_wire, ptr, adj):
    for p in range(ptr[v], ptr[v + 1]):
        t = adj[p]
        if t != s and seg_wire[t] == wire:
            return t
    return -1


@njit(cache=True)
def order_wires(seg_nodes, seg_wire, n_nodes):
    """Ordinal of each segment along its wire, its neighbours and the loop period.

    Segments of one wire must form a simple chain (open) or loop (closed);
    node order within a segment does not matter. Returns (ordinal, prev,
    next, period) with period = number of segments of a closed wire, else 0.
    """
    ns = seg_nodes.shape[0]
    ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    for s in range(ns):
        ptr[seg_nodes[s, 0] + 1] += 1
        ptr[seg_nodes[s, 1] + 1] += 1
    for v in range(n_nodes):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    adj = np.empty(2 * ns, dtype=np.int64)
    for s in range(ns):
        for k in range(2):
            v = seg_nodes[s, k]
            adj[fill[v]] = s
            fill[v] += 1
    ordinal = np.full(ns, -1, dtype=np.int64)
    prev = np.full(ns, -1, dtype=np.int64)
    nxt = np.full(ns, -1, dtype=np.int64)
    period = np.zeros(ns, dtype=np.int64)
    for s0 in range(ns):
        if ordinal[s0] >= 0:
            continue
        w = seg_wire[s0]
        # walk backwards through node 0 to the start of the chain (or around a loop)
        st = s0
        v = seg_nodes[s0, 0]
        closed = False
        count = 0
        while True:
            t = _other_segment(st, v, w, seg_wire, ptr, adj)
            if t < 0:
                break
            if t == s0:
                closed = True
                break
            v = seg_nodes[t, 0] if seg_nodes[t, 1] == v else seg_nodes[t, 1]
            st = t
            count += 1
            if count > ns:
                break
        # st is the first segment, v its free node (for an open chain)
        if closed:
            st = s0
            v = seg_nodes[s0, 0]
        cur = st
        k = 0
        p = -1
        while cur >= 0 and ordinal[cur] < 0:
            ordinal[cur] = k
            prev[cur] = p
            if p >= 0:
                nxt[p] = cur
            # leave through the node that is not v
            v = seg_nodes[cur, 1] if seg_nodes[cur, 0] == v else seg_nodes[cur, 0]
            p = cur
            cur = _other_segment(cur, v, w, seg_wire, ptr, adj)
            k += 1
        if closed:
            nxt[p] = st
            prev[st] = p
            # walk again to set the period
            cur = st
            while True:
                period[cur] = k
                cur = nxt[cur]
                if cur == st or cur < 0:
                    break
    return ordinal, prev, nxt, period


@njit(cache=True)
def _piece_eval(x, nodes, coef, u):
    B = np.zeros(3)
    B1 = np.zeros(3)
    B2 = np.zeros(3)
    for k in range(3):
        a, b, e = coef[k, 0], coef[k, 1], coef[k, 2]
        c0 = a + b * u + e * u * u
        c1 = b + 2.0 * e * u
        c2 = 2.0 * e
        v = nodes[k]
        for r in range(3):
            B[r] += c0 * x[v, r]
            B1[r] += c1 * x[v, r]
            B2[r] += c2 * x[v, r]
    return B, B1, B2


@njit(cache=True)
def _piece_coeffs(coef, u):
    c = np.empty(3)
    c1 = np.empty(3)
    c2 = np.empty(3)
    for k in range(3):
        c[k] = coef[k, 0] + coef[k, 1] * u + coef[k, 2] * u * u
        c1[k] = coef[k, 1] + 2.0 * coef[k, 2] * u
        c2[k] = 2.0 * coef[k, 2]
    return c, c1, c2


@njit(cache=True)
def _power_form(x, nodes, coef, A):
    """Fill ``A`` (3, 3) with the piece in powers of u: B(u) = A[0] + A[1] u + A[2] u^2."""
    A[:, :] = 0.0
    for k in range(3):
        for r in range(3):
            xv = x[nodes[k], r]
            A[0, r] += coef[k, 0] * xv
            A[1, r] += coef[k, 1] * xv
            A[2, r] += coef[k, 2] * xv


@njit(cache=True)
def _chord(x, nodes, coef):
    """Chord B(1) - B(0) of a piece and the deviation bound of the curve from it."""
    p0, _, _ = _piece_eval(x, nodes, coef, 0.0)
    p1, _, _ = _piece_eval(x, nodes, coef, 1.0)
    # the piece lies in the triangle of its nodes' hull; bound by the middle node's distance
    mid = x[nodes[1]]
    e = p1 - p0
    ll = e @ e
    t = _clamp01(((mid - p0) @ e) / ll) if ll > 0 else 0.0
    dv = mid - p0 - t * e
    return p0, p1, np.sqrt(dv @ dv)


@njit(cache=True)
def build_pieces(seg_nodes, seg_wire, seg_prev, seg_next, seg_radius, x_ref):
    """C1 centreline pieces of all wires (see the module docstring).

    Returns (nodes (m, 3), coef (m, 3, 3), wire, ordinal, period, prev, next,
    owner segment, radius, reference length); the third node of a straight
    end piece repeats the second with zero coefficients.
    """
    ns = seg_nodes.shape[0]
    cap = 2 * ns + 2
    pn = np.zeros((cap, 3), dtype=np.int64)
    pc = np.zeros((cap, 3, 3))
    pw = np.zeros(cap, dtype=np.int64)
    po = np.zeros(cap, dtype=np.int64)
    pper = np.zeros(cap, dtype=np.int64)
    pprev = np.full(cap, -1, dtype=np.int64)
    pnext = np.full(cap, -1, dtype=np.int64)
    pown = np.zeros(cap, dtype=np.int64)
    prad = np.zeros(cap)
    seen = np.zeros(ns, dtype=np.bool_)
    m = 0
    for s0 in range(ns):
        if seen[s0]:
            continue
        # find the first segment of this wire: walk back through prev (stop on a loop)
        st = s0
        closed = False
        cnt = 0
        while seg_prev[st] >= 0:
            st = seg_prev[st]
            cnt += 1
            if st == s0 or cnt > ns:
                closed = True
                break
        if closed:
            st = s0
        # ordered segments and nodes
        segs = np.empty(ns, dtype=np.int64)
        nseg = 0
        cur = st
        while cur >= 0 and not seen[cur]:
            seen[cur] = True
            segs[nseg] = cur
            nseg += 1
            cur = seg_next[cur]
        nodes = np.empty(nseg + 1, dtype=np.int64)
        a, b = seg_nodes[segs[0], 0], seg_nodes[segs[0], 1]
        if nseg > 1:
            n0, n1 = seg_nodes[segs[1], 0], seg_nodes[segs[1], 1]
            if a == n0 or a == n1:
                a, b = b, a
        nodes[0] = a
        nodes[1] = b
        for i in range(1, nseg):
            u0, u1 = seg_nodes[segs[i], 0], seg_nodes[segs[i], 1]
            nodes[i + 1] = u1 if u0 == nodes[i] else u0
        first = m
        w = seg_wire[segs[0]]
        if closed:
            nn = nseg  # nodes[nseg] == nodes[0]
            for i in range(nn):
                pn[m, 0] = nodes[(i - 1) % nn]
                pn[m, 1] = nodes[i]
                pn[m, 2] = nodes[(i + 1) % nn]
                pc[m, 0, 0], pc[m, 0, 1], pc[m, 0, 2] = 0.5, -1.0, 0.5
                pc[m, 1, 0], pc[m, 1, 1], pc[m, 1, 2] = 0.5, 1.0, -1.0
                pc[m, 2, 0], pc[m, 2, 1], pc[m, 2, 2] = 0.0, 0.0, 0.5
                pown[m] = segs[i]
                prad[m] = max(seg_radius[segs[i]], seg_radius[segs[(i - 1) % nn]])
                pw[m] = w
                po[m] = i
                pper[m] = nn
                m += 1
            for i in range(nn):
                pprev[first + i] = first + (i - 1) % nn
                pnext[first + i] = first + (i + 1) % nn
        else:
            # start piece: straight half of the first segment
            pn[m, 0], pn[m, 1], pn[m, 2] = nodes[0], nodes[1], nodes[1]
            pc[m, 0, 0], pc[m, 0, 1] = 1.0, -0.5
            pc[m, 1, 0], pc[m, 1, 1] = 0.0, 0.5
            pown[m] = segs[0]
            prad[m] = seg_radius[segs[0]]
            m += 1
            for i in range(1, nseg):
                pn[m, 0], pn[m, 1], pn[m, 2] = nodes[i - 1], nodes[i], nodes[i + 1]
                pc[m, 0, 0], pc[m, 0, 1], pc[m, 0, 2] = 0.5, -1.0, 0.5
                pc[m, 1, 0], pc[m, 1, 1], pc[m, 1, 2] = 0.5, 1.0, -1.0
                pc[m, 2, 0], pc[m, 2, 1], pc[m, 2, 2] = 0.0, 0.0, 0.5
                pown[m] = segs[i]
                prad[m] = max(seg_radius[segs[i]], seg_radius[segs[i - 1]])
                m += 1
            pn[m, 0], pn[m, 1], pn[m, 2] = nodes[nseg - 1], nodes[nseg], nodes[nseg]
            pc[m, 0, 0], pc[m, 0, 1] = 0.5, -0.5
            pc[m, 1, 0], pc[m, 1, 1] = 0.5, 0.5
            pown[m] = segs[nseg - 1]
            prad[m] = seg_radius[segs[nseg - 1]]
            m += 1
            for i in range(first, m):
                pw[i] = w
                po[i] = i - first
                if i > first:
                    pprev[i] = i - 1
                if i < m - 1:
                    pnext[i] = i + 1
    # reference arc lengths (3-point Gauss)
    gx = np.array((0.5 - 0.5 * np.sqrt(0.6), 0.5, 0.5 + 0.5 * np.sqrt(0.6)))
    gw = np.array((5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0))
    plen = np.zeros(m)
    for i in range(m):
        for q in range(3):
            _, B1, _ = _piece_eval(x_ref, pn[i], pc[i], gx[q])
            plen[i] += gw[q] * np.sqrt(B1 @ B1)
    return (pn[:m], pc[:m], pw[:m], po[:m], pper[:m], pprev[:m], pnext[:m], pown[:m], prad[:m], plen)
