"""The anatomy's data: the tagged wall surface, its outlets and neck; assembly from arrays; the folder format.

An :class:`Anatomy` is what the wall model and the deployment consume: a
triangulated lumen surface in mm whose triangles are oriented outward (out of
the lumen, see :func:`contour_fenicsx.geometry.orient_outward`), tagged
:data:`~contour_fenicsx.tags.SAC` or :data:`~contour_fenicsx.tags.PARENT_VESSEL`,
with its open ends (outlets, facet tag ``100 + k``) and, when there is one,
the neck: the rim as an ordered closed loop of mesh vertices, the neck plane
(centre and unit normal pointing into the sac) and the dome point (the sac
vertex farthest from the neck plane).

:func:`assemble_anatomy` builds one from raw arrays (the generators of
:mod:`contour_fenicsx.meshes.anatomy` and the import of
:mod:`contour_fenicsx.meshes.surface_import` call it);
:func:`save_anatomy` / :func:`load_anatomy` write and read the folder format
(``anatomy.json`` + ``wall.vtp``). The public face, with the entry point
:func:`contour_fenicsx.anatomy.get_anatomy` and the dolfinx mesh, is
:mod:`contour_fenicsx.anatomy`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from contour_fenicsx import tags
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import (
    boundary_loops,
    cone_closed_volume,
    edge_topology,
    enclosed_volume,
    interface_loops,
    loop_centroid,
    loop_length,
    loop_vector_area,
    orient_outward,
    ray_crossings,
    triangle_areas,
    triangle_components,
    triangle_quality,
)
from contour_fenicsx.io.results import atomic_write_json
from contour_fenicsx.io.surfaces import read_vtp_with_cell_data, write_surface
from contour_fenicsx.meshes.surface_checks import check_surface

#: Name and version of the folder format written by :func:`save_anatomy`.
FORMAT_NAME = "contour-fenicsx-anatomy"
FORMAT_VERSION = 1
ANATOMY_JSON = "anatomy.json"
WALL_VTP = "wall.vtp"


# ---------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Outlet:
    """An open end of the vessel tree (clamped by the wall model).

    Attributes:
        tag: Facet tag of its boundary edges (``100 + k``, ``k`` 1-based).
        vertices: Ordered closed loop of vertex indices (first not repeated).
        center: Centroid of the loop, mm.
        normal: Unit normal of the loop, pointing out of the lumen.
        diameter_mm: Equivalent diameter ``2 sqrt(A / pi)`` of the area ``A``
            the loop encloses.
    """

    tag: int
    vertices: np.ndarray
    center: np.ndarray
    normal: np.ndarray
    diameter_mm: float


@dataclass(frozen=True, eq=False)
class Neck:
    """The aneurysm neck.

    Attributes:
        rim_vertices: Ordered closed loop of vertex indices (first not
            repeated) where sac and parent-vessel triangles meet; it runs
            counter-clockwise seen from the sac (around ``normal``).
        center: Area centroid of the rim polygon, mm.
        normal: Unit normal of the neck plane, pointing into the sac.
        dome_point: The sac vertex farthest from the neck plane, mm.
    """

    rim_vertices: np.ndarray
    center: np.ndarray
    normal: np.ndarray
    dome_point: np.ndarray


@dataclass(frozen=True, eq=False)
class Anatomy:
    """A tagged aneurysm wall surface (units mm).

    Attributes:
        points: (n, 3) vertex coordinates.
        triangles: (m, 3) vertex indices, oriented outward (out of the lumen).
        cell_tags: (m,) :data:`~contour_fenicsx.tags.SAC` or
            :data:`~contour_fenicsx.tags.PARENT_VESSEL` per triangle.
        outlets: The open ends, outlet ``k`` has tag ``100 + k``.
        neck: The neck, or ``None`` (surface imported with ``--no-neck``).
        name: A short label ("case-I", the file name, ...).
        source: How it was made (generator and parameters, or file and options).
    """

    points: np.ndarray
    triangles: np.ndarray
    cell_tags: np.ndarray
    outlets: tuple[Outlet, ...]
    neck: Neck | None
    name: str = "anatomy"
    source: dict = field(default_factory=dict)

    @property
    def rim_points(self) -> np.ndarray | None:
        """The neck rim as an ordered closed polyline (n, 3), or ``None``."""
        return None if self.neck is None else self.points[self.neck.rim_vertices]

    def axis_room_mm(self) -> float:
        """Distance from the neck centre along the neck normal to the sac wall (mm).

        The room ahead of a catheter that comes in on the neck axis. ``nan``
        without a neck or when the axis misses the sac.
        """
        if self.neck is None:
            return float("nan")
        hits = ray_crossings(self.points, self.triangles[self.cell_tags == tags.SAC], self.neck.center,
                             self.neck.normal)
        return float(hits[0]) if len(hits) else float("nan")

    def outlet_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Boundary edges (k, 2) of all outlets and their facet tags (k,)."""
        edges, values = [], []
        for o in self.outlets:
            v = o.vertices
            edges.append(np.c_[v, np.roll(v, -1)])
            values.append(np.full(len(v), o.tag, dtype=np.int32))
        if not edges:
            return np.empty((0, 2), dtype=np.int64), np.empty(0, dtype=np.int32)
        return np.concatenate(edges).astype(np.int64), np.concatenate(values)

    def summary(self) -> dict[str, Any]:
        """Geometry figures of the anatomy (the JSON of ``contour-fenicsx anatomy``).

        Keys: ``name``, ``area_mm2``, ``n_triangles``, ``n_vertices``,
        ``n_outlets``, ``outlet_diameters_mm``, ``outlet_tags``,
        ``enclosed_volume_mm3`` (lumen closed by flat caps at the outlets),
        ``edge_length_mm`` (``min``, ``mean``, ``max``),
        ``min_triangle_quality`` (4 sqrt(3) A / sum l^2, 1 = equilateral),
        and the neck keys ``neck_rim_length_mm``, ``neck_diameter_mm``
        (L / pi), ``neck_center``, ``neck_normal``, ``dome_point``,
        ``dome_height_mm``, ``sac_area_mm2``, ``sac_volume_mm3`` (enclosed
        by the sac and the cone from the neck centre to the rim, which is
        the neck disc for a planar rim); the neck keys are ``None`` without
        a neck.
        """
        p, t = self.points, self.triangles
        areas = triangle_areas(p, t)
        e = edge_topology(t).edges
        lengths = np.linalg.norm(p[e[:, 1]] - p[e[:, 0]], axis=1)
        out: dict[str, Any] = {
            "name": self.name,
            "area_mm2": float(areas.sum()),
            "n_triangles": int(len(t)),
            "n_vertices": int(len(p)),
            "n_outlets": len(self.outlets),
            "outlet_diameters_mm": [float(o.diameter_mm) for o in self.outlets],
            "outlet_tags": [int(o.tag) for o in self.outlets],
            "enclosed_volume_mm3": enclosed_volume(p, t, [o.vertices for o in self.outlets]),
            "edge_length_mm": {
                "min": float(lengths.min()),
                "mean": float(lengths.mean()),
                "max": float(lengths.max()),
            },
            "min_triangle_quality": float(triangle_quality(p, t).min()),
        }
        neck_keys: dict[str, Any] = {
            "neck_rim_length_mm": None,
            "neck_diameter_mm": None,
            "neck_center": None,
            "neck_normal": None,
            "dome_point": None,
            "dome_height_mm": None,
            "sac_area_mm2": None,
            "sac_volume_mm3": None,
        }
        if self.neck is not None:
            n = self.neck
            L = loop_length(p[n.rim_vertices])
            sac = self.cell_tags == tags.SAC
            neck_keys.update(
                neck_rim_length_mm=L,
                neck_diameter_mm=L / math.pi,
                neck_center=n.center.tolist(),
                neck_normal=n.normal.tolist(),
                dome_point=n.dome_point.tolist(),
                dome_height_mm=float(np.dot(n.dome_point - n.center, n.normal)),
                sac_area_mm2=float(areas[sac].sum()),
                sac_volume_mm3=cone_closed_volume(p, t[sac], n.center),
            )
        out.update(neck_keys)
        return out


