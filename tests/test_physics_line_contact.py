"""Line contact (contact.model = 2, issue 13): the quadrature's error, the Newton matrix
against finite differences, and what the model must reproduce (straight walls by hand,
equilibrium against an independent solve, the link-end model untouched)."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import forces, friction, kinematics, vessel
from catheter_physics.solvers import implicit

N = cp.N_PER_MM15
DEG = math.pi / 180


def run(params, inputs, steps, dt=1e-3, state=None, v=None):
    model = cp.build_model(params)
    s = cp.initial_state(model) if state is None else state
    out = None
    for i in range(steps):
        s, out = cp.step(model, s, inputs if v is None else inputs.replace(v_proximal=v(i)), dt)
    return model, s, out


def _dense(ab):
    n = ab.shape[1]
    M = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - 6), min(n, i + 7)):
            M[i, j] = ab[6 + i - j, j]
    return M


TAPERED = dict(geometry="polyline", polyline=((0.0, 0.0), (2.0e-3, 0.0), (4.0e-3, 4e-4)), R_v=5.0e-4,
               radius_table=((0.0, 5.3e-4), (2.0e-3, 5.0e-4), (4.04e-3, 5.2e-4)))


def _case(contact_model, law, stop, **geometry):
    """A state in contact and the next step's inputs: (model, u, x_b1, P_old, q_old, phi,
    mode, lam, u_t, h) at a point near, not at, the solution."""
    p = cp.Params(alpha=15 * DEG, x_bend=2e-3, contact_model=contact_model, friction_law=law, **geometry)
    u = cp.Inputs(K_v=32 * N)
    v = (lambda i: 1e-3 if i < 60 else 0.0) if stop else None
    model, s0, _ = run(p, u, 64 if stop else 60, v=v)
    uu = u.replace(v_proximal=0.0 if stop else 1e-3)
    s1, _ = cp.step(model, s0, uu, 1e-3)
    phi0 = kinematics.link_angles(s0.q)
    P_old = kinematics.points(s0.x_b, phi0, p.link_length)[1:]
    rng = np.random.default_rng(7)
    phi = kinematics.link_angles(s1.q) + rng.normal(scale=1e-6, size=p.n_links)
    lam = s1.lam + rng.normal(scale=1e-6, size=p.n_links) * (s1.lam != 0)
    return model, uu, s1.x_b, P_old, s0.q, phi, s1.mode, lam, s0.u_t, 1e-3


@pytest.mark.parametrize("contact_model, law, stop, geometry", [
    (2, "ikuta", False, {}), (2, "ikuta", True, {}), (2, "coulomb", False, {}), (2, "coulomb", True, {}),
    (1, "ikuta", False, {}), (1, "ikuta", True, {}),
    (2, "ikuta", False, TAPERED), (1, "ikuta", False, TAPERED), (2, "ikuta", True, TAPERED)])
def test_newton_matrix_matches_finite_differences(contact_model, law, stop, geometry):
    """The banded Newton matrix times a direction (dphi, dlam) and the displacements and
    force sums it implies reproduces the central differences of the moment balance and of
    the friction constraints; its kinematic and force-sum rows close to round-off. Cases:
    the paper's kink, and a tapered polyline (radius table: the wall normal tilts)."""
    model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h = _case(contact_model, law, stop, **geometry)
    n, l = phi.size, model.p.link_length
    R, ev, N0, matrix = implicit.residual(model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h)
    assert np.sum(ev.active) >= 3
    if stop and law == "ikuta":
        assert np.sum(ev.mult) >= 3                       # multiplier rows are exercised
    rng = np.random.default_rng(1)
    dphi, dlam = rng.normal(size=n), rng.normal(size=n) * ev.mult * 1e-3
    eps = 1e-7

    def at(sign):
        ph, la = phi + sign * eps * dphi, lam + sign * eps * dlam
        R, e, N, _ = implicit.residual(model, u, x_b1, P_old, q_old, ph, mode, la, u_t, h)
        return R, e.c, N, kinematics.points(x_b1, ph, l)[1:], e.stick
    (Rp, cp_, Np, Pp, sp), (Rm, cm, Nm, Pm, sm) = at(1), at(-1)
    # the coulomb law switches between stick and slide inside a solve (not by mode): a
    # link that the differences straddle has no derivative there; leave its rows out
    ok = np.ones(n, bool) if sp is None else (sp == sm) & (sp == ev.stick)
    assert np.sum(~ok) <= 2
    x = np.zeros(6 * n)
    x[0::6], x[5::6] = dphi, dlam
    x[1::6], x[2::6] = ((Pp - Pm) / (2 * eps)).T
    x[3::6], x[4::6] = ((Np - Nm) / (2 * eps)).T
    y = _dense(matrix()) @ x
    dR, dc = (Rp - Rm) / (2 * eps), (cp_ - cm) / (2 * eps)
    scale = np.max(np.abs(dR))
    assert np.max(np.abs(y[0::6] - dR)[ok]) <= 1e-6 * scale
    for r in (1, 2):
        assert np.max(np.abs(y[r::6])) <= 1e-6 * np.max(np.abs(np.abs(x[1::6]) + np.abs(x[2::6])))
    for r in (3, 4):
        assert np.max(np.abs(y[r::6])[ok]) <= 1e-6 * np.max(np.abs(x[3::6]) + np.abs(x[4::6]))
    m = ev.mult
    if np.any(m):
        assert np.max(np.abs(y[5::6][m] - dc[m])) <= 1e-6 * np.max(np.abs(dc[m])) + 1e-12
    assert np.allclose(y[5::6][~m], dlam[~m], atol=1e-15)


