"""The State a step advances (docs/model.md §7: the FMU state), the initial state, and its byte codec.

Plain arrays, immutable: a solver returns a new State, so a saved state is never changed.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, fields, replace

import numpy as np


@dataclass(frozen=True)
class State:
    """Everything that affects the future."""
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


def initial_state(model) -> State:
    """docs/model.md §2: straight along +x, base at the origin, at rest (model: a model.Model)."""
    n = model.p.n_links
    z = np.zeros(n)
    return State(0.0, 0.0, 0.0, z.copy(), z.copy(), np.zeros(n, np.int8), z.copy(), z.copy(), z.copy(), 0.0, 0)


def with_state(s: State, **kw) -> State:
    return replace(s, **kw)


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
