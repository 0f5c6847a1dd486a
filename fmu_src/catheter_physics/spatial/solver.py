"""Stage 3 of the 3D rod: the quasi-static implicit step (docs/model.md §10.3).

At the end of a step of size h the damped chain is in equilibrium (solvers/implicit.py's
scheme in 3D): per link k, in world axes,

    r_k = M_k - M_{k+1} - l d3_k x N_k - [k = n] M_tip = 0,   N_k = sum_{i>=k} F_i,

with M_k the joint moments (joints.py, with the backward-Euler damping), F_i the dead
forces at the points p_i (the tip load at p_n) and M_tip the dead tip moment. Newton's
method runs on the rotation-vector increments dphi_k (R_k <- exp(dphi_k^) R_k, then
renormalised); its matrix is block tridiagonal (3 x 3 blocks):

    dr_k/dphi_{k-1} = -M_k^ - G_k,   dr_k/dphi_{k+1} = -G_{k+1},
    dr_k/dphi_k = G_k + M_{k+1}^ + G_{k+1} - l (d3_k N_k^T - (d3_k . N_k) I),

and is solved by eliminating from the tip to the base (block_solve: per link one LU of
the condensed block, O(n b^3)). The Newton tolerances, the update limit and the halving
are the planar solver's (solvers/implicit.py).

With wall contact the forces F_i depend on the points p_i, hence on every proximal
rotation; as in the planar solver the system is kept banded by carrying per link the
point displacement dp_k and the force sum dN_k as unknowns (contact_blocks: 9 x 9 blocks
[dphi_k, dp_k, dN_k], rows: the moment balance, dp_k - dp_{k-1} - l dphi_k x d3_k = 0,
dN_k - dN_{k+1} - (dF_k/dp_k) dp_k = 0), still block tridiagonal.
"""
import math

import numpy as np

from .. import solvers
from ..solvers.implicit import MAX_DPHI, MODE_ROUNDS_MAX, NEWTON_MAX, SPLIT_MAX, TOL_PHI, TOL_R
from .chain import axis, base_quat, points
from .jit import jit
from .joints import moments, strains
from .rotation import quat_exp, quat_log, quat_mul, quat_normalize
from . import friction
from .friction import blocks as friction_blocks, converged as friction_converged, forces as friction_forces
from .wall import point_forces

OK, NOT_CONVERGED, SINGULAR = 0, 1, 2
# hdr, the state's scalars: time s, base x m, base roll rad, the base's axial force N and
# torque N m on the catheter at the end of the last sub-step, the drive's work J (trapezoid
# over sub-steps of F_b dx_b + M_b dpsi_b), the damping's and the wall friction's dissipation J
H_T, H_X, H_PSI, H_F, H_M, H_WORK, H_DISS, H_FRIC, H_SIZE = range(9)
substeps = jit(solvers.substeps)       # the planar solvers' rule, compiled once here


@jit
def lu_factor(A, piv):
    """In-place LU of the square A with partial pivoting (piv: the row swaps); False if
    a pivot is 0 or not finite. An exact 0 never wins a pivot over a nonzero."""
    b = A.shape[0]
    for j in range(b):
        p = j
        big = abs(A[j, j])
        for i in range(j + 1, b):
            if abs(A[i, j]) > big:
                big = abs(A[i, j])
                p = i
        piv[j] = p
        if not (big > 0.0 and big < math.inf):
            return False
        if p != j:
            for c in range(b):
                A[j, c], A[p, c] = A[p, c], A[j, c]
        for i in range(j + 1, b):
            f = A[i, j] / A[j, j]
            A[i, j] = f
            if f != 0.0:
                for c in range(j + 1, b):
                    A[i, c] -= f * A[j, c]
    return True


