"""Numba kernels of the contact engine (private; arrays in, arrays out), in one namespace.

Nothing here knows about dolfinx or PETSc objects. The engine
(:mod:`~contour_fenicsx.contact.engine`) and the obstacles and output call
them with flat arrays indexed by *contact node* (every vertex of every
contact body, numbered globally and identically on all ranks) and by global
segment / triangle ids. The kernels live by concern in private modules:

* :mod:`._closest`: closest-point primitives, the exact linearization of a
  gap (:func:`_closest_geometry`) and the rigid obstacles' distance field;
* :mod:`._broadphase`: boxes, the hashed-grid broad phase and the candidate
  filters (Verlet lists);
* :mod:`._pieces`: wire topology and the C1 centreline pieces;
* :mod:`._laws`: the penalty-friction law of one contact point;
* :mod:`._records`: the layout of the kernels' output records and the
  history lookup;
* :mod:`._wire_wire`: wire-wire point and line contact;
* :mod:`._deepest`: the deepest point of each wire-wire candidate pair (output only);
* :mod:`._wire_surface`: wire-wall and wire-obstacle contact and the
  distance queries;
* :mod:`._pattern`: dof indices, node pairs of the matrix pattern, nodal sums.

Numba's on-disk cache (``cache=True``) does not notice a change in a kernel
that another module's kernel calls; :mod:`._cache` (imported first by the
package) drops every cached contact kernel when any of their sources changed.

Conventions
-----------
* ``x`` (N, 3): current positions of the contact nodes; ``xn``: the committed
  positions (start of the step), used for slip increments.
* A *contact point pair* is written as a combination of up to K nodes,
  ``d = sum_k c_k(p) x_k`` with closest-point parameters ``p`` (0, 1 or 2
  of them) at which ``d . dd/dp = 0``; the distance is ``|d|``, the gap
  ``g = |d| - offset`` and the normal ``n = d / |d|`` points from the master
  towards the slave. Wire-wire point and line contact on the C1 (quadratic
  B-spline) centreline and wire point-to-triangle contact (face, edge,
  vertex region) are all of this form, which gives one exact linearization
  (:func:`_closest_geometry`).
* Rigid obstacles give ``g``, ``n`` and ``grad n`` of a point analytically
  (:func:`_obstacle_field`).
* The law (:func:`_penalty_friction`) turns the geometry into the residual
  ``R = dPi/dq`` (penalty eqs. 10-11) plus the friction force (eqs. 12-14:
  elastic stick predictor, radial return onto the Coulomb cone) and its
  consistent Jacobian.
"""

from __future__ import annotations

from contour_fenicsx.contact._broadphase import (
    filter_pieces,
    filter_wire_tri,
    grid_overlaps,
    max_displacement2,
    piece_boxes,
    segment_boxes,
    triangle_boxes,
)
from contour_fenicsx.contact._closest import (
    OBST_CATHETER,
    OBST_CYLINDER_OUTSIDE,
    OBST_PLANE,
    _obstacle_field,
    point_triangle_closest,
    segment_segment_closest,
    segment_segment_distances,
    segment_triangle_distances,
)
from contour_fenicsx.contact._pattern import (
    expand_dofs,
    nodal_sum,
    node_pairs,
    pattern_entries,
    record_node_pairs,
    wall_node_pairs,
)
from contour_fenicsx.contact._pieces import _piece_eval, build_pieces, order_wires
from contour_fenicsx.contact._records import (
    FI_GAP,
    FI_NORMAL,
    FI_POINT,
    FI_SLIPINC,
    FI_TN,
    FI_TT,
    FI_WEIGHT,
    FI_ZONE,
    II_KIND,
    II_MASTER,
    II_PARTNER,
    II_SLAVE,
    II_SLOT,
    II_STICK,
    KIND_LINE,
    KIND_OBSTACLE,
    KIND_POINT,
    KIND_WALL,
    N_FINFO,
    N_IINFO,
)
from contour_fenicsx.contact._wire_surface import (
    MAX_CLAIMS,
    eval_wire_obstacle,
    eval_wire_wall,
    obstacle_distances,
    points_to_triangles,
)
from contour_fenicsx.contact._wire_wire import _pieces_closest, eval_wire_wire_pieces

__all__ = [
    "FI_GAP",
    "FI_NORMAL",
    "FI_POINT",
    "FI_SLIPINC",
    "FI_TN",
    "FI_TT",
    "FI_WEIGHT",
    "FI_ZONE",
    "II_KIND",
    "II_MASTER",
    "II_PARTNER",
    "II_SLAVE",
    "II_SLOT",
    "II_STICK",
    "KIND_LINE",
    "KIND_OBSTACLE",
    "KIND_POINT",
    "KIND_WALL",
    "MAX_CLAIMS",
    "N_FINFO",
    "N_IINFO",
    "OBST_CATHETER",
    "OBST_CYLINDER_OUTSIDE",
    "OBST_PLANE",
    "_obstacle_field",
    "_piece_eval",
    "_pieces_closest",
    "build_pieces",
    "eval_wire_obstacle",
    "eval_wire_wall",
    "eval_wire_wire_pieces",
    "expand_dofs",
    "filter_pieces",
    "filter_wire_tri",
    "grid_overlaps",
    "max_displacement2",
    "nodal_sum",
    "node_pairs",
    "obstacle_distances",
    "order_wires",
    "pattern_entries",
    "piece_boxes",
    "point_triangle_closest",
    "points_to_triangles",
    "record_node_pairs",
    "segment_boxes",
    "segment_segment_closest",
    "segment_segment_distances",
    "segment_triangle_distances",
    "triangle_boxes",
    "wall_node_pairs",
]
