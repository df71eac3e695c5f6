"""``contour-fenicsx place``: the fast (geometric) placement comparator.

Positions the undeployed braid in the sac and morphs it radially onto the
wall (no mechanics), as the paper's imaging-guided fast placement does, and
reports the same neck metrics as ``deploy`` together with what a geometric
placement cannot guarantee (wire stretch, wall penetration, wire
interpenetration). Writes ``placement.json``, ``placed_device.vtp`` (wire
tubes), ``placement.png`` and ``seat.png`` (the views of ``deploy``'s, see
:func:`contour_fenicsx.io.pictures.seat_png`) into ``--out``.
"""

from __future__ import annotations

import argparse

import numpy as np

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.io.braid_output import _offscreen_pyvista, tube_surfaces
from contour_fenicsx.io.export import state_from_placement
from contour_fenicsx.io.pictures import SEAT_PNG, seat_png
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.placement import FastPlacementParameters, fast_placement, placement_report


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``place``."""
    p = subparsers.add_parser(
        "place",
        help="fast geometric placement of the device in the sac (the paper's comparator; no mechanics)",
        description="Morph the undeployed braid onto the sac wall and report neck metrics and violations.",
        parents=[common_options()],
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--case", choices=("I", "II", "III"), default=None, help="bundled anatomy (default: I)")
    where.add_argument("--anatomy", metavar="DIR", help="folder written by `contour-fenicsx anatomy`")
    p.add_argument("--wires-per-layer", type=int, default=72, metavar="N", help="wires per layer (default 72)")
    p.add_argument("--fill", type=float, default=1.0, help="fraction of the wall distance the device reaches (default 1)")
    p.add_argument("--no-png", action="store_true", help="do not render placement.png and seat.png")
    add_out_option(p)
    p.set_defaults(handler=run)
    return p


def run(args: argparse.Namespace, *, out, comm) -> dict:
    """Place, measure, write."""
    log = get_logger("place")
    anatomy = get_anatomy(args.anatomy or args.case or "I", comm=comm)
    params = BraidParameters(wires_per_layer=args.wires_per_layer)
    result = None
    # every rank takes the paths first: OutputDir.file is collective (it waits at a barrier)
    seat, vtp, png = out.file(SEAT_PNG), out.file("placed_device.vtp"), out.file("placement.png")
    if comm.rank == 0:  # numpy geometry: one process does it, the others wait
        ref = braid_geometry(params)
        log.info(f"fast placement of {params.n_wires} wires in {anatomy.name}")
        pl = fast_placement(ref, anatomy, params=FastPlacementParameters(fill=args.fill))
        report = placement_report(pl, ref, anatomy)
        result = {"anatomy": anatomy.name, "n_wires": params.n_wires, **pl.info, **report}
        tubes = tube_surfaces(pl.geometry)
        tubes.save(str(vtp))
        if not args.no_png:
            _render(pl.geometry, anatomy, tubes, png, result)
            seat_png(state_from_placement(pl, anatomy, report), seat, title=f"fast placement, {anatomy.name}")
    result = comm.bcast(result, root=0)
    out.write_json("placement.json", result)  # (collective)
    return result


def _render(geometry, anatomy, tubes, path, result) -> None:
    pv = _offscreen_pyvista()
    faces = np.c_[np.full(len(anatomy.triangles), 3), anatomy.triangles].ravel()
    wall = pv.PolyData(np.asarray(anatomy.points, dtype=float), faces)
    n = np.asarray(anatomy.neck.normal)
    c = np.asarray(anatomy.neck.center)
    side = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    pl = pv.Plotter(off_screen=True, window_size=[1400, 700], shape=(1, 2), border=False)
    for k, (pos, title) in enumerate(((c + 25 * side, "side view"), (c - 25 * n + 5 * side, "from the parent vessel"))):
        pl.subplot(0, k)
        pl.add_mesh(wall, color="#e8c4b8", opacity=0.25)
        pl.add_mesh(tubes, color="#4a6fa5")
        pl.add_mesh(pv.Spline(np.vstack([anatomy.rim_points, anatomy.rim_points[:1]]), 400).tube(radius=0.05),
                    color="red")
        pl.add_text(title, font_size=10)
        pl.camera_position = [tuple(pos), tuple(c + 3 * n), tuple(n if k == 0 else side)]
    pl.add_text(
        f"fast placement (no mechanics): eta_cov {result['eta_cov']:.2f}, wall penetration at "
        f"{100 * result['fraction_vertices_penetrating_wall']:.0f}% of vertices, wire stretch "
        f"{100 * result['element_stretch']['max']:.0f}% max", position="lower_left", font_size=9,
    )
    pl.screenshot(str(path))
    pl.close()
