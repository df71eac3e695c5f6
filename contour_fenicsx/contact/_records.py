"""Record layout of the contact kernels: what one active contact point stores.

Every evaluation kernel returns record sets ``(nodes, R, J, fi, ii, keys)``:
``nodes`` (n, K) the contact nodes of each point (-1 where unused), ``R``
(n, 3K) and ``J`` (n, 3K, 3K) its residual and tangent over those nodes,
``fi`` (n, N_FINFO) and ``ii`` (n, N_IINFO) the float and integer columns
named below, ``keys`` the history key of each point. The wall and obstacle
kernels count the active points in a first sweep, allocate, and fill in a
second one; the wire-wire kernel lists its active points in one geometry
pass, allocates, and fills in their records.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# float info columns
FI_GAP = 0
FI_TN = 1
FI_TT = 2  # 3 entries: tangential traction vector
FI_WEIGHT = 5
FI_POINT = 6  # 3 entries: slave contact point
FI_NORMAL = 9  # 3 entries
FI_SLIPINC = 12  # |tangential relative displacement increment|
FI_ZONE = 13  # weight of the wire-wire contact next to an excluded zone (1 elsewhere, see eval_wire_wire_pieces)
N_FINFO = 14
# integer info columns
II_KIND = 0
II_SLAVE = 1
II_MASTER = 2
II_PARTNER = 3
II_SLOT = 4
II_STICK = 5
N_IINFO = 6

KIND_POINT = 0  # wire-wire point contact (closest points of two centreline pieces)
KIND_LINE = 1  # wire-wire line contact (Gauss point to centreline piece)
KIND_WALL = 2  # wire Gauss point to wall triangle
KIND_OBSTACLE = 3  # wire Gauss point to rigid analytic surface


@njit(cache=True)
def _alloc(n, K, want_jac):
    nodes = np.full((n, K), -1, dtype=np.int64)
    R = np.zeros((n, 3 * K))
    J = np.zeros((n if want_jac else 0, 3 * K, 3 * K))
    fi = np.zeros((n, N_FINFO))
    ii = np.zeros((n, N_IINFO), dtype=np.int64)
    keys = np.zeros(n, dtype=np.int64)
    return nodes, R, J, fi, ii, keys


@njit(cache=True)
def _store(m, nodes, R, J, fi, ii, keys, nodes_k, Rk, Jk, want_jac, g, tn, tt, omega, point, nrm, slipinc,
           kind, slave, master, partner, slot, stick, key):
    K = nodes.shape[1]
    for k in range(K):
        nodes[m, k] = nodes_k[k]
    R[m, :] = Rk
    if want_jac:
        J[m, :, :] = Jk
    fi[m, FI_GAP] = g
    fi[m, FI_TN] = tn
    fi[m, FI_TT:FI_TT + 3] = tt
    fi[m, FI_WEIGHT] = omega
    fi[m, FI_POINT:FI_POINT + 3] = point
    fi[m, FI_NORMAL:FI_NORMAL + 3] = nrm
    fi[m, FI_SLIPINC] = slipinc
    fi[m, FI_ZONE] = 1.0
    ii[m, II_KIND] = kind
    ii[m, II_SLAVE] = slave
    ii[m, II_MASTER] = master
    ii[m, II_PARTNER] = partner
    ii[m, II_SLOT] = slot
    ii[m, II_STICK] = stick
    keys[m] = key


# --------------------------------------------------------------------------
# history lookup: committed tangential tractions by key
# --------------------------------------------------------------------------
@njit(cache=True)
def _lookup(keys, key):
    if keys.shape[0] == 0:
        return -1
    i = np.searchsorted(keys, key)
    if i < keys.shape[0] and keys[i] == key:
        return i
    return -1


@njit(cache=True)
def _history(keys, tau, key, alt1, alt2):
    """Committed traction for ``key`` (or, failing that, alt1 / alt2)."""
    i = _lookup(keys, key)
    if i < 0 and alt1 >= 0:
        i = _lookup(keys, alt1)
    if i < 0 and alt2 >= 0:
        i = _lookup(keys, alt2)
    out = np.zeros(3)
    if i >= 0:
        out[:] = tau[i]
    return out


@njit(cache=True)
def _slave_run_end(cand, k0):
    """End of the run of candidates ``cand[k0:]`` (sorted by slave) that share the slave ``cand[k0, 0]``."""
    s = cand[k0, 0]
    k1 = k0
    while k1 < cand.shape[0] and cand[k1, 0] == s:
        k1 += 1
    return k1
