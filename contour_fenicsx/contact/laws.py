"""Contact laws per pair type: normal penalty and regularized Coulomb friction.

Paper eqs. 10-14: ``t_n = eps_n <-g>``, a tangential trial traction from an
elastic stick predictor with penalty ``eps_t``, the Coulomb cone
``|t_t| <= mu t_n`` and a radial return when it is exceeded.

Pair types are plain strings: ``"wire-wire"``, ``"wire-wall"`` and one per
rigid obstacle kind (``"wire-catheter"`` for the catheter lumen,
``"wire-rigid"`` for planes and cylinders unless an obstacle is given another
name). Every pair type has its own :class:`ContactLaw`; a :class:`ContactLaws`
set is mutable so that a deployment can change friction and penalties between
steps (the paper uses low friction early in the release and strong tangential
resistance in the final seating).

Units: mm, N. Point-contact penalties are forces per penetration (N/mm);
line-contact penalties (Gauss points along a wire) are forces per wire length
per penetration (N/mm^2).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from contour_fenicsx.errors import InputError
from contour_fenicsx.materials import NitinolParameters, YeohWallParameters

WIRE_WIRE = "wire-wire"
WIRE_WALL = "wire-wall"
WIRE_CATHETER = "wire-catheter"
WIRE_RIGID = "wire-rigid"


@dataclass(frozen=True)
class ContactLaw:
    """Penalty and friction parameters of one pair type.

    Attributes:
        penalty_line_N_per_mm2: Normal penalty of line contact (Gauss points
            along the wire; wire-wire at small crossing angles, wire-wall,
            wire-obstacle): traction per unit wire length per penetration.
        penalty_point_N_per_mm: Normal penalty of point contact (wire-wire at
            large crossing angles); unused by the other pair types.
        tangential_ratio: eps_t / eps_n of the stick predictor (eq. 12); the
            elastic slip before sliding is mu t_n / eps_t = mu |g| / ratio.
        mu: Coulomb coefficient (eq. 13). ``math.inf`` means stick only.
        stick_only: No slip at all (the tangential penalty alone). The
            paper's rough case ``r`` is not this but ``mu`` = :data:`ROUGH_MU`:
            without a bound, friction does not fade as a contact opens.
        smoothing_mm: Width g0 of a C1 onset of the normal law (0: eq. 10
            exactly). For -g0 < g < 0 the traction is eps_n g^2 / (2 g0),
            below eps_n (-g - g0/2): the same stiffness once in contact,
            and no kink where a point enters contact, which otherwise makes
            Newton cycle when many soft wires touch at once. The added
            penetration is at most g0 / 2.
    """

    penalty_line_N_per_mm2: float
    penalty_point_N_per_mm: float = 0.0
    tangential_ratio: float = 1.0
    mu: float = 0.0
    stick_only: bool = False
    smoothing_mm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("penalty_line_N_per_mm2", "tangential_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"ContactLaw.{name} must be a positive number, got {v!r}")
        p = self.penalty_point_N_per_mm
        if not (isinstance(p, (int, float)) and math.isfinite(p) and p >= 0):
            raise InputError(f"ContactLaw.penalty_point_N_per_mm must be a number >= 0, got {p!r}")
        g0 = self.smoothing_mm
        if not (isinstance(g0, (int, float)) and math.isfinite(g0) and g0 >= 0):
            raise InputError(f"ContactLaw.smoothing_mm must be a number >= 0, got {g0!r}")
        if not (isinstance(self.mu, (int, float)) and self.mu >= 0 and not math.isnan(self.mu)):
            raise InputError(f"ContactLaw.mu must be >= 0 (math.inf for stick only), got {self.mu!r}")

    @property
    def sticks(self) -> bool:
        """True when the law never slips (stick only or mu = inf)."""
        return self.stick_only or math.isinf(self.mu)

    @property
    def has_friction(self) -> bool:
        """True when a tangential traction is computed."""
        return self.sticks or self.mu > 0

    def kernel_parameters(self, *, point: bool = False) -> tuple[float, float, float, bool]:
        """(eps_n, eps_t / eps_n, mu, stick_only) as the kernels take them."""
        eps = self.penalty_point_N_per_mm if point else self.penalty_line_N_per_mm2
        mu = 0.0 if math.isinf(self.mu) else float(self.mu)
        return float(eps), float(self.tangential_ratio), mu, bool(self.sticks)

    def with_friction(self, mu: float, *, stick_only: bool = False) -> ContactLaw:
        """A copy with another friction coefficient."""
        return replace(self, mu=mu, stick_only=stick_only)

    def scaled(self, factor: float) -> ContactLaw:
        """A copy with both normal penalties multiplied by ``factor``."""
        if not (math.isfinite(factor) and factor > 0):
            raise InputError(f"penalty scale factor must be positive, got {factor!r}")
        return replace(self, penalty_line_N_per_mm2=self.penalty_line_N_per_mm2 * factor,
                       penalty_point_N_per_mm=self.penalty_point_N_per_mm * factor)


#: Coulomb coefficient of the rough case ``r``. Slip needs a tangential traction of this many times the normal
#: one, which the device's contacts do not reach except where a contact opens: there the bound takes the friction
#: down with the normal force (no adhesion). With no bound at all (``stick_only``) a contact that opens still
#: carries its committed traction at ``t_n -> 0`` and drops it at once when it separates; Newton then cycled in
#: the release at every such contact (docs/deploy.md, "Known limitations").
ROUGH_MU = 100.0


@dataclass(frozen=True)
class FrictionCase:
    """One of the paper's friction/contact variants (its friction table).

    Attributes:
        name: ``p0``, ``p1``, ``p1d1``, ``p3d1``, ``p5d1`` or ``r``.
        mu: Coulomb coefficient (``inf`` for the stick-only law).
        stick_only: No slip at all (the tangential penalty alone); no case of the table uses it.
        added_damping: The ``d1`` variants add damping. The contact engine
            does not damp; the deployment applies it (e.g. its Rayleigh or
            contact damping level) when this is True.
        description: The paper's interpretation.
    """

    name: str
    mu: float
    stick_only: bool
    added_damping: bool
    description: str

    def apply(self, law: ContactLaw) -> ContactLaw:
        """``law`` with this case's friction."""
        return law.with_friction(self.mu, stick_only=self.stick_only)


