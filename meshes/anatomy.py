"""Patient-like aneurysm anatomies built with gmsh (OpenCASCADE), deterministic.

Three phenotypes after the paper's cases, sized for the 7 mm device (units mm):

* **Case I** (:class:`CaseIParameters`): sidewall aneurysm on the outer bend of
  a curved internal-carotid-like parent vessel (a torus segment), the sac a
  sphere tilted downstream, blended into the vessel by a fillet.
* **Case II** (:class:`CaseIIParameters`): terminal (basilar-tip-like)
  aneurysm: a parent vessel ending in two daughter branches (T-shaped
  bifurcation, smoothed by a junction ball and fillets), the sac on the tip.
* **Case III** (:class:`CaseIIIParameters`): wide-neck irregular dome: a
  tilted ellipsoidal sac with a bleb (lobulation) on the dome, on a gently
  curved vessel, blended by fillets.

And the one sphere-on-tube, :func:`generate_sphere_on_tube`: by default a
sphere on the end of a tube (circular neck of the tube's radius, closed-form
area and volume, :func:`sphere_on_tube_reference`); with ``sidewall=True``
a sphere fused on the side of a straight tube, the sidewall stand-in of the
wall verification and benchmarks (:func:`contour_fenicsx.wall.surfaces.sphere_on_tube`).

Construction: the vessel and the sac are OCC solids, fused and filleted; the
solid is split by the neck plane (fragment with a half-space box), so that
the neck rim is an edge of the model and therefore a chain of mesh edges; the
wall faces are meshed with a uniform target edge length (Frontal-Delaunay),
the sac faces tagged SAC, the others PARENT_VESSEL. The mesh depends only on
the parameters (one gmsh thread): the same call gives the same mesh.
Generated cases are cached in the user cache folder (see :func:`cache_dir`),
keyed by the parameters, the edge length, the gmsh version and a digest of
the generating code, so a cached mesh is never stale.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contour_fenicsx import geometry, tags
from contour_fenicsx.errors import InputError, require_positive
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes import anatomy_data, gmsh_session, surface_checks
from contour_fenicsx.meshes.anatomy_data import FORMAT_VERSION, Anatomy, assemble_anatomy, load_anatomy, save_anatomy
from contour_fenicsx.meshes.gmsh_session import gmsh_model, occ_surface_arrays, set_uniform_size

log = get_logger(__name__)

#: Default target edge length of the generated walls, mm.
DEFAULT_EDGE_LENGTH_MM = 0.5


@dataclass(frozen=True)
class CaseIParameters:
    """Case I: sidewall aneurysm on a curved internal-carotid-like vessel (mm, degrees).

    The parent vessel is a torus segment (centreline radius
    ``bend_radius_mm``, ``bend_angle_deg`` of arc, lumen diameter
    ``vessel_diameter_mm``) in the x-y plane, bending around the origin with
    its outer wall apex on the +y axis. The sac is a sphere of diameter
    ``sac_diameter_mm`` on the outer bend, its axis tilted downstream by
    ``sac_tilt_deg``, placed so that the neck plane (tangent to the outer
    wall at the apex, normal +y) cuts it in a circle of diameter
    ``neck_diameter_mm`` (before blending); the sphere-vessel junction is
    rounded with ``fillet_radius_mm``.
    """

    vessel_diameter_mm: float = 3.6
    bend_radius_mm: float = 9.0
    bend_angle_deg: float = 120.0
    sac_diameter_mm: float = 7.2
    neck_diameter_mm: float = 4.6
    sac_tilt_deg: float = 15.0
    fillet_radius_mm: float = 1.0


@dataclass(frozen=True)
class CaseIIParameters:
    """Case II: basilar-tip-like terminal aneurysm (mm).

    The parent vessel runs along +z and ends at the origin in a junction ball
    of its own radius; two daughter branches leave the tip along -x and +x
    (a T-shaped bifurcation). The sac is a sphere on the tip whose cut by the
    neck plane ``z = daughter_diameter_mm/2 + neck_clearance_mm`` (normal
    +z) is a circle of diameter ``neck_diameter_mm`` (before blending). All
    junctions are rounded with ``fillet_radius_mm``.
    """

    parent_diameter_mm: float = 3.2
    parent_length_mm: float = 7.0
    daughter_diameter_mm: float = 2.6
    daughter_length_mm: float = 7.0
    sac_diameter_mm: float = 7.4
    neck_diameter_mm: float = 5.0
    neck_clearance_mm: float = 0.4
    fillet_radius_mm: float = 0.6


@dataclass(frozen=True)
class CaseIIIParameters:
    """Case III: wide-neck irregular dome with a bleb (mm, degrees).

    A gently curved vessel (torus segment as in Case I) carries an
    ellipsoidal sac (semi-axes ``sac_semi_axes_mm``: along the vessel,
    across it, along the sac axis) tilted downstream by ``sac_tilt_deg`` and
    placed so that the neck plane (tangent to the outer wall apex, normal +y)
    cuts it ``neck_width_mm`` wide along the vessel. A spherical bleb of
    radius ``bleb_radius_mm`` sits on the dome, ``bleb_polar_deg`` off the
    sac axis; fillets ``fillet_radius_mm`` (sac-vessel) and
    ``bleb_fillet_radius_mm`` (bleb-dome).
    """

    vessel_diameter_mm: float = 3.2
    bend_radius_mm: float = 14.0
    bend_angle_deg: float = 76.0
    sac_semi_axes_mm: tuple[float, float, float] = (4.3, 3.6, 3.4)
    neck_width_mm: float = 5.6
    sac_tilt_deg: float = 18.0
    bleb_radius_mm: float = 1.4
    bleb_polar_deg: float = 38.0
    bleb_azimuth_deg: float = 60.0
    fillet_radius_mm: float = 0.9
    bleb_fillet_radius_mm: float = 0.4


#: The parameters of one of the bundled cases.
CaseParameters = CaseIParameters | CaseIIParameters | CaseIIIParameters

CASES: dict[str, type[CaseParameters]] = {"I": CaseIParameters, "II": CaseIIParameters, "III": CaseIIIParameters}


# ---------------------------------------------------------------------------
# OCC helpers
# ---------------------------------------------------------------------------


def _rotation_z_to(n: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis and angle of the rotation taking +z to the unit vector ``n``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(z, n))
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0]), (0.0 if c > 0 else math.pi)
    return axis / s, math.atan2(s, c)


def _half_space_box(occ, point: np.ndarray, normal: np.ndarray, size: float) -> int:
    """An OCC box filling the side ``(x - point) . normal > 0`` within ``size`` of ``point``."""
    b = occ.addBox(-size, -size, 0.0, 2 * size, 2 * size, 2 * size)
    axis, angle = _rotation_z_to(normal)
    if angle != 0.0:
        occ.rotate([(3, b)], 0, 0, 0, *axis, angle)
    occ.translate([(3, b)], *point)
    return b


# analytic distance-like functions of the primitives (zero on their surface);
# used to tell which faces of a fused solid lie on which primitive


def _sphere_fn(c, r):
    c = np.asarray(c, float)
    return lambda x: abs(np.linalg.norm(x - c) - r)


def _cylinder_fn(p0, axis, r):
    p0, a = np.asarray(p0, float), np.asarray(axis, float) / np.linalg.norm(axis)
    return lambda x: abs(np.linalg.norm((x - p0) - np.dot(x - p0, a) * a) - r)


def _ellipsoid_fn(c, rot, semi):
    """Ellipsoid with centre c, local axes the columns of rot, semi-axes semi."""
    c, rot, semi = np.asarray(c, float), np.asarray(rot, float), np.asarray(semi, float)

    def f(x):
        q = rot.T @ (np.asarray(x, float) - c)
        return abs(math.sqrt(float(np.sum((q / semi) ** 2))) - 1.0) * float(semi.min())

    return f


def _face_point(gmsh, f: int) -> np.ndarray:
    """A point of face ``f``'s underlying surface (parametric midpoint)."""
    lo, hi = gmsh.model.getParametrizationBounds(2, f)
    uv = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])]
    return np.asarray(gmsh.model.getValue(2, f, uv), float)


