"""The flow's constitutive laws (docs/model.md §4-6), each written once as a Warp function with
its partial derivatives next to it, and the constants they read as one struct (``FlowLaws``).

Every pressure here is **gauge**, q = p - p0 (Pa), as the state stores it (types.py); the
absolute pressure is p0 + q. The functions are generic in the scalar type (float32 or float64:
the explicit scheme runs in the state's precision, the Newton in float64); the constants are
float64 in the struct and are rounded to the working precision where a law reads them.

Users: fluxes.py (explicit channel fluxes), eos.py (the VP pressure), newton_kernels.py (the
residual and the Jacobian of the device Newton, and the host Newton's CPU kernels). Where the
host needs a law in numpy (initial masses, post-processing), the ``*_np`` mirrors below hold
the same expression in the same order; tests/flow/test_flow_host_laws.py checks each mirror against
its Warp function at many points.

Laws:
- liquid density  rho_l(q) = rho0 exp(c_l q),  d rho_l / dq = c_l rho_l;
- gas density     rho_g(q) = (p0 + max(q, q_floor)) M / (R T),  d rho_g / dq = M / (R T) above
  the floor, 0 below it (the vacuum floor [C], eos.py);
- compressibility C(q, s) = s c_l + (1 - s) / max(p0 + q, p0 + q_floor), s clipped to [0, 1];
- conductance     k = h^3 t_z / (12 L) (m^3; k / mu is the Poiseuille conductance between plates);
- capillary entry P_c(h) = pc_coef / h (FlowModel.pc_coef);
- relative permeabilities (the donor's content) k_rl(s) = clip(s, 0, 1), k_rg(s) = 1 - k_rl(s),
  with the one-sided partial at s = 0 and s = 1 (``content_slope``);
- upwinding: the side of the higher pressure is the donor (a at equal pressures);
- ``channel_rates``: the mass rates of both phases through a channel and their partials, the
  branches of docs/model.md §6 (module doc of fluxes.py).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})

# index of a channel rate's entries in the 5-vectors of channel_rates
RATE, D_QA, D_QB, D_SA, D_SB = 0, 1, 2, 3, 4


@wp.struct
class FlowLaws:
    """Constants of the flow laws (float64; pressures gauge, Pa)."""

    rho0: wp.float64  # kg/m^3, liquid density at q = 0
    c_l: wp.float64  # 1/Pa, liquid compressibility
    p0: wp.float64  # Pa, absolute pressure of q = 0
    rt_over_m: wp.float64  # R T / M, J/kg (rho_g = (p0 + q) / rt_over_m)
    mu_l: wp.float64  # Pa s
    mu_g: wp.float64  # Pa s
    pc_coef: wp.float64  # Pa m: P_c = pc_coef / h
    gas_entry_factor: wp.float64  # gas enters a wet side above gas_entry_factor x P_c
    q_floor: wp.float64  # Pa gauge: the vacuum floor, vacuum_floor - p0
    s_wet: wp.float64  # a side is wet at s >= s_wet


def make_flow_laws(m):
    """The FlowLaws of a FlowModel ``m`` (its constants as they are at the call; one struct per
    set of values, shared: kernels only read it)."""
    return _flow_laws(
        float(m.rho0),
        float(m.c_l),
        float(m.p0),
        float(m.rt_over_m),
        float(m.mu_l),
        float(m.mu_g),
        float(m.pc_coef),
        float(m.gas_entry_factor),
        float(m.vacuum_floor - m.p0),
        float(m.s_wet),
    )


@functools.lru_cache(maxsize=64)
def _flow_laws(rho0, c_l, p0, rt_over_m, mu_l, mu_g, pc_coef, gas_entry_factor, q_floor, s_wet):
    f64 = wp.float64
    c = FlowLaws()
    c.rho0, c.c_l, c.p0, c.rt_over_m = f64(rho0), f64(c_l), f64(p0), f64(rt_over_m)
    c.mu_l, c.mu_g, c.pc_coef = f64(mu_l), f64(mu_g), f64(pc_coef)
    c.gas_entry_factor, c.q_floor, c.s_wet = f64(gas_entry_factor), f64(q_floor), f64(s_wet)
    return c


# -- densities and compressibility of a VP (gauge q) --
@wp.func
def liquid_density(q: Any, c: FlowLaws):
    """rho_l(q) = rho0 exp(c_l q), kg/m^3 (q gauge)."""
    return type(q)(c.rho0) * wp.exp(type(q)(c.c_l) * q)


@wp.func
def liquid_density_dq(q: Any, c: FlowLaws):
    """d rho_l / dq = c_l rho_l(q)."""
    return type(q)(c.c_l) * liquid_density(q, c)


@wp.func
def gas_density(q: Any, c: FlowLaws):
    """rho_g(q) = (p0 + max(q, q_floor)) / (R T / M), kg/m^3 (q gauge): never rarer than at the
    vacuum floor."""
    return (type(q)(c.p0) + wp.max(q, type(q)(c.q_floor))) / type(q)(c.rt_over_m)


@wp.func
def gas_density_dq(q: Any, c: FlowLaws):
    """d rho_g / dq: 1 / (R T / M) above the vacuum floor, 0 at and below it."""
    d = type(q)(0.0)
    if q > type(q)(c.q_floor):
        d = type(q)(1.0) / type(q)(c.rt_over_m)
    return d


@wp.func
def compressibility(q: Any, s: Any, c: FlowLaws):
    """C = s c_l + (1 - s) / p (1/Pa), s clipped to [0, 1], p = p0 + q absolute and at least the
    vacuum floor: a volume-fraction residual over C is a pressure error (Pa)."""
    sc = wp.clamp(s, type(s)(0.0), type(s)(1.0))
    p0 = type(q)(c.p0)
    return type(q)(c.c_l) * sc + (type(s)(1.0) - sc) / wp.max(p0 + q, p0 + type(q)(c.q_floor))


# -- channel geometry --
@wp.func
def conductance(h: Any, L: Any, tz: Any):
    """k = h^3 t_z / (12 L), m^3: the channel of aperture h, length L and depth t_z between
    plates (k / mu is its Poiseuille conductance)."""
    return h * h * h * tz / (type(h)(12.0) * L)


@wp.func
def capillary_pressure(h: Any, c: FlowLaws):
    """P_c = pc_coef / h, Pa: the meniscus in a channel of aperture h."""
    return type(h)(c.pc_coef) / h


# -- relative permeabilities (the donor's content factors) and upwinding --
@wp.func
def liquid_content(s: Any):
    """k_rl(s) = clip(s, 0, 1): a phase's outflow vanishes as its donor empties."""
    return wp.clamp(s, type(s)(0.0), type(s)(1.0))


