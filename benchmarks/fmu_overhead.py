"""Through fmpy: the CatheterVessel FMU on the numpy reference and on the compiled kernel,
next to a no-op FMU (the floor of fmpy + the FMU's binary layer), side by side.

    python benchmarks/fmu_overhead.py [--rounds 3] [--quick]

Each step is what a master does: setReal(v_proximal) + doStep(1 ms) + getReal(3 outputs:
tip.x, tip.y, proximal.F_x), paper scenario (Table 1 catheter, ET set, alpha = 12 deg,
x_bend = n l) for n = 20 ... 1000, from a fresh instance: 50 steps untimed, then a timed
window. Rows per n:
  no-op        a pythonfmu slave with as many Real and Integer outputs as CatheterVessel at
               that n, whose do_step does nothing, built by build_fmu.build: the product's
               own binary layer (fmu_src/binary), which calls its get_real/set_real: the
               floor the issue's target is set against
  no-op, buffers   the same with _fmi_buffers() (as fmi_face.py): the binary layer serves
               get/set from the arrays, Python runs only doStep, as for the product
  no-op, pythonfmu binary   the plain no-op on pythonfmu's own binary, for reference
  stubbed      CatheterVessel on the Python path (CATHETER_FMU_NATIVE=0) with its compiled
               stepper's step (kernel.compiled.Compiled.step of the FMU's own copy, found in
               sys.modules: the FMU runs in the host's Python) made a no-op: what the face,
               the stepper's Python and the binary layer cost above the floor
  numpy        CatheterVessel, CATHETER_VESSEL_KERNEL=numpy (the reference)
  numba, Python path   CatheterVessel, the compiled kernel, every step through the face's
               do_step (CATHETER_FMU_NATIVE=0)
  numba        CatheterVessel as shipped: the compiled kernel, plain steps taken by the
               binary layer through the kernel's C entry without Python (the native step,
               fmu_src/binary/README.md)
  kernel alone the library's compiled stepper (Compiled.step, no FMI) on the same scenario:
               numba minus this is what fmpy and the binary layer add on the native path
The numpy and numba rows need separate processes (the switch is read once per process):
child processes, alternated per round; each child measures no-op/stubbed/product per n
in turn. The table gives the min and median over rounds of the CPU and wall time per
step, the real-time factor, the kernel's p99 and maximum step, and two instances stepped
from two threads against one thread. Writes fmu_overhead.md with the machine and load.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NS = (20, 50, 100, 200, 500, 1000)
WARMUP = 50
WINDOW = {20: 300, 50: 200, 100: 150, 200: 100, 500: 60, 1000: 40}
THREE = ["tip.x", "tip.y", "proximal.F_x"]
# the no-op floors: row -> FMU (suffix of its key in `noops`)
NOOPS = {"no-op": "", "no-op, buffers": "buf", "no-op, pythonfmu binary": "py"}

NOOP_SRC = '''
import numpy as np
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Integer, Real

N_OUT, N_INT = {n_out}, {n_int}
BUFFERS = {buffers}


class FmuOverheadNoOp(Fmi2Slave):
    """One input, as many Real and Integer outputs as CatheterVessel, a do_step that
    does nothing. With BUFFERS, the values live in _fmi_buffers() arrays (as the face's):
    the project's C layer serves get/set from them without calling Python."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = 1 + N_OUT + N_INT
        self._b = {{"Real": np.zeros(n), "Integer": np.zeros(n, np.int32),
                   "Boolean": np.zeros(n, np.int32), "Changed": np.zeros(n, np.uint8)}}
        self.u = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        for i in range(N_OUT):
            setattr(self, f"y{{i}}", 0.0)
            self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous))
        for i in range(N_INT):
            setattr(self, f"k{{i}}", 0)
            self.register_variable(Integer(f"k{{i}}", causality=Fmi2Causality.output,
                                           variability=Fmi2Variability.discrete))

    if BUFFERS:
        def _fmi_buffers(self):
            return self._b

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        # the project's C layer passes only the arguments the master set
        pass

    def do_step(self, current_time, step_size):
        return True
