"""Oracle tests of the device BiCGSTAB (flow/bicgstab.py): against SciPy's sparse LU (the
solution) and SciPy's own BiCGSTAB with the same preconditioner (the iteration count: both are
right-preconditioned van der Vorst recurrences with the same stopping rule), the residual its
recurrence reports against |b - A x| recomputed, its limits (maxiter, b = 0), and the device
loop's captured solve replayed for a new right-hand side."""

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp
import warp.sparse as wsp
from scipy.sparse.linalg import LinearOperator, bicgstab, spsolve

from dempore_warp.flow.bicgstab import BiCGSTAB
from dempore_warp.flow.blockops import to_scipy


def _system(n=600, seed=0):
    """A random non-symmetric block matrix (2 x 2 blocks, 5 per row), diagonally dominant enough
    to be solvable but not so much that BiCGSTAB converges in a couple of iterations."""
    rng = np.random.default_rng(seed)
    rows = np.concatenate([np.repeat(np.arange(n), 4), np.arange(n)])
    cols = np.concatenate([rng.integers(0, n, 4 * n), np.arange(n)])
    vals = rng.standard_normal((5 * n, 2, 2)) * 0.4
    vals[4 * n :] += 2.5 * np.eye(2)
    A = wsp.bsr_zeros(n, n, wp.mat22d)
    wsp.bsr_set_from_triplets(
        A, wp.array(rows.astype(np.int32)), wp.array(cols.astype(np.int32)), wp.array(vals, dtype=wp.mat22d)
    )
    J = to_scipy(A).tocsr()
    diag = np.stack([J[2 * i : 2 * i + 2, 2 * i : 2 * i + 2].toarray() for i in range(n)])
    inv = np.linalg.inv(diag)
    return A, J, inv, rng


def _block_jacobi(inv):
    inv_d = wp.array(inv, dtype=wp.mat22d)

    @wp.kernel
    def apply(inv: wp.array(dtype=wp.mat22d), x: wp.array(dtype=wp.vec2d), z: wp.array(dtype=wp.vec2d)):
        i = wp.tid()
        z[i] = inv[i] * x[i]

    def precondition(x, z):
        wp.launch(apply, len(inv), inputs=[inv_d, x], outputs=[z])

    return precondition


def test_solves_like_lu_in_scipy_bicgstab_iterations():
    A, J, inv, rng = _system()
    n = len(inv)
    b_np = rng.standard_normal((n, 2))
    b, x = wp.array(b_np, dtype=wp.vec2d), wp.zeros(n, dtype=wp.vec2d)
    sv = BiCGSTAB(A, _block_jacobi(inv), b, x, tol=1e-10, atol=0.0, maxiter=300)
    it, r2, tol2 = (a.numpy()[0] for a in sv.solve())
    xs = x.numpy().reshape(-1)
    ref = spsolve(J.tocsc(), b_np.reshape(-1))
    assert np.abs(xs - ref).max() <= 1e-8 * np.abs(ref).max()
    true_r = np.linalg.norm(b_np.reshape(-1) - J @ xs)
    assert np.sqrt(r2) <= np.sqrt(tol2) and abs(true_r - np.sqrt(r2)) <= 1e-3 * np.sqrt(tol2)
    assert np.isclose(tol2, 1e-20 * np.sum(b_np**2))
    # SciPy's BiCGSTAB with the same block-Jacobi M, the same stopping rule
    Minv = sp.block_diag(list(inv)).tocsr()
    count = []
    _, info = bicgstab(
        J,
        b_np.reshape(-1),
        rtol=1e-10,
        atol=0.0,
        maxiter=300,
        M=LinearOperator(J.shape, matvec=lambda v: Minv @ v),
        callback=lambda xk: count.append(1),
    )
    assert info == 0 and 5 <= it <= 300 and abs(int(it) - len(count)) <= 1, (it, len(count))


def test_maxiter_and_zero_right_hand_side():
    A, J, inv, rng = _system(seed=1)
    n = len(inv)
    b, x = wp.array(rng.standard_normal((n, 2)), dtype=wp.vec2d), wp.zeros(n, dtype=wp.vec2d)
    sv = BiCGSTAB(A, _block_jacobi(inv), b, x, tol=1e-14, atol=0.0, maxiter=3, check_every=2)
    it, r2, tol2 = (a.numpy()[0] for a in sv.solve())
    assert it == 3 and r2 > tol2  # stopped by maxiter although the host checks every 2 (no-ops after)
    full = BiCGSTAB(A, _block_jacobi(inv), b, wp.zeros(n, dtype=wp.vec2d), tol=1e-14, atol=0.0, maxiter=200)
    full.solve()
    x3 = x.numpy().copy()
    sv.maxiter = 300
    sv.solve()
    assert not np.allclose(x3, x.numpy())  # the 3-iteration iterate is not the converged one
    b.zero_()
    x.fill_(wp.vec2d(1.0, 1.0))
    it, r2, _ = (a.numpy()[0] for a in sv.solve())
    assert it == 0 and r2 == 0.0 and not x.numpy().any()  # b = 0: x = 0 at once


def test_device_loop_graph_replays_for_a_new_right_hand_side():
    A, J, inv, rng = _system(seed=2)
    n = len(inv)
    b, x = wp.zeros(n, dtype=wp.vec2d), wp.zeros(n, dtype=wp.vec2d)
    sv = BiCGSTAB(A, _block_jacobi(inv), b, x, tol=1e-10, atol=0.0, maxiter=120, device_loop=True)
    for k in range(3):  # launched, captured, replayed
        b_np = rng.standard_normal((n, 2))
        b.assign(b_np)
        it = int(sv.solve()[0].numpy()[0])
        ref = spsolve(J.tocsc(), b_np.reshape(-1))
        assert 0 < it < 120 and np.abs(x.numpy().reshape(-1) - ref).max() <= 1e-8 * np.abs(ref).max(), k
        assert (sv.graph is not None) == (k >= 1)


@pytest.mark.parametrize("scale", [1e-12, 1e12])
def test_scale_invariant_iterations(scale):
    """The recurrence has no absolute thresholds but atol: scaling b scales x, same iterations."""
    A, J, inv, rng = _system(seed=3)
    n = len(inv)
    b_np = rng.standard_normal((n, 2))
    its, xs = [], []
    for s in (1.0, scale):
        b, x = wp.array(s * b_np, dtype=wp.vec2d), wp.zeros(n, dtype=wp.vec2d)
        its.append(int(BiCGSTAB(A, _block_jacobi(inv), b, x, tol=1e-9, atol=0.0, maxiter=300).solve()[0].numpy()[0]))
        xs.append(x.numpy() / s)
    assert its[0] == its[1] and np.allclose(xs[0], xs[1], rtol=1e-9, atol=1e-12 * np.abs(xs[0]).max())
