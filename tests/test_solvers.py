"""The generic Newton solver, its extended sparsity and the adaptive stepper."""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import pytest
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.solvers import (
    AdaptiveStepper,
    BlockLayout,
    NonlinearSolver,
    SolveReport,
    SolverOptions,
    StepperOptions,
)
from contour_fenicsx.solvers.sparsity import ExtendedPattern, NonzeroCopy


def _nonlinear_poisson(comm, n=8):
    """-div((1+u^2) grad u) = f with u_exact = 1 + x + 2y (P1 reproduces it)."""
    mesh = dolfinx.mesh.create_unit_square(comm, n, n)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    u = dolfinx.fem.Function(V)
    v = ufl.TestFunction(V)
    x = ufl.SpatialCoordinate(mesh)
    ue = 1 + x[0] + 2 * x[1]
    f = -ufl.div((1 + ue**2) * ufl.grad(ue))
    F = ufl.inner((1 + u**2) * ufl.grad(u), ufl.grad(v)) * ufl.dx - f * v * ufl.dx
    mesh.topology.create_connectivity(1, 2)
    facets = dolfinx.mesh.exterior_facet_indices(mesh.topology)
    dofs = dolfinx.fem.locate_dofs_topological(V, 1, facets)
    g = dolfinx.fem.Function(V)
    g.interpolate(lambda X: 1 + X[0] + 2 * X[1])
    bc = dolfinx.fem.dirichletbc(g, dofs)
    return mesh, V, u, F, bc, g


@pytest.mark.mpi
@pytest.mark.parametrize("linear_solver", ["lu", "mumps", "gmres"])
def test_newton_reproduces_exact_solution(comm, linear_solver):
    mesh, V, u, F, bc, g = _nonlinear_poisson(comm)
    solver = NonlinearSolver(F, u, bcs=[bc], options=SolverOptions(linear_solver=linear_solver, atol=1e-12),
                             prefix=f"t_np_{linear_solver}_")
    rep = solver.solve()
    assert rep.converged, rep.summary()
    assert rep.iterations >= 2
    err = np.max(np.abs(u.x.array - g.x.array))
    assert comm.allreduce(err, op=MPI.MAX) < 1e-9
    # quadratic convergence: each residual far below the previous one at the end
    r = rep.residual_norms
    assert r[-1] < 1e-6 * r[0]


def test_unconverged_solve_is_reported(comm):
    mesh, V, u, F, bc, g = _nonlinear_poisson(comm)
    solver = NonlinearSolver(F, u, bcs=[bc], options=SolverOptions(max_iterations=1, atol=1e-14, rtol=1e-14),
                             prefix="t_unconv_")
    rep = solver.solve()
    assert not rep.converged
    assert rep.reason < 0
    assert "DIVERGED" in rep.reason_name


class _Spring:
    """A linear spring k (u_a - u_b) between dof a of block 0 and dof b of block 1,
    added by hand (a coupling no form has), as a contact contribution would."""

    pattern_version = 0

    def __init__(self, k, a_local, b_local):
        self.k, self.a_local, self.b_local = k, a_local, b_local

    def setup(self, solver):
        self.solver = solver
        lay = solver.layout
        comm = solver.comm
        # global indices: known on the owning rank; share them
        ga = lay.global_index[0][self.a_local] if self.a_local is not None else -1
        gb = lay.global_index[1][self.b_local] if self.b_local is not None else -1
        self.ga = comm.allreduce(ga, op=MPI.MAX)
        self.gb = comm.allreduce(gb, op=MPI.MAX)

    def prepare(self):
        comm = self.solver.comm
        ua = self.solver.u[0].x.array[self.a_local] if self.a_local is not None else -np.inf
        ub = self.solver.u[1].x.array[self.b_local] if self.b_local is not None else -np.inf
        self.ua = comm.allreduce(ua, op=MPI.MAX)
        self.ub = comm.allreduce(ub, op=MPI.MAX)

    def sparsity(self):
        if self.solver.comm.rank != 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        idx = np.array([self.ga, self.gb], dtype=np.int64)
        return np.repeat(idx, 2), np.tile(idx, 2)

    def add_residual(self, b):
        if self.solver.comm.rank == 0:
            f = self.k * (self.ua - self.ub)
            b.setValues([self.ga, self.gb], [f, -f], addv=PETSc.InsertMode.ADD)
        b.assemble()

    def add_jacobian(self, A):
        if self.solver.comm.rank == 0:
            k = self.k
            A.setValues([self.ga, self.gb], [self.ga, self.gb], [[k, -k], [-k, k]], addv=PETSc.InsertMode.ADD)


def _owned_dof_near(V, point):
    """Local index of the owned dof closest to ``point`` on the rank owning the closest one."""
    comm = V.mesh.comm
    X = V.tabulate_dof_coordinates()[: V.dofmap.index_map.size_local]
    d = np.linalg.norm(X - point, axis=1) if len(X) else np.array([np.inf])
    i = int(np.argmin(d))
    best = comm.allreduce((float(d[i]), comm.rank), op=MPI.MIN)
    return i if best[1] == comm.rank else None


