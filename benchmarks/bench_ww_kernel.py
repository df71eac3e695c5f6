"""The wire-wire contact kernel on the seated full device: before and after issue 26 ("an order of magnitude").

    .venv/bin/python benchmarks/carry_run.py unpack /work/carry/full-I-v2 /work/runs/audit-full   # once
    .venv/bin/python benchmarks/bench_ww_kernel.py dump /work/runs/audit-full /work/runs/kernel/ww_inputs_full_I.npz
    .venv/bin/python benchmarks/bench_ww_kernel.py time /work/runs/kernel/ww_inputs_full_I.npz [--repeat 15]

``dump`` restores the carried final state of the full 2 x 72 run on case I (as ``residual_split.py`` does: the
deployment rebuilt from the checkpoints' ``parameters.json`` with ``wire_material=elastic``, the release
checkpoint restored, no stage run; 1 rank, ~30 s, 2 GB) and saves the exact arguments with which the engine
(``ContactContribution._evaluate``) calls :func:`~contour_fenicsx.contact._wire_wire.eval_wire_wire_pieces`
there, with its records.

``time`` works from that file alone: it times the kernel as it was before issue 26 (``_wire_wire.py`` of commit
:data:`BEFORE`, loaded from git history: two sweeps over the candidates, the first counting the records, the second
recomputing every candidate's geometry and filling them in) and the package's (one geometry pass that lists the
active contact points, then forces and tangents for those alone), residual + tangent (the engine's tangent flag)
and residual only, on one core (median and minimum of ``--repeat`` calls of each, old and new alternating, wall
and process CPU time). It checks that both return the same records: on the recorded state (where ``x`` is the
committed ``xn`` and the trial tractions of the slipping points lie on the Coulomb cone to round-off, so the
stick flag of those points is decided by rounding) and on states perturbed by ``--perturb`` mm (Gaussian,
several seeds), and both bit for bit against the records saved by ``dump`` (those of the package that wrote the
file: a file written before issue 26 checks the old kernel). Writes ``benchmarks/results/ww_kernel_full_I.json``.

Not part of the package: a tool of the benchmarks.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import datetime
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)

from contour_fenicsx.contact._records import KIND_POINT
from contour_fenicsx.contact._wire_wire import _pieces_closest, eval_wire_wire_pieces
from contour_fenicsx.io.results import atomic_write_json

RESULT = Path(__file__).parent / "results" / "ww_kernel_full_I.json"
#: The kernel's arguments in order (the names of :func:`eval_wire_wire_pieces`).
ARGS = ("x", "xn", "piece_nodes", "piece_coef", "piece_wire", "piece_radius", "piece_len0", "piece_prev",
        "piece_next", "cand", "gp_u", "gp_w", "eps_point", "eps_line", "kt", "mu", "stick_only", "g0", "s_lo", "s_hi",
        "n_partner", "n_slot", "h_keys", "h_tau", "want_jac", "node_w")
FIELDS = ("nodes", "R", "J", "fi", "ii", "keys")


# ------------------------------------------------------------------------------- the kernel before issue 26
#: The last commit with the two-sweep wire-wire kernel: the "old" of the comparison, loaded from git history.
BEFORE = "7c4561050186917b0fa68103f854a279352fa8c0"


def kernel_before() -> ModuleType:
    """``contour_fenicsx/contact/_wire_wire.py`` as it was at :data:`BEFORE`, as a module of its own.

    Its imports (``_closest``, ``_laws``, ``_pieces``, ``_records``) are the package's, which that change did not
    touch. Needs the repository's git history.
    """
    src = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "show",
                          f"{BEFORE}:contour_fenicsx/contact/_wire_wire.py"],
                         capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp(prefix="ww_before_")) / "ww_kernel_before.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("ww_kernel_before", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: The module of :func:`kernel_before`, loaded by :func:`run_timing`.
OLD: ModuleType


# ---------------------------------------------------------------------------------------------------- dump
def dump(work: Path, out: Path) -> None:
    """Restore the carried run in ``work`` and save the engine's wire-wire kernel arguments and records."""
    from residual_split import _restore  # lazy: dolfinx and the deployment are needed by `dump` alone

    from contour_fenicsx.contact import _kernels as K  # lazy: as above

    t0 = time.perf_counter()
    dep, _ = _restore(work, "I", {"wire_material": "elastic"})
    eng = dep.system.contact
    calls = []
    kernel = K.eval_wire_wire_pieces

    def spy(*args):
        calls.append((args, kernel(*args)))
        return calls[-1][1]

    K.eval_wire_wire_pieces = spy  # the engine calls it through the module
    try:
        for want_jac in (True, False):
            eng._cache.clear()
            list(eng._evaluate(want_jac))
    finally:
        K.eval_wire_wire_pieces = kernel
    if len(calls) != 2:
        raise SystemExit(f"expected one wire-wire call per evaluation (one chunk), got {len(calls)}")
    (args_j, rec_j), (args_r, rec_r) = calls
    arrays = {n: np.asarray(v) for n, v in zip(ARGS, args_j)}
    for n, v in zip(ARGS, args_r):
        if n != "want_jac" and not np.array_equal(np.asarray(v), arrays[n]):
            raise SystemExit(f"argument {n} differs between the residual and the tangent evaluation")
    for tag, rec in (("jac", rec_j), ("res", rec_r)):
        for n, v in zip(FIELDS, rec):
            if not (tag == "res" and n == "J"):
                arrays[f"ref_{tag}_{n}"] = v
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **arrays)
    print(f"wrote {out}: {len(arrays['cand'])} candidates, {len(rec_j[5])} records, tangent flag "
          f"{int(arrays['want_jac'])} ({time.perf_counter() - t0:.0f} s)")
    dep.close()


