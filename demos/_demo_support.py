"""Shared pieces of the deployment demos in this folder (a helper module, not a demo).

Every demo builds or imports an anatomy, explains its neck, sets up the
deployment parameters from a preset, runs the staged deployment and reads
its metrics. The steps that differ from demo to demo (the anatomy and what
to say about it) live in the demo files; what is the same for all of them
lives here:

* :func:`demo_parser`: the command-line options every demo takes;
* :func:`deployment_parameters`: the
  :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` of those
  options (a preset with some fields changed), and :func:`deploy_options`,
  the same parameters as options of ``contour-fenicsx deploy``;
* :func:`neck_geometry`: figures of the neck plane, the rim, the sac and the
  catheter axis that decide the release height;
* :func:`run_deployment`: the deployment through
  :func:`contour_fenicsx.cli.main`, checked to have run with exactly the
  parameters the demo explained;
* :func:`interpret`: what the metrics mean for the stage the run stopped
  after.

Everything here runs on every rank of ``MPI.COMM_WORLD``; only rank 0 prints
and writes the demo's own files.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

import contour_fenicsx  # first: it imports dolfinx_solver, which dolfinx and petsc4py need before them
from contour_fenicsx import tags
from contour_fenicsx.contact.laws import FRICTION_CASES
from contour_fenicsx.deploy.driver import STAGES
from contour_fenicsx.deploy.protocol import PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.run import parse_overrides
from contour_fenicsx.errors import ContourError
from contour_fenicsx.io import atomic_write_json, to_jsonable
from contour_fenicsx.meshes.braid import BraidParameters
from contour_fenicsx.meshes.surface_checks import ray_crossings

#: What ``--fast`` means: the reduced braid of tests/test_deploy_run.py (2 x 4 wires, a shorter settling in the
#: catheter) and only the stages up to the approach (crimp, settle, approach: the device is still in the
#: catheter, its tip at the release height). About 10-15 s of deployment on one rank.
FAST_WIRES_PER_LAYER = 4
FAST_SETTINGS = ("crimp_settle_time_s=0.0005",)
FAST_STOP_AFTER = "approach"
#: The catheter tip must stay this far (mm) from the sac wall ahead of it along the neck axis (the library's
#: own check uses the dome point's height, which overstates the room where the dome lies off the axis).
TIP_WALL_CLEARANCE_MM = 0.5
#: Name of the demo's own summary file in ``--out`` (geometry, parameters, metrics, interpretation).
SUMMARY_JSON = "demo_summary.json"
#: Device diameter (mm) of the braid every preset builds.
DEVICE_DIAMETER_MM = BraidParameters().device_diameter_mm


class DemoError(Exception):
    """A demo cannot go on; ``exit_code`` is what its ``main`` returns."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


#: The errors a demo's ``main`` turns into a message and an exit status (the package's own say what to change).
DEMO_ERRORS = (DemoError, ContourError)


# ---------------------------------------------------------------------------
# printing (rank 0)
# ---------------------------------------------------------------------------


def say(comm, text: str = "", *, indent: str = "") -> None:
    """Print ``text`` on rank 0, wrapped to 100 columns (each paragraph separately)."""
    if comm.rank != 0:
        return
    paragraphs = text.split("\n") if text else [""]
    for par in paragraphs:
        print(textwrap.fill(par, width=100, initial_indent=indent, subsequent_indent=indent + "  ")
              if par else "", flush=True)


def heading(comm, text: str) -> None:
    """Print a section heading on rank 0."""
    say(comm)
    say(comm, f"== {text} ==")


def fail(comm, exc: BaseException) -> int:
    """Print a demo's error on rank 0 (stderr) and return its exit status."""
    code = exc.exit_code if isinstance(exc, (DemoError, ContourError)) else 1
    if comm.rank == 0:
        sys.stderr.write(f"demo: error: {exc}\n")
        sys.stderr.flush()
    return code


# ---------------------------------------------------------------------------
# options and parameters
# ---------------------------------------------------------------------------


