"""What do superelastic wires cost per Newton iteration of a deployment, against elastic ones, on the same state?

From the stage checkpoints of a finished superelastic deployment (``deploy --case I --preset quick``; its
``checkpoints/`` folder), the coupled system of each wire material is placed and restored to the state after
a stage: the superelastic one as the run left it (fibre histories included), the elastic one to the same
beam, wall and contact state with the elastic section (no fibre history, no inelastic strains). From there
both take the next stage's first step (the blooming after ``approach``: the tip retracting over the crimped
device; the pole release after ``blooming``: the hub let go in the sac), measured two ways: ``fixed_state``,
``--iterations`` evaluations of residual (the section law in full), Jacobian and linear solve at the step's
starting iterate (the same work for both materials, no path of iterates; the headline), and ``newton``,
exactly ``--iterations`` Newton iterations (the tolerances set to zero). Each is repeated ``--repeats``
times, the two materials alternating (on a shared machine the load changes by the minute: whole runs of the
same computation took 207 and 339 CPU seconds). Recorded per material: wall and CPU time per iteration
(medians over the repeats) and the parts (residual, Jacobian, linear solve), the superelastic section
update's share, and the ratios superelastic / elastic (the headline: the median of each repeat's ratio).
Results: ``benchmarks/results/superelastic_cost_quick_I.json``.

    cd benchmarks && ../.venv/bin/python bench_superelastic.py --run RUN_FOLDER [--iterations 6] [--repeats 5]

``--seat ELASTIC_RUN SUPERELASTIC_RUN`` instead puts the metrics of two whole deployments (``deploy --case I
--preset quick --out DIR``, one with ``--set wire_material=elastic``) side by side:
``benchmarks/results/superelastic_seat_quick_I.json``.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import csv
import json
import os
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy import stages, system_state
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.resume import CRIMPED_STATE_FILE, read_stage_meta, saved_parameters
from contour_fenicsx.deploy.wire_material import superelastic_hook
from contour_fenicsx.log import configure

#: The stage whose checkpoint each measurement starts from -> the stage whose first step it takes.
NEXT = {"settle": "approach", "approach": "blooming", "blooming": "release"}
MATERIALS = ("elastic", "superelastic")


def _read_meta_any_material(*args, **kwargs):
    """:func:`read_crimped_state_meta` that lets the elastic system take the superelastic run's crimped state."""
    kwargs["wire_material"] = None
    return _read_meta(*args, **kwargs)


_read_meta = stages.read_crimped_state_meta


def restored(material: str, run: Path, stage: str, comm, *, anatomy: str) -> tuple[Deployment, float, float]:
    """A deployment of ``material`` placed and restored to the state after ``stage`` of ``run``'s checkpoints,
    set up for the next stage's first step; returns (deployment, its time, the step)."""
    ck = run / "checkpoints"
    params = saved_parameters(ck, wire_material=material)
    bundled = anatomy in ("I", "II", "III")
    an = get_anatomy(anatomy, comm=comm, edge_length_mm=params.wall_edge_length_mm if bundled else None)
    dep = Deployment(params, an, comm=comm, checkpoint_dir=ck)
    stages.read_crimped_state_meta = _read_meta_any_material
    try:
        dep.place(ck / CRIMPED_STATE_FILE)
    finally:
        stages.read_crimped_state_meta = _read_meta
    system = dep._system
    if material == "elastic":  # the same beam, wall and contact state; an elastic section has no fibre history
        def restore(data: Any, scalars: dict) -> None:
            system_state.restore_checkpoint_data(system, data, dict(scalars, beam_hooks=[]))

        setattr(system, "restore_checkpoint_data", restore)  # noqa: B010
    meta = read_stage_meta(ck, stage)
    assert meta is not None, f"no checkpoint of {stage} in {ck}"
    dep._load_checkpoint(stage, meta)
    if material == "elastic":
        system.beam.Gamma_p.assign(0.0)
        system.beam.K_p.assign(0.0)
    p, t, s = dep.p, dep.t, dep._schedule()
    if NEXT[stage] == "approach":
        s.t["approach"] = (t, t + p.approach_time_s)
        dt = min(p.axial_step_mm * 10 * p.approach_time_s / s.approach_mm, p.approach_time_s)
    elif NEXT[stage] == "blooming":
        s.t["blooming"] = (t, t + p.blooming_time_s)
        travel = abs(s.blooming_hub_mm - s.blooming_tip_mm)
        dt = 0.1 * p.axial_step_mm * p.blooming_time_s / travel
    else:
        dep._release_hub(t=t)
        dep._release_laws()
        dt = p.release_time_s / 200
    return dep, t, dt


