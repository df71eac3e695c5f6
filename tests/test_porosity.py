"""Neck porosity (contour_fenicsx.porosity): analytic wire grids, the undeployed braid's pole, ``place``'s output."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes import anatomy as gen
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.meshes.braid_laws import polar_angle, radius
from contour_fenicsx.metrics import neck_porosity_metrics
from contour_fenicsx.placement import fast_placement, placement_report
from contour_fenicsx.porosity import neck_porosity, plane_frame

KEYS = ("neck_metal_coverage", "neck_pore_density_per_mm2", "neck_mean_pore_diameter_mm")


def _circle(origin, e1, e2, radius_mm, n=400):
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return origin + radius_mm * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def wire_grid(pitch, d, angle_deg, *, orifice_radius=2.5, rotation_deg=17.0, normal=(0.3, -0.2, 1.0),
              far_face=True):
    """Two families of straight wires (diameter d, perpendicular pitch ``pitch``) at ``angle_deg``.

    The grid lies in a tilted neck plane, rotated against the plane frame (no
    wire along a pixel row), the families 0.02 mm above and below the plane
    (an over/under). With ``far_face``, 200 random wires 5 mm up in the sac
    stand for the device's far face, which the neck-facing-half rule must
    leave out. Returns the rim (circle), the segments and the normal.
    """
    n, e1, e2 = plane_frame(normal)
    o = np.array([1.0, 2.0, 3.0])
    al, rot = math.radians(angle_deg), math.radians(rotation_deg)
    a, b = [], []
    span = 1.5 * orifice_radius / math.sin(al) + orifice_radius
    kmax = int(2 * orifice_radius / pitch) + 4
    for beta, phase, height in ((rot, 0.37, 0.02), (rot + al, 0.11, -0.02)):
        u = np.array([math.cos(beta), math.sin(beta)])
        v = np.array([-u[1], u[0]])
        t = np.linspace(-span, span, int(math.ceil(2 * span / 0.2)) + 1)
        for k in range(-kmax, kmax + 1):
            p2 = (k + phase) * pitch * v + t[:, None] * u
            x = o + p2[:, :1] * e1 + p2[:, 1:] * e2 + height * n
            a.append(x[:-1])
            b.append(x[1:])
    if far_face:
        rng = np.random.default_rng(0)
        q = rng.uniform(-orifice_radius, orifice_radius, (200, 2))
        q2 = q + rng.uniform(-0.5, 0.5, (200, 2))
        a.append(o + q[:, :1] * e1 + q[:, 1:] * e2 + 5.0 * n)
        b.append(o + q2[:, :1] * e1 + q2[:, 1:] * e2 + 5.0 * n)
    return _circle(o, e1, e2, orifice_radius), np.concatenate(a), np.concatenate(b), n


@pytest.mark.parametrize(("pitch", "d", "angle_deg"), [(0.3, 0.05, 90.0), (0.3, 0.05, 60.0), (0.2, 0.06, 45.0)])
def test_analytic_wire_grid(pitch, d, angle_deg):
    """Metal coverage, pore density and hydraulic diameter of a grid against their closed forms.

    With ``p`` the perpendicular distance between neighbouring wires of a
    family and ``alpha`` the crossing angle, a unit cell is a parallelogram of
    area ``p^2 / sin(alpha)`` and its pore one of perpendicular widths
    ``p - d``, area ``(p - d)^2 / sin(alpha)``, side ``(p - d) / sin(alpha)``:
    coverage ``1 - (1 - d/p)^2`` at every angle, ``sin(alpha) / p^2`` pores
    per mm^2, ``D_h = 4 A / P = p - d``.
    """
    rim, a, b, n = wire_grid(pitch, d, angle_deg)
    res = neck_porosity(rim, a, b, wire_radius_mm=0.5 * d, normal=n)
    assert res.pixel_mm <= 0.25 * 0.5 * d
    assert res.metal_coverage == pytest.approx(1.0 - (1.0 - d / pitch) ** 2, rel=0.02)
    assert res.pore_density_per_mm2 == pytest.approx(math.sin(math.radians(angle_deg)) / pitch**2, rel=0.02)
    assert res.mean_pore_diameter_mm == pytest.approx(pitch - d, rel=0.02)
    # every interior pore is one cell's pore
    cell_pore = (pitch - d) ** 2 / math.sin(math.radians(angle_deg))
    assert np.allclose(res.pore_area_mm2[res.pore_interior], cell_pore, rtol=0.03)
    assert res.n_interior_pores > 100
    # the same numbers through the metrics hook
    m = neck_porosity_metrics(rim, a, b, wire_radius_mm=0.5 * d, normal=n)
    assert m == {"neck_metal_coverage": res.metal_coverage, "neck_pore_density_per_mm2": res.pore_density_per_mm2,
                 "neck_mean_pore_diameter_mm": res.mean_pore_diameter_mm}
    a_nan = a.copy()
    a_nan[0, 0] = np.nan
    assert all(math.isnan(v) for v in neck_porosity_metrics(rim, a_nan, b, wire_radius_mm=0.5 * d, normal=n).values())


def test_far_face_and_boundary_rules():
    """The far face is left out; cut pores count by their area (interior pores alone undercount)."""
    pitch, d = 0.3, 0.05
    rim, a, b, n = wire_grid(pitch, d, 90.0)
    near = neck_porosity(rim, a, b, wire_radius_mm=0.5 * d, normal=n)
    everything = neck_porosity(rim, a, b, wire_radius_mm=0.5 * d, normal=n, max_height_mm=math.inf)
    assert everything.n_segments == near.n_segments + 200
    assert everything.metal_coverage > near.metal_coverage + 0.02
    interior_only = near.n_interior_pores / near.orifice_area_mm2
    assert interior_only < 0.95 / pitch**2 < near.pore_density_per_mm2
    # a bare orifice: one pore, the disc, D_h = its diameter
    bare = neck_porosity(rim, a[:0], b[:0], wire_radius_mm=0.5 * d, normal=n)
    assert bare.metal_coverage == 0.0 and len(bare.pore_area_mm2) == 1
    assert bare.mean_pore_diameter_mm == pytest.approx(5.0, rel=0.01)
    with pytest.raises(InputError, match="wire_radius_mm"):
        neck_porosity(rim, a, b, wire_radius_mm=0.0, normal=n)
    with pytest.raises(InputError, match="normal"):
        neck_porosity(rim, a, b, wire_radius_mm=0.025, normal=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("wires_per_layer", [16, 24])
def test_undeployed_braid_pole_pore_count(wires_per_layer):
    """Pores of the undeployed braid around its proximal pole, seen along the axis, against a hand count.

    Near the proximal pole (paper eq. 1) a wire's outbound leg has azimuth
    ``psi = phi + s`` and its return leg ``psi = phi - s``, with
    ``s = 2 pi f = 2 asin(theta / pi)`` on both (``theta = pi sin(pi f)``).
    The two layers' phases interleave, so together the legs form M = 2N
    spirals each way, ``phi_j = 2 pi j / M``. In ``u = psi - s``,
    ``v = psi + s`` the legs are the lines ``u, v = 2 pi j / M``: a square
    lattice whose cells (the pores) have their corners at
    ``s_c - pi/M, s_c, s_c, s_c + pi/M`` and their centres on the crossing
    rings ``s_c = pi m / M``, M pores on each ring. So between the half rings
    ``s = pi (m1 - 1/2) / M`` and ``pi (m2 + 1/2) / M`` there are exactly
    ``M (m2 - m1 + 1)`` pore centres; the ring's distance from the axis is
    ``r(f) sin(theta(f))`` at ``f = s / (2 pi)`` (eq. 2; the weave shift runs
    along the wire and the over/under offset is faded out near the pole).
    """
    params = BraidParameters(wires_per_layer=wires_per_layer)
    geo = braid_geometry(params)
    M = params.layers * wires_per_layer

    def ring(m: float) -> float:
        f = math.pi * m / M / (2.0 * math.pi)
        return float(radius(f, **params.law(0)) * math.sin(polar_angle(f)))

    m1, m2 = 2, 5
    n, e1, e2 = plane_frame(-geo.axis)  # looking from the hub into the device
    pole = geo.proximal_pole[0]
    rim = _circle(pole, e1, e2, ring(m2 + 2))
    res = neck_porosity(rim, geo.x[geo.cells[:, 0]], geo.x[geo.cells[:, 1]],
                        wire_radius_mm=0.5 * params.wire_diameter_mm, normal=n, origin=pole)
    rc = np.linalg.norm(res.pore_centroid, axis=1)
    in_annulus = (rc > ring(m1 - 0.5)) & (rc < ring(m2 + 0.5))
    assert np.count_nonzero(in_annulus) == M * (m2 - m1 + 1)
    assert np.all(res.pore_interior[in_annulus])
    # ring by ring, M each
    for m in range(m1, m2 + 1):
        assert np.count_nonzero((rc > ring(m - 0.5)) & (rc < ring(m + 0.5))) == M
    # only the neck-facing (proximal) half is projected
    assert res.n_segments < 0.6 * len(geo.cells)


@pytest.fixture(scope="module")
def sphere():
    return gen.generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=3.0, sphere_radius_mm=3.2,
                                       edge_length_mm=0.4)


def test_placement_report_has_porosity(sphere):
    braid = braid_geometry(BraidParameters(wires_per_layer=8))
    rep = placement_report(fast_placement(braid, sphere), braid, sphere)
    assert 0.0 < rep["neck_metal_coverage"] < 1.0
    assert rep["neck_pore_density_per_mm2"] > 0.0
    # a pore is wider than a wire and narrower than the neck (diameter 3 mm)
    assert 0.03 < rep["neck_mean_pore_diameter_mm"] < 3.0


def test_place_command_writes_porosity(tmp_path):
    exe = Path(sys.executable).with_name("contour-fenicsx")
    r = subprocess.run([str(exe), "place", "--case", "I", "--wires-per-layer", "6", "--no-png", "--out",
                        str(tmp_path / "p"), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    written = json.loads((tmp_path / "p" / "placement.json").read_text())
    for k in KEYS:
        assert math.isfinite(written[k]), k
    assert 0.0 < written["neck_metal_coverage"] < 1.0
    assert written["neck_pore_density_per_mm2"] > 0.0
    assert written["neck_mean_pore_diameter_mm"] > 2 * 0.015
