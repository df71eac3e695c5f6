"""The catheter's grip on the crimped part of the device: stiff springs to the crimped positions.

Inside the microcatheter the crimped wires are packed side by side on their
cylinders (:mod:`contour_fenicsx.meshes.braid_crimp`). Resolving that packing
with wire-wire and wire-catheter contact at every step of the sheath
retraction is what made the implicit release crawl (docs/deploy.md: Newton
cycles between contact states of the nearly parallel packed wires, steps of
a few micrometres of tip travel). While the hub is held, the crimped part does not
move relative to the hub, so :class:`CatheterGrip` holds it there instead:
every wire vertex deeper inside the catheter than a release ramp is tied by a
stiff spring to its crimped position (translated with the hub's prescribed
displacement); contact stays on for them (switching it off for the held
vertices and on again at the ramp made the first residual of a step jump at
any step size, so it is not done). Over the last
``ramp_mm`` before the catheter tip the
spring stiffness falls smoothly to zero (a cubic, C1 smoothstep in the distance from
the tip), so that vertices leave the grip continuously as the tip retracts
over them and then bloom against the catheter tip, each other and the wall
by contact. A documented simplification: the sheath's friction on the
crimped part, and any sliding of the crimped wires inside it, are not
modelled.

The class is a :class:`~contour_fenicsx.solvers.nonlinear.Contribution` of
the coupled Newton system (residual ``k_i (x_i - x_i^hold)`` on the
translation rows of held vertices, tangent ``k_i I``, all on the diagonal,
which the finite element pattern already holds).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.contact._petsc import insert_blocks
from contour_fenicsx.errors import InputError


def cubic_smoothstep(s: np.ndarray) -> np.ndarray:
    """The cubic (C1) smoothstep ``3 s^2 - 2 s^3`` on ``[0, 1]`` (clipped): 0 at 0, 1 at 1, zero slope at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


