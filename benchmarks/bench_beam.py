"""Cost of a Newton iteration of the beam model: residual and Jacobian assembly, linear solve.

The problem: 16 braid-like Nitinol wires (d = 0.03 mm, curved and twisted,
``n_elements / 16`` cells each), clamped at one end, loaded at the other so
that each wire deflects strongly (several Newton iterations per step). For
every (elements, degree, linear solver): load to 90%, then time the step to
100% ``--repeat`` times from the same restored state and keep the minimum of
each quantity (the machine is shared). Per Newton iteration:

* ``residual_ms``: one residual assembly (SNES calls it iterations + 1 times);
* ``jacobian_ms``: one Jacobian assembly;
* ``linear_ms``: one factorization + solve (or Krylov solve);
* ``newton_iteration_ms``: the whole SNES solve divided by its iterations.

    .venv/bin/python benchmarks/bench_beam.py                 # writes benchmarks/results/beam_newton.json
    .venv/bin/python benchmarks/bench_beam.py --elements 1000 --degrees 1 --solvers lu-rcm --repeat 2 --out /tmp/b.json
    .venv/bin/python benchmarks/bench_beam.py --table benchmarks/results/beam_newton.json   # markdown table
    .venv/bin/python benchmarks/bench_beam.py --braid --out benchmarks/results/beam_braid.json  # the real braid

``--braid``: the default braid mesh of ``contour_fenicsx.meshes.braid`` (2 x 72 wires) with
its normals, the unloaded residual, then the hub clamped and gravity applied (times).
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (dolfinx_solver first)

# isort: split

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx import tags
from contour_fenicsx.beam import BeamModel, BeamSection
from contour_fenicsx.beam.meshes import END, START, wires_mesh
from contour_fenicsx.meshes.braid import build_braid_mesh
from contour_fenicsx.solvers import SolverOptions, StepperOptions

SOLVERS = {
    "lu-nd": {"linear_solver": "lu", "ordering": "nd"},
    "lu-rcm": {"linear_solver": "lu", "ordering": "rcm"},
    "lu-rcm-baij": {"linear_solver": "lu", "ordering": "rcm", "matrix_type": "baij"},
    "mumps": {"linear_solver": "mumps"},
    "mumps-baij": {"linear_solver": "mumps", "matrix_type": "baij"},
    "gmres-ilu": {"linear_solver": "gmres"},
}


def braid_like_wires(n_wires: int, n_per_wire: int, degree: int) -> list[np.ndarray]:
    """Wires on a 3.5 mm sphere from near one pole towards the other, each winding in
    azimuth with a radial over/under undulation (not the braid of the paper)."""
    out = []
    for k in range(n_wires):
        s = np.linspace(0.05, 0.45, n_per_wire * degree + 1)
        pol = math.pi * np.sin(math.pi * s)
        az = 2.0 * math.pi * (k / n_wires + 0.4 * s)
        r = 3.5 + 0.03 * np.cos(2 * math.pi * 18 * s) * np.cos(math.pi * s)
        out.append(np.stack([r * np.sin(pol) * np.cos(az), r * np.sin(pol) * np.sin(az), r * np.cos(pol)], axis=1))
    return out


def run_case(n_elements: int, degree: int, solver: str, repeat: int) -> dict:
    comm = MPI.COMM_WORLD
    n_wires = 16
    per = max(1, n_elements // n_wires)
    wires = braid_like_wires(n_wires, per, degree) if comm.rank == 0 else []
    wm = wires_mesh(comm, wires, degree=degree)
    section = BeamSection.circular(0.03)
    base = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, degree=degree)
    opts = base.default_solver_options()
    settings = {"matrix_type": "aij", **SOLVERS[solver]}  # the model's default is BAIJ; aij unless named
    opts = SolverOptions(**{**opts.__dict__, **settings, "max_iterations": 40})
    model = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, degree=degree, solver_options=opts,
                      reference_normal=lambda x: x / np.linalg.norm(x, axis=0), prefix=f"bench_{solver}_")
    model.clamp(START)
    # about PL^2/EI = 2 per wire (wire length ~ 11 mm)
    P = 2.0 * section.EI2_Nmm2 / 11.0**2
    model.add_point_force(END, [0.0, 0.0, -P])
    t_setup = time.perf_counter()
    model.solver()
    t_setup = time.perf_counter() - t_setup
    out = {"elements": int(model.n_cells_global), "degree": degree, "solver": solver,
           "dofs": int(6 * model.V.dofmap.index_map.size_global), "ranks": comm.size,
           "setup_s": round(t_setup, 3)}
    try:
        model.solve_path(0.9, StepperOptions(dt_initial=0.3, dt_min=0.1, dt_max=0.3))
    except Exception as exc:  # a solver that cannot do the problem is recorded, not hidden
        out.update({"converged": False, "error": str(exc).splitlines()[0][:300]})
        return out
    snap = model.snapshot()
    best = None
    for _ in range(repeat):
        model.restore(snap)
        t0 = time.perf_counter()
        rep = model.step(1.0, 0.1)
        total = time.perf_counter() - t0
        if not rep.converged:
            out.update({"converged": False, "error": rep.summary()[:300]})
            return out
        it = max(rep.iterations, 1)
        row = {
            "iterations": rep.iterations,
            "residual_ms": 1e3 * rep.time_residual_s / (rep.iterations + 1),
            "jacobian_ms": 1e3 * rep.time_jacobian_s / it,
            "linear_ms": 1e3 * rep.time_linear_s / it,
            "newton_iteration_ms": 1e3 * total / it,
            "linear_iterations": rep.linear_iterations,
        }
        best = row if best is None else {k: min(best[k], row[k]) if k.endswith("_ms") else row[k] for k in row}
    out.update({"converged": True, **{k: (round(v, 2) if k.endswith("_ms") else v) for k, v in best.items()}})
    return out


def markdown_table(result: dict) -> str:
    """The results as a markdown table (ms per Newton iteration and its parts)."""
    lines = ["| elements | degree | dofs | solver | residual ms | Jacobian ms | linear ms | Newton iteration ms |",
             "| ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: |"]
    for r in result["results"]:
        if r.get("converged"):
            lines.append(f"| {r['elements']} | P{r['degree']} | {r['dofs']} | {r['solver']} | {r['residual_ms']:.1f} | "
                         f"{r['jacobian_ms']:.1f} | {r['linear_ms']:.1f} | {r['newton_iteration_ms']:.1f} |")
        else:
            lines.append(f"| {r['elements']} | P{r['degree']} | {r['dofs']} | {r['solver']} | failed: "
                         f"{r.get('error', '')[:60]} | | | |")
    return "\n".join(lines)


def run_braid(degree: int) -> dict:
    """The default braid: zero residual unloaded, then its sag under gravity with the hub clamped."""
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    bm = build_braid_mesh(comm=comm, coordinate_degree=degree, with_diagnostics=False)
    t_mesh = time.perf_counter() - t0
    d = bm.params.wire_diameter_mm
    t0 = time.perf_counter()
    model = BeamModel(bm.mesh, BeamSection.circular(d), vertex_tags=bm.vertex_tags, cell_tags=bm.wire_tags,
                      reference_normal=bm.normals, prefix=f"bench_braid{degree}_")
    r = model.residual_array("static")
    t_model = time.perf_counter() - t0
    scale = model.section.EA_N + model.section.EI2_Nmm2 / model.h_min
    res = math.sqrt(comm.allreduce(float(r @ r), op=MPI.SUM)) / scale
    model.clamp(tags.HUB)
    model.add_gravity()
    t0 = time.perf_counter()
    recs = model.solve_path(1.0)
    t_solve = time.perf_counter() - t0
    sag = comm.allreduce(float(np.abs(model.w.x.array.reshape(-1, 6)[:, :3]).max()), op=MPI.MAX)
    return {"case": "braid gravity sag", "degree": degree, "elements": int(model.n_cells_global),
            "dofs": int(6 * model.V.dofmap.index_map.size_global), "ranks": comm.size, "wire_diameter_mm": d,
            "unloaded_residual_over_scale": res, "mesh_s": round(t_mesh, 3), "model_s": round(t_model, 3),
            "solve_s": round(t_solve, 3), "steps": len(recs), "newton_iterations": int(sum(x.iterations for x in recs)),
            "max_displacement_mm": sag}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, nargs="+", default=[1000, 10000, 20000, 40000])
    ap.add_argument("--degrees", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=list(SOLVERS))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "beam_newton.json"))
    ap.add_argument("--table", metavar="JSON", help="print a results file as a markdown table and exit")
    ap.add_argument("--braid", action="store_true", help="run the braid check instead of the sweep")
    args = ap.parse_args(argv)
    if args.table:
        print(markdown_table(json.loads(Path(args.table).read_text())))
        return {}
    comm = MPI.COMM_WORLD
    rows = []
    if args.braid:
        for p in args.degrees:
            rows.append(run_braid(p))
            if comm.rank == 0:
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    for n in ([] if args.braid else args.elements):
        for p in args.degrees:
            for s in args.solvers:
                row = run_case(n, p, s, args.repeat)
                rows.append(row)
                if comm.rank == 0:
                    print(json.dumps(row), file=sys.stderr, flush=True)
    commit = git_commit(short=True)
    result = {
        "benchmark": "beam Newton iteration cost",
        "command": "python " + " ".join([Path(sys.argv[0]).name if sys.argv else "bench_beam.py", *(argv or sys.argv[1:])]),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "commit": commit,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "ranks": comm.size, "load_average": list(os.getloadavg()),
                    "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
        "repeat": args.repeat,
        "problem": ("default braid, hub clamped, gravity" if args.braid else
                    "16 braid-like Nitinol wires (d = 0.03 mm), clamped, tip load PL^2/EI ~ 2; step 0.9 -> 1.0"),
        "note": "minima over the repeats on a shared machine; per-evaluation residual and Jacobian times",
        "results": rows,
    }
    if comm.rank == 0:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
