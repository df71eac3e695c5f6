"""One whole deployment (``contour-fenicsx deploy``) with its figures written to a JSON file.

    .venv/bin/python benchmarks/bench_deploy.py --anatomy sphere --wires-per-layer 4 --friction p0 \
        --out benchmarks/results/deploy_sphere_2x4.json
    .venv/bin/python benchmarks/bench_deploy.py --anatomy I --preset quick --out benchmarks/results/deploy_quick_I.json

``--anatomy sphere`` is the sphere-on-tube of the tests (sphere radius 3 mm on a tube of radius 1.5 mm,
edge 0.6 mm); ``I``, ``II``, ``III`` are the bundled cases. Recorded: the run's ``metrics.json`` (eqs.
16-18, equilibrium, per-stage steps, Newton iterations and wall time, time in linear solves, assembly,
contact and commits), the number of wires and ranks, the commit and machine, the total wall time and the
peak resident memory of the largest rank. Runs under ``mpiexec -n N`` too. Not a test: a measurement.

A run longer than one sitting (the ``full`` device) keeps its folder with ``--work DIR`` and stops with a
partial checkpoint after ``--max-wall-time`` seconds (exit status 75); the same command again resumes it.
Each invocation is appended to ``DIR/bench_invocations.json``; the JSON file names them all, sums their
wall times, and says ``"complete": false`` until the deployment has finished.

    .venv/bin/python benchmarks/bench_deploy.py --anatomy I --preset full --work runs/full-I \
        --max-wall-time 5400 --out benchmarks/results/deploy_full_I.json

``--crimped-state FILE`` starts from the crimped state of an earlier run (its stage 0) instead of crimping.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx.anatomy import save_anatomy
from contour_fenicsx.cli import main as cli
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--anatomy", default="sphere", choices=["sphere", "I", "II", "III"])
    ap.add_argument("--preset", default="quick", choices=["quick", "standard", "full"])
    ap.add_argument("--wires-per-layer", type=int, default=None)
    ap.add_argument("--friction", default="p1")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--work", type=Path, default=None,
                    help="keep the run in this folder and resume it when it has checkpoints (default: a "
                         "temporary folder)")
    ap.add_argument("--max-wall-time", type=float, default=None, metavar="SECONDS",
                    help="stop with a partial checkpoint after this long (needs --work)")
    ap.add_argument("--crimped-state", type=Path, default=None, metavar="FILE",
                    help="import this crimped state instead of crimping (deploy --crimped-state); its crimp's "
                         "record (steps, Newton iterations, wall time) comes with it")
    args = ap.parse_args()
    commit = git_commit()  # before the run: HEAD may move while it goes on
    host = machine()  # (its load average says whether the machine was quiet when the sitting began)
    if args.max_wall_time is not None and args.work is None:
        ap.error("--max-wall-time needs --work (the stopped run must be kept to be resumed)")
    comm = MPI.COMM_WORLD

    with tempfile.TemporaryDirectory() as tmp:
        if args.work is not None:
            if comm.rank == 0:
                args.work.mkdir(parents=True, exist_ok=True)
            comm.barrier()
        folder = args.work.resolve() if args.work is not None else Path(comm.bcast(tmp if comm.rank == 0 else None,
                                                                                     root=0))
        where = ["--case", args.anatomy]
        if args.anatomy == "sphere" and not (folder / "anatomy").is_dir():

            if comm.rank == 0:
                save_anatomy(generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0,
                                                     edge_length_mm=0.6), folder / "anatomy")
            comm.barrier()
            where = ["--anatomy", str(folder / "anatomy")]
        cmd = ["deploy", *where, "--preset", args.preset, "--friction", args.friction, "--out", str(folder / "run")]
        if args.wires_per_layer:
            cmd += ["--wires-per-layer", str(args.wires_per_layer)]
        for s in args.set:
            cmd += ["--set", s]
        if args.max_wall_time is not None:
            cmd += ["--max-wall-time", str(args.max_wall_time)]
        if args.crimped_state is not None and not (folder / "run" / "checkpoints").is_dir():
            cmd += ["--crimped-state", str(args.crimped_state.resolve())]
        if (folder / "run" / "checkpoints").is_dir():
            cmd += ["--resume"]
        tic = time.perf_counter()
        code = cli(cmd)
        wall = time.perf_counter() - tic
        metrics = json.loads((folder / "run" / "metrics.json").read_text()) if code == 0 else None
        peak_mb = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, op=MPI.MAX)
        this = {"commit": commit, "exit_code": code, "wall_time_s": wall, "peak_rss_mb_per_rank": peak_mb,
                "resumed": "--resume" in cmd, "machine": host}
        runs = [this]
        if args.work is not None:  # the earlier sittings of this run come first
            log = folder / "bench_invocations.json"
            runs = (json.loads(log.read_text()) if log.is_file() else []) + runs
            if comm.rank == 0:
                log.write_text(json.dumps(runs, indent=1))
    # the command as run, with the run's folder named as given (--work) or as "TMP" (a temporary one)
    where = str(args.work) if args.work is not None else "TMP"
    shown = []
    for c in cmd:
        if c == "--resume":
            continue
        if args.crimped_state is not None and c == str(args.crimped_state.resolve()):
            c = str(args.crimped_state)
        elif c.startswith(str(folder)):
            c = where + c[len(str(folder)):]
        shown.append(c)
    doc = {"benchmark": "bench_deploy", "commit": commit, "ranks": comm.size, "machine": host,
           "command": "contour-fenicsx " + " ".join(shown), "complete": code == 0,
           "exit_code": code, "wall_time_s": sum(r["wall_time_s"] for r in runs),
           "peak_rss_mb_per_rank": max(r["peak_rss_mb_per_rank"] for r in runs), "invocations": runs,
           "n_wires": None if metrics is None else metrics["n_wires"],
           "crimped_state_imported": None if args.crimped_state is None else str(args.crimped_state),
           "metrics": metrics}
    if comm.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.out} (exit {code}, {wall:.0f} s)")


if __name__ == "__main__":
    main()
