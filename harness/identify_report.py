"""Report of a friction-apparatus reduction (`identify`): plots like the paper's Figs. 7-11 and
13, report.md with the per-trial table, the fits, the comparison with the paper's numbers and
the check that those numbers cannot hold together under Eqs. 1-5.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import plotstyle

plt = plotstyle.pyplot()   # matplotlib (an extra) at import: a missing one fails before the reduction

from .apparatus import noise_text
from .identify import (D_WINDOW_MM, K_N_PER_MM, L_MM, displacements, fmu_values, hertz_K_v,
                       reduce_samples, FMU_UNITS)

# What the paper reports (3.1, Figs. 7-13, Eqs. 15-16), paper units
PAPER = {"K_v": 32.0, "mu_s_line": (0.144, -0.0047), "mu_d_line": (0.094, -0.0034),
         "mu_s_max": (0.13, 12.0), "mu_s_min": (0.015, 20.0), "mu_d_mean": 0.046,
         "d_n": 0.38, "d_t_max": (0.36, 20.0)}


def paper_consistency(alphas, K_v=PAPER["K_v"], d_n=PAPER["d_n"], d_t_max=PAPER["d_t_max"][0],
                      mu_d_line=PAPER["mu_d_line"], y_window=D_WINDOW_MM) -> list[dict]:
    """Per alpha: what Eqs. 1-5 (and the ball's balance whose normal part is Eq. 1) require
    for the paper's d_n, d_t and mu together.

    Eq. 1 is the normal component of the ball's balance under F_a (vertical) and F_s
    (horizontal); its tangential component is F_v = F_a sin a - F_s cos a, so
    mu = tan a - F_s / (F_n cos a). At d_n = 0.38 mm, F_n = K_v d_n^1.5 (Eq. 6).
    - Sliding at the paper's mu_d needs F_s = F_n cos a (tan a - mu_d), i.e.
      theta = atan(F_s / (L k)) (Eq. 2); Eq. 4 then gives the descent y that keeps
      d_n = 0.38 mm and Eq. 5 the d_t.
    - Conversely |d_t| <= 0.36 mm with y >= 0 bounds theta (Eq. 5 at y = 0), hence F_s,
      hence mu >= mu_min.
    - Within the paper's window y <= 0.2 mm, Eq. 4 gives d_n <= y cos a for theta >= 0; reaching
      0.38 mm needs theta < 0 (theta_win, nan if even theta = -alpha, the deepest, is short)
      and then d_t_win from Eq. 5."""
    F_n = K_v * d_n ** 1.5
    LK = L_MM * K_N_PER_MM
    rows = []
    for al in alphas:
        a = math.radians(al)
        mu_d = mu_d_line[0] + mu_d_line[1] * al
        F_s = F_n * math.cos(a) * (math.tan(a) - mu_d)
        th = math.atan(F_s / LK)
        y = (d_n + L_MM * (math.cos(a) - math.cos(a + th))) / math.cos(a)
        th_max = math.asin(math.sin(a) + d_t_max / L_MM) - a
        F_s_max = LK * math.tan(th_max)
        c_win = math.cos(a) + (d_n - y_window * math.cos(a)) / L_MM   # cos(a + theta_win), Eq. 4
        th_win = math.acos(c_win) - a if c_win <= 1 else math.nan
        rows.append({"alpha": al, "tan": math.tan(a), "mu_d": mu_d, "F_n": F_n, "F_s": F_s,
                     "theta_deg": math.degrees(th), "y": y, "d_t": float(displacements(a, y, th)[1]),
                     "theta_max_deg": math.degrees(th_max), "F_s_max": F_s_max,
                     "mu_min": math.tan(a) - F_s_max / (F_n * math.cos(a)),
                     "d_n_win_max": y_window * math.cos(a),
                     "theta_win_deg": math.degrees(th_win),
                     "d_t_win": float(displacements(a, y_window, th_win)[1])})
    return rows


def _md_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _f(x, fmt=".4g"):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _pm(x, se):
    """'0.1058 ± 0.00087' (value ± standard error), or the value alone without one."""
    return _f(x) if not math.isfinite(se) else f"{x:.4g} ± {se:.2g}"


def _by_alpha(table, field, mask=None):
    """(alphas, per-alpha mean of `field`) over the rows selected by mask."""
    t = table if mask is None else table[mask]
    al = np.unique(t["alpha_deg"])
    with np.errstate(invalid="ignore"):
        vals = [t[field][(t["alpha_deg"] == a) & np.isfinite(t[field])] for a in al]
    keep = [len(v) > 0 for v in vals]
    return al[keep], np.array([v.mean() for v, k in zip(vals, keep) if k])


def _line(ax, fit, alphas, i, label):
    """The line a + b alpha over the alphas, in series style i (a marker every 10 points)."""
    x = np.linspace(min(alphas), max(alphas), 50)
    ax.plot(x, fit[0] + fit[1] * x, **plotstyle.series(i, markevery=10), label=label)


def _fig07_Fv(result, ax):
    """F_v over a trial, first specimen of each alpha (Fig. 7)."""
    table, trials = result["table"], result["trials"]
    for al in np.unique(table["alpha_deg"]):
        _, s = trials[int(np.flatnonzero(table["alpha_deg"] == al)[0])]
        ax.plot(s["t_s"], s["F_v_N"], lw=0.8, **plotstyle.series(len(ax.lines), markevery=max(1, len(s) // 10)),
                label=f"{al:g}°")
    ax.set_yscale("log")  # F_v spans 1e-4..1 N over the alphas; the breakaway drop shows
    ax.set_ylim(bottom=1e-5)
    ax.set(xlabel="t (s)", ylabel="F_v (N)", title="F_v transition (cf. Fig. 7)")
    ax.legend(fontsize=7, ncol=3)
    return "Shear force F_v over a trial, one specimen per α (cf. Fig. 7); log scale."


def _fig_mu(result, ax, key, fig_no, paper_eq, truth):
    """mu_s or mu_d per trial vs alpha with the fitted line (Figs. 8-9)."""
    table = result["table"]
    alphas = np.unique(table["alpha_deg"])
    sl = table["slides"]
    ax.plot(table["alpha_deg"][sl], table[key][sl], "o", ms=5, color=plotstyle.COLORS[0], label="sliding trials")
    if key == "mu_s" and (~sl).any():
        ax.plot(table["alpha_deg"][~sl], table["mu_max"][~sl], "^", ms=6, color=plotstyle.COLORS[1],
                label="never slid: lower bound")
    f = result[key]
    if f.get("identified", True):
        _line(ax, (f["a"], f["b_per_deg"]), alphas, 2, "fit")
    _line(ax, PAPER[f"{key}_line"], alphas, 6, f"paper Eq. {paper_eq}")
    if truth:
        _line(ax, truth[f"{key}_line"], alphas, 3, "apparatus input")
    ax.set(xlabel="α (deg)", ylabel=key, title=f"{key} vs α (cf. Fig. {fig_no})"
           + ("" if f.get("identified", True) else ": line not identified"))
    ax.legend(fontsize=7)
    return f"{key} per trial vs α with the fitted line (cf. Fig. {fig_no}, Eq. {paper_eq})."


def _fig_d(result, ax, key, fig_no):
    """Maximum d_n or d_t per trial vs alpha (Figs. 10-11)."""
    table, w = result["table"], result["d_window_mm"]
    ax.plot(table["alpha_deg"], table[f"max_{key}_win_mm"], "o", ms=4, label=f"y ≤ {w:g} mm (paper's window)")
    ax.plot(table["alpha_deg"], table[f"max_{key}_mm"], "s", mfc="none", ms=4, label="whole trial")
    if key == "d_n":
        ax.axhline(PAPER["d_n"], color="k", ls="--", lw=0.8, label="paper ≈ 0.38 mm")
    else:
        ax.plot([PAPER["d_t_max"][1]], [PAPER["d_t_max"][0]], "k*", ms=9, label="paper max 0.36 mm at 20°")
    ax.set_yscale("log")
    ax.set(xlabel="α (deg)", ylabel=f"max {key} (mm)", title=f"max {key} vs α (cf. Fig. {fig_no})")
    ax.legend(fontsize=7)
    return f"Maximum {key} per trial vs α (cf. Fig. {fig_no}); log scale."


def _fig13_Fn_dn(result, ax):
    """F_n vs d_n, first specimen of each alpha, with the fitted curve (Fig. 13)."""
    table, trials = result["table"], result["trials"]
    dmax = 0.0
    for al in np.unique(table["alpha_deg"]):
        m, s = trials[int(np.flatnonzero(table["alpha_deg"] == al)[0])]
        r = reduce_samples(m["alpha_deg"], s)
        use = (r["d_n"] > 0) & (r["F_n"] > 0)
        step = max(1, use.sum() // 150)
        ax.plot(r["d_n"][use][::step], r["F_n"][use][::step], ls="none", ms=2.5,
                marker=plotstyle.MARKERS[len(ax.lines)], color=plotstyle.COLORS[len(ax.lines)], label=f"{al:g}°")
        dmax = max(dmax, float(r["d_n"][use].max()))
    x = np.linspace(0, dmax, 100)
    K = result["K_v"]["K_v"]
    ax.plot(x, K * x ** 1.5, "k-", marker="", lw=1, label=f"fit K_v = {K:.3g} N/mm^1.5")
    ax.set(xlabel="d_n (mm)", ylabel="F_n (N)", title="F_n vs d_n (cf. Fig. 13)")
    ax.legend(fontsize=7, ncol=2)
    return "F_n vs d_n (one specimen per α, subsampled) with the Eq. 6 fit (cf. Fig. 13)."


def _plots(result, out: Path, truth) -> dict:
    """Figs. 7-11 and 13 as name.png + name.svg in `out`: {name: caption}."""
    figures = {"fig07_Fv.png": lambda ax: _fig07_Fv(result, ax),
               "fig08_mu_s.png": lambda ax: _fig_mu(result, ax, "mu_s", 8, 15, truth),
               "fig09_mu_d.png": lambda ax: _fig_mu(result, ax, "mu_d", 9, 16, truth),
               "fig10_d_n.png": lambda ax: _fig_d(result, ax, "d_n", 10),
               "fig11_d_t.png": lambda ax: _fig_d(result, ax, "d_t", 11),
               "fig13_Fn_dn.png": lambda ax: _fig13_Fn_dn(result, ax)}
    figs = {}
    for name, draw in figures.items():
        fig, ax = plt.subplots(figsize=(5, 3.3))
        figs[name] = draw(ax)
        fig.tight_layout()
        plotstyle.save(fig, out / name)          # name.png + name.svg
    return figs


def _md_header(result, out, truth, synthetic) -> list[str]:
    folder = Path(result["folder"])
    md = [f"# Friction-apparatus data reduction: `{folder}`", ""]
    if synthetic:
        md += ["**The data are SYNTHETIC**: generated by the virtual apparatus (`harness/apparatus.py`), "
               "not measured; they show what the reduction recovers, not what the aorta does.", ""]
    if truth and truth.get("command"):
        md += ["Generated with:", "", f"    {truth['command']}", ""]
    cmd = f"python -m harness identify {folder} --out {out}" + ("" if result["method"] == "eiv" else " --method ls")
    return md + [f"Reduced with `{cmd}`. Paper units: mm, N, N/mm^1.5, deg; the FMU's SI values are in "
                 "`identified.ssv`.", ""]


def _md_method(result) -> list[str]:
    if result["method"] != "eiv":
        return ["Method (docs/model.md §5.2, the earlier reduction): Eqs. 1-5 per sample (samples with F_n > 0). "
                "Breakaway = the maximum of μ; a trial slides if μ then drops clearly (by > 6 noise σ and > 2 %); "
                "μ_s = that maximum, μ_d = mean μ over the sliding phase. A trial that never slides gives only a "
                "lower bound on μ_s; it is left out of both lines. **The maximum of a noisy μ is biased upward** "
                "(the largest noise excursion near the peak); so is max d_n when d_n is a small difference of "
                "noisy terms (Eq. 4 while sliding).", ""]
    return ["Method (errors in variables; derived in the docstring of `harness/identify.py`, docs/model.md §5.2): "
            "force offsets tared from approach samples (y < 0) if there are any, Eqs. 1-5 per sample. Each "
            "channel's noise is estimated from the data (third differences, σ² = σ_abs² + (rel·reading)², table "
            "below); isolated force spikes are dropped. **Classification by the apparatus's mechanics**: the "
            "ball's balance gives μ = tan α − F_s/(F_n cos α), so a sticking ball with the spring pushing back "
            "stays at or below tan α and approaches it as the contact takes the load; a sliding one stays at "
            "μ_d < μ_s < tan α. A trial is *breakaway* if μ drops by > 5 standard errors and > 2 % (the largest "
            "drop of ratios of summed forces over 5 samples either side) to below 95 % of tan α; without a drop it is *sticking* if μ "
            "rises or levels within 5 % of tan α, *kinetic* (breakaway not seen) only if μ is flat or falls "
            "clearly below that. Sticking trials give a lower bound on μ_s and are left out of both lines. "
            "μ_s = F_v/F_n from local quadratic fits over the 15 stick samples before the drop, extrapolated to "
            "the middle of the breakaway interval; μ_d = ΣF_v/ΣF_n over the sliding phase (kinetic trials: the "
            "second half of the descent); each with its standard error. K_v: orthogonal distance regression of "
            "F_n = K_v d_n^1.5 on the channels smoothed by local quadratics (41 samples, narrower near first "
            "contact), in the metric of the propagated noise covariance; interval from a bootstrap over whole "
            "trials. Lines: weighted by the per-trial variances plus a between-trial variance, Knapp-Hartung "
            "intervals; a line the data cannot give (breakaways at fewer than 2 α) is reported as not "
            "identified, without a number.", ""]


def _md_noise(noise) -> list[str]:
    if noise is None:
        return []
    units = {"y_mm": "mm", "theta_deg": "deg", "F_a_N": "N", "F_v_N": "N"}
    return ["Noise estimated from the data (pooled over trials):", "",
            _md_table(["channel", "σ_abs", "relative", "differences used"],
                      [(r["channel"], f"{r['sigma_abs']:.3g} {units[r['channel']]}", f"{r['rel']:.3g}", str(r["n"]))
                       for r in noise]), ""]


STATE_TEXT = {"breakaway": "yes", "kinetic": "yes, breakaway not seen", "sticking": "**no**"}


def _md_trials(table, w) -> list[str]:
    md = ["## Per-trial values", "",
          _md_table(["file", "α (°)", "specimen", "slides", "μ_s", "μ_d", "breakaway y (mm)",
                     "max d_n (mm)", "max d_t (mm)", f"max d_n, y≤{w:g} (mm)", f"max d_t, y≤{w:g} (mm)"],
                    [(r["file"], f"{r['alpha_deg']:g}", r["specimen"], STATE_TEXT[str(r["state"])],
                      _pm(r["mu_s"], r["mu_s_se"]) if r["slides"] else f"≥ {r['mu_max']:.4g}",
                      _pm(r["mu_d"], r["mu_d_se"]), _f(r["y_break_mm"], ".3g"), _f(r["max_d_n_mm"]),
                      _f(r["max_d_t_mm"]), _f(r["max_d_n_win_mm"]), _f(r["max_d_t_win_mm"])) for r in table]), "",
          "Classification and its evidence (`per_trial.csv` columns `state`, `evidence`; tare and spikes "
          "dropped in `tare_F_a_N`, `tare_F_v_N`, `n_spikes`):", "",
          _md_table(["file", "state", "evidence"], [(r["file"], r["state"], r["evidence"]) for r in table]), ""]
    never = table[~table["slides"]]
    if len(never):
        md += [f"Never slid ({len(never)}): " + ", ".join(
            f"{r['file']} (α = {r['alpha_deg']:g}°, μ_s ≥ {r['mu_max']:.4g})" for r in never)
            + ". Left out of the μ_s and μ_d lines.", ""]
    return md


def _line_rows(f, key, eq, note) -> list[tuple]:
    if not f.get("identified", True):
        return [(f"{key} line (Eq. {eq})", "not identified", "", f["error"])]
    return [(f"{key} intercept a (Eq. {eq})", _f(f["a"]), f"{_f(f['ci_a'][0])} … {_f(f['ci_a'][1])}", note),
            (f"{key} slope b (1/deg)", _f(f["b_per_deg"]), f"{_f(f['ci_b'][0])} … {_f(f['ci_b'][1])}", "")]


def _md_fits(result, E_MPa, R_c_mm) -> list[str]:
    k, fs, fd = result["K_v"], result["mu_s"], result["mu_d"]
    eiv = result["method"] == "eiv"
    K_h = hertz_K_v(E_MPa, R_c_mm)
    k_note = ((f"bootstrap over {k['n_trials']} whole trials ({k['n_boot']} resamples; {k['n_samples']} "
               f"smoothed points); percentile {k['ci_percentile'][0]:.4g} … {k['ci_percentile'][1]:.4g}, "
               f"trial-clustered sandwich {k['ci_sandwich'][0]:.4g} … {k['ci_sandwich'][1]:.4g}") if eiv else
              (f"clustered by trial ({k['n_trials']} trials, {k['n_samples']} samples); "
               f"iid-sample CI {k['ci_iid'][0]:.4g} … {k['ci_iid'][1]:.4g} is too narrow"))
    rows = [("K_v (N/mm^1.5)", f"{k['K_v']:.4g}", f"{k['ci'][0]:.4g} … {k['ci'][1]:.4g}", k_note),
            ("fit residual", f"{k['rms_N']:.3g} N RMS", "", f"{100 * k['rms_rel']:.2g} % of RMS F_n")]
    rows += _line_rows(fs, "μ_s", 15, f"{fs['n']} trials with the breakaway seen" if eiv else f"{fs['n']} sliding trials")
    rows += _line_rows(fd, "μ_d", 16, f"{fd['n']} sliding trials")
    rows.append((f"Hertz K_v, Eq. 11 (E = {E_MPa:g} MPa, R_c = {R_c_mm:g} mm)", f"{K_h:.4g}", "",
                 f"fitted / Hertz = {k['K_v'] / K_h:.3g} (paper: 32/0.5 = 64, '65 times')"))
    md = ["## Fitted parameters (95 % confidence intervals)", "",
          _md_table(["parameter", "value", "95 % CI", "note"], rows), "",
          "FMU parameter set `identified.ssv` (SI, docs/model.md §7; a line not identified is left out):", "",
          _md_table(["FMI name", "value", "unit"], [(n, f"{v:.6g}", FMU_UNITS[n]) for n, v in fmu_values(result).items()]),
          ""]
    if fs["a"] < fd["a"] or fd["a"] < 0:
        md += ["**Warning**: the intercepts violate 0 <= mu_d0 <= mu_s0, which the FMU refuses.", ""]
    return md


def _md_truth(result, truth) -> list[str]:
    if not truth:
        return []
    k = result["K_v"]
    K_t = truth["K_v_N_per_mm1.5"]
    rows = [("K_v (N/mm^1.5)", f"{K_t:.4g}", f"{k['K_v']:.4g} ({k['ci'][0]:.4g} … {k['ci'][1]:.4g})",
             f"{100 * (k['K_v'] / K_t - 1):+.2f} %", "yes" if k["ci"][0] <= K_t <= k["ci"][1] else "**no**")]
    for key in ("mu_s", "mu_d"):
        f = result[key]
        for name, tv, v, ci in (("a", truth[f"{key}_line"][0], f["a"], f["ci_a"]),
                                ("b (1/deg)", truth[f"{key}_line"][1], f["b_per_deg"], f["ci_b"])):
            rows.append((f"{key} {name}", f"{tv:g}", f"{_f(v)} ({_f(ci[0])} … {_f(ci[1])})",
                         (f"{100 * (v / tv - 1):+.2f} %" if tv else f"{v - tv:+.3g}") if math.isfinite(v) else "—",
                         ("yes" if ci[0] <= tv <= ci[1] else "**no**") if math.isfinite(v) else "not identified"))
    eiv = result["method"] == "eiv"
    return ["## Recovered vs the apparatus's input", "",
            _md_table(["quantity", "given", "recovered (95 % CI)", "error", "CI covers"], rows), "",
            f"Noise of the dataset: {noise_text(truth['noise_rel'], truth.get('noise_y_mm'), truth.get('noise_theta_deg'))}; "
            f"c_t = {truth['kt_ratio']:g}. "
            + ("How often such intervals cover the truth, over many datasets, noise models and a second, "
               "independently written simulator: [coverage/report.md](coverage/report.md)." if eiv else
               "The upward bias of μ_s is the max-of-noise effect; K_v comes out low because noise in d_n "
               "(errors in the regressor) attenuates a least-squares slope; the K_v interval measures scatter "
               "only, not this bias."), ""]


def _md_paper_comparison(result) -> list[str]:
    table, k, w = result["table"], result["K_v"], result["d_window_mm"]
    sl = table["slides"]
    al_s, mus = _by_alpha(table, "mu_s", sl)
    al_all, dn_w = _by_alpha(table, "max_d_n_win_mm")
    _, dt_w = _by_alpha(table, "max_d_t_win_mm")
    _, dn_all = _by_alpha(table, "max_d_n_mm")
    _, dt_all = _by_alpha(table, "max_d_t_mm")
    never = table[~sl]
    mu_s_rows = ([("μ_s maximum", "{:g} at {:g}°".format(*PAPER["mu_s_max"]), f"{mus.max():.3g} at {al_s[np.argmax(mus)]:g}°"),
                  ("μ_s minimum", "{:g} at {:g}°".format(*PAPER["mu_s_min"]), f"{mus.min():.3g} at {al_s[np.argmin(mus)]:g}°")]
                 if len(mus) else [("μ_s", "0.015-0.13", "no breakaway seen")])
    return ["## Comparison with the paper (numbers measured on this dataset; per-α means over specimens)", "",
            _md_table(["quantity", "paper", "this dataset"], mu_s_rows + [
                ("mean μ_d", f"{PAPER['mu_d_mean']:g}", f"{np.nanmean(table['mu_d']):.3g} (sliding trials)"),
                (f"max d_n (y ≤ {w:g} mm)", f"≈ {PAPER['d_n']:g} mm at all α",
                 f"{dn_w.min():.3g} … {dn_w.max():.3g} mm (whole trial {dn_all.min():.3g} … {dn_all.max():.3g})"),
                (f"max d_t (y ≤ {w:g} mm)", "max {:g} mm at {:g}°".format(*PAPER["d_t_max"]),
                 f"max {dt_w.max():.3g} mm at {al_all[np.argmax(dt_w)]:g}° (whole trial up to {dt_all.max():.3g} mm)"),
                ("K_v", f"{PAPER['K_v']:g} N/mm^1.5", f"{k['K_v']:.4g} N/mm^1.5"),
                ("trials that never slide", "none reported; Eq. 15 fits all six α, yet its μ_s(5°) = "
                 f"{PAPER['mu_s_line'][0] + 5 * PAPER['mu_s_line'][1]:.4g} > tan 5° = {math.tan(math.radians(5)):.4f}, "
                 "the most μ can reach with F_s ≥ 0", ", ".join(sorted({f"{a:g}°" for a in never["alpha_deg"]})) or "none")]),
            ""]


def _md_paper_consistency(result) -> list[str]:
    table, w = result["table"], result["d_window_mm"]
    sl = table["slides"]
    rows = paper_consistency(np.unique(table["alpha_deg"]), y_window=w)
    ys, dts = [r["y"] for r in rows], [r["d_t"] for r in rows]
    win_ok = [r for r in rows if not math.isnan(r["theta_win_deg"])]
    win_no = [f"{r['alpha']:g}°" for r in rows if math.isnan(r["theta_win_deg"])]
    return ["## The paper's d_n ≈ 0.38 mm and d_t ≤ 0.36 mm cannot hold together under Eqs. 1-5", "",
            f"L·k = {L_MM * K_N_PER_MM:.3f} N, K_v = 32 N/mm^1.5, so d_n = 0.38 mm means "
            f"F_n = {rows[0]['F_n']:.2f} N (Eq. 6). Eq. 1 is the normal part of the ball's balance "
            "under F_a (vertical) and F_s (horizontal); its tangential part is F_v = F_a sin α − F_s cos α, "
            "so μ = tan α − F_s/(F_n cos α). Sliding at the paper's μ_d (Eq. 16) therefore needs "
            "F_s = F_n cos α (tan α − μ_d), a shaft angle θ = atan(F_s/(L k)) (Eq. 2); Eq. 4 then needs "
            "the descent y below to keep d_n = 0.38 mm, and Eq. 5 gives d_t. Conversely "
            "|d_t| ≤ 0.36 mm bounds θ (Eq. 5 at y = 0) and so F_s, and μ from below:", "",
            _md_table(["α (°)", "tan α", "paper μ_d", "F_s needed (N)", "θ needed (°)", "y needed (mm)",
                       "d_t then (mm)", "θ max for d_t ≤ 0.36 (°)", "F_s max (N)", "μ ≥"],
                      [(f"{r['alpha']:g}", f"{r['tan']:.4f}", f"{r['mu_d']:.4f}", f"{r['F_s']:.3f}",
                        f"{r['theta_deg']:.1f}", f"{r['y']:.2f}", f"{r['d_t']:.2f}", f"{r['theta_max_deg']:.3f}",
                        f"{r['F_s_max']:.4f}", f"{r['mu_min']:.4f}") for r in rows]), "",
            f"The apparatus descends 1 mm, yet sliding at the paper's μ_d with d_n = 0.38 mm needs "
            f"y = {min(ys):.2f} … {max(ys):.1f} mm and gives d_t = {min(dts):.2f} … {max(dts):.1f} mm. "
            f"With |d_t| ≤ 0.36 mm the spring carries at most {max(r['F_s_max'] for r in rows):.4f} N, "
            "so μ is within 0.002 of tan α (the last column) — not the paper's 0.015-0.13 (Figs. 8-9).", "",
            f"Figs. 10-11 take the maxima until the shaft has descended {w:g} mm. There Eq. 4 gives "
            f"d_n ≤ y cos α ≤ {max(r['d_n_win_max'] for r in rows):.3f} mm whenever θ ≥ 0 (ball moving "
            "downhill), about half of 0.38 mm. Reaching 0.38 mm needs θ < 0, i.e. the ball moving uphill: "
            + ", ".join(f"θ = {r['theta_win_deg']:.2f}°, d_t = {r['d_t_win']:.2f} mm at {r['alpha']:g}°" for r in win_ok)
            + (f"; at {', '.join(win_no)} not even θ = −α reaches it" if win_no else "")
            + ". Negative d_t contradicts Fig. 11 (d_t > 0, rising with α).", "",
            "The virtual apparatus obeys the same equations and shows it: within y ≤ "
            f"{w:g} mm its sliding trials have d_n of {table['max_d_n_win_mm'][sl].min() * 1e3:.0f}-"
            f"{table['max_d_n_win_mm'][sl].max() * 1e3:.0f} µm and d_t of {table['max_d_t_win_mm'][sl].min():.2f}-"
            f"{table['max_d_t_win_mm'][sl].max():.2f} mm (table above). "
            "We report this rather than tune the apparatus to the paper's figures.", ""]


def _md_breakaway(result) -> list[str]:
    table = result["table"]
    yb = table["y_break_mm"]
    seen = [a for a in np.unique(table["alpha_deg"]) if np.isfinite(yb[table["alpha_deg"] == a]).any()]
    return ["## When breakaway happens in this dataset", "",
            "Breakaway descent y per α (mean over the sliding specimens whose breakaway is seen): " + (", ".join(
                f"{a:g}°: {np.mean(yb[(table['alpha_deg'] == a) & np.isfinite(yb)]) * 1e3:.3g} µm" for a in seen)
                or "none seen") + ". "
            "In the apparatus the breakaway load scales as (k/K_v)² at fixed α, c_t and μ, and falls "
            "steeply with α through the crossover scale (k/(K_v (sin²α + c_t cos²α)))² (module docstring "
            "of `harness/apparatus.py`). A smaller c_t delays breakaway at steep α, but then the small α "
            "no longer break away within the 1 mm descent: no c_t gives tens of µm at every α. The "
            "apparatus records the breakaway instant, so μ_s is sampled even when it comes early.", ""]


def write_report(result: dict, out, E_MPa: float, R_c_mm: float) -> Path:
    """Plots and report.md in `out`; returns the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    folder = Path(result["folder"])
    truth_path = folder / "apparatus.json"
    truth = json.loads(truth_path.read_text()) if truth_path.is_file() else None
    readme = folder / "README.md"
    synthetic = readme.is_file() and "SYNTHETIC" in readme.read_text()
    figs = _plots(result, out, truth)
    md = (_md_header(result, out, truth, synthetic) + _md_method(result) + _md_noise(result["noise"])
          + _md_trials(result["table"], result["d_window_mm"]) + _md_fits(result, E_MPa, R_c_mm)
          + _md_truth(result, truth) + _md_paper_comparison(result) + _md_paper_consistency(result)
          + _md_breakaway(result) + ["## Plots", ""] + [f"![{cap}]({name})\n\n{cap}\n" for name, cap in figs.items()])
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path
