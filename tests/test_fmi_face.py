"""The FMI face in-process (no FMU binary loaded: fast, no exit-abort risk): the
variable table of docs/model.md §7, error handling of bad input, FMU state, serialization."""
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
import catheter_vessel_fmu as cvf  # noqa: E402
import catheter_physics as cp  # noqa: E402
import fmi_build  # noqa: E402  (build time: not in the FMU)
import fmi_state  # noqa: E402

FmiFace = cvf.FmiFace
face = cvf._face
Fmi2Status = face.Fmi2Status

# docs/model.md §7: name -> (causality, variability, unit or None for Integer)
INTERFACE = {
    "v_proximal": ("input", "continuous", "m/s"),
    "vessel.K_v": ("input", "continuous", "N/m1.5"),
    "vessel.mu_s0": ("input", "continuous", "1"),
    "vessel.mu_d0": ("input", "continuous", "1"),
    "vessel.mu_s_slope": ("input", "continuous", "1/rad"),
    "vessel.mu_d_slope": ("input", "continuous", "1/rad"),
    "vessel.R_v": ("parameter", "fixed", "m"),
    "vessel.alpha": ("parameter", "fixed", "rad"),
    "vessel.x_bend": ("parameter", "fixed", "m"),
    "catheter.K_c": ("parameter", "fixed", "N.m/rad"),
    "catheter.R_c": ("parameter", "fixed", "m"),
    "catheter.link_length": ("parameter", "fixed", "m"),
    "catheter.density": ("parameter", "fixed", "kg/m3"),
    "catheter.damping": ("parameter", "fixed", "N.m.s/rad"),
    "catheter.n_links": ("local", "constant", None),
    "friction.law": ("parameter", "fixed", None),
    "friction.k_t": ("parameter", "fixed", "N/m"),
    "tip.x": ("output", "continuous", "m"),
    "tip.y": ("output", "continuous", "m"),
    "tip.angle": ("output", "continuous", "rad"),
    "proximal.x": ("output", "continuous", "m"),
    "proximal.F_x": ("output", "continuous", "N"),
    "contact.F_n": ("output", "continuous", "N"),
    "contact.F_t": ("output", "continuous", "N"),
    "contact.count": ("output", "discrete", None),
    "contact.max_penetration": ("output", "continuous", "m"),
}
INTERFACE_ARRAYS = {"joint.q": "rad", "contact.f_n": "N", "contact.f_t": "N"}


def make(tmp_path, n=20, start=None, init=True):
    res = tmp_path / f"res{n}"
    res.mkdir(exist_ok=True)
    (res / "catheter_vessel_build.json").write_text(json.dumps({"n_links": n}))
    s = cvf.CatheterVessel(instance_name="t", resources=str(res))
    s.vr = {v.name: vr for vr, v in s.vars.items()}
    if init:
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        put(s, start or {})
        s.exit_initialization_mode()
    return s


def put(s, values):
    for name, x in values.items():
        if isinstance(x, int) and not isinstance(x, bool) and name in ("friction.law",):
            s.set_integer([s.vr[name]], [x])
        else:
            s.set_real([s.vr[name]], [float(x)])


def get(s, names):
    return {n: (s.get_integer if n in ("contact.count", "contact.jammed", "catheter.n_links",
                                      "friction.law") else s.get_real)([s.vr[n]])[0]
            for n in names}


def messages(s, min_status=Fmi2Status.error):
    return [m.msg for m in s.log_queue if m.status >= min_status]


def run(s, t0, steps, dt=1e-3):
    t = t0
    for _ in range(steps):
        assert s.do_step(t, dt), messages(s)
        t += dt
    return t


def test_table_has_the_documented_interface(tmp_path):
    s = make(tmp_path, n=7, init=False)
    rows = s._rows
    for name, (caus, var, unit) in INTERFACE.items():
        v = rows[name]
        assert (v.causality, v.variability) == (caus, var), name
        assert v.unit == unit, name
        assert v.description
    for base, unit in INTERFACE_ARRAYS.items():
        names = [n for n in rows if n.startswith(base + "[")]
        assert names == [f"{base}[{i}]" for i in range(1, 8)]
        assert all(rows[n].unit == unit and rows[n].causality == "output" for n in names)
    assert rows["catheter.n_links"].start == 7
    assert rows["vessel.x_bend"].start == pytest.approx(7 * 1e-4)
    # every Real has a unit of the unit table and a description; table rules hold
    face.check_table(list(rows.values()), s.units)


