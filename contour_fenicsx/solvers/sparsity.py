"""Matrices whose pattern is the finite element pattern plus extra couplings.

dolfinx creates Jacobians with exactly the pattern of its forms and PETSc
refuses new nonzeros afterwards. Contact couples dofs that no form couples
(two wires, a wire and the wall), so the solver builds one ``MPIAIJ`` matrix
in dolfinx's block layout whose pattern is the union of the forms' pattern and
the couplings a contribution asks for. dolfinx assembles into it unchanged
(same local-to-global map); contributions add their entries with global
indices. It is rebuilt only when a contribution's pattern changes.
"""

from __future__ import annotations

from collections.abc import Sequence

import dolfinx.fem.petsc
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from contour_fenicsx.solvers._sparsity_kernels import kept_entries, merge_positions, scatter_kept
from contour_fenicsx.solvers.layout import BlockLayout

#: Compiled block Jacobian forms, as for ``dolfinx.fem.petsc.create_matrix`` (``None`` blocks allowed).
BlockForms = Sequence[Sequence[dolfinx.fem.Form]]
#: Global (rows, cols) index pairs.
Pairs = tuple[np.ndarray, np.ndarray]


def sorted_unique(a: np.ndarray) -> np.ndarray:
    """Sorted unique values, by sorting (``np.unique`` hashes int64, which is slower)."""
    a = np.sort(np.asarray(a), kind="stable")
    if len(a) == 0:
        return a
    keep = np.empty(len(a), dtype=bool)
    keep[0] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


def _exchange_to_owners(comm: MPI.Comm, rows: np.ndarray, cols: np.ndarray, ranges: np.ndarray) -> Pairs:
    """Send (row, col) pairs to the ranks that own the rows."""
    if comm.size == 1:
        return rows, cols
    owner = np.searchsorted(ranges, rows, side="right") - 1
    order = np.argsort(owner, kind="stable")
    rows, cols, owner = rows[order], cols[order], owner[order]
    counts = np.bincount(owner, minlength=comm.size).astype(np.int64)
    recv_counts = np.empty(comm.size, dtype=np.int64)
    comm.Alltoall(counts, recv_counts)
    sdispl = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rdispl = np.concatenate([[0], np.cumsum(recv_counts)[:-1]])
    out = []
    for arr in (rows, cols):
        recv = np.empty(int(recv_counts.sum()), dtype=np.int64)
        comm.Alltoallv([arr.astype(np.int64), counts, sdispl, MPI.INT64_T], [recv, recv_counts, rdispl, MPI.INT64_T])
        out.append(recv)
    return out[0], out[1]


