"""One whole deployment (``contour-fenicsx deploy``) with its figures written to a JSON file.

    .venv/bin/python benchmarks/bench_deploy.py --anatomy sphere --wires-per-layer 4 --friction p0 \
        --out benchmarks/results/deploy_sphere_2x4.json
    .venv/bin/python benchmarks/bench_deploy.py --anatomy I --preset quick --out benchmarks/results/deploy_quick_I.json

``--anatomy sphere`` is the sphere-on-tube of the tests (sphere radius 3 mm on a tube of radius 1.5 mm,
edge 0.6 mm); ``I``, ``II``, ``III`` are the bundled cases. Recorded: the run's ``metrics.json`` (eqs.
16-18, equilibrium, per-stage steps, Newton iterations and wall time, time in linear solves, assembly,
contact and commits), the number of wires and ranks, the commit, the total wall time and the peak
resident memory of rank 0. Runs under ``mpiexec -n N`` too. Not a test: a measurement.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import tempfile
import time
from pathlib import Path

from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)
from mpi4py import MPI


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--anatomy", default="sphere", choices=["sphere", "I", "II", "III"])
    ap.add_argument("--preset", default="quick", choices=["quick", "standard", "full"])
    ap.add_argument("--wires-per-layer", type=int, default=None)
    ap.add_argument("--friction", default="p1")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    from contour_fenicsx.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None, root=0))
        where = ["--case", args.anatomy]
        if args.anatomy == "sphere":
            from contour_fenicsx.anatomy import save_anatomy
            from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube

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
        tic = time.perf_counter()
        code = cli(cmd)
        wall = time.perf_counter() - tic
        metrics = json.loads((folder / "run" / "metrics.json").read_text()) if code == 0 else None
        peak_mb = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, op=MPI.MAX)
    doc = {"benchmark": "bench_deploy", "commit": git_commit(), "ranks": comm.size, "machine": platform.processor(),
           "command": "contour-fenicsx " + " ".join(c for c in cmd if not c.startswith(str(folder))),
           "exit_code": code, "wall_time_s": wall, "peak_rss_mb_per_rank": peak_mb,
           "n_wires": None if metrics is None else metrics["n_wires"], "metrics": metrics}
    if comm.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.out} (exit {code}, {wall:.0f} s)")


if __name__ == "__main__":
    main()
