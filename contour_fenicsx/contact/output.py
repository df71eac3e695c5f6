"""Per-state contact output: active pairs, tractions, stick/slip, wall contact area.

:class:`ContactState` holds this rank's active contact points as arrays (one
row per contact point; each rank holds the points whose slave segment it
owns, so concatenating over ranks gives every point once) and a
:attr:`~ContactState.summary` dict reduced over all ranks. :func:`nodal_fields`
turns the contact forces into P1 fields on a body's mesh for ParaView.

The wire-wire penetration of the summary is that of the deepest point of
every pair of centreline pieces (:func:`~contour_fenicsx.contact._deepest.wire_wire_deepest`,
the ``deepest_*`` rows), not only that of the contact points: line contact
samples a shallow crossing at Gauss points, between which the centrelines
may come closer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import basix.ufl
import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.contact import _kernels as K
from contour_fenicsx.contact._deepest import wire_wire_deepest
from contour_fenicsx.contact.laws import WIRE_WIRE, penalty_potential


@dataclass
class ContactState:
    """Active contact points of one state (this rank's share) and a global summary.

    Attributes (one row per active contact point):
        pair_type: Pair type name of each point.
        kind: 0 wire-wire point, 1 wire-wire line, 2 wire-wall, 3 wire-obstacle.
        slave_segment: Global id of the wire segment (the slave).
        master: Master segment or wall triangle id (-1 for obstacles).
        partner: Partner code (master wire index, or wall / obstacle slot).
        gap_mm: Normal gap (negative: penetration).
        normal: Unit normal (from master to slave).
        point: Contact point on the slave axis.
        normal_traction: t_n = eps_n <-g> (N for point contact, N/mm for line).
        tangential_traction: t_t vectors (same units).
        weight: Integration weight (1 or the blending weight for point
            contact, Gauss weight x length in mm for line contact).
        stick: True where the point sticks (or has no friction).
        slip_increment_mm: Tangential relative displacement since the last commit.
        zone_weight: Wire-wire contact weight next to an excluded zone
            (``ContactOptions.exclusion_ramp_mm``; 1 elsewhere); the force is
            scaled by it, and so is the penetration in the summary.
        deepest_pieces: ``(m, 2)`` the (slave, master) centreline pieces of
            this rank's wire-wire candidate pairs whose centrelines overlap
            (one row per pair, whether or not a contact point is active).
        deepest_penetration_mm: The depth of each such pair at its deepest
            point (sum of radii minus the pieces' smallest distance).
        deepest_point: That point on the slave centreline.
        deepest_zone_weight: The zone weight there (as ``zone_weight``).
        summary: Counts, forces, maximum penetration per pair type (for
            wire-wire the deeper of the contact points and the deepest
            points, each times its zone weight), wall contact area (mm^2),
            penalty energy (mJ = N mm); identical on all ranks.
    """

    pair_type: np.ndarray
    kind: np.ndarray
    slave_segment: np.ndarray
    master: np.ndarray
    partner: np.ndarray
    gap_mm: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    normal_traction: np.ndarray
    tangential_traction: np.ndarray
    weight: np.ndarray
    stick: np.ndarray
    slip_increment_mm: np.ndarray
    zone_weight: np.ndarray | None = None
    deepest_pieces: np.ndarray | None = None
    deepest_penetration_mm: np.ndarray | None = None
    deepest_point: np.ndarray | None = None
    deepest_zone_weight: np.ndarray | None = None
    summary: dict = field(default_factory=dict)

    @property
    def normal_force_N(self) -> np.ndarray:
        """Normal force of each point (N)."""
        return self.weight * self.normal_traction

    @property
    def tangential_force_N(self) -> np.ndarray:
        """Tangential force vector of each point (N)."""
        return self.weight[:, None] * self.tangential_traction

    @classmethod
    def from_engine(cls, eng, recs) -> ContactState:
        """Build from the engine's record sets (collective: the summary reduces)."""
        comm = eng.comm
        fi = np.concatenate([r.finfo for r in recs]) if recs else np.zeros((0, K.N_FINFO))
        ii = (np.concatenate([r.iinfo for r in recs]) if recs else np.zeros((0, K.N_IINFO))).astype(np.int64)
        zone = fi[:, K.FI_ZONE]
        ptype = np.concatenate([np.full(len(r.keys), r.pair_type, dtype=object) for r in recs]) if recs else \
            np.zeros(0, dtype=object)
        st = cls(
            pair_type=ptype, kind=ii[:, K.II_KIND], slave_segment=ii[:, K.II_SLAVE], master=ii[:, K.II_MASTER],
            partner=ii[:, K.II_PARTNER], gap_mm=fi[:, K.FI_GAP], normal=fi[:, K.FI_NORMAL:K.FI_NORMAL + 3],
            point=fi[:, K.FI_POINT:K.FI_POINT + 3], normal_traction=fi[:, K.FI_TN],
            tangential_traction=fi[:, K.FI_TT:K.FI_TT + 3], weight=fi[:, K.FI_WEIGHT],
            stick=ii[:, K.II_STICK].astype(bool), slip_increment_mm=fi[:, K.FI_SLIPINC],
            zone_weight=zone,
        )
        st.deepest_pieces, st.deepest_penetration_mm, st.deepest_point, st.deepest_zone_weight = _deepest(eng)
        deep = st.deepest_penetration_mm * st.deepest_zone_weight
        summary: dict = {"pairs": {}}
        # the loop below is collective: every rank must walk the same names and skip the same ones
        local_types = {r.pair_type for r in recs} | ({WIRE_WIRE} if len(deep) else set())
        names = sorted(set(eng.laws.pair_types()).union(*comm.allgather(sorted(local_types))))
        fn = st.normal_force_N
        ft = np.linalg.norm(st.tangential_force_N, axis=1) if len(fn) else np.zeros(0)
        # penalty energy sum(weight * eps/2 <-g>^2) (eq. 11; C1 onset: see penalty_potential)
        eps = np.ones(len(fn))
        g0 = np.zeros(len(fn))
        for name in set(ptype.tolist()):
            law = eng.laws[name]
            m = ptype == name
            eps[m] = law.penalty_line_N_per_mm2
            g0[m] = law.smoothing_mm
            mp = m & (st.kind == K.KIND_POINT)
            eps[mp] = max(law.penalty_point_N_per_mm, 1e-300)
        e_pen = st.weight * penalty_potential(-st.gap_mm, eps, g0)
        summary["penalty_energy_mJ"] = comm.allreduce(float(e_pen.sum()), op=MPI.SUM)
        for name in names:
            m = ptype == name
            n_act = comm.allreduce(int(m.sum()), op=MPI.SUM)
            if n_act == 0 and not comm.allreduce(name in local_types, op=MPI.LOR):
                continue
            pen = float((-st.gap_mm[m] * zone[m]).max()) if m.any() else 0.0
            if name == WIRE_WIRE and len(deep):
                pen = max(pen, float(deep.max()))
            summary["pairs"][name] = {
                "active_points": n_act,
                "sticking_points": comm.allreduce(int((m & st.stick).sum()), op=MPI.SUM),
                "slipping_points": comm.allreduce(int((m & ~st.stick).sum()), op=MPI.SUM),
                "normal_force_N": comm.allreduce(float(fn[m].sum()), op=MPI.SUM),
                "tangential_force_N": comm.allreduce(float(ft[m].sum()), op=MPI.SUM),
                "max_penetration_mm": max(0.0, comm.allreduce(pen, op=MPI.MAX)),
            }
        summary["max_penetration_mm"] = max([v["max_penetration_mm"] for v in summary["pairs"].values()] + [0.0])
        summary["wall_contact_area_mm2"] = {}
        for j, b in enumerate(eng.walls):
            m = (st.kind == K.KIND_WALL) & (st.partner == eng.n_wires + j)
            tris = np.unique(np.concatenate(comm.allgather(st.master[m])))
            tn = eng.tri_nodes[j][tris]
            x = eng.x
            area = 0.5 * np.linalg.norm(np.cross(x[tn[:, 1]] - x[tn[:, 0]], x[tn[:, 2]] - x[tn[:, 0]]), axis=1)
            summary["wall_contact_area_mm2"][b.name] = float(area.sum())
        summary["candidates"] = {
            "wire-wire": comm.allreduce(len(eng.cand_ww), op=MPI.SUM),
            "wire-wall": comm.allreduce(int(sum(len(c) for c in eng.cand_wall)), op=MPI.SUM),
        }
        summary["stats"] = {k: (comm.allreduce(v, op=MPI.MAX) if isinstance(v, float) else v)
                            for k, v in eng.stats.items()}
        st.summary = summary
        return st


def _deepest(eng) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The deepest point of this rank's overlapping wire-wire candidate pairs (see :class:`ContactState`)."""
    cand = eng.cand_ww
    if not len(cand) or not eng.options.wire_wire:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros(0)
    k, pen, _, _, point, zone = wire_wire_deepest(eng.x, eng.piece_nodes, eng.piece_coef, eng.piece_radius, cand,
                                                  eng.node_ww)
    return cand[k], pen, point, zone


def nodal_fields(eng, body) -> dict[str, dolfinx.fem.Function]:
    """Contact fields on ``body``'s mesh as P1 Functions (collective).

    Returns ``{"contact_force": vector N per node, "in_contact": 0/1}``;
    for a :class:`~contour_fenicsx.contact.bodies.SurfaceBody` also
    ``"contact_traction"``: magnitude of the contact force per vertex area
    (MPa), the vertex area being a third of the adjacent (current) triangle
    areas.
    """
    mesh = body.mesh
    f_all = eng.nodal_forces()
    ids = eng.body_node_ids(body)
    f = f_all[ids]
    V3 = dolfinx.fem.functionspace(mesh, basix.ufl.element("Lagrange", mesh.basix_cell(), 1, shape=(3,)))
    V1 = dolfinx.fem.functionspace(mesh, ("Lagrange", 1))
    gdm = mesh.geometry.dofmaps[0]
    node_to_dof = np.empty(mesh.geometry.x.shape[0], dtype=np.int64)
    node_to_dof[gdm.ravel()] = V1.dofmap.list.ravel()
    force = dolfinx.fem.Function(V3, name="contact_force")
    force.x.array.reshape(-1, 3)[node_to_dof] = f
    mag = np.linalg.norm(f, axis=1)
    inc = dolfinx.fem.Function(V1, name="in_contact")
    inc.x.array[node_to_dof] = (mag > 0).astype(float)
    out = {"contact_force": force, "in_contact": inc}
    if body.tdim == 2:
        x = body.positions()
        tn = gdm[: mesh.topology.index_map(2).size_local]
        area = 0.5 * np.linalg.norm(np.cross(x[tn[:, 1]] - x[tn[:, 0]], x[tn[:, 2]] - x[tn[:, 0]]), axis=1)
        va = dolfinx.fem.Function(V1)
        np.add.at(va.x.array, V1.dofmap.list[: len(tn)].ravel(), np.repeat(area / 3.0, 3))
        va.x.scatter_reverse(dolfinx.la.InsertMode.add)
        va.x.scatter_forward()
        p = dolfinx.fem.Function(V1, name="contact_traction")
        with np.errstate(divide="ignore", invalid="ignore"):
            p.x.array[node_to_dof] = np.where(va.x.array[node_to_dof] > 0, mag / va.x.array[node_to_dof], 0.0)
        out["contact_traction"] = p
    return out
