"""The Newton's evaluation kernels on the laws of laws.py (float64 throughout): the host
Newton's CPU kernels (``channel_laws``, ``vp_laws``: implicit.py), and the device Newton's
(newton_device.py) fluxes, blocks of J (rows liquid / gas, columns q / s, over the
compressibility C so that J dx = -R is in pascals) and the residual norms of one iterate.
Pressures are gauge (laws.py)."""

from __future__ import annotations

import warp as wp

from .laws import (
    D_QA,
    D_SA,
    RATE,
    FlowLaws,
    channel_rates,
    compressibility,
    gas_density,
    gas_density_dq,
    liquid_density,
    liquid_density_dq,
)

wp.set_module_options({"enable_backward": False})

vec5d = wp.types.vector(length=5, dtype=wp.float64)

# rows of vp_laws' output
VP_RHO_L, VP_DRHO_L, VP_RHO_G, VP_DRHO_G, VP_C = 0, 1, 2, 3, 4
VP_LAWS = 5

# what an evaluation kernel writes of J (its ``jac`` argument)
NO_JACOBIAN = 0  # fluxes and residuals only
JACOBIAN = 1  # also J's blocks
JACOBIAN_AND_DIAGONAL = 2  # also each VP's diagonal block summed into ``diag`` (block Jacobi's)


@wp.kernel
def channel_laws(
    # Model:
    ia: wp.array(dtype=wp.int32),
    ib: wp.array(dtype=wp.int32),
    h: wp.array(dtype=wp.float64),
    k: wp.array(dtype=wp.float64),
    bq: wp.array(dtype=wp.float64),
    bs: wp.array(dtype=wp.float64),
    bwet: wp.array(dtype=wp.int32),
    outside: int,
    c: FlowLaws,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    # Data out:
    out: wp.array2d(dtype=wp.float64),
):
    """The host Newton's laws (implicit.py, on the CPU device): channel t from VP ia[t] to VP
    ib[t], or with ``outside`` to the reservoir (bq, bs, bwet)[t] of a boundary face; rows 0-4 of
    ``out`` the liquid's (F, dF/dqa, dF/dqb, dF/dsa, dF/dsb) (laws.channel_rates), rows 5-9 the
    gas's."""
    t = wp.tid()
    i = int(ia[t])
    qb = bq[t]
    sb = bs[t]
    wb = int(bwet[t])
    if outside == 0:
        j = int(ib[t])
        qb = q[j]
        sb = s[j]
        wb = int(wet[j])
    fl, fg = channel_rates(q[i], s[i], qb, sb, int(wet[i]), wb, h[t], k[t], outside, c)
    for r in range(5):
        out[r, t] = fl[r]
        out[5 + r, t] = fg[r]


@wp.kernel
def vp_laws(
    # Model:
    c: FlowLaws,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    # Data out:
    out: wp.array2d(dtype=wp.float64),
):
    """The host Newton's VP laws (implicit.py, on the CPU device): rows of ``out`` rho_l,
    d rho_l/dq, rho_g, d rho_g/dq and the compressibility C at (q[i], s[i])."""
    i = wp.tid()
    out[VP_RHO_L, i] = liquid_density(q[i], c)
    out[VP_DRHO_L, i] = liquid_density_dq(q[i], c)
    out[VP_RHO_G, i] = gas_density(q[i], c)
    out[VP_DRHO_G, i] = gas_density_dq(q[i], c)
    out[VP_C, i] = compressibility(q[i], s[i], c)


@wp.func
def block(sl: wp.float64, sg: wp.float64, fl: vec5d, fg: vec5d, side: int):
    """Rows (liquid x sl, gas x sg), columns (q, s) of the partials w.r.t. side a (0) or b (1)."""
    return wp.mat22d(sl * fl[D_QA + side], sl * fl[D_SA + side], sg * fg[D_QA + side], sg * fg[D_SA + side])


