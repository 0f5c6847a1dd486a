"""Stage 0 of the 3D rod: unit quaternions and the rotation group's maps (docs/model.md §10.1).

Quaternions are float64 4-arrays (w, x, y, z), unit norm; R(q) is the rotation matrix.
A rotation vector phi (rad) has exp(phi) = (cos |phi|/2, sin(|phi|/2) phi/|phi|), and
log is its inverse onto |phi| <= pi. Increments act on the left, in world axes:
R <- exp(dphi^) R. The right Jacobian's inverse is

    J_r^-1(theta) = I + theta^/2 + beta(t) theta^ theta^,
    beta(t) = 1/t^2 - cot(t/2)/(2 t),   t = |theta|,

so that exp(theta^) exp(eps^) = exp((theta + J_r^-1 eps)^) to first order; on the left
exp(eps^) exp(theta^) = exp((theta + J_l^-1 eps)^) with J_l^-1(theta) = J_r^-1(theta)^T.
beta has cancellation near 0 (two terms of 1/t^2 whose difference is 1/12: the direct
form's relative error is ~12 eps/t^2), and beta'(t)/t worse (~720 eps/t^4): both are
taken from their series below SERIES_T = 0.1 rad (design-3d says 1e-4, where the direct
beta is off by 3e-8 relative and beta'/t by O(1)); the series' first omitted terms are
below 3e-15 relative there, the direct forms' errors below 3e-13 and 2e-9 above it.

Every function writes into `out` arrays the caller owns (nothing allocated), and is
compiled by spatial.jit.
"""
import math

from .jit import jit

SERIES_T = 0.1    # rad: beta(t) and beta'(t)/t by their series below this (module docstring)


@jit
def quat_mul(a, b, out):
    """out = a (x) b, the rotation R(a) R(b). out must not alias a or b."""
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@jit
def quat_conj_mul(a, b, out):
    """out = conj(a) (x) b, the relative rotation R(a)^T R(b). out must not alias a or b."""
    out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    out[1] = a[0] * b[1] - a[1] * b[0] - a[2] * b[3] + a[3] * b[2]
    out[2] = a[0] * b[2] + a[1] * b[3] - a[2] * b[0] - a[3] * b[1]
    out[3] = a[0] * b[3] - a[1] * b[2] + a[2] * b[1] - a[3] * b[0]


@jit
def quat_exp(phi, out):
    """out = exp(phi), the unit quaternion of rotation vector phi (rad)."""
    t = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    s = math.sin(0.5 * t) / t if t > 0.0 else 0.5
    out[0] = math.cos(0.5 * t)
    out[1] = s * phi[0]
    out[2] = s * phi[1]
    out[3] = s * phi[2]


@jit
def quat_log(q, out):
    """out = log(q), the rotation vector (rad, |out| <= pi) of unit quaternion q."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0.0:            # q and -q are one rotation: take the angle in [0, pi]
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    f = 2.0 * math.atan2(s, w) / s if s > 0.0 else 2.0
    out[0] = f * x
    out[1] = f * y
    out[2] = f * z


@jit
def quat_normalize(q):
    r = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] *= r


@jit
def quat_matrix(q, R):
    """R (3, 3) = the rotation matrix of unit quaternion q."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@jit
def beta(t):
    """beta(t) of J_r^-1 (module docstring), t >= 0 rad."""
    if t < SERIES_T:     # from cot x = 1/x - x/3 - x^3/45 - 2x^5/945 - x^7/4725 - 2x^9/93555
        t2 = t * t
        return 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 * (1.0 / 1209600.0 + t2 / 47900160.0)))
    h = 0.5 * t
    return 1.0 / (t * t) - math.cos(h) / (2.0 * t * math.sin(h))


@jit
def dbeta_over_t(t):
    """beta'(t)/t, 1/rad^4 (t >= 0 rad): what d beta/d theta = (beta'/t) theta^T needs."""
    t2 = t * t
    if t < SERIES_T:
        return 1.0 / 360.0 + t2 * (1.0 / 7560.0 + t2 * (1.0 / 201600.0 + t2 / 5987520.0))
    h = 0.5 * t
    sh = math.sin(h)
    return (-2.0 / (t2 * t) + 1.0 / (4.0 * t * sh * sh) + math.cos(h) / (2.0 * t2 * sh)) / t


@jit
def jr_inv(theta, out):
    """out (3, 3) = J_r^-1(theta)."""
    t = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    b = beta(t)
    for i in range(3):
        for j in range(3):
            out[i, j] = b * theta[i] * theta[j]
        out[i, i] += 1.0 - b * t * t
    out[0, 1] -= 0.5 * theta[2]
    out[1, 0] += 0.5 * theta[2]
    out[0, 2] += 0.5 * theta[1]
    out[2, 0] -= 0.5 * theta[1]
    out[1, 2] -= 0.5 * theta[0]
    out[2, 1] += 0.5 * theta[0]


@jit
def jr_inv_dtheta(theta, v, out):
    """out (3, 3) = d(J_r^-1(theta) v)/d theta at fixed v:
    -v^/2 + (beta'/t) (theta (theta.v) - t^2 v) theta^T + beta ((theta.v) I + theta v^T - 2 v theta^T)."""
    t = math.sqrt(theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2])
    b = beta(t)
    db = dbeta_over_t(t)
    tv = theta[0] * v[0] + theta[1] * v[1] + theta[2] * v[2]
    for i in range(3):
        w = db * (theta[i] * tv - t * t * v[i])
        for j in range(3):
            out[i, j] = w * theta[j] + b * (theta[i] * v[j] - 2.0 * v[i] * theta[j])
        out[i, i] += b * tv
    out[0, 1] += 0.5 * v[2]
    out[1, 0] -= 0.5 * v[2]
    out[0, 2] -= 0.5 * v[1]
    out[2, 0] += 0.5 * v[1]
    out[1, 2] += 0.5 * v[0]
    out[2, 1] -= 0.5 * v[0]
