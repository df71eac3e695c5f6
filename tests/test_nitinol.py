"""Superelastic Nitinol law (Auricchio-type) and wire section integration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.nitinol import SuperelasticFibres, SuperelasticWireSections, disc_fibres

P = NitinolParameters()


def _path(fib, strains):
    out = []
    for e in strains:
        s, t = fib.evaluate(np.array([e]))
        fib.commit()
        out.append((e, s[0], t[0], fib.xi[0]))
    return np.array(out)


def test_uniaxial_flag_shape_tension():
    fib = SuperelasticFibres(1)
    up = np.linspace(0, 0.09, 901)
    down = np.linspace(0.09, 0.0, 901)
    load = _path(fib, up)
    unload = _path(fib, down)
    e, s, t, xi = load.T
    # elastic austenite up to sigma_s_L
    onset = e[np.argmax(xi > 0)]
    assert onset == pytest.approx(P.sigma_s_L_MPa / P.E_A_MPa, abs=2e-4)
    assert t[5] == pytest.approx(P.E_A_MPa, rel=1e-6)
    # fully martensitic at the end, on the martensite elastic line
    assert xi[-1] == pytest.approx(1.0)
    assert s[-1] == pytest.approx(P.E_M_MPa * (0.09 - P.eps_tr), rel=1e-9)
    # stress stays within the loading plateau while transforming
    plateau = (xi > 1e-6) & (xi < 1 - 1e-6)
    assert np.all(s[plateau] >= P.sigma_s_L_MPa - 1e-6) and np.all(s[plateau] <= P.sigma_f_L_MPa + 1e-6)
    # unloading: reverse plateau between sigma_f_U and sigma_s_U, full recovery
    e2, s2, t2, xi2 = unload.T
    rev = (xi2 > 1e-6) & (xi2 < 1 - 1e-6)
    assert rev.any()
    assert np.all(s2[rev] <= P.sigma_s_U_MPa + 1e-6) and np.all(s2[rev] >= P.sigma_f_U_MPa - 1e-6)
    assert xi2[-1] == 0.0 and abs(s2[-1]) < 1e-9  # superelastic: no residual strain
    # hysteresis: dissipated energy per cycle ~ eps_tr * (mean loading - mean unloading plateau)
    area = np.trapezoid(s, e) - np.trapezoid(s2[::-1], e2[::-1])
    expected = P.eps_tr * (0.5 * (P.sigma_s_L_MPa + P.sigma_f_L_MPa) - 0.5 * (P.sigma_s_U_MPa + P.sigma_f_U_MPa))
    assert area == pytest.approx(expected, rel=0.15)


def test_compression_onset_is_higher():
    fib = SuperelasticFibres(1)
    res = _path(fib, np.linspace(0, -0.03, 601))
    e, s, t, xi = res.T
    onset_stress = -s[np.argmax(xi > 0) - 1]
    assert onset_stress == pytest.approx(P.sigma_s_L_c_MPa, rel=5e-3)


def test_consistent_tangent_matches_finite_differences_on_the_plateau():
    fib = SuperelasticFibres(1)
    _path(fib, np.linspace(0, 0.02, 41))  # part-way into the plateau
    e0 = 0.021
    s0, t0 = fib.evaluate(np.array([e0]))
    h = 1e-7
    sp, _ = fib.evaluate(np.array([e0 + h]))
    sm, _ = fib.evaluate(np.array([e0 - h]))
    assert t0[0] == pytest.approx((sp[0] - sm[0]) / (2 * h), rel=1e-4)
    assert t0[0] < 0.2 * P.E_A_MPa  # the plateau is soft


def test_disc_fibres_integrate_area_and_inertia():
    d = 0.03
    y, z, w = disc_fibres(d, n_radial=3, n_angular=8)
    A = math.pi * d**2 / 4
    I = math.pi * d**4 / 64
    assert w.sum() == pytest.approx(A, rel=1e-12)
    assert np.sum(w * z**2) == pytest.approx(I, rel=1e-12)
    assert np.sum(w * y * z) == pytest.approx(0.0, abs=1e-20)


def test_section_elastic_limit_and_moment_saturation():
    d = 0.03
    sec = SuperelasticWireSections(2, diameter_mm=d)
    A = math.pi * d**2 / 4
    I = math.pi * d**4 / 64
    small = np.array([[1e-4, 0.0, 0.0], [0.0, 0.05, 0.0]])  # axial; bending kappa 0.05 1/mm (surface strain 7.5e-4)
    r = sec.evaluate(small)
    assert r.stress[0, 0] == pytest.approx(P.E_A_MPa * A * 1e-4, rel=1e-9)
    assert r.stress[1, 1] == pytest.approx(P.E_A_MPa * I * 0.05, rel=1e-9)
    assert r.tangent[1, 1, 1] == pytest.approx(P.E_A_MPa * I, rel=1e-6)
    # bend until the outer fibres transform: moment grows less than linearly, martensite appears
    kappas = np.linspace(0.05, 5.0, 200)  # surface strain up to 7.5%
    M = []
    for k in kappas:
        rr = sec.evaluate(np.array([[0.0, 0.0, 0.0], [0.0, k, 0.0]]))
        sec.commit()
        M.append(rr.stress[1, 1])
    M = np.array(M)
    assert M[-1] < 0.4 * P.E_A_MPa * I * kappas[-1]
    assert sec.martensite_fraction()[1] > 0.3 and sec.martensite_fraction()[0] == 0.0
    # unloading back to zero curvature recovers (superelastic): moment and martensite vanish
    for k in kappas[::-1]:
        sec.evaluate(np.array([[0.0, 0.0, 0.0], [0.0, k, 0.0]]))
        sec.commit()
    rr = sec.evaluate(np.zeros((2, 3)))
    assert abs(rr.stress[1, 1]) < 1e-12 and sec.martensite_fraction()[1] == 0.0


@pytest.mark.parametrize(("xi_n", "sigma_n", "eps"), [
    (0.740589939662879, P.sigma_f_L_MPa, 0.06),  # at the forward band's finish, loaded further
    (0.3, P.sigma_f_U_MPa, 0.012),  # at the reverse band's finish, unloaded further
])
def test_a_fibre_committed_at_a_band_finish_stays_on_it(xi_n, sigma_n, eps):
    # round-off can commit a part-transformed fibre exactly at sigma_f (a full-device crimp did): its band is
    # empty, the return map must not divide by its width, and the stress stays at the finish while xi moves
    fib = SuperelasticFibres(1)
    fib.xi[0], fib.sense[0], fib.sigma[0] = xi_n, 1.0, sigma_n
    s, t = fib.evaluate(np.array([eps]))
    xi = fib._trial[0][0]
    assert np.isfinite(s[0]) and np.isfinite(t[0])
    if sigma_n == P.sigma_f_L_MPa:
        assert xi_n < xi <= 1.0
        assert s[0] == pytest.approx(P.sigma_f_L_MPa, abs=1e-6) or xi == 1.0
    else:
        assert 0.0 <= xi < xi_n
        assert s[0] == pytest.approx(P.sigma_f_U_MPa, abs=1e-6) or xi == 0.0