def demo_parser(description: str, *, default_out: str, defaults: dict | None = None) -> argparse.ArgumentParser:
    """The options every demo takes (a demo adds its own to the returned parser).

    Args:
        description: The ``--help`` text (the demo's docstring).
        default_out: Default of ``--out``.
        defaults: The demo's own changes to the preset (as passed to
            :func:`deployment_parameters`), for the help text.
    """
    defaults = defaults or {}
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=tuple(PRESETS), default="quick",
                   help="resolution preset of the deployment (default quick: 2 x 8 wires)")
    p.add_argument("--wires-per-layer", type=int, default=None, metavar="N",
                   help="wires in each of the two braid layers (default: "
                        + (f"{defaults['wires_per_layer']} in this demo)" if "wires_per_layer" in defaults
                           else "the preset's)"))
    p.add_argument("--release-height", type=float, default=None, metavar="H",
                   help="catheter tip height above the neck plane at the start of the blooming, mm (default: the "
                        "preset's, 1 mm)")
    p.add_argument("--friction", choices=tuple(FRICTION_CASES), default=None,
                   help="friction case of the pole release (default: the preset's, p1)")
    p.add_argument("--stop-after", choices=STAGES, default=None, metavar="STAGE",
                   help=f"last stage to run: {', '.join(STAGES)} (default: all)")
    p.add_argument("--set", action="append", default=[], dest="overrides", metavar="NAME=VALUE",
                   help="change one field of DeploymentParameters (repeatable), e.g. crimp_settle_time_s=0.0005"
                        + "".join(f"; this demo sets {k}={v!r}" for k, v in defaults.items() if k != "wires_per_layer"))
    p.add_argument("--fast", action="store_true",
                   help=f"a quick check: --wires-per-layer {FAST_WIRES_PER_LAYER} --stop-after {FAST_STOP_AFTER} "
                        f"--set {' --set '.join(FAST_SETTINGS)} (options given explicitly win)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--out", default=default_out, metavar="DIR", help=f"result folder (default {default_out})")
    return p


def deployment_parameters(args: argparse.Namespace, *, defaults: dict | None = None) -> DeploymentParameters:
    """The deployment parameters of a demo's options.

    Args:
        args: The parsed options of :func:`demo_parser`.
        defaults: The demo's own changes to the preset, applied before the
            options (which win).

    Raises:
        contour_fenicsx.errors.InputError: for a bad ``--set`` or a value the parameters refuse.
    """
    over = dict(defaults or {})
    if args.fast:
        over["wires_per_layer"] = FAST_WIRES_PER_LAYER
        over.update(parse_overrides(list(FAST_SETTINGS)))
    over.update(parse_overrides(args.overrides))
    for name, value in (("wires_per_layer", args.wires_per_layer), ("friction", args.friction),
                        ("release_height_mm", args.release_height)):
        if value is not None:
            over[name] = value
    return preset(args.preset, **over)


def stop_after(args: argparse.Namespace) -> str | None:
    """The last stage to run (``None``: all of them)."""
    if args.stop_after is not None:
        return args.stop_after
    return FAST_STOP_AFTER if args.fast else None


