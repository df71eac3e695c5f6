"""Loads and boundary conditions of :class:`~contour_fenicsx.beam.BeamModel`.

Point forces and moments (spatially fixed or following the section),
distributed forces and gravity, each times an amplitude of the load factor
or time; clamps and prescribed motions of vertices, turned into dolfinx
Dirichlet conditions on the rotation *increment* (the total rotation is
prescribed, the increment since the last commit is what is solved for).
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import dolfinx
import numpy as np
from mpi4py import MPI

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.core import (
    Amplitude,
    BeamCore,
    TimeFunction,
    VertexSelection,
    _Condition,
    _DistributedLoad,
    _PointLoad,
    ramp,
)
from contour_fenicsx.errors import InputError


def _as_time_function(value: Any, name: str, n_out: int) -> TimeFunction | None:
    """``value``: array, ``f(t)`` or ``f(t, X)``; returns ``g(t, X) -> (len(X), n_out)``."""
    if value is None:
        return None
    if callable(value):
        try:
            n_args = len(inspect.signature(value).parameters)
        except (TypeError, ValueError):
            n_args = 1
        if n_args >= 2:
            return lambda t, X: np.broadcast_to(np.asarray(value(t, X), dtype=float), (len(X), n_out))
        return lambda t, X: np.broadcast_to(np.asarray(value(t), dtype=float), (len(X), n_out))
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_out,):
        raise InputError(f"{name} must have {n_out} components or be a function of t, got shape {arr.shape}")
    return lambda t, X: np.broadcast_to(arr, (len(X), n_out))


class BeamLoading(BeamCore):
    """Loads and conditions of a beam model (a layer of :class:`~contour_fenicsx.beam.BeamModel`)."""

    # ----------------------------------------------------------- conditions
    def clamp(self, where: VertexSelection) -> None:
        """Hold the selected vertices at their reference position and orientation."""
        self._add_condition(where, (0, 1, 2, 3, 4, 5), np.zeros(3), np.zeros(3), "clamp")

    def prescribe(
        self,
        where: VertexSelection,
        *,
        displacement=None,
        rotation=None,
        components: Sequence[int] | None = None,
    ) -> None:
        """Prescribe the motion of vertices (time/load-factor dependent).

        Args:
            where: Vertex tag, marker or local vertex indices.
            displacement: Total displacement: a 3-vector, ``f(t) -> (3,)`` or
                ``f(t, X) -> (n, 3)`` with ``X`` the reference positions of
                the vertices (a rigid hub path, for example).
            rotation: Total rotation vector relative to the reference
                (``exp(skew(psi))``): a 3-vector, ``f(t)`` or ``f(t, X)``;
                any magnitude (the increment per step is what is solved for).
            components: Which of ``(u_x, u_y, u_z, rot_x, rot_y, rot_z)``
                (0..5) are held; default: all components of the given fields.
        """
        if displacement is None and rotation is None:
            raise InputError("prescribe: give displacement= and/or rotation=")
        comps = []
        if displacement is not None:
            comps += [0, 1, 2]
        if rotation is not None:
            comps += [3, 4, 5]
        if components is not None:
            components = tuple(int(i) for i in components)
            if not set(components) <= set(comps):
                raise InputError(f"prescribe: components {components} need the matching displacement/rotation")
            comps = list(components)
        self._add_condition(where, tuple(comps), displacement, rotation, "prescribe")

    def clear_conditions(self) -> None:
        """Remove every clamp and prescribed motion (e.g. releasing a held hub).

        The Dirichlet conditions are rebuilt at the next :attr:`bcs` access;
        solvers built from the old :attr:`bcs` must be rebuilt by the caller.
        """
        self._conditions.clear()
        self._invalidate()

    def _add_condition(self, where, comps, displacement, rotation, what) -> None:
        verts = self.vertices(where, what=what)
        cond = _Condition(
            vertices=verts, nodes=self._vertex_node[verts], components=tuple(comps),
            displacement=_as_time_function(displacement, "displacement", 3),
            rotation=_as_time_function(rotation, "rotation", 3),
        )
        self._conditions.append(cond)
        self._invalidate()

    def _build_bcs(self) -> list[dolfinx.fem.DirichletBC]:
        bcs = []
        self._bc_parts = []
        for i in range(6):
            Vi, _ = self.V.sub(i).collapse()
            g = dolfinx.fem.Function(Vi)
            dofs_V, dofs_Vi = [], []
            for ci, cond in enumerate(self._conditions):
                if i not in cond.components:
                    continue
                d = dolfinx.fem.locate_dofs_topological((self.V.sub(i), Vi), 0, cond.vertices)
                dofs_V.append(d[0])
                dofs_Vi.append(d[1])
                self._bc_parts.append((i, ci, g, d[0], d[1]))
            if not dofs_V:
                continue
            dV = np.concatenate(dofs_V)
            dVi = np.concatenate(dofs_Vi)
            bcs.append(dolfinx.fem.dirichletbc(g, [dV, dVi], self.V.sub(i)))  # type: ignore[arg-type]  # (V, Vi) dof pair
        return bcs

    def _update_bc_values(self, t: float) -> None:
        for i, ci, g, dV, dVi in self._bc_parts:
            cond = self._conditions[ci]
            nodes = dV // 6
            X = self.X_nodes[nodes]
            if i < 3:
                vals = np.zeros((len(nodes), 3)) if cond.displacement is None else cond.displacement(t, X)
                g.x.array[dVi] = vals[:, i]
            else:
                if cond.rotation is None:
                    inc = np.zeros((len(nodes), 3))
                else:
                    target = _so3.expm(cond.rotation(t, X))
                    inc = _so3.logm(target @ np.swapaxes(self.Q_nodes[nodes], 1, 2))
                g.x.array[dVi] = inc[:, i - 3]

    @property
    def bcs(self) -> list:
        """Dirichlet conditions (dolfinx) of the current condition set."""
        if self._bcs is None:
            self._bcs = self._build_bcs()
        return self._bcs

    # ----------------------------------------------------------------- loads
    def add_point_force(self, where: VertexSelection, force: Sequence[float], *, follower: bool = False,
                        amplitude: Amplitude = ramp) -> None:
        """Nodal force (N) at each selected vertex, times ``amplitude(t)``.

        ``follower=True``: the force turns with the section (its value is the
        direction at the reference state).
        """
        self._add_point_load(where, np.r_[np.asarray(force, dtype=float).reshape(3), np.zeros(3)], follower,
                             amplitude, "point force")

    def add_point_moment(self, where: VertexSelection, moment: Sequence[float], *, follower: bool = False,
                         amplitude: Amplitude = ramp) -> None:
        """Nodal moment (N mm), spatially fixed or (``follower=True``) turning with the section."""
        self._add_point_load(where, np.r_[np.zeros(3), np.asarray(moment, dtype=float).reshape(3)], follower,
                             amplitude, "point moment")

    def _add_point_load(self, where, vec, follower, amplitude, what) -> None:
        if not np.all(np.isfinite(vec)):
            raise InputError(f"{what}: values must be finite, got {vec[:3] if what.endswith('force') else vec[3:]}")
        if not callable(amplitude):
            raise InputError(f"{what}: amplitude must be a function of t")
        verts = self.vertices(where, what=what)
        self._point_loads.append(_PointLoad(self._vertex_node[verts], vec, bool(follower), amplitude))
        self._invalidate()

    def add_distributed_force(self, force: Sequence[float], *, cell_tag: int | None = None,
                              amplitude: Amplitude = ramp) -> None:
        """Force per unit reference length (N/mm) on all cells or on a cell tag."""
        f = np.asarray(force, dtype=float).reshape(3)
        if not np.all(np.isfinite(f)):
            raise InputError("distributed force must be finite")
        n_cells = self.mesh.topology.index_map(1).size_local + self.mesh.topology.index_map(1).num_ghosts
        if cell_tag is None:
            cells = np.arange(n_cells, dtype=np.int32)
        else:
            if self.cell_tags is None:
                raise InputError(f"distributed force: cell tag {cell_tag} given but the model has no cell_tags")
            cells = self.cell_tags.find(int(cell_tag))
            if self.comm.allreduce(len(cells), op=MPI.SUM) == 0:
                present = sorted(set().union(*self.comm.allgather(set(np.unique(self.cell_tags.values).tolist()))))
                raise InputError(f"distributed force: cell tag {cell_tag} does not exist; tags present: {present}")
        self._distributed.append(_DistributedLoad(cells, f, amplitude))

    def add_gravity(self, g_mm_s2: Sequence[float] = (0.0, 0.0, -9810.0), *, amplitude: Amplitude = ramp) -> None:
        """Weight ``rhoA g`` per unit length (needs a section with density)."""
        if self.section.rhoA_tonne_per_mm <= 0:
            raise InputError("gravity needs a section with positive mass per length")
        self.add_distributed_force(self.section.rhoA_tonne_per_mm * np.asarray(g_mm_s2, dtype=float),
                                   amplitude=amplitude)

    def _update_loads(self, t: float) -> None:
        pf = self._p_fixed.x.array.reshape(-1, 6)
        pl = self._p_follow.x.array.reshape(-1, 6)
        pf[:] = 0.0
        pl[:] = 0.0
        for ld in self._point_loads:
            a = float(ld.amplitude(t))
            if ld.follower:
                Q = self.Q_nodes[ld.nodes]
                pl[ld.nodes, :3] += a * (Q @ ld.vector[:3])
                pl[ld.nodes, 3:] += a * (Q @ ld.vector[3:])
            else:
                pf[ld.nodes] += a * ld.vector
        q = self._q.x.array.reshape(-1, 3)
        q[:] = 0.0
        dm = np.asarray(self._q_space.dofmap.list)
        for dl in self._distributed:
            q[dm[dl.cells, 0]] += float(dl.amplitude(t)) * dl.force

    def _load_vertex_tags(self) -> dolfinx.mesh.MeshTags:
        verts = set()
        node_to_vertex = np.full(self.n_nodes, -1, dtype=np.int64)
        node_to_vertex[self._vertex_node] = np.arange(self.n_vertices)
        for ld in self._point_loads:
            verts.update(node_to_vertex[ld.nodes].tolist())
        v = np.array(sorted(verts), dtype=np.int32)
        return dolfinx.mesh.meshtags(self.mesh, 0, v, np.ones(len(v), dtype=np.int32))
