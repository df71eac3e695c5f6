"""Deploying the Contour device in Case III, a wide-neck sidewall aneurysm with a bleb on its dome.

A literate demo: read it top to bottom; each step is a function that the
``main`` at the end calls in order. It builds the bundled Case III anatomy,
explains its neck and the release height, sets up the deployment parameters
from a preset, runs the staged deployment (crimp into the catheter, settle,
approach, blooming, pole release) and prints the neck and seating metrics
with what they mean.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_case_III.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_case_III.py --fast
    .venv/bin/python demos/demo_case_III.py

``--fast`` (2 x 4 wires, the stages up to the approach) takes well under a
minute; the last command is the whole ``quick`` deployment (2 x 8 wires;
its Case III run is in benchmarks/results/deploy_quick_III.json). Results go to ``--out`` (default ``runs/demo_case_III``).
"""

# %% [markdown]
# # Case III: a wide neck and an irregular dome
#
# The parent vessel is a gently curved 3.2 mm tube (a torus segment with a
# 14 mm centreline radius); the sac is an ellipsoid (semi-axes 4.3 x 3.6 x
# 3.4 mm) tilted 18 degrees, with a neck 5.6 mm wide along the vessel and a
# bleb (a 1.4 mm sphere, 38 degrees off the sac's axis) on its dome. Wide
# necks are what intrasaccular devices are for, and they are where the
# device's seat at the neck is least guided by the geometry; the bleb and the
# tilt put the highest point of the sac well off the catheter axis.
#
# The demo uses the package's public pieces: `contour_fenicsx.anatomy` for
# the geometry, `contour_fenicsx.deploy.protocol` for the parameters and
# `contour_fenicsx.cli.main` for the deployment (why that and not the
# `Deployment` class is explained in `demos/_demo_support.py`,
# `run_deployment`). The helpers shared by all demos (options, geometry
# figures, the interpretation of the metrics) are in that file too.

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the demos' shared helpers (demos/_demo_support.py) sit next to this file
    sys.path.insert(0, str(HERE))

import _demo_support as demo  # noqa: E402

from contour_fenicsx.anatomy import Anatomy, get_anatomy, save_anatomy  # noqa: E402
from contour_fenicsx.deploy.protocol import DeploymentParameters  # noqa: E402

CASE = "III"

# %% [markdown]
# ## 1. The anatomy
#
# `get_anatomy("III")` generates the case with gmsh on rank 0 (or reads it
# from the user cache) and broadcasts it. The `quick` preset meshes the
# bundled walls with 0.7 mm edges instead of the 0.5 mm default (the wall
# was half of every factorization of the coupled system), so the demo asks
# for the preset's edge length: the same call the command line makes, the
# same mesh the deployment will use. A copy goes to `OUT/anatomy/`
# (`wall.vtp` opens in ParaView).


