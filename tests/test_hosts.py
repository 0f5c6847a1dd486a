"""The built FMU in real FMI hosts, as a user gets it: no LD_PRELOAD, PYTHONPATH or
PYTHONHOME. Each host runs it 20 times in a fresh process (exit status 0 every time: no
abort at exit) and gives fmpy's numbers to 1e-12:

- tests/c_host/fmi2_host.c, a C master that loads the FMU as FMI Library does (RTLD_LOCAL)
  with a vfprintf logger, under `env -i PATH=/usr/bin:/bin`;
- the ecos command-line host from the ecospy wheel (needs Debian's libtbb12); its CSV
  has 6 decimals, so there the numbers are checked to that print precision;
- libcosimpy (OSP libcosim) and fmpy, in child interpreters that exit normally.

The default experiment's inputs, 50 steps of 1 ms: the catheter advances into the bend."""
import csv
import json
import os
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmu_util import ROOT, need_module, unavailable
from harness.reliability import record   # no-op unless `python -m harness reliability`

RUNS = 20
STEPS, DT = 50, 1e-3
REL, ABS = 1e-12, 1e-18


@pytest.fixture(scope="module")
def md(fmu):
    from fmpy import read_model_description
    return read_model_description(str(fmu))


@pytest.fixture(scope="module")
def reals(md):
    """{name: value reference} of the Real outputs."""
    return {v.name: v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"}


FMPY_RUN = """
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, names = sys.argv[1], json.loads(sys.argv[2])
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy")
s.instantiate()
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for k in range(%d):
    s.doStep(k * %r, %r)
out = dict(zip(names, s.getReal([vr[n] for n in names])))
s.terminate()
s.freeInstance()
print(json.dumps(out))
""" % (STEPS, DT, DT)

LIBCOSIM_RUN = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy.CosimObserver import CosimObserver
fmu, names = sys.argv[1], json.loads(sys.argv[2])
ex = CosimExecution.from_step_size(%d)
idx = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="cv"))
refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
assert ex.simulate_until(%d)
print(json.dumps(dict(zip(names, obs.last_real_values(idx, [refs[n] for n in names])))))
""" % (round(DT * 1e9), round(STEPS * DT * 1e9))


def clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "LD_PRELOAD", "LD_LIBRARY_PATH")}
    env.update(extra)
    return env


def last_json(p) -> dict:
    """The last line of stdout that is a JSON object (libcosim logs to stdout too)."""
    return json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1])


def runs(cmd, env, parse, cwd=None) -> list:
    """RUNS fresh processes of cmd: [(returncode, parsed output or None, stderr tail)]."""
    out = []
    for _ in range(RUNS):
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)
        try:
            val = parse(p) if p.returncode == 0 else None
        except Exception:
            val = None
        out.append((p.returncode, val, p.stderr[-2000:]))
    return out


def agree(got: dict, ref: dict) -> list:
    return [(k, got.get(k), x) for k, x in ref.items()
            if got.get(k) is None or not abs(got[k] - x) <= max(REL * abs(x), ABS)]


@pytest.fixture(scope="module")
def fmpy_runs(fmu, reals):
    return runs([sys.executable, "-c", FMPY_RUN, str(fmu), json.dumps(list(reals))],
                clean_env(), last_json)


@pytest.fixture(scope="module")
def ref(fmpy_runs):
    rc, val, err = fmpy_runs[0]
    assert rc == 0, err
    return val


def check(results, ref, host, compared=f"{STEPS} steps, every Real output, to 1e-12"):
    codes = [rc for rc, _, _ in results]
    assert codes == [0] * RUNS, f"{host}: exit codes {codes}\n{results[codes.index(max(codes, key=abs))][2]}"
    for rc, val, err in results:
        assert not agree(val, ref), f"{host}: {agree(val, ref)[:5]}"
    report(host, results, ref, compared)


def report(host, results, ref, compared):
    dev = max(abs(val[k] - x) for _, val, _ in results for k, x in ref.items())
    record(f"hosts:{host}", {"runs": len(results), "compared": compared, "max_abs_dev": dev,
                             "exit_0": sum(rc == 0 for rc, _, _ in results)})


def test_fmpy_20_runs_exit_0(fmpy_runs, ref):
    check(fmpy_runs, ref, "fmpy")
    assert ref["contact.F_n"] > 0 and ref["tip.y"] > 0   # the bend is reached


def c_host(dest: Path) -> Path:
    """tests/c_host/fmi2_host.c compiled into dest (skips the test without a compiler)."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        unavailable("no C compiler (cc) for the C master")
    exe = dest / "fmi2_host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(ROOT / "tests" / "c_host" / "fmi2_host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True,
                   capture_output=True, timeout=120)
    return exe


def unzipped(fmu, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def test_c_host_bare_environment_20_runs(fmu, md, reals, ref, tmp_path):
    exe = c_host(tmp_path)
    unz = unzipped(fmu, tmp_path / "fmu")
    names = list(reals)
    cmd = ["env", "-i", "PATH=/usr/bin:/bin", str(exe), str(unz), "CatheterVessel", md.guid,
           str(STEPS), repr(DT), "--", *(str(reals[n]) for n in names)]

    def parse(p):
        res = last_json(p)
        assert res["status"] == [0, 0, 0, 0]
        return {n: res["out"][str(reals[n])] for n in names}
    check(runs(cmd, None, parse), ref, "C master (RTLD_LOCAL, env -i)")


def ecos_binary() -> Path:
    """The ecos command line of the ecospy wheel, checked to start (skips the test, or
    fails it in CI, when it cannot: ecospy missing, or Debian's libtbb12)."""
    ecospy = need_module("ecospy", "; pip install ecospy")
    exe = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not exe.is_file():
        unavailable(f"the ecospy wheel has no {exe}")
    if not os.access(exe, os.X_OK):
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)  # wheel drops it
    probe = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    if probe.returncode != 0:
        unavailable(f"ecos does not start ({probe.stderr.strip()[-300:]}); it needs Debian's "
                    "libtbb12: apt-get install libtbb12")
    return exe


