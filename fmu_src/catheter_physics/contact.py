"""Stage 2b, collision: penetration, contact frame and the normal force of Eq. 10 (docs/model.md §4).

For each contact point p_i: c_i the nearest centerline point, l_i = p_i - c_i,
delta_i = |l_i| + R_c - R_v. The normal force on the catheter, Eq. 10 with the physical
sign, is f_n,i = -K_v delta_i^1.5 n_i with n_i = l_i/|l_i|: back towards the centerline.

Where a radius table makes the wall taper (slope m = dR_v/ds, times ds/dx: 1 on a
segment, 0 at a vertex, the arclength rate on an arc), the wall is inclined to the
centerline: the force acts along the gradient of delta, grad delta = n - m t, i.e. along
the wall's normal n_w = (n - m t)/sqrt(1 + m^2) (Frame.n), with the tangent
t_w = (t + m n)/sqrt(1 + m^2) (Frame.t), and |f_n| = K_v delta^1.5 sqrt(1 + m^2)
(Frame.grad = |grad delta|): the force is minus the gradient of the wall's energy
0.4 K_v delta^2.5, delta stays the radial penetration (continuous everywhere). The frame
turns with motion along the centerline's tangent t (Frame.tc): dn_w/dP = inv_rho t_w tc^T,
dt_w/dP = -inv_rho n_w tc^T (the Newton tangent leaves out the change of m along the
wall, which is nonzero only on a tapered arc, where ds/dx varies with |P - C|: it only
slows convergence, the force itself is exact). At a polyline's vertex s stands still,
so there m = 0: the force turns by about m where a point passes from a segment's region
into a vertex's (round the corners, vessel.fillet_radius > 0, to avoid it).
"""
from dataclasses import dataclass

import numpy as np

from . import vessel

HERTZ_EXPONENT = 1.5   # Eq. 10: |f_n| = K_v delta^HERTZ_EXPONENT (normal_magnitude)
# the deepest penetration the contact law describes, as a fraction of catheter.R_c: a
# step ending deeper is refused (docs/model.md §4, "Validity")
PENETRATION_MAX = 0.5
POINT_LAWS = ("normal_magnitude", "wall_energy", "too_deep")   # compiled into the kernel (kernel/implicit.py: _laws)


@dataclass(frozen=True)
class Frame:
    """Contact geometry of n points (arrays of length n, vectors (n, 2))."""
    delta: np.ndarray    # penetration, m (<= 0: no contact)
    n: np.ndarray        # unit normal, centerline -> point (into the wall)
    t: np.ndarray        # unit forward tangent of the wall
    inv_rho: np.ndarray  # turning rate of n per tangential motion, 1/m (vessel.nearest)
    theta: np.ndarray    # contact angle between link and wall tangent, in [0, pi/2], rad
    s: np.ndarray        # arclength of the nearest centerline point, m
    tc: np.ndarray       # the centerline's tangent: the frame turns with motion along it
    grad: np.ndarray | None = None   # |grad delta| on a tapered wall (None: 1)


def frame(cl, P, phi, R_c, R_v):
    """Contact frame of points P (n, 2) on links of direction phi (n,)."""
    c, s, t, inv_rho, s_rate = vessel.nearest(cl, P, rate=True)
    l = P - c
    dist = np.hypot(l[:, 0], l[:, 1])
    # on the centerline itself the normal is undefined: any unit vector normal to t serves
    # (delta = R_c - R_v <= 0 there, so it carries no force)
    on = dist == 0
    n = np.where(on[:, None], np.stack((-t[:, 1], t[:, 0]), axis=1), l / np.where(on, 1.0, dist)[:, None])
    delta = dist + R_c - vessel.radius(cl, s, R_v)
    tc, grad = t, None
    if cl.radius_s.size:                        # a tapered wall (module docstring)
        m = vessel.radius_slope(cl, s) * s_rate
        if np.any(m != 0):
            grad = np.sqrt(1.0 + m * m)
            n, t = (n - m[:, None] * t) / grad[:, None], (t + m[:, None] * n) / grad[:, None]
    cos_th = np.abs(np.cos(phi) * t[:, 0] + np.sin(phi) * t[:, 1])
    theta = np.arccos(np.minimum(cos_th, 1.0))
    return Frame(delta, n, t, np.where(on, 0.0, inv_rho), theta, s, tc, grad)


def normal_force(fr: Frame, K_v):
    """(|f_n|, its derivative per unit motion along fr.n) at the points of frame fr:
    normal_magnitude, times |grad delta| and its square on a tapered wall."""
    f, fp = normal_magnitude(fr.delta, K_v)
    if fr.grad is not None:
        f, fp = f * fr.grad, fp * (fr.grad * fr.grad)
    return f, fp


def normal_magnitude(delta, K_v):
    """(|f_n|, d|f_n|/d delta) of Eq. 10: K_v delta^1.5 and 1.5 K_v delta^0.5 where
    delta > 0, N and N/m (delta^1.5 as delta sqrt(delta): sqrt is correctly rounded, a
    power is not). Scalars or arrays; the kernel compiles it (kernel/implicit.py)."""
    d = np.maximum(delta, 0.0)
    r = np.sqrt(d)
    return K_v * d * r, HERTZ_EXPONENT * K_v * r


def wall_energy(delta, K_v):
    """The wall's elastic energy of Eq. 10, J: K_v delta^2.5 / 2.5 (its derivative along
    delta is normal_magnitude's |f_n|). Scalars or arrays."""
    return (1.0 / (HERTZ_EXPONENT + 1)) * K_v * np.maximum(delta, 0.0) ** (HERTZ_EXPONENT + 1)


def too_deep(delta, R_c, K_v):
    """A penetration delta (m) beyond what Eq. 10 describes: more than PENETRATION_MAX
    of the catheter's radius R_c (m) into a wall of stiffness K_v > 0 (K_v = 0: no wall,
    any delta is free space), or NaN. Scalars or arrays."""
    return ((delta > PENETRATION_MAX * R_c) & (K_v > 0)) | (delta != delta)
