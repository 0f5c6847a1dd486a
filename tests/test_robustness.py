"""Issue 6, robustness of the built CatheterVessel FMU in fmpy (every run in a child
process, tests/fmu_util.py): bad values of every SPEC 7 input and parameter, extreme
and mixed communication step sizes, rollback with another input, serialized state
across processes, determinism across processes, many instances, instantiate/free
memory, hard runs, and a hypothesis fuzz of input sequences through one instance.

Counts and measured figures go to docs/reliability.json (`python -m harness
reliability` renders docs/reliability.md from it)."""
import json
import math
import os
import subprocess
import sys
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmu_util import ROOT, TESTS, built_fmu, run_py

RELIABILITY = ROOT / "docs" / "reliability.json"
N = 20
SCALARS = ["tip.x", "tip.y", "tip.angle", "proximal.x", "proximal.F_x", "contact.F_n",
           "contact.F_t", "contact.count", "contact.max_penetration"]
DEG = math.pi / 180


def record(section: str, data: dict) -> None:
    """Merge one test's counts/figures into docs/reliability.json."""
    try:
        doc = json.loads(RELIABILITY.read_text())
    except (OSError, ValueError):
        doc = {}
    doc[section] = data
    RELIABILITY.parent.mkdir(exist_ok=True)
    RELIABILITY.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")


@pytest.fixture(scope="module")
def fmu():
    return built_fmu(N)


@pytest.fixture(scope="module")
def fmu5():
    return built_fmu(5)


# Child-side helpers, prepended to every child script.
CHILD = textwrap.dedent('''
    import math
    from math import nan, inf
    from fmu_util import Slave, emit
    from fmpy import extract
    from fmpy.fmi1 import FMICallException

    def all_outputs(s):
        return s.outputs()

    def finite(d):
        return all(math.isfinite(x) for x in d.values())

    def call(f, *a):
        """status of an FMI call (0 OK, 1 warning, 2 discard, 3 error, 4 fatal)"""
        try:
            f(*a)
            return 0
        except FMICallException as e:
            return int(e.status)

    def run(s, t, steps, h=1e-3, u=None):
        bad = []
        for k in range(steps):
            if u:
                s.set(u(t))
            rc = s.step(t, h)
            if rc:
                bad.append((t, rc))
            t += h
        return t, bad
''')


def child(code: str, **kw):
    return run_py(CHILD + textwrap.dedent(code), **kw)


# ---- bad values (SPEC 7) -----------------------------------------------------------------
NONFINITE = [math.nan, math.inf, -math.inf]
INPUTS = ["v_proximal", "vessel.K_v", "vessel.mu_s0", "vessel.mu_d0", "vessel.mu_s_slope",
          "vessel.mu_d_slope"]
PARAMS = ["vessel.R_v", "vessel.alpha", "vessel.x_bend", "catheter.K_c", "catheter.R_c",
          "catheter.link_length", "catheter.density", "catheter.damping", "friction.k_t"]
# (variable, value, text the log must contain besides the variable name)
BAD_INPUTS = ([(n, x) for n in INPUTS for x in NONFINITE]
              + [("vessel.K_v", -1.0), ("vessel.K_v", -1e-12), ("vessel.mu_s0", -0.01),
                 ("vessel.mu_d0", -0.01), ("vessel.mu_d0", 0.2)])      # 0.2 > mu_s0 = 0.08
BAD_PARAMS = ([(n, x) for n in PARAMS for x in NONFINITE]
              + [("vessel.R_v", 4e-4), ("catheter.R_c", 6e-4), ("vessel.R_v", -5e-4),
                 ("catheter.link_length", 0.0), ("catheter.link_length", -1e-4),
                 ("catheter.density", 0.0), ("catheter.density", -6.5e3),
                 ("catheter.K_c", 0.0), ("catheter.K_c", -8.9e-3),
                 ("vessel.alpha", 90 * DEG), ("vessel.alpha", -90 * DEG),
                 ("vessel.alpha", 2.0), ("vessel.alpha", -2.0)])
BAD_INTS = [("friction.law", 0), ("friction.law", 3), ("friction.law", -1)]


def _named(msgs, name, value) -> bool:
    texts = {repr(value), str(value), f"{value:g}" if isinstance(value, float) else str(value)}
    return any(name in m and any(t in m for t in texts) for m in msgs)


