"""Sweep files: read and check (docs/sweep/README_section.md; format in harness/sweep)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import paths
from .. import scenario as scenario_mod

SWEEP_DIR = paths.SWEEPS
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
    raise SweepError(f"{arg}: no such sweep file, nor a sweep name in {paths.shown(SWEEP_DIR)}"
                     + scenario_mod.did_you_mean(p.stem, [f.stem for f in SWEEP_DIR.glob("*.json")], 3))


def _num(path, where, x):
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise _err(path, f"{where} must be a finite number, got {x!r}")
    return float(x)


def _ssv(path, where, rel):
    if not isinstance(rel, str):
        raise _err(path, f"{where}: a parameter set is the path of an .ssv file, got {rel!r}")
    return str(scenario_mod.data_file(path, f"{where}: parameter set", rel, paths.PARAMETERS,
                                      ".ssv", SweepError))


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
    scn = scenario_mod.load(scenario_mod.data_file(path, "scenario", raw["scenario"],
                                                   paths.SCENARIOS, ".json", SweepError))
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
            raise scenario_mod.unknown_variable(sw.path, where, name, known)
        if v.causality not in ("parameter", "input"):
            raise _err(sw.path, f"{where}: {name!r} is a {v.causality}; only parameters and "
                                "inputs can be swept")
        if sw.scenario.inputs and name in sw.scenario.inputs:
            raise _err(sw.path, f"{where}: {name!r} is an input signal of the scenario")
    for name in sw.outputs:
        if name not in md_vars:
            raise scenario_mod.unknown_variable(sw.path, "outputs", name, known)
    if sw.baseline and ("tip.x" not in sw.outputs or "tip.y" not in sw.outputs):
        raise _err(sw.path, "a baseline needs outputs tip.x and tip.y (tip_dev)")
