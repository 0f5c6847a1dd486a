"""The co-simulation report (`cosim --report`): sets TT/ET in both engines, the drive's
force balance, the drive alone against its designed closed loop, the communication-step
study and the friction laws; OUT/report.md with its figures and summary.json. The text
reads the parameters it describes from the .ssp's bindings and FMUs."""
from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .. import paths, plotstyle
from ..plotstyle import format_si
from . import engines, ssp
from .analysis import (PHASES, arrays, drive_constants, engine_difference, force_balance,
                       path_distance, scenario_numbers, step_study)

STUDY_STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
CACHE = paths.BUILD / "cosim_cache"


# ---- figures ---------------------------------------------------------------------------
def plot_runs(runs: dict, path, title: str = "") -> list[Path]:
    """Stage speed, proximal force (the actuator's load), motor force and tip path of
    {label: result}; writes path.png and path.svg."""
    plt = plotstyle.pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(10, 7))
    R0 = arrays(next(iter(runs.values())))
    every = max(1, len(R0["time"]) // 15)
    kv, uv = plotstyle.si_prefix([np.abs(arrays(r)["drive.v_stage"]).max() for r in runs.values()], "m/s")
    kF, uF = plotstyle.si_prefix([np.abs(arrays(r)["catheter.proximal.F_x"]).max() for r in runs.values()], "N")
    kx, ux = plotstyle.si_prefix([np.abs(arrays(r)["catheter.tip.x"]).max() for r in runs.values()], "m")
    ky, uy = plotstyle.si_prefix([np.abs(arrays(r)["catheter.tip.y"]).max() for r in runs.values()], "m")
    kM, uM = 1e3, "mN"
    lim, low = 0.0, 0.0
    for i, (label, res) in enumerate(runs.items()):
        R = arrays(res)
        t = R["time"]
        st = plotstyle.series(i, markevery=every)
        ax[0, 0].plot(t, kv * R["drive.v_stage"], label=f"{label}: v_stage", **st)
        ax[0, 1].plot(t, kF * R["catheter.proximal.F_x"], label=label, **st)
        Fm = R["drive.mean.F_motor"]
        ax[1, 0].plot(t, kM * Fm, label=label, **st)
        steady = (t > 0.2) & (t <= 0.4) | (t > 0.8)
        lim = max(lim, 1.6 * kM * np.abs(Fm[steady]).max()) if steady.any() else lim
        low = min(low, kM * Fm.min())
        ax[1, 1].plot(kx * R["catheter.tip.x"], ky * R["catheter.tip.y"], label=label, **st)
    ax[0, 0].plot(R0["time"], kv * R0["profile.v_command"], color="0.4", ls=":", lw=1,
                  marker="none", label="v_command")
    ax[0, 0].set(xlabel="t (s)", ylabel=plotstyle.axis_label("speed", uv), title="stage speed")
    ax[0, 1].set(xlabel="t (s)", ylabel=plotstyle.axis_label("proximal.F_x", uF),
                 title="proximal force = load on the drive")
    ax[1, 0].set(xlabel="t (s)", ylabel=plotstyle.axis_label("mean.F_motor", uM),
                 title="motor force at the stage (k_t i / ratio), step mean")
    if lim > 0 and low < -lim:
        ax[1, 0].set_ylim(-lim, lim)
        ax[1, 0].text(0.02, 0.04, f"clipped: decelerating the stage at the stop takes "
                      f"down to {low:.0f} {uM}", transform=ax[1, 0].transAxes, fontsize=7)
    ax[1, 1].set(xlabel=plotstyle.axis_label("tip x", ux), ylabel=plotstyle.axis_label("tip y", uy),
                 title="tip path")
    for a in ax.flat:
        a.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return plotstyle.save(fig, path)


def plot_study(studies: dict, path) -> list[Path]:
    """Errors of the communication-step study against the smallest step."""
    plt = plotstyle.pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    i = 0
    for s, rows in studies.items():
        dts = [r["dt"] * 1e3 for r in rows[1:]]
        ax[0].loglog(dts, [r["tip_err_m"] * 1e6 for r in rows[1:]], label=f"{s}: tip error",
                     **plotstyle.series(i))
        ax[0].loglog(dts, [r["base_drift_m"] * 1e6 for r in rows[1:]],
                     label=f"{s}: base drift |x_b - x_stage|", **plotstyle.series(i + 1))
        ax[1].loglog(dts, [r["F_phase_err_rel"] for r in rows[1:]],
                     label=f"{s}: within the phases", **plotstyle.series(i))
        ax[1].loglog(dts, [r["F_err_rel"] for r in rows[1:]],
                     label=f"{s}: all points (reversal delay)", **plotstyle.series(i + 1))
        i += 2
    ax[0].set(xlabel="communication step (ms)", ylabel="error (µm)",
              title="tip error vs the smallest step; base drift")
    ax[1].set(xlabel="communication step (ms)", ylabel="max |ΔF_x| / peak |F_x|",
              title="proximal force error vs the smallest step")
    for a in ax:
        a.grid(True, which="both")
        a.legend()
    fig.tight_layout()
    return plotstyle.save(fig, path)


def plot_drive_step(res: dict, analytic, path, title: str) -> list[Path]:
    plt = plotstyle.pyplot()
    R = arrays(res)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ax.plot(1e3 * R["time"], 1e3 * R["v_stage"], label="CatheterDrive FMU (fmpy)",
            **{**plotstyle.series(0), "linestyle": "none"})
    ax.plot(1e3 * R["time"], 1e3 * analytic, label="designed closed loop (analytic)",
            **{**plotstyle.series(1), "marker": "none"})
    ax.set(xlabel="t (ms)", ylabel="v_stage (mm/s)", title=title)
    ax.legend()
    fig.tight_layout()
    return plotstyle.save(fig, path)


# ---- the drive alone -------------------------------------------------------------------
def drive_values() -> dict:
    """The drive's parameters as the system binds them (models/cosim/drive.ssv)."""
    return ssp.ssv_values(ssp.COSIM / "drive.ssv")


def drive_params():
    """drive_physics.Params of drive.ssv (gains as bound, the rest resolved)."""
    ssp.fmu_src()
    import drive_physics as dp

    return dp.resolve(dp.apply(dp.Params(), drive_values()))


def drive_step_runs(drive_fmu) -> dict:
    """The drive FMU alone (fmpy, child process) against the designed closed loop:
    'rest': from rest without stage friction, step of v_command 0 -> 1 mm/s (0.2 ms steps);
    'sliding': default friction and a 5 mN load, 1 mm/s for 0.3 s, then a step to 5 mm/s.
    Returns {case: (result, analytic speeds at its times)}."""
    p = drive_params()
    import drive_physics as dp  # on the path: drive_params

    out = {}
    r = engines.drive_alone(drive_fmu, start={"stage.F_c": 0.0, "stage.F_s": 0.0},
                            steps=[(2e-4, 1e-3, 0.0)] * 100)
    out["rest"] = (r, dp.step_response(np.asarray(r["time"]), p, v0=0.0, dr=1e-3))
    pre = [(1e-3, 1e-3, 5e-3)] * 300
    r = engines.drive_alone(drive_fmu, start={}, steps=pre + [(2e-4, 5e-3, 5e-3)] * 100)
    t = np.asarray(r["time"])
    ana = np.where(t > 0.3 + 1e-12,
                   dp.step_response(np.clip(t - 0.3, 0.0, None), p, v0=1e-3, dr=4e-3), np.nan)
    out["sliding"] = (r, ana)
    return out


# ---- report ----------------------------------------------------------------------------
def _mm(x):
    return f"{1e3 * x:.4f}"


def _mN(x):
    return f"{1e3 * x:.3f}"


def run_cached(ssp_file, engine, variant, dt, t_end=ssp.T_END, timeout=1800) -> dict:
    """engines.run, cached in CACHE (build/cosim_cache) by the .ssp's content hash."""
    h = hashlib.sha256(Path(ssp_file).read_bytes()).hexdigest()[:16]
    path = CACHE / f"{h}_{engine}_{variant}_{dt:.1e}_{t_end:g}.json"
    if path.is_file():
        return json.loads(path.read_text())
    res = engines.run(engine, ssp_file, variant, dt, t_end, timeout=timeout)
    CACHE.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res))
    return res


