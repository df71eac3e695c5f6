"""A corpus of damaged lumen surfaces, made from a bundled case (issue 29, item 4).

Each entry of :data:`CASES` writes one damaged surface file into a folder
(pure functions of the base surface: nothing here is committed as a file)
and says what ``contour-fenicsx anatomy --surface FILE`` must do with it:
import it and list the repairs it made in ``anatomy.json``
(``source.repairs``), or refuse it with one line that says what to change.
``tests/test_surface_corpus.py`` runs every entry through the CLI.

By hand: ``.venv/bin/python tests/surface_corpus.py DIR`` writes the whole
corpus into DIR and prints, for each file, the command line to try.
"""

from __future__ import annotations

import argparse
import struct
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contour_fenicsx import tags
from contour_fenicsx.io.surfaces import write_surface
from contour_fenicsx.meshes.anatomy import build_case

#: Edge length of the base case and of the imports (coarse: the corpus is about inputs, not resolution).
EDGE_MM = 0.8


@dataclass(frozen=True)
class Base:
    """The undamaged surface: a bundled case's wall with its neck plane (mm)."""

    points: np.ndarray
    triangles: np.ndarray
    sac: np.ndarray  # per triangle: True on the sac
    neck_center: np.ndarray
    neck_normal: np.ndarray
    outlet_centers: np.ndarray
    outlet_normals: np.ndarray
    outlet_diameters: np.ndarray


def base_surface(case: str = "I", *, edge_length_mm: float = EDGE_MM) -> Base:
    """The bundled case ``case`` as plain arrays (built with gmsh, not cached)."""
    a = build_case(case, edge_length_mm=edge_length_mm)
    assert a.neck is not None
    return Base(
        points=a.points.copy(), triangles=a.triangles.copy(), sac=a.cell_tags == tags.SAC,
        neck_center=a.neck.center.copy(), neck_normal=a.neck.normal.copy(),
        outlet_centers=np.array([o.center for o in a.outlets]), outlet_normals=np.array([o.normal for o in a.outlets]),
        outlet_diameters=np.array([o.diameter_mm for o in a.outlets]),
    )


@dataclass(frozen=True)
class Expect:
    """What the CLI must do with a case.

    Attributes:
        refused: A regular expression the one error line must match (the
            problem and what to change), or ``None``: the surface is imported.
        repairs: Words that must each appear in one entry of
            ``source.repairs`` of ``anatomy.json`` (imported cases).
    """

    refused: str | None = None
    repairs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Written:
    """A written case: the file and the options of ``contour-fenicsx anatomy`` besides ``--surface``/``--out``."""

    path: Path
    args: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------
# writers (STL by hand, for exact control over damaged files)
# ---------------------------------------------------------------------------


def write_binary_stl(path: Path, points: np.ndarray, triangles: np.ndarray, *, count: int | None = None) -> Path:
    """Binary STL (float32 corners, unshared); ``count`` overrides the header's triangle count."""
    tri = np.asarray(points, float)[np.asarray(triangles, np.int64)].astype("<f4")
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).astype("<f4")
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = n, tri
    with open(path, "wb") as f:
        f.write(b"surface corpus".ljust(80, b" "))
        f.write(struct.pack("<I", len(tri) if count is None else count))
        f.write(rec.tobytes())
    return path


def ascii_stl_text(points: np.ndarray, triangles: np.ndarray) -> list[str]:
    """The lines of an ASCII STL."""
    lines = ["solid corpus"]
    for a, b, c in np.asarray(triangles, np.int64):
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {x!r} {y!r} {z!r}" for x, y, z in np.asarray(points, float)[[a, b, c]].tolist()]
        lines += [" endloop", "endfacet"]
    lines.append("endsolid corpus")
    return lines


def _neck_args(b: Base, *, point=None, normal=None) -> list[str]:
    p = b.neck_center if point is None else point
    n = b.neck_normal if normal is None else normal
    return ["--neck-point", *map(repr, map(float, p)), "--neck-normal", *map(repr, map(float, n))]


def _ring(b: Base, v: int) -> np.ndarray:
    return np.any(b.triangles == v, axis=1)


def _dome_vertex(b: Base) -> int:
    sac_v = np.unique(b.triangles[b.sac])
    return int(sac_v[np.argmax((b.points[sac_v] - b.neck_center) @ b.neck_normal)])


