"""Fast (geometric) placement comparator on a sphere-on-tube with known geometry."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from contour_fenicsx.cli import build_parser
from contour_fenicsx.cli.place import run as run_place
from contour_fenicsx.errors import InputError
from contour_fenicsx.io import ResultDir
from contour_fenicsx.meshes import anatomy as gen
from contour_fenicsx.meshes.braid import BraidParameters, braid_geometry
from contour_fenicsx.placement import FastPlacementParameters, fast_placement, placement_report, wire_lengths

A, L, R = 1.5, 3.0, 3.2


@pytest.fixture(scope="module")
def sphere():
    return gen.generate_sphere_on_tube(tube_radius_mm=A, tube_length_mm=L, sphere_radius_mm=R, edge_length_mm=0.4)


@pytest.fixture(scope="module")
def braid():
    return braid_geometry(BraidParameters(wires_per_layer=8))


def test_outer_layer_lands_on_the_sphere_minus_the_clearance(sphere, braid):
    pl = fast_placement(braid, sphere)
    c = np.array([0.0, 0.0, L + np.sqrt(R * R - A * A)])
    m = pl.centre
    geo = pl.geometry
    outer = geo.vertex_layer == 0
    z = geo.x[:, 2]
    far = outer & (z > L + 1.5)  # away from the neck, where the neck plane caps the rays
    rel = geo.x[far] - m
    dist = np.linalg.norm(rel, axis=1)
    u = rel / dist[:, None]
    # exact distance from the morph centre to the sphere along each point's ray
    oc = m - c
    b = u @ oc
    rho = -b + np.sqrt(b * b - (oc @ oc - R * R))
    target = rho - pl.info["clearance_mm"]
    # the outermost points (over/under offset +a) reach the target, the others keep their offset below
    # it (peak to peak 2a); tolerance 0.02 mm: faceted sphere (0.4 mm edges: sagitta h^2/(8R) = 0.006 mm),
    # the direction table and the binned device profile
    a = braid.params.over_under_amplitude_mm or 0.75 * braid.params.wire_diameter_mm
    tol = 0.02
    assert np.all(dist <= target + tol)
    # the device profile is the outermost radius per polar-angle bin: where the braid surface is
    # not round about the morph centre (the distal recess) points sit deeper; most follow the wall
    assert np.mean(dist >= target - 2 * a - tol) > 0.9
    assert np.max(dist - target) > -tol
    # nothing lies below the neck plane (within the profile tolerance); the hub ends sit on it,
    # at the neck centre
    assert np.all(z >= L - tol)
    hub_outer = (geo.vertex_tag == 1) & outer
    assert np.allclose(geo.x[hub_outer], [0.0, 0.0, L], atol=1e-6)
    assert pl.info["clearance_mm"] == pytest.approx(0.015 + 0.25)


def test_report_measures_what_geometry_cannot_guarantee(sphere, braid):
    pl = fast_placement(braid, sphere)
    rep = placement_report(pl, braid, sphere)
    for k in ("eta_cov", "g_max_mm", "A_neck_eq_mm2", "A_contact_eq_mm2", "wire_stretch", "wall_gap_mm",
              "fraction_vertices_penetrating_wall", "min_wire_clearance_mm", "n_interpenetrating_crossings"):
        assert k in rep
    assert rep["A_neck_eq_mm2"] == pytest.approx((2 * np.pi * A) ** 2 / (4 * np.pi), rel=0.01)
    # the morph is not length preserving: wires change length although Nitinol wires do not
    L0, L1 = wire_lengths(braid), wire_lengths(pl.geometry)
    assert rep["wire_stretch"]["max"] == pytest.approx(float(np.max(L1 / L0 - 1)))
    assert abs(rep["wire_stretch"]["mean"]) > 1e-3
    # a smaller fill leaves the wall: no penetration, lower coverage
    loose = placement_report(fast_placement(braid, sphere, params=FastPlacementParameters(fill=0.8)), braid, sphere)
    assert loose["wall_gap_mm"]["min"] > 0.0 and loose["fraction_vertices_penetrating_wall"] == 0.0
    assert loose["eta_cov"] <= rep["eta_cov"]


def test_bad_input(sphere, braid):
    with pytest.raises(InputError, match="fill"):
        FastPlacementParameters(fill=3.0)
    no_neck = replace(sphere, neck=None)
    with pytest.raises(InputError, match="neck"):
        fast_placement(braid, no_neck)


def test_place_command(tmp_path):
    exe = Path(sys.executable).with_name("contour-fenicsx")
    r = subprocess.run([str(exe), "place", "--case", "I", "--wires-per-layer", "6", "--no-png", "--out",
                        str(tmp_path / "p"), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["n_wires"] == 12 and 0.0 <= out["eta_cov"] <= 1.0
    assert json.loads((tmp_path / "p" / "placement.json").read_text())["n_wires"] == 12
    assert (tmp_path / "p" / "placed_device.vtp").exists()


@pytest.mark.mpi
def test_place_handler_on_all_ranks(comm, shared_tmp):
    # every rank must reach the result folder's collective calls (a rank-0-only file() call hung here)
    out_dir = shared_tmp / "placed"
    args = build_parser().parse_args(["place", "--case", "I", "--wires-per-layer", "6", "--no-png",
                                      "--out", str(out_dir)])
    out = ResultDir(out_dir, comm=comm)
    result = run_place(args, out=out, comm=comm)
    out.commit(summary=result)
    assert result["n_wires"] == 12 and 0.0 <= result["eta_cov"] <= 1.0
    assert 0.0 < result["neck_metal_coverage"] < 1.0
    assert json.loads((out_dir / "placement.json").read_text())["n_wires"] == 12
