"""Superelastic Nitinol wires: the Auricchio-type section law inside a BeamModel.

:class:`SuperelasticWires` couples :class:`~contour_fenicsx.nitinol.SuperelasticWireSections`
(fibre return maps, Numba) to a :class:`~contour_fenicsx.beam.BeamModel` at its
stiffness quadrature points. Before every assembly it evaluates the section
strains ``(Gamma_1, K_2, K_3)`` of the current iterate, runs the section
update from the committed fibre history, and writes

* the consistent 3 x 3 section tangent over ``(Gamma_1, K_2, K_3)`` into the
  model's section stiffness (quadrature fields ``C_N[0]``, ``C_M[1:, 1:]`` and
  the force-moment coupling ``C_NM[0, 1:]``; an asymmetrically transformed
  section couples axial force and bending), and
* inelastic strains ``Gamma_p``, ``K_p`` such that ``C (strain - p)`` equals
  the section's resultants ``(N, M_2, M_3)`` exactly.

So the residual is exactly the superelastic one and the Jacobian is the
consistent one (Newton converges quadratically through the plateaus). Shear
and torsion stay elastic with the austenite moduli. The fibre history advances only in
``commit()`` (called by the model's own ``commit``), so cut steps restore it.
"""

from __future__ import annotations

from typing import Any

import dolfinx
import numpy as np
from petsc4py import PETSc

from contour_fenicsx.beam.fields import QuadratureField, flatten
from contour_fenicsx.beam.model import BeamModel
from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters
from contour_fenicsx.nitinol import SuperelasticWireSections
from contour_fenicsx.solvers import NonlinearSolver


