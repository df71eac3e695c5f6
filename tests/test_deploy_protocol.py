"""Deployment parameters and presets: values, validation, overrides."""

from __future__ import annotations

import pytest

from contour_fenicsx.deploy.protocol import (
    CATHETER_0021_RADIUS_MM,
    CATHETER_0027_RADIUS_MM,
    PRESETS,
    DeploymentParameters,
    preset,
)
from contour_fenicsx.errors import InputError


def test_presets_and_their_catheters():
    assert set(PRESETS) == {"quick", "standard", "full"}
    assert PRESETS["quick"].wires_per_layer == 8 and PRESETS["full"].wires_per_layer == 72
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
    # and a stiffer wire-wire penalty, which keeps its packed legs off the penetration bound (docs/deploy.md)
    assert PRESETS["full"].wire_wire_penalty_scale == pytest.approx(3 * PRESETS["quick"].wire_wire_penalty_scale)
    # the full device's Jacobian factorizes 2.7 times faster with METIS; the small one's analyses are cheaper with
    # QAMD (docs/deploy.md)
    assert PRESETS["full"].mumps_ordering == "metis"
    # the full device's blooming takes fewer Newton iterations with a looser cap near contact (docs/deploy.md)
    caps = {k: p.max_translation_update_wire_radii for k, p in PRESETS.items()}
    assert caps == {"quick": 0.25, "standard": 0.25, "full": 0.5}
    assert PRESETS["quick"].mumps_ordering == PRESETS["standard"].mumps_ordering == "qamd"


def test_the_coupled_newton_solve_orders_with_the_preset_s_mumps_ordering():
    from types import SimpleNamespace

    from contour_fenicsx.deploy.driver import Deployment
    from contour_fenicsx.solvers import SolverOptions

    beam = SimpleNamespace(default_solver_options=lambda: SolverOptions(atol=1e-12, update_atol=1e-14))
    for name in ("quick", "full"):
        run = SimpleNamespace(p=preset(name))
        o = Deployment._solver_options(run, beam, wall=True)
        assert o.mumps_ordering == PRESETS[name].mumps_ordering and o.linear_solver == "mumps"
        assert o.lagged_blocks == (1,) and o.factor_nonzeros_only
    assert Deployment._solver_options(SimpleNamespace(p=preset("quick", mumps_ordering="scotch")), beam,
                                      wall=False).mumps_ordering == "scotch"
    with pytest.raises(InputError, match="mumps_ordering must be one of"):
        DeploymentParameters(mumps_ordering="nested")


def test_the_contact_tangents_of_the_full_device_come_with_its_residual():
    """With the deployment's tangent chunk every wire segment of the 2 x 72 device fits in one chunk, so the
    Jacobian reuses the residual's contact records (ContactOptions.tangent_with_residual)."""
    from types import SimpleNamespace

    from contour_fenicsx.deploy.driver import Deployment

    o = Deployment._contact_options(SimpleNamespace(p=preset("full")))
    assert o.tangent_with_residual and o.tangent_chunk == PRESETS["full"].contact_tangent_chunk
    assert o.geometric_tangent is False and o.exclusion_ramp_mm == PRESETS["full"].pole_contact_ramp_mm
    from mpi4py import MPI

    from meshes.braid import BraidParameters, build_braid_mesh

    p = PRESETS["full"]
    bm = build_braid_mesh(BraidParameters(wires_per_layer=p.wires_per_layer,
                                          max_element_length_mm=p.max_element_length_mm,
                                          proximal_zone_half_angle_deg=p.proximal_zone_half_angle_deg),
                          comm=MPI.COMM_SELF, merge_hub=True, with_diagnostics=False)
    assert 15000 < bm.mesh.topology.index_map(1).size_global < p.contact_tangent_chunk  # 19296 segments
    with pytest.raises(InputError, match="contact_tangent_chunk"):
        DeploymentParameters(contact_tangent_chunk=0)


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
