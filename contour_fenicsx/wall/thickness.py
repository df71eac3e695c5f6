"""The condensed through-thickness stretch ``lambda3`` of the wall.

The nearly incompressible Yeoh shell is in plane stress: at every quadrature
point ``lambda3`` solves ``dW/dlambda3 = 0`` for the current displacement.
:func:`condense_thickness_stretch` does that locally (Newton, to round-off);
:class:`ThicknessUpdate` is the solver contribution that runs it before each
assembly of a Newton solve (see :meth:`~contour_fenicsx.wall.model.WallModel.contributions`).
"""

from __future__ import annotations

from collections.abc import Callable

import dolfinx
import numpy as np


def condense_thickness_stretch(mesh: dolfinx.mesh.Mesh, lambda3: dolfinx.fem.Function,
                               newton_terms: dolfinx.fem.Expression, *, max_iterations: int = 50,
                               tol: float = 1e-13) -> int:
    """Solve ``dW/dlambda3 = 0`` at every local quadrature point, in place in ``lambda3``.

    Newton from the current values (quadratic convergence; a step never more
    than halves ``lambda3``); NaN is left where it fails, so that the next
    residual reports divergence.

    Args:
        mesh: The wall mesh.
        lambda3: The stretch (quadrature space), updated in place.
        newton_terms: Expression of ``(dW/dlambda3, d^2W/dlambda3^2)`` at the
            quadrature points of ``lambda3``'s space.
        max_iterations: Newton iterations at most.
        tol: Relative step size that ends the iteration.

    Returns:
        The iterations used.
    """
    lam = lambda3.x.array
    cells = np.arange(mesh.topology.index_map(2).size_local + mesh.topology.index_map(2).num_ghosts,
                      dtype=np.int32)
    dofs = lambda3.function_space.dofmap.list[cells]
    for it in range(1, max_iterations + 1):
        vals = newton_terms.eval(mesh, cells).reshape(len(cells), -1, 2)
        f, df = vals[..., 0], vals[..., 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(df > 0, f / df, np.nan)
        cur = lam[dofs]
        new = np.maximum(cur - step, 0.5 * cur)
        lam[dofs] = new
        if not np.all(np.isfinite(new)):
            lam[dofs] = np.where(np.isfinite(new), new, np.nan)
            return it
        if np.max(np.abs(new - cur), initial=0.0) <= tol * max(1.0, float(np.max(np.abs(new), initial=1.0))):
            return it
    return max_iterations


class ThicknessUpdate:
    """Solver contribution that only refreshes the condensed thickness stretch.

    Args:
        update: Called with no arguments for each new iterate (the model's
            :meth:`~contour_fenicsx.wall.model.WallModel.update_thickness_stretch`).
    """

    pattern_version = 0

    def __init__(self, update: Callable[[], object]) -> None:
        self._update = update

    def setup(self, solver: object) -> None:
        """Nothing to set up."""

    def prepare(self) -> None:
        """Condense ``lambda3`` for the new iterate."""
        self._update()

    def add_residual(self, b: object) -> None:
        """Adds nothing."""

    def add_jacobian(self, A: object) -> None:
        """Adds nothing."""

    def sparsity(self) -> None:
        """No couplings."""
        return None
