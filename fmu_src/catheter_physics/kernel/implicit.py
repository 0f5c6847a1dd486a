"""The implicit step (solvers/implicit.py) compiled: the same arithmetic, in the same order,
point by point instead of array by array, into buffers allocated once per model.

The laws are not rewritten here: friction.py's, contact.py's and solvers' one-point
laws (their POINT_LAWS) are compiled from their own code (_laws) and called point by
point; the tolerances are the stage modules' named constants.

Stages as in the numpy reference: geometry (nearest centerline point, radius table),
contact (penetration, Eq. 10), friction (both laws at fixed modes, the ikuta mode
rules), the Newton matrix of the banded augmented system and its LU (banded.py), the
mode rounds with their release and cycle-settling rules, step halving, the outputs.
Sums that numpy does pairwise (F_x, the output totals) are done pairwise here too, so
the two paths agree to round-off (tests/test_kernel_step.py).

Arrays (layouts: the constants below; kernel/__init__.py packs them):
    par   float64  parameters and the held inputs
    geo   float64  the centerline (segments, arcs, radius table), rest angles q0, joint
                   stiffnesses K, the kinks (vertex, inner bisector) for the line model
    st    float64  the state: t, x_b, v_b, F_x, jammed, then q, qd, mode, u_t, lam, g
    wk    float64  (W_ROWS, n) work rows; lu (19, 6n), rhs (6n), piv (6n) int64
    out   float64  the outputs: O_* scalars, then q, f_n, f_t (n each)
Entry points (explicit signatures: cache.py compiles and ships them):
    step(par, geo, st, st0, wk, lu, rhs, piv, out, dt)  one communication step in place
                   and its outputs, taken from the last Newton evaluation's rows (the wall
                   is not evaluated again); 0 done, 1 not solved after SPLIT_MAX halvings
                   (st restored from its copy st0, out untouched)
    outputs(par, geo, st, wk, out)   the outputs of a loaded state (the wall evaluated)
    native_step(ctx, dt, inputs_changed)   step for C callers (its docstring: ctx, codes)
"""
import math
from types import FunctionType

import numpy as np
from numba import carray, types
from numba.extending import intrinsic

from .. import contact, forces, friction, solvers, stepper, vessel
from ..solvers import implicit as ref
from . import banded
from .target import njit

# the modules whose laws or constants are compiled in (cache.py: the cache's freshness)
LAW_MODULES = (contact, forces, friction, solvers, ref, vessel)


def _laws(module):
    """The one-point laws of a stage module (its POINT_LAWS), compiled for the kernel from
    their one definition: numba compiles a copy of each function whose globals are the
    module's with the laws in their compiled form (numba resolves a global when it
    compiles, so a law that calls another, as next_mode calls in_cone, calls the compiled
    one). A dict by name."""
    scope = dict(vars(module))
    for name in module.POINT_LAWS:
        fn = getattr(module, name)
        scope[name] = njit()(FunctionType(fn.__code__, scope, name, fn.__defaults__))
    return {name: scope[name] for name in module.POINT_LAWS}


_friction, _contact, _solvers = _laws(friction), _laws(contact), _laws(solvers)
_coefficients, _ikuta_point, _coulomb_point = (_friction["coefficients"], _friction["ikuta_point"],
                                               _friction["coulomb_point"])
_next_mode, _within_bound = _friction["next_mode"], _friction["within_bound"]
_normal_magnitude, _too_deep, _substeps = _contact["normal_magnitude"], _contact["too_deep"], _solvers["substeps"]
INVALID_STATE, INVALID_FORCE, INVALID_DEPTH = stepper.INVALID_STATE, stepper.INVALID_FORCE, stepper.INVALID_DEPTH

NEWTON_MAX, MODE_ROUNDS_MAX, SPLIT_MAX = ref.NEWTON_MAX, ref.MODE_ROUNDS_MAX, ref.SPLIT_MAX
TOL_PHI, TOL_R, MAX_DPHI = ref.TOL_PHI, ref.TOL_R, ref.MAX_DPHI
EPS_DP = friction.EPS_DP
FREE, STATIC, KP, KN, HOLD = (friction.FREE, friction.STATIC, friction.KINETIC_POS,
                              friction.KINETIC_NEG, friction.HOLD)
STICK, SLIDE = friction.STICK, friction.SLIDE
_A = tuple(float(a) for a in forces._A)     # the line model's Gauss nodes and weights on [0, 1]
_WA = tuple(float(w) for w in forces._WA)

# par
(P_N, P_L, P_DAMP, P_RC, P_RV, P_KT, P_MAXSUB, P_LAW, P_LINE, P_LREF,
 P_V, P_KV, P_MUS0, P_MUD0, P_MUS_SLOPE, P_MUD_SLOPE, P_SIZE) = range(17)
LAW_IKUTA, LAW_COULOMB = 1.0, 2.0
# st
S_T, S_XB, S_VB, S_FX, S_JAM, S_HEAD = range(6)
S_Q, S_QD, S_MODE, S_UT, S_LAM, S_G = range(6)          # blocks of n after the head
# out
(O_TIME, O_TIPX, O_TIPY, O_TIPA, O_PX, O_PFX, O_FN, O_FT, O_COUNT, O_MAXPEN, O_JAM,
 O_BEYOND, O_HEAD) = range(13)
# wk rows
(W_PHI, W_PHI_OLD, W_PHI_CUR, W_POLD_X, W_POLD_Y, W_PX, W_PY, W_S, W_TX, W_TY,
 W_NX, W_NY, W_KRHO, W_DELTA, W_THETA, W_F, W_FP, W_MUS, W_MUD, W_DPX, W_DPY, W_G,
 W_DGX, W_DGY, W_C, W_DCX, W_DCY, W_DCL, W_FX, W_FY, W_A00, W_A01, W_A10, W_A11,
 W_NX_SUM, W_NY_SUM, W_LAM, W_LAM_CUR, W_Q, W_TMP, W_ACTIVE, W_MULT, W_STICK,
 W_MODE, W_MODE_NEW, W_MODE_TMP, W_COS, W_SIN, W_KBAR,
 W_A02, W_A12, W_DC2, W_HX, W_HY, W_DH00, W_DH01, W_DH02, W_DH10, W_DH11, W_DH12, W_ARM,
 W_TGX, W_TGY, W_HGX, W_HGY, W_TCX, W_TCY, W_DMAX, W_PW) = range(69)
# W_A02..W_HGY: the line contact model's (dF/dphi_k, dc/dphi_k, H_k, dH_k/dz_k, arm a_c,
# dF_k/dg_k, dH_k/dg_k); W_TCX, W_TCY: the centerline's tangent at the points (W_TX, W_TY
# is the wall's: they differ on a tapered wall, contact.py); W_DMAX: the line model's
# largest penetration of link k's nodes (NaN if one is NaN), for the outputs
W_ST2 = W_PW + 4     # W_PW..: _pairwise's stack (4 rows, used where n > 128)
W_ERR = W_ST2 + 6    # W_ST2.. : the trial state of a sub-step (q, qd, mode, u_t, lam, g)
W_ROWS = W_ERR + 4   # W_ERR..: a failed step's details, in column 0 (advance, _advance_kept)
KL = KU = 6
SEG_W = 9               # a packed segment's entries (_geometry)


