"""The model against classical mechanics (`python -m harness validation --out
docs/validation.md`), with references written here independently of catheter_physics
(its public API only runs the model), and convergence in the number of links and the
step size.

References: the large-deflection elastica of a cantilever under dead point loads
(shooting on the clamp moment), small-deflection beam theory (F = 3 EI w / L^3), the
energy balance of a quasi-static insertion (base work = joint energy + wall energy
(2/5) K_v delta^2.5 per point, or its integral per unit length for line contact, + the
damping's dissipation + the friction's), the friction cone at every contact point and
step. Wall geometry (distance, normal, tangent of the kinked or filleted bend) and the
chain's positions from its joint angles are computed here, not taken from the model.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEG = math.pi / 180
L_FIXED = 2e-3            # m: catheter length of the convergence studies
EI_PAPER = 8.9e-7         # N m^2: Table 1's K_c l (8.9e-3 N m/rad x 0.1 mm)
NS = (20, 40, 80, 160)


# ---- independent references ------------------------------------------------------------
def elastica(EI, L, s_load, F_load, base=(0.0, 0.0)):
    """Large-deflection planar cantilever: an inextensible Euler-Bernoulli beam clamped
    along +x at `base`, free end at arclength L, under dead point loads F_load (k, 2) N at
    arclengths s_load (k,) m. With theta the slope and M the bending moment,
    EI theta' = M and M' = -(t x F(s)), F(s) the sum of the loads distal of s, with
    theta(0) = 0 and M(L) = 0, solved by shooting on M(0) (brentq; DOP853 at rtol 1e-12).
    Returns the tip position (2,), m."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    s_load = np.asarray(s_load, float)
    F_load = np.asarray(F_load, float).reshape(-1, 2)
    knots = np.unique(np.concatenate(([0.0], s_load[s_load < L], [L])))
    shear = [F_load[s_load > a].sum(axis=0) for a in knots[:-1]]

    def rhs(s, y, F):
        return [y[1] / EI, -(math.cos(y[0]) * F[1] - math.sin(y[0]) * F[0]),
                math.cos(y[0]), math.sin(y[0])]

    def shoot(M0):
        y = np.array([0.0, M0, base[0], base[1]])
        for a, b, F in zip(knots[:-1], knots[1:], shear):
            y = solve_ivp(rhs, (a, b), y, args=(F,), rtol=1e-12, atol=1e-20,
                          method="DOP853").y[:, -1]
        return y

    # |M(0)| <= sum of |F_i| times the lever s_i
    scale = max(float(np.sum(s_load * np.hypot(F_load[:, 0], F_load[:, 1]))), 1e-300)
    M0 = brentq(lambda m: shoot(m)[1], -1.001 * scale, 1.001 * scale,
                xtol=1e-15 * scale, rtol=1e-14, maxiter=200)
    return shoot(M0)[2:]


def beam_tip_force(EI, L, w):
    """Small-deflection cantilever: the transverse tip force (N) for a tip deflection w."""
    return 3 * EI * w / L ** 3


@dataclass(frozen=True)
class Bend:
    """The bend vessel of docs/model.md §3.1-3.2, written here from its definition:
    centerline along +x to (x_bend, 0), then at angle alpha; the kink rounded by a
    circular arc tangent to both (fillet > 0); the wall at R_v from the centerline."""
    x_bend: float
    alpha: float
    R_v: float
    fillet: float = 0.0

    def frame(self, P):
        """(distance to the centerline, unit normal centerline -> P, forward unit wall
        tangent) of points P (m, 2). At the kink's vertex the tangent is perpendicular to
        the normal."""
        P = np.atleast_2d(P)
        a, f = self.alpha, self.fillet
        e = np.array([math.cos(a), math.sin(a)])
        d = f * math.tan(abs(a) / 2)
        A = np.array([self.x_bend - d, 0.0])        # end of the first ray
        B = np.array([self.x_bend, 0.0]) + d * e    # start of the second
        cands = []
        # first ray (-inf, A]
        r = P - A
        c1 = np.where((r[:, 0] <= 0)[:, None], np.column_stack([P[:, 0], 0 * P[:, 0]]), A)
        cands.append((c1, np.tile([1.0, 0.0], (len(P), 1))))
        # second ray [B, inf)
        tau = np.maximum((P - B) @ e, 0.0)
        cands.append((B + tau[:, None] * e, np.tile(e, (len(P), 1))))
        if f > 0 and a != 0:
            sg = math.copysign(1.0, a)
            C = A + np.array([0.0, sg * f])
            rv = P - C
            ang = np.arctan2(rv[:, 1], rv[:, 0])
            rel = np.mod((ang + sg * math.pi / 2) * sg, 2 * math.pi)
            inside = rel <= abs(a)
            rh = rv / np.hypot(rv[:, 0], rv[:, 1])[:, None]
            c3 = np.where(inside[:, None], C + f * rh, np.inf)
            cands.append((c3, sg * np.column_stack([-rh[:, 1], rh[:, 0]])))
        dist = np.array([np.hypot(*(P - c).T) for c, _ in cands])
        k = np.argmin(dist, axis=0)
        i = np.arange(len(P))
        c = np.array([cands[j][0][m] for m, j in enumerate(k)])
        t = np.array([cands[j][1][m] for m, j in enumerate(k)])
        dd = dist[k, i]
        n = (P - c) / np.where(dd > 0, dd, 1.0)[:, None]
        vertex = dd > 0
        # where the nearest point is a vertex the tangent is perpendicular to the normal
        tn = np.column_stack([n[:, 1], -n[:, 0]])
        tn *= np.sign(np.einsum("ij,ij->i", tn, t) + 1e-300)[:, None]
        par = np.abs(np.einsum("ij,ij->i", n, t)) > 1e-9
        t = np.where((vertex & par)[:, None], tn, t)
        return dd, n, t


def chain_points(x_b, q, l):
    """Points p_0..p_n (n+1, 2) of the chain with base (x_b, 0) along +x and relative
    joint angles q, links of length l."""
    phi = np.cumsum(q)
    return np.vstack([[x_b, 0.0], [x_b, 0.0] + l * np.cumsum(
        np.column_stack([np.cos(phi), np.sin(phi)]), axis=0)])


GL_X, GL_W = np.polynomial.legendre.leggauss(8)


def _line_nodes(bend: Bend, pts, R_c, sub):
    """Quadrature along every link (Gauss-Legendre, 8 nodes on each of `sub` pieces):
    node fractions s (m,) in [0, 1], weights w (m,) summing to 1, penetration delta
    (n, m) at the nodes, and the link lengths (n,)."""
    a, b = pts[:-1], pts[1:]
    s = ((np.arange(sub)[:, None] + 0.5 * (GL_X[None] + 1)) / sub).ravel()
    w = np.tile(GL_W / (2 * sub), sub)
    Q = a[:, None] + s[None, :, None] * (b - a)[:, None]
    dd, _, _ = bend.frame(Q.reshape(-1, 2))
    delta = np.maximum(dd + R_c - bend.R_v, 0.0).reshape(Q.shape[:2])
    return s, w, delta, np.hypot(*(b - a).T)


def wall_energy(bend: Bend, pts, R_c, K_v, l_ref=None, sub=16):
    """Wall energy (J): sum of (2/5) K_v delta^2.5 over the contact points p_1..p_n, or
    (l_ref given: line contact) the integral of (2/5) (K_v/l_ref) delta(s)^2.5 along every
    link (delta^2.5 is smooth but at the kink's vertex, so halving `sub` shows the
    quadrature's error)."""
    if l_ref is None:
        dd, _, _ = bend.frame(pts[1:])
        return 0.4 * K_v * float(np.sum(np.maximum(dd + R_c - bend.R_v, 0.0) ** 2.5))
    s, w, delta, ll = _line_nodes(bend, pts, R_c, sub)
    return 0.4 * K_v / l_ref * float(np.sum(ll[:, None] * w * delta ** 2.5))