def _bar_pair(comm, n0, n1):
    """P1 spaces on two meshes, [0, 1] and [2, 3], clamped at x = 0 and x = 3."""
    m0 = dolfinx.mesh.create_interval(comm, n0, [0.0, 1.0])
    m1 = dolfinx.mesh.create_interval(comm, n1, [2.0, 3.0])
    V = [dolfinx.fem.functionspace(m, ("Lagrange", 1)) for m in (m0, m1)]
    u = [dolfinx.fem.Function(Vi) for Vi in V]
    v = [ufl.TestFunction(Vi) for Vi in V]
    d0 = dolfinx.fem.locate_dofs_geometrical(V[0], lambda x: np.isclose(x[0], 0.0))
    d1 = dolfinx.fem.locate_dofs_geometrical(V[1], lambda x: np.isclose(x[0], 3.0))
    bcs = [dolfinx.fem.dirichletbc(0.0, d0, V[0]), dolfinx.fem.dirichletbc(0.0, d1, V[1])]
    return V, u, v, bcs


@pytest.mark.mpi
def test_two_meshes_coupled_by_a_hand_assembled_spring(comm):
    """Two 1D bars on two meshes, tied by a spring added outside UFL.

    Bar 0 on [0,1]: u(0)=0, bar 1 on [2,3]: u(3)=0, EA = 1, spring k between
    u0(1) and u1(2) and a point force P at u0(1) (added by the same spring
    object through the residual). Exact: with bars of stiffness 1 in series
    with the spring, u0(1) = P (1 + 1/k... ) -- computed below by hand.
    """
    (V0, V1), (u0, u1), (v0, v1), bcs = _bar_pair(comm, 4, 5)
    # bar 0 also carries a uniform body force q so that the solution is not trivial
    q = 1.0
    F0 = ufl.inner(ufl.grad(u0), ufl.grad(v0)) * ufl.dx - q * v0 * ufl.dx
    F1 = ufl.inner(ufl.grad(u1), ufl.grad(v1)) * ufl.dx
    J = [[ufl.derivative(F0, u0), None], [None, ufl.derivative(F1, u1)]]
    k = 2.0
    spring = _Spring(k, _owned_dof_near(V0, [1.0, 0, 0]), _owned_dof_near(V1, [2.0, 0, 0]))
    solver = NonlinearSolver([F0, F1], [u0, u1], J=J, bcs=bcs, contributions=[spring],
                             options=SolverOptions(atol=1e-12), prefix="t_two_")
    rep = solver.solve()
    assert rep.converged, rep.summary()
    # exact: bar0 u'' = -q, u(0)=0, u'(1) = -s ; bar1 linear from a at x=2 to 0 at x=3: force = a
    # spring force s = k (u0(1) - a), and s = a (bar 1 stiffness 1)  -> a = k/(1+k) u0(1)
    # bar0: u = q x - q x^2/2 - s x  => u0(1) = q/2 - s
    # s = a = k/(1+k) (q/2 - s) => s = (k/(1+k)) q/2 / (1 + k/(1+k))
    kk = k / (1 + k)
    s = kk * q / 2 / (1 + kk)
    u0_tip = q / 2 - s
    spring.prepare()
    assert abs(spring.ua - u0_tip) < 1e-10
    assert abs(spring.ub - s) < 1e-10
    # the layout maps every dof to a unique global index
    lay = BlockLayout([V0, V1])
    g = np.concatenate([gi[: V.dofmap.index_map.size_local] for gi, V in zip(lay.global_index, [V0, V1])])
    allg = np.concatenate(comm.allgather(g))
    assert len(np.unique(allg)) == lay.n_global == len(allg)


class _ToyModel:
    """Scalar equation x^3 = t solved by 'Newton' that fails for large steps."""

    def __init__(self):
        self.x = 0.0
        self.committed = []

    def snapshot(self):
        return self.x

    def restore(self, s):
        self.x = s

    def step(self, t, dt):
        ok = dt <= 0.3
        if ok:
            self.x = t ** (1 / 3)
        else:
            self.x = float("nan")  # a failed solve leaves garbage
        return SolveReport(converged=ok, reason=2 if ok else -3, reason_name="X", iterations=3,
                           residual_norms=[1.0, 0.0])

    def check(self, report):
        return None

    def commit(self, t, dt):
        self.committed.append((t, self.x))


def test_stepper_cuts_restores_and_grows():
    m = _ToyModel()
    st = AdaptiveStepper(m, StepperOptions(dt_initial=1.0, dt_min=1e-3, dt_max=1.0))
    recs = st.run(0.0, 1.0)
    assert abs(recs[-1].t - 1.0) < 1e-12
    assert all(np.isfinite(x) for _, x in m.committed)
    assert recs[0].cuts >= 1 and recs[0].dt <= 0.3
    assert abs(m.x - 1.0) < 1e-12


def test_stepper_on_step_sees_the_next_step_size_and_a_restart_with_it_takes_the_same_steps():
    """A checkpoint written in on_step saves ``stepper.dt``; a stepper started from that state and step size
    goes on exactly as the uninterrupted one (what the deployment's partial checkpoints rely on)."""
    m = _ToyModel()
    st = AdaptiveStepper(m, StepperOptions(dt_initial=0.01, dt_min=1e-3, dt_max=0.5))  # steps > 0.3 are cut
    seen = []
    st.on_step = lambda rec: seen.append((rec.t, rec.dt, rec.cuts, st.dt))
    full = st.run(0.0, 2.0)
    # st.dt is the next step tried (taken unless it is cut, or shortened by the end of the interval)
    assert all(d == prev[3] * 0.5 ** c for prev, (_, d, c, _) in zip(seen[:-2], seen[1:-1]))
    assert any(c for _, _, c, _ in seen)
    assert seen[0][3] == pytest.approx(0.015)  # already grown after the easy first step
    t_k, _, _, dt_k = seen[2]
    m2 = _ToyModel()
    m2.x = t_k ** (1 / 3)
    rest = AdaptiveStepper(m2, StepperOptions(dt_initial=dt_k, dt_min=1e-3, dt_max=0.5)).run(t_k, 2.0)
    assert [(r.t, r.dt) for r in rest] == [(r.t, r.dt) for r in full[3:]]


