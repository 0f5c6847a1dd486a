"""The package installed as a user installs it: `pip install .` (not editable) into a
fresh venv, then the commands from another folder. The venv gets the wheel alone
(--no-deps) and sees the dependencies of this environment through a .pth file, which
keeps the test under a minute; it builds the wheel from a copy of the checkout, so
nothing is written into the repository."""
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.slow, pytest.mark.fmu]


def _run(argv, cwd, env=None, timeout=300):
    p = subprocess.run([str(a) for a in argv], cwd=cwd, capture_output=True, text=True,
                       timeout=timeout, env={**os.environ, **(env or {})})
    return p


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv folder, a working folder outside the checkout)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "venv", "build", "out", "*.egg-info", "__pycache__", ".pytest_cache",
        ".hypothesis"))
    p = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", ".", "-w", tmp / "wheel"],
             src)
    assert p.returncode == 0, p.stdout + p.stderr
    (wheel,) = (tmp / "wheel").glob("catheter_vessel-*.whl")
    venv = tmp / "venv"
    p = _run([sys.executable, "-m", "venv", "--without-pip", venv], tmp)
    assert p.returncode == 0, p.stderr
    py = venv / "bin" / "python"
    p = _run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps", wheel],
             tmp)
    assert p.returncode == 0, p.stdout + p.stderr
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   tmp).stdout.strip()
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(purelib, "zz_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    work = tmp / "elsewhere"
    work.mkdir()
    return venv, work, Path(purelib)


def test_the_wheel_holds_the_build_code_fmu_sources_and_data(installed):
    venv, work, site = installed
    for folder, dest in (("fmu_src", site / "fmu_src"), ("models", site / "harness" / "models")):
        tracked = {p.relative_to(ROOT / folder) for p in (ROOT / folder).rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts}
        shipped = {p.relative_to(dest) for p in dest.rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts}
        assert tracked <= shipped, sorted(tracked - shipped)[:10]
    assert (site / "build_fmu.py").is_file() and (site / "catheter_physics").is_dir()
    p = _run([venv / "bin" / "python", "-c", "import harness.paths as p, harness; "
              "print(p.CHECKOUT, harness.__file__)"], work)
    checkout, where = p.stdout.split()
    assert checkout == "False" and where.startswith(str(venv)), p.stdout + p.stderr


def test_commands_run_from_another_folder(installed, fmu):
    venv, work, site = installed
    env = {"CATHETER_VESSEL_BUILD": str(work / "cache")}
    harness = venv / "bin" / "harness"
    p = _run([venv / "bin" / "catheter-vessel", "build", "--links", "4", "--out",
              work / "cv4.fmu"], work, env)
    assert p.returncode == 0 and (work / "cv4.fmu").is_file(), p.stdout + p.stderr
    p = _run([harness, "run", "paper_TT_a05", "--fmu", fmu, "--out", work / "res",
              "--no-progress"], work, env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "1 of 1 compared scenario passed" in p.stdout
    p = _run([harness, "identify", site / "harness" / "models" / "trials" / "table2_E_synthetic",
              "--out", work / "id"], work, env)
    assert p.returncode == 0 and (work / "id" / "report.md").is_file(), p.stdout + p.stderr
    p = _run([harness, "paper", "--out", work / "paper", "--alphas", "5", "--variants",
              "--fmu", fmu, "--no-progress"], work, env)
    assert p.returncode == 0 and (work / "paper" / "report.md").is_file(), p.stdout + p.stderr
    p = _run([venv / "bin" / "python", "-m", "harness", "cosim", "--engine", "fmpy", "--t-end",
              "0.02", "--out", work / "cosim"], work, env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "communication steps" in p.stdout and (work / "cosim" / "table.csv").is_file()
    assert (work / "cache" / "CatheterCosim.ssp").is_file()   # built from the installed sources
    assert sorted(os.listdir(work)) == ["cache", "cosim", "cv4.fmu", "id", "paper", "res"]


def test_every_shipped_scenario_and_sweep_runs_by_name_from_another_folder(installed, fmu):
    """`run --all` (and `run models/scenarios`, as the docs write it) from outside the
    checkout: the installed scenarios, all compared; every shipped sweep loads by name."""
    venv, work, site = installed
    work = work.parent / "elsewhere_all"   # test_commands_run_from_another_folder lists its own
    work.mkdir()
    shipped = sorted(f.stem for f in (ROOT / "models" / "scenarios").glob("*.json"))
    for args in (["--all"], ["models/scenarios"]):
        p = _run([venv / "bin" / "catheter-vessel", "run", *args, "--fmu", fmu, "--out",
                  work / "all", "--no-progress"], work)
        assert p.returncode == 0, p.stdout + p.stderr
        n = len(shipped)
        assert f"{n} of {n} compared scenarios passed, 0 failed" in p.stdout, p.stdout
    p = _run([venv / "bin" / "catheter-vessel", "run", "--list"], work)
    sweeps = sorted(f.stem for f in (ROOT / "models" / "sweeps").glob("*.json"))
    assert p.returncode == 0 and " ".join(shipped) in p.stdout and " ".join(sweeps) in p.stdout
    p = _run([venv / "bin" / "python", "-c", "import sys; from harness.sweep import spec\n"
              "for n in sys.argv[1:]: print(spec.load(spec.resolve(n)).name)", *sweeps], work)
    assert p.returncode == 0 and p.stdout.split() == sweeps, p.stdout + p.stderr