class CatheterGrip:
    """Springs holding the beam's vertices at their crimped positions until the catheter tip passes them.

    Args:
        beam: The wire model.
        stiffness_N_per_mm: Spring stiffness of a fully held vertex.
        ramp_mm: Length before the catheter tip over which the stiffness
            falls to zero.
        hub_displacement: ``t -> (3,)`` displacement of the hub since the
            grip was set; the held positions move with it.
        exclude: Local vertices never held (the hub, which has its own
            condition).
    """

    pattern_version = 0
    adds_entries = True

    def __init__(self, beam: Any, *, stiffness_N_per_mm: float, ramp_mm: float,
                 hub_displacement: Callable[[float], np.ndarray], exclude: np.ndarray | None = None) -> None:
        if not (np.isfinite(stiffness_N_per_mm) and stiffness_N_per_mm > 0):
            raise InputError(f"grip stiffness must be a positive number of N/mm, got {stiffness_N_per_mm!r}")
        if not (np.isfinite(ramp_mm) and ramp_mm > 0):
            raise InputError(f"grip ramp must be a positive length in mm, got {ramp_mm!r}")
        self.beam = beam
        self.comm = beam.comm
        self.k = float(stiffness_N_per_mm)
        self.ramp_mm = float(ramp_mm)
        self.hub_displacement = hub_displacement
        n = beam.n_vertices
        self._never = np.zeros(n, dtype=bool)
        if exclude is not None:
            self._never[np.asarray(exclude, dtype=np.int64)] = True
        self.active = False
        self.x_hold0 = np.zeros((n, 3))
        self.u_hub0 = np.zeros(3)
        self.weight = np.zeros(n)  # k_i / k per local vertex at the current time
        self._offset = np.zeros(3)
        self._dofs = np.zeros(0, dtype=np.int64)

    @property
    def offset(self) -> np.ndarray:
        """The hub's displacement since :meth:`hold` at the last :meth:`set_time` (mm): the held positions' shift."""
        return self._offset

    # ------------------------------------------------------------ Contribution
    def setup(self, solver: Any) -> None:
        """Global translation dofs of the owned vertices (Dirichlet dofs flagged -1)."""
        k = next((i for i, ui in enumerate(solver.u) if ui is self.beam.w), None)
        if k is None:
            raise InputError("CatheterGrip: the beam's unknown is not one of the solver's unknowns")
        own = self.beam.owned_vertices
        ld = self.beam.translation_dofs()[:own]
        gd = solver.layout.global_index[k][ld].astype(np.int64)
        gd[solver.bc_mask[k][ld]] = -1
        self._dofs = gd

    def prepare(self) -> None:
        """Nothing per iterate: the held positions depend on time only (:meth:`set_time`)."""

    def _held_owned(self) -> np.ndarray:
        own = self.beam.owned_vertices
        return np.flatnonzero(self.weight[:own] > 0)

    def spring_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices, forces)``: the owned held vertices and ``k_i (x_i - x_i^hold)`` on each, N.

        The residual contribution of the grip; empty when it is off.
        """
        if not self.active:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        idx = self._held_owned()
        x = self.beam.vertex_positions()[idx]
        return idx, (self.k * self.weight[idx])[:, None] * (x - (self.x_hold0[idx] + self._offset))

    def add_residual(self, b: PETSc.Vec) -> None:
        """The spring forces on the translation rows of the held vertices."""
        idx, r = self.spring_forces()
        if len(idx):
            d = self._dofs[idx].ravel()
            keep = d >= 0
            b.setValues(d[keep].astype(PETSc.IntType), r.ravel()[keep], addv=PETSc.InsertMode.ADD)  # type: ignore[arg-type]  # (stubs: the enums are int)
        b.assemble()

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """``k_i I`` on the diagonal blocks of the held vertices' translations."""
        if not self.active:
            return
        idx = self._held_owned()
        blocks = (self.k * self.weight[idx])[:, None, None] * np.eye(3)[None, :, :]
        insert_blocks(A, self._dofs[idx], blocks)

    def sparsity(self) -> None:
        """None: every entry is on the diagonal."""
        return None

    # ------------------------------------------------------------------- state
    def hold(self, t: float) -> None:
        """Hold every vertex (except the excluded ones) at its current position, from time ``t`` on."""
        self.x_hold0 = self.beam.vertex_positions().copy()
        self.u_hub0 = np.asarray(self.hub_displacement(t), dtype=float).copy()
        self.active = True

    def release_all(self) -> None:
        """Switch the grip off (the pole release)."""
        self.active = False
        self.weight[:] = 0.0

    def set_time(self, t: float, *, tip_mm: float, axis_point: np.ndarray, axis_direction: np.ndarray) -> None:
        """Held positions and stiffness weights at time ``t`` for a catheter tip at ``tip_mm``.

        A vertex whose held position lies ``s`` behind the tip (along the
        axis) has weight ``cubic_smoothstep(s / ramp_mm)``. Local: every rank does
        its own vertices.
        """
        if not self.active:
            return
        self._offset = np.asarray(self.hub_displacement(t), dtype=float) - self.u_hub0
        z = (self.x_hold0 + self._offset - np.asarray(axis_point)) @ np.asarray(axis_direction)
        self.weight = cubic_smoothstep((float(tip_mm) - z) / self.ramp_mm)
        self.weight[self._never] = 0.0

    def snapshot(self) -> dict:
        """The grip's state (for stage checkpoints)."""
        return {"active": self.active, "x_hold0": self.x_hold0.copy(), "u_hub0": self.u_hub0.copy(),
                "weight": self.weight.copy(), "offset": self._offset.copy()}

    def restore(self, snap: dict) -> None:
        """Return to a :meth:`snapshot`."""
        self.active = bool(snap["active"])
        self.x_hold0 = np.array(snap["x_hold0"], dtype=float)
        self.u_hub0 = np.array(snap["u_hub0"], dtype=float)
        self.weight = np.array(snap["weight"], dtype=float)
        self._offset = np.array(snap["offset"], dtype=float)

    def held_count(self) -> int:
        """Vertices with a non-zero grip, all ranks."""
        own = self.beam.owned_vertices
        return int(self.comm.allreduce(int(np.count_nonzero(self.weight[:own] > 0)), op=MPI.SUM))


