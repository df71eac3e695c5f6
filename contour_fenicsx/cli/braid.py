"""``contour-fenicsx braid``: build the parametric dual-layer braid and its diagnostics."""

from __future__ import annotations

import argparse
from typing import Any

from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.log import get_logger
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``braid``."""
    p = subparsers.add_parser(
        "braid",
        help="build the undeployed braid mesh (paper eqs. 1-5) with clearance and crossing diagnostics",
        description="Build the dual-layer braid of the paper (eqs. 1-5, plus a radial over/under offset), "
        "write the dolfinx mesh with wire/layer/pole tags (XDMF, VTX), tube surfaces (VTP), a PNG and "
        "braid.json with the diagnostics.",
        parents=[common_options()],
    )
    g = p.add_argument_group("device")
    g.add_argument("--wires-per-layer", type=int, default=72, metavar="N", help="wires per layer (default 72)")
    g.add_argument("--layers", type=int, default=2, metavar="L", help="number of layers (default 2)")
    g.add_argument("--device-diameter", type=float, default=7.0, metavar="D", help="device diameter, mm (default 7.0)")
    g.add_argument("--wire-diameter", type=float, default=0.03, metavar="d", help="wire diameter, mm (default 0.03)")
    g.add_argument("--no-over-under", action="store_true",
                   help="leave out the over/under offset (crossing wires then intersect)")
    m = p.add_argument_group("mesh")
    size = m.add_mutually_exclusive_group()
    size.add_argument("--elements-per-wire", type=int, default=None, metavar="n",
                      help="n elements per wire, evenly in arc length (default: nodes on the crossings)")
    size.add_argument("--target-element-length", type=float, default=None, metavar="h",
                      help="elements of length h (mm), evenly in arc length")
    m.add_argument("--coordinate-degree", type=int, choices=(1, 2), default=1,
                   help="1: straight cells; 2: curved cells with midpoints on the wire curve (default 1)")
    m.add_argument("--no-png", action="store_true", help="skip the PNG rendering")
    add_out_option(p)
    p.set_defaults(handler=run)
    return p


def parameters_from_args(args: argparse.Namespace, **overrides: Any) -> BraidParameters:
    """:class:`BraidParameters` from the parsed options (validated: raises InputError)."""
    kw = dict(
        wires_per_layer=args.wires_per_layer,
        layers=args.layers,
        device_diameter_mm=args.device_diameter,
        wire_diameter_mm=args.wire_diameter,
        over_under=not args.no_over_under,
        elements_per_wire=args.elements_per_wire,
        target_element_length_mm=args.target_element_length,
    )
    kw.update(overrides)
    return BraidParameters(**kw)


def build_and_write(params: BraidParameters, *, out: Any, comm: Any, coordinate_degree: int = 1,
                    render: bool = True) -> dict:
    """Build the braid mesh, write its files and ``braid.json`` into ``out``; return the summary."""
    from contour_fenicsx.io.braid_output import write_braid_outputs  # lazy: loads dolfinx.io; --help needs none

    log = get_logger("braid")
    log.info("braid: %d x %d wires, D = %g mm, d = %g mm, %s placement", params.layers, params.wires_per_layer,
             params.device_diameter_mm, params.wire_diameter_mm, params.node_placement)
    braid = build_braid_mesh(params, comm=comm, coordinate_degree=coordinate_degree)
    summary = braid.summary()
    log.info("braid: %d cells, wire length %.3f mm, min clearance %.4f mm, %d interpenetrating crossings",
             summary["n_cells"], summary["wire_length_mm"], summary["min_clearance_mm"],
             summary["n_interpenetrating_crossings"])
    summary["files"] = write_braid_outputs(braid, out, render=render, summary=summary) + ["braid.json"]
    out.write_json("braid.json", summary)
    return summary


def run(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Validate the options, build the braid and write the results."""
    params = parameters_from_args(args)
    return build_and_write(params, out=out, comm=comm, coordinate_degree=args.coordinate_degree,
                           render=not args.no_png)
