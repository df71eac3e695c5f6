"""BeamModel behaviour: zero residual of curved/twisted references, objectivity,
rotations far past 2 pi, 3D large rotations, the dof layout, state handling, bad input."""

from __future__ import annotations

import math

import basix.ufl
import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.fields import QuadratureField
from contour_fenicsx.beam.meshes import END, START, curve_mesh, helix, straight_line, wires_mesh
from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact.reference_models import polyline_mesh
from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.materials import NitinolParameters

WIRE = BeamSection.circular(0.03)  # a braid wire, paper's Nitinol


def _braid_like_wire(n: int, *, degree: int) -> np.ndarray:
    """A wire on a 3.5 mm sphere from near one pole towards the other, winding in azimuth,
    with a radial over/under undulation (a braid-like curved and twisted curve)."""
    s = np.linspace(0.05, 0.45, n * degree + 1)
    pol = math.pi * np.sin(math.pi * s)
    az = 2.0 * math.pi * 0.4 * s
    r = 3.5 + 0.03 * np.cos(2 * math.pi * 18 * s) * np.cos(math.pi * s)
    return np.stack([r * np.sin(pol) * np.cos(az), r * np.sin(pol) * np.sin(az), r * np.cos(pol)], axis=1)


def _radial(x):
    return x / np.linalg.norm(x, axis=0)


@pytest.mark.mpi
@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("normal", ["radial", "default"])
def test_unloaded_braid_wire_has_zero_residual(comm, degree, normal):
    nodes = _braid_like_wire(120, degree=degree) if comm.rank == 0 else np.zeros((0, 3))
    wm = wires_mesh(comm, [nodes] if comm.rank == 0 else [], degree=degree)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags,
                      reference_normal=_radial if normal == "radial" else None, prefix=f"t_zero_{degree}_")
    r = model.residual_array("static")
    scale = WIRE.EA_N + WIRE.EI2_Nmm2 / model.h_min
    norm = math.sqrt(comm.allreduce(float(r @ r), op=MPI.SUM))
    assert norm < 1e-13 * scale
    assert abs(model.strain_energy()) < 1e-28 * scale
    # a clamped, unloaded wire stays where it is: Newton converges immediately
    model.clamp(START)
    rep = model.step(1.0, 1.0)
    assert rep.converged and rep.iterations <= 1
    assert np.abs(model.w.x.array).max() < 1e-12


def test_reference_normal_array_and_errors(comm):
    wm = curve_mesh(comm, helix(1.0, 0.5, 1.0), 12)
    x = wm.mesh.geometry.x
    normals = np.c_[x[:, 0], x[:, 1], np.zeros(len(x))]  # radial direction of the helix axis
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, reference_normal=normals)
    L0 = model.Lambda_0
    assert np.allclose(np.einsum("cpij,cpik->cpjk", L0, L0), np.eye(3), atol=1e-14)
    with pytest.raises(InputError, match="one row per local geometry node"):
        BeamModel(wm.mesh, WIRE, reference_normal=normals[:-1])
    line = curve_mesh(comm, straight_line([0, 0, 0], [1, 1, 0]), 4)
    along = lambda X: np.stack([np.ones_like(X[0]), np.ones_like(X[0]), np.zeros_like(X[0])])  # noqa: E731
    with pytest.raises(InputError, match="parallel to the wire tangent"):
        BeamModel(line.mesh, WIRE, reference_normal=along)
    aniso = BeamSection.rectangular(0.03, 0.05, E_MPa=5e4, nu=0.33)
    with pytest.raises(InputError, match="reference_normal"):
        BeamModel(wm.mesh, aniso)


def _rigid_rotation(model: BeamModel, psi: np.ndarray, centre: np.ndarray) -> None:
    """Superpose a rigid rotation exp(psi) about ``centre`` on the committed state (then commit)."""
    Q = _so3.expm(psi[None])[0]
    a = model.w.x.array.reshape(-1, 6)
    X = model.X_nodes
    x = X + a[:, :3]
    a[:, :3] = (x - centre) @ Q.T + centre - X
    a[:, 3:] = psi


