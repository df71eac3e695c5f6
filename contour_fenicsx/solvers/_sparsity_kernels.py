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
def scatter_kept(indptr: np.ndarray, data: np.ndarray, diag: np.ndarray, drop_tol: float, position: np.ndarray,
                 out: np.ndarray) -> bool:
    """Scatter the entries of ``data`` to ``out[position]``; True when one without a position is to be kept.

    ``position[k]``: the index of entry ``k`` in the copy's pattern, -1 where the
    copy has none. Entries of the copy that ``data`` lacks are set to zero. "To be
    kept" is :func:`kept_entries`'s test. One pass over the entries, for the
    updates that keep the copy's pattern.
    """
    out[:] = 0.0
    n_rows = len(indptr) - 1
    outside = False
    for r in range(n_rows):
        lo, hi = indptr[r], indptr[r + 1]
        lim = _drop_limit(data, lo, hi, drop_tol)
        for k in range(lo, hi):
            p = position[k]
            if p >= 0:
                out[p] = data[k]
            elif diag[k] or abs(data[k]) > lim:
                outside = True
    return outside


@numba.njit(cache=True)
def merge_positions(source_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Index of each of the ascending ``source_keys`` in the ascending ``keys`` (-1 where absent): one merge pass."""
    out = np.full(len(source_keys), -1, dtype=np.int64)
    j = 0
    n = len(keys)
    for i in range(len(source_keys)):
        s = source_keys[i]
        while j < n and keys[j] < s:
            j += 1
        if j < n and keys[j] == s:
            out[i] = j
    return out
