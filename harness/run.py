"""Simulate scenarios through the FMU with fmpy and compare them with their regression
goldens (the `run` command, harness/cli.py).

A scenario's status: PASS / FAIL (compared with its reference), NO REF (it has none:
run, not compared), UPDATED (--update-reference wrote it), ERROR (could not be simulated).
"""
from __future__ import annotations

import json
from pathlib import Path

from . import compare, scenario, simulate

STATUSES = ("PASS", "FAIL", "ERROR", "NO REF", "UPDATED")


def load_files(args_scenarios) -> list:
    """The scenarios named on the command line (files, folders, names), each checked on
    its own (scenario.load)."""
    return [scenario.load(f) for a in args_scenarios for f in scenario.resolve(a)]


def check_all(scns: list, model_description, update=False) -> dict:
    """Check loaded scenarios against the FMU; returns their references {name: table}
    (None where there is none or it is to be replaced)."""
    names = [s.name for s in scns]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise scenario.ScenarioError(f"scenario names must be unique, got {dup} twice")
    if update:
        paths = [s.reference for s in scns]
        same = sorted({str(p) for p in paths if p is not None and paths.count(p) > 1})
        if same:
            raise scenario.ScenarioError(f"--update-reference: several scenarios have the "
                                         f"reference {same}")
    refs = {}
    for s in scns:
        scenario.check_variables(s, model_description)
        if update and s.reference is None:
            raise scenario.ScenarioError(f"{s.path}: --update-reference needs a "
                                         "\"reference\" entry")
        refs[s.name] = None if update or s.reference is None else scenario.read_reference(s)
    return refs


def run(scenario_args, fmu=None, out="build/results", jobs=None, progress=True,
        update_reference=False) -> dict:
    """Run the scenarios named by `scenario_args` (files, folders, names) on `fmu`
    (default: the built one), write their result CSVs and out/summary.json; returns
    {"fmu", "units", "scenarios": [summary per scenario]}. Bad scenarios raise
    ScenarioError before anything runs."""
    from fmpy import read_model_description

    scns = load_files(scenario_args)  # bad files fail before the FMU is built
    fmu = simulate.fmu_path(fmu)
    md = read_model_description(str(fmu))
    refs = check_all(scns, md, update_reference)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs_ = [simulate.job(s, out / f"{s.name}.csv") for s in scns]
    reports = simulate.simulate(fmu, jobs_, jobs, progress, desc="run")

    summaries = []
    for s in scns:
        rep = reports[s.name]
        summ = {"scenario": s.name, "file": str(s.path), "seconds": rep.get("seconds")}
        if not rep["ok"]:
            summ.update(status="ERROR", note="simulation failed (below)", error=rep["error"])
        else:
            summ["result"] = rep["csv"]
            result = simulate.read_result(rep["csv"])
            if update_reference:
                s.reference.parent.mkdir(parents=True, exist_ok=True)
                scenario.write_table(s.reference, result, ["time", *s.outputs], digits=12)
                summ.update(status="UPDATED", note=f"wrote {s.reference}")
            elif refs[s.name] is None:
                summ.update(status="NO REF", note="no reference: run, not compared")
            else:
                rows = compare.compare(result, refs[s.name], s)
                summ.update(rows=rows, status="PASS" if all(r["passed"] for r in rows)
                            else "FAIL")
        summaries.append(summ)
    (out / "summary.json").write_text(json.dumps({"fmu": str(fmu), "scenarios": summaries},
                                                 indent=1, default=float))
    return {"fmu": fmu, "units": {v.name: v.unit or "" for v in md.modelVariables},
            "scenarios": summaries}


def count_line(summaries: list[dict]) -> str:
    """'2 of 3 compared scenarios passed, 1 failed; 1 had no reference (not compared)':
    only the scenarios that were compared count as passed or failed."""
    n = {k: sum(x["status"] == k for x in summaries) for k in STATUSES}
    compared = n["PASS"] + n["FAIL"]
    parts = [f"{n['PASS']} of {compared} compared scenario{'s' * (compared != 1)} passed, "
             f"{n['FAIL']} failed" if compared else "no scenario compared"]
    if n["ERROR"]:
        parts.append(f"{n['ERROR']} could not be simulated")
    if n["NO REF"]:
        parts.append(f"{n['NO REF']} had no reference (run, not compared)")
    if n["UPDATED"]:
        parts.append(f"{n['UPDATED']} reference{'s' * (n['UPDATED'] != 1)} written")
    return "; ".join(parts)
