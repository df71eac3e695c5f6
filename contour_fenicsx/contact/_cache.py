"""Keep Numba's on-disk cache of the contact kernels in step with their sources.

The kernels are compiled with ``cache=True`` and call each other across
modules (``_wire_wire`` inlines ``_laws`` and ``_closest``, for example).
Numba checks a cached kernel only against the file that defines it, so after
an edit of ``_laws.py`` the cached ``_wire_wire`` kernels would still run the
old law. Importing this module (``contour_fenicsx.contact`` does it first)
compares a digest of all the kernel sources with the one stored beside the
cache and, when they differ, removes the cached kernels of every module
listed here, so that they compile again from today's sources.

Only the default cache location (``__pycache__`` next to the sources) is
handled; with ``NUMBA_CACHE_DIR`` set, clear that folder after editing a kernel.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path

#: The contact modules that hold ``cache=True`` kernels.
KERNEL_MODULES = (
    "_broadphase", "_closest", "_deepest", "_laws", "_pattern", "_petsc", "_pieces", "_records", "_wire_surface",
    "_wire_wire",
)

_HERE = Path(__file__).resolve().parent
_STAMP = "contact-kernel-sources.sha256"


def sources_digest(folder: Path = _HERE, modules: tuple[str, ...] = KERNEL_MODULES) -> str:
    """SHA-256 of the kernel modules' sources, in the order of ``modules``."""
    h = hashlib.sha256()
    for name in modules:
        h.update(name.encode())
        h.update((folder / f"{name}.py").read_bytes())
    return h.hexdigest()


def refresh(folder: Path = _HERE, modules: tuple[str, ...] = KERNEL_MODULES) -> bool:
    """Remove the cached kernels of ``modules`` if any of their sources changed.

    Safe to call from several processes at once (removals of missing files are
    ignored; the digest is written through a temporary file and a rename).

    Returns:
        True if stale cache entries were removed (or none had a digest yet).
    """
    cache = folder / "__pycache__"
    stamp = cache / _STAMP
    digest = sources_digest(folder, modules)
    if not cache.is_dir():  # nothing cached yet: only the digest to write
        with contextlib.suppress(OSError):
            cache.mkdir(exist_ok=True)
            _write_stamp(stamp, digest)
        return False
    with contextlib.suppress(OSError):
        if stamp.read_text().strip() == digest:
            return False
    for name in modules:
        for entry in list(cache.glob(f"{name}.*.nbi")) + list(cache.glob(f"{name}.*.nbc")):
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
    with contextlib.suppress(OSError):
        _write_stamp(stamp, digest)
    return True


def _write_stamp(stamp: Path, digest: str) -> None:
    tmp = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
    tmp.write_text(digest + "\n")
    tmp.replace(stamp)


if os.environ.get("NUMBA_CACHE_DIR") is None:
    refresh()
