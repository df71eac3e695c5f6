"""The corpus of damaged surfaces (``tests/surface_corpus.py``) through ``contour-fenicsx anatomy``.

Every case is either imported, with the repairs it needed listed in
``anatomy.json`` (``source.repairs``) and the same anatomy as the undamaged
surface, or refused with exit status 2 and one line on stderr that names the
problem and what to change: never a traceback, a hang (the time limit per
case) or result files in ``--out``.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
import surface_corpus as corpus

from contour_fenicsx.anatomy import load_anatomy
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import self_intersections
from contour_fenicsx.meshes.surface_checks import DEVICE_DIAMETER_RANGE_MM, DEVICE_TO_SAC_RATIO, check_sac_size
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, import_surface


@pytest.fixture(scope="module")
def base() -> corpus.Base:
    return corpus.base_surface()


@pytest.fixture(scope="module")
def reference(base, tmp_path_factory) -> dict:
    """Summary of the undamaged surface imported through the API."""
    w, _ = corpus.write_case("clean", base, tmp_path_factory.mktemp("reference"))
    neck = NeckPlane(tuple(base.neck_center), tuple(base.neck_normal))
    return import_surface(w.path, neck=neck, options=ImportOptions(edge_length_mm=corpus.EDGE_MM)).summary()


@pytest.mark.timeout(120, method="thread")  # a hang is a failure
@pytest.mark.parametrize("name", list(corpus.CASES))
def test_damaged_surface_gets_a_clear_answer(name, base, reference, tmp_path, run_cli):
    written, expect = corpus.write_case(name, base, tmp_path / "in")
    out = tmp_path / "out"
    argv = ["--surface", str(written.path), *written.args, "--no-png", "--quiet", "--json", "--out", str(out)]
    if "--edge-length" not in written.args:
        argv += ["--edge-length", str(corpus.EDGE_MM)]
    code, stdout, stderr = run_cli("anatomy", *argv)
    assert "Traceback" not in stderr and "internal error" not in stderr, stderr
    if expect.refused is not None:
        lines = stderr.strip().splitlines()
        assert code == 2, (code, stderr)
        assert stdout == ""
        assert len(lines) == 1, stderr
        assert lines[0].startswith("contour-fenicsx: error: "), stderr
        assert re.search(expect.refused, lines[0]), lines[0]
        assert not out.exists() or not any(out.iterdir()), sorted(p.name for p in out.iterdir())
        return
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert (out / "manifest.json").is_file()
    doc = json.loads((out / "anatomy.json").read_text())
    repairs = doc["source"]["repairs"]
    assert all(isinstance(r, str) for r in repairs)
    if expect.repairs:
        for word in expect.repairs:
            assert any(word in r for r in repairs), (word, repairs)
    else:
        assert repairs == []
    # the repaired surface is the undamaged anatomy (float32 STL against float64 files: a remesh apart)
    a = load_anatomy(out)
    assert a.source["repairs"] == repairs == summary["repairs"]
    assert summary["n_outlets"] == reference["n_outlets"]
    for key, rel in (("area_mm2", 0.01), ("neck_rim_length_mm", 0.02), ("sac_volume_mm3", 0.02)):
        assert summary[key] == pytest.approx(reference[key], rel=rel), key
    assert summary["neck_normal"] == pytest.approx(reference["neck_normal"], abs=1e-6)


def test_the_corpus_covers_the_listed_damage():
    """Every damage of issue 29, item 4, has a case."""
    wanted = {
        "hole", "flipped-triangles", "duplicate-vertices", "unreferenced-vertices", "zero-area-triangles",
        "non-manifold-edge", "non-manifold-vertex", "self-intersection", "two-pieces", "metres", "inches",
        "empty-file", "truncated-binary-stl", "ascii-stl-wrong-count", "nan-coordinates", "huge-coordinates",
        "neck-point-far", "neck-normal-into-vessel", "sac-too-small", "sac-too-large",
    }
    assert wanted <= set(corpus.CASES)


def test_main_writes_the_corpus(tmp_path, capsys):
    assert corpus.main([str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert text.count("contour-fenicsx anatomy --surface") == len(corpus.CASES)
    assert len([p for p in tmp_path.iterdir() if p.is_file()]) == len(corpus.CASES)


def test_self_intersections_finds_crossings_not_touching():
    flat = [[0, 0, 0], [2, 0, 0], [0, 2, 0]]
    through = [[0.5, 0.5, -1], [0.5, 0.5, 1], [3, 3, 0.2]]  # pierces the first one's inside
    above = [[0.5, 0.5, 0.1], [0.5, 0.5, 1], [3, 3, 0.2]]  # the same, lifted clear of it
    on_edge = [[1, 0, 0], [1, -1, 1], [1, -1, -1]]  # touches the first one's edge only
    for other, n in ((through, 1), (above, 0), (on_edge, 0)):
        p = np.array(flat + other, float)
        assert len(self_intersections(p, np.array([[0, 1, 2], [3, 4, 5]]))) == n, other
    # neighbours sharing a corner are not tested, however they fold
    p = np.array(flat + [[0.5, 0.5, -1], [0.5, 0.5, 1]], float)
    assert len(self_intersections(p, np.array([[0, 1, 2], [0, 3, 4]]))) == 0


def test_sac_size_band_follows_the_device_sizes():
    def vol(d):
        return math.pi * d**3 / 6

    d_lo = DEVICE_DIAMETER_RANGE_MM[0] / DEVICE_TO_SAC_RATIO[1]
    d_hi = DEVICE_DIAMETER_RANGE_MM[1] / DEVICE_TO_SAC_RATIO[0]
    for d in (1.01 * d_lo, 7.0, 0.99 * d_hi):
        check_sac_size(vol(d))
    with pytest.raises(InputError, match="too small"):
        check_sac_size(vol(0.99 * d_lo))
    with pytest.raises(InputError, match="too large"):
        check_sac_size(vol(1.01 * d_hi))
