"""What a blooming step's Newton iterations are made of, on windows of a deployment (issue 26).

    # once: a base in the middle of Case I quick's blooming (its work folder holds the partial checkpoint)
    .venv/bin/contour-fenicsx deploy --case I --preset quick --stop-after approach --no-pictures --out /tmp/q0
    cd benchmarks
    ../.venv/bin/python newton_anatomy.py window --base /tmp/q0 --work /tmp/q-mid --window 0.53 --label base
    # the windows, each from that base (two at a time on this machine's two cores)
    ../.venv/bin/python newton_anatomy.py window --base /tmp/q-mid --work /tmp/w1 --window 0.25 --label reference
    ../.venv/bin/python newton_anatomy.py window --base /tmp/q-mid --work /tmp/w2 --window 0.25 --label caps-4-8 \
        --set max_translation_update_wire_radii=4 --set free_translation_update_wire_radii=8
    ../.venv/bin/python newton_anatomy.py window ... --hybrid 0.05     # full contact tangent near the solution
    ../.venv/bin/python newton_anatomy.py window ... --shift 1.0       # regularized Newton (diagonal shift)
    # the Jacobian against central differences along plain Newton iterates of the first step of the window
    ../.venv/bin/python newton_anatomy.py fd --base /tmp/q-mid --work /tmp/fd --label gauss-newton
    ../.venv/bin/python newton_anatomy.py fd --base /tmp/q-mid --work /tmp/fd --label full-tangent \
        --set contact_geometric_tangent=true

``window`` resumes a copy of the base's checkpoints (``--set`` values are written into the copy's
``parameters.json``, so a window may change the physics: say so in its label) and runs the blooming for
``--window`` s of pseudo-time, logging each step's Newton residuals, the updates the translation cap
scaled, and each accepted step's final residual. Two prototypes of other Newton schemes patch the solver
for the window (diagnostics, not package options):

* ``--hybrid RHO``: the Gauss-Newton contact tangent until the residual has fallen below ``RHO`` times the
  step's first and the last iterate reduced it, then the full one (with the gap-curvature term) for the rest
  of the solve, back to Gauss-Newton for good if a full-tangent iterate raises the residual;
* ``--local-cap``: the translation cap applied to each wire vertex on its own (its translation and rotation
  scaled to the cap, the other vertices' updates left whole) instead of scaling the whole update by the worst
  vertex (``translation_cap="vertex"`` only);
* ``--anderson M``: Anderson acceleration (type II, memory ``M``) of the fixed-point map ``x -> x + d(x)``,
  ``d`` the (Gauss-Newton) update before the caps: each update is replaced by the mix of the last ``M + 1``
  iterates and updates that minimizes the update's norm, then capped as usual; the memory restarts with each
  solve and whenever the residual rose (``--anderson-reg``: Tikhonov weight on the normal equations);
* ``--sticky-pattern``: the factorized copy of the Jacobian keeps its pattern from one solve to the next
  (instead of building it afresh at each solve's first iterate), so the symbolic factorization is redone only
  when an entry outside it appears; the window also records the symbolic and numeric factorizations' counts
  and times (PETSc's log);
* ``--shift C``: regularized Newton, ``(J + s I_t) dx = -F`` with ``s = C (f / 0.1 N)^E 0.1 N / r`` on the
  wire translations, ``f`` the largest nodal force of the iterate, ``r`` the wire radius, ``E`` from
  ``--shift-exponent`` (1: the shift vanishes with the residual, as in Levenberg-Marquardt methods).

``fd`` runs plain Newton (full updates, no cap) from the first step's predicted state and, at every iterate,
compares the assembled Jacobian applied to the Newton update with the central difference of the residual
along it (step 1e-3 of the update), with and without the contact contribution, and evaluates the residual at
a quarter, half and the whole update. Results are merged by label into
``benchmarks/results/newton_anatomy_quick_I.json``. One rank. A diagnostic that patches internals.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import fcntl
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import dolfinx
import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)
from bench_scheme import _WindowSink
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy import system as S
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.run import parse_overrides
from contour_fenicsx.errors import RunStopped
from contour_fenicsx.io.results import atomic_write_json
from contour_fenicsx.solvers import nonlinear as NL
from contour_fenicsx.solvers import sparsity as SP

RESULT = Path(__file__).parent / "results" / "newton_anatomy_quick_I.json"


def _deployment(args: argparse.Namespace, sink: Any = None) -> Deployment:
    overrides = parse_overrides(args.set)
    params = preset(args.preset, **overrides)
    ck = args.work / "checkpoints"
    if args.work.exists():
        shutil.rmtree(args.work)
    shutil.copytree(args.base / "checkpoints", ck)
    if overrides:
        saved = json.loads((ck / "parameters.json").read_text())
        saved.update({k: getattr(params, k) for k in overrides})
        (ck / "parameters.json").write_text(json.dumps(saved))
    anatomy = get_anatomy(args.case, comm=MPI.COMM_WORLD, edge_length_mm=params.wall_edge_length_mm)
    return Deployment(params, anatomy, comm=MPI.COMM_WORLD, checkpoint_dir=ck, sink=sink, checkpoint_every_s=1e9)


def _wire_translation_rows(solver: Any) -> np.ndarray:
    """Local rows of the beam's translation dofs (the beam is unknown 0: (u, dtheta) blocked by 6)."""
    return solver.layout.local_index[0][:solver._n_owned(0)].reshape(-1, 6)[:, :3]


