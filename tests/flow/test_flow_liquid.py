"""Oracle tests of the liquid-rows solve of the device Newton (newton_device.LiquidSolve,
``flow.liquid_solve``): where the network holds no gas, J's gas rows decouple (ds = 0 exactly)
and the liquid rows' q block alone gives dq. References: SciPy's sparse LU of that block of the
2 x 2 J, the 2 x 2 solve itself, P^T A P of the scalar hierarchy by SciPy, and the host-LU
runner over several steps; the switch is off wherever gas is present or can enter."""

import numpy as np
import pytest
import scipy.sparse as sp
import warp.sparse as wsp
from scipy.sparse.linalg import spsolve

from dempore_warp.flow import ImplicitRunner, build_flow, stable_dt
from dempore_warp.flow.build import set_masses
from dempore_warp.flow.newton_device import CURRENT, DeviceSystem
from dempore_warp.network import grid_network


@pytest.fixture(scope="module")
def grid(paper_network_params):
    return grid_network(2000, paper_network_params())


def _evaluated(flow, m, d, dt, **kw):
    ws = DeviceSystem(m, **kw)
    ws.load(d, dt)
    ws.evaluate(ws.q, ws.s, flow.wet(m, d), jacobian=True, into=CURRENT)
    return ws


def _csr2(flow, ws):
    """The 2 x 2 J (its triplet blocks summed) as SciPy CSR of scalars."""
    wsp.bsr_set_from_mapped_values(ws.A, ws.tmap, ws.blocks)
    return flow.csr(ws.A)


def test_eos_gives_a_gas_free_vp_exactly_full(paper_network_params, paper_flow_params, flow):
    """s = 1 exactly where a VP holds liquid and no gas (the liquid fills it); below 1 with gas."""
    m, d = build_flow(grid_network(300, paper_network_params()), paper_flow_params(boundary=flow.SATURATED))
    assert np.all(d.vp_saturation.numpy() == 1.0) and np.all(d.vp_gas_mass.numpy() == 0.0)
    V = d.vp_volume.numpy().astype(np.float64)
    p = flow.P0 + np.linspace(-5e4, 3e6, m.n_pores)  # compressed and stretched liquid
    mg = np.zeros(m.n_pores)
    mg[::7] = 1e-3 * V[::7] * flow.gas_density(m, p[::7])
    set_masses(m, d, V * flow.liquid_density(m, p), mg, guess=p)
    s = d.vp_saturation.numpy()
    assert np.all(s[mg == 0] == 1.0) and np.all(s[mg > 0] < 1.0)


@pytest.mark.parametrize("pc", ["amg", "jacobi"])
def test_liquid_rows_give_the_two_phase_update(grid, pc, paper_flow_params, flow):
    m, d = build_flow(grid, paper_flow_params(boundary=flow.SATURATED))
    dt = 1000.0 * stable_dt(m, d, safety=0.5)
    tol = 1e-7 * m.p0
    liq, two = (
        _evaluated(flow, m, d, dt, preconditioner=pc),
        _evaluated(flow, m, d, dt, preconditioner=pc, liquid_solve=False),
    )
    assert liq.gas_free[0] and two.gas_free[0]
    liq.solve(tol)
    two.solve(tol)
    assert (liq.liquid_solves, two.liquid_solves) == (1, 0) and liq.fallbacks == two.fallbacks == 0
    dx1, dx2 = liq.dx.numpy(), two.dx.numpy()
    # the gas rows decouple: ds = 0 (exactly on the liquid rows; the 2 x 2 AMG's dense coarse
    # inverse mixes in round-off, ~1e-27)
    assert np.all(dx1[:, 1] == 0.0) and np.abs(dx2[:, 1]).max() <= 1e-20
    J = _csr2(flow, two)
    rhs = two.rhs.numpy()
    assert np.all(rhs[:, 1] == 0.0)
    assert abs(J[1::2, 0::2]).max() == 0.0  # gas rows: nothing on q
    ref = spsolve(J[0::2, 0::2].tocsc(), rhs[:, 0])  # the liquid rows' q block alone
    scale = np.abs(ref).max()
    assert scale > 0
    assert np.abs(dx1[:, 0] - ref).max() <= 1e-5 * scale
    assert np.abs(dx2[:, 0] - ref).max() <= 1e-5 * scale
    # BiCGSTAB cut to one iteration: the liquid rows by the host LU
    stalled = _evaluated(flow, m, d, dt, preconditioner=pc, linear_maxiter=1)
    stalled.solve(tol)
    assert stalled.liquid_solves == stalled.fallbacks == 1
    dx3 = stalled.dx.numpy()
    assert np.all(dx3[:, 1] == 0.0) and np.abs(dx3[:, 0] - ref).max() <= 1e-9 * scale


def test_scalar_hierarchy_is_pt_a_p(grid, paper_flow_params, flow):
    m, d = build_flow(grid, paper_flow_params(boundary=flow.SATURATED))
    ws = _evaluated(flow, m, d, 1e-6, preconditioner="amg", amg_precision="float64")
    ws.solve(1e-7 * m.p0)
    amg = ws.liquid.amg
    assert amg.bs == 1 and amg.labels is ws.amg.labels and len(amg.levels) >= 3

    def csr(lev):
        off = lev.offsets.numpy()[: lev.n + 1]
        return sp.csr_matrix((lev.values.numpy()[: off[-1]], lev.columns.numpy()[: off[-1]], off), shape=(lev.n, lev.n))

    J = _csr2(flow, ws)[0::2, 0::2]
    S = sp.diags(1.0 / ws.jscl.numpy())
    assert abs(csr(amg.levels[0]) - S @ J).max() <= 1e-12 * abs(S @ J).max()
    for lev, nxt, label in zip(amg.levels, amg.levels[1:], amg.labels):
        P = sp.csr_matrix((np.ones(lev.n), (np.arange(lev.n), label)), shape=(lev.n, nxt.n))
        ref = (P.T @ csr(lev) @ P).toarray()
        assert np.abs(csr(nxt).toarray() - ref).max() <= 1e-12 * np.abs(ref).max()
        np.testing.assert_allclose(nxt.inv.numpy(), 1.0 / np.diag(ref), rtol=1e-12)


