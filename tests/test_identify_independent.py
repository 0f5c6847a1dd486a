"""The reduction (harness/identify.py) on trials from a second simulator written without the
virtual apparatus it was developed on (harness/trials_independent.py), and that simulator's
own mechanics checked against the paper's equations."""
from __future__ import annotations

import ast
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness import identify
from harness import trials_independent as ti

K_V = ti.TABLE2_E["K_v"]
MU_S, MU_D = ti.TABLE2_E["mu_s"], ti.TABLE2_E["mu_d"]
LK = ti.SHAFT_L_MM * ti.SPRING_K_N_PER_MM


def _forces(alpha_deg, s):
    """Eqs. 1-2 and 4 by hand: F_n, d_n, and the shear the ball's horizontal balance needs."""
    a = math.radians(alpha_deg)
    th = np.radians(s["theta_deg"])
    F_s = LK * np.tan(th)
    F_n = s["F_a_N"] * math.cos(a) + F_s * math.sin(a)
    d_n = s["y_mm"] * math.cos(a) - ti.SHAFT_L_MM * (math.cos(a) - np.cos(a + th))
    return F_n, d_n, F_n * math.tan(a) - F_s / math.cos(a)


def test_simulator_is_written_without_the_apparatus():
    src = Path(ti.__file__).read_text()
    imported = {n.module for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in imported if m and ("apparatus" in m or "identify" in m)}, imported


@pytest.mark.parametrize("compliance", ti.COMPLIANCES)
def test_simulator_obeys_eqs_1_to_6_and_coulomb(compliance):
    rig = ti.Rig(compliance=compliance, breakaway=(0.2, 0.2) if compliance == "mindlin" else None,
                 stiffness=(1.0, 1.0), specimens=1, rate=100.0)
    for t in ti.clean_set(rig, np.random.default_rng(0)):
        al, s = t.meta["alpha_deg"], t.samples
        F_n, d_n, F_v_balance = _forces(al, s)
        c = s["y_mm"] > 0
        np.testing.assert_allclose(F_n[c], K_V * d_n[c] ** 1.5, rtol=1e-9)           # Eq. 6
        np.testing.assert_allclose(s["F_v_N"][c], F_v_balance[c], rtol=1e-9, atol=1e-15)
        mu = s["F_v_N"][c] / F_n[c]
        assert (mu <= t.truth["mu_s"] * (1 + 1e-9)).all()        # never beyond the static cone
        if t.truth["state"] != "never slides":                    # sliding samples sit at mu_d
            assert mu[-1] == pytest.approx(t.truth["mu_d"], rel=1e-9)


def test_sticking_ratio_stays_below_tan_alpha_and_breakaway_is_placed():
    # mindlin c <= 1: the shaft leans downhill, the spring pushes back, mu <= tan(alpha)
    rig = ti.Rig(breakaway=None, stiffness=(0.3, 0.3), alphas=(5.0,), specimens=1, rate=100.0)
    t, = ti.clean_set(rig, np.random.default_rng(0))
    F_n, _, _ = _forces(5.0, t.samples)
    mu = t.samples["F_v_N"][1:] / F_n[1:]
    assert t.truth["state"] == "never slides" and (mu <= math.tan(math.radians(5))).all()
    assert mu[-1] > 0.99 * math.tan(math.radians(5))          # the contact takes the load
    # the breakaway comes at the drawn fraction of the descent (within one sample)
    for al, frac in ((8.0, 0.02), (15.0, 0.3), (25.0, 0.45)):
        rig = ti.Rig(breakaway=(frac, frac), alphas=(al,), specimens=1, rate=100.0)
        t, = ti.clean_set(rig, np.random.default_rng(0))
        assert t.truth["state"] == "breakaway"
        assert abs(t.truth["y_break_mm"] - frac) <= 0.01 + 1e-12


def test_rigid_and_linear_contacts_slip_at_first_touch_even_below_tan_alpha():
    for compliance in ("none", "linear"):
        t, = ti.clean_set(ti.Rig(compliance=compliance, breakaway=None, stiffness=(1.0, 1.0), alphas=(5.0,),
                                 specimens=1, rate=100.0), np.random.default_rng(0))
        assert t.truth["state"] == "slides from contact", compliance


def _ratio_trace(level, n=200, rise=0.0, rel=0.01, seed=0):
    """F_v, F_n and their variances for a ratio `level` (+ a rise over the trace), 1 % noise."""
    rng = np.random.default_rng(seed)
    F_n = np.linspace(0.01, 5.0, n) ** 1.5
    mu = level + rise * np.linspace(-1, 0, n)
    F_v = mu * F_n * (1 + rel * rng.standard_normal(n))
    return F_v, F_n * (1 + rel * rng.standard_normal(n)), (rel * mu * F_n) ** 2, (rel * F_n) ** 2


def test_classification_by_the_geometric_ceiling():
    a = math.radians(5.0)
    tan_a = math.tan(a)
    # the 5 deg trials: flat at 0.0852 = 97 % of tan(5 deg) -> sticking, never kinetic
    state, evidence = identify.classify_unbroken(a, *_ratio_trace(0.0852), noisy=True)
    assert state == "sticking" and "geometric ceiling" in evidence
    # rising towards tan(alpha) -> sticking; flat well below it -> kinetic; falling -> kinetic
    assert identify.classify_unbroken(a, *_ratio_trace(0.075, rise=0.01), noisy=True)[0] == "sticking"
    assert identify.classify_unbroken(a, *_ratio_trace(0.88 * tan_a), noisy=True)[0] == "kinetic"
    assert identify.classify_unbroken(a, *_ratio_trace(0.05, rise=-0.02), noisy=True)[0] == "kinetic"


