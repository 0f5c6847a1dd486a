"""catheter.EI (issue 13): the chain's joint stiffnesses converge to the Euler-Bernoulli
beam (model.joint_stiffness), end joints included."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import kinematics
from catheter_physics.model import joint_stiffness

EI = 8.9e-7      # N m^2: the Table 1 catheter's K_c l
L = 2e-3         # m


def _tip_deflection(n, P=1e-6):
    """Small-deflection tip deflection of the n-link cantilever (length L) under a
    transverse tip force P: q = K^-1 J^T F at the straight chain, tip y = J q."""
    p = cp.Params(n_links=n, link_length=L / n, EI=EI)
    K = joint_stiffness(p)
    J = kinematics.point_jacobians(kinematics.points(0.0, np.zeros(n), L / n))[-1]   # (2, n)
    q = (J.T @ np.array([0.0, P])) / K
    return (J @ q)[1], P * L ** 3 / (3 * EI)


def test_cantilever_tip_deflection_converges_to_beam_theory_at_second_order():
    errs = []
    for n in (5, 10, 20, 40, 80):
        y, beam = _tip_deflection(n)
        errs.append(y / beam - 1)
        assert errs[-1] == pytest.approx(1 / (2 * n * n), rel=1e-9)   # the docstring's formula
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 2) < 1e-6)
    assert errs[2] < 2e-3                                              # n = 20: 0.125 %


def test_uniform_K_c_chain_is_the_softer_first_order_one():
    """Against EI = K_c l at every joint (the paper's chain): (n+1)(2n+1)/2n^2, 7.6 % at 20."""
    n = 20
    p = cp.Params(n_links=n, link_length=L / n, K_c=EI / (L / n))
    K = joint_stiffness(p)
    J = kinematics.point_jacobians(kinematics.points(0.0, np.zeros(n), L / n))[-1]
    y = (J @ ((J.T @ np.array([0.0, 1e-6])) / K))[1]
    assert y / (1e-6 * L ** 3 / (3 * EI)) == pytest.approx((n + 1) * (2 * n + 1) / (2 * n * n), rel=1e-12)


def test_EI_zero_keeps_K_c_and_EI_sets_every_joint():
    p = cp.Params()
    assert np.array_equal(cp.build_model(p).K, np.full(20, p.K_c))
    K = cp.build_model(p.replace(EI=EI)).K
    assert K[0] == pytest.approx(2 * EI / p.link_length) and np.allclose(K[1:], EI / p.link_length)
    with pytest.raises(cp.ModelError) as e:
        cp.build_model(p.replace(EI=-1.0))
    assert e.value.name == "catheter.EI"


def test_EI_enters_the_solvers_equilibrium():
    """The implicit solver's equilibrium uses the joint stiffnesses: at rest (damping 0)
    its joint moments K (q - q0) balance the wall's forces, sum J^T F (Eq. 9)."""
    p = cp.Params(alpha=12 * math.pi / 180, EI=EI, damping=0.0)
    model = cp.build_model(p)
    s = cp.initial_state(model)
    for _ in range(40):
        s, out = cp.step(model, s, cp.Inputs(K_v=32 * cp.N_PER_MM15, mu_s0=0.0, mu_d0=0.0), 1e-3)
    phi = kinematics.link_angles(s.q)
    pts = kinematics.points(s.x_b, phi, p.link_length)
    fr = cp.contact.frame(model.centerline, pts[1:], phi, p.R_c, p.R_v)
    F = -out["contact.f_n"][:, None] * fr.n
    tau = np.einsum("kai,ka->i", kinematics.point_jacobians(pts), F)
    assert np.max(np.abs(model.K * s.q - tau)) <= 1e-9 * np.max(np.abs(tau))
    # here EI / l = K_c: only the clamp's joint differs (2 EI / l), and it carries the load
    assert abs(p.K_c * s.q[0] - tau[0]) > 0.4 * abs(tau[0])
