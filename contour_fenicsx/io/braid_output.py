"""Files of a braid: ParaView mesh and fields, tube surfaces, a rendering.

* ``braid.xdmf`` (+ ``braid.h5``): the mesh with the cell tags ``wire`` and
  ``layer`` and the vertex tags ``poles`` (HUB / PROXIMAL_POLE / DISTAL_POLE);
* ``braid_fields.bp`` (VTX, ADIOS2): the P1 fields ``normal`` and ``tangent``
  and the cell fields ``wire`` and ``layer``;
* ``braid_tubes.vtp``: the wires as tubes of the wire diameter, with point
  data ``wire``, ``layer`` and ``offset`` (signed over/under offset, mm);
* ``braid.png``: an off-screen rendering (side view, distal view, close-up of
  the weave coloured by the over/under offset).

The mesh files are written collectively; the VTP and the PNG come from the
numpy geometry on rank 0.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import dolfinx.fem
import dolfinx.io
import numpy as np

from contour_fenicsx.meshes.braid import BraidMesh
from contour_fenicsx.meshes.braid_wires import BraidGeometry

XDMF_NAME = "braid.xdmf"
FIELDS_NAME = "braid_fields.bp"
TUBES_NAME = "braid_tubes.vtp"
PNG_NAME = "braid.png"


def write_braid_mesh_files(braid: BraidMesh, directory: Path) -> list[str]:
    """Write the XDMF mesh with tags and the VTX fields into ``directory`` (collective)."""
    msh = braid.mesh
    directory = Path(directory)
    msh.topology.create_connectivity(0, 1)
    with dolfinx.io.XDMFFile(msh.comm, str(directory / XDMF_NAME), "w") as xf:
        xf.write_mesh(msh)
        for tags in (braid.wire_tags, braid.layer_tags, braid.vertex_tags):
            xf.write_meshtags(tags, msh.geometry)
    W = dolfinx.fem.functionspace(msh, ("DG", 0))
    cell_fields = []
    for tags in (braid.wire_tags, braid.layer_tags):
        fn = dolfinx.fem.Function(W, name=tags.name)
        fn.x.array[tags.indices] = tags.values
        cell_fields.append(fn)
    with dolfinx.io.VTXWriter(msh.comm, str(directory / FIELDS_NAME), [braid.normals, braid.tangents, *cell_fields],
                              engine="BP4") as vtx:
        vtx.write(0.0)
    return [XDMF_NAME, XDMF_NAME.replace(".xdmf", ".h5"), FIELDS_NAME]


def _wire_polydata(geometry: BraidGeometry, keep: np.ndarray | None = None) -> Any:
    """Pyvista PolyData with one polyline per run of kept vertices of each wire."""
    pv = _offscreen_pyvista()

    keep = np.ones(geometry.n_vertices, dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    # break the polylines at wire ends and at dropped vertices
    idx = np.flatnonzero(keep)
    brk = np.flatnonzero((np.diff(idx) != 1) | (np.diff(geometry.wire[idx]) != 0)) + 1
    runs = [r for r in np.split(idx, brk) if r.size >= 2]
    sel = np.concatenate(runs) if runs else np.zeros(0, dtype=np.int64)
    local = np.full(geometry.n_vertices, -1, dtype=np.int64)
    local[sel] = np.arange(sel.size)
    lines = np.concatenate([np.concatenate([[r.size], local[r]]) for r in runs]) if runs else np.zeros(0, np.int64)
    poly = pv.PolyData(np.asarray(geometry.x[sel], dtype=float), lines=lines.astype(np.int64))
    poly.point_data["wire"] = geometry.wire[sel].astype(np.int32)
    poly.point_data["layer"] = geometry.vertex_layer[sel].astype(np.int32)
    poly.point_data["offset"] = np.asarray(geometry.offset[sel], dtype=float)
    poly.point_data["tag"] = geometry.vertex_tag[sel].astype(np.int32)
    return poly


def tube_surfaces(geometry: BraidGeometry, *, keep: np.ndarray | None = None, n_sides: int = 8) -> Any:
    """The wires (or the runs of kept vertices) as tubes of the wire diameter (pyvista PolyData)."""
    radius = 0.5 * geometry.params.wire_diameter_mm
    return _wire_polydata(geometry, keep).tube(radius=radius, n_sides=n_sides, capping=False)


def write_tube_vtp(geometry: BraidGeometry, path: Path) -> None:
    """Write the tube surfaces as VTP (one process)."""
    tube_surfaces(geometry).save(str(path))


def _offscreen_pyvista() -> Any:
    """Pyvista set up for off-screen rendering.

    Without a display, VTK goes straight to EGL instead of first trying (and
    warning about) X.
    """
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv  # lazy: VTK is heavy and must see the window setting above first

    pv.OFF_SCREEN = True
    return pv


def _pyvista_image(meshes, *, position, focus, up, size=(800, 800)) -> np.ndarray:
    """Render pyvista meshes ``[(mesh, kwargs), ...]`` off-screen into an RGB array."""
    pv = _offscreen_pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(size), border=False)
    for mesh, kw in meshes:
        plotter.add_mesh(mesh, **kw)
    plotter.camera_position = [tuple(position), tuple(focus), tuple(up)]
    img = plotter.screenshot(None, return_img=True)
    plotter.close()
    return img


def render_png(geometry: BraidGeometry, path: Path, *, summary: dict | None = None) -> None:
    """Off-screen rendering of the braid (one process).

    Side view, meridian profile, view from the distal pole, close-up of the
    weave coloured by the over/under offset.
    """
    import matplotlib  # lazy: heavy, and its backend must be chosen before pyplot loads

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after the Agg backend is chosen

    p = geometry.params
    centre, axis = geometry.centre, geometry.axis
    size = 0.5 * p.device_diameter_mm
    side = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    layer = geometry.vertex_layer
    colours = ["#c9772f", "#4a78b5", "#6a9f58", "#8a5fa8"]
    layer_meshes = [(tube_surfaces(geometry, keep=layer == l, n_sides=6),
                     dict(color=colours[l % 4], smooth_shading=True)) for l in range(p.layers)]
    side_img = _pyvista_image(layer_meshes, position=centre + 3.9 * size * side, focus=centre, up=axis)
    distal_img = _pyvista_image(layer_meshes, position=centre - 3.9 * size * axis, focus=centre, up=side)
    rel = geometry.x - centre
    h = rel @ axis
    rho = np.linalg.norm(rel - h[:, None] * axis, axis=1)
    outer = layer == 0
    probe = geometry.x[int(np.flatnonzero(outer)[np.argmax(rho[outer])])]
    radial = np.cross(axis, np.cross(probe - centre, axis))
    radial /= np.linalg.norm(radial)
    a = max(p.over_under_amplitude, 1e-9)
    close = tube_surfaces(geometry, keep=np.linalg.norm(geometry.x - probe, axis=1) < 0.6, n_sides=12)
    close_img = _pyvista_image([(close, dict(scalars="offset", cmap="coolwarm", clim=[-a, a],
                                                       smooth_shading=True, show_scalar_bar=False))],
                               position=probe + 1.3 * radial, focus=probe, up=axis)

    fig, axs = plt.subplots(1, 4, figsize=(20, 5.6), gridspec_kw={"width_ratios": [1, 0.8, 1, 1]})
    for ax, img, title in ((axs[0], side_img, "side view (hub / proximal pole up)"),
                           (axs[2], distal_img, "view from the distal pole"),
                           (axs[3], close_img, "weave close-up at the widest point\n(colour: over/under offset)")):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(title, fontsize=11)
    sm = plt.cm.ScalarMappable(cmap="coolwarm", norm=plt.Normalize(-1000 * a, 1000 * a))
    fig.colorbar(sm, ax=axs[3], fraction=0.04, pad=0.01, label="offset along the surface normal (um)")
    ax = axs[1]
    for l in range(p.layers):
        sel = layer == l
        ax.plot(rho[sel], h[sel], ".", ms=1.0, color=colours[l % 4],
                label=f"layer {l}" + (" (outer)" if l == 0 else " (inner)" if l == p.layers - 1 else ""))
    zones = p.zones
    cones = ((zones["proximal_half_angle"], 1.0, "proximal"), (zones["distal_half_angle"], -1.0, "distal"))
    for ang, sign, name in cones:
        r = 1.1 * size
        ax.plot([0, r * np.sin(ang)], [0, sign * r * np.cos(ang)], "k--", lw=0.8)
        ax.text(r * np.sin(ang), sign * r * np.cos(ang), f" {name} zone\n {np.degrees(ang):.0f} deg", fontsize=8,
                va="center")
    ax.plot(0, 0, "k+")
    ax.set_aspect("equal")
    ax.set_xlim(0, 1.35 * size)
    ax.set_xlabel("distance from the axis (mm)")
    ax.set_ylabel("position along the axis (mm)")
    ax.set_title("meridian profile (all vertices)", fontsize=11)
    ax.legend(loc="center left", fontsize=8, markerscale=8)
    ax.grid(alpha=0.3)
    head = (f"{p.layers} x {p.wires_per_layer} wires, device diameter {p.device_diameter_mm:g} mm, "
            f"wire diameter {1000 * p.wire_diameter_mm:.0f} um, over/under {1000 * p.over_under_amplitude:.0f} um, "
            f"{p.node_placement} placement")
    if summary is not None:
        head += (f"; {summary['n_cells']} cells, mean wire length {summary['wire_length_mm']:.2f} mm, "
                 f"min clearance {1000 * summary['min_clearance_mm']:.1f} um outside the pole zones, "
                 f"{summary['n_interpenetrating_crossings']} interpenetrating crossings")
    fig.suptitle(head, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_braid_outputs(braid: BraidMesh, out: Any, *, render: bool = True, summary: dict | None = None) -> list[str]:
    """All braid files into a :class:`~contour_fenicsx.io.ResultDir` (collective).

    Returns the file names written.
    """
    directory = out.file(XDMF_NAME).parent
    names = write_braid_mesh_files(braid, directory)
    if braid.comm.rank == 0:
        assert braid.geometry is not None  # rank 0 holds the numpy geometry
        write_tube_vtp(braid.geometry, directory / TUBES_NAME)
        if render:
            render_png(braid.geometry, directory / PNG_NAME, summary=summary)
    names.append(TUBES_NAME)
    if render:
        names.append(PNG_NAME)
    braid.comm.barrier()
    return names
