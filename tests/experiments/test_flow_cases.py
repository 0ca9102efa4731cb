"""The flow test cases end to end (permeability, sorptivity, calibrate) on small specimens, each
checked against an independent computation."""

import json

import numpy as np
import pytest
import scipy.sparse as sp
import yaml
from scipy.sparse.linalg import spsolve

from dempore_warp.calibrate import calibrate
from dempore_warp.cli import main
from dempore_warp.config import load_config
from dempore_warp.driver import make_network, make_packing
from dempore_warp.experiments.permeability import steady_permeability
from dempore_warp.experiments.sorptivity import fit_sorptivity
from dempore_warp.network import BOTTOM, TOP

TINY = ["specimen.width=0.003", "specimen.height=0.003", "specimen.n_spheres=30"]


def _cfg(path, extra=()):
    return load_config(path, TINY + list(extra))


def _laplacian_kappa(net, mu, dP=3e6):
    """Incompressible steady kappa of the same conductances (bottom at dP, top at 0), scipy."""
    n = net.n_pores
    c = net.throat_conns
    G = net.depth * net.throat_aperture**3 / (12 * mu * net.throat_length)
    bs, bp = net.boundary_side, net.boundary_pore
    o = (bs == BOTTOM) | (bs == TOP)
    Gf = (net.depth * net.boundary_aperture**3 / (12 * mu * net.boundary_length))[o]
    pf = np.where(bs[o] == BOTTOM, dP, 0.0)
    fp = bp[o]
    rows = np.r_[c[:, 0], c[:, 1], c[:, 0], c[:, 1], fp]
    cols = np.r_[c[:, 0], c[:, 1], c[:, 1], c[:, 0], fp]
    A = sp.csr_matrix((np.r_[G, G, -G, -G, Gf], (rows, cols)), shape=(n, n))
    p = spsolve(A.tocsc(), np.bincount(fp, weights=Gf * pf, minlength=n))
    Q = float(np.sum((Gf * (p[fp] - pf))[bs[o] == TOP]))
    return mu * Q * net.height / (net.width * net.depth * dP)


@pytest.mark.parametrize("porosity", [0.05, 0.20])
def test_permeability_equals_independent_laplacian_solve(porosity):
    cfg = _cfg("configs/permeability_p05.yaml", [f"specimen.porosity={porosity}", "network.ch=2"])
    packing = make_packing(cfg.specimen)
    res, (net, m, d) = steady_permeability(cfg, packing, 2.0, log=lambda *a: None)
    ref = _laplacian_kappa(make_network(cfg, packing, ch=2.0), cfg.fluid.liquid_viscosity)
    # the model's liquid is compressible (c_l dP ~ 3e-4): kappa within 1e-3 of the incompressible one
    assert res["permeability_m2"] == pytest.approx(ref, rel=1e-3)
    assert res["steady_mismatch"] < 1e-4
    assert abs(res["mass_balance_rel_error"]) < 1e-10
    assert res["max_reynolds"] > 0


def test_permeability_cli_sweep_summary_and_plot(tmp_path):
    out = tmp_path / "perm"
    args = ["run", "configs/permeability_p05.yaml", "--quiet", "--out", str(out), "--set", "network.ch=[1, 4]"]
    for s in TINY:
        args += ["--set", s]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    rows = s["permeability_m2"]
    assert [r["ch"] for r in rows] == [1.0, 4.0]
    assert all(set(r) == {"ch", "permeability_m2", "flow_rate_m3_per_s"} for r in rows)
    # kappa = mu Q L / (A dP): the reported rate and permeability agree
    cfg = _cfg("configs/permeability_p05.yaml")
    A = cfg.specimen.width * s["depth_m"]
    for r in rows:
        k = cfg.fluid.liquid_viscosity * r["flow_rate_m3_per_s"] * cfg.specimen.height / (A * 3e6)
        assert r["permeability_m2"] == pytest.approx(k, rel=1e-12)
    assert (out / "permeability.png").stat().st_size > 10_000


