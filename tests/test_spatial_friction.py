"""3D friction at the point contacts (spatial/friction.py, design-3d §2.6): the one-point
law's derivatives against finite differences in every mode, the slip from translation
and spin against its definition, and the mode decision as the planar one's in the plane."""
import math

import numpy as np
import pytest

from catheter_physics import friction as planar
from catheter_physics.spatial import friction
from spatial_util import step_beside_planar

RNG = np.random.default_rng(2026)


E = np.array([0.6, -0.8])     # a kinetic direction


def law(mode, f, v, lam, mu_d=0.04, e=E):
    F2, dF, c, dc = np.zeros(2), np.zeros((2, 5)), np.zeros(2), np.zeros((2, 6))
    mult = friction.point_law(mode, f, np.asarray(v, float), np.asarray(lam, float), e, mu_d, F2, dF, c, dc)
    return mult, F2, dF, c, dc


@pytest.mark.parametrize("mode", [friction.KINETIC, friction.STATIC, friction.HOLD, friction.FREE])
def test_point_law_derivatives_against_finite_differences(mode):
    for _ in range(50):
        f = RNG.uniform(1e-3, 0.2)
        v = RNG.normal(size=3) * 1e-6
        lam = RNG.normal(size=2) * 1e-2
        _, F2, dF, c, dc = law(mode, f, v, lam)
        x = np.concatenate((v, [f], lam))           # (v_n, v_t1, v_t2, f, lam1, lam2)
        fd_F, fd_c = np.zeros((2, 6)), np.zeros((2, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = 1e-6 * max(abs(x[j]), 1e-9)
            hp, hm = x + e, x - e
            lp, lm = law(mode, hp[3], hp[:3], hp[4:]), law(mode, hm[3], hm[:3], hm[4:])
            fd_F[:, j] = (lp[1] - lm[1]) / (2 * e[j])
            fd_c[:, j] = (lp[3] - lm[3]) / (2 * e[j])
        dF6 = np.zeros((2, 6))
        dF6[:, 1:] = dF                             # F2 does not depend on v_n
        scale_F = max(np.max(np.abs(dF6)), 1e-300)
        assert np.max(np.abs(fd_F - dF6)) <= 1e-6 * scale_F, (fd_F, dF6)
        assert np.max(np.abs(fd_c - dc)) <= 1e-6 * max(np.max(np.abs(dc)), 1.0), (fd_c, dc)


def test_kinetic_force_lies_on_the_cone_against_the_slip_or_its_direction():
    """Against the slip where the point slips along its held direction e, else against e."""
    for _ in range(50):
        f, v = RNG.uniform(1e-3, 0.2), RNG.normal(size=3) * 1e-6
        e = RNG.normal(size=2)
        e /= np.linalg.norm(e)
        mult, F2, *_ = law(friction.KINETIC, f, v, np.zeros(2), mu_d=0.04, e=e)
        assert not mult
        assert abs(np.linalg.norm(F2) - 0.04 * f) <= 1e-15
        d = v[1:] / np.linalg.norm(v[1:]) if v[1:] @ e > 0 else e
        assert abs(F2 @ d + 0.04 * f) <= 1e-15


def test_kinetic_direction_follows_the_slip_or_turns_against_the_load():
    e = np.array([1.0, 0.0])
    assert friction.next_direction(friction.KINETIC, friction.KINETIC, np.array([0, 3e-6, 4e-6]), np.zeros(2), e)
    assert np.allclose(e, [0.6, 0.8], rtol=0, atol=1e-15)
    assert not friction.next_direction(friction.KINETIC, friction.KINETIC, np.array([0, 3e-6, 4e-6]), np.zeros(2), e)
    assert not friction.next_direction(friction.STATIC, friction.KINETIC, np.zeros(3), np.array([0.0, 2e-3]), e)
    assert np.array_equal(e, [0.0, -1.0])


def test_static_constraint_is_the_force_collinear_with_minus_the_slip():
    """|f_n| v_t + v_n lam = 0 is Appendix A.1: lam = -|f_n| v_t/v_n."""
    f, v = 0.05, np.array([2e-6, 3e-8, -4e-8])
    lam = -f * v[1:] / v[0]
    mult, F2, _, c, _ = law(friction.STATIC, f, v, lam)
    assert mult and np.array_equal(F2, lam) and np.max(np.abs(c)) <= 1e-22


def test_slip_is_translation_plus_spin_at_the_surface():
    for _ in range(20):
        n = RNG.normal(size=3)
        n /= np.linalg.norm(n)
        t = np.cross(n, RNG.normal(size=3))
        t /= np.linalg.norm(t)
        d3 = RNG.normal(size=3)
        d3 /= np.linalg.norm(d3)
        dp, spin, R_c = RNG.normal(size=3) * 1e-6, RNG.normal() * 1e-3, 5e-4
        v = np.zeros(3)
        friction.slip(dp, spin, d3, n, t, R_c, v)
        # the surface point p + R_c n turned about the link's axis by spin (Rodrigues), moved by dp
        r = R_c * n
        turned = r * math.cos(spin) + np.cross(d3, r) * math.sin(spin) + d3 * (d3 @ r) * (1 - math.cos(spin))
        w = dp + (turned - r)
        c = np.cross(t, n)
        assert np.allclose(v, [n @ w, t @ w, c @ w], rtol=0, atol=abs(spin) ** 2 * R_c * 2)


@pytest.mark.parametrize("mode", [planar.FREE, planar.STATIC, planar.KINETIC_POS, planar.HOLD])
def test_mode_decision_in_the_plane_is_the_planar_ones(mode):
    """In the plane (v_t2 = 0, lam2 = 0) with the planar point sliding forward or its
    multiplier pushing back (lam < 0): the planar next_mode's answer."""
    for _ in range(200):
        f = RNG.uniform(1e-3, 0.1)
        vn, vt = RNG.normal() * 1e-6, abs(RNG.normal()) * 1e-6 * RNG.choice([1e-9, 1e-2, 1, 1e2])
        lam = -abs(RNG.normal()) * 0.1 * f
        want = planar.next_mode(mode, vn, vt, lam, f, 0.08, 0.04)
        got = friction.next_mode(mode, f, np.array([vn, vt, 0.0]), np.array([lam, 0.0]), np.array([1.0, 0.0]),
                                 0.08, 0.04)
        assert got == want


def test_contact_angle_is_the_planar_one():
    a = 0.3
    d3, n = np.array([math.cos(a), math.sin(a), 0.0]), np.array([0.0, 1.0, 0.0])
    assert abs(friction.contact_angle(d3, n) - a) <= 1e-15


def _reduction(set_name, steps):
    """The paper scenario (Table 1 chain, n = 20, R_v = R_c, alpha = 12 deg, x_bend = n l)
    with a friction set (models/parameters/<set>.ssv), pushed at 1 mm/s, held, then
    pulled back: the planar implicit solver (numpy reference) and the 3D rod side by side,
    the 3D rod's friction checked against its cone at every contact of every step."""
    import catheter_physics as cp
    from pathlib import Path
    from catheter_physics import params
    from catheter_physics import spatial
    from catheter_physics.spatial import vessel

    alpha = math.radians(12.0)
    ssv = params.read_ssv(Path(__file__).parents[1] / "models" / "parameters" / f"{set_name}.ssv")
    mu = {k.split(".")[1]: v for k, v in ssv.items() if k.startswith("vessel.mu")}
    p2 = cp.Params(n_links=20, alpha=alpha)
    m = cp.build_model(p2)
    rod = spatial.Rod(spatial.Params(n_links=20), vessel.bend(m.x_bend, alpha, 0.0, 0.0, R_v=p2.R_v))
    s = cp.initial_state(m)
    worst_p = worst_F = F_max = 0.0
    modes, steps_differ, jammed = set(), 0, 0
    for k, v in enumerate([1e-3] * steps[0] + [0.0] * steps[1] + [-1e-3] * steps[2]):
        u2 = cp.Inputs(K_v=ssv["vessel.K_v"], v_proximal=v, **mu)
        rod.set_inputs(spatial.Inputs(K_v=ssv["vessel.K_v"], v_proximal=v, **mu))
        s, out, dp = step_beside_planar(m, s, u2, rod)
        worst_p = max(worst_p, dp)
        F_max = max(F_max, abs(s.F_x))
        # the cone: static |F_t| <= mu_s |f_n|, held <= mu_d |f_n|, kinetic = mu_d |f_n|
        f_n, f_t = out["contact.f_n"], out["contact.f_t_abs"]
        mu_s, mu_d = out["contact.mu"].T
        on = f_n > 0
        kin = on & (rod.mode == friction.KINETIC)
        assert np.all(np.abs(f_t[kin] - mu_d[kin] * f_n[kin]) <= 1e-12 * f_n[kin])
        st = on & (rod.mode == friction.STATIC)
        assert np.all(f_t[st] <= mu_s[st] * f_n[st] * (1 + 1e-9))
        hd = on & (rod.mode == friction.HOLD)
        assert np.all(f_t[hd] <= mu_d[hd] * f_n[hd] * (1 + 1e-9))
        same = np.array_equal(np.where(on, rod.mode, 0),
                              np.where(on, np.where(s.mode == planar.KINETIC_NEG, planar.KINETIC_POS, s.mode), 0))
        steps_differ += not same
        if same and not s.jammed:    # equal, consistent modes: the same equations, the same forces
            worst_F = max(worst_F, abs(out["proximal.F_x"] - s.F_x))
        jammed += s.jammed > 0
        modes.update(rod.mode[on].tolist())
    return worst_p, worst_F, F_max, modes, steps_differ, jammed


@pytest.mark.slow
@pytest.mark.parametrize("set_name", ["ET", "EE"])
def test_planar_reduction_with_friction_matches_the_planar_solver(set_name):
    """Both friction sets with points kinetic (push, pull), static and held (the stop),
    180 steps of 1 ms. Measured: points 7.8e-15 m (ET), 5.6e-15 m (EE) apart, z exactly
    0; proximal.F_x within 4.3e-13 (ET), 6.8e-10 (EE) of its largest value on the steps with the same
    consistent modes at every point (ET 161 of 180, EE 162: the others are the steps where
    the planar solver's modes cycle at the stop, near rest, and are settled (`jammed`, 2
    and 9 steps), and those after them while the held points' forces, statically
    indeterminate, stay as settled; the points still agree)."""
    worst_p, worst_F, F_max, modes, differ, jammed = _reduction(set_name, (120, 20, 40))
    assert worst_p <= 1e-12 and worst_F <= 1e-8 * F_max, (worst_p, worst_F / F_max, differ, jammed)
    assert differ <= 0.15 * 180
    assert {friction.KINETIC, friction.STATIC} <= modes or {friction.KINETIC, friction.HOLD} <= modes, modes


def _capstan(v, omega, steps=40):
    """design-3d V5: straight 5 mm / a 20 mm arc through 90 deg / straight 5 mm, R_c = 0.5
    mm, R_v = R_c + 5 um, K_v = 1.01e6, mu_s = mu_d = 0.08, EI = 1e-8, l = 0.5 mm (60
    links, threaded), a dead 0.1 N pull at the tip along the distal leg, then the base
    driven at v (m/s) and omega (rad/s). GJ = 1e-4 N m^2 (**choice**: the closed forms do
    not depend on GJ; at the default EI/1.3 the drive winds the catheter ~12 rad before it
    slips, thousands of steps, and the first spun step does not converge: not done)."""
    from catheter_physics import spatial
    from catheter_physics.spatial import vessel
    R_c, mu, F_tip, L_arc, L_s, l = 5e-4, 0.08, 0.1, 20e-3, 5e-3, 5e-4
    R = L_arc / (math.pi / 2)
    geo = vessel.bend(L_s + R, math.pi / 2, R, 0.0, R_v=R_c + 5e-6)
    p = spatial.Params(n_links=60, link_length=l, EI=1e-8, GJ=1e-4, R_c=R_c, start=2, damping=0.0)
    load = dict(K_v=1.01e6, F_ext=(0.0, F_tip, 0.0))
    rod = spatial.Rod(p, geo, spatial.Inputs(v_proximal=0.0, **load))
    rod.set_inputs(spatial.Inputs(v_proximal=v, omega_proximal=omega, mu_s0=mu, mu_d0=mu, **load))
    for _ in range(steps):
        rod.step(1e-3)
    return dict(spatial.outputs(rod), rod=rod)


@pytest.mark.slow
@pytest.mark.parametrize("v, omega, F_b, M_b", [(-1e-3, 0.0, 0.11339, 0.0), (-1e-3, 2.0, 0.10929, 4.65e-6),
                                               (0.0, 2.0, 0.1, 6.283e-6)])
def test_capstan_with_rotation(v, omega, F_b, M_b):
    """design-3d V5 (torque and drag in a soft string): F_b = F_tip exp(mu Theta cos psi),
    tan psi = omega R_c/|v|, M_b = R_c tan psi (F_b - F_tip), at v = 0 the pure friction
    torque mu R_c F_tip Theta; all within 2 %. Measured after 40 steps of 1 ms: |F_x| =
    0.113389, 0.109275, 0.099979 N; |M_x| = 0, 4.632e-6, 6.259e-6 N m (the closed forms'
    0.113390, 0.109293, 0.1; 0, 4.646e-6, 6.283e-6), every point in contact kinetic; the
    friction torque contact.M_t = -proximal.M_x."""
    psi = math.atan2(omega * 5e-4, abs(v))
    closed = 0.1 * math.exp(0.08 * math.pi / 2 * math.cos(psi))
    assert abs(closed - F_b) <= 5e-5 * F_b                       # the design note's numbers (5 digits)
    out = _capstan(v, omega)
    on = out["contact.f_n"] > 0
    assert np.all(out["contact.mode"][on] == friction.KINETIC) and on.sum() >= 30
    assert abs(abs(out["proximal.F_x"]) - closed) <= 0.02 * closed
    M_closed = (5e-4 * math.tan(psi) * (closed - 0.1)) if v else 0.08 * 5e-4 * 0.1 * math.pi / 2
    assert abs(M_closed - M_b) <= 2e-3 * max(M_b, 1e-300)
    assert abs(abs(out["proximal.M_x"]) - M_closed) <= 0.02 * M_closed + 1e-12
    assert abs(out["contact.M_t"] + out["proximal.M_x"]) <= 1e-9 * max(abs(out["proximal.M_x"]), 1e-12)


@pytest.mark.parametrize("omega", [0.0, 0.5])
def test_energy_balance_with_friction(omega):
    """design-3d V7 with friction: work.proximal = the change of energy.joints +
    energy.wall + work.damping + work.friction (the friction's dissipation, -F_t . slip
    summed over the steps), to 1e-3 of work.proximal. The spun insertion of
    test_spatial_contact's frictionless balance (a filleted bend turned out of the plane
    by 0.6 rad, 1 mm/s), with mu_s = 0.08, mu_d = 0.04, 600 steps of 1 ms. Measured:
    4.8e-5 (omega 0 and 0.5 rad/s); friction takes about half the drive's work."""
    from catheter_physics import spatial
    from catheter_physics.spatial import vessel
    rod = spatial.Rod(spatial.Params(n_links=20, damping=0.0, max_substep=1e-3),
                      vessel.bend(1.5e-3, math.radians(30), 1e-3, 0.6, R_v=5.02e-4))
    rod.set_inputs(spatial.Inputs(K_v=1011928.8512538814, v_proximal=1e-3, omega_proximal=omega,
                                  mu_s0=0.08, mu_d0=0.04))
    rod.step(1e-3)
    o0 = spatial.outputs(rod)
    fric = 0.0
    for _ in range(600):
        rod.step(1e-3)
        o = spatial.outputs(rod)
        assert o["work.friction"] >= fric - 1e-15      # dissipation only
        fric = o["work.friction"]
    W = o["work.proximal"] - o0["work.proximal"]
    dE = o["energy.joints"] + o["energy.wall"] - o0["energy.joints"] - o0["energy.wall"]
    D = o["work.damping"] - o0["work.damping"] + o["work.friction"] - o0["work.friction"]
    assert o["contact.count"] >= 10 and abs(o["tip.z"]) > 1e-5
    assert o["work.friction"] - o0["work.friction"] > 0.3 * W
    assert abs(W - dE - D) <= 1e-3 * W, (W, dE, D)


@pytest.mark.slow
def test_newton_matrix_with_kinetic_friction_against_finite_differences():
    """The augmented system with friction (11 x 11 blocks) reduced to the rotations against
    central differences of the residual at the same modes and kinetic directions: the spun
    retraction of V5 after 5 steps, every point in contact kinetic, q perturbed out of the
    equilibrium. Compared: the friction's part (with minus without friction). The tangent
    leaves out the spin arm's turn and takes d(spin) = d3 . dphi (docs/model.md 10.7):
    measured 1.8e-3 of the friction part's largest entry."""
    from spatial_util import assemble, base, qexp, qmul, rotation_fd
    o = _capstan(-1e-3, 2.0, steps=5)
    rod = o["rod"]
    n, l = rod.n, rod.p.link_length
    q = np.array([qmul(qexp(RNG.normal(size=3) * 1e-5), qk) for qk in rod.q])
    b = rod.K * rod.theta0
    wall = (rod.geo, rod.hdr[1], rod.p.R_c, rod.K_v, rod.s.copy(), 4 * l)
    fr = rod._fric_arrays

    def parts(qq):
        r1, T1, _ = assemble(base(rod.hdr[2]), qq, rod.K, b, l, F_tip=rod.u[2:5], wall=wall, fric=fr)
        r0, T0, _ = assemble(base(rod.hdr[2]), qq, rod.K, b, l, F_tip=rod.u[2:5], wall=wall)
        return r1 - r0, T1 - T0

    _, T = parts(q)
    fd = rotation_fd(lambda qq: parts(qq)[0], q)
    err = np.max(np.abs(fd - T)) / np.max(np.abs(T))
    assert np.max(np.abs(T)) > 0 and err <= 5e-3, err
