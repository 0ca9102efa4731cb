"""Two-stage CPR (constrained pressure residual) preconditioner for the device Newton's J
(newton_device.py: BSR of 2 x 2 blocks, rows liquid / gas mass balance over rho_ref V C,
columns q, s). J mixes an elliptic pressure part and a near-diagonal, upwinded saturation part;
one AMG V-cycle on the whole 2 x 2 system (amg.py) does not smooth the saturation part at a
wetting front, block Jacobi does not reach the pressure's long wavelengths. CPR splits them:

- decoupling: per VP the weights w = (w_l, w_g) with w . (s column of the diagonal block) = 0
  (quasi-IMPES: w ~ (-D_gs, D_ls), D = J_ii), so that w . (row pair) is a pressure equation
  whose own s-dependence drops out; where the flux partials make that pair not positive, the
  same on the accumulation block alone (true IMPES: the total volume balance). w is scaled to
  w_l + w_g = 2, so that w . rows stays a volume balance over V C like J's rows (Pa);
- the pressure matrix A_p: A_p[i, j] = w_i . J_ij[:, 0] (the q columns), a scalar BSR on J's
  triplets (their values weighted per triplet, as newton_device.LiquidSolve's), solved by one
  V-cycle of the scalar AMG (amg.py) with the row scale 1 / (rho_ref V C) (J's liquid row scale
  ``jscl``) undone, so that the hierarchy sums volume balances over aggregates;
- stage 2: block Gauss-Seidel on the whole J (J's diagonal-block inverses, newton_device's
  ``inv``) from x1 = (A_p^-1 w . r, 0), i.e. on the residual the pressure correction leaves:
  M^-1 r = x1 + GS(r - J x1). The VPs are coloured once per topology (no two coupled VPs share a
  colour, ~8 colours on these networks), so each colour's rows update in parallel; ``sweeps``
  sweeps alternate the colour order (2: a symmetric sweep). Gauss-Seidel carries a correction
  along the upwinded saturation couplings within one sweep, where Jacobi moves it a VP a sweep.

``update()`` after J's values and inverses are set (device launches only); ``apply(x, z)``:
z = M^-1 x, allocating nothing and never reading back to the host (graph-capturable).
"""

from __future__ import annotations

import numpy as np
import warp as wp
import warp.sparse as wsp

from .amg import AMGPreconditioner
from .blockops import to_scipy
from .launches import Launches

wp.set_module_options({"enable_backward": False})


# ----------------------------------------------------------------------------- kernels
@wp.func
def decoupling(d: wp.mat22d):
    """(-d_gs, d_ls) scaled to sum 2: zero where not both positive."""
    a = -d[1, 1]
    b = d[0, 1]
    if a > wp.float64(0.0) and b > wp.float64(0.0) and wp.isfinite(a + b):
        return wp.vec2d(wp.float64(2.0) * a / (a + b), wp.float64(2.0) * b / (a + b))
    return wp.vec2d()


@wp.kernel
def decoupling_weights(
    # J in (accumulation blocks: triplets 0..n-1; each VP's whole diagonal block):
    accumulation: wp.array(dtype=wp.mat22d),
    diag: wp.array(dtype=wp.mat22d),
    # out:
    w: wp.array(dtype=wp.vec2d),
):
    """Quasi-IMPES weights from the diagonal block, else true IMPES from the accumulation, else (1, 1)."""
    i = wp.tid()
    v = decoupling(diag[i])
    if v[0] + v[1] == wp.float64(0.0):
        v = decoupling(accumulation[i])
    if v[0] + v[1] == wp.float64(0.0):
        v = wp.vec2d(wp.float64(1.0), wp.float64(1.0))
    w[i] = v


@wp.kernel
def pressure_entries(
    blocks: wp.array(dtype=wp.mat22d),
    rows: wp.array(dtype=wp.int32),
    w: wp.array(dtype=wp.vec2d),
    # out:
    out: wp.array(dtype=wp.float64),
):
    """A_p's triplet k: w of its row . the q column of J's triplet block k."""
    k = wp.tid()
    b = blocks[k]
    wi = w[rows[k]]
    out[k] = wi[0] * b[0, 0] + wi[1] * b[1, 0]


@wp.kernel
def pressure_rhs(w: wp.array(dtype=wp.vec2d), x: wp.array(dtype=wp.vec2d), out: wp.array(dtype=wp.float64)):
    i = wp.tid()
    out[i] = wp.dot(w[i], x[i])


@wp.kernel
def prolong_pressure(dp: wp.array(dtype=wp.float64), z: wp.array(dtype=wp.vec2d)):
    i = wp.tid()
    z[i] = wp.vec2d(dp[i], wp.float64(0.0))