def _reference_line_force(model, u, x_b, phi, k, nodes=20001):
    """Link k's normal force resultant and first moment by a dense trapezoidal sum."""
    p, l = model.p, model.p.link_length
    pts = kinematics.points(x_b, phi, l)
    a = np.linspace(0, 1, nodes)
    X = pts[k + 1] - (a * l)[:, None] * np.array([math.cos(phi[k]), math.sin(phi[k])])
    fr = cp.contact.frame(model.centerline, X, np.full(nodes, phi[k]), p.R_c, p.R_v)
    f = u.K_v / p.l_ref * np.maximum(fr.delta, 0) ** 1.5
    w = np.full(nodes, l / (nodes - 1)); w[[0, -1]] /= 2
    Fv = -(w * f)[:, None] * fr.n
    return Fv.sum(axis=0), (a[:, None] * Fv).sum(axis=0)


def test_quadrature_error_on_straight_wall_front_and_kink():
    """2 x LINE_NODES-point Gauss-Legendre against a dense trapezoidal sum (20001 nodes), for
    one 0.5 mm link: on the inclined straight wall with delta linear and > 0 (10 -> 19
    um), across the contact front (10 -> -7 um) and across the kink. Bounds are the
    measured errors rounded up (printed with -s)."""
    alpha = 15 * DEG
    model = cp.build_model(cp.Params(alpha=alpha, x_bend=2e-3, contact_model=2, n_links=1,
                                     link_length=5e-4))
    u = cp.Inputs(K_v=32 * N)
    x_wall = 2e-3 + 1e-5 / math.sin(alpha)            # base 10 um into the inclined wall
    # measured (force, moment): straight 7e-11, 8e-10; front 9e-4, 4e-4; kink 5e-3, 3e-2
    # (this link crosses the centerline itself beyond the kink, where delta = |side| has
    # a corner that no split removes)
    cases = {"straight": (x_wall, alpha - 1 * DEG, 1e-8), "front": (x_wall, alpha + 2 * DEG, 2e-3),
             "kink": (1.8e-3, 0.05, 5e-2)}
    errors = {}
    for name, (x_b, phi, tol) in cases.items():
        phi = np.array([phi])
        F_ref, H_ref = _reference_line_force(model, u, x_b, phi, 0)
        _, fr, fw, _, arm, _ = forces.line_nodes(model, u, x_b, phi)
        Fv = -(fw[0][:, None] * fr.n)
        F, H = Fv.sum(axis=0), (arm[0][:, None] * Fv).sum(axis=0)
        assert np.linalg.norm(F_ref) > 0, name
        errors[name] = (float(np.linalg.norm(F - F_ref) / np.linalg.norm(F_ref)),
                        float(np.linalg.norm(H - H_ref) / np.linalg.norm(H_ref)))
        assert max(errors[name]) < tol, (name, errors)
    print("line quadrature relative errors (force, moment):", errors)


