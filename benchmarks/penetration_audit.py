"""Penetration measured twice on the final state of the full 2 x 72 run on case I: the engine and an audit.

    .venv/bin/python benchmarks/carry_run.py unpack /work/carry/full-I-v2 /work/runs/audit-full
    .venv/bin/python benchmarks/penetration_audit.py extract /work/runs/audit-full [--set wire_material=elastic]
    .venv/bin/python benchmarks/penetration_audit.py report /work/runs/audit-full/final_state.npz

``extract`` builds the deployment as ``carry_run.py verify`` does, restores the release checkpoint (every
stage has finished: ``run(resume=True)`` runs none) and writes ``final_state.npz``: the beam's deformed
vertex positions and cells (from the beam model), the contact engine's arrays (positions, segments, pieces,
exclusions, candidates, history, law parameters) and its wire-wire records at that state (1 rank, ~2 GB,
under a minute). The carried run has elastic wires; where the parameters know ``wire_material`` (whose
default is superelastic) give ``--set wire_material=elastic``.

``report`` works from that file alone (no dolfinx objects): it runs the independent check
(:mod:`contour_fenicsx.contact.audit`) on the straight segments and on the engine's C1 spline centreline,
compares both with the engine's penetrations before the fix (the contact points' records: what the summary
reported) and after it (records and the deepest point of every overlapping piece pair,
:func:`~contour_fenicsx.contact._deepest.wire_wire_deepest`), measures the four suspected causes (chord
sag, Gauss sampling of line contact, the pole-zone ramp's scaling, missing candidates) and writes
``benchmarks/results/penetration_audit_full_I.json``.

Not part of the package: a tool of the benchmarks.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import datetime
import hashlib
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)

from contour_fenicsx.contact._deepest import wire_wire_deepest
from contour_fenicsx.contact._wire_wire import eval_wire_wire_pieces
from contour_fenicsx.contact.audit import (
    centreline_overlaps,
    compare_with_engine,
    engine_depths,
    spline_overlaps,
)

OUT_FILE = "final_state.npz"
RESULT = Path(__file__).parent / "results" / "penetration_audit_full_I.json"
#: Crossing-angle bins (degrees) of the Gauss-sampling measurement (the engine blends point and line
#: contact between 10 and 20 degrees).
ANGLE_BINS = (0.0, 4.0, 10.0, 15.0, 20.0, 90.0001)


# ---------------------------------------------------------------------------------------------- extract
def extract(work: Path, *, case: str = "I", overrides: dict | None = None) -> Path:
    """Restore the carried run in ``work`` and write :data:`OUT_FILE` there (1 rank).

    ``overrides``: parameters to set on top of the checkpoints' ``parameters.json`` (e.g. a parameter that
    a later version added with another default than the run had), as ``carry_run.py``'s ``_deployment``
    builds the deployment otherwise.
    """
    from mpi4py import MPI  # lazy: dolfinx and the deployment are needed by `extract` alone

    from contour_fenicsx.anatomy import get_anatomy  # lazy: as above
    from contour_fenicsx.contact import _kernels as K  # lazy: as above
    from contour_fenicsx.contact.laws import WIRE_WIRE  # lazy: as above
    from contour_fenicsx.deploy import resume  # lazy: as above
    from contour_fenicsx.deploy.driver import Deployment  # lazy: as above
    from contour_fenicsx.deploy.metrics import device_segments  # lazy: as above

    comm = MPI.COMM_WORLD
    if comm.size != 1:
        raise SystemExit("run extract on 1 rank")
    t0 = time.perf_counter()
    ck = work / "run" / "checkpoints"
    params = resume.saved_parameters(ck, **(overrides or {}))
    anatomy = get_anatomy(case, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    dep = Deployment(params, anatomy, comm=comm, checkpoint_dir=ck, checkpoint_every_s=1e12)
    metrics = dep.run(resume=True)
    t_restore = time.perf_counter() - t0
    eng = dep.system.contact
    beam = dep.system.beam
    st = eng.state()
    m = beam.mesh
    nc = m.topology.index_map(1).size_local
    c2v = m.topology.connectivity(1, 0).array.reshape(-1, 2)[:nc]
    a, b = device_segments(beam)
    law = eng.laws[WIRE_WIRE]
    eps_l, kt, mu, stick = law.kernel_parameters()
    gx, gw = eng._gauss[eng.options.gauss_line]
    ww = [r for r in eng._records(False) if r.pair_type == WIRE_WIRE]
    fi = np.concatenate([r.finfo for r in ww]) if ww else np.zeros((0, K.N_FINFO))
    ii = np.concatenate([r.iinfo for r in ww]) if ww else np.zeros((0, K.N_IINFO), dtype=np.int64)
    keys = np.concatenate([r.keys for r in ww]) if ww else np.zeros(0, dtype=np.int64)
    arrays = {
        "beam_x": beam.vertex_positions(), "beam_cells": c2v.astype(np.int64), "beam_seg_a": a, "beam_seg_b": b,
        "x": eng.x, "xn": eng.xn, "x_ref": eng.x_ref, "n_wire_nodes": np.int64(eng._node_off[1]),
        "seg_nodes": eng.seg_nodes, "seg_wire": eng.seg_wire, "seg_radius": eng.seg_radius,
        "seg_len0": eng.seg_len0, "seg_excl_ww": eng.seg_excl[WIRE_WIRE], "node_excl_ww": eng.node_excl[WIRE_WIRE],
        "piece_nodes": eng.piece_nodes, "piece_coef": eng.piece_coef, "piece_wire": eng.piece_wire,
        "piece_ord": eng.piece_ord, "piece_period": eng.piece_period, "piece_prev": eng.piece_prev,
        "piece_next": eng.piece_next, "piece_radius": eng.piece_radius, "piece_len0": eng.piece_len0,
        "piece_excl": eng.piece_excl, "node_ww": eng.node_ww, "cand_ww": eng.cand_ww,
        "x_build": eng._x_build if eng._x_build is not None else np.zeros((0, 3)),
        "h_keys": eng.h_keys, "h_tau": eng.h_tau, "gauss_u": gx, "gauss_w": gw,
        "law": np.array([law.penalty_point_N_per_mm, eps_l, kt, mu, float(stick), law.smoothing_mm]),
        "s_lo_hi": np.array([eng._s_lo, eng._s_hi]), "n_partner_slot": np.array([eng.n_partner, eng.n_slot]),
        "skin": np.float64(eng.skin), "exclude_neighbours": np.int64(eng.options.exclude_neighbours),
        "exclusion_ramp_mm": np.float64(eng.options.exclusion_ramp_mm),
        "rec_finfo": fi, "rec_iinfo": ii, "rec_keys": keys,
    }
    meta = {"summary": {k: v for k, v in st.summary.items() if k != "stats"},
            "metrics_max_penetration_mm": metrics["max_penetration_mm"],
            "residual_norm_final": metrics.get("residual_norm_final"), "r_wire_mm": dep.r_wire,
            "restore_s": t_restore, "case": case, "commit": git_commit()}
    arrays["meta_json"] = np.frombuffer(json.dumps(meta, default=float).encode(), dtype=np.uint8)
    out = work / OUT_FILE
    np.savez_compressed(out, **arrays)
    print(f"wrote {out}: {len(a)} segments, {len(eng.cand_ww)} wire-wire candidates, {len(keys)} wire-wire "
          f"records; max penetration {metrics['max_penetration_mm']:.4g} mm (restored in {t_restore:.0f} s)")
    dep.close()
    return out


# ---------------------------------------------------------------------------------------------- report
def _records_state(d, fi: np.ndarray, ii: np.ndarray, deepest: tuple | None) -> SimpleNamespace:
    """A stand-in for :class:`~contour_fenicsx.contact.output.ContactState` of the saved arrays."""
    st = SimpleNamespace(pair_type=np.full(len(fi), "wire-wire", dtype=object), kind=ii[:, 0], slave_segment=ii[:, 1],
                         partner=ii[:, 3], point=fi[:, 6:9], gap_mm=fi[:, 0], zone_weight=fi[:, 13],
                         deepest_pieces=None, deepest_penetration_mm=None, deepest_point=None,
                         deepest_zone_weight=None)
    if deepest is not None:
        k, pen, _, _, pts, zone = deepest
        st.deepest_pieces, st.deepest_penetration_mm, st.deepest_point, st.deepest_zone_weight = (
            d["cand_ww"][k], pen, pts, zone)
    return st


def _evaluate(d, gauss: int) -> tuple[np.ndarray, np.ndarray]:
    """The engine's wire-wire records at the saved state with ``gauss`` Gauss points per slave piece."""
    gx, gw = np.polynomial.legendre.leggauss(gauss)
    gx, gw = 0.5 * (gx + 1.0), 0.5 * gw
    law, slh, nps = d["law"], d["s_lo_hi"], d["n_partner_slot"]
    out = eval_wire_wire_pieces(d["x"], d["xn"], d["piece_nodes"], d["piece_coef"], d["piece_wire"],
                                d["piece_radius"], d["piece_len0"], d["piece_prev"], d["piece_next"], d["cand_ww"],
                                gx, gw, law[0], law[1], law[2], law[3], bool(law[4]), law[5], slh[0], slh[1],
                                int(nps[0]), 1 + gauss, d["h_keys"], d["h_tau"], 0, d["node_ww"])
    return out[3], out[4]


