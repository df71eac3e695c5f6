"""Finite rotations as pure UFL expressions.

A rotation vector ``theta`` (angle ``|theta|`` about ``theta/|theta|``) maps to
the rotation tensor by Rodrigues' formula

    R(theta) = I + a Theta + b Theta^2,          Theta = skew(theta),

and its *spatial tangent operator* ``T`` relates a variation or a rate of the
rotation vector to the spatial spin, ``dR R^T = skew(T dtheta)``, while the
material spin is ``R^T dR = skew(T^T dtheta)``:

    T(theta) = I + b Theta + c Theta^2,

with ``a = sin|theta|/|theta|``, ``b = (1 - cos|theta|)/|theta|^2`` and
``c = (1 - a)/|theta|^2``. The three coefficients are written as functions of
``x = theta . theta`` (no square root at zero); below ``x = X_SWITCH`` they are
evaluated by their Taylor series (exact to double precision there), above it
by the closed forms, evaluated at an argument clamped to ``>= X_SWITCH`` so
that neither branch divides by zero. Derivatives of any order (the Jacobian
of a beam needs third derivatives of ``R``) stay accurate on both sides: the
switch sits at ``|theta| = 0.5``, far from where the closed forms lose digits
to cancellation.

These functions are meant for *incremental* rotations, ``|theta| < pi``;
large total rotations are accumulated multiplicatively outside (see
:mod:`contour_fenicsx.forms.beam`), which keeps every formula here away from
the singularity of ``T`` at ``|theta| = 2 pi``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import ufl
from ufl.core.expr import Expr

#: Below this value of ``theta . theta`` the Taylor series are used.
X_SWITCH = 0.25

# Taylor coefficients in x = |theta|^2; 8 terms make the truncation error
# < 1e-17 at x = X_SWITCH for all three series.
_N_TERMS = 8
_A_SERIES = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(_N_TERMS))
_B_SERIES = tuple((-1) ** k / math.factorial(2 * k + 2) for k in range(_N_TERMS))
_C_SERIES = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(_N_TERMS))


def _horner(coeffs: Sequence[float], x: Expr) -> Expr | float:
    out = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        out = c + x * out
    return out


def skew(v: Expr) -> Expr:
    """The 3x3 skew tensor ``skew(v) w = v x w`` (UFL)."""
    return ufl.as_matrix([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def axial(A: Expr) -> Expr:
    """The axial vector of the skew part of a 3x3 tensor: ``axial(skew(v)) = v`` (UFL)."""
    return ufl.as_vector([(A[2, 1] - A[1, 2]) / 2, (A[0, 2] - A[2, 0]) / 2, (A[1, 0] - A[0, 1]) / 2])


def rodrigues_coefficients(theta: Expr) -> tuple[Expr, Expr, Expr]:
    """``(a, b, c)`` of Rodrigues' formula and the tangent operator (UFL scalars).

    ``a = sin t / t``, ``b = (1 - cos t) / t^2``, ``c = (t - sin t) / t^3`` with
    ``t = |theta|``, evaluated safely for any ``theta`` including zero.
    """
    x = ufl.dot(theta, theta)
    small = ufl.lt(x, X_SWITCH)
    xs = ufl.conditional(small, X_SWITCH, x)  # closed forms never see x < X_SWITCH
    t = ufl.sqrt(xs)
    a_exact = ufl.sin(t) / t
    b_exact = (1 - ufl.cos(t)) / xs
    c_exact = (1 - a_exact) / xs
    a = ufl.conditional(small, _horner(_A_SERIES, x), a_exact)
    b = ufl.conditional(small, _horner(_B_SERIES, x), b_exact)
    c = ufl.conditional(small, _horner(_C_SERIES, x), c_exact)
    return a, b, c


def rotation_matrix(theta: Expr) -> Expr:
    """Rodrigues' rotation tensor ``R(theta) = exp(skew(theta))`` (UFL)."""
    a, b, _ = rodrigues_coefficients(theta)
    W = skew(theta)
    return ufl.Identity(3) + a * W + b * W * W


def tangent_operator(theta: Expr) -> Expr:
    """Spatial tangent operator ``T(theta)`` with ``dR R^T = skew(T dtheta)`` (UFL).

    Its transpose gives the material spin, ``R^T dR = skew(T^T dtheta)``; for a
    rotation field ``R(theta(s))`` the material curvature is ``T^T theta'``.
    """
    _, b, c = rodrigues_coefficients(theta)
    W = skew(theta)
    return ufl.Identity(3) + b * W + c * W * W


__all__ = ["X_SWITCH", "axial", "rodrigues_coefficients", "rotation_matrix", "skew", "tangent_operator"]