@jit
def lu_solve(A, piv, x):
    """x <- A^-1 x with A, piv from lu_factor."""
    b = A.shape[0]
    for j in range(b):
        p = piv[j]
        if p != j:
            x[j], x[p] = x[p], x[j]
    for i in range(b):
        for c in range(i):
            x[i] -= A[i, c] * x[c]
    for i in range(b - 1, -1, -1):
        for c in range(i + 1, b):
            x[i] -= A[i, c] * x[c]
        x[i] /= A[i, i]


@jit
def block_solve(A, B, C, rhs, x, piv, col):
    """Solve the block-tridiagonal system A_k x_{k-1} + B_k x_k + C_k x_{k+1} = rhs_k
    (blocks (n, b, b), A_0 and C_{n-1} unused) from the tip to the base: S_{n-1} = B_{n-1},
    S_k = B_k - C_k S_{k+1}^-1 A_{k+1}, then back from the base. B is overwritten by the
    LU of S, A (k >= 1) by S_k^-1 A_k, rhs by S_k^-1 y_k. x (n, b); piv (n, b) int; col (b,)
    scratch. Returns False if a condensed block is singular."""
    n, b = B.shape[0], B.shape[1]
    for k in range(n - 1, -1, -1):
        if k < n - 1:              # condense link k+1 into k (C's zeros skipped: the same sums)
            for i in range(b):
                for c in range(b):
                    f = C[k, i, c]
                    if f != 0.0:
                        for j in range(b):
                            B[k, i, j] -= f * A[k + 1, c, j]
                        rhs[k, i] -= f * rhs[k + 1, c]
        if not lu_factor(B[k], piv[k]):
            return False
        lu_solve(B[k], piv[k], rhs[k])
        if k > 0:
            for j in range(b):
                nz = False
                for i in range(b):
                    col[i] = A[k, i, j]
                    nz = nz or col[i] != 0.0
                if nz:             # S^-1 0 = 0
                    lu_solve(B[k], piv[k], col)
                    for i in range(b):
                        A[k, i, j] = col[i]
    for k in range(n):
        for i in range(b):
            s = rhs[k, i]
            if k > 0:
                for c in range(b):
                    s -= A[k, i, c] * x[k - 1, c]
            x[k, i] = s
    return True


@jit
def residual(qb, q, Kbar, b, l, F, F_tip, M_tip, tangent, theta, M, G, N, d3, r, A, B, C, qrel, tmp, wall):
    """r (n, 3) at orientations q and, if tangent, the Newton blocks A, B, C (module
    docstring) under point forces F (n, 3) and the tip load F_tip, M_tip; also theta, M, G
    (joints.moments), N (n, 3) the force sums and d3 the axes. wall: None, or the contact's
    (geo, x_b, R_c, K_v, s_prev, window, s_now, Jf, delta, p, loc): then F and Jf are the
    wall's forces at the points of q (wall.point_forces)."""
    n = q.shape[0]
    for k in range(n):
        axis(q[k], d3[k])
    on = False
    if wall is not None:
        geo, x_b, R_c, K_v, s_prev, window, s_now, Jf, delta, p, loc, frame, fric = wall
        points(x_b, q, l, p)
        point_forces(geo, p, R_c, K_v, s_prev, window, s_now, F, Jf, delta, loc, frame)
        on = fric[0]
        if on:
            friction_forces(fric, R_c, p, q, d3, frame)
    moments(qb, q, Kbar, b, theta, M, G, tangent, qrel, tmp)
    for a in range(3):
        N[n - 1, a] = F[n - 1, a] + F_tip[a]
    for k in range(n - 2, -1, -1):
        for a in range(3):
            N[k, a] = N[k + 1, a] + F[k, a]
    if on:
        Ft, Tq = fric[6], fric[7]
        for a in range(3):
            acc = 0.0
            for k in range(n - 1, -1, -1):
                acc += Ft[k, a]
                N[k, a] += acc
    for k in range(n):
        d, f = d3[k], N[k]
        for a in range(3):
            r[k, a] = M[k, a] - (M[k + 1, a] if k + 1 < n else 0.0)
        r[k, 0] -= l * (d[1] * f[2] - d[2] * f[1])
        r[k, 1] -= l * (d[2] * f[0] - d[0] * f[2])
        r[k, 2] -= l * (d[0] * f[1] - d[1] * f[0])
        if k == n - 1:
            for a in range(3):
                r[k, a] -= M_tip[a]
        if on:
            for a in range(3):
                r[k, a] -= fric[7][k, a]
        if not tangent:
            continue
        df = d[0] * f[0] + d[1] * f[1] + d[2] * f[2]
        for i in range(3):
            for j in range(3):
                B[k, i, j] = G[k, i, j] - l * d[i] * f[j]
                A[k, i, j] = -G[k, i, j]
                C[k, i, j] = 0.0
            B[k, i, i] += l * df
        # -M_k^ (the parent's turn carries M_k along)
        m = M[k]
        A[k, 0, 1] += m[2]
        A[k, 1, 0] -= m[2]
        A[k, 0, 2] -= m[1]
        A[k, 2, 0] += m[1]
        A[k, 1, 2] += m[0]
        A[k, 2, 1] -= m[0]
        if k + 1 < n:
            m = M[k + 1]
            for i in range(3):
                for j in range(3):
                    B[k, i, j] += G[k + 1, i, j]
                    C[k, i, j] = -G[k + 1, i, j]
            B[k, 0, 1] -= m[2]
            B[k, 1, 0] += m[2]
            B[k, 0, 2] += m[1]
            B[k, 2, 0] -= m[1]
            B[k, 1, 2] -= m[0]
            B[k, 2, 1] += m[0]


