"""Scheme variants side by side on one window of a deployment, from the same checkpoint.

    # once: a run stopped after the approach (its checkpoints are the window's start)
    .venv/bin/mpiexec -n 2 .venv/bin/contour-fenicsx deploy --case I --preset full \
        --crimped-state CRIMPED.npz --stop-after approach --no-pictures --out runs/full-base
    # then each variant, e.g. two at once on one rank each (side by side, one sitting):
    .venv/bin/python benchmarks/bench_scheme.py --base runs/full-base --work runs/w-ref --window 0.05 \
        --label reference --out benchmarks/results/scheme_window_reference.json
    .venv/bin/python benchmarks/bench_scheme.py --base runs/full-base --work runs/w-pair --window 0.05 \
        --set translation_cap=pairs --label pairs --out benchmarks/results/scheme_window_pairs.json

The work folder is a copy of the base run's checkpoints; the deployment resumes there with the variant's
parameters (``--set NAME=VALUE``, as ``deploy --set``) and runs the blooming from its start until its
pseudo-time has advanced by ``--window`` seconds. Parameters that change the equations (not only the
Newton path or the linear algebra) are written into the copied ``parameters.json`` with ``--physics``, so
that the resume accepts them; the JSON then says so. Recorded: pseudo-time reached, accepted steps,
rejected attempts, Newton iterations, wall time, time per iteration in assembly, contact and linear
solves, symbolic factorizations, largest penetration, and the state's metrics at the window's end (contact
area, active pairs). Not a test: a measurement.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import resource
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.run import parse_overrides
from contour_fenicsx.errors import RunStopped
from contour_fenicsx.log import configure


class _WindowSink:
    """Collects the history rows and stops the deployment once the blooming has advanced far enough."""

    def __init__(self, stage: str, window_s: float) -> None:
        self.stage, self.window_s = stage, window_s
        self.rows: list[dict] = []
        self.t_start: float | None = None
        self.dep: Any = None
        self.wall_start = time.perf_counter()

    def step(self, stage: str, row: dict) -> None:
        if stage != self.stage:
            return
        row = dict(row, wall_s=time.perf_counter() - self.wall_start)
        self.rows.append(row)
        if self.t_start is None:
            self.t_start = float(row["time_s"]) - float(row["dt_s"])
        if float(row["time_s"]) - self.t_start >= self.window_s - 1e-12:
            self.dep.stop_requested = True

    def resume(self, rows: list[dict]) -> None:
        pass

    def snapshot(self, stage: str, t: float, dep: Any) -> None:
        pass

    def stage_done(self, record: Any) -> None:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="result folder of the run the window starts from")
    ap.add_argument("--work", type=Path, required=True, help="folder for this variant (replaced)")
    ap.add_argument("--case", default="I")
    ap.add_argument("--preset", default="full")
    ap.add_argument("--stage", default="blooming", choices=["blooming", "release"])
    ap.add_argument("--window", type=float, default=0.05, help="pseudo-time to advance in the stage, s")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--physics", action="store_true",
                    help="the --set values change the equations: write them into the copied parameters.json")
    ap.add_argument("--label", required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    configure(rank=comm.rank)
    commit, host = git_commit(), machine()
    overrides = parse_overrides(args.set)
    params = preset(args.preset, **overrides)
    params.validate()
    ck = args.work / "checkpoints"
    if comm.rank == 0:
        if args.work.exists():
            shutil.rmtree(args.work)
        shutil.copytree(args.base / "checkpoints", ck)
        if args.physics:
            saved = json.loads((ck / "parameters.json").read_text())
            saved.update({k: getattr(params, k) for k in overrides})
            (ck / "parameters.json").write_text(json.dumps(saved))
    comm.barrier()
    anatomy = get_anatomy(args.case, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    sink = _WindowSink(args.stage, args.window)
    dep = Deployment(params, anatomy, comm=comm, checkpoint_dir=ck, sink=sink, checkpoint_every_s=1e9)
    sink.dep = dep

    def _stop(signum: int, frame: Any) -> None:  # SIGTERM: the window ends after the step under way
        dep.stop_requested = True

    signal.signal(signal.SIGTERM, _stop)
    t0 = time.perf_counter()
    stopped = False
    try:
        dep.run(resume=True, stop_after=args.stage)
    except RunStopped:
        stopped = True
    wall = time.perf_counter() - t0
    system = dep.system
    assert system is not None
    solver = system.solver
    rows = sink.rows
    its = int(sum(int(r["newton_iterations"]) for r in rows)) if rows and "newton_iterations" in rows[0] else None
    timers = {k: float(v) for k, v in system.timers.items()}
    nz = getattr(solver, "_nonzero", None)
    result = {
        "benchmark": "bench_scheme",
        "label": args.label,
        "commit": commit,
        "machine": host,
        "ranks": comm.size,
        "case": args.case,
        "preset": args.preset,
        "stage": args.stage,
        "overrides": {k: v for k, v in overrides.items()},
        "physics_changed": bool(args.physics),
        "window_s": args.window,
        "stopped_in_window": stopped,
        "window_completed": bool(rows) and float(rows[-1]["time_s"]) - float(sink.t_start or 0.0) >= args.window - 1e-12,
        "t_start": sink.t_start,
        "t_end": float(rows[-1]["time_s"]) if rows else None,
        "steps": len(rows),
        "newton_iterations": its,
        "newton_iterations_solver": int(system.newton_iterations),
        "wall_time_s": wall,
        "wall_per_iteration_s": wall / system.newton_iterations if system.newton_iterations else None,
        "timers_s": timers,
        "symbolic_factorizations": None if nz is None else int(nz.rebuilds),
        "pattern_updates": int(solver.pattern_updates),
        "limited_updates": int(solver.limited_updates),
        "cap_binding": dict(getattr(system, "cap_binding", {})),
        "contact_stats": {k: (float(v) if isinstance(v, float) else v) for k, v in system.contact.stats.items()},
        "max_penetration_mm": max((float(r["max_penetration_mm"]) for r in rows), default=None),
        "final_row": rows[-1] if rows else None,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "rows": rows,
    }
    dep.close()
    if comm.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray)
                                       else float(o)))
        print(json.dumps({k: v for k, v in result.items() if k not in ("rows", "final_row", "machine")}, indent=1))


if __name__ == "__main__":
    main()
