"""Data reduction of co-simulation runs ({"time": [...], "<component>.<variable>": [...]}):
engine differences, the drive's force balance, the scenario's key numbers, the
communication-step study, and the summary table and CSVs that the `cosim` command writes."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from . import ssp
from ..plotstyle import format_si

def arrays(res: dict) -> dict:
    return {k: np.asarray(v, float) for k, v in res.items() if isinstance(v, list)}


def drive_constants(values: dict | None = None) -> dict:
    """Stage inertia M and force constant K from the drive's parameter set (computed here
    from the parameter values, not by drive_physics)."""
    d = values or ssp.ssv_values(ssp.COSIM / "drive.ssv")
    ratio = d["drive.ratio"]
    return {"M": d["stage.mass"] + d["motor.J"] / ratio ** 2, "K": d["motor.k_t"] / ratio,
            "b": d["stage.b"], "F_c": d["stage.F_c"], "F_s": d["stage.F_s"]}


def engine_difference(a: dict, b: dict) -> dict:
    """Largest differences between two runs on the same grid: tip position (m), proximal
    force (N), stage speed (m/s), motor force (N)."""
    A, B = arrays(a), arrays(b)
    if A["time"].shape != B["time"].shape or np.max(np.abs(A["time"] - B["time"])) > 1e-9:
        raise ValueError("runs are not on the same time grid")
    tip = np.hypot(A["catheter.tip.x"] - B["catheter.tip.x"],
                   A["catheter.tip.y"] - B["catheter.tip.y"])
    dF = np.abs(A["catheter.proximal.F_x"] - B["catheter.proximal.F_x"])
    return {"tip_m": float(tip.max()),
            "F_x_N": float(dF.max()), "F_x_at_s": float(A["time"][np.argmax(dF)]),
            "v_stage_m_s": float(np.abs(A["drive.v_stage"] - B["drive.v_stage"]).max()),
            "F_motor_N": float(np.abs(A["drive.F_motor"] - B["drive.F_motor"]).max())}


def force_balance(res: dict, dt: float, consts: dict | None = None) -> dict:
    """The drive's force balance over each communication step k (t_k-1 -> t_k):

        M (v_k - v_k-1)/dt = mean F_motor - mean F_friction - F_load,

    with F_load = the catheter's proximal.F_x at t_k-1 (what the master passed on; 0 at
    the start), M from the parameter values; on steps that slide in one direction the
    mean friction is checked against b (x_k - x_k-1)/dt + sign(v) F_c. Also: in the hold
    phase (0.2-0.4 s, speed held) F_motor = friction + catheter load: on average exactly
    (the mean inertia force is M dv/T), instantaneously up to the inertia force of the
    speed ripple that the load's steps cause."""
    c = consts or drive_constants()
    R = arrays(res)
    t = R["time"]
    v = np.concatenate([[0.0], R["drive.v_stage"]])
    x = np.concatenate([[0.0], R["drive.x_stage"]])
    Fx = R["catheter.proximal.F_x"]
    F_load = np.concatenate([[0.0], Fx[:-1]])
    inertia = c["M"] * np.diff(v) / dt
    motor, fric = R["drive.mean.F_motor"], R["drive.mean.F_friction"]
    resid = motor - fric - F_load - inertia
    stuck = np.concatenate([[1.0], R["drive.stage.stuck"]])
    slide = (stuck[:-1] == 0) & (stuck[1:] == 0) & (np.sign(v[:-1]) == np.sign(v[1:])) \
        & (v[1:] != 0)
    law = c["b"] * np.diff(x) / dt + np.sign(v[1:]) * c["F_c"]
    hold = (t > 0.2 + 1e-9) & (t <= 0.4 + 1e-9)
    Fm, vs = R["drive.F_motor"], R["drive.v_stage"]
    hold_dev = Fm[hold] - (c["b"] * vs[hold] + c["F_c"]) - F_load[hold]
    scale = max(np.abs(inertia).max(), np.abs(motor).max())
    return {"max_residual_N": float(np.abs(resid).max()),
            "force_scale_N": float(scale),
            "max_load_transfer_N": float(np.abs(R["drive.mean.F_load"] - F_load).max()),
            "sliding_steps": int(slide.sum()),
            "max_friction_law_dev_N": float(np.abs(fric[slide] - law[slide]).max())
            if slide.any() else float("nan"),
            "stuck_steps": int((stuck[1:] == 1).sum()),
            "max_stuck_friction_N": float(np.abs(fric[stuck[1:] == 1]).max())
            if (stuck[1:] == 1).any() else 0.0,
            **(_hold(hold_dev, inertia[hold], F_load[hold], Fm[hold]))}


def _hold(dev, inertia, load, motor) -> dict:
    """Statistics of the hold phase (nan for a run that ends before it)."""
    if dev.size == 0:
        return dict.fromkeys(("hold_max_dev_N", "hold_mean_dev_N", "hold_mean_inertia_N",
                              "hold_mean_load_N", "hold_mean_motor_N"), float("nan"))
    return {"hold_max_dev_N": float(np.abs(dev).max()), "hold_mean_dev_N": float(dev.mean()),
            "hold_mean_inertia_N": float(inertia.mean()), "hold_mean_load_N": float(load.mean()),
            "hold_mean_motor_N": float(motor.mean())}


