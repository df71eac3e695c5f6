"""Newmark dynamics of the beam: vibration period, energy conservation at large
amplitude, Rayleigh damping rates, and serial/parallel agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpi4py import MPI

from contour_fenicsx.beam.meshes import END, START, curve_mesh, straight_line
from contour_fenicsx.beam.model import BeamModel, NewmarkParameters, RayleighDamping
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.solvers import StepperOptions

SECTION = BeamSection.circular(0.1)  # paper's Nitinol, d = 0.1 mm
L = 10.0
EI = SECTION.EI3_Nmm2
OMEGA1 = 1.8751040687**2 * math.sqrt(EI / (SECTION.rhoA_tonne_per_mm * L**4))  # Euler-Bernoulli
T1 = 2 * math.pi / OMEGA1


def _released_cantilever(comm, load_parameter, damping=None, elements=10, prefix="t_dyn_"):
    """Cantilever preloaded statically by a tip load, then released (load removed at t = 1)."""
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), elements)
    model = BeamModel(wm.mesh, SECTION, vertex_tags=wm.vertex_tags, dynamics=NewmarkParameters(),
                      damping=damping, prefix=prefix)
    model.clamp(START)
    P = load_parameter * EI / L**2
    model.add_point_force(END, [0.0, P, 0.0], amplitude=lambda t: t if t <= 1.0 + 1e-12 else 0.0)
    model.solve_path(1.0)
    model.set_mode("dynamic")
    model.initialize_acceleration(1.0 + 1e-9)
    return model


def _integrate(model, dt, n):
    tip = model.vertices(END)
    ys, energies = [], []
    for _ in range(n):
        t = model.t + dt
        rep = model.step(t, dt)
        assert rep.converged, rep.summary()
        assert model.check(rep) is None
        model.commit(t, dt)
        y = model.vertex_positions()[tip][:, 1]
        ys.append(model.comm.allreduce(float(y[0]) if len(y) else -np.inf, op=MPI.MAX))
        energies.append(model.strain_energy() + model.kinetic_energy())
    return np.array(ys), np.array(energies)


@pytest.mark.mpi
def test_free_vibration_period_matches_first_bending_mode(comm):
    model = _released_cantilever(comm, 0.01)
    dt = T1 / 40
    ys, energies = _integrate(model, dt, 66)
    ts = dt * np.arange(1, len(ys) + 1)
    down = [ts[i] - ys[i] * dt / (ys[i + 1] - ys[i]) for i in range(len(ys) - 1) if ys[i] > 0 >= ys[i + 1]]
    period = down[1] - down[0]
    # 10 P1 elements and the trapezoidal rule lengthen the period by ~0.3% (measured)
    assert abs(period / T1 - 1.0) < 0.01
    assert np.ptp(energies) < 1e-5 * energies[0]  # linear regime: conserved


def test_energy_is_conserved_at_large_amplitude(comm):
    """Release from a tip rotation of 0.46 rad: the total energy stays within 0.3%."""
    model = _released_cantilever(comm, 1.0, prefix="t_dyn_big_")
    E0 = model.strain_energy()
    _, energies = _integrate(model, T1 / 100, 60)
    assert np.abs(energies - E0).max() < 3e-3 * E0


def test_rayleigh_damping_rates(comm):
    """Mass-proportional damping removes energy as exp(-alpha t) in every mode;
    stiffness-proportional damping gives zeta = beta omega / 2 in the first mode."""
    zeta = 0.02
    dt = T1 / 40
    model = _released_cantilever(comm, 0.01, RayleighDamping(alpha_per_s=2 * zeta * OMEGA1), prefix="t_dyn_a_")
    E0 = model.strain_energy()
    _, energies = _integrate(model, dt, 40)
    assert abs(energies[-1] / E0 / math.exp(-2 * zeta * OMEGA1 * T1) - 1.0) < 0.02
    model = _released_cantilever(comm, 0.01, RayleighDamping(beta_s=2 * zeta / OMEGA1), prefix="t_dyn_b_")
    _, energies = _integrate(model, dt, 120)
    ratio = energies[119] / energies[79]  # third period over second: higher modes have died out
    assert abs(ratio / math.exp(-4 * math.pi * zeta / math.sqrt(1 - zeta**2)) - 1.0) < 0.02


@pytest.mark.mpi
def test_dynamics_serial_and_parallel_agree(comm):
    a = _released_cantilever(comm, 0.5, RayleighDamping(10.0, 1e-6), prefix="t_dyn_w_")
    b = _released_cantilever(MPI.COMM_SELF, 0.5, RayleighDamping(10.0, 1e-6), prefix="t_dyn_s_")
    ya, ea = _integrate(a, T1 / 40, 12)
    yb, eb = _integrate(b, T1 / 40, 12)
    assert np.allclose(ya, yb, rtol=1e-9, atol=1e-12)
    assert np.allclose(ea, eb, rtol=1e-9)


def test_violent_release_with_damped_newmark_and_step_cuts(comm):
    """Releasing PL^2/EI = 3 at once. The trapezoidal rule on rotations blows up after about
    one period with steps of T1/60 (measured: the rotation check then fails down to
    dt = T1/5000); a little numerical damping (rho_inf = 0.95) runs through. With
    max_rotation_increment = 0.1 rad some steps are rejected and cut (state, velocities
    included, restored), and the energy only decreases."""
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), 10)
    model = BeamModel(wm.mesh, SECTION, vertex_tags=wm.vertex_tags, max_rotation_increment=0.1,
                      dynamics=NewmarkParameters.from_spectral_radius(0.95), prefix="t_dyn_cut_")
    model.clamp(START)
    model.add_point_force(END, [0.0, 3.0 * EI / L**2, 0.0], amplitude=lambda t: t if t <= 1.0 + 1e-12 else 0.0)
    model.solve_path(1.0, StepperOptions(dt_initial=0.05, dt_min=1e-4, dt_max=0.2))
    model.set_mode("dynamic")
    model.initialize_acceleration(1.0 + 1e-9)
    E0 = model.strain_energy()
    records = model.solve_path(1.0 + 2.0 * T1, StepperOptions(dt_initial=T1 / 60, dt_min=T1 / 5000,
                                                               dt_max=T1 / 60))
    assert any(r.cuts > 0 for r in records)
    E = model.strain_energy() + model.kinetic_energy()
    assert 0.7 * E0 < E <= E0 * (1 + 1e-6)  # numerical damping only removes energy


def test_kinetic_energy_of_a_given_centreline_velocity(comm):
    """1/2 rho A L |v|^2 for a uniform velocity given as values; the committed velocity is not touched."""
    wm = curve_mesh(comm, straight_line([0, 0, 0], [L, 0, 0]), 10)
    model = BeamModel(wm.mesh, SECTION, vertex_tags=wm.vertex_tags, dynamics=NewmarkParameters(),
                      prefix="t_dyn_ke_")
    n = model.v_n.x.array.reshape(-1, 6).shape[0]
    v = np.tile([3.0, -1.0, 2.0], (n, 1))
    expected = 0.5 * SECTION.rhoA_tonne_per_mm * L * 14.0
    assert model.kinetic_energy(translation_velocity=v) == pytest.approx(expected, rel=1e-12)
    assert model.kinetic_energy() == 0.0
