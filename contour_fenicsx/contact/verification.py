"""Verification cases of the contact engine (``contour-fenicsx verify CASE``).

* ``capstan``: a cable wrapped over a fixed cylinder and pulled until it
  slides; tension ratio against Euler-Eytelwein ``exp(mu theta)``.
* ``press-pull``: a straight wire pressed on a rigid plane or on a deformable
  wall with a line load and pulled along its axis by a prescribed end
  displacement: the friction force equals ``eps_t |slip| L`` below ``mu N``
  (stick) and ``mu N`` when sliding.
* ``crossed-beams``: two simply supported beams crossed at midspan, load P on
  the top one: contact force P, deflections P L^3 / (48 EI) each.
* ``bounce``: a frictionless wire dropped on a rigid plane (Newmark
  trapezoidal rule): energy before and after the bounce.

Each returns the JSON of :func:`contour_fenicsx.verify.make_result`; the tests
call the same functions.
"""

from __future__ import annotations

import dataclasses
import math

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact.bodies import SurfaceBody, WireBody
from contour_fenicsx.contact.engine import ContactContribution, ContactOptions
from contour_fenicsx.contact.laws import WIRE_RIGID, WIRE_WALL, WIRE_WIRE, default_laws
from contour_fenicsx.contact.obstacles import CatheterLumen, Cylinder, Obstacle, Plane
from contour_fenicsx.contact.reference_models import (
    cable_residual,
    membrane_foundation_residual,
    polyline_mesh,
    rectangle_surface,
)
from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.forms.dynamics import newmark_acceleration, newmark_update
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.solvers import (
    JIT_WAIT,
    AdaptiveStepper,
    Contribution,
    NonlinearSolver,
    SolverOptions,
    StepperOptions,
)
from contour_fenicsx.verify import Option, make_result, register


class NodalLoad:
    """A constant force on one node of a P1 vector unknown (a solver contribution).

    Args:
        u: The unknown.
        point: The node nearest this point carries the load.
        force: Force vector (N); the residual gets ``-force`` there.
    """

    pattern_version = 0
    adds_entries = True

    def __init__(self, u: dolfinx.fem.Function, point, force) -> None:
        self.u = u
        self.point = np.asarray(point, dtype=float)
        self.force = np.asarray(force, dtype=float)

    def setup(self, solver) -> None:
        """Find the loaded node and its global rows."""
        V = self.u.function_space
        comm = solver.comm
        k = next(i for i, ui in enumerate(solver.u) if ui is self.u)
        bs = V.dofmap.index_map_bs
        X = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local]
        d = np.linalg.norm(X - self.point, axis=1) if len(X) else np.array([np.inf])
        i = int(np.argmin(d))
        best = comm.allreduce((float(d[i]), comm.rank), op=MPI.MINLOC)
        self.rows = (solver.layout.global_index[k][bs * i + np.arange(3)].astype(PETSc.IntType)
                     if best[1] == comm.rank else np.zeros(0, dtype=PETSc.IntType))
        self.solver = solver

    def prepare(self) -> None:
        """Nothing to update."""

    def add_residual(self, b) -> None:
        """Add ``-force`` at the loaded node."""
        if len(self.rows):
            b.setValues(self.rows, -self.force, addv=PETSc.InsertMode.ADD_VALUES)
        b.assemble()

    def add_jacobian(self, A) -> None:
        """A constant load has no tangent."""

    def sparsity(self) -> None:
        """No entries beyond the finite element pattern."""
        return None


class QuasiStatic:
    """A :class:`~contour_fenicsx.solvers.stepping.Steppable` for load paths with contact.

    Args:
        solver: The Newton solver.
        contact: The contact contribution (its history is committed per step).
        unknowns: Functions to snapshot and restore.
        apply: Called with the load parameter t before each solve.
        on_commit: Called after each accepted step with (t, ContactState).
    """

    def __init__(self, solver, contact, unknowns, apply, on_commit=None) -> None:
        self.solver, self.contact, self.unknowns = solver, contact, list(unknowns)
        self.apply, self.on_commit = apply, on_commit
        self.iterations: list[int] = []

    def snapshot(self):
        """The unknowns' arrays and the contact's committed state."""
        return [u.x.array.copy() for u in self.unknowns], self.contact.snapshot()

    def restore(self, snap) -> None:
        """Go back to a :meth:`snapshot`."""
        arrays, c = snap
        for u, a in zip(self.unknowns, arrays):
            u.x.array[:] = a
        self.contact.restore(c)

    def step(self, t: float, dt: float):
        """Apply the load at ``t`` and solve."""
        self.apply(t)
        rep = self.solver.solve()
        return rep

    def check(self, report) -> str | None:
        """Every converged step is accepted."""
        return None

    def commit(self, t: float, dt: float) -> None:
        """Commit the contact history (and report the committed state)."""
        st = self.contact.commit()
        if self.on_commit is not None:
            self.on_commit(t, st)


