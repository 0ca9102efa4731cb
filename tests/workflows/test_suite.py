"""A suite (configs/paper.yaml's format) end to end on tiny cases: the cases' folders, a scene's
comparison plot and order check, and report.md's table against values read back from the runs."""

import json
from pathlib import Path

import yaml

from dempore_warp.cli import main

TINY = {
    "specimen.n_spheres": 80,
    "specimen.width": 4e-3,
    "specimen.height": 4e-3,
    "capillary.sorptivity_test": False,
    "capillary.duration": 2.0,
    "capillary.samples": 6,
    "capillary.map_times": [2.0],
    "output.vtk": False,
}


def test_suite_runs_cases_and_scenes_and_writes_the_report(tmp_path):
    suite = {
        "suite": "tiny",
        "cases": [{"config": "capillary_mortar.yaml", "set": TINY}],
        "scenes": [
            {
                "name": "gas",
                "target": "T13",
                "config": "capillary_mortar.yaml",
                "set": TINY,
                "expect": {"metric": "absorbed_final_mm", "increasing": ["3 %", "30 %"]},
                "variants": [
                    {"label": "3 %", "set": {"capillary.initial_saturation": 0.97}},
                    {"label": "30 %", "set": {"capillary.initial_saturation": 0.7}},
                ],
            }
        ],
    }
    from pathlib import Path

    cfg_dir = Path(__file__).resolve().parents[2] / "configs"
    path = tmp_path / "suite.yaml"
    # the suite's config paths are relative to the suite file: point them at configs/
    for e in suite["cases"] + suite["scenes"]:
        e["config"] = str(cfg_dir / e["config"])
    path.write_text(yaml.safe_dump(suite))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "capillary_mortar" / "summary.json").read_text())
    a = [json.loads((out / "gas" / v / "summary.json").read_text())["absorbed_final_mm"] for v in ("3__", "30__")]
    assert a[1] > a[0] > 0  # more gas to displace: more liquid taken up
    report = (out / "report.md").read_text()
    assert f"{s['pc_max_Pa'] / 1e6:.4g} MPa" in report
    assert f"{a[0]:.4g}, {a[1]:.4g} | yes" in report
    assert (out / "gas" / "comparison.png").stat().st_size > 1000
    # suite_summary.json holds the same table for scripts: the scene's order and the case's P_c,max
    rows = json.loads((out / "suite_summary.json").read_text())["targets"]
    t13 = next(r for r in rows if r["target"] == "T13")
    assert t13["measured"] == f"{a[0]:.4g}, {a[1]:.4g}" and t13["met"] == "yes"
    t10 = next(r for r in rows if r["target"] == "T10")
    assert t10["measured"] == f"{s['pc_max_Pa'] / 1e6:.4g} MPa" and t10["met"] == _band_met(
        s["pc_max_Pa"], 3.06e6, 4.14e6
    )
    # the same suite in two worker processes: the same numbers, the same report rows
    out2 = tmp_path / "out2"
    assert main(["run", str(path), "--out", str(out2), "--quiet", "--jobs", "2"]) == 0
    a2 = [json.loads((out2 / "gas" / v / "summary.json").read_text())["absorbed_final_mm"] for v in ("3__", "30__")]
    assert a2 == a
    assert f"{a[0]:.4g}, {a[1]:.4g} | yes" in (out2 / "report.md").read_text()


def _band_met(v, lo, hi):
    return "yes" if lo <= v <= hi else "no"


