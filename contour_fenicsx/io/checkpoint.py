"""Data-only checkpoints of distributed state that reload on any number of ranks.

Values are stored keyed by the mesh's *original* (input) indices: vertex
fields (P1 Lagrange functions, any block size) by the input index of their
geometry node, cell fields (DG0 or quadrature data: a fixed number of values
per cell) by the original cell index, and any dof of the spaces the models use
(:func:`dof_keys`: P1 on the vertices, one dof per edge, cell-interior data)
by the input indices of its entity. Rank 0 writes one ``.npz`` file: arrays
only, read back with ``allow_pickle=False``, and a JSON record in it (``meta``)
with :data:`FORMAT_VERSION` and the SHA-256 of the arrays (:func:`arrays_sha256`).
The file is written to a temporary name, synced and renamed
(:func:`write_npz`), so a crash while writing never leaves a file that looks
complete; a truncated, corrupted, tampered or foreign-version file is refused
with one line (:func:`read_npz`). A run can resume with a different partition
or number of ranks.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import basix
import numpy as np
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.results import to_jsonable

#: Version of the data-only checkpoint layout (files without one, or with another, are refused).
FORMAT_VERSION = 2
#: Test hook: seconds :func:`write_npz` sleeps between writing the temporary file and renaming it (the kill
#: tests stop a run there). Unset in normal use.
WRITE_DELAY_ENV = "CONTOUR_FENICSX_TEST_CHECKPOINT_WRITE_DELAY_S"


# ---------------------------------------------------------------------------- files
def arrays_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of ``arrays`` (in name order)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str:
    """Write ``arrays`` and the JSON ``meta`` as one ``.npz`` file, atomically (this rank alone).

    ``meta`` gets ``format_version`` and ``sha256`` (of the arrays). The data
    goes to a temporary file in the same folder, is synced to disk, and is
    renamed onto ``path``: a reader sees the old file or the whole new one.

    Returns:
        The arrays' SHA-256.
    """
    path = Path(path)
    out = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in out.items():
        if k == "meta" or v.dtype.hasobject:
            raise InputError(f"checkpoint {path}: array {k!r} is not plain data")
    sha = arrays_sha256(out)
    record = dict(to_jsonable(dict(meta)), format_version=FORMAT_VERSION, sha256=sha)
    out["meta"] = np.frombuffer(json.dumps(record).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **out)  # type: ignore[arg-type]  # (numpy stubs mistype the keyword arrays of savez)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())
        delay = os.environ.get(WRITE_DELAY_ENV)
        if delay:
            time.sleep(float(delay))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)  # the rename itself reaches the disk
    finally:
        os.close(dfd)
    return sha


def read_npz(path: str | Path, *, what: str = "checkpoint",
             todo: str = "delete it or point to another one") -> tuple[dict, dict[str, np.ndarray]]:
    """Read and verify a :func:`write_npz` file; any fault is one :class:`InputError` line.

    Args:
        path: The file.
        what: What the file is, for the message (``"checkpoint"``, ``"crimped state"``).
        todo: What the user should do about a bad file, for the message.

    Returns:
        (meta, arrays): the JSON record and the arrays (loaded into memory).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} {path} does not exist; {todo}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(bytes(arrays.pop("meta")).decode())
        if not isinstance(meta, dict):
            raise ValueError("its record is not a JSON object")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{what} {path} cannot be read (truncated or not a checkpoint: {why}); {todo}") from exc
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise InputError(f"{what} {path} has format version {version!r}, this program reads {FORMAT_VERSION} "
                         f"(older checkpoints: benchmarks/carry_run.py convert); {todo}")
    if meta.get("sha256") != arrays_sha256(arrays):
        raise InputError(f"{what} {path} fails its checksum (corrupted or edited); {todo}")
    return meta, arrays


