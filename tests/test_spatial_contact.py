"""The 3D rod in a 3D vessel, frictionless point contact (spatial/wall.py): the wall's force
Jacobian and the augmented Newton matrix against finite differences, the planar model's
paper scenario (friction off) reproduced in the plane, and a bend turned by
vessel.bend_plane = beta giving the same solution turned by beta."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import spatial
from catheter_physics.spatial import joints, vessel, wall
from spatial_util import assemble, base, mat, qexp, qmul, rotation_fd, step_beside_planar

RNG = np.random.default_rng(321)
ALPHA = math.radians(12.0)
K_V = 1011928.8512538814   # the ET set (models/parameters/ET.ssv), N/m^1.5


def forces_at(geo, P, K_v=3e4, R_c=5e-4):
    n = P.shape[0] - 1
    F, J, s, d = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros(n), np.zeros(n)
    wall.point_forces(geo, P, R_c, K_v, np.full(n, np.nan), 1e-3, s, F, J, d, np.zeros(vessel.L_SIZE),
                      np.zeros((n, 11)))
    return F, J, d


@pytest.mark.parametrize("kind", ["kink", "arc", "taper"])
def test_wall_force_jacobian_against_finite_differences(kind):
    """Points scattered around the wall of a bend turned out of the plane (beta = 0.3): on
    the legs, at the kink's vertex, on a fillet's arc, on a tapered leg."""
    a = math.radians(40)
    geo = {"kink": lambda: vessel.bend(1e-3, a, 0.0, 0.3, R_v=5.2e-4),
           "arc": lambda: vessel.bend(1e-3, a, 2e-3, 0.3, R_v=5.2e-4),
           "taper": lambda: vessel.bend(1e-3, a, 0.0, 0.3, radius_table=((0, 6e-4), (3e-3, 4e-4)))}[kind]()
    e = np.array([1.0, 0, 0]), np.array([0, math.cos(a), math.sin(a)])
    checked = 0
    for _ in range(300):
        s0 = RNG.uniform(0, 2.5e-3)
        c = np.array([s0, 0, 0]) if s0 < 1e-3 else np.array([1e-3, 0, 0]) + (s0 - 1e-3) * (
            np.array([math.cos(a), math.sin(a) * math.cos(0.3), math.sin(a) * math.sin(0.3)]))
        d = RNG.normal(size=3)
        P = np.vstack((np.zeros(3), c + 5.3e-4 * RNG.uniform(0.95, 1.1) * d / np.linalg.norm(d)))
        F, J, delta = forces_at(geo, P)
        if not delta[0] > 1e-7:
            continue
        h = 1e-10
        fd = np.zeros((3, 3))
        for i in range(3):
            Pp, Pm = P.copy(), P.copy()
            Pp[1, i] += h
            Pm[1, i] -= h
            fd[:, i] = (forces_at(geo, Pp)[0][0] - forces_at(geo, Pm)[0][0]) / (2 * h)
        assert np.max(np.abs(fd - J[0])) <= 1e-6 * np.max(np.abs(J[0])), (P, fd, J[0])
        checked += 1
    assert checked > 50


def planar_pair(n, steps, beta=0.0):
    """The planar paper scenario (Table 1 chain, ET's K_v, alpha = 12 deg, x_bend = n l,
    1 mm/s) with friction off, and the 3D rod in the same bend turned by beta."""
    p2 = cp.Params(n_links=n, alpha=ALPHA)
    m = cp.build_model(p2)
    u2 = cp.Inputs(K_v=K_V, mu_s0=0.0, mu_d0=0.0)
    rod = spatial.Rod(spatial.Params(n_links=n), vessel.bend(m.x_bend, ALPHA, 0.0, beta, R_v=p2.R_v))
    rod.set_inputs(spatial.Inputs(K_v=K_V))
    return m, u2, rod


def test_planar_reduction_in_contact_matches_the_planar_solver():
    """Frictionless, both contact by Eq. 10 at the link ends: 120 steps of 1 ms through the
    kink. Measured: points 4e-15 m apart, F_x within 1.9e-10 of its largest value (1e-8 of
    the step's where F_x is small at the start), z exactly 0."""
    m, u2, rod = planar_pair(20, 120)
    s = cp.initial_state(m)
    worst_p, dF, F_max = 0.0, [], 0.0
    for k in range(120):
        s, out, dp = step_beside_planar(m, s, u2, rod)
        worst_p = max(worst_p, dp)
        dF.append(abs(out["proximal.F_x"] - s.F_x))
        F_max = max(F_max, abs(s.F_x))
    assert worst_p <= 1e-12 and max(dF) <= 1e-8 * F_max, (worst_p, max(dF) / F_max)
    assert s.F_x > 1e-3 and out["contact.F_n"] > 1e-3          # pressed into the bend


@pytest.mark.parametrize("beta", [math.radians(30), math.radians(90)])
def test_bend_plane_rotates_the_solution(beta):
    _, _, rod0 = planar_pair(20, 60)
    _, _, rod1 = planar_pair(20, 60, beta)
    Rx, qx, qxi = mat(qexp([beta, 0, 0])), qexp([beta, 0, 0]), qexp([-beta, 0, 0])
    for _ in range(60):
        rod0.step(1e-3)
        rod1.step(1e-3)
    o0, o1 = spatial.outputs(rod0), spatial.outputs(rod1)
    assert np.max(np.abs(o1["points"] - o0["points"] @ Rx.T)) <= 1e-12 * 20 * 1e-4
    for k in range(20):
        assert np.allclose(mat(rod1.q[k]), mat(qmul(qmul(qx, rod0.q[k]), qxi)), rtol=0, atol=1e-12)
    assert np.allclose([o1["proximal.F_y"], o1["proximal.F_z"]],
                       Rx[1:, 1:] @ [o0["proximal.F_y"], o0["proximal.F_z"]], rtol=1e-9, atol=1e-15)
    assert abs(o1["proximal.F_x"] - o0["proximal.F_x"]) <= 1e-9 * abs(o0["proximal.F_x"])


def test_newton_matrix_in_contact_is_the_residuals_total_derivative():
    """The augmented system reduced to the rotations (its Schur complement) against central
    differences of the residual with the wall's forces recomputed at the moved points: a
    chain pushed into a bend out of the plane, then perturbed out of its equilibrium."""
    n, beta = 8, 0.4
    geo = vessel.bend(8e-4, math.radians(20), 0.0, beta, R_v=5.05e-4)
    rod = spatial.Rod(spatial.Params(n_links=n, K_c=2e-3, damping=0.0), geo)
    rod.set_inputs(spatial.Inputs(K_v=3e5, v_proximal=1e-3))
    for _ in range(300):
        rod.step(1e-3)
    q = np.array([qmul(qexp(RNG.normal(size=3) * 2e-3), qk) for qk in rod.q])
    Kbar = rod.K
    b = rod.K * rod.theta0
    wall_args = (geo, rod.hdr[1], 5e-4, 3e5, rod.s.copy(), 1e-3)
    r, T, _ = assemble(base(0.0), q, Kbar, b, 1e-4, wall=wall_args)
    _, _, d = forces_at(geo, spatial.outputs(rod)["points"], K_v=3e5)
    assert np.sum(d > 0) >= 4                                      # points in contact (6)
    fd = rotation_fd(lambda qq: assemble(base(0.0), qq, Kbar, b, 1e-4, wall=wall_args)[0], q)
    assert np.max(np.abs(fd - T)) <= 1e-6 * np.max(np.abs(T))


@pytest.mark.parametrize("c_j, tol", [(0.0, 1e-6), (1e-8, 1e-5)])
def test_energy_balance_of_a_spun_insertion_into_a_filleted_bend(c_j, tol):
    """design-3d V7, frictionless: work.proximal (the drive's work) = the change of
    energy.joints + energy.wall + work.damping. A smooth (filleted) bend turned out of the
    plane by 0.6 rad, 1 mm/s and 0.5 rad/s, 600 steps of 1 ms, the outputs against an
    independent bookkeeping here (trapezoid of F_x dx_b + M_x dpsi_b, K_v delta^2.5/2.5,
    c_j |dtheta|^2/h). Measured: 3.1e-7 (c_j = 0; 2.2e-8 at 0.5 ms steps), 1.7e-6 with
    c_j = 1e-8 (backward Euler's own dissipation)."""
    n, h = 20, 1e-3
    rod = spatial.Rod(spatial.Params(n_links=n, damping=c_j, max_substep=h),
                      vessel.bend(1.5e-3, math.radians(30), 1e-3, 0.6, R_v=5.02e-4))
    rod.set_inputs(spatial.Inputs(K_v=K_V, v_proximal=1e-3, omega_proximal=0.5))

    def now():
        out = spatial.outputs(rod)
        th = np.empty((n, 3))
        joints.strains(base(rod.hdr[2]), rod.q, th, np.empty(4))
        wall_energy = np.sum(K_V * np.maximum(rod.delta, 0.0) ** 2.5 / 2.5)
        assert abs(out["energy.wall"] - wall_energy) <= 1e-12 * wall_energy
        return out, out["energy.joints"] + wall_energy, th

    rod.step(h)                       # from the first equilibrium on
    out0, E0, th = now()
    W = D = 0.0
    F, M = out0["proximal.F_x"], out0["proximal.M_x"]
    for _ in range(600):
        x0, psi0 = rod.hdr[1], rod.hdr[2]
        rod.step(h)
        out, E1, th1 = now()
        W += 0.5 * (F + out["proximal.F_x"]) * (rod.hdr[1] - x0) + 0.5 * (M + out["proximal.M_x"]) * (rod.hdr[2] - psi0)
        D += c_j * np.sum((th1 - th) ** 2) / h
        th, F, M = th1, out["proximal.F_x"], out["proximal.M_x"]
    assert out["contact.count"] >= 10 and abs(out["tip.z"]) > 1e-5
    assert abs(W - (E1 - E0) - D) <= tol * W, (W, E1 - E0, D)
    work, diss = out["work.proximal"] - out0["work.proximal"], out["work.damping"] - out0["work.damping"]
    assert abs(work - W) <= 1e-12 * W and abs(diss - D) <= 1e-12 * max(D, 1e-300)


def test_a_vessel_the_straight_start_leaves_is_refused():
    with pytest.raises(cp.ModelError, match="leaves the vessel: point p_20 "):
        spatial.Rod(spatial.Params(n_links=20), vessel.bend(5e-4, math.radians(40), 0.0, 0.3, R_v=5.02e-4))
    rod = spatial.Rod(spatial.Params(n_links=20), vessel.bend(2e-3, ALPHA, 0.0, 0.3, R_v=5e-4))
    assert np.all(np.isfinite(rod.s)) and np.all(rod.delta == 0) and np.all(rod.F == 0)


def test_a_step_beyond_the_contact_law_is_refused_and_keeps_the_state():
    """The planar validity guard (contact.too_deep): a soft wall (K_v = 100 N/m^1.5) the
    catheter is pushed through at a 40 deg bend: refused once a penetration passes R_c/2."""
    rod = spatial.Rod(spatial.Params(n_links=20), vessel.bend(2e-3, math.radians(40), 0.0, 0.3, R_v=5e-4))
    rod.set_inputs(spatial.Inputs(K_v=100.0, v_proximal=1e-2))
    with pytest.raises(cp.ValidityError, match="exceeds 50% of catheter.R_c") as err:
        for _ in range(1000):
            before = rod.state()
            rod.step(1e-3)
    assert np.array_equal(rod.state(), before)
    assert "contact.f_n[" in str(err.value) and rod.delta.max() <= 0.5 * 5e-4
