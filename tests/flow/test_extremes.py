"""The flow at the extremes of its inputs: apertures over six decades, VPs at the volume floor,
dry and saturated starts, an explicit dt at and above the stability bound, inlet pressures from
0.1 kPa to 50 MPa, a contact angle near 90 deg, and a plate load the specimen cannot carry.

Every case either ends with finite fields, masses >= 0 and both phase balances (stored + out - in,
boundary fluxes included) closed to 1e-9, plus a physical bound (pressures between the boundary
pressures, uptake that never falls), or stops with a message naming the step and the quantity or
config key."""

import dataclasses
import json
import re

import numpy as np
import pytest

from dempore_warp.config import load_config
from dempore_warp.driver import make_packing
from dempore_warp.flow import FlowRunner, ImplicitRunner, build_flow, stable_dt
from dempore_warp.flow.explicit import FlowDiverged
from dempore_warp.network import network_from_packing
from dempore_warp.specimen import generate_specimen

TINY = ["specimen.width=0.003", "specimen.height=0.003", "specimen.n_spheres=30"]
ACCEPT_TOL = 1e3  # Pa: the implicit runner accepts a Newton residual below this (implicit.py)
PC_COEF = 4.0 * 0.0728  # Pa m: P_c = PC_COEF cos(theta) / h at pc_prefactor 1
QUIET = dict(log=lambda *a, **k: None)


def _assert_sane(d, bal, tol=1e-9):
    """Finite fields, masses >= 0, s in [0, 1], both phase balances closed to ``tol``."""
    ml, mg, q, s = (a.numpy() for a in (d.vp_liquid_mass, d.vp_gas_mass, d.vp_pressure, d.vp_saturation))
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(ml)) and np.all(np.isfinite(mg))
    assert np.all(ml >= 0) and np.all(mg >= 0) and np.all((s >= 0) & (s <= 1))
    for ph in ("liquid", "gas"):
        assert abs(bal[ph]["relative_error"]) < tol, bal


def _assert_between(flow, d, lo, hi):
    q = d.vp_pressure.numpy() + flow.P0
    assert lo <= q.min() and q.max() <= hi, (q.min(), q.max(), lo, hi)


@pytest.fixture(scope="module")
def small_net(paper_network_params):
    return network_from_packing(
        generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30), paper_network_params()
    )


def _drive(flow, drive):
    """(boundary, initial saturation) of one of the two drives of cases 1 and 2: "pressure", Darcy
    through a saturated network (1.4e5 -> 1e5 Pa), or "capillary", imbibition into a dry one
    (liquid at P0 below, gas vented at P0 above: capillarity alone pulls)."""
    return {
        "pressure": ({"bottom": (1.4e5, 1.0), "top": (flow.P0, 1.0)}, 1.0),
        "capillary": ({"bottom": (flow.P0, 1.0), "top": (flow.P0, 0.0)}, 0.0),
    }[drive]


def _implicit_run(flow, paper_flow_params, net, drive, t_samples):
    """Implicit run sampled at t_samples: (m, d, runner, stored liquid at each sample)."""
    bc, s0 = _drive(flow, drive)
    m, d = build_flow(net, paper_flow_params(boundary=bc, initial_pressure=flow.P0, initial_saturation=s0))
    r = ImplicitRunner(m, d, dt_max=1.0, dt_init=1e-9, ds_max=0.2)
    stored = [d.stored_mass()[0]]
    for t in t_samples:
        r.advance(t)
        stored.append(d.stored_mass()[0])
    return m, d, r, np.array(stored)


def _check_drive(flow, net, drive, d, r, stored):
    """Physical bounds of the two drives: Darcy keeps every VP between the reservoir pressures
    (maximum principle, to the runner's accepted residual); imbibition only gains liquid (up to
    the round-off of the stored sum) and no pressure leaves +-P_c of the finest channel."""
    _assert_sane(d, r.mass_balance())
    if drive == "pressure":
        _assert_between(flow, d, flow.P0 - ACCEPT_TOL, 1.4e5 + ACCEPT_TOL)
    else:
        pc_max = PC_COEF / min(net.throat_aperture.min(), net.boundary_aperture.min())
        _assert_between(flow, d, flow.P0 - pc_max - ACCEPT_TOL, flow.P0 + pc_max + ACCEPT_TOL)
        assert stored[-1] > 0 and np.all(np.diff(stored) >= -1e-12 * stored[-1])


