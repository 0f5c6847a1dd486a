"""Stage 3, constraint forces: friction coefficients (Eq. 15-16) and the two friction laws
(docs/model.md §4). Everything per contact point, vectorised; the tangential force is a signed scalar
g along the wall's forward tangent t, so the contact force is F = -|f_n| n + g t (N).

dp is the point's displacement over the step (m); v = dp/dt, and both laws only use the
direction of v or the displacement itself, so dt cancels. Each function returns
(g, dg/dp): dg/dp (n, 2) is the derivative at a fixed mode, for the Newton tangent (the
coefficients' dependence on the contact angle is left out of it: it is small, and only
slows convergence, the residual stays exact).
"""
import numpy as np

# point modes (int8), kept from step to step
FREE, STATIC, KINETIC_POS, KINETIC_NEG, HOLD = 0, 1, 2, 3, 4   # ikuta
STICK, SLIDE = 1, 2                                            # coulomb
EPS_DP = 1e-14   # m: a tangential displacement this small over a step counts as zero


def coefficients(theta, mu_s0, mu_d0, mu_s_slope, mu_d_slope):
    """(mu_s, mu_d) at contact angles theta (rad): lines clamped at 0, mu_d <= mu_s."""
    mu_s = np.maximum(mu_s0 + mu_s_slope * theta, 0.0)
    mu_d = np.minimum(np.maximum(mu_d0 + mu_d_slope * theta, 0.0), mu_s)
    return mu_s, mu_d


def _rates(fr, dp):
    """Normal and tangential displacement and their gradients w.r.t. the point position."""
    vn = np.einsum("ij,ij->i", fr.n, dp)
    vt = np.einsum("ij,ij->i", fr.t, dp)
    k = fr.inv_rho
    dvn = fr.n + (k * vt)[:, None] * fr.tc      # the frame turns as the point moves along tc
    dvt = (1.0 - k * vn)[:, None] * fr.t + (k * vn)[:, None] * (fr.t - fr.tc)
    return vn, vt, dvn, dvt


def ikuta_velocity(f, fr, v, mu_s, mu_d):
    """Appendix A literally, at velocity v (n, 2) (the explicit scheme): the force collinear
    with -v whose normal part is f_n (A.1) if its tangential part is within mu_s|f_n| (A.3,
    static), else mu_d|f_n| against v_t (A.5-A.6, kinetic); no friction at v_t = 0.
    Returns g (n,), N."""
    vn, vt, _, _ = _rates(fr, v)
    in_cone = (vn > 0) & (np.abs(vt) <= mu_s * vn)
    return np.where(in_cone, -f * vt / np.where(vn > 0, vn, 1.0), -mu_d * f * np.sign(vt))


def ikuta_law(mode, f, vn, vt, lam, mu_s, mu_d):
    """Appendix A (docs/model.md §4) at the end of an implicit step, for points in fixed modes, in
    terms of |f_n| and the normal and tangential displacements vn, vt of the step.

    KINETIC_POS/NEG: g = -/+ mu_d|f_n| (sliding forward/backward).
    STATIC: g = lam, a multiplier with the constraint |f_n| v_t + lam v_n = 0, i.e. the
    force collinear with -v (A.1, tan beta = v_t/v_n); written this way it stays well posed
    as v -> 0, where it holds the point (v_t = 0) instead of dividing by v_n.
    HOLD: g = lam with the constraint v_t = 0 (docs/model.md §4's reversal while unloading).
    FREE: no friction.
    Returns g, the multiplier mask, the constraint c, the partials (dg/d|f_n|, dc/d|f_n|,
    dc/dvt, dc/dvn) and dc/dlam.
    """
    kin = (mode == KINETIC_POS) | (mode == KINETIC_NEG)
    s = np.where(mode == KINETIC_POS, 1.0, -1.0)
    st, hold = mode == STATIC, mode == HOLD
    mult = st | hold
    g = np.where(kin, -s * mu_d * f, np.where(mult, lam, 0.0))
    g_f = np.where(kin, -s * mu_d, 0.0)
    c = np.where(st, f * vt + lam * vn, np.where(hold, vt, 0.0))
    c_f, c_vn = np.where(st, vt, 0.0), np.where(st, lam, 0.0)
    c_vt = np.where(st, f, np.where(hold, 1.0, 0.0))
    return g, mult, c, (g_f, c_f, c_vt, c_vn), np.where(st, vn, 0.0)


