"""Saving and loading deployment states.

Two kinds of files:

* the **crimped state** (stage 0, the imported preloaded configuration): the
  beam state alone, keyed by the braid's input vertex and cell indices with
  :mod:`contour_fenicsx.io.checkpoint`, so it loads on any number of ranks
  and onto the braid after a rigid placement (:func:`load_beam_state`
  rotates it);
* **stage checkpoints** of the whole coupled system (beams, wall, contact
  history, activation flags): one file per rank plus a metadata file written
  last, so a half-written checkpoint is never taken for a complete one.
  They resume on the same number of ranks (the partition is rebuilt
  identically from the same inputs); a different count is refused with a
  clear message. They are Python pickles: load only checkpoints this
  program wrote (a run's own ``--out`` folder).
"""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path

import dolfinx
import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.checkpoint import load_checkpoint, save_checkpoint
from contour_fenicsx.io.results import atomic_write_bytes, atomic_write_text

#: Beam quadrature fields of spatial triads (rotate as ``Q Lambda``).
_TRIADS = ("Lambda_n", "Lambda_nM")
#: Nodal fields whose first three components are spatial vectors.
_NODAL = ("w", "u_n", "v_n", "a_n")


def _nodal_function(beam, name: str, bs: int):
    V = dolfinx.fem.functionspace(beam.mesh, ("Lagrange", 1, (bs,)))
    f = dolfinx.fem.Function(V, name=name)
    if not np.allclose(V.tabulate_dof_coordinates()[: beam.n_nodes], beam.X_nodes, atol=1e-12):
        raise RuntimeError("nodal checkpoint space does not share the beam's node numbering")
    return f


def _owned_cells(beam) -> int:
    return beam.mesh.topology.index_map(1).size_local


def save_beam_state(path: str | Path, beam, *, meta: dict) -> None:
    """Write the committed beam state (collective; ``dtheta`` must be zero, i.e. after a commit)."""
    if beam.degree != 1:
        raise InputError("crimped-state files need a degree-1 beam")
    if np.abs(beam.w.x.array.reshape(-1, 6)[:, 3:]).max(initial=0.0) != 0.0:
        raise InputError("save_beam_state needs a committed state (rotation increments zero); commit the step first")
    arrays = beam.snapshot().arrays
    vertex_fields = {}
    for k in _NODAL:
        if k in arrays:
            f = _nodal_function(beam, k, 6)
            f.x.array[:] = arrays[k]
            vertex_fields[k] = f
    q = _nodal_function(beam, "Q_nodes", 9)
    q.x.array[: beam.n_nodes * 9] = arrays["Q_nodes"].reshape(-1)
    vertex_fields["Q_nodes"] = q
    nc = _owned_cells(beam)
    cell_fields = {}
    for k, v in arrays.items():
        if k in _NODAL or k == "Q_nodes":
            continue
        cell_fields[k] = (beam.mesh, _quadrature_rows(beam, k, v)[:nc])
    save_checkpoint(path, beam.comm, vertex_fields=vertex_fields, cell_fields=cell_fields, meta=meta)


def _quadrature_field(beam, key: str):
    fields = {"Lambda_n": beam.Lambda_n, "kappa_n": beam.kappa_n, "Gamma_p": beam.Gamma_p, "K_p": beam.K_p}
    if beam.dynamics is not None:
        fields.update({"Lambda_nM": beam.Lambda_nM, "W_n": beam.W_n, "A_n": beam.A_n})
        fields.update(beam._rate_fields)
    return fields[key]


def _quadrature_rows(beam, key: str, flat: np.ndarray) -> np.ndarray:
    qf = _quadrature_field(beam, key)
    arr = np.asarray(flat).reshape(-1, qf.size)
    return arr[qf.dofs].reshape(len(qf.cells), -1)


