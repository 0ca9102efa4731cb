"""The reasons under the report's table carry the run's own numbers, not those of another run."""

from types import SimpleNamespace as NS

from dempore_warp.report import WHY, why


def _cfg(test, porosity=0.05, prefactor=1.0):
    return NS(test=test, specimen=NS(porosity=porosity), flow=NS(pc_prefactor=prefactor))


def test_t5_reason_states_this_runs_growth_of_kappa_with_ch():
    kappa = {1.0: 2e-16, 6.0: 5e-16, 20.0: 8e-16}
    results = [
        (_cfg("permeability", 0.2), {"permeability_m2": [{"ch": ch, "permeability_m2": k} for ch, k in kappa.items()]})
    ]
    text = why("T5", results)
    assert "2.5x to ch = 6" in text and "4x to ch = 20" in text


def test_t10_reason_states_the_prefactor_the_run_used():
    results = [(_cfg("capillary", prefactor=0.31), {}), (_cfg("sorptivity", prefactor=0.31), {})]
    text = why("T10", results)
    assert "(0.31)" in text and "0.187" not in text


def test_no_reason_quotes_a_fixed_measurement():
    for target, text in WHY.items():
        assert "0.187" not in text and "69.7" not in text, target
