"""Parametric dual-layer braid of the Contour device (paper eqs. 1-5).

Geometry conventions (see ``docs/braid.md``):

* Units: mm, radians (angles in degrees only where a name says ``_deg``).
* The device centre is the origin and the device **axis is +y**: in eq. 3 the
  y component of the base centreline is ``r cos(theta)``.
* Every wire runs ``f = 0 .. 1``. ``theta(0) = theta(1) = 0``: both ends of a
  wire lie on the **proximal pole** ``+r(0) y = +R y`` (the hub, where the
  release acts); ``theta(1/2) = pi``: at ``f = 1/2`` the wire passes through
  the **distal pole** ``-r(1/2) y`` and turns back. ``f < 1/2`` is the
  outbound leg, ``f > 1/2`` the return leg.
* Wire ``k`` of layer ``l`` has index ``l * wires_per_layer + k``; layer 0 is
  the outer layer.

The laws of the paper are the small public functions :func:`polar_angle`,
:func:`azimuth` (eq. 1), :func:`radius` (eq. 2), :func:`base_centerline`
(eq. 3), :func:`unit_tangent` (eq. 4), :func:`weave_shift` and
:func:`weave_centerline` (eq. 5). The braid built from them adds two
documented treatments (:func:`wire_points`):

* an over/under offset along the normal of the layer surface (the radial
  direction on a sphere), alternating in sign from one crossing to the next
  (:func:`over_under_offset`); eq. 5 alone lets crossing centrelines intersect;
* inside the distal pole zone the tangential weave shift of eq. 5 is faded to
  zero (:func:`distal_taper`): with a radius law symmetric about ``f = 1/2``
  (needed for both legs of a layer to lie on one surface) ``dc/df`` vanishes
  at the distal pole and ``t_i`` reverses there, so eq. 5 would tear each wire
  by twice the local shift.

This module is pure numpy except :func:`build_braid_mesh`, which builds the
distributed dolfinx mesh (imported lazily).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from contour_fenicsx.errors import InputError
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

TWO_PI = 2.0 * math.pi

#: Device axis (unit vector from the distal towards the proximal pole).
AXIS = np.array([0.0, 1.0, 0.0])

#: Placements of the nodes along a wire.
PLACEMENTS = ("crossings", "uniform")
#: Default over/under amplitude a / d (docs/braid.md: fewest cells with a positive clearance).
DEFAULT_OVER_UNDER_RATIO = 0.75
#: Where the crossing placement adds nodes at the plateau ends of the over/under profile.
PLATEAU_NODES = ("shallow", "all", "none")


# --------------------------------------------------------------------------
# The laws of the paper (eqs. 1-5), vectorized over f (any broadcastable shape)
# --------------------------------------------------------------------------

def polar_angle(f: npt.ArrayLike) -> np.ndarray:
    """Polar angle from the +y axis, eq. 1: ``theta(f) = pi sin(pi f)`` (rad)."""
    return math.pi * np.sin(math.pi * np.asarray(f, dtype=float))


def polar_angle_derivative(f: npt.ArrayLike) -> np.ndarray:
    """``d theta / df = pi^2 cos(pi f)``."""
    return math.pi**2 * np.cos(math.pi * np.asarray(f, dtype=float))


def azimuth(f: npt.ArrayLike, *, phase: npt.ArrayLike) -> np.ndarray:
    """Azimuth about the axis, eq. 1: ``psi_i(f) = 2 pi f + phi_i`` (rad)."""
    return TWO_PI * np.asarray(f, dtype=float) + phase


def radius(f: npt.ArrayLike, *, R: float, A_r: float, W_r: float, p_r: float) -> np.ndarray:
    """Radial law, eq. 2: ``r(f) = R + sin(pi f) A_r sin(2 pi W_r f^p_r)`` (mm)."""
    f = np.asarray(f, dtype=float)
    return R + np.sin(math.pi * f) * A_r * np.sin(TWO_PI * W_r * f**p_r)


def radius_derivative(f: npt.ArrayLike, *, R: float, A_r: float, W_r: float, p_r: float) -> np.ndarray:
    """``dr/df`` of eq. 2 (the ``f^(p_r-1)`` factor is taken in its limit at f = 0)."""
    del R
    f = np.asarray(f, dtype=float)
    fp = f**p_r
    safe = np.where(f > 0.0, f, 1.0)
    # sin(pi f) f^(p_r - 1) -> 0 as f -> 0 for every p_r > 0
    second = np.where(f > 0.0, np.sin(math.pi * f) * p_r * safe ** (p_r - 1.0), 0.0)
    return A_r * (math.pi * np.cos(math.pi * f) * np.sin(TWO_PI * W_r * fp)
                  + TWO_PI * W_r * np.cos(TWO_PI * W_r * fp) * second)


def _direction(theta, psi):
    """Unit vector ``(sin t cos p, cos t, sin t sin p)`` (shape ``(..., 3)``)."""
    st = np.sin(theta)
    return np.stack(np.broadcast_arrays(st * np.cos(psi), np.cos(theta), st * np.sin(psi)), axis=-1)


def base_centerline(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                    p_r: float) -> np.ndarray:
    """Base centreline, eq. 3: ``c_i(f) = r(f) (sin th cos psi, cos th, sin th sin psi)``.

    Returns an array of shape ``broadcast(f, phase).shape + (3,)`` (mm).
    """
    r = radius(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    return r[..., None] * _direction(polar_angle(f), azimuth(f, phase=phase))


def _spherical_frame(f, *, phase, R: float, A_r: float, W_r: float, p_r: float):
    """r, dr/df, dtheta/df and the unit vectors u, e_theta, e_psi*sin(theta) at f."""
    th, ps = polar_angle(f), azimuth(f, phase=phase)
    r = radius(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    dr = radius_derivative(f, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ps), np.cos(ps)
    u = np.stack(np.broadcast_arrays(st * cp, ct, st * sp), axis=-1)
    e_th = np.stack(np.broadcast_arrays(ct * cp, -st, ct * sp), axis=-1)
    u_ps = np.stack(np.broadcast_arrays(-st * sp, np.zeros_like(st * sp), st * cp), axis=-1)
    return r, dr, polar_angle_derivative(f), u, e_th, u_ps


def base_centerline_derivative(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                               p_r: float) -> np.ndarray:
    """``dc_i/df`` of eq. 3 (analytic), shape ``(..., 3)``."""
    f = np.asarray(f, dtype=float)
    r, dr, dth, u, e_th, u_ps = _spherical_frame(f, phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    return dr[..., None] * u + r[..., None] * (dth[..., None] * e_th + TWO_PI * u_ps)


def unit_tangent(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                 p_r: float) -> np.ndarray:
    """Unit tangent, eq. 4: ``t_i = (dc_i/df) / |dc_i/df|``.

    Where ``dc/df`` vanishes (the distal pole ``f = 1/2`` when ``r`` is
    symmetric about 1/2, a cusp where the tangent reverses) the limit from
    ``f > 1/2`` is returned: the direction of ``d^2c/df^2``.
    """
    kw = dict(phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    d = base_centerline_derivative(f, **kw)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    scale = max(abs(R), 1e-300)
    small = n[..., 0] < 1e-9 * scale
    if np.any(small):
        h = 1e-6
        fa = np.broadcast_to(np.asarray(f, dtype=float), small.shape)
        dd = (base_centerline_derivative(fa + h, **kw) - base_centerline_derivative(fa - h, **kw)) / (2 * h)
        d = np.where(small[..., None], dd, d)
        n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / n


def weave_shift(f: npt.ArrayLike, *, phase: npt.ArrayLike, A_w: float, W_w: float, p_w: float) -> np.ndarray:
    """Signed tangential shift of eq. 5: ``[sin(pi f)]^p_w A_w sin(2 pi W_w f + phi_i)`` (mm)."""
    f = np.asarray(f, dtype=float)
    s = np.clip(np.sin(math.pi * f), 0.0, None)
    return s**p_w * A_w * np.sin(TWO_PI * W_w * f + phase)


def weave_centerline(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float, p_r: float,
                     A_w: float, W_w: float, p_w: float) -> np.ndarray:
    """Undeployed centreline of eq. 5: ``x_i = c_i + weave_shift * t_i`` (mm), exactly as written."""
    kw = dict(phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    w = weave_shift(f, phase=phase, A_w=A_w, W_w=W_w, p_w=p_w)
    return base_centerline(f, **kw) + w[..., None] * unit_tangent(f, **kw)


# --------------------------------------------------------------------------
# The braid's own treatments: pole tapers and the over/under offset
# --------------------------------------------------------------------------

def smoothstep(x: npt.ArrayLike) -> np.ndarray:
    """C2 ramp: 0 for x <= 0, 1 for x >= 1, ``10x^3 - 15x^4 + 6x^5`` between."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def distal_taper(f: npt.ArrayLike, *, distal_half_angle: float) -> np.ndarray:
    """1 outside the distal pole zone, a C2 fade to 0 at the distal pole (``theta = pi``)."""
    return smoothstep((math.pi - polar_angle(f)) / distal_half_angle)


