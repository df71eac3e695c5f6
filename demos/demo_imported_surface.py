r"""Deploying the Contour device into an imported, segmented lumen surface.

A literate demo in jupytext's percent format (``# %%`` cells): it imports a
lumen surface (STL, VTP, PLY, OBJ or legacy VTK) the way a segmentation
comes out of an imaging pipeline, cuts the neck with a plane, remeshes and
tags it, saves it as an anatomy folder and deploys the reduced device
(2 x 4 wires) into it with the
:class:`~contour_fenicsx.deploy.Deployment` class.

The project ships no patient data. Without ``--surface`` the demo first
writes its own synthetic segmentation: a sphere on a tube (a terminal
aneurysm whose neck, sac area and volume have closed forms), exported as an
STL file *in metres*, the way some pipelines export, so that the import's
unit check can be seen at work.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_imported_surface.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_imported_surface.py --fast
    .venv/bin/python demos/demo_imported_surface.py
    .venv/bin/python demos/demo_imported_surface.py --surface my_lumen.stl \
        --neck-point X Y Z --neck-normal NX NY NZ [--scale 1000]

``--fast`` stops after the approach; the third command is the whole
deployment of the 2 x 4 braid, the geometry and device of the test suite's
deployment tests (it ends seated and at rest). Results go to ``--out``
(default ``runs/demo_imported_surface``).
"""

# %% [markdown]
# # An imported surface
#
# Real aneurysm geometries come from segmentations of CT or MR angiography:
# a triangulated lumen surface, often noisy, sometimes in metres, with open
# vessel ends where the segmentation was trimmed. The import
# (`contour_fenicsx.meshes.surface_import.import_surface`, also behind
# `contour-fenicsx anatomy --surface FILE`) reads it, scales it, cleans it
# (merged points, dropped duplicates, collapsed needles), checks the units
# and the topology (manifold, orientable, every hole an open vessel end),
# orients it outward, cuts the neck along the given plane, remeshes sac and
# vessel with a uniform edge length and tags them (sac 1, vessel 2, outlets
# 101, 102, ... by decreasing diameter).
#
# `_demo_support.py` next to this file holds the options, the neck figures,
# the result folder and the report that all demos share.

# %%
from __future__ import annotations

import argparse
from pathlib import Path

import _demo_support as demo
import numpy as np
from mpi4py import MPI

from contour_fenicsx.anatomy import Anatomy, load_anatomy, save_anatomy
from contour_fenicsx.deploy import Deployment
from contour_fenicsx.errors import ContourError, InputError
from contour_fenicsx.io.surfaces import write_surface
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube, sphere_on_tube_reference
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, import_surface

#: The synthetic segmentation (mm): the sphere-on-tube of the deployment tests, finely triangulated.
SYNTHETIC = {"tube_radius_mm": 1.5, "tube_length_mm": 5.0, "sphere_radius_mm": 3.0}
SYNTHETIC_EDGE_MM = 0.3
#: Its neck plane: the circle where sphere and tube meet (z = tube length), normal along the tube, into the sac.
SYNTHETIC_NECK = NeckPlane((0.0, 0.0, SYNTHETIC["tube_length_mm"]), (0.0, 0.0, 1.0))
#: The reduced device this demo deploys by default: the 2 x 4 braid and crimp settling of tests/test_deploy_run.py.
REDUCED_DEVICE = {"wires_per_layer": 4, "crimp_settle_time_s": 0.0005}


def surface_options(p: argparse.ArgumentParser) -> None:
    """This demo's own options: the surface, its neck plane, its scale and the wall's edge length."""
    p.add_argument("--surface", metavar="FILE", help="segmented lumen surface; default: write a synthetic one")
    p.add_argument("--neck-point", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="a point in the neck plane, inside the neck (in the surface's units times --scale)")
    p.add_argument("--neck-normal", nargs=3, type=float, metavar=("NX", "NY", "NZ"),
                   help="the neck plane's normal, pointing into the sac")
    p.add_argument("--scale", type=float, metavar="S", help="multiply the coordinates by S (1000 for metres; "
                   "default 1, or 1000 for the synthetic surface, which is written in metres)")
    p.add_argument("--edge-length", type=float, default=0.6, metavar="H", help="wall edge length, mm (default 0.6)")


