"""The 3D vessel (catheter_physics/spatial/vessel.py) against closed forms, the planar
vessel and contact frame (in the plane), rotations, finite differences."""
import math

import numpy as np
import pytest

from catheter_physics import ModelError, contact, vessel
from catheter_physics.spatial import vessel as v3
from harness.paths import MODELS

L_C, L_N, L_T = slice(v3.L_C, v3.L_C + 3), slice(v3.L_N, v3.L_N + 3), slice(v3.L_T, v3.L_T + 3)


def loc(geo, p, s_prev=math.nan, window=0.0):
    out = np.zeros(v3.L_SIZE)
    v3.locate(geo, float(p[0]), float(p[1]), float(p[2]), s_prev, window, out)
    return out


def rot_x(beta):
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def helix(n=25, radius=0.01, pitch=0.02, turns=1.5):
    a = np.linspace(0, 2 * math.pi * turns, n)
    return np.column_stack((pitch * a / (2 * math.pi), radius * np.sin(a), radius * (1 - np.cos(a))))


TAPER = ((0.0, 1.0e-3), (2.0e-3, 1.2e-3), (4.0e-3, 0.9e-3), (9.0e-3, 1.1e-3))
PLANAR = {   # (planar centerline, 3D geo) pairs
    "kink": lambda: (vessel.bend(2e-3, 0.5), v3.bend(2e-3, 0.5, R_v=1e-3)),
    "arc": lambda: (vessel.arc_bend(2e-3, -0.7, 1.5e-3, TAPER), v3.bend(2e-3, -0.7, 1.5e-3, radius_table=TAPER)),
    "polyline": lambda: (vessel.polyline(PTS2, TAPER, 4e-4), v3.polyline(PTS2, 4e-4, TAPER)),
    "polyline_kinks": lambda: (vessel.polyline(PTS2, TAPER), v3.polyline(PTS2, 0.0, TAPER)),
}
PTS2 = np.array([[0, 0], [2e-3, 0], [3.5e-3, 0.6e-3], [5e-3, 0.4e-3], [6e-3, -0.8e-3], [8e-3, -0.8e-3]])


@pytest.mark.parametrize("name", sorted(PLANAR))
def test_in_plane_equals_planar_vessel_and_contact_frame(name):
    """Points in the plane: the same nearest point, arclength, tangent, normal, radius,
    taper slope and turning rate as vessel.nearest, and the same penetration and wall
    normal as contact.frame (the planar kernel's reference), to round-off."""
    cl, geo = PLANAR[name]()
    rng = np.random.default_rng(1)
    P = np.column_stack((rng.uniform(-1e-3, 9e-3, 400), rng.uniform(-2e-3, 2e-3, 400)))
    c, s, t, inv_rho, s_rate = vessel.nearest(cl, P, rate=True)
    R_c, R_v = 0.5e-3, 1e-3
    fr = contact.frame(cl, P, np.full(len(P), 0.3), R_c, R_v)
    m_ref = vessel.radius_slope(cl, s) * s_rate
    for i, p in enumerate(P):
        o = loc(geo, (p[0], p[1], 0.0))
        assert o[v3.L_S] == pytest.approx(s[i], abs=1e-15)
        np.testing.assert_allclose(o[L_C], (*c[i], 0.0), atol=1e-15)
        np.testing.assert_allclose(o[L_T], (*t[i], 0.0), atol=1e-12)
        l = p - c[i]
        np.testing.assert_allclose(o[L_N][:2], l / np.hypot(*l), atol=1e-12)
        assert o[v3.L_N + 2] == 0 and o[v3.L_T + 2] == 0
        R = o[v3.L_RV] if cl.radius_s.size else R_v
        assert o[v3.L_DIST] + R_c - R == pytest.approx(fr.delta[i], abs=1e-15)
        assert o[v3.L_M] == pytest.approx(m_ref[i], abs=1e-12)
        assert o[v3.L_KRHO] == pytest.approx(inv_rho[i], rel=1e-12)
        m = o[v3.L_M]
        np.testing.assert_allclose((o[L_N][:2] - m * o[L_T][:2]) / math.sqrt(1 + m * m), fr.n[i], atol=1e-12)