def pole_taper(f: npt.ArrayLike, *, proximal_half_angle: float, distal_half_angle: float) -> np.ndarray:
    """1 outside both pole zones, a C2 fade to 0 at each pole."""
    th = polar_angle(f)
    return smoothstep(th / proximal_half_angle) * smoothstep((math.pi - th) / distal_half_angle)


def surface_normal(f: npt.ArrayLike, *, phase: npt.ArrayLike, R: float, A_r: float, W_r: float,
                   p_r: float) -> np.ndarray:
    """Outward unit normal, at ``c_i(f)``, of the surface of revolution that a leg lies on.

    Each leg of eq. 3 lies on ``X(theta, psi) = r u(theta, psi)`` with ``r``
    a function of ``theta`` along the leg; the normal is
    ``(r |theta'| u - sign(theta') r' e_theta) / norm``. At the distal pole
    (``theta' = 0``) the limit from ``f > 1/2`` is returned.
    """
    f = np.asarray(f, dtype=float)
    f = np.where(np.abs(f - 0.5) < 1e-9, 0.5 + 1e-7, f)
    r, dr, dth, u, e_th, _ = _spherical_frame(f, phase=phase, R=R, A_r=A_r, W_r=W_r, p_r=p_r)
    n = (r * np.abs(dth))[..., None] * u - (np.sign(dth) * dr)[..., None] * e_th
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def over_under_profile(g: npt.ArrayLike, *, wires_per_layer: int, plateau: float) -> np.ndarray:
    """Alternating unit profile of the over/under weave at base parameter ``g``.

    Crossings of a layer lie at ``g = k / (2N)``; the profile is ``(-1)^k``
    on a plateau of ``plateau`` crossing intervals on either side of crossing
    ``k`` and changes linearly in between (a trapezoidal wave, exactly
    represented by a polyline with nodes at the crossings and the plateau
    ends). ``plateau`` in (0, 1/2).
    """
    u = 2.0 * wires_per_layer * np.asarray(g, dtype=float)
    k = np.floor(u)
    v = u - k
    ramp = np.clip((0.5 - v) / (0.5 - plateau), -1.0, 1.0)
    return np.where(np.mod(k, 2.0) == 0.0, 1.0, -1.0) * ramp


def over_under_offset(g: npt.ArrayLike, *, wires_per_layer: int, amplitude: float, plateau: float,
                      proximal_half_angle: float, distal_half_angle: float) -> np.ndarray:
    """Signed over/under offset along the surface normal at base parameter ``g`` (mm).

    ``amplitude * sign(1/2 - g) * pole_taper(g) * over_under_profile(g)``.
    Within a layer the outbound leg of wire ``i`` meets the return leg of
    wire ``j`` at ``g = m / (2N)`` and ``g' = 1 - m / (2N)``; the offsets there
    are ``+-amplitude`` with opposite signs for the two wires, and the sign
    alternates from one crossing to the next along every wire (a plain
    one-over-one-under weave). Outside the pole zones crossing centrelines are
    thus ``2 amplitude`` apart along the surface normal; the offset fades to
    zero at both poles.
    """
    g = np.asarray(g, dtype=float)
    taper = pole_taper(g, proximal_half_angle=proximal_half_angle, distal_half_angle=distal_half_angle)
    return (amplitude * np.sign(0.5 - g) * taper
            * over_under_profile(g, wires_per_layer=wires_per_layer, plateau=plateau))


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------

