"""The equilibrium criterion of a seated device (issue 27): local and net force balance, kinetic energy, pole drift.

The pure function on synthetic states that are and are not in equilibrium (each part failing on its own), the
scales of the local limits, the pole drift over short and long histories, an old checkpoint folder that still
names the removed absolute threshold, and the criterion on a real (squeezed, then released) device system.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mpi4py import MPI
from test_deploy_system import PARAMS, _crimped_a_little  # tests/test_deploy_system.py: a 2 x 4 braid squeezed

from contour_fenicsx.deploy.equilibrium import EquilibriumCriterion, equilibrium_check, force_scales, pole_drift
from contour_fenicsx.deploy.protocol import DeploymentParameters, preset
from contour_fenicsx.deploy.resume import PARAMETERS_FILE, RELEASE_ONLY, prepare_checkpoint_folder
from contour_fenicsx.errors import InputError

#: The full device's scales (benchmarks/results/residual_split_full_I.json): EI (N mm^2), median element (mm).
EI, L, R = 1.99e-3, 0.211, 0.0143
CRIT = EquilibriumCriterion()  # the defaults: delta = 0.1 r, 1 % of the wall force, 0.01 mm, 1e-8 mJ, 0.2 s
F_LIM, M_LIM = force_scales(EI_Nmm2=EI, element_length_mm=L, deflection_mm=0.1 * R)
WALL_N = 0.328
PARAMS_MAX_ELEMENT_MM = PARAMS.max_element_length_mm


def _history(*, drift_mm: float = 0.0, periods: float = 2.0, n: int = 40) -> list[dict]:
    """Release rows over ``periods`` periods; the pole moves by ``drift_mm`` (along x) over the last 10 % of it."""
    t = np.linspace(0.0, periods * CRIT.period_s, n + 1)[1:]
    late = np.clip((t - 0.9 * t[-1]) / (0.1 * t[-1]), 0.0, 1.0)
    return [{"time_s": float(ti), "stage": "release", "u_tip_mm": 0.1 + drift_mm * w,
             "hub_position_mm": [drift_mm * w, 0.1, 0.0]} for ti, w in zip(t, late)]


def _state(n: int = 200, seed: int = 0) -> dict:
    """Out-of-balance loads well inside the limits (a quarter of them), with a nearly zero resultant."""
    rng = np.random.default_rng(seed)
    f = rng.normal(size=(n, 3))
    f -= f.mean(axis=0)
    f *= 0.25 * F_LIM / np.linalg.norm(f, axis=1).max()
    m = rng.normal(size=(n, 3))
    m *= 0.25 * M_LIM / np.linalg.norm(m, axis=1).max()
    return {"forces": f, "moments": m, "free": np.ones(n, dtype=bool), "wall_forces": 0.1 * f[:50].copy()}


def _check(state: dict, *, history=None, ke: float = 1e-10, wall_N: float = WALL_N, **kw):
    return equilibrium_check(state["forces"], state["moments"], free=state["free"],
                             wall_forces=state["wall_forces"], EI_Nmm2=EI, element_length_mm=L, wire_radius_mm=R,
                             wall_contact_force_N=wall_N, kinetic_energy_mJ=ke,
                             history=_history() if history is None else history, criterion=CRIT, **kw)


def test_the_local_limits_deflect_and_rotate_one_clamped_element_by_a_tenth_of_a_wire_radius():
    delta = 0.1 * R
    # the cantilever under a tip force P deflects P l^3 / (3 EI); under a tip moment M it rotates M l / EI
    assert F_LIM * L ** 3 / (3 * EI) == pytest.approx(delta, rel=1e-12)
    assert M_LIM * L / EI == pytest.approx(delta / L, rel=1e-12)
    # the full device: 3 (delta / l) EI / l^2 = 0.0203 EI / l^2, 9e-4 N; the measured seat's largest nodal
    # residual was 0.30 EI / l^2 (benchmarks/JOURNAL.md): fifteen times that
    assert F_LIM / (EI / L ** 2) == pytest.approx(3 * delta / L, rel=1e-12)
    assert 8e-4 < F_LIM < 1e-3
    assert 0.30 * EI / L ** 2 > 10 * F_LIM


def test_a_state_in_equilibrium_meets_every_part():
    st = _state()
    c = _check(st)
    assert c.met and c.failing() == [] and c.describe_failing() == ""
    d = c.as_dict()
    assert set(d) == {"node_force", "node_moment", "net_force", "kinetic_energy", "pole_drift"}
    for part in d.values():
        assert set(part) >= {"value", "limit", "unit", "met"} and part["met"] is True
    assert d["node_force"]["unit"] == "N" and d["node_moment"]["unit"] == "N mm" and d["pole_drift"]["unit"] == "mm"
    assert d["node_force"]["limit"] == pytest.approx(F_LIM) and d["node_moment"]["limit"] == pytest.approx(M_LIM)
    assert d["net_force"]["limit"] == pytest.approx(0.01 * WALL_N)
    assert d["node_force"]["value"] == pytest.approx(0.25 * F_LIM)
    json.dumps(d)  # JSON-friendly
    assert c.scales["bending_force_N"] == pytest.approx(EI / L ** 2)


def test_each_part_fails_on_its_own():
    base = _state()
    # one node out of balance by 1.5 limits, balanced by its neighbour: only the local force part fails
    st = {k: v.copy() for k, v in base.items()}
    st["forces"][7] += [1.5 * F_LIM, 0, 0]
    st["forces"][8] -= [1.5 * F_LIM, 0, 0]
    assert _check(st).failing() == ["node_force"]
    # the same at a wall vertex (not part of the resultant over the wires)
    st = {k: v.copy() for k, v in base.items()}
    st["wall_forces"][3] = [0, 0, 2 * F_LIM]
    assert _check(st).failing() == ["node_force"]
    # ... but not at a node whose translations are prescribed
    st = {k: v.copy() for k, v in base.items()}
    st["forces"][7] = [0, 0, 50 * F_LIM]
    st["free"][7] = False
    assert _check(st).met
    st = {k: v.copy() for k, v in base.items()}
    st["moments"][11] = [0, 1.2 * M_LIM, 0]
    assert _check(st).failing() == ["node_moment"]
    # every node pushed the same way by half the local limit: each node balanced enough, the device drifts
    st = {k: v.copy() for k, v in base.items()}
    st["forces"] = st["forces"] * 0.0 + [0.0, 0.5 * F_LIM, 0.0]
    c = _check(st)
    assert c.failing() == ["net_force"]
    assert c.net_force.value == pytest.approx(200 * 0.5 * F_LIM)
    assert _check(base, ke=2e-8).failing() == ["kinetic_energy"]
    assert _check(base, history=_history(drift_mm=0.02)).failing() == ["pole_drift"]
    assert "pole_drift 2.00e-02 > 1.00e-02 mm" in _check(base, history=_history(drift_mm=0.02)).describe_failing()


def test_without_wall_contact_the_net_force_falls_back_to_the_bending_force():
    st = _state()
    c = _check(st, wall_N=0.0)
    assert c.net_force.limit == pytest.approx(0.01 * EI / L ** 2) and "EI/l^2" in c.net_force.note
    # a grazing contact does not tighten it below that either
    assert _check(st, wall_N=1e-6).net_force.limit == pytest.approx(0.01 * EI / L ** 2)
    assert _check(st, wall_N=1.0).net_force.limit == pytest.approx(0.01) and not _check(st, wall_N=1.0).net_force.note
    st["forces"] = st["forces"] * 0.0
    st["forces"][:3] = [0.0, 0.0, 0.4 * 0.01 * EI / L ** 2]
    assert _check(st, wall_N=0.0).failing() == ["net_force"]


def test_the_pole_drift_needs_a_whole_period_and_counts_only_its_last_one():
    T = CRIT.period_s
    # at rest for two periods
    assert pole_drift(_history(), period_s=T) == (0.0, T)
    # less than a period of rows: not at rest, even if the pole did not move
    short = _history(periods=0.8)
    drift, covered = pole_drift(short, period_s=T)
    assert drift == 0.0 and covered == pytest.approx(0.8 * T - 0.8 * T / 40)
    c = _check(_state(), history=short)
    assert c.failing() == ["pole_drift"] and "covers" in c.pole_drift.note
    assert not _check(_state(), history=[]).pole_drift.met and math.isnan(_check(_state(), history=[]).pole_drift.value)
    # a large early move (the seat after the hub's release) outside the last period does not count
    rows = _history(periods=3.0, n=60)
    for r in rows[:20]:  # the first period
        r["hub_position_mm"] = [0.0, 0.1 + 0.5 * (1 - r["time_s"] / T), 0.0]
        r["u_tip_mm"] = float(np.linalg.norm(r["hub_position_mm"]))
    assert pole_drift(rows, period_s=T)[0] == pytest.approx(0.0, abs=1e-15)
    assert pole_drift(rows, period_s=2.5 * T)[0] == pytest.approx(0.25)  # from the row at t = 0.5 T on
    # the window starts at the last row at or before t_end - T: a move between that row and the next counts
    rows = _history(periods=2.0, n=40)
    rows[19]["hub_position_mm"] = [0.0, 0.13, 0.0]  # t = T exactly
    assert pole_drift(rows, period_s=T)[0] == pytest.approx(0.03)
    # the hub's position, not only its distance from the release point: a move around it counts
    rows = _history()
    for r in rows[-5:]:
        r["hub_position_mm"] = [0.1 * math.sin(0.3), 0.1 * math.cos(0.3), 0.0]  # u_tip stays 0.1
    assert pole_drift(rows, period_s=T)[0] == pytest.approx(2 * 0.1 * math.sin(0.15), rel=1e-12)
    assert pole_drift([{k: v for k, v in r.items() if k != "hub_position_mm"} for r in rows], period_s=T)[0] == 0.0
    # rows without positions: the change of u_tip_mm; rows of other stages are not the release's
    rows = [{k: v for k, v in r.items() if k != "hub_position_mm"} for r in _history(drift_mm=0.004)]
    assert pole_drift(rows, period_s=T)[0] == pytest.approx(0.004)
    blooming = [{"time_s": -0.01 * k, "stage": "blooming", "u_tip_mm": 5.0} for k in range(30, 0, -1)]
    assert pole_drift(blooming + short, period_s=T)[1] < T


@pytest.mark.mpi
def test_the_parts_over_ranks_are_those_of_the_whole_arrays(comm):
    st = _state(n=301, seed=4)
    st["forces"][:, 1] += 0.2 * F_LIM  # a resultant to compare
    whole = _check(st)
    parts = np.array_split(np.arange(301), comm.size)[comm.rank]
    wparts = np.array_split(np.arange(50), comm.size)[comm.rank]
    mine = {"forces": st["forces"][parts], "moments": st["moments"][parts], "free": st["free"][parts],
            "wall_forces": st["wall_forces"][wparts]}
    split = _check(mine, comm=comm)
    for k, p in whole.parts().items():
        assert split.parts()[k].value == pytest.approx(p.value, rel=1e-12), k
        assert split.parts()[k].met == p.met, k


def test_parameters_name_the_criterion_and_an_old_folder_with_the_removed_threshold_resumes(tmp_path):
    p = DeploymentParameters()
    assert (p.equilibrium_deflection_wire_radii, p.equilibrium_net_force_fraction, p.equilibrium_pole_drift_mm) == \
        (0.1, 0.01, 0.01)
    assert "equilibrium_residual_tol_N" not in p.as_dict()
    assert EquilibriumCriterion.from_parameters(p) == CRIT
    assert {"equilibrium_deflection_wire_radii", "equilibrium_net_force_fraction",
            "equilibrium_pole_drift_mm"} <= RELEASE_ONLY
    for key, bad in (("equilibrium_deflection_wire_radii", 0.0), ("equilibrium_net_force_fraction", 1.5),
                     ("equilibrium_pole_drift_mm", -0.01)):
        with pytest.raises(InputError, match=key):
            preset("quick", **{key: bad})
    # a folder written before the criterion: the absolute threshold, none of the new parameters
    ck = tmp_path / "checkpoints"
    new = preset("quick", wires_per_layer=4)
    old = {k: v for k, v in new.as_dict().items() if not k.startswith("equilibrium_")}
    old["equilibrium_residual_tol_N"] = 5e-3
    ck.mkdir()
    (ck / PARAMETERS_FILE).write_text(json.dumps(old))
    prepare_checkpoint_folder(ck, new, resume=True, comm=MPI.COMM_SELF)  # before its release: it resumes
    assert json.loads((ck / PARAMETERS_FILE).read_text()) == new.as_dict()
    # a folder whose release ran with the same new parameters but still names the removed key resumes too
    (ck / PARAMETERS_FILE).write_text(json.dumps({**new.as_dict(), "equilibrium_residual_tol_N": 5e-3}))
    (ck / "release.json").write_text("{}")
    prepare_checkpoint_folder(ck, new, resume=True, comm=MPI.COMM_SELF)
    # the other parameters are still compared
    (ck / PARAMETERS_FILE).write_text(json.dumps({**old, "release_height_mm": 1.5}))
    (ck / "release.json").unlink()
    with pytest.raises(InputError, match="release_height_mm"):
        prepare_checkpoint_folder(ck, new, resume=True, comm=MPI.COMM_SELF)


@pytest.mark.mpi
def test_on_a_squeezed_braid_the_held_hub_balances_the_resultant_and_a_freed_one_carries_it(comm):
    """The 2 x 4 braid squeezed by the catheter, its hub held: the resultant over the free nodes is the hub's
    reaction (internal forces sum to zero); the hub released at once carries it alone, as the largest nodal
    force, and the resultant vanishes. The same parts on every rank."""
    system = _crimped_a_little(comm)
    held = system.equilibrium(CRIT, history=[])
    rows = system.static_residual_rows()[0].reshape(-1, 6)
    r_node = comm.allreduce(float(np.linalg.norm(rows[:, :3], axis=1).max(initial=0.0)), op=MPI.MAX)
    assert held.node_force.value == pytest.approx(r_node, rel=1e-12)
    assert held.node_force.value <= system.equilibrium_residual()
    assert held.scales["EI_Nmm2"] == pytest.approx(system.beam.section.EI2_Nmm2)
    assert 0.5 * PARAMS_MAX_ELEMENT_MM < held.scales["element_length_mm"] <= PARAMS_MAX_ELEMENT_MM
    system.release_hub(t=1.0, fade_time_s=0.5)  # (only to read the hub's reaction)
    h = system.releases[0]
    reaction = comm.allreduce(h.reaction.sum(axis=0) if len(h.reaction) else np.zeros(6), op=MPI.SUM)
    hub_force = float(np.linalg.norm(reaction[:3]))
    assert hub_force > 1e-6
    assert held.net_force.value == pytest.approx(hub_force, rel=1e-6)
    system.destroy()
    system = _crimped_a_little(comm)
    system.release_hub()  # at once
    free = system.equilibrium(CRIT, history=[])
    assert free.node_force.value == pytest.approx(hub_force, rel=1e-3)
    assert free.net_force.value < 1e-3 * hub_force
    # the criterion holds the hub's reaction against one element's stiffness: a tenth of the deflection fails it
    scale = 0.1 * hub_force / free.node_force.limit
    tight = system.equilibrium(EquilibriumCriterion(deflection_wire_radii=scale * CRIT.deflection_wire_radii),
                               history=[])
    assert tight.node_force.limit == pytest.approx(0.1 * hub_force, rel=1e-9)
    assert "node_force" in tight.failing() and "net_force" not in tight.failing()
    assert free.failing() == ["pole_drift"]  # (no history: not known to be at rest)
    values = np.array([p.value for p in free.parts().values()])
    np.testing.assert_array_equal(np.array(comm.allgather(values)), np.array([values] * comm.size))
    system.destroy()
