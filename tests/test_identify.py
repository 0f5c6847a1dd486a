"""Friction-apparatus data reduction (harness.identify, docs/model.md §5.2): Eqs. 1-5 on hand-computed
samples, Eq. 11, the fits' confidence intervals, round trips through the virtual apparatus,
the committed Table 2 E dataset, and clear errors for bad data."""
import json
import math
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from catheter_physics.params import Inputs, Params, apply, check_inputs, read_ssv
from harness import identify
from harness.apparatus import generate
from harness.identify import fit_K_v, fit_line, hertz_K_v, reduce_samples, reduce_trial
from harness.trials import CHANNELS, SAMPLE_DTYPE, TrialDataError, read_trials, write_trials

REPO = Path(__file__).resolve().parents[1]
TABLE2_E = REPO / "models" / "trials" / "table2_E_synthetic"
MU_S, MU_D = (0.144, -0.0047), (0.094, -0.0034)   # Eqs. 15-16, per degree
ALPHAS = (5.0, 8.0, 12.0, 15.0, 20.0, 25.0)


def line_errors(fit, truth, alphas=ALPHAS):
    al = np.asarray(alphas)
    return np.abs(fit["a"] + fit["b_per_deg"] * al - (truth[0] + truth[1] * al))


def samples(**cols):
    n = len(next(iter(cols.values())))
    s = np.zeros(n, SAMPLE_DTYPE)
    for c, v in cols.items():
        s[c] = v
    return s


# ---- Eqs. 1-5, Eq. 11 ----------------------------------------------------------------

def test_eqs_1_to_5_on_hand_computed_samples():
    # sample 1: alpha = 30 deg, theta = 30 deg (alpha + theta = 60), y = 20 mm, F_a = 1 N,
    # F_v = 0.1 N. cos 30 = 0.8660254038, sin 30 = 0.5, cos 60 = 0.5, sin 60 = 0.8660254038,
    # tan 30 = 0.5773502692.
    #   F_s = 47 * 0.034 * 0.5773502692 = 1.598 * 0.5773502692 = 0.9226057302
    #   F_n = 1 * 0.8660254038 + 0.9226057302 * 0.5 = 0.8660254038 + 0.4613028651 = 1.3273282689
    #   mu  = 0.1 / 1.3273282689 = 0.0753393131
    #   d_n = 20 * 0.8660254038 - 47 * (0.8660254038 - 0.5) = 17.320508076 - 17.203193979 = 0.117314097
    #   d_t = 20 * 0.5 + 47 * (0.8660254038 - 0.5) = 10 + 17.203193979 = 27.203193979
    # sample 2: alpha = 45 deg, theta = 0, y = 0.3 mm, F_a = 2 N, F_v = 0.5 N: no spring force,
    #   F_n = 2 / sqrt 2 = 1.4142135624, mu = 0.5 / 1.4142135624 = 0.3535533906,
    #   d_n = d_t = 0.3 / sqrt 2 = 0.2121320344
    r1 = reduce_samples(30.0, samples(y_mm=[20.0], theta_deg=[30.0], F_a_N=[1.0], F_v_N=[0.1]))
    for name, want in (("F_s", 0.9226057302), ("F_n", 1.3273282689), ("mu", 0.0753393131),
                       ("d_n", 0.117314097), ("d_t", 27.203193979)):
        assert r1[name][0] == pytest.approx(want, abs=2e-9), name
    r2 = reduce_samples(45.0, samples(y_mm=[0.3], theta_deg=[0.0], F_a_N=[2.0], F_v_N=[0.5]))
    for name, want in (("F_s", 0.0), ("F_n", 1.4142135624), ("mu", 0.3535533906),
                       ("d_n", 0.2121320344), ("d_t", 0.2121320344)):
        assert r2[name][0] == pytest.approx(want, abs=1e-9), name


def test_no_contact_gives_no_mu():
    r = reduce_samples(10.0, samples(y_mm=[0.0, 0.1], theta_deg=[0.0, 0.0], F_a_N=[0.0, 0.5], F_v_N=[0.0, 0.05]))
    assert math.isnan(r["mu"][0]) and r["mu"][1] == pytest.approx(0.05 / (0.5 * math.cos(math.radians(10))))


