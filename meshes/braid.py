"""The parametric dual-layer braid of the Contour device (paper eqs. 1-5) as a dolfinx mesh.

The braid is built in four layers, one module each:

* :mod:`~contour_fenicsx.meshes.braid_laws`: the curves of eqs. 1-5, the pole
  tapers and the over/under offset (the geometry conventions are stated there:
  mm, axis +y, ``f = 0 .. 1`` from hub to hub through the distal pole);
* :mod:`~contour_fenicsx.meshes.braid_params`: :class:`BraidParameters`;
* :mod:`~contour_fenicsx.meshes.braid_wires`: the wire points, the node
  placement and the numpy :class:`BraidGeometry` (:func:`braid_geometry`);
* this module: the distributed dolfinx mesh (:func:`build_braid_mesh`,
  :class:`BraidMesh`).

The crossings and the clearance are in
:mod:`~contour_fenicsx.meshes.braid_diagnostics`, the crimped shape in
:mod:`~contour_fenicsx.meshes.braid_crimp`. The names most callers need
(:class:`BraidParameters`, :class:`BraidGeometry`, :func:`braid_geometry`,
:class:`RigidTransform`, :func:`smoothstep`) are importable from here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics
from contour_fenicsx.meshes.braid_laws import smoothstep
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import BraidGeometry, braid_geometry
from contour_fenicsx.meshes.transform import RigidTransform
from contour_fenicsx.tags import HUB

__all__ = ["BraidGeometry", "BraidMesh", "BraidParameters", "RigidTransform", "braid_geometry",
           "build_braid_mesh", "smoothstep"]


@dataclass
class BraidMesh:
    """The braid as a distributed dolfinx 1D mesh embedded in 3D (gdim 3).

    Attributes:
        mesh: The mesh (interval cells; P1 or P2 coordinate element). Every
            cell's first vertex is at the smaller wire parameter f, so the
            cell tangent ``x1 - x0`` points along increasing f on every cell
            of a wire (except across the distal-pole cusp, where the wire
            turns back on itself).
        wire_tags: Cell tags, value = wire index (``layer * N + k``).
        layer_tags: Cell tags, value = layer (0 outer).
        vertex_tags: Vertex tags :data:`HUB`, :data:`PROXIMAL_POLE`,
            :data:`DISTAL_POLE` (untagged vertices are outside the zones).
        normals: P1 vector Function: the reference normal at each vertex
            (outward layer-surface normal made orthogonal to the wire tangent).
        tangents: P1 vector Function: the unit wire tangent at each vertex.
        params: The parameters.
        coordinate_degree: 1 or 2.
        diagnostics: The diagnostics summary (same on every rank).
        geometry: The numpy :class:`BraidGeometry` on rank 0, ``None`` elsewhere.
        centre, axis: Device centre and unit axis (distal -> proximal).
        proximal_pole, distal_pole: Pole points of each layer, ``(layers, 3)``.
    """

    mesh: Any
    wire_tags: Any
    layer_tags: Any
    vertex_tags: Any
    normals: Any
    tangents: Any
    params: BraidParameters
    coordinate_degree: int
    diagnostics: dict[str, Any]
    geometry: BraidGeometry | None
    centre: np.ndarray
    axis: np.ndarray
    proximal_pole: np.ndarray
    distal_pole: np.ndarray

    @property
    def comm(self) -> MPI.Comm:
        """The mesh communicator."""
        return self.mesh.comm

    def _owned_cell_lengths(self) -> tuple[np.ndarray, np.ndarray]:
        """Arc length of each owned cell (exact for the P1/P2 geometry) and its wire."""
        n_own = self.mesh.topology.index_map(1).size_local
        xg = self.mesh.geometry.x
        dm = self.mesh.geometry.dofmaps[0][:n_own]
        x0, x1 = xg[dm[:, 0]], xg[dm[:, 1]]
        if self.coordinate_degree == 1:
            L = np.linalg.norm(x1 - x0, axis=1)
        else:  # Gauss-Legendre on the quadratic map (dof order v0, v1, midpoint)
            xm = xg[dm[:, 2]]
            q, w = np.polynomial.legendre.leggauss(6)
            q, w = 0.5 * (q + 1.0), 0.5 * w
            L = np.zeros(n_own)
            for qi, wi in zip(q, w):
                dx = (4 * qi - 3) * x0 + (4 * qi - 1) * x1 + (4 - 8 * qi) * xm
                L += wi * np.linalg.norm(dx, axis=1)
        wires = self.wire_tags.values[np.argsort(self.wire_tags.indices)][:n_own]
        return L, wires

    def summary(self) -> dict[str, Any]:
        """The JSON summary (collective).

        Counts and lengths come from the distributed mesh, clearance and
        crossings from the diagnostics.
        """
        comm = self.comm
        L, wires = self._owned_cell_lengths()
        per_wire = comm.allreduce(np.bincount(wires, weights=L, minlength=self.params.n_wires), op=MPI.SUM)
        n_cells = self.mesh.topology.index_map(1).size_global
        lmin = comm.allreduce(float(L.min()) if L.size else math.inf, op=MPI.MIN)
        lmax = comm.allreduce(float(L.max()) if L.size else 0.0, op=MPI.MAX)
        total = float(per_wire.sum())
        diag = self.diagnostics
        return {
            "n_wires": self.params.n_wires,
            "n_cells": int(n_cells),
            "n_vertices": int(self.mesh.topology.index_map(0).size_global),
            "n_geometry_nodes": int(self.mesh.geometry.index_map().size_global),
            "coordinate_degree": self.coordinate_degree,
            "total_wire_length_mm": total,
            "wire_length_mm": total / self.params.n_wires,
            "wire_length_range_mm": [float(per_wire.min()), float(per_wire.max())],
            "element_length_mm": {"min": lmin, "mean": total / n_cells, "max": lmax},
            "min_clearance_mm": diag["min_clearance_mm"],
            "n_interpenetrating_crossings": diag["n_interpenetrating_crossings"],
            "crossings_per_layer": diag["crossings_per_layer"],
            "crossings_theory_per_layer": diag["crossings_theory_per_layer"],
            "diagnostics": diag,
            "axis": self.axis.tolist(),
            "centre_mm": self.centre.tolist(),
            "proximal_pole_mm": self.proximal_pole.tolist(),
            "distal_pole_mm": self.distal_pole.tolist(),
            "parameters": self.params.as_dict(),
            "n_processes": comm.size,
        }

    def transform(self, transform: RigidTransform) -> None:
        """Move the whole braid rigidly (collective, in place).

        Moves the mesh coordinates, normals, tangents, centre, axis, poles and
        the rank-0 geometry.
        """
        T = transform
        x = self.mesh.geometry.x
        x[:] = T.apply(x)
        for fn in (self.normals, self.tangents):
            v = fn.x.array.reshape(-1, 3)
            v[:] = T.apply_vectors(v)
        self.centre, self.axis = T.apply(self.centre), T.apply_vectors(self.axis)
        self.proximal_pole, self.distal_pole = T.apply(self.proximal_pole), T.apply(self.distal_pole)
        if self.geometry is not None:
            self.geometry = self.geometry.transformed(T)


def _merge_hub_vertices(geom: BraidGeometry):
    """Vertex arrays with all :data:`HUB` vertices replaced by one (see ``merge_hub``).

    Returns ``(x, cells, tag, normal, tangent)``; the merged vertex takes the
    place of the first hub vertex, the other hub vertices are removed and
    the remaining vertices keep their order.
    """
    hub = np.flatnonzero(geom.vertex_tag == HUB)
    keep = np.ones(geom.n_vertices, dtype=bool)
    keep[hub[1:]] = False
    new_index = np.cumsum(keep) - 1
    new_index[hub] = new_index[hub[0]]
    x = geom.x[keep].copy()
    x[new_index[hub[0]]] = geom.proximal_pole.mean(axis=0)
    normal = geom.normal[keep].copy()
    normal[new_index[hub[0]]] = geom.axis
    return x, new_index[geom.cells], geom.vertex_tag[keep].copy(), normal, geom.tangent[keep].copy()


def build_braid_mesh(params: BraidParameters | None = None, *, comm: MPI.Comm, coordinate_degree: int = 1,
                     with_diagnostics: bool = True, merge_hub: bool = False) -> BraidMesh:
    """Build the braid mesh collectively on ``comm``.

    The geometry and the diagnostics are computed on rank 0 (numpy); the mesh
    is created from data on rank 0 and distributed by dolfinx's partitioner.

    Args:
        params: Braid parameters (default: the 7 mm, 2 x 72 device).
        comm: MPI communicator.
        coordinate_degree: 1 (straight cells) or 2 (curved cells whose
            midpoint lies on the wire curve at the arc-length midpoint).
        with_diagnostics: Compute crossings and clearance (rank 0).
        merge_hub: Join both ends of every wire of every layer in one shared
            mesh vertex (tag :data:`HUB`) at the mean of the layers' proximal
            pole points: the beams then form a rigid star joint (the marker
            band), and holding or releasing the hub is one condition on one
            vertex. The layers' hub points differ by the layer spacing
            (about 0.1 mm by default), so the first cell of each wire moves by half of it
            (stress-free: the mesh is the reference). The hub vertex's normal
            is the device axis (orthogonal to every wire leaving the pole).
            ``geometry`` keeps the unmerged vertices.
    """
    import basix.ufl  # lazy: only the mesh needs basix; the numpy braid re-exported here does not
    import dolfinx.fem  # lazy: only the mesh needs dolfinx; the numpy braid re-exported here does not
    import dolfinx.mesh  # lazy: only the mesh needs dolfinx; the numpy braid re-exported here does not

    if coordinate_degree not in (1, 2):
        raise InputError(f"coordinate_degree must be 1 or 2, got {coordinate_degree!r}")
    params = params or BraidParameters()
    geom = None
    payload = None
    if comm.rank == 0:
        geom = braid_geometry(params)
        diag = braid_diagnostics(geom, with_midpoints=coordinate_degree == 2).summary() if with_diagnostics else {}
        vx, vcells, vtag, vnormal, vtangent = geom.x, geom.cells, geom.vertex_tag, geom.normal, geom.tangent
        if merge_hub:
            vx, vcells, vtag, vnormal, vtangent = _merge_hub_vertices(geom)
        nv = len(vx)
        if coordinate_degree == 1:
            x, cells = vx, vcells
        else:
            x = np.concatenate([vx, geom.midpoint_x])
            cells = np.concatenate([vcells, nv + np.arange(geom.n_cells)[:, None]], axis=1)
        payload = dict(tag=vtag, normal=vnormal, tangent=vtangent, cwire=geom.cell_wire, cells=vcells, diag=diag,
                       nv=nv, centre=geom.centre, axis=geom.axis, prox=geom.proximal_pole, dist=geom.distal_pole)
    else:
        x = np.zeros((0, 3))
        cells = np.zeros((0, coordinate_degree + 1), dtype=np.int64)
    payload = comm.bcast(payload, root=0)
    element = basix.ufl.element("Lagrange", "interval", coordinate_degree, shape=(3,))
    links = 2 * params.n_wires if merge_hub else 2  # cells sharing one vertex (facet of a 1D mesh)
    msh = dolfinx.mesh.create_mesh(comm, np.asarray(cells, dtype=np.int64),
                                   element,  # type: ignore[arg-type]  # basix.ufl.element is typed as its base class
                                   np.asarray(x, dtype=float), max_facet_to_cell_links=links)

    im1 = msh.topology.index_map(1)
    n_cells_local = im1.size_local + im1.num_ghosts
    orig_cell = np.asarray(msh.topology.original_cell_index, dtype=np.int64)[:n_cells_local]
    c2v = msh.topology.connectivity(1, 0).array.reshape(-1, 2)[:n_cells_local]
    node_orig = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    gdm = msh.geometry.dofmaps[0][:n_cells_local]
    v_orig0, v_orig1 = node_orig[gdm[:, 0]], node_orig[gdm[:, 1]]
    # cells keep their input vertex order: first vertex at the smaller f, same wire
    expected = payload["cells"][orig_cell]
    if not (np.array_equal(expected[:, 0], v_orig0) and np.array_equal(expected[:, 1], v_orig1)):
        raise RuntimeError("braid mesh: dolfinx changed the vertex order of the cells")
    im0 = msh.topology.index_map(0)
    n_vert_local = im0.size_local + im0.num_ghosts
    vert_orig = np.full(n_vert_local, -1, dtype=np.int64)
    vert_orig[c2v[:, 0]], vert_orig[c2v[:, 1]] = v_orig0, v_orig1

    cell_idx = np.arange(n_cells_local, dtype=np.int32)
    cwire = payload["cwire"][orig_cell].astype(np.int32)
    wire_tags = dolfinx.mesh.meshtags(msh, 1, cell_idx, cwire)
    wire_tags.name = "wire"
    layer_tags = dolfinx.mesh.meshtags(msh, 1, cell_idx, (cwire // params.wires_per_layer).astype(np.int32))
    layer_tags.name = "layer"
    vtag = payload["tag"][vert_orig]
    tagged = np.flatnonzero(vtag > 0).astype(np.int32)
    vertex_tags = dolfinx.mesh.meshtags(msh, 0, tagged, vtag[tagged].astype(np.int32))
    vertex_tags.name = "poles"

    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    dofs = V.dofmap.list[:n_cells_local]
    fields = []
    for key, name in (("normal", "normal"), ("tangent", "tangent")):
        fn = dolfinx.fem.Function(V, name=name)
        arr = fn.x.array.reshape(-1, 3)
        for k in range(2):
            arr[dofs[:, k]] = payload[key][vert_orig[c2v[:, k]]]
        fields.append(fn)
    return BraidMesh(
        mesh=msh, wire_tags=wire_tags, layer_tags=layer_tags, vertex_tags=vertex_tags, normals=fields[0],
        tangents=fields[1], params=params, coordinate_degree=coordinate_degree, diagnostics=payload["diag"],
        geometry=geom, centre=np.asarray(payload["centre"], float), axis=np.asarray(payload["axis"], float),
        proximal_pole=np.asarray(payload["prox"], float), distal_pole=np.asarray(payload["dist"], float))
