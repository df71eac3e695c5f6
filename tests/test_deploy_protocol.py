"""Deployment parameters and presets: values, validation, overrides."""

from __future__ import annotations

import pytest

from contour_fenicsx.deploy.protocol import CATHETER_0021_RADIUS_MM, CATHETER_0027_RADIUS_MM, PRESETS, \
    DeploymentParameters, preset
from contour_fenicsx.errors import InputError


def test_presets_and_their_catheters():
    assert set(PRESETS) == {"quick", "standard", "full"}
    assert PRESETS["quick"].wires_per_layer == 12 and PRESETS["full"].wires_per_layer == 72
    assert PRESETS["quick"].catheter_radius_mm == pytest.approx(0.5 * 0.021 * 25.4, rel=1e-3)
    assert PRESETS["full"].catheter_radius_mm == CATHETER_0027_RADIUS_MM
    # 2 x 72 wires pass the lumen twice: their section would fill 90 % of a 0.021" lumen
    import math

    wire = 2 * 144 * math.pi * 0.015**2
    assert wire / (math.pi * CATHETER_0021_RADIUS_MM**2) > 0.85
    assert wire / (math.pi * CATHETER_0027_RADIUS_MM**2) < 0.6
    for name, p in PRESETS.items():
        assert p.preset == name
    # the full device's nine rings press on the catheter together: a stiffer catheter, and the stagnation floor
    # of its 144 packed wires (docs/deploy.md)
    assert PRESETS["full"].catheter_penalty_scale == 10 * PRESETS["quick"].catheter_penalty_scale
    assert PRESETS["full"].newton_stagnation_atol_N > 0.1 > PRESETS["quick"].newton_stagnation_atol_N


def test_overrides_and_bad_values_are_refused_with_the_name():
    p = preset("quick", wires_per_layer=8, friction="r", release_height_mm=None)
    assert p.wires_per_layer == 8 and p.friction == "r" and p.release_height_mm == PRESETS["quick"].release_height_mm
    with pytest.raises(InputError, match="friction must be one of"):
        DeploymentParameters(friction="p2")
    with pytest.raises(InputError, match="wires_per_layer"):
        DeploymentParameters(wires_per_layer=2)
    with pytest.raises(InputError, match="catheter_radius_mm"):
        DeploymentParameters(catheter_radius_mm=-0.2)
    with pytest.raises(InputError, match="release_height_mm"):
        DeploymentParameters(release_height_mm=float("nan"))
    with pytest.raises(InputError, match="unknown preset"):
        preset("huge")
    with pytest.raises(InputError, match="unknown deployment parameters: colour"):
        preset("quick", colour="red")
    with pytest.raises(InputError, match="max_release_time_s"):
        DeploymentParameters(release_time_s=3.0, max_release_time_s=1.0)
    with pytest.raises(InputError, match="contact_geometric_tangent must be True or False"):
        DeploymentParameters(contact_geometric_tangent="no")
    assert PRESETS["quick"].contact_geometric_tangent is False  # the Gauss-Newton contact tangent by default
    for bad in (-0.1, 0.3, float("nan")):  # the hub is let go within the first release period
        with pytest.raises(InputError, match="hub_release_time_s"):
            DeploymentParameters(release_time_s=0.2, hub_release_time_s=bad)


def test_set_none_resets_an_optional_parameter_on_the_command_line():
    """``--set wall_edge_length_mm=none`` gives the bundled case's own mesh, not the preset's 1.0 mm (the
    override used to be dropped with the options that were not given)."""
    import argparse

    from contour_fenicsx.deploy.run import parameters_from_args

    def args(*sets):
        return argparse.Namespace(preset="quick", overrides=list(sets), wires_per_layer=None, friction=None,
                                  release_height=None)

    assert parameters_from_args(args()).wall_edge_length_mm == PRESETS["quick"].wall_edge_length_mm == 1.0
    assert parameters_from_args(args("wall_edge_length_mm=none")).wall_edge_length_mm is None
    assert parameters_from_args(args("wall_edge_length_mm=0.5")).wall_edge_length_mm == 0.5
