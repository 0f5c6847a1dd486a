"""The model: parameters -> Model (precomputed, immutable), the State that a step
advances, and the step itself, dispatching to a solver (SPEC 2-4, 6).

    model = build_model(Params())
    state = initial_state(model)
    state, out = step(model, state, Inputs(), 1e-3)

`out` is keyed by the FMU's variable names (SPEC 7); arrays are per point/joint.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from . import contact, friction, kinematics, vessel
from .params import Inputs, ModelError, Params, check_inputs, check_params, default_x_bend


class SolverError(RuntimeError):
    """The step could not be solved even after splitting it; the state is unchanged."""


@dataclass(frozen=True)
class Model:
    p: Params
    centerline: vessel.Centerline
    q0: np.ndarray      # rest angles, rad
    m: float            # link mass, kg
    I: float            # link inertia about its centre, kg m^2
    x_bend: float       # m


@dataclass(frozen=True)
class State:
    """Everything that affects the future (SPEC 7: the FMU state)."""
    t: float
    x_b: float          # base position, m
    v_b: float          # base speed over the last step, m/s
    q: np.ndarray       # joint angles, rad
    qd: np.ndarray      # joint rates, rad/s
    mode: np.ndarray    # friction mode per point (friction.py), int8
    u_t: np.ndarray     # coulomb: tangential spring elongation per point, m
    lam: np.ndarray     # ikuta HOLD: tangential force per point, N
    g: np.ndarray       # friction force of the last step along the wall tangent, N
    F_x: float          # axial force of the base on the catheter over the last step, N
    jammed: int         # points whose friction mode could not be made consistent


def build_model(p: Params) -> Model:
    check_params(p)
    x_bend = default_x_bend(p) if math.isnan(p.x_bend) else p.x_bend
    if p.geometry == "bend":
        cl = vessel.bend(x_bend, p.alpha, p.radius_table)
    elif p.geometry == "arc":
        cl = vessel.arc_bend(x_bend, p.alpha, p.fillet_radius, p.radius_table)
    elif p.geometry == "polyline":
        cl = vessel.polyline(p.polyline, p.radius_table)
    else:
        raise ModelError("vessel.geometry", p.geometry, "must be 'bend', 'arc' or 'polyline'")
    if cl.radius_R.size and np.any(cl.radius_R < p.R_c):
        raise ModelError("vessel.radius_table", float(cl.radius_R.min()), f"radius below catheter.R_c = {p.R_c!r}")
    q0 = np.asarray(p.q0, float) if p.q0 else np.zeros(p.n_links)
    m, I = kinematics.link_mass(p.R_c, p.link_length, p.density)
    return Model(p, cl, q0, m, I, x_bend)


def initial_state(model: Model) -> State:
    """SPEC 2: straight along +x, base at the origin, at rest."""
    n = model.p.n_links
    z = np.zeros(n)
    return State(0.0, 0.0, 0.0, z.copy(), z.copy(), np.zeros(n, np.int8), z.copy(), z.copy(), z.copy(), 0.0, 0)


def evaluate(model: Model, u: Inputs, x_b, phi, dp_of, mode, lam, u_t):
    """Contact and friction forces of the chain at link angles phi (SPEC 4).

    dp_of(P) gives each point's displacement over the step (or its velocity: both laws
    only use its direction). Returns a dict of per-point arrays: P, frame, |f_n| and its
    derivative, g (friction along t), the mask of points whose g is a multiplier with its
    constraint c (dc/dP, dc/dlam), F (n, 2), and the local force Jacobian A = dF/dP
    (n, 2, 2) at fixed modes."""
    p = model.p
    pts = kinematics.points(x_b, phi, p.link_length)
    P = pts[1:]
    fr = contact.frame(model.centerline, P, phi, p.R_c, p.R_v)
    f, fp = contact.normal_magnitude(fr.delta, u.K_v)
    active = fr.delta > 0
    mu_s, mu_d = friction.coefficients(fr.theta, u.mu_s0, u.mu_d0, u.mu_s_slope, u.mu_d_slope)
    dp = dp_of(P)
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
    return dict(pts=pts, P=P, frame=fr, f=f, active=active, mu_s=mu_s, mu_d=mu_d, dp=dp, g=g,
                mult=mult, c=c, dc=dc, dcl=dcl, stick=stick, F=F, A=A)


def step(model: Model, state: State, u: Inputs, dt: float):
    """Advance by the communication step dt (s) with inputs u held; returns (state, out)."""
    if not (isinstance(dt, (float, int, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ModelError("step size", dt, "must be a finite number > 0")
    check_inputs(u)
    if model.p.solver == "paper":
        from .explicit import advance
    else:
        from .implicit import advance
    new = advance(model, state, u, float(dt))
    return new, outputs(model, new, u)


def outputs(model: Model, s: State, u: Inputs) -> dict:
    """The FMU's outputs (SPEC 7) for state s; friction and F_x are those of its last step."""
    p = model.p
    phi = kinematics.link_angles(s.q)
    pts = kinematics.points(s.x_b, phi, p.link_length)
    fr = contact.frame(model.centerline, pts[1:], phi, p.R_c, p.R_v)
    f, _ = contact.normal_magnitude(fr.delta, u.K_v)
    active = fr.delta > 0
    g = np.where(active, s.g, 0.0)
    return {
        "time": s.t,
        "tip.x": float(pts[-1, 0]), "tip.y": float(pts[-1, 1]), "tip.angle": float(phi[-1]),
        "proximal.x": s.x_b, "proximal.F_x": s.F_x,
        "contact.F_n": float(f.sum()), "contact.F_t": float(np.abs(g).sum()),
        "contact.count": int(active.sum()),
        "contact.max_penetration": float(max(fr.delta.max(), 0.0)),
        "contact.jammed": int(s.jammed),
        "joint.q": s.q.copy(), "contact.f_n": f, "contact.f_t": g,
    }


def state_to_bytes(s: State) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{f.name: np.asarray(getattr(s, f.name)) for f in fields(State)})
    return buf.getvalue()


def state_from_bytes(b: bytes) -> State:
    with np.load(io.BytesIO(b), allow_pickle=False) as z:
        kw = {f.name: z[f.name] for f in fields(State)}
    for name in ("t", "x_b", "v_b", "F_x"):
        kw[name] = float(kw[name])
    kw["jammed"] = int(kw["jammed"])
    return State(**kw)


def with_state(s: State, **kw) -> State:
    return replace(s, **kw)
