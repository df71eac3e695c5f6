"""Time and size of the anatomy generation and import (serial, gmsh single-threaded).

For each bundled case at the default edge length: generation time (no cache),
reading it back from a cache folder, the triangle count; then the STL round
trip of Case I (export, import with its neck plane, remesh). Each timing is
the minimum of ``--repeat`` runs (the machine is shared: take minima).

    .venv/bin/python benchmarks/anatomy.py            # writes benchmarks/results/anatomy.json
    .venv/bin/python benchmarks/anatomy.py --repeat 5 --out /tmp/anatomy.json
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (dolfinx_solver first)

# isort: split

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import gmsh
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)

from contour_fenicsx.anatomy import load_anatomy, save_anatomy
from contour_fenicsx.io.surfaces import write_surface
from contour_fenicsx.meshes import anatomy as gen
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, import_surface


def _min_time(fn, repeat: int):
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "anatomy.json"))
    args = ap.parse_args(argv)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in gen.CASES:
            t_gen, a = _min_time(lambda c=case: gen.build_case(c), args.repeat)
            folder = Path(tmp) / f"case-{case}"
            save_anatomy(a, folder)
            t_load, _ = _min_time(lambda f=folder: load_anatomy(f), args.repeat)
            s = a.summary()
            rows.append({
                "case": case, "edge_length_mm": gen.DEFAULT_EDGE_LENGTH_MM, "generate_s": round(t_gen, 3),
                "load_cached_s": round(t_load, 3), "n_triangles": s["n_triangles"], "n_vertices": s["n_vertices"],
                "area_mm2": round(s["area_mm2"], 3), "neck_rim_length_mm": round(s["neck_rim_length_mm"], 4),
                "min_triangle_quality": round(s["min_triangle_quality"], 3),
            })
        a = gen.build_case("I")
        stl = Path(tmp) / "case-I.stl"
        write_surface(stl, a.points, a.triangles)
        plane = NeckPlane(tuple(a.neck.center), tuple(a.neck.normal))
        opts = ImportOptions(edge_length_mm=gen.DEFAULT_EDGE_LENGTH_MM)
        t_imp, b = _min_time(lambda: import_surface(stl, neck=plane, options=opts), args.repeat)
        sb = b.summary()
        rows.append({
            "case": "I via STL import", "edge_length_mm": gen.DEFAULT_EDGE_LENGTH_MM, "import_s": round(t_imp, 3),
            "n_triangles": sb["n_triangles"], "area_mm2": round(sb["area_mm2"], 3),
            "neck_rim_length_mm": round(sb["neck_rim_length_mm"], 4),
            "min_triangle_quality": round(sb["min_triangle_quality"], 3),
        })
    commit = git_commit(short=True)
    doc = {
        "benchmark": "anatomy generation and import",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "commit": commit,
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
                    "python": platform.python_version(), "gmsh": gmsh.__version__,
                    "load_average": os.getloadavg()},
        "repeat": args.repeat,
        "note": "timings are minima over the repeats on a shared machine",
        "results": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))
    return doc


if __name__ == "__main__":
    main()
