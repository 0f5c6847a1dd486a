"""Adversarial calls from C hosts (tests/c_host/fmi2_calls.c, two_threads.c) into the
FMU's C layer (fmu_src/binary), each case with the status FMI 2.0 asks for, in fresh
processes under `env -i` (no Python loaded: the FMU finds and starts its own). The cases
and numbers are in docs/reliability.md ("The C layer against hostile hosts")."""
import json
import os
import shutil
import subprocess
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmu_util import built_target

pytestmark = pytest.mark.fmu

HOSTS = Path(__file__).parent / "c_host"
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
ENV = {"PATH": "/usr/bin:/bin"}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """The C hosts, compiled once (cc, FMI headers from fmpy)."""
    import fmpy
    cc = shutil.which("cc") or pytest.skip("no C compiler (cc)")
    out = tmp_path_factory.mktemp("hosts")
    inc = Path(fmpy.__file__).parent / "c-code"
    for name, libs in (("fmi2_calls", ["-ldl", "-lm"]), ("two_threads", ["-ldl", "-lpthread"])):
        subprocess.run([cc, "-O2", "-Wall", "-o", str(out / name), str(HOSTS / f"{name}.c"),
                        f"-I{inc}", *libs], check=True)
    return out


class Unzipped:
    """An FMU unzipped: dir, model identifier, GUID."""

    def __init__(self, fmu: Path, dest: Path):
        with zipfile.ZipFile(fmu) as z:
            z.extractall(dest)
            import xml.etree.ElementTree as ET
            root = ET.fromstring(z.read("modelDescription.xml"))
        self.dir, self.guid = dest, root.get("guid")
        self.id = root.find("CoSimulation").get("modelIdentifier")

    def copy(self, dest: Path) -> "Unzipped":
        shutil.copytree(self.dir, dest, symlinks=True)
        new = object.__new__(Unzipped)
        new.dir, new.id, new.guid = dest, self.id, self.guid
        return new


def unzip(fmu, tmp_path_factory, name):
    return Unzipped(fmu, tmp_path_factory.mktemp(name) / "fmu")


@pytest.fixture(scope="module")
def vessel(fmu, tmp_path_factory):
    return unzip(fmu, tmp_path_factory, "vessel")


@pytest.fixture(scope="module")
def drive(drive_fmu, tmp_path_factory):
    return unzip(drive_fmu, tmp_path_factory, "drive")


@pytest.fixture(scope="module")
def profile(profile_fmu, tmp_path_factory):
    return unzip(profile_fmu, tmp_path_factory, "profile")


def calls(hosts, u: Unzipped, *args, uri="-", env=None, timeout=120):
    """fmi2_calls: (instantiated, statuses, values, log text)."""
    p = subprocess.run([str(hosts / "fmi2_calls"), os.fsencode(u.dir), u.id, u.guid,
                        os.fsencode(uri) if isinstance(uri, (str, Path)) else uri, *args],
                       capture_output=True, env=env or ENV, timeout=timeout)
    assert p.returncode == 0, p.stderr.decode(errors="replace")
    res = json.loads(p.stdout)
    return res["instantiated"], res["status"], res["values"], p.stderr.decode(errors="replace")


# ---- items 2, 3: step sizes ---------------------------------------------------------------
BAD_H = ["1e15", "1e16", "1e20", "nan", "inf", "-inf", "-1", "0", "10.5"]


@pytest.mark.parametrize("which", ["vessel", "drive", "profile"])
def test_step_sizes_that_would_hang_or_overflow_are_errors(hosts, which, request):
    """h = 1e15 hung (10^18 sub-steps), 1e16 / 1e20 overflowed the sub-step count and
    took one giant step with OK; NaN, inf, <= 0 and more than MAX_STEP_SIZE (10 s):
    fmi2Error naming communicationStepSize, nothing done: the next 1 ms step is OK from
    t = 0 and the time is 1 ms."""
    u = request.getfixturevalue(which)
    inst, st, vals, log = calls(hosts, u, "setup:0", "init",
                                *[f"step:0:{h}" for h in BAD_H], "step:0:0.001", "time")
    assert inst == 1
    assert st == [OK, OK] + [ERROR] * len(BAD_H) + [OK, OK]
    assert vals == [0.001]
    assert log.count("communicationStepSize") >= len(BAD_H)
    assert "at most 10 s" in log


