"""Verification cases of the Yeoh shell (``contour-fenicsx verify yeoh-... | plate-bending``).

Each case builds a small mesh, solves with :class:`~contour_fenicsx.wall.model.WallModel`
and compares with :mod:`contour_fenicsx.wall.analytic`:

* ``yeoh-uniaxial``, ``yeoh-equibiaxial``: a flat sheet stretched by
  prescribed edge displacements (free lateral contraction and thickness);
  nominal stress from the reaction force. Homogeneous states are exact in
  P1, so the error is round-off.
* ``yeoh-balloon``: a closed sphere inflated under volume control (bordered
  Newton), through and past a pressure peak when there is one.
* ``yeoh-cylinder``: a tube with axially fixed ends (plane strain) under
  volume control.
* ``plate-bending``: a clamped circular plate under a small pressure.

The references are the incompressible closed forms with ``--incompressible``
and, otherwise, the exact homogeneous solutions of the nearly incompressible
law (1D root solves), both in :mod:`contour_fenicsx.wall.analytic`.
"""

from __future__ import annotations

import math
from typing import Any

import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.materials import YeohWallParameters
from contour_fenicsx.tags import outlet_tag
from contour_fenicsx.verify import Option, make_result, register
from contour_fenicsx.wall import analytic
from contour_fenicsx.wall.inflation import VolumeControl
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import flat_disc, nearest_vertex, rectangle, sphere, tube

_D = YeohWallParameters()
MATERIAL_OPTIONS = [
    Option("C10", float, _D.C10_MPa, "Yeoh C10 (MPa)"),
    Option("C20", float, _D.C20_MPa, "Yeoh C20 (MPa)"),
    Option("C30", float, _D.C30_MPa, "Yeoh C30 (MPa)"),
    Option("D1", float, _D.D1_per_MPa, "volumetric parameter D1 (1/MPa)"),
    Option("incompressible", bool, False, "J = 1 exactly (compare with the incompressible closed form)", flag=True),
]


def _parameters(C10, C20, C30, D1, thickness) -> YeohWallParameters:
    return YeohWallParameters(C10_MPa=C10, C20_MPa=C20, C30_MPa=C30, D1_per_MPa=D1, thickness_mm=thickness)


def _coef(C10, C20, C30, D1) -> analytic.YeohCoefficients:
    return analytic.YeohCoefficients(C10=C10, C20=C20, C30=C30, D1=D1)


def _material(C10, C20, C30, D1, incompressible) -> dict:
    return {"C10_MPa": C10, "C20_MPa": C20, "C30_MPa": C30, "D1_per_MPa": D1, "incompressible": incompressible}


def _solve_or_raise(model: WallModel, what: str):
    rep = model.solve()
    if not rep.converged:
        raise ConvergenceError(f"{what}: Newton failed ({rep.summary()}); use more load steps")
    return rep


def _vertices_where(model: WallModel, pred) -> np.ndarray:
    x = model.reference_vertex_positions()
    return np.flatnonzero(pred(x)).astype(np.int32)


def _owned_sum(model: WallModel, values: np.ndarray, dofs: np.ndarray) -> float:
    n_owned = len(values)
    d = dofs[dofs < n_owned]
    return model.comm.allreduce(float(np.sum(values[d])), op=MPI.SUM)