def test_stepper_gives_up_below_dt_min():
    m = _ToyModel()
    m.step = lambda t, dt: SolveReport(False, -3, "DIVERGED", 5, [1.0, 2.0])
    st = AdaptiveStepper(m, StepperOptions(dt_initial=0.1, dt_min=0.02, dt_max=1.0), label="toy")
    with pytest.raises(ConvergenceError, match="dt_min"):
        st.run(0.0, 1.0)
    assert m.x == 0.0  # the last committed state is kept


def test_stepper_forces_a_step_that_cycles_at_a_small_residual_only_when_allowed():
    m = _ToyModel()

    def cycling(t, dt):
        m.x = t  # the state moves on, but Newton never reports convergence (a contact cycle)
        return SolveReport(False, -5, "DIVERGED_MAX_IT", 12, [0.5, 0.02, 0.05, 0.02])

    m.step = cycling
    with pytest.raises(ConvergenceError):
        AdaptiveStepper(m, StepperOptions(dt_initial=0.1, dt_min=0.01, dt_max=0.1)).run(0.0, 0.2)
    m.x = 0.0
    m.committed.clear()
    recs = AdaptiveStepper(m, StepperOptions(dt_initial=0.1, dt_min=0.01, dt_max=0.1, accept_residual=0.03,
                                             accept_below_dt=0.05)).run(0.0, 0.2)
    assert recs and all(r.forced for r in recs) and abs(recs[-1].t - 0.2) < 1e-12
    assert all(r.dt <= 0.05 for r in recs)  # forced only once the step fell to accept_below_dt
    m.x = 0.0
    with pytest.raises(ConvergenceError):  # a larger residual is never forced
        AdaptiveStepper(m, StepperOptions(dt_initial=0.1, dt_min=0.01, dt_max=0.1, accept_residual=0.01)).run(0.0, 0.2)


def test_divergence_tolerance_stops_a_growing_residual_early(comm):
    """divergence_tolerance: iterating stops (DIVERGED_DTOL) once the residual grows past the factor."""
    R = PETSc.SNES.ConvergedReason
    probe = object.__new__(NonlinearSolver)  # only the convergence test is exercised
    probe.options = SolverOptions(divergence_tolerance=100.0, atol=1e-12)
    assert probe._convergence_test(None, 0, (1.0, 0.0, 1.0)) == R.CONVERGED_ITERATING
    assert probe._convergence_test(None, 1, (1.0, 1.0, 50.0)) == R.CONVERGED_ITERATING
    assert probe._convergence_test(None, 2, (1.0, 1.0, 101.0)) == R.DIVERGED_DTOL
    probe.options = SolverOptions(atol=1e-12)  # off by default
    probe._convergence_test(None, 0, (1.0, 0.0, 1.0))
    assert probe._convergence_test(None, 2, (1.0, 1.0, 1e6)) == R.CONVERGED_ITERATING
    with pytest.raises(Exception, match="divergence_tolerance"):
        SolverOptions(divergence_tolerance=0.5)


def _arctan_problem(comm, u0):
    """One unknown per cell of a DG0 space: F(u) = arctan(u) = 0. Newton from |u0| = 1.3917452 cycles
    between u0 and -u0 (the classic 2-cycle); from larger |u0| it diverges."""
    mesh = dolfinx.mesh.create_unit_interval(comm, 2)
    V = dolfinx.fem.functionspace(mesh, ("DG", 0))
    u = dolfinx.fem.Function(V)
    u.x.array[:] = u0
    F = ufl.atan(u) * ufl.TestFunction(V) * ufl.dx
    return u, F


U_CYCLE = 1.3917452002707350  # x with 2 x = (1 + x^2) arctan(x)


@pytest.mark.mpi
def test_newton_2_cycle_is_broken_by_halving_the_returning_update(comm):
    u, F = _arctan_problem(comm, U_CYCLE)
    plain = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=20), prefix="t_cyc0_")
    rep = plain.solve()
    assert not rep.converged and plain.cycle_breaks == 0
    r = rep.residual_norms
    assert abs(r[-1] - r[-3]) < 1e-6 * r[-1]  # it really alternates
    u.x.array[:] = U_CYCLE
    fixed = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=20, break_cycles=True),
                            prefix="t_cyc1_")
    rep = fixed.solve()
    assert rep.converged, rep.summary()
    assert fixed.cycle_breaks >= 1
    assert np.max(np.abs(u.x.array)) < 1e-10


