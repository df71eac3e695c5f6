"""Crossing forces of the seated full device and the penetration they give (issue 26, "Penalty sizing").

    .venv/bin/python benchmarks/carry_run.py unpack /work/carry/full-I-v2 /work/runs/audit-full   # once
    .venv/bin/python benchmarks/crossing_forces.py /work/runs/audit-full [--set wire_material=elastic]

Restores the carried final state of the full run (as ``residual_split.py`` does: the deployment rebuilt from
the checkpoints' ``parameters.json``, the release checkpoint restored, no stage run; 1 rank) and reads the
wire-wire contact records of that state:

* point contacts (crossings): the normal force of each (N), its penetration (um), its pole-ramp weight;
* line contacts (nearly parallel wires): the force per slave piece (N, Gauss points summed) and the deepest
  Gauss point of each;
* the penalties in force: point ``eps_p`` (N/mm), line ``eps_l`` (N/mm^2);
* the transverse stiffness of the wire spans between crossings, ``48 EI / L^3`` for a span clamped at both
  ends loaded at its middle, over the distribution of element lengths;
* the point penalty that would give a penetration of 0.1 wire radii at the 99th-percentile crossing force
  (``F99 / (0.1 r)``), and the penetration today's penalty gives at that force.

Writes ``benchmarks/results/crossing_forces_full_I.json``. Not part of the package: a tool of the
benchmarks.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from residual_split import _restore  # the same restore of the carried run

RESULT = Path(__file__).parent / "results" / "crossing_forces_full_I.json"
PERCENTILES = (50, 90, 99, 99.9, 100)


def _dist(v: np.ndarray, scale: float = 1.0) -> dict:
    """Percentiles of ``v * scale`` (empty: ``{}``)."""
    if len(v) == 0:
        return {}
    return {f"p{p:g}": float(np.percentile(v, p) * scale) for p in PERCENTILES} | {"n": int(len(v))}


def _penetration(force_N: float, eps_N_per_mm: float, g0_mm: float) -> float:
    """Penetration (mm) of a point contact carrying ``force_N`` under the C1 onset law."""
    if g0_mm > 0 and force_N <= eps_N_per_mm * g0_mm / 2:
        return float(np.sqrt(2 * g0_mm * force_N / eps_N_per_mm))
    return force_N / eps_N_per_mm + g0_mm / 2


def _penalty_for(force_N: float, penetration_mm: float, g0_mm: float) -> float:
    """The point penalty (N/mm) under which ``force_N`` penetrates ``penetration_mm`` (C1 onset law)."""
    if penetration_mm <= g0_mm:
        return 2 * g0_mm * force_N / penetration_mm ** 2
    return force_N / (penetration_mm - g0_mm / 2)


def analyse(work: Path, *, case: str = "I", overrides: dict | None = None) -> dict:
    from contour_fenicsx.contact import _kernels as K
    from contour_fenicsx.contact.laws import WIRE_WALL, WIRE_WIRE

    t0 = time.perf_counter()
    dep, metrics = _restore(work, case, overrides or {})
    t_restore = time.perf_counter() - t0
    system = dep.system
    eng = system.contact
    eng.prepare()
    st = eng.state()
    law = eng.laws[WIRE_WIRE]
    eps_p, eps_l = float(law.penalty_point_N_per_mm), float(law.penalty_line_N_per_mm2)
    r = float(dep.r_wire)
    ww = st.pair_type == WIRE_WIRE
    point = ww & (st.kind == K.KIND_POINT)
    line = ww & (st.kind == K.KIND_LINE)
    fn = st.normal_force_N
    pen = -st.gap_mm
    zone = st.zone_weight if st.zone_weight is not None else np.ones(len(fn))
    # line contact: Gauss points of one slave piece against one master wire summed into one contact
    key = st.slave_segment[line] * (int(st.master.max()) + 2 if len(st.master) else 1) + st.master[line]
    uniq, inv = np.unique(key, return_inverse=True)
    f_line = np.zeros(len(uniq))
    np.add.at(f_line, inv, fn[line])
    pen_line = np.full(len(uniq), -np.inf)
    np.maximum.at(pen_line, inv, pen[line])
    # span stiffness of the wires between crossings
    beam = system.beam
    EI = float(beam.section.EI2_Nmm2)
    L = np.asarray(eng.seg_len0, float)
    k_span = 48.0 * EI / L ** 3
    full, ramp = point & (zone >= 1.0), point & (zone < 1.0)
    f_point = fn[point]
    f99 = float(np.percentile(fn[full], 99)) if np.any(full) else float("nan")
    g0 = float(law.smoothing_mm)
    summary = st.summary
    out = {
        "benchmark": "crossing_forces",
        "commit": git_commit(),
        "machine": machine(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "ranks": 1,
        "state": str(work),
        "t_s": float(dep.t),
        "restore_s": t_restore,
        "parameters_overrides": overrides or {},
        "wire_radius_mm": r,
        "EI_Nmm2": EI,
        "penalty_point_N_per_mm": eps_p,
        "penalty_line_N_per_mm2": eps_l,
        "wire_wire_penalty_scale": dep.p.wire_wire_penalty_scale,
        "smoothing_mm": float(law.smoothing_mm),
        "point_contacts": {
            "force_N": _dist(f_point),
            "penetration_um": _dist(pen[point], 1000.0),
            "penetration_wire_radii": _dist(pen[point], 1.0 / r),
            "zone_weight_below_1": int(np.count_nonzero(zone[point] < 1.0)),
            # outside the pole-zone ramp (weight 1): the penetration the model reports
            "full_weight": {"force_N": _dist(fn[full]), "penetration_um": _dist(pen[full], 1000.0),
                            "penetration_wire_radii": _dist(pen[full], 1.0 / r)},
            # inside the ramp the force fades with the weight while the raw overlap grows
            "in_ramp": {"force_N": _dist(fn[ramp]), "raw_penetration_um": _dist(pen[ramp], 1000.0),
                        "weighted_penetration_um": _dist(pen[ramp] * zone[ramp], 1000.0)},
        },
        "line_contacts": {
            "force_per_piece_N": _dist(f_line),
            "deepest_penetration_um": _dist(pen_line, 1000.0),
            "gauss_points": int(np.count_nonzero(line)),
        },
        "wire_wire_normal_force_total_N": float(summary["pairs"].get(WIRE_WIRE, {}).get("normal_force_N", 0.0)),
        "wall_normal_force_total_N": float(summary["pairs"].get(WIRE_WALL, {}).get("normal_force_N", 0.0)),
        "span_stiffness_48EI_over_L3_N_per_mm": _dist(k_span),
        "element_length_mm": _dist(L),
        "sizing": {
            "f99_point_full_weight_N": f99,
            "penetration_at_f99_today_wire_radii": _penetration(f99, eps_p, g0) / r,
            "penalty_for_0.1r_at_f99_N_per_mm": _penalty_for(f99, 0.1 * r, g0),
            "ratio_to_today": _penalty_for(f99, 0.1 * r, g0) / eps_p,
            "note": "the C1 onset law: t_n = eps g^2 / (2 g0) below g0 = smoothing_mm, eps (g - g0/2) beyond",
        },
        "metrics": {k: metrics.get(k) for k in ("eta_cov", "max_penetration_mm", "residual_norm_final")},
    }
    return out


def main(argv: list[str] | None = None) -> int:
    from contour_fenicsx.deploy.run import parse_overrides

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", type=Path, help="folder of the unpacked carried run (its run/checkpoints)")
    ap.add_argument("--case", default="I")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--out", type=Path, default=RESULT)
    args = ap.parse_args(argv)
    out = analyse(args.work, case=args.case, overrides=parse_overrides(args.set))
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: out[k] for k in ("point_contacts", "line_contacts", "sizing")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
