"""Collect the window runs of ``bench_scheme.py`` into one result file with a side-by-side table.

    .venv/bin/python benchmarks/scheme_windows.py RUN.json [RUN.json ...] --out benchmarks/results/scheme_windows_full_I.json

Each input is one variant's JSON; the output keeps them whole (with their per-step rows) and adds a summary per
variant: pseudo-time covered, steps, Newton iterations, iterations per step, symbolic factorizations per
iteration, time per iteration, largest penetration, and which limit scaled the Newton updates down.
Not a test: a record.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def summary(run: dict) -> dict:
    """The side-by-side figures of one window run."""
    its = run.get("newton_iterations") or 0
    steps = run.get("steps") or 0
    span = (run["t_end"] - run["t_start"]) if run.get("t_end") is not None and run.get("t_start") is not None else None
    return {
        "label": run["label"],
        "overrides": run.get("overrides", {}),
        "window_from_s": run.get("t_start"),
        "pseudo_time_s": span,
        "window_completed": run.get("window_completed"),
        "steps": steps,
        "newton_iterations": its,
        "iterations_per_step": its / steps if steps else None,
        "iterations_per_ms_of_pseudo_time": its / (1e3 * span) if span else None,
        "symbolic_factorizations_per_iteration": (run["symbolic_factorizations"] / its
                                                  if its and run.get("symbolic_factorizations") is not None else None),
        "wall_per_iteration_s": run.get("wall_per_iteration_s"),
        "limited_updates": run.get("limited_updates"),
        "cap_binding": run.get("cap_binding"),
        "max_penetration_mm": run.get("max_penetration_mm"),
        "load_average_at_start": run.get("machine", {}).get("load_average_at_start"),
        "ranks": run.get("ranks"),
        "commit": run.get("commit"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--note", default="", help="what the windows are and what ran beside them")
    args = ap.parse_args()
    runs = [json.loads(p.read_text()) for p in args.runs]
    out = {"benchmark": "scheme_windows", "note": args.note, "summary": [summary(r) for r in runs], "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    for s in out["summary"]:
        print(json.dumps(s))


if __name__ == "__main__":
    main()
