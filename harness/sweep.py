"""Parameter sweeps on dask.distributed (`python -m harness sweep SWEEP_FILE --out DIR`).

A sweep file (JSON, the project's in models/sweeps/; docs/sweep/README_section.md) names a
base scenario (a scenario file, harness/scenario.py), the axes (FMU variables of SPEC 7,
or `parameter_set`: which .ssv to apply) and the design: a full factorial of value lists
and ranges, a Latin hypercube or Monte Carlo samples of distributions:

    {
      "description": "Fig. 14 as a sweep",
      "scenario": "../scenarios/paper_TT_a05.json",
      "design": "factorial",                       # or "lhs" / "monte_carlo"
      "samples": 100, "seed": 1,                   # lhs / monte_carlo
      "axes": {
        "parameter_set": {"values": ["../parameters/TT.ssv", "../parameters/EE.ssv"]},
        "vessel.alpha": {"values": [5, 15, 25], "unit": "deg"},
        "vessel.K_v": {"range": [0.5, 32, 7], "scale": "log", "unit": "N/mm1.5"},
        "vessel.mu_s0": {"distribution": "uniform", "low": 0.06, "high": 0.16}
      },
      "baseline": {"parameter_set": "../parameters/TT.ssv"},
      "outputs": ["tip.x", "tip.y"],
      "times": [0.4]
    }

Each point's start values are the scenario's, then the point's parameter set, then its
axis values. A point's id is a hash of everything its run depends on (start values,
inputs, time grid, outputs), so a rerun skips the points already in the results table.
`baseline` (optional): overrides giving each point's base run (Fig. 14: the same point
with the TT set); the table then has `tip_dev@t`, the tip's distance from its base run's.

The runs go to dask.distributed workers (a LocalCluster of single-threaded processes, or
the scheduler at --scheduler). The calling process never loads the FMU: each worker
extracts it once, instantiates one FMU2Slave per FMU path (module-level cache) and resets
it between runs; the worker process ends with os._exit at interpreter exit (SPEC 8: a
process that loaded the FMU can abort at exit).
"""
from __future__ import annotations

import atexit
import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import scenario as scenario_mod
from . import simulate

ROOT = Path(__file__).resolve().parents[1]
SWEEP_DIR = ROOT / "models" / "sweeps"
KEYS = {"description", "fmu", "scenario", "design", "samples", "seed", "axes", "baseline",
        "outputs", "times", "stop_time", "report"}
DESIGNS = ("factorial", "lhs", "monte_carlo")
UNITS = {None: 1.0, "deg": math.pi / 180, "mm": 1e-3, "N/mm1.5": 1e3 ** 1.5, "1/deg": 180 / math.pi}
DISTRIBUTIONS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "normal": ("mean", "std"), "lognormal": ("median", "sigma"),
                 "triangular": ("low", "mode", "high")}
PSET = "parameter_set"
STATUS_OK, STATUS_FAILED = "ok", "failed"


class SweepError(ValueError):
    """A sweep file that cannot be run as written."""


@dataclass(frozen=True)
class Axis:
    name: str
    kind: str            # "values" | "range" | "distribution"
    values: tuple = ()   # values / range levels (SI; .ssv paths for parameter_set)
    dist: str = ""       # distribution name
    args: tuple = ()     # distribution arguments (SI)
    log: bool = False    # log-scaled (range scale "log", loguniform, lognormal)
    unit: str | None = None

    def display(self, v):
        """A value in the axis' own unit (the sweep file's)."""
        return v if self.name == PSET else v / UNITS[self.unit]


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    description: str
    fmu: Path | None
    scenario: scenario_mod.Scenario
    design: str
    samples: int
    seed: int
    axes: tuple
    baseline: dict | None   # {axis or variable: value (SI) or .ssv path}
    outputs: tuple
    times: tuple
    report: dict


def _err(path, msg):
    return SweepError(f"{path}: {msg}")


def resolve(arg) -> Path:
    """A sweep file: a path, or a bare name in models/sweeps/."""
    p = Path(arg)
    if p.is_file():
        return p
    named = SWEEP_DIR / f"{arg}.json"
    if named.is_file():
        return named
    raise SweepError(f"{arg}: no such sweep file (nor {named.relative_to(ROOT)})")


