"""Run scenarios through the FMU with fmpy, in worker processes.

No FMU is loaded in the calling process (a run that crashes cannot take the caller with
it): `simulate` starts worker subprocesses
(`python -m harness.simulate FMU`, one per core, harness.child), each of which extracts the FMU once,
takes jobs from its stdin one at a time, runs each with `fmpy.simulate_fmu`, writes its
result CSV (the FMI cross-check format), reports it on stdout, and ends normally at the
end of its stdin. The caller reads the CSVs back as structured arrays.
"""
from __future__ import annotations

import importlib.util
import json
import os
import queue
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

from . import child, paths

DEFAULT_FMU = paths.DEFAULT_FMU


class SimulationError(RuntimeError):
    pass


def build_fmu_module():
    """The build code: build_fmu.py of the checkout, else the installed `build_fmu`."""
    if "build_fmu" not in sys.modules:
        if not paths.CHECKOUT:
            import build_fmu  # installed beside the harness (py-modules)
            return build_fmu
        spec = importlib.util.spec_from_file_location("build_fmu", paths.ROOT / "build_fmu.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["build_fmu"] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
    return sys.modules["build_fmu"]


def fmu_path(fmu=None) -> Path:
    """The FMU to run: `fmu` if given (must exist), else the default build
    (paths.DEFAULT_FMU: build/CatheterVessel.fmu in a checkout), (re)built
    (build_fmu.build_catheter_vessel, 20 links) unless it records (build_fmu.built_from)
    the default options and the present sources."""
    if fmu is not None:
        fmu = Path(fmu)
        if not fmu.is_file():
            raise SimulationError(f"{fmu}: no such FMU file")
        return fmu
    why = stale(DEFAULT_FMU)
    if why:
        print(f"building {paths.shown(DEFAULT_FMU)} ({why})", file=sys.stderr)
        DEFAULT_FMU.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=DEFAULT_FMU.parent) as tmp:
            built = build_fmu_module().build_catheter_vessel(20, Path(tmp) / DEFAULT_FMU.name)
            os.replace(built, DEFAULT_FMU)  # atomic: a concurrent reader sees old or new
    return DEFAULT_FMU


def stale(fmu, options: dict | None = None) -> str | None:
    """Why `fmu` is not a build of `options` (default: the default build) from the
    present sources, or None when it is."""
    bf = build_fmu_module()
    if not Path(fmu).is_file():
        return "missing"
    have = bf.read_built_from(fmu)
    want = bf.built_from("CatheterVessel", options or {})
    if have is None:
        return "it records no build_info.json: built by an older build_fmu.py"
    if have.get("options") != want["options"]:
        return f"it was built by `{have.get('command')}`, not `{want['command']}`"
    if have.get("sources") != want["sources"]:
        return "its sources changed since it was built"
    return None