def _volume_faces(gmsh, vol: int) -> list[int]:
    return sorted(abs(t) for d, t in gmsh.model.getBoundary([(3, vol)], combined=False, oriented=False) if d == 2)


def _fuse_and_fillet(gmsh, base: int, part: int, on_part, radius: float, tol: float) -> int:
    """Fuse solid ``part`` onto solid ``base`` and round the junction.

    The junction curves are those between a face lying on the part's
    primitive (``on_part(x) < tol`` at a point of the face) and a face that
    does not, other than the planar end caps (the only planar faces of these
    constructions). Returns the new volume tag.
    """
    occ = gmsh.model.occ
    fused, _ = occ.fuse([(3, base)], [(3, part)])
    occ.synchronize()
    if len(fused) != 1:
        raise RuntimeError(f"anatomy generator: fusion gave {len(fused)} solids, expected one")
    vol = fused[0][1]
    if radius <= 0:
        return vol
    faces = _volume_faces(gmsh, vol)
    part_faces = {f for f in faces if on_part(_face_point(gmsh, f)) < tol}
    planar = {f for f in faces if gmsh.model.getType(2, f) == "Plane"}
    curves = set()
    for f in part_faces:
        for _, c in gmsh.model.getBoundary([(2, f)], combined=False, oriented=False):
            up, _ = gmsh.model.getAdjacencies(1, abs(c))
            if any(int(g) not in part_faces for g in up) and not any(int(g) in planar for g in up):
                curves.add(abs(c))
    if not curves:
        raise RuntimeError("anatomy generator: no junction curve found to round")
    out = occ.fillet([vol], sorted(curves), [radius], removeVolume=True)
    occ.synchronize()
    if len(out) != 1:
        raise RuntimeError(f"anatomy generator: rounding the junction with radius {radius} mm failed")
    return out[0][1]


