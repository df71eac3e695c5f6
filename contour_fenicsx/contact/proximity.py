"""How near the bodies are and how far they moved: the geometry behind the Newton caps and the Verlet test.

Pure functions on the gathered node positions (every rank holds them all), used by
:class:`~contour_fenicsx.contact.engine.ContactContribution`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from contour_fenicsx.contact import _kernels as K

__all__ = ["clearance", "moved_beyond_skin"]


def moved_beyond_skin(d: np.ndarray, *, n_wire_nodes: int, skin_mm: float, wire_wire: bool,
                      wall_on: np.ndarray | None) -> bool:
    """The per-pair-type Verlet test: whether some pair may have come closer than the skin.

    Args:
        d: ``(n_nodes, 3)`` displacements since the last candidate build, wire nodes first, then wall nodes.
        n_wire_nodes: How many of them are wire nodes.
        skin_mm: The Verlet skin.
        wire_wire: Whether wire-wire pairs are searched.
        wall_on: Per wire node, whether its wire-wall contact is on; ``None``: there is no wall.

    Returns:
        True when twice the largest wire displacement, less the wires' median one, exceeds the skin
        (two wires' relative motion), or the largest such displacement of a wire node with wall contact on
        plus the wall's exceeds it. A common translation of everything brings no pair closer and does not
        count.
    """
    d = np.array(d, dtype=float)
    if n_wire_nodes:
        d -= np.median(d[:n_wire_nodes], axis=0)
    moved = np.sqrt(np.einsum("ij,ij->i", d, d))
    wires, walls = moved[:n_wire_nodes], moved[n_wire_nodes:]
    if wire_wire and 2.0 * float(wires.max(initial=0.0)) > skin_mm:
        return True
    if wall_on is not None:
        return float(wires[wall_on].max(initial=0.0)) + float(walls.max(initial=0.0)) > skin_mm
    return False


def clearance(x: np.ndarray, nodes: np.ndarray, *, seg_nodes: np.ndarray, seg_wire: np.ndarray,
              seg_radius: np.ndarray, n_nodes: int,
              walls: Sequence[tuple[Callable[[np.ndarray, float], np.ndarray], float]] = (),
              obstacles: Sequence[Any] = (), reach_mm: float) -> np.ndarray:
    """How far each wire node is from touching anything (mm), at most ``reach_mm``.

    The smallest of: the distance from the node to any segment of another wire less the two radii; the
    distance to each wall's mid-surface less its half thickness and the radius; each obstacle's signed
    distance (positive on its free side) less the radius. Same-wire segments are left out: a braid's wire
    does not fold onto itself outside its pole zones, where contact is off anyway.

    Args:
        x: ``(n_nodes, 3)`` all node positions.
        nodes: The wire nodes asked about.
        seg_nodes: Every wire segment's two nodes.
        seg_wire: Every wire segment's wire index.
        seg_radius: Every wire segment's radius.
        n_nodes: Number of contact nodes (wire and wall).
        walls: Per wall, ``(distance(points, pad) -> signed distances (inf beyond pad), thickness_mm)``.
        obstacles: Objects with ``signed_distance(points) -> (phi, normal)``.
        reach_mm: Nothing farther than this is looked for.

    Returns:
        ``(len(nodes),)`` clearances.
    """
    out = np.full(len(nodes), float(reach_mm))
    if not len(nodes):
        return out
    node_wire = np.full(n_nodes, -1, dtype=np.int64)
    node_wire[seg_nodes[:, 0]], node_wire[seg_nodes[:, 1]] = seg_wire, seg_wire
    node_r = np.zeros(n_nodes)
    node_r[seg_nodes[:, 0]], node_r[seg_nodes[:, 1]] = seg_radius, seg_radius
    pts, r = x[nodes], node_r[nodes]
    pad = float(reach_mm) + float(seg_radius.max(initial=0.0))
    slo, shi = K.segment_boxes(x, seg_nodes, np.zeros(len(seg_nodes)))
    pairs = K.grid_overlaps(pts - pad, pts + pad, slo, shi, max(2.0 * pad, 1e-9))
    if len(pairs):
        i, sgm = pairs[:, 0], pairs[:, 1]
        keep = seg_wire[sgm] != node_wire[nodes[i]]
        i, sgm = i[keep], sgm[keep]
        a, b = x[seg_nodes[sgm, 0]], x[seg_nodes[sgm, 1]]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", pts[i] - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300),
                    0.0, 1.0)
        np.minimum.at(out, i, np.linalg.norm(pts[i] - a - t[:, None] * ab, axis=1) - r[i] - seg_radius[sgm])
    for distance, thickness in walls:
        np.minimum(out, np.abs(distance(pts, pad + 0.5 * thickness)) - 0.5 * thickness - r, out=out)
    for o in obstacles:
        phi, _ = o.signed_distance(pts)
        np.minimum(out, phi - r, out=out)
    return out
