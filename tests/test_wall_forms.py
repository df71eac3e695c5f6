"""Pure-form properties of the shell: frame independence, invariants on tilted planes, hinge-angle sign."""

from __future__ import annotations

import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.forms.shell_kinematics import hinge_angle
from contour_fenicsx.materials import YeohWallParameters
from contour_fenicsx.wall import analytic
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import rectangle, sphere


def _rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.parametrize("incompressible", [True, False])
def test_rigid_rotation_leaves_energy_and_curvature_rows_unchanged(comm, incompressible):
    """Objectivity: a superposed rotation rotates the nodal forces and leaves energy and sigma rows unchanged."""
    sm = sphere(comm, radius=2.0, subdivisions=1)
    m = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags,
                  options=WallOptions(incompressible=incompressible, clamped_tags=()))
    rng = np.random.default_rng(1)
    td = m.translation_dofs()
    X = m.reference_vertex_positions()
    u = 0.15 * rng.standard_normal(X.shape)
    m.U.x.array[:] = 1e-3 * rng.standard_normal(m.U.x.array.shape)  # some moments
    m.U.x.array[td] = u
    m.U.x.scatter_forward()
    r1 = m.static_residual_array()
    e1 = m.strain_energy()
    Q = _rotation((1.0, -2.0, 0.5), 2.3)
    m.U.x.array[td] = (X + u) @ Q.T - X
    m.U.x.scatter_forward()
    r2 = m.static_residual_array()
    e2 = m.strain_energy()
    assert e2 == pytest.approx(e1, rel=1e-10)
    n_owned = len(r1)
    rows = td[td[:, 0] < n_owned]
    assert np.allclose(r2[rows], r1[rows] @ Q.T, atol=1e-10 * np.abs(r1).max())
    other = np.setdiff1d(np.arange(n_owned), td.ravel())
    assert np.allclose(r2[other], r1[other], atol=1e-10 * np.abs(r1).max())


@pytest.mark.parametrize("incompressible", [True, False])
def test_membrane_energy_on_a_tilted_plane(comm, incompressible):
    """A homogeneous biaxial stretch of a sheet tilted in 3D has energy t W(l1, l2, l3) A."""
    sm = rectangle(comm, lx=2.0, ly=1.0, nx=2, ny=2)
    Q = _rotation((0.3, 1.0, -0.4), 0.9)
    sm.mesh.geometry.x[:] = sm.mesh.geometry.x @ Q.T
    par = YeohWallParameters()
    m = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=par,
                  options=WallOptions(incompressible=incompressible, clamped_tags=(), pressure_direction="normal"))
    l1, l2 = 1.3, 0.9
    X = m.reference_vertex_positions()
    local = X @ Q  # coordinates in the sheet's own frame
    new = np.column_stack([l1 * local[:, 0], l2 * local[:, 1], local[:, 2]]) @ Q.T
    m.U.x.array[m.translation_dofs()] = new - X
    m.U.x.scatter_forward()
    e = m.strain_energy()
    c = analytic.YeohCoefficients(par.C10_MPa, par.C20_MPa, par.C30_MPa, par.D1_per_MPa)
    if incompressible:
        l3 = 1 / (l1 * l2)
        I1 = l1**2 + l2**2 + l3**2
        W = c.C10 * (I1 - 3) + c.C20 * (I1 - 3) ** 2 + c.C30 * (I1 - 3) ** 3
    else:
        from scipy.optimize import brentq

        def W_of(l3):
            J = l1 * l2 * l3
            I1b = J ** (-2 / 3) * (l1**2 + l2**2 + l3**2)
            x = I1b - 3
            return c.C10 * x + c.C20 * x**2 + c.C30 * x**3 + (J - 1) ** 2 / c.D1

        l3 = brentq(lambda s: (W_of(s * (1 + 1e-7)) - W_of(s * (1 - 1e-7))), 0.3, 3.0, xtol=1e-14)
        W = W_of(l3)
        lam = m.thickness_stretch()
        assert np.allclose(lam, l3, rtol=1e-6)
    assert e == pytest.approx(par.thickness_mm * W * 2.0, rel=1e-9)


def test_hinge_angle_sign_and_range(comm):
    """theta > 0 when the surface bends towards the first normal; exact up to pi."""
    mesh = dolfinx.mesh.create_unit_square(comm, 1, 1)
    for phi in (0.3, 1.5, 2.8, -1.0):
        n1 = ufl.as_vector([0.0, 0.0, 1.0])
        n2 = ufl.as_vector([-np.sin(phi), 0.0, np.cos(phi)])
        tau = ufl.as_vector([0.0, 1.0, 0.0])
        val = dolfinx.fem.assemble_scalar(dolfinx.fem.form(
            hinge_angle(n1, n2, tau) * ufl.dx(domain=mesh, metadata={"quadrature_degree": 0})))
        assert comm.allreduce(val, op=MPI.SUM) == pytest.approx(phi, abs=1e-12)
