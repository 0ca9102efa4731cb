"""The flow laws (laws.py) against independent numpy versions of them (below): the host
Newton's channel and VP laws (ImplicitSystem.laws: laws.channel_rates and the densities in CPU
kernels) on random two-phase states that reach every branch (both wet, both gas, menisci
carrying liquid, carrying gas and pinned, upwind on either side, s at 0, 1 and inside,
pressures below the vacuum floor, boundary faces with and without the capillary pull); the
explicit scheme's raw fluxes (fluxes.py) against the same numpy laws; the partials against
finite differences; the numpy mirrors of laws.py against its Warp functions."""

import numpy as np
import warp as wp

from dempore_warp.flow import laws
from dempore_warp.flow.fluxes import raw_fluxes
from dempore_warp.flow.implicit import ImplicitSystem
from dempore_warp.network import network_from_packing
from dempore_warp.specimen import generate_specimen


def rho_l_ref(m, q):
    """Liquid EOS at gauge q: rho0 exp(c_l q)."""
    return m.rho0 * np.exp(m.c_l * q)


def rho_g_ref(m, q):
    """Ideal gas p M / (R T) at the absolute p = p0 + q, not below the vacuum floor."""
    return np.maximum(m.p0 + q, m.vacuum_floor) * m.molar_mass / (m.gas_constant * m.temperature)


def numpy_laws(m, qa, sa, qb, sb, wa, wb, h, k, outside):
    """Mass rates a -> b per phase and their partials: (F_l, dF_l/dqa, dF_l/dqb, dF_l/dsa,
    dF_l/dsb, F_g, ...), from the laws of docs/model.md §6 written out branch by branch with np.where."""
    qf = m.vacuum_floor - m.p0
    rho_l = lambda q: rho_l_ref(m, q)  # noqa: E731
    rho_g = lambda q: rho_g_ref(m, q)  # noqa: E731
    drho_g = lambda q: np.where(q > qf, m.molar_mass / (m.gas_constant * m.temperature), 0.0)  # noqa: E731
    pc_coef = m.pc_prefactor * m.capillary_factor * m.sigma * m.cos_theta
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


def _rows(rates):
    """A ChannelRates as numpy_laws' list: the liquid's rate and partials, then the gas's."""
    return [getattr(ph, f) for ph in (rates.liquid, rates.gas) for f in ("rate", "d_qa", "d_qb", "d_sa", "d_sb")]


def _net(paper_network_params):
    return network_from_packing(
        generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params()
    )


def test_host_laws_match_numpy_on_every_branch(paper_network_params, paper_flow_params, flow):
    net = _net(paper_network_params)
    m, d = flow.mixed_state(paper_flow_params, net)
    m.gas_entry_factor = 2.0  # a band of pinned menisci (1, the default, leaves only its edge)
    ws = ImplicitSystem(m)
    rng = np.random.default_rng(11)
    n = m.n_pores
    seen = {"liquid menisci": 0, "gas menisci": 0, "pinned": 0, "gas-gas": 0, "wet-wet": 0, "faces": 0}
    for trial in range(40):
        q = rng.uniform(-2e4, 4e4, n) if trial % 2 else rng.choice([-1.5e5, -5e3, 0.0, 2e3, 3e4], n)
        s = rng.choice([0.0, 1.0, 0.3, 0.999], n) if trial % 3 == 0 else rng.uniform(-0.1, 1.1, n)
        wet = rng.random(n) < 0.5
        got_t, got_f, vp = ws.laws(q, s, wet)
        ti, tj, fp = ws.throat_i, ws.throat_j, ws.face_pore
        f_wet = ws.face_fraction >= m.s_wet
        ref_t, liq, gas, men = numpy_laws(
            m, q[ti], s[ti], q[tj], s[tj], wet[ti], wet[tj], ws.throat_aperture, ws.throat_conductance, False
        )
        ref_f, *_ = numpy_laws(
            m,
            q[fp],
            s[fp],
            ws.face_pressure,
            ws.face_fraction,
            wet[fp],
            f_wet,
            ws.face_aperture,
            ws.face_conductance,
            True,
        )
        sc = np.clip(s, 0.0, 1.0)
        c_ref = sc * m.c_l + (1.0 - sc) / np.maximum(m.p0 + q, m.vacuum_floor)
        vp_ref = [
            rho_l_ref(m, q),
            m.c_l * rho_l_ref(m, q),
            rho_g_ref(m, q),
            np.where(q > m.vacuum_floor - m.p0, m.molar_mass / (m.gas_constant * m.temperature), 0.0),
            c_ref,
        ]
        vp_got = [vp.rho_l, vp.drho_l, vp.rho_g, vp.drho_g, vp.compressibility]
        for got, ref in ((_rows(got_t), ref_t), (_rows(got_f), ref_f), (vp_got, vp_ref)):
            for g, r in zip(got, ref):
                scale = np.maximum(np.abs(r), 1e-300)
                assert np.all(np.abs(g - r) <= 1e-12 * scale + 1e-30 * np.max(np.abs(r), initial=0.0))
        seen["liquid menisci"] += int(liq.sum())
        seen["gas menisci"] += int(gas.sum())
        seen["pinned"] += int((men & ~liq & ~gas).sum())
        seen["gas-gas"] += int((~wet[ti] & ~wet[tj]).sum())
        seen["wet-wet"] += int((wet[ti] & wet[tj]).sum())
        seen["faces"] += len(fp)
    assert min(seen.values()) > 0, seen  # every branch was compared


