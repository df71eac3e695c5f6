"""Deploying the Contour device in Case II, a terminal aneurysm on a basilar-tip-like bifurcation.

A literate demo in jupytext's percent format (``# %%`` cells): it builds the
bundled Case II anatomy, explains its neck, its daughter branches and the
release height, runs the staged deployment with the
:class:`~contour_fenicsx.deploy.Deployment` class and reports the
metrics with what they mean. ``demo_case_I.py`` explains the stages and the
metrics at more length; this demo dwells on what a terminal aneurysm
changes.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_case_II.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_case_II.py --fast
    .venv/bin/python demos/demo_case_II.py

``--fast`` (2 x 4 wires, the stages up to the approach) is the quick look;
the last command is the whole ``quick`` deployment (2 x 8 wires; its Case II
run is in benchmarks/results/deploy_quick_II.json). Results go to ``--out``
(default ``runs/demo_case_II``).
"""

# %% [markdown]
# # Case II: a terminal aneurysm
#
# A 3.2 mm parent artery ends in a junction from which two 2.6 mm daughter
# branches leave sideways (a T, like the basilar tip and the posterior
# cerebral arteries); the sac (a 7.4 mm sphere) sits on top, on the
# parent's axis. This is the configuration intrasaccular devices such as the
# Contour are made for: the catheter comes straight up the parent artery
# into the sac, coaxial with it.
#
# The demo calls the package's Python API (`contour_fenicsx.anatomy`,
# `contour_fenicsx.deploy` and its `Deployment` class); `_demo_support.py`
# next to this file holds the options, the neck figures, the result folder
# and the report that all demos share.

# %%
from __future__ import annotations

from pathlib import Path

import _demo_support as demo
import numpy as np
from mpi4py import MPI

from contour_fenicsx.anatomy import Anatomy, get_anatomy, save_anatomy
from contour_fenicsx.deploy import Deployment, DeploymentParameters
from contour_fenicsx.errors import ContourError

CASE = "II"

# %% [markdown]
# ## 1. The anatomy
#
# `get_anatomy("II")` generates the case with gmsh on rank 0 (or reads it
# from the user cache) and broadcasts it; the wall is meshed with the
# preset's `wall_edge_length_mm`, as `contour-fenicsx deploy --case II`
# does. Its open ends are outlets 101, 102, 103 (by decreasing diameter):
# the parent artery's end, where the catheter comes from, and the two
# daughter branches. A copy goes to `OUT/anatomy/`.