def _num(path, where, x):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise _err(path, f"{where} must be a finite number, got {x!r}")
    return float(x)


def _ssv(path, where, rel):
    if not isinstance(rel, str):
        raise _err(path, f"{where}: a parameter set is the path of an .ssv file, got {rel!r}")
    p = (path.parent / rel).resolve()
    if not p.is_file():
        raise _err(path, f"{where}: parameter set {rel!r} not found ({p})")
    return str(p)


def _axis(path, name, raw) -> Axis:
    where = f"axes.{name}"
    if not isinstance(raw, dict):
        raise _err(path, f"{where} must be an object with 'values', 'range' or 'distribution'")
    kinds = [k for k in ("values", "range", "distribution") if k in raw]
    if len(kinds) != 1:
        raise _err(path, f"{where}: give exactly one of 'values', 'range', 'distribution'")
    unit = raw.get("unit")
    if unit not in UNITS:
        raise _err(path, f"{where}.unit: unknown unit {unit!r} (known: "
                         f"{', '.join(u for u in UNITS if u)}; default SI)")
    f = UNITS[unit]
    kind = kinds[0]
    if name == PSET:
        if kind != "values" or not isinstance(raw["values"], list) or not raw["values"]:
            raise _err(path, f"{where}: a parameter set axis takes 'values' (.ssv paths)")
        return Axis(name, "values", tuple(_ssv(path, where, v) for v in raw["values"]))
    if kind == "values":
        vals = raw["values"]
        if not isinstance(vals, list) or not vals:
            raise _err(path, f"{where}.values must be a non-empty list of numbers")
        return Axis(name, kind, tuple(_num(path, f"{where}.values", v) * f for v in vals),
                    unit=unit)
    if kind == "range":
        r = raw["range"]
        if not isinstance(r, list) or len(r) != 3 or not isinstance(r[2], int) or r[2] < 1:
            raise _err(path, f"{where}.range must be [low, high, count]")
        lo, hi = (_num(path, f"{where}.range", v) * f for v in r[:2])
        scale = raw.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise _err(path, f"{where}.scale must be 'linear' or 'log'")
        if scale == "log" and min(lo, hi) <= 0:
            raise _err(path, f"{where}: a log range needs low, high > 0")
        levels = (np.geomspace(lo, hi, r[2]) if scale == "log" else np.linspace(lo, hi, r[2]))
        return Axis(name, kind, tuple(float(v) for v in levels), log=scale == "log",
                    args=(lo, hi), unit=unit)
    dist = raw["distribution"]
    if dist not in DISTRIBUTIONS:
        raise _err(path, f"{where}.distribution: unknown {dist!r} (known: "
                         f"{', '.join(DISTRIBUTIONS)})")
    need = DISTRIBUTIONS[dist]
    if set(raw) - {"distribution", "unit", *need}:
        raise _err(path, f"{where}: a {dist} distribution takes {', '.join(need)} "
                         f"(got {', '.join(sorted(set(raw) - {'distribution', 'unit'}))})")
    args = [_num(path, f"{where}.{k}", raw.get(k)) for k in need]
    scaled = {"sigma"}  # dimensionless
    args = tuple(a if k in scaled else a * f for k, a in zip(need, args))
    if dist in ("uniform", "loguniform", "triangular") and not args[0] < args[-1]:
        raise _err(path, f"{where}: needs low < high")
    if dist == "loguniform" and args[0] <= 0:
        raise _err(path, f"{where}: loguniform needs low > 0")
    return Axis(name, "distribution", dist=dist, args=args,
                log=dist in ("loguniform", "lognormal"), unit=unit)


