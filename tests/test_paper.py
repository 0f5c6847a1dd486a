"""harness/paper.py: the claims, the geometric bound, the friction-angle readings, the
inertia runs (explicit solver, library) and the report's figures."""
import math
import struct
import subprocess
import sys

import numpy as np
import pytest

from fmu_util import ROOT
from harness import paper, scenario


def test_claims_at_every_alpha_and_at_the_largest():
    rows = [{"alpha_deg": 5, "d_TE_mm": 1e-5, "d_ET_mm": 0.02, "d_EE_mm": 0.03, "ratio_Kv_mu": 2e3},
            {"alpha_deg": 25, "d_TE_mm": 1e-4, "d_ET_mm": 0.09, "d_EE_mm": 0.08, "ratio_Kv_mu": 800}]
    c = {name.split(", ")[-1] if "α" in name else name: (model, ok)
         for name, _, model, ok in paper.claims(rows)}
    assert c["at every α"] == ("min 0.02", False)
    assert c["at its largest α (25°)"] == ("0.08", True)


def test_travel_bound():
    t = np.linspace(0, 0.4, 401)
    pen = np.where(t >= 0.1, 1e-9, 0.0)
    res = np.zeros(t.size, dtype=[("time", float), ("proximal.x", float),
                                  ("contact.max_penetration", float)])
    res["time"], res["proximal.x"], res["contact.max_penetration"] = t, 1e-3 * t, pen
    results = {("baseline", s, 10): res for s in paper.SETS}
    (b,) = paper.travel_bound(results, [10])
    assert b["travel_mm"] == pytest.approx(0.301)          # from the last sample without contact
    assert b["bound_mm"] == pytest.approx(0.602 * math.sin(math.radians(5)))


def test_friction_angle_readings():
    te = scenario.load(scenario.SCENARIO_DIR / "paper_TE_a25.json").start_values
    bend = paper.reading_values("TE_bend", te, 25)
    assert bend["vessel.mu_s0"] == pytest.approx(0.144 - 0.0047 * 25)
    assert bend["vessel.mu_d0"] == pytest.approx(0.094 - 0.0034 * 25)
    assert bend["vessel.mu_s_slope"] == bend["vessel.mu_d_slope"] == 0
    assert paper.reading_values("TE", te, 25) == te
    # 90 deg - theta: the fit is negative below 59.4 deg, clamped to no friction
    assert paper.THETA_ZERO_90 == pytest.approx(90 - 0.144 / 0.0047)
    z = paper.reading_values("TE_90", te, 25)
    assert z["vessel.mu_s0"] == z["vessel.mu_d0"] == 0


@pytest.mark.slow
def test_explicit_solver_at_the_literal_density_is_stable_and_step_converged():
    # the inertia study's step (INERTIA) at the literal density, 20 ms: the explicit run
    # stays near the quasi-static one, and halving its step changes the tip by far less
    spec = ("ET", 25, "paper", paper.INERTIA["density"], paper.INERTIA["substep"], 0.02)
    e = paper._library_run(spec)
    e2 = paper._library_run(spec[:4] + (spec[4] / 2, spec[5]))
    i = paper._library_run(("ET", 25, "implicit", spec[3], 0.0, 0.02))
    moved = np.hypot(*(i["tip"][-1] - i["tip"][0]))
    inertia = np.hypot(*(e["tip"][-1] - i["tip"][-1]))
    step = np.hypot(*(e["tip"][-1] - e2["tip"][-1]))
    assert np.all(np.isfinite(e["tip"]))
    assert inertia < 0.05 * moved
    assert step < 0.1 * inertia


def _png_dpi(path):
    data = path.read_bytes()
    k = data.index(b"pHYs")
    ppm = struct.unpack(">I", data[k + 4:k + 8])[0]
    return ppm * 0.0254


