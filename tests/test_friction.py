"""Appendix A (ikuta) static/kinetic switching and the coulomb law on constructed cases."""
import numpy as np
import pytest

from catheter_physics import contact, friction as fr_

# one point on a flat wall below the centerline: n = -y (into the wall), t = +x
FRAME = contact.Frame(delta=np.array([1e-5]), n=np.array([[0.0, -1.0]]), t=np.array([[1.0, 0.0]]),
                      inv_rho=np.zeros(1), theta=np.zeros(1), s=np.zeros(1), tc=np.array([[1.0, 0.0]]))
F_N = np.array([0.02])          # |f_n|, N
FP = np.array([3.0])            # d|f_n|/d delta, N/m
MU_S, MU_D = np.array([0.08]), np.array([0.04])


def _dp(vt, vn):
    return np.array([[vt, -vn]])   # displacement with tangential vt, normal (into wall) vn


def _modes(prev, vt, vn, lam=None):
    if lam is None:   # a solved STATIC point's multiplier is the force collinear with -v
        lam = -F_N[0] * vt / vn if prev == fr_.STATIC and vn > 0 else 0.0
    return fr_.ikuta_next_modes(np.array([prev], np.int8), np.array([True]), F_N, FRAME, _dp(vt, vn),
                                np.array([lam]), MU_S, MU_D)[0]


def _force(vt, vn):
    """Appendix A literally (the explicit scheme's form)."""
    g = fr_.ikuta_velocity(F_N, FRAME, _dp(vt, vn), MU_S, MU_D)
    return -F_N[0] * FRAME.n[0] + g[0] * FRAME.t[0]


def test_static_inside_cone_force_collinear_with_minus_velocity():
    vt, vn = 0.05e-6, 1e-6                      # |v_t|/v_n = 0.05 <= mu_s
    assert _modes(fr_.FREE, vt, vn) == fr_.STATIC
    F = _force(vt, vn)
    v = _dp(vt, vn)[0]
    assert abs(F[0] * v[1] - F[1] * v[0]) < 1e-15 * np.linalg.norm(F) * np.linalg.norm(v)  # A.1: F || v
    assert F @ v < 0
    assert F[0] == pytest.approx(-0.02 * 0.05)  # |f_n| tan(beta)
    assert F[1] == pytest.approx(0.02)          # the normal part is f_n, back off the wall
    # the implicit form: the multiplier equal to that force meets its constraint
    _, _, mult, c, _, _ = fr_.ikuta(np.array([fr_.STATIC]), F_N, FP, FRAME, _dp(vt, vn),
                                    np.array([F[0]]), MU_S, MU_D)
    assert mult[0] and abs(c[0]) < 1e-12 * F_N[0] * vn


def test_kinetic_outside_cone():
    vt, vn = 0.5e-6, 1e-6                       # 0.5 > mu_s
    assert _modes(fr_.FREE, vt, vn) == fr_.KINETIC_POS
    assert _force(vt, vn)[0] == pytest.approx(-0.04 * 0.02)   # A.6, mu_d |f_n|
    assert _modes(fr_.FREE, -vt, vn) == fr_.KINETIC_NEG
    assert _force(-vt, vn)[0] == pytest.approx(+0.04 * 0.02)
    g, *_ = fr_.ikuta(np.array([fr_.KINETIC_NEG]), F_N, FP, FRAME, _dp(-vt, vn), np.zeros(1), MU_S, MU_D)
    assert g[0] == pytest.approx(+0.04 * 0.02)


def test_moving_off_the_wall_while_sliding_is_kinetic():
    assert _modes(fr_.FREE, 1e-7, -1e-6) == fr_.KINETIC_POS


def test_no_tangential_motion_no_friction():
    assert _modes(fr_.FREE, 0.0, 1e-6) == fr_.STATIC
    assert _force(0.0, 1e-6)[0] == 0.0 and _force(0.0, -1e-6)[0] == 0.0


