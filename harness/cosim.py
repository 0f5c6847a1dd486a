"""`python -m harness cosim`: CatheterVessel beside its insertion drive (issue 7).

The system (models/cosim/SystemStructure.ssd): InsertionProfile.v_command ->
CatheterDrive.v_command; CatheterDrive.v_stage -> CatheterVessel.v_proximal;
CatheterVessel.proximal.F_x -> CatheterDrive.F_load (force feedback).

    python -m harness cosim --build-ssp          # FMUs + sources -> build/CatheterCosim.ssp
    python -m harness cosim --set ET --engine both --dt 1e-3 --plot out/cosim_ET.png
    python -m harness cosim --report             # scenario TT/ET in both engines, the
                                                 # step study: docs/cosim/report.md + PNGs

Sources (committed, models/cosim/): SystemStructure.ssd (default variant, TT) and the
.ssv bindings, which `--build-ssp` (re)writes from their origins: drive.ssv from
drive_physics' defaults, profile.ssv from drive_physics.profile.SCENARIO, catheter_XX.ssv
from models/parameters/XX.ssv (Table 2) plus CATHETER_OVERRIDES. The .ssp itself holds
built FMUs (~0.8 MB each) and is not committed.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np

from harness import cosim_engines

ROOT = Path(__file__).resolve().parents[1]
COSIM = ROOT / "models" / "cosim"
PARAMETERS = ROOT / "models" / "parameters"
DOCS = ROOT / "docs" / "cosim"
SSP = ROOT / "build" / "CatheterCosim.ssp"
SETS = ("TT", "TE", "ET", "EE")
FMUS = {"CatheterVessel": [], "CatheterDrive": ["--drive"], "InsertionProfile": ["--profile"]}
T_END = 1.0
STUDY_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)

# Catheter settings of the co-simulation on top of each Table 2 set. friction.law = 2
# (coulomb): with the "ikuta" law, catheter_physics as of f078b49 broke the friction cone
# when the base came to rest (coupled TT run: sum |f_t| up to 6.8 x mu_s sum |f_n| in
# libcosim, ~300 x in fmpy). The physics now keeps the forces in the cone (report: cone
# ratio 0.50 with ikuta), but near rest its modes are decided by ~1e-15 m displacements and
# the two engines differ there by up to 0.2 mN, so the coupled scenario, which stops and
# reverses, keeps coulomb. In the sliding phases both laws agree to 1e-12 N
# (docs/cosim/report.md). The report runs ikuta too, through build_ssp(overrides={"friction.law": 1}).
CATHETER_OVERRIDES: dict = {"friction.law": 2}

_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_BINDING = 'source="resources/catheter_TT.ssv"'


def _fmu_src():
    p = str(ROOT / "fmu_src")
    if p not in sys.path:
        sys.path.insert(0, p)


# ---- sources ---------------------------------------------------------------------------
def read_ssv(path) -> list:
    """[(name, type, value, unit)] of an SSP 1.0 parameter set, in file order."""
    root = ET.parse(path).getroot()
    out = []
    for par in root.iter(f"{{{_SSV}}}Parameter"):
        for child in par:
            typ = child.tag.split("}")[1]
            raw = child.get("value")
            out.append((par.get("name"), typ, int(raw) if typ == "Integer" else float(raw),
                        child.get("unit")))
    return out


def ssv_text(name: str, rows: list, description: str = "") -> str:
    """An SSP 1.0 parameter set (prefix ssv:, as libcosim's parser needs) of rows
    [(name, type, value, unit)]."""
    ET.register_namespace("ssv", _SSV)
    ET.register_namespace("ssc", _SSC)
    attrs = {"version": "1.0", "name": name}
    if description:
        attrs["description"] = description
    root = ET.Element(f"{{{_SSV}}}ParameterSet", attrs)
    pars = ET.SubElement(root, f"{{{_SSV}}}Parameters")
    for pname, typ, value, unit in rows:
        par = ET.SubElement(pars, f"{{{_SSV}}}Parameter", {"name": pname})
        a = {"value": str(int(value)) if typ == "Integer" else repr(float(value))}
        if unit and typ == "Real":
            a["unit"] = unit
        ET.SubElement(par, f"{{{_SSV}}}{typ}", a)
    ET.indent(root)
    return ("<?xml version='1.0' encoding='UTF-8'?>\n"
            + ET.tostring(root, encoding="unicode") + "\n")


def drive_defaults() -> list:
    """[(FMI name, value, unit)] of the drive's defaults with the designed gains."""
    _fmu_src()
    import drive_physics as dp
    p = dp.resolve(dp.Params())
    return [(name, float(getattr(p, fld)), unit) for name, (fld, unit, _) in dp.FIELDS.items()]


def source_texts(overrides: dict | None = None) -> dict:
    """{file name in models/cosim and the .ssp's resources/: text} of the .ssv bindings:
    drive.ssv, profile.ssv, and catheter_XX.ssv = the Table 2 set models/parameters/XX.ssv
    with `overrides` (default CATHETER_OVERRIDES) of the catheter's settings merged in."""
    overrides = CATHETER_OVERRIDES if overrides is None else overrides
    _fmu_src()
    from drive_physics import profile
    texts = {"drive.ssv": ssv_text("drive", [(n, "Real", v, u) for n, v, u in drive_defaults()],
                                   "CatheterDrive defaults, PI gains from design_pi "
                                   "(tau_cl = 2 ms)")}
    rows = []
    for k, (t, v) in enumerate(profile.SCENARIO, start=1):
        rows.append((f"profile.t[{k}]", "Real", t, "s"))
    for k, (t, v) in enumerate(profile.SCENARIO, start=1):
        rows.append((f"profile.v[{k}]", "Real", v, "m/s"))
    texts["profile.ssv"] = ssv_text("profile", rows, "Ramp to 1 mm/s, hold, stop, "
                                    "standstill, retraction at 1 mm/s, stop")
    for s in SETS:
        base = read_ssv(PARAMETERS / f"{s}.ssv")
        names = {r[0] for r in base}
        extra = [(n, "Integer" if isinstance(v, int) else "Real", v, None)
                 for n, v in overrides.items() if n not in names]
        texts[f"catheter_{s}.ssv"] = ssv_text(
            s, base + extra, f"Table 2 set {s} (models/parameters/{s}.ssv) with the "
            f"co-simulation settings {overrides}")
    return texts


def write_sources() -> list:
    """(Re)write the generated .ssv sources in models/cosim; returns the changed files."""
    changed = []
    for name, text in source_texts().items():
        path = COSIM / name
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
            changed.append(path)
    return changed


def variant_ssd(s: str) -> str:
    """The SSD of variant s: SystemStructure.ssd with the catheter bound to set s."""
    text = (COSIM / "SystemStructure.ssd").read_text()
    if text.count(_BINDING) != 1:
        raise SystemExit(f"SystemStructure.ssd: expected one {_BINDING}")
    return text.replace(_BINDING, f'source="resources/catheter_{s}.ssv"')


def build_fmus(dest: Path) -> dict:
    """Build the three FMUs (build_fmu.py, child processes) into dest."""
    out = {}
    for name, flags in FMUS.items():
        path = dest / f"{name}.fmu"
        p = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), *flags, "--out",
                            str(path)], cwd=ROOT, capture_output=True, text=True, timeout=600)
        if p.returncode != 0 or not path.is_file():
            raise SystemExit(f"building {name} failed (rc {p.returncode})\n{p.stdout}\n{p.stderr}")
        out[name] = path
    return out


