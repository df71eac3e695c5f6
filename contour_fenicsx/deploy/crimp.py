"""Stage 0: driving the wires of the undeployed braid onto the crimped shape, and the crimped-state file.

The target is :func:`contour_fenicsx.meshes.braid_crimp.crimped_shape`; every
vertex follows :func:`~contour_fenicsx.meshes.braid_crimp.crimp_path` (axial
position, distance from the axis and azimuth interpolated) as a prescribed
displacement while the rotations are solved for, so the wires carry the
strains and triads of the crimped state when they arrive. The hub is held in
place and orientation.

Why the rotations need stiffness-proportional damping on the way: with
every centreline point prescribed, the twist of the wires is the only
freedom, and about half-way all wires of the outer layer snap-twist in one
step (static and mass-damped dynamic steps alike): the twist branch ends.
A small stiffness-proportional damping ``beta`` (the deployment's
``rayleigh_beta_s``, 0.01 s, :class:`~contour_fenicsx.beam.model.RayleighDamping`)
makes the snap a viscous motion the steps can follow.

The crimped state (the paper's imported preloaded configuration) is a file of
the beam state alone (:func:`save_beam_state`), keyed by the braid's input
vertex and cell indices with :mod:`contour_fenicsx.io.checkpoint` (data only, with a format
version and a checksum), so it loads
on any number of ranks and onto the braid after a rigid placement
(:func:`load_beam_state` rotates it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dolfinx
import numpy as np
from scipy.spatial import cKDTree

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.checkpoint import load_checkpoint, read_npz, save_checkpoint
from contour_fenicsx.meshes.braid import _merge_hub_vertices, smoothstep
from contour_fenicsx.meshes.braid_crimp import crimp_path, crimped_shape
from contour_fenicsx.solvers import StepperOptions
from contour_fenicsx.tags import HUB


@dataclass
class CrimpTarget:
    """The crimped shape keyed by the reference positions of the merged-hub braid mesh (every rank).

    Attributes:
        x_ref: Reference vertex positions of the merged braid ``(n, 3)``, mm.
        x_crimped: Their crimped positions, mm.
        hub: Hub point, mm.
        direction: Unit vector from the hub to the distal end.
        length_mm: Crimped device length (hub to distal tip), mm.
        summary: Cylinder radii and clearance of the shape (JSON-friendly).
    """

    x_ref: np.ndarray
    x_crimped: np.ndarray
    hub: np.ndarray
    direction: np.ndarray
    length_mm: float
    summary: dict

    @classmethod
    def from_braid(cls, bm: Any, *, lumen_radius_mm: float, gap_mm: float = 0.005) -> CrimpTarget:
        """Build from a ``build_braid_mesh(..., merge_hub=True)`` result (collective; geometry on rank 0)."""
        comm = bm.comm
        payload = None
        if comm.rank == 0:
            try:
                g = bm.geometry
                cs = crimped_shape(g, lumen_radius_mm=lumen_radius_mm, gap_mm=gap_mm)
                # the merged-hub numbering of build_braid_mesh (the hub at the mean pole in both states)
                x_ref = _merge_hub_vertices(g)[0]
                x_c = _merge_hub_vertices(dataclasses.replace(g, x=cs.x))[0]
                payload = dict(x_ref=x_ref, x_c=x_c, hub=cs.hub, direction=cs.direction, length=cs.length_mm,
                               summary={"cylinder_radii_mm": cs.cylinder_radii_mm.tolist(),
                                        "cylinders_per_family": cs.cylinders_per_family,
                                        "clearance_mm": cs.clearance_mm, "length_mm": cs.length_mm,
                                        "lumen_radius_mm": cs.lumen_radius_mm, "packing": cs.packing})
            except InputError as exc:
                payload = {"error": str(exc)}
        payload = comm.bcast(payload, root=0)
        if "error" in payload:
            raise InputError(payload["error"])
        return cls(x_ref=payload["x_ref"], x_crimped=payload["x_c"], hub=np.asarray(payload["hub"]),
                   direction=np.asarray(payload["direction"]), length_mm=float(payload["length"]),
                   summary=payload["summary"])

    def lookup(self, x: np.ndarray) -> np.ndarray:
        """Crimped positions of reference points ``x`` (which must be vertices of the braid)."""
        if not hasattr(self, "_tree"):
            self._tree = cKDTree(self.x_ref)
        d, i = self._tree.query(np.asarray(x, dtype=float))
        if len(d) and d.max() > 1e-8:
            raise InputError(f"crimp target: point {x[int(np.argmax(d))]} is not a vertex of the braid the target "
                             "was built for")
        return self.x_crimped[i]

    def displacement(self, *, t0: float, duration: float) -> Callable[[float, np.ndarray], np.ndarray]:
        """``f(t, X)`` -> displacement along the crimp path, C1 in time from ``t0`` to ``t0 + duration``."""
        targets: dict = {}
        last: dict = {}  # the beam asks once per displacement component: compute the path once per time

        def f(t: float, X: np.ndarray) -> np.ndarray:
            key = (X.shape, float(X.sum()))
            if key not in targets:
                targets[key] = self.lookup(X)
            if last.get("key") != (key, t):
                s = float(smoothstep((t - t0) / duration)) if duration > 0 else 1.0
                last["key"] = (key, t)
                last["u"] = crimp_path(X, targets[key], s, hub=self.hub, direction=self.direction) - X
            return last["u"]

        return f


def drive_onto_crimped_shape(beam: Any, target: CrimpTarget, *, t0: float, duration: float, steps: int = 40,
                             on_step: Callable[[Any], None] | None = None) -> list:
    """Move ``beam`` (dynamic, merged-hub braid) along the crimp path; returns the step records.

    The beam needs stiffness-proportional damping (see the module
    docstring). Its conditions are cleared at the end (the hub is held
    again by the coupled system).
    """
    if not (duration > 0 and steps >= 1):
        raise InputError("drive_onto_crimped_shape: need duration > 0 and steps >= 1")
    if beam.dynamics is None or beam.damping.beta_s <= 0:
        raise InputError("drive_onto_crimped_shape needs a dynamic beam with stiffness-proportional damping "
                         "(RayleighDamping(beta_s > 0)): the twist of the wires snaps half-way otherwise")
    everything = np.arange(beam.n_vertices, dtype=np.int32)
    beam.clear_conditions()
    beam.prescribe(everything, displacement=target.displacement(t0=t0, duration=duration))
    beam.prescribe(HUB, rotation=np.zeros(3))
    dt = duration / steps
    try:
        records = beam.solve_path(t0 + duration, StepperOptions(dt_initial=dt, dt_min=dt * 1e-4, dt_max=2 * dt),
                                  label="crimp path", on_step=on_step)
    finally:
        beam.clear_conditions()
    return records


#: Beam quadrature fields of spatial triads (rotate as ``Q Lambda``).
_TRIADS = ("Lambda_n", "Lambda_nM")
#: Nodal fields whose first three components are spatial vectors.
_NODAL = ("w", "u_n", "v_n", "a_n")


# ---------------------------------------------------------------------------- the crimped-state file
def _nodal_function(beam: Any, name: str, bs: int) -> Any:
    V = dolfinx.fem.functionspace(beam.mesh, ("Lagrange", 1, (bs,)))
    f = dolfinx.fem.Function(V, name=name)
    if not np.allclose(V.tabulate_dof_coordinates()[: beam.n_nodes], beam.X_nodes, atol=1e-12):
        raise RuntimeError("nodal checkpoint space does not share the beam's node numbering")
    return f


def _owned_cells(beam: Any) -> int:
    return int(beam.mesh.topology.index_map(1).size_local)


def beam_quadrature_field(beam: Any, key: str) -> Any:
    """The quadrature field of ``beam`` whose array its snapshot names ``key`` (``Lambda_n``, ``kappa_n``, ...)."""
    fields = {"Lambda_n": beam.Lambda_n, "kappa_n": beam.kappa_n, "Gamma_p": beam.Gamma_p, "K_p": beam.K_p}
    if beam.dynamics is not None:
        fields.update({"Lambda_nM": beam.Lambda_nM, "W_n": beam.W_n, "A_n": beam.A_n})
        fields.update(beam._rate_fields)
    return fields[key]


def _quadrature_rows(beam: Any, key: str, flat: np.ndarray) -> np.ndarray:
    qf = beam_quadrature_field(beam, key)
    arr = np.asarray(flat).reshape(-1, qf.size)
    return arr[qf.dofs].reshape(len(qf.cells), -1)


def save_beam_state(path: str | Path, beam: Any, *, meta: dict) -> None:
    """Write the committed beam state (collective; ``dtheta`` must be zero, i.e. after a commit).

    Args:
        path: The ``.npz`` file.
        beam: The degree-1 beam model.
        meta: JSON-friendly metadata stored with it.
    """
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
    for i, hook in enumerate(_state_hooks(beam)):  # the wires' material history (superelastic fibres)
        fields = hook.state_fields()
        for k, v in hook.state_arrays().items():
            qf = fields[k]
            cell_fields[f"hook{i}.{k}"] = (beam.mesh, v.reshape(-1, qf.size)[qf.dofs].reshape(len(qf.cells), -1)[:nc])
    save_checkpoint(path, beam.comm, vertex_fields=vertex_fields, cell_fields=cell_fields, meta=meta)


def _state_hooks(beam: Any) -> list[Any]:
    """The beam's constitutive hooks, each able to give its committed state as data (``state_arrays``)."""
    hooks = list(beam.contributions())
    for h in hooks:
        if not hasattr(h, "state_arrays"):
            raise InputError(f"the beam's constitutive hook {type(h).__name__} cannot save its state "
                             "(no state_arrays)")
    return hooks


