"""Whole-step behaviour of the default (implicit quasi-static) and paper (explicit) solvers."""
import functools
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import contact, kinematics

N = cp.N_PER_MM15
DEG = math.pi / 180


def run(params, inputs, t_end, dt=1e-3, state=None):
    model = cp.build_model(params)
    s = cp.initial_state(model) if state is None else state
    outs = []
    for _ in range(int(round(t_end / dt))):
        s, out = cp.step(model, s, inputs, dt)
        outs.append(out)
    return model, s, outs


def test_straight_vessel_centred_catheter_feels_nothing():
    _, s, outs = run(cp.Params(alpha=0.0, x_bend=5e-3), cp.Inputs(), 0.05)
    out = outs[-1]
    # zero up to round-off: a force of 1e-15 N would come from a 1e-20 m offset
    assert out["contact.F_n"] < 1e-15 and out["contact.F_t"] < 1e-15 and abs(out["proximal.F_x"]) < 1e-15
    assert abs(out["tip.y"]) < 1e-15 and out["tip.x"] == pytest.approx(2e-3 + 5e-5, rel=1e-12)


@pytest.mark.parametrize("R_v", [5e-4, 6e-4])
def test_mirror_symmetry(R_v):
    a = run(cp.Params(alpha=12 * DEG, R_v=R_v), cp.Inputs(K_v=32 * N), 0.05)[2][-1]
    b = run(cp.Params(alpha=-12 * DEG, R_v=R_v), cp.Inputs(K_v=32 * N), 0.05)[2][-1]
    assert a["tip.y"] > 1e-6
    assert b["tip.y"] == pytest.approx(-a["tip.y"], rel=1e-9)
    assert b["tip.x"] == pytest.approx(a["tip.x"], rel=1e-12)
    assert np.allclose(b["joint.q"], -a["joint.q"], rtol=1e-8, atol=1e-15)
    assert b["proximal.F_x"] == pytest.approx(a["proximal.F_x"], rel=1e-8)


def test_catheter_bends_towards_the_inclined_wall_and_is_pushed_back():
    model, s, outs = run(cp.Params(alpha=12 * DEG), cp.Inputs(), 0.1)
    out = outs[-1]
    assert out["tip.y"] > 0 and out["tip.angle"] > 0 and out["proximal.F_x"] > 0
    # Eq. 10 per point, from the geometry of the final state by hand
    phi = kinematics.link_angles(s.q)
    P = kinematics.points(s.x_b, phi, model.p.link_length)[1:]
    fr = contact.frame(model.centerline, P, phi, model.p.R_c, model.p.R_v)
    assert np.allclose(out["contact.f_n"], 0.5 * np.maximum(fr.delta * 1e3, 0) ** 1.5, rtol=1e-12)
    # kinetic everywhere in contact here (sliding): |f_t| = mu_d |f_n|, opposing the insertion
    on = out["contact.f_n"] > 0
    assert np.allclose(np.abs(out["contact.f_t"][on]), 0.04 * out["contact.f_n"][on], rtol=1e-9)
    assert np.all(out["contact.f_t"][on] < 0)


@functools.lru_cache(maxsize=None)
def _short_window(solver):
    """Both solvers over the same 2 ms of the paper scenario (20 deg, ET)."""
    model, s, outs = run(cp.Params(alpha=20 * DEG, solver=solver), cp.Inputs(K_v=32 * N), 2e-3, dt=2.5e-4)
    return model, s, outs[-1]


def test_explicit_proximal_force_is_minus_the_x_sum_of_contact_forces():
    """The explicit scheme computes proximal.F_x from the links' momentum rate; at this
    quasi-static insertion it must equal minus the x-sum of the wall's forces (rebuilt from
    its per-point outputs and the geometry)."""
    model, s, out = _short_window("paper")
    phi = kinematics.link_angles(s.q)
    P = kinematics.points(s.x_b, phi, model.p.link_length)[1:]
    fr = contact.frame(model.centerline, P, phi, model.p.R_c, model.p.R_v)
    F = -out["contact.f_n"][:, None] * fr.n + out["contact.f_t"][:, None] * fr.t
    assert out["proximal.F_x"] > 0
    assert out["proximal.F_x"] == pytest.approx(-F[:, 0].sum(), rel=0.02)


def _base_work_and_stored_energy(p, u, t_end, dt):
    """Work of the base on the catheter (trapezoidal in x_b) and the energy stored at t_end:
    elastic joints 1/2 K_c q^2 plus the wall's 0.4 K_v delta^2.5 (the potential of Eq. 10)."""
    model, s, outs = run(p, u, t_end, dt=dt)
    F = np.array([0.0] + [o["proximal.F_x"] for o in outs])
    x = np.array([0.0] + [o["proximal.x"] for o in outs])
    W = np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(x))
    phi = kinematics.link_angles(s.q)
    P = kinematics.points(s.x_b, phi, p.link_length)[1:]
    d = np.maximum(contact.frame(model.centerline, P, phi, p.R_c, p.R_v).delta, 0)
    return W, 0.5 * p.K_c * np.sum(s.q ** 2) + 0.4 * u.K_v * np.sum(d ** 2.5)


