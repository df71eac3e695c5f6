"""Wall meshes from triangle arrays, and the simple surfaces of the verification cases.

:func:`surface_mesh` is the one builder of a dolfinx surface mesh: it turns
(points, triangles, tags) held on one rank into a distributed mesh ready for
the shell: cells consistently oriented and outward
(:func:`contour_fenicsx.geometry.orient_outward`), ``GhostMode.shared_facet``
(needed by the bending terms on interior edges), cell tags and boundary-edge
tags. :func:`contour_fenicsx.anatomy.wall_mesh` uses it for anatomies.

The generators (flat disc, sheet, sphere, tube, sphere on a tube) are
deterministic for a given edge length (the disc and the sphere-on-tube are
meshed with gmsh). The sphere-on-tube is a stand-in of a sidewall aneurysm
for benchmarks, built by :func:`contour_fenicsx.meshes.anatomy.generate_sphere_on_tube`;
the anatomies themselves come from :mod:`contour_fenicsx.meshes`.
"""

from __future__ import annotations

from typing import NamedTuple

import basix.ufl
import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import orient_outward
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.meshes.gmsh_session import occ_surface_arrays
from contour_fenicsx.meshes.surface_checks import check_surface
from contour_fenicsx.tags import PARENT_VESSEL, SAC, outlet_tag
from contour_fenicsx.wall.mesh_checks import vertex_geometry_nodes


class SurfaceMesh(NamedTuple):
    """A distributed wall mesh and its tags (unpacks as ``mesh, cell_tags, facet_tags``)."""

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags


def surface_mesh(
    comm: MPI.Comm,
    points: np.ndarray | None,
    triangles: np.ndarray | None,
    *,
    cell_values: np.ndarray | None = None,
    edges: np.ndarray | None = None,
    edge_values: np.ndarray | None = None,
    orient: bool = True,
    normal_hint: np.ndarray | tuple[float, float, float] | None = None,
    check: bool = True,
    rank: int = 0,
    ghost_mode: str = "shared_facet",
) -> SurfaceMesh:
    """A distributed triangle mesh in 3D with facet ghosts and tags.

    Collective on ``comm``. Cells keep the vertex order given (after
    ``orient``); the input vertex and triangle numbers are
    ``mesh.geometry.input_global_indices`` and
    ``mesh.topology.original_cell_index``.

    Args:
        comm: Communicator.
        points: (n, 3) vertex coordinates (read on ``rank``; ignored elsewhere).
        triangles: (m, 3) vertex indices (read on ``rank``).
        cell_values: One tag per triangle (default :data:`SAC`).
        edges: Tagged boundary edges (k, 2) as vertex pairs.
        edge_values: Their tags (k,).
        orient: Make the triangles consistently oriented and outward (or
            along ``normal_hint``, for open sheets) before building the mesh.
        normal_hint: See :func:`contour_fenicsx.geometry.orient_outward`.
        check: Refuse a surface that cannot carry the shell
            (:func:`~contour_fenicsx.meshes.surface_checks.check_surface`);
            skip only for surfaces checked before (anatomies).
        rank: The rank that holds the arrays.
        ghost_mode: ``"shared_facet"`` (default; the bending terms on interior
            edges need it in parallel) or ``"none"``.
    """
    modes = {"shared_facet": dolfinx.mesh.GhostMode.shared_facet, "none": dolfinx.mesh.GhostMode.none}
    if ghost_mode not in modes:
        raise InputError(f"ghost_mode must be one of {sorted(modes)}, got {ghost_mode!r}")
    if comm.rank == rank:
        pts = np.asarray(points, dtype=np.float64)
        tri = np.asarray(triangles, dtype=np.int64)
        if orient:
            tri, _ = orient_outward(pts, tri, normal_hint=normal_hint, what="surface")
        if check:
            check_surface(pts, tri, what="surface")
        cv = np.full(len(tri), SAC, dtype=np.int32) if cell_values is None else np.asarray(cell_values, np.int32)
        ed = np.zeros((0, 2), dtype=np.int64) if edges is None else np.asarray(edges, dtype=np.int64)
        ev = np.zeros(0, dtype=np.int32) if edge_values is None else np.asarray(edge_values, dtype=np.int32)
    else:
        pts = np.zeros((0, 3))
        tri = np.zeros((0, 3), dtype=np.int64)
        cv = np.zeros(0, dtype=np.int32)
        ed = np.zeros((0, 2), dtype=np.int64)
        ev = np.zeros(0, dtype=np.int32)
    element = basix.ufl.element("Lagrange", "triangle", 1, shape=(3,))
    partitioner = dolfinx.mesh.create_cell_partitioner(modes[ghost_mode], 2)  # type: ignore[call-arg]  # singledispatch: the GhostMode variant takes (mode, links)
    mesh = dolfinx.mesh.create_mesh(comm, tri, ufl.Mesh(element), pts, partitioner)
    tdim = 2
    tags = []
    for dim, ents, vals in ((tdim, tri, cv), (tdim - 1, ed, ev)):
        local_e, local_v = dolfinx.io.distribute_entity_data(mesh, dim, ents, vals)
        mesh.topology.create_connectivity(dim, 0)
        mesh.topology.create_connectivity(dim, tdim)
        adj = dolfinx.graph.adjacencylist(local_e)
        tags.append(dolfinx.mesh.meshtags_from_entities(mesh, dim, adj, local_v.astype(np.int32)))
    tags[0].name = "cell_tags"
    tags[1].name = "facet_tags"
    return SurfaceMesh(mesh=mesh, cell_tags=tags[0], facet_tags=tags[1])


