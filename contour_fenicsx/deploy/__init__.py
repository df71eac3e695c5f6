"""Staged deployment: crimp, settle, approach, constrained blooming, pole release.

* :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` and the
  presets (``quick``, ``standard``, ``full``);
* :class:`~contour_fenicsx.deploy.driver.Deployment`: the stages in order,
  from the start or from the last checkpoint;
* :mod:`~contour_fenicsx.deploy.stages`: the physics of each stage (crimp,
  placement in the anatomy, settle, approach, blooming, pole release);
* :mod:`~contour_fenicsx.deploy.resume`: the checkpoint files (the crimped
  state, stage and partial checkpoints) and what a resumed run starts from;
* :mod:`~contour_fenicsx.deploy.options`: the solver, stepper and contact
  settings that the parameters give;
* :class:`~contour_fenicsx.deploy.system.DeviceSystem`: beams, wall,
  catheter and contact as one steppable Newton system per step, the hub held
  by the pusher until the pole release, wire-wall contact switched on where
  wires leave the catheter;
* :class:`~contour_fenicsx.deploy.grip.CatheterGrip`: the catheter's hold on
  the crimped part, released as the tip retracts over it (eq. 15's shrinking
  Dirichlet boundary, as stiff springs);
* :mod:`~contour_fenicsx.deploy.crimp`: the braid driven onto the crimped
  shape of ``meshes/braid_crimp.py`` (stage 0, part one);
* :mod:`~contour_fenicsx.deploy.metrics`: eqs. 16-18 on the final state;
* :func:`~contour_fenicsx.deploy.run.run_from_cli`: ``contour-fenicsx deploy``.

docs/deploy.md describes the model, the numerics and the measurements.
"""

from __future__ import annotations

from contour_fenicsx.deploy.driver import Deployment
from contour_fenicsx.deploy.protocol import PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.run import run_from_cli
from contour_fenicsx.deploy.system import DeviceSystem, StepInfo

__all__ = ["PRESETS", "Deployment", "DeploymentParameters", "DeviceSystem", "StepInfo", "preset", "run_from_cli"]
