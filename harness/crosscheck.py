"""The `crosscheck` command (harness/cli.py): the FMU as an FMI Cross-Check submission
(rules 4.1, github.com/modelica/fmi-cross-check), checked with fmpy's validator.

Writes, from one scenario with a reference (default paper_EE_a05):

    DIR/fmus/2.0/cs/{platform}/pythonfmu/{version}/CatheterVessel/
        CatheterVessel.fmu, CatheterVessel_ref.csv, CatheterVessel_in.csv,
        CatheterVessel_ref.opt, ReadMe.txt
    DIR/results/2.0/cs/{platform}/FMPy/{version}/pythonfmu/{version}/CatheterVessel/
        CatheterVessel_out.csv, passed | failed

A cross-check importer sets nothing but the inputs of _in.csv, so the scenario's
parameters must be the FMU's defaults; its input start values become constant columns
of _in.csv (which lists every input). _ref.csv is the scenario's reference (the
project's result). The importer side is fmpy: it simulates the FMU from _in.csv and
_ref.opt alone, and the result must pass fmpy.cross_check.validate_result and the
scenario's tolerances. Finally fmpy.cross_check.validate_vendor_repo.validate_repo checks
the whole layout (file sizes, modelDescription, CSV names and times, options).
"""
from __future__ import annotations

import dataclasses
import importlib.metadata
import shutil
from pathlib import Path

import numpy as np

from . import compare, scenario, simulate

MODEL = "CatheterVessel"
MAX_REF_VARIABLES = 10  # the rules recommend at most 10 variables in _ref.csv


def input_table(scn, model_description) -> np.ndarray:
    """The scenario's inputs as the _in.csv table: every input of the FMU, its signal
    from the scenario's table, else its start value (scenario or FMU default) held."""
    md_vars = {v.name: v for v in model_description.modelVariables}
    bad = [f"{k} = {v!r} (default {md_vars[k].start})" for k, v in scn.start_values.items()
           if md_vars[k].causality == "parameter"
           and not np.isclose(float(v), float(md_vars[k].start), rtol=1e-12, atol=0)]
    if bad:
        raise scenario.ScenarioError(
            f"{scn.path}: a cross-check importer sets inputs only; these parameters differ "
            f"from the FMU's defaults: {', '.join(bad)}")
    inputs = [v.name for v in model_description.modelVariables if v.causality == "input"]
    time = scn.inputs["time"] if scn.inputs else np.array([0.0, scn.stop_time])
    table = np.zeros(len(time), dtype=[(n, np.float64) for n in ["time", *inputs]])
    table["time"] = time
    for name in inputs:
        if scn.inputs and name in scn.inputs:
            table[name] = scn.inputs[name]
        else:
            table[name] = float(scn.start_values.get(name, md_vars[name].start))
    return table


def readme(scn, fmu_version, inputs) -> str:
    return f"""{MODEL} (FMI 2.0 co-simulation, built with pythonfmu {fmu_version})

Catheter-vessel contact and friction: a planar chain of rigid links in a bent vessel,
Hertz-type wall (f_n = K_v delta^1.5), Ikuta/Coulomb friction (project CatheterVessel).

Reference: {MODEL}_ref.csv is the project's reference result of scenario {scn.name}
({scn.description}), simulated with fmpy at a fixed communication step of
{scn.output_interval:g} s. Parameters are the FMU's defaults; the inputs
({', '.join(inputs)}) are given in {MODEL}_in.csv and are held constant over each
communication step (FMI 2 without input derivatives).

Requirements of the importing side: pythonfmu FMUs run on the host's Python 3, which
needs numpy and scipy (resources/requirements.txt). Hosts that are not Python processes
need libpython preloaded (e.g. LD_PRELOAD on Linux).
"""