def _cable_force(x0, x1, h0, EA, e0) -> float:
    """Axial force (N) of a cable element from its end positions (Green strain law)."""
    lam = np.linalg.norm(np.asarray(x1) - np.asarray(x0)) / h0
    return EA * (0.5 * (lam**2 - 1.0) - e0) * lam


def _node_positions(body: WireBody, comm) -> np.ndarray:
    """(n, 3) current position of every node by its input index (gathered on all ranks)."""
    own = slice(0, body.n_owned_nodes)
    gid = np.concatenate(comm.allgather(body.node_gid[own]))
    x = np.concatenate(comm.allgather(body.positions(own)))
    out = np.empty((len(gid), 3))
    out[gid] = x
    return out


def _search_stats(contact, solver) -> dict:
    """How often the candidates were rebuilt and the matrix pattern grew, against the evaluations."""
    st = contact.stats
    return {"candidate_rebuilds": st["rebuilds"], "pattern_growths": st["pattern_growths"],
            "matrix_pattern_updates": solver.pattern_updates, "evaluations": st["evaluations"]}


def _require(cond: bool, msg: str) -> None:
    if not cond:
        raise InputError(msg)


# ---------------------------------------------------------------------------
# capstan
# ---------------------------------------------------------------------------
def capstan_geometry(*, cyl_radius_mm: float, wire_radius_mm: float, wrap_angle_rad: float,
                     elements_per_radian: int, tail_mm: float, tail_elements: int,
                     gauss_offset: float = 0.5 / math.sqrt(3.0), penetration_mm: float = 0.0) -> np.ndarray:
    """Points of a cable lying on a cylinder (axis z) over the wrap angle, with straight tails.

    The arc runs clockwise from end A to end B, symmetric about the +y axis;
    its nodes are placed so that the Gauss points (at ``0.5 +- gauss_offset``
    of each chord) are ``penetration_mm`` inside the wrap circle of radius
    R + r, i.e. the polygon starts near its equilibrium penetration instead of
    cutting into the circle by the chord sagitta or floating above it. The
    tails are tangent to the arc.
    """
    pa = 0.5 * math.pi + 0.5 * wrap_angle_rad
    n_arc = max(4, int(math.ceil(elements_per_radian * wrap_angle_rad)))
    dphi = wrap_angle_rad / n_arc
    rho = cyl_radius_mm + wire_radius_mm
    # chord of half-angle dphi/2 at node radius rn: midpoint radius rn cos, half-length rn sin
    target = rho - penetration_mm
    a = math.cos(0.5 * dphi) ** 2 + (2 * gauss_offset * math.sin(0.5 * dphi)) ** 2
    rn = target / math.sqrt(a)
    phi = np.linspace(pa, pa - wrap_angle_rad, n_arc + 1)
    arc = np.column_stack([rn * np.cos(phi), rn * np.sin(phi), np.zeros_like(phi)])
    t_a = np.array([math.sin(phi[0]), -math.cos(phi[0]), 0.0])
    t_b = np.array([math.sin(phi[-1]), -math.cos(phi[-1]), 0.0])
    s = np.linspace(0.0, tail_mm, tail_elements + 1)[1:]
    tail_a = arc[0] - s[::-1, None] * t_a
    tail_b = arc[-1] + s[:, None] * t_b
    return np.vstack([tail_a, arc, tail_b])


