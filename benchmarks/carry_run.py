"""Carry a stopped long run (``bench_deploy.py --work DIR``) to another machine, and back.

    .venv/bin/python benchmarks/carry_run.py pack runs/full-I /work/carry/full-I-v2
    .venv/bin/python benchmarks/carry_run.py unpack /work/carry/full-I-v2 runs/full-I

A ``full`` deployment takes longer than one sitting, and on a machine that is handed back after each sitting
its work folder would be lost. ``pack`` copies what ``--resume`` needs, and nothing else, into a folder that
can travel: the checkpoints' metadata, the crimped state and the newest system state (data only: ``.npz``
arrays keyed by original indices plus JSON, see :mod:`contour_fenicsx.deploy.resume`), gzipped, with the
sittings' record (``bench_invocations.json``) and the run's log. The newest state is the partial checkpoint
of the stage under way when there is one (it holds the whole state, records and history, so the finished
stages' state files are left out) and otherwise the last finished stage's. A manifest lists every file with
the SHA-256 of its content; ``unpack`` checks them all before it writes anything and refuses to write into a
work folder that already has checkpoints. The VTX series and ``history.csv`` are not carried: a resumed run
writes them again (its series starts at the resume; the history comes from the checkpoint). The checkpoints
resume on any number of ranks.

Packs are kept outside the repository (no large binaries in git): the finished 2 x 72 run on case I is
``/work/carry/full-I-v2``. It was converted from the pack of per-rank pickles that older versions wrote
(``benchmarks/carry/full-I`` in the git history: ``c=$(git log -1 --format=%h -- benchmarks/carry/full-I)~1;
git archive $c benchmarks/carry/full-I | tar x`` gets it back; the pack folder is ``benchmarks/carry/full-I``) by

    .venv/bin/mpiexec -n 2 .venv/bin/python benchmarks/carry_run.py convert OLD_PACK /work/carry/full-I-v2 --case I
    .venv/bin/python benchmarks/carry_run.py verify /work/carry/full-I-v2 --case I
    .venv/bin/mpiexec -n 2 .venv/bin/python benchmarks/carry_run.py verify /work/carry/full-I-v2 --case I

``convert`` runs on the rank count of the old pack (pickles hold one rank's part each): it restores the
pickled state into the rebuilt system, writes it in the data-only format, evaluates the static residual
(``residual_norm_final``) and packs the result, with the residual in ``conversion.json``. ``verify``
restores the new pack on any rank count and compares its residual with that number.

Not part of the package: a tool for the benchmarks' own long runs.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import argparse
import gzip
import hashlib
import json
import pickle  # LOUD: only `convert` reads the old per-rank pickles, once, from our own pack; never the package
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from contour_fenicsx.anatomy import get_anatomy
from contour_fenicsx.deploy import resume
from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.resume import CRIMPED_STATE_FILE, STAGES, read_stage_meta, save_stage_checkpoint
from contour_fenicsx.io.checkpoint import write_npz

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
        state = ck / f"{newest}.state.npz"
        if not state.is_file():
            raise SystemExit(f"{ck}: checkpoint {newest} has no state file {state.name}")
        keep.append(state)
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


# ---------------------------------------------------------------------------- conversion of the old packs
CONVERSION = "conversion.json"


def _deployment(work: Path, case: str, comm: Any) -> Deployment:
    """The deployment of a carried run, on its checkpoint folder (its parameters.json)."""
    ck = work / "run" / "checkpoints"
    params = resume.saved_parameters(ck)
    anatomy = get_anatomy(case, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    return Deployment(params, anatomy, comm=comm, checkpoint_dir=ck, checkpoint_every_s=1e12)


def _legacy_load(folder: Path, stage: str, system: Any, *, comm: Any) -> dict:
    """Restore a per-rank pickle checkpoint and write it again as data (replaces resume.load_stage_checkpoint).

    LOUD: this unpickles, i.e. runs whatever the file says. Use it on packs this project wrote, nowhere else.
    """
    meta = read_stage_meta(folder, stage)
    if meta is None or int(meta.get("ranks", -1)) != comm.size:
        raise SystemExit(f"{folder}: checkpoint {stage} is missing or was written on {meta and meta.get('ranks')} "
                         f"ranks; run convert under mpiexec -n {meta and meta.get('ranks')}")
    pkl = folder / f"{stage}.rank{comm.rank}of{comm.size}.pkl"
    state = pickle.loads(pkl.read_bytes())  # noqa: S301  (our own pack, converted once)
    system.restore(state)
    if state.get("search") is not None:
        system.contact.set_search_state(state["search"])
    old = {k: v for k, v in meta.items() if k not in ("ranks", "stage")}
    save_stage_checkpoint(folder, stage, system, comm=comm, meta=old)
    return meta


def _rewrite_crimped_state(path: Path) -> None:
    """Give a crimped-state file of the older layout (already arrays only) its format version and checksum."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(bytes(arrays.pop("meta")).decode())
    write_npz(path, arrays, {k: v for k, v in meta.items() if k not in ("format_version", "sha256")})


