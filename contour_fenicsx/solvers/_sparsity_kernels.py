"""Numba kernels of :class:`~contour_fenicsx.solvers.sparsity.NonzeroCopy` (arrays in, arrays out)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _drop_limit(data: np.ndarray, lo: int, hi: int, drop_tol: float) -> float:
    """``drop_tol`` times the largest magnitude among ``data[lo:hi]`` (one row)."""
    big = 0.0
    for k in range(lo, hi):
        a = abs(data[k])
        if a > big:
            big = a
    return drop_tol * big


@numba.njit(cache=True)
def kept_entries(indptr: np.ndarray, data: np.ndarray, diag: np.ndarray, drop_tol: float) -> np.ndarray:
    """Mask of the entries to keep: the diagonal, and those above ``drop_tol`` times their row's largest magnitude."""
    n_rows = len(indptr) - 1
    kept = np.empty(len(data), dtype=np.bool_)
    for r in range(n_rows):
        lo, hi = indptr[r], indptr[r + 1]
        lim = _drop_limit(data, lo, hi, drop_tol)
        for k in range(lo, hi):
            kept[k] = diag[k] or abs(data[k]) > lim
    return kept


@numba.njit(cache=True)
def gather_kept(indptr: np.ndarray, data: np.ndarray, diag: np.ndarray, drop_tol: float, keep: np.ndarray,
                out: np.ndarray) -> bool:
    """Copy the entries of ``data`` marked in ``keep`` to ``out``, in order; True when one outside is to be kept.

    "To be kept" is :func:`kept_entries`'s test (the diagonal, or above ``drop_tol``
    times the row's largest magnitude); ``out`` holds ``count_nonzero(keep)`` values.
    One pass over the entries, for the updates that keep the pattern.
    """
    n_rows = len(indptr) - 1
    j = 0
    outside = False
    for r in range(n_rows):
        lo, hi = indptr[r], indptr[r + 1]
        lim = _drop_limit(data, lo, hi, drop_tol)
        for k in range(lo, hi):
            if keep[k]:
                out[j] = data[k]
                j += 1
            elif diag[k] or abs(data[k]) > lim:
                outside = True
    return outside
