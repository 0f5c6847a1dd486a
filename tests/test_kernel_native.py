"""The kernel's step called from C (kernel/implicit.native_step, through
Compiled.native()), called here as the FMU's binary layer calls it: through its C-ABI
address (ctypes). It steps exactly as Compiled.step (bit for bit, inputs changed through
its u too); what it does not take (refused inputs or step size, a failed step, the first
point past the vessel's end, which the face warns about) returns 1 with the state, the
parameters and the outputs as they were; native_done makes the Python side consistent
again. The fused step's outputs (from the last Newton evaluation's rows) are those of
the final state evaluated afresh, to round-off. A fresh process with the FMU's shipped
cache gets the address without compiling."""
import ctypes
import dataclasses
import itertools
import json
import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

import catheter_physics as cp
from test_kernel_step import fuzz_sequence
from catheter_physics.kernel import compiled, implicit as k

ROOT = Path(__file__).resolve().parents[1]
N = cp.N_PER_MM15
CFN = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_void_p, ctypes.c_double, ctypes.c_int64)


def paper(n=20):
    """The paper scenario (Table 1 catheter, ET set, alpha = 12 deg)."""
    vals = {**cp.read_ssv(ROOT / "models/parameters/catheter_table1.ssv"),
            **cp.read_ssv(ROOT / "models/parameters/ET.ssv"), "vessel.alpha": math.radians(12.0)}
    return cp.apply(cp.Params(n_links=n), cp.Inputs(), vals)


def pair(params, u, warm=30, dt=1e-3):
    """Two steppers of one model in the same state (`warm` steps in, contacts made)."""
    model = cp.build_model(params)
    a, b = compiled.Compiled(model), compiled.Compiled(model)
    a.set_inputs(u)
    a.update_outputs()
    for _ in range(warm):
        a.step(dt)
    b.set_inputs(u)
    b.load(a.state())
    b.update_outputs()
    assert np.array_equal(a.out, b.out)
    return a, b


def native(st):
    """st's C entry as a Python callable: (dt, inputs_changed) -> return code; and its u."""
    d = st.native()
    fn, ctx = CFN(d["fn"]), d["context"]
    return (lambda dt, changed=0: fn(ctx.ctypes.data, dt, changed)), d["inputs"]


def snapshot(st):
    return st.st.copy(), st.out.copy(), st.par.copy()


def assert_unchanged(st, snap):
    for now, then in zip((st.st, st.out, st.par), snap):
        assert np.array_equal(now, then, equal_nan=True)


def as_u(u: cp.Inputs):
    return np.array([getattr(u, f.name) for f in dataclasses.fields(cp.Inputs)])


CASES = {   # (params, [(inputs, dt)] per step): point and line contact, both laws, sub-steps
    "paper": (paper()[0], [(paper()[1], 1e-3)] * 150),
    "coulomb": (cp.Params(alpha=0.21, friction_law="coulomb"), [(cp.Inputs(K_v=32 * N), 1e-3)] * 150),
    "line contact, polyline kinks": (
        cp.Params(n_links=20, geometry="polyline", R_v=6e-4, contact_model=2,
                  polyline=((0.0, 0.0), (1.6e-3, 0.0), (2.6e-3, 3e-4), (4e-3, 2e-4))),
        [(cp.Inputs(K_v=32 * N, v_proximal=3e-3), 1e-3)] * 150),
    "tapered, line contact, coulomb": (
        cp.Params(alpha=0.21, R_v=6e-4, contact_model=2, friction_law="coulomb",
                  radius_table=((0.0, 6.0e-4), (1.5e-3, 5.3e-4), (3.5e-3, 6.4e-4))),
        [(cp.Inputs(K_v=32 * N, v_proximal=3e-3, mu_s_slope=0.2), 1e-3)] * 150),
    "10 sub-steps per step": (cp.Params(alpha=0.3, max_substep=2e-3), [(cp.Inputs(K_v=1e6, v_proximal=3e-3), 2e-2)] * 15),
    "random inputs and steps, mode settling": fuzz_sequence(0),
    "line contact, past the vessel's end": (   # the points' arclengths (vessel.beyond_end)
        cp.Params(n_links=20, geometry="polyline", R_v=6e-4, contact_model=2,
                  polyline=((0.0, 0.0), (1.6e-3, 0.0), (2.3e-3, 3e-4))),
        [(cp.Inputs(K_v=32 * N, v_proximal=3e-3), 1e-3)] * 150),
}


