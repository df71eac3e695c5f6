"""When a deployed device is in equilibrium: a criterion scaled by the device's own wires.

A seated device is in equilibrium when every part of :class:`EquilibriumCheck`
holds (docs/deploy.md, "Equilibrium"):

* **local force balance**: the largest out-of-balance force at one free node
  (the 3-vector of the static residual's translational rows, wire and wall
  nodes) is at most ``3 EI delta / l^3``, the tip force that deflects one wire
  element of length ``l`` (the mesh's median wire element), clamped at its
  other end, by ``delta = equilibrium_deflection_wire_radii * r_wire``;
* **local moment balance**: the largest out-of-balance moment at one wire
  node (the rotational rows) is at most ``EI delta / l^2``, the tip moment
  that rotates the same clamped element by ``delta / l``;
* **net force** (the drive to migrate): the resultant of the out-of-balance
  forces over the free wire nodes is at most ``equilibrium_net_force_fraction``
  of the total wire-wall normal contact force, or of the bending force scale
  ``EI / l^2`` where that is larger (no or grazing wall contact). Internal
  forces of a free body sum to zero, so this resultant is the net external
  load on the device (wall contact, catheter, what is left of the pusher);
* **at rest**: the kinetic energy is at most ``kinetic_energy_tol_mJ``, and
  the pole (the hub) moved at most ``equilibrium_pole_drift_mm`` over the last
  ``release_time_s`` of the pole release (its history rows; a history shorter
  than one period does not count as at rest).

:func:`equilibrium_check` computes it from arrays (optionally over MPI
ranks); :meth:`~contour_fenicsx.deploy.system.DeviceSystem.equilibrium` gathers
them from a device system.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from mpi4py import MPI

__all__ = ["EquilibriumCheck", "EquilibriumCriterion", "EquilibriumPart", "equilibrium_check", "force_scales",
           "pole_drift"]

#: The stage whose history rows the pole drift is measured over.
RELEASE_STAGE = "release"


@dataclass(frozen=True)
class EquilibriumCriterion:
    """The settings of the criterion (the deployment parameters of the same names).

    Attributes:
        deflection_wire_radii: ``delta`` in wire radii (``equilibrium_deflection_wire_radii``).
        net_force_fraction: Fraction of the wall contact force the resultant may reach
            (``equilibrium_net_force_fraction``).
        pole_drift_mm: Largest pole motion over the last period (``equilibrium_pole_drift_mm``).
        kinetic_energy_tol_mJ: Largest kinetic energy (``kinetic_energy_tol_mJ``).
        period_s: The period the pole drift is measured over (``release_time_s``).
    """

    deflection_wire_radii: float = 0.1
    net_force_fraction: float = 0.01
    pole_drift_mm: float = 0.01
    kinetic_energy_tol_mJ: float = 1e-8
    period_s: float = 0.2

    @classmethod
    def from_parameters(cls, params: Any) -> EquilibriumCriterion:
        """The criterion of a :class:`~contour_fenicsx.deploy.protocol.DeploymentParameters`."""
        p = params
        return cls(deflection_wire_radii=p.equilibrium_deflection_wire_radii,
                   net_force_fraction=p.equilibrium_net_force_fraction, pole_drift_mm=p.equilibrium_pole_drift_mm,
                   kinetic_energy_tol_mJ=p.kinetic_energy_tol_mJ, period_s=p.release_time_s)


@dataclass(frozen=True)
class EquilibriumPart:
    """One part of the criterion: its value, its limit, the unit of both, whether it is met, a remark."""

    value: float
    limit: float
    unit: str
    met: bool
    note: str = ""

    def as_dict(self) -> dict:
        """JSON-friendly values (the remark only where there is one)."""
        d = asdict(self)
        if not self.note:
            del d["note"]
        return d


@dataclass(frozen=True)
class EquilibriumCheck:
    """The criterion's parts at one state, and the scales its limits come from.

    Attributes:
        node_force: Largest out-of-balance force at one free node (N).
        node_moment: Largest out-of-balance moment at one free wire node (N mm).
        net_force: Norm of the resultant of the out-of-balance forces over the free wire nodes (N).
        kinetic_energy: Kinetic energy of device and wall (mJ).
        pole_drift: Largest distance of the pole from its final position over the last period (mm).
        scales: ``EI_Nmm2``, ``element_length_mm``, ``wire_radius_mm``, ``deflection_mm``,
            ``wall_contact_force_N``, ``bending_force_N`` (``EI / l^2``).
    """

    node_force: EquilibriumPart
    node_moment: EquilibriumPart
    net_force: EquilibriumPart
    kinetic_energy: EquilibriumPart
    pole_drift: EquilibriumPart
    scales: Mapping[str, float]

    def parts(self) -> dict[str, EquilibriumPart]:
        """Every part by name, in the criterion's order."""
        return {"node_force": self.node_force, "node_moment": self.node_moment, "net_force": self.net_force,
                "kinetic_energy": self.kinetic_energy, "pole_drift": self.pole_drift}

    @property
    def met(self) -> bool:
        """Whether every part is met."""
        return all(p.met for p in self.parts().values())

    def failing(self) -> list[str]:
        """The names of the parts not met."""
        return [k for k, p in self.parts().items() if not p.met]

    def describe_failing(self) -> str:
        """The parts not met, e.g. ``node_force 2.1e-03 > 9.1e-04 N`` (empty when all are met)."""
        out = []
        for k, p in self.parts().items():
            if not p.met:
                out.append(f"{k} {p.value:.2e} > {p.limit:.2e} {p.unit}" + (f" ({p.note})" if p.note else ""))
        return ", ".join(out)

    def as_dict(self) -> dict:
        """Every part as ``{value, limit, unit, met}`` (JSON-friendly)."""
        return {k: p.as_dict() for k, p in self.parts().items()}


