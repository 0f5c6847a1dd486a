"""Stage 2b, collision: penetration, contact frame and the normal force of Eq. 10 (SPEC 4).

For each contact point p_i: c_i the nearest centerline point, l_i = p_i - c_i,
delta_i = |l_i| + R_c - R_v. The normal force on the catheter, Eq. 10 with the physical
sign, is f_n,i = -K_v delta_i^1.5 n_i with n_i = l_i/|l_i|: back towards the centerline.
"""
from dataclasses import dataclass

import numpy as np

from . import vessel


@dataclass(frozen=True)
class Frame:
    """Contact geometry of n points (arrays of length n, vectors (n, 2))."""
    delta: np.ndarray    # penetration, m (<= 0: no contact)
    n: np.ndarray        # unit normal, centerline -> point (into the wall)
    t: np.ndarray        # unit forward tangent of the wall
    inv_rho: np.ndarray  # turning rate of n per tangential motion, 1/m (vessel.nearest)
    theta: np.ndarray    # contact angle between link and wall tangent, in [0, pi/2], rad
    s: np.ndarray        # arclength of the nearest centerline point, m


def frame(cl, P, phi, R_c, R_v):
    """Contact frame of points P (n, 2) on links of direction phi (n,)."""
    c, s, t, inv_rho = vessel.nearest(cl, P)
    l = P - c
    dist = np.hypot(l[:, 0], l[:, 1])
    # on the centerline itself the normal is undefined: any unit vector normal to t serves
    # (delta = R_c - R_v <= 0 there, so it carries no force)
    on = dist == 0
    n = np.where(on[:, None], np.stack((-t[:, 1], t[:, 0]), axis=1), l / np.where(on, 1.0, dist)[:, None])
    delta = dist + R_c - vessel.radius(cl, s, R_v)
    cos_th = np.abs(np.cos(phi) * t[:, 0] + np.sin(phi) * t[:, 1])
    theta = np.arccos(np.minimum(cos_th, 1.0))
    return Frame(delta, n, t, np.where(on, 0.0, inv_rho), theta, s)


def normal_magnitude(delta, K_v):
    """(|f_n|, d|f_n|/d delta): K_v delta^1.5 and 1.5 K_v delta^0.5 where delta > 0, N and N/m."""
    d = np.maximum(delta, 0.0)
    r = np.sqrt(d)
    return K_v * d * r, 1.5 * K_v * r
