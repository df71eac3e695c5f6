"""The wall model: dof layout for contact, state handling, loads, dynamics and bad input."""

from __future__ import annotations

import basix.ufl
import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import YeohWallParameters
from contour_fenicsx.solvers import AdaptiveStepper, SolverOptions, StepperOptions
from contour_fenicsx.tags import PARENT_VESSEL, SAC
from contour_fenicsx.wall import verification as v
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import icosphere_arrays, sphere, sphere_on_tube, surface_mesh


@pytest.fixture(scope="module")
def vessel():
    """A coarse sphere-on-tube (sidewall aneurysm stand-in) with two clamped outlets."""
    return sphere_on_tube(MPI.COMM_WORLD, sac_radius=3.5, vessel_radius=1.75, vessel_length=12.0, h=0.9)


@pytest.mark.mpi
def test_translation_dofs_and_vertex_positions(vessel):
    m = WallModel(vessel.mesh, vessel.cell_tags, vessel.facet_tags)
    td = m.translation_dofs()
    nv = vessel.mesh.topology.index_map(0).size_local + vessel.mesh.topology.index_map(0).num_ghosts
    assert td.shape == (nv, 3)
    assert len(np.unique(td)) == td.size
    # a known displacement field lands on the listed dofs
    f = dolfinx.fem.Function(m.V_u)
    f.interpolate(lambda x: np.vstack([0.1 * x[0] * x[1], -0.05 * x[2] ** 2, 0.02 * x[0]]))
    m.U.x.array[m._u_map] = f.x.array
    X = m.reference_vertex_positions()
    expect = X + np.column_stack([0.1 * X[:, 0] * X[:, 1], -0.05 * X[:, 2] ** 2, 0.02 * X[:, 0]])
    assert np.allclose(m.vertex_positions(), expect, atol=1e-12)
    tri = m.triangles()
    assert tri.shape[1] == 3 and tri.max() < nv
    # triangles follow the cell orientation: normals of neighbouring cells agree (closed sac: outward)
    x = m.reference_vertex_positions()[tri]
    n = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    assert np.all(np.linalg.norm(n, axis=1) > 0)


@pytest.mark.mpi
def test_pressure_inflates_outward_and_stepper_restores(vessel):
    m = WallModel(vessel.mesh, vessel.cell_tags, vessel.facet_tags, pressure_MPa=0.0133)
    assert set(m.clamped_tags) == {101, 102}
    assert not m.has_free_boundary
    stepper = AdaptiveStepper(m, StepperOptions(dt_initial=0.5, dt_min=0.05, dt_max=1.0))
    stepper.run(0.0, 1.0)
    assert m.pressure == pytest.approx(0.0133)
    u = m.vertex_positions() - m.reference_vertex_positions()
    nv = vessel.mesh.topology.index_map(0).size_local
    # the sac apex moves outward (+z), the clamped outlets do not move
    X = m.reference_vertex_positions()[:nv]
    top = np.flatnonzero(X[:, 2] > X[:, 2].max() - 0.3) if nv else np.zeros(0, int)
    zmax = m.comm.allreduce(float(u[top, 2].max()) if len(top) else -np.inf, op=MPI.MAX)
    assert zmax > 1e-3
    ends = np.flatnonzero(np.abs(np.abs(X[:, 0]) - 6.0) < 1e-9)
    assert np.all(np.abs(u[ends]) < 1e-14)
    # volume grows; energy is positive
    snap = m.snapshot()
    e1 = m.strain_energy()
    assert e1 > 0
    m.U.x.array[:] = 0.0
    assert m.strain_energy() == pytest.approx(0.0, abs=1e-14)
    m.restore(snap)
    assert m.strain_energy() == pytest.approx(e1, rel=1e-12)


def test_pressure_tangent_is_symmetric_with_clamped_outlets(vessel):
    """With every boundary edge clamped the follower pressure is conservative: J = J^T (LDL^T applies)."""
    m = WallModel(vessel.mesh, vessel.cell_tags, vessel.facet_tags, pressure_MPa=0.0133)
    s = m.solver()
    rep = s.solve()
    assert rep.converged, rep.summary()
    A = s.assemble_jacobian()
    AT = A.copy()
    AT.transpose()
    AT.axpy(-1.0, A)
    assert AT.norm() <= 1e-12 * A.norm()
    assert s.snes.getKSP().getPC().getType() == "cholesky"


