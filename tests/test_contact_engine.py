"""The contact contribution assembled into the solver's PETSc system.

A scene with every pair type (point, line and blended wire-wire contact, a
wire in a wall groove, a plane, a catheter lumen) checks the assembled
Jacobian against finite differences of the assembled residual with friction
in stick and slip, serially and on two ranks (cross-rank pairs, Dirichlet
rows skipped); then candidate reuse and pattern growth, history
commit/snapshot/restore, output, and bad input.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.contact import (
    CatheterLumen,
    ContactContribution,
    ContactLaws,
    ContactOptions,
    Plane,
    SurfaceBody,
    WireBody,
    default_laws,
    nodal_fields,
)
from contour_fenicsx.contact import _kernels as K
from contour_fenicsx.contact.engine import RecordSet
from contour_fenicsx.contact.output import ContactState
from contour_fenicsx.contact.reference_models import polyline_mesh, triangle_mesh
from contour_fenicsx.contact.verification import run_press_pull
from contour_fenicsx.errors import InputError
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions

R_WIRE = 0.015
T_WALL = 0.1
KINK = 0.15


def _line(p0, p1, n):
    s = np.linspace(0, 1, n + 1)[:, None]
    return np.asarray(p0, float) * (1 - s) + np.asarray(p1, float) * s


def _groove(comm, nx=14, ny=6):
    xs = np.linspace(-0.2, 1.2, nx + 1)
    ys = np.linspace(-0.3, 0.3, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), KINK * np.abs(Y.ravel())])
    idx = np.arange(X.size).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return triangle_mesh(comm, pts, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]))


def scene(comm, *, mu=0.3, options=None):
    """Wires, a V-groove wall, a plane and a catheter, all in contact."""
    r, d = R_WIRE, 2e-3
    z0 = r + 0.5 * T_WALL - d
    c70, s70 = np.cos(np.radians(70)), np.sin(np.radians(70))
    s3 = np.sin(np.radians(3))
    zc = z0 + 2 * r - d
    wires = [
        _line([0.0, 0.002, z0], [1.0, 0.004, z0], 10),  # in the groove
        _line([0.5 - 0.3 * c70, 0.003 - 0.3 * s70, zc], [0.5 + 0.3 * c70, 0.003 + 0.3 * s70, zc], 6),  # crossing
        _line([0.2, 0.006 + 2 * r - d - 0.3 * s3, z0], [0.8, 0.006 + 2 * r - d + 0.3 * s3, z0], 6),  # alongside
        _line([0.0, 1.0, -1.0 + r - d], [0.6, 1.0, -1.0 + r - 1.5 * d], 5),  # on the plane z = -1
        _line([0.2, 2.0, -(0.2 - r + d)], [0.6, 2.0, -(0.2 - r) - 0.01], 6),  # in the catheter, past its tip
    ]
    mesh, tags = polyline_mesh(comm, wires)
    wmesh = _groove(comm)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    W = dolfinx.fem.functionspace(wmesh, ("Lagrange", 1, (3,)))
    u, w = dolfinx.fem.Function(V, name="u"), dolfinx.fem.Function(W, name="w")
    dx = ufl.dx(metadata={"quadrature_degree": 1})
    F = [1e-3 * ufl.dot(u, ufl.TestFunction(V)) * dx, 1e-3 * ufl.dot(w, ufl.TestFunction(W)) * dx]
    J = [[ufl.derivative(F[0], u), None], [None, ufl.derivative(F[1], w)]]
    # one end of the crossing wire and one wall edge are Dirichlet (their rows are skipped)
    end = dolfinx.fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[0], 0.5 - 0.3 * c70) & np.isclose(x[2], zc))
    edge = dolfinx.fem.locate_dofs_geometrical(W, lambda x: np.isclose(x[0], -0.2))
    bcs = [dolfinx.fem.dirichletbc(np.zeros(3), end, V), dolfinx.fem.dirichletbc(np.zeros(3), edge, W)]
    laws = default_laws(wire_radius_mm=r, mu=mu)
    laws.set("wire-wall", laws["wire-wall"].scaled(10.0))
    cath = CatheterLumen([0.0, 2.0, 0.0], [1, 0, 0], 0.2, tip_mm=0.45, wall_thickness_mm=0.1)
    contact = ContactContribution(
        wires=[WireBody(u, radius_mm=r, wire_ids=tags)], walls=[SurfaceBody(w, thickness_mm=T_WALL)],
        obstacles=[Plane([0, 0, -1.0], [0, 0, 1]), cath], laws=laws, options=options)
    solver = NonlinearSolver(F, [u, w], J=J, bcs=bcs, contributions=[contact], options=SolverOptions(),
                             prefix=f"t_scene_{id(contact)}_")
    return solver, contact, (u, w)


def _smooth_field(f, amp, phase, lift=0.0):
    """A partition-independent displacement field; ``lift`` slides the crossing wire along x."""
    X = f.function_space.tabulate_dof_coordinates()
    n = X.shape[0]
    vals = np.empty((n, 3))
    for k in range(3):
        vals[:, k] = amp * np.sin(7.3 * X[:, 0] + 3.1 * X[:, 1] + 5.7 * X[:, 2] + phase + 2.1 * k)
    vals[X[:, 2] > R_WIRE + 0.5 * T_WALL + 0.01, 0] += lift
    f.x.array[:] = vals.ravel()[: f.x.array.size]


def _fd_check(solver, h=1e-9, seed=0):
    dolfinx.fem.petsc.assign(solver.u, solver.x)
    x0 = solver.x.copy()
    masks = [m[: V.dofmap.index_map.size_local * V.dofmap.index_map_bs] for m, V in zip(solver.bc_mask, solver.spaces)]
    free = ~np.concatenate(masks)
    rng = np.random.default_rng(seed + solver.comm.rank)
    d = solver.x.duplicate()
    d.array[:] = rng.normal(size=len(d.array)) * free
    A = solver.assemble_jacobian()
    Jd = solver.b.duplicate()
    A.mult(d, Jd)

    def res(xv):
        b = solver.b.duplicate()
        solver._residual(xv, b)
        return b

    xp, xm = x0.copy(), x0.copy()
    xp.axpy(h, d)
    xm.axpy(-h, d)
    fd = res(xp)
    fd.axpy(-1.0, res(xm))
    fd.scale(0.5 / h)
    err = fd.copy()
    err.axpy(-1.0, Jd)
    solver._residual(x0, solver.b)
    return err.norm() / fd.norm()


@pytest.fixture(scope="module")
def scene_state(comm):
    solver, contact, (u, w) = scene(comm)
    _smooth_field(u, 2e-4, 0.0)
    _smooth_field(w, 1e-4, 1.0)
    contact.commit()  # a committed state with tractions
    _smooth_field(u, 1e-3, 0.7, lift=1.5e-3)
    _smooth_field(w, 1e-4, 1.9)
    return solver, contact


@pytest.mark.mpi
def test_assembled_tangent_matches_finite_differences(scene_state):
    solver, contact = scene_state
    st = contact.state()
    pairs = st.summary["pairs"]
    local = {int(k) for k in st.kind}
    kinds = set().union(*solver.comm.allgather(local))
    assert kinds == {0, 1, 2, 3}, kinds  # point, line, wall, obstacle
    for p in ("wire-wire", "wire-wall", "wire-rigid", "wire-catheter"):
        assert pairs[p]["active_points"] > 0, p
    for p in ("wire-wire", "wire-wall"):  # both friction states present
        assert pairs[p]["sticking_points"] > 0 and pairs[p]["slipping_points"] > 0, (p, pairs[p])
    blended = solver.comm.allreduce(sum(len(rs.nodes) for rs in contact._records(False) if rs.nodes.shape[1] > 5))
    assert blended > 0  # Gauss points in the groove
    for seed in (0, 1):
        assert _fd_check(solver, seed=seed) < 1e-6


def _dense(A) -> np.ndarray:
    ai, aj, av = A.getValuesCSR()
    n = A.getSize()[0]
    D = np.zeros((n, n))
    for r in range(n):
        D[r, aj[ai[r]:ai[r + 1]]] = av[ai[r]:ai[r + 1]]
    return D


def test_the_gauss_newton_tangent_keeps_the_residual_and_drops_the_curvature_term():
    """geometric_tangent=False: the residual is the same, the tangent loses the t_n d2g term only: it no
    longer matches finite differences, and without friction its symmetric part is far less indefinite than
    the full tangent's (the normal turning with the sliding bodies)."""
    comm = MPI.COMM_SELF
    out = []
    for geo in (True, False):
        solver, contact, (u, w) = scene(comm, mu=0.0, options=ContactOptions(geometric_tangent=geo))
        _smooth_field(u, 2e-4, 0.0)
        _smooth_field(w, 1e-4, 1.0)
        contact.commit()
        _smooth_field(u, 1e-3, 0.7, lift=1.5e-3)
        _smooth_field(w, 1e-4, 1.9)
        b = solver.b.duplicate()
        dolfinx.fem.petsc.assign(solver.u, solver.x)
        solver._residual(solver.x, b)
        out.append((b.array.copy(), _dense(solver.assemble_jacobian()), _fd_check(solver)))
    (b_full, A_full, fd_full), (b_gn, A_gn, fd_gn) = out
    assert np.array_equal(b_full, b_gn)
    assert fd_full < 1e-6 and fd_gn > 1e-4
    dropped = A_full - A_gn
    assert np.abs(dropped).max() > 1e-3 * np.abs(A_gn).max()
    sym = lambda A: 0.5 * (A + A.T)  # noqa: E731
    lam_gn = np.linalg.eigvalsh(sym(A_gn))
    lam_full = np.linalg.eigvalsh(sym(A_full))
    # measured on this scene: 72 negative eigenvalues down to -52 (of 1082 at the top) with the full tangent,
    # 29 down to -7.5 without the curvature term (what stays comes from the point/line blending weights and
    # the line contact's projection, which keep their derivatives)
    assert lam_full.min() < -0.02 * lam_full.max()
    assert lam_gn.min() > 0.25 * lam_full.min() and np.sum(lam_gn < 0) < 0.5 * np.sum(lam_full < 0)


