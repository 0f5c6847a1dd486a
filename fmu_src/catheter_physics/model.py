"""The model: parameters -> Model (precomputed, immutable), and the step, dispatching to a
solver through SOLVERS (docs/model.md §2-4, 6).

    model = build_model(Params())
    state = initial_state(model)
    state, out = step(model, state, Inputs(), 1e-3)

    st = stepper_for(model)    # the same step in place, for many steps (stepper.py)

`out` is keyed by the FMU's variable names (docs/model.md §7); arrays are per point/joint.
Imports run one way: params, state, stepper, forces -> solvers -> kernel -> model.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from . import contact, forces, kernel, kinematics, vessel
from .errors import ModelError
from .params import Inputs, Params, check_params, default_x_bend
from .solvers import explicit, implicit
from .state import State, initial_state
from .stepper import Stepper, check_step, check_valid, output_layout

SOLVERS = {"implicit": implicit.advance, "paper": explicit.advance}


@dataclass(frozen=True)
class Model:
    p: Params
    centerline: vessel.Centerline
    q0: np.ndarray      # rest angles, rad
    m: float            # link mass, kg
    I: float            # link inertia about its centre, kg m^2
    x_bend: float       # m
    K: np.ndarray       # joint stiffnesses, N m/rad (joint_stiffness)
    kinks: tuple        # (vertices, inner bisectors) of the centerline (vessel.kinks)


def build_model(p: Params) -> Model:
    check_params(p)
    x_bend = default_x_bend(p) if math.isnan(p.x_bend) else p.x_bend
    if p.geometry == "bend" and p.fillet_radius == 0:
        cl = vessel.bend(x_bend, p.alpha, p.radius_table)
    elif p.geometry in ("bend", "arc"):
        cl = vessel.arc_bend(x_bend, p.alpha, p.fillet_radius, p.radius_table)
    elif p.geometry == "polyline":
        cl = vessel.polyline(p.polyline, p.radius_table, p.fillet_radius)
    else:
        raise ModelError("vessel.geometry", p.geometry, "must be 'bend', 'arc' or 'polyline'")
    if cl.radius_R.size and np.any(cl.radius_R < p.R_c):
        raise ModelError("vessel.radius_table", float(cl.radius_R.min()), f"radius below catheter.R_c = {p.R_c!r}")
    # the straight catheter of t = 0 must lie in the vessel: its axis inside the lumen
    # (|p_i - c_i| <= R_v, i.e. delta_i <= R_c); else the first step starts from a
    # penetration of the order of the vessel's size
    phi0 = np.zeros(p.n_links)
    delta0 = contact.frame(cl, kinematics.points(0.0, phi0, p.link_length), np.append(phi0, 0.0),
                           p.R_c, p.R_v).delta
    if np.max(delta0) > p.R_c:
        i = int(np.argmax(delta0))
        name = "vessel.polyline" if p.geometry == "polyline" else "vessel.x_bend"
        raise ModelError(name, x_bend if name == "vessel.x_bend" else "(points)",
                         f"the straight catheter at t = 0 leaves the vessel: point p_{i} (x = "
                         f"{i * p.link_length:.6g} m) is {delta0[i] + p.R_v - p.R_c:.6g} m from the "
                         f"centerline, more than vessel.R_v; move the bend distally")
    q0 = np.asarray(p.q0, float) if p.q0 else np.zeros(p.n_links)
    m, I = kinematics.link_mass(p.R_c, p.link_length, p.density)
    return Model(p, cl, q0, m, I, x_bend, joint_stiffness(p), vessel.kinks(cl))


def joint_stiffness(p: Params) -> np.ndarray:
    """Stiffness of joints 1..n (N m/rad): catheter.K_c each where catheter.EI = 0 (the
    paper's chain), else the Euler-Bernoulli beam of bending stiffness EI, lumped.

    The beam's bending energy is the integral of EI kappa^2 / 2 over its length. The chain
    concentrates the curvature at its joints: joint k (at p_{k-1}) turns by q_k, the
    curvature integrated over the joint's dual cell (the points nearer to it than to any
    other joint). An interior joint's cell runs from the middle of link k-1 to the middle
    of link k, length l: kappa = q_k / l there, energy EI q_k^2 / (2 l), so K_k = EI / l.
    Joint 1 is the clamp at the base: its cell is only the half link [0, l/2] (nothing lies
    proximal of the base), kappa = 2 q_1 / l, energy EI q_1^2 / l, so K_1 = 2 EI / l. The
    distal half of link n has no joint: the free end carries no moment, as the beam's.
    Check (tests/test_physics_beam.py): a small tip load P on the cantilever of length
    L = n l gives joint moments P (L - s_k), s_k = (k - 1) l, and the tip deflection
    sum_k P (L - s_k)^2 / K_k = P l^3 / EI (n^2/2 + (n - 1) n (2n - 1)/6)
    = (P L^3 / 3 EI)(1 + 1/(2 n^2)): second order in n, against (n + 1)(2n + 1)/(2 n^2),
    first order, for K_c = EI / l at every joint including the base.
    """
    n, l = p.n_links, p.link_length
    if p.EI == 0:
        return np.full(n, float(p.K_c))
    K = np.full(n, p.EI / l)
    K[0] = 2 * p.EI / l
    return K


class Reference(Stepper):
    """The numpy reference as a stepper (stepper.py): the live state is a State, each
    step makes a new one through SOLVERS; the outputs are model.outputs, laid out flat."""

    def __init__(self, model: Model):
        super().__init__(model.p.n_links)
        self.model = model
        self._layout = output_layout(self.n)
        self._s = initial_state(model)
        self.set_inputs(Inputs())

    def _put_inputs(self, u):
        pass    # read from self.inputs by step

    def load(self, s: State) -> None:
        if s is not self._s:
            self._s = s
            self._fresh = False

    def state(self) -> State:
        return self._s     # immutable: a State is never changed, so it is its own copy

    def step(self, dt: float) -> None:
        """One step of dt (s); SolverError (ValidityError: stepper.check_valid) with the
        state unchanged."""
        m = self.model
        s = SOLVERS[m.p.solver](m, self._s, self.inputs, check_step(dt))
        d, depth = _outputs(m, s, self.inputs)
        check_valid(m.p, self.inputs, self._s.t, s, d["contact.f_n"], depth)
        self._s = s
        self._put(d)

    def update_outputs(self) -> None:
        self._put(outputs(self.model, self._s, self.inputs))

    def _put(self, d: dict) -> None:
        o = self.out
        for name, i, size in self._layout:
            if size is None:
                o[i] = d[name]
            else:
                o[i:i + size] = d[name]
        self._fresh = True


def stepper_for(model: Model) -> Stepper:
    """A new stepper for `model` (stepper.py: state, inputs and outputs in place): the
    compiled kernel's (kernel.compiled_for: numba, and parameters it implements), else the
    numpy reference's; the choice is logged once per model (logger catheter_physics.kernel)."""
    return kernel.compiled_for(model) or Reference(model)