def _line_slip(bend: Bend, before, after, R_c, sub=16):
    """Line contact: each link's slip along the wall over a step (m), the mean over the
    link of the tangential displacement of its material points weighted by the normal
    force per length at the end of the step (how the model spreads a link's friction);
    0 where the link carries nothing."""
    s, w, delta, _ = _line_nodes(bend, after, R_c, sub)
    pw = w * delta ** 1.5
    tot = pw.sum(axis=1)
    X = after[:-1, None] + s[None, :, None] * np.diff(after, axis=0)[:, None]
    X0 = before[:-1, None] + s[None, :, None] * np.diff(before, axis=0)[:, None]
    _, _, t = bend.frame(X.reshape(-1, 2))
    along = np.einsum("ij,ij->i", t, (X - X0).reshape(-1, 2)).reshape(pw.shape)
    return np.sum(pw * along, axis=1) / np.where(tot > 0, tot, 1.0)


def line_forces(bend: Bend, pts, R_c, K_v, l_ref, sub=16):
    """Line contact per link: the normal force (N), the integral of (K_v/l_ref)
    delta(s)^1.5 along the link, and its centre of pressure as a fraction of the link
    from its proximal end (1 where the link carries nothing)."""
    s, w, delta, ll = _line_nodes(bend, pts, R_c, sub)
    p = w * delta ** 1.5
    tot = p.sum(axis=1)
    f = K_v / l_ref * ll * tot
    return f, np.where(tot > 0, (p * s).sum(axis=1) / np.where(tot > 0, tot, 1.0), 1.0)


# ---- runs through the library ------------------------------------------------------------
def model_params(values: dict, n: int, **fields):
    """(Params, Inputs) of n links from FMI-named `values` (catheter_physics.apply) and
    direct Params fields (solver settings)."""
    from catheter_physics import Inputs, Params, apply

    p, u = apply(Params(n_links=n), Inputs(), values)
    return p.replace(**fields), u


def run(p, u, t_end, dt):
    """Run the library from its initial state for t_end at communication step dt.
    Returns a dict of arrays over the samples 0..K (the initial state first): t, x_b,
    F_x, tip (K+1, 2), q, f_n, f_t (K+1, n), and the wall seconds."""
    from catheter_physics import build_model, initial_state, outputs, step

    model = build_model(p)
    s = initial_state(model)
    outs = [outputs(model, s, u)]
    t0 = time.perf_counter()
    for _ in range(int(round(t_end / dt))):
        s, o = step(model, s, u, dt)
        outs.append(o)
    sec = time.perf_counter() - t0
    col = lambda k: np.array([o[k] for o in outs])  # noqa: E731
    return {"t": col("time"), "x_b": col("proximal.x"), "F_x": col("proximal.F_x"),
            "tip": np.column_stack([col("tip.x"), col("tip.y")]), "q": col("joint.q"),
            "f_n": col("contact.f_n"), "f_t": col("contact.f_t"), "seconds": sec}


def paper_values(set_name: str, alpha_deg: float) -> dict:
    """FMI start values of the paper scenario paper_{set}_a{alpha} (models/scenarios)."""
    from . import scenario

    scn = scenario.load(scenario.SCENARIO_DIR / f"paper_{set_name}_a{int(alpha_deg):02d}.json")
    values = dict(scn.start_values)
    values["v_proximal"] = float(scn.inputs["v_proximal"][0])
    return values
# Regression check, not a validation: the defaults' end state of every paper scenario
# (0.4 s, library, 1 ms steps) frozen at commit b4bc7dd, before issue 13's physics:
# (tip.x, tip.y, proximal.F_x, contact.F_n) at 0.4 s, m and N. They match the FMU
# goldens models/reference/paper_*.csv to their 12 printed digits (3e-11).
PAPER_FROZEN = {
    "TT_a05": (0.0023999747697720183, 9.236087193074117e-06, 0.0005032802502180935, 0.005050445147673211),
    "TE_a05": (0.0023999748617209308, 9.219263082973845e-06, 0.0007123425715004348, 0.0050518368002363916),
    "ET_a05": (0.0023997518624315336, 2.1767012814650623e-05, 0.009297427313827735, 0.17052553422343752),
    "EE_a05": (0.0023997521081288585, 2.1751272071912338e-05, 0.017006873153273944, 0.17048762155158195),
    "TT_a08": (0.002399921277068081, 1.6278353151118435e-05, 0.0012883269260326865, 0.010055196515001183),
    "TE_a08": (0.002399921606533418, 1.6244311487906915e-05, 0.0016376899866893295, 0.010057811799669442),
    "ET_a08": (0.0023992793933297588, 3.598492788886028e-05, 0.019375925220999093, 0.3186204938108753),
    "EE_a08": (0.002399280184624443, 3.595258294803932e-05, 0.03218389155408604, 0.3185434670378253),
    "TT_a12": (0.0023997943995535394, 2.6243938356991077e-05, 0.0029784932230116482, 0.01825685268555842),
    "TE_a12": (0.002399795118191698, 2.6198155360049494e-05, 0.0034572596587205814, 0.018259824755665007),
    "ET_a12": (0.0023981958838227135, 5.55404140023837e-05, 0.03732243827569168, 0.5475381283449001),
    "EE_a12": (0.0023981978038231442, 5.548661390261313e-05, 0.055824438962406776, 0.5474299431707563),
    "TT_a15": (0.00239965447954127, 3.396930918974352e-05, 0.004774787688221439, 0.025370337792939554),
    "TE_a15": (0.0023996551524344805, 3.393638994970886e-05, 0.0052818018464872345, 0.025372188767439605),
    "ET_a15": (0.002397010810115793, 7.056098237342218e-05, 0.054158634648521775, 0.7384124540988348),
    "EE_a15": (0.002397013729670534, 7.049587794929766e-05, 0.07569413609146508, 0.7383617493947093),
    "TT_a20": (0.002399332840358797, 4.7097719890613795e-05, 0.00888222896778851, 0.03879844412151175),
    "TE_a20": (0.0023993310526773484, 4.7160998489671555e-05, 0.009260592821826646, 0.038797637863526635),
    "ET_a20": (0.002394265848983231, 9.618179752367516e-05, 0.08911437224350656, 1.0869875724371876),
    "EE_a20": (0.0023942700242227254, 9.611602823453952e-05, 0.11271962262545504, 1.0871247634228527),
    "TT_a25": (0.0023989010485324733, 6.03312944268268e-05, 0.014535049250213978, 0.05394335676365751),
    "TE_a25": (0.002398889993988366, 6.0633983584639375e-05, 0.014514469074797786, 0.05394339710224355),
    "ET_a25": (0.002390474654681131, 0.00012250717342357145, 0.13403299360924664, 1.467553906964441),
    "EE_a25": (0.002390478185259847, 0.00012247527920630012, 0.15540149044954657, 1.4680866002068238),
}


# ---- checks: each returns rows of numbers (dicts) -----------------------------------------
def check_paper_defaults(keys=None) -> list[dict]:
    """The defaults against PAPER_FROZEN: the largest relative deviation of tip.x, tip.y,
    proximal.F_x and contact.F_n at 0.4 s, per paper scenario."""
    rows = []
    for key in keys or PAPER_FROZEN:
        s, a = key.split("_a")
        p, u = model_params(paper_values(s, int(a)), 20)
        r = run(p, u, 0.4, 1e-3)
        got = (r["tip"][-1, 0], r["tip"][-1, 1], r["F_x"][-1], float(r["f_n"][-1].sum()))
        dev = max(abs(g - f) / abs(f) for g, f in zip(got, PAPER_FROZEN[key]))
        rows.append({"scenario": key, "max_rel_dev": dev, "seconds": r["seconds"]})
    return rows