def make_report(ssp_file: Path, out_dir: Path, sets=("TT", "ET"), steps=STUDY_STEPS,
                log=print) -> Path:
    """Scenario TT/ET in both engines, force balance, the drive alone, the step study:
    writes out_dir/report.md, its figures and summary.json; returns report.md's path."""
    ssp.fmu_src()
    import drive_physics as dp
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = {}
    for s in sets:
        for eng in ("libcosim", "fmpy"):
            log(f"scenario {s} in {eng}, dt = 1 ms")
            runs[s, eng] = run_cached(ssp_file, eng, s, 1e-3)
    summary = {"engines": {}, "balance": {}, "scenario": {}, "study": {}, "drive": {}}
    for s in sets:
        summary["engines"][s] = engine_difference(runs[s, "libcosim"], runs[s, "fmpy"])
        summary["engines"][s]["wall_s"] = {e: runs[s, e]["wall_s"] for e in ("libcosim", "fmpy")}
        summary["balance"][s] = force_balance(runs[s, "libcosim"], 1e-3)
        summary["scenario"][s] = scenario_numbers(runs[s, "libcosim"])
    summary["tt_et_path_distance_m"] = path_distance(runs[sets[0], "libcosim"],
                                                     runs[sets[-1], "libcosim"])
    plot_runs({s: runs[s, "libcosim"] for s in sets}, out_dir / "scenario_TT_ET",
              "ramp to 1 mm/s, hold, stop, standstill, retraction (libcosim, dt = 1 ms)")
    # the drive alone
    with tempfile.TemporaryDirectory(prefix="cosim_drive_") as tmp:
        fmu = ssp.extract_fmu(ssp_file, "CatheterDrive", tmp)
        steps_ = drive_step_runs(fmu)
        with zipfile.ZipFile(fmu) as z:
            md = z.read("modelDescription.xml").decode()
        with zipfile.ZipFile(ssp.extract_fmu(ssp_file, "CatheterVessel", tmp)) as z:
            catheter_md = z.read("modelDescription.xml").decode()
    p = drive_params()
    s1, s2 = dp.plant_poles(p)
    ps, pf = dp.closed_loop_poles(p)
    a2, a1, a0 = dp.plant(p)
    w = np.logspace(0, 6, 2000)
    jw = 1j * w
    # load -> speed with the loop closed: v/F = -(L s + R) s / (s (a2 s^2 + a1 s + a0) + K (Kp s + Ki))
    Y = np.abs(-(p.L * jw + p.R) * jw / (jw * (a2 * jw ** 2 + a1 * jw + a0)
                                        + p.K * (p.Kp * jw + p.Ki)))
    summary["drive"] = {"M_kg": p.M, "K_N_per_A": p.K, "plant_poles": [s1, s2],
                        "tau_cl_s": p.tau_cl, "parameters": drive_values(),
                        "units": {n: u for n, (_, u, _) in dp.FIELDS.items()},
                        "Kp": p.Kp, "Ki": p.Ki, "closed_loop_poles": [ps, pf],
                        "load_admittance_max": float(Y.max()),
                        "load_admittance_w": float(w[np.argmax(Y)])}
    for case, (r, ana) in steps_.items():
        v = np.asarray(r["v_stage"])
        ok = np.isfinite(ana)
        summary["drive"][f"step_{case}_max_err_m_s"] = float(np.abs(v[ok] - ana[ok]).max())
    import fmi_build
    summary["drive_variables_md"] = fmi_build.variables_markdown(md)
    r, ana = steps_["rest"]
    plot_drive_step(r, ana, out_dir / "drive_step",
                    "v_command step 0 -> 1 mm/s, no stage friction")
    # step study
    for s in sets:
        rs = {}
        for dt in steps:
            if abs(dt - 1e-3) < 1e-12:
                rs[dt] = runs[s, "libcosim"]
                continue
            log(f"step study {s}: dt = {dt * 1e3:g} ms")
            rs[dt] = run_cached(ssp_file, "libcosim", s, dt)
        summary["study"][s] = step_study(rs)
    plot_study(summary["study"], out_dir / "step_study")
    # the paper's friction law (ikuta) instead of coulomb, same FMUs
    summary["ikuta"] = {}
    cone = lambda R, mu: float(np.max(R["catheter.contact.F_t"][R["time"] > 0.01]
                                      / (mu * R["catheter.contact.F_n"][R["time"] > 0.01])))
    with tempfile.TemporaryDirectory(prefix="cosim_ikuta_") as tmp:
        fm = {n: ssp.extract_fmu(ssp_file, n, tmp) for n in ssp.FMUS}
        ik = ssp.build_ssp(Path(tmp) / "ikuta.ssp", fm, {"friction.law": 1})
        for s in sets:
            mu_s = ssp.ssv_values(ssp.PARAMETERS / f"{s}.ssv")["vessel.mu_s0"]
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
    summary["system"] = system_facts(catheter_md, sets)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out_dir / "report.md").write_text(report_text(summary, sets))
    return out_dir / "report.md"