@wp.func
def gas_content(s: Any):
    """k_rg(s) = 1 - clip(s, 0, 1)."""
    return type(s)(1.0) - wp.clamp(s, type(s)(0.0), type(s)(1.0))


@wp.func
def content_slope(s: Any):
    """d k_rl / ds (and -d k_rg / ds): 1 on the closed [0, 1], 0 outside. At s = 0 or 1 exactly
    (a VP that has just emptied or filled) it is the one-sided partial from inside, so a VP at a
    bound keeps its s column in J; outside (an overshoot) the clip is flat. The one-sided
    partials cut the mortar capillary stage's Newton iterations by a third and its failed steps
    by half (docs/numerics.md §8)."""
    d = type(s)(0.0)
    if s >= type(s)(0.0) and s <= type(s)(1.0):
        d = type(s)(1.0)
    return d


@wp.func
def upwind_is_a(qa: Any, qb: Any):
    """Whether side a is the donor of a pressure-driven flux a -> b (a at equal pressures)."""
    return qa - qb >= type(qa)(0.0)


@wp.func
def channel_rates(qa: Any, sa: Any, qb: Any, sb: Any, wa: int, wb: int, h: Any, k: Any, outside: int, c: FlowLaws):
    """Liquid and gas mass rates a -> b (kg/s) through a channel of aperture h and conductance k
    (``conductance``), each a 5-vector (F, dF/dqa, dF/dqb, dF/dsa, dF/dsb) (indices RATE, D_QA,
    D_QB, D_SA, D_SB); q gauge (Pa), s the liquid fractions, wa, wb the wet flags (1: wet).
    ``outside`` = 1: b is a reservoir (no capillary pull from a wet VP out into it).
    - wa == wb: both wet (liquid only) or neither (both phases), upwinded: F = rho(up) k/mu
      k_r(s_up) (qa - qb);
    - a meniscus (one side wet): liquid wet -> gas side for D = q_w - q_g + P_c > 0, driven by D,
      at the wet side's density and content; else gas g -> w for E = q_g - q_w - f P_c > 0, at the
      gas side's; else pinned (0)."""
    zero = type(k)(0.0)
    Kl = k / type(k)(c.mu_l)
    Kg = k / type(k)(c.mu_g)
    fl = wp.vector(zero, zero, zero, zero, zero)
    fg = wp.vector(zero, zero, zero, zero, zero)
    if wa == wb:
        dq = qa - qb
        up_a = upwind_is_a(qa, qb)
        q_up = qb
        s_up = sb
        if up_a:
            q_up = qa
            s_up = sa
        slope = content_slope(s_up)
        rl = liquid_density(q_up, c)
        base = rl * Kl * liquid_content(s_up)
        dup = liquid_density_dq(q_up, c) * Kl * liquid_content(s_up) * dq
        dsup = rl * Kl * slope * dq
        if up_a:
            fl = wp.vector(base * dq, base + dup, -base, dsup, zero)
        else:
            fl = wp.vector(base * dq, base, -base + dup, zero, dsup)
        if wa == 0:
            rg = gas_density(q_up, c)
            bg = rg * Kg * gas_content(s_up)
            dupg = gas_density_dq(q_up, c) * Kg * gas_content(s_up) * dq
            dsg = -(rg * Kg * slope) * dq
            if up_a:
                fg = wp.vector(bg * dq, bg + dupg, -bg, dsg, zero)
            else:
                fg = wp.vector(bg * dq, bg, -bg + dupg, zero, dsg)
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
        pc = capillary_pressure(h, c)
        pull = pc
        if wa != 0 and outside != 0:
            pull = zero
        D = qw - qg + pull
        if D > zero:  # liquid w -> g
            cw = liquid_content(sw)
            rlw = liquid_density(qw, c)
            F = rlw * Kl * cw * D
            dqw = liquid_density_dq(qw, c) * Kl * cw * D + rlw * Kl * cw
            dqg = -rlw * Kl * cw
            dsw = rlw * Kl * content_slope(sw) * D
            if wa != 0:
                fl = wp.vector(F, dqw, dqg, dsw, zero)
            else:
                fl = wp.vector(-F, -dqg, -dqw, zero, -dsw)
        else:
            E = qg - qw - type(k)(c.gas_entry_factor) * pc
            if E > zero:  # gas g -> w
                cg = gas_content(sg)
                rgg = gas_density(qg, c)
                G = rgg * Kg * cg * E
                dgg = gas_density_dq(qg, c) * Kg * cg * E + rgg * Kg * cg
                dgw = -rgg * Kg * cg
                dsg = -(rgg * Kg * content_slope(sg)) * E
                if wa != 0:  # a is w: a -> b = -(g -> w)
                    fg = wp.vector(-G, -dgw, -dgg, zero, -dsg)
                else:
                    fg = wp.vector(G, dgg, dgw, dsg, zero)
    return fl, fg


# -- numpy mirrors (host float64; the same expressions in the same order as the Warp functions) --
def liquid_density_np(m, q):
    """rho_l(q) of ``liquid_density`` in numpy, q gauge (Pa)."""
    return m.rho0 * np.exp(m.c_l * np.asarray(q, dtype=np.float64))


def gas_density_np(m, q):
    """rho_g(q) of ``gas_density`` in numpy, q gauge (Pa), at max(q, the vacuum floor)."""
    return (m.p0 + np.maximum(np.asarray(q, dtype=np.float64), m.vacuum_floor - m.p0)) / m.rt_over_m


def conductance_np(h, L, tz):
    """k = h^3 t_z / (12 L) of ``conductance`` in numpy (m^3)."""
    h = np.asarray(h, dtype=np.float64)
    return h * h * h * tz / (12.0 * np.asarray(L, dtype=np.float64))
