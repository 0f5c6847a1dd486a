"""Session fixtures for the built FMUs, the test suites and their time budget.

Fixtures (built once per test session into a temp folder, never into the repository):
`fmu` (CatheterVessel, 20 links), `fmu5` (5 links), `drive_fmu` (CatheterDrive),
`profile_fmu` (InsertionProfile).

A test run must not write tracked files: the session compares `git status` before and
after and names, in the summary, every tracked file the run changed.

Markers (pyproject.toml). Every test gets exactly one of `unit`, `fmu`, `slow` (a test
marked with one of them, in its module's `pytestmark` or on the function, keeps it):
  unit  no FMU, no child process, each under UNIT_TEST_S: the default of an unmarked test
        that takes none of FMU_FIXTURES and is not in FMU_MODULES or SLOW;
  fmu   builds or runs FMUs (child processes): a test taking one of FMU_FIXTURES or in an
        FMU_MODULES module;
  slow  long (a library run of seconds, a benchmark, many FMU builds); SLOW lists those
        not marked in their files.
`quick` (QUICK, or marked in a file) adds an `fmu` test to the README's suite,
`pytest -m "unit or quick"` (<= 5 minutes: physics, the FMU through fmpy, one host); the
whole suite (every host, every build) is `pytest` with no -m, which .ci/run runs. A new
FMU test is in the whole suite only until it is made `quick`.

Budget (`--budget`, which .ci/run passes to its `-m unit` run): the session fails when a
unit test takes more than UNIT_TEST_S or the unit tests together more than UNIT_TOTAL_S,
in CPU seconds of this process (unit tests start no process; a loaded machine stretches
wall times, not CPU times). The kernel's first compile (a fresh numba cache) is .ci/run's
warm-up step, not a test's.
"""
from __future__ import annotations

import subprocess
import time

import pytest

from fmu_util import ROOT, built_fmu, built_target

FMU_FIXTURES = {"fmu", "fmu5", "drive_fmu", "profile_fmu", "md", "ssp", "et_runs", "client",
                "small", "paper_runs", "paper_fmpy", "bad_runs", "fuzz_server", "installed",
                "fmu_resources"}
# modules whose tests run FMUs (child processes) without taking one of the fixtures
FMU_MODULES = {"test_fmu_build", "test_fmu_run", "test_robustness", "test_hosts",
               "test_fmi_adversarial", "test_cosim", "test_sweep", "test_install"}
# long tests without an FMU, not marked in their files (their owners may mark them there):
# a test, or a whole parametrized family by its function's name. CPU s measured under
# load (pytest -m unit --budget), summed over a family's cases.
SLOW = {"test_solvers.py::test_explicit_proximal_force_is_minus_the_x_sum_of_contact_forces",
        "test_solvers.py::test_default_solver_agrees_with_paper_explicit_scheme",  # 10-15 s,
        # the paper's explicit scheme at 1e-7 s sub-steps (one cached run shared by the two)
        "test_kernel_step.py::test_scenarios",           # 22 s: the 24 scenarios, kernel = numpy
        "test_kernel_step.py::test_robustness_cases",    # 12 s
        "test_kernel_step.py::test_tapered_walls",       # 10 s, up to 2.4 s a case
        "test_identify.py::test_coverage_study_small",   # 8.8 s
        "test_identify.py::test_cli_end_to_end",         # 2.6 s
        "test_kinematics.py::test_free_chain_conserves_energy_and_damped_loses_it",  # 2.1 s
        # the independent simulator's variants (a module fixture of 4.4 s, on whichever
        # of its three tests runs first)
        "test_identify_independent.py::test_every_trial_classified_as_simulated",
        "test_identify_independent.py::test_intervals_cover_on_every_variant",
        "test_identify_independent.py::test_mu_s_without_a_breakaway_is_not_identified",
        "test_spatial_start.py::test_threaded_in_a_straight_vessel_is_the_straight_start",  # 3.2 s
        "test_spatial_closed_forms.py::test_greenhill_critical_torque_of_a_clamped_rod"}  # 1.4 s