def scenario_numbers(res: dict) -> dict:
    """Key numbers of a scenario run (phases of drive_physics.profile.SCENARIO)."""
    R = arrays(res)
    t, F = R["time"], R["catheter.proximal.F_x"]

    def at(tq):
        return int(np.argmin(np.abs(t - tq)))

    e = 1e-9  # communication times are float sums of steps
    ins = t <= 0.4 + e
    stand = (t > 0.45 + e) & (t <= 0.6 + e)
    retr = t > 0.7 + e
    hold = (t > 0.2 + e) & (t <= 0.4 + e)
    return {"F_x_max_insertion_N": float(F[ins].max()),
            "F_x_at_0.4_N": float(F[at(0.4)]),
            "F_x_standstill_N": float(F[stand].mean()),
            "F_x_retraction_min_N": float(F[retr].min()),
            "F_x_retraction_mean_N": float(F[retr].mean()),
            "F_motor_hold_N": float(R["drive.F_motor"][hold].mean()),
            "i_hold_A": float(R["drive.motor.i"][hold].mean()),
            "tip_at_0.4_m": [float(R["catheter.tip.x"][at(0.4)]),
                             float(R["catheter.tip.y"][at(0.4)])],
            "tip_y_max_m": float(R["catheter.tip.y"].max()),
            "tip_end_m": [float(R["catheter.tip.x"][-1]), float(R["catheter.tip.y"][-1])],
            "stage_x_max_m": float(R["drive.x_stage"].max()),
            "stage_x_end_m": float(R["drive.x_stage"][-1])}


def path_distance(a: dict, b: dict) -> float:
    """Largest distance between the tip positions of two runs at the same times, m."""
    A, B = arrays(a), arrays(b)
    return float(np.hypot(A["catheter.tip.x"] - B["catheter.tip.x"],
                          A["catheter.tip.y"] - B["catheter.tip.y"]).max())


PHASES = {"insertion": (0.05, 0.4), "standstill": (0.45, 0.6), "retraction": (0.65, 1.0)}


def step_study(runs: dict) -> list:
    """Errors of each run {dt: result} against the one with the smallest dt, on the grid
    of the largest dt:
    - tip (m): max over the grid and at the end;
    - proximal force (N), max over the grid (includes the one-step delay of the force
      reversal after 0.6 s) and max within each phase of PHASES (transitions excluded);
    - the delay of the force reversal (first F_x < 0 after 0.6 s), s;
    - stage position after the stop (t = 0.45 s): the command is sampled at the
      communication points (a left Riemann sum of the ramp);
    - base drift: max |catheter.proximal.x - drive.x_stage| (the catheter integrates the
      stage speed held over each step; no position is exchanged);
    - total variation of F_x on the grid over that of the reference (> 1: ringing)."""
    ref_dt = min(runs)
    grid_dt = max(runs)
    ref = arrays(runs[ref_dt])
    n = int(round(ref["time"][-1] / grid_dt))
    tq = grid_dt * np.arange(1, n + 1)
    keys = ("catheter.tip.x", "catheter.tip.y", "catheter.proximal.F_x", "drive.v_stage",
            "drive.x_stage")

    def sample(R, dt, times):
        idx = np.rint(np.asarray(times) / dt).astype(int) - 1
        return {k: R[k][idx] for k in keys}

    def reversal(R):
        t = R["time"]
        k = np.nonzero((t > 0.6 + 1e-9) & (R["catheter.proximal.F_x"] < 0))[0]
        return float(t[k[0]]) if k.size else float("nan")

    r = sample(ref, ref_dt, tq)
    Fpk = np.abs(r["catheter.proximal.F_x"]).max()
    tv_ref = np.abs(np.diff(r["catheter.proximal.F_x"])).sum()
    rev_ref = reversal(ref)
    x45_ref = sample(ref, ref_dt, [0.45])["drive.x_stage"][0]
    rows = []
    for dt in sorted(runs):
        R = arrays(runs[dt])
        s = sample(R, dt, tq)
        tip = np.hypot(s["catheter.tip.x"] - r["catheter.tip.x"],
                       s["catheter.tip.y"] - r["catheter.tip.y"])
        dF = np.abs(s["catheter.proximal.F_x"] - r["catheter.proximal.F_x"])
        phase = {}
        for name, (a, b) in PHASES.items():
            m = (tq > a + 1e-9) & (tq <= b + 1e-9)
            phase[name] = float(dF[m].max())
        F_all = R["catheter.proximal.F_x"]
        rows.append({"dt": dt, "tip_err_m": float(tip.max()), "tip_end_err_m": float(tip[-1]),
                     "F_err_N": float(dF.max()), "F_err_rel": float(dF.max() / Fpk),
                     "F_phase_err_N": phase,
                     "F_phase_err_rel": float(max(phase.values()) / Fpk),
                     "reversal_delay_s": reversal(R) - rev_ref,
                     "x_stop_err_m": float(sample(R, dt, [0.45])["drive.x_stage"][0] - x45_ref),
                     "base_drift_m": float(np.abs(R["catheter.proximal.x"]
                                                  - R["drive.x_stage"]).max()),
                     "tv_ratio": float(np.abs(np.diff(s["catheter.proximal.F_x"])).sum() / tv_ref),
                     "v_err_m_s": float(np.abs(s["drive.v_stage"] - r["drive.v_stage"]).max()),
                     "F_peak_N": float(np.abs(F_all).max()),
                     "finite": bool(np.all(np.isfinite(F_all))),
                     "wall_s": float(runs[dt].get("wall_s", float("nan")))})
    return rows


