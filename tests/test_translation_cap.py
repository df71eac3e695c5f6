"""The "pairs" translation cap of the coupled Newton solves: what it bounds and what it lets through."""

from __future__ import annotations

import numpy as np
import pytest

from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.system import pair_update_factor, pair_update_limits
from contour_fenicsx.errors import InputError

N = 6  # contact nodes: 0-1 and 2-3 are candidate pairs, 4 touches the catheter, 5 is free
KEYS = np.array([0 * N + 1, 2 * N + 3], dtype=np.int64)
OBSTACLE = np.array([4], dtype=np.int64)
CAP, FREE = 0.0075, 0.015


def factor(dx: np.ndarray) -> float:
    return pair_update_factor(pair_update_limits(dx, KEYS, OBSTACLE), cap_mm=CAP, free_cap_mm=FREE)


def test_a_bundle_moving_as_one_is_bounded_by_the_free_cap_only():
    dx = np.tile([0.01, 0.0, 0.0], (N, 1))  # 1.3 caps, below the free cap: untouched
    dx[4] = 0.0  # (the vertex on the catheter stays)
    assert factor(dx) == 1.0
    dx[:4] = [0.03, 0.0, 0.0]  # twice the free cap
    assert factor(dx) == pytest.approx(0.5)


def test_a_pair_closing_is_bounded_by_the_cap():
    dx = np.zeros((N, 3))
    dx[0] = [0.0, 0.0, 0.005]
    dx[1] = [0.0, 0.0, -0.005]  # relative 0.01 = 4/3 cap
    assert factor(dx) == pytest.approx(CAP / 0.01)


def test_a_vertex_on_the_catheter_is_bounded_absolutely():
    dx = np.zeros((N, 3))
    dx[4] = [0.0, 0.015, 0.0]
    assert factor(dx) == pytest.approx(CAP / 0.015)


def test_the_free_vertex_far_from_everything():
    dx = np.zeros((N, 3))
    dx[5] = [0.012, 0.0, 0.0]  # above the cap, below the free cap
    assert factor(dx) == 1.0


def test_translation_cap_is_checked():
    assert preset("full", translation_cap="pairs").translation_cap == "pairs"
    assert preset("full", translation_cap="closing").translation_cap == "closing"
    with pytest.raises(InputError, match="translation_cap"):
        preset("full", translation_cap="nodes").validate()


def test_closing_counts_only_the_approach_of_a_pair():
    x = np.zeros((N, 3))
    x[1] = [0.0, 0.0, 0.03]  # node 1 is 2 radii above node 0
    dx = np.zeros((N, 3))
    dx[1] = [0.012, 0.0, 0.0]  # sliding past: free (below the free cap)
    lim = pair_update_limits(dx, KEYS, OBSTACLE, positions=x)
    assert lim[0] == 0.0
    dx[1] = [0.0, 0.0, -0.01]  # closing by 0.01 = 4/3 cap
    lim = pair_update_limits(dx, KEYS, OBSTACLE, positions=x)
    assert lim[0] == pytest.approx(0.01)
    assert pair_update_factor(lim, cap_mm=CAP, free_cap_mm=FREE) == pytest.approx(CAP / 0.01)
    dx[1] = [0.0, 0.0, 0.01]  # separating: free
    assert pair_update_limits(dx, KEYS, OBSTACLE, positions=x)[0] == 0.0


def test_closing_on_the_catheter_counts_only_the_motion_towards_it():
    x = np.zeros((N, 3))
    normal = np.array([[0.0, -1.0, 0.0]])  # node 4 touches a wall whose free side is -y
    dx = np.zeros((N, 3))
    dx[4] = [0.0, -0.015, 0.0]  # away from the wall: free
    assert pair_update_limits(dx, KEYS, OBSTACLE, positions=x, obstacle_normals=normal)[1] == 0.0
    dx[4] = [0.005, 0.015, 0.0]  # into it by 0.015
    assert pair_update_limits(dx, KEYS, OBSTACLE, positions=x, obstacle_normals=normal)[1] == pytest.approx(0.015)
