"""Would an explicit scheme be faster than the implicit one? The stable step of central differences for the
deployment's device, and a lower bound on what an explicit deployment would cost.

The device of a preset (default ``quick``: 2 x 12 wires, 0.4 mm elements) is built as the deployment builds
it, with the hub clamped. At its undeployed state the script assembles the static tangent ``K`` of the beam
model and its consistent mass ``M`` (from the dynamic Jacobian with the damping off,
``J = K + M / (beta dt^2)``, at two step sizes as a check), and computes the largest eigenfrequency
``omega_max`` of ``K x = omega^2 M x`` (from below: Rayleigh-Ritz values of scipy's LOBPCG), with the consistent mass and with the row-sum
lumped mass that explicit codes use. Central differences with the mass-proportional damping ``alpha`` of the
preset (``C = alpha M``) are stable for

    dt <= (2 / omega_max) (sqrt(1 + xi^2) - xi),   xi = alpha / (2 omega_max),

and never above ``2 / alpha`` (the heavy damping's own limit). An explicit step evaluates at least one
residual; the script times the assembly of the beams' residual alone (no contact, no wall, no catheter
grip). The number of steps over the pseudo-time of a measured implicit deployment (its stages in a
``metrics.json``-like record) times that cost is a lower bound on an explicit deployment, compared with the
implicit run's wall time. Also written: the mass scaling an explicit run would need merely to match that
time (the stable step grows with the square root of a density scale ``s``; the damping's limit, with the
drag kept, as ``2 s / alpha``). The wall (a nearly incompressible shell) would only lower the stable step
further; it is left out.

    .venv/bin/python benchmarks/bench_explicit.py      # writes benchmarks/results/explicit_estimate_quick.json
    .venv/bin/python benchmarks/bench_explicit.py --preset full --record benchmarks/results/deploy_standard_I.json \\
        --out /tmp/e.json

Runs on one rank.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (dolfinx_solver first)

# isort: split

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import dolfinx.fem.petsc
import numpy as np
import scipy.sparse as sp
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI
from petsc4py import PETSc
from scipy.sparse.linalg import lobpcg

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.tags import HUB

HERE = Path(__file__).resolve().parent


def _csr(A) -> sp.csr_matrix:
    ip, ix, a = A.getValuesCSR()
    n = A.getSize()[0]
    return sp.csr_matrix((a.copy(), ix.copy(), ip.copy()), shape=(n, n))


def _largest(K, M=None) -> float:
    """A lower bound on the largest eigenvalue of ``K x = lam M x`` (``M`` sparse s.p.d. or ``None``): the
    largest Rayleigh-Ritz value of LOBPCG (every Ritz value is at most the eigenvalue it approximates, so
    an unconverged one still bounds it from below; the top of a braid's spectrum is clustered and ARPACK
    did not converge on it)."""

    rng = np.random.default_rng(0)
    X = rng.standard_normal((K.shape[0], 8))
    vals = lobpcg(K, X, B=M, largest=True, maxiter=500, tol=1e-7)[0]
    return float(np.max(vals))


def run(*, preset_name: str, record: Path) -> dict:
    comm = MPI.COMM_WORLD
    if comm.size != 1:
        raise SystemExit("bench_explicit.py runs on one rank")
    p = preset(preset_name)
    bp = BraidParameters(wires_per_layer=p.wires_per_layer, max_element_length_mm=p.max_element_length_mm,
                         proximal_zone_half_angle_deg=p.proximal_zone_half_angle_deg)
    bm = build_braid_mesh(bp, comm=comm, merge_hub=True, with_diagnostics=False)
    newmark = NewmarkParameters.from_spectral_radius(0.9)
    beam = BeamModel(bm.mesh, BeamSection.circular(bp.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals, dynamics=newmark,
                     damping=RayleighDamping(alpha_per_s=0.0, beta_s=0.0), prefix="bench_explicit_")
    beam.clamp(HUB)
    beam.set_mode("static")
    beam.prepare(0.0, 1.0)
    K = _csr(beam.solver("static").assemble_jacobian())
    beam.set_mode("dynamic")
    masses = []
    for dt in (1e-3, 2e-3):
        beam.prepare(dt, dt)
        J = _csr(beam.solver("dynamic").assemble_jacobian())
        masses.append((newmark.beta * dt**2) * (J - K))
    M, M2 = masses
    mass_check = float(abs(M - M2).max() / abs(M).max())
    diag = M.diagonal()
    free = np.flatnonzero(np.abs(diag) > 1e-12 * np.abs(diag).max())  # the clamped hub's rows of M are zero
    Kf = K[free][:, free].tocsc()
    Mf = M[free][:, free].tocsc()
    Mf = 0.5 * (Mf + Mf.T)
    Ks = 0.5 * (Kf + Kf.T)  # (the tangent at the unloaded state is symmetric up to round-off)
    asym = float(abs(Kf - Kf.T).max() / abs(Kf).max())
    lam_consistent = _largest(Ks, Mf)
    lumped = np.asarray(Mf.sum(axis=1)).ravel()
    if np.any(lumped <= 0):
        raise SystemExit("the row-sum lumped mass has non-positive entries")

    Dh = sp.diags(1.0 / np.sqrt(lumped))
    lam_lumped = _largest((Dh @ Ks @ Dh).tocsc())
    alpha = float(p.rayleigh_alpha_per_s)

    def stable_dt(lam: float) -> dict:
        w = math.sqrt(lam)
        xi = alpha / (2.0 * w)
        return {"omega_max_per_s": w, "xi": xi, "dt_undamped_s": 2.0 / w,
                "dt_stable_s": (2.0 / w) * (math.sqrt(1.0 + xi * xi) - xi)}

    # one residual assembly of the beams (the least an explicit step does)
    (F,) = beam.solver("dynamic").F
    b = dolfinx.fem.petsc.create_vector(F.function_spaces[0])
    times = []
    for _ in range(30):
        t0 = time.perf_counter()
        with b.localForm() as bl:
            bl.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, F)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        times.append(time.perf_counter() - t0)
    t_res = statistics.median(times[5:])
    b.destroy()

    rec = json.loads(record.read_text())
    m = rec.get("metrics", rec)
    stages = m["stages"]
    T = float(sum(s["t_end"] - s["t_start"] for s in stages.values()))
    implicit_s = float(rec.get("wall_time_s", m.get("wall_time_s")))
    out = {"preset": preset_name, "n_wires": 2 * p.wires_per_layer,
           "max_element_length_mm": p.max_element_length_mm, "beam_dofs_free": int(len(free)),
           "rayleigh_alpha_per_s": alpha,
           "mass_from_two_step_sizes_max_rel_difference": mass_check,
           "stiffness_asymmetry_max_rel": asym,
           "consistent_mass": stable_dt(lam_consistent), "lumped_mass": stable_dt(lam_lumped),
           "damping_limit_dt_s": 2.0 / alpha if alpha > 0 else None,
           "beam_residual_assembly_s": t_res,
           "implicit_record": str(record.relative_to(HERE.parent)) if record.is_relative_to(HERE.parent)
           else str(record),
           "implicit_commit": rec.get("commit"), "implicit_wall_time_s": implicit_s,
           "implicit_newton_iterations": m.get("newton_iterations"),
           "pseudo_time_s": T}
    best = max(out["consistent_mass"]["dt_stable_s"], out["lumped_mass"]["dt_stable_s"])
    steps = T / best
    out["explicit_steps_at_least"] = steps
    out["explicit_time_at_least_s"] = steps * t_res
    out["explicit_over_implicit_at_least"] = steps * t_res / implicit_s
    dt_match = T * t_res / implicit_s  # the explicit step that would merely match the implicit run
    out["explicit_step_to_match_implicit_s"] = dt_match
    out["mass_scaling_to_match_implicit_at_least"] = (dt_match / best) ** 2
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--record", type=Path, default=HERE / "results" / "deploy_quick_I.json",
                    help="a measured implicit deployment (bench_deploy.py output) of the same preset")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    commit = git_commit()
    out = args.out or HERE / "results" / f"explicit_estimate_{args.preset}.json"
    res = {"benchmark": "bench_explicit", "commit": commit, "machine": platform.node(),
           "command": " ".join(["bench_explicit.py", *(argv if argv is not None else sys.argv[1:])]),
           **run(preset_name=args.preset, record=args.record)}
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    tmp.replace(out)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