@njit()
def _block_sum(a, start, n, stride):
    """numpy's pairwise_sum for n <= 128: a plain loop below 8, else 8 accumulators."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[start + i * stride]
        return r
    r0 = a[start]; r1 = a[start + stride]; r2 = a[start + 2 * stride]; r3 = a[start + 3 * stride]
    r4 = a[start + 4 * stride]; r5 = a[start + 5 * stride]; r6 = a[start + 6 * stride]
    r7 = a[start + 7 * stride]
    i = 8
    while i < n - (n % 8):
        b = start + i * stride
        r0 += a[b]; r1 += a[b + stride]; r2 += a[b + 2 * stride]; r3 += a[b + 3 * stride]
        r4 += a[b + 4 * stride]; r5 += a[b + 5 * stride]; r6 += a[b + 6 * stride]
        r7 += a[b + 7 * stride]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += a[start + i * stride]
        i += 1
    return r


@njit()
def _pairwise(a, n, pw):
    """numpy's pairwise sum of a[:n] (add.reduce), bit for bit: blocks of at most 128
    summed as above, halves (the first a multiple of 8 long) added. Written as a loop over
    an explicit stack (a recursive function does not load from numba's cache) kept in pw,
    the 4 rows wk[W_PW:W_PW + 4] (nothing allocated per call; they are n > 128 long where
    used, the stack at most log2(n) deep): pending ranges' start, length and stage (0, 1,
    2, as floats: exact), and the partial sums."""
    if n <= 128:
        return _block_sum(a, 0, n, 1)
    s0, sn, sg, vals = pw[0], pw[1], pw[2], pw[3]
    top, nv = 1, 0
    s0[0], sn[0], sg[0] = 0.0, n, 0.0
    while top:
        i = top - 1
        m = int(sn[i])
        if m <= 128:
            vals[nv] = _block_sum(a, int(s0[i]), m, 1)
            nv += 1
            top -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if sg[i] == 0:
            sg[i] = 1.0
            s0[top], sn[top], sg[top] = s0[i], n2, 0.0
            top += 1
        elif sg[i] == 1:
            sg[i] = 2.0
            s0[top], sn[top], sg[top] = s0[i] + n2, m - n2, 0.0
            top += 1
        else:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
            top -= 1
    return vals[0]


@njit()
def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else (0.0 if x == 0 else x))


@njit()
def _interp(x, xs, ys):
    """np.interp at one point (numpy's compiled algorithm)."""
    m = xs.size
    if x > xs[m - 1]:
        return ys[m - 1]
    if x < xs[0]:
        return ys[0]
    lo, hi = 0, m - 1
    while hi - lo > 1:                      # xs[lo] <= x < xs[hi]
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo if x < xs[m - 1] else m - 1
    if j == m - 1 or xs[j] == x:
        return ys[j]
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    r = slope * (x - xs[j]) + ys[j]
    if math.isnan(r):
        r = slope * (x - xs[j + 1]) + ys[j + 1]
        if math.isnan(r) and ys[j] == ys[j + 1]:
            r = ys[j]
    return r


@njit()
def _slope(s, rs, rR):
    """vessel.radius_slope at one point of a table of >= 2 rows: dR_v/ds of the table's
    piece that numpy's searchsorted(side='right'), clipped, picks; 0 outside the table."""
    m = rs.size
    if not (s >= rs[0] and s <= rs[m - 1]):
        return 0.0
    lo, hi = 0, m                           # lo: the number of rs <= s
    while lo < hi:
        mid = (lo + hi) // 2
        if rs[mid] <= s:
            lo = mid + 1
        else:
            hi = mid
    i = min(max(lo, 1), m - 1)
    return (rR[i] - rR[i - 1]) / (rs[i] - rs[i - 1])


@njit()
def _geometry(geo):
    """Views of the packed centerline and chain (compiled.pack_geometry): segments, arcs,
    radius table, rest angles q0, joint stiffnesses K, kinks (vx, vy, bx, by); geo[3:5] is
    the modelled arclength range (s_lo, s_hi)."""
    ms, ma, nr, n = int(geo[0]), int(geo[1]), int(geo[2]), int(geo[5])
    o = 6
    seg = geo[o:o + SEG_W * ms].reshape((ms, SEG_W)); o += SEG_W * ms  # ax, ay, dx, dy, s0, L2, L1, tx, ty
    arc = geo[o:o + 7 * ma].reshape((ma, 7)); o += 7 * ma      # cx, cy, r, a0, sweep, s0, s per rad
    rs = geo[o:o + nr]; o += nr
    rR = geo[o:o + nr]; o += nr
    o2 = o + 2 * n
    nk = int(geo[o2])
    return seg, arc, rs, rR, geo[o:o + n], geo[o + n:o2], geo[o2 + 1:o2 + 1 + 4 * nk].reshape((nk, 4))


@njit()
def _points(x_b, phi, l, px, py, cs, sn):
    """kinematics.points (p_1..p_n), keeping cos and sin of phi for the later stages."""
    n = phi.size
    cx = 0.0
    cy = 0.0
    for k in range(n):
        c, s = math.cos(phi[k]), math.sin(phi[k])
        cs[k], sn[k] = c, s
        cx += c
        cy += s
        px[k] = x_b + l * cx
        py[k] = l * cy


@njit()
def _frame_at(seg, arc, rs, rR, R_c, R_v, Px, Py, c_phi, s_phi):
    """vessel.nearest and contact.frame at one point P on a link of direction phi (its
    cos and sin): (n_x, n_y, t_x, t_y, tc_x, tc_y, inv_rho, delta, theta, s, grad): (n, t)
    the wall's frame, tc the centerline's tangent, grad = |grad delta| (1 unless tapered)."""
    nx, ny, tx, ty, tcx, tcy, krho, delta, cos_th, s, grad = _frame(seg, arc, rs, rR, R_c, R_v, Px, Py, c_phi, s_phi)
    return nx, ny, tx, ty, tcx, tcy, krho, delta, math.acos(cos_th), s, grad


@njit(inline=True)
def _frame(seg, arc, rs, rR, R_c, R_v, Px, Py, c_phi, s_phi):
    """_frame_at with cos(theta) (clipped to 1) in place of theta, inlined into _wall's
    loop (a call with these 10 arguments and a tuple back costs a third of the point's
    work; the line model calls it through _frame_at, not inlined, to keep the compile
    time). The nearest segment's and arc's values are kept from the search, not
    computed again."""
    ms, ma = seg.shape[0], arc.shape[0]
    best = np.inf
    cx = cy = s = tx = ty = krho = 0.0
    s_rate = 1.0                     # ds/dx along the centerline (vessel.nearest)
    if ms:
        kbest = -1
        bd = np.inf
        ax = ay = dx = dy = traw = tau = side = 0.0
        for m in range(ms):
            ax_, ay_, dx_, dy_ = seg[m, 0], seg[m, 1], seg[m, 2], seg[m, 3]
            rx_, ry_ = Px - ax_, Py - ay_
            traw_ = (rx_ * dx_ + ry_ * dy_) / seg[m, 5]
            tau_ = min(max(traw_, -np.inf if m == 0 else 0.0), np.inf if m == ms - 1 else 1.0)
            side_ = 0.0
            if traw_ == tau_:
                side_ = (ry_ * dx_ - rx_ * dy_) / seg[m, 6]
                d = abs(side_)
            else:
                ex, ey = Px - (ax_ + tau_ * dx_), Py - (ay_ + tau_ * dy_)
                if kbest >= 0 and max(abs(ex), abs(ey)) >= bd:
                    # hypot(ex, ey) >= max(|ex|, |ey|) (rounded faithfully): not nearer than
                    # the nearest so far, so not chosen; hypot is not needed for that
                    continue
                d = math.hypot(ex, ey)
            if d < bd or kbest < 0:
                bd, kbest = d, m
                ax, ay, dx, dy, traw, tau, side = ax_, ay_, dx_, dy_, traw_, tau_, side_
        m = kbest
        best = bd
        L1, tx, ty = seg[m, 6], seg[m, 7], seg[m, 8]
        if traw == tau:
            cx, cy = Px - side * (-ty), Py - side * tx     # -ty = -dy / L1 exactly
        else:
            cx, cy = ax + tau * dx, ay + tau * dy
        s = seg[m, 4] + tau * L1
        if traw != tau and best > 0:
            nvx, nvy = (Px - cx) / best, (Py - cy) / best
            sg = _sign((nvy * tx + (-nvx) * ty) + vessel.SIGN_TIE)
            tx, ty = nvy * sg, -nvx * sg
            krho = 1.0 / best
            s_rate = 0.0
    if ma:
        kbest = -1
        bd = np.inf
        rvx = rvy = rn = rel = sg = 0.0
        for m in range(ma):
            rvx_, rvy_ = Px - arc[m, 0], Py - arc[m, 1]
            rn_ = math.hypot(rvx_, rvy_)
            if abs(rn_ - arc[m, 2]) >= best:
                # no nearer than the nearest segment, whatever its angle: it cannot be
                # chosen (bd < best below), so its angle (atan2, the costliest part of a
                # point's frame) is not needed; the choice is the same
                d, sg_, rel_ = np.inf, 0.0, 0.0
            else:
                ang = math.atan2(rvy_, rvx_)
                sg_ = _sign(arc[m, 4])
                rel_ = ((ang - arc[m, 3]) * sg_) % (2 * np.pi)
                d = abs(rn_ - arc[m, 2]) if (rel_ <= abs(arc[m, 4]) and rn_ > 0) else np.inf
            if d < bd or kbest < 0:
                bd, kbest = d, m
                rvx, rvy, rn, rel, sg = rvx_, rvy_, rn_, rel_, sg_
        if bd < best:
            m = kbest
            hx, hy = rvx / rn, rvy / rn
            best = bd
            cx, cy = arc[m, 0] + arc[m, 2] * hx, arc[m, 1] + arc[m, 2] * hy
            s = arc[m, 5] + rel * arc[m, 6]
            tx, ty = sg * (-hy), sg * hx
            krho = _sign(rn - arc[m, 2]) / rn
            s_rate = arc[m, 6] / rn
    lx, ly = Px - cx, Py - cy
    dist = math.hypot(lx, ly)
    if dist == 0:
        nx, ny = -ty, tx
        krho = 0.0
    else:
        nx, ny = lx / dist, ly / dist
    Rv = R_v if rs.size == 0 else _interp(s, rs, rR)
    delta = dist + R_c - Rv
    tcx, tcy, grad = tx, ty, 1.0
    if rs.size > 1:                  # a tapered wall: its frame (contact.frame)
        m_w = _slope(s, rs, rR) * s_rate
        if m_w != 0:
            grad = math.sqrt(1.0 + m_w * m_w)
            nx, ny, tx, ty = ((nx - m_w * tcx) / grad, (ny - m_w * tcy) / grad,
                              (tcx + m_w * nx) / grad, (tcy + m_w * ny) / grad)
    cos_th = abs(c_phi * tx + s_phi * ty)
    return nx, ny, tx, ty, tcx, tcy, krho, delta, min(cos_th, 1.0), s, grad


@njit()
def _wall(par, geo, wk, x_b, phi):
    """Points, contact frame, |f_n| and its derivative at link angles phi (forces.wall)."""
    n = phi.size
    seg, arc, rs, rR, _, _, kinks = _geometry(geo)
    px, py = wk[W_PX], wk[W_PY]
    cs, sn = wk[W_COS], wk[W_SIN]
    _points(x_b, phi, par[P_L], px, py, cs, sn)
    R_c, R_v, K_v = par[P_RC], par[P_RV], par[P_KV]
    # theta only enters mu_s, mu_d through their slopes: with both 0, slope * theta is the
    # same zero for any finite theta in [0, pi], so acos is needed only for a NaN
    flat = par[P_MUS_SLOPE] == 0.0 and par[P_MUD_SLOPE] == 0.0
    tapered = rs.size > 1            # else tc = t: W_TCX, W_TCY are not kept (_evaluate)
    for i in range(n):
        nx, ny, tx, ty, tcx, tcy, krho, delta, cos_th, s, grad = _frame(seg, arc, rs, rR, R_c, R_v, px[i], py[i],
                                                                        cs[i], sn[i])
        theta = 0.0 if flat and not math.isnan(cos_th) else math.acos(cos_th)
        wk[W_NX, i], wk[W_NY, i] = nx, ny
        wk[W_TX, i], wk[W_TY, i], wk[W_KRHO, i] = tx, ty, krho
        if tapered:
            wk[W_TCX, i], wk[W_TCY, i] = tcx, tcy
        wk[W_DELTA, i], wk[W_THETA, i], wk[W_S, i] = delta, theta, s
        f, fp = _normal_magnitude(delta, K_v)
        # contact.normal_force: times |grad delta| and its square (x 1.0 is exact)
        wk[W_F, i] = f * grad
        wk[W_FP, i] = fp * (grad * grad)


@njit()
def _evaluate(par, geo, wk, x_b, phi, mode, lam, u_t):
    """forces.evaluate at fixed modes: friction, F = -|f_n| n + g t and A = dF/dP."""
    if par[P_LINE] != 0.0:
        _evaluate_line(par, geo, wk, x_b, phi, mode, lam, u_t)
        return
    n = phi.size
    _wall(par, geo, wk, x_b, phi)
    ikuta = par[P_LAW] == LAW_IKUTA
    k_t = par[P_KT]
    tapered = geo[2] > 1             # a radius table (_wall)
    for i in range(n):
        nx, ny, tx, ty, k = wk[W_NX, i], wk[W_NY, i], wk[W_TX, i], wk[W_TY, i], wk[W_KRHO, i]
        tcx, tcy = (wk[W_TCX, i], wk[W_TCY, i]) if tapered else (tx, ty)
        f, fp = wk[W_F, i], wk[W_FP, i]
        active = wk[W_DELTA, i] > 0
        mu_s, mu_d = _coefficients(wk[W_THETA, i], par[P_MUS0], par[P_MUD0], par[P_MUS_SLOPE], par[P_MUD_SLOPE])
        dpx, dpy = wk[W_PX, i] - wk[W_POLD_X, i], wk[W_PY, i] - wk[W_POLD_Y, i]
        vn = nx * dpx + ny * dpy
        vt = tx * dpx + ty * dpy
        # friction._rates: the frame turns with motion along the centerline's tangent tc
        dvnx, dvny = nx + (k * vt) * tcx, ny + (k * vt) * tcy
        dvtx = (1.0 - k * vn) * tx + (k * vn) * (tx - tcx)
        dvty = (1.0 - k * vn) * ty + (k * vn) * (ty - tcy)
        stick = False
        if ikuta:   # friction.ikuta
            g, mult, c, g_f, c_f, c_vt, c_vn, dcl = _ikuta_point(mode[i], f, vn, vt, lam[i], mu_d)
            mult = mult and active
            if not active:
                g = 0.0
            dgx, dgy = (g_f * fp) * nx, (g_f * fp) * ny
            dcx = ((c_f * fp) * nx + c_vt * dvtx) + c_vn * dvnx
            dcy = ((c_f * fp) * ny + c_vt * dvty) + c_vn * dvny
        else:       # friction.coulomb
            g, stick, g_f, g_vt = _coulomb_point(mode[i] != SLIDE, f, vt, u_t[i], k_t, mu_s, mu_d)
            mult = False
            c = dcx = dcy = dcl = 0.0
            dgx, dgy = (g_f * fp) * nx + g_vt * dvtx, (g_f * fp) * ny + g_vt * dvty
        wk[W_MUS, i], wk[W_MUD, i] = mu_s, mu_d
        wk[W_DPX, i], wk[W_DPY, i] = dpx, dpy
        wk[W_G, i] = g
        wk[W_C, i], wk[W_DCX, i], wk[W_DCY, i], wk[W_DCL, i] = c, dcx, dcy, dcl
        wk[W_ACTIVE, i] = 1.0 if active else 0.0
        wk[W_MULT, i] = 1.0 if mult else 0.0
        wk[W_STICK, i] = 1.0 if stick else 0.0
        wk[W_FX, i] = -f * nx + g * tx
        wk[W_FY, i] = -f * ny + g * ty
        fk, gk = f * k, g * k
        wk[W_A00, i] = (((-fp) * nx) * nx - (fk * tx) * tcx) - (gk * nx) * tcx + tx * dgx
        wk[W_A01, i] = (((-fp) * nx) * ny - (fk * tx) * tcy) - (gk * nx) * tcy + tx * dgy
        wk[W_A10, i] = (((-fp) * ny) * nx - (fk * ty) * tcx) - (gk * ny) * tcx + ty * dgx
        wk[W_A11, i] = (((-fp) * ny) * ny - (fk * ty) * tcy) - (gk * ny) * tcy + ty * dgy


@njit()
def _line_link(seg, arc, rs, rR, kinks, par, Px, Py, Ux, Uy):
    """The quadrature over link k (forces.line_split, line_nodes, _evaluate_line): split
    where the link crosses a kink's inner bisector (else in the middle), the Gauss nodes
    of both pieces, and their sums (f, S, F_n, H_n) with derivatives (df, dS, dF_n, dH_n;
    z = (p_k, phi_k)), the friction's spread over the nodes (T = sum |f_n,j| t_j,
    Q = sum a_j |f_n,j| t_j) with derivatives, and the nodes' largest penetration."""
    l, K_v, R_c, R_v = par[P_L], par[P_KV], par[P_RC], par[P_RV]
    dUx, dUy = -Uy, Ux
    a_s, ds0, ds1, ds2 = 0.5, 0.0, 0.0, 0.0
    for q in range(kinks.shape[0]):
        Vx, Vy, bx, by = kinks[q, 0], kinks[q, 1], kinks[q, 2], kinks[q, 3]
        bpx, bpy = -by, bx
        rx, ry = Px - Vx, Py - Vy
        ub = Ux * bpx + Uy * bpy
        ubs = ub if ub != 0 else 1.0
        a = (rx * bpx + ry * bpy) / (l * ubs)
        t = (rx * bx + ry * by) - a * l * (Ux * bx + Uy * by)
        if ub != 0 and a > 0 and a < 1 and t > 0:
            a_s = a
            ds0, ds1 = bpx / (l * ubs), bpy / (l * ubs)
            ds2 = -a * (dUx * bpx + dUy * bpy) / ubs
            break
    lw = l / par[P_LREF]
    Fx = Fy = Hx = Hy = 0.0
    df0 = df1 = df2 = dS0 = dS1 = dS2 = 0.0
    F00 = F01 = F02 = F10 = F11 = F12 = 0.0
    G00 = G01 = G02 = G10 = G11 = G12 = 0.0
    Tx = Ty = Qx = Qy = 0.0
    T00 = T01 = T02 = T10 = T11 = T12 = 0.0
    Q00 = Q01 = Q02 = Q10 = Q11 = Q12 = 0.0
    w0 = w1 = w2 = w3 = w4 = w5 = w6 = w7 = 0.0      # fw_j and a_j fw_j: numpy sums them pairwise
    v0 = v1 = v2 = v3 = v4 = v5 = v6 = v7 = 0.0
    maxd = -np.inf
    nan = False
    m = len(_A)
    for j in range(2 * m):
        if j < m:
            arm, W, darm, dW = a_s * _A[j], a_s * _WA[j], _A[j], _WA[j]
        else:
            arm, W = a_s + (1 - a_s) * _A[j - m], (1 - a_s) * _WA[j - m]
            darm, dW = 1 - _A[j - m], -_WA[j - m]
        al = arm * l
        Xx, Xy = Px - al * Ux, Py - al * Uy
        nx, ny, tx, ty, tcx, tcy, kk, delta, _, _, grad = _frame_at(seg, arc, rs, rR, R_c, R_v, Xx, Xy, Ux, Uy)
        if delta > maxd:
            maxd = delta
        nan |= math.isnan(delta)
        fn, fpn = _normal_magnitude(delta, K_v)
        f = fn * grad                           # contact.normal_force
        Wn = W * lw
        fw, fpw, f_unit = f * Wn, (fpn * (grad * grad)) * Wn, f * lw
        da0, da1, da2 = darm * ds0, darm * ds1, darm * ds2
        lUx, lUy = l * Ux, l * Uy
        D00, D01, D02 = 1.0 - lUx * da0, 0.0 - lUx * da1, (-al) * dUx - lUx * da2
        D10, D11, D12 = 0.0 - lUy * da0, 1.0 - lUy * da1, (-al) * dUy - lUy * da2
        fWd = f_unit * dW
        d0 = fpw * (nx * D00 + ny * D10) + fWd * ds0
        d1 = fpw * (nx * D01 + ny * D11) + fWd * ds1
        d2 = fpw * (nx * D02 + ny * D12) + fWd * ds2
        # the node's motion along the centerline (tc): the wall's frame turns with it
        t0, t1, t2 = tcx * D00 + tcy * D10, tcx * D01 + tcy * D11, tcx * D02 + tcy * D12
        fk = fw * kk
        A00, A01, A02 = -(nx * d0) - (fk * tx) * t0, -(nx * d1) - (fk * tx) * t1, -(nx * d2) - (fk * tx) * t2
        A10, A11, A12 = -(ny * d0) - (fk * ty) * t0, -(ny * d1) - (fk * ty) * t1, -(ny * d2) - (fk * ty) * t2
        Fnx, Fny = -(fw * nx), -(fw * ny)
        Fx += Fnx; Fy += Fny
        Hx += arm * Fnx; Hy += arm * Fny
        F00 += A00; F01 += A01; F02 += A02; F10 += A10; F11 += A11; F12 += A12
        G00 += arm * A00 + Fnx * da0; G01 += arm * A01 + Fnx * da1; G02 += arm * A02 + Fnx * da2
        G10 += arm * A10 + Fny * da0; G11 += arm * A11 + Fny * da1; G12 += arm * A12 + Fny * da2
        df0 += d0; df1 += d1; df2 += d2
        # the friction's share of this node along its own tangent (forces._evaluate_line)
        fwx, fwy = fw * tx, fw * ty
        Tx += fwx; Ty += fwy
        Qx += (arm * fw) * tx; Qy += (arm * fw) * ty
        e00, e01, e02 = tx * d0 - (fk * nx) * t0, tx * d1 - (fk * nx) * t1, tx * d2 - (fk * nx) * t2
        e10, e11, e12 = ty * d0 - (fk * ny) * t0, ty * d1 - (fk * ny) * t1, ty * d2 - (fk * ny) * t2
        T00 += e00; T01 += e01; T02 += e02; T10 += e10; T11 += e11; T12 += e12
        Q00 += arm * e00 + fwx * da0; Q01 += arm * e01 + fwx * da1; Q02 += arm * e02 + fwx * da2
        Q10 += arm * e10 + fwy * da0; Q11 += arm * e11 + fwy * da1; Q12 += arm * e12 + fwy * da2
        dS0 += arm * d0 + fw * da0; dS1 += arm * d1 + fw * da1; dS2 += arm * d2 + fw * da2
        af = arm * fw
        if j == 0:
            w0, v0 = fw, af
        elif j == 1:
            w1, v1 = fw, af
        elif j == 2:
            w2, v2 = fw, af
        elif j == 3:
            w3, v3 = fw, af
        elif j == 4:
            w4, v4 = fw, af
        elif j == 5:
            w5, v5 = fw, af
        elif j == 6:
            w6, v6 = fw, af
        else:
            w7, v7 = fw, af
    f = ((w0 + w1) + (w2 + w3)) + ((w4 + w5) + (w6 + w7))
    S = ((v0 + v1) + (v2 + v3)) + ((v4 + v5) + (v6 + v7))
    return (f, S, Fx, Fy, Hx, Hy, df0, df1, df2, dS0, dS1, dS2,
            F00, F01, F02, F10, F11, F12, G00, G01, G02, G10, G11, G12,
            (Tx, Ty, Qx, Qy, T00, T01, T02, T10, T11, T12, Q00, Q01, Q02, Q10, Q11, Q12),
            np.nan if nan else maxd)


@njit()
def _evaluate_line(par, geo, wk, x_b, phi, mode, lam, u_t):
    """forces._evaluate_line: per link, the nodes' resultant and first moment, the
    friction's law at the centre of pressure and its force spread over the nodes, and
    their derivatives along z_k = (p_k, phi_k)."""
    n = phi.size
    seg, arc, rs, rR, _, _, kinks = _geometry(geo)
    l, k_t = par[P_L], par[P_KT]
    px, py, cs, sn = wk[W_PX], wk[W_PY], wk[W_COS], wk[W_SIN]
    _points(x_b, phi, l, px, py, cs, sn)
    ikuta = par[P_LAW] == LAW_IKUTA
    for k in range(n):
        Ux, Uy = cs[k], sn[k]
        dUx, dUy = -Uy, Ux
        Px, Py = px[k], py[k]
        (f, S, Fnx, Fny, Hnx, Hny, df0, df1, df2, dS0, dS1, dS2,
         F00, F01, F02, F10, F11, F12, G00, G01, G02, G10, G11, G12,
         (Tx, Ty, Qx, Qy, T00, T01, T02, T10, T11, T12, Q00, Q01, Q02, Q10, Q11, Q12), dmax) = _line_link(
            seg, arc, rs, rR, kinks, par, Px, Py, Ux, Uy)
        on = f > 0
        fs = f if on else 1.0
        arm = S / fs if on else 0.5
        if on:
            da0, da1, da2 = (dS0 - arm * df0) / fs, (dS1 - arm * df1) / fs, (dS2 - arm * df2) / fs
        else:
            da0 = da1 = da2 = 0.0
        arml = arm * l
        xcx, xcy = Px - arml * Ux, Py - arml * Uy
        lUx, lUy = l * Ux, l * Uy
        D00, D01, D02 = 1.0 - lUx * da0, 0.0 - lUx * da1, (-arml) * dUx - lUx * da2
        D10, D11, D12 = 0.0 - lUy * da0, 1.0 - lUy * da1, (-arml) * dUy - lUy * da2
        po = wk[W_PHI_OLD, k]
        Uox, Uoy = math.cos(po), math.sin(po)
        dpx = (Px - wk[W_POLD_X, k]) - arml * (Ux - Uox)
        dpy = (Py - wk[W_POLD_Y, k]) - arml * (Uy - Uoy)
        lUox, lUoy = l * Uox, l * Uoy
        E00, E01, E02 = D00 + lUox * da0, D01 + lUox * da1, D02 + lUox * da2
        E10, E11, E12 = D10 + lUoy * da0, D11 + lUoy * da1, D12 + lUoy * da2
        nx, ny, tx, ty, tcx, tcy, kc, _, theta, _, _ = _frame_at(seg, arc, rs, rR, par[P_RC], par[P_RV], xcx, xcy,
                                                                 Ux, Uy)
        mu_s, mu_d = _coefficients(theta, par[P_MUS0], par[P_MUD0], par[P_MUS_SLOPE], par[P_MUD_SLOPE])
        vn = nx * dpx + ny * dpy
        vt = tx * dpx + ty * dpy
        # x_c's motion along the centerline (tc) per dz
        t0, t1, t2 = tcx * D00 + tcy * D10, tcx * D01 + tcy * D11, tcx * D02 + tcy * D12
        kvt, kvn = kc * vt, kc * vn
        dvn0 = (nx * E00 + ny * E10) + kvt * t0
        dvn1 = (nx * E01 + ny * E11) + kvt * t1
        dvn2 = (nx * E02 + ny * E12) + kvt * t2
        dvt0 = (tx * E00 + ty * E10) - kvn * t0
        dvt1 = (tx * E01 + ty * E11) - kvn * t1
        dvt2 = (tx * E02 + ty * E12) - kvn * t2
        c = dcl = 0.0
        dc0 = dc1 = dc2 = 0.0
        mult = stick = False
        if ikuta:   # friction.ikuta_law
            g, mult, c, g_f, c_f, c_vt, c_vn, dcl = _ikuta_point(mode[k], f, vn, vt, lam[k], mu_d)
            mult = mult and on
            if not on:
                g = 0.0
                dg0 = dg1 = dg2 = 0.0
            else:
                dg0, dg1, dg2 = g_f * df0, g_f * df1, g_f * df2
            dc0 = (c_f * df0 + c_vt * dvt0) + c_vn * dvn0
            dc1 = (c_f * df1 + c_vt * dvt1) + c_vn * dvn1
            dc2 = (c_f * df2 + c_vt * dvt2) + c_vn * dvn2
        else:       # friction.coulomb_law
            g, stick, g_f, g_vt = _coulomb_point(mode[k] != SLIDE, f, vt, u_t[k], k_t, mu_s, mu_d)
            dg0, dg1, dg2 = g_f * df0 + g_vt * dvt0, g_f * df1 + g_vt * dvt1, g_f * df2 + g_vt * dvt2
        # g spread over the nodes: F_t = gam T, H_t = gam Q, gam = g / |f_n,k|
        if on:
            gam = g / fs
            dgam0, dgam1, dgam2 = (dg0 - gam * df0) / fs, (dg1 - gam * df1) / fs, (dg2 - gam * df2) / fs
        else:
            gam = dgam0 = dgam1 = dgam2 = 0.0
        wk[W_NX, k], wk[W_NY, k], wk[W_TX, k], wk[W_TY, k], wk[W_KRHO, k] = nx, ny, tx, ty, kc
        wk[W_F, k], wk[W_MUS, k], wk[W_MUD, k], wk[W_DMAX, k] = f, mu_s, mu_d, dmax
        wk[W_DPX, k], wk[W_DPY, k] = dpx, dpy
        wk[W_G, k] = g
        wk[W_C, k], wk[W_DCX, k], wk[W_DCY, k], wk[W_DC2, k], wk[W_DCL, k] = c, dc0, dc1, dc2, dcl
        wk[W_ACTIVE, k] = 1.0 if on else 0.0
        wk[W_MULT, k] = 1.0 if mult else 0.0
        wk[W_STICK, k] = 1.0 if stick else 0.0
        wk[W_FX, k], wk[W_FY, k] = Fnx + gam * Tx, Fny + gam * Ty
        wk[W_HX, k], wk[W_HY, k] = Hnx + gam * Qx, Hny + gam * Qy
        wk[W_A00, k] = (F00 + Tx * dgam0) + gam * T00
        wk[W_A01, k] = (F01 + Tx * dgam1) + gam * T01
        wk[W_A02, k] = (F02 + Tx * dgam2) + gam * T02
        wk[W_A10, k] = (F10 + Ty * dgam0) + gam * T10
        wk[W_A11, k] = (F11 + Ty * dgam1) + gam * T11
        wk[W_A12, k] = (F12 + Ty * dgam2) + gam * T12
        wk[W_DH00, k] = (G00 + Qx * dgam0) + gam * Q00
        wk[W_DH01, k] = (G01 + Qx * dgam1) + gam * Q01
        wk[W_DH02, k] = (G02 + Qx * dgam2) + gam * Q02
        wk[W_DH10, k] = (G10 + Qy * dgam0) + gam * Q10
        wk[W_DH11, k] = (G11 + Qy * dgam1) + gam * Q11
        wk[W_DH12, k] = (G12 + Qy * dgam2) + gam * Q12
        wk[W_ARM, k] = arm
        wk[W_TGX, k], wk[W_TGY, k] = Tx / fs, Ty / fs
        wk[W_HGX, k], wk[W_HGY, k] = Qx / fs, Qy / fs


@njit()
def _solve(par, geo, wk, lu, rhs, piv, x_b1, q_old, q0, mode, lam_in, u_t, h):
    """Newton at fixed modes from wk[W_PHI] and lam_in; the result in wk[W_PHI],
    wk[W_LAM] and the evaluation rows. Returns True when it converged."""
    n = q_old.size
    l, damp = par[P_L], par[P_DAMP]
    line = par[P_LINE] != 0.0
    K = _geometry(geo)[5]
    kbar = wk[W_KBAR]
    for k in range(n):
        kbar[k] = K[k] + damp / h
    phi, lam, q, Nx, Ny = wk[W_PHI], wk[W_LAM], wk[W_Q], wk[W_NX_SUM], wk[W_NY_SUM]
    for i in range(n):
        lam[i] = lam_in[i]
    for _ in range(NEWTON_MAX):
        _evaluate(par, geo, wk, x_b1, phi, mode, lam, u_t)
        prev = 0.0
        for k in range(n):
            q[k] = phi[k] - prev
            prev = phi[k]
        ax = ay = 0.0
        for k in range(n - 1, -1, -1):
            ax += wk[W_FX, k]
            ay += wk[W_FY, k]
            Nx[k], Ny[k] = ax, ay
        r_ok = True
        tau_next = 0.0
        for k in range(n - 1, -1, -1):
            tau = K[k] * (q[k] - q0[k]) + damp * (q[k] - q_old[k]) / h
            if line:
                R = (tau - tau_next) - l * ((-wk[W_SIN, k]) * (Nx[k] - wk[W_HX, k]) + wk[W_COS, k] * (Ny[k] - wk[W_HY, k]))
            else:
                R = (tau - tau_next) - l * ((-wk[W_SIN, k]) * Nx[k] + wk[W_COS, k] * Ny[k])
            tau_next = tau
            rhs[6 * k] = -R
            if not (abs(R) <= TOL_R * kbar[k]):
                r_ok = False
        c_ok = True
        for k in range(n):
            if wk[W_MULT, k] != 0.0:
                c_len = abs(wk[W_C, k]) / (wk[W_F, k] if wk[W_DCL, k] != 0 else 1.0)
                if not (c_len <= EPS_DP):
                    c_ok = False
        if r_ok and c_ok:
            return True
        _newton_matrix(wk, lu, kbar, l, phi, line)
        for k in range(n):
            b = 6 * k
            rhs[b + 1] = rhs[b + 2] = rhs[b + 3] = rhs[b + 4] = 0.0
            rhs[b + 5] = -wk[W_C, k] if wk[W_MULT, k] != 0.0 else -lam[k]
        if banded.gbtrf(lu, piv, KL, KU) != 0:
            return False
        banded.gbtrs(lu, piv, KL, KU, rhs)
        big = 0.0
        for k in range(n):
            a = abs(rhs[6 * k])
            if a > big or math.isnan(a):
                big = a
            if math.isnan(big):
                break
        if not math.isfinite(big):
            return False
        scale = min(1.0, MAX_DPHI / big) if big > 0 else 1.0
        for k in range(n):
            phi[k] = phi[k] + scale * rhs[6 * k]
            lam[k] = lam[k] + scale * rhs[6 * k + 5]
        if big < TOL_PHI:
            _evaluate(par, geo, wk, x_b1, phi, mode, lam, u_t)
            return True
    return False


@njit()
def _newton_matrix(wk, lu, kbar, l, phi, line):
    """The banded augmented Newton matrix (solvers/implicit._pattern's entries), written
    straight into the factor array (banded.py's layout), one block of 6 columns at a time."""
    n = phi.size
    w = lu.shape[1]
    for c in range(6):
        for d in range(w):
            lu[c, d] = 0.0
    off = KL + KU   # lu[c, off + r - c] = A[r, c]
    for k in range(n):
        b = 6 * k
        if k < n - 1:   # block k + 1's columns, before block k writes into them
            for c in range(b + 6, b + 12):
                for d in range(w):
                    lu[c, d] = 0.0
        ux, uy = wk[W_COS, k], wk[W_SIN, k]   # of phi: _evaluate just ran
        dux, duy = -uy, ux
        for a in range(2):
            lu[b + 1 + a, off] = 1.0
            lu[b + 3 + a, off] = 1.0
            if k > 0:
                lu[b - 6 + 1 + a, off + 6] = -1.0        # A[b+1+a, b-6+1+a]
            if k < n - 1:
                lu[b + 6 + 3 + a, off - 6] = -1.0        # A[b+3+a, b+6+3+a]
        diag = kbar[k] + (kbar[k + 1] if k < n - 1 else 0.0)   # joint k's and k+1's stiffness
        mult = wk[W_MULT, k] != 0.0
        if line:
            # R_k = ... - l u'_k . (N_k - H_k): d/dphi_k of u'_k, and of H_k through z_k
            ld0 = l * (dux * wk[W_DH00, k] + duy * wk[W_DH10, k])
            ld1 = l * (dux * wk[W_DH01, k] + duy * wk[W_DH11, k])
            ld2 = l * (dux * wk[W_DH02, k] + duy * wk[W_DH12, k])
            lu[b, off] = diag + (l * (ux * (wk[W_NX_SUM, k] - wk[W_HX, k]) + uy * (wk[W_NY_SUM, k] - wk[W_HY, k])) + ld2)
            lu[b + 1, off - 1] = ld0
            lu[b + 2, off - 2] = ld1
            lu[b + 5, off - 5] = l * (dux * wk[W_HGX, k] + duy * wk[W_HGY, k]) if mult else 0.0
            lu[b, off + 3] = -wk[W_A02, k]
            lu[b, off + 4] = -wk[W_A12, k]
            lu[b, off + 5] = wk[W_DC2, k] if mult else 0.0
        else:
            lu[b, off] = diag + l * (ux * wk[W_NX_SUM, k] + uy * wk[W_NY_SUM, k])
        if k > 0:
            lu[b - 6, off + 6] = -kbar[k]
        if k < n - 1:
            lu[b + 6, off - 6] = -kbar[k + 1]
        lu[b + 3, off - 3] = -l * dux
        lu[b + 4, off - 4] = -l * duy
        lu[b, off + 1] = -l * dux
        lu[b, off + 2] = -l * duy
        lu[b + 1, off + 2] = -wk[W_A00, k]
        lu[b + 2, off + 1] = -wk[W_A01, k]
        lu[b + 1, off + 3] = -wk[W_A10, k]
        lu[b + 2, off + 2] = -wk[W_A11, k]
        tg = W_TGX if line else W_TX     # the friction's direction dF/dg
        lu[b + 5, off - 2] = -wk[tg, k] if mult else 0.0
        lu[b + 5, off - 1] = -wk[tg + 1, k] if mult else 0.0
        lu[b + 1, off + 4] = wk[W_DCX, k] if mult else 0.0
        lu[b + 2, off + 3] = wk[W_DCY, k] if mult else 0.0
        lu[b + 5, off] = wk[W_DCL, k] if mult else 1.0


@njit()
def _next_modes(wk, mode, lam, new):
    """friction.ikuta_next_modes on the evaluation rows, into `new`."""
    for i in range(mode.size):
        if wk[W_ACTIVE, i] == 0.0:
            new[i] = FREE
            continue
        nx, ny, tx, ty = wk[W_NX, i], wk[W_NY, i], wk[W_TX, i], wk[W_TY, i]
        dpx, dpy = wk[W_DPX, i], wk[W_DPY, i]
        vn = nx * dpx + ny * dpy
        vt = tx * dpx + ty * dpy
        new[i] = _next_mode(mode[i], vn, vt, lam[i], wk[W_F, i], wk[W_MUS, i], wk[W_MUD, i])


@njit()
def _copy(dst, src):
    for i in range(src.size):
        dst[i] = src[i]


@njit()
def _same(a, b):
    for i in range(a.size):
        if a[i] != b[i]:
            return False
    return True


@njit()
def _multiplier(m):
    return m == STATIC or m == HOLD


@njit()
def _substep(par, geo, st, wk, lu, rhs, piv, h):
    """One implicit step of size h from st; the result in wk[W_ST2:] (q, qd, mode, u_t,
    lam, g) and the returned (F_x, jammed, ok)."""
    n = int(par[P_N])
    l, v = par[P_L], par[P_V]
    x_b = st[S_XB]
    x_b1 = x_b + v * h
    q_s = st[S_HEAD + S_Q * n:S_HEAD + (S_Q + 1) * n]
    qd_s = st[S_HEAD + S_QD * n:S_HEAD + (S_QD + 1) * n]
    mode_s = st[S_HEAD + S_MODE * n:S_HEAD + (S_MODE + 1) * n]
    ut_s = st[S_HEAD + S_UT * n:S_HEAD + (S_UT + 1) * n]
    lam_s = st[S_HEAD + S_LAM * n:S_HEAD + (S_LAM + 1) * n]
    q0 = _geometry(geo)[4]
    phi_old, phi_cur, lam_cur, phi = wk[W_PHI_OLD], wk[W_PHI_CUR], wk[W_LAM_CUR], wk[W_PHI]
    mode, new = wk[W_MODE], wk[W_MODE_NEW]
    a = 0.0
    b = 0.0
    for k in range(n):
        a += q_s[k]
        phi_old[k] = a
        b += q_s[k] + h * qd_s[k]
        phi_cur[k] = b
    _points(x_b, phi_old, l, wk[W_POLD_X], wk[W_POLD_Y], wk[W_COS], wk[W_SIN])
    _copy(mode, mode_s)
    _copy(lam_cur, lam_s)
    coulomb = par[P_LAW] == LAW_COULOMB
    jammed = 0
    settled = False
    for _ in range(MODE_ROUNDS_MAX):
        _copy(phi, phi_cur)
        ok = _solve(par, geo, wk, lu, rhs, piv, x_b1, q_s, q0, mode, lam_cur, ut_s, h)
        if not ok and not _same(phi_cur, phi_old):
            _copy(phi_cur, phi_old)                     # retry from the last state
            _copy(phi, phi_cur)
            ok = _solve(par, geo, wk, lu, rhs, piv, x_b1, q_s, q0, mode, lam_cur, ut_s, h)
        for released in range(2):                       # release HOLD, then HOLD and STATIC
            if ok:
                break
            anyfree = False
            for i in range(n):
                if mode[i] == HOLD or (released == 1 and mode[i] == STATIC):
                    mode[i] = FREE
                    anyfree = True
            if anyfree:
                _copy(phi, phi_old)
                ok = _solve(par, geo, wk, lu, rhs, piv, x_b1, q_s, q0, mode, lam_cur, ut_s, h)
        if not ok:
            return 0.0, 0, False
        _copy(phi_cur, phi)
        _copy(lam_cur, wk[W_LAM])
        if coulomb:
            for i in range(n):
                new[i] = (STICK if wk[W_STICK, i] != 0.0 else SLIDE) if wk[W_ACTIVE, i] != 0.0 else FREE
            settled = True
            break
        _next_modes(wk, mode, lam_cur, new)
        if _same(new, mode):
            settled = True
            break
        for i in range(n):
            lam_cur[i] = wk[W_G, i] if _multiplier(mode[i]) else 0.0
        _copy(mode, new)
    if not settled:
        # the modes cycle: settle monotonically (solvers/implicit.py)
        _copy(phi, phi_cur)
        ok = _solve(par, geo, wk, lu, rhs, piv, x_b1, q_s, q0, mode, lam_cur, ut_s, h)
        for _ in range(n + 1):
            if not ok:
                return 0.0, 0, False
            _copy(phi_cur, phi)
            _copy(lam_cur, wk[W_LAM])
            out = False
            for i in range(n):
                mu = wk[W_MUS, i] if mode[i] == STATIC else wk[W_MUD, i]
                if (_multiplier(mode[i]) and wk[W_ACTIVE, i] != 0.0
                        and not _within_bound(lam_cur[i], mu, wk[W_F, i])):
                    mode[i] = KP if lam_cur[i] < 0 else KN
                    out = True
            if not out:
                break
            _copy(phi, phi_cur)
            ok = _solve(par, geo, wk, lu, rhs, piv, x_b1, q_s, q0, mode, lam_cur, ut_s, h)
        tmp = wk[W_MODE_TMP]
        _next_modes(wk, mode, lam_cur, tmp)
        for i in range(n):
            if tmp[i] != mode[i]:
                jammed += 1
        _copy(new, mode)
    # the trial state
    o = W_ST2
    prev = 0.0
    for k in range(n):
        qk = phi_cur[k] - prev
        prev = phi_cur[k]
        wk[o, k] = qk
        wk[o + 1, k] = (qk - q_s[k]) / h
        wk[o + 2, k] = new[k]
        g = wk[W_G, k]
        if coulomb:
            wk[o + 3, k] = -g / par[P_KT] if wk[W_ACTIVE, k] != 0.0 else 0.0
        else:
            wk[o + 3, k] = ut_s[k]
        wk[o + 4, k] = g if _multiplier(new[k]) else 0.0
        wk[o + 5, k] = g
    F_x = -_pairwise(wk[W_FX], n, wk[W_PW:W_PW + 4])
    return F_x, jammed, True


@njit()
def advance(par, geo, st, wk, lu, rhs, piv, dt):
    """solvers/implicit.advance in place on st: equal sub-steps no longer than
    max_substep, each halved up to SPLIT_MAX times where it cannot be solved, the halves
    in the reference's (recursive) order. Returns 0, or 1 when a sub-step failed after
    SPLIT_MAX halvings: st is then partly advanced (the caller keeps the state it started
    from) and wk[W_ERR:W_ERR + 2, 0] holds the failed sub-step's size and start time.

    The reference's recursion as a loop with nothing allocated (native_step runs it
    without Python, where an allocation failure could not be reported): a failed half at
    depth d leaves its second half pending at depth d + 1 and runs the first; pending
    halves are taken deepest first, and there is at most one per depth, so a bit mask of
    the depths is the whole stack."""
    n = int(par[P_N])
    k = _substeps(dt, par[P_MAXSUB])
    h = dt / k
    t_end = st[S_T] + dt
    for _ in range(k):
        d, pending = 0, 0
        while True:
            hh = h
            for _ in range(d):          # h / 2^d as the reference halves it
                hh = hh / 2
            F_x, jammed, ok = _substep(par, geo, st, wk, lu, rhs, piv, hh)
            if ok:
                st[S_T] += hh
                st[S_XB] = st[S_XB] + par[P_V] * hh
                st[S_VB] = par[P_V]
                st[S_FX] = F_x
                st[S_JAM] = jammed
                for b in range(6):
                    for i in range(n):
                        st[S_HEAD + b * n + i] = wk[W_ST2 + b, i]
                if pending == 0:
                    break
                d = SPLIT_MAX
                while not (pending >> d) & 1:
                    d -= 1
                pending &= ~(1 << d)
            elif d >= SPLIT_MAX:
                wk[W_ERR, 0], wk[W_ERR + 1, 0] = hh, st[S_T]   # for the error message
                return 1
            else:
                d += 1
                pending |= 1 << d
    st[S_T] = t_end
    return 0


@njit()
def _beyond(geo, wk, n):
    """vessel.beyond_end: the points whose nearest centerline point (W_S) lies outside the
    modelled arclength range (geo[3:5])."""
    c = 0
    for i in range(n):
        if wk[W_S, i] < geo[3] or wk[W_S, i] > geo[4]:
            c += 1
    return c


@njit()
def _put_outputs(par, geo, st, wk, out):
    """model.outputs of state st into out, from the wall's rows at the state's link angles
    wk[W_PHI]: the points W_PX, W_PY and their arclengths W_S, |f_n| W_F (per link: its
    nodes' resultant, for the line model), the penetration W_DELTA (point contact) or the
    links' W_DMAX (line contact)."""
    n = int(par[P_N])
    q = st[S_HEAD + S_Q * n:S_HEAD + (S_Q + 1) * n]
    g_s = st[S_HEAD + S_G * n:S_HEAD + (S_G + 1) * n]
    line = par[P_LINE] != 0.0
    depth = wk[W_DMAX] if line else wk[W_DELTA]
    gt = wk[W_TMP]
    count = 0
    pen = -np.inf
    nan = False
    for i in range(n):
        if (wk[W_F, i] > 0) if line else (wk[W_DELTA, i] > 0):
            count += 1
            g = g_s[i]
        else:
            g = 0.0
        out[O_HEAD + i] = q[i]
        out[O_HEAD + n + i] = wk[W_F, i]
        out[O_HEAD + 2 * n + i] = g
        gt[i] = abs(g)
        d = depth[i]
        if d > pen:
            pen = d
        nan |= math.isnan(d)
    out[O_TIME] = st[S_T]
    out[O_TIPX], out[O_TIPY], out[O_TIPA] = wk[W_PX, n - 1], wk[W_PY, n - 1], wk[W_PHI, n - 1]
    out[O_PX], out[O_PFX] = st[S_XB], st[S_FX]
    out[O_FN] = _pairwise(wk[W_F], n, wk[W_PW:W_PW + 4])
    out[O_FT] = _pairwise(gt, n, wk[W_PW:W_PW + 4])
    out[O_COUNT] = count
    out[O_MAXPEN] = np.nan if nan else max(pen, 0.0)
    out[O_JAM] = st[S_JAM]
    out[O_BEYOND] = _beyond(geo, wk, n)


@njit("void(f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[::1])")
def outputs(par, geo, st, wk, out):
    """model.outputs for state st into out (a loaded or initial state): the wall evaluated
    at the state's own link angles, then _put_outputs."""
    n = int(par[P_N])
    q = st[S_HEAD + S_Q * n:S_HEAD + (S_Q + 1) * n]
    phi = wk[W_PHI]
    a = 0.0
    for k in range(n):
        a += q[k]
        phi[k] = a
    _wall(par, geo, wk, st[S_XB], phi)
    if par[P_LINE] != 0.0:   # per link: the resultant of its nodes, their deepest point
        seg, arc, rs, rR, _, _, kinks = _geometry(geo)
        for k in range(n):
            res = _line_link(seg, arc, rs, rR, kinks, par, wk[W_PX, k], wk[W_PY, k], wk[W_COS, k], wk[W_SIN, k])
            wk[W_F, k], wk[W_DMAX, k] = res[0], res[25]
    _put_outputs(par, geo, st, wk, out)


@njit()
def _invalid(par, st, wk):
    """stepper.check_valid on the state st just stepped to and its last evaluation's rows
    (|f_n| W_F, the penetration W_DELTA or the line model's W_DMAX): 0, or the cause
    (INVALID_*), with the index and the value into wk[W_ERR + 2:W_ERR + 4, 0]."""
    n = int(par[P_N])
    for i in range(st.size):
        if not math.isfinite(st[i]):
            wk[W_ERR + 2, 0], wk[W_ERR + 3, 0] = i, st[i]
            return INVALID_STATE
    depth = wk[W_DMAX] if par[P_LINE] != 0.0 else wk[W_DELTA]
    for i in range(n):
        if not (math.isfinite(wk[W_F, i]) and math.isfinite(depth[i])):
            wk[W_ERR + 2, 0], wk[W_ERR + 3, 0] = i, wk[W_F, i] if not math.isfinite(wk[W_F, i]) else depth[i]
            return INVALID_FORCE
        if _too_deep(depth[i], par[P_RC], par[P_KV]):
            wk[W_ERR + 2, 0], wk[W_ERR + 3, 0] = i, depth[i]
            return INVALID_DEPTH
    return 0


@njit()
def _advance_kept(par, geo, st, st0, wk, lu, rhs, piv, dt):
    """advance with st0 := st before it; on failure st := st0 and 1, on a result the model
    cannot represent (_invalid) st := st0 and 2 (wk[W_ERR:W_ERR + 4, 0]: the cause, the
    step's start time, _invalid's index and value). On success (0) the
    rows _put_outputs reads hold the final state's wall: the last Newton evaluation was at
    its link angles (phi_cur = W_PHI), base x_b and inputs (every successful _solve ends on
    an evaluation at the phi it returns; the last sub-step run is a successful one; the
    settling loop always leaves by its break, as each pass moves >= 1 of the n points to a
    kinetic mode for good)."""
    for i in range(st.size):
        st0[i] = st[i]
    if advance(par, geo, st, wk, lu, rhs, piv, dt):
        for i in range(st.size):
            st[i] = st0[i]
        return 1
    cause = _invalid(par, st, wk)
    if cause:
        for i in range(st.size):
            st[i] = st0[i]
        wk[W_ERR, 0], wk[W_ERR + 1, 0] = cause, st[S_T]
        return 2
    if par[P_LINE] != 0.0:
        # the line model evaluates the wall at its nodes and centres of pressure, not at the
        # points: their arclengths (vessel.beyond_end), one frame per link
        seg, arc, rs, rR, _, _, _ = _geometry(geo)
        for k in range(int(par[P_N])):
            wk[W_S, k] = _frame_at(seg, arc, rs, rR, par[P_RC], par[P_RV], wk[W_PX, k], wk[W_PY, k],
                                   wk[W_COS, k], wk[W_SIN, k])[9]
    return 0


@njit("i8(f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8[::1], f8)")
def step(par, geo, st, st0, wk, lu, rhs, piv, out, dt):
    """One communication step of dt in place on st, then its outputs into out. Returns 0,
    1 when a sub-step failed after SPLIT_MAX halvings (wk[W_ERR:W_ERR + 2, 0] holds the failed
    sub-step's size and start time: advance), or 2 when the result is one the model
    cannot represent (_advance_kept): st is then restored from st0 (its copy from before
    the step), out is untouched."""
    failed = _advance_kept(par, geo, st, st0, wk, lu, rhs, piv, dt)
    if failed:
        return failed
    _put_outputs(par, geo, st, wk, out)
    return 0


@intrinsic
def _f8_ptr(typingctx, addr):
    """An int64 address as a float64 pointer (for numba.carray)."""
    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], context.get_value_type(sig.return_type))
    return types.CPointer(types.float64)(types.int64), codegen


