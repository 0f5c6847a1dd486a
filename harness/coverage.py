"""Coverage study of the friction-apparatus data reduction (`identify`): how biased the
fitted K_v and mu lines are, and how often their 95 % intervals contain the truth, on
virtual-apparatus datasets with known parameters and fresh noise seeds.

Truth: Table 2 E as in `models/trials/table2_E_synthetic` (K_v = 32 N/mm^1.5,
mu_s = 0.144 - 0.0047 alpha, mu_d = 0.094 - 0.0034 alpha, alpha = 5..25 deg, 3 specimens,
c_t = 0.01, 250 Hz). The noise-free trials are simulated once; each dataset adds noise with
its own seed (`numpy.random.default_rng([seed, model, dataset])`). Five noise models:
relative noise on the forces only (1 %, 3 %), and 3 % on the forces plus absolute sensor
noise on y and theta of (2 um, 0.02 deg), (5 um, 0.05 deg), (20 um, 0.2 deg). Each dataset
is reduced by both methods (`identify_trials`, method "ls" = the earlier reduction, "eiv"
= the errors-in-variables one). Per model and parameter: the relative bias (mean - truth),
the RMSE, and the empirical coverage of the 95 % interval with its Monte Carlo standard
error sqrt(p (1 - p) / N). A dataset a method cannot reduce (e.g. too few sliding alphas),
or an estimate it returns as nan (e.g. mu_s with too few breakaways seen), counts as a miss
and is reported as failed; bias and RMSE are over the estimates returned.

CLI: python -m harness identify-coverage --datasets 200 --out docs/identify/coverage
"""
from __future__ import annotations

import json
import math
import os
import platform
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from .apparatus import noisy_set, simulate_set
from .identify import METHODS, identify_trials
from .trials import TrialDataError

K_V = 32.0
MU_S, MU_D = (0.144, -0.0047), (0.094, -0.0034)
ALPHAS = (5.0, 8.0, 12.0, 15.0, 20.0, 25.0)
SPECIMENS, RATE = 3, 250.0
# (label, relative noise on F_a and F_v, absolute noise on y (mm), on theta (deg))
MODELS = (("forces 1 %", 0.01, 0.0, 0.0),
          ("forces 3 %", 0.03, 0.0, 0.0),
          ("3 % + 2 µm, 0.02°", 0.03, 0.002, 0.02),
          ("3 % + 5 µm, 0.05°", 0.03, 0.005, 0.05),
          ("3 % + 20 µm, 0.2°", 0.03, 0.020, 0.2))
# (key, label, truth, fit entry, value field, interval field)
PARAMS = (("K_v", "K_v (N/mm^1.5)", K_V, "K_v", "K_v", "ci"),
          ("mu_s_a", "μ_s intercept", MU_S[0], "mu_s", "a", "ci_a"),
          ("mu_s_b", "μ_s slope (1/deg)", MU_S[1], "mu_s", "b_per_deg", "ci_b"),
          ("mu_d_a", "μ_d intercept", MU_D[0], "mu_d", "a", "ci_a"),
          ("mu_d_b", "μ_d slope (1/deg)", MU_D[1], "mu_d", "b_per_deg", "ci_b"))
RESULT_DTYPE = np.dtype([("model", int), ("dataset", int), ("method", "U8"), ("ok", bool), ("seconds", float)]
                        + [(f"{k}{s}", float) for k, *_ in PARAMS for s in ("", "_lo", "_hi")])
DEFAULT_SEED = 20261215   # not a seed the methods were developed on


def _clean():
    return simulate_set(K_V, MU_S, MU_D, ALPHAS, rate=RATE)


_CLEAN = None


def _one(args):
    """Reduce dataset `d` of noise model `m` with both methods: RESULT_DTYPE rows."""
    global _CLEAN
    m, d, seed, n_boot = args
    if _CLEAN is None:
        _CLEAN = _clean()
    _, rel, ny, nt = MODELS[m]
    trials = noisy_set(_CLEAN, SPECIMENS, np.random.default_rng([seed, m, d]), rel, ny, nt)
    rows = []
    for method in METHODS:
        row = np.zeros((), RESULT_DTYPE)
        row["model"], row["dataset"], row["method"] = m, d, method
        for k, *_ in PARAMS:
            row[k] = row[f"{k}_lo"] = row[f"{k}_hi"] = np.nan
        t0 = time.process_time()
        try:
            with warnings.catch_warnings():   # ls: a sliding phase left empty is a nan mu_d, counted as failed
                warnings.simplefilter("ignore", RuntimeWarning)
                r = identify_trials(trials, method=method, n_boot=n_boot)
            row["ok"] = True
            for k, _, _, entry, field, ci in PARAMS:
                row[k] = r[entry][field]
                row[f"{k}_lo"], row[f"{k}_hi"] = r[entry][ci]
        except TrialDataError:
            row["ok"] = False
        row["seconds"] = time.process_time() - t0
        rows.append(row)
    return rows


