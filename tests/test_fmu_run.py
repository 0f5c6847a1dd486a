"""The built CatheterVessel FMU in real hosts (fmpy, libcosim), each run in a child
process (tests/fmu_util.py): paper scenario = physics library, FMU state, bad input,
independent instances, a fresh venv with only fmpy and the FMU's requirements."""
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import catheter_physics as cp
from fmu_util import ROOT, built_fmu, run_many, run_py

PARAMS = ROOT / "models" / "parameters"
SETS = ("TT", "TE", "ET", "EE")
ALPHA = math.radians(12.0)
SCALARS = ["tip.x", "tip.y", "tip.angle", "proximal.x", "proximal.F_x", "contact.F_n",
           "contact.F_t", "contact.count", "contact.max_penetration"]


def paper_values(name: str) -> dict:
    """docs/model.md §6.1 'paper' scenario at one alpha, parameter set `name`, from the .ssv files."""
    v = {**cp.read_ssv(PARAMS / "catheter_table1.ssv"), **cp.read_ssv(PARAMS / f"{name}.ssv")}
    v.update({"vessel.alpha": ALPHA, "vessel.R_v": 5e-4, "v_proximal": 1e-3,
              "friction.law": 1})
    v["vessel.x_bend"] = (20 * v["catheter.link_length"]
                          - (v["vessel.R_v"] - v["catheter.R_c"]) / math.sin(ALPHA))
    return v


def all_outputs(n=20):
    return SCALARS + [f"{a}[{i}]" for a in ("joint.q", "contact.f_n", "contact.f_t")
                      for i in range(1, n + 1)]


FMPY_PAPER = """
    from fmu_util import simulate, emit
    res = {{}}
    for name, start in {scen!r}.items():
        res[name] = simulate({fmu!r}, start=start, stop_time=0.4, dt=1e-3, output={out!r})
    emit(res)
"""
LIB_PAPER = """
    import math
    import catheter_physics as cp
    from fmu_util import emit
    res = {{}}
    for name, vals in {scen!r}.items():
        p, u = cp.apply(cp.Params(n_links=20), cp.Inputs(), vals)
        model = cp.build_model(p)
        st = cp.initial_state(model)
        o = cp.outputs(model, st, u)
        rows = [o]
        t, k, stop, dt = 0.0, 0, 0.4, 1e-3
        times = [t]
        while not (t > stop or math.isclose(t, stop)):   # fmpy's simulateCS loop
            nxt = (k + 1) * dt
            if nxt > stop and not math.isclose(nxt, stop):
                nxt = stop
            st, o = cp.step(model, st, u, nxt - t)
            t, k = nxt, k + 1
            rows.append(o)
            times.append(t)
        r = {{"time": times}}
        for key in {scalars!r}:
            r[key] = [float(o[key]) for o in rows]
        for key in ("joint.q", "contact.f_n", "contact.f_t"):
            for i in range(20):
                r[f"{{key}}[{{i + 1}}]"] = [float(o[key][i]) for o in rows]
        res[name] = r
    emit(res)
"""


@pytest.fixture(scope="module")
def paper_runs(fmu):
    """The paper scenario for TT/TE/ET/EE, by fmpy.simulate_fmu and by catheter_physics
    stepped on fmpy's time grid (two children in parallel): {"fmpy"|"lib": {set: {name:
    series}}}."""
    scen = {s: paper_values(s) for s in SETS}
    fm, lib = run_many([FMPY_PAPER.format(scen=scen, fmu=str(fmu), out=all_outputs()),
                        LIB_PAPER.format(scen=scen, scalars=SCALARS)])
    return {"fmpy": fm, "lib": lib}


@pytest.fixture(scope="module")
def paper_fmpy(paper_runs):
    return paper_runs["fmpy"]


def test_paper_scenario_fmpy_equals_library(paper_runs):
    """simulate_fmu's trajectories = catheter_physics stepped on fmpy's time grid, to the
    bit (the FMI face only maps names)."""
    paper_fmpy, lib = paper_runs["fmpy"], paper_runs["lib"]
    for name in SETS:
        f, l = paper_fmpy[name], lib[name]
        assert len(f["time"]) == 401 and f["time"][-1] == pytest.approx(0.4)
        assert f["time"] == l["time"]
        for key in all_outputs():
            assert f[key] == l[key], f"{name} {key}"
    # the inputs reach the model: both K_v and mu change the tip, K_v far more (Fig. 14)
    tip = {s: (paper_fmpy[s]["tip.x"][-1], paper_fmpy[s]["tip.y"][-1]) for s in SETS}
    d = {s: math.dist(tip[s], tip["TT"]) for s in SETS}
    assert 0 < d["TE"] < d["ET"] and d["TE"] < d["EE"]
    assert paper_fmpy["TT"]["proximal.x"][-1] == pytest.approx(4e-4, rel=1e-12)