# ----------------------------------------------------------------------------- 1. apertures
@pytest.mark.parametrize("drive", ["pressure", "capillary"])
def test_apertures_from_1nm_to_1mm_in_one_network(small_net, drive, paper_flow_params, flow):
    """Channel apertures log-uniform over 1e-9..1e-3 m (both ends present): conductances over 18
    decades, P_c up to 3e8 Pa. The implicit run stays finite and conservative, within the bounds
    of its drive."""
    rng = np.random.default_rng(0)
    h = 10 ** rng.uniform(-9, -3, small_net.n_throats)
    h[:2] = 1e-9, 1e-3
    hf = 10 ** rng.uniform(-9, -3, len(small_net.boundary_pore))
    net = dataclasses.replace(small_net, throat_aperture=h, boundary_aperture=hf)
    m, d, r, stored = _implicit_run(flow, paper_flow_params, net, drive, [1e-4, 1e-2, 1.0])
    _check_drive(flow, net, drive, d, r, stored)
    assert d.time == pytest.approx(1.0)


# ----------------------------------------------------------------------------- 2. volume floor
@pytest.mark.parametrize(
    "v_min_fraction, drive", [(0.01, "pressure"), (1e-6, "pressure"), (0.01, "capillary"), (1e-12, "pressure")]
)
def test_vps_at_the_volume_floor(v_min_fraction, drive, paper_network_params, paper_flow_params, flow):
    """VPs whose discs cover their triangle sit at the floor network.v_min_fraction x mean V. The
    run reaches t = 1 s with dt growing to the steady state's (no stall of Newton on the round-off
    of a tiny VP's residual), finite and conservative. At 1e-12 a floor VP's pressure is its
    tiny mass's round-off (~1e6 Pa): only finiteness and the balance are physics there."""
    pk = generate_specimen("mortar", seed=1, width=0.003, height=0.003, n_spheres=30)
    net = network_from_packing(pk, params=paper_network_params(v_min_fraction=v_min_fraction))
    V = net.pore_volume
    assert np.sum(V <= V.min() * (1 + 1e-9)) >= 2 and V.min() <= 1.01 * v_min_fraction * V.mean()
    m, d, r, stored = _implicit_run(flow, paper_flow_params, net, drive, [1e-3, 0.1, 1.0])
    if v_min_fraction >= 1e-6:
        _check_drive(flow, net, drive, d, r, stored)
    else:
        _assert_sane(d, r.mass_balance())
    assert d.time == pytest.approx(1.0)
    if drive == "pressure":
        assert r.dt >= 0.1  # the steady state admits large steps


# ----------------------------------------------------------------------------- 3. dry / saturated
@pytest.mark.parametrize("s0", [0.0, 1.0])
@pytest.mark.parametrize("scheme", ["implicit", "explicit"])
def test_fully_dry_and_fully_saturated_starts(s0, scheme, flow):
    """Sorptivity set-up (liquid 1.4e5 Pa below, gas vented at 1e5 Pa above) from s = 0 and s = 1.
    Dry: the uptake never falls and grows; saturated: single-phase Darcy, every VP between the
    reservoir pressures and the liquid gained no more than the compression to the inlet pressure.
    Both schemes (explicit: a short window at its stable dt)."""
    from dempore_warp.experiments.sorptivity import run_sorptivity

    t_end = 1.0 if scheme == "implicit" else 2e-5
    cfg = load_config(
        "configs/sorptivity_mortar.yaml",
        TINY
        + [
            f"flow.scheme={scheme}",
            f"sorptivity.initial_saturation={s0}",
            f"sorptivity.duration={t_end}",
            "sorptivity.samples=6",
            f"sorptivity.map_times=[{t_end}]",
            "sorptivity.fit_start=0",
        ],
    )
    s, arrays, (net, m, d) = run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
    _assert_sane(d, s["mass_balance"])
    uptake = arrays["curve"]["absorbed_m"]
    assert d.time == pytest.approx(t_end, rel=1e-3)  # explicit: whole steps
    if s0 == 0.0:
        assert uptake[-1] > 0 and np.all(np.diff(uptake) >= -1e-12 * uptake[-1])
        pc_max = cfg.flow.pc_prefactor * PC_COEF / net.throat_aperture.min()
        _assert_between(flow, d, 1e5 - pc_max - ACCEPT_TOL, 1.4e5 + pc_max + ACCEPT_TOL)
    else:
        _assert_between(flow, d, 1e5 - ACCEPT_TOL, 1.4e5 + ACCEPT_TOL)
        area = net.width * net.depth
        compression = net.pore_volume.sum() * (np.exp(m.c_l * 0.4e5) - 1.0) / area  # m, at most
        assert -1e-12 <= uptake[-1] <= compression * 1.001