# ---------------------------------------------------------------------------
# construction
# ---------------------------------------------------------------------------


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n == 0.0:
        raise InputError(f"{what} must be a non-zero finite vector, got {v.tolist()}")
    return v / n


def make_outlet(points: np.ndarray, loop: np.ndarray, tag: int) -> Outlet:
    """An :class:`Outlet` from a boundary loop that follows the outward triangles' orientation."""
    va = loop_vector_area(points[loop])
    area = float(np.linalg.norm(va))
    normal = -va / area if area > 0 else np.zeros(3)  # the loop runs clockwise seen from outside
    return Outlet(
        tag=int(tag),
        vertices=np.asarray(loop, dtype=np.int64),
        center=points[loop].mean(axis=0),
        normal=normal,
        diameter_mm=2.0 * math.sqrt(area / math.pi),
    )


def assemble_anatomy(
    points: np.ndarray,
    triangles: np.ndarray,
    cell_tags: np.ndarray,
    *,
    neck_normal: np.ndarray | None = None,
    outlet_order: list[np.ndarray] | None = None,
    name: str = "anatomy",
    source: dict | None = None,
) -> Anatomy:
    """Build a checked, outward-oriented :class:`Anatomy` from raw arrays.

    Orients the triangles consistently and outward (the lumen closed by flat
    caps at its open ends must have a positive volume), finds the outlets as
    the boundary loops and the rim as the loop between SAC and PARENT_VESSEL
    triangles.

    Args:
        points: (n, 3) vertex coordinates, mm.
        triangles: (m, 3) vertex indices (any orientation).
        cell_tags: (m,) SAC / PARENT_VESSEL per triangle.
        neck_normal: Approximate neck-plane normal pointing into the sac
            (orientation is taken from the sac side when ``None``, and the
            direction from a plane fit of the rim). Ignored without SAC
            triangles.
        outlet_order: Points (one per outlet) that fix the outlet numbering:
            outlet ``k`` is the loop whose centroid is nearest to
            ``outlet_order[k-1]``. Default: by decreasing diameter.
        name: Label stored with the anatomy.
        source: How it was made, stored with the anatomy.

    Raises:
        InputError: broken topology, a surface in several pieces, a sac that
            does not meet the vessel along one closed loop.
    """
    p = np.ascontiguousarray(points, dtype=float)
    t = np.ascontiguousarray(triangles, dtype=np.int64).copy()
    ct = np.ascontiguousarray(cell_tags, dtype=np.int32)
    if ct.shape != (len(t),):
        raise InputError(f"cell_tags must have one value per triangle ({len(t)}), got {ct.shape}")
    unknown = set(np.unique(ct).tolist()) - {tags.SAC, tags.PARENT_VESSEL}
    if unknown:
        raise InputError(f"cell tags must be SAC={tags.SAC} or PARENT_VESSEL={tags.PARENT_VESSEL}, got {sorted(unknown)}")
    check_surface(p, t, what=name, require_consistent_orientation=False)
    t, _ = orient_outward(p, t, what=name)
    if len(np.unique(triangle_components(t))) != 1:
        raise InputError(f"{name}: the surface has several separate pieces; keep the connected vessel tree only")
    loops = boundary_loops(t)
    check_surface(p, t, what=name)

    # outlets, numbered
    if outlet_order is None:
        diam = [make_outlet(p, lp, 101).diameter_mm for lp in loops]
        order = [int(i) for i in np.argsort(-np.asarray(diam), kind="stable")]
    else:
        if len(outlet_order) != len(loops):
            raise InputError(f"{name}: {len(loops)} open ends found, {len(outlet_order)} outlet positions given")
        cen = np.array([p[lp].mean(axis=0) for lp in loops])
        order = [int(np.argmin(np.linalg.norm(cen - np.asarray(q, float), axis=1))) for q in outlet_order]
        if len(set(order)) != len(order):
            raise InputError(f"{name}: outlet positions do not match the open ends one to one")
    outlets = tuple(make_outlet(p, loops[i], tags.outlet_tag(k + 1)) for k, i in enumerate(order))

    neck = None
    if np.any(ct == tags.SAC):
        rims = interface_loops(t, ct, tags.SAC, tags.PARENT_VESSEL)
        if len(rims) != 1:
            raise InputError(
                f"{name}: the sac must meet the parent vessel along exactly one closed loop, found {len(rims)}"
            )
        neck = make_neck(p, t, ct, rims[0], normal=neck_normal)
        sac_open = [lp for lp in boundary_loops(t[ct == tags.SAC]) if len(lp)]
        if len(sac_open) != 1:
            raise InputError(f"{name}: the sac has open ends other than the neck; it must be a closed cap")
    return Anatomy(points=p, triangles=t, cell_tags=ct, outlets=outlets, neck=neck, name=name, source=dict(source or {}))


