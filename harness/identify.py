"""Friction-apparatus data reduction (paper 2.1.2, 3.1.2; docs/model.md §5.2): trials -> K_v, mu lines.

Per sample (paper units: mm, N, deg; the apparatus constants L = 47 mm, k = 0.034 N/mm):
    F_s = L k tan(theta)                                  Eq. 2, spring force (N)
    F_n = F_a cos(alpha) + F_s sin(alpha)                 Eq. 1, normal force (N)
    mu  = F_v / F_n                                       Eq. 3
    d_n = y cos(alpha) - L (cos(alpha) - cos(alpha + theta))   Eq. 4 (mm)
    d_t = y sin(alpha) + L (sin(alpha + theta) - sin(alpha))   Eq. 5 (mm; the paper's v is y)
Over all trials: K_v of F_n = K_v d_n^1.5 (Eq. 6), and straight lines mu_s(alpha),
mu_d(alpha) (Eqs. 15-16), each with a 95 % confidence interval. Eq. 11 gives the Hertz value
K_v = 16 sqrt(R_c) E / 9 to compare with. Two methods:

"ls", the earlier reduction, kept for comparison. Samples with F_n > 0; breakaway is the
maximum of mu, mu_s that maximum (biased upward: the largest noise excursion near the peak),
mu_d the mean of mu after it; K_v by least squares on the raw samples (attenuated: noise on
y and theta enters d_n through Eq. 4, errors in the regressor), interval clustered by trial.

"eiv" (default), errors in variables:
1. Noise per channel from the data (`estimate_noise`). The signals are smooth at the
   sampling rate, so a third difference D (weights annihilating any quadratic in t, unit
   norm) is noise: E[D^2] = sum_j w_j^2 sigma^2(x_j), with sigma^2(x) = sigma_abs^2 +
   (rel x)^2 per channel (a sensor floor plus a part proportional to the reading), fitted
   by non-negative least squares pooled over the trials, outliers (breakaway) trimmed.
2. Breakaway (`reduce_trial_eiv`, `find_breakaway`): the largest drop of mu, mu taken as a
   ratio of summed forces over 5 samples either side (a ratio of sums stays bounded where
   F_n is near 0 and noisy), measured in standard errors. The kinematics mark the onset
   less well: in the virtual apparatus theta jumps by 0.28 deg at breakaway at 8 deg but
   only bends at 12 deg, and d_t carries L cos(alpha + theta) = 45 mm/rad of theta's noise
   (160 um per sample at 0.2 deg); they are reported (d_t maxima), the forces locate the
   onset. mu_s = F_v/F_n at the breakaway, F_v and F_n each from a local quadratic in t
   over the 15 stick samples before the drop, extrapolated to the middle of the sample
   interval in which the ball broke away (uniform there: slope^2 dt^2 / 12 added to the
   variance): a value at a place chosen by the drop, not by its own noise, so not the max
   bias. mu_d = sum F_v / sum F_n over the sliding phase (a ratio of sums: unbiased to
   O(1/n), where a mean of ratios with noisy F_n is biased by ~ var(F_n)/F_n^2). Variances
   by the delta method from step 1. A trial slides ("breakaway") if mu drops by > 5
   standard errors and > 2 %, to a level below (1 - STICK_GAP) tan(a) (see below). Without a drop it is classified by the apparatus's mechanics
   (`classify_unbroken`): the ball's balance gives mu = tan(a) - F_s / (F_n cos a), so a
   sticking ball with the spring pushing back stays at or below tan(a) and approaches it;
   a sliding one stays at mu_d < mu_s < tan(a). Rising, or level within STICK_GAP = 5 % of
   tan(a): "sticking" (mu_s >= a one-sided 95 % lower bound of mu at the end; left out of
   both lines). Flat or falling below (1 - STICK_GAP) tan(a) by 5 standard errors:
   "kinetic", the stick phase too short, too lightly loaded or too noisy to see (mu_d over
   the second half of the descent only; the virtual apparatus breaks away within 1 um of
   descent at 20-25 deg). Before all this, force offsets are tared from approach samples
   (`tare`) and isolated force spikes dropped (`despike`).
3. Smoothing (`local_quadratic_matrix`): y, theta and F_a per phase (stick, sliding) by
   local quadratics in t over 41 samples, at most (samples since contact)/4 either side
   near first contact (F ~ d^1.5 has unbounded derivatives there); a smoothed value
   x_i = sum_j S_ij x_j has variance sum_j S_ij^2 sigma_j^2. This cuts the noise of d_n
   (tens of um from 20 um on y and 0.2 deg on theta, L sin(alpha + theta) = 8-22 mm/rad)
   by ~4 (interior variance gain 9/(4 * 41)) before the fit, so that the second-order
   (curvature) bias of step 4, which scales with var(d_n)/d_n^2, is small. The width was
   chosen on development seeds (not those of the coverage study): at 20 um and 0.2 deg, 21
   samples left K_v scattering by 1.3 % between datasets, 41 by 0.6 %, 61 no less.
4. K_v by orthogonal distance regression in the metric of the noise (`odr_objective`,
   `fit_K_v_eiv`). Functional model: each smoothed point i observes the true (d_i,
   K_v d_i^1.5) with Gaussian error of covariance C_i,
       var d_n = cos^2(a) var y + (L sin(a + theta))^2 var theta          (Eq. 4)
       var F_n = cos^2(a) var F_a + (L k sin(a) / cos^2 theta)^2 var theta (Eqs. 1-2)
       cov     = -L sin(a + theta) L k sin(a) / cos^2(theta) var theta     (theta in both)
   The log-likelihood is -1/2 sum_i r_i' C_i^-1 r_i with r_i = (d_obs - d_i, F_obs - K d_i^1.5);
   maximising over the nuisance d_i (Gauss-Newton per point) leaves the profile
   Q(K) = sum_i min_d r' C^-1 r, the squared Mahalanobis distance of each point from the
   curve, minimised over K (bounded Brent). To first order in the noise its estimating
   equation has zero mean at the true K whatever the noise in d_n, which least squares
   (the case C_dd = 0) lacks: that is the attenuation removed. var F_n is taken at the
   fitted force K d^1.5 (two passes), not at the point's own noisy force, whose
   correlation with the weight would bias K by ~ -2 rel^2 (noise gain of the smoother).
   Interval: bootstrap over whole trials (samples of a trial are correlated through the
   smoothing and the specimen), each resample refitted exactly from tabulated Q_g(K), the
   95 % interval K +- t(G-1) sqrt(G/(G-1)) sd_boot (G trials).
5. Lines: per-trial values with their variances v_i plus a between-trial variance tau^2
   (specimens differ), weights 1/(v_i + tau^2), tau^2 by the method of moments,
   Knapp-Hartung intervals (t with n-2 dof, residual scale floored at 1) (`fit_line_wls`).

How well this works, measured (bias, RMSE, coverage of each interval and the
classification, over noise models of the virtual apparatus and variants of a second,
independently written simulator, beside "ls"): `python -m harness identify-coverage`
(harness/coverage.py, harness/trials_independent.py).

CLI: python -m harness identify TRIALS_DIR --out DIR [--method eiv|ls]
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import scipy.sparse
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
                        ("slides", bool), ("state", "U12"), ("evidence", "U160"),
                        ("mu_max", float), ("mu_s", float), ("mu_d", float),
                        ("mu_s_se", float), ("mu_d_se", float),
                        ("y_break_mm", float), ("n_slide", int),
                        ("max_d_n_mm", float), ("max_d_t_mm", float),
                        ("max_d_n_win_mm", float), ("max_d_t_win_mm", float),
                        ("tare_F_a_N", float), ("tare_F_v_N", float), ("tare_drift", bool), ("n_spikes", int)])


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
    rec["state"] = "breakaway" if slides else "sticking"
    rec["evidence"] = (f"mu drops {drop / mu[b]:.1%} after its maximum" if slides else
                       "no drop of mu after its maximum")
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
SMOOTH_WINDOW = 41      # samples in each local-quadratic smoothing window
MU_S_WINDOW = 15        # stick samples before breakaway that the mu_s fit uses
POINT_STRIDE = 4        # smoothed points used for K_v: every 4th (windows of 41 overlap)
SLIDE_SIGMAS = 5.0      # breakaway drop needed, in standard errors of the drop
STICK_GAP = 0.05        # a flat mu within this fraction of tan(alpha) is a sticking ball at the ceiling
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


def _nnls2(A, b) -> np.ndarray:
    """argmin |A c - b| over c >= 0 for two columns: the unconstrained solution if it is
    non-negative, else the better of the two one-column fits (the KKT cases)."""
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    if (c >= 0).all():
        return c
    best = np.zeros(2)
    for j in range(2):
        aa = float(A[:, j] @ A[:, j])
        cj = np.zeros(2)
        cj[j] = max(float(A[:, j] @ b) / aa, 0.0) if aa > 0 else 0.0
        if np.sum((A @ cj - b) ** 2) < np.sum((A @ best - b) ** 2):
            best = cj
    return best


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
            coef = _nnls2(A[keep] * wts[:, None], D2[keep] * wts)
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


def local_quadratic_matrix(t, window: int = SMOOTH_WINDOW, from_contact: int | None = None,
                           sparse: bool = False):
    """The linear smoother S (n x n) of a local quadratic regression in t: row i fits
    a + b (t - t_i) + c (t - t_i)^2 by least squares to the `window` samples nearest i
    (centred, shifted inward at the ends) and returns a. Exact for quadratics in t whatever
    the spacing; a smoothed channel is S x with variance sum_j S_ij^2 sigma_j^2.
    from_contact: the number of samples since first contact at sample 0 (F ~ d^1.5 has
    unbounded derivatives there); row i then uses at most (from_contact + i)/4 samples
    either side (the relative bias of a local quadratic on a power law scales as
    (half-width / distance from its origin)^4). sparse: S as a scipy.sparse CSR matrix (it is
    banded; a dense one costs n^2 at high sample rates)."""
    t = np.asarray(t, float)
    n = len(t)
    w = min(window, n)
    if w < 3:
        return scipy.sparse.identity(n, format="csr") if sparse else np.eye(n)
    start = np.clip(np.arange(n) - w // 2, 0, n - w)
    idx = start[:, None] + np.arange(w)
    mask = np.ones((n, w))
    if from_contact is not None:
        half = np.minimum(w // 2, (from_contact + np.arange(n)) // 4)
        mask = (np.abs(idx - np.arange(n)[:, None]) <= half[:, None]).astype(float)
    scale = max(float(t[-1] - t[0]), 1e-300) / n
    tau = (t[idx] - t[:, None]) / scale
    X = np.stack([np.ones_like(tau), tau, tau ** 2], axis=-1) * mask[..., None]   # (n, w, 3)
    enough = mask.sum(axis=1) >= 3
    XtX = np.einsum("nwi,nwj->nij", X, X)
    XtX[~enough] = np.eye(3)
    row = np.linalg.solve(XtX, X.transpose(0, 2, 1))[:, 0, :]       # (n, w): e0' (X'X)^-1 X'
    if sparse:
        row[~enough] = (idx[~enough] == np.flatnonzero(~enough)[:, None]).astype(float)
        return scipy.sparse.csr_matrix((row.ravel(), (np.repeat(np.arange(n), w), idx.ravel())), shape=(n, n))
    S = np.zeros((n, n))
    np.put_along_axis(S, idx, row, axis=1)
    S[~enough] = np.eye(n)[~enough]
    return S


def _force_var(alpha_rad, F_v, F_n, theta_rad, noise):
    """Variances of F_v and F_n per sample at the given true levels: F_n = F_a cos a +
    L k tan(theta) sin a (Eqs. 1-2) carries F_a's and theta's noise (delta method)."""
    F_a = (F_n - spring_force(theta_rad) * math.sin(alpha_rad)) / math.cos(alpha_rad)
    v_Fn = (math.cos(alpha_rad) ** 2 * noise_variance(noise, "F_a_N", F_a)
            + (L_MM * K_N_PER_MM * math.sin(alpha_rad) / np.cos(theta_rad) ** 2) ** 2
            * noise_variance(noise, "theta_deg", np.degrees(theta_rad)) * (math.pi / 180) ** 2)
    return noise_variance(noise, "F_v_N", F_v), v_Fn


def _ratio(Fv, Fn, vFv, vFn):
    """mu = sum F_v / sum F_n over a set of samples (sums given) and its variance (delta
    method). A ratio of sums, not a mean of ratios: a sample with F_n near 0 (light load,
    noisy theta) adds little to the sums instead of an unbounded F_v / F_n."""
    with np.errstate(divide="ignore", invalid="ignore"):
        m = Fv / Fn
        v = (vFv + m ** 2 * vFn) / Fn ** 2
    bad = ~(np.asarray(Fn) > 0)
    return np.where(bad, np.nan, m), np.where(bad, np.inf, v)


def find_breakaway(t, F_v, F_n, vFv, vFn, min_slide: int = MIN_SLIDE_SAMPLES, k: int = 5):
    """The breakaway as the largest drop of mu: the sample b maximising the drop from mu
    over samples (b-k, b] to mu over (b, b+k] (each a ratio of sums, `_ratio`), in
    standard errors of the drop (noise-free data: the drop itself). A local statistic: the
    curved rise of the stick phase does not move it. None if no b leaves `min_slide`
    sliding samples."""
    n = len(F_v)
    if n - min_slide <= 1:
        return None
    c = [np.concatenate([[0], np.cumsum(x)]) for x in (F_v, F_n, vFv, vFn)]
    b = np.arange(1, n - min_slide)
    lo, hi = np.maximum(b - k + 1, 0), np.minimum(b + k + 1, n)
    before = _ratio(*[x[b + 1] - x[lo] for x in c])
    after = _ratio(*[x[hi] - x[b + 1] for x in c])
    drop, var = before[0] - after[0], before[1] + after[1]
    noisy = bool((var[np.isfinite(var)] > 0).any())
    with np.errstate(divide="ignore", invalid="ignore"):
        z = drop / np.sqrt(var) if noisy else drop
    z = np.where(np.isfinite(z), z, -np.inf)
    return int(b[np.argmax(z)]) if np.isfinite(z).any() else None


def _end_value(t, x, var, t0, deg: int = 2):
    """A channel's value and slope at time t0 from an (unweighted) local polynomial of degree
    `deg` over the samples given, and the value's variance sum_j c_j^2 var_j."""
    deg = min(deg, len(t) - 1)
    X = np.vander(t - t0, deg + 1, increasing=True)
    P = np.linalg.pinv(X)
    return float(P[0] @ x), float(P[1] @ x) if deg else 0.0, float(P[0] ** 2 @ var)


