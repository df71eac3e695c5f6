"""Registry of verification cases (``contour-fenicsx verify CASE``).

A case is a function ``run(*, comm, **options) -> dict`` registered with
:func:`register`; it solves a problem with a known answer and returns
:func:`make_result`, i.e. ``{"case", "parameters", "computed", "reference",
"rel_error", "passed"}`` (plus ``tolerance`` and ``notes``). The same
functions back the pytest verification tests, so the command line and the
tests cannot drift apart.

Case modules live next to the physics they verify and are imported by
:func:`load_cases` (a module that is not present in this build is skipped).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: Modules that register cases when imported.
CASE_MODULES: tuple[str, ...] = (
    "contour_fenicsx.beam.verification",
    "contour_fenicsx.wall.verification",
    "contour_fenicsx.contact.verification",
    "contour_fenicsx.nitinol_verification",
)


@dataclass(frozen=True)
class Option:
    """A command-line option of a case (``--name`` with dashes for underscores)."""

    name: str
    type: Callable[[str], Any]
    default: Any
    help: str
    nargs: int | str | None = None
    choices: Sequence[Any] | None = None
    flag: bool = False  # a store_true switch


@dataclass(frozen=True)
class Case:
    """A registered verification case."""

    name: str
    summary: str
    run: Callable[..., dict]
    options: tuple[Option, ...] = field(default_factory=tuple)


CASES: dict[str, Case] = {}


def register(name: str, *, summary: str, options: Sequence[Option] = ()) -> Callable:
    """Decorator that registers ``run(*, comm, **options) -> dict`` as a case."""

    def deco(func: Callable[..., dict]) -> Callable[..., dict]:
        if name in CASES and CASES[name].run is not func:
            raise RuntimeError(f"verification case {name!r} registered twice")
        CASES[name] = Case(name=name, summary=summary, run=func, options=tuple(options))
        return func

    return deco


def load_cases() -> dict[str, Case]:
    """Import every case module present and return the registry."""
    for mod in CASE_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name is not None and mod.startswith(exc.name):
                continue
            raise
    return CASES


def _max_error(rel_error: Any) -> float:
    """The largest of the relative errors; NaN when any is NaN or there is none (a NaN must not pass)."""
    if rel_error is None:
        return math.nan
    if isinstance(rel_error, (Mapping, list, tuple)):
        vals = [_max_error(v) for v in (rel_error.values() if isinstance(rel_error, Mapping) else rel_error)]
        if not vals or any(math.isnan(v) for v in vals):
            return math.nan
        return max(vals)
    return abs(float(rel_error))


def make_result(
    *,
    case: str,
    parameters: Mapping[str, Any],
    computed: Mapping[str, Any],
    reference: Mapping[str, Any] | None,
    rel_error: float | Mapping[str, float] | None,
    tolerance: float | None,
    converged: bool = True,
    notes: str = "",
) -> dict:
    """Assemble the JSON result of a verification case.

    ``passed`` is True when the solve converged and every relative error is at
    most ``tolerance``. Where no exact reference exists (``reference`` is
    ``None``) ``passed`` only states convergence and ``notes`` must say so.
    """
    if reference is None or rel_error is None or tolerance is None:
        passed = bool(converged)
    else:
        err = _max_error(rel_error)
        passed = bool(converged and math.isfinite(err) and err <= tolerance)
    out = {
        "case": case,
        "parameters": dict(parameters),
        "computed": dict(computed),
        "reference": None if reference is None else dict(reference),
        "rel_error": rel_error,
        "passed": passed,
        "tolerance": tolerance,
        "converged": bool(converged),
    }
    if notes:
        out["notes"] = notes
    return out
