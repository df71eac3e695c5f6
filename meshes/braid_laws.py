"""The parametric curves of the Contour braid (paper eqs. 1-5) and the braid's own treatments.

Geometry conventions (see ``docs/braid.md``):

* Units: mm, radians (angles in degrees only where a name says ``_deg``).
* The device centre is the origin and the device **axis is +y**: in eq. 3 the
  y component of the base centreline is ``r cos(theta)``.
* Every wire runs ``f = 0 .. 1``. ``theta(0) = theta(1) = 0``: both ends of a
  wire lie on the **proximal pole** ``+r(0) y = +R y`` (the hub, where the
  release acts); ``theta(1/2) = pi``: at ``f = 1/2`` the wire passes through
  the **distal pole** ``-r(1/2) y`` and turns back. ``f < 1/2`` is the
  outbound leg, ``f > 1/2`` the return leg.
* Wire ``k`` of layer ``l`` has index ``l * wires_per_layer + k``; layer 0 is
  the outer layer.

The laws of the paper are the small public functions :func:`polar_angle`,
:func:`azimuth` (eq. 1), :func:`radius` (eq. 2), :func:`base_centerline`
(eq. 3), :func:`unit_tangent` (eq. 4), :func:`weave_shift` and
:func:`weave_centerline` (eq. 5). The braid built from them
(:func:`contour_fenicsx.meshes.braid_wires.wire_points`) adds two documented
treatments, defined here:

* an over/under offset along the normal of the layer surface (the radial
  direction on a sphere), alternating in sign from one crossing to the next
  (:func:`over_under_offset`); eq. 5 alone lets crossing centrelines intersect;
* inside the distal pole zone the tangential weave shift of eq. 5 is faded to
  zero (:func:`distal_taper`): with a radius law symmetric about ``f = 1/2``
  (needed for both legs of a layer to lie on one surface) ``dc/df`` vanishes
  at the distal pole and ``t_i`` reverses there, so eq. 5 would tear each wire
  by twice the local shift.

Pure numpy; every function is vectorized over ``f`` (any broadcastable shape).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

TWO_PI = 2.0 * math.pi

#: Device axis (unit vector from the distal towards the proximal pole).
AXIS = np.array([0.0, 1.0, 0.0])

# --------------------------------------------------------------------------
# The laws of the paper (eqs. 1-5), vectorized over f (any broadcastable shape)
# --------------------------------------------------------------------------

def polar_angle(f: npt.ArrayLike) -> np.ndarray:
    """Polar angle from the +y axis, eq. 1: ``theta(f) = pi sin(pi f)`` (rad)."""
    return math.pi * np.sin(math.pi * np.asarray(f, dtype=float))


def polar_angle_derivative(f: npt.ArrayLike) -> np.ndarray:
    """``d theta / df = pi^2 cos(pi f)``."""
    return math.pi**2 * np.cos(math.pi * np.asarray(f, dtype=float))


def azimuth(f: npt.ArrayLike, *, phase: npt.ArrayLike) -> np.ndarray:
    """Azimuth about the axis, eq. 1: ``psi_i(f) = 2 pi f + phi_i`` (rad)."""
    return TWO_PI * np.asarray(f, dtype=float) + phase


def radius(f: npt.ArrayLike, *, R: float, A_r: float, W_r: float, p_r: float) -> np.ndarray:
    """Radial law, eq. 2: ``r(f) = R + sin(pi f) A_r sin(2 pi W_r f^p_r)`` (mm)."""
    f = np.asarray(f, dtype=float)
    return R + np.sin(math.pi * f) * A_r * np.sin(TWO_PI * W_r * f**p_r)


def radius_derivative(f: npt.ArrayLike, *, R: float, A_r: float, W_r: float, p_r: float) -> np.ndarray:
    """``dr/df`` of eq. 2 (the ``f^(p_r-1)`` factor is taken in its limit at f = 0)."""
    del R
    f = np.asarray(f, dtype=float)
    fp = f**p_r
    safe = np.where(f > 0.0, f, 1.0)
    # sin(pi f) f^(p_r - 1) -> 0 as f -> 0 for every p_r > 0
    second = np.where(f > 0.0, np.sin(math.pi * f) * p_r * safe ** (p_r - 1.0), 0.0)
    return A_r * (math.pi * np.cos(math.pi * f) * np.sin(TWO_PI * W_r * fp)
                  + TWO_PI * W_r * np.cos(TWO_PI * W_r * fp) * second)


def _direction(theta, psi):
    """Unit vector ``(sin t cos p, cos t, sin t sin p)`` (shape ``(..., 3)``)."""
    st = np.sin(theta)
    return np.stack(np.broadcast_arrays(st * np.cos(psi), np.cos(theta), st * np.sin(psi)), axis=-1)


def base_centerline(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                    p_r: float) -> np.ndarray:
    """Base centreline, eq. 3: ``c_i(f) = r(f) (sin th cos psi, cos th, sin th sin psi)``.

    Returns an array of shape ``broadcast(f, phase).shape + (3,)`` (mm).
    """
    r = radius(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    return r[..., None] * _direction(polar_angle(f), azimuth(f, phase=phase))


def _spherical_frame(f, *, phase, R: float, A_r: float, W_r: float, p_r: float):
    """r, dr/df, dtheta/df and the unit vectors u, e_theta, e_psi*sin(theta) at f."""
    th, ps = polar_angle(f), azimuth(f, phase=phase)
    r = radius(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    dr = radius_derivative(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ps), np.cos(ps)
    u = np.stack(np.broadcast_arrays(st * cp, ct, st * sp), axis=-1)
    e_th = np.stack(np.broadcast_arrays(ct * cp, -st, ct * sp), axis=-1)
    u_ps = np.stack(np.broadcast_arrays(-st * sp, np.zeros_like(st * sp), st * cp), axis=-1)
    return r, dr, polar_angle_derivative(f), u, e_th, u_ps


def base_centerline_derivative(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                               p_r: float) -> np.ndarray:
    """``dc_i/df`` of eq. 3 (analytic), shape ``(..., 3)``."""
    f = np.asarray(f, dtype=float)
    r, dr, dth, u, e_th, u_ps = _spherical_frame(f, phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    return dr[..., None] * u + r[..., None] * (dth[..., None] * e_th + TWO_PI * u_ps)


def unit_tangent(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                 p_r: float) -> np.ndarray:
    """Unit tangent, eq. 4: ``t_i = (dc_i/df) / |dc_i/df|``.

    Where ``dc/df`` vanishes (the distal pole ``f = 1/2`` when ``r`` is
    symmetric about 1/2, a cusp where the tangent reverses) the limit from
    ``f > 1/2`` is returned: the direction of ``d^2c/df^2``.
    """
    law = dict(R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    d = base_centerline_derivative(f, phase=phase, **law)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    scale = max(abs(R), 1e-300)
    small = n[..., 0] < 1e-9 * scale
    if np.any(small):
        h = 1e-6
        fa = np.broadcast_to(np.asarray(f, dtype=float), small.shape)
        dd = (base_centerline_derivative(fa + h, phase=phase, **law)
              - base_centerline_derivative(fa - h, phase=phase, **law)) / (2 * h)
        d = np.where(small[..., None], dd, d)
        n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / n


def weave_shift(f: npt.ArrayLike, *, phase: npt.ArrayLike, A_w: float, W_w: float, p_w: float) -> np.ndarray:
    """Signed tangential shift of eq. 5: ``[sin(pi f)]^p_w A_w sin(2 pi W_w f + phi_i)`` (mm)."""
    f = np.asarray(f, dtype=float)
    s = np.clip(np.sin(math.pi * f), 0.0, None)
    return s**p_w * A_w * np.sin(TWO_PI * W_w * f + phase)


def weave_centerline(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float, p_r: float,
                     A_w: float, W_w: float, p_w: float) -> np.ndarray:
    """Undeployed centreline of eq. 5: ``x_i = c_i + weave_shift * t_i`` (mm), exactly as written."""
    law = dict(R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    w = weave_shift(f, phase=phase, A_w=A_w, W_w=W_w, p_w=p_w)
    return base_centerline(f, phase=phase, **law) + w[..., None] * unit_tangent(f, phase=phase, **law)


# --------------------------------------------------------------------------
# The braid's own treatments: pole tapers and the over/under offset
# --------------------------------------------------------------------------

def smoothstep(x: npt.ArrayLike) -> np.ndarray:
    """Quintic (C2) ramp: 0 for x <= 0, 1 for x >= 1, ``10x^3 - 15x^4 + 6x^5`` between.

    Its first and second derivatives vanish at both ends (the pole tapers and
    the crimp path use it).
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def distal_taper(f: npt.ArrayLike, *, distal_half_angle: float) -> np.ndarray:
    """1 outside the distal pole zone, a C2 fade to 0 at the distal pole (``theta = pi``)."""
    return smoothstep((math.pi - polar_angle(f)) / distal_half_angle)


