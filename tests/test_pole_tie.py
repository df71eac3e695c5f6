"""The distal pole tie: the law, the apex finder, its assembly (serial and two ranks) and its effect on a braid."""

from __future__ import annotations

import dolfinx.mesh
import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import CatheterLumen, default_laws
from contour_fenicsx.deploy.pole_tie import (
    distal_pole_metrics,
    find_pole_apexes,
    pole_spread,
    tie_energy,
    tie_residual,
    tie_tangent,
)
from contour_fenicsx.deploy.system import DeviceSystem
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions
from contour_fenicsx.tags import HUB

PARAMS = BraidParameters(wires_per_layer=4)
R_WIRE = 0.5 * PARAMS.wire_diameter_mm
K = 150.0


def _layers(sizes: tuple[int, ...]) -> np.ndarray:
    return np.concatenate([np.full(n, k) for k, n in enumerate(sizes)])


def _tangent(layer: np.ndarray, k: float) -> np.ndarray:
    """The whole tangent: one :func:`tie_tangent` block per layer on the diagonal (apexes ordered by layer)."""
    n = len(layer)
    T = np.zeros((3 * n, 3 * n))
    start = 0
    for lay in np.unique(layer):
        m = int(np.count_nonzero(layer == lay))
        T[3 * start:3 * (start + m), 3 * start:3 * (start + m)] = tie_tangent(m, k)
        start += m
    return T


def test_the_law_is_the_gradient_of_its_energy_and_its_tangent_the_residual_s_derivative():
    rng = np.random.default_rng(7)
    layer = _layers((5, 7))
    x = rng.normal(size=(len(layer), 3))
    r = tie_residual(x, layer, K)
    h = 1e-6
    fd_r = np.zeros_like(x)
    fd_T = np.zeros((x.size, x.size))
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        xp, xm = x + e.reshape(x.shape), x - e.reshape(x.shape)
        fd_r.flat[i] = (tie_energy(xp, layer, K) - tie_energy(xm, layer, K)) / (2 * h)
        fd_T[:, i] = ((tie_residual(xp, layer, K) - tie_residual(xm, layer, K)) / (2 * h)).ravel()
    np.testing.assert_allclose(r, fd_r, rtol=1e-6, atol=1e-6 * K)
    np.testing.assert_allclose(_tangent(layer, K), fd_T, rtol=1e-6, atol=1e-6 * K)
    # each layer's forces balance: the tie is internal to the layer
    for lay in (0, 1):
        np.testing.assert_allclose(r[layer == lay].sum(axis=0), 0.0, atol=1e-12 * K)


def test_no_force_when_the_apexes_coincide_and_the_same_forces_after_a_translation():
    rng = np.random.default_rng(3)
    layer = _layers((4, 6))
    x = np.where((layer == 0)[:, None], [1.0, -2.0, 0.5], [0.0, 3.0, -1.0])
    assert np.all(tie_residual(x, layer, K) == 0.0) and tie_energy(x, layer, K) == 0.0
    y = rng.normal(size=x.shape)
    shifted = y + np.array([10.0, -4.0, 2.5])
    np.testing.assert_allclose(tie_residual(shifted, layer, K), tie_residual(y, layer, K), atol=1e-12)
    assert tie_energy(shifted, layer, K) == pytest.approx(tie_energy(y, layer, K), rel=1e-12)
    # moving one layer as a whole changes nothing either (each layer has its own mean)
    moved = y.copy()
    moved[layer == 1] += [0.3, 0.0, -7.0]
    np.testing.assert_allclose(tie_residual(moved, layer, K), tie_residual(y, layer, K), atol=1e-12)
    s = pole_spread(y, layer)
    d0 = np.linalg.norm(y[layer == 0] - y[layer == 0].mean(axis=0), axis=1)
    assert [v["wires"] for v in s] == [4, 6]
    assert s[0]["max_mm"] == pytest.approx(d0.max()) and s[0]["median_mm"] == pytest.approx(np.median(d0))


