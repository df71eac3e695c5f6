"""The aneurysm wall: a Yeoh Kirchhoff-Love shell (HHJ form) on a triangle surface in 3D.

:class:`WallModel` owns one unknown :class:`dolfinx.fem.Function` ``U`` in a
mixed space holding

* ``u``: the mid-surface displacement, vector P1 on the surface vertices
  (3 dofs per vertex; the deformed triangles stay flat), see
  :meth:`WallModel.translation_dofs`;
* ``sigma``: the bending moment tensor (HHJ, degree 0: one normal-normal
  moment per edge).

The through-thickness stretch ``lambda3`` of the nearly incompressible
material is not an unknown: it is condensed at each quadrature point (one per
cell for P1). Whenever ``U`` changes, :meth:`WallModel.update_thickness_stretch`
solves the plane-stress condition ``dW/dlambda3 = 0`` locally (Newton, to
round-off), and the Jacobian carries the condensed tangent
``K_uu - K_ul K_ll^-1 K_lu``. Coupled solvers must therefore pass
:meth:`WallModel.contributions` to :class:`~contour_fenicsx.solvers.NonlinearSolver`
(it runs that update before each assembly). With ``incompressible=True``
``lambda3 = sqrt(det G / det a)`` exactly and nothing is condensed.

It builds the static and dynamic (Newmark, Rayleigh damping) residual forms
and their Jacobians, the clamped outlet conditions from the facet tags, an
optional follower pressure, and implements the ``Steppable`` protocol of
:class:`~contour_fenicsx.solvers.AdaptiveStepper`. The physics is in
:mod:`contour_fenicsx.forms.wall`; this class only wires it to spaces,
constants and conditions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import basix.ufl
import dolfinx
import dolfinx.fem.petsc
import numpy as np
import numpy.typing as npt
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.errors import InputError
from contour_fenicsx.forms.dynamics import (
    damped_newmark_parameters,
    newmark_acceleration,
    newmark_update,
    newmark_velocity,
)
from contour_fenicsx.forms.shell_kinematics import enclosed_volume_density, surface_kinematics
from contour_fenicsx.forms.wall import (
    YeohShellCoefficients,
    bending_complementary_energy,
    follower_pressure_work,
    hhj_bending_lagrangian,
    hinge_bending_energy,
    inertia_and_damping_work,
    membrane_energy,
)
from contour_fenicsx.materials import YeohWallParameters
from contour_fenicsx.solvers import JIT_WAIT, NonlinearSolver, SolveReport, SolverOptions
from contour_fenicsx.wall.boundary import boundary_marking, clamped_and_free_facets, outward_sign
from contour_fenicsx.wall.mesh_checks import check_wall_mesh, vertex_geometry_nodes
from contour_fenicsx.wall.options import CLAMPED_MARKER, WallOptions, WallSnapshot
from contour_fenicsx.wall.thickness import ThicknessUpdate, condense_thickness_stretch


class WallModel:
    """Yeoh Kirchhoff-Love shell on a triangle surface mesh (gdim 3).

    Args:
        mesh: Triangle mesh with gdim 3 and P1 geometry, consistently
            oriented, created with ``GhostMode.shared_facet`` when
            distributed (see :func:`~contour_fenicsx.wall.surfaces.surface_mesh`).
        cell_tags: Cell tags (``tags.SAC``, ``tags.PARENT_VESSEL``); kept for
            output and per-region parameters, optional.
        facet_tags: Boundary edge tags; outlet ``k`` is ``OUTLET_BASE + k``.
        parameters: Material and section values (the paper's table by default).
        options: Discretization and boundary options.
        pressure_MPa: Initial follower pressure (mean blood pressure).

    Attributes:
        U: The unknown (see the module docstring for its parts).
        W: Its function space.
        V_u: The collapsed P1 displacement space (for output and state).
        bcs: Dirichlet conditions (clamped outlets, free-edge moments, and
            any added with :meth:`constrain_displacement`).
        constants: Name -> ``fem.Constant`` of every parameter.
        outward_sign: ``+1`` when the cell normals point away from the lumen,
            ``-1`` when they point into it, ``None`` for a surface that
            encloses nothing (a flat sheet).
        ds: Exterior-facet measure over :attr:`boundary_tags` (the input facet
            tags, clamped edges relabelled :data:`CLAMPED_MARKER`); use
            ``model.ds(tag)`` for boundary terms added to the model's forms
            (a form may hold one marking per integral type).
    """

    def __init__(
        self,
        mesh: dolfinx.mesh.Mesh,
        cell_tags: dolfinx.mesh.MeshTags | None = None,
        facet_tags: dolfinx.mesh.MeshTags | None = None,
        *,
        parameters: YeohWallParameters | None = None,
        options: WallOptions | None = None,
        pressure_MPa: float = 0.0,
    ) -> None:
        self.options = o = options or WallOptions()
        self.parameters = parameters or YeohWallParameters()
        if mesh.topology.dim != 2 or mesh.geometry.dim != 3:
            raise InputError(
                f"the wall needs a triangle surface mesh in 3D (tdim 2, gdim 3); got tdim {mesh.topology.dim}, "
                f"gdim {mesh.geometry.dim}")
        if mesh.topology.cell_type != dolfinx.mesh.CellType.triangle:
            raise InputError(f"the wall mesh must be made of triangles, got {mesh.topology.cell_type.name}")
        if mesh.geometry.cmaps[0].degree != 1:
            raise InputError("the wall mesh must have a P1 (flat triangle) geometry")
        self.mesh = mesh
        self.comm = mesh.comm
        self.cell_tags = cell_tags
        self.facet_tags = facet_tags
        tdim = 2
        mesh.topology.create_connectivity(tdim - 1, tdim)
        mesh.topology.create_connectivity(tdim, 0)
        mesh.topology.create_connectivity(0, tdim)
        if o.check_mesh:
            check_wall_mesh(mesh)
        self._vertex_nodes = vertex_geometry_nodes(mesh)
        self._make_constants(pressure_MPa)
        self._make_space()
        self._make_boundary_sets()
        self._pressure_sign = self._decide_pressure_sign()
        self._build_forms()
        self.bcs: list[dolfinx.fem.DirichletBC] = []
        self._make_bcs()
        self._solvers: dict[str, NonlinearSolver] = {}
        self.mode = "static"
        self.time = 0.0
        self.pressure_target = float(pressure_MPa)

    # -- construction ---------------------------------------------------------------
    def _make_constants(self, pressure: float) -> None:
        m = self.mesh
        p = self.parameters
        beta, gamma = damped_newmark_parameters(self.options.rho_inf)

        def c(v):
            return dolfinx.fem.Constant(m, dolfinx.default_scalar_type(v))

        self.constants = {
            "C10": c(p.C10_MPa), "C20": c(p.C20_MPa), "C30": c(p.C30_MPa), "D1": c(p.D1_per_MPa),
            "thickness": c(p.thickness_mm), "density": c(p.density_tonne_mm3),
            "alpha": c(p.rayleigh_alpha_per_s), "beta_rayleigh": c(p.rayleigh_beta_s),
            "pressure": c(pressure), "dt": c(1.0), "newmark_beta": c(beta), "newmark_gamma": c(gamma),
        }
        k = self.constants
        self.coefficients = YeohShellCoefficients(C10=k["C10"], C20=k["C20"], C30=k["C30"], D1=k["D1"],
                                                  thickness=k["thickness"])

    def _make_space(self) -> None:
        o = self.options
        deg = o.degree
        elements = [basix.ufl.element("Lagrange", "triangle", deg, shape=(3,))]
        self._parts = ["u"]
        if o.bending == "hhj":
            elements.append(basix.ufl.element("HHJ", "triangle", deg - 1))
            self._parts.append("sigma")
        self.mixed = len(elements) > 1
        el = basix.ufl.mixed_element(elements) if self.mixed else elements[0]
        self.W = dolfinx.fem.functionspace(self.mesh, el)
        self.U = dolfinx.fem.Function(self.W, name="wall_state")
        if self.mixed:
            self.W_u = self.W.sub(0)
            self.V_u, umap = self.W_u.collapse()
            self._u_map = np.asarray(umap, dtype=np.int32).ravel()
        else:
            self.W_u = self.W
            self.V_u = self.W
            self._u_map = np.arange(len(self.U.x.array), dtype=np.int32)
        self._q_membrane = 1 if deg == 1 else 2
        if o.incompressible:
            self.lambda3 = None
        else:
            Q = dolfinx.fem.functionspace(
                self.mesh, basix.ufl.quadrature_element("triangle", (), degree=self._q_membrane))
            self.lambda3 = dolfinx.fem.Function(Q, name="thickness_stretch")
            self.lambda3.x.array[:] = 1.0
        n = len(self._u_map)
        self.v_n = np.zeros(n)
        self.a_n = np.zeros(n)
        self._fn_u_n = dolfinx.fem.Function(self.V_u, name="u_n")
        self._fn_v_n = dolfinx.fem.Function(self.V_u, name="v_n")
        self._fn_a_n = dolfinx.fem.Function(self.V_u, name="a_n")

    def _make_boundary_sets(self) -> None:
        self.clamped_tags, self.clamped_facets, self.free_facets = clamped_and_free_facets(
            self.mesh, self.facet_tags, self.options.clamped_tags)

    def _decide_pressure_sign(self) -> float:
        self.outward_sign = outward_sign(self.mesh)
        d = self.options.pressure_direction
        if d == "normal":
            return 1.0
        if d == "against_normal":
            return -1.0
        if self.outward_sign is None:
            raise InputError(
                "pressure_direction='outward' needs a surface that encloses a lumen; this one does not (flat or "
                "nearly so): use pressure_direction='normal' or 'against_normal'")
        return self.outward_sign

    def _measures(self):
        o = self.options
        m = self.mesh
        q = 0 if o.degree == 1 else 2
        md = {"quadrature_degree": q}
        dx = ufl.Measure("dx", domain=m, metadata=md)
        dx_mem = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": self._q_membrane})
        dS = ufl.Measure("dS", domain=m, metadata=md)
        self.boundary_tags = boundary_marking(m, self.facet_tags, self.clamped_facets)
        self.ds = ufl.Measure("ds", domain=m, subdomain_data=self.boundary_tags, metadata=md)
        ds = self.ds(CLAMPED_MARKER)
        dx_load = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": o.degree})
        if o.lumped_mass and o.degree == 1:
            dx_mass = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 1, "quadrature_rule": "vertex"})
        else:
            dx_mass = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 2 * o.degree})
        return dx, dx_mem, dS, ds, dx_load, dx_mass

    def _split(self, F):
        parts = ufl.split(F) if self.mixed else (F,)
        return dict(zip(self._parts, parts))

    def _lagrangian(self, U, lam3, measures):
        """Internal Lagrangian (membrane + bending) and stored energy of the state ``(U, lambda3)``."""
        o = self.options
        c = self.coefficients
        dx, dx_mem, dS, ds = measures
        parts = self._split(U)
        u = parts["u"]
        kin = surface_kinematics(self.mesh, u)
        conormal = ufl.FacetNormal(self.mesh)
        w_mem = membrane_energy(kin, c, lam3)
        L = w_mem * dx_mem
        energy = w_mem * dx_mem
        if o.bending == "hhj":
            sigma = parts["sigma"]
            L += hhj_bending_lagrangian(kin, u, sigma, c, conormal, dx=dx, dS=dS, ds_clamped=ds,
                                        incompressible=o.incompressible, element_term=o.degree > 1)
            energy += bending_complementary_energy(sigma, c, incompressible=o.incompressible) * dx
        elif o.bending == "hinge":
            hb = hinge_bending_energy(kin, c, self.mesh, conormal, dS=dS, ds_clamped=ds,
                                      incompressible=o.incompressible)
            L += hb
            energy += hb
        return L, energy, kin, w_mem

    def _build_forms(self) -> None:
        k = self.constants
        dx, dx_mem, dS, ds, dx_load, dx_mass = self._measures()
        self._test = ufl.TestFunction(self.W)
        dU = ufl.TrialFunction(self.W)
        v = self._split(self._test)["u"]
        test_u = self._u_direction(v)  # tests only the displacement rows
        lam = None if self.lambda3 is None else ufl.variable(self.lambda3)
        L, self.energy_form, kin, w_mem = self._lagrangian(self.U, lam, (dx, dx_mem, dS, ds))
        self.kinematics = kin
        u = self._split(self.U)["u"]
        self.F_internal = ufl.derivative(L, self.U, self._test)
        F_int_u = ufl.derivative(L, self.U, test_u)
        if lam is not None:
            assert self.lambda3 is not None  # lam is its ufl.variable
            # condensed thickness stretch: K = K_uu - K_ul K_ll^-1 K_lu at each quadrature point
            w_l = ufl.diff(w_mem, lam)
            w_ll = ufl.diff(w_l, lam)
            self._lambda_newton = dolfinx.fem.Expression(
                ufl.as_vector([w_l, w_ll]), self.lambda3.function_space.element.interpolation_points)

            def tangent(F, test):
                return ufl.derivative(F, self.U, dU) - ufl.derivative(w_l, self.U, test) * ufl.derivative(
                    w_l, self.U, dU) / w_ll * dx_mem
        else:
            def tangent(F, test):
                return ufl.derivative(F, self.U, dU)
        self.F_pressure_unit = follower_pressure_work(kin, v, 1.0, self._pressure_sign) * dx_load
        self.volume_form = self._pressure_sign * enclosed_volume_density(kin) * dx_load
        self.F_static = self.F_internal - k["pressure"] * self.F_pressure_unit
        self.J_static = tangent(self.F_internal, self._test) - k["pressure"] * ufl.derivative(
            self.F_pressure_unit, self.U, dU)
        # dynamics: Newmark on u; Rayleigh damping C v = alpha M v + beta K v. With the Newmark velocity
        # v = g/(b dt) (u - u_n) + c_v v_n + c_a a_n, the stiffness part is taken as
        # beta [g/(b dt) (F(U) - F(U_n)) + K(U_n) (c_v v_n + c_a a_n)] on the displacement rows:
        # exactly beta K v for a linear wall, the secant of F over the step otherwise.
        dt, nb, ng = k["dt"], k["newmark_beta"], k["newmark_gamma"]
        acc = newmark_acceleration(u - self._fn_u_n, self._fn_v_n, self._fn_a_n, dt, nb)
        vel = newmark_velocity(acc, self._fn_v_n, self._fn_a_n, dt, ng)
        inertia = inertia_and_damping_work(acc, vel, v, density=k["density"], thickness=k["thickness"],
                                           alpha=k["alpha"]) * dx_mass
        self.U_n = dolfinx.fem.Function(self.W, name="wall_state_n")
        self.lambda3_n = None
        lam_n = None
        if self.lambda3 is not None:
            self.lambda3_n = dolfinx.fem.Function(self.lambda3.function_space, name="thickness_stretch_n")
            self.lambda3_n.x.array[:] = 1.0
            lam_n = ufl.variable(self.lambda3_n)
        L_n, _, _, w_mem_n = self._lagrangian(self.U_n, lam_n, (dx, dx_mem, dS, ds))
        F_int_u_n = ufl.derivative(L_n, self.U_n, test_u)

        def k_n_times(f):  # condensed K(U_n) f on the displacement rows, f a P1 Function
            d = self._u_direction(f)
            out = ufl.derivative(F_int_u_n, self.U_n, d)
            if lam_n is not None:
                w_l_n = ufl.diff(w_mem_n, lam_n)
                out -= ufl.derivative(w_l_n, self.U_n, test_u) * ufl.derivative(w_l_n, self.U_n, d) / ufl.diff(
                    w_l_n, lam_n) * dx_mem
            return out

        c_u = ng / (nb * dt)
        beta = k["beta_rayleigh"]
        self.F_dynamic = self.F_static + inertia + beta * (
            c_u * (F_int_u - F_int_u_n) + (1 - ng / nb) * k_n_times(self._fn_v_n)
            + dt * (1 - ng / (2 * nb)) * k_n_times(self._fn_a_n))
        self.J_dynamic = self.J_static + ufl.derivative(inertia, self.U, dU) + beta * c_u * tangent(F_int_u, test_u)
        self.kinetic_energy_form = 0.5 * k["density"] * k["thickness"] * ufl.dot(self._fn_v_n, self._fn_v_n) \
            * dx_mass

    def _u_direction(self, w):
        """A direction in the mixed space that moves only the displacement part."""
        if not self.mixed:
            return w
        n = self.U.ufl_shape[0]
        return ufl.as_vector([w[0], w[1], w[2]] + [0] * (n - 3))

    # -- condensed thickness stretch -----------------------------------------------------
    def update_thickness_stretch(self, *, max_iterations: int = 50, tol: float = 1e-13) -> int:
        """Solve ``dW/dlambda3 = 0`` at every local quadrature point for the current ``U``.

        See :func:`~contour_fenicsx.wall.thickness.condense_thickness_stretch`;
        returns the iterations used (0 when incompressible).
        """
        if self.lambda3 is None:
            return 0
        return condense_thickness_stretch(self.mesh, self.lambda3, self._lambda_newton,
                                          max_iterations=max_iterations, tol=tol)

    def contributions(self) -> list:
        """Non-UFL hooks a Newton solver of a system containing this wall must run.

        Pass them (with any others) as ``contributions=`` of
        :class:`~contour_fenicsx.solvers.NonlinearSolver`; they add nothing
        to the residual or matrix, they update the condensed thickness
        stretch from each new iterate.
        """
        return [] if self.lambda3 is None else [ThicknessUpdate(self.update_thickness_stretch)]

    def _make_bcs(self) -> None:
        if self.comm.allreduce(len(self.clamped_facets), op=MPI.SUM):
            self.constrain_displacement(facets=self.clamped_facets)
        if "sigma" in self._parts:
            k = self._parts.index("sigma")
            Vs, _ = self.W.sub(k).collapse()
            dofs = dolfinx.fem.locate_dofs_topological((self.W.sub(k), Vs), 1, self.free_facets)
            zero = dolfinx.fem.Function(Vs)
            self.bcs.append(dolfinx.fem.dirichletbc(zero, dofs, self.W.sub(k)))

    # -- conditions and loads ----------------------------------------------------------
    def constrain_displacement(
        self,
        *,
        facets: np.ndarray | None = None,
        vertices: np.ndarray | None = None,
        components: tuple[int, ...] = (0, 1, 2),
        value: dolfinx.fem.Constant | float = 0.0,
    ) -> list[dolfinx.fem.DirichletBC]:
        """Fix displacement components on boundary ``facets`` or on ``vertices`` (local indices).

        ``value`` (a scalar, or a ``fem.Constant`` to change it without new
        conditions) applies to every listed component. Call before creating
        the solver (:meth:`solver`), or call :meth:`reset_solvers` after.
        Returns the new conditions (also appended to :attr:`bcs`).
        """
        if (facets is None) == (vertices is None):
            raise InputError("constrain_displacement: give exactly one of facets or vertices")
        dim, ents = (1, facets) if facets is not None else (0, vertices)
        ents = np.asarray(ents, dtype=np.int32)
        if not isinstance(value, dolfinx.fem.Constant):
            value = dolfinx.fem.Constant(self.mesh, dolfinx.default_scalar_type(value))
        new = []
        for comp in components:
            if comp not in (0, 1, 2):
                raise InputError(f"displacement component must be 0, 1 or 2, got {comp}")
            sub = self.W_u.sub(comp)
            dofs = dolfinx.fem.locate_dofs_topological(sub, dim, ents)
            new.append(dolfinx.fem.dirichletbc(value, dofs, sub))
        self.bcs.extend(new)
        return new

    def set_pressure(self, pressure_MPa: float) -> None:
        """Set the follower pressure (MPa) pushing in ``options.pressure_direction``."""
        self.constants["pressure"].value = float(pressure_MPa)

    @property
    def pressure(self) -> float:
        """The current follower pressure (MPa)."""
        return float(self.constants["pressure"].value)

    def set_parameters(self, parameters: YeohWallParameters) -> None:
        """Change material values in place (no recompilation)."""
        if parameters.C10_MPa <= 0:
            raise InputError("C10_MPa must be > 0")
        self.parameters = parameters
        k = self.constants
        for name, val in (("C10", parameters.C10_MPa), ("C20", parameters.C20_MPa), ("C30", parameters.C30_MPa),
                          ("D1", parameters.D1_per_MPa), ("thickness", parameters.thickness_mm),
                          ("density", parameters.density_tonne_mm3), ("alpha", parameters.rayleigh_alpha_per_s),
                          ("beta_rayleigh", parameters.rayleigh_beta_s)):
            k[name].value = float(val)

    def set_time_step(self, dt_s: float) -> None:
        """Set the Newmark step (s) used by the dynamic forms."""
        if not dt_s > 0:
            raise InputError(f"time step must be > 0, got {dt_s}")
        self.constants["dt"].value = float(dt_s)

    # -- forms for coupled solvers --------------------------------------------------------
    def residual_form(self, *, dynamic: bool = False) -> ufl.Form:
        """Residual of the wall (N): static or Newmark-dynamic with Rayleigh damping."""
        return self.F_dynamic if dynamic else self.F_static

    def jacobian_form(self, *, dynamic: bool = False) -> ufl.Form:
        """Jacobian block ``dF/dU`` (the dynamic one omits only ``dK/dU v`` of the beta damping)."""
        return self.J_dynamic if dynamic else self.J_static

    # -- dof layout for contact -------------------------------------------------------------
    def translation_dofs(self) -> np.ndarray:
        """``(n_local_vertices, 3)`` indices into ``U.x.array`` of each vertex's displacement.

        Rows follow the local vertex numbering of ``mesh.topology`` (owned
        vertices first, then ghosts); columns are x, y, z.
        """
        if getattr(self, "_tdofs", None) is None:
            m = self.mesh
            c2v = m.topology.connectivity(2, 0)
            nv = m.topology.index_map(0).size_local + m.topology.index_map(0).num_ghosts
            nc = m.topology.index_map(2).size_local + m.topology.index_map(2).num_ghosts
            out = np.full((nv, 3), -1, dtype=np.int32)
            cells_v = c2v.array.reshape(nc, 3)
            for comp in range(3):
                dm = self.W_u.sub(comp).dofmap
                cd = np.asarray(dm.list)[:nc, :3]
                out[cells_v.ravel(), comp] = cd.ravel()
            if np.any(out < 0):
                raise RuntimeError("translation_dofs: a vertex has no displacement dof")
            self._tdofs = out
        return self._tdofs

    def triangles(self) -> np.ndarray:
        """``(n_local_cells, 3)`` local vertex indices of each triangle (owned cells first), in cell orientation."""
        m = self.mesh
        nc = m.topology.index_map(2).size_local + m.topology.index_map(2).num_ghosts
        return m.topology.connectivity(2, 0).array.reshape(nc, 3)

    def cell_normals(self, *, current: bool = True) -> np.ndarray:
        """``(n_local_cells, 3)`` unit normals of the (current or reference) triangles, in cell orientation.

        Multiply by :attr:`outward_sign` for normals pointing away from the lumen.
        """
        x = self.vertex_positions() if current else self.reference_vertex_positions()
        p = x[self.triangles()]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return n / np.linalg.norm(n, axis=1)[:, None]

    def reference_vertex_positions(self) -> np.ndarray:
        """``(n_local_vertices, 3)`` reference positions (mm)."""
        return self.mesh.geometry.x[self._vertex_nodes]

    def vertex_positions(self) -> np.ndarray:
        """``(n_local_vertices, 3)`` current mid-surface positions ``X + u`` (mm)."""
        return self.reference_vertex_positions() + self.U.x.array[self.translation_dofs()]

    def displacement(self) -> dolfinx.fem.Function:
        """The mid-surface displacement as a P1 vector Function (a copy)."""
        f = dolfinx.fem.Function(self.V_u, name="displacement")
        f.x.array[:] = self.U.x.array[self._u_map]
        return f

    def thickness_stretch(self) -> np.ndarray | None:
        """Local array of the condensed ``lambda3`` per quadrature point (None when incompressible)."""
        return None if self.lambda3 is None else self.lambda3.x.array.copy()

    # -- scalar outputs -----------------------------------------------------------------------
    def _assemble_scalar(self, form) -> float:
        key = id(form)
        if not hasattr(self, "_scalar_forms"):
            self._scalar_forms: dict[int, dolfinx.fem.Form] = {}
        if key not in self._scalar_forms:
            self._scalar_forms[key] = dolfinx.fem.form(form, jit_options=JIT_WAIT)
        return self.comm.allreduce(dolfinx.fem.assemble_scalar(self._scalar_forms[key]), op=MPI.SUM)

    def strain_energy(self) -> float:
        """Elastic energy (N mm) at the current state (membrane + bending)."""
        self.update_thickness_stretch()
        return self._assemble_scalar(self.energy_form)

    def enclosed_volume(self) -> float:
        """Volume enclosed by the current surface (mm^3; closed surfaces only)."""
        return self._assemble_scalar(self.volume_form)

    def enclosed_volume_form(self, *, axis: npt.ArrayLike | None = None,
                             origin: Sequence[float] | None = None) -> ufl.Form:
        """Form of the enclosed volume (mm^3): closed surface, or a tube along ``axis`` (see forms)."""
        d = self.options.degree
        dxl = ufl.Measure("dx", domain=self.mesh, metadata={"quadrature_degree": d})
        ax = None if axis is None else ufl.as_vector([float(a) for a in np.asarray(axis, float) / np.linalg.norm(axis)])
        org = None if origin is None else ufl.as_vector([float(a) for a in origin])
        return self._pressure_sign * enclosed_volume_density(self.kinematics, axis=ax, origin=org) * dxl

    def static_residual_array(self) -> np.ndarray:
        """Owned entries of the static residual (no Dirichlet rows applied) at the current state.

        Internal minus external nodal forces (N); at equilibrium the entries on
        constrained dofs are minus the reaction forces.
        """
        self.update_thickness_stretch()
        if getattr(self, "_F_static_compiled", None) is None:
            self._F_static_compiled = dolfinx.fem.form(self.F_static, jit_options=JIT_WAIT)
        b = dolfinx.fem.petsc.assemble_vector(self._F_static_compiled)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)  # type: ignore[arg-type]  # stubs: enums are int
        out = b.array_r.copy()
        b.destroy()
        return out

    def displacement_values(self, values: np.ndarray) -> np.ndarray:
        """The displacement part of an array on the wall's space (``U.x.array`` layout)."""
        return values[self._u_map]

    def kinetic_energy(self, *, velocity: np.ndarray | None = None) -> float:
        """Kinetic energy (N mm) of the committed velocity, or of ``velocity``.

        ``velocity``: values on the displacement space (``U.x.array[u_map]``
        layout, mm/s), for example an increment over its step.
        """
        if velocity is None:
            return self._assemble_scalar(self.kinetic_energy_form)
        if getattr(self, "_fn_v_other", None) is None:
            self._fn_v_other = dolfinx.fem.Function(self.V_u, name="velocity")
            k = self.constants
            dx_mass = self._measures()[-1]
            self._kinetic_form_v = 0.5 * k["density"] * k["thickness"] * ufl.dot(
                self._fn_v_other, self._fn_v_other) * dx_mass
        self._fn_v_other.x.array[:] = velocity
        return self._assemble_scalar(self._kinetic_form_v)

    # -- solving ------------------------------------------------------------------------------
    def solver(self, *, dynamic: bool = False, options: SolverOptions | None = None) -> NonlinearSolver:
        """The Newton solver of the wall alone (created once per mode).

        Default: MUMPS; its symmetric-indefinite LDL^T when the tangent is
        symmetric (no free boundary edge: the follower pressure is then
        conservative), LU otherwise.
        """
        key = "dynamic" if dynamic else "static"
        if key not in self._solvers:
            opts = options
            if opts is None:
                extra = {} if self.has_free_boundary else {"pc_type": "cholesky"}
                opts = SolverOptions(linear_solver=self.options.linear_solver, atol=1e-9, rtol=1e-9,
                                     petsc_options=extra)
            if opts.linear_solver == "lu" and self.mixed:
                opts = replace(opts, linear_solver="mumps")
            self._solvers[key] = NonlinearSolver(
                self.residual_form(dynamic=dynamic), self.U, J=[[self.jacobian_form(dynamic=dynamic)]],
                bcs=self.bcs, contributions=self.contributions(), options=opts, prefix=f"wall_{key}_{id(self)}_")
        return self._solvers[key]

    @property
    def has_free_boundary(self) -> bool:
        """Whether some boundary edge is not clamped (then the pressure tangent is not symmetric)."""
        return self.comm.allreduce(len(self.free_facets), op=MPI.SUM) > 0

    def reset_solvers(self) -> None:
        """Forget the built solvers (after adding conditions)."""
        for s in self._solvers.values():
            s.destroy()
        self._solvers = {}

    def solve(self, *, dynamic: bool = False) -> SolveReport:
        """One Newton solve from the current state."""
        return self.solver(dynamic=dynamic).solve()

    # -- Steppable ---------------------------------------------------------------------------
    def snapshot(self) -> WallSnapshot:
        """Everything needed to come back to the current state (current and committed)."""
        def cp(f):
            return None if f is None else f.x.array.copy()

        return WallSnapshot(U=cp(self.U), lambda3=cp(self.lambda3), U_n=cp(self.U_n), lambda3_n=cp(self.lambda3_n),
                            v_n=self.v_n.copy(), a_n=self.a_n.copy(), pressure=self.pressure, time=self.time,
                            mode=self.mode)

    def restore(self, snapshot: WallSnapshot) -> None:
        """Return to a :meth:`snapshot`."""
        for f, a in ((self.U, snapshot.U), (self.lambda3, snapshot.lambda3), (self.U_n, snapshot.U_n),
                     (self.lambda3_n, snapshot.lambda3_n)):
            if f is not None:
                f.x.array[:] = a
        self.v_n[:] = snapshot.v_n
        self.a_n[:] = snapshot.a_n
        self._push_state()
        self.set_pressure(snapshot.pressure)
        self.time = snapshot.time
        self.mode = snapshot.mode

    @property
    def u_n(self) -> np.ndarray:
        """Committed displacement (local array of :attr:`V_u`)."""
        return self.U_n.x.array[self._u_map]

    def _push_state(self) -> None:
        self._fn_u_n.x.array[:] = self.U_n.x.array[self._u_map]
        self._fn_v_n.x.array[:] = self.v_n
        self._fn_a_n.x.array[:] = self.a_n

    def set_velocity(self, velocity: np.ndarray, acceleration: np.ndarray | None = None) -> None:
        """Set the committed velocity (and acceleration) as local arrays of :attr:`V_u` (mm/s, mm/s^2)."""
        self.v_n[:] = velocity
        self.a_n[:] = 0.0 if acceleration is None else acceleration
        self._push_state()

    def step(self, t: float, dt: float) -> SolveReport:
        """Solve for time (dynamic) or load factor (static; pressure = t * pressure_target)."""
        if self.mode == "dynamic":
            self.set_time_step(dt)
            return self.solve(dynamic=True)
        self.set_pressure(t * self.pressure_target)
        return self.solve(dynamic=False)

    def check(self, report: SolveReport) -> str | None:
        """Reject states with a collapsed thickness (nearly incompressible material)."""
        if self.lambda3 is not None:
            lam = self.lambda3.x.array
            bad = self.comm.allreduce(int(np.sum(~(lam > 0))), op=MPI.SUM)
            if bad:
                return f"{bad} points with thickness stretch <= 0"
        return None

    def commit(self, t: float, dt: float) -> None:
        """Accept the solved state: advance the Newmark history (dynamic mode) and the committed state."""
        u_new = self.U.x.array[self._u_map]
        if self.mode == "dynamic":
            nb = float(self.constants["newmark_beta"].value)
            ng = float(self.constants["newmark_gamma"].value)
            self.v_n, self.a_n = newmark_update(u_new - self.u_n, self.v_n, self.a_n, dt, nb, ng)
        self.U_n.x.array[:] = self.U.x.array
        if self.lambda3 is not None and self.lambda3_n is not None:  # both or neither
            self.lambda3_n.x.array[:] = self.lambda3.x.array
        self._push_state()
        self.time = t

    def start_dynamics(self) -> None:
        """Switch :meth:`step` to Newmark time stepping; the current state becomes the committed one."""
        self.mode = "dynamic"
        self.update_thickness_stretch()
        self.U_n.x.array[:] = self.U.x.array
        if self.lambda3 is not None and self.lambda3_n is not None:  # both or neither
            self.lambda3_n.x.array[:] = self.lambda3.x.array
        self._push_state()

    def parameter_summary(self) -> dict[str, Any]:
        """Values of the parameters and options (for result files)."""
        p = self.parameters
        return {
            "C10_MPa": p.C10_MPa, "C20_MPa": p.C20_MPa, "C30_MPa": p.C30_MPa, "D1_per_MPa": p.D1_per_MPa,
            "thickness_mm": p.thickness_mm, "density_tonne_mm3": p.density_tonne_mm3,
            "rayleigh_alpha_per_s": p.rayleigh_alpha_per_s, "rayleigh_beta_s": p.rayleigh_beta_s,
            "degree": self.options.degree, "bending": self.options.bending,
            "incompressible": self.options.incompressible, "clamped_tags": list(self.clamped_tags),
        }


__all__ = ["CLAMPED_MARKER", "WallModel", "WallOptions", "WallSnapshot"]