@jit
def contact_blocks(l, A, B, C, r, d3, Jf, A9, B9, C9, rhs):
    """The augmented Newton system (module docstring) in A9, B9, C9 (n, 9, 9), rhs (n, 9)
    from the rotation blocks A, B, C, the residual r, the axes d3 and the force Jacobians Jf."""
    n, b = A.shape[0], A9.shape[1]
    for k in range(n):
        for i in range(b):
            rhs[k, i] = 0.0
            for j in range(b):
                A9[k, i, j] = 0.0
                B9[k, i, j] = 0.0
                C9[k, i, j] = 0.0
        d = d3[k]
        for i in range(3):
            rhs[k, i] = -r[k, i]
            for j in range(3):
                A9[k, i, j] = A[k, i, j]
                B9[k, i, j] = B[k, i, j]
                C9[k, i, j] = C[k, i, j]
                B9[k, 6 + i, 3 + j] = -Jf[k, i, j]            # dN_k - ... - Jf_k dp_k
            B9[k, 3 + i, 3 + i] = 1.0                        # dp_k - dp_{k-1} ...
            B9[k, 6 + i, 6 + i] = 1.0
            if k > 0:
                A9[k, 3 + i, 3 + i] = -1.0
            if k + 1 < n:
                C9[k, 6 + i, 6 + i] = -1.0                   # ... - dN_{k+1}
        # -l d3 x dN_k in the moment rows; -l dphi_k x d3_k = +l d3_k x dphi_k in the dp rows
        for (i, j, a, sg) in ((0, 1, 2, -1.0), (0, 2, 1, 1.0), (1, 0, 2, 1.0), (1, 2, 0, -1.0),
                              (2, 0, 1, -1.0), (2, 1, 0, 1.0)):
            B9[k, i, 6 + j] = -l * sg * d[a]
            B9[k, 3 + i, j] = l * sg * d[a]


