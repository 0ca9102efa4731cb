"""Coupling (docs/model.md §8) against oracles: the pressure force on a disc by an independent arc
integral, zero net force of a uniform pressure, conservative remeshing of a running flow, a
checkpoint that resumes to the same result, and the capillary test's physical bounds."""

import json

import numpy as np
import pytest

from dempore_warp.dem.compensated import positions, set_positions
from dempore_warp.config import load_config
from dempore_warp.driver import run_case
from dempore_warp.scene import make_packing, network_params, run_depth


@pytest.fixture(scope="module")
def cfg_of(tiny_capillary):
    """cfg_of(extra=()): the tiny capillary case (conftest.tiny_capillary) with the midplane
    network: these tests check the coupling's mechanics, whose bounds were set on that reading."""
    return lambda extra=(): tiny_capillary.config(["network.hydraulic_geometry=midplane"] + list(extra))


@pytest.fixture(scope="module")
def skeleton_net(cfg_of):
    from dempore_warp.coupling.geometry import skeleton_network
    from dempore_warp.coupling.skeleton import Skeleton

    cfg = cfg_of(["mechanics.mode=quasi_static"])
    pk = make_packing(cfg.specimen)
    sk = Skeleton(cfg, pk)
    x, y = sk.centres()
    net = skeleton_network(network_params(cfg), pk, run_depth(cfg, pk), x, y, sk.contact_state())
    return cfg, pk, sk, net


def _kernel_forces(sk, net, q):
    from dempore_warp.coupling.pressure_forces import PressureLoad

    load = PressureLoad(sk.m, net.node_coords, net.pore_triangle, q)
    sk.d.force.zero_()
    load(sk.m, sk.d)
    return sk.d.force.numpy().astype(np.float64)


def _arc_integral(net, r, n, q, depth, samples=4000):
    """sum over VPs of -p n ds t_z along each vertex disc's arc inside the triangle (midpoint rule)."""
    P = net.node_coords
    f = np.zeros((n, 2))
    for t, tri in enumerate(net.pore_triangle):
        for k in range(3):
            a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            if a >= n:
                continue
            u, v = P[b] - P[a], P[c] - P[a]
            phi1, phi2 = np.arctan2(u[1], u[0]), np.arctan2(v[1], v[0])
            dphi = (phi2 - phi1 + np.pi) % (2 * np.pi) - np.pi  # the arc inside the triangle (< pi)
            phi = phi1 + dphi * (np.arange(samples) + 0.5) / samples
            normal = np.stack([np.cos(phi), np.sin(phi)], 1)
            f[a] -= q[t] * depth * r[a] * abs(dphi) / samples * normal.sum(0)
    return f


def test_pressure_force_matches_arc_integral(skeleton_net):
    cfg, pk, sk, net = skeleton_net
    q = np.random.default_rng(3).uniform(-1e5, 1e6, net.n_pores)
    f = _kernel_forces(sk, net, q)
    ref = _arc_integral(net, pk.r, pk.n, q, sk.m.depth)
    scale = 1e6 * sk.m.depth * pk.r.max()
    np.testing.assert_allclose(f, ref, atol=1e-6 * scale)
    assert np.abs(ref).max() > 0.05 * scale  # the test is not trivially zero


def test_uniform_pressure_gives_no_net_force(skeleton_net):
    cfg, pk, sk, net = skeleton_net
    f = _kernel_forces(sk, net, np.full(net.n_pores, 3.0e6))
    assert np.abs(f).max() < 1e-9 * 3.0e6 * sk.m.depth * pk.r.max()


def _coupled(cfg_of, extra=()):
    from dempore_warp.coupling.coupled import CoupledFlow
    from dempore_warp.coupling.skeleton import Skeleton
    from dempore_warp.experiments.flowcase import SchemeRunner
    from dempore_warp.scene import flow_params, itz_discs, sealed_groups

    cfg = cfg_of(["mechanics.mode=quasi_static"] + list(extra))
    pk = make_packing(cfg.specimen)
    params = flow_params(cfg, {"bottom": (1.4e5, 1.0)}, 1e5, 0.97)
    cf = CoupledFlow(
        cfg,
        network_params(cfg),
        pk,
        run_depth(cfg, pk),
        params,
        lambda fm, fd, dt_init=None: SchemeRunner(cfg, fm, fd, dt_init=dt_init),
        skeleton=Skeleton(cfg, pk),
        sealed_groups=sealed_groups(cfg, pk),
        itz_discs=itz_discs(pk),
    )
    cf.start()
    return cf


