"""Oracle tests of the aggregation AMG preconditioner (flow/amg.py) of the device Newton: the
Galerkin matrices against P^T A P computed by SciPy from the aggregate labels, the aggregates
against the definition of a partition into connected sets, the preconditioned BiCGSTAB against
SciPy's sparse LU of the same J, and a whole implicit step against the block-Jacobi one."""

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from dempore_warp.flow import build_flow, stable_dt
from dempore_warp.flow.newton_device import DeviceSystem, device_implicit_step
from dempore_warp.network import grid_network


@pytest.fixture(scope="module")
def grid(paper_network_params):
    return grid_network(3000, paper_network_params())


def _prolongation(label):
    n, nc = len(label), int(label.max()) + 1
    return sp.kron(sp.csr_matrix((np.ones(n), (np.arange(n), label)), shape=(n, nc)), sp.identity(2)).tocsr()


def test_galerkin_matrices_are_pt_a_p(grid, paper_flow_params, flow):
    m, d = flow.mixed_state(paper_flow_params, grid)  # two-phase: J non-symmetric, every block populated somewhere
    ws = flow.assembled(m, d, 1e-8)
    amg = ws.amg
    assert len(amg.levels) >= 3
    # the finest level is J with its row scales undone (mass balances in kg/s)
    S = sp.diags(1.0 / np.stack([ws.jscl.numpy(), ws.jscg.numpy()], 1).ravel())
    J = flow.csr(ws.A)
    assert abs(flow.csr(amg.levels[0]) - S @ J).max() <= 1e-12 * abs(S @ J).max()
    for lev, nxt, label in zip(amg.levels, amg.levels[1:], amg.labels):
        A, P = flow.csr(lev), _prolongation(label)
        ref = (P.T @ A @ P).toarray()
        got = flow.csr(nxt).toarray()
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
        # the smoother's inverses are those of the coarse diagonal blocks
        diag = np.stack([ref[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(nxt.n)])
        inv = nxt.inv.numpy()
        ok = np.abs(np.linalg.det(diag)) > 1e-10 * np.abs(diag).max(axis=(1, 2)) ** 2
        ref_inv = np.linalg.inv(diag[ok])
        err = np.abs(inv[ok] - ref_inv).max(axis=(1, 2)) / np.abs(ref_inv).max(axis=(1, 2))
        assert ok.sum() > nxt.n // 2 and err.max() <= 1e-9


def test_aggregates_partition_into_connected_sets(grid, paper_flow_params, flow):
    m, _ = build_flow(grid, paper_flow_params(boundary=flow.SATURATED))
    ws = DeviceSystem(m, preconditioner="amg")
    ti, tj = m.throat_i.numpy(), m.throat_j.numpy()
    n = m.n_pores
    G = sp.coo_matrix((np.ones(len(ti)), (ti, tj)), shape=(n, n)).tocsr()
    sizes = [n]
    for label in ws.amg.labels:
        nc = int(label.max()) + 1
        assert label.shape == (G.shape[0],) and label.min() == 0
        counts = np.bincount(label, minlength=nc)
        assert counts.min() >= 1 and counts.sum() == G.shape[0]  # each VP in exactly one, none empty
        # connected: the graph keeping only the edges inside aggregates has one component per aggregate
        Gc = G.tocoo()
        inside = label[Gc.row] == label[Gc.col]
        Gi = sp.coo_matrix((np.ones(inside.sum()), (Gc.row[inside], Gc.col[inside])), shape=G.shape)
        ncomp, comp = connected_components(Gi, directed=False)
        assert ncomp == nc
        P = sp.csr_matrix((np.ones(len(label)), (np.arange(len(label)), label)), shape=(len(label), nc))
        G = (P.T @ G @ P).tocsr()  # the next level's graph
        sizes.append(nc)
    assert sizes == ws.amg.sizes and sizes[-1] <= 128 and all(b < a for a, b in zip(sizes, sizes[1:]))


def test_amg_bicgstab_matches_sparse_lu(grid, paper_flow_params, flow):
    m, d = flow.mixed_state(paper_flow_params, grid)
    ws = flow.assembled(m, d, 1e-8)
    n = ws.n
    J = flow.csr(ws.A)
    assert abs(J - J.T).max() > 1e-6 * abs(J).max()  # upwinded mobilities: non-symmetric
    tol = 1e-7 * m.p0
    it, res = ws.solve(tol)
    assert ws.fallbacks == 0 and 0 < it < 100
    rhs = ws.rhs.numpy().reshape(-1)
    ref = spsolve(J.tocsc(), rhs).reshape(n, 2)
    dx = ws.dx.numpy()
    assert np.linalg.norm(J @ dx.reshape(-1) - rhs) <= 1.01 * max(ws.linear_tol * np.linalg.norm(rhs), 0.1 * tol)
    for c in range(2):  # pressures and saturations, each to the solver's accuracy
        err = np.abs(dx[:, c] - ref[:, c]).max()
        assert err <= 1e-4 * np.abs(ref[:, c]).max() + 1e-12, c


def test_float32_fine_level_is_the_rounded_float64_one(grid, paper_flow_params, flow):
    """flow.amg_precision float32: the V-cycle reads the fine level's blocks and smoother inverses
    rounded to float32 (its coarse levels, BiCGSTAB and Newton stay float64). The rounded copies
    are those of the float64 hierarchy, the V-cycle moves by about float32's precision (so the copy
    is what it reads), and the preconditioned solve matches SciPy's LU as the float64 one does."""
    m, d = flow.mixed_state(paper_flow_params, grid)
    ws = {p: flow.assembled(m, d, 1e-8, amg_precision=p) for p in ("float64", "float32")}
    top64, top32 = ws["float64"].amg.levels[0], ws["float32"].amg.levels[0]
    assert top32.sv.dtype == wp.mat22f and top64.sv is top64.values
    nnz = top64.values.shape[0]
    assert np.array_equal(top32.sv.numpy()[:nnz], top64.values.numpy()[:nnz].astype(np.float32))
    assert np.array_equal(top32.sinv.numpy(), top64.inv.numpy().astype(np.float32))
    rng = np.random.default_rng(3)
    x = wp.array(rng.standard_normal((ws["float64"].n, 2)), dtype=wp.vec2d)
    y = wp.zeros_like(x)
    z = {}
    for p, w in ws.items():
        z[p] = wp.zeros_like(x)
        w.amg.matvec(x, y, z[p], 1.0, 0.0)
    a, b = z["float64"].numpy(), z["float32"].numpy()
    rel = np.abs(a - b).max() / np.abs(a).max()
    assert 1e-10 < rel < 1e-2, rel  # measured 2.3e-4: cancellations in the two-phase blocks amplify the rounding
    J = flow.csr(ws["float32"].A)
    rhs = ws["float32"].rhs.numpy().reshape(-1)
    ref = spsolve(J.tocsc(), rhs).reshape(-1, 2)
    its = {}
    for p, w in ws.items():
        its[p], _ = w.solve(1e-7 * m.p0)
        assert w.fallbacks == 0
        dx = w.dx.numpy()
        for c in range(2):
            assert np.abs(dx[:, c] - ref[:, c]).max() <= 1e-4 * np.abs(ref[:, c]).max() + 1e-12, (p, c)
    assert abs(its["float32"] - its["float64"]) <= 1, its


def test_amg_cuts_bicgstab_iterations(paper_network_params, paper_flow_params, flow):
    m, d = build_flow(grid_network(1500, paper_network_params()), paper_flow_params(boundary=flow.SATURATED))
    dt = 1000.0 * stable_dt(m, d, safety=0.5)
    its = {}
    for pc in ("jacobi", "amg"):
        ws = flow.assembled(m, d, dt, pc)
        its[pc], _ = ws.solve(1e-7 * m.p0)
        assert ws.fallbacks == 0
    assert its["amg"] * 5 <= its["jacobi"], its  # measured: 6 against 70


def test_amg_step_matches_jacobi_step(grid, paper_flow_params, flow):
    states = {}
    for pc in ("jacobi", "amg"):
        m, d = flow.mixed_state(paper_flow_params, grid)
        ws = DeviceSystem(m, preconditioner=pc)
        device_implicit_step(m, d, 1e-5, ws, flow.wet(m, d))
        assert ws.linear_solves >= 3 and ws.fallbacks == 0
        states[pc] = [
            getattr(d, k).numpy().copy() for k in ("vp_liquid_mass", "vp_gas_mass", "vp_pressure", "vp_saturation")
        ]
    for a, b in zip(states["jacobi"], states["amg"]):
        assert np.max(np.abs(a - b)) <= 1e-7 * np.max(np.abs(a))


def test_unknown_preconditioner(paper_network_params, paper_flow_params, flow):
    m, _ = build_flow(grid_network(50, paper_network_params()), paper_flow_params(boundary=flow.SATURATED))
    with pytest.raises(ValueError, match="preconditioner"):
        DeviceSystem(m, preconditioner="ilu")


def test_amg_apply_replays_from_a_captured_graph(grid, paper_flow_params, flow):
    """The apply allocates nothing and never syncs: a graph captured once replays it exactly."""
    m, d = flow.mixed_state(paper_flow_params, grid)
    ws = flow.assembled(m, d, 1e-8)
    n, dev = ws.n, m.device
    rng = np.random.default_rng(1)
    x = wp.array(rng.standard_normal((n, 2)), dtype=wp.vec2d, device=dev)
    y = wp.array(rng.standard_normal((n, 2)), dtype=wp.vec2d, device=dev)
    z_eager, z_graph = wp.zeros_like(x), wp.zeros_like(x)
    ws.amg.matvec(x, y, z_eager, 0.5, 2.0)
    with wp.ScopedCapture(device=dev) as cap:
        ws.amg.matvec(x, y, z_graph, 0.5, 2.0)
    z_graph.zero_()
    wp.capture_launch(cap.graph)
    assert np.array_equal(z_graph.numpy(), z_eager.numpy())
    # z = 0.5 M^-1 x + 2 y, and M^-1 is linear
    z1 = wp.zeros_like(x)
    ws.amg.matvec(x, y, z1, 1.0, 0.0)
    np.testing.assert_allclose(
        z_eager.numpy(), 0.5 * z1.numpy() + 2.0 * y.numpy(), rtol=1e-12, atol=1e-12 * np.abs(z1.numpy()).max()
    )