@pytest.mark.mpi
def test_update_limiter_and_update_norm_cap_scale_every_update(comm):
    """From u0 = 3 Newton on arctan diverges; with every update capped at 0.5 it converges."""
    u, F = _arctan_problem(comm, 3.0)
    rep = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=30), prefix="t_lim0_").solve()
    assert not rep.converged
    seen = []

    def limiter(y):
        m = comm.allreduce(float(np.max(np.abs(y.getArray(readonly=True)), initial=0.0)), op=MPI.MAX)
        seen.append(m)
        return 1.0 if m <= 0.5 else 0.5 / m

    u.x.array[:] = 3.0
    s = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=30), prefix="t_lim1_",
                        update_limiter=limiter)
    rep = s.solve()
    assert rep.converged, rep.summary()
    assert s.limited_updates >= 1 and max(seen) > 0.5
    assert np.max(np.abs(u.x.array)) < 1e-10
    u.x.array[:] = 3.0  # the same with the 2-norm cap (2 cells: |y|_2 = sqrt(2) |y_i|)
    rep = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=30,
                                                      max_update_norm=0.5 * np.sqrt(2 * comm.size)),
                          prefix="t_lim2_").solve()
    assert rep.converged, rep.summary()
    u.x.array[:] = 3.0  # the limiter keeps the chosen line search (it used to switch it to basic silently)
    s = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=30, line_search="bt"),
                        prefix="t_lim3_", update_limiter=limiter)
    assert s.snes.getLineSearch().getType() == "bt"
    rep = s.solve()
    assert rep.converged, rep.summary()


@pytest.mark.mpi
def test_stagnation_below_its_tolerance_counts_as_converged(comm):
    """The 2-cycle's residual norm stays at 0.67 (arctan(1.39) = 0.948 per cell of size 0.5, two cells):
    accepted with stagnation_atol = 1, not with 0.5."""
    u, F = _arctan_problem(comm, U_CYCLE)
    rep = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=20, stagnation_atol=0.5),
                          prefix="t_stag0_").solve()
    assert not rep.converged
    u.x.array[:] = U_CYCLE
    rep = NonlinearSolver(F, u, options=SolverOptions(atol=1e-12, max_iterations=20, stagnation_atol=1.0),
                          prefix="t_stag1_").solve()
    assert rep.converged and rep.reason_name == "CONVERGED_ITS" and rep.iterations == 3


@pytest.mark.mpi
def test_extra_iterations_go_on_only_while_the_residual_keeps_falling(comm):
    """F(u) = u with every update scaled by a limiter: the residual falls by (1 - scale) per iteration.
    Halved updates need 20 iterations for rtol 1e-6: they fail at max_iterations 12, converge with extra
    iterations; updates scaled by 0.1 fall too slowly (0.9 per iteration) to be given extra ones."""
    mesh = dolfinx.mesh.create_unit_interval(comm, 2)
    V = dolfinx.fem.functionspace(mesh, ("DG", 0))
    u = dolfinx.fem.Function(V)
    F = u * ufl.TestFunction(V) * ufl.dx
    R = PETSc.SNES.ConvergedReason
    results = {}
    for name, scale, extra in (("plain", 0.5, 0), ("extra", 0.5, 12), ("slow", 0.1, 12)):
        u.x.array[:] = 5.0
        opts = SolverOptions(atol=1e-14, rtol=1e-6, max_iterations=12, extra_iterations=extra)
        rep = NonlinearSolver(F, u, options=opts, prefix=f"t_extra_{name}_",
                              update_limiter=lambda y, s=scale: s).solve()
        results[name] = rep
    assert not results["plain"].converged and results["plain"].reason == R.DIVERGED_MAX_IT
    assert results["plain"].iterations == 12
    assert results["extra"].converged and results["extra"].iterations == 20, results["extra"].summary()
    assert not results["slow"].converged and results["slow"].iterations == 12
    with pytest.raises(Exception, match="extra_iterations"):
        SolverOptions(extra_iterations=-1)


class _SwitchedSpring(_Spring):
    """The spring of :class:`_Spring` whose pattern is always there but which acts only when ``on``:
    off, its entries are explicit zeros, as a contact pair of the search skin out of contact."""

    def __init__(self, k, a_local, b_local):
        super().__init__(k, a_local, b_local)
        self.on = False

    def add_residual(self, b):
        if self.on:
            super().add_residual(b)
        else:
            b.assemble()

    def add_jacobian(self, A):
        k, self.k = self.k, (self.k if self.on else 0.0)
        super().add_jacobian(A)
        self.k = k


def _two_bars(comm, prefix, **options):
    (V0, V1), (u0, u1), (v0, v1), bcs = _bar_pair(comm, 6, 5)
    F0 = (1 + u0**2) * ufl.inner(ufl.grad(u0), ufl.grad(v0)) * ufl.dx - v0 * ufl.dx
    F1 = ufl.inner(ufl.grad(u1), ufl.grad(v1)) * ufl.dx
    J = [[ufl.derivative(F0, u0), None], [None, ufl.derivative(F1, u1)]]
    spring = _SwitchedSpring(2.0, _owned_dof_near(V0, [1.0, 0, 0]), _owned_dof_near(V1, [2.0, 0, 0]))
    solver = NonlinearSolver([F0, F1], [u0, u1], J=J, bcs=bcs, contributions=[spring],
                             options=SolverOptions(atol=1e-12, linear_solver="mumps", **options), prefix=prefix)
    return solver, spring, (u0, u1)


