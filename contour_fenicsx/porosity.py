"""Porosity of the device over the neck orifice: metal coverage, pore density, pore size.

The wires are projected along the neck normal onto the neck plane and the
neck orifice (the rim loop, projected the same way) is rasterised:

* **Which wires.** The device's neck-facing half: the wire segments whose
  midpoint lies at most half the device's extent along the normal (plus one
  wire radius) above its lowest point (heights along the normal, positive
  into the sac). The far face of the device (at the dome) is left out: it
  would be counted twice in a projection of the whole device. ``max_height_mm``
  sets the cut explicitly (``math.inf``: every segment).
* **The shadow of a wire.** A segment of radius ``r`` shades the points of the
  plane within ``r`` of its projection (a 2D capsule). That is the exact shadow
  of a cylinder's sides; a segment's end caps are rounded, which only matters
  at a wire's two ends.
* **Raster.** Square pixels of side ``h`` (default ``r / 4``, coarser only when
  the orifice would need more than ``max_pixels``) over the orifice's bounding
  box; a pixel is in the orifice when its centre is (even-odd rule), covered
  when its centre lies within ``r`` of a projected segment. The distance to
  the segments is computed exactly at every pixel centre near a wire.
* **Pores.** The 4-connected components of the open pixels (``scipy.ndimage``).
  Components of fewer than :data:`MIN_PORE_PIXELS` pixels are raster
  fragments (the tip of a narrowing wedge between two wires): their area
  stays open, they are not pores. A pore is *cut* when it touches the
  orifice's boundary, else *interior*.
* **Pore size.** The hydraulic diameter ``D_h = 4 A / P`` of each pore: ``A``
  from its pixels, ``P`` from the coarea formula on the exact distance ``D``
  to the pore's boundary (``D`` = distance to the wires minus ``r``, or to the
  orifice boundary if nearer): ``integral phi_eps(D) dA = P - 2 K eps_mean``
  for a smooth unit bump ``phi_eps`` on ``0 < D < eps`` (``K``: the polygon's
  corner term), evaluated at two widths and extrapolated to ``eps = 0``.

The three numbers (:func:`neck_porosity`, ``NeckPorosity``):

* ``metal_coverage``: covered pixels / orifice pixels;
* ``pore_density_per_mm2``: pores per orifice area, the cut pores counted by
  their open area in units of the mean interior pore's area (a cut pore
  counts as the fraction of a pore that lies inside; exact for a regular
  mesh); without interior pores, every pore counts one;
* ``mean_pore_diameter_mm``: the mean ``D_h`` of the interior pores (of all
  pores, their orifice boundary counted in ``P``, when none is interior);
  0 when the orifice is covered.

docs/porosity.md gives the verification (analytic wire grids, the undeployed
braid's pole) and the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from contour_fenicsx.errors import InputError
from contour_fenicsx.log import get_logger

#: Open components with fewer pixels are raster fragments, not pores.
MIN_PORE_PIXELS = 9
#: Default pixel size, in wire radii.
PIXELS_PER_RADIUS = 4
#: Largest raster (pixels) before the pixel is made coarser.
MAX_PIXELS = 12_000_000
#: Widest perimeter kernel, in pixels (the narrow one is half as wide).
_KERNEL_PIXELS = 6.0


@dataclass(frozen=True)
class NeckPorosity:
    """Porosity of the device over the neck orifice (see the module docstring).

    Attributes:
        metal_coverage: Fraction of the orifice's area shaded by the wires.
        pore_density_per_mm2: Pores per mm^2 of orifice.
        mean_pore_diameter_mm: Mean hydraulic diameter of the pores, mm.
        orifice_area_mm2: Area of the orifice (its pixels), mm^2.
        pore_equivalents: Pores counted in the density (cut pores as fractions).
        pixel_mm: Pixel size used, mm.
        n_segments: Wire segments projected (after the height cut).
        pore_area_mm2: Area of each pore, mm^2.
        pore_perimeter_mm: Perimeter of each pore, mm.
        pore_centroid: Centroid of each pore in the plane frame ``(k, 2)``, mm.
        pore_interior: Whether each pore is interior (not cut by the boundary).
        origin: Origin of the plane frame (a point of the neck plane), mm.
        e1, e2: In-plane unit axes of the frame.
    """

    metal_coverage: float
    pore_density_per_mm2: float
    mean_pore_diameter_mm: float
    orifice_area_mm2: float
    pore_equivalents: float
    pixel_mm: float
    n_segments: int
    pore_area_mm2: np.ndarray
    pore_perimeter_mm: np.ndarray
    pore_centroid: np.ndarray
    pore_interior: np.ndarray
    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @property
    def pore_diameter_mm(self) -> np.ndarray:
        """Hydraulic diameter ``4 A / P`` of each pore, mm."""
        return 4.0 * self.pore_area_mm2 / np.maximum(self.pore_perimeter_mm, 1e-300)

    @property
    def n_interior_pores(self) -> int:
        """Number of interior pores."""
        return int(np.count_nonzero(self.pore_interior))


def plane_frame(normal: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal and two in-plane unit axes ``(n, e1, e2)`` (right-handed: ``e1 x e2 = n``)."""
    n = np.asarray(normal, dtype=float).reshape(-1)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
        raise InputError(f"the neck normal must be a finite nonzero 3-vector, got {normal!r}")
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1)
    return n, e1, np.cross(n, e1)


