"""The tests a config runs (``cfg.test``), one case module each, behind one interface
(experiments/case.py): ``CASES[cfg.test].run(cfg, packing, ctx) -> CaseResult``."""

from . import capillary, permeability, sorptivity, uniaxial

CASES = {
    "uniaxial": uniaxial.CASE,
    "permeability": permeability.CASE,
    "sorptivity": sorptivity.CASE,
    "capillary": capillary.CASE,
}


def case_for(test):
    """The registered case of a test name; a ValueError naming the config key otherwise."""
    try:
        return CASES[test]
    except KeyError:
        raise ValueError(f"config key 'test': {test!r} is not implemented (the cases: {', '.join(CASES)})") from None
