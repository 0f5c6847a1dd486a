"""The fmpy validation harness (harness/: scenario, simulate, compare, run, paper,
crosscheck). FMUs run only in the harness's worker processes (subprocesses); this
process reads modelDescriptions at most."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_util import ROOT
from harness import cli, compare, paper, run, scenario

SCENARIOS = ROOT / "models" / "scenarios"


def harness(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "harness", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def scenario_file(tmp_path, name="scn", base="paper_TT_a05", **changes):
    """A copy of a shipped scenario in tmp_path, its paths made absolute, with `changes`
    (None deletes an entry)."""
    raw = json.loads((SCENARIOS / f"{base}.json").read_text())
    raw["parameter_sets"] = [str((SCENARIOS / p).resolve()) for p in raw["parameter_sets"]]
    raw["reference"] = str((SCENARIOS / raw["reference"]).resolve())
    for k, v in changes.items():
        if v is None:
            raw.pop(k, None)
        else:
            raw[k] = v
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(raw))
    return path


@pytest.fixture(scope="module")
def md(fmu):
    from fmpy import read_model_description
    return read_model_description(str(fmu))


# ---- scenario files: clear messages ------------------------------------------------------
def test_shipped_scenarios_load_and_match_the_fmu(md):
    files = sorted(SCENARIOS.glob("*.json"))
    assert len(files) >= 24
    for f in files:
        scn = scenario.load(f)
        scenario.check_variables(scn, md)
        assert scn.reference is not None and scn.reference.is_file(), f
        ref = scenario.read_reference(scn)
        assert ref["time"][-1] == pytest.approx(scn.stop_time)


def test_unknown_variable_names_the_entry_and_suggests(tmp_path, md):
    start = {**json.loads((SCENARIOS / "paper_TT_a05.json").read_text())["start_values"],
             "vessel.Kv": 1.0}
    scn = scenario.load(scenario_file(tmp_path, start_values=start))
    with pytest.raises(scenario.ScenarioError, match=r"start value: unknown variable "
                                                     r"'vessel.Kv' \(did you mean 'vessel.K_v'"):
        scenario.check_variables(scn, md)
    scn = scenario.load(scenario_file(tmp_path, outputs=["tip.x", "tip.z"], tolerances={
        "default": {"abs": 1e-7}}))
    with pytest.raises(scenario.ScenarioError, match=r"output: unknown variable 'tip.z'"):
        scenario.check_variables(scn, md)
    scn = scenario.load(scenario_file(tmp_path, inputs={"time": [0, 0.4],
                                                        "catheter.K_c": [9e-3, 9e-3]}))
    with pytest.raises(scenario.ScenarioError, match=r"input signal 'catheter.K_c' is a "
                                                     r"parameter, not an input"):
        scenario.check_variables(scn, md)


@pytest.mark.parametrize("inputs, message", [
    ({"t": [0, 0.4], "v_proximal": [1e-3, 1e-3]}, r"inputs: missing column 'time'"),
    ({"time": [0, 0.2, 0.4], "v_proximal": [1e-3, 1e-3]},
     r"column 'v_proximal' has 2 values, 'time' has 3"),
    ({"time": [0, 0.3, 0.2, 0.4], "v_proximal": [1e-3] * 4},
     r"time is not monotonic: t = 0.3 is followed by t = 0.2 \(row 3\)"),
    ({"time": [0, 0.3], "v_proximal": [1e-3] * 2}, r"time must cover 0 .. stop_time = 0.4"),
    ({"time": [0, 0.4]}, r"no input column besides 'time'"),
])
def test_bad_input_tables(tmp_path, inputs, message):
    with pytest.raises(scenario.ScenarioError, match=message):
        scenario.load(scenario_file(tmp_path, inputs=inputs))


def test_bad_input_csv_and_reference(tmp_path):
    (tmp_path / "in.csv").write_text('"time","v_proximal"\n0,1e-3\n0.4\n')
    with pytest.raises(scenario.ScenarioError, match=r"in.csv: line 3 has 1 values for 2 "
                                                     r"columns"):
        scenario.load(scenario_file(tmp_path, inputs="in.csv"))
    (tmp_path / "ref.csv").write_text('"time","tip.x"\n0,0.002\n0.4,0.0024\n')
    scn = scenario.load(scenario_file(tmp_path, reference=str(tmp_path / "ref.csv")))
    with pytest.raises(scenario.ScenarioError, match=r"reference ref.csv has no column "
                                                     r"'tip.y' \(columns: time, tip.x\)"):
        scenario.read_reference(scn)
    cols = ["time", *scn.outputs]
    (tmp_path / "ref.csv").write_text(",".join(f'"{c}"' for c in cols) + "\n"
                                      + "0.2" + ",0" * len(scn.outputs) + "\n"
                                      + "0.1" + ",0" * len(scn.outputs) + "\n")
    with pytest.raises(scenario.ScenarioError, match=r"ref.csv: reference: time is not "
                                                     r"monotonic"):
        scenario.read_reference(scn)


@pytest.mark.parametrize("changes, message", [
    ({"stop_time": None}, r"missing entries \['stop_time'\]"),
    ({"stop_tme": 0.4}, r"unknown entries \['stop_tme'\]"),
    ({"output_interval": 0.0}, r"output_interval must be > 0"),
    ({"tolerances": {"tip.x": {"abs": 1e-7}}}, r"no tolerance for output 'tip.y'"),
    ({"parameter_sets": ["nowhere.ssv"]}, r"parameter set 'nowhere.ssv' not found"),
    ({"start_values": {"v_proximal": 1e-3}}, r"given both as start value and as input"),
])
def test_bad_entries(tmp_path, changes, message):
    with pytest.raises(scenario.ScenarioError, match=message):
        scenario.load(scenario_file(tmp_path, **changes))


def test_cli_reports_a_bad_scenario_without_simulating(tmp_path, fmu):
    bad = scenario_file(tmp_path, inputs={"time": [0, 0.3, 0.2, 0.4],
                                          "v_proximal": [1e-3] * 4})
    p = harness("run", bad, "--fmu", fmu, "--out", tmp_path / "res", "--no-progress")
    assert p.returncode == 2, p.stdout + p.stderr
    assert "time is not monotonic" in p.stderr and "scn.json" in p.stderr


# ---- compare ----------------------------------------------------------------------------
def test_compare_tolerance_and_outlier_fraction(tmp_path):
    scn = scenario.load(scenario_file(tmp_path, outputs=["tip.x"],
                                      tolerances={"tip.x": {"abs": 1e-7, "rel": 0.0}}))
    t = np.linspace(0, 0.4, 401)
    ref = np.zeros(401, dtype=[("time", float), ("tip.x", float)])
    ref["time"], ref["tip.x"] = t, 2e-3 + 1e-3 * t
    res = ref.copy()
    res["tip.x"] += 0.9e-7
    (row,) = compare.compare(res, ref, scn)
    assert row["passed"] and row["outliers"] == 0
    res["tip.x"][200] += 0.2e-7
    (row,) = compare.compare(res, ref, scn)
    assert not row["passed"] and row["t_worst"] == pytest.approx(0.2)
    assert row["dev"] == pytest.approx(1.1e-7)
    res = ref.copy()
    res["tip.x"][100:] += 1e-3  # far outside fmpy's band for 3/4 of the samples
    (row,) = compare.compare(res, ref, scn)
    assert row["outliers"] > 0.7 and not row["passed"]


# ---- runs through the FMU -------------------------------------------------------------
def test_run_passes_the_golden_and_catches_kv_off_by_10_percent_and_by_1e4(tmp_path, fmu):
    start = json.loads((SCENARIOS / "paper_TT_a05.json").read_text())["start_values"]
    from catheter_physics import read_ssv
    kv = read_ssv(ROOT / "models" / "parameters" / "TT.ssv")["vessel.K_v"]
    bad = scenario_file(tmp_path, "kv_off", start_values={**start, "vessel.K_v": 1.1 * kv})
    # 1e-4 relative moves tip.y by 4e-10 m: the old tolerances (1e-7 m) let that pass
    tiny = scenario_file(tmp_path, "kv_tiny", start_values={**start,
                                                            "vessel.K_v": (1 + 1e-4) * kv})
    refused = scenario_file(tmp_path, "refused", start_values={**start, "vessel.R_v": 4e-4})
    out = tmp_path / "res"
    p = harness("run", "paper_TT_a05", bad, tiny, refused, "--fmu", fmu, "--out", out,
                "--no-progress")
    assert p.returncode == 1, p.stdout + p.stderr
    summary = {s["scenario"]: s for s in json.loads((out / "summary.json").read_text())
               ["scenarios"]}
    assert summary["paper_TT_a05"]["status"] == "PASS", p.stdout
    assert summary["kv_off"]["status"] == "FAIL", p.stdout
    assert summary["kv_tiny"]["status"] == "FAIL", p.stdout
    failing = {r["variable"] for r in summary["kv_off"]["rows"] if not r["passed"]}
    assert {"tip.y", "proximal.F_x", "contact.F_n"} <= failing
    assert "FAIL" in p.stdout
    assert "1 of 3 compared scenarios passed, 2 failed; 1 could not be simulated" in p.stdout
    # a parameter the FMU refuses: reported with the FMU's message, not compared
    assert summary["refused"]["status"] == "ERROR"
    # refused at exitInitializationMode (or, by an FMU that accepts it there, at a step)
    assert ("exitInitializationMode" in summary["refused"]["error"]
            or "before stop_time" in summary["refused"]["error"])
    assert "vessel.R_v = 0.0004" in summary["refused"]["error"]
    res = scenario.read_table(out / "kv_off.csv")
    assert res["time"][-1] == pytest.approx(0.4) and len(res) == 401


def test_regression_goldens_reproduce(tmp_path, fmu):
    """Every shipped scenario against its golden (models/reference/README.md): a
    regression check of the whole FMU, not a validation."""
    p = harness("run", SCENARIOS, "--fmu", fmu, "--out", tmp_path / "res", "--no-progress")
    assert p.returncode == 0, p.stdout + p.stderr
    n = len(list(SCENARIOS.glob("*.json")))
    assert f"{n} of {n} compared scenarios passed, 0 failed" in p.stdout


def test_variant_values_clearance_sets_x_bend_by_the_spec_formula(md):
    scn = scenario.load(SCENARIOS / "paper_TT_a12.json")
    v = paper.variant_values("clearance", scn, paper.defaults(md))
    a = math.radians(12)
    assert v["vessel.R_v"] == 6e-4
    assert v["vessel.x_bend"] == pytest.approx(20 * 1e-4 - 1e-4 / math.sin(a), rel=1e-12)
    assert paper.variant_values("density", scn, {})["catheter.density"] == 6.5e6
    assert paper.variant_values("coulomb", scn, {})["friction.law"] == 2


def test_paper_report_on_two_alphas(tmp_path, fmu):
    out = tmp_path / "paper"
    p = harness("paper", "--out", out, "--alphas", 5, 20, "--variants", "--fmu", fmu,
                "--no-progress")
    assert p.returncode == 0, p.stdout + p.stderr
    rows = scenario.read_table(out / "fig14.csv")
    assert list(rows["alpha_deg"]) == [5, 20]
    # the paper's qualitative claim (docs/model.md §6): the K_v effect exceeds the mu effect by > 100
    assert np.all(rows["ratio_Kv_mu"] > 100), rows
    assert np.all(np.minimum(rows["d_ET_mm"], rows["d_EE_mm"]) > 100 * rows["d_TE_mm"])
    for png in ("fig14.png", "shapes.png", "shapes_zoom.png", "tip_trajectories.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000, png
    text = (out / "report.md").read_text()
    assert "| K_v effect / mu effect, min(ET, EE)/TE (" in text and "| > 100 |" in text
    assert "**holds**" in text
    assert f"{rows['d_ET_mm'][0]:.4g}" in text


def test_crosscheck_layout_validates(tmp_path, fmu):
    out = tmp_path / "xc"
    p = harness("crosscheck", "--out", out, "--fmu", fmu)
    assert p.returncode == 0, p.stdout + p.stderr
    (exp,) = list((out / "fmus").glob("2.0/cs/*/pythonfmu/*/CatheterVessel"))
    for f in ("CatheterVessel.fmu", "CatheterVessel_ref.csv", "CatheterVessel_in.csv",
              "CatheterVessel_ref.opt", "ReadMe.txt"):
        assert (exp / f).is_file(), f
    (res,) = list((out / "results").glob("2.0/cs/*/FMPy/*/pythonfmu/*/CatheterVessel"))
    assert (res / "passed").is_file()
    names = scenario.read_table(exp / "CatheterVessel_in.csv").dtype.names
    assert names == ("time", "v_proximal", "vessel.K_v", "vessel.mu_s0", "vessel.mu_d0",
                     "vessel.mu_s_slope", "vessel.mu_d_slope")
    assert "0 problem(s)" in p.stdout


# ---- the command line ----------------------------------------------------------------------
def test_scenario_without_reference_is_not_counted_as_failed(tmp_path, fmu):
    noref = scenario_file(tmp_path, "noref", reference=None, tolerances=None)
    p = harness("run", noref, "--fmu", fmu, "--out", tmp_path / "res", "--no-progress")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "NO REF" in p.stdout and "passed" not in p.stdout
    assert "no scenario compared; 1 had no reference (run, not compared)" in p.stdout


def test_count_line():
    rows = [{"status": s} for s in ("PASS", "PASS", "FAIL", "NO REF", "ERROR")]
    assert run.count_line(rows) == ("2 of 3 compared scenarios passed, 1 failed; 1 could not "
                                    "be simulated; 1 had no reference (run, not compared)")
    assert run.count_line([{"status": "UPDATED"}]) == "no scenario compared; 1 reference written"


def test_misspelled_names_get_a_suggestion_and_exit_2(capsys):
    assert cli.main(["run", "paper_TT_a5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: paper_TT_a5: no such scenario file") and "paper_TT_a05" in err
    assert cli.main(["sweep", "fig41", "--out", "x"]) == 2
    assert "(did you mean 'fig14'?)" in capsys.readouterr().err


def test_bad_fmu_path_is_an_error_line(tmp_path):
    p = harness("run", "paper_TT_a05", "--fmu", tmp_path / "nope.fmu")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"error: argument --fmu: {tmp_path / 'nope.fmu'}: no such FMU file" in p.stderr


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as e:
        cli.main([*argv, "--help"])
    assert e.value.code == 0
    return capsys.readouterr().out


def test_help_texts(capsys):
    text = _help(capsys)
    assert " ".join(cli.DESCRIPTION.split()[-6:]) in " ".join(text.split())  # not cut off
    assert "exit codes" in text
    for name in cli.COMMANDS:
        if name != "build":  # build_fmu.py's own help
            assert "issue" not in _help(capsys, name).lower(), name  # no internal numbers
    text = _help(capsys, "reliability")
    assert "robustness figures" in text and "--json JSON" in text
    assert "communication step" in _help(capsys, "cosim")


def test_missing_extra_names_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises
    for argv in (["identify", str(tmp_path), "--out", str(tmp_path / "o")],
                 ["paper", "--out", str(tmp_path / "p")]):
        assert cli.main(argv) == 3
        assert capsys.readouterr().err == (
            f"error: matplotlib is not installed; `{argv[0]}` needs the 'plots' extra: "
            "pip install 'catheter-vessel[plots]'\n")
    # where it is imported, plotstyle raises the error that names the extra
    from harness import plotstyle
    with pytest.raises(plotstyle.MissingExtra, match=r"catheter-vessel\[plots\]"):
        plotstyle.pyplot()


# ---- the plotting style ----------------------------------------------------------------------
def test_si_prefixes_and_formatting():
    from harness import plotstyle as ps
    assert ps.si_prefix([2.5e-5, -1e-6], "m") == (1e6, "µm")
    assert ps.si_prefix(0.3, "N") == (1e3, "mN")
    assert ps.si_prefix(1500.0, "Pa") == (1e-3, "kPa")
    assert ps.si_prefix([0.0, np.nan], "m") == (1.0, "m")
    assert ps.format_si(2.53e-5, "m") == "25.3 µm"
    assert ps.format_si(-0.0042, "N", 2) == "-4.2 mN"
    assert ps.format_si(4.3e-19, "m") == "4.3e-19 m"
    assert ps.axis_label("tip y", "µm") == "tip y (µm)" and ps.axis_label("mu_s", "") == "mu_s"


def test_figures_are_150_dpi_png_and_svg_with_distinct_series(tmp_path):
    from PIL import Image

    from harness import plotstyle as ps
    styles = [ps.series(i) for i in range(8)]
    for key in ("color", "marker", "linestyle"):
        assert len({str(s[key]) for s in styles}) == 8, key
    plt = ps.pyplot()
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1], **ps.series(0))
    png, svg = ps.save(fig, tmp_path / "f")
    assert Image.open(png).info["dpi"][0] == pytest.approx(150, abs=0.5)
    assert Image.open(png).size == (600, 450)
    assert svg.read_text().lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match="150 dpi"):
        ps.save(plt.figure(), tmp_path / "g", dpi=80)


def test_files_saved_anywhere_name_the_shipped_data(tmp_path):
    """A scenario or sweep file outside the repository names parameter sets and the base
    scenario by name; a misspelled name gets a suggestion."""
    raw = json.loads((SCENARIOS / "paper_TT_a05.json").read_text())
    raw["parameter_sets"] = ["catheter_table1", "TT.ssv"]
    raw.pop("reference"), raw.pop("tolerances")
    (tmp_path / "mine.json").write_text(json.dumps(raw))
    scn = scenario.load(tmp_path / "mine.json")
    assert scn.start_values == scenario.load(SCENARIOS / "paper_TT_a05.json").start_values
    raw["parameter_sets"] = ["TTT"]
    (tmp_path / "bad.json").write_text(json.dumps(raw))
    with pytest.raises(scenario.ScenarioError, match=r"parameter set 'TTT' not found .* "
                                                     r"\(did you mean 'TT'\?\)"):
        scenario.load(tmp_path / "bad.json")
    from harness import sweep
    (tmp_path / "sw.json").write_text(json.dumps({
        "scenario": "paper_TT_a05", "axes": {"parameter_set": {"values": ["TT", "EE"]}},
        "baseline": {"parameter_set": "TT"}}))
    sw = sweep.load(tmp_path / "sw.json")
    assert [Path(v).name for v in sw.axes[0].values] == ["TT.ssv", "EE.ssv"]
    assert sw.scenario.name == "paper_TT_a05"


def test_kilogram_units_are_not_prefixed():
    from harness.plotstyle import format_si
    assert format_si(0.2, "kg") == "0.2 kg" and format_si(1e-7, "kg.m2") == "1e-07 kg.m2"


# ---- the house: imports one way, command-line code in one place ------------------------------
def _harness_imports() -> dict:
    """{module: {harness modules it imports, at module level or inside functions}}."""
    import ast
    files = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
             for p in (ROOT / "harness").rglob("*.py")}
    graph = {}
    for mod, path in files.items():
        pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                for a in node.names:
                    edges.add(f"{base}.{a.name}" if f"{base}.{a.name}" in files else base)
            elif isinstance(node, ast.Import):
                edges.update(a.name for a in node.names)
        graph[mod] = {e for e in edges if e in files and e != mod}
    return graph


def test_harness_imports_run_one_way():
    graph = _harness_imports()
    assert "harness.cli" in graph and graph["harness.cosim.report"] >= {"harness.cosim.engines"}
    state = {}

    def visit(m, path):
        state[m] = "open"
        for n in sorted(graph[m]):
            assert state.get(n) != "open", f"import circle: {' -> '.join(path + [n])}"
            if n not in state:
                visit(n, path + [n])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    # nothing imports the command line but python -m harness
    assert [m for m, e in graph.items() if "harness.cli" in e] == ["harness.__main__"]


def test_only_the_command_line_parses_arguments():
    users = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "harness").rglob("*.py")
                   if "argparse" in p.read_text())
    assert users == ["harness/cli.py"], users


def test_missing_extra_of_a_child_is_found_before_running(monkeypatch, capsys):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "libcosimpy" else real(name, *a))
    assert cli.main(["cosim", "--engine", "libcosim", "--ssp", "nowhere.ssp"]) == 3
    assert "error: libcosimpy is not installed; `cosim` needs the 'cosim' extra" in \
        capsys.readouterr().err


def test_a_step_the_fmu_refuses_mid_run_ends_the_run_with_an_error(tmp_path, fmu):
    """fmi2Discard with fmi2Terminated false makes fmpy retry the same step for ever: the
    harness stops such a run and reports it, with the FMU's message (no hang)."""
    bad = scenario_file(tmp_path, "refused_mid_run", reference=None, tolerances=None,
                        inputs={"time": [0, 0.05, 0.05, 0.4],
                                "vessel.mu_d0": [0.04, 0.04, 0.5, 0.5]})
    p = harness("run", bad, "--fmu", fmu, "--out", tmp_path / "res", "--no-progress",
                timeout=180)
    assert p.returncode == 1, p.stdout + p.stderr
    summary = {s["scenario"]: s for s in json.loads((tmp_path / "res" / "summary.json")
                                                   .read_text())["scenarios"]}
    err = summary["refused_mid_run"]["error"]
    assert "before stop_time" in err and "vessel.mu_d0" in err, err