def load_beam_state(path: str | Path, beam, *, rotation: np.ndarray | None = None) -> dict:
    """Load a :func:`save_beam_state` file into ``beam`` (collective), optionally rotated rigidly.

    ``rotation`` is the rotation ``Q`` of a rigid placement applied to the
    braid after the state was saved (the beam must be built on the placed
    mesh): spatial vectors become ``Q v``, triads ``Q Lambda``, nodal
    rotations ``Q R Q^T``; material strains and rates are unchanged.
    Returns the file's metadata.
    """
    Q = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
    snap = beam.snapshot()  # copies; filled below and restored in one go
    cur = snap.arrays
    vfs = {k: _nodal_function(beam, k, 6) for k in _NODAL if k in cur}
    vfs["Q_nodes"] = _nodal_function(beam, "Q_nodes", 9)
    cell_names = [k for k in cur if k not in _NODAL and k != "Q_nodes"]
    meta, cells, _ = load_checkpoint(path, beam.comm, vertex_fields=vfs,
                                     cell_fields={k: beam.mesh for k in cell_names})
    for k in _NODAL:  # ghosts were filled by scatter_forward inside load_checkpoint
        if k not in vfs:
            continue
        a = vfs[k].x.array.reshape(-1, 6).copy()
        a[:, :3] = a[:, :3] @ Q.T
        a[:, 3:] = a[:, 3:] @ Q.T
        cur[k][:] = a.reshape(-1)
    R = vfs["Q_nodes"].x.array.reshape(-1, 3, 3)[: beam.n_nodes]
    cur["Q_nodes"] = Q @ R @ Q.T
    nc = _owned_cells(beam)
    for k in cell_names:
        qf = _quadrature_field(beam, k)
        rows = np.asarray(cells[k]).reshape(nc, qf.n_points, *qf.shape)
        if k in _TRIADS:
            rows = Q @ rows
        flat = cur[k].reshape(-1, qf.size)
        flat[qf.dofs[:nc]] = rows.reshape(nc, qf.n_points, qf.size)
    beam.restore(snap)
    for k in cell_names:
        _quadrature_field(beam, k).function.x.scatter_forward()
    return meta


# ---------------------------------------------------------------------------- stage checkpoints
def stage_checkpoint_paths(folder: Path, stage: str, comm) -> tuple[Path, Path]:
    """(this rank's state file, the metadata file) of a stage checkpoint."""
    return folder / f"{stage}.rank{comm.rank}of{comm.size}.pkl", folder / f"{stage}.json"


def save_stage_checkpoint(folder: Path, stage: str, system, *, comm, meta: dict) -> Path:
    """Write the whole system state after ``stage`` (collective); the metadata file goes last."""
    folder.mkdir(parents=True, exist_ok=True)
    state, meta_path = stage_checkpoint_paths(folder, stage, comm)
    buf = io.BytesIO()
    pickle.dump(system.checkpoint_state(), buf, protocol=pickle.HIGHEST_PROTOCOL)
    atomic_write_bytes(state, buf.getvalue())
    comm.barrier()
    if comm.rank == 0:
        atomic_write_text(meta_path, json.dumps(dict(meta, ranks=comm.size, stage=stage), indent=1))
    comm.barrier()
    return meta_path


def read_stage_meta(folder: Path, stage: str) -> dict | None:
    """Metadata of a complete stage checkpoint, or ``None``."""
    p = folder / f"{stage}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def load_stage_checkpoint(folder: Path, stage: str, system, *, comm) -> dict:
    """Restore ``system`` from a stage checkpoint written on the same number of ranks."""
    meta = read_stage_meta(folder, stage)
    if meta is None:
        raise InputError(f"no complete checkpoint of stage {stage!r} in {folder}")
    if int(meta.get("ranks", -1)) != comm.size:
        raise InputError(f"the checkpoint of stage {stage!r} in {folder} was written on {meta.get('ranks')} ranks; "
                         f"resume with mpirun -n {meta.get('ranks')} (this run has {comm.size})")
    state, _ = stage_checkpoint_paths(folder, stage, comm)
    try:
        snap = pickle.loads(state.read_bytes())
        system.restore_checkpoint(snap)
    except (OSError, pickle.UnpicklingError, ValueError, KeyError, IndexError) as exc:
        raise InputError(f"checkpoint {state} cannot be used ({exc}); delete {folder} to start again") from exc
    return meta