def _engines(solver: Any) -> list:
    return [c for c in solver.contributions if hasattr(getattr(c, "options", None), "geometric_tangent")]


def _set_tangent(solver: Any, full: bool) -> None:
    for c in _engines(solver):
        if c.options.geometric_tangent != full:
            object.__setattr__(c.options, "geometric_tangent", full)  # a frozen dataclass: the prototype's switch
            c._cache = {}


def _patch_hybrid(rho: float, stats: dict) -> None:
    solve, residual, jacobian = NL.NonlinearSolver.solve, NL.NonlinearSolver._residual, NL.NonlinearSolver._jacobian

    def p_solve(self):
        self._hyb = {"r": [], "full": False, "banned": False}
        _set_tangent(self, False)
        try:
            return solve(self)
        finally:
            _set_tangent(self, False)

    def p_residual(self, x, b):
        residual(self, x, b)
        if getattr(self, "_hyb", None) is not None:
            self._hyb["r"].append(float(b.norm()))

    def p_jacobian(self, x, A):
        h = getattr(self, "_hyb", None)
        if h is not None and len(h["r"]) >= 2:
            r = h["r"]
            if h["full"] and r[-1] > r[-2]:
                h["full"], h["banned"] = False, True
                stats["back_to_gauss_newton"] += 1
            elif not h["full"] and not h["banned"] and r[-1] < r[-2] and r[-1] < rho * r[0]:
                h["full"] = True
            _set_tangent(self, h["full"])
            stats["full_tangent_jacobians" if h["full"] else "gauss_newton_jacobians"] += 1
        return jacobian(self, x, A)

    NL.NonlinearSolver.solve, NL.NonlinearSolver._residual = p_solve, p_residual
    NL.NonlinearSolver._jacobian = p_jacobian


def _patch_shift(c: float, exponent: float, radius_mm: float, stats: dict) -> None:
    residual, jacobian = NL.NonlinearSolver._residual, NL.NonlinearSolver._jacobian

    def p_residual(self, x, b):
        residual(self, x, b)
        a = b.getArray(readonly=True)
        self._fmax = float(np.linalg.norm(a[_wire_translation_rows(self)], axis=1).max(initial=0.0))

    def p_jacobian(self, x, A):
        jacobian(self, x, A)
        f = getattr(self, "_fmax", None)
        if f is None:
            return
        s = c * (f / 0.1) ** exponent * 0.1 / radius_mm
        D = A.createVecLeft()
        D.set(0.0)
        diag = A.getDiagonal().getArray(readonly=True)
        with D as d:
            d[_wire_translation_rows(self).ravel()] = s
            d[diag == 1.0] = 0.0  # Dirichlet rows stay the identity
        A.setDiagonal(D, addv=PETSc.InsertMode.ADD_VALUES)
        A.assemble()
        stats["shifts_N_per_mm"].append(s)

    NL.NonlinearSolver._residual, NL.NonlinearSolver._jacobian = p_residual, p_jacobian


