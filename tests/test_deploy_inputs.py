"""Bad deployment inputs are refused before any solve, each with one line that says what to change (issue 29).

Through the command line in-process (``contour_fenicsx.cli.main``): every ``--set`` value outside its
field's range (with the unit), of the wrong type or of an unknown name; the explicit options; and the
combinations that need the anatomy or the braid: a release height above the dome or against the sac wall on
the catheter's axis, a catheter wider than the parent vessel, a preset overridden into a mesh too coarse for
the crossing resolution. A refused run leaves nothing in ``--out``: no log, no checkpoint, and an earlier
run's checkpoints untouched. The presets pass all of it on Cases I, II and III. No solve runs here.
"""

from __future__ import annotations

import dataclasses
import math
import re

import pytest
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import (
    COARSEST_ELEMENT_CROSSING_INTERVALS,
    FIELD_RANGES,
    PRESETS,
    DeploymentParameters,
    coarsest_element_mm,
    longest_element_mm,
    parent_vessel_diameter_mm,
    preset,
)
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.meshes.braid import BraidParameters
from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics
from contour_fenicsx.meshes.braid_wires import braid_geometry, crossing_intervals

PREFIX = "contour-fenicsx: error: "


@pytest.fixture(autouse=True)
def no_solve(monkeypatch):
    """A deployment that gets as far as its stages fails the test (an internal error, exit status 4)."""

    def started(self, **kw):
        raise RuntimeError("a deployment started its stages: the input was not refused")

    monkeypatch.setattr(Deployment, "run", started)


def _refused(capsys, tmp_path, *argv: str) -> str:
    """Run ``deploy`` (Case I unless ``argv`` names the anatomy); return its one error line, checked."""
    out = tmp_path / "out"
    where = [] if "--anatomy" in argv or "--case" in argv else ["--case", "I"]
    assert main(["deploy", *where, *argv, "--out", str(out)]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith(PREFIX)]
    assert len(lines) == 1, lines
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*")) if out.exists() else []
    assert left == [], left  # refused before the log, the checkpoints or any result
    return lines[0][len(PREFIX):]


# ---------------------------------------------------------------------------- single values
BAD_VALUES = [
    ("axial_step_mm=-1", "--set axial_step_mm=-1: -1 mm is not positive, expected a length > 0 mm"),
    ("axial_step_mm=0", "--set axial_step_mm=0: 0 mm is not positive, expected a length > 0 mm"),
    ("catheter_wall_mm=inf", "--set catheter_wall_mm=inf: inf is not finite, expected a length > 0 mm"),
    ("hold_time_s=-0.1", "--set hold_time_s=-0.1: -0.1 s is negative, expected a time >= 0 s"),
    ("blooming_time_s=0", "--set blooming_time_s=0: 0 s is not positive, expected a time > 0 s"),
    ("hold_time_s=nan", "--set hold_time_s=nan: nan is not finite, expected a time >= 0 s"),
    ("early_mu=-0.1", "--set early_mu=-0.1: -0.1 is negative, expected a friction coefficient >= 0"),
    ("release_max_step_fraction=1.5",
     "--set release_max_step_fraction=1.5: 1.5 is too large, expected a fraction in (0, 1]"),
    ("release_max_step_fraction=0",
     "--set release_max_step_fraction=0: 0 is not positive, expected a fraction in (0, 1]"),
    ("newton_rtol=1", "--set newton_rtol=1: 1 is too large, expected a relative tolerance in (0, 1)"),
    ("proximal_zone_half_angle_deg=75",
     "--set proximal_zone_half_angle_deg=75: 75 deg is too large, expected an angle in (0, 60] deg"),
    ("max_penetration_wire_radii=3",
     "--set max_penetration_wire_radii=3: 3 wire radii is too large, expected a depth in (0, 2] wire radii"),
    ("rayleigh_alpha_per_s=-5", "--set rayleigh_alpha_per_s=-5: -5 1/s is not positive, expected a damping rate "
                                "> 0 1/s"),
    ("grip_stiffness_N_per_mm=0", "--set grip_stiffness_N_per_mm=0: 0 N/mm is not positive, expected a stiffness "
                                  "> 0 N/mm"),
    ("wall_edge_length_mm=5", "--set wall_edge_length_mm=5: 5 mm is too large, expected none or a length in "
                              "[0.05, 2] mm"),
    ("wall_edge_length_mm=0.01", "--set wall_edge_length_mm=0.01: 0.01 mm is too small, expected none or a length "
                                 "in [0.05, 2] mm"),
    ("wires_per_layer=3", "--set wires_per_layer=3: 3 is too small, expected an integer in [4, 200]"),
    ("wires_per_layer=500", "--set wires_per_layer=500: 500 is too large, expected an integer in [4, 200]"),
    ("output_every=0", "--set output_every=0: 0 is too small, expected an integer >= 1"),
    ("newton_extra_iterations=-1", "--set newton_extra_iterations=-1: -1 is negative, expected an integer >= 0"),
    ("friction=p2", "--set friction=p2: 'p2' is not a friction case, expected one of p0, p1, p1d1, p3d1, p5d1, r"),
    ("mumps_ordering=nested", "--set mumps_ordering=nested: 'nested' is not a MUMPS ordering, expected one of amd, "
                              "amf, scotch, pord, metis, qamd, auto"),
    ("newton_line_search=cubic", "--set newton_line_search=cubic: 'cubic' is not a line search, expected one of "
                                 "basic, bt, l2, cp"),
    ("crimp_line_search=cubic", "--set crimp_line_search=cubic: 'cubic' is not a line search, expected one of "
                                "basic, bt, l2, cp"),
    # wrong types
    ("axial_step_mm=fast", "--set axial_step_mm=fast: 'fast' is not a valid number, expected a length > 0 mm"),
    ("axial_step_mm=none", "--set axial_step_mm=none: 'none' is not a valid number, expected a length > 0 mm"),
    ("wires_per_layer=2.5", "--set wires_per_layer=2.5: '2.5' is not a valid integer, expected an integer in "
                            "[4, 200]"),
    ("crimp_predictor=maybe", "--set crimp_predictor=maybe: 'maybe' is not a valid switch, expected true or false"),
    # names
    ("preset=full", "--set preset=full: the preset is chosen with --preset (quick, standard, full)"),
]


