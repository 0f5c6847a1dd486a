"""Sensitivity of a sweep's output (harness/sweep): first-order indices and plots.

Indices, over the sweep's points (role "point", status ok), for each numeric axis x_i
(log10 x_i for log-scaled axes):
- SRC: standardized regression coefficients beta_i·sd(x_i)/sd(y) of a linear least-squares
  fit y ~ x (their squares sum to R² for uncorrelated inputs); also of log10 y.
- S1: the first-order Sobol index estimated from the samples, Var(E[y | x_i]) / Var(y),
  with E[y | x_i] the mean of y over the points sharing x_i's level (factorial) or over
  quantile bins of x_i (sampled designs; biased up by ~(bins-1)/n).
Plots: the output against each axis; a map over two axes (default K_v x the first mu
axis): Fig. 14 generalised, the tip's deviation from its base run.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import plotstyle
from .plotstyle import format_si
from .sweep.spec import PSET, STATUS_FAILED, STATUS_OK
from .sweep.table import read_results

# unit of an output column "<variable>@<t>" by its variable (the FMU's units)
OUTPUT_UNITS = {"tip_dev": "m", "tip.x": "m", "tip.y": "m", "proximal.F_x": "N",
                "contact.F_n": "N", "contact.F_t": "N"}


def output_name(sw) -> str:
    t = max(sw.times)
    return sw.report.get("output", f"tip_dev@{t:g}" if sw.baseline else
                         f"{sw.outputs[0]}@{t:g}")


def output_label(name: str) -> tuple[str, str]:
    """(quantity, SI unit) of an output column: 'tip_dev@0.4' -> ('tip deviation at
    0.4 s', 'm')."""
    var, _, t = name.partition("@")
    quantity = "tip deviation" if var == "tip_dev" else var
    return quantity + (f" at {t} s" if t else ""), OUTPUT_UNITS.get(var, "")


def data(sw, table):
    """(rows of the ok points, {axis: values in the axis' unit}, y, failed rows)."""
    rows = read_results(table)
    pts = [r for r in rows if r["role"] == "point"]
    ok = [r for r in pts if r["status"] == STATUS_OK]
    failed = [r for r in pts if r["status"] == STATUS_FAILED]
    y = np.array([float(r[output_name(sw)]) for r in ok])
    cols = {}
    for a in sw.axes:
        vals = [r[a.name] for r in ok]
        cols[a.name] = vals if a.name == PSET else np.array(vals, dtype=float)
    return ok, cols, y, failed


def src(X: np.ndarray, y: np.ndarray):
    """Standardized regression coefficients of y on the columns of X, and R²."""
    Xs = (X - X.mean(0)) / X.std(0)
    ys = (y - y.mean()) / y.std()
    A = np.column_stack([np.ones(len(y)), Xs])
    beta, *_ = np.linalg.lstsq(A, ys, rcond=None)
    r2 = 1 - np.sum((ys - A @ beta) ** 2) / np.sum(ys ** 2)
    return beta[1:], float(r2)


def _groups(x, n, bins=None) -> np.ndarray:
    """Group index of each sample: x's level if few levels, else its quantile bin."""
    x = np.asarray(x)
    levels = np.unique(x)
    if len(levels) <= 12:
        return np.searchsorted(levels, x)
    bins = bins or max(4, min(12, int(math.sqrt(n))))
    edges = np.quantile(x, np.linspace(0, 1, bins + 1))
    return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)


def first_order(x, y: np.ndarray, bins: int | None = None) -> float:
    """Var(E[y | x]) / Var(y) from samples: by x's levels if few, else quantile bins.
    With g groups and no effect of x its expectation is about (g - 1)/n (the noise floor)."""
    k = _groups(x, len(y), bins)
    groups = [y[k == i] for i in np.unique(k)]
    mean = y.mean()
    between = sum(len(g) * (g.mean() - mean) ** 2 for g in groups) / len(y)
    return float(between / y.var()) if y.var() > 0 else 0.0


def noise_floor(x, n: int) -> float:
    return (len(np.unique(_groups(x, n))) - 1) / n


