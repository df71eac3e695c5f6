"""The seated state of a run as data, and its CFD-ready surfaces.

:class:`SeatState` is what the pictures, the comparison with the fast
placement and the CFD export need of a finished run: the device centreline
of every wire, the wire radius, the deformed wall (points, triangles, cell
tags), the outlets, the neck rim and which rim vertices are covered.
``deploy`` writes it as ``final_state.npz`` (:func:`save_state`,
:func:`load_state`) from the in-memory state (:func:`state_from_deployment`);
``place`` builds it from its placement (:func:`state_from_placement`).

The export (:func:`write_export`, folder ``export/``), all in mm, in the
anatomy's frame:

* ``device.stl`` / ``device.vtp``: every wire as a closed tube of the wire
  radius with flat end caps (one watertight tube per wire; the tubes
  intersect each other at the crossings, a CFD mesher must union them);
  the VTP has the cell array ``wire`` and, per point, ``wire_strain`` (the
  axial strain at the wire's surface) and, with superelastic wires,
  ``martensite_fraction`` (area average over the section) at the tube's
  centreline vertex (the largest of its two cells);
* ``lumen.stl`` / ``lumen.vtp``: the deformed wall closed by flat caps at the
  vessel ends, outward-oriented; per-cell ``tag``: 1 sac wall, 2 parent
  vessel wall, ``100 + k`` the cap of outlet ``k`` (101 is the inlet). The
  STL is ASCII with one named solid per tag (``wall_sac``,
  ``wall_parent_vessel``, ``inlet``, ``outlet_2`` ...);
* ``lumen.msh`` / ``device.msh`` (``--format msh``): the same surfaces in
  gmsh format 4.1, with one physical surface per tag (device: per wire);
* ``README.txt``: units, frame, tags.
"""

from __future__ import annotations

import json
import math
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dolfinx
import numpy as np

from contour_fenicsx import tags
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.results import atomic_write_text
from contour_fenicsx.metrics import rim_contact_indicator, rim_gaps, rim_patches

FINAL_STATE = "final_state.npz"
EXPORT_DIR = "export"
FORMATS = ("stl", "vtp", "msh")
#: What each wire field of the device's VTP is (its README).
FIELD_DESCRIPTIONS = {"wire_strain": "wire_strain (axial strain magnitude at the wire's surface)",
                      "martensite_fraction": "martensite_fraction (superelastic Nitinol, area average over the "
                                             "section, 0 to 1)"}


@dataclass
class SeatState:
    """A device seated in a (deformed) wall, as plain arrays (mm, anatomy frame).

    Attributes:
        wires: Centreline points of each wire polyline, in wire order.
        wire_index: Wire number of each polyline.
        wire_radius_mm: Wire radius.
        wall_points: (n, 3) wall mid-surface points (deformed).
        wall_triangles: (m, 3) outward-oriented triangles.
        wall_tags: (m,) SAC / PARENT_VESSEL.
        outlets: ``(tag, ordered loop of vertex indices)`` of each vessel end.
        rim_vertices: The neck rim loop (vertex indices).
        rim_covered: Which rim vertices the device covers (the run's criterion).
        neck_center: Neck centre.
        neck_normal: Neck plane normal, into the sac.
        info: Figures for the legends (``eta_cov``, ``g_max_mm``, ...) and the
            anatomy reference (``anatomy_spec``, ``anatomy_edge_length_mm``).
        wire_fields: Per-vertex values along each wire polyline (same lengths as ``wires``):
            ``wire_strain``, ``martensite_fraction`` of a deployment (none for a placement).
    """

    wires: list[np.ndarray]
    wire_index: np.ndarray
    wire_radius_mm: float
    wall_points: np.ndarray
    wall_triangles: np.ndarray
    wall_tags: np.ndarray
    outlets: list[tuple[int, np.ndarray]]
    rim_vertices: np.ndarray
    rim_covered: np.ndarray
    neck_center: np.ndarray
    neck_normal: np.ndarray
    info: dict = field(default_factory=dict)
    wire_fields: dict[str, list[np.ndarray]] = field(default_factory=dict)

    @property
    def rim_points(self) -> np.ndarray:
        """The rim's points, (n, 3)."""
        return self.wall_points[self.rim_vertices]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the device's centrelines, mm."""
        x = np.concatenate(self.wires)
        return x.min(axis=0), x.max(axis=0)


