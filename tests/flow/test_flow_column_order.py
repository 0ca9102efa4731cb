"""The host LU's column order applied by a gather (implicit.ColumnOrder) against scipy's own
column indexing, A[:, order], and the solve it feeds against a dense solve."""

from types import SimpleNamespace

import numpy as np
import scipy.sparse as sp

from dempore_warp.flow.implicit import ColumnOrder, ImplicitSystem


def _random_csc(rng, n, density, structure_seed):
    pattern = sp.random(n, n, density=density, random_state=structure_seed, format="csc") + sp.eye(n, format="csc")
    pattern.sort_indices()
    A = pattern.copy()
    A.data = rng.normal(size=A.nnz) + 4.0 * (A.indices == np.repeat(np.arange(n), np.diff(A.indptr)))
    return A


def test_gather_is_scipys_column_indexing_to_the_bit():
    rng = np.random.default_rng(3)
    n = 60
    order = rng.permutation(n)
    co = ColumnOrder(order)
    for _ in range(3):  # new values on the same structure: the cached gather
        A = _random_csc(rng, n, 0.08, structure_seed=11)
        P, ref = co.apply(A), A[:, order]
        assert np.array_equal(P.indptr, ref.indptr)
        assert np.array_equal(P.indices, ref.indices)
        assert np.array_equal(P.data, ref.data)
    B = _random_csc(rng, n, 0.15, structure_seed=12)  # another structure: the gather is rebuilt
    P, ref = co.apply(B), B[:, order]
    assert np.array_equal(P.indices, ref.indices) and np.array_equal(P.data, ref.data)


def test_superlu_solve_against_a_dense_solve():
    rng = np.random.default_rng(5)
    n = 80
    ws = SimpleNamespace(orders={})
    for k in range(3):  # the first call orders by COLAMD, the next ones reuse the order
        A = _random_csc(rng, n, 0.06, structure_seed=21)
        b = rng.normal(size=n)
        x = ImplicitSystem.superlu_solve(ws, A, b)
        assert np.allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-10, atol=1e-12)
    assert isinstance(ws.orders[n], ColumnOrder)
