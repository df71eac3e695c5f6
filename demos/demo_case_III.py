"""Deploying the Contour device in Case III, a wide-neck aneurysm with a tilted, irregular dome.

A literate demo in jupytext's percent format (``# %%`` cells): it builds the
bundled Case III anatomy, measures its wide, elongated neck and the room the
catheter has along its axis, runs the staged deployment with the
:class:`~contour_fenicsx.deploy.Deployment` class and reports the
metrics with what they mean. ``demo_case_I.py`` explains the stages and the
metrics at more length; this demo dwells on what a wide neck and an
off-axis dome change.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_case_III.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_case_III.py --fast
    .venv/bin/python demos/demo_case_III.py --release-height 2

``--fast`` (2 x 4 wires, the stages up to the approach) is the quick look;
the last command deploys the ``quick`` preset's 2 x 8 braid from a higher
catheter tip. Results go to ``--out`` (default ``runs/demo_case_III``).
"""

# %% [markdown]
# # Case III: a wide neck and an irregular dome
#
# The parent vessel is a gently curved 3.2 mm tube (a torus segment with a
# 14 mm centreline radius); the sac is an ellipsoid (semi-axes 4.3 x 3.6 x
# 3.4 mm) tilted 18 degrees, with a neck 5.6 mm wide along the vessel and a
# bleb (a 1.4 mm sphere, 38 degrees off the sac's axis) on its dome. Wide
# necks are what intrasaccular devices are for, and they are where the
# device's seat at the neck is least guided by the geometry; the bleb and
# the tilt put the highest point of the sac well off the catheter axis.
#
# The demo calls the package's Python API (`contour_fenicsx.anatomy`,
# `contour_fenicsx.deploy` and its `Deployment` class); `_demo_support.py`
# next to this file holds the options, the neck figures, the result folder
# and the report that all demos share.

# %%
from __future__ import annotations

import math
from pathlib import Path

import _demo_support as demo
import numpy as np
from mpi4py import MPI

from contour_fenicsx.anatomy import Anatomy, get_anatomy, save_anatomy
from contour_fenicsx.deploy import Deployment, DeploymentParameters
from contour_fenicsx.errors import ContourError

CASE = "III"

# %% [markdown]
# ## 1. The anatomy
#
# `get_anatomy("III")` generates the case with gmsh on rank 0 (or reads it
# from the user cache) and broadcasts it; the wall is meshed with the
# preset's `wall_edge_length_mm`, as `contour-fenicsx deploy --case III`
# does. A copy goes to `OUT/anatomy/`.


