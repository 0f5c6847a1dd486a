"""The implicit step (solvers/implicit.py) compiled: the same arithmetic, in the same order,
point by point instead of array by array, into buffers allocated once per model.

Stages as in the numpy reference: geometry (nearest centerline point, radius table),
contact (penetration, Eq. 10), friction (both laws at fixed modes, the ikuta mode
rules), the Newton matrix of the banded augmented system and its LU (banded.py), the
mode rounds with their release and cycle-settling rules, step halving, the outputs.
Sums that numpy does pairwise (F_x, the output totals) are done pairwise here too, so
the two paths agree to round-off (tests/test_kernel_step.py).

Arrays (layouts: the constants below; kernel/__init__.py packs them):
    par   float64  parameters and the held inputs
    geo   float64  the centerline (segments, arcs, radius table) and the rest angles q0
    st    float64  the state: t, x_b, v_b, F_x, jammed, then q, qd, mode, u_t, lam, g
    wk    float64  (W_ROWS, n) work rows; lu (19, 6n), rhs (6n), piv (6n) int64
    out   float64  the outputs: OUT_* scalars, then q, f_n, f_t (n each)
The entry points return a status: 0 done; 1 the step could not be solved after
SPLIT_MAX halvings (the state is left as it was).
"""
import math

import numpy as np

from .. import friction
from ..solvers import implicit as ref
from . import banded
from .target import njit

NEWTON_MAX, MODE_ROUNDS_MAX, SPLIT_MAX = ref.NEWTON_MAX, ref.MODE_ROUNDS_MAX, ref.SPLIT_MAX
TOL_PHI, TOL_R, MAX_DPHI = ref.TOL_PHI, ref.TOL_R, ref.MAX_DPHI
EPS_DP = friction.EPS_DP
FREE, STATIC, KP, KN, HOLD = (friction.FREE, friction.STATIC, friction.KINETIC_POS,
                              friction.KINETIC_NEG, friction.HOLD)
STICK, SLIDE = friction.STICK, friction.SLIDE

# par
(P_N, P_L, P_DAMP, P_RC, P_RV, P_KT, P_MAXSUB, P_LAW,
 P_V, P_KV, P_MUS0, P_MUD0, P_MUS_SLOPE, P_MUD_SLOPE, P_SIZE) = range(15)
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
 W_MODE, W_MODE_NEW, W_MODE_TMP, W_COS, W_SIN, W_KBAR, W_ST2) = range(50)