@pytest.mark.parametrize("beta_deg", [30.0, 90.0])
@pytest.mark.parametrize("fillet", [0.0, 1.5e-3])
def test_bend_plane_rotates_the_bend_about_x(beta_deg, fillet):
    """vessel.bend_plane = beta: the bend's frame at R p is R times its frame at p (points
    off the plane too), the arclength, distance and radius the same."""
    beta = math.radians(beta_deg)
    g0, gb = v3.bend(2e-3, 0.6, fillet, R_v=1e-3), v3.bend(2e-3, 0.6, fillet, beta, R_v=1e-3)
    Rb = rot_x(beta)
    rng = np.random.default_rng(2)
    for p in rng.uniform((-1e-3, -2e-3, -2e-3), (6e-3, 3e-3, 2e-3), (300, 3)):
        o0, ob = loc(g0, p), loc(gb, Rb @ p)
        for sl in (L_C, L_N, L_T):
            np.testing.assert_allclose(ob[sl], Rb @ o0[sl], atol=1e-12)
        np.testing.assert_allclose(ob[[v3.L_S, v3.L_RV, v3.L_DIST, v3.L_M, v3.L_KRHO]],
                                   o0[[v3.L_S, v3.L_RV, v3.L_DIST, v3.L_M, v3.L_KRHO]], rtol=1e-12, atol=1e-15)


def test_arc_distance_closed_form_off_the_plane():
    """On a fillet arc of radius r about C: |p - c| = sqrt((rho - r)^2 + z^2) with rho the
    in-plane distance from C and z the height above the arc's plane; s = s_0 + r angle."""
    r, alpha, xb = 2e-3, 1.2, 5e-3
    geo = v3.bend(xb, alpha, r, R_v=1e-3)
    d = r * math.tan(alpha / 2)
    C = np.array([xb - d, r, 0.0])
    rng = np.random.default_rng(3)
    for _ in range(200):
        ang = rng.uniform(0.02, alpha - 0.02)             # from the arc's start, at C - r e_y
        rho, z = rng.uniform(0.3 * r, 1.7 * r), rng.uniform(-r, r)
        p = C + rho * np.array([math.sin(ang), -math.cos(ang), 0.0]) + (0, 0, z)
        o = loc(geo, p)
        assert o[v3.L_DIST] == pytest.approx(math.hypot(rho - r, z), rel=1e-12)
        assert o[v3.L_S] == pytest.approx(xb - d + r * ang, rel=1e-12)
        np.testing.assert_allclose(o[L_C], C + r * np.array([math.sin(ang), -math.cos(ang), 0.0]), atol=1e-15)
        np.testing.assert_allclose(np.cross(o[L_N], o[L_T]) @ (np.cross(p - C, (0, 0, 1))), 0.0, atol=1e-15)


def brute_polyline(P, p):
    """Nearest point of the polyline P with rays at both ends: (distance, s, c)."""
    d = np.diff(P, axis=0)
    L = np.linalg.norm(d, axis=1)
    tau = np.einsum("ij,ij->i", p - P[:-1], d) / L ** 2
    lo = np.r_[-np.inf, np.zeros(len(L) - 1)]
    hi = np.r_[np.ones(len(L) - 1), np.inf]
    tau = np.clip(tau, lo, hi)
    c = P[:-1] + tau[:, None] * d
    dist = np.linalg.norm(p - c, axis=1)
    k = int(np.argmin(dist))
    return dist[k], np.r_[0.0, np.cumsum(L)][k] + tau[k] * L[k], c[k]


