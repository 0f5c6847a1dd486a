"""Velocity-loop design of the drive: plant, PI gains, analytic closed-loop response.

Plant from motor voltage u to stage speed v (params.py), sliding in one direction, with
the Coulomb force and the load as disturbances:

    V(s)/U(s) = K / (a2 s^2 + a1 s + a0),  a2 = L M,  a1 = L b + R M,  a0 = R b + K^2

Its poles s1 (slow, mechanical with back-emf damping) and s2 (fast, electrical) are real
for any practical motor. Design (pole-zero cancellation): the PI zero cancels s1,

    Ti = -1/s1,   C(s) = Kp (1 + 1/(Ti s)),   C P = Kp K / (a2 s (s - s2)),

so the reference-to-speed response is a second-order low-pass without zero,

    T(s) = Kp K/a2 / (s^2 - s2 s + Kp K/a2),  poles p_s = -1/tau_cl,  p_f = s2 + 1/tau_cl,

and Kp = a2 p_s p_f / K is chosen so that the slow closed-loop pole is at -1/tau_cl.
A step dr of the reference (from rest without friction, or from steady sliding with
friction and load constant, which the integrator has absorbed) gives

    v(t) = v0 + dr [1 - (p_f e^(p_s t) - p_s e^(p_f t)) / (p_f - p_s)].

Friction and load enter as disturbances through the cancelled pole: they are rejected
with the open-loop time constant -1/s1.
"""
from __future__ import annotations

import math

import numpy as np

from .params import DriveError, Params


def plant(p: Params) -> tuple:
    """(a2, a1, a0) of the plant's denominator; numerator K."""
    return p.L * p.M, p.L * p.b + p.R * p.M, p.R * p.b + p.K ** 2


def plant_poles(p: Params) -> tuple:
    """(s1, s2): slow and fast open-loop poles, 1/s (real, negative)."""
    a2, a1, a0 = plant(p)
    disc = a1 * a1 - 4 * a2 * a0
    if disc <= 0:
        raise DriveError("motor.L", p.L, "plant poles are complex: the PI design by "
                         "pole-zero cancellation needs two real poles (smaller L)")
    r = math.sqrt(disc)
    # numerically stable roots
    q = -0.5 * (a1 + r)
    s2, s1 = q / a2, a0 / q
    return s1, s2


def design_pi(p: Params, tau_cl: float | None = None) -> tuple:
    """(Kp, Ki) placing the slow closed-loop pole at -1/tau_cl (default p.tau_cl)."""
    tau = p.tau_cl if tau_cl is None else tau_cl
    s1, s2 = plant_poles(p)
    a2 = plant(p)[0]
    w = 1.0 / tau
    if not (0 < w < -s2 / 2):
        raise DriveError("tau_cl", tau, f"must be > {-2 / s2:.3g} s (twice the electrical "
                         "time constant) for real closed-loop poles")
    Kp = a2 * w * (-s2 - w) / p.K
    Ki = Kp * (-s1)
    return Kp, Ki


def resolve(p: Params) -> Params:
    """p with nan gains replaced by design_pi's."""
    if math.isnan(p.Kp) or math.isnan(p.Ki):
        Kp, Ki = design_pi(p)
        p = p.replace(Kp=Kp if math.isnan(p.Kp) else p.Kp, Ki=Ki if math.isnan(p.Ki) else p.Ki)
    return p


def closed_loop_poles(p: Params, tau_cl: float | None = None) -> tuple:
    """(p_s, p_f) of the designed loop."""
    tau = p.tau_cl if tau_cl is None else tau_cl
    _, s2 = plant_poles(p)
    return -1.0 / tau, s2 + 1.0 / tau


def step_response(t, p: Params, tau_cl: float | None = None, v0: float = 0.0,
                  dr: float = 1.0):
    """Designed speed response v(t) to a reference step dr at t = 0 (module docstring)."""
    ps, pf = closed_loop_poles(p, tau_cl)
    t = np.asarray(t, float)
    return v0 + dr * (1.0 - (pf * np.exp(ps * t) - ps * np.exp(pf * t)) / (pf - ps))


def closed_loop_tf(p: Params, Kp: float, Ki: float) -> tuple:
    """(num, den) polynomials (highest power first) of r -> v for any PI gains:
    T = K (Kp s + Ki) / (a2 s^3 + a1 s^2 + (a0 + K Kp) s + K Ki)."""
    a2, a1, a0 = plant(p)
    K = p.K
    return [K * Kp, K * Ki], [a2, a1, a0 + K * Kp, K * Ki]
