"""Deployment metrics (paper eqs. 16-18) of a finished :class:`~contour_fenicsx.deploy.driver.Deployment`.

Contact criterion for the neck rim: a rim vertex (on the deformed wall
mid-surface) counts as covered when the surface of a wire comes within
``RIM_TOLERANCE_WIRE_RADII r_wire`` (one wire diameter) of the wall's surface
on the triangles that share the vertex, i.e. when the vertex is in contact
(:func:`contour_fenicsx.metrics.rim_contact_indicator` with patches).
``rim_gap_mm`` gives that wire-wall gap over the rim vertices (smallest,
median, largest), so that a rim the device does not touch says how far off
the wires are. ``eta_cov_point`` and ``rim_point_gap_mm`` are the same with the
stricter point criterion (a wire within the tolerance of the rim point
itself), for comparison with earlier results.

The wires' figures (``wire_material``, ``max_martensite_fraction``,
``max_wire_strain`` with where they are, and their peaks over the history,
``wire_peaks``) are those of :meth:`~contour_fenicsx.deploy.wire_material.WireMonitor.metrics`.

``equilibrium`` gives each part of the seat's equilibrium criterion (value,
limit, unit, met: :mod:`~contour_fenicsx.deploy.equilibrium`), ``in_equilibrium``
whether all are met.
"""

from __future__ import annotations

from typing import Any

import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.deploy.equilibrium import EquilibriumCriterion
from contour_fenicsx.deploy.pole_tie import distal_pole_metrics
from contour_fenicsx.metrics import neck_coverage, neck_porosity_metrics, rim_gaps, rim_patches

#: Clearance, in wire radii, still counted as rim contact (see the module docstring).
RIM_TOLERANCE_WIRE_RADII = 2.0


