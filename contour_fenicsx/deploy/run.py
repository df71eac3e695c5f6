"""``contour-fenicsx deploy`` behind the command line: parameters, checkpoints, outputs, log.

The result folder (``--out``) receives, when the run succeeds, ``metrics.json``,
``history.csv``, the VTX series ``crimp.bp`` (stage 0, braid frame),
``device.bp`` and ``wall.bp`` (stages 1-4, anatomy frame),
``parameters.json``, the seated state as data (``final_state.npz``), its
CFD export (``export/``) and, unless ``--no-pictures``, ``seat.png`` and
``history.png`` (see ``docs/outputs.md``). While the run goes on, ``deploy.log`` and the stage
checkpoints (``checkpoints/``) are written straight into the folder, so a
run that stops (diverged, killed) keeps its log, its last finished stage and
the last partial checkpoint inside the stage under way (every
``--checkpoint-every`` seconds) for ``--resume``. ``--max-wall-time`` and
SIGTERM stop a run after its current step with a partial checkpoint (exit
status 75).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import logging
import shlex
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy.crimp_cache import CrimpCache, default_cache_folder
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import (
    FIELD_RANGES,
    PRESET_NAMES,
    PRESETS,
    DeploymentParameters,
    field_problem,
    preset,
)
from contour_fenicsx.deploy.resume import prepare_checkpoint_folder
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.deploy_output import DeploymentOutput
from contour_fenicsx.io.export import (
    EXPORT_DIR,
    FINAL_STATE,
    SeatState,
    save_state,
    state_from_deployment,
    write_export,
)
from contour_fenicsx.io.pictures import HISTORY_PNG, SEAT_PNG, history_png, seat_png
from contour_fenicsx.log import get_logger


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["name=value", ...]`` -> ``{name: value}`` with each value converted to its field's type and range-checked.

    Raises:
        InputError: One line, ``--set NAME=VALUE: <what is wrong>, expected <the range with its unit>``
            (:data:`~contour_fenicsx.deploy.protocol.FIELD_RANGES`), or the names there are.
    """
    types = {f.name: f.type for f in fields(DeploymentParameters)}
    out: dict[str, Any] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or name not in types:
            raise InputError(f"--set {item!r}: expected NAME=VALUE with NAME one of the deployment parameters "
                             f"({', '.join(sorted(types))})")
        if name == "preset":
            raise InputError(f"--set {item}: the preset is chosen with --preset ({', '.join(PRESET_NAMES)})")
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
            what = "switch" if t.startswith("bool") else "integer" if t.startswith("int") else "number"
            raise InputError(f"--set {item}: {value!r} is not a valid {what}, expected "
                             f"{FIELD_RANGES[name].describe()}") from None
        problem = field_problem(name, out[name])
        if problem is not None:
            raise InputError(f"--set {item}: {problem}")
    return out


def parameters_from_args(args: argparse.Namespace) -> DeploymentParameters:
    """The :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` of the command line."""
    over = parse_overrides(getattr(args, "overrides", []))
    for k, v in (("wires_per_layer", args.wires_per_layer), ("friction", args.friction),
                 ("release_height_mm", args.release_height)):
        if v is not None:
            problem = field_problem(k, v)
            if problem is not None:  # (friction: argparse's choices)
                raise InputError(f"--{k.removesuffix('_mm').replace('_', '-')} {v}: {problem}")
            over[k] = v
    params = preset(args.preset, **over)  # (preset() passes over None values: options not given)
    unset: dict[str, Any] = {k: None for k, v in over.items() if v is None}  # --set NAME=none: back to the default of None
    return dataclasses.replace(params, **unset) if unset else params


def command_line(where: list[str], params: DeploymentParameters, *, stop: str | None, out: Path) -> str:
    """The ``contour-fenicsx deploy`` command line of a deployment of ``params`` (:func:`parameters_from_args`'s inverse).

    Args:
        where: The anatomy's options (``["--case", "I"]``, ``["--anatomy", DIR]``).
        params: The deployment parameters: the preset and ``--set`` for each field that differs from it.
        stop: The last stage (``None``: all).
        out: The result folder.

    Returns:
        The command, quoted for a POSIX shell.
    """
    base, words = PRESETS[params.preset].as_dict(), {True: "true", False: "false", None: "none"}
    sets = [f"{k}={words[v] if v is None or isinstance(v, bool) else repr(v) if isinstance(v, float) else v}"
            for k, v in params.as_dict().items() if k not in ("preset", "friction") and v != base[k]]
    return shlex.join(["contour-fenicsx", "deploy", *where, "--preset", params.preset, "--friction", params.friction,
                       *(w for s in sets for w in ("--set", s)), *(["--stop-after", stop] if stop else []), "--out", str(out)])


