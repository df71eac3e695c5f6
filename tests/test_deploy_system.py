"""The coupled device system of the staged release: beams, catheter and contact in one steppable model."""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WIRE, CatheterLumen, default_laws
from contour_fenicsx.deploy.crimp import load_beam_state, save_beam_state
from contour_fenicsx.deploy.resume import load_stage_checkpoint, read_stage_meta, save_stage_checkpoint
from contour_fenicsx.deploy.system import WALL_REST_TOL, DeviceSystem
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, RigidTransform, build_braid_mesh
from contour_fenicsx.solvers import AdaptiveStepper, StepperOptions
from contour_fenicsx.wall.model import WallModel
from contour_fenicsx.wall.surfaces import sphere

PARAMS = BraidParameters(wires_per_layer=4)
R_WIRE = 0.5 * PARAMS.wire_diameter_mm


def _system(comm, *, shrink_mm: float, beta_s: float = 0.0, wall: bool = False, freeze_idle_wall: bool = False):
    """The 2 x 4 braid in a catheter shrinking by ``shrink_mm`` per second (with ``wall``: inside a sphere of
    radius 12 mm around it, which it does not reach)."""
    bm = build_braid_mesh(PARAMS, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = BeamModel(bm.mesh, BeamSection.circular(PARAMS.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals,
                     dynamics=NewmarkParameters.from_spectral_radius(0.9),
                     damping=RayleighDamping(alpha_per_s=2e6, beta_s=beta_s), max_rotation_increment=0.5)
    beam.set_mode("dynamic")
    hub = bm.proximal_pole.mean(axis=0)
    d = bm.distal_pole.mean(axis=0) - hub
    d /= np.linalg.norm(d)
    x = bm.geometry.x if bm.geometry is not None else None
    r_max = comm.bcast(None if x is None else float(np.max(np.linalg.norm((x - hub) - np.outer((x - hub) @ d, d),
                                                                         axis=1))), root=0)
    r0 = r_max + R_WIRE + 0.002
    cath = CatheterLumen(hub - d, d, r0, 40.0)
    laws = default_laws(wire_radius_mm=R_WIRE)
    laws.scale_penalties(0.01, pair_types=[WIRE_CATHETER])
    laws.scale_penalties(0.1, pair_types=[WIRE_WIRE])
    for k in laws.pair_types():
        laws.set(k, dataclasses.replace(laws[k], smoothing_mm=0.2 * R_WIRE))
    w = None
    if wall:

        sm = sphere(comm, radius=12.0, subdivisions=2)
        sm.mesh.geometry.x[:] += bm.centre
        w = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags)
        w.start_dynamics()
    system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=R_WIRE,
                          catheter=cath, laws=laws, hub_path=lambda t: np.zeros(3), wall=w,
                          catheter_path=lambda t: (r0 - shrink_mm * t, 40.0), max_penetration_mm=R_WIRE,
                          freeze_idle_wall=freeze_idle_wall)
    return system, hub, d, r0


def _radii(system, hub, d):
    x = system.beam.vertex_positions()[: system.beam.owned_vertices]
    w = x - hub
    return np.linalg.norm(w - np.outer(w @ d, d), axis=1)