def make_neck(
    points: np.ndarray,
    triangles: np.ndarray,
    cell_tags: np.ndarray,
    rim: np.ndarray,
    *,
    normal: np.ndarray | None = None,
) -> Neck:
    """The :class:`Neck` from a rim loop: plane, centre, orientation and dome point."""
    p = points
    sac_vertices = np.unique(triangles[cell_tags == tags.SAC])
    rim_p = p[rim]
    if normal is None:
        q = rim_p - rim_p.mean(axis=0)
        n = np.linalg.svd(q, full_matrices=False)[2][-1]
    else:
        n = _unit(normal, "the neck normal")
    c0 = rim_p.mean(axis=0)
    if np.dot(p[sac_vertices].mean(axis=0) - c0, n) < 0:
        n = -n
    if np.dot(loop_vector_area(rim_p), n) < 0:
        rim = rim[::-1]
    rim = np.roll(rim, -int(np.argmin(rim)))  # deterministic start (keeps the orientation)
    center = loop_centroid(p[rim], n)
    height = (p[sac_vertices] - center) @ n
    dome = p[sac_vertices[int(np.argmax(height))]]
    return Neck(rim_vertices=np.asarray(rim, dtype=np.int64), center=center, normal=n, dome_point=dome.copy())


# ---------------------------------------------------------------------------
# folder format
# ---------------------------------------------------------------------------


