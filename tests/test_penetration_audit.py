"""The independent penetration check (contour_fenicsx.contact.audit) against the engine's reported penetration.

Two straight wires crossing at an angle with a prescribed overlap of their centrelines, shallow crossings
included (line contact, whose Gauss points miss the deepest point of a crossing that falls between them),
and two parallel overlapping wires: the straight-segment audit, the spline audit and the engine's reported
largest penetration must all equal the prescribed overlap. A wire kinked at a vertex under a crossing
shows why a straight-segment audit and the engine differ on bent wires: the engine's centreline is the C1
spline of the polyline, which cuts the kink's corner by a quarter of the segment's rise.
"""

from __future__ import annotations

import contextlib

import dolfinx
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.contact import ContactContribution, WireBody, default_laws
from contour_fenicsx.contact.audit import (
    SOURCE_DEEPEST,
    centreline_overlaps,
    compare_with_engine,
    engine_depths,
    segment_arc,
    spline_overlaps,
)
from contour_fenicsx.contact.reference_models import polyline_mesh
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions

R = 0.015  # wire radius, mm (the braid's 30 um wires)
H = 0.2  # segment length, mm
#: Straight wires: both checks and the engine are exact up to round-off.
TOL_MM = 1e-9


@contextlib.contextmanager
def _engine(comm, wires):
    """A contact engine on the wires (at rest: positions = reference), attached to a trivial solver.

    The solver is destroyed on leaving, collectively (not by the garbage collector during a later test).
    """
    mesh, tags = polyline_mesh(comm, wires)
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", 1, (3,)))
    u = dolfinx.fem.Function(V, name="u")
    F = [1e-3 * ufl.dot(u, ufl.TestFunction(V)) * ufl.dx(metadata={"quadrature_degree": 1})]
    contact = ContactContribution(wires=[WireBody(u, radius_mm=R, wire_ids=tags)], laws=default_laws(wire_radius_mm=R))
    solver = NonlinearSolver(F, [u], J=[[ufl.derivative(F[0], u)]], bcs=[], contributions=[contact],
                             options=SolverOptions(), prefix=f"t_audit_{id(contact)}_")
    try:
        yield contact
    finally:
        solver.destroy()


def _wire(p0, direction, n):
    return np.asarray(p0, float) + np.arange(n + 1)[:, None] * H * np.asarray(direction, float)