def test_libcosim_matches_fmpy(fmu, paper_fmpy):
    """OSP libcosim (integer ns): start values, step to 0.4 s, same outputs as fmpy."""
    start = paper_values("ET")
    res = run_py(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        from libcosimpy.CosimObserver import CosimObserver
        from fmu_util import emit
        ex = CosimExecution.from_step_size(1_000_000)              # 1 ms in ns
        idx = ex.add_local_slave(CosimLocalSlave(fmu_path={str(fmu)!r}, instance_name="cv"))
        refs = {{v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(idx)}}
        ok = []
        for name, x in {start!r}.items():
            ref, typ = refs[name]
            if isinstance(x, int):
                ok.append(ex.integer_initial_value(idx, ref, x))
            else:
                ok.append(ex.real_initial_value(idx, ref, float(x)))
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        ok.append(ex.simulate_until(400_000_000))
        reals = [n for n in {all_outputs()!r} if n != "contact.count"]
        vals = dict(zip(reals, obs.last_real_values(idx, [refs[n][0] for n in reals])))
        vals["contact.count"] = obs.last_integer_values(idx, [refs["contact.count"][0]])[0]
        emit({{"ok": ok, "t": ex.status().current_time, "vals": vals}})
    """)
    assert all(res["ok"]) and res["t"] == 400_000_000
    ref = {k: v[-1] for k, v in paper_fmpy["ET"].items()}
    assert res["vals"]["contact.count"] == ref["contact.count"] > 0
    for key in all_outputs():
        # libcosim steps exactly 1e-3 s, fmpy (n+1)*dt - n*dt: roundoff-level differences
        assert res["vals"][key] == pytest.approx(ref[key], rel=1e-7, abs=1e-12), key


def test_state_get_set_serialize_bitwise(fmu):
    """Save at t1, run to t2 (inputs changing at communication points, varying steps),
    restore, rerun: the same bits; the same through serialize/deserialize into a fresh
    instance."""
    res = run_py(f"""
        from fmu_util import Slave, emit
        names = {all_outputs()!r}
        s = Slave({str(fmu)!r}, start={paper_values("EE")!r})
        t = 0.0
        for k in range(60):
            assert s.step(t, 1e-3) == 0, s.log
            t += 1e-3
        t1 = t
        st = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(st)
        schedule = [(2e-3 if k % 3 else 5e-4, {{"v_proximal": 1e-3 + 1e-4 * k,
                     "vessel.K_v": 1e6 * (1 + 0.01 * k), "vessel.mu_s0": 0.1 + 0.001 * k}})
                    for k in range(40)]

        def run(inst, t):
            for h, u in schedule:
                inst.set(u)
                assert inst.step(t, h) == 0, inst.log
                t += h
            return inst.get(names)

        first = run(s, t1)
        s.fmu.setFMUstate(st)
        back = s.get(names)
        second = run(s, t1)
        s.fmu.freeFMUstate(st)
        fresh = Slave({str(fmu)!r}, instance_name="fresh")   # defaults, never stepped
        st2 = fresh.fmu.deSerializeFMUstate(blob)
        fresh.fmu.setFMUstate(st2)
        restored_start = fresh.get(["vessel.K_v", "vessel.mu_s0"])
        third = run(fresh, t1)
        emit({{"first": first, "second": second, "third": third, "back": back,
              "restored_start": restored_start, "nbytes": len(blob),
              "errors": s.messages(2) + fresh.messages(2)}})
    """)
    assert res["errors"] == []
    assert res["first"] == res["second"] == res["third"]
    assert res["back"] != res["first"]
    ee = paper_values("EE")
    assert res["restored_start"] == {"vessel.K_v": ee["vessel.K_v"],
                                     "vessel.mu_s0": ee["vessel.mu_s0"]}


def test_bad_input_discard_log_rollback_reset(fmu):
    res, _, stderr = run_py(f"""
        from fmu_util import Slave, emit
        names = ["tip.x", "tip.y", "proximal.F_x"]
        r = {{}}
        s = Slave({str(fmu)!r})
        t = 0.0
        for k in range(5):
            s.step(t, 1e-3); t += 1e-3
        st = s.fmu.getFMUstate()
        before = s.get(names)
        s.set({{"vessel.K_v": float("nan")}})
        r["nan_status"] = s.step(t, 1e-3)
        r["unchanged"] = s.get(names) == before
        s.set({{"vessel.K_v": 15811.39, "vessel.mu_s0": 0.01}})  # mu_s0 < mu_d0 = 0.04
        r["order_status"] = s.step(t, 1e-3)
        r["zero_step"] = s.step(t, 0.0)
        s.fmu.setFMUstate(st)                             # rollback: inputs restored
        r["after_rollback"] = s.step(t, 1e-3)
        r["log1"] = s.messages(3)
        # bad parameter: exitInitializationMode refuses (fmi2Error), the instance stays in
        # Initialization Mode; fixed, it initializes; reset, initialize again, runs
        from fmpy.fmi1 import FMICallException
        b = Slave({str(fmu)!r}, instance_name="b", initialize=False)
        b.fmu.setupExperiment(startTime=0.0)
        b.fmu.enterInitializationMode()
        b.set({{"vessel.R_v": 4e-4}})
        try:
            b.fmu.exitInitializationMode()
            r["bad_param_status"] = 0
        except FMICallException as e:
            r["bad_param_status"] = int(e.status)
        r["log2"] = b.messages(3)
        b.set({{"vessel.R_v": 7e-4}})
        b.fmu.exitInitializationMode()
        r["after_fix"] = b.step(0.0, 1e-3)
        b.fmu.reset()
        b.initialize({{"vessel.R_v": 6e-4}})
        r["after_reset"] = [b.step(0.0, 1e-3), b.step(1e-3, 1e-3)]
        r["reset_value"] = b.get(["vessel.R_v", "proximal.x"])
        emit(r)
    """, with_output=True)
    assert res["nan_status"] == 2 and res["unchanged"]
    assert res["order_status"] == 2
    assert res["zero_step"] == 3    # a bad call, refused by the C layer: fmi2Error
    assert res["after_rollback"] == 0
    log1 = res["log1"]
    assert "vessel.K_v = nan" in log1[0]
    assert "vessel.mu_d0" in log1[1] and "0.01" in log1[1]
    assert "communicationStepSize = 0)" in log1[2] and "must be a finite number > 0" in log1[2]
    assert res["bad_param_status"] == 3 and res["after_fix"] == 0
    assert any("vessel.R_v = 0.0004" in m for m in res["log2"]), res["log2"]
    assert res["after_reset"] == [0, 0]
    assert res["reset_value"] == {"vessel.R_v": 6e-4, "proximal.x": pytest.approx(2e-6)}


def test_two_instances_and_two_builds_in_one_process(fmu):
    fmu5 = built_fmu(5)
    res = run_py(f"""
        from fmu_util import Slave, emit
        names = ["tip.x", "tip.y", "proximal.F_x", "contact.F_n", "joint.q[20]"]
        a = Slave({str(fmu)!r}, start={paper_values("TT")!r}, instance_name="a")
        b = Slave({str(fmu)!r}, start={paper_values("ET")!r}, instance_name="b")
        c = Slave({str(fmu5)!r}, start={{"vessel.K_v": 1e6}}, instance_name="c5")
        t = 0.0
        for k in range(40):
            for inst in (a, b, c):
                assert inst.step(t, 1e-3) == 0, inst.log
            t += 1e-3
        ra, rb = a.get(names), b.get(names)
        rc = c.get(["catheter.n_links", "tip.x", "joint.q[5]"])
        alone = Slave({str(fmu)!r}, start={paper_values("TT")!r}, instance_name="alone")
        t = 0.0
        for k in range(40):
            alone.step(t, 1e-3); t += 1e-3
        emit({{"a": ra, "b": rb, "c": rc, "alone": alone.get(names),
              "n5": len([v for v in c.vars if v.startswith("joint.q[")])}})
    """)
    assert res["a"] == res["alone"]
    assert res["a"]["contact.F_n"] != res["b"]["contact.F_n"]
    assert res["c"]["catheter.n_links"] == 5 and res["n5"] == 5
    assert 5e-4 < res["c"]["tip.x"] <= 5e-4 + 4e-5 + 1e-12


def test_fresh_venv_with_only_fmpy_and_requirements(fmu, tmp_path):
    """The FMU runs on the importing side's Python: a venv without the project, with
    `pip install fmpy` + the FMU's resources/requirements.txt (no scipy), runs it."""
    with zipfile.ZipFile(fmu) as z:
        req = z.read("resources/requirements.txt").decode()
    assert [r.split("#")[0].strip() for r in req.splitlines()] == ["numpy", "numba", ""]
    (tmp_path / "requirements.txt").write_text(req)
    venv = tmp_path / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    p = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-compile",
                        "--disable-pip-version-check", "fmpy", "-r",
                        str(tmp_path / "requirements.txt")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    env = {"PYTHONNOUSERSITE": "1"}
    res = run_py(f"""
        import importlib.util, sys
        from fmu_util import simulate, emit
        absent = [m for m in ("catheter_physics", "pythonfmu", "harness")
                  if importlib.util.find_spec(m) is not None]
        r = simulate({str(fmu)!r}, start={{"vessel.K_v": 1e6}}, stop_time=0.05,
                     output=["tip.x", "tip.y", "contact.F_n"])
        emit({{"prefix": sys.prefix, "found": absent,
              "final": {{k: v[-1] for k, v in r.items()}}}})
    """, python=str(py), env=env, cwd=tmp_path)
    assert res["prefix"] == str(venv)
    assert res["found"] == []
    ref = run_py(f"""
        from fmu_util import simulate, emit
        r = simulate({str(fmu)!r}, start={{"vessel.K_v": 1e6}}, stop_time=0.05,
                     output=["tip.x", "tip.y", "contact.F_n"])
        emit({{k: v[-1] for k, v in r.items()}})
    """)
    assert res["final"] == pytest.approx(ref, rel=1e-9, abs=1e-15)
    assert res["final"]["contact.F_n"] > 0
