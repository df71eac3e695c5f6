"""Logging (always on stderr; stdout is kept for JSON); progress bars: :mod:`contour_fenicsx.progress`."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable

_LOGGER_NAME = "contour_fenicsx"

#: ``extra=`` of a periodic progress line: while a progress bar is drawn it goes to the log files only.
PROGRESS_LINE = {"progress_line": True}

#: Writes a console line above the progress bar being drawn (``None``: no bar; see :func:`set_console_writer`).
_console_writer: Callable[[str], None] | None = None


def get_logger(name: str | None = None) -> logging.Logger:
    """Return the package logger (or a child ``contour_fenicsx.<name>``)."""
    return logging.getLogger(_LOGGER_NAME if not name else f"{_LOGGER_NAME}.{name}")


def set_console_writer(writer: Callable[[str], None] | None) -> None:
    """While a progress bar is drawn on stderr, print the console's log records with ``writer`` (``None``: done).

    Records marked :data:`PROGRESS_LINE` are not printed then: the bar shows what they say.
    """
    global _console_writer
    _console_writer = writer


class _ConsoleHandler(logging.StreamHandler):
    """The stderr handler of :func:`configure`: above a progress bar while one is drawn."""

    def emit(self, record: logging.LogRecord) -> None:
        writer = _console_writer
        if writer is None:
            super().emit(record)
        elif not getattr(record, "progress_line", False):
            try:
                writer(self.format(record))
            except Exception:
                self.handleError(record)


def configure(*, verbose: bool = False, quiet: bool = False, rank: int = 0) -> None:
    """Send package log records to stderr: INFO on rank 0, WARNING elsewhere."""
    logger = logging.getLogger(_LOGGER_NAME)
    for h in list(logger.handlers):
        logger.removeHandler(h)
    handler = _ConsoleHandler(sys.stderr)
    prefix = "" if rank == 0 else f"[rank {rank}] "
    handler.setFormatter(logging.Formatter(f"{prefix}%(asctime)s %(message)s", "%H:%M:%S"))
    logger.addHandler(handler)
    if quiet:
        level = logging.WARNING
    elif verbose:
        level = logging.DEBUG
    else:
        level = logging.INFO if rank == 0 else logging.WARNING
    logger.setLevel(level)
    logger.propagate = False
