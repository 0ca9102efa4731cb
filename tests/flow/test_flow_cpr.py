"""Oracle tests of the CPR preconditioner (flow/cpr.py) of the device Newton: the decoupled
pressure matrix against its definition built in NumPy from J's blocks, and CPR-preconditioned
BiCGSTAB on a two-phase state with a wetting front against SciPy's sparse LU of the same J, the
apply replayed from a captured graph, and a whole Newton step against the block-Jacobi one."""

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp
from scipy.sparse.linalg import spsolve

from dempore_warp.flow import build_flow
from dempore_warp.flow.build import set_masses
from dempore_warp.flow.newton_device import DeviceSystem, device_implicit_step
from dempore_warp.network import grid_network


def front_state(net, paper_flow_params, flow):
    """A wetting front rising from the bottom reservoir: below y = 0.3 H the VPs full of liquid
    at 0.14 MPa, up to y = 0.5 H partly filled (s falling linearly, the pressure with it), above
    dry gas at p0; liquid at 1.4e5 Pa on the bottom, gas at 1e5 Pa on top. Returns (m, d)."""
    m, d = build_flow(net, paper_flow_params(boundary={"bottom": (1.4e5, 1.0), "top": (1e5, 0.0)}))
    y = net.pore_coords[:, 1] / net.height
    s = np.clip((0.5 - y) / 0.2, 0.0, 1.0)
    pa = flow.P0 + 4e4 * s
    V = net.pore_volume
    set_masses(m, d, s * V * flow.liquid_density(m, pa), (1 - s) * V * flow.gas_density(m, pa), guess=pa)
    return m, d


@pytest.fixture(scope="module")
def net(paper_network_params):
    return grid_network(3000, paper_network_params())


@pytest.fixture(scope="module")
def front(net, paper_flow_params, flow):
    return front_state(net, paper_flow_params, flow)


def _weights(D):
    """Quasi-IMPES weights (-D_gs, D_ls) scaled to sum 2, zero where not both positive."""
    a, b = -D[:, 1, 1], D[:, 0, 1]
    ok = (a > 0) & (b > 0)
    w = np.zeros((len(D), 2))
    w[ok] = 2.0 * np.stack([a[ok], b[ok]], 1) / (a[ok] + b[ok])[:, None]
    return w, ok


def test_pressure_matrix_is_the_weighted_q_columns(front, flow):
    m, d = front
    ws = flow.assembled(m, d, 1e-5, "cpr")
    n = ws.n
    J = flow.csr(ws.A)
    # independent construction: each VP's diagonal block from J, w from it (else from the
    # accumulation block, else (1, 1)), A_p[i, j] = w_i . J_ij[:, 0]
    D = np.empty((n, 2, 2))
    D[:, 0, 0], D[:, 1, 1] = J.diagonal()[0::2], J.diagonal()[1::2]
    D[:, 0, 1], D[:, 1, 0] = J.diagonal(1)[0::2], J.diagonal(-1)[0::2]
    w, ok = _weights(D)
    wa, oka = _weights(ws.blocks.numpy()[:n])
    w[~ok & oka] = wa[~ok & oka]
    w[~ok & ~oka] = 1.0
    assert ok.sum() > n // 2  # the quasi-IMPES weights hold on most VPs
    W = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(n), 2), np.arange(2 * n))), shape=(n, 2 * n))
    P = sp.csr_matrix((np.ones(n), (2 * np.arange(n), np.arange(n))), shape=(2 * n, n))  # dq -> (dq, 0)
    ref = (W @ J @ P).tocsr()
    got = ws.cpr.pressure_matrix()
    np.testing.assert_allclose(ws.cpr.w.numpy(), w, rtol=1e-12, atol=0)
    assert abs(got - ref).max() <= 1e-12 * abs(ref).max()
    # the decoupling: the s-dependence of each pressure row's own VP is gone
    ws_col = (W @ J)[np.arange(n), 2 * np.arange(n) + 1].A.ravel()
    scale = np.abs(w[:, 0] * D[:, 0, 1]) + np.abs(w[:, 1] * D[:, 1, 1])
    assert np.all(np.abs(ws_col[ok]) <= 1e-12 * scale[ok])


def test_cpr_bicgstab_matches_sparse_lu(front, flow):
    m, d = front
    ws = flow.assembled(m, d, 1e-5, "cpr", linear_tol=1e-10)  # tight: dx to compare with the LU's
    n = ws.n
    J = flow.csr(ws.A)
    tol = 1e-9 * m.p0
    it, _ = ws.solve(tol)
    assert ws.fallbacks == 0 and 0 < it < 100
    rhs = ws.rhs.numpy().reshape(-1)
    ref = spsolve(J.tocsc(), rhs).reshape(n, 2)
    dx = ws.dx.numpy()
    assert np.linalg.norm(J @ dx.reshape(-1) - rhs) <= 1.01 * max(ws.linear_tol * np.linalg.norm(rhs), 0.1 * tol)
    for c in range(2):
        err = np.abs(dx[:, c] - ref[:, c]).max()
        assert err <= 1e-6 * np.abs(ref[:, c]).max() + 1e-12, (c, err)
    # and in fewer iterations than block Jacobi on the same system
    its = {"cpr": it}
    for pc in ("jacobi", "amg"):
        other = flow.assembled(m, d, 1e-5, pc, linear_tol=1e-10)
        its[pc], _ = other.solve(tol)
    print(its)
    assert its["cpr"] < its["jacobi"], its


def test_cpr_apply_replays_from_a_captured_graph(front, flow):
    """The apply allocates nothing and never syncs: a graph captured once replays it exactly."""
    m, d = front
    ws = flow.assembled(m, d, 1e-5, "cpr")
    rng = np.random.default_rng(2)
    x = wp.array(rng.standard_normal((ws.n, 2)), dtype=wp.vec2d, device=m.device)
    z_eager, z_graph = wp.zeros_like(x), wp.zeros_like(x)
    ws.cpr.apply(x, z_eager)
    with wp.ScopedCapture(device=m.device) as cap:
        ws.cpr.apply(x, z_graph)
    z_graph.zero_()
    wp.capture_launch(cap.graph)
    assert np.array_equal(z_graph.numpy(), z_eager.numpy())


def test_cpr_step_matches_jacobi_step(net, paper_flow_params, flow):
    """A whole device Newton step: the same state as with block Jacobi, to Newton's tolerance."""
    states = {}
    for pc in ("jacobi", "cpr"):
        m, d = front_state(net, paper_flow_params, flow)
        ws = DeviceSystem(m, preconditioner=pc)
        device_implicit_step(m, d, 1e-4, ws, flow.wet(m, d))
        assert ws.linear_solves >= 2 and ws.fallbacks == 0
        states[pc] = [getattr(d, k).numpy().copy() for k in ("vp_liquid_mass", "vp_gas_mass", "vp_saturation")]
    for a, b in zip(states["jacobi"], states["cpr"]):
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))
