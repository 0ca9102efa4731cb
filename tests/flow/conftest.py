"""Helpers of the flow tests, given to them as the session fixture ``flow`` (plain functions and
values, no state).

- the sides of a network's faces ``BOTTOM TOP LEFT RIGHT``, the reference pressure ``P0`` (Pa),
  the liquid's viscosity ``MU_L`` (Pa s), the gas constant over the air's molar mass times the
  temperature ``RT_M`` (J/kg), the network's depth ``DEPTH`` (m), a saturated network's
  reservoirs ``SATURATED`` (4 MPa below, 1 MPa above);
- the closed forms ``liquid_density``, ``gas_density`` (the EOS) and ``conductance`` (Poiseuille);
- small networks from arrays: ``make_net``, ``chain``;
- flow states and cases: ``mixed_state(paper_flow_params, net, ...)``,
  ``drain_case(paper_flow_params)``, ``series_case(L, dP)``;
- checks and references: ``assert_sane(d, bal, tol)``, ``reference_steady(net, m, ...)``;
- the device system's matrices and flags: ``csr(level)``, ``wet(m, d)``.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp
import warp.sparse as wsp
from scipy.sparse.linalg import spsolve

from dempore_warp.flow import build_flow
from dempore_warp.flow.build import set_masses
from dempore_warp.flow.newton_device import CURRENT, DeviceSystem

P0 = 1e5
RT_M = 8.314462618 * 293.16 / 0.02897
DEPTH = 5e-4
MU_L = 10.02e-4
BOTTOM, TOP, LEFT, RIGHT = 0, 1, 2, 3
SATURATED = {"bottom": (4e6, 1.0), "top": (1e6, 1.0)}


# ----------------------------------------------------------------------------- closed forms
def liquid_density(m, p_abs):
    """Closed form rho0 exp(c_l (p - p0)) at the absolute pressure p (Pa): the oracle of the
    liquid's EOS."""
    return m.rho0 * np.exp(m.c_l * (np.asarray(p_abs, dtype=np.float64) - m.p0))


def gas_density(m, p_abs):
    """Ideal gas p M / (R T) at the absolute pressure p (Pa), without the vacuum floor."""
    return np.asarray(p_abs, dtype=np.float64) * m.molar_mass / (m.gas_constant * m.temperature)


def conductance(h, L, mu, depth=DEPTH):
    return h**3 * depth / (12.0 * mu * L)


# ----------------------------------------------------------------------------- networks
def make_net(volumes, conns=(), apertures=(), lengths=(), faces=(), depth=DEPTH):
    """PoreNetwork-like object from arrays; faces: (pore, side, aperture, length)."""
    faces = list(faces)
    return SimpleNamespace(
        pore_volume=np.asarray(volumes, float),
        throat_conns=np.asarray(conns, np.int64).reshape(-1, 2),
        throat_aperture=np.asarray(apertures, float),
        throat_length=np.asarray(lengths, float),
        boundary_pore=np.array([f[0] for f in faces], np.int64),
        boundary_side=np.array([f[1] for f in faces], np.int64),
        boundary_aperture=np.array([f[2] for f in faces], float),
        boundary_length=np.array([f[3] for f in faces], float),
        depth=depth,
    )


def chain(n, h=1e-6, L=1e-4, V=1e-13, faces=()):
    return make_net(np.full(n, V), [(i, i + 1) for i in range(n - 1)], np.full(n - 1, h), np.full(n - 1, L), faces)


# ----------------------------------------------------------------------------- states and cases
def mixed_state(paper_flow_params, net, seed=7, boundary=None):
    """Flow on net from a random two-phase state (every regime somewhere: wet, dry, partly
    filled VPs, menisci); liquid at 1.4e5 Pa on the bottom, gas at 1e5 Pa on top."""
    m, d = build_flow(net, paper_flow_params(boundary=boundary or {"bottom": (1.4e5, 1.0), "top": (1e5, 0.0)}))
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.0, 1.0, m.n_pores)
    s[rng.random(m.n_pores) < 0.2] = 1.0
    s[rng.random(m.n_pores) < 0.2] = 0.0
    pa = P0 + rng.uniform(0.0, 2e4, m.n_pores)
    V = net.pore_volume
    set_masses(m, d, s * V * liquid_density(m, pa), (1 - s) * V * gas_density(m, pa), guess=pa)
    return m, d


def series_case(L=1e-4, dP=1e3):
    """Two VPs in series between a bottom and a top reservoir, three channels: (net, boundary,
    dP, the closed-form liquid rate / rho_l(p_in))."""
    hs = [1.0e-6, 1.25e-6, 0.85e-6]
    G = [conductance(h, L, MU_L) for h in hs]
    V = 1e-13 * np.array([G[0] + G[1], G[1] + G[2]]) / G[0]
    net = make_net(V, [(0, 1)], [hs[1]], [L], faces=[(0, BOTTOM, hs[0], L), (1, TOP, hs[2], L)])
    return net, {"bottom": (P0 + dP, 1.0), "top": (P0, 1.0)}, dP, dP / sum(1.0 / g for g in G)


