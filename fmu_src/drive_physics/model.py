"""The drive's step: an exact integrator for the piecewise-linear drive (params.py).

Between mode switches the closed loop is linear with inputs held over the communication
step (reference r, load F_load), so each piece is advanced exactly with the matrix
exponential of the augmented system. The modes are the friction state of the stage
(sliding forward +1 / backward -1 / stuck 0) and the controller state (linear 0 /
saturated at +-U_max). A piece whose end state implies another mode is bisected (dyadic
halves, down to max_substep / 2**LEVELS) to the switching time, where the mode changes:

- sliding -> v crosses 0: v := 0; stuck if |K i - F_load| <= F_s, else sliding the other way;
- stuck -> breakaway when |K i - F_load| > F_s, in the direction of K i - F_load;
- controller: saturated while |Kp (r - v) + Ki z| > U_max (z frozen: anti-windup).

State vector s = [i, v, x, z, q] (current, speed, position, PI integral, charge over the
step; the charge gives the exact step-mean motor force K dq/dt).

    drive = build(Params(...))
    state = initial_state(drive)
    state, out = step(drive, state, v_command, F_load, dt)
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields

import numpy as np
from scipy.linalg import expm

from .design import resolve
from .params import DriveError, Params, check_inputs, check_params

LEVELS = 30          # bisection depth: switching times to max_substep * 2**-30 (~1e-13 s)
MAX_EVENTS = 20000   # mode switches per communication step before refusing (chattering)
_I, _V, _X, _Z, _Q = range(5)


@dataclass(frozen=True)
class State:
    """Everything that affects the future, plus what the outputs report of the last step."""
    t: float
    i: float             # motor current, A
    v: float             # stage speed, m/s
    x: float             # stage position, m
    z: float             # PI integral of the speed error, m
    f: int               # friction mode: +1/-1 sliding forward/backward, 0 stuck
    r: float             # reference (clamped command) of the last step, m/s
    F_load: float        # load of the last step, N
    F_motor_mean: float  # step means of the last step, N
    F_friction_mean: float
    events: int          # mode switches in the last step


class Drive:
    """Parameters with resolved gains and the cache of the exact one-piece maps."""

    def __init__(self, p: Params):
        check_params(p)
        p = resolve(p)
        check_params(p)
        self.p = p
        self.K, self.M = p.K, p.M
        self._maps: dict = {}

    # ---- linear pieces ---------------------------------------------------------------
    def matrices(self, f: int, su: int):
        """(A, B) of ds/dt = A s + B w, w = [r, F_load, 1], in mode (f, su)."""
        p, K, M = self.p, self.K, self.M
        A = np.zeros((5, 5))
        B = np.zeros((5, 3))
        if su == 0:   # u = Kp (r - v) + Ki z
            A[_I, _V] += -p.Kp / p.L
            A[_I, _Z] += p.Ki / p.L
            B[_I, 0] = p.Kp / p.L
            A[_Z, _V] = -1.0
            B[_Z, 0] = 1.0
        else:         # u = su U_max, z frozen
            B[_I, 2] = su * p.U_max / p.L
        A[_I, _I] += -p.R / p.L
        A[_I, _V] += -K / p.L
        if f != 0:
            A[_V, _I] = K / M
            A[_V, _V] = -p.b / M
            B[_V, 1] = -1.0 / M
            B[_V, 2] = -f * p.F_c / M
            A[_X, _V] = 1.0
        A[_Q, _I] = 1.0
        return A, B

    def piece(self, f: int, su: int, h_sub: float, level: int):
        """(Phi, Gamma) of an exact piece of length h_sub / 2**level in mode (f, su)."""
        key = (f, su, h_sub, level)
        m = self._maps.get(key)
        if m is None:
            if len(self._maps) > 4096:
                self._maps.clear()
            A, B = self.matrices(f, su)
            aug = np.zeros((8, 8))
            aug[:5, :5] = A
            aug[:5, 5:] = B
            E = expm(aug * (h_sub / 2 ** level))
            m = self._maps[key] = (E[:5, :5].copy(), E[:5, 5:].copy())
        return m

    # ---- modes ------------------------------------------------------------------------
    def voltage_raw(self, s, r):
        return self.p.Kp * (r - s[_V]) + self.p.Ki * s[_Z]

    def sat_mode(self, s, r) -> int:
        u = self.voltage_raw(s, r)
        return 0 if abs(u) <= self.p.U_max else (1 if u > 0 else -1)

    def stick_mode(self, s, F_load) -> int:
        F_net = self.K * s[_I] - F_load
        return 0 if abs(F_net) <= self.p.F_s else (1 if F_net > 0 else -1)

    def implied(self, s, m, w):
        """The mode the state s implies when it was reached in mode m."""
        f, _ = m
        if f == 0:
            f1 = self.stick_mode(s, w[1])
        else:
            f1 = f if f * s[_V] > 0 else -f
        return f1, self.sat_mode(s, w[0])

    def switch(self, s, m, w):
        """Mode after a switch located at s (reached in mode m); projects v onto 0 when
        the stage stops."""
        f, _ = m
        if f != 0 and f * s[_V] <= 0:
            s = s.copy()
            s[_V] = 0.0
            f1 = self.stick_mode(s, w[1])
        elif f == 0:
            f1 = self.stick_mode(s, w[1])
        else:
            f1 = f
        return s, (f1, self.sat_mode(s, w[0]))

    def start_mode(self, s, f_prev, w):
        f = self.stick_mode(s, w[1]) if (f_prev == 0 or s[_V] == 0.0) else (1 if s[_V] > 0 else -1)
        return f, self.sat_mode(s, w[0])

    # ---- advance ----------------------------------------------------------------------
    def friction_impulse(self, f, s0, s1, tau, F_load):
        if f != 0:
            return self.p.b * (s1[_X] - s0[_X]) + f * self.p.F_c * tau
        return self.K * (s1[_Q] - s0[_Q]) - F_load * tau   # static reaction while stuck

    def advance(self, s, m, w, h_sub, level, acc):
        """Advance s by h_sub / 2**level from mode m; acc = [friction impulse, events]."""
        Phi, Gam = self.piece(m[0], m[1], h_sub, level)
        s1 = Phi @ s + Gam @ w
        m1 = self.implied(s1, m, w)
        tau = h_sub / 2 ** level
        if m1 == m:
            acc[0] += self.friction_impulse(m[0], s, s1, tau, w[1])
            return s1, m
        if level >= LEVELS:
            acc[0] += self.friction_impulse(m[0], s, s1, tau, w[1])
            acc[1] += 1
            if acc[1] > MAX_EVENTS:
                raise DriveError("stage.F_s", self.p.F_s, f"more than {MAX_EVENTS} friction/"
                                 "saturation mode switches in one step (chattering)")
            return self.switch(s1, m, w)
        s_mid, m_mid = self.advance(s, m, w, h_sub, level + 1, acc)
        return self.advance(s_mid, m_mid, w, h_sub, level + 1, acc)


def build(p: Params) -> Drive:
    return Drive(p)


def initial_state(drive: Drive, v_command: float = 0.0, F_load: float = 0.0,
                  t0: float = 0.0) -> State:
    """At rest at x = 0, no current, integrator empty."""
    r = _clamp(drive.p, v_command)
    return State(float(t0), 0.0, 0.0, 0.0, 0.0, 0, r, float(F_load), 0.0, 0.0, 0)


def _clamp(p: Params, v_command: float) -> float:
    return max(-p.v_max, min(p.v_max, float(v_command)))


def step(drive: Drive, state: State, v_command: float, F_load: float, dt: float):
    """Advance by dt (s) with v_command (m/s) and F_load (N) held; returns (state, out).
    The state is not changed if it raises."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise DriveError("step size", dt, "must be a finite number > 0")
    check_inputs(v_command, F_load)
    p = drive.p
    r = _clamp(p, v_command)
    w = np.array([r, float(F_load), 1.0])
    s = np.array([state.i, state.v, state.x, state.z, 0.0])
    m = drive.start_mode(s, state.f, w)
    n = max(1, math.ceil(dt / p.max_substep - 1e-9))
    h_sub = dt / n
    acc = [0.0, 0]
    for _ in range(n):
        s, m = drive.advance(s, m, w, h_sub, 0, acc)
    new = State(state.t + dt, float(s[_I]), float(s[_V]), float(s[_X]), float(s[_Z]),
                int(m[0]), r, float(F_load), drive.K * float(s[_Q]) / dt, acc[0] / dt,
                int(acc[1]))
    out = outputs(drive, new)
    for name, x in out.items():   # never a non-finite result: refused, the state kept
        if not math.isfinite(x):
            raise DriveError(name, x, f"not finite after a step of {dt!r} s (v_command = "
                             f"{v_command!r}, F_load = {F_load!r}): the step is refused")
    return new, out