FRICTION_CASES: dict[str, FrictionCase] = {
    c.name: c
    for c in (
        FrictionCase("p0", 0.0, False, False, "Frictionless reference; normal contact only"),
        FrictionCase("p1", 1.0, False, False, "Moderate sliding friction"),
        FrictionCase("p1d1", 1.0, False, True, "Moderate friction with added damping"),
        FrictionCase("p3d1", 3.0, False, True, "Higher tangential resistance"),
        FrictionCase("p5d1", 5.0, False, True, "Very high penalty friction"),
        FrictionCase("r", ROUGH_MU, False, False,
                     f"Rough-contact limit; slip strongly suppressed (Coulomb bound {ROUGH_MU:g} t_n)"),
    )
}


def friction_case(name: str) -> FrictionCase:
    """The paper's friction case ``name`` (p0, p1, p1d1, p3d1, p5d1, r)."""
    try:
        return FRICTION_CASES[name]
    except KeyError:
        raise InputError(f"unknown friction case {name!r}; choose one of {', '.join(FRICTION_CASES)}") from None


class ContactLaws:
    """The laws of all pair types (mutable, so they can change over time).

    Args:
        laws: Mapping pair type -> :class:`ContactLaw`.
    """

    def __init__(self, laws: Mapping[str, ContactLaw]) -> None:
        self._laws: dict[str, ContactLaw] = {}
        for k, v in laws.items():
            self.set(k, v)
        self.version = 0

    def __getitem__(self, pair_type: str) -> ContactLaw:
        try:
            return self._laws[pair_type]
        except KeyError:
            raise InputError(
                f"no contact law for pair type {pair_type!r}; known: {', '.join(sorted(self._laws))}. "
                "Add one with ContactLaws.set(pair_type, ContactLaw(...))"
            ) from None

    def __contains__(self, pair_type: str) -> bool:
        return pair_type in self._laws

    def pair_types(self) -> list[str]:
        """Names of the pair types that have a law."""
        return sorted(self._laws)

    def set(self, pair_type: str, law: ContactLaw) -> None:
        """Replace the law of ``pair_type`` (takes effect at the next evaluation)."""
        if not isinstance(law, ContactLaw):
            raise InputError(f"law for {pair_type!r} must be a ContactLaw, got {type(law).__name__}")
        self._laws[str(pair_type)] = law
        self.version = getattr(self, "version", 0) + 1

    def set_friction(self, mu: float, *, pair_types: Iterable[str] | None = None, stick_only: bool = False) -> None:
        """Set the friction coefficient of some (default: all) pair types."""
        for k in list(pair_types) if pair_types is not None else self.pair_types():
            self.set(k, self[k].with_friction(mu, stick_only=stick_only))

    def apply_case(self, case: FrictionCase | str, *, pair_types: Iterable[str] | None = None) -> FrictionCase:
        """Apply one of the paper's friction cases to some (default: all) pair types."""
        c = friction_case(case) if isinstance(case, str) else case
        for k in list(pair_types) if pair_types is not None else self.pair_types():
            self.set(k, c.apply(self[k]))
        return c

    def scale_penalties(self, factor: float, *, pair_types: Iterable[str] | None = None) -> None:
        """Multiply the normal penalties of some (default: all) pair types."""
        for k in list(pair_types) if pair_types is not None else self.pair_types():
            self.set(k, self[k].scaled(factor))

    def as_dict(self) -> dict:
        """JSON-friendly summary."""
        return {k: {"penalty_line_N_per_mm2": v.penalty_line_N_per_mm2,
                    "penalty_point_N_per_mm": v.penalty_point_N_per_mm,
                    "tangential_ratio": v.tangential_ratio,
                    "mu": "inf" if math.isinf(v.mu) else v.mu, "stick_only": v.stick_only,
                    "smoothing_mm": v.smoothing_mm}
                for k, v in sorted(self._laws.items())}


