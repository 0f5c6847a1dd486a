"""Issue 6, robustness of the built CatheterVessel FMU in fmpy (every run in a child
process, tests/fmu_util.py): bad values of every docs/model.md §7 input and parameter, extreme
and mixed communication step sizes, rollback with another input, serialized state
across processes, determinism across processes, many instances, instantiate/free
memory, hard runs, and a hypothesis fuzz of input sequences through one instance.

Counts and measured figures are recorded (harness.reliability.record) only when
`python -m harness reliability --run-tests` runs these tests; a plain test run writes
nothing."""
import json
import math
import subprocess
import sys
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fmu_util import ROOT, TESTS, built_fmu, run_py
from harness.reliability import record   # no-op unless `python -m harness reliability --run-tests`

N = 20
SCALARS = ["tip.x", "tip.y", "tip.angle", "proximal.x", "proximal.F_x", "contact.F_n",
           "contact.F_t", "contact.count", "contact.max_penetration"]
DEG = math.pi / 180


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


# ---- bad values (docs/model.md §7) ------------------------------------------------------------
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
    mode: exitInitializationMode refuses (fmi2Error, the instance stays in
    Initialization Mode, where doStep is an error too), reset + good value runs."""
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
            pre = call(b.get, all_outputs(b))       # before initialization: not allowed
            b.fmu.setupExperiment(startTime=0.0)
            b.fmu.enterInitializationMode()
            sr = call(b.set, {{name: x}})
            ei = call(b.fmu.exitInitializationMode)
            rc = b.step(0.0, 1e-3)
            fin = finite(b.get(all_outputs(b)))
            held = b.get(["tip.x", "tip.y", "proximal.x", "contact.count"])
            rc2 = b.step(0.0, 1e-3)                 # the refusal stays
            msgs = [m for lv, m in b.log if lv >= 2]
            b.fmu.reset()
            b.initialize({{}})
            ok = [b.step(0.0, 1e-3), b.step(1e-3, 1e-3)]
            fin = fin and finite(b.get(all_outputs(b)))
            b.fmu.terminate(); b.fmu.freeInstance()
            out["init"].append(dict(name=name, x=x, set=sr, exit_init=ei, step=rc, msgs=msgs,
                                    finite=fin, pre_finite=pre, held=held, step2=rc2,
                                    after_reset=ok))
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
        refused = c["exit_init"] == 3 and c["step"] == 3
        if not (refused and 4 not in statuses and c["after_reset"] == [0, 0]
                and _named(c["msgs"], c["name"], c["x"])):
            fails.append(("initialization", c))
    assert not fails, "\n".join(map(repr, fails))
    record("bad_values", {
        "cases": len(res["inputs"]) + len(res["init"]),
        "while_stepping": len(res["inputs"]), "at_initialization": len(res["init"]),
        "variables": sorted({c["name"] for c in res["inputs"] + res["init"]})})


def test_outputs_finite_after_refused_initialization(bad_runs):
    """Was a bug (every Real output NaN after a refused initialization, and before
    initialization). Now the outputs read those of the start-value model at t = 0
    (straight catheter, tip at n l, base at 0), while doStep keeps refusing; before
    initialization a get is refused (fmi2Error: FMI 2.0 allows it from Initialization
    Mode on)."""
    init = bad_runs["init"]
    assert {c["pre_finite"] for c in init} == {3}   # get before initialization: fmi2Error
    nan_cases = [(c["name"], c["x"]) for c in init if not c["finite"]]
    assert nan_cases == [], f"{len(nan_cases)} cases with NaN outputs: {nan_cases[:5]}"
    for c in init:
        if c["step"] in (2, 3):                   # refused at doStep: refused again
            assert c["step2"] in (2, 3), c
            assert c["held"] == {"tip.x": N * 1e-4, "tip.y": 0.0, "proximal.x": 0.0,
                                 "contact.count": 0}, c
    assert sum(c["step"] in (2, 3) for c in init) > 50
    record("refused_initialization", {
        "cases": len(init), "finite_outputs": sum(c["finite"] for c in init),
        "refused_at_doStep": sum(c["step"] in (2, 3) for c in init)})


# ---- communication step sizes ------------------------------------------------------------
def test_step_sizes_tiny_huge_mixed_and_bad(fmu):
    res = child(f"""
        import random
        fmu = {str(fmu)!r}
        ud = extract(fmu)
        r = {{}}
        start = {{"vessel.K_v": 1e6}}
        def fresh(name):
            return Slave(fmu, unzip_dir=ud, start=start, instance_name=name)
        for h, n, t_from in [(1e-9, 50, 0.0), (1e-9, 50, 0.05), (1e-6, 50, 0.0),
                             (1e-6, 50, 0.05), (0.1, 2, 0.0), (1.0, 1, 0.0)]:
            s = fresh(f"h{{h}}")
            t, bad = run(s, 0.0, round(t_from / 1e-3))
            t, bad2 = run(s, t, n, h=h)
            o = s.get(all_outputs(s))
            r[f"{{h:g}}@{{t_from:g}}"] = dict(bad=bad + bad2, finite=finite(o), x=o["proximal.x"],
                                         t=t, count=o["contact.count"])
        # 0.1 s steps against 1 ms steps: tip position at 0.1, 0.2, 0.3, 0.4 s
        a, b = fresh("coarse"), fresh("fine")
        dev, t = [], 0.0
        for k in range(4):
            assert a.step(0.1 * k, 0.1) == 0, a.log
            t, bad = run(b, t, 100)
            assert not bad, bad
            pa, pb = a.get(["tip.x", "tip.y"]), b.get(["tip.x", "tip.y"])
            dev.append(math.hypot(pa["tip.x"] - pb["tip.x"], pa["tip.y"] - pb["tip.y"]))
        r["dev"] = dev
        r["fine_count"] = b.get(["contact.count"])["contact.count"]
        # variable-step master: random mix of 1e-9 .. 2e-2 s
        rng = random.Random(6)
        s = fresh("mix")
        t, hs, bad = 0.0, [], []
        while t < 0.15:
            h = rng.choice([1e-9, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 3e-3, 2e-2])
            rc = s.step(t, h)
            if rc: bad.append((t, h, rc))
            o = s.get(all_outputs(s))
            if not finite(o): bad.append((t, h, "nan"))
            t += h; hs.append(h)
        r["mix"] = dict(n=len(hs), bad=bad, t=t, x=s.get(["proximal.x"])["proximal.x"])
        # zero/negative/non-finite steps refused with a message, the instance continues
        r["refused"] = []
        for h in [0.0, -0.0, -1e-3, -1e-9, nan, inf, -inf]:
            n0 = len(s.log)
            r["refused"].append((repr(h), s.step(t, h), [m for lv, m in s.log[n0:] if lv >= 2]))
        r["after"] = s.step(t, 1e-3)
        emit(r)
    """)
    for key, c in res.items():
        if "@" in key:
            assert c["bad"] == [] and c["finite"], (key, c)
            assert c["x"] == pytest.approx(1e-3 * c["t"], rel=1e-9, abs=1e-15), key
    tol = 1e-9   # m: 0.1 s vs 1 ms communication steps; the FMU sub-steps on a fixed grid
    assert max(res["dev"]) <= tol, res["dev"]
    assert res["fine_count"] > 0
    m = res["mix"]
    assert m["bad"] == [] and m["n"] > 20
    assert m["x"] == pytest.approx(1e-3 * m["t"], rel=1e-9)
    for h, rc, msgs in res["refused"]:
        assert rc in (2, 3), h
        assert any("communicationStepSize" in x for x in msgs), (h, msgs)
    assert res["after"] == 0
    record("step_sizes", {
        "accepted": [1e-9, 1e-6, 0.1, 1.0], "mixed_master_steps": m["n"],
        "refused": [h for h, _, _ in res["refused"]],
        "tip_dev_0.1s_vs_1ms_m": max(res["dev"]), "tip_dev_tolerance_m": tol})


# ---- rollback, serialized state, determinism --------------------------------------------
def test_rollback_then_other_input_equals_fresh_run(fmu):
    res = child(f"""
        fmu = {str(fmu)!r}
        ud = extract(fmu)
        A = {{"v_proximal": 3e-3, "vessel.mu_s0": 0.2, "vessel.K_v": 5e5}}
        B = {{"v_proximal": -1e-3, "vessel.K_v": 2e6, "vessel.mu_d0": 0.02}}
        hs = [1e-3, 5e-4, 2e-3, 1e-4, 3e-3] * 4
        def cont(s, t, u):
            s.set(u)
            for h in hs:
                assert s.step(t, h) == 0, s.log
                t += h
            return s.get(all_outputs(s))
        s = Slave(fmu, unzip_dir=ud, start={{"vessel.K_v": 1e6}}, instance_name="s")
        t1, bad = run(s, 0.0, 50)
        st = s.fmu.getFMUstate()
        a = cont(s, t1, A)
        s.fmu.setFMUstate(st)
        a2 = cont(s, t1, {{**A, "v_proximal": 2e-3}})
        s.fmu.setFMUstate(st)
        b = cont(s, t1, B)
        f = Slave(fmu, unzip_dir=ud, start={{"vessel.K_v": 1e6}}, instance_name="f")
        t, bad2 = run(f, 0.0, 50)
        fb = cont(f, t, B)
        emit(dict(a=a, a2=a2, b=b, fb=fb, bad=bad + bad2))
    """)
    assert res["bad"] == []
    assert res["b"] == res["fb"]            # bitwise, every output
    assert res["a"] != res["b"] and res["a"] != res["a2"]
    assert res["b"]["contact.count"] > 0


DET_RUN = """
    import sys
    fmu = {fmu!r}
    blob_in = {blob!r}
    sched = [(1e-3 if k % 4 else 3e-3, {{"v_proximal": 1e-3 * (1 + (k % 5)) * (-1) ** (k // 17),
              "vessel.K_v": 1e6 + 1e4 * k, "vessel.mu_s0": 0.08 + 1e-3 * (k % 7)}})
             for k in range(80)]
    def go(s, t, ks):
        rows = []
        for k in ks:
            h, u = sched[k]
            s.set(u)
            assert s.step(t, h) == 0, s.log
            t += h
            rows.append(s.get(all_outputs(s)))
        return t, rows
    s = Slave(fmu, start={{"friction.law": 1}}, instance_name="det")
    t, rows1 = go(s, 0.0, range(40))
    blob = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
    t, rows2 = go(s, t, range(40, 80))
    out = dict(rows=rows1 + rows2, blob=blob.hex(), t1=sum(h for h, _ in sched[:40]))
    if blob_in:
        f = Slave(fmu, instance_name="other")
        f.fmu.setFMUstate(f.fmu.deSerializeFMUstate(bytes.fromhex(blob_in)))
        out["cont"] = go(f, out["t1"], range(40, 80))[1]
    emit(out)
"""


def test_determinism_and_serialized_state_across_processes(fmu):
    """Two processes: the same schedule gives the same bits; a state serialized in the
    first, deserialized in the second into a new instance, continues bitwise equal."""
    p1 = child(DET_RUN.format(fmu=str(fmu), blob=""))
    p2 = child(DET_RUN.format(fmu=str(fmu), blob=p1["blob"]))
    assert len(p1["rows"]) == 80
    assert p1["rows"] == p2["rows"]
    assert p2["cont"] == p1["rows"][40:]
    assert any(r["contact.count"] > 0 for r in p1["rows"])
    record("determinism", {"processes": 2, "steps_compared": 80,
                           "outputs_per_step": len(p1["rows"][0]),
                           "state_bytes": len(p1["blob"]) // 2})


# ---- many instances, instantiate/free memory --------------------------------------------
def test_fifty_instances_interleaved_equal_solo(fmu5):
    res = child(f"""
        fmu = {str(fmu5)!r}
        ud = extract(fmu)
        def par(k):
            return {{"vessel.K_v": 1e5 * (1 + k), "vessel.mu_s0": 0.05 + 0.005 * k,
                    "vessel.mu_d0": 0.03, "v_proximal": 1e-3 * (1 + k % 3),
                    "vessel.alpha": math.radians(2 + k % 7), "vessel.R_v": 5e-4 + 1e-5 * (k % 4)}}
        insts = [Slave(fmu, unzip_dir=ud, start=par(k), instance_name=f"i{{k}}") for k in range(50)]
        t, bad = 0.0, []
        for j in range(30):
            for k, s in enumerate(insts):
                rc = s.step(t, 1e-3)
                if rc: bad.append((k, j, rc))
            t += 1e-3
        inter = [s.get(all_outputs(s)) for s in insts]
        solo = []
        for k in range(50):
            s = Slave(fmu, unzip_dir=ud, start=par(k), instance_name=f"solo{{k}}")
            tt, b = run(s, 0.0, 30)
            bad += b
            solo.append(s.get(all_outputs(s)))
            s.fmu.terminate(); s.fmu.freeInstance()
        emit(dict(inter=inter, solo=solo, bad=bad))
    """)
    assert res["bad"] == []
    mism = [k for k in range(50) if res["inter"][k] != res["solo"][k]]
    assert mism == []
    assert len({r["contact.F_n"] for r in res["inter"]}) > 10   # the parameters differ
    assert all(finite for r in res["inter"] for finite in [all(map(math.isfinite, r.values()))])
    record("instances", {"interleaved": 50, "steps_each": 30, "links": 5})


def test_instantiate_free_500_rss_growth(fmu5):
    res = child(f"""
        import os, psutil
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave
        fmu = {str(fmu5)!r}
        ud = extract(fmu)
        md = read_model_description(fmu)
        proc = psutil.Process(os.getpid())
        rss = {{}}
        bad = []
        for k in range(500):
            s = FMU2Slave(guid=md.guid, unzipDirectory=ud,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"c{{k}}")
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode(); s.exitInitializationMode()
            s.doStep(0.0, 1e-3)
            x = s.getReal([0])[0]
            s.terminate(); s.freeInstance()
            if k + 1 in (50, 500):
                rss[k + 1] = proc.memory_info().rss
        emit(dict(rss=rss))
    """, timeout=200)
    growth = (res["rss"]["500"] - res["rss"]["50"]) / 2 ** 20
    print(f"RSS growth over instantiate/free cycles 50..500: {growth:.1f} MB")
    assert growth < 50
    record("instantiate_free", {"cycles": 500, "rss_growth_MB_50_to_500": round(growth, 2),
                                "bound_MB": 50, "rss_MB_at_50": round(res["rss"]["50"] / 2 ** 20, 1)})


# ---- hard runs ---------------------------------------------------------------------------
def test_hard_runs_finite(fmu):
    res = child(f"""
        fmu = {str(fmu)!r}
        ud = extract(fmu)
        cases = {{
            "K_v=0 (no wall)": ({{"vessel.K_v": 0.0}}, lambda t: {{}}),
            "K_v=1e3 N/mm^1.5": ({{"vessel.K_v": 3.16e7}}, lambda t: {{}}),
            "reversal every 10 ms": ({{"vessel.K_v": 1e6}},
                lambda t: {{"v_proximal": 2e-3 if int(round(t * 1e3)) // 10 % 2 == 0 else -2e-3}}),
            "retraction after insertion": ({{"vessel.K_v": 1e6, "vessel.mu_s0": 0.2}},
                lambda t: {{"v_proximal": 3e-3 if t < 0.06 - 1e-12 else -3e-3}}),
        }}
        r = {{}}
        for name, (start, u) in cases.items():
            s = Slave(fmu, unzip_dir=ud, start=start, instance_name=name[:8])
            names = all_outputs(s)
            t, bad, fmax, nan_at, cnt = 0.0, [], 0.0, None, 0
            for k in range(120):
                s.set(u(t))
                rc = s.step(t, 1e-3)
                if rc: bad.append((t, rc))
                t += 1e-3
                o = s.get(names)
                if not finite(o) and nan_at is None: nan_at = t
                fmax = max(fmax, max(abs(o[n]) for n in ("proximal.F_x", "contact.F_n", "contact.F_t")))
                cnt = max(cnt, o["contact.count"])
            r[name] = dict(bad=bad, nan_at=nan_at, fmax=fmax, max_count=cnt,
                           x=s.get(["proximal.x"])["proximal.x"], errors=s.messages(2))
        emit(r)
    """)
    for name, c in res.items():
        assert c["bad"] == [] and c["nan_at"] is None, (name, c)
        assert math.isfinite(c["fmax"]) and c["fmax"] < 10.0, (name, c)
    assert res["K_v=0 (no wall)"]["max_count"] == 0 or res["K_v=0 (no wall)"]["fmax"] < 1e-2
    assert res["K_v=1e3 N/mm^1.5"]["max_count"] > 0
    assert abs(res["reversal every 10 ms"]["x"]) < 3e-5
    record("hard_runs", {name: {"steps": 120, "max_force_N": c["fmax"],
                                "max_contacts": c["max_count"]} for name, c in res.items()})


# ---- hypothesis fuzz: input sequences through ONE instance in one child ------------------
FUZZ_SERVER = CHILD + """
import json, sys, os
from harness.child import report
s = Slave({fmu!r}, start={{"vessel.K_v": 1e6}}, instance_name="fuzz")
names = all_outputs(s)
t0, bad = run(s, 0.0, 10)
st0 = s.fmu.getFMUstate()
for line in sys.stdin:
    req = json.loads(line)
    if req is None:
        break
    s.fmu.setFMUstate(st0)
    t, saved, res = t0, None, []
    for op in req:
        n0 = len(s.log)
        r = {{"op": op[0]}}
        if op[0] == "set":
            r["rc"] = call(s.set, {{op[1]: op[2]}})
        elif op[0] == "step":
            r["rc"] = s.step(t, op[1])
            if r["rc"] == 0:
                t += op[1]
        elif op[0] == "save":
            saved = (s.fmu.getFMUstate(), t)
        elif op[0] == "restore" and saved:
            r["rc"] = call(s.fmu.setFMUstate, saved[0]); t = saved[1]
        r["finite"] = finite(s.get(names))
        r["msgs"] = [m for lv, m in s.log[n0:] if lv >= 2]
        res.append(r)
    report(res)
"""
DEFAULTS = {"v_proximal": 1e-3, "vessel.K_v": 1e6, "vessel.mu_s0": 0.08, "vessel.mu_d0": 0.04,
            "vessel.mu_s_slope": 0.0, "vessel.mu_d_slope": 0.0}
VALUES = {"v_proximal": [-3e-3, -1e-3, 0.0, 1e-3, 3e-3, math.nan, math.inf, -math.inf],
          "vessel.K_v": [0.0, 1e4, 1e6, 3.16e7, -1.0, math.nan, math.inf],
          "vessel.mu_s0": [0.0, 0.05, 0.1, 0.3, -0.01, math.nan],
          "vessel.mu_d0": [0.0, 0.02, 0.07, 0.2, -0.01, math.inf],
          "vessel.mu_s_slope": [0.0, math.nan, math.inf],
          "vessel.mu_d_slope": [0.0, -math.inf, math.nan]}
STEPS = [1e-4, 1e-3, 5e-3, 2e-2, 0.0, -1e-3, math.nan, math.inf]
OPS = st.one_of(
    st.sampled_from(sorted(VALUES)).flatmap(
        lambda n: st.sampled_from(VALUES[n]).map(lambda x: ("set", n, x))),
    st.sampled_from(STEPS).map(lambda h: ("step", h)),
    st.just(("save",)), st.just(("restore",)))
FUZZ = {"examples": 0, "ops": 0, "refused_steps": 0}


def _invalid(u: dict) -> set:
    bad = {n for n, x in u.items() if not math.isfinite(x)}
    bad |= {n for n in ("vessel.K_v", "vessel.mu_s0", "vessel.mu_d0") if u[n] < 0}
    if not bad and u["vessel.mu_d0"] > u["vessel.mu_s0"]:
        bad |= {"vessel.mu_d0", "vessel.mu_s0"}
    return bad


@pytest.fixture(scope="module")
def fuzz_server(fmu):
    """One child instance for all fuzz examples (harness.child's report protocol); at
    the end it exits normally, with status 0 (no abort at exit)."""
    from harness.child import child_env, reports
    code = f"import sys; sys.path.insert(0, {str(TESTS)!r})\n" + FUZZ_SERVER.format(fmu=str(fmu))
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         cwd=ROOT, env=child_env())
    answers = reports(p)

    def ask(seq):
        p.stdin.write(json.dumps(seq) + "\n"); p.stdin.flush()
        for res in answers:
            return res
        raise AssertionError(f"fuzz child died (rc {p.wait()})")
    yield ask
    p.stdin.write("null\n"); p.stdin.flush()
    assert p.wait(timeout=60) == 0
    record("fuzz", dict(FUZZ, max_examples=25, instances=1))


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seq=st.lists(OPS, min_size=1, max_size=12))
def test_fuzz_input_sequences_one_instance(fuzz_server, seq):
    res = fuzz_server(seq)
    FUZZ["examples"] += 1
    FUZZ["ops"] += len(seq)
    u, saved = dict(DEFAULTS), None
    for op, r in zip(seq, res):
        assert r.get("rc", 0) != 4 and r["finite"], (op, r)
        if op[0] == "set":
            u[op[1]] = op[2]
            assert r["rc"] in (0, 2, 3), (op, r)
        elif op[0] == "save":
            saved = dict(u)
        elif op[0] == "restore" and saved is not None:
            assert r["rc"] == 0, (op, r)
            u = dict(saved)
        elif op[0] == "step":
            h = op[1]
            if not (math.isfinite(h) and h > 0):
                assert r["rc"] in (2, 3) and any("communicationStepSize" in m for m in r["msgs"])
                FUZZ["refused_steps"] += 1
            elif _invalid(u):
                assert r["rc"] in (2, 3), (op, u, r)
                assert any(n in m for n in _invalid(u) for m in r["msgs"]), (op, u, r)
                FUZZ["refused_steps"] += 1
            else:
                assert r["rc"] == 0, (op, u, r)


# ---- polyline vessel: long insertion (short CI version of benchmarks/long_run.py), escape --
sys.path.insert(0, str(ROOT / "benchmarks"))
import long_run  # noqa: E402  (the long run's child code and the vessel's end ray)

SHORT_BENDS = ROOT / "models" / "vessels" / "short_bends.csv"   # bends from 8 mm on


def _build_polyline(tmp, n_links, vessel):
    out = tmp / f"CatheterVessel_{n_links}_{vessel.stem}.fmu"
    subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--links", str(n_links),
                    "--vessel", str(vessel), "--out", str(out)], check=True,
                   capture_output=True, timeout=300)
    return out


def _check_long(res, insert):
    assert res["bad"] == [] and res["nan_at"] is None, res
    assert res["steps"] == res["planned"], res
    m = res["max"]
    assert all(math.isfinite(m[k]) for k in ("F_x", "F_n", "F_t", "E", "pen")), m
    assert m["F_n"] < 10.0 and m["F_x"] < 10.0, m             # N: as test_hard_runs_finite
    assert m["count"] > 0                                      # the bends were reached
    # energy bounded: the elastic energy never exceeds the work the base has done
    # (W - E is the dissipated energy, >= 0 for a passive model) and W > 0
    assert res["W"] > 0, res["W"]
    assert m["W_minus_E"] >= -0.02 * m["E"], m


def test_polyline_insertion_and_retraction(tmp_path):
    """Issue 6 long run, shortened for CI: 60 links (6 mm) through short_bends.csv (three
    8 deg bends from x = 8 mm on), 5 mm insertion at 5 mm/s then 2 mm retraction, 10 ms
    communication steps. The full run (200 links, 50 mm through tortuous.csv, 1 ms) is
    benchmarks/long_run.py -> benchmarks/long_run.md."""
    fmu = _build_polyline(tmp_path, 60, SHORT_BENDS)
    res = run_py(long_run.child_code(fmu, 60, SHORT_BENDS, 5e-3, 2e-3, 5e-3, 1e-2), timeout=300)
    _check_long(res, 5e-3)
    assert res["rows"][-1]["x_b"] == pytest.approx(3e-3, rel=1e-9)
    record("polyline_run", {"vessel": SHORT_BENDS.name, "links": 60, "insert_mm": 5,
                            "retract_mm": 2, "dt_s": 1e-2, "steps": res["steps"],
                            "wall_s": round(res["wall_s"], 2),
                            "max_force_N": max(res["max"][k] for k in ("F_x", "F_n", "F_t")),
                            "max_elastic_energy_J": res["max"]["E"], "base_work_J": res["W"],
                            "max_contacts": res["max"]["count"]})


def test_polyline_escape_follows_end_ray(tmp_path):
    """A catheter pushed beyond the polyline's last point: the vessel's end segment
    continues as a straight ray (vessel.py), the distal part follows it, finite forces,
    no NaN, no refused step."""
    csv = tmp_path / "short.csv"
    # straight to x = 6 mm (the base's travel), one 8 deg bend, last point at x = 7 mm
    csv.write_text("x_m,y_m,R_v_m\n0,0,0.0006\n0.006,0,0.0006\n0.007,0.00014054,0.0006\n")
    fmu = _build_polyline(tmp_path, 20, csv)
    res = run_py(long_run.child_code(fmu, 20, csv, 6e-3, 0.0, 5e-3, 1e-2), timeout=300)
    _check_long(res, 6e-3)
    clearance = 1e-4
    assert res["past_end"] > 0.5e-3, res["past_end"]          # the tip left the polyline
    assert res["max"]["lat"] <= clearance + res["max"]["pen"] + 1e-6, res["max"]
    record("escape", {"past_end_mm": res["past_end"] * 1e3,
                      "max_lateral_offset_mm": res["max"]["lat"] * 1e3,
                      "clearance_mm": clearance * 1e3,
                      "max_force_N": max(res["max"][k] for k in ("F_x", "F_n", "F_t"))})
