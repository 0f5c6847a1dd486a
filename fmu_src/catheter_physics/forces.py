"""Stages 2-3 together: the wall's forces on the chain at given link angles (SPEC 4).

`wall` gives the contact geometry and the normal forces of Eq. 10; `evaluate` adds the
friction law at fixed friction modes and the local force Jacobian that the implicit
solver's Newton iteration needs. Plain arrays in, a frozen `Forces` out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import contact, friction, kinematics


@dataclass(frozen=True)
class Forces:
    """The wall's forces on the contact points p_1..p_n (arrays of length n, vectors
    (n, 2)), at fixed friction modes."""
    frame: contact.Frame  # contact geometry
    f: np.ndarray         # |f_n|, N
    active: np.ndarray    # in contact (delta > 0)
    mu_s: np.ndarray      # friction coefficients at the contact angle
    mu_d: np.ndarray
    dp: np.ndarray        # displacement over the step (or velocity), m
    g: np.ndarray         # friction along the wall tangent t, N
    mult: np.ndarray      # g is a multiplier (ikuta STATIC/HOLD) with constraint c = 0
    c: np.ndarray         # that constraint, and its derivatives dc/dP (n, 2), dc/dlam
    dc: np.ndarray
    dcl: np.ndarray
    stick: np.ndarray | None  # coulomb: the spring sticks (None for ikuta)
    F: np.ndarray         # total force -|f_n| n + g t, N
    A: np.ndarray         # dF/dP (n, 2, 2) at fixed modes, N/m


def wall(model, u, x_b, phi):
    """(points p_0..p_n, contact Frame of p_1..p_n, |f_n|, d|f_n|/d delta) at link angles phi."""
    p = model.p
    pts = kinematics.points(x_b, phi, p.link_length)
    fr = contact.frame(model.centerline, pts[1:], phi, p.R_c, p.R_v)
    f, fp = contact.normal_magnitude(fr.delta, u.K_v)
    return pts, fr, f, fp


def evaluate(model, u, x_b, phi, dp_of, mode, lam, u_t) -> Forces:
    """Contact and friction forces of the chain at link angles phi (SPEC 4).

    dp_of(P) gives each point's displacement over the step (or its velocity: both laws
    only use its direction); mode, lam, u_t are the friction modes, multipliers and
    coulomb spring elongations of the points (State)."""
    p = model.p
    pts, fr, f, fp = wall(model, u, x_b, phi)
    active = fr.delta > 0
    mu_s, mu_d = friction.coefficients(fr.theta, u.mu_s0, u.mu_d0, u.mu_s_slope, u.mu_d_slope)
    dp = dp_of(pts[1:])
    if p.friction_law == "ikuta":
        g, dg, mult, c, dc, dcl = friction.ikuta(mode, f, fp, fr, dp, lam, mu_s, mu_d)
        mult = mult & active
        g = np.where(active, g, 0.0)
        stick = None
    else:
        stuck = (mode != friction.SLIDE)
        g, dg, stick = friction.coulomb(stuck, f, fp, fr, dp, u_t, p.k_t, mu_s, mu_d)
        mult = np.zeros_like(active)
        c = dcl = np.zeros_like(f)
        dc = np.zeros_like(dp)
    n, t, k = fr.n, fr.t, fr.inv_rho
    F = -f[:, None] * n + g[:, None] * t
    # dF/dP at fixed mode: |f_n| grows along n, the frame (n, t) turns at rate inv_rho
    A = (-fp[:, None, None] * n[:, :, None] * n[:, None, :]
         - (f * k)[:, None, None] * t[:, :, None] * t[:, None, :]
         - (g * k)[:, None, None] * n[:, :, None] * t[:, None, :]
         + t[:, :, None] * dg[:, None, :])
    return Forces(fr, f, active, mu_s, mu_d, dp, g, mult, c, dc, dcl, stick, F, A)
