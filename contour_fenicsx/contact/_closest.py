"""Closest-point primitives of the contact kernels and the exact linearization of a gap.

Segment-segment and point-triangle closest points (scalar arithmetic, robust
for degenerate input), exact segment-triangle distances, the gap geometry of
an affine closest-point distance with its first and second derivatives
(:func:`_closest_geometry`), and the signed distance, normal and normal
gradient of the rigid analytic obstacles (:func:`_obstacle_field`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

OBST_PLANE = 0
OBST_CYLINDER_OUTSIDE = 1
OBST_CATHETER = 2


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


# --------------------------------------------------------------------------
# rigid analytic obstacles
# --------------------------------------------------------------------------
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
