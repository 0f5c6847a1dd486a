"""Physics library speed: the numpy reference against the compiled kernel, side by side.

    python benchmarks/physics_speed.py [--rounds 7] [--quick] [--baseline COMMIT]

The paper scenario (Table 1 catheter, ET set, alpha = 12 deg, x_bend = n l, 1 mm/s, 1 ms
steps) at n = 20 ... 1000 links, no FMI. Per n, both paths start from the same state
(50 steps in, contacts made) and take the same window of steps; rounds alternate the
order of the paths, and the table gives the min and median over rounds of the CPU and
wall time per step. Rows:
  numpy       solvers/implicit.advance + model.outputs (the reference)
  kernel      kernel.compiled.Compiled.advance + .outputs (State in, State and dict out)
  kernel, in place   the compiled step (kernel/implicit.step: advance and outputs in one
              call) on the instance's flat arrays only (what a face that keeps the state
              in the kernel's buffers pays)
  baseline, in place (with --baseline COMMIT) the same for the kernel of another commit
              (its advance + outputs where it has no fused step):
              its fmu_src/catheter_physics (git archive) imported in this process as
              catheter_physics_baseline, stepped from the same state in the same rounds;
              the table says whether its states and outputs are bit-for-bit this kernel's
Then: the kernel's cold compile time (child processes compiling into empty cache folders;
with --baseline, the baseline's too, alternated), generic vs native-CPU machine code (two child processes, alternated), the p99 and
maximum step time, the solver's worst case, the cost exponent in n, and two threads
stepping two instances against one thread stepping both. Writes physics_speed.md with
the machine and its load (this machine is shared: read ratios, not absolute times).
"""
import argparse
import dataclasses
import json
import math
import importlib
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
sys.path.insert(0, str(ROOT))

import catheter_physics as cp  # noqa: E402
from catheter_physics.kernel import banded, compiled, implicit as kimp  # noqa: E402
from catheter_physics.kernel.target import njit  # noqa: E402
from catheter_physics.solvers import implicit  # noqa: E402

NS = (20, 50, 100, 200, 500, 1000)
WINDOW = {20: 200, 50: 120, 100: 80, 200: 50, 500: 25, 1000: 15}
WARMUP = 50
DT = 1e-3


def scenario(n):
    vals = {**cp.read_ssv(ROOT / "models/parameters/catheter_table1.ssv"),
            **cp.read_ssv(ROOT / "models/parameters/ET.ssv"), "vessel.alpha": math.radians(12.0)}
    return cp.apply(cp.Params(n_links=n), cp.Inputs(), vals)


def machine():
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.processor())
    import numba
    import scipy
    return (f"{cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, numba {numba.__version__}")


def load():
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


BASELINE = "catheter_physics_baseline"


def baseline_package(commit):
    """The kernel package of `commit` in a temporary folder, imported as BASELINE:
    (its kernel.compiled, its kernel.implicit, the folder)."""
    tmp = Path(tempfile.mkdtemp(prefix="physics_speed_baseline_"))
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "fmu_src/catheter_physics"],
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    (tmp / "fmu_src" / "catheter_physics").rename(tmp / BASELINE)
    sys.path.insert(0, str(tmp))
    return (importlib.import_module(BASELINE + ".kernel.compiled"),
            importlib.import_module(BASELINE + ".kernel.implicit"), tmp)