def anatomy_to_dict(anatomy: Anatomy) -> dict[str, Any]:
    """The JSON document of ``anatomy.json`` (everything but the triangles)."""
    neck = None
    if anatomy.neck is not None:
        n = anatomy.neck
        neck = {
            "rim_vertices": n.rim_vertices.tolist(),
            "rim_points": anatomy.points[n.rim_vertices].tolist(),
            "center": n.center.tolist(),
            "normal": n.normal.tolist(),
            "dome_point": n.dome_point.tolist(),
        }
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "units": "mm",
        "name": anatomy.name,
        "source": anatomy.source,
        "surface": WALL_VTP,
        "tags": {"sac": tags.SAC, "parent_vessel": tags.PARENT_VESSEL, "outlet_base": tags.OUTLET_BASE},
        "outlets": [
            {
                "tag": o.tag,
                "vertices": o.vertices.tolist(),
                "center": o.center.tolist(),
                "normal": o.normal.tolist(),
                "diameter_mm": o.diameter_mm,
            }
            for o in anatomy.outlets
        ],
        "neck": neck,
        "summary": anatomy.summary(),
    }


def save_anatomy(anatomy: Anatomy, folder: str | Path) -> list[Path]:
    """Write ``anatomy.json`` and ``wall.vtp`` into ``folder`` (serial; call on one rank).

    The VTP file holds the triangles with the cell array ``cell_tag``; the
    JSON holds the outlets, the neck, the source and the summary. Each file is
    written atomically.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    vtp = folder / WALL_VTP
    write_surface(vtp, anatomy.points, anatomy.triangles, cell_data={"cell_tag": anatomy.cell_tags})
    js = folder / ANATOMY_JSON
    atomic_write_json(js, anatomy_to_dict(anatomy))
    return [js, vtp]


def load_anatomy(folder: str | Path, *, comm=None) -> Anatomy:
    """Read a folder written by :func:`save_anatomy` (or ``contour-fenicsx anatomy``).

    With ``comm``, rank 0 reads and the anatomy is broadcast to every rank.

    Raises:
        InputError: missing files, another format or version, data that do
            not agree with each other.
    """
    if comm is not None and comm.size > 1:
        return on_rank0(comm, lambda: load_anatomy(folder))
    folder = Path(folder)
    js = folder / ANATOMY_JSON
    if not js.is_file():
        raise InputError(f"{folder} is not an anatomy folder: {ANATOMY_JSON} is missing (write one with `contour-fenicsx anatomy --out DIR`)")
    try:
        doc = json.loads(js.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read {js}: {exc}") from None
    if doc.get("format") != FORMAT_NAME or doc.get("version") != FORMAT_VERSION:
        raise InputError(
            f"{js} is not a {FORMAT_NAME} v{FORMAT_VERSION} file (format {doc.get('format')!r}, "
            f"version {doc.get('version')!r}); regenerate it with `contour-fenicsx anatomy`"
        )
    if doc.get("units") != "mm":
        raise InputError(f"{js}: units must be mm, got {doc.get('units')!r}")
    points, triangles, cdata = read_vtp_with_cell_data(folder / doc.get("surface", WALL_VTP), "cell_tag")
    outlets = tuple(
        Outlet(
            tag=int(o["tag"]),
            vertices=np.asarray(o["vertices"], dtype=np.int64),
            center=np.asarray(o["center"], dtype=float),
            normal=np.asarray(o["normal"], dtype=float),
            diameter_mm=float(o["diameter_mm"]),
        )
        for o in doc["outlets"]
    )
    neck = None
    if doc.get("neck") is not None:
        n = doc["neck"]
        neck = Neck(
            rim_vertices=np.asarray(n["rim_vertices"], dtype=np.int64),
            center=np.asarray(n["center"], dtype=float),
            normal=np.asarray(n["normal"], dtype=float),
            dome_point=np.asarray(n["dome_point"], dtype=float),
        )
    a = Anatomy(
        points=points,
        triangles=triangles,
        cell_tags=cdata.astype(np.int32),
        outlets=outlets,
        neck=neck,
        name=str(doc.get("name", folder.name)),
        source=dict(doc.get("source") or {}),
    )
    validate_anatomy(a, what=str(folder))
    return a


def validate_anatomy(anatomy: Anatomy, *, what: str = "anatomy") -> None:
    """Check that tags, outlets and neck agree with the triangles; InputError otherwise."""
    a = anatomy
    check_surface(a.points, a.triangles, what=what)
    if a.cell_tags.shape != (len(a.triangles),):
        raise InputError(f"{what}: one cell tag per triangle expected")
    loops = boundary_loops(a.triangles)
    have = sorted(tuple(sorted(lp.tolist())) for lp in loops)
    given = sorted(tuple(sorted(o.vertices.tolist())) for o in a.outlets)
    if have != given:
        raise InputError(f"{what}: the outlets do not match the open ends of the surface")
    if [o.tag for o in a.outlets] != [tags.outlet_tag(k + 1) for k in range(len(a.outlets))]:
        raise InputError(f"{what}: outlet tags must be 101, 102, ... in order")
    has_sac = bool(np.any(a.cell_tags == tags.SAC))
    if (a.neck is None) == has_sac:
        raise InputError(f"{what}: a neck must be given exactly when there are sac triangles")
    if a.neck is not None:
        rims = interface_loops(a.triangles, a.cell_tags, tags.SAC, tags.PARENT_VESSEL)
        if len(rims) != 1 or sorted(rims[0].tolist()) != sorted(a.neck.rim_vertices.tolist()):
            raise InputError(f"{what}: the neck rim is not the loop between sac and vessel triangles")


# ---------------------------------------------------------------------------
# one rank builds, every rank gets it
# ---------------------------------------------------------------------------


def on_rank0[T](comm, build: Callable[[], T]) -> T:
    """Run ``build()`` on rank 0 and broadcast its result (just run it without ``comm`` or on one rank).

    If it fails, every rank raises (an InputError stays an InputError), so
    that no rank waits forever for the others.
    """
    if comm is None or comm.size == 1:
        return build()
    result, error = None, None
    if comm.rank == 0:
        try:
            result = build()
        except Exception as exc:
            comm.bcast((None, (isinstance(exc, InputError), str(exc))), root=0)
            raise
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        is_input, message = error
        raise (InputError if is_input else RuntimeError)(f"on rank 0: {message}" if not is_input else message)
    return result
