"""Cross-section properties of a beam (stiffness and inertia per unit length).

Units: N, mm, tonne/mm^3, so stiffnesses are N (EA, GA) and N mm^2 (GJ, EI),
mass per length tonne/mm and rotational inertia per length tonne mm.
Material frame: ``e1`` along the wire, ``e2`` the reference normal, ``e3``
their cross product; ``EI2`` is the bending stiffness about ``e2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters


def _check_positive(owner: str, **values: float) -> None:
    for name, v in values.items():
        ok = isinstance(v, (int, float)) and math.isfinite(v) and v > 0
        if not ok:
            raise InputError(f"{owner}: {name} must be a positive finite number, got {v!r}")


def _check_nonnegative(owner: str, **values: float) -> None:
    for name, v in values.items():
        ok = isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
        if not ok:
            raise InputError(f"{owner}: {name} must be a finite number >= 0, got {v!r}")


def circular_shear_coefficient(nu: float) -> float:
    """Cowper's shear coefficient of a solid circular section, ``6(1+nu)/(7+6nu)``."""
    return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)


@dataclass(frozen=True)
class BeamSection:
    """Section stiffness ``C_N = diag(EA, GA2, GA3)``, ``C_M = diag(GJ, EI2, EI3)`` and inertia.

    Attributes:
        EA_N: Axial stiffness.
        GA2_N, GA3_N: Shear stiffnesses (shear coefficient included).
        GJ_Nmm2: Torsional stiffness.
        EI2_Nmm2, EI3_Nmm2: Bending stiffnesses about ``e2`` and ``e3``.
        rhoA_tonne_per_mm: Mass per unit length (0 allowed for statics).
        rhoJ_tonne_mm: Rotational inertia per unit length about
            ``(e1, e2, e3)`` (polar, then the two bending axes).
        label: Free text for reports.
    """

    EA_N: float
    GA2_N: float
    GA3_N: float
    GJ_Nmm2: float
    EI2_Nmm2: float
    EI3_Nmm2: float
    rhoA_tonne_per_mm: float = 0.0
    rhoJ_tonne_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    label: str = ""

    def __post_init__(self) -> None:
        _check_positive(
            "BeamSection", EA_N=self.EA_N, GA2_N=self.GA2_N, GA3_N=self.GA3_N, GJ_Nmm2=self.GJ_Nmm2,
            EI2_Nmm2=self.EI2_Nmm2, EI3_Nmm2=self.EI3_Nmm2,
        )
        _check_nonnegative("BeamSection", rhoA_tonne_per_mm=self.rhoA_tonne_per_mm)
        if len(self.rhoJ_tonne_mm) != 3:
            raise InputError("BeamSection: rhoJ_tonne_mm needs 3 values (polar, e2, e3)")
        _check_nonnegative("BeamSection", **{f"rhoJ_tonne_mm[{i}]": v for i, v in enumerate(self.rhoJ_tonne_mm)})

    @property
    def C_N(self) -> tuple[float, float, float]:
        """Diagonal of the force stiffness (N)."""
        return (self.EA_N, self.GA2_N, self.GA3_N)

    @property
    def C_M(self) -> tuple[float, float, float]:
        """Diagonal of the moment stiffness (N mm^2)."""
        return (self.GJ_Nmm2, self.EI2_Nmm2, self.EI3_Nmm2)

    @property
    def isotropic(self) -> bool:
        """True when the section responds alike about every transverse axis."""
        return math.isclose(self.GA2_N, self.GA3_N, rel_tol=1e-12) and math.isclose(
            self.EI2_Nmm2, self.EI3_Nmm2, rel_tol=1e-12
        ) and math.isclose(self.rhoJ_tonne_mm[1], self.rhoJ_tonne_mm[2], rel_tol=1e-12, abs_tol=0.0)

    @property
    def has_inertia(self) -> bool:
        """True when mass and all rotational inertias are positive (needed for dynamics)."""
        return self.rhoA_tonne_per_mm > 0 and all(v > 0 for v in self.rhoJ_tonne_mm)

    @classmethod
    def circular(
        cls,
        diameter_mm: float,
        material: NitinolParameters | None = None,
        *,
        shear_coefficient: float | None = None,
    ) -> BeamSection:
        """A solid round wire of the austenite's elastic constants.

        Args:
            diameter_mm: Wire diameter.
            material: Elastic constants and density (``E_A_MPa``, ``nu_A``,
                ``density_tonne_mm3``); the paper's Nitinol by default.
            shear_coefficient: Defaults to Cowper's ``6(1+nu)/(7+6nu)``.
        """
        m = material if material is not None else NitinolParameters()
        _check_positive("BeamSection.circular", diameter_mm=diameter_mm)
        E, nu, rho = m.E_A_MPa, m.nu_A, m.density_tonne_mm3
        k = circular_shear_coefficient(nu) if shear_coefficient is None else shear_coefficient
        _check_positive("BeamSection.circular", shear_coefficient=k)
        G = E / (2.0 * (1.0 + nu))
        A = math.pi * diameter_mm**2 / 4.0
        I = math.pi * diameter_mm**4 / 64.0
        return cls(
            EA_N=E * A, GA2_N=k * G * A, GA3_N=k * G * A, GJ_Nmm2=G * 2.0 * I, EI2_Nmm2=E * I, EI3_Nmm2=E * I,
            rhoA_tonne_per_mm=rho * A, rhoJ_tonne_mm=(rho * 2.0 * I, rho * I, rho * I),
            label=f"circular d={diameter_mm:g} mm, E={E:g} MPa, nu={nu:g}",
        )

    @classmethod
    def rectangular(
        cls,
        width_mm: float,
        height_mm: float,
        *,
        E_MPa: float,
        nu: float,
        density_tonne_mm3: float = 0.0,
        shear_coefficient: float = 5.0 / 6.0,
        torsion_constant_mm4: float | None = None,
    ) -> BeamSection:
        """A solid rectangle, ``width`` along ``e2`` and ``height`` along ``e3``.

        ``torsion_constant_mm4`` defaults to the polar moment ``(b h^3 + h b^3)/12``
        (the value the classic 45-degree-bend benchmark uses); pass Saint-Venant's
        constant for a physical square bar.
        """
        _check_positive("BeamSection.rectangular", width_mm=width_mm, height_mm=height_mm, E_MPa=E_MPa,
                        shear_coefficient=shear_coefficient)
        if not -1.0 < nu < 0.5:
            raise InputError(f"BeamSection.rectangular: nu must lie in (-1, 0.5), got {nu!r}")
        _check_nonnegative("BeamSection.rectangular", density_tonne_mm3=density_tonne_mm3)
        b, h = width_mm, height_mm
        G = E_MPa / (2.0 * (1.0 + nu))
        A = b * h
        I2 = b * h**3 / 12.0  # about e2: the height direction bends
        I3 = h * b**3 / 12.0
        J = I2 + I3 if torsion_constant_mm4 is None else torsion_constant_mm4
        _check_positive("BeamSection.rectangular", torsion_constant_mm4=J)
        rho = density_tonne_mm3
        return cls(
            EA_N=E_MPa * A, GA2_N=shear_coefficient * G * A, GA3_N=shear_coefficient * G * A, GJ_Nmm2=G * J,
            EI2_Nmm2=E_MPa * I2, EI3_Nmm2=E_MPa * I3, rhoA_tonne_per_mm=rho * A,
            rhoJ_tonne_mm=(rho * (I2 + I3), rho * I2, rho * I3),
            label=f"rectangular {b:g} x {h:g} mm, E={E_MPa:g} MPa, nu={nu:g}",
        )