def sheet_stretch(*, comm: MPI.Comm, mode: str, stretch: float, C10: float, C20: float, C30: float, D1: float,
                  incompressible: bool, thickness: float = 0.5, step: float = 0.1) -> dict:
    """Stretch a 10 x 5 mm sheet uniaxially or equibiaxially; nominal stress from the reaction."""
    if not stretch > 0:
        raise InputError(f"--stretch must be > 0, got {stretch}")
    lx, ly = 10.0, 5.0
    sm = rectangle(comm, lx=lx, ly=ly, nx=4, ny=2)
    model = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=_parameters(C10, C20, C30, D1, thickness),
                      options=WallOptions(incompressible=incompressible, clamped_tags=(),
                                          pressure_direction="normal"))
    ft = sm.facet_tags
    ux = dolfinx.fem.Constant(sm.mesh, 0.0)
    uy = dolfinx.fem.Constant(sm.mesh, 0.0)
    model.constrain_displacement(facets=ft.find(outlet_tag(1)), components=(0,))
    model.constrain_displacement(facets=ft.find(outlet_tag(2)), components=(0,), value=ux)
    if mode == "uniaxial":
        origin = nearest_vertex(sm.mesh, (0, 0, 0), tol=1e-9)
        model.constrain_displacement(vertices=origin, components=(1,))
    else:
        model.constrain_displacement(facets=ft.find(outlet_tag(3)), components=(1,))
        model.constrain_displacement(facets=ft.find(outlet_tag(4)), components=(1,), value=uy)
    all_v = np.arange(len(model.reference_vertex_positions()), dtype=np.int32)
    model.constrain_displacement(vertices=all_v, components=(2,))
    n = max(1, math.ceil(abs(stretch - 1.0) / step))
    for k in range(1, n + 1):
        lk = 1.0 + (stretch - 1.0) * k / n
        ux.value = (lk - 1.0) * lx  # type: ignore[assignment]  # the setter takes a scalar
        uy.value = (lk - 1.0) * ly  # type: ignore[assignment]  # the setter takes a scalar
        _solve_or_raise(model, f"{mode} stretch {lk:.4g}")
    res = model.static_residual_array()
    right = _vertices_where(model, lambda x: np.abs(x[:, 0] - lx) < 1e-9)
    force = _owned_sum(model, res, model.translation_dofs()[right, 0])
    P = force / (ly * thickness)
    c = _coef(C10, C20, C30, D1)
    computed = {"nominal_stress_MPa": P}
    lam = model.thickness_stretch()
    if lam is not None:
        assert model.lambda3 is not None  # lam is its array
        lam = lam[:model.lambda3.function_space.dofmap.index_map.size_local]  # owned points
        lam_mean = model.comm.allreduce(float(np.sum(lam)), op=MPI.SUM) / model.comm.allreduce(len(lam), op=MPI.SUM)
        computed["thickness_stretch"] = lam_mean
    if incompressible:
        ref = (analytic.uniaxial_stress_incompressible if mode == "uniaxial"
               else analytic.equibiaxial_stress_incompressible)(stretch, c)
        note = "reference: incompressible closed form"
    else:
        ref = (analytic.uniaxial_compressible if mode == "uniaxial" else analytic.equibiaxial_compressible)(stretch, c)[0]
        note = ("reference: exact homogeneous plane-stress state of the nearly incompressible law (1D root solve); "
                "the incompressible closed form would differ by the finite bulk modulus")
    return make_result(
        case=f"yeoh-{mode}",
        parameters={"stretch": stretch, "thickness_mm": thickness, **_material(C10, C20, C30, D1, incompressible)},
        computed=computed, reference={"nominal_stress_MPa": ref}, rel_error=abs(P - ref) / abs(ref),
        tolerance=1e-8, notes=note + "; homogeneous state, exact in P1: the error is round-off")


def _sheet_case(mode: str, default_stretch: float, summary: str):
    """Register ``yeoh-<mode>``: nominal stress at stretch ``l``."""

    def run(*, comm: MPI.Comm, stretch: float = default_stretch, C10: float = _D.C10_MPa, C20: float = _D.C20_MPa, C30: float = _D.C30_MPa, D1: float = _D.D1_per_MPa,
            incompressible: bool = False) -> dict:
        return sheet_stretch(comm=comm, mode=mode, stretch=stretch, C10=C10, C20=C20, C30=C30, D1=D1,
                             incompressible=incompressible)

    run.__name__ = f"run_{mode}"
    run.__doc__ = f"``yeoh-{mode}``: {summary}."
    return register(f"yeoh-{mode}", summary=summary,
                    options=[Option("stretch", float, default_stretch, "stretch l")] + MATERIAL_OPTIONS)(run)


run_uniaxial = _sheet_case("uniaxial", 1.5, "uniaxial stretch of a Yeoh membrane sheet vs the closed-form nominal stress")
run_equibiaxial = _sheet_case("equibiaxial", 1.3, "equibiaxial stretch of a Yeoh membrane sheet vs the closed form")


