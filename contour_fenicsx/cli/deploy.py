"""``contour-fenicsx deploy``: staged deployment of the device in an anatomy."""

from __future__ import annotations

import argparse
from typing import Any

from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.deploy import PRESETS, run_from_cli
from contour_fenicsx.deploy.resume import STAGES


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``deploy``."""
    p = subparsers.add_parser(
        "deploy",
        help="deploy the device in an anatomy (crimp, approach, blooming, pole release)",
        description="Staged, contact-resolved deployment of the braid in an aneurysm.",
        parents=[common_options()],
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--case", choices=("I", "II", "III"), default=None,
                       help="bundled anatomy (default: I)")
    where.add_argument("--anatomy", metavar="DIR", help="folder written by `contour-fenicsx anatomy`")
    p.add_argument("--friction", choices=tuple(FRICTION_CASES), default="p1", help="friction case of the paper (default p1)")
    p.add_argument("--release-height", type=float, default=None, metavar="H",
                   help="catheter tip height above the neck plane towards the dome, mm (from 0 to 0.5 mm short of "
                        "the sac wall ahead, checked against the anatomy before any solve)")
    p.add_argument("--wires-per-layer", type=int, default=None, metavar="N", help="override the preset's wire count (4 to 200 per layer)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="quick", help="resolution preset (default quick)")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out")
    p.add_argument("--stop-after", choices=STAGES, default=None,
                   help="last stage to run (the metrics describe the state after it; --resume goes on)")
    p.add_argument("--crimped-state", metavar="FILE", default=None,
                   help="import this crimped state (checkpoints/crimped_state.npz of an earlier run with the same "
                        "braid and catheter) instead of crimping: the paper's imported preloaded configuration")
    p.add_argument("--no-crimp-cache", action="store_true",
                   help="crimp even when the crimp cache holds this braid's crimped state from the same code and "
                        "crimp parameters (the cache: $CONTOUR_FENICSX_CRIMP_CACHE, default "
                        "~/.cache/contour-fenicsx/crimped; docs/deploy.md)")
    p.add_argument("--checkpoint-every", type=float, default=600.0, metavar="SECONDS",
                   help="inside a stage, save a partial checkpoint when this much wall time has passed since the "
                        "last one (default 600; 0: after every step); --resume continues from it")
    p.add_argument("--max-wall-time", type=float, default=None, metavar="SECONDS",
                   help="stop after the first step that ends this long after the start, with a partial "
                        "checkpoint, exit status 75 (for batch jobs; continue with --resume). SIGTERM stops the "
                        "same way")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="overrides",
                   help="change one deployment parameter of the preset (DeploymentParameters field, e.g. "
                        "axial_step_mm=0.05; each checked against its range with its unit, docs/deploy.md, "
                        "\"Input checks\"); repeatable")
    p.add_argument("--no-pictures", action="store_true",
                   help="do not draw seat.png and history.png at the end (the export and final_state.npz are kept)")
    add_out_option(p)
    p.set_defaults(handler=run)
    return p


def run(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Run the deployment (:func:`contour_fenicsx.deploy.run.run_from_cli`)."""
    return run_from_cli(args, out=out, comm=comm)