class Case:
    """One n: the model, the start state, and a step function per path."""

    def __init__(self, n, baseline=None):
        p, u = scenario(n)
        self.n, self.u = n, u
        self.model = cp.build_model(p)
        self.k = compiled.Compiled(self.model)
        self.base = None if baseline is None else (baseline[0].Compiled(self.model), baseline[1])
        s = cp.initial_state(self.model)
        for _ in range(WARMUP):
            s = implicit.advance(self.model, s, u, DT)
        self.s0 = s
        self.k.set_inputs(u)
        self.k.load(s)
        self.st0 = self.k.st.copy()     # the in-place paths restart from it every window

    def run(self, path, steps, per_step=None):
        m, u, k = self.model, self.u, self.k
        s = self.s0
        if path == "numpy":
            for _ in range(steps):
                t = time.perf_counter()
                s = implicit.advance(m, s, u, DT)
                cp.outputs(m, s, u)
                per_step is not None and per_step.append(time.perf_counter() - t)
        elif path == "kernel":
            s = dataclasses.replace(s)   # a State object it has not seen: loaded, not taken as st's
            for _ in range(steps):
                t = time.perf_counter()
                s = k.advance(s, u, DT)
                k.outputs(s, u)
                per_step is not None and per_step.append(time.perf_counter() - t)
        elif path == "kernel, in place":
            k.set_inputs(u)
            k.st[:] = self.st0
            args = (k.par, k.geo, k.st, k._st0, k.wk, k.lu, k.rhs, k.piv, k.out)
            for _ in range(steps):
                t = time.perf_counter()
                kimp.step(*args, DT)
                per_step is not None and per_step.append(time.perf_counter() - t)
        else:
            k, imp = self.base
            k.set_inputs(u)
            k.st[:] = self.st0
            args = (k.par, k.geo, k.st, k.wk, k.lu, k.rhs, k.piv)
            step = getattr(imp, "step", None)   # a kernel with the fused step, or advance + outputs
            for _ in range(steps):
                t = time.perf_counter()
                if step is not None:
                    step(k.par, k.geo, k.st, k._st0, k.wk, k.lu, k.rhs, k.piv, k.out, DT)
                else:
                    imp.advance(*args, DT)
                    imp.outputs(k.par, k.geo, k.st, k.wk, k.out)
                per_step is not None and per_step.append(time.perf_counter() - t)

    def baseline_identical(self):
        """After the same window: is the baseline's state bit for bit this kernel's, and
        the largest relative difference of their outputs (a baseline without the fused
        step evaluates the outputs at cumsum(q), this one at the solver's own angles)."""
        self.run("kernel, in place", WINDOW[self.n])
        self.run("baseline, in place", WINDOW[self.n])
        b = self.base[0]
        a, o = self.k.out, b.out
        d = ~((a == o) | (np.isnan(a) & np.isnan(o)))
        rel = np.abs(a[d] - o[d]) / np.maximum(np.abs(a[d]), np.abs(o[d]))
        return np.array_equal(self.k.st, b.st), float(rel.max()) if rel.size else 0.0


# the kernel's stages, each called `reps` times in compiled code on the work arrays as one
# step left them (the Newton matrix is rebuilt before each factorization)
@njit()
def _t_evaluate(par, geo, st, wk, reps):
    for _ in range(reps):
        kimp._evaluate(par, geo, wk, st[kimp.S_XB], wk[kimp.W_PHI], wk[kimp.W_MODE], wk[kimp.W_LAM], wk[kimp.W_LAM])


@njit()
def _t_wall(par, geo, st, wk, reps):
    for _ in range(reps):
        kimp._wall(par, geo, wk, st[kimp.S_XB], wk[kimp.W_PHI])


@njit()
def _t_matrix(par, wk, lu, reps):
    for _ in range(reps):
        kimp._newton_matrix(wk, lu, wk[kimp.W_KBAR], par[kimp.P_L], wk[kimp.W_PHI], par[kimp.P_LINE] != 0.0)


@njit()
def _t_matrix_factor(par, wk, lu, piv, reps):
    for _ in range(reps):
        kimp._newton_matrix(wk, lu, wk[kimp.W_KBAR], par[kimp.P_L], wk[kimp.W_PHI], par[kimp.P_LINE] != 0.0)
        banded.gbtrf(lu, piv, kimp.KL, kimp.KU)


@njit()
def _t_solve(lu, piv, rhs, reps):
    for _ in range(reps):
        banded.gbtrs(lu, piv, kimp.KL, kimp.KU, rhs)
        for i in range(rhs.size):      # rhs back to a bounded vector (x = U^-1 L^-1 ... grows)
            rhs[i] = 1e-3 if i % 6 == 0 else 0.0


