"""Checkpoints keyed by original indices reload on any partition."""

from __future__ import annotations

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.checkpoint import cell_keys, load_checkpoint, save_checkpoint, vertex_keys


def _mesh(comm):
    return dolfinx.mesh.create_unit_square(comm, 6, 5, ghost_mode=dolfinx.mesh.GhostMode.shared_facet)


def _vertex_value(X):
    return np.stack([X[0] + 10 * X[1], X[1] ** 2 - X[0], 3.0 + 0 * X[0]])


@pytest.mark.mpi
def test_roundtrip_across_partitions(comm, shared_tmp):
    mesh = _mesh(comm)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    f = dolfinx.fem.Function(V)
    f.interpolate(_vertex_value)
    ck = cell_keys(mesh)
    cdata = np.stack([ck * 1.0, -ck * 2.0], axis=1).reshape(-1, 2, 1)
    path = shared_tmp / "state.npz"
    save_checkpoint(path, comm, vertex_fields={"u": f}, cell_fields={"q": (mesh, cdata)},
                    arrays={"t": np.array([0.5])}, meta={"stage": "crimp", "step": 7})
    # reload on a serial (self) communicator: a different partition of the same mesh
    smesh = _mesh(MPI.COMM_SELF)
    Vs = dolfinx.fem.functionspace(smesh, ("Lagrange", 1, (3,)))
    g = dolfinx.fem.Function(Vs)
    meta, cells, arrays = load_checkpoint(path, MPI.COMM_SELF, vertex_fields={"u": g}, cell_fields={"q": smesh})
    ref = dolfinx.fem.Function(Vs)
    ref.interpolate(_vertex_value)
    assert np.allclose(g.x.array, ref.x.array)
    sk = cell_keys(smesh)
    assert np.allclose(cells["q"][:, 0, 0], sk) and np.allclose(cells["q"][:, 1, 0], -2 * sk)
    assert meta == {"stage": "crimp", "step": 7} and arrays["t"][0] == 0.5
    # and back on the original communicator
    h = dolfinx.fem.Function(V)
    load_checkpoint(path, comm, vertex_fields={"u": h})
    assert np.allclose(h.x.array, f.x.array)


def test_mismatched_mesh_and_missing_file_are_refused(comm, shared_tmp):
    mesh = _mesh(comm)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    f = dolfinx.fem.Function(V)
    path = shared_tmp / "s.npz"
    save_checkpoint(path, comm, vertex_fields={"u": f})
    big = dolfinx.mesh.create_unit_square(comm, 9, 9)
    W = dolfinx.fem.functionspace(big, ("Lagrange", 1))
    with pytest.raises(InputError, match="does not match"):
        load_checkpoint(path, comm, vertex_fields={"u": dolfinx.fem.Function(W)})
    with pytest.raises(InputError, match="does not exist"):
        load_checkpoint(shared_tmp / "nope.npz", comm)
    assert len(vertex_keys(V)) == V.dofmap.index_map.size_local
