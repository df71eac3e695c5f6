"""Output files of a deployment: VTX time series of device and wall, ``history.csv``.

:class:`DeploymentOutput` is the sink a :class:`~contour_fenicsx.deploy.driver.Deployment`
calls after every accepted step (history row), every few steps (field
snapshot) and at the end of each stage. Files go into the result folder's
staging area, so a failed run leaves none that look complete.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import dolfinx
import numpy as np

from contour_fenicsx.io.results import atomic_write_text

HISTORY_COLUMNS = ("time_s", "stage", "A_contact_mm2", "u_tip_mm", "u_tip_axial_mm", "active_pairs", "kinetic_energy_mJ",
                   "max_penetration_mm", "newton_iterations", "dt_s", "residual_N", "wall_contact_force_N",
                   "active_wire_wire", "active_wire_wall", "active_wire_catheter", "forced", "max_martensite_fraction",
                   "max_wire_strain")


def history_csv(rows: list[dict]) -> str:
    """The history rows as CSV text (one line per accepted step)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=HISTORY_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


class DeploymentOutput:
    """The deployment's VTX (ADIOS2 BP) series and ``history.csv``.

    ``crimp.bp`` (stage 0, braid frame), ``device.bp`` and ``wall.bp``
    (stages 1-4, anatomy frame).

    Args:
        out: The :class:`~contour_fenicsx.io.ResultDir`.
        comm: Communicator.
    """

    def __init__(self, out: Any, *, comm: Any) -> None:
        self.out = out
        self.comm = comm
        self.rows: list[dict] = []
        self._writers: dict[str, dolfinx.io.VTXWriter] = {}
        self._fields: dict[str, dolfinx.fem.Function] = {}

    def step(self, stage: str, row: dict) -> None:
        """One accepted step's history row."""
        self.rows.append(row)

    def resume(self, rows: list[dict]) -> None:
        """The history of the stages a resumed run does not repeat."""
        self.rows = list(rows)

    def stage_done(self, record: Any) -> None:
        """End of a stage: the history so far is written (a running run shows it)."""
        self.write_history()

    def write_history(self) -> Path:
        """Write ``history.csv`` (collective); return its path."""
        p = self.out.file("history.csv")
        if self.comm.rank == 0:
            atomic_write_text(p, history_csv(self.rows))
        self.comm.barrier()
        return p

    def _writer(self, name: str, fields: list[Any]) -> dolfinx.io.VTXWriter:
        if name not in self._writers:
            path = self.out.file(f"{name}.bp")
            self._writers[name] = dolfinx.io.VTXWriter(self.comm, str(path), fields, engine="BP4")
        return self._writers[name]

    def snapshot(self, stage: str, t: float, dep: Any) -> None:
        """Write the device displacement and the wall displacement at time ``t``."""
        beam = dep.system.beam
        wall = dep.wall
        name = "device" if wall is not None else "crimp"  # the crimp runs in the braid's own frame
        if name not in self._fields:
            V = dolfinx.fem.functionspace(beam.mesh, ("Lagrange", 1, (3,)))
            self._fields[name] = dolfinx.fem.Function(V, name="displacement")
            if not np.allclose(V.tabulate_dof_coordinates()[: beam.n_nodes], beam.X_nodes, atol=1e-12):
                raise RuntimeError("device output space does not share the beam's node numbering")
        u = self._fields[name]
        u.x.array.reshape(-1, 3)[:] = beam.w.x.array.reshape(-1, 6)[:, :3]
        self._writer(name, [u]).write(float(t))
        if wall is not None:
            if "wall" not in self._fields:
                self._fields["wall"] = dolfinx.fem.Function(wall.V_u, name="displacement")
            w = self._fields["wall"]
            w.x.array[:] = wall.displacement_values(wall.U.x.array)
            self._writer("wall", [w]).write(float(t))

    def close(self) -> None:
        """Close the VTX writers (collective)."""
        for w in self._writers.values():
            w.close()
        self._writers = {}