def test_sorptivity_fit_recovers_slope():
    t = np.linspace(0, 90, 40)
    i = (0.4 * np.sqrt(t / 60) + 0.01) * 1e-3  # m
    front = np.where(t < 60, t / 60 * 0.008, 0.0095)
    S, c, sel = fit_sorptivity(t, i, front, 0.01, fit_start=1.0, front_fraction=0.9)
    assert S == pytest.approx(0.4, rel=1e-9) and c == pytest.approx(0.01, rel=1e-6)
    assert not sel[t > 60].any() and not sel[t < 1].any()


def test_sorptivity_short_run(tmp_path):
    out = tmp_path / "sorp"
    args = [
        "run",
        "configs/sorptivity_mortar.yaml",
        "--quiet",
        "--out",
        str(out),
        "--set",
        "sorptivity.duration=0.01",
        "--set",
        "sorptivity.samples=8",
        "--set",
        "sorptivity.map_times=[0.005, 0.01]",
        "--set",
        "sorptivity.fit_start=0",
    ]
    for s in TINY:
        args += ["--set", s]
    assert main(args) == 0
    s = json.loads((out / "summary.json").read_text())
    assert abs(s["mass_balance_rel_error"]) < 1e-10
    assert s["absorbed_final_mm"] > 0 and np.isfinite(s["sorptivity_mm_per_sqrt_min"])
    assert 0 < s["pc_max_Pa"] <= s["pc_max_network_Pa"] * (1 + 1e-12)
    import h5py

    with h5py.File(out / "results.h5") as f:
        i = f["curve/absorbed_m"][()]
        assert np.all(np.diff(i) >= -1e-15) and len(i) == 1 + 8 + 1  # t = 0, 8 samples, the map at 0.005 s
        for k in f["maps"]:
            sat = f["maps"][k]["saturation"][()]
            assert np.all((sat >= 0) & (sat <= 1))
    for png in ("sorptivity.png", "liquid_fraction.png"):
        assert (out / png).stat().st_size > 10_000


def test_an_interrupted_sorptivity_reports_the_state_it_reached(tmp_path, monkeypatch):
    """A Ctrl-C before the first sample: the summary's absorbed depth is the liquid taken up by
    then (the mass balance's inflow over rho0 x the inlet's area), not the t = 0 sample's zero."""
    from dempore_warp.experiments import flowcase

    calls = {"n": 0}
    advance = flowcase.SchemeRunner.advance_to

    def cut(self, t, callback=None):
        calls["n"] += 1
        if calls["n"] == 1:  # part of the way to the first sample, then the interrupt
            advance(self, 0.5 * t, callback)
            raise KeyboardInterrupt
        return advance(self, t, callback)

    monkeypatch.setattr(flowcase.SchemeRunner, "advance_to", cut)
    out = tmp_path / "sorp"
    args = [
        "run",
        "configs/sorptivity_mortar.yaml",
        "--quiet",
        "--out",
        str(out),
        "--set",
        "sorptivity.duration=0.01",
        "--set",
        "sorptivity.samples=8",
        "--set",
        "sorptivity.map_times=[0.01]",
    ]
    for s in TINY:
        args += ["--set", s]
    assert main(args) == 130
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["simulated_time_s"] > 0
    inflow = s["mass_balance"]["liquid"]["inflow"] - s["mass_balance"]["liquid"]["outflow"]
    cfg = load_config("configs/sorptivity_mortar.yaml", overrides=TINY)
    area = s["depth_m"] * cfg.specimen.width
    assert s["absorbed_final_mm"] > 0
    assert s["absorbed_final_mm"] == pytest.approx(inflow / cfg.fluid.liquid_density / area * 1e3, rel=1e-6)


