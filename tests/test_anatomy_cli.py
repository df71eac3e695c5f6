"""The anatomy as a distributed dolfinx mesh with tags, and the ``anatomy`` CLI
(serial and, for the tests marked mpi, on 2 ranks)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from contour_fenicsx import tags
from contour_fenicsx.anatomy import get_anatomy, load_anatomy, local_vertex_indices, wall_mesh
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.surfaces import write_surface

JSON_KEYS = {
    "area_mm2", "n_triangles", "n_outlets", "outlet_diameters_mm", "neck_rim_length_mm", "neck_center",
    "neck_normal", "sac_area_mm2", "sac_volume_mm3", "edge_length_mm", "min_triangle_quality",
}


@pytest.mark.mpi
def test_wall_mesh_and_tags_are_consistent_in_parallel(comm):
    a = get_anatomy("II", comm=comm, edge_length_mm=0.8, cache=False)
    assert a.neck is not None and len(a.outlets) == 3  # on every rank
    msh, ct, ft = wall_mesh(a, comm)
    assert msh.geometry.dim == 3 and msh.topology.dim == 2
    cmap = msh.topology.index_map(2)
    owned = cmap.size_local
    assert cmap.size_global == len(a.triangles)
    # cell tags: every owned cell tagged with its input triangle's tag
    orig = np.asarray(msh.topology.original_cell_index)[:owned]
    tag_of = np.zeros(owned, dtype=np.int32)
    own = ct.indices < owned
    tag_of[ct.indices[own]] = ct.values[own]
    assert np.array_equal(tag_of, a.cell_tags[orig])
    # orientation kept: the geometry's cell normals agree with the input triangles'
    x = msh.geometry.x
    g = msh.geometry.dofmaps[0][:owned]
    n_mesh = np.cross(x[g[:, 1]] - x[g[:, 0]], x[g[:, 2]] - x[g[:, 0]])
    t = a.triangles[orig]
    n_in = np.cross(a.points[t[:, 1]] - a.points[t[:, 0]], a.points[t[:, 2]] - a.points[t[:, 0]])
    assert np.all(np.einsum("ij,ij->i", n_mesh, n_in) > 0)
    # areas add up to the anatomy's, sac and all
    area = 0.5 * np.linalg.norm(n_mesh, axis=1)
    s = a.summary()
    assert comm.allreduce(area.sum()) == pytest.approx(s["area_mm2"], rel=1e-12)
    assert comm.allreduce(area[tag_of == tags.SAC].sum()) == pytest.approx(s["sac_area_mm2"], rel=1e-12)
    # facet tags: the outlet edges, on the boundary, one tag per outlet
    fmap = msh.topology.index_map(1)
    msh.topology.create_connectivity(1, 2)
    f2c = msh.topology.connectivity(1, 2)
    mine = ft.indices < fmap.size_local
    edges, values = a.outlet_edges()
    for o in a.outlets:
        count = comm.allreduce(int(np.sum(ft.values[mine] == o.tag)))
        assert count == int(np.sum(values == o.tag)) == len(o.vertices)
    if comm.size == 1:
        assert all(len(f2c.links(f)) == 1 for f in ft.indices)
    # the rim vertices are found among the ranks' nodes, at the right places
    loc = local_vertex_indices(msh, a.neck.rim_vertices)
    hit = loc >= 0
    assert np.allclose(x[loc[hit]], a.rim_points[hit])
    found = np.zeros(len(loc), dtype=np.int32)
    comm.Allreduce(hit.astype(np.int32), found)
    assert np.all(found >= 1)


@pytest.mark.mpi
def test_cli_handler_on_all_ranks(comm, shared_tmp):
    from contour_fenicsx.cli import build_parser
    from contour_fenicsx.cli.anatomy import run
    from contour_fenicsx.io import ResultDir

    out_dir = shared_tmp / "case-III"
    args = build_parser().parse_args(
        ["anatomy", "--case", "III", "--edge-length", "0.8", "--no-cache", "--no-png", "--out", str(out_dir)]
    )
    out = ResultDir(out_dir, comm=comm)
    summary = run(args, out=out, comm=comm)
    out.commit(summary=summary)
    assert JSON_KEYS <= set(summary)
    assert summary["n_outlets"] == 2 and summary["dolfinx"]["n_ranks"] == comm.size
    b = load_anatomy(out_dir, comm=comm)
    assert b.summary()["n_triangles"] == summary["n_triangles"]


def _cli(*argv, cwd=None):
    return subprocess.run(
        [sys.executable, "-c", "from contour_fenicsx.cli import main; raise SystemExit(main())", "anatomy", *argv], capture_output=True, text=True, cwd=cwd,
        timeout=300,
    )


def test_cli_case_json_folder_and_png(tmp_path):
    out = tmp_path / "case-I"
    r = _cli("--case", "I", "--edge-length", "0.8", "--no-cache", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)  # exactly one JSON object on stdout
    assert JSON_KEYS <= set(summary)
    assert summary["n_outlets"] == 2 and len(summary["outlet_diameters_mm"]) == 2
    assert set(summary["edge_length_mm"]) == {"min", "mean", "max"}
    for name in ("anatomy.json", "wall.vtp", "anatomy.png", "manifest.json"):
        assert (out / name).is_file(), name
    assert (out / "anatomy.png").stat().st_size > 20_000
    a = load_anatomy(out)
    assert a.summary()["neck_rim_length_mm"] == pytest.approx(summary["neck_rim_length_mm"])


def test_cli_import_with_plane_and_no_neck(tmp_path, run_cli):
    a = get_anatomy("I", edge_length_mm=0.8, cache=False)
    stl = tmp_path / "wall.stl"
    write_surface(stl, a.points, a.triangles)
    c, n = a.neck.center, a.neck.normal
    code, out, err = run_cli("anatomy", "--surface", str(stl), "--neck-point", *map(str, c), "--neck-normal", *map(str, n),
                           "--edge-length", "0.8", "--no-png", "--out", str(tmp_path / "plane"), "--json")
    assert code == 0, err
    s = json.loads(out)
    assert s["neck_rim_length_mm"] == pytest.approx(a.summary()["neck_rim_length_mm"], rel=0.03)
    code, out, err = run_cli("anatomy", "--surface", str(stl), "--no-neck", "--edge-length", "0.8", "--no-png", "--out",
                           str(tmp_path / "none"), "--json")
    assert code == 0, err
    s = json.loads(out)
    assert JSON_KEYS <= set(s)
    assert all(s[k] is None for k in ("neck_rim_length_mm", "neck_center", "neck_normal", "sac_area_mm2", "sac_volume_mm3"))


def test_cli_refuses_bad_input_before_writing(tmp_path, run_cli):
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    out = tmp_path / "out"
    code, stdout, err = run_cli("anatomy", "--surface", str(empty), "--no-neck", "--out", str(out), "--json")
    assert code == 2 and "is empty" in err and stdout == ""
    assert not out.exists() or not any(p for p in out.iterdir() if not p.name.startswith("."))
    code, _, err = run_cli("anatomy", "--surface", str(empty), "--out", str(out))
    assert code == 2 and "exactly one of" in err
    code, _, err = run_cli("anatomy", "--case", "I", "--no-neck", "--out", str(out))
    assert code == 2 and "apply to --surface only" in err
    code, _, err = run_cli("anatomy", "--case", "I", "--edge-length", "-1", "--out", str(out))
    assert code == 2 and "--edge-length" in err
    code, _, _ = run_cli("anatomy", "--out", str(out))
    assert code == 2


def test_get_anatomy_refuses_unknown_folder(tmp_path):
    with pytest.raises(InputError, match="not an anatomy folder"):
        get_anatomy(tmp_path)