def _inflate(model: WallModel, volume_form, stretches, power: int):
    """Volume-controlled path through ``stretches``; returns ``[(l, p)]`` with l from the volume ratio."""
    vc = VolumeControl(model, volume_form, atol=1e-9 * max(1.0, float(model.parameters.C10_MPa)))
    try:
        V0 = vc.volume()
        curve = []
        for lk in stretches:
            pt = vc.solve(V0 * lk**power)
            curve.append(((pt.volume / V0) ** (1.0 / power), pt.pressure))
    finally:
        vc.destroy()
    return curve


def _peak(curve):
    """Pressure maximum of a sampled curve (parabola through the top three samples), or None at an end."""
    p = np.array([c[1] for c in curve])
    i = int(np.argmax(p))
    if i == 0 or i == len(p) - 1:
        return None
    x = np.array([curve[j][0] for j in (i - 1, i, i + 1)])
    y = p[i - 1:i + 2]
    a, b, c = np.polyfit(x, y, 2)
    xm = -b / (2 * a)
    return float(xm), float(np.polyval([a, b, c], xm))


def _sphere_constraints(model: WallModel, radius: float) -> None:
    tol = 1e-8 * radius
    for pole in ((0, 0, radius), (0, 0, -radius)):
        model.constrain_displacement(vertices=nearest_vertex(model.mesh, pole, tol=tol), components=(0, 1))
    model.constrain_displacement(vertices=nearest_vertex(model.mesh, (radius, 0, 0), tol=tol), components=(1, 2))


@register("yeoh-balloon", summary="volume-controlled inflation of a thin Yeoh sphere vs p = (4H/R)(1/l - 1/l^7) W1",
          options=[Option("stretch", float, 1.5, "final stretch l"),
                   Option("radius", float, 10.0, "sphere radius R (mm)"),
                   Option("thickness", float, 0.1, "wall thickness H (mm)"),
                   Option("subdivisions", int, 4, "icosphere subdivisions (20 * 4^n triangles)"),
                   Option("step", float, 0.05, "stretch increment of the volume-controlled path")]
          + MATERIAL_OPTIONS)
def run_balloon(*, comm: MPI.Comm, stretch: float = 1.5, radius: float = 10.0, thickness: float = 0.1,
                subdivisions: int = 4, step: float = 0.05, C10: float = _D.C10_MPa, C20: float = _D.C20_MPa, C30: float = _D.C30_MPa, D1: float = _D.D1_per_MPa,
                incompressible: bool = False) -> dict:
    """``yeoh-balloon``: pressure at stretch ``l`` (and the peak when the path passes one)."""
    if not stretch > 1.0:
        raise InputError(f"--stretch must be > 1 for inflation, got {stretch}")
    for name, v in (("radius", radius), ("thickness", thickness), ("step", step)):
        if not v > 0:
            raise InputError(f"--{name} must be > 0, got {v}")
    sm = sphere(comm, radius=radius, subdivisions=subdivisions)
    model = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=_parameters(C10, C20, C30, D1, thickness),
                      options=WallOptions(incompressible=incompressible, clamped_tags=()))
    _sphere_constraints(model, radius)
    n = max(1, math.ceil((stretch - 1.0) / step))
    curve = _inflate(model, model.volume_form, [1.0 + (stretch - 1.0) * k / n for k in range(1, n + 1)], 3)
    l_fe, p_fe = curve[-1]
    c = _coef(C10, C20, C30, D1)
    f = analytic.balloon_pressure_incompressible if incompressible else analytic.balloon_pressure_compressible
    ref = f(stretch, radius, thickness, c)
    computed = {"pressure_MPa": p_fe, "stretch": l_fe, "curve": [[float(a), float(b)] for a, b in curve]}
    reference: dict[str, Any] = {"pressure_MPa": ref}
    rel = {"pressure_MPa": abs(p_fe - ref) / abs(ref)}
    pk = _peak(curve)
    if pk is not None:
        computed["peak"] = {"stretch": pk[0], "pressure_MPa": pk[1]}
        if incompressible and C20 == 0 and C30 == 0:
            lp, pn = analytic.neo_hookean_balloon_peak()
            reference["peak"] = {"stretch": lp, "pressure_MPa": pn * 2 * C10 * thickness / radius}
            rel["peak_pressure_MPa"] = abs(pk[1] - reference["peak"]["pressure_MPa"]) / reference["peak"]["pressure_MPa"]
            rel["peak_stretch"] = abs(pk[0] - lp) / lp
    h = 1.05 * radius / 2**subdivisions  # icosphere edge length
    return make_result(
        case="yeoh-balloon",
        parameters={"stretch": stretch, "radius_mm": radius, "thickness_mm": thickness, "subdivisions": subdivisions,
                    "n_triangles": 20 * 4**subdivisions, **_material(C10, C20, C30, D1, incompressible)},
        computed=computed, reference=reference, rel_error=rel, tolerance=max(2e-4, 0.5 * (h / radius) ** 2),
        notes="volume control (bordered Newton); stretch from the enclosed volume; flat facets on the sphere give "
              "an O(h^2) error, measured 0.22 (h/R)^2 (tolerance 0.5 (h/R)^2); " + ("incompressible closed form" if incompressible else
                                      "reference: exact homogeneous nearly incompressible state (1D root solve)"))


