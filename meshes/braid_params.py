"""Parameters of the undeployed Contour braid: :class:`BraidParameters` and its validation.

The parameters fix the device (wires, layers, diameters), the laws of
``braid_laws`` (eqs. 1-5), the over/under weave and the node placement along
the wires. Construction validates every field and solves the derived radii:
R of the outer layer from the device diameter, the layer spacing from the gap.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid_laws import (
    AXIS,
    TWO_PI,
    base_centerline,
    pole_taper,
    reparametrization,
    surface_normal,
)

#: Placements of the nodes along a wire.
PLACEMENTS = ("crossings", "uniform")
#: Default over/under amplitude a / d (docs/braid.md: fewest cells with a positive clearance).
DEFAULT_OVER_UNDER_RATIO = 0.75
#: Where the crossing placement adds nodes at the plateau ends of the over/under profile.
PLATEAU_NODES = ("shallow", "all", "none")

def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _finite(v: Any) -> bool:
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
        """Meridian samples of a layer with outer-layer shape and radius R.

        Returns f, the centreline, the surface normal and the over/under taper.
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
                g = reparametrization(f, phase=phase, law=self.law(layer), weave=self.weave(), zones=self.zones)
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
            n = self.elements_per_wire
            if not _is_int(n) or not n_min <= n <= 200000:
                raise InputError(
                    f"elements_per_wire must be an integer in [{n_min}, 200000] (4 x wires_per_layer: two "
                    f"elements per crossing interval to resolve the over/under weave), got {n!r}")
        else:
            h = self.target_element_length_mm
            if h is None or not _finite(h) or float(h) <= 0.0:
                raise InputError(f"target_element_length_mm must be a positive number, got {h!r}")
            hi = _wire_length_estimate(self) / n_min
            if float(h) > hi:
                raise InputError(
                    f"target_element_length_mm must be in (0, {hi:.4g}] mm for {self.wires_per_layer} wires per "
                    f"layer (two elements per crossing interval to resolve the weave), got {h!r}")


def _wire_length_estimate(params: BraidParameters) -> float:
    """Length of the innermost layer's base curve (mm), the shortest wire."""
    f = np.linspace(0.0, 1.0, 20001)
    c = base_centerline(f, phase=0.0, **params.law(params.layers - 1))
    return float(np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1)))