# ---- item 9: communication points, stop time, the polyline's end ------------------------
def test_a_communication_point_off_the_fmu_time_is_an_error(hosts, vessel):
    """NaN, inf, -1, 1e6, backwards and ahead (the FMU at 1 ms): fmi2Error (as
    Reference-FMUs), the time unchanged; the right point then steps OK."""
    inst, st, vals, log = calls(hosts, vessel, "setup:0", "init", "step:0:0.001",
                                *[f"step:{t}:0.001" for t in ("nan", "inf", "-1", "1e6", "0",
                                                              "0.002")],
                                "time", "step:0.001:0.001", "time")
    assert st == [OK, OK, OK] + [ERROR] * 6 + [OK, OK, OK]
    assert vals == [0.001, 0.002]
    assert log.count("currentCommunicationPoint must be the FMU's time") == 6


def test_a_step_past_the_stop_time_is_an_error(hosts, vessel):
    """stopTimeDefined, stopTime = 2 ms, five 1 ms steps: OK, OK, then fmi2Error (FMI 2.0
    §2.1.6), the time stays 2 ms."""
    inst, st, vals, log = calls(hosts, vessel, "setup:0:0.002", "init",
                                *["step:now:0.001"] * 5, "time")
    assert st == [OK, OK, OK, OK, ERROR, ERROR, ERROR, OK]
    assert vals == [0.002]
    assert log.count("past stopTime") == 3


@pytest.fixture(scope="module")
def polyline(tmp_path_factory):
    return unzip(built_target("--vessel", "models/vessels/short_bends.csv"), tmp_path_factory,
                 "polyline")


def test_a_polyline_run_past_its_last_point_returns_warning(hosts, polyline):
    """v_proximal = 0.1 m/s (its declared max) through short_bends.csv (16 mm): the step
    where the tip first passes the centerline's last point (t = 0.139 s) returns
    fmi2Warning (it was OK with the warning only logged); the steps before and after are OK.
    (Through tortuous.csv the base, which moves along x only, leaves the vessel at its first
    bend first: the validity guard refuses that step, Discard, at t = 0.524 s.)"""
    inst, st, vals, log = calls(hosts, polyline, "setup:0", "init", "set:0=0.1",
                                "steps:100:0.001", "steps:100:0.001", "steps:100:0.001")
    assert st == [OK, OK, OK, OK, WARNING, OK]
    assert log.count("past the end of the modelled vessel centerline") == 1


# ---- item 10: resource locations ----------------------------------------------------------
def test_resource_uris_case_insensitive_and_exact(hosts, vessel):
    """Accepted: FILE://, file://LOCALHOST/, File:/ (RFC 3986: scheme and host
    case-insensitive), a percent-encoded letter in a URI. Refused with fmi2Instantiate =
    NULL and a message: another host; %00 (it cut the path short); a plain path with %6F
    (not decoded: that folder does not exist); a 5 KB URI naming no folder (it was cut
    to an existing prefix)."""
    d = str(vessel.dir)
    good = [f"FILE://{d}/resources", f"file://LOCALHOST{d}/resources", f"File:{d}/resources",
            f"file://{d}/res%6Furces"]
    for uri in good:
        assert calls(hosts, vessel, uri=uri)[0] == 1, uri
    bad = {f"file://host{d}/resources": "host other than localhost",
           f"file://{d}/resources%00/x": "%00",
           f"{d}/res%6Furces": "does not exist",
           f"file://{d}/resources/" + "a" * 5000: "longer than"}
    for uri, why in bad.items():
        inst, _, _, log = calls(hosts, vessel, uri=uri)
        assert inst == 0 and why in log, (uri[:80], log[-300:])