@pytest.fixture(scope="module")
def variant_results():
    """One dataset of each compliance variant (and the robustness ones), reduced."""
    out = {}
    for i, (label, rig, sensors) in enumerate(ti.VARIANTS):
        if rig.rate > 250:
            continue                 # 1000 Hz: the coverage study runs it
        clean = ti.clean_set(replace(rig, specimens=2), np.random.default_rng([7, i]))
        trials = ti.dataset(clean, sensors, rig.rate, np.random.default_rng([8, i]))
        out[label] = (clean, identify.identify_trials(trials, n_boot=199), rig)
    return out


def test_every_trial_classified_as_simulated(variant_results):
    for label, (clean, r, rig) in variant_results.items():
        for t, row in zip(clean, r["table"]):
            sticks = t.truth["state"] == "never slides"
            assert (row["state"] == "sticking") == sticks, (label, row["file"], t.truth, row["evidence"])
            if t.truth["state"] == "breakaway" and row["state"] == "breakaway":
                # located within two samples of the simulated breakaway
                assert abs(row["y_break_mm"] - t.truth["y_break_mm"]) <= 2 * rig.speed / rig.rate + 1e-9
        # below tan(alpha) < mu_s: mindlin sticks at the ceiling, rigid and linear slip at first touch
        five = r["table"][r["table"]["alpha_deg"] == 5]
        rigid_like = "none" in label or "linear" in label
        assert (five["state"] == ("kinetic" if rigid_like else "sticking")).all(), label


def test_intervals_cover_on_every_variant(variant_results):
    for label, (_, r, _) in variant_results.items():
        assert r["K_v"]["ci"][0] <= K_V <= r["K_v"]["ci"][1], label
        assert r["mu_d"]["ci_a"][0] <= MU_D[0] <= r["mu_d"]["ci_a"][1], label
        assert abs(r["mu_d"]["a"] / MU_D[0] - 1) < 0.01, label
        if r["mu_s"]["identified"]:
            assert r["mu_s"]["ci_a"][0] <= MU_S[0] <= r["mu_s"]["ci_a"][1], label


def test_mu_s_without_a_breakaway_is_not_identified(variant_results, tmp_path):
    _, r, _ = variant_results["mindlin c = 1 (no breakaway seen), 1 %"]
    assert not r["mu_s"]["identified"] and math.isnan(r["mu_s"]["a"])
    assert "breakaway observed" in r["mu_s"]["error"]
    assert r["mu_d"]["identified"]
    identify.write_outputs({**r, "folder": "x"}, tmp_path, 0.4, 0.5)
    fit = json.loads((tmp_path / "fit.json").read_text())
    assert fit["mu_s"]["a"] is None and "mu_s" in fit["not_identified"] and "mu_d" not in fit["not_identified"]
    assert fit["classification"]["a5_s1.csv"]["state"] == "sticking"


def test_tare_removes_offsets_and_drift():
    s = ti.clean_set(ti.Rig(alphas=(12.0,), specimens=1, rate=100.0), np.random.default_rng(0))[0]
    m = ti.measure(s, ti.Sensors(rel_force=0.0, offset=0.05, drift=0.01, pre_contact=30), 100.0,
                   np.random.default_rng(1))
    tared, (o_a, o_v, drift) = identify.tare(m.samples)
    assert drift and abs(o_a) > 1e-3
    np.testing.assert_allclose(tared["F_v_N"], s.samples["F_v_N"], atol=1e-12)
    np.testing.assert_allclose(tared["F_a_N"], s.samples["F_a_N"], atol=1e-12)


def test_despike_drops_spikes_and_keeps_breakaways():
    clean = ti.clean_set(ti.Rig(alphas=(8.0, 25.0), specimens=1, rate=250.0, breakaway=(0.02, 0.02)),
                         np.random.default_rng(0))
    # the same seed: the same noise, then the spikes on top
    plain = [(t.meta, ti.measure(t, ti.Sensors(), 250.0, np.random.default_rng(4)).samples) for t in clean]
    noise = identify.estimate_noise(plain)
    assert all(identify.despike(s, noise)[1] == 0 for _, s in plain)     # the breakaway's peak is no spike
    spiky = [(t.meta, ti.measure(t, ti.Sensors(spikes=0.02), 250.0, np.random.default_rng(4)).samples)
             for t in clean]
    for (_, s), (_, s0) in zip(spiky, plain):
        kept, k = identify.despike(s, noise)
        hit = np.flatnonzero(np.abs(s["F_v_N"] - s0["F_v_N"]) + np.abs(s["F_a_N"] - s0["F_a_N"]) > 0)
        assert k >= 1 and not np.isin(s["t_s"][hit], kept["t_s"]).any()


@pytest.mark.slow
def test_coverage_over_the_independent_variants(tmp_path):
    # 20 datasets of every independent variant: K_v and mu_d intercept intervals cover in
    # >= 80 % (90 % target less 2 Monte Carlo errors at N = 20), mu_d unbiased to 1 %
    from harness import coverage
    models = [i for i, m in enumerate(coverage.MODELS) if m[1] == "independent"]
    res = coverage.run_study(20, n_boot=199, workers=1, models=models)
    for r in coverage.summarise(res):
        if r["method"] == "eiv" and r["param"] in ("K_v", "mu_d_a"):
            assert r["coverage"] >= 0.8, r
            if r["param"] == "mu_d_a":
                assert abs(r["bias_rel"]) <= 0.01, r
    assert all(c["misclassified"] == 0 for c in coverage.classification(res) if c["method"] == "eiv")