def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class BraidParameters:
    """Parameters of the undeployed braid (mm, rad unless the name says otherwise).

    The paper fixes the device diameter (7.0 mm) and the architecture
    (2 x 72 wires); every other default is a documented choice
    (``docs/braid.md``): the paper gives no values for R, A_r, W_r, p_r, A_w,
    W_w, p_w or the wire diameter.

    Attributes:
        wires_per_layer: N, wires in each layer (paper: 72).
        layers: Number of layers (paper: 2); layer 0 is the outer one.
        device_diameter_mm: Diameter of the cylinder about the axis that just
            encloses the outer layer's wire surfaces (paper: 7.0 mm). Sets R
            of the outer layer.
        wire_diameter_mm: Wire diameter d (choice: 0.03 mm).
        layer_gap_mm: Smallest surface-to-surface gap, along the surface
            normal, between the wire bands of neighbouring layers; sets the
            difference of R between layers.
        layer_phase_offsets_rad: Phase offset of each layer; wire k of layer l
            has ``phi = offset_l + 2 pi k / N``. ``None``: ``2 pi l / (L N)``
            (for two layers the inner wires sit half-way between the outer ones).
        radial_amplitude_ratio: ``A_r / R`` with R of the outer layer; A_r (mm)
            is shared by all layers so that the layers stay parallel.
        radial_frequency: W_r of eq. 2.
        radial_exponent: p_r of eq. 2.
        weave_amplitude_mm: A_w of eq. 5.
        weave_frequency: W_w of eq. 5.
        weave_exponent: p_w of eq. 5.
        over_under: Apply the over/under offset (needed for contact).
        over_under_amplitude_mm: a; ``None``: ``0.75 d``. At least d/2 so that
            crossing centrelines are at least d apart.
        over_under_plateau: Plateau half-width of the over/under profile, in
            crossing intervals, in (0, 1/2).
        proximal_zone_half_angle_deg, distal_zone_half_angle_deg: Half angles
            (seen from the device centre) of the cones about the axis that
            form the pole zones: contact exclusion zones, left out of the
            clearance checks; the over/under offset fades out inside them.
        placement: ``"crossings"``: nodes on every crossing outside the
            distal pole zone, ``elements_per_crossing`` elements between
            successive crossings, and nodes at the plateau ends where the
            crossing angle is too shallow for a chord to keep the clearance;
            ``"uniform"``: nodes evenly in arc length. ``None``: ``"uniform"``
            if ``elements_per_wire`` or ``target_element_length_mm`` is given,
            else ``"crossings"``.
        elements_per_crossing: Equal subdivisions of every crossing interval.
        plateau_nodes: Where to add nodes at the two plateau ends of a
            crossing interval (``"crossings"``): ``"shallow"`` where the chord
            model predicts a crossing distance below ``(1 + clearance_margin) d``,
            ``"all"`` in every interval outside the pole zones, ``"none"``.
        clearance_margin: See ``plateau_nodes``.
        elements_per_wire: Elements per wire (``"uniform"``), at least 4 N.
        target_element_length_mm: Element length (``"uniform"``).
        pole_element_length_mm: Element length inside the distal pole zone
            (``"crossings"``), where crossings crowd towards the pole.
        max_element_length_mm: Crossing intervals whose base-curve length
            exceeds this are split into equal parts no longer than it
            (``"crossings"``; matters for small N).
    """

    wires_per_layer: int = 72
    layers: int = 2
    device_diameter_mm: float = 7.0
    wire_diameter_mm: float = 0.03
    layer_gap_mm: float = 0.015
    layer_phase_offsets_rad: tuple[float, ...] | None = None
    radial_amplitude_ratio: float = 0.25
    radial_frequency: float = 1.5
    radial_exponent: float = 1.0
    weave_amplitude_mm: float = 0.03
    weave_frequency: float = 3.0
    weave_exponent: float = 2.0
    over_under: bool = True
    over_under_amplitude_mm: float | None = None
    over_under_plateau: float = 0.25
    proximal_zone_half_angle_deg: float = 15.0
    distal_zone_half_angle_deg: float = 20.0
    placement: str | None = None
    elements_per_crossing: int = 1
    plateau_nodes: str = "shallow"
    clearance_margin: float = 0.1
    elements_per_wire: int | None = None
    target_element_length_mm: float | None = None
    pole_element_length_mm: float = 0.1
    max_element_length_mm: float = 0.3
    _outer_radius: float = field(init=False, repr=False, compare=False, default=0.0)
    _layer_spacing: float = field(init=False, repr=False, compare=False, default=0.0)

    # -- derived quantities -------------------------------------------------
    @property
    def n_wires(self) -> int:
        """Total number of wires."""
        return self.wires_per_layer * self.layers

    @property
    def node_placement(self) -> str:
        """The effective placement (``"crossings"`` or ``"uniform"``)."""
        if self.placement is not None:
            return self.placement
        uniform = self.elements_per_wire is not None or self.target_element_length_mm is not None
        return "uniform" if uniform else "crossings"

    @property
    def over_under_amplitude(self) -> float:
        """Effective over/under amplitude a (mm); 0 when the offset is off."""
        if not self.over_under:
            return 0.0
        if self.over_under_amplitude_mm is None:
            return DEFAULT_OVER_UNDER_RATIO * self.wire_diameter_mm
        return float(self.over_under_amplitude_mm)

    @property
    def layer_spacing_mm(self) -> float:
        """Difference of R between neighbouring layers (mm)."""
        return self._layer_spacing

    @property
    def radii_mm(self) -> tuple[float, ...]:
        """R of each layer (outer first), mm."""
        return tuple(self._outer_radius - l * self._layer_spacing for l in range(self.layers))

    @property
    def radial_amplitude_mm(self) -> float:
        """A_r of eq. 2 (mm), shared by all layers."""
        return self.radial_amplitude_ratio * self._outer_radius

    @property
    def phase_offsets(self) -> tuple[float, ...]:
        """Phase offset of each layer (rad)."""
        if self.layer_phase_offsets_rad is None:
            return tuple(TWO_PI * l / (self.layers * self.wires_per_layer) for l in range(self.layers))
        return tuple(float(p) for p in self.layer_phase_offsets_rad)

    @property
    def zones(self) -> dict[str, float]:
        """Pole-zone half angles (rad) as keyword arguments of the tapers."""
        return dict(proximal_half_angle=math.radians(self.proximal_zone_half_angle_deg),
                    distal_half_angle=math.radians(self.distal_zone_half_angle_deg))

    def wire_phase(self, wire: npt.ArrayLike) -> np.ndarray:
        """phi_i of global wire index/indices ``wire``."""
        layer, k = np.divmod(np.asarray(wire), self.wires_per_layer)
        return np.asarray(self.phase_offsets)[layer] + TWO_PI * k / self.wires_per_layer

    def law(self, layer: int) -> dict[str, float]:
        """Keyword arguments of the radial law of ``layer`` (R, A_r, W_r, p_r)."""
        return dict(R=self.radii_mm[layer], A_r=self.radial_amplitude_mm,
                    W_r=float(self.radial_frequency), p_r=float(self.radial_exponent))

    def weave(self) -> dict[str, float]:
        """Keyword arguments of the weave term (A_w, W_w, p_w)."""
        return dict(A_w=float(self.weave_amplitude_mm), W_w=float(self.weave_frequency),
                    p_w=float(self.weave_exponent))

    def as_dict(self) -> dict[str, Any]:
        """Fields plus the derived values (for JSON output)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        d.update(
            node_placement=self.node_placement,
            layer_radii_mm=list(self.radii_mm),
            radial_amplitude_mm=self.radial_amplitude_mm,
            over_under_amplitude_effective_mm=self.over_under_amplitude,
            layer_spacing_mm=self.layer_spacing_mm,
            layer_phase_offsets_effective_rad=list(self.phase_offsets),
            axis=AXIS.tolist(),
        )
        return d

    # -- validation ---------------------------------------------------------
    def __post_init__(self) -> None:
        def bad(name: str, valid: str, value) -> InputError:
            return InputError(f"{name} must be {valid}, got {value!r}")

        for name, lo, hi in (("wires_per_layer", 2, 2000), ("layers", 1, 16), ("elements_per_crossing", 1, 64)):
            v = getattr(self, name)
            if not _is_int(v) or not lo <= v <= hi:
                raise bad(name, f"an integer in [{lo}, {hi}]", v)
        for name in ("device_diameter_mm", "wire_diameter_mm", "radial_exponent", "weave_exponent",
                     "pole_element_length_mm", "max_element_length_mm"):
            v = getattr(self, name)
            if not _finite(v) or float(v) <= 0.0:
                raise bad(name, "a positive number", v)
        for name in ("layer_gap_mm", "weave_amplitude_mm", "radial_frequency", "weave_frequency",
                     "clearance_margin"):
            v = getattr(self, name)
            if not _finite(v) or float(v) < 0.0:
                raise bad(name, "a number >= 0", v)
        if not _finite(self.radial_amplitude_ratio) or not -0.9 < self.radial_amplitude_ratio < 0.9:
            raise bad("radial_amplitude_ratio", "in (-0.9, 0.9) (A_r / R)", self.radial_amplitude_ratio)
        if not _finite(self.over_under_plateau) or not 0.0 < self.over_under_plateau < 0.5:
            raise bad("over_under_plateau", "in (0, 0.5) crossing intervals", self.over_under_plateau)
        for name in ("proximal_zone_half_angle_deg", "distal_zone_half_angle_deg"):
            v = getattr(self, name)
            if not _finite(v) or not 0.0 < float(v) <= 60.0:
                raise bad(name, "in (0, 60] degrees", v)
        d = float(self.wire_diameter_mm)
        if d >= 0.05 * self.device_diameter_mm:
            raise bad("wire_diameter_mm", f"< 5% of the device diameter ({0.05 * self.device_diameter_mm:g} mm)", d)
        if not isinstance(self.over_under, (bool, np.bool_)):
            raise bad("over_under", "True or False", self.over_under)
        if self.over_under_amplitude_mm is not None:
            a = self.over_under_amplitude_mm
            if not _finite(a) or not 0.5 * d <= float(a) <= 5.0 * d:
                raise bad("over_under_amplitude_mm",
                          f"in [d/2, 5 d] = [{0.5 * d:g}, {5 * d:g}] mm (crossing centrelines at least one "
                          "wire diameter apart)", a)
        if self.layer_phase_offsets_rad is not None:
            ph = self.layer_phase_offsets_rad
            if (not isinstance(ph, (tuple, list)) or len(ph) != self.layers
                    or not all(_finite(p) for p in ph)):
                raise bad("layer_phase_offsets_rad", f"None or {self.layers} finite numbers (one per layer)", ph)
            object.__setattr__(self, "layer_phase_offsets_rad", tuple(float(p) for p in ph))
        if self.plateau_nodes not in PLATEAU_NODES:
            raise bad("plateau_nodes", f"one of {PLATEAU_NODES}", self.plateau_nodes)
        if self.placement is not None and self.placement not in PLACEMENTS:
            raise bad("placement", f"None or one of {PLACEMENTS}", self.placement)
        sizing = [n for n in ("elements_per_wire", "target_element_length_mm") if getattr(self, n) is not None]
        if len(sizing) == 2:
            raise InputError("give elements_per_wire or target_element_length_mm, not both")
        if sizing and self.node_placement == "crossings":
            raise InputError(f"{sizing[0]} sets a uniform placement: leave placement as None or 'uniform'")
        self._solve_radii()
        self._check_layers_fit()
        self._check_weave_monotone()
        self._check_uniform_resolution()

    def _profile(self, R: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Meridian samples of a layer with outer-layer shape and radius R:
        f, centreline, surface normal and the over/under taper.
        """
        f = np.linspace(1e-6, 0.5 - 1e-6, 4001)
        law = dict(R=R, A_r=self.radial_amplitude_ratio * (self._outer_radius or R),
                   W_r=float(self.radial_frequency), p_r=float(self.radial_exponent))
        c = base_centerline(f, phase=0.0, **law)
        n = surface_normal(f, phase=0.0, **law)
        taper = pole_taper(f, **self.zones)
        return f, c, n, taper

    def _solve_radii(self) -> None:
        """R of the outer layer from the device diameter; the layer spacing from the gap."""
        a = self.over_under_amplitude
        half = 0.5 * (self.device_diameter_mm - self.wire_diameter_mm)

        def envelope(R: float) -> float:  # increasing in R
            _, c, n, taper = self._profile(R)
            p = c + (a * taper)[:, None] * n
            return float(np.max(np.hypot(p[:, 0], p[:, 2])))

        object.__setattr__(self, "_outer_radius", 0.0)
        lo, hi = 0.0, 4.0 * half
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if envelope(mid) < half else (lo, mid)
        object.__setattr__(self, "_outer_radius", 0.5 * (lo + hi))
        # radial spacing such that the gap along the surface normal is >= layer_gap everywhere
        spacing = 0.0
        for layer in range(self.layers):
            R = self._outer_radius - layer * spacing
            if R <= 0:
                break
            _, c, n, taper = self._profile(R)
            cos_rn = np.einsum("ij,ij->i", c / np.linalg.norm(c, axis=1, keepdims=True), n)
            need = (self.layer_gap_mm + self.wire_diameter_mm + 2.0 * a * taper) / np.clip(cos_rn, 1e-3, None)
            spacing = max(spacing, float(np.max(need)))
        object.__setattr__(self, "_layer_spacing", spacing)

    def _check_layers_fit(self) -> None:
        rmin = self.radii_mm[-1] - abs(self.radial_amplitude_mm)
        need = 0.25 * self._outer_radius
        if rmin < need:
            per = self.layer_spacing_mm
            lmax = max(1, int((self._outer_radius - abs(self.radial_amplitude_mm) - need) // per) + 1)
            raise InputError(
                f"layers must be in [1, {lmax}] for this device (the innermost layer would come within "
                f"{rmin:.3g} mm of the centre); or reduce layer_gap_mm / wire_diameter_mm")

    def _check_weave_monotone(self) -> None:
        """The weave shift must not fold a wire back: |dg/df - 1| < 1/2."""
        if self.weave_amplitude_mm == 0.0:
            return
        f = np.linspace(1e-4, 1.0 - 1e-4, 20001)
        worst = 0.0
        for layer in range(self.layers):
            for phase in (self.phase_offsets[layer], self.phase_offsets[layer] + math.pi / 2):
                g = _reparametrization(f, phase=phase, law=self.law(layer), weave=self.weave(), zones=self.zones)
                worst = max(worst, float(np.max(np.abs(np.gradient(g, f) - 1.0))))
        if worst >= 0.5:
            lim = 0.5 * self.weave_amplitude_mm / worst
            raise InputError(
                f"weave_amplitude_mm must be < {lim:.3g} mm with weave_frequency={self.weave_frequency:g}: "
                f"larger tangential shifts fold the wire back on itself (got {self.weave_amplitude_mm:g})")

    def _check_uniform_resolution(self) -> None:
        if self.node_placement != "uniform":
            return
        n_min = 4 * self.wires_per_layer
        if self.elements_per_wire is None and self.target_element_length_mm is None:
            raise InputError("placement 'uniform' needs elements_per_wire or target_element_length_mm")
        if self.elements_per_wire is not None:
            v = self.elements_per_wire
            if not _is_int(v) or not n_min <= v <= 200000:
                raise InputError(
                    f"elements_per_wire must be an integer in [{n_min}, 200000] (4 x wires_per_layer: two "
                    f"elements per crossing interval to resolve the over/under weave), got {v!r}")
        else:
            v = self.target_element_length_mm
            if not _finite(v) or float(v) <= 0.0:
                raise InputError(f"target_element_length_mm must be a positive number, got {v!r}")
            hi = _wire_length_estimate(self) / n_min
            if float(v) > hi:
                raise InputError(
                    f"target_element_length_mm must be in (0, {hi:.4g}] mm for {self.wires_per_layer} wires per "
                    f"layer (two elements per crossing interval to resolve the weave), got {v!r}")


def _wire_length_estimate(params: BraidParameters) -> float:
    """Length of the innermost layer's base curve (mm), the shortest wire."""
    f = np.linspace(0.0, 1.0, 20001)
    c = base_centerline(f, phase=0.0, **params.law(params.layers - 1))
    return float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))


