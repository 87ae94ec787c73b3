"""Fixed CSC sparsity patterns over dense matrices, for sparse backends (OSQP, CasADi).

A sparse solver fixes the nonzero pattern of ``P`` and ``A`` when its workspace is
built; later solves may only change the *values* at those positions. A
:class:`Pattern` remembers the pattern as flat indices into the dense (C-order)
matrix, so extracting the CSC data vector of a new matrix is a single
``ndarray.take`` (no ``scipy.sparse`` object per call), and it can tell in one
more ``take`` whether a new matrix has a nonzero outside the pattern (then the
workspace must be rebuilt, on the union of both patterns, so that it settles).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pattern:
    """CSC pattern of a dense ``(rows, cols)`` matrix.

    Attributes
    ----------
    shape : (int, int)
    indices, indptr : int arrays
        CSC row indices (sorted within each column) and column pointers.
    flat : (nnz,) int array
        ``M.ravel()[flat]`` is the CSC data vector of ``M`` (C-order flat index
        of each stored entry, in CSC order).
    outside : int array
        Flat indices of the entries *not* stored (restricted to the upper
        triangle for ``upper=True`` patterns): ``M`` fits the pattern iff
        ``M.ravel()[outside]`` is all zero.
    """

    shape: tuple[int, int]
    indices: np.ndarray
    indptr: np.ndarray
    flat: np.ndarray
    outside: np.ndarray

    @classmethod
    def of(cls, mask: np.ndarray, *, upper: bool = False) -> Pattern:
        """Pattern of the True entries of a boolean ``mask`` (``upper``: keep i <= j)."""
        mask = np.asarray(mask, dtype=bool)
        rows, cols = mask.shape
        if upper:
            mask = np.triu(mask)
            considered = np.triu(np.ones_like(mask))
        else:
            considered = np.ones_like(mask)
        # Column-major walk over the mask gives CSC order with sorted row indices.
        r, c = np.nonzero(mask.T)  # r = column, c = row
        col, row = r, c
        flat = (row * cols + col).astype(np.intp)
        indptr = np.zeros(cols + 1, dtype=np.int64)
        np.add.at(indptr, col + 1, 1)
        indptr = np.cumsum(indptr)
        outside = np.flatnonzero(considered & ~mask).astype(np.intp)
        return cls((rows, cols), row.astype(np.int64), indptr, flat, outside)

    @classmethod
    def of_matrix(cls, M: np.ndarray, *, upper: bool = False) -> Pattern:
        """Pattern of the nonzeros of ``M``."""
        return cls.of(M != 0, upper=upper)

    @property
    def nnz(self) -> int:
        return int(self.flat.shape[0])

    def mask(self) -> np.ndarray:
        """Boolean ``(rows, cols)`` mask of the stored entries."""
        out = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        out[self.flat] = True
        return out.reshape(self.shape)

    def values(self, M: np.ndarray) -> np.ndarray:
        """CSC data vector of ``M`` on this pattern, shape ``(nnz,)``."""
        return M.ravel().take(self.flat)

    def fits(self, M: np.ndarray) -> bool:
        """True when every nonzero of ``M`` (in the considered triangle) is stored."""
        return not M.ravel().take(self.outside).any()
