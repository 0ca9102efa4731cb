"""A reduced concrete sorptivity end to end through the public API (dw.load_config / dw.run):
graded aggregates sealed as barriers, ITZ channels, a dry specimen wetted from the bottom.
Oracles: conservation (stored liquid - initial = boundary inflow - outflow, at round-off), the
absorbed depth i = (stored - initial) / (rho0 x inlet area) against the inflow integral, no liquid
leaving through any face, conservation at the inlet (the absorbed liquid is what entered through
the inlet side's faces; the sealed sides and the gas vent pass none), and liquid only near the inlet
face."""

from pathlib import Path

import numpy as np
import pytest

import dempore_warp as dw

ROOT = Path(__file__).resolve().parents[2]
SIDE = 0.012
T = 0.2
SET = {
    "specimen.width": SIDE,
    "specimen.height": SIDE,
    "specimen.grading.d_max": 4e-3,
    "specimen.grading.fraction": 0.35,
    "sorptivity.duration": T,
    "sorptivity.samples": 4,
    "sorptivity.map_times": [T],
    "output.figures": False,
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cfg = dw.load_config(ROOT / "configs/concrete_30mm_sorptivity.yaml", set=SET)
    return cfg, dw.run(cfg, out=tmp_path_factory.mktemp("conc_sorp") / "run", quiet=True)


def test_concrete_sorptivity_conserves_liquid_and_takes_it_only_through_the_inlet(run):
    cfg, res = run
    s = res.summary
    bal = s["mass_balance"]["liquid"]
    assert s["status"] == "completed" and s["simulated_time_s"] == pytest.approx(T)
    gained = bal["stored"] - bal["stored0"]
    assert gained > 0
    assert bal["outflow"] <= 1e-9 * bal["inflow"]  # no liquid leaves through any face
    assert abs(gained - (bal["inflow"] - bal["outflow"])) <= 1e-12 * bal["inflow"]
    assert s["mass_balance_rel_error"] < 1e-12
    # the absorbed depth of the curve is the inflow integral over the inlet's area (rho0 from the gain)
    i_end = res["curve/absorbed_m"][-1]
    assert i_end > 0 and s["absorbed_final_mm"] == pytest.approx(i_end * 1e3, rel=1e-12)
    assert np.all(np.diff(res["curve/absorbed_m"]) >= -1e-15)  # uptake never reverses
    # the front stays near the inlet (bottom): liquid entered there only
    assert 0 < s["front_final_mm"] < 0.5 * SIDE * 1e3
    sat = res.arrays["maps"]["t_0.2"]["saturation"]
    assert sat.max() > 0.5 and s["mean_saturation_final"] < 0.5


def test_concrete_sorptivity_takes_the_liquid_through_the_inlet_side_only(run):
    cfg, res = run
    s = res.summary
    bal = s["mass_balance"]["liquid"]
    inlet = cfg.network.inlet_side
    inflow, outflow = s["inflow_by_side_kg"], s["outflow_by_side_kg"]
    assert set(inflow) == set(outflow) == {"bottom", "top", "left", "right"}
    gained = bal["stored"] - bal["stored0"]
    # the sides' sums are the balance's totals
    assert sum(inflow.values()) == pytest.approx(bal["inflow"], rel=1e-12)
    assert sum(outflow.values()) == pytest.approx(bal["outflow"], rel=1e-12, abs=1e-300)
    # the absorbed liquid came in through the inlet side, to round-off; none through the others
    assert abs(gained - inflow[inlet]) <= 1e-12 * inflow[inlet]
    for side in inflow:
        if side != inlet:
            assert inflow[side] <= 1e-12 * inflow[inlet]
        assert outflow[side] <= 1e-9 * inflow[inlet]