def build_ssp(out: Path = SSP, fmus: dict | None = None, overrides: dict | None = None) -> Path:
    """Write the sources, build the FMUs (unless given: {name: path}) and pack the .ssp.
    With `overrides` (catheter settings instead of CATHETER_OVERRIDES) the bindings are
    packed as generated and models/cosim is left alone."""
    if overrides is None:
        write_sources()
        texts = {n: (COSIM / n).read_text() for n in source_texts()}
    else:
        texts = source_texts(overrides)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cosim_fmus_") as tmp:
        fmus = fmus or build_fmus(Path(tmp))
        def put(z, arcname, data):  # fixed time stamps: same content, same bytes
            z.writestr(zipfile.ZipInfo(arcname, (1980, 1, 1, 0, 0, 0)), data,
                       compress_type=zipfile.ZIP_DEFLATED)

        with zipfile.ZipFile(out, "w") as z:
            put(z, "SystemStructure.ssd", (COSIM / "SystemStructure.ssd").read_text())
            for s in SETS:
                put(z, f"{s}.ssd", variant_ssd(s))
            for name, path in fmus.items():
                put(z, f"resources/{name}.fmu", Path(path).read_bytes())
            for name in sorted(texts):
                put(z, f"resources/{name}", texts[name])
    return out


# ---- results ---------------------------------------------------------------------------
def arrays(res: dict) -> dict:
    return {k: np.asarray(v, float) for k, v in res.items() if isinstance(v, list)}


def ssv_values(name: str) -> dict:
    """{parameter: value} of models/cosim/<name>.ssv."""
    return {n: v for n, _, v, _ in read_ssv(COSIM / f"{name}.ssv")}


def drive_constants(values: dict | None = None) -> dict:
    """Stage inertia M and force constant K from the drive's parameter set (computed here
    from the parameter values, not by drive_physics)."""
    d = values or ssv_values("drive")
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
            "hold_max_dev_N": float(np.abs(hold_dev).max()),
            "hold_mean_dev_N": float(hold_dev.mean()),
            "hold_mean_inertia_N": float(inertia[hold].mean()),
            "hold_mean_load_N": float(F_load[hold].mean()),
            "hold_mean_motor_N": float(Fm[hold].mean())}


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