# %% [markdown]
# ## 1. A synthetic segmentation
#
# A 3 mm sphere on the end of a 1.5 mm tube, 5 mm long: the tube is the
# parent artery (its open end at z = 0 becomes outlet 101), the sphere the
# sac, meeting the tube in the circle z = 5 mm. gmsh triangulates it with
# 0.3 mm edges, finer than the wall the deployment will use, as a
# segmentation would be; the coordinates are divided by 1000 and written as
# a binary STL. Only rank 0 does this (gmsh is serial).


# %%
def write_synthetic_surface(path: Path) -> Path:
    """Write the synthetic sphere-on-tube surface to ``path`` as STL in metres (call on one rank)."""
    a = generate_sphere_on_tube(**SYNTHETIC, edge_length_mm=SYNTHETIC_EDGE_MM)
    return write_surface(path, a.points * 1e-3, a.triangles)


# %% [markdown]
# ## 2. The import
#
# The surface is 0.011 units across. Imported as millimetres it is refused:
# cerebral vessel segments are 10-100 mm across, and the unit check names
# the factor (the demo shows the message). With `scale=1000` it goes
# through. The neck is given as a plane (`NeckPlane`: a point inside the
# neck and the normal into the sac): the surface is cut along the plane,
# the closed loop around the point whose one side has no open vessel end
# becomes the rim, that side the sac. Sac and vessel are then remeshed
# separately with the rim as a fixed curve, so the rim stays a chain of
# mesh edges in the neck plane. The anatomy is saved as a folder
# (`anatomy.json`, `wall.vtp`, which `contour-fenicsx deploy --anatomy DIR`
# also reads); every rank then loads it. With `--surface FILE --neck-point
# X Y Z --neck-normal NX NY NZ` the same steps run on your own segmentation.


# %%
def import_anatomy(surface: Path, neck: NeckPlane, options: ImportOptions, *, show_unit_check: bool,
                   folder: Path, comm) -> Anatomy:
    """Import ``surface`` on rank 0, save it to ``folder`` and load it on every rank.

    ``show_unit_check``: first import the surface unscaled and print the
    unit check's message (the synthetic surface is in metres, so this must
    be refused). Errors on rank 0 are raised on every rank.
    """
    error = None
    if comm.rank == 0:
        try:
            if show_unit_check:
                try:
                    import_surface(surface, neck=neck, options=ImportOptions(edge_length_mm=options.edge_length_mm))
                except InputError as exc:
                    demo.say(comm, f"  imported as mm it is refused: {exc}")
                else:
                    raise InputError(f"the import took {surface}, written in metres, for millimetres")
            save_anatomy(import_surface(surface, neck=neck, options=options), folder)
        except (InputError, OSError) as exc:
            error = str(exc)
    if (error := comm.bcast(error, root=0)) is not None:
        raise InputError(f"import of {surface}: {error}")
    return load_anatomy(folder, comm=comm)


def describe_import(anatomy: Anatomy, g: dict, *, synthetic: bool, comm) -> None:
    """Print what the import made of the surface; for the synthetic one, add the errors against the closed forms."""
    src = anatomy.source
    demo.say(comm, f"  imported {Path(src.get('file') or '?').name}: scale {src.get('scale'):g}, remeshed with "
                   f"{src.get('edge_length_mm'):g} mm edges, outlets "
                   + ", ".join(f"{o.tag} ({o.diameter_mm:.2f} mm)" for o in anatomy.outlets))
    demo.say(comm, f"  rim {g['rim_length_mm']:.2f} mm (L / pi = {g['neck_diameter_mm']:.2f} mm), sac "
                   f"{g['sac_area_mm2']:.1f} mm^2 and {g['sac_volume_mm3']:.1f} mm^3, dome {g['dome_height_mm']:.2f} "
                   f"mm above the neck plane; release height {g['release_height_mm']:g} mm (0 to "
                   f"{g['release_height_max_mm']:.2f} mm allowed)")
    if synthetic:
        ref = sphere_on_tube_reference(**SYNTHETIC)
        g["relative_error_vs_exact"] = e = {
            "rim_length": g["rim_length_mm"] / (2 * np.pi * SYNTHETIC["tube_radius_mm"]) - 1.0,
            "sac_area": g["sac_area_mm2"] / ref["sac_area_mm2"] - 1.0,
            "sac_volume": g["sac_volume_mm3"] / ref["sac_volume_mm3"] - 1.0}
        demo.say(comm, "  against the exact sphere-on-tube: " + ", ".join(f"{k.replace('_', ' ')} {100 * v:+.2f} %"
                                                                         for k, v in e.items())
                 + " (an inscribed triangulation is a little short of the smooth surface)")


