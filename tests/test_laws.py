"""Each law once (issue 24): the kernel runs the laws of friction.py, contact.py and
solvers/__init__.py compiled from their one definition (kernel/implicit.py: _laws). Here
the kernel's compiled law and the numpy reference's (the array functions the reference
solver calls) are run on the same constructed edge cases: the static cone's boundary,
zero slip, the mu_d > mu_s clamp, delta = 0, the kink's bisector; and the laws against
closed forms (Eq. 10 and its energy, Eq. 15-16's clamped lines)."""
import math

import numpy as np
import pytest

import catheter_physics as cp
from catheter_physics import contact, forces, friction, solvers
from catheter_physics.contact import Frame
from catheter_physics.kernel import compiled, implicit as k
from test_kernel_step import swept_chains

N = cp.N_PER_MM15
MODES = (friction.FREE, friction.STATIC, friction.KINETIC_POS, friction.KINETIC_NEG, friction.HOLD)


@pytest.fixture(scope="module", autouse=True)
def kernel_loaded():
    compiled.Compiled(cp.build_model(cp.Params(n_links=2)))    # cache.load(): the kernel's target


def test_the_kernel_compiles_the_stage_modules_laws():
    """The kernel's laws are compiled copies of the stage modules' functions (the same
    code object), not rewritten; the cache's freshness covers those modules."""
    for module, fns in ((friction, k._friction), (contact, k._contact), (solvers, k._solvers)):
        assert set(fns) == set(module.POINT_LAWS)
        for name, d in fns.items():
            assert d.py_func.__code__ is getattr(module, name).__code__
    assert {friction, contact, solvers} <= set(k.LAW_MODULES)


def frame_x(n):
    """A frame of n points with the wall's normal +y and tangent +x (a straight wall)."""
    z, o = np.zeros(n), np.ones(n)
    return Frame(delta=o * 1e-5, n=np.stack((z, o), 1), t=np.stack((o, z), 1), inv_rho=z, theta=z,
                 s=z, tc=np.stack((o, z), 1))


def cone_cases():
    """(vn, vt) on, just inside and just outside the static cone of mu_s = 0.08, at zero slip,
    at vn = 0 and unloading, and below/above EPS_DP."""
    mu, e = 0.08, friction.EPS_DP
    vn = 3e-9
    edge = mu * vn * (1 + friction.CONE_TOL) + e
    out = [(vn, edge), (vn, -edge), (vn, np.nextafter(edge, 1)), (vn, -np.nextafter(edge, 1)),
           (vn, mu * vn), (vn, 0.0), (0.0, 0.0), (0.0, 0.5 * e), (0.0, 2 * e), (-1e-12, 0.0),
           (-1e-12, 3e-10), (-0.5 * e, -3e-10), (vn, 1e-6), (vn, -1e-6), (1e-6, 0.5 * e), (2 * e, -2 * e)]
    return np.array(out)


def test_cone_boundary_and_zero_slip():
    """in_cone: inside on the boundary (to CONE_TOL, EPS_DP), outside one ulp beyond it,
    never with vn <= 0; the kernel's compiled law agrees at every case."""
    mu = 0.08
    c = cone_cases()
    ref = friction.in_cone(c[:, 0], c[:, 1], mu)
    assert list(ref[:4]) == [True, True, False, False]
    assert ref[4] and ref[5] and not ref[6] and not ref[9]
    for (vn, vt), r in zip(c, ref):
        assert k._friction["in_cone"](vn, vt, mu) == r


@pytest.mark.parametrize("lam_scale", [0.0, 0.5, 1.0, 1.0 + 0.5e-9, 1.0 + 2e-9, -1.0, -1.0 - 2e-9])
def test_next_mode_kernel_equals_reference(lam_scale):
    """friction.ikuta_next_modes (the reference) and the kernel's compiled next_mode give
    the same mode for every mode, every cone case, and multipliers on either side of their
    bound mu |f_n| (with mu_d > mu_s given: the clamp makes mu_d = mu_s)."""
    f = 0.3
    mu_s, mu_d = friction.coefficients(0.0, 0.08, 0.12, 0.0, 0.0)
    assert mu_d == mu_s == 0.08
    c = cone_cases()
    n = len(c)
    fr = frame_x(n)
    dp = np.stack((c[:, 1], c[:, 0]), 1)    # (vt along x, vn along y)
    for lam_mu in (mu_s, 0.04):
        lam = np.full(n, lam_scale * lam_mu * f)
        for mode in MODES:
            m = np.full(n, mode, np.int8)
            ref = friction.ikuta_next_modes(m, np.ones(n, bool), np.full(n, f), fr, dp, lam,
                                            np.full(n, mu_s), np.full(n, 0.04))
            got = [k._next_mode(float(mode), vn, vt, lam[0], f, mu_s, 0.04) for vn, vt in c]
            assert list(ref) == got, (mode, lam_scale)
    # the multiplier's bound: within it the static/held mode is kept
    held = friction.within_bound(np.array([1.0, 1.0 + 0.5e-9, 1.0 + 2e-9]) * 0.04 * f, 0.04, f)
    assert list(held) == [True, True, False]


