"""3D friction at the point contacts (spatial/friction.py, design-3d §2.6): the one-point
law's derivatives against finite differences in every mode, the slip from translation
and spin against its definition, and the mode decision as the planar one's in the plane."""
import math

import numpy as np
import pytest

from catheter_physics import friction as planar
from catheter_physics.spatial import friction

RNG = np.random.default_rng(2026)


def law(mode, f, v, lam, mu_d=0.04):
    F2, dF, c, dc = np.zeros(2), np.zeros((2, 5)), np.zeros(2), np.zeros((2, 6))
    mult = friction.point_law(mode, f, np.asarray(v, float), np.asarray(lam, float), mu_d, F2, dF, c, dc)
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


def test_kinetic_force_lies_on_the_cone_against_the_slip():
    for _ in range(50):
        f, v = RNG.uniform(1e-3, 0.2), RNG.normal(size=3) * 1e-6
        mult, F2, *_ = law(friction.KINETIC, f, v, np.zeros(2), mu_d=0.04)
        assert not mult
        assert abs(np.linalg.norm(F2) - 0.04 * f) <= 1e-15
        assert abs(F2 @ v[1:] + 0.04 * f * np.linalg.norm(v[1:])) <= 1e-12 * 0.04 * f * np.linalg.norm(v[1:])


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
        got = friction.next_mode(mode, f, np.array([vn, vt, 0.0]), np.array([lam, 0.0]), 0.08, 0.04)
        assert got == want


def test_contact_angle_is_the_planar_one():
    a = 0.3
    d3, n = np.array([math.cos(a), math.sin(a), 0.0]), np.array([0.0, 1.0, 0.0])
    assert abs(friction.contact_angle(d3, n) - a) <= 1e-15
