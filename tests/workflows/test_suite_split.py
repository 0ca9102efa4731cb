"""configs/paper.yaml runs the sorptivity stages of the aggregate and ITZ capillary cases as cases
of their own (configs/sorptivity_<kind>.yaml), in workers beside the capillary tests: each must be
the stage's config field for field, and the report must read Hall's S and P_c,max from it as it
read them from the stage."""

import dataclasses
from pathlib import Path

import pytest
import yaml

from dempore_warp.config import load_config
from dempore_warp.experiments.capillary import sorptivity_stage_config
from dempore_warp.report import target_rows

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
# what run_sorptivity and the packing and network it builds read (experiments/sorptivity.py, driver.py)
READ = ("device", "precision", "specimen", "dem", "network", "fluid", "flow", "sorptivity")


@pytest.mark.parametrize("kind", ["aggregate", "itz"])
def test_sorptivity_case_is_the_capillary_cases_stage(kind):
    stage = sorptivity_stage_config(load_config(CONFIGS / f"capillary_{kind}.yaml"))
    case = load_config(CONFIGS / f"sorptivity_{kind}.yaml")
    assert case.test == "sorptivity"
    for section in READ:
        a, b = getattr(stage, section), getattr(case, section)
        if dataclasses.is_dataclass(a):
            diff = {
                f.name: (getattr(a, f.name), getattr(b, f.name))
                for f in dataclasses.fields(a)
                if getattr(a, f.name) != getattr(b, f.name)
            }
            assert not diff, f"{section}: stage != case in {diff}"
        else:
            assert a == b, section


def test_paper_suite_runs_each_stage_once():
    """Every capillary case of the paper suite skips its stage where a sorptivity case of its
    specimen runs it, and keeps it where none does (its S would be missing from the report)."""
    data = yaml.safe_load((CONFIGS / "paper.yaml").read_text())
    cases = [
        load_config(CONFIGS / e["config"], [f"{k}={v}" for k, v in (e.get("set") or {}).items()]) for e in data["cases"]
    ]
    sorp = {c.specimen.kind for c in cases if c.test == "sorptivity"}
    cap = [c for c in cases if c.test == "capillary"]
    assert {c.specimen.kind for c in cap} == {"mortar", "aggregate", "itz"} <= sorp
    assert all(not c.capillary.sorptivity_test for c in cap)


class _Cfg:
    def __init__(self, name, test, kind):
        self.name, self.test = name, test
        self.specimen = type("S", (), {"kind": kind})()


def _row(rows, target, kind=None):
    return next(r for r in rows if r[0] == target and (kind is None or kind in r[1]))


def test_report_reads_s_and_pc_from_the_sorptivity_case():
    """The capillary case without its stage: T8/T9 take S from the sorptivity case of the same
    specimen and T10 the larger of the two P_c,max; a capillary case with its stage keeps its own."""
    s = {"mortar": 0.40, "aggregate": 0.37, "itz": 0.30}
    results = [
        (_Cfg(f"sorptivity_{k}", "sorptivity", k), {"sorptivity_mm_per_sqrt_min": v, "pc_max_Pa": 3.5e6})
        for k, v in s.items()
    ]
    results += [
        (
            _Cfg("capillary_mortar", "capillary", "mortar"),
            {"sorptivity_mm_per_sqrt_min": None, "sorptivity_test": None, "pc_max_Pa": 1.0e6},
        ),
        (
            _Cfg("capillary_aggregate", "capillary", "aggregate"),
            {"sorptivity_mm_per_sqrt_min": None, "sorptivity_test": None, "pc_max_Pa": 5.0e6},
        ),
        (
            _Cfg("capillary_itz", "capillary", "itz"),  # ran its own stage: its numbers stand
            {"sorptivity_mm_per_sqrt_min": 0.25, "sorptivity_test": {"pc_max_Pa": 2.0e6}, "pc_max_Pa": 2.0e6},
        ),
    ]
    rows = target_rows(results, [])
    assert _row(rows, "T7")[4] == "0.4"
    assert _row(rows, "T8")[4] == "0.37 (mortar 0.4)" and _row(rows, "T8")[5] == "yes"
    assert _row(rows, "T9")[4] == "0.25" and _row(rows, "T9")[5] == "yes"
    assert _row(rows, "T10", "mortar")[4] == "3.5 MPa"  # the sorptivity case's, the larger
    assert _row(rows, "T10", "aggregate")[4] == "5 MPa"  # the capillary test's, the larger
    assert _row(rows, "T10", "itz")[4] == "2 MPa"  # its own stage: the sorptivity case is not read