def _crossing(angle_deg, overlap_mm, *, n=8):
    """Wire 0 along x, wire 1 above it at height 2R - overlap, turned by the angle; they cross at the origin.

    The crossing lies at a joint of wire 0's centreline pieces (a segment's midpoint), as far from the
    slave's Gauss points as a crossing can be.
    """
    a = np.radians(angle_deg)
    w0 = _wire([-(n // 2 + 0.5) * H, 0.0, 0.0], [1, 0, 0], n)
    e = np.array([np.cos(a), np.sin(a), 0.0])
    w1 = _wire(np.array([0.0, 0.0, 2 * R - overlap_mm]) - (n // 2 + 0.3) * H * e, e, n)
    return [w0, w1]


def _audit_inputs(contact):
    return contact.x, contact.seg_nodes, contact.seg_wire


@pytest.mark.mpi
@pytest.mark.parametrize("angle_deg", [90.0, 30.0, 15.0, 10.0, 7.0, 4.0])
def test_audit_and_engine_report_the_prescribed_overlap_of_a_crossing(comm, angle_deg):
    overlap = 0.004
    with _engine(comm, _crossing(angle_deg, overlap)) as contact:
        x, seg, wid = _audit_inputs(contact)
        st = contact.state()
        eng = engine_depths(st, contact.piece_wire, comm=comm)
        piece_wire = contact.piece_wire
    chords = centreline_overlaps(x, seg, wid, R)
    spline, _ = spline_overlaps(x, seg, wid, R)
    assert chords.overlap_mm.max() == pytest.approx(overlap, abs=TOL_MM)
    assert spline.overlap_mm.max() == pytest.approx(overlap, abs=TOL_MM)
    assert np.all(chords.wire_a != chords.wire_b)
    np.testing.assert_allclose(chords.angle_deg[0], angle_deg, atol=1e-6)
    assert st.summary["pairs"]["wire-wire"]["max_penetration_mm"] == pytest.approx(overlap, abs=TOL_MM)
    assert st.summary["max_penetration_mm"] == pytest.approx(overlap, abs=TOL_MM)
    assert len(np.unique(piece_wire)) == 2
    for audit in (chords, spline):
        s = compare_with_engine(audit, eng).summary(tol_mm=TOL_MM)
        assert s["pairs"] == len(audit) and s["short_pairs"] == 0 and s["worst_shortfall_mm"] <= TOL_MM
        assert s["engine_excess_mm"] <= TOL_MM
        assert s["audit_max_mm"] == pytest.approx(s["engine_max_mm"], abs=TOL_MM)


@pytest.mark.parametrize("angle_deg", [4.0, 7.0])
def test_gauss_points_alone_miss_the_deepest_point_of_a_shallow_crossing(comm, angle_deg):
    """Below the point/line blend (10 degrees) only line contact acts: the contact points' records fall short
    of the overlap when the crossing lies between Gauss points; the reported penetration does not."""
    overlap = 0.0015
    with _engine(comm, _crossing(angle_deg, overlap, n=4)) as contact:
        st = contact.state()
        records = engine_depths(st, contact.piece_wire, deepest=False, comm=comm)
        deepest = engine_depths(st, contact.piece_wire, comm=comm)
    assert records.penetration_mm.max(initial=0.0) < overlap - 1e-5  # the Gauss points see less
    assert deepest.penetration_mm[deepest.source == SOURCE_DEEPEST].max() == pytest.approx(overlap, abs=TOL_MM)
    assert st.summary["max_penetration_mm"] == pytest.approx(overlap, abs=TOL_MM)


@pytest.mark.mpi
def test_parallel_overlapping_wires(comm):
    overlap = 0.003
    w0 = _wire([0.0, 0.0, 0.0], [1, 0, 0], 6)
    w1 = _wire([0.35 * H, 2 * R - overlap, 0.0], [1, 0, 0], 5)
    with _engine(comm, [w0, w1]) as contact:
        x, seg, wid = _audit_inputs(contact)
        st = contact.state()
        eng = engine_depths(st, contact.piece_wire, comm=comm)
    chords = centreline_overlaps(x, seg, wid, R)
    spline, _ = spline_overlaps(x, seg, wid, R)
    np.testing.assert_allclose(chords.overlap_mm, overlap, atol=TOL_MM)  # every overlapping pair alike
    np.testing.assert_allclose(chords.angle_deg, 0.0, atol=1e-6)
    assert spline.overlap_mm.max() == pytest.approx(overlap, abs=TOL_MM)
    assert st.summary["pairs"]["wire-wire"]["max_penetration_mm"] == pytest.approx(overlap, abs=TOL_MM)
    s = compare_with_engine(chords, eng).summary(tol_mm=TOL_MM)
    assert s["short_pairs"] == 0 and s["engine_excess_mm"] <= TOL_MM


@pytest.mark.mpi
def test_a_kinked_wire_under_a_crossing_chords_versus_the_engines_spline(comm):
    """Wire 0 is a tent with its apex vertex under wire 1 (crossing at 90 degrees): the straight segments
    overlap wire 1 by ``overlap``, the spline through the chords' midpoints by ``overlap - H tan(phi/2) / 4``
    (its apex sits a quarter of the segment's rise below the vertex). The engine reports the spline's."""
    overlap, phi = 0.006, np.radians(8.0)
    xs = np.arange(-4, 5) * H
    w0 = np.column_stack([xs, np.zeros_like(xs), -np.abs(xs) * np.tan(phi / 2)])
    w1 = _wire([0.0, -4.3 * H, 2 * R - overlap], [0, 1, 0], 8)
    with _engine(comm, [w0, w1]) as contact:
        x, seg, wid = _audit_inputs(contact)
        st = contact.state()
        eng = engine_depths(st, contact.piece_wire, comm=comm)
    cut = 0.25 * H * np.tan(phi / 2)
    chords = centreline_overlaps(x, seg, wid, R)
    spline, centreline = spline_overlaps(x, seg, wid, R, tol_mm=1e-7)
    tol = 2 * centreline.sag_bound_mm + TOL_MM
    assert chords.overlap_mm.max() == pytest.approx(overlap, abs=TOL_MM)
    assert spline.overlap_mm.max() == pytest.approx(overlap - cut, abs=tol)
    assert st.summary["pairs"]["wire-wire"]["max_penetration_mm"] == pytest.approx(overlap - cut, abs=TOL_MM)
    s = compare_with_engine(spline, eng).summary(tol_mm=tol)
    assert s["short_pairs"] == 0 and s["engine_excess_mm"] <= tol
    assert compare_with_engine(chords, eng).summary(tol_mm=1e-6)["worst_shortfall_mm"] == pytest.approx(cut, rel=1e-6)


def test_the_audit_skips_neighbours_and_finds_every_pair_of_a_brute_force_search():
    """Random wires: the grid broad phase and the closest points against all pairs by sampling."""
    rng = np.random.default_rng(7)
    wires = [np.cumsum(rng.normal(0, 0.05, (12, 3)), axis=0) + rng.normal(0, 0.05, 3) for _ in range(4)]
    x = np.concatenate(wires)
    off = np.cumsum([0] + [len(w) for w in wires])
    seg = np.concatenate([np.column_stack([np.arange(a, b - 1), np.arange(a + 1, b)]) for a, b in zip(off, off[1:])])
    wid = np.concatenate([np.full(len(w) - 1, i) for i, w in enumerate(wires)])
    r = 0.02
    ov = centreline_overlaps(x, seg, wid, r, same_wire_min_arc_mm=0.15)
    arc, _ = segment_arc(x, seg, wid)
    u = np.linspace(0, 1, 201)
    found = set(zip(ov.seg_a.tolist(), ov.seg_b.tolist()))
    for i in range(len(seg)):
        for j in range(i + 1, len(seg)):
            if set(seg[i]) & set(seg[j]):
                continue
            if wid[i] == wid[j] and max(arc[i, 0], arc[j, 0]) - min(arc[i, 1], arc[j, 1]) < 0.15:
                continue
            P = x[seg[i, 0]] + u[:, None] * (x[seg[i, 1]] - x[seg[i, 0]])
            Q = x[seg[j, 0]] + u[:, None] * (x[seg[j, 1]] - x[seg[j, 0]])
            d = np.linalg.norm(P[:, None] - Q[None], axis=2).min()
            if d < 2 * r - 1e-3:
                assert (i, j) in found
            k = next((k for k, p in enumerate(zip(ov.seg_a, ov.seg_b)) if p == (i, j)), None)
            if k is not None:
                assert ov.distance_mm[k] <= d + 1e-12
                assert ov.distance_mm[k] == pytest.approx(d, abs=2e-3)
    assert len(ov) > 0
    assert np.all(np.diff(ov.overlap_mm) <= 0)


def test_spline_centreline_passes_through_the_segment_midpoints_and_the_wire_ends():
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0], [2.0, 1.0, 0.5]])
    seg = np.array([[0, 1], [1, 2], [2, 3]])
    c = spline_overlaps(x, seg, np.zeros(3, dtype=np.int64), 0.01, tol_mm=1e-4)[1]
    pts = c.points[np.unique(c.segments)]
    for p in [x[0], x[3], 0.5 * (x[0] + x[1]), 0.5 * (x[1] + x[2]), 0.5 * (x[2] + x[3])]:
        assert np.linalg.norm(pts - p, axis=1).min() < 1e-12
    # the piece at node 1: its middle is 1/8 (x0 + x2) + 3/4 x1, the chords within the sag bound of it
    mid = 0.125 * (x[0] + x[2]) + 0.75 * x[1]
    assert np.linalg.norm(pts - mid, axis=1).min() < 0.02
    assert c.sag_bound_mm <= 1e-4
    assert len(c.piece_nodes) == 4 and np.array_equal(c.piece_nodes[1], [0, 1, 2])


def test_rank_count_independent_summary_on_comm_self(comm):
    """The same shallow crossing on COMM_SELF reports the same penetration as on the world communicator."""
    overlap = 0.002
    with _engine(comm, _crossing(7.0, overlap)) as c_world:
        a = c_world.state().summary["pairs"]["wire-wire"]["max_penetration_mm"]
    with _engine(MPI.COMM_SELF, _crossing(7.0, overlap)) as c_self:
        b = c_self.state().summary["pairs"]["wire-wire"]["max_penetration_mm"]
    assert a == pytest.approx(b, abs=1e-15) and a == pytest.approx(overlap, abs=TOL_MM)


def test_spline_arc_lengths_along_open_and_closed_wires():
    from contour_fenicsx.contact.audit import spline_centreline

    t = np.linspace(0, 2 * np.pi, 13)[:-1]
    loop = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
    line = np.column_stack([np.linspace(0, 1, 5), np.full(5, 3.0), np.zeros(5)])
    x = np.concatenate([loop, line])
    seg = np.concatenate([np.column_stack([np.arange(12), (np.arange(12) + 1) % 12]),
                          np.column_stack([np.arange(12, 16), np.arange(13, 17)])])
    wid = np.array([0] * 12 + [1] * 4)
    c = spline_centreline(x, seg, wid, tol_mm=1e-4)
    length = np.linalg.norm(c.points[c.segments[:, 1]] - c.points[c.segments[:, 0]], axis=1)
    for w in (0, 1):
        m = c.wire == w
        np.testing.assert_allclose(c.arc[m, 1] - c.arc[m, 0], length[m], atol=1e-12)
        assert c.arc[m][0, 0] == 0.0 and c.arc[m][-1, 1] == pytest.approx(length[m].sum())
        np.testing.assert_allclose(c.period[m], length[m].sum() if w == 0 else 0.0, atol=1e-12)