'''


def start_values(n):
    sys.path.insert(0, str(ROOT / "fmu_src"))
    import catheter_physics as cp
    vals = {**cp.read_ssv(ROOT / "models/parameters/catheter_table1.ssv"),
            **cp.read_ssv(ROOT / "models/parameters/ET.ssv")}
    vals["vessel.alpha"] = math.radians(12.0)
    vals["vessel.x_bend"] = n * vals.get("catheter.link_length", 1e-4)
    return vals


def open_fmu(path, start=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for name, x in (start or {}).items():
        if name in vr:
            (f.setInteger if isinstance(x, int) else f.setReal)([vr[name]], [x])
    f.exitInitializationMode()
    n_real_out = sum(1 for v in md.modelVariables if v.causality == "output" and v.type == "Real")
    return f, vr, n_real_out


def run_steps(f, in_vr, out_vrs, steps, t=0.0, per_step=None, dt=1e-3):
    for _ in range(steps):
        t0 = time.perf_counter()
        f.setReal([in_vr], [1e-3])
        f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        f.getReal(out_vrs)
        t += dt
        if per_step is not None:
            per_step.append(time.perf_counter() - t0)
    return t


def measure(f, in_vr, out_vrs, n, per_step=None):
    t = run_steps(f, in_vr, out_vrs, WARMUP)
    c0, w0 = time.process_time(), time.perf_counter()
    run_steps(f, in_vr, out_vrs, WINDOW[n], t, per_step)
    return (time.process_time() - c0) / WINDOW[n], (time.perf_counter() - w0) / WINDOW[n]


def kernel_alone(cp, start, n):
    """CPU and wall s per step of the library's compiled stepper on the FMU's scenario."""
    p, u = cp.apply(cp.Params(n_links=n), cp.Inputs(), start)
    st = cp.stepper_for(cp.build_model(p))
    st.set_inputs(u)
    for _ in range(WARMUP):
        st.step(1e-3)
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(WINDOW[n]):
        st.step(1e-3)
    return (time.process_time() - c0) / WINDOW[n], (time.perf_counter() - w0) / WINDOW[n]


def worker(fmus, noops, backend):
    """One round in this process (backend: its CATHETER_VESSEL_KERNEL): per n, the no-op
    FMU, the stubbed FMU (numba child only) and the product. Prints JSON."""
    sys.path.insert(0, str(ROOT / "fmu_src"))
    import catheter_physics as cp   # the host's copy (the FMU loads its own, renamed)
    out = {}
    for n, path in fmus.items():
        start = start_values(n)
        r = {}
        if backend == "numba":
            for key, suffix in NOOPS.items():
                nf, nvr, _ = open_fmu(noops[str(n) + suffix])
                r[key] = measure(nf, nvr["u"], [nvr["y0"], nvr["y1"], nvr["y2"]], n)
                nf.terminate(); nf.freeInstance()
            # the FMU's own copy of the kernel (build_fmu gives its modules names unique to
            # the build): its stepper's step made a no-op, the outputs those of the start
            os.environ["CATHETER_FMU_NATIVE"] = "0"     # read at instantiation
            f, vr, _ = open_fmu(path, start)
            kernels = [m.Compiled for k, m in list(sys.modules.items())
                       if k.startswith("catheter_physics") and k.endswith(".kernel.compiled")]
            real = [K.__dict__["step"] for K in kernels]
            for K in kernels:
                K.step = lambda self, dt: None
            try:
                r["stubbed"] = measure(f, vr["v_proximal"], [vr[x] for x in THREE], n)
            finally:
                for K, fn in zip(kernels, real):
                    K.step = fn
            f.terminate(); f.freeInstance()
            f, vr, _ = open_fmu(path, start)
            r["numba, Python path"] = measure(f, vr["v_proximal"], [vr[x] for x in THREE], n)
            f.terminate(); f.freeInstance()
            os.environ["CATHETER_FMU_NATIVE"] = "1"
            r["kernel alone"] = kernel_alone(cp, start, n)
        f, vr, _ = open_fmu(path, start)
        per = []
        r[backend] = measure(f, vr["v_proximal"], [vr[x] for x in THREE], n, per)
        r[backend + " steps"] = per
        f.terminate(); f.freeInstance()
        out[n] = r
    if backend == "numba":
        tn = 200 if 200 in fmus else min(fmus)
        out["threads"] = threads(fmus[tn], tn)
    print("@@" + json.dumps(out), flush=True)
    sys.stdout.flush()
    # the "no-op, pythonfmu binary" row loaded pythonfmu's own binary, whose exit-time
    # destructors corrupt the heap (fmu_src/binary/README.md): skip them
    os._exit(0)


def threads(path, n, steps=150):
    """Two instances: one thread stepping both in turn, then two threads, one each (wall s)."""
    start = start_values(n)
    insts = [open_fmu(path, start) for _ in range(2)]
    for f, vr, _ in insts:
        run_steps(f, vr["v_proximal"], [vr[x] for x in THREE], WARMUP)

    def go(f, vr, t):
        run_steps(f, vr["v_proximal"], [vr[x] for x in THREE], steps, t)
    t = WARMUP * 1e-3
    w0 = time.perf_counter()
    for f, vr, _ in insts:
        go(f, vr, t)
    serial = time.perf_counter() - w0
    t += steps * 1e-3
    th = [threading.Thread(target=go, args=(f, vr, t)) for f, vr, _ in insts]
    w0 = time.perf_counter()
    for x in th:
        x.start()
    for x in th:
        x.join()
    return {"n": n, "steps": steps, "one thread": serial, "two threads": time.perf_counter() - w0}


def machine():
    import fmpy
    import numba
    import numpy
    import pythonfmu
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.processor())
    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"numba {numba.__version__}, fmpy {fmpy.__version__}, pythonfmu {pythonfmu.__version__}")


def load():
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="n = 20 and 1000, 2 rounds, no file")
    ap.add_argument("--ns", help="comma-separated link counts (default: all)")
    ap.add_argument("--window", type=int, help="timed steps per n (default: per-n table)")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("fmu_overhead.md"))
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        spec = json.loads(Path(a.worker[1]).read_text())
        WINDOW.update({int(k): v for k, v in spec["window"].items()})
        return worker({int(k): v for k, v in spec["fmus"].items()}, spec["noops"], a.worker[0])
    ns = (20, 1000) if a.quick else tuple(int(x) for x in a.ns.split(",")) if a.ns else NS
    if a.window:
        WINDOW.update({n: a.window for n in ns})
    rounds = 2 if a.quick else a.rounds
    sys.path.insert(0, str(ROOT))
    import build_fmu
    from pythonfmu.builder import FmuBuilder
    tmp = Path(tempfile.mkdtemp(prefix="fmu_overhead_"))
    fmus, noops = {}, {}
    for n in ns:
        fmus[n] = str(build_fmu.build_catheter_vessel(n, tmp / f"CatheterVessel{n}.fmu"))
        from fmpy import read_model_description
        outs = [v.type for v in read_model_description(fmus[n]).modelVariables if v.causality == "output"]
        for suffix, buffers in (("", False), ("buf", True)):
            d = tmp / f"noop{n}{suffix}"
            d.mkdir()
            (d / "fmu_overhead_noop.py").write_text(NOOP_SRC.format(
                n_out=outs.count("Real"), n_int=outs.count("Integer"), buffers=buffers))
            noops[str(n) + suffix] = str(build_fmu.build(d / "fmu_overhead_noop.py", [], d / "FmuOverheadNoOp.fmu"))
        plain = tmp / f"noop{n}"
        noops[str(n) + "py"] = str(FmuBuilder.build_FMU(plain / "fmu_overhead_noop.py",
                                                         dest=plain / "py" / "FmuOverheadNoOp.fmu"))
    spec = tmp / "spec.json"
    spec.write_text(json.dumps({"fmus": fmus, "noops": noops, "window": WINDOW}))
    load0 = load()
    res = {}
    for r in range(rounds):
        for backend in (("numpy", "numba") if r % 2 == 0 else ("numba", "numpy")):
            env = {**os.environ, "CATHETER_VESSEL_KERNEL": backend}
            p = subprocess.run([sys.executable, __file__, "--worker", backend, str(spec)],
                               capture_output=True, text=True, env=env, timeout=3600)
            line = next((l for l in p.stdout.splitlines() if l.startswith("@@")), None)
            if line is None:
                raise SystemExit(f"worker {backend} failed:\n{p.stderr[-3000:]}")
            for n, row in json.loads(line[2:]).items():
                for k, v in (row.items() if n != "threads" else [("threads", row)]):
                    res.setdefault(n, {}).setdefault(k, []).append(v)
        print(f"round {r + 1}/{rounds} done", file=sys.stderr, flush=True)
    med = statistics.median
    lines = ["# FMU step cost through fmpy: numpy reference, compiled kernel, no-op floor", "",
             f"Machine: {machine()}.",
             f"Load average (1, 5, 15 min): {load0} at the start, {load()} at the end — this 2-core machine is "
             "shared with other sessions: absolute times are inflated and noisy, the "
             "ratios are measured side by side (alternated child processes).", "",
             f"`python benchmarks/fmu_overhead.py --rounds {rounds}"
             + (f" --ns {a.ns}" if a.ns else "") + (f" --window {a.window}" if a.window else "") + "` — setReal(v_proximal) + doStep(1 ms) + "
             f"getReal(tip.x, tip.y, proximal.F_x), paper scenario ET 12°, x_bend = n l; {WARMUP} steps "
             "untimed from a fresh instance, then " + ", ".join(str(WINDOW[n]) for n in ns)
             + f" timed steps for n = {', '.join(map(str, ns))}; {rounds} rounds. µs per step, min / median "
             "over rounds.", "",
             "| n | row | CPU µs/step min / med | wall µs/step min / med | x real time (med wall) | / no-op (CPU med) |",
             "|---|---|---|---|---|---|"]
    summary, cpu_med = {}, {}
    for n in ns:
        row = res[str(n)]
        floor = med(x[0] for x in row["no-op"])
        for k in (*NOOPS, "stubbed", "numpy", "numba, Python path", "numba", "kernel alone"):
            cpu = [x[0] for x in row[k]]
            wall = [x[1] for x in row[k]]
            summary[n, k] = med(wall)
            cpu_med[n, k] = med(cpu)
            lines.append(f"| {n} | {k} | {min(cpu) * 1e6:.1f} / {med(cpu) * 1e6:.1f} | {min(wall) * 1e6:.1f} / "
                         f"{med(wall) * 1e6:.1f} | {1e-3 / med(wall):.3g} | {med(cpu) / floor:.1f} |")
    lines += ["", "## numba step time distribution through fmpy (all rounds, wall)", "",
              "| n | steps | median µs | p99 µs | max µs |", "|---|---|---|---|---|"]
    import numpy as np
    for n in ns:
        per = np.concatenate(res[str(n)]["numba steps"]) * 1e6
        lines.append(f"| {n} | {per.size} | {np.median(per):.1f} | {np.percentile(per, 99):.1f} | {per.max():.1f} |")
    th = res["threads"]["threads"]
    lines += ["", f"## Two instances (numba, n = {th[0]['n']}, {th[0]['steps']} steps each): one thread vs two threads",
              "", "All instances in a process share one Python interpreter and its GIL: the kernel releases it "
              "while it computes, the face, pythonfmu's layer and fmpy hold it; on the native path doStep runs no Python at all (fmpy's ctypes call releases the GIL, the binary layer calls the kernel's C entry), so instances on two threads step in parallel.", "",
              "| round | one thread s | two threads s | speed-up |", "|---|---|---|---|"]
    for i, x in enumerate(th):
        lines.append(f"| {i + 1} | {x['one thread']:.3f} | {x['two threads']:.3f} | {x['one thread'] / x['two threads']:.2f} |")
    tgt = []
    for n, goal in ((20, 20e-6), (1000, 500e-6)):
        if n in ns:
            c, w = cpu_med[n, "numba"], summary[n, "numba"]
            floor, buf, face = cpu_med[n, "no-op"], cpu_med[n, "no-op, buffers"], cpu_med[n, "stubbed"]
            py, alone = cpu_med[n, "numba, Python path"], cpu_med[n, "kernel alone"]
            tgt.append(f"- n = {n}: {c * 1e6:.0f} µs CPU per step (median; wall {w * 1e6:.0f} µs), target "
                       f"<= {goal * 1e6:.0f} µs: "
                       + ("met" if c <= goal else f"NOT met, {c / goal:.2f}x the target (CPU)")
                       + f". Where it goes (CPU, medians): the kernel's step {alone * 1e6:.1f} µs (kernel "
                       f"alone), fmpy's three calls and the binary layer's native step {(c - alone) * 1e6:.1f} µs "
                       f"(numba − kernel alone). On the Python path {py * 1e6:.0f} µs: fmpy + binary layer + "
                       f"one Python doStep call {buf * 1e6:.1f} µs (no-op, buffers), the face and the "
                       f"stepper's Python around the kernel {(face - buf) * 1e6:.1f} µs (stubbed − no-op, buffers)")
            tgt.append(f"- n = {n}: FMU overhead vs the no-op floor: native path {(c - alone) / floor:.2f}x "
                       f"CPU ((numba − kernel alone) / no-op), Python path {face / floor:.2f}x (stubbed / no-op; "
                       f"target <= 2x: " + ("met" if max(face, c - alone) <= 2 * floor else "NOT met") + ")")
    lines += ["", "## Targets (issue 12)", "", *tgt, ""]
    text = "\n".join(lines) + "\n"
    print(text)
    if not a.quick:
        a.out.write_text(text)


if __name__ == "__main__":
    main()
