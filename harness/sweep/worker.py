"""The dask worker side of a sweep: one extracted FMU and one instance per FMU path in
each worker process (reset between runs)."""
from __future__ import annotations

import contextlib
import io
import os
import time

import numpy as np

from .. import child, simulate
from .spec import STATUS_FAILED, STATUS_OK

_CACHE: dict = {}


def _instance(fmu: str) -> dict:
    """This process' FMU (extracted once) and its FMU2Slave (instantiated once), by path."""
    c = _CACHE.get(fmu)
    if c is None:
        from fmpy import extract, read_model_description

        t0 = time.perf_counter()
        unzipdir = extract(fmu)
        md = read_model_description(unzipdir)
        t1 = time.perf_counter()
        slave = child.Slave(fmu, unzip_dir=unzipdir, model_description=md, initialize=False)
        c = _CACHE[fmu] = {"unzipdir": unzipdir, "md": md, "slave": slave,
                           "extract_s": t1 - t0, "instantiate_s": time.perf_counter() - t1,
                           "runs": 0}
    return c


def run_point(fmu: str, spec: dict) -> dict:
    """Run one job on this process' cached instance (reset first); never raises: a failed
    run is reported with its message and the FMU's log."""
    c = _instance(fmu)
    row = {"id": spec["name"], "worker": os.getpid()}
    if c["runs"] == 0:
        row.update(extract_s=c["extract_s"], instantiate_s=c["instantiate_s"])
    c["runs"] += 1
    c["slave"].log.clear()
    t0 = time.perf_counter()
    try:
        c["slave"].fmu.reset()
    except Exception:  # an instance that cannot be reset: a new one
        _CACHE.pop(fmu)
        c = _instance(fmu)
        c["runs"] += 1
    t1, c1 = time.perf_counter(), time.process_time()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # fmpy's 'missing input' notes
            result = simulate._run_job(c["unzipdir"], c["md"], spec, [],
                                       fmu_instance=c["slave"].fmu)
        for name in spec["outputs"]:
            for t in spec["times"]:
                row[f"{name}@{t:g}"] = float(np.interp(t, result["time"], result[name]))
        row.update(status=STATUS_OK, message="")
    except Exception as e:
        msg = f"{type(e).__name__}: {e}"
        log = c["slave"].messages(min_status=1)  # warnings and errors
        if log:
            msg += " | FMU log: " + " | ".join(log[-5:])
        row.update(status=STATUS_FAILED, message=msg)
    row.update(reset_s=t1 - t0, sim_s=time.perf_counter() - t1,
               sim_cpu_s=time.process_time() - c1)
    return row
