"""The three 100 mm graded-concrete configs (configs/concrete_100mm_*.yaml) end to end on the CPU at
a reduced size (a 12 mm box, aggregates of 2-4 mm at 35 %, short windows), each from the command
line as README runs them, with ``--set`` overrides only. Oracles: the capillary test's liquid and gas
balances from the summary's own terms (liquid only through the inlet face, the sealed faces pass
nothing, the gas has nowhere to go but the inlet), Hall's S against an independent least-squares
line of i against sqrt(t) through the fitted samples of results.h5, and the uniaxial test's E
against an independent fit of the recorded curve's pre-peak branch, its peak the curve's largest
stress and its stop past that peak."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SIDE = 0.012
REDUCED = {
    "device": "cpu",
    "specimen.width": SIDE,
    "specimen.height": SIDE,
    "specimen.grading.d_max": 4e-3,
    "specimen.grading.fraction": 0.35,
}
T = 0.2
WINDOWS = {
    "sorptivity": {"sorptivity.duration": T, "sorptivity.samples": 4, "sorptivity.map_times": f"[{T}]"},
    "capillary": {
        "sorptivity.duration": T,
        "sorptivity.samples": 4,
        "sorptivity.map_times": f"[{T}]",
        "capillary.duration": T,
        "capillary.samples": 4,
        "capillary.map_times": f"[{T}]",
    },
    "uniaxial": {},
}


def run_cli(case, out):
    """``python -m dempore_warp run configs/concrete_100mm_<case>.yaml --set ... --out out``."""
    sets = {**REDUCED, **WINDOWS[case]}
    args = [sys.executable, "-m", "dempore_warp", "run", f"configs/concrete_100mm_{case}.yaml", "--out", str(out)]
    for k, v in sets.items():
        args += ["--set", f"{k}={v}"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return json.loads((out / "summary.json").read_text()), h5py.File(out / "results.h5", "r")


@pytest.fixture(scope="module")
def capillary(tmp_path_factory):
    out = tmp_path_factory.mktemp("c100") / "capillary"
    return out, *run_cli("capillary", out)


@pytest.fixture(scope="module")
def uniaxial(tmp_path_factory):
    out = tmp_path_factory.mktemp("c100") / "uniaxial"
    return out, *run_cli("uniaxial", out)


def test_concrete_capillary_balances_its_phases_through_the_inlet_alone(capillary):
    out, s, h5 = capillary
    assert s["status"] == "completed" and s["simulated_time_s"] == pytest.approx(T)
    assert s["initial_saturation"] == 0.97 and s["inlet_side"] == "bottom"
    liq, gas = s["mass_balance"]["liquid"], s["mass_balance"]["gas"]
    gained = liq["stored"] - liq["stored0"]
    assert gained > 0
    assert abs(gained - (liq["inflow"] - liq["outflow"])) <= 1e-12 * liq["inflow"]
    # every face but the inlet is sealed: no gas enters, what leaves goes back out through the inlet
    assert gas["inflow"] == 0.0
    assert abs((gas["stored0"] - gas["stored"]) - gas["outflow"]) <= 1e-12 * gas["stored0"]
    h5_sides = s["sorptivity_test"]["inflow_by_side_kg"]  # the vented sorptivity stage: in at the bottom only
    assert h5_sides["bottom"] > 0 and h5_sides["top"] == h5_sides["left"] == h5_sides["right"] == 0.0
    # the graded meso-structure is in the specimen: aggregates (clumps) and ITZ discs
    clump, phase = h5["specimen/clump"][...], h5["specimen/phase"][...]
    assert len(np.unique(clump[clump >= 0])) >= 2 and len(np.unique(phase)) == 3
    for name in ("capillary_maps.png", "uptake.png"):
        assert (out / name).stat().st_size > 1000
    assert any((out / "vtk").iterdir())


def test_concrete_hall_sorptivity_is_the_least_squares_slope_of_its_fitted_samples(capillary):
    _, s, h5 = capillary
    t, i = h5["sorptivity_curve/time_s"][...], h5["sorptivity_curve/absorbed_m"][...]
    sel = h5["sorptivity_curve/fitted"][...] != 0
    assert sel.sum() >= 2
    slope, _ = np.polyfit(np.sqrt(t[sel] / 60.0), i[sel] * 1e3, 1)  # mm against sqrt(min)
    assert s["sorptivity_mm_per_sqrt_min"] == pytest.approx(slope, rel=1e-9)
    assert slope > 0


def test_concrete_uniaxial_modulus_and_peak_follow_from_its_recorded_curve(uniaxial):
    out, s, h5 = uniaxial
    strain, stress = h5["curve/strain"][...], h5["curve/stress"][...]
    k = int(np.argmax(stress))
    assert s["peak_stress_Pa"] == pytest.approx(stress[k], rel=1e-12)
    assert 0 < k < len(stress) - 1 and stress[-1] < 0.9 * stress[k]  # stopped past the peak
    pre = (stress[: k + 1] >= 0.1 * stress[k]) & (stress[: k + 1] <= 0.5 * stress[k])
    E = np.linalg.lstsq(np.stack([strain[: k + 1][pre], np.ones(pre.sum())], 1), stress[: k + 1][pre], rcond=None)[0][0]
    assert s["youngs_modulus_Pa"] == pytest.approx(E, rel=1e-9)
    assert np.all(np.diff(h5["curve/broken_bonds"][...]) >= 0) and h5["curve/broken_bonds"][-1] > 0
    assert (out / "cracks.png").stat().st_size > 1000