@pytest.mark.mpi
def test_a_shrinking_catheter_squeezes_the_braid_with_the_hub_held(comm):
    shrink = 0.1
    system, hub, d, r0 = _system(comm, shrink_mm=shrink)
    recs = AdaptiveStepper(system, StepperOptions(dt_initial=0.25, dt_min=1e-3, dt_max=0.25), label="crimp").run(0.0, 1.0)
    assert recs and recs[-1].t == pytest.approx(1.0)
    rho = comm.allreduce(float(np.max(_radii(system, hub, d), initial=0.0)), op=MPI.MAX)
    # every wire point is inside the shrunk lumen (centreline + radius within it, up to the penetration bound)
    assert rho + R_WIRE <= r0 - shrink + system.max_penetration_mm
    s = system.last_state.summary
    assert s["pairs"][WIRE_CATHETER]["active_points"] > 0
    assert s["max_penetration_mm"] < system.max_penetration_mm
    np.testing.assert_allclose(system.hub_position(), hub, atol=1e-12)  # the hub is held by the pusher
    info = system.info(recs[-1])
    assert info.active_pairs >= s["pairs"][WIRE_CATHETER]["active_points"]
    assert set(system.timers) >= {"solve_s", "linear_s", "assembly_s", "contact_s"}
    # snapshot / restore round trip through a trial step
    snap = system.snapshot()
    x0 = system.beam.vertex_positions().copy()
    system.step(1.25, 0.25)
    system.restore(snap)
    np.testing.assert_allclose(system.beam.vertex_positions(), x0, atol=1e-14)
    # the pole release removes the pusher's condition and keeps the contact history
    system.release_hub()
    assert not system.hub_held and system.beam.bcs == []
    system.destroy()


def test_the_system_needs_a_merged_hub(comm):
    bm = build_braid_mesh(PARAMS, comm=comm, with_diagnostics=False)
    beam = BeamModel(bm.mesh, BeamSection.circular(PARAMS.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals)
    # without merge_hub the hub ends are separate vertices: the HUB tag exists, so check the vertex count instead
    with pytest.raises(InputError, match="merge_hub"):
        DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=R_WIRE,
                     catheter=CatheterLumen([0, 0, 0], [0, 1, 0], 1.0, 5.0), laws=default_laws(wire_radius_mm=R_WIRE),
                     hub_path=lambda t: np.zeros(3), catheter_path=lambda t: (1.0, 5.0), max_penetration_mm=R_WIRE)


def _crimped_a_little(comm):
    system, hub, d, r0 = _system(comm, shrink_mm=0.1)
    AdaptiveStepper(system, StepperOptions(dt_initial=0.25, dt_min=1e-3, dt_max=0.25), label="crimp").run(0.0, 1.0)
    return system


def _start_residual(system, t: float, dt: float, *, predict: bool) -> float:
    """Residual norm of the first Newton iterate of the step to ``t``: the committed shape or the prediction."""
    b = system.beam
    system.prepare(t, dt)
    w = b.w.x.array.reshape(-1, 6)
    w[:, :3] = b.u_n.x.array.reshape(-1, 6)[:, :3]
    w[:, 3:] = 0.0
    if predict:
        system.predict(dt, t=t)
    return system.solver.residual_norm()


@pytest.mark.mpi
def test_the_prediction_keeps_a_moving_damped_device_near_its_balance(comm):
    """With stiffness-proportional damping a device that moves starts a step from the committed shape with
    its strain rates reversed (a force jump of twice the damping force); the prediction from the last
    increment starts near the balance (the creeping crimped 2 x 72 device: 543 N against 7 N)."""
    system, hub, d, r0 = _system(comm, shrink_mm=0.1, beta_s=0.01)
    AdaptiveStepper(system, StepperOptions(dt_initial=0.05, dt_min=1e-3, dt_max=0.05), label="crimp").run(0.0, 0.3)
    dt = system.last_increment["dt"]
    t = system.beam.t + dt
    snap = system.snapshot()
    r_committed = _start_residual(system, t, dt, predict=False)
    system.restore(snap)
    r_predicted = _start_residual(system, t, dt, predict=True)
    print(f"start residual: committed shape {r_committed:.3g} N, predicted {r_predicted:.3g} N")
    assert r_predicted < 0.2 * r_committed, (r_predicted, r_committed)
    system.destroy()