@register(
    "capstan",
    summary="cable over a fixed cylinder, pulled until it slides: T_out / T_in vs exp(mu theta)",
    options=[
        Option("mu", float, 0.3, "friction coefficient"),
        Option("wrap_angle", float, 180.0, "wrap angle (degrees, at most 270)"),
        Option("tension", float, 0.1, "tension T_in held at the free end (N)"),
        Option("cyl_radius", float, 1.0, "cylinder radius R (mm)"),
        Option("wire_radius", float, 0.015, "wire radius r (mm); wrap radius R + r"),
        Option("elements_per_radian", int, 30, "cable elements per radian of wrap"),
        Option("steps", int, 8, "pull steps after the frictionless settle"),
    ],
)
def run_capstan(*, comm, mu: float = 0.3, wrap_angle: float = 180.0, tension: float = 0.1,
                cyl_radius: float = 1.0, wire_radius: float = 0.015, elements_per_radian: int = 30,
                steps: int = 8) -> dict:
    """Capstan (Euler-Eytelwein) with the cable reference model.

    A cable (no bending stiffness: the capstan law's limit EI / (T R^2) -> 0)
    wraps the cylinder; end A carries the dead load T_in (along its tail),
    end B is pulled in steps along its tail. After a frictionless settle the
    friction is switched on; once the whole wrap slides, T_B / T_A =
    exp(mu theta) with theta the wrap angle (the wrap radius R + r only
    sets the contact geometry). T_B is the axial force of the element at B.
    """
    _require(mu >= 0 and math.isfinite(mu), "capstan: --mu must be a finite number >= 0")
    _require(0 < wrap_angle <= 270, "capstan: --wrap-angle must lie in (0, 270] degrees")
    _require(tension > 0, "capstan: --tension must be positive (N)")
    _require(cyl_radius > 0 and wire_radius > 0, "capstan: radii must be positive (mm)")
    _require(elements_per_radian >= 4 and steps >= 2, "capstan: need elements_per_radian >= 4 and steps >= 2")
    theta = math.radians(wrap_angle)
    E = NitinolParameters().E_A_MPa
    EA = E * math.pi * wire_radius**2
    tail = 0.5 * cyl_radius
    laws = default_laws(wire_radius_mm=wire_radius, mu=0.0)
    # start the arc at its equilibrium penetration T / ((R + r) eps)
    delta = tension / ((cyl_radius + wire_radius) * laws[WIRE_RIGID].penalty_line_N_per_mm2)
    pts = capstan_geometry(cyl_radius_mm=cyl_radius, wire_radius_mm=wire_radius, wrap_angle_rad=theta,
                           elements_per_radian=elements_per_radian, tail_mm=tail, tail_elements=8,
                           penetration_mm=delta)
    mesh, tags = polyline_mesh(comm, [pts])
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    v = ufl.TestFunction(V)
    e0 = -tension / EA
    F = cable_residual(u, v, EA_N=EA, prestrain=e0)
    pa, pb = pts[0], pts[-1]
    t_b = (pts[-1] - pts[-2]) / np.linalg.norm(pts[-1] - pts[-2])
    t_a = (pts[0] - pts[1]) / np.linalg.norm(pts[0] - pts[1])  # outward along tail A
    dofs_b = dolfinx.fem.locate_dofs_geometrical(V, lambda x: np.linalg.norm(x.T - pb, axis=1) < 1e-9)
    g_b = dolfinx.fem.Function(V)
    bc = dolfinx.fem.dirichletbc(g_b, dofs_b)
    # z is free everywhere; hold the cable in its plane at end A's tail (z only) -- the
    # tension gives transverse stiffness, but a rigid z-translation of the whole cable
    # along the cylinder axis would be unconstrained without friction.
    Vz, _ = V.sub(2).collapse()
    dofs_az = dolfinx.fem.locate_dofs_geometrical((V.sub(2), Vz), lambda x: np.linalg.norm(x.T - pa, axis=1) < 1e-9)
    bc_z = dolfinx.fem.dirichletbc(dolfinx.fem.Function(Vz), dofs_az, V.sub(2))
    cyl = Cylinder([0, 0, 0], [0, 0, 1], cyl_radius)
    body = WireBody(u, radius_mm=wire_radius, wire_ids=tags)
    contact = ContactContribution(wires=[body], obstacles=[cyl], laws=laws,
                                  options=ContactOptions(wire_wire=False))
    load = NodalLoad(u, pa, tension * t_a)
    solver = NonlinearSolver(F, u, bcs=[bc, bc_z], contributions=[contact, load],
                             options=SolverOptions(atol=1e-11 * max(1.0, tension), rtol=1e-10, max_iterations=40),
                             prefix="verify_capstan_")
    rep = solver.solve()
    converged = rep.converged
    contact.commit()
    laws.set_friction(mu, pair_types=[WIRE_RIGID])
    # pull: enough for full sliding (stretch of the wrap + elastic slip)
    stretch = tension * (math.exp(mu * theta) - 1.0) / EA * (cyl_radius * theta + tail)
    pull_total = 2.0 * stretch + 20.0 * cyl_radius * 1e-4
    h0 = np.linalg.norm(pts[1] - pts[0])
    ratios: list[tuple[float, float]] = []
    states = []

    def apply(t: float) -> None:
        g_b.x.array.reshape(-1, 3)[:] = t * pull_total * t_b

    def on_commit(t: float, st) -> None:
        X = _node_positions(body, comm)
        ratios.append((_cable_force(X[-2], X[-1], h0, EA, e0) / tension, _cable_force(X[0], X[1], h0, EA, e0) / tension))
        states.append(st)

    model = QuasiStatic(solver, contact, [u], apply, on_commit)
    stepper = AdaptiveStepper(model, StepperOptions(dt_initial=1.0 / steps, dt_min=1.0 / (64 * steps),
                                                    dt_max=1.0 / steps, easy_iterations=8), label="capstan")
    try:
        recs = stepper.run(0.0, 1.0)
        iters = [rep.iterations] + [r.iterations for r in recs]
    except ConvergenceError:
        converged = False
        iters = [rep.iterations] + [r.iterations for r in stepper.records]
    st = states[-1] if states else None
    pairs = st.summary["pairs"].get(WIRE_RIGID, {}) if st is not None else {}
    ref = math.exp(mu * theta)
    ratio = ratios[-1][0] if ratios else float("nan")
    computed = {
        "tension_ratio": ratio,
        "tension_ratio_history": [r[0] for r in ratios],
        "free_end_tension_ratio": ratios[-1][1] if ratios else float("nan"),
        "slipping_points": pairs.get("slipping_points", 0),
        "sticking_points": pairs.get("sticking_points", 0),
        "max_penetration_mm": st.summary["max_penetration_mm"] if st is not None else float("nan"),
        "newton_iterations": iters,
        "search": _search_stats(contact, solver),
    }
    return make_result(
        case="capstan",
        parameters={"mu": mu, "wrap_angle_deg": wrap_angle, "tension_N": tension, "cyl_radius_mm": cyl_radius,
                    "wire_radius_mm": wire_radius, "elements_per_radian": elements_per_radian, "steps": steps,
                    "model": "cable (Green strain, EA of a Nitinol wire, no bending)",
                    "wrap_radius_mm": cyl_radius + wire_radius},
        computed=computed,
        reference={"tension_ratio": ref},
        rel_error={"tension_ratio": abs(ratio - ref) / ref},
        tolerance=0.02,
        converged=converged,
        notes="T_out/T_in of the element at the pulled end once the whole wrap slides; the cable has no "
              "bending stiffness (the capstan law's limit EI/(T R^2) -> 0).",
    )


