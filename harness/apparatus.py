"""Virtual friction apparatus (paper 2.1.1, Figs. 1 and 4): trial folders from known
K_v, mu_s, mu_d, in the format `identify` reads (docs/model.md §5.2).

Mechanics (paper units mm, N, s; quasi-static: at 1 mm/s the ball's inertia is negligible).
x horizontal, positive in the specimen's downhill direction; z up. The specimen is a plane
inclined at alpha: downhill tangent t = (cos a, -sin a), outward normal n = (sin a, cos a).
The tester drives the shaft's pivot down by y(t) = speed * t (1 mm at 1 mm/s). The shaft,
length L = 47 mm, turns by theta about the pivot; the ball (1 mm diameter) at its end sits at
pivot + L (sin theta, -cos theta). At first contact y = 0, theta = 0. The ball's displacement
from there is D = (L sin theta, -y + L (1 - cos theta)); its normal (into the specimen) and
tangential parts d_n = -D.n, d_t = D.t are Eqs. 4-5 (the paper's v in Eq. 5 is y).

Specimen on ball: F_n n - F_v t, F_v being the shear load on the specimen (+ downhill).
  normal:     F_n = K_v d_n^1.5 (Eq. 6), no contact for d_n <= 0;
  tangential: the specimen surface is elastic with stiffness k_t = c_t K_v sqrt(d_n) and
              slips by s: F_v = k_t (d_t - s). Mindlin's no-slip stiffness 8 G* a with
              a = sqrt(R d_n), nu = 0.5 and Eq. 11's K_v is exactly K_v sqrt(d_n) (c_t = 1);
              c_t < 1 is a specimen more compliant than a half-space (the aorta sheet is
              clamped at its sides only, 2.1.1). Default c_t = 0.01, see below.
  friction:   sticks (s fixed) while |F_v| <= mu_lim F_n, with mu_lim = mu_s for a ball that
              was sticking and mu_d for one that was sliding (static/kinetic); sliding:
              F_v = +-mu_d F_n, s follows. mu_s, mu_d may be lines a + b alpha_deg.
Shaft on ball: the spring pushes back horizontally with F_s = L k tan theta (Eq. 2,
k = 0.034 N/mm), the tester vertically with F_a. Balance of the ball:
  horizontal: F_n sin a - F_v cos a = F_s     (solved for theta at each y)
  vertical:   F_a = F_n cos a + F_v sin a
Projected on n this is Eq. 1 (F_n = F_a cos a + F_s sin a) and on t it is
F_v = F_a sin a - F_s cos a, so mu = F_v / F_n = tan a - F_s / (F_n cos a): the reduction's
Eqs. 1-5 hold exactly for these trials. The horizontal balance has one root in
[-alpha, theta_0] (theta_0: the ball leaves the specimen), found by Brent's method.

What this gives. While sticking, at small load the spring (k) is stiffer than the contact
(K_v sqrt(d_n)): the shaft stays vertical, d_t/d_n = tan a and mu = c_t tan a; at large load
the contact dominates, F_s << F_n and mu -> tan a. Hence: tan a < mu_s never slides (mu_s is
then unobservable, only bounded below); c_t tan a >= mu_s slides at first contact; in between
the ball breaks away where the rising stick ratio meets mu_s. With the Mindlin c_t = 1 the
stick ratio is tan a from the first touch, so a ball that can slide does so at vanishing load
and mu_s never shows (docs/model.md §5.2). The crossover load scales as
d_n ~ (k / (K_v (sin^2 a + c_t cos^2 a)))^2 (~1 nm for K_v = 32 N/mm^1.5, c_t = 1); with
c_t = 0.01 and Table 2's lines breakaway comes after a descent of ~280 um at 8 deg, ~15 um
at 12 deg, ~4 um at 15 deg and below 1 um at 20-25 deg
(the sin^2 a term). A smaller c_t delays the steep alphas but then the small ones no longer
break away within the descent: no c_t makes it tens of um at every alpha. Sliding needs
F_s = F_n cos a (tan a - mu_d), which the soft spring (L k = 1.6 N) only gives with the shaft
swung by degrees: d_t of mm, d_n of tens of um.

Recording: samples at `rate` Hz from y = 0 plus the breakaway instant(s) (as a peak-hold
would), so noise-free data carries mu_s exactly. Optional noise, Gaussian, independent per
sample: relative (std = noise * reading) on F_a and F_v, and on y and theta unless absolute
sensor noise is given for them (std in mm and deg: a displacement sensor and an encoder).

CLI: python -m harness apparatus --kv 32 --mu-s 0.144,-0.0047 --mu-d 0.094,-0.0034 --out DIR
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from .identify import K_N_PER_MM, L_MM, displacements
from .trials import SAMPLE_DTYPE, write_trials

PAPER_ALPHAS = (5.0, 8.0, 12.0, 15.0, 20.0, 25.0)
KT_RATIO = 0.01


def parse_mu(text: str) -> tuple[float, float]:
    """'0.08' -> (0.08, 0); '0.144,-0.0047' -> (0.144, -0.0047): mu = a + b * alpha_deg."""
    parts = [p for p in text.split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"friction coefficient {text!r}: give a number or 'a,b' for a + b*alpha_deg") from None
    if len(vals) not in (1, 2) or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"friction coefficient {text!r}: give a number or 'a,b' for a + b*alpha_deg")
    return (vals[0], vals[1] if len(vals) == 2 else 0.0)


def mu_at(line: tuple[float, float], alpha_deg: float) -> float:
    return line[0] + line[1] * alpha_deg


def _contact(y, a, K_v, kt, s, th):
    """(F_n, F_v, d_n, d_t) of a sticking ball with slip s at descent y, shaft angle th."""
    d_n, d_t = displacements(a, y, th)
    d_n = max(float(d_n), 0.0)
    r = math.sqrt(d_n)
    return K_v * d_n * r, kt * K_v * r * (d_t - s), d_n, float(d_t)


def _theta(y, a, K_v, kt, s, slide_mu=None):
    """Shaft angle (rad) balancing the ball horizontally at descent y (mm). Sticking with
    slip s if slide_mu is None, else sliding with F_v = slide_mu * F_n (signed)."""
    ca, sa = math.cos(a), math.sin(a)
    LK = L_MM * K_N_PER_MM

    def g(th):
        F_n, F_v, _, _ = _contact(y, a, K_v, kt, s, th)
        if slide_mu is not None:
            F_v = slide_mu * F_n
        return LK * math.tan(th) - F_n * sa + F_v * ca

    # theta_0: d_n = 0 (g > 0 there); at -alpha d_n is largest and g < 0. The acos form
    # rounds to 0 for y/L near eps; y / (L tan a) is below-contact too (Eq. 4's curvature)
    th0 = max(math.acos(max(-1.0, ca - y * ca / L_MM)) - a, y / (L_MM * math.tan(a)))
    # theta scales with y/L: an absolute tolerance on that scale keeps tiny loads accurate
    return brentq(g, -a, th0, xtol=1e-15 * y / L_MM, rtol=1e-15, maxiter=200)


def simulate_trial(alpha_deg: float, K_v: float, mu_s: float, mu_d: float, kt_ratio: float = KT_RATIO,
                   y=None, depth: float = 1.0, speed: float = 1.0, rate: float = 1000.0) -> np.ndarray:
    """One noise-free trial: SAMPLE_DTYPE array (t_s, y_mm, theta_deg, F_a_N, F_v_N).

    K_v in N/mm^1.5, mu_s >= mu_d >= 0 at this alpha, kt_ratio = c_t. `y` (mm, increasing,
    from 0) overrides the grid of `rate` Hz over `depth` mm at `speed` mm/s."""
    a = math.radians(alpha_deg)
    if y is None:
        y = np.linspace(0.0, depth, int(round(depth / speed * rate)) + 1)
    y = np.asarray(y, float)
    rows = []
    s, sliding, y_prev = 0.0, False, 0.0

    def record(yy, th, F_n, F_v):
        F_a = F_n * math.cos(a) + F_v * math.sin(a)
        rows.append((yy / speed, yy, math.degrees(th), F_a, F_v))

    for yy in y:
        if yy <= 0:
            record(yy, 0.0, 0.0, 0.0)
            continue
        th = _theta(yy, a, K_v, kt_ratio, s)
        F_n, F_v, d_n, d_t = _contact(yy, a, K_v, kt_ratio, s, th)
        if abs(F_v) > (mu_d if sliding else mu_s) * F_n:
            if not sliding:  # breakaway inside (y_prev, yy]: record its instant at mu_s
                def excess(yb):
                    Fn, Fv, _, _ = _contact(yb, a, K_v, kt_ratio, s, _theta(yb, a, K_v, kt_ratio, s))
                    return abs(Fv) - mu_s * Fn
                lo = y_prev if y_prev > 0 else yy * 1e-9
                if excess(lo) < 0:
                    yb = brentq(excess, lo, yy, xtol=1e-15, rtol=1e-15)
                    thb = _theta(yb, a, K_v, kt_ratio, s)
                    record(yb, thb, *_contact(yb, a, K_v, kt_ratio, s, thb)[:2])
            sliding = True
            mu_signed = math.copysign(mu_d, F_v)
            th = _theta(yy, a, K_v, kt_ratio, s, mu_signed)
            d_n, d_t = displacements(a, yy, th)
            F_n = K_v * d_n ** 1.5
            F_v = mu_signed * F_n
            s = d_t - F_v / (kt_ratio * K_v * math.sqrt(d_n))
        else:
            sliding = False
        record(yy, th, F_n, F_v)
        y_prev = yy
    return np.array(rows, SAMPLE_DTYPE)


def add_noise(samples: np.ndarray, noise: float, rng: np.random.Generator,
              noise_y_mm: float | None = None, noise_theta_deg: float | None = None) -> np.ndarray:
    """Gaussian measurement error, independent per sample (t is the clock): relative
    (std = noise * reading) on F_a and F_v, and on y and theta unless their absolute sensor
    noise is given (std noise_y_mm in mm, noise_theta_deg in deg; 0 = exact)."""
    out = samples.copy()
    n = len(samples)
    for c, absolute in (("y_mm", noise_y_mm), ("theta_deg", noise_theta_deg), ("F_a_N", None), ("F_v_N", None)):
        if absolute is None:
            out[c] = samples[c] * (1 + noise * rng.standard_normal(n))
        else:
            out[c] = samples[c] + absolute * rng.standard_normal(n)
    return out


def _check_noise(noise, noise_y_mm, noise_theta_deg) -> None:
    for name, v in (("noise", noise), ("noise_y_mm", noise_y_mm), ("noise_theta_deg", noise_theta_deg)):
        if v is not None and not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"{name} = {v!r}: must be >= 0")


def simulate_set(K_v: float, mu_s, mu_d, alphas=PAPER_ALPHAS, kt_ratio: float = KT_RATIO,
                 depth: float = 1.0, speed: float = 1.0, rate: float = 1000.0) -> dict:
    """Noise-free trials {alpha_deg: samples} for mu lines mu_s, mu_d ((a, b) each)."""
    return {al: simulate_trial(al, K_v, mu_at(mu_s, al), mu_at(mu_d, al), kt_ratio, depth=depth,
                               speed=speed, rate=rate) for al in alphas}


def noisy_set(clean: dict, specimens: int, rng: np.random.Generator, noise: float = 0.0,
              noise_y_mm: float | None = None, noise_theta_deg: float | None = None) -> list:
    """`specimens` measurements of each clean trial, noise as `add_noise` (the specimens of
    one alpha differ by their noise only): [(meta, samples), ...]."""
    noisy = noise or noise_y_mm or noise_theta_deg
    return [({"file": f"a{al:g}_s{sp}.csv", "alpha_deg": al, "specimen": str(sp)},
             add_noise(c, noise, rng, noise_y_mm, noise_theta_deg) if noisy else c)
            for al, c in clean.items() for sp in range(1, specimens + 1)]


def generate(out, K_v: float, mu_s, mu_d, alphas=PAPER_ALPHAS, specimens: int = 3, noise: float = 0.0,
             seed: int = 0, kt_ratio: float = KT_RATIO, depth: float = 1.0, speed: float = 1.0,
             rate: float = 1000.0, command: str | None = None, noise_y_mm: float | None = None,
             noise_theta_deg: float | None = None) -> list:
    """Write a trial folder: `specimens` trials per alpha, plus apparatus.json (the truth)
    and README.md (labelled SYNTHETIC, with the command and seed). mu_s, mu_d: (a, b) lines;
    noise as `add_noise`. Returns [(meta, samples), ...]."""
    if not (K_v > 0 and math.isfinite(K_v)):
        raise ValueError(f"K_v = {K_v!r}: must be a positive number (N/mm^1.5)")
    for name, v in (("kt_ratio", kt_ratio), ("depth", depth), ("speed", speed), ("rate", rate)):
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"{name} = {v!r}: must be > 0")
    _check_noise(noise, noise_y_mm, noise_theta_deg)
    if specimens < 1:
        raise ValueError(f"specimens = {specimens!r}: must be >= 1")
    for al in alphas:
        ms, md = mu_at(mu_s, al), mu_at(mu_d, al)
        if not 0 < al < 90:
            raise ValueError(f"alpha = {al!r} deg: must be in (0, 90)")
        if not 0 <= md <= ms:
            raise ValueError(f"at alpha = {al:g} deg mu_s = {ms:.4g}, mu_d = {md:.4g}: "
                             f"need 0 <= mu_d <= mu_s")
    clean = simulate_set(K_v, mu_s, mu_d, alphas, kt_ratio, depth, speed, rate)
    trials = noisy_set(clean, specimens, np.random.default_rng(seed), noise, noise_y_mm, noise_theta_deg)
    write_trials(out, trials)
    truth = {"K_v_N_per_mm1.5": K_v, "mu_s_line": list(mu_s), "mu_d_line": list(mu_d),
             "mu_line_form": "a + b*alpha_deg", "alphas_deg": list(alphas), "specimens": specimens,
             "noise_rel": noise, "noise_y_mm": noise_y_mm, "noise_theta_deg": noise_theta_deg,
             "seed": seed, "kt_ratio": kt_ratio, "depth_mm": depth,
             "speed_mm_per_s": speed, "rate_Hz": rate, "L_mm": L_MM, "k_N_per_mm": K_N_PER_MM,
             "command": command}
    out = Path(out)
    (out / "apparatus.json").write_text(json.dumps(truth, indent=2) + "\n")
    (out / "README.md").write_text(
        "# SYNTHETIC friction-apparatus trials\n\n"
        "Generated by the virtual apparatus (`harness/apparatus.py`), not measured.\n\n"
        f"- K_v = {K_v:g} N/mm^1.5; mu_s = {mu_s[0]:g} + ({mu_s[1]:g})*alpha_deg; "
        f"mu_d = {mu_d[0]:g} + ({mu_d[1]:g})*alpha_deg\n"
        f"- alphas {', '.join(f'{x:g}' for x in alphas)} deg, {specimens} specimen(s) each; "
        f"tangential compliance c_t = {kt_ratio:g}; {noise_text(noise, noise_y_mm, noise_theta_deg)}; seed {seed}\n"
        f"- descent {depth:g} mm at {speed:g} mm/s, sampled at {rate:g} Hz plus the breakaway instant\n\n"
        + (f"Command:\n\n    {command}\n\n" if command else "")
        + "Files: `trials.csv` (file,alpha_deg,specimen), one CSV per trial "
          "(t_s,y_mm,theta_deg,F_a_N,F_v_N), `apparatus.json` (the parameters given).\n")
    return trials


def noise_text(noise, noise_y_mm=None, noise_theta_deg=None) -> str:
    """E.g. 'relative noise 0.03 on F_a, F_v; absolute y 0.02 mm, theta 0.2 deg'."""
    rel = ["F_a", "F_v"] + [c for c, v in (("y", noise_y_mm), ("theta", noise_theta_deg)) if v is None]
    text = f"relative noise {noise:g} on {', '.join(rel)}"
    ab = [f"{c} {v:g} {u}" for c, v, u in (("y", noise_y_mm, "mm"), ("theta", noise_theta_deg, "deg"))
          if v is not None]
    return text + ("; absolute " + ", ".join(ab) if ab else "")
