"""Stage 2b, collision: penetration, contact frame and the normal force of Eq. 10 (SPEC 4).

For each contact point p_i: c_i the nearest centerline point, l_i = p_i - c_i,
delta_i = |l_i| + R_c - R_v. The normal force on the catheter, Eq. 10 with the physical
sign, is f_n,i = -K_v delta_i^1.5 n_i with n_i = l_i/|l_i|: back towards the centerline.

Where a radius table makes the wall taper (slope m = dR_v/ds, times ds/dx on arcs), the
wall is inclined to the centerline: its normal is n_w = (n - m t)/sqrt(1 + m^2), its
tangent t_w = (t + m n)/sqrt(1 + m^2), and the penetration is measured along n_w,
delta = (|l| - R_v(s))/sqrt(1 + m^2) + R_c (exact for a straight tapered segment, whose
wall is the line R_v(s) off the centerline; then grad delta = n_w, so the force is the
gradient of the wall's energy; on a tapered arc the change of m with |P - C| is left out,
a relative error of about R_c m^2 / |P - C|). The frame still turns with motion along
the centerline's tangent t (Frame.tc): dn_w/dP = inv_rho t_w tc^T, dt_w/dP = -inv_rho n_w tc^T.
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
    tc: np.ndarray       # the centerline's tangent: the frame turns with motion along it


def frame(cl, P, phi, R_c, R_v):
    """Contact frame of points P (n, 2) on links of direction phi (n,)."""
    c, s, t, inv_rho, s_rate = vessel.nearest(cl, P, rate=True)
    l = P - c
    dist = np.hypot(l[:, 0], l[:, 1])
    # on the centerline itself the normal is undefined: any unit vector normal to t serves
    # (delta = R_c - R_v <= 0 there, so it carries no force)
    on = dist == 0
    n = np.where(on[:, None], np.stack((-t[:, 1], t[:, 0]), axis=1), l / np.where(on, 1.0, dist)[:, None])
    R = vessel.radius(cl, s, R_v)
    delta = dist + R_c - R
    tc = t
    if cl.radius_s.size:                        # a tapered wall (module docstring)
        m = vessel.radius_slope(cl, s) * s_rate
        if np.any(m != 0):
            cw = 1.0 / np.sqrt(1.0 + m * m)
            delta = np.where(m == 0, delta, cw * (dist - R) + R_c)
            n, t = cw[:, None] * (n - m[:, None] * t), cw[:, None] * (t + m[:, None] * n)
    cos_th = np.abs(np.cos(phi) * t[:, 0] + np.sin(phi) * t[:, 1])
    theta = np.arccos(np.minimum(cos_th, 1.0))
    return Frame(delta, n, t, np.where(on, 0.0, inv_rho), theta, s, tc)


def normal_magnitude(delta, K_v):
    """(|f_n|, d|f_n|/d delta): K_v delta^1.5 and 1.5 K_v delta^0.5 where delta > 0, N and N/m."""
    d = np.maximum(delta, 0.0)
    r = np.sqrt(d)
    return K_v * d * r, 1.5 * K_v * r
