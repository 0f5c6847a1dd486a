"""Stage 4 (default solver): implicit quasi-static stepping (docs/model.md §6).

Insertion at mm/s is quasi-static: the joints ring at ~1e6 rad/s, so inertia is left out
and each step solves, at the end of the step, the equilibrium of the damped chain

    K (q - q0) + c_j (q - q_old)/h = sum_i J_i^T F_i(q)            (Eq. 9 with qdd = 0)

with the friction law evaluated with v_i = (p_i(t+h) - p_i(t))/h and normals, tangents
and forces taken at t+h (docs/model.md §4). It is backward Euler for the damping term, so stable at
any step. Newton's method runs on the absolute link angles phi; its linear system is
made banded (O(n)) by carrying, per link, the point displacement w_k and the force sum
N_k = sum_{i>=k} dF_i as extra unknowns, and the friction multiplier of STATIC and HOLD
points (friction.py) as a sixth. Friction modes are fixed during a Newton solve and
switched between solves until every point's mode is consistent
(friction.ikuta_next_modes); where they cycle (near rest) they are settled so that the
forces stay in the friction cone, and the points left inconsistent are reported
(State.jammed). A step that cannot be solved is halved (SPLIT_MAX times).

Inertia is not in this solver, so catheter.density does not affect its results; the
explicit solver has it.
"""
import functools

import numpy as np

from .. import friction, kinematics
from ..errors import SolverError
from ..forces import evaluate
from ..state import State
from . import substeps

NEWTON_MAX = 40
MODE_ROUNDS_MAX = 12
TOL_PHI = 1e-12        # rad: Newton update small enough to stop, or else a residual of
TOL_R = 1e-12          # rad-equivalent (|R| / stiffness) together with friction
                       # constraints met to friction.EPS_DP (m)
MAX_DPHI = 0.05        # rad: largest Newton update taken at once
SPLIT_MAX = 8          # a failed step is halved up to this many times


def solve_banded(l_and_u, ab, b, **kw):
    """scipy.linalg.solve_banded, imported at the first call: the compiled runtime (the
    kernel's own banded LU) imports no scipy, and needs none installed."""
    from scipy.linalg import solve_banded as solve
    return solve(l_and_u, ab, b, **kw)


@functools.lru_cache(maxsize=16)
def _pattern(n, line=False):
    """The banded layout for n links: the constant entries already in place, and the
    (row, column) storage indices of the variable ones in the order _newton_matrix fills
    them. Block k = [phi, w(2), N(2), lam]; rows: moment balance, dw, dN, friction. The
    line contact model adds the dependence of link k's force on phi_k (not only through
    p_k) and of its moment on p_k, phi_k and lam_k: all inside block k."""
    b = 6 * np.arange(n)
    const, var = [], []
    for a in range(2):
        const += [(b + 1 + a, b + 1 + a, 1.0), (b[1:] + 1 + a, b[:-1] + 1 + a, -1.0),  # dw_k - dw_{k-1}
                  (b + 3 + a, b + 3 + a, 1.0), (b[:-1] + 3 + a, b[1:] + 3 + a, -1.0)]  # dN_k - dN_{k+1}
    var += [(b, b), (b[1:], b[:-1]), (b[:-1], b[1:])]                        # elastic, du'/dphi . N
    var += [(b, b + 3 + a) for a in range(2)]                                # -l u'_k . dN_k
    var += [(b + 1 + a, b) for a in range(2)]                                # -l u'_k dphi_k
    var += [(b + 3 + a, b + 1 + c) for a in range(2) for c in range(2)]      # -A_k dw_k
    var += [(b + 3 + a, b + 5) for a in range(2)]                            # -t_k dlam_k
    var += [(b + 5, b + 1 + a) for a in range(2)] + [(b + 5, b + 5)]         # c = 0, or lam -> 0
    if line:
        var += [(b, b + 1 + a) for a in range(2)] + [(b, b + 5)]             # l u'_k . dH_k
        var += [(b + 3 + a, b) for a in range(2)] + [(b + 5, b)]             # -dF_k/dphi_k, dc/dphi_k
    ab = np.zeros((13, 6 * n))
    for r, c, v in const:
        ab[6 + r - c, c] = v
    r = np.concatenate([x[0] for x in var]); c = np.concatenate([x[1] for x in var])
    return ab, (6 + r - c, c)


