"""Oracle tests of the explicit two-phase pore-network flow (dempore_warp.flow)."""

import numpy as np

from dempore_warp.flow import FlowRunner, build_flow, stable_dt
from dempore_warp.flow.build import set_masses


# ----------------------------------------------------------------------------- 1. EOS
def test_eos_limits_and_mixture(paper_flow_params, flow):
    V = np.array([1e-12, 2e-13, 5e-12, 1e-12, 1e-12, 3e-13, 1e-12, 1e-12])
    m, d = build_flow(flow.make_net(V), paper_flow_params())
    rng = np.random.default_rng(3)
    ml = np.zeros(len(V))
    mg = np.zeros(len(V))
    mg[0:2] = V[0:2] * flow.gas_density(m, [2.3e5, 0.7e5])  # gas only
    ml[2:4] = V[2:4] * flow.liquid_density(m, [4e6, 0.6e5]) * [1.0, 1.0001]  # liquid only
    s = rng.uniform(0.01, 0.99, 4)
    pa = rng.uniform(0.5e5, 3e6, 4)
    ml[4:] = s * V[4:] * flow.liquid_density(m, pa) * 1.00001  # mixtures (slightly compressed)
    mg[4:] = (1 - s) * V[4:] * flow.gas_density(m, pa)
    set_masses(m, d, ml, mg, guess=np.full(len(V), flow.P0))
    q = d.vp_pressure.numpy()
    p_gas = mg[:2] * flow.RT_M / V[:2]
    assert np.allclose(q[:2] + flow.P0, p_gas, rtol=1e-14, atol=0)
    q_liq = np.log(ml[2:4] / (m.rho0 * V[2:4])) / m.c_l
    assert np.allclose(q[2:4], q_liq, rtol=1e-12, atol=1e-9)
    pm = q[4:] + flow.P0
    vol = ml[4:] / flow.liquid_density(m, pm) + mg[4:] / flow.gas_density(m, pm)
    assert np.all(np.abs(vol - V[4:]) / V[4:] <= 1e-12)
    sat = d.vp_saturation.numpy()
    assert np.all(sat[:2] == 0.0) and np.allclose(sat[2:4], 1.0)
    assert np.allclose(sat[4:], ml[4:] / flow.liquid_density(m, pm) / V[4:], rtol=1e-12)


def test_eos_gas_floor_lets_liquid_carry_tension(paper_flow_params, flow):
    """A wet VP with a speck of gas under suction: below the floor (vapour pressure) the gas keeps
    its floor volume and the liquid is stretched (independent brentq root of the same volume
    balance); a gas-only VP stays at the floor; above the floor nothing changes."""
    from scipy.optimize import brentq

    V = np.full(4, 1e-12)
    m, d = build_flow(flow.make_net(V), paper_flow_params())
    floor = m.vacuum_floor
    assert 2000.0 < floor < 2500.0  # water's vapour pressure at 20 C
    mg = np.array([1e-3, 1e-3, 0.0, 1.0]) * V * flow.gas_density(m, flow.P0)  # specks; VP 3 gas only
    ml = np.r_[1.0 - 2e-5 - 1e-3, 0.0, 0.0, 0.0] * V * m.rho0  # VP 0: a small suction
    mg[3] = 1e-6 * V[3] * flow.gas_density(m, flow.P0)  # nearly empty: gas only, below the floor
    ml[2] = 0.5 * V[2] * m.rho0
    mg[2] = 0.5 * V[2] * flow.gas_density(m, 3e5)  # an ordinary mixture well above the floor
    sf = 1e-3 * flow.P0 / floor  # the speck's volume fraction at the floor
    ml[1] = (1.0 - sf) * (1.0 - 1e-4) * V[1] * m.rho0  # even at the floor the VP is not full
    set_masses(m, d, ml, mg, guess=np.full(4, flow.P0))
    q = d.vp_pressure.numpy() + flow.P0
    for k in (0, 1, 2):

        def f(p):
            return ml[k] / flow.liquid_density(m, p) + mg[k] / flow.gas_density(m, max(p, floor)) - V[k]

        p_ref = brentq(f, -1e9, 1e8, xtol=1e-6, rtol=1e-14)
        assert abs(q[k] - p_ref) <= 1e-6 * max(abs(p_ref), flow.P0), (k, q[k], p_ref)
    assert q[1] < -5e5  # liquid in tension (absolute pressure below zero)
    assert q[0] > floor  # a small suction: the speck expands, above the floor
    assert q[3] == floor
    assert 0.0 <= d.vp_saturation.numpy().min() and d.vp_saturation.numpy().max() <= 1.0