def measure(dep: Deployment, t: float, dt: float, snap: dict, iterations: int) -> dict:
    """Time one step of exactly ``iterations`` Newton iterations from ``snap`` (collective)."""
    system = dep._system
    hook = superelastic_hook(system.beam)
    spent = [0.0]
    if hook is not None and not hasattr(hook, "_timed"):
        prepare = hook.prepare

        def timed() -> None:
            tic = time.perf_counter()
            prepare()
            spent[0] += time.perf_counter() - tic

        setattr(hook, "prepare", timed)  # the solver calls the instance's prepare: time it  # noqa: B010
        setattr(hook, "_timed", spent)  # noqa: B010
    if hook is not None:
        spent = getattr(hook, "_timed")  # noqa: B009
        spent[0] = 0.0
    system.restore(snap)
    system.prepare(t + dt, dt)
    snes = system.solver.snes
    snes.setConvergenceTest("default")
    snes.setTolerances(rtol=0.0, atol=0.0, stol=0.0, max_it=iterations)
    dep.comm.barrier()
    patterns = system.solver.pattern_updates
    tic, cpu = time.perf_counter(), time.process_time()
    report = system.solver.solve()
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    n = max(report.iterations, 1)
    return {"iterations": report.iterations, "wall_s": wall, "per_iteration_s": wall / n,
            "cpu_per_iteration_s": cpu / n, "pattern_updates": system.solver.pattern_updates - patterns,
            "residual_s": report.time_residual_s / n, "jacobian_s": report.time_jacobian_s / n,
            "linear_s": report.time_linear_s / n, "section_update_s": spent[0] / n,
            "residual_norms": [float(r) for r in report.residual_norms[:3]]}


