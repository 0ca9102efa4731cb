"""Aggregation AMG preconditioner for the device Newton's J (newton_device.py): a BSR matrix of
2 x 2 blocks (rows: liquid, gas mass balance of a VP; columns: its q, s), non-symmetric; or,
where the network holds no gas, of scalars (the liquid rows and q alone: newton_device's
LiquidSolve). The kernels are generic over the two kinds (blockops.py).

The hierarchy is built on S J, S undoing J's row scales (1 / (rho V C) per phase): its rows
are mass balances, and summed over an aggregate they are the aggregate's mass balance. (On J
itself, whose rows are over compressibilities orders of magnitude apart between liquid and gas
VPs, the V-cycle is worse than block Jacobi on two-phase states.)

Setup, once per topology, on the host: the VPs are grouped into aggregates by pairwise
matching of the most strongly coupled neighbours (strength: the throat conductances), applied
twice per level, level after level until the coarsest has at most ``coarse_size`` VPs. Only
strong couplings are matched (``STRONG`` x the nodes' own coupling scale): on the jittered grid
the wide diagonal gaps conduct ~100x more than the narrow ones, and merging across a narrow one
in the same level as the wide ones leaves error modes that Jacobi cannot smooth. Prolongation P is piecewise constant (the 2 x 2 identity from each VP
to its aggregate), restriction P^T sums over the aggregate, so the Galerkin matrix P^T A P is the
sum of the fine blocks that fall on each (aggregate, aggregate) pair: its topology, and the list
of fine blocks behind each coarse block, are built here once.

``update()`` (every Newton iteration, after J's values are set; device kernels only): S J, the
coarse blocks as those sums, the inverse diagonal block of every level (smoother), and the dense
inverse of the coarsest matrix (Gauss-Jordan with partial pivoting, one launch pair per column).

``matvec(x, y, z, alpha, beta)`` (z = alpha M^-1 x + beta y): one V-cycle on
S J for S x, damped block-Jacobi pre/post smoothing, the coarse correction times
``coarse_scale`` (1: over-correction is worse here), the coarsest level solved by its
dense inverse. The pre-sweep and the residual are one pass over the rows (``first_residual``)
and the restriction a gather over the aggregates; the prolongation is fused with the first post
sweep; the apply allocates nothing and never reads back to the host (graph-capturable).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import warp as wp

from .blockops import as64, dense_add, dense_row, row_scale, safe_inverse, to_f32, zero_of
from .launches import Launches

wp.set_module_options({"enable_backward": False})

MATCH_ROUNDS = 12  # handshake rounds of one pairwise matching
DENSE_MAX = 16  # coarsest VPs solved by a dense inverse (2 x 2 per VP); above, by Jacobi sweeps. Its
# update costs 4 launches per VP (Gauss-Jordan, 2 per column), so the coarsest level stays small
# (docs/numerics.md §7)
COARSE_SWEEPS = 30  # Jacobi sweeps of a coarsest level too big for the dense inverse
STRONG = 0.1  # a coupling is strong from this fraction of its nodes' coupling scale


# ----------------------------------------------------------------------------- kernels
# Generic over the system's kind (blockops.py): entries wp.mat22d with vectors wp.vec2d (2 x 2
# blocks, q and s a VP), or float64 with float64 vectors (the liquid rows alone).
@wp.kernel
def diag_inverse(
    # Level in:
    diag_pos: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    # out:
    inv: wp.array(dtype=Any),
):
    i = wp.tid()
    inv[i] = safe_inverse(values[diag_pos[i]])


@wp.kernel
def scale_rows(
    offsets: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    row_l: wp.array(dtype=wp.float64),
    row_g: wp.array(dtype=wp.float64),
    # out:
    scale: wp.array(dtype=Any),
    scaled: wp.array(dtype=Any),
):
    """S A, S = diag(1 / row_l, 1 / row_g) per block row (1 where a scale is 0; row_g unused
    on the liquid rows)."""
    i = wp.tid()
    a = wp.float64(1.0)
    g = wp.float64(1.0)
    if row_l[i] != wp.float64(0.0):
        a = wp.float64(1.0) / row_l[i]
    if row_g[i] != wp.float64(0.0):
        g = wp.float64(1.0) / row_g[i]
    d = row_scale(a, g, values[offsets[i]])
    scale[i] = d
    for k in range(offsets[i], offsets[i + 1]):
        scaled[k] = d * values[k]


@wp.kernel
def apply_inverse(inv: wp.array(dtype=Any), x: wp.array(dtype=Any), y: wp.array(dtype=Any)):
    i = wp.tid()
    y[i] = inv[i] * x[i]


@wp.kernel
def galerkin_sum(
    # Topology in (coarse block k = sum of fine blocks fine_of[start[k]:start[k + 1]]):
    start: wp.array(dtype=wp.int32),
    fine_of: wp.array(dtype=wp.int32),
    fine_values: wp.array(dtype=Any),
    # out:
    coarse_values: wp.array(dtype=Any),
):
    k = wp.tid()
    acc = zero_of(fine_values[0])  # (one cached entry for the type)
    for t in range(start[k], start[k + 1]):
        acc += fine_values[fine_of[t]]
    coarse_values[k] = acc


@wp.kernel
def to_f32_blocks(src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    i = wp.tid()
    dst[i] = to_f32(src[i])


@wp.kernel
def jacobi_first(inv: wp.array(dtype=Any), b: wp.array(dtype=Any), omega: wp.float64, u: wp.array(dtype=Any)):
    """First sweep from u = 0: u = omega D^-1 b."""
    i = wp.tid()
    u[i] = omega * (as64(inv[i]) * b[i])


@wp.kernel
def jacobi_sweep(
    # Level in:
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    inv: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    omega: wp.float64,
    # out:
    u_out: wp.array(dtype=Any),
):
    i = wp.tid()
    r = b[i]
    for k in range(offsets[i], offsets[i + 1]):
        r -= as64(values[k]) * u[columns[k]]
    u_out[i] = u[i] + omega * (as64(inv[i]) * r)


@wp.kernel
def level_residual(
    # Level in:
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    # out:
    r: wp.array(dtype=Any),
):
    """r = b - A u, one thread per row (consecutive threads read consecutive rows)."""
    i = wp.tid()
    acc = b[i]
    for k in range(offsets[i], offsets[i + 1]):
        acc -= as64(values[k]) * u[columns[k]]
    r[i] = acc


@wp.kernel
def first_residual(
    # Level in:
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    inv: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    omega: wp.float64,
    # out:
    u: wp.array(dtype=Any),
    r: wp.array(dtype=Any),
):
    """jacobi_first then level_residual in one pass (one pre-sweep): u = omega D^-1 b and
    r = b - A u, the neighbours' u formed on the fly (the same operations: bit for bit)."""
    i = wp.tid()
    u[i] = omega * (as64(inv[i]) * b[i])
    acc = b[i]
    for k in range(offsets[i], offsets[i + 1]):
        j = columns[k]
        acc -= as64(values[k]) * (omega * (as64(inv[j]) * b[j]))
    r[i] = acc