def test_helix_polyline_distance_against_brute_force():
    """A helix through 25 points, no fillets: distance, s and c equal a direct numpy
    point-to-segment computation (rays at both ends) at random points."""
    P = helix()
    geo = v3.polyline(P, R_v=1e-3)
    rng = np.random.default_rng(4)
    for p in P[rng.integers(0, len(P), 300)] + rng.normal(0, 3e-3, (300, 3)):
        dist, s, c = brute_polyline(P, p)
        o = loc(geo, p)
        assert o[v3.L_DIST] == pytest.approx(dist, rel=1e-10, abs=1e-16)
        assert o[v3.L_S] == pytest.approx(s, rel=1e-10, abs=1e-16)
        np.testing.assert_allclose(o[L_C], c, atol=1e-14)
        assert abs(o[L_T] @ o[L_N]) < 1e-12 and np.linalg.norm(o[L_T]) == pytest.approx(1.0)


def test_hairpin_point_stays_on_its_own_limb():
    """A U-turn tube (limbs 10 mm apart): a point on the descending limb moved towards the
    other limb, past the midline, stays on its own limb when tracked (a global search
    jumps); a fast move along the limb (steps of 3 windows) is followed by the walk."""
    P = np.array([[0, 0, 0], [0.05, 0, 0], [0.05, 0.01, 0], [0.0, 0.01, 0]])
    geo = v3.polyline(P, 4e-3, R_v=3e-3)
    s_turn = 0.06                                          # the descending limb starts there
    o = loc(geo, (0.03, 0.0095, 0.0))
    assert o[v3.L_S] > s_turn
    s = o[v3.L_S]
    for y in np.linspace(0.0095, 0.003, 40):
        o = loc(geo, (0.03, y, 0.0), s, 2e-3)
        s = o[v3.L_S]
        assert s == pytest.approx(0.06 + 0.02, abs=1e-12)
        assert o[v3.L_C + 1] == pytest.approx(0.01)
    assert loc(geo, (0.03, 0.003, 0.0))[v3.L_S] < s_turn  # the global search jumps
    for x in np.arange(0.03, 0.0, -6e-3):                  # fast moves on the limb, window 2 mm
        o = loc(geo, (x, 0.004, 1e-3), s, 2e-3)
        assert o[v3.L_S] == pytest.approx(0.11 - x, abs=1e-12)
        s = o[v3.L_S]
    # a window too small to walk there in WALK_MAX windows: the global search's answer
    assert loc(geo, (0.03, 0.0095, 0.0), 0.0, 1e-6)[v3.L_S] == pytest.approx(0.08, abs=1e-12)


def test_tracking_is_continuous_along_a_filleted_helix_tube():
    """A point circling the centerline of a filleted helix while advancing: its tracked s
    grows with steps bounded by the step, c moves continuously, and equals the global
    result (the tube is thin against the helix's pitch)."""
    P = helix(n=40)
    geo = v3.polyline(P, 3e-3, R_v=1e-3)
    s, c_prev, pt = math.nan, None, np.zeros(6)
    for k, s_true in enumerate(np.linspace(0.0, 0.1, 2000)):
        v3.point_at(geo, s_true, pt)
        t = pt[3:]
        e1 = np.cross(t, (0, 0, 1.0)); e1 /= np.linalg.norm(e1)
        e2 = np.cross(t, e1)
        p = pt[:3] + 8e-4 * (math.cos(0.05 * k) * e1 + math.sin(0.05 * k) * e2)
        o = loc(geo, p, s, 1e-3)
        if c_prev is not None:
            assert 0 <= o[v3.L_S] - s < 1e-4
            assert np.linalg.norm(o[L_C] - c_prev) < 1e-4
        g = loc(geo, p)
        assert g[v3.L_S] == pytest.approx(o[v3.L_S], abs=1e-12)
        s, c_prev = o[v3.L_S], o[L_C]
        assert o[v3.L_DIST] == pytest.approx(8e-4, rel=0.02)


