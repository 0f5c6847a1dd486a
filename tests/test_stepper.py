"""The stepper (catheter_physics/stepper.py): the compiled kernel's and the numpy
reference's give the same flat outputs, laid out as model.outputs; a step that fails
or inputs that are refused change nothing; a saved State owns its arrays."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import kernel
from catheter_physics.kernel import compiled
from catheter_physics.model import Reference

VALUES = {"vessel.alpha": math.radians(12.0), "vessel.x_bend": 2e-3, "vessel.K_v": 32 * cp.N_PER_MM15}


def paper():
    p, u = cp.apply(cp.Params(n_links=20), cp.Inputs(), VALUES)
    return cp.build_model(p), u


def compiled_stepper(model):
    st = kernel.compiled_for(model)
    if st is None:
        pytest.skip(f"the kernel does not run here ({kernel.REASON})")
    return st


def test_both_steppers_give_model_outputs_in_the_flat_layout():
    model, u = paper()
    ref, fast = Reference(model), compiled_stepper(model)
    for st in (ref, fast):
        st.set_inputs(u)
    for _ in range(40):
        ref.step(1e-3)
        fast.step(1e-3)
    # the reference's flat array is model.outputs of its state, bitwise, name by name
    want = cp.outputs(model, ref.state(), u)
    got = ref.outputs_dict()
    assert got.keys() == want.keys()
    for name, i, size in cp.output_layout(20):
        a = ref.out[i] if size is None else ref.out[i:i + size]
        assert np.array_equal(a, want[name]) and np.array_equal(got[name], want[name]), name
        if name in cp.stepper.INTEGER_OUTPUTS:
            assert type(got[name]) is int
    assert want["contact.count"] > 0 and want["contact.F_n"] > 0
    # the kernel: the same to 1e-12 of each output's magnitude (tests/test_kernel_step.py)
    for name, i, size in cp.output_layout(20):
        a = ref.out[i:i + (size or 1)]
        b = fast.out[i:i + (size or 1)]
        assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1e-300), name


def test_failed_kernel_step_changes_nothing():
    model, u = paper()
    st = compiled_stepper(model)
    st.set_inputs(u)
    for _ in range(10):
        st.step(1e-3)
    before, out = st.state(), st.out.copy()
    # a NaN damping in the kernel's parameters: every Newton evaluation is NaN, the step
    # fails after SPLIT_MAX halvings (one failing after sub-steps that were solved, st
    # partly advanced: tests/test_kernel_native.py)
    damping = st.par[compiled.k.P_DAMP]
    st.par[compiled.k.P_DAMP] = np.nan
    with pytest.raises(cp.SolverError):
        st.step(1e-3)
    st.par[compiled.k.P_DAMP] = damping
    assert np.array_equal(st.out, out)
    after = st.state()
    for f in ("t", "x_b", "q", "qd", "mode", "u_t", "lam", "g", "F_x", "jammed"):
        assert np.array_equal(getattr(after, f), getattr(before, f)), f
    # and it steps on as if nothing happened: as a fresh stepper from the saved state
    other = compiled_stepper(model)
    other.set_inputs(u)
    other.load(before)
    st.step(1e-3)
    other.step(1e-3)
    assert np.array_equal(st.out, other.out)


def test_refused_inputs_and_step_size_change_nothing():
    model, u = paper()
    for st in (Reference(model), compiled_stepper(model)):
        st.set_inputs(u)
        st.step(1e-3)
        for bad in (u.replace(K_v=-1.0), u.replace(mu_d0=0.5), u.replace(v_proximal=math.nan)):
            with pytest.raises(cp.ModelError):
                st.set_inputs(bad)
            assert st.inputs is u
        for h in (0.0, -1e-3, math.inf, math.nan):
            with pytest.raises(cp.ModelError):
                st.step(h)
        assert st.out[0] == pytest.approx(1e-3)    # time: one step, the refused ones none
        x_b = st.state().x_b
        st.step(1e-3)
        assert st.state().x_b == pytest.approx(x_b + u.v_proximal * 1e-3, rel=1e-12)


def test_saved_state_owns_its_arrays_and_step_recognises_its_own():
    model, u = paper()
    st = compiled_stepper(model)
    st.set_inputs(u)
    for _ in range(20):
        st.step(1e-3)
    saved = st.state()
    q = saved.q.copy()
    for _ in range(5):
        st.step(1e-3)
    assert np.array_equal(saved.q, q) and not np.array_equal(st.state().q, q)
    # model.step from a state and from the state it returned: the same as one stepper
    s = saved
    for _ in range(5):
        s, out = cp.step(model, s, u, 1e-3)
    assert np.array_equal(out["joint.q"], st.outputs_dict()["joint.q"])
