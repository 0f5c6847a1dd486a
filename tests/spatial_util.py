"""Helpers of the tests/test_spatial_*.py modules: the 3D rod's residual and Newton matrix
assembled densely, rotations, and a static solve by load steps."""
import numpy as np

from catheter_physics import spatial
from catheter_physics.spatial import chain, rotation, solver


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


def assemble(qb, q, Kbar, b, l, F=None, F_tip=(0, 0, 0), M_tip=(0, 0, 0)):
    """(r (n, 3), the dense Newton matrix (3n, 3n), M (n, 3)) of solver.residual."""
    n = q.shape[0]
    F = np.zeros((n, 3)) if F is None else F
    theta, M, N, d3, r = (np.zeros((n, 3)) for _ in range(5))
    G, A, B, C = (np.zeros((n, 3, 3)) for _ in range(4))
    solver.residual(qb, q, Kbar, b, l, F, np.asarray(F_tip, float), np.asarray(M_tip, float), True,
                    theta, M, G, N, d3, r, A, B, C, np.zeros(4), np.zeros((5, 3, 3)))
    T = np.zeros((3 * n, 3 * n))
    for k in range(n):
        T[3 * k:3 * k + 3, 3 * k:3 * k + 3] = B[k]
        if k > 0:
            T[3 * k:3 * k + 3, 3 * k - 3:3 * k] = A[k]
        if k + 1 < n:
            T[3 * k:3 * k + 3, 3 * k + 3:3 * k + 6] = C[k]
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
