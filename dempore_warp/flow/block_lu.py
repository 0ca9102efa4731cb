"""Sparse LU of the host Newton's Jacobian by 2 x 2 blocks, with a schedule fixed per network.

The host Newton (implicit.py) solves J dx = -R with J of 2n x 2n (rows: the liquid, then the
gas mass balances of the n VPs; columns: their gauge pressures q, then their liquid fractions
s). Read by VP, J is an n x n matrix of 2 x 2 blocks whose pattern is the VP graph (a block per
throat and per VP), the same at every Newton iteration of a network. So the elimination order
(minimum degree on the VP graph), the fill and the list of every block update of the
factorization are computed once (``BlockLU``), and each factorization is one CPU kernel that
replays that list; a general sparse LU spends most of its time analysing the pattern again at
every call (docs/numerics.md §4 has both timed).

The pivots are the diagonal blocks, inverted whole (a 2 x 2 block's own row exchange is inside
its inverse); there is no pivoting between VPs. A VP's accumulation block
[[s V drho_l, V rho_l], [(1 - s) V drho_g, -V rho_g]] has a negative determinant at every s,
which keeps most pivots regular; one that is not (below the vacuum floor drho_g = 0, and a dry VP
without flow has a zero q column in its own block) is caught: a pivot whose determinant falls
below ``PIVOT_TINY`` of its entries' scale makes ``factor`` return False, and ``solve`` refines
its answer against J once and returns None for a residual above ``RESIDUAL_TOL``; the caller
then takes a pivoting LU. Both kernels are launched once over a single thread: an elimination is
sequential, and a CPU launch runs its threads in order anyway.
"""

from __future__ import annotations

import heapq

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})

MAX_UPDATES = 50_000_000  # block updates of one factorization at most: the list keeps 12 bytes each
CHUNK = 2_000_000  # updates listed at a time while the schedule is built
PIVOT_TINY = 1e-13  # |det D| below this x (its largest entry)^2: a pivot too small to trust
RESIDUAL_TOL = 1e-12  # |J x - b| / |b| above this after one refinement: refused


class ScheduleTooLarge(RuntimeError):
    """The network's fill would make the update list larger than MAX_UPDATES."""


@wp.kernel
def block_factor(
    # Schedule in (blocks: diagonal k at k; pivot k's (i, k) at n + e and (k, i) at n + nl + e,
    # e in start[k]..start[k+1]; updates u in ustart[k]..ustart[k+1]: F[target] -= F[left] F[right]):
    n: int,
    start: wp.array(dtype=wp.int32),
    ustart: wp.array(dtype=wp.int32),
    target: wp.array(dtype=wp.int32),
    left: wp.array(dtype=wp.int32),
    right: wp.array(dtype=wp.int32),
    # in/out: the blocks (J's, then L below the diagonal, U on and above it)
    F: wp.array(dtype=wp.mat22d),
    # out:
    dinv: wp.array(dtype=wp.mat22d),
    bad: wp.array(dtype=wp.int32),
):
    for k in range(n):
        d = F[k]
        scale = wp.max(wp.max(wp.abs(d[0, 0]), wp.abs(d[0, 1])), wp.max(wp.abs(d[1, 0]), wp.abs(d[1, 1])))
        det = wp.determinant(d)
        if not (wp.abs(det) > wp.float64(PIVOT_TINY) * scale * scale):
            bad[0] = k + 1
            return
        inv = wp.inverse(d)
        dinv[k] = inv
        for e in range(start[k], start[k + 1]):
            F[n + e] = F[n + e] @ inv
        for u in range(ustart[k], ustart[k + 1]):
            F[target[u]] = F[target[u]] - F[left[u]] @ F[right[u]]


@wp.kernel
def block_solve(
    # Schedule in (as block_factor, nl the blocks below the diagonal; partner[e] the other VP of
    # block e):
    n: int,
    nl: int,
    start: wp.array(dtype=wp.int32),
    partner: wp.array(dtype=wp.int32),
    F: wp.array(dtype=wp.mat22d),
    dinv: wp.array(dtype=wp.mat22d),
    # in/out: b (elimination order) becomes x
    x: wp.array(dtype=wp.vec2d),
):
    for k in range(n):  # L y = b, L unit lower by blocks, column by column
        yk = x[k]
        for e in range(start[k], start[k + 1]):
            i = partner[e]
            x[i] = x[i] - F[n + e] @ yk
    for r in range(n):  # U x = y, row by row from the last
        k = n - 1 - r
        acc = x[k]
        for e in range(start[k], start[k + 1]):
            acc = acc - F[n + nl + e] @ x[partner[e]]
        x[k] = dinv[k] @ acc


