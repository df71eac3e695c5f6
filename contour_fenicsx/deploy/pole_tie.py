"""The distal pole tie: the wires of a layer held together at their common apex (a pinned joint).

Every wire of a braid layer runs hub -> distal pole -> hub (docs/braid.md):
at ``f = 1/2`` it reaches the layer's distal pole point and turns back, so
in the reference configuration one vertex of each wire, its *apex*, lies on
that point. In the device the wires of a layer are gathered there (like a
distal tie or marker band); without a condition nothing holds the apexes
together (wire-wire contact is off in the distal pole zone) and in the
deployed seat they drift apart into a ring, the pole opens.

:class:`DistalPoleTie` models the gathering as a **pin tie**: per layer, a
penalty coupling of the apexes' translations to their mean ``xbar``,

    E = k/2 sum_a |x_a - xbar|^2,   r_a = dE/dx_a = k (x_a - xbar),
    d r_a / d x_b = k (delta_ab - 1/n) I_3,

the rotations left free (each wire may turn about the pole). It is a
:class:`~contour_fenicsx.solvers.nonlinear.Contribution` of the coupled
Newton system: a dense ``3n x 3n`` block per layer (tiny), its pattern
declared once. The state is a function of the positions alone (no history).

:func:`find_pole_apexes` finds the apexes from the tags and the reference
geometry: among the ``DISTAL_POLE`` vertices, the points shared by vertices
of at least :data:`MIN_WIRES_AT_POLE` wires are the layers' pole points, and
every wire must have exactly one vertex on exactly one of them.
:func:`distal_pole_metrics` reports the pole's closure (tie on or off).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from contour_fenicsx.errors import InputError
from contour_fenicsx.tags import DISTAL_POLE

__all__ = ["MIN_WIRES_AT_POLE", "DistalPoleTie", "PoleApexes", "distal_pole_metrics", "find_pole_apexes",
           "pole_spread", "tie_residual", "tie_tangent"]

#: A point of the distal zone shared by vertices of at least this many wires is a layer's pole point (two wires
#: may also meet at a crossing).
MIN_WIRES_AT_POLE = 3
#: Reference vertices closer than this fraction of the mesh size count as one point.
COINCIDENCE_TOL = 1e-7


@dataclass(frozen=True)
class PoleApexes:
    """The apex vertex of every wire at its layer's distal pole point (the same on every rank).

    Attributes:
        input_index: ``(n,)`` partition-independent input vertex index of each apex, by layer then wire.
        wire: ``(n,)`` the wire of each apex.
        layer: ``(n,)`` the layer of each apex (0: the layer of the lowest wire index).
        local: ``(n,)`` this rank's local vertex of each apex it owns, -1 for the others.
        pole_points: ``(layers, 3)`` the pole points in the reference configuration (mm).
    """

    input_index: np.ndarray
    wire: np.ndarray
    layer: np.ndarray
    local: np.ndarray
    pole_points: np.ndarray

    @property
    def n_layers(self) -> int:
        """Number of layers (pole points)."""
        return len(self.pole_points)

    def owned(self) -> np.ndarray:
        """Indices (into the apex arrays) of the apexes this rank owns."""
        return np.flatnonzero(self.local >= 0)

    def positions(self, beam: Any) -> np.ndarray:
        """``(n, 3)`` current positions of all apexes, on every rank (collective)."""
        x = np.zeros((len(self.wire), 3))
        mine = self.owned()
        x[mine] = beam.vertex_positions()[self.local[mine]]
        beam.comm.Allreduce(MPI.IN_PLACE, x, op=MPI.SUM)
        return x


def _vertex_wires(beam: Any, wire_tags: Any, vertices: np.ndarray) -> np.ndarray:
    """The wire of each local vertex (that of its cells; -1 when no tagged cell holds it)."""
    topo = beam.mesh.topology
    im1 = topo.index_map(1)
    cell_wire = np.full(im1.size_local + im1.num_ghosts, -1, dtype=np.int64)
    cell_wire[wire_tags.indices] = wire_tags.values
    v2c = topo.connectivity(0, 1)
    return np.array([max((int(cell_wire[c]) for c in v2c.links(int(v))), default=-1) for v in vertices],
                    dtype=np.int64)


def find_pole_apexes(beam: Any, *, wire_tags: Any, vertex_tags: Any) -> PoleApexes:
    """Find the apex of every wire at its layer's distal pole point (collective).

    Args:
        beam: The wire model (its reference vertex positions are the braid's reference).
        wire_tags: The braid's ``wire`` cell tags.
        vertex_tags: The braid's pole tags (``DISTAL_POLE`` marks the distal zone).

    Returns:
        The apexes, ordered by layer, then wire.

    Raises:
        InputError: A wire has no vertex, or more than one, on a pole point, or its layer has fewer than
            :data:`MIN_WIRES_AT_POLE` wires meeting there.
    """
    comm = beam.comm
    own = beam.owned_vertices
    zone = np.asarray(vertex_tags.find(DISTAL_POLE), dtype=np.int64)
    zone = zone[zone < own]
    local = (beam.vertex_input_index[zone], _vertex_wires(beam, wire_tags, zone), beam.X_vertices[zone])
    parts = comm.allgather(local)
    gid = np.concatenate([p[0] for p in parts]).astype(np.int64)
    wire = np.concatenate([p[1] for p in parts])
    X = np.concatenate([p[2] for p in parts]).reshape(-1, 3)
    n_wires = comm.allreduce(int(np.max(wire_tags.values, initial=-1)), op=MPI.MAX) + 1
    order = np.argsort(gid, kind="stable")  # the same arrays on every rank, whatever the partition
    gid, wire, X = gid[order], wire[order], X[order]
    pairs = (cKDTree(X).query_pairs(COINCIDENCE_TOL * beam.size, output_type="ndarray") if len(X)
             else np.zeros((0, 2), dtype=np.int64))
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(X), len(X)))
    _, label = connected_components(g, directed=False)
    poles = []
    for c in np.unique(label):
        members = np.flatnonzero(label == c)
        wires = wire[members]
        if len(np.unique(wires)) < MIN_WIRES_AT_POLE:
            continue
        if len(np.unique(wires)) != len(wires):
            dup = sorted({int(w) for w in wires if np.count_nonzero(wires == w) > 1})
            raise InputError(f"distal pole tie: wires {dup} have more than one vertex on the pole point "
                             f"{X[members[0]].round(6).tolist()}; the braid mesh must have one apex per wire")
        poles.append(members[np.argsort(wires, kind="stable")])
    poles.sort(key=lambda m: int(wire[m].min()))
    found = np.concatenate(poles) if poles else np.zeros(0, dtype=np.int64)
    counts = np.bincount(wire[found], minlength=n_wires)
    if np.any(counts == 0):
        raise InputError(f"distal pole tie: wires {np.flatnonzero(counts == 0)[:10].tolist()} have no vertex on a "
                         f"point of the distal pole zone that at least {MIN_WIRES_AT_POLE} wires share (found "
                         f"{len(poles)} pole points); the tie needs a braid whose wires of a layer all pass through "
                         "one distal pole point")
    if np.any(counts > 1):
        raise InputError(f"distal pole tie: wires {np.flatnonzero(counts > 1)[:10].tolist()} have vertices on more "
                         "than one pole point; each wire must have one apex")
    layer = np.concatenate([np.full(len(m), k, dtype=np.int64) for k, m in enumerate(poles)])
    where = {int(v): i for i, v in enumerate(beam.vertex_input_index[:own])}
    loc = np.array([where.get(int(v), -1) for v in gid[found]], dtype=np.int64)
    return PoleApexes(input_index=gid[found], wire=wire[found], layer=layer, local=loc,
                      pole_points=np.array([X[m].mean(axis=0) for m in poles]).reshape(-1, 3))


# ---------------------------------------------------------------- the law (numpy)
def tie_residual(x: np.ndarray, layer: np.ndarray, stiffness_N_per_mm: float) -> np.ndarray:
    """``(n, 3)`` residual rows ``k (x_a - xbar)`` of the tie (N), ``xbar`` the mean of each apex's layer."""
    x = np.asarray(x, dtype=float)
    r = np.zeros_like(x)
    for lay in np.unique(layer):
        m = layer == lay
        r[m] = stiffness_N_per_mm * (x[m] - x[m].mean(axis=0))
    return r


def tie_energy(x: np.ndarray, layer: np.ndarray, stiffness_N_per_mm: float) -> float:
    """``k/2 sum_a |x_a - xbar|^2`` over all layers (N mm)."""
    r = tie_residual(x, layer, stiffness_N_per_mm)
    return float(0.5 * np.sum(r * r) / stiffness_N_per_mm) if stiffness_N_per_mm > 0 else 0.0


def tie_tangent(n: int, stiffness_N_per_mm: float) -> np.ndarray:
    """``(3n, 3n)`` tangent ``k (delta_ab - 1/n) I_3`` of one layer of ``n`` apexes (rows ``3a + i``)."""
    return np.kron(stiffness_N_per_mm * (np.eye(n) - 1.0 / n), np.eye(3))


def pole_spread(x: np.ndarray, layer: np.ndarray) -> list[dict]:
    """Per layer: the apexes' largest and median distance from their mean (mm)."""
    out = []
    for lay in np.unique(layer):
        xl = np.asarray(x, dtype=float)[layer == lay]
        d = np.linalg.norm(xl - xl.mean(axis=0), axis=1)
        out.append({"layer": int(lay), "wires": int(len(xl)), "max_mm": float(d.max()),
                    "median_mm": float(np.median(d))})
    return out


# ---------------------------------------------------------------- the contribution
class DistalPoleTie:
    """The pin tie of every layer's apexes (a Newton contribution; collective in :meth:`prepare`).

    Args:
        beam: The wire model.
        apexes: Its apexes (:func:`find_pole_apexes`).
        stiffness_N_per_mm: ``k``.
    """

    pattern_version = 0
    adds_entries = True

    def __init__(self, beam: Any, apexes: PoleApexes, *, stiffness_N_per_mm: float) -> None:
        if not (np.isfinite(stiffness_N_per_mm) and stiffness_N_per_mm > 0):
            raise InputError(f"distal pole tie: the stiffness must be a positive number of N/mm, got "
                             f"{stiffness_N_per_mm!r}")
        self.beam = beam
        self.apexes = apexes
        self.k = float(stiffness_N_per_mm)
        self.x = apexes.positions(beam)
        self._gdofs = np.full((len(apexes.wire), 3), -1, dtype=np.int64)  # global dofs (-1: Dirichlet)
        self._blocks = {int(lay): tie_tangent(int(np.count_nonzero(apexes.layer == lay)), self.k)
                        for lay in np.unique(apexes.layer)}

    # ------------------------------------------------------------ Contribution
    def setup(self, solver: Any) -> None:
        """Global translation dofs of every apex, on every rank (Dirichlet dofs flagged -1; collective)."""
        k = next((i for i, ui in enumerate(solver.u) if ui is self.beam.w), None)
        if k is None:
            raise InputError("DistalPoleTie: the beam's unknown is not one of the solver's unknowns")
        a = self.apexes
        mine = a.owned()
        g = np.zeros((len(a.wire), 3), dtype=np.int64)
        ld = self.beam.translation_dofs()[a.local[mine]]
        gd = solver.layout.global_index[k][ld].astype(np.int64)
        gd[solver.bc_mask[k][ld]] = -1
        g[mine] = gd + 1  # (summed over the ranks: each apex has one owner)
        self.beam.comm.Allreduce(MPI.IN_PLACE, g, op=MPI.SUM)
        self._gdofs = g - 1

    def prepare(self) -> None:
        """Gather the apexes' current positions (collective)."""
        self.x = self.apexes.positions(self.beam)

    def residual(self) -> np.ndarray:
        """``(n, 3)`` the tie's residual rows ``k (x_a - xbar)`` of every apex at the last :meth:`prepare` (N)."""
        return tie_residual(self.x, self.apexes.layer, self.k)

    def add_residual(self, b: PETSc.Vec) -> None:
        """The residual rows of the owned apexes."""
        mine = self.apexes.owned()
        if len(mine):
            d = self._gdofs[mine].ravel()
            keep = d >= 0
            r = self.residual()[mine].ravel()
            b.setValues(d[keep].astype(PETSc.IntType), r[keep], addv=PETSc.InsertMode.ADD)  # type: ignore[arg-type]  # (stubs: the enums are int)
        b.assemble()

    def _rows(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """Per layer with owned apexes: (layer, block rows of the owned apexes, row dofs, column dofs), global."""
        a = self.apexes
        out = []
        for lay in self._blocks:
            members = np.flatnonzero(a.layer == lay)
            sel = np.flatnonzero(a.local[members] >= 0)
            if len(sel):
                rows = (3 * sel[:, None] + np.arange(3)).ravel()
                out.append((lay, rows, self._gdofs[members[sel]].ravel(), self._gdofs[members].ravel()))
        return out

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """``k (delta_ab - 1/n) I_3`` on the owned apexes' rows (negative indices are skipped)."""
        for lay, rows, rd, cd in self._rows():
            block = np.ascontiguousarray(self._blocks[lay][rows], dtype=PETSc.ScalarType).ravel()
            r, c = rd.astype(PETSc.IntType), cd.astype(PETSc.IntType)
            A.setValues(r, c, block, addv=PETSc.InsertMode.ADD_VALUES)  # type: ignore[arg-type]  # (stubs: arrays, enums)

    def sparsity(self) -> tuple[np.ndarray, np.ndarray]:
        """Global (row, col) pairs of the owned apexes' rows with every apex of their layer."""
        pr, pc = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
        for _, _, rd, cd in self._rows():
            r, c = np.repeat(rd, len(cd)), np.tile(cd, len(rd))
            keep = (r >= 0) & (c >= 0)
            pr.append(r[keep])
            pc.append(c[keep])
        return np.concatenate(pr), np.concatenate(pc)

    # ------------------------------------------------------------------- queries
    def beam_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(local dofs, values)``: the tie's residual rows of the owned apexes in ``beam.w.x.array`` (collective).

        At the current positions; for the static residual (nothing masked).
        """
        self.prepare()
        mine = self.apexes.owned()
        return self.beam.translation_dofs()[self.apexes.local[mine]].ravel(), self.residual()[mine].ravel()

    def energy(self) -> float:
        """The tie's energy at the last :meth:`prepare` (N mm)."""
        return tie_energy(self.x, self.apexes.layer, self.k)


def distal_pole_metrics(system: Any, *, wire_tags: Any) -> dict:
    """The pole's closure in a device system, tie on or off (collective; for ``metrics.json``).

    Args:
        system: A :class:`~contour_fenicsx.deploy.system.DeviceSystem`.
        wire_tags: The braid's ``wire`` cell tags.

    Returns:
        ``distal_pole_tie_stiffness_N_per_mm`` (0: off) and ``distal_pole_spread``: per layer the apexes'
        largest and median distance from their mean (mm).
    """
    tie = getattr(system, "pole_tie", None)
    apexes = tie.apexes if tie is not None else find_pole_apexes(system.beam, wire_tags=wire_tags,
                                                                 vertex_tags=system.vertex_tags)
    x = apexes.positions(system.beam)
    return {"distal_pole_tie_stiffness_N_per_mm": tie.k if tie is not None else 0.0,
            "distal_pole_spread": pole_spread(x, apexes.layer)}