def _start(md_text: str, name: str):
    import xml.etree.ElementTree as ET

    for v in ET.fromstring(md_text).iter("ScalarVariable"):
        if v.get("name") == name:
            for el in v:
                if el.get("start") is not None:
                    return float(el.get("start"))
    return None


def system_facts(catheter_md: str, sets) -> dict:
    """What the report says about the system, read from its sources: the tools' versions,
    the catheter FMU's defaults, the Table 2 sets' K_v and the speed profile."""
    def version(pkg):
        try:
            return importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            return "?"

    prof = ssp.ssv_values(ssp.COSIM / "profile.ssv")
    n = len([k for k in prof if k.startswith("profile.t[")])
    return {"libcosimpy": version("libcosimpy"), "fmpy": version("fmpy"),
            "n_links": int(_start(catheter_md, "catheter.n_links")),
            "alpha_deg": math.degrees(_start(catheter_md, "vessel.alpha")),
            "K_v": {s: ssp.ssv_values(ssp.PARAMETERS / f"{s}.ssv")["vessel.K_v"] for s in sets},
            "profile": [(prof[f"profile.t[{k}]"], prof[f"profile.v[{k}]"])
                        for k in range(1, n + 1)],
            "overrides": dict(ssp.CATHETER_OVERRIDES)}


