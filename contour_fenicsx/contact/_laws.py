"""The contact law of the kernels: normal penalty and regularized Coulomb friction.

:func:`_penalty_friction` turns the gap geometry of one active contact point
(:func:`~contour_fenicsx.contact._closest._closest_geometry`) into the
residual ``R = dPi/dq`` (penalty eqs. 10-11) plus the friction force (eqs.
12-14: elastic stick predictor, radial return onto the Coulomb cone) and its
consistent Jacobian. The parameters come from
:class:`~contour_fenicsx.contact.laws.ContactLaw`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _penalty_friction(g, dg, Hg, n, dn, c, dc, du, ddu, eps_n, eps_t, mu, stick_only, omega,
                      tau_old, want_jac, g0):
    """Residual and Jacobian of one active contact point (g < 0).

    t_n = eps_n <-g> (eq. 10), R = -omega t_n dg (variation of eq. 11); with
    ``g0 > 0`` the onset is smoothed (C1): t_n = eps_n g^2 / (2 g0) for
    -g0 < g < 0 and eps_n (-g - g0/2) below, so Newton does not see a kink
    where a point enters contact.
    Friction: trial traction t* = P(n) (tau_old - k_t du) (eq. 12 in
    incremental form, tau_old the committed traction), kept if
    |t*| <= mu t_n (eq. 13, stick) else returned to mu t_n t*/|t*| (eq. 14,
    slip); the force -omega t_t acts on the slave point and the opposite on
    the master point (coefficients c). The stick penalty follows the normal
    law's secant stiffness, k_t = eps_t t_n / (eps_n (-g)): eps_t for eq. 10
    (g0 = 0), eps_t (-g) / (2 g0) inside the onset band, so that the elastic
    slip before sliding, mu t_n / k_t = mu |g| eps_n / eps_t, is the same
    with and without the onset. With eps_t alone it would shrink like g^2
    in the band, to nanometres at the shallow contacts where most points
    sit, and the friction force of a point nearly at rest would turn over
    within a fraction of a Newton update (a residual floor of the size of
    those forces).
    Returns (R, J, t_n, t_t, stick).
    """
    K = c.shape[0]
    nd = 3 * K
    if g0 > 0.0 and g > -g0:  # C1 onset: t_n = eps_n g^2 / (2 g0) in the band -g0 < g < 0
        tn = eps_n * g * g / (2.0 * g0)
        dtn = eps_n * g / g0
    elif g0 > 0.0:
        tn = -eps_n * (g + 0.5 * g0)
        dtn = -eps_n
    else:
        tn = -eps_n * g
        dtn = -eps_n
    R = -omega * tn * dg
    J = np.zeros((nd, nd)) if want_jac else np.zeros((0, 0))
    if want_jac:
        geo = 0.0 if want_jac == 2 else 1.0  # 2: Gauss-Newton normal tangent (no gap curvature term)
        for a in range(nd):
            for b in range(nd):
                J[a, b] = omega * (-dtn * dg[a] * dg[b] - geo * tn * Hg[a, b])
    tt = np.zeros(3)
    stick = 0  # frictionless points slide freely
    if not (mu > 0.0 or stick_only):
        return R, J, tn, tt, stick
    stick = 1
    # the stick penalty k_t = eps_t t_n / (eps_n (-g)) and its slope in g (the secant stiffness of the normal law)
    if g0 > 0.0 and g > -g0:
        kt_ = eps_t * (-g) / (2.0 * g0)
        dkt = -eps_t / (2.0 * g0)
    elif g0 > 0.0:
        kt_ = eps_t * (1.0 + 0.5 * g0 / g)
        dkt = -eps_t * 0.5 * g0 / (g * g)
    else:
        kt_ = eps_t
        dkt = 0.0
    v = tau_old - kt_ * du
    nv = n @ v
    ts = v - nv * n
    nts = np.sqrt(ts @ ts)
    bound = mu * tn
    slip = (not stick_only) and nts > bound
    if slip:
        that = ts / nts
        tt = bound * that
        stick = 0
    else:
        tt = ts.copy()
    for k in range(K):
        for a in range(3):
            R[3 * k + a] -= omega * c[k] * tt[a]
    if not want_jac:
        return R, J, tn, tt, stick
    dts = np.zeros((3, nd))
    dv = np.zeros(3)
    for b in range(nd):
        vdn = 0.0
        ndv = 0.0
        for a in range(3):
            dv[a] = -kt_ * ddu[a, b] - dkt * dg[b] * du[a]
            vdn += v[a] * dn[a, b]
            ndv += n[a] * dv[a]
        for a in range(3):
            dts[a, b] = dv[a] - dn[a, b] * nv - n[a] * (vdn + ndv)
    if slip:
        dtt = np.zeros((3, nd))
        sc = bound / nts
        for b in range(nd):
            tdts = 0.0
            for a in range(3):
                tdts += that[a] * dts[a, b]
            for a in range(3):
                dtt[a, b] = mu * dtn * dg[b] * that[a] + sc * (dts[a, b] - that[a] * tdts)
    else:
        dtt = dts
    for k in range(K):
        for a in range(3):
            row = 3 * k + a
            for b in range(nd):
                J[row, b] -= omega * (dc[k, b] * tt[a] + c[k] * dtt[a, b])
    return R, J, tn, tt, stick


@njit(cache=True)
def _slip_increment(du, n):
    """|tangential part of the relative displacement increment du| (n: the unit normal)."""
    return np.sqrt(max(0.0, du @ du - (du @ n) ** 2))
