"""Stages 2-3 together: the wall's forces on the chain at given link angles (docs/model.md §4).

`wall` gives the contact geometry and the normal forces of Eq. 10 at the link ends;
`evaluate` adds the friction law at fixed friction modes and the local force Jacobian
that the implicit solver's Newton iteration needs. Plain arrays in, a frozen `Forces` out.

Two contact models (Params.contact_model):
1. points at link ends (the paper's): the wall acts at p_k with |f_n| = K_v delta^1.5.
2. line: the wall acts along link k's whole length with force per unit length
   (K_v / l_ref) delta(s)^1.5 along -n(s), integrated by LINE_NODES-point Gauss-Legendre
   quadrature on each of two pieces of the link, split where it crosses a kink's inner
   bisector (the wall's normal jumps there: a node crossing it would make the force jump;
   split there, the rule integrates each smooth side, and the force stays continuous).
   Links that cross no bisector are split in the middle; one split per link (links much
   shorter than the vessel's bends). Its error: tests/test_physics_line_contact.py.
   Friction stays one mode and multiplier per link: its law sees the link's resultant
   normal force |f_n,k| = the sum of the nodes' |f_n| and the step's displacement of the
   material point at the link's centre of pressure x_c (the normal forces' centroid, at
   arm a_c l behind p_k), with the wall's frame there. Its force g_k (along the wall) is
   spread over the nodes in proportion to their |f_n|, each node's share along the wall
   tangent at that node: F_t,k = (g_k / |f_n,k|) sum_j |f_n,j| t_j. Where the tangent
   turns within a link (a kink, a fillet) this is the integral of the friction along the
   wall; applied at x_c along one tangent, the friction's direction jumped as x_c
   crossed a kink's bisector, a ripple of period l/v in proximal.F_x converging at order
   ~1.4 in n (docs/validation.md). The link's force is returned as its resultant F_k and
   its first moment H_k = sum a F (the arm a l measured back from p_k), so that its
   moment about p_{k-1} is l u_k x (F_k - H_k); with dF_k/dg_k and dH_k/dg_k (tg, hg)
   for the multiplier's column of the Newton matrix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import contact, friction, kinematics

LINE_NODES = 4                 # per piece: two pieces per link
_XI, _W = np.polynomial.legendre.leggauss(LINE_NODES)
_A, _WA = (1 - _XI) / 2, _W / 2   # on [0, 1] (a = 0 at p_k), weights sum to 1


@dataclass(frozen=True)
class Forces:
    """The wall's forces on the contact points p_1..p_n (arrays of length n, vectors
    (n, 2)), at fixed friction modes."""
    frame: contact.Frame  # contact geometry
    f: np.ndarray         # |f_n|, N
    active: np.ndarray    # in contact (delta > 0)
    mu_s: np.ndarray      # friction coefficients at the contact angle
    mu_d: np.ndarray
    dp: np.ndarray        # displacement over the step (or velocity), m
    g: np.ndarray         # friction along the wall tangent t, N
    mult: np.ndarray      # g is a multiplier (ikuta STATIC/HOLD) with constraint c = 0
    c: np.ndarray         # that constraint, and its derivatives dc/dP (n, 2), dc/dlam
    dc: np.ndarray
    dcl: np.ndarray
    stick: np.ndarray | None  # coulomb: the spring sticks (None for ikuta)
    F: np.ndarray         # total force -|f_n| n + g t, N
    A: np.ndarray         # dF/dP (n, 2, 2) at fixed modes, N/m; line: dF/dz (n, 2, 3), z = (p_k, phi_k)
    H: np.ndarray | None = None    # line: first moment of the link's forces, N (module docstring)
    dH: np.ndarray | None = None   # line: dH/dz (n, 2, 3)
    arm: np.ndarray | None = None  # line: a_c, the centre of pressure's arm (x_c = p_k - a_c l u_k)
    max_delta: float | None = None # line: largest penetration over the nodes, m
    tg: np.ndarray | None = None   # line: dF/dg (n, 2), the friction's direction (points: t)
    hg: np.ndarray | None = None   # line: dH/dg (n, 2)


def wall(model, u, x_b, phi):
    """(points p_0..p_n, contact Frame of p_1..p_n, |f_n|, d|f_n|/d delta) at link angles phi."""
    p = model.p
    pts = kinematics.points(x_b, phi, p.link_length)
    fr = contact.frame(model.centerline, pts[1:], phi, p.R_c, p.R_v)
    f, fp = contact.normal_force(fr, u.K_v)
    return pts, fr, f, fp


def evaluate(model, u, x_b, phi, P_old, phi_old, mode, lam, u_t) -> Forces:
    """Contact and friction forces of the chain at link angles phi (docs/model.md §4).

    P_old, phi_old: the points p_1..p_n and link angles at the start of the step (the
    friction laws use the displacement over the step); mode, lam, u_t are the friction
    modes, multipliers and coulomb spring elongations of the points or links (State)."""
    if model.p.contact_model == 2:
        return _evaluate_line(model, u, x_b, phi, P_old, phi_old, mode, lam, u_t)
    p = model.p
    pts, fr, f, fp = wall(model, u, x_b, phi)
    active = fr.delta > 0
    mu_s, mu_d = friction.coefficients(fr.theta, u.mu_s0, u.mu_d0, u.mu_s_slope, u.mu_d_slope)
    dp = pts[1:] - P_old
    if p.friction_law == "ikuta":
        g, dg, mult, c, dc, dcl = friction.ikuta(mode, f, fp, fr, dp, lam, mu_s, mu_d)
        mult = mult & active
        g = np.where(active, g, 0.0)
        stick = None
    else:
        stuck = (mode != friction.SLIDE)
        g, dg, stick = friction.coulomb(stuck, f, fp, fr, dp, u_t, p.k_t, mu_s, mu_d)
        mult = np.zeros_like(active)
        c = dcl = np.zeros_like(f)
        dc = np.zeros_like(dp)
    n, t, k, tc = fr.n, fr.t, fr.inv_rho, fr.tc
    F = -f[:, None] * n + g[:, None] * t
    # dF/dP at fixed mode: |f_n| grows along n, the frame (n, t) turns at rate inv_rho
    # with motion along tc
    A = (-fp[:, None, None] * n[:, :, None] * n[:, None, :]
         - (f * k)[:, None, None] * t[:, :, None] * tc[:, None, :]
         - (g * k)[:, None, None] * n[:, :, None] * tc[:, None, :]
         + t[:, :, None] * dg[:, None, :])
    return Forces(fr, f, active, mu_s, mu_d, dp, g, mult, c, dc, dcl, stick, F, A)


def line_split(model, P, U):
    """Arm a_s (n,) where each link (from p_k = P back along -U, length l) crosses a kink's
    inner bisector (0.5 where it crosses none), and its derivative (n, 3) with respect to
    z = (p_k, phi_k)."""
    l = model.p.link_length
    n = P.shape[0]
    a_s, da = np.full(n, 0.5), np.zeros((n, 3))
    V, b = model.kinks
    if V.shape[0] == 0:
        return a_s, da
    bp = np.stack((-b[:, 1], b[:, 0]), axis=1)                           # (k, 2)
    rel = P[:, None, :] - V[None]                                        # (n, k, 2)
    ub = U @ bp.T                                                        # (n, k)
    ubs = np.where(ub != 0, ub, 1.0)
    a = np.einsum("nkj,kj->nk", rel, bp) / (l * ubs)
    t = np.einsum("nkj,kj->nk", rel, b) - a * l * (U @ b.T)
    ok = (ub != 0) & (a > 0) & (a < 1) & (t > 0)
    hit = ok.any(axis=1)
    kk = np.argmax(ok, axis=1)
    r = np.arange(n)
    if np.any(hit):
        a_s = np.where(hit, a[r, kk], 0.5)
        dU = np.stack((-U[:, 1], U[:, 0]), axis=1)
        bpk = bp[kk]
        dP = bpk / (l * ubs[r, kk])[:, None]
        dphi = -a[r, kk] * np.einsum("ij,ij->i", dU, bpk) / ubs[r, kk]
        da = np.where(hit[:, None], np.concatenate((dP, dphi[:, None]), axis=1), 0.0)
    return a_s, da


def line_nodes(model, u, x_b, phi):
    """Quadrature nodes of the line model. Returns (points p_0..p_n, their contact Frame
    (flat, n*m), the nodes' |f_n| weighted for the integral (n, m), N, its derivative
    along delta (n, m), N/m, the nodes' arms a_j (n, m), and for the Jacobian: the split's
    d a_s/dz (n, 3), d a_j/d a_s (m,) and d W_j/d a_s (m,), W_j = the weight / (l / l_ref))."""
    p = model.p
    l = p.link_length
    pts = kinematics.points(x_b, phi, l)
    U = np.stack((np.cos(phi), np.sin(phi)), axis=1)
    a_s, da_s = line_split(model, pts[1:], U)
    s = a_s[:, None]
    arm = np.concatenate((s * _A, s + (1 - s) * _A), axis=1)             # (n, 2m)
    W = np.concatenate((s * _WA, (1 - s) * _WA), axis=1)
    X = pts[1:, None, :] - (arm * l)[..., None] * U[:, None, :]
    fr = contact.frame(model.centerline, X.reshape(-1, 2), np.repeat(phi, arm.shape[1]), p.R_c, p.R_v)
    f, fp = contact.normal_force(fr, u.K_v)
    n = phi.size
    Wn = W * (l / p.l_ref)
    return (pts, fr, f.reshape(n, -1) * Wn, fp.reshape(n, -1) * Wn, arm,
            (da_s, np.concatenate((_A, 1 - _A)), np.concatenate((_WA, -_WA)), f.reshape(n, -1) * (l / p.l_ref)))


def line_energy(model, u, x_b, phi):
    """Elastic energy stored in the wall, J: the integral of 0.4 (K_v / l_ref) delta^2.5
    along the catheter (contact.model 2; same quadrature), or the sum of 0.4 K_v
    delta_i^2.5 over the link ends (contact.model 1)."""
    p = model.p
    if p.contact_model == 2:
        _, fr, fw, _, _, _ = line_nodes(model, u, x_b, phi)
        d = np.maximum(fr.delta, 0.0)
        if fr.grad is not None:
            d = d / fr.grad
        # fw = W K_v delta^1.5 |grad delta| (l / l_ref): the energy density is contact.wall_energy
        return float(np.sum((1.0 / (contact.HERTZ_EXPONENT + 1)) * fw * d.reshape(phi.size, -1)))
    _, fr, _, _ = wall(model, u, x_b, phi)
    return float(np.sum(contact.wall_energy(fr.delta, u.K_v)))


def _evaluate_line(model, u, x_b, phi, P_old, phi_old, mode, lam, u_t) -> Forces:
    """evaluate for the line model (module docstring). Derivatives are with respect to
    each link's own pose z = (p_k (2), phi_k): the node at arm a lies at p_k - a l u_k."""
    p = model.p
    l = p.link_length
    n = phi.size
    pts, fr, fw, fpw, a, (da_s, darm_ds, dW_ds, f_unit) = line_nodes(model, u, x_b, phi)
    P = pts[1:]
    U = np.stack((np.cos(phi), np.sin(phi)), axis=1)
    dU = np.stack((-U[:, 1], U[:, 0]), axis=1)
    nn = fr.n.reshape(n, -1, 2); tt = fr.t.reshape(n, -1, 2); kk = fr.inv_rho.reshape(n, -1)
    # nodes x_j = p_k - a_j l u_k: dx_j/dz, with a_j moving with the split a_s(z)
    da = darm_ds[None, :, None] * da_s[:, None, :]                               # (n, m, 3)
    Dx = np.zeros(a.shape + (2, 3))
    Dx[..., 0, 0] = Dx[..., 1, 1] = 1.0
    Dx[..., :, 2] = -(a * l)[..., None] * dU[:, None, :]
    Dx -= l * U[:, None, :, None] * da[:, :, None, :]
    # weighted |f_n| of the nodes: along their motion, and with their weights W_j(a_s)
    dfj = (fpw[..., None] * np.einsum("kja,kjaz->kjz", nn, Dx)
           + (f_unit * dW_ds[None, :])[..., None] * da_s[:, None, :])         # (n, m, 3)
    tDx_j = np.einsum("kja,kjaz->kjz", fr.tc.reshape(n, -1, 2), Dx)   # motion along the centerline
    dFn = -(nn[..., :, None] * dfj[..., None, :]) - (fw * kk)[..., None, None] * tt[..., :, None] * tDx_j[..., None, :]
    Fn = -(fw[..., None] * nn)
    F_n, H_n = Fn.sum(axis=1), (a[..., None] * Fn).sum(axis=1)
    dF_n = dFn.sum(axis=1)
    dH_n = (a[..., None, None] * dFn + Fn[..., :, None] * da[..., None, :]).sum(axis=1)
    # resultant normal force and the centre of pressure's arm
    f, df = fw.sum(axis=1), dfj.sum(axis=1)                                      # (n,), (n, 3)
    S, dS = (a * fw).sum(axis=1), (a[..., None] * dfj + fw[..., None] * da).sum(axis=1)
    on = f > 0
    fs = np.where(on, f, 1.0)
    arm = np.where(on, S / fs, 0.5)
    darm = np.where(on[:, None], (dS - arm[:, None] * df) / fs[:, None], 0.0)
    # the friction point and its displacement over the step (the material point at x_c)
    xc = P - (arm * l)[:, None] * U
    Dxc = np.concatenate((np.broadcast_to(np.eye(2), (n, 2, 2)), (-(arm * l)[:, None] * dU)[..., None]), axis=2)
    Dxc = Dxc - l * U[:, :, None] * darm[:, None, :]
    U_old = np.stack((np.cos(phi_old), np.sin(phi_old)), axis=1)
    dp = P - P_old - (arm * l)[:, None] * (U - U_old)
    Ddp = Dxc + l * U_old[:, :, None] * darm[:, None, :]
    frc = contact.frame(model.centerline, xc, phi, p.R_c, p.R_v)
    nc, tc, kc = frc.n, frc.t, frc.inv_rho
    active = on
    mu_s, mu_d = friction.coefficients(frc.theta, u.mu_s0, u.mu_d0, u.mu_s_slope, u.mu_d_slope)
    vn, vt = np.einsum("ij,ij->i", nc, dp), np.einsum("ij,ij->i", tc, dp)
    tDx = np.einsum("ia,iaz->iz", frc.tc, Dxc)          # motion of x_c along the centerline per dz
    dvn = np.einsum("ia,iaz->iz", nc, Ddp) + (kc * vt)[:, None] * tDx
    dvt = np.einsum("ia,iaz->iz", tc, Ddp) - (kc * vn)[:, None] * tDx
    if p.friction_law == "ikuta":
        g, mult, c, (g_f, c_f, c_vt, c_vn), dcl = friction.ikuta_law(mode, f, vn, vt, lam, mu_s, mu_d)
        mult = mult & active
        g = np.where(active, g, 0.0)
        dg = np.where(active[:, None], g_f[:, None] * df, 0.0)
        dc = c_f[:, None] * df + c_vt[:, None] * dvt + c_vn[:, None] * dvn
        stick = None
    else:
        g, stick, g_f, g_vt = friction.coulomb_law(mode != friction.SLIDE, f, vt, u_t, p.k_t, mu_s, mu_d)
        dg = g_f[:, None] * df + g_vt[:, None] * dvt
        mult = np.zeros_like(active)
        c = dcl = np.zeros_like(f)
        dc = np.zeros((n, 3))
    # g spread over the nodes by |f_n|, along each node's tangent (module docstring):
    # T = sum_j |f_n,j| t_j and Q = sum_j a_j |f_n,j| t_j, with the tangents turning
    # (dt = -inv_rho n (tc . dx)) as the nodes move
    dTj = tt[..., :, None] * dfj[..., None, :] - (fw * kk)[..., None, None] * nn[..., :, None] * tDx_j[..., None, :]
    T, dT = (fw[..., None] * tt).sum(axis=1), dTj.sum(axis=1)
    Q = ((a * fw)[..., None] * tt).sum(axis=1)
    dQ = (a[..., None, None] * dTj + (fw[..., None] * tt)[..., :, None] * da[..., None, :]).sum(axis=1)
    gam = np.where(on, g / fs, 0.0)                                      # g / |f_n,k|
    dgam = np.where(on[:, None], (dg - gam[:, None] * df) / fs[:, None], 0.0)
    tg, hg = T / fs[:, None], Q / fs[:, None]
    F = F_n + gam[:, None] * T
    H = H_n + gam[:, None] * Q
    dF = dF_n + T[:, :, None] * dgam[:, None, :] + gam[:, None, None] * dT
    dH = dH_n + Q[:, :, None] * dgam[:, None, :] + gam[:, None, None] * dQ
    return Forces(frc, f, active, mu_s, mu_d, dp, g, mult, c, dc, dcl, stick, F, dF,
                  H, dH, arm, float(max(fr.delta.max(), 0.0)), tg, hg)
