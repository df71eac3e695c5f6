"""Options and reports of :class:`~contour_fenicsx.solvers.NonlinearSolver`, and the PETSc settings they map to.

:class:`SolverOptions` holds the Newton tolerances, the safeguards for
non-smooth (contact) problems and the linear solver; :func:`snes_settings`
turns them into the PETSc options of a solver's prefix. :class:`SolveReport`
is what every solve returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from contour_fenicsx.errors import InputError

#: Seconds a process waits for another one compiling the same form (dolfinx waits 10 s, then fails when two
#: runs start together on an empty JIT cache). Every form of the package compiles with it (:data:`JIT_WAIT`).
JIT_TIMEOUT_S = 900
#: ``jit_options`` of the package's auxiliary forms (energies, masses): dolfinx's flags, the longer wait.
JIT_WAIT = {"timeout": JIT_TIMEOUT_S}
#: ``jit_options`` of the residual and Jacobian kernels (``jit_options`` of the solver may replace them):
#: ``-O3`` instead of dolfinx's ``-O2``, no ``-march`` (the cached kernels stay portable, and without FMA
#: contraction the results are the same to the bit).
JIT_OPTIONS = {"cffi_extra_compile_args": ["-O3", "-g0"], **JIT_WAIT}

#: MUMPS controls of every factorization here: null-pivot detection (ICNTL(24)), a workspace 200 %
#: above MUMPS's estimate (ICNTL(14)), which parallel factorizations with delayed pivots can exceed, and
#: METIS ordering (ICNTL(7) = 5), unless ``SolverOptions.mumps_ordering`` says otherwise.
MUMPS_ICNTL = {24: 1, 14: 200, 7: 5}
#: MUMPS's fill-reducing orderings (ICNTL(7)) by name; ``auto`` lets MUMPS choose.
MUMPS_ORDERINGS = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "qamd": 6, "auto": 7}


@dataclass(frozen=True)
class SolverOptions:
    """Options of :class:`~contour_fenicsx.solvers.NonlinearSolver`.

    The defaults are plain Newton with a direct solver. The safeguards
    (``update_atol``, ``stagnation_atol``, ``break_cycles``,
    ``extra_iterations``) are for stiff or non-smooth problems: slender beams
    reach a residual round-off floor far above ``rtol`` of a small step, and
    with many contacts Newton can cycle between contact states that no step
    size separates. The report says which test ended a solve.

    Attributes:
        linear_solver: ``"lu"`` (PETSc's LU in serial, MUMPS in parallel), ``"mumps"``, ``"superlu_dist"`` or ``"gmres"``.
        ordering: Fill-reducing ordering for PETSc's LU (``rcm``, ``nd``, ...).
        max_iterations: Newton iterations before the solve counts as failed.
        atol: Absolute tolerance on the residual 2-norm (the problem's force units); scale it to the load level.
        rtol: Tolerance relative to the residual at the first iterate.
        stol: Tolerance on the relative Newton update (0 disables it).
        line_search: SNES line search type.
        max_update_norm: If > 0, Newton updates are scaled down to at most this 2-norm.
        update_atol: If > 0, an iterate whose update 2-norm is below this (the unknowns' units) counts as converged.
        stagnation_atol: If > 0, an iterate (third on) below this residual and not below half the smallest before it
            counts as converged (Newton cycling between contact states).
        break_cycles: Halve the next update when a residual is within 5 % of the one two or three iterations before.
        divergence_tolerance: If > 0, stop as diverged once the residual exceeds this multiple of the first one.
        extra_iterations: Up to this many iterations beyond ``max_iterations`` while the solve still converges
            (residual below ``extra_progress`` times the one four iterations before); 0: off.
        extra_progress: See ``extra_iterations``.
        factor_nonzeros_only: Factorize a copy of the Jacobian without its explicit zeros
            (:class:`~contour_fenicsx.solvers.sparsity.NonzeroCopy`); for contact patterns, no effect without them.
        lagged_blocks: Unknowns whose Jacobian rows are assembled once per solve and reused (modified Newton on
            those rows; the residual stays exact). Needs ``matrix_type="aij"``.
        mumps_ordering: MUMPS's fill-reducing ordering (ICNTL(7)), one of ``amd amf scotch pord metis qamd auto``;
            METIS gives the sparsest factors but the costliest analysis, redone whenever the factorized pattern changes.
        matrix_type: ``"aij"`` or ``"baij"`` (blocked by the space's block size; one unknown, no contributions).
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
    lagged_blocks: tuple[int, ...] = ()
    mumps_ordering: str = "metis"
    matrix_type: str = "aij"
    petsc_options: dict[str, Any] = field(default_factory=dict)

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


def snes_settings(o: SolverOptions, *, parallel: bool) -> dict[str, Any]:
    """The PETSc options (without prefix) of a Newton solver with these options.

    Args:
        o: The options.
        parallel: Whether the solver's communicator has more than one rank (LU then means MUMPS).

    Returns:
        Option names and values, ``petsc_options`` last (they override the rest).
    """
    settings: dict[str, Any] = {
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
    return settings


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
        time_residual_s: Time spent assembling residuals.
        time_jacobian_s: Time spent assembling Jacobians.
        time_linear_s: Time spent in linear solves.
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