# ---- plots -----------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_runs(runs: dict, path: Path, title: str = "") -> Path:
    """Stage speed, proximal force (the actuator's load), motor force and tip path of
    {label: result}."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    lim, low = 0.0, 0.0
    for label, res in runs.items():
        R = arrays(res)
        t = R["time"]
        line, = ax[0, 0].plot(t, 1e3 * R["drive.v_stage"], label=f"{label}: v_stage")
        ax[0, 1].plot(t, 1e3 * R["catheter.proximal.F_x"], color=line.get_color(), label=label)
        Fm = R["drive.mean.F_motor"]
        ax[1, 0].plot(t, 1e3 * Fm, color=line.get_color(), label=label)
        steady = (t > 0.2) & (t <= 0.4) | (t > 0.8)
        lim = max(lim, 1.6e3 * np.abs(Fm[steady]).max()) if steady.any() else lim
        low = min(low, 1e3 * Fm.min())
        ax[1, 1].plot(1e3 * R["catheter.tip.x"], 1e6 * R["catheter.tip.y"],
                      color=line.get_color(), label=label)
    R = arrays(next(iter(runs.values())))
    ax[0, 0].plot(R["time"], 1e3 * R["profile.v_command"], "k:", lw=1, label="v_command")
    ax[0, 0].set(xlabel="t (s)", ylabel="speed (mm/s)", title="stage speed")
    ax[0, 1].set(xlabel="t (s)", ylabel="proximal.F_x (mN)",
                 title="proximal force = load on the drive")
    ax[1, 0].set(xlabel="t (s)", ylabel="mean.F_motor (mN)",
                 title="motor force at the stage (k_t i / ratio), step mean")
    if lim > 0 and low < -lim:
        ax[1, 0].set_ylim(-lim, lim)
        ax[1, 0].text(0.02, 0.04, f"clipped: decelerating the stage at the stop takes "
                      f"down to {low:.0f} mN", transform=ax[1, 0].transAxes, fontsize=8)
    ax[1, 1].set(xlabel="tip x (mm)", ylabel="tip y (um)", title="tip path")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_study(studies: dict, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for s, rows in studies.items():
        dts = [r["dt"] * 1e3 for r in rows[1:]]
        line, = ax[0].loglog(dts, [r["tip_err_m"] * 1e6 for r in rows[1:]], "o-",
                             label=f"{s}: tip error")
        ax[0].loglog(dts, [r["base_drift_m"] * 1e6 for r in rows[1:]], "s--",
                     color=line.get_color(), label=f"{s}: base drift |x_b - x_stage|")
        ax[1].loglog(dts, [r["F_phase_err_rel"] for r in rows[1:]], "o-",
                     color=line.get_color(), label=f"{s}: within the phases")
        ax[1].loglog(dts, [r["F_err_rel"] for r in rows[1:]], "x:",
                     color=line.get_color(), label=f"{s}: all points (reversal delay)")
    ax[0].set(xlabel="communication step (ms)", ylabel="um",
              title="tip error vs the 0.1 ms run; base drift")
    ax[1].set(xlabel="communication step (ms)", ylabel="max |dF_x| / peak |F_x|",
              title="proximal force error vs the 0.1 ms run")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_drive_step(res: dict, analytic, path: Path, title: str) -> Path:
    plt = _plt()
    R = arrays(res)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(1e3 * R["time"], 1e3 * R["v_stage"], "o", ms=3, label="CatheterDrive FMU (fmpy)")
    ax.plot(1e3 * R["time"], 1e3 * analytic, "-", label="designed closed loop (analytic)")
    ax.set(xlabel="t (ms)", ylabel="v_stage (mm/s)", title=title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---- the drive alone -------------------------------------------------------------------
def drive_step_runs(drive_fmu) -> dict:
    """The drive FMU alone (fmpy, child process) against the designed closed loop:
    'rest': from rest without stage friction, step of v_command 0 -> 1 mm/s (0.2 ms steps);
    'sliding': default friction and a 5 mN load, 1 mm/s for 0.3 s, then a step to 5 mm/s.
    Returns {case: (result, analytic speeds at its times)}."""
    _fmu_src()
    import drive_physics as dp
    p = dp.resolve(dp.Params())
    out = {}
    r = cosim_engines.run_child("drive_alone", fmu=str(drive_fmu),
                                start={"stage.F_c": 0.0, "stage.F_s": 0.0},
                                steps=[(2e-4, 1e-3, 0.0)] * 100)
    out["rest"] = (r, dp.step_response(np.asarray(r["time"]), p, v0=0.0, dr=1e-3))
    pre = [(1e-3, 1e-3, 5e-3)] * 300
    r = cosim_engines.run_child("drive_alone", fmu=str(drive_fmu), start={},
                                steps=pre + [(2e-4, 5e-3, 5e-3)] * 100)
    t = np.asarray(r["time"])
    ana = np.where(t > 0.3 + 1e-12,
                   dp.step_response(np.clip(t - 0.3, 0.0, None), p, v0=1e-3, dr=4e-3), np.nan)
    out["sliding"] = (r, ana)
    return out


def extract_fmu(ssp, name: str, dest) -> Path:
    with zipfile.ZipFile(ssp) as z:
        z.extract(f"resources/{name}.fmu", dest)
    return Path(dest) / "resources" / f"{name}.fmu"


# ---- report ----------------------------------------------------------------------------
def _mm(x):
    return f"{1e3 * x:.4f}"


def _mN(x):
    return f"{1e3 * x:.3f}"


CACHE = ROOT / "out" / "cosim_cache"


def run_cached(ssp, engine, variant, dt, t_end=T_END, timeout=1800) -> dict:
    """cosim_engines.run, cached in out/cosim_cache by the .ssp's content hash."""
    import hashlib
    h = hashlib.sha256(Path(ssp).read_bytes()).hexdigest()[:16]
    path = CACHE / f"{h}_{engine}_{variant}_{dt:.1e}_{t_end:g}.json"
    if path.is_file():
        return json.loads(path.read_text())
    res = cosim_engines.run(engine, ssp, variant, dt, t_end, timeout=timeout)
    CACHE.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res))
    return res