@pytest.mark.mpi
def test_the_rigid_prediction_moves_the_device_with_the_hub_and_keeps_its_deformation(comm):
    """The approach's prediction: the hub's increment now, plus the last increment less the hub's part of it,
    scaled to the step (at most twice); before the first step the rigid translation alone."""
    system, hub, d, r0 = _system(comm, shrink_mm=0.0)
    b = system.beam
    V = np.array([0.0, 0.5, 0.2])  # mm/s
    system.hub_path = lambda t: V * t
    n = b.w.x.array.reshape(-1, 6).shape[0]
    rng = np.random.default_rng(3)
    un = b.u_n.x.array.reshape(-1, 6)[:, :3].copy()
    system.rigid_prediction = True
    system.predict(0.1, t=1.0)
    w = b.w.x.array.reshape(-1, 6)
    np.testing.assert_allclose(w[:, :3], un + 0.1 * V, atol=1e-14)
    np.testing.assert_allclose(w[:, 3:], 0.0, atol=0)
    inc = {"dt": 0.2, "u": rng.normal(size=(n, 3)) * 1e-3, "theta": rng.normal(size=(n, 3)) * 1e-3}
    system.last_increment = inc
    system.predict(0.1, t=1.0)  # the last step 0.7 -> 0.9 s, this one 0.9 -> 1.0 s
    np.testing.assert_allclose(w[:, :3], un + 0.1 * V + 0.5 * (inc["u"] - 0.2 * V), atol=1e-14)
    np.testing.assert_allclose(w[:, 3:], 0.5 * inc["theta"], atol=1e-15)
    system.predict(1.0, t=1.9)  # five times the last step: extrapolated twice (MAX_EXTRAPOLATION)
    np.testing.assert_allclose(w[:, :3], un + 1.0 * V + 2.0 * (inc["u"] - 0.2 * V), atol=1e-14)
    np.testing.assert_allclose(w[:, 3:], 2.0 * inc["theta"], atol=1e-15)
    system.rigid_prediction = False
    system.predict(0.1, t=1.0)
    np.testing.assert_allclose(w[:, :3], un + 0.5 * inc["u"], atol=1e-14)
    system.predict(1.0, t=1.9)
    np.testing.assert_allclose(w[:, :3], un + 2.0 * inc["u"], atol=1e-14)
    system.destroy()


@pytest.mark.mpi
def test_a_penetration_stuck_at_its_bound_is_rejected_with_what_to_change(comm):
    """A step deeper than the bound from a committed state already at it: no smaller step can help, so the
    reason names the penalty to raise (a 2 x 8 Case I blooming failed down to dt_min with only the depth)."""
    system = _crimped_a_little(comm)
    pen = system.last_state.summary["pairs"][WIRE_CATHETER]["max_penetration_mm"]
    assert pen > 0
    system.max_penetration_mm = 0.99 * pen
    report = system.step(1.05, 0.05)  # the lumen goes on shrinking
    reason = system.check(report)
    assert reason is not None and "wire-catheter" in reason and "already" in reason and "penalty" in reason
    system.last_state = None  # nothing committed to compare with: the depth alone
    reason = system.check(report)
    assert reason.startswith("penetration") and "already" not in reason
    system.destroy()


@pytest.mark.mpi
def test_a_gradual_pole_release_applies_the_hub_reaction_and_fades_it_out(comm):
    """The freed hub starts in the balance the condition held and moves less in the first step than a hub
    released at once; after the fade the load is gone."""
    moved = {}
    for fade in (0.0, 0.5):
        system = _crimped_a_little(comm)
        x0 = system.hub_position()
        r_held = system.equilibrium_residual()
        system.release_hub(t=1.0, fade_time_s=fade)
        if fade > 0:
            assert len(system.releases) == 1
            h = system.releases[0]
            reaction = comm.allreduce(h.reaction.sum(axis=0) if len(h.reaction) else np.zeros(6), op=MPI.SUM)
            assert np.linalg.norm(reaction[:3]) > 1e-6  # the squeezed braid pushes on the hub
            # the load replaces the condition: the static residual is the held one
            assert system.equilibrium_residual() == pytest.approx(r_held, rel=1e-9, abs=1e-12)
        else:
            assert system.releases == []
            assert system.equilibrium_residual() > 2 * r_held  # the hub's reaction is out of balance
        AdaptiveStepper(system, StepperOptions(dt_initial=0.05, dt_min=1e-3, dt_max=0.05), label="release").run(1.0, 1.05)
        moved[fade] = float(np.linalg.norm(system.hub_position() - x0))
        if fade > 0:
            assert h.weight == pytest.approx(h.weight_at(1.05)) and 0 < h.weight < 1
            AdaptiveStepper(system, StepperOptions(dt_initial=0.25, dt_min=1e-3, dt_max=0.25),
                            label="release").run(1.05, 1.55)
            assert h.weight == 0.0 and not np.any(h.load())
        system.destroy()
    assert moved[0.5] < 0.5 * moved[0.0]


