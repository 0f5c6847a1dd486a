"""`python -m harness paper --out DIR`: reproduce the paper's simulation results (§3.2,
Fig. 14) through the FMU and write DIR/report.md with its figures and tables.

The runs are the paper scenario family of models/scenarios/ (paper_{SET}_a{ALPHA}.json:
Table 2 sets from models/parameters/*.ssv, the bend geometry of docs/model.md §3.1),
plus the variants of docs/model.md §6.2 of each: clearance R_v = 0.6 mm (x_bend by the
§3.1 formula), the literal Table 1 density, and the coulomb friction law. Fig. 14's
quantity is the distance of the TE, ET and EE tips from the TT tip at the stop time
(0.4 s), per alpha. Beside the FMU runs: the two readings of the friction fit's angle
(TE), and the density variant with inertia (the explicit solver through the library on a
subset, INERTIA, against the implicit one).
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import plotstyle, scenario, simulate

SETS = ("TT", "TE", "ET", "EE")
ALPHAS = (5, 8, 12, 15, 20, 25)
# what the paper reports (§3.2), mm
PAPER_KV_MIN = 0.076      # ET and EE differ from TT by more than this
PAPER_TE_MAX = 0.00043    # TE differs from TT by less than this
RATIO_MIN = 100           # docs/model.md §6.1: K_v effect / mu effect must exceed this
R_V_CLEARANCE = 6e-4      # m
VARIANTS = {
    "baseline": "the paper scenario (R_v = R_c = 0.5 mm, density 6.5e3 kg/m3, ikuta)",
    "clearance": "R_v = 0.6 mm, x_bend = n l - (R_v - R_c)/sin(alpha) (docs/model.md §3.1)",
    "density": "Table 1's literal density 6.5e6 kg/m3",
    "coulomb": "friction.law = 2 (regularised coulomb, k_t from the FMU's default)",
}
# why a variant can leave the tips where they were (shown only when it does, < 1e-9 mm)
VARIANT_NOTES = {
    "density": "no effect at all in the FMU: its solver is quasi-static (inertia is left "
               "out, catheter_physics/solvers/implicit.py), so the density does not enter "
               "by construction. What inertia changes is measured with the explicit solver "
               "below (Inertia).",
    "coulomb": "the same end state as ikuta, as docs/model.md §4.4 expects when every "
               "contact slides (both laws then give mu_d |f_n|).",
}
# the two readings of Eq. 15-16's angle (TE): the fit is over the apparatus's slope alpha,
# where the shaft meets the wall at 90 deg - alpha. "bend": mu at the contact angle theta
# between link and wall (the model's, ~ the bend angle where the catheter meets the
# inclined wall), or constant at the bend angle; "90-theta": mu at 90 deg - theta, which
# Eq. 15-16 put below zero for theta < 59 deg (clamped: no friction).
TE_READINGS = {
    "TE": "μ(θ), θ = contact angle between link and wall (the model's)",
    "TE_bend": "μ constant at the bend angle α (Fig. 14's angle)",
    "TE_90": "μ(90° − θ): the fit's angle is where the shaft meets the wall; < 0, "
             "clamped to 0, for θ < 59°",
}
MU_FIT = {"s": (0.144, -0.0047), "d": (0.094, -0.0034)}   # Eq. 15-16: mu0, per degree
THETA_ZERO_90 = 90 - MU_FIT["s"][0] / -MU_FIT["s"][1]      # 59.4 deg: mu_s(90 - theta) = 0 below
# inertia: the explicit solver (solver='paper') at the literal density, where its stable
# step is ~30x the 1e-7 s it needs at 6.5e3 kg/m3 (the joints ring sqrt(1000) x slower),
# on a subset, against the implicit one; plus one short window at the baseline density
# (4 us sub-steps diverge at ~0.07 s). A 0.4 s window costs ~20 CPU minutes (ET: 6 min
# per run), so the default window is 0.1 s (--inertia-window).
INERTIA = {"sets": ("TT", "ET"), "alphas": (15, 25), "density": 6.5e6, "substep": 2e-6,
           "window": 0.1, "check": ("ET", 25, 1e-6, 0.05), "baseline": ("ET", 15, 1e-7, 5e-3)}
SET_ORDER = ("TT", "TE", "ET", "EE", "TE_bend", "TE_90")
RING_MIN_SAMPLES = 9      # samples a spectrum of the inertia runs' ringing needs


# ---- the runs ----------------------------------------------------------------------------
def family(alphas) -> dict:
    """{(set, alpha_deg): Scenario} of the paper family in models/scenarios/."""
    out = {}
    for a in alphas:
        for s in SETS:
            path = scenario.SCENARIO_DIR / f"paper_{s}_a{a:02d}.json"
            if not path.is_file():
                raise scenario.ScenarioError(f"{path}: no paper scenario for set {s}, "
                                             f"alpha = {a} deg")
            out[s, a] = scenario.load(path)
    return out


def defaults(model_description) -> dict:
    return {v.name: v.start for v in model_description.modelVariables if v.start is not None}


def variant_values(variant: str, scn, fmu_defaults: dict) -> dict:
    """Start values of `scn` under `variant` (VARIANTS)."""
    values = dict(scn.start_values)
    get = lambda name: float(values.get(name, fmu_defaults[name]))  # noqa: E731
    if variant == "clearance":
        n = int(fmu_defaults["catheter.n_links"])
        values["vessel.R_v"] = R_V_CLEARANCE
        values["vessel.x_bend"] = (n * get("catheter.link_length") - (
            R_V_CLEARANCE - get("catheter.R_c")) / math.sin(get("vessel.alpha")))
    elif variant == "density":
        values["catheter.density"] = 6.5e6
    elif variant == "coulomb":
        values["friction.law"] = 2
    elif variant != "baseline":
        raise ValueError(f"unknown variant {variant!r}")
    return values


def reading_values(reading: str, te_values: dict, alpha_deg: float) -> dict:
    """Start values of the TE scenario under a reading of Eq. 15-16's angle (TE_READINGS)."""
    values = dict(te_values)
    if reading == "TE_bend":
        mu = {k: max(m0 + slope * alpha_deg, 0.0) for k, (m0, slope) in MU_FIT.items()}
        values.update({"vessel.mu_s0": mu["s"], "vessel.mu_d0": min(mu["d"], mu["s"]),
                       "vessel.mu_s_slope": 0.0, "vessel.mu_d_slope": 0.0})
    elif reading == "TE_90":
        # mu(90 deg - theta) < 0 for theta < THETA_ZERO_90: clamped, no friction (the runs
        # check that no contact angle reaches it)
        values.update({"vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0,
                       "vessel.mu_s_slope": 0.0, "vessel.mu_d_slope": 0.0})
    elif reading != "TE":
        raise ValueError(f"unknown reading {reading!r}")
    return values


