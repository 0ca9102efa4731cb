"""Oracle tests of the device Newton (flow/newton_device.py, ``flow.linear_solver: iterative``):
the host Newton with sparse LU (implicit.py) is its independent reference; its Jacobian is
checked against finite differences of its own residual; Darcy and the steady pressure against
closed forms / a SciPy Laplacian; conservation with rejected steps (device undo)."""

from pathlib import Path

import numpy as np
import pytest
import warp.sparse as wsp

from dempore_warp.config import ConfigError, load_config
from dempore_warp.flow import ImplicitRunner, build_flow
from dempore_warp.flow.implicit import StepFailed, implicit_step
from dempore_warp.flow.newton_device import CURRENT, DeviceSystem, device_implicit_step


@pytest.fixture(scope="module")
def small_net(paper_network_params):
    from dempore_warp.network import network_from_packing
    from dempore_warp.specimen import generate_specimen

    return network_from_packing(
        generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params()
    )


def _wet(m, d):
    import warp as wp

    return wp.array((d.vp_saturation.numpy() >= m.s_wet).astype(np.int32), dtype=wp.int32, device=m.device)


def test_device_step_matches_host_step(small_net, paper_flow_params, flow):
    for dt in (1e-9, 1e-8):
        m1, d1 = flow.mixed_state(paper_flow_params, small_net)
        m2, d2 = flow.mixed_state(paper_flow_params, small_net)
        implicit_step(m1, d1, dt)
        ws = DeviceSystem(m2)
        device_implicit_step(m2, d2, dt, ws, _wet(m2, d2))
        assert ws.linear_solves >= 2  # Newton iterated
        for name in ("vp_liquid_mass", "vp_gas_mass", "vp_pressure", "vp_saturation"):
            a, b = getattr(d1, name).numpy(), getattr(d2, name).numpy()
            assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), name
        np.testing.assert_allclose(d2.boundary_mass.numpy(), d1.boundary_mass.numpy(), rtol=1e-8, atol=1e-30)
    # BiCGSTAB cut to one iteration: the Newton iterations it cannot solve fall back to the host LU
    # of J (all but the last, whose right-hand side is near round-off: one iteration may meet it)
    m3, d3 = flow.mixed_state(paper_flow_params, small_net)
    ws = DeviceSystem(m3, linear_maxiter=1)
    device_implicit_step(m3, d3, 1e-8, ws, _wet(m3, d3))
    assert ws.fallbacks >= max(2, ws.linear_solves - 1)
    p1, p3 = d1.vp_pressure.numpy(), d3.vp_pressure.numpy()
    assert np.max(np.abs(p1 - p3)) <= 1e-8 * np.max(np.abs(p1))
    # a step the host Newton cannot take in 4 iterations is refused by the device one too (state untouched)
    m1, d1 = flow.mixed_state(paper_flow_params, small_net)
    with pytest.raises(StepFailed):
        implicit_step(m1, d1, 1e-6, max_newton=4)
    m2, d2 = flow.mixed_state(paper_flow_params, small_net)
    ml = d2.vp_liquid_mass.numpy().copy()
    with pytest.raises(StepFailed):
        device_implicit_step(m2, d2, 1e-6, DeviceSystem(m2), _wet(m2, d2), max_newton=4)
    assert np.array_equal(d2.vp_liquid_mass.numpy(), ml) and d2.step == 0


def _device_loop(ws):
    """Switch a DeviceSystem to its device loop (BiCGSTAB's test on the device, the solve one
    captured graph) on the CPU too: there every one of linear_maxiter iterations is launched
    (no-ops once converged), which exercises the capture, the replay and the self-check."""
    ws.device_loop = True
    ws.solver = ws._make_solver()
    return ws


