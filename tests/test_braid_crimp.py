"""The crimped target shape of the braid (meshes/braid_crimp.py) and the path onto it."""

import math
import re

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.meshes.braid_crimp import crimp_path, crimped_shape
from contour_fenicsx.meshes.braid_diagnostics import segment_distance
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

LUMEN_0021 = 0.2667
LUMEN_0027 = 0.3429


@pytest.fixture(scope="module")
def quick():
    g = braid_geometry(BraidParameters(wires_per_layer=12, max_element_length_mm=0.4))
    return g, crimped_shape(g, lumen_radius_mm=LUMEN_0021)


@pytest.fixture(scope="module")
def full():
    """The paper's device, 2 x 72 wires of 30 um, in a 0.027" lumen (the helical families do not fit it)."""
    g = braid_geometry(BraidParameters(wires_per_layer=72, max_element_length_mm=0.3))
    return g, crimped_shape(g, lumen_radius_mm=LUMEN_0027)


def _cell_lengths(x, cells):
    return np.linalg.norm(x[cells[:, 1]] - x[cells[:, 0]], axis=1)


def _axial_and_radial(cs):
    w = cs.x - cs.hub
    z = w @ cs.direction
    return z, np.linalg.norm(w - np.outer(z, cs.direction), axis=1)


def _azimuth(cs, x):
    """Azimuth about the crimp axis (``direction`` is -y: measured in the x-z plane)."""
    w = x - cs.hub
    return np.arctan2(w[:, 2], w[:, 0])


def _wrap(a):
    return np.mod(a + math.pi, 2 * math.pi) - math.pi


def _leg(g):
    """Leg of every vertex: 2 wire + (0 outbound, 1 return)."""
    return 2 * g.wire + (g.f > 0.5)


def _assert_inside_the_lumen(g, cs, lumen):
    r_w = 0.5 * g.params.wire_diameter_mm
    z, rho = _axial_and_radial(cs)
    assert np.allclose(rho, cs.rho, atol=1e-12)
    assert rho.max() + r_w < lumen
    assert z.min() >= -1e-12 and np.isclose(z.max(), cs.length_mm)
    # a sphere of 7 mm becomes a long thin tube: wire length ~ 25 mm, folded once
    assert 0.45 < cs.length_mm / g.curve_length.mean() < 0.52


def _assert_wire_lengths_kept(g, cs):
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


def _assert_poles_converge(g, cs):
    assert np.all(cs.rho[g.vertex_tag == HUB] < 1e-12)
    dist = g.vertex_tag == DISTAL_POLE
    prox = g.vertex_tag == PROXIMAL_POLE
    assert cs.rho[dist].min() < 1e-3 and cs.rho[prox].min() < 0.1
    assert np.all(cs.z[dist] > cs.z[~dist].max() - 2.0)


def _worst_length_ratio_on_the_path(g, cs):
    L0 = _cell_lengths(g.x, g.cells)
    assert np.allclose(crimp_path(g.x, cs.x, 0.0, hub=cs.hub, direction=cs.direction), g.x, atol=1e-12)
    assert np.allclose(crimp_path(g.x, cs.x, 1.0, hub=cs.hub, direction=cs.direction), cs.x, atol=1e-12)
    return min(float((_cell_lengths(crimp_path(g.x, cs.x, s, hub=cs.hub, direction=cs.direction), g.cells) / L0).min())
               for s in np.linspace(0.0, 1.0, 11))


def test_every_wire_point_is_inside_the_lumen(quick):
    g, cs = quick
    _assert_inside_the_lumen(g, cs, LUMEN_0021)


def test_wire_lengths_are_kept(quick):
    _assert_wire_lengths_kept(*quick)


def _free_cells(g):
    """(wire diameter, the cells with both vertices outside the pole zones, the wire of each)."""
    free = g.vertex_tag == 0
    c = g.cells[free[g.cells[:, 0]] & free[g.cells[:, 1]]]
    return g.params.wire_diameter_mm, c, g.wire[c[:, 0]]


def test_no_two_wires_overlap_outside_the_pole_zones(quick):
    g, cs = quick
    d, c, wire = _free_cells(g)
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
    _assert_poles_converge(*quick)


