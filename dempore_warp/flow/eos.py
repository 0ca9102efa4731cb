"""Equation of state of a VP: one shared pressure p for both phases (docs/model.md §4).

    m_l / rho_l(p) + m_g / rho_g(p) = V,  rho_l = rho0 exp(c_l (p - P0)),  rho_g = p M / (R T).

Pressures are gauge, q = p - P0; the densities are laws.py's. Cases:
- m_g = 0 (liquid only): q = ln(m_l / (rho0 V)) / c_l, exactly, and s = 1 exactly (the liquid
  fills V; s formed as m_l / rho_l(q) / V can come out 1 - 2e-16, which would leave J's gas rows
  coupled to a gas-free VP: newton_device.LiquidSolve).
- m_l = 0 (gas only, also the empty VP): p = m_g R T / (M V), q = p - P0, exactly.
- both: guarded Newton on f(q) = V_l(q) + V_g(q) - V, which is decreasing and convex in q.
  The root is bracketed by lo = max(q_l(V), q_g(V)) (f >= 0: either phase alone fills V) and
  hi = max(q_l(V/2), q_g(V/2)) (f <= 0: each phase fits in half of V), where q_l(W), q_g(W) are
  the single-phase pressures of that phase in the volume W. Newton starts from the previous
  pressure clipped to the bracket; a step that leaves the bracket is replaced by bisection. It
  stops when |f| <= eos_tol * V.
Gas floor [C] (``vacuum_floor``, absolute Pa; default water's vapour pressure at 20 C): the gas
of a VP is never rarer than at the floor, its density is rho_g(max(p, floor)). A VP holding only
gas stays at p >= floor; with liquid present the shared pressure may drop below it, the liquid
then carries tension (its EOS) and the trapped gas keeps the volume it has at the floor. Without
the floor a speck of gas left in a wet VP would expand without bound under capillary suction
(cavitation), the VP would empty and refill in a chatter far faster than the imbibition.
Saturation s = (m_l / rho_l(p)) / V, clipped to [0, 1] for reporting; masses are never changed.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .laws import FlowLaws, gas_density, liquid_density, make_flow_laws

wp.set_module_options({"enable_backward": False})


@wp.kernel
def vp_pressure(
    # Model:
    c: FlowLaws,
    tol: Any,
    max_iter: int,
    # Data in:
    m_l: wp.array(dtype=Any),
    m_g: wp.array(dtype=Any),
    volume: wp.array(dtype=Any),
    # Data in/out (previous pressure is the Newton guess):
    pressure: wp.array(dtype=Any),
    # Data out:
    saturation: wp.array(dtype=Any),
):
    i = wp.tid()
    ml = m_l[i]
    mg = m_g[i]
    V = volume[i]
    zero = type(V)(0.0)
    one = type(V)(1.0)
    half = type(V)(0.5)
    rho0 = type(V)(c.rho0)
    c_l = type(V)(c.c_l)
    p0 = type(V)(c.p0)
    rt_over_m = type(V)(c.rt_over_m)
    qf = type(V)(c.q_floor)
    q = pressure[i]
    # the single-phase pressures below invert liquid_density and gas_density (laws.py)
    if ml <= zero:
        q = wp.max(mg * rt_over_m / V - p0, qf)
    elif mg <= zero:
        q = wp.log(ml / (rho0 * V)) / c_l
    else:
        # f(q) = V_l(q) + V_g(max(q, qf)) - V is decreasing; bracket lo (f >= 0) .. hi (f <= 0)
        lo = wp.log(ml / (rho0 * V)) / c_l
        qg = mg * rt_over_m / V - p0
        if qg >= qf:
            lo = wp.max(lo, qg)
        hi = wp.max(wp.log(ml / (rho0 * half * V)) / c_l, mg * rt_over_m / (half * V) - p0)
        q = wp.min(wp.max(q, lo), hi)
        for _k in range(max_iter):
            vl = ml / liquid_density(q, c)
            vg = mg / gas_density(q, c)
            f = vl + vg - V
            if wp.abs(f) <= tol * V:
                break
            if f > zero:
                lo = q
            else:
                hi = q
            df = -c_l * vl
            if q > qf:
                df = df - vg / (p0 + q)
            qn = q - f / df
            if qn <= lo or qn >= hi:
                qn = half * (lo + hi)
            if qn == q:
                break
            q = qn
    pressure[i] = q
    s = ml / liquid_density(q, c) / V
    if mg <= zero and ml > zero:
        s = one
    saturation[i] = wp.min(wp.max(s, zero), one)


def update_pressure(m, d):
    """Pressure and saturation of every VP from its masses and volume (no host sync)."""
    p = m.precision
    wp.launch(
        vp_pressure,
        m.n_pores,
        inputs=[
            make_flow_laws(m),
            p.s(m.eos_tol),
            int(m.eos_max_iter),
            d.vp_liquid_mass,
            d.vp_gas_mass,
            d.vp_volume,
            d.vp_pressure,
        ],
        outputs=[d.vp_saturation],
        device=m.device,
    )