def _beam(comm):
    bm = build_braid_mesh(PARAMS, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = BeamModel(bm.mesh, BeamSection.circular(PARAMS.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals,
                     dynamics=NewmarkParameters.from_spectral_radius(0.9),
                     damping=RayleighDamping(alpha_per_s=2e6), max_rotation_increment=0.5)
    beam.set_mode("dynamic")
    return bm, beam


def _system(comm, bm, beam, *, k: float) -> DeviceSystem:
    """The braid in a wide catheter that it does not touch, hub held."""
    hub = bm.proximal_pole.mean(axis=0)
    d = bm.distal_pole.mean(axis=0) - hub
    d /= np.linalg.norm(d)
    return DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=R_WIRE,
                        catheter=CatheterLumen(hub - d, d, 10.0, 40.0), laws=default_laws(wire_radius_mm=R_WIRE),
                        hub_path=lambda t: np.zeros(3), catheter_path=lambda t: (10.0, 40.0),
                        max_penetration_mm=R_WIRE, pole_tie_stiffness_N_per_mm=k)


@pytest.mark.mpi
def test_the_apex_finder_finds_one_vertex_per_wire_at_its_layer_s_pole_point(comm):
    bm, beam = _beam(comm)
    a = find_pole_apexes(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags)
    n = PARAMS.wires_per_layer
    assert a.wire.tolist() == list(range(2 * n)) and a.layer.tolist() == [w // n for w in range(2 * n)]
    np.testing.assert_allclose(a.pole_points, bm.distal_pole, atol=1e-12)
    # every apex is owned by exactly one rank and sits on the pole point
    owners = comm.allreduce((a.local >= 0).astype(int), op=MPI.SUM)
    assert np.all(owners == 1)
    X = np.zeros((2 * n, 3))
    X[a.owned()] = beam.X_vertices[a.local[a.owned()]]
    comm.Allreduce(MPI.IN_PLACE, X, op=MPI.SUM)
    np.testing.assert_allclose(X, bm.distal_pole[a.layer], atol=1e-12)
    # no other vertex of the wire is there
    others = np.ones(beam.owned_vertices, dtype=bool)
    others[a.local[a.owned()]] = False
    d = np.min(np.linalg.norm(beam.X_vertices[:beam.owned_vertices][others][:, None] - bm.distal_pole[None], axis=2))
    assert comm.allreduce(float(d), op=MPI.MIN) > 1e-3
    # without the distal zone's tags there is nothing to tie
    with pytest.raises(InputError, match="no vertex on a point of the distal pole zone"):
        find_pole_apexes(beam, wire_tags=bm.wire_tags, vertex_tags=_only(bm, HUB))


def _only(bm, tag: int):
    """The braid's vertex tags with only the value ``tag`` left."""
    vt = bm.vertex_tags
    keep = vt.values == tag
    return dolfinx.mesh.meshtags(bm.mesh, 0, vt.indices[keep], vt.values[keep])


@pytest.mark.mpi
def test_the_assembled_tie_is_the_serial_law_on_any_number_of_ranks(comm):
    bm, beam = _beam(comm)
    system = _system(comm, bm, beam, k=K)
    tie = system.pole_tie
    a = tie.apexes
    dx = np.random.default_rng(11).normal(scale=0.01, size=(len(a.wire), 3))  # by wire: the same on every rank
    mine = a.owned()
    beam.w.x.array[beam.translation_dofs()[a.local[mine]]] += dx[mine]
    beam.w.x.scatter_forward()
    x = bm.distal_pole[a.layer] + dx
    np.testing.assert_allclose(a.positions(beam), x, atol=1e-12)
    expect = tie_residual(x, a.layer, K)
    # residual: the tie's rows of the assembled vector
    b = system.solver.b.duplicate()
    b.zeroEntries()
    tie.prepare()
    tie.add_residual(b)
    lo, hi = b.getOwnershipRange()
    g = tie._gdofs
    here = (g[:, 0] >= lo) & (g[:, 0] < hi)
    np.testing.assert_allclose(b.getArray()[g[here] - lo], expect[here], rtol=1e-12, atol=1e-14)
    assert comm.allreduce(int(np.count_nonzero(here)), op=MPI.SUM) == len(a.wire)
    assert float(b.norm()) == pytest.approx(np.linalg.norm(expect), rel=1e-12)
    # tangent: the tie's entries of the solver's matrix (its pattern holds them)
    A = system.solver.A
    A.zeroEntries()
    tie.add_jacobian(A)
    A.assemble()
    T = _tangent(a.layer, K)
    for i in np.flatnonzero(here):
        vals = A.getValues(g[i].astype(np.int32), g.ravel().astype(np.int32))
        np.testing.assert_allclose(vals, T[3 * i:3 * i + 3], atol=1e-12 * K)
    # the static residual of the equilibrium check holds the tie's forces
    rb = system.static_residual_beam()
    system.pole_tie = None
    rb0 = system.static_residual_beam()
    system.pole_tie = tie
    rows = beam.translation_dofs()[a.local[mine]]
    np.testing.assert_allclose((rb - rb0)[rows], expect[mine], rtol=1e-10, atol=1e-12)
    metrics = distal_pole_metrics(system, wire_tags=bm.wire_tags)
    assert metrics["distal_pole_tie_stiffness_N_per_mm"] == K
    assert [m["max_mm"] for m in metrics["distal_pole_spread"]] == pytest.approx(
        [m["max_mm"] for m in pole_spread(x, a.layer)], rel=1e-12)
    b.destroy()
    system.destroy()


def _pulled_spread(comm, *, k: float, force_N: float) -> list[dict]:
    """Pull every apex of the 2 x 4 braid away from the axis (a balanced star of forces per layer, ramped over
    1 s) with the hub held; the apexes' spread at the end."""
    bm, beam = _beam(comm)
    a = find_pole_apexes(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags)
    axis = bm.axis / np.linalg.norm(bm.axis)
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    n = PARAMS.wires_per_layer
    for i in range(len(a.wire)):  # (collective: the owner passes the apex, the other ranks nothing)
        phi = 2 * np.pi * (a.wire[i] % n) / n
        beam.add_point_force(a.local[i:i + 1][a.local[i:i + 1] >= 0].astype(np.int32),
                             force_N * (np.cos(phi) * e1 + np.sin(phi) * e2))
    system = _system(comm, bm, beam, k=k)
    recs = AdaptiveStepper(system, StepperOptions(dt_initial=0.25, dt_min=1e-3, dt_max=0.25), label="pull").run(0.0, 1.0)
    assert recs and recs[-1].t == pytest.approx(1.0)
    spread = distal_pole_metrics(system, wire_tags=bm.wire_tags)["distal_pole_spread"]
    system.destroy()
    return spread


@pytest.mark.mpi
def test_the_tie_keeps_the_pole_closed_where_the_untied_apexes_spread(comm):
    f = 5e-6  # untied, the apexes spread by about 10 um: the wires do not touch yet
    tied = _pulled_spread(comm, k=K, force_N=f)
    free = _pulled_spread(comm, k=0.0, force_N=f)
    for t, u in zip(tied, free):
        # tied: each apex off the mean by F / k (the wires' own bending stiffness is far below k)
        assert t["max_mm"] == pytest.approx(f / K, rel=0.02) and t["median_mm"] == pytest.approx(f / K, rel=0.02)
        # untied: the wires bend away, by orders of magnitude more
        assert u["max_mm"] > 5e-3 and u["median_mm"] > 1e4 * f / K