# elastica case: a cantilever of L_FIXED pushed (base inserted along +x) against the
# frictionless outer wall of a 45 deg bend with 0.3 mm clearance; the wall is stiff
# (K_v = 1e10 N/m^1.5) so that it loads the tip alone; 0.8 mm of insertion bends the tip
# by ~30 deg.
ELASTICA = dict(alpha=45 * DEG, clearance=3e-4, K_v=1e10, travel=8e-4, steps=80)


def _elastica_case(n, EI, beam_stiffness, travel):
    c = ELASTICA
    l = L_FIXED / n
    R_c = 5e-4
    bend = Bend(L_FIXED - c["clearance"] / math.sin(c["alpha"]), c["alpha"], R_c + c["clearance"])
    values = {"catheter.link_length": l, "catheter.R_c": R_c, "vessel.R_v": bend.R_v,
              "vessel.alpha": bend.alpha, "vessel.x_bend": bend.x_bend, "vessel.K_v": c["K_v"],
              "vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0, "catheter.damping": 0.0,
              "v_proximal": 1e-3}
    if beam_stiffness:
        values["catheter.EI"] = EI
    else:
        values["catheter.K_c"] = EI / l
    p, u = model_params(values, n)
    steps = max(1, int(round(c["steps"] * travel / c["travel"])))
    r = run(p, u, travel / 1e-3, travel / 1e-3 / steps)
    return bend, r, l


def check_elastica(ns=NS, beam_stiffness=True, EI=EI_PAPER, travel=ELASTICA["travel"]) -> list[dict]:
    """Tip of the chain against the elastica under the chain's own contact forces (the
    forces it reports, along the normals and tangents computed here), per n. Error: the
    tip distance over the elastica's tip deflection."""
    rows = []
    for n in ns:
        bend, r, l = _elastica_case(n, EI, beam_stiffness, travel)
        q, f_n, f_t, x_b = r["q"][-1], r["f_n"][-1], r["f_t"][-1], r["x_b"][-1]
        pts = chain_points(x_b, q, l)
        on = np.nonzero(f_n > 0)[0]
        _, nrm, tan = bend.frame(pts[1:][on])
        F = -f_n[on, None] * nrm + f_t[on, None] * tan
        ref = elastica(EI, L_FIXED, (on + 1) * l, F, base=(x_b, 0.0))
        defl = float(np.hypot(ref[0] - x_b - L_FIXED, ref[1]))
        rows.append({"n": n, "tip_x_mm": 1e3 * r["tip"][-1, 0], "tip_y_mm": 1e3 * r["tip"][-1, 1],
                     "elastica_x_mm": 1e3 * ref[0], "elastica_y_mm": 1e3 * ref[1],
                     "tip_angle_deg": float(np.sum(q)) / DEG, "loaded_points": len(on),
                     "error": float(np.hypot(*(r["tip"][-1] - ref))) / defl})
    _orders(rows, "error")
    return rows


def _orders(rows, key):
    """Observed order log2(e_n / e_2n) between successive rows (n doubling)."""
    for a, b in zip(rows[:-1], rows[1:]):
        b[f"order_{key}"] = math.log(a[key] / b[key]) / math.log(b["n"] / a["n"])


def check_beam_force(ns=NS, beam_stiffness=True, EI=EI_PAPER, travel=2e-6) -> list[dict]:
    """Small deflection (2 um of insertion): the wall's transverse force on the tip
    against beam theory's 3 EI w / L^3 for the chain's own tip deflection w."""
    rows = []
    for n in ns:
        bend, r, l = _elastica_case(n, EI, beam_stiffness, travel)
        q, f_n, f_t, x_b = r["q"][-1], r["f_n"][-1], r["f_t"][-1], r["x_b"][-1]
        pts = chain_points(x_b, q, l)
        _, nrm, tan = bend.frame(pts[1:])
        F = (-f_n[:, None] * nrm + f_t[:, None] * tan).sum(axis=0)
        w = float(pts[-1, 1])
        # the wall's axial push P = -F_x softens the beam: w = Q L^3/3EI (1 + 2/5 P L^2/EI)
        column = 1 + 0.4 * (-F[0]) * L_FIXED ** 2 / EI
        rows.append({"n": n, "w_um": 1e6 * w, "F_y_mN": 1e3 * F[1],
                     "beam_mN": 1e3 * beam_tip_force(EI, L_FIXED, w),
                     "error": abs(F[1] / beam_tip_force(EI, L_FIXED, w) - 1),
                     "column_mN": 1e3 * beam_tip_force(EI, L_FIXED, w) / column,
                     "error_column": abs(F[1] * column / beam_tip_force(EI, L_FIXED, w) - 1)})
    return rows


def _bookkeeping(r, p, u, bend: Bend, joint_k, l_ref=None):
    """Energy terms over the samples of run r (J): base work W (trapezoidal), joint
    energy U_j, wall energy U_w, damping dissipation D_c = sum c_j dq^2 / h (the
    backward-Euler damping force times its displacement), friction dissipation D_f =
    -sum g (t . dp) (the friction force at the end of each step times the slip of the
    point it acts at: the link's end, or with line contact the link's slip by
    _line_slip), and the per-step slip (for the cone check)."""
    l = p.link_length
    pts = np.array([chain_points(x, q, l) for x, q in zip(r["x_b"], r["q"])])
    K = len(r["t"])
    U_j = 0.5 * np.sum(joint_k * (r["q"] - np.asarray(p.q0 or 0.0)) ** 2, axis=1)
    U_w = np.array([wall_energy(bend, pts[k], p.R_c, u.K_v, l_ref) for k in range(K)])
    dx = np.diff(r["x_b"])
    W = np.concatenate(([0.0], np.cumsum(0.5 * (r["F_x"][1:] + r["F_x"][:-1]) * dx)))
    dt = np.diff(r["t"])
    dq = np.diff(r["q"], axis=0)
    D_c = np.concatenate(([0.0], np.cumsum(p.damping * np.sum(dq ** 2, axis=1) / dt)))
    if l_ref is None:       # friction acts at the link ends
        tan = np.array([bend.frame(e)[2] for e in pts[1:, 1:]])
        slip = np.einsum("kij,kij->ki", tan, np.diff(pts[:, 1:], axis=0))
    else:                   # spread over each link by its normal force, along the wall there
        slip = np.array([_line_slip(bend, pts[k - 1], pts[k], p.R_c) for k in range(1, K)])
    D_f = np.concatenate(([0.0], np.cumsum(-np.sum(r["f_t"][1:] * slip, axis=1))))
    return dict(W=W, U_j=U_j, U_w=U_w, D_c=D_c, D_f=D_f, slip=slip)


L_REF = 1e-4   # m: contact.l_ref of the line-contact runs (the default, set explicitly)


def _insertion(values, n, h, fillet=0.0, line=False, t_end=0.4):
    """The paper insertion (values: a paper scenario's) with sub-step h (communication
    step h too), optionally filleted and with line contact. Returns p, u, the run, the
    bend as written here, and l_ref (None: point contact)."""
    values = dict(values)
    if fillet:
        values["vessel.fillet_radius"] = fillet
    if line:
        values.update({"contact.model": 2, "contact.l_ref": L_REF})
    p, u = model_params(values, n, max_substep=h)
    r = run(p, u, t_end, h)
    return p, u, r, Bend(p.x_bend, p.alpha, p.R_v, fillet), (L_REF if line else None)


