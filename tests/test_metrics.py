"""Neck coverage metrics (paper eqs. 16-18) on circles with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.metrics import (
    distance_to_segments,
    neck_coverage,
    point_triangle_distance,
    rim_contact_indicator,
    rim_gaps,
    rim_patches,
    segment_segment_distance,
    segment_triangle_distance,
)


def _circle(n, a=2.0):
    phi = 2 * np.pi * np.arange(n) / n
    return np.c_[a * np.cos(phi), a * np.sin(phi), np.zeros(n)], phi


def test_full_and_no_coverage():
    rim, _ = _circle(100)
    L = 100 * 2 * 2.0 * math.sin(math.pi / 100)
    full = neck_coverage(rim, np.ones(100, bool))
    assert full["eta_cov"] == pytest.approx(1.0) and full["g_max"] == 0.0
    assert full["L_neck"] == pytest.approx(L)
    assert full["A_neck_eq"] == pytest.approx(L**2 / (4 * math.pi))
    assert full["A_contact_eq"] == pytest.approx(full["A_neck_eq"])
    none = neck_coverage(rim, np.zeros(100, bool))
    assert none["eta_cov"] == 0.0 and none["g_max"] == pytest.approx(L) and none["A_contact_eq"] == 0.0


def test_a_whole_rim_is_covered_exactly_once():
    """eta_cov of a fully covered rim is 1.0, not 1 + round-off (a two-rank deployment test met 1.0000000000000002)."""
    rng = np.random.default_rng(7)
    for n in (7, 16, 101):
        phi = np.sort(rng.uniform(0.0, 2 * np.pi, n))
        rim = np.c_[np.cos(phi), np.sin(phi), 0.1 * rng.standard_normal(n)]
        m = neck_coverage(rim, np.ones(n, bool))
        assert m["eta_cov"] == 1.0 and m["g_max"] == 0.0 and m["A_contact_eq"] == m["A_neck_eq"]
        chi = np.ones(n, bool)
        chi[n // 2] = False
        assert 0.0 < neck_coverage(rim, chi)["eta_cov"] < 1.0


def test_gap_that_wraps_across_the_start():
    n = 360
    rim, phi = _circle(n, a=1.0)
    # uncovered for phi in (300 deg, 360) U [0, 40 deg): one 100-degree gap through the start
    # plus a separate 30-degree gap at 150..180
    unc = (phi >= np.radians(300)) | (phi < np.radians(40)) | ((phi >= np.radians(150)) & (phi < np.radians(180)))
    m = neck_coverage(rim, ~unc)
    seg = 2 * math.sin(math.pi / n)
    assert m["g_max"] == pytest.approx(100 * seg, rel=1e-12)
    assert m["eta_cov"] == pytest.approx(1 - 130 / 360, rel=1e-12)


def test_uneven_spacing_uses_arc_length():
    # a square rim with points bunched on one side: weights follow arc length, not counts
    sq = np.array([[0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [0.75, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    chi = np.array([1, 1, 1, 1, 1, 0, 0], bool)
    m = neck_coverage(sq, chi)
    # covered weight: points 0..4; w0 = (0.25 + 1)/2 (neighbours: segment 6->0 has length 1)
    w = np.array([0.625, 0.25, 0.25, 0.25, 0.625, 1.0, 1.0])
    assert m["L_neck"] == pytest.approx(4.0)
    assert m["eta_cov"] == pytest.approx(w[:5].sum() / 4.0)
    assert m["g_max"] == pytest.approx(2.0)


def test_bad_input():
    rim, _ = _circle(10)
    with pytest.raises(InputError, match="one entry per rim point"):
        neck_coverage(rim, np.ones(9, bool))
    with pytest.raises(InputError, match="closed polyline"):
        neck_coverage(rim[:, :2], np.ones(10, bool))


def test_rim_contact_indicator_uses_the_gap_convention():
    rim, phi = _circle(72, a=2.0)
    # one straight wire along y at x = 2 + offset: touches the rim near phi = 0 only
    r, t = 0.015, 0.5
    off = r + t / 2 + 0.001
    a = np.array([[2.0 + off, -0.5, 0.0]])
    b = np.array([[2.0 + off, 0.5, 0.0]])
    chi = rim_contact_indicator(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, tolerance_mm=0.002)
    assert chi[0] and not chi[36]
    chi0 = rim_contact_indicator(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, tolerance_mm=0.0)
    assert not chi0[0]  # gap 0.001 > tolerance 0
    d = distance_to_segments(rim[:1], a, b)
    assert d[0] == pytest.approx(off)


def test_point_triangle_distance_against_a_dense_sampling_of_the_triangle():
    rng = np.random.default_rng(3)
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 0.8, 0.0]])
    # known cases: above the interior, beside an edge (in the plane), beyond a corner
    p = np.array([[0.3, 0.3, 0.5], [0.5, -0.4, 0.0], [1.3, -0.4, 0.3]])
    d = point_triangle_distance(p, np.broadcast_to(tri, (3, 3, 3)))
    np.testing.assert_allclose(d, [0.5, 0.4, math.sqrt(0.3**2 + 0.4**2 + 0.3**2)], rtol=1e-12)
    # random points against the nearest of many points of the triangle
    u, v = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401))
    keep = u + v <= 1.0
    grid = tri[0] + u[keep][:, None] * (tri[1] - tri[0]) + v[keep][:, None] * (tri[2] - tri[0])
    q = rng.uniform(-1.0, 2.0, size=(40, 3))
    tris = rng.uniform(-1.0, 1.0, size=(40, 3, 3))
    tris[:20] = tri
    d = point_triangle_distance(q, tris)
    for k in range(20):
        brute = np.linalg.norm(grid - q[k], axis=1).min()
        assert d[k] <= brute + 1e-12 and brute - d[k] < 4e-3  # the grid's spacing bounds its error
    for k in range(20, 40):  # and the distance is attained: no point of the triangle is closer
        t = tris[k]
        g = t[0] + u[keep][:, None] * (t[1] - t[0]) + v[keep][:, None] * (t[2] - t[0])
        brute = np.linalg.norm(g - q[k], axis=1).min()
        assert d[k] <= brute + 1e-12 and brute - d[k] < 1e-2


def _planar_annulus(n, r_in=1.5, a=2.0, r_out=2.5):
    """Three rings of n vertices in the plane z = 0 (the middle one the rim), triangulated."""
    phi = 2 * np.pi * np.arange(n) / n
    ring = lambda R: np.c_[R * np.cos(phi), R * np.sin(phi), np.zeros(n)]  # noqa: E731
    pts = np.vstack([ring(r_in), ring(a), ring(r_out)])
    tris = []
    for band in (0, 1):
        for i in range(n):
            j = (i + 1) % n
            lo, hi = band * n, (band + 1) * n
            tris += [[lo + i, lo + j, hi + i], [lo + j, hi + j, hi + i]]
    return pts, np.array(tris), np.arange(n, 2 * n)


def test_rim_patches_are_the_triangles_around_each_rim_vertex():
    pts, tri, rim = _planar_annulus(12)
    patches = rim_patches(tri, rim)
    assert len(patches) == 12
    for v, t in zip(rim, patches):
        assert np.all(np.any(tri[t] == v, axis=1))  # every patch triangle has the vertex
        assert len(t) == np.count_nonzero(np.any(tri == v, axis=1)) == 6  # and all of them are there
    with pytest.raises(InputError, match="belong to no wall triangle"):
        rim_patches(tri, np.array([99]))


def test_a_wire_in_a_pore_of_the_rim_touches_its_patches_and_not_its_points():
    """A wire lies on the wall across the rim midway between two rim vertices: the point criterion misses it
    (the rim vertices are 0.26 mm beside it), the two vertices' patches have it at its true gap."""
    n = 24
    pts, tri, rim_ids = _planar_annulus(n)
    rim = pts[rim_ids]
    patches = [pts[tri[t]] for t in rim_patches(tri, rim_ids)]
    r, t, delta = 0.015, 0.05, 0.001
    phi = np.pi / n  # between rim vertices 0 and 1
    e = np.array([np.cos(phi), np.sin(phi), 0.0])
    z = np.array([0.0, 0.0, r + t / 2 + delta])
    a, b = (1.8 * e + z)[None], (2.2 * e + z)[None]
    g = rim_gaps(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, patches=patches)
    g_point = rim_gaps(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t)
    np.testing.assert_allclose(g[:2], delta, atol=1e-12)  # parallel to the wall: every sample at the same height
    assert np.all(g[2:-1] > 0.1) and np.all(g <= g_point + 1e-12)
    assert np.all(g_point > 0.2)
    chi = rim_contact_indicator(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, tolerance_mm=0.002, patches=patches)
    assert chi.tolist() == [True, True] + [False] * (n - 2)
    assert not np.any(rim_contact_indicator(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, tolerance_mm=0.002))
    cov = neck_coverage(rim, chi)
    assert cov["eta_cov"] == pytest.approx(2 / n)
    with pytest.raises(InputError, match="one entry per rim point"):
        rim_gaps(rim, a, b, wire_radius_mm=r, wall_thickness_mm=t, patches=patches[:-1])


