"""Banded LU with partial pivoting and its solve, compiled (no scipy on the kernel path).

The same algorithm as LAPACK's dgbtf2/dgbtrs (what scipy.linalg.solve_banded calls):
column by column, the pivot is the largest entry at or below the diagonal, rows are
swapped across the columns the elimination reaches, so U gets kl extra superdiagonals
of fill-in. Storage, 0-based, for a matrix with kl sub- and ku superdiagonals:

    lu[j, kl + ku + i - j] = A[i, j]      (lu is (n, 2 kl + ku + 1))

i.e. LAPACK's column-major band array (the kl rows of fill-in first, then scipy's `ab`
rows) with each column contiguous: one elimination step reads and writes a few
consecutive cache lines, where a row-major band (19 rows of 6n) touches 19 lines far
apart for every column (at n = 1000, 19 streams through 0.9 MB).

`gbtrf` and `gbtrs` are written for any band; the kernel calls them with the constants
KL = KU = 6 (implicit.py) and numba inlines them there, so every inner loop has a trip
count known at compile time (the columns away from the matrix's end are split off for
that) and is unrolled: 0.5-0.6 of the time of the same loops with run-time bounds
(measured on the paper scenario's Newton matrices, n = 20 and 1000).
`factor` and `solve` are the same for calls from Python (tests). None of this changes
the arithmetic: the same operations in the same order, bit for bit.
"""
from .target import njit


@njit("void(f8[:, ::1], f8[:, ::1], i8, i8)")
def load(lu, ab, kl, ku):
    """Copy scipy-layout `ab` ((kl + ku + 1, n)) into the factor array `lu`
    ((n, 2 kl + ku + 1)), zeroing the fill-in."""
    n = ab.shape[1]
    for j in range(n):
        for i in range(kl):
            lu[j, i] = 0.0
        for i in range(kl + ku + 1):
            lu[j, kl + i] = ab[i, j]


@njit(inline=True)
def gbtrf(lu, piv, kl, ku):
    """In-place LU of the banded matrix in `lu` (layout above); piv (n,) int64 receives
    the row interchanges. Returns 0, or 1 + the first column with a zero pivot
    (singular, as LAPACK's info > 0; the factor is then unusable)."""
    n = lu.shape[0]
    ju = 0
    m = max(0, n - kl)
    for j in range(m):                  # kl rows below the diagonal: a fixed count
        ju = _eliminate(lu, piv, j, kl, ju, kl, ku)
        if ju < 0:
            return j + 1
    for j in range(m, n):
        ju = _eliminate(lu, piv, j, n - 1 - j, ju, kl, ku)
        if ju < 0:
            return j + 1
    return 0


@njit(inline=True)
def _eliminate(lu, piv, j, km, ju, kl, ku):
    """Column j of gbtrf (dgbtf2's loop body), km rows below the diagonal; ju: the last
    column the elimination has reached. Returns the new ju, or -1 for a zero pivot."""
    kv = kl + ku
    jp = 0
    big = abs(lu[j, kv])
    for r in range(1, km + 1):
        a = abs(lu[j, kv + r])
        if a > big:
            big, jp = a, r
    piv[j] = j + jp
    if lu[j, kv + jp] == 0.0:
        return -1
    ju = max(ju, min(j + ku + jp, lu.shape[0] - 1))
    if jp != 0:
        for c in range(j, ju + 1):
            a = lu[c, kv + j - c]
            lu[c, kv + j - c] = lu[c, kv + j + jp - c]
            lu[c, kv + j + jp - c] = a
    if km > 0:
        inv = 1.0 / lu[j, kv]
        for r in range(1, km + 1):
            lu[j, kv + r] *= inv
        for e in range(1, kv + 1):      # column c = j + e <= ju: a fixed trip count
            if j + e <= ju:
                u = lu[j + e, kv - e]
                if u != 0.0:
                    for r in range(1, km + 1):
                        lu[j + e, kv - e + r] -= lu[j, kv + r] * u
    return ju


@njit(inline=True)
def gbtrs(lu, piv, kl, ku, b):
    """Solve A x = b in place (b (n,)) with the factor from `gbtrf`. The entry each
    column's step ends on (b[j + 1] going down, b[j - 1] going up) is the next step's
    start: it is carried in a register, not stored and loaded again (the two sweeps are
    chains of dependent steps, each as long as its latency)."""
    n = lu.shape[0]
    kv = kl + ku
    if kl > 0 and n > 1:                # L (none for kl = 0: no interchanges either)
        m = max(0, n - 1 - kl)
        x = b[0]
        for j in range(m):              # a fixed count where it has one
            x = _forward(lu, piv, j, kl, kv, b, x)
        for j in range(m, n - 1):
            x = _forward(lu, piv, j, n - 1 - j, kv, b, x)
        b[n - 1] = x
    if kv == 0:                         # U diagonal
        for j in range(n):
            b[j] /= lu[j, 0]
        return
    x = b[n - 1]
    for j in range(n - 1, kv - 1, -1):  # U
        x = _backward(lu, j, kv, kv, b, x)
    for j in range(min(kv, n) - 1, 0, -1):
        x = _backward(lu, j, j, kv, b, x)
    b[0] = x / lu[0, kv]


@njit(inline=True)
def _forward(lu, piv, j, km, kv, b, bj):
    """Interchange j and column j of L (km >= 1 rows below the diagonal) on b, whose
    entry j is bj (b[j] itself not yet stored); returns the new b[j + 1]."""
    p = piv[j]
    if p != j:
        a = b[p]
        b[p] = bj
        bj = a
    b[j] = bj
    if bj == 0.0:
        return b[j + 1]
    for r in range(2, km + 1):
        b[j + r] -= lu[j, kv + r] * bj
    return b[j + 1] - lu[j, kv + 1] * bj


@njit(inline=True)
def _backward(lu, j, nu, kv, b, bj):
    """Row j of U (nu >= 1 entries above the diagonal) on b, whose entry j is bj (not
    yet divided, nor stored); returns the new b[j - 1]."""
    xj = bj / lu[j, kv]
    b[j] = xj
    if xj == 0.0:
        return b[j - 1]
    for i in range(j - nu, j - 1):
        b[i] -= lu[j, kv + i - j] * xj
    return b[j - 1] - lu[j, kv - 1] * xj


@njit("i8(f8[:, ::1], i8[::1], i8, i8)")
def factor(lu, piv, kl, ku):
    """gbtrf, callable from Python."""
    return gbtrf(lu, piv, kl, ku)


@njit("void(f8[:, ::1], i8[::1], i8, i8, f8[::1])")
def solve(lu, piv, kl, ku, b):
    """gbtrs, callable from Python."""
    gbtrs(lu, piv, kl, ku, b)
