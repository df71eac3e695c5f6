"""Probe the Newton iterations of a stopped deployment: resume a *copy* of its work folder and log each iterate.

    cp -r runs/full-I/run /tmp/probe-run          # a copy: the probe resumes it and must not touch the run
    cd benchmarks && ../.venv/bin/mpiexec -n 2 ../.venv/bin/python probe_newton.py /tmp/probe-run 2 \
        --case I --preset full [--set NAME=VALUE ...]

``2``: stop (``MPI.Abort``) after that many step attempts. A ``--set`` that changes a parameter of the
physics is refused on resume unless the copy's ``checkpoints/parameters.json`` is edited to match.
At every residual evaluation of the coupled system, rank 0 prints ``PROBE eval``: the residual norm,
its beam-force part split by where the vertices are relative to the catheter tip (inside the lumen more
than 0.3 mm back, within 0.3 mm of the tip, beyond it), the largest nodal forces with their axial
distance from the tip and radius from the axis, and the active and sticking contact points per pair
type; ``PROBE scale``: the factor the cap on vertex translations put on the update. Used for "Why the
blooming's steps take 10 iterations" in docs/deploy.md. A diagnostic that patches internals, not a
benchmark: its output is read, not recorded.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import sys

import numpy as np
from mpi4py import MPI

from contour_fenicsx.cli import main
from contour_fenicsx.deploy import system as S
from contour_fenicsx.solvers import nonlinear as NL

comm = MPI.COMM_WORLD
state = {"system": None, "evals": 0, "attempts": 0}
_residual, _step, _limit = NL.NonlinearSolver._residual, S.DeviceSystem._step, S.DeviceSystem.update_scale


def residual(self, x, b) -> None:
    _residual(self, x, b)
    system = state["system"]
    if system is None or self is not system.solver:
        return
    state["evals"] += 1
    beam, cath = system.beam, system.catheter
    n_own = 6 * beam.n_nodes_owned
    r = b.array_r[:n_own]
    td = beam.translation_dofs()
    owned = np.flatnonzero(td[:, 0] < n_own)
    force = np.linalg.norm(r[td[owned]], axis=1)
    moment = np.linalg.norm(r[td[owned] + 3], axis=1)
    rel = beam.vertex_positions()[owned] - cath.axis_point
    axial = rel @ cath.axis_direction
    radius = np.linalg.norm(rel - np.outer(axial, cath.axis_direction), axis=1)
    axial -= cath.tip_mm
    top = [(float(force[i]), float(axial[i]), float(radius[i])) for i in np.argsort(-force)[:4]]
    top = sorted(sum(comm.allgather(top), []), reverse=True)[:4]
    zones = comm.allreduce(np.array([np.sum(force[axial < -0.3] ** 2), np.sum(force[np.abs(axial) <= 0.3] ** 2),
                                     np.sum(force[axial > 0.3] ** 2), np.sum(moment ** 2)]), op=MPI.SUM)
    pairs = {k: (v["active_points"], v["sticking_points"]) for k, v in system.contact.state().summary["pairs"].items()}
    if comm.rank == 0:
        print(f"PROBE eval {state['evals']} |r| {np.sqrt(zones.sum()):.3e} N; force by zone (lumen, tip, beyond) "
              f"{np.sqrt(zones[:3]).round(4).tolist()} N, moments {np.sqrt(zones[3]):.3e} N mm; largest (N, mm from "
              f"tip, mm from axis) {[tuple(round(v, 4) for v in t) for t in top]}; pairs (active, sticking) {pairs}",
              flush=True)


def step(self, t: float, dt: float, *, frozen: bool):
    state["system"] = self
    state["attempts"] += 1
    if comm.rank == 0:
        print(f"PROBE attempt {state['attempts']} t={t:.6g} s dt={dt:.3g} s", flush=True)
    report = _step(self, t, dt, frozen=frozen)
    if comm.rank == 0:
        print(f"PROBE attempt {state['attempts']}: converged {report.converged}, {report.iterations} iterations",
              flush=True)
    if state["attempts"] >= int(sys.argv[2]):
        comm.Barrier()
        comm.Abort(0)
    return report


def limit(self, y) -> float:
    s = _limit(self, y)
    if comm.rank == 0:
        print(f"PROBE scale {s:.3f}", flush=True)
    return s


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    NL.NonlinearSolver._residual, S.DeviceSystem._step, S.DeviceSystem.update_scale = residual, step, limit

    main(["deploy", *sys.argv[3:], "--out", sys.argv[1], "--resume"])