@wp.kernel
def vp_start(
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    V: wp.array(dtype=wp.float64),
    scl: wp.array(dtype=wp.float64),
    scg: wp.array(dtype=wp.float64),
    c: FlowLaws,
    jac: int,
    # Data out:
    jscl: wp.array(dtype=wp.float64),
    jscg: wp.array(dtype=wp.float64),
    blocks: wp.array(dtype=wp.mat22d),
    diag: wp.array(dtype=wp.mat22d),
):
    """With jac: the rows' scales of J (as the residual's, over the compressibility C: J dx = -R
    in pascals) and the accumulation block d(m_l, m_g)/d(q, s) (jac: NO_JACOBIAN, JACOBIAN, or
    JACOBIAN_AND_DIAGONAL: also into diag; throat_eval and face_eval alike)."""
    i = wp.tid()
    if jac != 0:
        C = compressibility(q[i], s[i], c)
        sl = scl[i] / C
        sg = scg[i] / C
        jscl[i] = sl
        jscg[i] = sg
        rl = liquid_density(q[i], c)
        rg = gas_density(q[i], c)
        a = wp.mat22d(
            liquid_density_dq(q[i], c) * s[i] * V[i] * sl,
            rl * V[i] * sl,
            gas_density_dq(q[i], c) * (wp.float64(1.0) - s[i]) * V[i] * sg,
            -rg * V[i] * sg,
        )
        blocks[i] = a
        if jac == JACOBIAN_AND_DIAGONAL:
            diag[i] = a


@wp.kernel
def throat_eval(
    # Model:
    ti: wp.array(dtype=wp.int32),
    tj: wp.array(dtype=wp.int32),
    h: wp.array(dtype=wp.float64),
    k: wp.array(dtype=wp.float64),
    scl: wp.array(dtype=wp.float64),
    scg: wp.array(dtype=wp.float64),
    c: FlowLaws,
    dt: wp.float64,
    n: int,
    jac: int,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    # Data out:
    flux: wp.array(dtype=wp.vec2d),  # (liquid, gas) from i to j
    blocks: wp.array(dtype=wp.mat22d),
    diag: wp.array(dtype=wp.mat22d),
):
    """The laws of throat t: its fluxes (vp_residual gathers them per VP) and, with jac, its
    four blocks of J (jac 2: also summed into the VPs' diagonal blocks)."""
    t = wp.tid()
    i = int(ti[t])
    j = int(tj[t])
    fl, fg = channel_rates(q[i], s[i], q[j], s[j], wet[i], wet[j], h[t], k[t], 0, c)
    flux[t] = wp.vec2d(fl[RATE], fg[RATE])
    if jac != 0:
        ii = block(dt * scl[i], dt * scg[i], fl, fg, 0)
        jj = block(-dt * scl[j], -dt * scg[j], fl, fg, 1)
        blocks[n + 4 * t] = ii
        blocks[n + 4 * t + 1] = block(dt * scl[i], dt * scg[i], fl, fg, 1)
        blocks[n + 4 * t + 2] = block(-dt * scl[j], -dt * scg[j], fl, fg, 0)
        blocks[n + 4 * t + 3] = jj
        if jac == JACOBIAN_AND_DIAGONAL:
            wp.atomic_add(diag, i, ii)
            wp.atomic_add(diag, j, jj)


@wp.kernel
def face_eval(
    # Model:
    fp: wp.array(dtype=wp.int32),
    fopen: wp.array(dtype=wp.int32),
    h: wp.array(dtype=wp.float64),
    k: wp.array(dtype=wp.float64),
    fq: wp.array(dtype=wp.float64),
    fs: wp.array(dtype=wp.float64),
    scl: wp.array(dtype=wp.float64),
    scg: wp.array(dtype=wp.float64),
    c: FlowLaws,
    dt: wp.float64,
    off: int,
    jac: int,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    # Data out:
    flux: wp.array(dtype=wp.vec2d),  # (liquid, gas) out of the VP
    blocks: wp.array(dtype=wp.mat22d),
    diag: wp.array(dtype=wp.mat22d),
    norms: wp.array(dtype=wp.float64),  # [4] = 1 at an open gas face (vp_residual's)
):
    f = wp.tid()
    i = int(fp[f])
    fl = vec5d()
    fg = vec5d()
    if fopen[f] != 0:
        fwet = int(0)
        if fs[f] >= c.s_wet:
            fwet = 1
        else:
            wp.atomic_max(norms, 4, wp.float64(1.0))
        fl, fg = channel_rates(q[i], s[i], fq[f], fs[f], wet[i], fwet, h[f], k[f], 1, c)
    flux[f] = wp.vec2d(fl[RATE], fg[RATE])
    if jac != 0:
        b = block(dt * scl[i], dt * scg[i], fl, fg, 0)
        blocks[off + f] = b
        if jac == JACOBIAN_AND_DIAGONAL:
            wp.atomic_add(diag, i, b)


