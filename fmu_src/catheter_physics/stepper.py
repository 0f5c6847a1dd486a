"""A model's step in place: the live state, the inputs and the outputs in buffers that
live as long as the stepper, for callers that step one model many times (the FMU).

    st = stepper_for(m)              # model.py: the compiled kernel's, or the numpy reference's
    st.set_inputs(Inputs(...))       # checked (ModelError); kept until the next call
    st.load(initial_state(m))
    st.step(1e-3)                    # in place; raises with the state unchanged
    st.out                           # the outputs of the live state, flat (OUTPUTS)
    saved = st.state()               # a State owning copies, only when asked

The flat outputs are model.outputs' values in one float array, laid out by
output_layout(n): the scalars of OUTPUT_SCALARS, then the arrays of OUTPUT_ARRAYS (n
each). Integer outputs (INTEGER_OUTPUTS) are whole numbers there.

Both steppers refuse a step whose result the model cannot represent (check_valid,
docs/model.md §4.6): a ValidityError naming the cause (invalid_step), the state as it was.

`advance(s, u, dt) -> State` and `outputs(s, u) -> dict` give the same step State in,
State out (model.step is built on them); a State this stepper returned is recognised, so
stepping on from it loads nothing. The compiled stepper also gives its step as a C
function (kernel/compiled.py: Compiled.native, native_done).
"""
from __future__ import annotations

import math

import numpy as np

from . import contact
from .errors import ModelError, ValidityError
from .params import Inputs, Params, check_inputs
from .state import State

OUTPUT_SCALARS = ("time", "tip.x", "tip.y", "tip.angle", "proximal.x", "proximal.F_x",
                  "contact.F_n", "contact.F_t", "contact.count", "contact.max_penetration",
                  "contact.jammed", "vessel.beyond_end")
OUTPUT_ARRAYS = ("joint.q", "contact.f_n", "contact.f_t")
INTEGER_OUTPUTS = frozenset({"contact.count", "contact.jammed", "vessel.beyond_end"})
# a State's values in the order the validity check reads them (the kernel's st layout)
STATE_SCALARS = ("t", "x_b", "v_b", "F_x", "jammed")
STATE_ARRAYS = ("q", "qd", "mode", "u_t", "lam", "g")
# why a step's result is refused (invalid_step): a non-finite state value, a non-finite
# normal force, a penetration beyond contact.PENETRATION_MAX
INVALID_STATE, INVALID_FORCE, INVALID_DEPTH = 1, 2, 3


def output_layout(n: int) -> list:
    """[(name, offset, size)] of the flat outputs for n links; size None for a scalar."""
    k = len(OUTPUT_SCALARS)
    return ([(name, i, None) for i, name in enumerate(OUTPUT_SCALARS)]
            + [(name, k + j * n, n) for j, name in enumerate(OUTPUT_ARRAYS)])


def check_step(dt) -> float:
    if not (isinstance(dt, (float, int, np.floating)) and 0.0 < dt < math.inf):
        raise ModelError("step size", dt, "must be a finite number > 0")
    return float(dt)


def check_valid(p: Params, u: Inputs, t0: float, s: State, f, depth) -> None:
    """ValidityError (invalid_step) if the step from t0 (s) under u ended in s, with
    normal forces f (N) and penetrations depth (m) per contact (link end, or link for the
    line model), outside what the model represents; the first cause in the kernel's
    order."""
    flat = np.concatenate([np.atleast_1d(np.asarray(getattr(s, k), float)) for k in STATE_SCALARS + STATE_ARRAYS])
    bad = np.flatnonzero(~np.isfinite(flat))
    if bad.size:
        raise invalid_step(INVALID_STATE, int(bad[0]), float(flat[bad[0]]), p, t0)
    for i in range(len(f)):
        if not (math.isfinite(f[i]) and math.isfinite(depth[i])):
            raise invalid_step(INVALID_FORCE, i, float(f[i]) if not math.isfinite(f[i]) else float(depth[i]), p, t0)
        if contact.too_deep(depth[i], p.R_c, u.K_v):
            raise invalid_step(INVALID_DEPTH, i, float(depth[i]), p, t0)