def test_paper_report_figures_and_new_sections(tmp_path, fmu):
    out = tmp_path / "paper"
    p = subprocess.run([sys.executable, "-m", "harness", "paper", "--out", str(out), "--alphas",
                        "5", "25", "--variants", "--fmu", str(fmu), "--no-progress"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "UserWarning" not in p.stderr
    for name in ("fig14", "shapes", "shapes_zoom", "tip_trajectories"):
        assert _png_dpi(out / f"{name}.png") >= 149.9, name
        assert (out / f"{name}.svg").read_text().lstrip().startswith("<?xml")
    text = (out / "report.md").read_text()
    assert "at its largest α (25°)" in text and "at every α" in text
    assert "bound 2·d·sin(α/2)" in text
    rows = scenario.read_table(out / "fig14.csv")
    # 0.4 mm of travel from a contact at t = 0: the bound rules out 0.076 mm at 5 deg
    assert rows["travel_mm"][0] == pytest.approx(0.4, rel=1e-6)
    assert rows["bound_mm"][0] == pytest.approx(0.8 * math.sin(math.radians(2.5)), rel=1e-6)
    assert rows["bound_mm"][0] < paper.PAPER_KV_MIN
    te = scenario.read_table(out / "te_readings.csv")
    assert np.all(te["theta_max_deg"] < paper.THETA_ZERO_90)
    assert np.all(te["d_TE_90_mm"] > 0) and np.all(te["d_TE_bend_mm"] > 0)


# ---- figures and tables a page can show ------------------------------------------------
def _rows(alphas=paper.ALPHAS):
    rows = [{"alpha_deg": a, "d_TE_mm": 1e-5 * (1 + a / 5), "d_ET_mm": 2.5e-3 * a,
             "d_EE_mm": 2.5e-3 * a - 1e-5, "ratio_Kv_mu": 500.0, "d_EE_ET_mm": 3e-5}
            for a in alphas]
    bounds = [{"alpha_deg": a, "travel_mm": 0.4, "bound_mm": 0.8 * math.sin(math.radians(a) / 2)}
              for a in alphas]
    readings = [{"alpha_deg": a, "d_TE_mm": r["d_TE_mm"], "d_TE_bend_mm": 0.8 * r["d_TE_mm"],
                 "d_TE_90_mm": 2 * r["d_TE_mm"], "theta_max_deg": a + 2.0}
                for a, r in zip(alphas, rows)]
    return rows, bounds, readings


@pytest.mark.slow   # renders figures with matplotlib (1-3 s)
def test_plotstyle_problems_finds_a_key_over_the_data_and_missing_letters():
    from harness import plotstyle
    plt = plotstyle.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(7, 3), layout="constrained")
    for ax in axes:
        ax.plot([0, 1], [0, 1], label="diagonal")     # passes under a centred key
    axes[0].legend(loc="center")
    bad = plotstyle.problems(fig)
    assert any("covers data" in p for p in bad)
    assert sum("without a letter" in p for p in bad) == 2
    axes[0].get_legend().remove()
    plotstyle.letter_panels(axes)
    plotstyle.key_below(fig, axes)
    assert plotstyle.problems(fig) == []
    assert [ax.get_title() for ax in axes] == ["(a)", "(b)"]
    fig.set_size_inches(10, 3)
    assert any("wide" in p for p in plotstyle.problems(fig))
    plt.close("all")


@pytest.mark.slow   # renders figures with matplotlib (1-3 s)
def test_log_ticks_label_decades_in_one_style():
    from harness import plotstyle
    plt = plotstyle.pyplot()
    fig, (a, b) = plt.subplots(1, 2)
    a.semilogy([1, 2], [1e-5, 1e-1])
    b.semilogy([1, 2], [0.2, 10])
    for ax in (a, b):
        plotstyle.log_ticks(ax)
    fig.canvas.draw()
    wide = [t.get_text() for t in a.get_yticklabels() if t.get_text()]
    narrow = [t.get_text() for t in b.get_yticklabels() if t.get_text()]
    assert wide and all(t.startswith("$10^{") for t in wide)      # powers of ten, decades
    assert {"0.2", "0.5", "1", "2", "5", "10"} <= set(narrow)     # < 2 decades: 1-2-5, plain
    plt.close("all")


@pytest.mark.slow   # renders figures with matplotlib (1-3 s)
def test_fig14_figures_are_in_mm_with_their_keys_off_the_data():
    from harness import plotstyle
    rows, bounds, readings = _rows()
    for fig in (paper.fig14_figure(rows, bounds, readings),
                paper.fig14_variants_figure({"baseline": rows, "clearance": rows, "coulomb": rows})):
        assert plotstyle.problems(fig) == []
        labels = [ax.get_ylabel() for ax in fig.axes if ax.axison]
        assert labels and all(lab.endswith("(mm)") for lab in labels)
        # the paper's limits are drawn at their values in mm
        lines = {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}
        assert lines[f"paper: TE < {paper.PAPER_TE_MAX:g} mm"].get_ydata()[0] == paper.PAPER_TE_MAX
    plotstyle.pyplot().close("all")


def test_inertia_table_says_why_a_frequency_is_missing():
    row = {"case": "ET 15°", "density": 6.5e6, "substep": 2e-6, "window": 0.1, "diverged": None,
           "ring_hz": 287.0, "d_end_m": 3e-8, "d_max_m": 7e-8, "t_max": 0.002,
           "F_x_impl": 0.017, "F_x_expl": 0.0169, "seconds": 20.0}
    short = {**row, "case": "ET 15°, baseline density", "density": 6.5e3, "substep": 1e-7,
             "window": 0.005, "ring_hz": math.nan}
    text = "\n".join(paper._inertia_table([row, short]))
    assert "nan" not in text
    assert "n/a (see below)" in text and "Nyquist" in text and "6 samples" in text
    # √(6.5e6 / 6.5e3) = 31.6 x the literal density's 287 Hz
    assert f"{31.62 * 287e-3:.2g} kHz" in text
    assert "0.0001 at" not in text and "7e-05 at 0.002" in text      # mm, as in every table
