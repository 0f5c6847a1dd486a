"""Parameter sweeps on dask.distributed (the `sweep` command, harness/cli.py).

A sweep file (JSON, the project's in models/sweeps/; docs/sweep/README_section.md) names a
base scenario (a scenario file, harness/scenario.py), the axes (FMU variables, docs/model.md §7,
or `parameter_set`: which .ssv to apply) and the design: a full factorial of value lists
and ranges, a Latin hypercube or Monte Carlo samples of distributions:

    {
      "description": "Fig. 14 as a sweep",
      "scenario": "paper_TT_a05",                  # a name, or a path relative to this file
      "design": "factorial",                       # or "lhs" / "monte_carlo"
      "samples": 100, "seed": 1,                   # lhs / monte_carlo
      "axes": {
        "parameter_set": {"values": ["TT", "EE"]},   # names, or .ssv paths
        "vessel.alpha": {"values": [5, 15, 25], "unit": "deg"},
        "vessel.K_v": {"range": [0.5, 32, 7], "scale": "log", "unit": "N/mm1.5"},
        "vessel.mu_s0": {"distribution": "uniform", "low": 0.06, "high": 0.16}
      },
      "baseline": {"parameter_set": "TT"},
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
it between runs.

Modules by job, imports one way: spec (the file) <- design (the points) <- worker (a
run) <- table (results.csv) <- driver (dask). The names below are the package's API.
"""
from .spec import (PSET, STATUS_FAILED, STATUS_OK, Axis, Sweep, SweepError, check_variables,
                   load, resolve)
from .design import design, job, points, start_values
from .worker import run_point
from .table import columns, read_results
from .driver import client_for, close, run

__all__ = ["PSET", "STATUS_FAILED", "STATUS_OK", "Axis", "Sweep", "SweepError", "check_variables",
           "load", "resolve", "design", "job", "points", "start_values", "run_point", "columns",
           "read_results", "client_for", "close", "run"]
