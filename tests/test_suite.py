"""A suite (configs/paper.yaml's format) end to end on tiny cases: the cases' folders, a scene's
comparison plot and order check, and report.md's table against values read back from the runs."""

import json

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
    # the same suite in two worker processes: the same numbers, the same report rows
    out2 = tmp_path / "out2"
    assert main(["run", str(path), "--out", str(out2), "--quiet", "--jobs", "2"]) == 0
    a2 = [json.loads((out2 / "gas" / v / "summary.json").read_text())["absorbed_final_mm"] for v in ("3__", "30__")]
    assert a2 == a
    assert f"{a[0]:.4g}, {a[1]:.4g} | yes" in (out2 / "report.md").read_text()


def test_suite_refuses_a_bad_entry_before_any_work(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"suite": "bad", "cases": [{"config": "nope.yaml"}]}))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "cases[0].config" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