def make_report(ssp: Path, out_dir: Path = DOCS, sets=("TT", "ET"), steps=STUDY_STEPS,
                log=print) -> dict:
    """Scenario TT/ET in both engines, force balance, the drive alone, the step study:
    writes out_dir/report.md, its PNGs and summary.json; returns the summary."""
    _fmu_src()
    import drive_physics as dp
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = {}
    for s in sets:
        for eng in ("libcosim", "fmpy"):
            log(f"scenario {s} in {eng}, dt = 1 ms")
            runs[s, eng] = run_cached(ssp, eng, s, 1e-3)
    summary = {"engines": {}, "balance": {}, "scenario": {}, "study": {}, "drive": {}}
    for s in sets:
        summary["engines"][s] = engine_difference(runs[s, "libcosim"], runs[s, "fmpy"])
        summary["engines"][s]["wall_s"] = {e: runs[s, e]["wall_s"] for e in ("libcosim", "fmpy")}
        summary["balance"][s] = force_balance(runs[s, "libcosim"], 1e-3)
        summary["scenario"][s] = scenario_numbers(runs[s, "libcosim"])
    summary["tt_et_path_distance_m"] = path_distance(runs[sets[0], "libcosim"],
                                                     runs[sets[-1], "libcosim"])
    plot_runs({s: runs[s, "libcosim"] for s in sets}, out_dir / "scenario_TT_ET.png",
              "ramp to 1 mm/s, hold, stop, standstill, retraction (libcosim, dt = 1 ms)")
    # the drive alone
    with tempfile.TemporaryDirectory(prefix="cosim_drive_") as tmp:
        fmu = extract_fmu(ssp, "CatheterDrive", tmp)
        steps_ = drive_step_runs(fmu)
        with zipfile.ZipFile(fmu) as z:
            md = z.read("modelDescription.xml").decode()
    p = dp.resolve(dp.Params())
    s1, s2 = dp.plant_poles(p)
    ps, pf = dp.closed_loop_poles(p)
    a2, a1, a0 = dp.plant(p)
    w = np.logspace(0, 6, 2000)
    jw = 1j * w
    # load -> speed with the loop closed: v/F = -(L s + R) s / (s (a2 s^2 + a1 s + a0) + K (Kp s + Ki))
    Y = np.abs(-(p.L * jw + p.R) * jw / (jw * (a2 * jw ** 2 + a1 * jw + a0)
                                        + p.K * (p.Kp * jw + p.Ki)))
    summary["drive"] = {"M_kg": p.M, "K_N_per_A": p.K, "plant_poles": [s1, s2],
                        "Kp": p.Kp, "Ki": p.Ki, "closed_loop_poles": [ps, pf],
                        "load_admittance_max": float(Y.max()),
                        "load_admittance_w": float(w[np.argmax(Y)])}
    for case, (r, ana) in steps_.items():
        v = np.asarray(r["v_stage"])
        ok = np.isfinite(ana)
        summary["drive"][f"step_{case}_max_err_m_s"] = float(np.abs(v[ok] - ana[ok]).max())
    import fmi_face
    summary["drive_variables_md"] = fmi_face.variables_markdown(md)
    r, ana = steps_["rest"]
    plot_drive_step(r, ana, out_dir / "drive_step.png",
                    "v_command step 0 -> 1 mm/s, no stage friction")
    # step study
    for s in sets:
        rs = {}
        for dt in steps:
            if abs(dt - 1e-3) < 1e-12:
                rs[dt] = runs[s, "libcosim"]
                continue
            log(f"step study {s}: dt = {dt * 1e3:g} ms")
            rs[dt] = run_cached(ssp, "libcosim", s, dt)
        summary["study"][s] = step_study(rs)
    plot_study(summary["study"], out_dir / "step_study.png")
    # the paper's friction law (ikuta) instead of coulomb, same FMUs
    summary["ikuta"] = {}
    cone = lambda R, mu: float(np.max(R["catheter.contact.F_t"][R["time"] > 0.01]
                                      / (mu * R["catheter.contact.F_n"][R["time"] > 0.01])))
    with tempfile.TemporaryDirectory(prefix="cosim_ikuta_") as tmp:
        fm = {n: extract_fmu(ssp, n, tmp) for n in FMUS}
        ik = build_ssp(Path(tmp) / "ikuta.ssp", fm, {"friction.law": 1})
        for s in sets:
            mu_s = {n: v for n, _, v, _ in read_ssv(PARAMETERS / f"{s}.ssv")}["vessel.mu_s0"]
            summary["ikuta"][s] = d = {}
            for eng in ("libcosim", "fmpy"):
                log(f"scenario {s} with the ikuta law ({eng}, dt = 1 ms)")
                r = run_cached(ik, eng, s, 1e-3)
                R, R0 = arrays(r), arrays(runs[s, eng])
                dF = np.abs(R["catheter.proximal.F_x"] - R0["catheter.proximal.F_x"])
                t = R["time"]
                d[eng] = {**engine_difference(r, runs[s, eng]),
                          "t_max_diff_s": float(t[np.argmax(dF)]),
                          "F_phase_diff_N": {n: float(dF[(t > a + 1e-9) & (t <= b + 1e-9)].max())
                                             for n, (a, b) in PHASES.items()},
                          "F_x_max_N": float(np.abs(R["catheter.proximal.F_x"]).max()),
                          "rev_min_ikuta_N": float(R["catheter.proximal.F_x"][
                              (t > 0.6 + 1e-9) & (t <= 0.65 + 1e-9)].min()),
                          "rev_min_coulomb_N": float(R0["catheter.proximal.F_x"][
                              (t > 0.6 + 1e-9) & (t <= 0.65 + 1e-9)].min()),
                          "cone_ikuta": cone(R, mu_s), "cone_coulomb": cone(R0, mu_s),
                          "wall_s": r["wall_s"]}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out_dir / "report.md").write_text(report_text(summary, sets))
    return summary


def _delay(x):
    return "–" if not math.isfinite(x) else f"{x * 1e3:.1f}"


