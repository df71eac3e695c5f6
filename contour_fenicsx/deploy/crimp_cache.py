"""A folder of crimped states, so that the crimp of one device in one catheter is computed once.

Stage 0 (the crimp, docs/deploy.md) does not depend on the anatomy, the
release height, the friction case of the release or anything after it, and
it is the same computation for every run of a study; for the ``full`` device
it is a large part of a deployment. A crimped state made by this very code
with the same braid and the same crimp parameters is therefore reused: the
run imports it as ``--crimped-state`` would (the paper's imported preloaded
configuration) and says so in ``metrics.json`` (``crimped_state_imported``,
``crimped_state_from_cache``).

The key of an entry is a SHA-256 over the braid's parameters, every
deployment parameter except those of :data:`AFTER_CRIMP`, and the source of
the whole package: any change to the code makes a new key, so a state is
never taken from another version. Entries are written atomically and never
changed; delete the folder to drop them all.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from contour_fenicsx.io.results import atomic_write_bytes

__all__ = ["AFTER_CRIMP", "CACHE_ENV", "CrimpCache", "default_cache_folder"]

#: Deployment parameters that the crimp does not read (the stages after it, the anatomy, the record).
AFTER_CRIMP = frozenset({
    "preset", "release_height_mm", "hub_final_offset_mm", "friction", "d1_damping_factor", "wall_edge_length_mm",
    "settle_time_s", "approach_time_s", "blooming_time_s", "release_time_s", "hold_time_s", "max_release_time_s",
    "release_max_step_fraction", "hub_release_time_s", "kinetic_energy_tol_mJ", "equilibrium_deflection_wire_radii",
    "equilibrium_net_force_fraction", "equilibrium_pole_drift_mm",
    "settle_predictor", "approach_predictor", "blooming_predictor", "axial_step_mm",
    "max_translation_update_wire_radii", "free_translation_update_wire_radii", "translation_cap",
    "freeze_idle_wall", "output_every",
})

#: Environment variable naming the cache folder (default: ``~/.cache/contour-fenicsx/crimped``; ``off``: none).
CACHE_ENV = "CONTOUR_FENICSX_CRIMP_CACHE"


def default_cache_folder() -> Path | None:
    """The folder of :data:`CACHE_ENV` (``None`` when it says ``off``), else ``$XDG_CACHE_HOME/contour-fenicsx/crimped``.

    ``XDG_CACHE_HOME`` defaults to ``~/.cache``.
    """
    env = os.environ.get(CACHE_ENV)
    if env == "off":
        return None
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "contour-fenicsx" / "crimped"


def _source_digest() -> str:
    """SHA-256 of every Python source of the package (relative paths and contents)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


class CrimpCache:
    """Crimped-state files keyed by what the crimp depends on.

    Args:
        folder: Where the entries live (created when the first is stored).
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)

    @staticmethod
    def key(params: Any, braid: Any) -> str:
        """The entry's key for these :class:`DeploymentParameters` and :class:`BraidParameters`."""
        crimp = {k: v for k, v in sorted(params.as_dict().items()) if k not in AFTER_CRIMP}
        text = json.dumps({"braid": braid.as_dict(), "parameters": crimp, "source": _source_digest()},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def path(self, key: str) -> Path:
        """The file of ``key`` (it may not exist)."""
        return self.folder / f"{key}.npz"

    def lookup(self, key: str) -> Path | None:
        """The stored crimped state of ``key``, or ``None``."""
        p = self.path(key)
        return p if p.is_file() else None

    def store(self, key: str, crimped_state: Path) -> Path:
        """Keep a copy of ``crimped_state`` under ``key`` (atomic; an existing entry is left as it is)."""
        p = self.path(key)
        if not p.is_file():
            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(p, Path(crimped_state).read_bytes())
        return p
