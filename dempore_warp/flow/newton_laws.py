"""The laws of the device Newton (newton_device.py) and its evaluation kernels: the channel
laws of ImplicitSystem.laws (implicit.py) with their analytic partials as a Warp function, the
fluxes, the blocks of J (rows liquid / gas, columns q / s, over the compressibility C so that
J dx = -R is in pascals) and the residual norms of one Newton iterate. Float64 throughout."""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})

vec5d = wp.types.vector(length=5, dtype=wp.float64)


@wp.struct
class Laws:
    """Constants of the channel laws and the EOS, float64 (gauge pressures)."""

    rho0: wp.float64
    c_l: wp.float64
    p0: wp.float64
    rt: wp.float64  # R T / M
    mu_l: wp.float64
    mu_g: wp.float64
    pc_coef: wp.float64  # FlowModel.pc_coef; P_c = pc_coef / h
    entry: wp.float64  # gas_entry_factor
    qf: wp.float64  # vacuum floor, gauge
    s_wet: wp.float64
    roundoff: wp.float64


@wp.func
def rho_l(q: wp.float64, c: Laws):
    return c.rho0 * wp.exp(c.c_l * q)


@wp.func
def rho_g(q: wp.float64, c: Laws):
    return (c.p0 + wp.max(q, c.qf)) / c.rt


@wp.func
def drho_g(q: wp.float64, c: Laws):
    d = wp.float64(0.0)
    if q > c.qf:
        d = wp.float64(1.0) / c.rt
    return d


@wp.func
def inside(s: wp.float64):
    """Whether a donor's s carries a partial in s: on the closed [0, 1], the one-sided partial
    of the clamp at a bound (s = 1 or 0 exactly, where a VP has just filled or emptied), so a
    VP at a bound keeps its s-column in J; outside it (an overshoot) the clamp is flat. The
    one-sided partials cut the mortar capillary stage's Newton iterations by a third and its
    failed steps by half (docs/numerics.md §8)."""
    return s >= wp.float64(0.0) and s <= wp.float64(1.0)


@wp.func
def compressibility(q: wp.float64, s: wp.float64, c: Laws):
    """C = s c_l + (1 - s) / p: a residual (volume fraction) over C is a pressure error (Pa)."""
    sc = wp.clamp(s, wp.float64(0.0), wp.float64(1.0))
    return c.c_l * sc + (wp.float64(1.0) - sc) / wp.max(c.p0 + q, c.p0 + c.qf)


@wp.func
def phase_laws(qa: wp.float64, sa: wp.float64, qb: wp.float64, sb: wp.float64, wa: int, wb: int,
               h: wp.float64, k: wp.float64, outside: int, c: Laws):
    """Liquid and gas mass rates a -> b with their partials, each (F, dF/dqa, dF/dqb, dF/dsa,
    dF/dsb); the branches of ImplicitSystem.laws."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    Kl = k / c.mu_l
    Kg = k / c.mu_g
    fl = vec5d()
    fg = vec5d()
    if wa == wb:  # both wet (liquid only) or neither (both phases), upwinded
        dq = qa - qb
        up_a = dq >= zero
        q_up = qb
        s_raw = sb
        if up_a:
            q_up = qa
            s_raw = sa
        s_up = wp.clamp(s_raw, zero, one)
        ds_in = inside(s_raw)
        rl = rho_l(q_up, c)
        mob = s_up  # the donor's liquid content (fluxes.py), wet or not
        base = rl * Kl * mob
        dup = c.c_l * rl * Kl * mob * dq
        dsup = zero
        if ds_in:
            dsup = rl * Kl * dq
        if up_a:
            fl = vec5d(base * dq, base + dup, -base, dsup, zero)
        else:
            fl = vec5d(base * dq, base, -base + dup, zero, dsup)
        if wa == 0:
            rg = rho_g(q_up, c)
            bg = rg * Kg * (one - s_up)
            dupg = drho_g(q_up, c) * Kg * (one - s_up) * dq
            dsg = zero
            if ds_in:
                dsg = -rg * Kg * dq
            if up_a:
                fg = vec5d(bg * dq, bg + dupg, -bg, dsg, zero)
            else:
                fg = vec5d(bg * dq, bg, -bg + dupg, zero, dsg)
    else:  # meniscus: w the wet side, g the gas side
        qw = qa
        qg = qb
        sw = sa
        sg = sb
        if wb != 0:
            qw = qb
            qg = qa
            sw = sb
            sg = sa
        pc = c.pc_coef / h
        pull = pc
        if wa != 0 and outside != 0:
            pull = zero
        D = qw - qg + pull
        if D > zero:  # liquid w -> g
            swc = wp.clamp(sw, zero, one)
            rlw = rho_l(qw, c)
            F = rlw * Kl * swc * D
            dqw = c.c_l * rlw * Kl * swc * D + rlw * Kl * swc
            dqg = -rlw * Kl * swc
            dsw = zero
            if inside(sw):
                dsw = rlw * Kl * D
            if wa != 0:
                fl = vec5d(F, dqw, dqg, dsw, zero)
            else:
                fl = vec5d(-F, -dqg, -dqw, zero, -dsw)
        else:
            E = qg - qw - c.entry * pc
            if E > zero:  # gas g -> w
                sgc = one - wp.clamp(sg, zero, one)
                rgg = rho_g(qg, c)
                G = rgg * Kg * sgc * E
                dgg = drho_g(qg, c) * Kg * sgc * E + rgg * Kg * sgc
                dgw = -rgg * Kg * sgc
                dsg = zero
                if inside(sg):
                    dsg = -rgg * Kg * E
                if wa != 0:  # a is w: a -> b = -(g -> w)
                    fg = vec5d(-G, -dgw, -dgg, zero, -dsg)
                else:
                    fg = vec5d(G, dgg, dgw, dsg, zero)
    return fl, fg


def make_laws(m, roundoff):
    """The Laws of a flow model (float64 constants, gauge pressures); ``roundoff``: implicit.py's."""
    f64 = wp.float64
    c = Laws()
    c.rho0, c.c_l, c.p0, c.rt = f64(m.rho0), f64(m.c_l), f64(m.p0), f64(m.rt_over_m)
    c.mu_l, c.mu_g = f64(m.mu_l), f64(m.mu_g)
    c.pc_coef = f64(m.pc_coef)
    c.entry, c.qf, c.s_wet = f64(m.gas_entry_factor), f64(m.vacuum_floor - m.p0), f64(m.s_wet)
    c.roundoff = f64(roundoff)
    return c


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
    c: Laws,
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    wet: wp.array(dtype=wp.int32),
    # Data out:
    out: wp.array2d(dtype=wp.float64),
):
    """The host Newton's laws (implicit.py, on the CPU device): channel t from VP ia[t] to VP
    ib[t], or with ``outside`` to the reservoir (bq, bs, bwet)[t] of a boundary face; rows 0-4 of
    ``out`` the liquid's (F, dF/dqa, dF/dqb, dF/dsa, dF/dsb), rows 5-9 the gas's."""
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
    fl, fg = phase_laws(q[i], s[i], qb, sb, int(wet[i]), wb, h[t], k[t], outside, c)
    for r in range(5):
        out[r, t] = fl[r]
        out[5 + r, t] = fg[r]


