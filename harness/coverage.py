"""Coverage study of the friction-apparatus data reduction (`identify`): how biased the
fitted K_v and mu lines are, how often their 95 % intervals contain the truth and how often
a trial is classified (sticking / sliding) as the simulation had it, on simulated datasets
with known parameters and fresh noise seeds.

Truth: Table 2 E (K_v = 32 N/mm^1.5, mu_s = 0.144 - 0.0047 alpha, mu_d = 0.094 - 0.0034 alpha,
alpha = 5..25 deg, 3 specimens; tan(5 deg) < mu_s(5 deg): those trials can only slide if the
ball slips at first touch). Two sources:
- "apparatus", the virtual apparatus the reduction was developed on (`harness/apparatus.py`,
  c_t = 0.01, 250 Hz; as in `models/trials/table2_E_synthetic`). Its noise-free trials are
  simulated once; five noise models: relative noise on the forces only (1 %, 3 %), and 3 % on
  the forces plus absolute sensor noise on y and theta of (2 um, 0.02 deg), (5 um, 0.05 deg),
  (20 um, 0.2 deg).
- "independent", the second simulator (`harness/trials_independent.py`, written without
  harness.apparatus), over its VARIANTS: tangential compliance (mindlin with the breakaway
  at 1-50 % of the descent, mindlin c = 1, linear, none), noise models (relative, additive,
  y and theta), a force offset with drift, spikes with dropped samples, 100 and 1000 Hz.
  Each variant has POOL noise-free sets (each specimen its own compliance and breakaway
  point, drawn per set); dataset d uses set d mod POOL.
Each dataset gets its own noise seed (`numpy.random.default_rng([seed, model, dataset])`) and
is reduced by both methods (`identify_trials`, "ls" = the earlier reduction, "eiv" = the
errors-in-variables one). Per model and parameter: the relative bias (mean - truth), the
RMSE, the share of datasets where the estimate was identified, and the empirical coverage of
the 95 % interval with its Monte Carlo standard error sqrt(p (1 - p) / N), over all datasets
(one not identified counts as a miss) and over those identified. Per model: trials
classified otherwise than the simulation had them (never sliding vs sliding).

CLI: python -m harness identify-coverage --datasets 80 --workers 1 --out docs/identify/coverage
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

from . import trials_independent as ti
from .apparatus import noisy_set, simulate_set
from .identify import METHODS, identify_trials
from .trials import TrialDataError

K_V = 32.0
MU_S, MU_D = (0.144, -0.0047), (0.094, -0.0034)
ALPHAS = (5.0, 8.0, 12.0, 15.0, 20.0, 25.0)
SPECIMENS, RATE = 3, 250.0
POOL = 3   # noise-free sets per independent variant
# (label, source, spec): spec = (relative noise on F_a and F_v, absolute noise on y (mm), on
# theta (deg)) for the apparatus, the index into trials_independent.VARIANTS for the other
MODELS = (("forces 1 %", "apparatus", (0.01, 0.0, 0.0)),
          ("forces 3 %", "apparatus", (0.03, 0.0, 0.0)),
          ("3 % + 2 µm, 0.02°", "apparatus", (0.03, 0.002, 0.02)),
          ("3 % + 5 µm, 0.05°", "apparatus", (0.03, 0.005, 0.05)),
          ("3 % + 20 µm, 0.2°", "apparatus", (0.03, 0.020, 0.2))) + tuple(
    (f"indep.: {label}", "independent", i) for i, (label, _, _) in enumerate(ti.VARIANTS))
# (key, label, truth, fit entry, value field, interval field)
PARAMS = (("K_v", "K_v (N/mm^1.5)", K_V, "K_v", "K_v", "ci"),
          ("mu_s_a", "μ_s intercept", MU_S[0], "mu_s", "a", "ci_a"),
          ("mu_s_b", "μ_s slope (1/deg)", MU_S[1], "mu_s", "b_per_deg", "ci_b"),
          ("mu_d_a", "μ_d intercept", MU_D[0], "mu_d", "a", "ci_a"),
          ("mu_d_b", "μ_d slope (1/deg)", MU_D[1], "mu_d", "b_per_deg", "ci_b"))
RESULT_DTYPE = np.dtype([("model", int), ("dataset", int), ("method", "U8"), ("ok", bool), ("seconds", float),
                         ("n_trials", int), ("misclassified", int)]
                        + [(f"{k}{s}", float) for k, *_ in PARAMS for s in ("", "_lo", "_hi")])
DEFAULT_SEED = 20261215   # not a seed the methods were developed on
assert all((r.K_v, r.mu_s, r.mu_d, r.alphas, r.specimens) == (K_V, MU_S, MU_D, ALPHAS, SPECIMENS)
           for _, r, _ in ti.VARIANTS)

_CLEAN = {}   # per worker process: noise-free trials per model (apparatus) or variant pool


def _trials(m: int, d: int, seed: int):
    """Dataset d of model m: ([(meta, samples), ...], never-slides flag per trial as simulated)."""
    label, source, spec = MODELS[m]
    rng = np.random.default_rng([seed, m, d])
    if source == "apparatus":
        if "apparatus" not in _CLEAN:
            _CLEAN["apparatus"] = simulate_set(K_V, MU_S, MU_D, ALPHAS, rate=RATE)
        trials = noisy_set(_CLEAN["apparatus"], SPECIMENS, rng, *spec)
        # c_t = 0.01: tan(alpha) < mu_s never slides, the others break away (apparatus docstring)
        return trials, [math.tan(math.radians(t["alpha_deg"])) < MU_S[0] + MU_S[1] * t["alpha_deg"]
                        for t, _ in trials]
    _, rig, sensors = ti.VARIANTS[spec]
    if m not in _CLEAN:
        _CLEAN[m] = [ti.clean_set(rig, np.random.default_rng([seed, m, 10 ** 6 + p])) for p in range(POOL)]
    clean = _CLEAN[m][d % POOL]
    return ti.dataset(clean, sensors, rig.rate, rng), [t.truth["state"] == "never slides" for t in clean]


def _one(args):
    """Reduce dataset `d` of model `m` with both methods: RESULT_DTYPE rows."""
    m, d, seed, n_boot = args
    trials, never = _trials(m, d, seed)
    rows = []
    for method in METHODS:
        row = np.zeros((), RESULT_DTYPE)
        row["model"], row["dataset"], row["method"], row["n_trials"] = m, d, method, len(trials)
        for k, *_ in PARAMS:
            row[k] = row[f"{k}_lo"] = row[f"{k}_hi"] = np.nan
        t0 = time.process_time()
        try:
            with warnings.catch_warnings():   # ls: a sliding phase left empty is a nan mu_d, counted as failed
                warnings.simplefilter("ignore", RuntimeWarning)
                r = identify_trials(trials, method=method, n_boot=n_boot)
            row["ok"] = True
            row["misclassified"] = int(((~r["table"]["slides"]) != np.array(never)).sum())
            for k, _, _, entry, field, ci in PARAMS:
                row[k] = r[entry][field]
                row[f"{k}_lo"], row[f"{k}_hi"] = r[entry][ci]
        except TrialDataError:
            row["ok"] = False
            row["misclassified"] = -1
        row["seconds"] = time.process_time() - t0
        rows.append(row)
    return rows


def run_study(n_datasets: int, seed: int = DEFAULT_SEED, n_boot: int = 499, workers: int = 1,
              models=None) -> np.ndarray:
    """All models (or the indices `models`) x datasets x methods (RESULT_DTYPE array), on
    `workers` processes."""
    models = range(len(MODELS)) if models is None else models
    jobs = [(m, d, seed, n_boot) for m in models for d in range(n_datasets)]
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            out = list(ex.map(_one, jobs, chunksize=max(1, n_datasets // 2)))
    else:
        out = [_one(j) for j in jobs]
    return np.array([r for rows in out for r in rows], RESULT_DTYPE)


def _present(res) -> list[int]:
    return sorted(set(res["model"].tolist()))


def summarise(res: np.ndarray) -> list[dict]:
    """Per model, method and parameter: n, failures (not identified), relative bias and RMSE
    (of the estimates returned), coverage over all datasets (failures count as misses) and
    over the identified ones, with their Monte Carlo errors."""
    out = []
    for m in _present(res):
        for method in METHODS:
            sel = res[(res["model"] == m) & (res["method"] == method)]
            n = len(sel)
            for k, plabel, truth, *_ in PARAMS:
                ok = sel[sel["ok"] & np.isfinite(sel[k])]     # nan: that estimate not identified
                v = ok[k]
                hit = float(((ok[f"{k}_lo"] <= truth) & (truth <= ok[f"{k}_hi"])).sum())
                cov = hit / n if n else math.nan
                cov_id = hit / len(ok) if len(ok) else math.nan
                out.append({"model": MODELS[m][0], "source": MODELS[m][1], "method": method, "param": k,
                            "label": plabel, "truth": truth, "n": n, "failed": int(n - len(ok)),
                            "bias_rel": float(np.mean(v) / truth - 1) if len(v) else math.nan,
                            "rmse_rel": float(np.sqrt(np.mean((v / truth - 1) ** 2))) if len(v) else math.nan,
                            "sd_rel": float(np.std(v / truth, ddof=1)) if len(v) > 1 else math.nan,
                            "coverage": cov, "coverage_mc": math.sqrt(cov * (1 - cov) / n) if n else math.nan,
                            "coverage_identified": cov_id,
                            "coverage_identified_mc": math.sqrt(cov_id * (1 - cov_id) / len(ok)) if len(ok) else math.nan,
                            "width_rel": float(np.median((ok[f"{k}_hi"] - ok[f"{k}_lo"]) / abs(truth)))
                            if len(v) else math.nan})
    return out


def classification(res: np.ndarray) -> list[dict]:
    """Per model and method: trials reduced and those classified otherwise (never sliding
    vs sliding) than the simulation had them."""
    out = []
    for m in _present(res):
        for method in METHODS:
            sel = res[(res["model"] == m) & (res["method"] == method) & res["ok"]]
            out.append({"model": MODELS[m][0], "method": method, "trials": int(sel["n_trials"].sum()),
                        "misclassified": int(sel["misclassified"].sum()),
                        "datasets_with_errors": int((sel["misclassified"] > 0).sum()), "datasets": len(sel)})
    return out


def _plot_coverage(plt, plotstyle, summary, models, style):
    """Coverage of each 95 % interval per model and method (one panel per parameter)."""
    x = np.arange(len(models))
    fig, axes = plt.subplots(len(PARAMS), 1, figsize=(max(8, 0.55 * len(models)), 2.3 * len(PARAMS)), sharex=True)
    for ax, (k, plabel, *_) in zip(axes, PARAMS):
        for method in METHODS:
            rows = [next(r for r in summary if r["param"] == k and r["method"] == method and r["model"] == mo)
                    for mo in models]
            none = np.array([r["failed"] == r["n"] for r in rows])     # not identified at all
            xs = x + (0.08 if method == "eiv" else -0.08)
            ax.errorbar(xs, np.where(none, np.nan, [r["coverage"] for r in rows]),
                        yerr=[1.96 * r["coverage_mc"] for r in rows], capsize=3, **style[method])
            for xi in xs[none]:
                ax.annotate("not identified", (xi, 0.02), ha="center", va="bottom", fontsize=6, rotation=90,
                            color=style[method]["color"])
        ax.axhline(0.95, color="k", lw=0.8)
        ax.axhline(0.90, color="k", lw=0.8, ls=":")
        ax.set_ylabel(plabel, fontsize=8)
        ax.set_ylim(-0.02, 1.02)
    axes[-1].set_xticks(x, models, rotation=60, ha="right", fontsize=7)
    axes[0].legend(fontsize=7, loc="lower left")
    axes[0].set_title("coverage of the 95 % interval (all datasets; not identified = miss)", fontsize=9)
    return fig, ("Empirical coverage of each 95 % interval per model (error bars: ±1.96 Monte Carlo standard "
                 "errors; solid line 95 %, dotted 90 %, the target).")


def _plot_errors(plt, res, summary, models, style):
    """Relative error of K_v and of the mu_d intercept per dataset, per model and method."""
    x = np.arange(len(models))
    idx = {MODELS[m][0]: m for m in _present(res)}
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.55 * len(models)), 7), sharex=True)
    for ax, (k, plabel, truth, *_) in zip(axes, (PARAMS[0], PARAMS[3])):
        for method in METHODS:
            c = style[method]["color"]
            pos = x + (0.18 if method == "eiv" else -0.18)
            data = [100 * (res[(res["model"] == idx[mo]) & (res["method"] == method) & res["ok"]][k] / truth - 1)
                    for mo in models]
            ax.boxplot([d[np.isfinite(d)] for d in data], positions=pos, widths=0.3, showfliers=False,
                       boxprops=dict(color=c), medianprops=dict(color=c), whiskerprops=dict(color=c),
                       capprops=dict(color=c))
            bias = [next(r for r in summary if r["param"] == k and r["method"] == method and r["model"] == mo)["bias_rel"]
                    for mo in models]
            ax.plot(pos, 100 * np.array(bias), ls="none", marker=style[method]["marker"], color=c, ms=5,
                    label=f"{style[method]['label']}: mean")
        ax.axhline(0, color="k", lw=0.8)
        for lim in (-1, 1):
            ax.axhline(lim, color="k", lw=0.8, ls=":")
        ax.set(ylabel=f"{plabel}: error (%)")
        ax.legend(fontsize=7)
    axes[-1].set_xticks(x, models, rotation=60, ha="right", fontsize=7)
    return fig, ("Relative error of K_v and of the μ_d intercept per dataset (boxes: quartiles, whiskers 1.5 IQR, "
                 "markers the mean = bias); dotted: ±1 %, the bias target.")


def _plots(summary, res, out: Path) -> list[tuple[str, str]]:
    from . import plotstyle
    plt = plotstyle.pyplot()
    models = [MODELS[m][0] for m in _present(res)]
    style = {"eiv": {**plotstyle.series(0), "label": "errors-in-variables (eiv)"},
             "ls": {**plotstyle.series(1), "label": "today's method (ls)"}}
    figs = []
    for stem, (fig, caption) in (("coverage", _plot_coverage(plt, plotstyle, summary, models, style)),
                                 ("errors", _plot_errors(plt, res, summary, models, style))):
        fig.tight_layout()
        plotstyle.save(fig, out / stem)
        figs.append((f"{stem}.png", caption))
    return figs


def _fmt(x, f):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, f)


def _pct(r, key):
    return f"{_fmt(100 * r[key], '.1f')} ± {_fmt(100 * r[key + '_mc'], '.1f')} %"


def _md_intro(meta) -> list[str]:
    return ["# Coverage study of the friction-apparatus reduction", "",
            f"Generated by `{meta['command']}` ({meta['datasets']} datasets per model, seed {meta['seed']}, "
            f"{meta['n_boot']} bootstrap resamples per K_v interval; {meta['wall_s']:.0f} s wall, "
            f"{meta['cpu_s']:.0f} s CPU in {meta['workers']} worker process(es) on {meta['machine']}).", "",
            "**SYNTHETIC data**, Table 2 E truth (K_v = "
            f"{K_V:g} N/mm^1.5, μ_s = {MU_S[0]:g} {MU_S[1]:+g} α, μ_d = {MU_D[0]:g} {MU_D[1]:+g} α, "
            f"α = {', '.join(f'{a:g}' for a in ALPHAS)}°, {SPECIMENS} specimens; at 5° tan α = 0.0875 < μ_s = 0.1205), "
            "fresh noise seeds the methods were not developed on, from two simulators:", "",
            "- **apparatus** (the first five models): the virtual apparatus the reduction was developed on "
            f"(`harness/apparatus.py`, c_t = 0.01, {RATE:g} Hz). Noise: relative on F_a and F_v (y and θ exact), "
            "or 3 % on the forces plus absolute sensor noise on y and θ.",
            "- **indep.** (the others): a second simulator written without it (`harness/trials_independent.py`, "
            "module docstring): tangential compliance Mindlin-type (c K_v √d_n, c solved per specimen so that "
            "the ball breaks away at a drawn 1-50 % of the descent), Mindlin c = 1 (the paper's shaft-vertical "
            "stick: no stick phase to see where tan α > μ_s), linear (k_t 0.5-5 N/mm) and none (rigid) — with "
            "those two the ball slips at first touch and slides to the end at every α, 5° included; noise "
            "relative (1 %, 3 %), additive (2 mN), on y and θ; a force offset (±20 mN) with drift (±0.2 mN/s) and "
            "50 approach samples; 1 % spikes with 5 % dropped samples; 100 and 1000 Hz. "
            f"{POOL} noise-free sets per variant (each specimen its own compliance and breakaway), dataset d "
            f"uses set d mod {POOL}.", "",
            "Methods (`python -m harness identify --method ...`): **ls**, the earlier reduction; **eiv**, the "
            "errors-in-variables reduction with the classification of docs/model.md §5.2 (derived in the "
            "docstring of `harness/identify.py`).", "",
            "Bias and RMSE are relative to the truth, over the datasets where the estimate was identified; "
            "coverage is the fraction of all datasets whose 95 % interval contains the truth (not identified = "
            "a miss), then of the identified ones, ± the Monte Carlo standard error √(p(1−p)/N). Target "
            "(issues 14, 23): |bias| ≤ 1 % for the μ_d intercept, coverage ≥ 90 % for K_v and both intercepts.", ""]


def _md_param(summary, k, plabel, truth) -> list[str]:
    md = [f"## {plabel} (truth {truth:g})", "",
          "| model | method | bias | RMSE | coverage | coverage where identified | identified | median width |",
          "|---|---|---|---|---|---|---|---|"]
    for r in summary:
        if r["param"] == k:
            md.append(f"| {r['model']} | {r['method']} | {_fmt(100 * r['bias_rel'], '+.3f')} % | "
                      f"{_fmt(100 * r['rmse_rel'], '.3f')} % | {_pct(r, 'coverage')} | {_pct(r, 'coverage_identified')} | "
                      f"{r['n'] - r['failed']}/{r['n']} | {_fmt(100 * r['width_rel'], '.3g')} % |")
    return md + [""]


def _md_classification(classes) -> list[str]:
    md = ["## Classification (eiv): trials called never sliding / sliding otherwise than simulated", "",
          "| model | trials | misclassified | datasets with any |", "|---|---|---|---|"]
    md += [f"| {c['model']} | {c['trials']} | {c['misclassified']} | {c['datasets_with_errors']}/{c['datasets']} |"
           for c in classes if c["method"] == "eiv"]
    return md + [""]


def _md_target(summary) -> list[str]:
    """Per model (eiv) against the target; mu_s judged where identified (a dataset without a
    breakaway in it cannot identify it, and says so)."""
    md = ["## Against the target (eiv)", "",
          "| model | K_v bias | K_v coverage | μ_s intercept coverage where identified (identified) | "
          "μ_d intercept bias | μ_d intercept coverage | met |", "|---|---|---|---|---|---|---|"]
    for label in dict.fromkeys(r["model"] for r in summary):
        row = {r["param"]: r for r in summary if r["model"] == label and r["method"] == "eiv"}
        rk, rs, rd = row["K_v"], row["mu_s_a"], row["mu_d_a"]
        s_ok = rs["failed"] == rs["n"] or rs["coverage_identified"] >= 0.90
        met = abs(rd["bias_rel"]) <= 0.01 and rk["coverage"] >= 0.90 and rd["coverage"] >= 0.90 and s_ok
        s_txt = ("not identified (no breakaway seen)" if rs["failed"] == rs["n"] else
                 f"{_pct(rs, 'coverage_identified')} ({rs['n'] - rs['failed']}/{rs['n']})")
        md.append(f"| {label} | {100 * rk['bias_rel']:+.3f} % | {_pct(rk, 'coverage')} | {s_txt} | "
                  f"{100 * rd['bias_rel']:+.3f} % | {_pct(rd, 'coverage')} | {'yes' if met else '**no**'} |")
    n = summary[0]["n"]
    return md + ["", f"'met' compares the point estimates with the target; with {n} datasets per model a "
                 f"coverage of 95 % has a Monte Carlo standard error of {100 * math.sqrt(0.95 * 0.05 / n):.1f} %, "
                 "so an observed coverage less than two of them below 90 % does not show that the interval "
                 "undercovers.", ""]


def write_report(res, summary, out, meta) -> Path:
    out = Path(out)
    figs = _plots(summary, res, out)
    md = _md_intro(meta) + _md_target(summary) + _md_classification(classification(res))
    for k, plabel, truth, *_ in PARAMS:
        md += _md_param(summary, k, plabel, truth)
    md += ["## Plots", ""] + [f"![{cap}]({name})\n\n{cap}\n" for name, cap in figs]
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
          workers: int = 1, models=None) -> tuple[Path, list]:
    """Run the study (all models, or the indices `models`) and write datasets.csv,
    summary.json, report.md and the plots in `out`; returns the report's path and the summary."""
    from . import plotstyle
    plotstyle.pyplot()          # the plots' extra is there before a long run, not after
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    machine = _machine()
    t0, c0 = time.time(), time.process_time()
    res = run_study(n_datasets, seed, n_boot, workers, models)
    meta = {"command": command, "datasets": n_datasets, "seed": seed, "n_boot": n_boot, "workers": workers,
            "wall_s": time.time() - t0, "cpu_s": float(res["seconds"].sum()) + time.process_time() - c0,
            "machine": machine}
    summary = summarise(res)
    np.savetxt(out / "datasets.csv", np.column_stack([res[c] for c in RESULT_DTYPE.names]), delimiter=",",
               fmt="%s", header=",".join(RESULT_DTYPE.names), comments="")
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary,
                                                  "classification": classification(res)}, indent=1) + "\n")
    return write_report(res, summary, out, meta), summary