def check_energy(hs=(1e-3, 5e-4, 2.5e-4), fillets=(0.0, 1e-3), friction=False, line=False,
                 set_name="ET", alpha_deg=15) -> list[dict]:
    """Insertion energy balance W = dU + D_c (+ D_f with friction), counted from the first
    step on (the straight initial chain is not in equilibrium where a fillet cuts into
    it). Residual r = W - dU - D_c - D_f at 0.4 s over W, and the largest one-step change
    of r (snaps at the kink)."""
    values = paper_values(set_name, alpha_deg)
    if not friction:
        values.update({"vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0,
                       "vessel.mu_s_slope": 0.0, "vessel.mu_d_slope": 0.0})
    rows = []
    for fil in fillets:
        for h in hs:
            p, u, r, bend, l_ref = _insertion(values, 20, h, fil, line)
            e = _bookkeeping(r, p, u, bend, p.K_c, l_ref)
            U = e["U_j"] + e["U_w"]
            res = (e["W"] - e["W"][1]) - (U - U[1]) - (e["D_c"] - e["D_c"][1])
            if friction:
                res -= e["D_f"] - e["D_f"][1]
            W = e["W"][-1] - e["W"][1]
            rows.append({"fillet_mm": 1e3 * fil, "h_ms": 1e3 * h, "W_uJ": 1e6 * W,
                         "U_uJ": 1e6 * (U[-1] - U[1]), "D_c_uJ": 1e6 * e["D_c"][-1],
                         "D_f_uJ": 1e6 * e["D_f"][-1], "residual_rel": float(res[-1] / W),
                         "max_jump_nJ": 1e9 * float(np.max(np.abs(np.diff(res[1:])))),
                         "friction_rel": (float(((e["W"][-1] - e["W"][1]) - (U[-1] - U[1])
                                                 - e["D_c"][-1]) / (e["D_f"][-1] - e["D_f"][1]) - 1)
                                          if friction else float("nan"))})
    return rows


