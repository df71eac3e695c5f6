"""Contact bodies: what the engine needs from a beam or wall model.

A body wraps the model's unknown :class:`dolfinx.fem.Function` and says where
the three translation components of every mesh node live in its array. The
engine reads current node positions as ``x_ref + u[translation dofs]`` and
adds its forces to those dofs.

* :class:`WireBody`: a 1D mesh in 3D of straight P1 segments (the beam's
  blocked 6-component (u, dtheta) unknown, or any P1 vector field whose first
  three components are the displacement), with a radius, a wire index per
  cell and vertex sets excluded from some pair types (hub, distal pole).
* :class:`SurfaceBody`: a triangle mesh in 3D (the wall's mid-surface P1
  displacement), with a thickness; triangles stay flat.

The translation dofs are derived from the function space (P1 Lagrange on P1
geometry: a cell's dofs and geometry nodes correspond one to one) unless the
model passes its own ``translation_dofs`` (indexed by geometry node).
"""

from __future__ import annotations

from collections.abc import Mapping

import dolfinx
import numpy as np

from contour_fenicsx.errors import InputError


class ContactBody:
    """Common part of wire and surface bodies (local data of this rank).

    Args:
        u: The model's unknown.
        translation_dofs: Optional (n_geometry_nodes, 3) local unrolled dof
            indices of the translation components, row = geometry node.
        vertex_translation_dofs: The same with one row per local topology
            vertex (the models' ``translation_dofs()``); needed for mixed
            unknowns such as the wall's.
        translation_components: Components of a node's block holding the
            displacement (default the first three).
        name: Label in outputs.

    Attributes:
        x_ref: (n_nodes, 3) reference positions of the local geometry nodes.
        node_dofs: (n_nodes, 3) local indices into ``u.x.array``.
        node_gid: Partition-independent node ids (input order).
        n_owned_nodes: Nodes ``[0, n_owned_nodes)`` are owned by this rank.
        cell_nodes: (n_owned_cells, k) local geometry nodes of owned cells.
        cell_gid: Partition-independent ids of the owned cells (input order).
    """

    tdim: int = -1

    def __init__(self, u: dolfinx.fem.Function, *, translation_dofs: np.ndarray | None = None,
                 vertex_translation_dofs: np.ndarray | None = None,
                 translation_components: tuple[int, int, int] = (0, 1, 2), name: str = "body") -> None:
        self.u = u
        self.name = str(name)
        V = u.function_space
        mesh = V.mesh
        self.mesh = mesh
        self.comm = mesh.comm
        if mesh.topology.dim != self.tdim or mesh.geometry.dim != 3:
            raise InputError(
                f"{type(self).__name__} {self.name!r} needs a mesh of topological dimension {self.tdim} in 3D; "
                f"got tdim={mesh.topology.dim}, gdim={mesh.geometry.dim}"
            )
        if mesh.geometry.cmaps[0].degree != 1:
            raise InputError(f"{type(self).__name__} {self.name!r}: contact needs straight (P1) cells, "
                             f"the mesh has degree {mesh.geometry.cmaps[0].degree}")
        gdm = mesh.geometry.dofmaps[0]
        n_nodes = mesh.geometry.x.shape[0]
        self.x_ref = np.array(mesh.geometry.x[:, :3], dtype=float)
        if vertex_translation_dofs is not None:
            # the models' numbering: one row per local topology vertex (owned first)
            vt = np.asarray(vertex_translation_dofs)
            nv = mesh.topology.index_map(0).size_local + mesh.topology.index_map(0).num_ghosts
            if vt.shape != (nv, 3):
                raise InputError(f"vertex_translation_dofs of {self.name!r} must have shape ({nv}, 3), got {vt.shape}")
            mesh.topology.create_connectivity(0, mesh.topology.dim)
            geo = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
            nd = np.full((n_nodes, 3), -1, dtype=np.int64)
            nd[geo] = vt
            if np.any(nd < 0):
                raise InputError(f"vertex_translation_dofs of {self.name!r}: some geometry nodes have no vertex")
            self.node_dofs = nd.astype(np.int32)
        elif translation_dofs is None:
            self.node_dofs = self._dofs_from_space(V, gdm, n_nodes, translation_components)
        else:
            td = np.asarray(translation_dofs)
            if td.shape != (n_nodes, 3):
                raise InputError(f"translation_dofs of {self.name!r} must have shape ({n_nodes}, 3) "
                                 f"(one row per geometry node), got {td.shape}")
            self.node_dofs = td.astype(np.int32)
        self.n_owned_nodes = int(mesh.geometry.index_map().size_local)
        self.node_gid = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
        n_cells = mesh.topology.index_map(self.tdim).size_local
        self.cell_nodes = np.asarray(gdm[:n_cells], dtype=np.int64)
        self.cell_gid = np.asarray(mesh.topology.original_cell_index[:n_cells], dtype=np.int64)

    @staticmethod
    def _dofs_from_space(V, gdm, n_nodes, comps) -> np.ndarray:
        bs = V.dofmap.index_map_bs
        dl = V.dofmap.list
        if dl.shape[1] != gdm.shape[1]:
            raise InputError(
                "contact bodies need a P1 Lagrange unknown on P1 geometry (one dof block per vertex); "
                f"the space has {dl.shape[1]} dof blocks per cell for {gdm.shape[1]} geometry nodes"
            )
        if max(comps) >= bs:
            raise InputError(f"translation components {comps} do not fit a block of size {bs}")
        block = np.full(n_nodes, -1, dtype=np.int64)
        block[gdm.ravel()] = dl.ravel()
        if np.any(block < 0):
            raise InputError("some geometry nodes carry no dof; contact needs a P1 unknown on the whole mesh")
        return (bs * block[:, None] + np.asarray(comps)[None, :]).astype(np.int32)

    def positions(self, which: slice | None = None) -> np.ndarray:
        """Current positions x_ref + u of the local nodes (owned ones first)."""
        sl = slice(None) if which is None else which
        return self.x_ref[sl] + self.u.x.array[self.node_dofs[sl]]

    def _vertex_nodes(self, vertices) -> np.ndarray:
        """Topology vertex indices (or a vertex MeshTags) -> local geometry nodes."""
        if isinstance(vertices, dolfinx.mesh.MeshTags):
            if vertices.dim != 0:
                raise InputError(f"exclusion tags of {self.name!r} must be vertex tags (dim 0), got dim {vertices.dim}")
            vertices = vertices.indices
        v = np.asarray(vertices, dtype=np.int32).reshape(-1)
        if len(v) == 0:
            return np.zeros(0, dtype=np.int64)
        nv = self.mesh.topology.index_map(0).size_local + self.mesh.topology.index_map(0).num_ghosts
        if v.min() < 0 or v.max() >= nv:
            raise InputError(f"excluded vertex indices of {self.name!r} out of range [0, {nv})")
        geo = dolfinx.mesh.entities_to_geometry(self.mesh, 0, v)
        return np.asarray(geo, dtype=np.int64).reshape(-1)