def test_check_table_rejects_bad_rows():
    units = face.UNITS
    with pytest.raises(ValueError, match="unit"):
        face.check_table([face.Var("x", "Real", "output", "continuous", "d",
                                   initial="calculated")], units)
    with pytest.raises(ValueError, match="initial"):
        face.check_table([face.Var("x", "Real", "input", "continuous", "d", "m", 1.0,
                                   initial="exact")], units)
    with pytest.raises(ValueError, match="continuous"):
        face.check_table([face.Var("x", "Integer", "output", "continuous", "d",
                                   initial="calculated")], units)


def test_initial_outputs_and_defaults(tmp_path):
    s = make(tmp_path)
    out = get(s, ["tip.x", "tip.y", "proximal.x", "joint.q[20]"])
    assert out == {"tip.x": pytest.approx(2e-3), "tip.y": 0.0, "proximal.x": 0.0,
                   "joint.q[20]": 0.0}


def test_outputs_equal_library_step_by_step(tmp_path):
    """The face only maps names: same numbers as catheter_physics, bitwise."""
    vals = {"vessel.K_v": 32 * cp.N_PER_MM15, "vessel.alpha": math.radians(12)}
    s = make(tmp_path, start=vals)
    params, inputs = cp.apply(cp.Params(n_links=20), cp.Inputs(),
                              {**vals, "vessel.x_bend": 2e-3})
    model = cp.build_model(params)
    st = cp.initial_state(model)
    t = 0.0
    for k in range(30):
        st, out = cp.step(model, st, inputs, 1e-3)
        assert s.do_step(t, 1e-3)
        t += 1e-3
    mine = get(s, ["tip.x", "tip.y", "proximal.F_x", "contact.F_n", "contact.F_t",
                   "contact.count", "joint.q[5]", "contact.f_n[20]", "contact.f_t[20]"])
    assert mine == {"tip.x": out["tip.x"], "tip.y": out["tip.y"],
                    "proximal.F_x": out["proximal.F_x"], "contact.F_n": out["contact.F_n"],
                    "contact.F_t": out["contact.F_t"], "contact.count": out["contact.count"],
                    "joint.q[5]": out["joint.q"][4], "contact.f_n[20]": out["contact.f_n"][19],
                    "contact.f_t[20]": out["contact.f_t"][19]}
    assert mine["contact.F_n"] > 0


# docs/model.md §7 bad input: (variable, value, set before init?)
BAD_INPUTS = [
    ("v_proximal", math.nan), ("v_proximal", math.inf), ("vessel.K_v", -1.0),
    ("vessel.K_v", math.nan), ("vessel.mu_s0", -0.01), ("vessel.mu_d0", -0.01),
    ("vessel.mu_d0", 0.5),  # > mu_s0
    ("vessel.mu_s_slope", math.inf),
]
BAD_PARAMS = [
    ("vessel.R_v", 4e-4), ("catheter.density", 0.0), ("catheter.density", -1.0),
    ("catheter.K_c", 0.0), ("catheter.link_length", 0.0), ("catheter.link_length", -1e-4),
    ("vessel.alpha", math.pi / 2), ("vessel.alpha", -2.0), ("vessel.alpha", math.nan),
    ("catheter.R_c", math.inf), ("friction.law", 3),
]


@pytest.mark.parametrize("name,value", BAD_INPUTS)
def test_bad_input_discards_names_it_and_rolls_back(tmp_path, name, value):
    s = make(tmp_path)
    t = run(s, 0.0, 3)
    saved = s._get_fmu_state()
    before = get(s, ["tip.x", "tip.y", "proximal.F_x"])
    put(s, {name: value})
    assert s.do_step(t, 1e-3) is False
    msg = messages(s)[-1]
    assert name in msg and repr(value) in msg, msg
    assert get(s, ["tip.x", "tip.y", "proximal.F_x"]) == before  # state unchanged
    assert s.time == pytest.approx(t)
    # rollback restores the inputs too; the instance goes on as if nothing happened
    s._set_fmu_state(saved)
    assert s.do_step(t, 1e-3), messages(s)
    ref = make(tmp_path)
    run(ref, 0.0, 4)
    assert get(s, ["tip.x", "proximal.F_x"]) == get(ref, ["tip.x", "proximal.F_x"])