@pytest.mark.mpi
@pytest.mark.parametrize("degree", [1, 2])
def test_objectivity_under_superposed_rigid_rotation(comm, degree):
    """A rigid rotation of a deformed (non-equilibrium) state leaves the energy unchanged and
    rotates the internal forces and moments, nodal and at the quadrature points; repeated
    past 2 pi."""
    wm = curve_mesh(comm, helix(1.0, 0.5, 1.5), 18, degree=degree)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, prefix=f"t_obj_{degree}_")
    X = model.X_nodes
    model.w.x.array.reshape(-1, 6)[:, :3] = 0.05 * np.sin(3 * X)
    model.w.x.array.reshape(-1, 6)[:, 3:] = 0.3 * np.cos(2 * X[:, ::-1])
    model.commit(0.0, 1.0)
    E0 = model.strain_energy()
    r0 = model.residual_array("static").reshape(-1, 6)
    n0, m0 = model.stress_resultants()
    assert E0 > 0 and np.abs(r0).max() > 0
    psi = np.array([0.9, -1.3, 2.0])  # 2.55 rad
    Q = _so3.expm(psi[None])[0]
    centre = np.array([0.3, -0.2, 0.5])
    _rigid_rotation(model, psi, centre)
    assert math.isclose(model.strain_energy(), E0, rel_tol=1e-12)
    model.commit(1.0, 1.0)
    r1 = model.residual_array("static").reshape(-1, 6)
    scale = np.abs(r0).max()
    assert np.abs(r1[:, :3] - r0[:, :3] @ Q.T).max() < 1e-11 * scale
    assert np.abs(r1[:, 3:] - r0[:, 3:] @ Q.T).max() < 1e-11 * scale
    n1, m1 = model.stress_resultants()
    assert np.abs(n1 - n0 @ Q.T).max() < 1e-11 * np.abs(n0).max()
    assert np.abs(m1 - m0 @ Q.T).max() < 1e-11 * np.abs(m0).max()
    for _ in range(4):  # four more increments of 2.55 rad: 12.7 rad in total
        _rigid_rotation(model, psi, centre)
        model.commit(1.0, 1.0)
    assert math.isclose(model.strain_energy(), E0, rel_tol=1e-11)


@pytest.mark.mpi
def test_free_helix_follows_prescribed_rigid_rotation_past_two_pi(comm):
    """One end of a free helix driven through 3.2 turns about a skew axis: the whole wire turns
    rigidly (zero strain energy, positions on the rigid map)."""
    wm = curve_mesh(comm, helix(1.0, 0.8, 2.0), 30)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, prefix="t_rigid_")
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    total = 2 * math.pi * 3.2
    centre = np.array([1.0, 0.0, 0.0])  # the START vertex
    Q = lambda t: _so3.expm((t * total * axis)[None])[0]  # noqa: E731
    model.prescribe(START, displacement=lambda t, X: (X - centre) @ Q(t).T + centre - X,
                    rotation=lambda t: t * total * axis)
    model.solve_path(1.0)
    x = model.vertex_positions()
    expected = (model.X_vertices - centre) @ Q(1.0).T + centre
    assert np.abs(x - expected).max() < 1e-9
    assert abs(model.strain_energy()) < 1e-18
    R = model.vertex_rotations()
    assert np.abs(R - Q(1.0)).max() < 1e-9


@pytest.mark.parametrize("degree,n", [(1, 48), (2, 24)])
def test_helix_twisted_past_two_pi_and_back(comm, degree, n):
    """A clamped helix whose far end is turned 1.25 revolutions about the axis and back
    converges all the way and returns to the reference (path dependence of interpolated
    incremental rotations: small, shrinking with h)."""
    wm = curve_mesh(comm, helix(1.0, 0.8, 2.0), n, degree=degree)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, prefix=f"t_twist_{degree}_")
    model.clamp(START)
    angle = 2 * math.pi * 1.25
    model.prescribe(END, rotation=lambda t: np.array([0.0, 0.0, angle * (t if t <= 1 else 2 - t)]))
    model.solve_path(1.0)
    assert model.strain_energy() > 0.1 * WIRE.GJ_Nmm2
    model.solve_path(2.0)
    drift = np.abs(model.vertex_positions() - model.X_vertices).max()
    assert drift < (1e-4 if degree == 1 else 2e-6)


