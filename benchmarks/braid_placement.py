"""Node placement of the braid: element count against clearance on the discretized wires.

Builds the 2 x 72 device with several placements and over/under amplitudes and
records, for each, the number of cells, the smallest clearance outside the pole
zones, the interpenetrating crossings, the element lengths and the build and
diagnostics times (minimum of ``--repeat`` runs). Writes
``benchmarks/results/braid_placement.json``.

    .venv/bin/python benchmarks/braid_placement.py [--repeat 3]
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)

from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics

D = 0.03
CASES = [
    ("crossings (default, a = 0.75 d)", {}),
    ("crossings, a = 0.5 d", {"over_under_amplitude_mm": 0.5 * D}),
    ("crossings, a = 0.6 d", {"over_under_amplitude_mm": 0.6 * D}),
    ("crossings, a = 1.0 d", {"over_under_amplitude_mm": 1.0 * D}),
    ("crossings, no plateau nodes", {"plateau_nodes": "none"}),
    ("crossings, plateau nodes everywhere", {"plateau_nodes": "all"}),
    ("crossings, 2 per interval", {"elements_per_crossing": 2}),
    ("uniform, 288 per wire (4N)", {"elements_per_wire": 288}),
    ("uniform, 0.05 mm", {"target_element_length_mm": 0.05}),
    ("uniform, 0.025 mm", {"target_element_length_mm": 0.025}),
    ("crossings, no over/under", {"over_under": False}),
    ("crossings, distal zone 15 deg", {"distal_zone_half_angle_deg": 15.0}),
    ("crossings, distal zone 17 deg", {"distal_zone_half_angle_deg": 17.0}),
    ("crossings, proximal zone 12 deg", {"proximal_zone_half_angle_deg": 12.0}),
]


def _machine() -> dict:
    commit = git_commit()
    return {"platform": platform.platform(), "python": sys.version.split()[0], "cpus": os.cpu_count(),
            "processor": platform.processor(), "commit": commit,
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def run_case(kwargs: dict, repeat: int) -> dict:
    params = BraidParameters(**kwargs)
    t_geo, t_diag = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        g = braid_geometry(params)
        t1 = time.perf_counter()
        d = braid_diagnostics(g)
        t2 = time.perf_counter()
        t_geo.append(t1 - t0)
        t_diag.append(t2 - t1)
    return {
        "parameters": {k: v for k, v in kwargs.items()},
        "n_cells": g.n_cells,
        "cells_per_wire": g.n_cells / params.n_wires,
        "over_under_amplitude_mm": params.over_under_amplitude,
        "min_clearance_mm": d.min_clearance_mm,
        "min_crossing_distance_mm": d.min_crossing_distance_mm,
        "n_interpenetrating_crossings": d.n_interpenetrating_crossings,
        "n_interpenetrating_segment_pairs": d.n_interpenetrating_segment_pairs,
        "min_clearance_between_layers_mm": d.min_clearance_between_layers_mm,
        "min_clearance_polar_angle_deg": d.min_clearance_polar_angle_deg,
        "crossings_per_layer": d.crossings_per_layer,
        "element_length_mm": d.element_length_mm,
        "wire_length_mm": d.wire_length_mm,
        "curve_length_mm": d.curve_length_mm,
        "geometry_s_min": min(t_geo),
        "diagnostics_s_min": min(t_diag),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "braid_placement.json"))
    args = ap.parse_args()
    results = []
    for name, kw in CASES:
        r = run_case(kw, args.repeat)
        r["case"] = name
        results.append(r)
        print(f"{name:32s} cells {r['n_cells']:6d}  clearance {1000 * r['min_clearance_mm']:7.2f} um  "
              f"interpenetrating {r['n_interpenetrating_crossings']:5d}  geometry {r['geometry_s_min']:.2f} s  "
              f"diagnostics {r['diagnostics_s_min']:.2f} s", file=sys.stderr)
    doc = {"benchmark": "braid_placement", "command": " ".join([Path(sys.executable).name, *sys.argv]),
           "machine": _machine(), "note": "2 x 72 device, wire diameter 0.03 mm; times are minima of the repeats "
           "on a machine shared with other jobs", "results": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
