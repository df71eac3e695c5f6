"""gmsh sessions for the generators: deterministic options, uniform sizes, mesh extraction.

:func:`gmsh_model` is the session of the bundled anatomies and the surface
import (with :func:`set_uniform_size`); :func:`occ_surface_arrays` meshes an
OCC model as the wall verification surfaces are meshed and returns numpy
arrays. gmsh itself is imported only when a session starts.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from contour_fenicsx.errors import InputError


@contextlib.contextmanager
def gmsh_model(name: str) -> Iterator[Any]:
    """A fresh gmsh model with quiet, single-threaded, deterministic options.

    Initializes gmsh if needed (and finalizes it afterwards only then); the
    model is removed on exit.
    """
    import gmsh  # lazy: gmsh loads its C++ library, only mesh generation needs it

    owner = not gmsh.isInitialized()
    if owner:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 1)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads1D", 1)
        gmsh.option.setNumber("Mesh.MaxNumThreads2D", 1)
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        gmsh.option.setNumber("Mesh.MeshSizeFactor", 1.0)
        gmsh.model.add(name)
        yield gmsh
    finally:
        with contextlib.suppress(Exception):
            gmsh.model.remove()
        if owner:
            gmsh.finalize()


def set_uniform_size(gmsh, h: float) -> None:
    """Uniform target edge length ``h`` (Frontal-Delaunay, first order) for the next ``generate``."""
    gmsh.option.setNumber("Mesh.MeshSizeMin", h)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
    gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay
    gmsh.option.setNumber("Mesh.ElementOrder", 1)
    gmsh.option.setNumber("Mesh.RandomFactor", 1e-9)


def occ_surface_arrays(
    build: Callable[[Any], tuple[dict[int, list[int]], dict[int, list[int]]]], *, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mesh an OCC model with edge lengths between ``h/2`` and ``h`` (the wall verification surfaces).

    ``build(gmsh)`` adds the geometry and returns ``(surface_groups,
    curve_groups)``: tag value -> OCC entities. Runs its own gmsh session
    (quiet, one thread, Frontal-Delaunay).

    Returns:
        (points, triangles, triangle tags, edges, edge tags) of the mesh.
    """
    import gmsh  # lazy: gmsh loads its C++ library, only mesh generation needs it

    if not h > 0:
        raise InputError(f"edge length must be > 0, got {h}")
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.model.add("wall")
        sg, cg = build(gmsh)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.5 * h)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        return _gmsh_arrays(gmsh, sg, cg)
    finally:
        gmsh.finalize()


def _gmsh_arrays(gmsh, surface_groups: dict[int, list[int]], curve_groups: dict[int, list[int]]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Nodes, triangles with tags and tagged boundary edges of the current gmsh model."""
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    order = np.argsort(node_tags)
    node_tags = node_tags[order]
    pts = coords.reshape(-1, 3)[order]

    def idx(nodes):
        return np.searchsorted(node_tags, nodes)

    tris, tvals = [], []
    for value, ents in surface_groups.items():
        for e in ents:
            types, _, nodes = gmsh.model.mesh.getElements(2, e)
            for t, nd in zip(types, nodes):
                if t != 2:
                    raise InputError("gmsh produced non-triangle surface elements")
                tr = idx(nd).reshape(-1, 3)
                tris.append(tr)
                tvals.append(np.full(len(tr), value, dtype=np.int32))
    eds, evals = [], []
    for value, ents in curve_groups.items():
        for e in ents:
            types, _, nodes = gmsh.model.mesh.getElements(1, e)
            for t, nd in zip(types, nodes):
                ed = idx(nd).reshape(-1, 2)
                eds.append(ed)
                evals.append(np.full(len(ed), value, dtype=np.int32))
    tri = np.concatenate(tris)
    used = np.unique(tri)
    remap = -np.ones(len(pts), dtype=np.int64)
    remap[used] = np.arange(len(used))
    ed = remap[np.concatenate(eds)] if eds else np.zeros((0, 2), dtype=np.int64)
    return (pts[used], remap[tri], np.concatenate(tvals), ed,
            np.concatenate(evals) if evals else np.zeros(0, dtype=np.int32))


__all__ = ["gmsh_model", "occ_surface_arrays", "set_uniform_size"]
