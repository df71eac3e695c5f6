"""Deployment parameters and presets: validation, overrides, and the solver settings they give."""

from __future__ import annotations

import argparse
import dataclasses

import pytest
from mpi4py import MPI

from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WALL, WIRE_WIRE
from contour_fenicsx.deploy.crimp import CrimpTarget
from contour_fenicsx.deploy.options import (
    contact_laws,
    contact_options,
    coupled_solver_options,
    crimp_solver_options,
    solver_options,
    stepper_options,
)
from contour_fenicsx.deploy.protocol import CATHETER_0021_RADIUS_MM, PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.run import parameters_from_args
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.solvers import SolverOptions

BEAM_DEFAULTS = SolverOptions(atol=1e-12, update_atol=1e-14)


@pytest.fixture(scope="module")
def full_braid():
    """The braid mesh of the ``full`` preset (2 x 72 wires), on one rank."""
    p = PRESETS["full"]
    return build_braid_mesh(BraidParameters(wires_per_layer=p.wires_per_layer,
                                            max_element_length_mm=p.max_element_length_mm,
                                            proximal_zone_half_angle_deg=p.proximal_zone_half_angle_deg),
                            comm=MPI.COMM_SELF, merge_hub=True, with_diagnostics=False)


def test_every_preset_is_valid_names_itself_and_takes_overrides():
    for name, p in PRESETS.items():
        assert p.preset == name
        assert DeploymentParameters(**p.as_dict()) == p  # the validation accepts it as it is
        assert preset(name) == p
        q = preset(name, axial_step_mm=0.02, friction="r")
        assert q == dataclasses.replace(p, axial_step_mm=0.02, friction="r")


def test_the_full_device_packs_into_its_own_catheter_and_not_into_a_0021_one(full_braid):
    """The full preset's catheter is the one its 2 x 72 wires fit in (the crimp's own check)."""
    p = PRESETS["full"]
    assert p.catheter_radius_mm > CATHETER_0021_RADIUS_MM
    target = CrimpTarget.from_braid(full_braid, lumen_radius_mm=p.catheter_radius_mm)
    assert target.summary["clearance_mm"] > 0
    with pytest.raises(InputError, match="does not fit"):
        CrimpTarget.from_braid(full_braid, lumen_radius_mm=CATHETER_0021_RADIUS_MM)


def test_the_release_of_the_d1_cases_may_last_their_damping_factor_times_longer():
    """The damping sets the pseudo-time scale of the release's creep (docs/deploy.md, "Equilibrium")."""
    for case, factor in (("p0", 1.0), ("p1", 1.0), ("r", 1.0), ("p1d1", 3.0), ("p3d1", 3.0), ("p5d1", 3.0)):
        p = preset("quick", friction=case)
        assert p.release_limit_s() == pytest.approx(factor * p.max_release_time_s), case
    p = preset("quick", friction="p3d1", d1_damping_factor=2.0, max_release_time_s=4.0)
    assert p.release_limit_s() == pytest.approx(8.0)


def test_the_newton_options_follow_the_parameters():
    base = coupled_solver_options(BEAM_DEFAULTS)
    # MUMPS on the AIJ matrix (contact needs both); the beam's update tolerance, its residual one floored
    assert base.linear_solver == "mumps" and base.matrix_type == "aij" and base.factor_nonzeros_only
    assert base.atol == 1e-11 and base.update_atol == BEAM_DEFAULTS.update_atol
    for name in PRESETS:
        p = preset(name)
        o = solver_options(p, BEAM_DEFAULTS, wall=True)
        assert (o.atol, o.rtol, o.line_search) == (p.newton_atol_N, p.newton_rtol, p.newton_line_search)
        assert o.stagnation_atol == p.newton_stagnation_atol_N and o.extra_iterations == p.newton_extra_iterations
        assert o.mumps_ordering == p.mumps_ordering and o.break_cycles
        assert (o.linear_solver, o.factor_nonzeros_only, o.max_iterations) == \
            (base.linear_solver, base.factor_nonzeros_only, base.max_iterations)
    p = preset("quick")
    assert solver_options(p, BEAM_DEFAULTS, wall=True).lagged_blocks == ((1,) if p.wall_tangent_per_step else ())
    # the wall's block is lagged only when there is a wall and the parameters ask for it
    assert solver_options(p, BEAM_DEFAULTS, wall=False).lagged_blocks == ()
    assert solver_options(dataclasses.replace(p, wall_tangent_per_step=False), BEAM_DEFAULTS,
                          wall=True).lagged_blocks == ()
    assert solver_options(dataclasses.replace(p, wall_tangent_per_step=True), BEAM_DEFAULTS,
                          wall=True).lagged_blocks == (1,)
    assert solver_options(preset("quick", mumps_ordering="scotch"), BEAM_DEFAULTS, wall=False).mumps_ordering == "scotch"
    with pytest.raises(InputError, match="mumps_ordering must be one of"):
        DeploymentParameters(mumps_ordering="nested")
    # the crimp's settling: the same options without a wall, but its own line search
    for ls in ("bt", "basic"):
        p = preset("full", crimp_line_search=ls)
        c = crimp_solver_options(p, BEAM_DEFAULTS)
        assert c.line_search == ls
        assert dataclasses.replace(c, line_search=p.newton_line_search) == solver_options(p, BEAM_DEFAULTS, wall=False)


