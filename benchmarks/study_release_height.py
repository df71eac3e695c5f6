"""The paper's release-height study: the same device released with the catheter tip at several heights h.

    .venv/bin/python benchmarks/study_release_height.py --anatomy I --preset quick --heights 0.5 1.0 2.0 \
        --work runs/height-I --out benchmarks/results/release_height_quick_I.json

The release height h (the catheter tip above the neck plane along the neck normal at the start of the blooming,
``deploy --release-height``) changes the approach and everything after it, so each height is a whole
deployment. The crimp (stage 0) does not depend on h: the first height crimps, and the others import its
crimped state (``deploy --crimped-state``, the paper's imported preloaded configuration), so every height starts
from the same crimped device. The friction case is the same for all (``--friction``, default p1).

``--work DIR`` keeps the runs, ``DIR/h<h>``. The same command again reuses the heights that have finished and
resumes the others from their checkpoints, so a study can go in sittings. The JSON file holds, per height, the
neck metrics (eqs. 16-18), the hub's final position, contact area, penetration, equilibrium, the steps, Newton
iterations and wall time of each stage, and the histories of the contact area and of the pole displacement
(the paper's figures of the height study); ``--plot FILE`` (default: the JSON file's name with ``.png``) draws
them, and ``FILE`` with ``_histories.png`` overlays the heights' whole histories (stages shaded). A height whose
run failed is recorded with its exit status and the end of its log, not left out. Runs under ``mpiexec -n N``
too. A measurement, not a test.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import csv
import json
import platform
import time
from pathlib import Path

from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from _studies import deploy, log_tail, run_metrics  # benchmarks/_studies.py
from mpi4py import MPI

from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.io.pictures import overlay_histories_png

#: Metrics of each height that the study table shows (all of metrics.json is kept too).
KEYS = ("eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2", "A_contact_final_mm2", "u_tip_final_mm",
        "u_tip_axial_final_mm", "hub_height_above_neck_mm", "max_penetration_wire_radii", "kinetic_energy_final_mJ",
        "residual_norm_final", "in_equilibrium", "n_steps", "newton_iterations", "wall_time_s")
#: Columns of history.csv kept per height.
HISTORY = ("time_s", "A_contact_mm2", "u_tip_mm", "u_tip_axial_mm", "active_wire_wall")


def _finished(m: dict | None, h: float, friction: str) -> bool:
    return (m is not None and m.get("stopped_after") == "release" and m.get("friction") == friction
            and abs(float(m.get("release_height_mm", float("nan"))) - h) < 1e-12)


def _history(folder: Path) -> dict:
    """The kept columns of ``history.csv`` after the crimp (stages 1-4), with each row's stage."""
    rows = list(csv.DictReader((folder / "history.csv").open()))
    rows = [r for r in rows if r["stage"] != "crimp"]
    out = {"stage": [r["stage"] for r in rows]}
    for k in HISTORY:
        out[k] = [float(r[k]) for r in rows]
    return out


def _height_label(h: float) -> str:
    return f"h{h:g}"