@pytest.mark.parametrize("item, message", BAD_VALUES, ids=[b[0] for b in BAD_VALUES])
def test_a_bad_set_value_is_refused_with_its_range_and_unit(tmp_path, capsys, item, message):
    assert _refused(capsys, tmp_path, "--set", item) == message


def test_unknown_names_and_the_explicit_options_are_refused_in_one_line(tmp_path, capsys):
    assert _refused(capsys, tmp_path, "--set", "warp_factor=3").startswith(
        "--set 'warp_factor=3': expected NAME=VALUE with NAME one of the deployment parameters (")
    assert _refused(capsys, tmp_path, "--set", "axial_step_mm").startswith("--set 'axial_step_mm': expected NAME=VALUE")
    assert _refused(capsys, tmp_path, "--wires-per-layer", "2") == \
        "--wires-per-layer 2: 2 is too small, expected an integer in [4, 200]"
    assert _refused(capsys, tmp_path, "--release-height", "nan") == \
        "--release-height nan: nan is not finite, expected a height in mm"


def test_every_field_has_a_range_with_its_unit_and_the_defaults_lie_in_it():
    names = [f.name for f in dataclasses.fields(DeploymentParameters)]
    assert sorted(FIELD_RANGES) == sorted(names)
    for name in names:
        r = FIELD_RANGES[name]
        if name.endswith("_N_per_mm"):
            assert r.unit == "N/mm", name
        elif name.endswith("_per_s"):
            assert r.unit == "1/s", name
        elif name.endswith("_mm"):
            assert r.unit == "mm", name
        elif name.endswith("_s"):
            assert r.unit == "s", name
        elif name.endswith("_N"):
            assert r.unit == "N", name
        if r.kind in ("number", "integer"):  # its one-line doc states the range with the unit
            assert _compact(r) in _field_doc(name), (name, _compact(r), _field_doc(name))
    for p in PRESETS.values():
        for name in names:
            assert FIELD_RANGES[name].problem(getattr(p, name)) is None, name
    # the same ranges hold for parameters made in Python
    with pytest.raises(InputError, match=r"^axial_step_mm must be a length > 0 mm, got -1\.0 "):
        preset("quick", axial_step_mm=-1.0)
    with pytest.raises(InputError, match="early_mu must be a friction coefficient >= 0"):
        DeploymentParameters(early_mu=-0.5)
    with pytest.raises(InputError, match="output_every must be an integer >= 1, got 2.0"):
        DeploymentParameters(output_every=2.0)
    with pytest.raises(InputError, match="catheter_radius_mm must be a length > 0 mm, got True"):
        DeploymentParameters(catheter_radius_mm=True)


