"""Import of segmented surfaces: readers, cleanup, orientation, outlets, neck cut,
remeshing, the STL round trip, and the bad inputs that must be refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx import tags
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import triangle_areas
from contour_fenicsx.io.surfaces import read_surface, write_surface
from contour_fenicsx.meshes import anatomy as gen
from contour_fenicsx.meshes.surface_checks import check_vertex_manifold
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, RimPoints, clean_surface, import_surface

H = 0.5


@pytest.fixture(scope="module")
def sot():
    return gen.generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0, edge_length_mm=0.4)


@pytest.fixture(scope="module")
def case_i():
    return gen.build_case("I", edge_length_mm=H)


@pytest.fixture(scope="module")
def case_i_stl(case_i, tmp_path_factory):
    path = tmp_path_factory.mktemp("stl") / "case-I.stl"
    write_surface(path, case_i.points, case_i.triangles)
    return path


def _plane(a):
    return NeckPlane(tuple(a.neck.center), tuple(a.neck.normal))


def test_stl_round_trip_keeps_rim_and_area(case_i, case_i_stl):
    # Both meshes are inscribed in the same smooth wall with edge length h; the
    # smallest radius of curvature is the 1 mm fillet, so each is within about
    # (h/r)^2/24 = 1% of it: the tolerance is (h/r)^2/12 = 2.1%.
    tol = (H / gen.CaseIParameters().fillet_radius_mm) ** 2 / 12
    b = import_surface(case_i_stl, neck=_plane(case_i), options=ImportOptions(edge_length_mm=H))
    sa, sb = case_i.summary(), b.summary()
    for k in ("neck_rim_length_mm", "area_mm2", "sac_area_mm2", "sac_volume_mm3"):
        assert sb[k] == pytest.approx(sa[k], rel=tol), k
    assert sb["n_outlets"] == 2
    assert np.allclose(sb["outlet_diameters_mm"], sa["outlet_diameters_mm"], rtol=1e-3)
    # the rim is in the neck plane and made of mesh edges between sac and vessel
    n, c = b.neck.normal, b.neck.center
    assert np.abs((b.rim_points - c) @ n).max() < 1e-6
    assert np.allclose(n, case_i.neck.normal)
    assert sb["neck_center"] == pytest.approx(sa["neck_center"], abs=0.02)
    assert set(np.unique(b.cell_tags).tolist()) == {tags.SAC, tags.PARENT_VESSEL}
    assert 0.8 * H < sb["edge_length_mm"]["mean"] < 1.1 * H
    assert sb["min_triangle_quality"] > 0.3


def test_neck_normal_pointing_away_is_reversed(case_i, case_i_stl):
    b = import_surface(case_i_stl, neck=NeckPlane(tuple(case_i.neck.center), tuple(-case_i.neck.normal)),
                       options=ImportOptions(edge_length_mm=0.8))
    assert np.allclose(b.neck.normal, case_i.neck.normal)


def test_rim_points_give_the_same_neck_as_the_plane(sot):
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    rim = np.c_[1.5 * np.cos(ang), 1.5 * np.sin(ang), np.full_like(ang, 5.0)]
    b = import_surface((sot.points, sot.triangles), neck=RimPoints(rim), options=ImportOptions(edge_length_mm=0.4))
    s = b.summary()
    assert s["neck_rim_length_mm"] == pytest.approx(2 * math.pi * 1.5, rel=0.01)
    assert np.allclose(s["neck_normal"], [0, 0, 1], atol=1e-6)
    assert np.allclose(s["neck_center"], [0, 0, 5.0], atol=1e-3)
    # rim points in the wrong order are refused
    with pytest.raises(InputError, match="in order around the neck"):
        import_surface((sot.points, sot.triangles), neck=RimPoints(rim[np.r_[0:24:2, 1:24:2]]))
    with pytest.raises(InputError, match="from the surface"):
        import_surface((sot.points, sot.triangles), neck=RimPoints(rim * [1, 1, 3]))


def test_no_neck_imports_and_tags(case_i_stl):
    b = import_surface(case_i_stl, neck=None, options=ImportOptions(edge_length_mm=0.8))
    s = b.summary()
    assert b.neck is None and np.all(b.cell_tags == tags.PARENT_VESSEL)
    assert s["n_outlets"] == 2 and s["neck_rim_length_mm"] is None and s["sac_volume_mm3"] is None


def test_cleanup_and_orientation_repair(sot):
    p, t = sot.points.copy(), sot.triangles.copy()
    rng = np.random.default_rng(1)
    flip = rng.random(len(t)) < 0.5
    t[flip] = t[flip][:, ::-1]
    # duplicated points (unshared corners, as in STL), a duplicated triangle, a zero-area needle
    p2 = np.vstack([p, p[t[:10, 0]]])
    t2 = t.copy()
    t2[:10, 0] = len(p) + np.arange(10)
    t2 = np.vstack([t2, t2[5:6]])
    cp, ct, rep = clean_surface(p2, t2)
    assert rep["merged_points"] == 10 and rep["duplicate_triangles"] == 1
    assert len(ct) == len(t) and len(cp) == len(p)
    b = import_surface((p2, t2), options=ImportOptions(edge_length_mm=0.6))
    ref = import_surface((sot.points, sot.triangles), options=ImportOptions(edge_length_mm=0.6))
    assert b.summary()["enclosed_volume_mm3"] > 0
    assert b.summary()["area_mm2"] == pytest.approx(ref.summary()["area_mm2"], rel=1e-9)


def test_zero_area_triangle_is_collapsed():
    # a flat triangle (its third corner on the first edge) inside a square split in four
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0, 0], [0.5, 0.5, 0]], float)
    t = np.array([[0, 4, 5], [4, 1, 5], [1, 2, 5], [2, 3, 5], [3, 0, 5], [0, 1, 4]])
    cp, ct, rep = clean_surface(p, t)
    assert rep["collapsed_edges"] == 1
    assert np.all(triangle_areas(cp, ct) > 0)


@pytest.mark.parametrize("suffix", [".stl", ".vtp", ".ply", ".obj"])
def test_readers_with_mixed_polygons(tmp_path, suffix):
    # an open tube of quads and triangles (every other quad split), two open ends
    n, m, a, length = 24, 10, 1.5, 6.0
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0, length, m + 1)
    pts = np.array([[a * math.cos(t), a * math.sin(t), zz] for zz in z for t in ang])
    quads, tris = [], []
    for j in range(m):
        for i in range(n):
            q = [j * n + i, j * n + (i + 1) % n, (j + 1) * n + (i + 1) % n, (j + 1) * n + i]
            (tris.extend([[q[0], q[1], q[2]], [q[0], q[2], q[3]]]) if (i + j) % 2 else quads.append(q))
    import pyvista as pv

    faces = np.hstack([np.r_[4, q] for q in quads] + [np.r_[3, t] for t in tris])
    path = tmp_path / f"tube{suffix}"
    if suffix == ".stl":  # STL holds triangles only
        write_surface(path, pts, np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads] + tris))
    else:
        pv.PolyData(pts, faces).save(str(path))
    p, t = read_surface(path)
    exact = n * 2 * a * math.sin(math.pi / n) * length
    assert triangle_areas(p, t).sum() == pytest.approx(exact, rel=1e-5)
    b = import_surface(path, options=ImportOptions(edge_length_mm=0.6))
    s = b.summary()
    assert s["n_outlets"] == 2
    assert s["area_mm2"] == pytest.approx(exact, rel=0.02)


# --- bad inputs -------------------------------------------------------------


def test_empty_unreadable_and_missing_files(tmp_path):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="is empty"):
        import_surface(empty)
    bad = tmp_path / "bad.vtp"
    bad.write_text("this is not a surface")
    with pytest.raises(InputError, match="cannot read"):
        import_surface(bad)
    with pytest.raises(InputError, match="does not exist"):
        import_surface(tmp_path / "missing.stl")
    other = tmp_path / "x.txt"
    other.write_text("1 2 3")
    with pytest.raises(InputError, match="unknown type"):
        import_surface(other)


def test_centimetres_are_refused_with_the_factor(sot):
    """The sphere-on-tube in cm is 1.06 units across: too small to hold any device as mm."""
    with pytest.raises(InputError, match="looks like centimetres.*scale by 10"):
        import_surface((sot.points * 0.1, sot.triangles))
    b = import_surface((sot.points * 0.1, sot.triangles), options=ImportOptions(scale=10.0, edge_length_mm=0.6))
    assert b.summary()["n_outlets"] == 1


def test_metres_are_refused_with_the_factor(sot):
    with pytest.raises(InputError, match="looks like metres.*scale by 1000"):
        import_surface((sot.points * 1e-3, sot.triangles))
    b = import_surface((sot.points * 1e-3, sot.triangles), options=ImportOptions(scale=1000.0, edge_length_mm=0.6))
    assert b.summary()["n_outlets"] == 1


def test_non_manifold_edge_is_refused(sot):
    p, t = sot.points, sot.triangles
    a, b = t[0, 0], t[0, 1]
    fin = p[[a, b]].mean(axis=0) + [0.0, 0.0, 0.7]
    with pytest.raises(InputError, match="non-manifold edge"):
        import_surface((np.vstack([p, fin]), np.vstack([t, [[a, b, len(p)]]])))


def test_non_manifold_vertex_is_refused():
    p = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    t = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    # a second octahedron standing on the first one's top vertex (4)
    p2 = np.vstack([p, [[1, 0, 2], [-1, 0, 2], [0, 1, 2], [0, -1, 2], [0, 0, 3]]])
    t2 = np.array([[6, 8, 10], [8, 7, 10], [7, 9, 10], [9, 6, 10], [8, 6, 4], [7, 8, 4], [9, 7, 4], [6, 9, 4]])
    with pytest.raises(InputError, match="non-manifold vertex"):
        check_vertex_manifold(p2, np.vstack([t, t2]))


def test_holes_that_are_not_outlets_are_refused(sot):
    p, t = sot.points, sot.triangles
    sac_v = np.unique(t[sot.cell_tags == tags.SAC])
    top = sac_v[np.argmax(p[sac_v, 2])]
    ring = np.any(t == top, axis=1)  # a hole the size of one vertex ring on the dome
    with pytest.raises(InputError, match="hole in the wall, not an open vessel end"):
        import_surface((p, t[~ring]))
    one = np.flatnonzero(ring)[:1]  # one missing triangle: smaller than any outlet
    with pytest.raises(InputError, match="smaller than min_outlet_diameter_mm"):
        import_surface((p, np.delete(t, one, axis=0)))


def test_neck_planes_that_do_not_cut_around_a_sac_are_refused(case_i, case_i_stl):
    # across the parent vessel near its first outlet: open ends on both sides
    o = case_i.outlets[0]
    point = o.center - 2.0 * o.normal
    with pytest.raises(InputError, match="does not cut a closed loop around a sac"):
        import_surface(case_i_stl, neck=NeckPlane(tuple(point), tuple(o.normal)))
    # a plane that misses the neck
    with pytest.raises(InputError, match="closed loop around the neck point"):
        import_surface(case_i_stl, neck=NeckPlane((0.0, 40.0, 0.0), (0.0, 1.0, 0.0)))


def test_too_coarse_edge_length_is_refused(case_i_stl):
    with pytest.raises(InputError, match="too coarse for the smallest outlet"):
        import_surface(case_i_stl, options=ImportOptions(edge_length_mm=3.0))