def test_eq11_hertz_value():
    # 16 * sqrt(0.5) * 0.4 / 9 = 16 * 0.70710678 * 0.4 / 9 = 4.52548 / 9 = 0.50283
    assert hertz_K_v(0.4, 0.5) == pytest.approx(0.50283, abs=1e-5)
    assert round(hertz_K_v(0.4, 0.5), 3) == 0.503


def mu_trace_trial(mu, alpha_deg=10.0):
    """A trial with theta = 0 (no spring force) whose F_v/F_n follows `mu`."""
    y = np.linspace(0.001, 1.0, len(mu))
    F_n = 2.0 * y ** 1.5
    s = samples(t_s=y, y_mm=y, theta_deg=np.zeros_like(y), F_a_N=F_n / math.cos(math.radians(alpha_deg)),
                F_v_N=mu * F_n)
    return reduce_trial({"file": "x.csv", "alpha_deg": alpha_deg, "specimen": "1"}, s)


def test_slide_detection_on_constructed_mu_traces():
    rng = np.random.default_rng(8)
    y = np.linspace(0, 1, 400)
    noise = 1 + 0.01 * rng.standard_normal(len(y))
    # sticking: mu rises towards a plateau, noisy, no drop -> not sliding, mu_max a lower bound
    stick = mu_trace_trial(0.08 * (1 - np.exp(-y / 0.1)) * noise)
    assert not stick["slides"] and math.isnan(stick["mu_s"]) and math.isnan(stick["mu_d"])
    assert stick["mu_max"] == pytest.approx(0.08, rel=0.05)
    # breakaway at y = 0.3 from 0.1 to a kinetic 0.06
    slide = mu_trace_trial(np.where(y <= 0.3, 0.1 * y / 0.3, 0.06) * noise)
    assert slide["slides"] and slide["y_break_mm"] == pytest.approx(0.3, abs=0.01)
    assert slide["mu_s"] == pytest.approx(0.1, abs=0.004) and slide["mu_d"] == pytest.approx(0.06, abs=5e-4)
    # noise-free: exact
    exact = mu_trace_trial(np.where(y <= 0.3, 0.1 * y / 0.3, 0.06))
    assert exact["mu_s"] == pytest.approx(0.1 * y[y <= 0.3][-1] / 0.3, rel=1e-12)
    assert exact["mu_d"] == pytest.approx(0.06, rel=1e-12)


# ---- fits and their confidence intervals ---------------------------------------------

def test_line_fit_ci_covers_truth_95_percent():
    # independent check of the interval: on data that meet the model (iid Gaussian errors)
    # a 95 % interval must contain the true value in ~95 % of repetitions
    rng = np.random.default_rng(3)
    x = np.repeat(ALPHAS, 3)
    hits = np.zeros(2)
    reps = 400
    for _ in range(reps):
        f = fit_line(x, 0.1 - 0.003 * x + 0.004 * rng.standard_normal(len(x)))
        hits += [f["ci_a"][0] <= 0.1 <= f["ci_a"][1], f["ci_b"][0] <= -0.003 <= f["ci_b"][1]]
    assert np.all(np.abs(hits / reps - 0.95) < 0.035), hits / reps


def test_K_v_ci_is_clustered_by_trial():
    # specimens differ (K_v varies 5 % between trials) and samples within a trial share it:
    # the trial-clustered interval still covers ~95 %, the iid-sample one badly undercovers
    rng = np.random.default_rng(4)
    d = np.linspace(0.01, 0.4, 200)
    groups = np.repeat(np.arange(18), len(d))
    hit_cl = hit_iid = 0
    reps = 200
    for _ in range(reps):
        K = 32 * (1 + 0.05 * rng.standard_normal(18))
        F = np.concatenate([k * d ** 1.5 for k in K]) * (1 + 0.01 * rng.standard_normal(len(groups)))
        f = fit_K_v(np.tile(d, 18), F, groups)
        hit_cl += f["ci"][0] <= 32 <= f["ci"][1]
        hit_iid += f["ci_iid"][0] <= 32 <= f["ci_iid"][1]
    assert 0.88 <= hit_cl / reps <= 0.99 and hit_iid / reps < 0.5, (hit_cl, hit_iid)


def test_K_v_fit_residual_on_exact_data():
    d = np.linspace(0.01, 0.4, 50)
    f = fit_K_v(d, 7.0 * d ** 1.5, np.zeros(50))
    assert f["K_v"] == pytest.approx(7.0, rel=1e-12) and f["rms_N"] < 1e-12