def job(scn, csv, extra_outputs=(), start_values=None) -> dict:
    """The worker's description of one run of scenario `scn` (harness.scenario.Scenario):
    its start values (or `start_values`), inputs, time grid, the outputs plus
    `extra_outputs`, and the CSV file to write."""
    outputs = list(dict.fromkeys([*scn.outputs, *extra_outputs]))
    inputs = None if scn.inputs is None else {k: v.tolist() for k, v in scn.inputs.items()}
    start = scn.start_values if start_values is None else start_values
    return {"name": scn.name, "start_values": dict(start),
            "inputs": inputs, "stop_time": scn.stop_time,
            "output_interval": scn.output_interval, "outputs": outputs, "csv": str(csv)}


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def simulate(fmu, jobs: list, workers: int | None = None, progress: bool = True,
             desc: str = "simulate") -> dict:
    """Run `jobs` (see `job`) on `fmu` in worker processes, each handed its next job when
    it reports the last; returns {name: report} with report = {"ok": True, "seconds": s,
    "csv": path} or {"ok": False, "error": msg}."""
    from tqdm import tqdm

    names = [j["name"] for j in jobs]
    if len(set(names)) != len(names):
        raise SimulationError("job names must be unique")
    pending = list(jobs)
    reports: dict = {}
    done: queue.Queue = queue.Queue()
    with tempfile.TemporaryDirectory(prefix="harness_jobs_") as tmp:
        pool = []
        for k in range(max(1, min(len(jobs), workers or default_workers()))):
            err = open(Path(tmp) / f"stderr{k}.txt", "w+")
            p = child.start_worker("harness.simulate", [Path(fmu).resolve()], stderr=err)
            threading.Thread(target=_read_reports, args=(k, p, done), daemon=True).start()
            pool.append({"proc": p, "err": err, "running": None})
            _feed(pool[k], pending)
        with tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress,
                  file=sys.stderr) as bar:
            live = len(pool)
            while live:
                k, item = done.get()
                if item is None:  # the worker's stdout closed: it has ended
                    live -= 1
                    continue
                reports[item.pop("name")] = item
                pool[k]["running"] = None
                bar.update(1)
                _feed(pool[k], pending)
        for w in pool:
            w["proc"].wait()
            w["err"].seek(0)
            tail = w["err"].read()[-3000:]
            w["err"].close()
            if w["running"] is not None:
                reports[w["running"]] = {
                    "ok": False, "error": f"worker ended (rc {w['proc'].returncode}) during "
                                          f"this run; its stderr:\n{tail}"}
    for j in pending:
        reports[j["name"]] = {"ok": False, "error": "not run: every worker had ended"}
    return reports


def _feed(w, pending) -> None:
    """Hand worker `w` its next job, or tell it there is none (close its stdin)."""
    try:
        if pending:
            j = pending.pop(0)
            w["running"] = j["name"]
            w["proc"].stdin.write(json.dumps(j) + "\n")
            w["proc"].stdin.flush()
        else:
            w["proc"].stdin.close()
    except (BrokenPipeError, OSError):  # it has died; its reader reports the end
        pass


def _read_reports(k, proc, done):
    for rep in child.reports(proc):
        done.put((k, rep))
    done.put((k, None))


def read_result(csv):
    """A result CSV written by a worker, as a structured array (float64 columns)."""
    from .scenario import read_table
    return read_table(csv)


# ---- worker side ------------------------------------------------------------------------
def _run_job(unzipdir, md, spec, log, fmu_instance=None):
    """One run of job `spec` (a structured array of the outputs); `fmu_instance`: an
    instantiated (and reset) FMU2Slave to reuse (its logger is the one given at
    instantiation, not this `log`)."""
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
    # a refused step (fmi2Discard) leaves fmi2Terminated false (the FMU can go on), and fmpy
    # then retries the same step for ever: stop once time has not advanced three times
    last = [None, 0]

    def step_finished(time, recorder):
        last[1] = last[1] + 1 if time == last[0] else 0
        last[0] = time
        return last[1] < 3

    result = simulate_fmu(unzipdir, model_description=md, start_time=0.0,
                          stop_time=spec["stop_time"], output_interval=spec["output_interval"],
                          start_values=spec["start_values"], input=signals,
                          output=spec["outputs"], logger=logger, debug_logging=True,
                          fmu_instance=fmu_instance, step_finished=step_finished)
    end = result["time"][-1]
    if end < spec["stop_time"] - 1e-9 * max(1.0, spec["stop_time"]):
        raise SimulationError(f"the run ended at t = {end:g} s, before stop_time = "
                              f"{spec['stop_time']:g} s: the FMU refused a step")
    return result


def worker(fmu) -> None:
    """Run the jobs read from stdin (one JSON line each) on `fmu`, report each on stdout,
    and end normally at the end of stdin."""
    from fmpy import extract, read_model_description

    from .scenario import write_table

    unzipdir = extract(fmu)
    md = read_model_description(unzipdir)
    for line in sys.stdin:
        j = json.loads(line)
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
        child.report(report)
    shutil.rmtree(unzipdir, ignore_errors=True)


if __name__ == "__main__":
    worker(sys.argv[1])
