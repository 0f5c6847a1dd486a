"""The 3D vessel: a tube around a spatial centerline, and tracked nearest points
(docs/model.md §3.6; the planar vessel is catheter_physics/vessel.py).

The centerline is a chain of primitives in order of arclength s: straight segments and
circular arcs, each in its own plane. The first and last segments continue as unbounded
straight rays (as in 2D), so every point has a nearest centerline point. Builders:
`bend` (the paper's bend, optionally filleted, rotated by vessel.bend_plane beta about +x)
and `polyline` (3D points, each corner filleted in the plane of its two segments); both
call `pack`, which lays the centerline and its radius table into one float64 2D array
`geo`, the only thing `locate` and `point_at` read. The radius is constant (geo's header,
G_RV) or a table R_v(s) interpolated linearly. A polyline's s is the polyline's own
arclength (a fillet runs evenly with its angle from s_V - d to s_V + d), as in 2D, so a
radius table given at the points keeps its meaning. All lengths m, angles rad.

geo layout (GEO_W columns):
    row 0                 header: H_NP primitives, H_NT table rows, H_SLO, H_SHI the
                          modelled arclength range, H_RV the constant radius
    rows 1 .. np          primitives: C_KIND (SEG, ARC), C_S0, C_S1 arclength at the ends,
                          C_SL ds per unit of the parameter (1 on a segment; per radian on
                          an arc), C_P (3) start point / centre, C_T (3) unit tangent / unit
                          u (centre -> start), C_LR length / radius, C_V (3) the arc's unit
                          v (its tangent at the start), C_SW its sweep (> 0)
    rows np+1 .. np+nt    the radius table: s, R_v
locate's out (L_SIZE entries; the first 13 are the contact's): L_S, L_C (3) the nearest
point, L_N (3) the outward normal, L_T (3) the axial tangent, L_RV, L_M the wall's slope,
L_DIST = |p - c|, L_KRHO the turning rate of n.
"""
import csv
import math

import numpy as np

from ..errors import ModelError
from ..vessel import FAR

from .jit import jit          # the 3D stages' one switch (numba, or the same source uncompiled)

GEO_W = 15
H_NP, H_NT, H_SLO, H_SHI, H_RV = range(5)
C_KIND, C_S0, C_S1, C_SL, C_P, C_T, C_LR, C_V, C_SW = 0, 1, 2, 3, 4, 7, 10, 11, 14
SEG, ARC = 0.0, 1.0
L_S, L_C, L_N, L_T, L_RV, L_M, L_DIST, L_KRHO, L_SIZE = 0, 1, 4, 7, 10, 11, 12, 13, 14
WALK_MAX = 64     # windows walked along s before a global search (locate)
# where a result lies on a primitive: inside, at its start / end (a vertex), at the window
AT_IN, AT_START, AT_END, AT_WINDOW = 0, 1, 2, 3


def pack(pieces, radius_table=(), R_v=math.nan, s_start=0.0, s_range=(-math.inf, math.inf)):
    """geo from pieces in order along the centerline: ('seg', a, b) a straight segment
    from a to b, ('arc', c, r, u, v, sweep[, length]) the arc c + r (cos a u + sin a v),
    0 <= a <= sweep (u, v orthonormal; length its arclength, default r sweep). s_start is
    the arclength at the first piece's start; s_range the modelled range, narrowed to the
    radius table's ((s, R_v) rows, s increasing); R_v the constant radius without one."""
    tab = np.asarray(radius_table, float).reshape(-1, 2)
    if tab.shape[0] > 1 and np.any(np.diff(tab[:, 0]) <= 0):
        raise ModelError("vessel.radius_table", tab[:, 0].tolist(), "arclengths must increase")
    geo = np.zeros((1 + len(pieces) + tab.shape[0], GEO_W))
    s = float(s_start)
    for k, pc in enumerate(pieces):
        row = geo[1 + k]
        if pc[0] == "seg":
            a, b = np.asarray(pc[1], float), np.asarray(pc[2], float)
            L = float(np.linalg.norm(b - a))
            if not L > 0:
                raise ModelError("vessel.centerline", a.tolist(), "a segment of zero length")
            row[C_KIND], row[C_SL], row[C_LR] = SEG, 1.0, L
            row[C_P:C_P + 3], row[C_T:C_T + 3] = a, (b - a) / L
            length = L
        else:
            c, r, u, v, sweep = pc[1:6]
            length = pc[6] if len(pc) > 6 else r * sweep
            row[C_KIND], row[C_SL], row[C_LR], row[C_SW] = ARC, length / sweep, r, sweep
            row[C_P:C_P + 3], row[C_T:C_T + 3], row[C_V:C_V + 3] = c, u, v
        row[C_S0], row[C_S1] = s, s + length
        s += length
    geo[0, H_NP], geo[0, H_NT], geo[0, H_RV] = len(pieces), tab.shape[0], R_v
    geo[0, H_SLO], geo[0, H_SHI] = s_range
    if tab.size:
        geo[1 + len(pieces):, :2] = tab
        geo[0, H_SLO] = max(s_range[0], tab[0, 0])
        geo[0, H_SHI] = min(s_range[1], tab[-1, 0])
    return geo


