"""CatheterDrive: the PI design against the analytic closed loop, the exact
hybrid step (friction modes, saturation), and the FMU (build, fmpy validate, the step
response of the FMU alone in a child process)."""
import dataclasses
import math
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
import drive_physics as dp  # noqa: E402
from drive_physics import profile  # noqa: E402

P = dp.resolve(dp.Params())


def plant_from_values(p):
    """The plant's denominator from the raw parameter values (not drive_physics):
    (L s + R)(M s + b) + K^2 with K = k_t/ratio, M = mass + J/ratio^2."""
    K = p.k_t / p.ratio
    M = p.mass + p.J / p.ratio ** 2
    return K, M, np.polymul([p.L, p.R], [M, p.b]) + np.array([0.0, 0.0, K * K])


def run(drive, steps, state=None):
    """[(dt, v_command, F_load)] -> (times, states, outputs)."""
    s = state or dp.initial_state(drive)
    ts, ss, outs = [], [], []
    for dt, v, F in steps:
        s, out = dp.step(drive, s, v, F, dt)
        ts.append(s.t)
        ss.append(s)
        outs.append(out)
    return np.array(ts), ss, outs


# ---- design ----------------------------------------------------------------------------
def test_plant_poles_are_the_roots_of_the_motor_stage_polynomial():
    K, M, den = plant_from_values(P)
    roots = np.sort(np.roots(den).real)
    s1, s2 = dp.plant_poles(P)
    assert np.allclose(sorted([s1, s2]), roots, rtol=1e-12)
    assert s2 < s1 < 0
    # electrical pole ~ -R/L, mechanical ~ -(R b + K^2)/(R M) when L -> 0
    assert s1 == pytest.approx(-(P.R * P.b + K * K) / (P.R * M), rel=0.02)


def test_designed_loop_has_the_placed_poles_and_cancels_the_plant_pole():
    K, M, den_p = plant_from_values(P)
    # closed loop r -> v built here from the plant and C = Kp + Ki/s
    num = K * np.array([P.Kp, P.Ki])
    den = np.polyadd(np.polymul(den_p, [1.0, 0.0]), num)
    poles = np.sort(np.roots(den).real)
    s1, s2 = dp.plant_poles(P)
    assert np.roots(num)[0] == pytest.approx(s1, rel=1e-9)          # PI zero on s1
    expected = np.sort([s1, -1.0 / P.tau_cl, s2 + 1.0 / P.tau_cl])
    assert np.allclose(poles, expected, rtol=1e-6)
    # the closed-loop TF of design.py is the same polynomial pair
    n2, d2 = dp.closed_loop_tf(P, P.Kp, P.Ki)
    assert np.allclose(np.polymul(num, d2), np.polymul(n2, den), rtol=1e-9)


@pytest.mark.parametrize("tau", [1e-3, 2e-3, 10e-3])
def test_design_formula_matches_the_transfer_function_step(tau):
    p = P.replace(tau_cl=tau, Kp=float("nan"), Ki=float("nan"))
    p = dp.resolve(p)
    K, M, den_p = plant_from_values(p)
    num = K * np.array([p.Kp, p.Ki])
    den = np.polyadd(np.polymul(den_p, [1.0, 0.0]), num)
    t = np.linspace(0, 8 * tau, 400)
    _, y = signal.step((num, den), T=t)
    assert np.max(np.abs(y - dp.step_response(t, p))) < 1e-6
    # design target: 63 % at about tau (second pole far away), no overshoot
    assert dp.step_response(tau, p) == pytest.approx(1 - math.exp(-1), rel=0.05)
    assert y.max() <= 1.0 + 1e-9


def test_design_rejects_a_too_fast_target():
    with pytest.raises(dp.DriveError):
        dp.design_pi(P, tau_cl=1e-5)


# ---- the step ------------------------------------------------------------------------
def test_step_from_rest_without_friction_is_the_analytic_response():
    d = dp.build(P.replace(F_c=0.0, F_s=0.0))
    t, ss, _ = run(d, [(2e-4, 1e-3, 0.0)] * 100)
    v = np.array([s.v for s in ss])
    K, M, den_p = plant_from_values(P)
    _, y = signal.step((K * np.array([P.Kp, P.Ki]),
                        np.polyadd(np.polymul(den_p, [1, 0]), K * np.array([P.Kp, P.Ki]))),
                       T=np.concatenate([[0.0], t]))
    assert np.max(np.abs(v - 1e-3 * y[1:])) < 1e-12
    assert np.max(np.abs(v - dp.step_response(t, P, dr=1e-3))) < 1e-12


