"""The paper's friction study: one blooming, then the pole release under each friction case.

    .venv/bin/python benchmarks/study_friction.py --anatomy I --preset quick --work runs/friction-I \
        --out benchmarks/results/friction_study_quick_I.json

The stages up to the end of the blooming (crimp, settling, approach, blooming) do not depend on the friction
case: their friction is ``early_mu`` ("low friction in early release"). So the deployment runs once to the
end of the blooming (``deploy --stop-after blooming``, friction p1), and each case's release is resumed from
a copy of that run folder (``deploy --resume --friction CASE``: the parameters of the pole release alone may
change, see ``contour_fenicsx.deploy.resume.RELEASE_ONLY``). Every case therefore starts from the same bloomed
device, and the differences between cases come from the final seating alone.

``--work DIR`` keeps the runs: ``DIR/blooming`` and ``DIR/<case>``. The same command again reuses a
finished blooming and the cases that have finished, and resumes the others from their checkpoints, so a
study can go in sittings. The JSON file holds, per case, the neck metrics (eqs. 16-18), the hub's final
position, contact area, penetration, equilibrium and the release's steps, Newton iterations and wall time;
a case whose run failed is recorded with its exit status and the end of its log, not left out. ``--plot FILE``
(default: the JSON file's name with ``.png``) overlays the cases' histories (contact area and pole displacement
over time, the stages shaded) in one figure. Runs under ``mpiexec -n N`` too. A measurement, not a test.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import platform
import shutil
import time
from pathlib import Path

from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from _studies import deploy, log_tail, run_metrics  # benchmarks/_studies.py
from mpi4py import MPI

from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.io.pictures import overlay_histories_png

#: Metrics of each case that the study table shows (all of metrics.json is kept too).
KEYS = ("eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2", "A_contact_final_mm2", "u_tip_final_mm",
        "u_tip_axial_final_mm", "hub_height_above_neck_mm", "max_penetration_wire_radii", "kinetic_energy_final_mJ",
        "residual_norm_final", "in_equilibrium")


def _fresh_copy(src: Path, dst: Path, comm) -> None:
    """``dst`` = the finished blooming run ``src`` (its checkpoints; no release of another case)."""
    if comm.rank == 0:
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(src, dst)
        for f in (dst / "checkpoints").glob("release*"):
            f.unlink()
    comm.barrier()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--anatomy", default="I", choices=["I", "II", "III"])
    ap.add_argument("--preset", default="quick", choices=["quick", "standard", "full"])
    ap.add_argument("--wires-per-layer", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--cases", nargs="+", default=list(FRICTION_CASES), choices=list(FRICTION_CASES))
    ap.add_argument("--work", type=Path, required=True, help="folder of the runs (kept; the study resumes from it)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file of the study")
    ap.add_argument("--plot", type=Path, default=None,
                    help="PNG of the cases' histories overlaid (default: --out with .png)")
    args = ap.parse_args()
    commit = git_commit()  # before the run: HEAD may move while it goes on
    comm = MPI.COMM_WORLD
    work = args.work.resolve()
    if comm.rank == 0:
        work.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    common = ["--case", args.anatomy, "--preset", args.preset]
    if args.wires_per_layer:
        common += ["--wires-per-layer", str(args.wires_per_layer)]
    for s in args.set:
        common += ["--set", s]

    base = work / "blooming"
    tic = time.perf_counter()
    m = run_metrics(base)
    if not (m is not None and m.get("stopped_after") == "blooming"):
        resume = (base / "checkpoints").is_dir()
        code = deploy(["deploy", *common, "--friction", "p1", "--stop-after", "blooming", "--out", str(base)]
                      + (["--resume"] if resume else []), comm)
        if code != 0:
            raise SystemExit(f"study_friction: the blooming run failed (exit {code}); see {base}/deploy.log")
        m = run_metrics(base)
    blooming = {"wall_time_s": sum(s["wall_time_s"] for s in m["stages"].values()),
                "this_invocation_s": time.perf_counter() - tic, "stages": m["stages"],
                "newton_iterations": m["newton_iterations"], "n_steps": m["n_steps"]}

    cases = {}
    for case in args.cases:
        dst = work / case
        mc = run_metrics(dst)
        reused = mc is not None and mc.get("stopped_after") == "release" and mc.get("friction") == case
        tic = time.perf_counter()
        code = 0
        if not reused:
            if not (dst / "checkpoints").is_dir():
                _fresh_copy(base, dst, comm)
            code = deploy(["deploy", *common, "--friction", case, "--resume", "--out", str(dst)], comm)
            mc = run_metrics(dst) if code == 0 else None
        entry = {"exit_code": code, "reused": reused, "this_invocation_s": time.perf_counter() - tic}
        if mc is not None:
            rel = mc["stages"]["release"]
            entry.update({k: mc.get(k) for k in KEYS})
            entry["release"] = {k: rel[k] for k in ("t_start", "t_end", "steps", "cuts", "newton_iterations",
                                                    "wall_time_s", "forced_steps")}
            entry["same_blooming"] = mc["stages"]["blooming"] == m["stages"]["blooming"]
            entry["metrics"] = mc
        else:
            entry["log_tail"] = log_tail(dst)
        cases[case] = entry
        if comm.rank == 0:
            print(f"study_friction: {case}: " + (f"exit {code}" if mc is None else
                  f"eta_cov {mc['eta_cov']:.3f}, A_contact {mc['A_contact_final_mm2']:.2f} mm^2, u_tip "
                  f"{mc['u_tip_final_mm']:.3f} mm, hub {mc['hub_height_above_neck_mm']:.3f} mm above the neck, "
                  f"equilibrium {mc['in_equilibrium']}"), flush=True)

    if comm.rank == 0:
        result = {"study": "friction", "commit": commit, "ranks": comm.size, "machine": platform.node(),
                  "anatomy": args.anatomy, "preset": args.preset, "n_wires": m["n_wires"], "settings": args.set, "blooming": blooming, "cases": cases}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(args.out)
        print(f"wrote {args.out}")
        png = args.plot or args.out.with_suffix(".png")
        overlay_histories_png({c: work / c / "history.csv" for c in cases}, png,
                              title=f"friction study, Case {args.anatomy}, preset {args.preset}, {m['n_wires']} wires")
        print(f"wrote {png}")
    comm.barrier()


if __name__ == "__main__":
    main()
