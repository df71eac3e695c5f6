"""Rigid transforms of points and directions (placing the device in an anatomy)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from contour_fenicsx.errors import InputError


@dataclass(frozen=True)
class RigidTransform:
    """``x -> rotation @ x + translation`` (rotation proper orthogonal; mm)."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float).reshape(3, 3)
        t = np.asarray(self.translation, dtype=float).reshape(3)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError("rotation must be a proper orthogonal 3x3 matrix")
        if not np.all(np.isfinite(t)):
            raise InputError("translation must be finite")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def about_axis(cls, axis: npt.ArrayLike, angle_rad: float, *,
                   centre: npt.ArrayLike = (0.0, 0.0, 0.0)) -> RigidTransform:
        """Rotation by ``angle_rad`` (right-handed) about the line through ``centre`` along ``axis``."""
        k = np.asarray(axis, dtype=float)
        nk = float(np.linalg.norm(k))
        if not nk > 0:
            raise InputError("rotation axis must be a non-zero vector")
        k = k / nk
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        R = np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * K @ K
        c = np.asarray(centre, dtype=float)
        return cls(R, c - R @ c)

    @classmethod
    def aligning(cls, source: npt.ArrayLike, target: npt.ArrayLike, *,
                 translation: npt.ArrayLike = (0.0, 0.0, 0.0)) -> RigidTransform:
        """The shortest rotation taking direction ``source`` to ``target``, then ``translation``."""
        a = np.asarray(source, dtype=float)
        b = np.asarray(target, dtype=float)
        if not (np.linalg.norm(a) > 0 and np.linalg.norm(b) > 0):
            raise InputError("aligning: directions must be non-zero vectors")
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        v, c = np.cross(a, b), float(np.dot(a, b))
        if np.linalg.norm(v) < 1e-12:
            if c > 0:
                R = np.eye(3)
            else:  # opposite directions: half turn about any axis normal to a
                p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
                R = cls.about_axis(p, math.pi).rotation
        else:
            R = cls.about_axis(v, math.atan2(float(np.linalg.norm(v)), c)).rotation
        return cls(R, np.asarray(translation, dtype=float))

    def then(self, other: RigidTransform) -> RigidTransform:
        """The transform that applies ``self`` first, then ``other``."""
        return RigidTransform(other.rotation @ self.rotation, other.rotation @ self.translation + other.translation)

    def apply(self, points: npt.ArrayLike) -> np.ndarray:
        """Transform points, shape ``(..., 3)``."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def apply_vectors(self, vectors: npt.ArrayLike) -> np.ndarray:
        """Rotate direction vectors (no translation), shape ``(..., 3)``."""
        return np.asarray(vectors, dtype=float) @ self.rotation.T