# %%
def build_anatomy(params: DeploymentParameters, folder: Path, comm) -> Anatomy:
    """Case III meshed at the preset's wall resolution, on every rank; saved to ``folder`` by rank 0."""
    anatomy = get_anatomy(CASE, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    if comm.rank == 0:
        save_anatomy(anatomy, folder)
    comm.barrier()
    return anatomy


# %% [markdown]
# ## 2. The wide neck, the off-axis dome and the release height
#
# As in Case I the neck plane is the tangent plane at the apex of the
# parent vessel's outer wall, and the rim, the loop of mesh edges between
# sac triangles (tag 1) and vessel triangles (tag 2), lies in it. Here the
# rim is long and narrow: `wide_neck` measures its widths along its
# principal directions in the plane (the eigenvectors of the rim points'
# second moments), and its length L gives a neck diameter L / pi of almost
# 6 mm, close to the 7 mm device itself.
#
# The catheter comes along the neck normal through the neck centre; behind
# the neck the straight catheter of the model crosses the parent vessel, as
# in Case I. Ahead of it, the sac's highest point (the dome point) lies
# well off the axis, so the dome height overstates the room the tip has.
# The deployment measures the wall on the axis itself and refuses release
# heights closer than 0.5 mm to it (or to the dome height): a tip at 5.8 mm,
# which the dome height alone would allow, is refused before any stage
# runs. The demo keeps the preset's h = 1 mm: the braid opens from just
# inside the wide neck upward, against the sides of the sac. The paper
# varies h and finds that it changes where the first strong wall reactions
# arise; `--release-height` repeats such a study within the bound printed.


# %%
def wide_neck(anatomy: Anatomy, g: dict) -> dict:
    """The rim's widths along its principal directions in the neck plane, and the dome's angle off the axis."""
    assert anatomy.neck is not None  # (neck_figures refuses an anatomy without one)
    c, n = np.asarray(g["neck_center"]), np.asarray(g["neck_normal"])
    rel = anatomy.rim_points - c
    in_plane = rel - np.outer(rel @ n, n)
    _, vecs = np.linalg.eigh(in_plane.T @ in_plane)  # the smallest eigenvalue's vector is the normal
    widths = sorted((float(np.ptp(in_plane @ vecs[:, k])) for k in (1, 2)), reverse=True)
    dome = np.asarray(anatomy.neck.dome_point) - c
    return {"neck_extents_mm": widths,
            "dome_off_axis_deg": math.degrees(math.acos(min(1.0, float(dome @ n) / float(np.linalg.norm(dome)))))}


def explain_neck(g: dict, comm) -> None:
    """Print the wide neck, the catheter axis and the room along it."""
    a, b = g["neck_extents_mm"]
    demo.say(comm, f"\n== Neck and sac of {g['name']} ==")
    demo.say(comm, f"  wide neck: {a:.2f} x {b:.2f} mm ({a / b:.2f} times longer along its long axis), rim "
                   f"{g['rim_length_mm']:.2f} mm, L / pi = {g['neck_diameter_mm']:.2f} mm, at most "
                   f"{g['rim_planarity_mm']:.1e} mm off the plane")
    demo.say(comm, f"  dome: its highest point is {g['dome_off_axis_deg']:.0f} deg off the catheter axis and "
                   f"{g['dome_height_mm']:.2f} mm above the neck plane, while the wall ahead of the tip is "
                   f"{g['axis_depth_mm']:.2f} mm away on the axis")
    if g["axis_exit_behind_mm"] is not None:
        demo.say(comm, f"  sidewall: behind the neck the straight catheter leaves the parent vessel "
                       f"{g['axis_exit_behind_mm']:.2f} mm below the neck plane")
    demo.say(comm, f"  release height {g['release_height_mm']:g} mm (this anatomy allows 0 to "
                   f"{g['release_height_max_mm']:.2f} mm)")


# %% [markdown]
# ## 3. The deployment and its metrics
#
# The parameters are the preset's (`--wires-per-layer`, `--release-height`,
# `--friction` and `--set NAME=VALUE` change them; `--fast` is the test
# suite's 2 x 4 braid stopped after the approach); `Deployment.run()` runs
# the stages (see `demo_case_I.py`). What to look at in a wide neck: how
# much of the long rim the device covers (`eta_cov`) and the largest gap
# left (`g_max`), against a rim almost as long as the device's
# circumference at the neck; and, while the device is still crimped, the
# wires beyond the parent vessel's far wall (`device_extent`).


# %%
def main(argv: list[str] | None = None) -> int:
    """Run the Case III demo with the command-line options ``argv``; return the exit status."""
    comm = MPI.COMM_WORLD
    args = demo.parse_args(__doc__, argv, out=f"runs/demo_case_{CASE}")
    out, stop = Path(args.out).absolute(), demo.stop_after(args)
    try:
        params = demo.parameters(args)
        anatomy = build_anatomy(params, out / "anatomy", comm)
        geometry = demo.neck_figures(anatomy, params)
        geometry.update(wide_neck(anatomy, geometry))
        explain_neck(geometry, comm)
        demo.say(comm, f"\n== Deployment ==\n  the same run from a shell: "
                       f"{demo.shell_command(['--case', CASE], params, stop=stop, out=out)}")
        with demo.results(out, anatomy, params, resume=args.resume, comm=comm) as run:
            deployment = Deployment(params, anatomy, comm=comm, checkpoint_dir=run.checkpoints, sink=run.sink)
            try:
                run.metrics = deployment.run(resume=args.resume, stop_after=stop)
            finally:
                deployment.close()
                del deployment
        x = run.metrics["device_extent"]
        notes = (f"{x['points_outside_lumen']} of the {x['n_points']} wire points lie outside the lumen, in the "
                 f"crimped part beyond the parent vessel's far wall (shielded by the catheter).",
                 ) if x["points_outside_lumen"] else ()
        demo.report(comm, out, demo=f"case {CASE}", argv=argv, geometry=geometry, params=params,
                    metrics=run.metrics, notes=notes)
    except ContourError as exc:
        demo.say(comm, f"demo: error: {exc}", err=True)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
