"""Commanded insertion-speed profile: piecewise-linear in time (the InsertionProfile FMU).

Breakpoints (t_k, v_k), k = 1..N, with t non-decreasing; linear between breakpoints,
v_1 before t_1, v_N after t_N. A repeated time is a jump: at t == t_k == t_k+1 the value
is the later one (right-continuous), so a stop can be a step of the command.
"""
from __future__ import annotations

import math
from bisect import bisect_right

from .params import RANGES, DriveError

N_POINTS = 8
# what a breakpoint may be (inclusive; check enforces, the FMU declares): times within
# +-1e9 s (about 32 years), speeds those CatheterDrive's v_command accepts
T_RANGE = (-1e9, 1e9)      # s
V_RANGE = RANGES["v_command"]   # m/s

# The cosim scenario (issue 7): ramp to 1 mm/s, hold, stop (a command step), standstill,
# ramp to -1 mm/s (retraction), hold, stop.
SCENARIO = (
    (0.0, 0.0), (0.1, 1e-3), (0.4, 1e-3), (0.4, 0.0),
    (0.6, 0.0), (0.7, -1e-3), (1.0, -1e-3), (1.0, 0.0),
)


def check(points) -> None:
    if not points:
        raise DriveError("profile.t", (), "needs at least one breakpoint")
    prev = -math.inf
    for k, (t, v) in enumerate(points, start=1):
        for name, x, (lo, hi) in ((f"profile.t[{k}]", t, T_RANGE), (f"profile.v[{k}]", v, V_RANGE)):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise DriveError(name, x, "must be a finite number")
            if not lo <= x <= hi:
                raise DriveError(name, x, f"must be in [{lo!r}, {hi!r}]")
        if t < prev:
            raise DriveError(f"profile.t[{k}]", t, f"must be >= profile.t[{k - 1}] = {prev!r}")
        prev = t


TIME_TOL = 1e-9  # s: a time this close to a breakpoint is at it (float sums of steps)


def value(points, t: float) -> float:
    """The profile at time t (module docstring). Communication points are sums of step
    sizes in floating point (400 x 1e-3 != 0.4): t within TIME_TOL of a breakpoint counts
    as at it, so a jump lands on the communication point that was meant."""
    ts = [p[0] for p in points]
    k = bisect_right(ts, t + TIME_TOL)  # points[:k] have t_j <= t (within TIME_TOL)
    if k == 0:
        return float(points[0][1])
    if k == len(points):
        return float(points[-1][1])
    (t0, v0), (t1, v1) = points[k - 1], points[k]
    return float(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
