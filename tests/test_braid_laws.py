"""The braid laws of the paper (eqs. 1-5), the over/under offset, parameters and transforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes import braid_laws as laws
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.transform import RigidTransform

# a generic law (not symmetric about f = 1/2, so that t is defined at the distal pole)
LAW = dict(R=3.0, A_r=0.4, W_r=1.3, p_r=1.7)
PHASE = 0.37
WEAVE = dict(A_w=0.05, W_w=2.5, p_w=1.5)
SQ2 = math.sqrt(0.5)


def r_of(f):
    """eq. 2 written out by hand."""
    return LAW["R"] + math.sin(math.pi * f) * LAW["A_r"] * math.sin(2 * math.pi * LAW["W_r"] * f ** LAW["p_r"])


@pytest.mark.parametrize(
    "f, theta",
    [(0.0, 0.0), (1.0 / 6.0, math.pi / 2), (0.25, math.pi * SQ2), (0.5, math.pi), (1.0, 0.0)],
    ids=["proximal pole", "equator", "f=1/4", "distal pole", "end"],
)
def test_polar_and_azimuth_laws(f, theta):
    assert laws.polar_angle(f) == pytest.approx(theta, abs=1e-14)
    assert laws.azimuth(f, phase=PHASE) == pytest.approx(2 * math.pi * f + PHASE, abs=1e-14)


@pytest.mark.parametrize("f", [0.0, 1.0 / 6.0, 0.25, 0.5, 1.0])
def test_radial_law(f):
    assert laws.radius(f, **LAW) == pytest.approx(r_of(f), abs=1e-14)
    assert laws.radius(0.0, **LAW) == LAW["R"]


def test_base_centerline_at_chosen_f():
    c = lambda f: laws.base_centerline(f, phase=PHASE, **LAW)  # noqa: E731
    np.testing.assert_allclose(c(0.0), [0.0, LAW["R"], 0.0], atol=1e-14)  # proximal pole, +y
    np.testing.assert_allclose(c(0.5), [0.0, -r_of(0.5), 0.0], atol=1e-14)  # distal pole, -y
    np.testing.assert_allclose(c(1.0), [0.0, LAW["R"], 0.0], atol=1e-13)  # back at the hub
    psi = math.pi / 3 + PHASE  # equator f = 1/6
    np.testing.assert_allclose(c(1 / 6), r_of(1 / 6) * np.array([math.cos(psi), 0.0, math.sin(psi)]), atol=1e-14)
    th, psi = math.pi * SQ2, math.pi / 2 + PHASE
    expected = r_of(0.25) * np.array([math.sin(th) * math.cos(psi), math.cos(th), math.sin(th) * math.sin(psi)])
    np.testing.assert_allclose(c(0.25), expected, atol=1e-14)


def test_unit_tangent_is_unit_and_matches_finite_differences():
    f = np.linspace(0.0, 1.0, 401)
    t = laws.unit_tangent(f, phase=PHASE, **LAW)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
    h = 1e-6
    fi = f[1:-1]
    d = (laws.base_centerline(fi + h, phase=PHASE, **LAW) - laws.base_centerline(fi - h, phase=PHASE, **LAW)) / (2 * h)
    np.testing.assert_allclose(t[1:-1], d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-7)
    # at the hub the wire leaves horizontally towards its own azimuth
    np.testing.assert_allclose(t[0], [math.cos(PHASE), 0.0, math.sin(PHASE)], atol=1e-12)


def test_tangent_at_a_symmetric_distal_cusp_is_the_limit_from_above():
    law = dict(R=3.0, A_r=0.75, W_r=1.5, p_r=1.0)  # r(f) = r(1 - f): dc/df = 0 at f = 1/2
    assert np.linalg.norm(laws.base_centerline_derivative(0.5, phase=PHASE, **law)) < 1e-12
    t_pole = laws.unit_tangent(0.5, phase=PHASE, **law)
    t_above = laws.unit_tangent(0.5 + 1e-7, phase=PHASE, **law)
    t_below = laws.unit_tangent(0.5 - 1e-7, phase=PHASE, **law)
    np.testing.assert_allclose(t_pole, t_above, atol=1e-5)
    np.testing.assert_allclose(t_below, -t_above, atol=1e-5)  # the tangent reverses: a cusp


@pytest.mark.parametrize("f", [0.0, 1.0 / 6.0, 0.25, 0.5, 0.8, 1.0])
def test_weave_term_moves_points_along_the_tangent_by_its_amplitude(f):
    x = laws.weave_centerline(f, phase=PHASE, **LAW, **WEAVE)
    c = laws.base_centerline(f, phase=PHASE, **LAW)
    t = laws.unit_tangent(f, phase=PHASE, **LAW)
    w = math.sin(math.pi * f) ** WEAVE["p_w"] * WEAVE["A_w"] * math.sin(2 * math.pi * WEAVE["W_w"] * f + PHASE)
    assert laws.weave_shift(f, phase=PHASE, **WEAVE) == pytest.approx(w, abs=1e-15)
    np.testing.assert_allclose(x - c, w * t, atol=1e-15)
    assert np.linalg.norm(x - c) == pytest.approx(abs(w), abs=1e-15)
    np.testing.assert_allclose(np.cross(x - c, t), 0.0, atol=1e-15)
    if f in (0.0, 1.0):
        assert abs(w) < 1e-15  # the hub ends are not moved


def test_surface_normal_is_orthogonal_to_the_tangent_and_outward():
    f = np.linspace(0.01, 0.99, 98)  # the distal pole itself returns a limit
    n = laws.surface_normal(f, phase=PHASE, **LAW)
    t = laws.unit_tangent(f, phase=PHASE, **LAW)
    c = laws.base_centerline(f, phase=PHASE, **LAW)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, t), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", n, c) > 0)
    # on a sphere the normal is the radial direction
    sphere = dict(R=2.0, A_r=0.0, W_r=1.0, p_r=1.0)
    ns = laws.surface_normal(f, phase=PHASE, **sphere)
    cs = laws.base_centerline(f, phase=PHASE, **sphere)
    np.testing.assert_allclose(ns, cs / 2.0, atol=1e-12)


def test_over_under_offset_alternates_between_crossings_and_wires():
    N, a = 12, 0.02
    zones = dict(proximal_half_angle=math.radians(15), distal_half_angle=math.radians(20))
    kw = dict(wires_per_layer=N, amplitude=a, plateau=0.25, **zones)
    m = np.arange(1, N)
    f_c = m / (2.0 * N)
    outside = (laws.polar_angle(f_c) > zones["proximal_half_angle"]) & (
        laws.polar_angle(f_c) < math.pi - zones["distal_half_angle"])
    o_out = laws.over_under_offset(f_c, **kw)  # outbound leg of wire i at its crossing with wire i + m
    o_ret = laws.over_under_offset(1.0 - f_c, **kw)  # return leg of wire i + m at the same point
    np.testing.assert_allclose(o_out[outside], a * (-1.0) ** m[outside], atol=1e-15)
    np.testing.assert_allclose(o_ret[outside], -o_out[outside], atol=1e-15)  # one over, one under
    assert np.all(np.abs(o_out - o_ret)[outside] >= 2 * a - 1e-15)
    # flat on the plateau, zero half-way between crossings, zero at the poles
    mid = outside.nonzero()[0][2]
    g0 = f_c[mid]
    assert laws.over_under_offset(g0 + 0.2 / (2 * N), **kw) == pytest.approx(laws.over_under_offset(g0, **kw))
    assert laws.over_under_offset(g0 + 0.5 / (2 * N), **kw) == pytest.approx(0.0, abs=1e-15)
    assert laws.over_under_offset(np.array([0.0, 0.5, 1.0]), **kw) == pytest.approx([0.0, 0.0, 0.0], abs=1e-15)


def test_default_parameters_match_the_paper_and_are_consistent():
    p = BraidParameters()
    assert (p.layers, p.wires_per_layer, p.n_wires, p.device_diameter_mm) == (2, 72, 144, 7.0)
    R0, R1 = p.radii_mm
    assert R0 > R1 > 0 and R0 - R1 == pytest.approx(p.layer_spacing_mm)
    assert p.layer_spacing_mm >= p.layer_gap_mm + 2 * p.over_under_amplitude + p.wire_diameter_mm
    assert p.radial_amplitude_mm == pytest.approx(0.25 * R0)
    assert p.phase_offsets == pytest.approx((0.0, math.pi / 72))
    assert p.node_placement == "crossings"
    # the law of eq. 2 is symmetric about f = 1/2 with p_r = 1 and a half-integer W_r:
    f = np.linspace(0, 0.5, 51)
    np.testing.assert_allclose(laws.radius(f, **p.law(0)), laws.radius(1 - f, **p.law(0)), atol=1e-12)
    d = p.as_dict()
    assert d["layer_radii_mm"] == pytest.approx([R0, R1]) and d["axis"] == [0.0, 1.0, 0.0]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(wires_per_layer=0), "wires_per_layer"),
        (dict(wires_per_layer=-3), "wires_per_layer"),
        (dict(wires_per_layer=7.5), "wires_per_layer"),
        (dict(layers=0), "layers"),
        (dict(device_diameter_mm=0.0), "device_diameter_mm"),
        (dict(wire_diameter_mm=-0.03), "wire_diameter_mm"),
        (dict(wire_diameter_mm=float("nan")), "wire_diameter_mm"),
        (dict(radial_exponent=0.0), "radial_exponent"),
        (dict(weave_exponent=-1.0), "weave_exponent"),
        (dict(elements_per_wire=100), "elements_per_wire"),
        (dict(target_element_length_mm=0.5), "target_element_length_mm"),
        (dict(elements_per_crossing=0), "elements_per_crossing"),
        (dict(over_under_amplitude_mm=0.01), "over_under_amplitude_mm"),
        (dict(distal_zone_half_angle_deg=0.0), "distal_zone_half_angle_deg"),
        (dict(layers=40), "layers"),
        (dict(weave_amplitude_mm=2.0), "weave_amplitude_mm"),
        (dict(layer_phase_offsets_rad=(0.0,)), "layer_phase_offsets_rad"),
    ],
)
def test_bad_parameters_raise_input_error_naming_the_parameter(kwargs, name):
    with pytest.raises(InputError) as info:
        BraidParameters(**kwargs)
    assert isinstance(info.value, ValueError)
    msg = str(info.value)
    assert msg.startswith(name) and "\n" not in msg
    assert any(word in msg for word in ("must be", "in [", "in (")), msg


def test_too_few_elements_message_gives_the_range():
    with pytest.raises(InputError, match=r"elements_per_wire must be an integer in \[288, "):
        BraidParameters(elements_per_wire=287)
    assert BraidParameters(elements_per_wire=288).node_placement == "uniform"


def test_rigid_transform():
    T = RigidTransform.about_axis([0, 0, 1], math.pi / 2, centre=[1.0, 0.0, 0.0])
    np.testing.assert_allclose(T.apply([2.0, 0.0, 0.0]), [1.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(T.apply_vectors([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    A = RigidTransform.aligning(laws.AXIS, [1.0, 1.0, 0.0], translation=[0.0, 0.0, 5.0])
    np.testing.assert_allclose(A.apply_vectors(laws.AXIS), [SQ2, SQ2, 0.0], atol=1e-15)
    np.testing.assert_allclose(RigidTransform.aligning(laws.AXIS, -laws.AXIS).apply_vectors(laws.AXIS), -laws.AXIS, atol=1e-15)
    C = T.then(A)
    x = np.array([[0.3, -0.2, 0.7]])
    np.testing.assert_allclose(C.apply(x), A.apply(T.apply(x)), atol=1e-14)
    with pytest.raises(InputError):
        RigidTransform(rotation=np.diag([1.0, 1.0, -1.0]))
