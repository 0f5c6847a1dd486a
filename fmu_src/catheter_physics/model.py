"""The model: parameters -> Model (precomputed, immutable), and the step, dispatching to a
solver through SOLVERS (SPEC 2-4, 6).

    model = build_model(Params())
    state = initial_state(model)
    state, out = step(model, state, Inputs(), 1e-3)

`out` is keyed by the FMU's variable names (SPEC 7); arrays are per point/joint.
Imports run one way: params, state, forces -> solvers -> model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import forces, kinematics, vessel
from .errors import ModelError
from .params import Inputs, Params, check_inputs, check_params, default_x_bend
from .solvers import explicit, implicit
from .state import State

SOLVERS = {"implicit": implicit.advance, "paper": explicit.advance}


@dataclass(frozen=True)
class Model:
    p: Params
    centerline: vessel.Centerline
    q0: np.ndarray      # rest angles, rad
    m: float            # link mass, kg
    I: float            # link inertia about its centre, kg m^2
    x_bend: float       # m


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


def step(model: Model, state: State, u: Inputs, dt: float):
    """Advance by the communication step dt (s) with inputs u held; returns (state, out)."""
    if not (isinstance(dt, (float, int, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ModelError("step size", dt, "must be a finite number > 0")
    check_inputs(u)
    new = SOLVERS[model.p.solver](model, state, u, float(dt))
    return new, outputs(model, new, u)


def outputs(model: Model, s: State, u: Inputs) -> dict:
    """The FMU's outputs (SPEC 7) for state s; friction and F_x are those of its last step."""
    phi = kinematics.link_angles(s.q)
    pts, fr, f, _ = forces.wall(model, u, s.x_b, phi)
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