# ---- build outputs: a name per build, the record of what it was built from ---------------
def test_builds_with_other_options_get_names_of_their_own():
    from harness import simulate
    bf = simulate.build_fmu_module()
    assert bf.variant_name({"links": 20}) == "CatheterVessel.fmu"
    assert bf.variant_name({"links": 50}) == "CatheterVessel_n50.fmu"
    assert bf.variant_name({"vessel": "models/vessels/tortuous.csv"}) == "CatheterVessel_tortuous.fmu"
    assert bf.variant_name({"links": 200, "vessel": "x/tortuous.csv"}) == "CatheterVessel_n200_tortuous.fmu"
    assert bf.variant_name({}, "CatheterDrive") == "CatheterDrive.fmu"
    assert bf.command_line({"links": 50, "vessel": None}) == "python build_fmu.py --links 50"


def _with_build_info(fmu, dest, **changes):
    """A copy of `fmu` whose resources/build_info.json has `changes`."""
    import zipfile
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "resources/build_info.json":
                data = json.dumps({**json.loads(data), **changes}).encode()
            out.writestr(item, data)
    return dest


def test_the_default_fmu_is_stale_unless_it_records_the_default_build_of_these_sources(fmu, tmp_path):
    from harness import simulate
    assert simulate.stale(fmu) is None          # the session's 20-link build: the default
    assert simulate.stale(tmp_path / "none.fmu") == "missing"
    vessel = _with_build_info(fmu, tmp_path / "v.fmu", command="python build_fmu.py --vessel "
                              "models/vessels/tortuous.csv", options={"links": 20, "vessel":
                              "models/vessels/tortuous.csv"})
    assert "built by `python build_fmu.py --vessel models/vessels/tortuous.csv`, not " \
           "`python build_fmu.py`" in simulate.stale(vessel)
    old = _with_build_info(fmu, tmp_path / "o.fmu", sources="0" * 64)
    assert simulate.stale(old) == "its sources changed since it was built"
    assert simulate.stale(fmu, {"links": 5}).startswith("it was built by `python build_fmu.py`")


