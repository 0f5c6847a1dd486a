"""`python -m harness paper --out DIR`: reproduce the paper's simulation results (§3.2,
Fig. 14) through the FMU and write DIR/report.md with its figures and tables.

The runs are the paper scenario family of models/scenarios/ (paper_{SET}_a{ALPHA}.json:
Table 2 sets from models/parameters/*.ssv, bend geometry of SPEC 3), plus the SPEC 6
variants of each: clearance R_v = 0.6 mm (x_bend by the SPEC 3 formula), the literal
Table 1 density, and the coulomb friction law. Fig. 14's quantity is the distance of the
TE, ET and EE tips from the TT tip at the stop time (0.4 s), per alpha.
"""
from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import scenario, simulate

SETS = ("TT", "TE", "ET", "EE")
ALPHAS = (5, 8, 12, 15, 20, 25)
# what the paper reports (§3.2), mm
PAPER_KV_MIN = 0.076      # ET and EE differ from TT by more than this
PAPER_TE_MAX = 0.00043    # TE differs from TT by less than this
RATIO_MIN = 100           # SPEC 6: K_v effect / mu effect must exceed this
R_V_CLEARANCE = 6e-4      # m
VARIANTS = {
    "baseline": "the paper scenario (R_v = R_c = 0.5 mm, density 6.5e3 kg/m3, ikuta)",
    "clearance": "R_v = 0.6 mm, x_bend = n l - (R_v - R_c)/sin(alpha) (SPEC 3)",
    "density": "Table 1's literal density 6.5e6 kg/m3",
    "coulomb": "friction.law = 2 (regularised coulomb, k_t from the FMU's default)",
}
# why a variant can leave the tips where they were (shown only when it does, < 1e-9 mm)
VARIANT_NOTES = {
    "density": "no effect at all: the FMU's default solver is quasi-static (inertia is "
               "left out, catheter_physics/implicit.py), so the density does not enter; "
               "SPEC 2 expected a negligible effect at 1 mm/s.",
    "coulomb": "the same end state as ikuta, as SPEC 4 expects when every contact "
               "slides (both laws then give mu_d |f_n|).",
}
STYLE = {"TT": dict(color="k", ls="-"), "TE": dict(color="tab:blue", ls="--"),
         "ET": dict(color="tab:red", ls="-"), "EE": dict(color="tab:orange", ls="--")}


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


def claims(rows) -> list[tuple]:
    """(claim, the paper's number, the model's number, holds) for one variant's Fig. 14."""
    kv = min(min(r["d_ET_mm"], r["d_EE_mm"]) for r in rows)
    te = max(r["d_TE_mm"] for r in rows)
    ratio = min(r["ratio_Kv_mu"] for r in rows)
    return [
        ("ET and EE tips differ from TT by more than (mm)", f"> {PAPER_KV_MIN}",
         f"min {kv:.4g}", kv > PAPER_KV_MIN),
        ("TE tip differs from TT by less than (mm)", f"< {PAPER_TE_MAX}",
         f"max {te:.3g}", te < PAPER_TE_MAX),
        ("K_v effect / mu effect, min(ET, EE)/TE (SPEC 6)", f"> {RATIO_MIN}",
         f"min {ratio:.4g}", ratio > RATIO_MIN),
    ]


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
    """Centerline and walls of the bend geometry (SPEC 3) from x = x0 to `length` past
    the kink: the tube of points within R_v of the centerline (the inner wall is the
    mitred corner, the outer wall an arc about the kink)."""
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
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path) -> None:
    """PNG at 80 dpi with a 64-colour palette (a quarter of the size; the report is
    committed)."""
    import io

    import matplotlib.pyplot as plt
    from PIL import Image

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    buf.seek(0)
    Image.open(buf).convert("RGB").quantize(colors=64).save(path, optimize=True)


def plot_fig14(tables: dict, path: Path) -> None:
    plt = _plt()
    variants = list(tables)
    fig, axes = plt.subplots(1, len(variants), figsize=(3.2 * len(variants) + 0.8, 3.4),
                             sharey=True, squeeze=False)
    for ax, v in zip(axes[0], variants):
        rows = tables[v]
        a = [r["alpha_deg"] for r in rows]
        for s in ("TE", "ET", "EE"):
            ax.semilogy(a, [max(r[f"d_{s}_mm"], 1e-12) for r in rows], marker="o", ms=4,
                        label=s, **STYLE[s])
        ax.axhline(PAPER_KV_MIN, color="tab:red", ls=":", lw=1, label="paper: ET, EE > 0.076")
        ax.axhline(PAPER_TE_MAX, color="tab:blue", ls=":", lw=1, label="paper: TE < 0.00043")
        ax.set_title(v, fontsize=9)
        ax.set_xlabel("alpha (deg)")
        ax.grid(True, which="both", lw=0.3)
    axes[0][0].set_ylabel("distance from TT tip at 0.4 s (mm)")
    axes[0][-1].legend(fontsize=7, loc="best")
    _save(fig, path)


