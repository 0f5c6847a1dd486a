"""The co-simulation system: the SSP package validates and loads in libcosim and
fmpy, the two engines agree, the drive's force balance holds with the catheter's load, and
the coupling does what the connections say. FMU runs happen in child processes
(harness.cosim.engines)."""
import csv
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from harness.cosim import analysis, engines, ssp as ssp_mod

DT = 1e-3


def _schema(name):
    import fmpy.ssp.ssd
    return etree.XMLSchema(file=str(Path(fmpy.ssp.ssd.__file__).parent / "schema" / name))


@pytest.fixture(scope="module")
def ssp(tmp_path_factory, fmu, drive_fmu, profile_fmu):
    # with the overrides given, build_ssp packs the generated bindings and leaves
    # models/cosim alone (test_committed_sources_are_in_sync checks those)
    fmus = {"CatheterVessel": fmu, "CatheterDrive": drive_fmu, "InsertionProfile": profile_fmu}
    return ssp_mod.build_ssp(tmp_path_factory.mktemp("ssp") / "CatheterCosim.ssp", fmus,
                             overrides=ssp_mod.CATHETER_OVERRIDES)


@pytest.fixture(scope="module")
def et_runs(ssp):
    """The whole scenario, set ET, dt = 1 ms, in both engines."""
    return {e: engines.run(e, ssp, "ET", DT, ssp_mod.T_END) for e in ("libcosim", "fmpy")}


# ---- the package -----------------------------------------------------------------------
def test_ssp_contents_validate_against_the_ssp_1_0_schemas(ssp):
    ssd_schema = _schema("SystemStructureDescription.xsd")
    ssv_schema = _schema("SystemStructureParameterValues.xsd")
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
        assert {"SystemStructure.ssd", "TT.ssd", "TE.ssd", "ET.ssd", "EE.ssd",
                "resources/CatheterVessel.fmu", "resources/CatheterDrive.fmu",
                "resources/InsertionProfile.fmu"} <= set(names)
        for n in names:
            if n.endswith(".ssd") or n.endswith(".ssv"):
                doc = etree.fromstring(z.read(n))
                schema = ssd_schema if n.endswith(".ssd") else ssv_schema
                assert schema.validate(doc), (n, str(schema.error_log))
        for n in [n for n in names if n.endswith(".ssd")]:
            text = z.read(n).decode()
            # every binding and FMU it references is in the package, one binding each
            for comp, source in engines.bindings(text):
                assert source in names, (n, source)
            comps = [c for c, *_ in engines.connectors(text)]
            assert len(engines.bindings(text)) == len(set(comps)) == 3


def test_variants_bind_the_table_2_sets_and_differ_only_there(ssp):
    with zipfile.ZipFile(ssp) as z:
        default = z.read("SystemStructure.ssd").decode()
        for s in ssp_mod.SETS:
            text = z.read(f"{s}.ssd").decode()
            assert text.replace(f'"resources/catheter_{s}.ssv"',
                                '"resources/catheter_TT.ssv"') == default
            assert ("catheter", f"resources/catheter_{s}.ssv") in engines.bindings(text)
            vals = ssp_mod.ssv_values(z.open(f"resources/catheter_{s}.ssv"))
            table2 = ssp_mod.ssv_values(ssp_mod.PARAMETERS / f"{s}.ssv")
            assert vals == {**table2, **ssp_mod.CATHETER_OVERRIDES}
    k = {s: ssp_mod.ssv_values(ssp_mod.COSIM / f"catheter_{s}.ssv") for s in ssp_mod.SETS}
    assert k["ET"]["vessel.K_v"] / k["TT"]["vessel.K_v"] == pytest.approx(64.0)


def test_committed_sources_are_in_sync():
    for name, text in ssp_mod.source_texts().items():
        assert (ssp_mod.COSIM / name).read_text() == text, f"models/cosim/{name}: run --build-ssp"


def test_catheter_bindings_carry_the_units_of_table2():
    # SSP tools convert by unit: each Real binding says its unit, as models/parameters does
    for s in ssp_mod.SETS:
        units = ssp_mod.ssv_units(ssp_mod.COSIM / f"catheter_{s}.ssv")
        assert units == ssp_mod.ssv_units(ssp_mod.PARAMETERS / f"{s}.ssv")
        assert units["vessel.K_v"] == "N/m1.5" and units["vessel.mu_s0"] == "1"


def test_drive_binding_is_the_design():
    ssp_mod.fmu_src()
    import drive_physics as dp
    vals = ssp_mod.ssv_values(ssp_mod.COSIM / "drive.ssv")
    Kp, Ki = dp.design_pi(dp.Params())
    assert vals["controller.Kp"] == Kp and vals["controller.Ki"] == Ki
    assert vals["drive.v_max"] == 0.02