def _profile_text(points) -> str:
    """The speed command's breakpoints as prose: 't s: v mm/s' pairs."""
    return ", ".join(f"{t:g} s: {1e3 * v:g} mm/s" for t, v in points)


def _parameters_text(values: dict, units: dict) -> str:
    return ", ".join(f"{n} = {format_si(v, units.get(n, ''), 4)}" for n, v in values.items())


def _delay(x):
    return "–" if not math.isfinite(x) else f"{x * 1e3:.1f}"


def report_text(S: dict, sets) -> str:
    d = S["drive"]
    sy = S["system"]
    a, b = sets[0], sets[-1]
    A, B = S["scenario"][a], S["scenario"][b]
    L = []
    w = L.append
    w("# Co-simulation beside the insertion drive\n")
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
      f"plus {sy['overrides']} (the coulomb friction law: see the friction-law section); "
      f"the FMU's defaults otherwise (Table 1, {sy['n_links']} links, alpha = "
      f"{sy['alpha_deg']:.3g} deg). Scenario: the speed command interpolates the "
      f"breakpoints of `profile.ssv`: {_profile_text(sy['profile'])} (insertion, hold, "
      "stop, standstill, retraction).\n")
    w("## The drive (CatheterDrive)\n")
    w("DC motor `L di/dt = u - R i - k_t w`, lead screw `v = ratio w`, stage "
      "`M dv/dt = K i - b v - F_c sign(v) - F_load` with `K = k_t/ratio`, "
      "`M = mass + J/ratio^2`, static friction `F_s` (stuck while |K i - F_load| <= F_s), "
      "velocity PI `u = Kp (r - v) + Ki int(r - v)`, `r = clamp(v_command, +-v_max)`, "
      "`|u| <= U_max` with the integrator frozen while limited. Parameters as bound "
      f"(`drive.ssv`): {_parameters_text(d['parameters'], d['units'])}.\n")
    m_stage = d["parameters"]["stage.mass"]
    w(f"- At the stage: K = {d['K_N_per_A']:.3f} N/A, M = {d['M_kg']:.4f} kg (stage "
      f"{m_stage:g} kg + rotor and screw J/ratio^2 = {d['M_kg'] - m_stage:.4f} kg).")
    w(f"- Plant poles (voltage -> speed): s1 = {d['plant_poles'][0]:.2f} 1/s (mechanical, "
      f"back-emf damped), s2 = {d['plant_poles'][1]:.1f} 1/s (electrical).")
    w(f"- Design (`drive_physics.design`): PI zero cancels s1 (Ti = -1/s1), slow closed-loop "
      f"pole at -1/tau_cl with tau_cl = {format_si(d['tau_cl_s'], 's')}: Kp = {d['Kp']:.3f} V.s/m, Ki = {d['Ki']:.1f} V/m, "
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
    w("![drive step](drive_step.png) ([SVG](drive_step.svg))\n")
    w("## Engines\n")
    w(f"libcosim (libcosimpy {sy['libcosimpy']}, `CosimExecution.from_ssp_file` on the variant "
      f".ssd, fixed step in ns) and fmpy {sy['fmpy']} (`fmpy.ssp.simulation.simulate_ssp`, with the "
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
    w("![scenario](scenario_TT_ET.png) ([SVG](scenario_TT_ET.svg))\n")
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
    w("![step study](step_study.png) ([SVG](step_study.svg))\n")
    for s in sets:
        w(f"**{s}**\n")
        w("| dt (ms) | tip error max / at 1 s (µm) | stage x after the stop (µm) | base drift (µm) | F_x error max (mN) | F_x error in the phases, max (mN): insertion / standstill / retraction | relative to peak | reversal delay (ms) | TV ratio | wall (s) |\n|---|---|---|---|---|---|---|---|---|---|")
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
        w("| set | engine | max tip difference (µm) | max proximal force difference (mN), at t (s) | within the phases: insertion / standstill / retraction (N) | max |F_x| with ikuta (mN) | friction cone: coulomb / ikuta | wall ikuta (s) |\n|---|---|---|---|---|---|---|---|")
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
    w(NOTES + f"- CatheterVessel: {sy['n_links']} links, alpha = {sy['alpha_deg']:.3g} deg (FMU "
      f"defaults), settings {sy['overrides']} on top of each Table 2 set.\n")
    if S.get("drive_variables_md"):
        w("## CatheterDrive variables (from its modelDescription.xml)\n")
        w(S["drive_variables_md"])
    return "\n".join(L) + "\n"


def findings_scenario(S, a, b) -> str:
    A, B = S["scenario"][a], S["scenario"][b]
    c = drive_constants(S["drive"]["parameters"])
    ka = S["balance"][a]
    kb = S["balance"][b]
    share = lambda k: k["hold_mean_load_N"] / k["hold_mean_motor_N"]
    d04 = math.hypot(A["tip_at_0.4_m"][0] - B["tip_at_0.4_m"][0],
                     A["tip_at_0.4_m"][1] - B["tip_at_0.4_m"][1])
    kv = S["system"]["K_v"]
    out = [f"**{a} vs {b}.** The wall stiffness K_v ({b}: {kv[b] / kv[a]:.3g} x {a}) changes both the path and "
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
           "14, reports > 0.076 mm between ET and TT at t = 0.4 s; our vessel is the docs/model.md §3.1 "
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
            f"{r1['tip_err_m'] * 1e6:.2f} µm of the 0.1 ms run: the commanded ramp is sampled "
            f"(stage {r1['x_stop_err_m'] * 1e6:+.2f} µm after the stop) and the catheter "
            f"integrates the held stage speed (base drift {r1['base_drift_m'] * 1e6:.2f} µm). "
            f"Tip within 1 µm: dt <= {max(ok_tip) * 1e3:g} ms; proximal force within 1 % of its "
            f"peak inside the phases: dt <= {max(ok_F) * 1e3:g} ms"
            + (f"; the force reversal at the retraction comes "
               f"{_delay(by[max(ok_F)]['reversal_delay_s'])} ms late at that step"
               if math.isfinite(by[max(ok_F)]['reversal_delay_s']) else "")
            + f". No instability at any step: all runs finite, total variation of F_x "
            f"{min(tv):.3f}-{max(tv):.3f} x the reference" + ("" if fin else " (NOT all finite)")
            + ".")
    d = S["drive"]
    c = drive_constants(d["parameters"])
    F_pk = max(r["F_peak_N"] for s in sets for r in S["study"][s][:1])
    out.append(
        f"- Why stable: the coupling is weak. The closed velocity loop lets a load change "
        f"move the stage speed by at most {d['load_admittance_max'] * 1e3:.3f} mm/s per N "
        f"(|v/F_load| of the design, at {d['load_admittance_w']:.0f} rad/s), so the "
        f"catheter's peak load of {_mN(F_pk)} mN moves it by at most "
        f"{d['load_admittance_max'] * F_pk * 1e6:.1f} µm/s against the commanded 1000 µm/s. "
        f"The stage's own friction (F_c = {_mN(c['F_c'])} mN, static "
        f"{_mN(c['F_s'])} mN) is larger than that load.")
    need_tip = min(max([r["dt"] for r in S["study"][s] if r["tip_err_m"] <= 1e-6])
                   for s in sets)
    need_F = min(max([r["dt"] for r in S["study"][s] if r["F_phase_err_rel"] <= 0.01])
                 for s in sets)
    slope = max(r["tip_err_m"] / r["dt"] for s in sets for r in S["study"][s][1:])
    out.append(
        f"- **Step needed:** tip within 1 µm of the converged co-simulation: dt <= "
        f"{need_tip * 1e3:g} ms; proximal force within 1 % of its peak inside the phases: "
        f"dt <= {need_F * 1e3:g} ms (both sets). Larger steps up to 10 ms stay stable but "
        f"misplace the tip by up to {slope * 1e-3 * 1e6:.2f} µm per ms of step and shift the "
        "transients of the load (stop, reversal) by about a step. The drive itself is "
        "exact at any step (it sub-steps and locates its friction switches internally), so "
        "the communication step only sets how often speed, command and load are exchanged.")
    return "\n".join(out) + "\n"


def findings_law(S, sets) -> str:
    k = [S["ikuta"][s][e] for s in sets for e in S["ikuta"][s]]
    ph = max(max(x["F_phase_diff_N"]["insertion"], x["F_phase_diff_N"]["retraction"]) for x in k)
    out = [f"- In the sliding phases (insertion, retraction) the two laws give the same "
           f"proximal force to {ph:.1e} N (docs/model.md §4.4 says the same of the end state); they "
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
    out.append("- The co-simulation uses coulomb (CATHETER_OVERRIDES in harness/cosim/ssp.py); its "
               "stick spring (friction.k_t) makes the reversal take a few steps.")
    return "\n".join(out) + "\n\n"


NOTES = """- libcosim reads the outputs of every FMU in Initialization Mode and passes them to the
  connected inputs before exitInitializationMode. fmi_face.py computed the outputs only at
  exitInitializationMode, so connected inputs got nan and the system failed to start; the
  face now returns the start outputs in Initialization Mode (`FmiFace._initial_outputs`,
  a minimal edit made for this issue).
- fmpy's `simulate_ssp` (version above) reads only SystemStructure.ssd, ignores ParameterBindings,
  starts all connectors at 0 and records connectors only; harness/cosim/engines.py reads
  the variant's bindings itself and passes them as `parameter_set`. libcosim's SSP parser
  needs component-to-component connections (no system connectors), literal `ssd:`/`ssv:`
  prefixes and uses the first ParameterBinding of a component: the SSD is written for
  that (models/cosim/README.md).
- The speed command is sampled at the communication points (InsertionProfile outputs its
  value at t_k, held by the drive over the step): part of the step dependence above is the
  command, not the catheter-drive coupling.
"""