@pytest.mark.mpi
def test_tangents_evaluated_with_the_residual_give_the_same_system_with_one_evaluation(comm):
    """``tangent_with_residual``: the residual and the Jacobian at an iterate are the same as with separate
    evaluations, and the kernels run once for both; with more slaves than one chunk it falls back to the
    chunked evaluation."""
    out = {}
    for name, opts in (("eager", ContactOptions(tangent_with_residual=True)),
                       ("separate", ContactOptions(tangent_with_residual=False)),
                       ("chunked", ContactOptions(tangent_with_residual=True, tangent_chunk=2))):
        solver, contact, (u, w) = scene(comm, options=opts)
        _smooth_field(u, 2e-4, 0.0)
        _smooth_field(w, 1e-4, 1.0)
        contact.commit()
        _smooth_field(u, 1e-3, 0.7, lift=1.5e-3)
        _smooth_field(w, 1e-4, 1.9)
        dolfinx.fem.petsc.assign(solver.u, solver.x)
        b = solver.b.duplicate()
        solver._residual(solver.x, b)
        n0 = contact.stats["evaluations"]
        A = solver.assemble_jacobian()
        out[name] = (b.array.copy(), A.getValuesCSR(), contact.stats["evaluations"] - n0,
                     contact._eager_tangent())
        b.destroy()
        solver.destroy()  # collectively, now (not by the garbage collector at some point of a later test)
    b_e, (ip_e, j_e, v_e), n_e, eager_e = out["eager"]
    assert eager_e and n_e == 0  # the Jacobian reused the records of the residual
    for name in ("separate", "chunked"):
        b, (ip, j, v), n, eager = out[name]
        assert not eager and n == 1
        assert np.array_equal(b, b_e)
        assert np.array_equal(ip, ip_e) and np.array_equal(j, j_e)
        np.testing.assert_allclose(v, v_e, rtol=1e-13, atol=1e-12 * np.abs(v_e).max())


