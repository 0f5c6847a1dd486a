"""A second friction-apparatus simulator, written independently of the virtual apparatus
(`harness/apparatus.py`, on which the reduction was developed): trials for testing the
reduction on data it was not written against (tests/test_identify_independent.py and the
`identify-coverage` study).

Independence: written from the paper's §2.1 and Eqs. 1-6 alone; it imports neither
harness.apparatus nor harness.identify (its own geometry, solver, friction law, sampling and
sensor models), and it varies what a real rig varies: the tangential compliance of the
contact, where the breakaway comes, trials with tan(alpha) < mu_s, additive and
multiplicative noise, force offsets and drift, spikes, dropped samples, the sample rate.

Mechanics (paper units mm, N, s; quasi-static). The tester lowers the shaft's pivot by y; the
shaft (L = 47 mm) turns by theta, the spring pushes back with F_s = L k tan(theta) (Eq. 2,
k = 0.034 N/mm). The ball's normal and tangential displacement from the first-contact point
are Eqs. 4-5, d_n = y cos(a) - L (cos(a) - cos(a + theta)), d_t = y sin(a) + L (sin(a + theta)
- sin(a)). The specimen pushes with F_n = K_v d_n^1.5 (Eq. 6) and takes the shear F_v
(downhill positive). The ball is in equilibrium under F_n, F_v, the tester's vertical F_a
and the spring's horizontal F_s:
    horizontal  L k tan(theta) = F_n sin(a) - F_v cos(a)      (solved for theta)
    vertical    F_a = F_n cos(a) + F_v sin(a)                 (so Eq. 1 holds exactly)
Tangential law of a sticking ball, u = d_t - s its elastic tangential displacement (s the
slip so far):
    "mindlin"  F_v = c K_v sqrt(d_n) u     (c = 1: Mindlin's no-slip stiffness at nu = 0.5)
    "linear"   F_v = k_t u                 (a tissue sheet in shear, k_t in N/mm)
    "none"     u = 0: the ball cannot move along the specimen while it sticks (rigid)
Coulomb friction with a static and a kinetic coefficient: a sticking ball breaks away when
|F_v| would exceed mu_s F_n; a sliding one keeps sliding while its sticking trial force would
exceed mu_d F_n, else it sticks again. The path from first contact is followed on a
geometric sub-grid below the first sample, so a slip at vanishing load is not missed.

What follows (checked by the tests). With "mindlin" and c <= 1 a sticking ball's ratio
F_v / F_n stays below tan(a) (the shaft leans downhill, the spring pushes back) and rises
towards it as the contact takes over from the spring: at tan(a) < mu_s it never slides; else
it breaks away where the ratio meets mu_s, which `breakaway` places at a chosen fraction of
the descent by solving for c (`breakaway_stiffness`). "linear" and "none" (infinitely stiff)
keep their tangential stiffness at zero normal load, so the ball slips at first touch, and then slides to the end at every alpha,
also at tan(a) < mu_s (checked for k_t of 0.5-5 N/mm: its sticking trial force keeps
exceeding mu_d F_n); `classify` reports what each trial did.

Sensors (`Sensors`): per sample, t on a uniform clock at `rate`; Gaussian noise, relative
(std = rel * reading) and absolute per channel; force offsets (each trial its own) with a
linear drift in time; isolated spikes on the force channels; dropped samples (rows
missing); `pre_contact` samples of approach (y < 0, no load) before first contact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import brentq

SHAFT_L_MM = 47.0
SPRING_K_N_PER_MM = 0.034
COLUMNS = ("t_s", "y_mm", "theta_deg", "F_a_N", "F_v_N")
ROW = np.dtype([(c, float) for c in COLUMNS])
TABLE2_E = {"K_v": 32.0, "mu_s": (0.144, -0.0047), "mu_d": (0.094, -0.0034),
            "alphas": (5.0, 8.0, 12.0, 15.0, 20.0, 25.0)}
COMPLIANCES = ("mindlin", "linear", "none")


@dataclass(frozen=True)
class Rig:
    """The apparatus and specimen. `stiffness`: c (mindlin) or k_t in N/mm (linear), a range
    (lo, hi) drawn per trial; `breakaway`: a range (lo, hi) of descent fractions, drawn per
    trial, at which a mindlin ball that can slide breaks away (c solved for it; `stiffness`
    then only serves the alphas that cannot slide)."""
    K_v: float = TABLE2_E["K_v"]
    mu_s: tuple = TABLE2_E["mu_s"]
    mu_d: tuple = TABLE2_E["mu_d"]
    alphas: tuple = TABLE2_E["alphas"]
    specimens: int = 3
    compliance: str = "mindlin"
    stiffness: tuple = (0.3, 1.0)
    breakaway: tuple | None = (0.01, 0.5)
    depth: float = 1.0        # mm
    speed: float = 1.0        # mm/s
    rate: float = 250.0       # Hz


@dataclass(frozen=True)
class Sensors:
    """Measurement model (see the module docstring). Absolute stds in mm, deg, N."""
    rel_force: float = 0.01
    rel_y: float = 0.0
    rel_theta: float = 0.0
    abs_force: float = 0.0
    abs_y: float = 0.0
    abs_theta: float = 0.0
    offset: float = 0.0       # N: each trial's offset on F_a and F_v is drawn from +-offset
    drift: float = 0.0        # N/s: linear drift of both force channels, sign drawn per trial
    spikes: float = 0.0       # fraction of samples with a spike on F_a or F_v
    spike_size: float = 0.3   # relative size of a spike
    dropped: float = 0.0      # fraction of samples missing
    pre_contact: int = 0      # unloaded approach samples before first contact


@dataclass
class Trial:
    """One simulated trial: meta (file, alpha_deg, specimen), the recorded samples and what
    the simulation knows: the state per recorded contact sample and the summary."""
    meta: dict
    samples: np.ndarray
    truth: dict = field(default_factory=dict)


def _line(coef, alpha):
    return coef[0] + coef[1] * alpha


def _geometry(a, y, th):
    """Eqs. 4-5: (d_n, d_t) in mm."""
    L = SHAFT_L_MM
    return (y * math.cos(a) - L * (math.cos(a) - math.cos(a + th)),
            y * math.sin(a) + L * (math.sin(a + th) - math.sin(a)))


class _Ball:
    """Quasi-static state of one trial: slip s (mm) and whether the ball slides."""

    def __init__(self, a, K_v, law, stiff, mu_s, mu_d):
        self.a, self.K_v, self.law, self.stiff = a, K_v, law, stiff
        self.mu_s, self.mu_d = mu_s, mu_d
        self.s, self.sliding = 0.0, False

    def _F_n(self, d_n):
        return self.K_v * max(d_n, 0.0) ** 1.5

    def _k_t(self, d_n):
        return self.stiff * self.K_v * math.sqrt(max(d_n, 0.0)) if self.law == "mindlin" else self.stiff

    def _solve(self, y, shear):
        """theta balancing the ball horizontally, shear(theta, d_n, d_t) -> F_v."""
        a = self.a
        lk = SHAFT_L_MM * SPRING_K_N_PER_MM
        # d_n = 0 at top (no load beyond it); the small-y form where acos rounds to 0
        top = 1.001 * max(math.acos(max(-1.0, math.cos(a) * (1 - y / SHAFT_L_MM))) - a,
                          y / (SHAFT_L_MM * math.tan(a)))

        def h(th):
            d_n, d_t = _geometry(a, y, th)
            F_v = shear(th, d_n, d_t) if d_n > 0 else 0.0
            return lk * math.tan(th) - self._F_n(d_n) * math.sin(a) + F_v * math.cos(a)

        return brentq(h, -a, top, xtol=1e-15 * y / SHAFT_L_MM, rtol=1e-15, maxiter=300)

    def _stick(self, y):
        """(theta, F_n, F_v) if the ball sticks at its slip s."""
        a = self.a
        if self.law == "none":      # d_t = s fixes theta (Eq. 5); F_v from the balance
            th = math.asin(math.sin(a) + (self.s - y * math.sin(a)) / SHAFT_L_MM) - a
            F_n = self._F_n(_geometry(a, y, th)[0])
            F_v = (F_n * math.sin(a) - SHAFT_L_MM * SPRING_K_N_PER_MM * math.tan(th)) / math.cos(a)
            return th, F_n, F_v
        th = self._solve(y, lambda th, d_n, d_t: self._k_t(d_n) * (d_t - self.s))
        d_n, d_t = _geometry(a, y, th)
        return th, self._F_n(d_n), self._k_t(d_n) * (d_t - self.s)

    def step(self, y):
        """Advance to descent y (mm): (theta rad, F_n, F_v)."""
        th, F_n, F_v = self._stick(y)
        limit = (self.mu_d if self.sliding else self.mu_s) * F_n
        if abs(F_v) <= limit or F_n <= 0:
            self.sliding = False
            return th, F_n, F_v
        self.sliding = True
        sign = math.copysign(1.0, F_v)
        th = self._solve(y, lambda th, d_n, d_t: sign * self.mu_d * self._F_n(d_n))
        d_n, d_t = _geometry(self.a, y, th)
        F_n = self._F_n(d_n)
        F_v = sign * self.mu_d * F_n
        self.s = d_t if self.law == "none" else d_t - F_v / self._k_t(d_n)
        return th, F_n, F_v


def simulate(alpha_deg, rig: Rig, stiff: float):
    """Noise-free trial: (rows on the rig's clock from first contact, sliding flag per row)."""
    a = math.radians(alpha_deg)
    ball = _Ball(a, rig.K_v, rig.compliance, stiff, _line(rig.mu_s, alpha_deg), _line(rig.mu_d, alpha_deg))
    n = int(round(rig.depth / rig.speed * rig.rate))
    ys = np.arange(n + 1) * rig.speed / rig.rate
    rows, sliding = [(0.0, 0.0, 0.0, 0.0, 0.0)], [False]
    for yy in np.geomspace(ys[1] * 1e-6, ys[1], 40, endpoint=False):   # the path to the first sample
        ball.step(float(yy))
    for yy in ys[1:]:
        th, F_n, F_v = ball.step(float(yy))
        rows.append((yy / rig.speed, yy, math.degrees(th), F_n * math.cos(a) + F_v * math.sin(a), F_v))
        sliding.append(ball.sliding)
    return np.array(rows, ROW), np.array(sliding)


def _stick_ratio(alpha_deg, rig: Rig, c, y):
    """F_v / F_n of a mindlin ball with coefficient c that has stuck from first contact, at y."""
    ball = _Ball(math.radians(alpha_deg), rig.K_v, "mindlin", c, 1.0, 1.0)
    _, F_n, F_v = ball._stick(y)
    return F_v / F_n


def breakaway_stiffness(alpha_deg, rig: Rig, fraction):
    """The mindlin c at which a sticking ball's ratio meets mu_s after `fraction` of the
    descent (None if it cannot: tan(alpha) <= mu_s)."""
    mu_s = _line(rig.mu_s, alpha_deg)
    y = fraction * rig.depth
    f = lambda c: _stick_ratio(alpha_deg, rig, c, y) - mu_s   # noqa: E731
    if f(1.0) <= 0:
        return None
    return brentq(f, 1e-6, 1.0, xtol=1e-12)


def classify(sliding: np.ndarray, rows: np.ndarray) -> dict:
    """What the simulation did: 'never slides', 'breakaway' (stick, then slide to the end, with
    the descent y_break of the last stick sample) or 'slides from contact'; 'mixed' otherwise."""
    s = sliding[1:]
    if not s.any():
        return {"state": "never slides", "y_break_mm": math.nan}
    first = int(np.argmax(s))
    if not s[first:].all():
        return {"state": "mixed", "y_break_mm": math.nan}
    if first == 0:
        return {"state": "slides from contact", "y_break_mm": math.nan}
    return {"state": "breakaway", "y_break_mm": float(rows["y_mm"][first])}


def clean_set(rig: Rig, rng: np.random.Generator) -> list[Trial]:
    """Noise-free trials, `rig.specimens` per alpha, each specimen with its own stiffness
    (and breakaway fraction) drawn from the rig's ranges."""
    out = []
    for al in rig.alphas:
        for sp in range(1, rig.specimens + 1):
            stiff = float(rng.uniform(*rig.stiffness))
            frac = float(rng.uniform(*rig.breakaway)) if rig.breakaway else math.nan
            if rig.compliance == "mindlin" and rig.breakaway:
                c = breakaway_stiffness(al, rig, frac)
                stiff = c if c is not None else stiff
            rows, sliding = simulate(al, rig, stiff)
            truth = {"stiffness": stiff, "fraction": frac, "tan_alpha": math.tan(math.radians(al)),
                     "mu_s": _line(rig.mu_s, al), "mu_d": _line(rig.mu_d, al), **classify(sliding, rows)}
            out.append(Trial({"file": f"a{al:g}_s{sp}.csv", "alpha_deg": al, "specimen": str(sp)}, rows, truth))
    return out


def measure(trial: Trial, sensors: Sensors, rate: float, rng: np.random.Generator) -> Trial:
    """The trial as the sensors record it (see `Sensors`)."""
    s = trial.samples
    dt = 1.0 / rate
    if sensors.pre_contact:
        pre = np.zeros(sensors.pre_contact, ROW)
        pre["t_s"] = -dt * np.arange(sensors.pre_contact, 0, -1)
        pre["y_mm"] = pre["t_s"] * (s["y_mm"][-1] / s["t_s"][-1])
        s = np.concatenate([pre, s])
        s["t_s"] -= s["t_s"][0]
    out = s.copy()
    n = len(out)
    for c, rel, ab in (("y_mm", sensors.rel_y, sensors.abs_y), ("theta_deg", sensors.rel_theta, sensors.abs_theta),
                       ("F_a_N", sensors.rel_force, sensors.abs_force), ("F_v_N", sensors.rel_force, sensors.abs_force)):
        out[c] = s[c] * (1 + rel * rng.standard_normal(n)) + ab * rng.standard_normal(n)
        if c.startswith("F_"):
            out[c] += sensors.offset * rng.uniform(-1, 1) + sensors.drift * rng.choice((-1, 1)) * out["t_s"]
    if sensors.spikes:
        hit = np.flatnonzero(rng.random(n) < sensors.spikes)
        for i in hit:
            c = ("F_a_N", "F_v_N")[rng.integers(2)]
            out[c][i] += sensors.spike_size * rng.choice((-1, 1)) * max(abs(s[c]).max(), 1e-3) * rng.uniform(0.5, 1)
    if sensors.dropped:
        keep = rng.random(n) >= sensors.dropped
        keep[:2] = keep[-1] = True
        out = out[keep]
    return Trial(trial.meta, out, trial.truth)


def dataset(clean: list[Trial], sensors: Sensors, rate: float, rng: np.random.Generator) -> list[tuple]:
    """[(meta, samples), ...] as `identify_trials` takes them, from noise-free trials."""
    return [(t.meta, measure(t, sensors, rate, rng).samples) for t in clean]


# Variants of the coverage study: (label, rig, sensors). All use Table 2 E's truth.
VARIANTS = (
    ("mindlin, breakaway 1-50 %, 1 %", Rig(), Sensors()),
    ("mindlin c = 1 (no breakaway seen), 1 %", Rig(breakaway=None, stiffness=(1.0, 1.0)), Sensors()),
    ("linear k_t 0.5-5 N/mm, 1 %", Rig(compliance="linear", stiffness=(0.5, 5.0), breakaway=None), Sensors()),
    ("none (rigid), 1 %", Rig(compliance="none", breakaway=None), Sensors()),
    ("mindlin, 3 % + 2 µm, 0.02°", Rig(), Sensors(rel_force=0.03, abs_y=0.002, abs_theta=0.02)),
    ("mindlin, additive 2 mN + 1 %", Rig(), Sensors(abs_force=0.002)),
    ("mindlin, offset 20 mN, drift 0.2 mN/s", Rig(), Sensors(offset=0.02, drift=2e-4, pre_contact=50)),
    ("mindlin, spikes 1 %, dropped 5 %", Rig(), Sensors(spikes=0.01, dropped=0.05)),
    ("mindlin, 1000 Hz, 3 %", replace(Rig(), rate=1000.0), Sensors(rel_force=0.03)),
    ("mindlin, 100 Hz, 1 %", replace(Rig(), rate=100.0), Sensors()),
)
