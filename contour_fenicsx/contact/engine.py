"""The contact contribution: search, laws and PETSc assembly for the Newton solver.

:class:`ContactContribution` implements the solver's
:class:`~contour_fenicsx.solvers.Contribution` protocol for wire-wire,
wire-wall and wire-obstacle contact between any number of
:class:`~contour_fenicsx.contact.bodies.WireBody` and
:class:`~contour_fenicsx.contact.bodies.SurfaceBody` and rigid
:mod:`~contour_fenicsx.contact.obstacles`.

Parallel design (correct for any number of ranks, cheap on a few): once per
Newton iterate every rank gathers the current positions of *all* contact
nodes (one ``Allgatherv``) into arrays indexed by partition-independent ids;
the global dof indices and Dirichlet flags of those nodes are gathered once at
setup. Each rank searches and evaluates only the pairs whose slave segment it
owns and adds residual and Jacobian entries with global indices; PETSc's stash
moves entries of rows owned elsewhere. Search and evaluation see identical
global data on every rank and in serial, so results agree to round-off.

The candidate (Verlet) list holds every pair closer than the contact distance
plus a skin; it is rebuilt only when some node has moved more than half the
skin since the last build. The matrix pattern is the union of the candidate
pairs seen so far; it grows (``pattern_version`` increases) only when a
rebuild finds node pairs that are not yet in it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.contact import _kernels as K
from contour_fenicsx.contact import proximity
from contour_fenicsx.contact._petsc import insert_blocks
from contour_fenicsx.contact._topology import excluded_nodes, gather_segments, gather_triangles, wire_wire_weights
from contour_fenicsx.contact.bodies import SurfaceBody, WireBody
from contour_fenicsx.contact.laws import WIRE_WALL, WIRE_WIRE, ContactLaws
from contour_fenicsx.contact.obstacles import Obstacle
from contour_fenicsx.contact.options import ContactOptions
from contour_fenicsx.contact.output import ContactState
from contour_fenicsx.errors import InputError
from contour_fenicsx.solvers.sparsity import sorted_unique

KIND_NAMES = {K.KIND_POINT: "wire-wire point", K.KIND_LINE: "wire-wire line", K.KIND_WALL: "wire-wall",
              K.KIND_OBSTACLE: "wire-obstacle"}


class RecordSet(NamedTuple):
    """Active contact points of one pair type on this rank (kernel output)."""

    nodes: np.ndarray
    R: np.ndarray
    J: np.ndarray
    finfo: np.ndarray
    iinfo: np.ndarray
    keys: np.ndarray
    pair_type: str


def _record_set(out: tuple, pair_type: str) -> RecordSet:
    """A kernel's output ``(nodes, R, J, finfo, iinfo, keys)`` as a record set of ``pair_type``."""
    nodes, R, J, finfo, iinfo, keys = out
    return RecordSet(nodes, R, J, finfo, iinfo, keys, pair_type)


def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