@pytest.mark.parametrize("name,value", BAD_PARAMS)
def test_bad_parameter_refused_with_message(tmp_path, name, value):
    s = make(tmp_path, start={name: value})
    assert s.do_step(0.0, 1e-3) is False
    msgs = messages(s)
    assert msgs, "no error message"
    assert any(name in m and repr(value) in m for m in msgs), msgs
    assert s.do_step(0.0, 1e-3) is False  # stays refused, no exception


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size(tmp_path, h):
    s = make(tmp_path)
    assert s.do_step(0.0, h) is False
    assert "communicationStepSize" in messages(s)[-1] and repr(h) in messages(s)[-1]
    assert s.do_step(0.0, 1e-3)


def test_any_positive_step_size(tmp_path):
    s = make(tmp_path)
    t = 0.0
    for h in (1e-6, 1e-3, 2.5e-3, 0.05):
        assert s.do_step(t, h), messages(s)
        t += h
    assert get(s, ["proximal.x"])["proximal.x"] == pytest.approx(1e-3 * t, rel=1e-9)


def test_input_takes_effect_from_that_step(tmp_path):
    s = make(tmp_path)
    t = run(s, 0.0, 5)
    x0 = get(s, ["proximal.x"])["proximal.x"]
    put(s, {"v_proximal": 3e-3})
    assert s.do_step(t, 1e-3)
    assert get(s, ["proximal.x"])["proximal.x"] == pytest.approx(x0 + 3e-6, rel=1e-12)


def test_fixed_parameter_after_init_is_ignored_with_error(tmp_path):
    s = make(tmp_path)
    put(s, {"catheter.R_c": 4e-4})
    assert get(s, ["catheter.R_c"])["catheter.R_c"] == 5e-4
    assert "catheter.R_c" in messages(s)[-1]


def test_log_escapes_percent(tmp_path):
    s = make(tmp_path, init=False)
    s.log_msg(Fmi2Status.error, "100% wrong %s %d")
    assert s.log_queue[-1].msg == "100%% wrong %%s %%d"


def test_entry_points_never_raise(tmp_path):
    s = make(tmp_path)
    assert math.isnan(s.get_real([10 ** 6])[0])
    assert s.get_real([s.vr["tip.x"], 10 ** 6])[0] == pytest.approx(2e-3)
    s.set_real([s.vr["tip.x"]], [1.0])          # an output: refused, logged
    s.set_real([10 ** 6], [1.0])
    s.set_integer([s.vr["vessel.K_v"]], [1])    # wrong type
    s._set_fmu_state("not a state")
    assert len(messages(s)) == 6
    assert "valueReference 1000000" in messages(s)[0]
    assert s.do_step(0.0, 1e-3)


def test_state_roundtrip_bitwise_and_into_fresh_instance(tmp_path):
    names = ["tip.x", "tip.y", "tip.angle", "proximal.F_x", "contact.F_t", "contact.count",
             "joint.q[20]", "contact.f_t[20]"]
    s = make(tmp_path, start={"vessel.alpha": math.radians(20), "vessel.K_v": 1e6})
    t1 = run(s, 0.0, 20)
    saved = s._get_fmu_state()
    blob = cvf.CatheterVessel._fmu_state_to_bytes(saved)
    put(s, {"v_proximal": 2e-3})  # inputs change at a communication point
    t2 = run(s, t1, 15, dt=2e-3)
    first = get(s, names)
    s._set_fmu_state(saved)
    assert get(s, ["v_proximal"])["v_proximal"] == 1e-3
    put(s, {"v_proximal": 2e-3})
    run(s, t1, 15, dt=2e-3)
    assert get(s, names) == first
    # serialized into a fresh instance (defaults, never stepped)
    fresh = make(tmp_path)
    fresh._set_fmu_state(cvf.CatheterVessel._fmu_state_from_bytes(blob))
    assert messages(fresh) == []
    assert fresh.time == t1
    put(fresh, {"v_proximal": 2e-3})
    assert run(fresh, t1, 15, dt=2e-3) == t2
    assert get(fresh, names) == first
    # the serialized bytes are deterministic
    assert cvf.CatheterVessel._fmu_state_to_bytes(saved) == blob


def test_bad_serialized_state_is_refused(tmp_path):
    s = make(tmp_path)
    run(s, 0.0, 2)
    before = get(s, ["tip.x"])
    for junk in (b"", b"garbage", fmi_state._MAGIC + b"\x05\x00\x00\x00\x00\x00\x00\x00{}"):
        st = cvf.CatheterVessel._fmu_state_from_bytes(junk)
        assert isinstance(st, face.BadState)
        s._set_fmu_state(st)
    assert len(messages(s)) == 3
    assert get(s, ["tip.x"]) == before
    # a state of another build (n = 5) does not fit
    other = make(tmp_path, n=5)
    s._set_fmu_state(other._get_fmu_state())
    assert "does not fit" in messages(s)[-1]
    assert s.do_step(2e-3, 1e-3)