@wp.kernel
def colour_sweep(
    # J in:
    offsets: wp.array(dtype=wp.int32),
    columns: wp.array(dtype=wp.int32),
    values: wp.array(dtype=wp.mat22d),
    inv: wp.array(dtype=wp.mat22d),
    x: wp.array(dtype=wp.vec2d),
    # the colour's VPs: order[first + tid]
    order: wp.array(dtype=wp.int32),
    first: int,
    # in and out:
    z: wp.array(dtype=wp.vec2d),
):
    """Block Gauss-Seidel on one colour: z_i += D_i^-1 (x - J z)_i (no two VPs of a colour
    are coupled, so the colour's rows update in parallel, each reading its neighbours' latest z)."""
    i = order[first + wp.tid()]
    r = x[i]
    for k in range(offsets[i], offsets[i + 1]):
        r -= values[k] * z[columns[k]]
    z[i] = z[i] + inv[i] * r


def colouring(ti, tj, n):
    """Colours of the VP graph (throats ti-tj) such that no two coupled VPs share one: rounds of
    independent sets, a VP coloured in the round where its hashed priority beats every uncoloured
    neighbour's. Returns (order: VPs by colour, first: the colours' starts)."""
    ti, tj = np.asarray(ti, dtype=np.int64), np.asarray(tj, dtype=np.int64)
    keep = ti != tj
    a, b = np.concatenate([ti[keep], tj[keep]]), np.concatenate([tj[keep], ti[keep]])
    prio = ((np.arange(n, dtype=np.int64) * 2654435761) % 1000003).astype(np.float64) + np.arange(n) / (n + 1.0)
    colour = np.full(n, -1, dtype=np.int64)
    c = 0
    while np.any(colour < 0):
        free = colour < 0
        live = free[a] & free[b]
        best = np.full(n, -1.0)
        np.maximum.at(best, a[live], prio[b[live]])
        pick = free & (prio > best)
        colour[pick] = c
        c += 1
    order = np.argsort(colour, kind="stable")
    first = np.concatenate([[0], np.cumsum(np.bincount(colour, minlength=c))])
    return order, first


# ----------------------------------------------------------------------------- preconditioner
class CPRPreconditioner:
    """CPR of the DeviceSystem ``ws``'s J (module doc): its A, triplets (``t_rows``, ``t_cols``,
    ``blocks``), diagonal blocks and inverses (``diag``, ``inv``), row scale ``jscl``.
    ``sweeps``: block Gauss-Seidel sweeps of stage 2; ``labels``: the aggregates of another hierarchy
    on the same conductances (amg.py)."""

    def __init__(self, ws, sweeps=2, labels=None):
        dev, n = ws.m.device, ws.n
        self.ws, self.n, self.sweeps = ws, n, max(int(sweeps), 1)
        self.L = Launches(dev)
        self.w = wp.zeros(n, dtype=wp.vec2d, device=dev)
        self.vals = wp.zeros(ws.nblocks, dtype=wp.float64, device=dev)
        self.Ap = wsp.bsr_zeros(n, n, wp.float64, device=dev)
        self.tmap = wsp.bsr_set_from_triplets(
            self.Ap, ws.t_rows, ws.t_cols, self.vals, prune_numerical_zeros=False, build_mapping=True
        )
        m = ws.m
        self.amg = AMGPreconditioner(
            self.Ap,
            m.throat_i.numpy(),
            m.throat_j.numpy(),
            ws.throat_conductance.numpy(),
            row_scales=(ws.jscl, ws.jscl),
            precision=ws.amg_precision,
            labels=labels,
        )
        self.labels = self.amg.labels
        self.rp, self.dp = wp.zeros(n, dtype=wp.float64, device=dev), wp.zeros(n, dtype=wp.float64, device=dev)
        order, first = colouring(m.throat_i.numpy(), m.throat_j.numpy(), n)
        self.order = wp.array(order.astype(np.int32), dtype=wp.int32, device=dev)
        self.colours = [(int(first[c]), int(first[c + 1] - first[c])) for c in range(len(first) - 1)]

    def update(self):
        """The weights, A_p and its AMG from J's current blocks (ws.blocks, ws.diag, ws.A)."""
        ws, L = self.ws, self.L
        L.launch(decoupling_weights, self.n, [ws.blocks, ws.diag, self.w])
        L.launch(pressure_entries, ws.nblocks, [ws.blocks, ws.t_rows, self.w, self.vals])
        wsp.bsr_set_from_mapped_values(self.Ap, self.tmap, self.vals)
        self.amg.update()

    def apply(self, x, z):
        """z = M^-1 x."""
        ws, L, n, A = self.ws, self.L, self.n, self.ws.A
        L.launch(pressure_rhs, n, [self.w, x, self.rp])
        self.amg.matvec(self.rp, self.dp, self.dp, 1.0, 0.0)
        L.launch(prolong_pressure, n, [self.dp, z])
        for k in range(self.sweeps):  # forward, backward, forward, ... over the colours
            for f, c in self.colours if k % 2 == 0 else self.colours[::-1]:
                L.launch(colour_sweep, c, [A.offsets, A.columns, A.values, ws.inv, x, self.order, f, z])

    def pressure_matrix(self):
        """A_p as SciPy CSR (host copy; tests)."""
        return to_scipy(self.Ap)
