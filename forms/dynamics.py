"""Newmark-beta time discretization as pure UFL expressions.

With displacement ``u`` at ``t_{n+1}`` the unknown and ``u_n, v_n, a_n`` the
committed state, Newmark's method gives

    a = (u - u_n - dt v_n) / (beta dt^2) - (1 - 2 beta) / (2 beta) a_n
    v = v_n + dt ((1 - gamma) a_n + gamma a)

``beta = 1/4, gamma = 1/2`` is the trapezoidal rule (no numerical damping);
``gamma > 1/2`` with ``beta = (gamma + 1/2)^2 / 4`` damps high frequencies.
The same expressions apply to rotation increments written as vectors
(``u - u_n`` replaced by the incremental rotation vector).
"""

from __future__ import annotations

from typing import Any

from ufl.core.expr import Expr

#: A UFL expression or a number (a time step, a Newmark parameter).
Scalar = Expr | float


def newmark_acceleration(increment: Expr, v_n: Expr, a_n: Expr, dt: Scalar, beta: float) -> Expr:
    """Acceleration at ``t_{n+1}`` from the increment ``u - u_n`` (UFL)."""
    return (increment - dt * v_n) / (beta * dt**2) - (1.0 - 2.0 * beta) / (2.0 * beta) * a_n


def newmark_velocity(a: Expr, v_n: Expr, a_n: Expr, dt: Scalar, gamma: float) -> Expr:
    """Velocity at ``t_{n+1}`` given the new acceleration ``a`` (UFL)."""
    return v_n + dt * ((1.0 - gamma) * a_n + gamma * a)


def newmark_update(increment: Any, v_n: Any, a_n: Any, dt: float, beta: float, gamma: float) -> tuple[Any, Any]:
    """Numpy (or UFL) version of both formulas: returns ``(v, a)``.

    Use it after a converged step to commit the new velocity and acceleration
    arrays from the increment array.
    """
    a = (increment - dt * v_n) / (beta * dt**2) - (1.0 - 2.0 * beta) / (2.0 * beta) * a_n
    v = v_n + dt * ((1.0 - gamma) * a_n + gamma * a)
    return v, a


def damped_newmark_parameters(rho_inf: float) -> tuple[float, float]:
    """(beta, gamma) of Newmark with high-frequency spectral radius ~ ``rho_inf``.

    ``rho_inf = 1`` is the trapezoidal rule; smaller values add algorithmic
    damping (``gamma = (3 - rho)/(2 (1 + rho))``, ``beta = (gamma + 1/2)^2 / 4``).
    """
    if not (0.0 <= rho_inf <= 1.0):
        raise ValueError(f"rho_inf must lie in [0, 1], got {rho_inf}")
    gamma = (3.0 - rho_inf) / (2.0 * (1.0 + rho_inf))
    beta = 0.25 * (gamma + 0.5) ** 2
    return beta, gamma


__all__ = ["damped_newmark_parameters", "newmark_acceleration", "newmark_update", "newmark_velocity"]