W_ROWS = W_ST2 + 6   # W_ST2.. : the trial state of a sub-step (q, qd, mode, u_t, lam, g)
KL = KU = 6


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
def _pairwise(a, start, n, stride):
    """numpy's pairwise sum of a[start::stride][:n] (add.reduce), bit for bit: blocks of
    at most 128 summed as above, halves (the first a multiple of 8 long) added. Written
    as a loop over an explicit stack (a recursive function does not load from numba's
    cache)."""
    if n <= 128:
        return _block_sum(a, start, n, stride)
    s0 = np.empty(64, np.int64)       # pending ranges: start, length, stage (0, 1, 2)
    sn = np.empty(64, np.int64)
    sg = np.empty(64, np.int64)
    vals = np.empty(64)
    top, nv = 1, 0
    s0[0], sn[0], sg[0] = start, n, 0
    while top:
        i = top - 1
        m = sn[i]
        if m <= 128:
            vals[nv] = _block_sum(a, s0[i], m, stride)
            nv += 1
            top -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if sg[i] == 0:
            sg[i] = 1
            s0[top], sn[top], sg[top] = s0[i], n2, 0
            top += 1
        elif sg[i] == 1:
            sg[i] = 2
            s0[top], sn[top], sg[top] = s0[i] + n2 * stride, m - n2, 0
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
def _geometry(geo):
    """Views of the packed centerline and chain (compiled.pack_geometry): segments, arcs,
    radius table, rest angles q0, joint stiffnesses K; geo[3:5] is the modelled arclength
    range (s_lo, s_hi)."""
    ms, ma, nr, n = int(geo[0]), int(geo[1]), int(geo[2]), int(geo[5])
    o = 6
    seg = geo[o:o + 5 * ms].reshape((ms, 5)); o += 5 * ms      # ax, ay, dx, dy, s0
    arc = geo[o:o + 7 * ma].reshape((ma, 7)); o += 7 * ma      # cx, cy, r, a0, sweep, s0, s per rad
    rs = geo[o:o + nr]; o += nr
    rR = geo[o:o + nr]; o += nr
    return seg, arc, rs, rR, geo[o:o + n], geo[o + n:o + 2 * n]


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
    cos and sin): (n_x, n_y, t_x, t_y, inv_rho, delta, theta, s)."""
    ms, ma = seg.shape[0], arc.shape[0]
    best = np.inf
    cx = cy = s = tx = ty = krho = 0.0
    if ms:
        kbest = -1
        bd = np.inf
        for m in range(ms):
            ax, ay, dx, dy = seg[m, 0], seg[m, 1], seg[m, 2], seg[m, 3]
            L2 = dx * dx + dy * dy
            rx, ry = Px - ax, Py - ay
            traw = (rx * dx + ry * dy) / L2
            tau = min(max(traw, -np.inf if m == 0 else 0.0), np.inf if m == ms - 1 else 1.0)
            if traw == tau:
                d = abs((ry * dx - rx * dy) / math.sqrt(L2))
            else:
                d = math.hypot(Px - (ax + tau * dx), Py - (ay + tau * dy))
            if d < bd or kbest < 0:
                bd, kbest = d, m
        m = kbest
        ax, ay, dx, dy = seg[m, 0], seg[m, 1], seg[m, 2], seg[m, 3]
        L2 = dx * dx + dy * dy
        L1 = math.sqrt(L2)
        rx, ry = Px - ax, Py - ay
        traw = (rx * dx + ry * dy) / L2
        tau = min(max(traw, -np.inf if m == 0 else 0.0), np.inf if m == ms - 1 else 1.0)
        best = bd
        if traw == tau:
            side = (ry * dx - rx * dy) / L1
            cx, cy = Px - side * (-dy / L1), Py - side * (dx / L1)
        else:
            cx, cy = ax + tau * dx, ay + tau * dy
        L = math.sqrt(L2)
        s = seg[m, 4] + tau * L
        tx, ty = dx / L, dy / L
        if traw != tau and best > 0:
            nvx, nvy = (Px - cx) / best, (Py - cy) / best
            sg = _sign((nvy * tx + (-nvx) * ty) + 1e-300)
            tx, ty = nvy * sg, -nvx * sg
            krho = 1.0 / best
    if ma:
        kbest = -1
        bd = np.inf
        for m in range(ma):
            rvx, rvy = Px - arc[m, 0], Py - arc[m, 1]
            rn = math.hypot(rvx, rvy)
            ang = math.atan2(rvy, rvx)
            rel = ((ang - arc[m, 3]) * _sign(arc[m, 4])) % (2 * np.pi)
            d = abs(rn - arc[m, 2]) if (rel <= abs(arc[m, 4]) and rn > 0) else np.inf
            if d < bd or kbest < 0:
                bd, kbest = d, m
        if bd < best:
            m = kbest
            rvx, rvy = Px - arc[m, 0], Py - arc[m, 1]
            rn = math.hypot(rvx, rvy)
            ang = math.atan2(rvy, rvx)
            sg = _sign(arc[m, 4])
            rel = ((ang - arc[m, 3]) * sg) % (2 * np.pi)
            hx, hy = rvx / rn, rvy / rn
            best = bd
            cx, cy = arc[m, 0] + arc[m, 2] * hx, arc[m, 1] + arc[m, 2] * hy
            s = arc[m, 5] + rel * arc[m, 6]
            tx, ty = sg * (-hy), sg * hx
            krho = _sign(rn - arc[m, 2]) / rn
    lx, ly = Px - cx, Py - cy
    dist = math.hypot(lx, ly)
    if dist == 0:
        nx, ny = -ty, tx
        krho = 0.0
    else:
        nx, ny = lx / dist, ly / dist
    Rv = R_v if rs.size == 0 else _interp(s, rs, rR)
    delta = dist + R_c - Rv
    cos_th = abs(c_phi * tx + s_phi * ty)
    return nx, ny, tx, ty, krho, delta, math.acos(min(cos_th, 1.0)), s


@njit()
def _wall(par, geo, wk, x_b, phi):
    """Points, contact frame, |f_n| and its derivative at link angles phi (forces.wall)."""
    n = phi.size
    seg, arc, rs, rR, _, _ = _geometry(geo)
    px, py = wk[W_PX], wk[W_PY]
    cs, sn = wk[W_COS], wk[W_SIN]
    _points(x_b, phi, par[P_L], px, py, cs, sn)
    R_c, R_v, K_v = par[P_RC], par[P_RV], par[P_KV]
    for i in range(n):
        nx, ny, tx, ty, krho, delta, theta, s = _frame_at(seg, arc, rs, rR, R_c, R_v, px[i], py[i], cs[i], sn[i])
        wk[W_NX, i], wk[W_NY, i] = nx, ny
        wk[W_TX, i], wk[W_TY, i], wk[W_KRHO, i] = tx, ty, krho
        wk[W_DELTA, i], wk[W_THETA, i], wk[W_S, i] = delta, theta, s
        d = max(delta, 0.0)
        r = math.sqrt(d)
        wk[W_F, i] = K_v * d * r
        wk[W_FP, i] = 1.5 * K_v * r


@njit()
def _evaluate(par, geo, wk, x_b, phi, mode, lam, u_t):
    """forces.evaluate at fixed modes: friction, F = -|f_n| n + g t and A = dF/dP."""
    n = phi.size
    _wall(par, geo, wk, x_b, phi)
    ikuta = par[P_LAW] == LAW_IKUTA
    k_t = par[P_KT]
    for i in range(n):
        nx, ny, tx, ty, k = wk[W_NX, i], wk[W_NY, i], wk[W_TX, i], wk[W_TY, i], wk[W_KRHO, i]
        f, fp = wk[W_F, i], wk[W_FP, i]
        active = wk[W_DELTA, i] > 0
        th = wk[W_THETA, i]
        mu_s = max(par[P_MUS0] + par[P_MUS_SLOPE] * th, 0.0)
        mu_d = min(max(par[P_MUD0] + par[P_MUD_SLOPE] * th, 0.0), mu_s)
        dpx, dpy = wk[W_PX, i] - wk[W_POLD_X, i], wk[W_PY, i] - wk[W_POLD_Y, i]
        vn = nx * dpx + ny * dpy
        vt = tx * dpx + ty * dpy
        # friction._rates; the centerline's tangent tc is t here (no tapered walls: compiled.py)
        dvnx, dvny = nx + (k * vt) * tx, ny + (k * vt) * ty
        dvtx = (1.0 - k * vn) * tx + (k * vn) * (tx - tx)
        dvty = (1.0 - k * vn) * ty + (k * vn) * (ty - ty)
        c = dcx = dcy = dcl = 0.0
        mult = False
        stick = False
        if ikuta:
            md = mode[i]
            if md == KP or md == KN:
                sg = 1.0 if md == KP else -1.0
                g = -sg * mu_d * f
                dgx, dgy = (-sg * mu_d * fp) * nx, (-sg * mu_d * fp) * ny
            else:
                dgx = dgy = 0.0
                if md == STATIC:
                    g = lam[i]
                    c = f * vt + lam[i] * vn
                    dcx = (fp * vt) * nx + f * dvtx + lam[i] * dvnx
                    dcy = (fp * vt) * ny + f * dvty + lam[i] * dvny
                    dcl = vn
                    mult = active
                elif md == HOLD:
                    g = lam[i]
                    c = vt
                    dcx, dcy = dvtx, dvty
                    mult = active
                else:
                    g = 0.0
            if not active:
                g = 0.0
        else:
            mu_lim = mu_s if mode[i] != SLIDE else mu_d
            trial = -k_t * (u_t[i] + vt)
            lim = mu_lim * f
            stick = abs(trial) <= lim
            if stick:
                g = trial
                dgx, dgy = -k_t * dvtx, -k_t * dvty
            else:
                sg = _sign(trial)
                g = sg * lim
                dgx, dgy = (sg * mu_lim * fp) * nx, (sg * mu_lim * fp) * ny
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
        wk[W_A00, i] = (((-fp) * nx) * nx - (fk * tx) * tx) - (gk * nx) * tx + tx * dgx
        wk[W_A01, i] = (((-fp) * nx) * ny - (fk * tx) * ty) - (gk * nx) * ty + tx * dgy
        wk[W_A10, i] = (((-fp) * ny) * nx - (fk * ty) * tx) - (gk * ny) * tx + ty * dgx
        wk[W_A11, i] = (((-fp) * ny) * ny - (fk * ty) * ty) - (gk * ny) * ty + ty * dgy


@njit()
def _solve(par, geo, wk, lu, rhs, piv, x_b1, q_old, q0, mode, lam_in, u_t, h):
    """Newton at fixed modes from wk[W_PHI] and lam_in; the result in wk[W_PHI],
    wk[W_LAM] and the evaluation rows. Returns True when it converged."""
    n = q_old.size
    l, damp = par[P_L], par[P_DAMP]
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
        _newton_matrix(wk, lu, kbar, l, phi)
        for k in range(n):
            b = 6 * k
            rhs[b + 1] = rhs[b + 2] = rhs[b + 3] = rhs[b + 4] = 0.0
            rhs[b + 5] = -wk[W_C, k] if wk[W_MULT, k] != 0.0 else -lam[k]
        if banded.factor(lu, piv, KL, KU) != 0:
            return False
        banded.solve(lu, piv, KL, KU, rhs)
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
def _newton_matrix(wk, lu, kbar, l, phi):
    """The banded augmented Newton matrix (solvers/implicit._pattern's layout), written
    straight into the factor array (kl rows of fill-in above scipy's layout)."""
    n = phi.size
    for r in range(lu.shape[0]):
        for c in range(lu.shape[1]):
            lu[r, c] = 0.0
    off = KL + KU   # lu[off + r - c, c] = A[r, c]
    for k in range(n):
        b = 6 * k
        ux, uy = wk[W_COS, k], wk[W_SIN, k]   # of phi: _evaluate just ran
        dux, duy = -uy, ux
        for a in range(2):
            lu[off, b + 1 + a] = 1.0
            lu[off, b + 3 + a] = 1.0
            if k > 0:
                lu[off + 6, b - 6 + 1 + a] = -1.0        # A[b+1+a, b-6+1+a]
            if k < n - 1:
                lu[off - 6, b + 6 + 3 + a] = -1.0        # A[b+3+a, b+6+3+a]
        diag = kbar[k] + (kbar[k + 1] if k < n - 1 else 0.0)   # joint k's and k+1's stiffness
        mult = wk[W_MULT, k] != 0.0
        lu[off, b] = diag + l * (ux * wk[W_NX_SUM, k] + uy * wk[W_NY_SUM, k])
        if k > 0:
            lu[off + 6, b - 6] = -kbar[k]
        if k < n - 1:
            lu[off - 6, b + 6] = -kbar[k + 1]
        lu[off - 3, b + 3] = -l * dux
        lu[off - 4, b + 4] = -l * duy
        lu[off + 1, b] = -l * dux
        lu[off + 2, b] = -l * duy
        lu[off + 2, b + 1] = -wk[W_A00, k]
        lu[off + 1, b + 2] = -wk[W_A01, k]
        lu[off + 3, b + 1] = -wk[W_A10, k]
        lu[off + 2, b + 2] = -wk[W_A11, k]
        lu[off - 2, b + 5] = -wk[W_TX, k] if mult else 0.0
        lu[off - 1, b + 5] = -wk[W_TY, k] if mult else 0.0
        lu[off + 4, b + 1] = wk[W_DCX, k] if mult else 0.0
        lu[off + 3, b + 2] = wk[W_DCY, k] if mult else 0.0
        lu[off, b + 5] = wk[W_DCL, k] if mult else 1.0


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
        f, mu_s, mu_d, md, lm = wk[W_F, i], wk[W_MUS, i], wk[W_MUD, i], mode[i], lam[i]
        moving = abs(vt) > EPS_DP
        in_cone = vn > 0 and abs(vt) <= mu_s * vn * (1 + 1e-9) + EPS_DP
        if in_cone:
            r = STATIC
        elif moving:
            r = KP if vt > 0 else KN
        else:
            r = HOLD
        kin = md == KP or md == KN
        s = 1.0 if md == KP else -1.0
        ok_kin = kin and s * vt > EPS_DP and not in_cone
        ok_static = md == STATIC and vn >= -EPS_DP and abs(lm) <= mu_s * f * (1 + 1e-9) + 1e-300
        ok_hold = md == HOLD and vn <= EPS_DP and abs(lm) <= mu_d * f * (1 + 1e-9) + 1e-300
        if kin and not ok_kin and not in_cone:
            r = HOLD
        if md == STATIC and not ok_static:
            r = HOLD if vn < -EPS_DP else (KP if lm < 0 else KN)
        if md == HOLD and not ok_hold:
            r = STATIC if vn > EPS_DP else (KP if lm < 0 else KN)
        if ok_kin or ok_static or ok_hold:
            r = md
        new[i] = r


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
                limit = (wk[W_MUS, i] if mode[i] == STATIC else wk[W_MUD, i]) * wk[W_F, i]
                if _multiplier(mode[i]) and wk[W_ACTIVE, i] != 0.0 and abs(lam_cur[i]) > limit * (1 + 1e-9):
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
    F_x = -_pairwise(wk[W_FX], 0, n, 1)
    return F_x, jammed, True


@njit("i8(f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], i8[::1], f8)")
def advance(par, geo, st, wk, lu, rhs, piv, dt):
    """solvers/implicit.advance in place on st: equal sub-steps no longer than
    max_substep, each halved up to SPLIT_MAX times where it cannot be solved (an
    explicit stack in place of the reference's recursion: the same order of halves).
    Returns 0, or 1 when a sub-step failed after SPLIT_MAX halvings: st is then partly
    advanced (the caller keeps the state it started from) and wk[W_TMP, :2] holds the
    failed sub-step's size and start time."""
    n = int(par[P_N])
    k = max(1, int(math.ceil(dt / par[P_MAXSUB] - 1e-9)))
    h = dt / k
    t_end = st[S_T] + dt
    stack_h = np.empty(SPLIT_MAX + 2)            # pending halves: at most one per depth, + 1
    stack_d = np.empty(SPLIT_MAX + 2, np.int64)
    for _ in range(k):
        stack_h[0], stack_d[0] = h, 0
        top = 1
        while top:
            top -= 1
            hh, d = stack_h[top], stack_d[top]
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
            elif d >= SPLIT_MAX:
                wk[W_TMP, 0], wk[W_TMP, 1] = hh, st[S_T]   # for the error message
                return 1
            else:
                stack_h[top], stack_d[top] = hh / 2, d + 1
                stack_h[top + 1], stack_d[top + 1] = hh / 2, d + 1
                top += 2
    st[S_T] = t_end
    return 0


@njit("void(f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[::1])")
def outputs(par, geo, st, wk, out):
    """model.outputs for state st into out: the wall at the state's own link angles."""
    n = int(par[P_N])
    q = st[S_HEAD + S_Q * n:S_HEAD + (S_Q + 1) * n]
    g_s = st[S_HEAD + S_G * n:S_HEAD + (S_G + 1) * n]
    phi = wk[W_PHI]
    a = 0.0
    for k in range(n):
        a += q[k]
        phi[k] = a
    x_b = st[S_XB]
    _wall(par, geo, wk, x_b, phi)
    gt = wk[W_TMP]
    count = 0
    pen = -np.inf
    nan = False
    beyond = 0
    for i in range(n):
        d = wk[W_DELTA, i]
        if d > 0:
            count += 1
            g = g_s[i]
        else:
            g = 0.0
        out[O_HEAD + i] = q[i]
        out[O_HEAD + n + i] = wk[W_F, i]
        out[O_HEAD + 2 * n + i] = g
        gt[i] = abs(g)
        if wk[W_S, i] < geo[3] or wk[W_S, i] > geo[4]:
            beyond += 1
        if d > pen:
            pen = d
        nan |= math.isnan(d)
    out[O_TIME] = st[S_T]
    out[O_TIPX], out[O_TIPY], out[O_TIPA] = wk[W_PX, n - 1], wk[W_PY, n - 1], phi[n - 1]
    out[O_PX], out[O_PFX] = x_b, st[S_FX]
    out[O_FN] = _pairwise(wk[W_F], 0, n, 1)
    out[O_FT] = _pairwise(gt, 0, n, 1)
    out[O_COUNT] = count
    out[O_MAXPEN] = np.nan if nan else max(pen, 0.0)
    out[O_JAM] = st[S_JAM]
    out[O_BEYOND] = beyond
