"""Vessel geometry, nearest points and the normal force of Eq. 10, checked by hand."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import contact, vessel

K_V = 0.5 * cp.N_PER_MM15


def _brute_nearest(segments, P, k=20001):
    """Nearest point by dense sampling of segments [(a, b), ...]."""
    pts = np.concatenate([a + np.linspace(0, 1, k)[:, None] * (b - a) for a, b in segments])
    d = np.hypot(*(P[:, None, :] - pts[None]).transpose(2, 0, 1))
    return pts[np.argmin(d, axis=1)], d.min(axis=1)


def test_eq10_on_the_inclined_wall_by_hand():
    alpha = math.radians(10)
    R_c, R_v = 5e-4, 6e-4
    cl = vessel.bend(2e-3, alpha)
    e = np.array([math.cos(alpha), math.sin(alpha)])
    below = np.array([math.sin(alpha), -math.cos(alpha)])      # unit normal, right of the inclined part
    P = np.array([2e-3, 0.0]) + 3e-4 * e + 1.5e-4 * below      # 0.15 mm off the centerline
    fr = contact.frame(cl, P[None], np.array([0.0]), R_c, R_v)
    assert fr.delta[0] == pytest.approx(1.5e-4 + R_c - R_v, rel=1e-12)   # 0.05 mm
    f, _ = contact.normal_magnitude(fr.delta, K_V)
    assert f[0] == pytest.approx(0.5 * 0.05 ** 1.5, rel=1e-12)            # N, with delta in mm
    force = -f[0] * fr.n[0]
    # pushes back towards the centerline, i.e. along -below
    assert np.allclose(force / np.linalg.norm(force), -below, atol=1e-12)
    assert np.allclose(fr.t[0], e) and fr.inv_rho[0] == 0
    assert fr.theta[0] == pytest.approx(alpha)                  # link along x, wall at alpha


def test_no_force_without_penetration_and_literal_contact():
    cl = vessel.bend(2e-3, math.radians(10))
    P = np.array([[1e-3, 5e-5]])                                # 0.05 mm off the straight part
    fr = contact.frame(cl, P, np.zeros(1), 5e-4, 6e-4)
    assert fr.delta[0] < 0 and contact.normal_magnitude(fr.delta, K_V)[0][0] == 0
    fr = contact.frame(cl, P, np.zeros(1), 5e-4, 5e-4)          # R_v = R_c: every off-axis point
    assert fr.delta[0] == pytest.approx(5e-5) and np.allclose(fr.n[0], [0, 1])


def test_kink_vertex_nearest_point_and_tangent():
    alpha = math.radians(20)
    B = np.array([2e-3, 0.0])
    cl = vessel.bend(B[0], alpha)
    P = B + np.array([1e-5, -2e-4])             # in the outer wedge of the kink
    c, s, t, inv_rho = vessel.nearest(cl, P[None])
    assert np.allclose(c[0], B) and s[0] == pytest.approx(B[0])
    l = P - B
    assert abs(t[0] @ l) < 1e-15 and t[0][0] > 0
    assert inv_rho[0] == pytest.approx(1 / np.linalg.norm(l))


def test_polyline_nearest_matches_brute_force():
    pts = np.array([[0, 0], [2e-3, 0], [3e-3, 1e-3], [5e-3, 1.2e-3], [6e-3, 0.5e-3]])
    cl = vessel.polyline(pts)
    rng = np.random.default_rng(3)
    P = np.column_stack((rng.uniform(0.5e-3, 5.5e-3, 300), rng.uniform(-1e-3, 2e-3, 300)))
    c, *_ = vessel.nearest(cl, P)
    ext = pts.astype(float).copy()
    ext[0] -= (1e-2, 0); ext[-1] += 1e-2 * (ext[-1] - ext[-2]) / np.hypot(*(ext[-1] - ext[-2]))  # the end rays, short
    cb, db = _brute_nearest(list(zip(ext[:-1], ext[1:])), P)
    d = np.hypot(*(P - c).T)
    assert np.all(d <= db + 1e-12) and np.allclose(d, db, atol=1e-8)   # sampling: 5e-7 m apart


def test_arc_bend_nearest_matches_brute_force_and_is_smooth():
    alpha, r = math.radians(30), 1e-3
    cl = vessel.arc_bend(2e-3, alpha, r)
    th = np.linspace(-math.pi / 2, -math.pi / 2 + alpha, 20001)
    arc = cl.arc_c[0] + r * np.column_stack((np.cos(th), np.sin(th)))
    rng = np.random.default_rng(4)
    P = np.column_stack((rng.uniform(1e-3, 3e-3, 200), rng.uniform(-4e-4, 8e-4, 200)))
    c, s, t, inv_rho = vessel.nearest(cl, P)
    a0, e1 = cl.seg_a[0] + cl.seg_d[0], cl.seg_d[1] / np.hypot(*cl.seg_d[1])
    lines = [(a0 - (1e-2, 0), a0), (cl.seg_a[1], cl.seg_a[1] + 1e-2 * e1)]
    _, dl = _brute_nearest(lines, P)
    da = np.hypot(*(P[:, None] - arc[None]).transpose(2, 0, 1)).min(axis=1)
    assert np.allclose(np.hypot(*(P - c).T), np.minimum(dl, da), atol=1e-8)
    assert np.allclose(np.hypot(*t.T), 1)


def test_varying_radius_table():
    cl = vessel.bend(2e-3, 0.0, radius_table=((0.0, 6e-4), (2e-3, 7e-4)))   # s = x here
    P = np.array([[1e-3, 2e-4]])
    fr = contact.frame(cl, P, np.zeros(1), 5e-4, 5e-4)
    assert fr.delta[0] == pytest.approx(2e-4 + 5e-4 - 6.5e-4)


def test_radius_smaller_than_catheter_is_rejected():
    with pytest.raises(cp.ModelError) as e:
        cp.build_model(cp.Params(R_v=4e-4))
    assert e.value.name == "vessel.R_v" and "catheter.R_c" in str(e.value)


def test_points_on_the_centerline_are_not_in_contact_at_literal_radius():
    """R_v = R_c: the straight catheter at t = 0 touches nothing (no round-off contact)."""
    model = cp.build_model(cp.Params(alpha=0.2))
    out = cp.outputs(model, cp.initial_state(model), cp.Inputs())
    assert out["contact.count"] == 0 and out["contact.max_penetration"] == 0