def build_anatomy(params: DeploymentParameters, comm, folder: Path) -> Anatomy:
    """Case III meshed at the preset's wall resolution, on every rank; saved to ``folder`` by rank 0."""
    anatomy = get_anatomy(CASE, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    if comm.rank == 0:
        save_anatomy(anatomy, folder)
    comm.barrier()
    return anatomy


# %% [markdown]
# ## 2. The neck plane, the rim and the release height
#
# As in Case I the neck plane is the tangent plane at the apex of the parent
# vessel's outer wall; the rim is where it cuts the wall, the loop of mesh
# edges between sac triangles (tag 1) and vessel triangles (tag 2), planar
# to round-off. Here it is long and narrow: much wider along the vessel than
# across it, and its length L gives a neck diameter L / pi of almost 6 mm,
# close to the 7 mm device itself. The neck metrics integrate along it.
#
# The catheter comes along the neck normal through the neck centre, which
# again crosses the parent vessel: behind the neck the straight catheter of
# the model leaves the lumen through the vessel's opposite wall, and the
# crimped wires beyond it lie outside the lumen, shielded by the catheter.
#
# The release height h is where the catheter tip stands when the sheath
# starts to retract. The sac's highest point (the dome point) lies well off
# the catheter axis (the ellipsoid is tilted and carries a bleb), so the
# height of the dome overstates the room the tip has: the demo measures the
# distance to the wall along the axis itself and refuses release heights
# that leave less than 0.5 mm of it (the library checks against the dome
# height only). It keeps the preset's h = 1 mm: the braid opens from just
# inside the wide neck upward, against the sides of the sac, while the
# pusher drives the hub to 0.3 mm below the neck plane.
#
# The paper varies h and finds that it changes where the first strong wall
# reactions arise, and so the path to the final seat, not just the final
# picture; `--release-height` repeats such a study.


def explain_neck(comm, geometry: dict) -> None:
    """Print the neck, the catheter axis and the room along it for the wide-neck case."""
    demo.describe_neck(comm, geometry)
    g = geometry
    a, b = g["neck_extents_mm"]
    demo.say(comm, f"wide neck: {a:.2f} x {b:.2f} mm ({a / b:.2f} times longer along its long axis), "
                   f"L / pi = {g['neck_diameter_mm']:.2f} mm, {g['neck_diameter_mm'] / demo.DEVICE_DIAMETER_MM:.2f} "
                   f"of the device diameter.", indent="  ")
    demo.say(comm, f"dome: its highest point is {g['dome_off_axis_deg']:.0f} deg off the catheter axis, so the "
                   f"wall ahead of the tip is {g['axis_depth_mm']:.2f} mm away against a dome height of "
                   f"{g['dome_height_mm']:.2f} mm: release heights up to {g['release_height_max_mm']:.2f} mm "
                   f"keep the tip clear of it.", indent="  ")
    if g["axis_exit_behind_mm"] is not None:
        demo.say(comm, f"sidewall: behind the neck the straight catheter crosses the parent vessel and leaves it "
                       f"{g['axis_exit_behind_mm']:.2f} mm below the neck plane.", indent="  ")


# %% [markdown]
# ## 3. The deployment parameters
#
# `DeploymentParameters` holds everything that defines a run; the presets
# give the resolution (`quick`: 2 x 8 wires, 0.4 mm elements, a 0.021"
# catheter; `standard`: 2 x 36; `full`: the real 2 x 72 in a 0.027"
# catheter). The demo's options change a few fields (`--wires-per-layer`,
# `--release-height`, `--friction`, `--set NAME=VALUE`); `--fast` is the
# reduced braid of the test suite (2 x 4 wires, a shorter settling in the
# catheter) stopped after the approach. The parameters that shape the result
# most are printed with what they do: the wire count (neck coverage and
# cost), the release height (above) and the friction case of the final
# seating (the paper's p0 ... r: how strongly the wires hold on to the wall
# once the hub is let go).

# %% [markdown]
# ## 4. The staged deployment
#
# Stage 0 drives the braid onto its crimped shape and lets it settle inside
# the catheter; the crimped device is then placed on the neck axis with the
# catheter tip 1 mm short of the release height. Stage 1 lets it settle
# with the wall, stage 2 moves catheter and device to the release height,
# stage 3 retracts the sheath while the pusher drives the hub (the braid
# leaves the catheter and opens in the sac), then holds the hub still, and
# stage 4 lets the hub go under the chosen friction and runs until the
# device is at rest. `run_deployment` prints the equivalent command line and
# checks that the run used exactly the parameters of step 3.

# %% [markdown]
# ## 5. The metrics
#
# `metrics.json` holds the paper's neck metrics on the deformed rim:
# `eta_cov` (the fraction of the rim, by length, in contact with the device:
# a wire within one wire diameter of the wall next to the rim vertex),
# `g_max` (the longest uncovered arc of the rim), `A_contact_eq` (eta_cov
# times the equivalent neck area), the wire-wall contact area `A_contact`,
# the monitored pole `u_tip` (the hub's distance from where the pusher lets
# it go: the remaining pusher travel before the release, how far the device
# moves once free after it) and the equilibrium test of the seated device.
# The demo prints them with a sentence on what they mean for the stage the
# run stopped after, and writes them with the geometry of step 2 to
# `OUT/demo_summary.json`.


def main(argv: list[str] | None = None) -> int:
    """Run the Case III demo with the command-line options ``argv``; return the exit status."""
    comm = demo.world()
    args = demo.demo_parser(__doc__, default_out=f"runs/demo_case_{CASE}").parse_args(argv)
    out = Path(args.out).absolute()
    try:
        params = demo.deployment_parameters(args)
        anatomy = build_anatomy(params, comm, out / "anatomy")
        geometry = demo.neck_geometry(anatomy, params)
        explain_neck(comm, geometry)
        demo.check_release_height(geometry)
        demo.explain_parameters(comm, params)
        metrics = demo.run_deployment(["--case", CASE], params, out=out, stop_after=demo.stop_after(args),
                                      resume=args.resume, comm=comm)
        demo.finish(comm, demo=f"case {CASE}", out=out, geometry=geometry, params=params, metrics=metrics, argv=argv)
    except demo.DEMO_ERRORS as exc:
        return demo.fail(comm, exc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
