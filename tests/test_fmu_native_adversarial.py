"""Call sequences around the native step (fmu_src/binary/README.md) that the plain runs of
test_fmu_native.py do not take: each must give what every step through Python gives
(CATHETER_FMU_NATIVE=0), status, messages and outputs bit for bit. One child process
per test, both instances in it (test_fmu_native.prelude)."""
import pytest

from fmu_util import run_py
from test_fmu_native import prelude

pytestmark = pytest.mark.fmu


def test_values_set_after_native_steps_reach_the_python_path(fmu):
    """After native steps, inputs set and then handed to Python: (a) inputs the kernel
    declines (mu_d0 > mu_s0) must be refused by do_step with its message, not stepped
    with the old ones; (b) an input set before getFMUstate must drive the next steps;
    (c) after setFMUstate, the restored input must (the one set just before equals it).
    (All were lost: native_done took the Python side's input cache from the Real buffer,
    which already held the new values, so do_step saw no change.)"""
    res = run_py(prelude(fmu) + '''
out = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    t = stepped(s, 0.0, 5)
    s.log.clear()
    s.set({"vessel.mu_d0": 0.9, "vessel.mu_s0": 0.5})
    refusal = [s.step(t, 1e-3), [m for lv, m in s.log if lv >= 3]]
    s.set({"vessel.mu_d0": START["vessel.mu_d0"], "vessel.mu_s0": START["vessel.mu_s0"]})
    t = stepped(s, t, 5)
    s.set({"v_proximal": 3e-3})
    s.fmu.getFMUstate()
    rows = []
    for _ in range(5):
        assert s.step(t, 1e-3) == 0
        t += 1e-3
        rows.append(outputs(s))
    # (c) a state restored after native steps at another input, the input set back first
    saved, t0 = s.fmu.getFMUstate(), t
    s.set({"v_proximal": 1e-3})
    t = stepped(s, t, 3)
    s.set({"v_proximal": 3e-3})
    s.fmu.setFMUstate(saved)
    t = t0
    for _ in range(3):
        assert s.step(t, 1e-3) == 0
        t += 1e-3
        rows.append(outputs(s))
    out[name] = {"refusal": refusal, "rows": rows}
    s.fmu.terminate()
emit({**out, "calls": CALLS})
''')
    nat, py = res["native"], res["python"]
    assert py["refusal"][0] == 2 and "vessel.mu_d0" in py["refusal"][1][0]
    assert nat["refusal"] == py["refusal"]
    assert nat["rows"] == py["rows"]
    assert res["calls"]["native"] < res["calls"]["python"]   # native steps did run


def test_a_host_off_the_fmu_time_is_refused_at_every_step(fmu):
    """A host half a step off the FMU's time, and staying off: every step is fmi2Error
    with the layer's message, on the native and the Python path alike (the Python path
    stepped from the FMU's time with a warning, the native one at the host's time);
    fmi2LastSuccessfulTime and the outputs stay the FMU's."""
    res = run_py(prelude(fmu) + '''
from fmpy.fmi2 import fmi2LastSuccessfulTime
out = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    t = stepped(s, 0.0, 3)
    t += 0.5e-3
    rows = []
    for _ in range(3):
        s.log.clear()
        st = s.step(t, 1e-3)
        t += 1e-3
        rows.append([st, [m for lv, m in s.log if lv >= 3], s.fmu.getRealStatus(fmi2LastSuccessfulTime),
                     outputs(s)])
    out[name] = rows
    s.fmu.terminate()
emit(out)
''')
    nat, py = res["native"], res["python"]
    assert all(r[0] == 3 and len(r[1]) == 1 and "must be the FMU's time" in r[1][0] for r in py)
    assert [r[2] for r in py] == pytest.approx([3e-3] * 3, abs=1e-15)
    assert nat == py


def test_an_input_map_naming_one_input_twice_is_refused(fmu):
    """input_index (_fmi_native) giving two value references one input slot, and none to
    another, with the count right: the layer must refuse the native step (a warning, every
    step through Python), not feed the unnamed slot from value reference 0."""
    res = run_py(prelude(fmu) + '''
import numpy as np
out = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    cls = next(m.CatheterVessel for k, m in list(sys.modules.items())
               if k.startswith("catheter_vessel_fmu_"))
    if not hasattr(cls, "_real_native"):
        cls._real_native = cls._fmi_native
        def twice(self):
            d = self._real_native()
            idx = d["input_index"]
            idx[int(np.flatnonzero(idx == 1)[0])] = 0    # vessel.K_v's slot given to v_proximal's
            return d
        cls._fmi_native = twice
    t, rows = 0.0, []
    s.log.clear()
    for k in range(4):
        s.set({"vessel.K_v": 2e4 * (1 + k), "v_proximal": 2e-3})
        assert s.step(t, 1e-3) == 0
        t += 1e-3
        rows.append(outputs(s))
    out[name] = {"rows": rows, "warn": [m for lv, m in s.log if lv == 1]}
    s.fmu.terminate()
emit({**out, "calls": CALLS})
''')
    nat, py = res["native"], res["python"]
    assert any("input_index must name each input once" in m for m in nat["warn"])
    assert res["calls"] == {"native": 4, "python": 4}
    assert nat["rows"] == py["rows"]
