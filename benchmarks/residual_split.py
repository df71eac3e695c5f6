"""What the static residual floor of the full 2 x 72 run on case I is made of (issue 27, item 3).

    .venv/bin/python benchmarks/carry_run.py unpack /work/carry/full-I-v2 /work/runs/audit-full   # once
    .venv/bin/python benchmarks/residual_split.py /work/runs/audit-full [--set wire_material=elastic]

Restores the carried run as ``penetration_audit.py extract`` does (the deployment rebuilt from the
checkpoints' ``parameters.json``, the release checkpoint restored, ``run(resume=True)`` runs no stage; 1
rank), then splits :meth:`~contour_fenicsx.deploy.system.DeviceSystem.equilibrium_residual` at that state into
its terms, each as its own residual vector on the free dofs:

* the beam's internal forces (``beam.residual_array("static")``),
* the contact forces of every pair type (the engine's record sets by ``pair_type``, summed per node as
  ``nodal_forces`` does), split into normal and friction parts by evaluating the same state with ``mu = 0``
  (the normal traction does not depend on ``mu``; the friction part is the difference),
* the catheter's grip and the fading reaction loads (``system.releases``),
* the wall's internal forces and the wire-wall reaction on the wall.

For each: 2-norm on the free dofs, the norm of the total residual on the dofs (nodes) where that term is the
largest, and the node of its largest entry. For the total: where its largest nodal entries are (wire, height
above the neck plane, pole zone, hub, wall/catheter contact, wire-wire gap in the C1 onset band), forces vs
moments, its spread over the nodes, the friction and onset hypotheses, the damping force of the last step's
increment, the device's force scales (wall contact force, EI/L^2) and the Newton history of the run's last
steps. Last (``--newton N``, default 40; it changes the state): one more step of the run's own Newton solver
from the restored state without the full preset's stagnation acceptance (``newton_stagnation_atol_N`` = 0.2
N), recording at every iterate the residual, the contact records that appeared or went, the largest vertex
move (the 0.5 wire-radius update cap) and the worst node. Writes
``benchmarks/results/residual_split_full_I.json`` (~25 s restore + ~2 min probe, 2 GB, 1 rank).

Not part of the package: a tool of the benchmarks.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import datetime
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)

RESULT = Path(__file__).parent / "results" / "residual_split_full_I.json"
PACK = Path("/work/carry/full-I-v2")
#: A node counts as "near the hub" within this distance of it (mm).
HUB_NEAR_MM = 1.0
#: Per-node residual levels counted (N).
LEVELS_N = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2)


def _restore(work: Path, case: str, overrides: dict):
    from mpi4py import MPI

    from contour_fenicsx.anatomy import get_anatomy
    from contour_fenicsx.deploy import resume
    from contour_fenicsx.deploy.driver import Deployment

    comm = MPI.COMM_WORLD
    if comm.size != 1:
        raise SystemExit("run on 1 rank")
    ck = work / "run" / "checkpoints"
    if not ck.is_dir():
        subprocess.run([sys.executable, str(Path(__file__).parent / "carry_run.py"), "unpack", str(PACK), str(work)],
                       check=True)
    params = resume.saved_parameters(ck, **overrides)
    anatomy = get_anatomy(case, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    dep = Deployment(params, anatomy, comm=comm, checkpoint_dir=ck, checkpoint_every_s=1e12)
    metrics = dep.run(resume=True)
    return dep, metrics


def _norm(v) -> float:
    return float(np.linalg.norm(v))


def _contact_terms(eng, n_nodes: int) -> dict[str, np.ndarray]:
    """Contact force on every contact node per pair type (N), as ``nodal_forces`` sums them."""
    from contour_fenicsx.contact import _kernels as K

    eng.prepare()
    out: dict[str, np.ndarray] = {}
    for rs in eng._records(False):
        f = out.setdefault(rs.pair_type, np.zeros((n_nodes, 3)))
        if len(rs.nodes):
            f -= K.nodal_sum(rs.nodes, rs.R, n_nodes)
    return out


def newton_probe(dep, *, iterations: int, dt: float | None = None) -> dict:
    """One more step of the run's Newton solver from the restored state, without the stagnation acceptance.

    The full preset accepts a solve that stagnates below ``newton_stagnation_atol_N`` (0.2 N) from the third
    iterate on; here it runs ``iterations`` iterates (same solver otherwise: line search, cycle breaking,
    caps) and records the residual of each, then the static residual of the state reached and where its
    largest nodal entry is. Changes the state (run it last).
    """
    from dataclasses import replace

    sysm = dep.system
    beam = sysm.beam
    solver = sysm.solver
    o = solver.options
    solver.options = replace(o, stagnation_atol=0.0, max_iterations=iterations, extra_iterations=0)
    solver.snes.setTolerances(max_it=iterations)
    inc = sysm.last_increment
    dt = float(inc["dt"]) if dt is None and inc is not None else float(dt or 0.1)
    t = float(beam.t)
    r0 = sysm.equilibrium_residual()
    x0 = beam.vertex_positions().copy()
    eng = sysm.contact
    n_c = eng.n_nodes
    gid_b = eng.body_node_ids(sysm.wires)
    nd_b = sysm.wires.node_dofs
    cn_of_bnode = np.full(beam.n_nodes_owned, -1, dtype=np.int64)
    own = np.flatnonzero(nd_b[:, 0] < 6 * beam.n_nodes_owned)
    cn_of_bnode[nd_b[own, 0] // 6] = gid_b[own]
    wire_of_cn = np.full(n_c, -1, dtype=np.int64)
    wire_of_cn[eng.seg_nodes[:, 0]] = eng.seg_wire
    wire_of_cn[eng.seg_nodes[:, 1]] = eng.seg_wire
    neck = dep.anatomy.neck
    nrm, ctr = np.asarray(neck.normal, float), np.asarray(neck.center, float)
    mask_b = solver.bc_mask[0][: 6 * beam.n_nodes_owned]
    cn_of_vertex = cn_of_bnode[beam.translation_dofs()[:, 0] // 6]
    iterates: list[dict] = []
    prev = {"x": x0.copy(), "keys": None}

    def keyset() -> dict:
        return {rs.pair_type + f"/{i}": set(rs.keys.tolist()) for i, rs in enumerate(eng._records(False))}

    def monitor(_snes, it: int, fnorm: float) -> None:  # the beam holds iterate `it` (its residual was assembled)
        f = eng.nodal_forces()
        rb = sysm.static_residual_beam(nodal_forces=f)
        nr = np.linalg.norm(np.where(mask_b, 0.0, rb).reshape(-1, 6)[:, :3], axis=1)
        b = int(np.argmax(nr))
        cn = int(cn_of_bnode[b])
        xb = beam.vertex_positions()
        move = np.linalg.norm(xb - prev["x"], axis=1)
        by_t: dict[str, np.ndarray] = _contact_terms(eng, n_c)
        recs = eng._records(False)
        in_rec = set(np.concatenate([rs.nodes[rs.nodes >= 0] for rs in recs]).tolist()) if recs else set()
        keys = {}
        for rs in recs:
            keys.setdefault(rs.pair_type, set()).update(rs.keys.tolist())
        new = {k: len(v - (prev["keys"] or {}).get(k, set())) for k, v in keys.items()} if prev["keys"] else None
        gone = {k: len((prev["keys"] or {}).get(k, set()) - v) for k, v in keys.items()} if prev["keys"] else None
        # the largest single record force at the worst node
        worst = None
        for rs in recs:
            m = np.flatnonzero((rs.nodes == cn).any(axis=1))
            for r in m:
                j = np.flatnonzero(rs.nodes[r] == cn)[0]
                fr = float(np.linalg.norm(rs.R[r].reshape(-1, 3)[j]))
                if worst is None or fr > worst["force_at_node_N"]:
                    worst = {"pair_type": rs.pair_type, "kind": int(rs.iinfo[r, 0]), "gap_mm": float(rs.finfo[r, 0]),
                             "weight": float(rs.finfo[r, 5]), "zone": float(rs.finfo[r, 13]),
                             "stick": int(rs.iinfo[r, 5]), "force_at_node_N": fr,
                             "partner": int(rs.iinfo[r, 3]), "slave_segment": int(rs.iinfo[r, 1])}
        iterates.append({
            "it": int(it), "newton_residual_N": float(fnorm), "static_residual_beam_N": _norm(rb[~mask_b]),
            "beam_internal_norm": _norm(beam.residual_array("static")[~mask_b]),
            "contact_force_norm_by_type": {k: _norm(v) for k, v in by_t.items()},
            "active_records_by_type": {k: len(v) for k, v in keys.items()},
            "records_new": new, "records_gone": gone,
            "max_vertex_move_from_previous_mm": float(move.max()),
            "moved_most": {"beam_vertex": int(np.argmax(move)), "wire": int(wire_of_cn[cn_of_vertex[int(np.argmax(move))]]),
                           "height_above_neck_mm": float((xb[int(np.argmax(move))] - ctr) @ nrm),
                           "zone_weight": float(eng.node_ww[cn_of_vertex[int(np.argmax(move))]]),
                           "in_contact_record": bool(cn_of_vertex[int(np.argmax(move))] in in_rec)},
            "vertices_moved_over_half_cap": int((move > 0.5 * sysm.max_translation_update_mm).sum()),
            "worst_node": {"beam_node": b, "contact_node": cn, "wire": int(wire_of_cn[cn]),
                           "residual_N": float(nr[b]), "height_above_neck_mm": float((eng.x[cn] - ctr) @ nrm),
                           "zone_weight": float(eng.node_ww[cn]), "largest_record": worst},
        })
        prev["x"], prev["keys"] = xb.copy(), keys

    solver.snes.setMonitor(monitor)
    caps0 = dict(sysm.cap_binding)
    tic = time.perf_counter()
    rep = sysm.step(t + dt, dt)
    wall_s = time.perf_counter() - tic
    solver.snes.cancelMonitor()
    r1 = sysm.equilibrium_residual()
    rb = sysm.static_residual_beam()
    mask_b = sysm.solver.bc_mask[0][: len(rb)]
    nr = np.linalg.norm(np.where(mask_b, 0.0, rb).reshape(-1, 6), axis=1)
    top = np.argsort(nr)[::-1][:10]
    dx = np.linalg.norm(beam.vertex_positions() - x0, axis=1)
    return {"t_s": t, "dt_s": dt, "iterations_allowed": iterations, "converged": bool(rep.converged),
            "reason": rep.reason_name, "iterations": int(rep.iterations),
            "residual_norms_N": [float(v) for v in rep.residual_norms], "cycle_breaks": int(solver.cycle_breaks),
            "wall_time_s": wall_s, "static_residual_before_N": r0, "static_residual_after_N": r1,
            "max_vertex_move_mm": float(dx.max()), "iterates": iterates,
            "translation_cap_mm": sysm.max_translation_update_mm, "free_translation_cap_mm": sysm.free_translation_update_mm,
            "cap_bindings_in_probe": {k: sysm.cap_binding[k] - caps0.get(k, 0) for k in sysm.cap_binding},
            "top10_beam_nodes_after": [int(b) for b in top], "top10_node_residual_after_N": nr[top].tolist(),
            "options_of_the_run": {"stagnation_atol": o.stagnation_atol, "max_iterations": o.max_iterations,
                                   "extra_iterations": o.extra_iterations, "atol": o.atol, "rtol": o.rtol,
                                   "break_cycles": o.break_cycles, "line_search": o.line_search}}


def analyse(work: Path, *, case: str = "I", overrides: dict | None = None, newton: int = 0) -> dict:
    from contour_fenicsx.contact import _kernels as K
    from contour_fenicsx.contact.laws import WIRE_WALL, WIRE_WIRE
    from contour_fenicsx.materials import NitinolParameters
    from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

    t0 = time.perf_counter()
    dep, metrics = _restore(work, case, overrides or {})
    t_restore = time.perf_counter() - t0
    sysm = dep.system
    beam, eng, wall = sysm.beam, sysm.contact, sysm.wall
    n_c = eng.n_nodes
    r_ref = sysm.equilibrium_residual()

    # ------------------------------------------------------------------ terms on the beam's and wall's rows
    f_all = eng.nodal_forces()
    by_type = _contact_terms(eng, n_c)
    assert np.allclose(sum(by_type.values()), f_all, atol=1e-14, rtol=0.0)
    laws0 = {p: eng.laws[p] for p in eng.laws.pair_types()}
    mu = {p: (None if math.isinf(l.mu) else l.mu) for p, l in laws0.items()}
    for p, l in laws0.items():
        eng.laws.set(p, l.with_friction(0.0))
    by_type_mu0 = _contact_terms(eng, n_c)
    for p, l in laws0.items():
        eng.laws.set(p, l)
    assert np.allclose(sum(_contact_terms(eng, n_c).values()), f_all, atol=1e-14, rtol=0.0)

    nb = 6 * beam.n_nodes_owned
    gid_b = eng.body_node_ids(sysm.wires)
    nd_b = sysm.wires.node_dofs
    own_b = np.flatnonzero(nd_b[:, 0] < nb)
    mask_b = sysm.solver.bc_mask[0][:nb]

    def on_beam(f_nodes: np.ndarray) -> np.ndarray:  # minus a contact force on the beam's rows
        v = np.zeros(nb)
        np.subtract.at(v, nd_b[own_b].ravel(), f_nodes[gid_b[own_b]].ravel())
        return v

    terms_b: dict[str, np.ndarray] = {"beam internal": beam.residual_array("static").reshape(-1).copy()}
    for p in sorted(by_type):
        fn = by_type_mu0.get(p, np.zeros((n_c, 3)))
        terms_b[f"{p} normal"] = on_beam(fn)
        terms_b[f"{p} friction"] = on_beam(by_type[p] - fn)
    g = np.zeros(nb)
    grip_active = bool(sysm.grip is not None and sysm.grip.active)
    if sysm.grip is not None:
        idx, spring = sysm.grip.spring_forces()
        np.add.at(g, beam.translation_dofs()[idx].ravel(), spring.ravel())
    terms_b["catheter grip"] = g
    rel = np.zeros(nb)
    releases = []
    for r in sysm.releases:
        np.add.at(rel, r.dofs.ravel(), r.load().ravel())
        releases.append({"t0_s": r.t0, "fade_time_s": r.fade_time_s, "weight": r.weight,
                         "reaction_norm": _norm(r.reaction), "load_norm": _norm(r.load()),
                         "dofs_per_vertex": int(r.dofs.shape[1])})
    terms_b["hub reaction release"] = rel
    tie = np.zeros(nb)
    if sysm.pole_tie is not None:
        np.add.at(tie, *sysm.pole_tie.beam_rows())
    terms_b["distal pole tie"] = tie
    total_b = sum(terms_b.values())
    assert np.allclose(total_b, sysm.static_residual_beam(nodal_forces=f_all), atol=1e-12, rtol=0.0)

    terms_w: dict[str, np.ndarray] = {}
    if wall is not None:
        rw0 = wall.static_residual_array()
        nw = len(rw0)
        body = sysm.walls[0]
        gid_w = eng.body_node_ids(body)
        nd_w = body.node_dofs
        own_w = np.flatnonzero(nd_w[:, 0] < nw)
        mask_w = sysm.solver.bc_mask[1][:nw]
        terms_w["wall internal"] = rw0
        for p in sorted(by_type):
            v = np.zeros(nw)
            np.subtract.at(v, nd_w[own_w].ravel(), by_type[p][gid_w[own_w]].ravel())
            terms_w[f"{p} on wall"] = v
        total_w = sum(terms_w.values())
    else:
        total_w, mask_w, nw = np.zeros(0), np.zeros(0, dtype=bool), 0
    r_split = math.sqrt(float(np.sum(total_b[~mask_b] ** 2) + np.sum(total_w[~mask_w] ** 2)))

    # ------------------------------------------------------------------ per node (beam)
    free_b = ~mask_b
    T = total_b.reshape(-1, 6)
    fb = free_b.reshape(-1, 6)
    Tf = np.where(fb, T, 0.0)
    node_force = np.linalg.norm(Tf[:, :3], axis=1)
    node_moment = np.linalg.norm(Tf[:, 3:], axis=1)
    node_res = np.linalg.norm(Tf, axis=1)
    n_bnodes = len(T)
    free_nodes_b = fb.any(axis=1)
    # contact node <-> beam dof node
    cn_of_bnode = np.full(n_bnodes, -1, dtype=np.int64)
    cn_of_bnode[nd_b[own_b, 0] // 6] = gid_b[own_b]
    x_c = eng.x
    wire_of_cn = np.full(n_c, -1, dtype=np.int64)
    wire_of_cn[eng.seg_nodes[:, 0]] = eng.seg_wire
    wire_of_cn[eng.seg_nodes[:, 1]] = eng.seg_wire
    pos = x_c[cn_of_bnode]
    wire = wire_of_cn[cn_of_bnode]
    neck = dep.anatomy.neck
    nrm, ctr = np.asarray(neck.normal, float), np.asarray(neck.center, float)
    height = (pos - ctr) @ nrm
    hub = sysm.hub_position()
    d_hub = np.linalg.norm(pos - hub, axis=1)
    excl_ww = eng.node_excl[WIRE_WIRE][cn_of_bnode]
    zone_w = eng.node_ww[cn_of_bnode] if len(eng.node_ww) == n_c else np.ones(n_bnodes)
    tdofs = beam.translation_dofs()
    vtag = {}
    for name, tag in (("hub", HUB), ("proximal pole", PROXIMAL_POLE), ("distal pole", DISTAL_POLE)):
        vtag[name] = np.unique(tdofs[sysm.vertex_tags.find(tag), 0] // 6)
    f_wall_n = np.linalg.norm(by_type.get(WIRE_WALL, np.zeros((n_c, 3)))[cn_of_bnode], axis=1)
    cath = [p for p in by_type if p not in (WIRE_WIRE, WIRE_WALL)]
    f_cath_n = sum(np.linalg.norm(by_type[p][cn_of_bnode], axis=1) for p in cath) if cath else np.zeros(n_bnodes)
    f_ww_n = np.linalg.norm(by_type.get(WIRE_WIRE, np.zeros((n_c, 3)))[cn_of_bnode], axis=1)

    # wire-wire records: gap in the C1 onset band, stick / slip, friction utilisation
    law_ww = laws0[WIRE_WIRE]
    g0 = law_ww.smoothing_mm
    recs = [r for r in eng._records(False) if r.pair_type == WIRE_WIRE]
    fi = np.concatenate([r.finfo for r in recs])
    ii = np.concatenate([r.iinfo for r in recs]).astype(np.int64)
    rnodes = np.concatenate([r.nodes for r in recs])
    pen = -fi[:, K.FI_GAP]
    tn = fi[:, K.FI_TN]
    tt = np.linalg.norm(fi[:, K.FI_TT:K.FI_TT + 3], axis=1)
    util = np.where(tn > 0, tt / np.maximum(law_ww.mu * tn, 1e-300), 0.0) if law_ww.mu > 0 else np.zeros(len(tn))
    stick = ii[:, K.II_STICK].astype(bool)
    band = pen < g0
    slip_inc = fi[:, K.FI_SLIPINC]
    onset_cn = np.unique(rnodes[band][rnodes[band] >= 0]) if band.any() else np.zeros(0, dtype=np.int64)
    trans_sel = stick & (util > 0.9)
    trans_cn = np.unique(rnodes[trans_sel][rnodes[trans_sel] >= 0])
    slip_cn = np.unique(rnodes[~stick][rnodes[~stick] >= 0])
    bnode_of_cn = np.full(n_c, -1, dtype=np.int64)
    bnode_of_cn[cn_of_bnode[cn_of_bnode >= 0]] = np.flatnonzero(cn_of_bnode >= 0)

    def res_on(cn: np.ndarray) -> dict:
        bn = bnode_of_cn[cn]
        bn = bn[bn >= 0]
        return {"nodes": int(len(bn)), "residual_norm_N": _norm(node_res[bn]),
                "share_of_total_sq": float(np.sum(node_res[bn] ** 2) / max(np.sum(node_res ** 2), 1e-300)),
                "max_node_N": float(node_res[bn].max(initial=0.0))}

    def where(bn: int) -> dict:
        return {"beam_node": int(bn), "contact_node": int(cn_of_bnode[bn]), "wire": int(wire[bn]),
                "position_mm": pos[bn].tolist(), "height_above_neck_mm": float(height[bn]),
                "distance_to_hub_mm": float(d_hub[bn]), "near_hub": bool(d_hub[bn] < HUB_NEAR_MM),
                "wire_wire_excluded_pole_zone": bool(excl_ww[bn]), "wire_wire_zone_weight": float(zone_w[bn]),
                "tag": [k for k, v in vtag.items() if bn in v],
                "wall_contact_force_N": float(f_wall_n[bn]), "catheter_contact_force_N": float(f_cath_n[bn]),
                "wire_wire_contact_force_N": float(f_ww_n[bn]),
                "residual_force_N": float(node_force[bn]), "residual_moment_Nmm": float(node_moment[bn]),
                "in_wire_wire_onset_band": bool(cn_of_bnode[bn] in set(onset_cn.tolist())),
                "at_slipping_wire_wire_point": bool(cn_of_bnode[bn] in set(slip_cn.tolist())),
                "terms_at_node": {k: _norm(np.where(fb[bn], v.reshape(-1, 6)[bn], 0.0)) for k, v in terms_b.items()}}

    # ------------------------------------------------------------------ contributions table
    names_b = list(terms_b)
    A = np.stack([np.where(free_b, v, 0.0) for v in terms_b.values()])  # (k, ndof)
    dom_dof = np.argmax(np.abs(A), axis=0)
    An = np.stack([np.linalg.norm(a.reshape(-1, 6)[:, :3], axis=1) for a in A])
    dom_node = np.argmax(An, axis=0)  # by translational force at the node
    tot_sq = float(np.sum(total_b[free_b] ** 2))
    table = {}
    for k, name in enumerate(names_b):
        v = A[k]
        vn = v.reshape(-1, 6)
        nn = np.linalg.norm(vn, axis=1)
        sel = (dom_dof == k) & free_b & (np.abs(A).max(axis=0) > 0)
        seln = (dom_node == k) & (An.max(axis=0) > 0)
        table[name] = {
            "norm": _norm(v), "norm_translations_N": _norm(vn[:, :3]), "norm_rotations_Nmm": _norm(vn[:, 3:]),
            "dofs_where_largest": int(sel.sum()),
            "total_residual_norm_on_those_dofs": math.sqrt(float(np.sum(total_b[sel] ** 2))),
            "share_of_total_residual_sq_dofs": float(np.sum(total_b[sel] ** 2) / tot_sq),
            "nodes_where_largest_force": int(seln.sum()),
            "total_residual_norm_on_those_nodes": _norm(node_res[seln]),
            "share_of_total_residual_sq_nodes": float(np.sum(node_res[seln] ** 2) / tot_sq),
            "largest_node": where(int(np.argmax(nn))) if nn.max() > 0 else None, "largest_node_norm": float(nn.max()),
        }
    # the wall's rows
    wall_table = {}
    if wall is not None:
        tw_free = np.where(~mask_w, total_w, 0.0)
        for name, v in terms_w.items():
            wall_table[name] = {"norm": _norm(np.where(~mask_w, v, 0.0))}
        wall_nodes = np.linalg.norm(tw_free[nd_w[own_w]], axis=1)
        wall_table["total on wall rows"] = {
            "norm": _norm(tw_free), "dofs": int(nw), "free_dofs": int((~mask_w).sum()),
            "norm_on_node_translations": _norm(wall_nodes), "max_node_N": float(wall_nodes.max(initial=0.0)),
            "max_node_position_mm": x_c[gid_w[own_w][int(np.argmax(wall_nodes))]].tolist() if len(wall_nodes) else None,
            "nodes_above_1e-3_N": int((wall_nodes > 1e-3).sum()),
            "norm_other_rows": math.sqrt(max(float(np.sum(tw_free ** 2) - np.sum(wall_nodes ** 2)), 0.0))}

    # ------------------------------------------------------------------ distribution of the total
    order = np.argsort(node_res)[::-1]
    sq = node_res ** 2
    n_free_dofs = int(free_b.sum() + (~mask_w).sum())
    n_free_nodes = int(free_nodes_b.sum())
    top = [where(int(b)) | {"residual_N": float(node_res[b])} for b in order[:10]]
    dist = {
        "beam_free_dofs": int(free_b.sum()), "beam_free_nodes": n_free_nodes, "wall_free_dofs": int((~mask_w).sum()),
        "total_free_dofs": n_free_dofs,
        "norm_translations_N": _norm(node_force), "norm_rotations_Nmm": _norm(node_moment),
        "top10_share_sq": float(sq[order[:10]].sum() / sq.sum()), "top100_share_sq": float(sq[order[:100]].sum() / sq.sum()),
        "nodes_above": {f"{lv:g}": int((node_res > lv).sum()) for lv in LEVELS_N},
        "node_residual_percentiles_N": {f"p{q}": float(np.percentile(node_res[free_nodes_b], q))
                                        for q in (50, 90, 99, 99.9, 100)},
        "rms_per_free_node_N": _norm(node_res) / math.sqrt(n_free_nodes),
        "rms_per_free_dof": r_split / math.sqrt(n_free_dofs),
        "threshold_5e-3_as_rms_per_free_node_N": 5e-3 / math.sqrt(n_free_nodes),
        "top10_nodes": top,
    }
    # by location class
    def cls(mask) -> dict:
        return {"nodes": int(mask.sum()), "residual_norm": _norm(node_res[mask]),
                "share_sq": float(sq[mask].sum() / sq.sum()), "max_node_N": float(node_res[mask].max(initial=0.0))}
    classes = {
        "near_hub": cls(d_hub < HUB_NEAR_MM), "wire_wire_excluded_pole_zone": cls(excl_ww),
        "wire_wire_ramp": cls((zone_w > 0) & (zone_w < 1)),
        "wall_contact": cls(f_wall_n > 0), "catheter_contact": cls(f_cath_n > 0),
        "wire_wire_contact": cls(f_ww_n > 0), "no_contact": cls((f_wall_n == 0) & (f_cath_n == 0) & (f_ww_n == 0)),
        "below_neck_plane": cls(height < 0),
    }
    for name, v in vtag.items():
        classes[f"tag {name}"] = cls(np.isin(np.arange(n_bnodes), v))
    by_wire = np.bincount(np.maximum(wire, 0), weights=sq, minlength=int(wire.max()) + 1)

    # ------------------------------------------------------------------ hypotheses
    fric_b = sum(v for k, v in terms_b.items() if k.endswith("friction"))
    fric_on_wall = np.zeros(nw)
    if wall is not None:
        for p in by_type:
            fn = by_type_mu0.get(p, np.zeros((n_c, 3)))
            v = np.zeros(nw)
            np.subtract.at(v, nd_w[own_w].ravel(), (by_type[p] - fn)[gid_w[own_w]].ravel())
            fric_on_wall += v
    r_mu0 = math.sqrt(float(np.sum((total_b - fric_b)[free_b] ** 2)
                            + (np.sum((total_w - fric_on_wall)[~mask_w] ** 2) if wall is not None else 0.0)))
    is_fric = np.array([k.endswith("friction") for k in names_b])
    fric_dominated = is_fric[dom_node] & (An.max(axis=0) > 0)
    hyp = {
        "friction": {
            "mu": mu, "residual_with_friction_N": r_split, "residual_with_mu0_same_state_N": r_mu0,
            "friction_force_norm_on_beam_N": _norm(fric_b), "friction_force_norm_on_wall_N": _norm(fric_on_wall),
            "cos_residual_friction": float(np.dot(total_b[free_b], fric_b[free_b])
                                           / max(_norm(total_b[free_b]) * _norm(fric_b[free_b]), 1e-300)),
            "nodes_where_friction_is_largest_force": int(fric_dominated.sum()),
            "residual_on_those_nodes_N": _norm(node_res[fric_dominated]),
            "share_sq_on_those_nodes": float(sq[fric_dominated].sum() / sq.sum()),
            "wire_wire_points": int(len(tn)), "sticking": int(stick.sum()), "slipping": int((~stick).sum()),
            "sticking_with_utilisation_above_0.9": int(trans_sel.sum()),
            "max_abs_slip_increment_mm": float(np.abs(slip_inc).max(initial=0.0)),
            "max_x_minus_xn_mm": float(np.abs(eng.x - eng.xn).max()),
            "residual_at_nodes_of_slipping_points": res_on(slip_cn),
            "residual_at_nodes_of_near_transition_sticking_points": res_on(trans_cn),
        },
        "wire_wire_onset": {
            "smoothing_mm": g0, "points_in_band_0_g0": int(band.sum()),
            "points_in_band_0_0.1g0": int((pen < 0.1 * g0).sum()),
            "residual_at_nodes_of_band_points": res_on(onset_cn),
            "residual_at_nodes_of_all_ww_points": res_on(np.unique(rnodes[rnodes >= 0])),
        },
        "hub_release": {"releases": releases, "load_norm_total": _norm(rel), "grip_active": grip_active,
                        "grip_norm": _norm(g), "hub_node_residual_N": float(node_res[vtag["hub"]].max(initial=0.0)),
                        "hub_node": where(int(vtag["hub"][0])) if len(vtag["hub"]) else None},
    }
    # damping force of the last increment: mass-proportional Rayleigh part alpha M v (lumped per node)
    inc = sysm.last_increment
    if inc is not None:
        sec = beam.section
        rhoA = sec.rhoA_tonne_per_mm
        seg_len = np.linalg.norm(x_c[eng.seg_nodes[:, 1]] - x_c[eng.seg_nodes[:, 0]], axis=1)
        lump = np.zeros(n_c)
        np.add.at(lump, eng.seg_nodes[:, 0], 0.5 * seg_len)
        np.add.at(lump, eng.seg_nodes[:, 1], 0.5 * seg_len)
        u = np.asarray(inc["u"])  # per beam node (dof node order)
        v = u / inc["dt"]
        mass = rhoA * lump[np.maximum(cn_of_bnode, 0)]
        fd = dep.p.rayleigh_alpha_per_s * mass[:, None] * v[: n_bnodes]
        fdn = np.linalg.norm(np.where(fb[:, :3], fd, 0.0), axis=1)
        Tt = np.where(fb[:, :3], T[:, :3], 0.0)
        hyp["inertia_damping"] = {
            "last_dt_s": float(inc["dt"]), "max_increment_mm": float(np.abs(u).max()),
            "max_speed_mm_per_s": float(np.linalg.norm(v, axis=1).max()),
            "alpha_damping_force_norm_N": _norm(fdn), "alpha_damping_max_node_N": float(fdn.max()),
            "cos_residual_vs_alpha_damping_force": float(np.sum(Tt * fd) / max(_norm(Tt) * _norm(fd), 1e-300)),
            "kinetic_energy_final_mJ": metrics.get("kinetic_energy_final_mJ"),
            "note": "alpha M v with M lumped (rhoA x half the adjacent segment lengths), v = last increment / dt; "
                    "the stiffness-proportional part beta K v is not computed",
        }

    # ------------------------------------------------------------------ scales
    E = NitinolParameters().E_A_MPa
    d = dep.braid_params.wire_diameter_mm
    EI = float(beam.section.EI2_Nmm2)
    L = eng.seg_len0
    Lm = float(np.median(L))
    st = eng.state().summary
    f_wall_total = float(st["pairs"].get(WIRE_WALL, {}).get("normal_force_N", 0.0))
    f_ww_total = float(st["pairs"].get(WIRE_WIRE, {}).get("normal_force_N", 0.0))
    beam_int_nodes = np.linalg.norm(np.where(fb, terms_b["beam internal"].reshape(-1, 6), 0.0)[:, :3], axis=1)
    scales = {
        "E_MPa": E, "wire_diameter_mm": d, "EI_Nmm2": EI,
        "element_length_mm": {"median": Lm, "min": float(L.min()), "max": float(L.max())},
        "EI_over_L2_N": EI / Lm ** 2, "EI_over_0.2mm2_N": EI / 0.2 ** 2,
        "wall_contact_normal_force_total_N": f_wall_total, "wire_wire_normal_force_total_N": f_ww_total,
        "contact_summary": {k: v for k, v in st["pairs"].items()},
        "beam_internal_force_per_node_N": {"median": float(np.median(beam_int_nodes[free_nodes_b])),
                                           "p99": float(np.percentile(beam_int_nodes[free_nodes_b], 99)),
                                           "max": float(beam_int_nodes.max())},
        "residual_over_wall_force": r_split / max(f_wall_total, 1e-300),
        "max_node_residual_over_EI_L2": float(node_res.max()) / (EI / Lm ** 2),
        "rms_node_residual_over_EI_L2": dist["rms_per_free_node_N"] / (EI / Lm ** 2),
        "n_wires": int(len(np.unique(eng.seg_wire))),
    }
    hist = [{"t_s": r.get("time_s"), "newton_iterations": r.get("newton_iterations"), "residual_N": r.get("residual_N"),
             "wall_contact_force_N": r.get("wall_contact_force_N"), "max_penetration_mm": r.get("max_penetration_mm"),
             "active_wire_wire": r.get("active_wire_wire"), "forced": r.get("forced")} for r in dep.history[-20:]]
    last50 = [r.get("residual_N") for r in dep.history if r.get("stage") == "release"][-50:]
    hyp["newton_acceptance"] = {
        "newton_stagnation_atol_N": dep.p.newton_stagnation_atol_N, "newton_atol_N": dep.p.newton_atol_N,
        "newton_rtol": dep.p.newton_rtol,
        "last_50_release_steps_newton_residual_N": {"min": float(np.min(last50)), "median": float(np.median(last50)),
                                                    "max": float(np.max(last50))},
        "history_last_20": hist,
    }
    if newton > 0:
        hyp["newton_probe"] = newton_probe(dep, iterations=newton)
    return {
        "residual_norm_final_metrics_N": metrics.get("residual_norm_final"), "equilibrium_residual_N": r_ref,
        "residual_from_split_N": r_split, "equilibrium": metrics.get("equilibrium"),
        "restore_s": t_restore, "parameters_overrides": overrides,
        "final_time_s": float(beam.t), "hub_position_mm": hub.tolist(),
        "contributions_beam_rows": table, "contributions_wall_rows": wall_table,
        "distribution": dist, "by_location": classes,
        "by_wire_top10": [{"wire": int(w), "residual_norm": float(math.sqrt(by_wire[w]))}
                          for w in np.argsort(by_wire)[::-1][:10]],
        "hypotheses": hyp, "scales": scales,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work", type=Path, nargs="?", default=Path("/work/runs/audit-full"))
    ap.add_argument("--case", default="I")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="parameter override (default: wire_material=elastic, as the carried run had)")
    ap.add_argument("--out", type=Path, default=RESULT)
    ap.add_argument("--newton", type=int, default=40,
                    help="iterates of one more Newton step without the stagnation acceptance (0: skip)")
    a = ap.parse_args(argv)
    overrides = {"wire_material": "elastic"}
    for s in a.set:
        k, v = s.split("=", 1)
        overrides[k] = json.loads(v) if v[:1] in "0123456789-[{tf" and v not in ("elastic",) else v
    commit, host = git_commit(), machine()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    res = analyse(a.work, case=a.case, overrides=overrides, newton=a.newton)
    out = {"commit": commit, "machine": host, "date": started, "pack": str(PACK), "work": str(a.work),
           "case": a.case, **res}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1, default=float) + "\n")
    print(json.dumps({k: out[k] for k in ("residual_norm_final_metrics_N", "equilibrium_residual_N",
                                           "residual_from_split_N")}, default=float))
    for k, v in res["contributions_beam_rows"].items():
        print(f"{k:28s} norm {v['norm']:.4g}  dofs-largest {v['dofs_where_largest']:6d}  "
              f"res there {v['total_residual_norm_on_those_dofs']:.4g}  nodes-largest {v['nodes_where_largest_force']}"
              f"  res there {v['total_residual_norm_on_those_nodes']:.4g}")
    if "newton_probe" in res["hypotheses"]:
        npb = res["hypotheses"]["newton_probe"]
        print("newton probe:", npb["reason"], [f"{v:.3g}" for v in npb["residual_norms_N"]],
              f"static {npb['static_residual_before_N']:.4g} -> {npb['static_residual_after_N']:.4g}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