def drain_case(paper_flow_params):
    """Gas at 0.3 MPa on top - C (gas) - A (tiny, wet) - B (wet) - liquid at 0.1 MPa below: gas
    enters A across the meniscus C-A and pushes A's liquid into B, faster than one step of
    1e-3 s. Returns (m, d, wet flags frozen for the step: A and B wet)."""
    V = np.array([1e-13, 1e-16, 1e-13])
    net = make_net(
        V, [(0, 1), (1, 2)], [1e-5, 1e-6], [1e-4, 1e-4], faces=[(0, TOP, 1e-5, 1e-4), (2, BOTTOM, 1e-6, 1e-4)]
    )
    m, d = build_flow(net, paper_flow_params(boundary={"bottom": (P0, 1.0), "top": (P0 + 2e5, 0.0)}))
    s = np.array([0.0, 1.0, 1.0])
    pa = np.array([P0 + 2e5, P0 + 1e5, P0])
    set_masses(m, d, s * V * liquid_density(m, pa), (1 - s) * V * gas_density(m, pa), guess=pa)
    return m, d, np.array([False, True, True])


# ----------------------------------------------------------------------------- checks and references
def assert_sane(d, bal, tol=1e-10):
    """Masses >= 0, s in [0, 1], finite pressures, both phase balances closed to ``tol``."""
    ml, mg, sat = d.vp_liquid_mass.numpy(), d.vp_gas_mass.numpy(), d.vp_saturation.numpy()
    assert np.all(ml >= 0) and np.all(mg >= 0)
    assert np.all((sat >= 0) & (sat <= 1)) and np.all(np.isfinite(d.vp_pressure.numpy()))
    for ph in ("liquid", "gas"):
        assert abs(bal[ph]["relative_error"]) < tol, bal


def reference_steady(net, m, p_bot, p_top, mu, weighted):
    """Independent steady pressure (gauge) of the saturated network: conductance Laplacian
    G = depth h^3 / (12 mu L), bottom / top faces Dirichlet; weighted: mass conservation with the
    upwind liquid density (Picard), as the model's compressible liquid has."""
    n = len(net.pore_volume)
    c = np.asarray(net.throat_conns).reshape(-1, 2)
    G = net.depth * net.throat_aperture**3 / (12 * mu * net.throat_length)
    bp, bs = np.asarray(net.boundary_pore), np.asarray(net.boundary_side)
    open_ = (bs == BOTTOM) | (bs == TOP)
    Gf = (net.depth * net.boundary_aperture**3 / (12 * mu * net.boundary_length))[open_]
    qf = np.where(bs[open_] == BOTTOM, p_bot - P0, p_top - P0)
    fp = bp[open_]
    q = np.zeros(n)
    for _ in range(30 if weighted else 1):
        w = np.ones(len(c))
        wf = np.ones(len(fp))
        if weighted:
            w = liquid_density(m, P0 + np.maximum(q[c[:, 0]], q[c[:, 1]]))
            wf = liquid_density(m, P0 + np.maximum(q[fp], qf))
        g, gf = G * w, Gf * wf
        rows = np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1], fp]
        cols = np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0], fp]
        vals = np.r_[g, g, -g, -g, gf]
        A = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
        b = np.bincount(fp, weights=gf * qf, minlength=n)
        q_new = spsolve(A.tocsc(), b)
        if np.array_equal(q_new, q):
            break
        q = q_new
    return q


# ----------------------------------------------------------------------------- the device system
def wet(m, d):
    """The wet flags of the state d (s >= s_wet) as a Warp int32 array on the model's device."""
    return wp.array((d.vp_saturation.numpy() >= m.s_wet).astype(np.int32), dtype=wp.int32, device=m.device)


def csr(level):
    """A level's matrix (or J itself, a warp BSR) as SciPy CSR of scalars (2 n x 2 n)."""
    n = level.nrow if hasattr(level, "nrow") else level.n
    off = level.offsets.numpy()[: n + 1]
    return sp.bsr_matrix(
        (level.values.numpy()[: off[-1]], level.columns.numpy()[: off[-1]], off), shape=(2 * n, 2 * n)
    ).tocsr()


def assembled(m, d, dt, preconditioner="amg", amg_precision="float64", linear_tol=1e-6):
    """A DeviceSystem with J assembled at the state d and its preconditioner (AMG or CPR) updated."""
    ws = DeviceSystem(m, preconditioner=preconditioner, amg_precision=amg_precision, linear_tol=linear_tol)
    ws.load(d, dt)
    ws.evaluate(ws.q, ws.s, wet(m, d), jacobian=True, into=CURRENT)
    wsp.bsr_set_from_mapped_values(ws.A, ws.tmap, ws.blocks)
    for pc in (ws.amg, ws.cpr):
        if pc is not None:
            pc.update()
    return ws


@pytest.fixture(scope="session")
def flow():
    """The flow tests' helpers and constants (this module's docstring): ``flow.P0``,
    ``flow.make_net(...)``, ``flow.mixed_state(paper_flow_params, net)``, ..."""
    return SimpleNamespace(
        P0=P0,
        RT_M=RT_M,
        DEPTH=DEPTH,
        MU_L=MU_L,
        BOTTOM=BOTTOM,
        TOP=TOP,
        LEFT=LEFT,
        RIGHT=RIGHT,
        SATURATED=SATURATED,
        liquid_density=liquid_density,
        gas_density=gas_density,
        conductance=conductance,
        make_net=make_net,
        chain=chain,
        mixed_state=mixed_state,
        series_case=series_case,
        drain_case=drain_case,
        assert_sane=assert_sane,
        reference_steady=reference_steady,
        wet=wet,
        csr=csr,
        assembled=assembled,
    )
