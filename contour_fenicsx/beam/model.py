"""The wire model: a geometrically exact beam on a 1D mesh in 3D.

:class:`BeamModel` holds the unknown ``w = (u, dtheta)`` (one blocked
6-component Lagrange field: total centreline displacement and the spatial
rotation increment since the last committed step), the committed triads and
curvatures at the quadrature points, loads and boundary conditions, and
builds the residual/Jacobian forms of :mod:`contour_fenicsx.forms.beam` for
statics or Newmark dynamics. It implements the ``Steppable`` protocol of
:class:`~contour_fenicsx.solvers.AdaptiveStepper` (``snapshot``, ``restore``,
``step``, ``check``, ``commit``), so load and time stepping cut the step and
restore the state on failure.

Commit and reset. After a converged step, :meth:`BeamModel.commit` stores
``Lambda = R(dtheta) Lambda_n`` and ``K - K_0`` at the quadrature points (and
the nodal rotations used by follower loads and prescribed rotations), updates
velocities and accelerations in dynamics, and sets ``dtheta = 0``; ``u``
keeps the total displacement. Between commits ``dtheta`` must stay below
``max_rotation_increment`` (checked; the stepper cuts the step otherwise), so
the rotation formulas only ever see small increments while the total rotation
may grow without bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.fields import QuadratureField, flatten
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.errors import ConvergenceError, InputError
from contour_fenicsx.forms import beam as fb
from contour_fenicsx.forms.dynamics import newmark_acceleration, newmark_update, newmark_velocity
from contour_fenicsx.log import get_logger
from contour_fenicsx.solvers import (
    JIT_WAIT,
    AdaptiveStepper,
    NonlinearSolver,
    SolveReport,
    SolverOptions,
    StepperOptions,
)

Amplitude = Callable[[float], float]
VertexSelection = int | Callable[[np.ndarray], np.ndarray] | np.ndarray


def ramp(t: float) -> float:
    """Default load amplitude: the load factor (or time) itself."""
    return t


@dataclass(frozen=True)
class NewmarkParameters:
    """Newmark time integration (``beta = 1/4, gamma = 1/2``: trapezoidal, no numerical damping)."""

    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self) -> None:
        if not (self.gamma >= 0.5 and self.beta >= 0.25 * (self.gamma + 0.5) ** 2 - 1e-14):
            raise InputError(
                f"NewmarkParameters: need gamma >= 1/2 and beta >= (gamma + 1/2)^2 / 4 for unconditional "
                f"stability, got beta={self.beta}, gamma={self.gamma}"
            )

    @classmethod
    def from_spectral_radius(cls, rho_inf: float) -> NewmarkParameters:
        """Damped Newmark with high-frequency spectral radius about ``rho_inf`` in [0, 1]."""
        from contour_fenicsx.forms.dynamics import damped_newmark_parameters

        if not 0.0 <= rho_inf <= 1.0:
            raise InputError(f"rho_inf must lie in [0, 1], got {rho_inf}")
        beta, gamma = damped_newmark_parameters(rho_inf)
        return cls(beta=beta, gamma=gamma)


@dataclass(frozen=True)
class RayleighDamping:
    """Rayleigh damping ``C = alpha M + beta K`` (the paper's damped ``d1`` cases).

    ``alpha_per_s`` multiplies the translational and rotational mass,
    ``beta_s`` the section stiffness acting on Newmark-consistent strain rates.
    """

    alpha_per_s: float = 0.0
    beta_s: float = 0.0

    def __post_init__(self) -> None:
        for n in ("alpha_per_s", "beta_s"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"RayleighDamping.{n} must be a number >= 0, got {v!r}")


@dataclass
class _PointLoad:
    nodes: np.ndarray
    vector: np.ndarray  # (6,): force, moment in reference (t = 0) directions
    follower: bool
    amplitude: Amplitude


@dataclass
class _DistributedLoad:
    cells: np.ndarray
    force: np.ndarray  # (3,) N/mm of reference length
    amplitude: Amplitude


@dataclass
class _Condition:
    vertices: np.ndarray
    nodes: np.ndarray
    components: tuple[int, ...]
    displacement: Callable[[float, np.ndarray], np.ndarray] | None
    rotation: Callable[[float, np.ndarray], np.ndarray] | None


@dataclass
class BeamSnapshot:
    """Everything :meth:`BeamModel.restore` needs (arrays are copies)."""

    t: float
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    hooks: list = field(default_factory=list)


def _as_time_function(value, name: str, n_out: int) -> Callable[[float, np.ndarray], np.ndarray]:
    """``value``: array, ``f(t)`` or ``f(t, X)``; returns ``g(t, X) -> (len(X), n_out)``."""
    if value is None:
        return None
    if callable(value):
        import inspect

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


class BeamModel:
    """Geometrically exact beams on a dolfinx 1D mesh in 3D.

    Args:
        mesh: Mesh of the wires (``tdim = 1``, ``gdim = 3``); it is the
            stress-free reference configuration.
        section: Section stiffness and inertia (``BeamSection.circular(d)``).
        vertex_tags: Tags of vertices (dim 0) for loads and conditions.
        cell_tags: Tags of cells (dim 1) for distributed loads.
        reference_normal: The reference director ``d2`` (orthogonal to the
            tangent; it is projected if not): an array with one row per
            local geometry node (the rows of ``mesh.geometry.x``), a vector
            ``Function`` on the mesh, or ``f(x) -> (3, n)``. Default: a fixed
            axis projected onto the normal plane (fine for round sections,
            required for anisotropic ones).
        degree: Polynomial degree of ``(u, dtheta)``: 1 (reduced integration,
            one Gauss point per cell) or 2 (two Gauss points). Default: the
            mesh geometry degree.
        dynamics: Newmark parameters; ``None`` builds statics only.
        damping: Rayleigh damping for dynamics.
        solver_options: Newton/linear solver options (tolerances default to
            the section's force scale, see :meth:`default_solver_options`).
        max_rotation_increment: Largest accepted ``|dtheta|`` per step (rad).
        prefix: PETSc options prefix of this model's solvers.
    """

    def __init__(
        self,
        mesh: dolfinx.mesh.Mesh,
        section: BeamSection,
        *,
        vertex_tags: dolfinx.mesh.MeshTags | None = None,
        cell_tags: dolfinx.mesh.MeshTags | None = None,
        reference_normal: Any = None,
        degree: int | None = None,
        dynamics: NewmarkParameters | None = None,
        damping: RayleighDamping | None = None,
        solver_options: SolverOptions | None = None,
        max_rotation_increment: float = 1.0,
        prefix: str = "beam_",
    ) -> None:
        if mesh.topology.dim != 1 or mesh.geometry.dim != 3:
            raise InputError(
                f"BeamModel needs a 1D mesh in 3D (tdim 1, gdim 3), got tdim {mesh.topology.dim}, "
                f"gdim {mesh.geometry.dim}; create it with a ('Lagrange', 'interval', p, shape=(3,)) coordinate element"
            )
        if not isinstance(section, BeamSection):
            raise InputError("section must be a BeamSection (e.g. BeamSection.circular(diameter_mm))")
        gdeg = mesh.geometry.cmaps[0].degree
        degree = gdeg if degree is None else degree
        if degree not in (1, 2):
            raise InputError(f"degree must be 1 or 2, got {degree}")
        if not (0.0 < max_rotation_increment <= 2.0):
            raise InputError(f"max_rotation_increment must lie in (0, 2] rad, got {max_rotation_increment}")
        if dynamics is not None and not section.has_inertia:
            raise InputError(
                "dynamics needs a section with positive mass and rotational inertia; "
                "give BeamSection.circular(d, material) a material with density, or set rhoA/rhoJ"
            )
        if damping is not None and dynamics is None:
            raise InputError("Rayleigh damping needs dynamics=NewmarkParameters(...)")
        self.mesh = mesh
        self.comm = mesh.comm
        self.section = section
        self.vertex_tags = vertex_tags
        self.cell_tags = cell_tags
        self.degree = degree
        self.dynamics = dynamics
        self.damping = damping if damping is not None else RayleighDamping()
        self.max_rotation_increment = float(max_rotation_increment)
        self.prefix = prefix
        self.log = get_logger("beam")
        self.t = 0.0
        self.mode = "static"

        self.q_stiffness = 1 if degree == 1 else 3  # 1 or 2 Gauss points
        self.q_inertia = 2 * degree
        self.V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree, (6,)))
        self.w = dolfinx.fem.Function(self.V, name="beam_u_dtheta")
        self._v = ufl.TestFunction(self.V)
        self._dw = ufl.TrialFunction(self.V)
        im = self.V.dofmap.index_map
        self.n_nodes = im.size_local + im.num_ghosts
        self.n_nodes_owned = im.size_local
        self.X_nodes = self.V.tabulate_dof_coordinates()[: self.n_nodes].copy()
        self._build_vertex_maps()
        self.t0 = fb.unit_tangent(mesh)
        # Stiffness and inertia integrals use different Gauss rules. FFCx 0.11
        # computes wrong values when one kernel holds two rules whose integrands
        # share subexpressions (measured: sin(u) v dx(degree 1) + sin(u) v dx(degree 2)
        # differs from the sum of the two by 1e-2), so the two rules get
        # different subdomain ids over the same (owned) cells: separate kernels.
        owned_cells = np.arange(mesh.topology.index_map(1).size_local, dtype=np.int32)
        dX = ufl.Measure("dx", domain=mesh, subdomain_data=[(1, owned_cells), (2, owned_cells)])
        self.dx = dX(1, metadata={"quadrature_degree": self.q_stiffness})
        self.dx_inertia = dX(2, metadata={"quadrature_degree": self.q_inertia})

        # committed state at the stiffness quadrature points
        self.Lambda_n = QuadratureField(mesh, self.q_stiffness, (3, 3), "Lambda_n")
        self.kappa_n = QuadratureField(mesh, self.q_stiffness, (3,), "kappa_n")
        #: Inelastic strains (zero unless a constitutive law sets them).
        self.Gamma_p = QuadratureField(mesh, self.q_stiffness, (3,), "Gamma_p")
        self.K_p = QuadratureField(mesh, self.q_stiffness, (3,), "K_p")
        normal_expr = self._normal_expression(reference_normal)
        self.Lambda_0 = self._reference_triads(self.Lambda_n, normal_expr, anisotropic=not section.isotropic,
                                               given=reference_normal is not None)
        self.Lambda_n.assign(self.Lambda_0)
        # nodal accumulated rotations (relative to the reference)
        self.Q_nodes = np.broadcast_to(np.eye(3), (self.n_nodes, 3, 3)).copy()

        # section constants (changing a value does not recompile)
        c = lambda v: dolfinx.fem.Constant(mesh, float(v))  # noqa: E731
        self._C_N_const = [c(v) for v in section.C_N]
        self._C_M_const = [c(v) for v in section.C_M]
        #: Section stiffness as UFL (replace by quadrature expressions for inelastic laws).
        self.C_N = ufl.as_vector(self._C_N_const)
        self.C_M = ufl.as_vector(self._C_M_const)
        #: Optional force-moment coupling (3x3 UFL), ``None`` for elastic sections.
        self.C_NM = None
        self._rhoA = c(section.rhoA_tonne_per_mm)
        self._rhoJ = ufl.as_vector([c(v) for v in section.rhoJ_tonne_mm])

        # loads: nodal (force, moment) functions and a cellwise distributed force
        self._p_fixed = dolfinx.fem.Function(self.V, name="point_loads_fixed")
        self._p_follow = dolfinx.fem.Function(self.V, name="point_loads_follower")
        self._q_space = dolfinx.fem.functionspace(mesh, ("DG", 0, (3,)))
        self._q = dolfinx.fem.Function(self._q_space, name="distributed_force")
        self._point_loads: list[_PointLoad] = []
        self._distributed: list[_DistributedLoad] = []
        self._conditions: list[_Condition] = []
        self._load_tags = None

        # dynamics state
        if dynamics is not None:
            self._dt = c(1.0)
            self._alpha = c(self.damping.alpha_per_s)
            self._beta_R = c(self.damping.beta_s)
            self.u_n = dolfinx.fem.Function(self.V, name="u_n")
            self.v_n = dolfinx.fem.Function(self.V, name="v_n")
            self.a_n = dolfinx.fem.Function(self.V, name="a_n")
            self.Lambda_nM = QuadratureField(mesh, self.q_inertia, (3, 3), "Lambda_n_inertia")
            self.Lambda_nM.assign(self._reference_triads(self.Lambda_nM, normal_expr,
                                                         anisotropic=False, given=reference_normal is not None))
            self.W_n = QuadratureField(mesh, self.q_inertia, (3,), "W_n")
            self.A_n = QuadratureField(mesh, self.q_inertia, (3,), "A_n")
            self._rate_fields = {k: QuadratureField(mesh, self.q_stiffness, (3,), k)
                                 for k in ("Gamma_n", "Gdot_n", "Gddot_n", "Kdot_n", "Kddot_n")}
        self._options = solver_options
        self._hooks: list = []
        self._solvers: dict[str, NonlinearSolver] = {}
        self._forms: dict[str, tuple] = {}
        self._commit_exprs: dict[str, dolfinx.fem.Expression] = {}
        self._energy_form = None

    # ------------------------------------------------------------------ setup
    def _build_vertex_maps(self) -> None:
        mesh = self.mesh
        mesh.topology.create_connectivity(1, 0)
        mesh.topology.create_connectivity(0, 1)
        imv = mesh.topology.index_map(0)
        self.n_vertices = imv.size_local + imv.num_ghosts
        self.n_vertices_owned = imv.size_local
        c2v = mesh.topology.connectivity(1, 0)
        n_cells = mesh.topology.index_map(1).size_local + mesh.topology.index_map(1).num_ghosts
        cv = c2v.array.reshape(-1, 2)[:n_cells]
        cd = np.asarray(self.V.dofmap.list)[:n_cells]
        vn = np.full(self.n_vertices, -1, dtype=np.int32)
        vn[cv[:, 0]] = cd[:, 0]
        vn[cv[:, 1]] = cd[:, 1]
        if np.any(vn < 0):
            raise InputError("the mesh has vertices that belong to no cell; remove them")
        self._vertex_node = vn
        geom_nodes = dolfinx.mesh.entities_to_geometry(mesh, 0, np.arange(self.n_vertices, dtype=np.int32))
        geom_nodes = geom_nodes.reshape(-1)
        #: Reference positions of the local vertices (owned first, then ghosts).
        self.X_vertices = mesh.geometry.x[geom_nodes].copy()
        #: Input node number (as given to ``create_mesh``) of each local vertex.
        self.vertex_input_index = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)[geom_nodes]
        h = np.linalg.norm(self.X_vertices[cv[:, 1]] - self.X_vertices[cv[:, 0]], axis=1)
        hmin = float(np.min(h)) if len(h) else np.inf
        self.h_min = self.comm.allreduce(hmin, op=MPI.MIN)
        if not self.h_min > 0:
            raise InputError("the mesh has cells of zero length; remove duplicate nodes")
        self.n_cells_global = mesh.topology.index_map(1).size_global
        lo = np.min(self.X_vertices, axis=0) if len(cv) else np.full(3, np.inf)
        hi = np.max(self.X_vertices, axis=0) if len(cv) else np.full(3, -np.inf)
        self.comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        #: Size of the mesh (bounding-box diagonal, mm).
        self.size = float(max(np.linalg.norm(hi - lo), self.h_min))

    def _normal_expression(self, reference_normal):
        if reference_normal is None:
            return None
        mesh = self.mesh
        if isinstance(reference_normal, dolfinx.fem.Function):
            if reference_normal.ufl_shape != (3,):
                raise InputError("reference_normal Function must be a 3-vector field")
            return reference_normal
        Vn = dolfinx.fem.functionspace(mesh, ("Lagrange", mesh.geometry.cmaps[0].degree, (3,)))
        f = dolfinx.fem.Function(Vn)
        if callable(reference_normal):
            f.interpolate(reference_normal)
        else:
            arr = np.asarray(reference_normal, dtype=float)
            nx = mesh.geometry.x.shape[0]
            if arr.shape != (nx, 3):
                raise InputError(
                    f"reference_normal array must have one row per local geometry node, shape ({nx}, 3); "
                    f"got {arr.shape}"
                )
            gdm = np.asarray(mesh.geometry.dofmaps[0])
            vdm = np.asarray(Vn.dofmap.list)[: len(gdm)]
            vals = f.x.array.reshape(-1, 3)
            vals[vdm.reshape(-1)] = arr[gdm.reshape(-1)]
            f.x.scatter_forward()
        return f

    def _reference_triads(self, Q: QuadratureField, normal_expr, *, anisotropic: bool, given: bool) -> np.ndarray:
        tang = Q.evaluate(Q.expression(self.t0))
        normal = None if normal_expr is None else Q.evaluate(Q.expression(normal_expr))
        if anisotropic and not given:
            raise InputError(
                "the section is not isotropic (GA2 != GA3 or EI2 != EI3): give reference_normal= "
                "to orient it"
            )
        try:
            return _so3.frames_from_tangent(tang, normal)
        except ValueError as exc:
            raise InputError(f"reference_normal: {exc}; give normals orthogonal to the wire") from exc

    # --------------------------------------------------------------- queries
    def vertices(self, where: VertexSelection, *, what: str = "selection") -> np.ndarray:
        """Local vertex indices (owned and ghost) of a tag value, marker or index array.

        Raises:
            InputError: The selection is empty on every rank.
        """
        mesh = self.mesh
        if isinstance(where, (int, np.integer)) and not isinstance(where, bool):
            if self.vertex_tags is None:
                raise InputError(f"{what}: vertex tag {where} given but the model has no vertex_tags")
            verts = self.vertex_tags.find(int(where))
            if self.comm.allreduce(len(verts), op=MPI.SUM) == 0:
                present = sorted(set().union(*self.comm.allgather(set(np.unique(self.vertex_tags.values).tolist()))))
                raise InputError(f"{what}: vertex tag {where} does not exist; tags present: {present}")
        elif callable(where):
            verts = dolfinx.mesh.locate_entities(mesh, 0, where)
            if self.comm.allreduce(len(verts), op=MPI.SUM) == 0:
                raise InputError(f"{what}: the marker function selects no vertex")
        else:
            verts = np.asarray(where, dtype=np.int32).reshape(-1)
            if len(verts) and (verts.min() < 0 or verts.max() >= self.n_vertices):
                raise InputError(f"{what}: vertex indices out of range [0, {self.n_vertices})")
            if self.comm.allreduce(len(verts), op=MPI.SUM) == 0:
                raise InputError(f"{what}: empty vertex index array")
        return np.asarray(verts, dtype=np.int32)

    def translation_dofs(self) -> np.ndarray:
        """``(n_vertices, 3)``: for each local mesh vertex (owned first, then ghosts),
        the local indices of ``u_x, u_y, u_z`` in ``w.x.array`` (rotations follow at +3..+5).
        """
        return (6 * self._vertex_node[:, None] + np.arange(3)[None, :]).astype(np.int32)

    def vertex_positions(self) -> np.ndarray:
        """Current positions ``X + u`` of the local vertices, ``(n_vertices, 3)``."""
        return self.X_vertices + self.w.x.array[self.translation_dofs()]

    def vertex_rotations(self) -> np.ndarray:
        """Total rotation (relative to the reference) of each local vertex, ``(n_vertices, 3, 3)``,
        including the current increment ``dtheta``.
        """
        nodes = self._vertex_node
        th = self.w.x.array.reshape(-1, 6)[nodes, 3:]
        return _so3.expm(th) @ self.Q_nodes[nodes]

    @property
    def owned_vertices(self) -> int:
        """Number of owned vertices (they come first in the local numbering)."""
        return self.n_vertices_owned

    def add_constitutive_hook(self, hook) -> None:
        """Attach a constitutive update (e.g. superelasticity) that runs before every assembly.

        ``hook`` is a :class:`~contour_fenicsx.solvers.Contribution` that adds no
        entries (``adds_entries = False``) and updates quadrature fields in
        ``prepare()``; it also needs ``commit()``, ``snapshot()`` and
        ``restore(s)``, which this model calls from its own methods.
        """
        self._hooks.append(hook)
        self._invalidate()

    def contributions(self) -> list:
        """Non-UFL hooks a Newton solver of a system containing this beam must run
        (pass them in ``contributions=`` of a coupled :class:`NonlinearSolver`).
        """
        return list(self._hooks)

    def set_section_stiffness(self, C_N=None, C_M=None, C_NM=None) -> None:
        """Replace ``C_N`` and/or ``C_M`` by UFL expressions (3-vectors for diagonal
        stiffness, or 3x3 tensors), e.g. quadrature fields of a phase fraction for
        a superelastic law, and optionally set a 3x3 force-moment coupling
        ``C_NM``; inelastic strains go into :attr:`Gamma_p` and :attr:`K_p`.
        The forms are rebuilt at the next solve.
        """
        for name, C in (("C_N", C_N), ("C_M", C_M)):
            if C is not None and C.ufl_shape not in ((3,), (3, 3)):
                raise InputError(f"{name} must be a 3-vector (diagonal) or a 3x3 tensor, got shape {C.ufl_shape}")
        if C_NM is not None and C_NM.ufl_shape != (3, 3):
            raise InputError(f"C_NM must be a 3x3 tensor, got shape {C_NM.ufl_shape}")
        if C_N is not None:
            self.C_N = C_N
        if C_M is not None:
            self.C_M = C_M
        if C_NM is not None:
            self.C_NM = C_NM
        self._invalidate()
        self._energy_form = None
        self._stress_expr = None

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

    def set_damping(self, damping: RayleighDamping) -> None:
        """Change the Rayleigh damping of a dynamic model in place (no recompilation)."""
        if self.dynamics is None:
            raise InputError("Rayleigh damping needs dynamics=NewmarkParameters(...)")
        if not isinstance(damping, RayleighDamping):
            raise InputError("damping must be a RayleighDamping")
        self.damping = damping
        self._alpha.value = float(damping.alpha_per_s)
        self._beta_R.value = float(damping.beta_s)

    def _add_condition(self, where, comps, displacement, rotation, what) -> None:
        verts = self.vertices(where, what=what)
        cond = _Condition(
            vertices=verts, nodes=self._vertex_node[verts], components=tuple(comps),
            displacement=_as_time_function(displacement, "displacement", 3),
            rotation=_as_time_function(rotation, "rotation", 3),
        )
        self._conditions.append(cond)
        self._invalidate()

    def _build_bcs(self) -> list:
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
            bcs.append(dolfinx.fem.dirichletbc(g, [dV, dVi], self.V.sub(i)))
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

    # ----------------------------------------------------------------- forms
    def strains(self):
        """``(Gamma, K - K_0, Lambda)`` at the current unknown (UFL)."""
        u, th = fb.split_unknown(self.w)
        return fb.beam_strains(u, th, self.t0, self.Lambda_n.function, self.kappa_n.function)

    def strain_energy_density(self):
        """Eq. 8 integrand at the current unknown (UFL)."""
        G, K, _ = self.strains()
        return fb.strain_energy_density(G, K, self.C_N, self.C_M, self.Gamma_p.function, self.K_p.function, self.C_NM)

    def _static_residual(self):
        w, v = self.w, self._v
        u, th = fb.split_unknown(w)
        du, dth = fb.split_unknown(v)
        F = ufl.derivative(self.strain_energy_density() * self.dx, w, v)
        F -= ufl.dot(self._q, du) * self.dx
        pf, pl = self._p_fixed, self._p_follow
        force = ufl.as_vector([pf[i] for i in range(3)]) + fb.follower(th, ufl.as_vector([pl[i] for i in range(3)]))
        moment = ufl.as_vector([pf[i] for i in range(3, 6)]) + fb.follower(
            th, ufl.as_vector([pl[i] for i in range(3, 6)]))
        self._load_tags = self._load_vertex_tags()
        dP = ufl.Measure("dP", domain=self.mesh, subdomain_data=self._load_tags)
        F -= fb.point_load_work(th, du, dth, force, moment) * dP(1)
        return F

    def _dynamic_terms(self):
        """Inertia, mass- and stiffness-proportional damping (UFL), plus the commit expressions."""
        p = self.dynamics
        w, v = self.w, self._v
        u, th = fb.split_unknown(w)
        du, dth = fb.split_unknown(v)
        vec3 = lambda f: ufl.as_vector([f[i] for i in range(3)])  # noqa: E731
        acc = newmark_acceleration(u - vec3(self.u_n), vec3(self.v_n), vec3(self.a_n), self._dt, p.beta)
        vel = newmark_velocity(acc, vec3(self.v_n), vec3(self.a_n), self._dt, p.gamma)
        LnM = self.Lambda_nM.function
        A, W = fb.rotational_newmark(th, LnM, self.W_n.function, self.A_n.function, self._dt, p.beta, p.gamma)
        LamM = fb.current_triad(th, LnM)
        F = fb.inertia_work(acc, vel, self._rhoA, LamM, A, W, self._rhoJ, self._alpha, th, du, dth) * self.dx_inertia
        G, K, _ = self.strains()
        rf = {k: f.function for k, f in self._rate_fields.items()}
        Gdd = newmark_acceleration(G - rf["Gamma_n"], rf["Gdot_n"], rf["Gddot_n"], self._dt, p.beta)
        Gd = newmark_velocity(Gdd, rf["Gdot_n"], rf["Gddot_n"], self._dt, p.gamma)
        Kdd = newmark_acceleration(K - self.kappa_n.function, rf["Kdot_n"], rf["Kddot_n"], self._dt, p.beta)
        Kd = newmark_velocity(Kdd, rf["Kdot_n"], rf["Kddot_n"], self._dt, p.gamma)
        dG = ufl.derivative(G, w, v)
        dK = ufl.derivative(K, w, v)
        F += fb.strain_rate_damping_work(self._beta_R, self.C_N, self.C_M, Gd, Kd, dG, dK) * self.dx
        self._dyn_exprs = {"inertia": flatten(LamM, A, W), "rates": flatten(G, Gd, Gdd, Kd, Kdd), "vel": vel}
        return F

    def forms(self, mode: str | None = None) -> tuple[ufl.Form, ufl.Form]:
        """Residual and Jacobian ``(F, J)`` (UFL) for ``"static"`` or ``"dynamic"``.

        The forms depend on the current load and condition *sets* (not
        values); adding a load or condition rebuilds them.
        """
        mode = mode or self.mode
        if mode not in ("static", "dynamic"):
            raise InputError(f"mode must be 'static' or 'dynamic', got {mode!r}")
        if mode == "dynamic" and self.dynamics is None:
            raise InputError("dynamic mode needs BeamModel(..., dynamics=NewmarkParameters())")
        if mode not in self._forms:
            F = self._static_residual()
            if mode == "dynamic":
                F = F + self._dynamic_terms()
            J = ufl.derivative(F, self.w, self._dw)
            self._forms[mode] = (F, J)
        return self._forms[mode]

    @property
    def bcs(self) -> list:
        """Dirichlet conditions (dolfinx) of the current condition set."""
        if getattr(self, "_bcs", None) is None:
            self._bcs = self._build_bcs()
        return self._bcs

    def _invalidate(self) -> None:
        for s in self._solvers.values():
            s.destroy()
        self._solvers.clear()
        self._forms.clear()
        self._commit_exprs.clear()
        self._bcs = None
        for key in ("_mass_form", "_res_form_static", "_res_form_dynamic"):
            setattr(self, key, None)

    def default_solver_options(self) -> SolverOptions:
        """Newton options scaled to this model.

        PETSc's LU with RCM ordering on a blocked (BAIJ, 6x6) matrix: the
        cheapest measured choice (benchmarks/bench_beam.py; MUMPS in parallel).
        ``rtol = 1e-9``; ``atol = 1e-15 (EA + max(EI, GJ) / h_min) sqrt(n_dofs)``,
        near the residual's round-off floor (measured 1e-16 to 2e-15 of that
        scale); and ``update_atol = 1e-12 L sqrt(n_dofs)`` with ``L`` the size
        of the mesh: slender wires (EA L^2/EI ~ 1e7) reach the residual floor
        long before ``rtol`` of a small step, while their Newton updates drop
        to ~1e-15 L (measured), so the update test ends such solves cleanly.
        """
        s = self.section
        scale = s.EA_N + max(s.C_M) / self.h_min
        n = 6 * self.V.dofmap.index_map.size_global
        return SolverOptions(linear_solver="lu", ordering="rcm", matrix_type="baij",
                             atol=1e-15 * scale * math.sqrt(n), rtol=1e-9,
                             update_atol=1e-12 * self.size * math.sqrt(n), max_iterations=25,
                             line_search="basic")

    def solver(self, mode: str | None = None) -> NonlinearSolver:
        """The (cached) Newton solver of this model alone."""
        mode = mode or self.mode
        if mode not in self._solvers:
            F, J = self.forms(mode)
            opts = self._options or self.default_solver_options()
            self._solvers[mode] = NonlinearSolver(
                F, self.w, J=[[J]], bcs=self.bcs, contributions=self.contributions(), options=opts,
                prefix=f"{self.prefix}{mode}_",
            )
        return self._solvers[mode]

    # --------------------------------------------------------------- stepping
    def prepare(self, t: float, dt: float) -> None:
        """Set loads, condition values and the time step for the state at ``t``.

        Call before any solve (the model's own or a coupled one).
        """
        if self.mode == "dynamic":
            if not dt > 0:
                raise InputError(f"dynamic step needs dt > 0, got {dt}")
            self._dt.value = float(dt)
        _ = self.bcs
        self._update_loads(t)
        self._update_bc_values(t)

    def step(self, t: float, dt: float) -> SolveReport:
        """Solve for the state at ``t`` (from the committed state at ``t - dt``)."""
        self.prepare(t, dt)
        report = self.solver().solve()
        self._last_report = report
        return report

    def max_rotation_increment_now(self) -> float:
        """Largest nodal ``|dtheta|`` over all ranks."""
        th = self.w.x.array.reshape(-1, 6)[: self.n_nodes_owned, 3:]
        local = float(np.max(np.linalg.norm(th, axis=1))) if len(th) else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def check(self, report: SolveReport) -> str | None:
        """Reject a converged step whose rotation increment exceeds ``max_rotation_increment``."""
        if not np.all(np.isfinite(self.w.x.array)):
            return "non-finite values in the solution"
        m = self.max_rotation_increment_now()
        if m > self.max_rotation_increment:
            return f"rotation increment {m:.3g} rad > max_rotation_increment {self.max_rotation_increment:.3g}"
        return None

    def _commit_expression(self, key: str, expr) -> dolfinx.fem.Expression:
        if key not in self._commit_exprs:
            field_ = self.Lambda_nM if key == "inertia" else self.Lambda_n
            self._commit_exprs[key] = field_.expression(expr)
        return self._commit_exprs[key]

    def commit(self, t: float, dt: float) -> None:
        """Accept the solved state at ``t``: store triads and curvatures, update rates, reset ``dtheta``."""
        for hook in self._hooks:  # first: hooks read the solved strains from (Lambda_n, kappa_n, dtheta)
            hook.commit()
        G, K, Lam = self.strains()
        ex = self._commit_expression("static", flatten(Lam, K))
        vals = self.Lambda_n.evaluate(ex)
        nc, nq = vals.shape[:2]
        vals = vals.reshape(nc, nq, -1)
        if self.dynamics is not None:
            self._commit_dynamics(dt)
        self.Lambda_n.assign(_so3.orthonormalize(vals[..., :9].reshape(nc, nq, 3, 3)))
        self.kappa_n.assign(vals[..., 9:12])
        arr = self.w.x.array.reshape(-1, 6)
        self.Q_nodes = _so3.orthonormalize(_so3.expm(arr[: self.n_nodes, 3:]) @ self.Q_nodes)
        arr[:, 3:] = 0.0
        self.t = float(t)

    def _commit_dynamics(self, dt: float) -> None:
        if "dynamic" not in self._forms:
            self.forms("dynamic")
        p = self.dynamics
        mixed = self.Lambda_nM.evaluate(self._commit_expression("inertia", self._dyn_exprs["inertia"]))
        nc, nq = mixed.shape[:2]
        mixed = mixed.reshape(nc, nq, -1)
        rates = self.Lambda_n.evaluate(self._commit_expression("rates", self._dyn_exprs["rates"]))
        rates = rates.reshape(rates.shape[0], rates.shape[1], -1)
        self.Lambda_nM.assign(_so3.orthonormalize(mixed[..., :9].reshape(nc, nq, 3, 3)))
        dynamic = self.mode == "dynamic"
        names = ("Gamma_n", "Gdot_n", "Gddot_n", "Kdot_n", "Kddot_n")
        for k, name in enumerate(names):
            vals = rates[..., 3 * k: 3 * k + 3]
            self._rate_fields[name].assign(vals if (dynamic or name == "Gamma_n") else 0.0)
        u = self.w.x.array.reshape(-1, 6)[:, :3]
        if dynamic:
            self.A_n.assign(mixed[..., 9:12])
            self.W_n.assign(mixed[..., 12:15])
            un = self.u_n.x.array.reshape(-1, 6)[:, :3]
            vn = self.v_n.x.array.reshape(-1, 6)[:, :3]
            an = self.a_n.x.array.reshape(-1, 6)[:, :3]
            v_new, a_new = newmark_update(u - un, vn, an, dt, p.beta, p.gamma)
            vn[:] = v_new
            an[:] = a_new
        else:
            self.A_n.assign(0.0)
            self.W_n.assign(0.0)
            self.v_n.x.array[:] = 0.0
            self.a_n.x.array[:] = 0.0
        self.u_n.x.array.reshape(-1, 6)[:, :3] = u

    def _fields(self) -> dict[str, np.ndarray]:
        out = {"w": self.w.x.array, "Lambda_n": self.Lambda_n.function.x.array,
               "kappa_n": self.kappa_n.function.x.array, "Gamma_p": self.Gamma_p.function.x.array,
               "K_p": self.K_p.function.x.array, "Q_nodes": self.Q_nodes}
        if self.dynamics is not None:
            out.update({"u_n": self.u_n.x.array, "v_n": self.v_n.x.array, "a_n": self.a_n.x.array,
                        "Lambda_nM": self.Lambda_nM.function.x.array, "W_n": self.W_n.function.x.array,
                        "A_n": self.A_n.function.x.array})
            out.update({k: f.function.x.array for k, f in self._rate_fields.items()})
        return out

    def snapshot(self) -> BeamSnapshot:
        """Copy of the committed state (for :class:`AdaptiveStepper`)."""
        return BeamSnapshot(t=self.t, arrays={k: np.array(v, copy=True) for k, v in self._fields().items()},
                            hooks=[h.snapshot() for h in self._hooks])

    def restore(self, snapshot: BeamSnapshot) -> None:
        """Return to a state taken by :meth:`snapshot`."""
        cur = self._fields()
        for k, v in snapshot.arrays.items():
            if k == "Q_nodes":
                self.Q_nodes = v.copy()
            else:
                cur[k][:] = v
        for h, hs in zip(self._hooks, snapshot.hooks):
            h.restore(hs)
        self.t = snapshot.t

    # ----------------------------------------------------------- drivers
    def set_mode(self, mode: str) -> None:
        """``"static"`` (equilibrium, velocities zero at commit) or ``"dynamic"`` (Newmark)."""
        if mode == "dynamic" and self.dynamics is None:
            raise InputError("dynamic mode needs BeamModel(..., dynamics=NewmarkParameters())")
        if mode not in ("static", "dynamic"):
            raise InputError(f"mode must be 'static' or 'dynamic', got {mode!r}")
        self.mode = mode

    def solve_step(self, t: float) -> SolveReport:
        """One checked step from the committed state to ``t``; commits it.

        Raises:
            ConvergenceError: Newton failed or the step was rejected; the
                model is restored to its committed state.
        """
        dt = t - self.t
        snap = self.snapshot()
        report = self.step(t, dt)
        reason = None if report.converged else f"Newton {report.summary()}"
        if reason is None:
            reason = self.check(report)
        if reason is not None:
            self.restore(snap)
            raise ConvergenceError(
                f"beam step to t={t:.6g} (from t={self.t:.6g}) failed: {reason}. Try smaller steps "
                f"(solve_path with a smaller dt_initial/dt_min), more Newton iterations, or check that "
                f"every wire is held against rigid motion (a clamp or prescribed motion)",
                diagnostics={"t": t, "residual_norms": report.residual_norms, "reason": reason},
            )
        self.commit(t, dt)
        return report

    def solve_path(self, t1: float, options: StepperOptions | None = None, **kwargs) -> list:
        """Advance from the committed time/load factor to ``t1`` with adaptive steps.

        ``options`` default: 10 initial steps, down to 1e-4 of the range.
        Extra keyword arguments go to :class:`AdaptiveStepper`.
        """
        span = t1 - self.t
        if not span > 0:
            raise InputError(f"solve_path: t1={t1} must exceed the committed t={self.t}")
        if options is None:
            options = StepperOptions(dt_initial=span / 10, dt_min=span * 1e-4, dt_max=span / 2)
        stepper = AdaptiveStepper(self, options, label=kwargs.pop("label", "beam"), **kwargs)
        return stepper.run(self.t, t1)

    def initialize_acceleration(self, t: float | None = None) -> None:
        """Set the committed accelerations from equilibrium, ``M a = f_ext(t) - f_int``.

        Newmark needs accelerations consistent with the committed state;
        after a static preload they are zero, which is wrong when loads jump
        at the start of the dynamic phase (a sudden release). Call this after
        changing the loads and before the first dynamic step. Translational
        accelerations are nodal; the angular ones ``alpha`` are interpolated
        from the nodes and stored as material vectors ``Lambda_n^T alpha``.
        Constrained dofs get zero acceleration.
        """
        if self.dynamics is None:
            raise InputError("initialize_acceleration needs dynamics=NewmarkParameters()")
        t = self.t if t is None else t
        if np.abs(self.w.x.array.reshape(-1, 6)[:, 3:]).max(initial=0.0) != 0.0:
            raise InputError("initialize_acceleration works on a committed state (dtheta = 0); commit first")
        self._update_loads(t)
        a = ufl.TrialFunction(self.V)
        du, dth = fb.split_unknown(self._v)
        da, dal = fb.split_unknown(a)
        LnM = self.Lambda_nM.function
        mass = (self._rhoA * ufl.dot(da, du)
                + ufl.dot(dth, LnM * fb._apply(self._rhoJ, LnM.T * dal))) * self.dx_inertia
        if getattr(self, "_mass_form", None) is None:
            self._mass_form = dolfinx.fem.form(mass, jit_options=JIT_WAIT)
            self._static_res_form = dolfinx.fem.form(self.forms("static")[0], jit_options=JIT_WAIT)
        A = dolfinx.fem.petsc.assemble_matrix(self._mass_form, bcs=self.bcs, diag=1.0)
        A.assemble()
        b = dolfinx.fem.petsc.assemble_vector(self._static_res_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)  # before any scaling
        b.scale(-1.0)
        dolfinx.fem.petsc.set_bc(b, self.bcs, alpha=0.0)  # zero acceleration on constrained dofs
        # masses of thin wires are ~1e-11 tonne: scale to O(1) (PETSc's LU takes
        # pivots below 1e-12 for zero)
        scale = 1.0 / max(self.section.rhoA_tonne_per_mm * self.h_min, 1e-300)
        A.scale(scale)
        b.scale(scale)
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOperators(A)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps" if self.comm.size > 1 else "petsc")
        acc = dolfinx.fem.Function(self.V)
        ksp.solve(b, acc.x.petsc_vec)
        acc.x.scatter_forward()
        ksp.destroy()
        A.destroy()
        b.destroy()
        self.a_n.x.array.reshape(-1, 6)[:, :3] = acc.x.array.reshape(-1, 6)[:, :3]
        _, alpha = fb.split_unknown(acc)
        ex = self.Lambda_nM.expression(LnM.T * alpha)
        self.A_n.assign(self.Lambda_nM.evaluate(ex))

    # ----------------------------------------------------------- outputs
    def strain_energy(self) -> float:
        """Strain energy (N mm) of the current state, summed over ranks."""
        if self._energy_form is None:
            self._energy_form = dolfinx.fem.form(self.strain_energy_density() * self.dx, jit_options=JIT_WAIT)
        local = dolfinx.fem.assemble_scalar(self._energy_form)
        return self.comm.allreduce(local, op=MPI.SUM)

    def kinetic_energy(self, *, translation_velocity: np.ndarray | None = None) -> float:
        """Kinetic energy (N mm) of the committed velocities (dynamics only).

        ``translation_velocity``: another velocity of the centreline,
        ``(n_local_nodes, 3)`` in mm/s (for example an increment over its
        step); its kinetic energy is the translational part ``1/2 rho A v.v``
        (the rotational inertia of a wire is smaller by its radius squared).
        """
        if self.dynamics is None:
            return 0.0
        vec3 = lambda f: ufl.as_vector([f[i] for i in range(3)])  # noqa: E731
        if translation_velocity is not None:
            if getattr(self, "_kinetic_form_v", None) is None:
                self._v_other = dolfinx.fem.Function(self.V, name="velocity")
                v = vec3(self._v_other)
                self._kinetic_form_v = dolfinx.fem.form(0.5 * self._rhoA * ufl.dot(v, v) * self.dx_inertia,
                                                         jit_options=JIT_WAIT)
            a = self._v_other.x.array.reshape(-1, 6)
            a[:, :3] = translation_velocity
            a[:, 3:] = 0.0
            return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._kinetic_form_v), op=MPI.SUM)
        if getattr(self, "_kinetic_form", None) is None:
            dens = fb.kinetic_energy_density(vec3(self.v_n), self._rhoA, self.W_n.function, self._rhoJ)
            self._kinetic_form = dolfinx.fem.form(dens * self.dx_inertia, jit_options=JIT_WAIT)
        return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._kinetic_form), op=MPI.SUM)

    def stress_resultants(self) -> tuple[np.ndarray, np.ndarray]:
        """Spatial force ``n`` (N) and moment ``m`` (N mm) at the stiffness quadrature points,
        ``(cells, points, 3)`` each (local cells, owned first).
        """
        if getattr(self, "_stress_expr", None) is None:
            G, K, Lam = self.strains()
            N, M = fb.material_stress_resultants(G, K, self.C_N, self.C_M, self.Gamma_p.function, self.K_p.function,
                                          self.C_NM)
            self._stress_expr = self.Lambda_n.expression(flatten(Lam * N, Lam * M))
        vals = self.Lambda_n.evaluate(self._stress_expr)
        vals = vals.reshape(vals.shape[0], vals.shape[1], 6)
        return vals[..., :3], vals[..., 3:]

    def residual_array(self, mode: str | None = None) -> np.ndarray:
        """The residual vector (owned entries) at the current unknown, without boundary rows."""
        F, _ = self.forms(mode)
        key = f"_res_form_{mode or self.mode}"
        if getattr(self, key, None) is None:
            setattr(self, key, dolfinx.fem.form(F, jit_options=JIT_WAIT))
        prepared = self.t
        self._update_loads(prepared)
        b = dolfinx.fem.assemble_vector(getattr(self, key))
        b.scatter_reverse(dolfinx.la.InsertMode.add)
        return b.array[: self.n_nodes_owned * 6].copy()
