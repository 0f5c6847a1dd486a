"""Virtual friction apparatus (harness.apparatus): its mechanics against limits derived by
hand (see the module docstring), the ball's statics, breakaway, noise and the trial format."""
import json
import math

import numpy as np
import pytest

from harness.apparatus import add_noise, generate, parse_mu, simulate_trial
from harness.identify import K_N_PER_MM, L_MM
from harness.trials import CHANNELS, read_trials


def tan(deg):
    return math.tan(math.radians(deg))


def mu_of(s, alpha_deg):
    """F_v / F_n with F_n from the ball's forces (Eq. 1), positive-load samples."""
    a = math.radians(alpha_deg)
    F_s = L_MM * K_N_PER_MM * np.tan(np.radians(s["theta_deg"]))
    F_n = s["F_a_N"] * math.cos(a) + F_s * math.sin(a)
    ok = F_n > 0
    return s["F_v_N"][ok] / F_n[ok], s[ok]


def test_mindlin_half_space_sticks_with_vertical_shaft():
    # c_t = 1: F_v/F_n = d_t/d_n. With the shaft vertical (theta = 0, F_s = 0) the ball
    # moves straight down, d_t/d_n = tan(alpha), so F_v/F_n = tan(alpha) balances the ball
    # horizontally with no spring force: theta = 0 is the exact solution at every load.
    al = 5.0
    s = simulate_trial(al, 32.0, 0.2, 0.1, kt_ratio=1.0, rate=100)
    mu, s = mu_of(s, al)
    assert np.abs(s["theta_deg"]).max() < 1e-9
    np.testing.assert_allclose(mu, tan(al), rtol=1e-9)
    # d_n = y cos(alpha) (Eq. 4 at theta = 0); vertical balance F_a = F_n cos a + F_v sin a
    # = F_n (cos a + tan a sin a) = F_n / cos a
    ca = math.cos(math.radians(al))
    np.testing.assert_allclose(s["F_a_N"], 32.0 * (s["y_mm"] * ca) ** 1.5 / ca, rtol=1e-9)


def test_small_load_spring_holds_the_shaft():
    # at vanishing load the spring k is far stiffer than the contact (K_v sqrt(d_n) -> 0):
    # theta -> 0, d_t/d_n -> tan(alpha) and F_v/F_n = c_t d_t/d_n -> c_t tan(alpha)
    al, c = 12.0, 0.01
    s = simulate_trial(al, 32.0, 0.5, 0.1, kt_ratio=c, y=[1e-16, 1e-15])
    mu, _ = mu_of(s, al)
    np.testing.assert_allclose(mu, c * tan(al), rtol=1e-4)


def test_large_load_contact_dominates():
    # contact far stiffer than the spring: F_s << F_n, so mu = tan(a) - F_s/(F_n cos a) -> tan a
    al = 5.0
    s = simulate_trial(al, 1e4, 0.2, 0.1, kt_ratio=0.01, y=[0.5, 1.0])
    mu, _ = mu_of(s, al)
    np.testing.assert_allclose(mu, tan(al), rtol=1e-3)


def test_ball_statics_hold_in_every_sample():
    # the tangential part of the ball's balance, which the reduction does not use:
    # F_v = F_a sin(alpha) - F_s cos(alpha)
    for al, mu_s, mu_d in ((8.0, 0.1064, 0.0668), (20.0, 0.05, 0.026)):
        s = simulate_trial(al, 32.0, mu_s, mu_d, rate=200)
        a = math.radians(al)
        F_s = L_MM * K_N_PER_MM * np.tan(np.radians(s["theta_deg"]))
        np.testing.assert_allclose(s["F_v_N"], s["F_a_N"] * math.sin(a) - F_s * math.cos(a), atol=1e-11)