def test_suite_refuses_a_bad_entry_before_any_work(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"suite": "bad", "cases": [{"config": "nope.yaml"}]}))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "cases[0].config" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_report_flags_a_permeability_run_that_never_got_steady(tmp_path):
    """A Darcy run still unsteady at permeability.max_time (its outflow may even be negative, as
    p = 20 %, ch = 20 was when its rates were re-evaluated at the state) is shown as such and never
    'met'."""
    from dempore_warp.config import load_config
    from dempore_warp.report import write_report

    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "permeability_p20.yaml")
    cfg.output.dir = str(tmp_path / "permeability_p20")  # where the suite puts a case (its figures)
    runs = [
        {"ch": 1.0, "permeability_m2": 1.6e-16, "steady": True},
        {
            "ch": 20.0,
            "permeability_m2": 4e-13,
            "steady": False,
            "simulated_time_s": 10.0,
            "inflow_kg_per_s": 5.1e-7,
            "outflow_kg_per_s": -3.8e-7,
        },
    ]
    summary = {
        "test": "permeability",
        "status": "completed",
        "runs": runs,
        "permeability_m2": [{k: r[k] for k in ("ch", "permeability_m2")} for r in runs],
    }
    path = tmp_path / "report.md"
    write_report(path, [(cfg, summary)], [], 1.0)
    rows = [line for line in path.read_text().splitlines() if line.startswith("| T5")]
    ch1 = next(r for r in rows if "ch = 1 " in r)
    ch20 = next(r for r in rows if "ch = 20" in r)
    assert "not steady" not in ch1 and ch1.rstrip(" |").endswith("yes")
    # 4e-13 is inside T5's band (2e-13 x3), but the run never got steady: not met
    assert "not steady at 10 s" in ch20 and "-3.8e-07" in ch20 and ch20.rstrip(" |").endswith("no")


def test_the_paper_scenes_check_orders_their_own_variants_on_a_reported_metric():
    """configs/paper.yaml's scenes T12-T14: each `expect` orders labels its variants have, on a
    metric the report prints; scene_check reads 'met' as a strict increase along them, and an
    absent value as undecided."""
    from dempore_warp.report import SCENE_METRICS, scene_check

    paper = yaml.safe_load((Path(__file__).resolve().parents[2] / "configs" / "paper.yaml").read_text())
    targets = set()
    for sc in paper["scenes"]:
        exp = sc["expect"]
        labels = [v["label"] for v in sc["variants"]]
        assert set(exp["increasing"]) <= set(labels), sc["name"]
        assert exp["metric"] in SCENE_METRICS, sc["name"]
        targets.add(sc["target"])
        runs = [(lab, None, {exp["metric"]: float(k)}) for k, lab in enumerate(exp["increasing"])]
        assert scene_check(sc, runs)[2] is True
        falling = [(lab, None, {exp["metric"]: -float(k)}) for k, lab in enumerate(exp["increasing"])]
        assert scene_check(sc, falling)[2] is False
        assert scene_check(sc, [(lab, None, {}) for lab in labels])[2] is None
    assert targets == {"T12", "T13", "T14"}


SMALL_UNIAXIAL = {
    "specimen.n_spheres": 60,
    "specimen.width": 3e-3,
    "specimen.height": 3e-3,
    "dem.dt": 2.5e-8,
    "uniaxial.strain_rate": 5.0,
    "uniaxial.record_every": 100,
    "output.figures": False,
}


def test_a_uniaxial_case_with_seeds_reports_the_seed_mean(tmp_path):
    """``seeds`` runs the case and then a batched sweep of those seeds: seed_sweep.json holds each
    seed's own packing and peak, and the T1 row is their mean and sample standard deviation."""
    import numpy as np
    import pytest

    cfg_dir = Path(__file__).resolve().parents[2] / "configs"
    suite = {
        "suite": "seeds",
        "cases": [{"config": str(cfg_dir / "uniaxial_mortar.yaml"), "set": SMALL_UNIAXIAL, "seeds": "1-3"}],
    }
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(suite))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    sw = json.loads((out / "uniaxial_mortar" / "seed_sweep.json").read_text())
    one = json.loads((out / "uniaxial_mortar" / "summary.json").read_text())
    peaks = np.array(sw["peak_stress_Pa"])
    assert sw["seeds"] == [1, 2, 3] and len(set(sw["specimen_fingerprint"])) == 3
    assert sw["specimen_fingerprint"][0] == one["specimen_fingerprint"]  # seed 1 is the case's own packing
    # a batched world follows its single run until bonds break (tests/dem/test_dem_batch.py)
    assert peaks[0] == pytest.approx(one["peak_stress_Pa"], rel=0.15)
    row = next(r for r in json.loads((out / "suite_summary.json").read_text())["targets"] if r["target"] == "T1")
    assert row["quantity"] == "peak stress, mortar (3 seeds)"
    assert row["measured"].startswith(f"{peaks.mean() / 1e6:.1f} ± {peaks.std(ddof=1) / 1e6:.1f} MPa")
    assert row["met"] == _band_met(peaks.mean(), 45e6, 70e6)