def test_the_stepper_options_cap_the_first_and_smallest_step_at_the_largest():
    p = preset("quick")
    o = stepper_options(p, dt_max=0.1)
    assert o.dt_initial == o.dt_max == 0.1 and o.dt_min == min(p.dt_min_s, 0.1)
    assert stepper_options(p, dt_max=0.1, dt_initial=1.0).dt_initial == 0.1
    assert stepper_options(p, dt_max=0.1, dt_initial=0.01).dt_initial == 0.01
    tiny = stepper_options(p, dt_max=0.1 * p.dt_min_s)
    assert tiny.dt_min == tiny.dt_max == 0.1 * p.dt_min_s
    forced = stepper_options(preset("quick", forced_step_residual_N=0.0), dt_max=0.1)
    assert forced.accept_residual == 0.0 and o.accept_residual == p.forced_step_residual_N
    assert o.accept_below_dt == p.forced_step_below_s


def test_the_contact_laws_scale_each_pair_type_s_penalty_and_smooth_its_onset():
    r = 0.015
    one = preset("quick", wire_wire_penalty_scale=1.0, catheter_penalty_scale=1.0, wall_penalty_scale=1.0)
    ref = contact_laws(one, wire_radius_mm=r)
    laws = contact_laws(preset("quick", wire_wire_penalty_scale=0.3, catheter_penalty_scale=0.1,
                               wall_penalty_scale=2.0, contact_smoothing_wire_radii=0.5, early_mu=0.1),
                        wire_radius_mm=r)
    for kind, factor in ((WIRE_WIRE, 0.3), (WIRE_CATHETER, 0.1), (WIRE_WALL, 2.0)):
        assert laws[kind].penalty_line_N_per_mm2 == pytest.approx(factor * ref[kind].penalty_line_N_per_mm2)
    for kind in laws.pair_types():
        assert laws[kind].smoothing_mm == pytest.approx(0.5 * r) and laws[kind].mu == 0.1


def test_the_contact_tangents_of_the_full_device_come_with_its_residual(full_braid):
    """With the full preset's tangent chunk every wire segment of the 2 x 72 device fits in one chunk, so the
    Jacobian reuses the residual's contact records (ContactOptions.tangent_with_residual)."""
    p = PRESETS["full"]
    o = contact_options(p)
    assert o.tangent_with_residual and o.tangent_chunk == p.contact_tangent_chunk
    assert o.geometric_tangent == p.contact_geometric_tangent and o.exclusion_ramp_mm == p.pole_contact_ramp_mm
    assert contact_options(preset("full", contact_geometric_tangent=True)).geometric_tangent is True
    assert full_braid.mesh.topology.index_map(1).size_global < p.contact_tangent_chunk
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
    with pytest.raises(InputError, match="contact_geometric_tangent must be true or false"):
        DeploymentParameters(contact_geometric_tangent="no")
    for bad in (-0.1, 0.3, float("nan")):  # the hub is let go within the first release period
        with pytest.raises(InputError, match="hub_release_time_s"):
            DeploymentParameters(release_time_s=0.2, hub_release_time_s=bad)


def test_set_none_resets_an_optional_parameter_on_the_command_line():
    """``--set wall_edge_length_mm=none`` gives the bundled case's own mesh, not the preset's (the override
    used to be dropped with the options that were not given)."""

    def args(*sets):
        return argparse.Namespace(preset="quick", overrides=list(sets), wires_per_layer=None, friction=None,
                                  release_height=None)

    own = PRESETS["quick"].wall_edge_length_mm
    assert own is not None and parameters_from_args(args()).wall_edge_length_mm == own
    assert parameters_from_args(args("wall_edge_length_mm=none")).wall_edge_length_mm is None
    assert parameters_from_args(args("wall_edge_length_mm=0.5")).wall_edge_length_mm == 0.5