@pytest.mark.parametrize("fillet", [0.0, 1e-3])
def test_taper_slope_and_turning_rate_by_finite_differences(fillet):
    """L_M = d R_v(s(p + h t))/dh and L_KRHO = t . dn(p + h t)/dh, central differences,
    at points on segments, fillet arcs (off their plane too) and vertices."""
    P = np.array([[0, 0, 0], [3e-3, 0, 0], [5e-3, 1.5e-3, 0.5e-3], [8e-3, 1.5e-3, 2e-3], [1e-2, 0, 2e-3]])
    tab = ((0.0, 1e-3), (3e-3, 1.4e-3), (6e-3, 0.8e-3), (1.2e-2, 1.0e-3))
    geo = v3.polyline(P, fillet, tab)
    rng = np.random.default_rng(5)
    kinds = set()
    for p in P[rng.integers(1, len(P) - 1, 200)] + rng.normal(0, 6e-4, (200, 3)):
        o = loc(geo, p)
        if o[v3.L_DIST] < 1e-5:
            continue
        h, t = 1e-8, o[L_T]
        op, om = loc(geo, p + h * t, o[v3.L_S], 1e-3), loc(geo, p - h * t, o[v3.L_S], 1e-3)
        if abs(op[v3.L_S] - om[v3.L_S]) > 4 * h * (1 + abs(o[v3.L_KRHO]) * 3e-3):
            continue                                       # a primitive's boundary lies in between
        assert (op[v3.L_RV] - om[v3.L_RV]) / (2 * h) == pytest.approx(o[v3.L_M], rel=1e-5, abs=1e-9)
        assert t @ (op[L_N] - om[L_N]) / (2 * h) == pytest.approx(o[v3.L_KRHO], rel=1e-5, abs=1e-3)
        kinds.add("vertex" if o[v3.L_M] == 0 else ("arc" if o[v3.L_KRHO] != 0 else "segment"))
    assert kinds == {"vertex", "segment"} if fillet == 0 else {"arc", "segment"} <= kinds


def test_fillets_make_the_centerline_c1_in_the_plane_of_their_segments():
    """A filleted 3D polyline: position and tangent continuous at every tangent point,
    each arc in the plane of its two segments and tangent to both."""
    P = helix(n=12)
    geo = v3.polyline(P, 2e-3, R_v=1e-3)
    e = np.diff(P, axis=0)
    e /= np.linalg.norm(e, axis=1)[:, None]
    a, b, eps = np.zeros(6), np.zeros(6), 1e-9
    n_arcs = 0
    for row in geo[1:1 + int(geo[0, v3.H_NP])]:
        for s in (row[v3.C_S0], row[v3.C_S1]):
            v3.point_at(geo, s - eps, a)
            v3.point_at(geo, s + eps, b)
            # |dc/ds| is 1 on a segment, r turn / (2 d) <= 1 on an arc (the polyline's s)
            assert eps < np.linalg.norm(b[:3] - a[:3]) < 2 * eps * (1 + 1e-6)
            assert np.linalg.norm(b[3:] - a[3:]) < 1e-5
        if row[v3.C_KIND] == v3.ARC:
            normal = np.cross(row[v3.C_T:v3.C_T + 3], row[v3.C_V:v3.C_V + 3])
            assert abs(normal @ e[n_arcs]) < 1e-12 and abs(normal @ e[n_arcs + 1]) < 1e-12
            v3.point_at(geo, row[v3.C_S1] - 1e-15, a)
            np.testing.assert_allclose(a[3:], e[n_arcs + 1], atol=1e-9)
            n_arcs += 1
    assert n_arcs == len(P) - 2


