"""Checks a wall mesh must pass before any assembly.

* topology (:func:`contour_fenicsx.meshes.surface_checks.check_surface` on
  the whole surface, gathered to rank 0): no degenerate triangles, no
  non-manifold edges, consistent orientation of the cells *as dolfinx holds
  them* (the shell's normals and hinge angles follow the cell vertex order);
* ghosting: the bending terms live on interior edges (``dS``); in parallel
  every edge shared by two cells must see both (``GhostMode.shared_facet``),
  otherwise edges on the partition boundary would be silently dropped.
"""

from __future__ import annotations

import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.surface_checks import check_surface


def vertex_geometry_nodes(mesh: dolfinx.mesh.Mesh) -> np.ndarray:
    """Geometry node index (row of ``mesh.geometry.x``) of every local vertex."""
    im = mesh.topology.index_map(0)
    nv = im.size_local + im.num_ghosts
    mesh.topology.create_connectivity(0, mesh.topology.dim)
    return dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).ravel()


def gather_surface(mesh: dolfinx.mesh.Mesh) -> tuple[np.ndarray, np.ndarray] | None:
    """``(points, triangles)`` of the whole surface on rank 0 (None elsewhere).

    Vertices are numbered globally; triangles keep dolfinx's cell vertex order.
    """
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim, 0)
    imv = mesh.topology.index_map(0)
    nc = mesh.topology.index_map(tdim).size_local
    c2v = mesh.topology.connectivity(tdim, 0).array.reshape(-1, 3)[:nc]
    tris = imv.local_to_global(c2v.ravel()).reshape(-1, 3)
    nv = imv.size_local
    gidx = imv.local_to_global(np.arange(nv, dtype=np.int32))
    pts = mesh.geometry.x[vertex_geometry_nodes(mesh)[:nv]]
    all_tris = mesh.comm.gather(tris, root=0)
    all_idx = mesh.comm.gather(gidx, root=0)
    all_pts = mesh.comm.gather(pts, root=0)
    if mesh.comm.rank != 0:
        return None
    n = imv.size_global
    points = np.zeros((n, 3))
    for i, p in zip(all_idx, all_pts):
        points[i] = p
    return points, np.concatenate(all_tris)


def check_wall_mesh(mesh: dolfinx.mesh.Mesh, *, what: str = "wall mesh") -> None:
    """Raise :class:`InputError` (on every rank) if ``mesh`` cannot carry the shell."""
    comm = mesh.comm
    data = gather_surface(mesh)
    message = None
    if comm.rank == 0:
        assert data is not None  # gathered on rank 0
        points, tris = data
        try:
            check_surface(points, tris, what=what)
        except InputError as exc:
            message = str(exc)
    message = comm.bcast(message, root=0)
    if message:
        raise InputError(message)
    if comm.size == 1:
        return
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    f2c = mesh.topology.connectivity(tdim - 1, tdim)
    nf = mesh.topology.index_map(tdim - 1).size_local
    one_sided = np.flatnonzero(np.diff(f2c.offsets)[:nf] == 1)
    exterior = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    missing = np.setdiff1d(one_sided, exterior).size
    missing = comm.allreduce(int(missing), op=MPI.SUM)
    if missing:
        raise InputError(
            f"{what}: {missing} interior edges see only one of their two cells on this rank: the mesh was "
            "distributed without facet ghosts, so the shell's bending terms would be lost. Create it with "
            "dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, 2) as partitioner "
            "(contour_fenicsx.wall.surfaces.surface_mesh does this)")


__all__ = ["check_wall_mesh", "gather_surface", "vertex_geometry_nodes"]