def test_a_folder_name_that_is_not_utf8_runs(hosts, vessel, tmp_path):
    """An unzip folder named b'lat\\xe9in1' (Latin-1): refused before with a
    UnicodeDecodeError and a "needs the packages" hint; as a plain path and as a
    percent-encoded URI it instantiates and steps OK."""
    latin = vessel.copy(Path(os.fsdecode(os.fsencode(str(tmp_path)) + b"/lat\xe9in1")))
    for uri in (os.fsencode(str(latin.dir)) + b"/resources",
                b"file://" + os.fsencode(str(tmp_path)) + b"/lat%E9in1/resources"):
        inst, st, _, log = calls(hosts, latin, "setup:0", "init", "step:0:0.001", uri=uri)
        assert (inst, st) == (1, [OK, OK, OK]), log


# ---- item 11: another build's resources ---------------------------------------------------
def test_another_builds_resources_are_refused_naming_both_guids(hosts, fmu5, vessel,
                                                                tmp_path_factory):
    """The 5-link binary and GUID with the 20-link build's resources ran 20 links behind
    the 5-link variable table: refused, naming both GUIDs."""
    five = unzip(fmu5, tmp_path_factory, "five")
    inst, _, _, log = calls(hosts, five, uri=f"file://{vessel.dir}/resources")
    assert inst == 0
    assert five.guid in log and vessel.guid in log


# ---- item 12: log categories, a private Python --------------------------------------------
def test_unknown_log_categories_are_errors(hosts, vessel):
    """Declared categories (logAll, logStatusError, logStatusWarning): OK; logEvents (a
    standard one this FMU does not declare) and a made-up one: fmi2Error naming it."""
    inst, st, _, log = calls(hosts, vessel, "log:logAll", "log:logStatusError,logStatusWarning",
                             "log:logEvents", "log:logAll,bogusCategory")
    assert st == [OK, OK, ERROR, ERROR]
    assert "unknown log category logEvents" in log and "unknown log category bogusCategory" in log


def runtime(u: Unzipped) -> dict:
    lines = (u.dir / "resources" / "python_runtime.txt").read_text().splitlines()
    return dict(ln.split("=", 1) for ln in lines if not ln.startswith("path="))


def test_a_python_loaded_privately_by_the_host_is_detected(hosts, vessel):
    """A host that loaded a libpython RTLD_LOCAL (invisible to the FMU): a second Python
    started beside it aborted the host later; now fmi2Instantiate refuses, naming it."""
    lib = runtime(vessel)["libpython"]
    inst, _, _, log = calls(hosts, vessel, env={**ENV, "PRELOAD_LOCAL": lib})
    assert inst == 0
    assert "loaded privately" in log and lib in log


# ---- issue 25 item 7: which Python, said whole ---------------------------------------------
def test_a_host_of_another_python_gets_the_whole_sentence(vessel):
    """A host of another Python (3.12 here, through ctypes): the refusal was cut
    mid-sentence ("runs Python 3.12.1 (main, May  9. Rebuild"); now it names the version
    and ends with what to do."""
    import glob
    import sys
    def version(py):   # "" where it does not run (a pyenv shim of an unset version)
        return subprocess.run([py, "-c", "import platform; print(platform.python_version())"],
                              capture_output=True, text=True).stdout.strip()
    others = [(p, version(p)) for m in (12, 13, 10) if m != sys.version_info[1]
              for p in [*sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/3.{m}.*/bin/python"))),
                        shutil.which(f"python3.{m}")] if p]
    others = [(p, v) for p, v in others if v]
    if not others:
        pytest.skip("no Python of another minor version on this machine")
    py, version = others[0]
    code = f'''
import ctypes
lib = ctypes.CDLL({str(vessel.dir / "binaries/linux64" / (vessel.id + ".so"))!r})
LOG = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                       ctypes.c_char_p)
msgs = []
logger = LOG(lambda env, name, st, cat, msg: msgs.append(msg.decode()))
class CB(ctypes.Structure):
    _fields_ = [("logger", LOG), ("alloc", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("env", ctypes.c_void_p)]
lib.fmi2Instantiate.restype = ctypes.c_void_p
cb = CB(logger, None, None, None, None)
c = lib.fmi2Instantiate(b"x", 1, {vessel.guid.encode()!r}, None, ctypes.byref(cb), 0, 0)
print(c is None)
print(msgs[-1])
'''
    p = subprocess.run([py, "-c", code], capture_output=True, text=True, timeout=60)
    null, msg = p.stdout.splitlines()[:2]
    assert null == "True"
    assert f"runs Python {version}:" in msg and msg.endswith("rebuild the FMU with that Python"), msg