def run_study(n_datasets: int, seed: int = DEFAULT_SEED, n_boot: int = 499, workers: int = 2) -> np.ndarray:
    """All models x datasets x methods (RESULT_DTYPE array), on `workers` processes."""
    jobs = [(m, d, seed, n_boot) for m in range(len(MODELS)) for d in range(n_datasets)]
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            out = list(ex.map(_one, jobs, chunksize=max(1, len(jobs) // (8 * workers))))
    else:
        out = [_one(j) for j in jobs]
    return np.array([r for rows in out for r in rows], RESULT_DTYPE)


def summarise(res: np.ndarray) -> list[dict]:
    """Per model, method and parameter: n, failures, relative bias and RMSE (of the
    datasets reduced), coverage (failures count as misses) and its Monte Carlo error."""
    out = []
    for m, (label, *_) in enumerate(MODELS):
        for method in METHODS:
            sel = res[(res["model"] == m) & (res["method"] == method)]
            n = len(sel)
            for k, plabel, truth, *_ in PARAMS:
                ok = sel[sel["ok"] & np.isfinite(sel[k])]     # nan: that estimate failed
                v = ok[k]
                cov = float(((ok[f"{k}_lo"] <= truth) & (truth <= ok[f"{k}_hi"])).sum() / n) if n else math.nan
                out.append({"model": label, "method": method, "param": k, "label": plabel, "truth": truth,
                            "n": n, "failed": int(n - len(ok)),
                            "bias_rel": float(np.mean(v) / truth - 1) if len(v) else math.nan,
                            "rmse_rel": float(np.sqrt(np.mean((v / truth - 1) ** 2))) if len(v) else math.nan,
                            "sd_rel": float(np.std(v / truth, ddof=1)) if len(v) > 1 else math.nan,
                            "coverage": cov, "coverage_mc": math.sqrt(cov * (1 - cov) / n) if n else math.nan,
                            "width_rel": float(np.median((ok[f"{k}_hi"] - ok[f"{k}_lo"]) / abs(truth)))
                            if len(v) else math.nan})
    return out


def _plots(summary, res, out: Path) -> list[tuple[str, str]]:
    from . import plotstyle
    plt = plotstyle.pyplot()
    figs = []
    labels = [m[0] for m in MODELS]
    x = np.arange(len(MODELS))
    style = {"eiv": {**plotstyle.series(0), "label": "errors-in-variables (eiv)"},
             "ls": {**plotstyle.series(1), "label": "today's method (ls)"}}

    def save(fig, stem, caption):
        fig.tight_layout()
        plotstyle.save(fig, out / stem)
        figs.append((f"{stem}.png", caption))

    fig, axes = plt.subplots(1, len(PARAMS), figsize=(3.2 * len(PARAMS), 3.6), sharey=True)
    for ax, (k, plabel, *_) in zip(axes, PARAMS):
        for method in METHODS:
            rows = [r for r in summary if r["param"] == k and r["method"] == method]
            none = np.array([r["failed"] == r["n"] for r in rows])     # not identified at all
            xs = x + (0.08 if method == "eiv" else -0.08)
            ax.errorbar(xs, np.where(none, np.nan, [r["coverage"] for r in rows]),
                        yerr=[1.96 * r["coverage_mc"] for r in rows], capsize=3, **style[method])
            for xi in xs[none]:
                ax.annotate("not\nidentified", (xi, 0.02), ha="center", va="bottom", fontsize=6.5,
                            color=style[method]["color"])
        ax.axhline(0.95, color="k", lw=0.8)
        ax.axhline(0.90, color="k", lw=0.8, ls=":")
        ax.set_xticks(x, labels, rotation=45, ha="right", fontsize=7)
        ax.set_title(plabel, fontsize=9)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("coverage of the 95 % interval")
    axes[0].legend(fontsize=7, loc="lower left")
    save(fig, "coverage", "Empirical coverage of each 95 % interval per noise model (error bars: ±1.96 "
                          "Monte Carlo standard errors; solid line 95 %, dotted 90 %, the target).")

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, (k, plabel, truth, *_) in zip(axes, (PARAMS[0], PARAMS[3])):
        for method in METHODS:
            rows = [r for r in summary if r["param"] == k and r["method"] == method]
            data = [100 * (v / truth - 1) for v in
                    (res[(res["model"] == m) & (res["method"] == method) & res["ok"]][k] for m in range(len(MODELS)))]
            data = [d[np.isfinite(d)] for d in data]
            ax.boxplot(data, positions=x + (0.18 if method == "eiv" else -0.18), widths=0.3,
                       showfliers=False, patch_artist=False,
                       boxprops=dict(color=style[method]["color"]), medianprops=dict(color=style[method]["color"]),
                       whiskerprops=dict(color=style[method]["color"]), capprops=dict(color=style[method]["color"]))
            ax.plot(x + (0.18 if method == "eiv" else -0.18), [100 * r["bias_rel"] for r in rows],
                    ls="none", marker=style[method]["marker"], color=style[method]["color"], ms=6,
                    label=f"{style[method]['label']}: mean")
        ax.axhline(0, color="k", lw=0.8)
        for lim in (-1, 1):
            ax.axhline(lim, color="k", lw=0.8, ls=":")
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=7)
        ax.set(ylabel=f"{plabel}: error (%)", title=f"{plabel}: relative error per dataset")
        ax.legend(fontsize=7)
    save(fig, "errors", "Relative error of K_v and of the μ_d intercept per dataset (boxes: quartiles, "
                        "whiskers 1.5 IQR, markers the mean = bias); dotted: ±1 %, the bias target.")
    return figs


def _fmt(x, f):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, f)


def write_report(res, summary, out, meta) -> Path:
    out = Path(out)
    figs = _plots(summary, res, out)
    md = ["# Coverage study of the friction-apparatus reduction", "",
          f"Generated by `{meta['command']}` ({meta['datasets']} datasets per noise model, "
          f"seed {meta['seed']}, {meta['n_boot']} bootstrap resamples per K_v interval; "
          f"{meta['wall_s']:.0f} s wall, {meta['cpu_s']:.0f} s CPU in {meta['workers']} worker processes on "
          f"{meta['machine']}).", "",
          "**SYNTHETIC data**: virtual-apparatus datasets (`harness/apparatus.py`) with the Table 2 E truth "
          f"(K_v = {K_V:g} N/mm^1.5, μ_s = {MU_S[0]:g} {MU_S[1]:+g} α, μ_d = {MU_D[0]:g} {MU_D[1]:+g} α, "
          f"α = {', '.join(f'{a:g}' for a in ALPHAS)}°, {SPECIMENS} specimens, {RATE:g} Hz), fresh noise "
          "seeds the methods were not developed on. Noise models: relative on F_a and F_v (y and θ exact), "
          "or 3 % on the forces plus absolute sensor noise on y and θ.", "",
          "Methods (`python -m harness identify --method ...`): **ls**, the earlier reduction (μ_s the "
          "maximum of μ, μ_d the mean of μ while sliding, K_v by least squares on the raw samples with a "
          "trial-clustered interval, lines by ordinary least squares); **eiv**, the errors-in-variables "
          "reduction (noise of each channel estimated from the data, breakaway as the largest drop of μ, "
          "K_v by orthogonal distance regression on smoothed channels with a bootstrap over whole trials, "
          "lines by random-effects weighted least squares), derived in the docstring of "
          "`harness/identify.py`.", "",
          "Bias and RMSE are relative to the truth, over the datasets a method reduced; coverage is the "
          "fraction of all datasets whose 95 % interval contains the truth (a dataset the method could not "
          "reduce counts as a miss), ± its Monte Carlo standard error √(p(1−p)/N). Target (issue 14): "
          "|bias| ≤ 1 % and coverage ≥ 90 % for K_v and the μ_d intercept.", ""]
    for k, plabel, truth, *_ in PARAMS:
        md += [f"## {plabel} (truth {truth:g})", "",
               "| noise model | method | bias | RMSE | coverage | median interval width | failed |",
               "|---|---|---|---|---|---|---|"]
        for r in summary:
            if r["param"] != k:
                continue
            md.append(f"| {r['model']} | {r['method']} | {_fmt(100 * r['bias_rel'], '+.3f')} % | "
                      f"{_fmt(100 * r['rmse_rel'], '.3f')} % | {_fmt(100 * r['coverage'], '.1f')} ± "
                      f"{_fmt(100 * r['coverage_mc'], '.1f')} % | {_fmt(100 * r['width_rel'], '.3g')} % | "
                      f"{r['failed']} |")
        md.append("")
    md += ["## Against the target (K_v and the μ_d intercept, eiv)", "",
           "| noise model | K_v bias | K_v coverage | μ_d intercept bias | μ_d intercept coverage | met |",
           "|---|---|---|---|---|---|"]
    for label, *_ in MODELS:
        rk = next(r for r in summary if r["model"] == label and r["method"] == "eiv" and r["param"] == "K_v")
        rd = next(r for r in summary if r["model"] == label and r["method"] == "eiv" and r["param"] == "mu_d_a")
        met = all(abs(r["bias_rel"]) <= 0.01 and r["coverage"] >= 0.90 for r in (rk, rd))
        md.append(f"| {label} | {100 * rk['bias_rel']:+.3f} % | {100 * rk['coverage']:.1f} ± "
                  f"{100 * rk['coverage_mc']:.1f} % | {100 * rd['bias_rel']:+.3f} % | {100 * rd['coverage']:.1f} ± "
                  f"{100 * rd['coverage_mc']:.1f} % | {'yes' if met else '**no**'} |")
    missing = [r for r in summary if r["method"] == "eiv" and r["failed"]]
    if missing:
        md += ["", "## Estimates eiv did not return", "",
               "eiv returns no μ_s line (nan, counted as a miss above) when the breakaway is seen at fewer "
               "than two α; it says so rather than fit one: "
               + "; ".join(f"{r['label']} under {r['model']}: {r['failed']} of {r['n']} datasets" for r in missing)
               + ". Why: in the virtual apparatus the ball breaks away after a descent of ~280 µm at 8°, ~15 µm "
               "at 12°, ~4 µm at 15° and below 1 µm at 20-25°, i.e. at normal loads of about 1 N, 12 mN, 2 mN "
               "and below 0.2 mN. Absolute noise on θ enters F_n through the spring, L k sin α δθ/cos²θ "
               "(1.9 mN at 20° for δθ = 0.2°), so at 0.2° only the 8° breakaway stands 5 standard errors "
               "above the sliding level; one α cannot make a line. μ_d is unaffected (it needs no stick "
               "phase)."]
    md += ["", "## Plots", ""] + [f"![{cap}]({name})\n\n{cap}\n" for name, cap in figs]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path


def rerender(out) -> tuple[Path, list]:
    """report.md and the plots again from OUT/datasets.csv and OUT/summary.json's meta (the
    run's command, timing and machine): no new runs."""
    out = Path(out)
    res = np.genfromtxt(out / "datasets.csv", delimiter=",", names=True, dtype=RESULT_DTYPE, encoding=None)
    meta = json.loads((out / "summary.json").read_text())["meta"]
    summary = summarise(res)
    return write_report(res, summary, out, meta), summary


def _machine() -> str:
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = math.nan
    return f"{platform.machine()}, {os.cpu_count()} cores, load {load:.1f} at start"


def study(n_datasets: int, out, command: str, seed: int = DEFAULT_SEED, n_boot: int = 499,
          workers: int = 2) -> tuple[Path, list]:
    """Run the study and write datasets.csv, summary.json, report.md and the plots in
    `out`; returns the report's path and the summary."""
    from . import plotstyle
    plotstyle.pyplot()          # the plots' extra is there before a long run, not after
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    machine = _machine()
    t0, c0 = time.time(), time.process_time()
    res = run_study(n_datasets, seed, n_boot, workers)
    meta = {"command": command, "datasets": n_datasets, "seed": seed, "n_boot": n_boot, "workers": workers,
            "wall_s": time.time() - t0, "cpu_s": float(res["seconds"].sum()) + time.process_time() - c0,
            "machine": machine}
    summary = summarise(res)
    np.savetxt(out / "datasets.csv", np.column_stack([res[c] for c in RESULT_DTYPE.names]), delimiter=",",
               fmt="%s", header=",".join(RESULT_DTYPE.names), comments="")
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1) + "\n")
    return write_report(res, summary, out, meta), summary
