"""Stage 0, part one: driving the wires of the undeployed braid onto the crimped shape.

The target is :func:`contour_fenicsx.meshes.braid_crimp.crimped_shape`; every
vertex follows :func:`~contour_fenicsx.meshes.braid_crimp.crimp_path` (axial
position, distance from the axis and azimuth interpolated) as a prescribed
displacement while the rotations are solved for, so the wires carry the
strains and triads of the crimped state when they arrive. The hub is held in
place and orientation.

Why the rotations need stiffness-proportional damping on the way: with
every centreline point prescribed, the twist of the wires is the only
freedom, and half-way (``s = 0.39`` for the 2 x 12 braid) all wires of the
outer layer snap-twist by 1.4 rad at ``f = 0.05`` in one step of ``1e-5``
(measured, static and mass-damped dynamic steps alike): the twist branch ends.
A small stiffness-proportional damping ``beta`` (the deployment's
``rayleigh_beta_s``, 0.01 s, :class:`~contour_fenicsx.beam.model.RayleighDamping`)
makes the snap a viscous motion the steps can follow.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.meshes.braid import _merge_hub_vertices, smoothstep
from contour_fenicsx.meshes.braid_crimp import crimp_path, crimped_shape
from contour_fenicsx.solvers import StepperOptions
from contour_fenicsx.tags import HUB


@dataclass
class CrimpTarget:
    """The crimped shape keyed by the reference positions of the merged-hub braid mesh (every rank).

    Attributes:
        x_ref: Reference vertex positions of the merged braid ``(n, 3)``, mm.
        x_crimped: Their crimped positions, mm.
        hub: Hub point, mm.
        direction: Unit vector from the hub to the distal end.
        length_mm: Crimped device length (hub to distal tip), mm.
        summary: Cylinder radii and clearance of the shape (JSON-friendly).
    """

    x_ref: np.ndarray
    x_crimped: np.ndarray
    hub: np.ndarray
    direction: np.ndarray
    length_mm: float
    summary: dict

    @classmethod
    def from_braid(cls, bm, *, lumen_radius_mm: float, gap_mm: float = 0.005) -> CrimpTarget:
        """Build from a ``build_braid_mesh(..., merge_hub=True)`` result (collective; geometry on rank 0)."""
        comm = bm.comm
        payload = None
        if comm.rank == 0:
            try:
                g = bm.geometry
                cs = crimped_shape(g, lumen_radius_mm=lumen_radius_mm, gap_mm=gap_mm)
                # the merged-hub numbering of build_braid_mesh (the hub at the mean pole in both states)
                x_ref = _merge_hub_vertices(g)[0]
                x_c = _merge_hub_vertices(dataclasses.replace(g, x=cs.x))[0]
                payload = dict(x_ref=x_ref, x_c=x_c, hub=cs.hub, direction=cs.direction, length=cs.length_mm,
                               summary={"cylinder_radii_mm": cs.cylinder_radii_mm.tolist(),
                                        "cylinders_per_family": cs.cylinders_per_family,
                                        "clearance_mm": cs.clearance_mm, "length_mm": cs.length_mm,
                                        "lumen_radius_mm": cs.lumen_radius_mm, "packing": cs.packing})
            except InputError as exc:
                payload = {"error": str(exc)}
        payload = comm.bcast(payload, root=0)
        if "error" in payload:
            raise InputError(payload["error"])
        return cls(x_ref=payload["x_ref"], x_crimped=payload["x_c"], hub=np.asarray(payload["hub"]),
                   direction=np.asarray(payload["direction"]), length_mm=float(payload["length"]),
                   summary=payload["summary"])

    def lookup(self, x: np.ndarray) -> np.ndarray:
        """Crimped positions of reference points ``x`` (which must be vertices of the braid)."""
        from scipy.spatial import cKDTree

        if not hasattr(self, "_tree"):
            self._tree = cKDTree(self.x_ref)
        d, i = self._tree.query(np.asarray(x, dtype=float))
        if len(d) and d.max() > 1e-8:
            raise InputError(f"crimp target: point {x[int(np.argmax(d))]} is not a vertex of the braid the target "
                             "was built for")
        return self.x_crimped[i]

    def displacement(self, *, t0: float, duration: float):
        """``f(t, X)`` -> displacement along the crimp path, C1 in time from ``t0`` to ``t0 + duration``."""
        targets: dict = {}
        last: dict = {}  # the beam asks once per displacement component: compute the path once per time

        def f(t: float, X: np.ndarray) -> np.ndarray:
            key = (X.shape, float(X.sum()))
            if key not in targets:
                targets[key] = self.lookup(X)
            if last.get("key") != (key, t):
                s = float(smoothstep((t - t0) / duration)) if duration > 0 else 1.0
                last["key"] = (key, t)
                last["u"] = crimp_path(X, targets[key], s, hub=self.hub, direction=self.direction) - X
            return last["u"]

        return f


def drive_onto_crimped_shape(beam, target: CrimpTarget, *, t0: float, duration: float, steps: int = 40,
                             on_step=None) -> list:
    """Move ``beam`` (dynamic, merged-hub braid) along the crimp path; returns the step records.

    The beam needs stiffness-proportional damping (see the module
    docstring). Its conditions are cleared at the end (the hub is held
    again by the coupled system).
    """
    if not (duration > 0 and steps >= 1):
        raise InputError("drive_onto_crimped_shape: need duration > 0 and steps >= 1")
    if beam.dynamics is None or beam.damping.beta_s <= 0:
        raise InputError("drive_onto_crimped_shape needs a dynamic beam with stiffness-proportional damping "
                         "(RayleighDamping(beta_s > 0)): the twist of the wires snaps half-way otherwise")
    everything = np.arange(beam.n_vertices, dtype=np.int32)
    beam.clear_conditions()
    beam.prescribe(everything, displacement=target.displacement(t0=t0, duration=duration))
    beam.prescribe(HUB, rotation=np.zeros(3))
    dt = duration / steps
    try:
        records = beam.solve_path(t0 + duration, StepperOptions(dt_initial=dt, dt_min=dt * 1e-4, dt_max=2 * dt),
                                  label="crimp path", on_step=on_step)
    finally:
        beam.clear_conditions()
    return records
