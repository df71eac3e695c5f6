"""``contour-fenicsx compare``: a finished deployment beside the fast placement of the same device.

Reads ``final_state.npz`` and ``parameters.json`` of a ``deploy`` folder, loads
the same anatomy again (the bundled case at the run's wall resolution, or the
anatomy folder), places the same braid geometrically
(:func:`contour_fenicsx.placement.fast_placement`) and writes ``compare.png``
(the two side by side, both views, with their metrics and the placement's
audit: wire stretch, wall penetration, interpenetrating crossings) and
``compare.json``, into ``--out`` or, without it, into the run folder.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.export import FINAL_STATE, load_state, state_from_placement
from contour_fenicsx.io.pictures import COMPARE_PNG, compare_png
from contour_fenicsx.io.results import atomic_write_json
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.placement import FastPlacementParameters, fast_placement, placement_report

COMPARE_JSON = "compare.json"
#: Metrics both sides report, compared in ``compare.json``.
SHARED = ("eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2", "neck_metal_coverage",
          "neck_pore_density_per_mm2", "neck_mean_pore_diameter_mm")


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``compare``."""
    p = subparsers.add_parser(
        "compare",
        help="a finished deployment beside the fast placement of the same anatomy and device (compare.png)",
        description="Draw the mechanically seated device of a deploy folder and the fast (geometric) placement "
                    "of the same braid in the same anatomy side by side, with their neck metrics and the "
                    "placement's audit; write compare.png and compare.json.",
        parents=[common_options()],
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="folder of a finished `contour-fenicsx deploy`")
    p.add_argument("--fill", type=float, default=1.0, help="the placement's fill (see `place --fill`; default 1)")
    p.add_argument("--no-png", action="store_true", help="do not render compare.png")
    add_out_option(p, required=False)
    p.set_defaults(handler=run)
    return p


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file; RUN_DIR must be the folder of a finished `contour-fenicsx deploy`")
    return json.loads(path.read_text())


def run(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Place the run's device in its anatomy, measure both, draw and write."""
    run_dir = Path(args.run_dir)
    params = _read_json(run_dir / "parameters.json")
    metrics = _read_json(run_dir / "metrics.json")
    deployed = load_state(run_dir / FINAL_STATE)
    spec = deployed.info.get("anatomy_spec") or "I"
    anatomy = get_anatomy(spec, comm=comm, edge_length_mm=deployed.info.get("anatomy_edge_length_mm"))
    png = out.file(COMPARE_PNG) if out is not None else run_dir / COMPARE_PNG
    result = None
    if comm.rank == 0:
        log = get_logger("compare")
        bp = BraidParameters(wires_per_layer=int(params["wires_per_layer"]),
                             max_element_length_mm=float(params["max_element_length_mm"]),
                             proximal_zone_half_angle_deg=float(params["proximal_zone_half_angle_deg"]))
        log.info("compare: fast placement of %d wires in %s beside %s", bp.n_wires, anatomy.name, run_dir)
        ref = braid_geometry(bp)
        pl = fast_placement(ref, anatomy, params=FastPlacementParameters(fill=args.fill))
        report = placement_report(pl, ref, anatomy, wall_thickness_mm=float(deployed.info.get("wall_thickness_mm", 0.5)))
        placed = state_from_placement(pl, anatomy, report, wall_thickness_mm=float(deployed.info.get("wall_thickness_mm", 0.5)),
                                      anatomy_spec=spec)
        dep = {k: metrics.get(k) for k in (*SHARED, "A_contact_final_mm2", "max_penetration_mm", "in_equilibrium",
                                           "stopped_after", "n_wires", "preset", "friction", "release_height_mm")}
        result = {
            "run": str(run_dir.resolve()),
            "anatomy": anatomy.name,
            "deployment": dep,
            "placement": {"n_wires": bp.n_wires, **pl.info, **report},
            "placement_minus_deployment": {k: report[k] - metrics[k] for k in SHARED
                                           if isinstance(report.get(k), (int, float))
                                           and isinstance(metrics.get(k), (int, float))},
        }
        if not args.no_png:
            compare_png(deployed, placed, png)
            result["png"] = str(png)
        if out is not None:
            out.write_json(COMPARE_JSON, result)
        else:
            atomic_write_json(run_dir / COMPARE_JSON, result)
    return comm.bcast(result, root=0)
