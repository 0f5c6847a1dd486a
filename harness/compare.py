"""Compare a result with a scenario's reference, per variable.

Two checks per output variable:
- tolerance: at every reference sample, |y - y_ref| <= abs + rel * |y_ref| (the result is
  interpolated linearly onto the reference's times);
- fmpy's epsilon band (fmpy.util.validate_signal, as in fmpy.util.validate_result and the
  FMI cross-check): the fraction of result samples outside a band around the reference
  (10 % of its range, +-20 samples wide) must not exceed the scenario's
  max_outlier_fraction.
"""
from __future__ import annotations

import numpy as np


def compare(result: np.ndarray, reference: np.ndarray, scn) -> list[dict]:
    """One row per output of `scn`: worst deviation (and where), its allowance, the
    outlier fraction and whether the variable passes."""
    from fmpy.util import validate_signal

    t, t_ref = result["time"], reference["time"]
    rows = []
    for name in scn.outputs:
        y = np.asarray(result[name], dtype=float)
        y_ref = np.asarray(reference[name], dtype=float)
        tol = scn.tolerances[name]
        row = {"variable": name, "abs": tol["abs"], "rel": tol["rel"]}
        if t[-1] < t_ref[-1] or t[0] > t_ref[0]:
            row.update(passed=False, max_dev=np.inf, t_worst=float(t[-1]), allowed=0.0,
                       ratio=np.inf, outliers=1.0,
                       note=f"result covers {t[0]:g}..{t[-1]:g} s, reference "
                            f"{t_ref[0]:g}..{t_ref[-1]:g} s")
            rows.append(row)
            continue
        dev = np.abs(np.interp(t_ref, t, y) - y_ref)
        allowed = tol["abs"] + tol["rel"] * np.abs(y_ref)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(dev == 0, 0.0, dev / allowed)
        k = int(np.argmax(ratio))
        _, _, _, out = validate_signal(t=t, y=y, t_ref=t_ref.copy(), y_ref=y_ref)
        frac = float(np.mean(out))
        row.update(max_dev=float(dev.max()), t_worst=float(t_ref[k]), dev=float(dev[k]),
                   allowed=float(allowed[k]), ratio=float(ratio[k]), outliers=frac,
                   passed=bool(ratio[k] <= 1 and frac <= scn.max_outlier_fraction))
        rows.append(row)
    return rows


def _g(x, unit=""):
    return f"{x:.3g}{' ' + unit if unit else ''}" if np.isfinite(x) else "inf"


def format_table(summaries: list[dict], units: dict) -> str:
    """The pass/fail table: per scenario its worst variable (largest deviation relative
    to its allowance), and for a failed scenario every failing variable; a scenario that
    was not compared gets its note instead."""
    head = ("scenario", "result", "variable", "|dev|", "allowed", "dev/allowed",
            "at t [s]", "outliers")
    lines = []  # (columns, note or None)
    for s in summaries:
        rows = s.get("rows") or []
        if not rows:
            lines.append(((s["scenario"], s["status"]), s.get("note", "")))
            continue
        worst = max(rows, key=lambda r: r["ratio"])
        shown = [worst] + [r for r in rows if not r["passed"] and r is not worst]
        frac = max(r["outliers"] for r in rows)
        for i, r in enumerate(shown):
            u = units.get(r["variable"], "")
            lines.append(((s["scenario"] if i == 0 else "", s["status"] if i == 0 else "",
                           r["variable"], _g(r.get("dev", r["max_dev"]), u),
                           _g(r["allowed"], u), _g(r["ratio"]), f"{r['t_worst']:.3f}",
                           f"{100 * (frac if i == 0 else r['outliers']):.1f} %"), None))
    widths = [max([len(head[j])] + [len(c[j]) for c, _ in lines if j < len(c)])
              for j in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    for cols, note in lines:
        if note is None:
            out.append(fmt.format(*cols).rstrip())
        else:
            out.append(f"{cols[0]:<{widths[0]}}  {cols[1]:<{widths[1]}}  {note}")
    return "\n".join(out)
