"""Stage 2b of the 3D rod: the wall's normal forces at the contact points (Eq. 10 in the
3D tube; docs/model.md §10.5); the friction at the same points is friction.py's.

Contact points are the links' distal ends p_1..p_n (the planar model's, §2.1). For each,
vessel.locate gives the nearest centerline point c within the tracked arclength window,
the outward normal n = (p - c)/|p - c|, the axial tangent t, R_v and the wall's slope m,
and krho = t . dn/dh. The penetration delta = |p - c| + R_c - R_v, and the force on the
catheter is the planar law's (contact.normal_magnitude: |f_n| = K_v delta^1.5)

    F = -|f_n| (n - m t)        (grad delta = n - m t: the planar tapered wall's n_w sqrt(1 + m^2))

with its derivative dF/dp = -|f_n|' g g^T - |f_n| (c c^T/|p - c| + krho t t^T), g = n - m t,
c = t x n: the normal turns by 1/|p - c| per motion along c and by krho along t
(exact for the nearest point of a segment, an arc or a vertex). On a tapered wall it
leaves out the change of m and of t (as the planar Newton tangent does: the force stays
exact, convergence is slower).
"""
from .. import contact
from . import vessel
from .jit import jit

normal_magnitude = jit(contact.normal_magnitude)   # the planar law, compiled once here


@jit
def point_forces(geo, p, R_c, K_v, s_prev, window, s_now, F, Jf, delta, loc, frame):
    """Wall forces F (n, 3) at the points p[1..n] (p: (n+1, 3), m), their Jacobians Jf
    (n, 3, 3) (N/m), the tracked arclengths s_now (n,) (from s_prev within +-window, m) and
    the penetrations delta (n,) (m), and per point the contact's frame (n, 9) for the
    friction stage: |f_n| (N), d|f_n|/d delta (N/m), n (3), t (3), m, |p - c| (m), krho
    (1/m) (|f_n| = 0 where out of contact, the rest then unset). loc: a vessel.L_SIZE scratch."""
    for k in range(p.shape[0] - 1):
        s_now[k] = vessel.locate(geo, p[k + 1, 0], p[k + 1, 1], p[k + 1, 2], s_prev[k], window, loc)
        dist = loc[vessel.L_DIST]
        delta[k] = dist + R_c - loc[vessel.L_RV]
        f, fp = normal_magnitude(delta[k], K_v)
        frame[k, 0] = 0.0
        for i in range(3):
            F[k, i] = 0.0
            for j in range(3):
                Jf[k, i, j] = 0.0
        if not f > 0.0:
            continue
        n0, n1, n2 = loc[vessel.L_N], loc[vessel.L_N + 1], loc[vessel.L_N + 2]
        t0, t1, t2 = loc[vessel.L_T], loc[vessel.L_T + 1], loc[vessel.L_T + 2]
        m, krho = loc[vessel.L_M], loc[vessel.L_KRHO]
        c0, c1, c2 = t1 * n2 - t2 * n1, t2 * n0 - t0 * n2, t0 * n1 - t1 * n0
        g = (n0 - m * t0, n1 - m * t1, n2 - m * t2)
        frame[k, 0], frame[k, 1], frame[k, 8], frame[k, 9], frame[k, 10] = f, fp, m, dist, krho
        for i in range(3):
            frame[k, 2 + i] = loc[vessel.L_N + i]
            frame[k, 5 + i] = loc[vessel.L_T + i]
        t = (t0, t1, t2)
        c = (c0, c1, c2)
        for i in range(3):
            F[k, i] = -f * g[i]
            for j in range(3):
                Jf[k, i, j] = -fp * g[i] * g[j] - f * (c[i] * c[j] / dist + krho * t[i] * t[j])