def test_explicit_fluxes_match_numpy_laws(paper_network_params, paper_flow_params, flow):
    """fluxes.raw_fluxes (the explicit scheme, k from h and L in the kernel, wet where s >=
    s_wet) gives numpy_laws' rates at the EOS state of a mixed network."""
    m, d = flow.mixed_state(paper_flow_params, _net(paper_network_params))
    m.gas_entry_factor = 2.0
    raw_fluxes(m, d)
    q, s = d.vp_pressure.numpy(), d.vp_saturation.numpy()
    wet = s >= m.s_wet
    ti, tj = m.throat_i.numpy(), m.throat_j.numpy()
    h, L = m.throat_aperture.numpy(), m.throat_length.numpy()
    k = h**3 * m.depth / (12.0 * L)
    ref_t, *_ = numpy_laws(m, q[ti], s[ti], q[tj], s[tj], wet[ti], wet[tj], h, k, False)
    fo = m.face_open.numpy() != 0
    fp, hf, Lf = m.face_pore.numpy()[fo], m.face_aperture.numpy()[fo], m.face_length.numpy()[fo]
    fq, fs = m.face_pressure.numpy()[fo], m.face_liquid_fraction.numpy()[fo]
    ref_f, *_ = numpy_laws(m, q[fp], s[fp], fq, fs, wet[fp], fs >= m.s_wet, hf, hf**3 * m.depth / (12.0 * Lf), True)
    got = [
        (d.throat_flux_liquid.numpy(), ref_t[0]),
        (d.throat_flux_gas.numpy(), ref_t[5]),
        (d.face_flux_liquid.numpy()[fo], ref_f[0]),
        (d.face_flux_gas.numpy()[fo], ref_f[5]),
    ]
    for g, r in got:
        assert np.any(r != 0.0)
        assert np.allclose(g, r, rtol=1e-12, atol=1e-30 * np.max(np.abs(r)))
    assert np.all(d.face_flux_liquid.numpy()[~fo] == 0.0)


def test_partials_match_finite_differences(paper_network_params, paper_flow_params, flow):
    """ImplicitSystem.laws' partials in q and s against central differences of its own rates,
    at states away from the kinks (no switch of upwind side or meniscus branch within the step)."""
    m, d = flow.mixed_state(paper_flow_params, _net(paper_network_params))
    ws = ImplicitSystem(m)
    rng = np.random.default_rng(5)
    n = m.n_pores
    q = rng.uniform(-2e4, 4e4, n)
    s = rng.uniform(0.05, 0.95, n)
    wet = rng.random(n) < 0.5
    base = _rows(ws.laws(q, s, wet)[0])
    ti, tj = ws.throat_i, ws.throat_j
    checked = 0
    for var, step in (("q", 1e-2), ("s", 1e-7)):
        for side, idx in (("a", ti), ("b", tj)):
            for t0 in range(0, len(ti), 3):  # every third throat: one perturbed VP each
                i = idx[t0]
                qp, qm, sp, sm = q.copy(), q.copy(), s.copy(), s.copy()
                if var == "q":
                    qp[i] += step
                    qm[i] -= step
                else:
                    sp[i] += step
                    sm[i] -= step
                hi, lo = _rows(ws.laws(qp, sp, wet)[0]), _rows(ws.laws(qm, sm, wet)[0])
                for ph in (0, 5):
                    fd = (hi[ph][t0] - lo[ph][t0]) / (2.0 * step)
                    an = base[ph + {"qa": 1, "qb": 2, "sa": 3, "sb": 4}[var + side]][t0]
                    same_branch = np.sign(hi[ph][t0]) == np.sign(lo[ph][t0]) == np.sign(base[ph][t0])
                    if same_branch and base[ph][t0] != 0.0:
                        # truncation (relative, smooth laws) and round-off (eps |F| / step) of the difference
                        assert abs(fd - an) <= 1e-6 * abs(an) + 1e-12 * abs(base[ph][t0]) / step, (var, side, ph, t0)
                        checked += 1
    assert checked > 150


def test_numpy_mirrors_match_warp_laws(paper_network_params, paper_flow_params, flow):
    """laws.liquid_density_np, gas_density_np and conductance_np against the Warp functions they
    mirror, at many pressures (above and below the vacuum floor) and geometries."""
    m, _ = flow.mixed_state(paper_flow_params, _net(paper_network_params))
    c = laws.make_flow_laws(m)
    rng = np.random.default_rng(2)
    q = np.concatenate([rng.uniform(-1e5, 5e6, 500), [m.vacuum_floor - m.p0, -m.p0, 0.0]])
    h = 10.0 ** rng.uniform(-8, -4, q.size)
    L = 10.0 ** rng.uniform(-5, -3, q.size)

    @wp.kernel
    def eval_laws(
        c: laws.FlowLaws,
        q: wp.array(dtype=wp.float64),
        h: wp.array(dtype=wp.float64),
        L: wp.array(dtype=wp.float64),
        tz: wp.float64,
        out: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        out[0, i] = laws.liquid_density(q[i], c)
        out[1, i] = laws.gas_density(q[i], c)
        out[2, i] = laws.conductance(h[i], L[i], tz)

    out = wp.zeros((3, q.size), dtype=wp.float64, device="cpu")
    arr = [wp.array(x, dtype=wp.float64, device="cpu") for x in (q, h, L)]
    wp.launch(eval_laws, q.size, inputs=[c, *arr, wp.float64(m.depth)], outputs=[out], device="cpu")
    got = out.numpy()
    for g, mirror, ref in (
        (got[0], laws.liquid_density_np(m, q), rho_l_ref(m, q)),
        (got[1], laws.gas_density_np(m, q), rho_g_ref(m, q)),
        (got[2], laws.conductance_np(h, L, m.depth), h**3 * m.depth / (12.0 * L)),
    ):
        assert np.allclose(mirror, g, rtol=4e-16 * 4, atol=0.0)
        assert np.allclose(ref, g, rtol=1e-14, atol=0.0)