def report_text(S: dict, sets) -> str:
    d = S["drive"]
    a, b = sets[0], sets[-1]
    A, B = S["scenario"][a], S["scenario"][b]
    L = []
    w = L.append
    w("# Co-simulation beside the insertion drive (issue 7)\n")
    w("Generated by `python -m harness cosim --report` (numbers below are measured by that "
      "run; `summary.json` holds them all).\n")
    w("## The system\n")
    w("SSP 1.0 package `build/CatheterCosim.ssp` (`python -m harness cosim --build-ssp`; "
      "sources in `models/cosim/`): three FMUs, Jacobi coupling at a fixed communication "
      "step.\n")
    w("| connection | meaning |\n|---|---|")
    w("| `profile.v_command -> drive.v_command` | commanded insertion speed (InsertionProfile FMU, breakpoints in `profile.ssv`) |")
    w("| `drive.v_stage -> catheter.v_proximal` | the stage moves the catheter's base |")
    w("| `catheter.proximal.F_x -> drive.F_load` | force feedback: the catheter's axial load on the stage |\n")
    w("Variants: `SystemStructure.ssd` (= TT), `TT.ssd`, `TE.ssd`, `ET.ssd`, `EE.ssd`, each "
      "binding the catheter to `catheter_XX.ssv` = Table 2 set XX (`models/parameters/XX.ssv`) "
      f"plus {CATHETER_OVERRIDES} (the coulomb friction law: see the friction-law section); "
      "the FMU's defaults otherwise (Table 1, 20 links, alpha = 5 deg). "
      "Scenario: command ramp 0 -> 1 mm/s in 0.1 s, hold to 0.4 s, stop (command step "
      "to 0), standstill to 0.6 s, ramp to -1 mm/s by 0.7 s (retraction), hold to 1.0 s.\n")
    w("## The drive (CatheterDrive)\n")
    w("DC motor `L di/dt = u - R i - k_t w`, lead screw `v = ratio w`, stage "
      "`M dv/dt = K i - b v - F_c sign(v) - F_load` with `K = k_t/ratio`, "
      "`M = mass + J/ratio^2`, static friction `F_s` (stuck while |K i - F_load| <= F_s), "
      "velocity PI `u = Kp (r - v) + Ki int(r - v)`, `r = clamp(v_command, +-v_max)`, "
      "`|u| <= U_max` with the integrator frozen while limited. Defaults (`drive.ssv`): "
      "R = 4 Ohm, L = 0.2 mH, k_t = 10 mN.m/A, J = 1 g.cm2, 1 mm lead (ratio = 0.159 mm/rad), "
      "mass 0.2 kg, b = 0.5 N.s/m, F_c = 50 mN, F_s = 60 mN, U_max = 12 V, v_max = 20 mm/s "
      "(1200 rpm).\n")
    w(f"- At the stage: K = {d['K_N_per_A']:.3f} N/A, M = {d['M_kg']:.4f} kg (the rotor and "
      f"screw dominate: J/ratio^2 = {d['M_kg'] - 0.2:.4f} kg).")
    w(f"- Plant poles (voltage -> speed): s1 = {d['plant_poles'][0]:.2f} 1/s (mechanical, "
      f"back-emf damped), s2 = {d['plant_poles'][1]:.1f} 1/s (electrical).")
    w(f"- Design (`drive_physics.design`): PI zero cancels s1 (Ti = -1/s1), slow closed-loop "
      f"pole at -1/tau_cl with tau_cl = 2 ms: Kp = {d['Kp']:.3f} V.s/m, Ki = {d['Ki']:.1f} V/m, "
      f"closed-loop poles {d['closed_loop_poles'][0]:.1f} and {d['closed_loop_poles'][1]:.1f} 1/s. "
      "Reference step response `v = v0 + dr [1 - (p_f e^(p_s t) - p_s e^(p_f t))/(p_f - p_s)]` "
      "(no overshoot); friction and load are rejected with the open-loop time constant "
      f"{-1e3 / d['plant_poles'][0]:.2f} ms.")
    w(f"- The FMU alone (fmpy) vs that formula: step from rest without stage friction, max "
      f"error {d['step_rest_max_err_m_s']:.2e} m/s; step 1 -> 5 mm/s while sliding with "
      f"friction and a 5 mN load, max error {d['step_sliding_max_err_m_s']:.2e} m/s "
      "(the integrator has absorbed the constant disturbances, so the reference response "
      "is the linear one). The step is exact between friction/saturation mode switches "
      "(matrix exponential), switching times located by bisection.\n")
    w("![drive step](drive_step.png)\n")
    w("## Engines\n")
    w("libcosim (libcosimpy 0.0.6, `CosimExecution.from_ssp_file` on the variant .ssd, "
      "fixed step in ns) and fmpy 0.3.32 (`fmpy.ssp.simulation.simulate_ssp`, with the "
      "variant's bindings passed as its parameter_set: it ignores ParameterBindings) run the "
      "same .ssp. Both are Jacobi masters; at dt = 1 ms over the scenario:\n")
    w("| set | max tip difference (m) | max proximal force difference (N), at t (s) | max stage speed difference (m/s) | wall libcosim / fmpy (s) |\n|---|---|---|---|---|")
    for s in sets:
        e = S["engines"][s]
        w(f"| {s} | {e['tip_m']:.2e} | {e['F_x_N']:.2e}, {e['F_x_at_s']:.3f} | {e['v_stage_m_s']:.2e} | "
          f"{e['wall_s']['libcosim']:.1f} / {e['wall_s']['fmpy']:.1f} |")
    w("\nTolerance asserted by tests/test_cosim.py (set ET): tip within 1e-9 m, proximal "
      "force within 1e-6 of its peak, stage speed within 1e-9 m/s. The engines pass the "
      "same values; they differ only in how they form the communication times (integer ns "
      "in libcosim, float sums in fmpy, ~1e-16 s). With the ikuta law they do not agree at "
      "the stop (friction-law section).\n")
    w("## Force balance (libcosim, dt = 1 ms)\n")
    w("Per communication step: `M dv/dt = mean F_motor - mean F_friction - F_load`, F_load "
      "= the catheter's proximal.F_x of the previous communication point, M from the "
      "parameter values; on sliding steps the mean friction against `b dx/dt + F_c sign(v)`.\n")
    w("| set | max residual (N) | force scale (N) | load passed on vs catheter output (N) | friction law deviation (N), sliding steps | stuck steps, max static friction (N) | hold: F_motor - (b v + F_c) - F_load, mean / max (N) | hold: mean F_motor / mean load (mN) |\n|---|---|---|---|---|---|---|---|")
    for s in sets:
        f = S["balance"][s]
        w(f"| {s} | {f['max_residual_N']:.1e} | {f['force_scale_N']:.3f} | "
          f"{f['max_load_transfer_N']:.1e} | {f['max_friction_law_dev_N']:.1e}, "
          f"{f['sliding_steps']} | {f['stuck_steps']}, {f['max_stuck_friction_N']:.4f} | "
          f"{f['hold_mean_dev_N']:.1e} / {f['hold_max_dev_N']:.1e} | {_mN(f['hold_mean_motor_N'])} / "
          f"{_mN(f['hold_mean_load_N'])} |")
    w("")
    for s in sets:
        f = S["balance"][s]
        w(f"{s}: the balance closes to {f['max_residual_N']:.1e} N on a force scale of "
          f"{f['force_scale_N']:.3f} N; in the hold the motor force equals friction + load on "
          f"average to {f['hold_mean_dev_N']:.1e} N ({100 * abs(f['hold_mean_dev_N']) / f['hold_mean_load_N']:.2f} % "
          f"of the mean load); instantaneously it deviates by up to "
          f"{f['hold_max_dev_N'] * 1e3:.3f} mN, the inertia force M dv/dt of the speed ripple "
          "that the steps of the load cause.\n")
    w(f"## Scenario: {a} vs {b}\n")
    w("![scenario](scenario_TT_ET.png)\n")
    w(f"| quantity | {a} | {b} |\n|---|---|---|")
    rows = [("proximal force, max during insertion (mN)", "F_x_max_insertion_N", _mN),
            ("proximal force at the stop, t = 0.4 s (mN)", "F_x_at_0.4_N", _mN),
            ("proximal force during standstill, mean (mN)", "F_x_standstill_N", _mN),
            ("proximal force during retraction, min (mN)", "F_x_retraction_min_N", _mN),
            ("proximal force during retraction, mean (mN)", "F_x_retraction_mean_N", _mN),
            ("motor force in the hold phase, mean (mN)", "F_motor_hold_N", _mN),
            ("motor current in the hold phase, mean (mA)", "i_hold_A", _mN),
            ("stage travel, max (mm)", "stage_x_max_m", _mm),
            ("tip lateral deflection y, max (mm)", "tip_y_max_m", _mm)]
    for label, key, fmt in rows:
        w(f"| {label} | {fmt(A[key])} | {fmt(B[key])} |")
    w(f"| tip at t = 0.4 s (mm) | ({_mm(A['tip_at_0.4_m'][0])}, {_mm(A['tip_at_0.4_m'][1])}) "
      f"| ({_mm(B['tip_at_0.4_m'][0])}, {_mm(B['tip_at_0.4_m'][1])}) |")
    w(f"| tip at t = 1.0 s (mm) | ({_mm(A['tip_end_m'][0])}, {_mm(A['tip_end_m'][1])}) "
      f"| ({_mm(B['tip_end_m'][0])}, {_mm(B['tip_end_m'][1])}) |")
    w(f"\nLargest distance between the {a} and {b} tip positions at equal times: "
      f"{S['tt_et_path_distance_m'] * 1e3:.4f} mm.\n")
    w(findings_scenario(S, a, b))
    w("## Communication-step study\n")
    w("libcosim, whole scenario, each run against the dt = 0.1 ms run, on the 10 ms grid.\n")
    w("![step study](step_study.png)\n")
    for s in sets:
        w(f"**{s}**\n")
        w("| dt (ms) | tip error max / at 1 s (um) | stage x after the stop (um) | base drift (um) | F_x error max (mN) | F_x error in the phases, max (mN): insertion / standstill / retraction | relative to peak | reversal delay (ms) | TV ratio | wall (s) |\n|---|---|---|---|---|---|---|---|---|---|")
        for r in S["study"][s]:
            ph = r["F_phase_err_N"]
            w(f"| {r['dt'] * 1e3:g} | {r['tip_err_m'] * 1e6:.3f} / {r['tip_end_err_m'] * 1e6:.3f} | "
              f"{r['x_stop_err_m'] * 1e6:+.3f} | {r['base_drift_m'] * 1e6:.3f} | "
              f"{_mN(r['F_err_N'])} | {_mN(ph['insertion'])} / {_mN(ph['standstill'])} / "
              f"{_mN(ph['retraction'])} | {r['F_phase_err_rel']:.1e} | "
              f"{_delay(r['reversal_delay_s'])} | {r['tv_ratio']:.3f} | {r['wall_s']:.1f} |")
        w("")
    w(findings_study(S, sets))
    if S.get("ikuta"):
        w("## Friction law: coulomb (used) vs ikuta (the paper's)\n")
        w("Same .ssp with `friction.law = 1` (ikuta), dt = 1 ms, against the coulomb runs of "
          "the same engine. Friction cone: max over the run of sum|f_t| / (mu_s sum|f_n|) "
          "(contact.F_t, contact.F_n; <= 1 for a law that respects static friction).\n")
        w("| set | engine | max tip difference (um) | max proximal force difference (mN), at t (s) | within the phases: insertion / standstill / retraction (N) | max |F_x| with ikuta (mN) | friction cone: coulomb / ikuta | wall ikuta (s) |\n|---|---|---|---|---|---|---|---|")
        for s in sets:
            for eng, k in S["ikuta"][s].items():
                ph = k["F_phase_diff_N"]
                w(f"| {s} | {eng} | {k['tip_m'] * 1e6:.3f} | {_mN(k['F_x_N'])}, "
                  f"{k['t_max_diff_s']:.3f} | {ph['insertion']:.1e} / {ph['standstill']:.1e} / "
                  f"{ph['retraction']:.1e} | {_mN(k['F_x_max_N'])} | {k['cone_coulomb']:.3f} / "
                  f"{k['cone_ikuta']:.3f} | {k['wall_s']:.1f} |")
        w("")
        w(findings_law(S, sets))
    w("## Notes\n")
    w(NOTES)
    if S.get("drive_variables_md"):
        w("## CatheterDrive variables (from its modelDescription.xml)\n")
        w(S["drive_variables_md"])
    return "\n".join(L) + "\n"


