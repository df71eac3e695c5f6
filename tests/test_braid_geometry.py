"""The discretized braid (numpy): poles, tags, node placement, symmetry, crossings, clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx.meshes import braid_laws as laws
from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics, segment_distance
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import braid_geometry, theoretical_crossings
from contour_fenicsx.meshes.transform import RigidTransform
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE


@pytest.fixture(scope="module")
def full():
    """The default 2 x 72 device and its diagnostics (about 3 s)."""
    g = braid_geometry(BraidParameters())
    return g, braid_diagnostics(g)


@pytest.fixture(scope="module")
def small():
    g = braid_geometry(BraidParameters(wires_per_layer=8))
    return g, braid_diagnostics(g)


def test_full_device_crossings_outside_the_pole_zones_match_theory(full):
    g, d = full
    N = 72
    theory = theoretical_crossings(g.params)
    assert theory["per_layer"] == N * (N - 1) == 5112
    for layer in d.crossings_per_layer:
        assert layer["outside_pole_zones"] == theory["outside_pole_zones"]
        # inside the zones the crossings crowd towards the poles faster than the mesh resolves them
        assert 0 < layer["inside_pole_zones"] <= theory["inside_pole_zones"]
    # every ordered pair of distinct wires of a layer crosses once outside the zones at most
    pairs = d.crossing_wires[(d.crossing_polar_angle > math.radians(15))
                             & (d.crossing_polar_angle < math.radians(160))]
    assert np.all(pairs[:, 0] // N == pairs[:, 1] // N) and np.all(pairs[:, 0] != pairs[:, 1])


def test_small_braid_finds_all_n_times_n_minus_one_crossings(small):
    g, d = small
    theory = theoretical_crossings(g.params)
    for layer in d.crossings_per_layer:
        assert layer["total"] == 8 * 7
        assert layer["outside_pole_zones"] == theory["outside_pole_zones"]
        assert layer["inside_pole_zones"] == theory["inside_pole_zones"]


def test_default_device_keeps_the_clearance_on_the_discretized_wires(full):
    g, d = full
    wd = g.params.wire_diameter_mm
    assert d.n_interpenetrating_crossings == 0
    assert d.n_interpenetrating_segment_pairs == 0
    assert d.min_clearance_mm >= 0.0
    assert d.min_crossing_distance_mm >= wd  # crossing centrelines at least d apart
    assert d.min_clearance_between_layers_mm > 0.0  # the layers do not interpenetrate
    assert g.n_cells < 30000  # the crossing placement stays near the beam budget


def test_without_the_over_under_offset_crossing_wires_intersect():
    p = BraidParameters(wires_per_layer=12, over_under=False)
    d = braid_diagnostics(braid_geometry(p))
    assert d.min_clearance_mm < 0.0
    assert d.min_crossing_distance_mm < 1e-3 * p.wire_diameter_mm
    assert d.n_interpenetrating_crossings == 2 * theoretical_crossings(p)["outside_pole_zones"]


def test_poles_hub_ends_and_tags(small):
    g, _ = small
    p = g.params
    off = g.vertex_offsets
    for w in range(p.n_wires):
        layer = w // p.wires_per_layer
        first, last = off[w], off[w + 1] - 1
        assert g.f[first] == 0.0 and g.f[last] == 1.0 and np.all(np.diff(g.f[first:last + 1]) > 0)
        np.testing.assert_allclose(g.x[[first, last]], [g.proximal_pole[layer]] * 2, atol=1e-12)
        assert g.vertex_tag[first] == g.vertex_tag[last] == HUB
        pole = first + int(np.flatnonzero(g.f[first:last + 1] == 0.5)[0])
        np.testing.assert_allclose(g.x[pole], g.distal_pole[layer], atol=1e-12)
    np.testing.assert_allclose(g.proximal_pole[:, [0, 2]], 0.0)
    assert np.all(g.proximal_pole[:, 1] > 0) and np.all(g.distal_pole[:, 1] < 0)  # axis +y, hub at +y
    assert np.count_nonzero(g.vertex_tag == HUB) == 2 * p.n_wires
    th = g.polar_angle_of_points(g.x)
    z = p.zones
    assert np.all(th[g.vertex_tag == DISTAL_POLE] > math.pi - z["distal_half_angle"])
    assert np.all(th[g.vertex_tag == PROXIMAL_POLE] < z["proximal_half_angle"])
    untagged = g.vertex_tag == 0
    assert np.all((th[untagged] >= z["proximal_half_angle"]) & (th[untagged] <= math.pi - z["distal_half_angle"]))


def test_nodes_sit_on_every_crossing_outside_the_pole_zones(small):
    g, _ = small
    p = g.params
    N = p.wires_per_layer
    z = p.zones
    k = np.arange(1, 2 * N)
    gc = k / (2.0 * N)
    th = laws.polar_angle(gc)
    outside = (th >= z["proximal_half_angle"]) & (th <= math.pi - z["distal_half_angle"])
    for w in (0, 5, N + 3):
        sl = slice(g.vertex_offsets[w], g.vertex_offsets[w + 1])
        gv = laws.reparametrization(g.f[sl], phase=float(p.wire_phase(w)), law=p.law(w // N), weave=p.weave(),
                                  zones=z)
        gap = np.min(np.abs(gv[None, :] - gc[outside, None]), axis=1)
        assert np.all(gap < 1e-12)
        # and the over/under offset is at its extremum there, alternating in sign
        o = g.offset[sl][np.argmin(np.abs(gv[None, :] - gc[outside, None]), axis=1)]
        sign = np.sign(0.5 - gc[outside]) * (-1.0) ** k[outside]
        np.testing.assert_allclose(o, sign * p.over_under_amplitude, atol=1e-15)


@pytest.mark.parametrize("weave", [0.0, 0.03])
def test_n_fold_symmetry_about_the_axis(weave):
    p = BraidParameters(wires_per_layer=8, weave_amplitude_mm=weave)
    g = braid_geometry(p)
    N = p.wires_per_layer
    # psi -> psi + 2 pi / N is a rotation by -2 pi / N about +y (right-handed)
    T = RigidTransform.about_axis(laws.AXIS, -2 * math.pi / N)
    off = g.vertex_offsets
    tol = 1e-12 if weave == 0.0 else 0.01 * p.wire_diameter_mm  # the weave shift is O(kappa A_w^2) off
    for layer in range(p.layers):
        for k in range(N):
            w0, w1 = layer * N + k, layer * N + (k + 1) % N
            x0, x1 = g.x[off[w0]:off[w0 + 1]], g.x[off[w1]:off[w1 + 1]]
            assert x0.shape == x1.shape
            assert np.max(np.abs(T.apply(x0) - x1)) < tol


def test_reference_normals_and_tangents(small):
    g, _ = small
    np.testing.assert_allclose(np.linalg.norm(g.normal, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g.tangent, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", g.normal, g.tangent), 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", g.normal, g.x - g.centre) > 0)  # outward
    chord = g.x[g.cells[:, 1]] - g.x[g.cells[:, 0]]
    assert np.all(np.einsum("ij,ij->i", chord, g.tangent[g.cells[:, 0]]) > 0)  # cells run along +f


def test_uniform_placement():
    p = BraidParameters(wires_per_layer=8, elements_per_wire=40)
    g = braid_geometry(p)
    assert g.n_cells == 40 * p.n_wires and p.node_placement == "uniform"
    L = np.linalg.norm(g.x[g.cells[:, 1]] - g.x[g.cells[:, 0]], axis=1).reshape(p.n_wires, 40)
    assert np.all(L.max(axis=1) / L.min(axis=1) < 1.1)
    assert np.count_nonzero(g.f == 0.5) == p.n_wires  # every wire still passes through the distal pole


def test_rigid_transform_of_the_geometry(small):
    g, _ = small
    T = RigidTransform.aligning(laws.AXIS, [0.0, 0.0, 1.0], translation=[10.0, -2.0, 3.0])
    h = g.transformed(T)
    np.testing.assert_allclose(h.axis, [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(h.centre, [10.0, -2.0, 3.0])
    np.testing.assert_allclose(h.proximal_pole, T.apply(g.proximal_pole))
    np.testing.assert_allclose(h.polar_angle_of_points(h.x), g.polar_angle_of_points(g.x), atol=1e-12)
    d0, d1 = braid_diagnostics(g), braid_diagnostics(h)
    assert d1.total_wire_length_mm == pytest.approx(d0.total_wire_length_mm, rel=1e-12)
    assert d1.crossings_per_layer == d0.crossings_per_layer
    assert d1.min_clearance_mm == pytest.approx(d0.min_clearance_mm, abs=1e-12)


def test_segment_distance_cases():
    p0 = np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    p1 = np.array([[1.0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]])
    q0 = np.array([[0.5, -1, 0.3], [2, 0, 0], [0, 1, 0], [-1, 0, 1]])
    q1 = np.array([[0.5, 1, 0.3], [3, 0, 0], [1, 1, 0], [-2, 0, 1]])
    d, s, t = segment_distance(p0, p1, q0, q1)
    np.testing.assert_allclose(d, [0.3, 1.0, 1.0, math.sqrt(2)])
    np.testing.assert_allclose(s[:2], [0.5, 1.0])
    np.testing.assert_allclose(t[:2], [0.5, 0.0])
