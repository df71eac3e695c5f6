"""Small reference models for verifying the contact engine (pure UFL + meshes).

These stand in for the production beam and wall models where a case needs a
body with a known, simple response:

* a geometrically nonlinear **cable** (P1 vector displacement on a 1D mesh in
  3D, Green strain, no bending stiffness): the exact setting of the capstan
  equation, which assumes EI / (T R^2) -> 0;
* a **linear Timoshenko beam** (P1 (u, theta), one-point Gauss integration):
  small-deflection bending for crossed-beam checks and a beam-sized linear
  system for the solve-time comparison of the benchmark;
* a **membrane on an elastic foundation** (P1 vector on a triangle mesh):
  a deformable, non-singular surface partner.

The functions return meshes or UFL forms only; assembly and solves happen in
the verification cases and tests.
"""

from __future__ import annotations

from collections.abc import Sequence

import basix.ufl
import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.wall.surfaces import surface_mesh


def polyline_mesh(comm: MPI.Comm, wires: Sequence[np.ndarray]) -> tuple[dolfinx.mesh.Mesh, dolfinx.mesh.MeshTags]:
    """A 1D mesh in 3D with one chain of straight segments per polyline.

    Args:
        comm: Communicator; the points are read on rank 0.
        wires: Polylines, each an (n_i, 3) array of points (mm).

    Returns:
        The mesh and cell tags holding the wire index of every local cell.
    """
    if comm.rank == 0:
        pts, cells, wid = [], [], []
        off = 0
        for i, p in enumerate(wires):
            p = np.asarray(p, dtype=float)
            if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
                raise InputError(f"wire {i}: need an (n >= 2, 3) array of points")
            pts.append(p)
            n = len(p)
            cells.append(np.column_stack([np.arange(n - 1), np.arange(1, n)]) + off)
            wid.append(np.full(n - 1, i))
            off += n
        x = np.concatenate(pts)
        c = np.concatenate(cells).astype(np.int64)
        w = np.concatenate(wid).astype(np.int64)
    else:
        x = np.zeros((0, 3))
        c = np.zeros((0, 2), dtype=np.int64)
        w = np.zeros(0, dtype=np.int64)
    el = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(3,)))
    mesh = dolfinx.mesh.create_mesh(comm, c, el, x)
    w_all = comm.bcast(w, root=0)
    n_local = mesh.topology.index_map(1).size_local + mesh.topology.index_map(1).num_ghosts
    cells_local = np.arange(n_local, dtype=np.int32)
    tags = dolfinx.mesh.meshtags(mesh, 1, cells_local, w_all[mesh.topology.original_cell_index[:n_local]].astype(np.int32))
    return mesh, tags


def triangle_mesh(comm: MPI.Comm, points: np.ndarray, triangles: np.ndarray) -> dolfinx.mesh.Mesh:
    """A triangle surface mesh in 3D from points (read on rank 0) and triangles, as given (no ghosts, no reorientation).

    The mesh of :func:`contour_fenicsx.wall.surfaces.surface_mesh`, the one surface builder.
    """
    return surface_mesh(comm, points, triangles, orient=False, check=False, ghost_mode="none").mesh


def rectangle_surface(comm: MPI.Comm, *, lx: float, ly: float, nx: int, ny: int, z: float = 0.0,
                      origin: Sequence[float] = (0.0, 0.0)) -> dolfinx.mesh.Mesh:
    """A flat rectangle [x0, x0+lx] x [y0, y0+ly] at height z, split into 2 nx ny triangles."""
    xs = np.linspace(origin[0], origin[0] + lx, nx + 1)
    ys = np.linspace(origin[1], origin[1] + ly, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z)])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return triangle_mesh(comm, pts, tris)


def _tangent(mesh: dolfinx.mesh.Mesh):
    Jm = ufl.Jacobian(mesh)
    t = ufl.as_vector([Jm[i, 0] for i in range(3)])
    return t / ufl.sqrt(ufl.dot(t, t))


def cable_residual(u, v, *, EA_N: float | dolfinx.fem.Constant, prestrain=0.0, quadrature_degree: int = 2):
    """Residual of a cable: W = EA/2 (e - e0)^2, e = (|x'|^2 - 1)/2 (Green strain).

    ``prestrain`` e0 < 0 gives the tension T = -EA e0 at u = 0 (a cable needs
    tension to carry transverse loads).
    """
    mesh = u.function_space.mesh
    t = _tangent(mesh)
    dxds = t + ufl.grad(u) * t
    e = 0.5 * (ufl.dot(dxds, dxds) - 1.0) - prestrain
    W = 0.5 * EA_N * e**2 * ufl.dx(metadata={"quadrature_degree": quadrature_degree})
    return ufl.derivative(W, u, v)


def timoshenko_residual(w, v, *, E_MPa: float, nu: float, radius_mm: float, load=None):
    """Linear Timoshenko beam (circular section), unknown w = (u, theta) in P1^6.

    Strains: Gamma = u' - theta x t (axial + shear), K = theta' (torsion +
    bending), one-point Gauss integration against shear locking. ``load`` is
    an optional distributed force (3-vector, N/mm).
    """
    mesh = w.function_space.mesh
    t = _tangent(mesh)
    u = ufl.as_vector([w[i] for i in range(3)])
    th = ufl.as_vector([w[i] for i in range(3, 6)])
    du = ufl.as_vector([v[i] for i in range(3)])
    dth = ufl.as_vector([v[i] for i in range(3, 6)])
    G = E_MPa / (2 * (1 + nu))
    A = np.pi * radius_mm**2
    I = np.pi * radius_mm**4 / 4
    ks = 6 * (1 + nu) / (7 + 6 * nu)
    P = ufl.Identity(3) - ufl.outer(t, t)

    def strains(a, b):
        gam = ufl.grad(a) * t - ufl.cross(b, t)
        kap = ufl.grad(b) * t
        return gam, kap

    g, k = strains(u, th)
    gv, kv = strains(du, dth)
    dx = ufl.dx(metadata={"quadrature_degree": 0})
    F = (E_MPa * A * ufl.dot(g, t) * ufl.dot(gv, t) + ks * G * A * ufl.dot(P * g, gv)
         + 2 * G * I * ufl.dot(k, t) * ufl.dot(kv, t) + E_MPa * I * ufl.dot(P * k, kv)) * dx
    if load is not None:
        F -= ufl.dot(load, du) * ufl.dx(metadata={"quadrature_degree": 1})
    return F


def membrane_foundation_residual(u, v, *, E_MPa: float, nu: float, thickness_mm: float, foundation_N_per_mm3: float):
    """Linear membrane (tangential gradient) on a Winkler foundation k u (per area)."""
    mu = E_MPa / (2 * (1 + nu))
    lam = E_MPa * nu / (1 - nu**2)
    eps = ufl.sym(ufl.grad(u))
    epv = ufl.sym(ufl.grad(v))
    dx = ufl.dx(metadata={"quadrature_degree": 2})
    return (thickness_mm * (2 * mu * ufl.inner(eps, epv) + lam * ufl.tr(eps) * ufl.tr(epv))
            + foundation_N_per_mm3 * ufl.dot(u, v)) * dx
