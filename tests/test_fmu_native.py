"""The native step (fmu_src/binary/README.md): plain steps taken by the C layer through the
compiled kernel's C entry, without Python. It must be invisible but for speed: the same
outputs bit for bit as every step through Python (CATHETER_FMU_NATIVE=0), the same
refusals with the same messages, FMU states and serialization that see every native
step. Each check runs the FMU twice in one child process, native and Python-only, and
counts the slave's Python do_step calls (the proof that the native path ran)."""
import pytest

from fmu_util import ROOT, run_py

pytestmark = pytest.mark.fmu

# a child-side prelude: two instances of one FMU, native on and off, and a do_step counter
PRELUDE = '''
import math, os, sys
from fmu_util import Slave, emit
sys.path.insert(0, {src!r})
import catheter_physics as cp
START = {{**cp.read_ssv({table1!r}), **cp.read_ssv({et!r}),
         "vessel.alpha": math.radians(12.0), "vessel.x_bend": 20 * 1e-4}}
CALLS = {{}}

def instance(name, native):
    os.environ["CATHETER_FMU_NATIVE"] = "1" if native else "0"   # read at instantiation
    s = Slave({fmu!r}, start=START, instance_name=name)
    cls = next(m.CatheterVessel for k, m in list(sys.modules.items())
               if k.startswith("catheter_vessel_fmu_"))
    if not getattr(cls, "_counted", False):
        real = cls.do_step
        def counted(self, t, h):
            CALLS[self.instance_name] = CALLS.get(self.instance_name, 0) + 1
            return real(self, t, h)
        cls.do_step, cls._counted = counted, True
    return s

def stepped(s, t, steps):
    """steps 1 ms steps from t, each OK: the time after"""
    for _ in range(steps):
        assert s.step(t, 1e-3) == 0, s.log
        t += 1e-3
    return t

OUT = None
def outputs(s):
    global OUT
    if OUT is None:
        OUT = [v for v in s.md.modelVariables if v.causality == "output"]
    real = [v.valueReference for v in OUT if v.type == "Real"]
    ints = [v.valueReference for v in OUT if v.type == "Integer"]
    return [x.hex() for x in s.fmu.getReal(real)] + list(s.fmu.getInteger(ints))
'''


def prelude(fmu):
    return PRELUDE.format(src=str(ROOT / "fmu_src"), fmu=str(fmu),
                          table1=str(ROOT / "models/parameters/catheter_table1.ssv"),
                          et=str(ROOT / "models/parameters/ET.ssv"))


def test_native_steps_equal_python_steps_bit_for_bit(fmu):
    """Inputs changed every step (v_proximal) and once mid-run (K_v, mu_s_slope): all
    outputs bitwise equal to the Python path's; Python's do_step ran only for the first
    step of the native instance."""
    res = run_py(prelude(fmu) + '''
runs = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    t, rows = 0.0, []
    for k in range(300):
        s.set({"v_proximal": 1e-3 * (1 + 0.5 * math.sin(40 * t))})
        if k == 150:
            s.set({"vessel.K_v": 2.5e4, "vessel.mu_s_slope": 0.1})
        assert s.step(t, 1e-3) == 0, s.log
        t += 1e-3
        rows.append(outputs(s))
    runs[name] = rows
    s.fmu.terminate()
emit({"same": runs["native"] == runs["python"], "calls": CALLS,
      "contacts": max(r[-3] for r in runs["native"]),
      "first_diff": next((i for i, (a, b) in enumerate(zip(runs["native"], runs["python"])) if a != b), None)})
''')
    assert res["calls"] == {"native": 1, "python": 300}
    assert res["contacts"] > 0          # the run has contact: the friction path is exercised
    assert res["same"], f"first differing step: {res['first_diff']}"


def test_refusals_go_through_python_with_their_message(fmu):
    """A value outside its declaration (nan) and an input the physics refuses (mu_d0 >
    mu_s0): the native path declines, do_step says why, with the same status and the
    instance unchanged; a step at another time is refused by the layer before either
    path (fmi2Error, the time unchanged); the run goes on natively after one Python step."""
    res = run_py(prelude(fmu) + '''
out = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    t = stepped(s, 0.0, 20)
    before = outputs(s)
    log = []
    for bad in ({"v_proximal": float("nan")}, {"vessel.mu_d0": 0.9, "vessel.mu_s0": 0.5}):
        s.log.clear()
        s.set(bad)
        st = s.step(t, 1e-3)
        log.append([st, [m for lv, m in s.log if lv >= 3], outputs(s) == before])
        s.set({"v_proximal": 1e-3, "vessel.mu_d0": START["vessel.mu_d0"], "vessel.mu_s0": START["vessel.mu_s0"]})
    s.log.clear()
    st = s.step(t + 0.5e-3, 1e-3)          # off the FMU's time: refused, still at t
    log.append([st, [m for lv, m in s.log if lv >= 3]])
    calls0 = CALLS.get(name, 0)
    rows = []
    for _ in range(20):
        assert s.step(t, 1e-3) == 0
        t += 1e-3
        rows.append(outputs(s))
    out[name] = {"log": log, "rows": rows, "calls_after": CALLS.get(name, 0) - calls0}
    s.fmu.terminate()
emit(out)
''')
    nat, py = res["native"], res["python"]
    for (st, msgs, unchanged), (st_p, msgs_p, _) in zip(nat["log"][:2], py["log"][:2]):
        assert st == st_p == 2 and unchanged      # fmi2Discard, outputs as before
        assert msgs == msgs_p and msgs            # the same error, said once
    assert "v_proximal" in nat["log"][0][1][0] and "vessel.mu_d0" in nat["log"][1][1][0]
    assert nat["log"][2][0] == 3 and nat["log"][2][1] == py["log"][2][1] != []
    assert "currentCommunicationPoint must be the FMU's time" in nat["log"][2][1][0]
    assert nat["rows"] == py["rows"]
    # the values set back after the refusals reach the model by one Python step (the
    # refused off-time step changed nothing), then native again
    assert nat["calls_after"] == 1 and py["calls_after"] == 20


def test_fmu_state_and_serialization_see_the_native_steps(fmu):
    """getFMUstate after native steps holds their time and state: restoring it and
    stepping again repeats the run bit for bit; its bytes continue identically in a new
    instance; fmi2LastSuccessfulTime is the native steps' end."""
    res = run_py(prelude(fmu) + '''
from fmpy.fmi2 import fmi2LastSuccessfulTime

def run(s, t, steps):
    """steps native-eligible steps from t: (the time after, the outputs after each)"""
    rows = []
    for _ in range(steps):
        s.set({"v_proximal": 1e-3 + 1e-4 * math.sin(100 * t)})
        assert s.step(t, 1e-3) == 0
        t += 1e-3
        rows.append(outputs(s))
    return t, rows

s = instance("native", True)
t0, _ = run(s, 0.0, 60)
last = s.fmu.getRealStatus(fmi2LastSuccessfulTime)
state = s.fmu.getFMUstate()
blob = s.fmu.serializeFMUstate(state)
_, first = run(s, t0, 40)
s.fmu.setFMUstate(state)
_, again = run(s, t0, 40)
fresh = instance("fresh", True)
fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(blob))
_, other = run(fresh, t0, 40)
emit({"last": last, "t0": t0, "again": again == first, "other": other == first, "calls": CALLS})
''')
    assert res["last"] == res["t0"]
    assert res["again"] and res["other"]
    # native: its first step and the first after setFMUstate; fresh: the first after its state was set
    assert res["calls"] == {"native": 2, "fresh": 1}
