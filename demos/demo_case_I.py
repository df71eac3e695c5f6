"""Deploying the Contour device in Case I, a sidewall aneurysm on a curved carotid-like vessel.

A literate demo in jupytext's percent format (``# %%`` cells): it builds the
bundled Case I anatomy, explains its neck and the release height, sets up
the deployment parameters from a preset, runs the staged deployment (crimp
into the catheter, settle, approach, blooming, pole release) with the
:class:`~contour_fenicsx.deploy.Deployment` class and reports the
neck and seating metrics with what they mean.

Run from the repository root, serially or on two MPI ranks::

    .venv/bin/python demos/demo_case_I.py --fast
    .venv/bin/mpiexec -n 2 .venv/bin/python demos/demo_case_I.py --fast
    .venv/bin/python demos/demo_case_I.py --wires-per-layer 4 --set crimp_settle_time_s=0.0005
    .venv/bin/python demos/demo_case_I.py

``--fast`` (2 x 4 wires, the stages up to the approach) is the quick look;
the third command deploys the same reduced braid to the end (a slow test of
tests/test_demos.py), the last one the ``quick`` preset's 2 x 8 braid.
Results go to ``--out`` (default ``runs/demo_case_I``).
"""

# %% [markdown]
# # Case I: a sidewall aneurysm
#
# The sac (a 7.2 mm sphere, its axis tilted 15 degrees downstream) sits on
# the outer bend of a curved vessel of 3.6 mm lumen (a torus segment with a
# 9 mm centreline radius), the shape of a carotid siphon aneurysm. The
# device is the Contour braid: two layers of Nitinol wires, 7 mm across,
# delivered crimped in a microcatheter that points into the sac along the
# neck normal.
#
# The demo calls the package's Python API: `contour_fenicsx.anatomy` for the
# geometry, `contour_fenicsx.deploy` for the parameters and
# `contour_fenicsx.deploy.Deployment` for the stages. The small
# `_demo_support.py` next to this file holds what all demos share: the
# command-line options, the neck figures, the result folder and the report
# of the metrics.

# %%
from __future__ import annotations

from pathlib import Path

import _demo_support as demo
from mpi4py import MPI

from contour_fenicsx.anatomy import Anatomy, get_anatomy, save_anatomy
from contour_fenicsx.deploy import Deployment, DeploymentParameters
from contour_fenicsx.errors import ContourError

CASE = "I"

# %% [markdown]
# ## 1. The anatomy
#
# `get_anatomy("I")` generates the case with gmsh on rank 0 (or reads it
# from the user cache) and broadcasts it to every rank. The wall is meshed
# with the preset's edge length (`wall_edge_length_mm`, 1.0 mm in `quick`),
# the same call `contour-fenicsx deploy --case I` makes. A copy goes to
# `OUT/anatomy/` (`wall.vtp` opens in ParaView).


# %%
def build_anatomy(params: DeploymentParameters, folder: Path, comm) -> Anatomy:
    """Case I meshed at the preset's wall resolution, on every rank; saved to ``folder`` by rank 0."""
    anatomy = get_anatomy(CASE, comm=comm, edge_length_mm=params.wall_edge_length_mm)
    if comm.rank == 0:
        save_anatomy(anatomy, folder)
    comm.barrier()
    return anatomy


# %% [markdown]
# ## 2. The neck plane, the rim and the release height
#
# The neck plane of Case I is the tangent plane at the apex of the parent
# vessel's outer wall, below the sac; the rim is where it cuts the wall:
# the loop of mesh edges between sac triangles (tag 1) and vessel triangles
# (tag 2). It lies in the plane to round-off, so the neck metrics (eqs.
# 16-18 of the paper) integrate along a planar loop. Its length L gives the
# neck diameter L / pi and the equivalent neck area L^2 / (4 pi).
#
# The catheter comes along the neck normal through the neck centre. In a
# sidewall aneurysm that axis crosses the parent vessel: behind the neck it
# leaves the lumen through the vessel's opposite wall, about one vessel
# diameter below the neck plane. A real catheter bends round the siphon;
# the model's catheter is straight, so the part of the crimped device
# beyond that wall lies outside the lumen, shielded from the wall by the
# catheter (`device_extent` in the metrics counts those points).
#
# The release height h is where the catheter tip stands when the sheath
# starts to retract. The tip must be inside the sac with room ahead of it:
# the deployment refuses release heights closer than 0.5 mm to the sac wall
# on the catheter axis or to the dome height. Case I's dome lies almost on
# the axis. The demo keeps the preset's h = 1 mm: the distal end leaves the
# catheter just inside the neck and the braid opens upward into the sac
# while the pusher drives the hub to 0.3 mm below the neck plane. The paper
# varies h and finds that it changes where the first strong wall reactions
# arise, and so the path to the final seat; `--release-height` repeats such
# a study.


