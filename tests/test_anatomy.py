"""Generated anatomies: closed-form checks on the sphere-on-tube, the three cases'
tags and sizes, determinism, the cache and the folder format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx import tags
from contour_fenicsx.anatomy import load_anatomy, save_anatomy, validate_anatomy
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import edge_topology, interface_loops, loop_length, triangle_quality
from contour_fenicsx.meshes import anatomy as gen
from contour_fenicsx.meshes.surface_checks import check_surface

A, L, R = 1.5, 5.0, 3.0  # sphere-on-tube: tube radius, tube length, sphere radius (mm)


def _sot(h):
    return gen.generate_sphere_on_tube(tube_radius_mm=A, tube_length_mm=L, sphere_radius_mm=R, edge_length_mm=h)


@pytest.fixture(scope="module")
def sot():
    return _sot(0.4)


@pytest.fixture(scope="module")
def cases():
    return {c: gen.build_case(c) for c in gen.CASES}


def _rel_errors(a):
    ref = gen.sphere_on_tube_reference(tube_radius_mm=A, tube_length_mm=L, sphere_radius_mm=R)
    s = a.summary()
    keys = ("area_mm2", "sac_area_mm2", "neck_rim_length_mm", "sac_volume_mm3", "enclosed_volume_mm3")
    return {k: (s[k] - ref[k]) / ref[k] for k in keys}


def test_sphere_on_tube_matches_closed_form(sot):
    # Vertices lie on the exact surface, so the P1 wall is inscribed: lengths and
    # areas are short by about (h/a)^2/24 and volumes by about (h/a)^2/12, with a
    # the smallest radius of curvature (the tube). Tolerances: twice those.
    h = sot.source["edge_length_mm"]
    tol_la, tol_v = (h / A) ** 2 / 12, (h / A) ** 2 / 6
    err = _rel_errors(sot)
    for k, e in err.items():
        tol = tol_v if "volume" in k else tol_la
        assert -tol < e < 0.0, (k, e, tol)
    assert sot.summary()["n_outlets"] == 1
    assert sot.outlets[0].diameter_mm == pytest.approx(2 * A, rel=tol_la)
    assert np.allclose(sot.outlets[0].normal, [0, 0, -1], atol=1e-9)


def test_sphere_on_tube_error_shrinks_as_h_squared(sot):
    fine = _rel_errors(_sot(0.2))
    coarse = _rel_errors(sot)
    for k in ("area_mm2", "neck_rim_length_mm", "enclosed_volume_mm3"):
        assert abs(coarse[k] / fine[k]) > 2.5, (k, coarse[k], fine[k])


def test_circular_neck_rim_is_a_mesh_edge_loop_of_length_2_pi_a(sot):
    rim = sot.rim_points
    # on the exact circle of radius a in the plane z = L
    assert np.allclose(rim[:, 2], L, atol=1e-9)
    assert np.allclose(np.hypot(rim[:, 0], rim[:, 1]), A, atol=1e-9)
    h = sot.source["edge_length_mm"]
    assert loop_length(rim) == pytest.approx(2 * math.pi * A, rel=(h / A) ** 2 / 12)
    # every rim segment is a mesh edge between a sac and a vessel triangle
    topo = edge_topology(sot.triangles)
    edges = {tuple(e) for e in topo.edges.tolist()}
    v = sot.neck.rim_vertices
    for a, b in zip(v, np.roll(v, -1)):
        assert (min(a, b), max(a, b)) in edges
    (loop,) = interface_loops(sot.triangles, sot.cell_tags, tags.SAC, tags.PARENT_VESSEL)
    assert sorted(loop.tolist()) == sorted(v.tolist())
    # counter-clockwise seen from the sac, centre on the axis, normal into the sac
    assert np.allclose(sot.neck.center, [0, 0, L], atol=1e-9)
    assert np.allclose(sot.neck.normal, [0, 0, 1])
    va = 0.5 * np.cross(rim - rim.mean(0), np.roll(rim, -1, 0) - rim.mean(0)).sum(0)
    assert va[2] > 0
    # the sphere's top need not be a vertex: the highest vertex is within h^2 / (2R) of it
    assert sot.neck.dome_point[2] == pytest.approx(L + math.sqrt(R * R - A * A) + R, abs=h * h / (2 * R))


EXPECTED_OUTLETS = {"I": 2, "II": 3, "III": 2}


@pytest.mark.parametrize("case", list(gen.CASES))
def test_case_tags_outlets_and_sizes(cases, case):
    a = cases[case]
    s = a.summary()
    check_surface(a.points, a.triangles, what=case)
    validate_anatomy(a, what=case)
    assert set(np.unique(a.cell_tags).tolist()) == {tags.SAC, tags.PARENT_VESSEL}
    assert s["n_outlets"] == EXPECTED_OUTLETS[case]
    assert [o.tag for o in a.outlets] == [tags.outlet_tag(k + 1) for k in range(EXPECTED_OUTLETS[case])]
    # sized for the 7 mm device
    assert all(2.5 <= d <= 4.0 for d in s["outlet_diameters_mm"]), s["outlet_diameters_mm"]
    assert 4.0 <= s["neck_diameter_mm"] <= 6.0
    n, c = a.neck.normal, a.neck.center
    sac_v = np.unique(a.triangles[a.cell_tags == tags.SAC])
    q = a.points[sac_v] - c
    q -= np.outer(q @ n, n)
    width = max(np.ptp(q @ d) for d in np.linalg.svd(q, full_matrices=False)[2][:2])
    assert 6.0 <= width <= 9.0, width
    # rim: planar loop, in the neck plane, made of mesh vertices
    rim = a.rim_points
    assert np.abs((rim - c) @ n).max() < 1e-9
    # dome: the farthest sac vertex; outward, well-shaped triangles
    assert np.dot(a.neck.dome_point - c, n) == pytest.approx(((a.points[sac_v] - c) @ n).max())
    assert s["enclosed_volume_mm3"] > 0 and s["sac_volume_mm3"] > 0
    assert s["min_triangle_quality"] > 0.3
    h = a.source["edge_length_mm"]
    assert 0.8 * h < s["edge_length_mm"]["mean"] < 1.1 * h
    # the wall stays small (the shell is solved at every Newton iteration)
    assert s["n_triangles"] < 5000


def test_generation_is_deterministic(cases):
    again = gen.build_case("I")
    first = cases["I"]
    assert np.array_equal(again.points, first.points)
    assert np.array_equal(again.triangles, first.triangles)
    assert np.array_equal(again.cell_tags, first.cell_tags)
    assert np.array_equal(again.neck.rim_vertices, first.neck.rim_vertices)


def test_bad_parameters_are_refused():
    with pytest.raises(InputError, match="neck_diameter_mm"):
        gen.build_case("I", parameters=gen.CaseIParameters(neck_diameter_mm=8.0))
    with pytest.raises(InputError, match="edge_length_mm"):
        gen.build_case("II", edge_length_mm=-1.0)
    with pytest.raises(InputError, match="unknown anatomy case"):
        gen.generate_case("IV")


def test_cache_is_keyed_and_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTOUR_FENICSX_CACHE", str(tmp_path))
    a = gen.generate_case("I", edge_length_mm=0.9)
    entries = list((tmp_path / "anatomy").iterdir())
    assert len(entries) == 1 and entries[0].name.startswith("case-I-")
    b = gen.generate_case("I", edge_length_mm=0.9)  # read back from the cache
    assert np.array_equal(a.points, b.points) and np.array_equal(a.triangles, b.triangles)
    assert a.summary() == b.summary()
    assert gen.cache_key("I", gen.CaseIParameters(), 0.9) != gen.cache_key("I", gen.CaseIParameters(), 0.8)
    p2 = gen.CaseIParameters(sac_tilt_deg=10.0)
    assert gen.cache_key("I", p2, 0.9) != gen.cache_key("I", gen.CaseIParameters(), 0.9)


def test_folder_round_trip(sot, tmp_path):
    save_anatomy(sot, tmp_path)
    b = load_anatomy(tmp_path)
    assert np.array_equal(b.points, sot.points) and np.array_equal(b.triangles, sot.triangles)
    assert np.array_equal(b.cell_tags, sot.cell_tags)
    assert np.array_equal(b.neck.rim_vertices, sot.neck.rim_vertices)
    assert b.summary() == sot.summary()
    assert [o.tag for o in b.outlets] == [o.tag for o in sot.outlets]


def test_damaged_folder_is_refused(sot, tmp_path):
    with pytest.raises(InputError, match="anatomy.json is missing"):
        load_anatomy(tmp_path)
    save_anatomy(sot, tmp_path)
    js = tmp_path / "anatomy.json"
    js.write_text(js.read_text().replace('"version": 1', '"version": 99'))
    with pytest.raises(InputError, match="regenerate"):
        load_anatomy(tmp_path)
    save_anatomy(sot, tmp_path)
    import json

    doc = json.loads(js.read_text())
    doc["neck"]["rim_vertices"] = doc["neck"]["rim_vertices"][:-3]
    js.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="rim"):
        load_anatomy(tmp_path)


def test_quality_measure_is_one_for_equilateral():
    p = np.array([[0, 0, 0], [1, 0, 0], [0.5, math.sqrt(3) / 2, 0]])
    assert triangle_quality(p, np.array([[0, 1, 2]]))[0] == pytest.approx(1.0)