# ---------------------------------------------------------------------------
# press and pull
# ---------------------------------------------------------------------------
PRESS_PULL_PARTNERS = ("plane", "catheter", "wire", "crossing", "wall")


def _line_load(v, q: float):
    """Distributed load q (N/mm) in -z on a wire."""
    return q * v[2] * ufl.dx(metadata={"quadrature_degree": 1})


@register(
    "press-pull",
    summary="wire pressed on a partner and pulled: friction = eps_t slip below mu N (stick), mu N when sliding",
    options=[
        Option("partner", str, "plane", "contact partner", choices=PRESS_PULL_PARTNERS),
        Option("mu", float, 0.3, "friction coefficient"),
        Option("load", float, 0.01, "line load (N/mm) or, for 'crossing', point load (N)"),
    ],
)
def run_press_pull(*, comm, partner: str = "plane", mu: float = 0.3, load: float = 0.01) -> dict:
    """A straight wire (L = 1 mm, r = 0.015 mm) pressed onto ``partner`` and pulled along its axis.

    Partners: ``plane`` (rigid), ``catheter`` (lumen wall; the catheter is
    moved instead of the wire, which exercises obstacle motion in the slip),
    ``wire`` (a parallel clamped wire: line contact), ``crossing`` (a clamped
    wire at 90 degrees: point contact, point load at the crossing), ``wall``
    (a clamped membrane on an elastic foundation). The wire's axial and
    lateral dofs are prescribed (a rigid axial translation by Delta), its
    vertical dofs are free: the vertical load sets the normal force N. For the
    rigid partners the friction force is exactly F = k_t Delta (k_t = eps_t L,
    or eps_t for point contact) while F < mu N, and mu N once it slides; for
    the wall only the sliding value mu N is exact (the wall deforms).
    """
    _require(partner in PRESS_PULL_PARTNERS, f"press-pull: --partner must be one of {', '.join(PRESS_PULL_PARTNERS)}")
    _require(math.isfinite(mu) and mu > 0, "press-pull: --mu must be a positive finite number")
    _require(load > 0, "press-pull: --load must be positive")
    r, L, n = 0.015, 1.0, 20
    E = NitinolParameters().E_A_MPa
    EA = E * math.pi * r**2
    laws = default_laws(wire_radius_mm=r)
    ww = laws[WIRE_WIRE]
    thick = 0.5
    if partner == "crossing":
        eps = ww.penalty_point_N_per_mm
        delta = load / eps
    elif partner == "wire":
        eps = ww.penalty_line_N_per_mm2
        delta = load / eps
    elif partner == "wall":
        eps = laws[WIRE_WALL].penalty_line_N_per_mm2
        delta = load / eps
    else:
        eps = laws[WIRE_RIGID].penalty_line_N_per_mm2
        delta = load / eps
    xs = np.linspace(0.0, L, n + 1)
    if partner in ("plane", "catheter"):
        z0 = r - delta
    elif partner == "wall":
        z0 = r + 0.5 * thick - delta
    else:
        z0 = 2 * r - delta
    top = np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, z0)])
    wires = [top]
    if partner == "wire":
        wires.append(np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]))
    elif partner == "crossing":
        wires.append(np.column_stack([np.full_like(xs, 0.5 * L), xs - 0.5 * L, np.zeros_like(xs)]))
    mesh, tags = polyline_mesh(comm, wires)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    v = ufl.TestFunction(V)
    # a small pretension gives the free vertical dofs stiffness; at a point load the
    # wire must stay straight over the slide, so it is tensioned more there
    T0 = 0.5 if partner == "crossing" else 1e-3
    F = cable_residual(u, v, EA_N=EA, prestrain=-T0 / EA)
    if partner != "crossing":
        # the load acts on the pressed wire (wire 0) only
        dxw = ufl.Measure("dx", domain=mesh, subdomain_data=tags, metadata={"quadrature_degree": 1})
        F = F + load * v[2] * dxw(0)
    is_top = lambda x: np.isclose(x[2], z0)  # noqa: E731
    Vx, _ = V.sub(0).collapse()
    Vy, _ = V.sub(1).collapse()
    gx_top = dolfinx.fem.Function(Vx)
    top_x = dolfinx.fem.locate_dofs_geometrical((V.sub(0), Vx), is_top)
    top_y = dolfinx.fem.locate_dofs_geometrical((V.sub(1), Vy), is_top)
    bcs = [dolfinx.fem.dirichletbc(gx_top, top_x, V.sub(0)),
           dolfinx.fem.dirichletbc(dolfinx.fem.Function(Vy), top_y, V.sub(1))]
    if partner in ("wire", "crossing"):
        low = dolfinx.fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[2], 0.0))
        bcs.append(dolfinx.fem.dirichletbc(np.zeros(3), low, V))  # type: ignore[arg-type]  # stub: float32 arrays only
    contributions: list[Contribution] = []
    unknowns = [u]
    F_list, J = F, None
    walls: list[SurfaceBody] = []
    obstacles: list[Obstacle] = []
    if partner == "plane":
        obstacles.append(Plane([0, 0, 0], [0, 0, 1]))
    elif partner == "catheter":
        Rc = 0.3
        cath = CatheterLumen([0, 0, Rc], [1, 0, 0], Rc, tip_mm=10.0, pair_type=WIRE_RIGID)
        obstacles.append(cath)
    if partner == "crossing":
        contributions.append(NodalLoad(u, [0.5 * L, 0.0, z0], [0.0, 0.0, -load]))
    bodies_wall = None
    if partner == "wall":
        wmesh = rectangle_surface(comm, lx=1.6 * L, ly=0.6, nx=16, ny=6, origin=(-0.3 * L, -0.3))
        W = dolfinx.fem.functionspace(wmesh, ("Lagrange", 1, (3,)))
        w = dolfinx.fem.Function(W, name="wall")
        dw = ufl.TestFunction(W)
        Fw = membrane_foundation_residual(w, dw, E_MPa=1.0, nu=0.3, thickness_mm=thick, foundation_N_per_mm3=1.0)
        wmesh.topology.create_connectivity(1, 2)
        bfac = dolfinx.mesh.exterior_facet_indices(wmesh.topology)
        bcs.append(dolfinx.fem.dirichletbc(np.zeros(3), dolfinx.fem.locate_dofs_topological(W, 1, bfac),  # type: ignore[arg-type]  # stub: float32 arrays only
                                          W))
        F_list = [F, Fw]
        J = [[ufl.derivative(F, u), None], [None, ufl.derivative(Fw, w)]]
        unknowns = [u, w]
        bodies_wall = SurfaceBody(w, thickness_mm=thick)
        walls.append(bodies_wall)
    body = WireBody(u, radius_mm=r, wire_ids=tags)
    laws.set_friction(mu)
    contact = ContactContribution(wires=[body], walls=walls, obstacles=obstacles, laws=laws)
    solver = NonlinearSolver(F_list, unknowns, J=J, bcs=bcs, contributions=[contact, *contributions],
                             options=SolverOptions(atol=1e-13, rtol=1e-10, max_iterations=30),
                             prefix=f"verify_pp_{partner}_")
    rep = solver.solve()
    converged = rep.converged
    st = contact.commit()
    ptype = {"plane": WIRE_RIGID, "catheter": WIRE_RIGID, "wire": WIRE_WIRE, "crossing": WIRE_WIRE,
             "wall": WIRE_WALL}[partner]
    N = st.summary["pairs"][ptype]["normal_force_N"]
    kt = laws[ptype].tangential_ratio
    k_t = kt * eps * (1.0 if partner == "crossing" else L)
    d_slip = mu * N / k_t
    d_wall = 0.0 if partner != "wall" else mu * N / (1.0 * thick) * 3.0
    deltas = [0.25 * d_slip, 0.5 * d_slip, 2.0 * (d_slip + d_wall), 4.0 * (d_slip + d_wall)]
    forces, normals, sticks, slips = [], [], [], []
    last = {}

    def apply(d: float) -> None:
        if partner == "catheter":
            cath.set_state(tip_mm=10.0 - d)  # the catheter moves by -d, the wire stays
        else:
            gx_top.x.array[:] = d

    def on_commit(t: float, st) -> None:
        last["state"] = st

    model = QuasiStatic(solver, contact, unknowns, apply, on_commit)
    d_prev = 0.0
    for d in deltas:
        # the rigid partners take each pull in one step; the wall gets sub-steps
        n_sub = 1 if partner != "wall" else 8
        stepper = AdaptiveStepper(model, StepperOptions(dt_initial=(d - d_prev) / n_sub, dt_min=(d - d_prev) / 512,
                                                        dt_max=(d - d_prev) / n_sub, easy_iterations=8),
                                  label=f"press-pull {partner}")
        try:
            stepper.run(d_prev, d)
        except ConvergenceError:
            converged = False
            break
        d_prev = d
        st = last["state"]
        ft = st.tangential_force_N.sum(axis=0) if len(st.weight) else np.zeros(3)
        comm.Allreduce(MPI.IN_PLACE, ft, op=MPI.SUM)
        forces.append(float(np.linalg.norm(ft)))
        pr = st.summary["pairs"][ptype]
        normals.append(pr["normal_force_N"])
        sticks.append(pr["sticking_points"])
        slips.append(pr["slipping_points"])
    # sliding: mu times the normal force of that state (it shifts slightly as the wire moves)
    ref = [min(k_t * d, mu * (normals[i] if i < len(normals) else N)) for i, d in enumerate(deltas)]
    exact = partner != "wall"
    if exact:
        rel = {f"friction_force_{i}": abs(f - fr) / fr for i, (f, fr) in enumerate(zip(forces, ref))}
    else:
        rel = {f"friction_force_{i}": abs(forces[i] - ref[i]) / ref[i] for i in (2, 3) if i < len(forces)}
        ref = [None, None] + ref[2:]
    return make_result(
        case="press-pull",
        parameters={"partner": partner, "mu": mu, "load": load, "wire_radius_mm": r, "length_mm": L,
                    "penalty": eps, "tangential_ratio": kt},
        computed={"normal_force_N": N, "normal_force_history_N": normals, "pull_mm": deltas,
                  "friction_force_N": forces, "search": _search_stats(contact, solver),
                  "sticking_points": sticks, "slipping_points": slips},
        reference={"friction_force_N": ref, "mu_N": mu * N},
        rel_error=rel if len(forces) == len(deltas) else {"incomplete": float("inf")},
        tolerance=1e-6 if exact else 1e-4,
        converged=converged,
        notes="pulls 1/4 and 1/2 of the elastic slip limit mu N / k_t (stick) and 2x, 4x beyond it (slide)"
              + ("" if exact else "; the wall deforms, so only the sliding force mu N is exact"),
    )


