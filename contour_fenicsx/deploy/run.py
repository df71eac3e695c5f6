"""``contour-fenicsx deploy`` behind the command line: parameters, checkpoints, outputs, log.

The result folder (``--out``) receives, when the run succeeds, ``metrics.json``,
``history.csv``, the VTX series ``crimp.bp`` (stage 0, braid frame),
``device.bp`` and ``wall.bp`` (stages 1-4, anatomy frame) and
``parameters.json``. While the run goes on, ``deploy.log`` and the stage
checkpoints (``checkpoints/``) are written straight into the folder, so a
run that stops (diverged, killed) keeps its log, its last finished stage and
the last partial checkpoint inside the stage under way (every
``--checkpoint-every`` seconds) for ``--resume``. ``--max-wall-time`` and
SIGTERM stop a run after its current step with a partial checkpoint (exit
status 75).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import logging
import shutil
import signal
import threading
import time
from pathlib import Path

from contour_fenicsx.errors import InputError
from contour_fenicsx.io.results import atomic_write_json
from contour_fenicsx.log import get_logger

#: File in the checkpoint folder with the parameters the checkpoints were written with.
PARAMETERS_FILE = "parameters.json"
#: Parameters that only the pole release uses: a run resumed before the release may change them (the
#: paper's friction study: one blooming, then the release under each friction case).
RELEASE_ONLY = frozenset({"friction", "d1_damping_factor", "release_time_s", "max_release_time_s",
                          "release_max_step_fraction", "kinetic_energy_tol_mJ", "equilibrium_residual_tol_N",
                          "hub_release_time_s"})
#: Parameters of the linear algebra alone (how the Newton systems are factorized, how the contact tangents are
#: evaluated): they change no converged state beyond round-off, so a run may resume with other values at any
#: stage (e.g. checkpoints written before these parameters existed).
LINEAR_ALGEBRA_ONLY = frozenset({"mumps_ordering", "contact_tangent_chunk"})
#: Safeguards and initial guesses of the Newton iterations (how far one iteration may move a wire vertex, where
#: it starts): they change the path of the iterates, not the equations that a converged step satisfies, so a run
#: may resume with other values at any stage (a long run that is found to need fewer iterations need not start
#: again). The change is logged.
NEWTON_PATH_ONLY = frozenset({"max_translation_update_wire_radii", "free_translation_update_wire_radii",
                              "crimp_predictor", "settle_predictor", "approach_predictor", "blooming_predictor"})


def parse_overrides(items: list[str]) -> dict:
    """``["name=value", ...]`` -> ``{name: value}`` with each value converted to its field's type."""
    from dataclasses import fields

    from contour_fenicsx.deploy.protocol import DeploymentParameters

    types = {f.name: f.type for f in fields(DeploymentParameters)}
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in types:
            raise InputError(f"--set {item!r}: expected NAME=VALUE with NAME one of the deployment parameters "
                             f"({', '.join(sorted(types))})")
        t = str(types[name])
        try:
            if t.startswith("bool"):
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(value)
                out[name] = value.lower() in ("true", "1")
            elif t.startswith("int"):
                out[name] = int(value)
            elif t.startswith("float"):
                out[name] = None if value.lower() == "none" and "None" in t else float(value)
            else:
                out[name] = value
        except ValueError:
            raise InputError(f"--set {item!r}: {value!r} is not a valid {t} for {name}") from None
    return out


def parameters_from_args(args):
    """The :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` of the command line."""
    from contour_fenicsx.deploy.protocol import preset

    over = parse_overrides(getattr(args, "overrides", []))
    for k, v in (("wires_per_layer", args.wires_per_layer), ("friction", args.friction),
                 ("release_height_mm", args.release_height)):
        if v is not None:
            over[k] = v
    params = preset(args.preset, **over)  # (preset() passes over None values: options not given)
    unset = {k: None for k, v in over.items() if v is None}  # --set NAME=none: back to the default of None
    return dataclasses.replace(params, **unset) if unset else params


def _prepare_checkpoints(folder: Path, params, *, resume: bool, comm) -> None:
    """Start a fresh checkpoint folder, or check that a resumed one matches the parameters (collective)."""
    error = None
    if comm.rank == 0:
        saved = folder / PARAMETERS_FILE
        if resume:
            if not saved.is_file():
                error = f"--resume: no checkpoints in {folder}; run without --resume to start"
            else:
                old = json.loads(saved.read_text())
                new = params.as_dict()
                diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
                physics = [k for k in diff if k not in LINEAR_ALGEBRA_ONLY | NEWTON_PATH_ONLY]
                release_done = (folder / "release.json").is_file() or (folder / "release.partial.json").is_file()
                if physics and (release_done or not set(physics) <= RELEASE_ONLY):
                    error = (f"--resume: the checkpoints in {folder} were written with other parameters ("
                             + ", ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in physics)
                             + "); use the same options or start again without --resume"
                             + (" (parameters of the pole release alone may change while the release has "
                                "no checkpoint, partial ones included: delete checkpoints/release.* to rerun it)"
                                if set(physics) <= RELEASE_ONLY else ""))
                elif diff:
                    get_logger("deploy").warning(
                        "deploy: resumed with other settings: "
                        + ", ".join(f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in diff))
                    atomic_write_json(saved, new)
        else:
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir(parents=True)
            atomic_write_json(saved, params.as_dict())
    error = comm.bcast(error, root=0)
    if error:
        raise InputError(error)