# -- generated surfaces ----------------------------------------------------------------------
def _run_gmsh(comm: MPI.Comm, build, *, h: float, normal_hint=None) -> SurfaceMesh:
    """Build on rank 0 with ``build(gmsh) -> (surface_groups, curve_groups)`` and distribute."""
    if not h > 0:
        raise InputError(f"edge length must be > 0, got {h}")
    arrays = occ_surface_arrays(build, h=h) if comm.rank == 0 else None
    pts, tri, tv, ed, ev = arrays if arrays is not None else (None,) * 5
    return surface_mesh(comm, pts, tri, cell_values=tv, edges=ed, edge_values=ev, normal_hint=normal_hint)


def flat_disc(comm: MPI.Comm, *, radius: float, h: float) -> SurfaceMesh:
    """Disc of ``radius`` in the plane z = 0 with a vertex at the centre; rim tagged ``outlet_tag(1)``."""

    def build(gmsh):
        d = gmsh.model.occ.addDisk(0, 0, 0, radius, radius)
        p = gmsh.model.occ.addPoint(0, 0, 0)
        gmsh.model.occ.synchronize()
        gmsh.model.mesh.embed(0, [p], 2, d)
        rim = [b[1] for b in gmsh.model.getBoundary([(2, d)], oriented=False)]
        return {SAC: [d]}, {outlet_tag(1): rim}

    return _run_gmsh(comm, build, h=h, normal_hint=(0, 0, 1))