def _patch_local_cap(stats: dict) -> None:
    """Each wire vertex's translation capped on its own (its rotation scaled alike), instead of the whole update."""

    def p_update_scale(self, y):
        body = self.wires
        own = body.n_owned_nodes
        if getattr(self, "_anatomy_rows", None) is None:
            lo = y.getOwnershipRange()[0]
            k = next(i for i, ui in enumerate(self.solver.u) if ui is self.beam.w)
            gi = self.solver.layout.global_index[k]
            dofs = body.node_dofs[:own]
            self._anatomy_rows = ((gi[dofs] - lo).astype(np.int64), (gi[dofs + 3] - lo).astype(np.int64),
                                  self.contact.body_node_ids(body)[:own])
        trans, rot, gid = self._anatomy_rows
        near = self.contact.nodes_near_contact()[gid]
        limit = np.where(near, self.max_translation_update_mm, self.free_translation_update_mm)
        with y as a:
            d = np.linalg.norm(a[trans], axis=1)
            f = np.minimum(1.0, limit / np.maximum(d, 1e-300))
            cut = f < 1.0
            a[trans[cut]] *= f[cut, None]
            a[rot[cut]] *= f[cut, None]
        stats["vertices_capped"] += int(cut.sum())
        stats["updates_with_a_capped_vertex"] += int(cut.any())
        return 1.0

    S.DeviceSystem.update_scale = p_update_scale


def _install_anderson(solver: Any, memory: int, reg: float, stats: dict) -> None:
    """Anderson mixing of the updates in the solver's line-search pre-check, before its own (the caps)."""
    own, a_, k_ = solver.snes.getAttr("__precheck__")
    hist: dict[str, list] = {"x": [], "f": []}

    def pre(x, y):
        norms = solver._fnorms
        it = len(norms) - 1
        f = -y.getArray(readonly=True).copy()  # SNES steps x - y: the fixed-point residual is -y
        if it == 0 or (len(norms) >= 2 and norms[-1] > norms[-2]):
            stats["anderson_restarts"] += int(it > 0)
            hist["x"], hist["f"] = [], []
        hist["x"] = (hist["x"] + [x.getArray(readonly=True).copy()])[-(memory + 1):]
        hist["f"] = (hist["f"] + [f])[-(memory + 1):]
        if len(hist["f"]) >= 2:
            dX = np.diff(np.array(hist["x"]), axis=0).T
            dF = np.diff(np.array(hist["f"]), axis=0).T
            G = dF.T @ dF
            G += reg * np.trace(G) * np.eye(len(G))
            gamma = np.linalg.solve(G, dF.T @ f)
            with y as ya:
                ya[:] = -(f - (dX + dF) @ gamma)
            stats["anderson_mixed"] += 1
            stats["anderson_gamma_max"] = max(stats["anderson_gamma_max"], float(np.abs(gamma).max()))
        own(x, y, *a_, **k_)

    solver.snes.setLineSearchPreCheck(pre)


