"""What the demos in this folder share (a helper module, not a demo).

The options every demo takes (:func:`parse_args`, :func:`parameters`), the neck and catheter-axis figures
of an anatomy (:func:`neck_figures`), the result folder of a deployment, the command line's
(:func:`results`), and the report of its metrics (:func:`report`). Every function runs on every rank;
only rank 0 prints and writes.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np

import contour_fenicsx  # first: it imports dolfinx_solver, which dolfinx and petsc4py need before them
from contour_fenicsx import tags
from contour_fenicsx.anatomy import Anatomy
from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.deploy import PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.resume import STAGES
from contour_fenicsx.deploy.run import command_line as shell_command  # noqa: F401  (the demos print it)
from contour_fenicsx.deploy.run import parse_overrides, result_folder
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import ray_crossings
from contour_fenicsx.io import ResultDir, atomic_write_json
from contour_fenicsx.log import configure

#: ``--fast``: the reduced braid and crimp settling of tests/test_deploy_run.py, stopped after the approach.
FAST, FAST_STOP_AFTER = {"wires_per_layer": 4, "crimp_settle_time_s": 0.0005}, "approach"
#: The metrics :func:`report` prints.
PRINTED = ("eta_cov", "g_max_mm", "A_contact_eq_mm2", "A_contact_final_mm2", "u_tip_final_mm", "u_tip_axial_final_mm",
           "hub_height_above_neck_mm", "max_penetration_history_mm", "kinetic_energy_final", "residual_norm_final",
           "in_equilibrium")


def say(comm, text: str = "", *, err: bool = False) -> None:
    """Print ``text`` on rank 0 (``err``: to stderr), each line wrapped to 100 columns."""
    if comm.rank == 0:
        print("\n".join(textwrap.fill(line, width=100, subsequent_indent="    ") for line in text.split("\n")),
              file=sys.stderr if err else sys.stdout, flush=True)


def parse_args(doc: str, argv: list[str] | None, *, out: str, extra=None) -> argparse.Namespace:
    """The options of a demo (``--help`` shows ``doc``); ``extra(parser)`` adds the demo's own."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=tuple(PRESETS), default="quick", help="resolution preset (default quick)")
    p.add_argument("--wires-per-layer", type=int, metavar="N", help="wires in each of the two braid layers")
    p.add_argument("--release-height", type=float, metavar="H", help="catheter tip above the neck plane, mm")
    p.add_argument("--friction", choices=tuple(FRICTION_CASES), help="friction case of the pole release")
    p.add_argument("--stop-after", choices=STAGES, metavar="STAGE", help=f"last stage: {', '.join(STAGES)}")
    p.add_argument("--set", action="append", default=[], dest="overrides", metavar="NAME=VALUE",
                   help="change one field of DeploymentParameters (repeatable)")
    p.add_argument("--fast", action="store_true", help="2 x 4 wires up to the approach (explicit options win)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoints")
    p.add_argument("--out", default=out, metavar="DIR", help=f"result folder (default {out})")
    if extra is not None:
        extra(p)
    return p.parse_args(argv)


def parameters(args: argparse.Namespace, **defaults) -> DeploymentParameters:
    """The preset of ``args`` changed by ``defaults``, then by ``--fast``, then by the explicit options."""
    over = {**defaults, **(FAST if args.fast else {}), **parse_overrides(args.overrides)}
    for name, value in (("wires_per_layer", args.wires_per_layer), ("friction", args.friction),
                        ("release_height_mm", args.release_height)):
        over[name] = over.get(name) if value is None else value
    return preset(args.preset, **over)


def stop_after(args: argparse.Namespace) -> str | None:
    """The last stage to run (``None``: all of them)."""
    return args.stop_after or (FAST_STOP_AFTER if args.fast else None)


def neck_figures(anatomy: Anatomy, params: DeploymentParameters) -> dict:
    """Neck, sac and catheter-axis figures of ``anatomy`` (mm, mm^2, mm^3) for a release at ``params``.

    ``axis_depth_mm``: the sac wall ahead of the neck centre on the normal; ``axis_exit_behind_mm``: where
    the axis leaves the lumen behind the neck (``None``: through an open end); ``release_height_max_mm``:
    the highest release height accepted (0.5 mm short of the wall on the axis and of the dome height).
    """
    s, neck = anatomy.summary(), anatomy.neck
    if neck is None:
        raise InputError(f"{anatomy.name} has no neck: import the surface with a neck plane")
    c, n = np.asarray(neck.center, float), np.asarray(neck.normal, float)
    behind = ray_crossings(anatomy.points, anatomy.triangles[anatomy.cell_tags != tags.SAC], c, -n)
    depth, dome = anatomy.axis_room_mm(), float((np.asarray(neck.dome_point) - c) @ n)
    return {"name": anatomy.name, "neck_center": c.tolist(), "neck_normal": n.tolist(),
            "rim_length_mm": float(s["neck_rim_length_mm"]), "neck_diameter_mm": float(s["neck_diameter_mm"]),
            "rim_planarity_mm": float(np.abs((anatomy.rim_points - c) @ n).max()), "dome_height_mm": dome,
            "axis_depth_mm": depth, "axis_exit_behind_mm": float(behind[0]) if len(behind) else None,
            "sac_area_mm2": float(s["sac_area_mm2"]), "sac_volume_mm3": float(s["sac_volume_mm3"]),
            "release_height_mm": float(params.release_height_mm), "release_height_max_mm": min(depth, dome) - 0.5}


