"""Progress bars of long runs on stderr (tqdm), or periodic log lines where stderr is no terminal.

A :class:`StageProgress` follows one stage of a deployment in pseudo-time:
the time reached of the stage's end, the steps and Newton iterations so far,
the elapsed and the estimated remaining wall time. Only rank 0 draws, and only
on a terminal; everywhere else (a pipe, a file, ``mpiexec``'s forwarding of
the ranks' output) the stage's log line every ``every_s`` seconds says the
same. While a bar is drawn, those periodic lines go to the log files only
(``deploy.log``; :data:`~contour_fenicsx.log.PROGRESS_LINE`) and the other log
records are printed above the bar. Nothing goes to stdout.

The environment variable ``CONTOUR_FENICSX_PROGRESS`` overrides the choice:
``bar`` draws the bars even where stderr is no terminal (under ``mpiexec``,
which forwards the ranks' output through pipes), ``log`` never draws them.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from typing import IO, Any

from tqdm import tqdm

from contour_fenicsx.log import PROGRESS_LINE, get_logger, set_console_writer

#: The environment variable that forces the bars on (``bar``) or off (``log``).
ENVIRONMENT = "CONTOUR_FENICSX_PROGRESS"
#: Seconds of wall time between two periodic log lines of a stage.
EVERY_S = 10.0
#: The bar: stage, percentage of its pseudo-time, the bar, what it reached, elapsed < remaining.
BAR_FORMAT = "{desc} {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]"


def bars_wanted(stream: Any, *, logger: logging.Logger | None = None) -> bool:
    """Whether bars are drawn on ``stream``: a terminal (or ``CONTOUR_FENICSX_PROGRESS=bar``), INFO logged.

    Args:
        stream: Where the bars would go (stderr).
        logger: The logger whose level decides (``--quiet``: no bars); default the package logger.

    Returns:
        True to draw them.
    """
    choice = os.environ.get(ENVIRONMENT, "").strip().lower()
    if choice == "log":
        return False
    if not (logger or get_logger()).isEnabledFor(logging.INFO):
        return False
    if choice == "bar":
        return True
    isatty = getattr(stream, "isatty", None)
    return bool(isatty is not None and isatty())


def _columns(stream: Any) -> int:
    """The width of the terminal ``stream`` (0: unknown)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


class StageProgress:
    """The progress of one stage from pseudo-time ``t0`` to ``t1``: a bar on rank 0's terminal, or log lines.

    Args:
        name: What the bar and the lines are headed with (``"deploy crimp"``).
        t0: The stage's start (pseudo-time).
        t1: Its end (:meth:`extend` moves it).
        comm: Communicator: only rank 0 draws.
        enabled: Draw a bar (``None``: where :func:`bars_wanted` says so).
        every_s: Wall time between two periodic log lines (``None``: none).
        logger: Where those go (default ``contour_fenicsx``).
        file: The bar's stream (default ``sys.stderr``).
    """

    def __init__(self, name: str, t0: float, t1: float, *, comm: Any, enabled: bool | None = None,
                 every_s: float | None = EVERY_S, logger: logging.Logger | None = None,
                 file: IO[str] | None = None) -> None:
        self.name, self.t0, self.t1 = name, float(t0), float(t1)
        self.every_s = every_s
        self.logger = logger or get_logger()
        self._last_line = time.perf_counter()
        self._bar: tqdm | None = None
        stream = sys.stderr if file is None else file
        if comm.rank == 0 and (bars_wanted(stream, logger=self.logger) if enabled is None else enabled):
            sized = _columns(stream) > 0  # (a terminal of no size, as a new pseudo-terminal has: 100 x 20)
            self._bar = tqdm(total=self._span(self.t1), desc=name, file=stream, bar_format=BAR_FORMAT, leave=True,
                             dynamic_ncols=sized, ncols=None if sized else 100, nrows=None if sized else 20,
                             mininterval=0.2, postfix=self._reached(self.t0, 0, 0))
            set_console_writer(lambda text: tqdm.write(text, file=stream))

    @property
    def drawn(self) -> bool:
        """Whether this process draws a bar (rank 0 on a terminal)."""
        return self._bar is not None

    def _span(self, t: float) -> float:
        return max(t - self.t0, 0.0)

    def _reached(self, t: float, steps: int, newton_its: int) -> str:
        return f"t={t:.4g}/{self.t1:.4g} s, {steps} steps, {newton_its} Newton its"

    def extend(self, t1: float) -> None:
        """Move the stage's end to ``t1`` (a stage that runs on until it is at rest)."""
        self.t1 = max(self.t1, float(t1))
        if self._bar is not None:
            self._bar.total = self._span(self.t1)
            self._bar.refresh()

    def update(self, t: float, steps: int, newton_its: int, *, line: Callable[[], str] | None = None) -> None:
        """The stage reached pseudo-time ``t`` in ``steps`` steps and ``newton_its`` Newton iterations.

        Args:
            t: Pseudo-time reached.
            steps: Accepted steps of the stage so far.
            newton_its: Its Newton iterations so far.
            line: The periodic log line (default: what the bar shows), made only when it is due.
        """
        if self._bar is not None:
            self._bar.set_postfix_str(self._reached(t, steps, newton_its), refresh=False)
            self._bar.update(max(min(self._span(t), self._bar.total) - self._bar.n, 0.0))
        now = time.perf_counter()
        if self.every_s is not None and now - self._last_line > self.every_s:
            self._last_line = now
            text = line() if line is not None else f"{self.name}: {self._reached(t, steps, newton_its)}"
            self.logger.info("%s", text, extra=PROGRESS_LINE)

    def close(self) -> None:
        """End the bar (its last state stays on its line); log records go straight to stderr again."""
        if self._bar is not None:
            bar, self._bar = self._bar, None
            set_console_writer(None)
            bar.close()
