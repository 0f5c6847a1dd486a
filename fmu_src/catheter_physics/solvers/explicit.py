"""Stage 4 (reference solver "paper"): the explicit scheme of Eq. 12-14 (docs/model.md §6).

    qdd = M^-1 [tau - h],  qd(t+dt) = qd + qdd dt,  q(t+dt) = q + qd dt + dt^2 qdd / 2

(Eq. 14's left side read as q(t+dt)), with the friction law of Appendix A evaluated at the
points' actual velocities. At Table 1's values the joints ring at ~1e6 rad/s, so it needs
sub-steps of ~1e-7 s (Params.paper_substep; its stiffest mode, |lambda| ~ 1e6 1/s, makes
it unstable above ~1e-6 s) and some joint damping; it is kept as the
reference the default solver is checked against, not for production use.
"""
import numpy as np

from .. import friction, kinematics
from . import substeps
from ..errors import SolverError
from ..forces import wall
from ..state import State


def advance(model, s: State, u, dt: float) -> State:
    p = model.p
    l, m, I = p.link_length, model.m, model.I
    k = substeps(dt, p.paper_substep)
    h = dt / k
    q, qd, x_b = s.q.copy(), s.qd.copy(), s.x_b
    v_b = u.v_proximal
    if v_b != s.v_b:
        # the base's speed jumps (held inputs): the joint rates take the impulse that keeps
        # the chain's momentum consistent, M dqd = -M_qb dv_b
        pts = kinematics.points(x_b, kinematics.link_angles(q), l)
        qd = qd - np.linalg.solve(kinematics.mass_matrix(pts, m, I),
                                  kinematics.base_coupling(pts, m) * (v_b - s.v_b))
    for _ in range(k):
        phi = kinematics.link_angles(q)
        pts, fr, f, _ = wall(model, u, x_b, phi)
        J = kinematics.point_jacobians(pts)
        vel = np.einsum("kai,i->ka", J, qd)
        vel[:, 0] += v_b
        mu_s, mu_d = friction.coefficients(fr.theta, u.mu_s0, u.mu_d0, u.mu_s_slope, u.mu_d_slope)
        g = np.where(fr.delta > 0, friction.ikuta_velocity(f, fr, vel, mu_s, mu_d), 0.0)
        F = -f[:, None] * fr.n + g[:, None] * fr.t
        tau = np.einsum("kai,ka->i", J, F) - model.K * (q - model.q0) - p.damping * qd
        Jc = kinematics.point_jacobians(pts, kinematics.centres(pts))
        a0 = kinematics.centre_accelerations(pts, phi, qd, l)
        M = kinematics.mass_matrix(pts, m, I)
        qdd = np.linalg.solve(M, tau - m * np.einsum("kai,ka->i", Jc, a0))
        # the base's force on the chain: the links' momentum rate minus the wall's force
        F_x = float(m * (np.einsum("ki,i->k", Jc[:, 0, :], qdd) + a0[:, 0]).sum() - F[:, 0].sum())
        q = q + qd * h + 0.5 * h * h * qdd
        qd = qd + qdd * h
        x_b = x_b + v_b * h
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.isfinite(F_x)):
        # the scheme went unstable (sub-step too large for the stiffest mode): say so, keep s
        raise SolverError(f"explicit scheme diverged in the step at t = {s.t:.6g} s: "
                          f"Params.paper_substep = {p.paper_substep:g} s is above its stability "
                          f"limit here (about 1e-6 s at Table 1's values; smaller with density)")
    return State(t=s.t + dt, x_b=x_b, v_b=v_b, q=q, qd=qd, mode=s.mode, u_t=s.u_t, lam=s.lam,
                 g=g, F_x=F_x, jammed=0)
