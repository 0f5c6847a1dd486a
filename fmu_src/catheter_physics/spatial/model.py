"""The 3D rod: parameters, inputs, and the rod stepped in place (docs/model.md §10).

    rod = Rod(Params(n_links=100, link_length=1e-3, EI=1e-8))
    rod.set_inputs(Inputs(v_proximal=1e-3, M_ext=(1e-6, 0, 0)))
    rod.step(1e-3)                 # SolverError, state unchanged, if it cannot be solved
    out = outputs.outputs(rod)

    rod = Rod(Params(...), geo=vessel.bend(x_bend, alpha, bend_plane=beta, R_v=R_v))

The state is plain float64 arrays: hdr (solver.H_*: t, x_b, psi_b, the base's axial force
and torque of the last sub-step, the drive's work and the damping's dissipation), the link quaternions q
(n, 4), in a vessel the points' tracked arclengths s (n,) (NaN at t = 0: a global
search), and the links' rotation rates of the last step (n, 3) (the predictor); `state()` / `load()` copy them to and from one flat array. Every work array of
the step is allocated once, here. Without a vessel (geo None) the rod is free but for its
base and its dead tip load; in one, the wall acts on the points by Eq. 10 (wall.py) and,
with a friction coefficient > 0 in the inputs, by Appendix A's friction (friction.py);
the state then also holds the points' friction modes, multipliers and kinetic directions.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .. import contact as planar_contact
from ..errors import ModelError, SolverError, ValidityError
from ..params import Inputs as PlanarInputs, Params as PlanarParams, LENGTH_MAX, RADIUS_MAX as _RADIUS_MAX
from ..solvers.implicit import SPLIT_MAX
from . import chain, friction, joints, rotation, solver, vessel, wall

_PLANAR, _PLANAR_INPUTS = PlanarParams(), PlanarInputs()


@dataclass(frozen=True)
class Params:
    """Fixed parameters (SI). Stiffness: EI > 0 derives the joints' from EI, EI2, GJ
    (joints.stiffness); EI = 0 takes K_c (and K_t) per joint, as the planar chain."""
    n_links: int = _PLANAR.n_links
    link_length: float = _PLANAR.link_length     # l, m
    K_c: float = _PLANAR.K_c                     # N m/rad, per joint, both bending axes
    K_t: float = 0.0                             # N m/rad, per joint, torsion (0: K_c/(1 + poisson))
    EI: float = _PLANAR.EI                       # N m^2 (0: K_c, K_t per joint)
    EI2: float = 0.0                             # N m^2, bending about d1 (0: EI)
    GJ: float = 0.0                              # N m^2 (0: EI/(1 + poisson))
    poisson: float = 0.3                         # 1
    damping: float = _PLANAR.damping             # c_j, N m s/rad, every joint axis
    tip_curvature: float = 0.0                   # kappa0, 1/m
    tip_length: float = 0.0                      # L_c, m
    tip_plane: float = 0.0                       # rad, the pre-curve's direction from d1 to d2
    max_substep: float = _PLANAR.max_substep     # s
    R_c: float = _PLANAR.R_c                     # catheter radius, m (contact)
    track_window: float = 0.0                    # contact.track_window, m (0: 4 l + |v| h)
    start: int = 1                               # catheter.start: 1 straight along +x, 2 threaded (Rod.thread)

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)


@dataclass(frozen=True)
class Inputs:
    """Inputs held over a step (world axes)."""
    v_proximal: float = 1e-3                     # m/s, base along +x
    omega_proximal: float = 0.0                  # rad/s, base spin about +x
    F_ext: tuple = (0.0, 0.0, 0.0)               # N, dead force at the tip p_n
    M_ext: tuple = (0.0, 0.0, 0.0)               # N m, dead moment on link n
    K_v: float = _PLANAR_INPUTS.K_v              # vessel.K_v, N/m^1.5 (in a vessel)
    mu_s0: float = 0.0                           # vessel.mu_s0 (Eq. 15; 0 with mu_d0 = 0: frictionless)
    mu_d0: float = 0.0                           # vessel.mu_d0 (Eq. 16), <= mu_s0
    mu_s_slope: float = 0.0                      # 1/rad
    mu_d_slope: float = 0.0                      # 1/rad

    def friction(self) -> np.ndarray:
        """[mu_s0, mu_d0, mu_s_slope, mu_d_slope] as friction.coefficients reads them."""
        mu = np.array([self.mu_s0, self.mu_d0, self.mu_s_slope, self.mu_d_slope], float)
        if not np.all(np.isfinite(mu)):
            raise ModelError("vessel.mu", mu, "friction coefficients must be finite")
        if self.mu_s0 < 0 or self.mu_d0 < 0:
            raise ModelError("vessel.mu_d0" if self.mu_d0 < 0 else "vessel.mu_s0", min(self.mu_s0, self.mu_d0),
                             "must be >= 0")
        if self.mu_d0 > self.mu_s0:
            raise ModelError("vessel.mu_d0", self.mu_d0, f"must be <= vessel.mu_s0 = {self.mu_s0!r}")
        return mu

    def vector(self) -> np.ndarray:
        """[v_proximal, omega_proximal, F_ext(3), M_ext(3)] as solver.substep reads it."""
        u = np.array([self.v_proximal, self.omega_proximal, *self.F_ext, *self.M_ext], float)
        if u.size != 8 or not np.all(np.isfinite(u)):
            raise ModelError("inputs", u, "need v_proximal, omega_proximal, F_ext[3], M_ext[3], all finite")
        if not (math.isfinite(self.K_v) and self.K_v >= 0):
            raise ModelError("vessel.K_v", self.K_v, "must be a finite number >= 0")
        return u


def check_params(p: Params) -> None:
    """Raise ModelError for a parameter outside its range."""
    if not (isinstance(p.n_links, (int, np.integer)) and p.n_links >= 1):
        raise ModelError("catheter.n_links", p.n_links, "must be an integer >= 1")
    for f in dataclasses.fields(Params):
        v = getattr(p, f.name)
        if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)):
            raise ModelError(f"catheter.{f.name}", v, "must be a finite number")
    if not 0 < p.link_length * p.n_links <= LENGTH_MAX:
        raise ModelError("catheter.link_length", p.link_length, f"n l must be in (0, {LENGTH_MAX!r}] m")
    for name in ("K_t", "EI", "EI2", "GJ", "damping", "tip_length"):
        if getattr(p, name) < 0:
            raise ModelError(f"catheter.{name}", getattr(p, name), "must be >= 0 (0: derived or none)")
    if p.EI == 0 and p.K_c <= 0:
        raise ModelError("catheter.K_c", p.K_c, "must be > 0 where catheter.EI = 0")
    if not 0 <= p.poisson < 0.5:
        raise ModelError("catheter.poisson", p.poisson, "must be in [0, 0.5)")
    if p.max_substep <= 0:
        raise ModelError("max_substep", p.max_substep, "must be > 0")
    if not 0 < p.R_c <= _RADIUS_MAX:
        raise ModelError("catheter.R_c", p.R_c, f"must be in (0, {_RADIUS_MAX!r}] m")
    if p.start not in (1, 2):
        raise ModelError("catheter.start", p.start, "must be 1 (straight along +x) or 2 (threaded along the vessel)")
    if p.track_window < 0:
        raise ModelError("contact.track_window", p.track_window, "must be >= 0 m (0: 4 l + |v| h)")


RELAX_STEPS = 40    # pseudo-time steps of the threaded start's relaxation (Rod.thread)


def _chord(geo, s, p_prev, c):
    """|c(s) - p_prev|, m, with c(s) (and its tangent) written into c (vessel.point_at)."""
    vessel.point_at(geo, s, c)
    return float(np.linalg.norm(c[:3] - p_prev))


class Rod:
    """A 3D rod's parameters, live state, inputs and work arrays."""

    def __init__(self, p: Params, geo=None, u: Inputs | None = None):
        """u: the inputs to start from (default Inputs()); with catheter.start = 2 the rod
        is threaded and relaxed under them (thread)."""
        check_params(p)
        if p.start == 2 and geo is None:
            raise ModelError("catheter.start", 2, "threading along the vessel needs a vessel (geo)")
        n, l = p.n_links, p.link_length
        self.p, self.n, self.geo = p, n, geo
        self.K = joints.stiffness(n, l, p.EI, p.EI2, p.GJ, p.K_c, p.K_t, p.poisson)
        self.theta0 = joints.rest_strain(n, l, p.tip_curvature, p.tip_length, p.tip_plane)
        self.hdr = np.zeros(solver.H_SIZE)        # solver.H_*
        self.q = np.zeros((n, 4))
        self.q[:, 0] = 1.0                        # straight along +x
        self.F = np.zeros((n, 3))                 # the wall's normal forces at the points, N
        self.u = Inputs().vector()
        self.K_v = Inputs().K_v
        self.s = np.full(n, np.nan)               # tracked arclengths (in a vessel)
        self.rate = np.zeros((n, 3))              # links' rotation rates of the last step, rad/s
        self.delta = np.zeros(n)                  # penetrations of the last step, m
        self.base_force = np.zeros(3)             # the base's force and moment on the rod
        self.base_moment = np.zeros(3)            # over the last step, N and N m
        self._q_save = np.empty((n, 10))
        self._w3 = np.zeros((8, n, 3))
        self._w33 = np.zeros((4, n, 3, 3))
        self._dx = np.zeros((n, 3))
        self._piv = np.zeros((n, 3), np.int64)
        self._col = np.zeros(3)
        self._q4 = np.zeros((3, 4))
        self._tmp = np.zeros((5, 3, 3))
        self._stack = np.zeros(SPLIT_MAX + 3, np.int64)
        if geo is not None:
            self._wall = (np.zeros(n), np.zeros((n, 3, 3)), self.delta, np.zeros((n + 1, 3)),
                          np.zeros(vessel.L_SIZE))
            self._augs = {b: (np.zeros((n, b, b)), np.zeros((n, b, b)), np.zeros((n, b, b)), np.zeros((n, b)),
                              np.zeros((n, b)), np.zeros((n, b), np.int64), np.zeros(b)) for b in (9, 11)}
            self._frame = np.zeros((n, 11))
        # the friction's state (modes, friction.FREE...; multipliers lam (n, 2), N, and
        # kinetic directions, in the contact's (t, c)) and work arrays; fric[0]: friction on (a coefficient > 0)
        self.mode = np.zeros(n, np.int64)
        self.lam = np.zeros((n, 2))
        self.kdir = np.zeros((n, 2))              # kinetic directions, unit in (t, c)
        self._mu = np.zeros(4)
        self._fric_arrays = (self.mode, self.lam, self._mu, np.zeros((n + 1, 3)), np.zeros((n, 4)),
                             np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 2)),
                             np.zeros((n, 2, 5)), np.zeros((n, 2)), np.zeros((n, 2, 6)), np.zeros(n, np.int64),
                             np.zeros((n, 2)), np.zeros((2, 4)), np.zeros(3), np.zeros((4, 3, 3)),
                             np.zeros((n, 2)), np.zeros(n, np.int64), self.kdir)
        self.set_inputs(u or Inputs())
        if p.start == 2:
            self.thread()
        elif geo is not None:
            self._locate_start(straight=True)

    def _locate_start(self, straight):
        """The points' tracked arclengths at t = 0, by a global search; straight: the
        straight catheter of t = 0 must lie in the vessel (its axis inside the lumen,
        delta <= R_c at every point), as the planar model requires (model.build_model)."""
        s_now, Jf, delta, pts, loc = self._wall
        chain.points(0.0, self.q, self.p.link_length, pts)
        self.s[:] = math.nan
        wall.point_forces(self.geo, pts, self.p.R_c, 0.0, self.s, 0.0, s_now, self.F, Jf, delta, loc, self._frame)
        if straight and np.max(delta) > self.p.R_c:
            i = int(np.argmax(delta)) + 1
            raise ModelError("vessel", "(geometry)", f"the straight catheter at t = 0 leaves the vessel: point "
                             f"p_{i} (x = {i * self.p.link_length:.6g} m) penetrates the wall by "
                             f"{delta[i - 1]:.6g} m, more than catheter.R_c (its axis is outside the lumen); "
                             f"move the bend distally")
        self.s[:] = s_now                         # the first step's windows start here
        delta[:] = 0.0

    def set_inputs(self, u: Inputs) -> None:
        self.u = u.vector()
        self._mu[:] = u.friction()
        self.K_v = float(u.K_v)

    def state(self) -> np.ndarray:
        return np.concatenate((self.hdr, self.q.ravel(), self.s, self.rate.ravel(), self.mode, self.lam.ravel(),
                               self.kdir.ravel()))

    def load(self, s) -> None:
        s = np.asarray(s, float)
        n = self.n
        h = solver.H_SIZE
        if s.shape != (h + 13 * n,) or not (np.all(np.isfinite(s[:h + 4 * n])) and np.all(np.isfinite(s[h + 5 * n:]))):
            raise ModelError("state", s.shape, f"must be {h + 13 * n} numbers, all finite but the tracked arclengths")
        mode = s[h + 8 * n:h + 9 * n]
        if not np.all(np.isin(mode, (friction.FREE, friction.STATIC, friction.KINETIC, friction.HOLD))):
            raise ModelError("state", "(friction modes)", "friction modes must be FREE, STATIC, KINETIC or HOLD")
        self.hdr[:] = s[:h]
        self.q[:] = s[h:h + 4 * n].reshape(n, 4)
        self.s[:] = s[h + 4 * n:h + 5 * n]
        self.rate[:] = s[h + 5 * n:h + 8 * n].reshape(n, 3)
        self.mode[:] = mode
        self.lam[:] = s[h + 9 * n:h + 11 * n].reshape(n, 2)
        self.kdir[:] = s[h + 11 * n:].reshape(n, 2)

    def step(self, dt: float) -> None:
        """Advance by dt (s) with the inputs held; on failure raise SolverError and keep the state."""
        if not (math.isfinite(dt) and dt > 0):
            raise ModelError("dt", dt, "must be a finite step > 0 s")
        saved = self.state()
        self._last = (self.F.copy(), self.delta.copy(), self._fric_arrays[5].copy(), self._fric_arrays[6].copy(),
                      self._fric_arrays[8].copy())   # the outputs' forces, restored with the state
        t_end = self.hdr[0] + dt
        status = self._advance(self.p.damping, dt)
        if status != solver.OK:
            self._restore(saved)
            raise SolverError(f"3D step of {dt:.3g} s at t = {saved[0]:.6g} s did not converge "
                              f"after {SPLIT_MAX} halvings ({'singular' if status == solver.SINGULAR else 'no convergence'})")
        if self.geo is not None:
            self._check_valid(saved)
        self.hdr[0] = t_end
        self.base_moment[:] = -self._w3[3, 0]     # -M_1: joint 1's moment on link 1
        self.base_force[:] = -self._w3[4, 0]      # -N_1: minus every force on the rod

    def thread(self, relax_steps=RELAX_STEPS) -> None:
        """catheter.start = 2: the chain laid along the centerline from the base at the
        origin (every point p_k on it: the chords of length l, s_k found by bisection),
        each link's frame carried from the last by parallel transport (no twist), then
        relaxed to static equilibrium under the present inputs with the base held: first
        as pseudo-time steps with a joint damping of K h (each step moves a fraction of the
        way), then a static solve (c_j = 0) from there. t stays 0."""
        n, l, geo = self.n, self.p.link_length, self.geo
        loc = np.zeros(vessel.L_SIZE)
        s0 = vessel.locate(geo, 0.0, 0.0, 0.0, math.nan, 0.0, loc)
        if loc[vessel.L_DIST] > 1e-9 * l:
            raise ModelError("catheter.start", 2, f"the vessel's centerline misses the base at the origin by "
                             f"{loc[vessel.L_DIST]:.3g} m: threading starts on it")
        c, pt, prev = np.zeros(6), np.zeros(3), np.array([1.0, 0.0, 0.0])
        qk = np.array([1.0, 0.0, 0.0, 0.0])
        s_k = s0
        for k in range(n):
            lo, hi = s_k, s_k + 1.5 * l
            while _chord(geo, hi, pt, c) < l:
                hi += l
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid in (lo, hi):
                    break
                lo, hi = (mid, hi) if _chord(geo, mid, pt, c) < l else (lo, mid)
            _chord(geo, hi, pt, c)
            d = c[:3] - pt
            d /= np.linalg.norm(d)
            turn = np.concatenate(([1.0 + prev @ d], np.cross(prev, d)))
            turn /= np.linalg.norm(turn)                      # the smallest rotation prev -> d
            out = np.empty(4)
            rotation.quat_mul(turn, qk, out)
            rotation.quat_normalize(out)
            self.q[k] = qk = out
            chain.axis(qk, prev)
            pt = pt + l * prev
            s_k = hi
        self.hdr[:] = 0.0
        self._locate_start(straight=False)
        u, saved_u = self.u.copy(), self.u
        u[:2] = 0.0                                           # the base held
        self.u = u
        c_relax = float(self.K.max()) * 1e-3                  # K h at h = 1 ms: 1/2 of the way per step
        try:
            for c_j in [c_relax] * relax_steps + [0.0]:
                status = self._advance(c_j, 1e-3)
                if status != solver.OK:
                    raise SolverError(f"the threaded catheter could not be relaxed to equilibrium ("
                                      f"{'singular' if status == solver.SINGULAR else 'no convergence'})")
        finally:
            self.u = saved_u
        self.rate[:] = 0.0
        self.base_moment[:] = -self._w3[3, 0]     # what holds the relaxed catheter at the base
        self.base_force[:] = -self._w3[4, 0]
        self.hdr[:] = 0.0
        self.hdr[solver.H_F], self.hdr[solver.H_M] = self.base_force[0], self.base_moment[0]

    def _advance(self, c_j, dt):
        """solver.advance of the live state by dt with joint damping c_j; its status."""
        p = self.p
        if self.geo is None:
            contact = aug = None
        else:
            on = bool(np.any(self._mu[:2] > 0) or np.any(self._mu[2:] != 0))
            contact = ((self.geo, p.R_c, self.K_v, p.track_window, self.s) + self._wall
                       + (self._frame, (on,) + self._fric_arrays))
            aug = self._augs[11 if on else 9]
        return solver.advance(self.hdr, self.q, self.rate, self.K, self.theta0, c_j, p.link_length, self.u,
                              self.F, dt, p.max_substep, self._q_save, self._w3, self._w33, self._dx,
                              self._piv, self._col, self._q4, self._tmp, self._stack, contact, aug)

    def _restore(self, saved):
        self.load(saved)
        self.F[:], self.delta[:], self._fric_arrays[5][:], self._fric_arrays[6][:], self._fric_arrays[8][:] = self._last

    def _check_valid(self, saved):
        """Refuse a step whose result the contact law cannot represent (docs/model.md §4.6,
        the planar guard): a non-finite state or force, or a penetration beyond
        contact.PENETRATION_MAX of R_c (contact.too_deep); ValidityError, state restored."""
        n, p = self.n, self.p
        where = f"the step from t = {saved[0]:.6g} s"
        if not (np.all(np.isfinite(self.state())) and np.all(np.isfinite(self.F))
                and np.all(np.isfinite(self.delta))):
            self._restore(saved)
            raise ValidityError(f"{where} gave a non-finite state or wall force: lower v_proximal or vessel.K_v, "
                                f"or take shorter steps")
        deep = np.flatnonzero(planar_contact.too_deep(self.delta, p.R_c, self.K_v))
        if deep.size:
            i, d = int(deep[0]), float(self.delta[deep[0]])
            self._restore(saved)
            raise ValidityError(f"{where} refused: penetration {d * 1e3:.3g} mm at contact {i + 1} "
                                f"(contact.f_n[{i + 1}]) exceeds {planar_contact.PENETRATION_MAX:.0%} of "
                                f"catheter.R_c = {p.R_c * 1e3:.3g} mm, beyond what the contact law describes: "
                                f"lower v_proximal or raise vessel.K_v")
