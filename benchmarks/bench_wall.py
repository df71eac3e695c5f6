"""Cost of a wall Newton iteration, and the accuracy/cost comparison of bending formulations.

Two parts, both written to ``--out`` (default ``benchmarks/results/wall.json``):

* ``sizes``: the production wall (Yeoh, nearly incompressible, P1 + HHJ
  moments, condensed thickness stretch, MUMPS LDL^T) on the bundled Case I
  at its default resolution and on a sidewall-aneurysm stand-in (a sphere of
  radius 3.5 mm fused on a 3.5 mm tube, 20 mm long, both ends clamped) at
  several mesh sizes, under the mean blood pressure 0.0133 MPa. Per Newton iteration: ``residual_ms`` (assembly, with the
  thickness-stretch condensation), ``jacobian_ms`` (assembly),
  ``linear_ms`` (numeric factorization and solve; symbolic analysis is done
  once per pattern), and ``newton_iteration_ms`` (the whole SNES solve from
  rest divided by its iterations). Each is the minimum over ``--repeat``
  runs (the machine is shared); wall-clock and process CPU time are both
  recorded.
* ``formulations``: for each bending treatment (HHJ on P1, hinge energy on
  P1, HHJ on P2, membrane only), the clamped-plate centre-deflection error
  at three meshes (observed order), the per-iteration cost on the ~10k
  triangle vessel, and the cold JIT compile time of its forms.

    .venv/bin/python benchmarks/bench_wall.py                    # everything (several minutes)
    .venv/bin/python benchmarks/bench_wall.py --part sizes --targets 10000 --repeat 2
    .venv/bin/python benchmarks/bench_wall.py --part formulations --formulations hhj-p1 hinge-p1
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
import tempfile
import time
from pathlib import Path

from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy, wall_mesh
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import sphere_on_tube
from contour_fenicsx.wall.verification import plate_deflection

FORMULATIONS = {
    "hhj-p1": {"degree": 1, "bending": "hhj"},
    "hinge-p1": {"degree": 1, "bending": "hinge"},
    "hhj-p2": {"degree": 2, "bending": "hhj"},
    "membrane-p1": {"degree": 1, "bending": "none"},
}
PRESSURE_MPA = 0.0133  # 100 mmHg
SAC_R, VESSEL_R, VESSEL_L = 3.5, 1.75, 20.0


def vessel_area() -> float:
    """Approximate area of the sphere-on-tube stand-in (mm^2) for choosing the edge length."""
    return 4 * math.pi * SAC_R**2 * 0.85 + 2 * math.pi * VESSEL_R * VESSEL_L


def edge_for(target_triangles: int) -> float:
    """Edge length giving about ``target_triangles`` (equilateral triangles, gmsh's sizing)."""
    return math.sqrt(vessel_area() / (0.5 * target_triangles))


def machine() -> dict:
    info = {"platform": platform.platform(), "python": sys.version.split()[0], "cpus": os.cpu_count()}
    try:
        info["cpu"] = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    info["load_average"] = os.getloadavg()
    return info


def commit() -> str:
    return git_commit() or "unknown"


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t):
    w, c = _clock()
    return w - t[0], c - t[1]


def time_iteration(model, solver, repeat: int) -> dict:
    """Minimum wall/CPU time of residual, Jacobian and linear solve at the current state."""
    ksp = solver.snes.getKSP()
    b = solver.b.duplicate()
    x = solver.b.duplicate()
    out = {}
    res, jac, lin = [], [], []
    for _ in range(repeat):
        t = _clock()
        solver.residual_norm()
        res.append(_since(t))
        t = _clock()
        A = solver.assemble_jacobian()
        jac.append(_since(t))
        solver.b.copy(b)
        ksp.setOperators(A)
        t = _clock()
        ksp.solve(b, x)
        lin.append(_since(t))
    for name, vals in (("residual", res), ("jacobian", jac), ("linear", lin)):
        out[f"{name}_ms"] = 1e3 * min(v[0] for v in vals)
        out[f"{name}_cpu_ms"] = 1e3 * min(v[1] for v in vals)
    b.destroy()
    x.destroy()
    return out


def case_mesh(case: str):
    """The bundled anatomy ``case`` at its default resolution, as a wall mesh."""
    comm = MPI.COMM_WORLD
    an = get_anatomy(case, comm=comm)
    return wall_mesh(an if comm.rank == 0 else None, comm)