def _angle_bins(cmp, *, tol_mm: float) -> list[dict]:
    """Shortfall of the engine at the fully-on audit rows, by crossing angle."""
    on = cmp.zone == 2
    out = []
    for lo, hi in zip(ANGLE_BINS, ANGLE_BINS[1:]):
        m = on & (cmp.overlaps.angle_deg >= lo) & (cmp.overlaps.angle_deg < hi)
        short = cmp.overlaps.overlap_mm[m] - cmp.engine_mm[m]
        out.append({"angle_deg": [lo, min(hi, 90.0)], "pairs": int(m.sum()),
                    "audit_max_mm": float(cmp.overlaps.overlap_mm[m].max(initial=0.0)),
                    "short_pairs": int((short > tol_mm).sum()), "worst_shortfall_mm": float(short.max(initial=0.0))})
    return out


def _piece_keys(wire: np.ndarray, nodes: np.ndarray) -> list[tuple]:
    """A key per piece: its wire and the set of its nodes (an end half segment repeats one, in either order)."""
    return [(int(w), *sorted({int(v) for v in n})) for w, n in zip(wire, nodes)]


def report(npz: Path, *, out: Path = RESULT, sag_mm: float = 2.5e-6) -> dict:
    """The audit of the saved state against the engine (see the module docstring); writes ``out``.

    ``sag_mm``: the spline audit's chords stay this close to the spline (its distances are exact to twice
    that, which is the tolerance of every comparison).
    """
    commit, host = git_commit(), machine()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    d = dict(np.load(npz, allow_pickle=False))
    meta = json.loads(bytes(d["meta_json"]).decode())
    r = float(meta["r_wire_mm"])
    x, seg, wid, node_w = d["x"], d["seg_nodes"], d["seg_wire"], d["node_ww"]
    # the beam's own segments are the engine's (the audit reads the engine's positions and topology)
    ea, eb = x[seg[:, 0]], x[seg[:, 1]]
    key = lambda p, q: np.sort(np.round(np.concatenate([0.5 * (p + q), np.abs(q - p)], axis=1), 9), axis=0)  # noqa: E731
    same_segments = bool(np.allclose(key(ea, eb), key(d["beam_seg_a"], d["beam_seg_b"]), atol=1e-9))
    timings = {}
    t0 = time.perf_counter()
    chords = centreline_overlaps(x, seg, wid, d["seg_radius"])
    timings["chord_audit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    spline, centreline = spline_overlaps(x, seg, wid, r, tol_mm=sag_mm)
    timings["spline_audit_s"] = time.perf_counter() - t0
    tol = 2.0 * centreline.sag_bound_mm + 1e-9  # mm: a disagreement beyond the spline audit's accuracy
    args = (x, d["piece_nodes"], d["piece_coef"], d["piece_radius"], d["cand_ww"], node_w)
    wire_wire_deepest(*args)  # compile
    t0 = time.perf_counter()
    deepest = wire_wire_deepest(*args)
    timings["deepest_kernel_s"] = time.perf_counter() - t0
    fi, ii = _evaluate(d, 3)
    t0 = time.perf_counter()
    fi, ii = _evaluate(d, 3)
    timings["residual_kernel_s"] = time.perf_counter() - t0
    records_match = bool(np.array_equal(fi, d["rec_finfo"]) and np.array_equal(ii, d["rec_iinfo"]))
    before = engine_depths(_records_state(d, fi, ii, None), d["piece_wire"], deepest=False)
    after = engine_depths(_records_state(d, fi, ii, deepest), d["piece_wire"])
    cmp = {(a, e): compare_with_engine(ov, eng, node_weight=node_w)
           for a, ov in (("chords", chords), ("spline", spline)) for e, eng in (("before", before), ("after", after))}
    classes = {"on": 2, "ramp": 1}
    comparisons = {f"{a}_vs_engine_{e}": {c: v.summary(zone=z, tol_mm=tol) for c, z in classes.items()}
                   for (a, e), v in cmp.items()}
    # what the summary reports: max over rows of penetration x zone weight
    reported_before = float((before.penetration_mm * before.zone_weight).max(initial=0.0))
    reported_after = float((after.penetration_mm * after.zone_weight).max(initial=0.0))
    # --- H1 chord sag: the straight-segment overlap against the spline's at the same place
    c_on = cmp[("chords", "after")]
    s_after = cmp[("spline", "after")]
    on_c = c_on.zone == 2
    sp_mid = spline.midpoint
    from scipy.spatial import cKDTree  # lazy: the matching of this measurement alone

    tree = cKDTree(sp_mid)
    spline_there = np.zeros(len(chords))
    sp_key = np.minimum(spline.wire_a, spline.wire_b) * 1000 + np.maximum(spline.wire_a, spline.wire_b)
    ch_key = np.minimum(chords.wire_a, chords.wire_b) * 1000 + np.maximum(chords.wire_a, chords.wire_b)
    for i, hits in enumerate(tree.query_ball_point(chords.midpoint, r=0.3)):
        h = np.asarray(hits, dtype=np.int64)
        h = h[(sp_key[h] == ch_key[i]) & (s_after.zone[h] == 2)]
        spline_there[i] = spline.overlap_mm[h].max() if len(h) else 0.0
    sag = chords.overlap_mm - spline_there
    # the corner cut of the spline at each vertex: |x_prev - 2 x + x_next| / 8 (the piece's middle against the node)
    pn = d["piece_nodes"]
    interior = pn[:, 1] != pn[:, 2]
    cut = np.zeros(len(x))
    cut[pn[interior, 1]] = 0.125 * np.linalg.norm(x[pn[interior, 0]] - 2 * x[pn[interior, 1]] + x[pn[interior, 2]],
                                                  axis=1)
    e1 = x[pn[interior, 1]] - x[pn[interior, 0]]
    e2 = x[pn[interior, 2]] - x[pn[interior, 1]]
    kink = np.zeros(len(x))
    kink[pn[interior, 1]] = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", e1, e2) / np.linalg.norm(e1, axis=1)
                                                         / np.linalg.norm(e2, axis=1), -1, 1)))
    sup = np.concatenate([chords.support_a, chords.support_b], axis=1)
    cut_pairs = cut[sup].max(axis=1)
    kink_pairs = kink[sup].max(axis=1)
    issue = on_c & (chords.overlap_mm > reported_before) & (chords.angle_deg >= 4) & (chords.angle_deg <= 15)
    h1 = {"what": "straight-segment (chord) overlap minus the spline audit's (fully-on pieces, same two wires, "
                  "within 0.3 mm) at the fully-on chord pairs; the spline cuts each vertex's corner by "
                  "|x_prev - 2 x + x_next| / 8",
          "chord_minus_spline_max_mm": float(sag[on_c].max(initial=0.0)),
          "chord_minus_spline_median_mm": float(np.median(sag[on_c])) if on_c.any() else 0.0,
          "largest_corner_cut_at_those_pairs_mm": float(cut_pairs[on_c].max(initial=0.0)),
          "kink_deg_at_those_pairs": {"median": float(np.median(kink_pairs[on_c])) if on_c.any() else 0.0,
                                      "max": float(kink_pairs[on_c].max(initial=0.0))},
          "fraction_of_chord_excess_explained": float(np.mean(sag[on_c] <= cut_pairs[on_c] * 2 + tol))
          if on_c.any() else 1.0,
          "issue_pairs_chords_deeper_than_reported_at_4_15_deg": int(issue.sum()),
          "issue_pairs_max_chord_overlap_mm": float(chords.overlap_mm[issue].max(initial=0.0)),
          "issue_pairs_max_spline_overlap_mm": float(spline_there[issue].max(initial=0.0))}
    # --- H2 Gauss sampling of line contact: the records against the spline audit, by angle; more Gauss points
    h2 = {"what": "spline audit overlap minus the engine's penetration there, fully-on pairs, by crossing angle",
          "records_only_before_fix": _angle_bins(cmp[("spline", "before")], tol_mm=tol),
          "records_and_deepest_after_fix": _angle_bins(s_after, tol_mm=tol), "more_gauss_points": []}
    for g in (3, 5, 8):
        gf, gi = _evaluate(d, g)
        eg = engine_depths(_records_state(d, gf, gi, None), d["piece_wire"], deepest=False)
        cg = compare_with_engine(spline, eg, node_weight=node_w).summary(zone=2, tol_mm=tol)
        h2["more_gauss_points"].append({"gauss_line": g, "records": int(len(gf)), **{
            k: cg[k] for k in ("engine_max_mm", "worst_shortfall_mm", "short_pairs", "short_pairs_max_overlap_mm")}})
    # --- H3 the pole-zone ramp: the summary scales the ramp's penetration by its weight
    ramp_e = after.zone_weight < 1.0 - 1e-9
    raw = after.penetration_mm
    worst = int(np.argmax(raw * after.zone_weight))
    h3 = {"what": "wire-wire rows (records and deepest points) with a zone weight below 1 (the 1 mm fade-in next "
                  "to the pole zones); the summary reports penetration x weight",
          "rows": int(ramp_e.sum()), "raw_max_mm": float(raw[ramp_e].max(initial=0.0)),
          "reported_max_mm": float((raw * after.zone_weight)[ramp_e].max(initial=0.0)),
          "reported_max_is_a_ramp_row": bool(ramp_e[worst]),
          "reported_max_row": {"raw_penetration_mm": float(raw[worst]), "zone_weight": float(after.zone_weight[worst])},
          "spline_audit_ramp_max_mm": float(spline.overlap_mm[s_after.zone == 1].max(initial=0.0)),
          "spline_audit_off_max_mm": float(spline.overlap_mm[s_after.zone == 0].max(initial=0.0))}
    # --- H4 candidates: every overlapping pair of pieces where contact is (partly) on is a candidate
    pw = np.zeros(len(centreline.piece_nodes), dtype=np.int64)
    pw[centreline.piece] = centreline.wire
    mine = _piece_keys(pw, centreline.piece_nodes)
    theirs = _piece_keys(d["piece_wire"], d["piece_nodes"])
    lookup = {k: i for i, k in enumerate(theirs)}
    to_engine = np.array([lookup.get(k, -1) for k in mine])
    ca, cb = to_engine[spline.seg_a], to_engine[spline.seg_b]
    cand = d["cand_ww"]
    n_p = len(d["piece_nodes"]) + 1
    cset = set((np.minimum(cand[:, 0], cand[:, 1]) * n_p + np.maximum(cand[:, 0], cand[:, 1])).tolist())
    pair = np.minimum(ca, cb) * n_p + np.maximum(ca, cb)
    in_cand = np.array([p in cset for p in pair.tolist()])
    h4 = {"what": "spline-audit overlapping piece pairs missing from the engine's candidate list",
          "unmapped_pieces": int((to_engine < 0).sum()),
          "missing_fully_on": int((~in_cand & (s_after.zone == 2)).sum()),
          "missing_ramp": int((~in_cand & (s_after.zone == 1)).sum()),
          "missing_off": int((~in_cand & (s_after.zone == 0)).sum()),
          "skin_mm": float(d["skin"]), "exclude_neighbours": int(d["exclude_neighbours"])}
    on_s = s_after.zone == 2
    doc = {
        "what": "independent check of wire-wire penetration on the final state of the full 2 x 72 run on case I",
        "commit": commit, "working_tree": "the commit plus the uncommitted audit changes (see the report)",
        "machine": host, "date_utc": started, "source": str(npz),
        "source_sha256": hashlib.sha256(npz.read_bytes()).hexdigest(),
        "state": {"wire_nodes": int(d["n_wire_nodes"]), "segments": int(len(seg)), "wires": int(wid.max() + 1),
                  "wire_radius_mm": r, "wire_wire_candidates": int(len(cand)), "records": int(len(fi)),
                  "records_reproduced_offline": records_match, "beam_segments_equal_engine_segments": same_segments,
                  "run_reported_max_penetration_mm": meta["metrics_max_penetration_mm"],
                  "fully_on_nodes": int((node_w >= 1).sum()), "ramp_nodes": int(((node_w > 0) & (node_w < 1)).sum()),
                  "excluded_nodes": int((node_w <= 0).sum())},
        "audits": {
            "chords": {"what": "straight beam segments (the polyline)", "pairs": int(len(chords)),
                       "pairs_fully_on": int(on_c.sum()), "max_overlap_fully_on_mm": float(
                           chords.overlap_mm[on_c].max(initial=0.0))},
            "spline": {"what": "the engine's C1 quadratic spline of the polyline, cut into chords",
                       "sag_bound_mm": centreline.sag_bound_mm, "accuracy_mm": 2 * centreline.sag_bound_mm,
                       "fine_chords": int(len(centreline.segments)), "piece_pairs": int(len(spline)),
                       "pairs_fully_on": int(on_s.sum()),
                       "max_overlap_fully_on_mm": float(spline.overlap_mm[on_s].max(initial=0.0)),
                       "angle_of_deepest_fully_on_deg": float(spline.angle_deg[on_s][0]) if on_s.any() else None}},
        "engine": {"reported_max_penetration_before_mm": reported_before,
                   "reported_max_penetration_after_mm": reported_after,
                   "fully_on_max_before_mm": comparisons["spline_vs_engine_before"]["on"]["engine_max_mm"],
                   "fully_on_max_after_mm": comparisons["spline_vs_engine_after"]["on"]["engine_max_mm"],
                   "deepest_rows": int(len(deepest[0]))},
        "comparisons": comparisons,
        "causes": {"H1_chord_sag": h1, "H2_gauss_sampling": h2, "H3_ramp_scaling": h3, "H4_candidates": h4},
        "timings_s": timings,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return doc


def _setting(kv: str) -> tuple[str, object]:
    key, _, value = kv.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="action", required=True)
    e = sub.add_parser("extract", help="restore the carried run and save its final state (1 rank)")
    e.add_argument("work", type=Path)
    e.add_argument("--case", default="I")
    e.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="a parameter on top of the run's parameters.json (value as JSON, or a bare string)")
    r = sub.add_parser("report", help="audit the saved state and write the results")
    r.add_argument("npz", type=Path)
    r.add_argument("--out", type=Path, default=RESULT)
    r.add_argument("--sag-mm", type=float, default=2.5e-6, help="sag bound of the spline audit's chords")
    a = ap.parse_args(argv)
    if a.action == "extract":
        extract(a.work, case=a.case, overrides=dict(_setting(kv) for kv in a.set))
    else:
        report(a.npz, out=a.out, sag_mm=a.sag_mm)


if __name__ == "__main__":
    sys.exit(main())