@dataclass
class RunFolder:
    """What one deployment writes to, inside :func:`result_folder`.

    Attributes:
        folder: The result folder (:class:`~contour_fenicsx.io.ResultDir`).
        checkpoints: Its ``checkpoints/`` (the deployment's ``checkpoint_dir``).
        sink: The deployment's output writer (its ``sink``).
        params: The deployment's parameters (``parameters.json``).
        resumed: Whether the run continues from the checkpoints.
        anatomy: The anatomy's name (``metrics["anatomy"]``); set it in the block.
        crimped_state: The imported crimped-state file, resolved (``None``: crimped in this run).
        metrics: The deployment's metrics; set them in the block (or pass them to :meth:`finish`).
        started: When the run's wall time starts (``time.perf_counter()``).
        finished: Whether :meth:`finish` has written the results.
    """

    folder: Any
    checkpoints: Path
    sink: DeploymentOutput
    params: DeploymentParameters
    resumed: bool
    anatomy: str = ""
    crimped_state: str | None = None
    metrics: dict = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)
    finished: bool = False

    def finish(self, metrics: dict | None = None) -> dict:
        """Write ``history.csv``, ``metrics.json`` and ``parameters.json`` (collective); return the metrics.

        The deployment must be closed (and deleted) first: the sink is closed and
        its MPI objects collected here, at the same point on every rank. The
        metrics get the run's facts: ``anatomy``, ``resumed``,
        ``crimped_state_imported`` and ``wall_time_this_run_s``.
        """
        if metrics is not None:
            self.metrics = metrics
        self.sink.close()
        gc.collect()
        self.sink.write_history()
        self.metrics.update(anatomy=self.anatomy, resumed=self.resumed, crimped_state_imported=self.crimped_state,
                            wall_time_this_run_s=time.perf_counter() - self.started)
        self.folder.write_json("metrics.json", self.metrics)
        self.folder.write_json("parameters.json", self.params.as_dict())
        self.finished = True
        return self.metrics


@contextlib.contextmanager
def result_folder(out: Any, params: DeploymentParameters, *, comm: Any, resume: bool, anatomy: str = "",
                  commit: bool = True) -> Iterator[RunFolder]:
    """The result folder ``out`` of one deployment of ``params``, as a :class:`RunFolder` (collective).

    While the block runs ``out`` receives ``deploy.log`` (rank 0; appended to
    when resuming) and ``checkpoints/`` (prepared, with the checks of
    ``--resume``). When the block ends without an error, :meth:`RunFolder.finish`
    (unless the block called it) writes ``history.csv``, ``metrics.json`` and
    ``parameters.json`` and, with ``commit``, the result files are moved into
    place and ``manifest.json`` written; on an error the staged files are
    dropped (with ``commit``) and the sink is closed.

    Args:
        out: The result folder (:class:`~contour_fenicsx.io.ResultDir`).
        params: The deployment's parameters.
        comm: Communicator.
        resume: Continue from the checkpoints in ``out``.
        anatomy: The anatomy's name (or set ``anatomy`` of the :class:`RunFolder` in the block).
        commit: Commit (or abort) ``out`` on leaving; ``False``: the caller does
            (the command line's framework).

    Yields:
        What the deployment writes to.
    """
    handler = None
    if comm.rank == 0:
        handler = logging.FileHandler(out.live("deploy.log"), mode="a" if resume else "w")
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%Y-%m-%d %H:%M:%S"))
        get_logger().addHandler(handler)
    try:
        ck = out.live("checkpoints")
        prepare_checkpoint_folder(ck, params, resume=resume, comm=comm)
        run = RunFolder(out, ck, DeploymentOutput(out, comm=comm), params, bool(resume), anatomy)
        try:
            yield run
        except BaseException:
            run.sink.close()
            gc.collect()  # the deployment's MPI objects are freed here, at the same point on every rank
            raise
        if not run.finished:
            run.finish()
        if commit:
            out.commit(summary=run.metrics)
    except BaseException:
        if commit:
            out.abort()
        raise
    finally:
        if handler is not None:
            get_logger().removeHandler(handler)
            handler.close()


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