def test_defaults_reproduce_the_paper_scenario_regression_golden():
    """Regression check (not a validation: models/reference was written by this code):
    with contact.model 1, catheter.EI 0 and no fillet, the paper scenario ET 15 deg gives
    the committed outputs to their 12 printed digits (proximal.F_x to 1e-9: the golden's
    own difference from this code before issue 13, measured 5.9e-10; bitwise unchanged
    against that code on 7 scenarios, by a before/after script)."""
    import csv
    from pathlib import Path
    ref = Path(__file__).resolve().parents[1] / "models" / "reference" / "paper_ET_a15.csv"
    rows = list(csv.DictReader(open(ref)))
    model = cp.build_model(cp.Params(alpha=15 * DEG, x_bend=2e-3, R_v=5e-4))
    s = cp.initial_state(model)
    u = cp.Inputs(K_v=32 * N)
    tol = {"tip.x": 1e-11, "tip.y": 1e-11, "proximal.F_x": 1e-9, "contact.F_n": 1e-11, "contact.F_t": 1e-11}
    worst = dict.fromkeys(tol, 0.0)
    for row in rows[1:]:
        s, out = cp.step(model, s, u, 1e-3)
        for k in tol:
            r = float(row[k])
            if abs(r) > 1e-12:
                worst[k] = max(worst[k], abs(out[k] - r) / abs(r))
    assert len(rows) == 401 and all(worst[k] < tol[k] for k in tol), worst


def test_line_contact_on_a_straight_wall_matches_the_integral_by_hand():
    """A link pressed parallel into a straight wall by delta carries (K_v / l_ref) delta^1.5 l
    at its middle (centre of pressure at a_c = 1/2), with kinetic friction mu_d of it."""
    alpha = 15 * DEG
    model = cp.build_model(cp.Params(alpha=alpha, x_bend=2e-3, contact_model=2, n_links=1,
                                     link_length=5e-4))
    u = cp.Inputs(K_v=32 * N)
    d = 1e-5
    x_b = 2e-3 + d / math.sin(alpha)
    phi = np.array([alpha])
    P = kinematics.points(x_b, phi, 5e-4)[1:]
    ev = forces.evaluate(model, u, x_b, phi, P - [1e-6, 0.0], phi, np.array([friction.KINETIC_POS], np.int8),
                         np.zeros(1), np.zeros(1))
    assert ev.f[0] == pytest.approx(u.K_v / 1e-4 * d ** 1.5 * 5e-4, rel=1e-12)
    assert ev.arm[0] == pytest.approx(0.5, rel=1e-12)
    assert ev.g[0] == pytest.approx(-0.04 * ev.f[0], rel=1e-12)
    assert forces.line_energy(model, u, x_b, phi) == pytest.approx(0.4 * u.K_v / 1e-4 * d ** 2.5 * 5e-4, rel=1e-12)


def test_line_contact_refuses_the_explicit_solver_and_bad_values():
    for kw, name in [({"contact_model": 2, "solver": "paper"}, "contact.model"),
                     ({"contact_model": 3}, "contact.model"), ({"l_ref": 0.0}, "contact.l_ref"),
                     # corners 1 mm apart cannot both be rounded with 5 mm arcs at 30 deg
                     ({"geometry": "polyline", "polyline": ((0, 0), (3e-3, 0), (4e-3, 0.5e-3), (5e-3, 0.5e-3)),
                       "fillet_radius": 5e-3}, "vessel.fillet_radius")]:
        with pytest.raises(cp.ModelError) as e:
            cp.build_model(cp.Params(**kw))
        assert e.value.name == name


def test_fillet_radius_on_the_bend_is_the_arc_geometry():
    a = run(cp.Params(alpha=15 * DEG, fillet_radius=1e-3), cp.Inputs(K_v=32 * N), 50)[2]
    b = run(cp.Params(alpha=15 * DEG, fillet_radius=1e-3, geometry="arc"), cp.Inputs(K_v=32 * N), 50)[2]
    c = run(cp.Params(alpha=15 * DEG), cp.Inputs(K_v=32 * N), 50)[2]
    assert a["tip.y"] == b["tip.y"] and a["proximal.F_x"] == b["proximal.F_x"]
    assert abs(a["proximal.F_x"] - c["proximal.F_x"]) > 1e-3 * abs(c["proximal.F_x"])