def _newton_matrix(kbar, l, u, du, N, A, t, mult, dc, dcl, ev=None):
    """Banded (6, 6) matrix of the augmented Newton system (layout: _pattern); t: the
    friction's direction dF/dg; ev: the line model's Forces (its H, dH and dH/dg enter
    the moment rows)."""
    n = u.shape[0]
    ab0, idx = _pattern(n, ev is not None)
    ab = ab0.copy()
    diag = kbar + np.append(kbar[1:], 0.0)     # joint k's and k+1's stiffness
    off = -kbar[1:]
    if ev is None:
        moment = l * np.einsum("ij,ij->i", u, N)
        extra = ()
    else:
        # R_k = ... - l u'_k . (N_k - H_k): d/dphi_k of u'_k, and of H_k through z_k
        lduH = l * np.einsum("ia,iaz->iz", du, ev.dH)
        moment = l * np.einsum("ij,ij->i", u, N - ev.H) + lduH[:, 2]
        extra = (lduH[:, 0], lduH[:, 1], np.where(mult, l * np.einsum("ij,ij->i", du, ev.hg), 0.0),
                 -A[:, 0, 2], -A[:, 1, 2], np.where(mult, dc[:, 2], 0.0))
    ab[idx] = np.concatenate((
        diag + moment, off, off,
        -l * du[:, 0], -l * du[:, 1], -l * du[:, 0], -l * du[:, 1],
        -A[:, 0, 0], -A[:, 0, 1], -A[:, 1, 0], -A[:, 1, 1],
        np.where(mult, -t[:, 0], 0.0), np.where(mult, -t[:, 1], 0.0),
        np.where(mult, dc[:, 0], 0.0), np.where(mult, dc[:, 1], 0.0), np.where(mult, dcl, 1.0))
        + extra)
    return ab


def residual(model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h):
    """The moment balance R (n,) of the chain at link angles phi at the end of a step of
    size h from (P_old, q_old), at fixed friction modes, and (Forces, the force sums N_k,
    the Newton matrix) at phi (the matrix: tests/test_physics_line_contact.py checks it
    against finite differences of R and of the friction constraints)."""
    p = model.p
    l = p.link_length
    line = p.contact_model == 2
    kbar = model.K + p.damping / h
    ev = evaluate(model, u, x_b1, phi, P_old, kinematics.link_angles(q_old), mode, lam, u_t)
    q = kinematics.joint_angles(phi)
    tau = model.K * (q - model.q0) + p.damping * (q - q_old) / h
    N = np.cumsum(ev.F[::-1], axis=0)[::-1]
    uvec = np.stack((np.cos(phi), np.sin(phi)), axis=1)
    du = np.stack((-uvec[:, 1], uvec[:, 0]), axis=1)
    R = tau - np.append(tau[1:], 0.0) - l * np.einsum("ij,ij->i", du, N - ev.H if line else N)
    ab = lambda: _newton_matrix(kbar, l, uvec, du, N, ev.A, ev.tg if line else ev.frame.t,
                                ev.mult, ev.dc, ev.dcl, ev if line else None)
    return R, ev, N, ab