def test_previous_mode_kept_when_both_are_consistent():
    # a kinetic solution outside the cone and a static one inside can both be consistent:
    # each point keeps the mode it had
    assert _modes(fr_.KINETIC_POS, 0.5e-6, 1e-6) == fr_.KINETIC_POS
    assert _modes(fr_.STATIC, 0.05e-6, 1e-6) == fr_.STATIC
    # where classification by velocity alone would differ, the previous mode decides: a
    # static point resting on the wall (v_n a hair below 0, v_t = 0) stays static, a fresh
    # one at the same velocity is held
    assert _modes(fr_.STATIC, 0.0, -0.5 * fr_.EPS_DP) == fr_.STATIC
    assert _modes(fr_.FREE, 0.0, -0.5 * fr_.EPS_DP) == fr_.HOLD
    # an inconsistent one switches: static solution outside the cone -> kinetic
    assert _modes(fr_.STATIC, 0.5e-6, 1e-6) == fr_.KINETIC_POS
    # a kinetic solution that fell inside the cone -> static (A.3)
    assert _modes(fr_.KINETIC_POS, 0.05e-6, 1e-6) == fr_.STATIC


def test_reversal_while_unloading_is_held_then_released():
    # sliding forward, the solution reverses while leaving the wall: hold it (docs/model.md §4)
    assert _modes(fr_.KINETIC_POS, -1e-7, -1e-6) == fr_.HOLD
    # held with a load below mu_d |f_n|: stays held
    assert _modes(fr_.HOLD, 0.0, -1e-6, lam=0.5 * 0.04 * 0.02) == fr_.HOLD
    # a load above mu_d |f_n| cannot be held: it slides against it
    assert _modes(fr_.HOLD, 0.0, -1e-6, lam=-2 * 0.04 * 0.02) == fr_.KINETIC_POS
    # pressed into the wall again: static
    assert _modes(fr_.HOLD, 0.0, 1e-6) == fr_.STATIC


def test_static_constraint_gradient_matches_finite_differences():
    dp, lam = _dp(0.03e-6, 1e-6), np.array([-0.0006])
    c0 = lambda d: fr_.ikuta(np.array([fr_.STATIC]), F_N, FP, FRAME, d, lam, MU_S, MU_D)[3][0]
    _, _, _, _, dc, dcl = fr_.ikuta(np.array([fr_.STATIC]), F_N, FP, FRAME, dp, lam, MU_S, MU_D)
    eps = 1e-12
    for j in range(2):
        e = np.zeros((1, 2)); e[0, j] = eps
        # FRAME is fixed here, so |f_n| does not move with dp: leave out its term
        fd = (c0(dp + e) - c0(dp - e)) / (2 * eps)
        assert fd == pytest.approx(dc[0, j] - FP[0] * (FRAME.t[0] @ dp[0]) * FRAME.n[0, j], rel=1e-6, abs=1e-12)
    assert dcl[0] == pytest.approx(FRAME.n[0] @ dp[0])


def test_coefficients_clamped_and_ordered():
    theta = np.radians([0.0, 10.0, 40.0])
    mu_s, mu_d = fr_.coefficients(theta, 0.144, 0.094, -0.0047 * 180 / np.pi, -0.0034 * 180 / np.pi)
    assert mu_s[0] == pytest.approx(0.144) and mu_s[1] == pytest.approx(0.144 - 0.047)
    assert mu_s[2] == 0 and mu_d[2] == 0                     # the fit goes negative past ~30 deg
    assert np.all(mu_d <= mu_s)
    mu_s, mu_d = fr_.coefficients(np.zeros(1), 0.05, 0.09, 0, 0)
    assert mu_d[0] == 0.05


def test_coulomb_sticks_then_slides_with_the_right_limit():
    k_t = 1e5
    small, large = 1e-9, 1e-6                               # tangential displacement, m
    g, _, stick = fr_.coulomb(np.array([True]), F_N, FP, FRAME, _dp(small, 0), np.zeros(1), k_t, MU_S, MU_D)
    assert stick[0] and g[0] == pytest.approx(-k_t * small)
    g, _, stick = fr_.coulomb(np.array([True]), F_N, FP, FRAME, _dp(large, 0), np.zeros(1), k_t, MU_S, MU_D)
    assert not stick[0] and g[0] == pytest.approx(-0.08 * 0.02)    # breaks away at mu_s
    g, _, stick = fr_.coulomb(np.array([False]), F_N, FP, FRAME, _dp(large, 0), np.zeros(1), k_t, MU_S, MU_D)
    assert g[0] == pytest.approx(-0.04 * 0.02)                     # keeps sliding at mu_d