# ---------------------------------------------------------------------------- keys
def vertex_keys(V: Any) -> np.ndarray:
    """Input (original) geometry-node index of each owned dof block of a P1 space."""
    mesh = V.mesh
    if V.element.basix_element.degree != 1 or V.element.basix_element.discontinuous:
        raise InputError("vertex checkpoints need a continuous P1 Lagrange space")
    n_vertices_cell = V.dofmap.list.shape[1]
    gdofs = mesh.geometry.dofmaps[0][:, :n_vertices_cell]
    nloc = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
    dof_to_node = np.full(nloc, -1, dtype=np.int64)
    dof_to_node[V.dofmap.list.ravel()] = gdofs.ravel()
    keys = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[dof_to_node]
    return keys[: V.dofmap.index_map.size_local]


def cell_keys(mesh: Any) -> np.ndarray:
    """Original index of each owned cell."""
    tdim = mesh.topology.dim
    n = mesh.topology.index_map(tdim).size_local
    return np.asarray(mesh.topology.original_cell_index[:n], dtype=np.int64)


def dof_keys(V: Any) -> np.ndarray:
    """A partition-independent key of every local dof (owned, then ghosts; blocks unrolled) of ``V``.

    A dof is keyed by its entity (a vertex by its input index, an edge by its
    two vertices' input indices, a cell by its original index), its place
    among the entity's dofs and its block component. Entities of dimension
    between 0 and the cell's carry at most one dof each (P1 and degree-0 HHJ
    spaces, quadrature data: the spaces of the beam and the wall).
    """
    mesh = V.mesh
    comm = mesh.comm
    tdim = mesh.topology.dim
    layout = V.dofmap.dof_layout
    bs = int(V.dofmap.index_map_bs)
    im = V.dofmap.index_map
    cells = np.asarray(V.dofmap.list)
    topo = basix.topology(basix.CellType[mesh.topology.cell_name()])
    nv = len(topo[0])
    vin = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[mesh.geometry.dofmaps[0][: len(cells), :nv]]
    n_in = comm.allreduce(int(vin.max(initial=-1)) + 1, op=MPI.MAX)
    ocell = np.asarray(mesh.topology.original_cell_index[: len(cells)], dtype=np.int64)
    width = max(len(layout.entity_dofs(d, i)) for d in range(tdim + 1) for i in range(len(topo[d])))
    keys = np.full(im.size_local + im.num_ghosts, -1, dtype=np.int64)
    for d in range(tdim + 1):
        for i, verts in enumerate(topo[d]):
            ed = list(layout.entity_dofs(d, i))
            if not ed:
                continue
            if 0 < d < tdim and len(ed) > 1:
                raise InputError("dof_keys: a space with several dofs per edge (orientation-dependent) is not "
                                 "supported by the checkpoints")
            if d == tdim:
                ent = ocell
            elif d == 0:
                ent = vin[:, verts[0]]
            else:
                a, b = vin[:, verts[0]], vin[:, verts[1]]
                ent = np.minimum(a, b) * n_in + np.maximum(a, b)
            for pos, j in enumerate(ed):
                keys[cells[:, j]] = (ent * (tdim + 1) + d) * width + pos
    if np.any(keys < 0):
        raise RuntimeError("dof_keys: some local dofs belong to no local cell")
    return (keys[:, None] * bs + np.arange(bs)).ravel()


