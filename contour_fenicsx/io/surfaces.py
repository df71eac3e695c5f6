"""Surface files: read and write STL, VTP, PLY, OBJ (and legacy VTK) lumen surfaces; render an anatomy to PNG.

Reading goes through pyvista/VTK. Polygons with more than three corners are
split into triangles; lines and vertices in the file are ignored. Files that
cannot be read, or hold no polygons, raise :class:`InputError` naming the
file. Nothing here changes coordinates: units are the caller's business (the
anatomy import checks them).
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from contour_fenicsx import tags
from contour_fenicsx.errors import InputError
from contour_fenicsx.geometry import loop_length

#: File name endings the readers accept.
SURFACE_SUFFIXES = (".stl", ".vtp", ".ply", ".obj", ".vtk")


@contextlib.contextmanager
def _quiet_vtk():
    """Silence VTK's own error printing; failures are detected from the result."""
    import pyvista as pv  # lazy: pyvista loads VTK, only reading, writing and pictures need it

    root = logging.getLogger()
    old_level = root.level
    root.setLevel(logging.CRITICAL)
    try:
        with warnings.catch_warnings(), pv.vtk_verbosity("off"):
            warnings.simplefilter("ignore")
            yield
    finally:
        root.setLevel(old_level)


def _polydata_triangles(poly) -> np.ndarray:
    """Triangles (m, 3) of a PolyData's polygons, fan-splitting larger polygons."""
    faces = np.asarray(poly.faces, dtype=np.int64)  # polygons only (not lines or vertices)
    if faces.size == 0:
        return np.empty((0, 3), dtype=np.int64)
    tris = []
    i = 0
    n = len(faces)
    # fast path: all triangles
    if n % 4 == 0 and np.all(faces[::4] == 3):
        return faces.reshape(-1, 4)[:, 1:].copy()
    while i < n:
        k = int(faces[i])
        if k < 3 or i + 1 + k > n:
            raise InputError(f"malformed polygon list (a polygon with {k} corners)")
        v = faces[i + 1 : i + 1 + k]
        for j in range(1, k - 1):
            tris.append((v[0], v[j], v[j + 1]))
        i += 1 + k
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def _stl_is_ascii(path: Path) -> bool:
    """Whether an STL file is ASCII: it starts with ``solid`` and is not a binary STL of exactly the right size.

    (Some exporters begin the 80-byte header of a binary STL with ``solid``.)
    """
    with open(path, "rb") as f:
        head = f.read(84)
    if not head.lstrip().lower().startswith(b"solid"):
        return False
    return not (len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == path.stat().st_size)


def _binary_stl_problem(path: Path) -> str | None:
    """What is wrong with the size of a binary STL (its header's triangle count against the bytes), or ``None``."""
    size = path.stat().st_size
    if size < 84:
        return f"it is {size} bytes long, shorter than a binary STL header (84 bytes), and not ASCII STL"
    with open(path, "rb") as f:
        count = int(np.frombuffer(f.read(84)[80:], dtype="<u4")[0])
    expected = 84 + 50 * count
    whole, rest = divmod(size - 84, 50)
    if size < expected:
        return (f"the binary STL header announces {count} triangles ({expected} bytes) but the file has {size} "
                f"bytes ({whole} complete triangles): it is truncated")
    if rest == 0 and whole != count:
        return f"the binary STL header announces {count} triangles but the file holds {whole}: its triangle count is wrong"
    return None