# ---------------------------------------------------------------------------- file
def save_state(state: SeatState, path: Path) -> None:
    """Write ``state`` as an ``.npz`` file (one process)."""
    lens = np.array([len(w) for w in state.wires], dtype=np.int64)
    olens = np.array([len(v) for _, v in state.outlets], dtype=np.int64)
    fields = {f"wire_field_{k}": np.concatenate(v) for k, v in state.wire_fields.items()}
    with open(path, "wb") as f:
        np.savez_compressed(
            f, wire_points=np.concatenate(state.wires), wire_lengths=lens, wire_index=state.wire_index,
            wire_radius_mm=state.wire_radius_mm, wall_points=state.wall_points, wall_triangles=state.wall_triangles,
            wall_tags=state.wall_tags, outlet_tags=np.array([t for t, _ in state.outlets], dtype=np.int64),
            outlet_lengths=olens,
            outlet_vertices=np.concatenate([v for _, v in state.outlets]) if state.outlets else np.zeros(0, np.int64),
            rim_vertices=state.rim_vertices, rim_covered=state.rim_covered, neck_center=state.neck_center,
            neck_normal=state.neck_normal, info=np.array(json.dumps(state.info)),
            wire_field_names=np.array(sorted(state.wire_fields), dtype=str),
            **fields)  # type: ignore[arg-type]  # arrays (mypy takes **fields for allow_pickle)


def load_state(path: Path) -> SeatState:
    """Read a file of :func:`save_state`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file (a deploy run folder holds {FINAL_STATE} when the run finished)")
    with np.load(path) as z:
        cut = np.cumsum(z["wire_lengths"])[:-1]
        ocut = np.cumsum(z["outlet_lengths"])[:-1]
        loops = np.split(z["outlet_vertices"], ocut) if len(z["outlet_tags"]) else []
        names = [str(k) for k in z["wire_field_names"]] if "wire_field_names" in z.files else []
        return SeatState(
            wire_fields={k: np.split(z[f"wire_field_{k}"], cut) for k in names},
            wires=np.split(z["wire_points"], cut), wire_index=z["wire_index"],
            wire_radius_mm=float(z["wire_radius_mm"]), wall_points=z["wall_points"],
            wall_triangles=z["wall_triangles"], wall_tags=z["wall_tags"],
            outlets=[(int(t), v) for t, v in zip(z["outlet_tags"], loops, strict=True)],
            rim_vertices=z["rim_vertices"], rim_covered=z["rim_covered"].astype(bool), neck_center=z["neck_center"],
            neck_normal=z["neck_normal"], info=json.loads(str(z["info"])))


# ---------------------------------------------------------------------------- building
def chain_polylines(cells: np.ndarray, cell_wire: np.ndarray, points: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Join the segments of each wire into ordered polylines.

    Args:
        cells: (k, 2) vertex indices of the segments (into ``points``).
        cell_wire: (k,) wire of each segment.
        points: (n, 3) vertex positions (or (n, 3 + m): more columns, e.g. fields, come along).

    Returns:
        The polylines (points) and the wire of each; a wire whose segments do
        not form one path gives several polylines.
    """
    lines: list[np.ndarray] = []
    owner: list[int] = []
    for w in np.unique(cell_wire):
        seg = cells[cell_wire == w]
        adj: dict[int, list[int]] = {}
        for e, (a, b) in enumerate(seg):
            adj.setdefault(int(a), []).append(e)
            adj.setdefault(int(b), []).append(e)
        used = np.zeros(len(seg), dtype=bool)
        starts = [v for v, es in adj.items() if len(es) != 2] + list(adj)
        for v0 in starts:
            while any(not used[e] for e in adj[v0]):
                path = [v0]
                v = v0
                while True:
                    nxt = [e for e in adj[v] if not used[e]]
                    if not nxt:
                        break
                    e = nxt[0]
                    used[e] = True
                    a, b = (int(x) for x in seg[e])
                    v = b if a == v else a
                    path.append(v)
                    if len(adj[v]) != 2:
                        break
                lines.append(np.asarray(points[path], dtype=float))
                owner.append(int(w))
    return lines, np.asarray(owner, dtype=np.int64)


