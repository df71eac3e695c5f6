"""Surface topology checks on small hand-made surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import boundary_loops, orientation_components, ray_crossings, triangle_quality
from contour_fenicsx.meshes.surface_checks import check_surface


def _octahedron():
    p = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    t = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return p, t


def _strip(n=4):
    """An open cylinder band: two boundary loops."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.concatenate([np.c_[np.cos(ang), np.sin(ang), 0 * ang], np.c_[np.cos(ang), np.sin(ang), 1 + 0 * ang]])
    t = []
    for i in range(n):
        j = (i + 1) % n
        t += [[i, j, n + j], [i, n + j, n + i]]
    return p, np.array(t)


def test_closed_surface_passes_and_has_no_boundary():
    p, t = _octahedron()
    check_surface(p, t)
    assert boundary_loops(t) == []
    q = triangle_quality(p, t)
    assert np.allclose(q, 1.0)


def test_boundary_loops_of_a_band():
    p, t = _strip(6)
    check_surface(p, t)
    loops = boundary_loops(t)
    assert sorted(len(lp) for lp in loops) == [6, 6]
    assert sorted(set(loops[0]) | set(loops[1])) == list(range(12))


def test_flipped_triangle_is_reported():
    p, t = _octahedron()
    t = t.copy()
    t[3] = t[3][::-1]
    flip, consistent = orientation_components(t)
    assert consistent and flip.sum() in (1, 7)
    with pytest.raises(InputError, match="inconsistently oriented"):
        check_surface(p, t)


def test_non_manifold_edge_is_reported():
    p, t = _octahedron()
    p = np.vstack([p, [[0.0, 0.0, 3.0]]])
    t = np.vstack([t, [[0, 2, 6]]])  # a fin on edge (0, 2): three triangles share it
    with pytest.raises(InputError, match="non-manifold"):
        check_surface(p, t)


def test_degenerate_triangle_is_reported():
    p, t = _octahedron()
    t = np.vstack([t, [[0, 0, 1]]])
    with pytest.raises(InputError, match="degenerate"):
        check_surface(p, t, require_consistent_orientation=False)


def test_ray_crossings_of_a_closed_surface():
    # an octahedron with vertices at distance 1: a ray from the centre crosses it once, at the face's
    # distance along that direction; from outside, a ray through it crosses twice
    pts = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    tri = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    d = np.array([1.0, 1.0, 1.0])
    np.testing.assert_allclose(ray_crossings(pts, tri, [0, 0, 0], d), [1 / np.sqrt(3)])
    np.testing.assert_allclose(ray_crossings(pts, tri, [0.1, 0.1, -3], [0, 0, 2]), [2.2, 3.8])
    assert len(ray_crossings(pts, tri, [0, 0, 3], [0, 0, 1])) == 0  # pointing away
    # through a vertex (the apex) and along an edge's interior: found, possibly once per triangle
    np.testing.assert_allclose(np.unique(ray_crossings(pts, tri, [0, 0, 0], [0, 0, 1])), [1.0])
    np.testing.assert_allclose(np.unique(ray_crossings(pts, tri, [0, 0, 0], [1, 1, 0]).round(12)),
                               [1 / np.sqrt(2)])
    with pytest.raises(InputError, match="nonzero"):
        ray_crossings(pts, tri, [0, 0, 0], [0, 0, 0])