class _Springs:
    """Springs ``k (u_a - u_b)`` between pairs of global dofs, added one at a time: a pattern that grows
    (``sparsity_growth``; ``reset=True``: it says it cannot, as a contact pattern after a reset)."""

    def __init__(self, k, pairs, *, reset=False):
        self.k, self.all_pairs, self.n, self.reset = k, pairs, 1, reset
        self.pattern_version = 0

    def setup(self, solver):
        self.solver = solver

    def add_spring(self):
        self.n += 1
        self.pattern_version += 1

    def _entries(self, pairs):
        if self.solver.comm.rank != 0 or not pairs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        r = np.concatenate([[a, a, b, b] for a, b in pairs]).astype(np.int64)
        c = np.concatenate([[a, b, a, b] for a, b in pairs]).astype(np.int64)
        return r, c

    def sparsity(self):
        return self._entries(self.all_pairs[: self.n])

    def sparsity_growth(self, version):
        return None if self.reset else self._entries(self.all_pairs[version + 1: self.n])

    def prepare(self):
        s = self.solver
        v = np.zeros(s.layout.n_global)
        for k, ui in enumerate(s.u):
            n = ui.function_space.dofmap.index_map.size_local
            v[s.layout.global_index[k][:n]] = ui.x.array[:n]
        self.values = s.comm.allreduce(v)

    def add_residual(self, b):
        if self.solver.comm.rank == 0:
            for ga, gb in self.all_pairs[: self.n]:
                f = self.k * (self.values[ga] - self.values[gb])
                b.setValues([ga, gb], [f, -f], addv=PETSc.InsertMode.ADD)
        b.assemble()

    def add_jacobian(self, A):
        if self.solver.comm.rank == 0:
            k = self.k
            for ga, gb in self.all_pairs[: self.n]:
                A.setValues([ga, gb], [ga, gb], [[k, -k], [-k, k]], addv=PETSc.InsertMode.ADD)


def _two_bars_with_springs(comm, kind, prefix, *, lagged_blocks=(), **spring_options):
    """The two bars of :func:`_two_bars` joined by springs of ``kind`` (a :class:`_Springs`) at two dof pairs."""
    (V0, V1), (u0, u1), (v0, v1), bcs = _bar_pair(comm, 6, 5)
    F0 = (1 + u0**2) * ufl.inner(ufl.grad(u0), ufl.grad(v0)) * ufl.dx - v0 * ufl.dx
    F1 = ufl.inner(ufl.grad(u1), ufl.grad(v1)) * ufl.dx
    J = [[ufl.derivative(F0, u0), None], [None, ufl.derivative(F1, u1)]]
    lay = BlockLayout([V0, V1])
    g = [comm.allreduce(lay.global_index[k][i] if i is not None else -1, op=MPI.MAX)
         for k, i in ((0, _owned_dof_near(V0, [1.0, 0, 0])), (1, _owned_dof_near(V1, [2.0, 0, 0])),
                      (0, _owned_dof_near(V0, [0.5, 0, 0])), (1, _owned_dof_near(V1, [2.6, 0, 0])))]
    springs = kind(2.0, [(g[0], g[1]), (g[2], g[3])], **spring_options)
    solver = NonlinearSolver([F0, F1], [u0, u1], J=J, bcs=bcs, contributions=[springs],
                             options=SolverOptions(atol=1e-12, linear_solver="mumps", factor_nonzeros_only=True,
                                                   lagged_blocks=lagged_blocks), prefix=prefix)
    return solver, springs, (u0, u1)


@pytest.mark.mpi
def test_a_grown_contribution_pattern_is_merged_in_and_equals_the_rebuilt_one(comm):
    """A contribution's pattern that grows between solves (new springs, as new contact candidates) is merged
    into the matrix (``sparsity_growth``) or, when the contribution cannot say what it gained, rebuilt from
    the whole; both give the same pattern and the same Newton iterates."""
    runs = {}
    for reset in (False, True):
        solver, springs, (u0, u1) = _two_bars_with_springs(comm, _Springs, f"t_grow{int(reset)}_", reset=reset)
        calls = []
        for name in ("grow", "update"):
            setattr(solver._extended, name, (lambda f, n: lambda *a: (calls.append(n), f(*a))[1])(
                getattr(solver._extended, name), name))
        reports = [solver.solve()]
        springs.add_spring()
        reports.append(solver.solve())
        ptr, col, _ = solver.A.getValuesCSR()
        runs[reset] = (reports, [ui.x.array.copy() for ui in (u0, u1)], calls, ptr.copy(), col.copy())
        assert solver.pattern_updates == 1
        fresh = ExtendedPattern(solver.J, solver.layout).create([springs.sparsity()])
        f_ptr, f_col, _ = fresh.getValuesCSR()
        np.testing.assert_array_equal(ptr, f_ptr)
        np.testing.assert_array_equal(col, f_col)
        fresh.destroy()
        solver.destroy()
    (r_g, u_g, calls_g, *_), (r_f, u_f, calls_f, *_) = runs[False], runs[True]
    assert calls_g == ["grow"] and calls_f == ["update"]
    for a, b in zip(r_g, r_f):
        assert a.converged and b.converged and a.iterations == b.iterations
        np.testing.assert_allclose(a.residual_norms, b.residual_norms, rtol=1e-12, atol=1e-15)
    for a, b in zip(u_g, u_f):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@pytest.mark.mpi