@jit
def newton(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel, qinc, tmp,
           wall, aug):
    """Solve r(q) = 0 in place from q. Returns OK, NOT_CONVERGED or SINGULAR; on OK,
    theta, M, N, d3, r (and the wall's arrays) are those of the returned q. wall: as
    residual's; aug: (A9, B9, C9, rhs, x9, piv9, col9), the augmented system's work arrays."""
    n = q.shape[0]
    for _ in range(NEWTON_MAX):
        residual(qb, q, Kbar, b, l, F, F_tip, M_tip, True, theta, M, G, N, d3, r, A, B, C, qrel, tmp, wall)
        done = True
        for k in range(n):
            for a in range(3):
                if not abs(r[k, a]) <= TOL_R * Kbar[k, a]:
                    done = False
        if done and wall is not None and wall[12][0]:
            done = friction_converged(wall[12], wall[11])
        if done:
            return OK
        if wall is not None:
            A9, B9, C9, rhs, x9, piv9, col9 = aug
            fric = wall[12]
            contact_blocks(l, A, B, C, r, d3, wall[7], A9, B9, C9, rhs)
            if fric[0]:
                friction_blocks(fric, wall[2], d3, wall[11], B9, rhs)
            if not block_solve(A9, B9, C9, rhs, x9, piv9, col9):
                return SINGULAR
            for k in range(n):
                for a in range(3):
                    dx[k, a] = x9[k, a]
        else:
            for k in range(n):
                for a in range(3):
                    r[k, a] = -r[k, a]
            if not block_solve(A, B, C, r, dx, piv, col):
                return SINGULAR
        big = 0.0
        for k in range(n):
            for a in range(3):
                big = max(big, abs(dx[k, a]))
        if not big < math.inf:
            return SINGULAR
        scale = min(1.0, MAX_DPHI / big) if big > 0.0 else 1.0
        for k in range(n):
            for a in range(3):
                col[a] = scale * dx[k, a]
            quat_exp(col, qinc)
            quat_mul(qinc, q[k], qrel)
            quat_normalize(qrel)
            for a in range(4):
                q[k, a] = qrel[a]
        if wall is not None and wall[12][0]:
            lam = wall[12][2]
            for k in range(n):
                for a in range(2):
                    lam[k, a] += scale * aug[4][k, 9 + a]
        if big < TOL_PHI:
            residual(qb, q, Kbar, b, l, F, F_tip, M_tip, False, theta, M, G, N, d3, r, A, B, C, qrel, tmp, wall)
            return OK
    return NOT_CONVERGED


@jit
def solve_modes(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel, qinc, tmp,
                wall, aug):
    """newton at the friction's fixed modes, with the planar solver's retries: from the
    step's start, then with the held, then the held and static points released (FREE:
    the next mode round classifies them by how they move). The multipliers restart from
    their values on entry each time."""
    fric = wall[12]
    mode, lam, q_old, lam0 = fric[1], fric[2], fric[5], fric[18]
    n = q.shape[0]
    for k in range(n):
        for a in range(2):
            lam0[k, a] = lam[k, a]
    status = newton(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel, qinc,
                    tmp, wall, aug)
    for attempt in range(3):
        if status == OK:
            return OK
        released = False
        for k in range(n):
            if attempt == 0:
                continue
            if mode[k] == friction.HOLD or (attempt == 2 and mode[k] == friction.STATIC):
                mode[k] = friction.FREE
                released = True
        if attempt > 0 and not released:
            continue
        for k in range(n):
            for a in range(4):
                q[k, a] = q_old[k, a]
            for a in range(2):
                lam[k, a] = lam0[k, a]
        status = newton(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel,
                        qinc, tmp, wall, aug)
    return status


