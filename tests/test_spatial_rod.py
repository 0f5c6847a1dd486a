"""The 3D rod (fmu_src/catheter_physics/spatial) against independent checks: its moments
are the energy's gradient, its Newton matrix the residual's derivative (finite
differences), Clapeyron's theorem, the closed form of pure torsion, and the planar model
(an independent planar equilibrium and the planar implicit solver) in the plane."""
import math

import numpy as np
import pytest

from catheter_physics import Inputs as PlanarInputs, Params as PlanarParams, ModelError, SolverError
from catheter_physics import build_model, initial_state, kinematics
from catheter_physics.model import joint_stiffness
from catheter_physics.solvers import implicit
from catheter_physics import spatial
from catheter_physics.spatial import joints
from spatial_util import assemble, base, mat, qexp, qmul, solve_static

RNG = np.random.default_rng(2121)


def random_chain(n, spread=0.6):
    """Link quaternions of a chain with random joint rotations of up to ~spread rad."""
    q = np.empty((n, 4))
    prev = qexp(RNG.normal(size=3) * 0.3)
    qb = prev
    for k in range(n):
        q[k] = qmul(prev, qexp(RNG.normal(size=3) * spread / math.sqrt(3)))
        prev = q[k]
    return qb, q


def perturbed(q, j, a, eps):
    e = np.zeros(3)
    e[a] = eps
    out = q.copy()
    out[j] = qmul(qexp(e), q[j])
    return out


def test_moments_are_the_gradient_of_the_joint_energy():
    n, l = 6, 1e-3
    qb, q = random_chain(n)
    K = RNG.uniform(0.5, 2.0, size=(n, 3))
    theta0 = RNG.normal(size=(n, 3)) * 0.2
    r, _, _ = assemble(qb, q, K, K * theta0, l)
    def E(qq):
        th = np.empty((n, 3))
        joints.strains(qb, qq, th, np.empty(4))
        return joints.energy(th, K, theta0)
    eps = 1e-6
    fd = np.array([[(E(perturbed(q, j, a, eps)) - E(perturbed(q, j, a, -eps))) / (2 * eps)
                    for a in range(3)] for j in range(n)])
    assert np.max(np.abs(fd - r)) <= 1e-8 * np.max(np.abs(r))


@pytest.mark.parametrize("spread", [1e-3, 0.6, 1.5])
def test_newton_matrix_is_the_residuals_derivative(spread):
    """Random anisotropic stiffness, damping terms, point forces and a tip load: every
    block of the Newton matrix against central differences of the residual."""
    n, l = 5, 2e-3
    qb, q = random_chain(n, spread)
    Kbar = RNG.uniform(0.5, 2.0, size=(n, 3))
    b = RNG.normal(size=(n, 3)) * 0.3
    F = RNG.normal(size=(n, 3)) * 100.0
    F_tip, M_tip = RNG.normal(size=3) * 100.0, RNG.normal(size=3)
    r, T, _ = assemble(qb, q, Kbar, b, l, F, F_tip, M_tip)
    eps = 1e-6
    fd = np.zeros_like(T)
    for j in range(n):
        for a in range(3):
            rp = assemble(qb, perturbed(q, j, a, eps), Kbar, b, l, F, F_tip, M_tip)[0]
            rm = assemble(qb, perturbed(q, j, a, -eps), Kbar, b, l, F, F_tip, M_tip)[0]
            fd[:, 3 * j + a] = ((rp - rm) / (2 * eps)).ravel()
    assert np.max(np.abs(fd - T)) <= 1e-7 * np.max(np.abs(T))


def test_newton_matrix_is_symmetric_at_an_equilibrium_under_a_dead_force():
    """At an equilibrium under conservative loads the Newton matrix in left increments is
    the energy's Hessian (the term in the residual that breaks symmetry vanishes)."""
    rod = spatial.Rod(spatial.Params(n_links=8, link_length=1e-3, EI=1e-6, EI2=2e-6, GJ=0.5e-6, damping=0.0))
    solve_static(rod, F=(-2e-3, 3e-3, 4e-3), ramps=5)
    r, T, _ = assemble(base(0.0), rod.q, rod.K, 0 * rod.K, 1e-3, F_tip=(-2e-3, 3e-3, 4e-3))
    assert np.max(np.abs(r)) < 1e-12 * rod.K.max()
    assert np.max(np.abs(T - T.T)) <= 1e-10 * np.max(np.abs(T))


def test_clapeyron_work_of_a_small_tip_load_is_twice_the_elastic_energy():
    """Linear regime: the elastic energy at equilibrium is half the work the final load does
    through the tip's displacement and rotation."""
    n, l, EI = 10, 1e-3, 1e-6
    rod = spatial.Rod(spatial.Params(n_links=n, link_length=l, EI=EI, EI2=0.7 * EI, GJ=0.4 * EI, damping=0.0))
    F = np.array([1e-6, 2e-6, -1.5e-6]) * EI / (n * l) ** 2
    M = np.array([3e-6, -1e-6, 2e-6]) * EI / (n * l)
    out = solve_static(rod, F, M, ramps=1)
    u = out["points"][-1] - np.array([n * l, 0, 0])
    rot = np.empty(3)
    spatial.rotation.quat_log(rod.q[-1], rot)
    W = 0.5 * (F @ u + M @ rot)
    assert abs(out["energy.joints"] - W) <= 1e-5 * W


