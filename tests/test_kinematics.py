"""Chain kinematics and dynamics (Eq. 7-9) against independent computations."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import catheter_physics as cp
from catheter_physics import kinematics as kin

L = 1e-4
RNG = np.random.default_rng(1)


def _pts(q, x_b=0.0):
    return kin.points(x_b, kin.link_angles(q), L)


def test_points_straight_chain():
    p = _pts(np.zeros(20), x_b=3e-4)
    assert np.allclose(p[:, 0], 3e-4 + L * np.arange(21)) and np.allclose(p[:, 1], 0)


@pytest.mark.parametrize("n", [1, 4, 12])
def test_point_jacobians_match_finite_differences(n):
    q = RNG.normal(scale=0.4, size=n)
    J = kin.point_jacobians(_pts(q))
    eps = 1e-7
    for j in range(n):
        dq = np.zeros(n); dq[j] = eps
        fd = (_pts(q + dq)[1:] - _pts(q - dq)[1:]) / (2 * eps)
        assert np.allclose(J[:, :, j], fd, atol=1e-12, rtol=1e-7)


def test_mass_matrix_spd_and_equal_to_kinetic_energy_hessian():
    n = 8
    m, I = kin.link_mass(5e-4, L, 6.5e3)
    q = RNG.normal(scale=0.3, size=n)
    p = _pts(q)
    M = kin.mass_matrix(p, m, I)
    assert np.allclose(M, M.T, rtol=1e-14, atol=0)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # T is quadratic in qd: its Hessian (by exact second differences) is M
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            ei = np.eye(n)[i]; ej = np.eye(n)[j]
            H[i, j] = (kin.kinetic_energy(p, ei + ej, m, I) - kin.kinetic_energy(p, ei, m, I)
                       - kin.kinetic_energy(p, ej, m, I))
    assert np.allclose(H, M, rtol=1e-9, atol=1e-9 * np.abs(M).max())


def test_single_link_inertia_by_hand():
    m, I = kin.link_mass(5e-4, L, 6.5e3)
    assert m == pytest.approx(6.5e3 * np.pi * 25e-8 * 1e-4)
    M = kin.mass_matrix(_pts(np.zeros(1)), m, I)
    # rotation about the base end: I_centre + m (l/2)^2
    assert M[0, 0] == pytest.approx(I + m * L ** 2 / 4, rel=1e-12)


def _free_rhs(n, m, I, K_c, c):
    def rhs(_, z):
        q, qd = z[:n], z[n:]
        p = _pts(q)
        M = kin.mass_matrix(p, m, I)
        h = kin.bias_forces(p, kin.link_angles(q), qd, L, m)
        return np.concatenate((qd, np.linalg.solve(M, -K_c * q - c * qd - h)))
    return rhs


def _energy(z, n, m, I, K_c):
    q, qd = z[:n], z[n:]
    return kin.kinetic_energy(_pts(q), qd, m, I) + 0.5 * K_c * np.sum(q ** 2)


def test_free_chain_conserves_energy_and_damped_loses_it():
    """Undamped free motion conserves T + V iff h is the right Coriolis term for M."""
    n = 4
    m, I = kin.link_mass(5e-4, L, 6.5e3)
    K_c = 8.9e-3
    z0 = np.concatenate((RNG.normal(scale=0.2, size=n), RNG.normal(scale=2e4, size=n)))
    E0 = _energy(z0, n, m, I, K_c)
    t_end = 2e-4   # ~20 periods of the slowest mode
    sol = solve_ivp(_free_rhs(n, m, I, K_c, 0.0), (0, t_end), z0, method="DOP853", rtol=1e-11, atol=1e-14)
    E1 = _energy(sol.y[:, -1], n, m, I, K_c)
    assert abs(E1 - E0) < 1e-7 * E0
    damped = solve_ivp(_free_rhs(n, m, I, K_c, 1e-8), (0, t_end), z0, method="DOP853", rtol=1e-10, atol=1e-14)
    assert _energy(damped.y[:, -1], n, m, I, K_c) < 0.5 * E0


def test_wrong_coriolis_term_breaks_energy_conservation():
    """The energy test above can fail: dropping h (a plausible bug) violates it."""
    n = 4
    m, I = kin.link_mass(5e-4, L, 6.5e3)
    K_c = 8.9e-3
    z0 = np.concatenate((RNG.normal(scale=0.3, size=n), RNG.normal(scale=3e4, size=n)))

    def rhs(_, z):
        q, qd = z[:n], z[n:]
        return np.concatenate((qd, np.linalg.solve(kin.mass_matrix(_pts(q), m, I), -K_c * q)))
    sol = solve_ivp(rhs, (0, 2e-4), z0, method="DOP853", rtol=1e-11, atol=1e-14)
    E0 = _energy(z0, n, m, I, K_c)
    assert abs(_energy(sol.y[:, -1], n, m, I, K_c) - E0) > 1e-5 * E0


def test_paper_scheme_free_chain_energy_converges_with_step():
    """The explicit scheme (Eq. 12-14) on the free undamped chain gains energy (its
    velocity update is explicit Euler) at a rate proportional to the sub-step."""
    n = 3
    q0 = np.array([0.05, -0.04, 0.03])
    drift = []
    for h in (4e-8, 2e-8):
        model = cp.build_model(cp.Params(n_links=n, damping=0.0, solver="paper", paper_substep=h,
                                         q0=tuple(np.zeros(n))))
        s = cp.initial_state(model)
        s = cp.state.with_state(s, q=q0.copy())
        E0 = _energy(np.concatenate((s.q, s.qd)), n, model.m, model.I, 8.9e-3)
        s, _ = cp.step(model, s, cp.Inputs(v_proximal=0.0, K_v=0.0), 2e-5)
        drift.append(abs(_energy(np.concatenate((s.q, s.qd)), n, model.m, model.I, 8.9e-3) - E0) / E0)
    assert 0.35 < drift[1] / drift[0] < 0.65   # first order: halving the step halves it