def _option_text(value) -> str:
    """A parameter value as ``contour-fenicsx deploy --set`` reads it back."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def deploy_options(params: DeploymentParameters) -> list[str]:
    """``params`` as options of ``contour-fenicsx deploy``.

    ``--preset`` names the preset, the wire count, release height and
    friction case get their own options, and every other field that differs
    from the preset becomes a ``--set NAME=VALUE`` (values written so that
    the command line reads them back exactly).
    """
    base = PRESETS[params.preset].as_dict()
    opts = ["--preset", params.preset, "--wires-per-layer", str(params.wires_per_layer),
            "--release-height", _option_text(float(params.release_height_mm)), "--friction", params.friction]
    for name, value in params.as_dict().items():
        if name in ("preset", "wires_per_layer", "release_height_mm", "friction") or value == base[name]:
            continue
        opts += ["--set", f"{name}={_option_text(value)}"]
    return opts


def explain_parameters(comm, params: DeploymentParameters) -> None:
    """Print the parameters that shape a deployment most, with what they do."""
    case = FRICTION_CASES[params.friction]
    base = PRESETS[params.preset]
    changed = [k for k, v in params.as_dict().items() if k != "preset" and v != getattr(base, k)]
    heading(comm, f"Deployment parameters (preset {params.preset!r})")
    say(comm, f"wires: 2 x {params.wires_per_layer} (the real device has 2 x 72; every wire runs from the hub "
              f"up into the sac and back, so fewer wires deploy much faster but leave wider gaps at the neck), elements of at most "
              f"{params.max_element_length_mm} mm, {DEVICE_DIAMETER_MM:g} mm device.", indent="  ")
    say(comm, f"catheter: lumen radius {params.catheter_radius_mm:.4f} mm; the crimped device travels in it along "
              f"the neck normal.", indent="  ")
    say(comm, f"release height: {params.release_height_mm:g} mm above the neck plane, where the catheter tip "
              f"stands when the blooming starts; the sheath then retracts while the pusher drives the hub to "
              f"{abs(params.hub_final_offset_mm):g} mm {'below' if params.hub_final_offset_mm < 0 else 'above'} "
              f"the neck centre, where it is let go.",
        indent="  ")
    say(comm, f"friction of the pole release: {case.name} ({case.description}; mu = {case.mu:g}"
              f"{', stick only' if case.stick_only else ''}{', added device damping' if case.added_damping else ''}"
              f"); mu = {params.early_mu:g} on every pair before it (low friction in the early release).",
        indent="  ")
    say(comm, f"equilibrium of the seated device: kinetic energy <= {params.kinetic_energy_tol_mJ:g} mJ and static "
              f"residual <= {params.equilibrium_residual_tol_N:g} N, the release running up to "
              f"{params.max_release_time_s:g} s of pseudo-time until both hold.", indent="  ")
    if changed:
        say(comm, "changed from the preset: " + ", ".join(f"{k}={getattr(params, k)!r}" for k in changed),
            indent="  ")


# ---------------------------------------------------------------------------
# geometry of the neck and the catheter axis
# ---------------------------------------------------------------------------


def neck_geometry(anatomy, params: DeploymentParameters) -> dict:
    """Figures of the neck, the sac and the catheter axis of ``anatomy`` (mm, mm^2, mm^3, degrees).

    The catheter runs along the neck normal through the neck centre. Keys:
    ``rim_length_mm`` and ``neck_diameter_mm`` (= L / pi), ``neck_extents_mm``
    (the rim's widths along its principal directions in the neck plane,
    largest first), ``rim_planarity_mm`` (largest distance of a rim vertex
    from the neck plane), ``dome_height_mm`` (the dome point above the
    plane), ``dome_off_axis_deg`` (angle between the neck normal and the
    direction to the dome point), ``axis_depth_mm`` (distance from the neck
    centre along the normal to the sac wall ahead: the room the catheter tip
    has), ``axis_exit_behind_mm`` (distance behind the neck at which the
    axis leaves the lumen through the vessel wall; ``None`` when it leaves
    through an open end), ``aspect_ratio`` (dome height / neck diameter),
    ``outlets`` (tag, diameter, height of the centre above the neck plane
    and the component of the outlet's outward normal along the neck normal),
    ``sac_volume_mm3``, ``sac_area_mm2``, ``sac_equivalent_diameter_mm`` (of
    the sphere with the sac's volume), ``device_to_sac`` (device diameter
    over it), ``release_height_mm``, ``hub_final_height_mm`` (where the
    pusher leaves the hub, above the neck plane), ``tip_to_wall_mm`` (room ahead of the
    tip at the release height), and ``release_height_max_mm`` (the largest
    release height that keeps ``TIP_WALL_CLEARANCE_MM`` to the wall along
    the axis and to the dome height, whichever is less).
    """
    s = anatomy.summary()
    neck = anatomy.neck
    if neck is None:
        raise DemoError("the anatomy has no neck: import the surface with a neck plane")
    c = np.asarray(neck.center, float)
    n = np.asarray(neck.normal, float)
    n = n / np.linalg.norm(n)
    rim = anatomy.rim_points
    rel = rim - c
    in_plane = rel - np.outer(rel @ n, n)
    # principal directions of the rim in the neck plane
    _, vecs = np.linalg.eigh(in_plane.T @ in_plane)
    widths = sorted((float(np.ptp(in_plane @ vecs[:, k])) for k in (1, 2)), reverse=True)
    sac = anatomy.cell_tags == tags.SAC
    ahead = ray_crossings(anatomy.points, anatomy.triangles[sac], c, n)
    behind = ray_crossings(anatomy.points, anatomy.triangles[~sac], c, -n)
    dome = np.asarray(neck.dome_point, float) - c
    dome_h = float(dome @ n)
    vol = float(s["sac_volume_mm3"])
    d_eq = (6.0 * vol / math.pi) ** (1.0 / 3.0)
    depth = float(ahead[0]) if len(ahead) else float("nan")
    h = float(params.release_height_mm)
    return {
        "name": anatomy.name,
        "n_triangles": int(s["n_triangles"]),
        "neck_center": c.tolist(),
        "neck_normal": n.tolist(),
        "rim_vertices": int(len(rim)),
        "rim_length_mm": float(s["neck_rim_length_mm"]),
        "neck_diameter_mm": float(s["neck_diameter_mm"]),
        "neck_extents_mm": widths,
        "rim_planarity_mm": float(np.abs(rel @ n).max()),
        "dome_height_mm": dome_h,
        "dome_off_axis_deg": math.degrees(math.acos(min(1.0, dome_h / float(np.linalg.norm(dome))))),
        "axis_depth_mm": depth,
        "axis_exit_behind_mm": float(behind[0]) if len(behind) else None,
        "aspect_ratio": dome_h / float(s["neck_diameter_mm"]),
        "sac_volume_mm3": vol,
        "sac_area_mm2": float(s["sac_area_mm2"]),
        "sac_equivalent_diameter_mm": d_eq,
        "device_to_sac": DEVICE_DIAMETER_MM / d_eq,
        "outlet_diameters_mm": [float(x) for x in s["outlet_diameters_mm"]],
        "outlets": [{"tag": int(o.tag), "diameter_mm": float(o.diameter_mm),
                     "center_height_mm": float((np.asarray(o.center, float) - c) @ n),
                     "normal_along_neck_normal": float(np.asarray(o.normal, float) @ n)} for o in anatomy.outlets],
        "release_height_mm": h,
        "hub_final_height_mm": float(params.hub_final_offset_mm),
        "tip_to_wall_mm": depth - h,
        "release_height_max_mm": min(depth, dome_h) - TIP_WALL_CLEARANCE_MM,
    }


def describe_neck(comm, g: dict) -> None:
    """Print the neck and sac figures of :func:`neck_geometry` that every anatomy has."""
    heading(comm, f"Neck and sac of {g['name']} ({g['n_triangles']} wall triangles)")
    cx, cy, cz = g["neck_center"]
    nx, ny, nz = g["neck_normal"]
    say(comm, f"neck plane: centre ({cx:.2f}, {cy:.2f}, {cz:.2f}) mm, normal ({nx:.3f}, {ny:.3f}, {nz:.3f}) "
              f"into the sac.", indent="  ")
    say(comm, f"rim: a closed chain of {g['rim_vertices']} mesh edges between sac and vessel triangles, "
              f"{g['rim_length_mm']:.2f} mm long (L / pi = {g['neck_diameter_mm']:.2f} mm), "
              f"{g['neck_extents_mm'][0]:.2f} x {g['neck_extents_mm'][1]:.2f} mm across, at most "
              f"{g['rim_planarity_mm']:.1e} mm off the plane.", indent="  ")
    say(comm, f"sac: {g['sac_volume_mm3']:.1f} mm^3 (a sphere of {g['sac_equivalent_diameter_mm']:.2f} mm: the "
              f"{DEVICE_DIAMETER_MM:g} mm device is {g['device_to_sac']:.2f} times that), dome "
              f"{g['dome_height_mm']:.2f} mm above the neck plane and {g['dome_off_axis_deg']:.0f} deg off the "
              f"neck normal, dome height / neck diameter {g['aspect_ratio']:.2f}.", indent="  ")
    behind = g["axis_exit_behind_mm"]
    say(comm, f"catheter axis (the neck normal through the neck centre): the sac wall ahead is "
              f"{g['axis_depth_mm']:.2f} mm away; behind the neck the axis "
              + (f"leaves the lumen through the vessel wall {behind:.2f} mm below the neck plane."
                 if behind is not None else "stays in the lumen and leaves it through an open vessel end."),
        indent="  ")
    say(comm, f"release height {g['release_height_mm']:g} mm: the tip starts the blooming "
              f"{g['tip_to_wall_mm']:.2f} mm short of the wall ahead (room for release heights up to "
              f"{g['release_height_max_mm']:.2f} mm with {TIP_WALL_CLEARANCE_MM:g} mm to spare).", indent="  ")


def check_release_height(g: dict) -> None:
    """Refuse a release height that puts the catheter tip outside the sac or against its wall on the axis."""
    h = g["release_height_mm"]
    if not (0.0 <= h <= g["release_height_max_mm"]):
        raise DemoError(f"release height {h:g} mm puts the catheter tip outside the sac or within "
                        f"{TIP_WALL_CLEARANCE_MM:g} mm of its wall along the neck normal (the wall is "
                        f"{g['axis_depth_mm']:.2f} mm ahead, the dome {g['dome_height_mm']:.2f} mm high); choose "
                        f"--release-height between 0 and {g['release_height_max_mm']:.2f}")


# ---------------------------------------------------------------------------
# the deployment
# ---------------------------------------------------------------------------


def read_json(path: Path, comm) -> dict:
    """A JSON file read on rank 0 and broadcast."""
    data = json.loads(Path(path).read_text()) if comm.rank == 0 else None
    return comm.bcast(data, root=0)


def run_deployment(where: list[str], params: DeploymentParameters, *, out: Path, stop_after: str | None,
                   resume: bool, comm) -> dict:
    """Run the staged deployment with ``params`` into ``out``; return its metrics (every rank).

    The run goes through :func:`contour_fenicsx.cli.main`, the documented and
    tested entry point of ``contour-fenicsx deploy``: one call gives the
    whole run contract (the result folder written atomically with its
    manifest, the checkpoint folder checked against the parameters for
    ``--resume``, ``deploy.log``, SIGTERM stopping with a checkpoint, the
    deployment's MPI objects freed at the same point on every rank). The
    :class:`~contour_fenicsx.deploy.driver.Deployment` class underneath is the
    solver-level interface: driving it directly would mean repeating all of
    that from ``contour_fenicsx/deploy/run.py`` in each demo. Afterwards the
    run's ``parameters.json`` must equal ``params``: the run used exactly the
    parameters the demo explained.

    Args:
        where: The anatomy options (``["--case", "I"]`` or ``["--anatomy", DIR]``).
        params: The deployment parameters.
        out: Result folder.
        stop_after: Last stage to run, or ``None``.
        resume: Continue from the checkpoints in ``out``.
        comm: The world communicator (the command line runs on it).

    Raises:
        DemoError: when the deployment exits with a non-zero status (serially;
            under MPI a failing command line aborts every rank).
        RuntimeError: when the run's parameters differ from ``params``.
    """
    from contour_fenicsx.cli import main as cli_main

    argv = ["deploy", *where, *deploy_options(params), "--out", str(out)]
    if stop_after is not None:
        argv += ["--stop-after", stop_after]
    if resume:
        argv.append("--resume")
    heading(comm, "Deployment")
    say(comm, "the same run from a shell:", indent="  ")
    say(comm, ("mpiexec -n %d " % comm.size if comm.size > 1 else "") + "contour-fenicsx " + shlex.join(argv),
        indent="    ")
    say(comm, "(progress on stderr and in deploy.log)", indent="  ")
    tic = time.perf_counter()
    code = cli_main(argv)
    wall = time.perf_counter() - tic
    if code != 0:
        raise DemoError(f"the deployment exited with status {code} after {wall:.0f} s (see {out}/deploy.log"
                        f"{'; continue with --resume' if code == 75 else ''})", code)
    metrics = read_json(Path(out) / "metrics.json", comm)
    used = read_json(Path(out) / "parameters.json", comm)
    expected = json.loads(json.dumps(to_jsonable(params.as_dict())))
    if used != expected:
        diff = sorted(k for k in set(used) | set(expected) if used.get(k) != expected.get(k))
        raise RuntimeError(f"the deployment ran with other parameters than the demo set up: {diff}")
    metrics["demo_wall_time_s"] = wall
    return metrics


# ---------------------------------------------------------------------------
# the metrics
# ---------------------------------------------------------------------------

#: The metrics every demo prints, with their units.
PRINTED_METRICS = (("eta_cov", ""), ("g_max_mm", "mm"), ("A_contact_eq_mm2", "mm^2"), ("A_contact_final_mm2", "mm^2"),
                   ("u_tip_final_mm", "mm"), ("u_tip_axial_final_mm", "mm"), ("hub_height_above_neck_mm", "mm"),
                   ("max_penetration_history_mm", "mm"), ("kinetic_energy_final", "mJ"),
                   ("residual_norm_final", "N"), ("in_equilibrium", ""))


def print_metrics(comm, m: dict) -> None:
    """Print the main metrics of a run."""
    heading(comm, f"Metrics after stage {m['stopped_after']!r} ({m['n_steps']} steps, {m['newton_iterations']} "
                  f"Newton iterations, {m['demo_wall_time_s']:.0f} s on {m['ranks']} rank(s))")
    for key, unit in PRINTED_METRICS:
        v = m[key]
        text = f"{v:.4g}" if isinstance(v, float) else str(v)
        say(comm, f"{key:28s} {text} {unit}".rstrip(), indent="  ")


def interpret(m: dict, g: dict, params: DeploymentParameters) -> list[str]:
    """Sentences that say what the metrics ``m`` mean for the stage the run stopped after.

    Args:
        m: ``metrics.json`` of the run.
        g: :func:`neck_geometry` of its anatomy.
        params: Its parameters.
    """
    stage = m["stopped_after"]
    x = m["device_extent"]
    r_wire = 0.5 * BraidParameters().wire_diameter_mm
    pen = m["max_penetration_history_mm"]
    lines = []
    if STAGES.index(stage) < STAGES.index("blooming"):
        tip = params.release_height_mm - (1.0 if stage in ("crimp", "settle") else 0.0)
        lines.append(f"Stopped after the {stage}: the device is still crimped in the catheter, whose tip is "
                     f"{tip:g} mm above the neck plane; the highest wire point is {x['max_height_above_neck_mm']:.2f} "
                     f"mm above it and the hub {-m['hub_height_above_neck_mm']:.2f} mm below it.")
        lines.append(f"No wire touches the wall (A_contact = {m['A_contact_final_mm2']:.3g} mm^2) and none reaches "
                     f"the neck rim: eta_cov = {m['eta_cov']:.3g} and g_max = {m['g_max_mm']:.2f} mm, the whole "
                     f"rim ({g['rim_length_mm']:.2f} mm).")
        if x.get("points_beyond_outlets"):
            lines.append(f"{x['points_beyond_outlets']} of the {x['n_points']} wire points lie beyond an open vessel "
                         f"end, in the vessel's continuation that the model leaves out (the catheter is longer "
                         f"than the modelled vessel).")
        if x["points_outside_lumen"] and g["axis_exit_behind_mm"] is not None:
            lines.append(f"{x['points_outside_lumen']} of the {x['n_points']} wire points lie outside the lumen: "
                         f"the part of the crimped device beyond the vessel wall that the straight catheter "
                         f"crosses {g['axis_exit_behind_mm']:.2f} mm below the neck (shielded by the catheter).")
        lines.append(f"u_tip = {m['u_tip_final_mm']:.2f} mm is the pusher travel still ahead: the distance from "
                     f"the hub to where the pusher will let it go, {abs(params.hub_final_offset_mm):g} mm "
                     f"{'below' if params.hub_final_offset_mm < 0 else 'above'} the neck centre.")
        lines.append(f"The equilibrium test is meant for the released device: here the pusher holds the hub and "
                     f"the catheter grips the crimped wires (static residual {m['residual_norm_final']:.2g} N, "
                     f"in_equilibrium = {m['in_equilibrium']}).")
    else:
        covered = m["rim_covered_points"]
        if m["eta_cov"] > 0:
            lines.append(f"eta_cov = {m['eta_cov']:.2f}: the device is in contact with {100 * m['eta_cov']:.0f} % of "
                         f"the neck rim by length ({covered} of {m['rim_points']} rim vertices have a wire within "
                         f"{m['rim_contact_tolerance_mm']:g} mm of the wall around them); the largest uncovered arc "
                         f"is g_max = {m['g_max_mm']:.2f} mm of the {g['rim_length_mm']:.2f} mm rim.")
        else:
            lines.append(f"eta_cov = 0: no wire reaches the neck rim (g_max = {m['g_max_mm']:.2f} mm, the whole "
                         f"rim): the braid bears on the sac wall above the neck and its proximal ends converge on "
                         f"the hub below it; with 2 x {params.wires_per_layer} wires the neck coverage is coarse "
                         f"by construction.")
        lines.append(f"The wires touch the wall over A_contact = {m['A_contact_final_mm2']:.2f} mm^2, "
                     f"{100 * m['A_contact_final_mm2'] / g['sac_area_mm2']:.1f} % of the sac's "
                     f"{g['sac_area_mm2']:.1f} mm^2; {100 * x['fraction_above_neck']:.0f} % of the wire points lie "
                     f"above the neck plane, the highest {x['max_height_above_neck_mm']:.2f} mm (dome "
                     f"{g['dome_height_mm']:.2f} mm).")
        if stage == "blooming":
            lines.append(f"The hub is still held by the pusher at its final position (u_tip = "
                         f"{m['u_tip_final_mm']:.3f} mm): the pole release comes next (--resume).")
        else:
            ax = m["u_tip_axial_final_mm"]
            lines.append(f"After the pusher let go the hub moved u_tip = {m['u_tip_final_mm']:.3f} mm, "
                         f"{abs(ax):.3f} mm {'towards the dome' if ax > 0 else 'back towards the parent vessel'}"
                         f" along the neck normal; it rests {abs(m['hub_height_above_neck_mm']):.2f} mm "
                         f"{'below' if m['hub_height_above_neck_mm'] < 0 else 'above'} the neck plane.")
            if m["in_equilibrium"]:
                lines.append(f"The seated device is in equilibrium: kinetic energy {m['kinetic_energy_final']:.1e} "
                             f"mJ (<= {m['kinetic_energy_tol_mJ']:g}) and static residual "
                             f"{m['residual_norm_final']:.1e} N (<= {m['residual_tol_N']:g}).")
            else:
                lines.append(f"The device is NOT in equilibrium after {params.max_release_time_s:g} s of release: "
                             f"kinetic energy {m['kinetic_energy_final']:.1e} mJ (threshold "
                             f"{m['kinetic_energy_tol_mJ']:g}), static residual {m['residual_norm_final']:.1e} N "
                             f"(threshold {m['residual_tol_N']:g}); the metrics describe a device still moving.")
    lines.append(f"Largest wire penetration over the run {pen:.2e} mm ({pen / r_wire:.2f} wire radii; steps deeper "
                 f"than {params.max_penetration_wire_radii:g} radii are rejected).")
    return lines


def write_summary(out: Path, comm, **content) -> Path:
    """Write the demo's summary (``SUMMARY_JSON`` in ``out``) on rank 0; return its path (every rank)."""
    path = Path(out) / SUMMARY_JSON
    if comm.rank == 0:
        atomic_write_json(path, content)
    comm.barrier()
    return path


def finish(comm, *, demo: str, out: Path, geometry: dict, params: DeploymentParameters, metrics: dict,
           argv: list[str] | None) -> None:
    """Print the metrics and their interpretation, and write the demo's summary."""
    print_metrics(comm, metrics)
    lines = interpret(metrics, geometry, params)
    heading(comm, "What the metrics say")
    for line in lines:
        say(comm, line, indent="  ")
    keys = [k for k, _ in PRINTED_METRICS] + ["stopped_after", "A_neck_eq_mm2", "max_penetration_mm",
                                              "device_extent", "rim_points", "rim_covered_points", "n_steps",
                                              "wall_time_s", "ranks", "n_wires"]
    path = write_summary(out, comm, demo=demo, version=contour_fenicsx.__version__, argv=sys.argv[1:] if argv is None else list(argv),
                         anatomy=geometry, parameters=params.as_dict(),
                         metrics={k: metrics[k] for k in keys}, interpretation=lines)
    say(comm)
    say(comm, f"results in {out}: metrics.json, history.csv, VTX series crimp.bp, device.bp and wall.bp "
              f"(ParaView), checkpoints/, deploy.log, the anatomy in anatomy/ and this summary in {path.name}.")


def world() -> MPI.Comm:
    """The communicator the demos run on."""
    return MPI.COMM_WORLD


__all__ = ["DEMO_ERRORS", "DemoError", "check_release_height", "demo_parser", "deploy_options", "deployment_parameters",
           "describe_neck", "explain_parameters", "fail", "finish", "heading", "interpret", "neck_geometry",
           "run_deployment", "say", "stop_after", "world"]