@register("yeoh-cylinder", summary="volume-controlled inflation of a thin Yeoh tube in plane strain vs its closed form",
          options=[Option("stretch", float, 1.3, "final hoop stretch l"),
                   Option("radius", float, 5.0, "tube radius R (mm)"),
                   Option("thickness", float, 0.1, "wall thickness H (mm)"),
                   Option("n_around", int, 48, "elements around the circumference (multiple of 4)"),
                   Option("step", float, 0.05, "stretch increment")] + MATERIAL_OPTIONS)
def run_cylinder(*, comm: MPI.Comm, stretch: float = 1.3, radius: float = 5.0, thickness: float = 0.1,
                 n_around: int = 48, step: float = 0.05, C10: float = _D.C10_MPa, C20: float = _D.C20_MPa, C30: float = _D.C30_MPa, D1: float = _D.D1_per_MPa,
                 incompressible: bool = False) -> dict:
    """``yeoh-cylinder``: pressure at hoop stretch ``l`` with axial stretch 1."""
    if not stretch > 1.0:
        raise InputError(f"--stretch must be > 1 for inflation, got {stretch}")
    length = 2.0 * radius
    n_along = max(2, round(length / (2 * np.pi * radius / n_around)))
    sm = tube(comm, radius=radius, length=length, n_around=n_around, n_along=n_along)
    model = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=_parameters(C10, C20, C30, D1, thickness),
                      options=WallOptions(incompressible=incompressible, clamped_tags=()))
    ft = sm.facet_tags
    for k in (1, 2):
        model.constrain_displacement(facets=ft.find(outlet_tag(k)), components=(2,))
    tol = 1e-8 * radius
    for p in ((radius, 0, 0), (-radius, 0, 0)):
        model.constrain_displacement(vertices=nearest_vertex(sm.mesh, p, tol=tol), components=(1,))
    model.constrain_displacement(vertices=nearest_vertex(sm.mesh, (0, radius, 0), tol=tol), components=(0,))
    n = max(1, math.ceil((stretch - 1.0) / step))
    vform = model.enclosed_volume_form(axis=(0, 0, 1))
    curve = _inflate(model, vform, [1.0 + (stretch - 1.0) * k / n for k in range(1, n + 1)], 2)
    l_fe, p_fe = curve[-1]
    c = _coef(C10, C20, C30, D1)
    f = analytic.cylinder_pressure_incompressible if incompressible else analytic.cylinder_pressure_compressible
    ref = f(stretch, radius, thickness, c)
    h = 2 * np.pi * radius / n_around
    return make_result(
        case="yeoh-cylinder",
        parameters={"stretch": stretch, "radius_mm": radius, "thickness_mm": thickness, "n_around": n_around,
                    **_material(C10, C20, C30, D1, incompressible)},
        computed={"pressure_MPa": p_fe, "stretch": l_fe},
        reference={"pressure_MPa": ref}, rel_error=abs(p_fe - ref) / abs(ref),
        tolerance=1e-4 + 0.05 * (h / radius) ** 2,
        notes="ends held axially (plane strain, free rotation); volume control; polygonal section: error measured "
              "below 0.016 (h/R)^2 (tolerance 1e-4 + 0.05 (h/R)^2)")