@pytest.mark.mpi
@pytest.mark.parametrize("turns", [1.0, 2.0])
def test_rollup_then_out_of_plane_push(comm, turns):
    """3D large rotations: roll up into full circles, then push the tip out of plane."""
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 20 * int(turns))
    sec = BeamSection(EA_N=1e4, GA2_N=1e4, GA3_N=1e4, GJ_Nmm2=1.0, EI2_Nmm2=1.0, EI3_Nmm2=1.0)
    model = BeamModel(wm.mesh, sec, vertex_tags=wm.vertex_tags, prefix=f"t_push_{int(turns)}_")
    model.clamp(START)
    model.add_point_moment(END, [0, 0, 2 * math.pi * turns], amplitude=lambda t: min(t, 1.0))
    model.solve_path(1.0)
    tip = model.vertices(END)
    x_rolled = model.vertex_positions()[tip]
    model.add_point_force(END, [0, 0, 20.0], amplitude=lambda t: max(t - 1.0, 0.0))
    records = model.solve_path(2.0)
    assert records[-1].t == pytest.approx(2.0)
    x = model.vertex_positions()[tip]
    moved = comm.allreduce(float(np.abs(x - x_rolled).max()) if len(x) else 0.0, op=MPI.MAX)
    off_plane = comm.allreduce(float(np.abs(model.vertex_positions()[:, 2]).max()), op=MPI.MAX)
    assert moved > 0.05 and off_plane > 0.05  # the ring was pushed out of its plane


@pytest.mark.parametrize("degree", [1, 2])
def test_translation_dofs_and_vertex_positions(comm, degree):
    wm = curve_mesh(comm, helix(1.0, 0.5, 1.0), 8, degree=degree)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags)
    dofs = model.translation_dofs()
    assert dofs.shape == (model.n_vertices, 3)
    f = lambda X: np.stack([X[0] ** 2, X[1] - 2 * X[2], X[0] * X[1], X[2], -X[0], X[1]])  # noqa: E731
    model.w.interpolate(f)
    X = model.X_vertices
    assert np.allclose(model.w.x.array[dofs], f(X.T)[:3].T, atol=1e-14)
    assert np.allclose(model.vertex_positions(), X + f(X.T)[:3].T, atol=1e-14)
    assert np.allclose(model.w.x.array[dofs + 3], f(X.T)[3:].T, atol=1e-14)  # rotations follow at +3


def test_snapshot_restore_and_reset_of_dtheta(comm):
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 8)
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, dynamics=NewmarkParameters(),
                      damping=RayleighDamping(1.0, 1e-5), prefix="t_snap_")
    model.clamp(START)
    model.add_point_force(END, [0.0, 1e-4, 0.0])
    snap = model.snapshot()
    before = {k: v.copy() for k, v in snap.arrays.items()}
    rep = model.step(0.5, 0.5)
    assert rep.converged and np.abs(model.w.x.array.reshape(-1, 6)[:, 3:]).max() > 0
    model.restore(snap)
    for k, v in model.snapshot().arrays.items():
        assert np.array_equal(v, before[k]), k
    model.solve_step(0.5)
    assert model.t == 0.5
    assert np.abs(model.w.x.array.reshape(-1, 6)[:, 3:]).max() == 0.0  # dtheta reset at commit
    assert np.abs(model.w.x.array.reshape(-1, 6)[:, :3]).max() > 0  # u keeps the total displacement