def plot(result: dict, path: Path) -> None:
    """Contact area from the start of the blooming, and the hub's axial displacement after the pole release
    (``u_tip_axial``: from the pusher's final position, along the neck normal, positive into the sac), one
    line per height."""
    import matplotlib  # lazy: an optional dependency, only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after the backend is chosen

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, e in result["heights"].items():
        hist = e.get("history")
        if not hist:
            continue
        name = f"h = {e['release_height_mm']:g} mm"
        tb = e["metrics"]["stages"]["blooming"]["t_start"]
        tr = e["metrics"]["stages"]["release"]["t_start"]
        axes[0].plot([x - tb for x in hist["time_s"]], hist["A_contact_mm2"], label=name)
        rows = list(zip(hist["time_s"], hist["u_tip_axial_mm"], hist["stage"]))
        first = next(i for i, r in enumerate(rows) if r[2] == "release")
        rel = rows[max(first - 1, 0):]  # from the last row of the held hub (the end of the blooming) on
        axes[1].plot([t - tr for t, _, _ in rel], [1e3 * u for _, u, _ in rel], label=name)
    axes[0].set_xlabel("time since the start of the blooming (s)")
    axes[0].set_ylabel("device-wall contact area A_contact (mm^2)")
    axes[1].set_xlabel("time since the pole release (s)")
    axes[1].set_ylabel("hub displacement along the neck normal (um)")
    for a in axes:
        a.legend(fontsize=8)
    fig.suptitle(f"release height study, Case {result['anatomy']}, preset {result['preset']}, "
                 f"{result['n_wires']} wires, friction {result['friction']}", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--anatomy", default="I", choices=["I", "II", "III"])
    ap.add_argument("--preset", default="quick", choices=["quick", "standard", "full"])
    ap.add_argument("--wires-per-layer", type=int, default=None)
    ap.add_argument("--friction", default="p1", choices=list(FRICTION_CASES))
    ap.add_argument("--heights", nargs="+", type=float, required=True, metavar="H",
                    help="release heights above the neck plane, mm")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--work", type=Path, required=True, help="folder of the runs (kept; the study resumes from it)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file of the study")
    ap.add_argument("--plot", type=Path, default=None,
                    help="PNG of the contact area and pole histories (default: --out with .png)")
    args = ap.parse_args()
    commit = git_commit()  # before the run: HEAD may move while it goes on
    if len(set(args.heights)) != len(args.heights):
        raise SystemExit("study_release_height: --heights has repeated values")
    comm = MPI.COMM_WORLD
    work = args.work.resolve()
    if comm.rank == 0:
        work.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    common = ["--case", args.anatomy, "--preset", args.preset, "--friction", args.friction]
    if args.wires_per_layer:
        common += ["--wires-per-layer", str(args.wires_per_layer)]
    for s in args.set:
        common += ["--set", s]

    first = work / _height_label(args.heights[0])
    crimped = first / "checkpoints" / "crimped_state.npz"
    heights = {}
    n_wires = None
    for i, h in enumerate(args.heights):
        dst = work / _height_label(h)
        m = run_metrics(dst)
        reused = _finished(m, h, args.friction)
        tic = time.perf_counter()
        code = 0
        if not reused:
            cmd = ["deploy", *common, "--release-height", repr(h), "--out", str(dst)]
            if (dst / "checkpoints").is_dir():
                cmd.append("--resume")
            elif i > 0:
                if not crimped.is_file():
                    raise SystemExit(f"study_release_height: the first height's run left no crimped state "
                                     f"({crimped}); rerun the study")
                cmd += ["--crimped-state", str(crimped)]
            code = deploy(cmd, comm)
            m = run_metrics(dst) if code == 0 else None
        entry = {"release_height_mm": h, "exit_code": code, "reused": reused,
                 "this_invocation_s": time.perf_counter() - tic}
        if m is not None and _finished(m, h, args.friction):
            n_wires = m["n_wires"]
            entry.update({k: m.get(k) for k in KEYS})
            entry["stages"] = {k: {x: s[x] for x in ("t_start", "t_end", "steps", "cuts", "newton_iterations",
                                                       "wall_time_s", "forced_steps")}
                               for k, s in m["stages"].items()}
            entry["crimped_state_imported"] = m.get("crimped_state_imported")
            entry["history"] = _history(dst)
            entry["metrics"] = m
        else:
            entry["log_tail"] = log_tail(dst)
        heights[_height_label(h)] = entry
        if comm.rank == 0:
            print(f"study_release_height: h = {h:g} mm: " + (
                  f"exit {code}" if "metrics" not in entry else
                  f"eta_cov {m['eta_cov']:.3f}, A_contact {m['A_contact_final_mm2']:.2f} mm^2, u_tip "
                  f"{m['u_tip_final_mm']:.3f} mm, hub {m['hub_height_above_neck_mm']:.3f} mm above the neck, "
                  f"equilibrium {m['in_equilibrium']}"), flush=True)

    if comm.rank == 0:
        result = {"study": "release_height", "commit": commit, "ranks": comm.size, "machine": platform.node(),
                  "anatomy": args.anatomy, "preset": args.preset, "n_wires": n_wires, "friction": args.friction,
                  "settings": args.set, "heights": heights}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(args.out)
        print(f"wrote {args.out}")
        png = args.plot or args.out.with_suffix(".png")
        plot(result, png)
        overlay = png.with_name(png.stem + "_histories.png")
        overlay_histories_png({f"h = {h:g} mm": work / _height_label(h) / "history.csv" for h in args.heights},
                              overlay, title=f"release height study, Case {args.anatomy}, preset {args.preset}")
        print(f"wrote {png} and {overlay}")
    comm.barrier()


if __name__ == "__main__":
    main()