def _stop_on_sigterm(dep):
    """Let SIGTERM stop ``dep`` after its current step, with a partial checkpoint; return the old handler.

    ``None`` (nothing installed) outside the main thread, where Python cannot set signal handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        dep.stop_requested = True
        get_logger("deploy").warning("deploy: SIGTERM: stopping after the current step (partial checkpoint)")

    return signal.signal(signal.SIGTERM, handler)


def run_from_cli(args, *, out, comm) -> dict:
    """Run the staged deployment of ``args`` into ``out`` (a :class:`~contour_fenicsx.io.ResultDir`)."""
    from contour_fenicsx.anatomy import get_anatomy
    from contour_fenicsx.deploy.driver import Deployment
    from contour_fenicsx.io.deploy_output import DeploymentOutput

    if out is None:
        raise InputError("deploy needs --out DIR")
    every = getattr(args, "checkpoint_every", 600.0)
    limit = getattr(args, "max_wall_time", None)
    Deployment.check_timing(checkpoint_every_s=every, max_wall_time_s=limit)  # before the anatomy is loaded
    params = parameters_from_args(args)
    log = get_logger("deploy")
    handler = None
    if comm.rank == 0:
        handler = logging.FileHandler(out.live("deploy.log"), mode="a" if args.resume else "w")
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%Y-%m-%d %H:%M:%S"))
        get_logger().addHandler(handler)
    try:
        ck = out.live("checkpoints")
        _prepare_checkpoints(ck, params, resume=args.resume, comm=comm)
        edge = params.wall_edge_length_mm
        if args.anatomy:
            if "wall_edge_length_mm" in parse_overrides(getattr(args, "overrides", [])):
                raise InputError("wall_edge_length_mm remeshes a bundled case only; an anatomy folder keeps its own "
                                 "mesh (remesh it with `contour-fenicsx anatomy --edge-length ...`)")
            edge = None  # the preset's wall resolution is for the bundled cases
        anatomy = get_anatomy(args.anatomy or args.case or "I", comm=comm, edge_length_mm=edge)
        log.info("deploy: preset %s, %d x %d wires, friction %s, release height %.2f mm, %s, %d rank(s)%s",
                 params.preset, 2, params.wires_per_layer, params.friction, params.release_height_mm, anatomy.name,
                 comm.size, ", resuming" if args.resume else "")
        sink = DeploymentOutput(out, comm=comm)
        tic = time.perf_counter()
        crimped = getattr(args, "crimped_state", None)
        if crimped is not None and not Path(crimped).is_file():
            raise InputError(f"--crimped-state {crimped}: no such file (an earlier run's checkpoints/crimped_state.npz)")
        dep = Deployment(params, anatomy, comm=comm, checkpoint_dir=ck, sink=sink, crimped_state=crimped,
                         checkpoint_every_s=every, max_wall_time_s=limit)
        previous = _stop_on_sigterm(dep)
        try:
            metrics = dep.run(resume=args.resume, stop_after=getattr(args, "stop_after", None))
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            sink.close()
            dep.close()
            # the deployment's meshes, spaces and solvers sit in reference cycles: collect them now, at the
            # same point on every rank, so that their MPI communicators are freed (several deployments in one
            # process, as in a friction study or the test suite, ran out of them: "Too many communicators")
            del dep
            gc.collect()
        sink.write_history()
        metrics["anatomy"] = anatomy.name
        metrics["resumed"] = bool(args.resume)
        metrics["crimped_state_imported"] = None if crimped is None else str(Path(crimped).resolve())
        metrics["wall_time_this_run_s"] = time.perf_counter() - tic
        out.write_json("metrics.json", metrics)
        out.write_json("parameters.json", params.as_dict())
        log.info("deploy: eta_cov %.3f, g_max %.3f mm, u_tip %.3f mm, max penetration %.2e mm, kinetic energy "
                 "%.2e mJ, residual %.2e N%s", metrics["eta_cov"], metrics["g_max_mm"], metrics["u_tip_final_mm"],
                 metrics["max_penetration_mm"], metrics["kinetic_energy_final"], metrics["residual_norm_final"],
                 f" (stopped after {metrics['stopped_after']})" if metrics["stopped_after"] != "release"
                 else "" if metrics["in_equilibrium"] else " (NOT in equilibrium: see metrics.json)")
        return metrics
    finally:
        if handler is not None:
            get_logger().removeHandler(handler)
            handler.close()