@pytest.mark.parametrize("dt", [1e-4, 1e-3, 1e-2])
def test_reference_step_while_sliding_with_friction_and_load(dt):
    """Friction and load are constant while sliding forward; once the integrator has
    absorbed them the response to a reference step is the linear one, for any
    communication step."""
    d = dp.build(P)
    _, ss, _ = run(d, [(1e-3, 1e-3, 5e-3)] * 300)
    t, ss2, _ = run(d, [(dt, 5e-3, 5e-3)] * int(round(0.03 / dt)), state=ss[-1])
    v = np.array([s.v for s in ss2])
    assert np.max(np.abs(v - dp.step_response(t - 0.3, P, v0=1e-3, dr=4e-3))) < 1e-10


def test_steady_state_motor_force_is_friction_plus_load():
    d = dp.build(P)
    for F in (0.0, 5e-3, -2e-3):
        _, ss, outs = run(d, [(1e-3, 2e-3, F)] * 200)
        o = outs[-1]
        assert o["v_stage"] == pytest.approx(2e-3, rel=1e-9)
        assert o["F_motor"] == pytest.approx(P.b * 2e-3 + P.F_c + F, rel=1e-7)
        assert o["stage.stuck"] == 0


def test_static_friction_holds_then_breaks_away():
    d = dp.build(P)
    # pulled forward by 50 mN < F_s = 60 mN, command 0: stays exactly at rest
    _, ss, outs = run(d, [(1e-3, 0.0, -0.05)] * 50)
    assert all(s.v == 0.0 and s.x == 0.0 and s.f == 0 for s in ss)
    assert outs[-1]["F_friction"] == pytest.approx(0.05)
    # 80 mN > F_s: breaks away forward; the PI then brings it back to rest
    _, ss, outs = run(d, [(1e-3, 0.0, -0.08)] * 300, state=ss[-1])
    assert max(s.x for s in ss) > 0 and max(s.v for s in ss) > 0
    assert abs(ss[-1].v) < 1e-9


def test_mean_forces_balance_the_momentum_change_with_reversals():
    d = dp.build(P)
    rng = np.random.default_rng(7)
    steps = [(float(rng.choice([1e-4, 1e-3, 7e-3])), float(rng.uniform(-3e-3, 3e-3)),
              float(rng.uniform(-0.02, 0.02))) for _ in range(300)]
    s = dp.initial_state(d)
    M = plant_from_values(P)[1]
    n_events = 0
    for dt, v, F in steps:
        s1, o = dp.step(d, s, v, F, dt)
        lhs = M * (s1.v - s.v) / dt
        rhs = o["mean.F_motor"] - o["mean.F_friction"] - F
        # exact but for the projection v := 0 where the stage sticks (switching time
        # located to max_substep * 2**-30)
        assert lhs == pytest.approx(rhs, rel=1e-8, abs=1e-8)
        if s1.f == 0:
            assert abs(o["F_friction"]) <= P.F_s + 1e-12
        n_events += o["solver.events"]
        s = s1
    assert n_events > 10   # the sequence did stop and reverse


def test_voltage_limit_and_anti_windup():
    p = P.replace(U_max=0.3)
    d = dp.build(p)
    t, ss, outs = run(d, [(1e-3, 10e-3, 0.0)] * 300)
    assert max(abs(o["motor.u"]) for o in outs) <= 0.3 + 1e-12
    # clamping: while limited the integral is frozen
    sat = [k for k in range(1, 300) if outs[k]["motor.u"] == 0.3 and outs[k - 1]["motor.u"] == 0.3]
    assert len(sat) > 200
    assert all(outs[k]["controller.integral"] == outs[k - 1]["controller.integral"] for k in sat)
    K = p.k_t / p.ratio
    # saturated steady speed: K v = U - R i, K i = b v + F_c
    v_sat = (p.U_max - p.R * p.F_c / K) / (K + p.R * p.b / K)
    assert ss[-1].v == pytest.approx(v_sat, rel=1e-6)
    # the integrator did not wind up: back in range at once, settled within 40 ms
    t2, ss2, outs2 = run(d, [(1e-3, 2e-3, 0.0)] * 40, state=ss[-1])
    assert abs(outs2[0]["motor.u"]) < 0.3
    assert abs(ss2[-1].v - 2e-3) < 1e-3 * 2e-3


