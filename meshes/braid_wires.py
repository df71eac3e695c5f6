"""The discretized braid: points of the wires, node placement and :class:`BraidGeometry` (numpy).

* :func:`wire_points`: eq. 5 with the distal taper plus the over/under
  offset, the curve every wire of the braid follows;
* :func:`crossing_intervals`: the crossing geometry of a layer, which sets the
  node placement ``"crossings"``;
* :func:`braid_geometry`: the discretized braid as flat arrays on one process
  (vertices, cells, tags, normals), the input of the dolfinx mesh
  (:func:`contour_fenicsx.meshes.braid.build_braid_mesh`);
* :func:`theoretical_crossings`: the crossings eqs. 1-3 predict.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from contour_fenicsx.meshes.braid_laws import (
    AXIS,
    azimuth,
    base_centerline,
    base_centerline_derivative,
    distal_taper,
    over_under_offset,
    polar_angle,
    radius,
    reparametrization,
    solve_base_parameter,
    surface_normal,
    unit_tangent,
    weave_shift,
)
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.transform import RigidTransform
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

# --------------------------------------------------------------------------
# Wire points: eq. 5 with the distal taper, plus the over/under offset
# --------------------------------------------------------------------------

def wire_points(f: npt.ArrayLike, *, params: BraidParameters, wire: npt.ArrayLike) -> np.ndarray:
    """Points of the braid's wire(s) at parameters ``f`` (mm), shape ``(..., 3)``.

    ``X = c + distal_taper * shift * t + o(g) n(g)``: eq. 5 with the
    tangential shift faded to zero inside the distal pole zone, plus the
    over/under offset ``o`` along the surface normal ``n``, both evaluated at
    the base-curve parameter ``g(f)`` of the point so that the offset's
    extrema stay on the geometric crossings whatever the weave shift.
    ``wire``: global wire index, or an integer array broadcastable against
    ``f`` with all wires in one layer.
    """
    wire = np.asarray(wire)
    layers = np.unique(wire // params.wires_per_layer)
    if layers.size != 1:
        raise ValueError("wire_points: all wires of one call must be in one layer")
    law = params.law(int(layers[0]))
    phase = params.wire_phase(wire)
    f = np.asarray(f, dtype=float)
    zones = params.zones
    c = base_centerline(f, phase=phase, **law)
    w = distal_taper(f, distal_half_angle=zones["distal_half_angle"]) * weave_shift(f, phase=phase, **params.weave())
    x = c
    if np.any(w != 0.0):
        t = unit_tangent(np.where(w != 0.0, f, 0.25), phase=phase, **law)
        x = c + np.where((w != 0.0)[..., None], w[..., None] * t, 0.0)
    a = params.over_under_amplitude
    if a == 0.0:
        return x
    g = reparametrization(f, phase=phase, law=law, weave=params.weave(), zones=zones)
    o = over_under_offset(g, wires_per_layer=params.wires_per_layer, amplitude=a,
                          plateau=params.over_under_plateau, **zones)
    return x + o[..., None] * surface_normal(g, phase=phase, **law)



def crossing_intervals(params: BraidParameters, layer: int = 0) -> dict[str, np.ndarray]:
    """Geometry of the crossing intervals of one leg of ``layer`` (base curve).

    Crossings lie at ``g_k = k / (2N)``; interval ``k`` runs from ``g_k`` to
    ``g_(k+1)``. Returns arrays over the intervals: ``g0``, ``g1``, the arc
    length ``ds``, the polar angles ``theta0``/``theta1`` of the ends, the
    acute crossing angle ``gamma`` (smaller of the two ends), the chord-model
    crossing distance ``chord_distance`` (both wires with nodes only at the
    crossings: ``2 a c / sqrt(16 a^2 + c^2)``, ``c = ds |t_i - t_j|``) and
    whether the interval needs plateau nodes (``refine``).
    """
    N = params.wires_per_layer
    law = params.law(layer)
    k = np.arange(N)
    g0, g1 = k / (2.0 * N), (k + 1) / (2.0 * N)
    q = np.linspace(0.0, 1.0, 9)
    gg = g0[:, None] + (g1 - g0)[:, None] * q
    speed = np.linalg.norm(base_centerline_derivative(gg, phase=0.0, **law), axis=-1)
    ds = np.trapezoid(speed, gg, axis=1)

    def acute(g):
        t = unit_tangent(g, phase=0.0, **law)
        ps = azimuth(g, phase=0.0)
        e_ps = np.stack([-np.sin(ps), np.zeros_like(ps), np.cos(ps)], axis=-1)
        ap2 = np.clip(np.einsum("ij,ij->i", t, e_ps) ** 2, 0.0, 1.0)
        return np.arccos(np.clip(np.abs(2.0 * ap2 - 1.0), -1.0, 1.0))  # acute angle between mirrored legs

    gamma = np.minimum(acute(g0), acute(g1))
    c = ds * 2.0 * np.sin(0.5 * gamma)
    a = params.over_under_amplitude
    chord = np.where(a > 0, 2.0 * a * c / np.sqrt(16.0 * a * a + c * c + 1e-300), 0.0)
    th0, th1 = polar_angle(g0), polar_angle(g1)
    z = params.zones
    outside = (th1 > z["proximal_half_angle"]) & (th0 < math.pi - z["distal_half_angle"])
    refine = outside & (a > 0)
    if params.plateau_nodes == "shallow":
        refine &= chord < (1.0 + params.clearance_margin) * params.wire_diameter_mm
    elif params.plateau_nodes == "none":
        refine &= False
    return dict(g0=g0, g1=g1, ds=ds, theta0=th0, theta1=th1, gamma=gamma, chord_distance=chord, refine=refine)


# --------------------------------------------------------------------------
# The discretized braid (numpy, one process)
# --------------------------------------------------------------------------

@dataclass
class BraidGeometry:
    """The discretized braid as flat arrays (one process, numpy only).

    Vertices are numbered wire by wire in the direction of increasing ``f``:
    wire ``w`` owns vertices ``vertex_offsets[w] .. vertex_offsets[w+1]-1``
    and its cells join consecutive vertices. Every wire has its own end
    vertices: the hub ends of different wires coincide in space but are
    distinct vertices, so each wire is a separate connected component.

    Attributes:
        params: The parameters.
        x: Vertex coordinates ``(n_vertices, 3)``, mm.
        f: Wire parameter of each vertex.
        wire: Wire index of each vertex.
        tangent: Unit tangent of the wire curve at each vertex (direction of
            increasing f; central difference, so the bisector at a kink; at
            the distal-pole cusp the limit from f > 1/2).
        normal: Reference normal at each vertex: the outward normal of the
            layer surface, made orthogonal to ``tangent`` and normalized.
        offset: Signed over/under offset of each vertex along the surface
            normal (mm; + outward).
        vertex_tag: 0, :data:`HUB` (the two ends of every wire),
            :data:`PROXIMAL_POLE` or :data:`DISTAL_POLE` (other vertices inside
            the pole zones).
        cells: ``(n_cells, 2)`` vertex indices, the first at smaller f.
        cell_wire: Wire index of each cell.
        midpoint_x, midpoint_f: Point of the wire curve at each cell's
            arc-length midpoint (the nodes of a P2 geometry).
        curve_length: Length of each wire's curve (dense sampling), mm.
        vertex_offsets: First vertex of each wire, plus the total.
        centre, axis: Device centre and unit axis (distal -> proximal).
        proximal_pole, distal_pole: ``(layers, 3)`` pole points of each layer.
    """

    params: BraidParameters
    x: np.ndarray
    f: np.ndarray
    wire: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    vertex_tag: np.ndarray
    cells: np.ndarray
    cell_wire: np.ndarray
    midpoint_x: np.ndarray
    midpoint_f: np.ndarray
    curve_length: np.ndarray
    vertex_offsets: np.ndarray
    centre: np.ndarray
    axis: np.ndarray
    proximal_pole: np.ndarray
    distal_pole: np.ndarray

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.x.shape[0])

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.cells.shape[0])

    @property
    def cell_layer(self) -> np.ndarray:
        """Layer index of each cell."""
        return self.cell_wire // self.params.wires_per_layer

    @property
    def vertex_layer(self) -> np.ndarray:
        """Layer index of each vertex."""
        return self.wire // self.params.wires_per_layer

    def polar_angle_of_points(self, points: npt.ArrayLike) -> np.ndarray:
        """Angle (rad) between ``points - centre`` and the axis (0 towards the proximal pole)."""
        v = np.asarray(points, dtype=float) - self.centre
        cosang = (v @ self.axis) / np.linalg.norm(v, axis=-1)
        return np.arccos(np.clip(cosang, -1.0, 1.0))

    def transformed(self, transform: RigidTransform) -> BraidGeometry:
        """A copy moved rigidly by ``transform`` (points, directions, centre, axis, poles)."""
        T = transform
        return dataclasses.replace(
            self, x=T.apply(self.x), tangent=T.apply_vectors(self.tangent), normal=T.apply_vectors(self.normal),
            midpoint_x=T.apply(self.midpoint_x), centre=T.apply(self.centre), axis=T.apply_vectors(self.axis),
            proximal_pole=T.apply(self.proximal_pole), distal_pole=T.apply(self.distal_pole))


def _tables(params: BraidParameters, wires: np.ndarray, f0: float, f1: float, n: int):
    """Dense samples of several wires (one layer) on [f0, f1].

    Returns f ``(n,)`` and the cumulative arc length ``(n_wires, n)``.
    """
    fs = np.linspace(f0, f1, n)
    xs = wire_points(fs[None, :], params=params, wire=wires[:, None])
    seg = np.linalg.norm(np.diff(xs, axis=1), axis=2)
    return fs, np.concatenate([np.zeros((wires.size, 1)), np.cumsum(seg, axis=1)], axis=1)


def _crossing_breakpoints(params: BraidParameters, layer: int) -> np.ndarray:
    """Base parameters g of the outbound-leg nodes up to the distal pole zone."""
    N = params.wires_per_layer
    m = params.elements_per_crossing
    info = crossing_intervals(params, layer)
    g_b = math.asin(1.0 - params.zones["distal_half_angle"] / math.pi) / math.pi
    # one crossing interval into the zone, so that the last crossing outside it
    # has crossing-aligned nodes on both sides
    K = min(N - 1, int(math.floor(2 * N * g_b + 1e-12)) + 1)
    xi = params.over_under_plateau
    pts = []
    for k in range(K):
        n_sub = max(m, int(math.ceil(info["ds"][k] / params.max_element_length_mm)))
        v = set(np.arange(n_sub) / n_sub)
        if info["refine"][k]:
            v |= {xi, 1.0 - xi}
        pts.extend((k + np.array(sorted(v))) / (2.0 * N))
    pts.append(K / (2.0 * N))
    return np.array(pts)


def _wire_parameters(params: BraidParameters, layer: int, tables) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Vertex and cell-midpoint parameters of every wire of ``layer``.

    Vertex parameters increase from 0 to 1 and include 1/2; the midpoints are
    arc-length midpoints. Each wire also gets its curve length.
    """
    N = params.wires_per_layer
    wires = layer * N + np.arange(N)
    (fa, sa), (fb, sb) = tables
    zones = params.zones
    law = params.law(layer)
    out = []
    if params.node_placement == "crossings":
        g_out = _crossing_breakpoints(params, layer)
    for w, wire in enumerate(wires):
        phase = float(params.wire_phase(wire))
        if params.node_placement == "uniform":
            length = sa[w, -1] + sb[w, -1]
            n = params.elements_per_wire or max(4 * N, int(math.ceil(length / params.target_element_length_mm)))
            n_out = n // 2
            halves = [np.interp(np.linspace(0.0, sa[w, -1], n_out + 1), sa[w], fa),
                      np.interp(np.linspace(0.0, sb[w, -1], n - n_out + 1), sb[w], fb)]
        else:
            kw = dict(phase=phase, law=law, weave=params.weave(), zones=zones)
            f_out = solve_base_parameter(g_out, **kw)
            f_ret = solve_base_parameter(1.0 - g_out[::-1], **kw)
            f_out[0], f_ret[-1] = 0.0, 1.0
            # distal zone: even in arc length between the last crossing node and the pole
            s_edge = float(np.interp(f_out[-1], fa, sa[w]))
            n_z = max(1, int(math.ceil((sa[w, -1] - s_edge) / params.pole_element_length_mm)))
            zone_out = np.interp(np.linspace(s_edge, sa[w, -1], n_z + 1), sa[w], fa)
            s_edge = float(np.interp(f_ret[0], fb, sb[w]))
            n_z = max(1, int(math.ceil(s_edge / params.pole_element_length_mm)))
            zone_ret = np.interp(np.linspace(0.0, s_edge, n_z + 1), sb[w], fb)
            halves = [np.concatenate([f_out[:-1], zone_out]), np.concatenate([zone_ret, f_ret[1:]])]
        halves[0][-1] = 0.5
        halves[1][0] = 0.5
        fv = np.concatenate([halves[0], halves[1][1:]])
        f_all = np.concatenate([fa, fb[1:]])
        s_all = np.concatenate([sa[w], sa[w, -1] + sb[w, 1:]])
        sv = np.interp(fv, f_all, s_all)
        fm = np.interp(0.5 * (sv[:-1] + sv[1:]), s_all, f_all)
        out.append((fv, fm, float(s_all[-1])))
    return out


