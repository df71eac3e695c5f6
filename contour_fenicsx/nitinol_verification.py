"""Verification cases of the superelastic Nitinol law (``contour-fenicsx verify CASE``), also used by the tests.

* ``nitinol-tension``: one uniaxial loading-unloading cycle of the
  Auricchio-type law of :mod:`contour_fenicsx.nitinol` through the full
  transformation and back to zero stress. The plateau stresses, the residual
  strain and the dissipated energy are read off the computed curve and
  compared with the material table (``docs/nitinol.md``) and with the closed
  form of the law's loop area.
* ``nitinol-bending``: a cantilever of superelastic wire
  (:class:`~contour_fenicsx.beam.superelastic.SuperelasticWires`) under an end
  moment through the transformation plateau and back; the tip rotation
  against ``kappa(M) L`` from an independent inversion of the section law
  (the reference of ``tests/test_beam_superelastic.py``).

Each returns the JSON of :func:`contour_fenicsx.verify.make_result`; the tests
call the same functions through the command line.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
from mpi4py import MPI

from contour_fenicsx.beam.meshes import END, START, curve_mesh, straight_line
from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.beam.superelastic import SuperelasticWires
from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.nitinol import SuperelasticFibres, SuperelasticWireSections
from contour_fenicsx.solvers import StepperOptions
from contour_fenicsx.verify import Option, make_result, register

#: Largest strain the cases accept (tension: ``--strain-max``; bending: the
#: surface strain at the peak moment). The law is a small-strain law without
#: martensite slip or plasticity: past the full transformation it only extends
#: the elastic martensite line E_M (eps - eps_tr), without limit. 10 % is this
#: package's choice of where to stop believing it, not a value of the paper.
STRAIN_LIMIT = 0.10

#: A plateau starts at the first sample of a branch whose tangent modulus is
#: below this fraction of the tangent at the branch's first sample (E_A on
#: loading, E_M on unloading) and ends at the first later sample whose tangent
#: is above it again. The paper's plateau tangents are below 0.02 E_A and
#: E_M / E_A = 0.56, so 1/4 separates them with a margin of 2 or more.
TANGENT_DROP = 0.25

#: Largest strain increment of ``nitinol-tension`` (``--strain-max / --steps``).
MAX_STRAIN_INCREMENT = 5e-4

#: Tolerance of ``nitinol-tension`` on every relative error (fixed before any run): the read-off of a
#: kink from the tangent lines at the two samples around it errs by about |sigma''| h^2 (< 1e-3 MPa for
#: h <= 5e-4 on the paper's plateaus) and the trapezoidal loop area by at most E_A h^2 / 2 (4 kinks of
#: slope jump <= E_A; 6e-3 MPa, 5e-4 of the area for h = 5e-4), both well within 1e-3.
TENSION_TOLERANCE = 1e-3

#: Tolerance of ``nitinol-bending`` on every relative error: the one of tests/test_beam_superelastic.py
#: (uniform curvature under an end moment is exact for P1 with one Gauss point; what is left are the
#: Newton and bisection tolerances).
BENDING_TOLERANCE = 1e-6


def _unread_fails(rel: dict[str, float]) -> dict[str, float]:
    """NaN errors (a quantity not found on the curve) as +inf, so that the case cannot pass.

    ``make_result`` takes the largest error with ``max``, which skips a NaN
    that is not first; +inf is never skipped (the JSON shows both as null).
    """
    return {k: (v if not math.isnan(v) else math.inf) for k, v in rel.items()}


# ------------------------------------------------------------------ tension
def full_transformation_strain(params: NitinolParameters) -> float:
    """Strain at which forward transformation in tension completes: ``sigma_f^L / E_M + eps_tr``."""
    return params.sigma_f_L_MPa / params.E_M_MPa + params.eps_tr


def _int_sigma_over_E(sig0: float, sig1: float, E0: float, E1: float) -> float:
    """``int_{sig0}^{sig1} sigma / E(sigma) dsigma`` with E linear in sigma from E0 (at sig0) to E1 (at sig1)."""
    b = (E1 - E0) / (sig1 - sig0)
    a = E0 - b * sig0
    if abs(b) < 1e-14 * abs(a):
        return (sig1**2 - sig0**2) / (2.0 * a)
    return (sig1 - sig0) / b - a / b**2 * math.log((a + b * sig1) / (a + b * sig0))


def dissipated_energy(params: NitinolParameters) -> float:
    """Area (MPa = MJ/m^3) of the law's loop for a full transformation in tension and back to zero stress.

    Integrating the kinetic rules for monotone stress from ``xi = 0`` gives
    ``xi = (sigma - sigma_s^L) / (sigma_f^L - sigma_s^L)`` on the upper plateau
    and from ``xi = 1`` gives ``xi = (sigma - sigma_f^U) / (sigma_s^U - sigma_f^U)``
    on the lower one, so on each branch ``eps(sigma) = sigma / E(xi) + eps_tr xi``
    is explicit and the area is ``int_0^{sigma_f^L} (eps_unload - eps_load) dsigma``
    in closed form (above sigma_f^L both branches are the martensite line).
    Its leading term is ``eps_tr`` times the gap between the mean plateaus.
    """
    p = params
    EA, EM, et = p.E_A_MPa, p.E_M_MPa, p.eps_tr
    ssl, sfl, ssu, sfu = p.sigma_s_L_MPa, p.sigma_f_L_MPa, p.sigma_s_U_MPa, p.sigma_f_U_MPa
    load = ssl**2 / (2 * EA) + _int_sigma_over_E(ssl, sfl, EA, EM) + et * (sfl - ssl) / 2
    unload = (sfu**2 / (2 * EA) + _int_sigma_over_E(sfu, ssu, EA, EM) + et * (ssu - sfu) / 2
              + (sfl**2 - ssu**2) / (2 * EM) + et * (sfl - ssu))
    return unload - load


def tension_reference(params: NitinolParameters, *, strain_max: float) -> dict[str, float]:
    """Reference values of ``nitinol-tension`` from the material table (keys as its ``computed``).

    sigma_s^AS = sigma_s^L, sigma_f^AS = sigma_f^L, sigma_s^SA = sigma_s^U,
    sigma_f^SA = sigma_f^U, residual strain 0 (full superelastic recovery),
    the loop area :func:`dissipated_energy` and the peak stress on the
    martensite line ``E_M (strain_max - eps_tr)``.
    """
    return {
        "upper_plateau_start_MPa": params.sigma_s_L_MPa, "upper_plateau_end_MPa": params.sigma_f_L_MPa,
        "lower_plateau_start_MPa": params.sigma_s_U_MPa, "lower_plateau_end_MPa": params.sigma_f_U_MPa,
        "residual_strain": 0.0, "dissipated_energy_MJ_m3": dissipated_energy(params),
        "peak_stress_MPa": params.E_M_MPa * (strain_max - params.eps_tr),
    }


def _branch(fib: SuperelasticFibres, strains: np.ndarray) -> np.ndarray:
    """Rows ``(eps, sigma, tangent, xi)`` along a strain path, committing every sample."""
    rows = []
    for e in strains:
        s, t = fib.evaluate(np.array([e]))
        fib.commit()
        rows.append((e, s[0], t[0], fib.xi[0]))
    return np.array(rows)


def _kink(curve: np.ndarray, i: int) -> tuple[float, float]:
    """Strain and stress where the tangent lines at samples ``i - 1`` and ``i`` meet."""
    e0, s0, t0 = curve[i - 1, :3]
    e1, s1, t1 = curve[i, :3]
    if t0 == t1:  # parallel: no kink between them
        return math.nan, math.nan
    e = (s1 - s0 + t0 * e0 - t1 * e1) / (t0 - t1)
    return float(e), float(s0 + t0 * (e - e0))


def _plateau(curve: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
    """(strain, stress) of the start and of the end of the first plateau of a branch (NaN if absent)."""
    nan = (math.nan, math.nan)
    threshold = TANGENT_DROP * abs(curve[0, 2])
    soft = np.abs(curve[:, 2]) < threshold
    if not soft.any() or soft[0]:
        return nan, nan
    i = int(np.argmax(soft))
    stiff = ~soft[i:]
    if not stiff.any():
        return _kink(curve, i), nan
    return _kink(curve, i), _kink(curve, i + int(np.argmax(stiff)))


@register(
    "nitinol-tension",
    summary="uniaxial loading-unloading cycle of the superelastic law: plateau stresses, residual strain and "
            "loop area against the material table",
    options=[
        Option("strain_max", float, 0.08, f"peak strain (past the full transformation, at most {STRAIN_LIMIT})"),
        Option("steps", int, 800, f"strain increments of the loading branch (increment <= {MAX_STRAIN_INCREMENT})"),
    ],
)
def nitinol_tension(*, comm: MPI.Comm, strain_max: float = 0.08, steps: int = 800) -> dict:
    """Load one fibre of the paper's Nitinol to ``strain_max`` and unload it until the stress is zero.

    The strain goes from 0 to ``strain_max`` in ``steps`` equal increments
    ``h`` and back down by the same increments until the stress is no longer
    positive (every sample committed: the path of a wire that is loaded and
    released). Read off the computed curve (strain, stress and the law's
    consistent tangent at each sample), with ``f = TANGENT_DROP = 1/4``:

    * ``upper_plateau_start_MPa``: the first loading sample whose tangent is
      below ``f`` times the tangent at zero strain; the start is where the
      tangent lines at that sample and the one before meet (the kink of the
      curve, exact for straight branches; its stress is reported).
    * ``upper_plateau_end_MPa``: the same at the first later loading sample
      whose tangent is above ``f`` times the initial one again.
    * ``lower_plateau_start_MPa``, ``lower_plateau_end_MPa``: the same on the
      unloading branch, relative to the tangent at its first sample (the
      martensite line).
    * ``residual_strain``: the strain where the unloading curve's stress is
      zero (linear interpolation between the last two samples).
    * ``dissipated_energy_MJ_m3``: the loop area, trapezoidal rule on the
      samples of both branches (the unloading branch up to the residual strain).

    A quantity that cannot be read off (no tangent drop, no zero crossing) is
    NaN (null in the JSON) and the case does not pass.

    References (:func:`tension_reference`): sigma_s^AS = sigma_s^L,
    sigma_f^AS = sigma_f^L, sigma_s^SA = sigma_s^U, sigma_f^SA = sigma_f^U of
    the table, residual strain 0 (full superelastic recovery) and
    :func:`dissipated_energy`.
    ``rel_error``: relative to the table value, ``|residual strain| / eps_tr``
    for the residual; tolerance :data:`TENSION_TOLERANCE` on each.

    ``comm`` is not used: the fibre is computed alike on every rank.

    Raises:
        InputError: ``strain_max`` not past the full transformation strain or
            above :data:`STRAIN_LIMIT`, or an increment above
            :data:`MAX_STRAIN_INCREMENT`.
    """
    params = NitinolParameters()
    eps_f = full_transformation_strain(params)
    if not (math.isfinite(strain_max) and strain_max > 0):
        raise InputError(f"--strain-max must be a positive strain (a fraction, e.g. 0.08), got {strain_max}")
    if strain_max > STRAIN_LIMIT:
        raise InputError(f"--strain-max {strain_max} is beyond the {STRAIN_LIMIT} the superelastic law supports "
                         f"(small strain, no martensite slip); give at most {STRAIN_LIMIT}")
    if not strain_max > eps_f:
        raise InputError(f"--strain-max {strain_max} does not complete the transformation (sigma_f^L / E_M + eps_tr "
                         f"= {eps_f:.5f}); give a value in ({eps_f:.5f}, {STRAIN_LIMIT}] so both plateaus are read")
    if not (isinstance(steps, int) and steps >= 1 and strain_max / steps <= MAX_STRAIN_INCREMENT):
        need = math.ceil(strain_max / MAX_STRAIN_INCREMENT)
        raise InputError(f"--steps must be an integer >= {need} (strain increment <= {MAX_STRAIN_INCREMENT}), "
                         f"got {steps!r}")
    h = strain_max / steps
    fib = SuperelasticFibres(1, params=params)
    load = _branch(fib, np.linspace(0.0, strain_max, steps + 1))
    rows = [load[-1]]
    e = strain_max
    while rows[-1][1] > 0.0 and e > -strain_max:  # unload until the stress is no longer positive
        e = strain_max - len(rows) * h
        rows.append(_branch(fib, np.array([e]))[0])
    unload = np.array(rows)
    (_, s_us), (_, s_ue) = _plateau(load)
    (_, s_ls), (_, s_le) = _plateau(unload)
    residual = math.nan
    if unload[-1, 1] <= 0.0 < unload[-2, 1]:
        (e0, s0), (e1, s1) = unload[-2, :2], unload[-1, :2]
        residual = float(e0 - s0 * (e1 - e0) / (s1 - s0))
    # loop area: int sigma deps up (0 -> eps_max) minus down (eps_max -> residual), trapezoidal
    down = unload[:, :2].copy()
    if math.isfinite(residual):
        down[-1] = (residual, 0.0)
    area = float(np.trapezoid(load[:, 1], load[:, 0]) + np.trapezoid(down[:, 1], down[:, 0]))
    computed = {
        "upper_plateau_start_MPa": s_us, "upper_plateau_end_MPa": s_ue,
        "lower_plateau_start_MPa": s_ls, "lower_plateau_end_MPa": s_le,
        "residual_strain": residual, "dissipated_energy_MJ_m3": area,
        "peak_stress_MPa": float(load[-1, 1]), "peak_martensite_fraction": float(load[-1, 3]),
        "final_martensite_fraction": float(unload[-1, 3]), "samples": int(len(load) + len(unload) - 1),
    }
    reference = tension_reference(params, strain_max=strain_max)
    rel = {k: abs(computed[k] - reference[k]) / abs(reference[k])
           for k in reference if k not in ("residual_strain", "peak_stress_MPa")}
    rel["residual_strain"] = abs(residual) / params.eps_tr
    rel = _unread_fails(rel)
    return make_result(
        case="nitinol-tension",
        parameters={"strain_max": strain_max, "steps": steps, "strain_increment": h,
                    "tangent_drop_fraction": TANGENT_DROP, "material": asdict(params)},
        computed=computed, reference=reference, rel_error=rel, tolerance=TENSION_TOLERANCE,
        notes="one fibre, the paper's Nitinol table; plateau stresses at the kinks of the computed curve "
              "(tangent below/above 1/4 of the branch's elastic tangent); residual strain relative to eps_tr; "
              "loop area against the closed-form integral of the law; peak_stress_MPa (martensite line) "
              "is reported, not checked",
    )


# ------------------------------------------------------------------ bending
def axial_strain_for_zero_force(sections: SuperelasticWireSections, curvature: float) -> float:
    """Axial strain at which the section carries no axial force at ``curvature`` (bisection, committed history).

    Tension and compression transform at different stresses, so a bent section
    carries an axial force unless it stretches: a free end makes ``N = 0``.
    """
    lo, hi = -STRAIN_LIMIT, STRAIN_LIMIT
    for _ in range(100):
        g = 0.5 * (lo + hi)
        if sections.evaluate(np.array([[g, curvature, 0.0]])).stress[0, 0] > 0:
            hi = g
        else:
            lo = g
    return 0.5 * (lo + hi)


def curvature_for_moment(sections: SuperelasticWireSections, moment: float, *, lo: float, hi: float) -> float:
    """Curvature in ``[lo, hi]`` with ``M_2 = moment`` and ``N = 0`` (nested bisection); commits that state.

    The section (one point) starts from its committed history, so calling it
    along a monotone sequence of moments follows the load path.
    """
    for _ in range(100):
        k = 0.5 * (lo + hi)
        m = sections.evaluate(np.array([[axial_strain_for_zero_force(sections, k), k, 0.0]])).stress[0, 1]
        if m < moment:
            lo = k
        else:
            hi = k
    k = 0.5 * (lo + hi)
    sections.evaluate(np.array([[axial_strain_for_zero_force(sections, k), k, 0.0]]))
    sections.commit()
    return k


def _tip_state(model: BeamModel, se: SuperelasticWires, length: float) -> dict:
    """Accumulated rotation about z (``int (Lambda K)_z ds``), tip director angle about z and the largest martensite fraction."""
    comm = model.comm
    owned = model.mesh.topology.index_map(1).size_local
    # spatial curvature Lambda K: its z component is the rate of rotation about the moment's axis
    spatial = np.einsum("cqij,cqj->cqi", model.Lambda_n.values[:owned], model.kappa_n.values[:owned])
    kappa = spatial[..., 2].mean(axis=1)
    rotation = comm.allreduce(float(np.sum(kappa)) * length / model.mesh.topology.index_map(1).size_global,
                              op=MPI.SUM)
    verts = model.vertices(END)
    verts = verts[verts < model.owned_vertices]
    angle = None
    if len(verts):
        R = model.vertex_rotations()[verts[0]]
        angle = float(np.arctan2(R[1, 0], R[0, 0]))
    angle = next(a for a in comm.allgather(angle) if a is not None)
    frac = comm.allreduce(float(se.martensite_fraction().max(initial=0.0)), op=MPI.MAX)
    return {"rotation": rotation, "director_angle": angle, "martensite": frac}


@register(
    "nitinol-bending",
    summary="superelastic cantilever (d = 0.03 mm) under an end moment through the transformation plateau and "
            "back: tip rotation against kappa(M) L of the section law",
    options=[
        Option("elements", int, 8, "number of P1 elements"),
        Option("moment_max", float, 1.85e-3, "peak end moment (N mm; onset of transformation 1.06e-3)"),
        Option("moment_unload", float, 0.9e-3, "moment on the unloading branch where the rotation is checked (N mm)"),
    ],
)
def nitinol_bending(*, comm: MPI.Comm, elements: int = 8, moment_max: float = 1.85e-3,
                    moment_unload: float = 0.9e-3) -> dict:
    """Cantilever L = 1 mm of the paper's 0.03 mm wire, end moment 0 -> M_max -> M_unload -> 0.

    The beam carries :class:`~contour_fenicsx.beam.superelastic.SuperelasticWires`
    (3 x 8 fibres per section point) and is solved with adaptive load steps.
    Under an end moment every section carries the same moment, so the
    curvature is uniform and the tip rotation is ``kappa(M) L`` exactly for P1
    with one Gauss point. Reference ``kappa(M)``: the section law alone, same
    fibres, inverted for ``M_2 = M`` with ``N = 0`` (the end is free to
    stretch) along the same moment path (:func:`curvature_for_moment`).

    ``computed``: the accumulated tip rotation ``int (Lambda K)_z ds`` (the
    curvature about the moment's axis, not limited to 2 pi) at the peak, at
    ``M_unload`` and at zero moment, the tip director angle at the peak, the
    largest martensite fraction at the peak and at the end, and the ratios
    to the elastic rotation ``M L / (E_A I)``. ``rel_error``: relative for
    the two rotations, the final rotation relative to the peak one, the
    director angle in radians (mod 2 pi), the final martensite fraction as it
    is; tolerance :data:`BENDING_TOLERANCE` on each.

    Raises:
        InputError: a bad number of elements or moments not ordered as
            ``0 < moment_unload < moment_max`` with a surface strain at the peak
            of at most :data:`STRAIN_LIMIT`.
    """
    if not (isinstance(elements, int) and elements >= 1):
        raise InputError(f"--elements must be an integer >= 1, got {elements!r}")
    if not (math.isfinite(moment_max) and math.isfinite(moment_unload) and 0 < moment_unload < moment_max):
        raise InputError(f"need 0 < --moment-unload < --moment-max, got {moment_unload} and {moment_max}")
    params = NitinolParameters()
    d, L = 0.03, 1.0
    I = math.pi * d**4 / 64
    ref = SuperelasticWireSections(1, diameter_mm=d, params=params, n_radial=3, n_angular=8)
    k_limit = 2.0 * STRAIN_LIMIT / d
    probe = SuperelasticWireSections(1, diameter_mm=d, params=params, n_radial=3, n_angular=8)
    m_limit = float(probe.evaluate(np.array([[axial_strain_for_zero_force(probe, k_limit), k_limit, 0.0]])).stress[0, 1])
    if moment_max > m_limit:
        raise InputError(f"--moment-max {moment_max} N mm bends the wire past the {STRAIN_LIMIT} surface strain the law "
                         f"supports; give at most {m_limit:.4g} N mm")
    k_max = curvature_for_moment(ref, moment_max, lo=0.0, hi=k_limit)
    k_un = curvature_for_moment(ref, moment_unload, lo=0.0, hi=k_max)

    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), elements)
    model = BeamModel(wm.mesh, BeamSection.circular(d, params), vertex_tags=wm.vertex_tags, prefix="v_nitinol_bend_")
    se = SuperelasticWires(model, diameter_mm=d, params=params)
    model.clamp(START)
    ratio = moment_unload / moment_max

    def amplitude(t: float) -> float:  # 0 -> 1: load to M_max, 1 -> 2: unload to M_unload, 2 -> 3: to zero
        if t <= 1.0:
            return t
        if t <= 2.0:
            return 1.0 - (t - 1.0) * (1.0 - ratio)
        return ratio * (3.0 - t)

    model.add_point_moment(END, [0.0, 0.0, moment_max], amplitude=amplitude)
    opts = StepperOptions(dt_initial=0.1, dt_min=1e-4, dt_max=0.25)
    records, states = [], []
    for t1 in (1.0, 2.0, 3.0):
        records += model.solve_path(t1, opts)
        states.append(_tip_state(model, se, L))
    peak, unl, end = states
    elastic = L / (params.E_A_MPa * I)
    computed = {
        "tip_rotation_peak": peak["rotation"], "tip_rotation_unload": unl["rotation"],
        "tip_rotation_final": end["rotation"], "tip_director_angle_peak": peak["director_angle"],
        "martensite_fraction_peak": peak["martensite"], "martensite_fraction_final": end["martensite"],
        "elastic_ratio_peak": peak["rotation"] / (moment_max * elastic),
        "elastic_ratio_unload": unl["rotation"] / (moment_unload * elastic),
        "steps": len(records), "newton_iterations": int(sum(r.iterations for r in records)),
    }
    reference = {
        "tip_rotation_peak": k_max * L, "tip_rotation_unload": k_un * L, "tip_rotation_final": 0.0,
        "tip_director_angle_peak": math.remainder(k_max * L, 2 * math.pi), "martensite_fraction_final": 0.0,
        "elastic_ratio_peak": k_max * L / (moment_max * elastic),
        "elastic_ratio_unload": k_un * L / (moment_unload * elastic),
    }
    rel = {
        "tip_rotation_peak": abs(peak["rotation"] - k_max * L) / (k_max * L),
        "tip_rotation_unload": abs(unl["rotation"] - k_un * L) / (k_un * L),
        "tip_rotation_final": abs(end["rotation"]) / (k_max * L),
        "tip_director_angle_peak": abs(math.remainder(peak["director_angle"] - k_max * L, 2 * math.pi)),
        "martensite_fraction_final": abs(end["martensite"]),
    }
    rel = _unread_fails(rel)
    return make_result(
        case="nitinol-bending",
        parameters={"elements": elements, "moment_max": moment_max, "moment_unload": moment_unload,
                    "diameter_mm": d, "length_mm": L, "onset_moment": params.sigma_s_L_MPa * I / (d / 2)},
        computed=computed, reference=reference, rel_error=rel, tolerance=BENDING_TOLERANCE,
        notes="reference: kappa(M) L by nested bisection of the section law (same 3 x 8 fibres, N = 0) along the "
              "same moment path; final rotation relative to the peak one; director angle and martensite "
              "fraction absolute; elastic ratios are reported, not checked",
    )
