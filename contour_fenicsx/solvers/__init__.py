"""Numerics: nonlinear solvers over one or several meshes, adaptive stepping.

Solvers take UFL forms and extra *contributions* (contact, point loads) as
inputs; they know nothing of beams, walls or braids.
"""

from contour_fenicsx.solvers.layout import BlockLayout
from contour_fenicsx.solvers.nonlinear import Contribution, NonlinearSolver
from contour_fenicsx.solvers.options import JIT_WAIT, SolveReport, SolverOptions
from contour_fenicsx.solvers.stepping import AdaptiveStepper, StepperOptions, StepRecord

__all__ = [
    "AdaptiveStepper",
    "BlockLayout",
    "JIT_WAIT",
    "Contribution",
    "NonlinearSolver",
    "SolveReport",
    "SolverOptions",
    "StepRecord",
    "StepperOptions",
]