def test_tapered_wall_normal_and_force_by_hand():
    """A straight vessel whose radius grows linearly (slope 0.05): the wall is the line
    y = R(x); the force acts along its normal, with |f_n| = K_v delta^1.5 sqrt(1 + m^2)
    for the radial penetration delta: minus the gradient of 0.4 K_v delta^2.5 (finite
    differences)."""
    m = 0.05
    cl = vessel.bend(5e-3, 0.0, radius_table=((0.0, 6e-4), (4e-3, 6e-4 + 4e-3 * m)))
    R_c, K = 5e-4, 32 * N
    P = np.array([[2e-3, 6e-4 + 2e-3 * m - R_c + 1e-5]])                  # radially 10 um in
    fr = cp.contact.frame(cl, P, np.zeros(1), R_c, 6e-4)
    c = 1 / math.sqrt(1 + m * m)
    assert fr.delta[0] == pytest.approx(1e-5, rel=1e-9)
    assert np.allclose(fr.n[0], c * np.array([-m, 1.0]), atol=1e-15)
    assert np.allclose(fr.t[0], c * np.array([1.0, m]), atol=1e-15)
    f, fp = cp.contact.normal_force(fr, K)
    F = -f[0] * fr.n[0]
    V = lambda Q: 0.4 * K * max(cp.contact.frame(cl, Q, np.zeros(1), R_c, 6e-4).delta[0], 0) ** 2.5
    e = 1e-10
    grad = np.array([(V(P + e * d) - V(P - e * d)) / (2 * e) for d in np.eye(2)[:, None, :]])
    assert np.allclose(F, -grad, rtol=1e-6)
    # and fp is |f_n|'s rate along n
    dfn = (cp.contact.normal_force(cp.contact.frame(cl, P + e * fr.n, np.zeros(1), R_c, 6e-4), K)[0][0]
           - cp.contact.normal_force(cp.contact.frame(cl, P - e * fr.n, np.zeros(1), R_c, 6e-4), K)[0][0]) / (2 * e)
    assert dfn == pytest.approx(fp[0], rel=1e-6)


def test_line_contact_converges_in_n_where_link_end_points_do_not():
    """Issue 13: at fixed length 2 mm (l = 2 mm / n) with catheter.EI, the paper's kink,
    ET, 0.1 s: with line contact the successive differences of tip.y and proximal.F_x
    shrink >= 1.7x per doubling of n (measured 4.0x, 6.9x and 4.8x, 6.9x); with the
    paper's contact points F_x does not converge (it grows with n: more contact points,
    more stiffness)."""
    def final(cm, n):
        model = cp.build_model(cp.Params(n_links=n, link_length=2e-3 / n, alpha=15 * DEG, x_bend=2e-3,
                                         contact_model=cm, EI=8.9e-7))
        out = run(model.p, cp.Inputs(K_v=32 * N), 50, dt=2e-3)[2]
        return out["tip.y"], out["proximal.F_x"]
    line = np.array([final(2, n) for n in (10, 20, 40, 80)])
    d = np.diff(line, axis=0)
    assert np.all(np.abs(d[:-1] / d[1:]) >= 1.7), d
    points = np.array([final(1, n) for n in (10, 20, 40, 80)])[:, 1]
    assert points[3] > 2 * points[1]                       # F_x at n = 80 vs 20: 39 vs 17 mN


@pytest.mark.parametrize("geometry", [{"alpha": 15 * DEG, "x_bend": 2e-3}, TAPERED,
                                      {"alpha": 15 * DEG, "x_bend": 2e-3, "fillet_radius": 1e-3}],
                         ids=["kink", "tapered polyline", "fillet"])
@pytest.mark.parametrize("contact_model", [1, 2])
def test_wall_forces_are_the_gradient_of_the_wall_energy(geometry, contact_model):
    """Frictionless, the wall's generalized forces on the link angles, l u'_k . (N_k - H_k),
    are minus the derivatives of forces.line_energy (finite differences): the forces are
    conservative and the energy is theirs (the validation's energy balances use it). The
    line model's forces are the quadrature of the force density at its nodes, whose split
    at a kink's bisector moves with the link: the energy's quadrature then differs from
    their potential by its quadrature error's change (measured 7.5e-5 and 2.7e-4 of the
    largest force with a kink, 1e-6 or less without one)."""
    p = cp.Params(contact_model=contact_model, **geometry)
    u = cp.Inputs(K_v=32 * N, mu_s0=0.0, mu_d0=0.0)
    model, s, _ = run(p, u, 60)
    phi = kinematics.link_angles(s.q)
    n, l = phi.size, p.link_length
    ev = forces.evaluate(model, u, s.x_b, phi, kinematics.points(s.x_b, phi, l)[1:], phi,
                         np.zeros(n, np.int8), np.zeros(n), np.zeros(n))
    Nk = np.cumsum(ev.F[::-1], axis=0)[::-1]
    du = np.stack((-np.sin(phi), np.cos(phi)), axis=1)
    Q = l * np.einsum("ij,ij->i", du, Nk - (ev.H if contact_model == 2 else 0.0))
    eps = 1e-8
    dV = np.array([(forces.line_energy(model, u, s.x_b, phi + eps * e)
                    - forces.line_energy(model, u, s.x_b, phi - eps * e)) / (2 * eps) for e in np.eye(n)])
    assert np.max(np.abs(Q)) > 0
    kinked = contact_model == 2 and model.kinks[0].size > 0
    assert np.max(np.abs(Q + dV)) <= (5e-4 if kinked else 2e-6) * np.max(np.abs(Q))
