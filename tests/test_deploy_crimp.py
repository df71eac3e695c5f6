"""Stage 0 of the deployment: the braid driven onto the crimped shape, then settled in the catheter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam.model import RayleighDamping
from contour_fenicsx.deploy.crimp import CrimpTarget, drive_onto_crimped_shape, load_beam_state
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import preset
from contour_fenicsx.deploy.stages import device_beam
from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import BraidParameters, build_braid_mesh
from contour_fenicsx.tags import HUB

PARAMS = preset("quick", wires_per_layer=4, crimp_settle_time_s=5e-4)


@pytest.fixture(scope="module")
def crimped(tmp_path_factory):
    comm = MPI.COMM_WORLD
    folder = comm.bcast(str(tmp_path_factory.mktemp("crimp")) if comm.rank == 0 else None, root=0)
    dep = Deployment(PARAMS, comm=comm)
    path = Path(folder) / "crimped_state.npz"
    meta = dep.crimp(path)
    return dep, path, meta


def _radii(beam, hub, d):
    w = beam.vertex_positions() - hub
    return np.linalg.norm(w - np.outer(w @ d, d), axis=1), w @ d


@pytest.mark.mpi
def test_crimp_puts_every_wire_inside_the_catheter_with_the_hub_held(crimped):
    dep, path, returned = crimped
    comm = dep.comm
    assert path.is_file()
    bm = build_braid_mesh(dep.braid_params, comm=comm, merge_hub=True, with_diagnostics=False)
    beam = device_beam(PARAMS, bm, wire_diameter_mm=dep.braid_params.wire_diameter_mm)
    meta = load_beam_state(path, beam)
    assert meta["crimp_length_mm"] == returned["crimp_length_mm"] and meta["hub"] == returned["hub"]
    hub, d = np.asarray(meta["hub"]), np.asarray(meta["axis"])
    rho, z = _radii(beam, hub, d)
    r_w = dep.r_wire
    rc = PARAMS.catheter_radius_mm
    # the contact points (Gauss points) penetrate at most max_penetration_wire_radii; a vertex between two of them
    # may stick out further, but every centreline stays inside the lumen
    rho_max = comm.allreduce(float(rho.max(initial=0.0)), op=MPI.MAX)
    assert rc - 2 * r_w < rho_max < rc
    assert meta["crimped_shape"]["clearance_mm"] > 0
    # a 7 mm braid folded into a 0.53 mm lumen: about half a wire long
    L = comm.allreduce(float(z.max(initial=0.0)), op=MPI.MAX)
    assert abs(L - meta["crimp_length_mm"]) < 1e-12
    assert 10.0 < L < 13.0
    assert abs(L - meta["crimped_shape"]["length_mm"]) < 0.5
    hub_v = bm.vertex_tags.find(HUB)
    x = beam.vertex_positions()
    if len(hub_v):
        assert np.allclose(x[hub_v], hub, atol=1e-12)
    # the state carries the crimp's strain energy (wires straightened from the sphere)
    assert beam.strain_energy() > 0.1
    rec = meta["records"][0]
    assert rec["name"] == "crimp" and rec["steps"] > 40 and rec["newton_iterations"] > rec["steps"]


@pytest.mark.mpi
def test_crimp_target_refuses_a_braid_that_does_not_fit():
    bm = build_braid_mesh(BraidParameters(wires_per_layer=72, max_element_length_mm=0.6), comm=MPI.COMM_WORLD,
                          merge_hub=True, with_diagnostics=False)
    with pytest.raises(InputError, match="does not fit"):
        CrimpTarget.from_braid(bm, lumen_radius_mm=0.2667)


def test_the_drive_onto_the_shape_needs_stiffness_proportional_damping():
    dep = Deployment(PARAMS, comm=MPI.COMM_WORLD)
    bm = build_braid_mesh(dep.braid_params, comm=MPI.COMM_WORLD, merge_hub=True, with_diagnostics=False)
    beam = device_beam(PARAMS, bm, wire_diameter_mm=dep.braid_params.wire_diameter_mm)
    beam.set_damping(RayleighDamping(alpha_per_s=PARAMS.rayleigh_alpha_per_s))
    target = CrimpTarget.from_braid(bm, lumen_radius_mm=PARAMS.catheter_radius_mm)
    with pytest.raises(InputError, match="stiffness-proportional damping"):
        drive_onto_crimped_shape(beam, target, t0=0.0, duration=1.0)