# ---- running it --------------------------------------------------------------------------
def test_engines_agree(et_runs):
    a, b = et_runs["libcosim"], et_runs["fmpy"]
    assert len(a["time"]) == len(b["time"]) == round(ssp_mod.T_END / DT)
    d = analysis.engine_difference(a, b)
    # stated tolerances (docs/cosim/report.md): the engines pass the same values but form
    # the communication times differently (ns integers vs float sums, ~1e-16 s)
    F_peak = np.abs(np.asarray(a["catheter.proximal.F_x"])).max()
    assert d["tip_m"] < 1e-9
    assert d["F_x_N"] < 1e-6 * F_peak
    assert d["v_stage_m_s"] < 1e-9


def test_force_balance_of_the_coupled_run(et_runs):
    for res in et_runs.values():
        f = analysis.force_balance(res, DT)
        # M dv/dt = mean F_motor - mean F_friction - catheter load, every step
        assert f["max_residual_N"] < 1e-8 * f["force_scale_N"]
        # the drive was loaded with what the catheter output at the previous point
        assert f["max_load_transfer_N"] == 0.0
        # friction is viscous + Coulomb while sliding, at most F_s while stuck
        c = analysis.drive_constants()
        assert f["sliding_steps"] > 600 and f["max_friction_law_dev_N"] < 1e-9
        assert f["stuck_steps"] > 50 and f["max_stuck_friction_N"] <= c["F_s"]
        # holding 1 mm/s the motor supplies friction + the catheter's load (no inertia
        # on average); the load is a visible part of it
        assert abs(f["hold_mean_dev_N"]) < 0.01 * f["hold_mean_load_N"]
        assert f["hold_mean_load_N"] > 1e-3


def test_the_coupling_moves_the_catheter_with_the_stage(et_runs):
    R = analysis.arrays(et_runs["libcosim"])
    v = R["drive.v_stage"]
    # Jacobi: the catheter integrates the stage speed of the previous point, held
    xb = DT * np.cumsum(np.concatenate([[0.0], v[:-1]]))
    assert np.max(np.abs(R["catheter.proximal.x"] - xb)) < 1e-12
    # the stage follows the commanded travel to within a few um, and stops and returns
    t = R["time"]
    vc = R["profile.v_command"]      # the profile at t_k: the drive's reference after t_k
    cmd = DT * np.cumsum(np.concatenate([[0.0], vc[:-1]]))
    assert np.max(np.abs(R["drive.x_stage"] - cmd)) < 5e-6
    stand = (t > 0.46) & (t < 0.6)
    assert np.all(R["drive.stage.stuck"][stand] == 1) and np.all(v[stand] == 0.0)
    assert R["drive.x_stage"].max() == pytest.approx(0.35e-3, abs=5e-6)
    assert abs(R["drive.x_stage"][-1]) < 5e-6


def test_load_on_the_drive_follows_the_motion(et_runs):
    R = analysis.arrays(et_runs["libcosim"])
    t, F = R["time"], R["catheter.proximal.F_x"]
    ins = (t > 0.05) & (t <= 0.4)
    assert np.all(F[ins] > 0)                      # pushing the catheter in
    stand = (t > 0.46) & (t < 0.6)
    assert np.ptp(F[stand]) < 1e-9 and F[stand].mean() > 0  # held: constant, still loaded
    assert F[(t > 0.7)].min() < 0                  # pulling it back: friction reverses


def test_catheter_friction_stays_in_the_cone(et_runs):
    """Static friction bounds the friction force by mu_s |f_n| at every point, so the sums
    obey sum|f_t| <= mu_s sum|f_n| (ET: constant mu_s = 0.08), also at the stop and the
    reversal; sliding contacts carry mu_d/mu_s = 0.5 of it."""
    mu_s = ssp_mod.ssv_values(ssp_mod.COSIM / "catheter_ET.ssv")["vessel.mu_s0"]
    for res in et_runs.values():
        R = analysis.arrays(res)
        m = R["catheter.contact.F_n"] > 0
        ratio = R["catheter.contact.F_t"][m] / (mu_s * R["catheter.contact.F_n"][m])
        assert ratio.max() <= 1.0 + 1e-9
        t = R["time"][m]
        assert np.median(ratio[(t > 0.2) & (t < 0.4)]) == pytest.approx(0.5, abs=0.02)


def test_stiffer_wall_loads_the_drive_more(ssp, et_runs):
    """Table 2: ET has a 64x stiffer wall than TT. The catheter then has to bend around
    the bend instead of indenting the wall: larger contact and proximal forces."""
    tt = analysis.arrays(engines.run("libcosim", ssp, "TT", 2e-3, 0.4))
    et = analysis.arrays(et_runs["libcosim"])
    F_tt = tt["catheter.proximal.F_x"][-1]
    F_et = et["catheter.proximal.F_x"][round(0.4 / DT) - 1]
    assert F_et > 5 * F_tt > 0


