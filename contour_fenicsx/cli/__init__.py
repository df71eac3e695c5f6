"""The ``contour-fenicsx`` command line.

Each subcommand lives in its own module of this package (listed in
:data:`SUBCOMMANDS`) and provides ``add_parser(subparsers)``, which registers
its options and sets ``handler=run``. The framework here adds the options all
computing subcommands share (``--out DIR``, ``--json``, ``--debug``,
``--verbose``), and guarantees:

* results appear in ``--out`` only when the run succeeds (:class:`ResultDir`);
* with ``--json`` stdout carries exactly one JSON object: everything else,
  including what C libraries print, goes to stderr;
* errors give a non-zero exit and one line that says what to change
  (``--debug`` shows the traceback). Under MPI a failing rank aborts the job
  so that the others cannot hang.

A handler has the signature ``run(args, *, out, comm) -> dict``: ``out`` is a
:class:`~contour_fenicsx.io.ResultDir` (or ``None`` where ``--out`` is
optional and absent) and the returned dict is the JSON summary.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import sys
import traceback
from typing import NoReturn

from mpi4py import MPI

from contour_fenicsx import __version__
from contour_fenicsx.errors import ContourError, RunStopped
from contour_fenicsx.io import ResultDir, to_jsonable
from contour_fenicsx.log import configure

PROG = "contour-fenicsx"

#: Subcommand modules, in the order ``--help`` lists them.
SUBCOMMANDS: tuple[str, ...] = ("braid", "anatomy", "verify", "deploy", "place", "compare", "export")


class _OneLineParser(argparse.ArgumentParser):
    """argparse parser whose usage errors are one line on stderr, exit 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D102
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def common_options() -> argparse.ArgumentParser:
    """Options shared by every computing subcommand (``--out`` added separately)."""
    p = _OneLineParser(add_help=False)
    g = p.add_argument_group("output")
    g.add_argument("--json", action="store_true", help="print exactly one JSON object (the summary) on stdout")
    g.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    g.add_argument("--verbose", action="store_true", help="more log output on stderr")
    g.add_argument("--quiet", action="store_true", help="only warnings and errors on stderr")
    return p


def add_out_option(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    """Add ``--out DIR`` to ``parser``."""
    parser.add_argument(
        "--out", metavar="DIR", required=required,
        help="folder for the results (written atomically: files appear only if the run succeeds)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every available subcommand."""
    parser = _OneLineParser(
        prog=PROG,
        description="Contact-resolved deployment of the Contour intrasaccular braid in aneurysms (dolfinx).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    sub.required = True
    for name in SUBCOMMANDS:
        try:
            mod = importlib.import_module(f"contour_fenicsx.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"contour_fenicsx.cli.{name}":
                continue  # subcommand not part of this build
            raise
        mod.add_parser(sub)
    return parser


@contextlib.contextmanager
def _stdout_to_stderr():
    """Redirect fd 1 (and sys.stdout) to stderr; yield a writer for the real stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    old = sys.stdout
    sys.stdout = sys.stderr
    real = os.fdopen(os.dup(saved), "w")
    try:
        yield real
    finally:
        try:
            sys.stderr.flush()
        except Exception:
            pass
        os.dup2(saved, 1)
        os.close(saved)
        sys.stdout = old
        real.flush()
        real.close()


def _fail(message: str, code: int, comm) -> int:
    rank_note = f"[rank {comm.rank}] " if comm is not None and comm.size > 1 else ""
    sys.stderr.write(f"{PROG}: error: {rank_note}{message}\n")
    sys.stderr.flush()
    if comm is not None and comm.size > 1:
        comm.Abort(code)
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    code = _run(args)
    return code


def _run(args: argparse.Namespace) -> int:
    comm = None
    with _stdout_to_stderr() as real_stdout:
        try:
            comm = MPI.COMM_WORLD
            configure(verbose=getattr(args, "verbose", False), quiet=getattr(args, "quiet", False), rank=comm.rank)
            out = None
            if getattr(args, "out", None):
                out = ResultDir(args.out, comm=comm)
            try:
                result = args.handler(args, out=out, comm=comm)
            except BaseException:
                if out is not None:
                    out.abort()
                raise
            if out is not None:
                out.commit(summary=result)
            exit_code = 0
            if isinstance(result, dict) and result.get("passed") is False:
                exit_code = 1
                if comm.rank == 0:
                    sys.stderr.write(f"{PROG}: verification did not pass (see the JSON for the errors)\n")
        except KeyboardInterrupt:
            return _fail("interrupted", 130, comm)
        except RunStopped as exc:  # collective and on purpose: every rank returns, none aborts the others
            if comm is None or comm.rank == 0:
                sys.stderr.write(f"{PROG}: {exc}\n")
                sys.stderr.flush()
            return exc.exit_code
        except ContourError as exc:
            if getattr(args, "debug", False):
                traceback.print_exc()
            return _fail(str(exc), exc.exit_code, comm)
        except (ValueError, FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
            if getattr(args, "debug", False):
                traceback.print_exc()
            return _fail(str(exc) or type(exc).__name__, 2, comm)
        except Exception as exc:  # an internal error: keep it short unless --debug
            if getattr(args, "debug", False):
                traceback.print_exc()
            msg = f"internal error: {type(exc).__name__}: {exc}".splitlines()[0]
            return _fail(f"{msg} (rerun with --debug for the traceback)", 4, comm)
        if getattr(args, "json", False) and comm.rank == 0:
            real_stdout.write(json.dumps(to_jsonable(result)) + "\n")
    return exit_code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
