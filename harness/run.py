"""`python -m harness run SCENARIO...`: simulate scenarios through the FMU with fmpy,
compare with their references, print a pass/fail table, write the result CSVs.

Exit code: 0 if every scenario passed (or had no reference / had it updated), 1 if one
failed or could not be simulated, 2 if a scenario file is bad.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from . import compare, scenario, simulate

DEFAULT_OUT = simulate.ROOT / "build" / "results"


def register(subparsers):
    p = subparsers.add_parser("run", help="simulate scenarios with fmpy and compare them "
                                          "with their reference results",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                   help="scenario file (docs/scenarios.md), directory of them, or a name "
                        "in models/scenarios/ (e.g. paper_TT_a05)")
    p.add_argument("--fmu", help="FMU to run (default: build/CatheterVessel.fmu, built if "
                                 "missing or older than its sources)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help="directory for the result CSVs and summary.json (build/results)")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes (default: one per core)")
    p.add_argument("--update-reference", action="store_true",
                   help="write each result as the scenario's reference instead of comparing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def load_all(args_scenarios, model_description, update=False):
    """Scenarios named on the command line, checked against the FMU, and their
    references (None where there is none or it is to be replaced)."""
    scns = [scenario.load(f) for a in args_scenarios for f in scenario.resolve(a)]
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
    return scns, refs


def main(args) -> int:
    from fmpy import read_model_description

    fmu = simulate.fmu_path(args.fmu)
    md = read_model_description(str(fmu))
    try:
        scns, refs = load_all(args.scenarios, md, args.update_reference)
    except scenario.ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [simulate.job(s, out / f"{s.name}.csv") for s in scns]
    reports = simulate.simulate(fmu, jobs, args.jobs, not args.no_progress, desc="run")

    summaries = []
    for s in scns:
        rep = reports[s.name]
        summ = {"scenario": s.name, "file": str(s.path), "seconds": rep.get("seconds")}
        if not rep["ok"]:
            summ.update(status="ERROR", note="simulation failed (below)", error=rep["error"])
        else:
            summ["result"] = rep["csv"]
            result = simulate.read_result(rep["csv"])
            if args.update_reference:
                s.reference.parent.mkdir(parents=True, exist_ok=True)
                scenario.write_table(s.reference, result, ["time", *s.outputs], digits=12)
                summ.update(status="UPDATED", note=f"wrote {s.reference}")
            elif refs[s.name] is None:
                summ.update(status="NO REF", note="no reference: not compared")
            else:
                rows = compare.compare(result, refs[s.name], s)
                summ.update(rows=rows, status="PASS" if all(r["passed"] for r in rows)
                            else "FAIL")
        summaries.append(summ)

    units = {v.name: v.unit or "" for v in md.modelVariables}
    print(compare.format_table(summaries, units))
    for summ in summaries:
        if summ["status"] == "ERROR":
            print(f"\n{summ['scenario']}: {summ['error']}")
    count = {k: sum(x["status"] == k for x in summaries)
             for k in ("PASS", "FAIL", "ERROR", "NO REF", "UPDATED")}
    print(f"\n{count['PASS']}/{len(summaries)} scenarios passed, {count['FAIL']} failed, "
          f"{count['ERROR']} could not be simulated"
          + (f", {count['NO REF']} had no reference" if count["NO REF"] else "")
          + (f", {count['UPDATED']} references written" if count["UPDATED"] else "")
          + f"; results in {out}")
    (out / "summary.json").write_text(json.dumps({"fmu": str(fmu), "scenarios": summaries},
                                                 indent=1, default=float))
    return 1 if count["FAIL"] or count["ERROR"] else 0