def load(path) -> Sweep:
    """Read and check a sweep file and its scenario (variable names: check_variables)."""
    path = Path(path)
    raw = scenario_mod.read_object(path, KEYS, ("scenario", "axes"), SweepError)
    scn_path = (path.parent / raw["scenario"]).resolve()
    scn = scenario_mod.load(scn_path)
    if "stop_time" in raw:
        stop = _num(path, "stop_time", raw["stop_time"])
        if stop <= 0 or scn.output_interval > stop:
            raise _err(path, f"stop_time = {stop} must be > 0 and >= the scenario's "
                             f"output_interval ({scn.output_interval})")
        scn = scenario_mod.Scenario(**{**scn.__dict__, "stop_time": stop})
    design = raw.get("design", "factorial")
    if design not in DESIGNS:
        raise _err(path, f"design must be one of {', '.join(DESIGNS)}, got {design!r}")
    samples = raw.get("samples", 0 if design == "factorial" else None)
    if design != "factorial" and (not isinstance(samples, int) or samples < 1):
        raise _err(path, f"a {design} design needs 'samples' (an integer >= 1)")
    seed = raw.get("seed", 0)
    if not isinstance(raw["axes"], dict) or not raw["axes"]:
        raise _err(path, "axes must be a non-empty object {name: axis}")
    axes = tuple(_axis(path, n, a) for n, a in raw["axes"].items())
    if design == "factorial":
        for a in axes:
            if a.kind == "distribution":
                raise _err(path, f"axes.{a.name}: a factorial design needs values or a range, "
                                 "not a distribution (use design lhs or monte_carlo)")
    baseline = raw.get("baseline")
    if baseline is not None:
        if not isinstance(baseline, dict) or not baseline:
            raise _err(path, "baseline must be an object {axis or variable: value}")
        baseline = {k: _ssv(path, f"baseline.{k}", v) if k == PSET else
                    _num(path, f"baseline.{k}", v) for k, v in baseline.items()}
    outputs = raw.get("outputs", ["tip.x", "tip.y"])
    if not isinstance(outputs, list) or not outputs or not all(isinstance(o, str) for o in outputs):
        raise _err(path, "outputs must be a non-empty list of variable names")
    times = raw.get("times", [scn.stop_time])
    if not isinstance(times, list) or not times:
        raise _err(path, "times must be a non-empty list of times (s)")
    for t in times:
        if not 0 <= _num(path, "times", t) <= scn.stop_time:
            raise _err(path, f"times: {t} is outside 0 .. stop_time = {scn.stop_time}")
    fmu = None
    if raw.get("fmu") is not None:
        fmu = (path.parent / raw["fmu"]).resolve()
    return Sweep(name=path.stem, path=path.resolve(), description=raw.get("description", ""),
                 fmu=fmu, scenario=scn, design=design, samples=samples or 0, seed=seed,
                 axes=axes, baseline=baseline, outputs=tuple(outputs),
                 times=tuple(float(t) for t in times), report=raw.get("report", {}))


def check_variables(sw: Sweep, model_description) -> None:
    """Check the scenario, the axes, the baseline and the outputs against the FMU's
    modelDescription (read from the .fmu, never loaded): axes must be parameters or
    inputs that the scenario does not drive as signals."""
    scenario_mod.check_variables(sw.scenario, model_description)
    md_vars = {v.name: v for v in model_description.modelVariables}
    known = list(md_vars)
    names = [(f"axes.{a.name}", a.name) for a in sw.axes]
    names += [(f"baseline.{k}", k) for k in (sw.baseline or {})]
    for where, name in names:
        if name == PSET:
            continue
        v = md_vars.get(name)
        if v is None:
            raise scenario_mod._unknown(sw.path, where, name, known)
        if v.causality not in ("parameter", "input"):
            raise _err(sw.path, f"{where}: {name!r} is a {v.causality}; only parameters and "
                                "inputs can be swept")
        if sw.scenario.inputs and name in sw.scenario.inputs:
            raise _err(sw.path, f"{where}: {name!r} is an input signal of the scenario")
    for name in sw.outputs:
        if name not in md_vars:
            raise scenario_mod._unknown(sw.path, "outputs", name, known)
    if sw.baseline and ("tip.x" not in sw.outputs or "tip.y" not in sw.outputs):
        raise _err(sw.path, "a baseline needs outputs tip.x and tip.y (tip_dev)")