def test_braid_that_does_not_fit_is_refused_with_the_numbers():
    g = braid_geometry(BraidParameters(wires_per_layer=36, max_element_length_mm=0.4))
    # its helical families do not fit the 0.021" lumen; its 144 axial legs do (5 rings of the 7 that fit hold
    # 174), so "auto" no longer refuses it: the refusal under "auto" is tested with the full braid below
    with pytest.raises(InputError, match=r"does not fit a 0\.533 mm lumen.*larger catheter.*packing='axial'"):
        crimped_shape(g, lumen_radius_mm=LUMEN_0021, packing="helical")
    assert crimped_shape(g, lumen_radius_mm=LUMEN_0021).packing == "axial"
    cs = crimped_shape(g, lumen_radius_mm=LUMEN_0027)  # 0.027" catheter
    assert cs.packing == "helical" and cs.clearance_mm > 0
    with pytest.raises(InputError, match="lumen_radius_mm"):
        crimped_shape(g, lumen_radius_mm=-1.0)


def test_path_keeps_elements_from_collapsing(quick):
    g, cs = quick
    worst = _worst_length_ratio_on_the_path(g, cs)
    # the cusp at the distal pole turns by 90 degrees and shortens most (measured 0.46 half-way)
    assert worst > 0.4


# --------------------------------------------------------------------------
# The axial packing: the full device (2 x 72 wires) in a 0.027" lumen
# --------------------------------------------------------------------------

