"""The compiled implicit step (kernel/) against the numpy reference (solvers/implicit.py):
every scenario in models/scenarios and robustness-style runs (no wall, a very stiff
wall, reversals, retraction, the coulomb law, arc/polyline/radius-table vessels (tapered too), rest
angles, halved steps, seeded random input and step-size sequences) give the same
friction modes at every step and the same state and outputs to 1e-12, relative to each
quantity's largest magnitude over the run (qd = (q - q_old)/h: relative to max |q| / h). Both follow the reference's rules
(friction.EPS_DP = 1e-14 m for "not moving", the release and settling rules); the
kernel repeats the reference's arithmetic in the same order (numpy's pairwise sums too),
so they differ only by the rounding of libm/SIMD cos, sin, acos and of the banded
solve: scipy's LAPACK (OpenBLAS, with FMA on this machine) against the kernel's
dgbtf2/dgbtrs without FMA. With the reference's solve_banded replaced by the kernel's LU
the two paths are equal to the last bit on these runs. Where the base stands still
(v_proximal = 0) the held/static multiplier problem is degenerate (d c/d lam = v_n ~ 0):
round-off of 1e-16 grows to 1e-11 rad there, and a later step can settle its modes
differently; such sequences (the random ones) are checked against the reference running
on the kernel's LU, the rest against the reference as it is."""
import math
from pathlib import Path

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics.kernel import banded, compiled, implicit as kimp
from catheter_physics.solvers import implicit

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "models" / "scenarios").glob("*.json"))
N = cp.N_PER_MM15
RTOL = 1e-12
STATE = ("q", "qd", "u_t", "lam", "g")


def kernel_lu_solve_banded(l_and_u, ab, rhs, **_):
    """scipy.linalg.solve_banded's interface on the kernel's LU."""
    kl, ku = l_and_u
    n = ab.shape[1]
    lu = np.empty((n, 2 * kl + ku + 1))
    piv = np.empty(n, np.int64)
    banded.load(lu, np.ascontiguousarray(ab), kl, ku)
    if banded.factor(lu, piv, kl, ku):
        raise np.linalg.LinAlgError("singular matrix")
    x = np.array(rhs, float)
    banded.solve(lu, piv, kl, ku, x)
    return x


@pytest.fixture
def reference_on_kernel_lu(monkeypatch):
    monkeypatch.setattr(implicit, "solve_banded", kernel_lu_solve_banded)


def compare(params, inputs_at, steps):
    """Run both paths side by side; inputs_at(i, t) -> (Inputs, dt) per step."""
    model = cp.build_model(params)
    k = compiled.Compiled(model)
    s_ref = s_k = cp.initial_state(model)
    ref_hist, k_hist, dts = [], [], []
    for i in range(steps):
        u, dt = inputs_at(i, s_ref.t)
        dts.append(dt)
        try:
            s_ref = implicit.advance(model, s_ref, u, dt)
        except cp.SolverError:
            with pytest.raises(cp.SolverError):
                k.advance(s_k, u, dt)
            continue
        s_k = k.advance(s_k, u, dt)
        assert np.array_equal(s_ref.mode, s_k.mode), f"modes differ at step {i}"
        assert s_ref.jammed == s_k.jammed, f"jammed differs at step {i}"
        ref_hist.append((s_ref, cp.outputs(model, s_ref, u)))
        k_hist.append((s_k, k.outputs(s_k, u)))
    assert ref_hist
    worst = 0.0
    keys = list(ref_hist[0][1])
    for name in keys + list(STATE) + ["t", "x_b", "F_x"]:
        get = (lambda h: np.asarray(h[1][name], float)) if name in keys else (lambda h: np.asarray(getattr(h[0], name), float))
        a = np.array([get(h) for h in ref_hist])
        b = np.array([get(h) for h in k_hist])
        scale = np.max(np.abs(a))
        if name == "qd":   # (q - q_old)/h: its round-off is that of q, divided by h
            scale = max(scale, np.max(np.abs([h[0].q for h in ref_hist])) / min(dts))
        if scale == 0:
            assert np.all(b == 0), name
            continue
        err = np.max(np.abs(a - b)) / scale
        assert err <= RTOL, (name, err)
        worst = max(worst, err)
    return worst, ref_hist


