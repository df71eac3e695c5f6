"""Contact kernels: closest points, broad phase, wire topology, and the
consistent tangent of every pair type (stick and slip) against central
finite differences of the residual."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from contour_fenicsx.contact import _kernels as K
from contour_fenicsx.contact.laws import ROUGH_MU, ContactLaw, friction_case, penalty_potential

GX, GW = np.polynomial.legendre.leggauss(3)
GX, GW = 0.5 * (GX + 1), 0.5 * GW
S_LO, S_HI = np.cos(np.radians(20)) ** 2, np.cos(np.radians(10)) ** 2
NO_KEYS, NO_TAU = np.zeros(0, dtype=np.int64), np.zeros((0, 3))


def _dense(recsets, n_nodes, jac=True):
    """Sum record sets into a global residual (and Jacobian), duplicates added."""
    r = np.zeros(3 * n_nodes)
    Jd = np.zeros((3 * n_nodes, 3 * n_nodes))
    for nodes, R, J, *_ in recsets:
        r += K.nodal_sum(nodes, R, n_nodes).ravel()
        if jac:
            for i in range(len(nodes)):
                idx = (3 * nodes[i][:, None] + np.arange(3)).ravel()
                np.add.at(Jd, (idx[:, None], idx[None, :]), J[i])
    return r, Jd


def _fd_error(fun, x, h=1e-7):
    """max |J - J_fd| / max |J_fd| for fun(x, want_jac) -> list of record sets."""
    n = x.shape[0]
    recs = fun(x, True)
    _, Jd = _dense(recs, n)
    Jfd = np.zeros_like(Jd)
    for i in range(3 * n):
        xp = x.copy().ravel()
        xp[i] += h
        xm = x.copy().ravel()
        xm[i] -= h
        rp, _ = _dense(fun(xp.reshape(-1, 3), False), n, jac=False)
        rm, _ = _dense(fun(xm.reshape(-1, 3), False), n, jac=False)
        Jfd[:, i] = (rp - rm) / (2 * h)
    return np.abs(Jd - Jfd).max() / np.abs(Jfd).max(), recs


# ---------------------------------------------------------------- geometry
@pytest.mark.parametrize("angle_deg", [90.0, 30.0, 1.0, 0.0])
def test_segment_segment_closest_points_at_all_angles(angle_deg):
    rng = np.random.default_rng(int(angle_deg))
    a = np.radians(angle_deg)
    for _ in range(20):
        a0 = rng.normal(size=3)
        a1 = a0 + np.array([1.0, 0, 0])
        b0 = a0 + rng.normal(scale=0.5, size=3)
        b1 = b0 + np.array([np.cos(a), np.sin(a), 0.0]) * rng.uniform(0.3, 2)
        s, t, d2 = K.segment_segment_closest(a0, a1, b0, b1)
        assert 0 <= s <= 1 and 0 <= t <= 1
        S, T = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401))
        P = a0 + S[..., None] * (a1 - a0) - b0 - T[..., None] * (b1 - b0)
        brute = np.min(np.sum(P**2, axis=-1))
        assert d2 <= brute + 1e-12
        assert np.isclose(np.sqrt(d2), np.sqrt(brute), atol=5e-3)


def test_point_triangle_regions_match_sampling():
    rng = np.random.default_rng(1)
    t0, t1, t2 = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.2, 0.9, 0.1])
    U, W = np.meshgrid(np.linspace(0, 1, 301), np.linspace(0, 1, 301))
    inside = U + W <= 1
    pts = t0 + U[inside][:, None] * (t1 - t0) + W[inside][:, None] * (t2 - t0)
    seen = set()
    for _ in range(60):
        x = rng.uniform(-1, 2, size=3)
        reg, i, j, u, v, d2 = K.point_triangle_closest(x, t0, t1, t2)
        seen.add(reg)
        brute = np.min(np.sum((pts - x) ** 2, axis=1))
        assert d2 <= brute + 1e-12 and np.isclose(np.sqrt(d2), np.sqrt(brute), atol=5e-3)
    assert seen == {0, 1, 2}


def test_point_triangle_on_collinear_and_sliver_triangles_is_the_edge_distance():
    # a collinear triangle (up to rounding) has no face: its distance is that
    # of its nearest edge; the face solve of a rounding residue must not leak in
    def seg(x, p, q):
        e = q - p
        t = np.clip((x - p) @ e / (e @ e), 0.0, 1.0)
        return np.linalg.norm(x - p - t * e)

    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(500):
        a, d = rng.normal(size=3), rng.normal(size=3)
        s = rng.uniform(-2, 2, 3)
        t0, t1, t2 = a + s[0] * d, a + s[1] * d, a + s[2] * d + rng.normal(size=3) * 1e-15
        x = rng.normal(size=3) * 2
        *_, d2 = K.point_triangle_closest(x, t0, t1, t2)
        ref = min(seg(x, t0, t1), seg(x, t1, t2), seg(x, t2, t0))
        worst = max(worst, abs(np.sqrt(d2) - ref))
    assert worst < 1e-12
    # slivers still take their face: a needle of width 1e-4 seen from above
    t0, t1, t2 = np.zeros(3), np.array([1.0, 0, 0]), np.array([0.5, 1e-4, 0])
    reg, *_, d2 = K.point_triangle_closest(np.array([0.5, 0.5e-4, 0.3]), t0, t1, t2)
    assert reg == 0 and np.isclose(np.sqrt(d2), 0.3, rtol=1e-12)


@pytest.mark.parametrize("cell", [0.05, 0.4, 5.0])
def test_grid_broad_phase_finds_every_overlap_once(cell):
    rng = np.random.default_rng(2)
    n = 600
    a = rng.uniform(0, 4, (n, 3))
    x = np.vstack([a, a + rng.normal(0, 0.2, (n, 3))])
    seg = np.column_stack([np.arange(n), np.arange(n) + n])
    lo, hi = K.segment_boxes(x, seg, np.full(n, 0.02))
    pairs = K.grid_overlaps(lo, hi, lo, hi, cell)
    ov = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    assert len(pairs) == ov.sum()
    assert set(map(tuple, pairs)) == set(zip(*np.nonzero(ov)))


def test_wire_order_and_pieces_on_open_and_closed_wires():
    # an open wire whose segments are listed out of order and flipped, and a closed loop
    seg = np.array([[2, 1], [0, 1], [2, 3], [4, 5], [5, 6], [6, 4]], dtype=np.int64)
    wire = np.array([0, 0, 0, 1, 1, 1])
    ordinal, prev, nxt, period = K.order_wires(seg, wire, 7)
    assert sorted(ordinal[:3]) == [0, 1, 2] and np.all(period[:3] == 0)
    assert np.all(period[3:] == 3)
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 0.2, 0], [3, 0, 0], [0, 5, 0], [1, 5, 0], [0.5, 6, 0]], float)
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = K.build_pieces(seg, wire, prev, nxt,
                                                                             np.full(6, 0.1), x)
    assert np.sum(pw == 0) == 4 and np.sum(pw == 1) == 3  # open: n + 1 pieces, closed: n
    # the pieces' lengths add up to the smoothed centreline; coefficients sum to one
    np.testing.assert_allclose(pc[:, :, 0].sum(axis=1), 1.0)
    np.testing.assert_allclose(pc[:, :, 1:].sum(axis=1), 0.0, atol=1e-15)
    # G1: consecutive pieces meet with equal position and tangent direction
    for i in range(len(pn)):
        j = pnext[i]
        if j < 0:
            continue
        B1, T1, _ = K._piece_eval(x, pn[i], pc[i], 1.0)
        B0, T0, _ = K._piece_eval(x, pn[j], pc[j], 0.0)
        np.testing.assert_allclose(B1, B0, atol=1e-14)
        np.testing.assert_allclose(T1 / np.linalg.norm(T1), T0 / np.linalg.norm(T0), atol=1e-14)
    assert plen[pw == 0].sum() < np.linalg.norm(np.diff(x[:4], axis=0), axis=1).sum() + 1e-12


# ----------------------------------------------------------- consistency
def _two_wires(angle_deg, rng, n=4, h=0.3, z=0.19, bend=0.05):
    s = np.arange(n + 1) * h - n * h / 2
    w0 = np.column_stack([0.8 * s, bend * (0.8 * s) ** 2, np.zeros_like(s)])
    a = np.radians(angle_deg)
    w1 = np.column_stack([s * np.cos(a), s * np.sin(a), z - bend * s**2])
    x = np.vstack([w0, w1]) + rng.normal(0, 0.003, (2 * n + 2, 3))
    seg = np.array([[i, i + 1] for i in range(n)] + [[n + 1 + i, n + 2 + i] for i in range(n)])
    wire = np.array([0] * n + [1] * n)
    _, prev, nxt, _ = K.order_wires(seg, wire, len(x))
    return x, K.build_pieces(seg, wire, prev, nxt, np.full(2 * n, 0.1), x)


@pytest.mark.parametrize("g0", [0.0, 0.05])
@pytest.mark.parametrize("angle_deg", [70.0, 15.0, 3.0])
@pytest.mark.parametrize("mu,stick_only", [(0.0, False), (0.3, False), (100.0, False), (0.0, True)])
def test_wire_wire_tangent_matches_finite_differences(angle_deg, mu, stick_only, g0):
    """Point contact (70), blended point + line (15) and line contact (3 degrees), exact and C1 onset."""
    rng = np.random.default_rng(3)
    x, P = _two_wires(angle_deg, rng)
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = P
    xn = x + rng.normal(0, 0.01, x.shape)
    cand = np.array([[i, j] for i in range(len(pn)) for j in range(len(pn)) if pw[i] == 0 and pw[j] == 1])
    # a committed traction on the first piece pairs so that the history enters
    keys = np.array([(s * 2 + 1) * 4 + slot for s in range(len(pn)) for slot in range(4)], dtype=np.int64)
    tau = rng.normal(0, 0.3, (len(keys), 3))

    def fun(X, jac):
        return [K.eval_wire_wire_pieces(X, xn, pn, pc, pw, prad, plen, pprev, pnext, cand, GX, GW, 100.0, 50.0,
                                        0.5, mu, stick_only, g0, S_LO, S_HI, 2, 4, keys, tau, jac,
                                        np.ones(len(X)))]

    err, recs = _fd_error(fun, x)
    kinds = recs[0][4][:, K.II_KIND]
    assert len(kinds) > 0
    if angle_deg == 70.0:
        assert set(kinds) == {K.KIND_POINT}
    if angle_deg == 3.0:
        assert set(kinds) == {K.KIND_LINE}
    if angle_deg == 15.0:
        assert set(kinds) == {K.KIND_POINT, K.KIND_LINE}
    assert err < 1e-7


def _curved_crossing(angle_deg, shift, n=8, h=0.25, bend=0.3, r=0.015, depth=0.3):
    """Two strongly curved wires (curvature radius 1.7 mm, 8.6 degrees per segment) crossing at an angle;
    ``shift`` slides the second along its length and sideways, over the piece junctions of both."""
    s = np.arange(n + 1) * h - n * h / 2
    w0 = np.column_stack([s, bend * s**2, np.zeros_like(s)])
    a = np.radians(angle_deg)
    s1 = s + shift
    w1 = np.column_stack([s1 * np.cos(a) + shift, s1 * np.sin(a), (2 - depth) * r - 0.5 * bend * s1**2])
    x = np.vstack([w0, w1])
    seg = np.array([[i, i + 1] for i in range(n)] + [[n + 1 + i, n + 2 + i] for i in range(n)])
    wire = np.array([0] * n + [1] * n)
    _, prev, nxt, _ = K.order_wires(seg, wire, len(x))
    P = K.build_pieces(seg, wire, prev, nxt, np.full(2 * n, r), x)
    cand = np.array([[i, j] for i in range(len(P[0])) for j in range(len(P[0])) if P[2][i] == 0 and P[2][j] == 1])
    return x, P, cand


def _wire_wire(x, P, cand, jac, xn=None):
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = P
    return K.eval_wire_wire_pieces(x, x if xn is None else xn, pn, pc, pw, prad, plen, pprev, pnext, cand, GX, GW,
                                   100.0, 50.0, 0.5, 0.0, False, 0.0, S_LO, S_HI, 2, 4, NO_KEYS, NO_TAU, jac,
                                   np.ones(len(x)))


@pytest.mark.parametrize("angle_deg", [30.0, 15.0])
def test_wire_wire_force_is_continuous_as_a_crossing_slides_over_piece_junctions(angle_deg):
    """The point/line blending weight follows the tangents at the contact point, so the force does not
    jump when the contact moves on to the next piece (a weight per piece, from its chord, jumped by up to
    80 % of the force here)."""
    force, kinds = [], set()
    for shift in np.linspace(-0.3, 0.3, 301):
        x, P, cand = _curved_crossing(angle_deg, shift)
        rec = _wire_wire(x, P, cand, False)
        force.append(np.linalg.norm(K.nodal_sum(rec[0], rec[1], len(x))[9:].sum(axis=0)))
        kinds |= set(rec[4][:, K.II_KIND].tolist())
    force = np.array(force)
    assert force.max() > 0.5
    if angle_deg == 15.0:
        assert kinds == {K.KIND_POINT, K.KIND_LINE}
    # 301 samples over 0.6 mm of sliding: a smooth force changes by a small fraction per sample
    assert np.abs(np.diff(force)).max() < 0.03 * force.max()


def test_blended_wire_wire_tangent_of_curved_wires_matches_finite_differences():
    """The weight's dependence on the contact parameters enters the tangent (curved wires, 15 degrees)."""
    rng = np.random.default_rng(11)
    x, P, cand = _curved_crossing(15.0, 0.02)
    xn = x + rng.normal(0, 0.001, x.shape)
    err, recs = _fd_error(lambda X, jac: [_wire_wire(X, P, cand, jac, xn)], x, h=1e-8)
    assert {K.KIND_POINT, K.KIND_LINE} <= set(recs[0][4][:, K.II_KIND].tolist())
    assert err < 1e-6


