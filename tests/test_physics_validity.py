"""The model guards its own validity (issue 22 item 4, docs/model.md §4.6): a step whose
result the contact law cannot represent (a penetration beyond contact.PENETRATION_MAX
of R_c into a wall, a non-finite value) is refused with a ValidityError (a SolverError:
the state rolled back, as a failed step) naming the cause and the variables to change,
never returned as a successful step. Each of the issue's cases either stays physically
valid or ends in that refusal, on the kernel and on the numpy reference alike (the same
step refused with the same message); the kernel's C entry declines it (returns 1, nothing
changed) for the Python path to give the message."""
import ctypes
import math
from dataclasses import replace

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import contact, model as M, stepper
from catheter_physics.kernel import compiled, implicit as k

CFN = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_void_p, ctypes.c_double, ctypes.c_int64)
DT = 1e-3
CASES = {   # the issue's: (params, inputs, seconds)
    "defaults for 10 s": (cp.Params(), cp.Inputs(), 10.0),
    "v_proximal 1 m/s": (cp.Params(), cp.Inputs(v_proximal=1.0), 0.05),
    "v_proximal 100 m/s": (cp.Params(), cp.Inputs(v_proximal=100.0), 0.01),
    "the perpendicular wall: alpha 1.5707, x_bend 2 mm": (cp.Params(alpha=1.5707), cp.Inputs(), 1.0),
    "fillet 1 mm, alpha 1.5": (cp.Params(alpha=1.5, fillet_radius=1e-3), cp.Inputs(), 1.0),
    "line contact, alpha 1.5": (cp.Params(alpha=1.5, contact_model=2), cp.Inputs(), 1.0),
    "R_v = R_c = 1 um": (cp.Params(R_v=1e-6, R_c=1e-6), cp.Inputs(), 0.1),
}


def run(params, u, seconds):
    """Step the kernel's stepper until `seconds` or the first refused step: (model,
    stepper, the last good state, the refusal or None); every step returned is physically
    valid, a refused one changes nothing."""
    m = cp.build_model(params)
    st = compiled.Compiled(m)
    st.set_inputs(u)
    good = cp.initial_state(m)
    st.load(good)
    for _ in range(int(round(seconds / DT))):
        out = st.out.copy()
        try:
            st.step(DT)
        except cp.SolverError as e:
            assert _same(st.state(), good)
            assert np.array_equal(st.out, out, equal_nan=True)
            return m, st, good, e
        good = st.state()
        o = st.outputs_dict()
        assert all(np.all(np.isfinite(v)) for v in o.values())
        assert o["contact.max_penetration"] <= contact.PENETRATION_MAX * params.R_c or u.K_v == 0
    return m, st, good, None


def _same(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)


@pytest.mark.parametrize("name", list(CASES))
def test_issue_cases_stay_valid_or_are_refused(name):
    params, u, seconds = CASES[name]
    m, st, good, err = run(params, u, seconds)
    assert isinstance(err, cp.ValidityError), f"{name}: {err!r}"
    msg = str(err)
    assert f"from t = {good.t:.6g} s" in msg
    assert "exceeds 50% of catheter.R_c" in msg and "lower v_proximal or raise vessel.K_v" in msg
    # the numpy reference refuses the same step, with the same message, keeping its state
    ref = M.Reference(m)
    ref.set_inputs(u)
    ref.load(good)
    with pytest.raises(cp.ValidityError) as e:
        ref.step(DT)
    assert str(e.value) == msg
    assert ref.state() is good
    # the C entry declines it, everything as it was (the Python path then gives the message)
    st.load(good)
    st.update_outputs()
    d = st.native()
    before = st.st.copy(), st.out.copy()
    assert CFN(d["fn"])(d["context"].ctypes.data, DT, 0) == 1
    assert np.array_equal(st.st, before[0]) and np.array_equal(st.out, before[1])


def test_the_deepest_paper_penetration_is_far_from_the_limit():
    """The limit leaves the paper's scenarios (0.114 mm at 25 deg, R_c = 0.5 mm) a factor
    of two, and a catheter pressed well into a wall, still valid, is not refused."""
    assert 0.114e-3 < 0.5 * contact.PENETRATION_MAX * 5e-4
    params = cp.Params(alpha=math.radians(25))
    _, st, good, err = run(params, cp.Inputs(K_v=0.05 * cp.N_PER_MM15), 0.4)
    assert err is None
    assert st.outputs_dict()["contact.max_penetration"] > 0.114e-3


def test_no_wall_is_free_space():
    """K_v = 0: no wall, so any penetration is free space, not refused."""
    _, st, good, err = run(cp.Params(alpha=0.21), cp.Inputs(K_v=0.0, v_proximal=0.01), 0.3)
    assert err is None
    assert st.outputs_dict()["contact.max_penetration"] > contact.PENETRATION_MAX * 5e-4


def test_a_non_finite_state_is_refused_by_both_checks_alike():
    """The kernel's _invalid and stepper.check_valid read a state in the same order and
    name the same first non-finite value."""
    params = cp.Params(n_links=4)
    m = cp.build_model(params)
    st = compiled.Compiled(m)
    s = cp.initial_state(m)
    for field, i in (("x_b", None), ("q", 2), ("lam", 0), ("g", 3)):
        bad = replace(s, **{field: math.inf} if i is None else {field: np.where(np.arange(4) == i, math.nan, 0.0)})
        st.load(bad)
        st.update_outputs()
        cause = k._invalid(st.par, st.st, st.wk)
        assert cause == stepper.INVALID_STATE
        index, value = int(st.wk[k.W_ERR + 2, 0]), st.wk[k.W_ERR + 3, 0]
        kern = str(stepper.invalid_step(cause, index, value, params, 0.0))
        with pytest.raises(cp.ValidityError) as e:
            stepper.check_valid(params, cp.Inputs(), 0.0, bad, np.zeros(4), np.zeros(4))
        assert str(e.value) == kern
        assert (f"{field}[{i + 1}]" if i is not None else field) in kern and "non-finite" in kern
    with pytest.raises(cp.ValidityError, match=r"non-finite normal force .* at contact 2"):
        stepper.check_valid(params, cp.Inputs(), 0.0, s, np.array([0.0, math.inf, 0, 0]), np.zeros(4))