@pytest.mark.mpi
def test_scene_summary_is_partition_independent(comm, scene_state):
    """The same scene on COMM_SELF (each rank alone) and on COMM_WORLD gives the same contact state."""
    solver, contact = scene_state
    st = contact.state()
    s_self, c_self, (u, w) = scene(MPI.COMM_SELF)
    _smooth_field(u, 2e-4, 0.0)
    _smooth_field(w, 1e-4, 1.0)
    c_self.commit()
    _smooth_field(u, 1e-3, 0.7, lift=1.5e-3)
    _smooth_field(w, 1e-4, 1.9)
    st1 = c_self.state()
    for p, v in st.summary["pairs"].items():
        v1 = st1.summary["pairs"][p]
        assert v["active_points"] == v1["active_points"]
        assert v["sticking_points"] == v1["sticking_points"]
        assert np.isclose(v["normal_force_N"], v1["normal_force_N"], rtol=1e-12, atol=1e-18)
        assert np.isclose(v["tangential_force_N"], v1["tangential_force_N"], rtol=1e-12, atol=1e-18)
    assert np.isclose(st.summary["wall_contact_area_mm2"]["wall"], st1.summary["wall_contact_area_mm2"]["wall"],
                      rtol=1e-12)
    f0 = contact.nodal_forces()
    f1 = c_self.nodal_forces()
    np.testing.assert_allclose(f0, f1, rtol=1e-10, atol=1e-14 * np.abs(f1).max())
    assert np.isclose(s_self.residual_norm(), solver.residual_norm(), rtol=1e-10)


