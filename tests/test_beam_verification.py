"""The beam verification cases (the functions behind ``contour-fenicsx verify``).

Fast variants run by default; the long convergence studies are marked ``slow``.
Tolerances are the cases' own (a priori bounds tied to the mesh, see
``contour_fenicsx/beam/verification.py`` and docs/beam.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam import verification as V
from contour_fenicsx.beam.references import elastica_tip_load, elastica_tip_load_shooting
from contour_fenicsx.verify import load_cases


def _passed(r):
    assert r["converged"], r
    assert r["passed"], r
    return r


def test_cases_are_registered():
    cases = load_cases()
    for name in ("rollup", "cantilever-tip-load", "bend45", "torsion", "helix-torsion", "timoshenko"):
        assert name in cases


@pytest.mark.parametrize("lam,table", [(1.0, (0.05643, 0.30172, 0.46135)), (10.0, (0.55500, 0.81061, 1.43029))])
def test_elastica_reference_matches_mattiasson_table_and_shooting(lam, table):
    e = elastica_tip_load(lam)
    assert np.allclose([e.u_over_L, e.w_over_L, e.tip_rotation], table, atol=6e-6)
    s = elastica_tip_load_shooting(lam)
    assert np.allclose([s.u_over_L, s.w_over_L, s.tip_rotation], [e.u_over_L, e.w_over_L, e.tip_rotation],
                       atol=1e-9)


@pytest.mark.mpi
@pytest.mark.parametrize("turns", [1.0, 2.0])
def test_rollup_closes_the_circle(comm, turns):
    r = _passed(V.rollup(comm=comm, turns=turns, elements=20))
    assert r["rel_error"] < 1e-9  # integer turns close exactly
    assert math.isclose(r["computed"]["strain_energy"], r["reference"]["strain_energy"], rel_tol=1e-10)


def test_rollup_fraction_of_a_turn_converges_at_second_order(comm):
    errs = [V.rollup(comm=comm, turns=0.5, elements=n)["rel_error"] for n in (10, 20)]
    assert 1.9 < math.log2(errs[0] / errs[1]) < 2.1


@pytest.mark.mpi
def test_cantilever_tip_load_observed_order(comm):
    """PL^2/EI = 1 with 4, 8, 16 P1 elements: second order."""
    r = _passed(V.cantilever_tip_load(comm=comm, load_parameter=1.0, elements=4, study=True))
    for p in r["computed"]["observed_order"]:
        assert abs(p - 2.0) < 0.1


def test_cantilever_large_load_observed_order(comm):
    """PL^2/EI = 10 with 8, 16, 32 P1 elements: second order."""
    r = _passed(V.cantilever_tip_load(comm=comm, load_parameter=10.0, elements=8, study=True))
    for p in r["computed"]["observed_order"]:
        assert abs(p - 2.0) < 0.1


@pytest.mark.slow
@pytest.mark.parametrize("lam", [1.0, 10.0])
@pytest.mark.parametrize("degree,order", [(1, 2.0), (2, 4.0)])
def test_cantilever_convergence_study(comm, lam, degree, order):
    r = _passed(V.cantilever_tip_load(comm=comm, load_parameter=lam, elements=4 if degree == 2 else 8,
                                      degree=degree, study=True))
    # P2 reaches the shear-flexibility floor (1e-7 PL^2/EI) on the finest mesh
    p = r["computed"]["observed_order"][0]
    assert abs(p - order) < 0.3


def test_timoshenko_shear_is_resolved(comm):
    r = _passed(V.timoshenko(comm=comm, elements=16))
    # the shear part (2.2% of the deflection) is far above the error
    assert r["rel_error"] < r["reference"]["shear_part"] / 10
    r2 = _passed(V.timoshenko(comm=comm, elements=4, degree=2))
    assert r2["rel_error"] < 1e-6


@pytest.mark.mpi
def test_torsion_three_turns_is_exact(comm):
    r = _passed(V.torsion(comm=comm, turns=3.0, elements=10))
    assert r["computed"]["twist"] > 6 * math.pi - 1e-6


@pytest.mark.parametrize("degree,elements", [(1, 24), (2, 8)])
def test_helix_under_axial_torque(comm, degree, elements):
    _passed(V.helix_torsion(comm=comm, turns=2.0, elements=elements, degree=degree))


@pytest.mark.slow
@pytest.mark.parametrize("degree,order", [(1, 2.0), (2, 4.0)])
def test_helix_torsion_order(comm, degree, order):
    n = (12, 24) if degree == 1 else (6, 12)
    errs = [_passed(V.helix_torsion(comm=comm, turns=2.0, elements=k, degree=degree))["rel_error"] for k in n]
    assert abs(math.log2(errs[0] / errs[1]) - order) < 0.3


@pytest.mark.parametrize("load", [300.0, 600.0])
def test_bend45_matches_simo_vu_quoc(comm, load):
    r = _passed(V.bend45(comm=comm, load=load, elements=8))
    assert r["rel_error"] < 1e-3


@pytest.mark.slow
def test_bend45_converged_against_both_references(comm):
    r = _passed(V.bend45(comm=comm, load=600.0, elements=32, degree=2))
    assert r["computed"]["rel_distance_to_bathe_bolourchi"] < 1e-2


def test_bend45_without_reference_reports_position(comm):
    r = V.bend45(comm=comm, load=450.0, elements=8)
    assert r["reference"] is None and r["converged"]
    assert 48.0 < r["computed"]["tip_position"][2] < 49.0


def test_serial_and_parallel_agree(comm, serial_section):
    """Under ``mpirun -n 2`` COMM_WORLD splits the wire; COMM_SELF solves it whole on each rank."""
    a = V.cantilever_tip_load(comm=comm, load_parameter=3.0, elements=12)
    with serial_section(comm):
        b = V.cantilever_tip_load(comm=MPI.COMM_SELF, load_parameter=3.0, elements=12)
    for k in ("u_over_L", "w_over_L", "tip_rotation"):
        assert math.isclose(a["computed"][k], b["computed"][k], rel_tol=1e-10, abs_tol=1e-13)
    a = V.bend45(comm=comm, load=300.0, elements=8)
    with serial_section(comm):
        b = V.bend45(comm=MPI.COMM_SELF, load=300.0, elements=8)
    assert np.allclose(a["computed"]["tip_position"], b["computed"]["tip_position"], rtol=1e-10, atol=1e-10)


test_serial_and_parallel_agree = pytest.mark.mpi(test_serial_and_parallel_agree)
