"""Aneurysm anatomies: where they come from, and the wall as a dolfinx mesh.

An :class:`Anatomy` is the tagged lumen surface the wall model and the
deployment consume (its data, assembly and folder format are in
:mod:`contour_fenicsx.meshes.anatomy_data`, re-exported here): triangles in mm
oriented outward, tagged :data:`~contour_fenicsx.tags.SAC` or
:data:`~contour_fenicsx.tags.PARENT_VESSEL`, with its outlets (facet tag
``100 + k``) and its neck (rim loop, neck plane, dome point).

Where anatomies come from:

* :func:`get_anatomy` (``"I"``, ``"II"``, ``"III"`` or a folder written by
  ``contour-fenicsx anatomy``) on a communicator;
* :func:`contour_fenicsx.meshes.anatomy.generate_case` (the bundled cases, gmsh
  OCC) and :func:`contour_fenicsx.meshes.surface_import.import_surface` (real
  segmentations).

:func:`wall_mesh` turns an anatomy into a distributed dolfinx mesh with the
cell and facet tags (through the one surface-mesh builder,
:func:`contour_fenicsx.wall.surfaces.surface_mesh`); :func:`save_anatomy` /
:func:`load_anatomy` write and read the folder format (``anatomy.json`` +
``wall.vtp``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.anatomy import CASES, generate_case
from contour_fenicsx.meshes.anatomy_data import (
    ANATOMY_JSON,
    FORMAT_NAME,
    FORMAT_VERSION,
    WALL_VTP,
    Anatomy,
    Neck,
    Outlet,
    anatomy_to_dict,
    assemble_anatomy,
    load_anatomy,
    make_neck,
    make_outlet,
    on_rank0,
    save_anatomy,
    validate_anatomy,
)

if TYPE_CHECKING:
    from contour_fenicsx.wall.surfaces import SurfaceMesh


def get_anatomy(spec: str | Path, *, comm=None, edge_length_mm: float | None = None, cache: bool = True) -> Anatomy:
    """A bundled case (``"I"``, ``"II"``, ``"III"``) or an anatomy folder, on every rank of ``comm``.

    Bundled cases are generated with gmsh on rank 0 (or read from the user
    cache, see :func:`contour_fenicsx.meshes.anatomy.generate_case`) and
    broadcast. ``edge_length_mm`` applies to bundled cases only.
    """
    s = str(spec)
    if s in CASES:
        return on_rank0(comm, lambda: generate_case(s, edge_length_mm=edge_length_mm, cache=cache))
    if edge_length_mm is not None:
        raise InputError("edge_length_mm applies to the bundled cases only; remesh a folder with `contour-fenicsx anatomy`")
    return load_anatomy(s, comm=comm)


def wall_mesh(anatomy: Anatomy | None, comm, *, rank: int = 0, ghost_mode: str = "shared_facet") -> SurfaceMesh:
    """The anatomy as a dolfinx mesh (triangles, gdim 3) with cell and facet tags.

    Collective on ``comm``. The mesh is built from the arrays on ``rank`` (the
    other ranks may pass the same anatomy or ``None``) and distributed; cell
    tags are SAC / PARENT_VESSEL, facet tags the outlet edges (``100 + k``).
    Cells keep the anatomy's outward vertex order; the input vertex and
    triangle numbers are ``mesh.geometry.input_global_indices`` and
    ``mesh.topology.original_cell_index``.

    Args:
        anatomy: The anatomy (needed on ``rank``).
        comm: MPI communicator.
        rank: The rank that holds the data.
        ghost_mode: ``"shared_facet"`` (default; interior-facet integrals in
            parallel need it) or ``"none"``.

    Returns:
        The mesh and its tags (unpacks as ``mesh, cell_tags, facet_tags``).
    """
    from contour_fenicsx.wall.surfaces import surface_mesh  # lazy: loads dolfinx and the wall model

    if comm.rank != rank:
        return surface_mesh(comm, None, None, orient=False, check=False, rank=rank, ghost_mode=ghost_mode)
    if anatomy is None:
        raise InputError("wall_mesh: the anatomy is needed on the rank that builds the mesh")
    edges, evals = anatomy.outlet_edges()
    return surface_mesh(comm, anatomy.points, anatomy.triangles, cell_values=anatomy.cell_tags, edges=edges,
                        edge_values=evals, orient=False, check=False, rank=rank, ghost_mode=ghost_mode)


def local_vertex_indices(mesh, input_indices: np.ndarray) -> np.ndarray:
    """Local geometry-node index of each input vertex index (-1 where not on this rank).

    For example ``local_vertex_indices(mesh, anatomy.neck.rim_vertices)``
    finds the rim vertices among this rank's nodes (owned or ghost).
    """
    gi = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    order = np.argsort(gi)
    q = np.asarray(input_indices, dtype=np.int64)
    pos = np.searchsorted(gi[order], q)
    pos = np.clip(pos, 0, len(gi) - 1) if len(gi) else pos
    out = np.full(len(q), -1, dtype=np.int64)
    if len(gi):
        hit = gi[order][pos] == q
        out[hit] = order[pos[hit]]
    return out


__all__ = [
    "ANATOMY_JSON",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "WALL_VTP",
    "Anatomy",
    "Neck",
    "Outlet",
    "anatomy_to_dict",
    "assemble_anatomy",
    "get_anatomy",
    "load_anatomy",
    "local_vertex_indices",
    "make_neck",
    "make_outlet",
    "on_rank0",
    "save_anatomy",
    "validate_anatomy",
    "wall_mesh",
]