class ExtendedPattern:
    """The forms' finite element pattern (computed once) plus extra couplings.

    Computing the FE pattern costs one Jacobian assembly, so it is done once
    and kept as sorted keys; :meth:`create` makes a new matrix and
    :meth:`update` re-preallocates an existing one *in place* (same PETSc
    object, same local-to-global map), which is what a solver needs when a
    contribution's pattern grows between two Newton iterations: SNES and its
    KSP keep their handle on the matrix. After :meth:`update` the factorization
    must be redone from scratch (reset the PC), since MUMPS does not notice the
    new structure by itself.

    Args:
        J_forms: Compiled block Jacobian forms (as for ``create_matrix``).
        layout: The :class:`BlockLayout` of the unknowns.
    """

    def __init__(self, J_forms: BlockForms, layout: BlockLayout) -> None:
        A0 = dolfinx.fem.petsc.create_matrix(J_forms, kind="mpi")
        self.comm = A0.getComm().tompi4py()
        self._petsc_comm = A0.getComm()
        self.rstart, self.rend = A0.getOwnershipRange()
        self.ranges = np.array(A0.getOwnershipRanges(), dtype=np.int64)
        self.n_local = self.rend - self.rstart
        self.N = A0.getSize()[0]
        self.col_sizes = (A0.getLocalSize()[1], A0.getSize()[1])
        # PETSc squeezes preallocated but unset entries out at assembly: insert the
        # forms' element matrices (explicit zeros are kept) so the pattern survives.
        dolfinx.fem.petsc.assemble_matrix(A0, J_forms)  # type: ignore[arg-type]  # singledispatch: into A0
        A0.assemble()
        indptr, indices, _ = A0.getValuesCSR()
        lrows = np.repeat(np.arange(self.n_local, dtype=np.int64), np.diff(indptr))
        self.fe_keys = lrows * np.int64(self.N) + np.asarray(indices, dtype=np.int64)  # sorted, unique
        self.lgmap = A0.getLGMap()
        A0.destroy()

    def _owned_keys(self, extra: Sequence[Pairs]) -> np.ndarray:
        """Sorted unique keys ``local row * N + column`` of the pairs in ``extra`` that this rank owns (collective)."""
        er = np.concatenate([np.asarray(r, dtype=np.int64) for r, _ in extra]) if extra else np.zeros(0, np.int64)
        ec = np.concatenate([np.asarray(c, dtype=np.int64) for _, c in extra]) if extra else np.zeros(0, np.int64)
        er, ec = _exchange_to_owners(self.comm, er, ec, self.ranges)
        return sorted_unique((er - self.rstart) * np.int64(self.N) + ec)

    @staticmethod
    def _merge(key: np.ndarray, ek: np.ndarray) -> np.ndarray:
        """Sorted unique ``key`` with the sorted unique ``ek`` merged in (no re-sorting of ``key``)."""
        pos = np.searchsorted(key, ek)
        inside = pos < len(key)
        is_new = np.ones(len(ek), dtype=bool)
        is_new[inside] = key[pos[inside]] != ek[inside]
        return np.insert(key, pos[is_new], ek[is_new])

    def _csr(self, extra: Sequence[Pairs]) -> tuple[np.ndarray, np.ndarray]:
        self._key = self._merge(self.fe_keys, self._owned_keys(extra))
        return self._csr_of_keys()

    def _csr_of_keys(self) -> tuple[np.ndarray, np.ndarray]:
        key = self._key
        col = (key % self.N).astype(PETSc.IntType)
        indptr = np.zeros(self.n_local + 1, dtype=np.int64)
        indptr[1:] = np.cumsum(np.bincount(key // self.N, minlength=self.n_local))
        return indptr.astype(PETSc.IntType), col

    def create(self, extra: Sequence[Pairs]) -> PETSc.Mat:
        """A new zeroed matrix with the FE pattern plus ``extra`` (global (rows, cols))."""
        indptr, col = self._csr(extra)
        A = PETSc.Mat().createAIJ(
            size=((self.n_local, self.N), self.col_sizes),
            csr=(indptr, col, np.zeros(len(col), dtype=PETSc.ScalarType)),  # type: ignore[arg-type]  # stubs: arrays
            comm=self._petsc_comm,
        )
        A.setLGMap(*self.lgmap)
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)  # type: ignore[arg-type]  # stubs: enums are int
        A.assemble()
        return A

    def update(self, A: PETSc.Mat, extra: Sequence[Pairs]) -> None:
        """Re-preallocate ``A`` in place with the FE pattern plus ``extra`` (values zeroed)."""
        indptr, col = self._csr(extra)
        A.setPreallocationCSR((indptr, col))  # type: ignore[arg-type]  # stubs: arrays
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)  # type: ignore[arg-type]  # stubs: enums are int

    def grow(self, A: PETSc.Mat, added: Sequence[Pairs]) -> None:
        """Re-preallocate ``A`` (made by :meth:`create` or :meth:`update`) with the pairs ``added`` as well.

        The same pattern as :meth:`update` with the old extra pairs and ``added`` together, without sorting
        the old ones again: a contact pattern that grows by a few pairs at a time costs a merge instead of
        a sort of all its entries.
        """
        self._key = self._merge(self._key, self._owned_keys(added))
        indptr, col = self._csr_of_keys()
        A.setPreallocationCSR((indptr, col))  # type: ignore[arg-type]  # stubs: arrays
        A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)  # type: ignore[arg-type]  # stubs: enums are int


