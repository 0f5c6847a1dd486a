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
from scipy import ndimage, optimize, stats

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
                        ("mu_s_se", float), ("mu_d_se", float),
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
    rec["mu_s_se"] = rec["mu_d_se"] = np.nan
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


# ---- errors-in-variables reduction (the default method) -------------------------------

NOISE_CHANNELS = ("y_mm", "theta_deg", "F_a_N", "F_v_N")
SMOOTH_WINDOW = 21      # samples in each local-quadratic smoothing window
MU_S_WINDOW = 15        # stick samples before breakaway that the mu_s fit uses
POINT_STRIDE = 4        # smoothed points used for K_v: every 4th (windows of 21 overlap)
SLIDE_SIGMAS = 5.0      # breakaway drop needed, in standard errors of the drop
N_BOOT = 999            # bootstrap resamples of whole trials
NOISE_FLOOR = 1e-7      # a channel's noise below this fraction of its RMS counts as none
NOISE_DTYPE = np.dtype([("channel", "U16"), ("sigma_abs", float), ("rel", float), ("n", int)])


def _third_differences(t, x):
    """Third divided differences normalised to unit noise gain: D_i = sum_j w_ij x_j over
    samples (i, .., i+3) with weights that annihilate any quadratic in t (whatever the
    spacing) and sum_j w_ij^2 = 1, so E[D_i^2] = sum_j w_ij^2 sigma_j^2 for independent
    noise on a signal that is locally quadratic. Returns D (n-3) and the weights (n-3, 4)."""
    idx = np.arange(len(t) - 3)[:, None] + np.arange(4)
    tau = t[idx] - t[idx].mean(axis=1, keepdims=True)
    tau /= np.maximum(np.abs(tau).max(axis=1, keepdims=True), 1e-300)
    V = np.stack([np.ones_like(tau), tau, tau ** 2], axis=1)          # (m, 3, 4)
    w = np.linalg.svd(V)[2][:, -1, :]                                  # null vector, unit norm
    return (w * x[idx]).sum(axis=1), w, idx


def estimate_noise(trials) -> np.ndarray:
    """Each channel's noise from the data (NOISE_DTYPE, one row per channel of NOISE_CHANNELS):
    the variance model sigma^2(x) = sigma_abs^2 + (rel * x)^2, an absolute sensor floor plus a
    part proportional to the reading, pooled over all trials (one sensor per channel).

    The channels are smooth at the sampling rate, so their third differences (after
    normalisation, `_third_differences`) are the noise: E[D_i^2] = sum_j w_ij^2 sigma^2(x_j).
    That is linear in (sigma_abs^2, rel^2); it is fitted by non-negative least squares,
    weighted by the predicted variance of D_i^2 (2 pred^2 for Gaussian noise), with the
    differences beyond 4 predicted deviations trimmed (the breakaway's jump, the curvature
    at first contact) and the fit repeated until the kept set settles. Noise below
    NOISE_FLOOR of the channel's RMS is the rounding of the files' digits and is set to 0
    (such a channel is used as exact, unsmoothed)."""
    rows = []
    for c in NOISE_CHANNELS:
        D, U, V = [], [], []
        for _, s in trials:
            if len(s) < 4:
                continue
            d, w, idx = _third_differences(s["t_s"], s[c])
            x2 = s[c][idx] ** 2
            D.append(d)
            U.append((w ** 2).sum(axis=1))
            V.append((w ** 2 * x2).sum(axis=1))
        D2, A = np.concatenate(D) ** 2, np.column_stack([np.concatenate(U), np.concatenate(V)])
        keep = D2 <= np.quantile(D2, 0.5) * 16 if len(D2) else D2 > 0
        coef = np.zeros(2)
        for _ in range(8):
            if not keep.any() or not D2[keep].any():
                coef = np.zeros(2)
                break
            pred = A @ coef if coef.any() else np.full(len(D2), np.median(D2[keep]))
            pred = np.maximum(pred, 1e-12 * pred.max()) if pred.max() > 0 else np.ones(len(D2))
            wts = 1 / pred[keep]
            coef = optimize.nnls(A[keep] * wts[:, None], D2[keep] * wts)[0]
            new = D2 <= 16 * np.maximum(A @ coef, 0)
            if np.array_equal(new, keep):
                break
            keep = new
        rms = math.sqrt(float(np.mean(np.concatenate([s[c] for _, s in trials]) ** 2)))
        if coef[0] + coef[1] * rms ** 2 <= (NOISE_FLOOR * rms) ** 2:
            coef = np.zeros(2)   # rounding of the files' digits, not sensor noise
        rows.append((c, math.sqrt(coef[0]), math.sqrt(coef[1]), int(keep.sum())))
    return np.array(rows, NOISE_DTYPE)


