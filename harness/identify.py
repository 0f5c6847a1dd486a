"""Friction-apparatus data reduction (paper 2.1.2, 3.1.2; SPEC 5): trials -> K_v, mu lines.

Per sample (paper units: mm, N, deg; the apparatus constants L = 47 mm, k = 0.034 N/mm):
    F_s = L k tan(theta)                                  Eq. 2, spring force (N)
    F_n = F_a cos(alpha) + F_s sin(alpha)                 Eq. 1, normal force (N)
    mu  = F_v / F_n                                       Eq. 3
    d_n = y cos(alpha) - L (cos(alpha) - cos(alpha + theta))   Eq. 4 (mm)
    d_t = y sin(alpha) + L (sin(alpha + theta) - sin(alpha))   Eq. 5 (mm; the paper's v is y)
Samples with F_n > 0 count. Per trial: breakaway is the maximum of mu; the trial slides if mu
then drops clearly below it (noise-aware test in `reduce_trial`); mu_s = that maximum,
mu_d = mean mu after it (the sliding phase). A trial that never slides gives only a lower
bound on mu_s and no mu_d: it is reported and left out of both lines. The maximum of a noisy
mu is biased upward (by about the noise's largest excursion near the peak).
Over all trials: K_v by least squares on F_n = K_v d_n^1.5 (Eq. 6), and straight lines
mu_s(alpha), mu_d(alpha) (Eqs. 15-16), each with a 95 % confidence interval. Eq. 11 gives
the Hertz value K_v = 16 sqrt(R_c) E / 9 to compare with.

CLI: python -m harness identify TRIALS_DIR --out DIR
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from catheter_physics.params import N_PER_MM15, write_ssv
from .trials import TrialDataError, read_trials

L_MM = 47.0            # shaft length L, mm
K_N_PER_MM = 0.034     # spring constant k, N/mm
BALL_RADIUS_MM = 0.5   # 1 mm ball: R_c of Eq. 11, mm

# A trial slides if mu falls after its maximum by more than DROP_SIGMAS noise deviations
# and by DROP_REL of the maximum (noise-free data has no deviation to scale with).
DROP_SIGMAS = 6.0
DROP_REL = 0.02
MIN_SLIDE_SAMPLES = 5   # a sliding phase shorter than this cannot give a mean
D_WINDOW_MM = 0.2       # Figs. 10-11: max displacement until the shaft descends 0.2 mm

REDUCED_DTYPE = np.dtype([(c, float) for c in ("F_s", "F_n", "mu", "d_n", "d_t")])
TRIAL_DTYPE = np.dtype([("file", "U64"), ("alpha_deg", float), ("specimen", "U32"),
                        ("slides", bool), ("mu_max", float), ("mu_s", float), ("mu_d", float),
                        ("y_break_mm", float), ("n_slide", int),
                        ("max_d_n_mm", float), ("max_d_t_mm", float),
                        ("max_d_n_win_mm", float), ("max_d_t_win_mm", float)])


def spring_force(theta_rad):
    """Eq. 2: F_s = L k tan(theta), N."""
    return L_MM * K_N_PER_MM * np.tan(theta_rad)


def displacements(alpha_rad, y_mm, theta_rad):
    """Eqs. 4-5: the ball's normal (into the specimen) and tangential (downhill)
    displacement from the first-contact point, mm. Written with half-angle products:
    cos(a) - cos(a+t) = 2 sin(a+t/2) sin(t/2) keeps d_n accurate when the two terms are
    nearly equal (sliding: d_n of um from terms of 0.1 mm)."""
    half = 0.5 * theta_rad
    d_n = y_mm * np.cos(alpha_rad) - 2 * L_MM * np.sin(alpha_rad + half) * np.sin(half)
    d_t = y_mm * np.sin(alpha_rad) + 2 * L_MM * np.cos(alpha_rad + half) * np.sin(half)
    return d_n, d_t


def reduce_samples(alpha_deg: float, samples: np.ndarray) -> np.ndarray:
    """Eqs. 1-5 per sample: structured array F_s, F_n (N), mu (1), d_n, d_t (mm).
    mu is nan where F_n <= 0 (no contact)."""
    a = math.radians(alpha_deg)
    th = np.radians(samples["theta_deg"])
    out = np.empty(len(samples), REDUCED_DTYPE)
    out["F_s"] = spring_force(th)
    out["F_n"] = samples["F_a_N"] * math.cos(a) + out["F_s"] * math.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["mu"] = np.where(out["F_n"] > 0, samples["F_v_N"] / out["F_n"], np.nan)
    out["d_n"], out["d_t"] = displacements(a, samples["y_mm"], th)
    return out


def _noise_sigma(x: np.ndarray) -> float:
    """Robust noise deviation of a plateau: from successive differences (insensitive to a
    slow trend), MAD-scaled to a Gaussian sigma."""
    if len(x) < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(np.diff(x))) / math.sqrt(2))


def reduce_trial(meta: dict, samples: np.ndarray, d_window_mm: float = D_WINDOW_MM) -> np.void:
    """One trial -> a TRIAL_DTYPE record (mu_s, mu_d nan if it never slides)."""
    r = reduce_samples(meta["alpha_deg"], samples)
    ok = r["F_n"] > 0
    if not (r["d_n"] > 0).any():
        raise TrialDataError(f"{meta['file']}: d_n <= 0 in every sample (no contact): check that "
                             f"y_mm is the descent (positive down) and theta_deg is in degrees")
    if ok.sum() < 2:
        raise TrialDataError(f"{meta['file']}: fewer than 2 samples with F_n > 0")
    mu, y = r["mu"][ok], samples["y_mm"][ok]
    b = int(np.argmax(mu))
    post = mu[b + 1:]
    drop = mu[b] - post.mean() if len(post) else 0.0
    slides = (len(post) >= MIN_SLIDE_SAMPLES and drop > DROP_SIGMAS * _noise_sigma(post)
              and drop > DROP_REL * mu[b])
    if slides:
        # noise can put the maximum a little before the true breakaway: the sliding phase
        # starts after the last sample still above halfway between the peak and the plateau
        above = np.flatnonzero(post > 0.5 * (mu[b] + np.median(post)))
        post = post[above[-1] + 1:] if len(above) else post
    win = samples["y_mm"] <= d_window_mm
    rec = np.zeros((), TRIAL_DTYPE)
    rec["file"], rec["alpha_deg"], rec["specimen"] = meta["file"], meta["alpha_deg"], meta["specimen"]
    rec["slides"], rec["mu_max"] = slides, mu[b]
    rec["mu_s"] = mu[b] if slides else np.nan
    rec["mu_d"] = post.mean() if slides else np.nan
    rec["y_break_mm"] = y[b] if slides else np.nan
    rec["n_slide"] = len(post) if slides else 0
    rec["max_d_n_mm"], rec["max_d_t_mm"] = r["d_n"].max(), r["d_t"].max()
    rec["max_d_n_win_mm"] = r["d_n"][win].max() if win.any() else np.nan
    rec["max_d_t_win_mm"] = r["d_t"][win].max() if win.any() else np.nan
    return rec


def fit_K_v(d_n, F_n, groups) -> dict:
    """Least squares F_n = K_v d_n^1.5 (Eq. 6) through the origin, paper units.

    Returns K_v (N/mm^1.5), the RMS residual (N) and relative to RMS F_n, and two 95 %
    intervals: `ci` clusters the residuals by trial (samples of one trial are serially
    correlated and share a specimen, so they are not independent: this is the honest one),
    `ci_iid` treats every sample as independent (too narrow for real data)."""
    d_n, F_n, groups = map(np.asarray, (d_n, F_n, groups))
    x = d_n ** 1.5
    sxx = float(x @ x)
    K = float(x @ F_n) / sxx
    e = F_n - K * x
    n = len(x)
    rms = float(np.sqrt(np.mean(e ** 2)))
    se_iid = math.sqrt(float(e @ e) / (n - 1) / sxx) if n > 1 else math.nan
    ids = np.unique(groups)
    G = len(ids)
    score = np.array([float(x[groups == g] @ e[groups == g]) for g in ids])
    # CR1 cluster-robust variance, small-sample factor G/(G-1), t with G-1 dof
    se_cl = math.sqrt(G / (G - 1) * float(score @ score)) / sxx if G > 1 else math.nan
    t_cl = stats.t.ppf(0.975, G - 1) if G > 1 else math.nan
    t_iid = stats.t.ppf(0.975, n - 1) if n > 1 else math.nan
    return {"K_v": K, "n_samples": n, "n_trials": G, "rms_N": rms,
            "rms_rel": rms / float(np.sqrt(np.mean(F_n ** 2))),
            "ci": (K - t_cl * se_cl, K + t_cl * se_cl),
            "ci_iid": (K - t_iid * se_iid, K + t_iid * se_iid)}


def fit_line(alpha_deg, mu, what: str = "mu") -> dict:
    """Straight line mu = a + b alpha_deg by least squares, 95 % intervals on a and b
    (t with n-2 dof; nan with only 2 points)."""
    x, yv = np.asarray(alpha_deg, float), np.asarray(mu, float)
    if len(np.unique(x)) < 2:
        raise TrialDataError(f"{what} line needs trials at >= 2 distinct alphas, "
                             f"got alpha = {sorted(set(x.tolist()))}")
    n = len(x)
    xm = x.mean()
    sxx = float(((x - xm) ** 2).sum())
    b = float(((x - xm) * (yv - yv.mean())).sum()) / sxx
    a = float(yv.mean() - b * xm)
    res = yv - (a + b * x)
    if n > 2:
        s = math.sqrt(float(res @ res) / (n - 2))
        t = stats.t.ppf(0.975, n - 2)
        ha, hb = t * s * math.sqrt(1 / n + xm ** 2 / sxx), t * s / math.sqrt(sxx)
    else:
        s = ha = hb = math.nan
    return {"a": a, "b_per_deg": b, "ci_a": (a - ha, a + ha), "ci_b": (b - hb, b + hb),
            "n": n, "rms": s}


def hertz_K_v(E_MPa: float, R_c_mm: float) -> float:
    """Eq. 11 (Poisson 0.5): K_v = 16 sqrt(R_c) E / 9, N/mm^1.5 for E in MPa, R_c in mm."""
    return 16 * math.sqrt(R_c_mm) * E_MPa / 9


def identify(folder, d_window_mm: float = D_WINDOW_MM) -> dict:
    """Reduce a trial folder: the trials read, per-trial table (TRIAL_DTYPE array), K_v fit
    (`fit_K_v`), mu_s and mu_d lines (`fit_line`, sliding trials only)."""
    trials = read_trials(folder)
    table = np.array([reduce_trial(m, s, d_window_mm) for m, s in trials], TRIAL_DTYPE)
    d_n, F_n, grp = [], [], []
    for i, (m, s) in enumerate(trials):
        r = reduce_samples(m["alpha_deg"], s)
        use = (r["d_n"] > 0) & (r["F_n"] > 0)
        d_n.append(r["d_n"][use])
        F_n.append(r["F_n"][use])
        grp.append(np.full(use.sum(), i))
    sl = table[table["slides"]]
    never = table[~table["slides"]]
    hint = (f"; {len(never)} trial(s) never slide (alpha = "
            f"{sorted(set(never['alpha_deg'].tolist()))})" if len(never) else "")
    try:
        line_s = fit_line(sl["alpha_deg"], sl["mu_s"], "mu_s (Eq. 15)")
        line_d = fit_line(sl["alpha_deg"], sl["mu_d"], "mu_d (Eq. 16)")
    except TrialDataError as e:
        raise TrialDataError(f"{folder}: {e}{hint}") from None
    return {"folder": str(folder), "trials": trials, "table": table,
            "K_v": fit_K_v(np.concatenate(d_n), np.concatenate(F_n), np.concatenate(grp)),
            "mu_s": line_s, "mu_d": line_d, "d_window_mm": d_window_mm}


def fmu_values(result: dict) -> dict:
    """The fitted parameters by FMI name, SI (SPEC 7): K_v in N/m^1.5, slopes per rad."""
    deg = 180 / math.pi
    return {"vessel.K_v": result["K_v"]["K_v"] * N_PER_MM15,
            "vessel.mu_s0": result["mu_s"]["a"], "vessel.mu_d0": result["mu_d"]["a"],
            "vessel.mu_s_slope": result["mu_s"]["b_per_deg"] * deg,
            "vessel.mu_d_slope": result["mu_d"]["b_per_deg"] * deg}


FMU_UNITS = {"vessel.K_v": "N/m1.5", "vessel.mu_s0": "1", "vessel.mu_d0": "1",
             "vessel.mu_s_slope": "1/rad", "vessel.mu_d_slope": "1/rad"}


def write_outputs(result: dict, out, E_MPa: float, R_c_mm: float) -> dict:
    """per_trial.csv, fit.json, identified.ssv in `out`; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = result["table"]
    paths = {"table": out / "per_trial.csv", "fit": out / "fit.json", "ssv": out / "identified.ssv"}
    np.savetxt(paths["table"], np.column_stack([t[c] for c in TRIAL_DTYPE.names]), delimiter=",",
               fmt="%s", header=",".join(TRIAL_DTYPE.names), comments="")
    values = fmu_values(result)
    fit = {k: result[k] for k in ("folder", "K_v", "mu_s", "mu_d", "d_window_mm")}
    fit["units"] = {"K_v": "N/mm^1.5", "rms_N": "N", "a": "1", "b_per_deg": "1/deg",
                    "d_window_mm": "mm"}
    fit["hertz"] = {"E_MPa": E_MPa, "R_c_mm": R_c_mm, "K_v": hertz_K_v(E_MPa, R_c_mm)}
    fit["never_slides"] = t["file"][~t["slides"]].tolist()
    fit["fmu"] = {k: {"value": v, "unit": FMU_UNITS[k]} for k, v in values.items()}
    paths["fit"].write_text(json.dumps(fit, indent=2) + "\n")
    write_ssv(paths["ssv"], "identified", values, FMU_UNITS)
    return paths