# ---- the command's table ---------------------------------------------------------------
# (key of scenario_numbers, quantity, unit)
SCENARIO_ROWS = [("F_x_max_insertion_N", "proximal F_x, max during insertion", "N"),
                 ("F_x_at_0.4_N", "proximal F_x at the stop (t = 0.4 s)", "N"),
                 ("F_x_standstill_N", "proximal F_x in the standstill, mean", "N"),
                 ("F_x_retraction_min_N", "proximal F_x in the retraction, min", "N"),
                 ("F_x_retraction_mean_N", "proximal F_x in the retraction, mean", "N"),
                 ("F_motor_hold_N", "motor force in the hold, mean", "N"),
                 ("i_hold_A", "motor current in the hold, mean", "A"),
                 ("tip_y_max_m", "tip y, max", "m"),
                 ("stage_x_max_m", "stage travel, max", "m"),
                 ("stage_x_end_m", "stage x at the end", "m")]


def summary_table(runs: dict, dt: float, full: bool = True) -> list[dict]:
    """Rows {"quantity", "unit", <engine>: value, ..., "difference": value}: per engine the
    step count, wall time, force-balance residual and (full: the whole scenario) the
    scenario's key numbers; with two engines, |difference| of each and the largest
    differences over the run (tip, proximal force, stage speed)."""
    engines = list(runs)
    rows = []

    def add(quantity, unit, values, compare=True):
        row = {"quantity": quantity, "unit": unit, **dict(zip(engines, values))}
        if compare and len(engines) == 2:
            row["difference"] = abs(values[0] - values[1])
        rows.append(row)

    add("communication steps", "", [len(runs[e]["time"]) for e in engines], False)
    add("wall time", "s", [runs[e]["wall_s"] for e in engines], False)
    add("force balance, max residual", "N",
        [force_balance(runs[e], dt)["max_residual_N"] for e in engines])
    if full:
        nums = {e: scenario_numbers(runs[e]) for e in engines}
        for key, quantity, unit in SCENARIO_ROWS:
            add(quantity, unit, [nums[e][key] for e in engines])
    else:
        for key, quantity, unit in (("catheter.tip.x", "tip x at the end", "m"),
                                    ("catheter.tip.y", "tip y at the end", "m"),
                                    ("catheter.proximal.F_x", "proximal F_x at the end", "N")):
            add(quantity, unit, [runs[e][key][-1] for e in engines])
    if len(engines) == 2:
        d = engine_difference(runs[engines[0]], runs[engines[1]])
        for key, quantity, unit in (("tip_m", "tip position", "m"),
                                    ("F_x_N", "proximal F_x", "N"),
                                    ("v_stage_m_s", "stage speed", "m/s")):
            rows.append({"quantity": f"max over the run of |{engines[0]} - {engines[1]}|: "
                                     f"{quantity}", "unit": unit, "difference": d[key]})
    return rows


def _columns(rows) -> list[str]:
    cols = ["quantity", "unit"]
    for r in rows:
        cols += [k for k in r if k not in cols and k != "difference"]
    return cols + (["difference"] if any("difference" in r for r in rows) else [])


def format_table(rows: list[dict]) -> str:
    """The summary table as aligned text, values with SI prefixes."""
    cols = _columns(rows)
    shown = [c for c in cols if c != "unit"]

    def cell(r, c):
        if c == "quantity":
            return r[c]
        v = r.get(c)
        if v is None:
            return ""
        if isinstance(v, int) and not r["unit"]:
            return str(v)
        return format_si(float(v), r["unit"], digits=4)

    table = [shown] + [[cell(r, c) for c in shown] for r in rows]
    widths = [max(len(line[j]) for line in table) for j in range(len(shown))]
    out = ["  ".join(x.ljust(w) if j == 0 else x.rjust(w) for j, (x, w) in
                     enumerate(zip(line, widths))).rstrip() for line in table]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)


def write_csv(path, rows: list[dict]) -> Path:
    """The summary table as CSV (SI values, unit column)."""
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_columns(rows))
        w.writeheader()
        w.writerows(rows)
    return path


def write_run_csv(path, res: dict) -> Path:
    """One run as CSV: time and every recorded connector (SI)."""
    cols = ["time", *[k for k, v in res.items() if isinstance(v, list) and k != "time"]]
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(zip(*(res[c] for c in cols)))
    return path
