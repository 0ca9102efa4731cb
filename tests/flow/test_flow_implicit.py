"""Oracle tests of the implicit flow scheme (dempore_warp.flow.implicit, docs/numerics.md §2-3)."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from dempore_warp.flow import FlowRunner, ImplicitRunner, build_flow, stable_dt


@pytest.fixture(scope="module")
def small_net(paper_network_params):
    from dempore_warp.network import network_from_packing
    from dempore_warp.specimen import generate_specimen

    return network_from_packing(
        generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params()
    )


# ----------------------------------------------------------------------------- 1. Darcy
def _steady_implicit(flow, paper_flow_params, net, boundary, dt=1e-4, t_end=5e-4):
    m, d = build_flow(net, paper_flow_params(boundary=boundary, initial_pressure=flow.P0))
    r = ImplicitRunner(m, d, dt_max=dt)
    steps = r.advance(t_end)
    bl, _ = r.face_rates()
    side = m.face_side.numpy()
    return m, d, bl[side == flow.BOTTOM].sum(), bl[side == flow.TOP].sum(), r, steps


def test_darcy_series_and_parallel(paper_flow_params, flow):
    L = 1e-4
    net, bc, dP, rate = flow.series_case(L)
    m, d, q_in, q_out, r, steps = _steady_implicit(flow, paper_flow_params, net, bc)
    assert steps == 5  # dt = 4e3 x the pressure relaxation time c_l V / G
    rho = flow.liquid_density(m, flow.P0 + dP)
    closed = rho * rate
    assert abs(q_out / closed - 1) < 1e-6 and abs(-q_in / closed - 1) < 1e-6
    bal = r.mass_balance()
    flow.assert_sane(d, bal)
    assert stable_dt(m, d) < 1e-7

    pairs = [(1.0e-6, 1.3e-6), (0.8e-6, 1.1e-6)]
    Gp = [[flow.conductance(h, L, flow.MU_L) for h in p] for p in pairs]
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
    m, d, q_in, q_out, r, _ = _steady_implicit(flow, paper_flow_params, net, bc)
    closed = rho * dP * sum(1.0 / (1.0 / a + 1.0 / b) for a, b in Gp)
    assert abs(q_out / closed - 1) < 1e-6 and abs(-q_in / closed - 1) < 1e-6
    flow.assert_sane(d, r.mass_balance())


# ----------------------------------------------------------------------------- 2. real network


def test_steady_pressure_real_network(small_net, paper_flow_params, flow):
    net = small_net
    n = len(net.pore_volume)
    c = np.asarray(net.throat_conns).reshape(-1, 2)
    ncomp, lab = connected_components(
        sp.coo_matrix((np.ones(len(c)), (c[:, 0], c[:, 1])), shape=(n, n)), directed=False
    )
    bp, bs = np.asarray(net.boundary_pore), np.asarray(net.boundary_side)
    reached = set(lab[bp[(bs == flow.BOTTOM) | (bs == flow.TOP)]])
    assert all(k in reached for k in range(ncomp))  # every VP is tied to a reservoir
    bc = {"bottom": (4e6, 1.0), "top": (1e6, 1.0)}
    m, d = build_flow(net, paper_flow_params(boundary=bc))
    r = ImplicitRunner(m, d, dt_max=1e-3)
    r.advance(1e-2)
    q = d.vp_pressure.numpy()
    ref = flow.reference_steady(net, m, 4e6, 1e6, m.mu_l, weighted=True)
    assert np.abs(q - ref).max() / np.abs(ref).max() < 1e-8
    lap = flow.reference_steady(net, m, 4e6, 1e6, m.mu_l, weighted=False)  # incompressible: ~c_l dP
    assert np.abs(q - lap).max() / np.abs(lap).max() < 1e-3
    flow.assert_sane(d, r.mass_balance())


# ----------------------------------------------------------------------------- 3. diffusion
def test_pressure_diffusion_chain_stable_first_order(paper_flow_params, flow):
    n, h, L, V, dP = 8, 1e-6, 1e-4, 1e-13, 100.0
    net = flow.chain(n, h, L, V, faces=[(0, flow.BOTTOM, h, L)])
    pr = paper_flow_params(boundary={"bottom": (flow.P0 + dP, 1.0)})
    tau = pr.c_l * V / flow.conductance(h, L, pr.mu_l)
    A = np.zeros((n, n))
    for i in range(n - 1):
        A[i, i] -= 1
        A[i + 1, i + 1] -= 1
        A[i, i + 1] += 1
        A[i + 1, i] += 1
    A[0, 0] -= 1
    lam, vec = np.linalg.eigh(A / tau)

    def exact(t):
        return dP + vec @ (np.exp(lam * t) * (vec.T @ np.full(n, -dP)))

    # stability at 100 x the explicit bound: monotone, bounded, converging
    m, d = build_flow(net, pr)
    dt = 100 * stable_dt(m, d)
    r = ImplicitRunner(m, d, dt_max=dt)
    prev = d.vp_pressure.numpy().copy()
    for k in range(1, 11):
        r.advance(k * dt)
        q = d.vp_pressure.numpy()
        assert np.all(q >= prev - 1e-9) and np.all(q <= dP * (1 + 1e-9))
        prev = q.copy()
    assert np.abs(q - exact(10 * dt)).max() / dP < 0.01
    # first order in dt
    times = np.array([2.0, 6.0, 20.0]) * tau
    errs = []
    for frac in (0.2, 0.1, 0.05):
        m, d = build_flow(net, pr)
        r = ImplicitRunner(m, d, dt_max=frac * tau)
        e = 0.0
        for t in times:
            r.advance(t)
            e = max(e, np.abs(d.vp_pressure.numpy() - exact(t)).max() / dP)
        errs.append(e)
    assert errs[0] < 0.1
    assert 1.8 < errs[0] / errs[1] < 2.2 and 1.8 < errs[1] / errs[2] < 2.2, errs


# ----------------------------------------------------------------------------- 4. capillarity
def test_capillary_imbibition_implicit_vs_explicit(paper_flow_params, flow):
    """Dry chain, liquid reservoir 1.4e5 Pa on the left, gas at P0 on the right; c_l = 1e-7 keeps
    the explicit liquid step within reach. Absorbed liquid mass after a window, both schemes."""
    n, h, L, V = 6, 1e-6, 1e-4, 1e-13
    net = flow.chain(n, h, L, V, faces=[(0, flow.LEFT, h, L), (n - 1, flow.RIGHT, h, L)])
    pr = paper_flow_params(boundary={"left": (1.4e5, 1.0), "right": (flow.P0, 0.0)}, c_l=1e-7, initial_saturation=0.0)
    tau = V / (4 * 0.0728 / h * flow.conductance(h, L, flow.MU_L))
    t_end = 6.0 * tau  # front in the third VP
    m, d = build_flow(net, pr)
    r = FlowRunner(m, d, dt=0.5 * stable_dt(m, d, liquid=True), capture=True, chunk=200)
    r.advance(int(round(t_end / r.dt)))
    ex = r.mass_balance()["liquid"]
    absorbed_ex = ex["inflow"] - ex["outflow"]
    m2, d2 = build_flow(net, pr)
    ri = ImplicitRunner(m2, d2, dt_max=t_end / 20, ds_max=0.02, dt_init=1e-3 * tau)
    ri.advance(d.time)
    im = ri.mass_balance()
    absorbed_im = im["liquid"]["inflow"] - im["liquid"]["outflow"]
    assert absorbed_ex > 2 * V * m.rho0
    assert abs(absorbed_im / absorbed_ex - 1) < 0.02, (absorbed_im, absorbed_ex, ri.steps)
    flow.assert_sane(d2, im)
    assert ri.steps < r.d.step / 5  # bound by ds_max (3 VPs x 1 / 0.02), not by the liquid stiffness


# ----------------------------------------------------------------------------- 5. conservation
def test_mass_conservation_real_network(small_net, paper_flow_params, flow):
    net = small_net
    m, d = flow.mixed_state(paper_flow_params, net)
    r = ImplicitRunner(m, d, dt_max=1.0, ds_max=0.05, dt_init=1e-9)
    for t in (1e-4, 1e-3, 2e-3):  # short: see the regime-switch step collapse in the report
        r.advance(t)
        bal = r.mass_balance()
        flow.assert_sane(d, bal)
        assert bal["liquid"]["clipped"] <= 1e-14 * bal["liquid"]["stored"]
    assert bal["liquid"]["inflow"] > 0 and bal["gas"]["outflow"] > 0
    assert r.steps > 0


# ----------------------------------------------------------------------------- 6. frozen wet flags
def test_frozen_wet_vp_that_empties_stops_draining(paper_flow_params, flow):
    """A VP kept wet for the step (frozen flags) empties within it: the liquid between two wet
    VPs carries the donor's s, so its outflow vanishes at s = 0 and Newton converges (with a
    mobility of 1 it kept draining at s = 0: Newton stuck, StepFailed)."""
    from dempore_warp.flow.explicit import mass_balance
    from dempore_warp.flow.implicit import implicit_step

    m, d, wet = flow.drain_case(paper_flow_params)
    ml0 = d.vp_liquid_mass.numpy().copy()
    implicit_step(m, d, 1e-3, wet=wet)
    s = d.vp_saturation.numpy()
    assert s[1] < 0.05  # A emptied within the step (gas in, its liquid pushed into B)
    assert d.vp_liquid_mass.numpy()[1] < 0.05 * ml0[1]
    flow.assert_sane(d, mass_balance(m, d), tol=1e-12)


# ----------------------------------------------------------------------------- 7. flags that swap every step
def bubble_pair_case(flow, paper_flow_params):
    """W1 - X - Y - W2: two small VPs joined by a wide channel (entry pressure P_w), each tied by a
    narrow one (P_n > P_w) to a wet VP fed by liquid at P0 + 4e4 Pa. The narrow menisci compress
    the gas bubble of Y and push it across the wide channel into X, which drains within a step
    while Y fills: with the flags frozen for a step, X and Y swap flags every step (the
    aggregate's ping-pong pair, docs/numerics.md §2)."""
    from dempore_warp.flow.build import set_masses

    V = np.array([1e-12, 2e-13, 2e-13, 1e-12])
    hn, hw, L, qR = 1.4e-6, 4.6e-6, 1e-4, 4e4
    net = flow.make_net(
        V,
        [(0, 1), (1, 2), (2, 3)],
        [hn, hw, hn],
        [L, L, L],
        faces=[(0, flow.BOTTOM, 1e-5, L), (3, flow.BOTTOM, 1e-5, L)],
    )
    m, d = build_flow(net, paper_flow_params(boundary={"bottom": (flow.P0 + qR, 1.0)}))
    s = np.array([1.0, 1.0, 0.8, 1.0])
    pa = np.full(4, flow.P0 + qR)
    set_masses(m, d, s * V * flow.liquid_density(m, pa), (1 - s) * V * flow.gas_density(m, pa), guess=pa)
    return m, d


@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_warm_start_of_swapping_flags_keeps_the_solution(solver, paper_flow_params, flow):
    """Where a VP's flags are back to those of two steps back, Newton starts from that VP's
    state at the start of the last step: the same steps (flags, dt) and the same states to
    Newton's tolerance, in under half the Newton iterations (without it each step starts from
    the swapped state, ~1e5 Pa off)."""
    runs = {}
    for warm in (False, True):
        m, d = bubble_pair_case(flow, paper_flow_params)
        r = ImplicitRunner(m, d, dt_max=0.01, ds_max=0.2, linear_solver=solver, warm_start=warm)
        flags, states = [], []
        for _ in range(20):
            r.advance(d.time + 0.01)
            flags.append(r.wet.copy())
            states.append(np.concatenate([d.vp_pressure.numpy(), d.vp_saturation.numpy()]))
        flow.assert_sane(d, r.mass_balance(), tol=1e-12)
        runs[warm] = (np.array(flags), np.array(states), r.newton_iterations, r.steps)
    (f0, x0, it0, n0), (f1, x1, it1, n1) = runs[False], runs[True]
    assert np.all(f0[1:, 1:3] != f0[:-1, 1:3])  # X and Y swap flags every step
    assert np.array_equal(f0, f1) and n0 == n1 == 20
    assert np.allclose(x1[:, :4], x0[:, :4], rtol=1e-6, atol=1e-2)  # pressures (Pa)
    assert np.allclose(x1[:, 4:], x0[:, 4:], atol=1e-6)  # saturations
    assert it1 < 0.5 * it0, (it0, it1)


@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_warm_start_memory_restores(solver, paper_flow_params, flow):
    """A runner rebuilt from a checkpoint's state, flags and warm_history continues as the
    uninterrupted one (to round-off); without the history its Newton path differs (its first
    steps end elsewhere within Newton's tolerance)."""

    def run(m, d, r, t_end):
        states = []
        while d.time < t_end - 1e-12:
            r.advance(d.time + 0.01)
            states.append(np.concatenate([d.vp_pressure.numpy(), d.vp_saturation.numpy()]))
        return np.array(states)

    m, d = bubble_pair_case(flow, paper_flow_params)
    r = ImplicitRunner(m, d, dt_max=0.01, ds_max=0.2, linear_solver=solver)
    run(m, d, r, 0.1)
    names = ("vp_liquid_mass", "vp_gas_mass", "vp_pressure", "vp_saturation", "boundary_mass", "clipped_mass")
    saved = {k: getattr(d, k).numpy().copy() for k in names}
    saved_time, saved_step, wet, hist, dt, last_dt = d.time, d.step, r.wet.copy(), r.warm_history, r.dt, r.last_dt
    full = run(m, d, r, 0.2)
    for restore in (True, False):
        m2, d2 = bubble_pair_case(flow, paper_flow_params)
        for k in names:
            getattr(d2, k).assign(saved[k])
        d2.time, d2.step = saved_time, saved_step
        r2 = ImplicitRunner(m2, d2, dt_max=0.01, ds_max=0.2, linear_solver=solver)
        r2.dt, r2.wet = dt, wet
        if restore:
            r2.warm_history, r2.last_dt = hist, last_dt
        resumed = run(m2, d2, r2, 0.2)
        if restore:
            assert np.allclose(resumed, full, rtol=1e-12, atol=1e-9)
        else:
            assert not np.allclose(resumed, full, rtol=1e-12, atol=1e-9)


# ----------------------------------------------------------------------------- 8. the linear predictor
@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_linear_predictor_keeps_the_solution_in_fewer_newton_iterations(
    solver, paper_network_params, paper_flow_params, flow
):
    """Saturated pressure diffusion on a 2,000-VP grid (bench/flow.py's problem, dt = 1000 x
    the explicit bound): Newton started from the pressure extrapolated in time ends at the same
    pressures to Newton's tolerance (1e-7 x 4.1 MPa ~ 0.4 Pa), conserves mass to round-off, and
    takes fewer Newton iterations over 15 steps."""
    from dempore_warp.network import grid_network

    net = grid_network(2000, paper_network_params())
    runs = {}
    for pred in ("none", "linear"):
        m, d = build_flow(net, paper_flow_params(boundary={"bottom": (4e6, 1.0), "top": (1e6, 1.0)}))
        dt = 1000.0 * stable_dt(m, d, safety=0.5)
        r = ImplicitRunner(m, d, dt_max=dt, dt_init=dt, linear_solver=solver, predictor=pred)
        assert r.predictor == pred
        ps = []
        for _ in range(15):
            r.advance(d.time + dt)
            ps.append(d.vp_pressure.numpy().astype(np.float64))
        flow.assert_sane(d, r.mass_balance(), tol=1e-12)
        runs[pred] = (np.array(ps), r.newton_iterations, r.steps)
        assert (r.system.predicted_starts >= 10) if pred == "linear" else r.system.predicted_starts == 0
    (p0, it0, n0), (p1, it1, n1) = runs["none"], runs["linear"]
    assert n0 == n1 == 15
    assert np.abs(p1 - p0).max() < 1.0, np.abs(p1 - p0).max()
    assert it1 <= 0.85 * it0, (it0, it1)


def test_linear_predictor_memory_restores(paper_network_params, paper_flow_params):
    """A runner rebuilt after 6 steps from the state, flags, warm_history and last_dt (what a
    checkpoint keeps) continues as the uninterrupted one, bitwise; without last_dt its next
    step starts unpredicted and ends elsewhere (within Newton's tolerance)."""
    from dempore_warp.network import grid_network

    net = grid_network(600, paper_network_params())
    names = ("vp_liquid_mass", "vp_gas_mass", "vp_pressure", "vp_saturation", "boundary_mass", "clipped_mass")

    def make():
        m, d = build_flow(net, paper_flow_params(boundary={"bottom": (4e6, 1.0), "top": (1e6, 1.0)}))
        dt = 1000.0 * stable_dt(m, d, safety=0.5)
        return m, d, dt, ImplicitRunner(m, d, dt_max=dt, dt_init=dt, predictor="linear")

    def run(d, r, dt, k):
        out = []
        for _ in range(k):
            r.advance(d.time + dt)
            out.append(d.vp_pressure.numpy().copy())
        return np.array(out)

    m, d, dt, r = make()
    run(d, r, dt, 6)
    saved = {k: getattr(d, k).numpy().copy() for k in names}
    keep = (d.time, d.step, r.wet.copy(), r.warm_history, r.dt, r.last_dt)
    full = run(d, r, dt, 4)
    for restore_dt in (True, False):
        m2, d2, dt2, r2 = make()
        for k in names:
            getattr(d2, k).assign(saved[k])
        d2.time, d2.step, r2.wet, r2.warm_history, r2.dt = keep[:5]
        if restore_dt:
            r2.last_dt = keep[5]
        resumed = run(d2, r2, dt2, 4)
        assert np.array_equal(resumed, full) == restore_dt


@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_linear_predictor_extrapolates_where_the_flags_held(solver, monkeypatch, paper_flow_params, flow):
    """Newton's two candidate starts, as each step forms them, against numpy: the state with
    the warm start (where the flags are back to two steps back: q, s at the last step's start),
    and the predicted one, that plus dt / dt_last x (q - q at the last step's start) where the
    VP's flag held over that step (the bubble pair: its flags swap every step, its wet VPs hold
    theirs; steps of 4 and 10 ms in turn). (Here the state is always the better start: the
    bubble's modes relax within a step.)"""
    from dempore_warp.flow import implicit, newton_device

    m, d = bubble_pair_case(flow, paper_flow_params)
    r = ImplicitRunner(m, d, dt_max=0.01, ds_max=0.2, linear_solver=solver, predictor="linear")
    seen = []  # (expected base, expected prediction or None, base, prediction or None)

    def expected(dt):
        q = d.vp_pressure.numpy().astype(np.float64)
        h = r.warm_history
        if h is None:
            return q, None
        older, last, q_last, _ = h
        wet, base = r.wet, q.copy()
        if older is not None:
            back = (older == wet) & (last != wet)
            base[back] = q_last[back]
        if r.last_dt is None:
            return base, None
        held = last == wet
        pred = base.copy()
        pred[held] += min(dt / r.last_dt, implicit.PREDICT_MAX) * (q - q_last)[held]
        return base, pred

    if solver == "direct":
        real = implicit.implicit_step

        def spy(m_, d_, dt, *a, guess=None, predicted=None, **k):
            q = guess[0] if guess is not None else d_.vp_pressure.numpy().astype(np.float64)
            seen.append((*expected(dt), np.array(q), None if predicted is None else np.array(predicted[0])))
            return real(m_, d_, dt, *a, guess=guess, predicted=predicted, **k)

        monkeypatch.setattr(implicit, "implicit_step", spy)
    else:
        real = newton_device.device_implicit_step  # DeviceSteps.take calls it by newton_device's name

        def spy(m_, d_, dt, ws, *a, predict=None, **k):
            exp = expected(dt)
            qs = []
            ev = ws.evaluate

            def evaluate(q, *b, **kk):
                qs.append(q.numpy().copy())
                return ev(q, *b, **kk)

            ws.evaluate = evaluate
            try:
                return real(m_, d_, dt, ws, *a, predict=predict, **k)
            finally:
                del ws.evaluate
                seen.append((*exp, qs[0], qs[1] if predict is not None else None))

        monkeypatch.setattr(newton_device, "device_implicit_step", spy)
    for k in range(8):
        r.advance(d.time + (0.01 if k % 2 else 0.004))  # dt / dt_last: 2.5, 0.4, ...
    assert len(seen) >= 8 and sum(p is not None for _, p, _, _ in seen) >= 6
    for eb, ep, base, pred in seen:
        assert np.allclose(base, eb, rtol=1e-12, atol=1e-6)
        assert (pred is None) == (ep is None)
        if pred is not None:
            assert np.allclose(pred, ep, rtol=1e-12, atol=1e-6)
    assert max(np.abs(ep - eb).max() for eb, ep, _, _ in seen if ep is not None) > 1.0  # Pa: it moved