def test_forced_remesh_conserves_mass_and_balance(cfg_of):
    cf = _coupled(cfg_of)
    cf.advance_to(0.02)
    sk = cf.skel
    x = positions(sk.d)
    rng = np.random.default_rng(5)
    x += rng.uniform(-0.15, 0.15, x.shape) * cf.packing.r.mean()  # a move that changes the Delaunay topology
    x = np.clip(x, 1e-5, 4e-3 - 1e-5)
    set_positions(sk.d, x)
    before = cf.fd.stored_mass()
    old_tris = cf.net.pore_triangle.copy()
    cf.remesh(cf._network(None))
    after = cf.fd.stored_mass()
    assert cf.net.pore_triangle.shape != old_tris.shape or not np.array_equal(cf.net.pore_triangle, old_tris)
    for b, a in zip(before, after):
        assert abs(a - b) <= 1e-12 * b
    cf.runner.advance_to(0.05)  # the balance (stored + out - in) carries across the remesh (flow only: the
    # perturbed skeleton is not in equilibrium)
    bal = cf.runner.mass_balance()
    assert abs(bal["liquid"]["relative_error"]) < 1e-12 and abs(bal["gas"]["relative_error"]) < 1e-12
    assert cf.counters["remeshes"] == 1


def test_quasi_static_stays_close_to_rigid_for_a_stiff_skeleton(tmp_path, cfg_of):
    out = {}
    for mode in ("none", "quasi_static"):
        cfg = cfg_of([f"mechanics.mode={mode}", f"output.dir={tmp_path / mode}"])
        out[mode] = run_case(cfg, log=lambda *a, **k: None)
    a, b = out["none"]["absorbed_final_mm"], out["quasi_static"]["absorbed_final_mm"]
    assert a > 0 and abs(b - a) < 0.02 * a  # bonded concrete moves by ~1e-9 m: a weak two-way coupling
    assert out["quasi_static"]["coupling"]["geometry_updates"] > 0
    assert out["quasi_static"]["mass_balance_rel_error"] < 1e-12


def test_capillary_uptake_is_bounded_by_the_trapped_gas(tmp_path, cfg_of):
    cfg = cfg_of([f"output.dir={tmp_path}", "capillary.duration=20", "capillary.samples=8"])
    s = run_case(cfg, log=lambda *a, **k: None)
    assert s["mass_balance_rel_error"] < 1e-12
    # the sealed specimen can take in at most its gas volume, compressed to the largest pressure, plus
    # the liquid's own compression
    import h5py

    with h5py.File(tmp_path / "results.h5") as f:
        V = f["network/pore_volume"][()]
    p_max = s["pressure_max_final_Pa"]
    rho_g = p_max * cfg.fluid.gas_molar_mass / (8.314462618 * cfg.fluid.temperature)
    gas_left = s["mass_balance"]["gas"]["stored"] / rho_g  # the least volume the remaining gas can take
    bound = 0.03 * V.sum() - gas_left + 0.97 * V.sum() * cfg.fluid.liquid_compressibility * (p_max - 1e5)
    area = 4e-3 * s["depth_m"]
    assert 0 < s["absorbed_final_mm"] * 1e-3 * area <= bound * 1.0001
    assert s["time_to_full_saturation_s"] is not None and s["time_to_full_saturation_s"] < 20


def test_checkpoint_resume_gives_the_uninterrupted_result(tmp_path, cfg_of):
    full = run_case(cfg_of([f"output.dir={tmp_path / 'full'}"]), log=lambda *a, **k: None)
    calls = []

    def stop_after_first_checkpoint(msg, *a, **k):
        if str(msg).startswith("checkpoint:"):
            calls.append(msg)
            raise KeyboardInterrupt

    out = tmp_path / "cut"
    cfg = cfg_of([f"output.dir={out}", "capillary.checkpoint_minutes=1e-9"])
    cut = run_case(cfg, log=stop_after_first_checkpoint)
    assert cut["sorptivity_mm_per_sqrt_min"] is None  # the tiny case skips the sorptivity stage
    assert cut["status"] == "interrupted" and calls and (out / "checkpoint.h5").exists()
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    cfg = cfg_of([f"output.dir={out}", "capillary.checkpoint_minutes=1e-9"])
    resumed = run_case(cfg, log=lambda *a, **k: None, resume=True)
    assert resumed["status"] == "completed" and not (out / "checkpoint.h5").exists()
    for k in ("absorbed_final_mm", "mean_saturation_final", "steps"):
        assert resumed[k] == pytest.approx(full[k], rel=1e-9), k


def test_resume_with_another_config_is_refused(tmp_path):
    from dempore_warp.checkpoint import Checkpointer, write_state

    write_state(tmp_path / "checkpoint.h5", {"config": "a"})
    with pytest.raises(ValueError, match="another config"):
        Checkpointer(tmp_path / "checkpoint.h5", "b", resume=True)
    with pytest.raises(ValueError, match="no checkpoint"):
        Checkpointer(tmp_path / "none.h5", "b", resume=True)


