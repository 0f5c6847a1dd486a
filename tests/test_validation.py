"""The model against classical mechanics (harness/validation.py's independent references):
the elastica, beam theory, energy and friction-work balances, the friction cone, and
convergence in the number of links (through the FMU) and in the step size. The full
tables are the report (`python -m harness validation --out docs/validation.md`); these
are the same checks on fewer cases, each with a number that can fail."""
import math

import numpy as np
import pytest

from fmu_util import built_fmu
from harness import validation as V

slow = pytest.mark.slow   # library runs of seconds each (no FMU)


# ---- the references themselves -------------------------------------------------------
@pytest.mark.parametrize("load, y, dx", [(1.0, 0.30172, 0.05643), (2.0, 0.49346, 0.16064),
                                         (5.0, 0.71379, 0.38763)])
def test_elastica_reference_against_the_classical_table(load, y, dx):
    # tip-loaded cantilever, P L^2 / EI = load: tip deflection / L and shortening / L as
    # tabulated by Bisshopp & Drucker (1945) / Mattiasson (1981)
    tip = V.elastica(1.0, 1.0, [1.0], [[0.0, load]])
    assert tip[1] == pytest.approx(y, abs=2e-5)
    assert 1 - tip[0] == pytest.approx(dx, abs=2e-5)


def test_elastica_reference_small_load_is_beam_theory():
    EI, L, P = 8.9e-7, 2e-3, 1e-6
    tip = V.elastica(EI, L, [L], [[0.0, P]])
    assert tip[1] == pytest.approx(P * L ** 3 / (3 * EI), rel=1e-6)
    assert V.beam_tip_force(EI, L, tip[1]) == pytest.approx(P, rel=1e-6)


def test_elastica_reference_with_two_loads_superposes_at_small_load():
    EI, L = 1.0, 1.0
    both = V.elastica(EI, L, [0.5, 1.0], [[0, 1e-6], [0, 2e-6]])
    # beam theory: P a^2 (3L - a) / 6EI for a load P at a
    w = 1e-6 * 0.25 * 2.5 / 6 + 2e-6 / 3
    assert both[1] == pytest.approx(w, rel=1e-5)


def test_bend_geometry():
    a = math.radians(30)
    b = V.Bend(1.0, a, 0.1)
    d, n, t = b.frame(np.array([[0.5, 0.2], [1.0 + math.cos(a) + 0.3 * math.sin(a), math.sin(a) - 0.3 * math.cos(a)], [1.0, -0.1]]))
    assert d == pytest.approx([0.2, 0.3, 0.1])
    assert n[0] == pytest.approx([0, 1]) and t[0] == pytest.approx([1, 0])
    assert n[1] == pytest.approx([math.sin(a), -math.cos(a)])
    assert t[1] == pytest.approx([math.cos(a), math.sin(a)])
    assert n[2] == pytest.approx([0, -1]) and abs(t[2] @ n[2]) < 1e-12      # the vertex
    f = V.Bend(1.0, a, 0.1, fillet=0.5)
    d, n, t = f.frame(np.array([[1.0, 0.0]]))
    # the kink point lies off the fillet: distance to the arc = r / cos(a/2) - r
    assert d[0] == pytest.approx(0.5 / math.cos(a / 2) - 0.5, rel=1e-12)
    assert t[0] == pytest.approx([math.cos(a / 2), math.sin(a / 2)])


@slow
# ---- the model against them ------------------------------------------------------------
def test_defaults_reproduce_the_paper_numbers():
    # regression check against the end states frozen before issue 13's physics
    rows = V.check_paper_defaults(["TT_a05", "TE_a12", "ET_a15", "EE_a25"])
    assert max(r["max_rel_dev"] for r in rows) <= 1e-12