def window(args: argparse.Namespace) -> dict:
    stats: dict[str, Any] = {"back_to_gauss_newton": 0, "full_tangent_jacobians": 0, "gauss_newton_jacobians": 0,
                             "shifts_N_per_mm": [], "vertices_capped": 0, "updates_with_a_capped_vertex": 0}
    if args.hybrid is not None:
        _patch_hybrid(args.hybrid, stats)
    if args.local_cap:
        _patch_local_cap(stats)
    stats.update({"anderson_mixed": 0, "anderson_restarts": 0, "anderson_gamma_max": 0.0})
    if args.sticky_pattern:
        SP.NonzeroCopy.restart = lambda self: None  # the prototype: keep the copy's pattern across solves
    PETSc.Log.begin()
    sink = _WindowSink("blooming", args.window)
    dep = _deployment(args, sink)
    sink.dep = dep
    if args.shift is not None:
        _patch_shift(args.shift, args.shift_exponent, dep.r_wire, stats)
    steps: list[dict] = []
    step = S.DeviceSystem.step

    def p_step(self, t, dt):
        if args.anderson and not getattr(self.solver, "_anderson", False):
            _install_anderson(self.solver, args.anderson, args.anderson_reg, stats)
            self.solver._anderson = True
        n0 = self.solver.limited_updates
        rep = step(self, t, dt)
        steps.append({"t": t, "dt": dt, "converged": rep.converged, "iterations": rep.iterations,
                      "capped": self.solver.limited_updates - n0, "residuals": rep.residual_norms})
        return rep

    S.DeviceSystem.step = p_step
    t0 = time.perf_counter()
    try:
        dep.run(resume=True, stop_after="blooming")
    except RunStopped:
        pass
    wall = time.perf_counter() - t0
    final = np.array([s["residuals"][-1] for s in steps if s["converged"]])
    out = {"steps": len(steps), "rejected": sum(not s["converged"] for s in steps),
           "newton_iterations": sum(s["iterations"] for s in steps),
           "capped_updates": sum(s["capped"] for s in steps), "wall_time_s": wall,
           "t_start": sink.t_start, "t_end": steps[-1]["t"] if steps else None,
           "final_residual_N": {"p10": float(np.percentile(final, 10)), "median": float(np.median(final)),
                                "p90": float(np.percentile(final, 90)), "max": float(final.max()),
                                "above_1e-3": int((final > 1e-3).sum())} if len(final) else None,
           "prototype": {"hybrid_rho": args.hybrid, "shift_c": args.shift, "shift_exponent": args.shift_exponent,
                         "local_cap": bool(args.local_cap), "anderson_memory": args.anderson,
                         "anderson_reg": args.anderson_reg, "sticky_pattern": bool(args.sticky_pattern)},
           "factorizations": {name: {"count": int(info["count"]), "time_s": float(info["time"])}
                              for name, info in ((e, PETSc.Log.Event(e).getPerfInfo())
                                                 for e in ("MatLUFactorSym", "MatLUFactorNum"))},
           "prototype_stats": {k: (v if k != "shifts_N_per_mm" else
                                   ([float(q) for q in np.percentile(v, [10, 50, 90])] if v else None))
                               for k, v in stats.items()},
           "max_penetration_mm": max((float(r["max_penetration_mm"]) for r in sink.rows), default=None),
           "step_log": steps}
    dep.close()
    return out