# ---------------------------------------------------------------------------
# split by the neck plane, mesh, extract
# ---------------------------------------------------------------------------


def _mesh_wall(
    gmsh,
    vol: int,
    *,
    neck_point: np.ndarray,
    neck_normal: np.ndarray,
    outlet_points: list[np.ndarray],
    h: float,
    name: str,
    source: dict,
) -> Anatomy:
    """Split solid ``vol`` by the neck plane, mesh its wall faces, return the Anatomy."""
    occ = gmsh.model.occ
    occ.synchronize()
    bb = np.array(gmsh.model.getBoundingBox(3, vol))
    size = 2.0 * float(np.linalg.norm(bb[3:] - bb[:3]))
    box = _half_space_box(occ, neck_point, neck_normal, size)
    _, fmap = occ.fragment([(3, vol)], [(3, box)])
    occ.synchronize()
    solid = {t for _, t in fmap[0]}
    boxed = {t for _, t in fmap[1]}
    sac_vols, vessel_vols = solid & boxed, solid - boxed
    if len(sac_vols) != 1 or len(vessel_vols) != 1:
        raise RuntimeError(
            f"anatomy generator: the neck plane splits the solid into {len(sac_vols)} sac and "
            f"{len(vessel_vols)} vessel pieces, expected one each"
        )
    sac_faces = set(_volume_faces(gmsh, sac_vols.pop()))
    vessel_faces = set(_volume_faces(gmsh, vessel_vols.pop()))
    neck_faces = sac_faces & vessel_faces
    sac_faces -= neck_faces
    vessel_faces -= neck_faces
    caps = set()
    for f in vessel_faces:
        if gmsh.model.getType(2, f) == "Plane":
            c = np.asarray(occ.getCenterOfMass(2, f))
            if min(np.linalg.norm(c - q) for q in outlet_points) < 1e-3 * size:
                caps.add(f)
    if len(caps) != len(outlet_points):
        raise RuntimeError(f"anatomy generator: found {len(caps)} outlet caps, expected {len(outlet_points)}")
    vessel_faces -= caps
    wall = sac_faces | vessel_faces
    # keep only the wall faces (and what bounds them)
    occ.remove([(3, t) for _, t in gmsh.model.getEntities(3)], recursive=False)
    occ.remove([(2, t) for _, t in gmsh.model.getEntities(2) if t not in wall], recursive=False)
    occ.synchronize()
    keep_curves = {abs(c) for _, c in gmsh.model.getBoundary([(2, f) for f in wall], combined=False, oriented=False)}
    occ.remove([(1, t) for _, t in gmsh.model.getEntities(1) if t not in keep_curves], recursive=False)
    occ.synchronize()
    keep_points = {abs(p) for _, p in gmsh.model.getBoundary([(1, c) for c in keep_curves], combined=False, oriented=False)}
    occ.remove([(0, t) for _, t in gmsh.model.getEntities(0) if t not in keep_points], recursive=False)
    occ.synchronize()
    set_uniform_size(gmsh, h)
    gmsh.model.mesh.generate(2)

    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = np.asarray(coords, float).reshape(-1, 3)
    node_tags = np.asarray(node_tags, np.int64)
    tris, ctags = [], []
    for f in sorted(wall):
        _, nt = gmsh.model.mesh.getElementsByType(2, f)
        t = np.asarray(nt, np.int64).reshape(-1, 3)
        tris.append(t)
        ctags.append(np.full(len(t), tags.SAC if f in sac_faces else tags.PARENT_VESSEL, np.int32))
    tri = np.concatenate(tris)
    used = np.unique(tri)
    order = np.argsort(node_tags)
    rows = order[np.searchsorted(node_tags[order], used)]
    points = coords[rows]
    tri = np.searchsorted(used, tri)
    return assemble_anatomy(
        points, tri, np.concatenate(ctags), neck_normal=neck_normal, outlet_order=outlet_points,
        name=name, source=source,
    )