def _dense(a, b, k=801):
    s = np.linspace(0.0, 1.0, k)[:, None]
    return a + s * (b - a)


def test_segment_distances_against_dense_samplings():
    """Segment-segment and segment-triangle distances: never above the nearest pair of dense samples, and no
    further below it than the samples' spacing allows; zero where a segment crosses the triangle."""
    rng = np.random.default_rng(11)
    u, v = np.meshgrid(np.linspace(0, 1, 121), np.linspace(0, 1, 121))
    keep = u + v <= 1.0
    for trial in range(30):
        p1, q1, p2, q2 = rng.uniform(-1.0, 1.0, size=(4, 3))
        if trial == 0:
            q2 = p2 + 0.5 * (q1 - p1)  # parallel
        if trial == 1:
            q2 = p2.copy()  # a point
        d = segment_segment_distance(p1[None], q1[None], p2[None], q2[None])[0]
        S1, S2 = _dense(p1, q1), _dense(p2, q2)
        brute = np.min(np.linalg.norm(S1[:, None] - S2[None], axis=2))
        assert d <= brute + 1e-12 and brute - d < 4e-3
        tri = rng.uniform(-1.0, 1.0, size=(3, 3))
        g = tri[0] + u[keep][:, None] * (tri[1] - tri[0]) + v[keep][:, None] * (tri[2] - tri[0])
        dt = segment_triangle_distance(p1[None], q1[None], tri[None])[0]
        brute = np.min(np.linalg.norm(S1[::8, None] - g[None], axis=2))
        assert dt <= brute + 1e-12 and brute - dt < 4e-2  # (the grid of the triangle: up to 0.024 apart)
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    through = segment_triangle_distance(np.array([[0.2, 0.2, -1.0]]), np.array([[0.3, 0.2, 1.0]]), tri[None])
    beside = segment_triangle_distance(np.array([[0.8, 0.8, -1.0]]), np.array([[0.8, 0.8, 1.0]]), tri[None])
    assert through[0] == 0.0 and beside[0] == pytest.approx(0.3 * math.sqrt(2.0), rel=1e-12)
    # a wire descending steeply onto the wall: the exact gap, not a sampled one
    pts, tris, rim_ids = _planar_annulus(24)
    patches = [pts[tris[t]] for t in rim_patches(tris, rim_ids)]
    r, t = 0.015, 0.05
    a = np.array([[2.0, 0.0, r + t / 2 + 0.0123]])
    b = np.array([[2.3, 0.0, r + t / 2 + 0.0123 + 1.0]])
    g = rim_gaps(pts[rim_ids], a, b, wire_radius_mm=r, wall_thickness_mm=t, patches=patches)
    assert g[0] == pytest.approx(0.0123, abs=1e-12)