def test_breakaway_at_mu_s_then_sliding_at_mu_d():
    al, mu_s, mu_d = 12.0, 0.0876, 0.0532
    s = simulate_trial(al, 32.0, mu_s, mu_d, rate=1000)
    mu, s = mu_of(s, al)
    b = int(np.argmax(mu))
    assert mu[b] == pytest.approx(mu_s, rel=1e-9)          # the recorded breakaway instant
    assert np.all(np.diff(mu[:b + 1]) > 0)                  # stick: the ratio rises to mu_s
    np.testing.assert_allclose(mu[b + 1:], mu_d, rtol=1e-9)  # kinetic from then on
    assert b >= 10   # observable: >= 10 samples of the stick phase at 1 kHz (~15 um descent)
    # sliding swings the shaft: theta grows and d_t runs far beyond the stick phase's
    assert s["theta_deg"][-1] > 1.0


def test_never_slides_when_tan_alpha_below_mu_s():
    # the stick ratio is bounded by tan(alpha) (its large-load limit), so mu_s > tan(alpha)
    # is never reached: no drop, mu keeps rising below tan(alpha)
    al = 5.0
    s = simulate_trial(al, 32.0, tan(al) + 0.01, 0.05, rate=200)
    mu, _ = mu_of(s, al)
    assert np.all(np.diff(mu) > 0) and mu.max() < tan(al)


def test_slides_at_first_contact_when_stick_ratio_starts_above_mu_s():
    # c_t tan(alpha) >= mu_s: even the smallest load breaks away, no stick phase to record
    al = 20.0
    s = simulate_trial(al, 32.0, 0.05, 0.03, kt_ratio=0.5, rate=200)
    mu, _ = mu_of(s, al)
    np.testing.assert_allclose(mu, 0.03, rtol=1e-9)


def test_breakaway_scales_with_k_over_K_v_squared():
    # the only length scale of the small-angle problem is (k/K_v)^2 (the spring against
    # the contact's K_v sqrt(d_n)): doubling K_v shrinks the breakaway descent 4-fold
    def y_break(K_v):
        s = simulate_trial(12.0, K_v, 0.0876, 0.0532, rate=100, depth=0.5)
        mu, s = mu_of(s, 12.0)
        return s["y_mm"][np.argmax(mu)]
    assert y_break(16.0) / y_break(32.0) == pytest.approx(4, rel=0.01)


def test_noise_is_relative_and_seeded():
    s = simulate_trial(12.0, 32.0, 0.0876, 0.0532, rate=500)
    n1 = add_noise(s, 0.02, np.random.default_rng(1))
    n2 = add_noise(s, 0.02, np.random.default_rng(1))
    ok = s["F_a_N"] > 0
    for c in ("y_mm", "theta_deg", "F_a_N", "F_v_N"):
        rel = n1[c][ok] / s[c][ok] - 1
        assert rel.std() == pytest.approx(0.02, rel=0.15), c
        np.testing.assert_array_equal(n1[c], n2[c])
    np.testing.assert_array_equal(n1["t_s"], s["t_s"])


def test_generate_writes_the_trial_format(tmp_path):
    trials = generate(tmp_path, 32.0, (0.144, -0.0047), (0.094, -0.0034), alphas=(8, 15), specimens=2,
                      noise=0.01, seed=7, rate=100, command="python -m harness apparatus ...")
    back = read_trials(tmp_path)
    assert [m for m, _ in back] == [m for m, _ in trials]
    assert [(m["alpha_deg"], m["specimen"]) for m, _ in back] == [(8, "1"), (8, "2"), (15, "1"), (15, "2")]
    for (_, a), (_, b) in zip(trials, back):
        for c in CHANNELS:
            np.testing.assert_allclose(a[c], b[c], rtol=1e-9)
    assert (tmp_path / "trials.csv").read_text().splitlines()[0] == "file,alpha_deg,specimen"
    assert (tmp_path / "a8_s1.csv").read_text().splitlines()[0] == "t_s,y_mm,theta_deg,F_a_N,F_v_N"
    truth = json.loads((tmp_path / "apparatus.json").read_text())
    assert truth["seed"] == 7 and truth["K_v_N_per_mm1.5"] == 32.0
    readme = (tmp_path / "README.md").read_text()
    assert "SYNTHETIC" in readme and "seed 7" in readme
    # specimens of one alpha differ only by their noise
    assert not np.array_equal(back[0][1]["F_a_N"], back[1][1]["F_a_N"])


