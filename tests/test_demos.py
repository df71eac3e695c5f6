"""The literate demos in ``demos/`` run and leave what they promise.

Each demo is imported by its path (with ``demos/`` on ``sys.path``, where
``python demos/NAME.py`` puts it, for the shared ``_demo_support.py``) and its
``main(argv)`` called, as ``python demos/NAME.py ...`` would. Fast (serially
and under ``mpiexec -n 2``): every demo in its fast mode (2 x 4 wires, the test settings of
tests/test_deploy_run.py, stopped after the approach): exit status 0, the
result files, finite metrics, the parameters the demo explained, and a device
still crimped in the catheter behind its tip at the release height, its hub
on the neck axis. Also (serially, cheap): the equivalent command line a demo
prints gives back its parameters, ``--fast``, refused release heights and the
import of a user's surface. Slow: Case I deployed to the end with 2 x 4 wires.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

from contour_fenicsx.cli import build_parser
from contour_fenicsx.deploy import preset
from contour_fenicsx.deploy.run import parameters_from_args
from contour_fenicsx.io.surfaces import write_surface
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube

DEMOS = Path(__file__).resolve().parent.parent / "demos"
#: The fast mode, spelled out (``--fast`` is its shorthand, tested separately).
FAST = ["--wires-per-layer", "4", "--stop-after", "approach", "--set", "crimp_settle_time_s=0.0005"]
R_WIRE = 0.015
STAGES_FAST = ["crimp", "settle", "approach"]
ALL_DEMOS = ["demo_case_I", "demo_case_II", "demo_case_III", "demo_imported_surface"]


def load_demo(name: str):
    """The demo module ``demos/<name>.py``, imported by its path."""
    if str(DEMOS) not in sys.path:
        sys.path.insert(0, str(DEMOS))
    spec = importlib.util.spec_from_file_location(f"contour_demo_{name}", DEMOS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _finite(m: dict, keys) -> None:
    for k in keys:
        assert isinstance(m[k], (int, float)) and not isinstance(m[k], bool) and math.isfinite(m[k]), (k, m[k])


def _check_outputs(out: Path, stages: list[str]) -> tuple[dict, dict, dict]:
    """The files a demo promises; return (metrics, parameters, summary)."""
    for name in ("metrics.json", "history.csv", "parameters.json", "manifest.json", "deploy.log", "demo_summary.json",
                 "anatomy/anatomy.json", "anatomy/wall.vtp"):
        assert (out / name).is_file(), name
    for name in ("crimp.bp", "device.bp", "wall.bp") if len(stages) > 1 else ("crimp.bp",):  # (placed after stage 0)
        assert (out / name).is_dir(), name
    for s in stages:
        assert (out / "checkpoints" / f"{s}.json").is_file(), s
    m = json.loads((out / "metrics.json").read_text())
    params = json.loads((out / "parameters.json").read_text())
    summary = json.loads((out / "demo_summary.json").read_text())
    with open(out / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert [s for i, s in enumerate(r["stage"] for r in rows) if i == 0 or s != rows[i - 1]["stage"]] == stages
    assert summary["parameters"] == params  # the demo explained exactly what ran
    for k, v in summary["metrics"].items():
        assert v == m[k], k
    assert summary["interpretation"] and all(isinstance(s, str) and s for s in summary["interpretation"])
    _finite(m, ("eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2", "A_contact_final_mm2", "u_tip_final_mm",
                "u_tip_axial_final_mm", "hub_height_above_neck_mm", "max_penetration_mm", "max_penetration_history_mm",
                "kinetic_energy_final", "residual_norm_final"))
    return m, params, summary


@pytest.mark.mpi
@pytest.mark.parametrize("name", ALL_DEMOS)
def test_each_demo_runs_its_fast_mode_and_leaves_the_device_in_the_catheter(name, shared_tmp, comm, capsys):
    out = shared_tmp / name
    assert load_demo(name).main([*FAST, "--out", str(out)]) == 0
    m, params, summary = _check_outputs(out, STAGES_FAST)
    g = summary["anatomy"]
    assert m["stopped_after"] == "approach" and list(m["stages"]) == STAGES_FAST
    assert m["ranks"] == comm.size and m["n_wires"] == 8
    assert params["wires_per_layer"] == 4 and params["crimp_settle_time_s"] == 0.0005 and params["preset"] == "quick"
    # the anatomy the demo explained: a planar rim, a release height inside the sac with room ahead on the axis
    assert g["rim_planarity_mm"] < 1e-6 and g["rim_length_mm"] > 0
    h = g["release_height_mm"]
    assert h == params["release_height_mm"] and 0 < h < g["axis_depth_mm"] - 0.5 <= g["dome_height_mm"]
    # still crimped: every wire point behind the catheter tip (at the release height), no wall contact, the whole
    # rim uncovered, nothing pressed into the catheter
    x = m["device_extent"]
    assert x["max_height_above_neck_mm"] < h
    assert m["A_contact_final_mm2"] == 0.0 and m["eta_cov"] == 0.0 and m["rim_covered_points"] == 0
    assert m["g_max_mm"] == pytest.approx(math.sqrt(4 * math.pi * m["A_neck_eq_mm2"]), rel=1e-12)  # the whole rim
    assert m["g_max_mm"] == pytest.approx(g["rim_length_mm"], rel=1e-3)  # (the wall hardly moved)
    assert m["max_penetration_history_mm"] < 0.5 * R_WIRE
    # the hub is the lowest point, on the neck axis, u_tip behind the point where the pusher will let it go
    hub = m["hub_height_above_neck_mm"]
    assert x["min_height_above_neck_mm"] == pytest.approx(hub, abs=1e-9)
    assert m["u_tip_final_mm"] == pytest.approx(params["hub_final_offset_mm"] - hub, abs=1e-6)
    assert m["u_tip_axial_final_mm"] == pytest.approx(-m["u_tip_final_mm"], abs=1e-6)
    assert 9.0 < m["u_tip_final_mm"] < 13.0  # about the crimped length
    # the catheter axis as the demo measured it: through the parent vessel's far wall (sidewall cases: the
    # crimped wires beyond it are outside the lumen) or along the vessel to an open end (terminal: none)
    behind = g["axis_exit_behind_mm"]
    if behind is None:
        assert x["points_outside_lumen"] == 0
    else:
        assert -hub > behind and 0 < x["points_outside_lumen"] < x["n_points"]
    if name == "demo_imported_surface":
        errors = g["relative_error_vs_exact"]  # an inscribed triangulation: a little short of the exact surface
        assert set(errors) == {"rim_length", "sac_area", "sac_volume"}
        assert all(-0.03 < e < 0.0 for e in errors.values()), errors
        assert (out / "synthetic_lumen_m.stl").is_file()
        source = json.loads((out / "anatomy" / "anatomy.json").read_text())["source"]
        assert source["scale"] == 1000.0
    if comm.rank == 0:
        text = " ".join(capsys.readouterr().out.split())  # (the demos wrap their lines)
        assert "What the metrics say" in text and "contour-fenicsx deploy" in text
        if name == "demo_imported_surface":
            assert "looks like metres" in text


def test_fast_is_the_explicit_fast_options_and_explicit_options_win():
    support = load_demo("demo_case_I").demo

    def parse(argv):
        return support.parse_args("", argv, out="x")

    fast, explicit = parse(["--fast"]), parse(FAST)
    assert support.parameters(fast) == support.parameters(explicit)
    assert support.stop_after(fast) == support.stop_after(explicit) == "approach"
    mixed = parse(["--fast", "--wires-per-layer", "6", "--stop-after", "blooming"])
    assert support.parameters(mixed).wires_per_layer == 6 and support.stop_after(mixed) == "blooming"
    assert support.stop_after(parse([])) is None
    assert support.parameters(parse([])) == support.PRESETS["quick"]
    # a demo's own defaults (the imported-surface demo's reduced braid) give way to the explicit options
    assert support.parameters(parse([]), wires_per_layer=4).wires_per_layer == 4
    assert support.parameters(parse(["--wires-per-layer", "6"]), wires_per_layer=4).wires_per_layer == 6
    assert support.parameters(parse(["--set", "wires_per_layer=5"]), wires_per_layer=4).wires_per_layer == 5


def test_the_printed_command_line_gives_back_the_demo_parameters():
    """What a demo prints as the same run from a shell reads back as the same DeploymentParameters."""
    support = load_demo("demo_case_I").demo
    for params, stop in ((preset("quick"), None),
                         (preset("standard", wires_per_layer=6, release_height_mm=1.25, friction="p3d1",
                                 crimp_settle_time_s=0.0005, axial_step_mm=1.0 / 30.0, blooming_predictor=False,
                                 newton_extra_iterations=3, newton_line_search="bt", wall_edge_length_mm=0.55),
                          "blooming")):
        words = shlex.split(support.shell_command(["--case", "I"], params, stop=stop, out=Path("a b")))
        assert words[:2] == ["contour-fenicsx", "deploy"]
        args = build_parser().parse_args(words[1:])
        assert parameters_from_args(args) == params, words
        assert args.stop_after == stop and args.case == "I" and args.out == "a b"


def test_a_release_height_against_the_wall_on_the_axis_is_refused(tmp_path, capsys):
    """Case III: its dome point lies off the catheter axis, so a release height the dome height would allow puts
    the tip against the wall on the axis; the deployment refuses it before any stage."""
    demo = load_demo("demo_case_III")
    out = tmp_path / "high"
    assert demo.main(["--release-height", "5.8", "--wires-per-layer", "4", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert "release height 5.8 mm" in captured.err and "--release-height" in captured.err
    assert not (out / "metrics.json").exists() and not (out / "checkpoints" / "crimp.json").exists()
    # the bound the demo printed is the one the deployment applies: below the dome height, from the wall on the axis
    text = " ".join(captured.out.split())
    bound = float(text.split("this anatomy allows 0 to ")[1].split(" mm")[0])
    dome = float(text.split("deg off the catheter axis and ")[1].split(" mm")[0])
    assert bound < 5.8 < dome - 0.5


def test_the_imported_surface_demo_takes_a_surface_in_mm_with_its_neck_plane(tmp_path, capsys):
    demo = load_demo("demo_imported_surface")
    with pytest.raises(SystemExit) as usage:  # a surface needs its neck plane
        demo.main(["--surface", str(tmp_path / "a.stl")])
    assert usage.value.code == 2 and "--neck-point" in capsys.readouterr().err
    a = generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=4.0, sphere_radius_mm=3.0, edge_length_mm=0.4)
    surface = write_surface(tmp_path / "lumen.vtp", a.points + np.array([10.0, -3.0, 2.0]), a.triangles)
    out = tmp_path / "run"
    code = demo.main(["--surface", str(surface), "--neck-point", "10", "-3", "6", "--neck-normal", "0", "0", "1",
                      "--edge-length", "0.5", "--stop-after", "crimp", "--wires-per-layer", "4",
                      "--set", "crimp_settle_time_s=0.0005", "--out", str(out)])
    assert code == 0
    m, params, summary = _check_outputs(out, ["crimp"])
    g = summary["anatomy"]
    assert m["stopped_after"] == "crimp" and "relative_error_vs_exact" not in g
    assert g["neck_center"] == pytest.approx([10.0, -3.0, 6.0], abs=1e-2)  # (the centroid of the remeshed rim)
    assert g["neck_normal"] == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)
    assert g["rim_length_mm"] == pytest.approx(2 * np.pi * 1.5, rel=0.02)
    saved = json.loads((out / "anatomy" / "anatomy.json").read_text())
    assert saved["source"]["scale"] == 1.0 and saved["summary"]["min_triangle_quality"] > 0.3
    assert g["axis_exit_behind_mm"] is None  # a terminal geometry: up the tube
    # after the crimp the device is placed with the tip 1 mm short of the release height
    assert m["device_extent"]["max_height_above_neck_mm"] < params["release_height_mm"] - 1.0
    assert "looks like metres" not in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_demo_case_I_deploys_the_reduced_braid_to_rest(tmp_path):
    """The whole deployment of Case I with 2 x 4 wires, through the demo (serial)."""
    out = tmp_path / "full"
    demo = load_demo("demo_case_I")
    assert demo.main(["--wires-per-layer", "4", "--set", "crimp_settle_time_s=0.0005", "--out", str(out)]) == 0
    m, params, summary = _check_outputs(out, ["crimp", "settle", "approach", "blooming", "release"])
    g = summary["anatomy"]
    assert m["stopped_after"] == "release"
    assert m["in_equilibrium"], m["equilibrium"]
    assert m["max_penetration_history_mm"] < 0.5 * R_WIRE
    x = m["device_extent"]
    assert x["points_outside_lumen"] == 0  # out of the catheter, every wire is in the lumen
    assert x["fraction_above_neck"] > 0.5 and x["max_height_above_neck_mm"] < g["dome_height_mm"]
    assert m["A_contact_final_mm2"] > 1.0  # seated against the sac wall
    rim = math.sqrt(4 * math.pi * m["A_neck_eq_mm2"])  # the deformed rim's length (A_neck_eq = L^2 / (4 pi))
    assert rim == pytest.approx(g["rim_length_mm"], rel=1e-2)
    assert 0.0 <= m["eta_cov"] <= 1.0 and 0.0 <= m["g_max_mm"] <= rim + 1e-9
    assert abs(m["hub_height_above_neck_mm"] - params["hub_final_offset_mm"]) < 0.5
    assert any("equilibrium" in s for s in summary["interpretation"])
