"""A suite (configs/paper.yaml's format) end to end on tiny cases: the cases' folders, a scene's
comparison plot and order check, and report.md's table against values read back from the runs."""

import json
from pathlib import Path

import yaml

from dempore_warp.cli import main

TINY = {"specimen.n_spheres": 80, "specimen.width": 4e-3, "specimen.height": 4e-3, "capillary.sorptivity_test": False,
        "capillary.duration": 2.0, "capillary.samples": 6, "capillary.map_times": [2.0], "output.vtk": False}


def test_suite_runs_cases_and_scenes_and_writes_the_report(tmp_path):
    suite = {
        "suite": "tiny",
        "cases": [{"config": "capillary_mortar.yaml", "set": TINY}],
        "scenes": [{"name": "gas", "target": "T13", "config": "capillary_mortar.yaml", "set": TINY,
                    "expect": {"metric": "absorbed_final_mm", "increasing": ["3 %", "30 %"]},
                    "variants": [{"label": "3 %", "set": {"capillary.initial_saturation": 0.97}},
                                 {"label": "30 %", "set": {"capillary.initial_saturation": 0.7}}]}],
    }
    from pathlib import Path

    cfg_dir = Path(__file__).resolve().parents[1] / "configs"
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
    assert t10["measured"] == f"{s['pc_max_Pa'] / 1e6:.4g} MPa" and t10["met"] == _band_met(s["pc_max_Pa"], 3.06e6, 4.14e6)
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

    cfg = load_config(Path(__file__).parent.parent / "configs" / "permeability_p20.yaml")
    cfg.output.dir = str(tmp_path / "permeability_p20")  # where the suite puts a case (its figures)
    runs = [{"ch": 1.0, "permeability_m2": 1.6e-16, "steady": True},
            {"ch": 20.0, "permeability_m2": 4e-13, "steady": False, "simulated_time_s": 10.0,
             "inflow_kg_per_s": 5.1e-7, "outflow_kg_per_s": -3.8e-7}]
    summary = {"test": "permeability", "status": "completed", "runs": runs,
               "permeability_m2": [{k: r[k] for k in ("ch", "permeability_m2")} for r in runs]}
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

    paper = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs" / "paper.yaml").read_text())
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