def test_torsion_under_a_tip_moment():
    """design-3d V2: the tip rolls by M (L - l/2)/GJ relative to the base; the tip stays at (L, 0, 0)."""
    n, l, EI, GJ, M = 20, 5e-4, 2e-6, 1.1e-6, 3e-7
    rod = spatial.Rod(spatial.Params(n_links=n, link_length=l, EI=EI, GJ=GJ, damping=0.0))
    out = solve_static(rod, M=(M, 0, 0), ramps=1)
    roll = out["tip.roll"] - out["proximal.roll"]
    assert abs(roll - M * (n * l - l / 2) / GJ) <= 1e-12 * roll
    assert np.array_equal(out["points"], spatial.outputs(spatial.Rod(rod.p))["points"])   # straight
    assert abs(out["proximal.M_x"] + M) <= 1e-12 * M        # the drive holds -M
    # the K_c chain: K_t = K_c/(1 + nu) at every joint
    rod = spatial.Rod(spatial.Params(n_links=n, link_length=l, K_c=4e-3, damping=0.0))
    out = solve_static(rod, M=(M, 0, 0), ramps=1)
    assert abs(out["tip.roll"] - n * M * 1.3 / 4e-3) <= 1e-12 * out["tip.roll"]


def planar_equilibrium(K, q0, l, F):
    """The planar chain's equilibrium K (q - q0) = tau(q) under a dead tip force F (2,):
    tau_i = (p_n - p_{i-1}) x F, d tau_i/d q_j = -(p_n - p_{max(i,j)-1}) . F, by Newton on
    the planar kinematics (catheter_physics.kinematics), to round-off."""
    n = K.size
    q = np.zeros(n)
    for _ in range(60):
        p = kinematics.points(0.0, kinematics.link_angles(q), l)
        a = p[-1] - p[:-1]                                       # (n, 2): p_n - p_{i-1}
        tau = a[:, 0] * F[1] - a[:, 1] * F[0]
        R = K * (q - q0) - tau
        ad = a @ F
        J = np.diag(K) + ad[np.maximum.outer(np.arange(n), np.arange(n))]
        dq = np.linalg.solve(J, -R)
        q = q + dq
        if np.max(np.abs(dq)) < 1e-17:
            break
    return q, p


@pytest.mark.parametrize("mode", ["EI", "K_c", "precurved"])
def test_planar_reduction_cantilever_matches_the_planar_chain(mode):
    """A large in-plane deflection (~40 deg at the tip): the 3D rod in the plane is the
    planar chain, to round-off, with z and the quaternions' out-of-plane parts exactly 0."""
    n, l = 12, 1e-4
    kw = {"EI": dict(EI=1e-8), "K_c": dict(K_c=1e-4),
          "precurved": dict(EI=1e-8, tip_curvature=800.0, tip_length=5.5 * l)}[mode]
    p3 = spatial.Params(n_links=n, link_length=l, damping=0.0, **kw)
    rod = spatial.Rod(p3)
    K = joint_stiffness(PlanarParams(n_links=n, link_length=l, EI=p3.EI, K_c=p3.K_c))
    q0 = rod.theta0[:, 2]
    F = np.array([-3e-3, 5e-3])
    q, p = planar_equilibrium(K, q0, l, F)
    out = solve_static(rod, F=(F[0], F[1], 0.0), ramps=4)
    assert np.all(rod.theta0[:, :2] == 0) and np.all(rod.K[:, 2] == K)
    assert np.all(out["points"][:, 2] == 0) and np.all(rod.q[:, 1:3] == 0)
    assert np.all(out["joint.q_out"] == 0)
    # to the planar solvers' Newton tolerance (solvers.implicit.TOL_R: |r| <= 1e-12 K; the
    # planar reference here is solved to round-off): measured 3e-12 rad, 2e-14 m (1.5e-11 L)
    dq, dp = np.max(np.abs(out["joint.q"] - q)), np.max(np.abs(out["points"][:, :2] - p))
    assert dq <= 1e-10 * np.max(np.abs(q)) and dp <= 1e-10 * n * l, (dq, dp)
    assert q.sum() > 0.4
    assert np.max(np.abs(out["joint.twist"])) <= 1e-15
    assert np.allclose([out["proximal.F_x"], out["proximal.F_y"], out["proximal.M_z"]],
                       [-F[0], -F[1], -(p[-1, 0] * F[1] - p[-1, 1] * F[0])], rtol=1e-10, atol=0)