def test_auto_packs_helically_when_the_families_fit_else_axially(quick, full):
    assert quick[1].packing == "helical"
    g, cs = full
    assert cs.packing == "axial" and cs.cylinders_per_family == 0
    assert crimped_shape(g, lumen_radius_mm=LUMEN_0027, packing="axial").packing == "axial"
    d, gap = g.params.wire_diameter_mm, 0.005
    k = np.arange(len(cs.cylinder_radii_mm))
    assert np.allclose(cs.cylinder_radii_mm, LUMEN_0027 - 0.5 * d - gap - k * (d + gap), atol=1e-12)
    # every leg on one ring; the rings used, outermost first, are the fewest that hold all 2 x 2 x 72 legs, and
    # each holds about its share of the capacity (chord >= d + gap)
    leg = _leg(g)
    free = g.vertex_tag == 0
    ring_of_leg = np.full(2 * g.params.n_wires, -1)
    for l in range(2 * g.params.n_wires):
        rings = np.unique(cs.cylinder[free & (leg == l)])
        assert len(rings) == 1
        ring_of_leg[l] = rings[0]
    count = np.bincount(ring_of_leg, minlength=len(k))
    cap = np.floor(math.pi / np.arcsin((d + gap) / (2 * cs.cylinder_radii_mm)) + 1e-9)
    assert count.sum() == 288 and np.all(count <= cap) and cap[:-1].sum() < 288
    assert np.all(np.abs(count - 288 * cap / cap.sum()) <= 1.0)
    # the families share the rings: the outer ring holds legs of both layers, outbound and return
    fam = 2 * (np.arange(2 * g.params.n_wires) // 2 // g.params.wires_per_layer) + np.arange(2 * g.params.n_wires) % 2
    assert set(fam[ring_of_leg == 0]) == {0, 1, 2, 3}


def test_full_braid_is_inside_the_lumen(full):
    g, cs = full
    _assert_inside_the_lumen(g, cs, LUMEN_0027)
    assert np.isclose(cs.clearance_mm, 0.005, atol=1e-12)  # the gap to the lumen and between rings


def test_full_braid_keeps_wire_lengths(full):
    # measured: cells within 1.4 % (the pole zones; 1.0 % outside them, where the two legs of a wire, on rings
    # of different radius, are brought to one tip), whole wires within 0.05 %
    _assert_wire_lengths_kept(*full)


def test_no_two_wires_of_the_full_braid_overlap_outside_the_pole_zones(full):
    g, cs = full
    from scipy.spatial import cKDTree

    d, c, wire = _free_cells(g)
    a, b = cs.x[c[:, 0]], cs.x[c[:, 1]]
    mid = 0.5 * (a + b) - cs.hub
    # two cells closer than D have midpoints within D + h_i + h_j, axially and across, with h the cells' half
    # extents; with the axial coordinate scaled by (D + 2 h_across) / (D + 2 h_axial) a ball of radius
    # sqrt(2) (D + 2 h_across) about each midpoint holds every such neighbour (the legs are long and thin)
    D = d + cs.clearance_mm
    e = b - a
    h_ax = 0.5 * float(np.abs(e @ cs.direction).max())
    h_across = 0.5 * float(np.linalg.norm(e - np.outer(e @ cs.direction, cs.direction), axis=1).max())
    za = mid @ cs.direction
    scale = (D + 2 * h_across) / (D + 2 * h_ax)
    pts = mid + np.outer((scale - 1.0) * za, cs.direction)
    pairs = cKDTree(pts).query_pairs(math.sqrt(2.0) * (D + 2 * h_across), output_type="ndarray")
    pairs = pairs[wire[pairs[:, 0]] != wire[pairs[:, 1]]]
    dist, _, _ = segment_distance(a[pairs[:, 0]], b[pairs[:, 0]], a[pairs[:, 1]], b[pairs[:, 1]])
    assert dist.min() >= d + 0.5 * cs.clearance_mm
    # the legs really are packed: many neighbours within d + 2 gap, the closest at the ring spacing d + gap
    assert np.count_nonzero(dist < d + 2 * cs.clearance_mm) > 10000
    assert dist.min() < d + 1.5 * cs.clearance_mm


def test_axial_legs_are_straight_on_their_rings_with_little_azimuth_shift(full):
    g, cs = full
    free = g.vertex_tag == 0
    assert np.allclose(cs.rho[free], cs.cylinder_radii_mm[cs.cylinder[free]], atol=1e-12)
    leg = _leg(g)
    psi = _azimuth(cs, cs.x)
    shift = []
    for l in range(2 * g.params.n_wires):
        sel = free & (leg == l)
        p = np.unwrap(psi[sel])
        assert p.max() - p.min() < 1e-9  # constant azimuth: a straight line parallel to the axis
        zl = cs.z[sel]
        assert np.all(np.diff(zl) > 0) if l % 2 == 0 else np.all(np.diff(zl) < 0)
        natural = float(g.params.wire_phase(l // 2)) + (0.5 if l % 2 == 0 else 1.5) * math.pi  # eq. 1 at mid-leg
        shift.append(float(_wrap(p[0] - natural)))
    shift = np.abs(shift)
    # the slots are paired with the legs in order of azimuth: measured mean 0.017 rad (the slot width 2 pi / 288
    # is 0.022 rad), largest 0.066 rad
    assert shift.mean() < 0.025 and shift.max() < 0.1


def test_poles_of_the_full_braid_converge_on_the_axis(full):
    _assert_poles_converge(*full)


def test_path_of_the_full_braid_keeps_elements_from_collapsing(full):
    g, cs = full
    worst = _worst_length_ratio_on_the_path(g, cs)
    # measured 0.345 half-way, at the edge of the distal pole zone, where the undeployed cells run back towards
    # the hub (the concave distal end) and the crimped ones forward
    assert worst > 0.3
    # the azimuth goes the short way, which is the continuous way: away from the axis no vertex turns by more
    # than 1.5 rad (measured 1.47 at the proximal zone edge), and half-way it has turned half of it
    x_half = crimp_path(g.x, cs.x, 0.5, hub=cs.hub, direction=cs.direction)
    p0, p1, ph = _azimuth(cs, g.x), _azimuth(cs, cs.x), _azimuth(cs, x_half)
    away = (_axial_and_radial(cs)[1] > 0.05) & (np.linalg.norm((g.x - cs.hub)[:, [0, 2]], axis=1) > 0.05)
    turn = _wrap(p1 - p0)[away]
    assert np.abs(turn).max() < 1.5
    assert np.allclose(_wrap(ph - p0)[away], 0.5 * turn, atol=1e-9)


def test_full_braid_is_refused_at_0021_with_the_numbers(full):
    g, _ = full
    with pytest.raises(InputError, match=r"does not fit a 0\.533 mm lumen: 2 x 72 wires of 30 um need 288 legs.*"
                                         r"helical families .* do not fit.*hold only 175: 288 legs need a lumen "
                                         r"radius of at least 0\.\d+ mm.*larger catheter") as info:
        crimped_shape(g, lumen_radius_mm=LUMEN_0021)
    need = float(re.search(r"lumen radius of at least (0\.\d+) mm", str(info.value)).group(1))
    # the radius it names is the smallest that fits (to its 4 digits)
    assert LUMEN_0021 < need < LUMEN_0027
    assert crimped_shape(g, lumen_radius_mm=need + 1e-4).packing == "axial"
    with pytest.raises(InputError, match="does not fit"):
        crimped_shape(g, lumen_radius_mm=need - 1e-4)


def test_full_braid_is_refused_helically_at_0027(full):
    g, _ = full
    with pytest.raises(InputError, match=r"does not fit a 0\.686 mm lumen: 2 x 72 wires .* 4 families of 72 .*"
                                         r"packing='axial'"):
        crimped_shape(g, lumen_radius_mm=LUMEN_0027, packing="helical")


def test_bad_packing_name_is_refused(quick):
    g, _ = quick
    for bad in ("spiral", None, "Axial"):
        with pytest.raises(InputError, match=r"packing must be one of \('auto', 'helical', 'axial'\)"):
            crimped_shape(g, lumen_radius_mm=LUMEN_0021, packing=bad)
