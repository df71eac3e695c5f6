"""The coupled device system: beams, optional wall, catheter and contact in one Newton system per step.

:class:`DeviceSystem` implements the :class:`~contour_fenicsx.solvers.Steppable`
protocol for the :class:`~contour_fenicsx.solvers.AdaptiveStepper`: every step
sets the stage's prescribed motions (hub path, catheter radius and tip), solves
``[F_beam, F_wall] = 0`` with the contact contribution (one
:class:`~contour_fenicsx.solvers.NonlinearSolver` over both meshes, MUMPS),
rejects converged states with too large a penetration or rotation increment,
and on commit advances the beam, wall and contact histories and switches on
wire-wall contact for wire points that have left the catheter into the lumen.

The hub (one shared vertex of the merged braid mesh, see
``build_braid_mesh(merge_hub=True)``) is held by the pusher until the final
pole release: its displacement follows :attr:`DeviceSystem.hub_path` and its
rotation is held at zero; :meth:`DeviceSystem.release_hub` removes that
condition.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from mpi4py import MPI

from contour_fenicsx.contact import CatheterLumen, ContactContribution, ContactOptions, SurfaceBody, WireBody
from contour_fenicsx.contact.laws import WIRE_WALL, WIRE_WIRE, ContactLaws
from contour_fenicsx.deploy import system_state
from contour_fenicsx.deploy.equilibrium import EquilibriumCheck, EquilibriumCriterion, equilibrium_check
from contour_fenicsx.deploy.grip import ReactionRelease
from contour_fenicsx.deploy.options import coupled_solver_options
from contour_fenicsx.deploy.pole_tie import DistalPoleTie, find_pole_apexes
from contour_fenicsx.deploy.protocol import TRANSLATION_CAPS
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.checkpoint import StateArrays
from contour_fenicsx.solvers import NonlinearSolver, SolveReport, SolverOptions
from contour_fenicsx.tags import DISTAL_POLE, HUB, PROXIMAL_POLE

Path3 = Callable[[float], np.ndarray]


@dataclass
class StepInfo:
    """What a committed step leaves for the history (collective values, same on every rank)."""

    t: float
    dt: float
    iterations: int
    residual_N: float
    contact_area_mm2: float
    active_pairs: int
    active_by_type: dict
    max_penetration_mm: float
    kinetic_energy_mJ: float
    wall_contact_force_N: float
    hub_position: np.ndarray


#: Largest factor by which :meth:`DeviceSystem.predict` extrapolates the last increment.
MAX_EXTRAPOLATION = 2.0
#: A wall whose unknowns changed by at most this much (max norm, mm and rad) over the last step counts as at rest
#: (:meth:`DeviceSystem.step` may then freeze it). An untouched wall moves by round-off only.
WALL_REST_TOL = 1e-9
#: With ``translation_cap="clearance"``: the farthest a free vertex's clearance is looked for (mm).
CLEARANCE_REACH_MM = 0.3


class DeviceSystem:
    """Beams + (optional) wall + catheter + contact as one steppable system.

    Args:
        beam: The wire model (dynamic, on the merged-hub braid mesh).
        wire_tags: The braid's ``wire`` cell tags (one wire index per cell).
        vertex_tags: The braid's pole tags (``HUB``, ``PROXIMAL_POLE``, ``DISTAL_POLE``).
        wire_radius_mm: Wire radius.
        catheter: The catheter lumen (rigid obstacle).
        laws: Contact laws per pair type (mutable; stages change friction).
        wall: The wall model, or ``None`` (crimping in free space).
        hub_path: ``t -> (3,)`` prescribed hub displacement (mm) while held.
        catheter_path: ``t -> (radius_mm, tip_mm)`` of the catheter.
        max_penetration_mm: Converged states penetrating deeper are rejected
            (the stepper cuts the step).
        solver_options: Newton options (defaults from the beam model, AIJ + MUMPS).
        contact_options: Contact search options.
        wall_activation: Switch wire-wall contact on per wire point once it
            has left the catheter into the lumen (``False``: never, e.g. crimping).
        prefix: PETSc prefix of the solver.
        grip: A :class:`~contour_fenicsx.deploy.grip.CatheterGrip` on the
            crimped part of the device, or ``None`` (a Newton contribution;
            its held positions follow the time at every :meth:`prepare`).
        max_translation_update_mm: If > 0, a Newton update that moves some
            wire vertex farther than this is scaled down (all unknowns
            alike): iterates cannot jump across the contact states of
            touching wires (0: off).
        free_translation_update_mm: The cap for wire vertices that have no
            contact partner at all (no candidate pair, no active record:
            nothing within the contact search's skin, two wire radii), when
            larger than ``max_translation_update_mm`` (0: the same cap for
            every vertex). Such a vertex cannot jump across a contact state
            in one iteration, and the fixed cap only slows the blooming
            front (docs/deploy.md).
        translation_cap: What ``max_translation_update_mm`` bounds: ``"vertex"``
            the translation of every vertex near contact; ``"pairs"`` the
            *relative* translation of the two nodes of every contact candidate
            pair (wire-wire, wire-wall) and the translation of vertices touching
            the catheter, with ``free_translation_update_mm`` on every vertex:
            a bundle moving as one is not slowed, two wires closing on each
            other are. ``"clearance"``: the vertex cap near contact as
            ``"vertex"``, and a free vertex may move half its clearance (its
            distance from any other wire, the wall or the catheter, up to
            0.3 mm) when that is more than the free cap.
        predictor: Start Newton from the last accepted increment scaled to
            the step (see :meth:`predict`). Off by default: Newton started
            from the prediction can fall into 2-cycles where the same step
            started from the committed state converges quadratically
            (docs/deploy.md).
        pole_tie_stiffness_N_per_mm: Stiffness of the tie holding each layer's wire apexes together at its
            distal pole (:class:`~contour_fenicsx.deploy.pole_tie.DistalPoleTie`; 0: no tie).
    """

    def __init__(self, beam: Any, *, wire_tags: Any, vertex_tags: Any, wire_radius_mm: float, catheter: CatheterLumen,
                 laws: ContactLaws, wall: Any = None, hub_path: Path3, catheter_path: Callable[[float], tuple],
                 max_penetration_mm: float, solver_options: SolverOptions | None = None,
                 contact_options: ContactOptions | None = None, wall_activation: bool = True,
                 prefix: str = "deploy_", predictor: bool = False, grip: Any = None,
                 max_translation_update_mm: float = 0.0, free_translation_update_mm: float = 0.0,
                 translation_cap: str = "vertex", freeze_idle_wall: bool = False,
                 pole_tie_stiffness_N_per_mm: float = 0.0) -> None:
        self.beam = beam
        self.grip = grip
        #: Reactions of removed conditions, fading out as loads (:meth:`release_hub`, :meth:`fade_out_reactions`).
        self.releases: list[ReactionRelease] = []
        self.max_translation_update_mm = float(max_translation_update_mm)
        self.free_translation_update_mm = float(free_translation_update_mm)
        if translation_cap not in TRANSLATION_CAPS:
            raise InputError(f"translation_cap must be one of {', '.join(TRANSLATION_CAPS)}, got {translation_cap!r}")
        self.translation_cap = translation_cap
        self._cap_dofs: tuple[np.ndarray, np.ndarray] | None = None
        #: Newton updates scaled down, by the limit that bound them (diagnostics).
        self.cap_binding = {"near": 0, "free": 0, "pairs": 0, "obstacle": 0}
        self._trans_local: np.ndarray | None = None
        self._wire_gid_owned = np.zeros(0, dtype=np.int64)
        self.use_predictor = bool(predictor)
        #: With :attr:`use_predictor`: predict a rigid translation by the hub's increment (see :meth:`predict`).
        self.rigid_prediction = False
        self._last_increment: dict | None = None
        self.wall = wall
        #: Hold an idle wall out of the Newton solves (see :meth:`step`).
        self.freeze_idle_wall = bool(freeze_idle_wall) and wall is not None
        self._wall_frozen = False
        #: Steps solved with the wall frozen, and those of them solved again with it (diagnostics).
        self.wall_frozen_steps = 0
        self.wall_thaws = 0
        self.comm = beam.comm
        self.catheter = catheter
        self.laws = laws
        self.wire_radius_mm = float(wire_radius_mm)
        self.hub_path = hub_path
        self.catheter_path = catheter_path
        self.max_penetration_mm = float(max_penetration_mm)
        self.wall_activation = bool(wall_activation) and wall is not None
        self.prefix = prefix
        self._solver_options = solver_options
        self.vertex_tags = vertex_tags
        hub = vertex_tags.find(HUB)
        n_hub = self.comm.allreduce(int(np.count_nonzero(hub < beam.owned_vertices)), op=MPI.SUM)
        if n_hub != 1:
            raise InputError(f"the braid mesh has {n_hub} HUB vertices, the release needs exactly one (the marker "
                             "band joining every wire end); build it with build_braid_mesh(..., merge_hub=True)")
        self.hub_vertices = hub
        self.hub_held = True
        beam.prescribe(HUB, displacement=lambda t: self.hub_path(t), rotation=np.zeros(3))
        pole = np.unique(np.concatenate([vertex_tags.find(k) for k in (HUB, PROXIMAL_POLE, DISTAL_POLE)]))
        n_v = beam.n_vertices
        #: Per local beam vertex: wire-wall contact switched on (sticky once on).
        self.wall_active = np.zeros(n_v, dtype=bool)
        exclude = {WIRE_WIRE: pole}
        if wall is not None:
            exclude[WIRE_WALL] = np.arange(n_v, dtype=np.int32)  # nothing touches the wall until it leaves the catheter
        self.wires = WireBody.from_model(beam, radius_mm=wire_radius_mm, wire_ids=wire_tags, exclude_vertices=exclude)
        self.walls = [SurfaceBody.from_model(wall)] if wall is not None else []
        self.contact = ContactContribution(wires=[self.wires], walls=self.walls, obstacles=[catheter], laws=laws,
                                           options=contact_options or ContactOptions())
        self._hub_mask = np.zeros(n_v, dtype=bool)
        self._hub_mask[hub] = True
        self.pole_tie = (DistalPoleTie(beam, find_pole_apexes(beam, wire_tags=wire_tags, vertex_tags=vertex_tags),
                                       stiffness_N_per_mm=pole_tie_stiffness_N_per_mm)
                         if pole_tie_stiffness_N_per_mm > 0 else None)
        self.solver = self._make_solver()
        self.timers = {"solve_s": 0.0, "linear_s": 0.0, "assembly_s": 0.0, "contact_s": 0.0, "commit_s": 0.0}
        self.newton_iterations = 0
        self.last_state = None

    # ------------------------------------------------------------------ solver
    def default_solver_options(self) -> SolverOptions:
        """:meth:`options_for` this system's beam."""
        return self.options_for(self.beam)

    @staticmethod
    def options_for(beam: Any) -> SolverOptions:
        """:func:`~contour_fenicsx.deploy.options.coupled_solver_options` of the beam's own options."""
        return coupled_solver_options(beam.default_solver_options())

    def _make_solver(self) -> NonlinearSolver:
        beam = self.beam
        Fb, Jb = beam.forms(beam.mode)
        opts = self._solver_options or self.default_solver_options()
        contributions: list[Any] = (list(beam.contributions()) + [self.contact]  # (the wires' material law first)
                                    + [c for c in (self.grip, self.pole_tie) if c is not None] + list(self.releases))
        if self.wall is None:
            F, u, J, bcs = [Fb], [beam.w], [[Jb]], list(beam.bcs)
        else:
            w = self.wall
            F = [Fb, w.residual_form(dynamic=True)]
            u = [beam.w, w.U]
            J = [[Jb, None], [None, w.jacobian_form(dynamic=True)]]
            bcs = list(beam.bcs) + list(w.bcs)
            contributions += w.contributions()
        limiter = self.update_scale if self.max_translation_update_mm > 0 else None
        return NonlinearSolver(F, u, J=J, bcs=bcs, contributions=contributions, options=opts,
                               prefix=f"{self.prefix}{id(self)}_", update_limiter=limiter)

    def update_scale(self, y: Any) -> float:
        """Scale factor keeping every wire vertex's translation per Newton iteration below its cap (collective).

        Args:
            y: A Newton update of the solver's unknowns (PETSc vector).

        Returns:
            The factor (at most 1) the solver applies to ``y``.
        """
        if self.translation_cap in ("pairs", "closing"):
            return self._pair_update_scale(y)
        body = self.wires
        own = body.n_owned_nodes
        if self._trans_local is None:
            lo = y.getOwnershipRange()[0]
            k = next(i for i, ui in enumerate(self.solver.u) if ui is self.beam.w)
            gd = self.solver.layout.global_index[k][body.node_dofs[:own]]
            self._trans_local = (gd - lo).astype(np.int64)
            self._wire_gid_owned = self.contact.body_node_ids(body)[:own]
        trans = self._trans_local
        a = y.getArray(readonly=True)
        d = np.linalg.norm(a[trans], axis=1) if len(trans) else np.zeros(0)
        cap, free_cap = self.max_translation_update_mm, self.free_translation_update_mm
        if free_cap > cap:
            near = self.contact.nodes_near_contact()[self._wire_gid_owned]
            d_free = d[~near]
            if self.translation_cap == "clearance" and len(d_free):
                # a free vertex may move half its clearance (two bodies closing from both sides meet no sooner)
                room = 0.5 * self.contact.clearance(self._wire_gid_owned[~near], reach_mm=CLEARANCE_REACH_MM)
                d_free = d_free * free_cap / np.maximum(room, free_cap)
            m = np.array([d[near].max(initial=0.0), d_free.max(initial=0.0)])
            self.comm.Allreduce(MPI.IN_PLACE, m, op=MPI.MAX)
            m_near, m_free = float(m[0]), float(m[1])
            f = min(1.0, cap / m_near if m_near > 0 else 1.0, free_cap / m_free if m_free > 0 else 1.0)
            if f < 1.0:
                self.cap_binding["near" if m_near / cap >= m_free / free_cap else "free"] += 1
            return f
        m = self.comm.allreduce(float(d.max(initial=0.0)), op=MPI.MAX)
        return 1.0 if m <= cap else cap / m

    def _pair_update_scale(self, y: Any) -> float:
        """:meth:`update_scale` of ``translation_cap="pairs"`` or ``"closing"`` (collective)."""
        c = self.contact
        if self._cap_dofs is None:
            lo, hi = y.getOwnershipRange()
            d = c.node_dofs
            mine = np.flatnonzero((d[:, 0] >= lo) & (d[:, 0] < hi))
            self._cap_dofs = (mine, (d[mine] - lo).astype(np.int64))
        mine, local = self._cap_dofs
        a = y.getArray(readonly=True)
        dx = np.zeros((c.n_nodes, 3))
        dx[mine] = a[local]
        self.comm.Allreduce(MPI.IN_PLACE, dx, op=MPI.SUM)
        on_obstacle = c.obstacle_contact_nodes()
        closing = self.translation_cap == "closing"
        normals = None
        if closing and len(on_obstacle) and c.obstacles:
            found = [o.signed_distance(c.x[on_obstacle]) for o in c.obstacles]
            nearest = np.argmin(np.stack([d for d, _ in found]), axis=0)
            normals = np.stack([n for _, n in found])[nearest, np.arange(len(on_obstacle))]
        limits = pair_update_limits(dx, c.candidate_node_pairs(), on_obstacle,
                                    positions=c.x if closing else None, obstacle_normals=normals)
        self.comm.Allreduce(MPI.IN_PLACE, limits, op=MPI.MAX)
        cap, free_cap = self.max_translation_update_mm, max(self.free_translation_update_mm,
                                                            self.max_translation_update_mm)
        f = pair_update_factor(limits, cap_mm=cap, free_cap_mm=free_cap)
        if f < 1.0:
            ratios = limits / np.array([cap, cap, free_cap])
            self.cap_binding[("pairs", "obstacle", "free")[int(np.argmax(ratios))]] += 1
        return f

    def release_hub(self, *, t: float | None = None, fade_time_s: float = 0.0) -> None:
        """Remove the pusher's condition on the hub (final pole release); rebuilds the solver.

        With ``fade_time_s > 0`` the hub is let go gradually from time ``t``
        on: the condition's reaction (force and moment, from the static
        residual of the current state) is applied on the freed hub as a load
        that fades out over ``fade_time_s``
        (:class:`~contour_fenicsx.deploy.grip.ReactionRelease`). The contact
        history (tangential tractions) is carried over.
        """
        if not self.hub_held:
            return
        if fade_time_s > 0 and t is None:
            raise InputError("release_hub: a gradual release (fade_time_s > 0) needs its start time t")
        own = self.hub_vertices[self.hub_vertices < self.beam.owned_vertices]
        ld = self.beam.translation_dofs()[own]
        dofs = np.concatenate([ld, ld + 3], axis=1)
        reaction = self.static_residual_beam()[dofs] if fade_time_s > 0 else None
        if self.grip is not None:
            self.grip.release_all()
        self.beam.clear_conditions()
        self.hub_held = False
        if fade_time_s > 0:
            assert reaction is not None and t is not None
            self.releases.append(ReactionRelease(self.beam, dofs=dofs, reaction=reaction, fade_time_s=fade_time_s))
            self.releases[-1].start(t)
        self._rebuild_solver()

    def fade_out_reactions(self, vertices: np.ndarray, reaction: np.ndarray, *, t: float,
                           fade_time_s: float) -> None:
        """Apply a removed condition's reaction as a load fading out from ``t`` over ``fade_time_s``.

        ``reaction`` ``(n, 3)`` acts on the translations of the owned local
        ``vertices`` (e.g. the reaction of the crimp's prescribed
        centrelines). Rebuilds the solver.
        """
        vertices = np.asarray(vertices, dtype=np.int64)
        if np.any(vertices >= self.beam.owned_vertices) or np.any(self._hub_mask[vertices] & self.hub_held):
            raise InputError("fade_out_reactions: owned vertices only, and not the held hub")
        r = ReactionRelease(self.beam, dofs=self.beam.translation_dofs()[vertices], reaction=reaction,
                            fade_time_s=fade_time_s)
        r.start(t)
        self.releases.append(r)
        self._rebuild_solver()

    def _rebuild_solver(self) -> None:
        """A new Newton solver for a new set of conditions or contributions (the contact history is kept)."""
        snap = self.contact.snapshot()
        self.solver.destroy()
        self._trans_local = None
        self._cap_dofs = None
        self.solver = self._make_solver()  # re-attaches the contact (new Dirichlet set)
        self.contact.restore(snap)

    # --------------------------------------------------------------- Steppable
    def snapshot(self) -> dict:
        """The committed state of every part."""
        return {"beam": self.beam.snapshot(), "wall": None if self.wall is None else self.wall.snapshot(),
                "contact": self.contact.snapshot(), "wall_active": self.wall_active.copy(),
                "increment": self._last_increment,
                "grip": None if self.grip is None else self.grip.snapshot(),
                "releases": [r.snapshot() for r in self.releases]}

    def checkpoint_data(self) -> tuple[dict[str, np.ndarray], dict]:
        """:func:`~contour_fenicsx.deploy.system_state.checkpoint_data` of this system (collective)."""
        return system_state.checkpoint_data(self)

    def restore_checkpoint_data(self, data: StateArrays, scalars: dict) -> None:
        """:func:`~contour_fenicsx.deploy.system_state.restore_checkpoint_data` into this system (collective)."""
        system_state.restore_checkpoint_data(self, data, scalars)

    def restore(self, snap: dict) -> None:
        """Return to a :meth:`snapshot`."""
        self.beam.restore(snap["beam"])
        if self.wall is not None:
            self.wall.restore(snap["wall"])
        self.contact.restore(snap["contact"])
        self._last_increment = snap["increment"]
        if self.grip is not None and snap.get("grip") is not None:
            self.grip.restore(snap["grip"])
        for r, rs in zip(self.releases, snap.get("releases", [])):
            r.restore(rs)
        if not np.array_equal(self.wall_active, snap["wall_active"]):
            self.wall_active[:] = snap["wall_active"]
            self._apply_wall_exclusions()

    def prepare(self, t: float, dt: float) -> None:
        """Prescribed values at ``t`` (hub, catheter, time step)."""
        self.beam.prepare(t, dt)
        if self.wall is not None:
            self.wall.set_time_step(dt)
        radius, tip = self.catheter_path(t)
        self.catheter.set_state(radius_mm=float(radius), tip_mm=float(tip))
        if self.grip is not None:
            c = self.catheter
            self.grip.set_time(t, tip_mm=float(tip), axis_point=c.axis_point, axis_direction=c.axis_direction)
        for r in self.releases:
            r.set_time(t)

    @property
    def last_increment(self) -> dict | None:
        """The last accepted step's increment, which :meth:`predict` extrapolates (``None`` before the first).

        Keys: ``dt``; ``u`` and ``theta``, ``(n_nodes, 3)`` translations and
        rotation increments of the beam; ``wall``, the wall unknown's, with a wall.
        Settable (e.g. to predict from a given increment).
        """
        return self._last_increment

    @last_increment.setter
    def last_increment(self, inc: dict | None) -> None:
        self._last_increment = inc

    def predict(self, dt: float, *, t: float | None = None) -> None:
        """Initial guess of Newton: the last committed increment, scaled to ``dt``.

        Translations, rotation increments and the wall unknown are
        extrapolated linearly from the last accepted step (a consistent pair
        of displacement and rotation increments). For smooth motions
        (crimping, retraction, sliding) this removes most of the first
        residual; before the first step nothing is predicted. With
        :attr:`rigid_prediction` (the approach, a rigid translation of device
        and catheter) the hub's prescribed increment from ``t - dt`` to ``t``
        replaces the hub's part of the last increment: every wire vertex moves
        by it plus the last increment's deformation relative to the hub,
        scaled to ``dt`` (before the first step, the rigid translation alone).

        Why the deformation is kept: starting from the committed shape
        (``u = u_n``), the Newmark-consistent strain rates are about
        ``-Gamma_dot_n``, the committed rates reversed, and the
        stiffness-proportional damping (``beta_s``) turns that into a force
        jump of twice its committed value. The crimped device still creeps
        with that damping when the anatomy stages start, and its steps begin
        far closer to balance with the deformation kept than from the
        committed shape or the rigid translation alone (docs/deploy.md).

        The extrapolation factor ``dt / dt_last`` is capped at
        :data:`MAX_EXTRAPOLATION`: within a stage steps grow by at most 1.5
        per step, but the first step of a stage can be hundreds of times
        longer than the last one of the stage before (a short last step that
        ends the stage at its time), and an uncapped extrapolation then starts
        the next stage far from balance.
        """
        b = self.beam
        w = b.w.x.array.reshape(-1, 6)
        un = b.u_n.x.array.reshape(-1, 6)[:, :3]
        inc = self._last_increment
        rigid = self.rigid_prediction and t is not None
        if inc is None:
            if rigid:
                assert t is not None
                w[:, :3] = un + self._hub_increment(t - dt, t)
                w[:, 3:] = 0.0
                if self.wall is not None:
                    self.wall.U.x.array[:] = self.wall.U_n.x.array
            return
        ratio = min(dt / inc["dt"], MAX_EXTRAPOLATION)
        wall_ratio = 0.0 if self._wall_frozen else ratio  # a frozen wall stays exactly where it is
        shift = np.zeros(3)
        if rigid:  # the hub's increment now, in place of its scaled part of the last increment
            assert t is not None
            t_n = t - dt
            shift = self._hub_increment(t_n, t) - ratio * self._hub_increment(t_n - inc["dt"], t_n)
        w[:, :3] = un + shift[None, :] + ratio * inc["u"]
        w[:, 3:] = ratio * inc["theta"]
        if self.wall is not None:
            self.wall.U.x.array[:] = self.wall.U_n.x.array + wall_ratio * inc["wall"]

    def _hub_increment(self, t0: float, t1: float) -> np.ndarray:
        """The hub's prescribed displacement from ``t0`` to ``t1`` (mm)."""
        return np.asarray(self.hub_path(t1), float) - np.asarray(self.hub_path(t0), float)

    def _store_increment(self, dt: float) -> None:
        b = self.beam
        w = b.w.x.array.reshape(-1, 6)
        inc = {"dt": float(dt), "u": w[:, :3] - b.u_n.x.array.reshape(-1, 6)[:, :3], "theta": w[:, 3:].copy()}
        if self.wall is not None:
            inc["wall"] = self.wall.U.x.array - self.wall.U_n.x.array
        self._last_increment = inc

    def step(self, t: float, dt: float) -> SolveReport:
        """Solve the state at ``t`` from the committed state at ``t - dt``.

        With :attr:`freeze_idle_wall`, a wall at rest (:data:`WALL_REST_TOL`)
        that no wire touches at the committed state is frozen for the step
        (:meth:`~contour_fenicsx.solvers.NonlinearSolver.freeze`): it keeps its
        state and its block drops out of the factorization. If a wire touches
        it at the last iterate (converged or not), the step is solved again
        with the wall. A converged frozen step is therefore a solution of the
        coupled system: the wall's residual is its residual at rest (zero, up
        to the rest tolerance), with no contact force on it.
        """
        freeze = self._wall_idle()
        if not freeze:
            return self._step(t, dt, frozen=False)
        committed = self.snapshot()
        report = self._step(t, dt, frozen=True)
        self.wall_frozen_steps += 1
        if self.contact.active_points(WIRE_WALL) > 0:
            self.wall_thaws += 1
            self.restore(committed)
            report = self._step(t, dt, frozen=False)
        return report

    def _wall_idle(self) -> bool:
        """Whether the wall may be frozen for the next step: at rest, and not touched at the committed state."""
        if not self.freeze_idle_wall:
            return False
        inc = self._last_increment
        moved = math.inf if inc is None else float(np.abs(inc["wall"]).max(initial=0.0))
        if self.comm.allreduce(moved, op=MPI.MAX) > WALL_REST_TOL:
            return False
        touched = (self.last_state.summary["pairs"].get(WIRE_WALL, {}).get("active_points", 0)
                   if self.last_state is not None else self.contact.active_points(WIRE_WALL))
        return touched == 0

    def _step(self, t: float, dt: float, *, frozen: bool) -> SolveReport:
        self._wall_frozen = frozen
        self.solver.freeze((1,) if frozen else ())
        self.prepare(t, dt)
        if self.use_predictor:
            self.predict(dt, t=t)
        tic = time.perf_counter()
        c0 = self._contact_time()
        report = self.solver.solve()
        self.timers["solve_s"] += time.perf_counter() - tic
        self.timers["linear_s"] += report.time_linear_s
        dc = self._contact_time() - c0
        self.timers["contact_s"] += dc
        self.timers["assembly_s"] += report.time_residual_s + report.time_jacobian_s - dc
        self.newton_iterations += report.iterations
        self._last_report = report
        return report

    def _contact_time(self) -> float:
        s = self.contact.stats
        return s["time_gather_s"] + s["time_search_s"] + s["time_eval_s"] + s["time_assembly_s"]

    def check(self, report: SolveReport) -> str | None:
        """Reject non-finite states, too large rotation increments or penetrations."""
        reason = self.beam.check(report)
        if reason is None and self.wall is not None:
            reason = self.wall.check(report)
        if reason is not None:
            return reason
        state = self.contact.state()
        pen = float(state.summary["max_penetration_mm"])
        if pen > self.max_penetration_mm:
            worst = max(state.summary["pairs"].items(), key=lambda kv: kv[1]["max_penetration_mm"])[0]
            reason = f"penetration {pen:.3g} mm ({worst}) > {self.max_penetration_mm:.3g} mm"
            before = None
            if self.last_state is not None:
                before = self.last_state.summary["pairs"].get(worst, {}).get("max_penetration_mm")
            if before is not None and before > 0.95 * self.max_penetration_mm:
                # no smaller step helps: the committed state is already there and the load keeps pressing
                reason += (f"; the committed state was already {before:.3g} mm deep: the contact load exceeds what "
                           f"the {worst} penalty holds within the bound (raise its penalty scale, e.g. "
                           f"wire_wire_penalty_scale, or max_penetration_wire_radii)")
            return reason
        return None

    def commit(self, t: float, dt: float) -> None:
        """Accept the step: histories of the beam, wall and contact; new wire-wall activations."""
        tic = time.perf_counter()
        self._store_increment(dt)
        self.beam.commit(t, dt)
        if self.wall is not None:
            self.wall.commit(t, dt)
        self.last_state = self.contact.commit()
        if self.wall_activation:
            self.update_wall_activation()
        self.timers["commit_s"] += time.perf_counter() - tic

    # ----------------------------------------------------- wire-wall activation
    def inside_catheter(self, points: np.ndarray) -> np.ndarray:
        """Points shielded by the catheter: proximal of the tip and within the tube's outer radius."""
        c = self.catheter
        w = np.asarray(points, dtype=float) - c.axis_point
        z = w @ c.axis_direction
        rho = np.linalg.norm(w - z[:, None] * c.axis_direction, axis=1)
        return (z <= c.tip_mm) & (rho < c.radius_mm + 0.5 * c.wall_thickness_mm)

    def update_wall_activation(self) -> bool:
        """Switch wire-wall contact on for points that left the catheter on the lumen side (collective).

        A wire point becomes active the first time it is outside the
        catheter and either farther than 1 mm from the wall or on its lumen
        side with a positive gap; it stays active. Points that left the
        catheter on the wrong side of the wall stay inactive until they enter
        the lumen. Returns whether the set changed.
        """
        x = self.beam.vertex_positions()
        cand = ~self.wall_active & ~self._hub_mask & ~self.inside_catheter(x)
        idx = np.flatnonzero(cand)
        changed_local = False
        if len(idx):
            wall = self.walls[0]
            d, _, _ = self.contact.wall_distance(wall, x[idx], max_distance_mm=1.0)
            lumen_side = -self.wall.outward_sign * d  # > 0 in the lumen
            gap = self.wire_radius_mm + 0.5 * wall.thickness_mm
            ok = ~np.isfinite(d) | (lumen_side > gap)
            if ok.any():
                self.wall_active[idx[ok]] = True
                changed_local = True
        changed = self.comm.allreduce(changed_local, op=MPI.LOR)
        if changed:
            self._apply_wall_exclusions()
        return changed

    def _apply_wall_exclusions(self) -> None:
        if self.wall is None:
            return
        excluded = np.flatnonzero(~self.wall_active).astype(np.int32)
        self.contact.set_excluded_vertices(self.wires, WIRE_WALL, excluded)

    # ---------------------------------------------------------------- queries
    def hub_position(self) -> np.ndarray:
        """Current hub position (mm), on every rank."""
        x = self.beam.vertex_positions()
        owned = self.hub_vertices[self.hub_vertices < self.beam.owned_vertices]
        local = x[owned[0]] if len(owned) else None
        vals = [v for v in self.comm.allgather(local) if v is not None]
        return np.asarray(vals[0], dtype=float)

    def kinetic_energy(self) -> float:
        """Kinetic energy of the device and the wall (N mm = mJ) at the mean velocities of the last step.

        The mean velocity of a step is its increment over its length. The
        Newmark velocity of an implicit step is not a measure of rest: with
        steps far longer than the wires' periods it alternates in sign from
        step to step and decays only by ``rho_inf`` (0.9) per step. Before the
        first step: the committed (Newmark) velocities.
        """
        inc = self._last_increment
        if inc is None:
            e = self.beam.kinetic_energy()
            if self.wall is not None:
                e += self.wall.kinetic_energy()
            return e
        e = self.beam.kinetic_energy(translation_velocity=inc["u"] / inc["dt"])
        if self.wall is not None:
            e += self.wall.kinetic_energy(velocity=self.wall.displacement_values(inc["wall"]) / inc["dt"])
        return e

    def equilibrium_residual(self) -> float:
        """2-norm of the *static* residual at the current state (N and N mm, collective).

        Beam and wall internal forces (no inertia, no damping), minus contact
        forces, the catheter's grip and the fading reaction loads, on every dof that is not prescribed:
        zero at a state of rest. This, not the last Newton residual of a
        dynamic step, is what the equilibrium check of a finished deployment
        uses.
        """
        rb, rw = self.static_residual_rows()
        total = float(np.sum(rb ** 2)) + (float(np.sum(rw ** 2)) if rw is not None else 0.0)
        return math.sqrt(self.comm.allreduce(total, op=MPI.SUM))

    def static_residual_rows(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The rows of :meth:`equilibrium_residual`: this rank's owned beam and wall rows, prescribed ones zeroed.

        Collective. The wall's are ``None`` without a wall.
        """
        f = self.contact.nodal_forces()  # force on each contact node, N
        rb = self.static_residual_beam(nodal_forces=f)
        rb[self.solver.bc_mask[0][: len(rb)]] = 0.0
        if self.wall is None:
            return rb, None
        rw = self.wall.static_residual_array()
        body = self.walls[0]
        gidw = self.contact.body_node_ids(body)
        ndw = body.node_dofs
        ownw = np.flatnonzero(ndw[:, 0] < len(rw))
        np.subtract.at(rw, ndw[ownw].ravel(), f[gidw[ownw]].ravel())
        rw[self.solver.bc_mask[1][: len(rw)]] = 0.0
        return rb, rw

    def equilibrium(self, criterion: EquilibriumCriterion, *, history: Sequence[Mapping[str, Any]]) -> EquilibriumCheck:
        """The equilibrium criterion at the current state (collective; :mod:`~contour_fenicsx.deploy.equilibrium`).

        Loads: :meth:`static_residual_rows` at the owned wire nodes and wall
        vertices; ``EI`` the smaller of the section's two, ``l`` the median wire
        segment; ``history``: the run's rows (for the pole drift).
        """
        rb, rw = self.static_residual_rows()
        r = rb.reshape(-1, 6)
        free = ~self.solver.bc_mask[0][: len(rb)].reshape(-1, 6)[:, :3].all(axis=1)
        td = self.wall.translation_dofs() if self.wall is not None else None
        wall_forces = None if rw is None or td is None else rw[td[(td[:, 0] >= 0) & (td.max(axis=1) < len(rw))]]
        f_wall = float(self.contact.state().summary["pairs"].get(WIRE_WALL, {}).get("normal_force_N", 0.0))
        section = self.beam.section
        return equilibrium_check(r[:, :3], r[:, 3:], free=free, wall_forces=wall_forces,
                                 EI_Nmm2=min(section.EI2_Nmm2, section.EI3_Nmm2),
                                 element_length_mm=float(np.median(self.contact.seg_len0)),
                                 wire_radius_mm=self.wire_radius_mm, wall_contact_force_N=f_wall,
                                 kinetic_energy_mJ=self.kinetic_energy(), history=history, criterion=criterion,
                                 comm=self.comm)

    def static_residual_beam(self, *, nodal_forces: np.ndarray | None = None) -> np.ndarray:
        """The beam's rows of the static residual (local dofs, nothing masked; collective).

        Internal forces minus contact, plus the catheter's grip, the pole
        tie and the fading reaction loads. ``nodal_forces``: the contact's
        :meth:`~contour_fenicsx.contact.ContactContribution.nodal_forces` if
        already at hand.
        """
        beam = self.beam
        f = self.contact.nodal_forces() if nodal_forces is None else nodal_forces
        own_b = beam.n_nodes_owned
        gid = self.contact.body_node_ids(self.wires)
        nd = self.wires.node_dofs
        rb = beam.residual_array("static").reshape(-1).copy()
        own = np.flatnonzero(nd[:, 0] < 6 * own_b)
        np.subtract.at(rb, nd[own].ravel(), f[gid[own]].ravel())
        if self.grip is not None:
            idx, spring = self.grip.spring_forces()
            np.add.at(rb, beam.translation_dofs()[idx].ravel(), spring.ravel())
        for rel in self.releases:
            np.add.at(rb, rel.dofs.ravel(), rel.load().ravel())
        if self.pole_tie is not None:
            np.add.at(rb, *self.pole_tie.beam_rows())
        return rb

    def owned_vertices_except_hub(self) -> np.ndarray:
        """Local indices of the owned beam vertices other than the hub."""
        return np.flatnonzero(~self._hub_mask[: self.beam.owned_vertices])

    def info(self, rec: Any) -> StepInfo:
        """History values of the last committed step (collective)."""
        st = self.last_state if self.last_state is not None else self.contact.state()
        s = st.summary
        pairs = {k: int(v["active_points"]) for k, v in s["pairs"].items()}
        area = float(sum(s["wall_contact_area_mm2"].values())) if s["wall_contact_area_mm2"] else 0.0
        fwall = float(s["pairs"].get(WIRE_WALL, {}).get("normal_force_N", 0.0))
        return StepInfo(t=rec.t, dt=rec.dt, iterations=rec.iterations, residual_N=rec.residual,
                        contact_area_mm2=area, active_pairs=int(sum(pairs.values())), active_by_type=pairs,
                        max_penetration_mm=float(s["max_penetration_mm"]), kinetic_energy_mJ=self.kinetic_energy(),
                        wall_contact_force_N=fwall, hub_position=self.hub_position())

    def destroy(self) -> None:
        """Free the PETSc objects of the solver."""
        self.solver.destroy()


def pair_update_limits(dx: np.ndarray, pair_keys: np.ndarray, obstacle_nodes: np.ndarray, *,
                       positions: np.ndarray | None = None, obstacle_normals: np.ndarray | None = None) -> np.ndarray:
    """The three translations a ``"pairs"`` or ``"closing"`` cap bounds, for one Newton update (this rank's pairs).

    Args:
        dx: ``(n_nodes, 3)`` the update's translation of every contact node (mm).
        pair_keys: Candidate node pairs as keys ``i * n_nodes + j``.
        obstacle_nodes: Nodes touching a rigid obstacle (the catheter).
        positions: ``(n_nodes, 3)`` the nodes' current positions: then only the *closing* of each pair counts
            (the relative translation along the line joining its nodes, towards each other; sliding and
            separating are free); ``None``: the whole relative translation.
        obstacle_normals: ``(len(obstacle_nodes), 3)`` the obstacle's normals there (towards the free side):
            then only an obstacle node's translation towards the obstacle counts; ``None``: all of it.

    Returns:
        ``[largest relative translation (or closing) within a pair, largest translation of an obstacle node,
        largest translation of any node]`` (mm).
    """
    n = len(dx)
    moved = np.linalg.norm(dx, axis=1)
    i, j = pair_keys // n, pair_keys % n
    rel = dx[i] - dx[j]
    if positions is None:
        worst = np.linalg.norm(rel, axis=1).max(initial=0.0)
    else:
        e = positions[i] - positions[j]
        d = np.linalg.norm(e, axis=1)
        ok = d > 0
        closing = -np.einsum("ij,ij->i", e[ok], rel[ok]) / d[ok]
        worst = max(0.0, float(closing.max(initial=0.0)))
    if obstacle_normals is None:
        on_obstacle = moved[obstacle_nodes].max(initial=0.0)
    else:
        toward = -np.einsum("ij,ij->i", obstacle_normals, dx[obstacle_nodes])
        on_obstacle = max(0.0, float(toward.max(initial=0.0)))
    return np.array([worst, on_obstacle, moved.max(initial=0.0)])


def pair_update_factor(limits: np.ndarray, *, cap_mm: float, free_cap_mm: float) -> float:
    """The factor (at most 1) that keeps :func:`pair_update_limits`'s three values below ``cap, cap, free_cap``."""
    f = 1.0
    for v, limit in zip(limits, (cap_mm, cap_mm, free_cap_mm)):
        if v > limit:
            f = min(f, limit / v)
    return f


def finite_or_nan(v: float) -> float:
    """``v`` if finite, else NaN (for JSON-friendly history values)."""
    return float(v) if math.isfinite(v) else float("nan")