# ---------------------------------------------------------------------------
# frictionless dynamic bounce
# ---------------------------------------------------------------------------
@register(
    "bounce",
    summary="frictionless wire dropped flat on a rigid plane (Newmark trapezoidal): energy kept through the bounce",
    options=[
        Option("velocity", float, 100.0, "impact velocity (mm/s)"),
        Option("steps_per_contact", int, 80, "time steps per contact duration pi sqrt(rho A / eps)"),
    ],
)
def run_bounce(*, comm, velocity: float = 100.0, steps_per_contact: int = 80) -> dict:
    """A straight Nitinol wire (cable model, r = 0.015 mm, L = 1 mm) falls flat onto a rigid plane.

    Frictionless penalty contact is a linear spring per unit length while
    active, so the trapezoidal rule keeps the energy up to the error of the
    steps where contact switches on and off (within a step), which shrinks
    with the time step. Reference: total energy (kinetic + strain + penalty)
    constant, rebound velocity equal to the impact velocity; the contact
    lasts pi sqrt(rho A / eps) and the penetration peaks at
    v sqrt(rho A / eps).
    """
    _require(velocity > 0 and math.isfinite(velocity), "bounce: --velocity must be positive (mm/s)")
    _require(steps_per_contact >= 10, "bounce: --steps-per-contact must be >= 10")
    r, L, n = 0.015, 1.0, 10
    mat = NitinolParameters()
    A = math.pi * r**2
    EA = mat.E_A_MPa * A
    rhoA = mat.density_tonne_mm3 * A
    laws = default_laws(wire_radius_mm=r)
    eps = laws[WIRE_RIGID].penalty_line_N_per_mm2
    t_contact = math.pi * math.sqrt(rhoA / eps)
    dt = t_contact / steps_per_contact
    gap0 = 0.25 * velocity * t_contact  # a quarter contact time of free flight before impact
    xs = np.linspace(0.0, L, n + 1)
    pts = np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, r + gap0)])
    mesh, tags = polyline_mesh(comm, [pts])
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    u_n, v_n, a_n = (dolfinx.fem.Function(V) for _ in range(3))
    v_n.x.array.reshape(-1, 3)[:, 2] = -velocity
    v = ufl.TestFunction(V)
    beta, gamma = 0.25, 0.5
    dtc = dolfinx.fem.Constant(mesh, dt)
    acc = newmark_acceleration(u - u_n, v_n, a_n, dtc, beta)
    dxm = ufl.dx(metadata={"quadrature_degree": 2})
    F = cable_residual(u, v, EA_N=EA) + rhoA * ufl.dot(acc, v) * dxm
    body = WireBody(u, radius_mm=r, wire_ids=tags)
    contact = ContactContribution(wires=[body], obstacles=[Plane([0, 0, 0], [0, 0, 1])], laws=laws)
    solver = NonlinearSolver(F, u, contributions=[contact],
                             options=SolverOptions(atol=1e-14, rtol=1e-11, max_iterations=25),
                             prefix="verify_bounce_")
    e_kin_form = dolfinx.fem.form(0.5 * rhoA * ufl.dot(v_n, v_n) * dxm, jit_options=JIT_WAIT)
    t_ = ufl.as_vector([1.0, 0.0, 0.0])  # reference tangent of the straight wire
    e_str_form = dolfinx.fem.form(
        0.5 * EA * (0.5 * (ufl.dot(t_ + ufl.grad(u_n) * t_, t_ + ufl.grad(u_n) * t_) - 1.0)) ** 2 * dxm,
        jit_options=JIT_WAIT)

    def energy(st) -> tuple[float, float, float]:
        ek = comm.allreduce(dolfinx.fem.assemble_scalar(e_kin_form), op=MPI.SUM)
        es = comm.allreduce(dolfinx.fem.assemble_scalar(e_str_form), op=MPI.SUM)
        return ek, es, st.summary["penalty_energy_mJ"] if st is not None else 0.0

    ek0, es0, _ = energy(None)
    E0 = ek0 + es0
    n_steps = int(math.ceil((gap0 / velocity + 1.6 * t_contact) / dt))
    hist = []
    max_pen = 0.0
    converged = True
    for k in range(n_steps):
        rep = solver.solve()
        if not rep.converged:
            converged = False
            break
        st = contact.commit()
        vn, an = newmark_update(u.x.array - u_n.x.array, v_n.x.array, a_n.x.array, dt, beta, gamma)
        v_n.x.array[:] = vn
        a_n.x.array[:] = an
        u_n.x.array[:] = u.x.array
        ek, es, ep = energy(st)
        hist.append(ek + es + ep)
        max_pen = max(max_pen, st.summary["max_penetration_mm"])
    ekf, esf, epf = energy(st) if converged else (float("nan"),) * 3
    vz = v_n.x.array.reshape(-1, 3)[:, 2]
    vz_mean = comm.allreduce(float(vz.sum()), op=MPI.SUM) / comm.allreduce(len(vz), op=MPI.SUM)
    drift = max(abs(e - E0) for e in hist) / E0 if hist else float("nan")
    ref_pen = velocity * math.sqrt(rhoA / eps)
    return make_result(
        case="bounce",
        parameters={"velocity_mm_s": velocity, "steps_per_contact": steps_per_contact, "dt_s": dt,
                    "contact_time_s": t_contact, "penalty_N_per_mm2": eps, "newmark": "trapezoidal"},
        computed={"energy_final_over_initial": (ekf + esf + epf) / E0, "max_energy_drift": drift,
                  "rebound_velocity_mm_s": vz_mean, "max_penetration_mm": max_pen,
                  "contact_active_at_end": bool(epf > 0)},
        reference={"energy_final_over_initial": 1.0, "rebound_velocity_mm_s": velocity,
                   "max_penetration_mm": ref_pen},
        rel_error={"energy": abs((ekf + esf + epf) / E0 - 1.0), "rebound_velocity": abs(vz_mean - velocity) / velocity,
                   "max_penetration": abs(max_pen - ref_pen) / ref_pen},
        tolerance=0.03,
        converged=converged and not (epf > 0),
        notes="energy = kinetic + strain + penalty potential; the error comes from the steps in which the "
              "contact switches on or off and falls with the time step",
    )


