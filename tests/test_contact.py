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
    assert fr.delta[0] == pytest.approx(2e-4 + 5e-4 - 6.5e-4)   # radial (the taper tilts n)


def test_radius_smaller_than_catheter_is_rejected():
    with pytest.raises(cp.ModelError) as e:
        cp.build_model(cp.Params(R_v=4e-4))
    assert e.value.name == "vessel.R_v" and "catheter.R_c" in str(e.value)


def test_points_on_the_centerline_are_not_in_contact_at_literal_radius():
    """R_v = R_c: the straight catheter at t = 0 touches nothing (no round-off contact)."""
    model = cp.build_model(cp.Params(alpha=0.2))
    out = cp.outputs(model, cp.initial_state(model), cp.Inputs())
    assert out["contact.count"] == 0 and out["contact.max_penetration"] == 0


# ---- issue 11 part 3: unbounded end rays, beyond-the-end flag, geometric ranges --------
def test_end_rays_are_unbounded():
    """Far along an end ray (2 m, beyond the segments' 1 m direction vectors) a point on
    the ray's line is on the centerline: no penetration, nearest point on the line."""
    pts = np.array([[0, 0], [2e-3, 0], [3e-3, 1e-4]])
    cl = vessel.polyline(pts)
    e = (pts[2] - pts[1]) / np.hypot(*(pts[2] - pts[1]))
    P = np.array([pts[2] + 2.0 * e + 3e-5 * np.array([-e[1], e[0]]),   # 2 m past the end
                  [-2.0, -3e-5]])                                        # 2 m before the start
    c, s, t, inv_rho = vessel.nearest(cl, P)
    assert np.allclose(np.hypot(*(P - c).T), 3e-5, rtol=1e-9)
    assert np.allclose(t, [e, [1.0, 0.0]]) and np.all(inv_rho == 0)
    L = 2e-3 + np.hypot(1e-3, 1e-4)
    assert s[0] == pytest.approx(L + 2.0, rel=1e-12) and s[1] == pytest.approx(-2.0, rel=1e-12)
    assert (cl.s_lo, cl.s_hi) == (0.0, pytest.approx(L, rel=1e-15))


def test_catheter_beyond_the_polyline_end_is_flagged_and_not_pushed():
    """A catheter lying along the end ray, 1.5 m past the last point: no penetration (with
    1 m end segments it was 0.5 m, an unbounded force), and every point counted."""
    params = cp.Params(geometry="polyline", polyline=((0.0, 0.0), (3e-3, 0.0)))
    model = cp.build_model(params)
    s = cp.initial_state(model)
    assert cp.outputs(model, s, cp.Inputs())["vessel.beyond_end"] == 0
    s = cp.state.with_state(s, x_b=1.5)
    out = cp.outputs(model, s, cp.Inputs())
    assert out["contact.max_penetration"] == 0 and out["vessel.beyond_end"] == params.n_links
    # partly past: the points beyond x = 3 mm
    s = cp.state.with_state(s, x_b=1.55e-3)
    assert cp.outputs(model, s, cp.Inputs())["vessel.beyond_end"] == 6   # x = 3.05 .. 3.55 mm


def test_bends_are_modelled_to_infinity_unless_a_radius_table_ends():
    model = cp.build_model(cp.Params(alpha=0.1))
    s = cp.state.with_state(cp.initial_state(model), x_b=-5e-4)          # retracted
    assert cp.outputs(model, s, cp.Inputs())["vessel.beyond_end"] == 0
    model = cp.build_model(cp.Params(alpha=0.0, radius_table=((0.0, 6e-4), (1.5e-3, 6e-4))))
    out = cp.outputs(model, cp.initial_state(model), cp.Inputs())
    assert out["vessel.beyond_end"] == 5                                  # x = 1.6 .. 2.0 mm


@pytest.mark.parametrize("kw, name", [
    ({"x_bend": 1e20}, "vessel.x_bend"), ({"x_bend": -11.0}, "vessel.x_bend"),
    ({"R_v": 1e20}, "vessel.R_v"), ({"R_c": 1e-9, "R_v": 1e-9}, "catheter.R_c"),
    ({"link_length": 2.0}, "catheter.link_length"), ({"link_length": 1e-9}, "catheter.link_length"),
    ({"link_length": 0.9, "n_links": 20}, "catheter.link_length"),        # 18 m of catheter
    ({"geometry": "arc", "fillet_radius": 1e3}, "vessel.fillet_radius"),
    ({"fillet_radius": -1e-3}, "vessel.fillet_radius"),
    ({"geometry": "polyline", "polyline": ((0, 0), (3e-3, 0), (1e3, 0))}, "vessel.polyline"),
    ({"radius_table": ((0.0, 6e-4), (0.0, 7e-4))}, "vessel.radius_table"),
    ({"radius_table": ((0.0, 6e-4), (1.0, 0.5))}, "vessel.radius_table"),
    # the straight catheter of t = 0 would lie outside the vessel (0.087 m from its axis)
    ({"x_bend": -1.0, "alpha": 0.0873}, "vessel.x_bend"),
])
def test_geometric_parameters_out_of_range_are_model_errors(kw, name):
    with pytest.raises(cp.ModelError) as e:
        cp.build_model(cp.Params(**kw))
    assert e.value.name == name