# ---- round trips through the virtual apparatus ---------------------------------------

def test_noise_free_round_trip_recovers_to_1e_6(tmp_path):
    generate(tmp_path, 32.0, MU_S, MU_D, rate=250)
    r = identify.identify(tmp_path)
    assert r["K_v"]["K_v"] == pytest.approx(32.0, rel=1e-6)
    for key, truth in (("mu_s", MU_S), ("mu_d", MU_D)):
        assert r[key]["a"] == pytest.approx(truth[0], rel=1e-6)
        assert r[key]["b_per_deg"] == pytest.approx(truth[1], rel=1e-6)
    t = r["table"]
    # tan 5 deg = 0.0875 < mu_s(5) = 0.1205: the ball cannot slide, only a lower bound shows
    assert not t["slides"][t["alpha_deg"] == 5].any() and t["slides"][t["alpha_deg"] > 5].all()
    assert (t["mu_max"][t["alpha_deg"] == 5] < MU_S[0] + 5 * MU_S[1]).all()


@pytest.mark.parametrize("method", identify.METHODS)
def test_noisy_round_trip_with_a_never_sliding_alpha(tmp_path, method):
    generate(tmp_path, 32.0, MU_S, MU_D, noise=0.01, seed=11, rate=250)
    r = identify.identify(tmp_path, method=method)
    assert r["K_v"]["K_v"] == pytest.approx(32.0, rel=0.03)
    assert line_errors(r["mu_s"], MU_S).max() < 0.005
    assert line_errors(r["mu_d"], MU_D).max() < 0.005
    assert r["mu_d"]["n"] == 15   # the three 5-deg trials are left out
    t = r["table"]
    assert not t["slides"][t["alpha_deg"] == 5].any() and t["slides"][t["alpha_deg"] > 5].all()
    if method == "ls":
        assert r["mu_s"]["n"] == 15
    else:
        # breakaway at 20-25 deg comes within the first um of descent (apparatus docstring),
        # where 1 % noise on y and theta hides the stick phase: they slide, mu_s unseen
        seen = np.isfinite(t["mu_s"])
        assert seen[np.isin(t["alpha_deg"], (8, 12))].all() and not seen[t["alpha_deg"] >= 20].any()
        assert r["mu_s"]["n"] == seen.sum()
        # every interval of this dataset covers the apparatus's input
        for key, truth in (("mu_s", MU_S), ("mu_d", MU_D)):
            assert r[key]["ci_a"][0] <= truth[0] <= r[key]["ci_a"][1], key
            assert r[key]["ci_b"][0] <= truth[1] <= r[key]["ci_b"][1], key
        assert r["K_v"]["ci"][0] <= 32.0 <= r["K_v"]["ci"][1]


def test_constant_mu_and_other_K_v_round_trip(tmp_path):
    # another regime: soft contact (the Hertz value; breakaway needs a stiffer tangential
    # specimen, c_t = 0.2, to come within the 1 mm descent), constant friction, other alphas
    generate(tmp_path, 0.5, (0.08, 0.0), (0.04, 0.0), alphas=(6, 10, 14), specimens=2,
             noise=0.01, seed=2, kt_ratio=0.2, rate=250)
    r = identify.identify(tmp_path)
    assert r["K_v"]["K_v"] == pytest.approx(0.5, rel=0.03)
    assert line_errors(r["mu_s"], (0.08, 0), (6, 10, 14)).max() < 0.005
    assert line_errors(r["mu_d"], (0.04, 0), (6, 10, 14)).max() < 0.005


def test_max_of_noisy_mu_is_biased_upward_the_breakaway_fit_is_not(tmp_path):
    # the ls estimator's known bias: over many noisy trials the maximum of mu comes out
    # high; the eiv breakaway value (F_v, F_n fitted up to the drop) scatters about the truth
    generate(tmp_path, 32.0, MU_S, MU_D, alphas=(8, 10), specimens=8, noise=0.03, seed=5, rate=250)
    t = identify.identify(tmp_path, method="ls")["table"]
    err = t["mu_s"] - (MU_S[0] + MU_S[1] * t["alpha_deg"])
    assert err.mean() > 3 * err.std(ddof=1) / math.sqrt(len(err))
    t = identify.identify(tmp_path)["table"]
    err = t["mu_s"] - (MU_S[0] + MU_S[1] * t["alpha_deg"])
    assert np.isfinite(err).all() and abs(err.mean()) < 3 * err.std(ddof=1) / math.sqrt(len(err))
    # and its standard errors describe that scatter (within the sampling error of 16 trials)
    assert np.mean((err / t["mu_s_se"]) ** 2) == pytest.approx(1, abs=0.6)