def results(out: Path, anatomy: Anatomy, params: DeploymentParameters, *, resume: bool, comm):
    """The result folder ``out`` of a deployment in ``anatomy``: the CLI's (:func:`~contour_fenicsx.deploy.run.result_folder`).

    Set ``run.metrics`` in the block; close and delete the deployment made in it.
    """
    configure(rank=comm.rank)  # progress on stderr (rank 0)
    return result_folder(ResultDir(out, comm=comm), params, comm=comm, resume=resume, anatomy=anatomy.name)


def meaning(m: dict, g: dict, params: DeploymentParameters) -> list[str]:
    """Sentences on what the metrics ``m`` of a run say, for the stage it stopped after."""
    x, rim, pen = m["device_extent"], g["rim_length_mm"], m["max_penetration_history_mm"]
    if STAGES.index(m["stopped_after"]) < STAGES.index("blooming"):
        lines = [f"Still crimped in the catheter: the highest wire point is {x['max_height_above_neck_mm']:.2f} mm "
                 f"above the neck plane, the hub {-m['hub_height_above_neck_mm']:.2f} mm below it; no wire touches the "
                 f"wall (A_contact = {m['A_contact_final_mm2']:.3g} mm^2) or the rim (eta_cov = {m['eta_cov']:.3g}, "
                 f"g_max = {m['g_max_mm']:.2f} mm: the whole {rim:.2f} mm rim).",
                 f"u_tip = {m['u_tip_final_mm']:.2f} mm is the pusher travel still ahead, to where the hub is let go "
                 f"({params.hub_final_offset_mm:g} mm along the neck normal from the neck centre); the equilibrium "
                 f"test is for the released device (here pusher and catheter hold it: in_equilibrium = "
                 f"{m['in_equilibrium']})."]
    else:
        lines = [f"eta_cov = {m['eta_cov']:.2f}: {m['rim_covered_points']} of the {m['rim_points']} rim vertices have "
                 f"a wire against the wall next to them; the largest uncovered arc is g_max = {m['g_max_mm']:.2f} mm "
                 f"of the {rim:.2f} mm rim. The wires touch {m['A_contact_final_mm2']:.2f} mm^2 of wall "
                 f"({100 * m['A_contact_final_mm2'] / g['sac_area_mm2']:.1f} % of the sac); "
                 f"{100 * x['fraction_above_neck']:.0f} % of the wire points lie above the neck plane.",
                 "The pusher still holds the hub (the pole release comes next: --resume)."
                 if m["stopped_after"] == "blooming" else
                 f"Once let go the hub moved u_tip = {m['u_tip_final_mm']:.3f} mm; the device is "
                 + ("in equilibrium" if m["in_equilibrium"] else "NOT in equilibrium (it still moves)")
                 + f" (kinetic energy {m['kinetic_energy_final']:.1e} mJ, residual {m['residual_norm_final']:.1e} N)."]
    return [*lines, f"Largest wire penetration over the run: {pen:.2e} mm (steps deeper than "
                    f"{params.max_penetration_wire_radii:g} wire radii are rejected)."]


def report(comm, out: Path, *, demo: str, argv, geometry: dict, params: DeploymentParameters, metrics: dict,
           notes: tuple[str, ...] = ()) -> None:
    """Print the metrics and what they mean (with the demo's ``notes``); write them to ``out/demo_summary.json``."""
    lines = [*meaning(metrics, geometry, params), *notes]
    say(comm, f"\n== Metrics after stage {metrics['stopped_after']!r} ({metrics['n_steps']} steps) ==")
    for key in PRINTED:
        say(comm, f"  {key:28s} {metrics[key]:.4g}" if isinstance(metrics[key], float) else f"  {key:28s} {metrics[key]}")
    say(comm, "\n== What the metrics say ==\n" + "\n".join("  " + line for line in lines))
    if comm.rank == 0:
        atomic_write_json(Path(out) / "demo_summary.json", {
            "demo": demo, "version": contour_fenicsx.__version__, "argv": argv, "anatomy": geometry,
            "parameters": params.as_dict(), "metrics": metrics, "interpretation": lines})
    comm.barrier()
    say(comm, f"\nresults in {out}: metrics.json, history.csv, VTX series *.bp (ParaView), checkpoints/, "
              "deploy.log, anatomy/, demo_summary.json")
