"""Wire-wire contact between C1 centreline pieces: point contact, line contact and their blend.

Point contact acts at the closest points of two pieces (:func:`_closest_params`),
line contact at Gauss points of the slave piece projected on the master
(:func:`_project_params`); a weight from the angle between the centreline
tangents blends the two (:func:`_angle_weight_tangents`), and node weights
fade the contact in next to excluded zones (:func:`_zone_weight`). One
geometry pass lists the active points (:func:`_wire_wire_contacts`), then
:func:`eval_wire_wire_pieces` fills in their records. The deepest point of
every overlapping pair, for the reported penetration, is in :mod:`._deepest`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contour_fenicsx.contact._closest import _clamp01, _closest_geometry, segment_segment_closest
from contour_fenicsx.contact._laws import _penalty_friction, _slip_increment
from contour_fenicsx.contact._pieces import _piece_coeffs, _power_form
from contour_fenicsx.contact._records import FI_ZONE, KIND_LINE, KIND_POINT, _alloc, _history, _slave_run_end, _store


@njit(cache=True)
def _pieces_closest(x, ns, cs, nt, ct):
    """Closest points (u, v) of two pieces: a stationary point of |B_s(u) - B_t(v)|^2 from the chords'.

    Newton steps where the Hessian of the squared distance is positive
    definite, Gauss-Newton steps (its tangent part ``[[Bs'.Bs', -Bs'.Bt'],
    [., Bt'.Bt']]``, positive definite unless the pieces are parallel)
    where it is not: with strongly bent wires the curvature terms
    ``d . B''`` make the Hessian indefinite away from the solution (the
    released-braid crossing of ``tests/test_contact_kernels.py``,
    ``BENT_CROSSING``). The stationary point must have a non-singular
    Hessian (the contact's tangent inverts it; a saddle of the distance,
    two wires crossing while both bend around each other, is a valid
    contact point).

    Returns (ok, u, v): ok False for nearly parallel pieces (line contact
    takes over there), when the iteration leaves a neighbourhood of the
    pieces or does not converge. The iteration itself is :func:`_closest_params`.
    """
    As = np.zeros((3, 3))
    At = np.zeros((3, 3))
    _power_form(x, ns, cs, As)
    _power_form(x, nt, ct, At)
    return _closest_params(As, At, As[0] + As[1] + As[2], At[0] + At[1] + At[2])


@njit(cache=True)
def _closest_params(As, At, a1, b1):
    """:func:`_pieces_closest` of two pieces in powers of the parameter (:func:`_power_form`).

    ``a1``, ``b1``: the pieces' ends B(1) (their chords start at ``As[0]``,
    ``At[0]``). Scalar arithmetic (no temporaries): the geometry pass of
    :func:`eval_wire_wire_pieces` runs it on every candidate pair that the
    chord test keeps. d = B_s(u) - B_t(v) is taken as (B_s(0) - B_t(0)) plus
    the pieces' shapes: as the difference of two positions far from the
    origin (16 mm on the full device) its rounding kept some Newton steps
    of a converged crossing above the 1e-13 tolerance, and the crossing was
    lost.
    """
    u, v, _ = segment_segment_closest(As[0], a1, At[0], b1)
    for it in range(60):
        F0 = 0.0
        F1 = 0.0
        G00 = 0.0
        G11 = 0.0
        H01 = 0.0
        ds2 = 0.0
        dt2 = 0.0
        for r in range(3):
            s1 = As[1, r] + 2.0 * u * As[2, r]
            t1 = At[1, r] + 2.0 * v * At[2, r]
            d = (As[0, r] - At[0, r]) + u * (As[1, r] + u * As[2, r]) - v * (At[1, r] + v * At[2, r])
            F0 += d * s1
            F1 -= d * t1
            G00 += s1 * s1
            G11 += t1 * t1
            H01 -= s1 * t1
            ds2 += 2.0 * d * As[2, r]
            dt2 += 2.0 * d * At[2, r]
        gdet = G00 * G11 - H01 * H01
        if gdet <= 1e-12 * G00 * G11:
            return False, u, v
        H00 = G00 + ds2
        H11 = G11 - dt2
        det = H00 * H11 - H01 * H01
        if H00 > 0.0 and det > 0.1 * gdet:  # Newton
            du = -(H11 * F0 - H01 * F1) / det
            dv = -(H00 * F1 - H01 * F0) / det
        else:  # Gauss-Newton
            du = -(G11 * F0 - H01 * F1) / gdet
            dv = -(G00 * F1 - H01 * F0) / gdet
        stp = max(abs(du), abs(dv))
        if stp > 0.5:
            du *= 0.5 / stp
            dv *= 0.5 / stp
        u += du
        v += dv
        if u < -0.5 or u > 1.5 or v < -0.5 or v > 1.5:
            return False, u, v
        if stp < 1e-13:
            return abs(det) > 1e-8 * G00 * G11, u, v
    return False, u, v


@njit(cache=True)
def _project_params(At, b1, xs):
    """Closest point v of a piece in powers of the parameter to the point ``xs`` (from the chord's).

    Newton where the second derivative of the squared distance is positive,
    Gauss-Newton (``Bt'.Bt'``) where it is not (see :func:`_pieces_closest`);
    the stationary point must not be degenerate. ``b1``: the piece's end
    B(1). Scalar arithmetic.
    """
    ee = 0.0
    pe = 0.0
    for r in range(3):
        e = b1[r] - At[0, r]
        ee += e * e
        pe += (xs[r] - At[0, r]) * e
    v = _clamp01(pe / ee)
    for it in range(60):
        f = 0.0
        g = 0.0
        dt2 = 0.0
        for r in range(3):
            t1 = At[1, r] + 2.0 * v * At[2, r]
            d = (xs[r] - At[0, r]) - v * (At[1, r] + v * At[2, r])  # xs - B_t(0) first, as in _closest_params
            f -= d * t1
            g += t1 * t1
            dt2 += 2.0 * d * At[2, r]
        h = g - dt2
        dv = -f / h if h > 0.1 * g else -f / g
        if abs(dv) > 0.5:
            dv = 0.5 * dv / abs(dv)
        v += dv
        if v < -0.5 or v > 1.5:
            return False, v
        if abs(dv) < 1e-13:
            return abs(h) > 1e-8 * g, v
    return False, v


@njit(cache=True)
def _smooth_angle_weight(s, s_lo, s_hi):
    """w(cos^2): 1 for cos^2 <= s_lo, 0 for cos^2 >= s_hi, C1 smoothstep between; (w, dw/dcos^2)."""
    if s <= s_lo:
        return 1.0, 0.0
    if s >= s_hi:
        return 0.0, 0.0
    xx = (s_hi - s) / (s_hi - s_lo)
    return xx * xx * (3.0 - 2.0 * xx), 6.0 * xx * (1.0 - xx) * (-1.0 / (s_hi - s_lo))


@njit(cache=True)
def _tangent(X, cp):
    """sum_k cp_k X_k over a piece's three nodes: its tangent (cp: the coefficients' derivatives) or its point.

    With the coefficients themselves (``cp`` = c) it is the piece's point, as :func:`_piece_eval` gives it.
    """
    T = np.zeros(3)
    for k in range(3):
        for a in range(3):
            T[a] += cp[k] * X[k, a]
    return T


@njit(cache=True)
def _cos2(Ts, Tt):
    """cos^2 of the angle between two tangents and its gradients with respect to them."""
    l1 = 0.0
    l2 = 0.0
    b = 0.0
    for a in range(3):
        l1 += Ts[a] * Ts[a]
        l2 += Tt[a] * Tt[a]
        b += Ts[a] * Tt[a]
    s = b * b / (l1 * l2)
    gs = np.empty(3)
    gt = np.empty(3)
    for a in range(3):
        gs[a] = 2.0 * b * Tt[a] / (l1 * l2) - 2.0 * s * Ts[a] / l1
        gt[a] = 2.0 * b * Ts[a] / (l1 * l2) - 2.0 * s * Tt[a] / l2
    return s, gs, gt


@njit(cache=True)
def _param_gradient(dc, cp, off):
    """dp/dq of a piece parameter p from dc_k/dq = cp_k dp/dq on the piece's three coefficients.

    ``dc`` rows ``off .. off + 2`` are the piece's coefficient derivatives as
    returned by :func:`_closest_geometry` (with the sign of ``cp``).
    """
    nrm = 0.0
    g = np.zeros(dc.shape[1])
    for k in range(3):
        nrm += cp[k] * cp[k]
        for col in range(dc.shape[1]):
            g[col] += cp[k] * dc[off + k, col]
    for col in range(dc.shape[1]):
        g[col] /= nrm
    return g


@njit(cache=True)
def _angle_weight_tangents(Xs, cs1, cs2, Ps, Xt, ct1, ct2, Pt, s_lo, s_hi, want_jac):
    """Point/line blending weight from the angle between the two centreline tangents.

    The tangents are taken at the contact parameters (``cs1``, ``ct1``: the
    coefficients' first derivatives there, ``cs2``, ``ct2`` the second), so
    the weight is continuous as a contact point moves from one C1 piece to
    the next, which a weight per piece (from its chord) is not. ``Ps``,
    ``Pt``: the parameters' gradients with respect to the 18 nodal
    coordinates (zero for a fixed Gauss point). Returns (w, dw/dq (18)).
    """
    Ts = _tangent(Xs, cs1)
    Tt = _tangent(Xt, ct1)
    s, gs, gt = _cos2(Ts, Tt)
    w, dwds = _smooth_angle_weight(s, s_lo, s_hi)
    dw = np.zeros(18)
    if not want_jac or dwds == 0.0:
        return w, dw
    Ss = _tangent(Xs, cs2)
    St = _tangent(Xt, ct2)
    for k in range(3):
        for a in range(3):
            dw[3 * k + a] += dwds * cs1[k] * gs[a]
            dw[9 + 3 * k + a] += dwds * ct1[k] * gt[a]
    gS = 0.0
    gT = 0.0
    for a in range(3):
        gS += gs[a] * Ss[a]
        gT += gt[a] * St[a]
    cs_ = dwds * gS
    ct_ = dwds * gT
    for col in range(18):
        dw[col] += cs_ * Ps[col] + ct_ * Pt[col]
    return w, dw


@njit(cache=True)
def _zone_weight(node_w, nodes, c, c1):
    """Contact weight of a piece at a contact parameter, clipped to [0, 1], and its parameter derivative.

    ``c``, ``c1``: the piece's shape coefficients and their derivatives at the
    parameter. The derivative is 0 where the weight is clipped.
    """
    z = 0.0
    z1 = 0.0
    for q in range(3):
        z += c[q] * node_w[nodes[q]]
        z1 += c1[q] * node_w[nodes[q]]
    if z >= 1.0:
        return 1.0, 0.0
    if z <= 0.0:
        return 0.0, 0.0
    return z, z1


# --------------------------------------------------------------------------
# pieces of one contact pair: slave piece s (nodes 0-2), master piece t (nodes 3-5)
# --------------------------------------------------------------------------
@njit(cache=True)
def _pair_frame(x, ns_, cs_, u, nt_, ct_, v, Xl):
    """Node positions of a piece pair (into ``Xl``) and both pieces' coefficients at (u, v).

    Returns (cu, cu1, cu2, cv, cv1, cv2): the coefficients and their first
    and second parameter derivatives.
    """
    for q in range(3):
        for r in range(3):
            Xl[q, r] = x[ns_[q], r]
            Xl[3 + q, r] = x[nt_[q], r]
    cu, cu1, cu2 = _piece_coeffs(cs_, u)
    cv, cv1, cv2 = _piece_coeffs(ct_, v)
    return cu, cu1, cu2, cv, cv1, cv2


@njit(cache=True)
def _pair_geometry(xn, ns_, nt_, Xl, Xnl, nodes6, cu, cu1, cu2, cv, cv1, cv2, P, c, Cp, Cpp, want_jac):
    """Gap geometry of d = B_s(u) - B_t(v) over the pair's six nodes (:func:`_closest_geometry`).

    ``P`` = 2: point contact, both parameters free; ``P`` = 1: line contact,
    the slave point is a fixed Gauss point and only v is free. Fills
    ``nodes6`` and ``Xnl`` (committed positions) and the coefficient buffers.
    """
    for q in range(3):
        nodes6[q] = ns_[q]
        nodes6[3 + q] = nt_[q]
    for q in range(6):
        Xnl[q] = xn[nodes6[q]]
    Cp[:, :] = 0.0
    Cpp[:, :, :] = 0.0
    jv = P - 1  # the index of the master parameter v
    for q in range(3):
        c[q] = cu[q]
        c[3 + q] = -cv[q]
        if P == 2:
            Cp[q, 0] = cu1[q]
            Cpp[q, 0, 0] = cu2[q]
        Cp[3 + q, jv] = -cv1[q]
        Cpp[3 + q, jv, jv] = -cv2[q]
    return _closest_geometry(Xl, Xnl, c, Cp, Cpp, P, want_jac)


#: Relative slack of the chord tests of :func:`_wire_wire_contacts` (they reject exactly, up to round-off).
CHORD_TEST_SLACK = 1e-9


@njit(cache=True)
def _candidate_powers(x, piece_nodes, piece_coef, cand):
    """Every piece of a candidate pair in powers of u (:func:`_power_form`), its end B(1) and deviation bound.

    A piece is the quadratic Bezier curve of control points B(0), B(0) + B'(0)/2
    and B(1), so it lies within half the middle control point's distance
    from its chord (a point of the curve is a convex combination of points
    of the chord plus 2 u (1 - u) <= 1/2 times that distance). Returns (A,
    end, dev), dev -1 for the pieces in no candidate pair.
    """
    npc = piece_nodes.shape[0]
    A = np.zeros((npc, 3, 3))
    end = np.zeros((npc, 3))
    dev = np.full(npc, -1.0)
    for k in range(cand.shape[0]):
        for q in range(2):
            pc_ = cand[k, q]
            if dev[pc_] >= 0.0:
                continue
            _power_form(x, piece_nodes[pc_], piece_coef[pc_], A[pc_])
            ll = 0.0
            me = 0.0
            for r in range(3):
                end[pc_, r] = A[pc_, 0, r] + A[pc_, 1, r] + A[pc_, 2, r]
                e = end[pc_, r] - A[pc_, 0, r]
                ll += e * e
                me += 0.5 * A[pc_, 1, r] * e
            t = _clamp01(me / ll) if ll > 0.0 else 0.0
            dd = 0.0
            for r in range(3):
                dr = 0.5 * A[pc_, 1, r] - t * (end[pc_, r] - A[pc_, 0, r])
                dd += dr * dr
            dev[pc_] = 0.5 * np.sqrt(dd)
    return A, end, dev


@njit(cache=True)
def _distance_weight(As, At, u, v, s_lo, s_hi):
    """|B_s(u) - B_t(v)|^2 (as :func:`_closest_params`) and the point/line weight w(angle) of the tangents there."""
    dd = 0.0
    l1 = 0.0
    l2 = 0.0
    b = 0.0
    for r in range(3):
        d = (As[0, r] - At[0, r]) + u * (As[1, r] + u * As[2, r]) - v * (At[1, r] + v * At[2, r])
        ts = As[1, r] + 2.0 * u * As[2, r]
        tt = At[1, r] + 2.0 * v * At[2, r]
        dd += d * d
        l1 += ts * ts
        l2 += tt * tt
        b += ts * tt
    w, _ = _smooth_angle_weight(b * b / (l1 * l2), s_lo, s_hi)
    return dd, w


@njit(cache=True)
def _wire_wire_contacts(x, piece_nodes, piece_coef, piece_wire, piece_radius, cand, gp_u, s_lo, s_hi):
    """The geometry pass of :func:`eval_wire_wire_pieces`: its active contact points, in its record order.

    For each slave run of ``cand``: the point contacts (candidate order),
    then the line contacts by Gauss point and master wire. A candidate pair
    is skipped where its chords' distance less both deviation bounds
    (:func:`_candidate_powers`) is not below r_s + r_t; a master piece for
    a Gauss point, where the point's distance from its chord less its bound
    is not. Both tests only drop pieces that are farther than r_s + r_t
    apart, which never carry a contact (and, for line contact, never are
    the closest master piece of a wire within r_s + r_t).

    Returns (slave, master, Gauss index (-1: point contact), u, v, w(angle)) per point.
    """
    ng = gp_u.shape[0]
    nc = cand.shape[0]
    A, end, dev = _candidate_powers(x, piece_nodes, piece_coef, cand)
    cap = nc * (1 + ng)  # at most one point contact per pair, one line contact per Gauss point and pair
    e_s = np.empty(cap, dtype=np.int64)
    e_t = np.empty(cap, dtype=np.int64)
    e_g = np.empty(cap, dtype=np.int64)
    e_u = np.empty(cap)
    e_v = np.empty(cap)
    e_w = np.empty(cap)
    near = np.zeros(nc, dtype=np.bool_)
    xs = np.zeros(3)
    slack = 1.0 + CHORD_TEST_SLACK
    m = 0
    k0 = 0
    while k0 < nc:
        s = cand[k0, 0]
        k1 = _slave_run_end(cand, k0)
        As = A[s]
        rs = piece_radius[s]
        # ---- point contact: closest points interior to both pieces, closer than r_s + r_t, w > 0
        for k in range(k0, k1):
            t = cand[k, 1]
            off = rs + piece_radius[t]
            _, _, dch = segment_segment_closest(As[0], end[s], A[t, 0], end[t])
            lim = (off + dev[s] + dev[t]) * slack
            near[k] = dch < lim * lim
            if not near[k]:
                continue
            ok, u, v = _closest_params(As, A[t], end[s], end[t])
            if not ok or u < 0.0 or u >= 1.0 or v < 0.0 or v >= 1.0:
                continue
            dd, w = _distance_weight(As, A[t], u, v, s_lo, s_hi)
            dd = np.sqrt(dd)
            if dd >= off or dd <= 0.0 or w <= 0.0:
                continue
            e_s[m], e_t[m], e_g[m], e_u[m], e_v[m], e_w[m] = s, t, -1, u, v, w
            m += 1
        # ---- line contact: each Gauss point on the closest piece of each master wire, w < 1
        for gi in range(ng):
            gu = gp_u[gi]
            for r in range(3):
                xs[r] = As[0, r] + gu * (As[1, r] + gu * As[2, r])
            k = k0
            while k < k1:
                wire = piece_wire[cand[k, 1]]
                best = -1
                best_d = np.inf
                best_v = 0.0
                while k < k1 and piece_wire[cand[k, 1]] == wire:
                    t = cand[k, 1]
                    if near[k]:
                        _, _, dch = segment_segment_closest(xs, xs, A[t, 0], end[t])
                        lim = (rs + piece_radius[t] + dev[t]) * slack
                        if dch < lim * lim:
                            ok, v = _project_params(A[t], end[t], xs)
                            if ok and v >= 0.0 and v < 1.0:
                                dd = 0.0
                                for r in range(3):
                                    dr = (xs[r] - A[t, 0, r]) - v * (A[t, 1, r] + v * A[t, 2, r])
                                    dd += dr * dr
                                if dd < best_d:
                                    best_d, best, best_v = dd, t, v
                    k += 1
                if best < 0:
                    continue
                off = rs + piece_radius[best]
                if best_d >= off * off or best_d <= 0.0:
                    continue
                _, w = _distance_weight(As, A[best], gu, best_v, s_lo, s_hi)
                if w >= 1.0:
                    continue
                e_s[m], e_t[m], e_g[m], e_u[m], e_v[m], e_w[m] = s, best, gi, gu, best_v, w
                m += 1
        k0 = k1
    return e_s[:m], e_t[:m], e_g[:m], e_u[:m], e_v[:m], e_w[:m]


@njit(cache=True)
def eval_wire_wire_pieces(x, xn, piece_nodes, piece_coef, piece_wire, piece_radius, piece_len0, piece_prev,
                          piece_next, cand, gp_u, gp_w, eps_point, eps_line, kt, mu, stick_only, g0, s_lo, s_hi,
                          n_partner, n_slot, h_keys, h_tau, want_jac, node_w):
    """Wire-wire contact between C1 centreline pieces; ``cand`` sorted by slave, master wire.

    Point contact at the closest points of two pieces (interior to both),
    weighted by w(angle); line contact by Gauss points of the slave piece
    projected on the closest piece of each master wire, weighted by
    (1 - w) x Gauss weight x reference length. History keys:
    ((slave * n_partner + master wire) * n_slot + slot), slot 0 for point
    contact (falling back to the neighbouring slave pieces' entries, so a
    crossing keeps its history when it moves on to the next piece) and
    1 + Gauss index for line contact.

    ``node_w``: contact weight per node in [0, 1] (0 inside a zone where
    wire-wire contact is off, ramping up next to it). A contact point's
    force and tangent are scaled by the product of the two pieces' weights
    interpolated at its parameters (their derivatives through the contact
    parameters are part of the tangent), so that a crossing that slides out of an excluded zone
    takes up its force gradually instead of at once.

    One geometry pass (:func:`_wire_wire_contacts`) lists the active contact
    points and their parameters; the records are allocated for exactly
    those and filled in (forces and tangents) point by point. Records per
    slave run: its point contacts in candidate order, then its line
    contacts by Gauss point and master wire.
    """
    e_s, e_t, e_g, e_u, e_v, e_w = _wire_wire_contacts(x, piece_nodes, piece_coef, piece_wire, piece_radius, cand,
                                                       gp_u, s_lo, s_hi)
    Xl = np.zeros((6, 3))
    Xnl = np.zeros((6, 3))
    c = np.zeros(6)
    Cp = np.zeros((6, 2))
    Cpp = np.zeros((6, 2, 2))
    nodes6 = np.zeros(6, dtype=np.int64)
    no_p = np.zeros(18)
    dw = np.zeros(18)
    dzw = np.zeros(18)
    Pu = np.zeros(18)
    Pv = np.zeros(18)
    nodes, R, J, fi, ii, keys = _alloc(e_s.shape[0], 6, want_jac)
    for m in range(e_s.shape[0]):
        s = e_s[m]
        t = e_t[m]
        gi = e_g[m]
        ns_ = piece_nodes[s]
        cs_ = piece_coef[s]
        nt_ = piece_nodes[t]
        ct_ = piece_coef[t]
        off = piece_radius[s] + piece_radius[t]
        partner = piece_wire[t]
        w = e_w[m]
        cu, cu1, cu2, cv, cv1, cv2 = _pair_frame(x, ns_, cs_, e_u[m], nt_, ct_, e_v[m], Xl)
        if gi < 0:  # ---- point contact
            Bs = _tangent(Xl, cu)  # the slave point
            dist, dg, Hg, n, dn, cc, dc, du, ddu = _pair_geometry(xn, ns_, nt_, Xl, Xnl, nodes6, cu, cu1, cu2,
                                                                  cv, cv1, cv2, 2, c, Cp, Cpp, want_jac)
            if want_jac:
                Pu = _param_gradient(dc, cu1, 0)
                Pv = -_param_gradient(dc, cv1, 3)
                w, dw = _angle_weight_tangents(Xl[0:3], cu1, cu2, Pu, Xl[3:6], cv1, cv2, Pv, s_lo, s_hi, True)
            g = dist - off
            key = (s * n_partner + partner) * n_slot
            alt1 = (piece_prev[s] * n_partner + partner) * n_slot if piece_prev[s] >= 0 else -1
            alt2 = (piece_next[s] * n_partner + partner) * n_slot if piece_next[s] >= 0 else -1
            tau = _history(h_keys, h_tau, key, alt1, alt2)
            Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, cc, dc, du, ddu, eps_point,
                                                      kt * eps_point, mu, stick_only, 1.0, tau, want_jac, g0)
            zs, zs1 = _zone_weight(node_w, ns_, cu, cu1)
            zt, zt1 = _zone_weight(node_w, nt_, cv, cv1)
            zw = zs * zt
            if want_jac:
                # d(zw)/dq through the contact parameters: zs' zt du/dq + zs zt' dv/dq
                for b in range(18):
                    dzw[b] = zs1 * zt * Pu[b] + zs * zt1 * Pv[b]
                for a in range(18):
                    for b in range(18):
                        Jk[a, b] = zw * (w * Jk[a, b] + Rk[a] * dw[b]) + w * Rk[a] * dzw[b]
            Rk = (zw * w) * Rk
            _store(m, nodes, R, J, fi, ii, keys, nodes6, Rk, Jk, want_jac, g, tn, tt, w * zw, Bs, n,
                   _slip_increment(du, n), KIND_POINT, s, t, partner, 0, stick, key)
            fi[m, FI_ZONE] = zw
            continue
        # ---- line contact of Gauss point gi
        xs = _tangent(Xl, cu)  # the Gauss point (u = gp_u[gi])
        dist, dg, Hg, n, dn, cc, dc, du, ddu = _pair_geometry(xn, ns_, nt_, Xl, Xnl, nodes6, cu, cu1, cu2, cv, cv1,
                                                              cv2, 1, c, Cp, Cpp, want_jac)
        if want_jac:
            Pv = -_param_gradient(dc, cv1, 3)
        if want_jac and w > 0.0:
            w, dw = _angle_weight_tangents(Xl[0:3], cu1, cu2, no_p, Xl[3:6], cv1, cv2, Pv, s_lo, s_hi, True)
        g = dist - off
        key = (s * n_partner + partner) * n_slot + 1 + gi
        tau = _history(h_keys, h_tau, key, -1, -1)
        omega = gp_w[gi] * piece_len0[s]
        Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, cc, dc, du, ddu, eps_line, kt * eps_line, mu,
                                                  stick_only, omega, tau, want_jac, g0)
        if w > 0.0:
            if want_jac:
                for a in range(18):
                    for b in range(18):
                        Jk[a, b] = (1.0 - w) * Jk[a, b] - Rk[a] * dw[b]
            Rk = (1.0 - w) * Rk
        zs, _ = _zone_weight(node_w, ns_, cu, cu1)  # at a fixed Gauss point
        zt, zt1 = _zone_weight(node_w, nt_, cv, cv1)
        zw = zs * zt
        if zw < 1.0:
            if want_jac:
                for a in range(18):
                    for b in range(18):
                        Jk[a, b] = zw * Jk[a, b] + Rk[a] * zs * zt1 * Pv[b]
            Rk = zw * Rk
        _store(m, nodes, R, J, fi, ii, keys, nodes6, Rk, Jk, want_jac, g, tn, tt, omega * (1.0 - w) * zw, xs, n,
               _slip_increment(du, n), KIND_LINE, s, t, partner, 1 + gi, stick, key)
        fi[m, FI_ZONE] = zw
    return nodes, R, J, fi, ii, keys
