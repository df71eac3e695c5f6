"""Provenance shared by the benchmark scripts: the commit and the machine they ran on."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path


def git_commit(*, short: bool = False) -> str | None:
    """``git rev-parse [--short] HEAD`` of this checkout, or ``None`` outside git.

    Long scripts call it when they start: the commit is that of the code they loaded, and HEAD may move
    while they run.
    """
    cmd = ["git", "rev-parse", *(["--short"] if short else []), "HEAD"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).parent, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip() or None


def machine() -> dict:
    """The machine a measurement ran on: platform, Python, CPU count and model, and the load average now.

    Call it when the measurement starts: a load average well above zero then says that other work shared
    the machine.
    """
    info = {"platform": platform.platform(), "python": sys.version.split()[0], "cpus": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            info["cpu"] = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        info["cpu"] = platform.processor() or None
    info["load_average_at_start"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    return info
