"""The 3D rod's rotation maps (spatial/rotation.py) against their definitions: exp and log
inverse to each other, J_r^-1 the first-order map of a right (and its transpose of a left)
increment, its derivative against finite differences, beta against extended precision."""
import numpy as np
import pytest

from catheter_physics.spatial import rotation as rot

RNG = np.random.default_rng(21)


def qexp(phi):
    out = np.empty(4)
    rot.quat_exp(np.asarray(phi, float), out)
    return out


def qlog(q):
    out = np.empty(3)
    rot.quat_log(q, out)
    return out


def qmul(a, b):
    out = np.empty(4)
    rot.quat_mul(a, b, out)
    return out


def mat(q):
    R = np.empty((3, 3))
    rot.quat_matrix(q, R)
    return R


def hat(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def rodrigues(phi):
    t = np.linalg.norm(phi)
    K = hat(phi / t)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def jrinv(theta):
    out = np.empty((3, 3))
    rot.jr_inv(np.asarray(theta, float), out)
    return out


ANGLES = [1e-7, 1e-4, 0.05, 0.0999999, 0.1000001, 0.7, 2.0, 3.1]


@pytest.mark.parametrize("t", ANGLES)
def test_exp_matrix_log_round_trip(t):
    phi = t * RNG.normal(size=3)
    phi *= t / np.linalg.norm(phi)
    q = qexp(phi)
    assert abs(np.linalg.norm(q) - 1) < 1e-15
    assert np.allclose(mat(q), rodrigues(phi), rtol=0, atol=2e-16 * 8)
    assert np.allclose(qlog(q), phi, rtol=1e-14, atol=1e-22)
    assert np.allclose(qlog(-q), phi, rtol=1e-14, atol=1e-22)     # -q is the same rotation
    # products are rotations' products
    p = qexp(RNG.normal(size=3))
    assert np.allclose(mat(qmul(p, q)), mat(p) @ mat(q), atol=1e-15)
    c = np.empty(4)
    rot.quat_conj_mul(p, q, c)
    assert np.allclose(mat(c), mat(p).T @ mat(q), atol=1e-15)


@pytest.mark.parametrize("t", ANGLES)
def test_jr_inv_is_the_first_order_map_of_increments(t):
    theta = RNG.normal(size=3)
    theta *= t / np.linalg.norm(theta)
    q = qexp(theta)
    eps = 1e-6
    Jr, Jl = np.empty((3, 3)), np.empty((3, 3))
    for a in range(3):
        e = np.zeros(3)
        e[a] = eps
        Jr[:, a] = (qlog(qmul(q, qexp(e))) - qlog(qmul(q, qexp(-e)))) / (2 * eps)
        Jl[:, a] = (qlog(qmul(qexp(e), q)) - qlog(qmul(qexp(-e), q))) / (2 * eps)
    assert np.allclose(jrinv(theta), Jr, rtol=0, atol=1e-9)
    assert np.allclose(jrinv(theta).T, Jl, rtol=0, atol=1e-9)


@pytest.mark.parametrize("t", ANGLES)
def test_jr_inv_derivative_against_finite_differences(t):
    theta = RNG.normal(size=3)
    theta *= t / np.linalg.norm(theta)
    v = RNG.normal(size=3)
    D = np.empty((3, 3))
    rot.jr_inv_dtheta(theta, v, D)
    h = 1e-6   # J_r^-1 is smooth through 0: an absolute step
    fd = np.empty((3, 3))
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        fd[:, a] = (jrinv(theta + e) @ v - jrinv(theta - e) @ v) / (2 * h)
    assert np.allclose(D, fd, rtol=0, atol=1e-8)


def test_beta_and_its_derivative_against_extended_precision():
    """The series below SERIES_T and the direct forms above it, against the direct forms in
    80-bit long double where those are accurate (t >= 0.03: beta'/t's error ~1e-19 720/t^4
    < 1e-10); the double direct forms just above SERIES_T are off by ~1e-13 and ~1e-9."""
    ld = np.longdouble
    if np.finfo(ld).eps > 1e-18:
        pytest.skip("no extended precision long double here")
    for t in (0.03, 0.0999999, 0.1, 0.1000001, 0.5, 1.0, 2.5, 3.1):
        T, h = ld(t), ld(t) / 2
        b = 1 / T ** 2 - np.cos(h) / (2 * T * np.sin(h))
        db = (-2 / T ** 3 + 1 / (4 * T * np.sin(h) ** 2) + np.cos(h) / (2 * T ** 2 * np.sin(h))) / T
        assert abs(rot.beta(t) - float(b)) <= 1e-13 * float(b), t
        assert abs(rot.dbeta_over_t(t) - float(db)) <= 2e-9 * float(db), t
    assert rot.beta(0.0) == 1 / 12 and rot.dbeta_over_t(0.0) == 1 / 360
