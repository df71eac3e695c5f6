"""Insert dense contact blocks into a PETSc matrix from Numba (private).

``MatSetValues`` is called once per contact record with *global* indices; a
negative index skips that row or column (Dirichlet dofs). Rows owned by
another rank go through PETSc's stash and reach their owner at assembly.
"""

from __future__ import annotations

import dolfinx.fem.petsc
import numba
import numpy as np
from llvmlite import binding as _llvm
from numba import njit
from petsc4py import PETSc

_llvm.load_library_permanently(str(dolfinx.fem.petsc.get_petsc_lib()))

_int = numba.from_dtype(PETSc.IntType)
_scalar = numba.from_dtype(PETSc.ScalarType)
_sig = numba.core.typing.signature(
    numba.core.types.intc,
    numba.core.types.uintp,
    _int,
    numba.core.types.CPointer(_int),
    _int,
    numba.core.types.CPointer(_int),
    numba.core.types.CPointer(_scalar),
    numba.core.types.intc,
)
_MatSetValues = numba.core.types.ExternalFunction("MatSetValues", _sig)
ADD_VALUES = int(PETSc.InsertMode.ADD_VALUES)


@njit(cache=True)
def _insert_blocks(handle, dofs, J, mode):
    n, nd = dofs.shape
    idx = np.empty(nd, dtype=np.int32)
    vals = np.empty(nd * nd)
    err = 0
    for i in range(n):
        for a in range(nd):
            idx[a] = dofs[i, a]
        for a in range(nd):
            for b in range(nd):
                vals[a * nd + b] = J[i, a, b]
        ierr = _MatSetValues(handle, nd, idx.ctypes, nd, idx.ctypes, vals.ctypes, mode)
        if ierr != 0:
            err = ierr
            break
    return err


def insert_blocks(A: PETSc.Mat, dofs: np.ndarray, J: np.ndarray) -> None:
    """Add ``J[i]`` at rows/cols ``dofs[i]`` (global, -1 skipped) of ``A``."""
    if len(dofs) == 0:
        return
    if PETSc.IntType != np.int32:  # pragma: no cover - this build uses 32-bit PetscInt
        for d, Jk in zip(dofs, J):
            A.setValues(d, d, Jk, addv=PETSc.InsertMode.ADD_VALUES)  # type: ignore[arg-type]  # stub types the mode int
        return
    err = _insert_blocks(A.handle, np.ascontiguousarray(dofs), np.ascontiguousarray(J), ADD_VALUES)
    if err != 0:
        raise RuntimeError(
            f"MatSetValues failed with PETSc error {err} while adding contact entries: a contact coupled "
            "dofs outside the matrix pattern (a bug in the candidate bookkeeping; please report it)"
        )