def _rot_x(beta):
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def bend(x_bend, alpha, fillet_radius=0.0, bend_plane=0.0, radius_table=(), R_v=math.nan):
    """The planar vessel.bend (fillet_radius 0) or vessel.arc_bend, with the same
    arclength (s = x on the first leg), rotated by bend_plane beta about +x."""
    Rb = _rot_x(bend_plane)
    B = np.array([x_bend, 0.0, 0.0])
    e = Rb @ np.array([math.cos(alpha), math.sin(alpha), 0.0])
    ex = np.array([1.0, 0.0, 0.0])
    if fillet_radius < 0:
        raise ModelError("vessel.fillet_radius", fillet_radius, "must be >= 0")
    if fillet_radius == 0 or alpha == 0:
        pieces = [("seg", B - FAR * ex, B), ("seg", B, B + FAR * e)]
        return pack(pieces, radius_table, R_v, x_bend - FAR)
    d = fillet_radius * math.tan(abs(alpha) / 2)
    t0, t1 = B - d * ex, B + d * e
    w = Rb @ np.array([0.0, math.copysign(1.0, alpha), 0.0])    # towards the turn
    pieces = [("seg", t0 - FAR * ex, t0),
              ("arc", t0 + fillet_radius * w, fillet_radius, -w, ex, abs(alpha)),
              ("seg", t1, t1 + FAR * e)]
    return pack(pieces, radius_table, R_v, t0[0] - FAR)


def polyline(points, fillet_radius=0.0, radius_table=(), R_v=math.nan):
    """Straight segments through points ((k, 3) or (k, 2): z = 0), m; the end segments
    continue as rays. fillet_radius > 0 rounds each corner by an arc of that radius in
    the plane of its two segments, tangent to both (tangent length d = r tan(turn/2));
    s stays the polyline's arclength (module docstring), 0 at the first point."""
    P = np.asarray(points, float)
    if P.ndim == 2 and P.shape[1] == 2:
        P = np.column_stack((P, np.zeros(len(P))))
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise ModelError("vessel.polyline", P.shape, "needs at least 2 points (x, y, z)")
    d = np.diff(P, axis=0)
    L = np.linalg.norm(d, axis=1)
    if not np.all(np.isfinite(P)) or np.any(L <= 0):
        raise ModelError("vessel.polyline", P.tolist(), "points must be finite and distinct")
    e = d / L[:, None]
    cosT = np.einsum("ij,ij->i", e[:-1], e[1:])
    turn = np.arctan2(np.linalg.norm(np.cross(e[:-1], e[1:]), axis=1), cosT)   # in [0, pi]
    if fillet_radius > 0 and np.any(np.pi - turn < 1e-9):
        raise ModelError("vessel.polyline", int(np.argmax(turn)) + 1, "a corner reverses the path: "
                         "it cannot be rounded")
    d_t = fillet_radius * np.tan(turn / 2) if fillet_radius > 0 else np.zeros(turn.size)
    over = np.flatnonzero(np.r_[0.0, d_t] + np.r_[d_t, 0.0] > L)     # a segment's two corners
    if over.size:
        raise ModelError("vessel.fillet_radius", fillet_radius, f"the rounded corners overlap on "
                         f"segment {over[0] + 1} of the polyline ({L[over[0]]:.6g} m long): use a "
                         "smaller radius")
    pieces, start = [], P[0] - FAR * e[0]
    for i, V in enumerate(P[1:-1]):
        t_in = V - d_t[i] * e[i]
        if np.any(t_in != start):                          # (not used up by two fillets)
            pieces.append(("seg", start, t_in))
        if d_t[i] > 0:
            w = e[i + 1] - cosT[i] * e[i]                  # in the corner's plane, towards the turn
            w /= np.linalg.norm(w)
            pieces.append(("arc", t_in + fillet_radius * w, fillet_radius, -w, e[i], float(turn[i]), 2 * d_t[i]))
        start = V + d_t[i] * e[i + 1]
    pieces.append(("seg", start, P[-1] + FAR * e[-1]))
    return pack(pieces, radius_table, R_v, -FAR, (0.0, float(L.sum())))


