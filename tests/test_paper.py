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
