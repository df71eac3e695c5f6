"""Crimping prototype (stage 0 of the release), two ways of getting the braid into the lumen.

* ``squeeze``: a coaxial rigid cylinder shrinks around the undeployed braid,
  hub held (the issue's description);
* ``pull``: the lumen has its final radius and the hub is pulled back into
  it, so the braid enters over the rounded tip progressively, the way
  devices are loaded into an introducer.

Measures how far an implicit (Newmark, viscous-regularized) contact-resolved
crimp of a reduced braid gets in a wall-clock budget: steps, step cuts,
Newton iterations, time per iteration, progress (catheter radius reached, or
length pulled in and the share of the wire inside the lumen) and the
largest penetration, for each configuration (exact penalty onset vs. the C1
onset ``smoothing_mm``, penalty scaling, damping). Results go to
``benchmarks/results/crimp.json`` (or ``--out``).

    .venv/bin/python benchmarks/bench_crimp.py [--mode squeeze|pull] [--wires-per-layer 12] [--budget-s 150]

Not a test: a measurement that says how far the staged deployment's first
stage is from the time targets of issue 7 (see docs/deploy.md).
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WIRE, CatheterLumen, default_laws
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import ConvergenceError
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions

CONFIGS = {
    # name: (smoothing in wire radii, wire-wire penalty scale, catheter penalty scale, Rayleigh alpha 1/s)
    "exact-onset": (0.0, 1.0, 0.01, 2.0e6),
    "c1-onset": (0.2, 0.1, 0.01, 2.0e6),
}


#: Step rows kept in the results file (evenly spaced, plus the last one).
MAX_ROWS = 200


class _Budget(Exception):
    pass


def crimp(name: str, *, wires_per_layer: int, budget_s: float, crimp_radius_mm: float, comm,
          dt_max: float = 0.02, mode: str = "squeeze") -> dict:
    g0_r, ws, cs, alpha = CONFIGS[name]
    p = BraidParameters(wires_per_layer=wires_per_layer)
    r_wire = 0.5 * p.wire_diameter_mm
    bm = build_braid_mesh(p, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = BeamModel(bm.mesh, BeamSection.circular(p.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals,
                     dynamics=NewmarkParameters.from_spectral_radius(0.9),
                     damping=RayleighDamping(alpha_per_s=alpha), max_rotation_increment=0.5)
    beam.set_mode("dynamic")
    hub = bm.proximal_pole.mean(axis=0)
    d = bm.distal_pole.mean(axis=0) - hub
    d /= np.linalg.norm(d)
    laws = default_laws(wire_radius_mm=r_wire, mu=0.0)
    laws.scale_penalties(cs, pair_types=[WIRE_CATHETER])
    laws.scale_penalties(ws, pair_types=[WIRE_WIRE])
    for k in laws.pair_types():
        laws.set(k, dataclasses.replace(laws[k], smoothing_mm=g0_r * r_wire))
    nc = bm.mesh.topology.index_map(1).size_local
    c2v = bm.mesh.topology.connectivity(1, 0).array.reshape(-1, 2)[:nc]
    seg = np.linalg.norm(beam.X_vertices[c2v[:, 1]] - beam.X_vertices[c2v[:, 0]], axis=1)
    wire_length = comm.allreduce(float(seg.sum()), op=MPI.SUM) / p.n_wires
    if mode == "squeeze":
        r0 = 0.5 * p.device_diameter_mm + 0.1
        cath = CatheterLumen(hub - d, d, r0, 40.0)

        def path(t):
            s = min(max(t, 0.0), 1.0)
            s = s * s * (3 - 2 * s)
            return r0 + (crimp_radius_mm - r0) * s, 40.0

        hub_path = lambda t: np.zeros(3)  # noqa: E731
        pull = 0.0
    else:
        back = 30.0
        tip = back - 0.15  # the tip face just proximal of the wires leaving the hub
        r0 = crimp_radius_mm
        cath = CatheterLumen(hub - back * d, d, r0, tip, wall_thickness_mm=0.2)
        pull = 0.55 * wire_length
        path = lambda t: (r0, tip)  # noqa: E731
        hub_path = lambda t: -pull * min(max(t, 0.0), 1.0) * d  # noqa: E731

    def progress(t):
        x = beam.vertex_positions()
        z = (x - cath.axis_point) @ d
        inside = comm.allreduce(int(np.count_nonzero(z[: beam.owned_vertices] <= cath.tip_mm)), op=MPI.SUM)
        return inside / bm.mesh.topology.index_map(0).size_global

    system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=r_wire,
                          catheter=cath, laws=laws, hub_path=hub_path, catheter_path=path,
                          max_penetration_mm=r_wire)
    rows = []
    tic = time.perf_counter()

    def on_step(rec):
        st = system.last_state.summary
        rows.append({"t": rec.t, "dt": rec.dt, "iterations": rec.iterations, "cuts": rec.cuts,
                     "catheter_radius_mm": path(rec.t)[0], "pulled_mm": pull * rec.t,
                     "fraction_of_vertices_in_lumen": progress(rec.t) if mode == "pull" else None,
                     "max_penetration_mm": st["max_penetration_mm"],
                     "active_points": {k: v["active_points"] for k, v in st["pairs"].items()}})
        if time.perf_counter() - tic > budget_s:
            raise _Budget

    stepper = AdaptiveStepper(system, StepperOptions(dt_initial=min(0.01, dt_max), dt_min=1e-6, dt_max=dt_max, easy_iterations=6),
                              label=f"crimp[{name}]", on_step=on_step)
    outcome = "completed"
    try:
        stepper.run(0.0, 1.0)
    except _Budget:
        outcome = "budget exhausted"
    except ConvergenceError as exc:
        outcome = f"failed: {exc}"
    wall = time.perf_counter() - tic
    its = system.newton_iterations
    accepted = sum(r["iterations"] for r in rows)
    return {
        "config": name, "mode": mode, "smoothing_wire_radii": g0_r, "wire_length_mm": wire_length,
        "pull_length_mm": pull, "wire_wire_penalty_scale": ws,
        "catheter_penalty_scale": cs, "rayleigh_alpha_per_s": alpha, "dt_max": dt_max,
        "n_wires": p.n_wires, "n_cells": bm.mesh.topology.index_map(1).size_global, "outcome": outcome,
        "wall_time_s": wall, "accepted_steps": len(rows), "step_cuts": sum(r["cuts"] for r in rows),
        "newton_iterations_total": its, "newton_iterations_in_accepted_steps": accepted,
        "time_per_newton_iteration_s": system.timers["solve_s"] / max(its, 1),
        "timers_s": dict(system.timers),
        "crimp_fraction_reached": rows[-1]["t"] if rows else 0.0,
        "catheter_radius_reached_mm": rows[-1]["catheter_radius_mm"] if rows else r0,
        "pulled_mm": rows[-1]["pulled_mm"] if rows else 0.0,
        "fraction_of_vertices_in_lumen": rows[-1]["fraction_of_vertices_in_lumen"] if rows else None,
        "catheter_radius_start_mm": r0, "catheter_radius_target_mm": crimp_radius_mm,
        "max_penetration_mm": max((r["max_penetration_mm"] for r in rows), default=0.0),
        "wire_radius_mm": r_wire, "steps_recorded_every": max(1, len(rows) // MAX_ROWS),
        "steps": rows[:: max(1, len(rows) // MAX_ROWS)] + rows[-1:],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wires-per-layer", type=int, default=12)
    ap.add_argument("--budget-s", type=float, default=150.0, help="wall-clock budget per configuration")
    ap.add_argument("--crimp-radius-mm", type=float, default=0.3)
    ap.add_argument("--dt-max", type=float, default=0.02, help="largest step (fraction of the crimp path)")
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--mode", choices=("squeeze", "pull"), default="squeeze")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "crimp.json"))
    a = ap.parse_args()
    comm = MPI.COMM_WORLD
    # compile the Numba kernels outside the budget (they are cached on disk afterwards)
    crimp(a.configs[0], wires_per_layer=4, budget_s=5.0, crimp_radius_mm=a.crimp_radius_mm, comm=comm, mode=a.mode)
    results = [crimp(c, wires_per_layer=a.wires_per_layer, budget_s=a.budget_s, crimp_radius_mm=a.crimp_radius_mm,
                     comm=comm, dt_max=a.dt_max, mode=a.mode) for c in a.configs]
    commit = git_commit()
    doc = {"benchmark": "crimp", "mode": a.mode, "ranks": comm.size, "machine": platform.node(), "commit": commit,
           "budget_s": a.budget_s, "results": results}
    if comm.rank == 0:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(doc, indent=1, default=float))
        for r in results:
            where = (f"catheter radius {r['catheter_radius_start_mm']:.2f} -> {r['catheter_radius_reached_mm']:.3f} mm "
                     f"(target {r['catheter_radius_target_mm']})" if r["mode"] == "squeeze" else
                     f"pulled {r['pulled_mm']:.2f} of {r['pull_length_mm']:.2f} mm, "
                     f"{100 * (r['fraction_of_vertices_in_lumen'] or 0):.0f} % of the vertices in the lumen")
            print(f"{r['config']} ({r['mode']}): {r['outcome']}; {r['accepted_steps']} steps, {r['step_cuts']} cuts, "
                  f"{r['newton_iterations_total']} Newton its ({r['time_per_newton_iteration_s']:.3f} s each); "
                  f"{where}; max penetration {r['max_penetration_mm']:.2e} mm")


if __name__ == "__main__":
    main()
