"""Parameters of the staged release, the resolution presets and the checks of both.

All lengths in mm, times in pseudo-seconds of the viscous-regularized
release (see docs/deploy.md: with 30 um Nitinol wires inertia is negligible,
so the device damping sets the time scale; stage durations are long enough
for the release to stay quasi-static and the final settling runs until the
kinetic energy and the residual fall below the thresholds).

Every field has its admissible range with its unit (:data:`FIELD_RANGES`),
checked when the parameters are made; :meth:`DeploymentParameters.check_against`
checks the combinations that need the anatomy or the braid (release height,
catheter and parent vessel, element length and crossings) before any solve.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from contour_fenicsx import tags
from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import ray_crossings
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import crossing_intervals
from contour_fenicsx.solvers.nonlinear import MUMPS_ORDERINGS

#: Inner radius of a 0.021" microcatheter (0.53 mm lumen).
CATHETER_0021_RADIUS_MM = 0.2667
#: Inner radius of a 0.027" microcatheter (0.69 mm lumen).
CATHETER_0027_RADIUS_MM = 0.3429
#: The names of the resolution presets (:data:`PRESETS`).
PRESET_NAMES = ("quick", "standard", "full")
#: SNES line searches of the coupled Newton solve.
LINE_SEARCHES = ("basic", "bt", "l2", "cp")
#: What the Newton translation cap bounds (docs/deploy.md, "Safeguards of the Newton solves").
TRANSLATION_CAPS = ("vertex", "pairs", "closing", "clearance")
#: The wires' material law (docs/nitinol.md): the paper's superelastic Nitinol, or its austenite's elastic constants.
WIRE_MATERIALS = ("superelastic", "elastic")
#: Wires per layer of the paper's device, whose crossing spacing sets the coarsest mesh accepted.
PAPER_WIRES_PER_LAYER = 72
#: Longest element accepted, in units of the longest crossing interval along a wire of the paper's braid.
COARSEST_ELEMENT_CROSSING_INTERVALS = 2.0


@dataclass(frozen=True)
class FieldRange:
    """The admissible values of one parameter: a number with its unit and bounds, an integer, a switch or a name.

    Attributes:
        kind: ``"number"``, ``"integer"``, ``"switch"`` or ``"name"``.
        quantity: What the value is ("a length", "a time", ...), for the messages.
        unit: The unit (``""``: none).
        lo, hi: Bounds (infinite: none).
        lo_open, hi_open: Whether the bound itself is excluded.
        choices: The names a ``"name"`` takes.
        optional: ``None`` is accepted too.
    """

    kind: str
    quantity: str = "a number"
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False

    def describe(self) -> str:
        """The range in words with its unit, e.g. ``a length > 0 mm``."""
        u = f" {self.unit}" if self.unit else ""
        if self.kind == "switch":
            text = "true or false"
        elif self.kind == "name":
            text = f"one of {', '.join(self.choices)}"
        elif math.isfinite(self.lo) and math.isfinite(self.hi):
            text = (f"{self.quantity} in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}{u}")
        elif math.isfinite(self.lo):
            text = f"{self.quantity} {'>' if self.lo_open else '>='} {self.lo:g}{u}"
        elif math.isfinite(self.hi):
            text = f"{self.quantity} {'<' if self.hi_open else '<='} {self.hi:g}{u}"
        else:
            text = f"{self.quantity} in {self.unit}" if self.unit else self.quantity
        return f"none or {text}" if self.optional else text

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` (``None``: nothing)."""
        if value is None:
            return None if self.optional else "none is not accepted"
        if self.kind == "switch":
            return None if isinstance(value, (bool, np.bool_)) else f"{value!r} is not true or false"
        if self.kind == "name":
            return None if isinstance(value, str) and value in self.choices else f"{value!r} is not {self.quantity}"
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            return f"{value!r} is not {'an integer' if self.kind == 'integer' else 'a number'}"
        if self.kind == "integer" and not isinstance(value, numbers.Integral):
            return f"{value!r} is not an integer"
        v = float(value)
        u = f" {self.unit}" if self.unit else ""
        if not math.isfinite(v):
            return f"{value!r} is not finite"
        if v < self.lo or (self.lo_open and v == self.lo):
            return (f"{value:g}{u} is not positive" if self.lo == 0 and self.lo_open
                    else f"{value:g}{u} is negative" if self.lo == 0 else f"{value:g}{u} is too small")
        if v > self.hi or (self.hi_open and v == self.hi):
            return f"{value:g}{u} is too large"
        return None