def test_gas_turns_the_liquid_solve_off(grid, paper_flow_params, flow):
    # a two-phase state
    m, d = flow.mixed_state(paper_flow_params, grid)
    ws = _evaluated(flow, m, d, 1e-8)
    assert not ws.gas_free[0]
    ws.solve(1e-7 * m.p0)
    assert ws.liquid_solves == 0 and ws.liquid is None
    # saturated, but one open face supplies gas
    bc = {"bottom": (4e6, 1.0), "top": (1e6, 0.0)}
    m, d = build_flow(grid, paper_flow_params(boundary=bc))
    assert not _evaluated(flow, m, d, 1e-8).gas_free[0]
    # saturated, liquid faces, one VP a hair below full
    m, d = build_flow(grid, paper_flow_params(boundary=flow.SATURATED))
    assert _evaluated(flow, m, d, 1e-8).gas_free[0]
    s = d.vp_saturation.numpy()
    s[5] = 1.0 - 1e-12
    d.vp_saturation.assign(s)
    assert not _evaluated(flow, m, d, 1e-8).gas_free[0]


def test_liquid_runner_follows_the_host_lu(paper_network_params, paper_flow_params, flow):
    """Saturated pressure diffusion at 1000 x the explicit bound (bench/flow.py's problem):
    the liquid rows' runner takes the same steps as the 2 x 2 one and as the host LU, to the
    Newton tolerance, and conserves mass to round-off."""
    net = grid_network(1500, paper_network_params())
    runs = {}
    for name, kw in (
        ("direct", dict(linear_solver="direct")),
        ("two", dict(linear_solver="iterative", liquid_solve=False)),
        ("liquid", dict(linear_solver="iterative")),
    ):
        m, d = build_flow(net, paper_flow_params(boundary=flow.SATURATED))
        dt = 1000.0 * stable_dt(m, d, safety=0.5)
        r = ImplicitRunner(m, d, dt_max=dt, dt_init=dt, predictor="linear", **kw)
        r.advance(8 * dt)
        bal = r.mass_balance()
        runs[name] = (r.steps, d.vp_pressure.numpy().copy(), r.system)
        assert abs(bal["liquid"]["relative_error"]) <= 1e-12, bal
    assert runs["liquid"][2].liquid_solves == runs["liquid"][2].linear_solves > 0
    assert runs["two"][2].liquid_solves == 0
    p_ref = runs["direct"][1]
    for name in ("two", "liquid"):
        assert runs[name][0] == runs["direct"][0] == 8
        assert np.abs(runs[name][1] - p_ref).max() <= 1e-6 * np.abs(p_ref).max(), name


def test_liquid_solve_key_reaches_the_runner(paper_network_params, paper_flow_params, flow):
    """flow.liquid_solve from the config to the device Newton (SchemeRunner, as the cases build it)."""
    from pathlib import Path

    from dempore_warp.config import ConfigError, load_config
    from dempore_warp.experiments.flowcase import SchemeRunner

    base = Path(__file__).resolve().parents[2] / "configs" / "permeability_p05.yaml"
    net = grid_network(300, paper_network_params())
    for value, expect in (("true", True), ("false", False)):
        cfg = load_config(base, ["flow.linear_solver=iterative", f"flow.liquid_solve={value}"])
        m, d = build_flow(net, paper_flow_params(boundary=flow.SATURATED))
        runner = SchemeRunner(cfg, m, d)
        assert runner.r.system.liquid_solve is expect
        runner.r.advance(1e-6)
        assert (runner.r.system.liquid_solves > 0) is expect
    with pytest.raises(ConfigError, match="liquid_solve"):
        load_config(base, ["flow.liquid_solve=sometimes"])


def test_host_lu_on_the_liquid_rows(grid, paper_flow_params, flow):
    """The host Newton's LU of the liquid rows' q block where no gas is present: the step of the
    2n x 2n LU; not taken on a two-phase state."""
    from dempore_warp.flow.implicit import ImplicitSystem, implicit_step

    states = {}
    for liquid in (True, False):
        m, d = build_flow(grid, paper_flow_params(boundary=flow.SATURATED))
        dt = 1000.0 * stable_dt(m, d, safety=0.5)
        ws = ImplicitSystem(m)
        implicit_step(m, d, dt, ws, liquid_solve=liquid)
        assert (ws.liquid_solves > 0) is liquid and ws.newton_iterations >= 1
        states[liquid] = [getattr(d, k).numpy().copy() for k in ("vp_liquid_mass", "vp_pressure", "vp_saturation")]
    for a, b in zip(states[True], states[False]):
        assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(b))
    m, d = flow.mixed_state(paper_flow_params, grid)
    ws = ImplicitSystem(m)
    implicit_step(m, d, 1e-8, ws)
    assert ws.liquid_solves == 0 and ws.newton_iterations >= 1