# ---------------------------------------------------------------------------- distributed state
class StateGather:
    """Collects a distributed state into arrays for one file on rank 0 (every call is collective).

    ``keyed`` values (one row per key, the owned entries of each rank) are
    stored sorted by key, ``split`` arrays (each rank's own list, e.g. its
    contact candidates) in rank order with their counts, ``replicated`` ones
    (the same on every rank) from rank 0.
    """

    def __init__(self, comm: Any) -> None:
        self.comm = comm
        self.arrays: dict[str, np.ndarray] = {}

    def keyed(self, space: str, keys: np.ndarray, fields: Mapping[str, np.ndarray]) -> None:
        """Rows of ``fields`` keyed by ``keys`` (this rank's owned entries)."""
        allk = self.comm.gather(np.asarray(keys, dtype=np.int64), root=0)
        allv = {n: self.comm.gather(np.asarray(v), root=0) for n, v in fields.items()}
        if self.comm.rank != 0:
            return
        k = np.concatenate(allk)
        order = np.argsort(k, kind="stable")
        k = k[order]
        if len(k) > 1 and np.any(k[1:] == k[:-1]):
            raise RuntimeError(f"state space {space!r}: a key is owned by two ranks")
        self.arrays[f"{space}:keys"] = k
        for n, parts in allv.items():
            self.arrays[f"{space}/{n}"] = np.concatenate(parts)[order]

    def split(self, name: str, value: np.ndarray) -> None:
        """This rank's own array (rows concatenated in rank order)."""
        parts = self.comm.gather(np.asarray(value), root=0)
        if self.comm.rank == 0:
            self.arrays[name] = np.concatenate(parts)
            self.arrays[f"{name}:counts"] = np.array([len(p) for p in parts], dtype=np.int64)

    def replicated(self, name: str, value: Any) -> None:
        """An array that every rank holds alike (rank 0's is kept)."""
        if self.comm.rank == 0:
            self.arrays[name] = np.asarray(value)


class StateArrays:
    """The arrays of a :class:`StateGather` file, as every rank picks its part of them."""

    def __init__(self, arrays: Mapping[str, np.ndarray], path: str | Path) -> None:
        self.arrays = dict(arrays)
        self.path = Path(path)

    def has(self, name: str) -> bool:
        """Whether the file holds ``name`` (a replicated or split array, or a keyed space)."""
        return name in self.arrays or f"{name}:keys" in self.arrays

    def get(self, name: str) -> np.ndarray:
        """A replicated array."""
        if name not in self.arrays:
            raise InputError(f"checkpoint {self.path} has no {name!r}; it was written by other code (delete it)")
        return self.arrays[name]

    def keyed(self, space: str, name: str, keys: np.ndarray) -> np.ndarray:
        """The rows of field ``name`` of ``space`` for ``keys`` (all must be stored)."""
        stored = self.get(f"{space}:keys")
        values = self.get(f"{space}/{name}")
        keys = np.asarray(keys, dtype=np.int64)
        pos = np.searchsorted(stored, keys)
        ok = (pos < len(stored)) & (stored[np.minimum(pos, len(stored) - 1)] == keys)
        if not np.all(ok):
            raise InputError(f"checkpoint {self.path} does not match this model: {int((~ok).sum())} entries of "
                             f"{space!r} have no stored values (another mesh or braid; delete it)")
        return values[pos]

    def split(self, name: str) -> list[np.ndarray]:
        """The per-rank arrays of the writing ranks, in rank order."""
        a, counts = self.get(name), self.get(f"{name}:counts")
        return list(np.split(a, np.cumsum(counts)[:-1]))


# ---------------------------------------------------------------------------- fields on meshes
def _gather_sorted(comm: Any, keys: np.ndarray, values: np.ndarray) -> tuple[Any, Any]:
    allk = comm.gather(keys, root=0)
    allv = comm.gather(values, root=0)
    if comm.rank != 0:
        return None, None
    k = np.concatenate(allk)
    v = np.concatenate(allv)
    order = np.argsort(k, kind="stable")
    return k[order], v[order]


def _function_blocks(f: Any) -> np.ndarray:
    V = f.function_space
    bs = V.dofmap.index_map_bs
    n = V.dofmap.index_map.size_local
    return f.x.array[: n * bs].reshape(n, bs).copy()


