"""Deploying the Contour device into an imported, segmented lumen surface.

A literate demo: read it top to bottom; each step is a function that the
``main`` at the end calls in order. It imports a lumen surface (STL, VTP,
PLY, OBJ or legacy VTK) the way a segmentation comes out of an imaging
pipeline, cuts the neck with a plane, remeshes and tags it, saves it as an
anatomy folder and deploys the reduced device (2 x 4 wires) into it.

The project ships no patient data. Without ``--surface`` the demo first
writes its own synthetic segmentation: a sphere on a tube (a terminal
aneurysm whose neck, sac area and volume have closed forms), exported as an
STL file *in metres*, the way some pipelines export, so that the import's
unit check can be seen at work.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_imported_surface.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_imported_surface.py --fast
    .venv/bin/python demos/demo_imported_surface.py
    .venv/bin/python demos/demo_imported_surface.py --surface my_lumen.stl \\
        --neck-point X Y Z --neck-normal NX NY NZ [--scale 1000]

``--fast`` stops after the approach (well under a minute); the third
command is the whole deployment of the 2 x 4 braid, the geometry and device
of the test suite's deployment tests (201 s on one rank, with another job on
the second core of a 2-core machine; it ends seated and at rest).
Results go to ``--out`` (default ``runs/demo_imported_surface``).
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
# The deployment runs through `contour_fenicsx.cli.main` on the saved
# anatomy folder (`deploy --anatomy DIR`); why that and not the
# `Deployment` class is explained in `demos/_demo_support.py`,
# `run_deployment`, which also holds the helpers all demos share.

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the demos' shared helpers (demos/_demo_support.py) sit next to this file
    sys.path.insert(0, str(HERE))

import _demo_support as demo  # noqa: E402

from contour_fenicsx.anatomy import Anatomy, load_anatomy, save_anatomy  # noqa: E402
from contour_fenicsx.errors import InputError  # noqa: E402
from contour_fenicsx.io.surfaces import write_surface  # noqa: E402
from contour_fenicsx.meshes.anatomy import generate_sphere_on_tube, sphere_on_tube_reference  # noqa: E402
from contour_fenicsx.meshes.surface_import import ImportOptions, NeckPlane, import_surface  # noqa: E402

#: The synthetic segmentation (mm): the sphere-on-tube of the deployment tests, finely triangulated.
SYNTHETIC = {"tube_radius_mm": 1.5, "tube_length_mm": 5.0, "sphere_radius_mm": 3.0}
SYNTHETIC_EDGE_MM = 0.3
#: Its neck plane: the circle where sphere and tube meet (z = tube length), normal along the tube, into the sac.
SYNTHETIC_NECK = ((0.0, 0.0, SYNTHETIC["tube_length_mm"]), (0.0, 0.0, 1.0))
#: The reduced device this demo deploys by default: the 2 x 4 braid and crimp settling of tests/test_deploy_run.py.
REDUCED_DEVICE = {"wires_per_layer": 4, "crimp_settle_time_s": 0.0005}


def parse_args(argv: list[str] | None):
    """The demo's options: those of every demo plus the surface, its neck, its scale and the edge length."""
    p = demo.demo_parser(__doc__, default_out="runs/demo_imported_surface", defaults=REDUCED_DEVICE)
    p.add_argument("--surface", metavar="FILE", default=None,
                   help="segmented lumen surface (STL, VTP, PLY, OBJ, VTK); default: write a synthetic one")
    p.add_argument("--neck-point", nargs=3, type=float, metavar=("X", "Y", "Z"), default=None,
                   help="a point in the neck plane, inside the neck (in the surface's units times --scale)")
    p.add_argument("--neck-normal", nargs=3, type=float, metavar=("NX", "NY", "NZ"), default=None,
                   help="the neck plane's normal, pointing into the sac")
    p.add_argument("--scale", type=float, default=None, metavar="S",
                   help="multiply the surface's coordinates by S (1000 for metres; default 1, or 1000 for the "
                        "synthetic surface, which is written in metres)")
    p.add_argument("--edge-length", type=float, default=0.6, metavar="H",
                   help="edge length of the remeshed wall, mm (default 0.6)")
    args = p.parse_args(argv)
    if args.surface is not None and (args.neck_point is None or args.neck_normal is None):
        p.error("--surface needs the neck plane: --neck-point X Y Z --neck-normal NX NY NZ")
    if args.surface is None and (args.neck_point is not None or args.neck_normal is not None):
        p.error("--neck-point and --neck-normal go with --surface (the synthetic surface has its own neck)")
    return args


# %% [markdown]
# ## 1. A synthetic segmentation
#
# A 3 mm sphere on the end of a 1.5 mm tube, 5 mm long: the tube is the
# parent artery (its open end at z = 0 becomes outlet 101), the sphere the
# sac, meeting the tube in the circle z = 5 mm. gmsh triangulates it with
# 0.3 mm edges, finer than the wall the deployment will use, as a
# segmentation would be; the coordinates are divided by 1000 and written as
# a binary STL. Only rank 0 does this (gmsh is serial).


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
# neck and the normal into the sac): the surface is cut along the plane's
# zero level, the closed loop around the point whose one side has no open
# vessel end becomes the rim, that side the sac. Sac and vessel are then
# remeshed separately with the rim as a fixed curve, so the rim stays a
# chain of mesh edges in the neck plane. The anatomy is saved as a folder
# (`anatomy.json`, `wall.vtp`) that `contour-fenicsx deploy --anatomy DIR`
# reads; every rank then loads it.
#
# With `--surface FILE --neck-point X Y Z --neck-normal NX NY NZ` the same
# steps run on your own segmentation (give `--scale 1000` if it is in
# metres).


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
                    demo.say(comm, f"imported as mm it is refused: {exc}", indent="  ")
                else:
                    raise RuntimeError(f"the import took {surface}, written in metres, for millimetres")
            anatomy = import_surface(surface, neck=neck, options=options)
            save_anatomy(anatomy, folder)
        except (InputError, RuntimeError, OSError) as exc:
            error = str(exc)
    error = comm.bcast(error, root=0)
    if error is not None:
        raise demo.DemoError(f"import of {surface}: {error}")
    return load_anatomy(folder, comm=comm)


