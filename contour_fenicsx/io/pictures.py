"""Pictures of a run: the seated device, the history, the comparison with the fast placement.

* :func:`seat_png` (``seat.png``): the device in the translucent wall from two
  views, the neck plane edge-on and from the parent vessel through the
  ostium; wires as tubes of the wire radius, the neck rim's vertices green
  where covered and red where not (the run's criterion), ``eta_cov``,
  ``g_max`` and the contact area in the legend;
* :func:`history_png` (``history.png``) from ``history.csv``: contact area and
  pole displacement over time with the stages as shaded bands; active contact
  pairs and step size below;
* :func:`overlay_histories_png`: the histories of several runs in one figure
  (the studies' friction cases, release heights);
* :func:`compare_png` (``compare.png``): a deployment and the fast placement of
  the same device side by side, with their metrics and the placement's audit.

Off-screen (pyvista without a display, matplotlib's Agg backend); one process.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from contour_fenicsx.io.braid_output import _offscreen_pyvista
from contour_fenicsx.io.export import SeatState, device_surface

SEAT_PNG = "seat.png"
HISTORY_PNG = "history.png"
COMPARE_PNG = "compare.png"
SEAT_SIZE = (1600, 800)
HISTORY_SIZE = (1400, 900)
COMPARE_SIZE = (1600, 1600)

WALL_COLOR = "#e8c4b8"
WIRE_COLOR = "#4a6fa5"
COVERED_COLOR = "#1a9850"
UNCOVERED_COLOR = "#d73027"


def _fmt(v: Any, spec: str, unit: str = "") -> str:
    return "n/a" if v is None else f"{v:{spec}}{unit}"


def legend_lines(state: SeatState) -> list[str]:
    """The metrics lines of a state's legend."""
    i = state.info
    lines = [f"eta_cov {_fmt(i.get('eta_cov'), '.3f')}", f"g_max {_fmt(i.get('g_max_mm'), '.2f', ' mm')}"]
    if i.get("kind") == "placement":
        lines.append(f"rim contact area (eq.) {_fmt(i.get('A_contact_eq_mm2'), '.2f', ' mm^2')}")
        lines.append(f"max element stretch {_fmt(100 * i['max_element_stretch'], '.1f', ' %')}")
        lines.append(f"wall penetration at {_fmt(100 * i['fraction_vertices_penetrating_wall'], '.0f', ' %')} "
                     f"of vertices (min gap {_fmt(i.get('min_wall_gap_mm'), '.3f', ' mm')})")
        lines.append(f"interpenetrating crossings {i.get('n_interpenetrating_crossings')}")
    else:
        lines.append(f"wall contact area {_fmt(i.get('A_contact_final_mm2'), '.2f', ' mm^2')}")
    if i.get("neck_metal_coverage") is not None:
        lines.append(f"neck metal coverage {i['neck_metal_coverage']:.3f}")
    lines.append(f"rim vertices covered {int(np.count_nonzero(state.rim_covered))}/{len(state.rim_covered)}")
    return lines


def _views(state: SeatState) -> list[tuple[str, list[tuple[float, ...]]]]:
    """Camera positions ``[position, focus, up]`` of the two views."""
    n = state.neck_normal / np.linalg.norm(state.neck_normal)
    c = state.neck_center
    side = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    lo, hi = state.bounds()
    size = max(float(np.linalg.norm(hi - lo)), 1.0)
    mid = 0.5 * (lo + hi)
    edge_on = [tuple(mid + 2.0 * size * side), tuple(mid), tuple(n)]
    ostium = [tuple(c - 2.0 * size * n), tuple(c), tuple(side)]
    return [("neck plane edge-on", edge_on), ("from the parent vessel through the ostium", ostium)]