def test_ssv_in_fmu_units(tmp_path):
    data, out = tmp_path / "d", tmp_path / "o"
    generate(data, 32.0, MU_S, MU_D, rate=250)
    r = identify.identify(data)
    identify.write_outputs(r, out, 0.4, 0.5)
    v = read_ssv(out / "identified.ssv")
    # 32 N/mm^1.5 = 32 * 1000^1.5 N/m^1.5; -0.0047 /deg = -0.0047 * 180/pi /rad
    expected = {"vessel.K_v": 1011928.85, "vessel.mu_s0": 0.144, "vessel.mu_d0": 0.094,
                "vessel.mu_s_slope": -0.26929016, "vessel.mu_d_slope": -0.19480565}
    for k, want in expected.items():
        assert v[k] == pytest.approx(want, rel=1e-6), k
    # the FMU's own checks accept the set (mu >= 0, mu_d0 <= mu_s0, K_v >= 0)
    params, inputs = apply(Params(), Inputs(), v)
    check_inputs(inputs)
    assert inputs.K_v == v["vessel.K_v"]
    fit = json.loads((out / "fit.json").read_text())
    assert fit["never_slides"] == ["a5_s1.csv", "a5_s2.csv", "a5_s3.csv"]


def test_table2_E_committed_dataset():
    readme = (TABLE2_E / "README.md").read_text()
    truth = json.loads((TABLE2_E / "apparatus.json").read_text())
    assert "SYNTHETIC" in readme and truth["command"] in readme and f"seed {truth['seed']}" in readme
    assert (truth["K_v_N_per_mm1.5"], truth["mu_s_line"], truth["mu_d_line"]) == (32, list(MU_S), list(MU_D))
    r = identify.identify(TABLE2_E)
    t = r["table"]
    assert sorted(set(t["alpha_deg"])) == list(ALPHAS) and len(t) == 18
    assert r["K_v"]["K_v"] == pytest.approx(32.0, rel=0.03)
    assert line_errors(r["mu_s"], MU_S).max() < 0.005
    assert line_errors(r["mu_d"], MU_D).max() < 0.005


def test_table2_E_dataset_is_reproducible_from_its_command(tmp_path):
    truth = json.loads((TABLE2_E / "apparatus.json").read_text())
    argv = shlex.split(truth["command"])[3:]          # drop "python -m harness"
    argv[argv.index("--out") + 1] = str(tmp_path)
    assert run_cli(argv) == 0
    committed, again = read_trials(TABLE2_E), read_trials(tmp_path)
    assert [m for m, _ in committed] == [m for m, _ in again]
    for (m, a), (_, b) in zip(committed, again):
        for c in CHANNELS:
            np.testing.assert_allclose(a[c], b[c], rtol=1e-8, atol=1e-15, err_msg=f"{m['file']} {c}")


# ---- bad data ------------------------------------------------------------------------

def run_cli(argv):
    """The commands as `python -m harness` runs them (harness/cli.py)."""
    from harness import cli
    return cli.main(argv)


@pytest.fixture
def folder(tmp_path):
    generate(tmp_path, 32.0, MU_S, MU_D, alphas=(8, 12), specimens=1, rate=50)
    return tmp_path


def rewrite(folder, fn):
    trials = read_trials(folder)
    write_trials(folder, [fn(m, s) for m, s in trials])


def test_error_missing_column(folder):
    f = folder / "a8_s1.csv"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(",".join(l.split(",")[:4]) for l in lines) + "\n")
    with pytest.raises(TrialDataError, match=r"a8_s1.csv: missing column\(s\) F_v_N"):
        read_trials(folder)
    (folder / "trials.csv").write_text("file,alpha\na8_s1.csv,8\n")
    with pytest.raises(TrialDataError, match=r"trials.csv: missing column\(s\) alpha_deg, specimen"):
        read_trials(folder)