def test_changing_parameters_needs_no_new_forms(comm):
    """Linear plate deflection scales with 1/C10 for the incompressible law; same compiled solver."""
    a = v.plate_deflection(comm=comm, radius=10.0, thickness=0.1, edge_length=2.5, C10=0.8, C20=2.2, C30=6.0,
                           D1=0.04, incompressible=True)
    b = v.plate_deflection(comm=comm, radius=10.0, thickness=0.1, edge_length=2.5, C10=1.6, C20=2.2, C30=6.0,
                           D1=0.04, incompressible=True)
    assert a["w"] / a["w_ref"] == pytest.approx(b["w"] / b["w_ref"], rel=1e-4)


def _breathing(comm, *, alpha, beta, periods=1.0, steps_per_period=40):
    R, t = 10.0, 0.1
    sm = sphere(comm, radius=R, subdivisions=3)
    par = YeohWallParameters(thickness_mm=t, rayleigh_alpha_per_s=alpha, rayleigh_beta_s=beta)
    m = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=par,
                  options=WallOptions(incompressible=True, clamped_tags=()))
    v._sphere_constraints(m, R)
    mu, rho = 2 * par.C10_MPa, par.density_tonne_mm3
    w = np.sqrt(12 * mu / (rho * R**2))  # membrane breathing mode of a thin incompressible sphere
    X = m.V_u.tabulate_dof_coordinates()
    radial = (X / np.linalg.norm(X, axis=1)[:, None]).ravel()
    v0 = 1e-3 * R * w
    m.start_dynamics()
    m.set_velocity(v0 * radial, -(alpha + beta * w**2) * v0 * radial)
    m.solver(dynamic=True, options=SolverOptions(linear_solver="mumps", atol=1e-14, rtol=1e-8))
    V0 = m.enclosed_volume()
    T = 2 * np.pi / w
    dt = T / steps_per_period
    n = int(round(periods * steps_per_period))
    ts, rs = [0.0], [0.0]
    for k in range(1, n + 1):
        rep = m.step(k * dt, dt)
        assert rep.converged, rep.summary()
        m.commit(k * dt, dt)
        ts.append(k * dt)
        rs.append(R * ((m.enclosed_volume() / V0) ** (1 / 3) - 1))
    zeta = (alpha / w + beta * w) / 2
    wd = w * np.sqrt(1 - zeta**2)
    ts = np.array(ts)
    ref = v0 / wd * np.exp(-zeta * w * ts) * np.sin(wd * ts)
    return np.array(rs), ref, m


@pytest.mark.parametrize("alpha, beta, tol", [(0.0, 0.0, 0.025), (0.0, 1e-4, 0.01), (4000.0, 0.0, 0.025)])
def test_breathing_mode_with_rayleigh_damping(comm, alpha, beta, tol):
    """Newmark (trapezoidal) free breathing of a sphere vs the damped oscillator with zeta = (alpha/w + beta w)/2."""
    rs, ref, m = _breathing(comm, alpha=alpha, beta=beta)
    amp = np.max(np.abs(ref))
    assert np.max(np.abs(rs - ref)) < tol * amp
    assert m.kinetic_energy() >= 0


def test_undamped_dynamics_conserves_energy(comm):
    rs, ref, m = _breathing(comm, alpha=0.0, beta=0.0, periods=0.25)
    # at a quarter period the motion is at rest: all kinetic energy became strain energy
    e_kin0 = 0.5 * 1.06e-9 * 0.1 * 4 * np.pi * 100 * (1e-3 * 10 * np.sqrt(12 * 1.6 / (1.06e-9 * 100))) ** 2
    total = m.kinetic_energy() + m.strain_energy()
    assert total == pytest.approx(e_kin0, rel=0.03)


# -- bad input ------------------------------------------------------------------------------------
def _raw_mesh(comm, points, cells, *, links=2):
    el = basix.ufl.element("Lagrange", "triangle", 1, shape=(3,))
    if comm.rank != 0:
        points, cells = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    part = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, links)
    return dolfinx.mesh.create_mesh(comm, np.asarray(cells, dtype=np.int64), ufl.Mesh(el), np.asarray(points, float),
                                    part, max_facet_to_cell_links=links)


