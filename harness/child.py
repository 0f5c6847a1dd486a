"""FMUs run in child processes, and the fmpy FMU2Slave set-up, written once.

The calling process runs FMUs in a child Python and reads back what the child `emit`ted
(one marked JSON line on stdout): a run that crashes or hangs cannot take the caller with
it. The child then ends normally, through the interpreter's teardown, and a child that
does not exit with status 0 after its result is a failure too (the exit-time abort of
pythonfmu's own binary is gone with the project's binary layer, fmu_src/binary/README.md;
this keeps it gone).

Parent side:
- `call("module:function", timeout=..., **kwargs)`: the function's JSON result, run in a
  child (`python -m harness.child`), e.g. the co-simulation engines;
- `run_code(code)`: a Python snippet in a child (the tests' runner);
- `start_worker(args)` / `reports(proc)`: a long-lived child that answers job lines
  (harness.simulate's workers).
Child side:
- `emit(obj)`, `report(obj)` (one marked line, the process goes on);
- `Slave`: an fmpy FMU2Slave addressed by variable names, its log captured.
"""
from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

# stdlib only at import (numpy, fmpy inside the functions that need them): tests load this
# file by its path in a venv that has fmpy and nothing of the project
MARK = "@@HARNESS_CHILD@@"


class ChildFailed(RuntimeError):
    """The child emitted nothing: it crashed, raised or timed out (the message has its
    output)."""


# ---- parent side -----------------------------------------------------------------------
def child_env(extra: dict | None = None) -> dict:
    """The environment of a child: ours without PYTHONPATH (the child imports the
    installed or checked-out harness, not whatever the caller had on its path)."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.update(extra or {})
    return env


def parse(stdout: str):
    """The object a child emitted (the last marked line), or raise KeyError."""
    for line in reversed(stdout.splitlines()):
        if line.startswith(MARK):
            return json.loads(line[len(MARK):])
    raise KeyError("no result")


def _result(p, what: str):
    try:
        obj = parse(p.stdout)
    except KeyError:
        raise ChildFailed(f"{what}: the child emitted no result (rc {p.returncode})\n"
                          f"--- stdout\n{p.stdout[-4000:]}\n--- stderr\n{p.stderr[-4000:]}"
                          ) from None
    if p.returncode != 0:
        raise ChildFailed(f"{what}: the child emitted its result, then exited with status "
                          f"{p.returncode}\n--- stderr\n{p.stderr[-4000:]}")
    return obj


def _run(argv, what, timeout, env=None, cwd=None):
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                           env=child_env(env), cwd=cwd)
    except subprocess.TimeoutExpired as e:
        raise ChildFailed(f"{what}: timed out after {timeout} s\n--- stdout\n{e.stdout}\n"
                          f"--- stderr\n{e.stderr}") from None
    return p


def call(target: str, timeout: float = 900, **kwargs):
    """Run `target` ("package.module:function") with `kwargs` (JSON) in a child process
    and return its (JSON) result."""
    argv = [sys.executable, "-m", "harness.child", json.dumps({"target": target,
                                                                 "kwargs": kwargs})]
    return _result(_run(argv, target, timeout), target)


def run_code(code: str, timeout: float = 300, python: str | None = None,
             env: dict | None = None, cwd=None, with_output: bool = False, path=()):
    """Run the snippet `code` (dedented) in a fresh `python` (default: this interpreter),
    with the folders `path` first on its sys.path, and return what it emitted
    (with_output: (object, stdout, stderr)); a non-zero exit status is a ChildFailed."""
    prelude = "".join(f"import sys; sys.path.insert(0, {str(p)!r})\n" for p in path)
    with tempfile.NamedTemporaryFile("w", suffix="_child.py", delete=False) as f:
        f.write(prelude + textwrap.dedent(code))
        script = f.name
    try:
        p = _run([python or sys.executable, script], "child", timeout, env, cwd)
    finally:
        os.unlink(script)
    obj = _result(p, "child")
    return (obj, p.stdout, p.stderr) if with_output else obj


def start_worker(module: str, args=(), stderr=None) -> subprocess.Popen:
    """A long-lived child `python -m module args...` reading job lines on stdin and
    writing marked report lines (`report`) on stdout."""
    return subprocess.Popen([sys.executable, "-m", module, *map(str, args)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
                            text=True, env=child_env())


def reports(proc):
    """The objects a worker reports, as they come (ends when its stdout closes)."""
    for line in proc.stdout:
        if line.startswith(MARK):
            yield json.loads(line[len(MARK):])


# ---- child side ------------------------------------------------------------------------
def _jsonable(x):
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, bytes):
        return x.hex()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def report(obj) -> None:
    """Write obj as one marked line on stdout (the process goes on)."""
    sys.stdout.write(MARK + json.dumps(obj, default=_jsonable) + "\n")
    sys.stdout.flush()


def emit(obj) -> None:
    """Write obj as the child's result and end the process (normally: sys.exit(0))."""
    report(obj)
    sys.exit(0)


class Slave:
    """An FMI 2 co-simulation instance (fmpy FMU2Slave) addressed by variable names.

    Slave(fmu, start={name: value}) extracts (unless unzip_dir is given), instantiates
    with logging on, sets the start values and runs initialization (unless
    initialize=False). Log messages go to self.log as (status, message); `step` returns
    the doStep status (0 OK, 2 discard, ...) instead of raising. `self.fmu` is the
    FMU2Slave (e.g. for fmpy.simulate_fmu(fmu_instance=...))."""

    def __init__(self, fmu, start: dict | None = None, instance_name: str = "inst",
                 initialize: bool = True, unzip_dir=None, start_time: float = 0.0,
                 model_description=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE

        self.unzip_dir = str(unzip_dir or extract(str(fmu)))
        self.md = model_description or read_model_description(self.unzip_dir)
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

    def initialize(self, start: dict) -> None:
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


def _main(argv) -> None:
    """`python -m harness.child '{"target": "module:function", "kwargs": {...}}'`."""
    a = json.loads(argv[0])
    module, func = a["target"].split(":")
    emit(getattr(importlib.import_module(module), func)(**a["kwargs"]))


if __name__ == "__main__":
    _main(sys.argv[1:])