def _per_cell(name: str, value, n_cells: int, *, positive: bool) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n_cells, float(a))
    a = a.reshape(-1)[:n_cells]
    if len(a) != n_cells or not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
        raise InputError(f"{name} must be a positive number or one per owned cell ({n_cells}), got {value!r}")
    return a


class WireBody(ContactBody):
    """Wires on a 1D mesh in 3D (the beam model's mesh).

    Args:
        u: The beam unknown (blocked P1; translation in ``translation_components``).
        radius_mm: Wire radius, scalar or one value per owned cell.
        wire_ids: Wire index per owned cell (or the beam's cell MeshTags
            ``wire``). Default: connected components of the mesh (wrong if
            the wires share a hub vertex: then pass the tags).
        exclude_vertices: pair type -> topology vertex indices (or vertex
            MeshTags) whose segments take no part in that pair type, e.g.
            ``{"wire-wire": hub_and_pole_vertices}``; the key ``"all"``
            excludes them from every pair type. A segment is excluded if one
            of its vertices is.
        exclude_input_nodes: The same by input node index (the numbering of
            the points the mesh was built from, e.g. the braid generator's
            vertices with a pole tag).
        translation_dofs, vertex_translation_dofs, translation_components, name:
            see :class:`ContactBody`. :meth:`from_model` takes them from a beam model.
    """

    tdim = 1

    def __init__(self, u: dolfinx.fem.Function, *, radius_mm, wire_ids=None,
                 exclude_vertices: Mapping[str, object] | None = None,
                 exclude_input_nodes: Mapping[str, np.ndarray] | None = None,
                 translation_dofs: np.ndarray | None = None, vertex_translation_dofs: np.ndarray | None = None,
                 translation_components: tuple[int, int, int] = (0, 1, 2), name: str = "wires") -> None:
        super().__init__(u, translation_dofs=translation_dofs, vertex_translation_dofs=vertex_translation_dofs,
                         translation_components=translation_components, name=name)
        n = len(self.cell_gid)
        self.radius = _per_cell(f"radius_mm of {self.name!r}", radius_mm, n, positive=True)
        if wire_ids is None:
            self.wire_ids = None
        else:
            if isinstance(wire_ids, dolfinx.mesh.MeshTags):
                ids = np.full(n, -1, dtype=np.int64)
                sel = wire_ids.indices < n
                ids[wire_ids.indices[sel]] = wire_ids.values[sel]
            else:
                ids = np.asarray(wire_ids, dtype=np.int64).reshape(-1)[:n]
            if len(ids) != n or (n and ids.min() < 0):
                raise InputError(f"wire_ids of {self.name!r} must give a wire index >= 0 for every owned cell")
            self.wire_ids = ids
        self.excluded_nodes: dict[str, np.ndarray] = {}
        for key, verts in (exclude_vertices or {}).items():
            self.excluded_nodes[str(key)] = self._vertex_nodes(verts)
        for key, ids in (exclude_input_nodes or {}).items():
            loc = np.flatnonzero(np.isin(self.node_gid, np.asarray(ids, dtype=np.int64)))
            prev = self.excluded_nodes.get(str(key), np.zeros(0, dtype=np.int64))
            self.excluded_nodes[str(key)] = np.union1d(prev, loc).astype(np.int64)

    @classmethod
    def from_model(cls, beam, *, radius_mm, **kwargs) -> WireBody:
        """The wires of a :class:`~contour_fenicsx.beam.model.BeamModel` (its ``w`` and ``translation_dofs()``).

        Pass ``wire_ids`` (the braid's ``wire`` cell tags) and the exclusions
        as for the constructor.
        """
        return cls(beam.w, radius_mm=radius_mm, **_model_kwargs(beam, kwargs))


