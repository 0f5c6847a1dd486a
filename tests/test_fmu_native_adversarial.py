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
    with the old ones; (b) an input set before getFMUstate must drive the next steps.
    (Both were lost: native_done took the Python side's input cache from the Real buffer,
    which already held the new values, so do_step saw no change.)"""
    res = run_py(prelude(fmu) + '''
out = {}
for name, native in (("native", True), ("python", False)):
    s = instance(name, native)
    t = 0.0
    for _ in range(5):
        assert s.step(t, 1e-3) == 0
        t += 1e-3
    s.log.clear()
    s.set({"vessel.mu_d0": 0.9, "vessel.mu_s0": 0.5})
    refusal = [s.step(t, 1e-3), [m for lv, m in s.log if lv >= 3]]
    s.set({"vessel.mu_d0": START["vessel.mu_d0"], "vessel.mu_s0": START["vessel.mu_s0"]})
    for _ in range(5):
        assert s.step(t, 1e-3) == 0
        t += 1e-3
    s.set({"v_proximal": 3e-3})
    s.fmu.getFMUstate()
    rows = []
    for _ in range(5):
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