#: Two bent wires of a released braid (mm, three nodes each) whose middle pieces cross at 21 degrees, about one
#: wire radius deep: at the chords' closest points the Hessian of the squared distance is indefinite.
BENT_CROSSING = np.array([[-0.03655, -0.19207, -0.30283], [-0.00884, 0.0141, 0.02293], [-0.01825, 0.06243, 0.10751],
                          [0.11127, 0.11918, 0.23116], [0.01461, 0.04649, 0.05583], [-0.06224, -0.05014, -0.11461]])


def test_a_crossing_of_bent_wires_with_an_indefinite_start_is_found():
    """The closest points are found by Gauss-Newton steps where Newton's Hessian is indefinite (the first
    iterate used to be rejected, and the crossing went on unresisted)."""
    x = BENT_CROSSING
    seg = np.array([[0, 1], [1, 2], [3, 4], [4, 5]])
    wire = np.array([0, 0, 1, 1])
    _, prev, nxt, _ = K.order_wires(seg, wire, len(x))
    P = K.build_pieces(seg, wire, prev, nxt, np.full(4, 0.015), x)
    ok, u, v = K._pieces_closest(x, P[0][1], P[1][1], P[0][4], P[1][4])
    assert ok and 0.0 <= u < 1.0 and 0.0 <= v < 1.0
    cand = np.array([[i, j] for i in range(len(P[0])) for j in range(len(P[0])) if P[2][i] == 0 and P[2][j] == 1])
    rec = _wire_wire(x, P, cand, True)
    point = rec[4][:, K.II_KIND] == K.KIND_POINT
    assert point.any() and rec[3][point, K.FI_GAP].min() < -0.01
    err, _ = _fd_error(lambda X, jac: [_wire_wire(X, P, cand, jac)], x.copy(), h=1e-8)
    assert err < 1e-6


