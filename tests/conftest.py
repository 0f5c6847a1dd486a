"""Session fixtures for the built FMUs and the test markers.

Fixtures (built once per test session into a temp folder, never into the repository):
`fmu` (CatheterVessel, 20 links), `fmu5` (5 links), `drive_fmu` (CatheterDrive),
`profile_fmu` (InsertionProfile).

A test run must not write tracked files: the session compares `git status` before and
after and names, in the summary, every tracked file the run changed.

Markers (pyproject.toml): `unit` (fast, no FMU), `fmu` (builds or runs FMUs), `slow`.
A test gets `fmu` if it uses an FMU fixture or lives in an FMU module (FMU_MODULES),
`unit` otherwise, unless it is marked already; `pytest -m unit` takes < 30 s.
"""
from __future__ import annotations

import subprocess

import pytest

from fmu_util import ROOT, built_fmu, built_target

FMU_FIXTURES = {"fmu", "fmu5", "drive_fmu", "profile_fmu", "md", "ssp", "et_runs", "client",
                "small", "paper_runs", "paper_fmpy", "bad_runs", "fuzz_server", "installed"}
# modules whose tests run FMUs (child processes) without taking one of the fixtures
FMU_MODULES = {"test_fmu_build", "test_fmu_run", "test_robustness", "test_hosts",
               "test_fmi_adversarial", "test_cosim", "test_sweep", "test_install"}
# long tests without an FMU: `slow`, so that -m unit stays short (their owners may mark
# them in their files instead)
SLOW = {"test_solvers.py::test_explicit_proximal_force_is_minus_the_x_sum_of_contact_forces",
        "test_solvers.py::test_default_solver_agrees_with_paper_explicit_scheme"}  # 10-15 s,
# the paper's explicit scheme at 1e-7 s sub-steps (one cached run shared by the two)
MARKS = {"unit", "fmu", "slow"}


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


def pytest_collection_modifyitems(config, items):
    for item in items:
        if MARKS & {m.name for m in item.iter_markers()}:
            continue
        if item.nodeid.rpartition("/")[2] in SLOW:
            item.add_marker(pytest.mark.slow)
            continue
        module = item.module.__name__.rpartition(".")[2] if item.module else ""
        uses = FMU_FIXTURES & set(getattr(item, "fixturenames", ()))
        item.add_marker(pytest.mark.fmu if uses or module in FMU_MODULES else pytest.mark.unit)


def _tracked_changes() -> set | None:
    try:
        p = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return set(p.stdout.splitlines()) if p.returncode == 0 else None


def pytest_sessionstart(session):
    session.config._tracked_before = _tracked_changes()


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    before = getattr(config, "_tracked_before", None)
    after = _tracked_changes()
    if before is None or after is None:
        return
    changed = sorted(line[3:] for line in after - before)
    if changed:
        terminalreporter.write_sep("=", "tracked files written by this test run", red=True)
        for f in changed:
            terminalreporter.write_line(f"  {f}")
