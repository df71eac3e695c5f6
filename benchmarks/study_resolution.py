"""Resolution and size study: the same deployment with 2 x N wires (and several wall resolutions).

    .venv/bin/python benchmarks/study_resolution.py --anatomy I --preset quick --wires 8 12 24 \
        --work runs/resolution-I --out benchmarks/results/resolution_quick_I.json
    # a second rim resolution: --edge-lengths 1.0 0.5 (the bundled case remeshed, deploy --set wall_edge_length_mm)

Issue 27 asks at what wire count and rim resolution the metrics stop changing (``eta_cov``, ``g_max``, the
final contact area, the pole position, the largest penetration); issue 26 asks how the cost grows with the
device (wall time, steps, Newton iterations, cost per iteration and per step). Both come from the same runs:
one whole deployment per (wires per layer, wall edge length), the other parameters those of ``--preset``.

``--work DIR`` keeps the runs (``DIR/w<N>_e<edge>``); the same command again reuses finished runs and resumes
the others from their checkpoints, so the study can go in sittings. ``--record LABEL=metrics.json`` adds a run
made elsewhere (e.g. the full device's record) to the table, marked as such. The JSON holds, per run, the
metrics, the stage figures and the cost; ``--plot`` (default: the JSON's name with ``.png``) draws the metrics
and the cost against the wire count, with the cost's growth exponent fitted over the runs (log-log least
squares). A run that failed is recorded with its exit status and the end of its log. Runs under
``mpiexec -n N`` too. A measurement, not a test.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from _studies import deploy, log_tail, run_metrics  # benchmarks/_studies.py
from mpi4py import MPI

from contour_fenicsx.io.results import atomic_write_json

#: Metrics of each run that the study keeps in its table (all of metrics.json is kept too).
KEYS = ("eta_cov", "g_max_mm", "A_contact_final_mm2", "u_tip_final_mm", "u_tip_axial_final_mm",
        "hub_height_above_neck_mm", "max_penetration_wire_radii", "max_penetration_mm", "residual_norm_final",
        "in_equilibrium", "rim_points", "n_steps", "newton_iterations", "wall_time_s", "wire_material", "ranks")
#: What the plot shows against the wire count, with its axis label.
PLOTTED = (("eta_cov", "eta_cov"), ("g_max_mm", "g_max (mm)"), ("A_contact_final_mm2", "final contact area (mm^2)"),
           ("u_tip_final_mm", "pole displacement (mm)"), ("hub_height_above_neck_mm", "hub above neck (mm)"),
           ("max_penetration_wire_radii", "largest penetration (r)"))


def _label(wires: int, edge: float | None) -> str:
    return f"w{wires}" + ("" if edge is None else f"_e{edge:g}")


def _cost(m: dict) -> dict:
    """Wall time, steps and iterations, per iteration and per step (whole run and per stage)."""
    its, steps, wall = int(m.get("newton_iterations", 0)), int(m.get("n_steps", 0)), float(m.get("wall_time_s", 0.0))
    stages = {k: {x: s.get(x) for x in ("steps", "cuts", "newton_iterations", "wall_time_s", "forced_steps")}
              for k, s in m.get("stages", {}).items()}
    return {"wall_time_s": wall, "steps": steps, "newton_iterations": its,
            "s_per_iteration": wall / its if its else math.nan, "s_per_step": wall / steps if steps else math.nan,
            "iterations_per_step": its / steps if steps else math.nan, "stages": stages}


def growth_exponent(n: list[float], y: list[float]) -> float:
    """Least-squares slope of log y against log n (nan with fewer than two usable points)."""
    pts = [(math.log(a), math.log(b)) for a, b in zip(n, y, strict=True) if a > 0 and b > 0 and math.isfinite(b)]
    if len(pts) < 2:
        return math.nan
    x, v = np.array(pts).T
    return float(np.polyfit(x, v, 1)[0])


def plot(result: dict, path: Path) -> None:
    """Metrics and cost against wires per layer (one line per wall resolution)."""
    import matplotlib  # lazy: only for the picture

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above

    runs = [r for r in result["runs"].values() if "metrics" in r]
    fig, axes = plt.subplots(2, 4, figsize=(16, 7))
    edges = sorted({r.get("wall_edge_length_mm") or 0.0 for r in runs})
    for e in edges:
        sel = sorted((r for r in runs if (r.get("wall_edge_length_mm") or 0.0) == e), key=lambda r: r["wires_per_layer"])
        n = [r["wires_per_layer"] for r in sel]
        lab = "the preset's wall mesh" if e == 0.0 else f"wall edge {e:g} mm"
        for ax, (k, name) in zip(axes.flat[:6], PLOTTED, strict=True):
            ax.plot(n, [r.get(k, math.nan) for r in sel], "o-", label=lab)
            ax.set_xlabel("wires per layer")
            ax.set_ylabel(name)
        for ax, k, name in ((axes.flat[6], "wall_time_s", "wall time (s)"),
                            (axes.flat[7], "s_per_iteration", "s per Newton iteration")):
            y = [r["cost"][k] for r in sel]
            ax.loglog(n, y, "o-", label=f"{lab}, slope {growth_exponent(n, y):.2f}")
            ax.set_xlabel("wires per layer")
            ax.set_ylabel(name)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"resolution study, Case {result['anatomy']}, preset {result['preset']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--anatomy", default="I", choices=["I", "II", "III"])
    ap.add_argument("--preset", default="quick", choices=["quick", "standard", "full"])
    ap.add_argument("--wires", nargs="+", type=int, required=True, metavar="N", help="wires per layer")
    ap.add_argument("--edge-lengths", nargs="+", type=float, default=None, metavar="H",
                    help="wall edge lengths of the bundled case, mm (default: the preset's)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--record", action="append", default=[], metavar="LABEL=METRICS_JSON",
                    help="a run made elsewhere, added to the table as a record")
    ap.add_argument("--work", type=Path, required=True, help="folder of the runs (kept; the study resumes from it)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file of the study")
    ap.add_argument("--plot", type=Path, default=None, help="PNG (default: --out with .png)")
    args = ap.parse_args()
    commit = git_commit()  # before the runs: HEAD may move while they go on
    if len(set(args.wires)) != len(args.wires):
        raise SystemExit("study_resolution: --wires has repeated values")
    if any(n < 4 for n in args.wires):
        raise SystemExit("study_resolution: --wires must be at least 4 per layer")
    comm = MPI.COMM_WORLD
    work = args.work.resolve()
    if comm.rank == 0:
        work.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    common = ["--case", args.anatomy, "--preset", args.preset, "--no-pictures"]
    for s in args.set:
        common += ["--set", s]
    runs: dict[str, dict] = {}
    for edge in (args.edge_lengths or [None]):
        for n in args.wires:
            label = _label(n, edge)
            dst = work / label
            m = run_metrics(dst)
            reused = m is not None
            tic = time.perf_counter()
            code = 0
            if not reused:
                cmd = ["deploy", *common, "--wires-per-layer", str(n), "--out", str(dst)]
                if edge is not None:
                    cmd += ["--set", f"wall_edge_length_mm={edge!r}"]
                if (dst / "checkpoints").is_dir():
                    cmd.append("--resume")
                code = deploy(cmd, comm)
                m = run_metrics(dst) if code == 0 else None
            entry: dict = {"wires_per_layer": n, "wall_edge_length_mm": edge, "exit_code": code, "reused": reused,
                           "this_invocation_s": time.perf_counter() - tic}
            if m is not None:
                entry.update({k: m.get(k) for k in KEYS})
                entry["cost"] = _cost(m)
                entry["metrics"] = m
            else:
                entry["log_tail"] = log_tail(dst)
            runs[label] = entry
            if comm.rank == 0:
                print(f"study_resolution: {label}: " + (f"exit {code}" if m is None else
                      f"eta_cov {m['eta_cov']:.3f}, g_max {m['g_max_mm']:.3f} mm, A_contact "
                      f"{m['A_contact_final_mm2']:.2f} mm^2, u_tip {m['u_tip_final_mm']:.3f} mm, "
                      f"{m['newton_iterations']} its, {m['wall_time_s']:.0f} s"), flush=True)
    for rec in args.record:
        label, _, file = rec.partition("=")
        m = json.loads(Path(file).read_text())
        m = m.get("metrics", m)  # a benchmark record holds the run's metrics under "metrics"
        n = int(m.get("n_wires", 0)) // 2
        runs[f"record:{label}"] = {"wires_per_layer": n, "wall_edge_length_mm": None, "record": str(file),
                                   **{k: m.get(k) for k in KEYS}, "cost": _cost(m), "metrics": m}
    if comm.rank == 0:
        done = [r for r in runs.values() if "metrics" in r and not r.get("record")]
        result = {"study": "resolution", "commit": commit, "ranks": comm.size, "machine": platform.node(),
                  "anatomy": args.anatomy, "preset": args.preset, "settings": args.set, "runs": runs,
                  "growth_exponent": {
                      k: growth_exponent([r["wires_per_layer"] for r in done], [r["cost"][k] for r in done])
                      for k in ("wall_time_s", "newton_iterations", "s_per_iteration", "steps")}}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.out, result)
        png = args.plot or args.out.with_suffix(".png")
        plot(result, png)
        print(f"wrote {args.out} and {png}")
    comm.barrier()


if __name__ == "__main__":
    main()
