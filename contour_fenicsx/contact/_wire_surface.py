"""Wire-wall and wire-obstacle contact, and the distance queries of the deployment.

Gauss points of the wire segments against the wall's mid-surface triangles
(face, edge or vertex region; concave claims blended, :func:`eval_wire_wall`)
and against rigid analytic surfaces (:func:`eval_wire_obstacle`);
:func:`obstacle_distances` and :func:`points_to_triangles` answer which side
of an obstacle or the wall points are on.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from contour_fenicsx.contact._closest import _affine_geometry, _obstacle_field, point_triangle_closest
from contour_fenicsx.contact._laws import _penalty_friction, _slip_increment
from contour_fenicsx.contact._records import KIND_OBSTACLE, KIND_WALL, _alloc, _history, _slave_run_end, _store


@njit(cache=True)
def _wall_claim(x, xn, a0n, a1n, tri, xi, breg, bi, bj, bu, bv, want_jac):
    """Geometry of one wire Gauss point / triangle claim (K = 5: wire nodes, triangle)."""
    Xl = np.zeros((5, 3))
    Xnl = np.zeros((5, 3))
    nodes5 = np.empty(5, dtype=np.int64)
    nodes5[0] = a0n
    nodes5[1] = a1n
    for q in range(3):
        nodes5[2 + q] = tri[q]
    for q in range(5):
        Xl[q] = x[nodes5[q]]
        Xnl[q] = xn[nodes5[q]]
    c0 = np.zeros(5)
    C = np.zeros((5, 2))
    pp = np.zeros(2)
    c0[0] = 1.0 - xi
    c0[1] = xi
    if breg == 0:
        P = 2
        c0[2] = -1.0
        C[2, 0] = 1.0
        C[3, 0] = -1.0
        C[2, 1] = 1.0
        C[4, 1] = -1.0
        pp[0] = bu
        pp[1] = bv
    elif breg == 1:
        P = 1
        c0[2 + bi] = -1.0
        C[2 + bi, 0] = 1.0
        C[2 + bj, 0] = -1.0
        pp[0] = bu
    else:
        P = 0
        c0[2 + bi] = -1.0
    return nodes5, _affine_geometry(Xl, Xnl, c0, C, pp, P, want_jac)


@njit(cache=True)
def _wall_claim_law(x, xn, a0n, a1n, tri, xi, breg, bi, bj, bu, bv, off, tau, eps_n, eps_t, mu, stick_only, omega,
                    want_jac, g0):
    """The law at one wire Gauss point / triangle claim (:func:`_wall_claim`, then :func:`_penalty_friction`).

    ``off``: the contact distance r_wire + t_wall / 2. Returns (nodes (5), g,
    n, dc, R, J, t_n, t_t, stick, slip increment).
    """
    nodes5, geo = _wall_claim(x, xn, a0n, a1n, tri, xi, breg, bi, bj, bu, bv, want_jac)
    dist, dg, Hg, n, dn, c, dc, du, ddu = geo
    g = dist - off
    Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, eps_t, mu, stick_only, omega,
                                              tau, want_jac, g0)
    return nodes5, g, n, dc, Rk, Jk, tn, tt, stick, _slip_increment(du, n)


MAX_CLAIMS = 4  # face claims blended at one wall contact point


@njit(cache=True)
def _share_vertex(tri_nodes, t, u):
    for p in range(3):
        for q in range(3):
            if tri_nodes[t, p] == tri_nodes[u, q]:
                return True
    return False


@njit(cache=True)
def eval_wire_wall(x, xn, seg_nodes, seg_radius, seg_len0, tri_nodes, half_thickness, cand, gp_xi, gp_w,
                   eps_n, kt, mu, stick_only, partner, n_partner, n_slot, h_keys, h_tau, want_jac, g0):
    """Wire-wall contact of the slave Gauss points against the (flat) wall triangles.

    Gap g = |x - y| - r_wire - t_wall/2 with y the closest point of the
    mid-surface; the normal points from the wall to the wire (two-sided wall).
    A Gauss point whose foot lies inside one penetrated triangle (face
    region) contacts that triangle. Where the foot lies inside several (a
    concave edge or vertex: the wire lies in a groove or dimple, typically
    one it pressed into the wall), the claims (up to MAX_CLAIMS, nearest
    first, each sharing a vertex with all others) are blended with weights
    phi_i / sum phi, phi = (l0 l1 l2)^2 of their barycentric coordinates.
    phi vanishes where a claim ends, so the force stays C1 when a claim
    appears or disappears; the nearest triangle alone would flip between
    iterates. With no face claim the nearest point (an edge or vertex of a
    convex ridge) is used. Returns two record sets: single claims (K = 5)
    and blended claims (K = 2 + 3 MAX_CLAIMS; unused nodes -1).
    """
    ng = gp_xi.shape[0]
    nc = cand.shape[0]
    MC = MAX_CLAIMS
    KM = 2 + 3 * MC
    nodesM = np.zeros(KM, dtype=np.int64)
    m_total = 0
    m2_total = 0
    nodes, R, J, fi, ii, keys = _alloc(0, 5, want_jac)
    nodes2, R2, J2, fi2, ii2, keys2 = _alloc(0, KM, want_jac)
    nmax = 64
    fc_t = np.zeros(nmax, dtype=np.int64)
    fc_u = np.zeros(nmax)
    fc_v = np.zeros(nmax)
    fc_d = np.zeros(nmax)
    sel = np.zeros(MC, dtype=np.int64)
    for sweep in range(2):
        m = 0
        m2 = 0
        if sweep == 1:
            nodes, R, J, fi, ii, keys = _alloc(m_total, 5, want_jac)
            nodes2, R2, J2, fi2, ii2, keys2 = _alloc(m2_total, KM, want_jac)
        k0 = 0
        while k0 < nc:
            s = cand[k0, 0]
            k1 = _slave_run_end(cand, k0)
            a0 = x[seg_nodes[s, 0]]
            a1 = x[seg_nodes[s, 1]]
            off = seg_radius[s] + half_thickness
            for gi in range(ng):
                xi = gp_xi[gi]
                xs = a0 + xi * (a1 - a0)
                best = -1
                best_d = np.inf
                breg = 0
                bi = 0
                bj = 0
                bu = 0.0
                bv = 0.0
                nf = 0
                for k in range(k0, k1):
                    t = cand[k, 1]
                    reg, i, j, u, v, d2 = point_triangle_closest(xs, x[tri_nodes[t, 0]], x[tri_nodes[t, 1]],
                                                                 x[tri_nodes[t, 2]])
                    if d2 < best_d:
                        best, best_d, breg, bi, bj, bu, bv = t, d2, reg, i, j, u, v
                    if reg == 0 and d2 < off * off and nf < nmax:
                        fc_t[nf], fc_u[nf], fc_v[nf], fc_d[nf] = t, u, v, d2
                        nf += 1
                # the blend set: nearest face claim first, then the next nearest that share a vertex with all
                nsel = 0
                if nf > 0:
                    order = np.argsort(fc_d[:nf])
                    for oi in range(nf):
                        c_ = order[oi]
                        ok = True
                        for q in range(nsel):
                            if not _share_vertex(tri_nodes, fc_t[c_], fc_t[sel[q]]):
                                ok = False
                                break
                        if ok:
                            sel[nsel] = c_
                            nsel += 1
                            if nsel == MC:
                                break
                if nsel == 1:
                    c_ = sel[0]
                    best, best_d, breg, bu, bv = fc_t[c_], fc_d[c_], 0, fc_u[c_], fc_v[c_]
                key = (s * n_partner + partner) * n_slot + 1 + gi
                omega = gp_w[gi] * seg_len0[s]
                if nsel <= 1:
                    if best < 0 or best_d >= off * off or best_d <= 0.0:
                        continue
                    if sweep == 0:
                        m += 1
                        continue
                    tau = _history(h_keys, h_tau, key, -1, -1)
                    nodes5, g, n, _, Rk, Jk, tn, tt, stick, slipinc = _wall_claim_law(
                        x, xn, seg_nodes[s, 0], seg_nodes[s, 1], tri_nodes[best], xi, breg, bi, bj, bu, bv, off, tau,
                        eps_n, kt * eps_n, mu, stick_only, omega, want_jac, g0)
                    _store(m, nodes, R, J, fi, ii, keys, nodes5, Rk, Jk, want_jac, g, tn, tt, omega, xs, n,
                           slipinc, KIND_WALL, s, best, partner, 1 + gi, stick, key)
                    m += 1
                    continue
                # several face claims: blend
                if sweep == 0:
                    m2 += 1
                    continue
                tau = _history(h_keys, h_tau, key, -1, -1)
                nd = 3 * KM
                phis = np.zeros(MC)
                dphis = np.zeros((MC, nd))
                Rks = np.zeros((MC, nd))
                Jks = np.zeros((MC, 15, 15)) if want_jac else np.zeros((MC, 0, 0))
                gs = np.zeros(MC)
                tns = np.zeros(MC)
                tts = np.zeros((MC, 3))
                nrs = np.zeros((MC, 3))
                sls = np.zeros(MC)
                stk = 1
                for r in range(nsel):
                    c_ = sel[r]
                    _, g, n, dc, Rk, Jk, tn, tt, stick, slipinc = _wall_claim_law(
                        x, xn, seg_nodes[s, 0], seg_nodes[s, 1], tri_nodes[fc_t[c_]], xi, 0, 0, 0, fc_u[c_], fc_v[c_],
                        off, tau, eps_n, kt * eps_n, mu, stick_only, omega, want_jac, g0)
                    l0 = 1.0 - fc_u[c_] - fc_v[c_]
                    l1 = fc_u[c_]
                    l2 = fc_v[c_]
                    pi_ = l0 * l1 * l2
                    phis[r] = pi_ * pi_
                    # local dof a of claim r -> record dof: wire nodes 0..5, triangle r at 6 + 9 r
                    for a in range(15):
                        ra = a if a < 6 else 6 + 9 * r + (a - 6)
                        Rks[r, ra] = Rk[a]
                        if want_jac:
                            # du/dq = -dc[3], dv/dq = -dc[4] (triangle coefficients -(1-u-v), -u, -v)
                            dl1 = -dc[3, a]
                            dl2 = -dc[4, a]
                            dl0 = -dl1 - dl2
                            dphis[r, ra] = 2.0 * pi_ * (l1 * l2 * dl0 + l0 * l2 * dl1 + l0 * l1 * dl2)
                    if want_jac:
                        Jks[r] = Jk
                    gs[r], tns[r], tts[r], nrs[r] = g, tn, tt, n
                    sls[r] = slipinc
                    stk *= stick
                S = 0.0
                for r in range(nsel):
                    S += phis[r]
                W = np.zeros(MC)
                dS = np.zeros(nd)
                if S > 0.0:
                    for r in range(nsel):
                        W[r] = phis[r] / S
                        dS += dphis[r]
                else:
                    for r in range(nsel):
                        W[r] = 1.0 / nsel
                Rb = np.zeros(nd)
                Jb = np.zeros((nd, nd)) if want_jac else np.zeros((0, 0))
                for r in range(nsel):
                    Rb += W[r] * Rks[r]
                    if want_jac:
                        for a in range(15):
                            ra = a if a < 6 else 6 + 9 * r + (a - 6)
                            for b in range(15):
                                rb = b if b < 6 else 6 + 9 * r + (b - 6)
                                Jb[ra, rb] += W[r] * Jks[r, a, b]
                        if S > 0.0:
                            for a in range(nd):
                                if Rks[r, a] == 0.0:
                                    continue
                                for b in range(nd):
                                    Jb[a, b] += Rks[r, a] * (dphis[r, b] - W[r] * dS[b]) / S
                nodesM[:] = -1
                nodesM[0] = seg_nodes[s, 0]
                nodesM[1] = seg_nodes[s, 1]
                wmax = 0
                for r in range(nsel):
                    for q in range(3):
                        nodesM[2 + 3 * r + q] = tri_nodes[fc_t[sel[r]], q]
                    if W[r] > W[wmax]:
                        wmax = r
                nb = np.zeros(3)
                ttb = np.zeros(3)
                gb = tnb = slb = 0.0
                for r in range(nsel):
                    nb += W[r] * nrs[r]
                    ttb += W[r] * tts[r]
                    gb += W[r] * gs[r]
                    tnb += W[r] * tns[r]
                    slb += W[r] * sls[r]
                nb /= np.sqrt(nb @ nb)
                _store(m2, nodes2, R2, J2, fi2, ii2, keys2, nodesM, Rb, Jb, want_jac, gb, tnb, ttb, omega, xs, nb,
                       slb, KIND_WALL, s, fc_t[sel[wmax]], partner, 1 + gi, stk, key)
                m2 += 1
            k0 = k1
        if sweep == 0:
            m_total = m
            m2_total = m2
    return (nodes, R, J, fi, ii, keys), (nodes2, R2, J2, fi2, ii2, keys2)


@njit(cache=True)
def eval_wire_obstacle(x, xn, seg_nodes, seg_radius, seg_len0, segs, otype, prm, shift, gp_xi, gp_w,
                       eps_n, kt, mu, stick_only, partner, n_partner, n_slot, h_keys, h_tau, want_jac, g0):
    """Gauss points of the segments ``segs`` against one rigid analytic surface.

    ``shift`` is the obstacle's rigid translation since the committed state
    (its surface material points move with it, which enters the slip).
    """
    ng = gp_xi.shape[0]
    ns = segs.shape[0]
    nodes2 = np.zeros(2, dtype=np.int64)
    m_total = 0
    nodes, R, J, fi, ii, keys = _alloc(0, 2, want_jac)
    for sweep in range(2):
        m = 0
        if sweep == 1:
            nodes, R, J, fi, ii, keys = _alloc(m_total, 2, want_jac)
        for k in range(ns):
            s = segs[k]
            a0 = x[seg_nodes[s, 0]]
            a1 = x[seg_nodes[s, 1]]
            rs = seg_radius[s]
            for gi in range(ng):
                xi = gp_xi[gi]
                xs = a0 + xi * (a1 - a0)
                ok, phi, n, G = _obstacle_field(otype, prm, xs)
                if not ok:
                    continue
                g = phi - rs
                if g >= 0.0:
                    continue
                if sweep == 0:
                    m += 1
                    continue
                nodes2[0] = seg_nodes[s, 0]
                nodes2[1] = seg_nodes[s, 1]
                c = np.array((1.0 - xi, xi))
                dg = np.zeros(6)
                Hg = np.zeros((6, 6)) if want_jac else np.zeros((0, 0))
                dn = np.zeros((3, 6)) if want_jac else np.zeros((3, 0))
                dc = np.zeros((2, 6)) if want_jac else np.zeros((2, 0))
                ddu = np.zeros((3, 6)) if want_jac else np.zeros((3, 0))
                du = np.zeros(3)
                for q in range(2):
                    for a in range(3):
                        dg[3 * q + a] = c[q] * n[a]
                        du[a] += c[q] * (x[nodes2[q], a] - xn[nodes2[q], a])
                du -= shift
                if want_jac:
                    for q in range(2):
                        for a in range(3):
                            ddu[a, 3 * q + a] = c[q]
                            for b in range(3):
                                dn[a, 3 * q + b] = c[q] * G[a, b]
                                for r in range(2):
                                    Hg[3 * r + a, 3 * q + b] = c[r] * c[q] * G[a, b]
                key = (s * n_partner + partner) * n_slot + 1 + gi
                tau = _history(h_keys, h_tau, key, -1, -1)
                omega = gp_w[gi] * seg_len0[s]
                Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, kt * eps_n, mu,
                                                          stick_only, omega, tau, want_jac, g0)
                _store(m, nodes, R, J, fi, ii, keys, nodes2, Rk, Jk, want_jac, g, tn, tt, omega, xs, n,
                       _slip_increment(du, n),
                       KIND_OBSTACLE, s, -1, partner, 1 + gi, stick, key)
                m += 1
        if sweep == 0:
            m_total = m
    return nodes, R, J, fi, ii, keys


# --------------------------------------------------------------------------
# queries for the deployment (activation of contact, which side of the wall)
# --------------------------------------------------------------------------
@njit(cache=True)
def obstacle_distances(otype, prm, pts):
    """Signed distance (positive on the free side) and normal of points to an obstacle."""
    n = pts.shape[0]
    phi = np.full(n, np.inf)
    nrm = np.zeros((n, 3))
    for i in range(n):
        ok, p, nn, _ = _obstacle_field(otype, prm, pts[i])
        if ok:
            phi[i] = p
            nrm[i] = nn
    return phi, nrm


@njit(cache=True)
def points_to_triangles(pts, x, tri_nodes, pairs):
    """Closest triangle of each point among candidate (point, triangle) pairs.

    Returns (signed distance, closest point, triangle) with the sign of
    (p - y) . n, n the triangle normal by its vertex order (right hand);
    inf / -1 where a point has no candidate.
    """
    n = pts.shape[0]
    dist = np.full(n, np.inf)
    foot = np.zeros((n, 3))
    tri = np.full(n, -1, dtype=np.int64)
    for k in range(pairs.shape[0]):
        i = pairs[k, 0]
        t = pairs[k, 1]
        t0 = x[tri_nodes[t, 0]]
        t1 = x[tri_nodes[t, 1]]
        t2 = x[tri_nodes[t, 2]]
        reg, a, b, u, v, d2 = point_triangle_closest(pts[i], t0, t1, t2)
        if d2 < dist[i] * dist[i]:
            if reg == 0:
                y = t0 + u * (t1 - t0) + v * (t2 - t0)
            elif reg == 1:
                pa = x[tri_nodes[t, a]]
                y = pa + u * (x[tri_nodes[t, b]] - pa)
            else:
                y = x[tri_nodes[t, a]].copy()
            dist[i] = np.sqrt(d2)
            foot[i] = y
            tri[i] = t
    for i in range(n):
        t = tri[i]
        if t < 0:
            continue
        e1 = x[tri_nodes[t, 1]] - x[tri_nodes[t, 0]]
        e2 = x[tri_nodes[t, 2]] - x[tri_nodes[t, 0]]
        nt = np.cross(e1, e2)
        if (pts[i] - foot[i]) @ nt < 0.0:
            dist[i] = -dist[i]
    return dist, foot, tri