def _length() -> FieldRange:
    return FieldRange("number", "a length", "mm", lo=0.0, lo_open=True)


def _time(*, zero: bool = False) -> FieldRange:
    return FieldRange("number", "a time", "s", lo=0.0, lo_open=not zero)


def _number(quantity: str, unit: str = "", *, zero: bool = False) -> FieldRange:
    return FieldRange("number", quantity, unit, lo=0.0, lo_open=not zero)


def _integer(lo: int, hi: float = math.inf) -> FieldRange:
    return FieldRange("integer", "an integer", lo=lo, hi=hi)


def _switch() -> FieldRange:
    return FieldRange("switch")


def _name(quantity: str, choices: Any) -> FieldRange:
    return FieldRange("name", quantity, choices=tuple(choices))


#: The range of every field of :class:`DeploymentParameters`, with its unit.
FIELD_RANGES: dict[str, FieldRange] = {
    "preset": _name("a preset", PRESET_NAMES),
    "wires_per_layer": _integer(4, 200),
    "max_element_length_mm": _length(),
    "proximal_zone_half_angle_deg": FieldRange("number", "an angle", "deg", lo=0.0, hi=60.0, lo_open=True),
    "catheter_radius_mm": _length(),
    "catheter_wall_mm": _length(),
    "release_height_mm": FieldRange("number", "a height", "mm"),
    "hub_final_offset_mm": FieldRange("number", "an offset", "mm"),
    "friction": _name("a friction case", FRICTION_CASES),
    "early_mu": _number("a friction coefficient", zero=True),
    "wall_edge_length_mm": FieldRange("number", "a length", "mm", lo=0.05, hi=2.0, optional=True),
    "wire_material": _name("a wire material", WIRE_MATERIALS),
    "rayleigh_alpha_per_s": _number("a damping rate", "1/s"),
    "rayleigh_beta_s": _time(zero=True),
    "d1_damping_factor": _number("a factor"),
    "contact_smoothing_wire_radii": _number("a width", "wire radii", zero=True),
    "wire_wire_penalty_scale": _number("a factor"),
    "catheter_penalty_scale": _number("a factor"),
    "wall_penalty_scale": _number("a factor"),
    "max_penetration_wire_radii": FieldRange("number", "a depth", "wire radii", lo=0.0, hi=2.0, lo_open=True),
    "axial_step_mm": _length(),
    "crimp_time_s": _time(),
    "crimp_settle_time_s": _time(),
    "settle_time_s": _time(),
    "approach_time_s": _time(),
    "blooming_time_s": _time(),
    "release_time_s": _time(),
    "hold_time_s": _time(zero=True),
    "max_release_time_s": _time(),
    "release_max_step_fraction": FieldRange("number", "a fraction", lo=0.0, hi=1.0, lo_open=True),
    "hub_release_time_s": _time(zero=True),
    "kinetic_energy_tol_mJ": _number("an energy", "mJ"),
    "equilibrium_deflection_wire_radii": _number("a deflection", "wire radii"),
    "equilibrium_net_force_fraction": FieldRange("number", "a fraction", lo=0.0, hi=1.0, lo_open=True),
    "equilibrium_pole_drift_mm": _length(),
    "newton_rtol": FieldRange("number", "a relative tolerance", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    "newton_atol_N": _number("a residual", "N"),
    "newton_extra_iterations": _integer(0),
    "dt_min_s": _time(),
    "newton_line_search": _name("a line search", LINE_SEARCHES),
    "blooming_predictor": _switch(),
    "approach_predictor": _switch(),
    "settle_predictor": _switch(),
    "crimp_predictor": _switch(),
    "crimp_line_search": _name("a line search", LINE_SEARCHES),
    "pole_contact_ramp_mm": _length(),
    "distal_pole_tie": _switch(),
    "distal_pole_tie_stiffness_N_per_mm": _number("a stiffness", "N/mm"),
    "contact_geometric_tangent": _switch(),
    "contact_relative_rebuild": _switch(),
    "wall_tangent_per_step": _switch(),
    "freeze_idle_wall": _switch(),
    "max_translation_update_wire_radii": _number("a distance", "wire radii", zero=True),
    "free_translation_update_wire_radii": _number("a distance", "wire radii", zero=True),
    "translation_cap": _name("a translation cap", TRANSLATION_CAPS),
    "newton_stagnation_atol_N": _number("a residual", "N", zero=True),
    "forced_step_residual_N": _number("a residual", "N", zero=True),
    "forced_step_below_s": _time(),
    "grip_stiffness_N_per_mm": _number("a stiffness", "N/mm"),
    "grip_ramp_mm": _length(),
    "contact_tangent_chunk": _integer(1),
    "mumps_ordering": _name("a MUMPS ordering", MUMPS_ORDERINGS),
    "output_every": _integer(1),
}


def field_problem(name: str, value: Any) -> str | None:
    """What is wrong with ``value`` for the field ``name``, with the range and its unit (``None``: nothing).

    The text reads ``<what is wrong>, expected <the range>``, e.g. ``-1 mm is
    not positive, expected a length > 0 mm``.
    """
    r = FIELD_RANGES[name]
    problem = r.problem(value)
    return None if problem is None else f"{problem}, expected {r.describe()}"


@dataclass(frozen=True)
class DeploymentParameters:
    """Everything that defines one deployment run (paper values where it has them).

    Lengths in mm, times in pseudo-seconds, forces in N unless the name says
    otherwise. Why each default is what it is: docs/deploy.md ("Parameters").

    Attributes:
        preset: Name of the preset these values came from (for the record) [{quick standard full}].
        wires_per_layer: Wires in each of the two braid layers (paper: 72) [integer in [4, 200], odd or even].
        max_element_length_mm: Longest braid element between crossings (the resolution) [> 0 mm; the elements
            it gives at most 0.51 mm, see :meth:`check_mesh`].
        proximal_zone_half_angle_deg: Half-angle of the proximal pole zone, where wire-wire contact is off
            [(0, 60] deg].
        catheter_radius_mm: Inner radius of the microcatheter lumen [> 0 mm; with the wall, narrower than the
            parent vessel].
        catheter_wall_mm: Catheter wall thickness (its tip is rounded with half of it) [> 0 mm].
        release_height_mm: Catheter tip height above the neck plane, along the neck normal, when the blooming starts
            [mm; from 0 to 0.5 mm short of the sac wall ahead, checked against the anatomy].
        hub_final_offset_mm: Hub position at the end of the blooming, along the neck normal (negative: vessel side)
            [mm, either sign].
        friction: The paper's friction case of the pole release (``p0 p1 p1d1 p3d1 p5d1 r``).
        early_mu: Friction coefficient of every pair in the crimp, approach and blooming [>= 0].
        wall_edge_length_mm: Wall mesh edge length of a bundled case (``None``: the case's own mesh)
            [None or [0.05, 2] mm].
        wire_material: The wires' law: the paper's superelastic Nitinol (Auricchio-type, its material table), or
            linear elastic with the austenite's constants [{superelastic elastic}].
        rayleigh_alpha_per_s: Device mass-proportional damping, 1/s (the viscous regularization of the release)
            [> 0 1/s].
        rayleigh_beta_s: Device stiffness-proportional damping, s [>= 0 s].
        d1_damping_factor: Factor on ``rayleigh_alpha_per_s`` in the ``d1`` friction cases ("added damping") [> 0].
        contact_smoothing_wire_radii: Width of the C1 penalty onset, in wire radii [>= 0 wire radii].
        wire_wire_penalty_scale: Factor on the default wire-wire penalty (docs/contact.md) [> 0].
        catheter_penalty_scale: Factor on the default wire-catheter penalty [> 0].
        wall_penalty_scale: Factor on the default wire-wall penalty [> 0].
        max_penetration_wire_radii: Converged steps that penetrate deeper, in wire radii, are cut [(0, 2] wire radii].
        axial_step_mm: Largest catheter tip or hub travel per step in the approach and the blooming [> 0 mm].
        crimp_time_s: Duration of the drive onto the crimped shape (stage 0, part one) [> 0 s].
        crimp_settle_time_s: Settling against the catheter after the drive (stage 0, part two) [> 0 s].
        settle_time_s: Duration of the settling in the anatomy (stage 1) [> 0 s].
        approach_time_s: Duration of the approach (stage 2) [> 0 s].
        blooming_time_s: Duration of the sheath retraction with the pusher's path (stage 3) [> 0 s].
        release_time_s: One settling period of the pole release (stage 4) [> 0 s].
        hold_time_s: Hold of the hub at its final position after the blooming (0: release at once) [>= 0 s].
        max_release_time_s: Longest pole release before the run counts as not in equilibrium, times
            ``d1_damping_factor`` in the ``d1`` cases (their damping slows the creep alike) [> 0 s].
        release_max_step_fraction: Largest step of the release, as a fraction of ``release_time_s`` [(0, 1]].
        hub_release_time_s: Time over which the hub's reaction fades out at the pole release (0: at once) [>= 0 s].
        kinetic_energy_tol_mJ: Equilibrium threshold on the kinetic energy, mJ [> 0 mJ].
        equilibrium_deflection_wire_radii: Equilibrium: the largest out-of-balance nodal force may deflect one wire
            element (clamped at its other end) by this many wire radii, ``3 EI delta / l^3``; the largest moment may
            rotate it by ``delta / l``, ``EI delta / l^2`` (docs/deploy.md) [> 0 wire radii].
        equilibrium_net_force_fraction: Equilibrium: the resultant of the out-of-balance forces on the wires, as a
            fraction of the total wire-wall normal contact force (or of ``EI / l^2`` where that is larger) [(0, 1]].
        equilibrium_pole_drift_mm: Equilibrium: how far the pole may move over the last ``release_time_s`` [> 0 mm].
        newton_rtol: Relative Newton tolerance (on the step's first residual) [(0, 1)].
        newton_atol_N: Absolute Newton tolerance on the residual 2-norm (N and N mm over all dofs) [> 0 N].
        newton_extra_iterations: Newton iterations allowed beyond 12 while the residual still falls (0: off)
            [integer >= 0].
        dt_min_s: Smallest step before a stage gives up [> 0 s].
        newton_line_search: SNES line search of the coupled Newton solve (``basic bt l2 cp``).
        blooming_predictor: Start the blooming's Newton solves from the last increment scaled to the step.
        approach_predictor: Start the approach's Newton solves from the rigid translation by the hub's increment.
        settle_predictor: Start the settling's Newton solves from the last increment scaled to the step.
        crimp_predictor: Start the crimp settling's Newton solves from the last increment scaled to the step.
        crimp_line_search: SNES line search of the crimp's settling against the catheter (``basic bt l2 cp``);
            ``full`` uses ``bt``: full Newton steps of its packed wires cycle there.
        pole_contact_ramp_mm: Length over which wire-wire contact fades in next to the pole zones [> 0 mm].
        distal_pole_tie: Hold each layer's wire apexes together at its distal pole (a pinned tie, docs/deploy.md).
        distal_pole_tie_stiffness_N_per_mm: Penalty of that tie on each apex's distance from their mean, N/mm
            [> 0 N/mm].
        contact_geometric_tangent: Keep the gap-curvature term in the contact tangent (False: Gauss-Newton).
        contact_relative_rebuild: Rebuild the contact candidates by each pair type's relative motion, not each
            node's displacement (a device pushed as a whole keeps its lists; docs/contact.md).
        wall_tangent_per_step: Reuse the wall's Jacobian rows of a step's first Newton iteration (modified Newton).
        freeze_idle_wall: Hold the wall out of the Newton solves while it is at rest and untouched.
        max_translation_update_wire_radii: Cap on a vertex's translation per Newton iteration, wire radii (0: none)
            [>= 0 wire radii].
        free_translation_update_wire_radii: The same cap for vertices with no contact partner, wire radii
            [>= 0 wire radii].
        translation_cap: What the cap bounds: ``vertex`` each vertex's translation near contact, ``pairs`` the
            relative translation within each contact candidate pair, ``closing`` only its part that brings the
            pair's nodes closer (with ``pairs`` and ``closing`` the free cap holds for every vertex),
            ``clearance`` as ``vertex`` but a free vertex may move half its distance from anything else
            [{vertex pairs closing clearance}].
        newton_stagnation_atol_N: A Newton solve stagnating below this residual counts as converged (0: off) [>= 0 N].
        forced_step_residual_N: Largest residual of a forced (accepted unconverged) step (0: none forced) [>= 0 N].
        forced_step_below_s: Only steps shorter than this may be forced [> 0 s].
        grip_stiffness_N_per_mm: Stiffness of the catheter's grip on each crimped vertex, N/mm [> 0 N/mm].
        grip_ramp_mm: Length before the catheter tip over which the grip fades out [> 0 mm].
        contact_tangent_chunk: Contact slaves per chunk of tangent evaluation [integer >= 1].
        mumps_ordering: MUMPS's fill-reducing ordering of the coupled Jacobian [{amd amf scotch pord metis qamd auto}].
        output_every: Write the VTX series every this many accepted steps (and at the end of each stage) [integer >= 1].
    """

    preset: str = "quick"
    wires_per_layer: int = 12
    max_element_length_mm: float = 0.4
    proximal_zone_half_angle_deg: float = 25.0
    catheter_radius_mm: float = CATHETER_0021_RADIUS_MM
    catheter_wall_mm: float = 0.1
    release_height_mm: float = 1.0
    hub_final_offset_mm: float = -0.3
    friction: str = "p1"
    early_mu: float = 0.05
    wall_edge_length_mm: float | None = None
    wire_material: str = "superelastic"
    rayleigh_alpha_per_s: float = 2.0e6
    rayleigh_beta_s: float = 0.01
    d1_damping_factor: float = 3.0
    contact_smoothing_wire_radii: float = 0.2
    wire_wire_penalty_scale: float = 0.1
    catheter_penalty_scale: float = 0.1
    wall_penalty_scale: float = 1.0
    max_penetration_wire_radii: float = 0.5
    axial_step_mm: float = 0.05
    crimp_time_s: float = 1.0
    crimp_settle_time_s: float = 0.002
    settle_time_s: float = 0.02
    approach_time_s: float = 0.1
    blooming_time_s: float = 1.0
    release_time_s: float = 0.2
    hold_time_s: float = 0.2
    max_release_time_s: float = 15.0
    release_max_step_fraction: float = 0.5
    hub_release_time_s: float = 0.1
    kinetic_energy_tol_mJ: float = 1e-8
    equilibrium_deflection_wire_radii: float = 0.1
    equilibrium_net_force_fraction: float = 0.01
    equilibrium_pole_drift_mm: float = 0.01
    newton_rtol: float = 1e-4
    newton_atol_N: float = 1e-5
    newton_extra_iterations: int = 12
    dt_min_s: float = 1e-7
    newton_line_search: str = "basic"
    blooming_predictor: bool = True
    approach_predictor: bool = True
    settle_predictor: bool = True
    crimp_predictor: bool = True
    crimp_line_search: str = "basic"
    pole_contact_ramp_mm: float = 1.0
    distal_pole_tie: bool = True
    distal_pole_tie_stiffness_N_per_mm: float = 150.0
    contact_geometric_tangent: bool = False
    contact_relative_rebuild: bool = False
    wall_tangent_per_step: bool = True
    freeze_idle_wall: bool = True
    max_translation_update_wire_radii: float = 0.25
    free_translation_update_wire_radii: float = 1.0
    translation_cap: str = "vertex"
    newton_stagnation_atol_N: float = 1e-2
    forced_step_residual_N: float = 0.15
    forced_step_below_s: float = 1e-3
    grip_stiffness_N_per_mm: float = 50.0
    grip_ramp_mm: float = 0.5
    contact_tangent_chunk: int = 65536
    mumps_ordering: str = "qamd"
    output_every: int = 10

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse a field outside its range (:data:`FIELD_RANGES`) or a contradictory pair of fields.

        Raises:
            InputError: One line naming the field, its range with the unit and the value.
        """
        for f in fields(self):
            value = getattr(self, f.name)
            problem = FIELD_RANGES[f.name].problem(value)
            if problem is not None:
                raise InputError(f"{f.name} must be {FIELD_RANGES[f.name].describe()}, got {value!r} ({problem})")
        if self.hub_release_time_s > self.release_time_s:
            raise InputError(f"hub_release_time_s must lie in [0, release_time_s] = [0, {self.release_time_s:g}] s "
                             f"(0: release the hub at once), got {self.hub_release_time_s!r}; lower it or raise "
                             "release_time_s")
        if self.max_release_time_s < self.release_time_s:
            raise InputError(f"max_release_time_s ({self.max_release_time_s:g} s) must be at least release_time_s "
                             f"({self.release_time_s:g} s); raise max_release_time_s or lower release_time_s")

    def release_limit_s(self) -> float:
        """The longest pole release: ``max_release_time_s``, times ``d1_damping_factor`` in the ``d1`` cases.

        Pseudo-time is set by the damping, so a case with more of it creeps towards its seat more slowly.
        """
        return self.max_release_time_s * (self.d1_damping_factor if FRICTION_CASES[self.friction].added_damping
                                          else 1.0)

    def braid_parameters(self) -> BraidParameters:
        """The undeployed braid these parameters build (wires, resolution, proximal zone)."""
        return BraidParameters(wires_per_layer=self.wires_per_layer, max_element_length_mm=self.max_element_length_mm,
                               proximal_zone_half_angle_deg=self.proximal_zone_half_angle_deg)

    def check_mesh(self, braid: BraidParameters | None = None) -> None:
        """Refuse a braid mesh too coarse for the crossing resolution (:func:`coarsest_element_mm`).

        Args:
            braid: The braid of these parameters (``None``: :meth:`braid_parameters`).
        """
        braid = self.braid_parameters() if braid is None else braid
        h, bound = longest_element_mm(braid), coarsest_element_mm(braid.proximal_zone_half_angle_deg)
        if h > bound:
            ref = bound / COARSEST_ELEMENT_CROSSING_INTERVALS
            raise InputError(f"max_element_length_mm={self.max_element_length_mm:g} is too coarse for 2 x "
                             f"{braid.wires_per_layer} wires: elements up to {h:.2f} mm between crossings, more than "
                             f"{COARSEST_ELEMENT_CROSSING_INTERVALS:g} x the longest crossing interval of the paper's "
                             f"2 x {PAPER_WIRES_PER_LAYER} braid ({ref:.3f} mm); lower max_element_length_mm to at "
                             f"most {bound:.2f} mm")

    def check_against(self, anatomy: Any, braid: BraidParameters | None = None) -> None:
        """Refuse parameters that contradict the anatomy or the braid they build; before any solve.

        The anatomy must have a neck; the release height must lie between the neck plane and 0.5 mm short
        of the sac wall ahead of the catheter (the nearer of the dome height
        and the wall on the neck axis); the catheter's outer diameter must be
        smaller than the parent vessel's near the neck
        (:func:`parent_vessel_diameter_mm`); the mesh must resolve the
        crossings (:meth:`check_mesh`).

        Args:
            anatomy: The anatomy (:class:`~contour_fenicsx.anatomy.Anatomy`, with a neck).
            braid: The braid of these parameters (``None``: :meth:`braid_parameters`).

        Raises:
            InputError: One line naming the contradiction and what to change.
        """
        neck = anatomy.neck
        if neck is None:
            raise InputError("the deployment needs an anatomy with a neck (neck plane and rim); import the surface "
                             "with `contour-fenicsx anatomy --neck-point ... --neck-normal ...`")
        n = np.asarray(neck.normal, float)
        dome = float((np.asarray(neck.dome_point, float) - np.asarray(neck.center, float)) @ n)
        room = anatomy.axis_room_mm()  # the sac wall ahead of the catheter, on its axis
        if not np.isfinite(room):
            raise InputError("the neck axis (the catheter's path, along the neck normal from the neck centre) does not "
                             "reach the sac wall: check the neck plane and normal of this anatomy")
        depth = min(dome, room)
        h = self.release_height_mm
        if not (0.0 <= h < depth - 0.5):
            raise InputError(f"release height {h:g} mm is outside the sac: it must lie between the neck plane (0) and "
                             f"0.5 mm short of the sac wall ahead of the catheter ({depth - 0.5:.2f} mm along the neck "
                             f"normal; the wall is {room:.2f} mm ahead on the axis, the dome {dome:.2f} mm high); "
                             f"change --release-height")
        outer = 2.0 * (self.catheter_radius_mm + self.catheter_wall_mm)
        vessel = parent_vessel_diameter_mm(anatomy)
        if math.isfinite(vessel) and outer >= vessel:
            raise InputError(f"the catheter is wider than the parent vessel: outer diameter 2 x ({self.catheter_radius_mm:g}"
                             f" + {self.catheter_wall_mm:g}) = {outer:.2f} mm, the vessel {vessel:.2f} mm across near "
                             "the neck; use a narrower catheter: lower catheter_radius_mm or catheter_wall_mm")
        self.check_mesh(braid)

    def as_dict(self) -> dict:
        """JSON-friendly values."""
        return asdict(self)


#: The resolution presets (``deploy --preset``).
PRESETS: dict[str, DeploymentParameters] = {
    "quick": DeploymentParameters(preset="quick", wires_per_layer=8, max_element_length_mm=0.4,
                                  wall_edge_length_mm=1.0, axial_step_mm=0.1),
    "standard": DeploymentParameters(preset="standard", wires_per_layer=36, max_element_length_mm=0.3,
                                     catheter_radius_mm=CATHETER_0027_RADIUS_MM),
    # the full device: the 0.027" catheter its 2 x 72 wires fit in, and the contact and Newton settings of
    # its packed wires (docs/deploy.md, "Parameters")
    "full": DeploymentParameters(preset="full", wires_per_layer=72, max_element_length_mm=0.3,
                                 catheter_radius_mm=CATHETER_0027_RADIUS_MM, catheter_penalty_scale=1.0,
                                 newton_stagnation_atol_N=0.2, mumps_ordering="metis",
                                 wire_wire_penalty_scale=0.3, max_translation_update_wire_radii=0.5,
                                 crimp_line_search="bt"),
}


def preset(name: str, **overrides) -> DeploymentParameters:
    """A preset with some values replaced (``None`` values are ignored)."""
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    kw = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(kw) - set(DeploymentParameters.__dataclass_fields__)
    if unknown:
        raise InputError(f"unknown deployment parameters: {', '.join(sorted(unknown))}")
    return replace(PRESETS[name], **kw)


def longest_element_mm(braid: BraidParameters) -> float:
    """The longest element between crossings of ``braid``'s mesh (mm): its crossing intervals split by its max length.

    The braid's crossing placement puts a node on every crossing and splits an
    interval longer than ``max_element_length_mm`` into equal parts
    (``meshes/braid_wires.py``), so an element is never longer than its
    crossing interval.
    """
    h, m = float(braid.max_element_length_mm), int(braid.elements_per_crossing)
    longest = 0.0
    for layer in range(braid.layers):
        ds = crossing_intervals(braid, layer)["ds"]
        parts = np.maximum(m, np.ceil(ds / h))
        longest = max(longest, float(np.max(ds / parts)))
    return longest


@functools.lru_cache(maxsize=8)
def coarsest_element_mm(proximal_zone_half_angle_deg: float) -> float:
    """The longest element a deployment accepts (mm).

    :data:`COARSEST_ELEMENT_CROSSING_INTERVALS` times the longest crossing
    interval along a wire of the paper's 2 x 72 braid of the same shape
    (0.256 mm for the 7 mm device: 0.51 mm). There every crossing is a node;
    a reduced braid (fewer wires, longer crossing intervals: 2.3 mm with 8 per
    layer) is resolved by ``max_element_length_mm`` instead, and the bound
    keeps its wires at least half as finely resolved as the real braid's
    crossings resolve its own.
    """
    ref = BraidParameters(wires_per_layer=PAPER_WIRES_PER_LAYER,
                          proximal_zone_half_angle_deg=proximal_zone_half_angle_deg)
    ds = max(float(np.max(crossing_intervals(ref, layer)["ds"])) for layer in range(ref.layers))
    return COARSEST_ELEMENT_CROSSING_INTERVALS * ds


def parent_vessel_diameter_mm(anatomy: Any, *, max_rays: int = 256) -> float:
    """The parent vessel's diameter near the neck (mm); ``nan`` without parent-vessel vertices near the neck.

    The median, over the parent-vessel vertices (rim excluded) within one neck
    diameter of the neck centre, of the distance from the vertex along its
    inward normal to the first wall crossing (the vessel's shape diameter:
    the diameter of a straight tube). At most ``max_rays`` vertices, evenly
    picked by index.
    """
    p, t, neck = np.asarray(anatomy.points, float), np.asarray(anatomy.triangles), anatomy.neck
    if neck is None:
        return float("nan")
    normals = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])  # outward, area-weighted
    vn = np.zeros_like(p)
    for k in range(3):
        np.add.at(vn, t[:, k], normals)
    length = np.linalg.norm(vn, axis=1)
    vessel = np.setdiff1d(np.unique(t[anatomy.cell_tags == tags.PARENT_VESSEL]),
                          np.unique(t[anatomy.cell_tags == tags.SAC]))
    rim = p[neck.rim_vertices]
    reach = float(np.sum(np.linalg.norm(np.roll(rim, -1, axis=0) - rim, axis=1))) / math.pi  # the neck diameter
    near = vessel[(np.linalg.norm(p[vessel] - np.asarray(neck.center, float), axis=1) <= reach) & (length[vessel] > 0)]
    if len(near) == 0:
        return float("nan")
    near = near[np.linspace(0, len(near) - 1, min(len(near), max_rays)).astype(np.int64)]
    widths = []
    for v in near:
        inward = -vn[v] / length[v]
        hits = ray_crossings(p, t, p[v] + 1e-6 * inward, inward)
        hits = hits[hits > 1e-4]  # (not the vertex's own triangles)
        if len(hits):
            widths.append(float(hits[0]))
    return float(np.median(widths)) if widths else float("nan")
