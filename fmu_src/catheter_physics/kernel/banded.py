"""Banded LU with partial pivoting and its solve, compiled (no scipy on the kernel path).

The same algorithm as LAPACK's dgbtf2/dgbtrs (what scipy.linalg.solve_banded calls):
column by column, the pivot is the largest entry at or below the diagonal, rows are
swapped across the columns the elimination reaches, so U gets kl extra superdiagonals
of fill-in. Storage, 0-based, for a matrix with kl sub- and ku superdiagonals:

    lu[kl + ku + i - j, j] = A[i, j]      (lu has 2 kl + ku + 1 rows)

i.e. scipy's `ab` layout (ab[ku + i - j, j] = A[i, j]) placed below kl rows of fill-in.
"""
from .target import njit


@njit("void(f8[:, ::1], f8[:, ::1], i8, i8)")
def load(lu, ab, kl, ku):
    """Copy scipy-layout `ab` ((kl + ku + 1, n)) into the factor array `lu`
    ((2 kl + ku + 1, n)), zeroing the fill-in rows."""
    n = ab.shape[1]
    for j in range(n):
        for i in range(kl):
            lu[i, j] = 0.0
        for i in range(kl + ku + 1):
            lu[kl + i, j] = ab[i, j]


@njit("i8(f8[:, ::1], i8[::1], i8, i8)")
def factor(lu, piv, kl, ku):
    """In-place LU of the banded matrix in `lu` (layout above); piv (n,) int64 receives
    the row interchanges. Returns 0, or 1 + the first column with a zero pivot
    (singular, as LAPACK's info > 0; the factor is then unusable)."""
    n = lu.shape[1]
    kv = kl + ku
    ju = 0
    for j in range(n):
        km = min(kl, n - 1 - j)
        jp = 0
        big = abs(lu[kv, j])
        for r in range(1, km + 1):
            a = abs(lu[kv + r, j])
            if a > big:
                big, jp = a, r
        piv[j] = j + jp
        if lu[kv + jp, j] == 0.0:
            return j + 1
        ju = max(ju, min(j + ku + jp, n - 1))
        if jp != 0:
            for c in range(j, ju + 1):
                a = lu[kv + j - c, c]
                lu[kv + j - c, c] = lu[kv + j + jp - c, c]
                lu[kv + j + jp - c, c] = a
        if km > 0:
            inv = 1.0 / lu[kv, j]
            for r in range(1, km + 1):
                lu[kv + r, j] *= inv
            for c in range(j + 1, ju + 1):
                u = lu[kv + j - c, c]
                if u != 0.0:
                    for r in range(1, km + 1):
                        lu[kv + j + r - c, c] -= lu[kv + r, j] * u
    return 0


@njit("void(f8[:, ::1], i8[::1], i8, i8, f8[::1])")
def solve(lu, piv, kl, ku, b):
    """Solve A x = b in place (b (n,)) with the factor from `factor`."""
    n = lu.shape[1]
    kv = kl + ku
    for j in range(n - 1):
        p = piv[j]
        if p != j:
            a = b[p]
            b[p] = b[j]
            b[j] = a
        bj = b[j]
        if bj != 0.0:
            for r in range(1, min(kl, n - 1 - j) + 1):
                b[j + r] -= lu[kv + r, j] * bj
    for j in range(n - 1, -1, -1):
        b[j] /= lu[kv, j]
        bj = b[j]
        if bj != 0.0:
            for i in range(max(0, j - kv), j):
                b[i] -= lu[kv + i - j, j] * bj