def test_command_is_clamped_to_v_max():
    d = dp.build(P)
    _, ss, outs = run(d, [(1e-3, 0.1, 0.0)] * 100)
    assert outs[-1]["v_reference"] == P.v_max
    assert ss[-1].v == pytest.approx(P.v_max, rel=1e-6)


def test_state_round_trip_and_rollback():
    d = dp.build(P)
    _, ss, _ = run(d, [(1e-3, 1e-3, 1e-3)] * 20)
    s = ss[-1]
    b = dp.state_to_bytes(s)
    assert dp.state_from_bytes(b) == s
    a1 = dp.step(d, s, -1e-3, 0.0, 5e-3)
    a2 = dp.step(d, dp.state_from_bytes(b), -1e-3, 0.0, 5e-3)
    assert a1 == a2


@pytest.mark.parametrize("field,value", [("R", 0.0), ("L", -1.0), ("F_s", 0.01),
                                         ("ratio", float("nan")), ("Kp", -1.0)])
def test_bad_parameters_name_the_variable(field, value):
    with pytest.raises(dp.DriveError) as e:
        dp.build(P.replace(**{field: value}))
    assert e.value.name in dp.NAMES and dp.NAMES[e.value.name] == field


def test_bad_input_and_step_leave_the_state():
    d = dp.build(P)
    s = dp.initial_state(d)
    for args in ((float("nan"), 0.0, 1e-3), (0.0, float("inf"), 1e-3), (0.0, 0.0, 0.0)):
        with pytest.raises(dp.DriveError):
            dp.step(d, s, *args)


@pytest.mark.slow
def test_every_parameter_at_its_declared_bounds_steps_finite_or_refuses():
    """Issue 22 item 5: each parameter at its RANGES min and max (the others default),
    full command and the largest load: every step's outputs are finite, or the step is
    refused with a DriveError (chattering past MAX_EVENTS), never inf/NaN."""
    seen = []
    for name, fld in dp.NAMES.items():
        for x in dp.RANGES[name]:
            p = P.replace(**{fld: x})
            p = p.replace(F_s=max(p.F_s, p.F_c)) if fld != "F_s" else p.replace(F_c=min(p.F_c, x))
            d = dp.build(p)
            s = dp.initial_state(d)
            try:
                for _ in range(2):
                    s, out = dp.step(d, s, dp.RANGES["v_command"][1], dp.RANGES["F_load"][1], 1e-3)
                    assert all(math.isfinite(v) for v in out.values()), (name, x, out)
                seen.append("finite")
            except dp.DriveError:
                seen.append("refused")
    assert len(seen) == 2 * len(dp.NAMES) and "finite" in seen


@pytest.mark.slow   # the overflowing step bisects its mode events: about 1 s
def test_out_of_range_inputs_and_non_finite_results_are_refused():
    """F_load = 1e308 (motor.w was -inf with OK) is past the declared range; a state whose
    next outputs overflow a double (a motor current of 1e308 A: the stage runs at inf) is
    refused naming the output, and the state is not changed."""
    d = dp.build(P)
    s = dp.initial_state(d)
    with pytest.raises(dp.DriveError) as e:
        dp.step(d, s, 0.0, 1e308, 1e-3)
    assert e.value.name == "F_load"
    fast = dataclasses.replace(s, i=1e308)
    with pytest.raises(dp.DriveError) as e, np.errstate(over="ignore", invalid="ignore"):
        dp.step(d, fast, 0.0, 0.0, 1e-3)
    assert not math.isfinite(e.value.value) and e.value.name in dp.outputs(d, s)
    assert fast.i == 1e308 and "refused" in str(e.value)
    with pytest.raises(dp.DriveError, match="drive.ratio"):
        dp.build(P.replace(ratio=1e-300))      # was a raw ZeroDivisionError


def test_profile_ramps_jumps_and_tolerates_float_times():
    pts = profile.SCENARIO
    profile.check(pts)
    assert profile.value(pts, 0.05) == pytest.approx(0.5e-3)
    assert profile.value(pts, 0.3) == 1e-3
    assert profile.value(pts, sum([1e-3] * 400)) == 0.0     # 0.4 as a float sum: after the jump
    assert profile.value(pts, 0.4 - 1e-6) == pytest.approx(1e-3)
    assert profile.value(pts, 0.65) == pytest.approx(-0.5e-3)
    assert profile.value(pts, -1.0) == 0.0 and profile.value(pts, 5.0) == 0.0
    with pytest.raises(dp.DriveError):
        profile.check([(0.0, 0.0), (-1.0, 0.0)])
    for bad in ([(0.0, 0.0), (2e9, 0.0)], [(0.0, 1.5)]):   # past T_RANGE / V_RANGE
        with pytest.raises(dp.DriveError, match="must be in"):
            profile.check(bad)


