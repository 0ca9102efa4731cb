"""The graded concrete's Darcy permeability against an effective-medium estimate built from its phases'.

A 20 x 20 mm concrete (configs/concrete_30mm_permeability.yaml, Fuller 2-4 mm at 45 %: about 40
sealed aggregates in ITZ bands and mortar) runs the permeability test; the oracle is computed by
the same code on two single-phase packings with the concrete's network keys:
- the mortar: the paper's discs (d = 0.25-0.75 mm) at 5 %, channels at network.ch, k_m;
- the ITZ material: the concrete's ITZ discs (d = itz_d = 0.25 mm) at the ITZ porosity 20 %,
  channels at network.itz_ch, k_i (the network of such a packing scales as h^3 / (12 d) at the
  offset-dominated apertures h of N8, so it is the ITZ disc size, not the 0.25-0.75 mm discs of
  the p = 20 % calibration packing, that sets the ITZ's k: about 1.8 x that packing's 4e-15 m^2).
With the specimen's own area fractions (effective_medium.phase_areas: aggregate f, ITZ phi_i,
mortar phi_m, from the discs and their phase column), the matrix shares c_i = phi_i / (1 - f),
c_m = 1 - c_i and:
- estimate (a): k_est = (c_i k_i + c_m k_m) (1 - f) / (1 + f): the matrix's area-weighted mean
  times the 2D Maxwell factor of impermeable circular inclusions. The Maxwell factor follows from
  the pressure perturbation G a^2 cos(t) / r of one inclusion (no flux through r = a) in a far
  field G, and Maxwell's condition that a circle of the composite (radius a / sqrt(f)) embedded in
  the effective medium perturbs nothing outside it.
- tolerance: the estimate fixes the matrix's mixing rule at the arithmetic mean; an isotropic
  two-phase matrix of these shares can lie anywhere between its 2D Hashin-Shtrikman bounds
  k_HS+- (effective_medium.estimates), and the Maxwell factor is exact for the coated-cylinder
  assemblage of circles. The factor allowed between k and k_est is therefore the span
  k_HS+ / k_HS- of the matrix, computed from k_i, k_m and the shares (about 1.8 here), not fitted.
- bounds: Wiener's arithmetic bound (1 - f) (c_i k_i + c_m k_m) = phi_i k_i + phi_m k_m holds for
  any geometry; replacing the ITZ by the less permeable mortar can only lower k, so k is above the
  mortar-only concrete's Maxwell estimate k_m (1 - f) / (1 + f).
- discrimination: the estimate without the aggregates (f = 0 in the Maxwell factor, the matrix
  mean alone) lies more than the span above k: the test sees the sealed aggregates.
"""

from pathlib import Path

import numpy as np
import pytest

import dempore_warp as dw
from dempore_warp.effective_medium import estimates, maxwell_factor, phase_areas
from dempore_warp.experiments.permeability import steady_permeability
from dempore_warp.scene import make_packing

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs/concrete_30mm_permeability.yaml"
SIDE = 0.02  # m: the concrete's box (about 40 aggregates of 2-4 mm)
PHASE_SIDE = 0.007  # m: the single-phase packings' box (the paper's 400 discs per 10 x 10 mm of mortar)


def _kappa(cfg, packing, ch):
    res, _ = steady_permeability(cfg, packing, ch, log=lambda *a, **k: None)
    assert res["steady"]
    return res["permeability_m2"]


def _phase(cfg_set, ch):
    """k of a single-phase (specimen.kind mortar) packing with the concrete's network keys."""
    cfg = dw.load_config(
        CONFIG, set={"specimen.kind": "mortar", "specimen.width": PHASE_SIDE, "specimen.height": PHASE_SIDE, **cfg_set}
    )
    return _kappa(cfg, make_packing(cfg.specimen), ch)


@pytest.fixture(scope="module")
def measured():
    cfg = dw.load_config(CONFIG, set={"specimen.width": SIDE, "specimen.height": SIDE})
    sp, net = cfg.specimen, cfg.network
    assert net.aggregate == "sealed"
    packing = make_packing(sp)
    k = _kappa(cfg, packing, net.ch)
    n_area = 400 * (PHASE_SIDE / 0.01) ** 2  # discs of the paper's mean size in the box
    k_m = _phase({"specimen.porosity": sp.porosity, "specimen.n_spheres": int(round(n_area))}, net.ch)
    d_itz = sp.itz_d
    n_itz = (1.0 - sp.itz_porosity) * PHASE_SIDE**2 / (np.pi * (0.5 * d_itz) ** 2)  # no overlaps
    k_i = _phase(
        {
            "specimen.porosity": sp.itz_porosity,
            "specimen.d_min": 0.996 * d_itz,
            "specimen.d_max": 1.004 * d_itz,
            "specimen.n_spheres": int(round(n_itz)),
        },
        net.itz_ch,
    )
    areas = phase_areas(packing)
    return k, k_m, k_i, areas, packing


def test_concrete_permeability_is_within_the_hashin_shtrikman_span_of_the_effective_medium_estimate(measured):
    k, k_m, k_i, areas, packing = measured
    assert packing.info["aggregates"] >= 20
    assert sum(areas.values()) == pytest.approx(1.0)
    assert areas["aggregate"] == pytest.approx(packing.info["aggregate_fraction"], abs=0.01)
    assert areas["itz"] > 0.2 and areas["mortar"] > 0.02
    assert 5.0 < k_i / k_m < 40.0  # the ITZ's 20 % against the mortar's 5 %
    e = estimates(areas, k_m, k_i)
    span = e["hs_span"]
    assert 1.2 < span < 3.0
    assert e["estimate"] / span <= k <= e["estimate"] * span


def test_concrete_permeability_lies_between_the_bounds_and_sees_the_aggregates(measured):
    k, k_m, k_i, areas, _ = measured
    e = estimates(areas, k_m, k_i)
    assert e["mortar_only"] < k < e["wiener_upper"]
    assert e["wiener_upper"] == pytest.approx(areas["itz"] * k_i + areas["mortar"] * k_m)
    # without the aggregates' Maxwell factor the estimate misses k by more than the span
    assert e["matrix_arithmetic"] / e["hs_span"] > k
    assert maxwell_factor(areas["aggregate"]) == pytest.approx(e["estimate"] / e["matrix_arithmetic"])


def test_effective_medium_formulas_on_known_cases():
    """The formulas on cases with a closed form: equal phases, no aggregate, one phase."""
    e = estimates({"aggregate": 0.0, "itz": 0.5, "mortar": 0.5}, 1.0, 1.0)
    assert e["estimate"] == pytest.approx(1.0) and e["hs_span"] == pytest.approx(1.0)
    e = estimates({"aggregate": 1.0 / 3.0, "itz": 1.0 / 3.0, "mortar": 1.0 / 3.0}, 1.0, 3.0)
    assert e["maxwell_factor"] == pytest.approx(0.5)
    assert e["matrix_arithmetic"] == pytest.approx(2.0) and e["matrix_harmonic"] == pytest.approx(1.5)
    # 2D HS bounds of a 50/50 mix of 1 and 3: 3 + 0.5 / (-1/2 + 1/12) = 1.8, 1 + 0.5 / (1/2 + 1/4) = 5/3
    assert e["matrix_hs_upper"] == pytest.approx(1.8) and e["matrix_hs_lower"] == pytest.approx(5.0 / 3.0)
    assert e["matrix_harmonic"] <= e["matrix_hs_lower"] <= e["matrix_hs_upper"] <= e["matrix_arithmetic"]
    assert e["wiener_upper"] == pytest.approx(4.0 / 3.0)