class ReactionRelease:
    """A removed condition's reaction, applied as a load that fades out (the gradual release of a support).

    Removing a Dirichlet condition at once releases its whole reaction in
    one step; for the hub at the pole release Newton then failed at every
    step size. Instead, as a support is removed in an implicit finite element
    code, the condition's reaction ``R`` (from the static residual of the
    state it held) is applied to the freed dofs as an external load that
    fades out, ``w(t) R`` with ``w(t) = 1 - cubic_smoothstep((t - t_0) / T)``: the
    first step starts from the state the condition held, and the body takes
    the load over within ``T`` pseudo-seconds. After it the dofs are free and
    the load leaves no trace in the equilibrium. Used for the hub at the pole
    release (force and moment) and for the wires' prescribed centrelines at
    the end of the drive onto the crimped shape (translations).

    (Fading springs were tried first for the hub: on the 2 x 4 braid squeezed
    in the catheter the hub hardly moves along the axis, so a spring ``k
    w(t)`` kept the whole reaction until ``k w`` fell below that stiffness and
    released it in the last step of the fade, a jump.)

    Args:
        beam: The wire model.
        dofs: ``(n, k)`` local indices into ``beam.w.x.array`` of the freed
            dofs of ``n`` owned vertices (``k`` = 3: translations, 6: with the
            rotations).
        reaction: ``(n, k)`` the condition's reaction on them, as rows of the
            residual (N, N mm).
        fade_time_s: ``T``.
    """

    pattern_version = 0
    adds_entries = True

    def __init__(self, beam: Any, *, dofs: np.ndarray, reaction: np.ndarray, fade_time_s: float) -> None:
        if not (np.isfinite(fade_time_s) and fade_time_s > 0):
            raise InputError(f"ReactionRelease: fade_time_s must be a positive number of s, got {fade_time_s!r}")
        dofs = np.asarray(dofs, dtype=np.int64)
        reaction = np.asarray(reaction, dtype=float)
        if dofs.shape != reaction.shape or dofs.ndim != 2:
            raise InputError(f"ReactionRelease: dofs {dofs.shape} and reaction {reaction.shape} must be (n, k) alike")
        if not np.all(np.isfinite(reaction)):
            raise InputError("ReactionRelease: the reaction is not finite (the state before the release is broken)")
        self.beam = beam
        self.fade_time_s = float(fade_time_s)
        self.dofs = dofs
        self.reaction = reaction
        self.t0 = 0.0
        self.weight = 0.0
        self._gdofs = np.zeros(0, dtype=np.int64)

    def start(self, t0: float) -> None:
        """Apply the full reaction at ``t0``; it fades out from there."""
        self.t0 = float(t0)
        self.weight = 1.0

    def weight_at(self, t: float) -> float:
        """``w(t)``: 1 at the release, 0 from ``t0 + T`` on (C1)."""
        return float(1.0 - cubic_smoothstep(np.asarray((t - self.t0) / self.fade_time_s)))

    def set_time(self, t: float) -> None:
        """The load's weight at time ``t``."""
        self.weight = self.weight_at(t)

    def load(self) -> np.ndarray:
        """``(n, k)`` residual rows the fading load adds on the freed dofs: ``-w(t) R``."""
        return -self.weight * self.reaction

    # ------------------------------------------------------------ Contribution
    def setup(self, solver: Any) -> None:
        """Global indices of the freed dofs."""
        k = next((i for i, ui in enumerate(solver.u) if ui is self.beam.w), None)
        if k is None:
            raise InputError("ReactionRelease: the beam's unknown is not one of the solver's unknowns")
        if np.any(solver.bc_mask[k][self.dofs]):
            raise InputError("ReactionRelease: a freed dof still has a Dirichlet condition; clear it first")
        self._gdofs = solver.layout.global_index[k][self.dofs.ravel()].astype(np.int64)

    def prepare(self) -> None:
        """Nothing per iterate: the load depends on time only."""

    def add_residual(self, b: PETSc.Vec) -> None:
        """The fading load on the freed rows."""
        if len(self._gdofs) and self.weight > 0.0:
            rows, vals = self._gdofs.astype(PETSc.IntType), self.load().ravel()
            b.setValues(rows, vals, addv=PETSc.InsertMode.ADD)  # type: ignore[arg-type]  # (stubs: Sequence, not arrays; enums are int)
        b.assemble()

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """Nothing: a prescribed load has no tangent."""

    def sparsity(self) -> None:
        """None: no entries."""
        return None

    # ------------------------------------------------------------------- state
    def snapshot(self) -> dict:
        """The load's state (for step cuts and stage checkpoints)."""
        return {"t0": self.t0, "weight": self.weight, "reaction": self.reaction.copy(), "dofs": self.dofs.copy()}

    def restore(self, snap: dict) -> None:
        """Return to a :meth:`snapshot`."""
        self.t0 = float(snap["t0"])
        self.weight = float(snap["weight"])
        self.reaction = np.array(snap["reaction"], dtype=float)
        self.dofs = np.array(snap["dofs"], dtype=np.int64)