# ---- what the command and the report print -------------------------------------------------
def test_cosim_table_and_csv(et_runs, tmp_path):
    rows = analysis.summary_table(et_runs, DT)
    text = analysis.format_table(rows)
    assert text.splitlines()[0].split() == ["quantity", "libcosim", "fmpy", "difference"]
    assert "proximal F_x, max during insertion" in text and " mN" in text
    path = analysis.write_csv(tmp_path / "table.csv", rows)
    back = list(csv.DictReader(open(path)))
    peak = next(r for r in back if r["quantity"] == "proximal F_x, max during insertion")
    assert peak["unit"] == "N"
    assert float(peak["libcosim"]) == max(et_runs["libcosim"]["catheter.proximal.F_x"][:400])
    run_csv = analysis.write_run_csv(tmp_path / "run.csv", et_runs["fmpy"])
    head = open(run_csv).readline().strip().split(",")
    assert head[0] == "time" and "catheter.tip.x" in head


def test_report_describes_the_bound_drive_parameters(tmp_path):
    """The report's drive paragraph is generated from drive.ssv: change a value there and
    the text follows."""
    from harness.cosim import report
    values = report.drive_values()
    units = {"motor.R": "Ohm", "stage.F_c": "N"}
    text = report._parameters_text(values, units)
    assert f"motor.R = {values['motor.R']:g} Ohm" in text
    assert "stage.F_c = 50 mN" in text
    assert report._parameters_text({**values, "stage.F_c": 0.07}, units).count("70 mN") == 1


# ---- the report: numbers that reproduce ----------------------------------------------------
COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "cosim"


def test_round_off_is_reported_as_bounds_and_wall_times_are_left_out():
    from harness.cosim import report
    S = {"engines": {"TT": {"tip_m": 2.70e-17, "F_x_N": 7.07e-13, "F_x_at_s": 0.6,
                            "v_stage_m_s": 2.0e-16, "wall_s": {"libcosim": 9.7, "fmpy": 10.7}}},
         "study": {"TT": [{"dt": 1e-3, "tip_err_m": 9.31e-7, "wall_s": 9.7,
                           "F_phase_err_N": {"insertion": 2e-6, "standstill": 3e-14}}]},
         "scenario": {"TT": {"F_x_max_insertion_N": 4.0412345678912e-4}}}
    T = report.stable_summary(S)
    e = T["engines"]["TT"]
    assert (e["tip_m"], e["F_x_N"], e["v_stage_m_s"]) == ("< 1e-16", "< 1e-11", "< 1e-15")
    assert "wall_s" not in e and "wall_s" not in T["study"]["TT"][0]
    assert T["study"]["TT"][0]["F_phase_err_N"] == {"insertion": 2e-6, "standstill": "< 1e-11"}
    assert T["scenario"]["TT"]["F_x_max_insertion_N"] == 4.041234568e-4
    # a rerun whose noise and wall times differ writes the same summary
    S["engines"]["TT"].update(tip_m=3.98e-17, F_x_N=1.14e-12, wall_s={"libcosim": 5.0, "fmpy": 6.0})
    assert report.stable_summary(S) == T
    assert any("libcosim: 5.0 s" in w for w in report.wall_times(S))


def test_committed_report_is_the_text_of_the_committed_summary():
    """docs/cosim/report.md follows from docs/cosim/summary.json alone (no wall times, no
    round-off digits), so rerunning `cosim --report` rewrites both unchanged; noise below
    the bounds does not change the text."""
    import json

    from harness.cosim import report
    S = report.numbers(json.loads((COMMITTED / "summary.json").read_text()))
    text = report.report_text(S, ("TT", "ET"))
    assert text == (COMMITTED / "report.md").read_text()
    S["engines"]["TT"].update(tip_m=3.98e-17, F_x_N=1.14e-12, v_stage_m_s=4e-16)
    assert report.report_text(S, ("TT", "ET")) == text
    assert "| TT | < 1e-16 | < 1e-11 | < 1e-15 |" in text
    assert "wall (s)" not in text and "wall libcosim" not in text


def test_report_figures_keep_their_keys_off_the_data(tmp_path):
    from harness.cosim import report
    t = np.linspace(0, 1, 1001)
    v = np.interp(t, [0, .1, .4, .4001, .6, .7, 1], [0, 1e-3, 1e-3, 0, 0, -1e-3, -1e-3])

    def run(k):
        return {"time": t.tolist(), "drive.v_stage": v.tolist(), "profile.v_command": v.tolist(),
                "catheter.proximal.F_x": (k * 1e-3 * np.sin(3 * t)).tolist(),
                "drive.mean.F_motor": (0.05 + 0.01 * k * np.cos(9 * t)).tolist(),
                "catheter.tip.x": (2e-3 + 3.5e-4 * np.minimum(t, .4)).tolist(),
                "catheter.tip.y": (k * 1e-5 * np.minimum(t, .4) ** 2).tolist()}
    # save(strict=True) inside refuses a key over the data or a panel without its letter
    report.plot_runs({"TT": run(1), "ET": run(5)}, tmp_path / "runs")
    rows = [{"dt": d, "tip_err_m": d * 1e-3, "base_drift_m": d * 8e-4, "F_phase_err_rel": d * 5,
             "F_err_rel": min(1.0, d * 50)} for d in (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)]
    report.plot_study({"TT": rows, "ET": rows}, tmp_path / "study")
    assert all((tmp_path / f"{n}.svg").is_file() for n in ("runs", "study"))