def noise_variance(noise: np.ndarray, channel: str, level) -> np.ndarray:
    """sigma^2 of `channel` at true reading `level` (array) under the estimated model."""
    r = noise[noise["channel"] == channel][0]
    return r["sigma_abs"] ** 2 + (r["rel"] * np.asarray(level, float)) ** 2


def local_quadratic_matrix(t, window: int = SMOOTH_WINDOW, from_contact: bool = False) -> np.ndarray:
    """The linear smoother S (n x n) of a local quadratic regression in t: row i fits
    a + b (t - t_i) + c (t - t_i)^2 by least squares to the `window` samples nearest i
    (centred, shifted inward at the ends) and returns a. Exact for quadratics in t whatever
    the spacing; a smoothed channel is S x with variance sum_j S_ij^2 sigma_j^2.
    from_contact: sample 0 is first contact, where F ~ d^1.5 has unbounded derivatives;
    row i then uses at most i/4 samples either side (the relative bias of a local
    quadratic on a power law scales as (half-width / distance from its origin)^4)."""
    t = np.asarray(t, float)
    n = len(t)
    w = min(window, n)
    if w < 3:
        return np.eye(n)
    start = np.clip(np.arange(n) - w // 2, 0, n - w)
    idx = start[:, None] + np.arange(w)
    mask = np.ones((n, w))
    if from_contact:
        half = np.minimum(w // 2, np.arange(n) // 4)
        mask = (np.abs(idx - np.arange(n)[:, None]) <= half[:, None]).astype(float)
    scale = max(float(t[-1] - t[0]), 1e-300) / n
    tau = (t[idx] - t[:, None]) / scale
    X = np.stack([np.ones_like(tau), tau, tau ** 2], axis=-1) * mask[..., None]   # (n, w, 3)
    enough = mask.sum(axis=1) >= 3
    XtX = np.einsum("nwi,nwj->nij", X, X)
    XtX[~enough] = np.eye(3)
    row = np.linalg.solve(XtX, X.transpose(0, 2, 1))[:, 0, :]       # (n, w): e0' (X'X)^-1 X'
    S = np.zeros((n, n))
    np.put_along_axis(S, idx, row, axis=1)
    S[~enough] = np.eye(n)[~enough]
    return S


def _mu_var(alpha_rad, F_v, F_n, theta_rad, noise):
    """Variance of mu = F_v / F_n per sample at the given true levels (delta method):
    F_n = F_a cos a + L k tan(theta) sin a carries F_a's and theta's noise."""
    F_a = (F_n - spring_force(theta_rad) * math.sin(alpha_rad)) / math.cos(alpha_rad)
    v_Fn = (math.cos(alpha_rad) ** 2 * noise_variance(noise, "F_a_N", F_a)
            + (L_MM * K_N_PER_MM * math.sin(alpha_rad) / np.cos(theta_rad) ** 2) ** 2
            * noise_variance(noise, "theta_deg", np.degrees(theta_rad)) * (math.pi / 180) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = F_v / F_n
        v = (noise_variance(noise, "F_v_N", F_v) + mu ** 2 * v_Fn) / F_n ** 2
    v = np.where(F_n > 0, v, np.inf)
    pos = v[(v > 0) & np.isfinite(v)]
    return (np.maximum(v, 1e-12 * np.median(pos)) if len(pos) else v), v_Fn


def _poly_wls(t, yv, var, deg):
    """Weighted least squares polynomial (weights 1/var, the variances known): coefficients
    in powers of (t - t[-1]) and their covariance."""
    tau = t - t[-1]
    X = np.vander(tau, deg + 1, increasing=True)
    w = 1 / var
    A = X.T @ (X * w[:, None])
    cov = np.linalg.pinv(A)
    return cov @ (X.T @ (w * yv)), cov


def find_breakaway(t, mu, var, min_slide: int = MIN_SLIDE_SAMPLES, k: int = 5):
    """The breakaway as the largest drop of mu: the sample b maximising the drop from the
    weighted mean of mu over samples (b-k, b] to that over (b, b+k], in standard errors
    (weights 1/var; samples without a finite variance weigh 0; noise-free data: equal
    weights, the drop itself). A local statistic: the curved rise of the stick phase does
    not move it. None if no b leaves `min_slide` sliding samples."""
    n = len(mu)
    if n - min_slide <= 1:
        return None
    ok = np.isfinite(var)
    noisy = bool((var[ok] > 0).any())
    w = np.where(ok, 1 / np.where(ok & (var > 0), var, 1), 0.0) if noisy else ok.astype(float)
    cw, cm = np.concatenate([[0], np.cumsum(w)]), np.concatenate([[0], np.cumsum(w * np.where(ok, mu, 0))])
    b = np.arange(1, n - min_slide)
    lo, hi = np.maximum(b - k + 1, 0), np.minimum(b + k + 1, n)
    wb, wa = cw[b + 1] - cw[lo], cw[hi] - cw[b + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        drop = (cm[b + 1] - cm[lo]) / wb - (cm[hi] - cm[b + 1]) / wa
        z = drop * np.sqrt(wb * wa / (wb + wa)) if noisy else drop
    z = np.where(np.isfinite(z), z, -np.inf)
    return int(b[np.argmax(z)])


def _still_rising(t, mu, var, noisy: bool) -> bool:
    """A sticking ball's mu rises with the load; a sliding one's stays at mu_d: True if mu
    rises over the trial by more than DROP_REL of its level and (noisy data) by more than
    SLIDE_SIGMAS standard errors (weighted straight line through the samples in contact)."""
    ok = np.isfinite(var)
    tt, m, v = t[ok], mu[ok], var[ok]
    if len(tt) < 3:
        return False
    if not noisy:
        slope, level = np.polyfit(tt, m, 1)[0], abs(m).mean()
        return bool(slope * (tt[-1] - tt[0]) > DROP_REL * level)
    coef, cov = _poly_wls(tt, m, v, 1)
    rise, se = coef[1] * (tt[-1] - tt[0]), math.sqrt(cov[1, 1]) * (tt[-1] - tt[0])
    return bool(rise > SLIDE_SIGMAS * se and rise > DROP_REL * abs(coef[0]))


def _smooth_phase(t, x, noise, channel, smooth: bool, window: int, from_contact: bool):
    """A channel over one phase: smoothed values, their variances and the noise gain
    sum_j S_ij^2 of each (`local_quadratic_matrix`)."""
    S = local_quadratic_matrix(t, window, from_contact) if smooth else np.eye(len(t))
    xs = S @ x
    return xs, (S ** 2) @ noise_variance(noise, channel, xs), (S ** 2).sum(axis=1)


def reduce_trial_eiv(meta: dict, samples: np.ndarray, noise: np.ndarray, window: int = SMOOTH_WINDOW,
                     d_window_mm: float = D_WINDOW_MM):
    """One trial with the errors-in-variables reduction: a TRIAL_DTYPE record and the
    smoothed points for the K_v fit (dict of arrays d, F and their (co)variances)."""
    a = math.radians(meta["alpha_deg"])
    t = samples["t_s"]
    n = len(samples)
    r = reduce_samples(meta["alpha_deg"], samples)
    if not (r["d_n"] > 0).any():
        raise TrialDataError(f"{meta['file']}: d_n <= 0 in every sample (no contact): check that "
                             f"y_mm is the descent (positive down) and theta_deg is in degrees")
    noisy = bool((noise["sigma_abs"] > 0).any() or (noise["rel"] > 0).any())
    lev = {c: ndimage.median_filter(samples[c], 5, mode="nearest") if noisy else samples[c]
           for c in NOISE_CHANNELS}
    th_lev = np.radians(lev["theta_deg"])
    Fn_lev = lev["F_a_N"] * math.cos(a) + spring_force(th_lev) * math.sin(a)
    v_mu, v_Fn = _mu_var(a, lev["F_v_N"], Fn_lev, th_lev, noise)
    mu = np.where(np.isfinite(r["mu"]) & np.isfinite(v_mu), r["mu"], 0.0)
    v_mu = np.where(np.isfinite(r["mu"]), v_mu, np.inf)
    b = find_breakaway(t, mu, v_mu)

    def end_fit(lo, hi):
        """mu at sample hi-1 from a local quadratic over the stick samples before it."""
        sl = slice(max(lo, hi - MU_S_WINDOW), hi)
        ok = np.isfinite(v_mu[sl])
        if not noisy:
            return float(r["mu"][hi - 1]), 0.0
        if ok.sum() == 0:
            return math.nan, math.inf
        coef, cov = _poly_wls(t[sl][ok], mu[sl][ok], v_mu[sl][ok], min(2, ok.sum() - 1))
        return float(coef[0]), float(cov[0, 0])

    def slide_mean(lo):
        """mu_d over samples [lo, n): ratio of sums (unbiased to O(1/n), unlike a mean of
        ratios with noisy F_n) and its variance (delta method)."""
        sl = slice(lo, n)
        F_n = r["F_n"][sl].sum()
        m = float(samples["F_v_N"][sl].sum() / F_n)
        v = float((noise_variance(noise, "F_v_N", lev["F_v_N"][sl]).sum() + m ** 2 * v_Fn[sl].sum()) / F_n ** 2)
        return m, v

    observed = False
    if b is not None:
        mu_s, v_s = end_fit(0, b + 1)
        mu_d, v_d = slide_mean(b + 1)
        # snap to the drop: the last sample near b clearly above halfway between the stick
        # and sliding levels is the last stick sample (the change point of a curved stick
        # phase can miss it by a few samples; a sample within 3 sd of halfway decides nothing)
        near = np.arange(max(1, b - MU_S_WINDOW), min(n - MIN_SLIDE_SAMPLES, b + MU_S_WINDOW + 1))
        high = near[(mu[near] - 0.5 * (mu_s + mu_d)) > 3 * np.sqrt(v_mu[near])]
        if len(high) and high[-1] != b and mu_s > mu_d:
            b = int(high[-1])
            mu_s, v_s = end_fit(0, b + 1)
            mu_d, v_d = slide_mean(b + 1)
        drop = mu_s - mu_d
        observed = bool(drop > SLIDE_SIGMAS * math.sqrt(v_s + v_d) and drop > DROP_REL * abs(mu_s))
    rec = np.zeros((), TRIAL_DTYPE)
    rec["file"], rec["alpha_deg"], rec["specimen"] = meta["file"], meta["alpha_deg"], meta["specimen"]
    rec["mu_s"] = rec["mu_d"] = rec["mu_s_se"] = rec["mu_d_se"] = rec["y_break_mm"] = rec["mu_max"] = np.nan
    phases = [(0, n)]
    if observed:
        rec["slides"] = True
        rec["mu_s"], rec["mu_d"], rec["mu_s_se"], rec["mu_d_se"] = mu_s, mu_d, math.sqrt(v_s), math.sqrt(v_d)
        rec["mu_max"], rec["y_break_mm"], rec["n_slide"] = mu_s, samples["y_mm"][b], n - b - 1
        phases = [(0, b + 1), (b + 1, n)]
    elif _still_rising(t, mu, v_mu, noisy):
        m_end, v_end = end_fit(0, n)       # never slid: mu_s >= mu at the end of the descent
        rec["mu_max"] = m_end - 1.645 * math.sqrt(v_end)
    else:
        # kinetic from the first samples on: the stick phase (if any) is too short or too
        # lightly loaded to show; mu_d from all samples in contact, mu_s unobserved
        first = int(np.argmax(np.isfinite(v_mu)))
        mu_d, v_d = slide_mean(first)
        rec["slides"], rec["mu_d"], rec["mu_d_se"], rec["n_slide"] = True, mu_d, math.sqrt(v_d), n - first
    win = samples["y_mm"] <= d_window_mm
    rec["max_d_n_mm"], rec["max_d_t_mm"] = r["d_n"].max(), r["d_t"].max()
    rec["max_d_n_win_mm"] = r["d_n"][win].max() if win.any() else np.nan
    rec["max_d_t_win_mm"] = r["d_t"][win].max() if win.any() else np.nan

    # smoothed channels per phase -> d_n, F_n by Eqs. 1-4 with their (co)variances
    pts = {k: [] for k in ("d", "F", "vdd", "vFF_th", "vdF", "gain", "Fs_sin")}
    ca, sa = math.cos(a), math.sin(a)
    for lo, hi in phases:
        tt = t[lo:hi]
        y, vy, _ = _smooth_phase(tt, samples["y_mm"][lo:hi], noise, "y_mm", noisy, window, lo == 0)
        th, vth, _ = _smooth_phase(tt, samples["theta_deg"][lo:hi], noise, "theta_deg", noisy, window, lo == 0)
        Fa, _, gain = _smooth_phase(tt, samples["F_a_N"][lo:hi], noise, "F_a_N", noisy, window, lo == 0)
        th, vth = np.radians(th), vth * (math.pi / 180) ** 2
        d_n, _ = displacements(a, y, th)
        dd_dth = -L_MM * np.sin(a + th)                       # d(d_n)/d(theta), Eq. 4
        dF_dth = L_MM * K_N_PER_MM * sa / np.cos(th) ** 2     # d(F_n)/d(theta), Eqs. 1-2
        pts["d"].append(d_n)
        pts["F"].append(Fa * ca + spring_force(th) * sa)
        pts["vdd"].append(ca ** 2 * vy + dd_dth ** 2 * vth)
        pts["vFF_th"].append(dF_dth ** 2 * vth)
        pts["vdF"].append(dd_dth * dF_dth * vth)
        pts["gain"].append(gain)
        pts["Fs_sin"].append(spring_force(th) * sa)
    # neighbouring smoothed points share most of their window: every POINT_STRIDE-th
    # carries the information and keeps the fit and its bootstrap fast
    out = {k: np.concatenate(v)[::POINT_STRIDE if noisy else 1] for k, v in pts.items()}
    out["alpha_rad"] = np.full(len(out["d"]), a)
    return rec, out


def odr_objective(K, p: dict) -> np.ndarray:
    """Per point, the squared Mahalanobis distance from the observed (d_n, F_n) to the
    curve F = K d^1.5 (d >= 0), minimised over the point on the curve: the functional
    errors-in-variables likelihood with known (estimated) covariance, profiled over the
    true d_n (orthogonal distance regression in the metric of the noise). Gauss-Newton
    on the true d of every point at once. K scalar -> (n,); K array (m,) -> (m, n)."""
    K = np.asarray(K, float)[..., None]
    det = p["vdd"] * p["vFF"] - p["vdF"] ** 2
    Wdd, WFF, WdF = p["vFF"] / det, p["vdd"] / det, -p["vdF"] / det
    x = np.broadcast_to(np.maximum(p["d"], 0.0), np.broadcast_shapes(K.shape, p["d"].shape)).copy()
    tol = 1e-9 * np.sqrt(p["vdd"])          # of a standard deviation of d_n
    for _ in range(50):
        sq = np.sqrt(x)
        rd, rF = p["d"] - x, p["F"] - K * x * sq
        fp = 1.5 * K * sq
        g = -(Wdd * rd + WdF * rF) - fp * (WdF * rd + WFF * rF)
        H = Wdd + 2 * fp * WdF + fp ** 2 * WFF
        x_new = np.maximum(x - g / H, 0.0)
        done = bool((np.abs(x_new - x) <= tol).all())
        x = x_new
        if done:
            break
    rd, rF = p["d"] - x, p["F"] - K * x ** 1.5
    return Wdd * rd ** 2 + 2 * WdF * rd * rF + WFF * rF ** 2


def _metric(p: dict, noise: np.ndarray, K: float | None) -> dict:
    """The points' covariance with var(F_n) at a level: the fitted K d^1.5 if K is given
    (weights that do not follow a point's own force noise, whose correlation with it
    would bias the fit by ~ -2 rel^2 gain), else the smoothed F_n. Noise-free data have
    zero variances: floors far below any noise keep the metric invertible (the fit is then
    least squares along F with d_n exact)."""
    q = dict(p)
    ca = np.cos(p["alpha_rad"])
    F = p["F"] if K is None else K * np.maximum(p["d"], 0) ** 1.5
    q["vFF"] = ca ** 2 * p["gain"] * noise_variance(noise, "F_a_N", (F - p["Fs_sin"]) / ca) + p["vFF_th"]
    q["vdd"] = p["vdd"] + (1e-12 * max(float(np.abs(p["d"]).max()), 1e-300)) ** 2
    q["vFF"] = q["vFF"] + (1e-9 * max(float(np.abs(p["F"]).max()), 1e-300)) ** 2
    return q


def fit_K_v_eiv(points: list, noise: np.ndarray, n_boot: int = N_BOOT, seed: int = 0) -> dict:
    """K_v of F_n = K_v d_n^1.5 by errors-in-variables (`odr_objective`) over the trials'
    smoothed points (one dict per trial, `reduce_trial_eiv`), paper units.

    K_v minimises Q(K) = sum over trials g of Q_g(K), Q_g the trial's summed objective,
    with var(F_n) at the fitted force (`_metric`, two passes). The
    95 % interval is a percentile bootstrap that resamples whole trials (samples within a
    trial share their smoothing and are serially correlated, trials are independent):
    a resample's estimate minimises sum_g n_g Q_g(K) with n_g its multinomial counts. The
    Q_g are tabulated on a grid of K around the estimate (wide enough for every resample),
    so each resample is a weighted sum and a parabolic refinement of its minimum. Also
    returned: the sandwich (trial-clustered) interval of the same estimate."""
    G = len(points)
    raw = {k: np.concatenate([q[k] for q in points]) for k in points[0]}
    starts = np.cumsum([0] + [len(q["d"]) for q in points[:-1]])
    d = np.maximum(raw["d"], 0)
    K0 = float((raw["F"] * d ** 1.5).sum() / (d ** 3).sum())
    K = None
    for _ in range(2):
        p = _metric(raw, noise, K)
        K = float(optimize.minimize_scalar(lambda k: float(odr_objective(k, p).sum()), bounds=(0.3 * K0, 3 * K0),
                                           method="bounded", options={"xatol": 1e-10 * K0}).x)
    p = _metric(raw, noise, K)

    def Qg(K):       # (len(K), G): each trial's objective on a grid of K
        return np.add.reduceat(odr_objective(np.atleast_1d(K), p), starts, axis=1)

    K = float(optimize.minimize_scalar(lambda k: float(Qg(k).sum()), bounds=(0.5 * K, 2 * K),
                                       method="bounded", options={"xatol": 1e-10 * K}).x)
    h = 1e-4 * K
    q3 = Qg([K - h, K, K + h])
    B = (q3[2] - q3[0]) / (2 * h)
    C = float((q3[2] - 2 * q3[1] + q3[0]).sum()) / h ** 2
    se = math.sqrt(G / (G - 1) * float(B @ B)) / C if G > 1 and C > 0 else 0.0
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(G, np.full(G, 1 / G), size=n_boot).astype(float)
    half = max(6 * se, 1e-9 * K)
    for _ in range(6):
        grid = K + half * np.linspace(-1, 1, 61)
        tot = counts @ Qg(grid).T                      # (n_boot, grid)
        j = np.argmin(tot, axis=1)
        if 0 < j.min() and j.max() < len(grid) - 1:
            break
        half *= 3
    j = np.clip(j, 1, len(grid) - 2)
    rows = np.arange(n_boot)
    lo, mid, hi = tot[rows, j - 1], tot[rows, j], tot[rows, j + 1]
    den = lo - 2 * mid + hi
    boot = grid[j] + np.where(den > 0, 0.5 * (lo - hi) / np.where(den > 0, den, 1), 0.0) * (grid[1] - grid[0])
    e = p["F"] - K * d ** 1.5
    t = stats.t.ppf(0.975, G - 1) if G > 1 else math.nan
    return {"K_v": K, "n_samples": int(len(e)), "n_trials": G, "rms_N": float(np.sqrt(np.mean(e ** 2))),
            "rms_rel": float(np.sqrt(np.mean(e ** 2) / np.mean(p["F"] ** 2))),
            "ci": tuple(float(x) for x in np.percentile(boot, [2.5, 97.5])),
            "ci_sandwich": (K - t * se, K + t * se), "n_boot": n_boot,
            "boot_se": float(boot.std(ddof=1)) if n_boot > 1 else math.nan}


def fit_line_wls(alpha_deg, mu, var, what: str = "mu") -> dict:
    """Straight line mu = a + b alpha_deg through per-trial values with known variances
    `var`, plus an unknown between-trial variance tau^2 (specimens differ): random-effects
    meta-regression. tau^2 by the method of moments (DerSimonian-Laird for a line),
    weights 1/(var + tau^2), 95 % intervals with the Knapp-Hartung variance (residual
    scale, floored at 1: never narrower than the known variances allow) and t with n-2
    dof. Noise-free values (all var 0) fall back to `fit_line`."""
    x, yv, v = (np.asarray(z, float) for z in (alpha_deg, mu, var))
    if not (v > 0).any():
        return {**fit_line(x, yv, what), "tau2": 0.0}
    if len(np.unique(x)) < 2:
        raise TrialDataError(f"{what} line needs trials at >= 2 distinct alphas, "
                             f"got alpha = {sorted(set(x.tolist()))}")
    n = len(x)
    X = np.column_stack([np.ones(n), x])
    v = np.maximum(v, 1e-12 * v[v > 0].min())

    def wls(w):
        A = np.linalg.inv(X.T @ (X * w[:, None]))
        beta = A @ (X.T @ (w * yv))
        return beta, A, yv - X @ beta

    w = 1 / v
    beta, A, res = wls(w)
    tau2 = 0.0
    if n > 2:
        Qe = float(w @ res ** 2)
        P_tr = w.sum() - np.trace(A @ (X.T @ (X * (w ** 2)[:, None])))
        tau2 = max(0.0, (Qe - (n - 2)) / P_tr)
        w = 1 / (v + tau2)
        beta, A, res = wls(w)
        s2 = max(1.0, float(w @ res ** 2) / (n - 2))
        t = stats.t.ppf(0.975, n - 2)
        ha, hb = t * math.sqrt(s2 * A[0, 0]), t * math.sqrt(s2 * A[1, 1])
        s = math.sqrt(float(res @ res) / (n - 2))
    else:
        ha = hb = s = math.nan
    a, b = float(beta[0]), float(beta[1])
    return {"a": a, "b_per_deg": b, "ci_a": (a - ha, a + ha), "ci_b": (b - hb, b + hb),
            "n": n, "rms": s, "tau2": tau2}


def hertz_K_v(E_MPa: float, R_c_mm: float) -> float:
    """Eq. 11 (Poisson 0.5): K_v = 16 sqrt(R_c) E / 9, N/mm^1.5 for E in MPa, R_c in mm."""
    return 16 * math.sqrt(R_c_mm) * E_MPa / 9


METHODS = ("eiv", "ls")


def identify(folder, d_window_mm: float = D_WINDOW_MM, method: str = "eiv") -> dict:
    """Reduce a trial folder (`identify_trials`)."""
    return {**identify_trials(read_trials(folder), d_window_mm, method), "folder": str(folder)}


def identify_trials(trials, d_window_mm: float = D_WINDOW_MM, method: str = "eiv") -> dict:
    """Reduce trials [(meta, samples), ...]: per-trial table (TRIAL_DTYPE array), K_v fit and
    the mu_s, mu_d lines (sliding trials only).

    method "eiv" (default): the errors-in-variables reduction (noise per channel from the
    data, `estimate_noise`; breakaway as the change point of mu, `reduce_trial_eiv`; K_v by
    `fit_K_v_eiv`, lines by `fit_line_wls`). method "ls": the earlier reduction, kept for
    comparison: mu_s the maximum of mu, K_v by least squares (`fit_K_v`), lines by `fit_line`."""
    if method not in METHODS:
        raise ValueError(f"method {method!r}: one of {', '.join(METHODS)}")
    if method == "eiv":
        noise = estimate_noise(trials)
        out = [reduce_trial_eiv(m, s, noise, d_window_mm=d_window_mm) for m, s in trials]
        table = np.array([r for r, _ in out], TRIAL_DTYPE)
        k_v = fit_K_v_eiv([p for _, p in out], noise)
    else:
        noise = None
        table = np.array([reduce_trial(m, s, d_window_mm) for m, s in trials], TRIAL_DTYPE)
        d_n, F_n, grp = [], [], []
        for i, (m, s) in enumerate(trials):
            r = reduce_samples(m["alpha_deg"], s)
            use = (r["d_n"] > 0) & (r["F_n"] > 0)
            d_n.append(r["d_n"][use])
            F_n.append(r["F_n"][use])
            grp.append(np.full(use.sum(), i))
        k_v = fit_K_v(np.concatenate(d_n), np.concatenate(F_n), np.concatenate(grp))
    sl = table[table["slides"]]
    never = table[~table["slides"]]
    hint = (f"; {len(never)} trial(s) never slide (alpha = "
            f"{sorted(set(never['alpha_deg'].tolist()))})" if len(never) else "")
    try:
        if method == "eiv":
            obs = sl[np.isfinite(sl["mu_s"])]   # breakaway observed
            line_s = fit_line_wls(obs["alpha_deg"], obs["mu_s"], obs["mu_s_se"] ** 2, "mu_s (Eq. 15)")
            line_d = fit_line_wls(sl["alpha_deg"], sl["mu_d"], sl["mu_d_se"] ** 2, "mu_d (Eq. 16)")
        else:
            line_s = fit_line(sl["alpha_deg"], sl["mu_s"], "mu_s (Eq. 15)")
            line_d = fit_line(sl["alpha_deg"], sl["mu_d"], "mu_d (Eq. 16)")
    except TrialDataError as e:
        raise TrialDataError(f"{e}{hint}") from None
    return {"trials": trials, "table": table, "K_v": k_v, "mu_s": line_s, "mu_d": line_d,
            "noise": noise, "method": method, "d_window_mm": d_window_mm}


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