class SuperelasticWires:
    """Superelastic axial/bending response of every wire of a beam model.

    Args:
        model: The beam model (elastic section constants are kept for shear
            and torsion).
        diameter_mm: Wire diameter (as the model's section).
        params: Nitinol parameters (the paper's table by default).
        n_radial, n_angular: Fibres per section (polar Gauss quadrature).
        min_tangent_ratio: Lower bound of the tangent used in the Jacobian,
            as a fraction of the elastic value (keeps Newton well posed on
            the plateaus; the residual is unaffected).
    """

    pattern_version = 0
    adds_entries = False

    def __init__(self, model: BeamModel, *, diameter_mm: float, params: NitinolParameters | None = None,
                 n_radial: int = 3, n_angular: int = 8, min_tangent_ratio: float = 1e-3) -> None:
        if not (0.0 < min_tangent_ratio <= 1.0):
            raise InputError(f"min_tangent_ratio must lie in (0, 1], got {min_tangent_ratio}")
        self.model = model
        self.params = params or NitinolParameters()
        Qref = model.Lambda_n
        mesh = model.mesh
        self.n_cells, self.n_points = len(Qref.cells), Qref.n_points
        self.sections = SuperelasticWireSections(
            self.n_cells * self.n_points, diameter_mm=diameter_mm, params=self.params,
            n_radial=n_radial, n_angular=n_angular,
        )
        A = float(self.sections.fw.sum())
        I = float(np.sum(self.sections.fw * self.sections.fz**2))
        self.elastic = np.array([self.params.E_A_MPa * A, self.params.E_A_MPa * I, self.params.E_A_MPa * I])
        s = model.section
        if not np.allclose(self.elastic, [s.C_N[0], s.C_M[1], s.C_M[2]], rtol=1e-6):
            raise InputError(
                "SuperelasticWires: the beam section must be BeamSection.circular(d, material) with the same "
                f"diameter and E_A (section EA, EI = {s.C_N[0]:.6g}, {s.C_M[1]:.6g}; law {self.elastic[0]:.6g}, "
                f"{self.elastic[1]:.6g})"
            )
        self.min_tangent = min_tangent_ratio * self.elastic
        q = model.q_stiffness
        self.C_N = QuadratureField(mesh, q, (3,), "C_N_superelastic")
        self.C_M = QuadratureField(mesh, q, (3, 3), "C_M_superelastic")
        self.C_NM = QuadratureField(mesh, q, (3, 3), "C_NM_superelastic")
        self.C_N.assign(np.asarray(s.C_N, dtype=float))
        self.C_M.assign(np.diag(np.asarray(s.C_M, dtype=float)))
        self.C_NM.assign(np.zeros((3, 3)))
        model.set_section_stiffness(C_N=self.C_N.function, C_M=self.C_M.function, C_NM=self.C_NM.function)
        G, K, _ = model.strains()
        self._strain_expr = Qref.expression(flatten(G, K))
        self._fraction = QuadratureField(mesh, q, (), "martensite_fraction")
        #: The layout of the fibre histories as data (:meth:`state_arrays`): one value per fibre and point.
        self._fibres = QuadratureField(mesh, q, (len(self.sections.fw),), "fibre_history")
        self._prepared: np.ndarray | None = None  # the section strains the fields were last updated at
        model.add_constitutive_hook(self)

    # -- Contribution protocol (fields only) -------------------------------------------
    def setup(self, solver: NonlinearSolver) -> None:
        """Nothing to set up: the hook only updates fields."""

    def sparsity(self) -> None:
        """No couplings beyond the finite element pattern."""
        return None

    def add_residual(self, b: PETSc.Vec) -> None:
        """No residual entries (the fields enter the forms)."""

    def add_jacobian(self, A: PETSc.Mat) -> None:
        """No Jacobian entries (the fields enter the forms)."""

    def prepare(self) -> None:
        """Update tangent and inelastic strains from the current iterate.

        The solver prepares its contributions before the residual and again
        before the Jacobian of the same iterate: when the section strains are
        those of the last update (and neither :meth:`commit` nor
        :meth:`restore` came between), the fields are already set.
        """
        e = self.model.Lambda_n.evaluate(self._strain_expr).reshape(self.n_cells, self.n_points, 6)
        sec = np.stack([e[..., 0], e[..., 4], e[..., 5]], axis=-1).reshape(-1, 3)
        if self._prepared is not None and np.array_equal(sec, self._prepared):
            return
        self._prepared = None
        resp = self.sections.evaluate(sec)
        C = resp.tangent.copy()
        d = np.einsum("qii->qi", C)
        d += np.maximum(self.min_tangent - d, 0.0)  # keep the tangent well posed on flat plateaus
        p = sec - np.linalg.solve(C, resp.stress[..., None])[..., 0]
        shape = (self.n_cells, self.n_points)
        CN = self.C_N.values.reshape(-1, 3)
        CN[:, 0] = C[:, 0, 0]
        self.C_N.assign(CN.reshape(*shape, 3))
        CM = self.C_M.values.reshape(-1, 3, 3)
        CM[:, 1:, 1:] = C[:, 1:, 1:]
        self.C_M.assign(CM.reshape(*shape, 3, 3))
        CNM = np.zeros((len(C), 3, 3))
        CNM[:, 0, 1:] = C[:, 0, 1:]
        self.C_NM.assign(CNM.reshape(*shape, 3, 3))
        Gp = np.zeros((len(p), 3))
        Kp = np.zeros((len(p), 3))
        Gp[:, 0] = p[:, 0]
        Kp[:, 1:] = p[:, 1:]
        self.model.Gamma_p.assign(Gp.reshape(self.n_cells, self.n_points, 3))
        self.model.K_p.assign(Kp.reshape(self.n_cells, self.n_points, 3))
        self._prepared = sec

    # -- history ----------------------------------------------------------------------
    def commit(self) -> None:
        """Advance the fibre history to the current (converged) state."""
        self.prepare()
        self.sections.commit()
        self._prepared = None  # (the history changed)
        self._fraction.assign(self.sections.martensite_fraction().reshape(self.n_cells, self.n_points))

    def snapshot(self) -> tuple[Any, np.ndarray, list[np.ndarray]]:
        """Committed fibre history and fields."""
        return (self.sections.snapshot(), self._fraction.function.x.array.copy(),
                [f.function.x.array.copy() for f in (self.C_N, self.C_M, self.C_NM)])

    def restore(self, snap: tuple[Any, np.ndarray, list[np.ndarray]]) -> None:
        """Return to a snapshot."""
        hist, frac, tangents = snap
        self._prepared = None
        self.sections.restore(hist)
        self._fraction.function.x.array[:] = frac
        for f, arr in zip((self.C_N, self.C_M, self.C_NM), tangents):
            f.function.x.array[:] = arr

    def martensite_fraction(self) -> np.ndarray:
        """Committed area-averaged martensite fraction, ``(cells, points)``."""
        return self.sections.martensite_fraction().reshape(self.n_cells, self.n_points)

    def fibre_martensite_fraction(self) -> np.ndarray:
        """Committed martensite fraction of every fibre, ``(cells, points, fibres)``."""
        return self.sections.xi.reshape(self.n_cells, self.n_points, -1).copy()

    # -- the committed state as data (checkpoints) ---------------------------------------
    def state_fields(self) -> dict[str, QuadratureField]:
        """The quadrature field whose function layout each array of :meth:`state_arrays` has.

        ``fibre_xi``, ``fibre_sense``, ``fibre_sigma``: the fibre histories (martensite fraction, sense of
        the transformation, stress), one value per fibre at each point; ``C_N``, ``C_M``, ``C_NM``: the
        section tangent of the committed state; ``martensite_fraction``: its area average. Keyed by the
        fields' dofs (cell, point, component), the arrays restore on any partition.
        """
        f = self._fibres
        return {"fibre_xi": f, "fibre_sense": f, "fibre_sigma": f, "C_N": self.C_N, "C_M": self.C_M,
                "C_NM": self.C_NM, "martensite_fraction": self._fraction}

    def state_arrays(self, snap: tuple[Any, np.ndarray, list[np.ndarray]] | None = None) -> dict[str, np.ndarray]:
        """A :meth:`snapshot` (default: the committed state) as flat arrays in the layouts of :meth:`state_fields`."""
        hist, frac, tangents = self.snapshot() if snap is None else snap
        f = self._fibres
        out: dict[str, np.ndarray] = {}
        for name, h in zip(("fibre_xi", "fibre_sense", "fibre_sigma"), hist):
            a = np.zeros_like(f.function.x.array)
            a.reshape(-1, f.size)[f.dofs] = np.asarray(h).reshape(len(f.cells), f.n_points, f.size)
            out[name] = a
        for name, t in zip(("C_N", "C_M", "C_NM"), tangents):
            out[name] = np.array(t, copy=True)
        out["martensite_fraction"] = np.array(frac, copy=True)
        return out

    def snapshot_from_arrays(self, arrays: dict[str, np.ndarray]) -> tuple[Any, np.ndarray, list[np.ndarray]]:
        """The :meth:`snapshot` of :meth:`state_arrays` ``arrays`` (every local entry given, ghosts included)."""
        f = self._fibres
        hist = tuple(np.asarray(arrays[n], dtype=float).reshape(-1, f.size)[f.dofs].reshape(-1).copy()
                     for n in ("fibre_xi", "fibre_sense", "fibre_sigma"))
        return (hist, np.asarray(arrays["martensite_fraction"], dtype=float).copy(),
                [np.asarray(arrays[n], dtype=float).copy() for n in ("C_N", "C_M", "C_NM")])

    @property
    def martensite_field(self) -> dolfinx.fem.Function:
        """The committed martensite fraction as a quadrature Function (for output)."""
        return self._fraction.function


__all__ = ["SuperelasticWires"]
