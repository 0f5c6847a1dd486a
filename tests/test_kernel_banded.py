"""The kernel's banded LU (kernel/banded.py) against scipy.linalg.solve_banded (LAPACK
dgbsv), on random systems that need row interchanges and on the implicit solver's own
Newton matrices."""
import numpy as np
import pytest
from scipy.linalg import solve_banded

from catheter_physics.kernel import banded, cache

cache.load()


def kernel_solve(ab, kl, ku, b):
    n = ab.shape[1]
    lu = np.empty((n, 2 * kl + ku + 1))
    piv = np.empty(n, np.int64)
    banded.load(lu, np.ascontiguousarray(ab), kl, ku)
    info = banded.factor(lu, piv, kl, ku)
    x = b.copy()
    if info == 0:
        banded.solve(lu, piv, kl, ku, x)
    return info, x


def dense(ab, kl, ku):
    n = ab.shape[1]
    A = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            A[i, j] = ab[ku + i - j, j]
    return A


def to_ab(A, kl, ku):
    n = A.shape[0]
    ab = np.full((kl + ku + 1, n), 1e300)   # entries outside the matrix are not used: junk
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            ab[ku + i - j, j] = A[i, j]
    return ab


def random_banded(rng, n, kl, ku, weak_diagonal):
    """A random banded matrix, diagonally dominant (well conditioned, so two correct
    solvers agree to 1e-12 whatever their rounding order); with weak_diagonal, its rows
    swapped in pairs, so the diagonal is small and every pivot comes from below it."""
    m = 1 if weak_diagonal else 0
    A = np.zeros((n, n))
    for k in range(-(kl - m), ku - m + 1):
        A += np.diag(rng.standard_normal(n - abs(k)), k)
    A += np.diag(3.0 * (kl + ku + 1) * np.sign(rng.standard_normal(n)))
    if weak_diagonal:
        p = np.arange(n)
        p[:n - n % 2] = p[:n - n % 2].reshape(-1, 2)[:, ::-1].ravel()
        A = A[p]
    return to_ab(A, kl, ku)


@pytest.mark.parametrize("n, kl, ku", [(1, 0, 0), (5, 1, 1), (12, 6, 6), (121, 6, 6), (1200, 6, 6), (40, 2, 5), (41, 5, 2)])
@pytest.mark.parametrize("weak_diagonal", [False, True])
def test_matches_scipy(n, kl, ku, weak_diagonal):
    if weak_diagonal and min(kl, ku) == 0:
        pytest.skip("swapping rows needs a band on both sides")
    rng = np.random.default_rng(n * 100 + kl * 10 + ku + weak_diagonal)
    for _ in range(5):
        ab = random_banded(rng, n, kl, ku, weak_diagonal)
        b = rng.standard_normal(n)
        info, x = kernel_solve(ab, kl, ku, b)
        ref = solve_banded((kl, ku), ab, b)
        assert info == 0
        assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_zero_pivot_is_reported_like_lapack():
    ab = np.zeros((13, 30))
    ab[6] = 1.0
    ab[6, 11] = 0.0             # column 11 is zero: singular
    info, _ = kernel_solve(ab, 6, 6, np.ones(30))
    assert info == 12
    with pytest.raises(np.linalg.LinAlgError):
        solve_banded((6, 6), ab, np.ones(30))


def test_newton_matrices_of_the_implicit_solver():
    """The matrices the numpy reference really factors (filleted bend, static
    multipliers)."""
    import catheter_physics as cp
    from catheter_physics.solvers import implicit
    seen = []
    real = implicit.solve_banded

    def spy(lu, ab, rhs, **kw):
        seen.append((ab.copy(), rhs.copy()))
        return real(lu, ab, rhs, **kw)

    implicit.solve_banded = spy
    try:
        model = cp.build_model(cp.Params(n_links=20, alpha=0.21, fillet_radius=2e-4))
        s = cp.initial_state(model)
        for _ in range(300):
            s = implicit.advance(model, s, cp.Inputs(K_v=32 * cp.N_PER_MM15), 1e-3)
    finally:
        implicit.solve_banded = real
    assert len(seen) > 300
    for ab, rhs in seen[::7]:
        info, x = kernel_solve(ab, 6, 6, rhs)
        ref = solve_banded((6, 6), ab, rhs)
        assert info == 0 and np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