def _compact(r) -> str:
    """The range as the class docstring writes it (``> 0 mm``, ``integer in [4, 200]``, ``(0, 1]``)."""
    u = f" {r.unit}" if r.unit else ""
    if math.isfinite(r.lo) and math.isfinite(r.hi):
        text = f"{'(' if r.lo_open else '['}{r.lo:g}, {r.hi:g}{')' if r.hi_open else ']'}{u}"
    elif math.isfinite(r.lo):
        text = f"{'>' if r.lo_open else '>='} {r.lo:g}{u}"
    else:
        text = r.unit
    return f"integer in {text}" if r.kind == "integer" and "[" in text else \
        f"integer {text}" if r.kind == "integer" else text


def _field_doc(name: str) -> str:
    """The one-line doc of field ``name`` in the class docstring (with its continuation lines)."""
    doc = DeploymentParameters.__doc__ or ""
    text = doc.split(f"\n        {name}: ", 1)[1]
    return " ".join(re.split(r"\n        \w+: ", text, maxsplit=1)[0].split())


def test_contradictory_time_pairs_are_refused_with_what_to_change(tmp_path, capsys):
    assert _refused(capsys, tmp_path, "--set", "hub_release_time_s=0.5") == (
        "hub_release_time_s must lie in [0, release_time_s] = [0, 0.2] s (0: release the hub at once), got 0.5; "
        "lower it or raise release_time_s")
    assert _refused(capsys, tmp_path, "--set", "release_time_s=30") == (
        "max_release_time_s (15 s) must be at least release_time_s (30 s); raise max_release_time_s or lower "
        "release_time_s")


# ---------------------------------------------------------------------------- combinations
def test_a_release_height_above_the_dome_is_refused_before_any_file_is_written(tmp_path, capsys):
    """Case I: the dome is 6.37 mm above the neck plane, the wall on the axis 6.35 mm ahead."""
    msg = _refused(capsys, tmp_path, "--release-height", "6.0")
    assert msg.startswith("release height 6 mm is outside the sac: it must lie between the neck plane (0) and 0.5 mm "
                          "short of the sac wall ahead of the catheter (5.8") and msg.endswith("change --release-height")
    assert "the dome 6.3" in msg
    assert _refused(capsys, tmp_path, "--release-height", "-0.2").startswith("release height -0.2 mm is outside")


def test_an_earlier_run_s_checkpoints_survive_a_refused_run(tmp_path, capsys):
    """Before the checks came first, the checkpoint folder of a run without ``--resume`` was emptied and a new
    ``deploy.log`` begun before the anatomy refused the release height."""
    out = tmp_path / "out"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "crimp.json").write_text("{}")
    (out / "deploy.log").write_text("the earlier run\n")
    assert main(["deploy", "--case", "I", "--release-height", "7", "--out", str(out)]) == 2
    assert "release height 7 mm is outside the sac" in capsys.readouterr().err
    assert (out / "checkpoints" / "crimp.json").read_text() == "{}"
    assert (out / "deploy.log").read_text() == "the earlier run\n"
    assert sorted(p.name for p in out.iterdir()) == ["checkpoints", "deploy.log"]


def test_a_catheter_wider_than_the_parent_vessel_is_refused(tmp_path, capsys):
    msg = _refused(capsys, tmp_path, "--set", "catheter_radius_mm=1.8")
    assert re.fullmatch(r"the catheter is wider than the parent vessel: outer diameter 2 x \(1.8 \+ 0.1\) = 3.80 mm, "
                        r"the vessel 3.[56][0-9] mm across near the neck; use a narrower catheter: lower "
                        r"catheter_radius_mm or catheter_wall_mm", msg), msg
    # the estimate is the vessel's diameter: Case I's vessel is 3.6 mm wide, a straight tube its own
    assert parent_vessel_diameter_mm(get_anatomy("I")) == pytest.approx(3.6, rel=0.01)
    thin = generate_sphere_on_tube(tube_radius_mm=0.35, tube_length_mm=3.0, sphere_radius_mm=2.0, edge_length_mm=0.2)
    assert parent_vessel_diameter_mm(thin) == pytest.approx(0.70, rel=0.03)
    quick = preset("quick", wires_per_layer=4)  # 0.021" catheter with a 0.1 mm wall: 0.73 mm across
    with pytest.raises(InputError, match=r"outer diameter 2 x \(0.2667 \+ 0.1\) = 0.73 mm, the vessel 0.[67][0-9] mm"):
        quick.check_against(thin)
    quick.check_against(generate_sphere_on_tube(tube_radius_mm=0.45, tube_length_mm=3.0, sphere_radius_mm=2.0,
                                                edge_length_mm=0.2))


