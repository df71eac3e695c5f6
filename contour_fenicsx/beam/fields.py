"""Quadrature-point fields and their evaluation from UFL expressions (private helpers)."""

from __future__ import annotations

import basix.ufl
import dolfinx
import numpy as np
import ufl


class QuadratureField:
    """A dolfinx Function on a quadrature space, with ``(cells, points, *shape)`` array access.

    Args:
        mesh: The mesh.
        degree: Quadrature degree (must match the ``dx`` it is used with).
        shape: Value shape, e.g. ``(3,)`` or ``(3, 3)``.
        name: Function name.
    """

    def __init__(self, mesh: dolfinx.mesh.Mesh, degree: int, shape: tuple[int, ...], name: str) -> None:
        self.mesh = mesh
        self.degree = degree
        self.shape = tuple(shape)
        element = basix.ufl.quadrature_element(mesh.basix_cell(), value_shape=self.shape, degree=degree)
        self.V = dolfinx.fem.functionspace(mesh, element)
        self.function = dolfinx.fem.Function(self.V, name=name)
        tdim = mesh.topology.dim
        im = mesh.topology.index_map(tdim)
        self.cells = np.arange(im.size_local + im.num_ghosts, dtype=np.int32)
        self.dofs = np.asarray(self.V.dofmap.list)[: len(self.cells)]  # (cells, points)
        self.points = self.V.element.interpolation_points
        self.n_points = self.dofs.shape[1] if self.dofs.size else len(self.points)
        self.size = int(np.prod(self.shape))

    @property
    def values(self) -> np.ndarray:
        """A copy of the values, shape ``(cells, points, *shape)``."""
        arr = self.function.x.array.reshape(-1, self.size)
        return arr[self.dofs].reshape((len(self.cells), self.n_points) + self.shape).copy()

    def assign(self, values: np.ndarray | float) -> None:
        """Set all values from an array broadcastable to ``(cells, points, *shape)``."""
        vals = np.broadcast_to(np.asarray(values, dtype=float), (len(self.cells), self.n_points) + self.shape)
        arr = self.function.x.array.reshape(-1, self.size)
        arr[self.dofs] = vals.reshape(len(self.cells), self.n_points, self.size)

    def expression(self, expr) -> dolfinx.fem.Expression:
        """Compile ``expr`` for evaluation at this field's quadrature points."""
        return dolfinx.fem.Expression(expr, self.points)

    def evaluate(self, expression: dolfinx.fem.Expression) -> np.ndarray:
        """Evaluate a compiled expression on every local cell: ``(cells, points, *value_shape)``."""
        return expression.eval(self.mesh, self.cells)


def flatten(*exprs) -> ufl.core.expr.Expr:
    """Concatenate UFL scalars, vectors and tensors into one vector (row-major)."""
    comps = []
    for e in exprs:
        shape = e.ufl_shape
        if shape == ():
            comps.append(e)
        elif len(shape) == 1:
            comps.extend(e[i] for i in range(shape[0]))
        else:
            comps.extend(e[i, j] for i in range(shape[0]) for j in range(shape[1]))
    return ufl.as_vector(comps)
