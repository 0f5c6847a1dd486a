"""Through fmpy: the 3D FMU (CatheterVessel3D) beside the planar FMU (CatheterVessel), the
free rod at 1 ms communication steps, n = 20 and 200.

    python benchmarks/fmu3d_speed.py [--rounds 5]

Each step is what a master does: setReal(v_proximal) + doStep(1 ms) + getReal(tip.x, tip.y,
proximal.F_x), from a fresh instance: 50 steps untimed, then a timed window. Default
parameters (Table 1's K_c chain), insertion at 1 mm/s, no wall contact:
  planar       CatheterVessel as shipped (the compiled kernel and its native step), in a
               straight vessel wide enough never to be touched (vessel.alpha = 0,
               R_v = 10 mm): the free rod
  3D           CatheterVessel3D (catheter_physics.spatial compiled with numba; every step
               through the face's do_step in Python: it has no native step)
  3D, spin + load   the same with omega_proximal = 1 rad/s and a dead lateral tip force
               tip.F_ext = (0, 1e-4, 1e-4) N: the rod bends out of the plane and twists
Every FMU is built here (build_fmu.py into a temp folder) and unzipped once; one untimed
child per 3D copy compiles its stages into it first. Each (row, n) runs in its own child
process, the rows alternated within each round; the table gives the min and median over
rounds of the CPU and wall time per step. Writes benchmarks/fmu3d_speed.md with the
machine and the load.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NS = (20, 200)
WARMUP = 50
WINDOW = {20: 300, 200: 100}
ROWS = {   # row -> (FMU dimension, start values)
    "planar": (2, {"vessel.alpha": 0.0, "vessel.R_v": 1e-2}),
    "3D": (3, {}),
    "3D, spin + load": (3, {"omega_proximal": 1.0, "tip.F_ext[2]": 1e-4, "tip.F_ext[3]": 1e-4}),
}

CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[5])
from harness.child import Slave
unz, start, warmup, window = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
s = Slave(unz, start=start, unzip_dir=unz, instance_name="bench")
f, vr = s.fmu, {n: v.valueReference for n, v in s.vars.items()}
outs = [vr[n] for n in ("tip.x", "tip.y", "proximal.F_x")]
t = 0.0
def steps(k):
    global t
    for _ in range(k):
        f.setReal([vr["v_proximal"]], [1e-3])
        f.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
        f.getReal(outs)
        t += 1e-3
steps(warmup)
c0, w0 = time.process_time(), time.perf_counter()
steps(window)
cpu, wall = (time.process_time() - c0) / window, (time.perf_counter() - w0) / window
f.terminate()
f.freeInstance()
print(json.dumps({"cpu": cpu, "wall": wall}))
"""


def build(tmp: Path, dim: int, n: int) -> Path:
    """The FMU built and unzipped into tmp; its folder."""
    fmu = tmp / f"d{dim}_n{n}.fmu"
    subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dim", str(dim), "--links",
                    str(n), "--out", str(fmu)], check=True, capture_output=True, cwd=ROOT)
    unz = tmp / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unz)
    return unz


def child(unz: Path, start: dict, warmup: int, window: int) -> dict:
    p = subprocess.run([sys.executable, "-c", CHILD, str(unz), json.dumps(start), str(warmup),
                        str(window), str(ROOT)], capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def machine() -> str:
    import fmpy
    import numba
    import numpy
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor())
    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy "
            f"{numpy.__version__}, numba {numba.__version__}, fmpy {fmpy.__version__}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "fmu3d_speed.md")
    a = ap.parse_args(argv)
    load0 = os.getloadavg()
    times = {(row, n): [] for row in ROWS for n in NS}
    with tempfile.TemporaryDirectory(prefix="fmu3d_speed_") as tmp:
        unz = {(dim, n): build(Path(tmp), dim, n) for dim in (2, 3) for n in NS}
        for n in NS:     # the 3D stages compile into each copy once, untimed
            child(unz[3, n], {}, 1, 1)
        for r in range(a.rounds):
            order = list(ROWS) if r % 2 == 0 else list(reversed(ROWS))
            for n in NS:
                for row in order:
                    dim, start = ROWS[row]
                    times[row, n].append(child(unz[dim, n], start, WARMUP, WINDOW[n]))
    load1 = os.getloadavg()
    lines = [
        "# 3D FMU step cost through fmpy, beside the planar FMU (free rod)", "",
        f"Machine: {machine()}.",
        "Load average (1, 5, 15 min): " + ", ".join(f"{x:.1f}" for x in load0) + " at the start, "
        + ", ".join(f"{x:.1f}" for x in load1) + " at the end: the machine is shared with other "
        "sessions, so absolute times are inflated and noisy; the rows are measured side by "
        "side (child processes alternated per round). The CPU time is the cost of a step; "
        "the wall time adds the waits for a core under this load (a longer timed window is "
        "preempted more often), so the real-time factors by CPU are the ones of an unloaded "
        "machine.", "",
        f"`python benchmarks/fmu3d_speed.py --rounds {a.rounds}`: setReal(v_proximal) + doStep(1 ms) "
        "+ getReal(tip.x, tip.y, proximal.F_x), default parameters, insertion at 1 mm/s, no "
        f"wall; {WARMUP} steps untimed from a fresh instance, then "
        + ", ".join(f"{WINDOW[n]}" for n in NS) + " timed steps for n = "
        + ", ".join(map(str, NS)) + f"; {a.rounds} rounds. µs per step, min / median over "
        "rounds. planar: CatheterVessel as shipped (native kernel step) in a straight 10 mm "
        "vessel it never touches; 3D: CatheterVessel3D (Python step path, numba-compiled "
        "stages); spin + load: omega_proximal = 1 rad/s, tip.F_ext = (0, 1e-4, 1e-4) N.", "",
        "| n | row | CPU µs/step min / med | wall µs/step min / med "
        "| x real time (min CPU / min wall) | / planar (CPU min) |",
        "|---|---|---|---|---|---|",
    ]
    for n in NS:
        base = min(t["cpu"] for t in times["planar", n]) * 1e6
        for row in ROWS:
            cpu = [t["cpu"] * 1e6 for t in times[row, n]]
            wall = [t["wall"] * 1e6 for t in times[row, n]]
            lines.append(f"| {n} | {row} | {min(cpu):.1f} / {statistics.median(cpu):.1f} | "
                         f"{min(wall):.1f} / {statistics.median(wall):.1f} | "
                         f"{1e3 / min(cpu):.3g} / {1e3 / min(wall):.3g} | {min(cpu) / base:.3g} |")
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
