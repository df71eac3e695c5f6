"""Progress bars of the long commands (issue 28): on a terminal, on rank 0, never on stdout.

The bar itself (:class:`~contour_fenicsx.progress.StageProgress`) is checked on a text stream: what it
shows, that only rank 0 draws, that the periodic log lines go to the log files only while it is drawn.
Then ``contour-fenicsx deploy --stop-after crimp`` of the reduced braid of tests/test_deploy_run.py:
under a pseudo-terminal (stderr the terminal, stdout a file) it draws the crimp's bar on stderr and
``--json`` leaves exactly one JSON object on stdout; without a terminal the periodic log lines appear
and no bar's carriage returns do; with the bars forced on (``CONTOUR_FENICSX_PROGRESS=bar``, as under
``mpiexec``, which gives the ranks no terminal) only rank 0 draws one (serially and on two ranks).
"""

from __future__ import annotations

import fcntl
import io
import json
import logging
import os
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from mpi4py import MPI

from contour_fenicsx import progress
from contour_fenicsx.anatomy import save_anatomy
from contour_fenicsx.cli import main
from contour_fenicsx.deploy import stages
from contour_fenicsx.log import configure, get_logger
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube
from contour_fenicsx.progress import ENVIRONMENT, StageProgress, bars_wanted

#: The reduced deployment of tests/test_deploy_run.py, only its crimp (the fastest run of the command).
ARGS = ["--preset", "quick", "--wires-per-layer", "4", "--release-height", "1.0", "--friction", "p1",
        "--set", "crimp_settle_time_s=0.0005", "--stop-after", "crimp", "--json"]
RANK0, RANK1 = SimpleNamespace(rank=0), SimpleNamespace(rank=1)


@pytest.fixture(autouse=True)
def _package_logging(monkeypatch):
    """The package logger as it was before the test (configure() replaces its handlers), no forced bars."""
    monkeypatch.delenv(ENVIRONMENT, raising=False)
    logger = get_logger()
    saved = (list(logger.handlers), logger.level, logger.propagate)
    yield
    logger.handlers[:], logger.level, logger.propagate = saved[0], saved[1], saved[2]


@pytest.fixture(scope="module")
def anatomy(tmp_path_factory) -> Path:
    """The sphere-on-tube aneurysm of tests/test_deploy_run.py, in a folder every rank sees."""
    comm = MPI.COMM_WORLD
    folder = Path(comm.bcast(str(tmp_path_factory.mktemp("progress")) if comm.rank == 0 else None, root=0)) / "an"
    if comm.rank == 0:
        save_anatomy(generate_sphere_on_tube(tube_radius_mm=1.5, tube_length_mm=5.0, sphere_radius_mm=3.0,
                                             edge_length_mm=0.6), folder)
    comm.barrier()
    return folder


def _one_json_object(text: str) -> dict:
    """The JSON object that is all of ``text`` (but the final newline)."""
    obj, end = json.JSONDecoder().raw_decode(text)
    assert isinstance(obj, dict) and text[end:] == "\n", text[end:][:200]
    return obj


def _final_bars(text: str, name: str) -> list[str]:
    """The last drawing of each bar of stage ``name`` that was closed (left on its own line)."""
    lines = text.replace("\r\n", "\n").split("\n")  # (a terminal ends its lines with both)
    return [seg for line in lines if "%|" in (seg := line.split("\r")[-1]) and seg.startswith(name)]


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


# ---------------------------------------------------------------------------- the bar
def test_the_bar_shows_the_pseudo_time_steps_newton_iterations_and_the_time_left():
    configure()
    out = io.StringIO()
    bar = StageProgress("deploy settle", 0.5, 1.5, comm=RANK0, enabled=True, file=out)
    assert bar.drawn
    bar.update(1.0, 12, 47)
    bar.extend(2.5)  # a stage that runs on: the end moves
    bar.update(2.5, 20, 80)
    bar.close()
    text = out.getvalue()
    last = _final_bars(text, "deploy settle")
    assert len(last) == 1, text
    assert "100%|" in last[0] and "t=2.5/2.5 s, 20 steps, 80 Newton its" in last[0], last[0]
    assert "<" in last[0] and "]" in last[0]  # elapsed < remaining
    assert "t=1/1.5 s, 12 steps, 47 Newton its" in text  # (drawn again when the end moved)


def test_only_rank_0_draws_and_only_when_asked():
    configure()
    for comm, enabled in ((RANK1, True), (RANK0, False)):
        out = io.StringIO()
        bar = StageProgress("deploy crimp", 0.0, 1.0, comm=comm, enabled=enabled, file=out)
        bar.update(0.5, 3, 9)
        bar.close()
        assert not bar.drawn and out.getvalue() == "", (comm, enabled)


def test_bars_are_drawn_on_a_terminal_unless_forced_off_or_quiet(monkeypatch):
    tty, pipe = SimpleNamespace(isatty=lambda: True), SimpleNamespace(isatty=lambda: False)
    configure()
    assert bars_wanted(tty) and not bars_wanted(pipe) and not bars_wanted(io.StringIO())
    monkeypatch.setenv(ENVIRONMENT, "bar")
    assert bars_wanted(pipe)
    monkeypatch.setenv(ENVIRONMENT, "log")
    assert not bars_wanted(tty)
    monkeypatch.delenv(ENVIRONMENT)
    configure(quiet=True)
    assert not bars_wanted(tty)
    configure(rank=1)  # (the other ranks log warnings only)
    assert not bars_wanted(tty)


