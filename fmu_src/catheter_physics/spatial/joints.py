"""Stage 2 of the 3D rod: joint strains, stiffness and the elastic moments (docs/model.md §10.2).

Joint k joins link k-1 (the base frame for k = 1) to link k. Its strain is the rotation
vector theta_k = log(R_{k-1}^T R_k), in link k-1's axes (x, y, z) = (d3, d1, d2): twist,
bend about d1 (out of the plane for the planar chain), bend about d2 (in the plane). The
energy is E = 1/2 sum_k (theta_k - theta0_k)^T K_k (theta_k - theta0_k), with
K_k = diag(K_t, K_b2, K_b) in those axes.

The quasi-static step adds backward-Euler damping c_j (theta_k - theta_old_k)/h, so a
joint's moment in its own axes is m_k = Kbar_k theta_k - b_k (Kbar = K + c_j/h,
b = K theta0 + (c_j/h) theta_old: arrays (n, 3), diagonal stiffness per axis). Under a
left increment of link k, R_k <- exp(dphi_k^) R_k, theta_k changes by
J_l^-1(theta_k) R_{k-1}^T (dphi_k - dphi_{k-1}), so the energy's gradient with respect
to dphi_k (world axes) is M_k - M_{k+1}, with the joint moment (world axes)

    M_k = R_{k-1} J_l^-T(theta_k) m_k = R_{k-1} J_r^-1(theta_k) m_k   (= R_k J_r^-T m_k)

(design-3d §2.2). Its derivatives: dM_k/d(dphi_k) = G_k and dM_k/d(dphi_{k-1}) =
-M_k^ - G_k with G_k = R_{k-1} [J_r^-1 Kbar + d(J_r^-1 m)/d theta] J_l^-1 R_{k-1}^T.
In the plane theta_k = (0, 0, q_k) and m_k is along it, so J_r^-1 m_k = m_k: Eq. 9.
"""
import numpy as np

from .jit import jit
from .rotation import jr_inv, jr_inv_dtheta, quat_conj_mul, quat_log, quat_matrix


def stiffness(n, l, EI, EI2, GJ, K_c, K_t, poisson):
    """K (n, 3), N m/rad, in the joint axes (twist, bend about d1, bend about d2).

    EI > 0: the planar model's dual-cell rule (model.joint_stiffness) per axis: K_b = EI/l,
    K_b2 = EI2/l, K_t = GJ/l, doubled at the base joint (its cell is half a link), with
    EI2 = 0 meaning EI and GJ = 0 meaning EI/(1 + poisson) (a circular section).
    EI = 0: catheter.K_c about both bending axes at every joint, as the planar chain, and
    K_t (0: K_c/(1 + poisson)) about the axis."""
    K = np.empty((n, 3))
    if EI > 0:
        K[:, 0] = (GJ if GJ > 0 else EI / (1.0 + poisson)) / l
        K[:, 1] = (EI2 if EI2 > 0 else EI) / l
        K[:, 2] = EI / l
        K[0] *= 2.0
    else:
        K[:, 0] = K_t if K_t > 0 else K_c / (1.0 + poisson)
        K[:, 1] = K_c
        K[:, 2] = K_c
    return K


def rest_strain(n, l, kappa0, L_c, plane):
    """theta0 (n, 3), rad: a tip pre-curved with curvature kappa0 (1/m) over its distal
    length L_c (m), bending towards cos(plane) d1 + sin(plane) d2 (plane = 0: towards d1,
    the planar chain's q0 > 0), i.e. about the axis -sin(plane) d1 + cos(plane) d2.
    Joint k takes kappa0 times the length of its dual cell (as stiffness) that lies in
    [L - L_c, L]: [0, l/2] for the base joint, [s_k - l/2, s_k + l/2] inside, and
    [s_n - l/2, L] for the last (the rigid last half link's curvature goes to it), so the
    total turn is kappa0 L_c for any L_c <= L."""
    th = np.zeros((n, 3))
    if kappa0 == 0 or L_c <= 0:
        return th
    L = n * l
    s = np.arange(n) * l
    lo = np.maximum(s - 0.5 * l, 0.0)
    hi = np.append(s[1:] - 0.5 * l, L)
    turn = kappa0 * np.clip(hi - np.maximum(lo, L - L_c), 0.0, None)
    th[:, 1] = -np.sin(plane) * turn
    th[:, 2] = np.cos(plane) * turn
    return th


@jit
def strain(q_parent, q_child, qrel, out):
    """out = theta = log(R_parent^T R_child) (rad); qrel: a 4-array for the relative rotation."""
    quat_conj_mul(q_parent, q_child, qrel)
    quat_log(qrel, out)


@jit
def strains(qb, q, theta, qrel):
    """theta (n, 3) of joints 1..n: parent of link 1 is the base frame qb."""
    strain(qb, q[0], qrel, theta[0])
    for k in range(1, q.shape[0]):
        strain(q[k - 1], q[k], qrel, theta[k])


@jit
def energy(theta, K, theta0):
    """E = 1/2 sum (theta - theta0)^T K (theta - theta0), J."""
    e = 0.0
    for k in range(theta.shape[0]):
        for a in range(3):
            d = theta[k, a] - theta0[k, a]
            e += 0.5 * K[k, a] * d * d
    return e


@jit
def moments(qb, q, Kbar, b, theta, M, G, tangent, qrel, tmp):
    """The joints' strains theta (n, 3), world moments M (n, 3) (N m) and, if tangent, G
    (n, 3, 3) (N m/rad) at link orientations q (n, 4) under base frame qb (module
    docstring). tmp: scratch (5, 3, 3)."""
    n = q.shape[0]
    Rp, Ji, D, T = tmp[0], tmp[1], tmp[2], tmp[3]
    m = tmp[4, 0]
    g = tmp[4, 1]
    for k in range(n):
        qp = qb if k == 0 else q[k - 1]
        strain(qp, q[k], qrel, theta[k])
        th = theta[k]
        for a in range(3):
            m[a] = Kbar[k, a] * th[a] - b[k, a]
        quat_matrix(qp, Rp)
        jr_inv(th, Ji)
        for i in range(3):
            g[i] = Ji[i, 0] * m[0] + Ji[i, 1] * m[1] + Ji[i, 2] * m[2]
        for i in range(3):
            M[k, i] = Rp[i, 0] * g[0] + Rp[i, 1] * g[1] + Rp[i, 2] * g[2]
        if not tangent:
            continue
        jr_inv_dtheta(th, m, D)
        for i in range(3):                     # D <- J_r^-1 Kbar + D
            for j in range(3):
                D[i, j] += Ji[i, j] * Kbar[k, j]
        for i in range(3):                     # T = D J_l^-1 = D (J_r^-1)^T
            for j in range(3):
                T[i, j] = D[i, 0] * Ji[j, 0] + D[i, 1] * Ji[j, 1] + D[i, 2] * Ji[j, 2]
        for i in range(3):                     # D = Rp T
            for j in range(3):
                D[i, j] = Rp[i, 0] * T[0, j] + Rp[i, 1] * T[1, j] + Rp[i, 2] * T[2, j]
        for i in range(3):                     # G = D Rp^T
            for j in range(3):
                G[k, i, j] = D[i, 0] * Rp[j, 0] + D[i, 1] * Rp[j, 1] + D[i, 2] * Rp[j, 2]
