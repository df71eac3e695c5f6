"""Index bookkeeping for the monolithic (``kind="mpi"``) block layout of dolfinx.

dolfinx stores a block vector over spaces ``V_0 .. V_n`` as, on each rank,
``[owned(V_0), ..., owned(V_n), ghosts(V_0), ..., ghosts(V_n)]`` (unrolled by
each space's block size), and numbers the global entries rank by rank in the
same owned order. Contributions that add entries by hand (contact, point
loads) need, for a local dof of block ``k``, its position in the local array
and its global index; :class:`BlockLayout` gives both.
"""

from __future__ import annotations

from collections.abc import Sequence

import dolfinx
import numpy as np
from mpi4py import MPI


class BlockLayout:
    """Local and global indices of every dof of a list of function spaces.

    Args:
        spaces: The function spaces of the unknowns, in block order.

    Attributes:
        local_index: Per block, an int32 array mapping the block's local
            unrolled dof (owned first, then ghosts, as in ``Function.x.array``)
            to its position in the local array of the monolithic vector.
        global_index: Per block, an int64 array mapping the same dofs to
            global indices of the monolithic vector/matrix.
        n_owned: Number of owned entries of the monolithic vector on this rank.
        n_global: Global size of the monolithic vector.
    """

    def __init__(self, spaces: Sequence) -> None:
        self.spaces = list(spaces)
        comm = self.spaces[0].mesh.comm
        owned = []
        ghosts = []
        for V in self.spaces:
            im = V.dofmap.index_map
            bs = V.dofmap.index_map_bs
            owned.append(im.size_local * bs)
            ghosts.append(im.num_ghosts * bs)
        self.n_owned = int(sum(owned))
        rank_offset = comm.exscan(self.n_owned, op=MPI.SUM)
        rank_offset = 0 if rank_offset is None else int(rank_offset)
        self.n_global = comm.allreduce(self.n_owned, op=MPI.SUM)
        self.rank_offset = rank_offset
        owned_offsets = np.concatenate([[0], np.cumsum(owned)])
        ghost_offsets = self.n_owned + np.concatenate([[0], np.cumsum(ghosts)])
        self.local_index: list[np.ndarray] = []
        self.global_index: list[np.ndarray] = []
        for k, V in enumerate(self.spaces):
            loc = np.concatenate(
                [
                    owned_offsets[k] + np.arange(owned[k]),
                    ghost_offsets[k] + np.arange(ghosts[k]),
                ]
            ).astype(np.int32)
            self.local_index.append(loc)
            # global index: owned ones are known here; ghosts come from owners
            f = dolfinx.fem.Function(V)
            f.x.array[: owned[k]] = rank_offset + owned_offsets[k] + np.arange(owned[k])
            f.x.scatter_forward()
            self.global_index.append(np.rint(f.x.array).astype(np.int64))

    def block_slices(self) -> tuple[list[slice], list[slice]]:
        """Slices of the owned and ghost parts of each block in the local array."""
        owned, ghost = [], []
        o = 0
        g = self.n_owned
        for V in self.spaces:
            im = V.dofmap.index_map
            bs = V.dofmap.index_map_bs
            owned.append(slice(o, o + im.size_local * bs))
            o += im.size_local * bs
            ghost.append(slice(g, g + im.num_ghosts * bs))
            g += im.num_ghosts * bs
        return owned, ghost