def _reparametrization(f, *, phase, law, weave, zones):
    """``g(f) = f + taper * shift / |dc/df|``: the base-curve parameter at which
    the (tapered) eq. 5 point ``x_i(f)`` lies, to first order in the shift.
    """
    f = np.asarray(f, dtype=float)
    w = distal_taper(f, distal_half_angle=zones["distal_half_angle"]) * weave_shift(f, phase=phase, **weave)
    speed = np.linalg.norm(base_centerline_derivative(f, phase=phase, **law), axis=-1)
    return f + np.where(w != 0.0, w / np.where(speed > 0.0, speed, 1.0), 0.0)


# --------------------------------------------------------------------------
# Wire points: eq. 5 with the distal taper, plus the over/under offset
# --------------------------------------------------------------------------

def wire_points(f: npt.ArrayLike, *, params: BraidParameters, wire: npt.ArrayLike) -> np.ndarray:
    """Points of the braid's wire(s) at parameters ``f`` (mm), shape ``(..., 3)``.

    ``X = c + distal_taper * shift * t + o(g) n(g)``: eq. 5 with the
    tangential shift faded to zero inside the distal pole zone, plus the
    over/under offset ``o`` along the surface normal ``n``, both evaluated at
    the base-curve parameter ``g(f)`` of the point so that the offset's
    extrema stay on the geometric crossings whatever the weave shift.
    ``wire``: global wire index, or an integer array broadcastable against
    ``f`` with all wires in one layer.
    """
    wire = np.asarray(wire)
    layers = np.unique(wire // params.wires_per_layer)
    if layers.size != 1:
        raise ValueError("wire_points: all wires of one call must be in one layer")
    law = params.law(int(layers[0]))
    phase = params.wire_phase(wire)
    f = np.asarray(f, dtype=float)
    zones = params.zones
    c = base_centerline(f, phase=phase, **law)
    w = distal_taper(f, distal_half_angle=zones["distal_half_angle"]) * weave_shift(f, phase=phase, **params.weave())
    x = c
    if np.any(w != 0.0):
        t = unit_tangent(np.where(w != 0.0, f, 0.25), phase=phase, **law)
        x = c + np.where((w != 0.0)[..., None], w[..., None] * t, 0.0)
    a = params.over_under_amplitude
    if a == 0.0:
        return x
    g = _reparametrization(f, phase=phase, law=law, weave=params.weave(), zones=zones)
    o = over_under_offset(g, wires_per_layer=params.wires_per_layer, amplitude=a,
                          plateau=params.over_under_plateau, **zones)
    return x + o[..., None] * surface_normal(g, phase=phase, **law)


def _solve_base_parameter(g_target, *, phase, law, weave, zones, iterations: int = 60):
    """F with ``g(f) = g_target`` (fixed point; |dg/df - 1| < 1/2 is validated)."""
    g_target = np.asarray(g_target, dtype=float)
    f = g_target.copy()
    for _ in range(iterations):
        f_new = f - (_reparametrization(f, phase=phase, law=law, weave=weave, zones=zones) - g_target)
        done = np.max(np.abs(f_new - f), initial=0.0) < 1e-15
        f = f_new
        if done:
            break
    return np.clip(f, 0.0, 1.0)


def crossing_intervals(params: BraidParameters, layer: int = 0) -> dict[str, np.ndarray]:
    """Geometry of the crossing intervals of one leg of ``layer`` (base curve).

    Crossings lie at ``g_k = k / (2N)``; interval ``k`` runs from ``g_k`` to
    ``g_(k+1)``. Returns arrays over the intervals: ``g0``, ``g1``, the arc
    length ``ds``, the polar angles ``theta0``/``theta1`` of the ends, the
    acute crossing angle ``gamma`` (smaller of the two ends), the chord-model
    crossing distance ``chord_distance`` (both wires with nodes only at the
    crossings: ``2 a c / sqrt(16 a^2 + c^2)``, ``c = ds |t_i - t_j|``) and
    whether the interval needs plateau nodes (``refine``).
    """
    N = params.wires_per_layer
    law = params.law(layer)
    k = np.arange(N)
    g0, g1 = k / (2.0 * N), (k + 1) / (2.0 * N)
    q = np.linspace(0.0, 1.0, 9)
    gg = g0[:, None] + (g1 - g0)[:, None] * q
    speed = np.linalg.norm(base_centerline_derivative(gg, phase=0.0, **law), axis=-1)
    ds = np.trapezoid(speed, gg, axis=1)

    def acute(g):
        t = unit_tangent(g, phase=0.0, **law)
        ps = azimuth(g, phase=0.0)
        e_ps = np.stack([-np.sin(ps), np.zeros_like(ps), np.cos(ps)], axis=-1)
        ap2 = np.clip(np.einsum("ij,ij->i", t, e_ps) ** 2, 0.0, 1.0)
        return np.arccos(np.clip(np.abs(2.0 * ap2 - 1.0), -1.0, 1.0))  # acute angle between mirrored legs

    gamma = np.minimum(acute(g0), acute(g1))
    c = ds * 2.0 * np.sin(0.5 * gamma)
    a = params.over_under_amplitude
    chord = np.where(a > 0, 2.0 * a * c / np.sqrt(16.0 * a * a + c * c + 1e-300), 0.0)
    th0, th1 = polar_angle(g0), polar_angle(g1)
    z = params.zones
    outside = (th1 > z["proximal_half_angle"]) & (th0 < math.pi - z["distal_half_angle"])
    refine = outside & (a > 0)
    if params.plateau_nodes == "shallow":
        refine &= chord < (1.0 + params.clearance_margin) * params.wire_diameter_mm
    elif params.plateau_nodes == "none":
        refine &= False
    return dict(g0=g0, g1=g1, ds=ds, theta0=th0, theta1=th1, gamma=gamma, chord_distance=chord, refine=refine)


# --------------------------------------------------------------------------
# Rigid transforms (placing the device)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class RigidTransform:
    """``x -> rotation @ x + translation`` (rotation proper orthogonal; mm)."""

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=float).reshape(3, 3)
        t = np.asarray(self.translation, dtype=float).reshape(3)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError("rotation must be a proper orthogonal 3x3 matrix")
        if not np.all(np.isfinite(t)):
            raise InputError("translation must be finite")
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def about_axis(cls, axis, angle_rad: float, *, centre=(0.0, 0.0, 0.0)) -> RigidTransform:
        """Rotation by ``angle_rad`` (right-handed) about the line through ``centre`` along ``axis``."""
        k = np.asarray(axis, dtype=float)
        nk = float(np.linalg.norm(k))
        if not nk > 0:
            raise InputError("rotation axis must be a non-zero vector")
        k = k / nk
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        R = np.eye(3) + math.sin(angle_rad) * K + (1.0 - math.cos(angle_rad)) * K @ K
        c = np.asarray(centre, dtype=float)
        return cls(R, c - R @ c)

    @classmethod
    def aligning(cls, source, target, *, translation=(0.0, 0.0, 0.0)) -> RigidTransform:
        """The shortest rotation taking direction ``source`` to ``target``, then ``translation``."""
        a = np.asarray(source, dtype=float)
        b = np.asarray(target, dtype=float)
        if not (np.linalg.norm(a) > 0 and np.linalg.norm(b) > 0):
            raise InputError("aligning: directions must be non-zero vectors")
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        v, c = np.cross(a, b), float(np.dot(a, b))
        if np.linalg.norm(v) < 1e-12:
            if c > 0:
                R = np.eye(3)
            else:  # opposite directions: half turn about any axis normal to a
                p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
                R = cls.about_axis(p, math.pi).rotation
        else:
            R = cls.about_axis(v, math.atan2(float(np.linalg.norm(v)), c)).rotation
        return cls(R, np.asarray(translation, dtype=float))

    def then(self, other: RigidTransform) -> RigidTransform:
        """The transform that applies ``self`` first, then ``other``."""
        return RigidTransform(other.rotation @ self.rotation, other.rotation @ self.translation + other.translation)

    def apply(self, points) -> np.ndarray:
        """Transform points, shape ``(..., 3)``."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def apply_vectors(self, vectors) -> np.ndarray:
        """Rotate direction vectors (no translation), shape ``(..., 3)``."""
        return np.asarray(vectors, dtype=float) @ self.rotation.T


# --------------------------------------------------------------------------
# The discretized braid (numpy, one process)
# --------------------------------------------------------------------------

@dataclass
class BraidGeometry:
    """The discretized braid as flat arrays (one process, numpy only).

    Vertices are numbered wire by wire in the direction of increasing ``f``:
    wire ``w`` owns vertices ``vertex_offsets[w] .. vertex_offsets[w+1]-1``
    and its cells join consecutive vertices. Every wire has its own end
    vertices: the hub ends of different wires coincide in space but are
    distinct vertices, so each wire is a separate connected component.

    Attributes:
        params: The parameters.
        x: Vertex coordinates ``(n_vertices, 3)``, mm.
        f: Wire parameter of each vertex.
        wire: Wire index of each vertex.
        tangent: Unit tangent of the wire curve at each vertex (direction of
            increasing f; central difference, so the bisector at a kink; at
            the distal-pole cusp the limit from f > 1/2).
        normal: Reference normal at each vertex: the outward normal of the
            layer surface, made orthogonal to ``tangent`` and normalized.
        offset: Signed over/under offset of each vertex along the surface
            normal (mm; + outward).
        vertex_tag: 0, :data:`HUB` (the two ends of every wire),
            :data:`PROXIMAL_POLE` or :data:`DISTAL_POLE` (other vertices inside
            the pole zones).
        cells: ``(n_cells, 2)`` vertex indices, the first at smaller f.
        cell_wire: Wire index of each cell.
        midpoint_x, midpoint_f: Point of the wire curve at each cell's
            arc-length midpoint (the nodes of a P2 geometry).
        curve_length: Length of each wire's curve (dense sampling), mm.
        vertex_offsets: First vertex of each wire, plus the total.
        centre, axis: Device centre and unit axis (distal -> proximal).
        proximal_pole, distal_pole: ``(layers, 3)`` pole points of each layer.
    """

    params: BraidParameters
    x: np.ndarray
    f: np.ndarray
    wire: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    vertex_tag: np.ndarray
    cells: np.ndarray
    cell_wire: np.ndarray
    midpoint_x: np.ndarray
    midpoint_f: np.ndarray
    curve_length: np.ndarray
    vertex_offsets: np.ndarray
    centre: np.ndarray
    axis: np.ndarray
    proximal_pole: np.ndarray
    distal_pole: np.ndarray

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.x.shape[0])

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return int(self.cells.shape[0])

    @property
    def cell_layer(self) -> np.ndarray:
        """Layer index of each cell."""
        return self.cell_wire // self.params.wires_per_layer

    @property
    def vertex_layer(self) -> np.ndarray:
        """Layer index of each vertex."""
        return self.wire // self.params.wires_per_layer

    def polar_angle_of_points(self, points) -> np.ndarray:
        """Angle (rad) between ``points - centre`` and the axis (0 towards the proximal pole)."""
        v = np.asarray(points, dtype=float) - self.centre
        cosang = (v @ self.axis) / np.linalg.norm(v, axis=-1)
        return np.arccos(np.clip(cosang, -1.0, 1.0))

    def transformed(self, transform: RigidTransform) -> BraidGeometry:
        """A copy moved rigidly by ``transform`` (points, directions, centre, axis, poles)."""
        T = transform
        return dataclasses.replace(
            self, x=T.apply(self.x), tangent=T.apply_vectors(self.tangent), normal=T.apply_vectors(self.normal),
            midpoint_x=T.apply(self.midpoint_x), centre=T.apply(self.centre), axis=T.apply_vectors(self.axis),
            proximal_pole=T.apply(self.proximal_pole), distal_pole=T.apply(self.distal_pole))


def _tables(params: BraidParameters, wires: np.ndarray, f0: float, f1: float, n: int):
    """Dense samples of several wires (one layer) on [f0, f1]: f ``(n,)`` and
    cumulative arc length ``(n_wires, n)``.
    """
    fs = np.linspace(f0, f1, n)
    xs = wire_points(fs[None, :], params=params, wire=wires[:, None])
    seg = np.linalg.norm(np.diff(xs, axis=1), axis=2)
    return fs, np.concatenate([np.zeros((wires.size, 1)), np.cumsum(seg, axis=1)], axis=1)


def _crossing_breakpoints(params: BraidParameters, layer: int) -> np.ndarray:
    """Base parameters g of the outbound-leg nodes up to the distal pole zone."""
    N = params.wires_per_layer
    m = params.elements_per_crossing
    info = crossing_intervals(params, layer)
    g_b = math.asin(1.0 - params.zones["distal_half_angle"] / math.pi) / math.pi
    # one crossing interval into the zone, so that the last crossing outside it
    # has crossing-aligned nodes on both sides
    K = min(N - 1, int(math.floor(2 * N * g_b + 1e-12)) + 1)
    xi = params.over_under_plateau
    pts = []
    for k in range(K):
        n_sub = max(m, int(math.ceil(info["ds"][k] / params.max_element_length_mm)))
        v = set(np.arange(n_sub) / n_sub)
        if info["refine"][k]:
            v |= {xi, 1.0 - xi}
        pts.extend((k + np.array(sorted(v))) / (2.0 * N))
    pts.append(K / (2.0 * N))
    return np.array(pts)


def _wire_parameters(params: BraidParameters, layer: int, tables) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Vertex parameters (increasing from 0 to 1, with 1/2) and cell-midpoint
    parameters (arc-length midpoints) of every wire of ``layer``.
    """
    N = params.wires_per_layer
    wires = layer * N + np.arange(N)
    (fa, sa), (fb, sb) = tables
    zones = params.zones
    law = params.law(layer)
    out = []
    if params.node_placement == "crossings":
        g_out = _crossing_breakpoints(params, layer)
    for w, wire in enumerate(wires):
        phase = float(params.wire_phase(wire))
        if params.node_placement == "uniform":
            length = sa[w, -1] + sb[w, -1]
            n = params.elements_per_wire or max(4 * N, int(math.ceil(length / params.target_element_length_mm)))
            n_out = n // 2
            halves = [np.interp(np.linspace(0.0, sa[w, -1], n_out + 1), sa[w], fa),
                      np.interp(np.linspace(0.0, sb[w, -1], n - n_out + 1), sb[w], fb)]
        else:
            kw = dict(phase=phase, law=law, weave=params.weave(), zones=zones)
            f_out = _solve_base_parameter(g_out, **kw)
            f_ret = _solve_base_parameter(1.0 - g_out[::-1], **kw)
            f_out[0], f_ret[-1] = 0.0, 1.0
            # distal zone: even in arc length between the last crossing node and the pole
            s_edge = float(np.interp(f_out[-1], fa, sa[w]))
            n_z = max(1, int(math.ceil((sa[w, -1] - s_edge) / params.pole_element_length_mm)))
            zone_out = np.interp(np.linspace(s_edge, sa[w, -1], n_z + 1), sa[w], fa)
            s_edge = float(np.interp(f_ret[0], fb, sb[w]))
            n_z = max(1, int(math.ceil(s_edge / params.pole_element_length_mm)))
            zone_ret = np.interp(np.linspace(0.0, s_edge, n_z + 1), sb[w], fb)
            halves = [np.concatenate([f_out[:-1], zone_out]), np.concatenate([zone_ret, f_ret[1:]])]
        halves[0][-1] = 0.5
        halves[1][0] = 0.5
        fv = np.concatenate([halves[0], halves[1][1:]])
        f_all = np.concatenate([fa, fb[1:]])
        s_all = np.concatenate([sa[w], sa[w, -1] + sb[w, 1:]])
        sv = np.interp(fv, f_all, s_all)
        fm = np.interp(0.5 * (sv[:-1] + sv[1:]), s_all, f_all)
        out.append((fv, fm, float(s_all[-1])))
    return out