# ----------------------------------------------------------------------------- 4. explicit dt
def _chain_run(flow, paper_flow_params, safety, n=20, steps=1000):
    h, L = 1e-6, 1e-4
    net = flow.chain(n, h=h, L=L, faces=[(0, flow.BOTTOM, h, L), (n - 1, flow.TOP, h, L)])
    m, d = build_flow(
        net, paper_flow_params(boundary={"bottom": (2e5, 1.0), "top": (flow.P0, 1.0)}, c_l=1e-10, safety=safety)
    )
    r = FlowRunner(m, d, chunk=100, capture=True)
    assert r.dt == pytest.approx(safety * stable_dt(m, d, safety=1.0))
    r.advance(steps)
    return m, d, r


def test_explicit_at_the_stability_bound_is_stable_and_bounded(paper_flow_params, flow):
    """c_l = 1e-10 1/Pa, dt = the bound c V / sum G (explicit_safety = 1): forward Euler's update
    is then a convex combination of neighbour pressures, so every VP stays between the reservoir
    pressures (discrete maximum principle) and the chain's pressure approaches the linear
    steady profile; finite and conservative."""
    m, d, r = _chain_run(flow, paper_flow_params, 1.0, steps=3000)
    _assert_sane(d, r.mass_balance())
    _assert_between(flow, d, flow.P0 * (1 - 1e-12), 2e5 * (1 + 1e-12))
    q = d.vp_pressure.numpy() + flow.P0
    n = len(q)
    linear = 2e5 - 1e5 * (np.arange(n) + 1) / (n + 1)  # n + 1 equal resistances: n - 1 throats, 2 faces
    assert np.abs(q - linear).max() < 1e-3 * 1e5


def test_explicit_above_the_stability_bound_stops_with_a_message(paper_flow_params, flow):
    """1.1 x the bound: the chain's highest mode grows (|1 - dt lambda_max| > 1); the runner
    stops at the first check with FlowDiverged naming the step, the VP and dt against the bound,
    and the config key, instead of running on with pressures of 1e11 Pa."""
    with pytest.raises(
        FlowDiverged,
        match=r"explicit step \d+: pressure of VP \d+ .*beyond.* 1\.1 x the liquid "
        r"stability bound.*flow\.explicit_safety",
    ):
        _chain_run(flow, paper_flow_params, 1.1)


# ----------------------------------------------------------------------------- 5. inlet pressure
def test_permeability_from_0p1_kPa_to_50_MPa(flow):
    """Darcy's kappa is a property of the specimen: 0.1 kPa and 50 MPa across it give the same
    kappa to within the liquid's compression (c_l dP = 5e-3); both steady, conservative."""
    from dempore_warp.experiments.permeability import steady_permeability

    kappa = []
    for p_in in (1e5 + 100.0, 1e5 + 50e6):
        cfg = load_config(
            "configs/permeability_p05.yaml",
            TINY + ["network.ch=2", f"permeability.inlet_pressure={p_in}", "permeability.outlet_pressure=1e5"],
        )
        res, (net, m, d) = steady_permeability(cfg, make_packing(cfg.specimen), 2.0, **QUIET)
        assert res["steady"] and abs(res["mass_balance_rel_error"]) < 1e-9
        _assert_sane(d, {"liquid": {"relative_error": res["mass_balance_rel_error"]}, "gas": {"relative_error": 0.0}})
        _assert_between(flow, d, 1e5 - ACCEPT_TOL, p_in + ACCEPT_TOL)
        kappa.append(res["permeability_m2"])
    assert kappa[0] > 0 and kappa[1] == pytest.approx(kappa[0], rel=1e-2)