@pytest.mark.parametrize("name", list(CASES))
def test_native_steps_are_compiled_steps_and_outputs_are_the_final_states(name):
    params, seq = CASES[name]
    a, b = pair(params, seq[0][0], dt=seq[0][1])
    step, ub = native(b)
    contact = jammed = 0
    for i, (u, dt) in enumerate(seq):
        changed = u is not a.inputs
        a.set_inputs(u)
        ub[:] = as_u(u)
        was = a.out[k.O_BEYOND]
        a.step(dt)
        if was == 0 and a.out[k.O_BEYOND] > 0:     # left to Python (the face warns)
            assert step(dt, int(changed)) == 1, i
            b.native_done()
            b.set_inputs(u)
            b.step(dt)
        else:
            assert step(dt, int(changed)) == 0, i
        assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out), i
        # the outputs from the last Newton evaluation = the wall evaluated at the final state
        fused = a.out.copy()
        a.update_outputs()
        scale = np.maximum(np.abs(a.out), 1e-300)
        assert np.all(np.abs(fused - a.out) <= 1e-12 * scale), (i, np.flatnonzero(fused != a.out))
        for j in (k.O_COUNT, k.O_JAM, k.O_BEYOND):
            assert fused[j] == a.out[j]
        contact += a.out[k.O_COUNT] > 0
        jammed += a.out[k.O_JAM] > 0
    assert contact > len(seq) // 2     # the wall is touched: the rows are exercised
    assert jammed or "settling" not in name
    assert a.out[k.O_BEYOND] > 0 or "past" not in name


def test_changed_inputs_through_u_are_set_inputs_then_step():
    params, u = paper()
    a, b = pair(params, u)
    step, ub = native(b)
    for i, new in enumerate((u.replace(v_proximal=-2e-3, mu_s0=0.2), u.replace(K_v=4 * u.K_v, mu_s_slope=0.3),
                             u.replace(mu_d0=0.0, mu_d_slope=0.1, v_proximal=3e-3))):
        a.set_inputs(new)
        ub[:] = as_u(new)
        for j in range(20):
            a.step(1e-3)
            assert step(1e-3, 1 if j == 0 else 0) == 0
            assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out) and np.array_equal(a.par, b.par), (i, j)


def test_refused_inputs_and_step_sizes_change_nothing():
    params, u = paper()
    _, b = pair(params, u)
    step, ub = native(b)
    snap = snapshot(b)
    bad = [u.replace(mu_d0=0.1, mu_s0=0.09), u.replace(K_v=-1.0), u.replace(mu_s0=-0.1, mu_d0=-0.2),
           u.replace(mu_d0=-1e-9)]
    bad += [u.replace(**{f.name: x}) for f in dataclasses.fields(cp.Inputs) for x in (math.nan, math.inf, -math.inf)]
    for v in bad:
        with pytest.raises(cp.ModelError):
            cp.check_inputs(v)
        ub[:] = as_u(v)
        assert step(1e-3, 1) == 1, v
        assert_unchanged(b, snap)
    ub[:] = as_u(u)
    for dt in (0.0, -1e-3, math.nan, math.inf):
        assert step(dt, 1) == 1 and step(dt, 0) == 1
        assert_unchanged(b, snap)


def test_the_native_check_never_accepts_what_check_inputs_refuses():
    """Every combination of bad and good K_v, mu_s0, mu_d0: the native step is taken
    exactly where set_inputs accepts them and Compiled.step succeeds."""
    params, u = paper()
    a, b = pair(params, u, warm=5)
    step, ub = native(b)
    snap_a, snap_b = snapshot(a), snapshot(b)
    values = (math.nan, -math.inf, -0.1, 0.0, 0.05, 0.1, 1e6)
    accepted = 0
    for kv, ms, md in itertools.product(values, repeat=3):
        v = u.replace(K_v=kv, mu_s0=ms, mu_d0=md)
        ub[:] = as_u(v)
        taken = step(1e-3, 1) == 0
        try:
            a.set_inputs(v)
            a.step(1e-3)
            python = True
        except (cp.ModelError, cp.SolverError):
            python = False
        assert taken == python, v
        if taken:
            assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out) and np.array_equal(a.par, b.par)
        accepted += taken
        for st, snap in ((a, snap_a), (b, snap_b)):
            for arr, saved in zip((st.st, st.out, st.par), snap):
                arr[:] = saved
        a.inputs = None
    assert accepted > 10


def failing_half_way():
    """Two steppers in one state where a 1 ms step succeeds and a 5 ms one (five 1 ms
    sub-steps) fails after its first sub-step: the wall's radius is NaN from just past
    where the tip gets in 1 ms (a radius table written into the kernel's geometry), so
    a later sub-step fails at every halving with st partly advanced."""
    params = cp.Params(alpha=0.21, R_v=6e-4, radius_table=((0.0, 6e-4), (1.0, 6e-4), (2.0, 6e-4)))
    a, b = pair(params, cp.Inputs(K_v=32 * N, v_proximal=2e-3))
    probe = compiled.Compiled(a_model := cp.build_model(params))
    probe.set_inputs(a.inputs)
    probe.load(a.state())
    probe.update_outputs()
    s_tip = probe.wk[k.W_S, -1]
    probe.step(1e-3)
    probe.update_outputs()
    ds = probe.wk[k.W_S, -1] - s_tip
    assert ds > 0
    geo = a.geo
    o = 6 + k.SEG_W * int(geo[0]) + 7 * int(geo[1])    # the radius table (compiled.pack_geometry)
    m = int(geo[2])
    for st in (a, b, probe):
        g = st.geo
        g[o + 1], g[o + 2], g[o + m + 2] = s_tip + 1.5 * ds, s_tip + 1.5 * ds + 1e-3, math.nan
    probe.load(a.state())
    probe.step(1e-3)                               # the first sub-step alone is solved
    assert a_model.p.max_substep == 1e-3
    return a, b


