"""The contact topology gathered from the bodies: segments, wires, exclusions, wall triangles.

Every rank holds the whole topology, numbered by partition-independent ids
(contact nodes, segments, triangles), gathered once at setup; exclusions are
gathered again when they change. All functions here are collective.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np
from mpi4py import MPI
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from contour_fenicsx.contact.bodies import SurfaceBody, WireBody
from contour_fenicsx.errors import InputError


class Segments(NamedTuple):
    """The wire segments of all wire bodies, in global segment order.

    Attributes:
        nodes: (n, 2) contact nodes of each segment.
        radius: Wire radius of each segment.
        wire: Global wire id of each segment.
        excluded: Per pair type, the segments excluded from it (one of their
            nodes is, for that pair type or for ``"all"``).
        node_excluded: Per pair type, the excluded contact nodes.
        owned: The segments this rank owns (sorted).
    """

    nodes: np.ndarray
    radius: np.ndarray
    wire: np.ndarray
    excluded: dict[str, np.ndarray]
    node_excluded: dict[str, np.ndarray]
    owned: np.ndarray


def _cell_count(comm: MPI.Comm, body: WireBody | SurfaceBody) -> int:
    """The number of cells of a body over all ranks (its global cell ids are 0 .. n-1)."""
    return int(comm.allreduce(int(body.cell_gid.max()) + 1 if len(body.cell_gid) else 0, op=MPI.MAX))


def _wire_labels(loc: np.ndarray, n_nodes: int) -> np.ndarray:
    """Wire id of each segment ``loc`` (n, 2) of one body: its connected component, numbered by first appearance."""
    g = coo_matrix((np.ones(len(loc)), (loc[:, 0], loc[:, 1])), shape=(n_nodes, n_nodes))
    _, lab = connected_components(g, directed=False)
    wid = lab[loc[:, 0]]
    # relabel by first appearance along segment ids (partition independent)
    _, first = np.unique(wid, return_index=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[wid]


def gather_segments(comm: MPI.Comm, wires: Sequence[WireBody], node_off: Sequence[int], n_nodes: int,
                    pair_types: Iterable[str]) -> Segments:
    """All wire segments, wire ids and exclusions (``pair_types``: the pair types in use)."""
    seg_off = 0
    wire_off = 0
    nodes: list[np.ndarray] = []
    radius: list[np.ndarray] = []
    wire: list[np.ndarray] = []
    excl: dict[str, list[np.ndarray]] = {}
    node_excl: dict[str, list[np.ndarray]] = {}
    # sorted: the loop below gathers across ranks once per key, and a set's order of strings differs between
    # processes (hash randomization), which paired one rank's wire-wire exclusions with another's wire-wall ones
    all_keys = sorted({"all"} | set(pair_types))
    for i, b in enumerate(wires):
        ncell = _cell_count(comm, b)
        gnodes = b.node_gid[b.cell_nodes] + node_off[i]
        seg_gid = b.cell_gid + seg_off
        cell_all = np.concatenate(comm.allgather(seg_gid))
        nodes_all = np.concatenate(comm.allgather(gnodes))
        if len(cell_all) != ncell or len(np.unique(cell_all)) != ncell:
            raise InputError(f"wire body {b.name!r}: cell ids are not a numbering of the input cells")
        order = np.argsort(cell_all)
        nodes_all = nodes_all[order]
        radius_all = np.concatenate(comm.allgather(b.radius))[order]
        if b.wire_ids is None:
            wid = _wire_labels(nodes_all - node_off[i], node_off[i + 1] - node_off[i])
        else:
            wid = np.concatenate(comm.allgather(b.wire_ids))[order]
        nodes.append(nodes_all)
        radius.append(radius_all)
        wire.append(wid + wire_off)
        for key in all_keys:
            loc_nodes = b.excluded_nodes.get(key, np.zeros(0, dtype=np.int64))
            gx = np.concatenate(comm.allgather(b.node_gid[loc_nodes] + node_off[i]))
            mask = np.zeros(n_nodes, dtype=bool)
            mask[gx] = True
            excl.setdefault(key, []).append(mask[nodes_all].any(axis=1))
            node_excl.setdefault(key, []).append(mask)
        for key in b.excluded_nodes:
            if key not in all_keys:
                raise InputError(f"wire body {b.name!r}: exclusion key {key!r} is not a pair type in use "
                                 f"({', '.join(sorted(all_keys))})")
        seg_off += ncell
        wire_off += int(wid.max()) + 1 if len(wid) else 0
    ex_all = np.concatenate(excl["all"])
    seg_excl = {k: (np.concatenate(v) | ex_all) for k, v in excl.items() if k != "all"}
    node_excluded = {}
    for k, v in node_excl.items():
        if k != "all":
            m = np.zeros(n_nodes, dtype=bool)
            for mm in v + node_excl["all"]:
                m |= mm
            node_excluded[k] = m
    own = []
    seg_off = 0
    for b in wires:
        own.append(b.cell_gid + seg_off)
        seg_off += _cell_count(comm, b)
    return Segments(np.concatenate(nodes).astype(np.int64), np.concatenate(radius),
                    np.concatenate(wire).astype(np.int64), seg_excl, node_excluded,
                    np.sort(np.concatenate(own)).astype(np.int64))


def excluded_nodes(comm: MPI.Comm, wires: Sequence[WireBody], node_off: Sequence[int], n_nodes: int,
                   pair_type: str) -> np.ndarray:
    """(n_nodes,) bool: the contact nodes excluded from ``pair_type`` (for it or for ``"all"``)."""
    mask = np.zeros(n_nodes, dtype=bool)
    for i, b in enumerate(wires):
        for key in (pair_type, "all"):
            loc = b.excluded_nodes.get(key, np.zeros(0, dtype=np.int64))
            gx = np.concatenate(comm.allgather(b.node_gid[loc] + node_off[i]))
            mask[gx] = True
    return mask


def wire_wire_weights(excluded: np.ndarray, seg_nodes: np.ndarray, seg_len0: np.ndarray, piece_nodes: np.ndarray,
                      ramp_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Node weights of wire-wire contact and the excluded pieces, from the excluded nodes.

    Args:
        excluded: (n_nodes,) bool, the nodes excluded from wire-wire contact.
        seg_nodes: (n, 2) segment nodes.
        seg_len0: Reference segment lengths.
        piece_nodes: (m, 3) nodes of the centreline pieces.
        ramp_mm: Length along the wires over which the weight rises from 0
            to 1 (smoothstep of the distance from the excluded nodes); 0:
            on/off.

    Returns:
        (node weights, excluded pieces): with a ramp a piece is excluded
        when all its nodes are, without one when any is.
    """
    w = np.where(excluded, 0.0, 1.0)
    if ramp_mm > 0 and excluded.any() and not excluded.all():
        a, b = seg_nodes[:, 0], seg_nodes[:, 1]
        n = len(excluded)
        g = coo_matrix((np.concatenate([seg_len0, seg_len0]), (np.concatenate([a, b]), np.concatenate([b, a]))),
                       shape=(n, n))
        d = dijkstra(g.tocsr(), directed=False, indices=np.flatnonzero(excluded), min_only=True, limit=ramp_mm)
        s = np.clip(np.where(np.isfinite(d), d, ramp_mm) / ramp_mm, 0.0, 1.0)
        w = s * s * (3.0 - 2.0 * s)
        return w, excluded[piece_nodes].all(axis=1)
    return w, excluded[piece_nodes].any(axis=1)


def gather_triangles(comm: MPI.Comm, walls: Sequence[SurfaceBody], node_off: Sequence[int],
                     first_body: int) -> list[np.ndarray]:
    """(n, 3) contact nodes of every wall's triangles, in global cell order (walls are bodies ``first_body ..``)."""
    out = []
    for j, b in enumerate(walls):
        gnodes = b.node_gid[b.cell_nodes] + node_off[first_body + j]
        cid = np.concatenate(comm.allgather(b.cell_gid))
        tn = np.concatenate(comm.allgather(gnodes))
        order = np.argsort(cid)
        if len(np.unique(cid)) != len(cid) or (len(cid) and cid[order[-1]] != len(cid) - 1):
            raise InputError(f"wall {b.name!r}: cell ids are not a numbering of the input cells")
        out.append(np.ascontiguousarray(tn[order]).astype(np.int64))
    return out