def test_bad_input_is_reported(comm):
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 4)
    with pytest.raises(InputError, match="EA_N"):
        BeamSection(EA_N=0.0, GA2_N=1, GA3_N=1, GJ_Nmm2=1, EI2_Nmm2=1, EI3_Nmm2=1)
    with pytest.raises(InputError, match="GJ_Nmm2"):
        BeamSection(EA_N=1.0, GA2_N=1, GA3_N=1, GJ_Nmm2=-2, EI2_Nmm2=1, EI3_Nmm2=1)
    with pytest.raises(InputError, match="diameter_mm"):
        BeamSection.circular(-0.03)
    with pytest.raises(InputError, match="E_A_MPa"):
        BeamSection.circular(0.03, NitinolParameters(E_A_MPa=0.0))
    model = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags)
    with pytest.raises(InputError, match="vertex tag 7 does not exist; tags present: \\[1, 2\\]"):
        model.add_point_force(7, [1.0, 0, 0])
    with pytest.raises(InputError, match="no cell_tags"):
        model.add_distributed_force([0, 0, 1.0], cell_tag=3)
    with pytest.raises(InputError, match="selects no vertex"):
        model.clamp(lambda x: x[0] > 5.0)
    with pytest.raises(InputError, match="dynamics"):
        BeamModel(wm.mesh, BeamSection(EA_N=1, GA2_N=1, GA3_N=1, GJ_Nmm2=1, EI2_Nmm2=1, EI3_Nmm2=1),
                  dynamics=NewmarkParameters())
    with pytest.raises(InputError, match="1D mesh in 3D"):
        BeamModel(dolfinx.mesh.create_unit_square(comm, 2, 2), WIRE)


def test_diverging_solves_report_step_history_and_advice(comm):
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 10)
    free = BeamModel(wm.mesh, WIRE, vertex_tags=wm.vertex_tags, prefix="t_free_")
    free.add_point_force(END, [0.0, 1e-3, 0.0])  # nothing holds the wire
    with pytest.raises(ConvergenceError, match="held against rigid motion") as err:
        free.solve_step(1.0)
    assert "residual_norms" in err.value.diagnostics and err.value.diagnostics["t"] == 1.0
    assert free.t == 0.0 and np.abs(free.w.x.array).max() == 0.0  # restored
    sec = BeamSection(EA_N=1e4, GA2_N=1e4, GA3_N=1e4, GJ_Nmm2=1.0, EI2_Nmm2=1.0, EI3_Nmm2=1.0)
    big = BeamModel(wm.mesh, sec, vertex_tags=wm.vertex_tags, prefix="t_big_")
    big.clamp(START)
    big.add_point_moment(END, [0.0, 0.0, 4 * math.pi])  # two turns in one step
    with pytest.raises(ConvergenceError, match="rotation increment|Newton"):
        big.solve_step(1.0)
    big.solve_path(1.0)  # the adaptive stepper cuts the steps and gets there
    assert big.t == 1.0


def test_inelastic_curvature_and_field_stiffness_hooks(comm):
    """The superelasticity hooks: an inelastic curvature K_p = (0, 0, 2 pi / L) makes a
    clamped, unloaded wire roll into a stress-free circle; a stiffness given as a
    quadrature field (EI doubled) halves the curvature under an end moment."""
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 20)
    sec = BeamSection(EA_N=1e4, GA2_N=1e4, GA3_N=1e4, GJ_Nmm2=1.0, EI2_Nmm2=1.0, EI3_Nmm2=1.0)
    model = BeamModel(wm.mesh, sec, vertex_tags=wm.vertex_tags, prefix="t_hook_")
    model.clamp(START)
    n = 8
    for k in range(1, n + 1):
        model.K_p.assign(np.array([0.0, 0.0, 2 * math.pi * k / n]))
        model.solve_step(float(k))
    tip = model.vertices(END)
    x = model.vertex_positions()[tip]
    assert np.abs(x).max(initial=0.0) < 1e-10  # back at the clamp: a full circle
    assert abs(model.strain_energy()) < 1e-18
    # stiffness from a quadrature field
    EI = QuadratureField(wm.mesh, model.q_stiffness, (), "EI")
    EI.assign(2.0)
    model2 = BeamModel(wm.mesh, sec, vertex_tags=wm.vertex_tags, prefix="t_hook2_")
    model2.set_section_stiffness(C_M=ufl.as_vector([1.0, EI.function, EI.function]))
    model2.clamp(START)
    model2.add_point_moment(END, [0.0, 0.0, 2 * math.pi * 2.0])  # EI = 2: one turn
    model2.solve_path(1.0)
    x = model2.vertex_positions()[model2.vertices(END)]
    assert np.abs(x).max(initial=0.0) < 1e-10
    with pytest.raises(InputError, match="3-vector"):
        model2.set_section_stiffness(C_N=ufl.as_vector([1.0, 2.0]))


