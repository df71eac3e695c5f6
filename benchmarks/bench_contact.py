"""Contact search and assembly time against the number of wire segments.

Networks:

* ``braid``: a cylindrical braid of 2 x 72 helical wires (45 degrees, radius
  3.5 mm, segment length 0.05 mm) whose two helix directions sit 2 r - 1 um
  apart radially, so that every crossing is an active point contact, inside
  a triangulated cylindrical wall that the outer wires press (wire-wall
  contact on every outer wire);
* ``random``: 144 persistent random walks with the same segment length in a
  box of the braid's shell volume (contacts wherever walks meet);
* ``device``: the 2 x 72 Contour braid of ``contour_fenicsx.meshes.braid``
  (default crossing placement, and uniform 0.05 mm elements) in its
  undeployed state, contact radius enlarged by 5 um so that its crossings
  are active, hub and pole zones excluded from wire-wire contact (as the
  deployment does), inside a spherical wall.

For each network it times, on one process: the candidate search (grid broad
phase + narrow phase, i.e. a Verlet rebuild), the per-iteration position
gather and rebuild check, the kernels (residual only, residual + tangent),
the PETSc insertion of the residual and tangent entries, the pattern
extension of the matrix, and, for comparison, one sparse LU solve (PETSc LU
with nested dissection, and MUMPS) of the coupled Jacobian of a linear
Timoshenko beam model of the wires (6 dofs per node) plus the contact
blocks (PETSc's LU only for the smallest size: it is far slower). Times
are the minimum of ``--repeat`` runs. Writes
``benchmarks/results/contact.json``.

    .venv/bin/python benchmarks/bench_contact.py [--sizes 10000 40000 160000] [--repeat 3]
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from _provenance import git_commit  # benchmarks/_provenance.py (scripts run from this folder)
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.contact import ContactContribution, ContactOptions, SurfaceBody, WireBody, default_laws
from contour_fenicsx.contact.reference_models import polyline_mesh, timoshenko_residual, triangle_mesh
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions

R_WIRE = 0.015
H_SEG = 0.05
T_WALL = 0.5


def _machine() -> dict:
    commit = git_commit()
    return {"platform": platform.platform(), "python": sys.version.split()[0], "cpus": os.cpu_count(),
            "processor": platform.processor(), "commit": commit, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def braid_network(n_segments: int, *, n_per_dir: int = 72, radius: float = 3.5, angle_deg: float = 45.0):
    """Wires (polylines) of a cylindrical braid with active crossings, and its wall."""
    n_wires = 2 * n_per_dir
    nseg = max(2, n_segments // n_wires)
    L = nseg * H_SEG
    a = math.radians(angle_deg)
    height = L * math.cos(a)
    z = np.linspace(0.0, height, nseg + 1)
    off = R_WIRE - 0.5e-3  # crossing centrelines 2 r - 1 um apart
    wires = []
    for s in (+1, -1):
        Rs = radius + s * off
        for i in range(n_per_dir):
            phi = 2 * math.pi * i / n_per_dir + s * z * math.tan(a) / Rs
            wires.append(np.column_stack([Rs * np.cos(phi), Rs * np.sin(phi), z]))
    # wall: cylinder whose mid-surface is pressed 1 um by the outer wires
    Rw = radius + off + R_WIRE + 0.5 * T_WALL - 1e-3
    nth = int(math.ceil(2 * math.pi * Rw / 0.15))
    nz = max(2, int(math.ceil(height / 0.15)))
    th = np.linspace(0, 2 * math.pi, nth, endpoint=False)
    zz = np.linspace(-0.2, height + 0.2, nz + 1)
    T, Z = np.meshgrid(th, zz, indexing="ij")
    pts = np.column_stack([Rw * np.cos(T.ravel()), Rw * np.sin(T.ravel()), Z.ravel()])
    idx = np.arange(T.size).reshape(T.shape)
    nxt = np.roll(idx, -1, axis=0)
    a_, b_, c_, d_ = idx[:, :-1].ravel(), nxt[:, :-1].ravel(), nxt[:, 1:].ravel(), idx[:, 1:].ravel()
    tris = np.concatenate([np.column_stack([a_, b_, c_]), np.column_stack([a_, c_, d_])])
    return wires, (pts, tris)


def random_network(n_segments: int, *, n_wires: int = 144, radius: float = 3.5, seed: int = 0):
    """Persistent random walks in a box with the braid's shell volume (no wall)."""
    rng = np.random.default_rng(seed)
    nseg = max(2, n_segments // n_wires)
    height = nseg * H_SEG * math.cos(math.radians(45))
    vol = 2 * math.pi * radius * height * 4 * R_WIRE
    side = vol ** (1 / 3)
    wires = []
    for _ in range(n_wires):
        p = rng.uniform(0, side, 3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pts = [p.copy()]
        for _ in range(nseg):
            d = d + 0.3 * rng.normal(size=3)
            d /= np.linalg.norm(d)
            p = p + H_SEG * d
            for k in range(3):  # reflect at the box
                if p[k] < 0 or p[k] > side:
                    d[k] = -d[k]
                    p[k] = min(max(p[k], 0.0), side)
            pts.append(p.copy())
        wires.append(np.array(pts))
    return wires, None


def device_network(target_element_length_mm: float | None):
    """The undeployed Contour braid and a spherical wall around it."""
    params = BraidParameters() if target_element_length_mm is None else BraidParameters(
        target_element_length_mm=target_element_length_mm)
    g = braid_geometry(params)
    wires = [g.x[g.vertex_offsets[w]:g.vertex_offsets[w + 1]] for w in range(params.n_wires)]
    poles = np.flatnonzero(g.vertex_tag > 0)  # hub and pole zones: no wire-wire contact there
    # icosphere-like wall: a UV sphere of radius slightly above the device radius
    Rw = 0.5 * params.device_diameter_mm + 0.5 * T_WALL - 1e-3
    n = 96
    th = np.linspace(0, math.pi, n // 2 + 1)[1:-1]
    ph = np.linspace(0, 2 * math.pi, n, endpoint=False)
    TH, PH = np.meshgrid(th, ph, indexing="ij")
    c = np.asarray(g.centre, float)
    pts = np.column_stack([np.sin(TH.ravel()) * np.cos(PH.ravel()), np.cos(TH.ravel()),
                           np.sin(TH.ravel()) * np.sin(PH.ravel())]) * Rw + c
    pts = np.vstack([pts, c + [0, Rw, 0], c + [0, -Rw, 0]])
    idx = np.arange(TH.size).reshape(TH.shape)
    nxt = np.roll(idx, -1, axis=1)
    a_, b_, c_, d_ = idx[:-1].ravel(), nxt[:-1].ravel(), nxt[1:].ravel(), idx[1:].ravel()
    tris = [np.column_stack([a_, b_, c_]), np.column_stack([a_, c_, d_])]
    top, bot = TH.size, TH.size + 1
    tris.append(np.column_stack([np.full(n, top), idx[0], nxt[0]]))
    tris.append(np.column_stack([np.full(n, bot), nxt[-1], idx[-1]]))
    return wires, (pts, np.concatenate(tris)), poles


def _best(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def run_case(name: str, wires, wall, *, repeat: int, lu: bool, petsc_lu: bool, radius_extra: float = 0.0,
             excluded=None) -> dict:
    comm = MPI.COMM_SELF
    t0 = time.perf_counter()
    mesh, tags = polyline_mesh(comm, wires)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (6,)))
    w = dolfinx.fem.Function(V, name="beam")
    v = ufl.TestFunction(V)
    F = [timoshenko_residual(w, v, E_MPa=5e4, nu=0.33, radius_mm=R_WIRE)]
    unknowns = [w]
    J = [[ufl.derivative(F[0], w)]]
    # clamp the first node of every wire (the model is then non-singular)
    starts = np.array([p[0] for p in wires])
    ends = dolfinx.fem.locate_dofs_geometrical(
        V, lambda x: np.min(np.linalg.norm(x.T[:, None, :] - starts[None, :, :], axis=2), axis=1) < 1e-9)
    bcs = [dolfinx.fem.dirichletbc(np.zeros(6), ends, V)]
    walls = []
    n_tri = 0
    if wall is not None:
        wmesh = triangle_mesh(comm, *wall)
        n_tri = len(wall[1])
        W = dolfinx.fem.functionspace(wmesh, ("Lagrange", 1, (3,)))
        uw = dolfinx.fem.Function(W, name="wall")
        dw = ufl.TestFunction(W)
        Fw = ufl.inner(ufl.grad(uw), ufl.grad(dw)) * ufl.dx(metadata={"quadrature_degree": 1}) + ufl.dot(uw, dw) * \
            ufl.dx(metadata={"quadrature_degree": 2})
        F.append(Fw)
        unknowns.append(uw)
        J = [[J[0][0], None], [None, ufl.derivative(Fw, uw)]]
        walls.append(SurfaceBody(uw, thickness_mm=T_WALL))
    t_mesh = time.perf_counter() - t0
    laws = default_laws(wire_radius_mm=R_WIRE, mu=0.3)
    body = WireBody(w, radius_mm=R_WIRE + radius_extra, wire_ids=tags,
                    exclude_input_nodes={"wire-wire": excluded} if excluded is not None else None)
    contact = ContactContribution(wires=[body], walls=walls, laws=laws, options=ContactOptions())
    t0 = time.perf_counter()
    solver = NonlinearSolver(F if len(F) > 1 else F[0], unknowns if len(unknowns) > 1 else w, J=J, bcs=bcs,
                             contributions=[contact], options=SolverOptions(linear_solver="lu"),
                             prefix=f"bench_{name}_")
    t_setup = time.perf_counter() - t0
    n_seg = len(contact.seg_nodes)
    out = {"network": name, "segments": n_seg, "pieces": len(contact.piece_nodes), "wall_triangles": n_tri,
           "dofs": solver.layout.n_global, "time_mesh_and_forms_s": t_mesh, "time_solver_setup_s": t_setup}

    # ---- search (a Verlet rebuild: grid broad phase + narrow phase + pattern keys)
    out["time_search_s"] = _best(contact._rebuild, repeat)
    out["candidates_wire_wire"] = len(contact.cand_ww)
    out["candidates_wire_wall"] = int(sum(len(c) for c in contact.cand_wall))

    # ---- per-iteration gather + rebuild check (positions changed, no rebuild)
    def gather():
        w.x.array[:] += 1e-9
        contact.prepare()

    rebuilds = contact.stats["rebuilds"]
    out["time_gather_and_check_s"] = _best(gather, repeat)
    assert contact.stats["rebuilds"] == rebuilds, "the timing of the check triggered a rebuild"

    # ---- kernels and PETSc insertion
    def eval_res():
        contact._cache = {}
        contact._records(False)

    out["time_kernels_residual_s"] = _best(eval_res, repeat)
    recs = contact._records(False)
    st = contact.state()
    out["active"] = {k: v["active_points"] for k, v in st.summary["pairs"].items()}
    kinds = np.concatenate([rs.iinfo[:, 0] for rs in recs]) if recs else np.zeros(0)
    out["active_by_kind"] = {"point": int(np.sum(kinds == 0)), "line": int(np.sum(kinds == 1)),
                             "wall": int(np.sum(kinds == 2))}
    b = solver.b

    def ins_res():
        contact.add_residual(b)

    out["time_insert_residual_s"] = _best(ins_res, repeat)
    solver._ensure_matrix()  # as in the solver's Jacobian callback: blended wall claims may extend the pattern
    A = solver.A

    def fe_jac():
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix(A, solver.J, solver.bcs, diag=1.0)
        A.assemble(PETSc.Mat.AssemblyType.FLUSH)

    out["time_fe_jacobian_assembly_s"] = _best(fe_jac, repeat)
    t_eval, t_ins = [], []
    for _ in range(repeat):
        fe_jac()
        e0, i0 = contact.stats["time_eval_s"], contact.stats["time_assembly_s"]
        contact.add_jacobian(A)
        A.assemble()
        t_eval.append(contact.stats["time_eval_s"] - e0)
        t_ins.append(contact.stats["time_assembly_s"] - i0)
    out["time_kernels_residual_and_tangent_s"] = min(t_eval)
    out["time_insert_tangent_s"] = min(t_ins)

    # ---- pattern extension (in place)
    def pattern():
        contact.pattern_version += 1
        solver._ensure_matrix()

    out["time_pattern_update_s"] = _best(pattern, repeat)
    out["matrix_nonzeros"] = int(solver.A.getInfo()["nz_used"])

    # ---- one Newton iteration's contact work, as the solver does it (no rebuild)
    def iteration():
        w.x.array[:] += 1e-9  # a new iterate
        contact.prepare()  # gather, rebuild check, residual records
        contact.add_residual(b)
        solver._ensure_matrix()
        A.zeroEntries()
        contact.add_jacobian(A)
        A.assemble()

    rebuilds = contact.stats["rebuilds"]
    out["time_contact_per_newton_iteration_s"] = _best(iteration, repeat)
    assert contact.stats["rebuilds"] == rebuilds
    out["time_contact_per_iteration_with_rebuild_s"] = (out["time_contact_per_newton_iteration_s"]
                                                        + out["time_search_s"] + out["time_pattern_update_s"])

    # ---- one LU solve of the coupled Jacobian
    if lu:
        solver.assemble_jacobian()
        for st_name in (("petsc", "mumps") if petsc_lu else ("mumps",)):
            ksp = PETSc.KSP().create(comm)
            ksp.setOperators(solver.A)
            ksp.setType("preonly")
            pc = ksp.getPC()
            pc.setType("lu")
            pc.setFactorSolverType(st_name)
            if st_name == "petsc":
                pc.setFactorOrdering("nd")
            x = solver.A.createVecRight()
            rhs = solver.A.createVecLeft()
            rhs.setRandom()
            t0 = time.perf_counter()
            ksp.setUp()
            ksp.solve(rhs, x)
            out[f"time_lu_{st_name}_s"] = time.perf_counter() - t0
            ksp.destroy()
    solver.destroy()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[10000, 40000, 160000])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--lu-max-segments", type=int, default=80000, help="skip the LU comparison above this")
    p.add_argument("--petsc-lu-max-segments", type=int, default=10000,
                   help="also time PETSc's own LU (nested dissection) up to this size (it is 20-50x slower)")
    p.add_argument("--no-device", action="store_true", help="skip the Contour device networks")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "contact.json")
    a = p.parse_args()
    results = []
    cases = []
    for n in a.sizes:
        cases.append((f"braid-{n}", lambda n=n: braid_network(n), 0.0))
        cases.append((f"random-{n}", lambda n=n: random_network(n), 0.0))
    if not a.no_device:
        cases.append(("device-crossings", lambda: device_network(None), 0.005))
        cases.append(("device-0.05mm", lambda: device_network(0.05), 0.005))
    for name, make, extra in cases:
        made = make()
        wires, wall = made[:2]
        excluded = made[2] if len(made) > 2 else None
        nseg = sum(len(w) - 1 for w in wires)
        r = run_case(name.split("-")[0], wires, wall, repeat=a.repeat, lu=nseg <= a.lu_max_segments,
                     petsc_lu=nseg <= a.petsc_lu_max_segments, radius_extra=extra, excluded=excluded)
        r["case"] = name
        print(json.dumps(r), flush=True)
        results.append(r)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"benchmark": "contact", "command": "python benchmarks/bench_contact.py " + " ".join(sys.argv[1:]),
           "machine": _machine(),
           "note": "one process; times are minima of the repeats on a 2-core machine shared with other jobs; "
                   "LU = factorization + solve of the coupled (linear Timoshenko beam + contact) Jacobian",
           "results": results}
    a.out.write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