@wp.kernel
def vp_residual(
    # Model:
    n: int,
    c: FlowLaws,
    roundoff: wp.float64,  # relative round-off of a residual's terms (newton_common.ROUNDOFF)
    dt: wp.float64,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    V: wp.array(dtype=wp.float64),
    ml0: wp.array(dtype=wp.float64),
    mg0: wp.array(dtype=wp.float64),
    scl: wp.array(dtype=wp.float64),
    scg: wp.array(dtype=wp.float64),
    inc_off: wp.array(dtype=wp.int32),  # VP i's channels: inc[inc_off[i]:inc_off[i + 1]]
    inc: wp.array(dtype=wp.int32),  # +-(e + 1): throat e (e < nt) or face e - nt; + where the flux leaves i
    nt: int,
    tflux: wp.array(dtype=wp.vec2d),
    fflux: wp.array(dtype=wp.vec2d),
    c_base: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    # Data out:
    rhs: wp.array(dtype=wp.vec2d),  # -(R_l, R_g) / C (Pa)
    err: wp.array(dtype=wp.float64),  # max(|R_l|, |R_g|) / C (Pa)
    c_now: wp.array(dtype=wp.float64),
    norms: wp.array(dtype=wp.float64),  # max above round-off, sum e^2, sum (at c_base)^2, max |q|, gas
):
    """Residuals, as pressure errors, and their norms: one thread per VP, launched tiled
    (newton_device.launch_rows), each block's norms reduced as tiles, one atomic per block.
    A VP's net outflow is gathered from its channels' fluxes (no atomics: deterministic, and
    cheaper on a GPU than the throats' atomic adds). norms[4] = 1 where a VP holds
    gas or could take it in (s != 1, not wet, or gas mass at the step's start; face_eval adds
    the gas faces): at 0, J's gas rows are -rho_g V on the diagonal and 0 elsewhere, R_g = 0,
    so ds = 0 and the liquid rows alone give dq (newton_device.LiquidSolve)."""
    blk, lane = wp.tid()
    i = blk * wp.block_dim() + lane
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    big = zero
    e2 = zero
    b2 = zero
    qmax = zero
    gas = zero
    if i < n:
        o = wp.vec4d()
        for k in range(inc_off[i], inc_off[i + 1]):
            ch = inc[k]
            sg = one
            if ch < 0:
                ch = -ch
                sg = -one
            ch -= 1
            fx = wp.vec2d()
            if ch < nt:
                fx = tflux[ch]
            else:
                fx = fflux[ch - nt]
            o += wp.vec4d(sg * fx[0], sg * fx[1], wp.abs(fx[0]), wp.abs(fx[1]))
        rl = liquid_density(q[i], c)
        rg = gas_density(q[i], c)
        ml = rl * s[i] * V[i]
        mg = rg * (one - s[i]) * V[i]
        Rl = (ml - ml0[i] + dt * o[0]) * scl[i]
        Rg = (mg - mg0[i] + dt * o[1]) * scg[i]
        noise = wp.max(roundoff * (ml + ml0[i] + dt * o[2]) * scl[i], roundoff * (mg + mg0[i] + dt * o[3]) * scg[i])
        C = compressibility(q[i], s[i], c)
        r = wp.max(wp.abs(Rl), wp.abs(Rg))
        e = r / C
        rhs[i] = wp.vec2d(-Rl / C, -Rg / C)
        err[i] = e
        c_now[i] = C
        big = wp.max(e - noise / C, zero)
        e2 = e * e
        eb = r / c_base[i]
        b2 = eb * eb
        qmax = wp.abs(q[i])
        if s[i] != one or wet[i] == 0 or mg0[i] != zero:
            gas = one
    big_b = wp.tile_extract(wp.tile_max(wp.tile(big)), 0)
    qmax_b = wp.tile_extract(wp.tile_max(wp.tile(qmax)), 0)
    gas_b = wp.tile_extract(wp.tile_max(wp.tile(gas)), 0)
    wp.tile_atomic_add(norms, wp.tile_sum(wp.tile(e2)), offset=1)
    wp.tile_atomic_add(norms, wp.tile_sum(wp.tile(b2)), offset=2)
    if lane == 0:
        wp.atomic_max(norms, 0, big_b)
        wp.atomic_max(norms, 3, qmax_b)
        if gas_b != zero:
            wp.atomic_max(norms, 4, gas_b)


@wp.kernel
def row_scales(
    V: wp.array(dtype=wp.float64), c: FlowLaws, scl: wp.array(dtype=wp.float64), scg: wp.array(dtype=wp.float64)
):
    """Rows of J and R scaled by 1 / (rho0 V) (liquid) and 1 / (rho_g(p0) V) (gas)."""
    i = wp.tid()
    scl[i] = wp.float64(1.0) / (c.rho0 * V[i])
    scg[i] = wp.float64(1.0) / ((c.p0 / c.rt_over_m) * V[i])
