"""The host Newton's block LU (flow/block_lu.py) against numpy: the solution against a dense
solve, the fill of the minimum-degree order against a dense elimination, and the refusal of a
singular pivot block, which ImplicitSystem.lu_solve then hands to SuperLU."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import Delaunay

from dempore_warp.flow.block_lu import BlockLU, minimum_degree
from dempore_warp.flow.implicit import ImplicitSystem


def _vp_graph(rng, n):
    """Throats (ti, tj) of a Delaunay triangulation of n random points: a planar VP graph."""
    tri = Delaunay(rng.random((n, 2)))
    e = np.concatenate([tri.simplices[:, [0, 1]], tri.simplices[:, [1, 2]], tri.simplices[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return e[:, 0], e[:, 1]


def _jacobian(rng, n, ti, tj, singular_vp=None):
    """A 2n x 2n CSC matrix in the Newton's layout (rows liquid 0..n-1, gas n..2n-1; columns q,
    s): a 2 x 2 block per VP and per throat in both directions, every block dense. The diagonal
    blocks are an accumulation block [[a, b], [c, -d]] (a, b, c, d > 0) plus the off-diagonal
    blocks' magnitudes; ``singular_vp``: that VP's diagonal block has a zero q column."""
    vi = np.concatenate([np.arange(n), ti, tj])
    vj = np.concatenate([np.arange(n), tj, ti])
    rows, cols, vals = [], [], []
    nb = len(vi)
    blocks = rng.normal(size=(nb, 2, 2))
    acc = rng.uniform(0.5, 2.0, size=(n, 4))
    blocks[:n] = np.stack([acc[:, 0], acc[:, 1], acc[:, 2], -acc[:, 3]], axis=1).reshape(n, 2, 2)
    off = np.abs(blocks[n:]).sum(axis=(1, 2))
    scale = np.bincount(vi[n:], weights=off, minlength=n)
    blocks[:n, 0, 0] += scale
    blocks[:n, 1, 1] -= scale
    if singular_vp is not None:
        blocks[singular_vp, :, 0] = 0.0
    for r in range(2):
        for c in range(2):
            rows.append(r * n + vi)
            cols.append(c * n + vj)
            vals.append(blocks[:, r, c])
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * n, 2 * n))
    A.sort_indices()
    return A


@pytest.mark.parametrize("n", [1, 2, 40, 300])
def test_block_lu_solves_as_a_dense_solve(n):
    rng = np.random.default_rng(n)
    ti, tj = _vp_graph(rng, n) if n >= 3 else (np.arange(n - 1), np.arange(1, n))
    A = _jacobian(rng, n, ti, tj)
    lu = BlockLU(n, ti, tj, A.indptr, A.indices)
    for _ in range(3):  # new values on the same structure
        A.data = _jacobian(rng, n, ti, tj).data
        assert lu.matches(A) and lu.factor(A)
        b = rng.normal(size=2 * n)
        x = lu.solve(b)
        assert x is not None
        np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)


def test_minimum_degree_fill_holds_every_nonzero_of_a_dense_elimination():
    """Eliminating the reordered block matrix densely (no pivoting) leaves nonzeros only on the
    diagonal and at each pivot's later neighbours: the fill the schedule updates is complete."""
    rng = np.random.default_rng(7)
    n = 60
    ti, tj = _vp_graph(rng, n)
    order, later = minimum_degree(n, ti, tj)
    assert np.array_equal(np.sort(order), np.arange(n))
    pos = np.empty(n, dtype=np.int64)
    pos[order] = np.arange(n)
    G = np.eye(n)
    G[pos[ti], pos[tj]] = G[pos[tj], pos[ti]] = 1.0
    M = G * rng.uniform(0.1, 1.0, size=(n, n)) + n * np.eye(n)  # diagonally dominant: no pivoting
    for k in range(n):  # dense Gaussian elimination
        M[k + 1 :, k] /= M[k, k]
        M[k + 1 :, k + 1 :] -= np.outer(M[k + 1 :, k], M[k, k + 1 :])
    allowed = np.eye(n, dtype=bool)
    for k, r in enumerate(later):
        assert np.all(r > k)
        allowed[r, k] = allowed[k, r] = True
    assert not np.any((np.abs(M) > 1e-14) & ~allowed)
    assert sum(len(r) for r in later) >= len(ti)  # every throat is a block of the fill