def findings_scenario(S, a, b) -> str:
    A, B = S["scenario"][a], S["scenario"][b]
    c = drive_constants()
    ka = S["balance"][a]
    kb = S["balance"][b]
    share = lambda k: k["hold_mean_load_N"] / k["hold_mean_motor_N"]
    d04 = math.hypot(A["tip_at_0.4_m"][0] - B["tip_at_0.4_m"][0],
                     A["tip_at_0.4_m"][1] - B["tip_at_0.4_m"][1])
    out = [f"**{a} vs {b}.** The wall stiffness K_v ({b}: 64 x {a}) changes both the path and "
           "the load on the actuator:",
           f"- load: during the insertion the proximal force reaches "
           f"{_mN(A['F_x_max_insertion_N'])} mN ({a}) and {_mN(B['F_x_max_insertion_N'])} mN "
           f"({b}), {B['F_x_max_insertion_N'] / A['F_x_max_insertion_N']:.1f} x. Holding "
           f"1 mm/s the motor supplies {_mN(ka['hold_mean_motor_N'])} mN ({a}) and "
           f"{_mN(kb['hold_mean_motor_N'])} mN ({b}), of which the catheter is "
           f"{100 * share(ka):.1f} % and {100 * share(kb):.1f} %; the rest is the stage's own "
           f"friction (b v + F_c = {_mN(c['b'] * 1e-3 + c['F_c'])} mN). Motor current "
           f"{_mN(A['i_hold_A'])} vs {_mN(B['i_hold_A'])} mA.",
           f"- standstill: the stage is held by its static friction and carries the "
           f"catheter's residual load, {_mN(A['F_x_standstill_N'])} mN ({a}) and "
           f"{_mN(B['F_x_standstill_N'])} mN ({b}).",
           f"- retraction: the proximal force goes down to {_mN(A['F_x_retraction_min_N'])} mN "
           f"({a}) and {_mN(B['F_x_retraction_min_N'])} mN ({b})"
           + (f": with {a} the drive never pulls, with {b} it does."
              if A["F_x_retraction_min_N"] >= -1e-6 > B["F_x_retraction_min_N"] else "."),
           f"- tip path: the tip's lateral deflection reaches {_mm(A['tip_y_max_m'])} mm ({a}) "
           f"and {_mm(B['tip_y_max_m'])} mm ({b}); the tips are "
           f"{1e3 * d04:.4f} mm apart at t = 0.4 s and at most "
           f"{1e3 * S['tt_et_path_distance_m']:.4f} mm apart at equal times (the paper, Fig. "
           "14, reports > 0.076 mm between ET and TT at t = 0.4 s; our vessel is the SPEC 3 "
           "reconstruction at alpha = 5 deg, and the stage travels 0.35 mm, not 0.4 mm). "
           "Both return to the start: the retraction undoes the insertion.",
           ""]
    return "\n".join(out) + "\n"


