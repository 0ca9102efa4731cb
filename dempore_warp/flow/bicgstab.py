"""Right-preconditioned BiCGSTAB (van der Vorst 1992) for the device Newton's J dx = b: the BSR
matrix of 2 x 2 blocks of newton_device.py (or of scalars, the liquid rows alone: the kernels
are generic, blockops.py), any preconditioner z = M^-1 x given as a function.

Every scalar of the recurrence (rho, alpha, omega, beta, the dot products, |r|^2, the
iteration count and the continue flag) lives in device arrays, so an iteration never reads
back to the host and the whole solve can be one CUDA graph. The dot products are fused into the
kernels that produce their vectors (the sparse product v = A y sums r0 . v as it goes, t = A z
sums t . s and t . t, the update of x and r sums |r|^2 and r0 . r): per iteration five own
launches and two preconditioner applications, each vector read or written once per use.
A reduction sums a block's terms as a tile (256 threads a block on cuda; one on the CPU,
where tile kernels run one thread at a time) and adds that block sum atomically, so on cuda
the last digits of a dot product can vary from run to run (the order of the block sums).

Convergence: |r| <= max(tol |b|, atol) (``tol2``), or stop after ``maxiter`` iterations, or at
a breakdown (r0 . v = 0, t . t = 0 or rho = 0 before convergence). Every kernel of an iteration
is a no-op once the continue flag is 0, so iterations launched after the stop change nothing:
``solve()`` can run them unchecked. It runs the loop in one of two ways:
- device loop (``device_loop``, where the driver has conditional graph nodes): the whole solve
  (set-up and a conditional while loop over the iteration) captured once, at the second call,
  and replayed from then on, one read-back per solve (the caller's);
- host loop: the iterations launched from Python, the flag read every ``check_every``.
warp.optim.linear's BiCGSTAB is not used: it captures a new graph at every call, reads the
residual back every few iterations, and its tiled dot product is slow on the CPU device
(docs/numerics.md §7).
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .blockops import vdot, zero_of
from .launches import Launches

wp.set_module_options({"enable_backward": False})

# scalar slots (float64 array ``sc``); SPARE takes a sum nobody reads
RHO, RV, TS, TT, RR, RHO_NEW, SPARE, BETA, OMEGA = (wp.constant(k) for k in range(9))
N_SCALARS = 9
CUDA_BLOCK = 256


@wp.kernel
def init_vectors(
    n: int,
    b: wp.array(dtype=Any),
    r: wp.array(dtype=Any),
    r0: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    sc: wp.array(dtype=wp.float64),
):
    """x = 0, r = r0 = b, p = v = 0; sc[RR] += |b|^2 (sc zeroed before)."""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    acc = wp.float64(0.0)
    if i < n:
        bi = b[i]
        r[i] = bi
        r0[i] = bi
        p[i] = zero_of(bi)
        v[i] = zero_of(bi)
        x[i] = zero_of(bi)
        acc = vdot(bi, bi)
    wp.tile_atomic_add(sc, wp.tile_sum(wp.tile(acc)), offset=RR)


@wp.kernel
def init_scalars(
    tol: wp.float64,
    atol: wp.float64,
    maxiter: int,
    sc: wp.array(dtype=wp.float64),
    state: wp.array(dtype=wp.int32),
    rep: wp.array(dtype=wp.float64),
):
    """After init_vectors: rho = r0 . r = |b|^2, the stopping threshold, the flag; rep: the
    report (|r|^2, threshold^2, iterations)."""
    bb = sc[RR]
    t2 = wp.max(tol * tol * bb, atol * atol)
    rep[1] = t2
    rep[0] = bb
    rep[2] = wp.float64(0.0)
    sc[RHO] = bb
    sc[BETA] = wp.float64(0.0)
    sc[OMEGA] = wp.float64(1.0)
    sc[RR] = wp.float64(0.0)
    state[0] = 0  # iterations
    go = 0
    if bb > t2 and maxiter > 0 and wp.isfinite(bb):
        go = 1
    state[1] = go


@wp.kernel
def update_p(
    state: wp.array(dtype=wp.int32),
    sc: wp.array(dtype=wp.float64),
    r: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
):
    """p = r + beta (p - omega v)."""
    i = wp.tid()
    if state[1] != 0:
        p[i] = r[i] + sc[BETA] * (p[i] - sc[OMEGA] * v[i])


@wp.kernel
def spmv_dots(
    n: int,
    state: wp.array(dtype=wp.int32),
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    w: wp.array(dtype=Any),
    slot_w: int,
    slot_yy: int,
    # out:
    y: wp.array(dtype=Any),
    sc: wp.array(dtype=wp.float64),
):
    """y = A x; sc[slot_w] += w . y, sc[slot_yy] += y . y (the block sums added even when
    stopped: they are 0 then)."""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    a = wp.float64(0.0)
    c = wp.float64(0.0)
    if state[1] != 0 and i < n:
        acc = zero_of(w[i])  # (w[i] is read below anyway: no extra traffic for the type)
        for k in range(offsets[i], offsets[i + 1]):
            acc += values[k] * x[columns[k]]
        y[i] = acc
        a = vdot(w[i], acc)
        c = vdot(acc, acc)
    wp.tile_atomic_add(sc, wp.tile_sum(wp.tile(a)), offset=slot_w)
    wp.tile_atomic_add(sc, wp.tile_sum(wp.tile(c)), offset=slot_yy)


@wp.func
def ratio(a: wp.float64, b: wp.float64):
    q = wp.float64(0.0)
    if b != wp.float64(0.0):
        q = a / b
    return q


@wp.kernel
def update_s(
    state: wp.array(dtype=wp.int32),
    sc: wp.array(dtype=wp.float64),
    r: wp.array(dtype=Any),
    v: wp.array(dtype=Any),
    y: wp.array(dtype=Any),
    s: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
):
    """alpha = rho / (r0 . v); s = r - alpha v; x += alpha y."""
    i = wp.tid()
    if state[1] != 0:
        alpha = ratio(sc[RHO], sc[RV])
        s[i] = r[i] - alpha * v[i]
        x[i] = x[i] + alpha * y[i]


@wp.kernel
def update_xr(
    n: int,
    state: wp.array(dtype=wp.int32),
    r0: wp.array(dtype=Any),
    s: wp.array(dtype=Any),
    t: wp.array(dtype=Any),
    z: wp.array(dtype=Any),
    x: wp.array(dtype=Any),
    r: wp.array(dtype=Any),
    sc: wp.array(dtype=wp.float64),
):
    """omega = (t . s) / (t . t); x += omega z; r = s - omega t; sc[RR] += |r|^2, sc[RHO_NEW] += r0 . r."""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    a = wp.float64(0.0)
    c = wp.float64(0.0)
    if state[1] != 0 and i < n:
        omega = ratio(sc[TS], sc[TT])
        x[i] = x[i] + omega * z[i]
        ri = s[i] - omega * t[i]
        r[i] = ri
        a = vdot(ri, ri)
        c = vdot(r0[i], ri)
    wp.tile_atomic_add(sc, wp.tile_sum(wp.tile(a)), offset=RR)
    wp.tile_atomic_add(sc, wp.tile_sum(wp.tile(c)), offset=RHO_NEW)


@wp.kernel
def end_iteration(
    maxiter: int, sc: wp.array(dtype=wp.float64), state: wp.array(dtype=wp.int32), rep: wp.array(dtype=wp.float64)
):
    """One thread: count the iteration, test |r|^2, prepare beta, zero the sums, set the flag."""
    if state[1] == 0:
        return
    rho = sc[RHO]
    rv = sc[RV]
    ts = sc[TS]
    tt = sc[TT]
    rr = sc[RR]
    rho_new = sc[RHO_NEW]
    alpha = ratio(rho, rv)
    omega = ratio(ts, tt)
    it = state[0] + 1
    state[0] = it
    rep[0] = rr
    rep[2] = wp.float64(it)
    sc[BETA] = ratio(rho_new, rho) * ratio(alpha, omega)
    sc[OMEGA] = omega
    sc[RHO] = rho_new
    for k in range(RV, SPARE + 1):
        sc[k] = wp.float64(0.0)
    go = 1
    if rr <= rep[1] or it >= maxiter or not wp.isfinite(rr):
        go = 0
    if rv == wp.float64(0.0) or tt == wp.float64(0.0) or rho_new == wp.float64(0.0):
        go = 0  # breakdown (or r = 0)
    state[1] = go


class BiCGSTAB:
    """BiCGSTAB on ``A`` (warp BSR of mat22d or float64, topology fixed) for ``b`` into ``x``
    (device arrays of vec2d or float64 that never move); ``precondition(x, z)``: z = M^-1 x (device launches only).
    ``solve()`` returns device arrays (iterations, |r|^2, threshold^2), one element each."""

    def __init__(self, A, precondition, b, x, tol, atol, maxiter, device_loop=False, check_every=2):
        dev = A.device
        self.A, self.precondition, self.b, self.x, self.dev = A, precondition, b, x, dev
        self.n = int(A.nrow)
        self.tol, self.atol, self.maxiter = float(tol), float(atol), int(maxiter)
        self.device_loop, self.check_every = bool(device_loop), max(int(check_every), 1)
        z = lambda: wp.zeros(self.n, dtype=b.dtype, device=dev)  # noqa: E731
        self.r, self.r0, self.p, self.v, self.s, self.t, self.y, self.zz = (z() for _ in range(8))
        self.sc = wp.zeros(N_SCALARS, dtype=wp.float64, device=dev)
        self.state = wp.zeros(2, dtype=wp.int32, device=dev)  # iterations, continue flag
        self.iterations = self.state[0:1]
        self.rep = wp.zeros(3, dtype=wp.float64, device=dev)  # |r|^2, threshold^2, iterations: one read-back
        self.r2, self.tol2 = self.rep[0:1], self.rep[1:2]
        self.block = CUDA_BLOCK if dev.is_cuda else 1
        self.L = Launches(dev)  # recorded launches, replayed (launches.py)
        self.graph = None
        self.calls = 0

    def _tiled(self, kernel, args):
        self.L.tiled(kernel, self.n, args, self.block)

    def _start(self):
        self.sc.zero_()
        self._tiled(init_vectors, [self.n, self.b, self.r, self.r0, self.p, self.v, self.x, self.sc])
        self.L.launch(
            init_scalars, 1, [wp.float64(self.tol), wp.float64(self.atol), self.maxiter, self.sc, self.state, self.rep]
        )

    def _iteration(self):
        A, n, L = self.A, self.n, self.L
        L.launch(update_p, n, [self.state, self.sc, self.r, self.v, self.p])
        self.precondition(self.p, self.y)
        self._tiled(
            spmv_dots, [n, self.state, A.offsets, A.columns, A.values, self.y, self.r0, RV, SPARE, self.v, self.sc]
        )
        L.launch(update_s, n, [self.state, self.sc, self.r, self.v, self.y, self.s, self.x])
        self.precondition(self.s, self.zz)
        self._tiled(
            spmv_dots, [n, self.state, A.offsets, A.columns, A.values, self.zz, self.s, TS, TT, self.t, self.sc]
        )
        self._tiled(update_xr, [n, self.state, self.r0, self.s, self.t, self.zz, self.x, self.r, self.sc])
        L.launch(end_iteration, 1, [self.maxiter, self.sc, self.state, self.rep])

    def host_loop(self):
        self._start()
        for k in range(self.maxiter):
            self._iteration()
            if (k + 1) % self.check_every == 0 and not int(self.state.numpy()[1]):
                break

    def _device_launches(self):
        self._start()
        if self.dev.is_cuda:
            wp.capture_while(self.state[1:2], self._iteration)
        else:  # (tests) every iteration launched; those after the stop are no-ops
            for _ in range(self.maxiter):
                self._iteration()

    def report(self):
        """(iterations, |r|, threshold) of the last solve: one read-back."""
        r2, t2, it = self.rep.numpy()
        return int(it), float(r2) ** 0.5, float(t2) ** 0.5

    def solve(self):
        """One solve from x = 0; returns (iterations, |r|^2, threshold^2) device arrays.
        Device loop: the first call launches it (loading the modules), the second captures it
        as one graph, replayed from then on (the arrays never move)."""
        self.calls += 1
        if self.graph is not None:
            wp.capture_launch(self.graph)
        elif self.device_loop and self.calls >= 2:
            with wp.ScopedCapture(device=self.dev, force_module_load=False) as capture:
                self._device_launches()
            self.graph = capture.graph
            wp.capture_launch(self.graph)
        elif self.device_loop and not self.dev.is_cuda:
            self._device_launches()
        else:
            self.host_loop()
        return self.iterations, self.r2, self.tol2
