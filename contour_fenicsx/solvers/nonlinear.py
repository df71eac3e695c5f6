"""A thin, checked Newton solver around PETSc SNES for one or several meshes.

:class:`NonlinearSolver` assembles residuals and Jacobians of UFL forms with
dolfinx (always in the monolithic ``kind="mpi"`` block layout, also for a
single unknown) and adds *contributions* that are not UFL forms: contact
terms, point loads, anything assembled by hand. Every solve returns a
:class:`SolveReport`; an unconverged solve is reported as such and never
mistaken for a converged one (the caller decides to cut the step or stop).

Dirichlet conditions follow dolfinx's convention: the Jacobian has identity
rows/columns on constrained dofs, and the residual there is ``x - g``, so the
first Newton update moves the constrained dofs onto their prescribed values.
Contributions receive :attr:`NonlinearSolver.bc_mask` so that they can leave
those rows and columns alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from petsc4py import PETSc

from contour_fenicsx.errors import InputError
from contour_fenicsx.solvers.layout import BlockLayout

_REASONS = {
    v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int) and not k.startswith("_")
}


@runtime_checkable
class Contribution(Protocol):
    """Terms added to the residual and Jacobian outside UFL (e.g. contact).

    The solver calls :meth:`prepare` once per Newton iteration after the
    unknowns have been updated from the iterate, then :meth:`add_residual`
    and/or :meth:`add_jacobian`. Entries are added with *global* indices of
    the monolithic layout (see :class:`~contour_fenicsx.solvers.layout.BlockLayout`)
    using ``ADD_VALUES``; rows or columns flagged in ``solver.bc_mask`` must
    be skipped.

    A contribution that couples dofs the finite element pattern does not
    couple returns those pairs from :meth:`sparsity` and increases
    :attr:`pattern_version` whenever they change; the solver then rebuilds
    its matrix with the extended pattern.
    """

    pattern_version: int
    #: False for hooks that only update fields in :meth:`prepare` (they add no
    #: entries, so any matrix type works); assumed True when absent.
    adds_entries: bool

    def setup(self, solver: NonlinearSolver) -> None:
        """Called once when attached; receives the layout and bc mask."""

    def prepare(self) -> None:
        """Called when the unknowns hold a new iterate."""

    def add_residual(self, b: PETSc.Vec) -> None:
        """Add the contribution to the residual vector ``b``."""

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """Add the contribution to the Jacobian ``A``."""

    def sparsity(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Global (row, col) index pairs needed beyond the FE pattern."""

    # Optional: ``sparsity_growth(version) -> (rows, cols) | None``, the pairs :meth:`sparsity` gained since
    # :attr:`pattern_version` was ``version`` (``None``: it may have lost some too). The solver then merges
    # those into its matrix's pattern instead of rebuilding it from the whole :meth:`sparsity`.


#: C compiler flags of the residual and Jacobian kernels (``jit_options`` of :class:`NonlinearSolver` may replace
#: them): ``-O3`` instead of dolfinx's ``-O2``. Measured on the 2 x 12 deployment's forms (one rank, another run
#: beside it): beam residual 5.5 -> 3.2 ms, beam Jacobian 7.8 -> 7.4 ms, wall residual 4.3 -> 2.7 ms per
#: assembly, compile times alike. Without ``-march``: the cached kernels stay portable, and without FMA
#: contraction the results are the same to the bit.
#: Seconds a process waits for another one compiling the same form (dolfinx waits 10 s, then fails: two runs
#: started together on an empty JIT cache stopped with "JIT compilation timed out" while the other one
#: compiled the beam forms at -O3). Every form of the package compiles with it (:data:`JIT_WAIT`).
JIT_TIMEOUT_S = 900
#: ``jit_options`` of the package's auxiliary forms (energies, masses): dolfinx's flags, the longer wait.
JIT_WAIT = {"timeout": JIT_TIMEOUT_S}
JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-g0"], **JIT_WAIT}

#: MUMPS controls of every factorization here: null-pivot detection (ICNTL(24)), a workspace 200 %
#: above MUMPS's estimate (ICNTL(14)), which parallel factorizations with delayed pivots can exceed, and
#: METIS ordering (ICNTL(7) = 5), unless ``SolverOptions.mumps_ordering`` says otherwise.
MUMPS_ICNTL = {24: 1, 14: 200, 7: 5}
#: MUMPS's fill-reducing orderings (ICNTL(7)) by name; ``auto`` lets MUMPS choose.
MUMPS_ORDERINGS = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "qamd": 6, "auto": 7}


@dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`NonlinearSolver`.

    Attributes:
        linear_solver: ``"lu"`` (PETSc's LU with a fill-reducing ordering in
            serial, MUMPS in parallel), ``"mumps"``, ``"superlu_dist"`` or
            ``"gmres"`` (GMRES with ILU/block-Jacobi; for large wall meshes).
        ordering: Fill-reducing ordering for PETSc's LU (``rcm``, ``nd``, ...).
        max_iterations: Newton iterations before the solve counts as failed.
        atol: Absolute tolerance on the residual 2-norm (in the problem's
            force units, N or N mm); scale it to the load level.
        rtol: Tolerance relative to the residual at the first iterate.
        stol: Tolerance on the relative Newton update (0 disables it).
        line_search: SNES line search (``basic`` was robust for beams).
        max_update_norm: If > 0, Newton updates are scaled down to at most
            this 2-norm (a trust-region-like safeguard for large rotations).
        update_atol: If > 0, a Newton iterate whose update has a 2-norm
            below this value (in the unknowns' units) also counts as
            converged. Stiff problems (slender beams: EA L^2/EI ~ 1e7) reach
            a residual round-off floor far above ``rtol`` times a small
            load step's residual while the updates fall to ~1e-15.
        stagnation_atol: If > 0, an iterate (from the third on) whose
            residual 2-norm is below this value and not below half of the
            smallest residual before it counts as converged. For
            non-smooth problems: with many contacts Newton can cycle between
            two contact states whose residuals differ little (measured on the
            release of a 2 x 4 braid: 7.0e-4 N, alternating in the fourth
            digit, from a first residual of 8.8e-2 N) and no step size ends
            the cycle. The report says which test ended the solve.
        break_cycles: When an iterate's residual is within 5 % of the one
            two or three iterations before (Newton cycling between two or
            three states, as at the contact switches of touching wires), the
            next update is halved: it lands between the states instead of
            returning to an earlier one.
        divergence_tolerance: If > 0, a solve stops as diverged as soon as
            the residual exceeds this multiple of the first residual (the
            caller cuts the step instead of iterating on garbage).
        extra_iterations: Up to this many iterations beyond
            ``max_iterations`` for a solve that is still converging: past
            ``max_iterations`` an iterate may go on while its residual is
            below ``extra_progress`` times the residual four iterations
            before. With a cap on the update per iteration (a limiter)
            Newton converges linearly while the cap is active, and a step
            cut after ``max_iterations`` throws away iterations that were
            about to converge (measured in the blooming of the 2 x 12 braid
            on Case I: one cut step's residual fell from 0.27 to 0.03 N over
            its last four iterations). 0: off.
        extra_progress: See ``extra_iterations``.
        factor_nonzeros_only: Factorize a copy of the Jacobian without its
            explicit zeros (:class:`~contour_fenicsx.solvers.sparsity.NonzeroCopy`)
            instead of the Jacobian itself. For contact: the pattern holds
            every candidate pair of the search skin, most of them out of
            contact at any one iterate. Measured on the Case I blooming
            (2 x 12 wires, 17642 dofs): 0.09 s instead of 0.30-0.40 s per
            MUMPS factorization. The solve is the same (KSP ``preonly``
            applies the factors of a matrix equal to the Jacobian but for
            entries at round-off level, below 1e-14 of their row's largest).
            Without contributions that add entries it has no effect.
        lagged_blocks: Unknowns (indices into the solver's list) whose
            Jacobian rows are assembled at the first Jacobian of each solve
            and reused for its later iterations: modified Newton on those
            rows. The residual stays exact, so a converged state is the same;
            only the convergence rate can change. For a stiff body that moves
            little within a step beside a nonlinear one (the aneurysm wall
            beside the wires: its interior-facet HHJ Jacobian took 61 ms of
            every Jacobian assembly on Case I, the wires' 16 ms). Needs
            ``matrix_type="aij"``.
        mumps_ordering: MUMPS's fill-reducing ordering (ICNTL(7)): one of
            ``amd amf scotch pord metis qamd auto``. METIS gives the sparsest
            factors of large meshes, but its analysis is the most expensive,
            and MUMPS analyses anew whenever the pattern it factorizes
            changes, as it does at most Newton iterations of a contact problem
            whose contacts come and go (``factor_nonzeros_only``). Measured on
            the blooming of Case I from partial checkpoints (PETSc log, same
            Newton iterates): 2 x 12 wires, 17642 dofs, 58 iterations with 37
            analyses: METIS 1.92 s analysis + 3.08 s factorization, QAMD
            0.34 s + 2.97 s; 2 x 36 wires, 32 iterations with 31 analyses:
            METIS 17.6 s + 21.1 s, QAMD 2.4 s + 25.4 s.
        matrix_type: ``"aij"`` (default) or ``"baij"``: a blocked matrix with
            the block size of the unknown's space, assembled from the single
            Jacobian form (faster insertion and factorization for vector
            fields; one unknown and no contributions only).
        petsc_options: Extra options for the SNES/KSP/PC prefix.
    """

    linear_solver: str = "lu"
    ordering: str = "nd"
    max_iterations: int = 25
    atol: float = 1e-10
    rtol: float = 1e-9
    stol: float = 0.0
    line_search: str = "basic"
    max_update_norm: float = 0.0
    update_atol: float = 0.0
    stagnation_atol: float = 0.0
    break_cycles: bool = False
    divergence_tolerance: float = 0.0
    extra_iterations: int = 0
    extra_progress: float = 0.5
    factor_nonzeros_only: bool = False
    lagged_blocks: tuple = ()
    mumps_ordering: str = "metis"
    matrix_type: str = "aij"
    petsc_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.linear_solver not in ("lu", "mumps", "superlu_dist", "gmres"):
            raise InputError(
                f"linear_solver must be one of lu, mumps, superlu_dist, gmres; got {self.linear_solver!r}"
            )
        if self.mumps_ordering not in MUMPS_ORDERINGS:
            raise InputError(f"mumps_ordering must be one of {', '.join(MUMPS_ORDERINGS)}, got {self.mumps_ordering!r}")
        if self.matrix_type not in ("aij", "baij"):
            raise InputError(f"matrix_type must be 'aij' or 'baij', got {self.matrix_type!r}")
        if not isinstance(self.factor_nonzeros_only, bool):
            raise InputError(f"factor_nonzeros_only must be True or False, got {self.factor_nonzeros_only!r}")
        if self.factor_nonzeros_only and self.matrix_type != "aij":
            raise InputError("factor_nonzeros_only needs matrix_type='aij'")
        if not (isinstance(self.lagged_blocks, tuple)
                and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in self.lagged_blocks)):
            raise InputError(f"lagged_blocks must be a tuple of unknown indices >= 0, got {self.lagged_blocks!r}")
        if self.lagged_blocks and self.matrix_type != "aij":
            raise InputError("lagged_blocks needs matrix_type='aij'")
        if self.max_iterations < 1:
            raise InputError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if self.extra_iterations < 0 or not (0.0 < self.extra_progress < 1.0):
            raise InputError("extra_iterations must be >= 0 and extra_progress in (0, 1), got "
                             f"{self.extra_iterations!r}, {self.extra_progress!r}")
        if not (self.atol >= 0 and self.rtol >= 0 and self.stol >= 0 and self.update_atol >= 0
                and self.stagnation_atol >= 0):
            raise InputError("atol, rtol, stol, update_atol and stagnation_atol must be >= 0")
        if not (self.divergence_tolerance == 0 or self.divergence_tolerance > 1):
            raise InputError(f"divergence_tolerance must be 0 (off) or > 1, got {self.divergence_tolerance}")


@dataclass
class SolveReport:
    """Outcome of one nonlinear solve.

    Attributes:
        converged: True only if SNES reported convergence.
        reason: SNES converged reason code (> 0 converged, < 0 diverged).
        reason_name: Its PETSc name.
        iterations: Newton iterations taken.
        residual_norms: Residual 2-norm at each iterate (first = initial).
        linear_iterations: Total Krylov iterations.
        time_residual_s, time_jacobian_s, time_linear_s: Time spent assembling
            residuals, assembling Jacobians and in linear solves.
    """

    converged: bool
    reason: int
    reason_name: str
    iterations: int
    residual_norms: list[float]
    linear_iterations: int = 0
    time_residual_s: float = 0.0
    time_jacobian_s: float = 0.0
    time_linear_s: float = 0.0

    @property
    def final_residual(self) -> float:
        """Last residual norm (NaN if none was computed)."""
        return self.residual_norms[-1] if self.residual_norms else float("nan")

    def summary(self) -> str:
        """One line for logs and error messages."""
        hist = ", ".join(f"{r:.2e}" for r in self.residual_norms[:12])
        more = " ..." if len(self.residual_norms) > 12 else ""
        return f"{self.reason_name} after {self.iterations} iterations; residual norms [{hist}{more}]"


def _as_list(x):
    return list(x) if isinstance(x, (list, tuple)) else [x]


class NonlinearSolver:
    """Newton's method (PETSc SNES) for ``F_i(u_0, ..., u_n) = 0``.

    Args:
        F: Residual form(s), one per unknown.
        u: The unknown function(s); they hold the initial guess and receive
            the solution.
        J: Jacobian blocks ``J[i][j] = dF_i/du_j`` (``None`` blocks allowed);
            derived with ``ufl.derivative`` when omitted. Give them explicitly
            for forms on several meshes.
        bcs: Dirichlet conditions on any of the unknowns.
        contributions: Non-UFL terms, see :class:`Contribution`.
        options: Tolerances and linear solver.
        prefix: PETSc options prefix (unique per solver instance).
        form_compiler_options, jit_options: Passed to dolfinx form compilation
            (``jit_options`` over :data:`JIT_OPTIONS`).
        update_limiter: Optional ``f(y) -> factor``: called with every Newton
            update ``y`` (global vector; collective); a factor below 1 scales
            the update down (a trust region on the unknowns the caller knows
            the meaning of, e.g. nodal translations).
    """

    def __init__(
        self,
        F: ufl.Form | Sequence[ufl.Form],
        u: dolfinx.fem.Function | Sequence[dolfinx.fem.Function],
        *,
        J: Sequence[Sequence[ufl.Form | None]] | None = None,
        bcs: Sequence[dolfinx.fem.DirichletBC] = (),
        contributions: Sequence[Contribution] = (),
        options: SolverOptions | None = None,
        prefix: str = "cfx_",
        form_compiler_options: dict | None = None,
        jit_options: dict | None = None,
        update_limiter: Callable[[PETSc.Vec], float] | None = None,
    ) -> None:
        self.options = options or SolverOptions()
        self.update_limiter = update_limiter
        self.u = _as_list(u)
        F = _as_list(F)
        if len(F) != len(self.u):
            raise InputError(f"got {len(F)} residual forms for {len(self.u)} unknowns")
        if J is None:
            J = [[ufl.derivative(Fi, uj) for uj in self.u] for Fi in F]
            J = [[None if (Jij.empty() if hasattr(Jij, "empty") else False) else Jij for Jij in row] for row in J]
        self.comm = self.u[0].function_space.mesh.comm
        fco = form_compiler_options or {}
        jo = {**JIT_OPTIONS, **(jit_options or {})}
        self.F = dolfinx.fem.form(F, form_compiler_options=fco, jit_options=jo)
        self.J = dolfinx.fem.form(J, form_compiler_options=fco, jit_options=jo)
        self.bcs = list(bcs)
        self.spaces = [ui.function_space for ui in self.u]
        self.layout = BlockLayout(self.spaces)
        self.bc_mask = self._make_bc_mask()
        self.contributions = list(contributions)
        lagged = tuple(sorted(set(self.options.lagged_blocks)))
        if any(k >= len(self.u) for k in lagged):
            raise InputError(f"lagged_blocks {lagged} names an unknown beyond the {len(self.u)} of this solver")
        if len(lagged) == len(self.u) and lagged:
            raise InputError("lagged_blocks: at least one unknown's rows must be assembled at every iteration")
        self._lagged = lagged
        self._lag_store = None  # the lagged rows' finite element entries of this solve's first Jacobian
        self.lagged_reuses = 0  # Jacobians that reused them (diagnostics)
        self._index_sets = None  # dolfinx's block index sets (for assembling some rows only)
        self._pattern_versions = None
        self._extended = None
        self.pattern_updates = 0  # in-place pattern extensions (diagnostics)
        self.cycle_breaks = 0  # halved updates (SolverOptions.break_cycles)
        self.limited_updates = 0  # updates scaled down by update_limiter
        #: Unknowns held at their current values (:meth:`freeze`).
        self.frozen: frozenset[int] = frozenset()
        self._frozen_rows = np.zeros(0, dtype=np.int32)  # their owned rows, local positions
        self._fnorms: list[float] = []
        self._callback_error = None
        self.A = None
        self._nonzero = None
        if self.options.factor_nonzeros_only:
            from contour_fenicsx.solvers.sparsity import NonzeroCopy

            self._nonzero = NonzeroCopy(self.comm)
        self.b = dolfinx.fem.petsc.create_vector(self.spaces, kind="mpi")
        self.x = dolfinx.fem.petsc.create_vector(self.spaces, kind="mpi")
        self._blocks = self.b.getAttr("_blocks")
        self.prefix = prefix
        self.snes = PETSc.SNES().create(self.comm)
        self.snes.setOptionsPrefix(prefix)
        self._configure_snes()
        for c in self.contributions:
            c.setup(self)
        self._ensure_matrix()
        self._timers = {"res": 0.0, "jac": 0.0}

    # -- setup -----------------------------------------------------------------
    def _make_bc_mask(self) -> list[np.ndarray]:
        """Per block, True on local dofs (owned and ghost) fixed by a bc."""
        masks = []
        for V in self.spaces:
            n = (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) * V.dofmap.index_map_bs
            masks.append(np.zeros(n, dtype=bool))
        for bc in self.bcs:
            for k, V in enumerate(self.spaces):
                if V._cpp_object.contains(bc.function_space):
                    idx, first_ghost = bc.dof_indices()
                    masks[k][idx] = True
                    break
        # make ghost flags consistent with owners
        for k, V in enumerate(self.spaces):
            f = dolfinx.fem.Function(V)
            f.x.array[:] = masks[k]
            f.x.scatter_reverse(dolfinx.la.InsertMode.add)
            f.x.scatter_forward()
            masks[k] = f.x.array > 0.5
        return masks

    def _configure_snes(self) -> None:
        o = self.options
        opts = PETSc.Options()
        p = self.prefix
        settings = {
            "snes_type": "newtonls",
            "snes_linesearch_type": o.line_search,
            "snes_max_it": o.max_iterations + o.extra_iterations,
            "snes_atol": o.atol,
            "snes_rtol": o.rtol,
            "snes_stol": o.stol,
            "snes_divergence_tolerance": o.divergence_tolerance if o.divergence_tolerance > 0 else 1e20,
            "snes_max_funcs": 10 * (o.max_iterations + o.extra_iterations) + 10,
            "snes_error_if_not_converged": False,
        }
        parallel = self.comm.size > 1
        if o.linear_solver == "gmres":
            settings.update({"ksp_type": "gmres", "ksp_rtol": 1e-10, "ksp_max_it": 2000,
                             "pc_type": "bjacobi" if parallel else "ilu", "sub_pc_type": "ilu"})
        else:
            settings.update({"ksp_type": "preonly", "pc_type": "lu"})
            st = o.linear_solver
            if st == "lu":
                st = "mumps" if parallel else "petsc"
            settings["pc_factor_mat_solver_type"] = st
            if st == "petsc":
                settings["pc_factor_mat_ordering_type"] = o.ordering
                settings["pc_factor_shift_type"] = "none"
            if st == "mumps":
                icntl = {**MUMPS_ICNTL, 7: MUMPS_ORDERINGS[o.mumps_ordering]}
                settings.update({f"mat_mumps_icntl_{k}": v for k, v in icntl.items()})
        settings.update(o.petsc_options)
        for k, v in settings.items():
            opts[f"{p}{k}"] = v
        self.snes.setFromOptions()
        # MUMPS reads its controls from the options database at every symbolic factorization (the
        # first one comes after this, and a pattern change resets the PC), so they stay there until
        # destroy(); the rest was consumed by setFromOptions.
        self._kept_options = [f"{p}{k}" for k in settings if k.startswith("mat_mumps_")]
        for k in settings:
            if f"{p}{k}" not in self._kept_options:
                del opts[f"{p}{k}"]
        self.snes.setFunction(self._residual_cb, self.b)
        cap = float(o.max_update_norm)

        def _precheck(_x, y):
            if self.frozen:
                with y as a:
                    a[self._frozen_rows] = 0.0
            if o.max_update_norm > 0 or o.break_cycles or self.update_limiter is not None:
                f = self._fnorms
                if o.break_cycles and len(f) >= 3 and any(abs(f[-1] - f[-k]) <= 0.05 * f[-1]
                                                           for k in range(3, min(len(f), 4) + 1)):
                    y.scale(0.5)  # a 2- or 3-cycle: this update would return to an earlier iterate
                    self.cycle_breaks += 1
                ny = y.norm()
                if cap > 0 and ny > cap:
                    y.scale(cap / ny)
                if self.update_limiter is not None:
                    factor = float(self.update_limiter(y))
                    if factor < 1.0:
                        y.scale(factor)
                        self.limited_updates += 1

        self.snes.setLineSearchPreCheck(_precheck)
        if (o.update_atol > 0 or o.divergence_tolerance > 0 or o.stagnation_atol > 0 or o.break_cycles
                or o.extra_iterations > 0):
            self.snes.setConvergenceTest(self._convergence_test)
        self.snes.setConvergenceHistory(reset=True)

    def _convergence_test(self, snes, it: int, norms) -> int:
        """PETSc's default test (atol, rtol, stol, max_it, NaN, divergence) plus ``update_atol``."""
        R = PETSc.SNES.ConvergedReason
        o = self.options
        xnorm, ynorm, fnorm = (float(v) for v in norms)
        if it == 0:
            self._fnorm0 = fnorm
            self._fnorms = []
        self._fnorms.append(fnorm)
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        if fnorm < o.atol:
            return R.CONVERGED_FNORM_ABS
        if it > 0 and fnorm <= o.rtol * self._fnorm0:
            return R.CONVERGED_FNORM_RELATIVE
        if it > 0 and o.stol > 0 and ynorm < o.stol * xnorm:
            return R.CONVERGED_SNORM_RELATIVE
        if it > 0 and ynorm < o.update_atol:
            return R.CONVERGED_SNORM_RELATIVE
        if (it >= 3 and o.stagnation_atol > 0 and fnorm < o.stagnation_atol
                and fnorm > 0.5 * min(self._fnorms[:-1])):
            return R.CONVERGED_ITS
        if it > 0 and o.divergence_tolerance > 0 and fnorm > o.divergence_tolerance * self._fnorm0:
            return R.DIVERGED_DTOL
        if it >= o.max_iterations + o.extra_iterations:
            return R.DIVERGED_MAX_IT
        if it >= o.max_iterations and not (len(self._fnorms) > 4 and fnorm < o.extra_progress * self._fnorms[-5]):
            return R.DIVERGED_MAX_IT
        return R.CONVERGED_ITERATING

    def _ensure_matrix(self) -> None:
        """Create the Jacobian, or extend its pattern when a contribution's changed.

        Called before each solve and at each Jacobian evaluation: a contact
        contribution may find new candidate pairs between two Newton
        iterations. An existing matrix is then re-preallocated *in place* (SNES
        keeps its handle) and the preconditioner reset, so the next
        factorization starts from the new structure.
        """
        from mpi4py import MPI

        versions = tuple(getattr(c, "pattern_version", 0) for c in self.contributions)
        changed = self.A is None or versions != self._pattern_versions
        if not self.comm.allreduce(changed, op=MPI.LOR):
            return
        if self.A is not None and self._extended is not None and self.options.matrix_type == "aij":
            added = self._pattern_growth(versions)
            if self.comm.allreduce(added is not None, op=MPI.LAND):
                self._pattern_versions = versions
                self._extended.grow(self.A, added)
                self._pattern_changed(grown=True)
                return
        extra = []
        for c in self.contributions:
            s = c.sparsity() if hasattr(c, "sparsity") else None
            if s is not None:
                extra.append(s)
        n_extra = sum(len(r) for r, _ in extra)
        has_extra = self.comm.allreduce(n_extra, op=MPI.SUM) > 0
        self._pattern_versions = versions
        self._single_form = None
        if self.options.matrix_type == "baij":
            if len(self.u) != 1 or any(getattr(c, "adds_entries", True) for c in self.contributions):
                raise InputError(
                    "matrix_type='baij' needs a single unknown and no contributions that add entries; use 'aij'"
                )
            self._single_form = self.J[0][0]
            self.A = dolfinx.fem.petsc.create_matrix(self._single_form, kind="baij")
            self.A.setOptionsPrefix(f"{self.prefix}A_")
            self.snes.setJacobian(self._jacobian_cb, self.A, self.A)
            return
        if has_extra or self._extended is not None:
            from contour_fenicsx.solvers.sparsity import ExtendedPattern

            if self._extended is None:
                self._extended = ExtendedPattern(self.J, self.layout)
            if self.A is not None:
                self._extended.update(self.A, extra)
                self._pattern_changed()
                return
            self.A = self._extended.create(extra)
        else:
            if self.A is not None:  # the forms' pattern is still all that is needed
                return
            self.A = dolfinx.fem.petsc.create_matrix(self.J, kind="mpi")
        self.A.setOptionsPrefix(f"{self.prefix}A_")
        # without contributions' entries the pattern is the forms' own: nothing to drop
        P = self.A if self._nonzero is None or self._extended is None else self._nonzero.create_like(self.A)
        self.snes.setJacobian(self._jacobian_cb, self.A, P)

    def _pattern_growth(self, versions: tuple) -> list | None:
        """The pairs the contributions' patterns gained since the matrix was built, or ``None`` if one cannot say."""
        added = []
        for c, v_old, v in zip(self.contributions, self._pattern_versions, versions):
            if v == v_old:
                continue
            grown = c.sparsity_growth(v_old) if hasattr(c, "sparsity_growth") else None
            if grown is None:
                return None
            added.append(grown)
        return added

    def _pattern_changed(self, *, grown: bool = False) -> None:
        """After the matrix was re-preallocated in place: a new factorization and nonzero copy.

        The lagged rows' entries stay valid in a pattern that only ``grown`` (their positions are all
        still there), so the solve keeps reusing those of its first Jacobian; a pattern rebuilt from the
        whole may have lost some of their (zero) contact positions, so they are assembled again.
        """
        self.snes.getKSP().getPC().reset()
        self.pattern_updates += 1
        if not grown:
            self._lag_store = None
        if self._nonzero is not None:
            self._nonzero.invalidate()

    # -- callbacks ---------------------------------------------------------------
    def _assign(self, x: PETSc.Vec) -> None:
        dolfinx.la.petsc._ghost_update(x, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        dolfinx.fem.petsc.assign(x, self.u)
        for c in self.contributions:
            c.prepare()

    def _residual_cb(self, _snes, x: PETSc.Vec, b: PETSc.Vec) -> None:
        try:
            self._residual(x, b)
        except Exception as exc:  # PETSc would turn it into an anonymous error 101
            self._callback_error = exc
            raise

    def _jacobian_cb(self, _snes, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        try:
            self._jacobian(x, A)
            if self._nonzero is not None and P.handle != A.handle:
                t0 = time.perf_counter()
                if self._nonzero.update(A):
                    self.snes.getKSP().getPC().reset()
                self._timers["jac"] += time.perf_counter() - t0
        except Exception as exc:
            self._callback_error = exc
            raise

    def _residual(self, x: PETSc.Vec, b: PETSc.Vec) -> None:
        t0 = time.perf_counter()
        self._assign(x)
        b.setAttr("_blocks", self._blocks)
        x.setAttr("_blocks", self._blocks)
        dolfinx.la.petsc._zero_vector(b)
        dolfinx.fem.petsc.assemble_vector(b, self.F)
        bcs1 = dolfinx.fem.bcs_by_block(dolfinx.fem.extract_function_spaces(self.J, 1), self.bcs)
        dolfinx.fem.petsc.apply_lifting(b, self.J, bcs=bcs1, x0=x, alpha=-1.0)
        dolfinx.la.petsc._ghost_update(b, PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)
        for c in self.contributions:
            c.add_residual(b)
        bcs0 = dolfinx.fem.bcs_by_block(dolfinx.fem.extract_function_spaces(self.F), self.bcs)
        dolfinx.fem.petsc.set_bc(b, bcs0, x0=x, alpha=-1.0)
        if self.frozen:
            with b as a:
                a[self._frozen_rows] = 0.0
        dolfinx.la.petsc._ghost_update(b, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        self._timers["res"] += time.perf_counter() - t0

    def _jacobian(self, x: PETSc.Vec, A: PETSc.Mat) -> None:
        t0 = time.perf_counter()
        self._assign(x)
        self._ensure_matrix()
        A.zeroEntries()
        frozen = self.frozen
        lagged = tuple(k for k in self._lagged if k not in frozen)
        if self._single_form is not None:
            dolfinx.fem.petsc.assemble_matrix(A, self._single_form, self.bcs, diag=1.0)
        elif lagged and self._lag_store is not None:
            self._assemble_rows_except(A, set(lagged) | frozen)
            ptr, cols, vals, rows = self._lag_store
            A.setValuesIJV(ptr, cols, vals, rowmap=rows, addv=PETSc.InsertMode.ADD_VALUES)
            self.lagged_reuses += 1
        else:
            if frozen:
                self._assemble_rows_except(A, frozen)
            else:
                dolfinx.fem.petsc.assemble_matrix(A, self.J, self.bcs, diag=1.0)
            if lagged:
                A.assemble()
                self._lag_store = self._capture_rows(A, lagged)
        if self.contributions:
            A.assemble(PETSc.Mat.AssemblyType.FLUSH)
            for c in self.contributions:
                c.add_jacobian(A)
        A.assemble()
        if frozen:  # identity rows, also where contributions added entries (the pattern stays)
            A.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
            A.zeroRows((self._frozen_rows + A.getOwnershipRange()[0]).astype(PETSc.IntType), diag=1.0)
        self._timers["jac"] += time.perf_counter() - t0

    def _capture_rows(self, A: PETSc.Mat, blocks) -> tuple:
        """The entries of the owned rows of these unknowns, as (row pointers, columns, values, global rows)."""
        indptr, indices, data = A.getValuesCSR()
        rows = np.sort(np.concatenate([self.layout.local_index[k][:self._n_owned(k)] for k in blocks]))
        counts = np.diff(indptr)
        ptr = np.zeros(len(rows) + 1, dtype=PETSc.IntType)
        ptr[1:] = np.cumsum(counts[rows])
        mask = np.zeros(len(counts), dtype=bool)
        mask[rows] = True
        take = np.repeat(mask, counts)
        grows = (rows + A.getOwnershipRange()[0]).astype(PETSc.IntType)
        return ptr, indices[take].astype(PETSc.IntType), data[take].copy(), grows

    def _n_owned(self, k: int) -> int:
        im = self.spaces[k].dofmap.index_map
        return im.size_local * self.spaces[k].dofmap.index_map_bs

    def _assemble_rows_except(self, A: PETSc.Mat, skip) -> None:
        """``assemble_matrix(A, J, bcs, diag=1)`` of dolfinx's blocked layout without the rows of ``skip``."""
        from dolfinx import cpp as _cpp
        from dolfinx.fem.assemble import pack_coefficients, pack_constants

        if self._index_sets is None:
            self._index_sets = _cpp.la.petsc.create_index_sets(
                [(V.dofmap.index_map, V.dofmap.index_map_bs) for V in self.spaces])
        iss = self._index_sets
        bcs = [bc._cpp_object for bc in self.bcs]
        for i, row in enumerate(self.J):
            if i in skip:
                continue
            for j, a in enumerate(row):
                if a is None:
                    continue
                sub = A.getLocalSubMatrix(iss[i], iss[j])
                _cpp.fem.petsc.assemble_matrix(sub, a._cpp_object, pack_constants(a), pack_coefficients(a), bcs, True)
                A.restoreLocalSubMatrix(iss[i], iss[j], sub)
        A.assemble(PETSc.Mat.AssemblyType.FLUSH)
        for i, row in enumerate(self.J):
            a = row[i]
            if i in skip or a is None or a.function_spaces[0] is not a.function_spaces[1]:
                continue
            sub = A.getLocalSubMatrix(iss[i], iss[i])
            _cpp.fem.petsc.insert_diagonal(sub, a.function_spaces[0], bcs, 1.0)
            A.restoreLocalSubMatrix(iss[i], iss[i], sub)
        A.assemble(PETSc.Mat.AssemblyType.FLUSH)  # (the diagonal was inserted, the caller adds)

    # -- public API --------------------------------------------------------------
    def freeze(self, blocks: Sequence[int] = ()) -> None:
        """Hold these unknowns (indices into ``u``) at their current values in the next solves; ``()``: none.

        A frozen unknown's rows of the residual and of every Newton update are
        zero and its rows of the Jacobian the identity; its forms' rows are
        not assembled, and a factorization of the nonzeros only
        (``SolverOptions.factor_nonzeros_only``) skips its block. A converged
        state is a solution of the whole system when the frozen unknowns'
        residual vanishes there, e.g. a wall at rest that nothing touches: the
        caller checks that (the frozen rows are left out of the residual norm).
        Entries that contributions add to those rows are dropped; those in
        their columns meet the zero update. Collective.
        """
        blocks = frozenset(int(k) for k in blocks)
        if any(k < 0 or k >= len(self.u) for k in blocks):
            raise InputError(f"freeze: unknowns {sorted(blocks)} outside the {len(self.u)} of this solver")
        if blocks and len(blocks) == len(self.u):
            raise InputError("freeze: at least one unknown must stay free")
        if blocks == self.frozen:
            return
        self.frozen = blocks
        rows = [self.layout.local_index[k][:self._n_owned(k)] for k in sorted(blocks)]
        self._frozen_rows = np.sort(np.concatenate(rows)).astype(np.int32) if rows else np.zeros(0, dtype=np.int32)

    def solve(self) -> SolveReport:
        """Run Newton from the current values of the unknowns.

        Returns:
            The report. On failure the unknowns hold the last iterate; the
            caller restores a saved state (see :class:`AdaptiveStepper`).
        """
        self._ensure_matrix()
        self._timers = {"res": 0.0, "jac": 0.0}
        self._lag_store = None  # each solve assembles its lagged rows once, at its first Jacobian
        if self._nonzero is not None:
            self._nonzero.restart()
        dolfinx.fem.petsc.assign(self.u, self.x)
        self.snes.setConvergenceHistory(reset=True)
        t0 = time.perf_counter()
        self._callback_error = None
        try:
            self.snes.solve(None, self.x)
        except PETSc.Error as exc:  # e.g. a zero pivot in the factorization
            if self._callback_error is not None:  # a Python error in a callback is a bug or bad input
                raise self._callback_error from exc
            from contour_fenicsx.log import get_logger

            get_logger("solver").warning(f"SNES raised PETSc error {exc.ierr}; counted as divergence")
            reason = int(PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE)
        else:
            reason = int(self.snes.getConvergedReason())
        total = time.perf_counter() - t0
        dolfinx.la.petsc._ghost_update(self.x, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        dolfinx.fem.petsc.assign(self.x, self.u)
        hist, lits = self.snes.getConvergenceHistory()
        norms = [float(h) for h in hist]
        if any(not np.isfinite(r) for r in norms):
            reason = min(reason, int(PETSc.SNES.ConvergedReason.DIVERGED_FNORM_NAN))
        t_lin = max(0.0, total - self._timers["res"] - self._timers["jac"])
        return SolveReport(
            converged=reason > 0,
            reason=reason,
            reason_name=_REASONS.get(reason, str(reason)),
            iterations=int(self.snes.getIterationNumber()),
            residual_norms=norms,
            linear_iterations=int(np.sum(lits)) if len(lits) else 0,
            time_residual_s=self._timers["res"],
            time_jacobian_s=self._timers["jac"],
            time_linear_s=t_lin,
        )

    def residual_norm(self) -> float:
        """2-norm of the residual at the current unknowns (bc rows: x - g)."""
        dolfinx.fem.petsc.assign(self.u, self.x)
        self._residual_cb(self.snes, self.x, self.b)
        return float(self.b.norm())

    def assemble_jacobian(self) -> PETSc.Mat:
        """Assemble and return the Jacobian at the current unknowns."""
        self._ensure_matrix()
        dolfinx.fem.petsc.assign(self.u, self.x)
        self._jacobian_cb(self.snes, self.x, self.A, self.A)
        return self.A

    def destroy(self) -> None:
        """Free the PETSc objects (and this solver's entries in the options database)."""
        for obj in (self.snes, self.A, self.b, self.x):
            if obj is not None:
                obj.destroy()
        if self._nonzero is not None:
            self._nonzero.destroy()
        opts = PETSc.Options()
        for k in getattr(self, "_kept_options", ()):
            if opts.hasName(k):
                del opts[k]
        self._kept_options = []

    def __del__(self) -> None:
        try:
            self.destroy()
        except Exception:
            pass


Callback = Callable[[], None]