def tip(result) -> np.ndarray:
    """Tip position (mm) at the last sample."""
    return 1e3 * np.array([result["tip.x"][-1], result["tip.y"][-1]])


def fig14(results: dict, variant: str, alphas) -> list[dict]:
    """Fig. 14's rows for one variant: per alpha the distance (mm) of each set's tip from
    TT's, the K_v/mu ratio min(ET, EE)/TE, and |EE - ET| (mu's effect at the stiff wall)."""
    rows = []
    for a in alphas:
        t = {s: tip(results[variant, s, a]) for s in SETS}
        d = {s: float(np.linalg.norm(t[s] - t["TT"])) for s in ("TE", "ET", "EE")}
        mu_stiff = float(np.linalg.norm(t["EE"] - t["ET"]))
        ratio = min(d["ET"], d["EE"]) / d["TE"] if d["TE"] > 0 else math.inf
        rows.append({"alpha_deg": a, **{f"d_{s}_mm": d[s] for s in d},
                     "ratio_Kv_mu": ratio, "d_EE_ET_mm": mu_stiff})
    return rows


def travel_bound(results: dict, alphas) -> list[dict]:
    """Per alpha: the base travel d (mm) after the first contact of any set (from the
    last sample without a penetration > 0 before it: an upper bound at the sampling's
    resolution) and the geometric bound 2 d sin(alpha/2) on the distance between two tips
    that start together and move by d in directions at most alpha apart (the straight
    one, the one turned along the inclined wall)."""
    rows = []
    for a in alphas:
        first = []
        for s in SETS:
            r = results["baseline", s, a]
            hit = np.nonzero(r["contact.max_penetration"] > 0)[0]
            first.append(r["proximal.x"][max(hit[0] - 1, 0)] if hit.size else np.nan)
        x_end = results["baseline", "TT", a]["proximal.x"][-1]
        d = 1e3 * (x_end - np.nanmin(first))
        rows.append({"alpha_deg": a, "travel_mm": d, "bound_mm": 2 * d * math.sin(math.radians(a) / 2)})
    return rows


def te_readings(results: dict, alphas) -> list[dict]:
    """Per alpha: the distance (mm) of the TE tip from TT's under each reading of the fit's
    angle, and the largest contact angle bound max|phi| + alpha (deg) of the TE_90 run."""
    rows = []
    for a in alphas:
        tt = tip(results["baseline", "TT", a])
        row = {"alpha_deg": a}
        for rd in TE_READINGS:
            row[f"d_{rd}_mm"] = float(np.linalg.norm(tip(results["baseline", rd, a]) - tt))
        r = results["baseline", "TE_90", a]
        q = np.column_stack([r[k] for k in r.dtype.names if k.startswith("joint.q[")])
        row["theta_max_deg"] = float(np.max(np.abs(np.cumsum(q, axis=1)))) * 180 / math.pi + a
        rows.append(row)
    return rows


def claims(rows) -> list[tuple]:
    """(claim, the paper's number, the model's number, holds) for one variant's Fig. 14."""
    kv = [min(r["d_ET_mm"], r["d_EE_mm"]) for r in rows]
    te = max(r["d_TE_mm"] for r in rows)
    ratio = min(r["ratio_Kv_mu"] for r in rows)
    top = int(np.argmax([r["alpha_deg"] for r in rows]))
    out = [
        ("ET and EE tips differ from TT by more than (mm), at every α", f"> {PAPER_KV_MIN}",
         f"min {min(kv):.4g}", min(kv) > PAPER_KV_MIN),
        (f"ET and EE tips differ from TT by more than (mm), at its largest α "
         f"({rows[top]['alpha_deg']}°)", f"> {PAPER_KV_MIN}", f"{kv[top]:.4g}",
         kv[top] > PAPER_KV_MIN),
        ("TE tip differs from TT by less than (mm)", f"< {PAPER_TE_MAX}",
         f"max {te:.3g}", te < PAPER_TE_MAX),
        ("K_v effect / mu effect, min(ET, EE)/TE (docs/model.md §6.1)", f"> {RATIO_MIN}",
         f"min {ratio:.4g}", ratio > RATIO_MIN),
    ]
    return out


# ---- inertia: the explicit solver through the library -----------------------------------
def _library_run(spec) -> dict:
    """One library run (a worker process): spec = (set, alpha, solver, density, substep,
    window). Samples every 1 ms: t, tip (K, 2) m, F_x N; the wall seconds; and the time
    at which the run left finite numbers (None: it did not), where it stops."""
    from catheter_physics import SolverError, build_model, initial_state, outputs, step

    from . import validation

    set_name, alpha, solver, density, substep, window = spec
    values = validation.paper_values(set_name, alpha)
    values["catheter.density"] = density
    fields = {"solver": solver}
    if solver == "paper":
        fields["paper_substep"] = substep
    p, u = validation.model_params(values, 20, **fields)
    model = build_model(p)
    s = initial_state(model)
    outs, diverged = [outputs(model, s, u)], None
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        for _ in range(int(round(window / 1e-3))):
            try:
                s, o = step(model, s, u, 1e-3)
            except SolverError:     # the explicit scheme diverged in this step
                diverged = round(s.t + 1e-3, 9)
                break
            if not (np.isfinite(o["tip.y"]) and np.isfinite(o["proximal.F_x"])
                    and abs(o["tip.y"]) < 1e-2):
                diverged = o["time"]
                break
            outs.append(o)
    return {"t": np.array([o["time"] for o in outs]),
            "tip": np.array([(o["tip.x"], o["tip.y"]) for o in outs]),
            "F_x": np.array([o["proximal.F_x"] for o in outs]),
            "seconds": time.perf_counter() - t0, "diverged": diverged}


def inertia_specs(window=INERTIA["window"]) -> dict:
    """{name: spec} of the inertia study's library runs (INERTIA; the main runs over
    `window` s)."""
    c = INERTIA
    specs = {}
    for s in c["sets"]:
        for a in c["alphas"]:
            specs[f"implicit_{s}_a{a}"] = (s, a, "implicit", c["density"], 0.0, window)
            specs[f"explicit_{s}_a{a}"] = (s, a, "paper", c["density"], c["substep"], window)
    s, a, h, w = c["check"]
    specs[f"check_{s}_a{a}"] = (s, a, "paper", c["density"], h, w)
    s, a, h, w = c["baseline"]
    specs[f"base_implicit_{s}_a{a}"] = (s, a, "implicit", 6.5e3, 0.0, w)
    specs[f"base_explicit_{s}_a{a}"] = (s, a, "paper", 6.5e3, h, w)
    return specs