def test_planar_reduction_damped_relaxation_matches_the_planar_implicit_solver():
    """A pre-curved tip relaxing under backward-Euler damping while the base advances: the
    planar implicit solver (numpy reference, no wall contact) step for step."""
    n, l, EI = 10, 1e-4, 1e-8
    p3 = spatial.Params(n_links=n, link_length=l, EI=EI, damping=1e-6, tip_curvature=1500.0, tip_length=4 * l)
    rod = spatial.Rod(p3)
    model = build_model(PlanarParams(n_links=n, link_length=l, EI=EI, damping=1e-6, q0=tuple(rod.theta0[:, 2]),
                                     R_v=1e-2, alpha=0.0))
    u2 = PlanarInputs(v_proximal=2e-3)
    rod.set_inputs(spatial.Inputs(v_proximal=2e-3))
    s = initial_state(model)
    for _ in range(6):
        s = implicit.advance(model, s, u2, 1e-3)
        rod.step(1e-3)
        out = spatial.outputs(rod)
        p = kinematics.points(s.x_b, kinematics.link_angles(s.q), l)
        dq, dp = np.max(np.abs(out["joint.q"] - s.q)), np.max(np.abs(out["points"][:, :2] - p))
        assert dq <= 1e-12 * np.max(np.abs(s.q)) and dp <= 1e-13 * n * l, (dq, dp)
        assert np.all(out["points"][:, 2] == 0) and np.all(rod.q[:, 1:3] == 0)
    assert 0.1 < s.q.sum() < 0.9 * rod.theta0[:, 2].sum()       # part-way relaxed


@pytest.mark.parametrize("beta", [math.radians(30), math.radians(90)])
def test_load_rotated_about_x_rotates_the_solution(beta):
    """An isotropic rod under a load rotated by beta about x: the solution rotated by beta
    (R_k -> Rot R_k Rot^T); an anisotropic one with its base turned by beta too: R_k -> Rot R_k."""
    n, l = 10, 1e-4
    F, M = np.array([-2e-4, 4e-4, 0.0]), np.array([0.0, 0.0, 1e-8])
    Rx = mat(qexp([beta, 0, 0]))
    qx = qexp([beta, 0, 0])
    for p3, spun in ((spatial.Params(n_links=n, link_length=l, EI=1e-8, damping=0.0), False),
                     (spatial.Params(n_links=n, link_length=l, EI=1e-8, EI2=3e-8, GJ=0.5e-8, damping=0.0), True)):
        ref = spatial.Rod(p3)
        o0 = solve_static(ref, F, M, ramps=4)
        rod = spatial.Rod(p3)
        if spun:
            rod.hdr[2] = beta
            rod.q[:] = qx
        o1 = solve_static(rod, Rx @ F, Rx @ M, ramps=4)
        assert np.max(np.abs(o1["points"] - o0["points"] @ Rx.T)) <= 1e-12 * n * l
        for k in range(n):
            want = qmul(qx, ref.q[k]) if spun else qmul(qmul(qx, ref.q[k]), qexp([-beta, 0, 0]))
            assert np.allclose(mat(rod.q[k]), mat(want), rtol=0, atol=1e-12)
        assert abs(o1["tip.roll"] - o0["tip.roll"] - (beta if spun else 0.0)) <= 1e-12


def test_base_spin_turns_a_free_precurved_rod_rigidly():
    n, l, omega = 10, 1e-4, 2.0
    rod = spatial.Rod(spatial.Params(n_links=n, link_length=l, EI=1e-8, tip_curvature=1e3, tip_length=5 * l, damping=0.0))
    rest = solve_static(rod)["points"]
    rod.set_inputs(spatial.Inputs(v_proximal=0.0, omega_proximal=omega))
    for _ in range(5):
        rod.step(1e-2)
    out = spatial.outputs(rod)
    Rx = mat(qexp([omega * 0.05, 0, 0]))
    assert abs(out["proximal.roll"] - omega * 0.05) <= 1e-15
    assert abs(out["tip.roll"] - out["proximal.roll"]) <= 1e-12
    assert np.max(np.abs(out["points"] - rest @ Rx.T)) <= 1e-12 * n * l
    assert abs(out["proximal.M_x"]) <= 1e-12 * 1e-8 / l


def test_unsolvable_step_raises_and_keeps_the_state():
    rod = spatial.Rod(spatial.Params(n_links=10, link_length=1e-4, EI=1e-8, damping=0.0))
    rod.set_inputs(spatial.Inputs(v_proximal=1e-3, M_ext=(0.0, 0.0, 1e-8 / 1e-3 * 1e4)))
    before = rod.state()
    with pytest.raises(SolverError, match="did not converge"):
        rod.step(1e-3)
    assert np.array_equal(rod.state(), before)
    with pytest.raises(ModelError, match="finite"):
        rod.set_inputs(spatial.Inputs(F_ext=(0.0, math.nan, 0.0)))
    with pytest.raises(ModelError, match="poisson"):
        spatial.Rod(spatial.Params(poisson=0.5))
