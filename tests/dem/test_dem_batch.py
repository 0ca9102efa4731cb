"""Batched specimens: many independent worlds in one DEM model.

Oracles: each world of a batch follows the same trajectory as the specimen run alone (to
round-off, until the first bond breaks, after which brittle failure amplifies round-off — a shift
of 1e-15 m already moves a small specimen's peak by percent); contacts never join two worlds;
the sweep's statistics are those of its own runs; the batched calibration hits its target when
the calibrated value is run again.
"""

import json

import numpy as np
import pytest

from dempore_warp.config import load_config
from dempore_warp.dem.build import DemParams, SpecimenInput, build_dem_batch
from dempore_warp.dem.snapshot import contact_pairs, snapshots
from dempore_warp.driver import make_packing
from dempore_warp.experiments.uniaxial import run_uniaxial, run_uniaxial_batch

SMALL = [
    "specimen.n_spheres=60",
    "specimen.width=3e-3",
    "specimen.height=3e-3",
    "dem.dt=2.5e-8",
    "uniaxial.strain_rate=5",
    "uniaxial.record_every=100",
]


def _cfg(seed, *extra):
    return load_config("configs/uniaxial_mortar.yaml", SMALL + [f"specimen.seed={seed}", *extra])


@pytest.fixture(scope="module")
def batch_and_singles():
    agg = ["specimen.kind=aggregate", "specimen.aggregate_size=1.2e-3", "specimen.aggregate_spheres=5"]
    # world 0 plain, worlds 1 and 2 with a rigid aggregate (clump ids and members shifted), world 2 weaker
    cfgs = [_cfg(1), _cfg(2, *agg), _cfg(3, *agg, "dem.tensile_strength=14e6")]
    packs = [make_packing(c.specimen) for c in cfgs]
    singles = [run_uniaxial(c, p, log=lambda *a: None)[:2] for c, p in zip(cfgs, packs)]
    batch, md = run_uniaxial_batch(cfgs, packs, log=lambda *a: None)
    return singles, batch, md


def test_each_world_follows_its_single_run_until_bonds_break(batch_and_singles):
    singles, batch, (m, _) = batch_and_singles
    assert m.n_clumps == 2 and m.clump_of.numpy().max() == 1
    # rtol: offsets cost a few bits of position; a rigid aggregate's frictional interface (stick-slip
    # before any bond breaks) amplifies that round-off, an indexing error would be O(1)
    for k, ((s_sum, s_curve), (b_sum, b_curve, _)) in enumerate(zip(singles, batch)):
        assert b_sum["bonds_initial"] == s_sum["bonds_initial"]
        assert b_sum["dt_s"] == s_sum["dt_s"]
        n = min(len(s_curve["step"]), len(b_curve["step"]))
        intact = np.flatnonzero((s_curve["broken_bonds"][:n] == 0) & (b_curve["broken_bonds"][:n] == 0))
        assert len(intact) >= 5  # the elastic branch is compared, not just its first record
        k = intact[-1] + 1
        np.testing.assert_array_equal(b_curve["step"][:k], s_curve["step"][:k])
        np.testing.assert_allclose(
            b_curve["stress"][:k], s_curve["stress"][:k], rtol=1e-6 if k == 0 else 1e-3, atol=1e-3
        )
        # after breakage: the same brittle specimen, peaks within the round-off chaos of small specimens
        assert b_sum["peak_stress_Pa"] == pytest.approx(s_sum["peak_stress_Pa"], rel=0.15)
    # the weaker bonds of world 2 give a lower peak than the same packing family at 28 MPa
    assert batch[2][0]["peak_stress_Pa"] < max(batch[0][0]["peak_stress_Pa"], batch[1][0]["peak_stress_Pa"])


def test_contacts_never_join_two_worlds_and_snapshots_are_local(batch_and_singles):
    _, batch, (m, d) = batch_and_singles
    world = m.world.numpy()
    c = contact_pairs(m, d)
    assert len(c["i"]) > 0
    np.testing.assert_array_equal(world[c["i"]], world[c["j"]])
    for k, snap in enumerate(snapshots(m, d)):
        n_k = m.world_start[k + 1] - m.world_start[k]
        assert len(snap["x"]) == n_k
        assert snap["contact_i"].max() < n_k and snap["contact_j"].max() < n_k
        # local coordinates: inside the specimen's own box (give or take fragments at its sides)
        assert snap["y"].min() >= snap["plate_y"][0] - 1e-12 and snap["y"].max() <= snap["plate_y"][1] + 1e-12
        assert -0.5 * m.world_width[k] < snap["x"].mean() < 1.5 * m.world_width[k]
    assert all(s["status"] == "completed" for s, _, _ in batch)


def test_a_batch_refuses_to_vary_a_shared_constant():
    c1, c2 = _cfg(1), _cfg(2, "dem.damping=0.3")
    specs = [
        SpecimenInput(p.x, p.y, p.r, p.clump, p.width, p.height, p.phase)
        for p in (make_packing(c1.specimen), make_packing(c2.specimen))
    ]
    with pytest.raises(ValueError, match="dem.damping"):
        build_dem_batch(specs, [DemParams.from_config(c1.dem), DemParams.from_config(c2.dem)])


def test_sweep_cli_writes_seed_statistics(tmp_path, capsys):
    from dempore_warp.cli import main

    args = ["sweep", "configs/uniaxial_mortar.yaml", "--seeds", "1-3", "--quiet", "--out", str(tmp_path)]
    for s in SMALL:
        args += ["--set", s]
    assert main(args) == 0
    res = json.loads((tmp_path / "sweep.json").read_text())
    peaks = np.array([r["peak_stress_Pa"] for r in res["runs"]])
    assert [r["seed"] for r in res["runs"]] == [1, 2, 3]
    assert len({r["specimen_fingerprint"] for r in res["runs"]}) == 3  # three seeds, three packings
    assert res["stats"][0]["peak_stress_mean_Pa"] == pytest.approx(peaks.mean(), rel=1e-12)
    assert res["stats"][0]["peak_stress_std_Pa"] == pytest.approx(peaks.std(ddof=1), rel=1e-12)
    assert (tmp_path / "sweep.csv").read_text().count("\n") == 4
    assert main(args[:-2] + ["--out", str(tmp_path), "--param", "dem.dampng=0.1,0.2"]) == 2
    assert "did you mean 'damping'" in capsys.readouterr().err


def test_batched_calibration_hits_the_seed_mean(tmp_path):
    from dempore_warp.calibrate import calibrate
    from dempore_warp.sweep import batch_configs, run_batched

    import yaml

    raw = yaml.safe_load(open("configs/uniaxial_mortar.yaml"))
    seeds = [1, 2]
    goal = 60e6
    res = calibrate(
        "configs/uniaxial_mortar.yaml",
        f"peak_stress={goal:g}",
        "dem.tensile_strength",
        bracket=(10e6, 40e6),
        overrides=SMALL,
        out=tmp_path / "cal.yaml",
        log=lambda *a: None,
        rtol=0.3,
        seeds=seeds,
    )
    assert 10e6 < res["value"] < 40e6
    # the calibrated value, run again as a batch of the same seeds: its mean is near the target
    cfgs, _ = batch_configs(raw, ".", seeds, ("dem.tensile_strength", [res["value"]]), SMALL)
    mean = np.mean([s["peak_stress_Pa"] for s in run_batched(cfgs, log=lambda *a: None)])
    assert mean == pytest.approx(goal, rel=0.15)
    assert "tensile_strength" in (tmp_path / "cal.yaml").read_text()