def test_with_the_build_python_gone_python3_on_path_is_used_with_a_warning(hosts, vessel,
                                                                           tmp_path):
    """The build venv's python gone (its base libpython still there): the FMU silently ran
    on the base interpreter without the venv's packages. Now it takes python3 on PATH and
    says so as an fmi2Warning through the FMI logger."""
    gone = vessel.copy(tmp_path / "gone")
    rt = gone.dir / "resources" / "python_runtime.txt"
    rt.write_text(rt.read_text().replace(f"executable={runtime(vessel)['executable']}",
                                         f"executable={tmp_path}/venv-gone/bin/python"))
    venv = str(Path(runtime(vessel)["executable"]).parent)
    inst, st, _, log = calls(hosts, gone, "setup:0", "init", "step:0:0.001",
                             env={"PATH": f"{venv}:/usr/bin:/bin"})
    assert (inst, st) == (1, [OK, OK, OK]), log
    assert "[status 1]" in log and f"{tmp_path}/venv-gone/bin/python) is gone" in log
    assert "running on python3 from PATH" in log


# ---- item 1 and one instance from two threads ---------------------------------------------
def start_two(hosts, a: Unzipped, b: Unzipped) -> dict:
    p = subprocess.run([str(hosts / "two_threads"), "start", str(a.dir), a.id, a.guid,
                        str(b.dir), b.id, b.guid, "5", "0.001"],
                       capture_output=True, text=True, env=ENV, timeout=300)
    return {"rc": p.returncode, "out": p.stdout.strip(), "err": p.stderr[-500:]}


@pytest.mark.slow
def test_two_builds_started_from_two_threads_at_once(hosts, vessel, drive, tmp_path):
    """The process's first fmi2Instantiate into the vessel and the drive FMU (each .so its
    own copy of the layer, RTLD_LOCAL) from two threads released together: SIGSEGV or
    abort in 25 of 28 fresh processes before (two Py_InitializeFromConfig at once); now
    all 20 instantiate, initialize and step OK; and so do 20 of two unzips of one FMU."""
    twin = vessel.copy(tmp_path / "twin")
    want = '{"status": [[1, 0, 0, 0, 0], [1, 0, 0, 0, 0]]}'
    for a, b in ((vessel, drive), (vessel, twin)):
        with ThreadPoolExecutor(2) as ex:
            runs = list(ex.map(lambda _: start_two(hosts, a, b), range(20)))
        bad = [r for r in runs if r["rc"] != 0 or r["out"] != want]
        assert not bad, f"{len(bad)} of 20 failed, first: {bad[0]}"


@pytest.mark.parametrize("native", ["1", "0"])
def test_one_instance_stepped_from_two_threads_is_serialised(hosts, vessel, native):
    """Two threads each read fmi2LastSuccessfulTime t and call fmi2DoStep(t, 1 ms), 150
    times (FMI forbids calling one instance from two threads): every call is OK, or
    fmi2Error when the other thread stepped in between (its t is no longer the FMU's);
    the final time is exactly the OK steps' sum, as if one after the other. Native steps
    and every step through Python (CATHETER_FMU_NATIVE=0). Without the instance lock, on
    the Python path: 50 to 221 of 300 calls Discard and the time ahead of the OK steps'
    sum (0.227 s for 79 OK steps), in 3 of 3 runs."""
    p = subprocess.run([str(hosts / "two_threads"), "share", str(vessel.dir), vessel.id,
                        vessel.guid, "150", "0.001"], capture_output=True, text=True,
                       env={**ENV, "CATHETER_FMU_NATIVE": native}, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout)
    assert r["ok"] + r["error"] == 300 and r["other"] == 0
    assert r["ok"] >= 150
    assert r["time"] == r["expected"]
