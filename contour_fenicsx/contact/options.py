"""The contact search and integration settings (:class:`ContactOptions`) of the contact engine."""

from __future__ import annotations

import math
from dataclasses import dataclass

from contour_fenicsx.errors import InputError

__all__ = ["ContactOptions"]


@dataclass(frozen=True)
class ContactOptions:
    """Search and integration settings.

    Attributes:
        skin_mm: Verlet skin: pairs closer than contact distance + skin are
            candidates; the list is rebuilt when a node has moved more than
            skin / 2. Default: twice the largest wire radius.
        exclude_neighbours: Centreline pieces of the same wire at most this
            many pieces apart along it never contact each other (pieces are
            centred on the nodes; those at most 2 apart share a node).
        gauss_line: Gauss points per slave segment for wire-wire line contact.
        gauss_wall: Gauss points per segment for wire-wall contact.
        gauss_obstacle: Gauss points per segment for wire-obstacle contact.
        point_line_angles_deg: (a1, a2): below a1 crossing wires use line
            contact only, above a2 point contact only, smooth blend in between.
        wire_wire: Search wire-wire contact at all.
        grid_cell_factor: Broad-phase grid cell size relative to the mean
            grown box size.
        exclusion_ramp_mm: Length along the wires over which wire-wire
            contact fades in next to vertices excluded from it (0: on/off).
            With on/off, a crossing that slides out of an excluded zone
            (the braid's pole zones, where the wires overlap) takes up its
            whole penetration force at once, and Newton cycles between the
            two sides. With a ramp, the force is scaled by the smoothstep of
            the distance from the zone and the penetration reported for such
            points is scaled alike.
        tangent_chunk: Slaves per chunk when tangent blocks are evaluated and
            inserted (bounds the memory of the dense blocks).
        geometric_tangent: Keep the normal force's geometric term
            ``t_n d^2 g`` (the gap's curvature: the normal turning as the
            bodies slide) in the contact tangent. False: the Gauss-Newton
            normal tangent ``eps_n dg dg`` (positive semi-definite; the
            friction and blending-weight terms stay). The residual is
            unchanged; Newton converges linearly where the dropped term
            matters.
        relative_rebuild: Rebuild the candidate lists by the Verlet test of
            each pair type on the displacements since the last build minus
            the wires' median one: twice the largest wire node's for
            wire-wire pairs, the largest of the wire nodes with wall contact
            on plus the wall's for wire-wall pairs. Both bound the approach of
            any two bodies by the skin as the plain test does (a common
            translation brings no pair closer), but a device pushed along as
            a whole does not rebuild at every iteration.
        tangent_with_residual: Evaluate the tangent blocks together with
            the residual when every candidate list fits in one chunk of
            ``tangent_chunk`` slaves; the Jacobian at the same iterate then
            reuses them instead of evaluating every pair again. Newton asks
            for the Jacobian at every iterate but its last, so this saves one
            evaluation of the kernels per iteration (the tangents of the last
            iterate are computed for nothing). The records are the same
            either way.
    """

    skin_mm: float | None = None
    exclude_neighbours: int = 3
    gauss_line: int = 3
    gauss_wall: int = 3
    gauss_obstacle: int = 2
    point_line_angles_deg: tuple[float, float] = (10.0, 20.0)
    wire_wire: bool = True
    grid_cell_factor: float = 1.0
    tangent_chunk: int = 4096
    exclusion_ramp_mm: float = 0.0
    geometric_tangent: bool = True
    tangent_with_residual: bool = True
    relative_rebuild: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.exclusion_ramp_mm) and self.exclusion_ramp_mm >= 0):
            raise InputError(f"exclusion_ramp_mm must be >= 0 (0: on/off), got {self.exclusion_ramp_mm!r}")
        if self.skin_mm is not None and not (math.isfinite(self.skin_mm) and self.skin_mm > 0):
            raise InputError(f"ContactOptions.skin_mm must be positive, got {self.skin_mm!r}")
        if self.exclude_neighbours < 2:
            raise InputError("ContactOptions.exclude_neighbours must be >= 2 (pieces up to 2 apart share a node)")
        for n in ("gauss_line", "gauss_wall", "gauss_obstacle"):
            if not (1 <= getattr(self, n) <= 8):
                raise InputError(f"ContactOptions.{n} must be between 1 and 8")
        a1, a2 = self.point_line_angles_deg
        if not (0.0 < a1 < a2 < 90.0):
            raise InputError(f"point_line_angles_deg must satisfy 0 < a1 < a2 < 90, got {self.point_line_angles_deg}")
        if not self.grid_cell_factor > 0:
            raise InputError("grid_cell_factor must be positive")
        if self.tangent_chunk < 1:
            raise InputError("tangent_chunk must be >= 1")
