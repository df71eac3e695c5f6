"""``contour-fenicsx anatomy``: build a bundled case or import a segmented surface.

Writes into ``--out`` the anatomy folder that ``contour-fenicsx deploy
--anatomy DIR`` (and :func:`contour_fenicsx.anatomy.load_anatomy`) reads:
``anatomy.json`` (outlets, neck, source, summary), ``wall.vtp`` (the tagged
triangles) and ``anatomy.png`` (the picture), plus ``manifest.json``. For an
imported surface the JSON summary also lists the repairs the import made
(``repairs``, as in ``anatomy.json``'s ``source.repairs``).
"""

from __future__ import annotations

import argparse
import re

from contour_fenicsx import tags
from contour_fenicsx.anatomy import on_rank0, save_anatomy, wall_mesh
from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.errors import InputError, require_positive
from contour_fenicsx.io.surfaces import read_points, render_anatomy
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.anatomy import generate_case
from contour_fenicsx.meshes.anatomy_data import Anatomy
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, RimPoints, import_surface

# argparse takes "-1e-07" for an option; coordinates and normals may be written so
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``anatomy``."""
    p = subparsers.add_parser(
        "anatomy",
        help="build a bundled aneurysm case or import a segmented lumen surface (tags, outlets, neck)",
        description=(
            "Build one of the bundled patient-like anatomies (--case) or import a segmented lumen surface "
            "(--surface, mm) with its neck given as a plane (--neck-point, --neck-normal), as rim points "
            "(--rim-points) or not at all (--no-neck). The wall is remeshed to --edge-length, tagged "
            "(sac 1, parent vessel 2, outlet k: 100+k) and written to --out with a picture."
        ),
        parents=[common_options()],
    )
    p._negative_number_matcher = _NEGATIVE_NUMBER  # (private argparse attribute; default misses exponents)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--case", choices=("I", "II", "III"), help="bundled case: I sidewall, II terminal, III wide-neck with bleb")
    src.add_argument("--surface", metavar="FILE", help="segmented lumen surface (STL, VTP, PLY, OBJ, VTK), mm")
    neck = p.add_argument_group("neck of an imported surface (one of)")
    neck.add_argument("--neck-point", nargs=3, type=float, metavar=("X", "Y", "Z"), help="a point in the neck plane, inside the neck")
    neck.add_argument("--neck-normal", nargs=3, type=float, metavar=("NX", "NY", "NZ"), help="neck plane normal, pointing into the sac")
    neck.add_argument("--rim-points", metavar="FILE", help="text file of rim points (x y z per line, in order around the neck)")
    neck.add_argument("--no-neck", action="store_true", help="import, remesh and tag without a neck (all wall is parent vessel)")
    p.add_argument("--edge-length", type=float, default=None, metavar="H", help="target edge length in mm (default 0.5)")
    p.add_argument("--scale", type=float, default=1.0, metavar="S", help="multiply the surface's coordinates by S first (1000 for metres)")
    p.add_argument("--no-cache", action="store_true", help="regenerate a bundled case even if it is cached")
    p.add_argument("--no-png", action="store_true", help="do not render anatomy.png")
    add_out_option(p)
    p.set_defaults(handler=run)
    return p


def _neck_from_args(args) -> NeckPlane | RimPoints | None:
    """The neck spec of an import, or an InputError naming the options to fix."""
    plane = args.neck_point is not None or args.neck_normal is not None
    given = sum([plane, args.rim_points is not None, bool(args.no_neck)])
    if args.case is not None:
        if given:
            raise InputError("--neck-point/--neck-normal, --rim-points and --no-neck apply to --surface only")
        if args.scale != 1.0:
            raise InputError("--scale applies to --surface only")
        return None
    if given != 1:
        raise InputError(
            "with --surface give exactly one of: --neck-point X Y Z --neck-normal NX NY NZ, --rim-points FILE, --no-neck"
        )
    if plane:
        if args.neck_point is None or args.neck_normal is None:
            raise InputError("a neck plane needs both --neck-point and --neck-normal")
        return NeckPlane(tuple(args.neck_point), tuple(args.neck_normal))
    if args.rim_points is not None:
        return RimPoints(read_points(args.rim_points))
    return None


def run(args: argparse.Namespace, *, out, comm) -> dict:
    """Build or import the anatomy (gmsh on rank 0), check it as a dolfinx mesh, write the folder."""
    log = get_logger("anatomy")
    if args.edge_length is not None:
        require_positive("--edge-length", args.edge_length, unit="mm")
    require_positive("--scale", args.scale)
    neck = _neck_from_args(args)  # every rank: cheap, and errors before any work

    def build() -> Anatomy:
        if args.case is not None:
            return generate_case(args.case, edge_length_mm=args.edge_length, cache=not args.no_cache)
        opts = ImportOptions(scale=args.scale) if args.edge_length is None else ImportOptions(
            edge_length_mm=args.edge_length, scale=args.scale
        )
        return import_surface(args.surface, neck=neck, options=opts)

    anatomy = on_rank0(comm, build)
    summary = anatomy.summary()
    if args.surface is not None:  # what the import had to repair (also in anatomy.json, source.repairs)
        summary["repairs"] = list(anatomy.source.get("repairs", []))
        for note in summary["repairs"]:
            log.info("%s: repaired: %s", anatomy.name, note)

    # the deployment builds exactly this mesh: check that the tags survive distribution
    wm = wall_mesh(anatomy, comm)
    n_cells = wm.mesh.topology.index_map(2).size_global
    owned = wm.mesh.topology.index_map(2).size_local
    ct = wm.cell_tags
    n_sac = comm.allreduce(int(((ct.indices < owned) & (ct.values == tags.SAC)).sum()))
    fimap = wm.mesh.topology.index_map(1)
    ft = wm.facet_tags
    n_outlet_edges = comm.allreduce(int((ft.indices < fimap.size_local).sum()))
    expected_sac = int((anatomy.cell_tags == tags.SAC).sum())
    if n_cells != summary["n_triangles"] or n_sac != expected_sac or n_outlet_edges != len(anatomy.outlet_edges()[1]):
        raise InputError(
            f"internal check failed: the dolfinx mesh has {n_cells} cells ({n_sac} sac, {n_outlet_edges} outlet edges), "
            f"the anatomy {summary['n_triangles']} ({expected_sac} sac, {len(anatomy.outlet_edges()[1])} outlet edges)"
        )
    summary["dolfinx"] = {"n_cells": int(n_cells), "n_ranks": int(comm.size)}

    if out is not None:
        folder = out.file("anatomy.json").parent
        files = None
        if comm.rank == 0:
            files = [p.name for p in save_anatomy(anatomy, folder)]
            if not args.no_png:
                render_anatomy(anatomy, folder / "anatomy.png")
                files.append("anatomy.png")
        summary["files"] = comm.bcast(files, root=0)
        summary["out"] = str(out.path)
    log.info(
        "%s: %d triangles, area %.2f mm^2, %d outlets, neck rim %s mm",
        anatomy.name, summary["n_triangles"], summary["area_mm2"], summary["n_outlets"],
        "none" if summary["neck_rim_length_mm"] is None else f"{summary['neck_rim_length_mm']:.3f}",
    )
    return summary
