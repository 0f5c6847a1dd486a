"""Sweep throughput on dask: serial (a LocalCluster of 1 worker) vs a LocalCluster of all
cores, measured in one run, for the Fig. 14 sweep (before/after the compiled kernel: the
workers run with CATHETER_VESSEL_KERNEL=numpy, then with numba) and a 1,000-run sweep
(numba).

    python benchmarks/sweep_speed.py [--fig14 models/sweeps/fig14.json] [--n 1000]
                                     [--stop-time 0.02]

Sweeps:
  fig14     models/sweeps/fig14.json: 4 parameter sets x 6 angles = 24 runs of 0.4 s
  n-run     a factorial of K_v x alpha x mu_s0 (10 x 10 x 10 for --n 1000) of the paper
            scenario with a SHORT stop time (--stop-time, default 0.02 s = 20 steps), so
            that per-run overhead matters
Each sweep is run from scratch (a fresh table) on an already started cluster (the start-up
is timed separately). Per-run time is split, from the workers' own timings in the table,
into FMU extract + instantiate (once per worker: the instance is reused), reset, and the
simulation (fmpy's setup + steps + terminate); the rest of the wall time is dask's.
Writes benchmarks/sweep_speed.md with the machine description.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harness import scenario, simulate, sweep  # noqa: E402


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def big_sweep(tmp: Path, n: int, stop: float) -> sweep.Sweep:
    k = round(n ** (1 / 3))
    p = tmp / f"factorial{k ** 3}.json"
    p.write_text(json.dumps({
        "scenario": str(scenario.SCENARIO_DIR / "paper_TT_a05.json"), "stop_time": stop,
        "axes": {"vessel.K_v": {"range": [0.5, 32, k], "scale": "log", "unit": "N/mm1.5"},
                 "vessel.alpha": {"range": [5, 25, k], "unit": "deg"},
                 "vessel.mu_s0": {"range": [0.08, 0.16, k]}},
        "outputs": ["tip.x", "tip.y"], "times": [stop]}))
    return sweep.load(p)


def measure(sw, workers, fmu, tmp, tag="") -> dict:
    t0 = time.perf_counter()
    client = sweep.client_for(workers=workers)
    client.wait_for_workers(workers)
    start = time.perf_counter() - t0
    try:
        s = sweep.run(sw, tmp / f"{sw.name}{tag}_{workers}", client=client, fmu=fmu, progress=False)
    finally:
        sweep.close(client)
    rows = [r for r in sweep.read_results(s["table"]) if r["status"]]
    f = lambda k: np.array([float(r[k]) for r in rows if r.get(k)])  # noqa: E731
    load = f("extract_s")
    inst = f("instantiate_s")
    return {"runs": s["ran"], "failed": s["failed"], "workers": workers, "start_s": start,
            "wall_s": s["seconds"], "rate": s["ran"] / s["seconds"],
            "sim_s": f("sim_s").mean(), "cpu_s": f("sim_cpu_s").mean(), "reset_s": f("reset_s").mean(),
            "extract_s": load.mean() if len(load) else float("nan"),
            "instantiate_s": inst.mean() if len(inst) else float("nan"), "n_loads": len(inst),
            "busy_s": f("sim_s").sum() + f("reset_s").sum() + load.sum() + inst.sum(),
            "table": s["table"]}


def fig14_check(table) -> float:
    """Largest |tip_dev(sweep) - docs/paper/fig14.csv| (mm) at 0.4 s."""
    ref = scenario.read_table(ROOT / "docs" / "paper" / "fig14.csv")
    rows = [r for r in sweep.read_results(table) if r["role"] == "point"]
    worst = 0.0
    for r in rows:
        s = r["parameter_set"]
        if s == "TT":
            continue
        k = int(np.argmin(abs(ref["alpha_deg"] - float(r["vessel.alpha"]))))
        worst = max(worst, abs(float(r["tip_dev@0.4"]) * 1e3 - ref[f"d_{s}_mm"][k]))
    return worst


def _pairs(results):
    by = {}
    for sw, m in results:
        by.setdefault(sw.name + " " + m["backend"], []).append(m)
    return [(name, ms[0], ms[-1]) for name, ms in by.items()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fig14", default=str(ROOT / "models" / "sweeps" / "fig14.json"))
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--stop-time", type=float, default=0.02)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "sweep_speed.md")
    args = ap.parse_args(argv)
    fmu = simulate.fmu_path()
    cores = simulate.default_workers()
    load0 = os.getloadavg()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweeps = [sweep.load(args.fig14), big_sweep(tmp, args.n, args.stop_time)]
        # the workers inherit the environment: the kernel switch is read in each of them
        runs = [(sweeps[0], "numpy"), (sweeps[0], "numba"), (sweeps[1], "numba")]
        for sw, backend in runs:
            os.environ["CATHETER_VESSEL_KERNEL"] = backend
            for w in (1, cores):
                print(f"{sw.name} ({backend}): {w} worker(s) ...", file=sys.stderr, flush=True)
                m = measure(sw, w, fmu, tmp, "_" + backend)   # a fresh table per backend
                m["backend"] = backend
                results.append((sw, m))
        os.environ.pop("CATHETER_VESSEL_KERNEL")
        dev = {m["backend"]: fig14_check(m["table"]) for sw, m in results if sw.name == "fig14" and m["workers"] == cores}
    load1 = os.getloadavg()
    lines = ["# Sweep throughput (dask LocalCluster)", "",
             f"Generated by `python benchmarks/sweep_speed.py --n {args.n} --stop-time "
             f"{args.stop_time:g}` on {datetime.date.today()}. Serial = a LocalCluster with 1 "
             f"worker process; parallel = {cores} worker processes (threads_per_worker=1); "
             "both in this one run, each sweep from scratch on a cluster already started. "
             "Per-run times are the workers' own (mean per run); the FMU is extracted and "
             "instantiated once per worker and reset between runs. A simulation's wall time "
             "above its CPU time is time the worker waited for a core (the machine is shared).",
             "",
             "| sweep | physics | stop time | runs | workers | wall (s) | runs/s | speed-up | "
             "sim / run, wall (CPU) (s) | reset / run (ms) | extract + instantiate, once per worker (s) | "
             "dask + harness / run (ms) | cluster start (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = {}
    for sw, m in results:
        base.setdefault(sw.name, m["rate"])   # vs the first row of the sweep (fig14: numpy, 1 worker)
        other = (m["wall_s"] * m["workers"] - m["busy_s"]) / max(m["runs"], 1)
        lines.append(
            f"| {sw.name} | {m['backend']} | {sw.scenario.stop_time:g} s | {m['runs']} | {m['workers']} | "
            f"{m['wall_s']:.1f} | {m['rate']:.2f} | {m['rate'] / base[sw.name]:.2f} | "
            f"{m['sim_s']:.3f} ({m['cpu_s']:.3f}) | {m['reset_s'] * 1e3:.1f} | "
            f"{m['extract_s']:.3f} + {m['instantiate_s']:.3f} ({m['n_loads']}x) | "
            f"{other * 1e3:.0f} | {m['start_s']:.1f} |")
    big = [m for sw, m in results if sw.name != "fig14"][0]
    load_cost = big["extract_s"] + big["instantiate_s"]
    lines += ["",
              f"The {args.n}-run sweep uses a short stop time ({args.stop_time:g} s, "
              f"{round(args.stop_time / 1e-3)} communication steps) so that per-run overhead "
              "shows. Extracting and instantiating the FMU for every run instead of once per "
              f"worker would add {load_cost * 1e3:.0f} ms per run, "
              f"{load_cost / big['sim_s'] * 100:.0f} % of its simulation time; the reset "
              f"costs {big['reset_s'] * 1e3:.1f} ms. 'dask + harness / run' is the rest of the "
              "workers' wall time (wall x workers - their busy time) per run: scheduling, "
              "serialisation, writing the table, idle time at the end.", "",
              "CPU-bound estimate (what the cores would give if nothing else ran): " + "; ".join(
                  f"{name}: {cores} workers x 1/CPU per run = "
                  f"{cores / par['cpu_s']:.2f} runs/s, {serial['cpu_s'] / (par['cpu_s'] / cores):.2f}"
                  f"x serial's {1 / serial['cpu_s']:.2f}"
                  for name, serial, par in _pairs(results)) + ".", "",
              "Fig. 14 sweep, before (numpy) / after (numba), wall: " + "; ".join(
                  f"{w} worker(s) {a['wall_s']:.1f} s / {b['wall_s']:.1f} s ({a['wall_s'] / b['wall_s']:.1f}x)"
                  for w, a, b in ((w, *[m for sw, m in results if sw.name == 'fig14' and m['workers'] == w])
                                  for w in (1, cores))) + ".", "",
              *([f"Check: the Fig. 14 sweep's tip deviations match docs/paper/fig14.csv "
                 f"(harness.paper) to " + ", ".join(f"{v:.2g} mm ({k})" for k, v in dev.items()) + ".", ""]
                if dev else []),
              "Machine:", "",
              f"- CPU: {cpu_name()}",
              f"- cores: {os.cpu_count()} (usable: {cores})",
              f"- load average (1, 5, 15 min) at the start: {', '.join(f'{v:.2f}' for v in load0)}; "
              f"at the end: {', '.join(f'{v:.2f}' for v in load1)} (the machine is shared: "
              "other jobs' load lowers the parallel speed-up)",
              f"- OS: {platform.platform()}; Python {platform.python_version()}"]
    text = "\n".join(lines) + "\n"
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
