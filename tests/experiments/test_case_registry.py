"""The case registry (experiments.CASES): one case per test the schema offers, each behind the
interface of experiments/case.py."""

import pytest

from dempore_warp.config import TESTS
from dempore_warp.experiments import CASES, case_for
from dempore_warp.experiments.case import Case, CaseResult


def test_one_case_per_test_of_the_schema():
    assert tuple(CASES) == TESTS
    assert all(isinstance(c, Case) and callable(c.run) for c in CASES.values())


def test_only_the_capillary_case_resumes():
    assert [name for name, c in CASES.items() if c.resumable] == ["capillary"]


def test_an_unknown_test_names_the_config_key():
    with pytest.raises(ValueError, match=r"config key 'test': 'creep'.*uniaxial, permeability"):
        case_for("creep")


def test_the_base_result_draws_nothing_and_ends_with_its_status(tmp_path):
    r = CaseResult({"test": "x", "status": "completed"}, {})
    r.figures(None, tmp_path)
    r.write_vtk(tmp_path)
    r.published()
    assert r.result_lines() == ["x: completed"] and not any(tmp_path.iterdir()) and not r.keep_old
