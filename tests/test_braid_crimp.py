"""The crimped target shape of the braid (meshes/braid_crimp.py) and the path onto it."""

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.meshes.braid_crimp import crimp_path, crimped_shape
from contour_fenicsx.meshes.braid_diagnostics import segment_distance
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

LUMEN_0021 = 0.2667


@pytest.fixture(scope="module")
def quick():
    g = braid_geometry(BraidParameters(wires_per_layer=12, max_element_length_mm=0.4))
    return g, crimped_shape(g, lumen_radius_mm=LUMEN_0021)


def _cell_lengths(x, cells):
    return np.linalg.norm(x[cells[:, 1]] - x[cells[:, 0]], axis=1)


def test_every_wire_point_is_inside_the_lumen(quick):
    g, cs = quick
    r_w = 0.5 * g.params.wire_diameter_mm
    w = cs.x - cs.hub
    z = w @ cs.direction
    rho = np.linalg.norm(w - np.outer(z, cs.direction), axis=1)
    assert np.allclose(rho, cs.rho, atol=1e-12)
    assert rho.max() + r_w < LUMEN_0021
    assert z.min() >= -1e-12 and np.isclose(z.max(), cs.length_mm)
    # a sphere of 7 mm becomes a long thin tube: wire length ~ 25 mm, folded once
    assert 0.45 < cs.length_mm / g.curve_length.mean() < 0.52


def test_wire_lengths_are_kept(quick):
    g, cs = quick
    # compare the cells away from the hub (the merged hub moves the first cells by half the layer spacing)
    inner = (g.vertex_tag[g.cells[:, 0]] != HUB) & (g.vertex_tag[g.cells[:, 1]] != HUB)
    L0 = _cell_lengths(g.x, g.cells)[inner]
    L1 = _cell_lengths(cs.x, g.cells)[inner]
    strain = L1 / L0 - 1.0
    assert np.abs(strain).max() < 0.02
    # whole wires: within 0.5 %
    for w in range(g.params.n_wires):
        m = (g.cell_wire == w) & inner
        assert abs(L1[m[inner]].sum() / L0[m[inner]].sum() - 1.0) < 5e-3


def test_no_two_wires_overlap_outside_the_pole_zones(quick):
    g, cs = quick
    d = g.params.wire_diameter_mm
    free = g.vertex_tag == 0
    c = g.cells[free[g.cells[:, 0]] & free[g.cells[:, 1]]]
    wire = g.wire[c[:, 0]]
    mid = 0.5 * (cs.x[c[:, 0]] + cs.x[c[:, 1]])
    from scipy.spatial import cKDTree

    half = 0.5 * _cell_lengths(cs.x, c).max()
    pairs = cKDTree(mid).query_pairs(2 * half + d, output_type="ndarray")
    pairs = pairs[wire[pairs[:, 0]] != wire[pairs[:, 1]]]
    assert len(pairs) > 1000  # the legs really are packed
    dist, _, _ = segment_distance(cs.x[c[pairs[:, 0], 0]], cs.x[c[pairs[:, 0], 1]], cs.x[c[pairs[:, 1], 0]],
                                  cs.x[c[pairs[:, 1], 1]])
    assert dist.min() >= d + 0.5 * cs.clearance_mm
    # ... while the undeployed legs on a 7 mm sphere are much farther apart than in the tube
    assert cs.clearance_mm > 0


def test_families_ride_on_their_own_cylinders(quick):
    g, cs = quick
    assert cs.cylinders_per_family == 1
    assert len(cs.cylinder_radii_mm) == 4  # 2 layers x (outbound, return)
    assert np.all(np.diff(cs.cylinder_radii_mm) < -g.params.wire_diameter_mm)
    free = g.vertex_tag == 0
    assert np.allclose(cs.rho[free], cs.cylinder_radii_mm[cs.cylinder[free]], atol=1e-9)
    # the outbound and return legs of one wire lie on different cylinders
    w0 = g.wire == 0
    assert set(np.unique(cs.cylinder[w0 & free & (g.f < 0.5)])) != set(np.unique(cs.cylinder[w0 & free & (g.f > 0.5)]))


def test_poles_converge_on_the_axis(quick):
    g, cs = quick
    assert np.all(cs.rho[g.vertex_tag == HUB] < 1e-12)
    dist = g.vertex_tag == DISTAL_POLE
    prox = g.vertex_tag == PROXIMAL_POLE
    assert cs.rho[dist].min() < 1e-3 and cs.rho[prox].min() < 0.1
    assert np.all(cs.z[dist] > cs.z[~dist].max() - 2.0)


def test_braid_that_does_not_fit_is_refused_with_the_numbers():
    g = braid_geometry(BraidParameters(wires_per_layer=36, max_element_length_mm=0.4))
    with pytest.raises(InputError, match=r"does not fit a 0\.533 mm lumen.*larger catheter"):
        crimped_shape(g, lumen_radius_mm=LUMEN_0021)
    cs = crimped_shape(g, lumen_radius_mm=0.3429)  # 0.027" catheter
    assert cs.clearance_mm > 0
    with pytest.raises(InputError, match="lumen_radius_mm"):
        crimped_shape(g, lumen_radius_mm=-1.0)


def test_path_keeps_elements_from_collapsing(quick):
    g, cs = quick
    L0 = _cell_lengths(g.x, g.cells)
    assert np.allclose(crimp_path(g.x, cs.x, 0.0, hub=cs.hub, direction=cs.direction), g.x, atol=1e-12)
    assert np.allclose(crimp_path(g.x, cs.x, 1.0, hub=cs.hub, direction=cs.direction), cs.x, atol=1e-12)
    worst = min(float((_cell_lengths(crimp_path(g.x, cs.x, s, hub=cs.hub, direction=cs.direction), g.cells) / L0).min())
                for s in np.linspace(0.0, 1.0, 11))
    # the cusp at the distal pole turns by 90 degrees and shortens most (measured 0.46 half-way)
    assert worst > 0.4
