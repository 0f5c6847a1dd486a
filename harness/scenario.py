"""Scenario files: what to simulate and what to compare it with (docs/scenarios.md).

A scenario is a JSON file (one scenario per file, in models/scenarios/ for the project's):

    {
      "description": "paper: TT, alpha = 5 deg",
      "n_links": 20,
      "parameter_sets": ["catheter_table1", "TT"],
      "start_values": {"vessel.alpha": 0.0872664626, "vessel.x_bend": 0.002},
      "inputs": {"time": [0.0, 0.4], "v_proximal": [0.001, 0.001]},
      "stop_time": 0.4,
      "output_interval": 0.001,
      "outputs": ["tip.x", "tip.y"],
      "tolerances": {"default": {"abs": 1e-9, "rel": 1e-6}, "tip.y": {"abs": 1e-7}},
      "max_outlier_fraction": 0.1,
      "reference": "../reference/paper_TT_a05.csv"
    }

Paths are relative to the scenario file; a parameter set given by bare name ("TT" or
"TT.ssv") is the project's (models/parameters/), so a scenario saved anywhere can use them. `load` checks the file on its own (types,
tables, the reference's columns); `check_variables` checks the names against an FMU's
modelDescription. Both raise ScenarioError with a message naming the file and the entry.
"""
from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import paths

SCENARIO_DIR = paths.SCENARIOS

KEYS = {"description", "n_links", "parameter_sets", "start_values", "inputs", "stop_time",
        "output_interval", "outputs", "tolerances", "max_outlier_fraction", "reference"}
REQUIRED = {"stop_time", "outputs"}


class ScenarioError(ValueError):
    """A scenario file that cannot be run as written."""


@dataclass(frozen=True)
class Scenario:
    name: str                    # the file's stem
    path: Path
    description: str
    n_links: int | None          # the FMU build the scenario needs (None: any)
    start_values: dict           # {FMI name: number}: parameter_sets, then start_values
    inputs: dict | None          # {"time": array, input name: array} or None
    stop_time: float
    output_interval: float
    outputs: list
    tolerances: dict             # {output: {"abs": a, "rel": r}} for every output
    max_outlier_fraction: float
    reference: Path | None


def resolve(arg) -> list[Path]:
    """Scenario files named by a command-line argument: a file, a directory (its *.json)
    or a bare name in models/scenarios/ ('paper_TT_a05'); `models/...` names the shipped
    data also in an install (paths.data_path)."""
    p = paths.data_path(arg)
    if p.is_dir():
        files = sorted(p.glob("*.json"))
        if not files:
            raise ScenarioError(f"{p}: no *.json scenario files in this directory")
        return files
    if p.is_file():
        return [p]
    named = SCENARIO_DIR / f"{arg}.json"
    if named.is_file():
        return [named]
    raise ScenarioError(f"{arg}: no such scenario file, nor a scenario name in "
                        f"{paths.shown(SCENARIO_DIR)}"
                        + did_you_mean(p.stem, [f.stem for f in SCENARIO_DIR.glob("*.json")], 3))


def did_you_mean(name: str, known, n: int = 1) -> str:
    """' (did you mean 'x'?)' naming the closest (up to n) of `known`, or ''."""
    hint = difflib.get_close_matches(name, sorted(known), n=n)
    return f" (did you mean {' or '.join(map(repr, hint))}?)" if hint else ""


def _err(path, msg):
    return ScenarioError(f"{path}: {msg}")


def data_file(path, what: str, rel, folder: Path, suffix: str, error=ScenarioError) -> Path:
    """A file named in the file `path`: relative to that file's folder, or, given by bare
    name ('TT' or 'TT.ssv'), the project's in `folder` (so that a file saved anywhere can
    name the shipped parameter sets and scenarios)."""
    if not isinstance(rel, str) or not rel:
        raise error(f"{path}: {what} must be a file name, got {rel!r}")
    p = (Path(path).parent / rel).resolve()
    if p.is_file():
        return p
    bare = "/" not in rel and "\\" not in rel
    named = folder / (rel if rel.endswith(suffix) else rel + suffix)
    if bare and named.is_file():
        return named
    known = [f.stem for f in folder.glob(f"*{suffix}")] if bare else []
    raise error(f"{path}: {what} {rel!r} not found ({p}"
                + (f", nor {paths.shown(named)}" if bare else "") + ")"
                + did_you_mean(Path(rel).stem, known))