def test_end_rays_continue_the_end_segments():
    """Beyond the last point and before the first the centerline is the end segments'
    ray: s beyond the modelled range, c on the line, the distance the perpendicular one."""
    P = helix(n=8)
    geo = v3.polyline(P, 1e-3, R_v=1e-3)
    L = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    assert (geo[0, v3.H_SLO], geo[0, v3.H_SHI]) == (0.0, pytest.approx(L))
    for end, sgn, s_ref in ((-1, 1, L), (0, -1, 0.0)):
        e = P[1] - P[0] if end == 0 else P[-1] - P[-2]          # forward
        e /= np.linalg.norm(e)
        off = np.cross(e, (0, 0, 1.0))
        off *= 7e-4 / np.linalg.norm(off)
        for along in (1e-3, 0.05, 0.5):
            o = loc(geo, P[end] + sgn * along * e + off, s_ref, 2e-3)
            assert o[v3.L_S] == pytest.approx(s_ref + sgn * along, abs=1e-12)
            np.testing.assert_allclose(o[L_C], P[end] + sgn * along * e, atol=1e-12)
            assert o[v3.L_DIST] == pytest.approx(7e-4, rel=1e-9)


def test_on_the_centerline_the_normal_is_a_unit_vector_normal_to_t():
    geo = v3.polyline([[0, 0, 0], [1e-2, 0, 0], [1e-2, 0, 1e-2]], R_v=1e-3)
    for p, n in (((5e-3, 0, 0), (0, 1, 0)), ((1e-2, 0, 5e-3), (0, -1, 0))):
        o = loc(geo, p)
        assert o[v3.L_DIST] == 0
        np.testing.assert_array_equal(o[L_N], n)


def test_uncompiled_source_gives_the_same_numbers():
    """The fallback without numba runs the same source (locate.py_func)."""
    if not hasattr(v3.locate, "py_func"):
        pytest.skip("numba is missing: locate is already the plain function")
    geo = v3.polyline(helix(n=10), 1e-3, TAPER)
    for p in helix(n=10)[2:8] + 1e-3:
        a, b = np.zeros(v3.L_SIZE), np.zeros(v3.L_SIZE)
        v3.locate(geo, *p, math.nan, 0.0, a)
        v3.locate.py_func(geo, *p, math.nan, 0.0, b)
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-18)


def test_csv_planar_and_spatial(tmp_path):
    """A planar CSV (no z_m) reads with z = 0 as the planar reader does; z_m and R_v_m
    are taken; a missing column is named."""
    for f in sorted((MODELS / "vessels").glob("*.csv")):
        P, tab = v3.load_csv(f)
        if (f.read_text().splitlines()[0].split(",")[:3]) != ["x_m", "y_m", "z_m"]:
            P2, tab2 = vessel.load_polyline_csv(f)
            np.testing.assert_array_equal(P[:, :2], P2)
            assert not P[:, 2].any() and np.allclose(tab, tab2, rtol=1e-15)
        v3.polyline(P, 0.0, tab)
    f = tmp_path / "v.csv"
    f.write_text("x_m,y_m,z_m,R_v_m\n0,0,0,1e-3\n3e-3,0,4e-3,2e-3\n")
    P, tab = v3.load_csv(f)
    np.testing.assert_array_equal(P[1], (3e-3, 0, 4e-3))
    assert tab[1] == (pytest.approx(5e-3), 2e-3)
    f.write_text("x_m,z_m\n0,0\n")
    with pytest.raises(ModelError, match="y_m"):
        v3.load_csv(f)


def test_bad_polylines_are_refused_by_name():
    with pytest.raises(ModelError, match="reverses"):
        v3.polyline([[0, 0, 0], [1, 0, 0], [0.5, 0, 0]], 0.1)
    with pytest.raises(ModelError, match="overlap"):
        v3.polyline([[0, 0, 0], [1e-2, 0, 0], [1e-2, 1e-3, 1e-3], [0, 0, 1e-3]], 5e-3)
    with pytest.raises(ModelError, match="distinct"):
        v3.polyline([[0, 0, 0], [0, 0, 0]])