def write_seat_outputs(out: Any, state: SeatState | None, *, pictures: bool, comm: Any) -> None:
    """Write ``final_state.npz``, ``export/`` and (``pictures``) ``seat.png`` and ``history.png`` (collective).

    Rank 0 writes from ``state`` (:func:`~contour_fenicsx.io.export.state_from_deployment`). A failure here
    is logged as a warning and does not fail the run: its metrics and checkpoints are kept.
    """
    paths = {name: out.file(name) for name in (FINAL_STATE, EXPORT_DIR, SEAT_PNG, HISTORY_PNG, "history.csv")}
    if comm.rank != 0:
        return
    assert state is not None
    log = get_logger("deploy")
    label = f"deploy {state.info.get('preset')}, {state.info.get('anatomy')}, friction {state.info.get('friction')}"
    steps: list[tuple[str, Callable[[], object]]] = [
        ("final state", lambda: save_state(state, paths[FINAL_STATE])),
        ("export", lambda: write_export(state, paths[EXPORT_DIR], label=label))]
    if pictures:
        steps += [("seat.png", lambda: seat_png(state, paths[SEAT_PNG], title=label)),
                  ("history.png", lambda: history_png(paths["history.csv"], paths[HISTORY_PNG], title=label))]
    for what, write in steps:
        try:
            write()
        except Exception as exc:  # the run's results stand without this file
            log.warning("deploy: could not write the %s (%s: %s)", what, type(exc).__name__, exc)


def run_from_cli(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Run the staged deployment of ``args`` into ``out`` (a :class:`~contour_fenicsx.io.ResultDir`)."""
    if out is None:
        raise InputError("deploy needs --out DIR")
    every = getattr(args, "checkpoint_every", 600.0)
    limit = getattr(args, "max_wall_time", None)
    Deployment.check_timing(checkpoint_every_s=every, max_wall_time_s=limit)  # before the anatomy is loaded
    params = parameters_from_args(args)
    log = get_logger("deploy")
    # the inputs and their combinations with the anatomy are refused before anything is written to ``out``
    edge = params.wall_edge_length_mm
    if args.anatomy:
        if "wall_edge_length_mm" in parse_overrides(getattr(args, "overrides", [])):
            raise InputError("wall_edge_length_mm remeshes a bundled case only; an anatomy folder keeps its own "
                             "mesh (remesh it with `contour-fenicsx anatomy --edge-length ...`)")
        edge = None  # the preset's wall resolution is for the bundled cases
    anatomy = get_anatomy(args.anatomy or args.case or "I", comm=comm, edge_length_mm=edge)
    params.check_against(anatomy)
    crimped = getattr(args, "crimped_state", None)
    if crimped is not None and not Path(crimped).is_file():
        raise InputError(f"--crimped-state {crimped}: no such file (an earlier run's checkpoints/crimped_state.npz)")
    # (the command line's framework commits ``out``, or drops its staged files on an error)
    with result_folder(out, params, comm=comm, resume=args.resume, commit=False) as run:
        log.info("deploy: preset %s, %d x %d wires, friction %s, release height %.2f mm, %s, %d rank(s)%s",
                 params.preset, 2, params.wires_per_layer, params.friction, params.release_height_mm, anatomy.name,
                 comm.size, ", resuming" if args.resume else "")
        run.anatomy, run.started = anatomy.name, time.perf_counter()
        run.crimped_state = None if crimped is None else str(Path(crimped).resolve())
        folder = None if getattr(args, "no_crimp_cache", False) else default_cache_folder()
        cache = None if folder is None else CrimpCache(folder)
        dep = Deployment(params, anatomy, comm=comm, checkpoint_dir=run.checkpoints, sink=run.sink,
                         crimped_state=crimped, checkpoint_every_s=every, max_wall_time_s=limit, crimp_cache=cache)
        previous = _stop_on_sigterm(dep)
        try:
            metrics = dep.run(resume=args.resume, stop_after=getattr(args, "stop_after", None))
            if dep.crimp_from_cache and dep.crimped_state is not None:
                run.crimped_state = str(Path(dep.crimped_state).resolve())
            spec = str(Path(args.anatomy).resolve()) if args.anatomy else (args.case or "I")
            state = state_from_deployment(dep, metrics, anatomy_spec=spec, edge_length_mm=edge)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            dep.close()
            # the deployment's meshes, spaces and solvers sit in reference cycles: they are collected with the
            # sink (run.finish(), or leaving the block on an error), at the same point on every rank, so that
            # their MPI communicators are freed (several deployments in one process, as in a friction study or
            # the test suite, ran out of them: "Too many communicators")
            del dep
        metrics = run.finish(metrics)
        write_seat_outputs(out, state, pictures=not getattr(args, "no_pictures", False), comm=comm)
        log.info("deploy: eta_cov %.3f, g_max %.3f mm, u_tip %.3f mm, max penetration %.2e mm, kinetic energy "
                 "%.2e mJ, residual %.2e N%s", metrics["eta_cov"], metrics["g_max_mm"], metrics["u_tip_final_mm"],
                 metrics["max_penetration_mm"], metrics["kinetic_energy_final"], metrics["residual_norm_final"],
                 f" (stopped after {metrics['stopped_after']})" if metrics["stopped_after"] != "release"
                 else "" if metrics["in_equilibrium"] else
                 " (NOT in equilibrium: " + ", ".join(k for k, v in metrics["equilibrium"].items() if not v["met"])
                 + " not met; see metrics.json)")
    return metrics
