"""Atomic result folders.

A computation writes its files into a hidden staging folder next to its final
files; only when it succeeds are the files moved into place (``os.replace``,
atomic on one file system) and a ``manifest.json`` written last. A failed run
therefore never leaves result files that look complete: it leaves the folder as
it was before the run, plus nothing.

Long runs that must keep state while they run (checkpoints for ``--resume``,
logs) write into :meth:`ResultDir.live`, one file at a time with
:func:`atomic_write_bytes` or an equivalent write-then-rename.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from contour_fenicsx.errors import InputError

MANIFEST = "manifest.json"


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, paths and dataclasses to JSON-ready values.

    Non-finite floats become ``None`` (JSON has no NaN); this is documented in
    every output that can contain them.
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Sequence):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n")


class ResultDir:
    """A result folder whose files appear only when the computation succeeds.

    Collective under MPI: every rank of ``comm`` must construct it and call
    :meth:`commit` or :meth:`abort`; rank 0 does the file-system work and the
    staging path is broadcast so that collective writers (VTX, XDMF) can use
    :meth:`file` on every rank.

    Args:
        path: The final folder (created if missing).
        comm: MPI communicator (``None`` means serial).
    """

    def __init__(self, path: str | os.PathLike, *, comm=None):
        self.path = Path(path).absolute()
        self.comm = comm
        rank = 0 if comm is None else comm.rank
        staging = None
        error = None
        if rank == 0:
            try:
                if self.path.exists() and not self.path.is_dir():
                    raise NotADirectoryError(f"--out {self.path} exists and is not a folder: choose another path")
                self.path.mkdir(parents=True, exist_ok=True)
                staging = self.path / f".staging-{uuid.uuid4().hex[:12]}"
                staging.mkdir()
            except OSError as exc:
                error = f"cannot create output folder {self.path}: {exc.strerror or exc}"
        if comm is not None:
            staging, error = comm.bcast((staging, error), root=0)
        if error:
            raise InputError(error)
        assert staging is not None
        self.staging: Path = staging
        self._done = False
        self.t0 = time.time()

    def file(self, name: str) -> Path:
        """Path of a result file (inside the staging folder until commit)."""
        p = self.staging / name
        if self.comm is None or self.comm.rank == 0:
            p.parent.mkdir(parents=True, exist_ok=True)
        if self.comm is not None:
            self.comm.barrier()
        return p

    def live(self, name: str) -> Path:
        """Path in the final folder, for state written during the run."""
        p = self.path / name
        if self.comm is None or self.comm.rank == 0:
            p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        """Write a JSON result file (rank 0) and return its staged path."""
        p = self.file(name)
        if self.comm is None or self.comm.rank == 0:
            atomic_write_json(p, obj)
        return p

    def commit(self, summary: Mapping[str, Any] | None = None) -> None:
        """Move the staged files into place; write ``manifest.json`` last."""
        if self._done:
            return
        if self.comm is not None:
            self.comm.barrier()
        rank = 0 if self.comm is None else self.comm.rank
        if rank == 0:
            names = sorted(p.name for p in self.staging.iterdir())
            old_manifest = self.path / MANIFEST
            if old_manifest.exists():
                old_manifest.unlink()
            for name in names:
                src = self.staging / name
                dst = self.path / name
                if dst.is_dir() and not dst.is_symlink():
                    shutil.rmtree(dst)
                elif dst.exists() or dst.is_symlink():
                    dst.unlink()
                os.replace(src, dst)
            shutil.rmtree(self.staging, ignore_errors=True)
            manifest = {
                "command": " ".join(sys.argv),
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "wall_time_s": round(time.time() - self.t0, 3),
                "files": names,
            }
            if summary is not None:
                manifest["summary"] = to_jsonable(summary)
            atomic_write_json(old_manifest, manifest)
        if self.comm is not None:
            self.comm.barrier()
        self._done = True

    def abort(self) -> None:
        """Discard the staged files (the final folder is left as it was)."""
        if self._done:
            return
        rank = 0 if self.comm is None else self.comm.rank
        if rank == 0:
            shutil.rmtree(self.staging, ignore_errors=True)
        self._done = True

    def __enter__(self) -> ResultDir:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