def test_seeds_are_refused_on_a_test_that_does_not_batch_them(tmp_path, capsys):
    cfg = str(Path(__file__).resolve().parents[2] / "configs" / "capillary_mortar.yaml")
    for seeds, what in (("1-3", "seeds batch the uniaxial test only"), ("x", "cases[0].seeds")):
        path = tmp_path / "bad.yaml"
        case = {"config": cfg, "seeds": seeds}
        if seeds == "x":
            case["config"] = cfg.replace("capillary", "uniaxial")
        path.write_text(yaml.safe_dump({"suite": "bad", "cases": [case]}))
        assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert "cases[0].seeds" in err and what in err
        assert not (tmp_path / "o").exists()


def test_t2_follows_the_seed_means_not_seed_1():
    """Seed 1's order (mortar strongest) differs from the seed means' (aggregate > mortar > ITZ):
    with seed sweeps the T2 row is on the means."""
    from dempore_warp.report import strength_rows

    def case(one, peaks):
        mean, sd = float(np.mean(peaks)), float(np.std(peaks, ddof=1))
        return {
            "peak_stress_Pa": one,
            "seed": 1,
            "seed_sweep": {
                "seeds": list(range(1, len(peaks) + 1)),
                "peak_stress_Pa": peaks,
                "peak_stress_mean_Pa": mean,
                "peak_stress_std_Pa": sd,
            },
        }

    import numpy as np

    uni = {
        "mortar": case(70e6, [70e6, 50e6, 56e6]),
        "aggregate": case(60e6, [60e6, 62e6, 58e6]),
        "itz": case(50e6, [50e6, 52e6, 54e6]),
    }
    rows = strength_rows(uni)
    t2 = next(r for r in rows if r[0] == "T2")
    assert t2[1] == "strength order (mean of 3 seeds)"
    assert t2[4] == "aggregate > mortar > itz" and t2[5] == "yes"
    t1 = {r[1]: r for r in rows if r[0] == "T1"}
    assert t1["peak stress, mortar (3 seeds)"][4] == "58.7 ± 10.3 MPa (mean ± std of seeds 1–3; seed 1: 70 MPa)"
    # without sweeps: one seed's order, one seed's peak
    rows = strength_rows({k: {"peak_stress_Pa": v["peak_stress_Pa"]} for k, v in uni.items()})
    assert next(r for r in rows if r[0] == "T2")[4] == "mortar > aggregate > itz"


def test_a_repeated_run_is_computed_once_and_its_folder_shared(tmp_path):
    from dempore_warp.config import load_config
    from dempore_warp.suite import _first_alike, _share_alike

    cfg_dir = Path(__file__).resolve().parents[2] / "configs"
    cfgs = [
        load_config(cfg_dir / "capillary_mortar.yaml", overrides=[f"capillary.initial_saturation={s}"])
        for s in (0.97, 0.90, 0.97)
    ]
    for k, c in enumerate(cfgs):
        c.output.dir = str(tmp_path / f"run{k}")
    jobs = [(c, f"job {k}", None) for k, c in enumerate(cfgs)] + [(cfgs[0], "job 0 seeds", [1, 2])]
    assert _first_alike(jobs) == [0, 1, 0, 3]  # the output folder aside, job 2 is job 0; seeds differ
    (tmp_path / "run0").mkdir()
    (tmp_path / "run0" / "summary.json").write_text("{}")
    lines = []
    out = _share_alike(jobs, [0, 1, 0, 3], {0: {"a": 1}, 1: {"a": 2}, 3: {"a": 3}}, lines.append)
    assert [o["a"] for o in out] == [1, 2, 1, 3]
    assert (tmp_path / "run2" / "summary.json").exists() and "the same run as job 0" in lines[0]