def test_error_nan(folder):
    def f(m, s):
        s = s.copy()
        s["F_a_N"][7] = np.nan
        return m, s
    rewrite(folder, f)
    with pytest.raises(TrialDataError, match=r"a8_s1.csv line 9: column F_a_N is nan"):
        read_trials(folder)


def test_error_forces_in_mN(folder):
    def f(m, s):
        s = s.copy()
        s["F_a_N"] *= 1000
        s["F_v_N"] *= 1000
        return m, s
    rewrite(folder, f)
    with pytest.raises(TrialDataError, match="look like mN"):
        read_trials(folder)


def test_error_d_n_never_positive(folder):
    def f(m, s):   # the pivot's height instead of its descent: y negative
        s = s.copy()
        s["y_mm"] *= -1
        s["theta_deg"] = 0
        return m, s
    rewrite(folder, f)
    with pytest.raises(TrialDataError, match=r"a8_s1.csv: d_n <= 0 in every sample"):
        identify.identify(folder)


def test_fewer_than_two_sliding_alphas_leave_the_lines_unidentified(tmp_path):
    # 5 deg never slides, so the mu lines have sliding trials at 8 deg only: eiv says the
    # lines are not identified (no number, in fit.json too) and K_v stands; ls stops
    generate(tmp_path, 32.0, MU_S, MU_D, alphas=(5, 8), specimens=2, rate=50)
    r = identify.identify(tmp_path)
    for key, eq in (("mu_d", 16), ("mu_s", 15)):
        assert not r[key]["identified"] and math.isnan(r[key]["a"]) and math.isnan(r[key]["ci_a"][0])
        assert re.search(rf"{key} \(Eq. {eq}\) line needs trials at >= 2 distinct alphas, got alpha = "
                         r"\[8.0\] with .*; 2 trial\(s\) never slide", r[key]["error"]), r[key]["error"]
    assert r["K_v"]["K_v"] == pytest.approx(32.0, rel=1e-3)
    identify.write_outputs(r, tmp_path / "out", 0.4, 0.5)
    fit = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert fit["mu_d"]["a"] is None and fit["mu_s"]["ci_a"] == [None, None]
    assert set(fit["not_identified"]) == {"mu_s", "mu_d"}
    assert "vessel.mu_d0" not in read_ssv(tmp_path / "out" / "identified.ssv")
    with pytest.raises(TrialDataError, match=r"mu_s \(Eq. 15\) line needs trials at >= 2 distinct "
                                             r"alphas, got alpha = \[8.0\]; 2 trial\(s\) never slide"):
        identify.identify(tmp_path, method="ls")


