"""FMU step overhead of CatheterVessel next to a no-op pythonfmu FMU, in one run.

    python benchmarks/fmu_overhead.py [--steps 2000] [--physics-steps 400] [--repeat 5]

Each row times one communication step as a master does it with fmpy: setReal (input) +
doStep + getReal (outputs). Rows:
  no-op          a pythonfmu FMU with one input and one output whose do_step does nothing
                 (built on the fly in a temp dir): the floor of fmpy + pythonfmu's C layer
  overhead       the CatheterVessel FMU with catheter_physics.step replaced by a stub that
                 returns a fixed result: what the FMU adds to the physics (C layer, FMI
                 face, output conversion, getters). The stub works because pythonfmu
                 shares Python modules with the host process (SPEC 8): the FMU imports
                 the catheter_physics this script imported.
  FMU            the CatheterVessel FMU with the real physics, paper scenario (ET, 12 deg)
  physics        catheter_physics.step called directly on the same scenario
Prints the table and writes benchmarks/fmu_overhead.md with the machine description.
"""
from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CHUNK = 25  # steps per alternation between the FMU and the direct physics

NOOP_SRC = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class FmuOverheadNoOp(Fmi2Slave):
    """One input, one output, a do_step that does nothing."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        return True
'''


def build_noop(tmp: Path) -> Path:
    from pythonfmu.builder import FmuBuilder
    script = tmp / "fmu_overhead_noop.py"
    script.write_text(NOOP_SRC)
    return Path(FmuBuilder.build_FMU(script, dest=tmp / "FmuOverheadNoOp.fmu"))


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
        (f.setInteger if isinstance(x, int) else f.setReal)([vr[name]], [x])
    f.exitInitializationMode()
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    return f, vr, outs


def time_fmu(f, in_vr, in_value, out_vrs, steps, dt=1e-3):
    """Seconds per step of setReal + doStep + getReal; also returns the last outputs."""
    t = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        f.setReal([in_vr], [in_value])
        f.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        y = f.getReal(out_vrs)
        t += dt
    return (time.perf_counter() - t0) / steps, y


def machine() -> dict:
    import numpy
    import scipy
    import fmpy
    import pythonfmu
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return {"CPU": cpu, "cores (os.cpu_count)": os.cpu_count(),
            "load average at the end (1, 5, 15 min)": load,
            "OS": platform.platform(), "Python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "fmpy": fmpy.__version__, "pythonfmu": pythonfmu.__version__}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per overhead run")
    ap.add_argument("--physics-steps", type=int, default=400,
                    help="steps per physics run (0.4 s of the paper scenario)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per row (median reported)")
    ap.add_argument("--fmu", type=Path, help="CatheterVessel FMU (default: build a fresh one)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "fmu_overhead.md")
    a = ap.parse_args(argv)

    import catheter_physics as cp  # before the FMU: it then shares this module
    import build_fmu

    tmp = Path(tempfile.mkdtemp(prefix="fmu_overhead_"))
    noop_path = build_noop(tmp)
    cv_path = a.fmu or build_fmu.build_catheter_vessel(20, tmp / "CatheterVessel.fmu")

    scen = {**cp.read_ssv(ROOT / "models/parameters/catheter_table1.ssv"),
            **cp.read_ssv(ROOT / "models/parameters/ET.ssv"),
            "vessel.alpha": math.radians(12.0)}
    noop, nvr, _ = open_fmu(noop_path)
    rows = {k: [] for k in ("noop", "overhead", "overhead3", "fmu", "physics")}

    real_step = cp.step
    params, inputs = cp.apply(cp.Params(n_links=20), cp.Inputs(), scen)
    model = cp.build_model(params)
    st1, fixed_out = real_step(model, cp.initial_state(model), inputs, 1e-3)

    def stub_step(model, state, inputs, dt):
        return state, fixed_out

    for r in range(a.repeat):
        rows["noop"].append(time_fmu(noop, nvr["u"], 1.0, [nvr["y"]], a.steps)[0])
        cv, vr, outs = open_fmu(cv_path, scen)
        three = [vr["tip.x"], vr["tip.y"], vr["proximal.F_x"]]
        cp.step = stub_step
        try:
            rows["overhead"].append(time_fmu(cv, vr["v_proximal"], 1e-3, outs, a.steps)[0])
            rows["overhead3"].append(time_fmu(cv, vr["v_proximal"], 1e-3, three, a.steps)[0])
        finally:
            cp.step = real_step
        cv.freeInstance()
        # FMU and direct physics in alternating chunks of the same trajectory, so that a
        # change of the machine's load hits both alike
        cv, vr, outs = open_fmu(cv_path, scen)
        state = cp.initial_state(model)
        t_fmu = t_phys = 0.0
        t, done = 0.0, 0
        while done < a.physics_steps:
            n = min(CHUNK, a.physics_steps - done)
            t0 = time.perf_counter()
            for _ in range(n):
                cv.setReal([vr["v_proximal"]], [1e-3])
                cv.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
                cv.getReal(outs)
                t += 1e-3
            t1 = time.perf_counter()
            for _ in range(n):
                state, out = real_step(model, state, inputs, 1e-3)
            t_fmu, t_phys = t_fmu + (t1 - t0), t_phys + (time.perf_counter() - t1)
            done += n
        rows["fmu"].append(t_fmu / a.physics_steps)
        rows["physics"].append(t_phys / a.physics_steps)
        cv.freeInstance()
        print(f"run {r + 1}/{a.repeat} done", file=sys.stderr, flush=True)

    us = {k: 1e6 * statistics.median(v) for k, v in rows.items()}
    lo = {k: 1e6 * min(v) for k, v in rows.items()}
    n_out = len(outs)
    table = [
        ("no-op pythonfmu FMU: setReal(1) + doStep + getReal(1)", "noop", a.steps),
        (f"CatheterVessel, physics stubbed: setReal(1) + doStep + getReal({n_out})",
         "overhead", a.steps),
        ("CatheterVessel, physics stubbed: setReal(1) + doStep + getReal(3)", "overhead3",
         a.steps),
        (f"CatheterVessel FMU, paper scenario ET 12°: setReal(1) + doStep + getReal({n_out})",
         "fmu", a.physics_steps),
        ("catheter_physics.step direct, same scenario", "physics", a.physics_steps),
    ]
    lines = ["| what | steps × runs | median µs/step | min µs/step |", "|---|---|---|---|"]
    for label, k, n in table:
        lines.append(f"| {label} | {n} × {a.repeat} | {us[k]:.1f} | {lo[k]:.1f} |")
    summary = (f"FMU overhead per step (stubbed physics): {us['overhead']:.0f} µs "
               f"({us['overhead'] - us['noop']:.0f} µs above the no-op FMU's "
               f"{us['noop']:.0f} µs); that is {100 * us['overhead'] / us['fmu']:.1f} % of a "
               f"real step ({us['fmu']:.0f} µs). FMU − direct physics: "
               f"{us['fmu'] - us['physics']:.0f} µs (noisy: a difference of two large numbers).")
    m = machine()
    md = "\n".join([
        "# FMU step overhead", "",
        f"Generated by `python benchmarks/fmu_overhead.py --steps {a.steps} "
        f"--physics-steps {a.physics_steps} --repeat {a.repeat}` on "
        f"{datetime.date.today().isoformat()}. One process, rows measured side by side "
        "(interleaved runs; the FMU and the direct physics alternate in chunks of "
        f"{CHUNK} steps of the same trajectory). See the script's docstring for what each row is.", "",
        *lines, "", summary, "", "Machine:", "",
        *[f"- {k}: {v}" for k, v in m.items()], ""])
    print("\n".join(lines))
    print(summary)
    for k, v in m.items():
        print(f"{k}: {v}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(md)
    print(f"wrote {a.out}")
    sys.stdout.flush()
    os._exit(0)  # a process that loaded a numpy pythonfmu FMU may abort at exit (SPEC 8)


if __name__ == "__main__":
    main()
