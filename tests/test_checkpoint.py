"""Checkpoints keyed by original indices reload on any partition; damaged files are refused in one line."""

from __future__ import annotations

import json
import re

import basix.ufl
import dolfinx
import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.io import checkpoint
from contour_fenicsx.io.checkpoint import (
    FORMAT_VERSION,
    StateArrays,
    StateGather,
    arrays_sha256,
    cell_keys,
    dof_keys,
    load_checkpoint,
    read_npz,
    save_checkpoint,
    vertex_keys,
    write_npz,
)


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


def _written(path, comm):
    mesh = _mesh(comm)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    f = dolfinx.fem.Function(V)
    f.interpolate(_vertex_value)
    save_checkpoint(path, comm, vertex_fields={"u": f}, meta={"stage": "crimp"})
    return V


def test_the_file_is_data_only_with_a_version_and_a_checksum(shared_tmp):
    path = shared_tmp / "s.npz"
    _written(path, MPI.COMM_SELF)
    with np.load(path, allow_pickle=False) as data:
        record = json.loads(bytes(data["meta"]).decode())
        arrays = {k: data[k] for k in data.files if k != "meta"}
    assert record["format_version"] == FORMAT_VERSION and record["sha256"] == arrays_sha256(arrays)
    assert not any(a.dtype.hasobject for a in arrays.values())
    with pytest.raises(InputError, match="not plain data"):
        write_npz(shared_tmp / "o.npz", {"x": np.array([{"a": 1}], dtype=object)}, {})


@pytest.mark.parametrize("damage", ["truncated", "corrupted", "tampered", "foreign version", "empty", "not npz"])
def test_a_damaged_file_is_refused_in_one_line_naming_it(shared_tmp, damage):
    path = shared_tmp / "s.npz"
    V = _written(path, MPI.COMM_SELF)
    raw = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "corrupted":  # one byte of the values flipped (the zip members are stored, not compressed)
        meta, arrays = read_npz(path)
        at = raw.find(arrays["v:u:values"].tobytes()[:64]) + 8
        path.write_bytes(raw[:at] + bytes([raw[at] ^ 0xFF]) + raw[at + 1:])
    elif damage == "tampered":  # values changed and the file written again with the old record
        meta, arrays = read_npz(path)
        arrays["v:u:values"] = arrays["v:u:values"] + 1.0
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        np.savez(path, **arrays)
    elif damage == "foreign version":
        meta, arrays = read_npz(path)
        arrays["meta"] = np.frombuffer(json.dumps(dict(meta, format_version=99)).encode(), dtype=np.uint8)
        np.savez(path, **arrays)
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.write_text("x,y,z\n1,2,3\n")
    with pytest.raises(InputError) as err:
        load_checkpoint(path, MPI.COMM_SELF, vertex_fields={"u": dolfinx.fem.Function(V)})
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and "delete it" in msg, msg
    assert re.search({"truncated": "cannot be read", "corrupted": "CRC|checksum", "tampered": "checksum",
                      "foreign version": "format version 99", "empty": "cannot be read",
                      "not npz": "cannot be read"}[damage], msg), msg


def test_a_write_interrupted_before_its_rename_leaves_the_old_file(shared_tmp, monkeypatch):
    path = shared_tmp / "s.npz"
    write_npz(path, {"x": np.arange(3.0)}, {"n": 1})
    monkeypatch.setattr(checkpoint.os, "replace", lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        write_npz(path, {"x": np.arange(4.0)}, {"n": 2})
    assert read_npz(path)[0]["n"] == 1 and not list(shared_tmp.glob(".*.tmp"))


@pytest.mark.mpi
def test_dof_keys_name_the_same_dofs_on_any_partition(comm, shared_tmp):
    """P1 vectors, degree-0 HHJ moments in a mixed space (the wall's) and quadrature data: keys unique, the
    same set on every partition, and a keyed state written here reads back on one rank at the same points."""
    def spaces(mesh):
        p1 = basix.ufl.element("Lagrange", "triangle", 1, shape=(3,))
        mixed = basix.ufl.mixed_element([p1, basix.ufl.element("HHJ", "triangle", 0)])
        q = basix.ufl.quadrature_element("triangle", (3,), degree=2)
        return [dolfinx.fem.functionspace(mesh, e) for e in (p1, mixed, q)]

    here, serial = spaces(_mesh(comm)), spaces(_mesh(MPI.COMM_SELF))
    for V, S in zip(here, serial):
        own = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        k = np.concatenate(comm.allgather(dof_keys(V)[:own]))
        ks = dof_keys(S)
        assert len(np.unique(k)) == len(k) == len(ks) and np.array_equal(np.sort(k), np.sort(ks))
    V, S = here[0], serial[0]
    f = dolfinx.fem.Function(V)
    f.interpolate(_vertex_value)
    g = StateGather(comm)
    own = V.dofmap.index_map.size_local * 3
    g.keyed("p1", dof_keys(V)[:own], {"u": f.x.array[:own]})
    path = shared_tmp / "keyed.npz"
    if comm.rank == 0:
        write_npz(path, g.arrays, {})
    comm.barrier()
    ref = dolfinx.fem.Function(S)
    ref.interpolate(_vertex_value)
    got = StateArrays(read_npz(path)[1], path).keyed("p1", "u", dof_keys(S))
    assert np.allclose(got, ref.x.array)