def _add_state(plotter: Any, pv: Any, state: SeatState, *, tubes: Any, wall: Any) -> None:
    plotter.add_mesh(wall, color=WALL_COLOR, opacity=0.22, smooth_shading=True)
    plotter.add_mesh(tubes, color=WIRE_COLOR, smooth_shading=True)
    rim = state.rim_points
    lo, hi = state.bounds()
    r = max(3.0 * state.wire_radius_mm, 0.008 * float(np.linalg.norm(hi - lo)))
    for mask, color in ((state.rim_covered, COVERED_COLOR), (~state.rim_covered, UNCOVERED_COLOR)):
        if np.any(mask):
            plotter.add_mesh(pv.PolyData(rim[mask]).glyph(geom=pv.Sphere(radius=r), scale=False, orient=False),
                             color=color)


def _meshes(pv: Any, state: SeatState) -> tuple[Any, Any]:
    V, T, _ = device_surface(state, n_sides=8)
    tubes = pv.PolyData(V, np.c_[np.full(len(T), 3), T].ravel())
    W = pv.PolyData(np.asarray(state.wall_points, float),
                    np.c_[np.full(len(state.wall_triangles), 3), state.wall_triangles].ravel())
    return tubes, W


def _draw_row(plotter: Any, pv: Any, state: SeatState, row: int, *, title: str) -> None:
    tubes, wall = _meshes(pv, state)
    for k, (name, cam) in enumerate(_views(state)):
        plotter.subplot(row, k)
        plotter.set_background("white")
        _add_state(plotter, pv, state, tubes=tubes, wall=wall)
        plotter.add_text(f"{title}: {name}" if title else name, font_size=10, color="black")
        if k == 0:
            plotter.add_text("\n".join(legend_lines(state)), position="lower_left", font_size=9, color="black")
        else:
            for text, color in (("rim vertex covered\n\n", COVERED_COLOR), ("rim vertex not covered\n", UNCOVERED_COLOR),
                                ("wires (tubes of the wire radius)", WIRE_COLOR)):
                plotter.add_text(text, position="lower_right", font_size=10, color=color)
        plotter.camera_position = cam


def seat_png(state: SeatState, path: Path, *, title: str = "", size: tuple[int, int] = SEAT_SIZE) -> Path:
    """Draw ``seat.png`` of ``state`` (two views side by side) at ``size`` pixels (width, height)."""
    pv = _offscreen_pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(size), shape=(1, 2), border=False)
    _draw_row(plotter, pv, state, 0, title=title)
    plotter.screenshot(str(path))
    plotter.close()
    return Path(path)


def compare_png(deployed: SeatState, placed: SeatState, path: Path, *,
                size: tuple[int, int] = COMPARE_SIZE) -> Path:
    """Draw ``compare.png``: the deployment (top row) and the fast placement (bottom row), both views."""
    pv = _offscreen_pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(size), shape=(2, 2), border=False)
    _draw_row(plotter, pv, deployed, 0, title="deployment (mechanics)")
    _draw_row(plotter, pv, placed, 1, title="fast placement (no mechanics)")
    plotter.screenshot(str(path))
    plotter.close()
    return Path(path)