class ContactContribution:
    """Penalty-friction contact as a solver contribution.

    Args:
        wires: Wire bodies (at least one).
        walls: Wall bodies.
        obstacles: Rigid obstacles.
        laws: Laws per pair type (``"wire-wire"``, ``"wire-wall"`` and each
            obstacle's ``pair_type``); mutable between steps.
        options: Search and integration settings.

    Use: pass it in ``NonlinearSolver(..., contributions=[contact])``; after
    each converged step call :meth:`commit`; give :meth:`snapshot` /
    :meth:`restore` to the stepper's model; read :meth:`state` for output.
    """

    #: It adds residual and Jacobian entries (the solver's ``Contribution`` protocol).
    adds_entries = True

    def __init__(self, *, wires: Sequence[WireBody], walls: Sequence[SurfaceBody] = (),
                 obstacles: Sequence[Obstacle] = (), laws: ContactLaws,
                 options: ContactOptions | None = None) -> None:
        self.wires = list(wires)
        self.walls = list(walls)
        self.obstacles = list(obstacles)
        if not self.wires:
            raise InputError("ContactContribution needs at least one WireBody")
        for b in self.wires:
            if not isinstance(b, WireBody):
                raise InputError(f"wires must be WireBody objects, got {type(b).__name__}")
        for w in self.walls:
            if not isinstance(w, SurfaceBody):
                raise InputError(f"walls must be SurfaceBody objects, got {type(w).__name__}")
        for o in self.obstacles:
            if not isinstance(o, Obstacle):
                raise InputError(f"obstacles must be Obstacle objects, got {type(o).__name__}")
        if not isinstance(laws, ContactLaws):
            raise InputError("laws must be a ContactLaws set (see contact.default_laws)")
        self.laws = laws
        self.options = options or ContactOptions()
        needed = ([WIRE_WIRE] if self.options.wire_wire else []) + ([WIRE_WALL] if self.walls else []) + [
            o.pair_type for o in self.obstacles]
        for p in needed:
            laws[p]  # raises a clear InputError if missing
        self.pattern_version = 0
        # node-pair keys added at each pattern growth since the pattern was last reset: (version, keys)
        self._growth: list[tuple[int, np.ndarray]] = []
        self._growth_base = 0  # the pattern_version at that reset
        self.solver = None
        self.stats = {"rebuilds": 0, "pattern_growths": 0, "evaluations": 0, "time_gather_s": 0.0,
                      "time_search_s": 0.0, "time_eval_s": 0.0, "time_assembly_s": 0.0}

    # ------------------------------------------------------------------ setup
    def setup(self, solver) -> None:
        """Attach to a :class:`~contour_fenicsx.solvers.NonlinearSolver`."""
        self.solver = solver
        self.comm = solver.comm
        layout = solver.layout
        bodies = self.wires + self.walls
        self._blocks = []
        for b in bodies:
            k = next((i for i, ui in enumerate(solver.u) if ui is b.u), None)
            if k is None:
                raise InputError(f"contact body {b.name!r}: its Function is not one of the solver's unknowns")
            self._blocks.append(k)
        comm = self.comm
        # ---- nodes: global ids, offsets, dofs, reference positions
        node_off = [0]
        for b in bodies:
            nloc = int(b.node_gid[: b.n_owned_nodes].max()) + 1 if b.n_owned_nodes else 0
            node_off.append(node_off[-1] + comm.allreduce(nloc, op=MPI.MAX))
        self.n_nodes = node_off[-1]
        self._node_off = node_off
        send_gid, send_dofs, send_xref = [], [], []
        for i, (b, k) in enumerate(zip(bodies, self._blocks)):
            own = slice(0, b.n_owned_nodes)
            send_gid.append(b.node_gid[own] + node_off[i])
            ld = b.node_dofs[own]
            gd = layout.global_index[k][ld]
            gd[solver.bc_mask[k][ld]] = -1
            send_dofs.append(gd)
            send_xref.append(b.x_ref[own])
        gid = np.concatenate(send_gid)
        all_gid = np.concatenate(comm.allgather(gid))
        if len(all_gid) != self.n_nodes or len(np.unique(all_gid)) != self.n_nodes:
            raise InputError("contact bodies: node ids are not a numbering 0..N-1 of the input nodes "
                             "(meshes must come from create_mesh / gmsh with input node indices)")
        self._perm = all_gid
        self._counts = np.array(comm.allgather(3 * len(gid)), dtype=np.int64)
        self._displs = np.concatenate([[0], np.cumsum(self._counts)[:-1]])
        self.node_dofs = np.empty((self.n_nodes, 3), dtype=np.int64)
        self.node_dofs[all_gid] = np.concatenate(comm.allgather(np.concatenate(send_dofs)))
        self.x_ref = np.empty((self.n_nodes, 3))
        self.x_ref[all_gid] = np.concatenate(comm.allgather(np.concatenate(send_xref)))
        # ---- segments
        self._setup_segments(node_off)
        # ---- walls
        self.tri_nodes = gather_triangles(comm, self.walls, node_off, len(self.wires))
        self.n_wires = int(self.seg_wire.max()) + 1 if len(self.seg_wire) else 0
        self.n_partner = self.n_wires + len(self.walls) + len(self.obstacles)
        self.n_slot = 1 + max(self.options.gauss_line, self.options.gauss_wall, self.options.gauss_obstacle)
        self._gauss = {n: _gauss(n) for n in (self.options.gauss_line, self.options.gauss_wall,
                                              self.options.gauss_obstacle)}
        a1, a2 = self.options.point_line_angles_deg
        self._s_lo = math.cos(math.radians(a2)) ** 2
        self._s_hi = math.cos(math.radians(a1)) ** 2
        self.skin = self.options.skin_mm if self.options.skin_mm is not None else 2.0 * float(self.seg_radius.max())
        # ---- state
        self.h_keys = np.zeros(0, dtype=np.int64)
        self.h_tau = np.zeros((0, 3))
        self._cache: dict[bool, list[RecordSet]] = {}
        self._cache_key = None
        self._pattern_keys = np.zeros(0, dtype=np.int64)
        self._growth, self._growth_base = [], self.pattern_version + 1  # a solver of the old pattern rebuilds in full
        self._x_build: np.ndarray | None = None
        self.cand_ww = np.zeros((0, 2), dtype=np.int64)
        self.cand_wall = [np.zeros((0, 2), dtype=np.int64) for _ in self.walls]
        self.x = self._gather_positions()
        self.xn = self.x.copy()
        self._rebuild()

    def _setup_segments(self, node_off: list[int]) -> None:
        segs = gather_segments(self.comm, self.wires, node_off, self.n_nodes,
                               {WIRE_WIRE, WIRE_WALL} | {o.pair_type for o in self.obstacles})
        self.seg_nodes, self.seg_radius, self.seg_wire = segs.nodes, segs.radius, segs.wire
        self.seg_excl, self.node_excl, self.owned_segs = segs.excluded, segs.node_excluded, segs.owned
        self.seg_len0 = np.linalg.norm(self.x_ref[self.seg_nodes[:, 1]] - self.x_ref[self.seg_nodes[:, 0]], axis=1)
        if np.any(self.seg_len0 <= 0):
            raise InputError("wire bodies contain zero-length segments")
        self.seg_ord, self.seg_prev, self.seg_next, self.seg_period = K.order_wires(
            self.seg_nodes, self.seg_wire, self.n_nodes)
        # C1 centreline pieces for wire-wire contact
        (self.piece_nodes, self.piece_coef, self.piece_wire, self.piece_ord, self.piece_period, self.piece_prev,
         self.piece_next, piece_owner, self.piece_radius, self.piece_len0) = K.build_pieces(
            self.seg_nodes, self.seg_wire, self.seg_prev, self.seg_next, self.seg_radius, self.x_ref)
        self.owned_pieces = np.flatnonzero(np.isin(piece_owner, self.owned_segs)).astype(np.int64)
        self._set_wire_wire_weights(self.node_excl[WIRE_WIRE])

    def _set_wire_wire_weights(self, excluded: np.ndarray) -> None:
        """Node weights of wire-wire contact and the excluded pieces, from the excluded nodes."""
        self.node_ww, self.piece_excl = wire_wire_weights(excluded, self.seg_nodes, self.seg_len0, self.piece_nodes,
                                                          self.options.exclusion_ramp_mm)

    # -------------------------------------------------------------- iterates
    def _gather_positions(self) -> np.ndarray:
        t0 = time.perf_counter()
        loc = np.concatenate([b.positions(slice(0, b.n_owned_nodes)) for b in self.wires + self.walls]).ravel()
        buf = np.empty(int(self._counts.sum()))
        self.comm.Allgatherv(loc, [buf, self._counts, self._displs, MPI.DOUBLE])
        x = np.empty((self.n_nodes, 3))
        x[self._perm] = buf.reshape(-1, 3)
        self.stats["time_gather_s"] += time.perf_counter() - t0
        return x

    def _state_key(self):
        return (self.laws.version,
                tuple(o.parameters().tobytes() + o.shift_since_commit().tobytes() for o in self.obstacles))

    def prepare(self) -> None:
        """Gather the iterate's positions; rebuild the candidate list if needed."""
        x = self._gather_positions()
        key = self._state_key()
        if self._cache and key == self._cache_key and np.array_equal(x, self.x):
            return
        self.x = x
        self._cache = {}
        self._cache_key = key
        if self._x_build is None or self._moved_beyond_skin():
            self._rebuild()
        if self.walls:  # the residual records are needed anyway; blends may need new pattern pairs
            self._pattern_for_blends(self._records(self._eager_tangent()))

    def _moved_beyond_skin(self) -> bool:
        """Whether some pair may have come closer than the skin since the last build (same on every rank)."""
        assert self._x_build is not None
        if not self.options.relative_rebuild:
            return K.max_displacement2(self.x, self._x_build) > (0.5 * self.skin) ** 2
        n_wire = self._node_off[len(self.wires)]
        wall_on = None
        if self.walls:
            wall_on = (~self.node_excl[WIRE_WALL][:n_wire] if WIRE_WALL in self.node_excl
                       else np.ones(n_wire, dtype=bool))
        return proximity.moved_beyond_skin(self.x - self._x_build, n_wire_nodes=n_wire, skin_mm=self.skin,
                                           wire_wire=self.options.wire_wire, wall_on=wall_on)

    def _rebuild(self) -> None:
        """New candidate lists from the current positions; grow the pattern if needed."""
        t0 = time.perf_counter()
        x = self.x
        skin = self.skin
        q = self.owned_segs
        pad = self.seg_radius + 0.5 * skin
        lo, hi = K.segment_boxes(x, self.seg_nodes, pad)
        ext = float(np.mean(np.max(hi - lo, axis=1))) if len(lo) else 1.0
        keys = []
        if self.options.wire_wire and len(self.owned_pieces):
            pq = self.owned_pieces[~self.piece_excl[self.owned_pieces]]
            plo, phi = K.piece_boxes(x, self.piece_nodes, self.piece_radius + 0.5 * skin)
            pext = float(np.mean(np.max(phi - plo, axis=1)))
            pairs = K.grid_overlaps(plo[pq], phi[pq], plo, phi, self.options.grid_cell_factor * pext)
            self.cand_ww = K.filter_pieces(pairs, pq, x, self.piece_nodes, self.piece_coef, self.piece_wire,
                                           self.piece_ord, self.piece_period, self.piece_radius, self.piece_excl,
                                           self.options.exclude_neighbours, skin)
            keys.append(K.node_pairs(self.cand_ww, self.piece_nodes, self.piece_nodes, self.n_nodes))
        for j, b in enumerate(self.walls):
            excl = self.seg_excl[WIRE_WALL]
            qq = q[~excl[q]]
            tlo, thi = K.triangle_boxes(x, self.tri_nodes[j], 0.5 * b.thickness_mm + 0.5 * skin)
            text = float(np.mean(np.max(thi - tlo, axis=1))) if len(tlo) else 1.0
            cell = self.options.grid_cell_factor * max(ext, text)
            pairs = K.grid_overlaps(lo[qq], hi[qq], tlo, thi, cell)
            self.cand_wall[j] = K.filter_wire_tri(pairs, qq, x, self.seg_nodes, self.seg_radius, excl,
                                                  self.tri_nodes[j], 0.5 * b.thickness_mm, skin)
            keys.append(K.wall_node_pairs(self.cand_wall[j], self.seg_nodes, self.tri_nodes[j], self.n_nodes))
        self._x_build = x.copy()
        self.stats["rebuilds"] += 1
        new = sorted_unique(np.concatenate(keys)) if keys else np.zeros(0, dtype=np.int64)
        self._candidate_keys = new
        self._extend_pattern(new)
        self.stats["time_search_s"] += time.perf_counter() - t0

    def _extend_pattern(self, keys: np.ndarray) -> None:
        """Add node-pair keys (sorted, unique) to the pattern; a new pair bumps ``pattern_version``."""
        old = self._pattern_keys
        pos = np.searchsorted(old, keys)
        known = np.zeros(len(keys), dtype=bool)
        inside = pos < len(old)
        known[inside] = old[pos[inside]] == keys[inside]
        if not known.all():
            self._pattern_keys = np.insert(old, pos[~known], keys[~known])
            self.pattern_version += 1
            self.stats["pattern_growths"] += 1
            self._growth.append((self.pattern_version, keys[~known]))

    def _reset_pattern(self, keys: np.ndarray) -> None:
        """Replace the pattern's node-pair keys (it may shrink: a new version without a growth record)."""
        self._pattern_keys = keys
        self.pattern_version += 1
        self._growth = []
        self._growth_base = self.pattern_version

    def _pattern_for_blends(self, recs) -> None:
        """Blended wall claims couple triangles that share only a vertex: add those pairs when they occur."""
        for rs in recs:
            if rs.pair_type == WIRE_WALL and rs.nodes.shape[1] > 5 and len(rs.nodes):
                k, big = K.record_node_pairs(rs.nodes)
                if big != self.n_nodes:  # re-key with the global node count
                    k = (k // big) * self.n_nodes + k % big
                self._extend_pattern(k)

    # ------------------------------------------------------------ evaluation
    @staticmethod
    def _chunks(slaves: np.ndarray, size: int):
        """Slices of a slave-sorted list, each with at most ``size`` distinct slaves."""
        n = len(slaves)
        if n == 0:
            return
        starts = np.flatnonzero(np.concatenate([[True], slaves[1:] != slaves[:-1]]))
        for k in range(0, len(starts), size):
            lo = starts[k]
            hi = starts[k + size] if k + size < len(starts) else n
            yield slice(lo, hi)

    def _evaluate(self, want_jac: bool, chunk: int | None = None):
        """Record sets of every pair type, optionally in chunks of ``chunk`` slaves (bounded memory)."""
        flag = (1 if self.options.geometric_tangent else 2) if want_jac else 0  # the kernels' want_jac
        x, xn = self.x, self.xn
        NP, NS = self.n_partner, self.n_slot
        big = 1 << 62
        if self.options.wire_wire and len(self.cand_ww):
            law = self.laws[WIRE_WIRE]
            eps_l, kt, mu, st = law.kernel_parameters()
            gx, gw = self._gauss[self.options.gauss_line]
            for sl in self._chunks(self.cand_ww[:, 0], chunk or big):
                r = K.eval_wire_wire_pieces(x, xn, self.piece_nodes, self.piece_coef, self.piece_wire,
                                            self.piece_radius, self.piece_len0, self.piece_prev, self.piece_next,
                                            self.cand_ww[sl], gx, gw, law.penalty_point_N_per_mm, eps_l, kt, mu, st,
                                            law.smoothing_mm,
                                            self._s_lo, self._s_hi, NP, NS, self.h_keys, self.h_tau, flag,
                                            self.node_ww)
                yield _record_set(r, WIRE_WIRE)
        for j, b in enumerate(self.walls):
            eps, kt, mu, st = self.laws[WIRE_WALL].kernel_parameters()
            gx, gw = self._gauss[self.options.gauss_wall]
            for sl in self._chunks(self.cand_wall[j][:, 0], chunk or big):
                single, blended = K.eval_wire_wall(x, xn, self.seg_nodes, self.seg_radius, self.seg_len0,
                                                   self.tri_nodes[j], 0.5 * b.thickness_mm, self.cand_wall[j][sl],
                                                   gx, gw, eps, kt, mu, st, self.n_wires + j, NP, NS, self.h_keys,
                                                   self.h_tau, flag, self.laws[WIRE_WALL].smoothing_mm)
                yield _record_set(single, WIRE_WALL)
                yield _record_set(blended, WIRE_WALL)
        for o_i, o in enumerate(self.obstacles):
            excl = self.seg_excl[o.pair_type]
            segs = self.owned_segs[~excl[self.owned_segs]]
            eps, kt, mu, st = self.laws[o.pair_type].kernel_parameters()
            gx, gw = self._gauss[self.options.gauss_obstacle]
            prm, shift = o.parameters(), o.shift_since_commit()
            for sl in self._chunks(segs, chunk or big):
                r = K.eval_wire_obstacle(x, xn, self.seg_nodes, self.seg_radius, self.seg_len0, segs[sl], o.kind,
                                         prm, shift, gx, gw, eps, kt, mu, st, self.n_wires + len(self.walls) + o_i,
                                         NP, NS, self.h_keys, self.h_tau, flag,
                                         self.laws[o.pair_type].smoothing_mm)
                yield _record_set(r, o.pair_type)

    def _eager_tangent(self) -> bool:
        """Whether residual evaluations also compute the tangents (``options.tangent_with_residual``)."""
        if not self.options.tangent_with_residual:
            return False
        size = self.options.tangent_chunk
        lists = [self.cand_ww[:, 0]] if self.options.wire_wire and len(self.cand_ww) else []
        lists += [c[:, 0] for c in self.cand_wall if len(c)]
        if self.obstacles and len(self.owned_segs) > size:
            return False
        return all(1 + np.count_nonzero(sl[1:] != sl[:-1]) <= size for sl in lists)

    def _records(self, want_jac: bool = False) -> list[RecordSet]:
        """All record sets at the current iterate (cached; tangents only on request)."""
        if want_jac in self._cache:
            return self._cache[want_jac]
        if not want_jac and True in self._cache:
            return self._cache[True]
        t0 = time.perf_counter()
        out = [rs for rs in self._evaluate(want_jac) if len(rs.keys)]
        self._cache[want_jac] = out
        self.stats["evaluations"] += 1
        self.stats["time_eval_s"] += time.perf_counter() - t0
        return out

    def add_residual(self, b) -> None:
        """Add the contact forces to the residual (global indices, then assemble)."""
        recs = self._records(self._eager_tangent())
        t0 = time.perf_counter()
        for rs in recs:
            dofs = K.expand_dofs(rs.nodes, self.node_dofs).ravel()
            keep = dofs >= 0  # Dirichlet dofs are skipped
            b.setValues(dofs[keep].astype(PETSc.IntType), rs.R.ravel()[keep], addv=PETSc.InsertMode.ADD_VALUES)
        b.assemble()
        self.stats["time_assembly_s"] += time.perf_counter() - t0

    def add_jacobian(self, A) -> None:
        """Add the contact tangent blocks (global indices; the solver assembles).

        Evaluated and inserted in chunks of ``options.tangent_chunk`` slaves,
        so that the dense blocks never all sit in memory at once; or, with
        ``options.tangent_with_residual`` and one chunk, taken from the
        records of this iterate's residual.
        """
        if self._eager_tangent():
            recs = self._records(True)
            t0 = time.perf_counter()
            for rs in recs:
                insert_blocks(A, K.expand_dofs(rs.nodes, self.node_dofs), rs.J)
            self.stats["time_assembly_s"] += time.perf_counter() - t0
            return
        t_eval = t_ins = 0.0
        t0 = time.perf_counter()
        for rs in self._evaluate(True, self.options.tangent_chunk):
            t1 = time.perf_counter()
            t_eval += t1 - t0
            if len(rs.keys):
                insert_blocks(A, K.expand_dofs(rs.nodes, self.node_dofs), rs.J)
            t0 = time.perf_counter()
            t_ins += t0 - t1
        self.stats["evaluations"] += 1
        self.stats["time_eval_s"] += t_eval
        self.stats["time_assembly_s"] += t_ins

    def sparsity(self) -> tuple[np.ndarray, np.ndarray]:
        """Global (row, col) pairs of every candidate pair seen since the last reset."""
        return K.pattern_entries(self._pattern_keys, self.n_nodes, self.node_dofs)

    def sparsity_growth(self, version: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The (row, col) pairs :meth:`sparsity` gained since ``pattern_version`` was ``version``.

        ``None`` when the pattern was reset (it may have lost pairs) since then: the caller takes the whole
        :meth:`sparsity` instead.
        """
        if version < self._growth_base or version > self.pattern_version:
            return None
        new = [k for v, k in self._growth if v > version]
        keys = np.concatenate(new) if new else np.zeros(0, dtype=np.int64)
        return K.pattern_entries(keys, self.n_nodes, self.node_dofs)

    # ------------------------------------------------- activation and queries
    def set_excluded_vertices(self, body: WireBody, pair_type: str, vertices) -> None:
        """Replace the vertices of ``body`` excluded from ``pair_type`` (collective).

        ``vertices``: local topology vertex indices (owned and ghost, as the
        beam model numbers them) or a vertex MeshTags; a segment is excluded
        if one of its vertices is. Takes effect at the next evaluation (the
        candidate list is rebuilt). Use it for contact that switches on over
        time, e.g. wire-wall contact of wire points once they have left the
        catheter on the lumen side of the wall.
        """
        if pair_type not in self.seg_excl:
            raise InputError(f"pair type {pair_type!r} is not in use; known: {', '.join(sorted(self.seg_excl))}")
        i = next((k for k, b in enumerate(self.wires) if b is body), None)
        if i is None:
            raise InputError("set_excluded_vertices: body is not one of this contact's wire bodies")
        body.excluded_nodes[pair_type] = body._vertex_nodes(vertices)
        self._update_exclusions(pair_type)

    def _update_exclusions(self, pair_type: str) -> None:
        mask = excluded_nodes(self.comm, self.wires, self._node_off, self.n_nodes, pair_type)
        self.node_excl[pair_type] = mask
        self.seg_excl[pair_type] = mask[self.seg_nodes].any(axis=1)
        if pair_type == WIRE_WIRE:
            self._set_wire_wire_weights(mask)
        self._x_build = None  # rebuild the candidates at the next evaluation
        self._cache = {}
        self._cache_key = None

    def wall_distance(self, wall: SurfaceBody, points: np.ndarray, *, max_distance_mm: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance of ``points`` (n, 3) to the current wall mid-surface.

        The sign follows the triangles' vertex order (right-hand normal; make
        the wall mesh consistently oriented, e.g. normals into the lumen);
        points farther than ``max_distance_mm`` get ``inf``. Returns
        (distance, closest point, global triangle id or -1). Local (no
        communication): every rank holds the whole wall.
        """
        j = next((k for k, b in enumerate(self.walls) if b is wall), None)
        if j is None:
            raise InputError("wall_distance: not one of this contact's walls")
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        tlo, thi = K.triangle_boxes(self.x, self.tri_nodes[j], 0.0)
        pad = float(max_distance_mm)
        plo, phi = pts - pad, pts + pad
        cell = max(float(np.mean(np.max(thi - tlo, axis=1))) if len(tlo) else 1.0, 2 * pad)
        pairs = K.grid_overlaps(plo, phi, tlo, thi, cell) if len(pts) and len(tlo) else np.zeros((0, 2), np.int64)
        d, foot, tri = K.points_to_triangles(pts, self.x, self.tri_nodes[j], pairs)
        far = np.abs(d) > pad
        d[far] = np.inf
        tri[far] = -1
        return d, foot, tri

    # --------------------------------------------------------------- history
    def commit(self):
        """Accept the current (converged) state: tangential history, positions, obstacles.

        Call it after a converged step only (the stepper's ``commit``);
        collective. Returns the :class:`ContactState` of the committed step
        (stick/slip of the step's increment; after the commit :meth:`state`
        measures increments from the new committed state).
        """
        self.prepare()
        recs = self._records(False)
        committed = ContactState.from_engine(self, recs)
        keys, tau, tn = [], [], []
        for rs in recs:
            keys.append(rs.keys)
            tau.append(rs.finfo[:, K.FI_TT:K.FI_TT + 3])
            tn.append(rs.finfo[:, K.FI_TN])
        if keys:
            k = np.concatenate(keys)
            t = np.concatenate(tau)
            n = np.concatenate(tn)
            order = np.lexsort((-n, k))  # per key keep the largest normal traction
            k, t = k[order], t[order]
            first = np.concatenate([[True], k[1:] != k[:-1]]) if len(k) else np.zeros(0, dtype=bool)
            self.h_keys, self.h_tau = k[first], np.ascontiguousarray(t[first])
        else:
            self.h_keys, self.h_tau = np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        self.xn = self.x.copy()
        for o in self.obstacles:
            o.commit()
        self._cache = {}
        self._cache_key = None
        # drop pattern entries of pairs long gone (keeps the matrix lean)
        if len(self._pattern_keys) > 4 * len(self._candidate_keys) + 10000:
            self._reset_pattern(self._candidate_keys.copy())
        return committed

    def search_state(self) -> dict:
        """The contact search's own state: candidate lists, the positions they were built at, the pattern.

        Not part of :meth:`snapshot`: a cut step keeps its candidates, valid for any state within half the
        skin. A checkpoint stores it (:meth:`set_search_state`), so that a resumed run rebuilds its
        candidates at the same steps and assembles into a matrix of the same pattern as the run that wrote
        it, instead of rebuilding at once and starting the pattern afresh.
        """
        return {"x_build": None if self._x_build is None else self._x_build.copy(), "cand_ww": self.cand_ww.copy(),
                "cand_wall": [c.copy() for c in self.cand_wall], "candidate_keys": self._candidate_keys.copy(),
                "pattern_keys": self._pattern_keys.copy()}

    def set_search_state(self, state: dict) -> None:
        """Take over a :meth:`search_state` of this engine (the same bodies on the same ranks)."""
        if len(state["cand_wall"]) != len(self.cand_wall):
            raise InputError("the contact search state belongs to an engine with other wall bodies")
        self._x_build = None if state["x_build"] is None else np.array(state["x_build"], dtype=float)
        self.cand_ww = np.array(state["cand_ww"], dtype=np.int64)
        self.cand_wall = [np.array(c, dtype=np.int64) for c in state["cand_wall"]]
        self._candidate_keys = np.array(state["candidate_keys"], dtype=np.int64)
        keys = np.array(state["pattern_keys"], dtype=np.int64)
        if not np.array_equal(keys, self._pattern_keys):
            self._reset_pattern(keys)
        self._cache = {}
        self._cache_key = None

    def checkpoint_parts(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list[dict]]:
        """The committed history and the search state as data, keyed by partition-independent ids.

        Returns:
            (replicated, own, scalars): the arrays every rank holds alike (committed positions, those of the
            last candidate build, the obstacles' arrays); this rank's own arrays: the friction history by
            record key ``(slave * n_partner + partner) * n_slot + slot`` (slaves: global piece or segment
            ids), the candidate pairs of its slaves, the node-pair keys ``min * N + max`` of its candidates
            and of its matrix pattern; the obstacles' scalar attributes.
        """
        rep = {"xn": self.xn}
        if self._x_build is not None:
            rep["x_build"] = self._x_build
        own = {"h_keys": self.h_keys, "h_tau": self.h_tau, "cand_ww": self.cand_ww,
               "candidate_keys": self._candidate_keys, "pattern_keys": self._pattern_keys}
        own.update({f"cand_wall{j}": c for j, c in enumerate(self.cand_wall)})
        scalars = []
        for i, o in enumerate(self.obstacles):
            sc = {}
            for k, v in o.snapshot().items():
                if isinstance(v, np.ndarray):
                    rep[f"obstacle{i}.{k}"] = v
                elif v is None or isinstance(v, (bool, int, float, str)):
                    sc[k] = v
                else:
                    raise InputError(f"obstacle {o.name!r}: attribute {k!r} is not plain data (not checkpointable)")
            scalars.append(sc)
        return rep, own, scalars

    def state_from_parts(self, rep: dict[str, np.ndarray], parts: dict[str, list[np.ndarray]],
                         scalars: list[dict]) -> tuple[dict, dict]:
        """This rank's (:meth:`snapshot`, :meth:`search_state`) from the :meth:`checkpoint_parts` of every writer.

        Written on as many ranks as this run has (the same partition), each rank takes its own parts.
        Otherwise each takes the union of the friction history (a key names one slave, so a rank only looks
        up its own), the candidate pairs whose slave it owns (in slave order), and the node-pair keys built
        from those (the matrix pattern starts afresh from the candidates).
        """
        if len(scalars) != len(self.obstacles) or len(parts["h_keys"]) == 0:
            raise InputError("the contact state belongs to an engine with other obstacles")
        if sum(1 for k in parts if k.startswith("cand_wall")) != len(self.cand_wall):
            raise InputError("the contact search state belongs to an engine with other wall bodies")
        obstacles = [dict(sc, **{k.split(".", 1)[1]: v for k, v in rep.items() if k.startswith(f"obstacle{i}.")})
                     for i, sc in enumerate(scalars)]
        r = self.comm.rank
        if len(parts["h_keys"]) == self.comm.size:
            own = {k: v[r] for k, v in parts.items()}
            h_keys, h_tau = own["h_keys"], own["h_tau"].reshape(-1, 3)
            cand_ww, cand_wall = own["cand_ww"].reshape(-1, 2), [own[f"cand_wall{j}"].reshape(-1, 2)
                                                                 for j in range(len(self.cand_wall))]
            cand_keys, pattern = own["candidate_keys"], own["pattern_keys"]
        else:
            hk, ht = np.concatenate(parts["h_keys"]), np.concatenate(parts["h_tau"]).reshape(-1, 3)
            o = np.argsort(hk, kind="stable")
            h_keys, h_tau = hk[o], ht[o]

            def mine(name: str, slaves: np.ndarray) -> np.ndarray:
                c = np.concatenate(parts[name]).reshape(-1, 2)
                c = c[np.isin(c[:, 0], slaves)]
                return c[np.argsort(c[:, 0], kind="stable")]

            cand_ww = mine("cand_ww", self.owned_pieces)
            cand_wall = [mine(f"cand_wall{j}", self.owned_segs) for j in range(len(self.cand_wall))]
            keys = [K.node_pairs(cand_ww, self.piece_nodes, self.piece_nodes, self.n_nodes)] if len(cand_ww) else []
            keys += [K.wall_node_pairs(c, self.seg_nodes, self.tri_nodes[j], self.n_nodes)
                     for j, c in enumerate(cand_wall)]
            cand_keys = sorted_unique(np.concatenate(keys)) if keys else np.zeros(0, dtype=np.int64)
            pattern = cand_keys.copy()
        snap = {"h_keys": np.asarray(h_keys, dtype=np.int64), "h_tau": np.ascontiguousarray(h_tau, dtype=float),
                "xn": np.array(rep["xn"], dtype=float), "obstacles": obstacles}
        search = {"x_build": rep.get("x_build"), "cand_ww": cand_ww, "cand_wall": cand_wall,
                  "candidate_keys": cand_keys, "pattern_keys": pattern}
        return snap, search

    def snapshot(self) -> dict:
        """The committed state (for a stepper that may cut the step)."""
        return {"h_keys": self.h_keys.copy(), "h_tau": self.h_tau.copy(), "xn": self.xn.copy(),
                "obstacles": [o.snapshot() for o in self.obstacles]}

    def restore(self, snap: dict) -> None:
        """Go back to a :meth:`snapshot` (the unknowns are restored by their owner)."""
        self.h_keys = snap["h_keys"].copy()
        self.h_tau = snap["h_tau"].copy()
        self.xn = snap["xn"].copy()
        for o, s in zip(self.obstacles, snap["obstacles"]):
            o.restore(s)
        self._cache = {}
        self._cache_key = None

    # ---------------------------------------------------------------- output
    def state(self):
        """Per-state output at the current unknowns (see :class:`ContactState`)."""
        self.prepare()
        return ContactState.from_engine(self, self._records(False))

    def nodal_forces(self) -> np.ndarray:
        """Contact force on every contact node (N_nodes, 3), N, summed over ranks (collective).

        At the bodies' current state.
        """
        self.prepare()  # the unknowns may have changed since the last evaluation (e.g. a restored state)
        f = np.zeros((self.n_nodes, 3))
        for rs in self._records(False):
            if len(rs.nodes):
                f -= K.nodal_sum(rs.nodes, rs.R, self.n_nodes)
        self.comm.Allreduce(MPI.IN_PLACE, f, op=MPI.SUM)
        return f

    def active_points(self, pair_type: str) -> int:
        """Active contact points of one pair type at the bodies' current state, over all ranks (collective)."""
        self.prepare()
        n = sum(len(rs.keys) for rs in self._records(False) if rs.pair_type == pair_type)
        return int(self.comm.allreduce(int(n), op=MPI.SUM))

    def nodes_near_contact(self) -> np.ndarray:
        """``(n_nodes,)`` bool, all ranks: contact nodes in a candidate pair or an active record (collective).

        At the current iterate. A node outside it has nothing within the skin of its position at the last
        candidate build (pole-zone exclusions count as nothing).
        """
        self.prepare()
        flags = np.zeros(self.n_nodes, dtype=np.uint8)
        k = self._candidate_keys
        flags[k // self.n_nodes] = 1
        flags[k % self.n_nodes] = 1
        for rs in self._records(False):
            n = rs.nodes[rs.nodes >= 0]
            flags[n] = 1
        self.comm.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)
        return flags.astype(bool)

    def candidate_node_pairs(self) -> np.ndarray:
        """Keys ``i * n_nodes + j`` of the node pairs of this rank's candidate pairs (wire-wire, wire-wall), sorted.

        From the last candidate build (the pairs within the search skin then); the other ranks hold theirs.
        """
        return self._candidate_keys

    def obstacle_contact_nodes(self) -> np.ndarray:
        """Contact-node ids in this rank's active wire-obstacle records (e.g. the catheter) at the current iterate."""
        self.prepare()
        obstacle_types = {o.pair_type for o in self.obstacles}
        parts = [rs.nodes[rs.nodes >= 0] for rs in self._records(False) if rs.pair_type in obstacle_types]
        parts = [p[p < self.n_nodes] for p in parts]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)

    def clearance(self, nodes: np.ndarray, *, reach_mm: float) -> np.ndarray:
        """How far each wire node in ``nodes`` is from touching anything now, at most ``reach_mm`` (mm, local).

        See :func:`~contour_fenicsx.contact.proximity.clearance` (other wires, the walls, the obstacles).
        """
        walls = [(lambda pts, pad, b=b: self.wall_distance(b, pts, max_distance_mm=pad)[0], b.thickness_mm)
                 for b in self.walls]
        return proximity.clearance(self.x, np.asarray(nodes, dtype=np.int64), seg_nodes=self.seg_nodes,
                                   seg_wire=self.seg_wire, seg_radius=self.seg_radius, n_nodes=self.n_nodes,
                                   walls=walls, obstacles=self.obstacles, reach_mm=reach_mm)

    def body_node_ids(self, body) -> np.ndarray:
        """Global contact-node ids of ``body``'s local geometry nodes (owned and ghost)."""
        bodies = self.wires + self.walls
        i = next(k for k, b in enumerate(bodies) if b is body)
        return body.node_gid + self._node_off[i]