def test_the_periodic_lines_go_to_the_log_files_only_while_a_bar_is_drawn(capsys):
    configure()
    keep = _Records()  # (as a log file's handler: every record)
    get_logger().addHandler(keep)
    out = io.StringIO()
    bar = StageProgress("deploy approach", 0.0, 1.0, comm=RANK0, enabled=True, every_s=0.0, file=out)
    time.sleep(0.01)
    bar.update(0.25, 1, 4, line=lambda: "deploy approach: the periodic line")
    get_logger("deploy").warning("a warning during the stage")
    bar.close()
    time.sleep(0.01)
    after = StageProgress("deploy blooming", 0.0, 1.0, comm=RANK0, enabled=False, every_s=0.0, file=out)
    after.update(0.5, 2, 6)
    after.close()
    messages = [r.getMessage() for r in keep.records]
    assert "deploy approach: the periodic line" in messages and "a warning during the stage" in messages
    assert "deploy blooming: t=0.5/1 s, 2 steps, 6 Newton its" in messages  # the line of what the bar shows
    console = capsys.readouterr()
    assert "the periodic line" not in console.err  # the bar showed it
    assert "a warning during the stage" in out.getvalue()  # printed above the bar
    assert "deploy blooming: t=0.5/1 s" in console.err  # no bar: the line on the console
    assert console.out == ""


# ---------------------------------------------------------------------------- the command
def _under_a_terminal(cmd: list[str], stdout: Path, *, timeout_s: float = 900.0) -> tuple[int, str]:
    """Run ``cmd`` with stderr a pseudo-terminal (120 x 30) and stdout the file ``stdout``: (status, stderr)."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 120, 0, 0))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PMI_", "PMIX_", "HYDRA_", "OMPI_", "MPIR_"))}
    env.pop(ENVIRONMENT, None)
    with open(stdout, "wb") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=slave, env=env)
    os.close(slave)
    chunks, deadline = [], time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if select.select([master], [], [], 1.0)[0]:
                try:
                    data = os.read(master, 65536)
                except OSError:  # the terminal's other end closed: the command ended
                    break
                if not data:
                    break
                chunks.append(data)
            elif proc.poll() is not None:
                break
        else:
            proc.kill()
            pytest.fail("the command did not end")
    finally:
        os.close(master)
    return proc.wait(timeout=60), b"".join(chunks).decode(errors="replace")


def test_deploy_draws_its_bar_on_a_terminal_and_keeps_stdout_for_the_json(anatomy, tmp_path, comm):
    if comm.size > 1:
        pytest.skip("a serial command under a pseudo-terminal")
    stdout = tmp_path / "stdout.txt"
    code, err = _under_a_terminal([sys.executable, "-c", "import sys; from contour_fenicsx.cli import main; "
                                   "sys.exit(main(sys.argv[1:]))", "deploy", "--anatomy", str(anatomy), *ARGS,
                                   "--out", str(tmp_path / "run")], stdout)
    assert code == 0, err[-3000:]
    summary = _one_json_object(stdout.read_text())
    assert summary["stopped_after"] == "crimp"
    last = _final_bars(err, "deploy crimp")
    assert len(last) == 1, err[-3000:]
    steps, its = summary["stages"]["crimp"]["steps"], summary["stages"]["crimp"]["newton_iterations"]
    assert "100%|" in last[0] and f"{steps} steps, {its} Newton its" in last[0] and "<" in last[0], last[0]
    assert "\r" in err  # redrawn in place
    assert "%|" not in stdout.read_text()
    assert "deploy crimp done" in err  # the log lines still come (above the bar)


def test_without_a_terminal_the_stages_log_periodic_lines_and_draw_no_bar(anatomy, tmp_path, capfd, comm,
                                                                         monkeypatch):
    if comm.size > 1:
        pytest.skip("serial")
    monkeypatch.setattr(stages, "PROGRESS_EVERY_S", 0.0)  # a line after every step
    assert main(["deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(tmp_path / "run")]) == 0
    captured = capfd.readouterr()
    _one_json_object(captured.out)
    assert "\r" not in captured.err and "%|" not in captured.err
    lines = captured.err.splitlines()
    assert any("deploy crimp: t=" in x and "Newton its" in x and "u_tip=" in x for x in lines)  # the settling's
    assert any("deploy crimp: t=" in x and x.endswith("Newton its") for x in lines)  # the path's (the bar's line)
    log = (tmp_path / "run" / "deploy.log").read_text()
    assert "deploy crimp: t=" in log  # and in the run's log


@pytest.mark.mpi
def test_forced_bars_are_drawn_by_rank_0_alone(anatomy, shared_tmp, capfd, comm, monkeypatch):
    """What ``CONTOUR_FENICSX_PROGRESS=bar mpiexec -n 2 contour-fenicsx deploy ...`` shows: one bar."""
    monkeypatch.setenv(ENVIRONMENT, "bar")
    assert main(["deploy", "--anatomy", str(anatomy), *ARGS, "--out", str(shared_tmp / "run")]) == 0
    captured = capfd.readouterr()
    bars = _final_bars(captured.err, "deploy crimp")
    if comm.rank == 0:
        assert len(bars) == 1 and "100%|" in bars[0], captured.err[-3000:]
        assert _one_json_object(captured.out)["ranks"] == comm.size
    else:
        assert bars == [] and "%|" not in captured.err and captured.out == ""
    assert progress.bars_wanted(SimpleNamespace(isatty=lambda: False)) == (comm.rank == 0)
