"""The example notebooks and dempore_warp.results, on tiny CLI runs; notebooks executed without Jupyter."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from dempore_warp.results import RunResults, load_run

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["specimen.n_spheres=80", "specimen.width=4e-3", "specimen.height=4e-3", "output.vtk=false"]
RUNS = {
    "capillary": ("configs/capillary_mortar.yaml", SMALL + [
        "capillary.sorptivity_test=false", "capillary.duration=1", "capillary.samples=4",
        "capillary.map_times=[0.5,1]"]),
    "uniaxial": ("configs/uniaxial_mortar.yaml", SMALL + ["uniaxial.strain_rate=2.0", "uniaxial.record_every=100"]),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{test: run folder} of two tiny runs made with the CLI, as a user would."""
    base = tmp_path_factory.mktemp("notebook_runs")
    out = {}
    for test, (config, sets) in RUNS.items():
        cmd = [sys.executable, "-m", "dempore_warp", "run", config]
        for s in sets:
            cmd += ["--set", s]
        cmd += ["--out", str(base / test), "--quiet"]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        out[test] = base / test
    return out


def _execute_notebook(name, run_dir, figs, monkeypatch):
    """Exec the notebook's code cells in order in a fresh namespace (figs None: DEMPORE_FIGS unset); the namespace."""
    nb = json.loads((ROOT / "notebooks" / name).read_text())
    assert nb["nbformat"] == 4
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] for c in code)
    source = "\n\n".join("".join(c["source"]) for c in code)
    monkeypatch.setenv("DEMPORE_RUN", str(run_dir))
    if figs is None:
        monkeypatch.delenv("DEMPORE_FIGS", raising=False)
    else:
        monkeypatch.setenv("DEMPORE_FIGS", str(figs))
    namespace = {"__name__": "__notebook__"}
    exec(compile(source, str(ROOT / "notebooks" / name), "exec"), namespace)
    return namespace


def _h5_group(path, group):
    with h5py.File(path, "r") as f:
        return {k: f[group][k][()] for k in f[group]}


def _assert_summary_and_curve(run_dir, res):
    summary = json.loads((run_dir / "summary.json").read_text())
    assert res.summary == summary
    with h5py.File(run_dir / "results.h5", "r") as f:
        assert res.version == f.attrs["dempore_warp_version"]
    curve = _h5_group(run_dir / "results.h5", "curve")
    assert set(res.curve) == set(curve)
    for k, v in curve.items():
        np.testing.assert_array_equal(res.curve[k], v)
    return summary


def _assert_pngs(figs, names):
    for name in names:
        p = figs / name
        assert p.is_file() and p.stat().st_size > 1000, p
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_capillary_notebook(runs, tmp_path, monkeypatch):
    run_dir, figs = runs["capillary"], tmp_path / "figs"
    ns = _execute_notebook("capillary_maps.ipynb", run_dir, figs, monkeypatch)
    _assert_pngs(figs, ["nb_capillary_maps.png", "nb_uptake.png", "nb_saturation_map.png"])
    res = ns["run"]
    assert isinstance(res, RunResults) and res.config["test"] == "capillary"
    summary = _assert_summary_and_curve(run_dir, res)
    for key in ("sorptivity_mm_per_sqrt_min", "pc_max_Pa", "time_to_full_saturation_s", "mass_balance_rel_error"):
        assert res.summary[key] == summary[key]
    assert res.config["specimen"]["n_spheres"] == 80 and res.config["capillary"]["map_times"] == [0.5, 1]
    assert sorted(float(m["time_s"]) for m in res.maps.values()) == [0.5, 1.0]
    with h5py.File(run_dir / "results.h5", "r") as f:
        np.testing.assert_array_equal(res.maps["t_1"]["saturation"], f["maps/t_1/saturation"][()])
        np.testing.assert_array_equal(res.groups["network"]["throat_conns"], f["network/throat_conns"][()])
    assert len(res.specimen["x"]) == 80


def test_uniaxial_notebook(runs, tmp_path, monkeypatch):
    run_dir, figs = runs["uniaxial"], tmp_path / "figs"
    ns = _execute_notebook("uniaxial.ipynb", run_dir, figs, monkeypatch)
    _assert_pngs(figs, ["nb_stress_strain.png", "nb_final_snapshot.png"])
    res = ns["run"]
    assert res.config["test"] == "uniaxial"
    summary = _assert_summary_and_curve(run_dir, res)
    assert res.summary["peak_stress_Pa"] == summary["peak_stress_Pa"] > 0
    assert res.summary["youngs_modulus_Pa"] == summary["youngs_modulus_Pa"] > 0
    final = sorted(res.snapshots)[-1]
    assert final.endswith("final") and ns["name"] == final
    expected = _h5_group(run_dir / "results.h5", f"snapshots/{final}")
    np.testing.assert_array_equal(res.snapshots[final]["x"], expected["x"])


def test_notebook_defaults_to_run_folder_for_figures(runs, tmp_path, monkeypatch):
    """Without DEMPORE_FIGS the figures go into the run folder (here a copy, to keep the fixture clean)."""
    run_dir = tmp_path / "copy"
    shutil.copytree(runs["uniaxial"], run_dir)
    _execute_notebook("uniaxial.ipynb", run_dir, None, monkeypatch)
    _assert_pngs(run_dir, ["nb_stress_strain.png", "nb_final_snapshot.png"])


def test_load_run_accepts_h5_path(runs):
    a, b = load_run(runs["capillary"]), load_run(runs["capillary"] / "results.h5")
    assert a.summary == b.summary and a.path == b.path


def test_load_run_missing_folder(tmp_path):
    missing = tmp_path / "no_such_run"
    with pytest.raises(FileNotFoundError, match="no_such_run"):
        load_run(missing)
    missing.mkdir()
    with pytest.raises(FileNotFoundError, match="results.h5"):
        load_run(missing)
