"""Stage 1, positions: the planar serial chain (docs/model.md §2, Eq. 7-9).

Joint angles q (n,) are relative; link k points along phi_k = q_1 + ... + q_k (the base
points along +x). Point p_0 is the base b = (x_b, 0); p_k = p_{k-1} + l u(phi_k) is the
distal end of link k (the contact point of link k); u(phi) = (cos phi, sin phi), and
u'(phi) = (-sin phi, cos phi) its derivative. Lengths m, angles rad.
"""
import numpy as np


def perp(v):
    """Rotate 2-vectors (..., 2) by +90 degrees."""
    return np.stack((-v[..., 1], v[..., 0]), axis=-1)


def link_angles(q):
    """Absolute link directions phi (n,), rad."""
    return np.cumsum(q)


def joint_angles(phi):
    """Relative joint angles q from absolute phi (the inverse of link_angles)."""
    return np.diff(phi, prepend=0.0)


def points(x_b, phi, l):
    """Points p_0..p_n as an (n+1, 2) array (p_0 is the base), m."""
    p = np.zeros((phi.size + 1, 2))
    p[0, 0] = x_b
    p[1:, 0] = x_b + l * np.cumsum(np.cos(phi))
    p[1:, 1] = l * np.cumsum(np.sin(phi))
    return p


def point_jacobians(p, at=None):
    """dp/dq for points `at` (m, 2) (default p_1..p_n) of the chain with points p.

    J[i, :, j] = perp(at_i - p_j) for joints j that lie proximal of point i (j <= i),
    i.e. the velocity of point i per unit rate of joint j+1, which turns every link
    distal of it. Returns (m, 2, n), m/rad.
    """
    n = p.shape[0] - 1
    at = p[1:] if at is None else at
    lever = at[:, None, :] - p[None, :n, :]                 # (m, n, 2)
    J = perp(lever).transpose(0, 2, 1)                       # (m, 2, n)
    mask = np.arange(n)[None, :] <= np.arange(at.shape[0])[:, None]
    return J * mask[:, None, :]


def link_mass(R_c, l, density):
    """(m, I): mass (kg) and centroidal inertia (kg m^2) of a uniform solid cylinder link."""
    m = density * np.pi * R_c ** 2 * l
    return m, m * (3 * R_c ** 2 + l ** 2) / 12.0


def centres(p):
    """Link centres (n, 2), m."""
    return 0.5 * (p[:-1] + p[1:])


def mass_matrix(p, m, I):
    """M(q) (n, n), kg m^2: sum over links of m Jc^T Jc + I Jw^T Jw (Eq. 7)."""
    n = p.shape[0] - 1
    Jc = point_jacobians(p, centres(p))
    M = m * np.einsum("kai,kaj->ij", Jc, Jc)
    # Jw_k = ones on joints 1..k, so the rotational part is I * (n - max(i, j))
    idx = np.arange(n)
    M += I * (n - np.maximum(idx[:, None], idx[None, :]))
    return M


def base_coupling(p, m):
    """M_qb (n,), kg m: coupling of base acceleration (along x) into the joint equations."""
    Jc = point_jacobians(p, centres(p))
    return m * Jc[:, 0, :].sum(axis=0)


def centre_accelerations(p, phi, qd, l, a_b=0.0):
    """Link centre accelerations (n, 2) at zero joint accelerations, m/s^2: the
    centripetal terms of the link rotations plus the base acceleration a_b along x."""
    w = np.cumsum(qd)                                        # link angular rates
    cen = -(l * w ** 2)[:, None] * np.stack((np.cos(phi), np.sin(phi)), axis=1)
    a_p = np.zeros((phi.size + 1, 2))
    a_p[:, 0] = a_b
    a_p[1:] += np.cumsum(cen, axis=0)
    return a_p[:-1] + 0.5 * cen


def bias_forces(p, phi, qd, l, m, a_b=0.0):
    """h (n,), N m: Coriolis/centrifugal terms and the base acceleration's (Eq. 8), i.e.
    the generalized inertial force at zero joint accelerations, sum_k m Jc_k^T a_ck."""
    Jc = point_jacobians(p, centres(p))
    return m * np.einsum("kai,ka->i", Jc, centre_accelerations(p, phi, qd, l, a_b))


def kinetic_energy(p, qd, m, I, v_b=0.0):
    """T, J: translational plus rotational kinetic energy of all links."""
    Jc = point_jacobians(p, centres(p))
    v = np.einsum("kai,i->ka", Jc, qd)
    v[:, 0] += v_b
    return 0.5 * m * np.sum(v ** 2) + 0.5 * I * np.sum(np.cumsum(qd) ** 2)