def plate_deflection(*, comm: MPI.Comm, radius: float, thickness: float, edge_length: float, C10: float,
                     C20: float, C30: float, D1: float, incompressible: bool, degree: int = 1,
                     bending: str = "hhj") -> dict:
    """Centre deflection of the clamped circular plate under a small pressure, and its reference."""
    sm = flat_disc(comm, radius=radius, h=edge_length)
    model = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=_parameters(C10, C20, C30, D1, thickness),
                      options=WallOptions(incompressible=incompressible, pressure_direction="normal",
                                          degree=degree, bending=bending))
    c = _coef(C10, C20, C30, D1)
    D = analytic.plate_modulus(thickness, c, incompressible=incompressible)
    # small load: reference deflection 1e-2 of the thickness (membrane coupling ~1e-4 relative)
    p = 1e-2 * thickness * 64.0 * D / radius**4
    w_ref = analytic.clamped_plate_deflection(p, radius, D)
    model.set_pressure(p)
    solver = model.solver()
    # the residual floor is round-off of the (much stiffer) membrane rows: converge relative to the load
    solver.snes.setTolerances(atol=1e-12 * p * radius**2, rtol=1e-6)
    rep = model.solve()
    v = nearest_vertex(sm.mesh, (0, 0, 0), tol=1e-9 * radius)
    own = v[v < sm.mesh.topology.index_map(0).size_local]
    w_loc = float(model.U.x.array[model.translation_dofs()[own[0], 2]]) if len(own) else 0.0
    w = comm.allreduce(w_loc, op=MPI.SUM)
    n_cells = sm.mesh.topology.index_map(2).size_global
    return {"w": w, "w_ref": w_ref, "pressure": p, "D": D, "converged": rep.converged, "n_triangles": n_cells,
            "report": rep}


@register("plate-bending", summary="clamped circular plate under pressure vs w = p a^4 / (64 D)",
          options=[Option("radius", float, 10.0, "plate radius a (mm)"),
                   Option("thickness", float, 0.1, "plate thickness t (mm)"),
                   Option("edge_length", float, 0.625, "target mesh edge length (mm)")] + MATERIAL_OPTIONS)
def run_plate(*, comm: MPI.Comm, radius: float = 10.0, thickness: float = 0.1, edge_length: float = 0.625,
              C10: float = _D.C10_MPa, C20: float = _D.C20_MPa, C30: float = _D.C30_MPa, D1: float = _D.D1_per_MPa, incompressible: bool = False) -> dict:
    """``plate-bending``: small-deflection centre deflection (Kirchhoff-Love, HHJ on P1)."""
    for name, v in (("radius", radius), ("thickness", thickness), ("edge_length", edge_length)):
        if not v > 0:
            raise InputError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if edge_length > radius / 2:
        raise InputError(f"--edge-length {edge_length} is too coarse for radius {radius}; use at most radius / 2")
    r = plate_deflection(comm=comm, radius=radius, thickness=thickness, edge_length=edge_length, C10=C10, C20=C20,
                         C30=C30, D1=D1, incompressible=incompressible)
    err = abs(r["w"] - r["w_ref"]) / r["w_ref"]
    h_rel = edge_length / radius
    return make_result(
        case="plate-bending",
        parameters={"radius_mm": radius, "thickness_mm": thickness, "edge_length_mm": edge_length,
                    "n_triangles": r["n_triangles"], "pressure_MPa": r["pressure"],
                    **_material(C10, C20, C30, D1, incompressible)},
        computed={"center_deflection_mm": r["w"]},
        reference={"center_deflection_mm": r["w_ref"], "bending_stiffness_Nmm": r["D"]},
        rel_error=err, tolerance=max(2e-3, 6.0 * h_rel**2), converged=r["converged"],
        notes="Kirchhoff plate, D of the linearized Yeoh law (mu = 2 C10, K = 2/D1); unstructured mesh; "
              "observed O(h^2), error about 4.2 (h/a)^2 (tolerance 6 (h/a)^2); deflection 1e-2 t keeps the membrane coupling at ~1e-4")


__all__ = ["plate_deflection", "run_balloon", "run_cylinder", "run_equibiaxial", "run_plate", "run_uniaxial",
           "sheet_stretch"]
