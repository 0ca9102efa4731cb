"""The host Newton's channel laws (ImplicitSystem.channel_laws: newton_laws.phase_laws in a CPU
kernel) against an independent numpy version of the same laws (below), on random two-phase states that reach every branch: both wet, both
gas, menisci carrying liquid, carrying gas and pinned, upwind on either side, s at 0, 1 and inside,
pressures below the vacuum floor, and boundary faces with and without the capillary pull."""

import numpy as np

from dempore_warp.flow.build import gas_density, liquid_density
from dempore_warp.flow.implicit import ImplicitSystem
from dempore_warp.network import network_from_packing
from dempore_warp.specimen import generate_specimen
from test_flow import mixed_state


def numpy_laws(m, qa, sa, qb, sb, wa, wb, h, k, outside):
    """Mass rates a -> b per phase and their partials: (F_l, dF_l/dqa, dF_l/dqb, dF_l/dsa,
    dF_l/dsb, F_g, ...), from the laws of docs/model.md §6 written out branch by branch with np.where."""
    qf = m.vacuum_floor - m.p0
    rho_l = lambda q: liquid_density(m, m.p0 + q)  # noqa: E731
    rho_g = lambda q: gas_density(m, m.p0 + np.maximum(q, qf))  # noqa: E731
    drho_g = lambda q: np.where(q > qf, 1.0, 0.0) / m.rt_over_m  # noqa: E731
    pc_coef = m.pc_prefactor * 4.0 * m.sigma * m.cos_theta
    z = np.zeros_like(qa)
    Kl, Kg = k / m.mu_l, k / m.mu_g
    dq = qa - qb
    up_a = dq >= 0.0
    q_up = np.where(up_a, qa, qb)
    s_up = np.clip(np.where(up_a, sa, sb), 0.0, 1.0)
    ds_in = (np.where(up_a, sa, sb) >= 0.0) & (np.where(up_a, sa, sb) <= 1.0)
    rl_up, rg_up = rho_l(q_up), rho_g(q_up)
    drl_up, drg_up = m.c_l * rl_up, drho_g(q_up)
    both, none = wa & wb, ~wa & ~wb
    men = wa ^ wb
    Fl = np.where(both | none, rl_up * Kl * s_up * dq, z)
    dFl_dup = np.where(both | none, drl_up * Kl * s_up * dq, z)
    dFl_dqa = np.where(both | none, rl_up * Kl * s_up, z) + np.where(up_a, dFl_dup, z)
    dFl_dqb = -np.where(both | none, rl_up * Kl * s_up, z) + np.where(up_a, z, dFl_dup)
    dFl_dsup = np.where((both | none) & ds_in, rl_up * Kl * dq, z)
    dFl_dsa, dFl_dsb = np.where(up_a, dFl_dsup, z), np.where(up_a, z, dFl_dsup)
    mob_g = 1.0 - s_up
    Fg = np.where(none, rg_up * Kg * mob_g * dq, z)
    dFg_dup = np.where(none, drg_up * Kg * mob_g * dq, z)
    dFg_dqa = np.where(none, rg_up * Kg * mob_g, z) + np.where(up_a, dFg_dup, z)
    dFg_dqb = -np.where(none, rg_up * Kg * mob_g, z) + np.where(up_a, z, dFg_dup)
    dFg_dsup = np.where(none & ds_in, -rg_up * Kg * dq, z)
    dFg_dsa, dFg_dsb = np.where(up_a, dFg_dsup, z), np.where(up_a, z, dFg_dsup)
    sign = np.where(wa, 1.0, -1.0)  # meniscus: w the wet side, g the gas side
    qw, qg = np.where(wa, qa, qb), np.where(wa, qb, qa)
    sw, sg = np.where(wa, sa, sb), np.where(wa, sb, sa)
    pc = pc_coef / h
    D = qw - qg + np.where(wa & outside, 0.0, pc)
    liq = men & (D > 0.0)
    swc = np.clip(sw, 0.0, 1.0)
    rlw = rho_l(qw)
    F = rlw * Kl * swc * D
    dF_dqw = m.c_l * rlw * Kl * swc * D + rlw * Kl * swc
    dF_dqg = -rlw * Kl * swc
    dF_dsw = np.where((sw >= 0.0) & (sw <= 1.0), rlw * Kl * D, 0.0)
    Fl = np.where(liq, sign * F, Fl)
    dFl_dqa = np.where(liq, sign * np.where(wa, dF_dqw, dF_dqg), dFl_dqa)
    dFl_dqb = np.where(liq, sign * np.where(wa, dF_dqg, dF_dqw), dFl_dqb)
    dFl_dsa = np.where(liq, sign * np.where(wa, dF_dsw, 0.0), dFl_dsa)
    dFl_dsb = np.where(liq, sign * np.where(wa, 0.0, dF_dsw), dFl_dsb)
    E = qg - qw - m.gas_entry_factor * pc
    gas = men & ~liq & (E > 0.0)
    sgc = 1.0 - np.clip(sg, 0.0, 1.0)
    rgg = rho_g(qg)
    G = rgg * Kg * sgc * E
    dG_dqg = drho_g(qg) * Kg * sgc * E + rgg * Kg * sgc
    dG_dqw = -rgg * Kg * sgc
    dG_dsg = np.where((sg >= 0.0) & (sg <= 1.0), -rgg * Kg * E, 0.0)
    Fg = np.where(gas, -sign * G, Fg)
    dFg_dqa = np.where(gas, -sign * np.where(wa, dG_dqw, dG_dqg), dFg_dqa)
    dFg_dqb = np.where(gas, -sign * np.where(wa, dG_dqg, dG_dqw), dFg_dqb)
    dFg_dsa = np.where(gas, -sign * np.where(wa, 0.0, dG_dsg), dFg_dsa)
    dFg_dsb = np.where(gas, -sign * np.where(wa, dG_dsg, 0.0), dFg_dsb)
    return [Fl, dFl_dqa, dFl_dqb, dFl_dsa, dFl_dsb, Fg, dFg_dqa, dFg_dqb, dFg_dsa, dFg_dsb], liq, gas, men


