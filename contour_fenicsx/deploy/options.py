"""The solver, stepper and contact settings of a deployment, from its :class:`DeploymentParameters`.

One place for every option the parameters set in the numerics: the Newton
options of the coupled system (:func:`solver_options`, over the base of
:func:`coupled_solver_options`), the adaptive stepper of a stage
(:func:`stepper_options`), the contact laws (:func:`contact_laws`) and the
contact search (:func:`contact_options`). All are pure functions of their
arguments.
"""

from __future__ import annotations

import dataclasses

from contour_fenicsx.contact import WIRE_CATHETER, WIRE_WALL, WIRE_WIRE, ContactOptions, default_laws
from contour_fenicsx.contact.laws import ContactLaws
from contour_fenicsx.deploy.protocol import DeploymentParameters
from contour_fenicsx.solvers import SolverOptions, StepperOptions


def coupled_solver_options(beam_defaults: SolverOptions) -> SolverOptions:
    """The beam's tolerances on an AIJ matrix factorized by MUMPS (contact needs both).

    A Newton iteration whose residual grows 1000-fold stops the solve (the
    stepper cuts the step): diverging iterates of soft wires in contact reach
    positions far outside the device, where a contact candidate rebuild is
    costly. MUMPS factorizes the Jacobian's nonzeros only (most contact
    entries of the pattern are pairs of the search skin out of contact) and
    orders with QAMD, whose analysis is cheap: the pattern changes at most
    Newton iterations as contacts come and go, and MUMPS analyses each new one.

    Args:
        beam_defaults: The beam model's own options (``BeamModel.default_solver_options()``).

    Returns:
        The base options of the coupled system.
    """
    b = beam_defaults
    return SolverOptions(linear_solver="mumps", matrix_type="aij", atol=max(b.atol, 1e-11), rtol=1e-9,
                         update_atol=b.update_atol, max_iterations=12, line_search="basic",
                         divergence_tolerance=1e3, factor_nonzeros_only=True, mumps_ordering="qamd")


def solver_options(params: DeploymentParameters, beam_defaults: SolverOptions, *, wall: bool) -> SolverOptions:
    """Newton options of a deployment's coupled system.

    Args:
        params: The deployment parameters (tolerances, line search, ordering, wall tangent).
        beam_defaults: The beam model's own options (``BeamModel.default_solver_options()``).
        wall: Whether the wall is the system's second unknown (its Jacobian block may be lagged).

    Returns:
        :func:`coupled_solver_options` with the parameters' Newton settings.
    """
    p = params
    return dataclasses.replace(coupled_solver_options(beam_defaults), atol=p.newton_atol_N, rtol=p.newton_rtol,
                               line_search=p.newton_line_search,
                               stagnation_atol=p.newton_stagnation_atol_N, break_cycles=True,
                               extra_iterations=p.newton_extra_iterations,
                               lagged_blocks=(1,) if wall and p.wall_tangent_per_step else (),
                               mumps_ordering=p.mumps_ordering)


def crimp_solver_options(params: DeploymentParameters, beam_defaults: SolverOptions) -> SolverOptions:
    """Newton options of the crimp's settling against the catheter (no wall).

    Args:
        params: The deployment parameters.
        beam_defaults: The beam model's own options (``BeamModel.default_solver_options()``).

    Returns:
        :func:`solver_options` without a wall, with ``crimp_line_search``: full Newton steps of the packed
        wires cycle there (docs/deploy.md, "Parameters").
    """
    return dataclasses.replace(solver_options(params, beam_defaults, wall=False), line_search=params.crimp_line_search)


def stepper_options(params: DeploymentParameters, *, dt_max: float, dt_initial: float | None = None) -> StepperOptions:
    """Adaptive step control of one stage segment.

    Args:
        params: The deployment parameters (smallest step, forced-step acceptance).
        dt_max: Largest step of the segment (already capped at its span).
        dt_initial: First step (``None``: ``dt_max``); capped at ``dt_max``.

    Returns:
        The stepper options.
    """
    return StepperOptions(dt_initial=min(dt_initial or dt_max, dt_max), dt_min=min(params.dt_min_s, dt_max),
                          dt_max=dt_max, grow=1.5, shrink=0.5, easy_iterations=6,
                          accept_residual=params.forced_step_residual_N,
                          accept_below_dt=params.forced_step_below_s)


def contact_laws(params: DeploymentParameters, *, wire_radius_mm: float) -> ContactLaws:
    """The contact laws of the crimp, approach and blooming (every pair at ``early_mu``).

    Args:
        params: The deployment parameters (penalty scales, smoothing, early friction).
        wire_radius_mm: The wire radius.

    Returns:
        Laws per pair type, with the scaled penalties and the C1 onset width.
    """
    p = params
    laws = default_laws(wire_radius_mm=wire_radius_mm, mu=p.early_mu)
    laws.scale_penalties(p.wire_wire_penalty_scale, pair_types=[WIRE_WIRE])
    laws.scale_penalties(p.catheter_penalty_scale, pair_types=[WIRE_CATHETER])
    laws.scale_penalties(p.wall_penalty_scale, pair_types=[WIRE_WALL])
    g0 = p.contact_smoothing_wire_radii * wire_radius_mm
    for k in laws.pair_types():
        laws.set(k, dataclasses.replace(laws[k], smoothing_mm=g0))
    return laws


def contact_options(params: DeploymentParameters) -> ContactOptions:
    """The contact search and tangent options of a deployment.

    Args:
        params: The deployment parameters (pole contact ramp, geometric tangent, tangent chunk).

    Returns:
        The contact options.
    """
    return ContactOptions(exclusion_ramp_mm=params.pole_contact_ramp_mm,
                          geometric_tangent=params.contact_geometric_tangent,
                          tangent_chunk=params.contact_tangent_chunk,
                          relative_rebuild=params.contact_relative_rebuild)