@pytest.mark.mpi
def test_junction_of_three_wires(comm):
    """Three unit arms meeting at one vertex (a vertex shared by three cells), outer ends
    clamped, a load P out of plane at the junction. By symmetry the junction does not turn,
    so each arm is a clamped-guided beam carrying P/3: with P1 and one Gauss point the nodal
    deflection is P/36 (1 - 1/N^2) (EI = 1) plus the shear part P/(3 GA)."""
    n = 8
    pts, cells = [np.zeros((1, 3))], []
    for k in range(3):
        ang = 2 * math.pi * k / 3
        pts.append(np.outer(np.arange(1, n + 1) / n, [math.cos(ang), math.sin(ang), 0.0]))
        base = 1 + k * n
        cells += [[0 if i == 0 else base + i - 1, base + i] for i in range(n)]
    x = np.concatenate(pts) if comm.rank == 0 else np.zeros((0, 3))
    c = np.array(cells, dtype=np.int64) if comm.rank == 0 else np.zeros((0, 2), dtype=np.int64)
    mesh = dolfinx.mesh.create_mesh(comm, c, basix.ufl.element("Lagrange", "interval", 1, shape=(3,)), x,
                                    max_facet_to_cell_links=3)
    sec = BeamSection(EA_N=1e4, GA2_N=1e4, GA3_N=1e4, GJ_Nmm2=1.0, EI2_Nmm2=1.0, EI3_Nmm2=1.0)
    model = BeamModel(mesh, sec, prefix="t_junction_")
    model.clamp(lambda X: np.isclose(np.linalg.norm(X, axis=0), 1.0))
    centre = lambda X: np.linalg.norm(X, axis=0) < 1e-12  # noqa: E731
    P = 1e-3
    model.add_point_force(centre, [0.0, 0.0, P])
    model.solve_path(1.0)
    w = model.vertex_positions()[model.vertices(centre)][:, 2]
    w = comm.allreduce(float(w[0]) if len(w) else -np.inf, op=MPI.MAX)
    expected = P / 36 * (1 - 1 / n**2) + P / (3 * sec.GA2_N)
    assert abs(w - expected) < 1e-5 * expected


def test_clear_conditions_and_set_damping(comm):
    """Removing a held end frees it (new Dirichlet set); damping changes in place and is validated."""
    s = np.linspace(0.0, 1.0, 11)
    mesh, _ = polyline_mesh(comm, [np.column_stack([s, 0 * s, 0 * s])])
    sec = BeamSection.circular(0.03)
    beam = BeamModel(mesh, sec, dynamics=NewmarkParameters(), damping=RayleighDamping(alpha_per_s=1.0))
    beam.clamp(lambda X: np.isclose(X[0], 0.0))
    beam.prescribe(lambda X: np.isclose(X[0], 1.0), displacement=np.array([0.0, 0.01, 0.0]))
    assert sum(len(bc.dof_indices()[0]) for bc in beam.bcs) > 0
    beam.clear_conditions()
    assert beam.bcs == []
    beam.set_damping(RayleighDamping(alpha_per_s=5.0, beta_s=1e-4))
    assert beam.damping.alpha_per_s == 5.0 and float(beam._alpha.value) == 5.0 and float(beam._beta_R.value) == 1e-4
    with pytest.raises(InputError, match="RayleighDamping"):
        beam.set_damping(3.0)
    static = BeamModel(mesh, sec)
    with pytest.raises(InputError, match="dynamics"):
        static.set_damping(RayleighDamping(alpha_per_s=1.0))