# ---------------------------------------------------------------------------
# the cases: each writes one file into ``folder`` and returns it with its options
# ---------------------------------------------------------------------------


def clean(b: Base, folder: Path) -> Written:
    """The undamaged case as binary STL (corners unshared, as every STL)."""
    return Written(write_binary_stl(folder / "clean.stl", b.points, b.triangles), _neck_args(b))


def flipped_triangles(b: Base, folder: Path) -> Written:
    """A third of the triangles reversed (shared points: VTP)."""
    t = b.triangles.copy()
    flip = np.random.default_rng(7).random(len(t)) < 1 / 3
    t[flip] = t[flip][:, ::-1]
    return Written(write_surface(folder / "flipped.vtp", b.points, t), _neck_args(b))


def all_flipped(b: Base, folder: Path) -> Written:
    """Every triangle reversed: the surface points into the lumen."""
    return Written(write_surface(folder / "inward.vtp", b.points, b.triangles[:, ::-1]), _neck_args(b))


def duplicate_vertices(b: Base, folder: Path) -> Written:
    """Every triangle with its own three corners (no point shared; PLY keeps the points as written)."""
    p = b.points[b.triangles].reshape(-1, 3)
    t = np.arange(len(p)).reshape(-1, 3)
    return Written(write_surface(folder / "duplicate-points.ply", p, t), _neck_args(b))


def unreferenced_vertices(b: Base, folder: Path) -> Written:
    """Extra points no triangle uses, some far away and one NaN (VTP keeps them)."""
    extra = np.array([[1e3, 0, 0], [0, -5e2, 0], [0.1, 0.2, 0.3], [np.nan, 0, 0]])
    return Written(write_surface(folder / "unreferenced.vtp", np.vstack([b.points, extra]), b.triangles),
                   _neck_args(b))