def convert(src: Path, dest: Path, *, case: str) -> None:
    """Convert an old pack (per-rank pickles) into a data-only pack at ``dest`` (collective, on its rank count)."""
    comm = MPI.COMM_WORLD
    tmp = Path(comm.bcast(tempfile.mkdtemp(prefix="carry-convert-") if comm.rank == 0 else None, root=0))
    work = tmp / "work"
    if comm.rank == 0:
        unpack(src, work)
        _rewrite_crimped_state(work / "run" / "checkpoints" / CRIMPED_STATE_FILE)
    comm.barrier()
    dep = _deployment(work, case, comm)
    original = resume.load_stage_checkpoint
    resume.load_stage_checkpoint = _legacy_load  # type: ignore[assignment]  # the one-off conversion
    try:
        m = dep.run(resume=True)
    finally:
        resume.load_stage_checkpoint = original
    comm.barrier()
    if comm.rank == 0:
        for f in (work / "run" / "checkpoints").glob("*.pkl"):
            f.unlink()
        pack(work, dest)
        record = {"converted_from": str(src), "ranks": comm.size, "case": case,
                  "residual_norm_final": m["residual_norm_final"], "u_tip_final_mm": m["u_tip_final_mm"],
                  "kinetic_energy_final": m["kinetic_energy_final"]}
        (dest / CONVERSION).write_text(json.dumps(record, indent=1) + "\n")
        print(f"converted {src} -> {dest}: residual {m['residual_norm_final']:.12g} N on {comm.size} ranks")
        shutil.rmtree(tmp)


def verify(src: Path, *, case: str) -> None:
    """Restore a converted pack (on this run's rank count) and compare its residual with the conversion's."""
    comm = MPI.COMM_WORLD
    tmp = Path(comm.bcast(tempfile.mkdtemp(prefix="carry-verify-") if comm.rank == 0 else None, root=0))
    if comm.rank == 0:
        unpack(src, tmp / "work")
    comm.barrier()
    m = _deployment(tmp / "work", case, comm).run(resume=True)
    if comm.rank == 0:
        ref = json.loads((src / CONVERSION).read_text())
        a, b = m["residual_norm_final"], ref["residual_norm_final"]
        print(f"verify {src} on {comm.size} rank(s): residual {a:.12g} N, at conversion ({ref['ranks']} ranks) "
              f"{b:.12g} N, relative difference {abs(a - b) / abs(b):.3g}")
        shutil.rmtree(tmp)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="action", required=True)
    p = sub.add_parser("pack", help="copy what a resume needs from a work folder")
    p.add_argument("work", type=Path)
    p.add_argument("dest", type=Path)
    u = sub.add_parser("unpack", help="rebuild a work folder from a pack")
    u.add_argument("src", type=Path)
    u.add_argument("work", type=Path)
    c = sub.add_parser("convert", help="convert a pack of per-rank pickles (older versions) to data only")
    c.add_argument("src", type=Path)
    c.add_argument("dest", type=Path)
    c.add_argument("--case", default="I", help="the bundled case the run deployed into")
    v = sub.add_parser("verify", help="restore a converted pack and compare its residual")
    v.add_argument("src", type=Path)
    v.add_argument("--case", default="I")
    a = ap.parse_args(argv)
    if a.action == "pack":
        pack(a.work, a.dest)
    elif a.action == "unpack":
        unpack(a.src, a.work)
    elif a.action == "convert":
        convert(a.src, a.dest, case=a.case)
    else:
        verify(a.src, case=a.case)


if __name__ == "__main__":
    sys.exit(main())