def findings_study(S, sets) -> str:
    out = []
    for s in sets:
        rows = S["study"][s]
        by = {round(r["dt"], 6): r for r in rows}
        r1 = by[0.001]
        ok_tip = [r["dt"] for r in rows if r["tip_err_m"] <= 1e-6]
        ok_F = [r["dt"] for r in rows if r["F_phase_err_rel"] <= 0.01]
        tv = [r["tv_ratio"] for r in rows]
        fin = all(r["finite"] for r in rows)
        out.append(
            f"- {s}: the errors are first order in dt. At 1 ms the tip is within "
            f"{r1['tip_err_m'] * 1e6:.2f} um of the 0.1 ms run: the commanded ramp is sampled "
            f"(stage {r1['x_stop_err_m'] * 1e6:+.2f} um after the stop) and the catheter "
            f"integrates the held stage speed (base drift {r1['base_drift_m'] * 1e6:.2f} um). "
            f"Tip within 1 um: dt <= {max(ok_tip) * 1e3:g} ms; proximal force within 1 % of its "
            f"peak inside the phases: dt <= {max(ok_F) * 1e3:g} ms"
            + (f"; the force reversal at the retraction comes "
               f"{_delay(by[max(ok_F)]['reversal_delay_s'])} ms late at that step"
               if math.isfinite(by[max(ok_F)]['reversal_delay_s']) else "")
            + f". No instability at any step: all runs finite, total variation of F_x "
            f"{min(tv):.3f}-{max(tv):.3f} x the reference" + ("" if fin else " (NOT all finite)")
            + ".")
    d = S["drive"]
    c = drive_constants()
    F_pk = max(r["F_peak_N"] for s in sets for r in S["study"][s][:1])
    out.append(
        f"- Why stable: the coupling is weak. The closed velocity loop lets a load change "
        f"move the stage speed by at most {d['load_admittance_max'] * 1e3:.3f} mm/s per N "
        f"(|v/F_load| of the design, at {d['load_admittance_w']:.0f} rad/s), so the "
        f"catheter's peak load of {_mN(F_pk)} mN moves it by at most "
        f"{d['load_admittance_max'] * F_pk * 1e6:.1f} um/s against the commanded 1000 um/s. "
        f"The stage's own friction (F_c = {_mN(c['F_c'])} mN, static "
        f"{_mN(c['F_s'])} mN) is larger than that load.")
    need_tip = min(max([r["dt"] for r in S["study"][s] if r["tip_err_m"] <= 1e-6])
                   for s in sets)
    need_F = min(max([r["dt"] for r in S["study"][s] if r["F_phase_err_rel"] <= 0.01])
                 for s in sets)
    slope = max(r["tip_err_m"] / r["dt"] for s in sets for r in S["study"][s][1:])
    out.append(
        f"- **Step needed:** tip within 1 um of the converged co-simulation: dt <= "
        f"{need_tip * 1e3:g} ms; proximal force within 1 % of its peak inside the phases: "
        f"dt <= {need_F * 1e3:g} ms (both sets). Larger steps up to 10 ms stay stable but "
        f"misplace the tip by up to {slope * 1e-3 * 1e6:.2f} um per ms of step and shift the "
        "transients of the load (stop, reversal) by about a step. The drive itself is "
        "exact at any step (it sub-steps and locates its friction switches internally), so "
        "the communication step only sets how often speed, command and load are exchanged.")
    return "\n".join(out) + "\n"