@pytest.mark.mpi
def test_the_newton_cap_is_looser_for_vertices_with_no_contact_partner(comm):
    """A 10 um update of a vertex with no contact partner passes under a 15 um free cap and is scaled to the
    3.75 um cap otherwise; a vertex squeezed against the catheter keeps the tight cap."""
    system = _crimped_a_little(comm)
    body = system.wires
    own = body.n_owned_nodes
    near = system.contact.nodes_near_contact()[system.contact.body_node_ids(body)[:own]]
    counts = comm.allreduce(np.array([np.count_nonzero(near), np.count_nonzero(~near)]), op=MPI.SUM)
    assert counts[0] > 0 and counts[1] > 0  # pressed on the catheter, and on the axis next to the hub
    gi = system.solver.layout.global_index[0]
    cap = 0.25 * R_WIRE
    for flag in (False, True):
        mine = np.flatnonzero(near == flag)
        rank = comm.allreduce(comm.rank if len(mine) else comm.size, op=MPI.MIN)
        y = system.solver.x.duplicate()
        y.zeroEntries()
        if comm.rank == rank:
            y.setValues(gi[body.node_dofs[mine[0]]].astype(np.int32), [0.01, 0.0, 0.0])
        y.assemble()
        for free_cap, expected in ((0.0, cap / 0.01), (R_WIRE, cap / 0.01 if flag else 1.0)):
            system.max_translation_update_mm, system.free_translation_update_mm = cap, free_cap
            assert system.update_scale(y) == pytest.approx(expected, rel=1e-12), (flag, free_cap)
        y.destroy()
    system.destroy()


def _by_input_index(comm, beam, values):
    k = np.concatenate(comm.allgather(beam.vertex_input_index[: beam.owned_vertices]))
    v = np.concatenate(comm.allgather(values[: beam.owned_vertices]))
    order = np.argsort(k)
    return k[order], v[order]