# ---------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------


def _torus_vessel(occ, bend_radius: float, radius: float, angle_deg: float):
    """A torus segment around +z centred on the +y axis; returns (tag, (proximal, distal) end centres)."""
    ang = math.radians(angle_deg)
    tor = occ.addTorus(0, 0, 0, bend_radius, radius, angle=ang)
    occ.rotate([(3, tor)], 0, 0, 0, 0, 0, 1, math.pi / 2 - ang / 2)
    a0, a1 = math.pi / 2 - ang / 2, math.pi / 2 + ang / 2
    ends = [np.array([bend_radius * math.cos(a), bend_radius * math.sin(a), 0.0]) for a in (a0, a1)]
    return tor, ends


#: Parameters that may be zero or negative (angles of direction); all others must be > 0.
_SIGNED = {"sac_tilt_deg", "bleb_azimuth_deg"}


def check_parameters(case: str, p: CaseParameters) -> None:
    """Refuse parameters that cannot build the case (InputError naming the parameter)."""
    if case not in CASES:
        raise InputError(f"unknown anatomy case {case!r}; choose one of {', '.join(CASES)}")
    if not isinstance(p, CASES[case]):
        raise InputError(f"case {case} takes {CASES[case].__name__}, got {type(p).__name__}")
    for k, v in dataclasses.asdict(p).items():
        for x in (v if isinstance(v, (tuple, list)) else (v,)):
            if k in _SIGNED:
                if not math.isfinite(float(x)):
                    raise InputError(f"{k} must be a finite number, got {x!r}")
            else:
                require_positive(k, x, unit="deg" if k.endswith("_deg") else "mm")
    # (p is an instance of CASES[case]: the case and the type agree)
    if isinstance(p, (CaseIParameters, CaseIIParameters)) and not p.neck_diameter_mm < p.sac_diameter_mm:
        raise InputError("neck_diameter_mm must be smaller than sac_diameter_mm")
    if isinstance(p, (CaseIParameters, CaseIIIParameters)):
        if not p.bend_radius_mm > p.vessel_diameter_mm:
            raise InputError("bend_radius_mm must exceed vessel_diameter_mm")
        if not p.bend_angle_deg < 300:
            raise InputError("bend_angle_deg must lie in (0, 300)")
        if not abs(p.sac_tilt_deg) < 60:
            raise InputError("sac_tilt_deg must lie in (-60, 60)")
    if isinstance(p, CaseIIParameters) and not p.daughter_diameter_mm <= p.parent_diameter_mm:
        raise InputError("daughter_diameter_mm must not exceed parent_diameter_mm")


def _build_case_i(gmsh, p: CaseIParameters, h: float, name: str, source: dict):
    occ = gmsh.model.occ
    rv, Rb, Rs = p.vessel_diameter_mm / 2, p.bend_radius_mm, p.sac_diameter_mm / 2
    tor, ends = _torus_vessel(occ, Rb, rv, p.bend_angle_deg)
    apex = np.array([0.0, Rb + rv, 0.0])
    t = math.radians(p.sac_tilt_deg)
    axis = np.array([-math.sin(t), math.cos(t), 0.0])  # tilted downstream (flow runs towards -x at the apex)
    s = math.sqrt(Rs**2 - (p.neck_diameter_mm / 2) ** 2) / math.cos(t)
    c = apex + s * axis
    sph = occ.addSphere(*c, Rs)
    occ.rotate([(3, sph)], *c, 1, 0, 0, math.pi / 2)  # sphere poles off the neck and dome
    vol = _fuse_and_fillet(gmsh, tor, sph, _sphere_fn(c, Rs), p.fillet_radius_mm, 1e-6 * Rs)
    return _mesh_wall(gmsh, vol, neck_point=apex, neck_normal=np.array([0.0, 1.0, 0.0]),
                      outlet_points=ends, h=h, name=name, source=source)