def invalid_step(cause: int, index: int, value: float, p: Params, t0: float) -> ValidityError:
    """The error of a step from t0 (s) whose result the model cannot represent: cause
    (INVALID_*), index (of the State's value in STATE_SCALARS + STATE_ARRAYS order, or of
    the contact, from 0) and the offending value; it names the variable to change."""
    where = f"the step from t = {t0:.6g} s"
    if cause == INVALID_STATE:
        k = len(STATE_SCALARS)
        name = STATE_SCALARS[index] if index < k else f"{STATE_ARRAYS[(index - k) // p.n_links]}[{(index - k) % p.n_links + 1}]"
        return ValidityError(f"{where} gave a non-finite state value {name} = {float(value)!r}: lower v_proximal "
                             f"or vessel.K_v, or take shorter steps")
    if cause == INVALID_FORCE:
        return ValidityError(f"{where} gave a non-finite normal force or penetration ({float(value)!r}) at contact "
                             f"{index + 1} (contact.f_n[{index + 1}]): lower vessel.K_v or v_proximal")
    # next to the base: the base moves along x only, so past the bend it leaves the axis
    base = (" (contact 1 is next to the base, which moves along x only: end the insertion before "
            "proximal.x passes the bend at vessel.x_bend)") if index == 0 else ""
    if p.solver == "paper":   # the explicit scheme going unstable grows the penetration first
        base += (f"; with the explicit scheme, Params.paper_substep = {p.paper_substep:g} s above its "
                 f"stability limit (about 1e-6 s) does this too")
    return ValidityError(
        f"{where} refused: penetration {value * 1e3:.3g} mm at contact {index + 1} (contact.f_n[{index + 1}]) "
        f"exceeds {contact.PENETRATION_MAX:.0%} of catheter.R_c = {p.R_c * 1e3:.3g} mm, beyond what the "
        f"contact law describes: lower v_proximal or raise vessel.K_v{base}")


class Stepper:
    """What both steppers share: the flat outputs, the inputs, the State-in, State-out
    calls. A subclass implements _put_inputs, load, step, state and update_outputs."""

    def __init__(self, n: int):
        self.n = n
        self.out = np.zeros(len(OUTPUT_SCALARS) + len(OUTPUT_ARRAYS) * n)
        self.inputs = None     # the Inputs in force (set_inputs)
        self._fresh = False    # out holds the outputs of the live state under self.inputs

    def set_inputs(self, u: Inputs) -> None:
        """Inputs from the next step on; ModelError (nothing changed) if out of range."""
        if u is self.inputs:    # Inputs are immutable: the same object, the same values
            return
        check_inputs(u)
        self._put_inputs(u)
        self.inputs = u
        self._fresh = False

    def outputs_dict(self) -> dict:
        """The flat outputs as model.outputs returns them (arrays as copies)."""
        o, d = self.out, {}
        for name, i, size in output_layout(self.n):
            if size is None:
                d[name] = int(o[i]) if name in INTEGER_OUTPUTS else float(o[i])
            else:
                d[name] = o[i:i + size].copy()
        return d

    def advance(self, s: State, u: Inputs, dt: float) -> State:
        """The state after one step of dt (s) from s under u (a new State)."""
        check_step(dt)     # before the inputs' check, as the reference's step
        self.set_inputs(u)
        self.load(s)
        self.step(dt)
        return self.state()

    def outputs(self, s: State, u: Inputs) -> dict:
        """model.outputs(model, s, u); after advance, of its result without recomputing."""
        self.set_inputs(u)
        self.load(s)
        if not self._fresh:
            self.update_outputs()
        return self.outputs_dict()
