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
from typing import Any, Protocol, cast, runtime_checkable

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from dolfinx import cpp as _cpp
from dolfinx.fem.assemble import pack_coefficients, pack_constants
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.errors import InputError
from contour_fenicsx.log import get_logger
from contour_fenicsx.solvers.layout import BlockLayout
from contour_fenicsx.solvers.options import (
    JIT_OPTIONS,
    JIT_TIMEOUT_S,
    JIT_WAIT,
    MUMPS_ICNTL,
    MUMPS_ORDERINGS,
    SolveReport,
    SolverOptions,
    snes_settings,
)
from contour_fenicsx.solvers.sparsity import ExtendedPattern, NonzeroCopy

__all__ = [
    "JIT_OPTIONS",
    "JIT_TIMEOUT_S",
    "JIT_WAIT",
    "MUMPS_ICNTL",
    "MUMPS_ORDERINGS",
    "Contribution",
    "NonlinearSolver",
    "SolveReport",
    "SolverOptions",
]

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


def _as_list(x: Any) -> list[Any]:
    """``x`` as a list: a list or tuple itself, anything else as its one item."""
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
        form_compiler_options: dict[str, Any] | None = None,
        jit_options: dict[str, Any] | None = None,
        update_limiter: Callable[[PETSc.Vec], float] | None = None,
    ) -> None:
        self.options = options or SolverOptions()
        self.update_limiter = update_limiter
        self.u: list[dolfinx.fem.Function] = _as_list(u)
        F_list: list[ufl.Form] = _as_list(F)
        if len(F_list) != len(self.u):
            raise InputError(f"got {len(F_list)} residual forms for {len(self.u)} unknowns")
        J_blocks: Sequence[Sequence[ufl.Form | None]]
        if J is None:
            derived = [[ufl.derivative(Fi, uj) for uj in self.u] for Fi in F_list]
            J_blocks = [[None if (Jij.empty() if hasattr(Jij, "empty") else False) else Jij for Jij in row]
                        for row in derived]
        else:
            J_blocks = J
        self.comm = self.u[0].function_space.mesh.comm
        fco = form_compiler_options or {}
        jo = {**JIT_OPTIONS, **(jit_options or {})}
        self.F = cast(list[dolfinx.fem.Form], dolfinx.fem.form(F_list, form_compiler_options=fco, jit_options=jo))
        self.J = cast(list[list[dolfinx.fem.Form]],
                      dolfinx.fem.form(J_blocks, form_compiler_options=fco,  # type: ignore[arg-type]  # None blocks are allowed
                                       jit_options=jo))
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
        #: The lagged rows' finite element entries of this solve's first Jacobian (see :meth:`_capture_rows`).
        self._lag_store: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.lagged_reuses = 0  # Jacobians that reused them (diagnostics)
        self._index_sets: list[PETSc.IS] | None = None  # dolfinx's block index sets (for assembling some rows only)
        self._pattern_versions: tuple[int, ...] | None = None
        self._extended: ExtendedPattern | None = None
        self.pattern_updates = 0  # in-place pattern extensions (diagnostics)
        self.cycle_breaks = 0  # halved updates (SolverOptions.break_cycles)
        self.limited_updates = 0  # updates scaled down by update_limiter
        #: Unknowns held at their current values (:meth:`freeze`).
        self.frozen: frozenset[int] = frozenset()
        self._frozen_rows = np.zeros(0, dtype=np.int32)  # their owned rows, local positions
        self._fnorms: list[float] = []
        self._callback_error: Exception | None = None
        self.A: PETSc.Mat | None = None
        self._single_form: dolfinx.fem.Form | None = None  # the Jacobian form of a BAIJ matrix
        self._nonzero: NonzeroCopy | None = None
        if self.options.factor_nonzeros_only:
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
        settings = snes_settings(o, parallel=self.comm.size > 1)
        for k, v in settings.items():
            opts.setValue(f"{p}{k}", v)
        self.snes.setFromOptions()
        # MUMPS reads its controls from the options database at every symbolic factorization (the
        # first one comes after this, and a pattern change resets the PC), so they stay there until
        # destroy(); the rest was consumed by setFromOptions.
        self._kept_options = [f"{p}{k}" for k in settings if k.startswith("mat_mumps_")]
        for k in settings:
            if f"{p}{k}" not in self._kept_options:
                opts.delValue(f"{p}{k}")
        self.snes.setFunction(self._residual_cb, self.b)
        cap = float(o.max_update_norm)

        def _precheck(_x: PETSc.Vec, y: PETSc.Vec) -> None:
            if self.frozen:
                with y as a:  # type: ignore[attr-defined]  # petsc4py's stubs omit Vec's context manager
                    a[self._frozen_rows] = 0.0
            if o.max_update_norm > 0 or o.break_cycles or self.update_limiter is not None:
                f = self._fnorms
                if o.break_cycles and len(f) >= 3 and any(abs(f[-1] - f[-k]) <= 0.05 * f[-1]
                                                           for k in range(3, min(len(f), 4) + 1)):
                    y.scale(0.5)  # a 2- or 3-cycle: this update would return to an earlier iterate
                    self.cycle_breaks += 1
                ny = float(y.norm())  # type: ignore[arg-type]  # a 2-norm is one float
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
            self.snes.setConvergenceTest(self._convergence_test)  # type: ignore[arg-type]  # stubs: reasons are int
        self.snes.setConvergenceHistory(reset=True)

    def _convergence_test(self, snes: PETSc.SNES, it: int, norms: tuple[float, float, float]) -> int:
        """PETSc's default test (atol, rtol, stol, max_it, NaN, divergence) plus ``update_atol``."""
        R = PETSc.SNES.ConvergedReason
        o = self.options
        xnorm, ynorm, fnorm = (float(v) for v in norms)
        if it == 0:
            self._fnorm0 = fnorm
            self._fnorms = []
        self._fnorms.append(fnorm)
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN  # type: ignore[attr-defined]  # missing from petsc4py's stubs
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
        versions = tuple(getattr(c, "pattern_version", 0) for c in self.contributions)
        changed = self.A is None or versions != self._pattern_versions
        if not self.comm.allreduce(changed, op=MPI.LOR):
            return
        if self.A is not None and self._extended is not None and self.options.matrix_type == "aij":
            added = self._pattern_growth(versions)
            if self.comm.allreduce(added is not None, op=MPI.LAND):
                self._pattern_versions = versions
                assert added is not None  # (collectively True above)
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
            single = self._single_form = self.J[0][0]
            self.A = dolfinx.fem.petsc.create_matrix(single, kind="baij")
            self.A.setOptionsPrefix(f"{self.prefix}A_")
            self.snes.setJacobian(self._jacobian_cb, self.A, self.A)
            return
        if has_extra or self._extended is not None:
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

    def _pattern_growth(self, versions: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The pairs the contributions' patterns gained since the matrix was built, or ``None`` if one cannot say."""
        assert self._pattern_versions is not None  # set with the matrix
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
        self.pattern_updates += 1
        if not grown:
            self._lag_store = None
        if self._nonzero is not None:
            # the factorized copy keeps its own pattern: it is mapped onto the new one, and the
            # preconditioner is reset only when the copy's pattern changes (``_jacobian_cb``)
            self._nonzero.invalidate()
        else:
            self.snes.getKSP().getPC().reset()

    # -- callbacks ---------------------------------------------------------------
    def _assign(self, x: PETSc.Vec) -> None:
        dolfinx.la.petsc._ghost_update(x, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)  # type: ignore[arg-type]  # stubs: enums are int
        dolfinx.fem.petsc.assign(x, self.u)  # type: ignore[arg-type]  # singledispatch: (Vec, Functions) copies into u
        for c in self.contributions:
            c.prepare()

    def _residual_cb(self, _snes: PETSc.SNES, x: PETSc.Vec, b: PETSc.Vec) -> None:
        try:
            self._residual(x, b)
        except Exception as exc:  # PETSc would turn it into an anonymous error 101
            self._callback_error = exc
            raise

    def _jacobian_cb(self, _snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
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
        dolfinx.fem.petsc.assemble_vector(b, self.F)  # type: ignore[arg-type]  # singledispatch: into b
        spaces1 = cast(list[dolfinx.fem.FunctionSpace | None], dolfinx.fem.extract_function_spaces(self.J, 1))
        bcs1 = dolfinx.fem.bcs_by_block(spaces1, self.bcs)
        dolfinx.fem.petsc.apply_lifting(b, self.J, bcs=bcs1, x0=x, alpha=-1.0)  # type: ignore[arg-type]  # block x0
        dolfinx.la.petsc._ghost_update(b, PETSc.InsertMode.ADD, PETSc.ScatterMode.REVERSE)  # type: ignore[arg-type]  # stubs: enums are int
        for c in self.contributions:
            c.add_residual(b)
        spaces0 = cast(list[dolfinx.fem.FunctionSpace | None], dolfinx.fem.extract_function_spaces(self.F))
        bcs0 = dolfinx.fem.bcs_by_block(spaces0, self.bcs)
        dolfinx.fem.petsc.set_bc(b, bcs0, x0=x, alpha=-1.0)
        if self.frozen:
            with b as a:  # type: ignore[attr-defined]  # petsc4py's stubs omit Vec's context manager
                a[self._frozen_rows] = 0.0
        dolfinx.la.petsc._ghost_update(b, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)  # type: ignore[arg-type]  # stubs: enums are int
        self._timers["res"] += time.perf_counter() - t0

    def _jacobian(self, x: PETSc.Vec, A: PETSc.Mat) -> None:
        t0 = time.perf_counter()
        self._assign(x)
        self._ensure_matrix()
        A.zeroEntries()
        frozen = self.frozen
        lagged = tuple(k for k in self._lagged if k not in frozen)
        if self._single_form is not None:
            dolfinx.fem.petsc.assemble_matrix(A, self._single_form, self.bcs, diag=1.0)  # type: ignore[arg-type, misc]  # singledispatch: into A
        elif lagged and self._lag_store is not None:
            self._assemble_rows_except(A, set(lagged) | frozen)
            ptr, cols, vals, rows = self._lag_store
            A.setValuesIJV(ptr, cols, vals, rowmap=rows, addv=PETSc.InsertMode.ADD_VALUES)  # type: ignore[arg-type]  # stubs: arrays, enums
            self.lagged_reuses += 1
        else:
            if frozen:
                self._assemble_rows_except(A, frozen)
            else:
                dolfinx.fem.petsc.assemble_matrix(A, self.J, self.bcs, diag=1.0)  # type: ignore[arg-type, misc]  # singledispatch: into A
            if lagged:
                A.assemble()
                self._lag_store = self._capture_rows(A, lagged)
        if self.contributions:
            A.assemble(PETSc.Mat.AssemblyType.FLUSH)  # type: ignore[arg-type]  # stubs: enums are int
            for c in self.contributions:
                c.add_jacobian(A)
        A.assemble()
        if frozen:  # identity rows, also where contributions added entries (the pattern stays)
            A.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)  # type: ignore[arg-type]  # stubs: enums are int
            A.zeroRows((self._frozen_rows + A.getOwnershipRange()[0]).astype(PETSc.IntType), diag=1.0)  # type: ignore[arg-type]  # stubs: arrays
        self._timers["jac"] += time.perf_counter() - t0

    def _capture_rows(self, A: PETSc.Mat, blocks: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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

    def _assemble_rows_except(self, A: PETSc.Mat, skip: set[int] | frozenset[int]) -> None:
        """``assemble_matrix(A, J, bcs, diag=1)`` of dolfinx's blocked layout without the rows of ``skip``."""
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
        A.assemble(PETSc.Mat.AssemblyType.FLUSH)  # type: ignore[arg-type]  # stubs: enums are int
        for i, row in enumerate(self.J):
            a = row[i]
            if i in skip or a is None or a.function_spaces[0] is not a.function_spaces[1]:
                continue
            sub = A.getLocalSubMatrix(iss[i], iss[i])
            _cpp.fem.petsc.insert_diagonal(sub, a.function_spaces[0], bcs, 1.0)
            A.restoreLocalSubMatrix(iss[i], iss[i], sub)
        A.assemble(PETSc.Mat.AssemblyType.FLUSH)  # type: ignore[arg-type]  # (the diagonal was inserted, the caller adds)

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
        chosen = frozenset(int(k) for k in blocks)
        if any(k < 0 or k >= len(self.u) for k in chosen):
            raise InputError(f"freeze: unknowns {sorted(chosen)} outside the {len(self.u)} of this solver")
        if chosen and len(chosen) == len(self.u):
            raise InputError("freeze: at least one unknown must stay free")
        if chosen == self.frozen:
            return
        self.frozen = chosen
        rows = [self.layout.local_index[k][:self._n_owned(k)] for k in sorted(chosen)]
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
            get_logger("solver").warning(f"SNES raised PETSc error {exc.ierr}; counted as divergence")  # type: ignore[attr-defined]  # missing from the stubs
            reason = int(PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE)
        else:
            reason = int(self.snes.getConvergedReason())  # type: ignore[call-overload]  # stubs: an int at run time
        total = time.perf_counter() - t0
        dolfinx.la.petsc._ghost_update(self.x, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)  # type: ignore[arg-type]  # stubs: enums are int
        dolfinx.fem.petsc.assign(self.x, self.u)  # type: ignore[arg-type]  # singledispatch: (Vec, Functions) copies into u
        hist, lits = self.snes.getConvergenceHistory()
        norms = [float(h) for h in hist]
        if any(not np.isfinite(r) for r in norms):
            reason = min(reason, int(PETSc.SNES.ConvergedReason.DIVERGED_FNORM_NAN))  # type: ignore[attr-defined]  # missing from the stubs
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
        return float(self.b.norm())  # type: ignore[arg-type]  # a 2-norm is one float

    def assemble_jacobian(self) -> PETSc.Mat:
        """Assemble and return the Jacobian at the current unknowns."""
        self._ensure_matrix()
        assert self.A is not None  # made by _ensure_matrix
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
                opts.delValue(k)
        self._kept_options = []

    def __del__(self) -> None:
        try:
            self.destroy()
        except Exception:
            pass


Callback = Callable[[], None]