def force_scales(*, EI_Nmm2: float, element_length_mm: float, deflection_mm: float) -> tuple[float, float]:
    """The local limits: ``(3 EI delta / l^3 in N, EI delta / l^2 in N mm)``.

    The first is the tip force that deflects a cantilever of length ``l`` and
    bending stiffness ``EI`` by ``delta``; the second the tip moment that
    rotates it by ``delta / l``.
    """
    EI, L, d = float(EI_Nmm2), float(element_length_mm), float(deflection_mm)
    return 3.0 * EI * d / L ** 3, EI * d / L ** 2


def pole_drift(history: Sequence[Mapping[str, Any]], *, period_s: float) -> tuple[float, float]:
    """How far the pole moved over the last ``period_s`` of the pole release, and how much time the rows cover.

    Only the rows of the pole release count (``stage`` ``"release"``; rows
    without a stage count too). The window runs from ``t_end - period_s`` to
    the last row's time ``t_end`` and starts at the last row at or before its
    start. The drift is the largest distance of the pole in the window's rows
    from its final position: the ``hub_position_mm`` 3-vectors where every row
    has them, else the change of ``u_tip_mm``.

    Returns:
        ``(drift in mm, covered time in s)``: the covered time is ``period_s``
        when the rows span the whole period, less otherwise (then the drift is
        that of the rows there are; ``nan`` without rows).
    """
    rows = [r for r in history if r.get("stage", RELEASE_STAGE) == RELEASE_STAGE]
    if not rows:
        return float("nan"), 0.0
    t = np.array([float(r["time_s"]) for r in rows])
    t_end = float(t[-1])
    start = t_end - float(period_s)
    before = np.flatnonzero(t <= start + 1e-12 * max(1.0, abs(start)))
    first = int(before[-1]) if len(before) else 0
    covered = float(period_s) if len(before) else t_end - float(t[0])
    window = rows[first:]
    if all("hub_position_mm" in r for r in window):
        x = np.array([np.asarray(r["hub_position_mm"], dtype=float) for r in window])
        drift = float(np.linalg.norm(x - x[-1], axis=1).max())
    else:
        u = np.array([float(r["u_tip_mm"]) for r in window])
        drift = float(np.abs(u - u[-1]).max())
    return drift, covered


