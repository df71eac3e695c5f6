"""Crimp by the kinematic map, then the sheath retraction in free space: how fast does the implicit release go?

Stage 0 runs as in the deployment (:meth:`contour_fenicsx.deploy.stages.StagePhysics.crimp`:
the braid driven onto the crimped shape, then settled against the catheter);
then, from that crimped state and with the hub held, the catheter tip is
pulled back over the device at constant speed (no wall: the wires bloom into
free space), for a wall-clock budget per configuration. Recorded per
configuration: tip travel, steps, step cuts, Newton iterations, time per
iteration and in linear solves, largest penetration, and the wall time the
whole retraction would take at the measured rate. Results go to
``benchmarks/results/release.json`` (or ``--out``).

    .venv/bin/python benchmarks/bench_release.py [--wires-per-layer 4] [--budget-s 120]

Configurations ``grip-*`` hold the crimped part still inside the catheter with
the deployment's catheter grip (:class:`contour_fenicsx.deploy.grip.CatheterGrip`)
instead of resolving it by contact alone.

Not a test: a measurement of how far the implicit, contact-resolved release
is from the time targets of issue 7 (see docs/deploy.md).
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.beam.model import RayleighDamping
from contour_fenicsx.contact import CatheterLumen
from contour_fenicsx.deploy.crimp import load_beam_state
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.grip import CatheterGrip
from contour_fenicsx.deploy.options import contact_laws, solver_options
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.stages import device_beam
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import ConvergenceError
from contour_fenicsx.log import configure
from contour_fenicsx.meshes.braid import build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions
from contour_fenicsx.tags import HUB

#: name: (Newton predictor, friction coefficient of every pair, catheter grip on the crimped part)
CONFIGS = {
    "committed-start-mu0": (False, 0.0, False),
    "predictor-mu0": (True, 0.0, False),
    "predictor-mu0.05": (True, 0.05, False),
    "grip-mu0": (False, 0.0, True),
    "grip-mu0.05": (False, 0.05, True),
}
#: Tip speed of the retraction (mm per pseudo-second).
TIP_SPEED_MM_PER_S = 12.0


class _Budget(Exception):
    pass


def _largest_residuals(system, dt: float, n: int = 6) -> dict:
    """Retry the failing step once and report where its last residual sits (serial: local numbering).

    Returns the residual norms of that Newton solve and the largest entries
    of its final residual (component 0-2 translations, 3-5 rotations; axial
    position from the hub and distance from the axis of their vertex).
    """
    beam = system.beam
    snap = system.snapshot()
    rep = system.step(beam.t + dt, dt)
    out = {"dt_s": dt, "residual_norms_N": [float(r) for r in rep.residual_norms]}
    if system.comm.size == 1:
        b = system.solver.b.getArray(readonly=True)
        node_vertex = {int(nd): v for v, nd in enumerate(beam._vertex_node)}
        x = beam.vertex_positions()
        c = system.catheter
        top = []
        for i in np.argsort(-np.abs(b))[:n]:
            node, comp = divmod(int(i), 6)
            w = x[node_vertex[node]] - c.axis_point
            z = float(w @ c.axis_direction)
            top.append({"component": comp, "R": float(b[i]), "z_mm": z - 1.0,
                        "rho_mm": float(np.linalg.norm(w - z * c.axis_direction))})
        out.update(largest=top, tip_mm=float(c.tip_mm) - 1.0)
    system.restore(snap)
    return out


def release(dep: Deployment, crimped: Path, meta: dict, name: str, *, budget_s: float, comm,
            beta_s: float | None = None) -> dict:
    predictor, mu, use_grip = CONFIGS[name]
    p = dep.p
    bm = build_braid_mesh(dep.braid_params, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = device_beam(p, bm, wire_diameter_mm=dep.braid_params.wire_diameter_mm)
    if beta_s is not None:
        beam.set_damping(RayleighDamping(alpha_per_s=p.rayleigh_alpha_per_s, beta_s=beta_s))
    load_beam_state(crimped, beam)
    t0 = float(meta["t"])
    beam.t = t0
    hub, d = np.asarray(meta["hub"]), np.asarray(meta["axis"])
    L = float(meta["crimp_length_mm"])
    tip0 = 1.0 + L + 0.15
    laws = contact_laws(p, wire_radius_mm=dep.r_wire)
    for k in laws.pair_types():
        laws.set(k, dataclasses.replace(laws[k], mu=mu))
    cath = CatheterLumen(hub - d, d, p.catheter_radius_mm, tip0, wall_thickness_mm=p.catheter_wall_mm)

    def tip(t):
        return max(tip0 - TIP_SPEED_MM_PER_S * (t - t0), 1.0)

    grip = None
    if use_grip:
        grip = CatheterGrip(beam, stiffness_N_per_mm=p.grip_stiffness_N_per_mm, ramp_mm=p.grip_ramp_mm,
                            hub_displacement=lambda t: np.zeros(3), exclude=bm.vertex_tags.find(HUB))
        grip.hold(t0)
    system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=dep.r_wire,
                          catheter=cath, laws=laws, hub_path=lambda t: np.zeros(3),
                          catheter_path=lambda t: (p.catheter_radius_mm, tip(t)),
                          max_penetration_mm=p.max_penetration_wire_radii * dep.r_wire, wall_activation=False,
                          solver_options=solver_options(p, beam.default_solver_options(), wall=False), predictor=predictor, grip=grip)
    rows, cuts, pen, stuck = [], 0, 0.0, None
    nnz = []  # Jacobian entries (all ranks) every 10 accepted steps
    tic = time.perf_counter()

    def on_step(r):
        nonlocal cuts, pen
        cuts += r.cuts
        st = system.last_state.summary
        pen = max(pen, float(st["max_penetration_mm"]))
        if len(rows) % 10 == 0:
            nnz.append(int(comm.allreduce(system.solver.A.getInfo()["nz_used"] if comm.size == 1 else
                                          system.solver.A.getInfo(PETSc.Mat.InfoType.LOCAL)["nz_used"],
                                          op=MPI.SUM)))
        rows.append({"t": r.t, "dt": r.dt, "iterations": r.iterations, "tip_travel_mm": tip0 - tip(r.t),
                     "wall_s": time.perf_counter() - tic})
        if comm.allreduce(time.perf_counter() - tic > budget_s, op=MPI.LOR):
            raise _Budget

    T = (tip0 - 1.0) / TIP_SPEED_MM_PER_S
    stop = "retraction finished"
    try:
        AdaptiveStepper(system, StepperOptions(dt_initial=1e-4, dt_min=1e-8, dt_max=0.005, easy_iterations=6),
                        label=f"release {name}", on_step=on_step).run(t0, t0 + T)
    except _Budget:
        stop = "budget"
    except ConvergenceError as exc:
        stop = f"diverged: {exc}"
        stuck = _largest_residuals(system, float(exc.diagnostics.get("dt", 1e-8)))
    wall = time.perf_counter() - tic
    travel = rows[-1]["tip_travel_mm"] if rows else 0.0
    its = system.newton_iterations
    out = {
        "predictor": predictor, "mu": mu, "grip": use_grip, "stop": stop, "wall_time_s": wall, "steps": len(rows), "cuts": cuts,
        "newton_iterations": its, "tip_travel_mm": travel, "retraction_mm": tip0 - 1.0,
        "tip_travel_mm_per_wall_s": travel / wall if wall > 0 else 0.0,
        "projected_retraction_wall_time_s": (tip0 - 1.0) / (travel / wall) if travel > 0 else None,
        "seconds_per_newton_iteration": system.timers["solve_s"] / its if its else None,
        "timers_s": dict(system.timers), "max_penetration_mm": pen,
        "median_dt_s": float(np.median([r["dt"] for r in rows])) if rows else None,
        "residual_at_stop": stuck,
        "jacobian_nonzeros_every_10_steps": nnz,
        "contact_pattern_keys_final": int(len(system.contact._pattern_keys)),
        "contact_candidates_final": int(len(system.contact._candidate_keys)),
    }
    system.destroy()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wires-per-layer", type=int, default=4)
    ap.add_argument("--budget-s", type=float, default=120.0, help="wall-clock budget per configuration")
    ap.add_argument("--proximal-zone-deg", type=float, default=None,
                    help="proximal pole zone of the braid (default: the deployment's, 25 degrees)")
    ap.add_argument("--beta-s", type=float, default=None,
                    help="stiffness-proportional damping of the release (default: the deployment's rayleigh_beta_s)")
    ap.add_argument("--contact-smoothing", type=float, default=None,
                    help="C1 penalty onset in wire radii (default: the deployment's)")
    ap.add_argument("--catheter-penalty-scale", type=float, default=None,
                    help="factor on the default wire-catheter penalty (default: the deployment's)")
    ap.add_argument("--line-search", default=None, help="SNES line search (default: the deployment's, basic)")
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "release.json")
    args = ap.parse_args()
    commit = git_commit()  # before the run: HEAD may move while it goes on
    host = machine()
    comm = MPI.COMM_WORLD
    configure(rank=comm.rank)  # progress of the stages on stderr
    over = {"wires_per_layer": args.wires_per_layer, "proximal_zone_half_angle_deg": args.proximal_zone_deg,
            "contact_smoothing_wire_radii": args.contact_smoothing, "newton_line_search": args.line_search,
            "catheter_penalty_scale": args.catheter_penalty_scale}
    params = preset("quick", **{k: v for k, v in over.items() if v is not None})
    dep = Deployment(params, comm=comm)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(comm.bcast(tmp if comm.rank == 0 else None, root=0))
        tic = time.perf_counter()
        crimped = folder / "crimped_state.npz"
        meta = dep.crimp(crimped)
        crimp_s = time.perf_counter() - tic
        results = {}
        for name in args.configs:
            results[name] = release(dep, crimped, meta, name, budget_s=args.budget_s, comm=comm, beta_s=args.beta_s)
            if comm.rank == 0:
                r = results[name]
                print(f"{name}: tip {r['tip_travel_mm']:.3f} of {r['retraction_mm']:.2f} mm in {r['wall_time_s']:.0f} s, "
                      f"{r['steps']} steps, {r['cuts']} cuts, {r['newton_iterations']} its; {r['stop'][:80]}", flush=True)
    rec = meta["records"][0]
    doc = {
        "benchmark": "bench_release", "commit": commit, "ranks": comm.size, "machine": host,
        "wires_per_layer": args.wires_per_layer, "proximal_zone_half_angle_deg": params.proximal_zone_half_angle_deg, "n_wires": 2 * args.wires_per_layer,
        "catheter_radius_mm": params.catheter_radius_mm, "tip_speed_mm_per_s": TIP_SPEED_MM_PER_S,
        "budget_s": args.budget_s, "contact_smoothing_wire_radii": params.contact_smoothing_wire_radii,
        "newton_line_search": params.newton_line_search, "catheter_penalty_scale": params.catheter_penalty_scale, "grip_stiffness_N_per_mm": params.grip_stiffness_N_per_mm,
        "grip_ramp_mm": params.grip_ramp_mm,
        "release_beta_s": params.rayleigh_beta_s if args.beta_s is None else args.beta_s,
        "crimp": {"wall_time_s": crimp_s, "steps": rec["steps"], "cuts": rec["cuts"],
                  "newton_iterations": rec["newton_iterations"], "length_mm": meta["crimp_length_mm"],
                  "shape": meta["crimped_shape"], "settle_time_s": params.crimp_settle_time_s},
        "release": results,
    }
    if comm.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
