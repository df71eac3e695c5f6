"""Parameters of the staged release and the resolution presets.

All lengths in mm, times in pseudo-seconds of the viscous-regularized
release (see docs/deploy.md: with 30 um Nitinol wires inertia is negligible,
so the device damping sets the time scale; stage durations are long enough
for the release to stay quasi-static and the final settling runs until the
kinetic energy and the residual fall below the thresholds).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.errors import InputError
from contour_fenicsx.solvers.nonlinear import MUMPS_ORDERINGS

#: Inner radius of a 0.021" microcatheter (0.53 mm lumen).
CATHETER_0021_RADIUS_MM = 0.2667
#: Inner radius of a 0.027" microcatheter (0.69 mm lumen).
CATHETER_0027_RADIUS_MM = 0.3429


@dataclass(frozen=True)
class DeploymentParameters:
    """Everything that defines one deployment run (paper values where it has them).

    Lengths in mm, times in pseudo-seconds, forces in N unless the name says
    otherwise. Why each default is what it is: docs/deploy.md ("Parameters").

    Attributes:
        preset: Name of the preset these values came from (for the record).
        wires_per_layer: Wires in each of the two braid layers (paper: 72).
        max_element_length_mm: Longest braid element (the resolution).
        proximal_zone_half_angle_deg: Half-angle of the proximal pole zone, where wire-wire contact is off.
        catheter_radius_mm: Inner radius of the microcatheter lumen.
        catheter_wall_mm: Catheter wall thickness (its tip is rounded with half of it).
        release_height_mm: Catheter tip height above the neck plane, along the neck normal, when the blooming starts.
        hub_final_offset_mm: Hub position at the end of the blooming, along the neck normal (negative: vessel side).
        friction: The paper's friction case of the pole release (``p0 p1 p1d1 p3d1 p5d1 r``).
        early_mu: Friction coefficient of every pair in the crimp, approach and blooming.
        wall_edge_length_mm: Wall mesh edge length of a bundled case (``None``: the case's own mesh).
        rayleigh_alpha_per_s: Device mass-proportional damping, 1/s (the viscous regularization of the release).
        rayleigh_beta_s: Device stiffness-proportional damping, s.
        d1_damping_factor: Factor on ``rayleigh_alpha_per_s`` in the ``d1`` friction cases ("added damping").
        contact_smoothing_wire_radii: Width of the C1 penalty onset, in wire radii.
        wire_wire_penalty_scale: Factor on the default wire-wire penalty (docs/contact.md).
        catheter_penalty_scale: Factor on the default wire-catheter penalty.
        wall_penalty_scale: Factor on the default wire-wall penalty.
        max_penetration_wire_radii: Converged steps that penetrate deeper, in wire radii, are cut.
        axial_step_mm: Largest catheter tip or hub travel per step in the approach and the blooming.
        crimp_time_s: Duration of the drive onto the crimped shape (stage 0, part one).
        crimp_settle_time_s: Settling against the catheter after the drive (stage 0, part two).
        settle_time_s: Duration of the settling in the anatomy (stage 1).
        approach_time_s: Duration of the approach (stage 2).
        blooming_time_s: Duration of the sheath retraction with the pusher's path (stage 3).
        release_time_s: One settling period of the pole release (stage 4).
        hold_time_s: Hold of the hub at its final position after the blooming (0: release at once).
        max_release_time_s: Longest pole release before the run counts as not in equilibrium.
        release_max_step_fraction: Largest step of the release, as a fraction of ``release_time_s``.
        hub_release_time_s: Time over which the hub's reaction fades out at the pole release (0: at once).
        kinetic_energy_tol_mJ: Equilibrium threshold on the kinetic energy, mJ.
        equilibrium_residual_tol_N: Equilibrium threshold on the 2-norm of the final static residual.
        newton_rtol: Relative Newton tolerance (on the step's first residual).
        newton_atol_N: Absolute Newton tolerance on the residual 2-norm (N and N mm over all dofs).
        newton_extra_iterations: Newton iterations allowed beyond 12 while the residual still falls (0: off).
        dt_min_s: Smallest step before a stage gives up.
        newton_line_search: SNES line search of the coupled Newton solve (``basic bt l2 cp``).
        blooming_predictor: Start the blooming's Newton solves from the last increment scaled to the step.
        approach_predictor: Start the approach's Newton solves from the rigid translation by the hub's increment.
        settle_predictor: Start the settling's Newton solves from the last increment scaled to the step.
        crimp_predictor: Start the crimp settling's Newton solves from the last increment scaled to the step.
        pole_contact_ramp_mm: Length over which wire-wire contact fades in next to the pole zones.
        contact_geometric_tangent: Keep the gap-curvature term in the contact tangent (False: Gauss-Newton).
        wall_tangent_per_step: Reuse the wall's Jacobian rows of a step's first Newton iteration (modified Newton).
        freeze_idle_wall: Hold the wall out of the Newton solves while it is at rest and untouched.
        max_translation_update_wire_radii: Cap on a vertex's translation per Newton iteration, wire radii (0: none).
        free_translation_update_wire_radii: The same cap for vertices with no contact partner, wire radii.
        newton_stagnation_atol_N: A Newton solve stagnating below this residual counts as converged (0: off).
        forced_step_residual_N: Largest residual of a forced (accepted unconverged) step (0: none forced).
        forced_step_below_s: Only steps shorter than this may be forced.
        grip_stiffness_N_per_mm: Stiffness of the catheter's grip on each crimped vertex, N/mm.
        grip_ramp_mm: Length before the catheter tip over which the grip fades out.
        contact_tangent_chunk: Contact slaves per chunk of tangent evaluation.
        mumps_ordering: MUMPS's fill-reducing ordering of the coupled Jacobian.
        output_every: Write the VTX series every this many accepted steps (and at the end of each stage).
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
    max_release_time_s: float = 10.0
    release_max_step_fraction: float = 0.5
    hub_release_time_s: float = 0.1
    kinetic_energy_tol_mJ: float = 1e-8
    equilibrium_residual_tol_N: float = 5e-3
    newton_rtol: float = 1e-4
    newton_atol_N: float = 1e-5
    newton_extra_iterations: int = 12
    dt_min_s: float = 1e-7
    newton_line_search: str = "basic"
    blooming_predictor: bool = True
    approach_predictor: bool = True
    settle_predictor: bool = True
    crimp_predictor: bool = True
    pole_contact_ramp_mm: float = 1.0
    contact_geometric_tangent: bool = False
    wall_tangent_per_step: bool = True
    freeze_idle_wall: bool = True
    max_translation_update_wire_radii: float = 0.25
    free_translation_update_wire_radii: float = 1.0
    newton_stagnation_atol_N: float = 1e-2
    forced_step_residual_N: float = 0.15
    forced_step_below_s: float = 1e-3
    grip_stiffness_N_per_mm: float = 50.0
    grip_ramp_mm: float = 0.5
    contact_tangent_chunk: int = 65536
    mumps_ordering: str = "qamd"
    output_every: int = 10

    def __post_init__(self) -> None:
        if not (isinstance(self.wires_per_layer, int) and 4 <= self.wires_per_layer <= 200):
            raise InputError(f"wires_per_layer must be an integer in [4, 200], got {self.wires_per_layer!r}")
        if self.friction not in FRICTION_CASES:
            raise InputError(f"friction must be one of {', '.join(FRICTION_CASES)}, got {self.friction!r}")
        if not (self.hold_time_s >= 0.0):
            raise InputError(f"hold_time_s must be >= 0, got {self.hold_time_s!r}")
        if not (math.isfinite(self.hub_release_time_s) and 0.0 <= self.hub_release_time_s <= self.release_time_s):
            raise InputError("hub_release_time_s must lie in [0, release_time_s] (0: release the hub at once), got "
                             f"{self.hub_release_time_s!r}")
        if not (0.0 < self.release_max_step_fraction <= 1.0):
            raise InputError("release_max_step_fraction must lie in (0, 1], got "
                             f"{self.release_max_step_fraction!r}")
        positive = ("max_element_length_mm", "proximal_zone_half_angle_deg", "catheter_radius_mm", "catheter_wall_mm",
                    "rayleigh_alpha_per_s", "d1_damping_factor", "wire_wire_penalty_scale", "catheter_penalty_scale", "wall_penalty_scale",
                    "max_penetration_wire_radii", "axial_step_mm", "crimp_time_s", "crimp_settle_time_s",
                    "settle_time_s", "approach_time_s", "blooming_time_s", "release_time_s", "max_release_time_s",
                    "kinetic_energy_tol_mJ", "equilibrium_residual_tol_N", "newton_rtol", "newton_atol_N", "dt_min_s", "grip_stiffness_N_per_mm",
                    "grip_ramp_mm", "pole_contact_ramp_mm", "forced_step_below_s")
        if not (math.isfinite(self.free_translation_update_wire_radii) and self.free_translation_update_wire_radii >= 0):
            raise InputError("free_translation_update_wire_radii must be >= 0, got "
                             f"{self.free_translation_update_wire_radii!r}")
        if not (math.isfinite(self.max_translation_update_wire_radii) and self.max_translation_update_wire_radii >= 0):
            raise InputError("max_translation_update_wire_radii must be >= 0 (0: no cap), got "
                             f"{self.max_translation_update_wire_radii!r}")
        if not (math.isfinite(self.forced_step_residual_N) and self.forced_step_residual_N >= 0):
            raise InputError(f"forced_step_residual_N must be >= 0 (0: off), got {self.forced_step_residual_N!r}")
        if not (math.isfinite(self.newton_stagnation_atol_N) and self.newton_stagnation_atol_N >= 0):
            raise InputError(f"newton_stagnation_atol_N must be >= 0, got {self.newton_stagnation_atol_N!r}")
        for n in positive:
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"DeploymentParameters.{n} must be a positive number, got {v!r}")
        for n in ("rayleigh_beta_s", "early_mu", "contact_smoothing_wire_radii"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"DeploymentParameters.{n} must be a number >= 0, got {v!r}")
        for n in ("release_height_mm", "hub_final_offset_mm"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"DeploymentParameters.{n} must be a finite number, got {v!r}")
        if self.max_release_time_s < self.release_time_s:
            raise InputError("max_release_time_s must be at least release_time_s")
        if self.wall_edge_length_mm is not None and not (0.05 <= self.wall_edge_length_mm <= 2.0):
            raise InputError(f"wall_edge_length_mm must lie in [0.05, 2] mm, got {self.wall_edge_length_mm}")
        if not (isinstance(self.contact_tangent_chunk, int) and not isinstance(self.contact_tangent_chunk, bool)
                and self.contact_tangent_chunk >= 1):
            raise InputError(f"contact_tangent_chunk must be an integer >= 1, got {self.contact_tangent_chunk!r}")
        if self.mumps_ordering not in MUMPS_ORDERINGS:
            raise InputError(f"mumps_ordering must be one of {', '.join(MUMPS_ORDERINGS)}, got {self.mumps_ordering!r}")
        if self.newton_line_search not in ("basic", "bt", "l2", "cp"):
            raise InputError(f"newton_line_search must be basic, bt, l2 or cp, got {self.newton_line_search!r}")
        if not (isinstance(self.newton_extra_iterations, int) and self.newton_extra_iterations >= 0):
            raise InputError(f"newton_extra_iterations must be an integer >= 0, got {self.newton_extra_iterations!r}")
        for n in ("blooming_predictor", "approach_predictor", "settle_predictor", "crimp_predictor",
                  "contact_geometric_tangent", "wall_tangent_per_step", "freeze_idle_wall"):
            if not isinstance(getattr(self, n), bool):
                raise InputError(f"DeploymentParameters.{n} must be True or False, got {getattr(self, n)!r}")
        if not (isinstance(self.output_every, int) and self.output_every >= 1):
            raise InputError("output_every must be an integer >= 1")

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
                                 wire_wire_penalty_scale=0.3, max_translation_update_wire_radii=0.5),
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