# %%
def explain_neck(g: dict, comm) -> None:
    """Print the neck, the sac and the catheter axis of the sidewall aneurysm."""
    cx, cy, cz = g["neck_center"]
    demo.say(comm, f"\n== Neck and sac of {g['name']} ==")
    demo.say(comm, f"  neck centre ({cx:.2f}, {cy:.2f}, {cz:.2f}) mm; rim {g['rim_length_mm']:.2f} mm long "
                   f"(L / pi = {g['neck_diameter_mm']:.2f} mm), at most {g['rim_planarity_mm']:.1e} mm off the plane")
    demo.say(comm, f"  sac {g['sac_volume_mm3']:.1f} mm^3, dome {g['dome_height_mm']:.2f} mm above the neck plane; "
                   f"the sac wall is {g['axis_depth_mm']:.2f} mm ahead on the catheter axis")
    if g["axis_exit_behind_mm"] is not None:
        demo.say(comm, f"  sidewall: behind the neck the straight catheter leaves the parent vessel "
                       f"{g['axis_exit_behind_mm']:.2f} mm below the neck plane")
    demo.say(comm, f"  release height {g['release_height_mm']:g} mm (this anatomy allows 0 to "
                   f"{g['release_height_max_mm']:.2f} mm)")


# %% [markdown]
# ## 3. The deployment parameters
#
# `DeploymentParameters` holds everything that defines a run; the presets
# give the resolution (`quick`: 2 x 8 wires, 0.4 mm elements, a 0.021"
# catheter, a 1.0 mm wall mesh; `standard`: 2 x 36; `full`: the real
# 2 x 72 in a 0.027" catheter). The demo's options change a few fields
# (`--wires-per-layer`, `--release-height`, `--friction`, `--set
# NAME=VALUE`); `--fast` is the reduced braid of the test suite (2 x 4
# wires, a shorter settling in the catheter) stopped after the approach.
# The fields that shape the result most: the wire count (neck coverage and
# cost), the release height (above) and the friction case of the pole
# release (the paper's p0 ... r: how strongly the wires hold on to the
# wall once the hub is let go).
#
# ## 4. The staged deployment
#
# `Deployment(params, anatomy, ...)` builds the device (beams on the braid
# mesh), the catheter, the wall shell and the contact laws; `run()` runs
# the stages. Stage 0 drives the braid onto its crimped shape and lets it
# settle inside the catheter; the crimped device is then placed on the neck
# axis with the catheter tip 1 mm short of the release height. Stage 1 lets
# it settle with the wall, stage 2 moves catheter and device to the release
# height, stage 3 retracts the sheath while the pusher drives the hub (the
# braid leaves the catheter and opens in the sac), and stage 4 lets the hub
# go under the chosen friction until the device is at rest. Every stage
# ends with a checkpoint in `OUT/checkpoints/` (`--resume` continues from
# the last one); the sink (`run.sink`) writes the VTX series and
# `history.csv`.
#
# ## 5. The metrics
#
# `metrics.json` holds the paper's neck metrics on the deformed rim:
# `eta_cov` (the fraction of the rim, by length, in contact with the device),
# `g_max` (the longest uncovered arc of the rim), `A_contact_eq` (eta_cov
# times the equivalent neck area), the wire-wall contact area `A_contact`,
# the monitored pole `u_tip` (the hub's distance from where the pusher lets
# it go) and the equilibrium test of the seated device. The demo prints them
# with what they mean for the stage the run stopped after and writes them,
# with the figures of step 2, to `OUT/demo_summary.json`.


# %%
def sidewall_notes(m: dict, g: dict) -> tuple[str, ...]:
    """What the metrics say about the straight catheter crossing the parent vessel."""
    x = m["device_extent"]
    if not x["points_outside_lumen"] or g["axis_exit_behind_mm"] is None:
        return ()
    return (f"{x['points_outside_lumen']} of the {x['n_points']} wire points lie outside the lumen: the part of the "
            f"crimped device beyond the vessel wall that the straight catheter crosses "
            f"{g['axis_exit_behind_mm']:.2f} mm below the neck (shielded by the catheter).",)


def main(argv: list[str] | None = None) -> int:
    """Run the Case I demo with the command-line options ``argv``; return the exit status."""
    comm = MPI.COMM_WORLD
    args = demo.parse_args(__doc__, argv, out=f"runs/demo_case_{CASE}")
    out, stop = Path(args.out).absolute(), demo.stop_after(args)
    try:
        params = demo.parameters(args)
        anatomy = build_anatomy(params, out / "anatomy", comm)
        geometry = demo.neck_figures(anatomy, params)
        explain_neck(geometry, comm)
        demo.say(comm, f"\n== Deployment ==\n  the same run from a shell: "
                       f"{demo.shell_command(['--case', CASE], params, stop=stop, out=out)}")
        # the result folder: deploy.log and checkpoints/ now, the result files at once when the block succeeds
        with demo.results(out, anatomy, params, resume=args.resume, comm=comm) as run:
            deployment = Deployment(params, anatomy, comm=comm, checkpoint_dir=run.checkpoints, sink=run.sink)
            try:
                run.metrics = deployment.run(resume=args.resume, stop_after=stop)  # the stages of section 4
            finally:
                deployment.close()  # its PETSc objects, collectively
                del deployment  # (collected with its MPI objects when the block ends, on every rank alike)
        demo.report(comm, out, demo=f"case {CASE}", argv=argv, geometry=geometry, params=params,
                    metrics=run.metrics, notes=sidewall_notes(run.metrics, geometry))
    except ContourError as exc:
        demo.say(comm, f"demo: error: {exc}", err=True)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