def test_device_loop_replays_one_captured_solve(small_net, paper_flow_params, flow):
    m1, d1 = flow.mixed_state(paper_flow_params, small_net)
    implicit_step(m1, d1, 1e-8)
    ref = {k: getattr(d1, k).numpy() for k in ("vp_pressure", "vp_saturation", "vp_liquid_mass")}
    m2, d2 = flow.mixed_state(paper_flow_params, small_net)
    ws = _device_loop(DeviceSystem(m2, linear_maxiter=100))
    device_implicit_step(m2, d2, 1e-8, ws, _wet(m2, d2))
    assert ws.linear_solves >= 3 and ws.device_loop and ws.solver.graph is not None  # checked, kept, replayed
    for k, a in ref.items():
        assert np.max(np.abs(getattr(d2, k).numpy() - a)) <= 1e-8 * np.max(np.abs(a)), k
    # a solve that cannot be captured (or whose graph disagrees) falls back to the host loop
    m3, d3 = flow.mixed_state(paper_flow_params, small_net)
    ws = _device_loop(DeviceSystem(m3, linear_maxiter=100))
    own, calls = ws.solver.solve, []

    def flaky():
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("no capture")
        return own()

    ws.solver.solve = flaky
    device_implicit_step(m3, d3, 1e-8, ws, _wet(m3, d3))
    assert not ws.device_loop and not ws.solver.device_loop and ws.solver.graph is None and len(calls) == 2
    for k, a in ref.items():
        assert np.max(np.abs(getattr(d3, k).numpy() - a)) <= 1e-8 * np.max(np.abs(a)), k


def test_a_newton_iteration_reads_back_once(small_net, monkeypatch, paper_flow_params, flow):
    """With the solve one captured graph, the host waits once per residual evaluation and no
    more: a Newton iteration's solve report and dx's finite flag come back with its first
    trial's norms, in one read-back."""
    import warp as wp

    m, d = flow.mixed_state(paper_flow_params, small_net)
    ws = _device_loop(DeviceSystem(m, linear_maxiter=100))
    wet = _wet(m, d)
    for _ in range(2):  # the first solves load the kernels, capture the graph and check it
        device_implicit_step(m, d, 1e-8, ws, wet)
    evaluations, reads = [], []
    evaluate, numpy = ws.evaluate, wp.array.numpy

    def counted_evaluate(*args, **kw):
        evaluations.append(1)
        return evaluate(*args, **kw)

    def counted_numpy(self):
        reads.append(self.shape)
        return numpy(self)

    monkeypatch.setattr(ws, "evaluate", counted_evaluate)
    monkeypatch.setattr(wp.array, "numpy", counted_numpy)
    solves = ws.linear_solves
    device_implicit_step(m, d, 1e-8, ws, wet)
    monkeypatch.undo()
    assert ws.linear_solves - solves >= 2 and ws.fallbacks == 0  # Newton iterated, BiCGSTAB converged
    assert len(reads) == len(evaluations), reads
    # a right-hand side that is not finite: BiCGSTAB does not converge, nor does the host LU give a
    # finite dx; the step stops with the reason
    m, d = flow.mixed_state(paper_flow_params, small_net)
    ws = DeviceSystem(m, linear_maxiter=5)
    ws.load(d, 1e-8)
    ws.evaluate(ws.q, ws.s, wet, jacobian=True, into=CURRENT)
    rhs = ws.rhs.numpy()
    rhs[3, 0] = np.nan
    ws.rhs.assign(rhs)
    with pytest.raises(StepFailed, match="non-finite update"):
        ws.solve(1e-7 * m.p0)
    assert ws.fallbacks == 1


