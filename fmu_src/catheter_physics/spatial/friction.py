"""Stage 2c of the 3D rod: Appendix A's friction at one point contact, in the wall's 2D
tangent plane (design-3d §2.6; docs/model.md §10.6).

The slip of contact point p_i over a step is its displacement plus the spin of link i
carried to the catheter's surface (translation plus spin only: the bending rotation's
slip, O(R_c kappa), is left out as in the design note):

    v = dp_i + (dphi_i . d3_i) d3_i x (R_c n_i),     v_n = n . v,   v_t = (t . v, c . v)

in the contact's frame (n outward, t the wall's axial tangent, c = t x n; wall.py). The
friction force F_t = F2[0] t + F2[1] c acts at p_i and, being at the surface, turns link
i about its axis by (d3 . (R_c n x F_t)) d3: the pair is conjugate to v. By mode (the
planar ones, friction.py; KINETIC_POS stands for "kinetic" and carries no sign here):

    STATIC   F2 = lam (a 2-vector multiplier),  c = |f_n| v_t + v_n lam = 0
    KINETIC  F2 = -mu_d |f_n| e (friction.kinetic_force): e = v_t/|v_t|, linearised as
             -mu_d |f_n| (I - e e^T)/|v_t|, while the point slips by more than SLIP_MIN
             along its held direction; else that direction (**choice**, below)
    HOLD     F2 = lam, c = v_t = 0
    FREE     F2 = 0

The mode decision is the planar friction.next_mode on v_t . e for a kinetic point (its
slip along its direction: <= EPS_DP, reversed, holds it as in 2D), on |v_t| otherwise,
and on -|lam| (so a multiplier point leaving its cone slides against its load, e =
-lam/|lam|); mu(theta) is friction.coefficients at theta = asin|d3 . n|, the planar
contact angle in the plane.

**Choice**: near rest the design note's tangent is unbounded and e flips with
displacements of 1e-15 m (Newton did not converge on the paper scenario's stop), so a
kinetic point keeps a held direction (state, like the planar KINETIC_POS/NEG's sign)
and takes e = v_t/|v_t| only while it slips along it by more than SLIP_MIN; a mode round
that moves the held direction by more than DIR_TOL is a change of mode (another round).
Holding e through the whole solve instead (tried) left the directions of a spun
insertion oscillating from round to round. In the plane e = (+-1, 0) exactly: the
planar law and mode sequence.
"""
import math

from .. import friction
from .jit import jit, laws
from .rotation import quat_log, quat_mul