def test_sorptivity_from_0p1_kPa_to_50_MPa(flow):
    """Uptake of a dry specimen with the inlet 0.1 kPa and 50 MPa above the vented outlet: finite,
    conservative, monotone in time, and more uptake with more drive."""
    from dempore_warp.experiments.sorptivity import run_sorptivity

    finals = []
    for p_in in (1e5 + 100.0, 1e5 + 50e6):
        cfg = load_config(
            "configs/sorptivity_mortar.yaml",
            TINY
            + [
                f"sorptivity.inlet_pressure={p_in}",
                "sorptivity.duration=1",
                "sorptivity.samples=6",
                "sorptivity.map_times=[1]",
                "sorptivity.fit_start=0",
            ],
        )
        s, arrays, (net, m, d) = run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
        _assert_sane(d, s["mass_balance"])
        uptake = arrays["curve"]["absorbed_m"]
        # monotone to what Newton promises: a step is accepted at a residual <= ACCEPT_TOL (Pa),
        # which holds the stored liquid, ~ the uptake from a dry start, to c_l x that relative
        slack = cfg.fluid.liquid_compressibility * ACCEPT_TOL * uptake[-1]
        assert uptake[-1] > 0 and np.all(np.diff(uptake) >= -slack)
        pc_max = cfg.flow.pc_prefactor * PC_COEF / net.throat_aperture.min()
        _assert_between(flow, d, 1e5 - pc_max - ACCEPT_TOL, p_in + pc_max + ACCEPT_TOL)
        finals.append(uptake[-1])
    assert finals[1] > finals[0]


# ----------------------------------------------------------------------------- 6. contact angle
def test_contact_angle_near_90_degrees(flow):
    """theta = 89.9 deg: P_c -> 0 (cos = 1.7e-3). The capillary test (sealed but for the inlet
    face) runs finite and conservative, takes in liquid monotonically, and less of it than at
    theta = 0 (capillarity pulls less)."""
    from dempore_warp.experiments.sorptivity import run_sorptivity

    finals = {}
    for theta in (0.0, 89.9):
        cfg = load_config(
            "configs/sorptivity_mortar.yaml",
            TINY
            + [
                f"fluid.contact_angle_deg={theta}",
                "sorptivity.duration=1",
                "sorptivity.samples=6",
                "sorptivity.map_times=[1]",
                "sorptivity.fit_start=0",
            ],
        )
        s, arrays, (net, m, d) = run_sorptivity(cfg, make_packing(cfg.specimen), **QUIET)
        _assert_sane(d, s["mass_balance"])
        uptake = arrays["curve"]["absorbed_m"]
        assert uptake[-1] > 0 and np.all(np.diff(uptake) >= -1e-12 * uptake[-1])
        finals[theta] = uptake[-1]
        if theta > 89:
            assert s["pc_max_Pa"] <= 2e-3 * cfg.flow.pc_prefactor * PC_COEF / net.throat_aperture.min()
            _assert_between(flow, d, 1e5 - 1e4, 1.4e5 + ACCEPT_TOL)  # P_c <= ~1e4 Pa
    assert finals[89.9] < finals[0.0]