def describe_import(comm, anatomy: Anatomy, geometry: dict, *, synthetic: bool) -> dict | None:
    """Print what the import made of the surface; for the synthetic one, compare with the closed forms.

    Returns the relative errors of rim length, sac area and sac volume
    against the exact sphere-on-tube (``None`` for a user's surface).
    """
    src = anatomy.source
    repairs = {k.replace("_", " "): v for k, v in (src.get("cleanup") or {}).items() if v and not k.startswith("input")}
    demo.say(comm, f"imported {Path(src.get('file') or '?').name}: scale {src.get('scale'):g}, remeshed with "
                   f"{src.get('edge_length_mm'):g} mm edges to {geometry['n_triangles']} triangles, "
                   f"{len(anatomy.outlets)} open end(s) as outlets "
                   + ", ".join(f"{o.tag} ({o.diameter_mm:.2f} mm)" for o in anatomy.outlets)
                   + "; repairs: " + (", ".join(f"{k} {v}" for k, v in repairs.items()) or "none needed"),
             indent="  ")
    demo.describe_neck(comm, geometry)
    if not synthetic:
        return None
    ref = sphere_on_tube_reference(**SYNTHETIC)
    errors = {"rim_length": geometry["rim_length_mm"] / (2 * np.pi * SYNTHETIC["tube_radius_mm"]) - 1.0,
              "sac_area": geometry["sac_area_mm2"] / ref["sac_area_mm2"] - 1.0,
              "sac_volume": geometry["sac_volume_mm3"] / ref["sac_volume_mm3"] - 1.0}
    demo.say(comm, "against the exact sphere-on-tube: " + ", ".join(f"{k.replace('_', ' ')} {100 * v:+.2f} %"
                                                                     for k, v in errors.items())
                   + " (an inscribed triangulation is a little short of the smooth surface).", indent="  ")
    return errors


# %% [markdown]
# ## 3. The release height and the parameters
#
# The catheter comes up the tube, along the neck normal; behind the neck the
# axis stays inside the lumen to the open end. With a 3 mm sphere the dome
# is about 5.6 mm above the neck plane; the preset's release height of
# 1 mm puts the tip low in the sac, where the distal end of the braid can
# leave the catheter and open upward. The device is the reduced one of the
# test suite, 2 x 4 wires with a shorter settling in the catheter: it
# deploys in a few minutes, like the `quick` preset's 2 x 8 on Case I
# (`--wires-per-layer 8` for that device). The pole release uses
# the preset's friction case p1 (mu = 1).
#
# ## 4. The deployment and its metrics
#
# The staged deployment (crimp, settle, approach, blooming, pole release)
# runs on the saved anatomy folder; its metrics (neck coverage eta_cov and
# largest gap g_max on the rim, the wire-wall contact area, the hub's
# motion u_tip after its release, the equilibrium test) are printed with
# what they mean and written with the geometry to `OUT/demo_summary.json`.


def main(argv: list[str] | None = None) -> int:
    """Run the imported-surface demo with the command-line options ``argv``; return the exit status."""
    comm = demo.world()
    args = parse_args(argv)
    out = Path(args.out).absolute()
    synthetic = args.surface is None
    try:
        params = demo.deployment_parameters(args, defaults=REDUCED_DEVICE)
        demo.heading(comm, "The surface")
        if synthetic:
            surface = out / "synthetic_lumen_m.stl"
            if comm.rank == 0:
                write_synthetic_surface(surface)
            comm.barrier()
            demo.say(comm, f"wrote a synthetic segmentation, a sphere on a tube in metres, to {surface}", indent="  ")
            neck = NeckPlane(*SYNTHETIC_NECK)
            scale = 1000.0 if args.scale is None else args.scale
        else:
            surface = Path(args.surface).absolute()
            neck = NeckPlane(tuple(args.neck_point), tuple(args.neck_normal))
            scale = 1.0 if args.scale is None else args.scale
        options = ImportOptions(edge_length_mm=args.edge_length, scale=scale)
        anatomy = import_anatomy(surface, neck, options, show_unit_check=synthetic and args.scale is None,
                                 folder=out / "anatomy", comm=comm)
        geometry = demo.neck_geometry(anatomy, params)
        errors = describe_import(comm, anatomy, geometry, synthetic=synthetic)
        if errors is not None:
            geometry["relative_error_vs_exact"] = errors
        demo.check_release_height(geometry)
        demo.explain_parameters(comm, params)
        metrics = demo.run_deployment(["--anatomy", str(out / "anatomy")], params, out=out,
                                      stop_after=demo.stop_after(args), resume=args.resume, comm=comm)
        demo.finish(comm, demo="imported surface", out=out, geometry=geometry, params=params, metrics=metrics,
                    argv=argv)
    except demo.DEMO_ERRORS as exc:
        return demo.fail(comm, exc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
