"""Contact search (Numba) and penalty-friction contact contributions.

Build a :class:`ContactContribution` from the models' unknowns wrapped as
:class:`WireBody` / :class:`SurfaceBody`, rigid obstacles and a
:class:`ContactLaws` set (:func:`default_laws` scales penalties to the wire
and wall), and pass it to :class:`~contour_fenicsx.solvers.NonlinearSolver`.
See docs/contact.md.
"""

import contour_fenicsx.contact._cache  # noqa: F401  (first: drops cached kernels whose sources changed)

# isort: split

from contour_fenicsx.contact.bodies import SurfaceBody, WireBody
from contour_fenicsx.contact.engine import ContactContribution, ContactOptions
from contour_fenicsx.contact.laws import (
    FRICTION_CASES,
    WIRE_CATHETER,
    WIRE_RIGID,
    WIRE_WALL,
    WIRE_WIRE,
    ContactLaw,
    ContactLaws,
    FrictionCase,
    default_laws,
    friction_case,
    wire_wire_penalties,
)
from contour_fenicsx.contact.obstacles import CatheterLumen, Cylinder, Obstacle, Plane
from contour_fenicsx.contact.output import ContactState, nodal_fields

__all__ = [
    "FRICTION_CASES",
    "WIRE_CATHETER",
    "WIRE_RIGID",
    "WIRE_WALL",
    "WIRE_WIRE",
    "CatheterLumen",
    "ContactContribution",
    "ContactLaw",
    "ContactLaws",
    "ContactOptions",
    "ContactState",
    "Cylinder",
    "FrictionCase",
    "Obstacle",
    "Plane",
    "SurfaceBody",
    "WireBody",
    "default_laws",
    "friction_case",
    "nodal_fields",
    "wire_wire_penalties",
]