def _curve_tangent(params: BraidParameters, wire: int, f: np.ndarray) -> np.ndarray:
    """Unit tangent of the wire curve (increasing f) by central differences;
    one-sided at the ends and, from f > 1/2, at the distal-pole cusp.
    """
    h = 1e-7
    cusp = np.abs(f - 0.5) < 1e-12
    fa = np.where(cusp, 0.5, np.clip(f - h, 0.0, 1.0))
    fb = np.where(cusp, 0.5 + 1e-5, np.clip(f + h, 0.0, 1.0))
    d = wire_points(fb, params=params, wire=wire) - wire_points(fa, params=params, wire=wire)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def braid_geometry(params: BraidParameters | None = None) -> BraidGeometry:
    """Discretize the braid (numpy, one process): vertices, cells, tags, normals."""
    params = params or BraidParameters()
    N = params.wires_per_layer
    zones = params.zones
    n_dense = max(2000, 30 * N)
    cols: dict[str, list] = {k: [] for k in ("x", "f", "wire", "t", "n", "off", "tag", "cells", "cwire", "mx", "mf",
                                             "len")}
    offsets = []
    start = 0
    for layer in range(params.layers):
        wires = layer * N + np.arange(N)
        tables = (_tables(params, wires, 0.0, 0.5, n_dense), _tables(params, wires, 0.5, 1.0, n_dense))
        law = params.law(layer)
        for wire, (fv, fm, length) in zip(wires, _wire_parameters(params, layer, tables)):
            phase = float(params.wire_phase(wire))
            xv = wire_points(fv, params=params, wire=wire)
            tv = _curve_tangent(params, wire, fv)
            g = _reparametrization(fv, phase=phase, law=law, weave=params.weave(), zones=zones)
            ns = surface_normal(g, phase=phase, **law)
            nv = ns - np.sum(ns * tv, axis=1, keepdims=True) * tv
            nv /= np.linalg.norm(nv, axis=1, keepdims=True)
            ov = over_under_offset(g, wires_per_layer=N, amplitude=params.over_under_amplitude,
                                   plateau=params.over_under_plateau, **zones)
            er = xv / np.linalg.norm(xv, axis=1, keepdims=True)
            th = np.arccos(np.clip(er @ AXIS, -1.0, 1.0))  # polar angle of the vertex (centre at 0)
            tag = np.zeros(fv.size, dtype=np.int32)
            tag[th < zones["proximal_half_angle"]] = PROXIMAL_POLE
            tag[th > math.pi - zones["distal_half_angle"]] = DISTAL_POLE
            tag[[0, -1]] = HUB
            n = fv.size
            idx = start + np.arange(n - 1, dtype=np.int64)
            for key, val in (("x", xv), ("f", fv), ("wire", np.full(n, wire, dtype=np.int32)), ("t", tv),
                             ("n", nv), ("off", ov), ("tag", tag), ("cells", np.stack([idx, idx + 1], axis=1)),
                             ("cwire", np.full(n - 1, wire, dtype=np.int32)),
                             ("mx", wire_points(fm, params=params, wire=wire)), ("mf", fm), ("len", [length])):
                cols[key].append(val)
            offsets.append(start)
            start += n
    offsets.append(start)
    laws = [params.law(l) for l in range(params.layers)]
    cat = {k: np.concatenate(v) for k, v in cols.items()}
    return BraidGeometry(
        params=params, x=cat["x"], f=cat["f"], wire=cat["wire"], tangent=cat["t"], normal=cat["n"],
        offset=cat["off"], vertex_tag=cat["tag"], cells=cat["cells"], cell_wire=cat["cwire"], midpoint_x=cat["mx"],
        midpoint_f=cat["mf"], curve_length=cat["len"], vertex_offsets=np.array(offsets, dtype=np.int64),
        centre=np.zeros(3), axis=AXIS.copy(),
        proximal_pole=np.array([[0.0, float(radius(0.0, **lw)), 0.0] for lw in laws]),
        distal_pole=np.array([[0.0, -float(radius(0.5, **lw)), 0.0] for lw in laws]))


