"""``contour-fenicsx export``: the CFD-ready surfaces of a finished deployment, again.

Reads ``final_state.npz`` of a ``deploy`` folder and writes ``export/`` (the
device as closed wire tubes, the deformed lumen with its inlet and outlet
caps tagged, ``README.txt``; mm, anatomy frame; see
:mod:`contour_fenicsx.io.export`) in the chosen formats: into the run folder,
replacing its ``export/``, or into ``--out DIR/export``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.io.export import (
    EXPORT_DIR,
    FINAL_STATE,
    FORMATS,
    device_surface,
    load_state,
    lumen_surface,
    open_edges,
    write_export,
)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``export``."""
    p = subparsers.add_parser(
        "export",
        help="write the CFD export (device tubes, tagged lumen surface) of a finished deployment",
        description="Write the deployed device as closed tube surfaces and the deformed lumen with inlet and "
                    "outlet tags (mm, the anatomy's frame) from a deploy folder's final_state.npz.",
        parents=[common_options()],
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="folder of a finished `contour-fenicsx deploy`")
    p.add_argument("--format", action="append", choices=FORMATS, default=None, dest="formats",
                   help="file format (repeatable; default: stl and vtp)")
    add_out_option(p, required=False)
    p.set_defaults(handler=run)
    return p


def run(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Read the state, write the surfaces."""
    run_dir = Path(args.run_dir)
    formats = tuple(dict.fromkeys(args.formats or ("stl", "vtp")))
    folder = out.file(EXPORT_DIR) if out is not None else run_dir / EXPORT_DIR
    result = None
    if comm.rank == 0:
        state = load_state(run_dir / FINAL_STATE)
        files = write_export(state, folder, formats=formats, label=f"export of {run_dir.resolve()}")
        _, td, _ = device_surface(state)
        _, tl, _ = lumen_surface(state)
        result = {"run": str(run_dir.resolve()), "folder": str((Path(out.path) / EXPORT_DIR) if out is not None
                                                                else folder.resolve()),
                  "files": files, "formats": list(formats), "n_wires": len(state.wires),
                  "device_triangles": int(len(td)), "lumen_triangles": int(len(tl)),
                  "open_edges": {"device": open_edges(td), "lumen": open_edges(tl)}}
    return comm.bcast(result, root=0)