# ----------------------------------------------------------------------------- 2. Poiseuille
def test_poiseuille_channel_rates(paper_flow_params, flow):
    h, L = 1.3e-6, 2e-4
    net = flow.make_net(
        [1e-12, 1e-12, 1e-12, 1e-12],
        [(0, 1), (2, 3)],
        [h, h],
        [L, L],
        faces=[(0, flow.BOTTOM, h, L), (1, flow.TOP, h, L)],
    )
    pr = paper_flow_params(boundary={"bottom": (6e5, 1.0), "top": (1e5, 1.0)})
    m, d = build_flow(net, pr)
    pa = np.array([4e5, 1e5, 1.8e5, 1.2e5])
    ml = np.r_[flow.liquid_density(m, pa[:2]) * 1e-12, 0, 0]
    mg = np.r_[0, 0, flow.gas_density(m, pa[2:]) * 1e-12]
    set_masses(m, d, ml, mg, guess=pa)
    r = FlowRunner(m, d, dt=1e-9)
    fl, fg = r.throat_rates()
    exp_l = flow.liquid_density(m, 4e5) * flow.conductance(h, L, m.mu_l) * 3e5
    exp_g = flow.gas_density(m, 1.8e5) * flow.conductance(h, L, m.mu_g) * 0.6e5
    assert abs(fl[0] / exp_l - 1) < 1e-10 and fg[0] == 0.0
    assert abs(fg[1] / exp_g - 1) < 1e-10 and fl[1] == 0.0
    bl, bg = r.face_rates()  # out of the VP: bottom reservoir (6e5) pushes into VP 0
    exp_in = flow.liquid_density(m, 6e5) * flow.conductance(h, L, m.mu_l) * 2e5
    assert abs(-bl[0] / exp_in - 1) < 1e-10
    assert abs(bl[1]) <= 1e-10 * exp_in  # VP 1 sits at the top reservoir's pressure


# ----------------------------------------------------------------------------- 3. Darcy
def _steady(flow, paper_flow_params, net, boundary, steps=3000):
    m, d = build_flow(net, paper_flow_params(boundary=boundary, initial_pressure=flow.P0))
    r = FlowRunner(m, d, capture=True, chunk=500)
    r.advance(steps)
    bl, _ = r.face_rates()
    side = m.face_side.numpy()
    return m, bl[side == flow.BOTTOM].sum(), bl[side == flow.TOP].sum(), r


def test_darcy_series_and_parallel(paper_flow_params, flow):
    L = 1e-4
    dP = 1e3
    bc = {"bottom": (flow.P0 + dP, 1.0), "top": (flow.P0, 1.0)}
    hs = [1.0e-6, 1.25e-6, 0.85e-6]
    G = [flow.conductance(h, L, 10.02e-4) for h in hs]
    V = 1e-13 * np.array([G[0] + G[1], G[1] + G[2]]) / G[0]
    net = flow.make_net(V, [(0, 1)], [hs[1]], [L], faces=[(0, flow.BOTTOM, hs[0], L), (1, flow.TOP, hs[2], L)])
    m, q_in, q_out, r = _steady(flow, paper_flow_params, net, bc)
    rho = flow.liquid_density(m, flow.P0 + dP)
    closed = rho * dP / sum(1.0 / g for g in G)
    assert abs(q_out / closed - 1) < 1e-6 and abs(-q_in / closed - 1) < 1e-6
    bal = r.mass_balance()["liquid"]
    assert abs(bal["relative_error"]) < 1e-10

    pairs = [(1.0e-6, 1.3e-6), (0.8e-6, 1.1e-6)]
    Gp = [[flow.conductance(h, L, 10.02e-4) for h in p] for p in pairs]
    Vp = 1e-13 * np.array([sum(g) for g in Gp]) / Gp[0][0]
    net = flow.make_net(
        Vp,
        faces=[
            (0, flow.BOTTOM, pairs[0][0], L),
            (0, flow.TOP, pairs[0][1], L),
            (1, flow.BOTTOM, pairs[1][0], L),
            (1, flow.TOP, pairs[1][1], L),
        ],
    )
    m, q_in, q_out, r = _steady(flow, paper_flow_params, net, bc)
    closed = rho * dP * sum(1.0 / (1.0 / a + 1.0 / b) for a, b in Gp)
    assert abs(q_out / closed - 1) < 1e-6 and abs(-q_in / closed - 1) < 1e-6