@pytest.mark.parametrize("all_wet", [False, True])
def test_device_jacobian_is_the_residual_derivative(small_net, all_wet, paper_flow_params, flow):
    """Each column of the assembled J (rows over C) against central differences of the residual;
    with ``all_wet`` every VP is flagged wet (frozen flags), so the liquid between two wet VPs
    of s in (0, 1) is checked in s too."""
    import warp as wp

    m, d = flow.mixed_state(paper_flow_params, small_net, seed=3)
    ws = DeviceSystem(m)
    wet = wp.array(np.ones(m.n_pores, np.int32), dtype=wp.int32) if all_wet else _wet(m, d)
    ws.load(d, 1e-8)
    ws.evaluate(ws.q, ws.s, wet, jacobian=True, into=CURRENT)
    wsp.bsr_set_from_mapped_values(ws.A, ws.tmap, ws.blocks)
    n = ws.n
    off, col, val = ws.A.offsets.numpy(), ws.A.columns.numpy(), ws.A.values.numpy()
    J = np.zeros((2 * n, 2 * n))
    for r in range(n):
        for k in range(off[r], off[r + 1]):
            J[2 * r : 2 * r + 2, 2 * col[k] : 2 * col[k] + 2] += val[k]
    C = ws.c_now.numpy().copy()
    q0, s0 = ws.q.numpy().copy(), ws.s.numpy().copy()

    def residual(q, s):  # R / C at the base point's C (J's rows are over that C)
        ws.q.assign(q)
        ws.s.assign(s)
        ws.evaluate(ws.q, ws.s, wet, jacobian=False, into=CURRENT)
        return -(ws.rhs.numpy() * (ws.c_now.numpy() / C)[:, None]).ravel()

    sat = s0 * 1.0
    checked = 0
    for k in range(0, n, 7):
        hq = 1.0  # Pa: R / C of a wet VP carries ~1e-6 Pa of round-off
        dq = np.zeros(n)
        dq[k] = hq
        fd = (residual(q0 + dq, s0) - residual(q0 - dq, s0)) / (2 * hq)
        assert np.max(np.abs(fd - J[:, 2 * k])) <= 1e-5 * np.max(np.abs(J[:, 2 * k])), k
        if 1e-3 < sat[k] < 1 - 1e-3:
            ds = np.zeros(n)
            ds[k] = 1e-7
            fd = (residual(q0, s0 + ds) - residual(q0, s0 - ds)) / 2e-7
            assert np.max(np.abs(fd - J[:, 2 * k + 1])) <= 1e-4 * np.max(np.abs(J[:, 2 * k + 1])), k
            checked += 1
    assert checked >= 3


def test_iterative_runner_darcy_series(paper_flow_params, flow):
    net, bc, dP, rate = flow.series_case()
    m, d = build_flow(net, paper_flow_params(boundary=bc, initial_pressure=flow.P0))
    r = ImplicitRunner(m, d, dt_max=1e-4, linear_solver="iterative")
    assert r.advance(5e-4) == 5
    bl, _ = r.face_rates()
    side = m.face_side.numpy()
    closed = flow.liquid_density(m, flow.P0 + dP) * rate
    assert (
        abs(bl[side == flow.TOP].sum() / closed - 1) < 1e-6 and abs(-bl[side == flow.BOTTOM].sum() / closed - 1) < 1e-6
    )
    flow.assert_sane(d, r.mass_balance())


def test_iterative_runner_steady_pressure(small_net, paper_flow_params, flow):
    m, d = build_flow(small_net, paper_flow_params(boundary={"bottom": (4e6, 1.0), "top": (1e6, 1.0)}))
    r = ImplicitRunner(m, d, dt_max=1e-3, linear_solver="iterative")
    r.advance(1e-2)
    ref = flow.reference_steady(small_net, m, 4e6, 1e6, m.mu_l, weighted=True)
    assert np.abs(d.vp_pressure.numpy() - ref).max() / np.abs(ref).max() < 1e-7
    flow.assert_sane(d, r.mass_balance())


def test_iterative_runner_conserves_and_follows_direct(small_net, paper_flow_params, flow):
    """Imbibition from a random state, with a failed Newton (dt_init too large for 4 Newton
    iterations) retried: conserved to round-off, the same steps and state as the direct runner."""
    runs = {}
    for solver in ("direct", "iterative"):
        m, d = flow.mixed_state(paper_flow_params, small_net)
        r = ImplicitRunner(m, d, dt_max=1.0, ds_max=0.05, dt_init=1e-6, linear_solver=solver, max_newton=4)
        r.advance(2e-4)
        flow.assert_sane(d, r.mass_balance())
        runs[solver] = (r.steps, r.retries, d.vp_saturation.numpy(), r.wet.copy())
    (n1, k1, s1, w1), (n2, k2, s2, w2) = runs["direct"], runs["iterative"]
    assert k1 > 0 and (n1, k1) == (n2, k2)
    assert np.max(np.abs(s1 - s2)) < 1e-6 and np.array_equal(w1, w2)


