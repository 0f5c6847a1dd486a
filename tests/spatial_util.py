"""Helpers of the tests/test_spatial_*.py modules: the 3D rod's residual and Newton matrix
assembled densely, rotations, and a static solve by load steps."""
import numpy as np

from catheter_physics import spatial
from catheter_physics.spatial import chain, friction, rotation, solver, vessel


def qexp(phi):
    out = np.empty(4)
    rotation.quat_exp(np.asarray(phi, float), out)
    return out


def qmul(a, b):
    out = np.empty(4)
    rotation.quat_mul(a, b, out)
    return out


def mat(q):
    R = np.empty((3, 3))
    rotation.quat_matrix(q, R)
    return R


def hat(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def rodrigues(phi):
    """Rodrigues' rotation matrix of rotation vector phi (independent of spatial.rotation)."""
    t = np.linalg.norm(phi)
    K = hat(np.asarray(phi, float) / t)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def dense(A, B, C):
    """The block-tridiagonal matrix of blocks A, B, C (n, b, b) as a dense (n b, n b)."""
    n, b = B.shape[0], B.shape[1]
    T = np.zeros((b * n, b * n))
    for k in range(n):
        T[b * k:b * k + b, b * k:b * k + b] = B[k]
        if k > 0:
            T[b * k:b * k + b, b * k - b:b * k] = A[k]
        if k + 1 < n:
            T[b * k:b * k + b, b * k + b:b * k + 2 * b] = C[k]
    return T


def assemble(qb, q, Kbar, b, l, F=None, F_tip=(0, 0, 0), M_tip=(0, 0, 0), wall=None, fric=None):
    """(r (n, 3), the dense Newton matrix (3n, 3n), M (n, 3)) of solver.residual. With a
    wall = (geo, x_b, R_c, K_v, s_prev, window): the wall's forces at the points, and the
    Newton matrix of the augmented system (solver.contact_blocks) reduced to the rotation
    increments (its Schur complement: the total derivative of r). fric: a rod's friction
    arrays (model.Rod._fric_arrays): its friction at their modes too (11 x 11 blocks)."""
    n = q.shape[0]
    F = np.zeros((n, 3)) if F is None else F
    theta, M, N, d3, r = (np.zeros((n, 3)) for _ in range(5))
    G, A, B, C = (np.zeros((n, 3, 3)) for _ in range(4))
    if wall is not None:
        Jf = np.zeros((n, 3, 3))
        on = fric is not None
        fric = (on,) + (fric if on else spatial.Rod(spatial.Params(n_links=n))._fric_arrays)
        frame = np.zeros((n, 11))
        wall = tuple(wall) + (np.zeros(n), Jf, np.zeros(n), np.zeros((n + 1, 3)), np.zeros(vessel.L_SIZE),
                              frame, fric)
    solver.residual(qb, q, Kbar, b, l, F, np.asarray(F_tip, float), np.asarray(M_tip, float), True,
                    theta, M, G, N, d3, r, A, B, C, np.zeros(4), np.zeros((5, 3, 3)), wall)
    if wall is None:
        return r, dense(A, B, C), M
    nb = 11 if on else 9
    A9, B9, C9, rhs = np.zeros((n, nb, nb)), np.zeros((n, nb, nb)), np.zeros((n, nb, nb)), np.zeros((n, nb))
    solver.contact_blocks(l, A, B, C, r, d3, Jf, A9, B9, C9, rhs)
    if on:
        friction.blocks(fric, wall[2], d3, frame, B9, rhs)
    T9 = dense(A9, B9, C9)
    ph = np.concatenate([np.arange(nb * k, nb * k + 3) for k in range(n)])
    y = np.setdiff1d(np.arange(nb * n), ph)
    T = T9[np.ix_(ph, ph)] - T9[np.ix_(ph, y)] @ np.linalg.solve(T9[np.ix_(y, y)], T9[np.ix_(y, ph)])
    return r, T, M


def base(psi):
    qb = np.empty(4)
    chain.base_quat(psi, qb)
    return qb


def solve_static(rod, F=(0, 0, 0), M=(0, 0, 0), ramps=10, dt=1e-3):
    """Equilibrium under the dead tip load (F, M), applied in `ramps` equal steps (the
    rod's damping should be 0: then each step is a static solve); returns the outputs."""
    F, M = np.asarray(F, float), np.asarray(M, float)
    for s in np.linspace(0, 1, ramps + 1)[1:]:
        rod.set_inputs(spatial.Inputs(v_proximal=0.0, F_ext=tuple(s * F), M_ext=tuple(s * M)))
        rod.step(dt)
    return spatial.outputs(rod)


def step_beside_planar(m, s, u2, rod, dt=1e-3):
    """One step of the planar implicit solver (model m, state s, inputs u2) and of the 3D
    rod side by side; asserts the 3D rod stays in the plane (z and the quaternions' x, y
    exactly 0). Returns (the planar state, the 3D outputs, the points' largest distance)."""
    from catheter_physics import kinematics
    from catheter_physics.solvers import implicit
    s = implicit.advance(m, s, u2, dt)
    rod.step(dt)
    out = spatial.outputs(rod)
    pts = kinematics.points(s.x_b, kinematics.link_angles(s.q), m.p.link_length)
    assert np.all(out["points"][:, 2] == 0) and np.all(rod.q[:, 1:3] == 0)
    return s, out, np.max(np.abs(out["points"][:, :2] - pts))


def rotation_fd(residual, q, eps=1e-8):
    """Central differences (3n, 3n) of residual(q) (n, 3) under left rotation increments
    exp(+-eps e_a) of each link."""
    n = q.shape[0]
    fd = np.zeros((3 * n, 3 * n))
    for j in range(n):
        for a in range(3):
            e = np.zeros(3)
            e[a] = eps
            qp, qm = q.copy(), q.copy()
            qp[j], qm[j] = qmul(qexp(e), q[j]), qmul(qexp(-e), q[j])
            fd[:, 3 * j + a] = ((residual(qp) - residual(qm)) / (2 * eps)).ravel()
    return fd