def test_a_failed_step_returns_1_with_everything_as_it_was():
    a, b = failing_half_way()
    step, ub = native(b)
    before_a = snapshot(a)
    with pytest.raises(cp.SolverError, match="did not converge"):
        a.step(5e-3)
    assert a.wk[k.W_ERR + 1, 0] > before_a[0][k.S_T]   # the failed sub-step's start: st had moved on
    assert_unchanged(a, before_a)
    snap = snapshot(b)
    assert step(5e-3, 0) == 1
    assert_unchanged(b, snap)
    ub[:] = as_u(a.inputs.replace(mu_s0=0.1, v_proximal=2.5e-3))    # accepted inputs, then the failure
    assert step(5e-3, 1) == 1
    assert_unchanged(b, snap)
    a.step(1e-3)                                   # both step on from where they were
    assert step(1e-3, 0) == 0
    assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out)


def test_the_first_point_past_the_vessel_end_is_left_to_python():
    """A polyline ending 0.05 mm ahead of the tip (tests/test_fmi_face.py): the step where
    vessel.beyond_end first turns > 0 is not taken natively; the next ones are."""
    params = cp.Params(n_links=20, geometry="polyline", polyline=((0.0, 0.0), (2.05e-3, 0.0)))
    a, b = pair(params, cp.Inputs(), warm=0)
    step, _ = native(b)
    for i in range(200):
        snap = snapshot(b)
        was = a.out[k.O_BEYOND]
        a.step(1e-3)
        if a.out[k.O_BEYOND] > 0 and was == 0:
            assert step(1e-3) == 1, i
            assert_unchanged(b, snap)
            b.native_done()
            b.step(1e-3)                      # the Python path takes it (and the face warns)
            assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out)
            break
        assert step(1e-3) == 0, i
        assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out)
    else:
        pytest.fail("no point passed the end")
    for _ in range(5):
        a.step(1e-3)
        assert step(1e-3) == 0
        assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out) and b.out[k.O_BEYOND] > 0


def test_native_done_makes_state_and_inputs_those_of_the_buffers():
    params, u = paper()
    a, b = pair(params, u)
    step, ub = native(b)
    stale = b.state()
    new = u.replace(v_proximal=2e-3, mu_s_slope=0.1)
    a.set_inputs(new)
    ub[:] = as_u(new)
    for j in range(10):
        a.step(1e-3)
        assert step(1e-3, 1 if j == 0 else 0) == 0
    b.native_done()
    assert b.inputs == new
    s, r = b.state(), a.state()
    assert s is not stale
    for f in dataclasses.fields(cp.State):
        assert np.array_equal(getattr(s, f.name), getattr(r, f.name)), f.name
    assert b.outputs_dict()["tip.y"] == a.outputs_dict()["tip.y"]
    b.set_inputs(b.inputs)                    # the same object: nothing to do
    a.step(1e-3)
    b.step(1e-3)                              # and Python's path steps on from the live state
    assert np.array_equal(a.st, b.st) and np.array_equal(a.out, b.out)
    assert b.native() is b.native() and b.native()["outputs"] is b.out


CHILD = textwrap.dedent("""
    import ctypes, json, math, sys
    from pathlib import Path
    res = Path(sys.argv[1])
    sys.path.insert(0, str(res))
    import importlib
    pkg = next(res.glob("catheter_physics_*")).name
    cp = importlib.import_module(pkg)
    cache = importlib.import_module(pkg + ".kernel.cache")
    compiled = importlib.import_module(pkg + ".kernel.compiled")
    rep = cache.load(next(res.glob("numba_cache_*")))
    vals = {**cp.read_ssv(Path(sys.argv[2]) / "catheter_table1.ssv"), **cp.read_ssv(Path(sys.argv[2]) / "ET.ssv"),
            "vessel.alpha": math.radians(12.0)}
    p, u = cp.apply(cp.Params(n_links=20), cp.Inputs(), vals)
    m = cp.build_model(p)
    a, b = compiled.Compiled(m), compiled.Compiled(m)
    a.set_inputs(u); b.set_inputs(u)
    d = b.native()
    fn = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_void_p, ctypes.c_double, ctypes.c_int64)(d["fn"])
    codes, same = [], True
    for _ in range(60):
        a.step(1e-3)
        codes.append(fn(d["context"].ctypes.data, 1e-3, 0))
        same &= bool((a.st == b.st).all() and (a.out == b.out).all())
    print(json.dumps(dict(misses=rep["misses"], hits=rep["hits"], codes=sorted(set(codes)), same=same,
                          count=float(b.out[8]))))
""")


def test_a_fresh_process_gets_the_address_from_the_shipped_cache(fmu, tmp_path):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path)
    r = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "resources"), str(ROOT / "models/parameters")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout.strip().splitlines()[-1])
    assert d["misses"] == [] and "native_step" in d["hits"] and "step" in d["hits"], d
    assert d["codes"] == [0] and d["same"] and d["count"] > 0, d