# %%
def build_anatomy(params: DeploymentParameters, folder: Path, comm) -> Anatomy:
    """Case II meshed at the preset's wall resolution, on every rank; saved to ``folder`` by rank 0."""
    anatomy = get_anatomy(CASE, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    if comm.rank == 0:
        save_anatomy(anatomy, folder)
    comm.barrier()
    return anatomy


# %% [markdown]
# ## 2. The neck plane, the branches and the release height
#
# Case II's neck plane lies 0.4 mm above the tops of the daughter branches,
# so that it cuts the sac alone and no branch ostium: the daughters belong
# to the vessel (tag 2), everything above the rim to the sac (tag 1). The
# rim is the loop of mesh edges where the two tags meet; it lies in the
# plane to round-off, and its length L gives the neck diameter L / pi and
# the equivalent neck area L^2 / (4 pi) of the neck metrics.
#
# The catheter axis is the neck normal through the neck centre: here the
# parent artery's own axis. Behind the neck it stays inside the lumen all
# the way to the parent's open end, so unlike in the sidewall cases the
# straight catheter of the model is a faithful one and no crimped wire lies
# outside the lumen.
#
# The demo keeps the preset's release height h = 1 mm, low in the sac: the
# distal end leaves the catheter just inside the neck and the braid opens
# upward, while the pusher drives the hub to 0.3 mm below the neck plane,
# still above the level of the daughter branches. `branches` measures that
# margin from the outlets: a branch leaves sideways when its outlet normal
# is nearly perpendicular to the neck normal.


# %%
def branches(anatomy: Anatomy, g: dict) -> dict:
    """The daughter branches (outlets leaving sideways) and the inflow end, with their heights over the neck."""
    c, n = np.asarray(g["neck_center"]), np.asarray(g["neck_normal"])
    side = [o for o in anatomy.outlets if abs(float(np.asarray(o.normal) @ n)) < 0.5]
    inflow = min(anatomy.outlets, key=lambda o: float(np.asarray(o.normal) @ n))
    tops = [float((np.asarray(o.center) - c) @ n) + 0.5 * o.diameter_mm for o in side]
    return {"daughters": [{"tag": o.tag, "diameter_mm": o.diameter_mm} for o in side],
            "daughter_top_mm": max(tops, default=float("nan")), "inflow_tag": inflow.tag,
            "inflow_depth_mm": -float((np.asarray(inflow.center) - c) @ n)}


def explain_neck(g: dict, comm) -> None:
    """Print the neck, the catheter axis and the daughter branches of the terminal aneurysm."""
    b = g["branches"]
    demo.say(comm, f"\n== Neck and sac of {g['name']} ==")
    demo.say(comm, f"  rim {g['rim_length_mm']:.2f} mm long (L / pi = {g['neck_diameter_mm']:.2f} mm), at most "
                   f"{g['rim_planarity_mm']:.1e} mm off the plane; sac {g['sac_volume_mm3']:.1f} mm^3, dome "
                   f"{g['dome_height_mm']:.2f} mm above the neck plane")
    demo.say(comm, "  daughter branches " + ", ".join(f"{d['tag']} ({d['diameter_mm']:.2f} mm)" for d in b["daughters"])
             + f": their tops {-b['daughter_top_mm']:.2f} mm below the neck plane, the hub's final position "
               f"{g['hub_final_height_mm'] - b['daughter_top_mm']:.2f} mm above them")
    demo.say(comm, f"  terminal: the catheter axis runs inside the parent artery to its open end (outlet "
                   f"{b['inflow_tag']}, {b['inflow_depth_mm']:.2f} mm below the neck plane)"
             if g["axis_exit_behind_mm"] is None else
             f"  the catheter axis leaves the lumen {g['axis_exit_behind_mm']:.2f} mm below the neck plane")
    demo.say(comm, f"  release height {g['release_height_mm']:g} mm (this anatomy allows 0 to "
                   f"{g['release_height_max_mm']:.2f} mm)")


# %% [markdown]
# ## 3. The deployment and its metrics
#
# The parameters are the preset's (`--wires-per-layer`, `--release-height`,
# `--friction` and `--set NAME=VALUE` change them; `--fast` is the test
# suite's 2 x 4 braid stopped after the approach). `Deployment.run()`
# crimps the braid, places it on the parent's axis, lets it settle, brings
# the catheter tip to the release height, blooms the device and releases
# the hub (see `demo_case_I.py` for each stage). What to look at in a
# terminal aneurysm: the coverage of the neck (`eta_cov`, `g_max`) just
# above the branch ostia, and where the freed hub comes to rest
# (`hub_height_above_neck_mm`) against the level of the branches.


# %%
def main(argv: list[str] | None = None) -> int:
    """Run the Case II demo with the command-line options ``argv``; return the exit status."""
    comm = MPI.COMM_WORLD
    args = demo.parse_args(__doc__, argv, out=f"runs/demo_case_{CASE}")
    out, stop = Path(args.out).absolute(), demo.stop_after(args)
    try:
        params = demo.parameters(args)
        anatomy = build_anatomy(params, out / "anatomy", comm)
        geometry = demo.neck_figures(anatomy, params)
        geometry.update(hub_final_height_mm=params.hub_final_offset_mm, branches=branches(anatomy, geometry))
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
        hub, top = run.metrics["hub_height_above_neck_mm"], geometry["branches"]["daughter_top_mm"]
        seated = run.metrics["stopped_after"] == "release"
        notes = (f"The freed hub rests {hub - top:.2f} mm above the tops of the daughter branches.",) if seated else ()
        demo.report(comm, out, demo=f"case {CASE}", argv=argv, geometry=geometry, params=params,
                    metrics=run.metrics, notes=notes)
    except ContourError as exc:
        demo.say(comm, f"demo: error: {exc}", err=True)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
