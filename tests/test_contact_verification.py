"""Contact verification cases (the functions behind ``contour-fenicsx verify``)."""

from __future__ import annotations

import math

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WireBody
from contour_fenicsx.contact.reference_models import polyline_mesh
from contour_fenicsx.contact.verification import run_bounce, run_capstan, run_crossed_beams, run_press_pull


@pytest.mark.mpi
@pytest.mark.parametrize("mu,wrap", [(0.3, 180.0), (0.5, 90.0)])
def test_capstan_tension_ratio(comm, mu, wrap):
    res = run_capstan(comm=comm, mu=mu, wrap_angle=wrap, elements_per_radian=20, steps=6)
    assert res["passed"], res
    assert abs(res["computed"]["tension_ratio"] - math.exp(mu * math.radians(wrap))) < 0.02 * math.exp(
        mu * math.radians(wrap))
    # the whole wrap slides at the end
    assert res["computed"]["slipping_points"] > 0 and res["computed"]["sticking_points"] == 0


@pytest.mark.mpi
def test_capstan_is_the_same_serially_and_in_parallel(comm, serial_section):
    """The case run on all ranks equals the case run on each rank alone."""
    kw = dict(mu=0.3, wrap_angle=120.0, elements_per_radian=10, steps=3)
    par = run_capstan(comm=comm, **kw)
    with serial_section(comm):
        ser = run_capstan(comm=MPI.COMM_SELF, **kw)
    assert par["computed"]["newton_iterations"] == ser["computed"]["newton_iterations"]
    assert abs(par["computed"]["tension_ratio"] - ser["computed"]["tension_ratio"]) < 1e-10


def test_capstan_frictionless_keeps_the_tension(comm):
    res = run_capstan(comm=comm, mu=0.0, wrap_angle=180.0, elements_per_radian=10, steps=2)
    assert res["passed"], res
    assert abs(res["computed"]["tension_ratio"] - 1.0) < 1e-3


@pytest.mark.mpi
@pytest.mark.parametrize("partner", ["plane", "catheter", "wire", "crossing", "wall"])
def test_press_pull_sticks_below_and_slides_at_mu_N(comm, partner):
    res = run_press_pull(comm=comm, partner=partner)
    assert res["passed"], res
    c = res["computed"]
    mu_N = res["reference"]["friction_force_N"][-1]  # mu times the normal force of the last state
    # stick at 1/4 and 1/2 of the elastic slip limit, slide beyond it
    assert c["slipping_points"][0] == 0 and c["sticking_points"][0] > 0
    assert c["sticking_points"][-1] == 0 and c["slipping_points"][-1] > 0
    assert c["friction_force_N"][0] < 0.5 * mu_N
    assert abs(c["friction_force_N"][-1] - mu_N) < 1e-3 * mu_N


@pytest.mark.mpi
def test_bounce_conserves_energy(comm):
    res = run_bounce(comm=comm, steps_per_contact=40)
    assert res["passed"], res
    assert res["computed"]["max_energy_drift"] < 1e-3
    assert res["rel_error"]["rebound_velocity"] < 1e-3


def test_bounce_energy_error_falls_with_the_time_step(comm):
    coarse = run_bounce(comm=comm, steps_per_contact=20)["computed"]["max_energy_drift"]
    fine = run_bounce(comm=comm, steps_per_contact=40)["computed"]["max_energy_drift"]
    assert fine < 0.25 * coarse


@pytest.mark.mpi
def test_crossed_beams(comm):
    res = run_crossed_beams(comm=comm)
    assert res["passed"], res
    assert res["rel_error"]["contact_force"] < 1e-8
    assert res["computed"]["active_points"] == 1


@pytest.mark.mpi
def test_wire_body_dofs_match_the_beam_models(comm):
    """The dofs the engine derives from the dofmap are the beam model's translation_dofs()."""
    s = np.linspace(0, 1, 9)
    mesh, tags = polyline_mesh(comm, [np.column_stack([s, 0 * s, 0 * s]), np.column_stack([0 * s, s, 0.1 + 0 * s])])
    model = BeamModel(mesh, BeamSection.circular(0.03))
    body = WireBody(model.w, radius_mm=0.015, wire_ids=tags)
    nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
    np.testing.assert_array_equal(body.node_dofs[geo], model.translation_dofs())
    np.testing.assert_allclose(body.positions()[geo], model.vertex_positions())
