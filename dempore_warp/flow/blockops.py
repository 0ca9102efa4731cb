"""Overloaded Warp functions on the entries of the device Newton's linear systems, so that one
generic kernel (``dtype=Any``) serves both: 2 x 2 blocks over (q, s) per VP (``wp.mat22d``,
vectors ``wp.vec2d``), or one float64 per VP where the network holds no gas (the liquid rows
alone: newton_device.LiquidSolve). Used by amg.py and bicgstab.py; ``to_scipy`` copies such a
matrix to the host."""

from __future__ import annotations

import scipy.sparse as sp
import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def zero_of(x: wp.float64):
    return wp.float64(0.0)


@wp.func
def zero_of(x: wp.vec2d):  # noqa: F811 (an overload)
    return wp.vec2d()


@wp.func
def zero_of(x: wp.mat22d):  # noqa: F811
    return wp.mat22d()


@wp.func
def vdot(a: wp.float64, b: wp.float64):
    return a * b


@wp.func
def vdot(a: wp.vec2d, b: wp.vec2d):  # noqa: F811
    return wp.dot(a, b)


@wp.func
def as64(a: wp.float64):
    """A level's entry (float64, or float32 on the float32 fine level) in float64."""
    return a


@wp.func
def as64(a: wp.float32):  # noqa: F811
    return wp.float64(a)


@wp.func
def as64(a: wp.mat22d):  # noqa: F811
    return a


@wp.func
def as64(a: wp.mat22f):  # noqa: F811
    return wp.mat22d(wp.float64(a[0, 0]), wp.float64(a[0, 1]), wp.float64(a[1, 0]), wp.float64(a[1, 1]))


@wp.func
def to_f32(a: wp.float64):
    return wp.float32(a)


@wp.func
def to_f32(a: wp.mat22d):  # noqa: F811
    return wp.mat22f(wp.float32(a[0, 0]), wp.float32(a[0, 1]), wp.float32(a[1, 0]), wp.float32(a[1, 1]))


@wp.func
def safe_inverse(a: wp.mat22d):
    """Inverse of a 2 x 2 block, identity where singular (as the block Jacobi of newton_device)."""
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    scale = wp.abs(a[0, 0] * a[1, 1]) + wp.abs(a[0, 1] * a[1, 0])
    if wp.abs(det) > wp.float64(1e-14) * scale and scale > wp.float64(0.0):
        return wp.mat22d(a[1, 1] / det, -a[0, 1] / det, -a[1, 0] / det, a[0, 0] / det)
    return wp.identity(n=2, dtype=wp.float64)


@wp.func
def safe_inverse(a: wp.float64):  # noqa: F811
    if a != wp.float64(0.0) and wp.isfinite(a):
        return wp.float64(1.0) / a
    return wp.float64(1.0)


@wp.func
def row_scale(a: wp.float64, g: wp.float64, like: wp.mat22d):
    """diag(a, g) as a block of the system's kind (``like``: any entry of it)."""
    return wp.mat22d(a, wp.float64(0.0), wp.float64(0.0), g)


@wp.func
def row_scale(a: wp.float64, g: wp.float64, like: wp.float64):  # noqa: F811
    return a


@wp.func
def dense_add(dense: wp.array(dtype=wp.float64), n2: int, i: int, j: int, v: wp.mat22d):
    """Add VP block (i, j) into the row-major n2 x n2 dense matrix (2 rows a VP)."""
    for a in range(2):
        for c in range(2):
            dense[(2 * i + a) * n2 + 2 * j + c] += v[a, c]


@wp.func
def dense_add(dense: wp.array(dtype=wp.float64), n2: int, i: int, j: int, v: wp.float64):  # noqa: F811
    dense[i * n2 + j] += v


@wp.func
def dense_row(inv: wp.array(dtype=wp.float64), n2: int, i: int, b: wp.array(dtype=wp.vec2d)):
    """VP i's entries of inv b (inv: dense n2 x n2, 2 rows a VP)."""
    u0 = wp.float64(0.0)
    u1 = wp.float64(0.0)
    for j in range(n2 // 2):
        bj = b[j]
        u0 += inv[(2 * i) * n2 + 2 * j] * bj[0] + inv[(2 * i) * n2 + 2 * j + 1] * bj[1]
        u1 += inv[(2 * i + 1) * n2 + 2 * j] * bj[0] + inv[(2 * i + 1) * n2 + 2 * j + 1] * bj[1]
    return wp.vec2d(u0, u1)


@wp.func
def dense_row(inv: wp.array(dtype=wp.float64), n2: int, i: int, b: wp.array(dtype=wp.float64)):  # noqa: F811
    u = wp.float64(0.0)
    for j in range(n2):
        u += inv[i * n2 + j] * b[j]
    return u


def to_scipy(A):
    """A Warp BSR matrix of 2 x 2 blocks (as SciPy BSR of scalars) or of scalars (SciPy CSR): a host copy."""
    nnz = int(A.nnz_sync())
    parts = (A.values.numpy()[:nnz], A.columns.numpy()[:nnz], A.offsets.numpy()[: A.nrow + 1])
    if A.values.dtype == wp.mat22d:
        return sp.bsr_matrix(parts, shape=(2 * A.nrow, 2 * A.ncol))
    return sp.csr_matrix(parts, shape=(A.nrow, A.ncol))
