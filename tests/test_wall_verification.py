"""Verification of the Yeoh shell against closed forms (the same functions as ``contour-fenicsx verify``)."""

from __future__ import annotations

import math

import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.materials import YeohWallParameters
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions
from contour_fenicsx.tags import outlet_tag
from contour_fenicsx.verify import load_cases
from contour_fenicsx.wall import analytic
from contour_fenicsx.wall import verification as v
from contour_fenicsx.wall.model import WallModel, WallOptions
from contour_fenicsx.wall.surfaces import rectangle

TABLE = {"C10": 0.8, "C20": 2.2, "C30": 6.0, "D1": 0.04}


def test_cases_registered():
    cases = load_cases()
    for name in ("yeoh-uniaxial", "yeoh-equibiaxial", "yeoh-balloon", "yeoh-cylinder", "plate-bending"):
        assert name in cases
        names = {o.name for o in cases[name].options}
        assert {"C10", "C20", "C30", "D1", "incompressible"} <= names
    assert {"stretch", "radius", "thickness"} <= {o.name for o in cases["yeoh-balloon"].options}


@pytest.mark.mpi
@pytest.mark.parametrize("incompressible", [True, False])
@pytest.mark.parametrize("case, stretch", [(v.run_uniaxial, 1.8), (v.run_equibiaxial, 1.3)])
def test_sheet_nominal_stress(comm, case, stretch, incompressible):
    r = case(comm=comm, stretch=stretch, incompressible=incompressible, C10=0.5, C20=1.0, C30=3.0, D1=0.04)
    assert r["passed"], r
    assert r["rel_error"] < 1e-9
    # nearly incompressible: the sheet thins less than J = 1 would make it (finite bulk modulus)
    if not incompressible:
        assert 0 < r["computed"]["thickness_stretch"] < 1


def test_compressible_differs_from_incompressible_at_large_stretch(comm):
    """The table's D1 is far from incompressible at stretch 2 (engineering notes: 67 vs 286 MPa)."""
    a = v.run_uniaxial(comm=comm, stretch=2.0, **TABLE)
    b = v.run_uniaxial(comm=comm, stretch=2.0, incompressible=True, **TABLE)
    assert a["passed"] and b["passed"]
    assert a["computed"]["nominal_stress_MPa"] == pytest.approx(67.44, rel=1e-3)
    assert b["computed"]["nominal_stress_MPa"] == pytest.approx(285.6, rel=1e-9)


def test_balloon_incompressible(comm):
    r = v.run_balloon(comm=comm, stretch=1.4, subdivisions=3, step=0.1, incompressible=True, **TABLE)
    assert r["passed"], r
    assert r["computed"]["stretch"] == pytest.approx(1.4, rel=1e-9)
    # O(h^2) facet error measured 0.22 (h/R)^2
    assert r["rel_error"]["pressure_MPa"] < 6e-3


def test_balloon_neo_hookean_through_the_peak(comm):
    """Volume control passes the neo-Hookean pressure maximum at l = 7^(1/6)."""
    r = v.run_balloon(comm=comm, stretch=1.8, subdivisions=3, step=0.05, incompressible=True, C10=0.8, C20=0.0,
                      C30=0.0)
    assert r["passed"], r
    curve = np.array(r["computed"]["curve"])
    assert curve[-1, 1] < curve[:, 1].max()  # the path went over the top
    assert r["computed"]["peak"]["stretch"] == pytest.approx(7 ** (1 / 6), rel=5e-3)
    assert r["rel_error"]["peak_pressure_MPa"] < 6e-3


def test_balloon_compressible_has_no_peak_with_table_values(comm):
    r = v.run_balloon(comm=comm, stretch=1.6, subdivisions=2, step=0.15, **TABLE)
    assert r["passed"], r
    p = np.array(r["computed"]["curve"])[:, 1]
    assert np.all(np.diff(p) > 0)


@pytest.mark.parametrize("incompressible", [True, False])
def test_cylinder_inflation(comm, incompressible):
    r = v.run_cylinder(comm=comm, stretch=1.25, n_around=24, step=0.125, incompressible=incompressible, **TABLE)
    assert r["passed"], r
    assert r["rel_error"] < 2e-3


def test_plate_converges_at_second_order(comm):
    errs = []
    for n in (4, 8, 16):
        r = v.plate_deflection(comm=comm, radius=10.0, thickness=0.1, edge_length=10.0 / n, incompressible=True,
                               **TABLE)
        assert r["converged"]
        errs.append(abs(r["w"] / r["w_ref"] - 1))
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert errs[-1] < 0.025
    assert min(orders) > 1.7, (errs, orders)