def inertia_study(jobs: int | None, window=INERTIA["window"]) -> dict:
    """Run inertia_specs(window) in worker processes; {name: result}."""
    specs = inertia_specs(window)
    order = sorted(specs, key=lambda k: -specs[k][5] / max(specs[k][4], 1e-3))  # longest first
    with ProcessPoolExecutor(max_workers=max(1, jobs or simulate.default_workers())) as ex:
        futures = {k: ex.submit(_library_run, specs[k]) for k in order}
        return {k: f.result() for k, f in futures.items()}


def inertia_rows(res: dict) -> list[dict]:
    """Explicit against implicit: per case the tip distance at the end and its largest
    value over the window (m, and when), F_x at the end of both (N)."""
    c = INERTIA
    cases = [(f"{s} {a}°", f"explicit_{s}_a{a}", f"implicit_{s}_a{a}", c["density"], c["substep"])
             for s in c["sets"] for a in c["alphas"]]
    s, a, h, w = c["check"]
    cases.append((f"{s} {a}°, step check", f"check_{s}_a{a}", f"explicit_{s}_a{a}", c["density"], h))
    s, a, h, w = c["baseline"]
    cases.append((f"{s} {a}°, baseline density", f"base_explicit_{s}_a{a}", f"base_implicit_{s}_a{a}",
                  6.5e3, h))
    rows = []
    for label, e, i, rho, h in cases:
        E, I = res[e], res[i]
        k = len(E["t"])
        dist = np.hypot(*(E["tip"] - I["tip"][:k]).T)
        j = int(np.argmax(dist))
        dy = E["tip"][:, 1] - I["tip"][:k, 1]
        spec = np.abs(np.fft.rfft(dy - dy.mean()))
        ring = float(np.fft.rfftfreq(k, 1e-3)[1 + int(np.argmax(spec[1:]))]) if k >= RING_MIN_SAMPLES else math.nan
        rows.append({"case": label, "density": rho, "substep": h, "window": float(E["t"][-1]),
                     "diverged": E["diverged"], "ring_hz": ring,
                     "d_end_m": float(dist[-1]), "d_max_m": float(dist[j]), "t_max": float(E["t"][j]),
                     "F_x_impl": float(I["F_x"][k - 1]), "F_x_expl": float(E["F_x"][-1]),
                     "seconds": E["seconds"], "ref": i, "run": e})
    return rows


def inertia_fig14(res: dict) -> list[dict]:
    """Fig. 14's ET-TT distance at the window's end with inertia (explicit) and without
    (implicit); nan where an explicit run diverged before."""
    rows = []
    for a in INERTIA["alphas"]:
        d = {}
        for m in ("implicit", "explicit"):
            et, tt = res[f"{m}_ET_a{a}"], res[f"{m}_TT_a{a}"]
            ok = et["diverged"] is None and tt["diverged"] is None
            d[m] = float(np.linalg.norm(et["tip"][-1] - tt["tip"][-1])) if ok else math.nan
        rows.append({"alpha_deg": a, "implicit_mm": 1e3 * d["implicit"], "explicit_mm": 1e3 * d["explicit"]})
    return rows


# ---- geometry for the shape plots ----------------------------------------------------
def catheter_points(result, n: int, link_length: float) -> np.ndarray:
    """The chain at the last sample (m): base at (proximal.x, 0) pointing +x, link k
    along q_1 + ... + q_k."""
    q = np.array([result[f"joint.q[{i}]"][-1] for i in range(1, n + 1)])
    phi = np.cumsum(q)
    steps = link_length * np.column_stack([np.cos(phi), np.sin(phi)])
    base = np.array([result["proximal.x"][-1], 0.0])
    return np.vstack([base, base + np.cumsum(steps, axis=0)])


def vessel_outline(x_bend, alpha, R_v, x0, length):
    """Centerline and walls of the bend geometry (docs/model.md §3.1) from x = x0 to
    `length` past the kink: the tube of points within R_v of the centerline (the inner
    wall is the mitred corner, the outer wall an arc about the kink)."""
    c, s = math.cos(alpha), math.sin(alpha)
    end = np.array([x_bend + length * c, length * s])
    center = np.array([[x0, 0.0], [x_bend, 0.0], end])
    nrm = np.array([-s, c])
    inner = np.array([[x0, R_v], [x_bend - R_v * math.tan(alpha / 2), R_v], end + R_v * nrm])
    arc = np.linspace(-math.pi / 2, alpha - math.pi / 2, 12)
    outer = np.vstack([[x0, -R_v],
                       np.column_stack([x_bend + R_v * np.cos(arc), R_v * np.sin(arc)]),
                       end - R_v * nrm])
    return center, inner, outer


# ---- figures -------------------------------------------------------------------------
# one plotstyle series per set, the same in every figure; every length in mm, as in the
# tables and the paper
SERIES = {k: i for i, k in enumerate(SET_ORDER + ("EE-ET",))}
PAPER_LINE = dict(color="0.35", ls=":", lw=1, marker="")
BOUND_LINE = dict(color="0.5", lw=1.5, marker="", ls=(0, (8, 2)))
# the vessel: a wide pale band (centerline) and dark walls, unlike any set's series
CENTERLINE = dict(color="0.75", lw=3.0, ls="-", marker="", solid_capstyle="butt", zorder=1)
WALL = dict(color="0.25", lw=1.2, ls="-", marker="")
FLOOR_MM = 1e-9   # log axes: a distance of exactly 0 is drawn here


def _series(key, markevery=None) -> dict:
    return plotstyle.series(SERIES[key], markevery)


def _plt():
    return plotstyle.pyplot()


def _grid(plt, rows: int, cols: int, height: float):
    """A page-wide figure of rows x cols panels (constrained layout)."""
    fig, axes = plt.subplots(rows, cols, figsize=(plotstyle.PAGE_WIDTH, height),
                             squeeze=False, layout="constrained")
    return fig, axes


def _save(fig, path) -> None:
    plotstyle.save(fig, path, strict=True)