def scenario_case(path):
    from harness import scenario
    sc = scenario.load(path)
    params, inputs = cp.apply(cp.Params(n_links=sc.n_links or 20), cp.Inputs(), sc.start_values)
    table = sc.inputs or {}
    dt = sc.output_interval

    def at(i, t):
        held = {name: float(np.interp(t, table["time"], col)) for name, col in table.items() if name != "time"}
        return cp.apply(params, inputs, held)[1], dt
    return params, at, int(round(sc.stop_time / dt))


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenarios(path):
    params, at, steps = scenario_case(path)
    compare(params, at, steps)


def const(u, dt=1e-3):
    return lambda i, t: (u, dt)


CASES = {
    "no wall (K_v = 0)": (cp.Params(alpha=0.21), const(cp.Inputs(K_v=0.0)), 120),
    "stiff wall (1e3 N/mm^1.5)": (cp.Params(alpha=0.21), const(cp.Inputs(K_v=3.16e7)), 120),
    "reversal every 10 ms": (cp.Params(alpha=0.21), lambda i, t: (cp.Inputs(K_v=1e6, v_proximal=2e-3 if i // 10 % 2 == 0 else -2e-3), 1e-3), 120),
    "retraction after insertion": (cp.Params(alpha=0.21), lambda i, t: (cp.Inputs(K_v=1e6, mu_s0=0.2, v_proximal=3e-3 if i < 60 else -3e-3), 1e-3), 120),
    "coulomb law": (cp.Params(alpha=0.21, friction_law="coulomb"), lambda i, t: (cp.Inputs(K_v=32 * N, v_proximal=1e-3 if i < 250 else -1e-3), 1e-3), 300),
    "arc bend, angle-dependent friction": (cp.Params(geometry="arc", alpha=0.35, fillet_radius=1e-3, R_v=6e-4),
                                           const(cp.Inputs(K_v=32 * N, mu_s_slope=0.2, mu_d_slope=0.1)), 300),
    "radius table (constant: the modelled range ends)": (
        cp.Params(alpha=0.21, R_v=6e-4, radius_table=((0.0, 5.5e-4), (1.5e-3, 5.5e-4), (2.4e-3, 5.5e-4))),
        const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "rounded polyline corners": (cp.Params(n_links=20, geometry="polyline", fillet_radius=4e-4, R_v=6e-4,
                                           polyline=((0.0, 0.0), (1.6e-3, 0.0), (2.6e-3, 3e-4), (4e-3, 2e-4))),
                                 const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "rest angles, 50 links": (cp.Params(n_links=50, alpha=-0.15, q0=tuple(0.002 * np.sin(np.arange(50)))),
                              const(cp.Inputs(K_v=8 * N)), 200),
    "beam stiffness EI, filleted bend": (cp.Params(alpha=0.3, EI=2e-6, fillet_radius=5e-4),
                                         const(cp.Inputs(K_v=32 * N)), 300),
    "line contact": (cp.Params(alpha=0.21, contact_model=2), const(cp.Inputs(K_v=32 * N)), 300),
    "line contact, EI, retraction": (cp.Params(alpha=0.26, contact_model=2, EI=8.9e-7),
                                     lambda i, t: (cp.Inputs(K_v=32 * N, mu_s0=0.2, v_proximal=2e-3 if i < 150 else -2e-3), 1e-3), 250),
    "line contact, coulomb, arc": (cp.Params(geometry="arc", alpha=0.35, fillet_radius=1e-3, R_v=6e-4, contact_model=2,
                                             friction_law="coulomb"), const(cp.Inputs(K_v=32 * N, mu_s_slope=0.2)), 250),
    "line contact, polyline kinks": (cp.Params(n_links=20, geometry="polyline", R_v=6e-4, contact_model=2,
                                               polyline=((0.0, 0.0), (1.6e-3, 0.0), (2.6e-3, 3e-4), (4e-3, 2e-4))),
                                     const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "large steps (halving, sub-steps)": (cp.Params(alpha=0.3, max_substep=2e-3), const(cp.Inputs(K_v=1e6, v_proximal=3e-3), 2e-2), 15),
}


@pytest.mark.parametrize("name", list(CASES))
def test_robustness_cases(name):
    params, at, steps = CASES[name]
    compare(params, at, steps)


# tapered walls (a radius table whose R_v changes along s): the wall's frame is inclined
# to the centerline (contact.py), on segments, through a polyline's vertex (m = 0 there)
# and on arcs (m scaled by ds/dx)
TAPER = ((0.0, 6.0e-4), (1.5e-3, 5.3e-4), (3.5e-3, 6.4e-4))
TAPER_POLY = dict(geometry="polyline", polyline=((0.0, 0.0), (1.6e-3, 0.0), (2.6e-3, 3e-4), (4e-3, 2e-4)), R_v=6e-4,
                  radius_table=((0.0, 6.2e-4), (1.6e-3, 5.4e-4), (2.644e-3, 6.0e-4), (4.1e-3, 5.6e-4)))
TAPERED = {
    "tapered bend, point contact": (cp.Params(alpha=0.21, R_v=6e-4, radius_table=TAPER),
                                    const(cp.Inputs(K_v=32 * N, v_proximal=3e-3, mu_s_slope=0.2, mu_d_slope=0.1)), 300),
    "tapered bend, line contact, retraction": (
        cp.Params(alpha=0.21, R_v=6e-4, radius_table=TAPER, contact_model=2),
        lambda i, t: (cp.Inputs(K_v=32 * N, mu_s0=0.2, v_proximal=3e-3 if i < 200 else -3e-3), 1e-3), 280),
    "tapered bend, coulomb": (cp.Params(alpha=0.21, R_v=6e-4, radius_table=TAPER, friction_law="coulomb"),
                              const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "tapered polyline through a vertex, point contact": (cp.Params(n_links=20, **TAPER_POLY),
                                                         const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "tapered polyline through a vertex, line contact": (cp.Params(n_links=20, contact_model=2, **TAPER_POLY),
                                                        const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
    "tapered arc bend, point contact": (cp.Params(geometry="arc", alpha=0.35, fillet_radius=1e-3, R_v=6e-4, radius_table=TAPER),
                                        const(cp.Inputs(K_v=32 * N, v_proximal=3e-3, mu_s_slope=0.2)), 300),
    "tapered polyline fillets, line contact, coulomb": (
        cp.Params(n_links=20, fillet_radius=4e-4, contact_model=2, friction_law="coulomb", **TAPER_POLY),
        const(cp.Inputs(K_v=32 * N, v_proximal=3e-3)), 300),
}


@pytest.mark.parametrize("name", list(TAPERED))
def test_tapered_walls(name):
    """The kernel's wall frame on a tapered wall is the reference's, and the runs do press
    on the inclined wall (|grad delta| > 1 at points in contact), on arcs where they have one."""
    from catheter_physics import forces, kinematics
    params, at, steps = TAPERED[name]
    _, hist = compare(params, at, steps)
    model = cp.build_model(params)
    cl, u = model.centerline, at(0, 0.0)[0]
    inclined = on_arc = False
    for s, _ in hist:                # the reference's states (the frame is geometry only)
        phi = kinematics.link_angles(s.q)
        if params.contact_model == 2:
            fr = forces.line_nodes(model, u, s.x_b, phi)[1]
        else:
            fr = forces.wall(model, u, s.x_b, phi)[1]
        pressed = (fr.delta > 0) & (fr.grad > 1.0) if fr.grad is not None else np.zeros(fr.delta.size, bool)
        inclined |= bool(np.any(pressed))
        arc_s = [(s0, s0 + abs(sw) * sl) for s0, sw, sl in zip(cl.arc_s0, cl.arc_sweep, cl.arc_sl)]
        on_arc |= any(bool(np.any(pressed & (fr.s > a) & (fr.s < b))) for a, b in arc_s)
    assert inclined
    if cl.arc_r.size:
        assert on_arc


def swept_chains(kern, model, q1s, x_bs):
    """Chains straight beyond a first joint at angle q1 (each of q1s), the base at x_b
    (each of x_bs), loaded into the compiled stepper kern with their outputs: yields
    (state, link angles, points p_1..p_n, contact.frame of the points)."""
    from dataclasses import replace
    from catheter_physics import contact, kinematics
    p = model.p
    s0 = cp.initial_state(model)
    for q1 in q1s:
        for x_b in x_bs:
            q = np.zeros(p.n_links)
            q[0] = q1
            s = replace(s0, x_b=float(x_b), q=q)
            kern.load(s)
            kern.update_outputs()
            phi = kinematics.link_angles(q)
            P = kinematics.points(s.x_b, phi, p.link_length)[1:]
            yield s, phi, P, contact.frame(model.centerline, P, phi, p.R_c, p.R_v)


@pytest.mark.parametrize("fillet", [0.0, 4e-4], ids=["vertices", "fillets"])
def test_tapered_wall_frame_at_swept_points(fillet):
    """The kernel's wall frame (n, t), the centerline's tangent and |f_n| at the link ends
    of straight chains swept across a tapered polyline's corners equal contact.frame and
    normal_force's, on segments, in the vertices' regions (m = 0 there) and on the arcs
    of rounded corners, where m carries ds/dx; the sweep does press there."""
    from catheter_physics import contact, vessel
    from catheter_physics.kernel import implicit as k
    params = cp.Params(n_links=20, fillet_radius=fillet, **TAPER_POLY)
    model = cp.build_model(params)
    cl, u = model.centerline, cp.Inputs(K_v=32 * N)
    kern = compiled.Compiled(model)
    kern.set_inputs(u)
    seen = set()
    # chains along angle q1 through the corners
    for _, phi, P, fr in swept_chains(kern, model, (-0.12, 0.0, 0.12, 0.3), np.linspace(-1e-3, 1e-3, 101)):
        f, _ = contact.normal_force(fr, u.K_v)
        wk = kern.wk
        for row, ref in ((k.W_NX, fr.n[:, 0]), (k.W_NY, fr.n[:, 1]), (k.W_TX, fr.t[:, 0]), (k.W_TY, fr.t[:, 1]),
                         (k.W_TCX, fr.tc[:, 0]), (k.W_TCY, fr.tc[:, 1])):
            assert np.allclose(wk[row], ref, rtol=0, atol=1e-13)
        assert np.allclose(wk[k.W_F], f, rtol=1e-12, atol=0)
        assert np.array_equal(kern.out[k.O_HEAD + params.n_links:k.O_HEAD + 2 * params.n_links], wk[k.W_F])
        _, s_, _, _, rate = vessel.nearest(cl, P, rate=True)
        pressed = (fr.delta > 0) & (vessel.radius_slope(cl, s_) != 0)
        seen |= {"vertex" if r == 0 else ("segment" if r == 1 else "arc") for r in rate[pressed]}
        if fr.grad is not None:
            seen |= {"inclined"} if np.any(pressed & (fr.grad > 1)) else set()
    assert seen >= ({"vertex", "segment", "inclined"} if fillet == 0 else {"arc", "segment", "inclined"})


def test_polyline_vessel():
    from catheter_physics import vessel
    pts, table = vessel.load_polyline_csv(ROOT / "models" / "vessels" / "tortuous.csv")
    params = cp.Params(n_links=30, geometry="polyline", polyline=tuple(map(tuple, pts)), radius_table=table,
                       R_v=float(table[0][1]) if table else 1e-3)
    compare(params, lambda i, t: (cp.Inputs(K_v=32 * N, v_proximal=4e-3 if i < 150 else -4e-3), 1e-3), 250)


def test_polyline_escape_past_the_end():
    """The tip leaves the modelled vessel (vessel.beyond_end > 0): the end ray continues it."""
    params = cp.Params(n_links=20, geometry="polyline", polyline=((0.0, 0.0), (1.2e-3, 0.0), (1.8e-3, 2e-4)), R_v=6e-4)
    _, hist = compare(params, const(cp.Inputs(K_v=8 * N, v_proximal=5e-3)), 200)
    assert hist[-1][1]["vessel.beyond_end"] > 0


def fuzz_sequence(seed=0, steps=40):
    """Seeded sequences in the spirit of the FMU fuzz test: the valid values of
    tests/test_robustness.py's VALUES and STEPS, changed at random steps. Returns the
    Params (a random bend angle) and [(Inputs, dt)] per step."""
    rng = np.random.default_rng(seed)
    values = {"v_proximal": [-3e-3, -1e-3, 0.0, 1e-3, 3e-3], "K_v": [0.0, 1e4, 1e6, 3.16e7],
              "mu_s0": [0.05, 0.1, 0.3], "mu_d0": [0.0, 0.02, 0.04]}
    seq, u, dt = [], cp.Inputs(K_v=1e6), 1e-3
    for _ in range(steps):
        if rng.random() < 0.4:
            name = rng.choice(sorted(values))
            u = u.replace(**{name: float(rng.choice(values[name]))})
            if u.mu_d0 > u.mu_s0:
                u = u.replace(mu_d0=u.mu_s0)
        if rng.random() < 0.3:
            dt = float(rng.choice([1e-4, 1e-3, 5e-3, 2e-2]))
        seq.append((u, dt))
    return cp.Params(alpha=float(rng.uniform(-0.4, 0.4))), seq


@pytest.mark.parametrize("seed", range(6))
def test_random_input_and_step_sequences(seed, reference_on_kernel_lu):
    params, seq = fuzz_sequence(seed)
    compare(params, lambda i, t: seq[i], len(seq))


@pytest.mark.parametrize("n", [7, 128, 129, 200, 1000, 4097, 10007])
def test_pairwise_sums_are_numpys(n):
    """The kernel's sums (F_x, the output totals) are numpy's add.reduce bit for bit, on
    its preallocated stack rows for n > 128 (the FMU at 1000 links takes that path)."""
    a = np.random.default_rng(n).normal(size=n) * np.logspace(-8, 8, n)
    pw = np.zeros((4, n))
    assert kimp._pairwise(a, n, pw) == np.add.reduce(a)


def test_halved_sub_steps(monkeypatch):
    """Sub-steps the solver halves (a 0.2 m/s insertion into a stiff bend with 20 ms
    sub-steps: halved up to 3 times, several halves solved in turn): the kernel takes the
    reference's halves in the reference's order. The motion (the base driven 4 mm past
    the bend per step) is one the validity guard refuses (stepper.check_valid), so the
    two solvers are compared below it: implicit.advance and the kernel's advance."""
    depths = []
    halve = implicit._advance_interval

    def counted(model, s, u, h, depth):
        depths.append(depth)
        return halve(model, s, u, h, depth)
    monkeypatch.setattr(implicit, "_advance_interval", counted)
    u = cp.Inputs(v_proximal=0.2, K_v=3.16e7)
    model = cp.build_model(cp.Params(n_links=10, max_substep=0.02, alpha=0.4, x_bend=10 * 1e-4))
    kern = compiled.Compiled(model)
    kern.set_inputs(u)
    s = cp.initial_state(model)
    kern.load(s)
    ref, ker = [], []
    for _ in range(40):
        s = implicit.advance(model, s, u, 0.02)
        assert kimp.advance(kern.par, kern.geo, kern.st, kern.wk, kern.lu, kern.rhs, kern.piv, 0.02) == 0
        kern._s = None
        ref.append(s)
        ker.append(kern.state())
    assert [x.mode.tolist() for x in ref] == [x.mode.tolist() for x in ker]
    assert [x.jammed for x in ref] == [x.jammed for x in ker]
    q_scale = max(np.max(np.abs(x.q)) for x in ref)
    for name in STATE + ("t", "x_b", "F_x"):
        a, b = (np.array([np.atleast_1d(getattr(x, name)) for x in h]) for h in (ref, ker))
        scale = q_scale / 0.02 if name == "qd" else np.max(np.abs(a))
        assert np.max(np.abs(a - b)) <= RTOL * scale, name
    assert max(depths) >= 3   # halves solved at depths 1-3 in turn, not only failures


def test_unimplemented_parameters_are_refused_with_a_reason(monkeypatch, caplog):
    assert compiled.unsupported(cp.Params()) is None
    assert "solver" in compiled.unsupported(cp.Params(solver="paper"))
    assert compiled.unsupported(cp.Params(contact_model=2)) is None
    assert compiled.unsupported(cp.Params(radius_table=((0.0, 6e-4), (1e-3, 5e-4)))) is None   # tapered
    assert compiled.unsupported(cp.Params(radius_table=((0.0, 6e-4), (1e-3, 5e-4)), contact_model=2)) is None
    assert compiled.unsupported(cp.Params(radius_table=((0.0, 6e-4), (1e-3, 6e-4)))) is None
    # a parameter the kernel does not know of (new physics) at a non-default value
    monkeypatch.setattr(compiled, "IMPLEMENTED", compiled.IMPLEMENTED - {"k_t"})
    assert compiled.unsupported(cp.Params()) is None
    why = compiled.unsupported(cp.Params(k_t=2e5))
    assert "Params.k_t" in why and "not implemented" in why
    from catheter_physics import kernel
    model = cp.build_model(cp.Params(k_t=2e5))
    with caplog.at_level("WARNING", logger="catheter_physics.kernel"):
        assert kernel.compiled_for(model) is None
    assert "numpy reference" in caplog.text and "Params.k_t" in caplog.text
    assert kernel.compiled_for(cp.build_model(cp.Params())) is not None
