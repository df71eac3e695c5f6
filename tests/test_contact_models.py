"""The contact engine with the production beam and wall models."""

from __future__ import annotations

import dolfinx
import numpy as np
import pytest

from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import ContactContribution, SurfaceBody, WireBody, default_laws
from contour_fenicsx.contact.reference_models import polyline_mesh
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import rectangle

D = 0.03


@pytest.mark.mpi
def test_bodies_from_the_models_match_their_dofs_and_positions(comm):
    s = np.linspace(0, 1, 9)
    mesh, tags = polyline_mesh(comm, [np.column_stack([s, 0 * s, 0 * s]), np.column_stack([0 * s, s, 0.1 + 0 * s])])
    beam = BeamModel(mesh, BeamSection.circular(D))
    beam.w.x.array[:] = np.random.default_rng(comm.rank).normal(size=beam.w.x.array.size)
    beam.w.x.scatter_forward()
    own = WireBody(beam.w, radius_mm=0.5 * D, wire_ids=tags)  # dofs from the dofmap
    fm = WireBody.from_model(beam, radius_mm=0.5 * D, wire_ids=tags)  # the model's translation_dofs()
    np.testing.assert_array_equal(own.node_dofs, fm.node_dofs)
    nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
    np.testing.assert_allclose(fm.positions()[geo], beam.vertex_positions())
    sheet = rectangle(comm, lx=1.0, ly=1.0, nx=4, ny=4)
    wall = WallModel(sheet.mesh, sheet.cell_tags, sheet.facet_tags, options=WallOptions(pressure_direction="normal"))
    wall.U.x.array[:] = np.random.default_rng(7 + comm.rank).normal(size=wall.U.x.array.size)
    wall.U.x.scatter_forward()
    wb = SurfaceBody.from_model(wall)
    assert wb.thickness_mm == wall.parameters.thickness_mm
    nv = sheet.mesh.topology.index_map(0).size_local + sheet.mesh.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(sheet.mesh, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
    np.testing.assert_allclose(wb.positions()[geo], wall.vertex_positions())


@pytest.mark.mpi
def test_a_beam_pressed_on_the_wall_model(comm):
    """A pinned beam pushed onto the clamped Yeoh shell: the wall carries the load through contact,
    Newton converges quadratically with friction, the result does not depend on the partition."""
    sheet = rectangle(comm, lx=2.0, ly=1.0, nx=16, ny=8)
    wall = WallModel(sheet.mesh, sheet.cell_tags, sheet.facet_tags, options=WallOptions(pressure_direction="normal"))
    t = wall.parameters.thickness_mm
    r = 0.5 * D
    laws = default_laws(wire_radius_mm=r, mu=0.3)
    q = 2e-3  # N/mm on the beam
    z0 = 0.5 * t + r - q / laws["wire-wall"].penalty_line_N_per_mm2
    x = np.linspace(0.3, 1.7, 15)
    mesh, tags = polyline_mesh(comm, [np.column_stack([x, 0.45 + 0 * x, z0 + 0 * x])])
    beam = BeamModel(mesh, BeamSection.circular(D))
    ends = lambda X: np.isclose(X[0], 0.3) | np.isclose(X[0], 1.7)  # noqa: E731
    beam.prescribe(ends, displacement=np.zeros(3), components=(0, 1))
    beam.prescribe(lambda X: np.isclose(X[0], 0.3), rotation=np.zeros(3), components=(3,))
    beam.add_distributed_force([0.0, 0.0, -q])
    beam.prepare(1.0, 1.0)
    contact = ContactContribution(wires=[WireBody.from_model(beam, radius_mm=r, wire_ids=tags)],
                                  walls=[SurfaceBody.from_model(wall)], laws=laws)
    Fb, Jb = beam.forms()
    solver = NonlinearSolver([Fb, wall.residual_form()], [beam.w, wall.U],
                             J=[[Jb, None], [None, wall.jacobian_form()]], bcs=beam.bcs + wall.bcs,
                             contributions=[contact] + wall.contributions(),
                             options=SolverOptions(linear_solver="mumps", atol=1e-13, rtol=1e-10),
                             prefix="t_beam_wall_")
    rep = solver.solve()
    assert rep.converged, rep.summary()
    st = contact.commit()
    pr = st.summary["pairs"]["wire-wall"]
    load = q * 1.4
    # the ends hold the beam only along and across its axis: all of the load goes into the wall
    assert abs(pr["normal_force_N"] - load) < 1e-6 * load
    assert pr["max_penetration_mm"] < 0.1 * r
    assert st.summary["wall_contact_area_mm2"]["wall"] > 0
    assert rep.iterations <= 4  # quadratic convergence with friction (measured: 3 on 1 and 2 ranks)