@pytest.fixture(scope="module")
def bad_runs(fmu):
    """Bad inputs set while stepping: the step is refused (discard/error) with a log
    message naming variable and value, outputs stay finite and unchanged, setFMUstate
    rolls back and the run continues. Bad inputs and parameters set in initialization
    mode: refused at exitInitializationMode or the first doStep, reset + good value runs."""
    return child(f"""
        fmu = {str(fmu)!r}
        ud = extract(fmu)
        out = {{"inputs": [], "init": []}}
        s = Slave(fmu, unzip_dir=ud, start={{"vessel.K_v": 1e6}}, instance_name="live")
        names = all_outputs(s)
        t, bad = run(s, 0.0, 30)
        assert not bad, bad
        st = s.fmu.getFMUstate()
        for name, x in {BAD_INPUTS!r}:
            before = s.get(names)
            n0 = len(s.log)
            sr = call(s.set, {{name: x}})
            rc = s.step(t, 1e-3) if sr == 0 else None
            after = s.get(names)
            msgs = [m for lv, m in s.log[n0:] if lv >= 2]
            s.fmu.setFMUstate(st)
            rc2 = s.step(t, 1e-3)
            fin = finite(s.get(names))
            s.fmu.setFMUstate(st)
            out["inputs"].append(dict(name=name, x=x, set=sr, step=rc, msgs=msgs,
                                      unchanged=before == after, finite=finite(after) and fin,
                                      after_rollback=rc2))
        for k, (name, x) in enumerate({BAD_INPUTS + BAD_PARAMS + BAD_INTS!r}):
            b = Slave(fmu, unzip_dir=ud, initialize=False, instance_name=f"b{{k}}")
            b.fmu.setupExperiment(startTime=0.0)
            b.fmu.enterInitializationMode()
            sr = call(b.set, {{name: x}})
            ei = call(b.fmu.exitInitializationMode)
            rc = b.step(0.0, 1e-3)
            fin = finite(b.get(all_outputs(b)))
            msgs = [m for lv, m in b.log if lv >= 2]
            b.fmu.reset()
            b.initialize({{}})
            ok = [b.step(0.0, 1e-3), b.step(1e-3, 1e-3)]
            fin = fin and finite(b.get(all_outputs(b)))
            b.fmu.terminate(); b.fmu.freeInstance()
            out["init"].append(dict(name=name, x=x, set=sr, exit_init=ei, step=rc, msgs=msgs,
                                    finite=fin, after_reset=ok))
        emit(out)
    """)


def test_bad_values_rejected_with_message_never_fatal(bad_runs):
    res = bad_runs
    fails = []
    for c in res["inputs"]:
        refused = c["set"] in (2, 3) or c["step"] in (2, 3)
        if not (refused and c["set"] != 4 and c["step"] != 4 and c["unchanged"]
                and c["finite"] and c["after_rollback"] == 0
                and _named(c["msgs"], c["name"], c["x"])):
            fails.append(("stepping", c))
    for c in res["init"]:
        statuses = (c["set"], c["exit_init"], c["step"])
        refused = any(x in (2, 3) for x in statuses)
        if not (refused and 4 not in statuses and c["after_reset"] == [0, 0]
                and _named(c["msgs"], c["name"], c["x"])):
            fails.append(("initialization", c))
    assert not fails, "\n".join(map(repr, fails))
    record("bad_values", {
        "cases": len(res["inputs"]) + len(res["init"]),
        "while_stepping": len(res["inputs"]), "at_initialization": len(res["init"]),
        "variables": sorted({c["name"] for c in res["inputs"] + res["init"]})})


@pytest.mark.xfail(strict=True, reason=(
    "BUG: after a bad parameter/input is refused at exitInitializationMode (status OK, "
    "error logged) and the first doStep is discarded, getReal of every Real output "
    "(tip.x, contact.F_n, joint.q[i], ...) returns NaN (no model built); the same before "
    "initialization. SPEC 7: never a NaN output."))
def test_outputs_finite_after_refused_initialization(bad_runs):
    nan_cases = [(c["name"], c["x"]) for c in bad_runs["init"] if not c["finite"]]
    assert nan_cases == [], f"{len(nan_cases)} cases with NaN outputs: {nan_cases[:5]}"
