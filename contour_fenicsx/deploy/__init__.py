"""Staged deployment: crimp, settle, approach, constrained blooming, pole release.

* :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` and the
  presets (``quick``, ``standard``, ``full``);
* :class:`~contour_fenicsx.deploy.driver.Deployment`: the stages, their
  history, checkpoints and resume;
* :class:`~contour_fenicsx.deploy.system.DeviceSystem`: beams, wall,
  catheter and contact as one steppable Newton system per step, the hub held
  by the pusher until the pole release, wire-wall contact switched on where
  wires leave the catheter;
* :class:`~contour_fenicsx.deploy.grip.CatheterGrip`: the catheter's hold on
  the crimped part, released as the tip retracts over it (eq. 15's shrinking
  Dirichlet boundary, as stiff springs);
* stage 0, the crimp: :mod:`~contour_fenicsx.deploy.crimp` (the braid driven
  onto the crimped shape of ``meshes/braid_crimp.py``, then settled against
  the catheter) and the crimped state as a file
  (:mod:`~contour_fenicsx.deploy.state`);
* :mod:`~contour_fenicsx.deploy.metrics`: eqs. 16-18 on the final state;
* :func:`~contour_fenicsx.deploy.run.run_from_cli`: ``contour-fenicsx deploy``.

docs/deploy.md describes the model, the numerics and the measurements.
"""

from __future__ import annotations

from contour_fenicsx.deploy.protocol import PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.system import DeviceSystem, StepInfo


def run_from_cli(args, *, out, comm) -> dict:
    """``contour-fenicsx deploy`` (see :func:`contour_fenicsx.deploy.run.run_from_cli`)."""
    from contour_fenicsx.deploy.run import run_from_cli as _run

    return _run(args, out=out, comm=comm)


__all__ = ["PRESETS", "DeploymentParameters", "DeviceSystem", "StepInfo", "preset", "run_from_cli"]