def _gather_keyed(comm: Any, keys: np.ndarray, rows: np.ndarray) -> np.ndarray | None:
    """Rows by key 0..n-1 on rank 0 (each key once), ``None`` elsewhere (collective)."""
    parts = comm.gather((np.asarray(keys, np.int64), np.asarray(rows, float)), root=0)
    if comm.rank != 0:
        return None
    k = np.concatenate([p[0] for p in parts])
    r = np.concatenate([p[1] for p in parts])
    k, first = np.unique(k, return_index=True)
    if not np.array_equal(k, np.arange(len(k))):
        raise RuntimeError("the gathered vertices are not numbered 0..n-1")
    return r[first]


def state_from_deployment(dep: Any, metrics: dict, *, anatomy_spec: str,
                          edge_length_mm: float | None = None) -> SeatState | None:
    """The seated state of a deployment, on rank 0 (``None`` on the others; collective).

    The rim coverage is the metrics' criterion: a rim vertex is covered when
    its wire-wall gap on its triangles is at most ``metrics["rim_contact_tolerance_mm"]``.
    The wire fields (:attr:`SeatState.wire_fields`) take at each vertex the
    largest value of its cells (:meth:`~contour_fenicsx.deploy.wire_material.WireMonitor.cell_values`).

    Args:
        dep: The :class:`~contour_fenicsx.deploy.driver.Deployment`, after ``run``.
        metrics: Its metrics.
        anatomy_spec: How to load the anatomy again (a bundled case or a folder).
        edge_length_mm: The wall resolution a bundled case was generated with.
    """
    comm = dep.comm
    beam = dep.system.beam
    m = beam.mesh
    nc = m.topology.index_map(1).size_local
    c2v = m.topology.connectivity(1, 0).array.reshape(-1, 2)[:nc]
    wt = dep.braid.wire_tags
    wire = np.full(m.topology.index_map(1).size_local + m.topology.index_map(1).num_ghosts, -1, dtype=np.int64)
    wire[wt.indices] = wt.values
    keys = np.asarray(beam.vertex_input_index, dtype=np.int64)
    X = _gather_keyed(comm, keys, beam.vertex_positions())
    cv = {k: v for k, v in dep.wire_monitor.cell_values().items() if k in ("wire_strain", "martensite_fraction")}
    names = sorted(cv)
    vals = np.column_stack([cv[k] for k in names]) if names else np.zeros((nc, 0))
    cells = comm.gather((keys[c2v], wire[:nc], vals), root=0)
    wall = dep.wall
    wm = wall.mesh
    nv = wm.topology.index_map(0).size_local + wm.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(wm, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
    W = _gather_keyed(comm, np.asarray(wm.geometry.input_global_indices, dtype=np.int64)[geo], wall.vertex_positions())
    if comm.rank != 0:
        return None
    assert X is not None and W is not None and cells is not None
    c = np.concatenate([p[0] for p in cells])
    cw = np.concatenate([p[1] for p in cells])
    vf = np.zeros((len(X), len(names)))  # per vertex, the largest value of its cells (the values are >= 0)
    for j in (0, 1):
        np.maximum.at(vf, c[:, j], np.concatenate([p[2] for p in cells]))
    an = dep.anatomy
    rv = np.asarray(an.neck.rim_vertices, dtype=np.int64)
    tri = np.asarray(an.triangles, dtype=np.int64)
    patches = [W[tri[t]] for t in rim_patches(tri, rv)]
    gap = rim_gaps(W[rv], X[c[:, 0]], X[c[:, 1]], wire_radius_mm=dep.r_wire,
                   wall_thickness_mm=wall.parameters.thickness_mm, patches=patches)
    lines, owner = chain_polylines(c, cw, np.column_stack([X, vf]))  # (the fields ride along as extra columns)
    wires = [w[:, :3] for w in lines]
    info = {k: metrics.get(k) for k in ("eta_cov", "g_max_mm", "A_contact_final_mm2", "A_contact_eq_mm2",
                                        "A_neck_eq_mm2", "neck_metal_coverage", "max_penetration_mm",
                                        "stopped_after", "in_equilibrium", "n_wires", "preset", "friction",
                                        "wire_material", "max_martensite_fraction", "max_wire_strain")}
    info.update(kind="deployment", anatomy=an.name, anatomy_spec=anatomy_spec, anatomy_edge_length_mm=edge_length_mm,
                wall_thickness_mm=float(wall.parameters.thickness_mm))
    return SeatState(wires=wires, wire_index=owner, wire_radius_mm=float(dep.r_wire), wall_points=W,
                     wall_triangles=tri, wall_tags=np.asarray(an.cell_tags, dtype=np.int64),
                     outlets=[(int(o.tag), np.asarray(o.vertices, np.int64)) for o in an.outlets],
                     rim_vertices=rv, rim_covered=gap <= float(metrics["rim_contact_tolerance_mm"]),
                     neck_center=np.asarray(an.neck.center, float), neck_normal=np.asarray(an.neck.normal, float),
                     info=info, wire_fields={k: [w[:, 3 + j].copy() for w in lines] for j, k in enumerate(names)})


def state_from_placement(placement: Any, anatomy: Any, report: dict, *, wall_thickness_mm: float = 0.5,
                         anatomy_spec: str = "") -> SeatState:
    """The state of a fast placement (:func:`contour_fenicsx.placement.fast_placement`) in its undeformed wall.

    The rim coverage is the placement report's criterion (a wire within
    ``report["rim_tolerance_mm"]`` of the wall's surface on the rim vertex's
    triangles).
    """
    geo = placement.geometry
    r = 0.5 * geo.params.wire_diameter_mm
    tri = np.asarray(anatomy.triangles, dtype=np.int64)
    rv = np.asarray(anatomy.neck.rim_vertices, dtype=np.int64)
    P = np.asarray(anatomy.points, dtype=float)
    patches = [P[tri[t]] for t in rim_patches(tri, rv)]
    chi = rim_contact_indicator(P[rv], geo.x[geo.cells[:, 0]], geo.x[geo.cells[:, 1]], wire_radius_mm=r,
                                wall_thickness_mm=wall_thickness_mm, tolerance_mm=float(report["rim_tolerance_mm"]),
                                patches=patches)
    wires, owner = chain_polylines(np.asarray(geo.cells), np.asarray(geo.cell_wire), np.asarray(geo.x, float))
    info = {k: report.get(k) for k in ("eta_cov", "g_max_mm", "A_contact_eq_mm2", "A_neck_eq_mm2",
                                       "neck_metal_coverage", "fraction_vertices_penetrating_wall",
                                       "n_interpenetrating_crossings")}
    info.update(kind="placement", anatomy=anatomy.name, anatomy_spec=anatomy_spec, wall_thickness_mm=wall_thickness_mm,
                max_element_stretch=report["element_stretch"]["max"], min_wall_gap_mm=report["wall_gap_mm"]["min"])
    return SeatState(wires=wires, wire_index=owner, wire_radius_mm=r, wall_points=P, wall_triangles=tri,
                     wall_tags=np.asarray(anatomy.cell_tags, dtype=np.int64),
                     outlets=[(int(o.tag), np.asarray(o.vertices, np.int64)) for o in anatomy.outlets],
                     rim_vertices=rv, rim_covered=np.asarray(chi, bool),
                     neck_center=np.asarray(anatomy.neck.center, float),
                     neck_normal=np.asarray(anatomy.neck.normal, float), info=info)


# ---------------------------------------------------------------------------- surfaces
def tube(points: np.ndarray, radius: float, *, n_sides: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube around a polyline: rings of ``n_sides`` points, flat end caps.

    Every edge is shared by exactly two triangles; the triangles face
    outward. Coincident consecutive points are dropped.

    Returns:
        Points (k, 3) and triangles (t, 3).
    """
    p = np.asarray(points, dtype=float)
    p = p[_distinct(p, radius)]
    if len(p) < 2:
        raise InputError("a tube needs a polyline of at least two distinct points")
    d = np.diff(p, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    t = np.vstack([d[:1], d[:-1] + d[1:], d[-1:]])
    bad = np.linalg.norm(t, axis=1) < 1e-9  # a full reversal: use the incoming direction
    t[bad] = np.vstack([d[:1], d])[bad]
    t /= np.linalg.norm(t, axis=1)[:, None]
    n = np.empty_like(t)
    helper = np.array([1.0, 0.0, 0.0]) if abs(t[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n[0] = np.cross(t[0], helper)
    n[0] /= np.linalg.norm(n[0])
    for i in range(1, len(t)):  # parallel transport: the rings do not twist
        v = n[i - 1] - (n[i - 1] @ t[i]) * t[i]
        nv = np.linalg.norm(v)
        n[i] = v / nv if nv > 1e-9 else np.cross(t[i], helper) / np.linalg.norm(np.cross(t[i], helper))
    b = np.cross(t, n)
    ang = 2.0 * math.pi * np.arange(n_sides) / n_sides
    rings = p[:, None, :] + radius * (np.cos(ang)[None, :, None] * n[:, None, :] + np.sin(ang)[None, :, None]
                                      * b[:, None, :])
    N, S = len(p), n_sides
    V = np.vstack([rings.reshape(-1, 3), p[0], p[-1]])
    ring = np.arange(N - 1)[:, None]
    k = np.arange(S)[None, :]
    a0, a1 = ring * S + k, ring * S + (k + 1) % S
    c0, c1 = a0 + S, a1 + S
    side = np.concatenate([np.stack([a0, a1, c1], -1).reshape(-1, 3), np.stack([a0, c1, c0], -1).reshape(-1, 3)])
    k1 = (np.arange(S) + 1) % S
    ks = np.arange(S)
    start = np.stack([np.full(S, N * S), k1, ks], -1)
    end = np.stack([np.full(S, N * S + 1), (N - 1) * S + ks, (N - 1) * S + k1], -1)
    return V, np.concatenate([side, start, end]).astype(np.int64)


def _distinct(points: np.ndarray, radius: float) -> np.ndarray:
    """The points of a polyline that :func:`tube` keeps (coincident consecutive ones dropped)."""
    return np.r_[True, np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9 * max(radius, 1e-12)]


def device_point_fields(state: SeatState, *, n_sides: int = 8) -> dict[str, np.ndarray]:
    """The :attr:`SeatState.wire_fields` on the points of :func:`device_surface` (a ring takes its vertex's value)."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in state.wire_fields}
    for i, pts in enumerate(state.wires):
        keep = _distinct(np.asarray(pts, dtype=float), state.wire_radius_mm)
        for k, v in state.wire_fields.items():
            a = np.asarray(v[i], dtype=float)[keep]
            out[k].append(np.r_[np.repeat(a, n_sides), a[0], a[-1]])
    return {k: np.concatenate(v) for k, v in out.items()}


def device_surface(state: SeatState, *, n_sides: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All wires as closed tubes: points, triangles, wire of each triangle."""
    Vs, Ts, Ws = [], [], []
    off = 0
    for pts, w in zip(state.wires, state.wire_index, strict=True):
        V, T = tube(pts, state.wire_radius_mm, n_sides=n_sides)
        Vs.append(V)
        Ts.append(T + off)
        Ws.append(np.full(len(T), int(w), dtype=np.int64))
        off += len(V)
    return np.vstack(Vs), np.vstack(Ts), np.concatenate(Ws)


def lumen_surface(state: SeatState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The deformed wall closed by a flat fan cap at each vessel end: points, triangles, tag of each triangle.

    Caps face outward like the wall (out of the lumen); their tags are the outlets' (``100 + k``).
    """
    P = [np.asarray(state.wall_points, float)]
    T = [np.asarray(state.wall_triangles, np.int64)]
    G = [np.asarray(state.wall_tags, np.int64)]
    n = len(P[0])
    for tag, loop in state.outlets:
        loop = np.asarray(loop, np.int64)
        P.append(P[0][loop].mean(axis=0)[None, :])
        # the loop runs clockwise seen from outside (the wall's orientation): reverse it for an outward cap
        T.append(np.stack([np.full(len(loop), n), np.roll(loop, -1), loop], -1))
        G.append(np.full(len(loop), tag, dtype=np.int64))
        n += 1
    return np.vstack(P), np.vstack(T), np.concatenate(G)


def open_edges(triangles: np.ndarray) -> int:
    """Number of edges not shared by exactly two triangles (0: the surface is closed)."""
    t = np.asarray(triangles, np.int64)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int(np.count_nonzero(counts != 2))


def tag_name(tag: int) -> str:
    """Name of a lumen tag (the STL solid and gmsh physical name)."""
    if tag == tags.SAC:
        return "wall_sac"
    if tag == tags.PARENT_VESSEL:
        return "wall_parent_vessel"
    if tag == tags.outlet_tag(1):
        return "inlet"
    return f"outlet_{tag - tags.OUTLET_BASE}"


# ---------------------------------------------------------------------------- writers
def _polydata(V: np.ndarray, T: np.ndarray, *, point_arrays: dict[str, np.ndarray] | None = None,
              **cell_arrays: np.ndarray) -> Any:
    import pyvista as pv  # lazy: pyvista loads VTK, only the export and pictures need it

    poly = pv.PolyData(np.asarray(V, float), np.c_[np.full(len(T), 3), T].ravel())
    for k, v in cell_arrays.items():
        poly.cell_data[k] = np.asarray(v, np.int32)
    for k, v in (point_arrays or {}).items():
        poly.point_data[k] = np.asarray(v, np.float64)
    return poly


def ascii_stl(solids: list[tuple[str, np.ndarray, np.ndarray]]) -> str:
    """ASCII STL text with one named solid per ``(name, points, triangles)``."""
    out: list[str] = []
    for name, V, T in solids:
        tri = V[T]
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
        out.append(f"solid {name}")
        for q, nn in zip(tri, nrm, strict=True):
            out.append(f" facet normal {nn[0]:.6e} {nn[1]:.6e} {nn[2]:.6e}\n  outer loop")
            out.extend(f"   vertex {x:.9g} {y:.9g} {z:.9g}" for x, y, z in q)
            out.append("  endloop\n endfacet")
        out.append(f"endsolid {name}")
    return "\n".join(out) + "\n"


def _write_msh(path: Path, V: np.ndarray, T: np.ndarray, groups: np.ndarray, names: dict[int, str]) -> None:
    """A triangle surface in gmsh format, one discrete surface and physical group per value of ``groups``."""
    import gmsh  # lazy: gmsh is only needed for --format msh

    was = gmsh.isInitialized()
    if not was:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(f"export-{uuid.uuid4().hex[:8]}")
        node_tags = np.arange(1, len(V) + 1)
        first = True
        elem = 1
        for g in np.unique(groups):
            s = gmsh.model.addDiscreteEntity(2)
            tri = T[groups == g]
            if first:  # all nodes live on the first surface; the others refer to them
                gmsh.model.mesh.addNodes(2, s, node_tags.tolist(), np.asarray(V, float).ravel().tolist())
                first = False
            gmsh.model.mesh.addElementsByType(s, 2, list(range(elem, elem + len(tri))), (tri + 1).ravel().tolist())
            elem += len(tri)
            pg = gmsh.model.addPhysicalGroup(2, [s], int(g))  # (the groups are positive)
            gmsh.model.setPhysicalName(2, pg, names[int(g)])
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(path))
        gmsh.model.remove()
    finally:
        if not was:
            gmsh.finalize()


README = """Export of a contour-fenicsx run: {label}
Units: mm. Frame: the anatomy's ({anatomy}; its input surface coordinates), the same as the run's
device.bp and wall.bp; neck centre {center}, neck normal (into the sac) {normal}.

device.*  every wire as a closed tube (octagon) of radius {radius:g} mm around its centreline, flat caps at the
          wire ends ({n_wires} tubes; cell array / gmsh physical group "wire"). Each tube is watertight,
          but the tubes intersect each other where wires cross and meet at the hub: a CFD mesher must
          take their union (or mesh the fluid around overlapping bodies). device.vtp point arrays (a
          ring takes its centreline vertex's value): {fields}.
lumen.*   the deformed wall's mid-surface closed by flat caps at the vessel ends, oriented outward
          (out of the lumen). Tags (VTP cell array "tag", STL solid names, gmsh physical groups):
{tag_lines}
          The wall is a shell of thickness {thickness} mm about this surface: a wire pressing on it
          keeps its axis r + t/2 from it, so the tubes stay t/2 inside the lumen there.
The fluid domain is lumen minus device. Wire centrelines: final_state.npz of the run folder.
"""


def write_export(state: SeatState, folder: Path, *, formats: tuple[str, ...] = ("stl", "vtp"),
                 label: str = "") -> list[str]:
    """Write the CFD export of ``state`` into ``folder`` (one process); return the file names.

    The files are written into a temporary folder beside ``folder`` which then replaces it.
    """
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise InputError(f"export format {bad[0]!r}: choose from {', '.join(FORMATS)}")
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}-{uuid.uuid4().hex[:8]}")
    tmp.mkdir(parents=True)
    Vd, Td, Wd = device_surface(state)
    Vl, Tl, Gl = lumen_surface(state)
    names = {int(g): tag_name(int(g)) for g in np.unique(Gl)}
    files = []
    if "vtp" in formats:
        _polydata(Vd, Td, point_arrays=device_point_fields(state), wire=Wd).save(str(tmp / "device.vtp"))
        _polydata(Vl, Tl, tag=Gl).save(str(tmp / "lumen.vtp"))
        files += ["device.vtp", "lumen.vtp"]
    if "stl" in formats:
        _polydata(Vd, Td).save(str(tmp / "device.stl"), binary=True)
        atomic_write_text(tmp / "lumen.stl", ascii_stl([(names[g], Vl, Tl[Gl == g]) for g in names]))
        files += ["device.stl", "lumen.stl"]
    if "msh" in formats:
        _write_msh(tmp / "lumen.msh", Vl, Tl, Gl, names)
        _write_msh(tmp / "device.msh", Vd, Td, Wd + 1, {int(w) + 1: f"wire_{int(w)}" for w in np.unique(Wd)})
        files += ["device.msh", "lumen.msh"]
    tag_lines = "\n".join(f"            {g:4d}  {names[g]}" for g in names)
    atomic_write_text(tmp / "README.txt", README.format(
        label=label or state.info.get("kind", "run"), anatomy=state.info.get("anatomy", "anatomy"),
        center=np.round(state.neck_center, 6).tolist(), normal=np.round(state.neck_normal, 6).tolist(),
        radius=state.wire_radius_mm, n_wires=len(state.wires), tag_lines=tag_lines,
        fields=", ".join(FIELD_DESCRIPTIONS.get(k, k) for k in sorted(state.wire_fields)) or "none",
        thickness=state.info.get("wall_thickness_mm", "t")))
    files.append("README.txt")
    if folder.exists():
        shutil.rmtree(folder)
    tmp.rename(folder)
    return files