def test_host_laws_match_numpy_on_every_branch(paper_network_params, paper_flow_params):
    net = network_from_packing(generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params())
    m, d = mixed_state(paper_flow_params, net)
    m.gas_entry_factor = 2.0  # a band of pinned menisci (1, the default, leaves only its edge)
    ws = ImplicitSystem(m)
    rng = np.random.default_rng(11)
    n = m.n_pores
    seen = {"liquid menisci": 0, "gas menisci": 0, "pinned": 0, "gas-gas": 0, "wet-wet": 0, "faces": 0}
    for trial in range(40):
        q = rng.uniform(-2e4, 4e4, n) if trial % 2 else rng.choice([-1.5e5, -5e3, 0.0, 2e3, 3e4], n)
        s = rng.choice([0.0, 1.0, 0.3, 0.999], n) if trial % 3 == 0 else rng.uniform(-0.1, 1.1, n)
        wet = rng.random(n) < 0.5
        got_t, got_f = ws.channel_laws(q, s, wet)
        f_wet = ws.fs >= m.s_wet
        ref_t, liq, gas, men = numpy_laws(m, q[ws.ti], s[ws.ti], q[ws.tj], s[ws.tj], wet[ws.ti], wet[ws.tj],
                                          ws.th, ws.tk, False)
        ref_f, *_ = numpy_laws(m, q[ws.fp], s[ws.fp], ws.fq, ws.fs, wet[ws.fp], f_wet, ws.fh, ws.fk, True)
        for got, ref in ((got_t, ref_t), (got_f, ref_f)):
            for g, r in zip(got, ref):
                scale = np.maximum(np.abs(r), 1e-300)
                assert np.all(np.abs(g - r) <= 1e-12 * scale + 1e-30 * np.max(np.abs(r), initial=0.0))
        seen["liquid menisci"] += int(liq.sum())
        seen["gas menisci"] += int(gas.sum())
        seen["pinned"] += int((men & ~liq & ~gas).sum())
        seen["gas-gas"] += int((~wet[ws.ti] & ~wet[ws.tj]).sum())
        seen["wet-wet"] += int((wet[ws.ti] & wet[ws.tj]).sum())
        seen["faces"] += len(ws.fp)
    assert min(seen.values()) > 0, seen  # every branch was compared