def test_calibrate_recovers_a_known_h0(tmp_path):
    base = tmp_path / "perm.yaml"
    raw = yaml.safe_load(open("configs/permeability_p05.yaml"))
    raw["specimen"].update(width=0.003, height=0.003, n_spheres=30)
    raw["network"]["ch"] = 1.0
    base.write_text(yaml.safe_dump(raw))
    cfg = load_config(base, ["network.h0=2.0e-6"])
    target, _ = steady_permeability(cfg, make_packing(cfg.specimen), 1.0, log=lambda *a: None)
    res = calibrate(
        base,
        f"permeability={target['permeability_m2']!r}",
        param="network.h0",
        bracket=(1e-6, 3.25e-6),
        out=tmp_path / "cal.yaml",
        log=lambda *a: None,
    )
    assert res["value"] == pytest.approx(2.0e-6, rel=2e-3)
    cal = load_config(tmp_path / "cal.yaml")
    assert cal.network.h0 == pytest.approx(2.0e-6, rel=2e-3)
    # a target out of reach is refused with the metric's range
    with pytest.raises(RuntimeError, match="not reached"):
        calibrate(
            base,
            "permeability=1e-30",
            param="network.h0",
            bracket=(1e-6, 3.25e-6),
            out=tmp_path / "x.yaml",
            log=lambda *a: None,
        )
    assert not (tmp_path / "x.yaml").exists()


def test_batched_permeability_is_each_specimens_own_run():
    """Three specimens (two seeds of different depth t_z, two aperture factors) as one flow model
    (the disjoint union of their networks): each one's kappa is its own incompressible Laplacian
    kappa (scipy, its own network and t_z) and its own single run's, and the union's conductances
    are each world's own."""
    from dempore_warp.experiments.permeability import steady_permeability_batch
    from dempore_warp.network import hydraulic_conductance
    from dempore_warp.network_union import union_networks

    cfgs = [_cfg("configs/permeability_p05.yaml", [f"specimen.seed={s}"]) for s in (1, 2, 2)]
    chs = [2.0, 2.0, 6.0]
    packs = [make_packing(c.specimen) for c in cfgs]
    nets = [make_network(c, p, ch=ch) for c, p, ch in zip(cfgs, packs, chs)]
    assert nets[0].depth != nets[1].depth  # t_z follows each seed's mean radius
    un = union_networks(nets)
    mu = cfgs[0].fluid.liquid_viscosity
    G, Gf = hydraulic_conductance(un.net, mu)
    for k, net in enumerate(nets):
        g, gf = hydraulic_conductance(net, mu)
        np.testing.assert_allclose(G[un.throat_world == k], g, rtol=1e-14)
        np.testing.assert_allclose(Gf[un.face_world == k], gf, rtol=1e-14)
    # no channel joins two worlds
    assert np.all(un.pore_world[un.net.throat_conns[:, 0]] == un.pore_world[un.net.throat_conns[:, 1]])
    res, _, _ = steady_permeability_batch(cfgs, packs, chs, log=lambda *a: None)
    kappas = [r["permeability_m2"] for r in res]
    assert kappas[2] > 1.05 * kappas[1]  # ch matters (+11 %): the worlds are not copies of one another
    for k, (cfg, pack, ch, net) in enumerate(zip(cfgs, packs, chs, nets)):
        assert res[k]["steady"] and res[k]["batch_specimens"] == 3
        assert kappas[k] == pytest.approx(_laplacian_kappa(net, mu), rel=1e-3)
        alone, _ = steady_permeability(cfg, pack, ch, log=lambda *a: None)
        assert kappas[k] == pytest.approx(alone["permeability_m2"], rel=3e-4)  # both steady to 1e-4
    assert abs(res[0]["mass_balance_rel_error"]) < 1e-10


def test_batched_permeability_refuses_specimens_that_differ_in_the_fluid():
    from dempore_warp.experiments.permeability import steady_permeability_batch

    cfgs = [
        _cfg("configs/permeability_p05.yaml"),
        _cfg("configs/permeability_p05.yaml", ["fluid.liquid_viscosity=2e-3"]),
    ]
    with pytest.raises(ValueError, match="'fluid'.*specimen 1"):
        steady_permeability_batch(cfgs, [make_packing(c.specimen) for c in cfgs], [1.0, 1.0], log=lambda *a: None)