# ---- design ---------------------------------------------------------------------------
def _from_unit(axis: Axis, u: np.ndarray) -> list:
    """Map uniform samples u in (0, 1) to the axis' values."""
    from scipy import stats

    if axis.kind in ("values",):
        k = np.minimum((u * len(axis.values)).astype(int), len(axis.values) - 1)
        return [axis.values[i] for i in k]
    if axis.kind == "range":  # continuous over [low, high]
        lo, hi = axis.args
        return list(np.exp(np.log(lo) + u * np.log(hi / lo)) if axis.log else lo + u * (hi - lo))
    a = axis.args
    if axis.dist == "uniform":
        x = a[0] + u * (a[1] - a[0])
    elif axis.dist == "loguniform":
        x = np.exp(np.log(a[0]) + u * np.log(a[1] / a[0]))
    elif axis.dist == "normal":
        x = stats.norm.ppf(u, loc=a[0], scale=a[1])
    elif axis.dist == "lognormal":
        x = a[0] * np.exp(a[1] * stats.norm.ppf(u))
    else:  # triangular
        x = stats.triang.ppf(u, (a[1] - a[0]) / (a[2] - a[0]), loc=a[0], scale=a[2] - a[0])
    return [float(v) for v in x]


def design(sw: Sweep) -> list[dict]:
    """The sweep's points: [{axis name: value (SI) or .ssv path}]."""
    names = [a.name for a in sw.axes]
    if sw.design == "factorial":
        return [dict(zip(names, combo)) for combo in itertools.product(*(a.values for a in sw.axes))]
    if sw.design == "lhs":
        from scipy.stats import qmc
        u = qmc.LatinHypercube(d=len(sw.axes), seed=sw.seed).random(sw.samples)
    else:
        u = np.random.default_rng(sw.seed).random((sw.samples, len(sw.axes)))
    cols = [_from_unit(a, u[:, k]) for k, a in enumerate(sw.axes)]
    return [dict(zip(names, (c[i] for c in cols))) for i in range(sw.samples)]


def start_values(sw: Sweep, point: dict) -> dict:
    """The run's start values: the scenario's, the point's parameter set, its values."""
    from catheter_physics import read_ssv

    values = dict(sw.scenario.start_values)
    if PSET in point:
        values.update(read_ssv(point[PSET]))
    values.update({k: v for k, v in point.items() if k != PSET})
    return values


def job(sw: Sweep, point: dict) -> dict:
    """The worker's job for a point (harness.simulate.job's format) with its id."""
    spec = simulate.job(sw.scenario, csv="", start_values=start_values(sw, point))
    spec["outputs"] = list(sw.outputs)
    spec.pop("csv")
    spec["times"] = list(sw.times)
    key = json.dumps({k: spec[k] for k in ("start_values", "inputs", "stop_time",
                                             "output_interval", "outputs", "times")},
                     sort_keys=True)
    spec["name"] = hashlib.sha1(key.encode()).hexdigest()[:12]
    return spec


def points(sw: Sweep) -> list[dict]:
    """[{"id", "role" ("point" | "baseline"), "index", "base", "point", "job"}]: the design's
    points and the base runs they need that are not points themselves (one per id)."""
    rows, seen = [], {}
    base_needed = []
    for i, p in enumerate(design(sw)):
        j = job(sw, p)
        base = None
        if sw.baseline:
            bp = {**p, **sw.baseline}
            bj = job(sw, bp)
            base = bj["name"]
            base_needed.append((bp, bj))
        rows.append({"id": j["name"], "role": "point", "index": i, "base": base, "point": p,
                     "job": j})
        seen.setdefault(j["name"], rows[-1])
    for bp, bj in base_needed:
        if bj["name"] not in seen:
            seen[bj["name"]] = {"id": bj["name"], "role": "baseline", "index": -1,
                                "base": bj["name"], "point": bp, "job": bj}
            rows.append(seen[bj["name"]])
    return rows


# ---- worker side ------------------------------------------------------------------------
_CACHE: dict = {}


