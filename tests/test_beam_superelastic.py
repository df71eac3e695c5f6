"""Superelastic wires in the beam model: uniform bending against the section law.

Under an end moment every section of a cantilever carries the same moment,
so the curvature is uniform and the tip rotation is kappa(M) L exactly for
P1 (reduced integration). kappa(M) is obtained independently by inverting the
section law of contour_fenicsx.nitinol along the same (monotone) load path;
the kinetic rules integrate exactly for monotone loading, so the reference does
not depend on the load steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from contour_fenicsx.beam import END, START, BeamModel, BeamSection, curve_mesh
from contour_fenicsx.beam.meshes import straight_line
from contour_fenicsx.beam.superelastic import SuperelasticWires
from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.nitinol import SuperelasticWireSections
from contour_fenicsx.nitinol_verification import curvature_for_moment
from contour_fenicsx.solvers import StepperOptions

D = 0.03
P = NitinolParameters()
I = math.pi * D**4 / 64


def _tip_rotation(model) -> float:
    verts = model.vertices(END)
    R = model.vertex_rotations()[verts]
    local = float(np.arctan2(R[0][1, 0], R[0][0, 0])) if len(verts) else -np.inf
    return model.comm.allreduce(local, op=__import__("mpi4py").MPI.MAX)


@pytest.mark.mpi
def test_end_moment_through_the_plateau_and_back(comm):
    L = 1.0
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), 8)
    model = BeamModel(wm.mesh, BeamSection.circular(D, P), vertex_tags=wm.vertex_tags, prefix="t_se_")
    se = SuperelasticWires(model, diameter_mm=D)
    model.clamp(START)
    M_max = 1.85e-3  # N mm: past the onset moment 400 MPa I / r = 1.06e-3 (the plateau moment is ~1.9e-3)
    M_un = 0.9e-3
    # load factor t: 0 -> 1 loads to M_max, 1 -> 2 unloads to M_un, 2 -> 3 to zero
    amp = lambda t: t if t <= 1 else (1 - (t - 1) * (1 - M_un / M_max) if t <= 2 else (M_un / M_max) * (3 - t))  # noqa: E731
    model.add_point_moment(END, [0.0, 0.0, M_max], amplitude=amp)
    opts = StepperOptions(dt_initial=0.1, dt_min=1e-4, dt_max=0.25)
    model.solve_path(1.0, opts)
    phi_max = _tip_rotation(model)
    frac_max = comm.allreduce(float(se.martensite_fraction().max()), op=__import__("mpi4py").MPI.MAX)
    model.solve_path(2.0, opts)
    phi_un = _tip_rotation(model)
    model.solve_path(3.0, opts)
    phi_0 = _tip_rotation(model)

    ref = SuperelasticWireSections(1, diameter_mm=D, params=P, n_radial=3, n_angular=8)
    k_max = curvature_for_moment(ref, M_max, lo=0.0, hi=20.0)
    k_un = curvature_for_moment(ref, M_un, lo=0.0, hi=k_max)
    # the bending plane is x-y, rotation about +z: K_3 > 0 gives the same resultant magnitude as K_2
    assert phi_max == pytest.approx(k_max * L, rel=1e-6)
    assert phi_un == pytest.approx(k_un * L, rel=1e-6)
    # superelastic: far softer than elastic at the peak, hysteresis on the way back, full recovery
    assert phi_max > 1.4 * M_max * L / (P.E_A_MPa * I)
    assert phi_un > 1.2 * M_un * L / (P.E_A_MPa * I)  # unloading branch of the hysteresis
    assert abs(phi_0) < 1e-9
    assert frac_max > 0.02  # area-averaged martensite at the peak (outer fibres transform)
    assert float(se.martensite_fraction().max(initial=0.0)) == 0.0


def test_section_must_match_the_law(comm):
    wm = curve_mesh(comm, straight_line([0, 0, 0], [1, 0, 0]), 2)
    model = BeamModel(wm.mesh, BeamSection.circular(0.04, P), vertex_tags=wm.vertex_tags, prefix="t_se2_")

    with pytest.raises(InputError, match="same"):
        SuperelasticWires(model, diameter_mm=D)