@jit
def mode_rounds(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel, qinc, tmp,
                wall, aug):
    """The planar stick/slip mode logic (solvers/implicit.py) at the points: solves at fixed
    modes, switched by friction.next_mode until consistent (at most MODE_ROUNDS_MAX);
    where they cycle, settled monotonically (friction.settle), so that the accepted forces
    lie in the cone."""
    fric, frame = wall[12], wall[11]
    mode, lam, mult, new = fric[1], fric[2], fric[13], fric[19]
    n = q.shape[0]
    for _ in range(MODE_ROUNDS_MAX):
        status = solve_modes(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                             qrel, qinc, tmp, wall, aug)
        if status != OK:
            return status
        if not friction.update_modes(fric, frame, new):
            return OK
        for k in range(n):
            if not mult[k]:
                lam[k, 0] = 0.0
                lam[k, 1] = 0.0
            mode[k] = new[k]
    status = solve_modes(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                         qrel, qinc, tmp, wall, aug)
    for _ in range(n + 1):
        if status != OK or not friction.settle(fric, frame):
            break
        status = solve_modes(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                             qrel, qinc, tmp, wall, aug)
    return status


@jit
def substep(hdr, q, rate, K, theta0, c_j, l, u, F, h, w3, w33, dx, piv, col, q4, tmp, contact, aug):
    """One implicit step of size h from the state (hdr (H_SIZE,), q (n, 4), rate (n, 3) each
    link's rotation rate over the last step, rad/s, world axes) in place,
    inputs u = [v_proximal, omega_proximal, F_ext(3), M_ext(3)] (world axes), point forces
    F (n, 3). w3: (8, n, 3) work rows (Kbar, b, theta, M, N, d3, r, theta_old); w33: (4, n, 3, 3)
    (G, A, B, C); q4: (3, 4) scratch. contact: None (a free rod, F as given), or
    (geo, R_c, K_v, window, s, s_now, Jf, delta, p, loc): the wall (vessel.pack's geo),
    R_c (m), K_v (N/m^1.5), the tracking window (m; 0: 4 l + |v| h), the points' tracked
    arclengths s (n,) (updated on success) and the wall's work arrays; aug: newton's.
    Returns the Newton status; on failure q is left partly updated (the caller restores it)."""
    Kbar, b, theta, M, N, d3, r, theta_old = w3[0], w3[1], w3[2], w3[3], w3[4], w3[5], w3[6], w3[7]
    G, A, B, C = w33[0], w33[1], w33[2], w33[3]
    qb, qrel, qinc = q4[0], q4[1], q4[2]
    n = q.shape[0]
    base_quat(hdr[H_PSI], qb)
    strains(qb, q, theta_old, qrel)
    if contact is not None and contact[11][0]:      # friction: the step's start
        fric = contact[11]
        for k in range(n):
            for a in range(4):
                fric[5][k, a] = q[k, a]
        points(hdr[H_X], q, l, fric[4])
    for k in range(n):
        for a in range(3):
            Kbar[k, a] = K[k, a] + c_j / h
            b[k, a] = K[k, a] * theta0[k, a] + (c_j / h) * theta_old[k, a]
    for k in range(n):                           # predictor: each link turning on at its last rate
        for a in range(3):
            col[a] = rate[k, a] * h
        if col[0] != 0.0 or col[1] != 0.0 or col[2] != 0.0:
            quat_exp(col, qinc)
            quat_mul(qinc, q[k], qrel)
            for a in range(4):
                q[k, a] = qrel[a]
    psi1 = hdr[H_PSI] + u[1] * h
    x1 = hdr[H_X] + u[0] * h
    base_quat(psi1, qb)
    if contact is None:
        status = newton(qb, q, Kbar, b, l, F, u[2:5], u[5:8], theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                        qrel, qinc, tmp, None, None)
    else:
        geo, R_c, K_v, window, s, s_now, Jf, delta, p, loc, frame, fric = contact
        w = window if window > 0.0 else 4.0 * l + abs(u[0]) * h
        wl = (geo, x1, R_c, K_v, s, w, s_now, Jf, delta, p, loc, frame, fric)
        if fric[0]:
            status = mode_rounds(qb, q, Kbar, b, l, F, u[2:5], u[5:8], theta, M, G, N, d3, r, A, B, C, dx, piv,
                                 col, qrel, qinc, tmp, wl, aug)
        else:
            status = newton(qb, q, Kbar, b, l, F, u[2:5], u[5:8], theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                            qrel, qinc, tmp, wl, aug)
        if status == OK:
            for k in range(n):
                s[k] = s_now[k]
            if fric[0]:
                hdr[H_FRIC] += friction.dissipation(fric, frame)
    if status == OK:
        F1, M1 = -N[0, 0], -M[0, 0]
        hdr[H_WORK] += 0.5 * (hdr[H_F] + F1) * (x1 - hdr[H_X]) + 0.5 * (hdr[H_M] + M1) * (psi1 - hdr[H_PSI])
        diss = 0.0
        for k in range(n):
            for a in range(3):
                d = theta[k, a] - theta_old[k, a]
                diss += d * d
        hdr[H_DISS] += c_j / h * diss
        hdr[H_T] += h
        hdr[H_X] = x1
        hdr[H_PSI] = psi1
        hdr[H_F] = F1
        hdr[H_M] = M1
    return status