# FMU tests of the README's suite: the build, the FMU through fmpy, one host (fmpy's)
QUICK = {"test_fmu_build.py::test_fmpy_validate_no_problems",
         "test_fmu_build.py::test_documented_variables",
         "test_fmu_build.py::test_units_structure_experiment_capabilities",
         "test_fmu_build.py::test_c_variable_table_follows_the_model_description",
         "test_fmu_run.py::test_paper_scenario_fmpy_equals_library",
         "test_fmu_run.py::test_state_get_set_serialize_bitwise",
         "test_fmu_run.py::test_bad_input_discard_log_rollback_reset",
         "test_hosts.py::test_fmpy_20_runs_exit_0",
         "test_harness.py::test_run_passes_the_golden_and_catches_kv_off_by_10_percent_and_by_1e4",
         "test_harness.py::test_the_default_fmu_is_stale_unless_it_records_the_default_build_of_these_sources",
         "test_runtime_deps.py::test_fmu_refuses_at_instantiation_what_it_lacks"}
SUITES = {"unit", "fmu", "slow"}
UNIT_TEST_S = 2.0      # s: the longest a unit test may take (setup + call + teardown)
UNIT_TOTAL_S = 30.0    # s: `pytest -m unit`, its tests together


def pytest_addoption(parser):
    parser.addoption("--budget", action="store_true",
                     help=f"fail when a unit test takes more than {UNIT_TEST_S:g} s or the "
                          f"unit tests together more than {UNIT_TOTAL_S:g} s (.ci/run)")


@pytest.fixture(scope="session")
def fmu():
    """CatheterVessel.fmu with 20 links (the default build)."""
    return built_fmu(20)


@pytest.fixture(scope="session")
def fmu5():
    """CatheterVessel.fmu with 5 links."""
    return built_fmu(5)


@pytest.fixture(scope="session")
def drive_fmu():
    """CatheterDrive.fmu."""
    return built_target("--drive")


@pytest.fixture(scope="session")
def profile_fmu():
    """InsertionProfile.fmu."""
    return built_target("--profile")


def suite_of(nodeid: str, module: str, fixtures, marks) -> str | None:
    """The suite marker a test gets from conftest, or None when it has one already."""
    if SUITES & set(marks):
        return None
    name = nodeid.rpartition("/")[2]
    if name in SLOW or name.split("[")[0] in SLOW:
        return "slow"
    return "fmu" if FMU_FIXTURES & set(fixtures) or module in FMU_MODULES else "unit"


def pytest_collection_modifyitems(config, items):
    for item in items:
        marks = {m.name for m in item.iter_markers()}
        module = item.module.__name__.rpartition(".")[2] if item.module else ""
        suite = suite_of(item.nodeid, module, getattr(item, "fixturenames", ()), marks)
        if suite:
            item.add_marker(getattr(pytest.mark, suite))
        if item.nodeid.rpartition("/")[2].split("[")[0] in QUICK:
            item.add_marker(pytest.mark.quick)


def over_budget(durations: dict, per_test=UNIT_TEST_S, total=UNIT_TOTAL_S) -> list[str]:
    """The budget's violations, as lines: `durations` {unit test id: seconds}."""
    bad = [f"{s:6.2f} s  {n} (a unit test may take {per_test:g} s: make it faster, or mark "
           "it slow)" for n, s in sorted(durations.items(), key=lambda x: -x[1]) if s > per_test]
    spent = sum(durations.values())
    if spent > total:
        bad.append(f"{spent:6.2f} s  the {len(durations)} unit tests together (budget "
                   f"{total:g} s)")
    return bad


_unit_durations: dict = {}   # {unit test id: CPU s of setup + call + teardown}


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """A unit test's time is this process's CPU time (a unit test starts no process):
    the same on a machine that other jobs load, where the wall time is not."""
    cpu = time.process_time()
    yield
    if item.get_closest_marker("unit"):
        _unit_durations[item.nodeid] = time.process_time() - cpu


def _tracked_changes() -> set | None:
    try:
        p = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return set(p.stdout.splitlines()) if p.returncode == 0 else None


def pytest_sessionstart(session):
    session.config._tracked_before = _tracked_changes()


def pytest_sessionfinish(session, exitstatus):
    if session.config.getoption("--budget") and over_budget(_unit_durations):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if config.getoption("--budget"):
        bad = over_budget(_unit_durations)
        spent = sum(_unit_durations.values())
        terminalreporter.write_sep("=", f"unit budget: {len(_unit_durations)} tests, "
                                        f"{spent:.1f} s CPU", red=bool(bad), green=not bad)
        for line in bad:
            terminalreporter.write_line(line)
    before = getattr(config, "_tracked_before", None)
    after = _tracked_changes()
    if before is None or after is None:
        return
    changed = sorted(line[3:] for line in after - before)
    if changed:
        terminalreporter.write_sep("=", "tracked files written by this test run", red=True)
        for f in changed:
            terminalreporter.write_line(f"  {f}")