def _exit_now():  # SPEC 8: skip the interpreter's finalization in a process that loaded the FMU
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _instance(fmu: str) -> dict:
    """This process' FMU (extracted once) and its FMU2Slave (instantiated once), by path."""
    c = _CACHE.get(fmu)
    if c is None:
        from fmpy import extract, instantiate_fmu, read_model_description

        t0 = time.perf_counter()
        unzipdir = extract(fmu)
        md = read_model_description(unzipdir)
        t1 = time.perf_counter()
        log: list = []

        def logger(env, instance, status, category, message):
            if status > 0:
                log.append(message.decode("utf-8", "replace"))

        inst = instantiate_fmu(unzipdir, md, "CoSimulation", debug_logging=True, logger=logger)
        if not _CACHE:
            atexit.register(_exit_now)
        c = _CACHE[fmu] = {"unzipdir": unzipdir, "md": md, "instance": inst, "log": log,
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
    c["log"].clear()
    t0 = time.perf_counter()
    try:
        c["instance"].reset()
    except Exception:  # an instance that cannot be reset: a new one
        _CACHE.pop(fmu)
        c = _instance(fmu)
        c["runs"] += 1
    t1, c1 = time.perf_counter(), time.process_time()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # fmpy's 'missing input' notes
            result = simulate._run_job(c["unzipdir"], c["md"], spec, c["log"],
                                       fmu_instance=c["instance"])
        for name in spec["outputs"]:
            for t in spec["times"]:
                row[f"{name}@{t:g}"] = float(np.interp(t, result["time"], result[name]))
        row.update(status=STATUS_OK, message="")
    except Exception as e:
        msg = f"{type(e).__name__}: {e}"
        if c["log"]:
            msg += " | FMU log: " + " | ".join(c["log"][-5:])
        row.update(status=STATUS_FAILED, message=msg)
    row.update(reset_s=t1 - t0, sim_s=time.perf_counter() - t1,
               sim_cpu_s=time.process_time() - c1)
    return row


# ---- results table ----------------------------------------------------------------------
def columns(sw: Sweep) -> list[str]:
    outs = [f"{o}@{t:g}" for o in sw.outputs for t in sw.times]
    dev = [f"tip_dev@{t:g}" for t in sw.times] if sw.baseline else []
    return ["id", "role", "index", "base", *[a.name for a in sw.axes], "status", *outs, *dev,
            "message", "sim_s", "sim_cpu_s", "reset_s", "extract_s", "instantiate_s", "worker"]


def read_results(path) -> list[dict]:
    """The rows of a results CSV (strings; '' for missing)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _cell(axis_name, v, axes):
    if axis_name == PSET:
        return Path(v).stem
    return repr(axes[axis_name].display(v))


def _finish(sw: Sweep, table: Path, rows: list[dict]) -> None:
    """Rewrite the table with tip_dev (the tip's distance from its base run's) filled in;
    also as parquet if pyarrow is installed."""
    by_id = {r["id"]: r for r in rows}
    for r in rows:
        b = by_id.get(r.get("base") or "")
        for t in sw.times:
            key = f"tip_dev@{t:g}"
            if not sw.baseline:
                continue
            r[key] = ""
            if b and r["status"] == STATUS_OK and b["status"] == STATUS_OK:
                d = math.hypot(float(r[f"tip.x@{t:g}"]) - float(b[f"tip.x@{t:g}"]),
                               float(r[f"tip.y@{t:g}"]) - float(b[f"tip.y@{t:g}"]))
                r[key] = repr(d)
    cols = columns(sw)
    tmp = table.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["role"] != "point", int(r["index"]), r["id"])))
    os.replace(tmp, table)
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ImportError:
        return
    opts = pacsv.ConvertOptions(strings_can_be_null=True,
                                column_types={"id": pa.string(), "base": pa.string(),
                                              "message": pa.string()})
    pq.write_table(pacsv.read_csv(table, convert_options=opts), table.with_suffix(".parquet"))


# ---- driver -----------------------------------------------------------------------------
def client_for(scheduler=None, workers=None):
    """A dask Client: on the scheduler at `scheduler`, else on a new LocalCluster of
    `workers` (default: all cores) single-threaded worker processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers or simulate.default_workers(), processes=True,
                           threads_per_worker=1, dashboard_address=":0")
    return Client(cluster)


