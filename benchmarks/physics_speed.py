"""Physics library speed (issue 2): wall time per simulated second of the paper scenario
(alpha = 12 deg, ET set, 1 ms steps) at n = 20, 100, 1000 links, and the explicit paper
scheme at equal tip accuracy. Prints a table and writes benchmarks/physics_speed.md.

    python benchmarks/physics_speed.py [--quick]

Each case runs a short window (the per-step cost is steady after the first contacts) and
is scaled to one simulated second; all cases run in one process, one after another.
"""
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

import catheter_physics as cp

DEG = math.pi / 180
U = cp.Inputs(K_v=32 * cp.N_PER_MM15)


def machine():
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
    import os, scipy
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"{cpu}, {os.cpu_count()} cores, load average {load} (shared machine); "
            f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}")


def wall_per_sim_second(params, window, dt, warmup=3):
    """Wall seconds per simulated second over `window` after `warmup` steps; (w, state, out)."""
    model = cp.build_model(params)
    s = cp.initial_state(model)
    for _ in range(warmup):
        s, _ = cp.step(model, s, U, dt)
    k = max(1, int(round(window / dt)))
    t0 = time.perf_counter()
    for _ in range(k):
        s, out = cp.step(model, s, U, dt)
    return (time.perf_counter() - t0) / (k * dt), s, out


def tip(out):
    return np.array([out["tip.x"], out["tip.y"]])


def main(quick=False):
    rows = []
    per_step = {}
    for n, window in [(20, 0.05), (100, 0.02), (1000, 0.005 if not quick else 0.002)]:
        w, _, _ = wall_per_sim_second(cp.Params(n_links=n, alpha=12 * DEG), window, 1e-3)
        per_step[n] = w * 1e-3
        rows.append((f"implicit (default), n = {n}, dt = 1 ms", w, 1 / w))
    # equal accuracy: both against a converged implicit reference over a 2 ms window
    T = 2e-3
    p = cp.Params(alpha=12 * DEG)
    model = cp.build_model(p)
    s = cp.initial_state(model)
    for _ in range(int(T / 1e-5)):
        s, ref = cp.step(model, s, U, 1e-5)
    w_imp, _, o_imp = wall_per_sim_second(p, T, 1e-3, warmup=0)
    w_exp, _, o_exp = wall_per_sim_second(p.replace(solver="paper"), T, 1e-3, warmup=0)
    e_imp = np.linalg.norm(tip(o_imp) - tip(ref)) * 1e3
    e_exp = np.linalg.norm(tip(o_exp) - tip(ref)) * 1e3
    rows.append((f"implicit, n = 20, 0-2 ms, tip error {e_imp:.1e} mm", w_imp, 1 / w_imp))
    rows.append((f"paper explicit (1e-7 s sub-steps), n = 20, 0-2 ms, tip error {e_exp:.1e} mm", w_exp, 1 / w_exp))
    growth = math.log(per_step[1000] / per_step[100]) / math.log(10)
    lines = ["# Physics library speed", "", f"Machine: {machine()}", "",
             "`python benchmarks/physics_speed.py` — wall time per simulated second, all cases in one run.", "",
             "| case | wall s per simulated s | x real time |", "|---|---|---|"]
    lines += [f"| {c} | {w:.3g} | {r:.3g} |" for c, w, r in rows]
    lines += ["", f"Cost per step growth n = 100 -> 1000: n^{growth:.2f}.",
              f"Default vs paper scheme at equal (or better) tip accuracy: {w_exp / w_imp:.0f}x cheaper.", "",
              "Targets (issue 2): n = 20 >= 50x real time; n = 1000 >= real time; growth <= n^1.2;",
              "default >= 1000x cheaper than the paper scheme. See the status lines below.", ""]
    x20 = 1 / (per_step[20] * 1e3)
    x1000 = 1 / (per_step[1000] * 1e3)
    lines += [f"- n = 20: {x20:.3g}x real time: {'met' if x20 >= 50 else 'NOT met'}",
              f"- n = 1000: {x1000:.3g}x real time: {'met' if x1000 >= 1 else 'NOT met'}",
              f"- growth n^{growth:.2f}: {'met' if growth <= 1.2 else 'NOT met'}",
              f"- default vs paper {w_exp / w_imp:.0f}x: {'met' if w_exp / w_imp >= 1000 else 'NOT met'}"]
    text = "\n".join(lines) + "\n"
    print(text)
    if not quick:
        Path(__file__).with_name("physics_speed.md").write_text(text)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