@wp.func
def block(sl: wp.float64, sg: wp.float64, fl: vec5d, fg: vec5d, side: int):
    """Rows (liquid x sl, gas x sg), columns (q, s) of the partials w.r.t. side a (0) or b (1)."""
    return wp.mat22d(sl * fl[1 + side], sl * fl[3 + side], sg * fg[1 + side], sg * fg[3 + side])


@wp.kernel
def vp_start(
    # Data in:
    q: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    V: wp.array(dtype=wp.float64),
    scl: wp.array(dtype=wp.float64),
    scg: wp.array(dtype=wp.float64),
    c: Laws,
    jac: int,
    # Data out:
    jscl: wp.array(dtype=wp.float64),
    jscg: wp.array(dtype=wp.float64),
    blocks: wp.array(dtype=wp.mat22d),
    diag: wp.array(dtype=wp.mat22d),
):
    """With jac: the rows' scales of J (as the residual's, over the
    compressibility C: J dx = -R in pascals) and the accumulation block (jac: 0 none, 1 J's
    blocks, 2 also each VP's diagonal block summed into diag, block Jacobi's; throat_eval and
    face_eval alike)."""
    i = wp.tid()
    if jac != 0:
        C = compressibility(q[i], s[i], c)
        sl = scl[i] / C
        sg = scg[i] / C
        jscl[i] = sl
        jscg[i] = sg
        rl = rho_l(q[i], c)
        rg = rho_g(q[i], c)
        a = wp.mat22d(c.c_l * rl * s[i] * V[i] * sl, rl * V[i] * sl,
                      drho_g(q[i], c) * (wp.float64(1.0) - s[i]) * V[i] * sg, -rg * V[i] * sg)
        blocks[i] = a
        if jac == 2:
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
    c: Laws,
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
    fl, fg = phase_laws(q[i], s[i], q[j], s[j], wet[i], wet[j], h[t], k[t], 0, c)
    flux[t] = wp.vec2d(fl[0], fg[0])
    if jac != 0:
        ii = block(dt * scl[i], dt * scg[i], fl, fg, 0)
        jj = block(-dt * scl[j], -dt * scg[j], fl, fg, 1)
        blocks[n + 4 * t] = ii
        blocks[n + 4 * t + 1] = block(dt * scl[i], dt * scg[i], fl, fg, 1)
        blocks[n + 4 * t + 2] = block(-dt * scl[j], -dt * scg[j], fl, fg, 0)
        blocks[n + 4 * t + 3] = jj
        if jac == 2:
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
    c: Laws,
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
        fl, fg = phase_laws(q[i], s[i], fq[f], fs[f], wet[i], fwet, h[f], k[f], 1, c)
    flux[f] = wp.vec2d(fl[0], fg[0])
    if jac != 0:
        b = block(dt * scl[i], dt * scg[i], fl, fg, 0)
        blocks[off + f] = b
        if jac == 2:
            wp.atomic_add(diag, i, b)


@wp.kernel
def vp_residual(
    # Model:
    n: int,
    c: Laws,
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
        rl = rho_l(q[i], c)
        rg = rho_g(q[i], c)
        ml = rl * s[i] * V[i]
        mg = rg * (one - s[i]) * V[i]
        Rl = (ml - ml0[i] + dt * o[0]) * scl[i]
        Rg = (mg - mg0[i] + dt * o[1]) * scg[i]
        noise = wp.max(c.roundoff * (ml + ml0[i] + dt * o[2]) * scl[i],
                       c.roundoff * (mg + mg0[i] + dt * o[3]) * scg[i])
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
def row_scales(V: wp.array(dtype=wp.float64), c: Laws, scl: wp.array(dtype=wp.float64),
               scg: wp.array(dtype=wp.float64)):
    """Rows of J and R scaled by 1 / (rho0 V) (liquid) and 1 / (rho_g(p0) V) (gas)."""
    i = wp.tid()
    scl[i] = wp.float64(1.0) / (c.rho0 * V[i])
    scg[i] = wp.float64(1.0) / ((c.p0 / c.rt) * V[i])