_LAWS = laws(friction, ("coefficients", "in_cone", "within_bound", "kinetic_force", "next_mode"))
coefficients, within_bound, kinetic_force = _LAWS["coefficients"], _LAWS["within_bound"], _LAWS["kinetic_force"]
_next_mode = _LAWS["next_mode"]
FREE, STATIC, KINETIC, HOLD = friction.FREE, friction.STATIC, friction.KINETIC_POS, friction.HOLD
EPS_DP = friction.EPS_DP
DIR_TOL = 1e-9     # a kinetic direction moved by less than this (unit vectors' difference) is kept
SLIP_MIN = 1e3 * EPS_DP   # m: a kinetic point slipping more than this along its direction takes e = v_t/|v_t|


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
def point_law(mode, f, v, lam, e, mu_d, F2, dF, cst, dc):
    """The friction at one point at a fixed mode (module docstring), given |f_n| = f (N),
    the slip v = (v_n, v_t1, v_t2) (m, slip's), the multiplier lam (2,) (N) and the
    kinetic direction e (2,).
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
        g = kinetic_force(mu_d, f)
        vt = math.sqrt(v[1] * v[1] + v[2] * v[2])
        along = vt > SLIP_MIN and v[1] * e[0] + v[2] * e[1] > 0.0
        d0, d1 = (v[1] / vt, v[2] / vt) if along else (e[0], e[1])
        for i in range(2):
            F2[i] = -g * (d0 if i == 0 else d1)
            dF[i, 2] = -mu_d * (d0 if i == 0 else d1)
        if along:                   # the design note's tangent -mu_d |f_n| (I - e e^T)/|v_t|
            dF[0, 0] = -g * (1.0 - d0 * d0) / vt
            dF[0, 1] = dF[1, 0] = g * d0 * d1 / vt
            dF[1, 1] = -g * (1.0 - d1 * d1) / vt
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
def next_mode(mode, f, v, lam, e, mu_s, mu_d):
    """The mode after a solve at fixed modes: the planar friction.next_mode on v_t . e
    (kinetic) or |v_t|, and -|lam| (module docstring)."""
    vt = v[1] * e[0] + v[2] * e[1] if mode == KINETIC else math.sqrt(v[1] * v[1] + v[2] * v[2])
    lm = math.sqrt(lam[0] * lam[0] + lam[1] * lam[1])
    return _next_mode(mode, v[0], vt, -lm, f, mu_s, mu_d)


@jit
def next_direction(mode, new, v, lam, e):
    """A point turning or staying kinetic: its direction e (2,) set, against its load
    (-lam/|lam|) from a multiplier mode, along its slip v_t/|v_t| otherwise. True if it
    moved by more than DIR_TOL (a kinetic point's change of mode)."""
    if new != KINETIC:
        return False
    if mode == STATIC or mode == HOLD:
        a, b = -lam[0], -lam[1]
    else:
        a, b = v[1], v[2]
    r = math.sqrt(a * a + b * b)
    if not r > 0.0 or (mode == KINETIC and not r > EPS_DP):
        return False
    moved = abs(a / r - e[0]) + abs(b / r - e[1]) > DIR_TOL
    e[0], e[1] = a / r, b / r
    return moved and mode == KINETIC


@jit
def forces(fric, R_c, p, q, d3, frame):
    """The friction at every point at its fixed mode (fric: see model.Rod._fric): the
    slips v (from p - p_old and each link's spin log(R_k R_k,old^T) . d3_k), mu_s, mu_d,
    the tangential forces F2 and their world forces Ft (n, 3) at p_k, the axial torques
    Tq (n, 3) on the links, and the laws' derivatives for blocks."""
    (on, mode, lam, mu, p_old, q_old, Ft, Tq, v, F2, dF, cst, dc, mult, mus, qa, rv, X, lam0, new, kdir) = fric
    for k in range(q.shape[0]):
        f = frame[k, 0]
        m = mode[k] if f > 0.0 else FREE
        if f > 0.0:
            qa[0, 0] = q_old[k, 0]
            for i in range(1, 4):
                qa[0, i] = -q_old[k, i]
            quat_mul(q[k], qa[0], qa[1])
            quat_log(qa[1], rv)
            spin = rv[0] * d3[k, 0] + rv[1] * d3[k, 1] + rv[2] * d3[k, 2]
            for i in range(3):
                rv[i] = p[k + 1, i] - p_old[k + 1, i]
            slip(rv, spin, d3[k], frame[k, 2:5], frame[k, 5:8], R_c, v[k])
            mus[k, 0], mus[k, 1] = coefficients(contact_angle(d3[k], frame[k, 2:5]), mu[0], mu[1], mu[2], mu[3])
        mult[k] = 1 if point_law(m, f, v[k], lam[k], kdir[k], mus[k, 1], F2[k], dF[k], cst[k], dc[k]) else 0
        for i in range(3):
            Ft[k, i] = 0.0
            Tq[k, i] = 0.0
        if not f > 0.0:
            continue
        n, t = frame[k, 2:5], frame[k, 5:8]
        c = (t[1] * n[2] - t[2] * n[1], t[2] * n[0] - t[0] * n[2], t[0] * n[1] - t[1] * n[0])
        d = d3[k]
        a = (R_c * (d[1] * n[2] - d[2] * n[1]), R_c * (d[2] * n[0] - d[0] * n[2]), R_c * (d[0] * n[1] - d[1] * n[0]))
        for i in range(3):
            Ft[k, i] = F2[k, 0] * t[i] + F2[k, 1] * c[i]
        arm = a[0] * Ft[k, 0] + a[1] * Ft[k, 1] + a[2] * Ft[k, 2]
        for i in range(3):
            Tq[k, i] = arm * d[i]


@jit
def blocks(fric, R_c, d3, frame, B9, rhs):
    """Friction's terms of the augmented Newton system's diagonal blocks B9 (n, 11, 11),
    unknowns [dphi, dp, dN, dlam] (solver.contact_blocks), and the constraint rows' rhs:
    the force row -dFt, the moment row -dTq (the torque's arm and axis held but for the
    axis' turn), the constraint rows dc; the slip's derivative includes the contact
    frame's turn but not the spin arm's, and takes d(spin) = d3 . dphi (the first order of
    a small step's turn).
    X: (4, 3, 3) scratch."""
    (on, mode, lam, mu, p_old, q_old, Ft, Tq, v, F2, dF, cst, dc, mult, mus, qa, rv, X, lam0, new, kdir) = fric
    Q, dXp, dXs, Dv = X[0], X[1], X[2], X[3]  # rows n, t, c; d(F_t)/dp, d(F_t)/d(spin); dv/dp
    for k in range(d3.shape[0]):
        for i in range(2):
            rhs[k, 9 + i] = -cst[k, i]
            for j in range(2):
                B9[k, 9 + i, 9 + j] = dc[k, i, 4 + j]
        f = frame[k, 0]
        if not f > 0.0:
            continue
        fp, m = frame[k, 1], frame[k, 8]
        n, t, d = frame[k, 2:5], frame[k, 5:8], d3[k]
        for i in range(3):
            Q[0, i], Q[1, i] = n[i], t[i]
        Q[2, 0], Q[2, 1], Q[2, 2] = t[1] * n[2] - t[2] * n[1], t[2] * n[0] - t[0] * n[2], t[0] * n[1] - t[1] * n[0]
        a = (R_c * (d[1] * n[2] - d[2] * n[1]), R_c * (d[2] * n[0] - d[0] * n[2]), R_c * (d[0] * n[1] - d[1] * n[0]))
        Qa = (0.0, Q[1, 0] * a[0] + Q[1, 1] * a[1] + Q[1, 2] * a[2], Q[2, 0] * a[0] + Q[2, 1] * a[1] + Q[2, 2] * a[2])
        Qa0 = Q[0, 0] * a[0] + Q[0, 1] * a[1] + Q[0, 2] * a[2]
        g = (fp * (n[0] - m * t[0]), fp * (n[1] - m * t[1]), fp * (n[2] - m * t[2]))      # d|f_n|/dp
        # dv/dp with the frame turning as the point moves (wall.py): dn = c (c.dp)/dist +
        # krho t (t.dp), dt = -krho n (t.dp), dc = -n (c.dp)/dist
        ir, kr, vk = 1.0 / frame[k, 9], frame[k, 10], v[k]
        for j in range(3):
            Dv[0, j] = Q[0, j] + vk[2] * ir * Q[2, j] + kr * vk[1] * Q[1, j]
            Dv[1, j] = (1.0 - kr * vk[0]) * Q[1, j]
            Dv[2, j] = (1.0 - vk[0] * ir) * Q[2, j]
        arm = a[0] * Ft[k, 0] + a[1] * Ft[k, 1] + a[2] * Ft[k, 2]
        for j in range(3):
            # dF2_r/dp_j and dF2_r/dspin, then into world axes through (t, c)
            e0 = dF[k, 0, 0] * Dv[1, j] + dF[k, 0, 1] * Dv[2, j] + dF[k, 0, 2] * g[j]
            e1 = dF[k, 1, 0] * Dv[1, j] + dF[k, 1, 1] * Dv[2, j] + dF[k, 1, 2] * g[j]
            turn = -(F2[k, 0] * kr * Q[1, j] + F2[k, 1] * ir * Q[2, j])     # F2 . d(t, c)/dp along n
            for i in range(3):
                dXp[i, j] = e0 * Q[1, i] + e1 * Q[2, i] + turn * Q[0, i]
        s0 = dF[k, 0, 0] * Qa[1] + dF[k, 0, 1] * Qa[2]
        s1 = dF[k, 1, 0] * Qa[1] + dF[k, 1, 1] * Qa[2]
        for i in range(3):
            dXs[i, 0] = s0 * Q[1, i] + s1 * Q[2, i]
        for j in range(3):
            ap = a[0] * dXp[0, j] + a[1] * dXp[1, j] + a[2] * dXp[2, j]
            for i in range(3):
                B9[k, 6 + i, 3 + j] -= dXp[i, j]
                B9[k, 6 + i, j] -= dXs[i, 0] * d[j]
                B9[k, i, 3 + j] -= d[i] * ap
        as_ = a[0] * dXs[0, 0] + a[1] * dXs[1, 0] + a[2] * dXs[2, 0]
        for r in range(2):
            fl = (dF[k, 0, 3 + r] * Q[1, 0] + dF[k, 1, 3 + r] * Q[2, 0],
                  dF[k, 0, 3 + r] * Q[1, 1] + dF[k, 1, 3 + r] * Q[2, 1],
                  dF[k, 0, 3 + r] * Q[1, 2] + dF[k, 1, 3 + r] * Q[2, 2])
            al = a[0] * fl[0] + a[1] * fl[1] + a[2] * fl[2]
            for i in range(3):
                B9[k, 6 + i, 9 + r] -= fl[i]
                B9[k, i, 9 + r] -= d[i] * al
        for i in range(3):
            for j in range(3):
                B9[k, i, j] -= d[i] * as_ * d[j]
        # the axis' turn: -Tq = -arm d3, d(d3) = dphi x d3 = -d3^ dphi
        B9[k, 0, 1] -= arm * d[2]
        B9[k, 0, 2] += arm * d[1]
        B9[k, 1, 0] += arm * d[2]
        B9[k, 1, 2] -= arm * d[0]
        B9[k, 2, 0] -= arm * d[1]
        B9[k, 2, 1] += arm * d[0]
        for i in range(2):          # the constraints: dc/dv (dv = Q dp + Qa dspin) and dc/d|f_n|
            for j in range(3):
                B9[k, 9 + i, 3 + j] = (dc[k, i, 0] * Dv[0, j] + dc[k, i, 1] * Dv[1, j] + dc[k, i, 2] * Dv[2, j]
                                       + dc[k, i, 3] * g[j])
                B9[k, 9 + i, j] = (dc[k, i, 0] * Qa0 + dc[k, i, 1] * Qa[1] + dc[k, i, 2] * Qa[2]) * d[j]


@jit
def converged(fric, frame):
    """The multiplier points' constraints met: |c| <= EPS_DP |f_n| (STATIC: c is a force
    times a displacement) or |v_t| <= EPS_DP (HOLD), the planar solver's rule."""
    mode, cst, mult = fric[1], fric[11], fric[13]
    for k in range(mode.shape[0]):
        if mult[k]:
            tol = EPS_DP * frame[k, 0] if mode[k] == STATIC else EPS_DP
            for i in range(2):
                if not abs(cst[k, i]) <= tol:
                    return False
    return True


@jit
def update_modes(fric, frame, new):
    """new (n,) = every point's mode after a solve (FREE out of contact); True if any changed."""
    mode, lam, v, mus, kdir = fric[1], fric[2], fric[8], fric[14], fric[20]
    changed = False
    for k in range(mode.shape[0]):
        f = frame[k, 0]
        new[k] = next_mode(mode[k], f, v[k], lam[k], kdir[k], mus[k, 0], mus[k, 1]) if f > 0.0 else FREE
        turned = next_direction(mode[k], new[k], v[k], lam[k], kdir[k]) if f > 0.0 else False
        changed = changed or new[k] != mode[k] or turned
    return changed


@jit
def settle(fric, frame):
    """The planar settling rule: a multiplier point whose force leaves its cone (mu_s
    static, mu_d held) turns kinetic. True if any did."""
    mode, lam, mult, mus, kdir = fric[1], fric[2], fric[13], fric[14], fric[20]
    out = False
    for k in range(mode.shape[0]):
        f = frame[k, 0]
        if mult[k] and f > 0.0:
            mu = mus[k, 0] if mode[k] == STATIC else mus[k, 1]
            if not within_bound(math.sqrt(lam[k, 0] ** 2 + lam[k, 1] ** 2), mu, f):
                next_direction(mode[k], KINETIC, fric[8][k], lam[k], kdir[k])
                mode[k] = KINETIC
                out = True
    return out


@jit
def dissipation(fric, frame):
    """The friction's dissipation over the step, J: -sum F2 . v_t (>= 0 in the cone)."""
    v, F2 = fric[8], fric[9]
    w = 0.0
    for k in range(v.shape[0]):
        if frame[k, 0] > 0.0:
            w -= F2[k, 0] * v[k, 1] + F2[k, 1] * v[k, 2]
    return w