@slow
def test_paper_chain_is_first_order_against_the_elastica():
    # K_c = EI/l per joint (the paper's discretization): softer than the beam, O(1/n)
    rows = V.check_elastica(ns=(20, 40), beam_stiffness=False)
    assert all(r["loaded_points"] == 1 for r in rows)          # a tip load
    assert rows[0]["tip_angle_deg"] > 25                      # large deflection
    assert 0.07 < rows[0]["error"] < 0.10
    assert 0.9 < rows[1]["order_error"] < 1.1


@slow
def test_beam_stiffness_matches_the_elastica():
    rows = V.check_elastica(ns=(20, 40, 80), beam_stiffness=True)
    assert rows[-1]["error"] < 0.01
    assert rows[-1]["order_error"] > 0.9
    assert rows[-1]["error"] < rows[0]["error"]


@slow
def test_small_deflection_wall_force_is_beam_theory():
    rows = V.check_beam_force(ns=(80,), beam_stiffness=True)
    assert rows[0]["error"] < 0.01
    # what is left is the wall's axial push (beam-column): with it, within 0.2 %
    assert rows[0]["error_column"] < 0.002 and rows[0]["error_column"] < rows[0]["error"]


@slow
def test_frictionless_insertion_energy_balance():
    rows = V.check_energy(hs=(1e-3, 5e-4))
    kink = [r for r in rows if r["fillet_mm"] == 0]
    fillet = [r for r in rows if r["fillet_mm"] > 0]
    # the fillet: balanced to the integration error, falling faster than first order
    assert abs(fillet[0]["residual_rel"]) < 3e-6
    assert abs(fillet[1]["residual_rel"]) < abs(fillet[0]["residual_rel"]) / 2.5
    # the kink: the snaps leave a residual, still small, and shrinking with h
    assert abs(kink[0]["residual_rel"]) < 5e-3
    assert abs(kink[1]["residual_rel"]) < abs(kink[0]["residual_rel"])
    assert kink[0]["max_jump_nJ"] > 100 * fillet[0]["max_jump_nJ"]


@slow
def test_friction_work_equals_dissipation():
    rows = V.check_energy(hs=(1e-3, 5e-4), fillets=(1e-3,), friction=True)
    assert rows[0]["D_f_uJ"] > 0.3 * rows[0]["W_uJ"]               # friction matters here
    assert abs(rows[0]["friction_rel"]) < 4e-3
    assert abs(rows[1]["friction_rel"]) < 0.6 * abs(rows[0]["friction_rel"])


@slow
@pytest.mark.parametrize("set_name, alpha", [("EE", 15), ("TE", 25)])
def test_friction_cone(set_name, alpha):
    r = V.check_cone(set_name, alpha)
    assert 0 < r["max_ft_over_mu_s_fn"] <= 1 + 1e-9
    assert r["max_positive_work_m"] <= 1e-15


@slow
def test_line_contact_force_is_the_integral_along_the_link():
    # the model's Gauss nodes per link against 128 here: per link within 0.1 % of the
    # total (the largest relative errors sit on the nearly unloaded links)
    for r in V.check_line_force():
        assert r["links_loaded"] >= 3
        assert r["quadrature_here"] < 1e-5
        assert r["total_rel_diff"] < 1e-3 and r["max_link_diff"] < 1e-3


@slow
def test_line_contact_energy_and_friction_work():
    (e,) = V.check_energy(hs=(1e-3,), fillets=(1e-3,), line=True)
    assert abs(e["residual_rel"]) < 1e-4
    (f,) = V.check_energy(hs=(1e-3,), fillets=(1e-3,), friction=True, line=True)
    assert f["D_f_uJ"] > 0.3 * f["W_uJ"]
    assert abs(f["friction_rel"]) < 5e-3
    for c in (V.check_cone("ET", 15, line=True), V.check_cone("EE", 15, line=True),
              V.check_cone("EE", 15, fillet=1e-3, line=True)):
        assert 0 < c["max_ft_over_mu_s_fn"] <= 1 + 1e-9 and c["max_positive_work_m"] <= 1e-15


