"""Checkpoints of distributed state that can be reloaded on any number of ranks.

Values are stored keyed by the mesh's *original* (input) indices: vertex
fields (P1 Lagrange functions, any block size) by the input index of their
geometry node, cell fields (DG0 or quadrature data: a fixed number of values
per cell) by the original cell index. Rank 0 writes one ``.npz`` file
atomically, so a crash while writing never leaves a truncated checkpoint, and
a run can resume with a different partition or number of ranks.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.results import atomic_write_bytes, to_jsonable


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
        path: ``.npz`` file to write (rank 0 writes it atomically).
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
        out["meta"] = np.frombuffer(json.dumps(to_jsonable(dict(meta or {}))).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez(buf, **out)  # type: ignore[arg-type]  # (numpy stubs take the dict for the allow_pickle flag)
        atomic_write_bytes(path, buf.getvalue())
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
    """Read a checkpoint written by :func:`save_checkpoint` (collective).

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
    if not path.is_file():
        raise InputError(f"checkpoint {path} does not exist")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # corrupt or not an npz
        raise InputError(f"checkpoint {path} cannot be read ({exc}); delete it or point to another one") from exc
    meta = json.loads(bytes(data["meta"]).decode())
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
    arrays = {k[2:]: data[k] for k in data.files if k.startswith("a:")}
    comm.barrier()
    return meta, cells, arrays