def minimum_degree(n, ti, tj):
    """Elimination order of the graph with edges (ti, tj) on n nodes by minimum degree (ties by
    index), and each pivot's later neighbours after the fill: (order, [sorted positions of
    pivot k's neighbours eliminated after it, for k in 0..n-1]) in positions of the order."""
    adj = [set() for _ in range(n)]
    for a, b in zip(np.asarray(ti).tolist(), np.asarray(tj).tolist()):
        if a != b:
            adj[a].add(b)
            adj[b].add(a)
    heap = [(len(adj[v]), v) for v in range(n)]
    heapq.heapify(heap)
    done = np.zeros(n, dtype=bool)
    order, later = [], []
    while heap:
        deg, v = heapq.heappop(heap)
        if done[v] or deg != len(adj[v]):
            continue  # a stale entry
        done[v] = True
        nb = adj[v]
        order.append(v)
        later.append(list(nb))
        for a in nb:  # v's neighbours become a clique; v leaves the graph
            adj[a].discard(v)
            adj[a].update(nb)
            adj[a].discard(a)
            heapq.heappush(heap, (len(adj[a]), a))
        adj[v] = set()
    pos = np.empty(n, dtype=np.int64)
    pos[np.asarray(order, dtype=np.int64)] = np.arange(n)
    return np.asarray(order, dtype=np.int64), [np.sort(pos[np.asarray(nb, dtype=np.int64)]) for nb in later]