@wp.kernel
def restrict_sum(
    # Aggregates in (members of aggregate c: members[first[c]:first[c + 1]]):
    first: wp.array(dtype=wp.int32),
    members: wp.array(dtype=wp.int32),
    r: wp.array(dtype=Any),
    # out (coarse right-hand side):
    bc: wp.array(dtype=Any),
):
    """bc = P^T r, a gather over each aggregate's members (no atomics: deterministic)."""
    c = wp.tid()
    acc = zero_of(r[0])
    for t in range(first[c], first[c + 1]):
        acc += r[members[t]]
    bc[c] = acc


@wp.kernel
def prolong_sweep(
    # Level in:
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    inv: wp.array(dtype=Any),
    agg: wp.array(dtype=wp.int32),
    b: wp.array(dtype=Any),
    u: wp.array(dtype=Any),
    e: wp.array(dtype=Any),  # coarse correction
    scale: wp.float64,
    omega: wp.float64,
    # out:
    u_out: wp.array(dtype=Any),
):
    """u' = u + scale P e, then one Jacobi sweep on u' (u' is formed on the fly)."""
    i = wp.tid()
    r = b[i]
    for k in range(offsets[i], offsets[i + 1]):
        j = columns[k]
        r -= as64(values[k]) * (u[j] + scale * e[agg[j]])
    u_out[i] = u[i] + scale * e[agg[i]] + omega * (as64(inv[i]) * r)