def fd(args: argparse.Namespace) -> dict:
    dep = _deployment(args)
    rows: list[dict] = []
    solve = NL.NonlinearSolver.solve

    def residual(self, x):
        F = x.duplicate()
        self._residual(x, F)
        return F

    def blocks(self, v) -> dict:
        a = v.getArray(readonly=True)
        r = a[self.layout.local_index[0][:self._n_owned(0)]].reshape(-1, 6)
        return {"translations": float(np.linalg.norm(r[:, :3])), "rotations": float(np.linalg.norm(r[:, 3:]))}

    def jacobian(self, x0):
        self._lag_store = None
        self._assign(x0)
        self._ensure_matrix()  # a grown contact pattern replaces the matrix: take self.A after this
        self._jacobian(x0, self.A)

    def directional_error(self, x0, d, h=1e-3):
        jacobian(self, x0)
        Jd = x0.duplicate()
        self.A.mult(d, Jd)
        xp, xm = x0.copy(), x0.copy()
        xp.axpy(h, d)
        xm.axpy(-h, d)
        g = residual(self, xp)
        g.axpy(-1.0, residual(self, xm))
        g.scale(1.0 / (2 * h))
        g.axpy(-1.0, Jd)
        return g.norm() / Jd.norm(), blocks(self, g)

    def p_solve(self):
        if rows:
            return solve(self)
        self._ensure_matrix()
        dolfinx.fem.petsc.assign(self.u, self.x)
        for k in range(args.iterations):
            x0 = self.x.copy()
            jacobian(self, x0)
            F0 = residual(self, x0)
            ksp = PETSc.KSP().create(self.A.getComm())
            ksp.setOperators(self.A)
            ksp.setType("preonly")
            ksp.getPC().setType("lu")
            ksp.getPC().setFactorSolverType("mumps")
            d = x0.duplicate()
            ksp.solve(F0, d)
            d.scale(-1.0)
            ksp.destroy()
            err, err_blocks = directional_error(self, x0, d)
            keep = self.contributions
            self.contributions = []
            self._ensure_matrix = lambda: None  # keep the matrix (and its contact pattern) as it is
            err_beam, _ = directional_error(self, x0, d)
            del self._ensure_matrix
            self.contributions = keep
            along = []
            for a in (0.25, 0.5, 1.0):
                x1 = x0.copy()
                x1.axpy(a, d)
                along.append(float(residual(self, x1).norm()))
            dd = d.getArray(readonly=True)[_wire_translation_rows(self)]
            rows.append({"iterate": k, "residual_N": float(F0.norm()), "update_norm": float(d.norm()),
                         "largest_translation_mm": float(np.linalg.norm(dd, axis=1).max(initial=0.0)),
                         "jacobian_relative_error": float(err), "error_by_rows": err_blocks,
                         "beam_only_relative_error": float(err_beam),
                         "residual_at_quarter_half_whole_update": along})
            print(rows[-1], flush=True)
            self.x.axpy(1.0, d)
        raise RunStopped("fd done")

    NL.NonlinearSolver.solve = p_solve
    try:
        dep.run(resume=True, stop_after="blooming")
    except RunStopped:
        pass
    dep.close()
    return {"iterates": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name in ("window", "fd"):
        p = sub.add_parser(name)
        p.add_argument("--base", type=Path, required=True, help="run folder whose checkpoints the window starts from")
        p.add_argument("--work", type=Path, required=True, help="folder for this run (replaced)")
        p.add_argument("--case", default="I")
        p.add_argument("--preset", default="quick")
        p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
        p.add_argument("--label", required=True)
        p.add_argument("--no-record", action="store_true", help="do not write the result JSON (e.g. the base)")
    pw = sub.choices["window"]
    pw.add_argument("--window", type=float, default=0.25, help="pseudo-time of blooming to run, s")
    pw.add_argument("--hybrid", type=float, default=None, metavar="RHO")
    pw.add_argument("--shift", type=float, default=None, metavar="C")
    pw.add_argument("--shift-exponent", type=float, default=1.0)
    pw.add_argument("--local-cap", action="store_true", help="cap each vertex on its own (translation cap 'vertex')")
    pw.add_argument("--anderson", type=int, default=0, metavar="M", help="Anderson mixing of the updates, memory M")
    pw.add_argument("--anderson-reg", type=float, default=1e-10)
    pw.add_argument("--sticky-pattern", action="store_true", help="keep the factorized copy's pattern across solves")
    sub.choices["fd"].add_argument("--iterations", type=int, default=10)
    args = ap.parse_args()
    if MPI.COMM_WORLD.size != 1:
        raise SystemExit("newton_anatomy.py runs on one rank")
    t0 = time.time()
    out = window(args) if args.command == "window" else fd(args)
    if args.no_record:
        return
    record = {"label": args.label, "command": args.command, "overrides": args.set, "base": str(args.base),
              "commit": git_commit(), "machine": machine(), "date": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime(t0)),
              **out}
    with open(Path(tempfile.gettempdir()) / "newton_anatomy.lock", "w") as lock:  # two windows at a time merge into one file
        fcntl.flock(lock, fcntl.LOCK_EX)
        data = json.loads(RESULT.read_text()) if RESULT.exists() else {"benchmark": "newton_anatomy", "runs": {}}
        data["runs"][f"{args.command}:{args.label}"] = record
        atomic_write_json(RESULT, data)
    print(json.dumps({k: v for k, v in record.items() if k not in ("step_log", "machine", "iterates")}, indent=1))


if __name__ == "__main__":
    main()
