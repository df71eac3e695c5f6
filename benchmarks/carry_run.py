"""Carry a stopped long run (``bench_deploy.py --work DIR``) to another machine, and back.

    .venv/bin/python benchmarks/carry_run.py pack runs/full-I benchmarks/carry/full-I
    .venv/bin/python benchmarks/carry_run.py unpack benchmarks/carry/full-I runs/full-I

A ``full`` deployment takes longer than one sitting, and on a machine that is handed back after each sitting
its work folder would be lost. ``pack`` copies what ``--resume`` needs, and nothing else, into a folder that
can travel (in git, say): the checkpoints' metadata, the crimped state and the newest system state, gzipped,
with the sittings' record (``bench_invocations.json``) and the run's log. The newest state is the partial
checkpoint of the stage under way when there is one (it holds the whole state, records and history, so the
finished stages' state files are left out) and otherwise the last finished stage's. A manifest lists every
file with the SHA-256 of its content; ``unpack`` checks them all before it writes anything and refuses to
write into a work folder that already has checkpoints. The VTX series and ``history.csv`` are not carried:
a resumed run writes them again (its series starts at the resume; the history comes from the checkpoint).

Not part of the package: a tool for the benchmarks' own long runs.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import shutil
import sys
from pathlib import Path

from contour_fenicsx.deploy.resume import CRIMPED_STATE_FILE, STAGES, read_stage_meta

MANIFEST = "carry.json"


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _needed(work: Path) -> list[Path]:
    """The files of ``work`` that a resume needs (paths relative to ``work``)."""
    ck = work / "run" / "checkpoints"
    if not ck.is_dir():
        raise SystemExit(f"{ck}: no checkpoints to carry (is {work} a bench_deploy.py --work folder?)")
    keep = sorted(ck.glob("*.json"))
    if (ck / CRIMPED_STATE_FILE).is_file():
        keep.append(ck / CRIMPED_STATE_FILE)
    partial = sorted(f.name.split(".")[0] for f in ck.glob("*.partial.json"))
    if set(partial) - set(STAGES):
        raise SystemExit(f"{ck}: partial checkpoints of unknown stages {sorted(set(partial) - set(STAGES))}")
    finished = [s for s in STAGES if (ck / f"{s}.json").is_file()]
    if len(partial) > 1:
        raise SystemExit(f"{ck}: partial checkpoints of {', '.join(partial)}; a run has one at most (resume it once "
                         "to clear the stale one)")
    if partial:
        newest = f"{partial[0]}.partial"
    elif finished and finished[-1] != "crimp":
        newest = finished[-1]
    else:
        newest = None  # the crimp (or nothing) has finished: its state is the crimped-state file
    if newest is not None:
        meta = read_stage_meta(ck, newest)
        if meta is None:
            raise SystemExit(f"{ck}: the metadata of checkpoint {newest} cannot be read")
        states = sorted(ck.glob(f"{newest}.rank*of{meta['ranks']}.pkl"))
        if len(states) != int(meta["ranks"]):
            raise SystemExit(f"{ck}: checkpoint {newest} has {len(states)} of its {meta['ranks']} state files")
        keep += states
    for extra in (work / "bench_invocations.json", work / "run" / "deploy.log"):
        if extra.is_file():
            keep.append(extra)
    return [p.relative_to(work) for p in keep]


def pack(work: Path, dest: Path) -> None:
    """Copy what a resume of ``work`` needs into ``dest`` (replacing an earlier pack there)."""
    files = _needed(work)
    if dest.exists() and not (dest / MANIFEST).is_file():
        raise SystemExit(f"{dest} exists and is not a carried run; choose another folder")
    tmp = dest.with_name(dest.name + ".packing")  # written whole, then put in place: never a half pack
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    entries = []
    for rel in files:
        data = (work / rel).read_bytes()
        stored = Path(str(rel) + ".gz")
        (tmp / stored).parent.mkdir(parents=True, exist_ok=True)
        (tmp / stored).write_bytes(gzip.compress(data, compresslevel=6, mtime=0))
        entries.append({"path": str(rel), "stored": str(stored), "bytes": len(data), "sha256": _sha(data)})
    (tmp / MANIFEST).write_text(json.dumps({"files": entries}, indent=1) + "\n")
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)
    total = sum((dest / e["stored"]).stat().st_size for e in entries)
    print(f"packed {len(entries)} files of {work} into {dest} ({total / 1e6:.1f} MB)")


def unpack(src: Path, work: Path) -> None:
    """Rebuild the work folder from a pack (all files checked before any is written)."""
    man = src / MANIFEST
    if not man.is_file():
        raise SystemExit(f"{src}: no {MANIFEST}; not a folder written by 'carry_run.py pack'")
    if (work / "run" / "checkpoints").exists():
        raise SystemExit(f"{work}/run/checkpoints exists; unpack into a new folder (or delete that one)")
    entries = json.loads(man.read_text())["files"]
    data = {}
    for e in entries:
        raw = gzip.decompress((src / e["stored"]).read_bytes())
        if len(raw) != e["bytes"] or _sha(raw) != e["sha256"]:
            raise SystemExit(f"{src / e['stored']}: content differs from the manifest; the pack is damaged")
        data[e["path"]] = raw
    for rel, raw in data.items():
        (work / rel).parent.mkdir(parents=True, exist_ok=True)
        (work / rel).write_bytes(raw)
    print(f"unpacked {len(data)} files into {work}; resume with the bench_deploy.py command that started the run")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="action", required=True)
    p = sub.add_parser("pack", help="copy what a resume needs from a work folder")
    p.add_argument("work", type=Path)
    p.add_argument("dest", type=Path)
    u = sub.add_parser("unpack", help="rebuild a work folder from a pack")
    u.add_argument("src", type=Path)
    u.add_argument("work", type=Path)
    a = ap.parse_args(argv)
    if a.action == "pack":
        pack(a.work, a.dest)
    else:
        unpack(a.src, a.work)


if __name__ == "__main__":
    sys.exit(main())