def test_resume_with_another_packing_is_refused(tmp_path):
    """One config, another packing (a generated one follows the BLAS kernels): refused by name."""
    from dempore_warp.checkpoint import Checkpointer, write_state

    write_state(tmp_path / "checkpoint.h5", {"config": "a", "packing": "0123"})
    with pytest.raises(ValueError, match="fingerprint 0123.*gives 4567"):
        Checkpointer(tmp_path / "checkpoint.h5", "a", resume=True, packing="4567")
    assert Checkpointer(tmp_path / "checkpoint.h5", "a", resume=True, packing="0123").resumed


def test_divergence_names_step_vp_and_quantity(cfg_of):
    from dempore_warp.experiments.flowcase import check_state
    from dempore_warp.flow import build_flow
    from dempore_warp.scene import flow_params, make_network

    cfg = cfg_of()
    net = make_network(cfg, make_packing(cfg.specimen))
    m, d = build_flow(net, flow_params(cfg, {}, 1e5, 0.97))
    q = d.vp_pressure.numpy()
    q[7] = 5e9
    d.vp_pressure.assign(q)
    with pytest.raises(RuntimeError, match=r"step 12: pressure of VP 7 .* beyond"):
        check_state(m, d, "step 12")
    q[7] = np.nan
    d.vp_pressure.assign(q)
    with pytest.raises(RuntimeError, match="pressure of VP 7 is nan"):
        check_state(m, d, "step 12")


def test_dynamic_mode_follows_the_rigid_run_on_a_short_window(tmp_path, cfg_of):
    out = {}
    for mode in ("none", "dynamic"):
        cfg = cfg_of(
            [
                f"mechanics.mode={mode}",
                f"output.dir={tmp_path / mode}",
                "capillary.duration=5e-4",
                "capillary.map_times=[5e-4]",
                "mechanics.coupling_interval=200",
            ]
        )
        out[mode] = run_case(cfg, log=lambda *a, **k: None)
    a, b = out["none"]["absorbed_final_mm"], out["dynamic"]["absorbed_final_mm"]
    assert a > 0 and abs(b - a) < 0.05 * a  # the flow steps differ (dt = 200 DEM steps), not the physics
    c = out["dynamic"]["coupling"]
    dt_dem = 3.0e-8  # about (dem.dt: null): 5e-4 s in couplings of 200 DEM steps
    assert abs(c["dem_steps"] - 5e-4 / dt_dem) < 0.15 * 5e-4 / dt_dem and c["dem_steps"] % 200 == 0
    assert c["geometry_updates"] == c["dem_steps"] // 200
    assert out["dynamic"]["mass_balance_rel_error"] < 1e-12


def test_uptake_time_of_an_exponential_approach():
    from dempore_warp.experiments.capillary import uptake_time

    t = np.linspace(0, 50, 2001)
    a = 1 - np.exp(-t / 4.0)
    assert uptake_time(t, a / a[-1], 0.99) == pytest.approx(4.0 * np.log(100), abs=0.03)
    assert uptake_time(t[:200], np.sqrt(t[:200]), 0.99) is None  # still rising: not complete
    tc = np.linspace(0, 50, 51)  # 1 s samples: the crossing lies between two of them
    ac = 1 - np.exp(-tc / 4.0)
    assert uptake_time(tc, ac / ac[-1], 0.99) == pytest.approx(4.0 * np.log(100), abs=0.05)  # grid: 19


def test_gas_replaced_time_of_an_exponential_filling():
    from dempore_warp.experiments.capillary import first_crossing, gas_replaced

    # a specimen from s0 = 0.7 filling towards 1 as 1 - 0.3 exp(-t / tau): half its gas is replaced
    # at t = tau ln 2, whatever the sampling (linear between samples)
    tau = 6.0
    for t in (np.linspace(0, 60, 3001), 60 * (np.arange(31) / 30) ** 2):
        s = 1.0 - 0.3 * np.exp(-t / tau)
        r = gas_replaced(s)
        assert r[0] == 0.0 and r[-1] == pytest.approx(1 - np.exp(-60 / tau))
        assert first_crossing(t, r, 0.5) == pytest.approx(tau * np.log(2), rel=2e-2)
    assert first_crossing(t, r, 0.9999999) is None  # never reached
    assert np.all(gas_replaced(np.ones(5)) == 0.0)  # a specimen that starts full has no gas to replace


def test_horizontal_load_turns_the_specimen_and_its_water_face(cfg_of):
    from dempore_warp.experiments.capillary import load_frame

    cfg = cfg_of()
    pk = make_packing(cfg.specimen)
    turned, inlet = load_frame(pk, "horizontal", "bottom")
    assert inlet == "left"
    np.testing.assert_array_equal(turned.x, pk.y)
    from dempore_warp.driver import make_network

    a, b = make_network(cfg, pk), make_network(cfg, turned)
    assert b.pore_volume.sum() == pytest.approx(a.pore_volume.sum(), rel=1e-9)  # a mirror keeps every volume
    assert load_frame(pk, "vertical", "bottom") == (pk, "bottom")