def create_extended_matrix(J_forms: BlockForms, layout: BlockLayout, extra: Sequence[Pairs]) -> PETSc.Mat:
    """Create an AIJ matrix with the FE pattern of ``J_forms`` plus ``extra``.

    Args:
        J_forms: Compiled block Jacobian forms (as for ``create_matrix``).
        layout: The :class:`BlockLayout` of the unknowns.
        extra: Sequences of (rows, cols) global index arrays; rows may be
            owned by any rank (they are sent to their owners).

    Returns:
        A zeroed matrix with dolfinx's local-to-global map, ready for
        ``assemble_matrix`` and ``setValues(..., ADD_VALUES)``.
    """
    return ExtendedPattern(J_forms, layout).create(extra)


class NonzeroCopy:
    """The nonzero entries of an AIJ matrix, as a matrix of their own: the one to factorize.

    A contact Jacobian's pattern holds every candidate pair within the search
    skin and stays put between candidate rebuilds, so most of its contact
    entries are explicit zeros at any one iterate (pairs not in contact). A
    direct solver factorizes them as if they were coupled. This copy keeps the
    diagonal and the entries larger than ``drop_tol`` times the largest of
    their row, now or at any update since its pattern was last built (entries
    at round-off level come and go between iterates and would force a rebuild
    at each). Its pattern is a set of global (row, column) pairs, independent
    of the source's: a source whose pattern grew (new contact candidates) is
    mapped onto it again, and the copy keeps its pattern, and so its symbolic
    factorization, as long as every entry to keep has a place in it. It is rebuilt when an entry to
    keep appears outside it, and at the first update after :meth:`restart`.

    Args:
        comm: The matrix's communicator (rebuild decisions are collective).
        drop_tol: Entries at most this fraction of their row's largest are
            left out (round-off: their effect on the factors is below the
            factorization's own).
        grow_limit: When the sticky pattern holds more than this many times
            the entries kept now, a rebuild starts afresh from those.
    """

    def __init__(self, comm: MPI.Comm, *, drop_tol: float = 1e-14, grow_limit: float = 1.25) -> None:
        if not (0.0 <= drop_tol < 1e-6):
            raise ValueError(f"drop_tol must lie in [0, 1e-6), got {drop_tol!r}")
        if not grow_limit >= 1.0:
            raise ValueError(f"grow_limit must be >= 1, got {grow_limit!r}")
        self.comm = comm
        self.drop_tol = float(drop_tol)
        self.grow_limit = float(grow_limit)
        self.P: PETSc.Mat | None = None
        self._source: Pairs | None = None  # (indptr, indices) of the source pattern the maps refer to
        self._source_keys: np.ndarray = np.zeros(0, dtype=np.int64)  # global row * n_cols + col of each entry
        self._rows: np.ndarray = np.zeros(0, dtype=np.int64)  # local row of each entry of the source
        self._diag: np.ndarray = np.zeros(0, dtype=bool)  # whether each entry of the source is diagonal
        self._keys: np.ndarray | None = None  # sorted global keys of P's pattern (owned rows); None: rebuild
        self._position: np.ndarray | None = None  # each source entry's index in P's pattern (-1: none)
        self._values: np.ndarray = np.zeros(0)  # P's values, in the order of its keys
        self.rebuilds = 0
        self.remaps = 0

    def invalidate(self) -> None:
        """The source matrix was re-preallocated: the next :meth:`update` maps it onto the copy again."""
        self._source = None

    def restart(self) -> None:
        """Build the pattern afresh at the next :meth:`update`, from the entries of that matrix alone.

        The solver calls it at the start of each solve: the pattern then depends on the solve's own
        iterates only, and a run resumed from a checkpoint between two solves factorizes the same
        matrices, in the same order, as the run that wrote it (MUMPS's analysis can depend on the values
        it sees, not only on the pattern).
        """
        self._keys = None

    def create_like(self, A: PETSc.Mat) -> PETSc.Mat:
        """A matrix of ``A``'s layout and pattern, to be filled by :meth:`update`."""
        if self.P is not None:
            self.P.destroy()
        self.P = A.duplicate(copy=False)
        self._source = None
        self._keys = None
        return self.P

    def update(self, A: PETSc.Mat) -> bool:
        """Copy ``A``'s entries into :attr:`P` (collective); True when the pattern of ``P`` was rebuilt.

        ``P`` is filled in coordinate form (``setPreallocationCOO`` at a rebuild, ``setValuesCOO``
        after): a copy that keeps its pattern is one pass over ``A``'s entries and one copy in
        PETSc, not a ``MatSetValues`` per row. ``A``'s own pattern is taken to be the one of the
        last update while its row pointers are: whoever re-preallocates ``A`` calls
        :meth:`invalidate` (a grown pattern changes the row pointers anyway).
        """
        assert self.P is not None, "create_like() first"
        indptr, indices, data = A.getValuesCSR()
        n_rows = len(indptr) - 1
        r0 = A.getOwnershipRange()[0]
        n_cols = np.int64(A.getSize()[1])
        same_source = (self._source is not None and len(self._source[1]) == len(indices)
                       and np.array_equal(self._source[0], indptr))
        if not same_source:
            self._rows = np.repeat(np.arange(n_rows), np.diff(indptr))
            self._diag = indices == self._rows + r0
            self._source = (indptr.copy(), indices.copy())
            self._source_keys = (self._rows + r0).astype(np.int64) * n_cols + np.asarray(indices, dtype=np.int64)
            self._position = None
        if self._keys is not None and self._position is None:
            self._position = _positions(self._source_keys, self._keys)
            self.remaps += 1
        outside = (self._keys is None or self._position is None
                   or scatter_kept(indptr, data, self._diag, self.drop_tol, self._position, self._values))
        if not self.comm.allreduce(bool(outside), op=MPI.LOR):
            self.P.setValuesCOO(self._values, addv=PETSc.InsertMode.INSERT_VALUES)  # type: ignore[arg-type]  # stubs: arrays, enums
            return False
        kept = self._source_keys[kept_entries(indptr, data, self._diag, self.drop_tol)]  # sorted: CSR order
        now = sorted_unique(kept)
        keys = now
        if self._keys is not None:
            sticky = sorted_unique(np.concatenate([self._keys, now]))
            if len(sticky) <= self.grow_limit * len(now):
                keys = sticky
        self._keys = keys
        self._position = _positions(self._source_keys, keys)
        self._values = np.zeros(len(keys))
        scatter_kept(indptr, data, self._diag, self.drop_tol, self._position, self._values)
        rows, cols = (keys // n_cols).astype(PETSc.IntType), (keys % n_cols).astype(PETSc.IntType)
        self.P.setPreallocationCOO(rows, cols)
        self.P.setValuesCOO(self._values, addv=PETSc.InsertMode.INSERT_VALUES)  # type: ignore[arg-type]  # stubs: arrays, enums
        self.rebuilds += 1
        return True

    def destroy(self) -> None:
        """Free the copy."""
        if self.P is not None:
            self.P.destroy()
            self.P = None


def _positions(source_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Index of each of ``source_keys`` in the sorted ``keys`` (-1 where absent).

    A CSR source's keys ascend (rows in order, sorted columns): then one merge pass; else a binary search.
    """
    if len(source_keys) < 2 or bool(np.all(source_keys[1:] > source_keys[:-1])):
        return merge_positions(source_keys, keys)
    pos = np.searchsorted(keys, source_keys)
    found = pos < len(keys)
    found[found] = keys[pos[found]] == source_keys[found]
    return np.where(found, pos, -1).astype(np.int64)