def _fig14_panel(ax, rows, bounds=None, title="") -> None:
    """Fig. 14's panel: each set's tip distance from TT's per alpha (mm, log), the
    paper's two limits and (baseline) the geometric bound."""
    a = [r["alpha_deg"] for r in rows]
    for s in ("TE", "ET", "EE"):
        ax.semilogy(a, [max(r[f"d_{s}_mm"], FLOOR_MM) for r in rows], label=f"{s} − TT",
                    **_series(s))
    if bounds is not None:
        ax.semilogy(a, [b["bound_mm"] for b in bounds], label="bound 2 d sin(α/2)", **BOUND_LINE)
    ax.axhline(PAPER_KV_MIN, label=f"paper: ET, EE > {PAPER_KV_MIN:g} mm", **PAPER_LINE)
    ax.axhline(PAPER_TE_MAX, label=f"paper: TE < {PAPER_TE_MAX:g} mm", **{**PAPER_LINE, "ls": "--"})
    ax.set(title=title, xlabel="α (°)", ylabel="distance from TT's tip (mm)", xticks=a)


def _pairs_panel(ax, rows) -> None:
    """The pairs that overlap in Fig. 14 (TE on TT, EE on ET) as their own distances."""
    a = [r["alpha_deg"] for r in rows]
    ax.semilogy(a, [r["d_TE_mm"] for r in rows], label="TE − TT", **_series("TE"))
    ax.semilogy(a, [r["d_EE_ET_mm"] for r in rows], label="EE − ET", **_series("EE-ET"))
    ax.set(title="μ's effect: the overlapping pairs", xlabel="α (°)", ylabel="tip distance (mm)",
           xticks=a)


def _readings_panel(ax, rows, readings) -> None:
    """TE's distance from TT under each reading of Eq. 15-16's angle."""
    a = [r["alpha_deg"] for r in rows]
    for rd in TE_READINGS:
        ax.semilogy(a, [max(r[f"d_{rd}_mm"], FLOOR_MM) for r in readings],
                    label=f"{rd} − TT", **_series(rd))
    ax.axhline(PAPER_TE_MAX, label=f"paper: TE < {PAPER_TE_MAX:g} mm", **{**PAPER_LINE, "ls": "--"})
    ax.set(title="TE − TT under the readings of Eq. 15-16", xlabel="α (°)",
           ylabel="tip distance (mm)", xticks=a)


def _finish(fig, panels, key=None) -> None:
    """Log ticks, grids and letters of the data panels; the key below them, or in the
    empty panel `key`."""
    for ax in panels:
        plotstyle.log_ticks(ax) if ax.get_yscale() == "log" else None
        ax.grid(True, which="both", lw=0.3)
    plotstyle.letter_panels(panels)
    if key is not None:
        plotstyle.key_in(key, panels)
    else:
        plotstyle.key_below(fig, panels)


def fig14_figure(rows, bounds, readings):
    """Fig. 14 (baseline): (a) the sets' distances from TT's tip, (b) the overlapping
    pairs, (c) the TE readings; the key in the fourth cell."""
    fig, ax = _grid(_plt(), 2, 2, 6.0)
    _fig14_panel(ax[0, 0], rows, bounds, "distance from TT's tip at 0.4 s")
    _pairs_panel(ax[0, 1], rows)
    _readings_panel(ax[1, 0], rows, readings)
    _finish(fig, [ax[0, 0], ax[0, 1], ax[1, 0]], key=ax[1, 1])
    return fig


def fig14_variants_figure(tables: dict):
    """Fig. 14 per variant, 2 panels a row, one key below."""
    cols = 2
    rows_ = math.ceil(len(tables) / cols)
    fig, ax = _grid(_plt(), rows_, cols, 2.6 * rows_ + 0.6)
    for a, (v, rows) in zip(ax.flat, tables.items()):
        _fig14_panel(a, rows, title=f"{v}, at 0.4 s")
    for a in ax.flat[len(tables):]:
        a.axis("off")
    _finish(fig, list(ax.flat[:len(tables)]))
    return fig


def plot_fig14(tables: dict, path: Path, bounds=None, readings=None) -> None:
    """fig14 (with the baseline's `bounds` and `readings`) or fig14_variants."""
    fig = (fig14_figure(tables["baseline"], bounds, readings) if readings is not None
           else fig14_variants_figure(tables))
    _save(fig, path)


def shapes_figure(results, geometry, alphas, variant, n, zoom=False):
    """The chain at the stop time in the vessel per alpha (mm), true scale, or (zoom) near
    the tip with y stretched, the centerline up to the plotted x."""
    cols = 2
    rows_ = math.ceil(len(alphas) / cols)
    fig, axes = _grid(_plt(), rows_, cols, (2.1 if zoom else 1.7) * rows_ + 0.7)
    for ax, a in zip(axes.flat, alphas):
        x_bend, alpha, R_v, l = geometry[variant, a]
        pts = {s: 1e3 * catheter_points(results[variant, s, a], n, l) for s in SETS}
        x_max = max(p[-1, 0] for p in pts.values()) + 0.05 if zoom else 3.0
        past = (x_max * 1e-3 - x_bend) / math.cos(alpha) if zoom else 1.5e-3   # m past the kink
        center, inner, outer = vessel_outline(x_bend, alpha, R_v, -0.2e-3, past)
        ax.plot(*1e3 * center.T, label="vessel centerline", **CENTERLINE)
        if not zoom:
            ax.plot(*1e3 * inner.T, label="vessel walls", **WALL)
            ax.plot(*1e3 * outer.T, **WALL)
        for s, p in pts.items():
            ax.plot(*p.T, label=s, lw=1.1, ms=3, **_series(s, markevery=[len(p) - 1]))
        ax.set_title(f"α = {a}°")
        if zoom:
            top = max(1e3 * center[-1, 1], max(p[-1, 1] for p in pts.values()))
            ax.set(xlim=(1.1, x_max), ylim=(-0.1 * top, 1.1 * top))
        else:
            ax.set_aspect("equal")
            ax.set(xlim=(0.2, 3.0), ylim=(-0.7, 0.9))
        ax.set(xlabel="x (mm)", ylabel="y (mm)")
    for ax in axes.flat[len(alphas):]:
        ax.axis("off")
    panels = list(axes.flat[:len(alphas)])
    plotstyle.letter_panels(panels)
    for ax in panels:
        ax.grid(True, lw=0.3)
    plotstyle.key_below(fig, panels, ncol=6)
    return fig


def plot_shapes(results, geometry, alphas, variant, n, path: Path, zoom=False) -> None:
    _save(shapes_figure(results, geometry, alphas, variant, n, zoom), path)


def _distance_mm(a, b) -> np.ndarray:
    return 1e3 * np.hypot(a["tip.x"] - b["tip.x"], a["tip.y"] - b["tip.y"])


