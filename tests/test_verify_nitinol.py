"""``contour-fenicsx verify nitinol-tension`` and ``nitinol-bending`` through the command line.

Each case passes with its own tolerance and reports the keys documented in
docs/nitinol.md; a reference that is off (a transformation stress 1 MPa off,
a curvature 1e-5 off), a tolerance tighter than the case's accuracy and bad
options must make it fail.
"""

from __future__ import annotations

import json

import pytest

from contour_fenicsx import nitinol_verification as NV
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.verify import load_cases

P = NitinolParameters()
TENSION_KEYS = ("upper_plateau_start_MPa", "upper_plateau_end_MPa", "lower_plateau_start_MPa",
                "lower_plateau_end_MPa", "residual_strain", "dissipated_energy_MJ_m3")
BENDING_KEYS = ("tip_rotation_peak", "tip_rotation_unload", "tip_rotation_final", "martensite_fraction_final")


def _json(out: str) -> dict:
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    return json.loads(lines[0])


def test_cases_are_registered():
    cases = load_cases()
    assert {"nitinol-tension", "nitinol-bending"} <= set(cases)
    assert [o.name for o in cases["nitinol-tension"].options] == ["strain_max", "steps"]


def test_tension_passes_against_the_material_table(run_cli):
    code, out, err = run_cli("verify", "nitinol-tension", "--json")
    assert code == 0, err
    r = _json(out)
    assert r["case"] == "nitinol-tension" and r["passed"] and r["tolerance"] == NV.TENSION_TOLERANCE
    assert set(r) >= {"case", "parameters", "computed", "reference", "rel_error", "passed"}
    for k in TENSION_KEYS:
        assert k in r["computed"] and k in r["reference"] and k in r["rel_error"]
    ref = r["reference"]
    assert (ref["upper_plateau_start_MPa"], ref["upper_plateau_end_MPa"]) == (P.sigma_s_L_MPa, P.sigma_f_L_MPa)
    assert (ref["lower_plateau_start_MPa"], ref["lower_plateau_end_MPa"]) == (P.sigma_s_U_MPa, P.sigma_f_U_MPa)
    assert ref["residual_strain"] == 0.0
    # the closed-form loop area: eps_tr times the gap of the mean plateaus, plus the elastic corrections
    assert ref["dissipated_energy_MJ_m3"] == pytest.approx(P.eps_tr * (425.0 - 225.0), rel=0.15)
    assert r["computed"]["peak_martensite_fraction"] == 1.0 and r["computed"]["final_martensite_fraction"] == 0.0


def test_tension_coarsest_steps_and_largest_strain_pass(run_cli):
    code, out, err = run_cli("verify", "nitinol-tension", "--strain-max", "0.1", "--steps", "200", "--json")
    assert code == 0, err
    r = _json(out)
    assert r["passed"] and r["parameters"]["strain_increment"] == pytest.approx(5e-4)


def test_tension_fails_on_a_wrong_reference(run_cli, monkeypatch):
    """A reverse-start stress 1 MPa off the table (0.4 %) must not pass."""
    true_reference = NV.tension_reference

    def off(params, *, strain_max):
        ref = true_reference(params, strain_max=strain_max)
        ref["lower_plateau_start_MPa"] += 1.0
        return ref

    monkeypatch.setattr(NV, "tension_reference", off)
    code, out, err = run_cli("verify", "nitinol-tension", "--json")
    r = _json(out)
    assert code == 1 and not r["passed"]
    assert r["rel_error"]["lower_plateau_start_MPa"] == pytest.approx(1.0 / 251.0, rel=1e-3)
    assert "did not pass" in err


def test_tension_fails_with_a_tolerance_tighter_than_its_accuracy(run_cli, monkeypatch):
    monkeypatch.setattr(NV, "TENSION_TOLERANCE", 1e-13)
    code, out, _ = run_cli("verify", "nitinol-tension", "--json")
    assert code == 1 and not _json(out)["passed"]


def test_tension_fails_when_a_plateau_end_is_not_found(run_cli, monkeypatch):
    """A drop fraction above E_M / E_A never sees the martensite line: the end is unread (null) and fails."""
    monkeypatch.setattr(NV, "TANGENT_DROP", 0.6)
    code, out, _ = run_cli("verify", "nitinol-tension", "--json")
    r = _json(out)
    assert code == 1 and not r["passed"]
    assert r["computed"]["upper_plateau_end_MPa"] is None and r["rel_error"]["upper_plateau_end_MPa"] is None


@pytest.mark.parametrize("argv,message", [
    (("--strain-max", "-0.01"), "must be a positive strain"),
    (("--strain-max", "0.2"), "give at most 0.1"),
    (("--strain-max", "0.05"), "does not complete the transformation"),
    (("--steps", "100"), "--steps must be an integer >= 160"),
])
def test_tension_bad_options_give_one_line(run_cli, argv, message):
    code, out, err = run_cli("verify", "nitinol-tension", *argv, "--json")
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message in lines[0], err


@pytest.mark.mpi
def test_bending_passes_against_the_section_law(run_cli, comm):
    code, out, err = run_cli("verify", "nitinol-bending", "--json")
    assert code == 0, err
    if comm.rank != 0:  # --json prints on rank 0
        return
    r = _json(out)
    assert r["case"] == "nitinol-bending" and r["passed"] and r["tolerance"] == NV.BENDING_TOLERANCE
    c = r["computed"]
    for k in BENDING_KEYS:
        assert k in c and k in r["reference"] and k in r["rel_error"]
    # through the plateau (softer than elastic, martensite at the peak), hysteresis, full recovery
    assert c["elastic_ratio_peak"] > 1.4 and c["elastic_ratio_unload"] > 1.2
    assert c["martensite_fraction_peak"] > 0.02 and c["martensite_fraction_final"] == 0.0


def test_bending_fails_on_a_wrong_reference(run_cli, monkeypatch):
    """A reference curvature 1e-5 off (ten times the tolerance) must not pass."""
    true_curvature = NV.curvature_for_moment
    monkeypatch.setattr(NV, "curvature_for_moment", lambda *a, **k: true_curvature(*a, **k) * (1 + 1e-5))
    code, out, err = run_cli("verify", "nitinol-bending", "--elements", "4", "--json")
    r = _json(out)
    assert code == 1 and not r["passed"]
    assert r["rel_error"]["tip_rotation_peak"] == pytest.approx(1e-5, rel=1e-2)


@pytest.mark.parametrize("argv,message", [
    (("--moment-max", "1.0"), "give at most 0.002568 N mm"),
    (("--moment-unload", "2e-3"), "need 0 < --moment-unload < --moment-max"),
    (("--elements", "0"), "--elements must be an integer >= 1"),
])
def test_bending_bad_options_give_one_line(run_cli, argv, message):
    code, out, err = run_cli("verify", "nitinol-bending", *argv, "--json")
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and message in lines[0], err
