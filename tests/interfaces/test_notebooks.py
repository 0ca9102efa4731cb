"""The tutorial notebooks, executed with nbclient from their own folder as Jupyter would run them
(inline figures, the run folders in a temporary DEMPORE_NOTEBOOK_OUT), and dempore_warp.results
on the runs they make."""

import json
import os
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from dempore_warp.results import load_run

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
NAMES = ["01_specimen_uniaxial_permeability.ipynb", "02_capillary.ipynb", "03_parameter_study.ipynb"]


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """{notebook name: (executed notebook, its run folder)}."""
    out = {}
    old = os.environ.get("DEMPORE_NOTEBOOK_OUT")
    try:
        for name in NAMES:
            runs = tmp_path_factory.mktemp(Path(name).stem)
            os.environ["DEMPORE_NOTEBOOK_OUT"] = str(runs)
            nb = nbformat.read(NOTEBOOKS / name, as_version=4)
            client = nbclient.NotebookClient(
                nb, timeout=240, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
            )
            client.execute()
            out[name] = (nb, runs)
    finally:
        if old is None:
            os.environ.pop("DEMPORE_NOTEBOOK_OUT", None)
        else:
            os.environ["DEMPORE_NOTEBOOK_OUT"] = old
    return out


def _text(nb):
    """Everything the notebook printed or displayed as text or markdown."""
    parts = []
    for c in nb.cells:
        for o in c.get("outputs", []):
            parts.append(o.get("text", ""))
            parts.append(o.get("data", {}).get("text/markdown", ""))
    return "\n".join(parts)


def _images(nb):
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _summary(run_dir):
    return json.loads((Path(run_dir) / "summary.json").read_text())


@pytest.mark.parametrize("name", NAMES)
def test_notebook_is_stored_clean(name):
    """Cell ids, no outputs in git, the inline backend (not Agg), and no path that only works
    from the repository's root."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    assert all(c.get("id") for c in nb.cells)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    source = "\n".join(c.source for c in code)
    assert "%matplotlib inline" in source and "Agg" not in source
    assert '"configs/' not in source and "'configs/" not in source


def test_specimen_uniaxial_permeability_notebook(executed):
    nb, runs = executed[NAMES[0]]
    text = _text(nb)
    assert _images(nb) >= 5  # specimen, stress-strain (twice), cracks, permeability, network
    uni, perm = _summary(runs / "uniaxial"), _summary(runs / "permeability")
    assert f"peak stress {uni['peak_stress_Pa'] / 1e6:.1f} MPa" in text
    with h5py.File(runs / "uniaxial" / "results.h5") as f:
        stress = f["curve/stress"][()]
        assert len(f["specimen/x"]) == 60
    assert uni["peak_stress_Pa"] <= stress.max() * (1 + 1e-12)  # the peak is a recorded stress
    kappa = {r["ch"]: r["permeability_m2"] for r in perm["permeability_m2"]}
    assert sorted(kappa) == [1.0, 2.0, 5.0, 20.0]
    for ch, k in kappa.items():
        assert f"ch = {ch:g}: kappa = {k:.3e} m^2" in text
    ch, k = np.array(list(kappa)), np.array(list(kappa.values()))
    assert f"kappa grows like ch^{np.polyfit(np.log(ch), np.log(k), 1)[0]:.2f}" in text


def test_capillary_notebook(executed):
    nb, runs = executed[NAMES[1]]
    text = _text(nb)
    assert _images(nb) >= 4  # maps, uptake, the curve from arrays, a map of one's own
    s = _summary(runs / "capillary")
    assert f"sorptivity S = {s['sorptivity_mm_per_sqrt_min']:.3f} mm/min^0.5" in text
    assert abs(s["mass_balance_rel_error"]) < 1e-9  # the liquid taken up is the liquid stored
    res = load_run(runs / "capillary")
    assert sorted(float(m["time_s"]) for m in res.maps.values()) == [1.0, 4.0, 10.0]
    with h5py.File(runs / "capillary" / "results.h5") as f:
        np.testing.assert_array_equal(res.maps["t_10"]["saturation"], f["maps/t_10/saturation"][()])
        absorbed = f["curve/absorbed_m"][()]
    assert absorbed[-1] * 1e3 == pytest.approx(s["absorbed_final_mm"], rel=1e-12)
    # water enters overall; compressed gas may push a little back out through the inlet at times
    assert absorbed[-1] > 0 and np.all(np.diff(absorbed) >= -0.05 * absorbed[-1])


def test_parameter_study_notebook(executed):
    nb, runs = executed[NAMES[2]]
    text = _text(nb)
    assert _images(nb) >= 2
    seeds = json.loads((runs / "seed_study" / "sweep.json").read_text())
    peaks = np.array([r["peak_stress_Pa"] for r in seeds["runs"]]) / 1e6
    assert [r["seed"] for r in seeds["runs"]] == [1, 2, 3, 4, 5, 6]
    assert f"**{peaks.mean():.1f} ± {peaks.std(ddof=1):.1f}**" in text  # the table's seed statistics
    for r in seeds["runs"]:
        assert f"| {r['seed']} | {r['peak_stress_Pa'] / 1e6:.1f} |" in text
    perm = json.loads((runs / "ch_study" / "sweep.json").read_text())
    for ch in (1.0, 2.0, 4.0):
        k = np.array([r["permeability_m2"] for r in perm["runs"] if r["network.ch"] == ch])
        assert len(k) == 3
        assert re.search(rf"\| {ch:g} \| 3 \| {np.exp(np.log(k).mean()):.3e} \|", text)


def test_load_run_accepts_h5_path(executed):
    run_dir = executed[NAMES[1]][1] / "capillary"
    a, b = load_run(run_dir), load_run(run_dir / "results.h5")
    assert a.summary == b.summary and a.path == b.path
    assert a.config["test"] == "capillary" and len(a.specimen["x"]) == 80


def test_load_run_missing_folder(tmp_path):
    missing = tmp_path / "no_such_run"
    with pytest.raises(FileNotFoundError, match="no_such_run"):
        load_run(missing)
    missing.mkdir()
    with pytest.raises(FileNotFoundError, match="results.h5"):
        load_run(missing)