@pytest.mark.mpi
def test_history_commit_snapshot_restore(scene_state):
    solver, contact = scene_state
    snap = contact.snapshot()
    keys0 = contact.h_keys.copy()
    assert contact.comm.allreduce(len(keys0)) > 0
    st = contact.commit()  # commits the current (perturbed) state
    assert st.summary["pairs"]["wire-wire"]["active_points"] > 0
    assert not np.array_equal(contact.xn, snap["xn"])
    contact.restore(snap)
    np.testing.assert_array_equal(contact.h_keys, keys0)
    np.testing.assert_array_equal(contact.xn, snap["xn"])
    # after restoring, the state is the same as before the commit
    assert contact.state().summary["pairs"] == st.summary["pairs"]


@pytest.mark.mpi
def test_output_fields_and_wall_area(scene_state):
    solver, contact = scene_state
    st = contact.state()
    area = st.summary["wall_contact_area_mm2"]["wall"]
    assert area > 0
    total = contact.nodal_forces().sum(axis=0)
    wall = contact.walls[0]
    fields = nodal_fields(contact, wall)
    assert set(fields) == {"contact_force", "in_contact", "contact_traction"}
    own = wall.u.function_space.dofmap.index_map.size_local
    fw = fields["contact_force"].x.array.reshape(-1, 3)[:own].sum(axis=0)
    fw = contact.comm.allreduce(fw)
    ww = nodal_fields(contact, contact.wires[0])["contact_force"]
    fwi = contact.comm.allreduce(ww.x.array.reshape(-1, 3)[: contact.wires[0].u.function_space.dofmap.index_map.size_local].sum(axis=0))
    # action = reaction between bodies, except for the rigid obstacles' share
    obst = sum(st.summary["pairs"][p]["normal_force_N"] for p in ("wire-rigid", "wire-catheter"))
    assert np.linalg.norm(fw + fwi - total) < 1e-12 * max(1.0, np.abs(total).max())
    assert np.linalg.norm(fw) > 0 and obst > 0


@pytest.mark.mpi
def test_candidates_are_reused_and_the_pattern_grows_in_place(comm):
    """A wire slid along a wall: the Verlet list is rebuilt only past half the skin,
    and new candidate pairs extend the matrix pattern during the solves."""
    res = run_press_pull(comm=comm, partner="wall")
    assert res["passed"], res
    c = res["computed"]
    assert c["sticking_points"][0] > 0 and c["slipping_points"][-1] > 0