# ---------------------------------------------------------------------------- history
def read_history(path: Path) -> dict[str, np.ndarray]:
    """The columns of a ``history.csv`` (numbers as floats, ``stage`` as strings)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, np.ndarray] = {}
    for k in rows[0] if rows else []:
        vals = [r[k] for r in rows]
        try:
            cols[k] = np.array([float(v) if v not in ("", "None") else np.nan for v in vals])
        except ValueError:
            cols[k] = np.array(vals)
    return cols


def stage_spans(time_s: np.ndarray, stage: np.ndarray) -> list[tuple[str, float, float]]:
    """``(stage, t_start, t_end)`` of each run of equal stage names (the first starts at the first row's time)."""
    spans: list[tuple[str, float, float]] = []
    for i, s in enumerate(stage):
        t0 = float(time_s[i - 1]) if i else float(time_s[0])
        if spans and spans[-1][0] == s:
            spans[-1] = (s, spans[-1][1], float(time_s[i]))
        else:
            spans.append((str(s), t0, float(time_s[i])))
    return spans


def _pyplot() -> Any:
    import matplotlib  # lazy: heavy, and its backend must be chosen before pyplot loads

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: see above

    return plt


_BANDS = ("#f0f0f0", "#dfe8f3", "#f3ead9", "#e3f0df", "#efe0ef")


def _bands(ax: Any, spans: Sequence[tuple[str, float, float]], *, label: bool) -> None:
    for k, (s, a, b) in enumerate(spans):
        ax.axvspan(a, b, color=_BANDS[k % len(_BANDS)], zorder=0, lw=0)
        if label:
            ax.text(0.5 * (a + b), 1.0, s, transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)


def history_png(csv_path: Path, path: Path, *, title: str = "", size: tuple[int, int] = HISTORY_SIZE) -> Path:
    """Draw ``history.png`` from ``history.csv`` at ``size`` pixels; columns that are missing are left out."""
    plt = _pyplot()
    h = read_history(csv_path)
    dpi = 100
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    t = h.get("time_s", np.arange(len(next(iter(h.values()), []))))
    spans = stage_spans(t, h["stage"]) if "stage" in h and len(t) else []
    for ax in (top, bottom):
        _bands(ax, spans, label=ax is top)
    lines = []
    if "A_contact_mm2" in h:
        lines += top.plot(t, h["A_contact_mm2"], color="C0", label="wall contact area (mm^2)")
    top.set_ylabel("contact area (mm^2)")
    right = top.twinx()
    for key, style, lab in (("u_tip_mm", "-", "pole displacement |u| (mm)"),
                            ("u_tip_axial_mm", "--", "pole displacement, axial (mm)")):
        if key in h:
            lines += right.plot(t, h[key], style, color="C3", label=lab)
    right.set_ylabel("pole displacement (mm)")
    if lines:
        top.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize=8)
    lines = []
    for k, key in enumerate(("active_pairs", "active_wire_wire", "active_wire_wall", "active_wire_catheter")):
        if key in h:
            lines += bottom.plot(t, h[key], color=f"C{k}", lw=1.2 if k == 0 else 0.8,
                                 label=key.replace("_", " ").replace("active ", "active: "))
    bottom.set_ylabel("active contact pairs")
    bottom.set_xlabel("pseudo-time (s)")
    if "dt_s" in h:
        r2 = bottom.twinx()
        lines += r2.semilogy(t, h["dt_s"], ".", ms=2, color="k", label="step size dt (s)")
        r2.set_ylabel("step size (s)")
    if lines:
        bottom.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize=8)
    fig.suptitle(title or "deployment history")
    fig.tight_layout()
    fig.savefig(str(path), dpi=dpi)
    plt.close(fig)
    return Path(path)


def overlay_histories_png(cases: Mapping[str, Path], path: Path, *, title: str = "",
                          size: tuple[int, int] = HISTORY_SIZE) -> Path:
    """The contact area and pole displacement of several runs' ``history.csv`` over time, one figure.

    The stage bands are those of the first case.
    """
    plt = _pyplot()
    dpi = 100
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    first = True
    for k, (label, csv_path) in enumerate(cases.items()):
        if not Path(csv_path).is_file():
            continue
        h = read_history(csv_path)
        if "time_s" not in h:
            continue
        t = h["time_s"]
        if first and "stage" in h:
            spans = stage_spans(t, h["stage"])
            _bands(top, spans, label=True)
            _bands(bottom, spans, label=False)
            first = False
        if "A_contact_mm2" in h:
            top.plot(t, h["A_contact_mm2"], color=f"C{k}", label=label)
        if "u_tip_mm" in h:
            bottom.plot(t, h["u_tip_mm"], color=f"C{k}", label=label)
    top.set_ylabel("wall contact area (mm^2)")
    bottom.set_ylabel("pole displacement (mm)")
    bottom.set_xlabel("pseudo-time (s)")
    for ax in (top, bottom):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(title or "deployment histories")
    fig.tight_layout()
    fig.savefig(str(path), dpi=dpi)
    plt.close(fig)
    return Path(path)