def equilibrium_check(forces: np.ndarray, moments: np.ndarray, *, free: np.ndarray, EI_Nmm2: float,
                      element_length_mm: float, wire_radius_mm: float, wall_contact_force_N: float,
                      kinetic_energy_mJ: float, history: Sequence[Mapping[str, Any]],
                      criterion: EquilibriumCriterion, wall_forces: np.ndarray | None = None,
                      comm: Any = None) -> EquilibriumCheck:
    """The equilibrium criterion (see the module docstring) from the out-of-balance nodal loads.

    Args:
        forces: ``(n, 3)`` the static residual's translational rows at each wire node (N), prescribed
            components zeroed.
        moments: ``(n, 3)`` its rotational rows (N mm), prescribed components zeroed.
        free: ``(n,)`` the wire nodes whose translations are not all prescribed.
        EI_Nmm2: The wires' bending stiffness.
        element_length_mm: The median wire element length of the mesh.
        wire_radius_mm: The wire radius.
        wall_contact_force_N: Total wire-wall normal contact force (over all ranks).
        kinetic_energy_mJ: Kinetic energy of the device and the wall.
        history: The run's history rows (see :func:`pole_drift`).
        criterion: The settings.
        wall_forces: ``(m, 3)`` the translational rows at the free wall nodes (N), prescribed ones zeroed.
        comm: With an MPI communicator the arrays are this rank's (owned nodes only) and the maxima and the
            resultant are reduced over the ranks; the scalar arguments must be the same on every rank.

    Returns:
        The parts, each with its value, limit, unit and whether it is met.
    """
    c = criterion
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    m = np.asarray(moments, dtype=float).reshape(-1, 3)
    free = np.asarray(free, dtype=bool).reshape(-1)
    fw = np.zeros((0, 3)) if wall_forces is None else np.asarray(wall_forces, dtype=float).reshape(-1, 3)
    f_node = max(float(np.linalg.norm(f[free], axis=1).max(initial=0.0)),
                 float(np.linalg.norm(fw, axis=1).max(initial=0.0)))
    m_node = float(np.linalg.norm(m[free], axis=1).max(initial=0.0))
    resultant = f[free].sum(axis=0)
    if comm is not None:
        f_node = comm.allreduce(f_node, op=MPI.MAX)
        m_node = comm.allreduce(m_node, op=MPI.MAX)
        resultant = np.asarray(comm.allreduce(resultant, op=MPI.SUM), dtype=float)
    EI, L, r = float(EI_Nmm2), float(element_length_mm), float(wire_radius_mm)
    delta = c.deflection_wire_radii * r
    f_lim, m_lim = force_scales(EI_Nmm2=EI, element_length_mm=L, deflection_mm=delta)
    bending = EI / L ** 2
    f_wall = float(wall_contact_force_N)
    net_scale = max(f_wall, bending)
    net_lim = c.net_force_fraction * net_scale
    net = float(np.linalg.norm(resultant))
    drift, covered = pole_drift(history, period_s=c.period_s)
    short = covered < c.period_s
    ke = float(kinetic_energy_mJ)
    return EquilibriumCheck(
        node_force=EquilibriumPart(f_node, f_lim, "N", f_node <= f_lim),
        node_moment=EquilibriumPart(m_node, m_lim, "N mm", m_node <= m_lim),
        net_force=EquilibriumPart(net, net_lim, "N", net <= net_lim,
                                  "" if f_wall >= bending else "of the bending force EI/l^2: little wall contact"),
        kinetic_energy=EquilibriumPart(ke, c.kinetic_energy_tol_mJ, "mJ", ke <= c.kinetic_energy_tol_mJ),
        pole_drift=EquilibriumPart(drift, c.pole_drift_mm, "mm", bool(not short and drift <= c.pole_drift_mm),
                                   f"the history covers {covered:.3g} of the {c.period_s:g} s period" if short else ""),
        scales={"EI_Nmm2": EI, "element_length_mm": L, "wire_radius_mm": r, "deflection_mm": delta,
                "wall_contact_force_N": f_wall, "bending_force_N": bending},
    )