def _inside_polygon(xs: np.ndarray, ys: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule at the grid points ``(xs[i], ys[j])``: boolean ``(len(ys), len(xs))`` (scanlines)."""
    p0, p1 = poly, np.roll(poly, -1, axis=0)
    out = np.zeros((len(ys), len(xs)), dtype=bool)
    for j, y in enumerate(ys):
        crosses = (p0[:, 1] > y) != (p1[:, 1] > y)
        if not np.any(crosses):
            continue
        a, b = p0[crosses], p1[crosses]
        xc = np.sort(a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1]))
        # the points right of an odd number of crossings are inside
        count = np.searchsorted(xc, xs, side="left")
        out[j] = (len(xc) - count) % 2 == 1
    return out


def _distance_field(a: np.ndarray, b: np.ndarray, *, x0: float, y0: float, h: float, shape: tuple[int, int],
                    reach: float) -> np.ndarray:
    """Distance from each pixel centre to the nearest 2D segment ``a[k] -> b[k]``, exact within ``reach``.

    Pixel ``(j, i)`` has its centre at ``(x0 + (i + 1/2) h, y0 + (j + 1/2) h)``;
    pixels farther than ``reach`` from every segment get ``inf``.
    """
    ny, nx = shape
    d2 = np.full(shape, np.inf)
    if len(a) == 0:
        return d2
    # long segments in pieces no longer than 8 reaches: their bounding boxes stay tight
    length = np.linalg.norm(b - a, axis=1)
    pieces = np.maximum(1, np.ceil(length / (8.0 * reach))).astype(np.int64)
    k = np.repeat(np.arange(len(a)), pieces)
    start = np.cumsum(pieces) - pieces
    s = (np.arange(len(k)) - start[k]).astype(float)
    t0, t1 = s / pieces[k], (s + 1.0) / pieces[k]
    aa = a[k] + t0[:, None] * (b[k] - a[k])
    bb = a[k] + t1[:, None] * (b[k] - a[k])
    lo = np.minimum(aa, bb) - reach
    hi = np.maximum(aa, bb) + reach
    i0 = np.clip(np.floor((lo[:, 0] - x0) / h - 0.5).astype(np.int64), 0, nx)
    i1 = np.clip(np.ceil((hi[:, 0] - x0) / h - 0.5).astype(np.int64) + 1, 0, nx)
    j0 = np.clip(np.floor((lo[:, 1] - y0) / h - 0.5).astype(np.int64), 0, ny)
    j1 = np.clip(np.ceil((hi[:, 1] - y0) / h - 0.5).astype(np.int64) + 1, 0, ny)
    for m in np.flatnonzero((i1 > i0) & (j1 > j0)):
        X = x0 + (np.arange(i0[m], i1[m]) + 0.5) * h
        Y = y0 + (np.arange(j0[m], j1[m]) + 0.5) * h
        d = bb[m] - aa[m]
        dd = float(d @ d)
        px = X[None, :] - aa[m, 0]
        py = Y[:, None] - aa[m, 1]
        t = np.clip((px * d[0] + py * d[1]) / dd, 0.0, 1.0) if dd > 0.0 else np.zeros((len(Y), len(X)))
        qx = px - t * d[0]
        qy = py - t * d[1]
        view = d2[j0[m]:j1[m], i0[m]:i1[m]]
        np.minimum(view, qx * qx + qy * qy, out=view)
    d = np.sqrt(d2)
    d[d > reach] = np.inf
    return d


def _bump(t: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Smooth unit bump ``(1 - cos(2 pi t / eps)) / eps`` on ``0 < t < eps`` (mean ``eps / 2``), 0 elsewhere."""
    inside = (t > 0.0) & (t < eps)
    return np.where(inside, (1.0 - np.cos(2.0 * math.pi * np.where(inside, t / eps, 0.0))) / eps, 0.0)


def neck_porosity(
    rim_points: npt.ArrayLike,
    seg_a: npt.ArrayLike,
    seg_b: npt.ArrayLike,
    *,
    wire_radius_mm: float,
    normal: npt.ArrayLike,
    origin: npt.ArrayLike | None = None,
    max_height_mm: float | None = None,
    pixel_mm: float | None = None,
    max_pixels: int = MAX_PIXELS,
) -> NeckPorosity:
    """Metal coverage, pore density and pore size of the wires over the neck orifice.

    Args:
        rim_points: The neck rim, an ordered closed polyline ``(n, 3)``, mm
            (first point not repeated); projected on the plane it is the orifice.
        seg_a: First end points of the wire segments ``(m, 3)``, mm.
        seg_b: Their second end points, mm.
        wire_radius_mm: Wire radius.
        normal: Neck normal (into the sac); the projection direction.
        origin: A point of the neck plane (default: the rim's mean); sets the
            origin of the plane frame and of ``max_height_mm``.
        max_height_mm: Keep the segments whose midpoint lies at most this high
            above ``origin`` along the normal; ``None``: the device's
            neck-facing half (module docstring); ``math.inf``: all.
        pixel_mm: Pixel size (default ``wire_radius_mm / 4``).
        max_pixels: Largest raster; a finer one is coarsened (with a warning).

    Returns:
        The :class:`NeckPorosity`.
    """
    r = float(wire_radius_mm)
    if not (math.isfinite(r) and r > 0.0):
        raise InputError(f"wire_radius_mm must be positive, got {wire_radius_mm}")
    n, e1, e2 = plane_frame(normal)
    rim = np.asarray(rim_points, dtype=float)
    if rim.ndim != 2 or rim.shape[1] != 3 or len(rim) < 3 or not np.all(np.isfinite(rim)):
        raise InputError(f"rim_points must be a finite closed polyline of shape (n >= 3, 3), got {rim.shape}")
    a = np.asarray(seg_a, dtype=float).reshape(-1, 3)
    b = np.asarray(seg_b, dtype=float).reshape(-1, 3)
    if a.shape != b.shape or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError(f"seg_a and seg_b must be finite arrays of the same shape (m, 3), got {a.shape}, {b.shape}")
    o = rim.mean(axis=0) if origin is None else np.asarray(origin, dtype=float).reshape(3)

    # 1. the neck-facing wires, in the plane frame
    if len(a):
        h_mid = (0.5 * (a + b) - o) @ n
        if max_height_mm is None:
            h_ends = np.concatenate([(a - o) @ n, (b - o) @ n])
            lo, hi = float(h_ends.min()), float(h_ends.max())
            h_cut = lo + 0.5 * (hi - lo) + r
        else:
            h_cut = float(max_height_mm)
        keep = h_mid <= h_cut
        a, b = a[keep], b[keep]
    frame = np.stack([e1, e2], axis=1)
    poly = (rim - o) @ frame
    a2, b2 = (a - o) @ frame, (b - o) @ frame
    area_poly = 0.5 * abs(float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])))
    if area_poly <= 0.0:
        raise InputError("the neck rim encloses no area in the neck plane")

    # 2. the raster
    h = r / PIXELS_PER_RADIUS if pixel_mm is None else float(pixel_mm)
    if not (math.isfinite(h) and h > 0.0):
        raise InputError(f"pixel_mm must be positive, got {pixel_mm}")
    lo2, hi2 = poly.min(axis=0), poly.max(axis=0)
    span = hi2 - lo2
    if (span[0] / h + 4) * (span[1] / h + 4) > max_pixels:
        h_fine = h
        h = float(math.sqrt(span[0] * span[1] / max_pixels)) * 1.01
        get_logger("porosity").warning("neck porosity: pixel %.4f mm instead of %.4f mm (raster capped at %d pixels)",
                                       h, h_fine, max_pixels)
    x0, y0 = float(lo2[0] - 2 * h), float(lo2[1] - 2 * h)
    shape = (int(math.ceil(span[1] / h)) + 4, int(math.ceil(span[0] / h)) + 4)
    xs = x0 + (np.arange(shape[1]) + 0.5) * h
    ys = y0 + (np.arange(shape[0]) + 0.5) * h
    inside = _inside_polygon(xs, ys, poly)
    eps_max = _KERNEL_PIXELS * h
    d_wire = _distance_field(a2, b2, x0=x0, y0=y0, h=h, shape=shape, reach=r + eps_max)
    d_rim = _distance_field(poly, np.roll(poly, -1, axis=0), x0=x0, y0=y0, h=h, shape=shape, reach=eps_max)
    covered = inside & (d_wire <= r)
    open_ = inside & ~covered
    n_inside = int(np.count_nonzero(inside))
    if n_inside == 0:
        raise InputError("the neck orifice is smaller than one pixel")
    coverage = float(np.count_nonzero(covered)) / n_inside
    area_orifice = n_inside * h * h

    # 3. the pores
    labels, n_lab = ndimage.label(open_)
    px = np.bincount(labels.ravel(), minlength=n_lab + 1)
    cut_mask = open_ & ndimage.binary_dilation(~inside)
    cut = np.zeros(n_lab + 1, dtype=bool)
    cut[np.unique(labels[cut_mask])] = True
    pore = px >= MIN_PORE_PIXELS
    pore[0] = False
    ids = np.flatnonzero(pore)
    # perimeter: the coarea integral of two bumps of the distance to the pore boundary, extrapolated to eps = 0
    sel = open_ & pore[labels]
    lab = labels[sel]
    dist = np.minimum(d_wire[sel] - r, d_rim[sel])
    inradius = np.zeros(n_lab + 1)
    np.maximum.at(inradius, lab, dist)
    eps2 = np.clip(inradius, 2.0 * h, eps_max)
    e2p = eps2[lab]
    m1 = np.bincount(lab, weights=_bump(dist, 0.5 * e2p), minlength=n_lab + 1) * h * h
    m2 = np.bincount(lab, weights=_bump(dist, e2p), minlength=n_lab + 1) * h * h
    # (m1 eps2 - m2 eps1) / (eps2 - eps1) with eps1 = eps2 / 2; never below half the narrow kernel's value
    # (a pore narrower than its kernels, where the extrapolation does not hold)
    perimeter = np.maximum(2.0 * m1 - m2, 0.5 * m1)[ids]
    area = px[ids] * h * h
    jj, ii = np.nonzero(sel)
    cx = np.bincount(lab, weights=xs[ii], minlength=n_lab + 1)[ids] / px[ids]
    cy = np.bincount(lab, weights=ys[jj], minlength=n_lab + 1)[ids] / px[ids]
    interior = ~cut[ids]
    dh = 4.0 * area / np.maximum(perimeter, 1e-300)
    if np.any(interior):
        mean_area = float(area[interior].mean())
        equivalents = float(np.count_nonzero(interior)) + float(area[~interior].sum()) / mean_area
        mean_dh = float(dh[interior].mean())
    else:
        equivalents = float(len(ids))
        mean_dh = float(dh.mean()) if len(ids) else 0.0
    return NeckPorosity(
        metal_coverage=coverage,
        pore_density_per_mm2=equivalents / area_orifice,
        mean_pore_diameter_mm=mean_dh,
        orifice_area_mm2=area_orifice,
        pore_equivalents=equivalents,
        pixel_mm=h,
        n_segments=int(len(a2)),
        pore_area_mm2=area,
        pore_perimeter_mm=perimeter,
        pore_centroid=np.stack([cx, cy], axis=1),
        pore_interior=interior,
        origin=o,
        e1=e1,
        e2=e2,
    )