def test_singular_pivot_block_is_refused_and_lu_solve_takes_superlu():
    """The first pivot's diagonal block with a zero q column (J itself regular: the column has
    entries in the neighbours' rows): the block LU refuses it and lu_solve's answer is SuperLU's."""
    rng = np.random.default_rng(11)
    n = 50
    ti, tj = _vp_graph(rng, n)
    A = _jacobian(rng, n, ti, tj)
    lu = BlockLU(n, ti, tj, A.indptr, A.indices)
    A = _jacobian(rng, n, ti, tj, singular_vp=int(lu.order[0]))
    assert not lu.factor(A)
    b = rng.normal(size=2 * n)
    ws = SimpleNamespace(m=SimpleNamespace(n_pores=n), throat_i=ti, throat_j=tj, orders={"block": lu}, general_solves=0)
    ws.superlu_solve = lambda A_, b_: ImplicitSystem.superlu_solve(ws, A_, b_)
    x = ImplicitSystem.lu_solve(ws, A, b)
    assert ws.general_solves == 1
    np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)
    A = _jacobian(rng, n, ti, tj)  # a regular one again: the block LU's own answer
    x = ImplicitSystem.lu_solve(ws, A, b)
    assert ws.general_solves == 1
    np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)


def test_an_entry_off_the_vp_graph_is_refused():
    rng = np.random.default_rng(2)
    n = 20
    ti, tj = _vp_graph(rng, n)
    A = _jacobian(rng, n, ti, tj)
    with pytest.raises(ValueError, match="no throat joins"):
        BlockLU(n, ti[1:], tj[1:], A.indptr, A.indices)  # J has the first throat's blocks, the graph not


def test_schedule_built_in_chunks_is_the_same(monkeypatch):
    from dempore_warp.flow import block_lu

    rng = np.random.default_rng(4)
    n = 120
    ti, tj = _vp_graph(rng, n)
    A = _jacobian(rng, n, ti, tj)
    whole = BlockLU(n, ti, tj, A.indptr, A.indices)
    monkeypatch.setattr(block_lu, "CHUNK", 7)  # many chunks, some pivots alone over the chunk size
    chunked = BlockLU(n, ti, tj, A.indptr, A.indices)
    for name in ("_target", "_left", "_right", "_ustart"):
        assert np.array_equal(getattr(whole, name).numpy(), getattr(chunked, name).numpy())


def test_a_fill_over_the_update_limit_goes_to_superlu(monkeypatch):
    import functools

    from dempore_warp.flow import block_lu, implicit

    rng = np.random.default_rng(6)
    n = 60
    ti, tj = _vp_graph(rng, n)
    A = _jacobian(rng, n, ti, tj)
    with pytest.raises(block_lu.ScheduleTooLarge, match="block updates"):
        BlockLU(n, ti, tj, A.indptr, A.indices, max_updates=10)
    monkeypatch.setattr(implicit, "BlockLU", functools.partial(BlockLU, max_updates=10))
    ws = SimpleNamespace(m=SimpleNamespace(n_pores=n), throat_i=ti, throat_j=tj, orders={}, general_solves=0)
    ws.superlu_solve = lambda A_, b_: ImplicitSystem.superlu_solve(ws, A_, b_)
    b = rng.normal(size=2 * n)
    for _ in range(2):  # refused once, then SuperLU without another try
        x = ImplicitSystem.lu_solve(ws, A, b)
        np.testing.assert_allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-9, atol=1e-12)
    assert ws.orders["block"] is False and ws.general_solves == 1
