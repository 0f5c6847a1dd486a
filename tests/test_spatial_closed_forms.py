"""The 3D rod against closed forms of rod theory (design-3d §5): the dead-moment helix
(V3) and Greenhill's critical torque of a clamped rod (V4)."""
import functools
import math

import numpy as np
import pytest
from scipy.linalg import eigh, null_space

from catheter_physics import spatial
from catheter_physics.spatial import joints
from spatial_util import assemble, base, solve_static

L, GAMMA = 0.1, math.radians(60.0)
E_M = np.array([math.cos(GAMMA), 0.0, math.sin(GAMMA)])
B = 1e-6


def rodrigues(phi):
    t = np.linalg.norm(phi)
    k = phi / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def helix_tip():
    """r(L) = L cos(g) e_M + (sin(g)/w)(sin(wL) e1 + (1 - cos(wL)) e2), w = |M|/B = pi/L."""
    w = math.pi / L
    e1 = (np.array([1.0, 0, 0]) - math.cos(GAMMA) * E_M) / math.sin(GAMMA)
    e2 = np.cross(E_M, e1)
    return L * math.cos(GAMMA) * E_M + math.sin(GAMMA) / w * (math.sin(w * L) * e1 + (1 - math.cos(w * L)) * e2)


def helix(n, poisson):
    rod = spatial.Rod(spatial.Params(n_links=n, link_length=L / n, EI=B, poisson=poisson, damping=0.0))
    return rod, solve_static(rod, M=tuple(math.pi * B / L * E_M), ramps=20)


def test_helix_worked_numbers():
    """design-3d V3's worked case: tip (0.02500, 0.05513, 0.04330) m."""
    assert np.allclose(helix_tip(), [0.02500, 0.05513, 0.04330], atol=5e-6)


def test_dead_moment_helix_is_discrete_exact_for_equal_bending_and_torsion():
    """nu = 0 (GJ = EI): every joint turns by theta = (l/B) M, the base's by half (its
    double stiffness), so link k points along exp(((k - 1/2) l/B) M) e_x."""
    n = 100
    l = L / n
    rod, out = helix(n, 0.0)
    M = math.pi * B / L * E_M
    d = np.array([rodrigues((k - 0.5) * l / B * M)[:, 0] for k in range(1, n + 1)])
    p = np.vstack((np.zeros(3), np.cumsum(l * d, axis=0)))
    assert np.max(np.abs(out["points"] - p)) <= 1e-12
    assert np.linalg.norm(out["points"][-1] - helix_tip()) <= 1e-3 * L   # the continuum, O(l^2)
    assert np.allclose(out["tip.dir"], d[-1], rtol=0, atol=1e-12)
    assert np.allclose(out["tip.dir"], [-0.5, 0, math.sqrt(0.75)], atol=math.pi / n)  # at L - l/2


def test_dead_moment_helix_converges_at_second_order_for_poisson_0_3():
    """Measured |tip - r(L)|/L: 3.8e-4, 9.5e-5, 2.4e-5, 5.9e-6 at n = 25, 50, 100, 200
    (ratios 4.0)."""
    errs = {}
    for n in (25, 50, 100, 200):
        _, out = helix(n, 0.3)
        errs[n] = np.linalg.norm(out["points"][-1] - helix_tip())
    assert errs[100] <= 0.01 * L, errs
    ratios = [errs[n] / errs[2 * n] for n in (25, 50, 100)]
    assert min(ratios) >= 1.8, (errs, ratios)


def smallest_eigenvalue(n, M, GJ):
    """The smallest eigenvalue of the Newton matrix of a straight rod (L = 1, EI = 1) twisted
    by the torque M between a clamped base and a tip clamp at the roll it prescribes,
    sliding axially (the tip's y, z fixed): link n + 1 is the clamp (joint n + 1 with the
    base joint's doubled stiffness, its half link), its increment held at 0."""
    l = 1.0 / n
    K = np.vstack((joints.stiffness(n, l, 1.0, 0.0, GJ, 0.0, 0.0, 0.3), [[2 * GJ / l, 2 / l, 2 / l]]))
    psi = np.cumsum(M / K[:, 0])
    q = np.zeros((n + 1, 4))
    q[:, 0], q[:, 1] = np.cos(psi / 2), np.sin(psi / 2)
    r, T, _ = assemble(base(0.0), q, K, np.zeros_like(K), l)
    assert np.max(np.abs(r[:n])) <= 1e-12 * max(M, 1.0)          # an equilibrium
    T = T[:3 * n, :3 * n]
    assert np.max(np.abs(T - T.T)) <= 1e-10 * np.max(np.abs(T))  # so the Hessian
    Z = tip_sliding(n)
    return eigh(Z.T @ T @ Z, eigvals_only=True, subset_by_index=[0, 0])[0]


@functools.lru_cache
def tip_sliding(n):
    """A basis of the increments that keep the tip's y, z: sum dphi_y = sum dphi_z = 0."""
    C = np.zeros((2, 3 * n))
    C[0, 1::3] = C[1, 2::3] = 1.0
    return null_space(C)


@pytest.mark.parametrize("n, GJ", [pytest.param(100, 1 / 1.3, marks=pytest.mark.slow), (50, 3.0)])
def test_greenhill_critical_torque_of_a_clamped_rod(n, GJ):
    """tan(ML/2B) = ML/2B: M_cr = 8.9868 B/L, where the tangent's smallest eigenvalue
    crosses 0 (design-3d V4); independent of GJ. Measured: 8.98676 at n = 100 (-4e-6),
    8.9950 at n = 50 with GJ = 3 EI (+9e-4; at n = 100 +2.3e-4). n = 100: ~25 s under load
    (dense eigenvalues of 298 x 298)."""
    lo, hi = 0.0, 12.0
    assert smallest_eigenvalue(n, lo, GJ) > 0 > smallest_eigenvalue(n, hi, GJ)
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if smallest_eigenvalue(n, mid, GJ) > 0 else (lo, mid)
    assert abs(lo / 8.9868 - 1) <= 0.02, lo