def _number(path, where, x, positive=False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise _err(path, f"{where} must be a finite number, got {x!r}")
    if positive and x <= 0:
        raise _err(path, f"{where} must be > 0, got {x!r}")
    return x


def read_table(path) -> np.ndarray:
    """A CSV table (a header line of column names, quoted or not, then rows of numbers;
    the FMI cross-check format) as a structured array of float64 columns."""
    path = Path(path)
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    if not lines:
        raise _err(path, "empty CSV file")
    names = [c.strip().strip('"') for c in lines[0].split(",")]
    if len(set(names)) != len(names):
        raise _err(path, f"a column name appears twice in the header ({', '.join(names)})")
    rows = []
    for k, ln in enumerate(lines[1:], start=2):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise _err(path, f"line {k} has {len(cells)} values for {len(names)} columns "
                             f"({', '.join(names)})")
        try:
            rows.append(tuple(float(c) for c in cells))
        except ValueError:
            raise _err(path, f"line {k}: not a number in {ln!r}") from None
    return np.array(rows, dtype=[(n, np.float64) for n in names])


def write_table(path, table: np.ndarray, columns=None, digits: int | None = None) -> None:
    """Write a structured array (time first) as a cross-check CSV: quoted names, numbers
    with `digits` significant digits (None: the shortest exact form)."""
    names = list(columns or table.dtype.names)
    fmt = repr if digits is None else (lambda v: f"{v:.{digits}g}")
    with open(path, "w") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in table[names]:
            f.write(",".join(fmt(float(v)) for v in row) + "\n")


def check_time(path, where, t) -> None:
    """Time columns must be non-decreasing (repeated times mark a step in an input)."""
    d = np.diff(t)
    if np.any(d < 0):
        k = int(np.argmax(d < 0))
        raise _err(path, f"{where}: time is not monotonic: t = {t[k]:g} is followed by "
                         f"t = {t[k + 1]:g} (row {k + 2})")


def _inputs(path, raw, stop_time) -> dict:
    if isinstance(raw, str):
        arr = read_table((path.parent / raw).resolve())
        table = {n: arr[n] for n in arr.dtype.names}
        where = f"inputs ({raw})"
    elif isinstance(raw, dict):
        where = "inputs"
        table = {}
        for name, col in raw.items():
            if not isinstance(col, list) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in col):
                raise _err(path, f"inputs.{name} must be a list of numbers")
            table[name] = np.asarray(col, dtype=float)
    else:
        raise _err(path, "inputs must be a table {\"time\": [...], name: [...]} or the "
                         "path of a CSV file")
    if "time" not in table:
        raise _err(path, f"{where}: missing column 'time' (columns: {', '.join(table)})")
    if len(table) < 2:
        raise _err(path, f"{where}: no input column besides 'time'")
    n = len(table["time"])
    if n == 0:
        raise _err(path, f"{where}: the table has no rows")
    for name, col in table.items():
        if len(col) != n:
            raise _err(path, f"{where}: column {name!r} has {len(col)} values, 'time' has {n}")
        if not np.all(np.isfinite(col)):
            raise _err(path, f"{where}: column {name!r} has a value that is not finite")
    t = table["time"]
    check_time(path, where, t)
    if t[0] > 0 or t[-1] < stop_time:
        raise _err(path, f"{where}: time must cover 0 .. stop_time = {stop_time} "
                         f"(the table has {t[0]} .. {t[-1]})")
    return {"time": t, **{k: v for k, v in table.items() if k != "time"}}


def _tolerances(path, raw, outputs) -> dict:
    if not isinstance(raw, dict):
        raise _err(path, "tolerances must be an object {name or \"default\": {\"abs\": a, "
                         "\"rel\": r}}")
    for name in raw:
        if name != "default" and name not in outputs:
            raise _err(path, f"tolerances.{name}: not one of the outputs")
    out = {}
    for name in outputs:
        tol = raw.get(name, raw.get("default"))
        if tol is None:
            raise _err(path, f"no tolerance for output {name!r} (give tolerances.{name} or "
                             "tolerances.default)")
        if not isinstance(tol, dict) or not set(tol) <= {"abs", "rel"} or not tol:
            raise _err(path, f"tolerance of {name!r} must be {{\"abs\": a, \"rel\": r}}, "
                             f"got {tol!r}")
        out[name] = {k: _number(path, f"tolerances.{name}.{k}", tol.get(k, 0.0))
                     for k in ("abs", "rel")}
        if min(out[name].values()) < 0:
            raise _err(path, f"tolerance of {name!r} must be >= 0")
    return out


def read_object(path: Path, keys, required, error=ScenarioError) -> dict:
    """The JSON object in file `path`, its entries checked against `keys` and `required`;
    problems raise `error` naming the file."""
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise error(f"{path}: not valid JSON: {e}") from None
    if not isinstance(raw, dict):
        raise error(f"{path}: must be a JSON object")
    unknown = set(raw) - set(keys)
    if unknown:
        raise error(f"{path}: unknown entries {sorted(unknown)} (known: {sorted(keys)})")
    missing = set(required) - set(raw)
    if missing:
        raise error(f"{path}: missing entries {sorted(missing)}")
    return raw


