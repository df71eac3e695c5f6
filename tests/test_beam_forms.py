"""Rotation maps and beam forms: exactness of the Rodrigues/tangent formulas on both
sides of the Taylor switch, and consistency of the assembled Jacobian."""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from scipy.spatial.transform import Rotation

import contour_fenicsx  # noqa: F401
from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.fields import flatten
from contour_fenicsx.beam.meshes import END, START, curve_mesh, helix
from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.forms.rotations import X_SWITCH, rotation_matrix, tangent_operator


@pytest.fixture(scope="module")
def rotation_expression():
    """R(theta), T(theta) and dR/dtheta_k (UFL derivative) at a Constant theta, on one cell."""
    mesh = dolfinx.mesh.create_unit_interval(MPI.COMM_SELF, 1)
    theta = dolfinx.fem.Constant(mesh, np.zeros(3))
    R = rotation_matrix(theta)
    T = tangent_operator(theta)
    th = ufl.variable(theta)
    dR = ufl.diff(rotation_matrix(th), th)  # (3, 3, 3)
    comps = [dR[i, j, k] for i in range(3) for j in range(3) for k in range(3)]
    expr = dolfinx.fem.Expression(ufl.as_vector([*flatten(R, T), *comps]), np.array([[0.5]]))
    cells = np.array([0], dtype=np.int32)

    def evaluate(v):
        theta.value[:] = v
        out = expr.eval(mesh, cells).reshape(-1)
        return out[:9].reshape(3, 3), out[9:18].reshape(3, 3), out[18:].reshape(3, 3, 3)

    return evaluate


def _numeric_tangent(theta, h=1e-6):
    """T with dR R^T = skew(T dtheta), by central differences of scipy's exact map."""
    R0 = Rotation.from_rotvec(theta).as_matrix()
    T = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        dR = (Rotation.from_rotvec(theta + e).as_matrix() - Rotation.from_rotvec(theta - e).as_matrix()) / (2 * h)
        W = dR @ R0.T
        T[:, k] = [W[2, 1], W[0, 2], W[1, 0]]
    return T


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, np.sqrt(X_SWITCH) * (1 - 1e-12),
                                   np.sqrt(X_SWITCH) * (1 + 1e-12), 1.0, 2.5, 3.1])
def test_rodrigues_and_tangent_are_exact(rotation_expression, angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    theta = angle * axis
    R, T, dR = rotation_expression(theta)
    assert np.allclose(R, Rotation.from_rotvec(theta).as_matrix(), atol=1e-15, rtol=0)
    assert np.allclose(T, _numeric_tangent(theta), atol=2e-9)
    # the UFL derivative of R is exact: dR/dtheta_k R^T = skew(T e_k)
    for k in range(3):
        W = dR[:, :, k] @ R.T
        assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], T[:, k], atol=1e-14)


def test_numpy_so3_maps_round_trip():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    v *= (rng.random(50) * 3.1 / np.linalg.norm(v, axis=1))[:, None]
    R = _so3.expm(v)
    assert np.allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
    assert np.allclose(_so3.logm(R), v, atol=1e-10)
    near_pi = np.array([[np.pi - 1e-9, 0, 0], [0, 0, -(np.pi - 1e-8)]])
    assert np.allclose(_so3.expm(_so3.logm(_so3.expm(near_pi))), _so3.expm(near_pi), atol=1e-7)
    drifted = R + 1e-7 * rng.normal(size=R.shape)
    Q = _so3.orthonormalize(drifted)
    assert np.allclose(Q @ np.swapaxes(Q, 1, 2), np.eye(3), atol=1e-13)


@pytest.mark.parametrize("mode,degree", [("static", 1), ("static", 2), ("dynamic", 1)])
def test_jacobian_matches_finite_differences(mode, degree):
    """At a committed, deformed, non-equilibrium state with follower and fixed loads,
    Newmark inertia and Rayleigh damping, J equals central differences of F."""
    comm = MPI.COMM_SELF
    wm = curve_mesh(comm, helix(1.0, 0.5, 1.0), 4, degree=degree)
    model = BeamModel(wm.mesh, BeamSection.circular(0.1), vertex_tags=wm.vertex_tags,
                      dynamics=NewmarkParameters(0.31, 0.6), damping=RayleighDamping(10.0, 1e-4),
                      prefix=f"t_fd_{mode}{degree}_")
    model.add_point_force(END, [0.1, 0.2, 0.3], follower=True)
    model.add_point_moment(END, [0.01, 0.02, 0.03], follower=True)
    model.add_point_moment(START, [0.01, -0.02, 0.03])
    model.add_distributed_force([0.0, 0.0, -0.01])
    model.set_mode(mode)
    rng = np.random.default_rng(0)
    dt = 2e-6  # inertia and damping of the same order as stiffness
    model.w.x.array[:] = 0.2 * (rng.random(model.w.x.array.shape) - 0.5)
    model.prepare(0.7, dt)
    model.commit(0.7, dt)
    model.w.x.array[:] += 0.2 * (rng.random(model.w.x.array.shape) - 0.5)
    model.prepare(0.8, dt)
    F, J = model.forms()
    Ff, Jf = dolfinx.fem.form(F), dolfinx.fem.form(J)
    A = dolfinx.fem.petsc.assemble_matrix(Jf)
    A.assemble()
    Jd = A.convert("dense").getDenseArray()
    x0 = model.w.x.array.copy()

    def res(x):
        model.w.x.array[:] = x
        b = dolfinx.fem.assemble_vector(Ff)
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        return b.array.copy()

    n = len(x0)
    Jfd = np.zeros((n, n))
    eps = 1e-6
    for j in range(n):
        e = np.zeros(n)
        e[j] = eps
        Jfd[:, j] = (res(x0 + e) - res(x0 - e)) / (2 * eps)
    assert np.abs(Jfd - Jd).max() < 1e-8 * np.abs(Jd).max()