@pytest.mark.slow
def test_a_vessel_build_leaves_the_default_fmu_and_the_paper_scenarios_run(fmu, tmp_path):
    """issue 25: `build_fmu.py --vessel X` overwrote build/CatheterVessel.fmu, and
    `harness run paper_TT_a05` then failed (unknown variable 'vessel.R_v'). Now the
    vessel build has its own name; an FMU of another build put in the default's place
    is rebuilt, saying why."""
    import os
    import shutil
    build = tmp_path / "build"
    build.mkdir()
    shutil.copy(fmu, build / "CatheterVessel.fmu")
    env = {**os.environ, "CATHETER_VESSEL_BUILD": str(build)}
    p = subprocess.run([sys.executable, "-m", "harness", "build", "--vessel",
                        "models/vessels/tortuous.csv"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0 and (build / "CatheterVessel_tortuous.fmu").is_file(), p.stderr
    assert (build / "CatheterVessel.fmu").read_bytes() == Path(fmu).read_bytes()
    shutil.copy(build / "CatheterVessel_tortuous.fmu", build / "CatheterVessel.fmu")
    p = subprocess.run([sys.executable, "-m", "harness", "run", "paper_TT_a05", "--out",
                        tmp_path / "res", "--no-progress"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0 and "1 of 1 compared scenario passed" in p.stdout, p.stdout + p.stderr
    assert "(it was built by `python build_fmu.py --vessel models/vessels/tortuous.csv`" in p.stderr


def test_sweep_all_runs_every_shipped_sweep_into_its_own_folder(tmp_path, monkeypatch, capsys):
    """`sweep --all --out DIR`: each shipped sweep by name into DIR/NAME (the driver,
    which would run the FMU on dask, stubbed); a name and --all, or neither, exit 2."""
    from harness.sweep import driver
    ran = []
    monkeypatch.setattr(driver, "run", lambda sw, out, **kw: ran.append((sw.name, out)) or
                        {"ran": 1, "seconds": 0.0, "failed": 0, "skipped": 0, "table": out / "t"})
    assert cli.main(["sweep", "--all", "--out", str(tmp_path), "--no-report"]) == 0
    shipped = sorted(f.stem for f in (ROOT / "models" / "sweeps").glob("*.json"))
    assert ran == [(n, tmp_path / n) for n in shipped]
    assert cli.main(["sweep", "fig14", "--all", "--out", str(tmp_path)]) == 2
    assert cli.main(["sweep", "--out", str(tmp_path)]) == 2
    assert "name one sweep" in capsys.readouterr().err