def test_energy_balance_frictionless_quasi_static():
    """Without friction and damping the base's work equals the stored energy."""
    p = cp.Params(alpha=15 * DEG, damping=0.0)
    u = cp.Inputs(K_v=32 * N, mu_s0=0.0, mu_d0=0.0)
    W, V = _base_work_and_stored_energy(p, u, 0.1, 5e-4)
    assert W > 0 and W == pytest.approx(V, rel=2e-3)


def test_friction_dissipates_base_work_exceeds_stored_energy():
    p = cp.Params(alpha=15 * DEG, damping=0.0)
    u = cp.Inputs(K_v=32 * N)
    W, V = _base_work_and_stored_energy(p, u, 0.1, 5e-4)
    assert W > 1.01 * V


def test_results_converge_as_the_step_is_halved():
    """With sub-stepping off (max_substep above every step) the step is the solver's own:
    the tip's error against a 1/16 ms run halves with the step (first order; measured
    orders 1.05, 1.08, 1.10 from 4 ms down to 0.5 ms). With the default max_substep (1 ms)
    every communication step is solved in sub-steps of 1 ms or less, so runs at 1-4 ms
    steps agree by construction and would not test anything."""
    p, u = cp.Params(alpha=20 * DEG, max_substep=1.0), cp.Inputs(K_v=32 * N)
    ref = run(p, u, 0.04, dt=6.25e-5)[2][-1]
    err = []
    for dt in (4e-3, 2e-3, 1e-3, 5e-4):
        o = run(p, u, 0.04, dt=dt)[2][-1]
        err.append(math.hypot(o["tip.x"] - ref["tip.x"], o["tip.y"] - ref["tip.y"]))
    order = [math.log2(err[k] / err[k + 1]) for k in range(3)]
    assert all(0.8 < q < 1.4 for q in order), (err, order)
    assert err[2] < 1e-7          # 1e-4 mm at the FMU's default 1 ms step


@pytest.mark.slow   # the explicit scheme's 2 ms at 1e-7 s sub-steps: ~10 s
def test_default_solver_agrees_with_paper_explicit_scheme():
    """docs/model.md §6: the explicit scheme (sub-steps 1e-7 s) and the quasi-static default agree on
    the tip within 1e-4 mm on a short window, and on the proximal force."""
    imp = _short_window("implicit")[2]
    exp = _short_window("paper")[2]
    d = math.hypot(imp["tip.x"] - exp["tip.x"], imp["tip.y"] - exp["tip.y"])
    # the tip moves ~2e-7 m off the straight line here; K_v = 0.5 instead of 32 moves it
    # 1.7e-7 m, so 1e-8 m (measured: 2e-9) is a discriminating bound
    assert d < 1e-8
    assert exp["proximal.F_x"] == pytest.approx(imp["proximal.F_x"], rel=0.05, abs=1e-6)


def test_coulomb_and_ikuta_agree_when_everything_slides():
    u = cp.Inputs(K_v=32 * N)
    a = run(cp.Params(alpha=12 * DEG), u, 0.1)[2][-1]
    b = run(cp.Params(alpha=12 * DEG, friction_law="coulomb"), u, 0.1)[2][-1]
    # mu_d 0.04 -> 0.06 would move the tip 1.8e-8 m and F_x by ~30 %: both laws slide at mu_d
    assert math.hypot(a["tip.x"] - b["tip.x"], a["tip.y"] - b["tip.y"]) < 1e-12
    assert b["proximal.F_x"] == pytest.approx(a["proximal.F_x"], rel=1e-9)


def test_stop_and_retract_holds_then_slides_back():
    p, u = cp.Params(alpha=12 * DEG), cp.Inputs(K_v=32 * N)
    model, s, outs = run(p, u, 0.05)
    tip = outs[-1]["tip.x"], outs[-1]["tip.y"]
    _, s2, o2 = run(p, u.replace(v_proximal=0.0), 0.01, state=s)
    assert o2[-1]["tip.x"] == pytest.approx(tip[0], abs=1e-12) and o2[-1]["contact.jammed"] == 0
    _, s3, o3 = run(p, u.replace(v_proximal=-1e-3), 0.02, state=s2)
    # friction reverses: at the same base position the actuator pushes less than on the way in
    assert o3[-1]["proximal.x"] == pytest.approx(outs[29]["proximal.x"], rel=1e-9)
    assert o3[-1]["proximal.F_x"] < outs[29]["proximal.F_x"] - 1e-4
    assert o3[-1]["contact.jammed"] == 0
    on = o3[-1]["contact.f_n"] > 0
    assert np.all(o3[-1]["contact.f_t"][on] >= 0)