def test_held_load_closes_the_loaded_contacts_by_the_aperture_law(cfg_of):
    from dempore_warp.coupling.geometry import skeleton_network
    from dempore_warp.coupling.skeleton import Skeleton
    from dempore_warp.dem.snapshot import contact_pairs
    from dempore_warp.network import virtual_aperture

    cfg = cfg_of(["load.stress=10e6"])
    pk = make_packing(cfg.specimen)
    sk = Skeleton(cfg, pk)
    held = sk.preload(10e6, log=lambda *a, **k: None)
    assert held == pytest.approx(10e6, rel=0.1)
    x, y = sk.centres()
    params = network_params(cfg)
    net = skeleton_network(params, pk, run_depth(cfg, pk), x, y, sk.contact_state())
    # independent: the DEM's own contact table, sigma = F_n / (pi R_min^2), the exponential law
    c = contact_pairs(sk.m, sk.d)
    fn = {(int(i), int(j)): float(v) for i, j, v in zip(c["i"], c["j"], c["fn"])}
    n = pk.n
    sel = net.throat_virtual & (net.throat_spheres < n).all(1)
    ta, tb = net.throat_spheres[sel, 0], net.throat_spheres[sel, 1]
    sigma = np.array([max(fn.get((int(a), int(b_)), 0.0), 0.0) for a, b_ in zip(ta, tb)])
    sigma /= np.pi * np.minimum(pk.r[ta], pk.r[tb]) ** 2
    np.testing.assert_allclose(net.throat_aperture[sel], virtual_aperture(sigma, params), rtol=1e-12)
    assert np.mean(net.throat_aperture[sel] < 0.5 * params.h0) > 0.2  # the load closes many channels


def test_resume_keeps_the_sorptivity_stage(tmp_path, cfg_of):
    extra = [
        "capillary.sorptivity_test=true",
        "sorptivity.duration=0.5",
        "sorptivity.samples=6",
        "sorptivity.map_times=[0.5]",
        "sorptivity.fit_start=0.0",
        f"output.dir={tmp_path}",
        "capillary.checkpoint_minutes=1e-9",
    ]

    def stop(msg, *a, **k):
        if str(msg).startswith("checkpoint:"):
            raise KeyboardInterrupt

    first = run_case(cfg_of(extra), log=stop)
    assert first["status"] == "interrupted" and first["sorptivity_mm_per_sqrt_min"] > 0
    resumed = run_case(cfg_of(extra), log=lambda *a, **k: None, resume=True)
    assert resumed["sorptivity_mm_per_sqrt_min"] == first["sorptivity_mm_per_sqrt_min"]


def test_resume_of_a_test_without_checkpoints_is_refused():
    cfg = load_config("configs/uniaxial_mortar.yaml")
    with pytest.raises(ValueError, match="only capillary runs write checkpoints"):
        run_case(cfg, log=lambda *a, **k: None, resume=True)


def test_capillary_run_writes_a_paraview_series(tmp_path, cfg_of):
    import xml.etree.ElementTree as ET

    import pyvista as pv

    cfg = cfg_of([f"output.dir={tmp_path}", "output.vtk=true", "capillary.map_times=[0.5,1]"])
    run_case(cfg, log=lambda *a, **k: None)
    root = ET.parse(tmp_path / "vtk" / "capillary_mortar.pvd").getroot()
    sets = root.findall(".//DataSet")
    assert sorted({float(s.get("timestep")) for s in sets}) == pytest.approx([0.5, 1.0])
    assert {s.get("part") for s in sets} == {"0", "1", "2"}
    import h5py

    with h5py.File(tmp_path / "results.h5") as f:
        sat = f["maps/t_1/saturation"][()]
    pores = pv.read(tmp_path / "vtk" / [s.get("file") for s in sets if s.get("part") == "1"][-1])
    np.testing.assert_array_equal(pores.cell_data["saturation"], sat)  # the same field as the HDF5 map


def test_reynolds_stop_names_the_channel(tmp_path, cfg_of):
    cfg = cfg_of([f"output.dir={tmp_path}", "flow.reynolds_stop=true", "flow.reynolds_limit=1e-12"])
    with pytest.raises(RuntimeError, match=r"step \d+, t = .*Reynolds number of channel \d+ \(VPs \d+-\d+\)"):
        run_case(cfg, log=lambda *a, **k: None)
    assert not (tmp_path / "summary.json").exists()  # no half-written results
