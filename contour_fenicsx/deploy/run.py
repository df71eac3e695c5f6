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

import argparse
import dataclasses
import gc
import logging
import signal
import threading
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import DeploymentParameters, preset
from contour_fenicsx.deploy.resume import prepare_checkpoint_folder
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.deploy_output import DeploymentOutput
from contour_fenicsx.log import get_logger


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["name=value", ...]`` -> ``{name: value}`` with each value converted to its field's type."""
    types = {f.name: f.type for f in fields(DeploymentParameters)}
    out: dict[str, Any] = {}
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


def parameters_from_args(args: argparse.Namespace) -> DeploymentParameters:
    """The :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` of the command line."""
    over = parse_overrides(getattr(args, "overrides", []))
    for k, v in (("wires_per_layer", args.wires_per_layer), ("friction", args.friction),
                 ("release_height_mm", args.release_height)):
        if v is not None:
            over[k] = v
    params = preset(args.preset, **over)  # (preset() passes over None values: options not given)
    unset: dict[str, Any] = {k: None for k, v in over.items() if v is None}  # --set NAME=none: back to the default of None
    return dataclasses.replace(params, **unset) if unset else params


def _stop_on_sigterm(dep: Deployment) -> Any:
    """Let SIGTERM stop ``dep`` after its current step, with a partial checkpoint; return the old handler.

    ``None`` (nothing installed) outside the main thread, where Python cannot set signal handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        dep.stop_requested = True
        get_logger("deploy").warning("deploy: SIGTERM: stopping after the current step (partial checkpoint)")

    return signal.signal(signal.SIGTERM, handler)


def run_from_cli(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Run the staged deployment of ``args`` into ``out`` (a :class:`~contour_fenicsx.io.ResultDir`)."""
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
        prepare_checkpoint_folder(ck, params, resume=args.resume, comm=comm)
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