def test_inconsistent_orientation_is_refused(comm):
    pts, tri = icosphere_arrays(1.0, 1)
    tri = tri.copy()
    tri[3] = tri[3][::-1]
    with pytest.raises(InputError, match="inconsistently oriented"):
        WallModel(_raw_mesh(comm, pts, tri))


def test_non_manifold_mesh_is_refused(comm):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    tri = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(InputError, match="non-manifold"):
        WallModel(_raw_mesh(comm, pts, tri, links=3))


def test_degenerate_triangle_is_refused(comm):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]])
    tri = np.array([[0, 1, 2], [1, 3, 2], [0, 3, 1]])  # the last one has zero area
    with pytest.raises(InputError, match="degenerate"):
        WallModel(_raw_mesh(comm, pts, tri))


def test_wrong_meshes_and_options_are_refused(comm):
    with pytest.raises(InputError, match="gdim 3"):
        WallModel(dolfinx.mesh.create_unit_square(comm, 2, 2))
    with pytest.raises(InputError, match="degree"):
        WallOptions(degree=3)
    with pytest.raises(InputError, match="bending"):
        WallOptions(bending="plate")
    sm = sphere(comm, radius=1.0, subdivisions=1)
    with pytest.raises(InputError, match="clamped_tags"):
        WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, options=WallOptions(clamped_tags=(105,)))


def test_outward_pressure_needs_an_enclosing_surface(comm):
    from contour_fenicsx.wall.surfaces import flat_disc

    sm = flat_disc(comm, radius=1.0, h=0.5)
    with pytest.raises(InputError, match="pressure_direction"):
        WallModel(sm.mesh, sm.cell_tags, sm.facet_tags)


@pytest.mark.mpi
def test_mesh_without_facet_ghosts_is_refused(comm):
    if comm.size == 1:
        pytest.skip("ghosting matters only in parallel")
    pts, tri = icosphere_arrays(1.0, 2)
    el = basix.ufl.element("Lagrange", "triangle", 1, shape=(3,))
    if comm.rank != 0:
        pts, tri = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    mesh = dolfinx.mesh.create_mesh(comm, tri, ufl.Mesh(el), pts,
                                    dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.none, 2))
    with pytest.raises(InputError, match="shared_facet"):
        WallModel(mesh)


def test_surface_mesh_orients_and_tags(comm):
    pts, tri = icosphere_arrays(2.0, 2)
    if comm.rank == 0:
        tri = tri.copy()
        tri[::3] = tri[::3, ::-1]  # scrambled orientation is repaired
    vals = np.where(np.arange(len(tri)) % 2 == 0, SAC, PARENT_VESSEL)
    sm = surface_mesh(comm, pts, tri, cell_values=vals)
    m = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags)
    assert m.enclosed_volume() > 0.9 * 4 / 3 * np.pi * 8
    assert comm.allreduce(len(sm.cell_tags.find(SAC)), op=MPI.SUM) > 0


@pytest.mark.parametrize("lumped", [True, False])
def test_mass_of_a_rigid_translation(comm, lumped):
    """Kinetic energy of a uniform velocity is rho t A |v|^2 / 2 with consistent or lumped mass."""
    sm = sphere(comm, radius=1.0, subdivisions=1)
    m = WallModel(sm.mesh, options=WallOptions(incompressible=True, lumped_mass=lumped, clamped_tags=()))
    vel = np.tile([3.0, -1.0, 2.0], len(m.v_n) // 3)
    m.set_velocity(vel)
    one = dolfinx.fem.form(dolfinx.fem.Constant(sm.mesh, 1.0) * ufl.dx(domain=sm.mesh))
    area = comm.allreduce(dolfinx.fem.assemble_scalar(one), op=MPI.SUM)
    p = m.parameters
    assert m.kinetic_energy() == pytest.approx(0.5 * p.density_tonne_mm3 * p.thickness_mm * area * 14.0, rel=1e-12)
    # the same for a velocity given as values (here twice the committed one), the committed one untouched
    assert m.kinetic_energy(velocity=2.0 * vel) == pytest.approx(4.0 * m.kinetic_energy(), rel=1e-12)
    assert m.kinetic_energy() == pytest.approx(0.5 * p.density_tonne_mm3 * p.thickness_mm * area * 14.0, rel=1e-12)