def test_a_preset_overridden_into_a_mesh_too_coarse_for_the_crossings_is_refused(tmp_path, capsys):
    """The bound: twice the longest crossing interval along a wire of the paper's 2 x 72 braid.

    The braid puts a node on every crossing and splits longer intervals by ``max_element_length_mm``: the full
    device's crossings alone give elements of at most 0.256 mm whatever the setting, a reduced braid's (2.3 mm
    apart with 8 wires per layer) need the setting.
    """
    ref = BraidParameters(wires_per_layer=72, proximal_zone_half_angle_deg=25.0)
    ds72 = max(float(crossing_intervals(ref, layer)["ds"].max()) for layer in range(2))
    bound = coarsest_element_mm(25.0)
    assert bound == COARSEST_ELEMENT_CROSSING_INTERVALS * ds72 and 0.25 < ds72 < 0.26
    assert _refused(capsys, tmp_path, "--set", "max_element_length_mm=2") == (
        "max_element_length_mm=2 is too coarse for 2 x 8 wires: elements up to 1.95 mm between crossings, more than "
        "2 x the longest crossing interval of the paper's 2 x 72 braid (0.256 mm); lower max_element_length_mm to at "
        "most 0.51 mm")
    assert "too coarse for 2 x 12 wires: elements up to 0.7" in _refused(
        capsys, tmp_path, "--preset", "standard", "--wires-per-layer", "12", "--set", "max_element_length_mm=0.8")
    quick = PRESETS["quick"]
    for h in (0.5, 0.51):  # at the bound
        dataclasses.replace(quick, max_element_length_mm=h).check_mesh()
    with pytest.raises(InputError, match="too coarse for 2 x 8 wires: elements up to 0.5[2-9] mm"):
        dataclasses.replace(quick, max_element_length_mm=0.6).check_mesh()
    # the crossings cap the elements of the full device: any setting resolves it as its crossings do
    full = dataclasses.replace(PRESETS["full"], max_element_length_mm=5.0)
    assert longest_element_mm(full.braid_parameters()) == pytest.approx(ds72, rel=1e-9)
    full.check_mesh()


def test_odd_and_small_wire_counts(tmp_path, capsys):
    """The braid's over/under weave is consistent for any wire count (every crossing alternates along each wire:
    no interpenetrating crossing, a positive clearance), so odd counts are accepted; fewer than 4 per layer are
    refused (the smallest the deployment is tested with)."""
    p = preset("quick", wires_per_layer=5)
    p.check_mesh()
    d = braid_diagnostics(braid_geometry(p.braid_parameters()))
    assert d.n_interpenetrating_crossings == 0 and d.min_clearance_mm > 0
    assert _refused(capsys, tmp_path, "--wires-per-layer", "3") == \
        "--wires-per-layer 3: 3 is too small, expected an integer in [4, 200]"


@pytest.fixture(scope="module")
def cases():
    return {c: get_anatomy(c) for c in ("I", "II", "III")}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_the_presets_pass_every_check_on_the_bundled_cases(cases, name):
    p = PRESETS[name]
    assert DeploymentParameters(**p.as_dict()) == p
    for anatomy in cases.values():
        p.check_against(anatomy)


def test_the_python_api_refuses_the_same_combinations_when_the_deployment_is_made():
    """``Deployment(params, anatomy)`` runs the same checks (the demos and the benchmarks make it directly)."""
    tube = generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0, edge_length_mm=0.8)
    Deployment(preset("quick", wires_per_layer=4), tube, comm=MPI.COMM_SELF)
    for change, message in ((dict(catheter_radius_mm=1.5), "wider than the parent vessel"),
                            (dict(max_element_length_mm=1.5), "too coarse for 2 x 4 wires"),
                            (dict(release_height_mm=5.5), "outside the sac")):
        with pytest.raises(InputError, match=message):
            Deployment(preset("quick", wires_per_layer=4, **change), tube, comm=MPI.COMM_SELF)