def classify_unbroken(alpha_rad, F_v, F_n, vFv, vFn, noisy: bool) -> tuple[str, str]:
    """A trial in which no breakaway shows, by the apparatus's mechanics: ('sticking' or
    'kinetic', the evidence). The ball's balance gives mu = tan(a) - F_s / (F_n cos a)
    (docs/model.md §5.2): a sticking ball with the spring pushing back (F_s >= 0) stays at or
    below the geometric ceiling tan(a) and approaches it as the contact takes the load from
    the spring; a sliding one stays at mu_d < mu_s < tan(a), the spring carrying a constant
    share of the load. So, mu (ratio of sums) over the second half of the samples in contact
    against the first half: rising by > DROP_REL and (noisy data) > SLIDE_SIGMAS standard errors
    is sticking; flat and within STICK_GAP of tan(a) is sticking at the ceiling; kinetic only
    when flat and below (1 - STICK_GAP) tan(a) by SLIDE_SIGMAS standard errors."""
    tan_a = math.tan(alpha_rad)
    n = len(F_v)
    if n < 6:
        return "sticking", f"{n} samples in contact: too few to show sliding"
    h = n // 2
    m1, v1 = _ratio(F_v[:h].sum(), F_n[:h].sum(), vFv[:h].sum(), vFn[:h].sum())
    m2, v2 = _ratio(F_v[h:].sum(), F_n[h:].sum(), vFv[h:].sum(), vFn[h:].sum())
    m1, m2, rise = float(m1), float(m2), float(m2 - m1)
    z = SLIDE_SIGMAS if noisy else 0.0
    if rise > DROP_REL * abs(m2) and rise > z * math.sqrt(v1 + v2):
        return "sticking", (f"mu rises {m1:.4g} -> {m2:.4g} over the descent, towards tan(alpha) = {tan_a:.4g}: "
                            f"the stick ratio approaching the geometric ceiling")
    if m2 + z * math.sqrt(v2) >= (1 - STICK_GAP) * tan_a:
        return "sticking", (f"mu level at {m2:.4g} = {m2 / tan_a:.1%} of tan(alpha) = {tan_a:.4g}: "
                            f"at the geometric ceiling, where a sticking ball's ratio goes")
    if -rise > DROP_REL * abs(m2) and -rise > z * math.sqrt(v1 + v2):
        return "kinetic", (f"mu falls {m1:.4g} -> {m2:.4g} over the descent, to {m2 / tan_a:.1%} of tan(alpha) = "
                           f"{tan_a:.4g}: a breakaway too noisy or gradual to locate")
    return "kinetic", (f"mu flat at {m2:.4g} = {m2 / tan_a:.1%} of tan(alpha) = {tan_a:.4g}, the spring "
                       f"carrying a constant share of the load: sliding from contact, breakaway not seen")


