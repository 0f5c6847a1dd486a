"""Stage 2a, geometry: vessel centerlines and nearest-point queries (docs/model.md §3).

A centerline is a chain of primitives (straight segments, circular arcs) from the
proximal end on. Its first and last segments continue as unbounded straight rays, so
every point has a nearest centerline point and a finite penetration. The radius is
constant or a table R_v(s) over the centerline's arclength s, which is 0 at x = 0 for the
bends (the insertion point) and at the first given point for a polyline. The modelled
part of the centerline is the arclength range [s_lo, s_hi]: a polyline's given points
(and a radius table's range); a point whose nearest centerline point lies outside it is
"beyond the end" (the rays extrapolate the data: model.outputs counts such points). The
bends' two straight legs are themselves unbounded, so only a radius table limits them.
All lengths m, angles rad.
"""
import csv
import math
from dataclasses import dataclass

import numpy as np

from .errors import ModelError

SIGN_TIE = 1e-300   # added to a sign test: a tie (0) counts as positive
FAR = 1.0  # m: length of the end segments' direction vectors (the rays are unbounded)


@dataclass(frozen=True)
class Centerline:
    seg_a: np.ndarray      # (ms, 2) segment starts
    seg_d: np.ndarray      # (ms, 2) segment vectors (end - start)
    seg_s0: np.ndarray     # (ms,) arclength at the start
    arc_c: np.ndarray      # (ma, 2) centres
    arc_r: np.ndarray      # (ma,) radii
    arc_a0: np.ndarray     # (ma,) polar angle of the start point about the centre
    arc_sweep: np.ndarray  # (ma,) signed swept angle (+ counter-clockwise)
    arc_s0: np.ndarray     # (ma,) arclength at the start
    arc_sl: np.ndarray     # (ma,) arclength per radian of sweep (r; a rounded polyline
                           # corner keeps the polyline's arclength: 2 d / |sweep|)
    radius_s: np.ndarray   # (k,) table arclengths (empty: constant R_v)
    radius_R: np.ndarray   # (k,) table radii
    s_lo: float            # modelled arclength range, m (module docstring)
    s_hi: float


def _build(pieces, R_v_table=(), s_start=0.0, s_range=(-math.inf, math.inf)):
    """pieces: ('seg', a, b) and ('arc', c, r, a0, sweep) in order along the centerline;
    s_start is the arclength at the first piece's start, s_range the modelled range
    (narrowed to a radius table's)."""
    segs, arcs, s = [], [], s_start
    for pc in pieces:
        if pc[0] == "seg":
            a, b = np.asarray(pc[1], float), np.asarray(pc[2], float)
            segs.append((a, b - a, s))
            s += float(np.hypot(*(b - a)))
        else:
            _, c, r, a0, sw = pc[:5]
            length = pc[5] if len(pc) > 5 else abs(sw) * r
            arcs.append((np.asarray(c, float), r, a0, sw, s, length / abs(sw)))
            s += length
    tab = np.asarray(R_v_table, float).reshape(-1, 2)
    col = lambda rows, i: np.array([r[i] for r in rows]) if rows else np.zeros((0,) if i else (0, 2))
    return Centerline(
        seg_a=np.array([x[0] for x in segs]).reshape(-1, 2), seg_d=np.array([x[1] for x in segs]).reshape(-1, 2),
        seg_s0=np.array([x[2] for x in segs]),
        arc_c=np.array([x[0] for x in arcs]).reshape(-1, 2), arc_r=col(arcs, 1), arc_a0=col(arcs, 2),
        arc_sweep=col(arcs, 3), arc_s0=col(arcs, 4), arc_sl=col(arcs, 5),
        radius_s=tab[:, 0].copy(), radius_R=tab[:, 1].copy(),
        s_lo=max(s_range[0], float(tab[:, 0].min())) if tab.size else s_range[0],
        s_hi=min(s_range[1], float(tab[:, 0].max())) if tab.size else s_range[1])


def bend(x_bend, alpha, radius_table=()):
    """docs/model.md §3 'bend': along +x to (x_bend, 0), then straight at angle alpha (a kink)."""
    B = np.array([x_bend, 0.0])
    return _build([("seg", (x_bend - FAR, 0.0), B),
                   ("seg", B, B + FAR * np.array([math.cos(alpha), math.sin(alpha)]))],
                  radius_table, x_bend - FAR)


def arc_bend(x_bend, alpha, fillet_radius, radius_table=()):
    """The bend with its kink rounded by a circular arc of radius fillet_radius (tangent
    to both straight parts), so the centreline turns smoothly by alpha."""
    if fillet_radius <= 0:
        raise ModelError("vessel.fillet_radius", fillet_radius, "must be > 0 for an arc bend")
    if alpha == 0:
        return bend(x_bend, alpha, radius_table)
    sg = math.copysign(1.0, alpha)
    d = fillet_radius * math.tan(abs(alpha) / 2)
    t0 = np.array([x_bend - d, 0.0])
    e = np.array([math.cos(alpha), math.sin(alpha)])
    t1 = np.array([x_bend, 0.0]) + d * e
    c = t0 + np.array([0.0, sg * fillet_radius])
    return _build([("seg", t0 - (FAR, 0.0), t0),
                   ("arc", c, fillet_radius, -sg * math.pi / 2, alpha),
                   ("seg", t1, t1 + FAR * e)], radius_table, t0[0] - FAR)


