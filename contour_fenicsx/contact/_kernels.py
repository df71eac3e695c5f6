"""Numba kernels of the contact engine (private; arrays in, arrays out).

Nothing here knows about dolfinx or PETSc objects. The wrappers in
:mod:`contour_fenicsx.contact.search` and :mod:`~contour_fenicsx.contact.engine`
call them with flat arrays indexed by *contact node* (every vertex of every
contact body, numbered globally and identically on all ranks) and by global
segment / triangle ids.

Conventions
-----------
* ``x`` (N, 3): current positions of the contact nodes; ``xn``: the committed
  positions (start of the step), used for slip increments.
* A *contact point pair* is written as a combination of up to K nodes,
  ``d = sum_k c_k(p) x_k`` with closest-point parameters ``p`` (0, 1 or 2
  of them) at which ``d . dd/dp = 0``; the distance is ``|d|``, the gap
  ``g = |d| - offset`` and the normal ``n = d / |d|`` points from the master
  towards the slave. Wire-wire point and line contact on the C1 (quadratic
  B-spline) centreline and wire point-to-triangle contact (face, edge,
  vertex region) are all of this form, which gives one exact linearization
  (:func:`_closest_geometry`).
* Rigid obstacles give ``g``, ``n`` and ``grad n`` of a point analytically
  (:func:`_obstacle_field`).
* The law (:func:`_penalty_friction`) turns the geometry into the residual
  ``R = dPi/dq`` (penalty eqs. 10-11) plus the friction force (eqs. 12-14:
  elastic stick predictor, radial return onto the Coulomb cone) and its
  consistent Jacobian.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# record layout (float info): see FINFO_* below
FI_GAP = 0
FI_TN = 1
FI_TT = 2  # 3 entries: tangential traction vector
FI_WEIGHT = 5
FI_POINT = 6  # 3 entries: slave contact point
FI_NORMAL = 9  # 3 entries
FI_SLIPINC = 12  # |tangential relative displacement increment|
FI_ZONE = 13  # weight of the wire-wire contact next to an excluded zone (1 elsewhere, see eval_wire_wire_pieces)
N_FINFO = 14
# integer info
II_KIND = 0
II_SLAVE = 1
II_MASTER = 2
II_PARTNER = 3
II_SLOT = 4
II_STICK = 5
N_IINFO = 6

KIND_POINT = 0  # wire-wire point contact (closest points of two centreline pieces)
KIND_LINE = 1  # wire-wire line contact (Gauss point to centreline piece)
KIND_WALL = 2  # wire Gauss point to wall triangle
KIND_OBSTACLE = 3  # wire Gauss point to rigid analytic surface

OBST_PLANE = 0
OBST_CYLINDER_OUTSIDE = 1
OBST_CATHETER = 2


# --------------------------------------------------------------------------
# small geometry primitives
# --------------------------------------------------------------------------
@njit(cache=True)
def _clamp01(v):
    if v < 0.0:
        return 0.0
    if v > 1.0:
        return 1.0
    return v


@njit(cache=True)
def segment_segment_closest(a0, a1, b0, b1):
    """Closest points of segments [a0,a1], [b0,b1]: (s, t, distance^2).

    ``s``, ``t`` in [0, 1]; robust for parallel and degenerate segments
    (minimises |a(s) - b(t)|^2 over the unit square: interior stationary point
    if it exists, otherwise the best of the four edges). Scalar arithmetic
    only (no temporaries).
    """
    e1x, e1y, e1z = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
    e2x, e2y, e2z = b1[0] - b0[0], b1[1] - b0[1], b1[2] - b0[2]
    rx, ry, rz = a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2]
    a = e1x * e1x + e1y * e1y + e1z * e1z
    e = e2x * e2x + e2y * e2y + e2z * e2z
    f = e2x * rx + e2y * ry + e2z * rz
    tiny = 1e-300
    if a <= tiny and e <= tiny:
        return 0.0, 0.0, rx * rx + ry * ry + rz * rz
    if a <= tiny:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = e1x * rx + e1y * ry + e1z * rz
        if e <= tiny:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = e1x * e2x + e1y * e2y + e1z * e2z
            den = a * e - b * b
            if den > 1e-14 * a * e:
                s = _clamp01((b * f - c * e) / den)
            else:  # parallel: any s; take 0 and let the t-clamp fix it up
                s = 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + s * e1x - t * e2x
    dy = ry + s * e1y - t * e2y
    dz = rz + s * e1z - t * e2z
    return s, t, dx * dx + dy * dy + dz * dz


@njit(cache=True)
def point_triangle_closest(x, t0, t1, t2):
    """Closest point of triangle (t0, t1, t2) to ``x``.

    Returns (region, i, j, u, v, dist2): region 0 = face with barycentric
    (1-u-v, u, v); 1 = edge from local vertex i to j at parameter u;
    2 = vertex i. Scalar arithmetic only.
    """
    e1x, e1y, e1z = t1[0] - t0[0], t1[1] - t0[1], t1[2] - t0[2]
    e2x, e2y, e2z = t2[0] - t0[0], t2[1] - t0[1], t2[2] - t0[2]
    wx, wy, wz = x[0] - t0[0], x[1] - t0[1], x[2] - t0[2]
    a11 = e1x * e1x + e1y * e1y + e1z * e1z
    a12 = e1x * e2x + e1y * e2y + e1z * e2z
    a22 = e2x * e2x + e2y * e2y + e2z * e2z
    b1 = e1x * wx + e1y * wy + e1z * wz
    b2 = e2x * wx + e2y * wy + e2z * wz
    # Gram determinant |e1 x e2|^2, from the cross product: a11 a22 - a12^2
    # cancels for slivers and can leave a positive residue of rounding on a
    # collinear triangle, whose face solve would then be garbage. A triangle
    # whose angle at t0 has sin^2 below 1e-12 is measured by its edges.
    cx = e1y * e2z - e1z * e2y
    cy = e1z * e2x - e1x * e2z
    cz = e1x * e2y - e1y * e2x
    det = cx * cx + cy * cy + cz * cz
    if det > 1e-12 * a11 * a22:
        u = (a22 * b1 - a12 * b2) / det
        v = (a11 * b2 - a12 * b1) / det
        if u >= 0.0 and v >= 0.0 and u + v <= 1.0:
            dx = wx - u * e1x - v * e2x
            dy = wy - u * e1y - v * e2y
            dz = wz - u * e1z - v * e2z
            return 0, 0, 0, u, v, dx * dx + dy * dy + dz * dz
    # best of the three edges (clamped point-segment)
    best = np.inf
    bi = 0
    bj = 1
    bt = 0.0
    for k in range(3):
        if k == 0:
            p, q, i, j = t0, t1, 0, 1
        elif k == 1:
            p, q, i, j = t1, t2, 1, 2
        else:
            p, q, i, j = t2, t0, 2, 0
        ex, ey, ez = q[0] - p[0], q[1] - p[1], q[2] - p[2]
        px, py, pz = x[0] - p[0], x[1] - p[1], x[2] - p[2]
        ll = ex * ex + ey * ey + ez * ez
        t = _clamp01((px * ex + py * ey + pz * ez) / ll) if ll > 0 else 0.0
        dx, dy, dz = px - t * ex, py - t * ey, pz - t * ez
        dd = dx * dx + dy * dy + dz * dz
        if dd < best:
            best, bi, bj, bt = dd, i, j, t
    if bt <= 0.0:
        return 2, bi, bi, 0.0, 0.0, best
    if bt >= 1.0:
        return 2, bj, bj, 0.0, 0.0, best
    return 1, bi, bj, bt, 0.0, best


# --------------------------------------------------------------------------
# broad phase: uniform grid stored in a spatial hash
# --------------------------------------------------------------------------
@njit(cache=True)
def _hash3(ix, iy, iz, mask):
    h = (ix * np.int64(73856093)) ^ (iy * np.int64(19349663)) ^ (iz * np.int64(83492791))
    return h & mask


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
        lo0 = int(np.floor((t_lo[i, 0] - origin[0]) * inv))
        lo1 = int(np.floor((t_lo[i, 1] - origin[1]) * inv))
        lo2 = int(np.floor((t_lo[i, 2] - origin[2]) * inv))
        hi0 = int(np.floor((t_hi[i, 0] - origin[0]) * inv))
        hi1 = int(np.floor((t_hi[i, 1] - origin[1]) * inv))
        hi2 = int(np.floor((t_hi[i, 2] - origin[2]) * inv))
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
        lo0 = int(np.floor((t_lo[i, 0] - origin[0]) * inv))
        lo1 = int(np.floor((t_lo[i, 1] - origin[1]) * inv))
        lo2 = int(np.floor((t_lo[i, 2] - origin[2]) * inv))
        hi0 = int(np.floor((t_hi[i, 0] - origin[0]) * inv))
        hi1 = int(np.floor((t_hi[i, 1] - origin[1]) * inv))
        hi2 = int(np.floor((t_hi[i, 2] - origin[2]) * inv))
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
        lo0 = int(np.floor((q_lo[a, 0] - origin[0]) * inv))
        lo1 = int(np.floor((q_lo[a, 1] - origin[1]) * inv))
        lo2 = int(np.floor((q_lo[a, 2] - origin[2]) * inv))
        hi0 = int(np.floor((q_hi[a, 0] - origin[0]) * inv))
        hi1 = int(np.floor((q_hi[a, 1] - origin[1]) * inv))
        hi2 = int(np.floor((q_hi[a, 2] - origin[2]) * inv))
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
def triangle_boxes(x, tri_nodes, pad):
    """Axis-aligned boxes of triangles grown by ``pad`` (scalar)."""
    m = tri_nodes.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for i in range(m):
        for k in range(3):
            v0 = x[tri_nodes[i, 0], k]
            v1 = x[tri_nodes[i, 1], k]
            v2 = x[tri_nodes[i, 2], k]
            lo[i, k] = min(v0, min(v1, v2)) - pad
            hi[i, k] = max(v0, max(v1, v2)) + pad
    return lo, hi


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
def _segment_triangle_dist2(a0, a1, t0, t1, t2):
    """Exact squared distance between a segment and a triangle."""
    e1x, e1y, e1z = t1[0] - t0[0], t1[1] - t0[1], t1[2] - t0[2]
    e2x, e2y, e2z = t2[0] - t0[0], t2[1] - t0[1], t2[2] - t0[2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    da = (a0[0] - t0[0]) * nx + (a0[1] - t0[1]) * ny + (a0[2] - t0[2]) * nz
    db = (a1[0] - t0[0]) * nx + (a1[1] - t0[1]) * ny + (a1[2] - t0[2]) * nz
    if da * db <= 0.0 and da != db:
        # the segment crosses the plane: distance 0 if the crossing point is inside
        s = da / (da - db)
        p = np.empty(3)
        for k in range(3):
            p[k] = a0[k] + s * (a1[k] - a0[k])
        reg, _, _, _, _, d2 = point_triangle_closest(p, t0, t1, t2)
        if reg == 0:
            return 0.0
    _, _, _, _, _, best = point_triangle_closest(a0, t0, t1, t2)
    _, _, _, _, _, d2 = point_triangle_closest(a1, t0, t1, t2)
    best = min(best, d2)
    _, _, d2 = segment_segment_closest(a0, a1, t0, t1)
    best = min(best, d2)
    _, _, d2 = segment_segment_closest(a0, a1, t1, t2)
    best = min(best, d2)
    _, _, d2 = segment_segment_closest(a0, a1, t2, t0)
    best = min(best, d2)
    return best


@njit(cache=True)
def segment_triangle_distances(a, b, tris):
    """Exact distance from segment ``a[k] -> b[k]`` to triangle ``tris[k]`` ((m, 3), (m, 3), (m, 3, 3))."""
    out = np.empty(a.shape[0])
    for k in range(a.shape[0]):
        out[k] = np.sqrt(_segment_triangle_dist2(a[k], b[k], tris[k, 0], tris[k, 1], tris[k, 2]))
    return out


@njit(cache=True)
def segment_segment_distances(p1, q1, p2, q2):
    """Distance between segments ``p1[k] -> q1[k]`` and ``p2[k] -> q2[k]`` (each (m, 3))."""
    out = np.empty(p1.shape[0])
    for k in range(p1.shape[0]):
        _, _, d2 = segment_segment_closest(p1[k], q1[k], p2[k], q2[k])
        out[k] = np.sqrt(d2)
    return out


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
# exact linearization of an affine closest-point distance
# --------------------------------------------------------------------------
@njit(cache=True)
def _closest_geometry(X, Xn, c, Cp, Cpp, P, want_jac):
    """Gap geometry of ``d = sum_k c_k(p) X_k`` at a closest point ``p``.

    ``c``, ``Cp = dc/dp`` (K, 2) and ``Cpp = d2c/dp2`` (K, 2, 2) are the
    coefficients and their parameter derivatives at ``p`` (0, 1 or 2
    parameters, ``P``), where ``d . dd/dp = 0``. Returns (dist, dg, Hg, n,
    dn, c, dc, du, ddu) with, for the 3K nodal coordinates q: dg = d|d|/dq,
    Hg = d2|d|/dq2 (including dp/dq from the stationarity condition), the unit
    normal n and dn = dn/dq, dc = dc/dq, the relative displacement increment
    of the two contact points du = sum_k c_k (X_k - Xn_k) and ddu = d(du)/dq.
    """
    K = X.shape[0]
    nd = 3 * K
    d = np.zeros(3)
    du = np.zeros(3)
    for k in range(K):
        for a in range(3):
            d[a] += c[k] * X[k, a]
            du[a] += c[k] * (X[k, a] - Xn[k, a])
    dist = np.sqrt(d @ d)
    n = d / dist
    dg = np.zeros(nd)
    for k in range(K):
        for a in range(3):
            dg[3 * k + a] = c[k] * n[a]
    Hg = np.zeros((nd, nd)) if want_jac else np.zeros((0, 0))
    dn = np.zeros((3, nd)) if want_jac else np.zeros((3, 0))
    dc = np.zeros((K, nd)) if want_jac else np.zeros((K, 0))
    ddu = np.zeros((3, nd)) if want_jac else np.zeros((3, 0))
    if not want_jac:
        return dist, dg, Hg, n, dn, c, dc, du, ddu
    dp = np.zeros((3, 2))
    dpu = np.zeros((3, 2))
    A = np.zeros((2, 2))
    for j in range(P):
        for k in range(K):
            for a in range(3):
                dp[a, j] += Cp[k, j] * X[k, a]
                dpu[a, j] += Cp[k, j] * (X[k, a] - Xn[k, a])
    # dp/dq = -A^{-1} M with A = dp^T dp + d . d_pp and M[j, (l, b)] = c_l dp[b, j] + Cp[l, j] d[b]
    Pq = np.zeros((2, nd))
    if P > 0:
        for i in range(P):
            for j in range(P):
                sij = 0.0
                for a in range(3):
                    sij += dp[a, i] * dp[a, j]
                    for k in range(K):
                        sij += d[a] * Cpp[k, i, j] * X[k, a]
                A[i, j] = sij
        Ai = np.zeros((2, 2))
        if P == 1:
            Ai[0, 0] = 1.0 / A[0, 0]
        else:
            det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
            Ai[0, 0] = A[1, 1] / det
            Ai[1, 1] = A[0, 0] / det
            Ai[0, 1] = -A[0, 1] / det
            Ai[1, 0] = -A[1, 0] / det
        for l in range(K):
            for b in range(3):
                col = 3 * l + b
                for j in range(P):
                    mj = c[l] * dp[b, j] + Cp[l, j] * d[b]
                    for i in range(P):
                        Pq[i, col] -= Ai[i, j] * mj
    proj = np.eye(3)
    for a in range(3):
        for b in range(3):
            proj[a, b] -= n[a] * n[b]
    inv = 1.0 / dist
    dpPq = np.zeros(3)
    dpuPq = np.zeros(3)
    for l in range(K):
        for b in range(3):
            col = 3 * l + b
            for k in range(K):
                sc = 0.0
                for j in range(P):
                    sc += Cp[k, j] * Pq[j, col]
                dc[k, col] = sc
            for a in range(3):
                dpPq[a] = 0.0
                dpuPq[a] = 0.0
                for j in range(P):
                    dpPq[a] += dp[a, j] * Pq[j, col]
                    dpuPq[a] += dpu[a, j] * Pq[j, col]
                dn[a, col] = (c[l] * proj[a, b] + dpPq[a]) * inv
                ddu[a, col] = dpuPq[a] + (c[l] if a == b else 0.0)
            for k in range(K):
                for a in range(3):
                    Hg[3 * k + a, col] = (n[a] * dc[k, col] + c[k] * c[l] * proj[a, b] * inv
                                          + c[k] * dpPq[a] * inv)
    return dist, dg, Hg, n, dn, c, dc, du, ddu


@njit(cache=True)
def _affine_geometry(X, Xn, c0, C, p, P, want_jac):
    """:func:`_closest_geometry` for coefficients affine in p: c = c0 + C p."""
    K = X.shape[0]
    c = c0.copy()
    for k in range(K):
        for j in range(P):
            c[k] += C[k, j] * p[j]
    return _closest_geometry(X, Xn, c, C, np.zeros((K, 2, 2)), P, want_jac)


@njit(cache=True)
def _obstacle_field(otype, prm, x):
    """Signed distance ``phi`` (positive outside the solid), normal and grad n.

    Returns (ok, phi, n, G) with G = dn/dx; ok False where the normal is
    undefined (a point on a cylinder axis).
    """
    n = np.zeros(3)
    G = np.zeros((3, 3))
    if otype == OBST_PLANE:
        for a in range(3):
            n[a] = prm[3 + a]
        phi = (x - prm[0:3]) @ n
        return True, phi, n, G
    c = prm[0:3]
    e = prm[3:6]
    w = x - c
    z = w @ e
    rv = w - z * e
    rho = np.sqrt(rv @ rv)
    on_axis = rho < 1e-14
    if on_axis:  # any radial direction; the distance is still defined, the curvature is not
        rv = np.zeros(3)
        k = 0 if abs(e[0]) <= min(abs(e[1]), abs(e[2])) else (1 if abs(e[1]) <= abs(e[2]) else 2)
        rv[k] = 1.0
        rv -= (rv @ e) * e
        rho = 1.0
        rh = rv / np.sqrt(rv @ rv)
        rho = 0.0
    else:
        rh = rv / rho
    if otype == OBST_CYLINDER_OUTSIDE:
        R = prm[6]
        phi = rho - R
        n[:] = rh
        if not on_axis:
            for a in range(3):
                for b in range(3):
                    G[a, b] = ((1.0 if a == b else 0.0) - e[a] * e[b] - rh[a] * rh[b]) / rho
        return True, phi, n, G
    # catheter: a tube of inner radius R, wall thickness 2 r_lip, swept along
    # e up to the tip z_tip, whose end is rounded (half torus). Its wall is
    # the set of points within r_lip of the generator segment rho = R + r_lip,
    # z <= z_tip in every meridian plane.
    R = prm[6]
    z_tip = prm[7]
    r_lip = prm[8]
    Rc = R + r_lip
    dz = z - z_tip if z > z_tip else 0.0
    m = (rho - Rc) * rh + dz * e
    lm = np.sqrt(m @ m)
    if lm < 1e-14:  # on the tube wall's centre line: deepest inside the wall, any normal
        n[:] = rh
        return True, -r_lip, n, G
    phi = lm - r_lip
    n[:] = m / lm
    if on_axis:
        return True, phi, n, G
    # dm/dx = I - Rc (I - ee - rh rh)/rho  - [z <= z_tip] ee
    Dm = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            pc = (1.0 if a == b else 0.0) - e[a] * e[b] - rh[a] * rh[b]
            Dm[a, b] = (1.0 if a == b else 0.0) - Rc * pc / rho
            if z <= z_tip:
                Dm[a, b] -= e[a] * e[b]
    for a in range(3):
        for b in range(3):
            s = 0.0
            for k in range(3):
                s += ((1.0 if a == k else 0.0) - n[a] * n[k]) * Dm[k, b]
            G[a, b] = s / lm
    return True, phi, n, G


# --------------------------------------------------------------------------
# the law: normal penalty + regularized Coulomb friction
# --------------------------------------------------------------------------
@njit(cache=True)
def _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, eps_t, mu, stick_only, omega,
                      tau_old, want_jac, g0):
    """Residual and Jacobian of one active contact point (g < 0).

    t_n = eps_n <-g> (eq. 10), R = -omega t_n dg (variation of eq. 11); with
    ``g0 > 0`` the onset is smoothed (C1): t_n = eps_n g^2 / (2 g0) for
    -g0 < g < 0 and eps_n (-g - g0/2) below, so Newton does not see a kink
    where a point enters contact.
    Friction: trial traction t* = P(n) (tau_old - eps_t du) (eq. 12 in
    incremental form, tau_old the committed traction), kept if
    |t*| <= mu t_n (eq. 13, stick) else returned to mu t_n t*/|t*| (eq. 14,
    slip); the force -omega t_t acts on the slave point and the opposite on
    the master point (coefficients c).
    Returns (R, J, t_n, t_t, stick).
    """
    K = c.shape[0]
    nd = 3 * K
    if g0 > 0.0 and g > -g0:  # C1 onset: t_n = eps_n g^2 / (2 g0) in the band -g0 < g < 0
        tn = eps_n * g * g / (2.0 * g0)
        dtn = eps_n * g / g0
    elif g0 > 0.0:
        tn = -eps_n * (g + 0.5 * g0)
        dtn = -eps_n
    else:
        tn = -eps_n * g
        dtn = -eps_n
    R = -omega * tn * dg
    J = np.zeros((nd, nd)) if want_jac else np.zeros((0, 0))
    if want_jac:
        geo = 0.0 if want_jac == 2 else 1.0  # 2: Gauss-Newton normal tangent (no gap curvature term)
        for a in range(nd):
            for b in range(nd):
                J[a, b] = omega * (-dtn * dg[a] * dg[b] - geo * tn * Hg[a, b])
    tt = np.zeros(3)
    stick = 0  # frictionless points slide freely
    if not (mu > 0.0 or stick_only):
        return R, J, tn, tt, stick
    stick = 1
    v = tau_old - eps_t * du
    nv = n @ v
    ts = v - nv * n
    nts = np.sqrt(ts @ ts)
    bound = mu * tn
    slip = (not stick_only) and nts > bound
    if slip:
        that = ts / nts
        tt = bound * that
        stick = 0
    else:
        tt = ts.copy()
    for k in range(K):
        for a in range(3):
            R[3 * k + a] -= omega * c[k] * tt[a]
    if not want_jac:
        return R, J, tn, tt, stick
    dts = np.zeros((3, nd))
    for b in range(nd):
        vdn = 0.0
        ndv = 0.0
        for a in range(3):
            vdn += v[a] * dn[a, b]
            ndv += -eps_t * n[a] * ddu[a, b]
        for a in range(3):
            dts[a, b] = -eps_t * ddu[a, b] - dn[a, b] * nv - n[a] * (vdn + ndv)
    if slip:
        dtt = np.zeros((3, nd))
        sc = bound / nts
        for b in range(nd):
            tdts = 0.0
            for a in range(3):
                tdts += that[a] * dts[a, b]
            for a in range(3):
                dtt[a, b] = mu * dtn * dg[b] * that[a] + sc * (dts[a, b] - that[a] * tdts)
    else:
        dtt = dts
    for k in range(K):
        for a in range(3):
            row = 3 * k + a
            for b in range(nd):
                J[row, b] -= omega * (dc[k, b] * tt[a] + c[k] * dtt[a, b])
    return R, J, tn, tt, stick


# --------------------------------------------------------------------------
# history lookup
# --------------------------------------------------------------------------
@njit(cache=True)
def _lookup(keys, key):
    if keys.shape[0] == 0:
        return -1
    i = np.searchsorted(keys, key)
    if i < keys.shape[0] and keys[i] == key:
        return i
    return -1


@njit(cache=True)
def _history(keys, tau, key, alt1, alt2):
    """Committed traction for ``key`` (or, failing that, alt1 / alt2)."""
    i = _lookup(keys, key)
    if i < 0 and alt1 >= 0:
        i = _lookup(keys, alt1)
    if i < 0 and alt2 >= 0:
        i = _lookup(keys, alt2)
    out = np.zeros(3)
    if i >= 0:
        out[:] = tau[i]
    return out


# --------------------------------------------------------------------------
# evaluation loops (one per pair type); two passes: count, then fill
# --------------------------------------------------------------------------
@njit(cache=True)
def _alloc(n, K, want_jac):
    nodes = np.full((n, K), -1, dtype=np.int64)
    R = np.zeros((n, 3 * K))
    J = np.zeros((n if want_jac else 0, 3 * K, 3 * K))
    fi = np.zeros((n, N_FINFO))
    ii = np.zeros((n, N_IINFO), dtype=np.int64)
    keys = np.zeros(n, dtype=np.int64)
    return nodes, R, J, fi, ii, keys


@njit(cache=True)
def _store(m, nodes, R, J, fi, ii, keys, nodes_k, Rk, Jk, want_jac, g, tn, tt, omega, point, nrm, slipinc,
           kind, slave, master, partner, slot, stick, key):
    K = nodes.shape[1]
    for k in range(K):
        nodes[m, k] = nodes_k[k]
    R[m, :] = Rk
    if want_jac:
        J[m, :, :] = Jk
    fi[m, FI_GAP] = g
    fi[m, FI_TN] = tn
    fi[m, FI_TT:FI_TT + 3] = tt
    fi[m, FI_WEIGHT] = omega
    fi[m, FI_POINT:FI_POINT + 3] = point
    fi[m, FI_NORMAL:FI_NORMAL + 3] = nrm
    fi[m, FI_SLIPINC] = slipinc
    fi[m, FI_ZONE] = 1.0
    ii[m, II_KIND] = kind
    ii[m, II_SLAVE] = slave
    ii[m, II_MASTER] = master
    ii[m, II_PARTNER] = partner
    ii[m, II_SLOT] = slot
    ii[m, II_STICK] = stick
    keys[m] = key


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
            k1 = k0
            while k1 < nc and cand[k1, 0] == s:
                k1 += 1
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
                    nodes5, geo = _wall_claim(x, xn, seg_nodes[s, 0], seg_nodes[s, 1], tri_nodes[best], xi, breg,
                                              bi, bj, bu, bv, want_jac)
                    dist, dg, Hg, n, dn, c, dc, du, ddu = geo
                    g = dist - off
                    tau = _history(h_keys, h_tau, key, -1, -1)
                    Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, kt * eps_n,
                                                              mu, stick_only, omega, tau, want_jac, g0)
                    slipinc = np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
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
                    nodes5, geo = _wall_claim(x, xn, seg_nodes[s, 0], seg_nodes[s, 1], tri_nodes[fc_t[c_]], xi, 0,
                                              0, 0, fc_u[c_], fc_v[c_], want_jac)
                    dist, dg, Hg, n, dn, c, dc, du, ddu = geo
                    g = dist - off
                    Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, kt * eps_n,
                                                              mu, stick_only, omega, tau, want_jac, g0)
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
                    sls[r] = np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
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
                slipinc = np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
                _store(m, nodes, R, J, fi, ii, keys, nodes2, Rk, Jk, want_jac, g, tn, tt, omega, xs, n, slipinc,
                       KIND_OBSTACLE, s, -1, partner, 1 + gi, stick, key)
                m += 1
        if sweep == 0:
            m_total = m
    return nodes, R, J, fi, ii, keys


# --------------------------------------------------------------------------
# assembly helpers
# --------------------------------------------------------------------------
@njit(cache=True)
def expand_dofs(nodes, node_dofs):
    """(n, K) contact nodes -> (n, 3K) global dof indices (-1 where skipped)."""
    n, K = nodes.shape
    out = np.full((n, 3 * K), -1, dtype=np.int64)
    for i in range(n):
        for k in range(K):
            v = nodes[i, k]
            if v < 0:
                continue
            for a in range(3):
                out[i, 3 * k + a] = node_dofs[v, a]
    return out


@njit(cache=True)
def _sorted_unique(a):
    """Sorted unique values (sort + one pass; faster than np.unique here)."""
    if a.shape[0] == 0:
        return a
    b = np.sort(a)
    m = 1
    for i in range(1, b.shape[0]):
        if b[i] != b[m - 1]:
            b[m] = b[i]
            m += 1
    return b[:m].copy()


@njit(cache=True)
def node_pairs(cand, nodes_a, nodes_b, n_nodes):
    """Unique keys min*N + max of the node pairs a candidate list may couple.

    A record couples all nodes of its slave and master entities, so every
    pair among them is listed (also inside a centreline piece, whose end
    nodes share no cell).
    """
    n = cand.shape[0]
    ka = nodes_a.shape[1]
    kb = nodes_b.shape[1]
    kk = ka + kb
    out = np.empty(n * kk * (kk - 1) // 2, dtype=np.int64)
    buf = np.empty(kk, dtype=np.int64)
    m = 0
    for i in range(n):
        for p in range(ka):
            buf[p] = nodes_a[cand[i, 0], p]
        for q in range(kb):
            buf[ka + q] = nodes_b[cand[i, 1], q]
        for p in range(kk):
            for q in range(p + 1, kk):
                u = buf[p]
                v = buf[q]
                if u != v:
                    out[m] = min(u, v) * n_nodes + max(u, v)
                    m += 1
    return _sorted_unique(out[:m])


@njit(cache=True)
def wall_node_pairs(cand, seg_nodes, tri_nodes, n_nodes):
    """Node pairs segment x triangle of wire-wall candidates (blended claims add theirs lazily)."""
    n = cand.shape[0]
    out = np.empty(n * 6, dtype=np.int64)
    m = 0
    for i in range(n):
        s = cand[i, 0]
        t = cand[i, 1]
        for p in range(2):
            u = seg_nodes[s, p]
            for q in range(3):
                v = tri_nodes[t, q]
                if u != v:
                    out[m] = min(u, v) * n_nodes + max(u, v)
                    m += 1
    return _sorted_unique(out[:m])


@njit(cache=True)
def record_node_pairs(nodes):
    """Node pairs coupled by records (n, K) (negative nodes ignored)."""
    n, K = nodes.shape
    out = np.empty(n * K * (K - 1) // 2, dtype=np.int64)
    big = 0
    for i in range(n):
        for k in range(K):
            big = max(big, nodes[i, k] + 1)
    m = 0
    for i in range(n):
        for p in range(K):
            u = nodes[i, p]
            if u < 0:
                continue
            for q in range(p + 1, K):
                v = nodes[i, q]
                if v < 0 or u == v:
                    continue
                out[m] = min(u, v) * big + max(u, v)
                m += 1
    return _sorted_unique(out[:m]), big


@njit(cache=True)
def pattern_entries(keys, n_nodes, node_dofs):
    """Global (row, col) dof pairs of node-pair keys, both directions."""
    n = keys.shape[0]
    rows = np.empty(n * 18, dtype=np.int64)
    cols = np.empty(n * 18, dtype=np.int64)
    m = 0
    for i in range(n):
        u = keys[i] // n_nodes
        v = keys[i] % n_nodes
        for a in range(3):
            ru = node_dofs[u, a]
            rv = node_dofs[v, a]
            for b in range(3):
                cu = node_dofs[u, b]
                cv = node_dofs[v, b]
                if ru >= 0 and cv >= 0:
                    rows[m] = ru
                    cols[m] = cv
                    m += 1
                if rv >= 0 and cu >= 0:
                    rows[m] = rv
                    cols[m] = cu
                    m += 1
    return rows[:m], cols[:m]


@njit(cache=True)
def nodal_sum(nodes, R, n_nodes):
    """Sum record vectors (n, 3K) into nodal vectors (n_nodes, 3)."""
    out = np.zeros((n_nodes, 3))
    n, K = nodes.shape
    for i in range(n):
        for k in range(K):
            v = nodes[i, k]
            if v < 0:
                continue
            for a in range(3):
                out[v, a] += R[i, 3 * k + a]
    return out


# --------------------------------------------------------------------------
# topology of wires: order along each wire, neighbours, closed loops
# --------------------------------------------------------------------------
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


# --------------------------------------------------------------------------
# wire-wire contact on a C1 centreline: quadratic B-spline pieces
# --------------------------------------------------------------------------
# A wire with nodes v_0 .. v_n is, for contact, the C1 quadratic B-spline whose
# control polygon is the polyline: the piece centred at an interior node v_i
# runs from the midpoint of (v_{i-1}, v_i) to that of (v_i, v_{i+1}); the end
# pieces are the straight half segments at the wire ends. A piece is
# B(u) = sum_k (a_k + b_k u + e_k u^2) x_k over its three nodes (coefficients
# ``coef[k] = (a_k, b_k, e_k)``). Closest points then move continuously from
# piece to piece, which a polyline's kinks do not allow.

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
def piece_boxes(x, piece_nodes, pad):
    """Boxes of pieces (their nodes' boxes contain the curve) grown by ``pad``."""
    m = piece_nodes.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    for i in range(m):
        for k in range(3):
            a = x[piece_nodes[i, 0], k]
            b = x[piece_nodes[i, 1], k]
            c = x[piece_nodes[i, 2], k]
            lo[i, k] = min(a, min(b, c)) - pad[i]
            hi[i, k] = max(a, max(b, c)) + pad[i]
    return lo, hi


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


@njit(cache=True)
def _pieces_closest(x, ns, cs, nt, ct):
    """Closest points (u, v) of two pieces: a stationary point of |B_s(u) - B_t(v)|^2 from the chords'.

    Newton steps where the Hessian of the squared distance is positive
    definite, Gauss-Newton steps (its tangent part ``[[Bs'.Bs', -Bs'.Bt'],
    [., Bt'.Bt']]``, positive definite unless the pieces are parallel)
    where it is not: with strongly bent wires the curvature terms
    ``d . B''`` make the Hessian indefinite away from the solution (measured
    on a released braid: a crossing at 21 degrees between wires bent to a
    0.3 mm radius was rejected at its first iterate and went 1 wire radius
    deep unresisted). The stationary point must have a non-singular
    Hessian (the contact's tangent inverts it; a saddle of the distance,
    two wires crossing while both bend around each other, is a valid
    contact point).

    Returns (ok, u, v): ok False for nearly parallel pieces (line contact
    takes over there), when the iteration leaves a neighbourhood of the
    pieces or does not converge.
    """
    a0, a1, _ = _chord(x, ns, cs)
    b0, b1, _ = _chord(x, nt, ct)
    u, v, _ = segment_segment_closest(a0, a1, b0, b1)
    for it in range(60):
        Bs, Bs1, Bs2 = _piece_eval(x, ns, cs, u)
        Bt, Bt1, Bt2 = _piece_eval(x, nt, ct, v)
        d = Bs - Bt
        F0 = d @ Bs1
        F1 = -(d @ Bt1)
        G00 = Bs1 @ Bs1
        G11 = Bt1 @ Bt1
        H01 = -(Bs1 @ Bt1)
        gdet = G00 * G11 - H01 * H01
        if gdet <= 1e-12 * G00 * G11:
            return False, u, v
        H00 = G00 + d @ Bs2
        H11 = G11 - d @ Bt2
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
def _piece_project(x, xs, nt, ct):
    """Closest point v of piece (nt, ct) to the point xs (from the chord's).

    Newton where the second derivative of the squared distance is positive,
    Gauss-Newton (``Bt'.Bt'``) where it is not (see :func:`_pieces_closest`);
    the stationary point must not be degenerate.
    """
    b0, b1, _ = _chord(x, nt, ct)
    e = b1 - b0
    v = _clamp01(((xs - b0) @ e) / (e @ e))
    for it in range(60):
        Bt, Bt1, Bt2 = _piece_eval(x, nt, ct, v)
        d = xs - Bt
        f = -(d @ Bt1)
        g = Bt1 @ Bt1
        h = g - d @ Bt2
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
    """Tangent sum_k cp_k X_k of a piece at a parameter (cp: the coefficients' derivatives)."""
    T = np.zeros(3)
    for k in range(3):
        T += cp[k] * X[k]
    return T


@njit(cache=True)
def _cos2(Ts, Tt):
    """cos^2 of the angle between two tangents and its gradients with respect to them."""
    l1 = Ts @ Ts
    l2 = Tt @ Tt
    b = Ts @ Tt
    s = b * b / (l1 * l2)
    return s, 2.0 * b * Tt / (l1 * l2) - 2.0 * s * Ts / l1, 2.0 * b * Ts / (l1 * l2) - 2.0 * s * Tt / l2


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
        g += cp[k] * dc[off + k]
    return g / nrm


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
    cs_ = dwds * (gs @ Ss)
    ct_ = dwds * (gt @ St)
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
    """
    ng = gp_u.shape[0]
    nc = cand.shape[0]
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
    # chords and deviation bounds of the pieces that appear (cheap rejection tests)
    npc = piece_nodes.shape[0]
    ch0 = np.zeros((npc, 3))
    ch1 = np.zeros((npc, 3))
    chd = np.full(npc, -1.0)
    for k in range(nc):
        for q in range(2):
            pc_ = cand[k, q]
            if chd[pc_] < 0.0:
                a_, b_, d_ = _chord(x, piece_nodes[pc_], piece_coef[pc_])
                ch0[pc_] = a_
                ch1[pc_] = b_
                chd[pc_] = d_
    m_total = 0
    nodes, R, J, fi, ii, keys = _alloc(0, 6, want_jac)
    for sweep in range(2):
        m = 0
        if sweep == 1:
            nodes, R, J, fi, ii, keys = _alloc(m_total, 6, want_jac)
        k0 = 0
        while k0 < nc:
            s = cand[k0, 0]
            k1 = k0
            while k1 < nc and cand[k1, 0] == s:
                k1 += 1
            ns_ = piece_nodes[s]
            cs_ = piece_coef[s]
            rs = piece_radius[s]
            sa0, sa1, sdev = ch0[s], ch1[s], chd[s]
            # ---- point contact
            for k in range(k0, k1):
                t = cand[k, 1]
                nt_ = piece_nodes[t]
                ct_ = piece_coef[t]
                # cheap rejection: chord distance minus the curves' deviation from their chords
                _, _, dch = segment_segment_closest(sa0, sa1, ch0[t], ch1[t])
                lim = rs + piece_radius[t] + sdev + chd[t]
                if dch >= lim * lim:
                    continue
                ok, u, v = _pieces_closest(x, ns_, cs_, nt_, ct_)
                if not ok or u < 0.0 or u >= 1.0 or v < 0.0 or v >= 1.0:
                    continue
                Bs, _, _ = _piece_eval(x, ns_, cs_, u)
                Bt, _, _ = _piece_eval(x, nt_, ct_, v)
                dvec = Bs - Bt
                dd = np.sqrt(dvec @ dvec)
                off = rs + piece_radius[t]
                if dd >= off or dd <= 0.0:
                    continue
                for q in range(3):
                    Xl[q] = x[ns_[q]]
                    Xl[3 + q] = x[nt_[q]]
                cu, cu1, cu2 = _piece_coeffs(cs_, u)
                cv, cv1, cv2 = _piece_coeffs(ct_, v)
                w, _ = _angle_weight_tangents(Xl[0:3], cu1, cu2, no_p, Xl[3:6], cv1, cv2, no_p, s_lo, s_hi,
                                              False)
                if w <= 0.0:
                    continue
                if sweep == 0:
                    m += 1
                    continue
                for q in range(3):
                    nodes6[q] = ns_[q]
                    nodes6[3 + q] = nt_[q]
                for q in range(6):
                    Xnl[q] = xn[nodes6[q]]
                Cp[:, :] = 0.0
                Cpp[:, :, :] = 0.0
                for q in range(3):
                    c[q] = cu[q]
                    c[3 + q] = -cv[q]
                    Cp[q, 0] = cu1[q]
                    Cp[3 + q, 1] = -cv1[q]
                    Cpp[q, 0, 0] = cu2[q]
                    Cpp[3 + q, 1, 1] = -cv2[q]
                dist, dg, Hg, n, dn, cc, dc, du, ddu = _closest_geometry(Xl, Xnl, c, Cp, Cpp, 2, want_jac)
                if want_jac:
                    Pu = _param_gradient(dc, cu1, 0)
                    Pv = -_param_gradient(dc, cv1, 3)
                    w, dw = _angle_weight_tangents(Xl[0:3], cu1, cu2, Pu, Xl[3:6], cv1, cv2, Pv, s_lo, s_hi, True)
                g = dist - off
                partner = piece_wire[t]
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
                slipinc = np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
                _store(m, nodes, R, J, fi, ii, keys, nodes6, Rk, Jk, want_jac, g, tn, tt, w * zw, Bs, n, slipinc,
                       KIND_POINT, s, t, partner, 0, stick, key)
                fi[m, FI_ZONE] = zw
                m += 1
            # ---- line contact, per Gauss point and master wire
            for gi in range(ng):
                xs, _, _ = _piece_eval(x, ns_, cs_, gp_u[gi])
                k = k0
                while k < k1:
                    wire = piece_wire[cand[k, 1]]
                    kk = k
                    best = -1
                    best_d = np.inf
                    best_v = 0.0
                    while kk < k1 and piece_wire[cand[kk, 1]] == wire:
                        t = cand[kk, 1]
                        _, _, dch = segment_segment_closest(xs, xs, ch0[t], ch1[t])
                        lim = rs + piece_radius[t] + chd[t]
                        if dch >= lim * lim:
                            kk += 1
                            continue
                        ok, v = _piece_project(x, xs, piece_nodes[t], piece_coef[t])
                        if ok and v >= 0.0 and v < 1.0:
                            Bt, _, _ = _piece_eval(x, piece_nodes[t], piece_coef[t], v)
                            dv_ = xs - Bt
                            dd = dv_ @ dv_
                            if dd < best_d:
                                best_d, best, best_v = dd, t, v
                        kk += 1
                    k = kk
                    if best < 0:
                        continue
                    t = best
                    off = rs + piece_radius[t]
                    if best_d >= off * off or best_d <= 0.0:
                        continue
                    nt_ = piece_nodes[t]
                    ct_ = piece_coef[t]
                    for q in range(3):
                        Xl[q] = x[ns_[q]]
                        Xl[3 + q] = x[nt_[q]]
                    cu, cu1, cu2 = _piece_coeffs(cs_, gp_u[gi])
                    cv, cv1, cv2 = _piece_coeffs(ct_, best_v)
                    w, _ = _angle_weight_tangents(Xl[0:3], cu1, cu2, no_p, Xl[3:6], cv1, cv2, no_p, s_lo, s_hi,
                                                  False)
                    if w >= 1.0:
                        continue
                    if sweep == 0:
                        m += 1
                        continue
                    for q in range(3):
                        nodes6[q] = ns_[q]
                        nodes6[3 + q] = nt_[q]
                    for q in range(6):
                        Xnl[q] = xn[nodes6[q]]
                    Cp[:, :] = 0.0
                    Cpp[:, :, :] = 0.0
                    for q in range(3):
                        c[q] = cu[q]
                        c[3 + q] = -cv[q]
                        Cp[3 + q, 0] = -cv1[q]
                        Cpp[3 + q, 0, 0] = -cv2[q]
                    dist, dg, Hg, n, dn, cc, dc, du, ddu = _closest_geometry(Xl, Xnl, c, Cp, Cpp, 1, want_jac)
                    if want_jac:
                        Pv = -_param_gradient(dc, cv1, 3)
                    if want_jac and w > 0.0:
                        w, dw = _angle_weight_tangents(Xl[0:3], cu1, cu2, no_p, Xl[3:6], cv1, cv2, Pv, s_lo, s_hi,
                                                       True)
                    g = dist - off
                    partner = wire
                    key = (s * n_partner + partner) * n_slot + 1 + gi
                    tau = _history(h_keys, h_tau, key, -1, -1)
                    omega = gp_w[gi] * piece_len0[s]
                    Rk, Jk, tn, tt, stick = _penalty_friction(g, dg, Hg, n, dn, cc, dc, du, ddu, eps_line,
                                                              kt * eps_line, mu, stick_only, omega, tau, want_jac, g0)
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
                    slipinc = np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
                    _store(m, nodes, R, J, fi, ii, keys, nodes6, Rk, Jk, want_jac, g, tn, tt,
                           omega * (1.0 - w) * zw, xs, n, slipinc, KIND_LINE, s, t, partner, 1 + gi, stick, key)
                    fi[m, FI_ZONE] = zw
                    m += 1
            k0 = k1
        if sweep == 0:
            m_total = m
    return nodes, R, J, fi, ii, keys


@njit(cache=True)
def build_pieces(seg_nodes, seg_wire, seg_prev, seg_next, seg_radius, x_ref):
    """C1 centreline pieces of all wires (see the section comment above).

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