def indices(sw, cols, y) -> list[dict]:
    axes = [a for a in sw.axes if a.name != PSET and len(np.unique(cols[a.name])) > 1]
    out = []
    if not axes or len(y) < len(axes) + 2:
        return out
    X = np.column_stack([np.log10(cols[a.name]) if a.log else cols[a.name] for a in axes])
    b, r2 = src(X, y)
    blog, r2log = (src(X, np.log10(y)) if np.all(y > 0) else ([math.nan] * len(axes), math.nan))
    for k, a in enumerate(axes):
        out.append({"axis": a.name, "log": a.log, "src": float(b[k]), "src_log": float(blog[k]),
                    "s1": first_order(X[:, k], y), "floor": noise_floor(X[:, k], len(y)),
                    "r2": r2, "r2_log": r2log})
    if PSET in cols and len(set(cols[PSET])) > 1:
        out.append({"axis": PSET, "log": False, "src": math.nan, "src_log": math.nan,
                    "s1": first_order(np.array(cols[PSET]), y),
                    "floor": noise_floor(np.array(cols[PSET]), len(y)), "r2": r2,
                    "r2_log": r2log})
    return out


def _label(a):
    return f"{a.name} ({a.unit})" if a.unit else a.name


def plot_axes(sw, cols, y, ylabel, path) -> list[Path]:
    """The output (already scaled to its prefixed unit) against each numeric axis; one
    series per parameter set. Writes path.png and path.svg."""
    plt = plotstyle.pyplot()
    num = [a for a in sw.axes if a.name != PSET and len(np.unique(cols[a.name])) > 1]
    groups = cols.get(PSET)
    fig, axs = plt.subplots(1, len(num), figsize=(3.6 * len(num), 3.2), squeeze=False)
    for ax, a in zip(axs[0], num):
        x = cols[a.name]
        if groups is None:
            ax.plot(x, y, **{**plotstyle.series(0), "linestyle": "none"}, alpha=0.8)
        else:
            for i, g in enumerate(dict.fromkeys(groups)):
                m = np.array([v == g for v in groups])
                order = np.argsort(x[m])
                st = plotstyle.series(i)
                if sw.design != "factorial":
                    st["linestyle"] = "none"
                ax.plot(x[m][order], y[m][order], label=g, **st)
            ax.legend()
        if a.log:
            ax.set_xscale("log")
        if np.all(y > 0):
            ax.set_yscale("log")
        ax.set_xlabel(_label(a))
        ax.set_ylabel(ylabel)
    fig.tight_layout()
    return plotstyle.save(fig, path)


def map_axes(sw):
    names = [a.name for a in sw.axes]
    if "map" in sw.report:
        return sw.report["map"]
    mus = [n for n in names if n.startswith("vessel.mu")]
    if "vessel.K_v" in names and mus:
        return ["vessel.K_v", mus[0]]
    return None


def plot_map(sw, cols, y, quantity, unit, path) -> bool:
    """The output over two axes (log10 of it if all positive), path.png and path.svg."""
    pair = map_axes(sw)
    if not pair:
        return False
    plt = plotstyle.pyplot()
    ax_by = {a.name: a for a in sw.axes}
    a, b = ax_by[pair[0]], ax_by[pair[1]]
    x1, x2 = cols[a.name], cols[b.name]
    z = np.log10(y) if np.all(y > 0) else y
    fig, ax = plt.subplots(figsize=(5.2, 4))
    ax.grid(False)  # a map: no grid lines over the colours
    u1, u2 = np.unique(x1), np.unique(x2)
    if sw.design == "factorial" and len(u1) * len(u2) == len(y):
        grid = np.full((len(u2), len(u1)), np.nan)
        for v1, v2, v in zip(x1, x2, z):
            grid[np.searchsorted(u2, v2), np.searchsorted(u1, v1)] = v
        m = ax.pcolormesh(u1, u2, grid, shading="nearest")
    else:
        t1 = np.log10(x1) if a.log else x1
        m = ax.scatter(t1, x2, c=z, s=22, cmap="viridis")
        if a.log:
            ticks = ax.get_xticks()
            ax.set_xticks(ticks)
            ax.set_xticklabels([f"{10 ** t:.3g}" for t in ticks])
            ax.set_xlim(t1.min(), t1.max())
    if a.log and sw.design == "factorial":
        ax.set_xscale("log")
    fig.colorbar(m, ax=ax, label=f"log10({quantity} / {unit})" if z is not y and unit
                 else ("log10 " if z is not y else "") + plotstyle.axis_label(quantity, unit))
    ax.set_xlabel(_label(a))
    ax.set_ylabel(_label(b))
    others = [n for n in cols if n not in pair and len(set(cols[n])) > 1]
    ax.set_title(quantity + (f" (over {', '.join(others)})" if others else ""))
    fig.tight_layout()
    plotstyle.save(fig, path)
    return True


