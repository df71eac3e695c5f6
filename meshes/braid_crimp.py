"""Crimped configuration of the braid: where every wire point lies inside the catheter.

The paper's release starts from an *imported preloaded configuration*: the
device already crimped into the microcatheter. Pushing the undeployed braid
through a shrinking rigid cylinder with implicit steps does not get there
(docs/deploy.md: the distal fold jams at about 1.6 mm radius). This module
gives instead the target shape of the crimp, as a pure geometric map of the
undeployed braid; the deployment drives the wires onto it with prescribed
displacements and then lets them settle against the catheter with contact.

The map, per wire (in the braid frame, axis ``+y``, hub at the proximal pole):

* **axial position** ``z(f)``, the distance from the hub towards the distal
  end, grows along the outbound leg and falls back along the return leg so
  that every wire keeps its length: ``dz = sqrt(ds^2 - drho^2 - (rho dpsi)^2)``
  with ``ds`` the arc length of the undeployed wire;
* **azimuth** ``psi(f) = 2 pi f + phi_i`` (eq. 1): the legs become long
  helices, the outbound legs of a layer all with one hand, the return legs with
  the other;
* **radius** ``rho(f) = rho_k s(f)``: each leg rides on its own cylinder
  ``rho_k``, faded to the axis inside both pole zones with
  ``s = sin(pi/2 min(q, 1))`` (``q`` the polar angle from the pole over the
  zone's half angle). The legs of one *family* (a layer's outbound or return
  legs) are parallel helices and never cross; legs of different families
  cross, so every family gets its own radii: ``rho_k = r_lumen - r_wire - gap -
  k (d + gap)``. When a family does not fit on one cylinder (azimuthal spacing
  below ``d + gap``) it is split over ``m`` cylinders (wire ``j`` on cylinder
  ``j mod m``).

Outside the pole zones no two wire surfaces overlap (tested); inside them the
wires converge on the axis (the hub and the distal tip), as they converge on
the poles of the undeployed braid, and wire-wire contact is switched off there
in both states (docs/contact.md). The over/under offset is not needed in the
crimped state (crossing legs lie on different cylinders) and is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import AXIS, TWO_PI, BraidGeometry, wire_points

#: Unit vectors spanning the plane normal to the braid axis (``+y``): the azimuth of eq. 1 is measured in it.
_E1 = np.array([1.0, 0.0, 0.0])
_E2 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CrimpedShape:
    """Target positions of the crimp, per vertex of a :class:`BraidGeometry` (unmerged numbering).

    Attributes:
        x: Crimped vertex positions ``(n_vertices, 3)``, mm.
        z: Axial distance of each vertex from the hub towards the distal end, mm.
        rho: Distance of each vertex from the axis, mm.
        cylinder: Index of the cylinder each vertex's leg rides on (0: outermost).
        cylinder_radii_mm: Radius of every cylinder, mm.
        cylinders_per_family: ``m``, cylinders per family of parallel legs.
        hub: The hub point (mean proximal pole), mm.
        direction: Unit vector from the hub towards the distal end.
        length_mm: Largest ``z`` (the crimped device length), mm.
        lumen_radius_mm: The lumen the shape was built for, mm.
        clearance_mm: Smallest surface gap between neighbouring legs and to the lumen, mm.
    """

    x: np.ndarray
    z: np.ndarray
    rho: np.ndarray
    cylinder: np.ndarray
    cylinder_radii_mm: np.ndarray
    cylinders_per_family: int
    hub: np.ndarray
    direction: np.ndarray
    length_mm: float
    lumen_radius_mm: float
    clearance_mm: float


def _cylinders(N: int, layers: int, *, lumen_radius_mm: float, d: float, gap: float) -> tuple[int, np.ndarray]:
    """Smallest ``m`` whose ``2 layers m`` cylinders all fit; their radii."""
    r = 0.5 * d
    families = 2 * layers
    for m in range(1, N + 1):
        k = np.arange(families * m)
        radii = lumen_radius_mm - r - gap - k * (d + gap)
        if radii[-1] - r <= gap:
            break
        n_per = math.ceil(N / m)
        spacing = TWO_PI * radii[-1] / n_per  # centre spacing of the legs on the innermost cylinder
        if spacing >= d + gap:
            return m, radii
    need = 2 * layers * N * math.pi * r * r  # two legs per wire
    raise InputError(
        f"the crimped braid does not fit a {2 * lumen_radius_mm:.3f} mm lumen: {layers} x {N} wires of {d * 1e3:.0f} um "
        f"need {2 * layers} families of {N} parallel legs on separate cylinders, with at least {d + gap:.3f} mm between "
        f"leg centres (wire cross sections alone fill {need / (math.pi * lumen_radius_mm ** 2):.0%} of the lumen); "
        f"use a larger catheter (catheter_radius_mm), fewer wires or thinner wires")


def crimped_shape(geom: BraidGeometry, *, lumen_radius_mm: float, gap_mm: float = 0.005,
                  samples_per_wire: int = 6001) -> CrimpedShape:
    """The crimped target shape of ``geom`` in a lumen of radius ``lumen_radius_mm`` (see the module docstring).

    Args:
        geom: The undeployed braid (its own frame, as built by ``braid_geometry``).
        lumen_radius_mm: Inner radius of the catheter lumen.
        gap_mm: Surface gap between neighbouring cylinders and to the lumen.
        samples_per_wire: Dense samples of each wire for the arc length.
    """
    p = geom.params
    if not (math.isfinite(lumen_radius_mm) and lumen_radius_mm > 0):
        raise InputError(f"lumen_radius_mm must be a positive number, got {lumen_radius_mm!r}")
    if not (math.isfinite(gap_mm) and gap_mm >= 0):
        raise InputError(f"gap_mm must be >= 0, got {gap_mm!r}")
    if not np.allclose(geom.axis, AXIS) or np.linalg.norm(geom.centre) > 1e-12:
        raise InputError("crimped_shape needs the braid in its own frame (centre at 0, axis +y); map it before "
                         "moving the braid")
    d = p.wire_diameter_mm
    N = p.wires_per_layer
    m, radii = _cylinders(N, p.layers, lumen_radius_mm=lumen_radius_mm, d=d, gap=gap_mm)
    hub = geom.proximal_pole.mean(axis=0)
    direction = -AXIS
    zones = p.zones
    a_p, a_d = zones["proximal_half_angle"], zones["distal_half_angle"]
    fs = np.linspace(0.0, 1.0, samples_per_wire if samples_per_wire % 2 else samples_per_wire + 1)
    half = len(fs) // 2  # fs[half] == 0.5
    n = geom.n_vertices
    x = np.empty((n, 3))
    z = np.empty(n)
    rho = np.empty(n)
    cyl = np.empty(n, dtype=np.int64)
    for w in range(p.n_wires):
        layer, k = divmod(w, N)
        phase = float(p.wire_phase(w))
        xs = wire_points(fs, params=p, wire=w)
        ds = np.linalg.norm(np.diff(xs, axis=0), axis=1)
        th = geom.polar_angle_of_points(xs)
        s = (np.sin(0.5 * math.pi * np.minimum(th / a_p, 1.0))
             * np.sin(0.5 * math.pi * np.minimum((math.pi - th) / a_d, 1.0)))
        c_out = (2 * layer) * m + k % m
        c_ret = (2 * layer + 1) * m + k % m
        rk = np.where(fs <= 0.5, radii[c_out], radii[c_ret])
        r = rk * s
        psi = TWO_PI * fs + phase
        drho = np.diff(r)
        rmid = 0.5 * (r[1:] + r[:-1])
        dz2 = ds**2 - drho**2 - (rmid * TWO_PI * np.diff(fs)) ** 2
        dz = np.sqrt(np.maximum(dz2, (0.2 * ds) ** 2))
        z_out = np.concatenate([[0.0], np.cumsum(dz[:half])])  # fs[0..half]
        z_ret = np.concatenate([np.cumsum(dz[half:][::-1])[::-1], [0.0]])  # fs[half..end]
        tip = 0.5 * (z_out[-1] + z_ret[0])
        zz = np.concatenate([z_out * (tip / z_out[-1]), (z_ret * (tip / z_ret[0]))[1:]])
        sl = slice(geom.vertex_offsets[w], geom.vertex_offsets[w + 1])
        fv = geom.f[sl]
        zv = np.interp(fv, fs, zz)
        rv = np.interp(fv, fs, r)
        pv = TWO_PI * fv + phase
        x[sl] = _from_cylindrical(zv, rv, pv, hub, direction)
        z[sl], rho[sl] = zv, rv
        cyl[sl] = np.where(fv <= 0.5, c_out, c_ret)
    n_per = math.ceil(N / m)
    spacing = float(np.min(TWO_PI * radii / n_per))
    clearance = min(float(lumen_radius_mm - radii[0] - 0.5 * d), float(radii[0] - radii[1] - d) if len(radii) > 1
                    else math.inf, spacing - d)
    return CrimpedShape(x=x, z=z, rho=rho, cylinder=cyl, cylinder_radii_mm=radii, cylinders_per_family=m, hub=hub,
                        direction=direction, length_mm=float(z.max()), lumen_radius_mm=float(lumen_radius_mm),
                        clearance_mm=clearance)


def _from_cylindrical(z, rho, psi, hub: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Points at axial position ``z``, distance ``rho`` from the axis and azimuth ``psi`` (inverse of _cylindrical)."""
    return hub + z[:, None] * direction + rho[:, None] * (np.cos(psi)[:, None] * _E1 + np.sin(psi)[:, None] * _E2)


def _cylindrical(x: np.ndarray, hub: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = np.asarray(x, dtype=float) - hub
    z = w @ direction
    a, b = w @ _E1, w @ _E2
    return z, np.hypot(a, b), np.arctan2(b, a)


def crimp_path(x0: np.ndarray, x1: np.ndarray, s: float, *, hub: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Points on the way from ``x0`` (undeployed) to ``x1`` (crimped) at ``s`` in [0, 1].

    The axial position, the distance from the axis and the azimuth about it
    are interpolated linearly (the azimuth the short way round), not the
    Cartesian coordinates: a straight Cartesian path collapses wire elements
    half-way (chords across the sphere) and the rotations of the beams
    cannot follow; this one keeps every wire on a surface of revolution with
    its own azimuth law, so no element degenerates. ``direction`` must be
    ``-y`` or ``+y`` (the braid frame).
    """
    z0, r0, p0 = _cylindrical(x0, hub, direction)
    z1, r1, p1 = _cylindrical(x1, hub, direction)
    dp = np.mod(p1 - p0 + math.pi, TWO_PI) - math.pi
    z, r, p = z0 + s * (z1 - z0), r0 + s * (r1 - r0), p0 + s * dp
    return _from_cylindrical(z, r, p, hub, direction)