def penalty_potential(penetration_mm, eps_n, g0_mm=0.0):
    """Potential of the normal law per unit weight (eq. 11), elementwise.

    ``eps/2 p^2`` for ``p = -g > 0`` (0 for ``p <= 0``); with a C1 onset of
    width ``g0`` (``ContactLaw.smoothing_mm``) ``eps p^3 / (6 g0)`` for
    ``p < g0`` and ``eps (p^2/2 - g0 p/2 + g0^2/6)`` beyond, whose derivative
    is the smoothed traction.
    """
    p = np.maximum(np.asarray(penetration_mm, dtype=float), 0.0)
    eps = np.asarray(eps_n, dtype=float)
    g0 = np.broadcast_to(np.asarray(g0_mm, dtype=float), p.shape)
    band = (g0 > 0) & (p < g0)
    safe = np.where(g0 > 0, g0, 1.0)
    return eps * np.where(band, p**3 / (6.0 * safe), 0.5 * p**2 - 0.5 * g0 * p + g0**2 / 6.0)


def wire_wire_penalties(*, wire_radius_mm: float, wire_E_MPa: float) -> tuple[float, float]:
    """Default wire-wire penalties (point N/mm, line N/mm^2), scaled to the wire.

    Point: ``0.1 E d`` (d = 2 r). For crossed Nitinol wires this is the
    linearised Hertz stiffness ``(6 F E*^2 r)^(1/3)`` at a crossing force of a
    few 0.01 N (E* = E / (2 (1 - nu^2))), i.e. the penalty is about as stiff
    as the real contact; the penetration ``F / eps`` at F = 0.05 N is 2 % of
    the radius for d = 30 um (see docs/contact.md).
    Line: ``0.1 E``, i.e. ``eps_point / d``: a parallel contact one diameter
    long is as stiff as a point contact.
    """
    for n, v in (("wire_radius_mm", wire_radius_mm), ("wire_E_MPa", wire_E_MPa)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{n} must be positive, got {v!r}")
    d = 2.0 * wire_radius_mm
    return 0.1 * wire_E_MPa * d, 0.1 * wire_E_MPa


def default_laws(
    *,
    wire_radius_mm: float,
    wire: NitinolParameters | None = None,
    wall: YeohWallParameters | None = None,
    mu: float = 0.0,
    tangential_ratio: float = 1.0,
) -> ContactLaws:
    """Laws for wire-wire, wire-wall, wire-catheter and wire-rigid pairs.

    Penalties are scaled to the stiffness of the bodies (reasoning and
    numbers in docs/contact.md):

    * wire-wire: :func:`wire_wire_penalties` (0.1 E d point, 0.1 E line);
    * wire-catheter and wire-rigid: 0.1 E (line), the wire's own transverse
      stiffness scale, the obstacle being rigid;
    * wire-wall: 100 E_wall with E_wall = 6 C10 (initial Young's modulus of
      the incompressible Yeoh wall): the penalty compliance is 1 % of the
      wall's, so the wall's deformation, not the penalty, sets the contact
      compliance, while the tangent stays well conditioned.

    Args:
        wire_radius_mm: Wire radius.
        wire: Nitinol parameters (austenite modulus used).
        wall: Wall parameters.
        mu: Friction coefficient for every pair type (change it later with
            :meth:`ContactLaws.set_friction` or :meth:`ContactLaws.apply_case`).
        tangential_ratio: eps_t / eps_n for every pair type.
    """
    wire = wire or NitinolParameters()
    wall = wall or YeohWallParameters()
    eps_p, eps_l = wire_wire_penalties(wire_radius_mm=wire_radius_mm, wire_E_MPa=wire.E_A_MPa)
    e_wall = 6.0 * wall.C10_MPa
    stick_only = math.isinf(mu)

    def law(eps_line: float, eps_point: float = 0.0) -> ContactLaw:
        return ContactLaw(penalty_line_N_per_mm2=eps_line, penalty_point_N_per_mm=eps_point,
                          tangential_ratio=tangential_ratio, mu=0.0 if stick_only else mu, stick_only=stick_only)

    return ContactLaws({
        WIRE_WIRE: law(eps_l, eps_p),
        WIRE_WALL: law(100.0 * e_wall),
        WIRE_CATHETER: law(eps_l),
        WIRE_RIGID: law(eps_l),
    })