@wp.kernel
def axpby(x: wp.array(dtype=Any), y: wp.array(dtype=Any), alpha: wp.float64, beta: wp.float64, z: wp.array(dtype=Any)):
    i = wp.tid()
    z[i] = alpha * x[i] + beta * y[i]


@wp.kernel
def dense_fill(
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=Any),
    n2: int,
    bs: int,  # rows a VP (2: blocks, 1: scalars)
    # out (row-major n2 x n2; dense zeroed, eye the identity):
    dense: wp.array(dtype=wp.float64),
    eye: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    for c in range(bs):
        for j in range(n2):
            dense[(bs * i + c) * n2 + j] = wp.float64(0.0)
            eye[(bs * i + c) * n2 + j] = wp.float64(0.0)
        eye[(bs * i + c) * n2 + bs * i + c] = wp.float64(1.0)
    for k in range(offsets[i], offsets[i + 1]):
        dense_add(dense, n2, i, columns[k], values[k])


@wp.kernel
def gj_pivot(
    k: int,
    n2: int,
    dense: wp.array(dtype=wp.float64),
    inv: wp.array(dtype=wp.float64),
    factor: wp.array(dtype=wp.float64),
):
    """Gauss-Jordan column k, serial part: partial pivot, row swap, pivot row normalised, the
    column's elimination factors saved (a zero pivot is replaced by 1: that unknown is then
    left uncorrected rather than blown up)."""
    p = k
    big = wp.abs(dense[k * n2 + k])
    for i in range(k + 1, n2):
        a = wp.abs(dense[i * n2 + k])
        if a > big:
            big = a
            p = i
    if p != k:
        for j in range(n2):
            t = dense[k * n2 + j]
            dense[k * n2 + j] = dense[p * n2 + j]
            dense[p * n2 + j] = t
            t = inv[k * n2 + j]
            inv[k * n2 + j] = inv[p * n2 + j]
            inv[p * n2 + j] = t
    piv = dense[k * n2 + k]
    if not (wp.abs(piv) > wp.float64(0.0)):
        piv = wp.float64(1.0)
    for j in range(n2):
        dense[k * n2 + j] = dense[k * n2 + j] / piv
        inv[k * n2 + j] = inv[k * n2 + j] / piv
    for i in range(n2):
        factor[i] = dense[i * n2 + k]
    factor[k] = wp.float64(0.0)


@wp.kernel
def gj_eliminate(
    k: int,
    n2: int,
    factor: wp.array(dtype=wp.float64),
    dense: wp.array(dtype=wp.float64),
    inv: wp.array(dtype=wp.float64),
):
    i, j = wp.tid()
    f = factor[i]
    dense[i * n2 + j] = dense[i * n2 + j] - f * dense[k * n2 + j]
    inv[i * n2 + j] = inv[i * n2 + j] - f * inv[k * n2 + j]


@wp.kernel
def dense_apply(n2: int, inv: wp.array(dtype=wp.float64), b: wp.array(dtype=Any), u: wp.array(dtype=Any)):
    i = wp.tid()
    u[i] = dense_row(inv, n2, i, b)