def stages(case, reps, rounds=15):
    """µs per call of the kernel's stages (min over rounds), and per step of the reference
    over one window: Newton solves, residual evaluations and banded solves."""
    k = case.k
    k.set_inputs(case.u)
    k.st[:] = case.st0
    kimp.step(k.par, k.geo, k.st, k._st0, k.wk, k.lu, k.rhs, k.piv, k.out, DT)
    fns = {"evaluate": (_t_evaluate, (k.par, k.geo, k.st, k.wk)), "wall (in evaluate)": (_t_wall, (k.par, k.geo, k.st, k.wk)),
           "matrix": (_t_matrix, (k.par, k.wk, k.lu)), "matrix + LU": (_t_matrix_factor, (k.par, k.wk, k.lu, k.piv)),
           "solve": (_t_solve, (k.lu, k.piv, k.rhs))}
    out = {}
    for name, (f, a) in fns.items():
        f(*a, 1)
        best = math.inf
        for _ in range(rounds):
            t = time.perf_counter()
            f(*a, reps)
            best = min(best, (time.perf_counter() - t) / reps)
        out[name] = best
    out["LU"] = out.pop("matrix + LU") - out["matrix"]
    count = {"solves": 0, "evaluations": 0, "LUs": 0}
    wrap = lambda f, key: (lambda *x, **kw: (count.__setitem__(key, count[key] + 1), f(*x, **kw))[1])
    saved = implicit._solve, implicit.residual, implicit.solve_banded
    implicit._solve, implicit.residual, implicit.solve_banded = (
        wrap(saved[0], "solves"), wrap(saved[1], "evaluations"), wrap(saved[2], "LUs"))
    try:
        s = case.s0
        for _ in range(WINDOW[case.n]):
            s = implicit.advance(case.model, s, case.u, DT)
    finally:
        implicit._solve, implicit.residual, implicit.solve_banded = saved
    return out, {key: v / WINDOW[case.n] for key, v in count.items()}


def timed(fn, steps):
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return (time.process_time() - c0) / steps, (time.perf_counter() - w0) / steps


PATHS = ("numpy", "kernel", "kernel, in place")


def side_by_side(cases, rounds, paths):
    res = {(n, p): {"cpu": [], "wall": []} for n in cases for p in paths}
    for r in range(rounds):
        for n, c in cases.items():
            order = paths[r % len(paths):] + paths[:r % len(paths)]
            for p in order:
                cpu, wall = timed(lambda: c.run(p, WINDOW[n]), WINDOW[n])
                res[n, p]["cpu"].append(cpu)
                res[n, p]["wall"].append(wall)
    return res


def worker(ns, rounds):
    """Child process: kernel-in-place CPU time per step for each n (this process's CPU model)."""
    from catheter_physics.kernel import target
    cases = {n: Case(n) for n in ns}
    out = {"cpu_model": "generic" if target.GENERIC else "host", "cpu": {}}
    for n, c in cases.items():
        out["cpu"][n] = min(timed(lambda: c.run("kernel, in place", WINDOW[n]), WINDOW[n])[0] for _ in range(rounds))
    print(json.dumps(out))


COMPILE = """
import importlib, sys, time
sys.path.insert(0, sys.argv[1])
cache = importlib.import_module(sys.argv[2] + ".kernel.cache")
c0 = time.process_time()
rep = cache.load(sys.argv[3])
assert not rep["hits"], rep
print(rep["seconds"], time.process_time() - c0)
"""