def test_pattern_growth_mid_solve(comm):
    """Candidates found between Newton iterations extend the pattern in place."""
    solver, contact, (u, w) = scene(comm)
    v0 = contact.pattern_version
    rebuilds0 = contact.stats["rebuilds"]
    # move the crossing wire far enough to force a rebuild inside the next evaluation
    u.x.array.reshape(-1, 3)[:, 1] += 0.05
    dolfinx.fem.petsc.assign(solver.u, solver.x)
    A = solver.assemble_jacobian()
    assert contact.stats["rebuilds"] > rebuilds0
    assert contact.pattern_version >= v0
    assert A.getInfo()["nz_used"] > 0
    # the pattern grew by merging the new pairs in (sparsity_growth): the same as built from the whole pattern
    grown = comm.allreduce(contact.pattern_version > v0)
    assert grown and solver.pattern_updates >= 1
    assert contact.sparsity_growth(v0 - 1) is None  # before the pattern's reset at setup: rebuild in full
    indptr, col = solver._extended._csr([contact.sparsity()])
    a_ptr, a_col, _ = A.getValuesCSR()
    np.testing.assert_array_equal(a_ptr, indptr)
    np.testing.assert_array_equal(a_col, col)


def test_bad_input_is_refused(comm):
    mesh, tags = polyline_mesh(comm, [_line([0, 0, 0], [1, 0, 0], 4)])
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V)
    body = WireBody(u, radius_mm=R_WIRE)
    with pytest.raises(InputError, match="no contact law"):
        ContactContribution(wires=[body], obstacles=[Plane([0, 0, 0], [0, 0, 1])],
                            laws=ContactLaws({"wire-wire": default_laws(wire_radius_mm=R_WIRE)["wire-wire"]}))
    with pytest.raises(InputError, match="at least one WireBody"):
        ContactContribution(wires=[], laws=default_laws(wire_radius_mm=R_WIRE))
    with pytest.raises(InputError, match="radius_mm"):
        WireBody(u, radius_mm=-1.0)
    with pytest.raises(InputError, match="tdim"):
        SurfaceBody(u, thickness_mm=0.1)
    with pytest.raises(InputError, match="normal"):
        Plane([0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="radius_mm"):
        CatheterLumen([0, 0, 0], [1, 0, 0], 0.0, tip_mm=1.0)
    # a Function the solver does not know
    other = dolfinx.fem.Function(V)
    contact = ContactContribution(wires=[WireBody(other, radius_mm=R_WIRE)], laws=default_laws(wire_radius_mm=R_WIRE))
    F = ufl.dot(u, ufl.TestFunction(V)) * ufl.dx(metadata={"quadrature_degree": 1})
    with pytest.raises(InputError, match="not one of the solver's unknowns"):
        NonlinearSolver(F, u, contributions=[contact], prefix="t_bad_")


@pytest.mark.mpi
def test_exclusions_can_change_between_steps_and_queries(comm):
    """Switch wire-wall contact off for one wire and on again; distance queries for activation logic."""
    solver, contact, (u, w) = scene(comm)
    body = contact.wires[0]
    n0 = contact.state().summary["pairs"]["wire-wall"]["active_points"]
    assert n0 > 0
    mesh = body.mesh
    mesh.topology.create_connectivity(0, 1)
    nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
    contact.set_excluded_vertices(body, "wire-wall", np.arange(nv, dtype=np.int32))
    assert contact.state().summary["pairs"].get("wire-wall", {"active_points": 0})["active_points"] == 0
    contact.set_excluded_vertices(body, "wire-wall", np.zeros(0, dtype=np.int32))
    assert contact.state().summary["pairs"]["wire-wall"]["active_points"] == n0
    with pytest.raises(InputError, match="not in use"):
        contact.set_excluded_vertices(body, "wire-moon", [])
    # signed distance to the groove wall: its triangles' normals point to +z
    pts = np.array([[0.5, 0.1, 0.3], [0.5, -0.1, -0.2], [0.5, 0.0, 5.0]])
    d, foot, tri = contact.wall_distance(contact.walls[0], pts, max_distance_mm=1.0)
    assert d[0] > 0 and d[1] < 0 and np.isinf(d[2]) and tri[2] == -1
    np.testing.assert_allclose(abs(d[0]), np.linalg.norm(pts[0] - foot[0]))
    # the catheter: lumen, tube wall, beyond the tip
    cath = contact.obstacles[1]
    q = np.array([[0.0, 2.0, 0.0], [0.0, 2.0, 0.25], [1.0, 2.0, 0.0]])
    phi, _ = cath.signed_distance(q)
    assert phi[0] == pytest.approx(0.2) and phi[1] < 0 and phi[2] > 0.2
    np.testing.assert_array_equal(cath.inside_lumen(q), [True, False, False])


def test_wire_wire_contact_fades_in_next_to_excluded_vertices(comm):
    """With an exclusion ramp the weight of a node is the smoothstep of its distance along the wire from the
    excluded vertices, and the force of a crossing inside the ramp is scaled by the weights there."""
    solver, contact, (u, w) = scene(comm)
    body = contact.wires[0]
    f_full = contact.state().summary["pairs"]["wire-wire"]["normal_force_N"]
    assert f_full > 0
    contact.options = dataclasses.replace(contact.options, exclusion_ramp_mm=0.5)
    # exclude the vertex at the fixed end of the crossing wire: the crossing sits 0.3 mm from it
    c70, s70 = np.cos(np.radians(70)), np.sin(np.radians(70))
    end_pt = np.array([0.5 - 0.3 * c70, 0.003 - 0.3 * s70])
    X = body.mesh.geometry.x
    mesh = body.mesh
    mesh.topology.create_connectivity(0, 1)
    mesh.topology.create_connectivity(1, 0)
    nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).ravel()
    end_v = np.flatnonzero(np.linalg.norm(X[geo][:, :2] - end_pt, axis=1) < 1e-9).astype(np.int32)
    contact.set_excluded_vertices(body, "wire-wire", end_v)
    ww = contact.node_ww
    d_end = np.linalg.norm(contact.x_ref[:, :2] - end_pt, axis=1)
    zc = (R_WIRE + 0.5 * T_WALL - 2e-3) + 2 * R_WIRE - 2e-3  # the crossing wire's height (see scene)
    on_wire = (np.abs((contact.x_ref[:, :2] - end_pt) @ np.array([-s70, c70])) < 1e-9) & \
        (np.abs(contact.x_ref[:, 2] - zc) < 1e-9)
    s = np.clip(d_end[on_wire] / 0.5, 0, 1)
    np.testing.assert_allclose(ww[on_wire], s * s * (3 - 2 * s), atol=1e-12)
    np.testing.assert_array_equal(ww[~on_wire], 1.0)
    st = contact.state().summary["pairs"]["wire-wire"]
    w_mid = (lambda q: q * q * (3 - 2 * q))(0.3 / 0.5)
    # the crossing point lies at the wire's middle node: its force is scaled by the ramp weight there
    assert 0.5 * w_mid * f_full < st["normal_force_N"] < f_full


