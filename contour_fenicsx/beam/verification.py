"""Beam verification cases (``contour-fenicsx verify CASE``), also used by the tests.

Every case builds its wire with :mod:`contour_fenicsx.beam.meshes`, solves it
with :class:`~contour_fenicsx.beam.BeamModel` (adaptive load stepping, every
step checked) and compares with a reference the package computes itself or
with literature values (``bend45``). Tolerances are stated per case and tied
to the mesh: they are a priori bounds ``C h^p`` with ``p`` the observed order
of the discretization (2 for P1 with one Gauss point, 4 for P2 on curved P2
cells), the constants ``C`` measured once with a margin of about 2
(``docs/beam.md`` lists the measurements and the commands).
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.meshes import END, START, curve_mesh, helix, helix_length, straight_line
from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.beam.references import (
    elastica_tip_load,
    helix_axial_torque_rotation,
    rollup_tip,
    timoshenko_tip_deflection,
)
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.solvers import StepperOptions
from contour_fenicsx.verify import Option, make_result, register

_DEGREE = Option("degree", int, 1, "polynomial degree of (u, dtheta) and of the geometry (1 or 2)", choices=(1, 2))


def _check_elements(n: int, minimum: int = 1) -> None:
    if not isinstance(n, int) or n < minimum:
        raise InputError(f"--elements must be an integer >= {minimum}, got {n!r}")


def _vertex_state(model: BeamModel, tag: int) -> tuple[np.ndarray, np.ndarray]:
    """Position and total rotation of the (single) vertex with ``tag``, on every rank."""
    verts = model.vertices(tag)
    owned = verts[verts < model.owned_vertices]
    item = None
    if len(owned):
        item = (model.vertex_positions()[owned[0]], model.vertex_rotations()[owned[0]])
    for got in model.comm.allgather(item):
        if got is not None:
            return np.array(got[0]), np.array(got[1])
    raise InputError(f"vertex tag {tag} has no owned vertex")  # pragma: no cover


def _run(model: BeamModel, t1: float = 1.0, steps: int = 10) -> dict:
    recs = model.solve_path(t1, StepperOptions(dt_initial=t1 / steps, dt_min=t1 * 1e-5, dt_max=t1))
    return {"steps": len(recs), "newton_iterations": int(sum(r.iterations for r in recs))}


def _unit_section(EA: float = 1e7, GA: float = 1e7) -> BeamSection:
    """EI = GJ = 1 and (nearly) rigid axial and shear directions, as the elastica assumes."""
    return BeamSection(EA_N=EA, GA2_N=GA, GA3_N=GA, GJ_Nmm2=1.0, EI2_Nmm2=1.0, EI3_Nmm2=1.0)


# --------------------------------------------------------------------- rollup
@register(
    "rollup",
    summary="cantilever rolled up by an end moment M = 2 pi T EI / L into T turns of a circle",
    options=[
        Option("turns", float, 1.0, "number of turns T (any real number; 1 = full circle)"),
        Option("elements", int, 20, "number of elements"),
        _DEGREE,
    ],
)
def rollup(*, comm: MPI.Comm, turns: float = 1.0, elements: int = 20, degree: int = 1) -> dict:
    """Tip position against the exact circle; ``rel_error`` = tip distance / L.

    With the element angle ``D = 2 pi T / N``: tolerance ``D^2 / (12 pi |T|)``
    (P1: the discrete arc is a polygon of chords of length ``h`` on a circle
    of radius ``R (1 + D^2/24)``) or ``D^4 / 2000`` (P2), both about 2-3 times
    the measured errors at ``T = 1/4, 1/2``; integer turns close exactly.
    """
    _check_elements(elements)
    if not math.isfinite(turns):
        raise InputError(f"--turns must be finite, got {turns}")
    L = 1.0
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), elements, degree=degree)
    model = BeamModel(wm.mesh, _unit_section(EA=1e4, GA=1e4), vertex_tags=wm.vertex_tags, prefix="v_rollup_")
    model.clamp(START)
    M = 2.0 * math.pi * turns / L
    model.add_point_moment(END, [0.0, 0.0, M])
    info = _run(model, steps=max(4, int(math.ceil(abs(turns) * 8))))
    x, R = _vertex_state(model, END)
    ref = rollup_tip(turns, L)
    err = float(np.linalg.norm(x - ref) / L)
    delta = 2.0 * math.pi * abs(turns) / elements
    tol = delta**2 / (12.0 * math.pi * max(abs(turns), 1e-12)) if degree == 1 else delta**4 / 2000.0
    tol = max(tol, 1e-9)
    return make_result(
        case="rollup", parameters={"turns": turns, "elements": elements, "degree": degree},
        computed={"tip_position": x.tolist(), "tip_rotation_mod_2pi": float(np.arctan2(R[1, 0], R[0, 0])),
                  "strain_energy": model.strain_energy(), **info},
        reference={"tip_position": ref.tolist(), "tip_rotation_mod_2pi": float(math.remainder(2 * math.pi * turns,
                                                                                            2 * math.pi)),
                   "strain_energy": 0.5 * M**2 * L},
        rel_error=err, tolerance=tol,
        notes="L = 1, EI = 1, EA = GA = 1e4; end moment about +z applied in load steps (|dtheta| <= 1 per step)",
    )


# ----------------------------------------------------------- elastica (Mattiasson)
def _cantilever(comm, load_parameter: float, elements: int, degree: int) -> tuple[dict, dict]:
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), elements, degree=degree)
    model = BeamModel(wm.mesh, _unit_section(), vertex_tags=wm.vertex_tags, prefix="v_cantilever_")
    model.clamp(START)
    model.add_point_force(END, [0.0, load_parameter, 0.0])
    info = _run(model, steps=max(5, int(math.ceil(load_parameter))))
    x, R = _vertex_state(model, END)
    computed = {"u_over_L": float(1.0 - x[0]), "w_over_L": float(x[1]),
                "tip_rotation": float(np.arctan2(R[1, 0], R[0, 0]))}
    return computed, info


@register(
    "cantilever-tip-load",
    summary="Mattiasson cantilever under a tip load of fixed direction against the elastica (elliptic integrals)",
    options=[
        Option("load_parameter", float, 1.0, "PL^2/EI (> 0)"),
        Option("elements", int, 16, "number of elements"),
        _DEGREE,
        Option("study", bool, False, "also solve with 2N and 4N elements and report the observed order", flag=True),
    ],
)
def cantilever_tip_load(*, comm: MPI.Comm, load_parameter: float = 1.0, elements: int = 16, degree: int = 1,
                        study: bool = False) -> dict:
    """``computed``: ``u_over_L`` (shortening), ``w_over_L`` (deflection), ``tip_rotation``.

    Reference: inextensible, shear-rigid elastica for any ``PL^2/EI``
    (:func:`~contour_fenicsx.beam.references.elastica_tip_load`). The model
    uses EA = GA = 1e7 EI/L^2, which adds a relative deflection of about
    ``1e-7 PL^2/EI``. Tolerance on each relative error: ``1.25 / N^2`` (P1) or
    ``0.2 / N^4 + 1e-6`` (P2) for ``PL^2/EI <= 10`` (2 times the largest
    errors measured for 0.01 <= PL^2/EI <= 30).
    """
    _check_elements(elements)
    ref = elastica_tip_load(load_parameter)
    refd = {"u_over_L": ref.u_over_L, "w_over_L": ref.w_over_L, "tip_rotation": ref.tip_rotation}
    computed, info = _cantilever(comm, load_parameter, elements, degree)
    rel = {k: abs(computed[k] - refd[k]) / abs(refd[k]) for k in refd}
    if study:
        errs = [max(rel.values())]
        for n in (2 * elements, 4 * elements):
            c, _ = _cantilever(comm, load_parameter, n, degree)
            errs.append(max(abs(c[k] - refd[k]) / abs(refd[k]) for k in refd))
        computed["study_max_rel_errors"] = errs
        computed["observed_order"] = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    tol = 1.25 / elements**2 if degree == 1 else 0.2 / elements**4 + 1e-6
    computed.update(info)
    return make_result(
        case="cantilever-tip-load",
        parameters={"load_parameter": load_parameter, "elements": elements, "degree": degree},
        computed=computed, reference=refd, rel_error=rel, tolerance=tol,
        notes="L = 1, EI = GJ = 1, EA = GA = 1e7; reference: inextensible elastica by elliptic integrals",
    )


# ------------------------------------------------------------------ bend45
#: Literature tip positions of the 45-degree bend in the frame of ``bend45``
#: (Simo & Vu-Quoc 1986, Part II, example 7.5: 8 linear elements with one-point
#: quadrature, the discretization of ``--elements 8 --degree 1``; and Bathe &
#: Bolourchi 1979 as quoted there). See docs/beam.md for where they were found.
BEND45_SIMO_VU_QUOC = {300.0: (22.33, 58.84, 40.08), 600.0: (15.79, 47.23, 53.37)}
BEND45_BATHE_BOLOURCHI = {300.0: (22.5, 59.2, 39.5), 600.0: (15.9, 47.2, 53.4)}


@register(
    "bend45",
    summary="Bathe-Bolourchi 45-degree bend (R = 100, unit square section) under a tip load along +z",
    options=[
        Option("load", float, 600.0, "tip load P, along +z"),
        Option("elements", int, 8, "number of elements"),
        _DEGREE,
    ],
)
def bend45(*, comm: MPI.Comm, load: float = 600.0, elements: int = 8, degree: int = 1) -> dict:
    """Tip position ``[x, y, z]``: clamp at the origin, arc centre (100, 0, 0), initial tip (29.29, 70.71, 0).

    Section: E = 1e7, nu = 0, A = 1, EI = GJ = 833333.33, GA = 5e6 (shear
    coefficient 1). Reference (P = 300, 600): Simo & Vu-Quoc's tip position
    with 8 linear one-point elements. ``rel_error`` = distance / tip
    displacement; tolerance 1e-3 for the same discretization (8 P1 elements:
    their 2-decimal rounding and load path), else 1e-2 (8 elements differ from
    the converged tip by 0.4% of the displacement, measured). Bathe &
    Bolourchi's values are reported alongside. Other loads: no reference.
    """
    _check_elements(elements)
    R = 100.0

    def arc(s):
        phi = np.asarray(s) * math.pi / 4.0
        return np.stack([R - R * np.cos(phi), R * np.sin(phi), np.zeros_like(phi)], axis=1)

    wm = curve_mesh(comm, arc, elements, degree=degree)
    E = 1e7
    section = BeamSection(EA_N=E, GA2_N=E / 2, GA3_N=E / 2, GJ_Nmm2=E / 12, EI2_Nmm2=E / 12, EI3_Nmm2=E / 12,
                          label="unit square, E = 1e7, nu = 0, J = 1/6")
    model = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, prefix="v_bend45_")
    model.clamp(START)
    model.add_point_force(END, [0.0, 0.0, load])
    info = _run(model, steps=max(5, int(math.ceil(abs(load) / 60.0))))
    x, _ = _vertex_state(model, END)
    x0 = arc(np.array([1.0]))[0]
    computed = {"tip_position": x.tolist(), "tip_displacement": (x - x0).tolist(), **info}
    params = {"load": load, "elements": elements, "degree": degree}
    key = float(load)
    if key not in BEND45_SIMO_VU_QUOC:
        return make_result(case="bend45", parameters=params, computed=computed, reference=None, rel_error=None,
                           tolerance=None,
                           notes="literature tip positions are known here for P = 300 and 600 only; passed = converged")
    ref = np.asarray(BEND45_SIMO_VU_QUOC[key])
    bb = np.asarray(BEND45_BATHE_BOLOURCHI[key])
    disp = np.linalg.norm(ref - x0)
    err = float(np.linalg.norm(x - ref) / disp)
    computed["rel_distance_to_bathe_bolourchi"] = float(np.linalg.norm(x - bb) / disp)
    same = elements == 8 and degree == 1
    return make_result(
        case="bend45", parameters=params, computed=computed,
        reference={"tip_position": ref.tolist(), "source": "Simo & Vu-Quoc 1986, 8 linear elements",
                   "bathe_bolourchi_1979": bb.tolist()},
        rel_error=err, tolerance=1e-3 if same else 1e-2,
        notes="rel_error = |x - x_ref| / |x_ref - x_0|; the reference is itself an 8-element solution",
    )


# ------------------------------------------------------------------ torsion
@register(
    "torsion",
    summary="straight cantilever twisted by an end torque T: twist angle T L / GJ, any number of turns",
    options=[
        Option("turns", float, 3.0, "twist angle in turns (T = 2 pi turns GJ / L)"),
        Option("elements", int, 10, "number of elements"),
        _DEGREE,
    ],
)
def torsion(*, comm: MPI.Comm, turns: float = 3.0, elements: int = 10, degree: int = 1) -> dict:
    """Twist from the accumulated curvature (``int K_1 ds``, not limited to 2 pi) and the tip director.

    Exact for any mesh (uniform twist); tolerance 1e-8 on both.
    """
    _check_elements(elements)
    L = 1.0
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), elements, degree=degree)
    section = BeamSection.circular(0.05, NitinolParameters())
    model = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, prefix="v_torsion_")
    model.clamp(START)
    phi = 2.0 * math.pi * turns
    T = phi * section.GJ_Nmm2 / L
    model.add_point_moment(END, [T, 0.0, 0.0])
    info = _run(model, steps=max(4, int(math.ceil(abs(phi) / 0.8))))
    kappa = model.kappa_n.values  # (cells, points, 3)
    owned = model.mesh.topology.index_map(1).size_local
    twist = model.comm.allreduce(float(np.sum(kappa[:owned, :, 0].mean(axis=1))) * (L / elements), op=MPI.SUM)
    _, R = _vertex_state(model, END)
    director_angle = float(np.arctan2(R[2, 1], R[1, 1]))
    ref_mod = float(math.remainder(phi, 2.0 * math.pi))
    err = {"twist": abs(twist - phi) / abs(phi) if phi else abs(twist),
           "director_angle": abs(math.remainder(director_angle - ref_mod, 2 * math.pi))}
    return make_result(
        case="torsion", parameters={"turns": turns, "elements": elements, "degree": degree},
        computed={"twist": twist, "director_angle_mod_2pi": director_angle, **info},
        reference={"twist": phi, "director_angle_mod_2pi": ref_mod}, rel_error=err, tolerance=1e-8,
        notes="round Nitinol wire d = 0.05 mm, L = 1 mm; rel_error of the director angle is absolute (rad)",
    )


# ---------------------------------------------------------------- helix torsion
@register(
    "helix-torsion",
    summary="helical spring under an axial end torque: linear rotation T L (cos^2 a / EI + sin^2 a / GJ)",
    options=[
        Option("turns", float, 3.0, "number of helix turns"),
        Option("elements", int, 24, "elements per turn"),
        Option("pitch_angle_deg", float, 15.0, "pitch angle a of the helix (degrees)"),
        _DEGREE,
    ],
)
def helix_torsion(*, comm: MPI.Comm, turns: float = 3.0, elements: int = 24, pitch_angle_deg: float = 15.0,
                  degree: int = 1) -> dict:
    """A Nitinol coil (radius 1 mm, wire 0.1 mm) clamped at one end, torque about the axis at the other.

    The torque gives an end rotation of 1e-4 rad (linear regime). With
    ``h = 2 pi / N`` (``N`` elements per turn) the tolerance is ``0.08 h^2``
    (P1 on straight segments) or ``7e-4 h^4`` (P2 on curved cells): twice
    the largest constants measured for pitch angles 5-75 degrees.
    """
    _check_elements(elements, 3)
    if not (turns > 0 and 0 < pitch_angle_deg < 90):
        raise InputError("need --turns > 0 and 0 < --pitch-angle-deg < 90")
    radius = 1.0
    a = math.radians(pitch_angle_deg)
    pitch = 2.0 * math.pi * radius * math.tan(a)
    n = max(1, int(round(elements * turns)))
    wm = curve_mesh(comm, helix(radius, pitch, turns), n, degree=degree)
    section = BeamSection.circular(0.1, NitinolParameters())
    model = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, prefix="v_helix_")
    model.clamp(START)
    Lw = helix_length(radius, pitch, turns)
    phi_ref = 1e-4
    T = phi_ref / helix_axial_torque_rotation(1.0, Lw, a, section.EI2_Nmm2, section.GJ_Nmm2)
    model.add_point_moment(END, [0.0, 0.0, T])
    info = _run(model, steps=1)
    _, R = _vertex_state(model, END)
    phi = float(_so3.logm(R[None])[0][2])
    err = abs(phi - phi_ref) / phi_ref
    h = 2.0 * math.pi / elements
    tol = 0.08 * h**2 if degree == 1 else 7e-4 * h**4
    return make_result(
        case="helix-torsion",
        parameters={"turns": turns, "elements": elements, "pitch_angle_deg": pitch_angle_deg, "degree": degree},
        computed={"end_rotation": phi, "torque_Nmm": T, **info}, reference={"end_rotation": phi_ref},
        rel_error=err, tolerance=tol,
        notes="coil radius 1 mm, wire d = 0.1 mm (paper's Nitinol); reference: linear helical spring formula",
    )


# ------------------------------------------------------------------ Timoshenko
@register(
    "timoshenko",
    summary="small-deflection cantilever with shear: tip deflection P L^3 / (3 EI) + P L / (k G A)",
    options=[
        Option("elements", int, 16, "number of elements"),
        Option("slenderness", float, 5.0, "L / d of the round wire (shear matters for small values)"),
        _DEGREE,
    ],
)
def timoshenko(*, comm: MPI.Comm, elements: int = 16, slenderness: float = 5.0, degree: int = 1) -> dict:
    """Round Nitinol bar (d = 1 mm), tip load giving a deflection of 1e-5 L.

    P1 with one Gauss point has the classical nodal error ``-P L^3 / (12 EI N^2)``
    (relative ``0.245 / N^2`` at L/d = 5): tolerance ``0.3 / N^2``. P2 with two
    Gauss points is exact for this load: tolerance ``1e-6`` (the 1e-5
    deflection adds a geometric nonlinearity of order 1e-10).
    """
    _check_elements(elements)
    if not slenderness > 0:
        raise InputError(f"--slenderness must be > 0, got {slenderness}")
    d = 1.0
    L = slenderness * d
    section = BeamSection.circular(d, NitinolParameters())
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), elements, degree=degree)
    model = BeamModel(wm.mesh, section, vertex_tags=wm.vertex_tags, prefix="v_timoshenko_")
    model.clamp(START)
    w_target = 1e-5 * L
    P = w_target / timoshenko_tip_deflection(1.0, L, section.EI3_Nmm2, section.GA2_N)
    model.add_point_force(END, [0.0, P, 0.0])
    info = _run(model, steps=1)
    x, _ = _vertex_state(model, END)
    w = float(x[1])
    bending_only = P * L**3 / (3 * section.EI3_Nmm2)
    err = abs(w - w_target) / w_target
    tol = 0.3 / elements**2 if degree == 1 else 1e-6
    return make_result(
        case="timoshenko", parameters={"elements": elements, "slenderness": slenderness, "degree": degree},
        computed={"tip_deflection": w, "load_N": P, **info},
        reference={"tip_deflection": w_target, "shear_part": (w_target - bending_only) / w_target},
        rel_error=err, tolerance=tol,
        notes="Cowper's shear coefficient for the round section; shear_part = share of the shear deflection",
    )
