"""The 3D rod's outputs, by the FMU names of design-3d §4 (docs/model.md §10.4).

tip.roll = psi_b + sum_k tau_k: tau_k is the angle about d3_k from P_k d1_{k-1} to d1_k,
with P_k the discrete parallel transport (the smallest rotation taking d3_{k-1} to
d3_k; d1_0, d3_0 the base frame's), so the roll counts the twist carried along the
bent rod, unwrapped as the base's psi_b is (each tau_k in (-pi, pi]).

work.proximal is the drive's work on the catheter since t = 0 (the trapezoid over each
sub-step of F_b dx_b + M_b dpsi_b, F_b = proximal.F_x, M_b = proximal.M_x), work.damping
the joints' damping's dissipation c_j |theta - theta_old|^2/h summed over sub-steps (J):
without friction, work.proximal = the change of energy.joints + energy.wall + work.damping
+ what the dead tip loads took (design-3d V7; tests/test_spatial_contact.py).
"""
import math

import numpy as np

from .. import contact
from .chain import axes, axis, base_quat, normal, points
from .jit import jit
from .joints import energy, strains
from .solver import H_DISS, H_FRIC, H_WORK


@jit
def twists(qb, q, tau, v):
    """tau (n,): twist of joint k about d3_k through parallel transport; v: (4, 3) scratch."""
    a, b, d1p, d1 = v[0], v[1], v[2], v[3]
    axis(qb, a)
    normal(qb, d1p)
    for k in range(q.shape[0]):
        axis(q[k], b)
        normal(q[k], d1)
        # P v = v + c x v + c x (c x v)/(1 + a.b), c = a x b
        c0 = a[1] * b[2] - a[2] * b[1]
        c1 = a[2] * b[0] - a[0] * b[2]
        c2 = a[0] * b[1] - a[1] * b[0]
        ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
        x0 = c1 * d1p[2] - c2 * d1p[1]
        x1 = c2 * d1p[0] - c0 * d1p[2]
        x2 = c0 * d1p[1] - c1 * d1p[0]
        y0 = c1 * x2 - c2 * x1
        y1 = c2 * x0 - c0 * x2
        y2 = c0 * x1 - c1 * x0
        f = 1.0 / (1.0 + ab)
        t0 = d1p[0] + x0 + f * y0
        t1 = d1p[1] + x1 + f * y1
        t2 = d1p[2] + x2 + f * y2
        # angle from t to d1 about b
        sn = (t1 * d1[2] - t2 * d1[1]) * b[0] + (t2 * d1[0] - t0 * d1[2]) * b[1] + (t0 * d1[1] - t1 * d1[0]) * b[2]
        cs = t0 * d1[0] + t1 * d1[1] + t2 * d1[2]
        tau[k] = math.atan2(sn, cs)
        for i in range(3):
            a[i] = b[i]
            d1p[i] = d1[i]


def _axes(q):
    d3 = np.empty((q.shape[0], 3))
    axes(q, d3)
    return d3


def outputs(rod) -> dict:
    """The outputs at the rod's state; forces and moments of its last step."""
    n, l = rod.n, rod.p.link_length
    t, x_b, psi_b = rod.hdr[:3]
    qb = np.empty(4)
    base_quat(psi_b, qb)
    p = np.empty((n + 1, 3))
    points(x_b, rod.q, l, p)
    theta = np.empty((n, 3))
    strains(qb, rod.q, theta, np.empty(4))
    tau = np.empty(n)
    twists(qb, rod.q, tau, np.empty((4, 3)))
    d3 = np.empty(3)
    axis(rod.q[-1], d3)
    out = {
        "time": float(t),
        "tip.x": float(p[-1, 0]), "tip.y": float(p[-1, 1]), "tip.z": float(p[-1, 2]),
        "tip.dir": d3, "tip.quat": rod.q[-1].copy(),
        "tip.angle": math.atan2(d3[1], d3[0]),
        "tip.roll": float(psi_b + tau.sum()),
        "proximal.x": float(x_b), "proximal.roll": float(psi_b),
        "proximal.F_x": float(rod.base_force[0]), "proximal.F_y": float(rod.base_force[1]),
        "proximal.F_z": float(rod.base_force[2]),
        "proximal.M_x": float(rod.base_moment[0]), "proximal.M_y": float(rod.base_moment[1]),
        "proximal.M_z": float(rod.base_moment[2]),
        "joint.q": theta[:, 2].copy(), "joint.q_out": theta[:, 1].copy(), "joint.twist": tau,
        "energy.joints": float(energy(theta, rod.K, rod.theta0)),
        "work.proximal": float(rod.hdr[H_WORK]), "work.damping": float(rod.hdr[H_DISS]),
        "points": p,
    }
    if rod.geo is not None:          # the wall's forces at the points, of the last step
        f = np.linalg.norm(rod.F, axis=1)
        out.update({"contact.f_n": f, "contact.F_n": float(f.sum()), "contact.count": int(np.sum(f > 0)),
                    "contact.max_penetration": float(max(rod.delta.max(), 0.0)), "contact.s": rod.s.copy(),
                    "energy.wall": float(np.sum(contact.wall_energy(rod.delta, rod.K_v)))})
        fr = rod._fric_arrays
        F2, Tq, mus = fr[8], fr[6], fr[13]
        on = f > 0
        f2 = np.where(on[:, None], F2, 0.0)
        M_t = np.einsum("ij,ij->i", np.where(on[:, None], Tq, 0.0), _axes(rod.q))
        out.update({"contact.f_t": f2[:, 0].copy(), "contact.f_c": f2[:, 1].copy(),
                    "contact.f_t_abs": np.hypot(f2[:, 0], f2[:, 1]),
                    "contact.F_t": float(np.hypot(f2[:, 0], f2[:, 1]).sum()),
                    "contact.M_t": float(M_t.sum()), "contact.m_t": M_t,
                    "contact.mu": np.where(on[:, None], mus, 0.0), "contact.mode": rod.mode.copy(),
                    "work.friction": float(rod.hdr[H_FRIC])})
    return out
