"""Pictures of a run (issue 28): ``seat.png``, ``history.png``, the studies' overlays, from a fast placement.

The state the picture functions take (:class:`~contour_fenicsx.io.export.SeatState`) comes here from the
fast placement of a 2 x 4 braid in a sphere-on-tube aneurysm (no mechanics: quick); the deployment's own
hook is checked end to end in ``tests/test_export.py``. A picture must be a valid PNG of the stated size and
not blank (its pixels vary); the surfaces the pictures and the export draw are closed.
"""

from __future__ import annotations

import csv
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI
from PIL import Image

from contour_fenicsx.anatomy import save_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.deploy.run import write_seat_outputs
from contour_fenicsx.io import ResultDir
from contour_fenicsx.io.deploy_output import HISTORY_COLUMNS
from contour_fenicsx.io.export import (
    chain_polylines,
    device_surface,
    load_state,
    lumen_surface,
    open_edges,
    save_state,
    state_from_placement,
    tube,
)
from contour_fenicsx.io.pictures import (
    HISTORY_SIZE,
    SEAT_SIZE,
    history_png,
    legend_lines,
    overlay_histories_png,
    seat_png,
    stage_spans,
)
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.placement import fast_placement, placement_report


def check_png(path: Path, size: tuple[int, int]) -> np.ndarray:
    """Assert ``path`` is a PNG of ``size`` (width, height) whose pixels are not all alike; return them."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR" and struct.unpack(">II", data[16:24]) == size
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        px = np.asarray(im.convert("RGB"), dtype=float)
    assert px.shape == (size[1], size[0], 3)
    assert px.std() > 10.0, f"{path} is (nearly) blank"
    # not one flat colour with a few specks either: a fair share of the picture differs from the background
    bg = np.median(px.reshape(-1, 3), axis=0)
    assert np.mean(np.abs(px - bg).sum(axis=2) > 30) > 0.02
    return px


@pytest.fixture(scope="module")
def placed():
    """(anatomy, state) of the fast placement of a 2 x 4 braid in a sphere of radius 3 mm on a tube."""
    an = generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0, edge_length_mm=0.6)
    ref = braid_geometry(BraidParameters(wires_per_layer=4))
    pl = fast_placement(ref, an)
    report = placement_report(pl, ref, an)
    return an, report, state_from_placement(pl, an, report)


def _history_csv(path: Path, *, columns=HISTORY_COLUMNS) -> Path:
    stages = ["crimp"] * 5 + ["settle"] * 4 + ["approach"] * 6 + ["blooming"] * 8 + ["release"] * 7
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for i, s in enumerate(stages):
            w.writerow({"time_s": 0.01 * (i + 1), "stage": s, "A_contact_mm2": max(0.0, i - 12) * 0.4,
                        "u_tip_mm": 0.05 * i, "u_tip_axial_mm": 0.04 * i, "active_pairs": 3 * i,
                        "active_wire_wire": 2 * i, "active_wire_wall": max(0, i - 12), "active_wire_catheter": 5,
                        "dt_s": 1e-3 * (1 + i % 3), "newton_iterations": 4, "forced": 0})
    return path


def test_seat_png_of_a_placement_shows_both_views_and_the_rim(placed, tmp_path):
    an, report, state = placed
    px = check_png(seat_png(state, tmp_path / "seat.png"), SEAT_SIZE)
    # the two views are each drawn (both halves of the picture hold something)
    for half in (px[:, : SEAT_SIZE[0] // 2], px[:, SEAT_SIZE[0] // 2:]):
        assert half.std() > 10.0
    # the rim colours of the placement's criterion: covered green, uncovered red
    assert (report["eta_cov"] == 1.0) == bool(state.rim_covered.all())
    assert (report["eta_cov"] == 0.0) == (not state.rim_covered.any())
    lines = legend_lines(state)
    assert any(s.startswith("eta_cov") for s in lines) and any(s.startswith("g_max") for s in lines)
    assert any("contact area" in s for s in lines)
    assert any("stretch" in s for s in lines) and any("penetration" in s for s in lines)


def test_history_png_reads_the_columns_that_exist(tmp_path):
    check_png(history_png(_history_csv(tmp_path / "history.csv"), tmp_path / "history.png"), HISTORY_SIZE)
    # an older history without the per-pair counts and the step size still draws
    few = _history_csv(tmp_path / "few.csv", columns=("time_s", "stage", "A_contact_mm2", "u_tip_mm"))
    check_png(history_png(few, tmp_path / "few.png", size=(800, 600)), (800, 600))
    spans = stage_spans(np.array([0.1, 0.2, 0.3, 0.4]), np.array(["a", "a", "b", "b"]))
    assert spans == [("a", 0.1, 0.2), ("b", 0.2, 0.4)]


def test_the_studies_overlay_their_cases_in_one_figure(tmp_path):
    cases = {"p1": _history_csv(tmp_path / "a.csv"), "r": _history_csv(tmp_path / "b.csv"),
             "missing": tmp_path / "none.csv"}
    check_png(overlay_histories_png(cases, tmp_path / "study.png"), HISTORY_SIZE)


def test_tubes_are_closed_outward_and_of_the_wire_section():
    r, n, L = 0.015, 8, 2.0
    x = np.c_[np.zeros(11), np.zeros(11), np.linspace(0.0, L, 11)]
    V, T = tube(x, r, n_sides=n)
    assert open_edges(T) == 0
    # divergence theorem: the volume of the outward surface is that of the polygonal prism
    vol = np.einsum("ij,ij->i", V[T[:, 0]], np.cross(V[T[:, 1]], V[T[:, 2]])).sum() / 6.0
    assert vol == pytest.approx(0.5 * n * r**2 * math.sin(2 * math.pi / n) * L, rel=1e-10)
    # a bent, shuffled wire: chained back in order, still one closed tube
    s = np.linspace(0.0, math.pi, 30)
    pts = np.c_[np.cos(s), np.sin(s), 0.1 * s]
    cells = np.c_[np.arange(29), np.arange(1, 30)]
    order = np.random.default_rng(0).permutation(29)
    lines, owner = chain_polylines(cells[order], np.zeros(29, dtype=int), pts)
    assert len(lines) == 1 and owner.tolist() == [0]
    assert np.allclose(lines[0], pts) or np.allclose(lines[0], pts[::-1])
    assert open_edges(tube(lines[0], r)[1]) == 0


def test_the_surfaces_of_a_state_are_closed_and_it_reads_back(placed, tmp_path):
    an, report, state = placed
    V, T, W = device_surface(state)
    assert open_edges(T) == 0 and set(W.tolist()) == set(range(8))
    V, T, G = lumen_surface(state)
    assert open_edges(T) == 0
    vol = np.einsum("ij,ij->i", V[T[:, 0]], np.cross(V[T[:, 1]], V[T[:, 2]])).sum() / 6.0
    assert vol == pytest.approx(an.summary()["enclosed_volume_mm3"], rel=1e-9) and vol > 0  # outward
    assert set(G.tolist()) == {1, 2, 101}
    save_state(state, tmp_path / "s.npz")
    back = load_state(tmp_path / "s.npz")
    assert len(back.wires) == len(state.wires) and all(np.array_equal(a, b) for a, b in zip(back.wires, state.wires))
    assert np.array_equal(back.rim_covered, state.rim_covered) and back.info == state.info
    assert back.outlets[0][0] == 101 and np.array_equal(back.outlets[0][1], state.outlets[0][1])


def test_no_pictures_leaves_the_export_and_the_state(placed, tmp_path):
    an, report, state = placed
    out = ResultDir(tmp_path / "run", comm=MPI.COMM_SELF)
    write_seat_outputs(out, state, pictures=False, comm=MPI.COMM_SELF)
    out.commit()
    names = {p.name for p in (tmp_path / "run").iterdir()}
    assert {"final_state.npz", "export"} <= names and not names & {"seat.png", "history.png"}


def test_place_draws_the_seat(placed, tmp_path):
    an = placed[0]
    save_anatomy(an, tmp_path / "anatomy")
    assert main(["place", "--anatomy", str(tmp_path / "anatomy"), "--wires-per-layer", "4", "--out",
                 str(tmp_path / "p")]) == 0
    check_png(tmp_path / "p" / "seat.png", SEAT_SIZE)