def test_geometric_ranges_hold_at_their_limits():
    """The declared limits themselves build and step to finite outputs."""
    for kw in ({"x_bend": 10.0}, {"R_v": 0.1}, {"R_c": 1e-6, "R_v": 1e-6}, {"link_length": 1e-6},
               {"link_length": 1.0, "n_links": 10}, {"x_bend": 0.0}):
        model = cp.build_model(cp.Params(**kw))
        s, out = cp.step(model, cp.initial_state(model), cp.Inputs(K_v=32 * cp.N_PER_MM15), 1e-3)
        assert all(np.all(np.isfinite(v)) for v in out.values()), kw


# ---- issue 13: rounded polyline corners ------------------------------------------------
def test_rounded_polyline_bend_is_the_arc_bend():
    """A three-point polyline with fillet_radius is the bend's arc geometry (distances,
    tangents, turning rates), an independent construction of the same curve."""
    alpha, r, xb = math.radians(25), 1e-3, 2e-3
    cl_arc = vessel.arc_bend(xb, alpha, r)
    pts = np.array([[0.0, 0.0], [xb, 0.0], [xb + 3e-3 * math.cos(alpha), 3e-3 * math.sin(alpha)]])
    cl_poly = vessel.polyline(pts, fillet_radius=r)
    rng = np.random.default_rng(5)
    P = np.column_stack((rng.uniform(1e-3, 3.5e-3, 400), rng.uniform(-4e-4, 1e-3, 400)))
    ca, sa, ta, ka = vessel.nearest(cl_arc, P)
    cpl, sp, tp, kp = vessel.nearest(cl_poly, P)
    assert np.allclose(cpl, ca, atol=1e-15) and np.allclose(tp, ta, atol=1e-12)
    assert np.allclose(kp, ka, rtol=1e-9)
    # the arclength stays the polyline's: continuous, and s_V -/+ d at the tangent points
    d = r * math.tan(alpha / 2)
    T = np.array([[xb - d, 0.0], [xb + d * math.cos(alpha), d * math.sin(alpha)]])
    assert np.allclose(vessel.nearest(cl_poly, T)[1], [xb - d, xb + d], atol=1e-15)
    assert cl_poly.s_hi == pytest.approx(xb + 3e-3)


def test_rounded_polyline_nearest_matches_brute_force():
    pts = np.array([[0, 0], [2e-3, 0], [3e-3, 1e-3], [5e-3, 1.2e-3], [6e-3, 0.5e-3]])
    r = 5e-4
    cl = vessel.polyline(pts, fillet_radius=r)
    # the dense curve: straight pieces and arcs from the centerline's own pieces
    a0, d0 = cl.seg_a.copy(), cl.seg_d.copy()                      # end rays: 1 cm of them
    a0[0] += d0[0] * (1 - 1e-2 / np.hypot(*d0[0])); d0[0] *= 1e-2 / np.hypot(*d0[0])
    d0[-1] *= 1e-2 / np.hypot(*d0[-1])
    curve = [a + np.linspace(0, 1, 4001)[:, None] * dd for a, dd in zip(a0, d0)]
    for c, rr, a0, sw in zip(cl.arc_c, cl.arc_r, cl.arc_a0, cl.arc_sweep):
        th = a0 + np.linspace(0, sw, 4001)
        curve.append(c + rr * np.column_stack((np.cos(th), np.sin(th))))
    curve = np.concatenate(curve)
    rng = np.random.default_rng(6)
    P = np.column_stack((rng.uniform(0.5e-3, 5.5e-3, 300), rng.uniform(-1e-3, 2e-3, 300)))
    c, s, t, _ = vessel.nearest(cl, P)
    db = np.hypot(*(P[:, None, :] - curve[None]).transpose(2, 0, 1)).min(axis=1)
    assert np.allclose(np.hypot(*(P - c).T), db, atol=2e-7)
    assert np.all(np.hypot(*(P - c).T) <= db + 1e-12)
    # the rounded curve has no kinks left for the line contact to split at
    assert vessel.kinks(cl)[0].shape == (0, 2) and vessel.kinks(vessel.polyline(pts))[0].shape == (3, 2)