def polyline(points, radius_table=(), fillet_radius=0.0):
    """Straight segments through `points` ((k, 2), m); the end segments continue as rays.
    fillet_radius > 0 rounds each corner by a circular arc of that radius tangent to both
    segments (tangent length d = r tan(turn/2)); the arclength s stays the polyline's (on
    a rounded corner it runs evenly with the angle from s_V - d to s_V + d), so a radius
    table given at the points keeps its meaning."""
    P = np.asarray(points, float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 2:
        raise ModelError("vessel.polyline", P.shape, "needs at least 2 points (x, y)")
    d = np.diff(P, axis=0)
    L = np.hypot(d[:, 0], d[:, 1])
    if np.any(L <= 0) or not np.all(np.isfinite(P)):
        raise ModelError("vessel.polyline", P.tolist(), "points must be finite and distinct")
    e = d / L[:, None]
    turn = np.arctan2(e[:-1, 0] * e[1:, 1] - e[:-1, 1] * e[1:, 0], np.einsum("ij,ij->i", e[:-1], e[1:]))
    tan_len = fillet_radius * np.tan(np.abs(turn) / 2)                    # per corner, m
    room = L - np.concatenate(([0.0], tan_len)) - np.concatenate((tan_len, [0.0]))
    if fillet_radius > 0 and np.any(room < 0):
        i = int(np.argmin(room))
        raise ModelError("vessel.fillet_radius", fillet_radius, f"the rounded corners overlap on "
                         f"segment {i + 1} of the polyline ({L[i]:.6g} m long): use a smaller radius")
    start = P[0] - FAR * e[0]
    pieces = []
    for i in range(len(P) - 2):
        if fillet_radius == 0 or turn[i] == 0:
            pieces.append(("seg", start, P[i + 1]))
            start = P[i + 1]
            continue
        t_in, t_out = P[i + 1] - tan_len[i] * e[i], P[i + 1] + tan_len[i] * e[i + 1]
        sg = math.copysign(1.0, turn[i])
        c = t_in + sg * fillet_radius * np.array([-e[i, 1], e[i, 0]])
        pieces.append(("seg", start, t_in))
        pieces.append(("arc", c, fillet_radius, math.atan2(*(t_in - c)[::-1]), float(turn[i]), 2 * tan_len[i]))
        start = t_out
    pieces.append(("seg", start, P[-1] + FAR * e[-1]))
    return _build(pieces, radius_table, -FAR, (0.0, float(L.sum())))


def load_polyline_csv(path):
    """Read a vessel CSV with columns x_m, y_m and optionally R_v_m (radius at each point).

    Returns (points (k, 2), radius_table ((s, R_v), ...) or ())."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for col in ("x_m", "y_m"):
        if not rows or col not in rows[0]:
            raise ModelError("vessel.csv", str(path), f"missing column {col!r}")
    P = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    if "R_v_m" not in rows[0]:
        return P, ()
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(P, axis=0).T))))
    return P, tuple(zip(s, (float(r["R_v_m"]) for r in rows)))


def radius(cl: Centerline, s, R_v):
    """Vessel radius at arclength s (m): the table if given, else the constant R_v."""
    if cl.radius_s.size == 0:
        return np.full_like(s, R_v)
    return np.interp(s, cl.radius_s, cl.radius_R)


def radius_slope(cl: Centerline, s):
    """dR_v/ds at arclength s: the table's slope (piecewise linear; 0 outside it)."""
    if cl.radius_s.size < 2:
        return np.zeros_like(s)
    i = np.clip(np.searchsorted(cl.radius_s, s, side="right"), 1, cl.radius_s.size - 1)
    k = np.diff(cl.radius_R) / np.diff(cl.radius_s)
    return np.where((s >= cl.radius_s[0]) & (s <= cl.radius_s[-1]), k[i - 1], 0.0)


def nearest(cl: Centerline, P, rate=False):
    """Nearest centerline points of P (n, 2).

    Returns c (n, 2) the nearest points, s (n,) their arclength, t (n, 2) the unit forward
    tangent of the wall there, and inv_rho (n,) the rate (1/m) at which the direction
    (P - c)/|P - c| turns per unit tangential motion of P: 0 on a straight segment or
    ray, 1/|P - C| on an arc of centre C, 1/|P - c| where c is a vertex (a kink), whose
    wall tangent is taken perpendicular to P - c.
    """
    best = np.full(P.shape[0], np.inf)
    c = np.zeros_like(P); s = np.zeros(P.shape[0]); t = np.zeros_like(P); inv_rho = np.zeros(P.shape[0])
    s_rate = np.ones(P.shape[0])
    if cl.seg_a.size:
        L2 = np.einsum("ij,ij->i", cl.seg_d, cl.seg_d)
        rel = P[:, None, :] - cl.seg_a[None]                              # (n, m, 2)
        tau_raw = np.einsum("nmj,mj->nm", rel, cl.seg_d) / L2
        lo = np.zeros(L2.size); lo[0] = -np.inf        # the end segments are rays
        hi = np.ones(L2.size); hi[-1] = np.inf
        tau = np.clip(tau_raw, lo, hi)
        # off a segment's interior the distance is the perpendicular one, taken as a cross
        # product so that a point on the line is at exactly 0 (no round-off "contact" when
        # R_v = R_c); past its ends it is the distance to the end point
        L1 = np.sqrt(L2)
        side = (rel[..., 1] * cl.seg_d[None, :, 0] - rel[..., 0] * cl.seg_d[None, :, 1]) / L1
        nrm = np.stack((-cl.seg_d[:, 1], cl.seg_d[:, 0]), axis=1) / L1[:, None]
        end = cl.seg_a[None] + tau[..., None] * cl.seg_d[None]
        interior = tau_raw == tau
        cc = np.where(interior[..., None], P[:, None, :] - side[..., None] * nrm[None], end)
        dist = np.where(interior, np.abs(side), np.hypot(*(P[:, None, :] - end).transpose(2, 0, 1)))
        k = np.argmin(dist, axis=1)
        r = np.arange(P.shape[0])
        best = dist[r, k]
        c = cc[r, k]
        L = np.sqrt(L2[k])
        s = cl.seg_s0[k] + tau[r, k] * L
        t = cl.seg_d[k] / L[:, None]
        vertex = (tau_raw[r, k] != tau[r, k]) & (best > 0)
        if np.any(vertex):
            nv = (P[vertex] - c[vertex]) / best[vertex, None]
            tv = np.stack((nv[:, 1], -nv[:, 0]), axis=1)                   # perpendicular to l
            tv *= np.sign(np.einsum("ij,ij->i", tv, t[vertex]) + SIGN_TIE)[:, None]
            t[vertex] = tv
            inv_rho[vertex] = 1.0 / best[vertex]
            s_rate[vertex] = 0.0
    if cl.arc_c.size:
        rv = P[:, None, :] - cl.arc_c[None]
        rn = np.hypot(rv[..., 0], rv[..., 1])
        ang = np.arctan2(rv[..., 1], rv[..., 0])
        sg = np.sign(cl.arc_sweep)
        rel = np.mod((ang - cl.arc_a0) * sg, 2 * np.pi)
        inside = (rel <= np.abs(cl.arc_sweep)) & (rn > 0)
        dist = np.where(inside, np.abs(rn - cl.arc_r), np.inf)
        k = np.argmin(dist, axis=1)
        r = np.arange(P.shape[0])
        better = dist[r, k] < best
        if np.any(better):
            i = r[better]; kk = k[better]
            rhat = rv[i, kk] / rn[i, kk, None]
            best[i] = dist[i, kk]
            c[i] = cl.arc_c[kk] + cl.arc_r[kk, None] * rhat
            s[i] = cl.arc_s0[kk] + rel[i, kk] * cl.arc_sl[kk]
            t[i] = sg[kk, None] * np.stack((-rhat[:, 1], rhat[:, 0]), axis=1)
            # n = (P - c)/|P - c| is +rhat outside the arc, -rhat inside
            inv_rho[i] = np.sign(rn[i, kk] - cl.arc_r[kk]) / rn[i, kk]
            s_rate[i] = cl.arc_sl[kk] / rn[i, kk]
    return (c, s, t, inv_rho, s_rate) if rate else (c, s, t, inv_rho)


def kinks(cl: Centerline):
    """The vertices where two straight segments meet at an angle, and the unit direction
    of each one's inner bisector (into the concave side): (V (k, 2), b (k, 2)). On that
    half-line the nearest segment switches, so the wall's normal jumps there."""
    if cl.seg_a.shape[0] < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    end = cl.seg_a[:-1] + cl.seg_d[:-1]
    d = cl.seg_d / np.hypot(cl.seg_d[:, 0], cl.seg_d[:, 1])[:, None]
    b = d[1:] - d[:-1]
    nb = np.hypot(b[:, 0], b[:, 1])
    # consecutive segments meet (up to the round-off of the 1 m end segments) at an angle
    keep = np.all(np.abs(end - cl.seg_a[1:]) <= 1e-12, axis=1) & (nb > 1e-12)
    return cl.seg_a[1:][keep].copy(), (b[keep] / nb[keep, None])