def ikuta(mode, f, fp, fr, dp, lam, mu_s, mu_d):
    """ikuta_law at points (displacement dp over the step, d|f_n|/dP = fp n): returns g,
    dg/dp, the multiplier mask, and the constraint c with dc/dp and dc/dlam."""
    vn, vt, dvn, dvt = _rates(fr, dp)
    g, mult, c, (g_f, c_f, c_vt, c_vn), dcl = ikuta_law(mode, f, vn, vt, lam, mu_s, mu_d)
    dg = (g_f * fp)[:, None] * fr.n
    dc = (c_f * fp)[:, None] * fr.n + c_vt[:, None] * dvt + c_vn[:, None] * dvn
    return g, dg, mult, c, dc, dcl


def ikuta_next_modes(mode, active, f, fr, dp, lam, mu_s, mu_d):
    """Modes after a solve at fixed modes: consistent points keep theirs (so where static
    and kinetic are both consistent the previous one stays); the others switch."""
    vn, vt, _, _ = _rates(fr, dp)
    moving = np.abs(vt) > EPS_DP
    in_cone = (vn > 0) & (np.abs(vt) <= mu_s * vn * (1 + 1e-9) + EPS_DP)
    by_velocity = np.where(in_cone, STATIC,
                           np.where(moving, np.where(vt > 0, KINETIC_POS, KINETIC_NEG), HOLD))
    s = np.where(mode == KINETIC_POS, 1.0, -1.0)
    kin = (mode == KINETIC_POS) | (mode == KINETIC_NEG)
    ok_kin = kin & (s * vt > EPS_DP) & ~in_cone
    ok_static = (mode == STATIC) & (vn >= -EPS_DP) & (np.abs(lam) <= mu_s * f * (1 + 1e-9) + 1e-300)
    ok_hold = (mode == HOLD) & (vn <= EPS_DP) & (np.abs(lam) <= mu_d * f * (1 + 1e-9) + 1e-300)
    new = by_velocity.copy()
    # a kinetic point that reversed while unloading stops first (docs/model.md §4: hold it)
    reversed_ = kin & ~ok_kin & ~in_cone
    new = np.where(reversed_, HOLD, new)
    # a static point that is unloading is held; one whose load leaves the cone slides
    st_bad = (mode == STATIC) & ~ok_static
    new = np.where(st_bad, np.where(vn < -EPS_DP, HOLD, np.where(lam < 0, KINETIC_POS, KINETIC_NEG)), new)
    # a held point that cannot be held slides against the load it could not carry
    slip = (mode == HOLD) & ~ok_hold
    new = np.where(slip, np.where(vn > EPS_DP, STATIC, np.where(lam < 0, KINETIC_POS, KINETIC_NEG)), new)
    ok = ok_kin | ok_static | ok_hold
    new = np.where(ok, mode, new)
    return np.where(active, new, FREE).astype(np.int8)


def coulomb_law(stuck, f, vt, u_old, k_t, mu_s, mu_d):
    """Regularised stick-slip (docs/model.md §4): a tangential spring k_t (N/m) with elongation u
    (m) sticks while |k_t u| <= mu_lim |f_n| and slides at mu_lim |f_n| otherwise, with
    mu_lim = mu_s for a point stuck at the start of the step, mu_d for a sliding one.
    Returns g, the stick mask and the partials dg/d|f_n|, dg/dvt."""
    mu_lim = np.where(stuck, mu_s, mu_d)
    trial = -k_t * (u_old + vt)
    lim = mu_lim * f
    stick = np.abs(trial) <= lim
    sg = np.sign(trial)
    g = np.where(stick, trial, sg * lim)
    return g, stick, np.where(stick, 0.0, sg * mu_lim), np.where(stick, -k_t, 0.0)


def coulomb(stuck, f, fp, fr, dp, u_old, k_t, mu_s, mu_d):
    """coulomb_law at points (as ikuta): returns g, dg/dp and the stick mask."""
    _, vt, _, dvt = _rates(fr, dp)
    g, stick, g_f, g_vt = coulomb_law(stuck, f, vt, u_old, k_t, mu_s, mu_d)
    dg = (g_f * fp)[:, None] * fr.n + g_vt[:, None] * dvt
    return g, dg, stick