def outputs(drive: Drive, s: State) -> dict:
    """The FMU's outputs for state s (of its last step's inputs)."""
    p, K = drive.p, drive.K
    u_raw = p.Kp * (s.r - s.v) + p.Ki * s.z
    u = max(-p.U_max, min(p.U_max, u_raw))
    if s.f != 0:
        F_fric = p.b * s.v + s.f * p.F_c
    else:
        F_fric = K * s.i - s.F_load
    return {
        "time": s.t,
        "v_stage": s.v, "x_stage": s.x, "v_reference": s.r,
        "motor.i": s.i, "motor.u": u, "motor.w": s.v / p.ratio,
        "F_motor": K * s.i, "F_friction": F_fric,
        "stage.stuck": int(s.f == 0),
        "controller.integral": s.z,
        "mean.F_motor": s.F_motor_mean, "mean.F_friction": s.F_friction_mean,
        "mean.F_load": s.F_load,
        "solver.events": s.events,
    }


_FMT = "<" + "".join("q" if f.type in ("int", int) else "d" for f in fields(State))


def state_to_bytes(s: State) -> bytes:
    return struct.pack(_FMT, *(getattr(s, f.name) for f in fields(State)))


def state_from_bytes(b: bytes) -> State:
    return State(*struct.unpack(_FMT, bytes(b)))
