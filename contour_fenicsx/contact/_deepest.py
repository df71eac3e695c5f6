"""The deepest point of each wire-wire candidate pair, for the reported penetration (output only).

Point contact acts at the closest points of two centreline pieces and line
contact at the slave piece's Gauss points (:mod:`._wire_wire`); at a shallow
crossing the deepest point usually lies between two Gauss points, so its
penetration is in no record. :func:`wire_wire_deepest` finds each
overlapping pair's true smallest distance by a projected Newton descent over
both pieces' parameters; no force acts there beyond what the records carry.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contour_fenicsx.contact._closest import segment_segment_closest
from contour_fenicsx.contact._pieces import _chord, _piece_coeffs, _power_form
from contour_fenicsx.contact._wire_wire import _zone_weight

#: Samples per piece of :func:`_pieces_min_distance`.
N_DEEPEST_SAMPLES = 9


@njit(cache=True)
def _candidate_chords(x, piece_nodes, piece_coef, cand):
    """Chord ends and deviation bound (``_chord``) of every piece in a candidate pair; -1 for the others."""
    npc = piece_nodes.shape[0]
    ch0 = np.zeros((npc, 3))
    ch1 = np.zeros((npc, 3))
    chd = np.full(npc, -1.0)
    for k in range(cand.shape[0]):
        for q in range(2):
            pc_ = cand[k, q]
            if chd[pc_] < 0.0:
                a_, b_, d_ = _chord(x, piece_nodes[pc_], piece_coef[pc_])
                ch0[pc_] = a_
                ch1[pc_] = b_
                chd[pc_] = d_
    return ch0, ch1, chd


@njit(cache=True)
def _pair_quadratics(As, At, u, v):
    """The squared distance f = |B_s(u) - B_t(v)|^2, its gradient (g0, g1) and Hessian (H00, H11, H01)."""
    f = 0.0
    g0 = 0.0
    g1 = 0.0
    H00 = 0.0
    H11 = 0.0
    H01 = 0.0
    for r in range(3):
        bs = As[0, r] + u * (As[1, r] + u * As[2, r])
        bt = At[0, r] + v * (At[1, r] + v * At[2, r])
        s1 = As[1, r] + 2.0 * u * As[2, r]
        t1 = At[1, r] + 2.0 * v * At[2, r]
        d = bs - bt
        f += d * d
        g0 += 2.0 * d * s1
        g1 -= 2.0 * d * t1
        H00 += 2.0 * (s1 * s1 + 2.0 * d * As[2, r])
        H11 += 2.0 * (t1 * t1 - 2.0 * d * At[2, r])
        H01 -= 2.0 * s1 * t1
    return f, g0, g1, H00, H11, H01


@njit(cache=True)
def _box_descent(As, At, u, v, fix_u):
    """A local minimum of |B_s(u) - B_t(v)|^2 over [0, 1]^2 from (u, v): (distance^2, u, v).

    Projected Newton steps on the free parameters (those not held at a bound
    by the gradient; with ``fix_u`` u stays where it is), the Hessian shifted
    to be positive definite where it is not (strongly bent pieces), with a
    backtracking line search: every step lowers the distance, so the
    iteration ends at a stationary point of the box problem no worse than its
    start. ``As``, ``At``: the pieces in powers of the parameter (:func:`_power_form`).
    """
    f, g0, g1, H00, H11, H01 = _pair_quadratics(As, At, u, v)
    for it in range(100):
        free_u = not (fix_u or (u <= 0.0 and g0 > 0.0) or (u >= 1.0 and g0 < 0.0))
        free_v = not ((v <= 0.0 and g1 > 0.0) or (v >= 1.0 and g1 < 0.0))
        scale = abs(H00) + abs(H11) + 1e-300
        pu = 0.0
        pv = 0.0
        if free_u and free_v:
            lmin = 0.5 * (H00 + H11) - np.sqrt(0.25 * (H00 - H11) ** 2 + H01 * H01)
            sh = max(0.0, 1e-10 * scale - lmin)
            a00 = H00 + sh
            a11 = H11 + sh
            det = a00 * a11 - H01 * H01
            pu = -(a11 * g0 - H01 * g1) / det
            pv = -(a00 * g1 - H01 * g0) / det
        elif free_u:
            pu = -g0 / max(H00, 1e-10 * scale)
        elif free_v:
            pv = -g1 / max(H11, 1e-10 * scale)
        else:
            break
        if not g0 * pu + g1 * pv < 0.0:
            break
        alpha = 1.0
        moved = False
        un = u
        vn = v
        while alpha > 1e-12:
            un = min(1.0, max(0.0, u + alpha * pu))
            vn = min(1.0, max(0.0, v + alpha * pv))
            fn, n0, n1, m00, m11, m01 = _pair_quadratics(As, At, un, vn)
            if fn < f:
                moved = True
                break
            alpha *= 0.5
        if not moved:
            break
        step = max(abs(un - u), abs(vn - v))
        u, v, f, g0, g1, H00, H11, H01 = un, vn, fn, n0, n1, m00, m11, m01
        if step < 1e-13:
            break
    return f, u, v


@njit(cache=True)
def _pieces_min_distance(As, At):
    """Smallest distance of two pieces over (u, v) in [0, 1]^2: (distance, u, v).

    The distance of two nearly parallel or strongly bent pieces can have more
    than one local minimum, along a long narrow valley of the parameter
    square. So: the distance from ``N_DEEPEST_SAMPLES`` points of each piece
    to the other piece (a descent in the other parameter from the projection
    on its chord), and a projected descent (:func:`_box_descent`) in both
    parameters from every local minimum of those samples; the best of them.
    Unlike point contact this covers nearly parallel pieces and closest
    points on a piece's end, unlike line contact it does not depend on where
    the Gauss points fall. ``As``, ``At``: the pieces in powers of the
    parameter (:func:`_power_form`).
    """
    n = N_DEEPEST_SAMPLES
    h = np.zeros(n)
    other = np.zeros(n)
    best = np.inf
    bu = 0.0
    bv = 0.0
    for side in range(2):
        P = As if side == 0 else At
        Q = At if side == 0 else As
        e2 = 0.0
        for r in range(3):
            e2 += (Q[1, r] + Q[2, r]) ** 2
        for i in range(n):
            q = i / (n - 1)
            # projection of the sample on the other piece's chord: the start in the other parameter
            dot = 0.0
            for r in range(3):
                dot += (P[0, r] + q * (P[1, r] + q * P[2, r]) - Q[0, r]) * (Q[1, r] + Q[2, r])
            w = min(1.0, max(0.0, dot / e2)) if e2 > 0.0 else 0.0
            h[i], _, other[i] = _box_descent(P, Q, q, w, True)
        for i in range(n):
            if (i > 0 and h[i - 1] < h[i]) or (i < n - 1 and h[i + 1] < h[i]):
                continue
            f, a, b = _box_descent(P, Q, i / (n - 1), other[i], False)
            if f < best:
                best = f
                bu, bv = (a, b) if side == 0 else (b, a)
    return np.sqrt(best), bu, bv


@njit(cache=True)
def wire_wire_deepest(x, piece_nodes, piece_coef, piece_radius, cand, node_w):
    """The deepest point of every candidate piece pair whose centrelines overlap (for the reported penetration).

    Point contact acts at the pieces' closest points, line contact at the
    slave piece's Gauss points; at a shallow crossing, where line contact
    takes over, the deepest point usually lies between two Gauss points and
    its penetration is not in any record. This evaluates each pair's true
    smallest distance (:func:`_pieces_min_distance`) for the output alone:
    no force acts there beyond what the records carry.

    Returns:
        (k, penetration, u, v, point, zone): the candidate rows ``k`` whose
        pieces are closer than r_s + r_t, the penetration r_s + r_t - distance,
        the parameters of the deepest point on the slave and master piece,
        that point on the slave centreline and the zone weight there (the
        product of both pieces' weights, as for the records).
    """
    nc = cand.shape[0]
    k_out = np.zeros(nc, dtype=np.int64)
    pen = np.zeros(nc)
    u_out = np.zeros(nc)
    v_out = np.zeros(nc)
    pts = np.zeros((nc, 3))
    zone = np.zeros(nc)
    # the pieces that appear in powers of u, their chords and half the deviation bound of _chord: a piece
    # lies within half its middle node's distance from the chord (its halves' control points do)
    npc = piece_nodes.shape[0]
    A = np.zeros((npc, 3, 3))
    ch0, ch1, chd = _candidate_chords(x, piece_nodes, piece_coef, cand)
    for pc_ in range(npc):
        if chd[pc_] >= 0.0:
            chd[pc_] *= 0.5
            _power_form(x, piece_nodes[pc_], piece_coef[pc_], A[pc_])
    m = 0
    for k in range(nc):
        s = cand[k, 0]
        t = cand[k, 1]
        off = piece_radius[s] + piece_radius[t]
        _, _, dch = segment_segment_closest(ch0[s], ch1[s], ch0[t], ch1[t])
        lim = off + chd[s] + chd[t]
        if dch >= lim * lim:
            continue
        d, u, v = _pieces_min_distance(A[s], A[t])
        if d >= off:
            continue
        ns_ = piece_nodes[s]
        nt_ = piece_nodes[t]
        cu, cu1, _ = _piece_coeffs(piece_coef[s], u)
        cv, cv1, _ = _piece_coeffs(piece_coef[t], v)
        zs, _ = _zone_weight(node_w, ns_, cu, cu1)
        zt, _ = _zone_weight(node_w, nt_, cv, cv1)
        for r in range(3):
            pts[m, r] = A[s, 0, r] + u * (A[s, 1, r] + u * A[s, 2, r])
        k_out[m] = k
        pen[m] = off - d
        u_out[m] = u
        v_out[m] = v
        zone[m] = zs * zt
        m += 1
    return k_out[:m], pen[:m], u_out[:m], v_out[:m], pts[:m], zone[:m]