def check_kink_snaps(h=1e-3) -> dict:
    """The frictionless ET 15 deg insertion at the kink: the times (s) of the one-step jumps
    of the energy residual above 1 nJ, of the joints (link ends) crossing the kink's
    bisector, and of proximal.F_x's drops (> 0.1 mN in a step)."""
    values = paper_values("ET", 15)
    values.update({"vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0})
    p, u, r, bend, _ = _insertion(values, 20, h)
    e = _bookkeeping(r, p, u, bend, p.K_c)
    inc = np.diff(e["W"] - e["U_j"] - e["U_w"] - e["D_c"])
    pts = np.array([chain_points(x, q, p.link_length) for x, q in zip(r["x_b"], r["q"])])
    side = (pts[:, 1:] - [p.x_bend, 0.0]) @ np.array([math.cos(p.alpha / 2), math.sin(p.alpha / 2)])
    crossing = np.nonzero(np.diff(np.sign(side), axis=0))[0]
    drops = np.nonzero(np.diff(r["F_x"]) < -1e-4)[0]
    t = r["t"]
    return {"jumps": t[np.nonzero(np.abs(inc) > 1e-9)[0] + 1].tolist(),
            "jump_nJ": (1e9 * inc[np.abs(inc) > 1e-9]).tolist(),
            "crossings": sorted(t[crossing + 1].tolist()),
            "drops": [(t[k + 1], r["F_x"][k], r["F_x"][k + 1]) for k in drops]}


def check_cone(set_name="EE", alpha_deg=15, fillet=0.0, h=1e-3, line=False) -> dict:
    """The friction cone at every contact point and step of a paper insertion:
    |f_t| <= mu_s |f_n| (mu at the contact angle computed here), and friction never
    does positive work (f_t . slip <= 0)."""
    values = paper_values(set_name, alpha_deg)
    p, u, r, bend, l_ref = _insertion(values, 20, h, fillet, line)
    e = _bookkeeping(r, p, u, bend, p.K_c, l_ref)
    pts = np.array([chain_points(x, q, p.link_length) for x, q in zip(r["x_b"], r["q"])])
    phi = np.cumsum(r["q"], axis=1)
    worst, sliding_at_mu_d, power = 0.0, [], 0.0
    for k in range(1, len(r["t"])):
        at = pts[k, 1:]
        if l_ref is not None:   # line contact: the friction acts at the centre of pressure
            frac = line_forces(bend, pts[k], p.R_c, u.K_v, l_ref)[1]
            at = pts[k, :-1] + frac[:, None] * np.diff(pts[k], axis=0)
        _, _, t = bend.frame(at)
        cos_th = np.abs(np.cos(phi[k]) * t[:, 0] + np.sin(phi[k]) * t[:, 1])
        th = np.arccos(np.minimum(cos_th, 1.0))
        mu_s = np.maximum(u.mu_s0 + u.mu_s_slope * th, 0.0)
        mu_d = np.minimum(np.maximum(u.mu_d0 + u.mu_d_slope * th, 0.0), mu_s)
        f_n, f_t = r["f_n"][k], r["f_t"][k]
        on = f_n > 0
        worst = max(worst, float(np.max(np.abs(f_t[on]) / (mu_s[on] * f_n[on]), initial=0.0)))
        power = max(power, float(np.max(f_t * e["slip"][k - 1] / np.maximum(f_n, 1e-300), initial=0.0)))
        kin = on & (np.abs(np.abs(f_t) - mu_d * f_n) <= 1e-9 * f_n)
        sliding_at_mu_d.append(kin.sum() / max(on.sum(), 1))
    return {"scenario": f"{set_name}_a{alpha_deg:02d}", "fillet_mm": 1e3 * fillet,
            "contact": "line" if line else "points",
            "max_ft_over_mu_s_fn": worst, "max_positive_work_m": power,
            "points_at_mu_d": float(np.mean(sliding_at_mu_d)), "samples": len(r["t"]) - 1}


def check_line_force(fillets=(0.0, 1e-3), n=20) -> list[dict]:
    """Line contact: the model's per-link normal force (contact.f_n) at 0.4 s of the paper
    ET 15 deg insertion against the integral of (K_v/l_ref) delta^1.5 along each link
    computed here (16 and 32 pieces per link: their difference is this side's error)."""
    rows = []
    for fil in fillets:
        p, u, r, bend, l_ref = _insertion(paper_values("ET", 15), n, 1e-3, fil, line=True)
        pts = chain_points(r["x_b"][-1], r["q"][-1], p.link_length)
        f16 = line_forces(bend, pts, p.R_c, u.K_v, l_ref, 16)[0]
        f32 = line_forces(bend, pts, p.R_c, u.K_v, l_ref, 32)[0]
        model = r["f_n"][-1]
        on = f32 > 0
        tot = float(f32.sum())
        rows.append({"fillet_mm": 1e3 * fil, "links_loaded": int(on.sum()),
                     "F_n_model_mN": 1e3 * float(model.sum()), "F_n_here_mN": 1e3 * tot,
                     "total_rel_diff": float(abs(model.sum() / tot - 1)),
                     "max_link_diff": float(np.max(np.abs(model - f32)) / tot),
                     "max_rel_diff": float(np.max(np.abs(model[on] / f32[on] - 1))),
                     "quadrature_here": float(np.max(np.abs(f16 - f32)) / tot)})
    return rows


# ---- convergence -----------------------------------------------------------------------
# the issue-13 scenario: ET, 15 deg, the paper's kink at 2 mm, 0.4 s, 2 mm of catheter
CONV_CASE = ("ET", 15)
CONV_VARIANTS = {
    "points, K_c": {},
    "points, EI": {"catheter.EI": EI_PAPER},
    "line, EI": {"contact.model": 2, "catheter.EI": EI_PAPER},
    "line, EI, 1 mm fillet": {"contact.model": 2, "catheter.EI": EI_PAPER,
                              "vessel.fillet_radius": 1e-3},
    "line, EI, frictionless": {"contact.model": 2, "catheter.EI": EI_PAPER,
                               "vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0},
}
TAIL = (0.3, 0.4)   # s: the window of the sawtooth measures (sawtooth())


def conv_values(n, extra) -> dict:
    values = paper_values(*CONV_CASE)
    values.update(extra)
    values["catheter.link_length"] = L_FIXED / n
    return values


def richardson(ns, f) -> dict:
    """Successive differences of f over doubling n, their ratios, the observed order and
    the Aitken-extrapolated limit from the last three; the last value's distance from
    that limit (relative)."""
    f = np.asarray(f, float)
    d = np.diff(f)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.abs(d[:-1] / d[1:])
    out = {"values": f.tolist(), "diffs": d.tolist(), "ratios": ratios.tolist(),
           "orders": (np.log2(ratios)).tolist()}
    if len(f) < 3:
        return {**out, "limit": math.nan, "last_from_limit": math.nan}
    den = d[-1] - d[-2]
    limit = f[-1] - d[-1] ** 2 / den if den != 0 else f[-1]
    out["limit"] = float(limit)
    out["last_from_limit"] = float(abs(f[-1] - limit) / abs(limit))
    return out


def sawtooth(t, F_x) -> dict:
    """proximal.F_x over TAIL: its largest one-sample drop (N) and its time mean (N); and
    the series over RIPPLE (for ripple())."""
    w = (t >= TAIL[0] - 1e-12) & (t <= TAIL[1] + 1e-12)
    r = (t >= RIPPLE[0] - 1e-12) & (t <= RIPPLE[1] + 1e-12)
    return {"drop": float(max(-np.min(np.diff(F_x[w])), 0.0)), "mean": float(np.mean(F_x[w])),
            "t": np.asarray(t)[r], "F_x": np.asarray(F_x)[r]}


RIPPLE = (0.1, 0.4)   # s: the window of ripple()


def ripple(a, b) -> dict:
    """F_x(n) - F_x(2n) over RIPPLE (series of sawtooth(), the same samples): its largest
    magnitude over the last 0.2 s (N), and the period of its strongest component after
    removing a quadratic trend (s; Hann-windowed spectrum)."""
    t, d = a["t"], a["F_x"] - b["F_x"]
    late = t >= RIPPLE[1] - 0.2 - 1e-12
    rest = d - np.polyval(np.polyfit(t, d, 2), t)
    spec = np.abs(np.fft.rfft(rest * np.hanning(rest.size)))
    freq = np.fft.rfftfreq(rest.size, float(np.mean(np.diff(t))))
    return {"max": float(np.max(np.abs(d[late]))), "period": float(1 / freq[1 + np.argmax(spec[1:])])}


def _convergence(variant, ns, ys, Fs, tails, secs) -> dict:
    return {"variant": variant, "ns": list(ns), "tip_y": richardson(ns, ys),
            "F_x": richardson(ns, Fs), "F_x_mean": richardson(ns, [c["mean"] for c in tails]),
            "drops": [c["drop"] for c in tails], "seconds": secs,
            "ripple": [ripple(a, b) for a, b in zip(tails, tails[1:])]}


def check_convergence_n(variant="line, EI", ns=NS) -> dict:
    """tip.y and proximal.F_x at 0.4 s of CONV_CASE per n at fixed length (library), and
    F_x's sawtooth over TAIL."""
    ys, Fs, tails, secs = [], [], [], []
    for n in ns:
        p, u = model_params(conv_values(n, CONV_VARIANTS[variant]), n)
        r = run(p, u, 0.4, 1e-3)
        ys.append(r["tip"][-1, 1]); Fs.append(r["F_x"][-1]); secs.append(r["seconds"])
        tails.append(sawtooth(r["t"], r["F_x"]))
    return _convergence(variant, ns, ys, Fs, tails, secs)


# the step-size study: max_substep matters where the damping's time scale c_j / K_c is
# not small against the step; with catheter.damping = 1e-4 N m s/rad it is 11 ms
STEP_CASE = {"catheter.damping": 1e-4}
HS = (2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)


def check_convergence_h(hs=HS, extra=None, dt=2e-3) -> dict:
    """tip.y and proximal.F_x at 0.4 s of the paper ET 15 deg run (n = 20) per implicit
    sub-step max_substep at a fixed communication step dt."""
    values = paper_values(*CONV_CASE)
    values.update(STEP_CASE if extra is None else extra)
    ys, Fs = [], []
    for h in hs:
        p, u = model_params(values, 20, max_substep=h)
        r = run(p, u, 0.4, dt)
        ys.append(r["tip"][-1, 1]); Fs.append(r["F_x"][-1])
    hs = list(hs)
    return {"hs": hs, "tip_y": richardson(hs, ys), "F_x": richardson(hs, Fs)}


def build_fmu(n: int, out_dir: Path) -> Path:
    """`python -m build_fmu --links n --out out_dir/cv_n.fmu` (rebuilt every call: the
    sources may have changed)."""
    import subprocess

    out = Path(out_dir) / f"cv_{n}.fmu"
    out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "build_fmu", "--links", str(n), "--out", str(out)],
                   check=True, capture_output=True, text=True)
    return out


def fmu_convergence(variant="line, EI", ns=NS, build_dir=Path("build"), fmu_for=None) -> dict:
    """check_convergence_n through FMUs built per n (fmpy, 1 ms communication step),
    and the FMU's end values against the library's (relative). fmu_for(n): an FMU with n
    links already built (the tests' session builds); default: build_fmu into build_dir."""
    import tempfile

    from . import simulate

    ys, Fs, tails, secs = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="harness_validation_") as tmp:
        for n in ns:
            values = conv_values(n, CONV_VARIANTS[variant])
            v = values.pop("v_proximal")
            job = {"name": f"n{n}", "start_values": values,
                   "inputs": {"time": [0.0, 0.4], "v_proximal": [v, v]}, "stop_time": 0.4,
                   "output_interval": 1e-3, "outputs": ["tip.y", "proximal.F_x"],
                   "csv": str(Path(tmp) / f"n{n}.csv")}
            fmu = fmu_for(n) if fmu_for else build_fmu(n, build_dir)
            rep = simulate.simulate(fmu, [job], 1, progress=False)[job["name"]]
            if not rep["ok"]:
                raise simulate.SimulationError(f"n = {n}: {rep['error']}")
            res = simulate.read_result(rep["csv"])
            ys.append(float(res["tip.y"][-1])); Fs.append(float(res["proximal.F_x"][-1]))
            tails.append(sawtooth(res["time"], res["proximal.F_x"]))
            secs.append(rep["seconds"])
    return _convergence(variant, ns, ys, Fs, tails, secs)


def done_when(conv: dict, quantities=("tip_y", "F_x")) -> list[tuple]:
    """Issue 13's criterion on a convergence study: (quantity, smallest ratio of successive
    differences (>= 1.7), n = max's distance from the extrapolated limit (<= 5 %), holds)."""
    out = []
    for q in quantities:
        r = conv[q]
        ok = min(r["ratios"]) >= 1.7 and r["last_from_limit"] <= 0.05
        out.append((q, min(r["ratios"]), r["last_from_limit"], ok))
    return out


# ---- command ---------------------------------------------------------------------------
def _fmt(x, d=4):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{d}g}"


def _table(head, rows) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head),
            *("| " + " | ".join(map(str, r)) + " |" for r in rows), ""]


QUANTITY = {"tip_y": "tip.y (mm)", "F_x": "proximal.F_x (mN)",
            "F_x_mean": "proximal.F_x, mean over 0.3-0.4 s (mN)"}


