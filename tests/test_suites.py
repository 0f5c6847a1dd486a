"""The test suites of tests/conftest.py: which suite a test lands in, and the unit
budget that .ci/run enforces (pytest -m unit --budget)."""
import tomllib

import conftest
from fmu_util import ROOT


def test_a_test_lands_in_one_suite():
    s = conftest.suite_of
    assert s("tests/test_x.py::test_a", "test_x", ["tmp_path"], set()) == "unit"
    assert s("tests/test_x.py::test_a", "test_x", ["fmu", "tmp_path"], set()) == "fmu"
    assert s("tests/test_x.py::test_a", "test_kernel_cache", ["fmu_resources"], set()) == "fmu"
    assert s("tests/test_hosts.py::test_a", "test_hosts", [], set()) == "fmu"
    assert s("tests/test_kernel_step.py::test_scenarios[paper_TT_a05]", "test_kernel_step", [],
             set()) == "slow"                     # a family in SLOW
    assert s("tests/test_x.py::test_a", "test_x", ["fmu"], {"slow"}) is None   # marked in its file
    assert s("tests/test_x.py::test_a", "test_x", [], {"parametrize"}) == "unit"


def test_budget_names_a_slow_unit_test_and_an_over_long_suite():
    assert conftest.over_budget({"a": 1.9, "b": 0.5}) == []
    (line,) = conftest.over_budget({"a": 2.5, "b": 0.5})
    assert "a (a unit test may take 2 s" in line
    lines = conftest.over_budget({f"t{i}": 1.5 for i in range(21)})
    assert len(lines) == 1 and "the 21 unit tests together (budget 30 s)" in lines[0]


def test_every_suite_marker_is_declared():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = {m.split(":")[0] for m in cfg["tool"]["pytest"]["ini_options"]["markers"]}
    assert conftest.SUITES | {"quick"} <= declared


def test_a_missing_host_skips_with_its_reason_but_fails_in_ci(monkeypatch):
    import pytest

    import fmu_util
    monkeypatch.setattr(fmu_util, "CI", False)
    with pytest.raises(pytest.skip.Exception, match="no ecos here"):
        fmu_util.unavailable("no ecos here")
    with pytest.raises(pytest.skip.Exception, match="no_such_module_xyz cannot be imported"):
        fmu_util.need_module("no_such_module_xyz")
    monkeypatch.setattr(fmu_util, "CI", True)
    with pytest.raises(pytest.fail.Exception, match="CI=true and no ecos here"):
        fmu_util.unavailable("no ecos here")
