"""CSC index maps over dense matrices (what OSQP/CasADi updates are made of)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from solvers.sparsity import Pattern


def test_values_match_scipy_csc_data():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((6, 5)) * (rng.random((6, 5)) < 0.4)
    pat = Pattern.of_matrix(M)
    ref = sp.csc_matrix(M)
    ref.sort_indices()
    np.testing.assert_array_equal(pat.indptr, ref.indptr)
    np.testing.assert_array_equal(pat.indices, ref.indices)
    np.testing.assert_array_equal(pat.values(M), ref.data)


def test_upper_pattern_keeps_the_upper_triangle():
    M = np.array([[1.0, 2.0, 0.0], [2.0, 3.0, 4.0], [0.0, 4.0, 5.0]])
    pat = Pattern.of_matrix(M, upper=True)
    ref = sp.triu(sp.csc_matrix(M), format="csc")
    np.testing.assert_array_equal(pat.values(M), ref.data)
    assert pat.fits(M)
    # A new entry in the lower triangle is not the upper pattern's business ...
    L = M.copy()
    L[2, 0] = 9.0
    assert pat.fits(L)
    # ... one in the upper triangle is.
    U = M.copy()
    U[0, 2] = 9.0
    assert not pat.fits(U)


def test_fits_detects_new_nonzeros_only():
    M = np.array([[1.0, 0.0], [0.0, 2.0]])
    pat = Pattern.of_matrix(M)
    assert pat.fits(np.array([[5.0, 0.0], [0.0, 0.0]]))  # a stored entry may become 0
    assert not pat.fits(np.array([[1.0, 1e-12], [0.0, 2.0]]))
    np.testing.assert_array_equal(pat.mask(), M != 0)