# ---------------------------------------------------------------------------------------------------- time
def _args(d: dict, want_jac: int, x: np.ndarray | None = None) -> list:
    a = [d[n][()] if d[n].ndim == 0 else d[n] for n in ARGS]
    a[ARGS.index("want_jac")] = want_jac
    if x is not None:
        a[0] = x
    return a


def _timed(funs: dict, args: list, repeat: int) -> dict:
    """Wall and process CPU time of each of ``funs`` on ``args``, the calls alternating (same load for all)."""
    for fun in funs.values():
        fun(*args)  # compile (or load the cache)
    wall: dict = {k: [] for k in funs}
    cpu: dict = {k: [] for k in funs}
    for _ in range(repeat):
        for k, fun in funs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fun(*args)
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {k: {"median_ms": 1e3 * float(np.median(wall[k])), "min_ms": 1e3 * min(wall[k]),
                "cpu_median_ms": 1e3 * float(np.median(cpu[k]))} for k in funs}


def _keyset(rec) -> set:
    return {tuple(r) for r in rec[4][:, [0, 1, 2, 4]].tolist()}  # kind, slave, master, slot


def compare(old, new, mu: float) -> dict:
    """Records of two evaluations: counts, the points only one has, and, where both have the same points, the
    largest difference of every field (relative to its largest entry; rows for the integer fields), the stick
    flags that differ and how close those points' tractions lie to the Coulomb cone (``mu``)."""
    ko, kn = _keyset(old), _keyset(new)
    out: dict = {"records_old": len(old[5]), "records_new": len(new[5]), "only_old": len(ko - kn),
                 "only_new": len(kn - ko)}
    if ko != kn or len(old[5]) != len(new[5]):
        out["only_new_points"] = sorted(kn - ko)[:20]
        out["only_old_points"] = sorted(ko - kn)[:20]
        return out
    out["same_order"] = bool(np.array_equal(old[4][:, :5], new[4][:, :5]))
    for n, a, b in zip(FIELDS, old, new):
        if a.size == 0:
            continue
        if a.dtype.kind == "f":
            out[f"{n}_max_rel_diff"] = float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))
        else:
            out[f"{n}_rows_differing"] = int((a != b).reshape(len(a), -1).any(axis=1).sum())
    flip = old[4][:, 5] != new[4][:, 5]
    out["stick_flag_flips"] = int(flip.sum())
    if flip.any():
        tn, tt = old[3][flip, 1], np.linalg.norm(old[3][flip, 2:5], axis=1)
        out["flips_max_rel_distance_from_cone"] = float(np.abs(tt / (mu * tn) - 1.0).max())
        for n, a, b in zip(("R", "J", "fi"), old[1:4], new[1:4]):
            if a.size:
                out[f"{n}_max_rel_diff_without_flips"] = float(np.abs(a[~flip] - b[~flip]).max()
                                                               / max(np.abs(a).max(), 1e-300))
    return out


