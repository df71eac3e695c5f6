"""The crimp cache: one crimp per braid, catheter, crimp parameters and code, reused by later runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mpi4py import MPI

from contour_fenicsx.anatomy import save_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.deploy.crimp_cache import AFTER_CRIMP, CACHE_ENV, CrimpCache, default_cache_folder
from contour_fenicsx.deploy.protocol import DeploymentParameters, preset
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.meshes.braid import BraidParameters

ARGS = ["--preset", "quick", "--wires-per-layer", "4", "--release-height", "1.0", "--set",
        "crimp_settle_time_s=0.0005"]


def _braid(p: DeploymentParameters) -> BraidParameters:
    return BraidParameters(wires_per_layer=p.wires_per_layer, max_element_length_mm=p.max_element_length_mm,
                           proximal_zone_half_angle_deg=p.proximal_zone_half_angle_deg)


def test_the_key_ignores_what_comes_after_the_crimp_only():
    p = preset("quick")
    k = CrimpCache.key(p, _braid(p))
    after = preset("quick", friction="r", release_height_mm=2.0, blooming_time_s=0.5, translation_cap="pairs")
    assert CrimpCache.key(after, _braid(after)) == k
    for change in ({"early_mu": 0.1}, {"catheter_radius_mm": 0.3}, {"crimp_time_s": 0.5},
                   {"wire_wire_penalty_scale": 0.2}, {"wires_per_layer": 12}):
        q = preset("quick", **change)
        assert CrimpCache.key(q, _braid(q)) != k, change
    assert AFTER_CRIMP <= set(DeploymentParameters.__dataclass_fields__)  # (no stale names)


def test_entries_are_stored_once_and_found(tmp_path):
    cache = CrimpCache(tmp_path / "c")
    assert cache.lookup("k") is None
    src = tmp_path / "a.npz"
    src.write_bytes(b"first")
    assert cache.store("k", src).read_bytes() == b"first"
    src.write_bytes(b"second")
    cache.store("k", src)
    assert cache.lookup("k") is not None and cache.lookup("k").read_bytes() == b"first"


def test_the_cache_folder_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(CACHE_ENV, "off")
    assert default_cache_folder() is None
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    assert default_cache_folder() == tmp_path
    monkeypatch.delenv(CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_folder() == tmp_path / "xdg" / "contour-fenicsx" / "crimped"


@pytest.mark.mpi
def test_a_second_run_takes_the_crimp_from_the_cache(tmp_path_factory, monkeypatch):
    """The second run of the same device does not crimp; its settling is the first run's; another friction
    case shares the entry, another crimp parameter does not, and --no-crimp-cache crimps again."""
    comm = MPI.COMM_WORLD
    root = Path(comm.bcast(str(tmp_path_factory.mktemp("cache")) if comm.rank == 0 else None, root=0))
    monkeypatch.setenv(CACHE_ENV, str(root / "cache"))
    if comm.rank == 0:
        save_anatomy(generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0,
                                             edge_length_mm=0.6), root / "anatomy")
    comm.barrier()

    def deploy(name: str, *extra: str) -> tuple[dict, str]:
        out = root / name
        assert main(["deploy", "--anatomy", str(root / "anatomy"), *ARGS, "--out", str(out), "--stop-after",
                     "settle", *extra]) == 0
        return json.loads((out / "metrics.json").read_text()), (out / "deploy.log").read_text()

    m1, log1 = deploy("first")
    assert not m1["crimped_state_from_cache"] and m1["crimped_state_imported"] is None
    assert "deploy crimp done" in log1
    assert len(list((root / "cache").glob("*.npz"))) == 1
    m2, log2 = deploy("second", "--friction", "r")
    assert m2["crimped_state_from_cache"] and "deploy crimp done" not in log2
    assert m2["crimped_state_imported"] == str(next((root / "cache").glob("*.npz")).resolve())
    assert m2["stages"]["crimp"] == m1["stages"]["crimp"]  # the record of the run that crimped
    assert m2["stages"]["settle"]["steps"] == m1["stages"]["settle"]["steps"]
    assert m2["u_tip_final_mm"] == pytest.approx(m1["u_tip_final_mm"], rel=1e-9)
    m3, log3 = deploy("third", "--no-crimp-cache")
    assert not m3["crimped_state_from_cache"] and "deploy crimp done" in log3