def test_cli_reports_error_and_exit_code(folder, tmp_path, capsys):
    (folder / "trials.csv").write_text("file,alpha_deg,specimen\nnope.csv,8,1\n")
    assert run_cli(["identify", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert "nope.csv: file not found" in capsys.readouterr().err


def test_cli_end_to_end(tmp_path, capsys):
    d, o = tmp_path / "d", tmp_path / "o"
    assert run_cli(["apparatus", "--kv", "20", "--mu-s", "0.12", "--mu-d", "0.06", "--alphas", "12,15",
                    "--specimens", "2", "--noise", "0.005", "--rate", "100", "--out", str(d)]) == 0
    assert run_cli(["identify", str(d), "--out", str(o)]) == 0
    out = capsys.readouterr().out
    assert "K_v = " in out and "Eq. 11: 0.5028" in out
    for name in ("report.md", "per_trial.csv", "fit.json", "identified.ssv", "fig08_mu_s.png", "fig13_Fn_dn.png"):
        assert (o / name).is_file(), name
    # all trials slide: d_n of tens of um from noisy terms, so least squares reads K_v low
    assert read_ssv(o / "identified.ssv")["vessel.K_v"] == pytest.approx(20 * 1000 ** 1.5, rel=0.03)


# ---- the errors-in-variables reduction's parts ---------------------------------------

def test_noise_estimated_from_the_data():
    # absolute noise on y and theta, relative on the forces: each recovered within 5 %
    from harness.apparatus import noisy_set, simulate_set
    clean = simulate_set(32.0, MU_S, MU_D, alphas=(5, 8, 12), rate=250)
    trials = noisy_set(clean, 3, np.random.default_rng(21), 0.03, 0.005, 0.05)
    nz = identify.estimate_noise(trials)
    for c, level, want in (("y_mm", 0.5, 0.005), ("theta_deg", 2.0, 0.05), ("F_a_N", 1.0, 0.03), ("F_v_N", 0.1, 0.003)):
        # the split between floor and relative part is loose; the deviation at a typical reading is not
        assert math.sqrt(identify.noise_variance(nz, c, level)) == pytest.approx(want, rel=0.06), c
    # noise-free channels (10-digit files are rounding only) count as exact
    assert (identify.estimate_noise(list(zip([m for m, _ in trials], clean.values())))["rel"] == 0).all()


def test_local_quadratic_smoother_is_exact_for_quadratics_and_knows_its_noise():
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0, 1, 60))          # irregular spacing
    S = identify.local_quadratic_matrix(t, 11)
    q = 3 - 2 * t + 5 * t ** 2
    np.testing.assert_allclose(S @ q, q, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(S.sum(axis=1), 1, atol=1e-12)
    # variance of a smoothed value: sum_j S_ij^2 sigma^2, checked by Monte Carlo
    e = rng.standard_normal((4000, 60)) @ S.T
    np.testing.assert_allclose(e.var(axis=0), (S ** 2).sum(axis=1), rtol=0.1)
    # near first contact the window shrinks to samples/4 either side: row 8 uses 8 +- 2
    S = identify.local_quadratic_matrix(t, 11, from_contact=0)
    assert np.flatnonzero(S[8]).tolist() == [6, 7, 8, 9, 10]


def test_odr_objective_is_the_distance_to_the_curve():
    # independent check: the profiled objective equals a brute-force minimum over a fine
    # grid of true d, for correlated errors
    p = {"d": np.array([0.1, 0.3, 0.02]), "F": np.array([1.2, 5.0, 0.1]),
         "vdd": np.array([1e-4, 4e-4, 1e-4]), "vFF": np.array([0.01, 0.09, 0.0004]),
         "vdF": np.array([5e-5, -1e-4, 1e-6])}
    q = identify.odr_objective(32.0, p)
    x = np.linspace(0, 0.6, 600001)
    for i in range(3):
        C = np.array([[p["vdd"][i], p["vdF"][i]], [p["vdF"][i], p["vFF"][i]]])
        W = np.linalg.inv(C)
        r = np.stack([p["d"][i] - x, p["F"][i] - 32.0 * x ** 1.5])
        assert q[i] == pytest.approx(np.einsum("in,ij,jn->n", r, W, r).min(), rel=1e-5)
    on_curve = {**p, "F": 32.0 * p["d"] ** 1.5}
    assert identify.odr_objective(32.0, on_curve).max() < 1e-20


def test_odr_is_consistent_where_least_squares_is_attenuated():
    # noise on d_n (7 % of its range) attenuates least squares; the errors-in-variables fit
    # is unbiased to well within its scatter over repetitions
    rng = np.random.default_rng(5)
    d = np.linspace(0.02, 0.3, 300)
    sd_d, rel_F = 0.02, 0.02
    ls, eiv = [], []
    noise = np.array([("y_mm", 0, 0, 0), ("theta_deg", 0, 0, 0), ("F_a_N", 0, rel_F, 0), ("F_v_N", 0, 0, 0)],
                     identify.NOISE_DTYPE)
    for _ in range(12):
        pts = []
        for g in range(6):
            F = 32 * d ** 1.5 * (1 + rel_F * rng.standard_normal(len(d)))
            dd = d + sd_d * rng.standard_normal(len(d))
            pts.append({"d": dd, "F": F, "vdd": np.full(len(d), sd_d ** 2), "vFF_th": np.zeros(len(d)),
                        "vdF": np.zeros(len(d)), "gain": np.ones(len(d)), "Fs_sin": np.zeros(len(d)),
                        "alpha_rad": np.zeros(len(d))})
        eiv.append(identify.fit_K_v_eiv(pts, noise, n_boot=49)["K_v"])
        x = np.concatenate([np.maximum(p["d"], 0) for p in pts]) ** 1.5
        ls.append(float(x @ np.concatenate([p["F"] for p in pts]) / (x @ x)))
    eiv, ls = np.array(eiv), np.array(ls)
    assert np.mean(ls) < 32 * 0.98                       # attenuated by > 2 %
    assert abs(np.mean(eiv) / 32 - 1) < 3 * eiv.std(ddof=1) / 32 / math.sqrt(len(eiv)) + 1e-3


def test_weighted_line_covers_with_known_heteroscedastic_variances():
    rng = np.random.default_rng(6)
    x = np.repeat(ALPHAS, 3)
    sd = 0.001 + 0.0004 * x                               # noisier at steep alpha
    hits, reps = np.zeros(2), 400
    for _ in range(reps):
        f = identify.fit_line_wls(x, 0.1 - 0.003 * x + sd * rng.standard_normal(len(x)), sd ** 2)
        hits += [f["ci_a"][0] <= 0.1 <= f["ci_a"][1], f["ci_b"][0] <= -0.003 <= f["ci_b"][1]]
    assert np.all((hits / reps >= 0.92) & (hits / reps <= 0.995)), hits / reps
    # zero variances (noise-free values): ordinary least squares
    y = 0.1 - 0.003 * x
    assert identify.fit_line_wls(x, y, np.zeros(len(x)))["a"] == pytest.approx(0.1, rel=1e-12)


def test_eiv_beats_ls_on_a_noisy_dataset(tmp_path):
    # 20 um on y and 0.2 deg on theta: least squares reads K_v ~6 % low with an interval
    # that misses; the errors-in-variables interval covers 32
    generate(tmp_path, 32.0, MU_S, MU_D, noise=0.03, noise_y_mm=0.02, noise_theta_deg=0.2, seed=31, rate=250)
    ls = identify.identify(tmp_path, method="ls")["K_v"]
    eiv = identify.identify(tmp_path)
    assert ls["K_v"] < 32 * 0.96 and ls["ci"][1] < 32
    k = eiv["K_v"]
    assert k["ci"][0] <= 32 <= k["ci"][1] and abs(k["K_v"] / 32 - 1) < 0.02
    assert eiv["mu_d"]["ci_a"][0] <= MU_D[0] <= eiv["mu_d"]["ci_a"][1]


def test_coverage_study_small(tmp_path):
    # a small version of `identify-coverage` (3 datasets of four models, two from each
    # simulator): the command's files, and loose bounds that tell the methods apart
    from harness import coverage
    models = (0, 4, 5, 8)
    assert [coverage.MODELS[m][1] for m in models] == ["apparatus"] * 2 + ["independent"] * 2
    assert run_cli(["identify-coverage", "--datasets", "3", "--boot", "49", "--workers", "1", "--seed", "99",
                    "--models", ",".join(map(str, models)), "--out", str(tmp_path)]) == 0
    res = np.genfromtxt(tmp_path / "datasets.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(res) == 3 * len(models) * len(identify.METHODS) and res["ok"][res["method"] == "eiv"].all()
    summary = json.loads((tmp_path / "summary.json").read_text())
    row = {(r["model"], r["method"], r["param"]): r for r in summary["summary"]}
    for m in models:
        label = coverage.MODELS[m][0]
        assert abs(row[label, "eiv", "K_v"]["bias_rel"]) < 0.02, label
        assert abs(row[label, "eiv", "mu_d_a"]["bias_rel"]) < 0.01, label
    assert row["3 % + 20 µm, 0.2°", "ls", "K_v"]["bias_rel"] < -0.03   # today's attenuation
    # rigid contact: no breakaway anywhere, so mu_s is not identified (and ls cannot reduce it)
    rigid = coverage.MODELS[8][0]
    assert row[rigid, "eiv", "mu_s_a"]["failed"] == 3 and row[rigid, "ls", "K_v"]["failed"] == 3
    assert all(c["misclassified"] == 0 for c in summary["classification"] if c["method"] == "eiv")
    text = (tmp_path / "report.md").read_text()
    assert "| forces 1 % | eiv |" in text and "Against the target" in text and "Classification" in text
    assert "identify-coverage --datasets 3 --out" in text
    for name in ("coverage.png", "coverage.svg", "errors.png", "errors.svg"):
        assert (tmp_path / name).is_file(), name
    # --report-only re-renders the same report from the saved datasets
    (tmp_path / "report.md").unlink()
    assert run_cli(["identify-coverage", "--datasets", "3", "--out", str(tmp_path), "--report-only"]) == 0
    assert (tmp_path / "report.md").read_text() == text
