"""The wires' material in a deployment, and what the history, the metrics and the seat outputs read of it.

``wire_material`` of :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters`:

* ``superelastic`` (the default): the axial and bending response of every wire is
  the Auricchio-type law of :mod:`contour_fenicsx.nitinol` with the paper's
  material table, at every quadrature point of the beam
  (:class:`~contour_fenicsx.beam.superelastic.SuperelasticWires`: fibres over
  the section, consistent tangent, fibre history committed with accepted
  steps only); shear and torsion stay elastic;
* ``elastic``: the austenite's elastic constants
  (:meth:`~contour_fenicsx.beam.sections.BeamSection.circular` alone).

:class:`WireMonitor` reads the committed state of the wires: the largest
martensite fraction (the area average over a section) and the largest axial
strain at a wire's surface, ``|Gamma_1| + r |(K_2, K_3)|`` (tension or
compression, whichever material), and where they are: the wire, the region
of the braid (its pole zones, ``distal pole``, ``proximal pole``, else
``body``), the polar angle of the place in the undeployed braid (0 deg at the
distal pole, 180 deg at the proximal pole), its position and, in the
anatomy, its height above the neck plane.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from mpi4py import MPI

from contour_fenicsx.beam.fields import flatten
from contour_fenicsx.beam.superelastic import SuperelasticWires
from contour_fenicsx.deploy.protocol import WIRE_MATERIALS
from contour_fenicsx.errors import InputError
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

__all__ = ["WireMonitor", "attach_wire_material", "superelastic_hook"]

#: Region names of the braid's vertex tags (a cell with a vertex in a pole zone lies in that zone).
REGIONS = ("body", "distal pole", "proximal pole")


def attach_wire_material(beam: Any, material: str, *, wire_diameter_mm: float) -> SuperelasticWires | None:
    """Give the wires of ``beam`` (built with ``BeamSection.circular(d)``) their material law.

    Args:
        beam: The beam model of the device (no solve yet).
        material: ``superelastic`` or ``elastic`` (:data:`~contour_fenicsx.deploy.protocol.WIRE_MATERIALS`).
        wire_diameter_mm: The wire diameter of the beam's section.

    Returns:
        The superelastic section law attached to the beam, or ``None`` for elastic wires.
    """
    if material not in WIRE_MATERIALS:
        raise InputError(f"wire_material must be one of {', '.join(WIRE_MATERIALS)}, got {material!r}")
    if material == "elastic":
        return None
    return SuperelasticWires(beam, diameter_mm=wire_diameter_mm)


def superelastic_hook(beam: Any) -> SuperelasticWires | None:
    """The superelastic section law attached to ``beam``, or ``None`` (elastic wires)."""
    return next((h for h in beam.contributions() if isinstance(h, SuperelasticWires)), None)


class WireMonitor:
    """The largest martensite fraction and wire strain of a device's committed state, and where they are.

    Build it on every rank (it compiles an expression: collective).

    Args:
        beam: The device's beam model.
        wire_tags: The braid's wire cell tags.
        vertex_tags: The braid's pole vertex tags.
        centre: The undeployed braid's centre (in the beam's frame).
        axis: Its unit axis, distal -> proximal.
        wire_radius_mm: The wire radius.
    """

    def __init__(self, beam: Any, *, wire_tags: Any, vertex_tags: Any, centre: np.ndarray, axis: np.ndarray,
                 wire_radius_mm: float) -> None:
        self.beam = beam
        self.comm = beam.comm
        self.hook = superelastic_hook(beam)
        self.radius = float(wire_radius_mm)
        mesh = beam.mesh
        im = mesh.topology.index_map(1)
        self.n_owned = int(im.size_local)
        mesh.topology.create_connectivity(1, 0)
        self.c2v = mesh.topology.connectivity(1, 0).array.reshape(-1, 2)[: self.n_owned]
        wire = np.full(im.size_local + im.num_ghosts, -1, dtype=np.int64)
        wire[wire_tags.indices] = wire_tags.values
        self.wire = wire[: self.n_owned]
        tag = np.zeros(beam.n_vertices, dtype=np.int64)
        tag[vertex_tags.indices] = vertex_tags.values
        t = tag[self.c2v]
        self.region = np.where((t == DISTAL_POLE).any(axis=1), 1,
                               np.where(((t == PROXIMAL_POLE) | (t == HUB)).any(axis=1), 2, 0))
        v = beam.X_vertices[self.c2v].mean(axis=1) - np.asarray(centre, float)
        a = -np.asarray(axis, float) / np.linalg.norm(axis)  # towards the distal pole
        cos = (v @ a) / np.maximum(np.linalg.norm(v, axis=1), 1e-300)
        self.polar_angle_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        G, K, _ = beam.strains()
        self._strain_expr = beam.Lambda_n.expression(flatten(G, K))

    @property
    def material(self) -> str:
        """``superelastic`` or ``elastic``."""
        return "elastic" if self.hook is None else "superelastic"

    def cell_values(self) -> dict[str, np.ndarray]:
        """Per owned cell, the largest over its quadrature points of the committed state's values.

        ``wire_strain``: the axial strain magnitude at the wire's surface; with superelastic wires also
        ``martensite_fraction`` (area average over the section) and ``fibre_martensite_fraction`` (its
        largest fibre).
        """
        n = self.n_owned
        e = self.beam.Lambda_n.evaluate(self._strain_expr)
        e = e.reshape(e.shape[0], -1, 6)
        strain = np.abs(e[..., 0]) + self.radius * np.hypot(e[..., 4], e[..., 5])
        out = {"wire_strain": strain.max(axis=1)[:n]}
        if self.hook is not None:
            out["martensite_fraction"] = self.hook.martensite_fraction().max(axis=1)[:n]
            out["fibre_martensite_fraction"] = self.hook.fibre_martensite_fraction().max(axis=(1, 2))[:n]
        return out

    def maxima(self) -> dict[str, float | None]:
        """``max_martensite_fraction`` (``None`` for elastic wires) and ``max_wire_strain`` (collective)."""
        vals = self.cell_values()
        m = np.array([float(vals["martensite_fraction"].max(initial=0.0)) if self.hook is not None else 0.0,
                      float(vals["wire_strain"].max(initial=0.0))])
        self.comm.Allreduce(MPI.IN_PLACE, m, op=MPI.MAX)
        return {"max_martensite_fraction": float(m[0]) if self.hook is not None else None,
                "max_wire_strain": float(m[1])}

    def _where(self, values: np.ndarray, *, neck_center: np.ndarray | None,
               neck_normal: np.ndarray | None) -> tuple[float, dict | None]:
        """The largest of ``values`` (owned cells) over all ranks and its place (collective)."""
        local: tuple[float, dict | None] = (-math.inf, None)
        if len(values):
            i = int(np.argmax(values))
            x = self.beam.vertex_positions()[self.c2v[i]].mean(axis=0)
            where = {"wire": int(self.wire[i]), "region": REGIONS[int(self.region[i])],
                     "polar_angle_deg": float(self.polar_angle_deg[i]), "position_mm": [float(c) for c in x],
                     "height_above_neck_mm": None}
            if neck_center is not None and neck_normal is not None:
                where["height_above_neck_mm"] = float((x - np.asarray(neck_center, float)) @ np.asarray(neck_normal,
                                                                                                          float))
            local = (float(values[i]), where)
        best = max(self.comm.allgather(local), key=lambda vw: vw[0])  # (ties: the lowest rank)
        return best

    def metrics(self, *, neck_center: np.ndarray | None = None, neck_normal: np.ndarray | None = None,
                history: list[dict] | None = None) -> dict:
        """The wires' figures for ``metrics.json`` (collective).

        ``max_martensite_fraction`` (``None`` for elastic wires), ``max_fibre_martensite_fraction``,
        ``max_wire_strain`` of the state with ``..._at`` (wire, region, polar angle, position, height above
        the neck); with ``history``, the largest values of its rows and the stage and time of each
        (``wire_peaks``).
        """
        vals = self.cell_values()
        kw = {"neck_center": neck_center, "neck_normal": neck_normal}
        s, s_at = self._where(vals["wire_strain"], **kw)
        out: dict[str, Any] = {"wire_material": self.material, "max_martensite_fraction": None,
                               "max_martensite_fraction_at": None, "max_fibre_martensite_fraction": None,
                               "max_wire_strain": max(s, 0.0), "max_wire_strain_at": s_at}
        if self.hook is not None:
            f, f_at = self._where(vals["martensite_fraction"], **kw)
            ff = self.comm.allreduce(float(vals["fibre_martensite_fraction"].max(initial=0.0)), op=MPI.MAX)
            out.update(max_martensite_fraction=max(f, 0.0), max_martensite_fraction_at=f_at,
                       max_fibre_martensite_fraction=ff)
        if history is not None:
            peaks = {}
            for k in ("max_martensite_fraction", "max_wire_strain"):
                rows = [r for r in history if r.get(k) is not None]
                top = max(rows, key=lambda r: r[k], default=None)
                peaks[k] = None if top is None else {"value": float(top[k]), "stage": top.get("stage"),
                                                     "time_s": float(top["time_s"])}
            out["wire_peaks"] = peaks
        return out
