"""Cold start of the CatheterVessel FMU: a fresh process that extracts the FMU with fmpy,
instantiates, initializes and takes the first 1 ms step.

    python benchmarks/cold_start.py [--repeat 3]

Cases (each a new Python process, its own empty user cache folder, nothing of this
repository on its path: the FMU's own resources/ copy of the physics runs):
  shipped cache      resources/numba_cache built with the FMU (kernel.build_cache)
  no shipped cache   the kernel compiles (a miss, logged), into the user cache folder
  user cache warm    no shipped cache, the user cache folder filled by the run before
  other numba        the shipped cache's index says another numba version (a miss, logged)
  numpy reference    CATHETER_VESSEL_KERNEL=numpy
For each: wall time from spawning the process to its first step's return, the phases
inside (imports, extract, instantiate + initialize, first step), the process's CPU time,
its exit code (whether the process ends cleanly: the exit-time abort of docs/model.md §8), and
whether the kernel logged a cache miss. Writes cold_start.md with the machine and load.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 1.5

# a meta-path finder that refuses scipy, as in a runtime installed from requirements.txt
NO_SCIPY = textwrap.dedent("""
    import sys

    class _NoScipy:
        def find_spec(self, name, path=None, target=None):
            if name == "scipy" or name.startswith("scipy."):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
            return None

    sys.meta_path.insert(0, _NoScipy())
""")
CHILD = textwrap.dedent("""
    import time
    t0 = time.perf_counter()
    import json, logging, os, sys
    if os.environ.get("COLD_START_NO_SCIPY"):
        exec(os.environ["COLD_START_NO_SCIPY"])
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s %(message)s")
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    t1 = time.perf_counter()
    path = sys.argv[1]
    md = read_model_description(path)
    ud = extract(path)
    t2 = time.perf_counter()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=ud, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="cold")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    t3 = time.perf_counter()
    f.setReal([vr["v_proximal"]], [1e-3])
    f.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    y = f.getReal([vr["tip.x"]])[0]
    t4 = time.perf_counter()
    print("@@" + json.dumps({"imports": t1 - t0, "extract": t2 - t1, "instantiate+init": t3 - t2,
                             "first step": t4 - t3, "tip.x": y,
                             "host copy": "catheter_physics" in sys.modules,
                             "scipy": any(m.split(".")[0] == "scipy" for m in sys.modules)}), flush=True)
    f.terminate()
    f.freeInstance()