@pytest.mark.mpi
def test_nodes_near_contact_flag_partners_and_leave_far_nodes_out(comm, scene_state):
    """Every node of an active record is flagged, on every rank alike; wall nodes a quarter millimetre from any
    wire are not (the deployment lets such nodes move farther per Newton iteration)."""
    solver, contact = scene_state
    near = contact.nodes_near_contact()
    assert near.shape == (contact.n_nodes,) and near.dtype == bool
    everywhere = comm.allgather(near)
    assert all(np.array_equal(near, other) for other in everywhere)
    in_records = np.zeros(contact.n_nodes, dtype=bool)
    for rs in contact._records(False):
        in_records[rs.nodes[rs.nodes >= 0]] = True
    in_records = np.logical_or.reduce(comm.allgather(in_records))
    assert in_records.any() and np.all(near[in_records])
    x = contact.x
    wall = np.arange(contact._node_off[1], contact.n_nodes)
    far = wall[(np.abs(x[wall, 1]) >= 0.25) & ((x[wall, 0] < 0.25) | (x[wall, 0] > 0.75))]  # no triangle under a wire
    assert len(far) > 4 and not near[far].any()
    assert near[wall].any()  # the groove under the wires is


_EXCLUSION_SCRIPT = r'''
import numpy as np
import contour_fenicsx  # noqa: F401
import dolfinx
import ufl
from mpi4py import MPI
from contour_fenicsx.contact import ContactContribution, WireBody, default_laws
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions
from contour_fenicsx.contact.reference_models import polyline_mesh

comm = MPI.COMM_WORLD
s = np.linspace(0, 1, 41)[:, None]
wires = [np.column_stack([s[:, 0], np.zeros(41), np.full(41, z)]) for z in (0.0, 0.05)]
mesh, tags = polyline_mesh(comm, wires)
u = dolfinx.fem.Function(dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,))))
mesh.topology.create_connectivity(0, 1)
nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
geo = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).ravel()
X = mesh.geometry.x[geo]
ends = np.flatnonzero(X[:, 0] < 0.1).astype(np.int32)  # wire-wire exclusions: the first 0.1 mm of each wire
body = WireBody(u, radius_mm=0.015, wire_ids=tags,
                exclude_vertices={"wire-wire": ends, "wire-wall": np.arange(nv, dtype=np.int32)})
contact = ContactContribution(wires=[body], laws=default_laws(wire_radius_mm=0.015))
V = u.function_space
F = 1e-3 * ufl.dot(u, ufl.TestFunction(V)) * ufl.dx(metadata={"quadrature_degree": 1})
solver = NonlinearSolver([F], [u], J=[[ufl.derivative(F, u)]], bcs=[], contributions=[contact],
                         options=SolverOptions(), prefix="t_hash_")  # (sets the contact up)
expected = contact.x_ref[:, 0] < 0.1 - 1e-12
got = contact.node_excl["wire-wire"]
import sys
from pathlib import Path
Path(sys.argv[1], f"rank{comm.rank}.txt").write_text(
    f"{int(got.sum())} excluded, {int(expected.sum())} expected, same={np.array_equal(got, expected)}")
'''