def plot_shapes(results, geometry, alphas, variant, n, path: Path, zoom=False) -> None:
    """The chain at the stop time in the vessel per alpha; true scale, or (zoom) the
    last 1.4 mm with y stretched to show the sets apart."""
    plt = _plt()
    cols = min(3, len(alphas))
    rows_ = math.ceil(len(alphas) / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.6 * cols, 2.6 * rows_), squeeze=False)
    for ax, a in zip(axes.flat, alphas):
        x_bend, alpha, R_v, l = geometry[variant, a]
        center, inner, outer = vessel_outline(x_bend, alpha, R_v, -0.2e-3, 1.5e-3)
        ax.plot(*1e3 * center.T, color="0.6", ls="-.", lw=0.8)
        if not zoom:
            for w in (inner, outer):
                ax.plot(*1e3 * w.T, color="0.3", lw=1.2)
        for s in SETS:
            pts = catheter_points(results[variant, s, a], n, l)
            ax.plot(*1e3 * pts.T, lw=1.2, label=s, **STYLE[s])
            ax.plot(*1e3 * pts[-1], "o", color=STYLE[s]["color"], ms=3)
        ax.set_title(f"alpha = {a} deg", fontsize=9)
        if zoom:
            tips = [catheter_points(results[variant, s, a], n, l)[-1] for s in SETS]
            ax.set_xlim(1.1, 2.5)
            ax.set_ylim(-0.01, 1e3 * max(t[1] for t in tips) * 1.3 + 0.01)
        else:
            ax.set_aspect("equal")
            ax.set_xlim(0.2, 3.0)
            ax.set_ylim(-0.7, 0.9)
        ax.tick_params(labelsize=7)
        ax.grid(zoom, lw=0.3)
    for ax in axes.flat[len(alphas):]:
        ax.axis("off")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.supxlabel("x (mm)", fontsize=9)
    fig.supylabel("y (mm)" + (" (stretched)" if zoom else ""), fontsize=9)
    fig.suptitle(f"catheter at 0.4 s ({variant}); dash-dot: vessel centerline"
                 + ("" if zoom else ", solid grey: walls"), fontsize=9)
    _save(fig, path)


