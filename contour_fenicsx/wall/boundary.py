"""Boundary sets and orientation of a wall mesh: clamped and free edges, the outward sign.

Collective functions on a distributed triangle surface mesh (gdim 3), used by
:class:`~contour_fenicsx.wall.model.WallModel` to set its conditions, its
``ds`` marking and the direction of a positive pressure.
"""

from __future__ import annotations

import dolfinx
import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import boundary_loops, enclosed_volume, triangle_areas
from contour_fenicsx.tags import OUTLET_BASE
from contour_fenicsx.wall.options import CLAMPED_MARKER


def clamped_and_free_facets(
    mesh: dolfinx.mesh.Mesh, facet_tags: dolfinx.mesh.MeshTags | None, clamped_tags: tuple[int, ...] | None,
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """The clamped tags and the local clamped and free boundary edges (collective).

    Args:
        mesh: The wall mesh.
        facet_tags: Its boundary edge tags (outlet ``k`` is ``OUTLET_BASE + k``).
        clamped_tags: Tags of the clamped edges; ``None``: every tag
            ``>= OUTLET_BASE`` present on some rank.

    Returns:
        ``(tags, clamped, free)``: the clamped tags, the local indices of the
        clamped edges and of the other exterior edges.
    """
    comm = mesh.comm
    ext = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    tags = clamped_tags
    if tags is None:
        present: set[int] = set()
        if facet_tags is not None:
            present = {int(v) for v in np.unique(facet_tags.values) if v >= OUTLET_BASE}
        present = set().union(*comm.allgather(present))
        tags = tuple(sorted(present))
    else:
        have: set[int] = set()
        if facet_tags is not None:
            have = {int(v) for v in np.unique(facet_tags.values)}
        have = set().union(*comm.allgather(have))
        missing = [t for t in tags if t not in have]
        if missing:
            raise InputError(f"clamped_tags {missing} are not facet tags of the wall mesh (present: {sorted(have)})")
    tags = tuple(tags)
    if tags:
        assert facet_tags is not None  # the tags were found in facet_tags above
        clamped = np.unique(np.concatenate([facet_tags.find(t) for t in tags]))
    else:
        clamped = np.zeros(0, dtype=np.int32)
    return tags, clamped.astype(np.int32), np.setdiff1d(ext, clamped).astype(np.int32)


def outward_sign(mesh: dolfinx.mesh.Mesh) -> float | None:
    """+1 if the cell normals point away from the enclosed lumen, -1 if towards it, None if flat (collective).

    The criterion is the package's one orientation criterion
    (:func:`contour_fenicsx.geometry.orient_outward`): the sign of the volume
    of the surface closed by fans over its boundary loops, computed on rank 0
    from the gathered surface (input vertex numbering); below
    ``1e-3 A^(3/2)`` the surface is flat.
    """
    comm = mesh.comm
    nc = mesh.topology.index_map(2).size_local
    dofs = mesh.geometry.dofmaps[0][:nc]
    ids = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    cells = comm.gather(ids[dofs], root=0)
    nodes = comm.gather((ids, mesh.geometry.x), root=0)
    sign: float | None = None
    if comm.rank == 0:
        assert cells is not None and nodes is not None
        all_ids = np.concatenate([i for i, _ in nodes])
        all_x = np.concatenate([x for _, x in nodes])
        uid, first = np.unique(all_ids, return_index=True)
        points = all_x[first]
        tri = np.searchsorted(uid, np.concatenate(cells))
        area = float(triangle_areas(points, tri).sum())
        volume = enclosed_volume(points, tri, boundary_loops(tri))
        if abs(volume) >= 1e-3 * area**1.5:
            sign = 1.0 if volume > 0 else -1.0
    return comm.bcast(sign, root=0)


def boundary_marking(mesh: dolfinx.mesh.Mesh, facet_tags: dolfinx.mesh.MeshTags | None,
                     clamped_facets: np.ndarray) -> dolfinx.mesh.MeshTags:
    """One exterior-facet marking for every ``ds`` term.

    The input facet tags, with the clamped edges relabelled
    :data:`~contour_fenicsx.wall.options.CLAMPED_MARKER` (always present,
    possibly empty: every wall then shares compiled forms).
    """
    if facet_tags is not None:
        idx = np.asarray(facet_tags.indices, dtype=np.int32)
        val = np.asarray(facet_tags.values, dtype=np.int32).copy()
    else:
        idx, val = np.zeros(0, np.int32), np.zeros(0, np.int32)
    val[np.isin(idx, clamped_facets)] = CLAMPED_MARKER
    extra = np.setdiff1d(clamped_facets, idx)
    idx = np.concatenate([idx, extra])
    val = np.concatenate([val, np.full(len(extra), CLAMPED_MARKER, np.int32)])
    order = np.argsort(idx)
    return dolfinx.mesh.meshtags(mesh, 1, idx[order], val[order])
