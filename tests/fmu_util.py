"""Shared helpers for tests that run FMUs (import as `fmu_util` from tests/).

A process that loaded a numpy-using pythonfmu FMU often aborts at exit (rc 134, SPEC 8),
so every FMU run happens in a child process: `run_py(code)` runs a Python snippet in a
subprocess and returns what the snippet passed to `emit(...)` (JSON). The child has
tests/ on sys.path and this module's child-side helpers (`Slave`, `emit`, `simulate`)
ready to import:

    res = run_py(f'''
        from fmu_util import Slave, emit
        s = Slave({str(fmu)!r}, start={{"vessel.K_v": 1e6}})
        s.step(0.0, 1e-3)
        emit(s.get(["tip.x", "contact.count"]))
    ''')

Parent side: run_py, run_many (children in parallel), built_fmu (a cached build per
n_links per test session).
Child side:  emit, Slave (fmpy FMU2Slave by variable name, log captured), simulate.
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
_MARK = "@@FMU_UTIL_RESULT@@"


# ---- parent side -----------------------------------------------------------------------
class ChildFailed(AssertionError):
    pass


def run_py(code: str, timeout: float = 300, python: str | None = None,
           env: dict | None = None, cwd=None, with_output: bool = False):
    """Run `code` (dedented) in a fresh `python` (default: this interpreter) and return
    the object it emitted (with_output: (object, stdout, stderr)). Raises ChildFailed
    with the child's output if it emitted nothing (crash, exception, timeout). The
    child's exit status after emit is ignored (emit ends it with os._exit(0))."""
    code = textwrap.dedent(code)
    prelude = (f"import sys; sys.path.insert(0, {str(TESTS)!r})\n")
    full_env = dict(os.environ)
    full_env.pop("PYTHONPATH", None)
    full_env.update(env or {})
    with tempfile.NamedTemporaryFile("w", suffix="_child.py", delete=False) as f:
        f.write(prelude + code)
        script = f.name
    try:
        p = subprocess.run([python or sys.executable, script], capture_output=True,
                           text=True, timeout=timeout, env=full_env, cwd=cwd or ROOT)
    except subprocess.TimeoutExpired as e:
        raise ChildFailed(f"child timed out after {timeout} s\n--- stdout\n{e.stdout}\n"
                          f"--- stderr\n{e.stderr}") from None
    finally:
        os.unlink(script)
    for line in reversed(p.stdout.splitlines()):
        if line.startswith(_MARK):
            obj = json.loads(line[len(_MARK):])
            return (obj, p.stdout, p.stderr) if with_output else obj
    raise ChildFailed(f"child emitted no result (rc {p.returncode})\n--- stdout\n"
                      f"{p.stdout[-4000:]}\n--- stderr\n{p.stderr[-4000:]}")


def run_many(codes, **kw) -> list:
    """run_py for several snippets at once (one child process each, in parallel)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=max(1, len(codes))) as ex:
        return list(ex.map(lambda c: run_py(c, **kw), codes))


_BUILD_DIR = None


@functools.lru_cache(maxsize=None)
def built_fmu(n_links: int = 20) -> Path:
    """Build the CatheterVessel FMU with n_links once per test session (temp dir)."""
    global _BUILD_DIR
    if _BUILD_DIR is None:
        _BUILD_DIR = Path(tempfile.mkdtemp(prefix="fmu_util_"))
        import atexit
        atexit.register(shutil.rmtree, _BUILD_DIR, True)
    out = _BUILD_DIR / f"CatheterVessel_{n_links}.fmu"
    p = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--links", str(n_links),
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    if p.returncode != 0 or not out.is_file():
        raise ChildFailed(f"build failed (rc {p.returncode})\n{p.stdout}\n{p.stderr}")
    return out


# ---- child side ------------------------------------------------------------------------
def _jsonable(x):
    try:
        import numpy as np
        if isinstance(x, np.ndarray):
            return x.tolist()
        if isinstance(x, np.generic):
            return x.item()
    except ImportError:
        pass
    if isinstance(x, bytes):
        return x.hex()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def emit(obj) -> None:
    """Print obj as the child's result and end the process at once (os._exit(0): no
    interpreter teardown, which is where pythonfmu+numpy processes abort)."""
    sys.stdout.write(_MARK + json.dumps(obj, default=_jsonable) + "\n")
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


class Slave:
    """An FMI 2 co-simulation instance (fmpy) addressed by variable names.

    Slave(fmu, start={name: value}) instantiates, sets the start values, and runs
    initialization (unless initialize=False). Log messages go to self.log as
    (status, message); `step` returns the doStep status (0 OK, 2 discard, ...)
    instead of raising."""

    def __init__(self, fmu, start: dict | None = None, instance_name: str = "inst",
                 initialize: bool = True, unzip_dir=None, start_time: float = 0.0):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import defaultCallbacks

        self.md = read_model_description(str(fmu))
        self.unzip_dir = unzip_dir or extract(str(fmu))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list = []

        def logger(env, instance, status, category, message):
            self.log.append((int(status), message.decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        self._callbacks = cb  # keep the ctypes callback alive
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self.start_time = start_time
        if initialize:
            self.initialize(start or {})

    def initialize(self, start: dict):
        self.fmu.setupExperiment(startTime=self.start_time)
        self.fmu.enterInitializationMode()
        self.set(start)
        self.fmu.exitInitializationMode()

    def vr(self, name: str) -> int:
        return self.vars[name].valueReference

    def set(self, values: dict) -> None:
        for name, x in values.items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(x)])
            elif v.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([v.valueReference], [int(x)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(x)])
            else:
                self.fmu.setString([v.valueReference], [str(x)])

    def get(self, names) -> dict:
        out = {}
        for name in names:
            v = self.vars[name]
            if v.type == "Real":
                out[name] = self.fmu.getReal([v.valueReference])[0]
            elif v.type in ("Integer", "Enumeration"):
                out[name] = self.fmu.getInteger([v.valueReference])[0]
            elif v.type == "Boolean":
                out[name] = bool(self.fmu.getBoolean([v.valueReference])[0])
            else:
                out[name] = self.fmu.getString([v.valueReference])[0]
        return out

    def outputs(self) -> list:
        return [v.name for v in self.md.modelVariables if v.causality == "output"]

    def step(self, t: float, dt: float) -> int:
        from fmpy.fmi1 import FMICallException
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            return 0
        except FMICallException as e:
            return int(e.status)

    def messages(self, min_status: int = 0) -> list:
        return [m for s, m in self.log if s >= min_status]


def simulate(fmu, start: dict | None = None, stop_time: float = 0.4, dt: float = 1e-3,
             output=None):
    """fmpy.simulate_fmu with a fixed communication step (pass output_interval: fmpy
    ignores step_size for co-simulation). Returns {name: list} with 'time'."""
    from fmpy import simulate_fmu
    res = simulate_fmu(str(fmu), start_time=0.0, stop_time=stop_time, output_interval=dt,
                       start_values=start or {}, output=output)
    return {n: res[n].tolist() for n in res.dtype.names}