def test_default_x_bend_follows_spec3_for_both_signs_and_no_bend():
    assert cp.build_model(cp.Params(alpha=0.0)).x_bend == pytest.approx(2e-3)
    up = cp.build_model(cp.Params(alpha=12 * DEG, R_v=6e-4)).x_bend
    down = cp.build_model(cp.Params(alpha=-12 * DEG, R_v=6e-4)).x_bend
    assert up == down == pytest.approx(2e-3 - 1e-4 / math.sin(12 * DEG))


def test_bad_parameters_raise_model_error_naming_the_variable():
    for kw, name in [({"k_t": 0.0}, "friction.k_t"), ({"max_substep": 0.0}, "max_substep"),
                     ({"fillet_radius": float("nan")}, "vessel.fillet_radius"),
                     ({"q0": (float("nan"),) * 20}, "catheter.q0"), ({"K_c": 0.0}, "catheter.K_c")]:
        with pytest.raises(cp.ModelError) as e:
            cp.build_model(cp.Params(**kw))
        assert e.value.name == name


def test_bad_inputs_raise_model_error_naming_the_variable():
    model = cp.build_model(cp.Params())
    s = cp.initial_state(model)
    for kw, name in [({"K_v": -1.0}, "vessel.K_v"), ({"mu_s0": float("nan")}, "vessel.mu_s0"),
                     ({"mu_d0": 0.2}, "vessel.mu_d0"), ({"v_proximal": float("inf")}, "v_proximal")]:
        with pytest.raises(cp.ModelError) as e:
            cp.step(model, s, cp.Inputs(**kw), 1e-3)
        assert e.value.name == name
    with pytest.raises(cp.ModelError):
        cp.step(model, s, cp.Inputs(), 0.0)


def test_state_round_trip_is_bitwise():
    model, s, _ = run(cp.Params(alpha=12 * DEG), cp.Inputs(), 0.02)
    s2 = cp.state_from_bytes(cp.state_to_bytes(s))
    a = cp.step(model, s, cp.Inputs(), 1e-3)[1]
    b = cp.step(model, s2, cp.Inputs(), 1e-3)[1]
    for k in a:
        assert np.array_equal(a[k], b[k])


def test_coming_to_rest_keeps_friction_in_the_cone():
    """A base that decelerates and rings around zero speed (as a real drive does) makes the
    ikuta law degenerate (displacements of 1e-15 m); friction must stay inside its cone."""
    p, u = cp.Params(alpha=5 * DEG), cp.Inputs(K_v=0.5 * N)
    model = cp.build_model(p)
    s = cp.initial_state(model)
    worst = 0.0
    for i in range(150):
        t = i * 1e-3
        v = 1e-3 if t < 0.1 else 1e-3 * math.exp(-(t - 0.1) / 0.004) * math.cos((t - 0.1) * 800)
        s, out = cp.step(model, s, u.replace(v_proximal=v), 1e-3)
        fn, ft = out["contact.f_n"], out["contact.f_t"]
        on = fn > 0
        worst = max(worst, float(np.max(np.abs(ft[on]) / (0.08 * fn[on]))))
        assert 0 <= out["proximal.F_x"] < 1e-3
    assert worst <= 1 + 1e-6


def test_escape_past_the_polyline_end_follows_the_ray_and_is_counted():
    """Issue 11: pushed 1 mm past a polyline's last point (8 deg bend at 2.5 mm, last point
    at 3 mm), the catheter follows the end ray: forces stay those of a bend, and the points
    past the last point are counted, from the tip backwards."""
    p = cp.Params(geometry="polyline", polyline=((0.0, 0.0), (2.5e-3, 0.0), (3e-3, 0.5e-3 * math.tan(8 * DEG))),
                  R_v=6e-4)
    _, s, outs = run(p, cp.Inputs(K_v=32 * N, v_proximal=0.1), 0.02)
    beyond = [o["vessel.beyond_end"] for o in outs]
    assert beyond[0] == 0 and beyond[-1] >= 9 and all(np.diff(beyond) >= 0)
    assert max(o["contact.max_penetration"] for o in outs) < 2e-5      # m: no runaway
    assert max(o["proximal.F_x"] for o in outs) < 0.05                  # N


def test_explicit_scheme_that_diverges_raises_instead_of_returning_nan():
    """An unstable sub-step is a SolverError naming it, never a NaN state (no silent NaN)."""
    model = cp.build_model(cp.Params(solver="paper", paper_substep=1e-4))
    s = cp.initial_state(model)
    with pytest.raises(cp.SolverError, match="paper_substep"):
        for _ in range(200):
            s, out = cp.step(model, s, cp.Inputs(), 1e-3)
            assert np.isfinite(out["tip.y"])