def load_csv(path):
    """A vessel CSV: columns x_m, y_m[, z_m][, R_v_m], one centerline point a row (a
    planar CSV without z_m has z = 0). Returns (points (k, 3), radius_table ((s, R_v),
    ...) over the polyline's arclength, or ()), what `polyline` takes."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for col in ("x_m", "y_m"):
        if not rows or col not in rows[0]:
            raise ModelError("vessel.csv", str(path), f"missing column {col!r}")
    try:
        P = np.array([[float(r["x_m"]), float(r["y_m"]), float(r.get("z_m") or 0.0)] for r in rows])
        R = np.array([float(r["R_v_m"]) for r in rows]) if "R_v_m" in rows[0] else None
    except (TypeError, ValueError) as exc:
        raise ModelError("vessel.csv", str(path), f"not a number: {exc}") from None
    if R is None:
        return P, ()
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))))
    return P, tuple(zip(s, R))


@jit
def radius_at(geo, s):
    """(R_v, dR_v/ds) at arclength s: the table (linear; its slope 0 outside it, the piece
    to the right at a row, as the planar vessel.radius_slope), else the constant G_RV."""
    np_, nt = int(geo[0, H_NP]), int(geo[0, H_NT])
    if nt == 0:
        return geo[0, H_RV], 0.0
    b = 1 + np_
    if nt == 1 or s < geo[b, 0]:
        return geo[b, 1], 0.0
    if s > geo[b + nt - 1, 0]:
        return geo[b + nt - 1, 1], 0.0
    if not s == s:
        return s, s
    lo, hi = 0, nt                  # lo: the number of rows with s_j <= s
    while lo < hi:
        mid = (lo + hi) // 2
        if geo[b + mid, 0] <= s:
            lo = mid + 1
        else:
            hi = mid
    j = b + min(max(lo, 1), nt - 1)
    k = (geo[j, 1] - geo[j - 1, 1]) / (geo[j, 0] - geo[j - 1, 0])
    return geo[j - 1, 1] + k * (s - geo[j - 1, 0]), k


@jit
def _tangent(geo, k, a):
    """The unit tangent of primitive k (0-based) at parameter a."""
    r = 1 + k
    if geo[r, C_KIND] == SEG:
        return geo[r, C_T], geo[r, C_T + 1], geo[r, C_T + 2]
    c, s = math.cos(a), math.sin(a)
    return (-s * geo[r, C_T] + c * geo[r, C_V], -s * geo[r, C_T + 1] + c * geo[r, C_V + 1],
            -s * geo[r, C_T + 2] + c * geo[r, C_V + 2])


@jit
def _point(geo, k, a):
    """The centerline point of primitive k at parameter a (length or angle)."""
    r = 1 + k
    if geo[r, C_KIND] == SEG:
        return (geo[r, C_P] + a * geo[r, C_T], geo[r, C_P + 1] + a * geo[r, C_T + 1],
                geo[r, C_P + 2] + a * geo[r, C_T + 2])
    R, c, s = geo[r, C_LR], math.cos(a), math.sin(a)
    return (geo[r, C_P] + R * (c * geo[r, C_T] + s * geo[r, C_V]),
            geo[r, C_P + 1] + R * (c * geo[r, C_T + 1] + s * geo[r, C_V + 1]),
            geo[r, C_P + 2] + R * (c * geo[r, C_T + 2] + s * geo[r, C_V + 2]))


@jit
def _bounds(geo, k, lo, hi):
    """Primitive k's parameter range within arclengths [lo, hi]: (a_lo, a_hi, whether
    each bound is the window's rather than the primitive's own end). The first and last
    segments are unbounded at their outer end (the rays)."""
    np_, r = int(geo[0, H_NP]), 1 + k
    seg = geo[r, C_KIND] == SEG
    n_lo = -math.inf if (k == 0 and seg) else 0.0
    n_hi = math.inf if (k == np_ - 1 and seg) else (geo[r, C_LR] if seg else geo[r, C_SW])
    w_lo, w_hi = (lo - geo[r, C_S0]) / geo[r, C_SL], (hi - geo[r, C_S0]) / geo[r, C_SL]
    return max(n_lo, w_lo), min(n_hi, w_hi), w_lo >= n_lo, w_hi <= n_hi


@jit
def _nearest_on(geo, k, px, py, pz, lo, hi):
    """The nearest point of primitive k within arclengths [lo, hi] (not empty):
    (distance, parameter, where (AT_*), p - c)."""
    r = 1 + k
    a_lo, a_hi, win_lo, win_hi = _bounds(geo, k, lo, hi)
    rx, ry, rz = px - geo[r, C_P], py - geo[r, C_P + 1], pz - geo[r, C_P + 2]
    a = rx * geo[r, C_T] + ry * geo[r, C_T + 1] + rz * geo[r, C_T + 2]
    arc = geo[r, C_KIND] == ARC
    if arc:
        y = rx * geo[r, C_V] + ry * geo[r, C_V + 1] + rz * geo[r, C_V + 2]
        # on the arc's axis every angle is as near: the lower bound (deterministic)
        a = (math.atan2(y, a) % (2 * math.pi)) if (a != 0 or y != 0) else a_lo
    where = AT_IN
    if a <= a_lo:
        a, where = a_lo, (AT_WINDOW if win_lo else AT_START)
    elif a >= a_hi:
        a, where = a_hi, (AT_WINDOW if win_hi else AT_END)
    cx, cy, cz = _point(geo, k, a)
    if where == AT_IN and not arc:
        # the perpendicular part of p - a, so that a point on an axis-aligned line is at 0
        lx, ly, lz = rx - a * geo[r, C_T], ry - a * geo[r, C_T + 1], rz - a * geo[r, C_T + 2]
    else:
        lx, ly, lz = px - cx, py - cy, pz - cz
    d = math.sqrt(lx * lx + ly * ly + lz * lz)
    if arc and where != AT_IN and a_lo < a_hi:
        # outside the angular range the distance grows with the angle from p's, wrapped:
        # the nearer of the two bounds, whichever the clipping gave
        b = a_lo if a == a_hi else a_hi
        bx, by, bz = _point(geo, k, b)
        mx, my, mz = px - bx, py - by, pz - bz
        db = math.sqrt(mx * mx + my * my + mz * mz)
        if db < d:
            d, a, lx, ly, lz = db, b, mx, my, mz
            if b == a_lo:
                where = AT_WINDOW if win_lo else AT_START
            else:
                where = AT_WINDOW if win_hi else AT_END
    return d, a, where, lx, ly, lz


@jit
def _search(geo, px, py, pz, lo, hi):
    """The nearest point over the primitives overlapping arclengths [lo, hi]: (primitive,
    parameter, where, p - c); the first one wins a tie."""
    np_ = int(geo[0, H_NP])
    k0, k1 = 0, np_ - 1             # the first primitive whose end is >= lo
    while k0 < k1:
        mid = (k0 + k1) // 2
        if geo[1 + mid, C_S1] < lo:
            k0 = mid + 1
        else:
            k1 = mid
    best, kb, ab, wb, bx, by, bz = math.inf, -1, 0.0, AT_IN, 0.0, 0.0, 0.0
    k = k0
    while k < np_ and (k == 0 or geo[1 + k, C_S0] <= hi):
        d, a, where, lx, ly, lz = _nearest_on(geo, k, px, py, pz, lo, hi)
        if d < best or kb < 0:
            best, kb, ab, wb, bx, by, bz = d, k, a, where, lx, ly, lz
        k += 1
    return kb, ab, wb, bx, by, bz


@jit
def locate(geo, px, py, pz, s_prev, window, out):
    """The nearest centerline point of p = (px, py, pz) within arclengths s_prev +- window
    (m), written into out (L_SIZE entries, or the first 13 if out is shorter; layout in
    the module docstring); returns its s.

    A result on the window's edge means p moved along the vessel by more than the window:
    the window is walked on from that edge (at most WALK_MAX times), so the point follows
    its own part of the vessel to the next local minimum of the distance instead of
    jumping to another part that happens to be nearer; a global search only when s_prev
    is not finite (NaN: no previous point, t = 0), window is not > 0, or the walk is
    exhausted. n = (p - c)/|p - c| (on the centerline: the unit vector e_z x t, or
    e_x x t where t is along z); t the centerline's tangent (at a vertex the bisector of
    its two segments) projected perpendicular to n. L_M = dR_v/ds ds/dh, the rate of R_v
    per unit motion h of p along t (the planar contact's taper slope m: 0 at a vertex,
    where s stands still); L_KRHO = t . dn/dh (0 on a segment, 1/|p - c| at a vertex)."""
    walked = False
    if math.isfinite(s_prev) and window > 0:
        s_c = s_prev
        for _ in range(WALK_MAX):
            k, a, where, lx, ly, lz = _search(geo, px, py, pz, s_c - window, s_c + window)
            if where != AT_WINDOW:
                walked = True
                break
            s_c = geo[1 + k, C_S0] + a * geo[1 + k, C_SL]
    if not walked:
        k, a, where, lx, ly, lz = _search(geo, px, py, pz, -math.inf, math.inf)
    r = 1 + k
    cx, cy, cz = _point(geo, k, a)
    tx, ty, tz = _tangent(geo, k, a)
    s = geo[r, C_S1] if where == AT_END else geo[r, C_S0] + a * geo[r, C_SL]
    s_rate, krho = 1.0, 0.0         # ds/dh; t . dn/dh
    dist = math.sqrt(lx * lx + ly * ly + lz * lz)
    if dist == 0:
        h = math.hypot(tx, ty)
        if h > 0:
            nx, ny, nz = -ty / h, tx / h, 0.0
        else:
            nx, ny, nz = 0.0, -tz, 0.0
    else:
        nx, ny, nz = lx / dist, ly / dist, lz / dist
    if where == AT_START or where == AT_END:
        # a vertex (or a fillet's tangent point): t is the two tangents' bisector
        s_rate = 0.0
        krho = 1.0 / dist if dist > 0 else 0.0
        if where == AT_START:
            ux, uy, uz = _tangent(geo, k - 1, _bounds(geo, k - 1, -math.inf, math.inf)[1])
        else:
            ux, uy, uz = _tangent(geo, k + 1, 0.0)
        bx, by, bz = tx + ux, ty + uy, tz + uz
        if bx * bx + by * by + bz * bz > 1e-24:
            tx, ty, tz = bx, by, bz
    elif geo[r, C_KIND] == ARC and dist > 0:
        # rho: p's distance from the arc's axis; motion along t turns the radial direction
        qx, qy, qz = px - geo[r, C_P], py - geo[r, C_P + 1], pz - geo[r, C_P + 2]
        rho = math.hypot(qx * geo[r, C_T] + qy * geo[r, C_T + 1] + qz * geo[r, C_T + 2],
                         qx * geo[r, C_V] + qy * geo[r, C_V + 1] + qz * geo[r, C_V + 2])
        s_rate = geo[r, C_SL] / rho
        krho = (rho - geo[r, C_LR]) / (dist * rho) if dist > 0 else 0.0   # on the centerline: no force
    tn = tx * nx + ty * ny + tz * nz
    if abs(tn) < 1.0:               # (on the centerline n is any normal: t may lie along it)
        tx, ty, tz = tx - tn * nx, ty - tn * ny, tz - tn * nz
    tl = math.sqrt(tx * tx + ty * ty + tz * tz)
    R, k_s = radius_at(geo, s)
    out[L_S] = s
    out[L_C], out[L_C + 1], out[L_C + 2] = cx, cy, cz
    out[L_N], out[L_N + 1], out[L_N + 2] = nx, ny, nz
    out[L_T], out[L_T + 1], out[L_T + 2] = tx / tl, ty / tl, tz / tl
    out[L_RV], out[L_M], out[L_DIST] = R, k_s * s_rate, dist
    if out.size > L_KRHO:
        out[L_KRHO] = krho
    return s


@jit
def point_at(geo, s, out):
    """The centerline point at arclength s and its unit tangent, into out[0:6] (x, y, z,
    t_x, t_y, t_z); beyond the ends, on the rays."""
    np_ = int(geo[0, H_NP])
    k = 0
    while k < np_ - 1 and geo[1 + k, C_S1] < s:
        k += 1
    a = (s - geo[1 + k, C_S0]) / geo[1 + k, C_SL]
    out[0], out[1], out[2] = _point(geo, k, a)
    out[3], out[4], out[5] = _tangent(geo, k, a)