def _curve_tangent(params: BraidParameters, wire: int, f: np.ndarray) -> np.ndarray:
    """Unit tangent of the wire curve (increasing f) by central differences.

    One-sided at the ends and, from f > 1/2, at the distal-pole cusp.
    """
    h = 1e-7
    cusp = np.abs(f - 0.5) < 1e-12
    fa = np.where(cusp, 0.5, np.clip(f - h, 0.0, 1.0))
    fb = np.where(cusp, 0.5 + 1e-5, np.clip(f + h, 0.0, 1.0))
    d = wire_points(fb, params=params, wire=wire) - wire_points(fa, params=params, wire=wire)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def braid_geometry(params: BraidParameters | None = None) -> BraidGeometry:
    """Discretize the braid (numpy, one process): vertices, cells, tags, normals."""
    params = params or BraidParameters()
    N = params.wires_per_layer
    zones = params.zones
    n_dense = max(2000, 30 * N)
    cols: dict[str, list] = {k: [] for k in ("x", "f", "wire", "t", "n", "off", "tag", "cells", "cwire", "mx", "mf",
                                             "len")}
    offsets = []
    start = 0
    for layer in range(params.layers):
        wires = layer * N + np.arange(N)
        tables = (_tables(params, wires, 0.0, 0.5, n_dense), _tables(params, wires, 0.5, 1.0, n_dense))
        law = params.law(layer)
        for wire, (fv, fm, length) in zip(wires, _wire_parameters(params, layer, tables)):
            phase = float(params.wire_phase(wire))
            xv = wire_points(fv, params=params, wire=wire)
            tv = _curve_tangent(params, wire, fv)
            g = reparametrization(fv, phase=phase, law=law, weave=params.weave(), zones=zones)
            ns = surface_normal(g, phase=phase, **law)
            nv = ns - np.sum(ns * tv, axis=1, keepdims=True) * tv
            nv /= np.linalg.norm(nv, axis=1, keepdims=True)
            ov = over_under_offset(g, wires_per_layer=N, amplitude=params.over_under_amplitude,
                                   plateau=params.over_under_plateau, **zones)
            er = xv / np.linalg.norm(xv, axis=1, keepdims=True)
            th = np.arccos(np.clip(er @ AXIS, -1.0, 1.0))  # polar angle of the vertex (centre at 0)
            tag = np.zeros(fv.size, dtype=np.int32)
            tag[th < zones["proximal_half_angle"]] = PROXIMAL_POLE
            tag[th > math.pi - zones["distal_half_angle"]] = DISTAL_POLE
            tag[[0, -1]] = HUB
            n = fv.size
            idx = start + np.arange(n - 1, dtype=np.int64)
            for key, val in (("x", xv), ("f", fv), ("wire", np.full(n, wire, dtype=np.int32)), ("t", tv),
                             ("n", nv), ("off", ov), ("tag", tag), ("cells", np.stack([idx, idx + 1], axis=1)),
                             ("cwire", np.full(n - 1, wire, dtype=np.int32)),
                             ("mx", wire_points(fm, params=params, wire=wire)), ("mf", fm), ("len", [length])):
                cols[key].append(val)
            offsets.append(start)
            start += n
    offsets.append(start)
    laws = [params.law(l) for l in range(params.layers)]
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    return BraidGeometry(
        params=params, x=cat["x"], f=cat["f"], wire=cat["wire"], tangent=cat["t"], normal=cat["n"],
        offset=cat["off"], vertex_tag=cat["tag"], cells=cat["cells"], cell_wire=cat["cwire"], midpoint_x=cat["mx"],
        midpoint_f=cat["mf"], curve_length=cat["len"], vertex_offsets=np.array(offsets, dtype=np.int64),
        centre=np.zeros(3), axis=AXIS.copy(),
        proximal_pole=np.array([[0.0, float(radius(0.0, **lw)), 0.0] for lw in laws]),
        distal_pole=np.array([[0.0, -float(radius(0.5, **lw)), 0.0] for lw in laws]))


def theoretical_crossings(params: BraidParameters) -> dict[str, int]:
    """Crossings per layer predicted by eqs. 1-3.

    The outbound leg of wire i meets the return leg of wire j != i once, at
    ``f = ((phi_j - phi_i) mod 2 pi) / (4 pi)``: ``N (N - 1)`` per layer. A
    crossing is inside a pole zone by the polar angle of its point.
    """
    N = params.wires_per_layer
    th = polar_angle(np.arange(1, N) / (2.0 * N))
    z = params.zones
    inside = int(np.sum((th < z["proximal_half_angle"]) | (th > math.pi - z["distal_half_angle"]))) * N
    return {"per_layer": N * (N - 1), "outside_pole_zones": N * (N - 1) - inside, "inside_pole_zones": inside}