# %% [markdown]
# ## 3. The release height, the parameters and the deployment
#
# The catheter comes up the tube, along the neck normal; behind the neck
# the axis stays inside the lumen to the open end. With a 3 mm sphere the
# dome is about 5.6 mm above the neck plane; the preset's release height
# of 1 mm puts the tip low in the sac, where the distal end of the braid
# can leave the catheter and open upward. The device is the reduced one of
# the test suite, 2 x 4 wires with a shorter settling in the catheter
# (`--wires-per-layer 8` for the `quick` preset's braid); the pole release
# uses the preset's friction case p1 (mu = 1). The imported wall keeps its
# own mesh (`--edge-length`): the preset's `wall_edge_length_mm` is for the
# bundled cases. `Deployment.run()` then runs the stages (crimp, settle,
# approach, blooming, pole release; see `demo_case_I.py`), and the metrics
# are reported with what they mean.


# %%
def main(argv: list[str] | None = None) -> int:
    """Run the imported-surface demo with the command-line options ``argv``; return the exit status."""
    comm = MPI.COMM_WORLD
    args = demo.parse_args(__doc__, argv, out="runs/demo_imported_surface", extra=surface_options)
    if (args.surface is None) != (args.neck_point is None) or (args.neck_point is None) != (args.neck_normal is None):
        demo.say(comm, "demo: error: --surface, --neck-point X Y Z and --neck-normal NX NY NZ go together (without "
                       "them the demo writes a synthetic surface with its own neck plane)", err=True)
        raise SystemExit(2)  # (a usage error, as argparse's)
    out, stop, synthetic = Path(args.out).absolute(), demo.stop_after(args), args.surface is None
    try:
        params = demo.parameters(args, **REDUCED_DEVICE)
        demo.say(comm, "\n== The surface ==")
        if synthetic:
            surface, neck = out / "synthetic_lumen_m.stl", SYNTHETIC_NECK
            if comm.rank == 0:
                out.mkdir(parents=True, exist_ok=True)
                write_synthetic_surface(surface)
            comm.barrier()
            demo.say(comm, f"  wrote a synthetic segmentation, a sphere on a tube in metres, to {surface}")
        else:
            surface, neck = Path(args.surface).absolute(), NeckPlane(tuple(args.neck_point), tuple(args.neck_normal))
        scale = args.scale if args.scale is not None else 1000.0 if synthetic else 1.0
        options = ImportOptions(edge_length_mm=args.edge_length, scale=scale)
        anatomy = import_anatomy(surface, neck, options, show_unit_check=synthetic and args.scale is None,
                                 folder=out / "anatomy", comm=comm)
        geometry = demo.neck_figures(anatomy, params)
        describe_import(anatomy, geometry, synthetic=synthetic, comm=comm)
        demo.say(comm, f"\n== Deployment ==\n  the same run from a shell: "
                       f"{demo.shell_command(['--anatomy', str(out / 'anatomy')], params, stop=stop, out=out)}")
        with demo.results(out, anatomy, params, resume=args.resume, comm=comm) as run:
            deployment = Deployment(params, anatomy, comm=comm, checkpoint_dir=run.checkpoints, sink=run.sink)
            try:
                run.metrics = deployment.run(resume=args.resume, stop_after=stop)
            finally:
                deployment.close()
                del deployment
        demo.report(comm, out, demo="imported surface", argv=argv, geometry=geometry, params=params,
                    metrics=run.metrics)
    except ContourError as exc:
        demo.say(comm, f"demo: error: {exc}", err=True)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