_steppers = {}   # id(model) -> (weakref to the model, its stepper): step's, one per model


def step(model: Model, state: State, u: Inputs, dt: float):
    """Advance by the communication step dt (s) with inputs u held; returns (state, out).
    Built on the model's stepper (made at its first step): stepping on from the state it
    returned loads nothing; not for one model stepped from two threads at once."""
    key = id(model)
    entry = _steppers.get(key)
    if entry is None or entry[0]() is not model:
        entry = (weakref.ref(model, lambda _, key=key, d=_steppers: d.pop(key, None)), stepper_for(model))
        _steppers[key] = entry
    st = entry[1]
    new = st.advance(state, u, dt)
    return new, st.outputs(new, u)


def outputs(model: Model, s: State, u: Inputs) -> dict:
    """The FMU's outputs (docs/model.md §7) for state s; friction and F_x are those of its last step."""
    return _outputs(model, s, u)[0]


def _outputs(model: Model, s: State, u: Inputs):
    """(outputs, the penetration per contact: at each link end, or each link's deepest
    node for the line model, m)."""
    phi = kinematics.link_angles(s.q)
    pts, fr, f, _ = forces.wall(model, u, s.x_b, phi)
    depth = fr.delta
    if model.p.contact_model == 2:   # per link: the resultant of its nodes
        _, fr_nodes, fw, _, _, _ = forces.line_nodes(model, u, s.x_b, phi)
        f, depth = fw.sum(axis=1), fr_nodes.delta.reshape(phi.size, -1).max(axis=1)
        active = f > 0
    else:
        active = fr.delta > 0
    max_delta = depth.max()
    g = np.where(active, s.g, 0.0)
    return {
        "time": s.t,
        "tip.x": float(pts[-1, 0]), "tip.y": float(pts[-1, 1]), "tip.angle": float(phi[-1]),
        "proximal.x": s.x_b, "proximal.F_x": s.F_x,
        "contact.F_n": float(f.sum()), "contact.F_t": float(np.abs(g).sum()),
        "contact.count": int(active.sum()),
        "contact.max_penetration": float(max(max_delta, 0.0)),
        "contact.jammed": int(s.jammed),
        "joint.q": s.q.copy(), "contact.f_n": f, "contact.f_t": g,
        "vessel.beyond_end": int(np.sum((fr.s < model.centerline.s_lo) | (fr.s > model.centerline.s_hi))),
    }, depth