# ----------------------------------------------------------------------------- host setup
def pairwise_match(W, ref=None, theta=STRONG, seed=0):
    """Aggregate labels (0..nc-1) of a handshake matching on the symmetric weight matrix W
    (CSR, no diagonal): each free node proposes to its strongest free neighbour, mutual
    proposals pair up, for MATCH_ROUNDS rounds; a node left over joins its strongest
    neighbour's pair, or stays alone. Only strong couplings count: w_ab >= theta x min(ref_a,
    ref_b), ref the nodes' coupling scale (default their row sums). Returns (labels, nc)."""
    W = sp.csr_matrix(W)
    W.sum_duplicates()
    n = W.shape[0]
    indptr, cols = W.indptr, W.indices
    rows = np.repeat(np.arange(n), np.diff(indptr))
    ref = np.asarray(W.sum(axis=1)).ravel() if ref is None else np.asarray(ref, dtype=np.float64)
    # symmetric tie-break jitter (grids have many equal weights)
    lo, hi = np.minimum(rows, cols).astype(np.int64), np.maximum(rows, cols).astype(np.int64)
    jitter = ((lo * 2654435761 + hi * 40503 + seed * 97) % 1000003) / 1000003.0
    strong = W.data >= theta * np.minimum(ref[rows], ref[cols])
    w = np.where(strong & (W.data > 0), W.data * (1.0 + 1e-6 * jitter), -1.0)
    label = np.full(n, -1, dtype=np.int64)
    nc = 0
    nonempty = np.flatnonzero(np.diff(indptr) > 0)

    def strongest(mask):
        """Per row, the neighbour of largest weight among entries where mask holds (-1: none)."""
        ww = np.where(mask & (w > 0), w, -1.0)
        order = np.lexsort((-ww, rows))  # rows ascending, weight descending within a row
        firsts = order[indptr[nonempty]]
        best = np.full(n, -1, dtype=np.int64)
        ok = ww[firsts] > 0
        best[nonempty[ok]] = cols[firsts[ok]]
        return best

    for _ in range(MATCH_ROUNDS):
        free = label < 0
        best = strongest(free[rows] & free[cols])
        i = np.flatnonzero(free & (best >= 0))
        pair = i[(best[best[i]] == i) & (i < best[i])]
        if not len(pair):
            break
        label[pair] = nc + np.arange(len(pair))
        label[best[pair]] = label[pair]
        nc += len(pair)
    free = label < 0
    best = strongest(free[rows] & ~free[cols])  # a leftover joins its strongest matched neighbour
    join = np.flatnonzero(free & (best >= 0))
    label[join] = label[best[join]]
    alone = np.flatnonzero(label < 0)
    label[alone] = nc + np.arange(len(alone))
    return label, nc + len(alone)


def coarse_graph(W, label, nc):
    """P^T W P without its diagonal (the weights between aggregates)."""
    n = W.shape[0]
    P = sp.csr_matrix((np.ones(n), (np.arange(n), label)), shape=(n, nc))
    C = (P.T @ W @ P).tocsr()
    C.setdiag(0.0)
    C.eliminate_zeros()
    return C


def aggregate_levels(W, coarse_size=DENSE_MAX, min_ratio=1.5, max_levels=20):
    """Labels fine VP -> aggregate of each level (two pairwise matchings a level) until the
    coarsest has at most coarse_size VPs or coarsening stalls (fewer than min_ratio x)."""
    labels = []
    n = W.shape[0]
    while n > coarse_size and len(labels) < max_levels:
        ref = np.asarray(W.sum(axis=1)).ravel()
        l1, n1 = pairwise_match(W, ref, seed=2 * len(labels))
        W1 = coarse_graph(W, l1, n1)
        # the second matching judges strength on this level's scale: pairs tied by a coupling much
        # weaker than their members' own are not merged (Jacobi on this level could not smooth
        # the error between them)
        ref1 = np.zeros(n1)
        np.maximum.at(ref1, l1, ref)
        l2, n2 = pairwise_match(W1, ref1, seed=2 * len(labels) + 1)
        if n2 * min_ratio > n:
            break
        lab = l2[l1]
        labels.append(lab)
        W = coarse_graph(W, lab, n2)
        n = n2
    return labels


