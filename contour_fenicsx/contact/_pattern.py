"""Assembly helpers of the contact kernels: dof indices, node pairs of the matrix pattern, nodal sums."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def expand_dofs(nodes, node_dofs):
    """(n, K) contact nodes -> (n, 3K) global dof indices (-1 where skipped)."""
    n, K = nodes.shape
    out = np.full((n, 3 * K), -1, dtype=np.int64)
    for i in range(n):
        for k in range(K):
            v = nodes[i, k]
            if v < 0:
                continue
            for a in range(3):
                out[i, 3 * k + a] = node_dofs[v, a]
    return out


@njit(cache=True)
def _sorted_unique(a):
    """Sorted unique values (sort + one pass; faster than np.unique here)."""
    if a.shape[0] == 0:
        return a
    b = np.sort(a)
    m = 1
    for i in range(1, b.shape[0]):
        if b[i] != b[m - 1]:
            b[m] = b[i]
            m += 1
    return b[:m].copy()


@njit(cache=True)
def node_pairs(cand, nodes_a, nodes_b, n_nodes):
    """Unique keys min*N + max of the node pairs a candidate list may couple.

    A record couples all nodes of its slave and master entities, so every
    pair among them is listed (also inside a centreline piece, whose end
    nodes share no cell).
    """
    n = cand.shape[0]
    ka = nodes_a.shape[1]
    kb = nodes_b.shape[1]
    kk = ka + kb
    out = np.empty(n * kk * (kk - 1) // 2, dtype=np.int64)
    buf = np.empty(kk, dtype=np.int64)
    m = 0
    for i in range(n):
        for p in range(ka):
            buf[p] = nodes_a[cand[i, 0], p]
        for q in range(kb):
            buf[ka + q] = nodes_b[cand[i, 1], q]
        for p in range(kk):
            for q in range(p + 1, kk):
                u = buf[p]
                v = buf[q]
                if u != v:
                    out[m] = min(u, v) * n_nodes + max(u, v)
                    m += 1
    return _sorted_unique(out[:m])


@njit(cache=True)
def wall_node_pairs(cand, seg_nodes, tri_nodes, n_nodes):
    """Node pairs segment x triangle of wire-wall candidates (blended claims add theirs lazily)."""
    n = cand.shape[0]
    out = np.empty(n * 6, dtype=np.int64)
    m = 0
    for i in range(n):
        s = cand[i, 0]
        t = cand[i, 1]
        for p in range(2):
            u = seg_nodes[s, p]
            for q in range(3):
                v = tri_nodes[t, q]
                if u != v:
                    out[m] = min(u, v) * n_nodes + max(u, v)
                    m += 1
    return _sorted_unique(out[:m])


@njit(cache=True)
def record_node_pairs(nodes):
    """Node pairs coupled by records (n, K) (negative nodes ignored)."""
    n, K = nodes.shape
    out = np.empty(n * K * (K - 1) // 2, dtype=np.int64)
    big = 0
    for i in range(n):
        for k in range(K):
            big = max(big, nodes[i, k] + 1)
    m = 0
    for i in range(n):
        for p in range(K):
            u = nodes[i, p]
            if u < 0:
                continue
            for q in range(p + 1, K):
                v = nodes[i, q]
                if v < 0 or u == v:
                    continue
                out[m] = min(u, v) * big + max(u, v)
                m += 1
    return _sorted_unique(out[:m]), big


@njit(cache=True)
def pattern_entries(keys, n_nodes, node_dofs):
    """Global (row, col) dof pairs of node-pair keys, both directions."""
    n = keys.shape[0]
    rows = np.empty(n * 18, dtype=np.int64)
    cols = np.empty(n * 18, dtype=np.int64)
    m = 0
    for i in range(n):
        u = keys[i] // n_nodes
        v = keys[i] % n_nodes
        for a in range(3):
            ru = node_dofs[u, a]
            rv = node_dofs[v, a]
            for b in range(3):
                cu = node_dofs[u, b]
                cv = node_dofs[v, b]
                if ru >= 0 and cv >= 0:
                    rows[m] = ru
                    cols[m] = cv
                    m += 1
                if rv >= 0 and cu >= 0:
                    rows[m] = rv
                    cols[m] = cu
                    m += 1
    return rows[:m], cols[:m]


@njit(cache=True)
def nodal_sum(nodes, R, n_nodes):
    """Sum record vectors (n, 3K) into nodal vectors (n_nodes, 3)."""
    out = np.zeros((n_nodes, 3))
    n, K = nodes.shape
    for i in range(n):
        for k in range(K):
            v = nodes[i, k]
            if v < 0:
                continue
            for a in range(3):
                out[v, a] += R[i, 3 * k + a]
    return out