def _diagnose(d: dict, x: np.ndarray | None, old, new, c: dict) -> list[dict]:
    """Why a point is in one kernel's records only: both closest-point iterations on its pieces (point
    contact) and its gap in the records that have it."""
    x = d["x"] if x is None else x
    pn, pc = d["piece_nodes"], d["piece_coef"]
    out = []
    for side, pts, rec in (("new", c.get("only_new_points", []), new), ("old", c.get("only_old_points", []), old)):
        for kind, s, t, slot in pts:
            row = np.flatnonzero((rec[4][:, 0] == kind) & (rec[4][:, 1] == s) & (rec[4][:, 2] == t)
                                 & (rec[4][:, 4] == slot))[0]
            item = {"only_in": side, "kind": kind, "slave": s, "master": t, "slot": slot,
                    "gap_mm": float(rec[3][row, 0]), "zone_weight": float(rec[3][row, 13])}
            if kind == KIND_POINT:
                item["old_iteration_ok_u_v"] = list(OLD._pieces_closest(x, pn[s], pc[s], pn[t], pc[t]))
                item["new_iteration_ok_u_v"] = list(_pieces_closest(x, pn[s], pc[s], pn[t], pc[t]))
            out.append(item)
    return out


def run_timing(npz: Path, *, repeat: int, perturb: float, seeds: int, out: Path) -> dict:
    """Time both kernels on the saved arguments and compare their records (see the module docstring)."""
    global OLD
    OLD = kernel_before()
    commit, host = git_commit(), machine()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    d = dict(np.load(npz, allow_pickle=False))
    flag = int(d["want_jac"])
    mu = float(d["mu"])
    res: dict = {"commit": commit, "before_commit": BEFORE, "machine": host, "date": started, "inputs": str(npz),
                 "candidates": int(len(d["cand"])), "slave_pieces": int(len(np.unique(d["cand"][:, 0]))),
                 "tangent_flag": flag, "repeat": repeat, "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
                 "timings": {}, "equality": {}}
    for label, wj in (("residual_and_tangent", flag), ("residual", 0)):
        args = _args(d, wj)
        t = _timed({"old": OLD.eval_wire_wire_pieces, "new": eval_wire_wire_pieces}, args, repeat)
        t_old, t_new = t["old"], t["new"]
        res["timings"][label] = {"old": t_old, "new": t_new, "speedup_median": t_old["median_ms"] / t_new["median_ms"]}
        print(f"{label:22s} old {t_old['median_ms']:7.1f} ms  new {t_new['median_ms']:6.1f} ms  (medians of {repeat}; "
              f"cpu {t_old['cpu_median_ms']:.1f} / {t_new['cpu_median_ms']:.1f} ms)", flush=True)
    res["load_average_at_end"] = list(os.getloadavg())
    rng = np.random.default_rng(0)
    states = [("recorded", None)] + [(f"perturbed_{perturb:g}mm_seed{k}", d["x"] + rng.normal(0.0, perturb, d["x"].shape))
                                     for k in range(seeds)]
    for label, x in states:
        for which, wj in (("tangent", flag), ("residual", 0)):
            old = OLD.eval_wire_wire_pieces(*_args(d, wj, x))
            new = eval_wire_wire_pieces(*_args(d, wj, x))
            c = compare(old, new, mu)
            if c["only_new"] or c["only_old"]:
                c["differing_points"] = _diagnose(d, x, old, new, c)
            if label == "recorded":  # bit for bit against the records that `dump` saved
                tag = "jac" if which == "tangent" else "res"
                for name, rec in (("old", old), ("new", new)):
                    c[f"{name}_equals_dumped_records"] = all(np.array_equal(v, d[f"ref_{tag}_{n}"]) for n, v in
                                                             zip(FIELDS, rec) if f"ref_{tag}_{n}" in d)
            res["equality"][f"{label}/{which}"] = c
            print(label, which, json.dumps(c, default=float), flush=True)
    atomic_write_json(out, res)
    print(f"wrote {out}")
    return res


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="action", required=True)
    dp = sub.add_parser("dump", help="restore the carried run and save the kernel's arguments (1 rank)")
    dp.add_argument("work", type=Path)
    dp.add_argument("out", type=Path)
    tp = sub.add_parser("time", help="time and compare the kernels on the saved arguments")
    tp.add_argument("npz", type=Path)
    tp.add_argument("--repeat", type=int, default=15)
    tp.add_argument("--perturb", type=float, default=1e-5, help="mm, Gaussian, of the perturbed states")
    tp.add_argument("--seeds", type=int, default=3, help="perturbed states")
    tp.add_argument("--out", type=Path, default=RESULT)
    a = ap.parse_args(argv)
    if a.action == "dump":
        dump(a.work, a.out)
    else:
        run_timing(a.npz, repeat=a.repeat, perturb=a.perturb, seeds=a.seeds, out=a.out)


if __name__ == "__main__":
    sys.exit(main())