def test_two_builds_in_one_process(tmp_path):
    a, b = make(tmp_path, n=20), make(tmp_path, n=5)
    assert get(a, ["catheter.n_links"])["catheter.n_links"] == 20
    assert get(b, ["catheter.n_links"])["catheter.n_links"] == 5
    assert get(b, ["tip.x"])["tip.x"] == pytest.approx(5e-4)
    assert "joint.q[6]" not in b.vr
    run(a, 0.0, 3)
    run(b, 0.0, 3)


def test_variables_markdown_folds_arrays(tmp_path):
    s = make(tmp_path, n=3, init=False)
    import xml.etree.ElementTree as ET
    md = fmi_build.variables_markdown(ET.tostring(s.to_xml()).decode())
    assert "| `joint.q[i], i = 1..3` | 27..29 | Real | output | continuous | rad |" in md
    assert "joint.q[2]" not in md
    assert "| `vessel.K_v` | 1 | Real | input | continuous | N/m1.5 | 15811.4 | ≥ 0 |" in md
    assert "| `friction.law` | 15 | Integer | parameter | fixed | – | 1 | [1, 2] |" in md


def test_warning_when_the_catheter_passes_the_vessel_end(tmp_path):
    """A polyline build whose centerline ends 0.05 mm ahead of the tip: once a point is
    past it (output vessel.beyond_end > 0), one warning, and the run goes on."""
    res = tmp_path / "poly"
    res.mkdir()
    (res / "v.csv").write_text("x_m,y_m\n0,0\n0.00205,0\n")
    (res / "catheter_vessel_build.json").write_text(json.dumps({"n_links": 20, "vessel": "v.csv"}))
    s = cvf.CatheterVessel(instance_name="t", resources=str(res))
    s.vr = {v.name: vr for vr, v in s.vars.items()}
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    assert s.exit_initialization_mode()
    run(s, 0.0, 120)
    beyond = s.get_integer([s.vr["vessel.beyond_end"]])[0]
    warnings = [m for m in messages(s, Fmi2Status.warning) if "past the end" in m]
    assert beyond > 0 and len(warnings) == 1, (beyond, messages(s, Fmi2Status.warning))


def test_kernel_warnings_reach_the_fmu_log(tmp_path, monkeypatch):
    """What the physics kernel logs when a model's stepper is made (logger
    catheter_physics.kernel: numba missing, a cache miss) is an FMU log message; steps
    make no stepper and leave no handler."""
    import logging
    make_stepper = cvf.cp.stepper_for
    calls = []

    def logging_stepper(model):
        calls.append(1)
        logging.getLogger("catheter_physics.kernel").warning("physics kernel: cache miss %d", len(calls))
        return make_stepper(model)
    monkeypatch.setattr(cvf.cp, "stepper_for", logging_stepper)
    s = make(tmp_path)
    run(s, 0.0, 3)
    got = [m for m in messages(s, Fmi2Status.warning) if "cache miss" in m]
    assert got == ["catheter_physics.kernel: physics kernel: cache miss 1"], got
    assert len(calls) == 1 and not logging.getLogger("catheter_physics.kernel").handlers


def test_build_settings_missing_or_disagreeing_refuse_the_instance(tmp_path):
    """Issue 22 item 11 (the face's side): no defaults stand in for missing build
    settings, and settings that make another table than the modelDescription.xml beside
    the resources folder (an unzipped FMU) are refused, naming the folder."""
    res = tmp_path / "res"
    res.mkdir()
    with pytest.raises(ValueError, match="catheter_vessel_build.json") as e:
        cvf.CatheterVessel(instance_name="t", resources=str(res))
    assert str(res) in str(e.value)
    import xml.etree.ElementTree as ET
    (res / "catheter_vessel_build.json").write_text(json.dumps({"n_links": 3}))
    s = cvf.CatheterVessel(instance_name="t", resources=str(res))
    md = ET.tostring(s.to_xml()).decode()
    (tmp_path / "modelDescription.xml").write_text(md)
    cvf.CatheterVessel(instance_name="t", resources=str(res))      # agrees: fine
    (res / "catheter_vessel_build.json").write_text(json.dumps({"n_links": 4}))
    with pytest.raises(ValueError, match="another build") as e:
        cvf.CatheterVessel(instance_name="t", resources=str(res))
    assert str(res) in str(e.value) and "modelDescription.xml" in str(e.value)