def _build_case_ii(gmsh, p: CaseIIParameters, h: float, name: str, source: dict):
    rp, rd, Rs = p.parent_diameter_mm / 2, p.daughter_diameter_mm / 2, p.sac_diameter_mm / 2
    zn = rd + p.neck_clearance_mm
    occ = gmsh.model.occ
    parent = occ.addCylinder(0, 0, -p.parent_length_mm, 0, 0, p.parent_length_mm, rp)
    ball = occ.addSphere(0, 0, 0, rp)
    base, _ = occ.fuse([(3, parent)], [(3, ball)])
    daughters = occ.addCylinder(-p.daughter_length_mm, 0, 0, 2 * p.daughter_length_mm, 0, 0, rd)
    tol = 1e-6 * rp
    vol = _fuse_and_fillet(gmsh, base[0][1], daughters, _cylinder_fn((0, 0, 0), (1, 0, 0), rd), p.fillet_radius_mm, tol)
    c = np.array([0.0, 0.0, zn + math.sqrt(Rs**2 - (p.neck_diameter_mm / 2) ** 2)])
    sph = occ.addSphere(*c, Rs)
    occ.rotate([(3, sph)], *c, 1, 0, 0, math.pi / 2)
    vol = _fuse_and_fillet(gmsh, vol, sph, _sphere_fn(c, Rs), p.fillet_radius_mm, tol)
    ends = [np.array([0.0, 0.0, -p.parent_length_mm]), np.array([-p.daughter_length_mm, 0.0, 0.0]),
            np.array([p.daughter_length_mm, 0.0, 0.0])]
    return _mesh_wall(gmsh, vol, neck_point=np.array([0.0, 0.0, zn]), neck_normal=np.array([0.0, 0.0, 1.0]),
                      outlet_points=ends, h=h, name=name, source=source)


def _ellipsoid_offset_for_chord(semi, rot, axis, apex, chord: float) -> float:
    """Distance s along ``axis`` from ``apex`` of the ellipsoid centre for a chord of length ``chord``.

    The chord is the cut of the ellipsoid by the line {apex + x e_x}.
    """
    ex = np.array([1.0, 0.0, 0.0])

    def chord_of(s):
        c = apex + s * axis
        # points apex + x ex: q(x) = rot^T (apex - c) + x rot^T ex
        q0 = rot.T @ (apex - c) / semi
        q1 = rot.T @ ex / semi
        A, B, C = q1 @ q1, 2 * q0 @ q1, q0 @ q0 - 1
        disc = B * B - 4 * A * C
        return math.sqrt(disc) / A if disc > 0 else 0.0

    lo, hi = 0.0, float(max(semi))
    if chord_of(lo) < chord:
        raise InputError("neck_width_mm is wider than the sac allows; enlarge sac_semi_axes_mm")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chord_of(mid) > chord else (lo, mid)
    return 0.5 * (lo + hi)