def test_permeability_sweep_and_seed_mean_calibration_run_batched(tmp_path, capsys):
    """`sweep` over seeds x network.h0 on a permeability config: one batched flow model whose
    rows are each specimen's own Laplacian kappa; `calibrate --seeds` recovers the h0 whose
    geometric seed mean of kappa (from single runs) is its target."""
    from dempore_warp.sweep import batch_configs, run_batched

    base = tmp_path / "perm.yaml"
    raw = yaml.safe_load(open("configs/permeability_p05.yaml"))
    raw["specimen"].update(width=0.003, height=0.003, n_spheres=30)
    raw["network"]["ch"] = 1.0
    base.write_text(yaml.safe_dump(raw))
    out = tmp_path / "sweep"
    assert (
        main(["sweep", str(base), "--seeds", "1-2", "--param", "network.h0=1e-6,2e-6", "--quiet", "--out", str(out)])
        == 0
    )
    res = json.loads((out / "sweep.json").read_text())
    assert [(r["network.h0"], r["seed"]) for r in res["runs"]] == [(1e-6, 1), (1e-6, 2), (2e-6, 1), (2e-6, 2)]
    cfgs, _ = batch_configs(raw, ".", [1, 2], ("network.h0", [1e-6, 2e-6]))
    for r, cfg in zip(res["runs"], cfgs):
        assert r["steady"]
        ref = _laplacian_kappa(make_network(cfg, make_packing(cfg.specimen), ch=1.0), cfg.fluid.liquid_viscosity)
        assert r["permeability_m2"] == pytest.approx(ref, rel=1e-3)
    for st, h0 in zip(res["stats"], (1e-6, 2e-6)):
        ks = [r["permeability_m2"] for r in res["runs"] if r["network.h0"] == h0]
        assert st["permeability_mean_m2"] == pytest.approx(np.mean(ks), rel=1e-12)
        assert st["permeability_geomean_m2"] == pytest.approx(np.sqrt(ks[0] * ks[1]), rel=1e-12)
    assert (out / "sweep.csv").read_text().count("\n") == 5
    # a key the config schema does not know
    assert (
        main(["sweep", str(base), "--seeds", "1-2", "--param", "network.h00=1e-6", "--quiet", "--out", str(out)]) == 2
    )
    assert "did you mean 'h0'" in capsys.readouterr().err

    singles = [
        steady_permeability(c, make_packing(c.specimen), 1.0, log=lambda *a: None)[0]["permeability_m2"]
        for c in batch_configs(raw, ".", [1, 2], ("network.h0", [1.7e-6]))[0]
    ]
    goal = float(np.sqrt(singles[0] * singles[1]))
    cal = calibrate(
        base,
        f"permeability={goal!r}",
        param="network.h0",
        bracket=(1e-6, 3.25e-6),
        out=tmp_path / "cal.yaml",
        log=lambda *a: None,
        seeds=[1, 2],
    )
    assert cal["value"] == pytest.approx(1.7e-6, rel=3e-3)
    assert "geometric mean over seeds 1..2" in (tmp_path / "cal.yaml").read_text()
    assert len(run_batched(cfgs[:2], batch=1, log=lambda *a: None)) == 2  # --batch 1: one model each


def test_permeability_with_wide_channels_is_steady_at_its_laplacian_kappa():
    """The paper's p = 20 % specimen at ch = 20 (apertures up to 0.16 mm): its rates are those the
    steps applied. Re-evaluated at the state after a step, they carried Newton's residual times
    a huge conductance: the run never got steady (outflow -3.8e-7 kg/s, Re 51 after 10 s)."""
    cfg = load_config("configs/permeability_p20.yaml", ["network.ch=20"])
    packing = make_packing(cfg.specimen)
    net = make_network(cfg, packing, ch=20.0)
    assert net.throat_aperture.max() > 1e-4
    res, _ = steady_permeability(cfg, packing, 20.0, log=lambda *a: None)
    assert res["steady"] and res["simulated_time_s"] < 0.1
    assert res["permeability_m2"] == pytest.approx(_laplacian_kappa(net, cfg.fluid.liquid_viscosity), rel=1e-3)
    # Re = 2 |M| / (mu t_z) of the steady flow: the whole flow through one channel bounds it
    assert res["max_reynolds"] <= 2 * res["outflow_kg_per_s"] / (cfg.fluid.liquid_viscosity * net.depth) * 1.001
