"""Errors that are meant to reach a user.

Every error raised for bad input or a failed computation says what went wrong
*and what to change*. The command line turns these into one-line messages and a
non-zero exit status; library users catch them as ordinary exceptions.
"""

from __future__ import annotations

import math


class ContourError(Exception):
    """Base class of the errors this package raises on purpose."""

    exit_code = 1


class InputError(ContourError, ValueError):
    """Invalid user input: a parameter, a file, a mesh, a unit.

    Subclasses ``ValueError`` so that generic callers can catch it as one.
    """

    exit_code = 2


class ConvergenceError(ContourError, RuntimeError):
    """A nonlinear solve or a time step could not be completed.

    Attributes:
        diagnostics: Machine-readable details (step, residual history, ...).
    """

    exit_code = 3

    def __init__(self, message: str, *, diagnostics: dict | None = None):
        super().__init__(message)
        self.diagnostics = dict(diagnostics or {})


class RunStopped(ContourError):
    """A long run stopped on purpose (a wall-time limit, a termination signal) with its state checkpointed.

    Not a failure of the computation: the message says where the state is kept and how to continue
    (``--resume``). Exit status 75 (``EX_TEMPFAIL``: try again later), which batch scripts can test for to
    queue the next job.
    """

    exit_code = 75


def require(condition: bool, message: str) -> None:
    """Raise :class:`InputError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise InputError(message)


def require_positive(name: str, value: float, *, unit: str = "") -> None:
    """Raise :class:`InputError` unless ``value`` is a finite number > 0."""
    try:
        ok = math.isfinite(float(value)) and float(value) > 0.0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        u = f" {unit}" if unit else ""
        raise InputError(f"{name} must be a positive number{u}, got {value!r}")