def _build_case_iii(gmsh, p: CaseIIIParameters, h: float, name: str, source: dict):
    occ = gmsh.model.occ
    rv, Rb = p.vessel_diameter_mm / 2, p.bend_radius_mm
    tor, ends = _torus_vessel(occ, Rb, rv, p.bend_angle_deg)
    apex = np.array([0.0, Rb + rv, 0.0])
    t = math.radians(p.sac_tilt_deg)
    axis = np.array([-math.sin(t), math.cos(t), 0.0])
    # local axes: along the vessel (x tilted), along the sac axis, across the vessel (z)
    rot = np.column_stack([np.array([math.cos(t), math.sin(t), 0.0]), axis, np.array([0.0, 0.0, 1.0])])
    ax, ay_across, ay_axis = p.sac_semi_axes_mm
    semi = np.array([ax, ay_axis, ay_across])
    s = _ellipsoid_offset_for_chord(semi, rot, axis, apex, p.neck_width_mm)
    c = apex + s * axis
    ell = occ.addSphere(0, 0, 0, 1.0)
    occ.rotate([(3, ell)], 0, 0, 0, 1, 0, 0, math.pi / 2)
    occ.dilate([(3, ell)], 0, 0, 0, *semi)
    occ.rotate([(3, ell)], 0, 0, 0, 0, 0, 1, t)
    occ.translate([(3, ell)], *c)
    tol = 1e-5 * rv
    vol = _fuse_and_fillet(gmsh, tor, ell, _ellipsoid_fn(c, rot, semi), p.fillet_radius_mm, tol)
    # the bleb: on the dome, bleb_polar_deg off the sac axis
    th, ph = math.radians(p.bleb_polar_deg), math.radians(p.bleb_azimuth_deg)
    u = np.array([math.sin(th) * math.cos(ph), math.cos(th), math.sin(th) * math.sin(ph)])  # local (x, axis, z)
    lam = 1.0 / math.sqrt(float(np.sum((u / semi) ** 2)))
    q = lam * u
    nq = q / semi**2
    nq /= np.linalg.norm(nq)
    P, nP = c + rot @ q, rot @ nq
    rb = p.bleb_radius_mm
    cb = P + 0.3 * rb * nP
    bleb = occ.addSphere(*cb, rb)
    vol = _fuse_and_fillet(gmsh, vol, bleb, _sphere_fn(cb, rb), p.bleb_fillet_radius_mm, tol)
    return _mesh_wall(gmsh, vol, neck_point=apex, neck_normal=np.array([0.0, 1.0, 0.0]),
                      outlet_points=ends, h=h, name=name, source=source)


_BUILDERS: dict[str, Callable[..., Anatomy]] = {"I": _build_case_i, "II": _build_case_ii, "III": _build_case_iii}


def build_case(case: str, *, edge_length_mm: float = DEFAULT_EDGE_LENGTH_MM, parameters=None) -> Anatomy:
    """Generate a bundled case with gmsh (no cache). See :func:`generate_case`."""
    p = parameters if parameters is not None else CASES.get(case, CaseIParameters)()
    check_parameters(case, p)
    require_positive("edge_length_mm", edge_length_mm, unit="mm")
    h = float(edge_length_mm)
    source = {"generator": f"case {case}", "parameters": dataclasses.asdict(p), "edge_length_mm": h}
    with gmsh_model(f"case-{case}") as gmsh:
        try:
            return _BUILDERS[case](gmsh, p, h, f"case-{case}", source)
        except InputError:
            raise
        except Exception as exc:  # OCC refuses (a fillet too large, parts that do not meet, ...)
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(
                f"case {case}: gmsh could not build the geometry with these parameters ({msg}); "
                "change them (smaller fillet radii, a sac that meets the vessel) or go back to the defaults"
            ) from None


def generate_sphere_on_tube(
    *,
    tube_radius_mm: float = 1.5,
    tube_length_mm: float = 5.0,
    sphere_radius_mm: float = 3.0,
    edge_length_mm: float = 0.4,
    sidewall: bool = False,
    neck_offset_mm: float | None = None,
) -> Anatomy:
    """The sphere-on-tube test geometry: a sphere on the end (default) or on the side of a tube.

    End (``sidewall=False``, see :func:`sphere_on_tube_reference`): the tube
    runs along +z from the origin (its open end, outlet 101) to ``z = L``;
    the sphere's centre lies on the axis at ``L + sqrt(R^2 - a^2)`` so that
    it meets the tube exactly at ``z = L``: the neck is the circle of radius
    ``a`` there (neck plane ``z = L``, normal +z), with a sharp edge; meshed
    like the bundled cases (uniform edge length).

    Side (``sidewall=True``, a sidewall-aneurysm stand-in): the tube runs
    along x from ``-L/2`` (outlet 101) to ``L/2`` (outlet 102), the sphere's
    centre sits at height ``neck_offset_mm`` above the axis (default: so that
    the neck is about 0.65 of the sac diameter wide), the rim is the sharp
    intersection curve; meshed as the wall verification surfaces are (edge
    lengths between ``h/2`` and ``h``).

    Args:
        tube_radius_mm: Tube radius ``a``.
        tube_length_mm: Tube length ``L``.
        sphere_radius_mm: Sphere radius ``R``.
        edge_length_mm: Target edge length ``h``.
        sidewall: Sphere on the side instead of the end.
        neck_offset_mm: Height of the sphere's centre above the tube axis
            (sidewall only).
    """
    a, L, R, h = tube_radius_mm, tube_length_mm, sphere_radius_mm, edge_length_mm
    for k, v in (("tube_radius_mm", a), ("tube_length_mm", L), ("sphere_radius_mm", R), ("edge_length_mm", h)):
        require_positive(k, v, unit="mm")
    if sidewall:
        return _sidewall_sphere_on_tube(a, L, R, h, neck_offset_mm)
    if not R > a:
        raise InputError("sphere_radius_mm must exceed tube_radius_mm")
    s = math.sqrt(R * R - a * a)
    source = {"generator": "sphere-on-tube", "tube_radius_mm": a, "tube_length_mm": L,
              "sphere_radius_mm": R, "edge_length_mm": h}
    with gmsh_model("sphere-on-tube") as gmsh:
        occ = gmsh.model.occ
        tube = occ.addCylinder(0, 0, 0, 0, 0, L, a)
        sph = occ.addSphere(0, 0, L + s, R)
        occ.rotate([(3, sph)], 0, 0, L + s, 1, 0, 0, math.pi / 2)
        vol = _fuse_and_fillet(gmsh, tube, sph, _sphere_fn((0, 0, L + s), R), 0.0, 0.0)
        return _mesh_wall(gmsh, vol, neck_point=np.array([0.0, 0.0, L]), neck_normal=np.array([0.0, 0.0, 1.0]),
                          outlet_points=[np.zeros(3)], h=h, name="sphere-on-tube", source=source)


