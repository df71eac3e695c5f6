"""Options and saved state of the wall model (:class:`WallOptions`, :class:`WallSnapshot`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contour_fenicsx.errors import InputError

_BENDINGS = ("hhj", "hinge", "none")

#: Value of the clamped edges in :attr:`~contour_fenicsx.wall.model.WallModel.boundary_tags` (other edges keep their input tag).
CLAMPED_MARKER = 2**30
_DIRECTIONS = ("outward", "normal", "against_normal")


@dataclass(frozen=True)
class WallOptions:
    """Discretization and boundary options of :class:`~contour_fenicsx.wall.model.WallModel`.

    Attributes:
        degree: Displacement degree: 1 (production; P1 on the vertices) or 2
            (comparison only; its triangles are not flat).
        bending: ``"hhj"`` (Kirchhoff-Love, HHJ moments; default),
            ``"hinge"`` (discrete-shell hinge energy; a non-convergent
            counter-example, degree 1 only) or ``"none"`` (membrane).
        incompressible: ``J = 1`` exactly (no thickness-stretch unknown, no
            ``D1``); for the analytic comparisons.
        clamped_tags: Facet tags of clamped edges (displacement and rotation
            fixed). ``None``: every facet tag ``>= OUTLET_BASE`` (the outlets).
            Other boundary edges are free.
        pressure_direction: Where a positive pressure pushes: ``"outward"``
            (away from the enclosed lumen, decided from the orientation of
            the cells), ``"normal"`` (along the cell normals) or
            ``"against_normal"``.
        rho_inf: High-frequency spectral radius of the Newmark scheme
            (1: trapezoidal rule).
        lumped_mass: Vertex-quadrature (lumped) mass instead of consistent.
        linear_solver: Of the built-in solver (``"mumps"``: the mixed
            system is indefinite, so a pivoting LU is the default).
        check_mesh: Run the topology and ghosting checks (always keep on
            for user meshes).
    """

    degree: int = 1
    bending: str = "hhj"
    incompressible: bool = False
    clamped_tags: tuple[int, ...] | None = None
    pressure_direction: str = "outward"
    rho_inf: float = 1.0
    lumped_mass: bool = False
    linear_solver: str = "mumps"
    check_mesh: bool = True

    def __post_init__(self) -> None:
        if self.degree not in (1, 2):
            raise InputError(f"WallOptions.degree must be 1 or 2, got {self.degree!r}")
        if self.bending not in _BENDINGS:
            raise InputError(f"WallOptions.bending must be one of {_BENDINGS}, got {self.bending!r}")
        if self.bending == "hinge" and self.degree != 1:
            raise InputError("WallOptions: the hinge bending is defined for degree 1 only")
        if self.pressure_direction not in _DIRECTIONS:
            raise InputError(
                f"WallOptions.pressure_direction must be one of {_DIRECTIONS}, got {self.pressure_direction!r}")
        if not 0.0 <= self.rho_inf <= 1.0:
            raise InputError(f"WallOptions.rho_inf must lie in [0, 1], got {self.rho_inf!r}")


@dataclass
class WallSnapshot:
    """State saved by :meth:`~contour_fenicsx.wall.model.WallModel.snapshot`."""

    U: np.ndarray
    lambda3: np.ndarray | None
    U_n: np.ndarray
    lambda3_n: np.ndarray | None
    v_n: np.ndarray
    a_n: np.ndarray
    pressure: float
    time: float
    mode: str


__all__ = ["CLAMPED_MARKER", "WallOptions", "WallSnapshot"]
