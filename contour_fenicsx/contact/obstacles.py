"""Rigid analytic contact surfaces: planes, cylinders, the catheter lumen.

Each obstacle gives the signed distance of a point (positive on the free
side), its normal and the normal's gradient in closed form; the wires touch it
with Gauss points along their segments, gap ``g = phi(x) - r_wire``.
Obstacles move rigidly (and the catheter changes radius): their surface
material points carry the translation since the last committed state, which
enters the friction slip. Set the new state before each step; the engine
commits it with its own history.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from contour_fenicsx.contact import _kernels as K
from contour_fenicsx.contact.laws import WIRE_CATHETER, WIRE_RIGID
from contour_fenicsx.errors import InputError


def _vec3(name: str, v: Sequence[float]) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be 3 finite numbers (mm), got {v!r}")
    return a


def _unit(name: str, v: Sequence[float]) -> np.ndarray:
    a = _vec3(name, v)
    n = np.linalg.norm(a)
    if n == 0:
        raise InputError(f"{name} must be a nonzero vector")
    return a / n


def _positive(name: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise InputError(f"{name} must be a positive number (mm), got {v!r}")
    return float(v)


class Obstacle:
    """Base class: a rigid surface with a committed state for friction.

    Attributes:
        pair_type: Name of the contact law used against this obstacle.
        name: Label in outputs.
    """

    kind: int = -1

    def __init__(self, *, pair_type: str, name: str) -> None:
        self.pair_type = str(pair_type)
        self.name = str(name)
        self._committed_origin = self._origin().copy()

    def _origin(self) -> np.ndarray:
        raise NotImplementedError

    def parameters(self) -> np.ndarray:
        """Parameter array of the kernels (see ``_closest._obstacle_field``)."""
        raise NotImplementedError

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance of ``points`` (n, 3) to the surface (positive on the free side) and the normal.

        For the catheter: positive inside the lumen (and outside the tube),
        negative inside the tube wall; points beyond the tip get their distance
        to the rounded tip. Use it to decide which wire points are still in
        the catheter (e.g. to switch their wire-wall contact on).
        """
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        return K.obstacle_distances(self.kind, self.parameters(), pts)

    def inside_lumen(self, points: np.ndarray) -> np.ndarray:
        """Points on the free side (phi > 0). For the catheter: in the lumen, before the tip."""
        phi, _ = self.signed_distance(points)
        return phi > 0

    def shift_since_commit(self) -> np.ndarray:
        """Rigid translation of the surface since the committed state (mm)."""
        return self._origin() - self._committed_origin

    def commit(self) -> None:
        """Make the current position the committed one (called by the engine)."""
        self._committed_origin = self._origin().copy()

    def snapshot(self) -> dict:
        """Everything needed to restore the obstacle."""
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(self).items()}

    def restore(self, snap: dict) -> None:
        """Restore a :meth:`snapshot`."""
        for k, v in snap.items():
            setattr(self, k, v.copy() if isinstance(v, np.ndarray) else v)

    def describe(self) -> dict:
        """JSON-friendly description."""
        return {"name": self.name, "pair_type": self.pair_type, "kind": type(self).__name__}


class Plane(Obstacle):
    """The half-space ``(x - point) . normal < 0`` is solid; wires stay on the normal's side.

    Args:
        point: A point of the plane (mm).
        normal: Normal pointing to the free side.
        pair_type: Contact law name (default ``"wire-rigid"``).
    """

    kind = K.OBST_PLANE

    def __init__(self, point: Sequence[float], normal: Sequence[float], *, pair_type: str = WIRE_RIGID,
                 name: str = "plane") -> None:
        self.point = _vec3("Plane point", point)
        self.normal = _unit("Plane normal", normal)
        super().__init__(pair_type=pair_type, name=name)

    def _origin(self) -> np.ndarray:
        return self.point

    def move_to(self, point: Sequence[float]) -> None:
        """Translate the plane so that it passes through ``point``."""
        self.point = _vec3("Plane point", point)

    def parameters(self) -> np.ndarray:
        """Kernel parameters: point, unit normal."""
        return np.concatenate([self.point, self.normal, np.zeros(6)])