def save_checkpoint(
    path: str | Path,
    comm: Any,
    *,
    vertex_fields: Mapping[str, Any] | None = None,
    cell_fields: Mapping[str, tuple[Any, np.ndarray]] | None = None,
    arrays: Mapping[str, np.ndarray] | None = None,
    meta: Mapping[str, Any] | None = None,
) -> None:
    """Write a checkpoint (collective).

    Args:
        path: ``.npz`` file to write (rank 0 writes it atomically, :func:`write_npz`).
        comm: Communicator of the meshes.
        vertex_fields: Name -> P1 ``dolfinx.fem.Function``.
        cell_fields: Name -> (mesh, array of shape (n_owned_cells, ...)).
        arrays: Name -> small replicated array (same on every rank; rank 0's is kept).
        meta: JSON-serializable metadata (time, stage, step, parameters).
    """
    out: dict[str, np.ndarray] = {}
    for name, f in (vertex_fields or {}).items():
        k, v = _gather_sorted(comm, vertex_keys(f.function_space), _function_blocks(f))
        if comm.rank == 0:
            out[f"v:{name}:keys"], out[f"v:{name}:values"] = k, v
    for name, (mesh, data) in (cell_fields or {}).items():
        keys = cell_keys(mesh)
        data = np.asarray(data)
        if data.shape[0] != len(keys):
            raise InputError(f"cell field {name!r} has {data.shape[0]} rows for {len(keys)} owned cells")
        k, v = _gather_sorted(comm, keys, data)
        if comm.rank == 0:
            out[f"c:{name}:keys"], out[f"c:{name}:values"] = k, v
    if comm.rank == 0:
        for name, a in (arrays or {}).items():
            out[f"a:{name}"] = np.asarray(a)
        write_npz(path, out, dict(meta or {}))
    comm.barrier()


def _lookup(stored_keys: np.ndarray, stored_values: np.ndarray, keys: np.ndarray, what: str) -> np.ndarray:
    pos = np.searchsorted(stored_keys, keys)
    ok = (pos < len(stored_keys)) & (stored_keys[np.minimum(pos, len(stored_keys) - 1)] == keys)
    if not np.all(ok):
        raise InputError(f"checkpoint does not match this mesh: {int((~ok).sum())} {what} have no stored values")
    return stored_values[pos]


def load_checkpoint(
    path: str | Path,
    comm: Any,
    *,
    vertex_fields: Mapping[str, Any] | None = None,
    cell_fields: Mapping[str, Any] | None = None,
) -> tuple[dict, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Read a checkpoint written by :func:`save_checkpoint` (collective; every rank reads the file).

    Args:
        path: The ``.npz`` file.
        comm: Communicator of the meshes.
        vertex_fields: Name -> P1 Function to fill (owned dofs set, ghosts updated).
        cell_fields: Name -> mesh; the owned cells' rows are returned.

    Returns:
        (meta, cell_data, arrays): metadata, name -> (n_owned_cells, ...) arrays,
        and the replicated arrays.
    """
    path = Path(path)
    meta, data = read_npz(path)
    meta = {k: v for k, v in meta.items() if k not in ("format_version", "sha256")}
    for name, f in (vertex_fields or {}).items():
        if f"v:{name}:keys" not in data:
            raise InputError(f"checkpoint {path} has no vertex field {name!r}")
        V = f.function_space
        vals = _lookup(data[f"v:{name}:keys"], data[f"v:{name}:values"], vertex_keys(V), f"vertices of {name!r}")
        bs = V.dofmap.index_map_bs
        if vals.shape[1] != bs:
            raise InputError(f"checkpoint field {name!r} has block size {vals.shape[1]}, the function {bs}")
        n = V.dofmap.index_map.size_local
        f.x.array[: n * bs] = vals.reshape(-1)
        f.x.scatter_forward()
    cells = {}
    for name, mesh in (cell_fields or {}).items():
        if f"c:{name}:keys" not in data:
            raise InputError(f"checkpoint {path} has no cell field {name!r}")
        cells[name] = _lookup(data[f"c:{name}:keys"], data[f"c:{name}:values"], cell_keys(mesh), f"cells of {name!r}")
    arrays = {k[2:]: data[k] for k in data if k.startswith("a:")}
    comm.barrier()
    return meta, cells, arrays
