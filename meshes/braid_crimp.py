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
  with ``ds`` the arc length of the undeployed wire (of its dense curve for the
  helical packing, of the mesh polyline through its vertices for the axial
  packing, see below);
* **azimuth** and **radius** by one of two packings (``packing=``), both with
  the radius faded to the axis inside both pole zones by
  ``s = sin(pi/2 min(q, 1))`` (``q`` the polar angle from the pole over the
  zone's half angle).

**Helical packing** (``"helical"``). The azimuth is that of eq. 1,
``psi(f) = 2 pi f + phi_i``: the legs become long helices, the outbound legs
of a layer all with one hand, the return legs with the other. Each leg rides
on its own cylinder, ``rho(f) = rho_k s(f)``. The legs of one *family* (a
layer's outbound or return legs) are parallel helices and never cross; legs
of different families cross, so every family gets its own radii:
``rho_k = r_lumen - r_wire - gap - k (d + gap)``. When a family does not fit
on one cylinder (azimuthal spacing below ``d + gap``) it is split over ``m``
cylinders (wire ``j`` on cylinder ``j mod m``).

**Axial packing** (``"axial"``). Splitting families runs out of radius for
dense braids: the full device (2 x 72 wires of 30 um) needs 4 families of 72
legs whose phases differ by ``2 pi / 72``, 0.029 mm at 0.33 mm radius, less
than ``d + gap``; 4 families x ``m`` cylinders do not fit even a 0.027"
lumen. Here every leg, outside the pole zones, is instead a straight line
parallel to the axis at a constant azimuth ``A`` (its *slot*): legs no longer
cross, so all families share rings ``rho_k = r_lumen - r_wire - gap -
k (d + gap)``; ring ``k`` holds at most ``n_k`` legs with the chord
``2 rho_k sin(pi / n_k) >= d + gap``. The fewest rings (outermost first) that
hold all ``2 layers N`` legs are used, the legs spread over them in
proportion to capacity, evenly spaced in azimuth on each ring (odd rings
staggered by half a slot). The slots are paired with the legs in order of
azimuth, the legs sorted by their natural azimuth at mid-leg (eq. 1 at
``f = 1/4`` or ``3/4``), the pairing rotated (and then all slots turned
together) so that the mean azimuth shift is smallest. Per vertex
``rho = rho_slot s`` and ``psi = s A + (1 - s) (2 pi f + phi_i)``, ``A``
unwrapped to within ``pi`` of the natural azimuth at mid-leg: inside the pole
zones, where ``rho -> 0``, the wire turns from its helix onto its slot at
little cost in length, and the azimuth is continuous along the wire. The
length kept is that of the mesh, the polyline through the vertices (the
beams' reference), with the fade ``s`` taken on it too: for dense braids the
over/under weave between the vertices makes the wire curve about 2 % longer
than the polyline, which straight legs would turn into stretch. What
this gives up: the real braid keeps its helical crossings and its over/under
weave inside the catheter; here the legs are straightened, and the drive onto
the shape (prescribed centreline points, rotations solved for) finds the
twists that go with it. ``"auto"`` (the default) uses the helical packing when
its families fit the lumen and the axial packing only when they do not.

Outside the pole zones no two wire surfaces overlap (tested); inside them the
wires converge on the axis (the hub and the distal tip), as they converge on
the poles of the undeployed braid, and wire-wire contact is switched off there
in both states (docs/contact.md). The over/under offset is not needed in the
crimped state (crossing legs lie on different cylinders, axial legs do not
cross) and is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid_laws import AXIS, TWO_PI
from contour_fenicsx.meshes.braid_wires import BraidGeometry, wire_points

#: Unit vectors spanning the plane normal to the braid axis (``+y``): the azimuth of eq. 1 is measured in it.
_E1 = np.array([1.0, 0.0, 0.0])
_E2 = np.array([0.0, 0.0, 1.0])

#: Choices of ``crimped_shape(packing=...)``.
PACKINGS = ("auto", "helical", "axial")


@dataclass(frozen=True)
class CrimpedShape:
    """Target positions of the crimp, per vertex of a :class:`BraidGeometry` (unmerged numbering).

    Attributes:
        x: Crimped vertex positions ``(n_vertices, 3)``, mm.
        z: Axial distance of each vertex from the hub towards the distal end, mm.
        rho: Distance of each vertex from the axis, mm.
        cylinder: Index of the cylinder (helical) or ring (axial) each vertex's leg rides on (0: outermost).
        cylinder_radii_mm: Radius of every cylinder (helical) or of every used ring (axial), mm.
        cylinders_per_family: ``m``, cylinders per family of parallel legs (helical); 0 for the axial
            packing, where all families share the rings.
        hub: The hub point (mean proximal pole), mm.
        direction: Unit vector from the hub towards the distal end.
        length_mm: Largest ``z`` (the crimped device length), mm.
        lumen_radius_mm: The lumen the shape was built for, mm.
        clearance_mm: Smallest surface gap between neighbouring legs and to the lumen, mm (axial: lumen,
            between rings and between neighbours on a ring, by the chord).
        packing: ``"helical"`` or ``"axial"``, the packing used (see the module docstring).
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
    packing: str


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


def _wrap(a):
    """Angle(s) ``a`` brought into ``[-pi, pi)``."""
    return np.mod(np.asarray(a, dtype=float) + math.pi, TWO_PI) - math.pi


def _ring_capacity(rho: float, c: float) -> int:
    """Most legs a ring of centre radius ``rho`` holds with chords of at least ``c`` between neighbours."""
    if rho < 0.0:
        return 0
    if 2.0 * rho < c:  # a single leg (no neighbour on the ring)
        return 1
    n = int(math.floor(math.pi / math.asin(c / (2.0 * rho)) + 1e-9))
    while n > 2 and 2.0 * rho * math.sin(math.pi / n) < c:
        n -= 1
    return n


def _ring_capacities(lumen_radius_mm: float, d: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Radii ``r_lumen - r_wire - gap - k (d + gap) >= 0`` of all rings that fit, and their capacities."""
    c = d + gap
    first = lumen_radius_mm - 0.5 * d - gap
    if first < 0.0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    radii = first - np.arange(int(math.floor(first / c + 1e-12)) + 1) * c
    radii = radii[radii >= 0.0]
    return radii, np.array([_ring_capacity(float(rk), c) for rk in radii], dtype=np.int64)


def _axial_lumen_needed(n_legs: int, d: float, gap: float, lumen_radius_mm: float) -> float:
    """Smallest lumen radius (to 1e-5 mm) whose rings hold ``n_legs`` legs (the capacity grows with the radius)."""
    def fits(rl: float) -> bool:
        return int(_ring_capacities(rl, d, gap)[1].sum()) >= n_legs

    lo, hi = lumen_radius_mm, max(lumen_radius_mm, d)
    while not fits(hi):
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-5:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


def _rings(N: int, layers: int, *, lumen_radius_mm: float, d: float, gap: float,
           helical_tried: bool) -> tuple[np.ndarray, np.ndarray]:
    """Radii of the fewest rings (outermost first) that hold all ``2 layers N`` legs, and the legs on each."""
    n_legs = 2 * layers * N
    radii, caps = _ring_capacities(lumen_radius_mm, d, gap)
    total = np.cumsum(caps)
    if not len(total) or total[-1] < n_legs:
        r = 0.5 * d
        fill = n_legs * r * r / lumen_radius_mm ** 2
        need = _axial_lumen_needed(n_legs, d, gap, lumen_radius_mm)
        rings = (f"the {len(radii)} rings that fit (centre radii {radii[0]:.4f} .. {radii[-1]:.4f} mm) hold only "
                 f"{int(total[-1])}" if len(radii) else "no ring fits")
        raise InputError(
            f"the crimped braid does not fit a {2 * lumen_radius_mm:.3f} mm lumen: {layers} x {N} wires of "
            f"{d * 1e3:.0f} um need {n_legs} legs with at least {d + gap:.3f} mm between leg centres; "
            + (f"{2 * layers} helical families on separate cylinders do not fit, and " if helical_tried else "")
            + f"as axial legs on shared rings {rings}: {n_legs} legs need a lumen radius of at least {need:.4f} mm "
            f"(wire cross sections alone fill {fill:.0%} of this lumen); use a larger catheter "
            f"(catheter_radius_mm >= {need:.4f}), fewer wires or thinner wires")
    K = int(np.searchsorted(total, n_legs)) + 1
    radii, caps = radii[:K], caps[:K]
    share = n_legs * caps / caps.sum()
    counts = np.floor(share).astype(np.int64)
    rest = n_legs - int(counts.sum())
    counts[np.argsort(-(share - counts), kind="stable")[:rest]] += 1  # largest remainders; never above capacity
    return radii, counts


def _axial_slots(mid_azimuth: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ring and slot azimuth of every leg, from the legs' natural azimuths at mid-leg and the legs per ring.

    Slots are evenly spaced on each ring (odd rings staggered by half a
    slot); legs and slots are paired in order of azimuth, with the cyclic
    rotation of the pairing that moves the legs least on average, and then
    all slots are turned together by the median shift (the L1-optimal turn).
    """
    L = len(mid_azimuth)
    nat = np.mod(mid_azimuth, TWO_PI)
    legs = np.argsort(nat, kind="stable")
    ring = np.repeat(np.arange(len(counts)), counts)
    j = np.concatenate([np.arange(n) for n in counts])
    az = nat[legs[0]] + (j + 0.5 * (ring % 2)) * TWO_PI / counts[ring]
    slots = np.argsort(np.mod(az, TWO_PI), kind="stable")
    rolled = slots[(np.arange(L)[:, None] + np.arange(L)[None, :]) % L]  # row: one rotation of the pairing
    delta = _wrap(az[rolled] - nat[legs][None, :])
    rot = int(np.argmin(np.abs(delta).mean(axis=1)))
    turn = -float(np.median(delta[rot]))
    ring_of_leg = np.empty(L, dtype=np.int64)
    az_of_leg = np.empty(L)
    ring_of_leg[legs] = ring[rolled[rot]]
    az_of_leg[legs] = az[rolled[rot]] + turn
    return ring_of_leg, az_of_leg


def crimped_shape(geom: BraidGeometry, *, lumen_radius_mm: float, gap_mm: float = 0.005,
                  samples_per_wire: int = 6001, packing: str = "auto") -> CrimpedShape:
    """The crimped target shape of ``geom`` in a lumen of radius ``lumen_radius_mm`` (see the module docstring).

    Args:
        geom: The undeployed braid (its own frame, as built by ``braid_geometry``).
        lumen_radius_mm: Inner radius of the catheter lumen.
        gap_mm: Surface gap between neighbouring cylinders (rings, legs on a ring) and to the lumen.
        samples_per_wire: Dense samples of each wire for the arc length (axial: of its polyline, with the
            vertices added).
        packing: ``"helical"`` (each family of parallel legs on its own cylinders), ``"axial"`` (straight legs
            parallel to the axis on shared rings) or ``"auto"``: helical when it fits, else axial.
    """
    p = geom.params
    if not (math.isfinite(lumen_radius_mm) and lumen_radius_mm > 0):
        raise InputError(f"lumen_radius_mm must be a positive number, got {lumen_radius_mm!r}")
    if not (math.isfinite(gap_mm) and gap_mm >= 0):
        raise InputError(f"gap_mm must be >= 0, got {gap_mm!r}")
    if not isinstance(packing, str) or packing not in PACKINGS:
        raise InputError(f"packing must be one of {PACKINGS}, got {packing!r}")
    if not np.allclose(geom.axis, AXIS) or np.linalg.norm(geom.centre) > 1e-12:
        raise InputError("crimped_shape needs the braid in its own frame (centre at 0, axis +y); map it before "
                         "moving the braid")
    d = p.wire_diameter_mm
    N = p.wires_per_layer
    used = "axial" if packing == "axial" else "helical"
    if used == "helical":
        try:
            m, radii = _cylinders(N, p.layers, lumen_radius_mm=lumen_radius_mm, d=d, gap=gap_mm)
        except InputError as exc:
            if packing == "helical":
                caps = _ring_capacities(lumen_radius_mm, d, gap_mm)[1]
                if int(caps.sum()) >= 2 * p.n_wires:
                    raise InputError(f"{exc}; packing='axial' (or 'auto'), with straight legs on shared rings, "
                                     "fits this lumen") from None
                raise
            used = "axial"
    if used == "axial":
        radii, counts = _rings(N, p.layers, lumen_radius_mm=lumen_radius_mm, d=d, gap=gap_mm,
                               helical_tried=packing == "auto")
        m = 0
        phases = np.asarray(p.wire_phase(np.arange(p.n_wires)), dtype=float)
        mid = np.stack([phases + 0.5 * math.pi, phases + 1.5 * math.pi], axis=1).ravel()  # leg 2 w + (0 out, 1 ret)
        ring_of_leg, slot = _axial_slots(mid, counts)
        A = mid + _wrap(slot - mid)  # slot azimuth within pi of the natural azimuth at mid-leg
    hub = geom.proximal_pole.mean(axis=0)
    direction = -AXIS
    zones = p.zones
    a_p, a_d = zones["proximal_half_angle"], zones["distal_half_angle"]
    fs = np.linspace(0.0, 1.0, samples_per_wire if samples_per_wire % 2 else samples_per_wire + 1)
    n = geom.n_vertices
    x = np.empty((n, 3))
    z = np.empty(n)
    rho = np.empty(n)
    cyl = np.empty(n, dtype=np.int64)
    for w in range(p.n_wires):
        layer, k = divmod(w, N)
        phase = float(p.wire_phase(w))
        sl = slice(geom.vertex_offsets[w], geom.vertex_offsets[w + 1])
        fv = geom.f[sl]
        if used == "helical":
            fg = fs
            xs = wire_points(fs, params=p, wire=w)
        else:
            # the mesh is the reference here, the polyline through the vertices (the beams' reference length),
            # not the dense curve: with crossings 0.09 mm apart (2 x 72 wires) the over/under weave makes the
            # curve about 2 % longer than the polyline, and straight legs would stretch every cell by that;
            # the pole fade is taken on the polyline too, so that each cell is mapped evenly
            fg = np.union1d(fs, fv)
            xv = geom.x[sl]
            xs = np.stack([np.interp(fg, fv, xv[:, i]) for i in range(3)], axis=1)
        ds = np.linalg.norm(np.diff(xs, axis=0), axis=1)
        half = int(np.searchsorted(fg, 0.5))  # fg[half] == 0.5
        th = geom.polar_angle_of_points(xs)
        s = (np.sin(0.5 * math.pi * np.minimum(th / a_p, 1.0))
             * np.sin(0.5 * math.pi * np.minimum((math.pi - th) / a_d, 1.0)))
        if used == "helical":
            c_out = (2 * layer) * m + k % m
            c_ret = (2 * layer + 1) * m + k % m
        else:
            c_out, c_ret = int(ring_of_leg[2 * w]), int(ring_of_leg[2 * w + 1])
        rk = np.where(fg <= 0.5, radii[c_out], radii[c_ret])
        r = rk * s
        drho = np.diff(r)
        rmid = 0.5 * (r[1:] + r[:-1])
        if used == "helical":
            rdpsi = rmid * TWO_PI * np.diff(fs)
        else:
            a_leg = np.where(fg <= 0.5, A[2 * w], A[2 * w + 1])
            rdpsi = rmid * np.diff(s * a_leg + (1.0 - s) * (TWO_PI * fg + phase))
        dz2 = ds**2 - drho**2 - rdpsi ** 2
        dz = np.sqrt(np.maximum(dz2, (0.2 * ds) ** 2))
        z_out = np.concatenate([[0.0], np.cumsum(dz[:half])])  # fg[0..half]
        z_ret = np.concatenate([np.cumsum(dz[half:][::-1])[::-1], [0.0]])  # fg[half..end]
        tip = 0.5 * (z_out[-1] + z_ret[0])
        zz = np.concatenate([z_out * (tip / z_out[-1]), (z_ret * (tip / z_ret[0]))[1:]])
        zv = np.interp(fv, fg, zz)
        if used == "helical":
            rv = np.interp(fv, fs, r)
            pv = TWO_PI * fv + phase
        else:
            sv = np.interp(fv, fg, s)  # fv is on the grid: exact
            rv = np.where(fv <= 0.5, radii[c_out], radii[c_ret]) * sv
            pv = sv * np.where(fv <= 0.5, A[2 * w], A[2 * w + 1]) + (1.0 - sv) * (TWO_PI * fv + phase)
        x[sl] = _from_cylindrical(zv, rv, pv, hub, direction)
        z[sl], rho[sl] = zv, rv
        cyl[sl] = np.where(fv <= 0.5, c_out, c_ret)
    if used == "helical":
        between = float(radii[0] - radii[1] - d) if len(radii) > 1 else math.inf
        n_per = math.ceil(N / m)
        spacing = float(np.min(TWO_PI * radii / n_per))
    else:
        between = float(np.min(radii[:-1] - radii[1:]) - d) if len(radii) > 1 else math.inf
        shared = counts >= 2
        spacing = float(np.min(2.0 * radii[shared] * np.sin(math.pi / counts[shared]))) if shared.any() else math.inf
    clearance = min(float(lumen_radius_mm - radii[0] - 0.5 * d), between, spacing - d)
    return CrimpedShape(x=x, z=z, rho=rho, cylinder=cyl, cylinder_radii_mm=radii, cylinders_per_family=m, hub=hub,
                        direction=direction, length_mm=float(z.max()), lumen_radius_mm=float(lumen_radius_mm),
                        clearance_mm=clearance, packing=used)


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
