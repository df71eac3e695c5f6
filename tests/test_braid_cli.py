"""``contour-fenicsx braid`` and the interim ``deploy``: JSON, files, bad input, MPI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import braid_geometry

EXE = Path(sys.executable).with_name("contour-fenicsx")
KEYS = ("n_wires", "n_cells", "n_vertices", "total_wire_length_mm", "wire_length_mm", "min_clearance_mm",
        "n_interpenetrating_crossings", "element_length_mm", "crossings_per_layer", "crossings_theory_per_layer",
        "parameters")
FILES = ("braid.json", "braid.xdmf", "braid.h5", "braid_fields.bp", "braid_tubes.vtp", "braid.png", "manifest.json")


def _run(*args):
    return subprocess.run([str(EXE), *args], capture_output=True, text=True, timeout=300)


def test_braid_command_prints_the_summary_and_writes_the_files(tmp_path):
    out = tmp_path / "braid"
    r = _run("braid", "--wires-per-layer", "8", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    for key in KEYS:
        assert key in summary
    assert set(summary["element_length_mm"]) == {"min", "mean", "max"}
    assert summary["n_wires"] == 16 and summary["n_interpenetrating_crossings"] == 0
    assert summary["min_clearance_mm"] >= 0.0
    assert summary["parameters"]["wires_per_layer"] == 8
    for name in FILES:
        assert (out / name).exists(), name
    assert json.loads((out / "braid.json").read_text())["n_cells"] == summary["n_cells"]
    assert (out / "braid.png").stat().st_size > 10000


@pytest.mark.parametrize(
    "args, word",
    [(["--wires-per-layer", "0"], "wires_per_layer"),
     (["--wires-per-layer", "8", "--elements-per-wire", "10"], "elements_per_wire"),
     (["--wire-diameter", "-0.03"], "wire_diameter_mm")],
)
def test_bad_input_fails_with_one_line_and_writes_nothing(tmp_path, args, word):
    out = tmp_path / "bad"
    r = _run("braid", *args, "--out", str(out), "--json")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in r.stderr
    assert r.stdout == ""
    assert not out.exists() or list(out.iterdir()) == []


def test_without_over_under_the_json_reports_interpenetration(tmp_path, capfd):
    from contour_fenicsx.cli import main

    assert main(["braid", "--wires-per-layer", "8", "--no-over-under", "--no-png", "--out", str(tmp_path),
                 "--json"]) == 0
    s = json.loads(capfd.readouterr().out)
    assert s["min_clearance_mm"] < 0 and s["n_interpenetrating_crossings"] > 0
    assert s["parameters"]["over_under"] is False


@pytest.mark.mpi
def test_braid_command_in_process_on_comm_world(comm, shared_tmp, capfd):
    """The same command on every rank of COMM_WORLD (run under mpiexec -n 2 by tools/test)."""
    from contour_fenicsx.cli import main

    out = shared_tmp / "braid"
    code = main(["braid", "--wires-per-layer", "6", "--no-png", "--out", str(out), "--json"])
    assert code == 0
    captured = capfd.readouterr()
    comm.barrier()
    s = json.loads((out / "braid.json").read_text())
    if comm.rank == 0:
        assert json.loads(captured.out) == s
    ref = braid_geometry(BraidParameters(wires_per_layer=6))
    chords = ((ref.x[ref.cells[:, 1]] - ref.x[ref.cells[:, 0]]) ** 2).sum(axis=1) ** 0.5
    assert s["n_processes"] == comm.size
    assert s["n_cells"] == ref.n_cells and s["n_vertices"] == ref.n_vertices
    assert s["total_wire_length_mm"] == pytest.approx(float(chords.sum()), rel=1e-12)