def _sidewall_sphere_on_tube(vessel_radius: float, vessel_length: float, sac_radius: float, h: float,
                             neck_offset: float | None) -> Anatomy:
    """The ``sidewall=True`` branch of :func:`generate_sphere_on_tube`."""
    if neck_offset is None:
        a = 0.65 * sac_radius
        neck_offset = float(np.sqrt(sac_radius**2 - a**2) + np.sqrt(max(vessel_radius**2 - a**2, 0.0)))
        neck_offset = max(neck_offset, vessel_radius + 0.3 * sac_radius)
    offset = float(neck_offset)

    def build(gmsh) -> tuple[dict[int, list[int]], dict[int, list[int]]]:
        occ = gmsh.model.occ
        cyl = occ.addCylinder(-vessel_length / 2, 0, 0, vessel_length, 0, 0, vessel_radius)
        sph = occ.addSphere(0, 0, offset, sac_radius)
        out, _ = occ.fuse([(3, cyl)], [(3, sph)])
        occ.synchronize()
        faces = gmsh.model.getBoundary(out, oriented=False)
        sac, vessel, caps = [], [], []
        for d, t in faces:
            bb = gmsh.model.getBoundingBox(d, t)
            if bb[3] - bb[0] < 1e-6 * vessel_length:
                caps.append(t)
            elif bb[5] > vessel_radius * (1 + 1e-6):
                sac.append(t)
            else:
                vessel.append(t)
        occ.remove([(2, t) for t in caps])
        occ.remove(out)
        occ.synchronize()
        outlets: dict[int, list[int]] = {1: [], 2: []}
        for d, t in gmsh.model.getEntities(1):
            bb = gmsh.model.getBoundingBox(1, t)
            if bb[3] - bb[0] < 1e-6 * vessel_length:
                outlets[1 if bb[0] < 0 else 2].append(t)
        return {tags.SAC: sac, tags.PARENT_VESSEL: vessel}, {tags.outlet_tag(1): outlets[1],
                                                           tags.outlet_tag(2): outlets[2]}

    pts, tri, cvals, _, _ = occ_surface_arrays(build, h=h)
    source = {"generator": "sphere-on-tube", "sidewall": True, "tube_radius_mm": vessel_radius,
              "tube_length_mm": vessel_length, "sphere_radius_mm": sac_radius, "neck_offset_mm": offset,
              "edge_length_mm": h}
    ends = [np.array([-vessel_length / 2, 0.0, 0.0]), np.array([vessel_length / 2, 0.0, 0.0])]
    return assemble_anatomy(pts, tri, cvals, outlet_order=ends, name="sphere-on-tube-sidewall", source=source)