@slow
def test_step_size_convergence_is_first_order():
    c = V.check_convergence_h(hs=(5e-4, 2.5e-4, 1.25e-4, 6.25e-5))
    for q in ("tip_y", "F_x"):
        assert all(0.8 < o < 1.2 for o in c[q]["orders"])
    # the step matters in this case: 0.5 ms is 3e-5 away from the limit in tip.y
    assert abs(c["tip_y"]["values"][0] / c["tip_y"]["limit"] - 1) > 1e-5


@slow
def test_paper_chain_does_not_converge_in_n():
    # points with K_v per point and K_c per joint: refining adds wall stiffness (issue 13)
    c = V.check_convergence_n("points, K_c", ns=(20, 40, 80))
    assert c["tip_y"]["ratios"][0] < 1.2 and c["F_x"]["ratios"][0] < 1.2


@pytest.mark.fmu
def test_line_contact_and_beam_stiffness_converge_through_the_fmu():
    # ET 15 deg, 0.4 s, 2 mm at n = 20..160, at the paper's kink and with a 1 mm fillet:
    # tip.y and the time-mean of proximal.F_x meet issue 13's criterion; F_x at 0.4 s
    # agrees to 1e-4 over n: its differences are a ripple in time (docs/validation.md 8)
    # whose amplitude shrinks faster than the criterion asks, at the kink with the
    # period l/v of the coarser chain
    for v in ("line, EI", "line, EI, 1 mm fillet"):
        c = V.fmu_convergence(v, fmu_for=built_fmu)
        for q, ratio, from_limit, ok in V.done_when(c, ("tip_y", "F_x_mean")):
            assert ok, (v, q, ratio, from_limit)
        F = c["F_x"]["values"]
        assert (max(F) - min(F)) / abs(F[-1]) < 1e-4, v
        amp = [r["max"] for r in c["ripple"]]
        assert all(a > 3 * b for a, b in zip(amp, amp[1:])), (v, amp)
        if v == "line, EI":
            for n, r in zip(c["ns"], c["ripple"]):
                v_ins = V.conv_values(n, {})["v_proximal"]
                assert abs(r["period"] * n * v_ins / V.L_FIXED - 1) < 0.01, (n, r["period"])
        assert max(c["drops"]) < 1e-4, v                         # no sawtooth (N)
        lib = V.check_convergence_n(v, ns=(160,))
        assert c["tip_y"]["values"][-1] == pytest.approx(lib["tip_y"]["values"][0], rel=1e-9)
        assert c["F_x"]["values"][-1] == pytest.approx(lib["F_x"]["values"][0], rel=1e-9)


@pytest.mark.fmu
@pytest.mark.xfail(strict=True, reason="issue 13's criterion on proximal.F_x at 0.4 s does not "
                   "hold as written at the paper's kink (docs/validation.md section 8)")
def test_line_contact_and_beam_stiffness_meet_the_issue_criterion_at_the_kink():
    c = V.fmu_convergence("line, EI", fmu_for=built_fmu)
    assert all(ok for *_, ok in V.done_when(c))


@pytest.mark.slow   # renders figures with matplotlib (1-3 s)
def test_convergence_figure_keeps_its_keys_off_the_data(tmp_path):
    # the figure of the report's section 7 from made-up studies: save(strict=True) refuses
    # a key over the data, a panel without its letter, text too small for the page
    ns = list(V.NS)
    ela = {"K_c = EI/l": [{"n": n, "error": 1.7 / n} for n in ns],
           "catheter.EI": [{"n": n, "error": 0.5 / n ** 2} for n in ns]}
    study = {"ns": ns, **{q: {"diffs": np.array([1e-3, 4e-4, 1.6e-4]), "values": np.ones(4)}
                          for q in ("tip_y", "F_x")}}
    V.plot_convergence(ela, dict.fromkeys(V.CONV_VARIANTS, study), tmp_path / "convergence")
    assert (tmp_path / "convergence.png").stat().st_size > 0
    assert (tmp_path / "convergence.svg").is_file()