def load(path) -> Scenario:
    """Read and check a scenario file (everything but the variable names: check_variables)."""
    from catheter_physics import read_ssv

    path = Path(path)
    raw = read_object(path, KEYS, REQUIRED, ScenarioError)

    stop = _number(path, "stop_time", raw["stop_time"], positive=True)
    interval = _number(path, "output_interval", raw.get("output_interval", 1e-3), positive=True)
    if interval > stop:
        raise _err(path, f"output_interval = {interval} exceeds stop_time = {stop}")
    n_links = raw.get("n_links")
    if n_links is not None and (not isinstance(n_links, int) or n_links < 1):
        raise _err(path, f"n_links must be an integer >= 1, got {n_links!r}")

    values = {}
    for rel in raw.get("parameter_sets", []):
        values.update(read_ssv(data_file(path, "parameter set", rel, paths.PARAMETERS, ".ssv")))
    start = raw.get("start_values", {})
    if not isinstance(start, dict):
        raise _err(path, "start_values must be an object {FMI name: value}")
    for name, v in start.items():
        values[name] = _number(path, f"start_values.{name}", v)

    inputs = _inputs(path, raw["inputs"], stop) if "inputs" in raw else None
    if inputs:
        both = sorted(set(inputs) & set(start))
        if both:
            raise _err(path, f"{both} given both as start value and as input signal")

    outputs = raw["outputs"]
    if (not isinstance(outputs, list) or not outputs
            or not all(isinstance(o, str) for o in outputs)):
        raise _err(path, "outputs must be a non-empty list of variable names")
    if len(set(outputs)) != len(outputs):
        raise _err(path, "outputs lists a variable twice")
    tolerances = {}
    if "reference" in raw or "tolerances" in raw:
        tolerances = _tolerances(path, raw.get("tolerances", {}), outputs)
    frac = _number(path, "max_outlier_fraction", raw.get("max_outlier_fraction", 0.1))
    if not 0 <= frac <= 1:
        raise _err(path, f"max_outlier_fraction must be in [0, 1], got {frac}")

    ref = None
    if "reference" in raw:
        ref = (path.parent / raw["reference"]).resolve()
    return Scenario(name=path.stem, path=path.resolve(), description=raw.get("description", ""),
                    n_links=n_links, start_values=values, inputs=inputs, stop_time=stop,
                    output_interval=interval, outputs=outputs, tolerances=tolerances,
                    max_outlier_fraction=frac, reference=ref)


def read_reference(scn: Scenario) -> np.ndarray:
    """The scenario's reference result as a structured array (time + its outputs)."""
    if not scn.reference.is_file():
        raise _err(scn.path, f"reference {scn.reference} not found (create it with "
                             f"`python -m harness run --update-reference {scn.path}`)")
    table = read_table(scn.reference)
    names = ["time", *scn.outputs]
    for name in names:
        if name not in table.dtype.names:
            raise _err(scn.path, f"reference {scn.reference.name} has no column {name!r} "
                                 f"(columns: {', '.join(table.dtype.names)})")
    check_time(scn.reference, "reference", table["time"])
    return table[names]


def unknown_variable(path, where, name, known):
    return _err(path, f"{where}: unknown variable {name!r}" + did_you_mean(name, known))


def check_variables(scn: Scenario, model_description) -> None:
    """Check the scenario's variable names and the build against an FMU (fmpy
    ModelDescription): start values must be parameters or inputs, input signals inputs,
    outputs any variable."""
    md_vars = {v.name: v for v in model_description.modelVariables}
    known = list(md_vars)
    for name in scn.start_values:
        v = md_vars.get(name)
        if v is None:
            raise unknown_variable(scn.path, "start value", name, known)
        if v.causality not in ("parameter", "input"):
            raise _err(scn.path, f"start value {name!r}: {v.causality} variables cannot be "
                                 "set (only parameters and inputs)")
    for name in (scn.inputs or {}):
        if name == "time":
            continue
        v = md_vars.get(name)
        if v is None:
            raise unknown_variable(scn.path, "input signal", name, known)
        if v.causality != "input":
            raise _err(scn.path, f"input signal {name!r} is a {v.causality}, not an input")
    for name in scn.outputs:
        if name not in md_vars:
            raise unknown_variable(scn.path, "output", name, known)
    if scn.n_links is not None:
        built = int(md_vars["catheter.n_links"].start)
        if built != scn.n_links:
            raise _err(scn.path, f"needs an FMU with {scn.n_links} links, this one has "
                                 f"{built} (python build_fmu.py --links {scn.n_links})")
