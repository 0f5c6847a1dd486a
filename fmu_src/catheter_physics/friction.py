"""Stage 3, constraint forces: friction coefficients (Eq. 15-16) and the two friction laws
(docs/model.md §4). Each law is written once, for one contact point (POINT_LAWS: the
kernel compiles these functions, docs/model.md §6.5); the array functions the reference
uses apply them point by point. The tangential force is a signed scalar g along the
wall's forward tangent t, so the contact force is F = -|f_n| n + g t (N).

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
EPS_DP = 1e-14      # m: a tangential displacement this small over a step counts as zero
CONE_TOL = 1e-9     # relative: a displacement or force this close to its cone's edge is inside
FORCE_FLOOR = 1e-300  # N: the bound of a zero force still admits a multiplier of that size
# the one-point laws below, compiled into the kernel as they are (kernel/implicit.py: _laws)
POINT_LAWS = ("coefficients", "in_cone", "within_bound", "kinetic_force", "ikuta_point", "next_mode",
              "coulomb_point")

# The laws, each once. Written for one point (numba compiles them into the kernel,
# kernel/implicit.py) and, where they are plain arithmetic, for numpy arrays too; the
# array functions below apply the branching ones point by point (_each).


def coefficients(theta, mu_s0, mu_d0, mu_s_slope, mu_d_slope):
    """(mu_s, mu_d) at contact angles theta (rad), Eq. 15-16: lines clamped at 0,
    mu_d <= mu_s. Scalars or arrays."""
    mu_s = np.maximum(mu_s0 + mu_s_slope * theta, 0.0)
    mu_d = np.minimum(np.maximum(mu_d0 + mu_d_slope * theta, 0.0), mu_s)
    return mu_s, mu_d


def in_cone(vn, vt, mu_s):
    """Appendix A's static decision: the step's displacement (normal vn into the wall,
    tangential vt, m) lies in the static cone |v_t| <= mu_s v_n (to CONE_TOL and EPS_DP).
    In 3D, vt is |v_t|. Scalars or arrays."""
    return (vn > 0) & (np.abs(vt) <= mu_s * vn * (1 + CONE_TOL) + EPS_DP)


def within_bound(lam, mu, f):
    """A multiplier force lam (N) within its friction bound mu |f_n| (to CONE_TOL and
    FORCE_FLOOR). Scalars or arrays."""
    return np.abs(lam) <= mu * f * (1 + CONE_TOL) + FORCE_FLOOR


def kinetic_force(mu_d, f):
    """Appendix A's kinetic friction (A.5-A.6): its magnitude mu_d |f_n| (N), against the
    sliding direction. Scalars or arrays."""
    return mu_d * f


def ikuta_point(mode, f, vn, vt, lam, mu_d):
    """ikuta_law at one point: (g, is g a multiplier, c, dg/d|f_n|, dc/d|f_n|, dc/dvt,
    dc/dvn, dc/dlam)."""
    if mode == KINETIC_POS or mode == KINETIC_NEG:
        s = 1.0 if mode == KINETIC_POS else -1.0
        return -s * kinetic_force(mu_d, f), False, 0.0, -s * mu_d, 0.0, 0.0, 0.0, 0.0
    if mode == STATIC:
        return lam, True, f * vt + lam * vn, 0.0, vt, f, lam, vn
    if mode == HOLD:
        return lam, True, vt, 0.0, 0.0, 1.0, 0.0, 0.0
    return 0.0, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


def next_mode(mode, vn, vt, lam, f, mu_s, mu_d):
    """ikuta_next_modes at one point in contact: a point consistent with its mode keeps
    it (so where static and kinetic both are, the previous one stays); else it switches."""
    cone = in_cone(vn, vt, mu_s)
    kin = mode == KINETIC_POS or mode == KINETIC_NEG
    s = 1.0 if mode == KINETIC_POS else -1.0
    if ((kin and s * vt > EPS_DP and not cone)
            or (mode == STATIC and vn >= -EPS_DP and within_bound(lam, mu_s, f))
            or (mode == HOLD and vn <= EPS_DP and within_bound(lam, mu_d, f))):
        return mode
    if kin and not cone:
        return HOLD     # a kinetic point that reversed while unloading stops first (§4: hold it)
    if mode == STATIC:  # unloading: held; a load leaving the cone: slides against it
        return HOLD if vn < -EPS_DP else (KINETIC_POS if lam < 0 else KINETIC_NEG)
    if mode == HOLD:    # a held point that cannot be held slides against its load
        return STATIC if vn > EPS_DP else (KINETIC_POS if lam < 0 else KINETIC_NEG)
    if cone:
        return STATIC
    if np.abs(vt) > EPS_DP:
        return KINETIC_POS if vt > 0 else KINETIC_NEG
    return HOLD


def coulomb_point(stuck, f, vt, u_old, k_t, mu_s, mu_d):
    """coulomb_law at one point: (g, stick, dg/d|f_n|, dg/dvt)."""
    mu_lim = mu_s if stuck else mu_d
    trial = -k_t * (u_old + vt)
    lim = mu_lim * f
    if np.abs(trial) <= lim:
        return trial, True, 0.0, -k_t
    sg = np.sign(trial)
    return sg * lim, False, sg * mu_lim, 0.0


def _each(law, otypes, *args):
    """law applied point by point to arrays (the reference's form of a one-point law)."""
    return np.vectorize(law, otypes=otypes)(*args)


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
    cone = (vn > 0) & (np.abs(vt) <= mu_s * vn)    # A.3 at a velocity: no tolerance (in_cone's are m)
    return np.where(cone, -f * vt / np.where(vn > 0, vn, 1.0), -mu_d * f * np.sign(vt))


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
    g, mult, c, g_f, c_f, c_vt, c_vn, dcl = _each(ikuta_point, "d?dddddd", mode, f, vn, vt, lam, mu_d)
    return g, mult, c, (g_f, c_f, c_vt, c_vn), dcl


def ikuta(mode, f, fp, fr, dp, lam, mu_s, mu_d):
    """ikuta_law at points (displacement dp over the step, d|f_n|/dP = fp n): returns g,
    dg/dp, the multiplier mask, and the constraint c with dc/dp and dc/dlam."""
    vn, vt, dvn, dvt = _rates(fr, dp)
    g, mult, c, (g_f, c_f, c_vt, c_vn), dcl = ikuta_law(mode, f, vn, vt, lam, mu_s, mu_d)
    dg = (g_f * fp)[:, None] * fr.n
    dc = (c_f * fp)[:, None] * fr.n + c_vt[:, None] * dvt + c_vn[:, None] * dvn
    return g, dg, mult, c, dc, dcl


def ikuta_next_modes(mode, active, f, fr, dp, lam, mu_s, mu_d):
    """Modes after a solve at fixed modes (next_mode at each point in contact)."""
    vn, vt, _, _ = _rates(fr, dp)
    new = _each(next_mode, "b", mode, vn, vt, lam, f, mu_s, mu_d)
    return np.where(active, new, FREE).astype(np.int8)


def coulomb_law(stuck, f, vt, u_old, k_t, mu_s, mu_d):
    """Regularised stick-slip (docs/model.md §4): a tangential spring k_t (N/m) with elongation u
    (m) sticks while |k_t u| <= mu_lim |f_n| and slides at mu_lim |f_n| otherwise, with
    mu_lim = mu_s for a point stuck at the start of the step, mu_d for a sliding one.
    Returns g, the stick mask and the partials dg/d|f_n|, dg/dvt."""
    g, stick, g_f, g_vt = _each(coulomb_point, "d?dd", stuck, f, vt, u_old, k_t, mu_s, mu_d)
    return g, stick, g_f, g_vt


def coulomb(stuck, f, fp, fr, dp, u_old, k_t, mu_s, mu_d):
    """coulomb_law at points (as ikuta): returns g, dg/dp and the stick mask."""
    _, vt, _, dvt = _rates(fr, dp)
    g, stick, g_f, g_vt = coulomb_law(stuck, f, vt, u_old, k_t, mu_s, mu_d)
    dg = (g_f * fp)[:, None] * fr.n + g_vt[:, None] * dvt
    return g, dg, stick