# ----------------------------------------------------------------------------- 4. conservation
def test_mass_conservation_real_network(paper_network_params, paper_flow_params, flow):
    from dempore_warp.network import network_from_packing
    from dempore_warp.specimen import generate_specimen

    net = network_from_packing(
        generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params()
    )
    m, d = flow.mixed_state(paper_flow_params, net)
    r = FlowRunner(m, d, capture=True, chunk=100)  # dt from stable_dt of the initial state
    for _ in range(4):
        r.advance(100)
        ml, mg, sat = d.vp_liquid_mass.numpy(), d.vp_gas_mass.numpy(), d.vp_saturation.numpy()
        assert np.all(ml >= 0) and np.all(mg >= 0)
        assert np.all((sat >= 0) & (sat <= 1)) and np.all(np.isfinite(d.vp_pressure.numpy()))
        bal = r.mass_balance()
        for ph in ("liquid", "gas"):
            assert abs(bal[ph]["relative_error"]) < 1e-10, bal
    assert bal["liquid"]["inflow"] > 0 and bal["gas"]["outflow"] > 0


# ----------------------------------------------------------------------------- 5. diffusion
def test_pressure_diffusion_chain_first_order(paper_flow_params, flow):
    n, h, L, V, dP = 8, 1e-6, 1e-4, 1e-13, 100.0
    net = flow.chain(n, h, L, V, faces=[(0, flow.BOTTOM, h, L)])
    pr = paper_flow_params(boundary={"bottom": (flow.P0 + dP, 1.0)})
    g = flow.conductance(h, L, pr.mu_l)
    tau = pr.c_l * V / g
    A = np.zeros((n, n))
    for i in range(n - 1):
        A[i, i] -= 1
        A[i + 1, i + 1] -= 1
        A[i, i + 1] += 1
        A[i + 1, i] += 1
    A[0, 0] -= 1  # face to the reservoir
    lam, vec = np.linalg.eigh(A / tau)
    times = np.array([2.0, 6.0, 20.0]) * tau

    def exact(t):  # q(t) = dP + exp(A t) (q0 - dP), q0 = 0
        return dP + vec @ (np.exp(lam * t) * (vec.T @ np.full(n, -dP)))

    errs = []
    for frac in (0.1, 0.05, 0.025):
        m, d = build_flow(net, pr)
        r = FlowRunner(m, d, dt=frac * tau, capture=True, chunk=40)
        e, t_done = 0.0, 0
        for t in times:
            k = int(round(t / r.dt)) - t_done
            r.advance(k)
            t_done += k
            e = max(e, np.abs(d.vp_pressure.numpy() - exact(t)).max() / dP)
        errs.append(e)
    assert errs[0] < 0.05
    assert 1.8 < errs[0] / errs[1] < 2.2 and 1.8 < errs[1] / errs[2] < 2.2, errs