def _conv_rows(c):
    rows = []
    for q, s in (("tip_y", 1e3), ("F_x", 1e3), ("F_x_mean", 1e3)):
        r = c[q]
        rows.append((QUANTITY[q], *(f"{s * v:.6g}" for v in r["values"]),
                     " / ".join(f"{x:.3g}" for x in r["ratios"]),
                     " / ".join(f"{x:.2f}" for x in r["orders"]),
                     f"{s * r['limit']:.6g}", f"{100 * r['last_from_limit']:.2f} %"))
    return rows


def _conv_table(c) -> list[str]:
    rows = _conv_rows(c)
    rows.append(("largest one-step drop of proximal.F_x over 0.3-0.4 s (mN)",
                 *(f"{1e3 * d:.3g}" for d in c["drops"]), "", "", "", ""))
    rip = [r["max"] for r in c["ripple"]]
    rows.append(("largest \\|F_x(n/2) − F_x(n)\\| over 0.2-0.4 s (mN)", "",
                 *(f"{1e3 * x:.3g}" for x in rip),
                 " / ".join(f"{x / y:.3g}" for x, y in zip(rip, rip[1:])), "", "", ""))
    rows.append(("strongest period of F_x(n/2) − F_x(n) (ms)", "",
                 *(f"{1e3 * r['period']:.3g}" for r in c["ripple"]), "", "", "", ""))
    return _table(["quantity", *(f"n = {n}" for n in c["ns"]), "difference ratios",
                   "observed orders", "extrapolated", f"n = {c['ns'][-1]} from limit"], rows)


def plot_convergence(elastica_rows: dict, convs: dict, path: Path) -> None:
    """(a) the elastica tip error per n; (b) |successive differences| of tip.y and
    proximal.F_x (relative to the last value) per n, each variant (log-log); one key below."""
    from matplotlib import ticker

    from . import plotstyle

    plt = plotstyle.pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(plotstyle.PAGE_WIDTH, 4.6), layout="constrained")
    for i, (label, rows) in enumerate(elastica_rows.items()):
        a.loglog([r["n"] for r in rows], [100 * r["error"] for r in rows], label=label,
                 **plotstyle.series(i))
    a.set(xlabel="n (links over 2 mm)", ylabel="tip error vs elastica (%)",
          title="large deflection (~30°)")
    a.legend(loc="lower left")
    # colour: the variant; line and marker: the quantity (10 series, 8 styles)
    for k, (v, c) in enumerate(convs.items()):
        for j, q in enumerate(("tip_y", "F_x")):
            d = np.abs(c[q]["diffs"]) / abs(c[q]["values"][-1])
            b.loglog(c["ns"][1:], 100 * d, label=f"{v}: {QUANTITY[q].split(' ')[0]}",
                     **{**plotstyle.series(j), "color": plotstyle.COLORS[k]})
    b.set(xlabel="n", ylabel="|f(n) − f(n/2)| / |f(160)| (%)",
          title="paper ET 15°, 2 mm: successive differences")
    for ax in (a, b):
        ax.xaxis.set_major_locator(ticker.FixedLocator([20, 40, 80, 160]))
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_locator(ticker.NullLocator())
        plotstyle.log_ticks(ax, "y")
    plotstyle.letter_panels((a, b))
    plotstyle.key_below(fig, (b,), ncol=2)
    plotstyle.save(fig, path, strict=True)


def _defaults_section() -> list[str]:
    """The defaults against the paper scenarios' frozen end state (a regression check)."""
    L = []
    rows = check_paper_defaults()
    worst = max(r["max_rel_dev"] for r in rows)
    L += ["## 1. The defaults reproduce the paper numbers (regression check)", "",
          "All 24 paper scenarios (models/scenarios/paper_*.json, 0.4 s, 1 ms steps, "
          "library) against their end state frozen before issue 13's physics "
          "(`PAPER_FROZEN`, commit b4bc7dd): tip.x, tip.y, proximal.F_x, contact.F_n. "
          "This is a regression check (the frozen numbers came from the model), not a "
          "validation.", "",
          f"Largest relative deviation over the 96 numbers: **{worst:.3g}** "
          f"(criterion 1e-12: {'holds' if worst <= 1e-12 else 'does not hold'}).", ""]
    return L


def _elastica_section() -> tuple[list[str], dict]:
    """Large deflection against the elastica; returns (lines, {variant: rows})."""
    L = []
    L += ["## 2. Large deflection: the elastica", "",
          f"A {L_FIXED * 1e3:g} mm cantilever (EI = {EI_PAPER:g} N m^2) is pushed 0.8 mm "
          "(base inserted along +x) against the frictionless outer wall of a 45° bend "
          "with 0.3 mm clearance and a stiff wall (K_v = 1e10 N/m^1.5), so that the wall "
          "loads only the tip and bends it by ~30°. The chain's reported contact forces, "
          "along the wall normals computed here, are applied as dead loads to the "
          "elastica (EI θ' = M, M' = −t × F, θ(0) = 0, M(L) = 0; shooting with DOP853 at "
          "rtol 1e-12). Error: distance between the tips over the elastica's tip "
          "deflection.", ""]
    ela = {}
    for label, beam in (("joint stiffness catheter.K_c = EI/l per joint (the paper's)", False),
                        ("catheter.EI", True)):
        rows = ela["catheter.EI" if beam else "K_c = EI/l"] = check_elastica(beam_stiffness=beam)
        L += [f"**{label}**", ""]
        L += _table(["n", "tip (mm)", "elastica tip (mm)", "tip angle (°)", "loaded points",
                     "error", "observed order"],
                    [(r["n"], f"({r['tip_x_mm']:.5f}, {r['tip_y_mm']:.5f})",
                      f"({r['elastica_x_mm']:.5f}, {r['elastica_y_mm']:.5f})",
                      f"{r['tip_angle_deg']:.2f}", r["loaded_points"], f"{100 * r['error']:.3f} %",
                      _fmt(r.get("order_error"), 3)) for r in rows])
    return L, ela


def _beam_section() -> list[str]:
    """Small deflection: the wall force against beam theory."""
    L = []
    L += ["## 3. Small deflection: the wall force against beam theory", "",
          "The same case after 2 µm of insertion: the transverse wall force on the chain "
          "against 3 EI w / L^3 for the chain's own tip deflection w, and against the same "
          "with the first beam-column term for the wall's axial push P = −F_x "
          "(w = Q L³/3EI · (1 + (2/5) P L²/EI)).", ""]
    for label, beam in (("catheter.K_c = EI/l", False), ("catheter.EI", True)):
        rows = check_beam_force(beam_stiffness=beam)
        L += [f"**{label}**", ""]
        L += _table(["n", "w (µm)", "F_y (mN)", "3 EI w / L^3 (mN)", "error",
                     "with the axial push (mN)", "error"],
                    [(r["n"], f"{r['w_um']:.4f}", f"{r['F_y_mN']:.5f}", f"{r['beam_mN']:.5f}",
                      f"{100 * r['error']:.3f} %", f"{r['column_mN']:.5f}",
                      f"{100 * r['error_column']:.3f} %") for r in rows])
    return L