def test_ikuta_and_coulomb_point_laws_kernel_equals_reference():
    """ikuta_law and coulomb_law (the reference's arrays) against the compiled one-point
    laws, per mode, at zero slip, at the stick limit and past it; the kinetic force is
    mu_d |f_n| against the sliding direction."""
    c = cone_cases()
    f = np.full(len(c), 0.25)
    lam = np.linspace(-0.03, 0.03, len(c))
    for mode in MODES:
        m = np.full(len(c), mode, np.int8)
        g, mult, cc, parts, dcl = friction.ikuta_law(m, f, c[:, 0], c[:, 1], lam, 0.08, 0.04)
        for i, (vn, vt) in enumerate(c):
            kern = k._ikuta_point(float(mode), f[i], vn, vt, lam[i], 0.04)
            assert kern == (g[i], mult[i], cc[i], *(p[i] for p in parts), dcl[i])
        if mode in (friction.KINETIC_POS, friction.KINETIC_NEG):
            assert np.all(np.abs(g) == friction.kinetic_force(0.04, f))
            assert np.all(np.sign(g) == (-1 if mode == friction.KINETIC_POS else 1))
    k_t = 1e5
    lim = 0.08 * 0.25 / k_t                      # the spring's elongation at the stick limit
    u_old = np.array([0.0, lim, -lim, np.nextafter(lim, 1), 2 * lim, -2 * lim, 0.0, 0.5 * lim])
    vt = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, lim, -0.25 * lim])
    for stuck in (True, False):
        st = np.full(u_old.size, stuck)
        ref = friction.coulomb_law(st, np.full(u_old.size, 0.25), vt, u_old, k_t, 0.08, 0.04)
        assert ref[1][0] and (ref[1][1] == stuck) and not ref[1][4]
        for i in range(u_old.size):
            assert k._coulomb_point(stuck, 0.25, vt[i], u_old[i], k_t, 0.08, 0.04) == tuple(r[i] for r in ref)


def test_coefficients_clamps_and_closed_form():
    """Eq. 15-16: mu = max(mu0 + slope theta, 0), mu_d <= mu_s; the kernel's compiled law
    agrees at the clamps (negative lines, mu_d > mu_s) and between them."""
    theta = np.array([0.0, 0.3, math.pi / 4, math.pi / 2])
    for args in ((0.08, 0.04, 0.0, 0.0), (0.08, 0.12, 0.0, 0.0), (0.08, 0.04, -0.2, 0.1),
                 (0.1, 0.02, 0.3, 0.5), (0.0, 0.0, -1.0, -1.0)):
        mu_s, mu_d = friction.coefficients(theta, *args)
        mu0s, mu0d, ss, sd = args
        assert np.array_equal(mu_s, np.maximum(mu0s + ss * theta, 0.0))
        assert np.array_equal(mu_d, np.minimum(np.maximum(mu0d + sd * theta, 0.0), mu_s))
        assert np.all(mu_d <= mu_s) and np.all(mu_d >= 0)
        for i, th in enumerate(theta):
            assert k._coefficients(th, *args) == (mu_s[i], mu_d[i])