def _random_walks(rng, n_wires=8, n_seg=20, h=0.25, turn_deg=20.0, box=1.5, r=0.1):
    """Persistent random walks kept in a box (the wires of a random network, as ``bench_contact.py``'s), pieces and
    the candidate pairs of pieces of different wires whose chords lie within 2 (r_s + r_t) + 0.1 mm: more than
    the kernel's chord tests keep. Sorted by slave and master wire, the master pieces of a wire shuffled."""
    xs, seg, wire = [], [], []
    for w in range(n_wires):
        p = rng.uniform(0, box, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pts = [p]
        for _ in range(n_seg):
            d = d + rng.normal(0, np.radians(turn_deg), 3)
            d = np.where((p + h * d < 0) | (p + h * d > box), -d, d)  # turn back at the box's faces
            d /= np.linalg.norm(d)
            p = p + h * d
            pts.append(p)
        base = sum(len(q) for q in xs)
        xs.append(np.array(pts))
        seg += [[base + i, base + i + 1] for i in range(n_seg)]
        wire += [w] * n_seg
    x = np.vstack(xs)
    seg, wire = np.array(seg), np.array(wire)
    _, prev, nxt, _ = K.order_wires(seg, wire, len(x))
    P = K.build_pieces(seg, wire, prev, nxt, np.full(len(seg), r), x)
    pn, pc, pw = P[0], P[1], P[2]
    a = np.array([K._piece_eval(x, pn[i], pc[i], 0.0)[0] for i in range(len(pn))])
    b = np.array([K._piece_eval(x, pn[i], pc[i], 1.0)[0] for i in range(len(pn))])
    rows = []
    for i in range(len(pn)):
        for w in range(n_wires):
            js = [j for j in np.flatnonzero(pw == w) if w != pw[i]
                  and K.segment_segment_closest(a[i], b[i], a[j], b[j])[2] < (4 * r + 0.1) ** 2]
            rows += [[i, j] for j in rng.permutation(js)]
    return x, P, np.array(rows, dtype=np.int64).reshape(-1, 2)


def _piece_at(x, nodes, coef, u):
    """A piece's point and tangent at u (numpy)."""
    c = coef[:, 0] + coef[:, 1] * u + coef[:, 2] * u * u
    c1 = coef[:, 1] + 2.0 * coef[:, 2] * u
    return c @ x[nodes], c1 @ x[nodes]


def _blend_weight(ts, tt):
    """w(angle) of two tangents: 1 for cos^2 <= ``S_LO`` (20 degrees), 0 for cos^2 >= ``S_HI`` (10), a smoothstep
    between (as the kernels)."""
    c2 = (ts @ tt) ** 2 / ((ts @ ts) * (tt @ tt))
    if c2 <= S_LO:
        return 1.0
    if c2 >= S_HI:
        return 0.0
    q = (S_HI - c2) / (S_HI - S_LO)
    return q * q * (3.0 - 2.0 * q)


def _nearest_stationary(x, nodes, coef, p):
    """The stationary point v in [0, 1) of |p - B(v)|^2 nearest to p (a cubic's real roots), or None."""
    A = np.array([coef[:, j] @ x[nodes] for j in range(3)])  # B = A0 + A1 v + A2 v^2
    q = p - A[0]
    roots = np.roots([-2.0 * A[2] @ A[2], -3.0 * A[1] @ A[2], 2.0 * q @ A[2] - A[1] @ A[1], q @ A[1]])
    best = None
    for v in roots[np.abs(roots.imag) < 1e-9].real:
        if 0.0 <= v < 1.0:
            dd = np.linalg.norm(p - _piece_at(x, nodes, coef, v)[0])
            if best is None or dd < best[0]:
                best = (dd, v)
    return best


def _reference_wire_wire(x, P, cand):
    """The contact points of eval_wire_wire_pieces by their definition, candidate by candidate (no chord tests):
    per slave, its point contacts in candidate order (closest points interior to both pieces, nearer than
    r_s + r_t, w > 0), then per Gauss point and master wire the nearest master piece's projection (nearer than
    r_s + r_t, w < 1). Returns (kind, slave, master, slot) and (gap, x, y, z of the slave point) per point."""
    pn, pc, pw, prad = P[0], P[1], P[2], P[8]
    keys, vals = [], []
    for s in dict.fromkeys(cand[:, 0].tolist()):
        ts_ = cand[cand[:, 0] == s, 1]
        for t in ts_:
            ok, u, v = K._pieces_closest(x, pn[s], pc[s], pn[t], pc[t])
            if not ok or not (0.0 <= u < 1.0 and 0.0 <= v < 1.0):
                continue
            (bs, ts), (bt, tt) = _piece_at(x, pn[s], pc[s], u), _piece_at(x, pn[t], pc[t], v)
            dist = np.linalg.norm(bs - bt)
            if 0.0 < dist < prad[s] + prad[t] and _blend_weight(ts, tt) > 0.0:
                keys.append((K.KIND_POINT, s, t, 0))
                vals.append([dist - prad[s] - prad[t], *bs])
        for gi, g in enumerate(GX):
            xs, ts = _piece_at(x, pn[s], pc[s], g)
            for w in dict.fromkeys(pw[ts_].tolist()):
                near = [(*p, t) for t in ts_[pw[ts_] == w] if (p := _nearest_stationary(x, pn[t], pc[t], xs))]
                if not near:
                    continue
                dist, v, t = min(near)
                if dist < prad[s] + prad[t] and _blend_weight(ts, _piece_at(x, pn[t], pc[t], v)[1]) < 1.0:
                    keys.append((K.KIND_LINE, s, t, 1 + gi))
                    vals.append([dist - prad[s] - prad[t], *xs])
    return keys, np.array(vals).reshape(-1, 4)


@pytest.mark.parametrize("case", ["random-0", "random-1", "random-2", "curved-15", "curved-30", "bent"])
def test_wire_wire_records_match_a_candidate_by_candidate_reference(case):
    """The geometry pass (chord tests, one pass over the candidates) keeps every contact point of the
    definition, in the documented order, at the same parameters; the records' forces are those of a
    kernel call per slave piece (each slave's records depend on its candidates alone)."""
    if case.startswith("random"):
        x, P, cand = _random_walks(np.random.default_rng(int(case[-1])))
    elif case == "bent":
        x = BENT_CROSSING
        seg, wire = np.array([[0, 1], [1, 2], [3, 4], [4, 5]]), np.array([0, 0, 1, 1])
        _, prev, nxt, _ = K.order_wires(seg, wire, len(x))
        P = K.build_pieces(seg, wire, prev, nxt, np.full(4, 0.015), x)
        cand = np.array([[i, j] for i in range(len(P[0])) for j in range(len(P[0])) if P[2][i] == 0 and P[2][j] == 1])
    else:
        x, P, cand = _curved_crossing(float(case[-2:]), 0.02)
    xn = x + np.random.default_rng(1).normal(0, 0.002, x.shape)
    rec = _wire_wire(x, P, cand, True, xn)
    keys, vals = _reference_wire_wire(x, P, cand)
    kinds = rec[4][:, K.II_KIND]
    assert len(keys) > 0 and (case != "random-0" or {K.KIND_POINT, K.KIND_LINE} <= set(kinds.tolist()))
    assert [tuple(r) for r in rec[4][:, [K.II_KIND, K.II_SLAVE, K.II_MASTER, K.II_SLOT]].tolist()] == keys
    got = rec[3][:, [K.FI_GAP, K.FI_POINT, K.FI_POINT + 1, K.FI_POINT + 2]]
    np.testing.assert_allclose(got, vals, rtol=0, atol=1e-12)
    # forces and tangents: one call per slave piece gives the same records, row for row
    parts = [_wire_wire(x, P, cand[cand[:, 0] == s], True, xn) for s in dict.fromkeys(cand[:, 0].tolist())]
    for i, name in enumerate(RECORD_FIELDS):
        np.testing.assert_array_equal(rec[i], np.concatenate([p[i] for p in parts]), err_msg=name)


def _wall_case(which, rng):
    if which == "groove":
        kink = 0.15
        tri_x = np.array([[-1, 0, 0], [2, 0, 0], [0.5, 1.5, 1.5 * kink], [0.5, -1.5, 1.5 * kink]], float)
        tris = np.array([[2, 3, 4], [2, 4, 5]])
        seg = np.array([[0.0, 0.003, 0.13], [0.6, 0.013, 0.135]])
    else:
        tri_x = np.array([[-1, -1, 0], [2, -1, 0.1], [-1, 2, -0.1]], float)
        tris = np.array([[2, 3, 4]])
        seg = {"face": [[0.0, 0.1, 0.13], [0.3, 0.2, 0.12]], "edge": [[0.4, -1.1, 0.1], [0.6, -1.05, 0.1]],
               "vertex": [[-1.05, -1.08, 0.1], [-1.2, -1.1, 0.1]]}[which]
    x = np.vstack([seg, tri_x])
    return x, tris, x + rng.normal(0, 0.01, x.shape)


@pytest.mark.parametrize("g0", [0.0, 0.05])
@pytest.mark.parametrize("which", ["face", "edge", "vertex", "groove"])
@pytest.mark.parametrize("mu", [0.0, 0.3, 100.0])
def test_wire_wall_tangent_matches_finite_differences(which, mu, g0):
    rng = np.random.default_rng(4)
    x, tris, xn = _wall_case(which, rng)
    cand = np.array([[0, t] for t in range(len(tris))])
    keys = np.array([(0 * 3 + 2) * 5 + 1 + g for g in range(3)], dtype=np.int64)
    tau = rng.normal(0, 0.2, (3, 3))

    def fun(X, jac):
        return list(K.eval_wire_wall(X, xn, np.array([[0, 1]]), np.array([0.1]), np.array([1.0]), tris, 0.05, cand,
                                     GX, GW, 100.0, 0.7, mu, False, 2, 3, 5, keys, tau, jac, g0))

    err, recs = _fd_error(fun, x)
    single, blended = recs
    assert len(single[0]) + len(blended[0]) > 0
    if which == "groove":
        assert len(blended[0]) > 0  # the Gauss points in the groove blend two face claims
        assert np.all((blended[0][:, 2:8] >= 0) & (blended[0][:, 8:] < 0))
    assert err < 1e-7


OBSTACLES = {
    "plane": (K.OBST_PLANE, np.r_[0, 0, 0, 0, 0, 1.0, np.zeros(6)], [[0, 0, 0.02], [0.5, 0.1, 0.03]]),
    "cylinder": (K.OBST_CYLINDER_OUTSIDE, np.r_[0, 0, 0, np.array([0.1, 0.2, 1.0]) / np.sqrt(1.05), 1.0, 0, 0,
                                                np.zeros(3)], [[1.02, 0, 0], [1.0, 0.3, 0.1]]),
    "catheter-lumen": (K.OBST_CATHETER, np.r_[0, 0, 0, 0, 0, 1.0, 1.0, 5.0, 0.2, np.zeros(3)],
                       [[0.97, 0, 0.0], [0.96, 0.2, 0.1]]),
    "catheter-tip": (K.OBST_CATHETER, np.r_[0, 0, 0, 0, 0, 1.0, 1.0, 0.0, 0.2, np.zeros(3)],
                     [[0.97, 0, 0.1], [0.99, 0.2, 0.12]]),
    "catheter-outside": (K.OBST_CATHETER, np.r_[0, 0, 0, 0, 0, 1.0, 1.0, 0.0, 0.2, np.zeros(3)],
                         [[1.42, 0, -0.5], [1.43, 0.2, -0.3]]),
}


@pytest.mark.parametrize("g0", [0.0, 0.05])
@pytest.mark.parametrize("which", sorted(OBSTACLES))
@pytest.mark.parametrize("mu", [0.0, 0.3, 100.0])
def test_wire_obstacle_tangent_matches_finite_differences(which, mu, g0):
    rng = np.random.default_rng(5)
    otype, prm, x = OBSTACLES[which]
    x = np.asarray(x, float)
    xn = x + rng.normal(0, 0.01, x.shape)
    shift = np.array([0.01, -0.02, 0.005])

    def fun(X, jac):
        return [K.eval_wire_obstacle(X, xn, np.array([[0, 1]]), np.array([0.05]), np.array([1.0]), np.array([0]),
                                     otype, prm, shift, GX, GW, 100.0, 0.7, mu, False, 0, 1, 5, NO_KEYS, NO_TAU, jac, g0)]

    err, recs = _fd_error(fun, x)
    assert len(recs[0][0]) == 3
    assert err < 1e-7


def test_catheter_gap_is_continuous_over_the_tip():
    prm = np.r_[0, 0, 0, 0, 0, 1.0, 1.0, 0.0, 0.1, np.zeros(3)]
    zs = np.linspace(-0.05, 0.05, 201)
    phis = []
    normals = []
    for z in zs:
        ok, phi, n, _ = K._obstacle_field(K.OBST_CATHETER, prm, np.array([0.9, 0.0, z]))
        assert ok
        phis.append(phi)
        normals.append(n)
    phis = np.array(phis)
    assert np.allclose(phis[zs <= 0], 0.1)  # R - rho inside the lumen
    assert np.all(phis[zs > 0] >= 0.1 - 1e-15) and np.all(np.diff(phis[zs > 0]) >= 0)  # the lumen opens
    assert np.max(np.abs(np.diff(np.array(normals), axis=0))) < 0.05  # normal turns smoothly


def test_stick_slip_return_map_on_a_plane():
    """Elastic predictor below mu t_n, radial return (|t_t| = mu t_n, along the slip) above."""
    x = np.array([[0.0, 0, 0.04], [1.0, 0, 0.04]])
    eps, kt, mu = 100.0, 0.5, 0.3
    gap = 0.04 - 0.05
    tn = eps * -gap
    for slide, sticks in ((0.2 * mu * tn / (kt * eps), True), (3 * mu * tn / (kt * eps), False)):
        xn = x - np.array([slide, 0, 0])
        nodes, R, J, fi, ii, keys = K.eval_wire_obstacle(
            x, xn, np.array([[0, 1]]), np.array([0.05]), np.array([1.0]), np.array([0]), K.OBST_PLANE,
            np.r_[0, 0, 0, 0, 0, 1.0, np.zeros(6)], np.zeros(3), GX, GW, eps, kt, mu, False, 0, 1, 5, NO_KEYS,
            NO_TAU, False, 0.0)
        tt = fi[:, K.FI_TT:K.FI_TT + 3]
        np.testing.assert_allclose(fi[:, K.FI_TN], tn)
        assert np.all(ii[:, K.II_STICK] == int(sticks))
        expect = -kt * eps * slide if sticks else -mu * tn
        np.testing.assert_allclose(tt[:, 0], expect, rtol=1e-12)
        np.testing.assert_allclose(tt[:, 1:], 0.0, atol=1e-15)


@pytest.mark.parametrize("depth", [0.01, 0.03, 0.08])
def test_elastic_slip_is_mu_g_over_ratio_with_the_smoothed_onset(depth):
    """With the C1 onset (g0 > 0) the stick penalty is the normal law's secant stiffness, ratio x t_n / |g|, so
    a point still sticks up to the elastic slip mu |g| / ratio of eq. 10, inside the band (|g| < g0) and below
    it. With eps_t = ratio x eps_n alone the elastic slip inside the band is mu g^2 / (2 g0 ratio): nanometres
    at the shallow contacts of a seated device, where a point nearly at rest then turns its friction force
    over within a fraction of a Newton update (the release's residual floor, issue 27). The tangent of the
    stick state (the penalty's slope in g) against finite differences."""
    eps, kt, mu, g0, r = 100.0, 0.5, 0.3, 0.05, 0.05
    x = np.array([[0.0, 0, r - depth], [1.0, 0, r - depth]])
    gap = -depth
    tn = eps * gap ** 2 / (2 * g0) if depth < g0 else eps * (depth - 0.5 * g0)
    k_t = kt * tn / depth
    limit = mu * depth / kt  # the elastic slip mu t_n / k_t
    prm = np.r_[0, 0, 0, 0, 0, 1.0, np.zeros(6)]

    def records(X, xn, jac, mu_=mu):
        return K.eval_wire_obstacle(X, xn, np.array([[0, 1]]), np.array([r]), np.array([1.0]), np.array([0]),
                                    K.OBST_PLANE, prm, np.zeros(3), GX, GW, eps, kt, mu_, False, 0, 1, 5, NO_KEYS,
                                    NO_TAU, jac, g0)

    for slide, sticks in ((0.5 * limit, True), (2.0 * limit, False)):
        xn = x - np.array([slide, 0, 0])
        nodes, R, J, fi, ii, keys = records(x, xn, False)
        np.testing.assert_allclose(fi[:, K.FI_TN], tn, rtol=1e-12)
        assert np.all(ii[:, K.II_STICK] == int(sticks))
        expect = -k_t * slide if sticks else -mu * tn
        np.testing.assert_allclose(fi[:, K.FI_TT], expect, rtol=1e-12)
    # the stick tangent, with a tilted slide so that the gap and the slip both vary with the nodes
    xn = x - np.array([[0.3 * limit, 0.1 * limit, 0.002], [0.2 * limit, -0.1 * limit, -0.001]])
    err, recs = _fd_error(lambda X, jac: [records(X, xn, jac, 100.0)], x, h=1e-8)
    assert np.all(recs[0][4][:, K.II_STICK] == 1)
    assert err < 1e-6


def test_smoothed_onset_is_c1_and_shifts_eq10_by_half_the_band():
    """With g0 > 0: t_n = eps g^2 / (2 g0) inside the band, eps (-g - g0/2) below; value and slope continuous."""
    eps, g0, r = 100.0, 0.01, 0.05
    plane = np.r_[0, 0, 0, 0, 0, 1.0, np.zeros(6)]

    def tn(gap):
        z = r + gap
        x = np.array([[0.0, 0, z], [1.0, 0, z]])
        out = K.eval_wire_obstacle(x, x, np.array([[0, 1]]), np.array([r]), np.array([1.0]), np.array([0]),
                                   K.OBST_PLANE, plane, np.zeros(3), GX, GW, eps, 0.5, 0.0, False, 0, 1, 5, NO_KEYS,
                                   NO_TAU, False, g0)
        fi = out[3]
        return float(fi[0, K.FI_TN]) if len(fi) else 0.0

    for g in (-0.2 * g0, -0.7 * g0):
        assert tn(g) == pytest.approx(eps * g * g / (2 * g0), rel=1e-12)
    for g in (-1.5 * g0, -4 * g0):
        assert tn(g) == pytest.approx(eps * (-g - 0.5 * g0), rel=1e-12)
    h = 1e-7 * g0
    assert tn(-g0 + h) == pytest.approx(tn(-g0 - h), abs=3 * eps * h)  # continuous value ...
    slope_in = (tn(-g0 + h) - tn(-g0 + 3 * h)) / (2 * h)
    slope_out = (tn(-g0 - 3 * h) - tn(-g0 - h)) / (2 * h)
    assert slope_in == pytest.approx(eps, rel=1e-4) and slope_out == pytest.approx(eps, rel=1e-4)  # ... and slope
    assert tn(-1e-6 * g0) < 1e-9 * eps * g0  # no jump at first touch


def test_penalty_potential_is_the_integral_of_the_normal_law():
    """d(potential)/d(penetration) = t_n for the exact and the smoothed onset (the penalty energy of the output)."""
    eps, g0 = 100.0, 0.01
    p = np.linspace(-0.005, 0.05, 2001)
    for width, tn in ((0.0, eps * np.maximum(p, 0.0)),
                      (g0, np.where(p < g0, eps * np.maximum(p, 0) ** 2 / (2 * g0), eps * (p - 0.5 * g0)))):
        e = penalty_potential(p, eps, width)
        assert np.all(e[p <= 0] == 0.0)
        de = np.gradient(e, p)
        np.testing.assert_allclose(de[5:-5], tn[5:-5], atol=1e-3 * eps * p.max())
    np.testing.assert_allclose(penalty_potential(0.02, eps), 0.5 * eps * 0.02**2)


@pytest.mark.parametrize("angle_deg", [70.0, 15.0, 3.0])
def test_wire_wire_tangent_with_zone_weights_matches_finite_differences(angle_deg):
    """Node weights that vary along both wires (a crossing next to a pole zone): the weights' change with
    the contact parameters is part of the tangent (leaving it out was a 9 % error in a deployment)."""
    rng = np.random.default_rng(7)
    x, P = _two_wires(angle_deg, rng)
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = P
    xn = x + rng.normal(0, 0.01, x.shape)
    cand = np.array([[i, j] for i in range(len(pn)) for j in range(len(pn)) if pw[i] == 0 and pw[j] == 1])
    node_w = rng.uniform(0.2, 0.8, len(x))

    def fun(X, jac):
        return [K.eval_wire_wire_pieces(X, xn, pn, pc, pw, prad, plen, pprev, pnext, cand, GX, GW, 100.0, 50.0,
                                        0.5, 0.3, False, 0.0, S_LO, S_HI, 2, 4, NO_KEYS, NO_TAU, jac, node_w)]

    err, recs = _fd_error(fun, x)
    assert len(recs[0][4]) > 0
    assert np.all(recs[0][3][:, K.FI_ZONE] < 0.7)
    assert err < 1e-7


def test_wire_wire_forces_scale_with_the_zone_weights_of_the_nodes():
    rng = np.random.default_rng(5)
    x, P = _two_wires(70.0, rng)
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = P
    cand = np.array([[i, j] for i in range(len(pn)) for j in range(len(pn)) if pw[i] == 0 and pw[j] == 1])

    def ev(w):
        return K.eval_wire_wire_pieces(x, x, pn, pc, pw, prad, plen, pprev, pnext, cand, GX, GW, 100.0, 50.0,
                                       0.5, 0.0, False, 0.0, S_LO, S_HI, 2, 4, NO_KEYS, NO_TAU, False, w)

    full = ev(np.ones(len(x)))
    half = ev(np.full(len(x), 0.5))
    none = ev(np.zeros(len(x)))
    assert len(full[0]) > 0
    np.testing.assert_allclose(half[1], 0.25 * full[1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(half[3][:, K.FI_ZONE], 0.25)
    assert np.abs(none[1]).max(initial=0.0) == 0.0


# ------------------------------------------------------ recorded records
RECORDED = Path(__file__).parent / "data" / "contact_kernels_recorded.npz"
RECORD_FIELDS = ("nodes", "R", "J", "finfo", "iinfo", "keys")


def _recorded_wire_wire(angle_deg, bend, mu, stick_only, g0, varying_zone):
    rng = np.random.default_rng(3)
    x, P = _two_wires(angle_deg, rng, n=6, h=0.25, bend=bend)
    pn, pc, pw, po, pper, pprev, pnext, pown, prad, plen = P
    xn = x + rng.normal(0, 0.01, x.shape)
    cand = np.array([[i, j] for i in range(len(pn)) for j in range(len(pn)) if pw[i] == 0 and pw[j] == 1])
    keys = np.array([(s * 2 + 1) * 4 + slot for s in range(len(pn)) for slot in range(4)], dtype=np.int64)
    tau = rng.normal(0, 0.3, (len(keys), 3))
    node_w = rng.uniform(0.2, 1.3, len(x)) if varying_zone else np.ones(len(x))
    return K.eval_wire_wire_pieces(x, xn, pn, pc, pw, prad, plen, pprev, pnext, cand, GX, GW, 100.0, 50.0, 0.5, mu,
                                   stick_only, g0, S_LO, S_HI, 2, 4, keys, tau, True, node_w)


def _recorded_wall(which, mu, g0):
    rng = np.random.default_rng(4)
    x, tris, xn = _wall_case(which, rng)
    cand = np.array([[0, t] for t in range(len(tris))])
    keys = np.array([(0 * 3 + 2) * 5 + 1 + g for g in range(3)], dtype=np.int64)
    tau = rng.normal(0, 0.2, (3, 3))
    return K.eval_wire_wall(x, xn, np.array([[0, 1]]), np.array([0.1]), np.array([1.0]), tris, 0.05, cand, GX, GW,
                            100.0, 0.7, mu, False, 2, 3, 5, keys, tau, True, g0)


def _recorded_obstacle(which, mu, g0):
    otype, prm, x = OBSTACLES[which]
    x = np.asarray(x, float)
    rng = np.random.default_rng(5)
    xn = x + rng.normal(0, 0.01, x.shape)
    keys = np.array([1 + g for g in range(3)], dtype=np.int64)
    tau = rng.normal(0, 0.2, (3, 3))
    return K.eval_wire_obstacle(x, xn, np.array([[0, 1]]), np.array([0.05]), np.array([1.0]), np.array([0]), otype,
                                prm, np.array([0.01, -0.02, 0.005]), GX, GW, 100.0, 0.7, mu, False, 0, 1, 5, keys, tau,
                                True, g0)


RECORDED_CASES = {
    "ww_blend": lambda: _recorded_wire_wire(15.0, 0.4, 0.3, False, 0.05, True),
    "ww_point_stick": lambda: _recorded_wire_wire(70.0, 0.0, 100.0, False, 0.0, False),
    "ww_line_stick_only": lambda: _recorded_wire_wire(3.0, 0.0, 0.0, True, 0.0, True),
    "wall_groove_single": lambda: _recorded_wall("groove", 0.3, 0.0)[0],
    "wall_groove_blended": lambda: _recorded_wall("groove", 0.3, 0.0)[1],
    "wall_edge": lambda: _recorded_wall("edge", 0.3, 0.05)[0],
    "obstacle_catheter_tip": lambda: _recorded_obstacle("catheter-tip", 0.3, 0.05),
    "obstacle_cylinder_stick": lambda: _recorded_obstacle("cylinder", 100.0, 0.0),
}


@pytest.mark.parametrize("case", sorted(RECORDED_CASES))
def test_kernels_reproduce_the_recorded_records(case):
    """Residuals, tangents and record columns of every pair type against those recorded before the kernels
    were split into modules (point, line and blended wire-wire contact, wall face and blended claims,
    obstacles; stick and slip, exact and C1 onset, history and zone weights)."""
    ref = np.load(RECORDED)
    out = RECORDED_CASES[case]()
    assert len(out[0]) > 0
    for name, got in zip(RECORD_FIELDS, out):
        want = ref[f"{case}/{name}"]
        assert got.shape == want.shape, name
        if want.dtype.kind == "f":
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * max(np.abs(want).max(), 1e-300), err_msg=name)
        else:
            np.testing.assert_array_equal(got, want, err_msg=name)


def test_rough_case_friction_fades_with_the_normal_force_as_a_contact_opens():
    """The rough case ``r`` bounds the traction by ROUGH_MU t_n: a contact point that carries a committed stick
    traction and then nearly opens (t_n -> 0) loses its friction with its normal force. The stick-only law keeps
    the committed traction whole down to t_n -> 0 and drops it only at separation: the jump Newton cycled on."""
    eps, kt, g0, r = 100.0, 1.0, 0.01, 0.05
    prm = np.r_[0, 0, 0, 0, 0, 1.0, np.zeros(6)]
    law = friction_case("r").apply(ContactLaw(penalty_line_N_per_mm2=eps, tangential_ratio=kt, smoothing_mm=g0))
    _, _, mu_r, stick_r = law.kernel_parameters()
    assert mu_r == ROUGH_MU and not stick_r and not law.sticks

    def records(x, xn, mu, stick_only, h_keys=NO_KEYS, h_tau=NO_TAU):
        return K.eval_wire_obstacle(x, xn, np.array([[0, 1]]), np.array([r]), np.array([1.0]), np.array([0]),
                                    K.OBST_PLANE, prm, np.zeros(3), GX, GW, eps, kt, mu, stick_only, 0, 1, 5, h_keys,
                                    h_tau, False, g0)

    def at(depth):
        return np.array([[0.0, 0, r - depth], [1.0, 0, r - depth]])

    deep = 0.02
    for mu, stick_only in ((mu_r, stick_r), (0.0, True)):
        # committed: a stick traction built up by a slide at depth 0.02 (t_n = eps (0.02 - g0/2))
        x = at(deep)
        _, _, _, fi, ii, keys = records(x, x - np.array([1e-3, 0, 0]), mu, stick_only)
        assert np.all(ii[:, K.II_STICK] == 1)
        order = np.argsort(keys)
        h_keys, h_tau = keys[order], fi[order, K.FI_TT:K.FI_TT + 3].copy()
        committed = np.linalg.norm(h_tau, axis=1)
        np.testing.assert_allclose(committed, committed.max(), rtol=1e-12)  # every point slid alike
        # then the point rises to 2 um and 0.02 um of overlap, without sliding
        for shallow in (2e-3, 2e-5):
            xs = at(shallow)
            _, _, _, fi, ii, keys = records(xs, xs, mu, stick_only, h_keys, h_tau)
            tn = fi[:, K.FI_TN]
            tt = np.linalg.norm(fi[:, K.FI_TT:K.FI_TT + 3], axis=1)
            np.testing.assert_allclose(tn, eps * shallow ** 2 / (2 * g0), rtol=1e-12)
            if stick_only:
                np.testing.assert_allclose(tt, committed.max(), rtol=1e-9)
            else:
                assert np.all(tt <= mu_r * tn * (1 + 1e-12))
        if stick_only:
            assert np.all(tt > 1e4 * tn)  # the whole committed traction at t_n -> 0
        else:
            assert np.all(tt < 1e-2 * committed.max())  # gone with the normal force