def _energy_section() -> list[str]:
    """The energy balance of a frictionless insertion, and the kink's jumps."""
    L = []
    L += ["## 4. Energy balance of a frictionless insertion", "",
          "Paper ET 15° (n = 20, R_v = R_c, 0.4 s) with μ = 0: base work W = ∫ F_x dx_b "
          "(trapezoidal over the samples) against the change of the stored energy "
          "U = Σ ½ K_c q² + Σ (2/5) K_v δ^2.5 (δ from the geometry computed here) plus "
          "the damping's dissipation Σ c_j Δq²/h, counted from the first step (with a "
          "fillet, the straight initial chain already cuts into the wall and is not in "
          "equilibrium). Communication step = sub-step = h.", ""]
    energy_head = ["fillet (mm)", "h (ms)", "W (µJ)", "ΔU (µJ)", "damping (µJ)",
                   "(W − ΔU − D)/W", "largest one-step jump (nJ)"]
    e_rows = lambda rows: [(f"{r['fillet_mm']:g}", f"{r['h_ms']:g}", f"{r['W_uJ']:.5f}",  # noqa: E731
                            f"{r['U_uJ']:.5f}", f"{r['D_c_uJ']:.3g}",
                            f"{r['residual_rel']:.3g}", f"{r['max_jump_nJ']:.3g}") for r in rows]
    L += ["**point contact (contact.model = 1)**", ""]
    L += _table(energy_head, e_rows(check_energy()))
    L += [f"**line contact (contact.model = 2, contact.l_ref = {L_REF:g} m)**: the wall "
          "energy is the integral of (2/5)(K_v/l_ref) δ(s)^2.5 along each link "
          "(Gauss-Legendre, 16 × 8 nodes per link).", ""]
    line_rows = check_energy(line=True)
    L += _table(energy_head, e_rows(line_rows))
    snaps = check_kink_snaps()
    L += ["At the kink the residual carries one-step jumps where a joint passes the kink: "
          "at h = 1 ms (point contact) the residual jumps by "
          + ", ".join(f"{j:.3g} nJ at {t:.3g} s" for t, j in zip(snaps["jumps"], snaps["jump_nJ"]))
          + "; joints cross the kink's bisector at "
          + ", ".join(f"{t:.3g}" for t in snaps["crossings"]) + " s; and proximal.F_x drops "
          + ", ".join(f"{1e3 * a:.3g} → {1e3 * b:.3g} mN at {t:.3g} s" for t, a, b in snaps["drops"])
          + ". The jumps halve with h (table), as does the residual. The fillet removes "
          "them; with point contact its residual falls at about second order in h.", ""]
    kink_line = [r for r in line_rows if r["fillet_mm"] == 0][-1]
    L += ["With line contact the residual levels off, at "
          f"{abs(kink_line['residual_rel']):.2g} of W at the kink and "
          f"{abs(line_rows[-1]['residual_rel']):.2g} with the fillet: the work is done against the "
          "model's quadrature of the wall energy, the energy here is the 128-node "
          "one (their forces differ by a similar amount, section 6's last table).", ""]
    return L


def _friction_work_section() -> list[str]:
    """Friction work against the dissipation."""
    L = []
    rows = check_energy(friction=True)
    rows += [{**r, "fillet_mm": f"{r['fillet_mm']:g}, line"}
             for r in check_energy(friction=True, line=True)]
    L += ["## 5. Friction work = dissipation", "",
          "The same insertions with ET's friction (μ_s = 0.08, μ_d = 0.04): the friction "
          "dissipation D_f = −Σ f_t (t · Δp) (the model's friction force at the end of each "
          "step times the point's slip along the wall tangent computed here) against "
          "W − ΔU − D_c.", ""]
    L += _table(["fillet (mm)", "h (ms)", "W (µJ)", "ΔU (µJ)", "D_f (µJ)",
                 "(W − ΔU − D_c)/D_f − 1"],
                [(r["fillet_mm"] if isinstance(r["fillet_mm"], str) else f"{r['fillet_mm']:g}",
                  f"{r['h_ms']:g}", f"{r['W_uJ']:.5f}", f"{r['U_uJ']:.5f}",
                  f"{r['D_f_uJ']:.5f}", f"{r['friction_rel']:.3g}") for r in rows])
    L += ["With line contact each link's friction is spread over the link by its normal "
          "force per length, along the wall tangent at each point (as the model does): the "
          "slip is the mean over the link of its points' tangential displacement weighted by "
          "δ(s)^1.5, computed here with 128 nodes per link.", ""]
    return L


def _cone_section() -> list[str]:
    """The friction cone, and line contact's force integral."""
    L = []
    rows = [check_cone("EE", 15), check_cone("EE", 15, fillet=1e-3), check_cone("ET", 25),
            check_cone("TE", 25)]
    rows += [check_cone("ET", 15, line=True), check_cone("EE", 15, fillet=1e-3, line=True),
             check_cone("TE", 25, fillet=1e-3, line=True), check_cone("EE", 15, line=True)]
    L += ["## 6. The friction cone", "",
          "Every contact point at every step of paper insertions: |f_t| ≤ μ_s(θ) |f_n| with "
          "θ the contact angle computed here, and f_t · slip ≤ 0 (friction never does "
          "positive work).", ""]
    caveat = ("" if rows[-1]["max_ft_over_mu_s_fn"] <= 1 + 1e-9 else
              " The model takes θ at its own centre of pressure (fewer nodes): at the kink's "
              "vertex, where the wall tangent turns by α within a link, the two differ, so "
              "the last row (EE at the kink) compares the model's friction with a μ_s at a "
              "different angle (with a fillet or a constant μ the ratio stays ≤ 1).")
    L += ["With line contact the friction acts at each link's centre of pressure, and an "
          "angle-dependent μ (EE, TE) is evaluated there; θ is computed here at this "
          "side's centre of pressure (128 nodes per link)." + caveat, ""]
    L += _table(["scenario", "contact", "fillet (mm)", "steps", "max |f_t| / (μ_s |f_n|)",
                 "max f_t · slip / |f_n| (m)", "points at μ_d |f_n| (mean share)"],
                [(r["scenario"], r["contact"], f"{r['fillet_mm']:g}", r["samples"],
                  f"{r['max_ft_over_mu_s_fn']:.6g}", f"{r['max_positive_work_m']:.3g}",
                  f"{r['points_at_mu_d']:.3g}") for r in rows])

    rows = check_line_force()
    L += ["**Line contact's force integral.** The model's per-link normal force at 0.4 s "
          "(paper ET 15°, n = 20) against the integral of (K_v/l_ref) δ(s)^1.5 along "
          "each link computed here (16 and 32 Gauss pieces per link; their difference "
          "is this side's quadrature error).", ""]
    L += _table(["fillet (mm)", "links loaded", "Σ f_n model (mN)", "Σ f_n here (mN)",
                 "Σ difference", "largest per-link difference / Σ f_n",
                 "largest per-link relative difference", "quadrature error here / Σ f_n"],
                [(f"{r['fillet_mm']:g}", r["links_loaded"], f"{r['F_n_model_mN']:.6g}",
                  f"{r['F_n_here_mN']:.6g}", f"{r['total_rel_diff']:.2g}",
                  f"{r['max_link_diff']:.2g}", f"{r['max_rel_diff']:.2g}",
                  f"{r['quadrature_here']:.2g}") for r in rows])
    L += ["The model integrates with its own few Gauss-Legendre nodes per link "
          "(catheter_physics/forces.py); its largest relative errors are on the lightly "
          "loaded links where the chain crosses the centerline (with R_v = R_c, δ(s) has "
          "a corner there, so δ^1.5 is not smooth).", ""]
    return L


def _convergence_n_section(out: Path, ela: dict) -> tuple[list[str], dict]:
    """Convergence in n (library) and the convergence figure; returns (lines, {variant: study})."""
    L = []
    L += ["## 7. Convergence in the number of links", "",
          f"Paper ET 15° (the kink at 2 mm, 0.4 s) at a fixed length of {L_FIXED * 1e3:g} mm: "
          "link_length = 2 mm / n. Differences of successive values, the ratio of "
          "successive differences (≥ 1.7 per doubling is issue 13's criterion), the observed "
          "order log2(ratio), and the Aitken extrapolation from the last three values.", ""]
    convs = {}
    for v in CONV_VARIANTS:
        convs[v] = check_convergence_n(v)
        L += [f"**{v}** (library)", ""] + _conv_table(convs[v])

    figs = out.with_suffix("")
    plot_convergence(ela, convs, figs / "convergence")
    L += [f"![convergence]({figs.name}/convergence.png)", ""]
    return L, convs