""")


def other_numba(fmu: Path, out: Path) -> Path:
    """A copy whose shipped cache index and manifest name another numba version."""
    import pickle
    shutil.copy(fmu, out)
    tmp = Path(tempfile.mkdtemp(prefix="cold_other_"))
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zo:
        for f in sorted(tmp.rglob("*")):
            if f.is_dir():
                continue
            data = f.read_bytes()
            if f.suffix == ".nbi":
                head = len(pickle.dumps(pickle.loads(data), protocol=-1))
                data = pickle.dumps("0.0.0", protocol=-1) + data[head:]
            elif f.name == "catheter_kernel_cache.json":
                data = json.dumps({**json.loads(data), "numba": "0.0.0"}).encode()
            zo.writestr(str(f.relative_to(tmp)), data)
    return out


def run(fmu: Path, xdg: Path, env_extra=None):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CATHETER_VESSEL_KERNEL_CACHE")}
    env.update({"XDG_CACHE_HOME": str(xdg), **(env_extra or {})})
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, str(fmu)], capture_output=True, text=True,
                       env=env, cwd=tempfile.gettempdir(), timeout=900)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    line = next((l for l in p.stdout.splitlines() if l.startswith("@@")), None)
    if line is None:
        raise SystemExit(f"cold-start child failed (rc {p.returncode}):\n{p.stderr[-3000:]}")
    d = json.loads(line[2:])
    d["spawn to first step"] = sum(d[k] for k in ("imports", "extract", "instantiate+init", "first step"))
    d["process wall"] = wall
    d["process CPU"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    d["rc"] = p.returncode
    d["miss logged"] = "were not in the cache" in p.stderr
    d["log"] = [l for l in p.stderr.splitlines() if "catheter_physics.kernel" in l]
    # the kernel's own report of its cache load (or compile), in instantiate+init
    took = [float(m.group(1)) for l in d["log"] for m in [re.search(r"(?:loaded from|compiled in) .*?([0-9.]+) s$", l)] if m]
    d["cache load"] = took[0] if took else 0.0
    return d


def load():
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("cold_start.md"))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import build_fmu
    tmp = Path(tempfile.mkdtemp(prefix="cold_start_"))
    plain = build_fmu.build_catheter_vessel(20, tmp / "CatheterVessel.fmu")
    with zipfile.ZipFile(plain) as z:   # resources/numba_cache_<tag> (build_fmu.kernel_cache)
        shipped = any(n.startswith("resources/numba_cache") for n in z.namelist())
    if not shipped:
        raise SystemExit(f"{plain} ships no kernel cache (build_fmu.kernel_cache failed: see above)")
    cached = plain
    other = other_numba(cached, tmp / "CatheterVessel_other.fmu")
    bare = tmp / "CatheterVessel_bare.fmu"          # without a shipped cache
    with zipfile.ZipFile(plain) as zi, zipfile.ZipFile(bare, "w", zipfile.ZIP_DEFLATED) as zo:
        for item in zi.infolist():
            if not item.filename.startswith("resources/numba_cache"):
                zo.writestr(item, zi.read(item))
    load0 = load()
    res = {k: [] for k in ("shipped cache", "shipped cache, no scipy", "no shipped cache", "user cache warm",
                           "other numba", "numpy reference")}
    for r in range(a.repeat):
        res["shipped cache"].append(run(cached, tmp / f"xdg_s{r}"))
        res["shipped cache, no scipy"].append(run(cached, tmp / f"xdg_ns{r}", {"COLD_START_NO_SCIPY": NO_SCIPY}))
        res["numpy reference"].append(run(cached, tmp / f"xdg_n{r}", {"CATHETER_VESSEL_KERNEL": "numpy"}))
        if r == 0:   # each of these compiles for 10-30 s: once
            res["no shipped cache"].append(run(bare, tmp / "xdg_bare"))
            res["user cache warm"].append(run(bare, tmp / "xdg_bare"))
            res["other numba"].append(run(other, tmp / "xdg_other"))
        else:
            res["user cache warm"].append(run(bare, tmp / "xdg_bare"))
    med = statistics.median
    lines = ["# Cold start: extract, instantiate, initialize, first 1 ms step (fresh process)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}. Load average (1, 5, 15 min): {load0} at the start, {load()} at "
             "the end — shared with other sessions: wall times include waiting for a core.", "",
             f"`python benchmarks/cold_start.py --repeat {a.repeat}` — n = 20. "
             + "The FMU as build_fmu.py builds it ships the kernel's cache (resources/numba_cache_<tag>); "
             "\"no scipy\": the same FMU in a child where scipy cannot be imported (a meta-path finder), as in a "
             "runtime installed from its requirements.txt.", "",
             "| case | runs | spawn -> first step s (med) | of which imports / extract / instantiate+init / first step | "
             "of init: kernel cache load or compile s (med) | process CPU s (med) | exit code | miss logged | "
             "un-renamed catheter_physics imported | scipy imported |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for k, rows in res.items():
        ph = " / ".join(f"{med(x[p] for x in rows):.2f}" for p in ("imports", "extract", "instantiate+init", "first step"))
        lines.append(f"| {k} | {len(rows)} | {med(x['spawn to first step'] for x in rows):.2f} | {ph} | "
                     f"{med(x['cache load'] for x in rows):.2f} | {med(x['process CPU'] for x in rows):.2f} | {sorted({x['rc'] for x in rows})} | "
                     f"{sorted({x['miss logged'] for x in rows})} | {sorted({x['host copy'] for x in rows})} | "
                     f"{sorted({x['scipy'] for x in rows})} |")
    best = med(x["spawn to first step"] for x in res["shipped cache"])
    sh, ns = res["shipped cache"], res["shipped cache, no scipy"]
    m = {k: med(x[k] for x in sh) for k in ("imports", "extract", "instantiate+init", "first step", "cache load")}
    lines += ["", f"Target: <= {TARGET_S} s with the shipped cache: "
              + (f"met ({best:.2f} s)." if best <= TARGET_S else f"NOT met: {best:.2f} s, {best / TARGET_S:.2f}x."),
              "", f"Where the shipped-cache start goes (medians): the host's imports (fmpy, numpy) {m['imports']:.2f} s, "
              f"extracting {m['extract']:.2f} s, instantiate + initialize {m['instantiate+init']:.2f} s — of which the "
              f"kernel's cache load {m['cache load']:.2f} s ({med(x['cache load'] for x in ns):.2f} s where scipy cannot "
              "be imported: numba imports scipy.linalg.cython_blas when its CPU target starts, if scipy is there), "
              f"the rest numba's own import, the FMU's modules and build_model — and the first step "
              f"{m['first step'] * 1e3:.1f} ms (the stepper is made at initialization).",
              "", "What the kernel logged (first run of each case):", ""]
    for k, rows in res.items():
        for l in rows[0]["log"][:3]:
            lines.append(f"- {k}: `{l[:300]}`")
    lines += ["", "A read-only resources folder is not measured here (this machine runs as root, so a "
              "folder cannot be made unwritable for the test); tests/test_kernel_cache.py checks that "
              "path: the shipped files are copied to the user cache folder and loaded from there.", ""]
    text = "\n".join(lines) + "\n"
    print(text)
    a.out.write_text(text)


if __name__ == "__main__":
    main()
