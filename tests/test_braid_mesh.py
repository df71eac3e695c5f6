"""The distributed dolfinx braid mesh: dimensions, tags, normals, cell order, P2, MPI invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.meshes import braid_laws as laws
from contour_fenicsx.meshes.braid import build_braid_mesh
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import braid_geometry
from contour_fenicsx.meshes.transform import RigidTransform
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

PARAMS = BraidParameters(wires_per_layer=8)


@pytest.fixture(scope="module")
def reference():
    """The numpy geometry (same on every rank: computed redundantly, not distributed)."""
    return braid_geometry(PARAMS)


@pytest.fixture(scope="module", params=[1, 2], ids=["P1", "P2"])
def braid(request, comm):
    return build_braid_mesh(PARAMS, comm=comm, coordinate_degree=request.param)


def _owned(msh, dim):
    return msh.topology.index_map(dim).size_local


@pytest.mark.mpi
def test_mesh_dimensions_and_counts(braid, reference, comm):
    msh = braid.mesh
    assert msh.geometry.dim == 3 and msh.topology.dim == 1
    assert msh.topology.index_map(1).size_global == reference.n_cells
    assert msh.topology.index_map(0).size_global == reference.n_vertices
    nodes = reference.n_vertices + (reference.n_cells if braid.coordinate_degree == 2 else 0)
    assert msh.geometry.index_map().size_global == nodes
    s = braid.summary()
    assert s["n_cells"] == reference.n_cells and s["n_vertices"] == reference.n_vertices
    assert s["n_processes"] == comm.size


@pytest.mark.mpi
def test_total_length_is_the_same_serially_and_in_parallel(braid, reference):
    """The summary sums owned cells over the ranks; the reference is the undistributed polyline."""
    s = braid.summary()
    chords = np.linalg.norm(reference.x[reference.cells[:, 1]] - reference.x[reference.cells[:, 0]], axis=1)
    if braid.coordinate_degree == 1:
        assert s["total_wire_length_mm"] == pytest.approx(chords.sum(), rel=1e-12)
        assert s["element_length_mm"]["min"] == pytest.approx(chords.min(), rel=1e-12)
        assert s["element_length_mm"]["max"] == pytest.approx(chords.max(), rel=1e-12)
    else:  # curved cells: longer than the chords, closer to the curve
        curve = reference.curve_length.sum()
        assert chords.sum() < s["total_wire_length_mm"]
        assert abs(s["total_wire_length_mm"] - curve) < 0.2 * abs(chords.sum() - curve)
    assert s["wire_length_mm"] == pytest.approx(s["total_wire_length_mm"] / PARAMS.n_wires)
    assert s["n_interpenetrating_crossings"] == 0 and s["min_clearance_mm"] >= 0.0


@pytest.mark.mpi
def test_cell_and_vertex_tags(braid, comm):
    msh = braid.mesh
    n_cells = msh.topology.index_map(1).size_local + msh.topology.index_map(1).num_ghosts
    for tags in (braid.wire_tags, braid.layer_tags):
        assert tags.dim == 1 and np.array_equal(tags.indices, np.arange(n_cells))
    wire = braid.wire_tags.values
    assert np.all((wire >= 0) & (wire < PARAMS.n_wires))
    assert np.array_equal(braid.layer_tags.values, wire // PARAMS.wires_per_layer)
    n_own = _owned(msh, 1)
    per_wire = comm.allreduce(np.bincount(wire[:n_own], minlength=PARAMS.n_wires), op=MPI.SUM)
    per_layer = per_wire.reshape(PARAMS.layers, PARAMS.wires_per_layer)
    assert np.all(per_layer == per_layer[:, :1])  # N-fold symmetric placement: equal counts in a layer
    vt = braid.vertex_tags
    assert vt.dim == 0
    own = vt.indices < _owned(msh, 0)
    counts = {t: comm.allreduce(int(np.count_nonzero(vt.values[own] == t)), op=MPI.SUM)
              for t in (HUB, PROXIMAL_POLE, DISTAL_POLE)}
    assert counts[HUB] == 2 * PARAMS.n_wires
    assert counts[PROXIMAL_POLE] > 0 and counts[DISTAL_POLE] > 0
    # hub vertices sit on the proximal poles, distal-pole vertices inside the distal cone
    x = msh.geometry.x
    c2v = msh.topology.connectivity(1, 0).array.reshape(-1, 2)
    gdm = msh.geometry.dofmaps[0][:, :2]
    node_of_vertex = np.empty(c2v.max() + 1, dtype=np.int64)
    node_of_vertex[c2v.ravel()] = gdm.ravel()
    hub = x[node_of_vertex[vt.indices[vt.values == HUB]]]
    d_hub = np.min(np.linalg.norm(hub[:, None, :] - braid.proximal_pole[None, :, :], axis=2), axis=1)
    assert np.all(d_hub < 1e-12)
    v = x[node_of_vertex[vt.indices[vt.values == DISTAL_POLE]]] - braid.centre
    theta = np.arccos(np.clip(v @ braid.axis / np.linalg.norm(v, axis=1), -1, 1))
    assert np.all(theta > math.pi - math.radians(PARAMS.distal_zone_half_angle_deg))


@pytest.mark.mpi
def test_cells_run_along_the_wire_and_normals_are_orthogonal(braid):
    msh = braid.mesh
    x = msh.geometry.x
    gdm = msh.geometry.dofmaps[0]
    c2v = msh.topology.connectivity(1, 0).array.reshape(-1, 2)
    dofs = braid.normals.function_space.dofmap.list
    n = braid.normals.x.array.reshape(-1, 3)
    t = braid.tangents.x.array.reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, t), 0.0, atol=1e-12)
    chord = x[gdm[:, 1]] - x[gdm[:, 0]]
    # the first vertex's tangent (direction of increasing f) points along every cell
    assert np.all(np.einsum("ij,ij->i", chord, t[dofs[:, 0]]) > 0)
    # the P1 dofs follow the cell's vertex order
    assert dofs.shape == c2v.shape
    if braid.coordinate_degree == 2:  # the midpoint node lies between the vertices
        mid = x[gdm[:, 2]] - 0.5 * (x[gdm[:, 0]] + x[gdm[:, 1]])
        assert np.all(np.linalg.norm(mid, axis=1) < 0.25 * np.linalg.norm(chord, axis=1))


@pytest.mark.mpi
def test_rigid_transform_of_the_mesh(comm):
    bm = build_braid_mesh(BraidParameters(wires_per_layer=4, layers=1), comm=comm)
    s0 = bm.summary()
    n0 = bm.normals.x.array.reshape(-1, 3).copy()
    T = RigidTransform.aligning(laws.AXIS, [1.0, 0.0, 0.0], translation=[5.0, 6.0, 7.0])
    bm.transform(T)
    s1 = bm.summary()
    assert s1["total_wire_length_mm"] == pytest.approx(s0["total_wire_length_mm"], rel=1e-12)
    np.testing.assert_allclose(bm.axis, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(bm.centre, [5.0, 6.0, 7.0])
    np.testing.assert_allclose(bm.normals.x.array.reshape(-1, 3), T.apply_vectors(n0), atol=1e-14)
    if comm.rank == 0:
        np.testing.assert_allclose(bm.geometry.axis, [1.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.mpi
def test_merged_hub_is_one_vertex_shared_by_every_wire_end(comm, reference):
    """merge_hub=True: one HUB vertex at the mean proximal pole, 2 n_wires cells on it, nothing else changed."""
    merged = build_braid_mesh(PARAMS, comm=comm, merge_hub=True, with_diagnostics=False)
    msh = merged.mesh
    assert msh.topology.index_map(1).size_global == reference.n_cells
    assert msh.topology.index_map(0).size_global == reference.n_vertices - (2 * PARAMS.n_wires - 1)
    vt = merged.vertex_tags
    own = vt.indices < _owned(msh, 0)
    assert comm.allreduce(int(np.count_nonzero(vt.values[own] == HUB)), op=MPI.SUM) == 1
    msh.topology.create_connectivity(0, 1)
    v2c = msh.topology.connectivity(0, 1)
    hub_local = vt.indices[vt.values == HUB]
    if len(hub_local):  # every rank that holds the hub holds all cells on it (ghosted)
        x = msh.geometry.x
        c2v = msh.topology.connectivity(1, 0).array.reshape(-1, 2)
        gdm = msh.geometry.dofmaps[0][:, :2]
        node = np.empty(c2v.max() + 1, dtype=np.int64)
        node[c2v.ravel()] = gdm.ravel()
        np.testing.assert_allclose(x[node[hub_local[0]]], merged.proximal_pole.mean(axis=0), atol=1e-12)
    n_links = comm.allreduce(len(v2c.links(hub_local[0])) if len(hub_local) and hub_local[0] < _owned(msh, 0)
                             else 0, op=MPI.SUM)
    assert n_links == 2 * PARAMS.n_wires
    wire = merged.wire_tags.values[: _owned(msh, 1)]
    per_wire = comm.allreduce(np.bincount(wire, minlength=PARAMS.n_wires), op=MPI.SUM)
    np.testing.assert_array_equal(per_wire, np.bincount(reference.cell_wire, minlength=PARAMS.n_wires))