def _stl_content_problem(path: Path, ascii_stl: bool) -> str | None:
    """Why the STL reader found no surface in ``path``: the first malformed facet or non-finite coordinate."""
    if not ascii_stl:
        count = (path.stat().st_size - 84) // 50
        rec = np.fromfile(path, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")], count=count, offset=84)
        bad = np.flatnonzero(~np.isfinite(rec["v"]).all(axis=(1, 2)))
        if len(bad):
            return f"triangle #{int(bad[0])} (of {count}) has NaN or infinite coordinates"
        return None
    facet, nv = 0, -1
    for k, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        w = line.split()
        if not w:
            continue
        if w[0] == "facet":
            facet, nv = facet + 1, 0
        elif w[0] == "vertex":
            if len(w) != 4:
                return f"line {k}: a vertex needs three coordinates, got {line.strip()!r}"
            try:
                xyz = [float(x) for x in w[1:]]
            except ValueError:
                return f"line {k}: coordinates that are not numbers: {line.strip()!r}"
            if not all(np.isfinite(xyz)):
                return f"line {k}: NaN or infinite coordinates"
            nv += 1
        elif w[0] == "endfacet" and nv != 3:
            return f"facet {facet} (ending on line {k}) has {nv} vertices, not 3"
    if facet == 0:
        return "it holds no facet: neither ASCII STL nor a complete binary STL (truncated?)"
    return None


def read_surface(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a surface file into points (n, 3) float64 and triangles (m, 3) int64.

    Accepts STL (ASCII or binary), VTP, PLY, OBJ and legacy VTK polydata;
    triangles and mixed polygons (quads and larger polygons are split into
    fans, which is exact for the planar convex polygons segmentation tools
    write). Duplicate points are *not* merged here.

    Raises:
        InputError: the file is missing, empty, of an unknown type,
            unreadable, or holds no polygons; for STL files also a truncated
            binary file or a wrong triangle count in its header, and (when
            the reader finds nothing) the first malformed ASCII facet or
            non-finite coordinate.
    """
    import pyvista as pv  # lazy: pyvista loads VTK, only reading, writing and pictures need it

    path = Path(path)
    if not path.exists():
        raise InputError(f"surface file {path} does not exist")
    if not path.is_file():
        raise InputError(f"surface file {path} is not a file")
    suffix = path.suffix.lower()
    if suffix not in SURFACE_SUFFIXES:
        raise InputError(f"surface file {path}: unknown type {suffix!r}; give one of {', '.join(SURFACE_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise InputError(f"surface file {path} is empty; export the surface again")
    ascii_stl = suffix == ".stl" and _stl_is_ascii(path)
    if suffix == ".stl" and not ascii_stl:
        problem = _binary_stl_problem(path)
        if problem is not None:
            raise InputError(f"surface file {path}: {problem}; export it again")
    try:
        with _quiet_vtk():
            data = pv.read(str(path))
    except Exception as exc:  # VTK readers raise many kinds of errors
        raise InputError(f"cannot read surface file {path}: {exc}") from None
    if isinstance(data, pv.MultiBlock):
        data = data.combine()
    if not isinstance(data, pv.PolyData):
        with _quiet_vtk():
            data = data.extract_surface()
    if data.n_points == 0 or data.n_cells == 0:
        problem = _stl_content_problem(path, ascii_stl) if suffix == ".stl" else None
        if problem is not None:
            raise InputError(f"cannot read surface file {path}: {problem}; repair the file or export it again")
        raise InputError(f"cannot read surface file {path}: it holds no surface (unreadable or not a {suffix} surface)")
    tri = _polydata_triangles(data)
    if len(tri) == 0:
        raise InputError(f"surface file {path} holds no polygons (only lines or points?)")
    pts = np.asarray(data.points, dtype=np.float64).copy()
    return pts, tri


def read_points(path: str | Path) -> np.ndarray:
    """Points (n, 3) from a ``.npy`` file or a text file.

    A text file holds ``x y z`` per line, separated by spaces or commas;
    lines starting with ``#`` are skipped.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"points file {path} does not exist")
    try:
        if path.suffix.lower() == ".npy":
            pts = np.load(path, allow_pickle=False)
        else:
            rows = []
            for line in path.read_text().splitlines():
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                rows.append([float(x) for x in line.replace(",", " ").split()])
            pts = np.array(rows, dtype=float)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read points from {path}: {exc}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{path}: expected three coordinates per point, got an array of shape {pts.shape}")
    return np.asarray(pts, dtype=float)


def _polydata(points: np.ndarray, triangles: np.ndarray):
    import pyvista as pv  # lazy: pyvista loads VTK, only reading, writing and pictures need it

    t = np.asarray(triangles, dtype=np.int64)
    faces = np.hstack([np.full((len(t), 1), 3, dtype=np.int64), t]).ravel()
    return pv.PolyData(np.asarray(points, dtype=np.float64), faces)


def write_surface(
    path: str | Path,
    points: np.ndarray,
    triangles: np.ndarray,
    *,
    cell_data: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write a triangle surface; the format follows the suffix (.vtp, .stl, .ply, .obj, .vtk).

    ``cell_data`` arrays (one value per triangle) are kept in VTP/VTK files.
    The file is written next to its final name and renamed into place.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SURFACE_SUFFIXES:
        raise InputError(f"cannot write {path}: unknown type {suffix!r}; give one of {', '.join(SURFACE_SUFFIXES)}")
    poly = _polydata(points, triangles)
    for k, v in (cell_data or {}).items():
        poly.cell_data[k] = np.asarray(v)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        poly.save(tmp, binary=True) if suffix != ".obj" else poly.save(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def read_vtp_with_cell_data(path: str | Path, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, triangles and the cell array ``name`` of a VTP written by :func:`write_surface`."""
    import pyvista as pv  # lazy: pyvista loads VTK, only reading, writing and pictures need it

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} is missing")
    try:
        with _quiet_vtk():
            data = pv.read(str(path))
    except Exception as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, pv.PolyData) or data.n_cells == 0:
        raise InputError(f"{path} holds no triangle surface")
    if name not in data.cell_data:
        raise InputError(f"{path} has no cell array {name!r}")
    tri = _polydata_triangles(data)
    if len(tri) != data.n_cells:
        raise InputError(f"{path} holds cells that are not triangles")
    return np.asarray(data.points, dtype=np.float64).copy(), tri, np.asarray(data.cell_data[name]).copy()


def render_anatomy(anatomy, path: str | Path, *, window_size: tuple[int, int] = (1600, 800)) -> Path:
    """PNG of an anatomy: sac, vessel, neck rim, outlets, neck normal and dome.

    Sac pink, vessel beige, the neck rim red, each outlet in its own colour
    with its tag and diameter. Left: side view with the neck plane edge-on. Right: oblique view from
    above the neck with a see-through sac, so that the rim and the neck
    normal (black arrow) show. Off-screen (no display needed).
    """
    import pyvista as pv  # lazy: pyvista loads VTK, only reading, writing and pictures need it

    path = Path(path)
    a = anatomy
    sac = a.cell_tags == tags.SAC
    size = float(np.linalg.norm(a.points.max(axis=0) - a.points.min(axis=0)))
    lw = max(0.004 * size, 0.04)
    outlet_colors = ["royalblue", "seagreen", "darkorange", "purple", "saddlebrown", "teal", "olive", "navy"]
    if a.neck is not None:
        n, center = a.neck.normal, a.neck.center
    else:
        n, center = np.array([0.0, 0.0, 1.0]), a.points.mean(axis=0)
    q = a.points - a.points.mean(axis=0)
    q -= np.outer(q @ n, n)
    side = np.linalg.svd(q, full_matrices=False)[2][0]  # along the vessel's spread in the neck plane
    across = np.cross(n, side)
    oblique = n + 0.8 * across + 0.35 * side
    views = [(across, n, "side view (neck plane edge-on)", 1.0), (oblique / np.linalg.norm(oblique), n, "oblique view", 0.45)]
    legend = "sac: pink, parent vessel: beige, neck rim: red, outlets: coloured loops"

    with _quiet_vtk():
        pl = pv.Plotter(off_screen=True, shape=(1, 2), window_size=list(window_size), border=False)
        for col, (view_dir, up, title, sac_opacity) in enumerate(views):
            pl.subplot(0, col)
            pl.set_background("white")
            for mask, color, opacity in ((~sac, "#d9c7b8", 1.0), (sac, "#f2a1a1", sac_opacity)):
                if np.any(mask):
                    pl.add_mesh(_polydata(a.points, a.triangles[mask]), color=color, opacity=opacity, show_edges=True,
                                edge_color="#8a8a8a", line_width=0.5)
            for k, o in enumerate(a.outlets):
                color = outlet_colors[k % len(outlet_colors)]
                loop = a.points[np.r_[o.vertices, o.vertices[:1]]]
                pl.add_mesh(pv.lines_from_points(loop).tube(radius=lw), color=color)
                pl.add_point_labels([o.center + 0.6 * o.diameter_mm * o.normal], [str(o.tag)], font_size=16,
                                    text_color=color, shape=None, show_points=False, always_visible=True)
                if col == 1:
                    pl.add_text(f"outlet {o.tag}: d = {o.diameter_mm:.2f} mm", position=(10, 10 + 22 * k),
                                font_size=10, color=color)
            if a.neck is not None:
                rim = a.rim_points
                pl.add_mesh(pv.lines_from_points(np.r_[rim, rim[:1]]).tube(radius=1.5 * lw), color="red")
                pl.add_mesh(pv.Sphere(radius=2.5 * lw, center=a.neck.dome_point), color="black")
                pl.add_point_labels([a.neck.dome_point], ["dome"], font_size=14, shape=None, show_points=False,
                                    always_visible=True)
                if col == 1:
                    height = float(np.dot(a.neck.dome_point - center, n))
                    pl.add_mesh(pv.Arrow(center, n, scale=0.6 * height, tip_length=0.2, tip_radius=0.06,
                                         shaft_radius=0.02), color="black")
                L = loop_length(rim)
                if col == 0:
                    pl.add_text(f"neck rim L = {L:.2f} mm (d_eq {L / np.pi:.2f} mm)", position="lower_left",
                                font_size=11, color="red")
            elif col == 0:
                pl.add_text("no neck given", position="lower_left", font_size=11, color="black")
            pl.add_text(f"{a.name}: {title}" + ("" if col else f"\n{legend}"), position="upper_left",
                        font_size=10, color="black")
            focus = a.points.mean(axis=0) if col == 0 else center
            pl.camera.focal_point = focus
            pl.camera.position = focus + 3.0 * size * np.asarray(view_dir)
            pl.camera.up = np.asarray(up)
            pl.reset_camera()
            pl.camera.zoom(0.95)
        path.parent.mkdir(parents=True, exist_ok=True)
        pl.screenshot(str(path))
        pl.close()
    return path