# ----------------------------------------------------------------------------- 7. fracture
def test_load_above_the_strength_stops_with_the_peak_named(tmp_path):
    """A coupled capillary run (quasi_static) whose plate load (1 GPa) is far above what the tiny
    specimen carries: the preload cannot reach it, and the run stops before the flow with a
    message naming load.stress and the peak plate stress reached (below the load)."""
    from dempore_warp.driver import run_case

    cfg = load_config(
        "configs/capillary_mortar.yaml",
        [
            "specimen.n_spheres=80",
            "specimen.width=4e-3",
            "specimen.height=4e-3",
            "capillary.sorptivity_test=false",
            "capillary.duration=1",
            "capillary.samples=4",
            "capillary.map_times=[1]",
            "output.vtk=false",
            "output.figures=false",
            "mechanics.mode=quasi_static",
            "load.stress=1e9",
            "load.strain_rate=20",
            f"output.dir={tmp_path}",
        ],
    )
    with pytest.raises(RuntimeError, match=r"load\.stress = 1e\+09 Pa cannot be held: .*peak (of )?(\S+) Pa") as exc:
        run_case(cfg, **QUIET)
    peak = float(re.search(r"peak (?:of )?(\S+) Pa", str(exc.value)).group(1))
    assert 0 < peak < 1e9
    assert "DEM step" in str(exc.value)
    assert not (tmp_path / "summary.json").exists()


CRUSH = [
    "specimen.n_spheres=60",
    "specimen.width=3e-3",
    "specimen.height=3e-3",
    "capillary.sorptivity_test=false",
    "capillary.samples=8",
    "output.vtk=false",
    "output.figures=false",
    "mechanics.mode=dynamic",
    "network.hydraulic_geometry=midplane",
]  # a crush in the layer reading diverges (docs/robustness.md)


def test_specimen_crushed_during_flow_fractures_remeshes_and_ends_clearly(tmp_path):
    """Imbibition into a dry specimen whose plates keep closing (load.flow_strain_rate) until it
    fails: bonds break and the mesh is rebuilt many times during the flow with the masses
    conserved to round-off; when a fragment is thrown out of the box the run ends with status
    skeleton_lost, naming the sphere, and writes what was computed."""
    from dempore_warp.driver import run_case

    cfg = load_config(
        "configs/capillary_mortar.yaml",
        CRUSH
        + [
            "capillary.initial_saturation=0.0",
            "capillary.duration=1e-3",
            "capillary.map_times=[1e-3]",
            "load.flow_strain_rate=20",
            f"output.dir={tmp_path}",
        ],
    )
    s = run_case(cfg, **QUIET)
    assert s["status"] == "skeleton_lost" and re.search(r"sphere \d+ at .* left the", s["stop_reason"])
    c = s["coupling"]
    assert c["failed_at_s"] is not None and c["peak_stress_Pa"] > 1e6  # it failed before the fragment left
    assert c["remeshes"] >= 5 and c["dem_steps"] > 1000
    assert s["mass_balance_rel_error"] < 1e-9
    assert 0.0 < s["absorbed_final_mm"] and np.isfinite(s["absorbed_final_mm"])
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "skeleton_lost"


def test_liquid_filled_specimen_crushed_fast_stops_naming_the_pore_pressure(tmp_path):
    """The same at 97 % liquid and 100/s: the water in the closed pores cannot drain, the pore
    pressure reaches GPa and throws the spheres apart; the run stops with a message naming the
    pore pressure and the knobs, and writes no summary."""
    from dempore_warp.driver import run_case

    cfg = load_config(
        "configs/capillary_mortar.yaml",
        CRUSH
        + [
            "capillary.duration=1e-4",
            "capillary.map_times=[1e-4]",
            "load.flow_strain_rate=100",
            "dem.dt=3e-9",
            f"output.dir={tmp_path}",
        ],
    )
    with pytest.raises(
        FloatingPointError,
        match=r"DEM diverged.*largest pore pressure on the spheres is .* Pa "
        r".*load\.flow_strain_rate",
    ):
        run_case(cfg, **QUIET)
    assert not (tmp_path / "summary.json").exists()


def test_flow_strain_rate_needs_the_dynamic_mode(tmp_path):
    from dempore_warp.driver import run_case

    cfg = load_config(
        "configs/capillary_mortar.yaml",
        CRUSH
        + [
            "mechanics.mode=quasi_static",
            "load.flow_strain_rate=1",
            "capillary.duration=1e-4",
            "capillary.map_times=[1e-4]",
            f"output.dir={tmp_path}",
        ],
    )
    with pytest.raises(ValueError, match=r"load\.flow_strain_rate.*mechanics\.mode: dynamic"):
        run_case(cfg, **QUIET)