def zero_area_triangles(b: Base, folder: Path) -> Written:
    """Needles: an edge split at its midpoint with the flat triangle left in; triangles with a repeated corner."""
    p, t = b.points.copy(), b.triangles.copy()
    extra: list[np.ndarray] = []
    rows: list[tuple[int, int, int]] = []
    for i in range(0, len(t), max(1, len(t) // 12))[:10]:
        a, c, d = (int(x) for x in t[i])  # split the triangle's edge a-c at m: (a, m, d), (m, c, d)
        m = len(p) + len(extra)
        extra.append(0.5 * (p[a] + p[c]))
        t[i] = (a, m, d)
        rows.append((m, c, d))
        rows.append((a, c, m))  # flat: closes the split edge against the neighbour across a-c
    rows += [(int(t[0, 0]), int(t[0, 0]), int(t[0, 1]))] * 2  # repeated corners
    return Written(write_surface(folder / "needles.vtp", np.vstack([p, extra]), np.vstack([t, rows])), _neck_args(b))


def duplicate_triangles(b: Base, folder: Path) -> Written:
    """Twenty triangles written twice (the second copy reversed for half of them)."""
    dup = b.triangles[::80][:20].copy()
    dup[::2] = dup[::2, ::-1]
    return Written(write_surface(folder / "duplicate-triangles.vtp", b.points, np.vstack([b.triangles, dup])),
                   _neck_args(b))


def small_debris(b: Base, folder: Path) -> Written:
    """A small closed fleck (a tetrahedron 0.3 mm across) floating next to the vessel."""
    c = b.points.mean(axis=0) + [0.0, 0.0, 12.0]
    tet = c + 0.3 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    n = len(b.points)
    tt = n + np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Written(write_binary_stl(folder / "debris.stl", np.vstack([b.points, tet]), np.vstack([b.triangles, tt])),
                   _neck_args(b))


def metres_scaled(b: Base, folder: Path) -> Written:
    """In metres, with the factor given."""
    return Written(write_binary_stl(folder / "metres-scaled.stl", b.points * 1e-3, b.triangles),
                   [*_neck_args(b), "--scale", "1000"])


def inches_scaled(b: Base, folder: Path) -> Written:
    """In inches, with the factor given."""
    return Written(write_binary_stl(folder / "inches-scaled.stl", b.points / 25.4, b.triangles),
                   [*_neck_args(b), "--scale", "25.4"])


def neck_normal_reversed(b: Base, folder: Path) -> Written:
    """The neck normal given pointing into the parent vessel (away from the sac)."""
    return Written(write_binary_stl(folder / "normal-reversed.stl", b.points, b.triangles),
                   _neck_args(b, normal=-b.neck_normal))


def hole(b: Base, folder: Path) -> Written:
    """A hole in the sac: the triangles around the dome vertex removed."""
    return Written(write_binary_stl(folder / "hole.stl", b.points, b.triangles[~_ring(b, _dome_vertex(b))]),
                   _neck_args(b))


def missing_triangle(b: Base, folder: Path) -> Written:
    """One triangle missing on the vessel wall."""
    i = int(np.flatnonzero(~b.sac)[len(b.triangles) // 3])
    return Written(write_binary_stl(folder / "missing-triangle.stl", b.points, np.delete(b.triangles, i, axis=0)),
                   _neck_args(b))


def non_manifold_edge(b: Base, folder: Path) -> Written:
    """A fin: a third triangle on one edge of the vessel."""
    a, c = (int(x) for x in b.triangles[np.flatnonzero(~b.sac)[10], :2])
    fin = 0.5 * (b.points[a] + b.points[c]) + [0.0, 0.0, 0.7]
    return Written(write_binary_stl(folder / "fin.stl", np.vstack([b.points, fin]),
                                    np.vstack([b.triangles, [[a, c, len(b.points)]]])), _neck_args(b))


def non_manifold_vertex(b: Base, folder: Path) -> Written:
    """A pinch: a vessel vertex and a sac vertex made one (two fans of triangles meet at one point)."""
    t = b.triangles.copy()
    sac_v = np.unique(t[b.sac])
    ves_v = np.setdiff1d(np.unique(t[~b.sac]), sac_v)
    u = int(sac_v[len(sac_v) // 2])
    d = np.linalg.norm(b.points[ves_v] - b.points[u], axis=1)
    v = int(ves_v[np.argmin(d)])
    t[t == v] = u
    return Written(write_surface(folder / "pinch.vtp", b.points, t), _neck_args(b))


def self_intersection(b: Base, folder: Path) -> Written:
    """The dome vertex pulled down through the parent vessel: its triangles pierce the vessel wall."""
    p = b.points.copy()
    d = float(b.outlet_diameters.max())
    p[_dome_vertex(b)] = b.neck_center - 1.6 * d * b.neck_normal
    return Written(write_binary_stl(folder / "self-intersection.stl", p, b.triangles), _neck_args(b))


def two_pieces(b: Base, folder: Path) -> Written:
    """The surface twice, side by side."""
    shift = np.array([0.0, 0.0, 1.5 * float(np.ptp(b.points[:, 2])) + 5.0])
    n = len(b.points)
    return Written(write_binary_stl(folder / "two-pieces.stl", np.vstack([b.points, b.points + shift]),
                                    np.vstack([b.triangles, b.triangles + n])), _neck_args(b))


def metres(b: Base, folder: Path) -> Written:
    """In metres, without a factor."""
    return Written(write_binary_stl(folder / "metres.stl", b.points * 1e-3, b.triangles), _neck_args(b, point=b.neck_center * 1e-3))


def inches(b: Base, folder: Path) -> Written:
    """In inches, without a factor."""
    return Written(write_binary_stl(folder / "inches.stl", b.points / 25.4, b.triangles),
                   _neck_args(b, point=b.neck_center / 25.4))


def empty_file(b: Base, folder: Path) -> Written:
    """Zero bytes."""
    path = folder / "empty.stl"
    path.write_bytes(b"")
    return Written(path, ["--no-neck"])


def truncated_binary_stl(b: Base, folder: Path) -> Written:
    """A binary STL cut off in the middle of a triangle record (the header promises all of them)."""
    path = write_binary_stl(folder / "truncated.stl", b.points, b.triangles)
    data = path.read_bytes()
    path.write_bytes(data[: 84 + 50 * (len(b.triangles) // 2) + 17])
    return Written(path, _neck_args(b))


def truncated_binary_stl_solid_header(b: Base, folder: Path) -> Written:
    """A truncated binary STL whose header begins with ``solid`` (as some exporters write): not ASCII either."""
    path = write_binary_stl(folder / "truncated-solid.stl", b.points, b.triangles)
    data = bytearray(path.read_bytes())
    data[:14] = b"solid exporter"
    path.write_bytes(bytes(data[: len(data) // 2]))
    return Written(path, _neck_args(b))


def ascii_stl(b: Base, folder: Path) -> Written:
    """A sound ASCII STL whose solid name is not ASCII."""
    lines = ascii_stl_text(b.points, b.triangles)
    lines[0] = "solid vaisseau \u00e9"
    path = folder / "ascii.stl"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return Written(path, _neck_args(b))


def binary_stl_wrong_count(b: Base, folder: Path) -> Written:
    """A complete binary STL whose header announces fewer triangles than it holds."""
    return Written(write_binary_stl(folder / "wrong-count.stl", b.points, b.triangles, count=len(b.triangles) // 2),
                   _neck_args(b))


def ascii_stl_wrong_count(b: Base, folder: Path) -> Written:
    """An ASCII STL with a facet of two vertices (a vertex line lost)."""
    lines = ascii_stl_text(b.points, b.triangles)
    k = 1 + 7 * (len(b.triangles) // 2) + 4  # the third vertex line of a facet in the middle
    assert lines[k].lstrip().startswith("vertex")
    del lines[k]
    path = folder / "ascii-wrong-count.stl"
    path.write_text("\n".join(lines) + "\n")
    return Written(path, _neck_args(b))


def nan_coordinates(b: Base, folder: Path) -> Written:
    """A used point with a NaN coordinate (ASCII STL)."""
    p = b.points.copy()
    p[b.triangles[5, 0], 1] = np.nan
    path = folder / "nan.stl"
    path.write_text("\n".join(ascii_stl_text(p, b.triangles)) + "\n")
    return Written(path, _neck_args(b))


def huge_coordinates(b: Base, folder: Path) -> Written:
    """A used point at 1e30 (VTP keeps float64)."""
    p = b.points.copy()
    p[b.triangles[5, 0]] = [1e30, 0.0, 0.0]
    return Written(write_surface(folder / "huge.vtp", p, b.triangles), _neck_args(b))


def overflow_coordinates(b: Base, folder: Path) -> Written:
    """A point beyond float32 in a binary STL: it reads back as infinite."""
    p = b.points.copy()
    p[b.triangles[5, 0]] = [1e39, 0.0, 0.0]
    with np.errstate(over="ignore", invalid="ignore"):
        path = write_binary_stl(folder / "overflow.stl", p, b.triangles)
    return Written(path, _neck_args(b))


def neck_point_far(b: Base, folder: Path) -> Written:
    """The neck point 30 mm from the sac, in the neck plane."""
    e = np.cross(b.neck_normal, [0.0, 0.0, 1.0] if abs(b.neck_normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    far = b.neck_center + 30.0 * e / np.linalg.norm(e)
    return Written(write_binary_stl(folder / "neck-point-far.stl", b.points, b.triangles), _neck_args(b, point=far))


def neck_above_dome(b: Base, folder: Path) -> Written:
    """The neck point above the dome: the plane misses the surface."""
    high = b.neck_center + 20.0 * b.neck_normal
    return Written(write_binary_stl(folder / "neck-above-dome.stl", b.points, b.triangles), _neck_args(b, point=high))


def neck_across_vessel(b: Base, folder: Path) -> Written:
    """The neck plane across the parent vessel (normal along the vessel, near an outlet)."""
    c, n = b.outlet_centers[0], b.outlet_normals[0]
    return Written(write_binary_stl(folder / "neck-across-vessel.stl", b.points, b.triangles),
                   _neck_args(b, point=c - 2.0 * n, normal=n))


def sac_too_small(b: Base, folder: Path) -> Written:
    """The whole anatomy at 0.35 of its size: the sac is too small for the smallest device."""
    s = 0.35
    return Written(write_binary_stl(folder / "sac-too-small.stl", b.points * s, b.triangles),
                   [*_neck_args(b, point=b.neck_center * s), "--edge-length", "0.2"])


def sac_too_large(b: Base, folder: Path) -> Written:
    """The whole anatomy at 3.5 times its size: the sac is too large for the largest device."""
    s = 3.5
    return Written(write_binary_stl(folder / "sac-too-large.stl", b.points * s, b.triangles),
                   _neck_args(b, point=b.neck_center * s))


#: name -> (writer, expected outcome).
CASES: dict[str, tuple[Callable[[Base, Path], Written], Expect]] = {
    "clean": (clean, Expect()),
    "ascii-stl": (ascii_stl, Expect()),
    "flipped-triangles": (flipped_triangles, Expect(repairs=("reoriented",))),
    "all-flipped": (all_flipped, Expect(repairs=("outward",))),
    "duplicate-vertices": (duplicate_vertices, Expect(repairs=("merged",))),
    "unreferenced-vertices": (unreferenced_vertices, Expect(repairs=("unreferenced",))),
    "zero-area-triangles": (zero_area_triangles, Expect(repairs=("zero-area", "repeated corner"))),
    "duplicate-triangles": (duplicate_triangles, Expect(repairs=("duplicate triangle",))),
    "small-debris": (small_debris, Expect(repairs=("disconnected",))),
    "metres-scaled": (metres_scaled, Expect(repairs=())),
    "inches-scaled": (inches_scaled, Expect(repairs=())),
    "neck-normal-into-vessel": (neck_normal_reversed, Expect(repairs=("neck normal",))),
    "hole": (hole, Expect(refused=r"hole in the wall.*fill holes")),
    "missing-triangle": (missing_triangle, Expect(refused=r"(hole in the wall|smaller than min_outlet_diameter).*fill holes")),
    "non-manifold-edge": (non_manifold_edge, Expect(refused=r"non-manifold edge.*repair the segmentation")),
    "non-manifold-vertex": (non_manifold_vertex, Expect(refused=r"non-manifold vertex.*repair the segmentation")),
    "self-intersection": (self_intersection, Expect(refused=r"intersect.*repair the segmentation")),
    "two-pieces": (two_pieces, Expect(refused=r"separate pieces.*keep only")),
    "metres": (metres, Expect(refused=r"metres.*--scale 1000")),
    "inches": (inches, Expect(refused=r"inches.*--scale 25\.4")),
    "empty-file": (empty_file, Expect(refused=r"is empty")),
    "truncated-binary-stl": (truncated_binary_stl, Expect(refused=r"truncated.*export it again")),
    "truncated-binary-stl-solid-header": (truncated_binary_stl_solid_header,
                                          Expect(refused=r"truncated.*export it again")),
    "binary-stl-wrong-count": (binary_stl_wrong_count, Expect(refused=r"triangle count is wrong.*export it again")),
    "ascii-stl-wrong-count": (ascii_stl_wrong_count, Expect(refused=r"has 2 vertices, not 3.*export it again")),
    "nan-coordinates": (nan_coordinates, Expect(refused=r"NaN or infinite.*export it again")),
    "huge-coordinates": (huge_coordinates, Expect(refused=r"huge coordinates.*1e\+30.*export it again")),
    "overflow-coordinates": (overflow_coordinates, Expect(refused=r"NaN or infinite.*export it again")),
    "neck-point-far": (neck_point_far, Expect(refused=r"neck point.*--neck-point")),
    "neck-above-dome": (neck_above_dome, Expect(refused=r"neck point.*--neck-point")),
    "neck-across-vessel": (neck_across_vessel, Expect(refused=r"parent vessel.*--neck-point.*--neck-normal")),
    "sac-too-small": (sac_too_small, Expect(refused=r"too small for the smallest.*--scale")),
    "sac-too-large": (sac_too_large, Expect(refused=r"too large for the largest.*--scale")),
}


def write_case(name: str, base: Base, folder: Path) -> tuple[Written, Expect]:
    """Write case ``name`` into ``folder`` (created); returns the file with its options, and the expectation."""
    writer, expect = CASES[name]
    folder.mkdir(parents=True, exist_ok=True)
    return writer(base, folder), expect


def main(argv: list[str] | None = None) -> int:
    """Write the corpus into a folder and print the command line for each file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--case", default="I", choices=("I", "II", "III"), help="bundled case to damage (default I)")
    args = ap.parse_args(argv)
    base = base_surface(args.case)
    for name in CASES:
        w, e = write_case(name, base, args.folder)
        outcome = f"refused: /{e.refused}/" if e.refused else f"imported, repairs: {', '.join(e.repairs) or '-'}"
        print(f"# {name}: {outcome}")
        print(" ".join(["contour-fenicsx anatomy --surface", str(w.path), *w.args, "--edge-length", str(EDGE_MM),
                        "--no-png", "--out", str(args.folder / f"out-{name}")]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
