"""A sweep's points: the design (factorial, Latin hypercube, Monte Carlo), each point's
start values and its worker job with an id that hashes everything the run depends on."""
from __future__ import annotations

import hashlib
import itertools
import json

import numpy as np

from .. import simulate
from .spec import PSET, Axis, Sweep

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