@pytest.mark.mpi
def test_plate_bending_case_serial_and_parallel_agree(comm, serial_section):
    r = v.run_plate(comm=comm, edge_length=1.25, **TABLE)
    assert r["passed"], r
    if comm.size > 1:
        with serial_section(comm):
            s = v.run_plate(comm=MPI.COMM_SELF, edge_length=1.25, **TABLE)
        assert r["computed"]["center_deflection_mm"] == pytest.approx(s["computed"]["center_deflection_mm"],
                                                                      rel=1e-8)


@pytest.mark.mpi
def test_balloon_serial_and_parallel_agree(comm, serial_section):
    kw = dict(stretch=1.3, subdivisions=2, step=0.15, **TABLE)
    r = v.run_balloon(comm=comm, **kw)
    assert r["passed"], r
    if comm.size > 1:
        with serial_section(comm):
            s = v.run_balloon(comm=MPI.COMM_SELF, **kw)
        assert r["computed"]["pressure_MPa"] == pytest.approx(s["computed"]["pressure_MPa"], rel=1e-9)


def test_large_rotation_cantilever_strip(comm):
    """A narrow strip under a tip force, PL^2/EI = 10: Mattiasson's elastica (u/L, w/L) = (0.55500, 0.81061)."""
    L, t, b = 10.0, 0.1, 0.1
    sm = rectangle(comm, lx=L, ly=b, nx=20, ny=2)
    m = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags, parameters=YeohWallParameters(thickness_mm=t),
                  options=WallOptions(incompressible=True, clamped_tags=(outlet_tag(1),),
                                      pressure_direction="normal"))
    EI = 3 * 2 * 0.8 * t**3 * b / 12  # narrow strip: E = 3 mu
    q = dolfinx.fem.Constant(sm.mesh, 0.0)
    vt = ufl.split(ufl.TestFunction(m.W))[0]
    F = m.F_static - q * vt[2] * m.ds(outlet_tag(2))
    s = NonlinearSolver(F, m.U, J=[[m.J_static]], bcs=m.bcs, contributions=m.contributions(),
                        options=SolverOptions(linear_solver="mumps", atol=1e-12, rtol=1e-10), prefix="t_cant_")
    for k in range(1, 21):
        q.value = 10 * EI / L**2 / b * k / 20
        rep = s.solve()
        assert rep.converged, rep.summary()
    X = m.reference_vertex_positions()
    d = m.vertex_positions() - X
    tip = np.flatnonzero(np.abs(X[:, 0] - L) < 1e-9)
    own = tip[tip < sm.mesh.topology.index_map(0).size_local]
    tot = comm.allreduce(d[own].sum(axis=0), op=MPI.SUM) / comm.allreduce(len(own), op=MPI.SUM)
    assert -tot[0] / L == pytest.approx(0.55500, abs=3e-3)
    assert tot[2] / L == pytest.approx(0.81061, abs=3e-3)
    s.destroy()


def test_analytic_references_agree_in_the_incompressible_limit():
    c = analytic.YeohCoefficients(C10=0.8, C20=2.2, C30=6.0, D1=1e-9)
    for l in (1.1, 1.5):
        assert analytic.uniaxial_compressible(l, c)[0] == pytest.approx(analytic.uniaxial_stress_incompressible(l, c),
                                                                        rel=1e-5)
        assert analytic.balloon_pressure_compressible(l, 10, 0.1, c) == pytest.approx(
            analytic.balloon_pressure_incompressible(l, 10, 0.1, c), rel=1e-5)
        assert analytic.cylinder_pressure_compressible(l, 10, 0.1, c) == pytest.approx(
            analytic.cylinder_pressure_incompressible(l, 10, 0.1, c), rel=1e-5)
    lp, pn = analytic.neo_hookean_balloon_peak()
    assert pn == pytest.approx(1.23946, abs=1e-5)


def _balloon_orders(comm, subdivisions):
    errs = [v.run_balloon(comm=comm, stretch=1.2, subdivisions=n, step=0.1, incompressible=True,
                          **TABLE)["rel_error"]["pressure_MPa"] for n in subdivisions]
    return errs, [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]


def test_balloon_converges_at_second_order(comm):
    errs, orders = _balloon_orders(comm, (2, 3))
    assert orders[0] > 1.8, (errs, orders)


@pytest.mark.slow
def test_balloon_convergence_study(comm):
    """Icosphere 320 .. 20480 triangles: O(h^2) from the flat facets (docs/wall.md)."""
    errs, orders = _balloon_orders(comm, (2, 3, 4, 5))
    assert min(orders) > 1.9, (errs, orders)
    assert errs[-1] < 5e-4