@jit
def rates(q, q_old, h, rate, qa, qb):
    """rate (n, 3) = log(R_k R_k,old^T)/h, rad/s, world axes: the next step's predictor.
    qa, qb: 4-array scratch."""
    for k in range(q.shape[0]):
        qa[0] = q_old[k, 0]
        for i in range(1, 4):
            qa[i] = -q_old[k, i]
        quat_mul(q[k], qa, qb)
        quat_log(qb, rate[k])
        for i in range(3):
            rate[k, i] /= h


@jit
def advance(hdr, q, rate, K, theta0, c_j, l, u, F, dt, max_substep, q_save, w3, w33, dx, piv, col, q4, tmp, stack,
            contact, aug):
    """Advance by dt in equal sub-steps of at most max_substep, each halved up to SPLIT_MAX
    times when Newton fails (stack: int (SPLIT_MAX + 3,) scratch; q_save (n, 10): q, the
    tracked arclengths, the friction modes, multipliers and kinetic directions). Each solved sub-step sets rate (the links' rotation rates, the
    next one's predictor). Returns OK, or the failing status with hdr, q (and the
    contact's s) as they were at the start of the failing sub-step."""
    n = q.shape[0]
    k = substeps(dt, max_substep)
    h = dt / k
    status = OK
    for _ in range(k):
        top = 0
        stack[0] = 0
        while top >= 0:
            depth = stack[top]
            top -= 1
            for i in range(n):
                for a in range(4):
                    q_save[i, a] = q[i, a]
                if contact is not None:
                    q_save[i, 4] = contact[4][i]
                    q_save[i, 5] = contact[11][1][i]
                    q_save[i, 6] = contact[11][2][i, 0]
                    q_save[i, 7] = contact[11][2][i, 1]
                    q_save[i, 8] = contact[11][20][i, 0]
                    q_save[i, 9] = contact[11][20][i, 1]
            status = substep(hdr, q, rate, K, theta0, c_j, l, u, F, h / 2.0 ** depth, w3, w33, dx, piv, col, q4,
                             tmp, contact, aug)
            if status == OK:
                rates(q, q_save, h / 2.0 ** depth, rate, q4[1], q4[2])
            if status != OK:
                for i in range(n):
                    for a in range(4):
                        q[i, a] = q_save[i, a]
                    if contact is not None:
                        contact[4][i] = q_save[i, 4]
                        contact[11][1][i] = int(q_save[i, 5])
                        contact[11][2][i, 0] = q_save[i, 6]
                        contact[11][2][i, 1] = q_save[i, 7]
                        contact[11][20][i, 0] = q_save[i, 8]
                        contact[11][20][i, 1] = q_save[i, 9]
                if depth >= SPLIT_MAX:
                    break
                stack[top + 1] = depth + 1
                stack[top + 2] = depth + 1
                top += 2
                status = OK
        if status != OK:
            break
    return status