def galerkin_topology(offsets, columns, label, nc):
    """Coarse CSR (offsets, columns) of P^T A P and, per coarse block, the fine blocks summed
    into it (start, fine_of); the coarse diagonal positions."""
    n = len(offsets) - 1
    rows = np.repeat(np.arange(n), np.diff(offsets))
    key = label[rows].astype(np.int64) * nc + label[columns[: offsets[-1]]]
    uniq, which = np.unique(key, return_inverse=True)
    crow, ccol = uniq // nc, uniq % nc
    coff = np.concatenate([[0], np.cumsum(np.bincount(crow, minlength=nc))])
    fine_of = np.argsort(which, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(which, minlength=len(uniq)))])
    return coff, ccol, start, fine_of


def diagonal_positions(offsets, columns):
    n = len(offsets) - 1
    rows = np.repeat(np.arange(n), np.diff(offsets))
    k = np.flatnonzero(columns[: offsets[-1]] == rows)
    pos = np.full(n, -1, dtype=np.int64)
    pos[rows[k]] = k
    if np.any(pos < 0):
        raise ValueError("AMG: a row of J has no diagonal block")
    return pos


# the system's kinds: entry type (float64, float32 copy) and vector type, by rows a VP
KINDS = {2: (wp.mat22d, wp.mat22f, wp.vec2d), 1: (wp.float64, wp.float32, wp.float64)}


class Level:
    """One level's matrix (CSR of 2 x 2 blocks, or of scalars: ``bs`` rows a VP), smoother
    inverse and work vectors; the aggregates to the next level."""

    def __init__(self, n, offsets, columns, values, diag_pos, dev, bs=2):
        entry, _, vec = KINDS[bs]
        self.n = n
        self.offsets, self.columns, self.values = offsets, columns, values  # device arrays
        self.diag_pos = _i32(diag_pos, dev)
        self.inv = wp.zeros(n, dtype=entry, device=dev)
        self.sv, self.sinv = self.values, self.inv  # what the V-cycle reads (float32 copies: fine level)
        self.b, self.u, self.u2 = (wp.zeros(n, dtype=vec, device=dev) for _ in range(3))


def _i32(a, dev):
    return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=dev)


