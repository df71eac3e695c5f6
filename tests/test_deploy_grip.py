"""The catheter's grip on the crimped part: weights from the tip position, held positions with the hub."""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.deploy.grip import CatheterGrip, cubic_smoothstep
from contour_fenicsx.errors import InputError


class _Wire:
    """The part of a beam model the grip uses: ten vertices on the z axis, 0.1 mm apart."""

    comm = MPI.COMM_SELF
    n_vertices = 10
    owned_vertices = 10

    def __init__(self):
        self.x = np.column_stack([np.zeros(10), np.zeros(10), 0.1 * np.arange(10)])

    def vertex_positions(self):
        return self.x.copy()


def test_weights_fall_from_one_to_zero_over_the_ramp_before_the_tip_and_follow_the_hub():
    wire = _Wire()
    push = np.array([0.0, 0.0, 0.2])
    grip = CatheterGrip(wire, stiffness_N_per_mm=50.0, ramp_mm=0.4, hub_displacement=lambda t: t * push,
                        exclude=np.array([0]))
    grip.hold(0.0)
    grip.set_time(0.0, tip_mm=0.6, axis_point=np.zeros(3), axis_direction=np.array([0.0, 0.0, 1.0]))
    z = wire.x[:, 2]
    expected = cubic_smoothstep((0.6 - z) / 0.4)
    expected[0] = 0.0  # the hub is never held
    np.testing.assert_allclose(grip.weight, expected)
    assert grip.weight[1] == 1.0 and grip.weight[6] == 0.0 and 0 < grip.weight[4] < 1
    # one unit of time later the held positions moved with the hub, and the tip retracted by 0.2 mm
    grip.set_time(1.0, tip_mm=0.4, axis_point=np.zeros(3), axis_direction=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(grip.offset, push)
    expected = cubic_smoothstep((0.4 - (z + 0.2)) / 0.4)
    expected[0] = 0.0
    np.testing.assert_allclose(grip.weight, expected)
    snap = grip.snapshot()
    grip.release_all()
    assert not grip.active and grip.weight.max() == 0.0
    grip.restore(snap)
    assert grip.active and np.allclose(grip.weight, expected)
    assert grip.held_count() == int(np.count_nonzero(expected > 0))


def test_bad_grip_parameters_are_refused():
    with pytest.raises(InputError, match="stiffness"):
        CatheterGrip(_Wire(), stiffness_N_per_mm=0.0, ramp_mm=0.4, hub_displacement=lambda t: np.zeros(3))
    with pytest.raises(InputError, match="ramp"):
        CatheterGrip(_Wire(), stiffness_N_per_mm=1.0, ramp_mm=-1.0, hub_displacement=lambda t: np.zeros(3))


def test_the_grip_ramp_is_the_cubic_smoothstep():
    """``3 s^2 - 2 s^3`` clipped to [0, 1]: C1, not the braid's quintic taper."""
    s = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(cubic_smoothstep(s), [0.0, 0.0, 0.15625, 0.5, 1.0, 1.0], rtol=0, atol=1e-15)