def plot_tips(results, alphas, variant, path: Path) -> None:
    plt = _plt()
    cols = min(3, len(alphas))
    rows_ = math.ceil(len(alphas) / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.6 * cols, 2.6 * rows_), squeeze=False)
    for ax, a in zip(axes.flat, alphas):
        for s in SETS:
            r = results[variant, s, a]
            ax.plot(1e3 * r["tip.x"], 1e3 * r["tip.y"], lw=1.2, label=s, **STYLE[s])
        ax.set_title(f"alpha = {a} deg", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    for ax in axes.flat[len(alphas):]:
        ax.axis("off")
    axes[0][0].legend(fontsize=7)
    fig.supxlabel("tip x (mm)", fontsize=9)
    fig.supylabel("tip y (mm)", fontsize=9)
    fig.suptitle(f"tip trajectories 0..0.4 s ({variant})", fontsize=9)
    _save(fig, path)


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


def report(out: Path, tables, results, variants, alphas, fmu, sets_values, timing) -> str:
    base = tables["baseline"]
    holds = lambda ok: "**holds**" if ok else "**does not hold**"  # noqa: E731
    lines = [
        "# Paper reproduction: catheter-vessel contact and friction through the FMU",
        "",
        "Generated by `python -m harness paper --out DIR` (harness/paper.py); every number "
        "below is measured from FMU runs (fmpy, co-simulation, communication step "
        f"{timing['interval'] * 1e3:g} ms) of `{fmu.name}` with {timing['n']} links. "
        "The paper's numbers are from its §3.2 and Fig. 14.",
        "",
        "## Setup",
        "",
        "- Scenario family: `models/scenarios/paper_{SET}_a{ALPHA}.json`, SPEC 6: Table 1 "
        "catheter (`models/parameters/catheter_table1.ssv`), R_v = R_c = 0.5 mm, bend "
        f"geometry of SPEC 3 (kink at x_bend = {timing['x_bend']}: the straight tip "
        "touches the inclined wall at t = 0), v_proximal = 1 mm/s, ikuta friction, "
        "0..0.4 s.",
        f"- alpha = {', '.join(map(str, alphas))} deg.",
        "- Table 2 sets, applied from `models/parameters/{TT,TE,ET,EE}.ssv` (paper units):",
        "",
        _md_table(["set", "K_v (N/mm^1.5)", "mu_s", "mu_d"], [
            (s, f"{v['vessel.K_v'] / 1e3 ** 1.5:.4g}", _mu(v, "s"), _mu(v, "d"))
            for s, v in sets_values.items()]),
        "",
        "## Fig. 14: distance of each set's tip from TT's at 0.4 s",
        "",
        "![Fig. 14](fig14.png)",
        "",
        _md_table(["alpha (deg)", "TE (mm)", "ET (mm)", "EE (mm)", "min(ET, EE)/TE",
                   "EE vs ET (mm)"],
                  [(r["alpha_deg"], f"{r['d_TE_mm']:.3g}", f"{r['d_ET_mm']:.4g}",
                    f"{r['d_EE_mm']:.4g}", f"{r['ratio_Kv_mu']:.4g}", f"{r['d_EE_ET_mm']:.3g}")
                   for r in base]),
        "",
        "Data: `fig14.csv`. The last column is mu's effect at the stiff wall (EE vs ET), "
        "which the paper does not report.",
        "",
        "## The paper's claims next to the model's numbers",
        "",
        _md_table(["claim", "paper", "model", "verdict"],
                  [(c, p, m, holds(ok)) for c, p, m, ok in claims(base)]),
        "",
    ]
    n_hold = sum(ok for *_, ok in claims(base))
    kv = [min(r["d_ET_mm"], r["d_EE_mm"]) for r in base]
    lo, hi = int(np.argmin(kv)), int(np.argmax(kv))
    lines += [f"In the baseline, {n_hold} of 3 hold. The K_v effect (min of ET, EE) ranges "
              f"from {kv[lo]:.3g} mm (alpha = {base[lo]['alpha_deg']} deg) to {kv[hi]:.3g} mm "
              f"(alpha = {base[hi]['alpha_deg']} deg), against the paper's > "
              f"{PAPER_KV_MIN} mm at every alpha. Our vessel centerlines are a "
              "reconstruction (the paper's Fig. 6 equations are not available, SPEC 3), so "
              "the absolute distances are not expected to match; the qualitative result, "
              "K_v matters far more than mu, is the ratio row.", ""]
    lines += ["## Catheter in the vessel at 0.4 s", "",
              "From the joint.q[i] outputs: base at (proximal.x, 0) pointing +x, link k "
              "along q_1 + ... + q_k, links of catheter.link_length; the vessel is the "
              "bend at vessel.x_bend with angle alpha and radius vessel.R_v. With "
              "R_v = R_c every point off the vessel's centerline is in contact: the wall "
              "is a delta^1.5 foundation without play (SPEC 4).", "",
              "![shapes](shapes.png)", "", "Near the bend, y stretched:", "",
              "![shapes, zoomed](shapes_zoom.png)", "",
              "Tip positions at 0.4 s (mm): `tips.csv`.", "",
              "## Tip trajectories", "", "![tips](tip_trajectories.png)", ""]
    if variants:
        lines += ["## Variants (SPEC 6)", ""]
        lines += [f"- **{v}**: {VARIANTS[v]}" for v in variants]
        lines += ["", "![Fig. 14 of the variants](fig14_variants.png)", ""]
        rows = []
        for v in ["baseline", *variants]:
            cl = claims(tables[v])
            rows.append((v, *(f"{m} ({'holds' if ok else 'does not hold'})"
                              for _, _, m, ok in cl)))
        lines += [_md_table(["variant", "ET, EE vs TT (mm; paper > 0.076)",
                             "TE vs TT (mm; paper < 0.00043)",
                             "min(ET, EE)/TE (SPEC 6: > 100)"], rows), ""]
        moved = {v: {s: max(float(np.linalg.norm(tip(results[v, s, a])
                                                 - tip(results["baseline", s, a])))
                            for a in alphas) for s in SETS} for v in variants}
        lines += ["Largest tip displacement of a variant from the baseline, over alpha "
                  "(mm, at 0.4 s):", ""]
        lines += [_md_table(["variant", *SETS],
                            [(v, *(f"{moved[v][s]:.3g}" for s in SETS)) for v in variants]),
                  ""]
        lines += [f"- {v}: {VARIANT_NOTES[v]}" for v in variants
                  if max(moved[v].values()) < 1e-9 and v in VARIANT_NOTES]
        lines += [""]
        lines += ["Data: `fig14_variants.csv`.", ""]
    lines += ["## Run", "",
              f"{timing['runs']} FMU runs in {timing['wall']:.1f} s wall time on "
              f"{timing['workers']} worker processes (sum of the runs' own times "
              f"{timing['cpu']:.1f} s).", ""]
    text = "\n".join(lines)
    (out / "report.md").write_text(text)
    return text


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
    extra = ["tip.x", "tip.y", "proximal.x", *(f"joint.q[{i}]" for i in range(1, n + 1))]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="harness_paper_") as tmp:
        jobs, keys, geometry = [], {}, {}
        for v in ["baseline", *variants]:
            for (s, a), scn in fam.items():
                vals = variant_values(v, scn, fmu_defaults)
                name = f"{v}__{scn.name}"
                job = simulate.job(scn, Path(tmp) / f"{name}.csv", extra, vals)
                job["name"] = name
                jobs.append(job)
                keys[name] = (v, s, a)
                get = lambda k: float(vals.get(k, fmu_defaults[k]))  # noqa: E731
                geometry[v, a] = (get("vessel.x_bend"), get("vessel.alpha"),
                                  get("vessel.R_v"), get("catheter.link_length"))
        reports = simulate.simulate(fmu, jobs, args.jobs, not args.no_progress, desc="paper")
        failed = {k: r["error"] for k, r in reports.items() if not r["ok"]}
        if failed:
            for k, e in failed.items():
                print(f"{k}: {e}", file=sys.stderr)
            print(f"error: {len(failed)} of {len(jobs)} runs failed", file=sys.stderr)
            return 1
        results = {keys[k]: simulate.read_result(r["csv"]) for k, r in reports.items()}

    tables = {v: fig14(results, v, alphas) for v in ["baseline", *variants]}
    write_csv(out / "fig14.csv", tables["baseline"])
    if variants:
        write_csv(out / "fig14_variants.csv",
                  [{"variant": v, **r} for v in tables for r in tables[v]])
    write_csv(out / "tips.csv", [
        {"variant": v, "set": s, "alpha_deg": a, "tip_x_mm": float(tip(results[v, s, a])[0]),
         "tip_y_mm": float(tip(results[v, s, a])[1])}
        for v in tables for a in alphas for s in SETS])
    plot_fig14({"baseline": tables["baseline"]}, out / "fig14.png")
    if variants:
        plot_fig14(tables, out / "fig14_variants.png")
    plot_shapes(results, geometry, alphas, "baseline", n, out / "shapes.png")
    plot_shapes(results, geometry, alphas, "baseline", n, out / "shapes_zoom.png", zoom=True)
    plot_tips(results, alphas, "baseline", out / "tip_trajectories.png")

    sets_values = {s: fam[s, alphas[0]].start_values for s in SETS}
    timing = {"runs": len(jobs), "wall": time.perf_counter() - t0,
              "workers": max(1, min(len(jobs), args.jobs or simulate.default_workers())),
              "cpu": sum(r["seconds"] for r in reports.values()), "n": n,
              "interval": fam[SETS[0], alphas[0]].output_interval,
              "x_bend": " / ".join(sorted({f"{1e3 * geometry['baseline', a][0]:g} mm"
                                           for a in alphas}))}
    report(out, tables, results, variants, alphas, fmu, sets_values, timing)
    print(_md_table(["alpha (deg)", "TE (mm)", "ET (mm)", "EE (mm)", "min(ET,EE)/TE"],
                    [(r["alpha_deg"], f"{r['d_TE_mm']:.3g}", f"{r['d_ET_mm']:.4g}",
                      f"{r['d_EE_mm']:.4g}", f"{r['ratio_Kv_mu']:.4g}")
                     for r in tables["baseline"]]))
    for c, p, m, ok in claims(tables["baseline"]):
        print(f"{c}: paper {p}, model {m}: {'holds' if ok else 'does not hold'}")
    print(f"wrote {out / 'report.md'}")
    return 0
