"""What a deployment leaves to look at and take away (issue 28), end to end, serially and on two ranks.

One short deployment (2 x 4 wires into a sphere of radius 3 mm on a tube, ``--stop-after approach``, as the
fast fixture of ``tests/test_deploy_run.py``) must leave ``seat.png`` and ``history.png`` (valid PNG, stated
size, not blank), ``final_state.npz`` and ``export/`` (closed surfaces, read back by pyvista, with bounding
boxes in mm that match the run); ``contour-fenicsx export`` and ``contour-fenicsx compare`` run on the
finished folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI
from test_pictures import check_png  # tests/test_pictures.py

from contour_fenicsx.anatomy import load_anatomy, save_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.io.braid_output import _offscreen_pyvista
from contour_fenicsx.io.export import load_state, open_edges
from contour_fenicsx.io.pictures import COMPARE_SIZE, HISTORY_SIZE, SEAT_SIZE
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube

SPHERE_R, TUBE_R, TUBE_L = 3.0, 1.5, 5.0
R_WIRE = 0.015
ARGS = ["--preset", "quick", "--wires-per-layer", "4", "--release-height", "1.0", "--friction", "p1",
        "--set", "crimp_settle_time_s=0.0005", "--stop-after", "approach"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(comm, root, anatomy, run folder, metrics) of a short deployment."""
    comm = MPI.COMM_WORLD
    root = Path(comm.bcast(str(tmp_path_factory.mktemp("export")) if comm.rank == 0 else None, root=0))
    if comm.rank == 0:
        save_anatomy(generate_sphere_on_tube(tube_radius_mm=TUBE_R, tube_length_mm=TUBE_L, sphere_radius_mm=SPHERE_R,
                                             edge_length_mm=0.6), root / "anatomy")
    comm.barrier()
    out = root / "run"
    assert main(["deploy", "--anatomy", str(root / "anatomy"), *ARGS, "--out", str(out)]) == 0
    return comm, root, root / "anatomy", out, json.loads((out / "metrics.json").read_text())


def _read(path: Path):
    """``pyvista.read`` (pyvista set up as the pictures use it)."""
    return _offscreen_pyvista().read(path)


def _triangles(mesh) -> np.ndarray:
    assert mesh.is_all_triangles
    return mesh.faces.reshape(-1, 4)[:, 1:]


@pytest.mark.mpi
def test_deploy_draws_the_seat_and_the_history(run):
    comm, root, anatomy, out, m = run
    if comm.rank == 0:
        check_png(out / "seat.png", SEAT_SIZE)
        check_png(out / "history.png", HISTORY_SIZE)
    state = load_state(out / "final_state.npz")
    # the state is the run's: all its wires, the rim coverage of its metrics
    assert sorted(set(state.wire_index.tolist())) == list(range(m["n_wires"]))
    assert int(np.count_nonzero(state.rim_covered)) == m["rim_covered_points"]
    assert len(state.rim_covered) == m["rim_points"]
    assert state.info["eta_cov"] == m["eta_cov"] and state.wire_radius_mm == pytest.approx(R_WIRE)
    assert state.info["anatomy_spec"] == str(anatomy.resolve())