def findings_law(S, sets) -> str:
    k = [S["ikuta"][s][e] for s in sets for e in S["ikuta"][s]]
    ph = max(max(x["F_phase_diff_N"]["insertion"], x["F_phase_diff_N"]["retraction"]) for x in k)
    out = [f"- In the sliding phases (insertion, retraction) the two laws give the same "
           f"proximal force to {ph:.1e} N (SPEC 4 says the same of the end state); they "
           "differ where the base comes to rest (the stop, the reversal):"]
    for s in sets:
        for eng, x in S["ikuta"][s].items():
            bad = x["cone_ikuta"] > 1.0 + 1e-9
            out.append(
                f"  - {s}, {eng}: largest difference {_mN(x['F_x_N'])} mN at t = "
                f"{x['t_max_diff_s']:.3f} s; friction cone coulomb {x['cone_coulomb']:.3f}, "
                f"ikuta {x['cone_ikuta']:.3f}"
                + (f" (broken: proximal-force spike to {_mN(x['F_x_max_N'])} mN)" if bad else "")
                + (f"; reversal: min F_x in 0.6-0.65 s coulomb {_mN(x['rev_min_coulomb_N'])}, "
                   f"ikuta {_mN(x['rev_min_ikuta_N'])} mN" if "rev_min_ikuta_N" in x else "")
                + ".")
    broken = sorted({s for s in sets for x in S["ikuta"][s].values()
                     if x["cone_ikuta"] > 1.0 + 1e-9})
    if broken:
        out.append(f"- So the ikuta law breaks the friction cone where the base comes to rest "
                   f"(set{'s' if len(broken) > 1 else ''} {', '.join(broken)}): a "
                   "catheter_physics issue, reported with these numbers.")
    else:
        out.append("- Both laws keep the friction inside its cone throughout. Near rest the "
                   "ikuta law is degenerate (displacements of ~1e-15 m decide its modes; points "
                   "it cannot settle are counted in contact.jammed), so the two engines, whose "
                   "communication times differ by ~1e-16 s, differ there by the amounts above.")
    out.append("- The co-simulation uses coulomb (CATHETER_OVERRIDES in harness/cosim.py); its "
               "stick spring (friction.k_t) makes the reversal take a few steps.")
    return "\n".join(out) + "\n\n"


NOTES = """- libcosim reads the outputs of every FMU in Initialization Mode and passes them to the
  connected inputs before exitInitializationMode. fmi_face.py computed the outputs only at
  exitInitializationMode, so connected inputs got nan and the system failed to start; the
  face now returns the start outputs in Initialization Mode (`FmiFace._initial_outputs`,
  a minimal edit made for this issue).
- fmpy 0.3.32's `simulate_ssp` reads only SystemStructure.ssd, ignores ParameterBindings,
  starts all connectors at 0 and records connectors only; harness/cosim_engines.py reads
  the variant's bindings itself and passes them as `parameter_set`. libcosim's SSP parser
  needs component-to-component connections (no system connectors), literal `ssd:`/`ssv:`
  prefixes and uses the first ParameterBinding of a component: the SSD is written for
  that (models/cosim/README.md).
- The speed command is sampled at the communication points (InsertionProfile outputs its
  value at t_k, held by the drive over the step): part of the step dependence above is the
  command, not the catheter-drive coupling.
- CatheterVessel: 20 links, alpha = 5 deg (FMU defaults), friction law coulomb
  (friction.k_t = 1e5 N/m, FMU default).
"""


# ---- command line ----------------------------------------------------------------------
def _ensure_ssp(a) -> Path:
    ssp = Path(a.ssp)
    if a.build_ssp or not ssp.is_file():
        print(f"building {ssp} (FMUs via build_fmu.py)")
        build_ssp(ssp)
        print(f"wrote {ssp}")
    return ssp


def main(a) -> int:
    ssp = _ensure_ssp(a)
    if a.build_ssp and not (a.report or a.run):
        return 0
    if a.report:
        make_report(ssp, Path(a.out_dir))
        print(f"wrote {Path(a.out_dir) / 'report.md'}")
        return 0
    engines = ["libcosim", "fmpy"] if a.engine == "both" else [a.engine]
    runs = {}
    for eng in engines:
        res = cosim_engines.run(eng, ssp, a.set, a.dt, a.t_end)
        runs[eng] = res
        n = scenario_numbers(res) if a.t_end >= T_END else {}
        print(f"{eng}: {len(res['time'])} steps in {res['wall_s']:.1f} s; "
              + ", ".join(f"{k} = {v:.4g}" for k, v in n.items() if isinstance(v, float)))
        print(f"  force balance: {force_balance(res, a.dt)}")
    if len(runs) == 2:
        print(f"libcosim vs fmpy: {engine_difference(runs['libcosim'], runs['fmpy'])}")
    plot = Path(a.plot or ROOT / "out" / f"cosim_{a.set}.png")
    plot_runs({f"{a.set} {e}": r for e, r in runs.items()}, plot, f"set {a.set}, dt = {a.dt:g} s")
    print(f"wrote {plot}")
    if a.json:
        Path(a.json).write_text(json.dumps(runs))
    return 0


def register(sub) -> None:
    p = sub.add_parser("cosim", help="CatheterVessel + CatheterDrive co-simulation (SSP; "
                       "libcosim and fmpy)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build-ssp", action="store_true",
                   help="(re)build the FMUs and the .ssp (also done when it is missing)")
    p.add_argument("--ssp", default=str(SSP), help=f"the SSP file ({SSP.relative_to(ROOT)})")
    p.add_argument("--set", default="TT", choices=SETS, help="Table 2 variant (TT)")
    p.add_argument("--engine", default="libcosim", choices=["libcosim", "fmpy", "both"])
    p.add_argument("--dt", type=float, default=1e-3, help="communication step, s (1e-3)")
    p.add_argument("--t-end", type=float, default=T_END, help="stop time, s (1.0)")
    p.add_argument("--plot", default=None, help="PNG to write (out/cosim_<set>.png)")
    p.add_argument("--json", default=None, help="also write the results as JSON")
    p.add_argument("--run", action="store_true", help="with --build-ssp: also run")
    p.add_argument("--report", action="store_true",
                   help="scenario TT/ET in both engines, force balance, the drive alone, the "
                        "communication-step study -> docs/cosim/report.md + PNGs")
    p.add_argument("--out-dir", default=str(DOCS), help="report folder (docs/cosim)")
    p.set_defaults(func=main)