def pole_taper(f: npt.ArrayLike, *, proximal_half_angle: float, distal_half_angle: float) -> np.ndarray:
    """1 outside both pole zones, a C2 fade to 0 at each pole."""
    th = polar_angle(f)
    return smoothstep(th / proximal_half_angle) * smoothstep((math.pi - th) / distal_half_angle)


def surface_normal(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                   p_r: float) -> np.ndarray:
    """Outward unit normal, at ``c_i(f)``, of the surface of revolution that a leg lies on.

    Each leg of eq. 3 lies on ``X(theta, psi) = r u(theta, psi)`` with ``r``
    a function of ``theta`` along the leg; the normal is
    ``(r |theta'| u - sign(theta') r' e_theta) / norm``. At the distal pole
    (``theta' = 0``) the limit from ``f > 1/2`` is returned.
    """
    f = np.asarray(f, dtype=float)
    f = np.where(np.abs(f - 0.5) < 1e-9, 0.5 + 1e-7, f)
    r, dr, dth, u, e_th, _ = _spherical_frame(f, phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    n = (r * np.abs(dth))[..., None] * u - (np.sign(dth) * dr)[..., None] * e_th
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def over_under_profile(g: npt.ArrayLike, *, wires_per_layer: int, plateau: float) -> np.ndarray:
    """Alternating unit profile of the over/under weave at base parameter ``g``.

    Crossings of a layer lie at ``g = k / (2N)``; the profile is ``(-1)^k``
    on a plateau of ``plateau`` crossing intervals on either side of crossing
    ``k`` and changes linearly in between (a trapezoidal wave, exactly
    represented by a polyline with nodes at the crossings and the plateau
    ends). ``plateau`` in (0, 1/2).
    """
    u = 2.0 * wires_per_layer * np.asarray(g, dtype=float)
    k = np.floor(u)
    v = u - k
    ramp = np.clip((0.5 - v) / (0.5 - plateau), -1.0, 1.0)
    return np.where(np.mod(k, 2.0) == 0.0, 1.0, -1.0) * ramp


def over_under_offset(g: npt.ArrayLike, *, wires_per_layer: int, amplitude: float, plateau: float,
                      proximal_half_angle: float, distal_half_angle: float) -> np.ndarray:
    """Signed over/under offset along the surface normal at base parameter ``g`` (mm).

    ``amplitude * sign(1/2 - g) * pole_taper(g) * over_under_profile(g)``.
    Within a layer the outbound leg of wire ``i`` meets the return leg of
    wire ``j`` at ``g = m / (2N)`` and ``g' = 1 - m / (2N)``; the offsets there
    are ``+-amplitude`` with opposite signs for the two wires, and the sign
    alternates from one crossing to the next along every wire (a plain
    one-over-one-under weave). Outside the pole zones crossing centrelines are
    thus ``2 amplitude`` apart along the surface normal; the offset fades to
    zero at both poles.
    """
    g = np.asarray(g, dtype=float)
    taper = pole_taper(g, proximal_half_angle=proximal_half_angle, distal_half_angle=distal_half_angle)
    return (amplitude * np.sign(0.5 - g) * taper
            * over_under_profile(g, wires_per_layer=wires_per_layer, plateau=plateau))


def reparametrization(f: npt.ArrayLike, *, phase: npt.ArrayLike, law: Mapping[str, float],
                      weave: Mapping[str, float], zones: Mapping[str, float]) -> np.ndarray:
    """Base-curve parameter ``g(f) = f + taper * shift / |dc/df|`` of the (tapered) eq. 5 point ``x_i(f)``.

    To first order in the shift, ``x_i(f)`` lies on the base curve at ``g``.
    ``law``, ``weave`` and ``zones`` are the keyword arguments of the radial
    law, the weave term and the tapers (``BraidParameters.law``, ``.weave``,
    ``.zones``).
    """
    f = np.asarray(f, dtype=float)
    w = distal_taper(f, distal_half_angle=zones["distal_half_angle"]) * weave_shift(f, phase=phase, **weave)
    speed = np.linalg.norm(base_centerline_derivative(f, phase=phase, **law), axis=-1)
    return f + np.where(w != 0.0, w / np.where(speed > 0.0, speed, 1.0), 0.0)


def solve_base_parameter(g_target: npt.ArrayLike, *, phase: npt.ArrayLike, law: Mapping[str, float],
                         weave: Mapping[str, float], zones: Mapping[str, float],
                         iterations: int = 60) -> np.ndarray:
    """The wire parameter f with ``reparametrization(f) = g_target`` (fixed point).

    Converges because ``|dg/df - 1| < 1/2`` (validated by ``BraidParameters``).
    """
    g_target = np.asarray(g_target, dtype=float)
    f = g_target.copy()
    for _ in range(iterations):
        f_new = f - (reparametrization(f, phase=phase, law=law, weave=weave, zones=zones) - g_target)
        done = np.max(np.abs(f_new - f), initial=0.0) < 1e-15
        f = f_new
        if done:
            break
    return np.clip(f, 0.0, 1.0)