def cold_compile(packages, rounds):
    """Seconds (wall, CPU) to compile each kernel into an empty cache folder, in child
    processes alternated: packages maps a label to (folder on sys.path, package name)."""
    res = {label: [] for label in packages}
    for r in range(rounds):
        for label, (parent, name) in (list(packages.items())[::1 if r % 2 == 0 else -1]):
            folder = tempfile.mkdtemp(prefix="physics_speed_cache_")
            try:
                out = subprocess.run([sys.executable, "-c", COMPILE, str(parent), name, folder],
                                     capture_output=True, text=True, check=True)
            finally:
                shutil.rmtree(folder, ignore_errors=True)
            res[label].append(tuple(map(float, out.stdout.split())))
    return res


def generic_vs_native(ns, rounds):
    res = {"generic": {n: [] for n in ns}, "host": {n: [] for n in ns}}
    for r in range(rounds):
        for model in (("generic", "host") if r % 2 == 0 else ("host", "generic")):
            env = {**os.environ, "CATHETER_VESSEL_KERNEL_CPU": model}
            out = subprocess.run([sys.executable, __file__, "--worker", ",".join(map(str, ns))],
                                 capture_output=True, text=True, env=env, check=True)
            d = json.loads(out.stdout.strip().splitlines()[-1])
            for n, v in d["cpu"].items():
                res[model][int(n)].append(v)
    return res


def threads(case, steps):
    """Two instances of one model: one thread stepping both in turn, two threads one each."""
    ks = [compiled.Compiled(case.model) for _ in range(2)]

    def run(k):
        k.set_inputs(case.u)
        k.load(case.s0)
        for _ in range(steps):
            kimp.step(k.par, k.geo, k.st, k._st0, k.wk, k.lu, k.rhs, k.piv, k.out, DT)

    def wrapped(k):
        s = case.s0
        for _ in range(steps):
            s = k.advance(s, case.u, DT)
            k.outputs(s, case.u)
    out = {}
    for name, fn in (("in place", run), ("State in/out", wrapped)):
        t0 = time.perf_counter()
        for k in ks:
            fn(k)
        serial = time.perf_counter() - t0
        th = [threading.Thread(target=fn, args=(k,)) for k in ks]
        t0 = time.perf_counter()
        for t in th:
            t.start()
        for t in th:
            t.join()
        out[name] = (serial, time.perf_counter() - t0)
    return out