def run(sw: Sweep, out, scheduler=None, workers=None, retry_failed=False, progress=True,
        client=None, fmu=None, limit=None) -> dict:
    """Run the sweep's missing points into out/results.csv; returns a summary. `client`:
    an existing dask Client to use; `limit`: submit at most this many runs (tests)."""
    from dask.distributed import as_completed
    from fmpy import read_model_description
    from tqdm import tqdm

    fmu = Path(fmu or sw.fmu or simulate.fmu_path())
    check_variables(sw, read_model_description(str(fmu)))  # reads the XML, loads nothing
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "results.csv"
    pts = points(sw)
    old = {r["id"]: r for r in read_results(table)}
    ids = {p["id"] for p in pts}
    done = {i for i, r in old.items() if i in ids and (r["status"] == STATUS_OK or
                                                        (r["status"] and not retry_failed))}
    todo = [p for p in pts if p["id"] not in done]
    if limit is not None:
        todo = todo[:limit]
    axes = {a.name: a for a in sw.axes}
    rows = {}
    for p in pts:  # the table's rows: the design's, with results where there are
        r = {"id": p["id"], "role": p["role"], "index": str(p["index"]), "base": p["base"] or "",
             "status": "", **{k: _cell(k, v, axes) for k, v in p["point"].items() if k in axes}}
        if p["id"] in done:
            r.update({k: v for k, v in old[p["id"]].items() if k not in r or k == "status"})
        rows[p["id"]] = r
    print(f"sweep {sw.name}: {len(pts)} runs ({len(done)} already in {table}), "
          f"{len(todo)} to run on {fmu.name}", file=sys.stderr)
    t0 = time.perf_counter()
    n_failed = 0
    if todo:
        own = client is None
        client = client or client_for(scheduler, workers)
        try:
            print(f"dask dashboard: {client.dashboard_link}"
                  + ("" if _has_bokeh() else " (served only with bokeh installed)"),
                  file=sys.stderr)
            cols = columns(sw)
            _finish(sw, table, list(rows.values()))  # the table as it stands (resumable)
            fut = [client.submit(run_point, str(fmu.resolve()), p["job"], key=f"run-{p['id']}",
                                 pure=False) for p in todo]
            with open(table, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
                for fu in tqdm(as_completed(fut), total=len(fut), desc=f"sweep {sw.name}",
                               unit="run", disable=not progress, file=sys.stderr):
                    try:
                        res = fu.result()
                    except Exception as e:  # the worker died (e.g. a crash in the FMU)
                        res = {"id": fu.key[4:], "status": STATUS_FAILED,
                               "message": f"worker lost: {type(e).__name__}: {e}"}
                    n_failed += res["status"] != STATUS_OK
                    rows[res["id"]].update({k: (v if isinstance(v, str) else repr(v))
                                            for k, v in res.items()})
                    w.writerow(rows[res["id"]])
                    f.flush()
        finally:
            if own:
                _close(client)
    elapsed = time.perf_counter() - t0
    _finish(sw, table, list(rows.values()))
    return {"table": table, "runs": len(pts), "skipped": len(done), "ran": len(todo),
            "failed": n_failed, "seconds": elapsed}


def _has_bokeh() -> bool:
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


def _close(client) -> None:
    """Close the client and its LocalCluster; a worker that aborts at exit (SPEC 8) does
    not fail the sweep (the workers end with os._exit, see _instance)."""
    cluster = client.cluster
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception as e:  # noqa: BLE001 - the results are written already
        print(f"warning: closing the dask cluster: {e}", file=sys.stderr)


# ---- command ----------------------------------------------------------------------------
def register(subparsers):
    p = subparsers.add_parser("sweep", help="parameter sweep / sensitivity study on dask",
                              description=__doc__.splitlines()[0])
    p.add_argument("sweep_file", help="sweep JSON file, or a name in models/sweeps/")
    p.add_argument("--out", required=True, type=Path, help="output folder (results.csv, report)")
    p.add_argument("--scheduler", help="address of a running dask scheduler "
                                       "(default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: cores)")
    p.add_argument("--fmu", type=Path, help="FMU (default: build/CatheterVessel.fmu, built "
                                             "if stale)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the failed points")
    p.add_argument("--no-report", action="store_true", help="skip the sensitivity report")
    p.set_defaults(func=main)


def main(args) -> int:
    try:
        sw = load(resolve(args.sweep_file))
        summary = run(sw, args.out, scheduler=args.scheduler, workers=args.workers,
                      retry_failed=args.retry_failed, fmu=args.fmu)
    except (SweepError, scenario_mod.ScenarioError, simulate.SimulationError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{summary['ran']} runs in {summary['seconds']:.1f} s ({summary['failed']} failed, "
          f"{summary['skipped']} skipped) -> {summary['table']}")
    if not args.no_report:
        from . import sensitivity
        report = sensitivity.report(sw, summary["table"], args.out)
        print(f"report: {report}")
    return 0