def working_tree() -> str | None:
    """``git diff --shortstat HEAD`` of this checkout (the changes the commit does not hold yet), or ``None``."""
    try:
        out = subprocess.run(["git", "diff", "--shortstat", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or "clean"


#: The metrics the seat comparison lists (with every stage's steps, cuts and Newton iterations).
SEAT_KEYS = ("wire_material", "in_equilibrium", "eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2",
             "A_contact_final_mm2", "neck_metal_coverage", "neck_pore_density_per_mm2", "neck_mean_pore_diameter_mm",
             "u_tip_final_mm", "u_tip_axial_final_mm", "hub_height_above_neck_mm", "max_penetration_mm",
             "max_penetration_history_mm", "kinetic_energy_final_mJ", "residual_norm_final", "n_steps",
             "forced_steps", "newton_iterations", "wall_time_s", "rim_covered_points", "rim_points",
             "device_extent", "max_martensite_fraction", "max_martensite_fraction_at",
             "max_fibre_martensite_fraction", "max_wire_strain", "max_wire_strain_at", "wire_peaks")


#: Metrics that differ between two runs of the same computation (timings, folders, this sitting's facts).
VOLATILE = ("wall_time", "timers", "timed_wall_time_s", "crimped_state", "resumed")


def _differences(a: dict, b: dict, path: str = "") -> list[str]:
    """The keys (paths) where two metrics differ, ignoring :data:`VOLATILE` ones and keys only ``b`` has."""
    out = []
    for k, v in a.items():
        if any(x in k for x in VOLATILE):
            continue
        if k not in b:
            out.append(f"{path}{k} (missing)")
        elif isinstance(v, dict) and isinstance(b[k], dict):
            out += _differences(v, b[k], f"{path}{k}/")
        elif v != b[k]:
            out.append(f"{path}{k}")
    return out


def seat(elastic: Path, superelastic: Path, out: Path, *, baseline: Path | None = None, note: str = "") -> None:
    """The metrics of two finished runs side by side (one per wire material), written to ``out``.

    ``baseline``: a run of the code before the superelastic wires (elastic); the elastic run must have its
    metrics (every one but the timings) and its ``history.csv`` rows exactly.
    """
    runs = {}
    for name, folder in (("elastic", elastic), ("superelastic", superelastic)):
        m = json.loads((folder / "metrics.json").read_text())
        if m.get("wire_material") != name:
            raise SystemExit(f"{folder}: wire_material is {m.get('wire_material')!r}, expected {name!r}")
        runs[name] = {k: m.get(k) for k in SEAT_KEYS} | {
            "stages": {s: {k: r[k] for k in ("steps", "cuts", "newton_iterations", "wall_time_s")}
                       for s, r in m["stages"].items()},
            "wall_time_per_newton_iteration_s": m["wall_time_s"] / max(m["newton_iterations"], 1),
            "folder": str(folder.resolve())}
    check = None
    if baseline is not None:
        base = json.loads((baseline / "metrics.json").read_text())
        el = json.loads((elastic / "metrics.json").read_text())
        with open(baseline / "history.csv") as f, open(elastic / "history.csv") as g:
            hb, he = list(csv.DictReader(f)), list(csv.DictReader(g))
        rows_equal = len(hb) == len(he) and all(all(rb[k] == re_[k] for k in rb) for rb, re_ in zip(hb, he))
        check = {"baseline": str(baseline.resolve()), "metrics_that_differ": _differences(base, el),
                 "history_rows": len(hb), "history_rows_equal": rows_equal}
    result = {"benchmark": "bench_superelastic --seat", "commit": git_commit(), "working_tree": working_tree(),
              "machine": machine(),
              "ranks": 1, "command": "tools/contour deploy --case I --preset quick --json --out DIR "
              "[--set wire_material=elastic]", "note": note, "runs": runs, "elastic_against_baseline": check}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")


def measure_fixed(dep: Deployment, t: float, dt: float, snap: dict, iterations: int) -> dict:
    """Time ``iterations`` evaluations of residual, Jacobian and linear solve at one state (collective).

    The state stays the step's starting iterate, so both materials do the same work every time (no path of
    iterates, no contact pattern changes between them); the section law runs in full at every residual, as at
    a new Newton iterate (its second call, before the Jacobian, finds the strains unchanged).
    """
    system = dep._system
    hook = superelastic_hook(system.beam)
    system.restore(snap)
    system.prepare(t + dt, dt)
    sol = system.solver
    ksp = sol.snes.getKSP()
    dx = sol.x.duplicate()
    parts = {"residual_s": 0.0, "jacobian_s": 0.0, "linear_s": 0.0}
    dep.comm.barrier()
    tic, cpu = time.perf_counter(), time.process_time()
    for _ in range(iterations):
        if hook is not None:
            hook._prepared = None  # a new iterate
        t0 = time.perf_counter()
        sol.residual_norm()
        t1 = time.perf_counter()
        J, P = sol.snes.getJacobian()[:2]  # the operators Newton factorizes (the symbolic analysis is kept)
        sol._jacobian_cb(sol.snes, sol.x, J, P)
        t2 = time.perf_counter()
        ksp.setOperators(J, P)
        ksp.solve(sol.b, dx)
        t3 = time.perf_counter()
        parts["residual_s"] += t1 - t0
        parts["jacobian_s"] += t2 - t1
        parts["linear_s"] += t3 - t2
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    dx.destroy()
    return {"per_iteration_s": wall / iterations, "cpu_per_iteration_s": cpu / iterations,
            **{k: v / iterations for k, v in parts.items()}}


def _summary(rows: dict[str, list[dict]], keys: tuple[str, ...]) -> dict:
    """Medians per material and the ratios superelastic / elastic (see :func:`main`)."""
    out: dict[str, Any] = {}
    for m in MATERIALS:
        out[m] = {k: statistics.median(r[k] for r in rows[m]) for k in keys}
        out[m]["per_iteration_s_all"] = [r["per_iteration_s"] for r in rows[m]]
    # the load drifts: the ratio of each repeat's two measurements (taken one after the other), their median,
    # is the headline; the ratio of the medians and of the fastest repeats are given too
    paired = [r["per_iteration_s"] / e["per_iteration_s"] for r, e in zip(rows["superelastic"], rows["elastic"])]
    out["ratio_per_iteration_paired"] = paired
    out["ratio_per_iteration"] = statistics.median(paired)
    out["ratio_of_medians"] = out["superelastic"]["per_iteration_s"] / out["elastic"]["per_iteration_s"]
    out["ratio_of_fastest"] = (min(r["per_iteration_s"] for r in rows["superelastic"])
                               / min(r["per_iteration_s"] for r in rows["elastic"]))
    out["ratio_cpu_per_iteration"] = statistics.median(
        r["cpu_per_iteration_s"] / e["cpu_per_iteration_s"] for r, e in zip(rows["superelastic"], rows["elastic"]))
    return out


def main() -> None:
    """Measure and write the results."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, help="a superelastic deploy run folder (with checkpoints/)")
    ap.add_argument("--seat", type=Path, nargs=2, metavar=("ELASTIC_RUN", "SUPERELASTIC_RUN"),
                    help="put the metrics of two whole runs side by side instead")
    ap.add_argument("--anatomy", default="I", help="the run's anatomy: a bundled case (I, II, III) or a folder")
    ap.add_argument("--stages", nargs="+", default=["approach", "blooming"], choices=list(NEXT))
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="with --seat: a run of the code before the superelastic wires (the elastic run must equal it)")
    ap.add_argument("--note", default="", help="with --seat: how the runs were made (load, code state)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.seat is not None:
        seat(*args.seat, args.out or Path("results/superelastic_seat_quick_I.json"), baseline=args.baseline,
             note=args.note)
        return
    if args.run is None:
        ap.error("give --run RUN_FOLDER (or --seat ELASTIC_RUN SUPERELASTIC_RUN)")
    args.out = args.out or Path("results/superelastic_cost_quick_I.json")
    configure(quiet=True)
    comm = MPI.COMM_WORLD
    result: dict[str, Any] = {
        "benchmark": "bench_superelastic", "commit": git_commit(), "working_tree": working_tree(), "machine": machine(),
        "ranks": comm.size, "run": str(args.run.resolve()), "anatomy": args.anatomy,
        "iterations_per_step": args.iterations, "repeats": args.repeats, "target_ratio": 1.15, "states": {}}
    for stage in args.stages:
        deps = {m: restored(m, args.run, stage, comm, anatomy=args.anatomy) for m in MATERIALS}
        snaps = {m: d[0]._system.snapshot() for m, d in deps.items()}
        rows: dict[str, list[dict]] = {m: [] for m in MATERIALS}
        fixed: dict[str, list[dict]] = {m: [] for m in MATERIALS}
        for m, (dep, t, dt) in deps.items():  # warm-up: form compilation, first factorization
            measure(dep, t, dt, snaps[m], args.iterations)
            measure_fixed(dep, t, dt, snaps[m], 1)
        for _ in range(args.repeats):
            for m, (dep, t, dt) in deps.items():
                fixed[m].append(measure_fixed(dep, t, dt, snaps[m], args.iterations))
                rows[m].append(measure(dep, t, dt, snaps[m], args.iterations))
        out: dict[str, Any] = {"next_stage": NEXT[stage], "t_s": deps["elastic"][1], "dt_s": deps["elastic"][2]}
        parts = ("per_iteration_s", "cpu_per_iteration_s", "residual_s", "jacobian_s", "linear_s")
        out["fixed_state"] = _summary(fixed, parts)
        out["newton"] = _summary(rows, parts + ("section_update_s",))
        for m in MATERIALS:
            out["newton"][m]["iterations"] = rows[m][0]["iterations"]
            out["newton"][m]["first_residual_norms"] = rows[m][0]["residual_norms"]
            out["newton"][m]["pattern_updates"] = [r["pattern_updates"] for r in rows[m]]
            hook = superelastic_hook(deps[m][0]._system.beam)
            out[m] = {"cells": int(deps[m][0]._system.beam.n_cells_global),
                      "max_martensite_fraction": None if hook is None else float(
                          comm.allreduce(float(hook.martensite_fraction().max(initial=0.0)), op=MPI.MAX))}
        result["states"][f"after_{stage}"] = out
        for dep, _, _ in deps.values():
            dep.close()
        if comm.rank == 0:
            for kind in ("fixed_state", "newton"):
                o = out[kind]
                print(f"after {stage}, {kind}: elastic {o['elastic']['per_iteration_s'] * 1e3:.1f} ms/iteration, "
                      f"superelastic {o['superelastic']['per_iteration_s'] * 1e3:.1f}: ratio "
                      f"{o['ratio_per_iteration']:.3f} (paired median; of medians {o['ratio_of_medians']:.3f}, "
                      f"of fastest {o['ratio_of_fastest']:.3f})", flush=True)
    result["machine"]["load_average_at_end"] = list(os.getloadavg())
    if comm.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