def icosphere_arrays(radius: float, subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward triangles of a subdivided icosahedron on a sphere (numpy).

    Oriented so that vertices lie at both poles and, from one subdivision on,
    at (R, 0, 0) on the equator. ``20 * 4**subdivisions`` triangles.
    """
    if subdivisions < 1:
        raise InputError(f"subdivisions must be >= 1, got {subdivisions}")
    z = 1 / np.sqrt(5.0)
    r = 2 / np.sqrt(5.0)
    upper = [(r * np.cos(2 * np.pi * k / 5), r * np.sin(2 * np.pi * k / 5), z) for k in range(5)]
    lower = [(r * np.cos(2 * np.pi * (k + 0.5) / 5), r * np.sin(2 * np.pi * (k + 0.5) / 5), -z) for k in range(5)]
    corners = [(0, 0, 1.0)] + upper + lower + [(0, 0, -1.0)]
    tri = []
    for k in range(5):
        u0, u1 = 1 + k, 1 + (k + 1) % 5
        l0, l1 = 6 + k, 6 + (k + 1) % 5
        tri += [(0, u0, u1), (u0, l0, u1), (u1, l0, l1), (11, l1, l0)]
    pts = [np.array(p, dtype=float) for p in corners]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(i, j):
            key = (min(i, j), max(i, j))
            if key not in cache:
                m = pts[i] + pts[j]
                pts.append(m / np.linalg.norm(m))
                cache[key] = len(pts) - 1
            return cache[key]

        new = []
        for a, b, c in tri:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        tri = new
    P = np.array(pts)
    # rotate about z so that an equatorial vertex lies on +x
    eq = np.flatnonzero(np.abs(P[:, 2]) < 1e-12)
    phi = np.arctan2(P[eq[0], 1], P[eq[0], 0])
    c, s = np.cos(-phi), np.sin(-phi)
    P = P @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T
    return radius * P, np.array(tri, dtype=np.int64)


def sphere(comm: MPI.Comm, *, radius: float, subdivisions: int) -> SurfaceMesh:
    """Closed sphere (icosphere) centred at the origin; vertices at the poles and at (R, 0, 0)."""
    pts, tri = icosphere_arrays(radius, subdivisions) if comm.rank == 0 else (None, None)
    return surface_mesh(comm, pts, tri)


def tube(comm: MPI.Comm, *, radius: float, length: float, n_around: int, n_along: int) -> SurfaceMesh:
    """Structured open cylinder along z from 0 to ``length``, ends tagged ``outlet_tag(1)`` (z = 0) and ``(2)``.

    ``n_around`` must be a multiple of 4 (vertices at 0, 90, 180, 270 degrees).
    """
    if n_around % 4 or n_around < 8 or n_along < 1:
        raise InputError(f"tube: n_around must be a multiple of 4 >= 8 and n_along >= 1, got {n_around}, {n_along}")
    if comm.rank != 0:
        return surface_mesh(comm, None, None)
    th = 2 * np.pi * np.arange(n_around) / n_around
    zs = np.linspace(0, length, n_along + 1)
    pts = np.array([(radius * np.cos(t), radius * np.sin(t), z) for z in zs for t in th])

    def vid(i, j):
        return j * n_around + i % n_around

    tri = []
    for j in range(n_along):
        for i in range(n_around):
            a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            tri += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    edges = [[vid(i, 0), vid(i + 1, 0)] for i in range(n_around)]
    edges += [[vid(i, n_along), vid(i + 1, n_along)] for i in range(n_around)]
    vals = [outlet_tag(1)] * n_around + [outlet_tag(2)] * n_around
    return surface_mesh(comm, pts, np.array(tri), cell_values=np.full(len(tri), PARENT_VESSEL),
                        edges=np.array(edges), edge_values=np.array(vals))


def sphere_on_tube(
    comm: MPI.Comm,
    *,
    sac_radius: float = 3.5,
    vessel_radius: float = 1.75,
    vessel_length: float = 20.0,
    neck_offset: float | None = None,
    h: float = 0.3,
) -> SurfaceMesh:
    """A sidewall-aneurysm stand-in: a sphere fused on a straight tube along x, outlets at both ends.

    The sphere's centre sits at height ``neck_offset`` (default: so that the
    neck is about 0.65 of the sac diameter wide) above the tube axis. Cells of
    the sphere are tagged :data:`SAC`, those of the tube :data:`PARENT_VESSEL`;
    the outlet at ``x < 0`` is ``outlet_tag(1)``. The geometry is
    :func:`contour_fenicsx.meshes.anatomy.generate_sphere_on_tube` with
    ``sidewall=True``.
    """
    if not h > 0:
        raise InputError(f"edge length must be > 0, got {h}")
    if comm.rank != 0:
        return surface_mesh(comm, None, None, orient=False)
    a = generate_sphere_on_tube(tube_radius_mm=vessel_radius, tube_length_mm=vessel_length,
                                sphere_radius_mm=sac_radius, edge_length_mm=h, sidewall=True,
                                neck_offset_mm=neck_offset)
    edges, values = a.outlet_edges()
    return surface_mesh(comm, a.points, a.triangles, cell_values=a.cell_tags, edges=edges, edge_values=values,
                        orient=False)


def rectangle(comm: MPI.Comm, *, lx: float, ly: float, nx: int, ny: int) -> SurfaceMesh:
    """Structured sheet ``[0, lx] x [0, ly]`` in z = 0 (normals +z), crossed diagonals alternating.

    Edges tagged ``outlet_tag(1..4)``: x = 0, x = lx, y = 0, y = ly.
    """
    if comm.rank == 0:
        xs, ys = np.meshgrid(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), indexing="ij")
        pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])

        def vid(i, j):
            return i * (ny + 1) + j

        tri = []
        for i in range(nx):
            for j in range(ny):
                a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
                tri += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
        sides = {
            1: [[vid(0, j), vid(0, j + 1)] for j in range(ny)],
            2: [[vid(nx, j), vid(nx, j + 1)] for j in range(ny)],
            3: [[vid(i, 0), vid(i + 1, 0)] for i in range(nx)],
            4: [[vid(i, ny), vid(i + 1, ny)] for i in range(nx)],
        }
        edges = [e for k in sides for e in sides[k]]
        vals = [outlet_tag(k) for k in sides for _ in sides[k]]
        return surface_mesh(comm, pts, np.array(tri), edges=np.array(edges), edge_values=np.array(vals),
                            normal_hint=(0, 0, 1))
    return surface_mesh(comm, None, None, normal_hint=(0, 0, 1))


def nearest_vertex(mesh: dolfinx.mesh.Mesh, point, *, tol: float) -> np.ndarray:
    """Local vertex indices (owned or ghost) within ``tol`` of ``point`` (empty where none)."""
    x = mesh.geometry.x[vertex_geometry_nodes(mesh)]
    d = np.linalg.norm(x - np.asarray(point, dtype=float), axis=1)
    return np.flatnonzero(d < tol).astype(np.int32)


__all__ = [
    "SurfaceMesh",
    "flat_disc",
    "nearest_vertex",
    "rectangle",
    "icosphere_arrays",
    "sphere",
    "sphere_on_tube",
    "surface_mesh",
    "tube",
]