def test_exclusions_agree_on_ranks_whose_hash_seeds_differ(tmp_path):
    """Each rank of a run has its own string-hash seed, so a set of pair-type names iterates in another order on
    each; the engine gathers every pair type's exclusions across ranks, which must pair the same pair types. Two
    ranks with different seeds (``PYTHONHASHSEED``, chosen so that the set orders differ) build the same
    wire-wire exclusions: the first 0.1 mm of two wires, and not the wire-wall ones (all vertices)."""
    if MPI.COMM_WORLD.size > 1:
        pytest.skip("starts its own two-rank run")
    order = {}
    for seed in range(40):  # two seeds whose orders of the engine's pair-type names differ
        out = subprocess.run([sys.executable, "-c", "print(list({'all', 'wire-wire', 'wire-wall'}))"],
                             env=dict(os.environ, PYTHONHASHSEED=str(seed)), capture_output=True, text=True)
        order.setdefault(out.stdout.strip(), seed)
        if len(order) >= 2:
            break
    assert len(order) >= 2
    a, b = list(order.values())[:2]
    script = tmp_path / "excl.py"
    script.write_text(_EXCLUSION_SCRIPT)
    mpiexec = Path(sys.executable).with_name("mpiexec")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI_", "HYDRA_", "MPI"))}
    cmd = [str(mpiexec), "-n", "1", "-env", "PYTHONHASHSEED", str(a), sys.executable, str(script), str(tmp_path),
           ":", "-n", "1", "-env", "PYTHONHASHSEED", str(b), sys.executable, str(script), str(tmp_path)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    reports = [(tmp_path / f"rank{r}.txt").read_text() for r in (0, 1)]  # (one file per rank: no interleaving)
    assert all(t.endswith("same=True") and not t.startswith("0 ") for t in reports), reports


@pytest.mark.mpi
@pytest.mark.timeout(60, method="thread")  # a rank stuck in a collective does not see a signal
def test_summary_agrees_when_only_some_ranks_hold_an_empty_record_set(comm):
    """The summary's reductions are collective: a rank holding a record set with no rows must not skip them.

    The engine drops empty record sets, but ``ContactState.from_engine`` takes any;
    here the last rank holds an empty wire-catheter set and one wire-wire point, the
    others a wire-wire point each. Every rank must report the same summary (a rank
    skipping a pair type the others reduce would pair up the wrong collectives, or hang).
    """
    def record(n: int, pair_type: str, *, gap: float = -1e-4, tn: float = 0.5) -> RecordSet:
        fi = np.zeros((n, K.N_FINFO))
        ii = np.zeros((n, K.N_IINFO), dtype=np.int64)
        fi[:, K.FI_GAP], fi[:, K.FI_TN], fi[:, K.FI_WEIGHT], fi[:, K.FI_ZONE] = gap, tn, 1.0, 1.0
        ii[:, K.II_KIND], ii[:, K.II_STICK] = K.KIND_POINT, 1
        return RecordSet(nodes=np.zeros((n, 4), dtype=np.int64), R=np.zeros((n, 12)), J=np.zeros((n, 12, 12)),
                         finfo=fi, iinfo=ii, keys=np.arange(n, dtype=np.int64), pair_type=pair_type)

    recs = [record(1, "wire-wire", gap=-1e-4 * (comm.rank + 1))]
    if comm.rank == comm.size - 1:
        recs.append(record(0, "wire-catheter"))
    eng = SimpleNamespace(comm=comm, laws=default_laws(wire_radius_mm=0.0125), walls=[], n_wires=2, tri_nodes=[],
                          x=np.zeros((0, 3)), cand_ww=np.zeros((0, 2)), cand_wall=[], stats={"evaluations": 3})
    summary = ContactState.from_engine(eng, recs).summary
    everyone = comm.allgather(summary)
    assert all(s == everyone[0] for s in everyone)
    pairs = summary["pairs"]
    assert pairs["wire-wire"]["active_points"] == comm.size
    assert pairs["wire-wire"]["normal_force_N"] == pytest.approx(0.5 * comm.size)
    assert pairs["wire-wire"]["max_penetration_mm"] == pytest.approx(1e-4 * comm.size)
    assert pairs["wire-catheter"]["active_points"] == 0  # held (empty) on one rank: listed, with zeros
    assert "wire-wall" not in pairs  # held by none


@pytest.mark.mpi
@pytest.mark.parametrize("relative", [False, True])
def test_the_relative_verlet_test_keeps_the_lists_of_a_scene_moved_as_a_whole(comm, relative):
    """Everything translated by more than half the skin: the plain test rebuilds, the relative one does not;
    one wire moved against the others rebuilds under both."""
    solver, contact, (u, w) = scene(comm, options=ContactOptions(relative_rebuild=relative))
    contact.prepare()
    n0 = contact.stats["rebuilds"]
    shift = 0.04  # > skin / 2 = one wire radius
    u.x.array.reshape(-1, 3)[:, 0] += shift
    w.x.array.reshape(-1, 3)[:, 0] += shift
    contact.prepare()
    assert contact.stats["rebuilds"] == n0 + (0 if relative else 1)
    n1 = contact.stats["rebuilds"]
    X = u.function_space.tabulate_dof_coordinates()
    crossing = np.isclose(X[:, 2], X[:, 2].max())  # the crossing wire (the highest)
    u.x.array.reshape(-1, 3)[crossing, 1] += shift
    contact.prepare()
    assert contact.stats["rebuilds"] == n1 + 1


def test_clearance_is_the_distance_to_the_nearest_other_body():
    """Two parallel wires 0.2 mm apart (axis to axis) above a catheter-free plane at z = -0.1."""
    comm = MPI.COMM_SELF
    mesh, tags = polyline_mesh(comm, [_line([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 10),
                                      _line([0.0, 0.2, 0.0], [1.0, 0.2, 0.0], 10)])
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    F = 1e-3 * ufl.dot(u, ufl.TestFunction(V)) * ufl.dx(metadata={"quadrature_degree": 1})
    contact = ContactContribution(wires=[WireBody(u, radius_mm=R_WIRE, wire_ids=tags)],
                                  obstacles=[Plane([0, 0, -0.1], [0, 0, 1])], laws=default_laws(wire_radius_mm=R_WIRE))
    solver = NonlinearSolver(F, u, contributions=[contact], options=SolverOptions(), prefix="t_clear_")
    contact.prepare()
    nodes = np.arange(contact.n_nodes)
    c = contact.clearance(nodes, reach_mm=0.5)
    # the plane is 0.1 mm below both axes: 0.1 - r; the other wire 0.2 - 2r: the plane is nearer
    np.testing.assert_allclose(c, 0.1 - R_WIRE, atol=1e-12)
    np.testing.assert_allclose(contact.clearance(nodes, reach_mm=0.05), 0.05)
    solver.destroy()