class AMGPreconditioner:
    """Aggregation AMG of the BSR matrix ``A`` (topology fixed from now on; 2 x 2 blocks, or
    scalars: the liquid rows alone), coupling strength ``weights`` on the VP pairs (ti, tj) (host
    arrays); ``row_scales``: device arrays (l, g) by which A's two rows of each VP were multiplied
    (the hierarchy is built on A with those undone, read at each update; g unused on scalars).
    ``update()`` after A's values change; ``matvec`` applies M^-1. ``omega``: Jacobi damping;
    ``sweeps``: pre and post sweeps per level; ``coarse_scale``: factor on the coarse
    correction; ``labels``: the aggregates of another hierarchy on the same weights (they
    depend on the weights alone: built once for both kinds)."""

    def __init__(
        self,
        A,
        ti,
        tj,
        weights,
        row_scales=None,
        omega=0.8,
        sweeps=1,
        coarse_scale=1.0,
        coarse_size=None,
        precision="float64",
        labels=None,
    ):
        if precision not in ("float64", "float32"):
            raise ValueError(f"AMG precision must be float64 or float32, got {precision!r}")
        dev = A.device
        self.A, self.dev = A, dev
        self.bs = bs = 2 if A.values.dtype == wp.mat22d else 1
        entry, entry32, _ = KINDS[bs]
        self.omega, self.sweeps, self.coarse_scale = float(omega), int(sweeps), float(coarse_scale)
        n = A.nrow
        if labels is None:
            ti, tj = np.asarray(ti, dtype=np.int64), np.asarray(tj, dtype=np.int64)
            w = np.abs(np.asarray(weights, dtype=np.float64))
            keep = ti != tj
            W = sp.coo_matrix(
                (
                    np.concatenate([w[keep], w[keep]]),
                    (np.concatenate([ti[keep], tj[keep]]), np.concatenate([tj[keep], ti[keep]])),
                ),
                shape=(n, n),
            ).tocsr()
            coarse_size = DENSE_MAX if coarse_size is None else int(coarse_size)
            labels = aggregate_levels(W, coarse_size=coarse_size)
        self.labels = labels
        nnz = int(A.nnz_sync())
        off = A.offsets.numpy()[: n + 1].astype(np.int64)
        col = A.columns.numpy()[:nnz].astype(np.int64)
        # the hierarchy is that of S A, S undoing J's row scales (newton_device: rows over rho V C):
        # summed over an aggregate, S A's rows are the aggregate's mass balances; J's own rows, over
        # C (liquid vs gas: orders of magnitude apart), give a coarse operator worse than block
        # Jacobi on two-phase states
        self.row_l, self.row_g = row_scales if row_scales is not None else (None, None)
        self.ones = wp.ones(n, dtype=wp.float64, device=dev)
        self.row_scale = wp.zeros(n, dtype=entry, device=dev)
        lev = Level(
            n, A.offsets, A.columns, wp.zeros(nnz, dtype=entry, device=dev), diagonal_positions(off, col), dev, bs
        )
        self.levels = [lev]
        self.maps = []  # per level transition: (start, fine_of) device arrays
        for lab in self.labels:
            nc = int(lab.max()) + 1
            coff, ccol, start, fine_of = galerkin_topology(off, col, lab, nc)
            i32 = lambda a: _i32(a, dev)  # noqa: E731
            order = np.argsort(lab, kind="stable")
            first = np.concatenate([[0], np.cumsum(np.bincount(lab, minlength=nc))])
            lev.agg, lev.first, lev.members = i32(lab), i32(first), i32(order)
            self.maps.append((i32(start), i32(fine_of)))
            nxt = Level(
                nc,
                i32(coff),
                i32(ccol),
                wp.zeros(len(ccol), dtype=entry, device=dev),
                diagonal_positions(coff, ccol),
                dev,
                bs,
            )
            self.levels.append(nxt)
            lev, off, col = nxt, coff, ccol
        top = self.levels[0]
        if precision == "float32":  # the V-cycle reads the fine level's blocks in float32 (half the traffic)
            top.sv = wp.zeros(nnz, dtype=entry32, device=dev)
            top.sinv = wp.zeros(n, dtype=entry32, device=dev)
        last = self.levels[-1]
        self.dense = last.n <= DENSE_MAX
        if self.dense:
            n2 = bs * last.n
            self.n2 = n2
            self.dmat = wp.zeros(n2 * n2, dtype=wp.float64, device=dev)
            self.dinv = wp.zeros(n2 * n2, dtype=wp.float64, device=dev)
            self.factor = wp.zeros(n2, dtype=wp.float64, device=dev)
        self._graph, self._updates = None, 0
        self.L = Launches(dev)  # recorded launches, replayed (launches.py)

    @property
    def sizes(self):
        return [lev.n for lev in self.levels]

    def update(self):
        """Coarse matrices, smoother inverses and the coarsest inverse from A's current values.
        On cuda the launches (2 per column of the dense inverse among them) are captured in a
        graph at the second call and replayed from then on (the arrays never move)."""
        if self._graph is not None:
            wp.capture_launch(self._graph)
            return
        if self.dev.is_cuda and self._updates:
            with wp.ScopedCapture(device=self.dev, force_module_load=False) as capture:
                self._update_launches()
            self._graph = capture.graph
            wp.capture_launch(self._graph)
        else:
            self._update_launches()
        self._updates += 1

    def _update_launches(self):
        top = self.levels[0]
        row_l = self.row_l if self.row_l is not None else self.ones
        row_g = self.row_g if self.row_g is not None else self.ones
        self.L.launch(scale_rows, top.n, [self.A.offsets, self.A.values, row_l, row_g, self.row_scale, top.values])
        for lev, nxt, (start, fine_of) in zip(self.levels, self.levels[1:], self.maps):
            self.L.launch(galerkin_sum, nxt.values.shape[0], [start, fine_of, lev.values, nxt.values])
        for lev in self.levels:
            self.L.launch(diag_inverse, lev.n, [lev.diag_pos, lev.values, lev.inv])
        if top.sv is not top.values:
            self.L.launch(to_f32_blocks, top.values.shape[0], [top.values, top.sv])
            self.L.launch(to_f32_blocks, top.n, [top.inv, top.sinv])
        if self.dense:
            last, n2 = self.levels[-1], self.n2
            self.L.launch(
                dense_fill, last.n, [last.offsets, last.columns, last.values, n2, self.bs, self.dmat, self.dinv]
            )
            for k in range(n2):
                self.L.launch(gj_pivot, 1, [k, n2, self.dmat, self.dinv, self.factor])
                self.L.launch(gj_eliminate, (n2, n2), [k, n2, self.factor, self.dmat, self.dinv])

    def _cycle(self, l, b):
        """V-cycle on level l for right-hand side b from u = 0; returns the array holding u."""
        lev, om = self.levels[l], wp.float64(self.omega)
        if l == len(self.levels) - 1:
            if self.dense:
                self.L.launch(dense_apply, lev.n, [self.n2, self.dinv, b, lev.u])
                return lev.u
            u, v = lev.u, lev.u2
            self.L.launch(jacobi_first, lev.n, [lev.sinv, b, om, u])
            for _ in range(COARSE_SWEEPS - 1):
                self.L.launch(jacobi_sweep, lev.n, [lev.offsets, lev.columns, lev.sv, lev.sinv, b, u, om, v])
                u, v = v, u
            return u
        u, v = lev.u, lev.u2
        nxt = self.levels[l + 1]
        # the residual into the free work vector v, then its sums over the aggregates (a kernel per
        # aggregate forming its members' residuals would read the rows out of order)
        if self.sweeps == 1:  # the pre-sweep and the residual in one pass: a launch less per level
            self.L.launch(first_residual, lev.n, [lev.offsets, lev.columns, lev.sv, lev.sinv, b, om, u, v])
        else:
            self.L.launch(jacobi_first, lev.n, [lev.sinv, b, om, u])
            for _ in range(self.sweeps - 1):
                self.L.launch(jacobi_sweep, lev.n, [lev.offsets, lev.columns, lev.sv, lev.sinv, b, u, om, v])
                u, v = v, u
            self.L.launch(level_residual, lev.n, [lev.offsets, lev.columns, lev.sv, b, u, v])
        self.L.launch(restrict_sum, nxt.n, [lev.first, lev.members, v, nxt.b])
        e = self._cycle(l + 1, nxt.b)
        self.L.launch(
            prolong_sweep,
            lev.n,
            [lev.offsets, lev.columns, lev.sv, lev.sinv, lev.agg, b, u, e, wp.float64(self.coarse_scale), om, v],
        )
        u, v = v, u
        for _ in range(self.sweeps - 1):
            self.L.launch(jacobi_sweep, lev.n, [lev.offsets, lev.columns, lev.sv, lev.sinv, b, u, om, v])
            u, v = v, u
        return u

    def matvec(self, x, y, z, alpha, beta):
        """z = alpha M^-1 x + beta y (M^-1: one V-cycle on S A for S x)."""
        top = self.levels[0]
        self.L.launch(apply_inverse, top.n, [self.row_scale, x, top.b])
        u = self._cycle(0, top.b)
        self.L.launch(axpby, self.levels[0].n, [u, y, wp.float64(alpha), wp.float64(beta), z])