def exponent(ns, t):
    x = np.log([n for n in ns if n >= 100])
    y = np.log([t[n] for n in ns if n >= 100])
    return float(np.polyfit(x, y, 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="n = 20 and 1000, 3 rounds, no file")
    ap.add_argument("--baseline", metavar="COMMIT", help="also time the kernel of this commit, side by side")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return worker([int(x) for x in a.worker.split(",")], 3)
    ns = (20, 1000) if a.quick else NS
    rounds = 3 if a.quick else a.rounds
    load0 = load()
    baseline = baseline_package(a.baseline) if a.baseline else None
    paths = PATHS + (("baseline, in place",) if baseline else ())
    cases = {n: Case(n, baseline) for n in ns}
    res = side_by_side(cases, rounds, paths)
    med = lambda v: statistics.median(v)
    lines = ["# Physics library speed: numpy reference vs compiled kernel", "",
             f"Machine: {machine()}.", f"Load average (1, 5, 15 min): {load0} at the start, "
             "{LOAD_END} at the end — this 2-core machine is shared with other sessions, so "
             "absolute times are inflated and noisy; the ratios are measured side by side.", "",
             "`python benchmarks/physics_speed.py` — paper scenario (Table 1, ET, 12 deg, x_bend = n l), "
             f"1 ms steps from the state after {WARMUP} steps, windows of "
             + ", ".join(f"{WINDOW[n]}" for n in ns) + f" steps for n = {', '.join(map(str, ns))}; "
             f"{rounds} rounds, the paths' order rotated per round. µs per step (advance + outputs), "
             "min / median over rounds; x real time from the median wall time."
             + (f" `baseline, in place`: the kernel of commit {a.baseline} (kernel/ as it was there), on the same "
                "state in the same rounds." if baseline else ""), "",
             "| n | path | CPU µs/step min / med | wall µs/step min / med | x real time | numpy / path (CPU, med) |",
             "|---|---|---|---|---|---|"]
    med_cpu = {}
    for n in ns:
        base = med(res[n, "numpy"]["cpu"])
        for p in paths:
            r = res[n, p]
            med_cpu[n, p] = med(r["cpu"])
            lines.append(f"| {n} | {p} | {min(r['cpu']) * 1e6:.1f} / {med(r['cpu']) * 1e6:.1f} | "
                         f"{min(r['wall']) * 1e6:.1f} / {med(r['wall']) * 1e6:.1f} | "
                         f"{1e-3 / med(r['wall']):.3g} | {base / med(r['cpu']):.1f} |")
    if len(ns) > 2:
        lines += ["", "Cost exponent in n (fit of the median CPU time per step over n = 100 ... 1000): "
                  + ", ".join(f"{p} n^{exponent(ns, {n: med_cpu[n, p] for n in ns}):.2f}" for p in paths) + "."]
    if baseline:
        lines += ["", f"Baseline ({a.baseline}) / this kernel, in place, CPU time per step (min over rounds; median): "
                  + "; ".join(f"n = {n}: {min(res[n, 'baseline, in place']['cpu']) / min(res[n, 'kernel, in place']['cpu']):.2f}"
                              f" ({med_cpu[n, 'baseline, in place'] / med_cpu[n, 'kernel, in place']:.2f})" for n in ns)
                  + ". After one window from the same state, states bit for bit the same (outputs' largest "
                  "relative difference): " + ", ".join(
                      f"n = {n} {'yes' if same else 'NO'} ({rel:.1e})"
                      for n, (same, rel) in ((n, cases[n].baseline_identical()) for n in ns)) + "."]
    # cold compile
    pk = {"this kernel": (ROOT / "fmu_src", "catheter_physics")}
    if baseline:
        pk[f"baseline {a.baseline}"] = (baseline[2], BASELINE)
    cc = cold_compile(pk, 2 if a.quick else 4)
    lines += ["", "## Cold compile (no cache: what build_fmu.py pays, and a cache miss at run time)", "",
              "Child processes each compiling the whole kernel into an empty cache folder (kernel.cache.load), "
              "alternated; seconds.", "", "| kernel | wall s min / med | CPU s min / med |", "|---|---|---|"]
    for label, v in cc.items():
        w, c = [x[0] for x in v], [x[1] for x in v]
        lines.append(f"| {label} | {min(w):.1f} / {med(w):.1f} | {min(c):.1f} / {med(c):.1f} |")
    # where the time goes
    lines += ["", "## Where the kernel's time goes (compiled stages, µs per call, min over 15 rounds)", "",
              "Each stage called in a compiled loop on the work arrays as one step of the paper scenario left "
              "them; per step, the reference's counts over the window (the kernel follows the same iterations): "
              "one evaluation per Newton iteration plus one after the last update, one matrix + LU + solve per "
              "iteration that does not stop at the residual test; the step's outputs are taken from the last "
              "evaluation's rows (no wall evaluation of their own).", "",
              "| n | evaluate (wall) | matrix | LU | solve | solves / evaluations / LUs per step | "
              "estimate per step: evaluations + (matrix + LU + solve) |", "|---|---|---|---|---|---|---|"]
    for n in ns:
        t, c = stages(cases[n], max(1, 20000 // n))
        est = c["evaluations"] * t["evaluate"] + c["LUs"] * (t["matrix"] + t["LU"] + t["solve"])
        lines.append(f"| {n} | {t['evaluate'] * 1e6:.2f} ({t['wall (in evaluate)'] * 1e6:.2f}) | {t['matrix'] * 1e6:.2f} | "
                     f"{t['LU'] * 1e6:.2f} | {t['solve'] * 1e6:.2f} | {c['solves']:.2f} / {c['evaluations']:.2f} / "
                     f"{c['LUs']:.2f} | {c['evaluations'] * t['evaluate'] * 1e6:.1f} + "
                     f"{c['LUs'] * (t['matrix'] + t['LU'] + t['solve']) * 1e6:.1f} = {est * 1e6:.1f} |")
    # tail latency of the kernel path over many steps
    lines += ["", "## Step time distribution (kernel, State in/out, wall)", "",
              "| n | steps | median µs | p99 µs | max µs |", "|---|---|---|---|---|"]
    for n in ns:
        per = []
        for _ in range(max(1, 2000 // WINDOW[n] // (3 if a.quick else 1))):
            cases[n].run("kernel", WINDOW[n], per)
        per = np.array(per) * 1e6
        lines.append(f"| {n} | {per.size} | {np.median(per):.1f} | {np.percentile(per, 99):.1f} | {per.max():.1f} |")
    nm, mr, sm = kimp.NEWTON_MAX, kimp.MODE_ROUNDS_MAX, kimp.SPLIT_MAX
    per_iter = med_cpu[ns[0], "kernel, in place"] / 2.3     # ~2.3 evaluations per step here
    lines += ["", "Worst case the solver allows per 1 ms step (the same rules in both paths): a sub-step runs at most "
              f"{mr} mode rounds of up to 4 Newton solves (solve, retry from the last state, release HOLD, release "
              f"HOLD+STATIC) plus, when the modes cycle, up to n + 2 settling solves; each solve is at most {nm} "
              f"Newton iterations (one evaluation and one banded LU each). A failed sub-step is halved up to {sm} "
              f"times: at most 2^{sm + 1} - 1 = {2 ** (sm + 1) - 1} sub-step attempts. So <= "
              f"{2 ** (sm + 1) - 1} x ({4 * mr} + n + 2) x {nm} iterations: about "
              f"{(2 ** (sm + 1) - 1) * (4 * mr + 22) * nm:.2e} at n = 20, i.e. {(2 ** (sm + 1) - 1) * (4 * mr + 22) * nm * per_iter:.0f} s "
              "at this kernel's cost per iteration; it is a bound, not a case seen here (the paper scenario takes "
              "~1.3 solves and ~2.3 evaluations per step). The max column above is what was seen."]
    # generic vs native
    gn = generic_vs_native((20, 1000) if a.quick else (20, 200, 1000), 2 if a.quick else 4)
    lines += ["", "## Generic vs native CPU machine code (kernel, in place, CPU µs/step, min over rounds)", "",
              "The shipped cache is compiled for the generic x86-64 CPU model (kernel/target.py: a private numba "
              "target; the host's numba keeps its own settings). `CATHETER_VESSEL_KERNEL_CPU=host` compiles for "
              "this CPU instead; child processes of each kind alternated.", "",
              "| n | generic | native (host) | generic / native |", "|---|---|---|---|"]
    for n in gn["generic"]:
        g, h = min(gn["generic"][n]), min(gn["host"][n])
        lines.append(f"| {n} | {g * 1e6:.1f} | {h * 1e6:.1f} | {g / h:.2f} |")
    # threads
    tn = 200 if not a.quick else 20
    th = threads(cases[tn if tn in cases else ns[0]], 200 if tn <= 200 else 20)
    lines += ["", f"## Two instances, n = {tn}: one thread stepping both vs two threads (wall s)", "",
              "The kernel releases the GIL while it computes; the Python around it (State and dict "
              "conversion, and in an FMU on its Python path the face) holds it: that much of every step is "
              "serialized over all instances in a process (an FMU's native steps run no Python: "
              "benchmarks/fmu_overhead.md).", "",
              "| path | one thread | two threads | speed-up |", "|---|---|---|---|"]
    for name, (ser, par) in th.items():
        lines.append(f"| {name} | {ser:.3f} | {par:.3f} | {ser / par:.2f} |")
    text = "\n".join(lines).replace("{LOAD_END}", load()) + "\n"
    print(text)
    if not a.quick:
        Path(__file__).with_name("physics_speed.md").write_text(text)


if __name__ == "__main__":
    main()
