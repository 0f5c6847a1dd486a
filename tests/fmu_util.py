"""Helpers for tests that run FMUs (import as `fmu_util` from tests/): harness.child's
runner with tests/ on the child's path, and the FMU builds of a test session.

A process that loaded a numpy-using pythonfmu FMU often aborts at exit, so every FMU run
happens in a child process: `run_py(code)` runs a Python snippet in a subprocess and
returns what the snippet passed to `emit(...)` (JSON). The child has tests/ on sys.path,
so `from fmu_util import Slave, emit, simulate` works there:

    res = run_py(f'''
        from fmu_util import Slave, emit
        s = Slave({str(fmu)!r}, start={{"vessel.K_v": 1e6}})
        s.step(0.0, 1e-3)
        emit(s.get(["tip.x", "contact.count"]))
    ''')

Parent side: run_py, run_many (children in parallel), built_fmu / built_target (a cached
build per test session, in a temp folder; tests/conftest.py has them as fixtures),
unavailable (a host or tool that is not there: skip, or fail in CI).
Child side:  emit, Slave (harness.child), simulate.
"""
from __future__ import annotations

import atexit
import functools
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
CI = os.environ.get("CI", "").lower() == "true"   # .ci/run: every host must be there

try:
    from harness import child
except ImportError:  # a child in a venv with fmpy and nothing of the project
    _spec = importlib.util.spec_from_file_location("_harness_child", ROOT / "harness" / "child.py")
    child = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(child)
ChildFailed, Slave, emit, run_code = child.ChildFailed, child.Slave, child.emit, child.run_code


def run_py(code: str, timeout: float = 300, python: str | None = None,
           env: dict | None = None, cwd=None, with_output: bool = False):
    """harness.child.run_code with tests/ first on the child's sys.path."""
    return run_code(code, timeout=timeout, python=python, env=env, cwd=cwd or ROOT,
                    with_output=with_output, path=[TESTS])


def run_many(codes, **kw) -> list:
    """run_py for several snippets at once (one child process each, in parallel)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=max(1, len(codes))) as ex:
        return list(ex.map(lambda c: run_py(c, **kw), codes))


def unavailable(reason: str):
    """What a test needs (a host, a tool, a package) is not there: skip with `reason`,
    except in CI (CI=true), which installs every host (.ci/run), where it fails."""
    import pytest
    if CI:
        pytest.fail(f"CI=true and {reason} (.ci/run must install it)", pytrace=False)
    pytest.skip(reason)


def need_module(name: str, why: str = ""):
    """pytest.importorskip that fails in CI (unavailable); the module."""
    try:
        return importlib.import_module(name)
    except (ImportError, OSError) as e:   # OSError: a module whose shared library is missing
        unavailable(f"{name} cannot be imported ({type(e).__name__}: {e}){why}")


@functools.lru_cache(maxsize=1)
def _build_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="fmu_util_"))
    atexit.register(shutil.rmtree, d, True)
    return d


@functools.lru_cache(maxsize=None)
def built_target(*flags: str) -> Path:
    """Build an FMU with build_fmu.py and `flags` (e.g. "--links", "5" or "--drive") once
    per test session, into a temp folder."""
    name = "_".join(f.strip("-") for f in flags) or "default"
    out = _build_dir() / f"{name}.fmu"
    p = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), *flags, "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    if p.returncode != 0 or not out.is_file():
        raise ChildFailed(f"build {flags} failed (rc {p.returncode})\n{p.stdout}\n{p.stderr}")
    return out


def built_fmu(n_links: int = 20) -> Path:
    """The CatheterVessel FMU with n_links, built once per test session (temp folder)."""
    return built_target("--links", str(n_links))


# ---- child side ------------------------------------------------------------------------
def simulate(fmu, start: dict | None = None, stop_time: float = 0.4, dt: float = 1e-3,
             output=None):
    """fmpy.simulate_fmu with a fixed communication step (pass output_interval: fmpy
    ignores step_size for co-simulation). Returns {name: list} with 'time'."""
    from fmpy import simulate_fmu
    res = simulate_fmu(str(fmu), start_time=0.0, stop_time=stop_time, output_interval=dt,
                       start_values=start or {}, output=output)
    return {n: res[n].tolist() for n in res.dtype.names}