def _model_kwargs(model, kwargs: dict) -> dict:
    kwargs = dict(kwargs)
    kwargs.setdefault("vertex_translation_dofs", model.translation_dofs())
    return kwargs


class SurfaceBody(ContactBody):
    """A wall mid-surface on a triangle mesh in 3D (flat P1 triangles).

    Args:
        u: The wall's P1 vector displacement.
        thickness_mm: Wall thickness t; the wire touches the wall when its
            axis is ``r_wire + t/2`` from the mid-surface.
        translation_dofs, vertex_translation_dofs, translation_components, name:
            see :class:`ContactBody`. :meth:`from_model` takes them from a wall model.
    """

    tdim = 2

    def __init__(self, u: dolfinx.fem.Function, *, thickness_mm: float,
                 translation_dofs: np.ndarray | None = None, vertex_translation_dofs: np.ndarray | None = None,
                 translation_components: tuple[int, int, int] = (0, 1, 2), name: str = "wall") -> None:
        super().__init__(u, translation_dofs=translation_dofs, vertex_translation_dofs=vertex_translation_dofs,
                         translation_components=translation_components, name=name)
        if not (np.isfinite(thickness_mm) and thickness_mm >= 0):
            raise InputError(f"thickness_mm of {self.name!r} must be >= 0, got {thickness_mm!r}")
        if self.cell_nodes.shape[1] != 3:
            raise InputError(f"SurfaceBody {self.name!r} needs triangle cells")
        self.thickness_mm = float(thickness_mm)

    @classmethod
    def from_model(cls, wall, *, thickness_mm: float | None = None, **kwargs) -> SurfaceBody:
        """The wall of a :class:`~contour_fenicsx.wall.model.WallModel` (its ``U``, its thickness)."""
        t = wall.parameters.thickness_mm if thickness_mm is None else thickness_mm
        return cls(wall.U, thickness_mm=t, **_model_kwargs(wall, kwargs))