@pytest.mark.mpi
def test_crimped_state_reloads_onto_a_rigidly_placed_braid(comm):
    """The crimped-state file (any rank count) loads onto the moved braid: positions move rigidly,
    strain and kinetic energy are unchanged."""


    system = _crimped_a_little(comm)
    beam = system.beam
    e0, k0 = beam.strain_energy(), beam.kinetic_energy()
    assert e0 > 0 and k0 > 0
    keys, x0 = _by_input_index(comm, beam, beam.vertex_positions())
    folder = comm.bcast(tempfile.mkdtemp() if comm.rank == 0 else None, root=0)
    path = Path(folder) / "crimped.npz"
    save_beam_state(path, beam, meta={"what": "test"})
    system.destroy()
    T = RigidTransform.about_axis([1.0, 2.0, 0.5], 0.8, centre=[0.3, -1.0, 2.0]).then(
        RigidTransform(np.eye(3), [5.0, -2.0, 1.0]))
    bm = build_braid_mesh(PARAMS, comm=comm, merge_hub=True, with_diagnostics=False)
    bm.transform(T)
    placed = BeamModel(bm.mesh, BeamSection.circular(PARAMS.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                       cell_tags=bm.wire_tags, reference_normal=bm.normals,
                       dynamics=NewmarkParameters.from_spectral_radius(0.9), damping=RayleighDamping(alpha_per_s=2e6))
    placed.set_mode("dynamic")
    meta = load_beam_state(path, placed, rotation=T.rotation)
    assert meta["what"] == "test"
    keys2, x2 = _by_input_index(comm, placed, placed.vertex_positions())
    np.testing.assert_array_equal(keys, keys2)
    np.testing.assert_allclose(x2, T.apply(x0), atol=1e-12)
    assert placed.strain_energy() == pytest.approx(e0, rel=1e-9)
    assert placed.kinetic_energy() == pytest.approx(k0, rel=1e-9)
    with pytest.raises(InputError, match="does not match this mesh"):
        other = build_braid_mesh(BraidParameters(wires_per_layer=5), comm=comm, merge_hub=True,
                                 with_diagnostics=False)
        load_beam_state(path, BeamModel(other.mesh, BeamSection.circular(0.03), dynamics=NewmarkParameters()))


@pytest.mark.mpi
def test_wire_wall_contact_switches_on_where_wires_leave_the_catheter(comm):
    """Inside the catheter no wire point touches the wall; once the tip has moved behind them, all but the hub may."""


    bm = build_braid_mesh(PARAMS, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = BeamModel(bm.mesh, BeamSection.circular(PARAMS.wire_diameter_mm), vertex_tags=bm.vertex_tags,
                     cell_tags=bm.wire_tags, reference_normal=bm.normals,
                     dynamics=NewmarkParameters.from_spectral_radius(0.9), damping=RayleighDamping(alpha_per_s=2e6))
    beam.set_mode("dynamic")
    sm = sphere(comm, radius=12.0, subdivisions=2)
    sm.mesh.geometry.x[:] += bm.centre
    wall = WallModel(sm.mesh, sm.cell_tags, sm.facet_tags)
    wall.start_dynamics()
    hub = bm.proximal_pole.mean(axis=0)
    d = bm.distal_pole.mean(axis=0) - hub
    d /= np.linalg.norm(d)
    tip = lambda t: 40.0 if t < 0.5 else 0.5  # noqa: E731  (0.5 mm behind the hub: every wire point is out)
    system = DeviceSystem(beam, wire_tags=bm.wire_tags, vertex_tags=bm.vertex_tags, wire_radius_mm=R_WIRE,
                          catheter=CatheterLumen(hub - d, d, 4.0, 40.0), laws=default_laws(wire_radius_mm=R_WIRE),
                          wall=wall, hub_path=lambda t: np.zeros(3), catheter_path=lambda t: (4.0, tip(t)),
                          max_penetration_mm=R_WIRE)

    def active():
        return comm.allreduce(int(np.count_nonzero(system.wall_active[: beam.owned_vertices])), op=MPI.SUM)

    for t in (0.25, 1.0):
        rep = system.step(t, 0.25 if t < 0.5 else 0.75)
        assert rep.converged and system.check(rep) is None
        system.commit(t, 0.25 if t < 0.5 else 0.75)
        if t < 0.5:
            assert active() == 0
    n_vertices = bm.mesh.topology.index_map(0).size_global
    assert active() == n_vertices - 1  # all but the hub
    system.destroy()


@pytest.mark.mpi
def test_stage_checkpoint_round_trip_and_rank_count_check(comm):
    """A stage checkpoint restores the whole system; a half-written one (no metadata), one of another format
    version or one whose state is not the one its metadata names is refused."""


    system = _crimped_a_little(comm)
    folder = Path(comm.bcast(tempfile.mkdtemp() if comm.rank == 0 else None, root=0))
    x0 = system.beam.vertex_positions().copy()
    h0 = system.contact.snapshot()["h_keys"].copy()
    save_stage_checkpoint(folder, "settle", system, comm=comm, meta={"t": system.beam.t})
    assert read_stage_meta(folder, "settle")["ranks"] == comm.size
    system.step(1.25, 0.25)
    system.commit(1.25, 0.25)
    assert not np.allclose(system.beam.vertex_positions(), x0)
    meta = load_stage_checkpoint(folder, "settle", system, comm=comm)
    assert meta["t"] == pytest.approx(1.0)
    np.testing.assert_allclose(system.beam.vertex_positions(), x0, atol=1e-14)
    np.testing.assert_array_equal(system.contact.snapshot()["h_keys"], h0)
    with pytest.raises(InputError, match="no complete checkpoint"):
        load_stage_checkpoint(folder, "blooming", system, comm=comm)
    comm.barrier()
    if comm.rank == 0:  # another format version, then a state that is not the one the metadata names
        m = json.loads((folder / "settle.json").read_text())
        (folder / "settle.json").write_text(json.dumps(dict(m, format_version=1)))
    comm.barrier()
    with pytest.raises(InputError, match="format version 1.*carry_run.py convert"):
        load_stage_checkpoint(folder, "settle", system, comm=comm)
    comm.barrier()
    if comm.rank == 0:
        (folder / "settle.json").write_text(json.dumps(dict(m, state_sha256="0" * 64)))
    comm.barrier()
    with pytest.raises(InputError, match="is not the state"):
        load_stage_checkpoint(folder, "settle", system, comm=comm)
    system.destroy()


@pytest.mark.mpi
def test_an_idle_wall_is_frozen_and_a_step_that_touches_it_is_solved_again_with_it(comm):
    """``freeze_idle_wall``: the braid squeezed inside a sphere it does not reach takes the steps and the
    iterates of the run with the whole coupled system while the wall is frozen (from the second step on:
    before it no last increment says that the wall is at rest); a frozen step whose solution touches the
    wall (here a contact count forced to 1) is solved again with the wall, to the state of the coupled solve."""
    runs = {}
    for freeze in (False, True):
        system, hub, d, r0 = _system(comm, shrink_mm=0.1, wall=True, freeze_idle_wall=freeze)
        x0 = system.beam.vertex_positions().copy()
        recs = AdaptiveStepper(system, StepperOptions(dt_initial=0.25, dt_min=1e-3, dt_max=0.25),
                               label="squeeze").run(0.0, 0.5)
        runs[freeze] = (system, [(r.t, r.iterations) for r in recs])
    (plain, steps_plain), (frz, steps_frz) = runs[False], runs[True]
    assert steps_frz == steps_plain and len(steps_plain) >= 2
    assert plain.wall_frozen_steps == 0 and frz.wall_frozen_steps >= len(steps_plain) - 1 and frz.wall_thaws == 0
    assert frz.solver.frozen == frozenset({1})
    x_frz = frz.beam.vertex_positions()
    assert np.abs(plain.beam.vertex_positions() - x_frz).max() < 1e-9
    assert np.abs(x_frz - x0).max() > 1e-3  # (squeezed: the steps are not trivial)
    for s in (plain, frz):  # an untouched wall moves by round-off only
        assert np.abs(s.wall.U.x.array).max() < WALL_REST_TOL
    frz.contact.active_points = lambda pair_type: 1
    n = frz.wall_frozen_steps
    for s in (plain, frz):
        recs = AdaptiveStepper(s, StepperOptions(dt_initial=0.05, dt_min=1e-3, dt_max=0.05), label="more").run(0.5, 0.55)
        assert len(recs) == 1
    assert frz.wall_frozen_steps == n + 1 and frz.wall_thaws == 1 and frz.solver.frozen == frozenset()
    assert np.abs(plain.beam.vertex_positions() - frz.beam.vertex_positions()).max() < 1e-9
    for s in (plain, frz):
        s.destroy()