def theoretical_crossings(params: BraidParameters) -> dict[str, int]:
    """Crossings per layer predicted by eqs. 1-3.

    The outbound leg of wire i meets the return leg of wire j != i once, at
    ``f = ((phi_j - phi_i) mod 2 pi) / (4 pi)``: ``N (N - 1)`` per layer. A
    crossing is inside a pole zone by the polar angle of its point.
    """
    N = params.wires_per_layer
    th = polar_angle(np.arange(1, N) / (2.0 * N))
    z = params.zones
    inside = int(np.sum((th < z["proximal_half_angle"]) | (th > math.pi - z["distal_half_angle"]))) * N
    return {"per_layer": N * (N - 1), "outside_pole_zones": N * (N - 1) - inside, "inside_pole_zones": inside}


# --------------------------------------------------------------------------
# The distributed dolfinx mesh
# --------------------------------------------------------------------------

@dataclass
class BraidMesh:
    """The braid as a distributed dolfinx 1D mesh embedded in 3D (gdim 3).

    Attributes:
        mesh: The mesh (interval cells; P1 or P2 coordinate element). Every
            cell's first vertex is at the smaller wire parameter f, so the
            cell tangent ``x1 - x0`` points along increasing f on every cell
            of a wire (except across the distal-pole cusp, where the wire
            turns back on itself).
        wire_tags: Cell tags, value = wire index (``layer * N + k``).
        layer_tags: Cell tags, value = layer (0 outer).
        vertex_tags: Vertex tags :data:`HUB`, :data:`PROXIMAL_POLE`,
            :data:`DISTAL_POLE` (untagged vertices are outside the zones).
        normals: P1 vector Function: the reference normal at each vertex
            (outward layer-surface normal made orthogonal to the wire tangent).
        tangents: P1 vector Function: the unit wire tangent at each vertex.
        params: The parameters.
        coordinate_degree: 1 or 2.
        diagnostics: The diagnostics summary (same on every rank).
        geometry: The numpy :class:`BraidGeometry` on rank 0, ``None`` elsewhere.
        centre, axis: Device centre and unit axis (distal -> proximal).
        proximal_pole, distal_pole: Pole points of each layer, ``(layers, 3)``.
    """

    mesh: Any
    wire_tags: Any
    layer_tags: Any
    vertex_tags: Any
    normals: Any
    tangents: Any
    params: BraidParameters
    coordinate_degree: int
    diagnostics: dict[str, Any]
    geometry: BraidGeometry | None
    centre: np.ndarray
    axis: np.ndarray
    proximal_pole: np.ndarray
    distal_pole: np.ndarray

    @property
    def comm(self):
        """The mesh communicator."""
        return self.mesh.comm

    def _owned_cell_lengths(self) -> tuple[np.ndarray, np.ndarray]:
        """Arc length of each owned cell (exact for the P1/P2 geometry) and its wire."""
        n_own = self.mesh.topology.index_map(1).size_local
        xg = self.mesh.geometry.x
        dm = self.mesh.geometry.dofmaps[0][:n_own]
        x0, x1 = xg[dm[:, 0]], xg[dm[:, 1]]
        if self.coordinate_degree == 1:
            L = np.linalg.norm(x1 - x0, axis=1)
        else:  # Gauss-Legendre on the quadratic map (dof order v0, v1, midpoint)
            xm = xg[dm[:, 2]]
            q, w = np.polynomial.legendre.leggauss(6)
            q, w = 0.5 * (q + 1.0), 0.5 * w
            L = np.zeros(n_own)
            for qi, wi in zip(q, w):
                dx = (4 * qi - 3) * x0 + (4 * qi - 1) * x1 + (4 - 8 * qi) * xm
                L += wi * np.linalg.norm(dx, axis=1)
        wires = self.wire_tags.values[np.argsort(self.wire_tags.indices)][:n_own]
        return L, wires

    def summary(self) -> dict[str, Any]:
        """The JSON summary (collective): counts and lengths from the
        distributed mesh, clearance and crossings from the diagnostics.
        """
        from mpi4py import MPI

        comm = self.comm
        L, wires = self._owned_cell_lengths()
        per_wire = comm.allreduce(np.bincount(wires, weights=L, minlength=self.params.n_wires), op=MPI.SUM)
        n_cells = self.mesh.topology.index_map(1).size_global
        lmin = comm.allreduce(float(L.min()) if L.size else math.inf, op=MPI.MIN)
        lmax = comm.allreduce(float(L.max()) if L.size else 0.0, op=MPI.MAX)
        total = float(per_wire.sum())
        diag = self.diagnostics
        return {
            "n_wires": self.params.n_wires,
            "n_cells": int(n_cells),
            "n_vertices": int(self.mesh.topology.index_map(0).size_global),
            "n_geometry_nodes": int(self.mesh.geometry.index_map().size_global),
            "coordinate_degree": self.coordinate_degree,
            "total_wire_length_mm": total,
            "wire_length_mm": total / self.params.n_wires,
            "wire_length_range_mm": [float(per_wire.min()), float(per_wire.max())],
            "element_length_mm": {"min": lmin, "mean": total / n_cells, "max": lmax},
            "min_clearance_mm": diag["min_clearance_mm"],
            "n_interpenetrating_crossings": diag["n_interpenetrating_crossings"],
            "crossings_per_layer": diag["crossings_per_layer"],
            "crossings_theory_per_layer": diag["crossings_theory_per_layer"],
            "diagnostics": diag,
            "axis": self.axis.tolist(),
            "centre_mm": self.centre.tolist(),
            "proximal_pole_mm": self.proximal_pole.tolist(),
            "distal_pole_mm": self.distal_pole.tolist(),
            "parameters": self.params.as_dict(),
            "n_processes": comm.size,
        }

    def transform(self, transform: RigidTransform) -> None:
        """Move the whole braid rigidly (collective, in place): mesh
        coordinates, normals, tangents, centre, axis, poles, rank-0 geometry.
        """
        T = transform
        x = self.mesh.geometry.x
        x[:] = T.apply(x)
        for fn in (self.normals, self.tangents):
            v = fn.x.array.reshape(-1, 3)
            v[:] = T.apply_vectors(v)
        self.centre, self.axis = T.apply(self.centre), T.apply_vectors(self.axis)
        self.proximal_pole, self.distal_pole = T.apply(self.proximal_pole), T.apply(self.distal_pole)
        if self.geometry is not None:
            self.geometry = self.geometry.transformed(T)


