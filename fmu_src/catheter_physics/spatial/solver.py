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
"""
import math

import numpy as np

from ..solvers.implicit import MAX_DPHI, NEWTON_MAX, SPLIT_MAX, TOL_PHI, TOL_R
from .chain import axis, base_quat
from .jit import jit
from .joints import moments, strains
from .rotation import quat_exp, quat_mul, quat_normalize

OK, NOT_CONVERGED, SINGULAR = 0, 1, 2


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
        if k < n - 1:              # condense link k+1 into k
            for i in range(b):
                for j in range(b):
                    s = 0.0
                    for c in range(b):
                        s += C[k, i, c] * A[k + 1, c, j]
                    B[k, i, j] -= s
                s = 0.0
                for c in range(b):
                    s += C[k, i, c] * rhs[k + 1, c]
                rhs[k, i] -= s
        if not lu_factor(B[k], piv[k]):
            return False
        lu_solve(B[k], piv[k], rhs[k])
        if k > 0:
            for j in range(b):
                for i in range(b):
                    col[i] = A[k, i, j]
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
def residual(qb, q, Kbar, b, l, F, F_tip, M_tip, tangent, theta, M, G, N, d3, r, A, B, C, qrel, tmp):
    """r (n, 3) at orientations q and, if tangent, the Newton blocks A, B, C (module
    docstring) under point forces F (n, 3) and the tip load F_tip, M_tip; also theta, M, G
    (joints.moments), N (n, 3) the force sums and d3 the axes."""
    n = q.shape[0]
    moments(qb, q, Kbar, b, theta, M, G, tangent, qrel, tmp)
    for a in range(3):
        N[n - 1, a] = F[n - 1, a] + F_tip[a]
    for k in range(n - 2, -1, -1):
        for a in range(3):
            N[k, a] = N[k + 1, a] + F[k, a]
    for k in range(n):
        axis(q[k], d3[k])
        d, f = d3[k], N[k]
        for a in range(3):
            r[k, a] = M[k, a] - (M[k + 1, a] if k + 1 < n else 0.0)
        r[k, 0] -= l * (d[1] * f[2] - d[2] * f[1])
        r[k, 1] -= l * (d[2] * f[0] - d[0] * f[2])
        r[k, 2] -= l * (d[0] * f[1] - d[1] * f[0])
        if k == n - 1:
            for a in range(3):
                r[k, a] -= M_tip[a]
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
def newton(qb, q, Kbar, b, l, F, F_tip, M_tip, theta, M, G, N, d3, r, A, B, C, dx, piv, col, qrel, qinc, tmp):
    """Solve r(q) = 0 in place from q. Returns OK, NOT_CONVERGED or SINGULAR; on OK,
    theta, M, N, d3 and r are those of the returned q."""
    n = q.shape[0]
    for _ in range(NEWTON_MAX):
        residual(qb, q, Kbar, b, l, F, F_tip, M_tip, True, theta, M, G, N, d3, r, A, B, C, qrel, tmp)
        done = True
        for k in range(n):
            for a in range(3):
                if not abs(r[k, a]) <= TOL_R * Kbar[k, a]:
                    done = False
        if done:
            return OK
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
        if big < TOL_PHI:
            residual(qb, q, Kbar, b, l, F, F_tip, M_tip, False, theta, M, G, N, d3, r, A, B, C, qrel, tmp)
            return OK
    return NOT_CONVERGED


@jit
def substep(hdr, q, K, theta0, c_j, l, u, F, h, w3, w33, dx, piv, col, q4, tmp):
    """One implicit step of size h from the state (hdr = [t, x_b, psi_b], q (n, 4)) in place,
    inputs u = [v_proximal, omega_proximal, F_ext(3), M_ext(3)] (world axes), point forces
    F (n, 3). w3: (7, n, 3) work rows (Kbar, b,
    theta, M, N, d3, r); w33: (4, n, 3, 3) (G, A, B, C); q4: (3, 4) scratch. Returns the
    Newton status; on failure q is left partly updated (the caller restores it)."""
    Kbar, b, theta, M, N, d3, r = w3[0], w3[1], w3[2], w3[3], w3[4], w3[5], w3[6]
    G, A, B, C = w33[0], w33[1], w33[2], w33[3]
    qb, qrel, qinc = q4[0], q4[1], q4[2]
    n = q.shape[0]
    base_quat(hdr[2], qb)
    strains(qb, q, theta, qrel)                 # theta_old
    for k in range(n):
        for a in range(3):
            Kbar[k, a] = K[k, a] + c_j / h
            b[k, a] = K[k, a] * theta0[k, a] + (c_j / h) * theta[k, a]
    dpsi = u[1] * h
    if dpsi != 0.0:                              # predictor: the chain spun with the base
        col[0], col[1], col[2] = dpsi, 0.0, 0.0
        quat_exp(col, qinc)
        for k in range(n):
            quat_mul(qinc, q[k], qrel)
            for a in range(4):
                q[k, a] = qrel[a]
    psi1 = hdr[2] + dpsi
    base_quat(psi1, qb)
    status = newton(qb, q, Kbar, b, l, F, u[2:5], u[5:8], theta, M, G, N, d3, r, A, B, C, dx, piv, col,
                    qrel, qinc, tmp)
    if status == OK:
        hdr[0] += h
        hdr[1] += u[0] * h
        hdr[2] = psi1
    return status


@jit
def advance(hdr, q, K, theta0, c_j, l, u, F, dt, max_substep, q_save, w3, w33, dx, piv, col, q4, tmp, stack):
    """Advance by dt in equal sub-steps of at most max_substep, each halved up to SPLIT_MAX
    times when Newton fails (stack: int (SPLIT_MAX + 2,) scratch). Returns OK, or the
    failing status with hdr and q as they were at the start of the failing sub-step."""
    n = q.shape[0]
    k = max(1, int(math.ceil(dt / max_substep - 1e-9)))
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
            status = substep(hdr, q, K, theta0, c_j, l, u, F, h / 2.0 ** depth, w3, w33, dx, piv, col, q4, tmp)
            if status != OK:
                for i in range(n):
                    for a in range(4):
                        q[i, a] = q_save[i, a]
                if depth >= SPLIT_MAX:
                    break
                stack[top + 1] = depth + 1
                stack[top + 2] = depth + 1
                top += 2
                status = OK
        if status != OK:
            break
    return status