def _fmt(v, spec=".3f"):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def report(sw, table, out) -> Path:
    """out/report.md with the indices, the plots (PNG) and the failed points."""
    out = Path(out)
    ok, cols, y, failed = data(sw, table)
    name = output_name(sw)
    quantity, si_unit = output_label(name)
    k, unit = plotstyle.si_prefix(y, si_unit) if si_unit else (1.0, "")
    lines = [f"# Sweep `{sw.name}`", "", sw.description, "",
             f"- design: {sw.design}" + (f", {sw.samples} samples (seed {sw.seed})"
                                        if sw.design != "factorial" else ""),
             f"- base scenario: `{sw.scenario.name}`, 0..{sw.scenario.stop_time:g} s, output "
             f"interval {sw.scenario.output_interval:g} s",
             "- axes: " + "; ".join(
                 f"`{a.name}` " + (f"{a.dist}{tuple(round(a.display(v), 6) for v in a.args)}"
                                   if a.kind == "distribution" else
                                   f"{len(a.values)} values " + (
                                       ", ".join(Path(v).stem for v in a.values)
                                       if a.name == PSET else
                                       f"{a.display(min(a.values)):.4g}..{a.display(max(a.values)):.4g}"))
                 + (f" {a.unit}" if a.unit else "") + (" (log)" if a.log else "")
                 for a in sw.axes),
             ]
    if sw.baseline:
        lines.append("- baseline (each point's base run): " + ", ".join(
            f"`{k}` = {Path(v).stem if k == PSET else v}" for k, v in sw.baseline.items()))
    lines += [f"- points: {len(ok)} ok, {len(failed)} failed; output `{name}`", ""]
    if len(y):
        lines += [f"`{name}`: min {format_si(y.min(), si_unit, 4)}, median "
                  f"{format_si(float(np.median(y)), si_unit, 4)}, max {format_si(y.max(), si_unit, 4)}",
                  ""]
    ind = indices(sw, cols, y) if len(y) > 2 else []
    if ind:
        lines += ["## First-order sensitivity indices", "",
                  f"Of `{name}`; SRC on the axis (log10 for log axes), R² = {ind[0]['r2']:.3f} "
                  f"(of y) and {_fmt(ind[0]['r2_log'])} (of log10 y); S1 = Var(E[y|x])/Var(y) "
                  "from the samples by levels or quantile bins of x; an axis without effect gets "
                  "S1 of about its noise floor (groups - 1)/n.", "",
                  "| axis | SRC (y) | SRC (log10 y) | S1 | S1 noise floor |",
                  "|---|---|---|---|---|"]
        lines += [f"| `{r['axis']}`{' (log)' if r['log'] else ''} | {_fmt(r['src'])} | "
                  f"{_fmt(r['src_log'])} | {_fmt(r['s1'])} | {_fmt(r['floor'])} |" for r in ind]
        rank = sorted(ind, key=lambda r: -r["s1"])
        weak = [r["axis"] for r in ind if r["s1"] < 2 * r["floor"]]
        lines += ["", "Ranking by S1: " + " > ".join(f"`{r['axis']}` ({r['s1']:.2f})"
                                                    for r in rank) + "."
                  + (f" Not distinguishable from no effect (S1 < 2x its noise floor): "
                     f"{', '.join(f'`{w}`' for w in weak)}." if weak else ""), ""]
    if len(y):
        plot_axes(sw, cols, k * y, plotstyle.axis_label(quantity, unit), out / "sens_axes")
        lines += ["## Output against each axis", "",
                  "![](sens_axes.png) ([SVG](sens_axes.svg))", ""]
        if len(y) > 3 and plot_map(sw, cols, k * y, quantity, unit, out / "sens_map"):
            lines += [f"## Map over {' x '.join(map_axes(sw))}", "",
                      "![](sens_map.png) ([SVG](sens_map.svg))", ""]
    if failed:
        lines += ["## Failed points", "", "| id | message |", "|---|---|"]
        lines += [f"| {r['id']} | {r['message'][:300].replace('|', '/')} |" for r in failed[:20]]
        lines.append("")
    sims = [float(r["sim_s"]) for r in ok if r.get("sim_s")]
    if sims:
        lines += [f"Simulation time per run: mean {np.mean(sims):.2f} s (of {len(sims)} runs "
                  "timed in this table).", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