# ---- the FMU ---------------------------------------------------------------------------
def test_fmu_passes_fmpy_validate(drive_fmu):
    from fmpy.validation import validate_fmu   # what `fmpy validate` runs; reads XML only
    assert validate_fmu(str(drive_fmu)) == []


def test_fmu_model_description_units_and_structure(drive_fmu):
    with zipfile.ZipFile(drive_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name") for u in root.iter("Unit")}
    svs = list(root.iter("ScalarVariable"))
    by = {sv.get("name"): sv for sv in svs}
    for sv in svs:
        assert sv.get("description")
        r = sv.find("Real")
        if r is not None:
            assert r.get("unit") in units, sv.get("name")
    assert by["v_command"].get("causality") == "input"
    assert by["F_load"].get("causality") == "input"
    assert by["v_stage"].get("causality") == "output"
    assert by["drive.v_max"].find("Real").get("start") == "0.02"     # 20 mm/s
    outs = root.find("ModelStructure/Outputs")
    idx = [i for i, sv in enumerate(svs, 1) if sv.get("causality") == "output"]
    assert [int(u.get("index")) for u in outs] == idx
    assert all(u.get("dependencies") == "" for u in outs)
    assert root.find("ModelStructure/InitialUnknowns") is not None


def test_fmus_declare_finite_ranges_the_physics_enforces(drive_fmu, profile_fmu):
    """Every input and parameter of CatheterDrive and InsertionProfile declares a finite
    min and max, and they are the ranges drive_physics checks (RANGES, T_RANGE, V_RANGE)."""
    for fmu in (drive_fmu, profile_fmu):
        with zipfile.ZipFile(fmu) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
        for sv in root.iter("ScalarVariable"):
            if sv.get("causality") not in ("input", "parameter"):
                continue
            name, real = sv.get("name"), sv.find("Real")
            lo, hi = float(real.get("min")), float(real.get("max"))
            assert math.isfinite(lo) and math.isfinite(hi), name
            want = (dp.RANGES.get(name) or (profile.T_RANGE if name.startswith("profile.t")
                                            else profile.V_RANGE))
            assert (lo, hi) == tuple(want), name


def test_fmu_alone_tracks_a_step_with_the_designed_response(drive_fmu):
    from harness.cosim import engines
    r = engines.drive_alone(drive_fmu, start={"stage.F_c": 0.0, "stage.F_s": 0.0},
                            steps=[(2e-4, 1e-3, 0.0)] * 100)
    t = np.array(r["time"])
    v = np.array(r["v_stage"])
    assert np.max(np.abs(v - dp.step_response(t, P, dr=1e-3))) < 1e-9 * 1e-3
    # with the default stage friction and a 5 mN load: steady, then a step to 5 mm/s
    r = engines.drive_alone(drive_fmu, start={},
                            steps=[(1e-3, 1e-3, 5e-3)] * 300 + [(2e-4, 5e-3, 5e-3)] * 100)
    t = np.array(r["time"][300:])
    v = np.array(r["v_stage"][300:])
    assert np.max(np.abs(v - dp.step_response(t - 0.3, P, v0=1e-3, dr=4e-3))) < 1e-9 * 4e-3
    F = np.array(r["F_motor"])
    assert F[299] == pytest.approx(P.b * 1e-3 + P.F_c + 5e-3, rel=1e-6)


def test_fmu_refuses_bad_parameters_without_crashing(drive_fmu):
    from harness.cosim import engines
    with pytest.raises(engines.EngineFailed) as e:
        engines.drive_alone(drive_fmu, start={"stage.F_s": 0.01}, steps=[(1e-3, 1e-3, 0.0)])
    assert "stage.F_s" in str(e.value)


def test_fmu_instantiates_again_after_fmpy_removed_its_first_unzip(drive_fmu):
    """pythonfmu re-executes the slave script at every instantiation with the first FMU's
    (by then deleted) folder in __file__; the script must keep the face it loaded first."""
    from fmu_util import run_py
    rows = run_py(f"""
        import fmpy
        from fmu_util import emit
        emit([len(fmpy.simulate_fmu({str(drive_fmu)!r}, stop_time=0.01, output_interval=1e-3))
              for _ in range(2)])
    """)
    assert rows == [11, 11]