def test_factorizing_the_nonzeros_only_gives_the_same_newton_iterates(comm):
    """``factor_nonzeros_only``: the factorized matrix drops the spring's zero entries while it is off and
    takes them in when it comes on; every Newton iterate is the same as with the whole matrix."""
    runs = {}
    for flag in (False, True):
        solver, spring, u = _two_bars(comm, f"t_nzc{int(flag)}_", factor_nonzeros_only=flag)
        reports = [solver.solve()]
        spring.on = True
        reports.append(solver.solve())
        runs[flag] = (reports, [ui.x.array.copy() for ui in u], solver)
    (r_full, u_full, s_full), (r_nz, u_nz, s_nz) = runs[False], runs[True]
    for a, b in zip(r_full, r_nz):
        assert a.converged and b.converged
        assert a.iterations == b.iterations
        np.testing.assert_allclose(b.residual_norms, a.residual_norms, rtol=1e-10, atol=1e-14)
    for a, b in zip(u_full, u_nz):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14)
    assert s_full._nonzero is None
    P = s_nz._nonzero.P
    assert P.handle != s_nz.A.handle
    # the spring's off-diagonal pair is kept once it was on; the clamped ends' row and column
    # couplings (one pair per bar) are zeros in A, set so by the Dirichlet conditions, and left out
    n_A = s_nz.A.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]
    n_P = P.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]
    assert n_P == n_A - 4
    assert s_nz._nonzero.rebuilds == 2  # at the first Jacobian of each solve (the spring came on between)
    # MUMPS got its controls (they were dropped from the options database before its first factorization)
    F = s_nz.snes.getKSP().getPC().getFactorMatrix()
    assert F.getMumpsIcntl(7) == 5 and F.getMumpsIcntl(14) == 200 and F.getMumpsIcntl(24) == 1
    s_nz.destroy()
    assert not any(k.startswith("t_nzc1_") for k in PETSc.Options().getAll())


@pytest.mark.mpi
def test_the_mumps_ordering_is_chosen_by_name_and_changes_no_iterate(comm):
    """``mumps_ordering`` reaches MUMPS as ICNTL(7); the orderings give the same Newton iterates (to round-off)."""
    runs = {}
    for name, icntl in (("metis", 5), ("qamd", 6), ("amf", 2)):
        solver, spring, u = _two_bars(comm, f"t_ord_{name}_", factor_nonzeros_only=True, mumps_ordering=name)
        reports = [solver.solve()]
        spring.on = True
        reports.append(solver.solve())
        F = solver.snes.getKSP().getPC().getFactorMatrix()
        assert F.getMumpsIcntl(7) == icntl
        runs[name] = (reports, [ui.x.array.copy() for ui in u])
        solver.destroy()
    ref_reports, ref_u = runs["metis"]
    for name in ("qamd", "amf"):
        reports, us = runs[name]
        for a, b in zip(ref_reports, reports):
            assert b.converged and a.iterations == b.iterations
            np.testing.assert_allclose(b.residual_norms, a.residual_norms, rtol=1e-8, atol=1e-13)
        for a, b in zip(ref_u, us):
            np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-13)
    with pytest.raises(InputError, match="mumps_ordering"):
        SolverOptions(mumps_ordering="nested")