def _fmu_section(convs: dict, build_dir: Path) -> list[str]:
    """Issue 13's criterion through the FMU, and what the numbers say."""
    L = []
    L += ["## 8. Issue 13's criterion through the FMU", ""]
    L += ["Paper ET 15°, 0.4 s, 2 mm: contact.model = 2, catheter.EI = 8.9e-7 N m^2, "
          "catheter.link_length = 2 mm / n, FMUs built with `python -m build_fmu --links N "
          "--out build/cv_N.fmu`, run with fmpy at 1 ms. Criterion: successive "
          "differences shrink ≥ 1.7× per doubling and n = 160 lies within 5 % of the "
          "extrapolated limit.", ""]
    verdict = lambda ok: "holds" if ok else "**does not hold**"  # noqa: E731
    fmu = {}
    for v in ("line, EI", "line, EI, 1 mm fillet"):
        c = fmu[v] = fmu_convergence(v, build_dir=build_dir)
        lib = convs[v]
        agree = max(abs(x / y - 1) for q in ("tip_y", "F_x")
                    for x, y in zip(c[q]["values"], lib[q]["values"]))
        label = "line, EI at the paper's kink (the issue's case)" if v == "line, EI" else v
        L += [f"**{label}**", ""]
        L += _conv_table(c)
        L += _table(["quantity", "smallest difference ratio (≥ 1.7)",
                     "n = 160 from the limit (≤ 5 %)", "verdict"],
                    [(QUANTITY[q], f"{r:.3g}", f"{100 * d:.3g} %", verdict(ok))
                     for q, r, d, ok in done_when(c, ("tip_y", "F_x", "F_x_mean"))])
        L += [f"FMU against library, largest relative difference of the end values: "
              f"{agree:.2g}.", ""]
    k, f = fmu["line, EI"], fmu["line, EI, 1 mm fillet"]
    free = convs["line, EI, frictionless"]
    v_ins = conv_values(20, {})["v_proximal"]
    spread = lambda c, q: (max(c[q]["values"]) - min(c[q]["values"])) / abs(c[q]["values"][-1])  # noqa: E731
    L += ["What the numbers say. At the kink, the largest one-step drop of proximal.F_x "
          "over 0.3-0.4 s is " + " / ".join(f"{1e3 * d:.3g}" for d in k["drops"])
          + " mN for n = " + "/".join(map(str, k["ns"])) + "; with the 1 mm fillet "
          + " / ".join(f"{1e3 * d:.3g}" for d in f["drops"]) + " mN. Over n = 20..160 "
          f"tip.y varies by {100 * spread(k, 'tip_y'):.2g} % and proximal.F_x by "
          f"{100 * spread(k, 'F_x'):.2g} % at the kink ({100 * spread(f, 'tip_y'):.2g} % "
          f"and {100 * spread(f, 'F_x'):.2g} % with the fillet).", "",
          "Why proximal.F_x at 0.4 s misses the criterion: its differences over n are a "
          "ripple in time, not a trend. F_x(n/2) − F_x(n) oscillates with the period l/v "
          "of the coarser chain (strongest period " + " / ".join(
              f"{1e3 * r['period']:.3g}" for r in k["ripple"]) + " ms for n = "
          + "/".join(map(str, k["ns"][1:])) + ", against l/v = " + " / ".join(
              f"{1e3 * L_FIXED / (m * v_ins):.3g}" for m in k["ns"][:-1]) + " ms): the chain "
          "of rigid links repeats its configuration in the bend each time it advances one "
          "link. Its largest amplitude over 0.2-0.4 s shrinks " + " / ".join(
              f"{x['max'] / y['max']:.3g}" for x, y in zip(k["ripple"], k["ripple"][1:]))
          + "× per doubling at the kink (" + " / ".join(
              f"{x['max'] / y['max']:.3g}" for x, y in zip(f["ripple"], f["ripple"][1:]))
          + "× with the fillet, whose strongest period is shorter, " + " / ".join(
              f"{1e3 * r['period']:.3g}" for r in f["ripple"]) + " ms, still halving with "
          "l: not traced further), and frictionless it is as large at n = 20 ("
          f"{1e3 * free['ripple'][0]['max']:.3g} mN against {1e3 * k['ripple'][0]['max']:.3g} mN "
          "with friction; section 7): it belongs to the chain, not to the friction. One "
          "sample at 0.4 s falls at an arbitrary phase of it, so there the ratio of "
          "successive differences measures the phase as much as the convergence; the "
          "time mean over 0.3-0.4 s, which averages the ripple, converges at order 2. The "
          "verdicts above apply the criterion as written. (Friction is spread over each "
          "link's nodes along their own tangents, catheter_physics/forces.py; applied at the "
          "centre of pressure along one tangent, as before, the ripple at the kink shrank "
          "only 2.9 / 2.6× per doubling: measured with the library, not rerun here.)", ""]
    return L


def _step_section() -> list[str]:
    """Convergence in the step size."""
    L = []
    L += ["## 9. Convergence in the step size", "",
          "The implicit solver sub-steps at Params.max_substep; here that is varied at a "
          "fixed 2 ms communication step, n = 20, paper ET 15°. In the paper scenario "
          "(catheter.damping = 1e-8) the step hardly matters: the quasi-static equilibrium "
          "does not depend on it, only the tiny damping term. With catheter.damping = "
          "1e-4 N m s/rad (time scale c_j/K_c = 11 ms) it does.", ""]
    for label, extra in (("paper scenario (damping 1e-8)", {}),
                         ("catheter.damping = 1e-4", STEP_CASE)):
        c = check_convergence_h(HS[1:] + (HS[-1] / 2,), extra)
        L += [f"**{label}**", ""]
        L += _table(["quantity", *(f"h = {1e3 * h:g} ms" for h in c["hs"]),
                     "difference ratios", "observed orders", "extrapolated"],
                    [(QUANTITY[q], *(f"{1e3 * v:.10g}" for v in c[q]["values"]),
                      " / ".join(f"{x:.3g}" for x in c[q]["ratios"]),
                      " / ".join(f"{x:.2f}" for x in c[q]["orders"]),
                      f"{1e3 * c[q]['limit']:.10g}")
                     for q in ("tip_y", "F_x")])
    return L


def _intro() -> list[str]:
    return ["# Validation: the model against classical mechanics",
            "",
            "Generated by `python -m harness validation --out docs/validation.md` "
            "(harness/validation.py). The references (elastica, beam theory, energy and "
            "friction bookkeeping, the wall's geometry, the chain's positions) are written in "
            "that module, independently of `catheter_physics`, which is only run through its "
            "public API (`build_model`, `step`, `outputs`). Every number below is measured in "
            "this run. The same checks, on fewer cases, are the tests in "
            "`tests/test_validation.py`.", ""]


def report(out: Path, build_dir: Path) -> str:
    """Write the validation report `out` (and its figure beside it): one function per
    section, in order."""
    t0 = time.perf_counter()
    L = _intro() + _defaults_section()
    ela_lines, ela = _elastica_section()
    L += ela_lines + _beam_section() + _energy_section() + _friction_work_section()
    L += _cone_section()
    conv_lines, convs = _convergence_n_section(out, ela)
    L += conv_lines + _fmu_section(convs, build_dir) + _step_section()
    L += ["## Run", "", f"{time.perf_counter() - t0:.0f} s wall time.", ""]
    text = "\n".join(L)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text
