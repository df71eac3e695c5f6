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

    Attributes:
        preset: Name of the preset these values came from (for the record).
        wires_per_layer: Wires in each of the two layers (paper: 72).
            ``quick``: 8. With 12 its Case I run took 3290-3411 Newton
            iterations and 10-11 minutes beside other jobs (commits e3c9e64
            and 05de3a6), over the preset's 5-minute target; with 8, 2908
            iterations in 4.7 minutes alone on the machine (5.9 beside the
            MPI test suite), seated at rest (docs/deploy.md, "Measured
            deployments"; benchmarks/results/deploy_quick_I.json).
        max_element_length_mm: Longest braid element (resolution).
        proximal_zone_half_angle_deg: Proximal pole zone of the deployed braid
            (``BraidParameters.proximal_zone_half_angle_deg``, default 15 there):
            inside it the wires converge on the hub and wire-wire contact is
            off. 25 degrees here (about 1.5 mm of wire, the length of a marker
            band): with 15 and no stiffness-proportional damping the crimped
            wires of the 2 x 4 braid pile up on the axis just outside the zone
            and the release stalls; with ``rayleigh_beta_s`` both run, 25
            about 1.5 times faster (docs/deploy.md).
        catheter_radius_mm: Inner radius of the microcatheter lumen.
        catheter_wall_mm: Catheter wall thickness (rounded tip of half of it).
        release_height_mm: Catheter tip height above the neck plane, along
            the neck normal (into the sac), at the start of the blooming.
        hub_final_offset_mm: Where the hub is driven to by the end of the
            blooming, along the neck normal from the neck centre (negative:
            on the vessel side of the neck plane).
        friction: The paper's friction case of the final seating
            (``p0 p1 p1d1 p3d1 p5d1 r``).
        early_mu: Friction coefficient of every pair during crimping,
            approach and blooming ("low friction in early release").
        wall_edge_length_mm: Target edge length of the wall mesh of a
            bundled case (``None``: the case's default; an anatomy folder
            keeps its own mesh). ``quick``: 1.0 mm, 1054 triangles on Case I
            instead of 3616 at the default 0.47 mm mean edge: the wall's
            block held 62 % of the flops of each factorization of the
            coupled matrix at 0.7 mm (2016 triangles; measured on a
            Jacobian of the Case I blooming), and 1.0 mm took the Case I
            ``quick`` run from 0.18 to 0.14 s per Newton iteration of the
            blooming (docs/deploy.md).
        rayleigh_alpha_per_s: Device mass-proportional damping (a viscous
            drag ``alpha rho A`` per unit wire length): the regularization of
            the quasi-static release.
        rayleigh_beta_s: Device stiffness-proportional damping ``beta`` (a
            viscous stress ``beta C`` on the strain rates). 0.01 s: on the way
            onto the crimped shape the twist of the wires snaps half-way
            without it (see :mod:`contour_fenicsx.deploy.crimp`), and the
            settling of the 2 x 12 braid in the catheter failed at its first
            step down to 3e-7 s without it (``bench_release.py
            --wires-per-layer 12`` at commit 9b182b6, where only the drive
            had it); with it the whole crimp takes 126 steps, 64 s
            (results/release_2x12.json, docs/deploy.md).
        d1_damping_factor: Multiplies ``rayleigh_alpha_per_s`` for the
            ``d1`` friction cases (the paper's "added damping").
        contact_smoothing_wire_radii: Width of the C1 penalty onset
            (``ContactLaw.smoothing_mm``) in wire radii.
        wire_wire_penalty_scale, catheter_penalty_scale, wall_penalty_scale:
            Factors on the default penalties of docs/contact.md. Catheter
            x 0.1: with x 0.01 the wires near the hub pressed into the
            retracting catheter tip beyond the penetration bound 1 mm before
            the end of a free-space retraction (2 x 4 braid). Wire-wire
            x 0.3 for the ``full`` preset: with x 0.1 the packed legs of a
            two-rank run reached the bound (0.5 wire radii) at t = 1.2045 s
            of the blooming and every step was cut; with x 0.3 the same run
            passed it at 5.1e-3 mm and settled and approached in 65 instead of
            157 Newton iterations (docs/deploy.md).
        max_penetration_wire_radii: Converged steps that penetrate deeper
            (in wire radii) are rejected and cut.
        axial_step_mm: Largest catheter tip or hub travel per step during
            approach and blooming. ``quick``: 0.1 mm; on Case I it took the
            blooming from 387 steps and 3374 Newton iterations to 293 and
            2894 (the steps of its second half are shorter anyway, set by
            convergence).
        crimp_time_s: Duration of the drive onto the crimped shape (stage 0,
            part one; 40 steps).
        crimp_settle_time_s: Settling against the catheter after the crimp
            (stage 0, part two). The reactions of the prescribed centrelines
            that held the wires on the crimped shape are applied as loads
            fading out over its first half
            (:class:`~contour_fenicsx.deploy.grip.ReactionRelease`), so the
            wires come free gradually (2 x 12: 125 steps and 512 Newton
            iterations for the whole crimp, against 126 and 536 when they
            came free at once).
        settle_time_s, approach_time_s, blooming_time_s,
            release_time_s: Stage durations (pseudo-seconds).
        hold_time_s: At the end of the blooming the pusher stops and the
            device comes to rest with the hub held for this long, before the
            pole release (0: release at once).
        release_max_step_fraction: Largest step of the release as a fraction
            of ``release_time_s`` (steps grow there while Newton converges
            easily: the overdamped device creeps towards its seat).
        hub_release_time_s: The pusher lets go of the hub gradually over
            this time at the start of the pole release: the hub condition's
            reaction is applied to the freed hub as a load that fades to
            zero (:class:`~contour_fenicsx.deploy.grip.ReactionRelease`). 0: the
            condition is removed at once (measured on two ranks, 2 x 4
            braid: the hub's 4.4 N reaction then came free in one step and
            Newton failed at every step size down to 4e-6 s).
        max_release_time_s: Longest final settling before the run counts as
            not in equilibrium.
        kinetic_energy_tol_mJ: Equilibrium threshold on the kinetic energy.
        equilibrium_residual_tol_N: Equilibrium threshold on the 2-norm of
            the static residual of the final state
            (:meth:`~contour_fenicsx.deploy.system.DeviceSystem.equilibrium_residual`).
        newton_rtol: Relative Newton tolerance (on the first residual of the
            step). With friction the residual of a step in the crimped state
            stagnates at 1e-4 to 1e-3 of the first one (stick/slip changes
            between iterations; measured on the 2 x 12 crimp, 21 N first
            residual, 2e-3 N plateau); without friction it converges.
        newton_atol_N: Absolute Newton tolerance on the residual 2-norm (N and
            N mm over all dofs): 10 uN, about 1 % of a wire's contact force in
            the crimp; below it the contact residual stagnates (measured 7e-5 N
            on the 2 x 4 crimp) while the state no longer changes.
        newton_extra_iterations: Newton iterations beyond the 12 of a step
            while the residual still halves every four iterations
            (``SolverOptions.extra_iterations``): with the cap on vertex
            translations the iterates of a blooming step converge linearly
            (measured on Case I, 2 x 12: all 8 cut steps of the first 2.7 mm
            of blooming stopped at 12 iterations, some of them still
            converging). 0: off.
        dt_min_s: Smallest step before a stage gives up (with a diagnostic).
        newton_line_search: SNES line search of the coupled Newton solve.
        max_translation_update_wire_radii: Largest translation of a wire
            vertex per Newton iteration after the crimp, in wire radii
            (``DeviceSystem(max_translation_update_mm=...)``; 0: no cap).
        free_translation_update_wire_radii: The same cap for wire vertices
            with no contact partner within the search skin
            (``DeviceSystem(free_translation_update_mm=...)``): one skin
            half, 1 wire radius, by default; below
            ``max_translation_update_wire_radii``: the same cap for all.
        contact_geometric_tangent: Keep the normal force's geometric term
            (the gap's curvature) in the contact tangent
            (``ContactOptions.geometric_tangent``). False (default): the
            Gauss-Newton contact tangent. In the blooming the wires leaving
            the catheter tip lie side by side in contact, where that term
            makes the tangent indefinite: Newton proposed updates of 0.1 to
            1.5 mm for them, the cap on vertex translations cut nearly every
            update down to 3.75 um, and Newton crawled. Measured on Case I
            (2 x 12 wires), the 0.05 s of blooming after t = 1.4015 s: 14
            steps and 93 Newton iterations, 37 of them capped, against 27
            steps and 281 iterations, 185 capped, with the full tangent. The
            residual, and so every converged state, is the same.
        wall_tangent_per_step: Assemble the wall's Jacobian rows at the first
            Newton iteration of each step and reuse them for the step's other
            iterations (``SolverOptions.lagged_blocks``: modified Newton on the
            wall; its residual, and so every converged state, stays exact; the
            contact couplings are assembled at every iteration). The wall's
            interior-facet (HHJ) Jacobian cost 61 ms of each assembly on Case I
            with 2016 triangles, against 16 ms for the 2 x 12 wires. Measured
            over 0.03 s of the Case I blooming from a partial checkpoint: the
            same 9 steps and 58 Newton iterations, 17.2 s instead of 22.1 s.
        freeze_idle_wall: Hold the wall out of the Newton solves while it is
            at rest and no wire touches it (``DeviceSystem(freeze_idle_wall=...)``,
            :meth:`~contour_fenicsx.solvers.NonlinearSolver.freeze`): until the
            device reaches the wall, the wall's block is half the flops of each
            factorization of the coupled Jacobian (Case I, ``quick``: 2.2e8
            flops and 1.6e6 factor entries, against 1.1e8 and 8.9e5 without the
            wall's 3210 unknowns, on a Jacobian of the blooming written out
            and factorized on its own). A step whose solution touches the wall
            is solved again with it, so every converged state is one of the
            coupled system.
        pole_contact_ramp_mm: Length along the wires over which wire-wire
            contact fades in next to the pole zones
            (``ContactOptions.exclusion_ramp_mm``): with on/off contact a
            crossing that slid out of the distal pole zone during the
            blooming of a 2 x 4 braid brought a penetration of 0.8 wire radii
            at once and Newton cycled at every step size.
        blooming_predictor: Start each Newton solve of the blooming from the
            last accepted increment scaled to the step
            (:meth:`~contour_fenicsx.deploy.system.DeviceSystem.predict`).
        crimp_predictor: Start each Newton solve of the crimp's settling
            against the catheter (stage 0, part two) from the last accepted
            increment scaled to the step. There the wires spring out against
            the lumen as the held shape's reactions fade, and from the
            committed shape the stiffness-proportional damping force jumps by
            twice its value: on the `full` device (two ranks) the first
            residuals grew from 75 to 343 N while the step fell from 1e-4 to
            1e-5 s, and 7 of its first 25 step attempts diverged.
        settle_predictor: Start each Newton solve of the settling in the
            anatomy (stage 1) from the last accepted increment scaled to the
            step. The crimped device is still creeping there under the
            stiffness-proportional damping, and from the committed shape the
            damping force jumps by twice its value (see
            :meth:`~contour_fenicsx.deploy.system.DeviceSystem.predict`).
        approach_predictor: Start each Newton solve of the approach from the
            rigid translation of the device by the hub's increment plus the
            last increment's deformation (its steps are one rigid translation
            of device and catheter, with the creep): from the
            committed state the grip springs meet the hub's prescribed jump,
            and with the cap on vertex translations per Newton iteration a
            0.05 mm step needs more than 12 iterations (the step is cut).
            Case I, 2 x 12: 2 steps and 8 Newton iterations (4.1 s), against
            8 steps with 4 cuts and 78 iterations (22.5 s) with the
            last-increment predictor of the blooming.
        forced_step_residual_N, forced_step_below_s: A step that Newton does
            not converge at step sizes below ``forced_step_below_s`` is
            accepted when its residual is at most ``forced_step_residual_N``
            (``StepperOptions.accept_residual``): the history marks it
            (``forced``) and ``metrics.json`` counts them. Measured: in
            the blooming of a 2 x 4 braid the residual cycled between 2.7e-2
            and 8.8e-2 N at every step size while a point contact 0.8 wire
            radii deep at the junction of two centreline pieces appeared and
            vanished between iterates (the piece pair past the junction, which
            should take it over, gave no record; the cause is open). 0
            switches it off.
        newton_stagnation_atol_N: A Newton solve whose residual stagnates
            below this value counts as converged
            (``SolverOptions.stagnation_atol``): in the release Newton cycles
            between two contact states of touching wires with a residual of
            7e-4 N (2 x 4 braid) and no step size ends the cycle. 0 switches
            it off. The history records every step's final residual.
        grip_stiffness_N_per_mm: Stiffness of the catheter's grip on each
            crimped vertex (:class:`~contour_fenicsx.deploy.grip.CatheterGrip`).
        grip_ramp_mm: Length before the catheter tip over which the grip
            fades out.
        contact_tangent_chunk: Contact slaves per chunk of tangent
            evaluation (``ContactOptions.tangent_chunk``). When every list
            fits in one chunk, the residual's contact evaluation computes the
            tangents too and the Jacobian of the same iterate reuses them
            (``ContactOptions.tangent_with_residual``): one evaluation per
            Newton iteration instead of two. The engine's default, 4096,
            is below the 2 x 72 device's wire segments; with 65536 one
            blooming step of it (15 Newton iterations, from the checkpoint of
            ``runs/full-I-v2`` at t = 1.2575 s) spent 16.6 s instead of 25.2 s
            in contact, with a peak of 2.0 GB (docs/deploy.md).
        mumps_ordering: MUMPS's fill-reducing ordering of the coupled
            Jacobian (``SolverOptions.mumps_ordering``). QAMD: its analysis is
            cheap, and MUMPS analyses anew at most Newton iterations of a
            contact problem. The ``full`` preset orders with METIS: on a
            Jacobian of its blooming (125858 unknowns, 3.6e6 nonzeros; the
            matrix of ``runs/full-I-v2`` at t = 1.2575 s, written out and
            factorized on its own) QAMD's factors held 9.2e7 entries and took
            2.6e11 flops, 7.0 s to factorize; METIS's 4.8e7 and 6.0e10 flops,
            2.2 s, and 2.6 s with its analysis. On the 2 x 12 device (17642
            unknowns) QAMD is the faster: 74 ms against 130 ms with the
            analysis, which follows most factorizations (docs/deploy.md).
        output_every: Write the VTX series every this many accepted steps
            (and at the end of each stage).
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
    # 2 x 72 wires x 2 passes of 30 um in the lumen: 0.20 mm^2 of wire in the 0.22 mm^2 lumen of a
    # 0.021" catheter (packing 0.9, impossible); the 0.027" catheter gives 0.55.
    # The full device's nine rings of crimped legs press on the catheter together: with the catheter penalty x 0.1
    # the wire-catheter penetration crept to its bound (0.5 wire radii) in the settling and the approach's steps
    # fell to 1e-5 s; with x 1 Newton stalled at 0.1-0.17 N (contact states of the 144 packed wires), above the
    # 1e-2 N stagnation acceptance; with both changes the approach took 2 steps (docs/deploy.md). The wire-wire
    # penalty x 0.3: with x 0.1 its packed legs reached the penetration bound in the blooming of a two-rank run.
    # Vertex translations near contact capped at 0.5 wire radii per Newton iteration: from one partial checkpoint
    # of the blooming (t = 1.2462 s), the steps to t = 1.3101 s took 155 Newton iterations against 197 with 0.25
    # (and 2 cut steps) and 140 with 1.0, at the same largest penetration (docs/deploy.md); 0.5 keeps two
    # approaching wires from closing more than one radius between two contact evaluations.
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