def _merge_hub_vertices(geom: BraidGeometry):
    """Vertex arrays with all :data:`HUB` vertices replaced by one (see ``merge_hub``).

    Returns ``(x, cells, tag, normal, tangent)``; the merged vertex takes the
    place of the first hub vertex, the other hub vertices are removed and
    the remaining vertices keep their order.
    """
    hub = np.flatnonzero(geom.vertex_tag == HUB)
    keep = np.ones(geom.n_vertices, dtype=bool)
    keep[hub[1:]] = False
    new_index = np.cumsum(keep) - 1
    new_index[hub] = new_index[hub[0]]
    x = geom.x[keep].copy()
    x[new_index[hub[0]]] = geom.proximal_pole.mean(axis=0)
    normal = geom.normal[keep].copy()
    normal[new_index[hub[0]]] = geom.axis
    return x, new_index[geom.cells], geom.vertex_tag[keep].copy(), normal, geom.tangent[keep].copy()


def build_braid_mesh(params: BraidParameters | None = None, *, comm, coordinate_degree: int = 1,
                     with_diagnostics: bool = True, merge_hub: bool = False) -> BraidMesh:
    """Build the braid mesh collectively on ``comm``.

    The geometry and the diagnostics are computed on rank 0 (numpy); the mesh
    is created from data on rank 0 and distributed by dolfinx's partitioner.

    Args:
        params: Braid parameters (default: the 7 mm, 2 x 72 device).
        comm: MPI communicator.
        coordinate_degree: 1 (straight cells) or 2 (curved cells whose
            midpoint lies on the wire curve at the arc-length midpoint).
        with_diagnostics: Compute crossings and clearance (rank 0).
        merge_hub: Join both ends of every wire of every layer in one shared
            mesh vertex (tag :data:`HUB`) at the mean of the layers' proximal
            pole points: the beams then form a rigid star joint (the marker
            band), and holding or releasing the hub is one condition on one
            vertex. The layers' hub points differ by the layer spacing
            (0.1 mm), so the first cell of each wire moves by half of it
            (stress-free: the mesh is the reference). The hub vertex's normal
            is the device axis (orthogonal to every wire leaving the pole).
            ``geometry`` keeps the unmerged vertices.
    """
    import basix.ufl
    import dolfinx.fem
    import dolfinx.mesh

    from contour_fenicsx.meshes.braid_diagnostics import braid_diagnostics

    if coordinate_degree not in (1, 2):
        raise InputError(f"coordinate_degree must be 1 or 2, got {coordinate_degree!r}")
    params = params or BraidParameters()
    geom = None
    payload = None
    if comm.rank == 0:
        geom = braid_geometry(params)
        diag = braid_diagnostics(geom, with_midpoints=coordinate_degree == 2).summary() if with_diagnostics else {}
        vx, vcells, vtag, vnormal, vtangent = geom.x, geom.cells, geom.vertex_tag, geom.normal, geom.tangent
        if merge_hub:
            vx, vcells, vtag, vnormal, vtangent = _merge_hub_vertices(geom)
        nv = len(vx)
        if coordinate_degree == 1:
            x, cells = vx, vcells
        else:
            x = np.concatenate([vx, geom.midpoint_x])
            cells = np.concatenate([vcells, nv + np.arange(geom.n_cells)[:, None]], axis=1)
        payload = dict(tag=vtag, normal=vnormal, tangent=vtangent, cwire=geom.cell_wire, cells=vcells, diag=diag,
                       nv=nv, centre=geom.centre, axis=geom.axis, prox=geom.proximal_pole, dist=geom.distal_pole)
    else:
        x = np.zeros((0, 3))
        cells = np.zeros((0, coordinate_degree + 1), dtype=np.int64)
    payload = comm.bcast(payload, root=0)
    element = basix.ufl.element("Lagrange", "interval", coordinate_degree, shape=(3,))
    links = 2 * params.n_wires if merge_hub else 2  # cells sharing one vertex (facet of a 1D mesh)
    msh = dolfinx.mesh.create_mesh(comm, np.asarray(cells, dtype=np.int64), element, np.asarray(x, dtype=float),
                                   max_facet_to_cell_links=links)

    im1 = msh.topology.index_map(1)
    n_cells_local = im1.size_local + im1.num_ghosts
    orig_cell = np.asarray(msh.topology.original_cell_index, dtype=np.int64)[:n_cells_local]
    c2v = msh.topology.connectivity(1, 0).array.reshape(-1, 2)[:n_cells_local]
    node_orig = np.asarray(msh.geometry.input_global_indices, dtype=np.int64)
    gdm = msh.geometry.dofmaps[0][:n_cells_local]
    v_orig0, v_orig1 = node_orig[gdm[:, 0]], node_orig[gdm[:, 1]]
    # cells keep their input vertex order: first vertex at the smaller f, same wire
    expected = payload["cells"][orig_cell]
    if not (np.array_equal(expected[:, 0], v_orig0) and np.array_equal(expected[:, 1], v_orig1)):
        raise RuntimeError("braid mesh: dolfinx changed the vertex order of the cells")
    im0 = msh.topology.index_map(0)
    n_vert_local = im0.size_local + im0.num_ghosts
    vert_orig = np.full(n_vert_local, -1, dtype=np.int64)
    vert_orig[c2v[:, 0]], vert_orig[c2v[:, 1]] = v_orig0, v_orig1

    cell_idx = np.arange(n_cells_local, dtype=np.int32)
    cwire = payload["cwire"][orig_cell].astype(np.int32)
    wire_tags = dolfinx.mesh.meshtags(msh, 1, cell_idx, cwire)
    wire_tags.name = "wire"
    layer_tags = dolfinx.mesh.meshtags(msh, 1, cell_idx, (cwire // params.wires_per_layer).astype(np.int32))
    layer_tags.name = "layer"
    vtag = payload["tag"][vert_orig]
    tagged = np.flatnonzero(vtag > 0).astype(np.int32)
    vertex_tags = dolfinx.mesh.meshtags(msh, 0, tagged, vtag[tagged].astype(np.int32))
    vertex_tags.name = "poles"

    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    dofs = V.dofmap.list[:n_cells_local]
    fields = []
    for key, name in (("normal", "normal"), ("tangent", "tangent")):
        fn = dolfinx.fem.Function(V, name=name)
        arr = fn.x.array.reshape(-1, 3)
        for k in range(2):
            arr[dofs[:, k]] = payload[key][vert_orig[c2v[:, k]]]
        fields.append(fn)
    return BraidMesh(
        mesh=msh, wire_tags=wire_tags, layer_tags=layer_tags, vertex_tags=vertex_tags, normals=fields[0],
        tangents=fields[1], params=params, coordinate_degree=coordinate_degree, diagnostics=payload["diag"],
        geometry=geom, centre=np.asarray(payload["centre"], float), axis=np.asarray(payload["axis"], float),
        proximal_pole=np.asarray(payload["prox"], float), distal_pole=np.asarray(payload["dist"], float))