# ---------------------------------------------------------------------------
# crossed beams
# ---------------------------------------------------------------------------
@register(
    "crossed-beams",
    summary="two beams crossed at midspan, P through the contact: contact force P, deflections P L^3/(48 EI)",
    options=[
        Option("load", float, 2.0e-5, "load P (N), P/2 at each end of the top beam"),
        Option("length", float, 2.0, "span L of both beams (mm)"),
        Option("elements", int, 20, "elements per beam (even: a node at midspan)"),
        Option("diameter", float, 0.03, "wire diameter d (mm)"),
    ],
)
def run_crossed_beams(*, comm, load: float = 2.0e-5, length: float = 2.0, elements: int = 20,
                      diameter: float = 0.03) -> dict:
    """Two crossed Simo-Reissner beams (the production beam model) in point contact at midspan.

    The bottom beam (along x) is simply supported: one end pinned, the other
    on a roller (free to slide along the beam), twist held at one end. The top beam (along y) rests on it at the crossing (its
    centreline starts d - P / eps above, at the expected penetration, so
    that the contact carries it from the first iterate) and is pushed down by P/2 at each of its two ends;
    its midspan node keeps only its vertical motion (the symmetry conditions
    u_x = u_y = 0 and zero rotation, which carry no vertical load). All of P
    then goes through the contact, and the top beam is a simply supported
    beam upside down (central reaction P, end loads P/2). Reference:
    contact force P; the bottom beam's midspan deflection and the top
    beam's end deflection relative to its midspan are each
    P L^3 / (48 EI) + P L / (4 k G A) (Timoshenko; the shear part is
    O((d/L)^2) of the bending part); penetration P / eps_point. The load is
    small (w/L ~ 1e-3), so the linear reference applies.
    """
    _require(load > 0 and length > 0 and diameter > 0, "crossed-beams: load, length and diameter must be positive")
    _require(elements >= 4 and elements % 2 == 0, "crossed-beams: --elements must be even and >= 4")
    r = 0.5 * diameter
    L = length
    s = np.linspace(-0.5 * L, 0.5 * L, elements + 1)
    zeros = np.zeros_like(s)
    bottom = np.column_stack([s, zeros, zeros])
    laws = default_laws(wire_radius_mm=r)
    eps = laws[WIRE_WIRE].penalty_point_N_per_mm
    z0 = diameter - load / eps  # start at the expected penetration: the top beam hangs on the contact
    top = np.column_stack([zeros, s, np.full_like(s, z0)])
    mesh, tags = polyline_mesh(comm, [bottom, top])
    section = BeamSection.circular(diameter)
    model = BeamModel(mesh, section)
    tol = 1e-9 * L

    def at(points):
        pts = np.asarray(points, dtype=float)
        return lambda X: np.any(np.linalg.norm(X.T[:, None, :] - pts[None, :, :], axis=2) < tol, axis=1)

    mid_top = top[elements // 2]
    # pin one end, roller at the other (a second pin would stretch the beam: membrane stiffening)
    model.prescribe(at([bottom[0]]), displacement=np.zeros(3))
    model.prescribe(at([bottom[-1]]), displacement=np.zeros(3), components=(1, 2))
    model.prescribe(at([bottom[0]]), rotation=np.zeros(3), components=(3,))  # twist of the bottom beam
    model.prescribe(at([mid_top]), displacement=np.zeros(3), rotation=np.zeros(3), components=(0, 1, 3, 4, 5))
    model.add_point_force(at([top[0], top[-1]]), [0.0, 0.0, -0.5 * load])
    body = WireBody(model.w, radius_mm=r, wire_ids=tags)
    contact = ContactContribution(wires=[body], laws=laws)
    model.prepare(1.0, 1.0)
    F, J = model.forms()
    # contact needs the AIJ matrix; a point-wise LU without pivoting meets zero pivots on the
    # beam's AIJ Jacobian (the blocked one factors 6x6 blocks), MUMPS pivots
    opts = dataclasses.replace(model.default_solver_options(), linear_solver="mumps")
    if "matrix_type" in {f.name for f in dataclasses.fields(opts)}:
        opts = dataclasses.replace(opts, matrix_type="aij")
    solver = NonlinearSolver(F, model.w, J=[[J]], bcs=model.bcs, contributions=[contact], options=opts,
                             prefix="verify_crossed_")
    rep = solver.solve()
    st = contact.commit()
    X = _node_positions(body, comm)
    mid_b = elements // 2
    n1 = elements + 1
    w_bottom = -X[mid_b, 2]
    z_mid = X[n1 + elements // 2, 2]
    w_top = z_mid - 0.5 * (X[n1, 2] + X[n1 + elements, 2])  # ends below the midspan
    pr = st.summary["pairs"].get(WIRE_WIRE, {})
    force = pr.get("normal_force_N", 0.0)
    pen = pr.get("max_penetration_mm", 0.0)
    EI = section.EI2_Nmm2
    w_ref = load * L**3 / (48 * EI) + load * L / (4 * section.GA2_N)
    return make_result(
        case="crossed-beams",
        parameters={"load_N": load, "length_mm": L, "elements": elements, "diameter_mm": diameter,
                    "penalty_point_N_per_mm": eps, "model": "BeamModel (Simo-Reissner, P1)"},
        computed={"contact_force_N": force, "deflection_bottom_mm": w_bottom, "deflection_top_mm": w_top,
                  "penetration_mm": pen, "newton_iterations": rep.iterations,
                  "active_points": pr.get("active_points", 0)},
        reference={"contact_force_N": load, "deflection_bottom_mm": w_ref, "deflection_top_mm": w_ref,
                   "penetration_mm": load / eps},
        rel_error={"contact_force": abs(force - load) / load, "deflection_bottom": abs(w_bottom - w_ref) / w_ref,
                   "deflection_top": abs(w_top - w_ref) / w_ref, "penetration": abs(pen - load / eps) / (load / eps)},
        tolerance=0.01,
        converged=rep.converged,
        notes="P1 beams with one-point integration converge as O(h^2) to the Timoshenko deflection",
    )