def _gather_rows(comm: Any, rows: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.concatenate(comm.allgather(keys))
    r = np.concatenate(comm.allgather(rows))
    k, first = np.unique(k, return_index=True)
    return k, r[first]


def deformed_rim(wall: Any, rim_vertices: np.ndarray) -> np.ndarray:
    """Current positions of the rim (input vertex indices), ``(n, 3)``, on every rank."""
    return deformed_vertices(wall, rim_vertices)


def deformed_vertices(wall: Any, vertices: np.ndarray) -> np.ndarray:
    """Current positions of wall vertices (input vertex indices), ``(n, 3)``, on every rank (collective)."""
    ids = np.asarray(vertices, dtype=np.int64)
    m = wall.mesh
    nv = m.topology.index_map(0).size_local + m.topology.index_map(0).num_ghosts
    geo = dolfinx.mesh.entities_to_geometry(m, 0, np.arange(nv, dtype=np.int32)).reshape(-1)
    keys = np.asarray(m.geometry.input_global_indices, dtype=np.int64)[geo]
    k, x = _gather_rows(wall.comm, wall.vertex_positions(), keys)
    pos = np.searchsorted(k, ids)
    if not np.all(k[np.minimum(pos, len(k) - 1)] == ids):
        raise RuntimeError("vertices missing from the wall mesh")
    return x[pos]


def device_segments(beam: Any) -> tuple[np.ndarray, np.ndarray]:
    """End points of every wire segment of the current device, on every rank."""
    m = beam.mesh
    nc = m.topology.index_map(1).size_local
    c2v = m.topology.connectivity(1, 0).array.reshape(-1, 2)[:nc]
    x = beam.vertex_positions()
    a = np.concatenate(beam.comm.allgather(x[c2v[:, 0]]))
    b = np.concatenate(beam.comm.allgather(x[c2v[:, 1]]))
    return a, b


def device_extent(dep: Any) -> dict:
    """Where the device's wire points are relative to the neck plane and the wall (collective).

    Heights are along the neck normal from the neck plane (positive into the
    sac). A point is beyond an outlet when it lies past the plane of an open
    vessel end, within the end's radius (plus 0.5 mm) of its axis: in the
    vessel's continuation, which the model does not have (a crimped device
    in a catheter longer than the modelled vessel). Of the other points, one
    is outside the lumen when it lies on the outer side of the wall's
    mid-surface by more than the wire radius plus half the wall thickness (a
    wire through the wall); points farther than 10 mm from the wall count as
    outside.
    """
    system = dep.system
    beam = system.beam
    own = beam.owned_vertices
    x = beam.vertex_positions()[:own]
    neck = dep.anatomy.neck
    n = np.asarray(neck.normal, float)
    h = (x - np.asarray(neck.center, float)) @ n
    wall = system.walls[0]
    d, _, _ = system.contact.wall_distance(wall, x, max_distance_mm=10.0)
    lumen_side = -dep.wall.outward_sign * d
    beyond = np.zeros(len(x), dtype=bool)
    for o in dep.anatomy.outlets:
        c, e = np.asarray(o.center, float), np.asarray(o.normal, float)
        axial = (x - c) @ e
        radial = np.linalg.norm((x - c) - axial[:, None] * e, axis=1)
        beyond |= (axial > 0.0) & (radial <= 0.5 * o.diameter_mm + 0.5)
    outside = ~beyond & (~np.isfinite(d) | (lumen_side < -(dep.r_wire + 0.5 * wall.thickness_mm)))
    comm = dep.comm
    n_all = comm.allreduce(int(len(x)), op=MPI.SUM)
    return {
        "min_height_above_neck_mm": comm.allreduce(float(h.min(initial=np.inf)), op=MPI.MIN),
        "max_height_above_neck_mm": comm.allreduce(float(h.max(initial=-np.inf)), op=MPI.MAX),
        "fraction_above_neck": comm.allreduce(int(np.count_nonzero(h > 0)), op=MPI.SUM) / max(n_all, 1),
        "points_outside_lumen": comm.allreduce(int(np.count_nonzero(outside)), op=MPI.SUM),
        "points_beyond_outlets": comm.allreduce(int(np.count_nonzero(beyond)), op=MPI.SUM),
        "n_points": n_all,
    }


def deployment_metrics(dep: Any) -> dict:
    """Metrics of the final state plus the run's figures (collective)."""
    system = dep.system
    wall = dep.wall
    rv = np.asarray(dep.anatomy.neck.rim_vertices, dtype=np.int64)
    a, b = device_segments(system.beam)
    # the wall triangles around each rim vertex, deformed (their corners include the rim: one gather for both)
    tri = np.asarray(dep.anatomy.triangles, dtype=np.int64)
    around = rim_patches(tri, rv)
    corners = np.unique(tri[np.concatenate(around)])
    xc = deformed_vertices(wall, corners)
    rim = xc[np.searchsorted(corners, rv)]
    patches = [xc[np.searchsorted(corners, tri[t])] for t in around]
    t_wall, tol = wall.parameters.thickness_mm, RIM_TOLERANCE_WIRE_RADII * dep.r_wire
    # how far the wires are from the rim (negative: pressed into the wall)
    gap = rim_gaps(rim, a, b, wire_radius_mm=dep.r_wire, wall_thickness_mm=t_wall, patches=patches)
    gap_point = rim_gaps(rim, a, b, wire_radius_mm=dep.r_wire, wall_thickness_mm=t_wall)
    covered = gap <= tol
    cov = neck_coverage(rim, covered)
    cov_point = neck_coverage(rim, gap_point <= tol)
    last = dep.history[-1] if dep.history else {}
    residual = system.equilibrium_residual()
    eq = system.equilibrium(EquilibriumCriterion.from_parameters(dep.p), history=dep.history)
    hub = system.hub_position()
    centre = np.asarray(dep.anatomy.neck.center, float)
    n = np.asarray(dep.anatomy.neck.normal, float)
    st = system.contact.state().summary
    ke = system.kinetic_energy()
    timers: dict = {}  # every stage's, over all sittings (this rank's)
    for r in dep.records:
        for k, v in r.timers_s.items():
            timers[k] = timers.get(k, 0.0) + v
    return {
        "eta_cov": cov["eta_cov"],
        "g_max_mm": cov["g_max"],
        "A_neck_eq_mm2": cov["A_neck_eq"],
        "A_contact_eq_mm2": cov["A_contact_eq"],
        **neck_porosity_metrics(rim, a, b, wire_radius_mm=dep.r_wire, normal=n, origin=centre),
        "A_contact_final_mm2": float(sum(st["wall_contact_area_mm2"].values())) if st["wall_contact_area_mm2"] else 0.0,
        "u_tip_final_mm": float(last.get("u_tip_mm", 0.0)),
        "u_tip_axial_final_mm": float(last.get("u_tip_axial_mm", 0.0)),
        "hub_height_above_neck_mm": float((hub - centre) @ n),
        "max_penetration_mm": float(st["max_penetration_mm"]),
        "max_penetration_history_mm": float(max((r["max_penetration_mm"] for r in dep.history), default=0.0)),
        "max_penetration_wire_radii": float(st["max_penetration_mm"]) / dep.r_wire,
        "kinetic_energy_final": ke,
        "kinetic_energy_final_mJ": ke,
        "residual_norm_final": residual,
        "residual_norm_last_step": float(last.get("residual_N", float("nan"))),
        "kinetic_energy_tol_mJ": dep.p.kinetic_energy_tol_mJ,
        # the equilibrium criterion's parts (deploy/equilibrium.py): value, limit, unit, met; and its scales
        "equilibrium": eq.as_dict(),
        "equilibrium_scales": dict(eq.scales),
        "in_equilibrium": eq.met,
        "n_steps": int(sum(r.steps for r in dep.records)),
        "forced_steps": int(sum(r.forced_steps for r in dep.records)),
        "newton_iterations": int(sum(r.newton_iterations for r in dep.records)),
        "wall_time_s": float(sum(r.wall_time_s for r in dep.records)),
        "stages": {r.name: r.as_dict() for r in dep.records},
        "device_extent": device_extent(dep),
        "rim_points": int(len(rim)),
        "rim_covered_points": int(np.count_nonzero(covered)),
        "rim_gap_mm": {"min": float(gap.min()), "median": float(np.median(gap)), "max": float(gap.max())},
        "eta_cov_point": cov_point["eta_cov"],
        "rim_point_gap_mm": {"min": float(gap_point.min()), "median": float(np.median(gap_point)),
                             "max": float(gap_point.max())},
        "rim_contact_tolerance_mm": RIM_TOLERANCE_WIRE_RADII * dep.r_wire,
        "active_pairs_final": {k: int(v["active_points"]) for k, v in st["pairs"].items()},
        "size_warning": dep.size_warning,
        "timers_s": timers,
        "timed_wall_time_s": float(sum(r.timed_wall_time_s for r in dep.records)),
        "timers_this_run_s": dict(system.timers),
        "wall_frozen_steps": int(system.wall_frozen_steps),
        "wall_thaws": int(system.wall_thaws),
        "ranks": dep.comm.size,
        "n_wires": 2 * dep.p.wires_per_layer,
        "preset": dep.p.preset,
        "friction": dep.p.friction,
        "release_height_mm": dep.p.release_height_mm,
        # the wires' material: the largest martensite fraction and surface strain, where, and their peaks
        **dep.wire_monitor.metrics(neck_center=centre, neck_normal=n, history=dep.history),
        # the distal pole's closure: per layer, the wire apexes' spread about their mean (deploy/pole_tie.py)
        **distal_pole_metrics(system, wire_tags=dep.braid.wire_tags),
    }
