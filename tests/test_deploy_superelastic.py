"""Superelastic Nitinol wires in the deployment (issue 27): the default wire material.

The reduced deployment of tests/test_deploy_run.py (2 x 4 wires into a sphere of radius 3 mm on a tube of
radius 1.5 mm, release height 1 mm, friction p1) with the default ``wire_material=superelastic``.

Fast: the stages up to the approach carry the fibre history (martensite in the crimp, where the wires
converge on the hub) through the crimped-state file and the stage checkpoints; a run stopped inside the
settling with a partial checkpoint and resumed ends in the same state as the uninterrupted run, fibre
histories included, bit for bit; ``wire_material=elastic`` builds today's elastic wires; bad values are
refused in one line. Slow (``tools/test --all``): the whole deployment with superelastic wires ends seated in
the sac and at rest.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import ufl
from mpi4py import MPI

from contour_fenicsx.beam.superelastic import SuperelasticWires
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import DeploymentParameters, preset
from contour_fenicsx.deploy.resume import prepare_checkpoint_folder
from contour_fenicsx.deploy.stages import device_beam
from contour_fenicsx.deploy.wire_material import superelastic_hook
from contour_fenicsx.errors import InputError, RunStopped
from contour_fenicsx.io.checkpoint import read_npz
from contour_fenicsx.io.export import SeatState, device_point_fields, device_surface, load_state, save_state
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.meshes.braid import build_braid_mesh

SPHERE_R, TUBE_R, TUBE_L = 3.0, 1.5, 5.0
#: The reduced deployment (as tests/test_deploy_run.py's), superelastic wires by default.
PARAMS = dict(wires_per_layer=4, release_height_mm=1.0, friction="p1", crimp_settle_time_s=0.0005)
FAST = ("crimp", "settle", "approach")


def _params(**kw) -> DeploymentParameters:
    return preset("quick", **(PARAMS | kw))


def _anatomy():
    return generate_sphere_on_tube(tube_radius_mm=TUBE_R, tube_length_mm=TUBE_L, sphere_radius_mm=SPHERE_R,
                                   edge_length_mm=0.6)


def _run(folder: Path, params: DeploymentParameters, *, stop_after: str, resume: bool = False,
         max_wall_time_s: float | None = None) -> tuple[dict, list[dict]]:
    """(metrics, history) of a deployment with its checkpoints in ``folder`` (collective)."""
    comm = MPI.COMM_WORLD
    prepare_checkpoint_folder(folder, params, resume=resume, comm=comm)
    dep = Deployment(params, _anatomy(), comm=comm, checkpoint_dir=folder, checkpoint_every_s=1e9,
                     max_wall_time_s=max_wall_time_s)
    try:
        m = dep.run(resume=resume, stop_after=stop_after)
        return m, list(dep.history)
    finally:
        dep.close()


def _shared(tmp_path_factory, name: str) -> Path:
    comm = MPI.COMM_WORLD
    return Path(comm.bcast(str(tmp_path_factory.mktemp(name)) if comm.rank == 0 else None, root=0))


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    """Crimp, settle and approach with superelastic wires: (root folder, metrics, history)."""
    root = _shared(tmp_path_factory, "se_staged")
    m, hist = _run(root / "checkpoints", _params(), stop_after="approach")
    return root, m, hist


def _state(path: Path) -> dict[str, np.ndarray]:
    return read_npz(path)[1]


@pytest.mark.mpi
def test_the_wires_transform_and_their_history_goes_into_every_file(staged):
    root, m, hist = staged
    ck = root / "checkpoints"
    assert m["wire_material"] == "superelastic" and m["stopped_after"] == "approach"
    # the crimp bends the wires past the onset where they converge on the hub (the proximal pole zone)
    peak = m["wire_peaks"]["max_martensite_fraction"]
    assert peak["value"] > 0.1 and peak["stage"] == "crimp"
    assert 0.0 < m["max_martensite_fraction"] <= m["max_fibre_martensite_fraction"] <= 1.0
    at = m["max_martensite_fraction_at"]
    assert at["region"] in ("proximal pole", "distal pole", "body") and 0 <= at["wire"] < 8
    assert 0.0 <= at["polar_angle_deg"] <= 180.0 and at["height_above_neck_mm"] is not None
    assert m["max_wire_strain"] > 0.008  # past the onset strain sigma_s^L / E_A
    assert m["max_wire_strain_at"]["region"] in ("proximal pole", "distal pole", "body")
    # every accepted step's history row has the two figures
    assert {r["stage"] for r in hist} == set(FAST)
    assert all(r["max_martensite_fraction"] is not None and r["max_wire_strain"] > 0 for r in hist)
    assert max(r["max_martensite_fraction"] for r in hist) == pytest.approx(peak["value"], rel=0, abs=0)
    # the fibre history in the crimped-state file and the stage checkpoints, keyed by original cells and dofs
    crimped = _state(ck / "crimped_state.npz")
    xi = crimped["c:hook0.fibre_xi:values"]
    assert xi.shape[1] == 24 and xi.max() > 0.1 and np.all((xi >= 0) & (xi <= 1))
    assert read_npz(ck / "crimped_state.npz")[0]["wire_material"] == "superelastic"
    for s in ("settle", "approach"):
        a = _state(ck / f"{s}.state.npz")
        assert a["hook0.q.fibre_history/fibre_xi"].max() > 0.1
        assert {"hook0.q.fibre_history/fibre_sense", "hook0.q.fibre_history/fibre_sigma",
                "hook0.q.C_N_superelastic/C_N", "hook0.q.martensite_fraction/martensite_fraction"} <= set(a)


@pytest.mark.mpi
def test_a_run_stopped_inside_a_stage_resumes_to_the_same_fibre_state(staged, tmp_path_factory):
    """Stopped after the first settling step (a partial checkpoint), then resumed to the end of the approach:
    the state is the uninterrupted run's bit for bit (one rank; MUMPS in parallel is not bitwise
    reproducible), fibre histories, section tangents and history rows included."""
    root, m, hist = staged
    comm = MPI.COMM_WORLD
    run = _shared(tmp_path_factory, "se_stopped") / "checkpoints"
    if comm.rank == 0:
        shutil.copytree(root / "checkpoints", run)
        for f in list(run.glob("settle*")) + list(run.glob("approach*")):
            f.unlink()
    comm.barrier()
    with pytest.raises(RunStopped):
        _run(run, _params(), stop_after="approach", resume=True, max_wall_time_s=0.0)
    part = json.loads((run / "settle.partial.json").read_text())
    assert part["record"]["steps"] == 1
    assert _state(run / "settle.partial.state.npz")["hook0.q.fibre_history/fibre_xi"].max() > 0.1
    m2, hist2 = _run(run, _params(), stop_after="approach", resume=True)
    assert not list(run.glob("*.partial.*"))
    a, b = _state(root / "checkpoints" / "approach.state.npz"), _state(run / "approach.state.npz")
    fibre = [k for k in a if k.startswith("hook0.")]
    assert len(fibre) >= 7 and set(a) == set(b)
    if comm.size > 1:
        for k in fibre:
            assert np.allclose(a[k], b[k], rtol=1e-6, atol=1e-9), k
        return
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert [r["max_martensite_fraction"] for r in hist2] == [r["max_martensite_fraction"] for r in hist]
    assert [r["time_s"] for r in hist2] == [r["time_s"] for r in hist]
    for k in ("max_martensite_fraction", "max_wire_strain", "max_fibre_martensite_fraction"):
        assert m2[k] == m[k], k


@pytest.mark.mpi
def test_elastic_wires_are_the_elastic_sections_and_superelastic_ones_their_elastic_limit(comm):
    bm = build_braid_mesh(_params().braid_parameters(), comm=comm, merge_hub=True, with_diagnostics=False)
    d = _params().braid_parameters().wire_diameter_mm
    elastic = device_beam(_params(wire_material="elastic"), bm, wire_diameter_mm=d)
    assert elastic.contributions() == [] and superelastic_hook(elastic) is None and elastic.C_NM is None
    # the section constants themselves, as before the superelastic wires
    assert elastic.C_N == ufl.as_vector(elastic._C_N_const) and elastic.C_M == ufl.as_vector(elastic._C_M_const)
    beam = device_beam(_params(), bm, wire_diameter_mm=d)
    hook = superelastic_hook(beam)
    assert isinstance(hook, SuperelasticWires) and beam.contributions() == [hook]
    # at the reference state the superelastic section is the elastic one (E_A A, E_A I) with no inelastic strain
    hook.prepare()
    s = beam.section
    assert np.allclose(hook.C_N.values[..., 0], s.EA_N, rtol=1e-6)
    assert np.allclose(hook.C_M.values[..., 1, 1], s.EI2_Nmm2, rtol=1e-6)
    assert np.allclose(hook.C_M.values[..., 2, 2], s.EI3_Nmm2, rtol=1e-6)
    assert np.abs(beam.Gamma_p.values).max(initial=0.0) == 0.0 and np.abs(beam.K_p.values).max(initial=0.0) == 0.0
    assert hook.martensite_fraction().max(initial=0.0) == 0.0


def test_bad_wire_materials_are_refused_in_one_line(run_cli, tmp_path):
    with pytest.raises(InputError) as exc:
        DeploymentParameters(wire_material="steel")
    assert str(exc.value) == ("wire_material must be one of superelastic, elastic, got 'steel' ('steel' is not a "
                              "wire material)")
    code, out, err = run_cli("deploy", "--case", "I", "--set", "wire_material=plastic", "--out", str(tmp_path / "o"))
    lines = [ln for ln in err.splitlines() if ln.startswith("contour-fenicsx: error: ")]
    assert code == 2 and len(lines) == 1, err
    assert lines[0] == ("contour-fenicsx: error: --set wire_material=plastic: 'plastic' is not a wire material, "
                        "expected one of superelastic, elastic")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.slow
@pytest.mark.timeout(5400)
@pytest.mark.mpi
def test_superelastic_wires_end_seated_in_the_sac_at_rest(tmp_path_factory):
    m, hist = _run(_shared(tmp_path_factory, "se_full") / "checkpoints", _params(), stop_after="release")
    r_wire = 0.015
    assert m["wire_material"] == "superelastic"
    assert m["in_equilibrium"], m
    assert m["kinetic_energy_final"] <= m["kinetic_energy_tol_mJ"]
    assert all(part["value"] <= part["limit"] for part in m["equilibrium"].values()), m["equilibrium"]
    assert m["max_penetration_mm"] < 0.5 * r_wire
    assert m["A_contact_final_mm2"] > 1.0
    x = m["device_extent"]
    assert x["points_outside_lumen"] == 0 and x["fraction_above_neck"] > 0.8
    assert x["max_height_above_neck_mm"] < TUBE_R + 2 * SPHERE_R
    assert 0.0 <= m["max_martensite_fraction"] <= 1.0 and m["max_wire_strain"] > 0
    assert hist[-1]["stage"] == "release"


def test_the_seat_file_and_the_device_surface_carry_the_wire_fields(tmp_path):
    """``final_state.npz`` keeps the per-vertex wire fields; ``device.vtp`` has them on every ring of the tube."""
    wires = [np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]]), np.array([[0.0, 1, 0], [0, 2, 0]])]
    fields = {"martensite_fraction": [np.array([0.0, 0.5, 0.5, 1.0]), np.array([0.2, 0.1])],
              "wire_strain": [np.array([0.01, 0.02, 0.02, 0.03]), np.array([0.0, 0.001])]}
    tri = np.array([[0, 1, 2]])
    state = SeatState(wires=wires, wire_index=np.array([0, 1]), wire_radius_mm=0.015,
                      wall_points=np.eye(3), wall_triangles=tri, wall_tags=np.array([1]), outlets=[],
                      rim_vertices=np.array([0, 1, 2]), rim_covered=np.array([True, False, True]),
                      neck_center=np.zeros(3), neck_normal=np.array([0.0, 0, 1]), wire_fields=fields)
    save_state(state, tmp_path / "s.npz")
    back = load_state(tmp_path / "s.npz")
    assert sorted(back.wire_fields) == sorted(fields)
    for k, v in fields.items():
        assert all(np.array_equal(a, b) for a, b in zip(v, back.wire_fields[k], strict=True))
    V, _, _ = device_surface(back, n_sides=8)
    pf = device_point_fields(back, n_sides=8)
    assert all(len(a) == len(V) for a in pf.values())
    # the first wire's repeated point is dropped by the tube: 3 rings of 8 and the two cap centres
    assert np.array_equal(pf["martensite_fraction"][:26], np.r_[np.repeat([0.0, 0.5, 1.0], 8), 0.0, 1.0])