def _solve(model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h):
    """Newton at fixed modes. Returns (phi, lam, ev) or None if it does not converge."""
    kbar = model.K + model.p.damping / h
    for _ in range(NEWTON_MAX):
        R, ev, _, matrix = residual(model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h)
        mult = ev.mult
        # static constraints |f_n| v_t + lam v_n are forces x displacement: per |f_n| they are m;
        # with |f_n| = 0 (K_v = 0) there is no length: inf or NaN, i.e. not converged (the kernel's
        # rule too), which is expected, not worth a RuntimeWarning
        with np.errstate(divide="ignore", invalid="ignore"):
            c_len = np.abs(ev.c[mult]) / np.where(ev.dcl[mult] != 0, ev.f[mult], 1.0)
        if np.all(np.abs(R) <= TOL_R * kbar) and np.all(c_len <= friction.EPS_DP):
            return phi, lam, ev
        rhs = np.zeros(6 * phi.size)
        rhs[0::6] = -R
        rhs[5::6] = np.where(mult, -ev.c, -lam)
        try:
            x = solve_banded((6, 6), matrix(), rhs, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            return None
        dphi = x[0::6]
        big = np.max(np.abs(dphi))
        if not np.isfinite(big):
            return None
        scale = min(1.0, MAX_DPHI / big) if big > 0 else 1.0
        phi = phi + scale * dphi
        lam = lam + scale * x[5::6]
        if big < TOL_PHI:
            return phi, lam, residual(model, u, x_b1, P_old, q_old, phi, mode, lam, u_t, h)[1]
    return None


def _multiplier(mode):
    return (mode == friction.STATIC) | (mode == friction.HOLD)


def _next_modes(mode, lam, ev):
    return friction.ikuta_next_modes(mode, ev.active, ev.f, ev.frame, ev.dp, lam,
                                     ev.mu_s, ev.mu_d)


def _substep(model, s: State, u, h):
    """One implicit step of size h, or None if it cannot be solved."""
    p = model.p
    x_b1 = s.x_b + u.v_proximal * h
    phi_old = kinematics.link_angles(s.q)
    P_old = kinematics.points(s.x_b, phi_old, p.link_length)[1:]
    phi = kinematics.link_angles(s.q + h * s.qd)                 # predictor
    mode, lam = s.mode.copy(), s.lam.copy()
    jammed = 0
    for _ in range(MODE_ROUNDS_MAX):
        sol = _solve(model, u, x_b1, P_old, s.q, phi, mode, lam, s.u_t, h)
        if sol is None and not np.array_equal(phi, phi_old):
            phi = phi_old                                        # retry from the last state
            sol = _solve(model, u, x_b1, P_old, s.q, phi, mode, lam, s.u_t, h)
        # holding points can be kinematically impossible (a point next to a retracting base
        # cannot stay put): release held, then static points, and let the next mode round
        # classify them by how they move
        for released in ((friction.HOLD,), (friction.HOLD, friction.STATIC)):
            if sol is not None:
                break
            free = np.isin(mode, released)
            if np.any(free):
                mode = np.where(free, friction.FREE, mode).astype(np.int8)
                sol = _solve(model, u, x_b1, P_old, s.q, phi_old, mode, lam, s.u_t, h)
        if sol is None:
            return None
        phi, lam, ev = sol
        if p.friction_law == "coulomb":
            stick = ev.stick
            new_mode = np.where(ev.active, np.where(stick, friction.STICK, friction.SLIDE), friction.FREE)
            break
        new_mode = _next_modes(mode, lam, ev)
        if np.array_equal(new_mode, mode):
            break
        lam = np.where(_multiplier(mode), ev.g, 0.0)
        mode = new_mode
    else:
        # the modes cycle (near rest the law is degenerate: displacements of 1e-15 m flip
        # between loading and unloading). Settle monotonically: a multiplier point whose
        # force leaves its cone slides against it, never the other way, so this ends, and
        # the accepted forces always lie in the cone; points left inconsistent are counted.
        sol = _solve(model, u, x_b1, P_old, s.q, phi, mode, lam, s.u_t, h)
        for _ in range(mode.size + 1):
            if sol is None:
                return None
            phi, lam, ev = sol
            mu = np.where(mode == friction.STATIC, ev.mu_s, ev.mu_d)
            out = _multiplier(mode) & ev.active & ~friction.within_bound(lam, mu, ev.f)
            if not np.any(out):
                break
            mode = np.where(out, np.where(lam < 0, friction.KINETIC_POS, friction.KINETIC_NEG), mode).astype(np.int8)
            sol = _solve(model, u, x_b1, P_old, s.q, phi, mode, lam, s.u_t, h)
        jammed = int(np.sum(_next_modes(mode, lam, ev) != mode))
        new_mode = mode
    q = kinematics.joint_angles(phi)
    active = ev.active
    g = ev.g
    u_t = np.where(active, -g / p.k_t, 0.0) if p.friction_law == "coulomb" else s.u_t
    return State(t=s.t + h, x_b=x_b1, v_b=u.v_proximal, q=q, qd=(q - s.q) / h,
                 mode=new_mode.astype(np.int8), u_t=u_t,
                 lam=np.where(_multiplier(new_mode), g, 0.0), g=g,
                 F_x=float(-ev.F[:, 0].sum()), jammed=jammed)


def _advance_interval(model, s, u, h, depth):
    new = _substep(model, s, u, h)
    if new is not None:
        return new
    if depth >= SPLIT_MAX:
        raise SolverError(f"implicit step of {h:.3g} s at t = {s.t:.6g} s did not converge "
                          f"after {SPLIT_MAX} halvings")
    mid = _advance_interval(model, s, u, h / 2, depth + 1)
    return _advance_interval(model, mid, u, h / 2, depth + 1)


def advance(model, s: State, u, dt: float) -> State:
    """Advance by dt in equal sub-steps no longer than Params.max_substep."""
    k = substeps(dt, model.p.max_substep)
    h = dt / k
    t_end = s.t + dt
    for _ in range(k):
        s = _advance_interval(model, s, u, h, 0)
    return State(**{**s.__dict__, "t": t_end})
