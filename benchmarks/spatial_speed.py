"""3D rod speed (catheter_physics.spatial) beside the planar kernel, per 1 ms step.

    python benchmarks/spatial_speed.py [--rounds 5] [--ns 20 200 1000]

Table 1's chain (K_c = 8.9e-3 N m/rad, l = 0.1 mm, c_j = 1e-8 N m s/rad) inserted at
1 mm/s. The contact rows are the paper scenario (ET's K_v, alpha = 12 deg, x_bend = n l):
  planar kernel, paper    the planar compiled stepper (kernel.compiled) on the paper
                          scenario with its friction (ET's mu): the product today
  planar kernel, mu = 0   the same, friction off
  3D, paper               spatial.Rod.step in the same bend (spatial.vessel.bend) with
                          ET's friction (11 x 11 blocks per link, the mode rounds)
  3D, paper, mu = 0       the same, frictionless point contact (9 x 9 blocks per link)
and free rods (a tip pre-curved at 500 1/m over its distal 1 mm):
  planar kernel, free     the planar stepper, the pre-curved rod in a straight vessel of
                          R_v = 0.1 m (no contact)
  3D, free in plane       spatial.Rod.step, the same rod (3 unknowns per link, not 1)
  3D, spin + tip load     the same rod spun at 1 rad/s under a dead tip force
                          0.3 EI/L^2 along z and a tip moment 0.1 EI/L about x
Each path starts from a state 20 steps in (the tip load ramped in), takes a window of
steps per round; rounds alternate the order; the table gives the min and median over
rounds of the wall time per step and the real-time factor (1 ms / step time). Writes
spatial_speed.md with the machine and its load (shared machine: read ratios).
"""
import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
sys.path.insert(0, str(ROOT))

import catheter_physics as cp  # noqa: E402
from catheter_physics import spatial  # noqa: E402
import catheter_physics.spatial.vessel  # noqa: E402,F401
from catheter_physics.spatial import joints  # noqa: E402

DT = 1e-3
WARMUP = 20
WINDOW = {20: 200, 200: 40, 1000: 10}
KAPPA0, L_C = 500.0, 1e-3


def machine():
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.processor())
    import numba
    return f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}"


def load():
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def paper(n, mu=True):
    vals = {**cp.read_ssv(ROOT / "models/parameters/catheter_table1.ssv"),
            **cp.read_ssv(ROOT / "models/parameters/ET.ssv"), "vessel.alpha": math.radians(12.0)}
    if not mu:
        vals.update({"vessel.mu_s0": 0.0, "vessel.mu_d0": 0.0})
    return cp.apply(cp.Params(n_links=n), cp.Inputs(), vals)


def planar(n, case):
    if case != "free":
        p, u = paper(n, case == "paper")
    else:
        q0 = joints.rest_strain(n, 1e-4, KAPPA0, L_C, 0.0)[:, 2]
        p, u = cp.Params(n_links=n, q0=tuple(q0), R_v=0.1, alpha=0.0), cp.Inputs()
    st = cp.stepper_for(cp.build_model(p))
    assert type(st).__name__ == "Compiled", "the planar kernel does not run here"
    st.set_inputs(u)
    for _ in range(WARMUP):
        st.step(DT)
    return window(st)


def window(st):
    """run(steps): the stepper st (a planar Stepper or a spatial.Rod) stepped from its
    present state, restored before every window."""
    s0 = st.state()
    def run(steps):
        st.load(s0)
        for _ in range(steps):
            st.step(DT)
    return run


def rod3d(n, spin, vessel=False, mu=False):
    if vessel:
        p2, u2 = paper(n, mu)
        m = cp.build_model(p2)
        rod = spatial.Rod(spatial.Params(n_links=n, link_length=p2.link_length, K_c=p2.K_c, R_c=p2.R_c),
                          spatial.vessel.bend(m.x_bend, p2.alpha, 0.0, 0.0, R_v=p2.R_v))
        rod.set_inputs(spatial.Inputs(K_v=u2.K_v, mu_s0=u2.mu_s0, mu_d0=u2.mu_d0, mu_s_slope=u2.mu_s_slope,
                                      mu_d_slope=u2.mu_d_slope))
        for _ in range(WARMUP):
            rod.step(DT)
        return window(rod)
    p = spatial.Params(n_links=n, tip_curvature=KAPPA0, tip_length=L_C)
    rod = spatial.Rod(p)
    L, EI = n * p.link_length, p.K_c * p.link_length
    F, M = (0.0, 0.0, 0.3 * EI / L ** 2), (0.1 * EI / L, 0.0, 0.0)
    for k in range(1, WARMUP + 1):
        s = k / WARMUP if spin else 0.0
        rod.set_inputs(spatial.Inputs(omega_proximal=1.0 if spin else 0.0,
                                      F_ext=tuple(s * f for f in F), M_ext=tuple(s * m for m in M)))
        rod.step(DT)
    return window(rod)


PATHS = {"planar kernel, paper": lambda n: planar(n, "paper"), "planar kernel, mu = 0": lambda n: planar(n, "mu0"),
         "3D, paper": lambda n: rod3d(n, False, vessel=True, mu=True),
         "3D, paper, mu = 0": lambda n: rod3d(n, False, vessel=True),
         "planar kernel, free": lambda n: planar(n, "free"),
         "3D, free in plane": lambda n: rod3d(n, False), "3D, spin + tip load": lambda n: rod3d(n, True)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--ns", type=int, nargs="+", default=list(WINDOW))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "spatial_speed.md"))
    a = ap.parse_args()
    load0 = load()
    rows = []
    for n in a.ns:
        steps = WINDOW.get(n, 20)
        runs = {name: make(n) for name, make in PATHS.items()}
        for run in runs.values():
            run(1)                                  # compiled, cached
        times = {name: [] for name in runs}
        for r in range(a.rounds):
            order = list(runs) if r % 2 == 0 else list(runs)[::-1]
            for name in order:
                t = time.perf_counter()
                runs[name](steps)
                times[name].append((time.perf_counter() - t) / steps)
        for name in runs:
            lo, med = min(times[name]), statistics.median(times[name])
            rows.append((n, name, steps, lo, med))
            print(f"n = {n:5d}  {name:22s} {lo * 1e6:10.1f} {med * 1e6:10.1f} us  {DT / med:8.2f}x real time", flush=True)
    lines = ["# 3D rod speed beside the planar kernel", "",
             f"`python benchmarks/spatial_speed.py --rounds {a.rounds} --ns {' '.join(map(str, a.ns))}` "
             "(the paths: the script's docstring). The 3D paper rows with and without friction sit beside "
             "the planar ones.", "",
             f"Machine: {machine()}. Load average (1, 5, 15 min): {load0} at the start, {load()} at the end "
             "(a machine shared with other jobs: read ratios, not absolute times).", "",
             "| n | path | steps per round | min µs / step | median µs / step | real-time factor (median) |",
             "|---:|---|---:|---:|---:|---:|"]
    lines += [f"| {n} | {name} | {steps} | {lo * 1e6:.1f} | {med * 1e6:.1f} | {DT / med:.2f} |"
              for n, name, steps, lo, med in rows]
    Path(a.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