def export(out, scenario_arg="paper_EE_a05", fmu=None) -> list[str]:
    """Write the cross-check layout under `out` for the scenario `scenario_arg` (a file or
    a name) on `fmu` (default: the built one), run the importer's side and validate;
    prints the comparison and returns the problems found ([] if it passed). A scenario
    that cannot be exported raises ScenarioError."""
    from fmpy import __version__ as fmpy_version, platform, read_model_description
    try:
        from fmpy.cross_check import validate_result
        from fmpy.cross_check.validate_vendor_repo import validate_repo
    except ImportError:  # an fmpy without its cross-check tools: write, compare, no validation
        validate_result = validate_repo = None

    fmu = simulate.fmu_path(fmu)
    md = read_model_description(str(fmu))
    try:
        (path,) = scenario.resolve(scenario_arg)
        scn = scenario.load(path)
        scenario.check_variables(scn, md)
        if scn.reference is None:
            raise scenario.ScenarioError(f"{path}: the cross-check needs a scenario with a "
                                         "reference")
        if len(scn.outputs) > MAX_REF_VARIABLES:
            raise scenario.ScenarioError(f"{path}: {len(scn.outputs)} outputs; the rules "
                                         f"recommend at most {MAX_REF_VARIABLES}")
        reference = scenario.read_reference(scn)
        inputs = input_table(scn, md)
    except ValueError as e:  # ScenarioError is one
        raise scenario.ScenarioError(str(e)) from None

    pfmu = importlib.metadata.version("pythonfmu")
    exp = Path(out) / "fmus" / "2.0" / "cs" / platform / "pythonfmu" / pfmu / MODEL
    res = (Path(out) / "results" / "2.0" / "cs" / platform / "FMPy" / fmpy_version
           / "pythonfmu" / pfmu / MODEL)
    for d in (exp, res):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    shutil.copyfile(fmu, exp / f"{MODEL}.fmu")
    scenario.write_table(exp / f"{MODEL}_ref.csv", reference, digits=12)
    scenario.write_table(exp / f"{MODEL}_in.csv", inputs)
    (exp / f"{MODEL}_ref.opt").write_text(
        f"StartTime, 0.0\nStopTime, {scn.stop_time!r}\nStepSize, {scn.output_interval!r}\n"
        f"RelTol, 0.0001\nOutputIntervalLength, {scn.output_interval!r}\n")
    (exp / "ReadMe.txt").write_text(
        readme(scn, pfmu, inputs.dtype.names[1:]))

    # the importer's run: nothing but _in.csv and _ref.opt
    xc_in = {n: inputs[n] for n in inputs.dtype.names}
    imported = dataclasses.replace(scn, start_values={}, inputs=xc_in)
    out_csv = res / f"{MODEL}_out.csv"
    rep = simulate.simulate(exp / f"{MODEL}.fmu", [simulate.job(imported, out_csv)],
                            progress=False)[scn.name]
    problems = []
    if not rep["ok"]:
        problems.append(f"fmpy could not simulate the FMU: {rep['error']}")
        rows = []
    else:
        result = simulate.read_result(out_csv)
        problem = validate_result and validate_result(result, reference, 0.0, scn.stop_time)
        if problem:
            problems.append(f"fmpy.cross_check.validate_result: {problem}")
        rows = compare.compare(result, reference, scn)
        problems += [f"{r['variable']}: |dev| {r['dev']:.3g} > allowed {r['allowed']:.3g} "
                     f"at t = {r['t_worst']:.3f} s" for r in rows if not r["passed"]]
    (res / ("failed" if problems else "passed")).write_text("")
    if validate_repo is None:
        print("fmpy.cross_check is not available: the layout is written but not validated")
        repo_problems = []
    else:
        n_fmus, n_results, repo_problems = validate_repo(str(Path(out)))
    problems += repo_problems

    units = {v.name: v.unit or "" for v in md.modelVariables}
    if rows:
        print(compare.format_table([{"scenario": f"{MODEL} (from _in.csv)",
                                     "status": "PASS" if not problems else "FAIL",
                                     "rows": rows}], units))
    if validate_repo is not None:
        print(f"\nfmpy validate_repo: {n_fmus} FMU(s), {n_results} result(s), "
              f"{len(repo_problems)} problem(s)")
    for p in problems:
        print(f"problem: {p}")
    print(f"{'passed' if not problems else 'FAILED'}: {exp}\n  and {res}")
    return problems