def load_beam_state(path: str | Path, beam: Any, *, rotation: np.ndarray | None = None) -> dict:
    """Load a :func:`save_beam_state` file into ``beam`` (collective), optionally rotated rigidly.

    Spatial vectors become ``Q v``, triads ``Q Lambda``, nodal rotations
    ``Q R Q^T``; material strains and rates and the history of the wires'
    material law (superelastic fibres) are unchanged.

    Args:
        path: The ``.npz`` file.
        beam: The beam model, built on the placed mesh.
        rotation: The rotation ``Q`` of a rigid placement applied to the braid after the state was saved.

    Returns:
        The file's metadata.
    """
    Q = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
    snap = beam.snapshot()  # copies; filled below and restored in one go
    cur = snap.arrays
    vfs = {k: _nodal_function(beam, k, 6) for k in _NODAL if k in cur}
    vfs["Q_nodes"] = _nodal_function(beam, "Q_nodes", 9)
    cell_names = [k for k in cur if k not in _NODAL and k != "Q_nodes"]
    hooks = _state_hooks(beam)
    hook_names = [f"hook{i}.{k}" for i, h in enumerate(hooks) for k in h.state_fields()]
    meta, cells, _ = load_checkpoint(path, beam.comm, vertex_fields=vfs,
                                     cell_fields={k: beam.mesh for k in cell_names + hook_names})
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
        qf = beam_quadrature_field(beam, k)
        rows = np.asarray(cells[k]).reshape(nc, qf.n_points, *qf.shape)
        if k in _TRIADS:
            rows = Q @ rows
        flat = cur[k].reshape(-1, qf.size)
        flat[qf.dofs[:nc]] = rows.reshape(nc, qf.n_points, qf.size)
    for i, hook in enumerate(hooks):
        arrays = {}
        for k, qf in hook.state_fields().items():
            f = qf.function
            f.x.array[:] = 0.0
            f.x.array.reshape(-1, qf.size)[qf.dofs[:nc]] = np.asarray(cells[f"hook{i}.{k}"]).reshape(
                nc, qf.n_points, qf.size)
            f.x.scatter_forward()  # the ghost cells' values from their owners
            arrays[k] = f.x.array.copy()
        snap.hooks[i] = hook.snapshot_from_arrays(arrays)
    beam.restore(snap)
    for k in cell_names:
        beam_quadrature_field(beam, k).function.x.scatter_forward()
    return meta