class BlockLU:
    """The block LU of J's pattern (CSC ``indptr``, ``indices`` of the 2n x 2n J; the VP graph
    of the throats (ti, tj)) on the CPU device: ``factor(A)`` with J of that structure, then
    ``solve(rhs)`` as often as needed. ``order``: the VPs in elimination order. The update list
    grows with the fill (O(n^1.5) on a planar graph): ScheduleTooLarge beyond ``max_updates``."""

    def __init__(self, n, ti, tj, indptr, indices, max_updates=MAX_UPDATES):
        self.n = n
        order, later = minimum_degree(n, ti, tj)
        self.order = order
        pos = np.empty(n, dtype=np.int64)
        pos[order] = np.arange(n)
        counts = np.array([len(r) for r in later], dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(counts)])
        partner = np.concatenate(later) if len(later) and start[-1] else np.zeros(0, dtype=np.int64)
        pivot = np.repeat(np.arange(n), counts)
        nl = int(start[-1])
        # blocks: diagonal k at k, lower (partner[e], k) at n + e, upper (k, partner[e]) at n + nl + e
        lower_keys = partner * n + pivot  # (i, k), i > k
        by_key = np.argsort(lower_keys)
        sorted_keys = lower_keys[by_key]

        def block(i, j):
            """Block indices of the pairs (i, j) (positions in the order); ValueError for a pair
            off the fill (an entry of J between VPs that no throat joins)."""
            i, j = np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64)
            hi, lo = np.maximum(i, j), np.minimum(i, j)
            off = i != j
            e = np.zeros(len(i), dtype=np.int64)
            if nl:
                e = by_key[np.minimum(np.searchsorted(sorted_keys, hi * n + lo), nl - 1)]
            if np.any(off) and (not nl or np.any(lower_keys[e[off]] != (hi * n + lo)[off])):
                raise ValueError("BlockLU: J has an entry between two VPs that no throat joins")
            return np.where(i == j, i, np.where(i > j, n + e, n + nl + e))

        # updates of pivot k: F[i, j] -= L[i, k] U[k, j] for i, j among its later neighbours,
        # listed a chunk of pivots at a time (the list is int32; its int64 workings stay small)
        counts2 = counts * counts
        ustart = np.concatenate([[0], np.cumsum(counts2)])
        self.updates = total = int(ustart[-1])
        if total > max_updates:
            raise ScheduleTooLarge(
                f"BlockLU: {total:,} block updates a factorization for {n:,} VPs (at most {max_updates:,})"
            )
        target, left, right = (np.empty(total, dtype=np.int32) for _ in range(3))
        k0 = 0
        while k0 < n:
            k1 = min(max(int(np.searchsorted(ustart, ustart[k0] + CHUNK, side="right")) - 1, k0 + 1), n)
            u0, u1 = int(ustart[k0]), int(ustart[k1])
            k_of = np.repeat(np.arange(k0, k1), counts2[k0:k1])  # the pivot of each update
            local = np.arange(u0, u1) - ustart[k_of]
            a_e = start[k_of] + local // np.maximum(counts[k_of], 1)  # e of (i, k)
            b_e = start[k_of] + local % np.maximum(counts[k_of], 1)  # e of (k, j)
            target[u0:u1] = block(partner[a_e], partner[b_e])
            left[u0:u1], right[u0:u1] = n + a_e, n + nl + b_e
            k0 = k1
        self.nblocks = n + 2 * nl
        # J's CSC entries -> (block, component): row R is phase R // n of VP R % n, column C variable
        # C // n of VP C % n; component 2 x phase + variable of a mat22d
        cols = np.repeat(np.arange(2 * n), np.diff(indptr))
        rows = np.asarray(indices, dtype=np.int64)
        bi, bj = pos[rows % n], pos[cols % n]
        blk = block(bi, bj)
        self.entry_slot = 4 * blk + 2 * (rows // n) + (cols // n)
        self.indptr, self.indices = np.asarray(indptr).copy(), rows.copy()
        self._given = (indptr, indices)  # the caller's arrays: J's pattern hands the same ones every time
        cpu = wp.get_device("cpu")
        i32 = lambda a: wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=cpu)  # noqa: E731
        self._start, self._partner, self._ustart = i32(start), i32(partner), i32(ustart)
        self._target, self._left, self._right = i32(target), i32(left), i32(right)
        self.F = wp.zeros(self.nblocks, dtype=wp.mat22d, device=cpu)
        self.dinv = wp.zeros(n, dtype=wp.mat22d, device=cpu)
        self.x = wp.zeros(n, dtype=wp.vec2d, device=cpu)
        self.bad = wp.zeros(1, dtype=wp.int32, device=cpu)
        self._F, self._x, self._bad = self.F.numpy().reshape(-1), self.x.numpy().reshape(n, 2), self.bad.numpy()
        self._factor_cmd = wp.launch(
            block_factor,
            1,
            inputs=[n, self._start, self._ustart, self._target, self._left, self._right],
            outputs=[self.F, self.dinv, self.bad],
            device=cpu,
            record_cmd=True,
        )
        self._solve_cmd = wp.launch(
            block_solve,
            1,
            inputs=[n, nl, self._start, self._partner, self.F, self.dinv],
            outputs=[self.x],
            device=cpu,
            record_cmd=True,
        )
        self.A = None

    def matches(self, A):
        """Whether A (CSC) has the structure this LU was built for."""
        if A.indptr is self._given[0] and A.indices is self._given[1]:
            return True
        return np.array_equal(A.indptr, self.indptr) and np.array_equal(A.indices, self.indices)

    def factor(self, A):
        """Factorize A (CSC, this structure). False where a pivot is too small (nothing usable)."""
        self._F[:] = np.bincount(self.entry_slot, weights=A.data, minlength=4 * self.nblocks)
        self._bad[0] = 0
        self._factor_cmd.launch()
        self.A = A
        return int(self._bad[0]) == 0

    def _apply(self, rhs):
        n, o = self.n, self.order
        self._x[:, 0], self._x[:, 1] = rhs[o], rhs[n + o]
        self._solve_cmd.launch()
        x = np.empty(2 * n)
        x[o], x[n + o] = self._x[:, 0], self._x[:, 1]
        return x

    def solve(self, rhs):
        """x of A x = rhs (A the last factorized), refined once against A where its residual is
        above RESIDUAL_TOL of |rhs|; None where it stays above."""
        rhs = np.asarray(rhs, dtype=np.float64)
        x = self._apply(rhs)
        limit = RESIDUAL_TOL * float(np.linalg.norm(rhs))
        r = rhs - self.A @ x
        if float(np.linalg.norm(r)) <= limit:
            return x
        x = x + self._apply(r)
        res = float(np.linalg.norm(rhs - self.A @ x))
        return x if res <= limit else None
