"""Run scenarios through the FMU with fmpy, in worker processes.

A process that loaded a numpy-using pythonfmu FMU often aborts at exit (SPEC 8), so no
FMU is ever loaded in the calling process: `simulate` splits the jobs over worker
subprocesses (`python -m harness.simulate JOBFILE`), each of which extracts the FMU once,
runs its jobs with `fmpy.simulate_fmu`, writes one result CSV per job (fmpy.util.write_csv,
the FMI cross-check format), reports each job on stdout as it finishes and ends with
os._exit(0). The caller reads the CSVs back as numpy structured arrays.
"""
from __future__ import annotations

import importlib.util
import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FMU = ROOT / "build" / "CatheterVessel.fmu"
_MARK = "@@HARNESS_JOB@@"


class SimulationError(RuntimeError):
    pass


def _build_fmu_module():
    """build_fmu.py (repo root, not a package) as a module."""
    if "build_fmu" not in sys.modules:
        spec = importlib.util.spec_from_file_location("build_fmu", ROOT / "build_fmu.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["build_fmu"] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
    return sys.modules["build_fmu"]


def fmu_path(fmu=None) -> Path:
    """The FMU to run: `fmu` if given (must exist), else build/CatheterVessel.fmu, built
    (build_fmu.build_catheter_vessel, 20 links) if missing or older than its sources."""
    if fmu is not None:
        fmu = Path(fmu)
        if not fmu.is_file():
            raise SimulationError(f"{fmu}: no such FMU")
        return fmu
    bf = _build_fmu_module()
    target = bf.TARGETS["CatheterVessel"]
    sources = [ROOT / "build_fmu.py", target.script]
    for f in target.project_files:
        sources += sorted(Path(f).rglob("*.py")) if Path(f).is_dir() else [Path(f)]
    newest = max(f.stat().st_mtime for f in sources)
    if not DEFAULT_FMU.is_file() or DEFAULT_FMU.stat().st_mtime < newest:
        print(f"building {DEFAULT_FMU.relative_to(ROOT)} (build_fmu.py)", file=sys.stderr)
        DEFAULT_FMU.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=DEFAULT_FMU.parent) as tmp:
            built = bf.build_catheter_vessel(20, Path(tmp) / DEFAULT_FMU.name)
            os.replace(built, DEFAULT_FMU)  # atomic: a concurrent reader sees old or new
    return DEFAULT_FMU


def job(scn, csv, extra_outputs=(), start_values=None) -> dict:
    """The worker's description of one run of scenario `scn` (harness.scenario.Scenario):
    its start values (or `start_values`), inputs, time grid, the outputs plus
    `extra_outputs`, and the CSV file to write."""
    outputs = list(dict.fromkeys([*scn.outputs, *extra_outputs]))
    inputs = None if scn.inputs is None else {k: v.tolist() for k, v in scn.inputs.items()}
    return {"name": scn.name, "start_values": dict(start_values or scn.start_values),
            "inputs": inputs, "stop_time": scn.stop_time,
            "output_interval": scn.output_interval, "outputs": outputs, "csv": str(csv)}


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def simulate(fmu, jobs: list, workers: int | None = None, progress: bool = True,
             desc: str = "simulate") -> dict:
    """Run `jobs` (see `job`) on `fmu` in worker processes; returns {name: report} with
    report = {"ok": bool, "seconds": float, "csv": path} or {"ok": False, "error": msg}."""
    from tqdm import tqdm

    names = [j["name"] for j in jobs]
    if len(set(names)) != len(names):
        raise SimulationError("job names must be unique")
    workers = max(1, min(len(jobs), workers or default_workers()))
    chunks = [jobs[k::workers] for k in range(workers)]
    reports: dict = {}
    done: queue.Queue = queue.Queue()
    with tempfile.TemporaryDirectory(prefix="harness_jobs_") as tmp:
        procs = []
        for k, chunk in enumerate(chunks):
            spec = Path(tmp) / f"jobs{k}.json"
            spec.write_text(json.dumps({"fmu": str(Path(fmu).resolve()), "jobs": chunk}))
            err = open(Path(tmp) / f"stderr{k}.txt", "w+")
            p = subprocess.Popen([sys.executable, "-m", "harness.simulate", str(spec)],
                                 stdout=subprocess.PIPE, stderr=err, text=True, cwd=ROOT)
            threading.Thread(target=_read_reports, args=(p, done), daemon=True).start()
            procs.append((p, err, chunk))
        with tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress,
                  file=sys.stderr) as bar:
            finished = 0
            while finished < len(procs):
                item = done.get()
                if item is None:
                    finished += 1
                    continue
                reports[item.pop("name")] = item
                bar.update(1)
        for p, err, chunk in procs:
            p.wait()
            err.seek(0)
            tail = err.read()[-3000:]
            err.close()
            for j in chunk:
                reports.setdefault(j["name"], {
                    "ok": False, "error": f"worker ended (rc {p.returncode}) before reporting "
                                          f"this run; its stderr:\n{tail}"})
    return reports


def _read_reports(proc, done):
    for line in proc.stdout:
        if line.startswith(_MARK):
            done.put(json.loads(line[len(_MARK):]))
    done.put(None)


def read_result(csv):
    """A result CSV written by a worker, as a structured array (float64 columns)."""
    from .scenario import read_table
    return read_table(csv)


# ---- worker side ------------------------------------------------------------------------
def _run_job(unzipdir, md, spec, log) -> "np.ndarray":
    import numpy as np
    from fmpy import simulate_fmu

    def logger(env, instance, status, category, message):
        if status > 0:  # warnings and errors
            log.append(message.decode("utf-8", "replace"))

    signals = None
    if spec["inputs"] is not None:
        cols = spec["inputs"]
        signals = np.zeros(len(cols["time"]), dtype=[(n, np.float64) for n in cols])
        for n, v in cols.items():
            signals[n] = v
    return simulate_fmu(unzipdir, model_description=md, start_time=0.0,
                        stop_time=spec["stop_time"], output_interval=spec["output_interval"],
                        start_values=spec["start_values"], input=signals,
                        output=spec["outputs"], logger=logger)


def worker(spec_file) -> None:
    """Run the jobs of `spec_file`, report each on stdout, then os._exit(0) (SPEC 8)."""
    from fmpy import extract, read_model_description

    from .scenario import write_table

    spec = json.loads(Path(spec_file).read_text())
    unzipdir = extract(spec["fmu"])
    md = read_model_description(unzipdir)
    for j in spec["jobs"]:
        t0, log = time.perf_counter(), []
        try:
            result = _run_job(unzipdir, md, j, log)
            write_table(j["csv"], result)
            report = {"ok": True, "csv": j["csv"]}
        except Exception as e:  # reported to the caller with the FMU's messages
            msg = f"{type(e).__name__}: {e}"
            if log:
                msg += "\nFMU log:\n  " + "\n  ".join(log[-5:])
            report = {"ok": False, "error": msg}
        report.update(name=j["name"], seconds=time.perf_counter() - t0)
        sys.stdout.write(_MARK + json.dumps(report) + "\n")
        sys.stdout.flush()
    shutil.rmtree(unzipdir, ignore_errors=True)
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    worker(sys.argv[1])
