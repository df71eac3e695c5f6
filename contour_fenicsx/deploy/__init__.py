"""Staged deployment: crimp, settle, approach, constrained blooming, pole release (in progress).

What exists and is tested:

* :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters` and the
  presets (``quick``, ``standard``, ``full``);
* :class:`~contour_fenicsx.deploy.system.DeviceSystem`: beams, optional
  wall, catheter and contact as one steppable Newton system per step, the
  hub held by the pusher until the pole release, wire-wall contact switched
  on where wires leave the catheter;
* :mod:`~contour_fenicsx.deploy.state`: the crimped state as a file that
  loads on any number of ranks and onto the rigidly placed braid, and stage
  checkpoints of the coupled system;
* stage 0, the crimp: :mod:`~contour_fenicsx.deploy.crimp` (the braid driven
  onto the crimped shape of ``meshes/braid_crimp.py``) and
  :meth:`~contour_fenicsx.deploy.driver.Deployment.crimp` (then settled
  against the catheter; writes the crimped-state file).

The stages after the crimp (``run_from_cli``) are not part of this version:
the implicit release after the crimp is far too slow yet (docs/deploy.md has
the measurements), so ``contour-fenicsx deploy`` still writes the undeployed
braid and says so.
"""

from __future__ import annotations

from contour_fenicsx.deploy.protocol import PRESETS, DeploymentParameters, preset
from contour_fenicsx.deploy.system import DeviceSystem, StepInfo

__all__ = ["PRESETS", "DeploymentParameters", "DeviceSystem", "StepInfo", "preset"]
