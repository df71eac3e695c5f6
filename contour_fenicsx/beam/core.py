"""The core of :class:`~contour_fenicsx.beam.BeamModel`: unknowns, committed fields, section and mesh maps.

:class:`BeamCore` builds the function space of ``w = (u, dtheta)``, the
quadrature fields of the committed state (triads, curvatures, inelastic
strains), the section constants and the vertex-to-dof maps, and answers
queries about vertices. The layers above it add loads and conditions
(:mod:`~contour_fenicsx.beam.loads`), the equations
(:mod:`~contour_fenicsx.beam.equations`), the committed-state update
(:mod:`~contour_fenicsx.beam.state`) and the drivers and outputs
(:mod:`~contour_fenicsx.beam.model`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from contour_fenicsx.beam import _so3
from contour_fenicsx.beam.fields import QuadratureField
from contour_fenicsx.beam.sections import BeamSection
from contour_fenicsx.errors import InputError
from contour_fenicsx.forms import beam as fb
from contour_fenicsx.forms.dynamics import damped_newmark_parameters
from contour_fenicsx.log import get_logger
from contour_fenicsx.solvers import NonlinearSolver, SolverOptions

Amplitude = Callable[[float], float]
VertexSelection = int | Callable[[np.ndarray], np.ndarray] | np.ndarray
#: A prescribed field of time and reference positions: ``g(t, X) -> (len(X), 3)``.
TimeFunction = Callable[[float, np.ndarray], np.ndarray]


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
        if not 0.0 <= rho_inf <= 1.0:
            raise InputError(f"rho_inf must lie in [0, 1], got {rho_inf}")
        beta, gamma = damped_newmark_parameters(rho_inf)
        return cls(beta=beta, gamma=gamma)


@dataclass(frozen=True)
class RayleighDamping:
    """Rayleigh damping ``C = alpha M + beta K`` (the paper's damped ``d1`` cases).

    ``alpha_per_s`` multiplies the translational and rotational mass,
    ``beta_s`` the section's elastic stiffness acting on Newmark-consistent
    strain rates (also under an inelastic section law, which replaces the
    stiffness of the strain energy by its tangent but not that of the damping).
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
    displacement: TimeFunction | None
    rotation: TimeFunction | None



class BeamCore:
    """Unknowns, committed quadrature fields, section constants and vertex maps of a beam model.

    The base of :class:`~contour_fenicsx.beam.BeamModel`, which documents the arguments.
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
        self._energy_form: dolfinx.fem.Form | None = None
        self._stress_expr: dolfinx.fem.Expression | None = None
        self._bcs: list[dolfinx.fem.DirichletBC] | None = None  # built at the first access of ``bcs``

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
        """Local indices of ``u_x, u_y, u_z`` in ``w.x.array`` of each local vertex, ``(n_vertices, 3)``.

        Vertices are owned first, then ghosts; the rotations follow at +3..+5.
        """
        return (6 * self._vertex_node[:, None] + np.arange(3)[None, :]).astype(np.int32)

    def vertex_positions(self) -> np.ndarray:
        """Current positions ``X + u`` of the local vertices, ``(n_vertices, 3)``."""
        return self.X_vertices + self.w.x.array[self.translation_dofs()]

    def vertex_rotations(self) -> np.ndarray:
        """Total rotation (relative to the reference) of each local vertex, ``(n_vertices, 3, 3)``.

        The rotations include the current increment ``dtheta``.
        """
        nodes = self._vertex_node
        th = self.w.x.array.reshape(-1, 6)[nodes, 3:]
        return _so3.expm(th) @ self.Q_nodes[nodes]

    @property
    def owned_vertices(self) -> int:
        """Number of owned vertices (they come first in the local numbering)."""
        return self.n_vertices_owned

    def add_constitutive_hook(self, hook: Any) -> None:
        """Attach a constitutive update (e.g. superelasticity) that runs before every assembly.

        ``hook`` is a :class:`~contour_fenicsx.solvers.Contribution` that adds no
        entries (``adds_entries = False``) and updates quadrature fields in
        ``prepare()``; it also needs ``commit()``, ``snapshot()`` and
        ``restore(s)``, which this model calls from its own methods.
        """
        self._hooks.append(hook)
        self._invalidate()

    def contributions(self) -> list[Any]:
        """Non-UFL hooks a Newton solver of a system containing this beam must run.

        Pass them in ``contributions=`` of a coupled :class:`NonlinearSolver`.
        """
        return list(self._hooks)

    def set_section_stiffness(self, C_N: Any = None, C_M: Any = None, C_NM: Any = None) -> None:
        """Replace ``C_N`` and/or ``C_M`` by UFL expressions, and optionally set a force-moment coupling.

        ``C_N`` and ``C_M`` are 3-vectors (diagonal stiffness) or 3x3 tensors,
        e.g. quadrature fields of a phase fraction for a superelastic law;
        ``C_NM`` is 3x3. Inelastic strains go into :attr:`Gamma_p` and
        :attr:`K_p`. The forms are rebuilt at the next solve.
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

    def _invalidate(self) -> None:
        for s in self._solvers.values():
            s.destroy()
        self._solvers.clear()
        self._forms.clear()
        self._commit_exprs.clear()
        self._bcs = None
        for key in ("_mass_form", "_res_form_static", "_res_form_dynamic"):
            setattr(self, key, None)