@intrinsic
def _i8_ptr(typingctx, addr):
    """An int64 address as an int64 pointer (for numba.carray)."""
    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], context.get_value_type(sig.return_type))
    return types.CPointer(types.int64)(types.int64), codegen


# ctx: (address, number of elements) of each, in this order (compiled.Compiled.native)
(C_PAR, C_GEO, C_ST, C_ST0, C_WK, C_LU, C_RHS, C_PIV, C_OUT, C_U, C_SIZE) = range(0, 22, 2)
LU_W = 2 * KL + KU + 1     # lu's columns (banded.py)


@njit(types.int64(types.CPointer(types.int64), types.float64, types.int64))
def native_step(ctx, dt, inputs_changed):
    """`step` called from C (the FMU's binary layer, through numba's C-ABI wrapper of this
    function: int64_t native_step(int64_t *ctx, double dt, int64_t inputs_changed)).

    ctx: int64[C_SIZE], for par, geo, st, st0, wk, lu, rhs, piv, out, u in this order the
    address of its first element and its number of elements (wk is (W_ROWS, n) and lu
    (6n, LU_W), C order; piv is int64, the others float64). u: the inputs, float64[6] in
    the order of params.Inputs' fields (v_proximal, K_v, mu_s0, mu_d0, mu_s_slope,
    mu_d_slope).

    inputs_changed != 0: u is checked (finite, K_v, mu_s0, mu_d0 >= 0, mu_d0 <= mu_s0: never
    looser than params.check_inputs) and copied into par's input slots for this step and
    the following ones.

    Returns 0: stepped (st, out and par's inputs updated). 1: not taken, with st, par and
    out exactly as at the call, for Python's path to take it (and raise or warn there):
    dt not a finite number > 0, inputs refused, the step failed or its result is invalid
    (SolverError, ValidityError there), or
    out's vessel.beyond_end would go from 0 to > 0 (the face warns about it). Never raises
    (numpy's error model; nothing on its path allocates).
    """
    par = carray(_f8_ptr(ctx[C_PAR]), (ctx[C_PAR + 1],))
    geo = carray(_f8_ptr(ctx[C_GEO]), (ctx[C_GEO + 1],))
    st = carray(_f8_ptr(ctx[C_ST]), (ctx[C_ST + 1],))
    st0 = carray(_f8_ptr(ctx[C_ST0]), (ctx[C_ST0 + 1],))
    wk = carray(_f8_ptr(ctx[C_WK]), (W_ROWS, ctx[C_WK + 1] // W_ROWS))
    lu = carray(_f8_ptr(ctx[C_LU]), (ctx[C_LU + 1] // LU_W, LU_W))
    rhs = carray(_f8_ptr(ctx[C_RHS]), (ctx[C_RHS + 1],))
    piv = carray(_i8_ptr(ctx[C_PIV]), (ctx[C_PIV + 1],))
    out = carray(_f8_ptr(ctx[C_OUT]), (ctx[C_OUT + 1],))
    if not (dt > 0.0 and dt < np.inf):
        return 1
    u0 = u1 = u2 = u3 = u4 = u5 = 0.0     # par's inputs before this call, if u replaces them
    if inputs_changed != 0:
        u = carray(_f8_ptr(ctx[C_U]), (6,))
        for i in range(6):
            if not math.isfinite(u[i]):
                return 1
        if not (u[1] >= 0.0 and u[2] >= 0.0 and u[3] >= 0.0 and u[3] <= u[2]):
            return 1
        u0, u1, u2, u3, u4, u5 = par[P_V], par[P_KV], par[P_MUS0], par[P_MUD0], par[P_MUS_SLOPE], par[P_MUD_SLOPE]
        par[P_V], par[P_KV], par[P_MUS0], par[P_MUD0], par[P_MUS_SLOPE], par[P_MUD_SLOPE] = (
            u[0], u[1], u[2], u[3], u[4], u[5])
    failed = _advance_kept(par, geo, st, st0, wk, lu, rhs, piv, dt)
    if not failed and out[O_BEYOND] == 0 and _beyond(geo, wk, int(par[P_N])) > 0:
        for i in range(st.size):
            st[i] = st0[i]
        failed = 1
    if failed:
        if inputs_changed != 0:
            par[P_V], par[P_KV], par[P_MUS0], par[P_MUD0], par[P_MUS_SLOPE], par[P_MUD_SLOPE] = (
                u0, u1, u2, u3, u4, u5)
        return 1
    _put_outputs(par, geo, st, wk, out)
    return 0