def read_crimped_state_meta(path: Path, comm: Any, *, braid: dict, catheter_radius_mm: float,
                            wire_material: str | None = None) -> dict:
    """The crimped-state file's metadata (rank 0 reads, all get it), checked against the braid and catheter.

    Args:
        path: The crimped-state file.
        comm: Communicator.
        braid: The run's ``BraidParameters.as_dict()``.
        catheter_radius_mm: The run's catheter lumen radius.
        wire_material: The run's wire material (``None``: not checked); a file without one was crimped with
            elastic wires (before the superelastic ones).

    Returns:
        The metadata (crimp length, hub, axis, time, records).
    """
    if comm.rank == 0:
        try:
            meta = read_npz(path, what="crimped state", todo="crimp again (delete it)")[0]
        except InputError as exc:
            meta = {"error": str(exc)}
    else:
        meta = None
    meta = comm.bcast(meta, root=0)
    if "error" in meta:
        raise InputError(meta["error"])
    if meta.get("braid") != braid:
        raise InputError(f"crimped state {path} belongs to another braid (wires, resolution); crimp again or "
                         "choose the matching --preset/--wires-per-layer")
    if abs(float(meta.get("catheter_radius_mm", catheter_radius_mm)) - catheter_radius_mm) > 1e-9:
        raise InputError(f"crimped state {path} was crimped into a {meta['catheter_radius_mm']} mm lumen, this run "
                         f"uses {catheter_radius_mm} mm; crimp again or use the matching preset")
    crimped_with = str(meta.get("wire_material", "elastic"))
    if wire_material is not None and crimped_with != wire_material:
        raise InputError(f"crimped state {path} was crimped with {crimped_with} wires, this run has {wire_material} "
                         f"ones; crimp again or use --set wire_material={crimped_with}")
    return meta