# ----------------------------------------------------------------------------- 6. capillarity
def _capillary_chain(flow, paper_flow_params, pc_prefactor, n=6, steps=6000, every=20):
    """Dry chain (gas at P0) between a liquid reservoir (left, P0) and a gas one (right, P0).
    c_l = 1e-7 1/Pa keeps the liquid time step within reach; returns fill times per VP."""
    h, L, V = 1e-6, 1e-4, 1e-13
    net = flow.chain(n, h, L, V, faces=[(0, flow.LEFT, h, L), (n - 1, flow.RIGHT, h, L)])
    pr = paper_flow_params(
        boundary={"left": (flow.P0, 1.0), "right": (flow.P0, 0.0)},
        c_l=1e-7,
        initial_saturation=0.0,
        pc_prefactor=pc_prefactor,
    )
    m, d = build_flow(net, pr)
    r = FlowRunner(m, d, dt=0.5 * stable_dt(m, d, liquid=True), capture=True, chunk=every)
    t_fill = np.full(n, np.nan)
    filled_counts = []
    for _ in range(steps // every):
        r.advance(every)
        filled = d.vp_saturation.numpy() > 0.99
        k = int(filled.sum())
        assert np.all(filled[:k]) and not np.any(filled[k:]), filled  # filled from the inlet on
        filled_counts.append(k)
        t_fill[filled & np.isnan(t_fill)] = d.time
    return m, d, r, np.array(filled_counts), t_fill, V / (4 * 0.0728 / h * flow.conductance(h, L, 10.02e-4))


def test_capillary_imbibition_washburn(paper_flow_params, flow):
    m, d, r, counts, t_fill, tau = _capillary_chain(flow, paper_flow_params, 1.0)
    assert np.all(np.diff(counts) >= 0) and counts[-1] == m.n_pores, counts
    # discrete Washburn: VP k fills through k + 1 liquid channels in series under P_c, so it
    # takes t_k - t_(k-1) = tau (k + 1), tau = V / (P_c G), and t_k ~ tau k^2 / 2 (front^2 ~ t);
    # the gas back-pressure is small (start-up lag of the first VP aside)
    k = np.arange(1, m.n_pores)
    ratio = np.diff(t_fill) / (tau * (k + 1))
    assert np.all(np.abs(ratio - 1) < 0.1), (ratio, t_fill / tau)
    bal = r.mass_balance()
    assert bal["liquid"]["inflow"] > 0 and bal["gas"]["outflow"] > 0
    assert abs(bal["liquid"]["relative_error"]) < 1e-10 and abs(bal["gas"]["relative_error"]) < 1e-10
    # without capillarity nothing drives the liquid in (reservoir and gas both at P0)
    _, _, r0, counts0, _, _ = _capillary_chain(flow, paper_flow_params, 0.0, steps=400)
    assert counts0[-1] == 0
    assert r0.mass_balance()["liquid"]["inflow"] < 1e-9 * bal["liquid"]["inflow"]


def test_meniscus_entry_rule(paper_flow_params, flow):
    h, L, V = 1e-6, 1e-4, 1e-13
    pc = 4 * 0.0728 / h
    net = flow.make_net([V], faces=[(0, flow.BOTTOM, h, L)])
    # gas above the entry pressure of the liquid reservoir's meniscus, with a pinned band
    pr = paper_flow_params(
        boundary={"bottom": (flow.P0, 1.0)},
        initial_pressure=flow.P0 + 1.5 * pc,
        initial_saturation=0.0,
        gas_entry_factor=2.0,
        c_l=1e-7,
    )
    m, d = build_flow(net, pr)
    m0, g0 = d.vp_liquid_mass.numpy().copy(), d.vp_gas_mass.numpy().copy()
    r = FlowRunner(m, d, dt=1e-6)
    r.advance(50)
    assert np.array_equal(d.vp_liquid_mass.numpy(), m0) and np.array_equal(d.vp_gas_mass.numpy(), g0)
    # gas_entry_factor 1: the gas escapes into the reservoir while p - p_res > P_c; liquid may
    # enter only where the capillary drive p_res - p + P_c is positive, which this sealed VP
    # approaches (p -> p_res + P_c from above) but never reaches: no liquid ever enters
    pr.gas_entry_factor = 1.0
    m, d = build_flow(net, pr)
    r = FlowRunner(m, d, dt=0.2 * stable_dt(m, d))
    for _ in range(10):
        g_before = float(d.vp_gas_mass.numpy()[0])
        r.advance(40)
        q = float(d.vp_pressure.numpy()[0])
        assert q >= pc * (1 - 1e-12) and float(d.vp_liquid_mass.numpy()[0]) == 0.0
        assert float(d.vp_gas_mass.numpy()[0]) <= g_before
    assert abs(q / pc - 1) < 1e-3
    assert r.mass_balance()["gas"]["outflow"] > 0.0
    assert abs(r.mass_balance()["gas"]["relative_error"]) < 1e-12
