"""Stage 2c of the 3D rod: Appendix A's friction at one point contact, in the wall's 2D
tangent plane (design-3d §2.6; docs/model.md §10.7).

The slip of contact point p_i over a step is its displacement plus the spin of link i
carried to the catheter's surface (translation plus spin only: the bending rotation's
slip, O(R_c kappa), is left out as in the design note):

    v = dp_i + (dphi_i . d3_i) d3_i x (R_c n_i),     v_n = n . v,   v_t = (t . v, c . v)

in the contact's frame (n outward, t the wall's axial tangent, c = t x n; wall.py). The
friction force F_t = F2[0] t + F2[1] c acts at p_i and, being at the surface, turns link
i about its axis by (d3 . (R_c n x F_t)) d3: the pair is conjugate to v. By mode (the
planar ones, friction.py; KINETIC_POS stands for "kinetic" and carries no sign here):

    STATIC   F2 = lam (a 2-vector multiplier),  c = |f_n| v_t + v_n lam = 0
    KINETIC  F2 = -mu_d |f_n| e, e = v_t/|v_t|  (friction.kinetic_force), linearised as
             -mu_d |f_n| (I - e e^T)/|v_t|
    HOLD     F2 = lam, c = v_t = 0
    FREE     F2 = 0

The mode decision is the planar friction.next_mode on the magnitudes |v_t| and -|lam|
(so "static to kinetic" gives KINETIC_POS, "slides against its load"), and mu(theta) is
friction.coefficients at theta = asin|d3 . n|, the planar contact angle in the plane.
"""
import math

from .. import friction
from .jit import jit, laws

_LAWS = laws(friction, ("coefficients", "in_cone", "within_bound", "kinetic_force", "next_mode"))
coefficients, within_bound, kinetic_force = _LAWS["coefficients"], _LAWS["within_bound"], _LAWS["kinetic_force"]
_next_mode = _LAWS["next_mode"]
FREE, STATIC, KINETIC, HOLD = friction.FREE, friction.STATIC, friction.KINETIC_POS, friction.HOLD


@jit
def slip(dp, spin, d3, n, t, R_c, v):
    """v (3,) = (v_n, v_t1, v_t2), m: the point's slip over the step in the contact frame
    (n, t, c = t x n) from its displacement dp (3,) and its link's spin angle
    spin = dphi . d3 (rad)."""
    c = (t[1] * n[2] - t[2] * n[1], t[2] * n[0] - t[0] * n[2], t[0] * n[1] - t[1] * n[0])
    s = (d3[1] * n[2] - d3[2] * n[1], d3[2] * n[0] - d3[0] * n[2], d3[0] * n[1] - d3[1] * n[0])
    w = (dp[0] + spin * R_c * s[0], dp[1] + spin * R_c * s[1], dp[2] + spin * R_c * s[2])
    v[0] = n[0] * w[0] + n[1] * w[1] + n[2] * w[2]
    v[1] = t[0] * w[0] + t[1] * w[1] + t[2] * w[2]
    v[2] = c[0] * w[0] + c[1] * w[1] + c[2] * w[2]


@jit
def contact_angle(d3, n):
    """theta = asin|d3 . n| (rad), in [0, pi/2]: the link's angle to the tangent plane."""
    return math.asin(min(abs(d3[0] * n[0] + d3[1] * n[1] + d3[2] * n[2]), 1.0))


@jit
def point_law(mode, f, v, lam, mu_d, F2, dF, cst, dc):
    """The friction at one point at a fixed mode (module docstring), given |f_n| = f (N),
    the slip v = (v_n, v_t1, v_t2) (m, slip's) and the multiplier lam (2,) (N).
    Writes F2 (2,) the tangential force (N); dF (2, 5) its derivative with respect to
    (v_t1, v_t2, f, lam1, lam2); cst (2,) the mode's constraint (STATIC, HOLD; else lam, so
    that a non-multiplier's lam is driven to 0) and dc (2, 6) its derivative with respect to
    (v_n, v_t1, v_t2, f, lam1, lam2). Returns whether lam is a multiplier."""
    for i in range(2):
        F2[i] = 0.0
        cst[i] = lam[i]
        for j in range(5):
            dF[i, j] = 0.0
        for j in range(6):
            dc[i, j] = 0.0
        dc[i, 4 + i] = 1.0
    if mode == KINETIC:
        vt = math.sqrt(v[1] * v[1] + v[2] * v[2])
        if not vt > 0.0:
            return False
        g = kinetic_force(mu_d, f)
        e = (v[1] / vt, v[2] / vt)
        for i in range(2):
            F2[i] = -g * e[i]
            dF[i, 2] = -mu_d * e[i]
            for j in range(2):
                dF[i, j] = -g * ((1.0 if i == j else 0.0) - e[i] * e[j]) / vt
        return False
    if mode == STATIC or mode == HOLD:
        for i in range(2):
            F2[i] = lam[i]
            dF[i, 3 + i] = 1.0
            dc[i, 4 + i] = 0.0
            if mode == STATIC:
                cst[i] = f * v[1 + i] + v[0] * lam[i]
                dc[i, 0] = lam[i]
                dc[i, 1 + i] = f
                dc[i, 3] = v[1 + i]
                dc[i, 4 + i] = v[0]
            else:
                cst[i] = v[1 + i]
                dc[i, 1 + i] = 1.0
        return True
    return False


@jit
def next_mode(mode, f, v, lam, mu_s, mu_d):
    """The mode after a solve at fixed modes: the planar friction.next_mode on the slip's
    and the multiplier's magnitudes (a kinetic point's direction is its slip's)."""
    vt = math.sqrt(v[1] * v[1] + v[2] * v[2])
    lm = math.sqrt(lam[0] * lam[0] + lam[1] * lam[1])
    return _next_mode(mode, v[0], vt, -lm, f, mu_s, mu_d)
