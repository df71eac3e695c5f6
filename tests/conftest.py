"""Shared fixtures. Tests run on MPI.COMM_WORLD; those marked ``mpi`` are also
run by ``tools/test`` under ``mpiexec -n 2``."""

from __future__ import annotations

import os

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver before dolfinx)

# isort: split

import contextlib
import logging
import shutil
import tempfile
from pathlib import Path

import pytest
from mpi4py import MPI

from contour_fenicsx.cli import main as cli_main


@pytest.fixture(scope="session")
def comm():
    """The world communicator."""
    return MPI.COMM_WORLD


@pytest.fixture
def shared_tmp(comm):
    """A temporary folder that is the same on every rank (tmp_path is not)."""
    path = tempfile.mkdtemp(prefix="cfx-test-") if comm.rank == 0 else None
    path = Path(comm.bcast(path, root=0))
    yield path
    comm.barrier()
    if comm.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def _serial_section(comm):
    """Run the body on each rank alone (``MPI.COMM_SELF`` objects) with the garbage collector off.

    Objects of the parallel part before it are collected first, together on every rank: the collector
    must not destroy a COMM_WORLD object (a dolfinx mesh, a PETSc solver) on one rank while the other
    runs serial code. (A two-rank run of the suite died with a segmentation fault in
    test_plate_bending_case_serial_and_parallel_agree after another test had left COMM_WORLD solvers to
    the collector; tests should destroy such objects themselves, this guards the serial halves.)
    """
    import gc

    gc.collect()
    comm.barrier()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        comm.barrier()


@pytest.fixture
def serial_section():
    """``with serial_section(comm): ...`` (see :func:`_serial_section`)."""
    return _serial_section


# Tests crimp for themselves: a crimp reused from an earlier test (or from the user's cache) would change what
# they measure. tests/test_crimp_cache.py switches the cache on where it is the subject.
os.environ["CONTOUR_FENICSX_CRIMP_CACHE"] = "off"


@pytest.fixture(autouse=True, scope="module")
def _collect_garbage_after_module():
    """Free the PETSc and MPI objects a test module leaves in reference cycles (collectively)."""
    yield
    import gc

    gc.collect()
    MPI.COMM_WORLD.barrier()


@pytest.fixture(autouse=True)
def _collect_garbage_after_test():
    """The same after every test under MPI: dolfinx meshes and PETSc solvers left in cycles hold MPI
    communicators, and under ``mpiexec -n 2`` the suite ran out of them (MPICH: "Too many communicators",
    2048 per process) in the deployment tests before these were collected per test. Not serially, where it
    cost about 2 minutes (the serial suite in 506 s with it, 383 s without) and no test ran short of
    communicators."""
    yield
    if MPI.COMM_WORLD.size > 1:
        import gc

        gc.collect()


@pytest.fixture
def run_cli(capfd):
    """The command line in this process (faster than a subprocess).

    ``run_cli("anatomy", ...)`` returns (exit status, stdout, stderr); the
    package logger, which ``main()`` configures, is put back afterwards.
    """

    def run(*argv: str) -> tuple[int, str, str]:
        logger = logging.getLogger("contour_fenicsx")
        saved = (list(logger.handlers), logger.level, logger.propagate)
        capfd.readouterr()
        try:
            code = cli_main(list(argv))
        except SystemExit as exc:  # usage errors
            code = int(exc.code or 0)
        finally:
            logger.handlers[:] = saved[0]
            logger.setLevel(saved[1])
            logger.propagate = saved[2]
        out, err = capfd.readouterr()
        return code, out, err

    return run