@pytest.mark.mpi
def test_nonzero_copy_drops_zeros_and_round_off_and_rebuilds_only_for_new_entries(comm):
    n_local = 5
    N = n_local * comm.size
    r0 = n_local * comm.rank
    A = PETSc.Mat().createAIJ(size=((n_local, N), (n_local, N)), nnz=(3, 2), comm=comm)
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    far = (r0 + 4 + n_local) % N  # an off-diagonal entry, on another rank's columns under MPI

    def fill(far_value, tiny):
        A.zeroEntries()
        for i in range(r0, r0 + n_local):
            A.setValue(i, i, 4.0)
            if i + 1 < N:
                A.setValue(i, i + 1, -1.0 if i % 2 else 0.0)  # every other one an explicit zero
        A.setValue(r0 + 2, far, far_value)
        A.setValue(r0 + 3, (r0 + 3 + 2) % N, tiny)
        A.assemble()

    def entries(M):
        return int(M.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"])

    fill(0.0, 0.0)
    c = NonzeroCopy(comm)
    P = c.create_like(A)
    assert c.update(A)
    n_kept = comm.allreduce(sum(1 for i in range(r0, r0 + n_local) if i + 1 < N and i % 2) + n_local)
    assert entries(P) == n_kept
    fill(0.0, 1e-15)  # round-off next to a 4.0 diagonal: still dropped, no rebuild
    assert not c.update(A) and entries(P) == n_kept
    fill(2.5, 0.0)  # a new coupling: rebuilt with it
    assert c.update(A) and entries(P) == n_kept + comm.size
    x = A.createVecRight()
    x.setArray(np.arange(r0, r0 + n_local, dtype=float))
    ya, yp = A.createVecLeft(), P.createVecLeft()
    A.mult(x, ya)
    P.mult(x, yp)
    assert np.allclose(ya.getArray(), yp.getArray())
    fill(-7.0, 0.0)  # new values on the same pattern: copied without a rebuild
    assert not c.update(A) and entries(P) == n_kept + comm.size
    A.mult(x, ya)
    P.mult(x, yp)
    assert np.allclose(ya.getArray(), yp.getArray())
    fill(0.0, 0.0)  # gone again: it stays in the pattern (no rebuild), with value 0
    assert not c.update(A) and entries(P) == n_kept + comm.size
    assert P.getValue(r0 + 2, far) == 0.0 if P.getOwnershipRange()[0] <= r0 + 2 < P.getOwnershipRange()[1] else True
    c.invalidate()  # the source was re-preallocated: mapped onto the copy again, whose pattern stays
    assert not c.update(A) and entries(P) == n_kept + comm.size
    c.restart()  # a new solve: afresh from the entries of now, the stale coupling falls out
    assert c.update(A) and entries(P) == n_kept
    c.destroy()
    A.destroy()


@pytest.mark.mpi
def test_nonzero_copy_survives_a_grown_source(comm):
    """A source re-preallocated with more entries (as a Jacobian with new contact candidates) is mapped onto
    the copy, which keeps its pattern while every entry to keep has a place in it, and is rebuilt when one
    has not."""
    n_local = 4
    N = n_local * comm.size
    r0 = n_local * comm.rank
    far = (r0 + 3 + n_local) % N  # under MPI a column of another rank

    def matrix(far_value, extra=None):
        A = PETSc.Mat().createAIJ(size=((n_local, N), (n_local, N)), nnz=(3, 3), comm=comm)
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        for i in range(r0, r0 + n_local):
            A.setValue(i, i, 4.0)
        A.setValue(r0 + 1, far, far_value)
        if extra is not None:
            A.setValue(r0, (r0 + 2) % N, extra)
        A.assemble()
        return A

    def entries(M):
        return int(M.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"])

    A = matrix(2.5)
    c = NonzeroCopy(comm)
    P = c.create_like(A)
    assert c.update(A) and entries(P) == N + comm.size
    B = matrix(-1.5, extra=0.0)  # the source grew by an entry that is zero: mapped, the pattern kept
    c.invalidate()
    assert not c.update(B) and c.remaps == 1 and c.rebuilds == 1
    x = B.createVecRight()
    x.setArray(np.arange(r0, r0 + n_local, dtype=float) + 1.0)
    yb, yp = B.createVecLeft(), P.createVecLeft()
    B.mult(x, yb)
    P.mult(x, yp)
    assert np.allclose(yb.getArray(), yp.getArray())
    C = matrix(-1.5, extra=1.0)  # the new entry comes on: it has no place in the copy, rebuilt
    c.invalidate()
    assert c.update(C) and c.rebuilds == 2 and entries(P) == N + 2 * comm.size
    for M in (A, B, C):
        M.destroy()
    c.destroy()



def test_factor_nonzeros_only_needs_an_aij_matrix():
    with pytest.raises(InputError, match="aij"):
        SolverOptions(factor_nonzeros_only=True, matrix_type="baij")
    with pytest.raises(InputError, match="True or False"):
        SolverOptions(factor_nonzeros_only=1)


@pytest.mark.mpi
def test_lagged_rows_are_reused_within_a_solve_and_the_solution_is_the_same(comm):
    """``lagged_blocks``: the rows of a linear unknown (bar 1) reused from the first Jacobian give the same
    Newton iterates; those of the nonlinear one (bar 0, stiffness 1 + u^2) a modified Newton with the same
    solution."""
    full, spring, u_full = _two_bars(comm, "t_lag_full_")
    spring.on = True
    r_full = full.solve()
    assert r_full.converged and full.lagged_reuses == 0
    lin, spring, u_lin = _two_bars(comm, "t_lag_lin_", lagged_blocks=(1,))
    spring.on = True
    r_lin = lin.solve()
    assert r_lin.converged and r_lin.iterations == r_full.iterations
    assert lin.lagged_reuses == r_lin.iterations - 1  # every Jacobian after the first of the solve
    np.testing.assert_allclose(r_lin.residual_norms, r_full.residual_norms, rtol=1e-10, atol=1e-14)
    # the reused rows hold what a fresh assembly gives (bar 1 is linear; the spring is added anew each time)
    A_lag = lin.assemble_jacobian().copy()
    A_new = full.assemble_jacobian()
    A_lag.axpy(-1.0, A_new)
    assert A_lag.norm() < 1e-12 * A_new.norm()
    mod, spring, u_mod = _two_bars(comm, "t_lag_mod_", lagged_blocks=(0,))
    spring.on = True
    r_mod = mod.solve()
    assert r_mod.converged and r_mod.iterations > r_full.iterations  # linear convergence on bar 0
    for a, b in zip(u_full, u_mod):
        np.testing.assert_allclose(b.x.array, a.x.array, atol=1e-9)
    # a second solve assembles its lagged rows afresh at its first Jacobian
    n = mod.lagged_reuses
    r2 = mod.solve()
    assert r2.converged and mod.lagged_reuses == n + max(r2.iterations - 1, 0)


class _GrowingSprings(_Springs):
    """:class:`_Springs` that gains its second spring at the ``at``-th ``prepare`` (inside a solve)."""

    def __init__(self, *a, at, **kw):
        super().__init__(*a, **kw)
        self.at, self.calls = at, 0

    def prepare(self):
        self.calls += 1
        if self.calls == self.at:
            self.add_spring()
        super().prepare()


@pytest.mark.mpi
@pytest.mark.parametrize("reset", [False, True])
def test_lagged_rows_survive_a_pattern_that_grows_inside_a_solve(comm, reset):
    """Bar 1 (linear) lagged: a spring added between two Newton iterations grows the pattern in place and
    the solve goes on with the lagged rows of its first Jacobian, to the iterates of a solve without
    lagging; a pattern rebuilt from the whole (``reset``) assembles them once more."""
    runs = []
    for lagged in ((), (1,)):
        solver, springs, (u0, u1) = _two_bars_with_springs(comm, _GrowingSprings, f"t_lgrow{int(reset)}{len(lagged)}_",
                                                           reset=reset, at=3, lagged_blocks=lagged)
        r = solver.solve()
        assert r.converged and solver.pattern_updates == 1 and springs.n == 2
        runs.append((r, [ui.x.array.copy() for ui in (u0, u1)], solver.lagged_reuses))
        solver.destroy()
    (r_full, u_full, _), (r_lag, u_lag, reuses) = runs
    assert r_lag.iterations == r_full.iterations >= 3
    np.testing.assert_allclose(r_lag.residual_norms, r_full.residual_norms, rtol=1e-10, atol=1e-14)
    for a, b in zip(u_full, u_lag):
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-14)
    # every Jacobian after the first reused the rows, but the one right after a rebuild from the whole
    assert reuses == r_lag.iterations - 1 - int(reset)


def test_lagged_blocks_are_checked():
    with pytest.raises(InputError, match="tuple"):
        SolverOptions(lagged_blocks=[1])
    with pytest.raises(InputError, match="aij"):
        SolverOptions(lagged_blocks=(0,), matrix_type="baij")
    comm = MPI.COMM_WORLD
    with pytest.raises(InputError, match="beyond"):
        _two_bars(comm, "t_lag_bad_", lagged_blocks=(2,))
    with pytest.raises(InputError, match="at least one"):
        _two_bars(comm, "t_lag_all_", lagged_blocks=(0, 1))


@pytest.mark.mpi
def test_a_frozen_unknown_keeps_its_values_and_leaves_the_factorization(comm):
    """``freeze((1,))``: bar 1 keeps its values exactly and its rows of the factorized matrix are the identity.
    Decoupled (spring off) and at rest, bar 0 takes the iterates of the whole solve; coupled (spring on) to a
    held bar 1 that is not at rest, bar 0 solves against it as against a Dirichlet condition; ``freeze(())``
    frees it again."""
    opts = dict(factor_nonzeros_only=True, lagged_blocks=(1,))
    full, spring_f, (a0, a1) = _two_bars(comm, "t_frz_full_", **opts)
    r_full = full.solve()
    frz, spring, (b0, b1) = _two_bars(comm, "t_frz_", **opts)
    frz.freeze((1,))
    r = frz.solve()
    assert r.converged and r.iterations == r_full.iterations >= 2
    np.testing.assert_allclose(r.residual_norms, r_full.residual_norms, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(b0.x.array, a0.x.array, rtol=1e-12, atol=1e-14)
    assert not np.any(b1.x.array)
    P = frz.snes.getKSP().getOperators()[1]
    n1 = b1.function_space.dofmap.index_map.size_local
    for g in frz.layout.global_index[1][:n1]:
        cols, vals = P.getRow(int(g))
        assert list(cols) == [g] and list(vals) == [1.0]
    # coupled to a held bar 1 that is not at rest: its values stay to the bit, bar 0 meets them as fixed
    b1.interpolate(lambda x: 0.2 * (3.0 - x[0]))
    held = b1.x.array.copy()
    spring.on = True
    r = frz.solve()
    assert r.converged
    np.testing.assert_array_equal(b1.x.array, held)
    (V0r, V1r), (c0, c1), (v0, v1), bcs = _bar_pair(comm, 6, 5)
    c1.x.array[:] = held
    every = np.arange(V1r.dofmap.index_map.size_local + V1r.dofmap.index_map.num_ghosts, dtype=np.int32)
    F0 = (1 + c0**2) * ufl.inner(ufl.grad(c0), ufl.grad(v0)) * ufl.dx - v0 * ufl.dx
    F1 = ufl.inner(ufl.grad(c1), ufl.grad(v1)) * ufl.dx
    g1 = dolfinx.fem.Function(V1r)
    g1.x.array[:] = held
    ref_spring = _SwitchedSpring(2.0, _owned_dof_near(V0r, [1.0, 0, 0]), _owned_dof_near(V1r, [2.0, 0, 0]))
    ref_spring.on = True
    ref = NonlinearSolver([F0, F1], [c0, c1], J=[[ufl.derivative(F0, c0), None], [None, ufl.derivative(F1, c1)]],
                          bcs=bcs[:1] + [dolfinx.fem.dirichletbc(g1, every)], contributions=[ref_spring],
                          options=SolverOptions(atol=1e-12, linear_solver="mumps"), prefix="t_frz_ref_")
    assert ref.solve().converged
    np.testing.assert_allclose(b0.x.array, c0.x.array, rtol=1e-7, atol=1e-9)  # (both within Newton's rtol)
    assert np.abs(b0.x.array - a0.x.array).max() > 1e-3  # (the held bar pulls on bar 0)
    # freed again, the solve is the whole coupled one
    frz.freeze(())
    spring_f.on = True
    assert full.solve().converged and frz.solve().converged
    for x, y in ((b0, a0), (b1, a1)):
        np.testing.assert_allclose(x.x.array, y.x.array, rtol=1e-7, atol=1e-9)
    with pytest.raises(InputError, match="outside"):
        frz.freeze((2,))
    with pytest.raises(InputError, match="free"):
        frz.freeze((0, 1))
    for s in (full, frz, ref):
        s.destroy()