@pytest.mark.mpi
def test_the_export_is_closed_readable_and_in_the_run_s_millimetres(run):
    comm, root, anatomy, out, m = run
    ex = out / "export"
    assert {p.name for p in ex.iterdir()} == {"device.stl", "device.vtp", "lumen.stl", "lumen.vtp", "README.txt"}
    assert "mm" in (ex / "README.txt").read_text()
    device = _read(ex / "device.vtp")
    lumen = _read(ex / "lumen.vtp")
    assert open_edges(_triangles(device)) == 0 and open_edges(_triangles(lumen)) == 0
    assert set(np.unique(device.cell_data["wire"]).tolist()) == set(range(m["n_wires"]))
    assert set(np.unique(lumen.cell_data["tag"]).tolist()) == {1, 2, 101}
    for name, ref in (("device.stl", device), ("lumen.stl", lumen)):
        back = _read(ex / name)
        assert back.n_cells == ref.n_cells and np.allclose(back.bounds, ref.bounds, atol=1e-5)
    # the device's centrelines reach as far along the neck normal as the run's metrics say; the tubes lie
    # around them, within the wire radius
    state = load_state(out / "final_state.npz")
    x = np.concatenate(state.wires)
    h = (x - state.neck_center) @ state.neck_normal
    ext = m["device_extent"]
    assert h.min() == pytest.approx(ext["min_height_above_neck_mm"], abs=1e-9)
    assert h.max() == pytest.approx(ext["max_height_above_neck_mm"], abs=1e-9)
    lo, hi = state.bounds()
    b = np.array(device.bounds).reshape(3, 2)
    assert np.all(b[:, 0] <= lo + 1e-6) and np.all(b[:, 0] >= lo - R_WIRE - 1e-6)
    assert np.all(b[:, 1] >= hi - 1e-6) and np.all(b[:, 1] <= hi + R_WIRE + 1e-6)
    # the lumen: the anatomy's box (the wall barely moves before the blooming), in mm: the sphere's top at
    # the tube's end plus the sphere's centre above the tube's rim plus its radius
    b = np.array(lumen.bounds).reshape(3, 2)
    p = load_anatomy(anatomy).points
    assert np.allclose(b, np.c_[p.min(axis=0), p.max(axis=0)], atol=0.01)
    assert b[2, 1] == pytest.approx(TUBE_L + np.sqrt(SPHERE_R**2 - TUBE_R**2) + SPHERE_R, abs=0.05)
    assert np.allclose(b[:2], [[-SPHERE_R, SPHERE_R]] * 2, atol=0.05)


@pytest.mark.mpi
def test_export_and_compare_run_on_the_finished_folder(run, capfd):
    comm, root, anatomy, out, m = run
    again = root / "again"
    capfd.readouterr()
    assert main(["export", str(out), "--format", "msh", "--format", "vtp", "--out", str(again), "--json"]) == 0
    summary = json.loads(capfd.readouterr().out) if comm.rank == 0 else None
    if comm.rank == 0:
        assert summary["open_edges"] == {"device": 0, "lumen": 0}
        assert {p.name for p in (again / "export").iterdir()} == {"device.msh", "device.vtp", "lumen.msh",
                                                                  "lumen.vtp", "README.txt"}
        assert (again / "export" / "lumen.msh").read_text().startswith("$MeshFormat\n4.1")
    comm.barrier()
    assert main(["compare", str(out)]) == 0
    if comm.rank == 0:
        check_png(out / "compare.png", COMPARE_SIZE)
        c = json.loads((out / "compare.json").read_text())
        assert c["deployment"]["eta_cov"] == m["eta_cov"]
        p = c["placement"]
        for key in ("wire_stretch", "fraction_vertices_penetrating_wall", "n_interpenetrating_crossings", "eta_cov"):
            assert key in p
        assert p["n_wires"] == m["n_wires"]
        assert c["placement_minus_deployment"]["eta_cov"] == pytest.approx(p["eta_cov"] - m["eta_cov"])
    comm.barrier()


@pytest.mark.mpi
def test_the_run_s_metrics_carry_the_neck_porosity(run):
    comm, root, anatomy, out, m = run
    assert 0.0 <= m["neck_metal_coverage"] <= 1.0
    assert np.isfinite(m["neck_pore_density_per_mm2"]) and m["neck_pore_density_per_mm2"] >= 0.0
    assert np.isfinite(m["neck_mean_pore_diameter_mm"]) and m["neck_mean_pore_diameter_mm"] >= 0.0
    assert json.loads((out / "metrics.json").read_text())["neck_metal_coverage"] == m["neck_metal_coverage"]