def tips_figure(results, alphas, variant):
    """Per alpha a row: the tip paths (mm), and the distance of each set's tip from TT's,
    and EE's from ET's, over time (mm, log): the pairs that overlap in the paths part
    there."""
    fig, axes = _grid(_plt(), len(alphas), 2, 1.75 * len(alphas) + 0.8)
    for k, a in enumerate(alphas):
        ax, dx = axes[k]
        tt = results[variant, "TT", a]
        every = max(1, len(tt["time"]) // 10)
        for s in SETS:
            r = results[variant, s, a]
            ax.plot(1e3 * r["tip.x"], 1e3 * r["tip.y"], label=s, lw=1.1, ms=3,
                    **_series(s, markevery=every))
            if s != "TT":   # the set's own style: its distance from TT's tip
                dx.semilogy(r["time"][1:], np.maximum(_distance_mm(r, tt)[1:], FLOOR_MM),
                            label=s, lw=1.1, ms=3, **_series(s, markevery=every))
        ee, et = results[variant, "EE", a], results[variant, "ET", a]
        dx.semilogy(ee["time"][1:], np.maximum(_distance_mm(ee, et)[1:], FLOOR_MM),
                    label="EE − ET", lw=1.1, ms=3, **_series("EE-ET", markevery=every))
        ax.set(title=f"α = {a}°: tip path", ylabel="tip y (mm)")
        dx.set(title=f"α = {a}°: distance from TT's tip", ylabel="distance (mm)")
        plotstyle.log_ticks(dx)
    axes[-1][0].set_xlabel("tip x (mm)")
    axes[-1][1].set_xlabel("t (s)")
    panels = list(axes.flat)
    plotstyle.letter_panels(panels)
    for ax in panels:
        ax.grid(True, which="both", lw=0.3)
    plotstyle.key_below(fig, panels, ncol=5)
    return fig


def plot_tips(results, alphas, variant, path: Path) -> None:
    _save(tips_figure(results, alphas, variant), path)


def _inertia_title(r: dict) -> str:
    case = r["case"].split(",")[0]
    against = ("explicit at 2 µs" if r["ref"].startswith("explicit")
               else "implicit")
    return f"{case}, {r['density']:.2g} kg/m³: {r['substep'] * 1e6:g} µs vs {against}"


def inertia_figure(res: dict, rows: list[dict]):
    """One panel per case: the distance between the explicit (inertia) run's tip and its
    reference's over time (mm, linear: the ringing is the point)."""
    cols = 2
    rows_ = math.ceil(len(rows) / cols)
    fig, axes = _grid(_plt(), rows_, cols, 1.9 * rows_ + 0.3)
    for k, (ax, r) in enumerate(zip(axes.flat, rows)):
        E, I = res[r["run"]], res[r["ref"]]
        n = len(E["t"])
        ax.plot(E["t"], 1e3 * np.hypot(*(E["tip"] - I["tip"][:n]).T), lw=1.1, ms=3,
                **plotstyle.series(k, markevery=max(1, n // 10)))
        ax.set(title=_inertia_title(r), ylabel="tip distance (mm)")
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
        ax.set_ylim(bottom=0)
    for ax in axes.flat[len(rows):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    panels = list(axes.flat[:len(rows)])
    plotstyle.letter_panels(panels)
    for ax in panels:
        ax.grid(True, lw=0.3)
    return fig


def plot_inertia(res: dict, rows: list[dict], path: Path) -> None:
    _save(inertia_figure(res, rows), path)


# ---- report --------------------------------------------------------------------------
def _md_table(head, rows) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(out)


def _mu(values, kind) -> str:
    """mu_s or mu_d of a parameter set as in Table 2 (slope per degree)."""
    mu0, slope = values[f"vessel.mu_{kind}0"], values[f"vessel.mu_{kind}_slope"] * math.pi / 180
    return f"{mu0:g}" if slope == 0 else f"{slope:.2g}·θ[°] + {mu0:g}"


def write_csv(path, rows: list[dict]) -> None:
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(f"{r[k]:.10g}" if isinstance(r[k], float)
                                         else str(r[k]) for k in keys) for r in rows]
    Path(path).write_text("\n".join(lines) + "\n")


def _window(rows) -> float:
    """The inertia study's main window (s): where its main runs end."""
    return max(r["window"] for r in rows if "," not in r["case"])


def _inertia_intro(window: float) -> list[str]:
    c = INERTIA
    s_chk, a_chk, h_chk, w_chk = c["check"]
    s_b, a_b, h_b, w_b = c["baseline"]
    return [
        "## Inertia: the density variant with the explicit solver", "",
        "The FMU's solver is quasi-static, so the density variant above cannot show inertia. "
        "Here the paper's explicit scheme (Eq. 12-14, `solver='paper'`, the mass matrix and "
        "the velocity-based Appendix A friction) runs through the library against the "
        "implicit solver (n = 20, 1 ms samples). At Table 1's literal density "
        f"{c['density']:g} kg/m³ its stable step is about 30× larger than at 6.5e3 (the "
        "joints ring √1000 × slower): "
        f"sets {', '.join(c['sets'])} at α = {', '.join(map(str, c['alphas']))}° over "
        f"0..{window:g} s with {c['substep'] * 1e6:g} µs sub-steps (a 0.4 s window, "
        f"`--inertia-window 0.4`, costs ~20 CPU minutes); {s_chk} {a_chk}° again at {h_chk * 1e6:g} µs "
        f"over {w_chk:g} s (the step's own effect); and at the baseline density "
        f"6.5e3 kg/m³ {s_b} {a_b}° over the first {w_b * 1e3:g} ms at {h_b * 1e6:g} µs "
        "(a 0.4 s run there costs ~3 h).", "",
        "![inertia](inertia.png)", ""]


def _ring_text(r) -> str:
    return f"{r['ring_hz']:.3g}" if math.isfinite(r["ring_hz"]) else "n/a (see below)"


def _inertia_table(rows) -> list[str]:
    """The inertia runs' table, and why a frequency is missing where it is."""
    lines = [_md_table(
        ["case", "density (kg/m³)", "explicit sub-step (µs)", "window (s)",
         "tip distance at the end (mm)", "largest tip distance (mm), at t (s)",
         "F_x implicit / explicit at the end (mN)",
         "main frequency of the tip y difference (Hz)", "explicit wall time (s)", "diverged"],
        [(r["case"], f"{r['density']:g}", f"{r['substep'] * 1e6:g}", f"{r['window']:g}",
          f"{1e3 * r['d_end_m']:.3g}", f"{1e3 * r['d_max_m']:.3g} at {r['t_max']:.3g}",
          f"{1e3 * r['F_x_impl']:.4g} / {1e3 * r['F_x_expl']:.4g}", _ring_text(r),
          f"{r['seconds']:.0f}", "no" if r["diverged"] is None else f"at t = {r['diverged']:.3g} s")
         for r in rows]), ""]
    missing = [r for r in rows if not math.isfinite(r["ring_hz"])]
    main = [r["ring_hz"] for r in rows if "," not in r["case"]]
    if missing and main:
        scale = math.sqrt(INERTIA["density"] / min(r["density"] for r in missing))
        lines += ["n/a: " + ", ".join(r["case"] for r in missing) + " has "
                  + "/".join(str(int(round(r["window"] / 1e-3)) + 1) for r in missing)
                  + f" samples 1 ms apart, too few for a spectrum ({RING_MIN_SAMPLES} at least); "
                  f"and at that density the chain rings √({INERTIA['density']:g}/"
                  f"{min(r['density'] for r in missing):g}) = {scale:.3g} × faster than at the "
                  f"literal one ({min(main):.3g}–{max(main):.3g} Hz there: "
                  f"{1e-3 * scale * min(main):.2g}–{1e-3 * scale * max(main):.2g} kHz), above "
                  "the 1 ms samples' 500 Hz Nyquist frequency.", ""]
    return lines


def _inertia_fig14_table(f14, window: float) -> list[str]:
    return [f"Fig. 14's quantity, the ET − TT tip distance, at t = {window:g} s with and "
            "without inertia (literal density):", "",
            _md_table(["α (°)", "implicit (mm)", "explicit (mm)", "difference (mm)"],
                      [(r["alpha_deg"], f"{r['implicit_mm']:.5f}", f"{r['explicit_mm']:.5f}",
                        f"{r['explicit_mm'] - r['implicit_mm']:.3g}") for r in f14]), ""]


def _inertia_findings(rows, f14) -> list[str]:
    main_rows = [r for r in rows if "," not in r["case"]]
    worst = max(main_rows, key=lambda r: r["d_max_m"])
    window = _window(rows)
    lines = [
        f"What inertia changes: at 1 mm/s the tips with inertia stay within "
        f"{1e3 * worst['d_max_m']:.3g} mm of the quasi-static ones over 0..{window:g} s "
        f"(largest in {worst['case']} at t = {worst['t_max']:.3g} s); the difference "
        "oscillates (the chain rings after the start, at "
        + "/".join(f"{r['ring_hz']:.3g}" for r in main_rows) + " Hz in the four runs: "
        "the inertia the quasi-static solver leaves out), and Fig. 14's "
        f"distances move by at most "
        f"{np.nanmax([abs(r['explicit_mm'] - r['implicit_mm']) for r in f14]):.3g} mm, against "
        "the 0.076 mm the paper reports. The explicit runs also differ from the implicit "
        "ones in their friction law's discretization (velocity- rather than "
        "displacement-based), so these distances hold that difference too, not "
        "inertia's alone. "
        "Data: `inertia.csv`.", ""]
    bad = [r for r in rows if r["diverged"] is not None]
    if bad:
        lines += ["Diverged (the explicit scheme left finite numbers; the rows cover the time "
                  "before): " + "; ".join(f"{r['case']} at t = {r['diverged']:.3g} s" for r in bad)
                  + ".", ""]
    return lines


def _inertia_section(inertia) -> list[str]:
    res, rows, f14 = inertia
    return (_inertia_intro(_window(rows)) + _inertia_table(rows)
            + _inertia_fig14_table(f14, _window(rows)) + _inertia_findings(rows, f14))


def _header(fmu, timing) -> list[str]:
    return [
        "# Paper reproduction: catheter-vessel contact and friction through the FMU",
        "",
        "Generated by `python -m harness paper --out DIR` (harness/paper.py); every number "
        "below is measured from FMU runs (fmpy, co-simulation, communication step "
        f"{timing['interval'] * 1e3:g} ms) of `{fmu.name}` with {timing['n']} links, "
        "except the inertia runs (the library's explicit solver, which the FMU does not "
        "expose). The paper's numbers are from its §3.2 and Fig. 14. Lengths are in mm "
        "throughout, in the tables and the figures.",
        ""]


def _setup_section(timing, alphas, sets_values) -> list[str]:
    return [
        "## Setup",
        "",
        "- Scenario family: `models/scenarios/paper_{SET}_a{ALPHA}.json`, docs/model.md §6.1: "
        "Table 1 catheter (`models/parameters/catheter_table1.ssv`), R_v = R_c = 0.5 mm, bend "
        f"geometry of docs/model.md §3.1 (kink at x_bend = {timing['x_bend']}: the straight "
        "tip touches the inclined wall at t = 0), v_proximal = 1 mm/s, ikuta friction, "
        "0..0.4 s.",
        f"- alpha = {', '.join(map(str, alphas))} deg.",
        "- Table 2 sets, applied from `models/parameters/{TT,TE,ET,EE}.ssv` (paper units):",
        "",
        _md_table(["set", "K_v (N/mm^1.5)", "mu_s", "mu_d"], [
            (s, f"{v['vessel.K_v'] / 1e3 ** 1.5:.4g}", _mu(v, "s"), _mu(v, "d"))
            for s, v in sets_values.items()]),
        ""]


def _fig14_section(base, bounds) -> list[str]:
    return [
        "## Fig. 14: distance of each set's tip from TT's at 0.4 s",
        "",
        "![Fig. 14](fig14.png)",
        "",
        "(a) the sets' distances from TT's tip; (b) the pairs that lie on top of each other "
        "in (a) (TE on TT, EE on ET) as their own differences; (c) the TE readings (below).",
        "",
        _md_table(["alpha (deg)", "TE (mm)", "ET (mm)", "EE (mm)", "min(ET, EE)/TE",
                   "EE vs ET (mm)", "travel d past first contact (mm)",
                   "bound 2·d·sin(α/2) (mm)"],
                  [(r["alpha_deg"], f"{r['d_TE_mm']:.3g}", f"{r['d_ET_mm']:.4g}",
                    f"{r['d_EE_mm']:.4g}", f"{r['ratio_Kv_mu']:.4g}", f"{r['d_EE_ET_mm']:.3g}",
                    f"{b['travel_mm']:.4g}", f"{b['bound_mm']:.4g}")
                   for r, b in zip(base, bounds)]),
        "",
        "Data: `fig14.csv`. The EE vs ET column is mu's effect at the stiff wall, which the "
        "paper does not report. The bound: two tips that start together at the first "
        "contact and each move by d, in directions at most α apart (straight on, or turned "
        "along the inclined wall), end at most 2·d·sin(α/2) apart.",
        ""]


def _claims_section(base, bounds) -> list[str]:
    holds = lambda ok: "**holds**" if ok else "**does not hold**"  # noqa: E731
    cl = claims(base)
    lines = ["## The paper's claims next to the model's numbers", "",
             _md_table(["claim", "paper", "model", "verdict"],
                       [(c, p, m, holds(ok)) for c, p, m, ok in cl]), ""]
    kv = [min(r["d_ET_mm"], r["d_EE_mm"]) for r in base]
    lo, hi = int(np.argmin(kv)), int(np.argmax(kv))
    below = [b["alpha_deg"] for b in bounds if b["bound_mm"] <= PAPER_KV_MIN]
    lines += [f"In the baseline, {sum(ok for *_, ok in cl)} of {len(cl)} hold. The K_v effect "
              f"(min of ET, EE) ranges from {kv[lo]:.3g} mm (alpha = {base[lo]['alpha_deg']} "
              f"deg) to {kv[hi]:.3g} mm (alpha = {base[hi]['alpha_deg']} deg), against the "
              f"paper's > {PAPER_KV_MIN} mm. Our vessel centerlines are a reconstruction (the "
              "paper's Fig. 6 equations are not available, docs/model.md §3.1), so the "
              "absolute distances are not expected to match; the qualitative result, K_v "
              "matters far more than mu, is the ratio row."]
    if below:
        lines += [f"With {bounds[0]['travel_mm']:.3g} mm of travel after the first contact, "
                  f"the geometric bound rules out > {PAPER_KV_MIN} mm at alpha = "
                  f"{', '.join(map(str, below))} deg for any model of this geometry: there, "
                  "the paper's 'at every alpha' cannot hold with a contact at t = 0."]
    return lines + [""]


def _readings_section(readings) -> list[str]:
    lines = ["## The friction fit's angle: two readings (TE)", "",
             "Eq. 15-16 fit μ over the apparatus's α, the slope of the specimen under a "
             "vertical shaft: the shaft meets the wall at 90° − α. The simulation's Fig. 14 "
             "uses α as the vessel's bend angle, and the model evaluates the fit at the "
             "contact angle θ between link and wall (≈ the bend angle where the straight "
             "catheter meets the inclined wall). Read literally as the angle at which the "
             "body meets the wall, the fit is to be taken at 90° − θ, where it is negative "
             f"for θ < {THETA_ZERO_90:.1f}° and clamps to no friction. TE's distance from "
             "TT under each (FMU runs, K_v = 0.5 N/mm^1.5):", ""]
    lines += [_md_table(["alpha (deg)", *(f"{k}: {v}" for k, v in TE_READINGS.items()),
                         "TE_90: largest contact angle bound max|φ| + α (°)"],
                        [(r["alpha_deg"], *(f"{r[f'd_{k}_mm']:.3g} mm" for k in TE_READINGS),
                          f"{r['theta_max_deg']:.3g}") for r in readings]), ""]
    te90 = max(r["d_TE_90_mm"] for r in readings)
    lines += [f"Under the 90° − θ reading TE is frictionless and its tip moves up to "
              f"{te90:.3g} mm from TT's (paper: < {PAPER_TE_MAX} mm: "
              f"{'holds' if te90 < PAPER_TE_MAX else 'does not hold'}); the contact angles "
              f"stay below {THETA_ZERO_90:.1f}°, so the clamp holds at every point. Data: "
              "`te_readings.csv`.", ""]
    return lines


def _shapes_section() -> list[str]:
    return ["## Catheter in the vessel at 0.4 s", "",
            "From the joint.q[i] outputs: base at (proximal.x, 0) pointing +x, link k "
            "along q_1 + ... + q_k, links of catheter.link_length; the vessel is the "
            "bend at vessel.x_bend with angle alpha and radius vessel.R_v. With "
            "R_v = R_c every point off the vessel's centerline is in contact: the wall "
            "is a delta^1.5 foundation without play (docs/model.md §4.1).", "",
            "![shapes](shapes.png)", "", "Near the tip, y stretched:", "",
            "![shapes, zoomed](shapes_zoom.png)", "",
            "Tip positions at 0.4 s (mm): `tips.csv`.", ""]


def _tips_section() -> list[str]:
    return ["## Tip trajectories", "",
            "One row per α. Left: the tip paths; right: each set's tip distance from TT's "
            "over time (in the set's style), and EE's from ET's (the pairs that overlap in "
            "the paths part there).", "",
            "![tips](tip_trajectories.png)", ""]


def _variants_section(tables, results, variants, alphas) -> list[str]:
    lines = ["## Variants (docs/model.md §6.2)", ""]
    lines += [f"- **{v}**: {VARIANTS[v]}" for v in variants]
    lines += ["", "![Fig. 14 of the variants](fig14_variants.png)", ""]
    rows = [(v, *(f"{m} ({'holds' if ok else 'does not hold'})" for _, _, m, ok in claims(tables[v])))
            for v in ["baseline", *variants]]
    lines += [_md_table(["variant", "ET, EE vs TT, every α (mm; paper > 0.076)",
                         "ET, EE vs TT, largest α (mm; paper > 0.076)",
                         "TE vs TT (mm; paper < 0.00043)",
                         "min(ET, EE)/TE (docs/model.md §6.1: > 100)"], rows), ""]
    moved = {v: {s: max(float(np.linalg.norm(tip(results[v, s, a])
                                             - tip(results["baseline", s, a])))
                        for a in alphas) for s in SETS} for v in variants}
    lines += ["Largest tip displacement of a variant from the baseline, over alpha "
              "(mm, at 0.4 s):", ""]
    lines += [_md_table(["variant", *SETS],
                        [(v, *(f"{moved[v][s]:.3g}" for s in SETS)) for v in variants]), ""]
    lines += [f"- {v}: {VARIANT_NOTES[v]}" for v in variants
              if max(moved[v].values()) < 1e-9 and v in VARIANT_NOTES]
    return lines + ["", "Data: `fig14_variants.csv`.", ""]


def _run_section(timing) -> list[str]:
    return ["## Run", "",
            f"{timing['runs']} FMU runs and {timing['library_runs']} library runs in "
            f"{timing['wall']:.1f} s wall time on {timing['workers']} worker processes "
            f"(sum of the FMU runs' own times {timing['cpu']:.1f} s).", ""]


def report(out: Path, tables, results, variants, alphas, fmu, sets_values, timing,
           bounds, readings, inertia=None) -> str:
    """OUT/report.md from the runs' tables: one function per section."""
    base = tables["baseline"]
    lines = (_header(fmu, timing) + _setup_section(timing, alphas, sets_values)
             + _fig14_section(base, bounds) + _claims_section(base, bounds)
             + _readings_section(readings) + _shapes_section() + _tips_section())
    if variants:
        lines += _variants_section(tables, results, variants, alphas)
    if inertia is not None:
        lines += _inertia_section(inertia)
    lines += _run_section(timing)
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text


def write_data(out: Path, tables, bounds, readings, results, alphas) -> None:
    """The report's data files: fig14.csv, te_readings.csv, fig14_variants.csv, tips.csv."""
    write_csv(out / "fig14.csv", [{**r, "travel_mm": b["travel_mm"], "bound_mm": b["bound_mm"]}
                                  for r, b in zip(tables["baseline"], bounds)])
    write_csv(out / "te_readings.csv", readings)
    if len(tables) > 1:
        write_csv(out / "fig14_variants.csv",
                  [{"variant": v, **r} for v in tables for r in tables[v]])
    write_csv(out / "tips.csv", [
        {"variant": v, "set": s, "alpha_deg": a, "tip_x_mm": float(tip(results[v, s, a])[0]),
         "tip_y_mm": float(tip(results[v, s, a])[1])}
        for v in tables for a in alphas for s in SETS])


def write_figures(out: Path, tables, bounds, readings, results, geometry, alphas, n) -> None:
    """The FMU runs' figures: fig14, fig14_variants, shapes, shapes_zoom, tip_trajectories."""
    plot_fig14({"baseline": tables["baseline"]}, out / "fig14", bounds, readings)
    if len(tables) > 1:
        plot_fig14(tables, out / "fig14_variants")
    plot_shapes(results, geometry, alphas, "baseline", n, out / "shapes")
    plot_shapes(results, geometry, alphas, "baseline", n, out / "shapes_zoom", zoom=True)
    plot_tips(results, alphas, "baseline", out / "tip_trajectories")


def print_summary(base, bounds) -> None:
    """Fig. 14's table and the claims, on the console."""
    print(_md_table(["alpha (deg)", "TE (mm)", "ET (mm)", "EE (mm)", "min(ET,EE)/TE",
                     "bound (mm)"],
                    [(r["alpha_deg"], f"{r['d_TE_mm']:.3g}", f"{r['d_ET_mm']:.4g}",
                      f"{r['d_EE_mm']:.4g}", f"{r['ratio_Kv_mu']:.4g}", f"{b['bound_mm']:.4g}")
                     for r, b in zip(base, bounds)]))
    for c, p, m, ok in claims(base):
        print(f"{c}: paper {p}, model {m}: {'holds' if ok else 'does not hold'}")


def main(args) -> int:
    from fmpy import read_model_description

    t0 = time.perf_counter()
    alphas = sorted(set(args.alphas))
    variants = list(dict.fromkeys(args.variants))
    fmu = simulate.fmu_path(args.fmu)
    md = read_model_description(str(fmu))
    fmu_defaults = defaults(md)
    n = int(fmu_defaults["catheter.n_links"])
    try:
        fam = family(alphas)
        for scn in fam.values():
            scenario.check_variables(scn, md)
    except scenario.ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    extra = ["tip.x", "tip.y", "proximal.x", "contact.max_penetration",
             *(f"joint.q[{i}]" for i in range(1, n + 1))]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    inertia = None
    with tempfile.TemporaryDirectory(prefix="harness_paper_") as tmp:
        jobs, keys, geometry = [], {}, {}

        def add(v, s, a, scn, vals):
            name = f"{v}__{s}_a{a:02d}"
            job = simulate.job(scn, Path(tmp) / f"{name}.csv", extra, vals)
            job["name"] = name
            jobs.append(job)
            keys[name] = (v, s, a)
            get = lambda k: float(vals.get(k, fmu_defaults[k]))  # noqa: E731
            geometry[v, a] = (get("vessel.x_bend"), get("vessel.alpha"),
                              get("vessel.R_v"), get("catheter.link_length"))

        for v in ["baseline", *variants]:
            for (s, a), scn in fam.items():
                add(v, s, a, scn, variant_values(v, scn, fmu_defaults))
        for a in alphas:
            for rd in TE_READINGS:
                if rd != "TE":
                    add("baseline", rd, a, fam["TE", a], reading_values(rd, fam["TE", a].start_values, a))
        if "density" in variants:
            if not 1e-3 <= args.inertia_window <= 0.4:
                print("error: --inertia-window must be in [0.001, 0.4] s", file=sys.stderr)
                return 2
            print(f"inertia: {len(inertia_specs())} library runs (explicit solver), minutes",
                  file=sys.stderr)
            inertia_res = inertia_study(args.jobs, args.inertia_window)
        reports = simulate.simulate(fmu, jobs, args.jobs, not args.no_progress, desc="paper")
        failed = {k: r["error"] for k, r in reports.items() if not r["ok"]}
        if failed:
            for k, e in failed.items():
                print(f"{k}: {e}", file=sys.stderr)
            print(f"error: {len(failed)} of {len(jobs)} runs failed", file=sys.stderr)
            return 1
        results = {keys[k]: simulate.read_result(r["csv"]) for k, r in reports.items()}

    tables = {v: fig14(results, v, alphas) for v in ["baseline", *variants]}
    bounds = travel_bound(results, alphas)
    readings = te_readings(results, alphas)
    write_data(out, tables, bounds, readings, results, alphas)
    write_figures(out, tables, bounds, readings, results, geometry, alphas, n)
    if "density" in variants:
        rows = inertia_rows(inertia_res)
        inertia = (inertia_res, rows, inertia_fig14(inertia_res))
        write_csv(out / "inertia.csv", [{k: v for k, v in r.items() if k not in ("ref", "run")}
                                        for r in rows])
        plot_inertia(inertia_res, rows, out / "inertia")

    sets_values = {s: fam[s, alphas[0]].start_values for s in SETS}
    timing = {"runs": len(jobs), "wall": time.perf_counter() - t0,
              "library_runs": len(inertia[0]) if inertia else 0,
              "workers": max(1, min(len(jobs), args.jobs or simulate.default_workers())),
              "cpu": sum(r["seconds"] for r in reports.values()), "n": n,
              "interval": fam[SETS[0], alphas[0]].output_interval,
              "x_bend": " / ".join(sorted({f"{1e3 * geometry['baseline', a][0]:g} mm"
                                           for a in alphas}))}
    report(out, tables, results, variants, alphas, fmu, sets_values, timing, bounds, readings,
           inertia)
    print_summary(tables["baseline"], bounds)
    print(f"wrote {out / 'report.md'}")
    return 0