def test_normal_law_closed_form_delta_zero_and_energy():
    """Eq. 10: |f_n| = K_v delta^HERTZ_EXPONENT, its derivative HERTZ_EXPONENT K_v
    delta^(HERTZ_EXPONENT - 1), zero at and below delta = 0; minus the derivative of the
    wall's energy; the kernel's compiled law agrees bit for bit."""
    K_v = 0.5 * N
    delta = np.array([-1e-5, -0.0, 0.0, 5e-324, 1e-12, 3e-6, 1e-4, 2.5e-4])
    f, fp = contact.normal_magnitude(delta, K_v)
    assert f[0] == f[1] == f[2] == fp[2] == 0.0
    pos = delta > 0
    assert np.allclose(f[pos], K_v * delta[pos] ** contact.HERTZ_EXPONENT, rtol=1e-15, atol=0)
    assert np.allclose(fp[pos], contact.HERTZ_EXPONENT * K_v * delta[pos] ** (contact.HERTZ_EXPONENT - 1),
                       rtol=1e-15, atol=0)
    for d in delta[4:]:
        h = d * 1e-6
        fd = (contact.wall_energy(d + h, K_v) - contact.wall_energy(d - h, K_v)) / (2 * h)
        assert fd == pytest.approx(contact.normal_magnitude(d, K_v)[0], rel=1e-8)
        fd = (contact.normal_magnitude(d + h, K_v)[0] - contact.normal_magnitude(d - h, K_v)[0]) / (2 * h)
        assert fd == pytest.approx(contact.normal_magnitude(d, K_v)[1], rel=1e-8)
    for i, d in enumerate(delta):
        assert k._normal_magnitude(d, K_v) == (f[i], fp[i])
    # too deep: past PENETRATION_MAX of R_c into a wall (K_v > 0), or NaN
    R_c = 5e-4
    edge = contact.PENETRATION_MAX * R_c
    cases = np.array([0.0, edge, np.nextafter(edge, 1), np.nan, 1.0])
    for K_v, expect in ((1.0, [False, False, True, True, True]), (0.0, [False, False, False, True, False])):
        deep = contact.too_deep(cases, R_c, K_v)
        assert list(deep) == expect
        for d, r in zip(cases, deep):
            assert k._contact["too_deep"](d, R_c, K_v) == r


def test_substeps_kernel_equals_reference():
    for dt, h in ((1e-3, 1e-3), (1e-3 * (1 + 1e-10), 1e-3), (1e-3 * (1 + 1e-8), 1e-3), (2e-2, 1e-3), (1e-9, 1e-3)):
        assert k._substeps(dt, h) == solvers.substeps(dt, h)
    assert solvers.substeps(1e-3 * (1 + 1e-10), 1e-3) == 1 and solvers.substeps(1e-3 * (1 + 1e-8), 1e-3) == 2


KINK = dict(geometry="polyline", R_v=6e-4, polyline=((0.0, 0.0), (1.5e-3, 0.0), (1.5e-3, 2e-3)))


@pytest.mark.parametrize("contact_model", [1, 2], ids=["points", "line"])
def test_the_kinks_bisector(contact_model):
    """A right-angle kink: chains whose link ends lie on, and links that cross, the inner
    bisector (where the wall's normal jumps) give the kernel the reference's normal forces
    and frames (points), or link resultants and split (line: forces.line_split)."""
    params = cp.Params(n_links=10, contact_model=contact_model, **KINK)
    model = cp.build_model(params)
    u = cp.Inputs(K_v=32 * N)
    kern = compiled.Compiled(model)
    kern.set_inputs(u)
    crossed = 0
    for s, phi, P, fr in swept_chains(kern, model, (0.0, 0.3, math.pi / 4, 0.9), np.linspace(1e-4, 9e-4, 33)):
        if contact_model == 1:
            f, _ = contact.normal_force(fr, u.K_v)
            assert np.allclose(kern.wk[k.W_NX], fr.n[:, 0], rtol=0, atol=1e-13)
            assert np.allclose(kern.wk[k.W_NY], fr.n[:, 1], rtol=0, atol=1e-13)
        else:
            U = np.stack((np.cos(phi), np.sin(phi)), 1)
            a_s, _ = forces.line_split(model, P, U)
            crossed += int(np.sum(a_s != 0.5))
            f = forces.line_nodes(model, u, s.x_b, phi)[2].sum(axis=1)
        assert np.allclose(kern.wk[k.W_F], f, rtol=1e-12, atol=1e-300)
    # points on the bisector itself: x = 1.5e-3 - a, y = a (equidistant from both legs)
    a = np.linspace(1e-5, 5e-4, 9)
    P = np.stack((1.5e-3 - a, a), 1)
    fr = contact.frame(model.centerline, P, np.full(a.size, math.pi / 4), params.R_c, params.R_v)
    seg, arc, rs, rR, _, _, _ = k._geometry(kern.geo)
    for i in range(a.size):
        got = k._frame_at(seg, arc, rs, rR, params.R_c, params.R_v, P[i, 0], P[i, 1],
                          math.cos(math.pi / 4), math.sin(math.pi / 4))
        assert got[:2] == pytest.approx(tuple(fr.n[i]), abs=1e-13)
        assert got[7] == pytest.approx(fr.delta[i], abs=1e-15)
    if contact_model == 2:
        assert crossed > 0