def test_iterative_runner_undoes_a_rejected_step(small_net, paper_flow_params, flow):
    m, d = flow.mixed_state(paper_flow_params, small_net)
    _, ds0 = ImplicitRunner(m, d, dt_max=1.0, ds_max=1.0).step(1e-8)  # the change of this step (direct)
    m, d = flow.mixed_state(paper_flow_params, small_net)
    r = ImplicitRunner(m, d, dt_max=1.0, ds_max=0.5 * ds0, linear_solver="iterative")
    arrays = (d.vp_liquid_mass, d.vp_gas_mass, d.vp_pressure, d.vp_saturation, d.boundary_mass, d.clipped_mass)
    before = [a.numpy().copy() for a in arrays]
    ok, ds = r.step(1e-8)
    assert not ok and abs(ds / ds0 - 1) < 1e-6 and "saturation change" in r.last_failure
    assert all(np.array_equal(a.numpy(), b) for a, b in zip(arrays, before)) and d.step == 0 and d.time == 0.0
    ok, ds = r.step(1e-12)
    assert ok and 0.0 < ds <= 0.5 * ds0 and d.step == 1


def test_auto_linear_solver():
    from types import SimpleNamespace

    from dempore_warp.flow.implicit import AUTO_ITERATIVE_MIN_VPS, pick_linear_solver

    big, small = AUTO_ITERATIVE_MIN_VPS, AUTO_ITERATIVE_MIN_VPS - 1
    assert pick_linear_solver("auto", SimpleNamespace(device="cuda:0", n_pores=big)) == "iterative"
    assert pick_linear_solver("auto", SimpleNamespace(device="cuda:0", n_pores=small)) == "direct"
    assert pick_linear_solver("auto", SimpleNamespace(device="cpu", n_pores=big)) == "iterative"
    assert pick_linear_solver("auto", SimpleNamespace(device="cpu", n_pores=small)) == "direct"
    assert pick_linear_solver("iterative", SimpleNamespace(device="cpu", n_pores=2)) == "iterative"


def test_linear_solver_without_warps_cpu_device(monkeypatch):
    """A Warp build without its CPU device (no LLVM JIT) cannot run the host Newton's law kernels:
    auto takes the device Newton on a small network too, and direct is refused naming its key."""
    from types import SimpleNamespace

    from dempore_warp.flow import implicit

    monkeypatch.setattr(implicit.wp, "is_cpu_available", lambda: False)
    small = SimpleNamespace(device="cuda:0", n_pores=870)
    assert implicit.pick_linear_solver("auto", small) == "iterative"
    assert implicit.pick_linear_solver("iterative", small) == "iterative"
    with pytest.raises(RuntimeError, match="flow.linear_solver"):
        implicit.pick_linear_solver("direct", small)


def test_linear_solver_key(paper_flow_params, flow):
    with pytest.raises(ConfigError, match="linear_solver"):
        load_config(
            Path(__file__).resolve().parents[2] / "configs" / "sorptivity_mortar.yaml",
            overrides=["flow.linear_solver=lu"],
        )
    with pytest.raises(ValueError, match="linear_solver"):
        m, d = build_flow(flow.make_net(np.full(2, 1e-13)), paper_flow_params())
        ImplicitRunner(m, d, dt_max=1.0, linear_solver="lu")


def test_device_frozen_wet_vp_that_empties(paper_flow_params, flow):
    """The drain case of test_flow_implicit (a wet-flagged VP emptied within the step) on the
    device Newton: converges, and gives the host Newton's step."""
    import warp as wp

    m1, d1, wet = flow.drain_case(paper_flow_params)
    implicit_step(m1, d1, 1e-3, wet=wet)
    m2, d2, _ = flow.drain_case(paper_flow_params)
    device_implicit_step(m2, d2, 1e-3, DeviceSystem(m2), wp.array(wet.astype(np.int32), dtype=wp.int32))
    for name in ("vp_liquid_mass", "vp_gas_mass", "vp_saturation"):
        a, b = getattr(d1, name).numpy(), getattr(d2, name).numpy()
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), name
    assert d2.vp_saturation.numpy()[1] < 0.05