class Cylinder(Obstacle):
    """A solid circular cylinder (infinitely long); wires stay outside (e.g. capstan).

    Args:
        axis_point: A point on the axis (mm).
        axis_direction: Axis direction.
        radius_mm: Radius.
    """

    kind = K.OBST_CYLINDER_OUTSIDE

    def __init__(self, axis_point: Sequence[float], axis_direction: Sequence[float], radius_mm: float, *,
                 pair_type: str = WIRE_RIGID, name: str = "cylinder") -> None:
        self.axis_point = _vec3("Cylinder axis_point", axis_point)
        self.axis_direction = _unit("Cylinder axis_direction", axis_direction)
        self.radius_mm = _positive("Cylinder radius_mm", radius_mm)
        super().__init__(pair_type=pair_type, name=name)

    def _origin(self) -> np.ndarray:
        return self.axis_point

    def parameters(self) -> np.ndarray:
        """Kernel parameters: axis point, unit axis, radius."""
        return np.concatenate([self.axis_point, self.axis_direction, [self.radius_mm, 0.0, 0.0], np.zeros(3)])


class CatheterLumen(Obstacle):
    """The microcatheter: a rigid tube whose lumen holds the crimped braid.

    The tube has inner radius ``radius_mm`` and wall thickness
    ``wall_thickness_mm``; it extends from the tip (axial coordinate
    ``tip_mm`` along ``axis_direction``, measured from ``axis_point``) back to
    -infinity, and its tip is rounded (a half torus of radius half the wall
    thickness), so the gap is C1 where a wire leaves the lumen and bends over
    the tip. Wires inside the lumen (and outside the tube) are pushed out of the
    tube wall; beyond the tip the lumen is open.

    Time dependence: set :attr:`radius_mm` (crimping shrinks it) and
    :attr:`tip_mm` (sheath retraction moves the tip back) before each step,
    or call :meth:`set_state`. The tip motion is a rigid axial translation of
    the tube, which the friction slip sees; the radius change is normal motion.

    Args:
        axis_point: Origin of the axial coordinate on the axis (mm).
        axis_direction: Axis direction; the device leaves through the tip
            towards +direction.
        radius_mm: Inner (lumen) radius (0.021" catheter: 0.267 mm).
        tip_mm: Axial position of the tip.
        wall_thickness_mm: Tube wall thickness.
    """

    kind = K.OBST_CATHETER

    def __init__(self, axis_point: Sequence[float], axis_direction: Sequence[float], radius_mm: float,
                 tip_mm: float, *, wall_thickness_mm: float = 0.1, pair_type: str = WIRE_CATHETER,
                 name: str = "catheter") -> None:
        self.axis_point = _vec3("CatheterLumen axis_point", axis_point)
        self.axis_direction = _unit("CatheterLumen axis_direction", axis_direction)
        self.wall_thickness_mm = _positive("CatheterLumen wall_thickness_mm", wall_thickness_mm)
        self.radius_mm = _positive("CatheterLumen radius_mm", radius_mm)
        if not math.isfinite(tip_mm):
            raise InputError(f"CatheterLumen tip_mm must be finite, got {tip_mm!r}")
        self.tip_mm = float(tip_mm)
        super().__init__(pair_type=pair_type, name=name)

    def _origin(self) -> np.ndarray:
        return self.axis_point + self.tip_mm * self.axis_direction

    def set_state(self, *, radius_mm: float | None = None, tip_mm: float | None = None) -> None:
        """New lumen radius and/or tip position (for the next step)."""
        if radius_mm is not None:
            self.radius_mm = _positive("CatheterLumen radius_mm", radius_mm)
        if tip_mm is not None:
            if not math.isfinite(tip_mm):
                raise InputError(f"CatheterLumen tip_mm must be finite, got {tip_mm!r}")
            self.tip_mm = float(tip_mm)

    def parameters(self) -> np.ndarray:
        """Kernel parameters: axis point, unit axis, inner radius, tip position, lip radius."""
        return np.concatenate([self.axis_point, self.axis_direction,
                               [self.radius_mm, self.tip_mm, 0.5 * self.wall_thickness_mm], np.zeros(3)])

    def inside_lumen(self, points: np.ndarray) -> np.ndarray:
        """Points inside the lumen proper: within the inner radius and proximal of the tip."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        w = pts - self.axis_point
        z = w @ self.axis_direction
        rho = np.linalg.norm(w - z[:, None] * self.axis_direction, axis=1)
        return (z <= self.tip_mm) & (rho < self.radius_mm)

    def describe(self) -> dict:
        """JSON-friendly description with the radius, tip and wall thickness."""
        d = super().describe()
        d.update(radius_mm=self.radius_mm, tip_mm=self.tip_mm, wall_thickness_mm=self.wall_thickness_mm)
        return d