def test_descent_and_sampling():
    s = simulate_trial(15.0, 32.0, 0.0735, 0.043, depth=0.5, speed=2.0, rate=100)
    # 0.5 mm at 2 mm/s = 0.25 s at 100 Hz: 26 grid samples + the breakaway instant
    assert len(s) == 27 and s["y_mm"][-1] == 0.5 and s["t_s"][-1] == pytest.approx(0.25)
    np.testing.assert_allclose(s["y_mm"], 2.0 * s["t_s"])


def test_mu_parsing_and_bad_input(tmp_path):
    assert parse_mu("0.08") == (0.08, 0.0) and parse_mu("0.144,-0.0047") == (0.144, -0.0047)
    with pytest.raises(ValueError, match="give a number or 'a,b'"):
        parse_mu("0.1,0.2,0.3")
    with pytest.raises(ValueError, match=r"alpha = 8 deg mu_s = 0.05, mu_d = 0.06: need 0 <= mu_d <= mu_s"):
        generate(tmp_path, 32.0, (0.05, 0), (0.06, 0), alphas=(8,))
    with pytest.raises(ValueError, match=r"mu_s = -0.011"):
        generate(tmp_path, 32.0, (0.144, -0.0047), (0.0, 0), alphas=(33,))
    with pytest.raises(ValueError, match="K_v = -1"):
        generate(tmp_path, -1.0, (0.1, 0), (0.05, 0))


def test_absolute_sensor_noise_on_y_and_theta(tmp_path):
    # --noise-y-mm / --noise-theta-deg: absolute std whatever the reading (also at y = 0),
    # the forces keep the relative --noise; 0 makes a channel exact
    s = simulate_trial(12.0, 32.0, 0.0876, 0.0532, rate=2000)
    n = add_noise(s, 0.03, np.random.default_rng(4), noise_y_mm=0.02, noise_theta_deg=0.2)
    assert (n["y_mm"] - s["y_mm"]).std() == pytest.approx(0.02, rel=0.05)
    assert (n["theta_deg"] - s["theta_deg"]).std() == pytest.approx(0.2, rel=0.05)
    assert n["y_mm"][0] != 0.0                      # absolute: the first-contact sample too
    ok = s["F_a_N"] > 0
    assert (n["F_a_N"][ok] / s["F_a_N"][ok] - 1).std() == pytest.approx(0.03, rel=0.1)
    exact = add_noise(s, 0.03, np.random.default_rng(4), noise_y_mm=0.0, noise_theta_deg=0.0)
    np.testing.assert_array_equal(exact["y_mm"], s["y_mm"])
    np.testing.assert_array_equal(exact["theta_deg"], s["theta_deg"])
    # through the CLI: recorded in apparatus.json, the command and the README
    from harness import cli
    assert cli.main(["apparatus", "--kv", "32", "--mu-s", "0.1", "--mu-d", "0.05", "--alphas", "12",
                     "--specimens", "1", "--noise", "0.03", "--noise-y-mm", "0.02", "--noise-theta-deg", "0.2",
                     "--rate", "100", "--out", str(tmp_path)]) == 0
    truth = json.loads((tmp_path / "apparatus.json").read_text())
    assert (truth["noise_rel"], truth["noise_y_mm"], truth["noise_theta_deg"]) == (0.03, 0.02, 0.2)
    assert "--noise-y-mm 0.02 --noise-theta-deg 0.2" in truth["command"]
    assert "absolute y 0.02 mm, theta 0.2 deg" in (tmp_path / "README.md").read_text()
    with pytest.raises(ValueError, match="noise_y_mm = -1"):
        generate(tmp_path, 32.0, (0.1, 0), (0.05, 0), noise_y_mm=-1)
