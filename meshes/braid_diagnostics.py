"""Diagnostics of a discretized braid (pure numpy + scipy's KD-tree).

Everything here works on the polylines of the discretized wires (the mesh's
straight chords; for curved P2 cells the polyline through vertices and
midpoints), not on the continuous curves: the clearance that counts is the
one the contact search will see.

* **Crossings** (within a layer): two polylines of distinct wires cross where
  their radial projections onto the unit sphere about the device centre
  intersect. Each projected segment pair is tested with the half-open rule
  (intersection parameter in ``[0, 1)`` on both segments, up to a 1e-9
  tolerance) so that a crossing through a shared vertex is counted once.
  A crossing is inside a pole zone when its polar angle is below the pole
  half angle or above ``pi`` minus it.
* **Clearance**: smallest surface-to-surface distance (centreline distance
  minus the wire diameter) between segments of distinct wires, both outside
  the pole zones; negative means interpenetration.
* A crossing **interpenetrates** when the smallest centreline distance
  between the two crossing segments and their neighbours on each wire is
  below the wire diameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from contour_fenicsx.meshes.braid_wires import BraidGeometry, theoretical_crossings

#: Tolerance of the half-open intersection rule (fraction of a segment).
_HALF_OPEN_TOL = 1e-9
#: Projected intersections this close to the axis (rad) are the poles, where all wires meet.
_POLE_MEETING_RAD = 1e-6


def segment_distance(p0: npt.ArrayLike, p1: npt.ArrayLike, q0: npt.ArrayLike,
                     q1: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest distance between segments ``p0-p1`` and ``q0-q1`` (vectorized).

    Arrays of shape ``(n, 3)``. Returns ``(distance, s, t)``: the closest
    points are ``p0 + s (p1 - p0)`` and ``q0 + t (q1 - q0)`` with s, t in [0, 1].
    Segments must have non-zero length.
    """
    d1 = np.asarray(p1, float) - p0
    d2 = np.asarray(q1, float) - q0
    r = np.asarray(p0, float) - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    parallel = denom <= 1e-14 * a * e
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e
    low, high = t < 0.0, t > 1.0
    s = np.where(low, np.clip(-c / a, 0.0, 1.0), np.where(high, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = (np.asarray(p0, float) + s[:, None] * d1) - (np.asarray(q0, float) + t[:, None] * d2)
    return np.linalg.norm(gap, axis=1), s, t


def _pairs_within(midpoints: np.ndarray, radius: float) -> np.ndarray:
    """Index pairs ``(i, j)``, i < j, of midpoints closer than ``radius``."""
    from scipy.spatial import cKDTree  # lazy: scipy.spatial is slow to import; only this search needs it

    if midpoints.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    return cKDTree(midpoints).query_pairs(radius, output_type="ndarray").astype(np.int64)


def projected_crossings(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray,
                        b1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which segment pairs cross in radial projection (unit vectors ``(n, 3)``).

    Returns ``(crosses, lam)``: a boolean mask and the position of the
    crossing along the first segment (fraction of ``a0 -> a1``).
    """
    nb = np.cross(b0, b1)
    na = np.cross(a0, a1)
    oa0, oa1 = np.einsum("ij,ij->i", nb, a0), np.einsum("ij,ij->i", nb, a1)
    ob0, ob1 = np.einsum("ij,ij->i", na, b0), np.einsum("ij,ij->i", na, b1)
    den_a, den_b = oa0 - oa1, ob0 - ob1
    ok = (den_a != 0.0) & (den_b != 0.0)
    lam = np.where(ok, oa0 / np.where(ok, den_a, 1.0), -1.0)
    mu = np.where(ok, ob0 / np.where(ok, den_b, 1.0), -1.0)
    tol = _HALF_OPEN_TOL
    same_side = np.einsum("ij,ij->i", a0, b0) > 0.0
    crosses = ok & same_side & (lam >= -tol) & (lam < 1.0 - tol) & (mu >= -tol) & (mu < 1.0 - tol)
    return crosses, lam


@dataclass
class BraidDiagnostics:
    """What the diagnostics found (all lengths mm)."""

    n_wires: int
    n_segments: int
    total_wire_length_mm: float
    wire_length_mm: float
    curve_length_mm: float
    element_length_mm: dict[str, float]
    crossings_per_layer: list[dict[str, int]]
    crossings_theory_per_layer: dict[str, int]
    n_interpenetrating_crossings: int
    min_crossing_distance_mm: float
    min_clearance_mm: float
    min_clearance_within_layers_mm: float
    min_clearance_between_layers_mm: float
    n_interpenetrating_segment_pairs: int
    min_clearance_polar_angle_deg: float
    zone_half_angles_deg: dict[str, float]
    crossing_wires: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2), np.int32))
    crossing_polar_angle: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    crossing_distance: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def summary(self) -> dict[str, Any]:
        """JSON-ready dict (arrays left out; +inf written as None)."""
        d = {k: v for k, v in self.__dict__.items() if not isinstance(v, np.ndarray)}
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        return d


def polylines(geometry: BraidGeometry, *,
              with_midpoints: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments of the discretized wires: ``(start, end, wire, position-in-wire)``.

    With ``with_midpoints`` every cell becomes two segments through its P2
    midpoint.
    """
    x0, x1 = geometry.x[geometry.cells[:, 0]], geometry.x[geometry.cells[:, 1]]
    wire = geometry.cell_wire
    if with_midpoints:
        m = geometry.midpoint_x
        start = np.stack([x0, m], axis=1).reshape(-1, 3)
        end = np.stack([m, x1], axis=1).reshape(-1, 3)
        wire = np.repeat(wire, 2)
    else:
        start, end = x0, x1
    # cells are stored wire by wire, so position-in-wire is the running index
    pos = np.arange(wire.size) - np.searchsorted(wire, wire, side="left")
    return start, end, wire.astype(np.int64), pos


def braid_diagnostics(geometry: BraidGeometry, *, with_midpoints: bool = False) -> BraidDiagnostics:
    """Crossings, clearance and lengths of a :class:`~contour_fenicsx.meshes.braid_wires.BraidGeometry`."""
    p = geometry.params
    d = p.wire_diameter_mm
    N = p.wires_per_layer
    a_p, a_d = p.zones["proximal_half_angle"], p.zones["distal_half_angle"]
    start, end, wire, pos = polylines(geometry, with_midpoints=with_midpoints)
    layer = wire // N
    seg_len = np.linalg.norm(end - start, axis=1)
    theta0 = geometry.polar_angle_of_points(start)
    theta1 = geometry.polar_angle_of_points(end)
    in_zone = (np.minimum(theta0, theta1) < a_p) | (np.maximum(theta0, theta1) > math.pi - a_d)
    seg_of = np.full((p.n_wires, int(pos.max()) + 2), -1, dtype=np.int64)
    seg_of[wire, pos] = np.arange(wire.size)

    # -- crossings within each layer (radial projection) -------------------
    ua = start - geometry.centre
    ua /= np.linalg.norm(ua, axis=1, keepdims=True)
    ub = end - geometry.centre
    ub /= np.linalg.norm(ub, axis=1, keepdims=True)
    max_chord = float(np.max(np.linalg.norm(ub - ua, axis=1)))
    wires_l: list[np.ndarray] = []
    theta_l: list[np.ndarray] = []
    dist_l: list[np.ndarray] = []
    per_layer: list[dict[str, int]] = []
    for l in range(p.layers):
        idx = np.flatnonzero(layer == l)
        pairs = idx[_pairs_within(0.5 * (ua[idx] + ub[idx]), max_chord * (1 + 1e-9))]
        pairs = pairs[wire[pairs[:, 0]] != wire[pairs[:, 1]]]
        i, j = pairs[:, 0], pairs[:, 1]
        hit, lam = projected_crossings(ua[i], ub[i], ua[j], ub[j])
        i, j, lam = i[hit], j[hit], lam[hit]
        pt = ua[i] + lam[:, None] * (ub[i] - ua[i])
        th = geometry.polar_angle_of_points(geometry.centre + pt)
        # all wires of a layer meet at the two pole points: not crossings
        meeting = (th < _POLE_MEETING_RAD) | (th > math.pi - _POLE_MEETING_RAD)
        i, j, th = i[~meeting], j[~meeting], th[~meeting]
        inside = (th < a_p) | (th > math.pi - a_d)
        dist = _local_min_distance(i, j, start, end, wire, pos, seg_of)
        per_layer.append({"outside_pole_zones": int(np.sum(~inside)), "inside_pole_zones": int(np.sum(inside)),
                          "total": int(i.size)})
        wires_l.append(np.stack([wire[i], wire[j]], axis=1))
        theta_l.append(th)
        dist_l.append(dist)
    cross_wires = np.concatenate(wires_l) if wires_l else np.zeros((0, 2), np.int64)
    cross_theta = np.concatenate(theta_l)
    cross_dist = np.concatenate(dist_l)
    outside = (cross_theta >= a_p) & (cross_theta <= math.pi - a_d)

    # -- clearance outside the pole zones (3D) ----------------------------
    out_idx = np.flatnonzero(~in_zone)
    a = p.over_under_amplitude
    cutoff = max(p.layer_spacing_mm, 2.0 * a) + 2.0 * d
    lmax = float(seg_len[out_idx].max()) if out_idx.size else 0.0
    pairs = out_idx[_pairs_within(0.5 * (start[out_idx] + end[out_idx]), cutoff + lmax)]
    i, j = pairs[:, 0], pairs[:, 1]
    mid = 0.5 * (start + end)
    keep = (wire[i] != wire[j]) & (
        np.linalg.norm(mid[i] - mid[j], axis=1) <= cutoff + 0.5 * (seg_len[i] + seg_len[j]))
    i, j = i[keep], j[keep]
    dist, s_i, _ = segment_distance(start[i], end[i], start[j], end[j])
    same = layer[i] == layer[j]
    if dist.size:
        k = int(np.argmin(dist))
        where = start[i[k]] + s_i[k] * (end[i[k]] - start[i[k]])
        where_deg = float(np.degrees(geometry.polar_angle_of_points(where)))
    else:
        where_deg = math.nan

    def min_or_inf(v):
        return float(v.min()) - d if v.size else math.inf

    lengths = np.bincount(wire, weights=seg_len, minlength=p.n_wires)
    return BraidDiagnostics(
        n_wires=p.n_wires,
        n_segments=int(wire.size),
        total_wire_length_mm=float(lengths.sum()),
        wire_length_mm=float(lengths.mean()),
        curve_length_mm=float(np.mean(geometry.curve_length)),
        element_length_mm=_element_lengths(geometry),
        crossings_per_layer=per_layer,
        crossings_theory_per_layer=theoretical_crossings(p),
        n_interpenetrating_crossings=int(np.sum(outside & (cross_dist < d))),
        min_crossing_distance_mm=float(cross_dist[outside].min()) if np.any(outside) else math.inf,
        min_clearance_mm=min_or_inf(dist),
        min_clearance_within_layers_mm=min_or_inf(dist[same]),
        min_clearance_between_layers_mm=min_or_inf(dist[~same]),
        n_interpenetrating_segment_pairs=int(np.sum(dist < d)),
        min_clearance_polar_angle_deg=where_deg,
        zone_half_angles_deg={"proximal": float(p.proximal_zone_half_angle_deg),
                              "distal": float(p.distal_zone_half_angle_deg)},
        crossing_wires=cross_wires.astype(np.int32),
        crossing_polar_angle=cross_theta,
        crossing_distance=cross_dist,
    )


def _element_lengths(geometry: BraidGeometry) -> dict[str, float]:
    L = np.linalg.norm(geometry.x[geometry.cells[:, 1]] - geometry.x[geometry.cells[:, 0]], axis=1)
    return {"min": float(L.min()), "mean": float(L.mean()), "max": float(L.max())}


def _local_min_distance(i, j, start, end, wire, pos, seg_of) -> np.ndarray:
    """Smallest centreline distance between segments i, j and their neighbours on each wire."""
    best = np.full(i.size, np.inf)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            pi = pos[i] + di
            pj = pos[j] + dj
            ok = (pi >= 0) & (pj >= 0) & (pi < seg_of.shape[1]) & (pj < seg_of.shape[1])
            si = np.where(ok, seg_of[wire[i], np.clip(pi, 0, seg_of.shape[1] - 1)], -1)
            sj = np.where(ok, seg_of[wire[j], np.clip(pj, 0, seg_of.shape[1] - 1)], -1)
            ok &= (si >= 0) & (sj >= 0)
            if not np.any(ok):
                continue
            dist, _, _ = segment_distance(start[si[ok]], end[si[ok]], start[sj[ok]], end[sj[ok]])
            cur = best[ok]
            best[ok] = np.minimum(cur, dist)
    return best
