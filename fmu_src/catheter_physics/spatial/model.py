"""The 3D rod: parameters, inputs, and the rod stepped in place (docs/model.md §10).

    rod = Rod(Params(n_links=100, link_length=1e-3, EI=1e-8))
    rod.set_inputs(Inputs(v_proximal=1e-3, M_ext=(1e-6, 0, 0)))
    rod.step(1e-3)                 # SolverError, state unchanged, if it cannot be solved
    out = outputs.outputs(rod)

The state is plain float64 arrays: hdr = [t, x_b, psi_b] and the link quaternions q
(n, 4); `state()` / `load()` copy them to and from one flat array. Every work array of
the step is allocated once, here. Wall contact is not in this stage yet: the point
forces F (n, 3) are zero, and the rod is free but for its base and its dead tip load.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError, SolverError
from ..params import Params as PlanarParams, LENGTH_MAX
from ..solvers.implicit import SPLIT_MAX
from . import joints, solver

_PLANAR = PlanarParams()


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

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)


@dataclass(frozen=True)
class Inputs:
    """Inputs held over a step (world axes)."""
    v_proximal: float = 1e-3                     # m/s, base along +x
    omega_proximal: float = 0.0                  # rad/s, base spin about +x
    F_ext: tuple = (0.0, 0.0, 0.0)               # N, dead force at the tip p_n
    M_ext: tuple = (0.0, 0.0, 0.0)               # N m, dead moment on link n

    def vector(self) -> np.ndarray:
        """[v_proximal, omega_proximal, F_ext(3), M_ext(3)] as solver.substep reads it."""
        u = np.array([self.v_proximal, self.omega_proximal, *self.F_ext, *self.M_ext], float)
        if u.size != 8 or not np.all(np.isfinite(u)):
            raise ModelError("inputs", u, "need v_proximal, omega_proximal, F_ext[3], M_ext[3], all finite")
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


class Rod:
    """A 3D rod's parameters, live state, inputs and work arrays."""

    def __init__(self, p: Params):
        check_params(p)
        n, l = p.n_links, p.link_length
        self.p, self.n = p, n
        self.K = joints.stiffness(n, l, p.EI, p.EI2, p.GJ, p.K_c, p.K_t, p.poisson)
        self.theta0 = joints.rest_strain(n, l, p.tip_curvature, p.tip_length, p.tip_plane)
        self.hdr = np.zeros(3)                    # t, x_b, psi_b
        self.q = np.zeros((n, 4))
        self.q[:, 0] = 1.0                        # straight along +x
        self.F = np.zeros((n, 3))                 # point forces (wall contact: not yet)
        self.u = Inputs().vector()
        self.base_force = np.zeros(3)             # the base's force and moment on the rod
        self.base_moment = np.zeros(3)            # over the last step, N and N m
        self._q_save = np.empty((n, 4))
        self._w3 = np.zeros((7, n, 3))
        self._w33 = np.zeros((4, n, 3, 3))
        self._dx = np.zeros((n, 3))
        self._piv = np.zeros((n, 3), np.int64)
        self._col = np.zeros(3)
        self._q4 = np.zeros((3, 4))
        self._tmp = np.zeros((5, 3, 3))
        self._stack = np.zeros(SPLIT_MAX + 3, np.int64)

    def set_inputs(self, u: Inputs) -> None:
        self.u = u.vector()

    def state(self) -> np.ndarray:
        return np.concatenate((self.hdr, self.q.ravel()))

    def load(self, s) -> None:
        s = np.asarray(s, float)
        if s.shape != (3 + 4 * self.n,) or not np.all(np.isfinite(s)):
            raise ModelError("state", s.shape, f"must be {3 + 4 * self.n} finite numbers")
        self.hdr[:] = s[:3]
        self.q[:] = s[3:].reshape(self.n, 4)

    def step(self, dt: float) -> None:
        """Advance by dt (s) with the inputs held; on failure raise SolverError and keep the state."""
        if not (math.isfinite(dt) and dt > 0):
            raise ModelError("dt", dt, "must be a finite step > 0 s")
        saved = self.state()
        t_end = self.hdr[0] + dt
        status = solver.advance(self.hdr, self.q, self.K, self.theta0, self.p.damping,
                                self.p.link_length, self.u, self.F, dt, self.p.max_substep,
                                self._q_save, self._w3, self._w33, self._dx, self._piv, self._col,
                                self._q4, self._tmp, self._stack)
        if status != solver.OK:
            self.load(saved)
            raise SolverError(f"3D step of {dt:.3g} s at t = {saved[0]:.6g} s did not converge "
                              f"after {SPLIT_MAX} halvings ({'singular' if status == solver.SINGULAR else 'no convergence'})")
        self.hdr[0] = t_end
        self.base_moment[:] = -self._w3[3, 0]     # -M_1: joint 1's moment on link 1
        self.base_force[:] = -self._w3[4, 0]      # -N_1: minus every force on the rod