def test_ecos_cli_20_runs(fmu, reals, ref, tmp_path):
    """ecos writes its CSV with 6 decimals (%f): the numbers are checked to that print
    precision (5e-7 absolute), not to 1e-12; the rows are the values at each step's start,
    so it runs one step more to print t = STEPS * DT."""
    exe = ecos_binary()
    shutil.copy(fmu, tmp_path / "CatheterVessel.fmu")
    cmd = ["env", "-i", "PATH=/usr/bin:/bin", str(exe), "simulate", "--path",
           "CatheterVessel.fmu", "--stopTime", repr((STEPS + 1) * DT), "--stepSize", repr(DT),
           "--noParallel", "-l", "warn"]

    def parse(p):
        with open(tmp_path / "CatheterVessel.csv", newline="") as f:
            rows = list(csv.reader(f, skipinitialspace=True))
        head = rows[0]
        (row,) = [r for r in rows[1:] if abs(float(r[1]) - STEPS * DT) < 1e-9]
        return {n: float(row[head.index(f"instance::{n}[REAL]")]) for n in reals}
    results = runs(cmd, None, parse, cwd=tmp_path)
    codes = [rc for rc, _, _ in results]
    assert codes == [0] * RUNS, f"ecos: exit codes {codes}"
    for rc, val, err in results:
        bad = [(k, val[k], x) for k, x in ref.items() if not abs(val[k] - x) <= 5e-7 + 1e-12]
        assert not bad, bad[:5]
    assert any(abs(x) > 1e-5 for x in results[0][1].values())
    report("ecos CLI", results, ref, f"{STEPS} steps, every Real output, to its CSV's 6 decimals")


def test_libcosimpy_20_runs(fmu, reals, ref):
    need_module("libcosimpy")
    check(runs([sys.executable, "-c", LIBCOSIM_RUN, str(fmu), json.dumps(list(reals))],
               clean_env(), last_json),
          ref, "libcosimpy")


# ---- the examples (examples/README.md) ---------------------------------------------------
@pytest.fixture(scope="module")
def system_fmus(fmu, drive_fmu, profile_fmu):
    """The three FMUs of the co-simulation system (conftest builds them)."""
    return {"CatheterVessel": fmu, "CatheterDrive": drive_fmu, "InsertionProfile": profile_fmu}


OSP_RUN = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
ex = CosimExecution.from_osp_config_file(sys.argv[1])
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
ok = ex.simulate_until(100_000_000)
idx = {s.name.decode(): s.index for s in ex.slave_infos()}
def val(sim, name):
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx[sim])}
    return obs.last_real_values(idx[sim], [refs[name]])[0]
print(json.dumps({"ok": ok, "t": ex.status().current_time,
                  **{f"{s}.{n}": val(s, n) for s, n in [("catheter", "proximal.x"),
                     ("drive", "x_stage"), ("catheter", "tip.x"), ("drive", "F_load"),
                     ("catheter", "proximal.F_x"), ("profile", "v_command")]}}))
"""


def test_example_osp_system_structure_in_libcosim(system_fmus, tmp_path):
    """examples/OspSystemStructure.xml as shipped (FMUs in ../build), 0.1 s: the stage
    moves the catheter's base and the catheter's force loads the stage."""
    need_module("libcosimpy")
    (tmp_path / "examples").mkdir()
    shutil.copy(ROOT / "examples" / "OspSystemStructure.xml", tmp_path / "examples")
    (tmp_path / "build").mkdir()
    for name, path in system_fmus.items():
        shutil.copy(path, tmp_path / "build" / f"{name}.fmu")
    p = subprocess.run([sys.executable, "-c", OSP_RUN,
                        str(tmp_path / "examples" / "OspSystemStructure.xml")],
                       capture_output=True, text=True, env=clean_env(), timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    r = last_json(p)
    assert r["ok"] and r["t"] == 100_000_000
    assert r["profile.v_command"] > 0 and r["catheter.proximal.x"] > 1e-5
    assert abs(r["catheter.proximal.x"] - r["drive.x_stage"]) < 2 * 1e-3 * 1e-3  # one step
    assert r["drive.F_load"] > 0 and r["drive.F_load"] == pytest.approx(r["catheter.proximal.F_x"], rel=0.1)


def test_example_ssp_in_the_ecos_cli(system_fmus, tmp_path):
    """The ecos/SSP form (examples/run_ecos.sh: the harness's SSP, ecos simulate), in a
    bare environment: the coupled system runs and the catheter's base follows the stage."""
    exe = ecos_binary()
    from harness.cosim.ssp import CATHETER_OVERRIDES, build_ssp
    ssp = build_ssp(tmp_path / "CatheterCosim.ssp", fmus=system_fmus,
                    overrides=CATHETER_OVERRIDES)
    p = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", str(exe), "simulate", "--path",
                        str(ssp), "--stopTime", "0.101", "--stepSize", "0.001", "--noParallel",
                        "-l", "warn"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    with open(tmp_path / "CatheterCosim.csv", newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    head = rows[0]
    (row,) = [r for r in rows[1:] if abs(float(r[1]) - 0.1) < 1e-9]
    x_base = float(row[head.index("catheter::proximal.x[REAL]")])
    x_stage = float(row[head.index("drive::x_stage[REAL]")])
    assert x_base > 1e-5 and abs(x_base - x_stage) <= 2e-6 + 1e-6   # one step, 6 decimals
