"""1D meshes in 3D for wires given as node lists or parametric curves.

Used by the verification cases, the tests and the benchmark (the braid has
its own generator). Cells follow the node order, so each wire is oriented
from its first to its last node. Vertex tags mark the wire ends
(:data:`START`, :data:`END`); cell tags give the wire index.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import basix.ufl
import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.errors import InputError

START = 1
END = 2


@dataclass
class WireMesh:
    """A mesh of wires with its tags.

    Attributes:
        mesh: The dolfinx mesh (tdim 1, gdim 3).
        vertex_tags: ``START``/``END`` on the first/last vertex of every wire.
        cell_tags: Wire index of every cell.
    """

    mesh: dolfinx.mesh.Mesh
    vertex_tags: dolfinx.mesh.MeshTags
    cell_tags: dolfinx.mesh.MeshTags


def wires_mesh(comm: MPI.Comm, wires: Sequence[np.ndarray], *, degree: int = 1) -> WireMesh:
    """Mesh of several wires, each given by its nodes in order.

    Args:
        comm: Communicator; the node arrays are read on rank 0 only.
        wires: Per wire an ``(n_elements * degree + 1, 3)`` array of nodes
            (for ``degree=2`` every second node is a cell midpoint).
        degree: Geometry degree (1: straight segments, 2: curved cells).
    """
    if degree not in (1, 2):
        raise InputError(f"geometry degree must be 1 or 2, got {degree}")
    ends: list[int] = []
    starts: list[int] = []
    if comm.rank == 0:
        pts, cells, wire_of_cell = [], [], []
        offset = 0
        for k, nodes in enumerate(wires):
            nodes = np.asarray(nodes, dtype=float)
            if nodes.ndim != 2 or nodes.shape[1] != 3 or (len(nodes) - 1) % degree or len(nodes) < degree + 1:
                raise InputError(
                    f"wire {k}: need an (n*{degree}+1, 3) node array for degree {degree}, got shape {nodes.shape}"
                )
            n = (len(nodes) - 1) // degree
            i = offset + degree * np.arange(n)
            c = np.stack([i, i + degree], axis=1) if degree == 1 else np.stack([i, i + 2, i + 1], axis=1)
            pts.append(nodes)
            cells.append(c)
            wire_of_cell.append(np.full(n, k, dtype=np.int32))
            starts.append(offset)
            ends.append(offset + len(nodes) - 1)
            offset += len(nodes)
        x = np.concatenate(pts)
        cells_arr = np.concatenate(cells).astype(np.int64)
        wire_of_cell_arr = np.concatenate(wire_of_cell)
    else:
        x = np.zeros((0, 3))
        cells_arr = np.zeros((0, degree + 1), dtype=np.int64)
        wire_of_cell_arr = np.zeros(0, dtype=np.int32)
    starts = comm.bcast(starts, root=0)
    ends = comm.bcast(ends, root=0)
    element = basix.ufl.element("Lagrange", "interval", degree, shape=(3,))
    mesh = dolfinx.mesh.create_mesh(comm, cells_arr, element, x)  # type: ignore[arg-type]  # typed as its base class
    # vertex tags from the input node numbers of the wire ends
    tdim = 1
    mesh.topology.create_connectivity(0, tdim)
    n_vert = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
    verts = np.arange(n_vert, dtype=np.int32)
    geom_nodes = dolfinx.mesh.entities_to_geometry(mesh, 0, verts).reshape(-1)
    input_idx = np.asarray(mesh.geometry.input_global_indices)[geom_nodes]
    vals = np.zeros(n_vert, dtype=np.int32)
    vals[np.isin(input_idx, starts)] = START
    vals[np.isin(input_idx, ends)] = END
    tagged = np.flatnonzero(vals)
    vertex_tags = dolfinx.mesh.meshtags(mesh, 0, tagged.astype(np.int32), vals[tagged])
    # cell tags: wire index, moved with the cells by their original index
    all_wire = comm.bcast(wire_of_cell_arr if comm.rank == 0 else None, root=0)
    n_cells = mesh.topology.index_map(tdim).size_local + mesh.topology.index_map(tdim).num_ghosts
    orig = np.asarray(mesh.topology.original_cell_index)[:n_cells]
    cell_tags = dolfinx.mesh.meshtags(mesh, tdim, np.arange(n_cells, dtype=np.int32), all_wire[orig].astype(np.int32))
    return WireMesh(mesh=mesh, vertex_tags=vertex_tags, cell_tags=cell_tags)


def curve_nodes(curve: Callable[[np.ndarray], np.ndarray], n_elements: int, *, degree: int = 1,
                s_range: tuple[float, float] = (0.0, 1.0)) -> np.ndarray:
    """Nodes of ``n_elements`` cells at uniform parameter steps of ``curve(s) -> (len(s), 3)``."""
    if n_elements < 1:
        raise InputError(f"need at least one element, got {n_elements}")
    s = np.linspace(s_range[0], s_range[1], n_elements * degree + 1)
    return np.asarray(curve(s), dtype=float)


def curve_mesh(comm: MPI.Comm, curve: Callable[[np.ndarray], np.ndarray], n_elements: int, *, degree: int = 1,
               s_range: tuple[float, float] = (0.0, 1.0)) -> WireMesh:
    """One wire along a parametric curve (see :func:`curve_nodes`)."""
    nodes = curve_nodes(curve, n_elements, degree=degree, s_range=s_range) if comm.rank == 0 else np.zeros((0, 3))
    return wires_mesh(comm, [nodes] if comm.rank == 0 else [], degree=degree)


def straight_line(start: Sequence[float], end: Sequence[float]) -> Callable[[np.ndarray], np.ndarray]:
    """``s in [0, 1] -> start + s (end - start)``."""
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    return lambda s: a[None, :] + np.asarray(s)[:, None] * (b - a)[None, :]


def helix(radius: float, pitch: float, turns: float) -> Callable[[np.ndarray], np.ndarray]:
    """Helix about ``e_z`` starting at ``(radius, 0, 0)``; ``s in [0, 1]`` covers ``turns`` turns.

    ``pitch`` is the axial rise per turn.
    """
    def f(s):
        phi = 2.0 * np.pi * turns * np.asarray(s)
        return np.stack([radius * np.cos(phi), radius * np.sin(phi), pitch * turns * np.asarray(s)], axis=1)

    return f


def helix_length(radius: float, pitch: float, turns: float) -> float:
    """Arc length of :func:`helix`."""
    return turns * float(np.hypot(2.0 * np.pi * radius, pitch))
