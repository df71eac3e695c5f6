"""Superelastic Nitinol: a one-dimensional Auricchio-type law and wire sections.

Constitutive model (after Auricchio & Sacco 1997, Auricchio & Taylor 1997),
one scalar martensite fraction ``xi`` in [0, 1] per material fibre:

    sigma = E(xi) (eps - eps_tr xi s),    E(xi) = E_A + xi (E_M - E_A)

with ``s`` = +1/-1 the sense (tension/compression) in which the martensite
formed. Transformation is driven by the effective stress ``F`` measured along
that sense: ``F = sigma`` for ``s = +1`` and ``F = -sigma sigma_s_L / sigma_s_L_c``
for ``s = -1`` (monotone in the stress, so each update has one root), so that
compression starts transforming at ``sigma_s_L_c`` (paper: 500 MPa against
400 MPa in tension). Linear kinetic rules, integrated with backward Euler:

* forward (austenite -> martensite), while ``sigma_s_L < F < sigma_f_L`` and
  ``F`` increases: ``dxi = -(1 - xi) dF / (F - sigma_f_L)``;
* reverse (martensite -> austenite), while ``sigma_f_U < F < sigma_s_U`` and
  ``F`` decreases: ``dxi = xi dF / (F - sigma_f_U)``.

The discrete update is a scalar equation in ``xi`` solved per fibre by
Newton's method safeguarded by bisection (:func:`_return_map`, a few
iterations to round-off); the tangent ``dsigma/deps`` is its consistent
derivative with the history frozen, by implicit differentiation of that
equation for the wire sections and by a central difference of the update for
single fibres (:class:`SuperelasticFibres`). All kernels are Numba functions
over flat arrays; the classes below hold the history and the parameters.

A wire section (a disc of diameter ``d``) is integrated with fibres at polar
Gauss points; the axial strain of a fibre at section coordinates (y, z) is
``eps = Gamma_1 + z K_2 - y K_3``, and the section returns the resultants
``(N, M_2, M_3)`` and their 3 x 3 tangent, which a beam model uses at its
quadrature points. Shear and torsion stay elastic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters

# packed parameter vector layout for the kernels
_P_EA, _P_EM, _P_ETR, _P_SSL, _P_SFL, _P_SSU, _P_SFU, _P_CSCALE = range(8)


def _pack(p: NitinolParameters) -> np.ndarray:
    return np.array(
        [p.E_A_MPa, p.E_M_MPa, p.eps_tr, p.sigma_s_L_MPa, p.sigma_f_L_MPa, p.sigma_s_U_MPa, p.sigma_f_U_MPa,
         p.sigma_s_L_MPa / p.sigma_s_L_c_MPa],
        dtype=np.float64,
    )


@numba.njit(cache=True)
def _stress(eps, xi, s, P):
    E = P[_P_EA] + xi * (P[_P_EM] - P[_P_EA])
    return E * (eps - P[_P_ETR] * xi * s)


@numba.njit(cache=True)
def _effective(sig, s, P):
    """Signed effective stress along the sense s (monotone in sigma for fixed s)."""
    if s >= 0.0:
        return sig
    return -sig * P[_P_CSCALE]


@numba.njit(cache=True)
def _return_map(eps, xi_n, s_n, sig_n, P):
    """Return (sigma, xi, s, dsigma/deps) at strain ``eps`` from the committed (xi_n, s_n, sigma_n).

    The backward-Euler update of the kinetic rules is the scalar equation
    ``g(xi) = xi - target(F(xi)) = 0`` on the bracket of the active
    transformation, ``g`` increasing in ``xi`` (``target`` is clamped to the
    bracket where ``F`` leaves the transformation band). It is solved by
    Newton's method safeguarded by bisection on the bracket (a few iterations
    to round-off). ``dsigma/deps`` is the derivative of this discrete update
    with the history frozen (implicit differentiation of ``g``; the elastic
    modulus ``E(xi)`` where the transformation is inactive or clamped).
    """
    s = s_n
    if xi_n <= 0.0:
        # no martensite: the sense follows the strain
        s = 1.0 if eps >= 0.0 else -1.0
    F_n = _effective(sig_n, s, P)
    sig = _stress(eps, xi_n, s, P)
    F = _effective(sig, s, P)
    ssl, sfl, ssu, sfu = P[_P_SSL], P[_P_SFL], P[_P_SSU], P[_P_SFU]
    EA, dE, et = P[_P_EA], P[_P_EM] - P[_P_EA], P[_P_ETR]
    # which transformation can be active
    mode = 0
    if F > F_n and F > ssl and xi_n < 1.0:
        mode = 1
    elif F < F_n and F < ssu and xi_n > 0.0:
        mode = -1
    if mode == 0:
        return sig, xi_n, s, EA + xi_n * dE
    k = 1.0 if s >= 0.0 else -P[_P_CSCALE]  # dF/dsigma
    # dtarget/dF inside the band; a committed stress at or past the band's finish (round-off can leave a
    # fibre there, part transformed) empties the band: target is then a step, and the root holds F there
    if mode == 1:
        Fs = F_n if F_n > ssl else ssl
        lo, hi = xi_n, 1.0
        slope = (xi_n - 1.0) / (Fs - sfl) if Fs < sfl else 0.0
    else:
        Fs = F_n if F_n < ssu else ssu
        lo, hi = 0.0, xi_n
        slope = xi_n / (Fs - sfu) if Fs > sfu else 0.0
    xi = lo if mode == 1 else hi
    for _ in range(100):
        Fx = k * _stress(eps, xi, s, P)
        inside = False
        if mode == 1:
            if Fx >= sfl:
                target = 1.0
            elif Fx <= Fs:
                target = xi_n
            else:
                target = (xi_n * (Fx - sfl) - (Fx - Fs)) / (Fs - sfl)
                inside = True
        else:
            if Fx <= sfu:
                target = 0.0
            elif Fx >= Fs:
                target = xi_n
            else:
                target = xi_n * (Fx - sfu) / (Fs - sfu)
                inside = True
        g = xi - target
        if g > 0.0:
            hi = xi
        elif g < 0.0:
            lo = xi
        else:
            break
        dg = 1.0
        if inside:
            dg -= slope * k * (dE * (eps - et * xi * s) - (EA + xi * dE) * et * s)
        step = g / dg if dg > 0.0 else 0.0
        x_new = xi - step
        if not (lo < x_new < hi) or dg <= 0.0:
            x_new = 0.5 * (lo + hi)
        if abs(x_new - xi) < 1e-15 or hi - lo < 1e-14:
            xi = x_new
            break
        xi = x_new
    if xi < 1e-12:
        xi = 0.0
    elif xi > 1.0 - 1e-12:
        xi = 1.0
    sig = _stress(eps, xi, s, P)
    E = EA + xi * dE
    Fx = k * sig
    inside = (Fs < Fx < sfl) if mode == 1 else (sfu < Fx < Fs)
    if not inside:
        return sig, xi, s, E
    dsig_dxi = dE * (eps - et * xi * s) - E * et * s
    dxi_deps = slope * k * E / (1.0 - slope * k * dsig_dxi)
    return sig, xi, s, E + dsig_dxi * dxi_deps


@numba.njit(cache=True)
def _update_fibre(eps, xi_n, s_n, sig_n, P):
    """Return (sigma, xi, s, sigma) at strain ``eps`` from the committed (xi_n, s_n, sigma_n)."""
    sig, xi, s, _ = _return_map(eps, xi_n, s_n, sig_n, P)
    return sig, xi, s, sig


@numba.njit(cache=True)
def _update_fibres(eps, xi_n, s_n, sig_n, P, sig, tan, xi, s, sig_out):
    n = eps.shape[0]
    for i in range(n):
        a, b, c, d = _update_fibre(eps[i], xi_n[i], s_n[i], sig_n[i], P)
        sig[i] = a
        xi[i] = b
        s[i] = c
        sig_out[i] = d
        h = 1e-9 + 1e-7 * abs(eps[i])
        sp = _update_fibre(eps[i] + h, xi_n[i], s_n[i], sig_n[i], P)[0]
        sm = _update_fibre(eps[i] - h, xi_n[i], s_n[i], sig_n[i], P)[0]
        tan[i] = (sp - sm) / (2.0 * h)


@numba.njit(cache=True)
def _update_sections(strain, fy, fz, fw, xi_n, s_n, sig_n, P, stress, tangent, xi, s, sig_out):
    """Strain (m, 3) = (Gamma_1, K_2, K_3) per section; fibres (k,) coordinates/weights."""
    m = strain.shape[0]
    k = fy.shape[0]
    for q in range(m):
        N = 0.0
        M2 = 0.0
        M3 = 0.0
        c00 = c01 = c02 = c11 = c12 = c22 = 0.0
        for j in range(k):
            y = fy[j]
            z = fz[j]
            w = fw[j]
            e = strain[q, 0] + z * strain[q, 1] - y * strain[q, 2]
            idx = q * k + j
            a, b, c, Et = _return_map(e, xi_n[idx], s_n[idx], sig_n[idx], P)
            xi[idx] = b
            s[idx] = c
            sig_out[idx] = a
            N += w * a
            M2 += w * a * z
            M3 -= w * a * y
            wE = w * Et
            c00 += wE
            c01 += wE * z
            c02 += wE * -y
            c11 += wE * z * z
            c12 += wE * z * -y
            c22 += wE * -y * -y
        stress[q, 0] = N
        stress[q, 1] = M2
        stress[q, 2] = M3
        tangent[q, 0, 0] = c00
        tangent[q, 0, 1] = tangent[q, 1, 0] = c01
        tangent[q, 0, 2] = tangent[q, 2, 0] = c02
        tangent[q, 1, 1] = c11
        tangent[q, 1, 2] = tangent[q, 2, 1] = c12
        tangent[q, 2, 2] = c22


class _FibreHistory:
    """Committed fibre state (martensite fraction, sense, stress) and its trial copy."""

    def _init_history(self, n: int) -> None:
        self.xi = np.zeros(n)
        self.sense = np.ones(n)
        self.sigma = np.zeros(n)
        self._trial = None

    def _new_trial(self):
        self._trial = (np.empty_like(self.xi), np.empty_like(self.xi), np.empty_like(self.xi))
        return self._trial

    def commit(self) -> None:
        """Make the last evaluated state the committed history."""
        if self._trial is None:
            raise RuntimeError("commit() before evaluate()")
        self.xi, self.sense, self.sigma = (a.copy() for a in self._trial)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copy of the committed history."""
        return self.xi.copy(), self.sense.copy(), self.sigma.copy()

    def restore(self, snap: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Return to a snapshot."""
        self.xi, self.sense, self.sigma = (a.copy() for a in snap)


class SuperelasticFibres(_FibreHistory):
    """History and update of independent uniaxial Nitinol fibres.

    Args:
        n: Number of fibres (material points).
        params: Nitinol parameters (paper defaults).
    """

    def __init__(self, n: int, *, params: NitinolParameters | None = None) -> None:
        if n < 1:
            raise InputError(f"need at least one fibre, got {n}")
        self.params = params or NitinolParameters()
        self._P = _pack(self.params)
        self._init_history(n)

    def evaluate(self, strain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stress (MPa) and tangent (MPa) at ``strain`` from the committed history."""
        eps = np.ascontiguousarray(strain, dtype=np.float64)
        if eps.shape != self.xi.shape:
            raise InputError(f"strain must have shape {self.xi.shape}, got {eps.shape}")
        sig, tan = np.empty_like(eps), np.empty_like(eps)
        xi, s, sg = self._new_trial()
        _update_fibres(eps, self.xi, self.sense, self.sigma, self._P, sig, tan, xi, s, sg)
        return sig, tan



def disc_fibres(diameter_mm: float, *, n_radial: int = 4, n_angular: int = 12) -> tuple[np.ndarray, ...]:
    """Fibre coordinates (y, z) and area weights of a disc by polar Gauss quadrature.

    Radial Gauss-Legendre with ``n_radial`` points (weight rho d rho) and
    ``n_angular`` equally spaced angles: exact for the area, the first and
    second moments (A and I) already with ``n_radial >= 2`` and ``n_angular >= 3``.
    """
    if not (math.isfinite(diameter_mm) and diameter_mm > 0):
        raise InputError(f"wire diameter must be positive, got {diameter_mm}")
    if n_radial < 1 or n_angular < 3:
        raise InputError("need n_radial >= 1 and n_angular >= 3")
    r = 0.5 * diameter_mm
    x, w = np.polynomial.legendre.leggauss(n_radial)
    rho = 0.5 * r * (x + 1.0)
    wr = 0.5 * r * w * rho
    phi = 2 * np.pi * (np.arange(n_angular) + 0.5) / n_angular
    wphi = 2 * np.pi / n_angular
    y = (rho[:, None] * np.cos(phi)[None, :]).ravel()
    z = (rho[:, None] * np.sin(phi)[None, :]).ravel()
    wt = (wr[:, None] * wphi * np.ones(n_angular)[None, :]).ravel()
    return y, z, wt


@dataclass(frozen=True)
class SectionResponse:
    """Resultants (N in N; M_2, M_3 in N mm) and their tangent per section point."""

    stress: np.ndarray
    tangent: np.ndarray


class SuperelasticWireSections(_FibreHistory):
    """Superelastic axial/bending response of circular wire sections.

    One instance holds the fibre histories of ``n_points`` section points
    (for example a beam's quadrature points); :meth:`evaluate` maps the
    section strains ``(Gamma_1, K_2, K_3)`` to ``(N, M_2, M_3)`` and the
    consistent 3 x 3 tangent, :meth:`commit` accepts the last evaluation.
    """

    def __init__(self, n_points: int, *, diameter_mm: float, params: NitinolParameters | None = None,
                 n_radial: int = 4, n_angular: int = 12) -> None:
        if n_points < 1:
            raise InputError(f"need at least one section point, got {n_points}")
        self.params = params or NitinolParameters()
        self._P = _pack(self.params)
        self.fy, self.fz, self.fw = disc_fibres(diameter_mm, n_radial=n_radial, n_angular=n_angular)
        self.n_points = n_points
        self._init_history(n_points * len(self.fw))

    def evaluate(self, strain: np.ndarray) -> SectionResponse:
        """Resultants and tangent at section strains of shape (n_points, 3)."""
        e = np.ascontiguousarray(strain, dtype=np.float64)
        if e.shape != (self.n_points, 3):
            raise InputError(f"section strains must have shape ({self.n_points}, 3), got {e.shape}")
        stress = np.empty((self.n_points, 3))
        tangent = np.empty((self.n_points, 3, 3))
        xi, s, sg = self._new_trial()
        _update_sections(e, self.fy, self.fz, self.fw, self.xi, self.sense, self.sigma, self._P, stress, tangent, xi, s, sg)
        return SectionResponse(stress=stress, tangent=tangent)

    def martensite_fraction(self) -> np.ndarray:
        """Area-averaged committed martensite fraction per section point."""
        A = self.fw.sum()
        return (self.xi.reshape(self.n_points, -1) * self.fw).sum(axis=1) / A