def _smooth_phase(t, x, noise, channel, smooth: bool, window: int, from_contact: int):
    """A channel over one phase: smoothed values, their variances and the noise gain
    sum_j S_ij^2 of each (`local_quadratic_matrix`)."""
    S = (local_quadratic_matrix(t, window, from_contact, sparse=True) if smooth
         else scipy.sparse.identity(len(t), format="csr"))
    xs = S @ x
    S2 = S.multiply(S).tocsr()
    return xs, S2 @ noise_variance(noise, channel, xs), np.asarray(S2.sum(axis=1)).ravel()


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
    vFv, vFn = _force_var(a, lev["F_v_N"], Fn_lev, th_lev, noise)
    F_v, F_n = samples["F_v_N"], r["F_n"]
    contact = np.flatnonzero(samples["y_mm"] > 0)
    c0 = int(contact[0]) if len(contact) else 0       # first sample past first contact
    mu_noisy = bool((vFv > 0).any() or (vFn > 0).any())
    b = find_breakaway(t[c0:], F_v[c0:], F_n[c0:], vFv[c0:], vFn[c0:])
    b = None if b is None else b + c0

    def stick_end(hi):
        """mu at the breakaway after stick sample hi-1: F_v and F_n each from a local
        quadratic in t over the MU_S_WINDOW stick samples before it (fewer after contact: a
        lower degree), their ratio extrapolated (from 3 samples on) to the middle of
        the sample interval in which the ball broke away (uniform there: variance
        slope^2 dt^2 / 12 added). Noise-free data: mu at sample hi-1."""
        if not mu_noisy:
            return float(r["mu"][hi - 1]), 0.0
        sl = slice(max(c0, hi - MU_S_WINDOW), hi)
        # the breakaway interval; fewer than 3 stick samples give no slope to extrapolate with
        dt = float(t[hi] - t[hi - 1]) if hi < n and hi - sl.start >= 3 else 0.0
        t0 = float(t[hi - 1]) + 0.5 * dt
        fv, dfv, v_fv = _end_value(t[sl], F_v[sl], vFv[sl], t0)
        fn, dfn, v_fn = _end_value(t[sl], F_n[sl], vFn[sl], t0)
        if not fn > 3 * math.sqrt(v_fn):
            return math.nan, math.inf        # the load there is lost in the noise
        m, v = _ratio(fv, fn, v_fv, v_fn)
        slope = (dfv - float(m) * dfn) / fn
        return float(m), float(v) + (slope * dt) ** 2 / 12

    def slide_mean(lo):
        """mu_d over samples [lo, n): a ratio of sums (unbiased to O(1/n), unlike a mean
        of ratios with noisy F_n) and its variance."""
        m, v = _ratio(F_v[lo:].sum(), F_n[lo:].sum(), vFv[lo:].sum(), vFn[lo:].sum())
        return float(m), float(v)

    observed = False
    if b is not None:
        mu_s, v_s = stick_end(b + 1)
        mu_d, v_d = slide_mean(b + 1)
        drop = mu_s - mu_d
        # a drop to a level at the geometric ceiling is no breakaway (a sliding ball stays at
        # mu_d < mu_s < tan(alpha)): noise or a spike left over; the trial is classified below
        ceiling = (1 - STICK_GAP) * math.tan(a) - (SLIDE_SIGMAS * math.sqrt(v_d) if mu_noisy else 0.0)
        observed = bool(drop > SLIDE_SIGMAS * math.sqrt(v_s + v_d) and drop > DROP_REL * abs(mu_s)
                        and mu_d < ceiling)
    rec = np.zeros((), TRIAL_DTYPE)
    rec["file"], rec["alpha_deg"], rec["specimen"] = meta["file"], meta["alpha_deg"], meta["specimen"]
    rec["mu_s"] = rec["mu_d"] = rec["mu_s_se"] = rec["mu_d_se"] = rec["y_break_mm"] = rec["mu_max"] = np.nan
    phases = [(0, n)]
    tan_a = math.tan(a)
    if observed:
        rec["slides"], rec["state"] = True, "breakaway"
        rec["evidence"] = (f"mu drops {mu_s:.4g} -> {mu_d:.4g} at y = {samples['y_mm'][b]:.4g} mm "
                           f"({drop / math.sqrt(v_s + v_d) if v_s + v_d > 0 else math.inf:.3g} standard errors)")
        rec["mu_s"], rec["mu_d"], rec["mu_s_se"], rec["mu_d_se"] = mu_s, mu_d, math.sqrt(v_s), math.sqrt(v_d)
        rec["mu_max"], rec["y_break_mm"], rec["n_slide"] = mu_s, samples["y_mm"][b], n - b - 1
        phases = [(0, b + 1), (b + 1, n)]
    else:
        rec["state"], rec["evidence"] = classify_unbroken(a, F_v[c0:], F_n[c0:], vFv[c0:], vFn[c0:], mu_noisy)
        if rec["state"] == "sticking":
            # never slid: mu_s >= mu at the end of the descent (one-sided 95 % bound); never above
            # the ceiling tan(alpha), which bounds it too
            m_end, v_end = _ratio(F_v[n - MU_S_WINDOW:].sum(), F_n[n - MU_S_WINDOW:].sum(),
                                  vFv[n - MU_S_WINDOW:].sum(), vFn[n - MU_S_WINDOW:].sum())
            rec["mu_max"] = min(float(m_end) - 1.645 * math.sqrt(float(v_end)), tan_a)
        else:
            # kinetic, breakaway not seen: the stick phase (if any) is too short, too lightly
            # loaded or too noisy to show; mu_d over the second half of the samples in contact
            # (a breakaway hidden early in the descent is left out), mu_s unobserved
            lo = c0 + (n - c0) // 2
            mu_d, v_d = slide_mean(lo)
            rec["slides"], rec["mu_d"], rec["mu_d_se"], rec["n_slide"] = True, mu_d, math.sqrt(v_d), n - lo
    win = samples["y_mm"] <= d_window_mm
    rec["max_d_n_mm"], rec["max_d_t_mm"] = r["d_n"].max(), r["d_t"].max()
    rec["max_d_n_win_mm"] = r["d_n"][win].max() if win.any() else np.nan
    rec["max_d_t_win_mm"] = r["d_t"][win].max() if win.any() else np.nan

    # smoothed channels per phase -> d_n, F_n by Eqs. 1-4 with their (co)variances
    pts = {k: [] for k in ("d", "F", "vdd", "vFF_th", "vdF", "gain", "Fs_sin")}
    ca, sa = math.cos(a), math.sin(a)
    for lo, hi in phases:
        tt = t[lo:hi]
        y, vy, _ = _smooth_phase(tt, samples["y_mm"][lo:hi], noise, "y_mm", noisy, window, lo)
        th, vth, _ = _smooth_phase(tt, samples["theta_deg"][lo:hi], noise, "theta_deg", noisy, window, lo)
        Fa, _, gain = _smooth_phase(tt, samples["F_a_N"][lo:hi], noise, "F_a_N", noisy, window, lo)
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
    with var(F_n) at the fitted force (`_metric`, two passes).

    Interval: a bootstrap that resamples whole trials (samples within a trial share their
    smoothing and are serially correlated; trials are independent). A resample's estimate
    minimises sum_g n_g Q_g(K), n_g its multinomial counts; the Q_g are tabulated on a grid
    of K around the estimate (wide enough for every resample), so a resample costs a
    weighted sum and a parabolic refinement of its minimum. With G trials (18 here) the
    bootstrap variance is low by (G-1)/G and its percentiles are normal-like rather than
    t-like, which undercovers; the 95 % interval `ci` is therefore K +- t(0.975, G-1) *
    sqrt(G/(G-1)) * the bootstrap standard deviation. Also returned: the percentile
    interval and the trial-clustered sandwich interval of the same estimate."""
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
    se_boot = math.sqrt(G / (G - 1)) * float(boot.std(ddof=1)) if G > 1 and n_boot > 1 else math.nan
    return {"K_v": K, "n_samples": int(len(e)), "n_trials": G, "rms_N": float(np.sqrt(np.mean(e ** 2))),
            "rms_rel": float(np.sqrt(np.mean(e ** 2) / np.mean(p["F"] ** 2))),
            "ci": (K - t * se_boot, K + t * se_boot), "boot_se": se_boot,
            "ci_percentile": tuple(float(x) for x in np.percentile(boot, [2.5, 97.5])),
            "ci_sandwich": (K - t * se, K + t * se), "n_boot": n_boot}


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
TARE_MIN_SAMPLES = 10   # approach samples (y < 0) needed to measure the force offsets
SPIKE_SIGMAS = 8.0      # a sample this many noise deviations off its neighbours' line is a spike
SPIKE_STEPS = 4.0       # ... and this many times the channel's steps beside it
PREP_DTYPE = np.dtype([("tare_F_a_N", float), ("tare_F_v_N", float), ("tare_drift", bool), ("n_spikes", int)])


def tare(samples: np.ndarray) -> tuple[np.ndarray, tuple]:
    """The force channels' offsets from the approach before first contact (y < 0: no load,
    so F_a and F_v read their offsets), subtracted, and those samples dropped. The offset is
    a line a + b t fitted to the approach, extrapolated over the trial when its slope b is
    significant (> 3 standard errors: a drift), else its mean. Without TARE_MIN_SAMPLES
    approach samples the forces are used as recorded (offsets nan). Returns the samples in
    contact and (offset of F_a at first contact, of F_v, whether a drift was removed)."""
    k = int(np.argmax(samples["y_mm"] >= 0)) if (samples["y_mm"] >= 0).any() else 0   # leading y < 0
    if k < TARE_MIN_SAMPLES:
        return samples, (math.nan, math.nan, False)
    pre = np.arange(len(samples)) < k
    out = samples[~pre].copy()
    tp = samples["t_s"][pre]
    X = np.column_stack([np.ones(len(tp)), tp - tp[-1]])
    offsets, drift = [], False
    for c in ("F_a_N", "F_v_N"):
        coef, res, *_ = np.linalg.lstsq(X, samples[c][pre], rcond=None)
        dof = len(tp) - 2
        s2 = float(res[0]) / dof if len(res) and dof > 0 else 0.0
        se_b = math.sqrt(s2 * np.linalg.inv(X.T @ X)[1, 1])
        if abs(coef[1]) > 3 * se_b:
            out[c] -= coef[0] + coef[1] * (out["t_s"] - tp[-1])
            drift = True
        else:
            coef[0] = float(samples[c][pre].mean())
            out[c] -= coef[0]
        offsets.append(float(coef[0]))
    return out, (*offsets, drift)


def despike(samples: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, int]:
    """Rows with an isolated spike on a force channel dropped: a sample more than
    SPIKE_SIGMAS noise deviations (the estimated model, `noise_variance`) off the line
    through its two neighbours, which lie close together (less than half the excursion
    apart: a breakaway's drop is a step), and off it by more than SPIKE_STEPS times the
    channel's steps on either side (x_{i-1} - x_{i-2}, x_{i+2} - x_{i+1}: the peak of F_v
    at a breakaway soon after contact, where the load rises steeply, is no spike). Channels
    without noise are left alone. Returns the kept samples and how many were dropped."""
    n = len(samples)
    keep = np.ones(n, bool)
    if n < 5:
        return samples, 0
    t = samples["t_s"]
    w = (t[3:-1] - t[2:-2]) / np.maximum(t[3:-1] - t[1:-3], 1e-300)
    for c in ("F_a_N", "F_v_N"):
        x = samples[c]
        line = w * x[1:-3] + (1 - w) * x[3:-1]
        r = np.abs(x[2:-2] - line)
        var = noise_variance(noise, c, line) * (1 + w ** 2 + (1 - w) ** 2)
        steps = np.maximum(np.abs(x[1:-3] - x[:-4]), np.abs(x[4:] - x[3:-1]))
        spike = ((var > 0) & (r > SPIKE_SIGMAS * np.sqrt(var)) & (np.abs(x[3:-1] - x[1:-3]) < 0.5 * r)
                 & (r > SPIKE_STEPS * steps))
        keep[2:-2] &= ~spike
    return samples[keep], int(n - keep.sum())


def prepare_trials(trials, noise: np.ndarray | None = None):
    """Trials ready to reduce: tared (`tare`), and with noise given despiked (`despike`).
    Returns the trials and a PREP_DTYPE record per trial."""
    out, prep = [], np.zeros(len(trials), PREP_DTYPE)
    for i, (m, s) in enumerate(trials):
        s, (oa, ov, dr) = tare(s)
        k = 0
        if noise is not None:
            s, k = despike(s, noise)
        out.append((m, s))
        prep[i] = (oa, ov, dr, k)
    return out, prep


def identify(folder, d_window_mm: float = D_WINDOW_MM, method: str = "eiv") -> dict:
    """Reduce a trial folder (`identify_trials`)."""
    return {**identify_trials(read_trials(folder), d_window_mm, method), "folder": str(folder)}


def _line_eiv(rows, key: str, what: str, which: str) -> dict:
    """`fit_line_wls` of rows[key] on alpha, or, when the rows cannot give a line, every
    number nan, identified False and the reason in "error"."""
    try:
        return {**fit_line_wls(rows["alpha_deg"], rows[key], rows[f"{key}_se"] ** 2, what), "identified": True}
    except TrialDataError as e:
        nan2 = (math.nan, math.nan)
        return {"a": math.nan, "b_per_deg": math.nan, "ci_a": nan2, "ci_b": nan2, "n": len(rows),
                "rms": math.nan, "tau2": math.nan, "identified": False, "error": f"{e} with {which}"}


def identify_trials(trials, d_window_mm: float = D_WINDOW_MM, method: str = "eiv", n_boot: int = N_BOOT) -> dict:
    """Reduce trials [(meta, samples), ...]: per-trial table (TRIAL_DTYPE array), K_v fit and
    the mu_s, mu_d lines (sliding trials only).

    method "eiv" (default): the errors-in-variables reduction (noise per channel from the
    data, `estimate_noise`; breakaway as the change point of mu, `reduce_trial_eiv`; K_v by
    `fit_K_v_eiv`, lines by `fit_line_wls`). method "ls": the earlier reduction, kept for
    comparison: mu_s the maximum of mu, K_v by least squares (`fit_K_v`), lines by `fit_line`."""
    if method not in METHODS:
        raise ValueError(f"method {method!r}: one of {', '.join(METHODS)}")
    raw = trials
    trials, prep = prepare_trials(trials)
    if method == "eiv":
        noise = estimate_noise(trials)
        trials, prep = prepare_trials(raw, noise)
        out = [reduce_trial_eiv(m, s, noise, d_window_mm=d_window_mm) for m, s in trials]
        table = np.array([r for r, _ in out], TRIAL_DTYPE)
        k_v = fit_K_v_eiv([p for _, p in out], noise, n_boot)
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
    for c in PREP_DTYPE.names:
        table[c] = prep[c]
    sl = table[table["slides"]]
    never = table[~table["slides"]]
    hint = (f"; {len(never)} trial(s) never slide (alpha = "
            f"{sorted(set(never['alpha_deg'].tolist()))})" if len(never) else "")
    if method == "ls":
        try:
            line_s = fit_line(sl["alpha_deg"], sl["mu_s"], "mu_s (Eq. 15)")
            line_d = fit_line(sl["alpha_deg"], sl["mu_d"], "mu_d (Eq. 16)")
        except TrialDataError as e:
            raise TrialDataError(f"{e}{hint}") from None
    else:   # a line the data cannot give is reported as not identified; K_v stands without it
        line_d = _line_eiv(sl, "mu_d", "mu_d (Eq. 16)", f"sliding trials{hint}")
        obs = sl[np.isfinite(sl["mu_s"])]
        line_s = _line_eiv(obs, "mu_s", "mu_s (Eq. 15)",
                           f"trials with the breakaway observed; {len(sl) - len(obs)} sliding trial(s) break away "
                           f"too early or too lightly loaded to measure mu_s{hint}")
    return {"trials": trials, "table": table, "K_v": k_v, "mu_s": line_s, "mu_d": line_d,
            "noise": noise, "method": method, "d_window_mm": d_window_mm}


def fmu_values(result: dict) -> dict:
    """The fitted parameters by FMI name, SI (docs/model.md §7): K_v in N/m^1.5, slopes per rad."""
    deg = 180 / math.pi
    values = {"vessel.K_v": result["K_v"]["K_v"] * N_PER_MM15,
              "vessel.mu_s0": result["mu_s"]["a"], "vessel.mu_d0": result["mu_d"]["a"],
              "vessel.mu_s_slope": result["mu_s"]["b_per_deg"] * deg,
              "vessel.mu_d_slope": result["mu_d"]["b_per_deg"] * deg}
    return {k: v for k, v in values.items() if math.isfinite(v)}   # mu_s may be unidentified


FMU_UNITS = {"vessel.K_v": "N/m1.5", "vessel.mu_s0": "1", "vessel.mu_d0": "1",
             "vessel.mu_s_slope": "1/rad", "vessel.mu_d_slope": "1/rad"}


def _json_null(x):
    """x with every non-finite float as None: JSON has no NaN, and a quantity the data cannot
    identify has no number."""
    if isinstance(x, dict):
        return {k: _json_null(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_null(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def write_outputs(result: dict, out, E_MPa: float, R_c_mm: float) -> dict:
    """per_trial.csv, fit.json, identified.ssv in `out`; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = result["table"]
    paths = {"table": out / "per_trial.csv", "fit": out / "fit.json", "ssv": out / "identified.ssv"}
    with open(paths["table"], "w", newline="") as f:   # csv quotes the evidence's commas
        w = csv.writer(f)
        w.writerow(TRIAL_DTYPE.names)
        w.writerows([[r[c].item() for c in TRIAL_DTYPE.names] for r in t])
    values = fmu_values(result)
    fit = {k: result[k] for k in ("folder", "method", "K_v", "mu_s", "mu_d", "d_window_mm")}
    fit["not_identified"] = {k: result[k]["error"] for k in ("mu_s", "mu_d") if not result[k].get("identified", True)}
    if result["noise"] is not None:
        fit["noise"] = [{"channel": str(r["channel"]), "sigma_abs": float(r["sigma_abs"]), "rel": float(r["rel"])}
                        for r in result["noise"]]
    fit["units"] = {"K_v": "N/mm^1.5", "rms_N": "N", "a": "1", "b_per_deg": "1/deg",
                    "d_window_mm": "mm", "sigma_abs": "channel unit (mm, deg, N)"}
    fit["hertz"] = {"E_MPa": E_MPa, "R_c_mm": R_c_mm, "K_v": hertz_K_v(E_MPa, R_c_mm)}
    fit["never_slides"] = t["file"][~t["slides"]].tolist()
    fit["classification"] = {str(r["file"]): {"state": str(r["state"]), "evidence": str(r["evidence"])} for r in t}
    fit["fmu"] = {k: {"value": v, "unit": FMU_UNITS[k]} for k, v in values.items()}
    paths["fit"].write_text(json.dumps(_json_null(fit), indent=2, allow_nan=False) + "\n")
    write_ssv(paths["ssv"], "identified", values, FMU_UNITS)
    return paths