def vessel_row(target: int | str, repeat: int, formulation: str = "hhj-p1", *, jit_dir: str | None = None) -> dict:
    """Cost row on the sphere-on-tube with about ``target`` triangles, or on bundled case ``target``."""
    comm = MPI.COMM_WORLD
    t = _clock()
    if isinstance(target, str):
        h = None
        sm = case_mesh(target)
    else:
        h = edge_for(target)
        sm = sphere_on_tube(comm, sac_radius=SAC_R, vessel_radius=VESSEL_R, vessel_length=VESSEL_L, h=h)
    t_mesh = _since(t)[0]
    f = FORMULATIONS[formulation]
    model = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, options=WallOptions(**f), pressure_MPa=PRESSURE_MPA)
    opts = SolverOptions(linear_solver="mumps", atol=1e-10, rtol=1e-9, petsc_options={"pc_type": "cholesky"})
    t = _clock()
    solver = NonlinearSolver(model.residual_form(), model.U, J=[[model.jacobian_form()]], bcs=model.bcs,
                             contributions=model.contributions(), options=opts, prefix=f"bench_{formulation}_{target}_",
                             jit_options={"cache_dir": jit_dir} if jit_dir else None)
    t_compile = _since(t)[0]
    newton = []
    rep = None
    for _ in range(repeat):
        model.U.x.array[:] = 0.0
        if model.lambda3 is not None:
            model.lambda3.x.array[:] = 1.0
        t = _clock()
        rep = solver.solve()
        w, c = _since(t)
        newton.append((w / max(rep.iterations, 1), c / max(rep.iterations, 1)))
        if not rep.converged:
            break
    model.U.x.array[:] = 0.0  # time the pieces at rest (the same for every formulation)
    row = {
        "formulation": formulation,
        "mesh": f"case {target} (default resolution)" if isinstance(target, str) else "sphere on tube",
        "target_triangles": target,
        "edge_length_mm": h,
        "n_triangles": sm.mesh.topology.index_map(2).size_global,
        "n_dofs": model.W.dofmap.index_map.size_global * model.W.dofmap.index_map_bs,
        "matrix_nonzeros": int(solver.A.getInfo()["nz_used"]),
        "mesh_s": t_mesh,
        "form_compile_s": t_compile,
        "newton_converged": bool(rep.converged),
        "newton_summary": rep.summary(),
        "newton_iterations": rep.iterations,
        "newton_iteration_ms": 1e3 * min(v[0] for v in newton),
        "newton_iteration_cpu_ms": 1e3 * min(v[1] for v in newton),
    }
    row.update(time_iteration(model, solver, repeat))
    solver.destroy()
    return row


def plate_errors(formulation: str, ns=(4, 8, 16)) -> dict:
    f = FORMULATIONS[formulation]
    errs = []
    for n in ns:
        r = plate_deflection(comm=MPI.COMM_WORLD, radius=10.0, thickness=0.1, edge_length=10.0 / n, C10=0.8,
                             C20=2.2, C30=6.0, D1=0.04, incompressible=True, degree=f["degree"], bending=f["bending"])
        errs.append(float(r["w"] / r["w_ref"] - 1.0) if r["converged"] else float("nan"))
    orders = [math.log2(abs(errs[i] / errs[i + 1])) if errs[i + 1] else float("nan") for i in range(len(errs) - 1)]
    return {"plate_h_over_a": [1.0 / n for n in ns], "plate_rel_error": errs, "plate_observed_order": orders}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=["all", "sizes", "formulations"], default="all")
    p.add_argument("--targets", type=int, nargs="+", default=[3500, 10000, 40000, 100000],
                   help="approximate triangle counts of the vessel stand-in")
    p.add_argument("--cases", nargs="*", default=["I"], help="bundled anatomies at their default resolution")
    p.add_argument("--formulations", nargs="+", default=list(FORMULATIONS), choices=list(FORMULATIONS))
    p.add_argument("--comparison-target", type=int, default=10000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "wall.json"))
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    out_path = Path(a.out)
    result = json.loads(out_path.read_text()) if out_path.exists() else {}
    result.update({"benchmark": "wall", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "commit": commit(),
                   "command": " ".join([Path(sys.executable).name, *sys.argv]), "machine_before": machine(),
                   "pressure_MPa": PRESSURE_MPA,
                   "notes": "minimum over repeats; the 2-core machine is shared with other jobs (see load "
                            "averages), wall-clock times are noisy; CPU times are the process's own"})
    if a.part in ("all", "sizes"):
        rows = []
        for target in [*a.cases, *a.targets]:
            row = vessel_row(target, a.repeat)
            print(json.dumps(row), file=sys.stderr, flush=True)
            rows.append(row)
        result["sizes"] = rows
    if a.part in ("all", "formulations"):
        comp = result.get("formulations", {})
        for name in a.formulations:
            with tempfile.TemporaryDirectory() as jit_dir:
                cost = vessel_row(a.comparison_target, a.repeat, name, jit_dir=jit_dir)
            entry = {"cost": cost}
            if name != "membrane-p1":  # a flat membrane has no bending stiffness: the plate is singular
                entry.update(plate_errors(name))
            print(name, json.dumps(entry), file=sys.stderr, flush=True)
            comp[name] = entry
        result["formulations"] = comp
    result["machine_after"] = machine()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