def sphere_on_tube_reference(*, tube_radius_mm: float = 1.5, tube_length_mm: float = 5.0,
                             sphere_radius_mm: float = 3.0) -> dict[str, float]:
    """Closed-form figures of :func:`generate_sphere_on_tube` (mm, mm^2, mm^3).

    With ``s = sqrt(R^2 - a^2)`` and cap height ``k = R + s``: sac area
    ``2 pi R k``, sac volume ``pi k^2 (3R - k) / 3``, tube area ``2 pi a L``,
    lumen volume ``pi a^2 L`` + sac volume, rim length ``2 pi a``.
    """
    a, L, R = tube_radius_mm, tube_length_mm, sphere_radius_mm
    k = R + math.sqrt(R * R - a * a)
    sac_area = 2 * math.pi * R * k
    sac_volume = math.pi * k * k * (3 * R - k) / 3
    return {
        "area_mm2": sac_area + 2 * math.pi * a * L,
        "sac_area_mm2": sac_area,
        "sac_volume_mm3": sac_volume,
        "enclosed_volume_mm3": sac_volume + math.pi * a * a * L,
        "neck_rim_length_mm": 2 * math.pi * a,
        "dome_height_mm": k,
        "outlet_diameter_mm": 2 * a,
    }


# ---------------------------------------------------------------------------
# cache
# ---------------------------------------------------------------------------


def cache_dir() -> Path:
    """Folder of cached generated anatomies.

    ``$CONTOUR_FENICSX_CACHE/anatomy`` if set, else
    ``$XDG_CACHE_HOME/contour-fenicsx/anatomy`` (default ``~/.cache``).
    """
    root = os.environ.get("CONTOUR_FENICSX_CACHE")
    if root:
        return Path(root) / "anatomy"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "contour-fenicsx" / "anatomy"


def _code_digest() -> str:
    """Digest of the code that determines a generated anatomy."""
    hsh = hashlib.sha256()
    for mod in (__file__, anatomy_data.__file__, geometry.__file__, gmsh_session.__file__, surface_checks.__file__):
        hsh.update(Path(mod).read_bytes())
    return hsh.hexdigest()


def cache_key(case: str, parameters, edge_length_mm: float) -> str:
    """Key of a generated case: parameters, edge length, gmsh version, code digest."""
    import gmsh  # lazy: gmsh loads its C++ library, only mesh generation needs it

    doc = {
        "case": case,
        "parameters": dataclasses.asdict(parameters),
        "edge_length_mm": float(edge_length_mm),
        "gmsh": gmsh.__version__,
        "format": FORMAT_VERSION,
        "code": _code_digest(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]


def generate_case(
    case: str,
    *,
    edge_length_mm: float | None = None,
    parameters=None,
    cache: bool = True,
) -> Anatomy:
    """A bundled anatomy (``"I"``, ``"II"`` or ``"III"``) as an :class:`~contour_fenicsx.anatomy.Anatomy`.

    Serial (call it on one rank; :func:`contour_fenicsx.anatomy.get_anatomy`
    does that and broadcasts). With ``cache`` the result is read from, or
    written to, :func:`cache_dir` under :func:`cache_key`.

    Args:
        case: ``"I"``, ``"II"`` or ``"III"``.
        edge_length_mm: Target edge length (default
            :data:`DEFAULT_EDGE_LENGTH_MM`).
        parameters: A :class:`CaseIParameters` / ... instance (default: the
            documented defaults).
        cache: Use the user cache.
    """
    p = parameters if parameters is not None else CASES.get(case, CaseIParameters)()
    check_parameters(case, p)
    h = DEFAULT_EDGE_LENGTH_MM if edge_length_mm is None else edge_length_mm
    require_positive("edge_length_mm", h, unit="mm")
    h = float(h)
    if not cache:
        return build_case(case, edge_length_mm=h, parameters=p)
    try:
        folder = cache_dir() / f"case-{case}-{cache_key(case, p, h)}"
    except (OSError, RuntimeError) as exc:  # no home folder, unreadable sources: work without a cache
        log.debug("anatomy cache unavailable: %s", exc)
        return build_case(case, edge_length_mm=h, parameters=p)
    if folder.is_dir():
        try:
            return load_anatomy(folder)
        except InputError as exc:  # a damaged entry: rebuild it
            log.warning("ignoring damaged anatomy cache %s: %s", folder, exc)
    a = build_case(case, edge_length_mm=h, parameters=p)
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
        save_anatomy(a, tmp)
        try:
            os.replace(tmp, folder)
        except OSError:  # another process got there first
            shutil.rmtree(tmp, ignore_errors=True)
    except OSError as exc:
        log.debug("not caching %s: %s", folder, exc)
    return a
