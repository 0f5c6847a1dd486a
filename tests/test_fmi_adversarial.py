"""What an ordinary (or careless) FMI host can do to the FMU's binary layer, each case with
the status FMI 2.0 asks for, the instance unharmed afterwards (issue 11). The calls go
straight to binaries/linux64/CatheterVessel.so through ctypes (NULL pointers, bad bytes,
odd URIs: things fmpy would not pass), in one child process per group; a crash would show
as a child without a result."""
import json
import math

import pytest

from fmu_util import run_py
from harness.reliability import record   # no-op unless `python -m harness reliability`

OK, WARNING, DISCARD, ERROR, FATAL = range(5)

PRELUDE = r'''
import ctypes as C, json, math, os, shutil, tempfile, zipfile
from fmpy import read_model_description
from fmu_util import emit
FMU = {fmu!r}
md = read_model_description(FMU)
VR = {{v.name: v.valueReference for v in md.modelVariables}}
def unzip(dest):
    with zipfile.ZipFile(FMU) as z:
        z.extractall(dest)
    return dest
DIR = unzip(tempfile.mkdtemp(prefix="adv_"))
lib = C.CDLL(os.path.join(DIR, "binaries", "linux64", md.coSimulation.modelIdentifier + ".so"))
LOG = []
LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p)
@LOGGER
def logger(env, name, status, cat, msg):
    LOG.append((status, (msg or b"").decode("utf-8", "replace")))
class CB(C.Structure):
    _fields_ = [("logger", LOGGER), ("alloc", C.c_void_p), ("free", C.c_void_p),
                ("step", C.c_void_p), ("env", C.c_void_p)]
libc = C.CDLL(None)
cb = CB(logger, C.cast(libc.calloc, C.c_void_p), C.cast(libc.free, C.c_void_p), None, None)
lib.fmi2Instantiate.restype = C.c_void_p
lib.fmi2Instantiate.argtypes = [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, C.c_void_p, C.c_int, C.c_int]
for f in ("SetupExperiment", "EnterInitializationMode", "ExitInitializationMode", "DoStep",
          "Terminate", "Reset", "GetReal", "SetReal", "GetInteger", "SetInteger",
          "SetString", "GetFMUstate", "SetFMUstate", "FreeFMUstate",
          "SerializedFMUstateSize", "SerializeFMUstate", "DeSerializeFMUstate",
          "GetBooleanStatus", "GetRealStatus", "CancelStep"):
    getattr(lib, "fmi2" + f).restype = C.c_int
lib.fmi2SetupExperiment.argtypes = [C.c_void_p, C.c_int, C.c_double, C.c_double, C.c_int, C.c_double]
lib.fmi2DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, C.c_int]
for f in ("EnterInitializationMode", "ExitInitializationMode", "Terminate", "Reset",
          "CancelStep"):
    getattr(lib, "fmi2" + f).argtypes = [C.c_void_p]
lib.fmi2FreeInstance.argtypes = [C.c_void_p]
for f in ("GetReal", "SetReal", "GetInteger", "SetInteger", "SetString"):
    getattr(lib, "fmi2" + f).argtypes = [C.c_void_p, C.c_void_p, C.c_size_t, C.c_void_p]
for f in ("GetFMUstate", "FreeFMUstate"):
    getattr(lib, "fmi2" + f).argtypes = [C.c_void_p, C.c_void_p]
lib.fmi2SetFMUstate.argtypes = [C.c_void_p, C.c_void_p]
lib.fmi2SerializedFMUstateSize.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(C.c_size_t)]
lib.fmi2SerializeFMUstate.argtypes = [C.c_void_p, C.c_void_p, C.c_char_p, C.c_size_t]
lib.fmi2DeSerializeFMUstate.argtypes = [C.c_void_p, C.c_char_p, C.c_size_t, C.c_void_p]
lib.fmi2GetBooleanStatus.argtypes = [C.c_void_p, C.c_int, C.POINTER(C.c_int)]
lib.fmi2GetRealStatus.argtypes = [C.c_void_p, C.c_int, C.POINTER(C.c_double)]
def uri(path):
    return "file://" + path
def new(name=b"adv", res=None, guid=None):
    r = uri(os.path.join(DIR, "resources")) if res is None else res
    return lib.fmi2Instantiate(name, 1, (guid or md.guid).encode(), r if isinstance(r, bytes) or r is None else r.encode(),
                               C.byref(cb), 0, 0)
def vrs(*names):
    return (C.c_uint * len(names))(*[VR[n] for n in names])
def get(c, *names):
    out = (C.c_double * len(names))()
    st = lib.fmi2GetReal(c, vrs(*names), len(names), out)
    return st, list(out)
def set_(c, name, x):
    return lib.fmi2SetReal(c, vrs(name), 1, (C.c_double * 1)(x))
def init(c, start=()):
    s = [lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), lib.fmi2EnterInitializationMode(c)]
    s += [set_(c, n, x) for n, x in start]
    s.append(lib.fmi2ExitInitializationMode(c))
    return s
def last():
    return LOG[-1][1] if LOG else ""
'''


def child(fmu, body):
    return run_py(PRELUDE.format(fmu=str(fmu)) + body)


def test_call_sequences_follow_the_state_machine(fmu):
    r = child(fmu, r'''
r = {}
c = new()
r["step_before_init"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
r["get_instantiated"] = get(c, "tip.x")[0]
r["msg_step"] = "not allowed in state Instantiated" in LOG[0][1]
r["init"] = init(c)
r["exit_twice"] = lib.fmi2ExitInitializationMode(c)
r["setup_after_init"] = lib.fmi2SetupExperiment(c, 0, 0.0, 0.5, 0, 0.0)
r["fixed_after_init"] = set_(c, "vessel.R_v", 7e-4)
r["R_v"] = get(c, "vessel.R_v")[1][0]
r["steps"] = [lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1) for k in range(3)]
x3 = get(c, "tip.x")
r["terminate"] = lib.fmi2Terminate(c)
r["step_after_terminate"] = lib.fmi2DoStep(c, 3e-3, 1e-3, 1)
r["set_after_terminate"] = set_(c, "v_proximal", 2e-3)
r["get_after_terminate"] = get(c, "tip.x") == x3
st = C.c_void_p()
r["state_after_terminate"] = lib.fmi2GetFMUstate(c, C.byref(st))
r["free_state"] = lib.fmi2FreeFMUstate(c, C.byref(st))
r["reset"] = lib.fmi2Reset(c)
r["init_again"] = init(c)
r["step_again"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
r["cancel"] = lib.fmi2CancelStep(c)
lib.fmi2FreeInstance(c)
r["n_errors"] = sum(s >= 3 for s, m in LOG)
emit(r)
''')
    assert r["step_before_init"] == ERROR and r["msg_step"]
    assert r["get_instantiated"] == ERROR
    assert r["init"] == [OK, OK, OK]
    assert r["exit_twice"] == ERROR and r["setup_after_init"] == ERROR
    assert r["fixed_after_init"] == ERROR and r["R_v"] == 5e-4   # unchanged
    assert r["steps"] == [OK] * 3
    assert r["terminate"] == OK
    assert r["step_after_terminate"] == ERROR and r["set_after_terminate"] == ERROR
    assert r["get_after_terminate"] and r["state_after_terminate"] == OK
    assert r["free_state"] == OK and r["reset"] == OK
    assert r["init_again"] == [OK, OK, OK] and r["step_again"] == OK
    assert r["cancel"] == ERROR
    record("adversarial:call sequence", {
        "doStep before initialization": r["step_before_init"],
        "getReal in Instantiated": r["get_instantiated"],
        "second exitInitializationMode": r["exit_twice"],
        "setupExperiment after initialization": r["setup_after_init"],
        "fixed parameter set after initialization": r["fixed_after_init"],
        "doStep after terminate": r["step_after_terminate"],
        "setReal after terminate": r["set_after_terminate"],
        "getFMUstate after terminate": r["state_after_terminate"],
        "reset after terminate, then a new run": r["step_again"], "cancelStep": r["cancel"]})


def test_bad_arguments(fmu):
    r = child(fmu, r'''
r = {}
r["null_callbacks"] = lib.fmi2Instantiate(b"x", 1, md.guid.encode(), None, None, 0, 0)
r["bad_guid"] = new(guid="{00000000-0000-0000-0000-000000000000}")
r["me_type"] = lib.fmi2Instantiate(b"x", 0, md.guid.encode(), None, C.byref(cb), 0, 0)
r["empty_name"] = new(name=b"")
r["no_such_folder"] = new(res="file:///no/such/folder")
c = new(name=b"\xff\xfe not utf-8 \xc3")                     # a name that is not UTF-8
r["non_utf8_name"] = bool(c)
r["init"] = init(c)
r["vr_out_of_range"] = get(c, "tip.x")[0], lib.fmi2GetReal(c, (C.c_uint * 1)(10 ** 6), 1, (C.c_double * 1)())
r["msg_range"] = last()
r["wrong_type"] = lib.fmi2GetInteger(c, vrs("tip.x"), 1, (C.c_int * 1)())
r["msg_type"] = last()
r["set_output"] = set_(c, "tip.x", 1.0)
r["set_constant"] = lib.fmi2SetInteger(c, vrs("catheter.n_links"), 1, (C.c_int * 1)(7))
r["null_vr"] = lib.fmi2GetReal(c, None, 1, (C.c_double * 1)())
r["null_value"] = lib.fmi2SetReal(c, vrs("v_proximal"), 1, None)
r["zero_refs"] = lib.fmi2GetReal(c, None, 0, None)
r["set_string"] = lib.fmi2SetString(c, vrs("v_proximal"), 1, (C.c_char_p * 1)(b"x"))
r["null_state_ptr"] = lib.fmi2GetFMUstate(c, None)
r["null_instance"] = lib.fmi2DoStep(None, 0.0, 1e-3, 1)
r["still_steps"] = [lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1) for k in range(2)]
r["tip"] = get(c, "tip.x")
lib.fmi2FreeInstance(c)
lib.fmi2FreeInstance(None)
emit(r)
''')
    for k in ("null_callbacks", "bad_guid", "me_type", "empty_name", "no_such_folder"):
        assert r[k] is None, k                   # fmi2Instantiate: NULL, never a crash
    assert r["non_utf8_name"] and r["init"] == [OK, OK, OK]
    assert r["vr_out_of_range"] == [OK, ERROR] and "no variable has value reference 1000000" in r["msg_range"]
    assert r["wrong_type"] == ERROR and "tip.x, a Real" in r["msg_type"]
    for k in ("set_output", "set_constant", "null_vr", "null_value", "set_string",
              "null_state_ptr", "null_instance"):
        assert r[k] == ERROR, k
    assert r["zero_refs"] == OK
    assert r["still_steps"] == [OK, OK] and r["tip"][0] == OK and math.isfinite(r["tip"][1][0])
    record("adversarial:arguments", {
        **{f"fmi2Instantiate {k.replace('_', ' ')}": None for k in
           ("null_callbacks", "bad_guid", "me_type", "empty_name", "no_such_folder")},
        "instance name not UTF-8 (runs)": OK, "value reference out of range": ERROR,
        "value reference of another type": r["wrong_type"], "set an output": r["set_output"],
        "set a constant": r["set_constant"], "NULL value references": r["null_vr"],
        "NULL values": r["null_value"], "fmi2SetString": r["set_string"],
        "NULL FMU state pointer": r["null_state_ptr"], "NULL instance": r["null_instance"]})


def test_resource_locations(fmu, tmp_path):
    """Every form FMI 2 allows, into an unzip folder with a space, non-ASCII and #%[ in
    its name; none: ../../resources beside the binary."""
    r = child(fmu, r'''
import urllib.parse
odd = unzip(os.path.join(tempfile.mkdtemp(), "d ir é #%[x"))
res = os.path.join(odd, "resources")
lib2 = C.CDLL(os.path.join(odd, "binaries", "linux64", "CatheterVessel.so"))
lib2.fmi2Instantiate.restype = C.c_void_p
lib2.fmi2Instantiate.argtypes = lib.fmi2Instantiate.argtypes
q = urllib.parse.quote(res)
forms = {"file:///": "file://" + q, "file:/": "file:" + q, "localhost": "file://localhost" + q,
         "raw": "file://" + res, "none": None, "empty": ""}
r = {}
for k, u in forms.items():
    c = lib2.fmi2Instantiate(k.encode(), 1, md.guid.encode(), None if u is None else u.encode(), C.byref(cb), 0, 0)
    r[k] = bool(c)
    if c:
        lib2.fmi2FreeInstance.argtypes = [C.c_void_p]
        lib2.fmi2FreeInstance(c)
r["other_host"] = bool(lib2.fmi2Instantiate(b"h", 1, md.guid.encode(), b"file://elsewhere" + q.encode(), C.byref(cb), 0, 0))
r["msg"] = last()
emit(r)
''')
    assert {k: r[k] for k in ("file:///", "file:/", "localhost", "raw", "none", "empty")} == \
        dict.fromkeys(("file:///", "file:/", "localhost", "raw", "none", "empty"), True)
    assert r["other_host"] is False
    record("adversarial:resource location", {
        "file:///, file:/, file://localhost/, percent-encoded, non-ASCII and #%[ in the "
        "folder, none (beside the binary)": OK, "file://otherhost/...": None})


def test_log_text_is_data_not_a_format(fmu):
    """A message with %s and %n goes to the host as the argument of "%s"."""
    r = child(fmu, r'''
got = []
VLOG = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, C.c_void_p)
@VLOG
def vlogger(env, name, status, cat, fmt, arg):   # arg: the first vararg, if any
    got.append((fmt, C.string_at(arg) if fmt == b"%s" else None))
class CB2(C.Structure):
    _fields_ = [("logger", VLOG), ("alloc", C.c_void_p), ("free", C.c_void_p),
                ("step", C.c_void_p), ("env", C.c_void_p)]
cb2 = CB2(vlogger, cb.alloc, cb.free, None, None)
c = lib.fmi2Instantiate(b"%s%n%s", 1, md.guid.encode(), uri(os.path.join(DIR, "resources")).encode(), C.byref(cb2), 0, 0)
init(c)
set_(c, "v_proximal", float("nan"))          # the error names the value: 'nan'
lib.fmi2DoStep(c, 0.0, float("nan"), 1)     # h = nan: its message has no %
bad = (C.c_uint * 1)(999)
lib.fmi2GetReal(c, bad, 1, (C.c_double * 1)())
emit([[f.decode("utf-8", "replace"), a.decode("utf-8", "replace") if a else None] for f, a in got])
''')
    assert r, "no message"
    for fmt, arg in r:
        assert "%" not in fmt or fmt == "%s", fmt       # never a message as the format
    assert any("communicationStepSize" in (f or "") + (a or "") for f, a in r)
    record("adversarial:logging", {"%s%n%s in the instance name and messages (vfprintf "
                                   "logger: the text is an argument of \"%s\")": OK})


def test_states_refused_with_error(fmu, fmu5):
    """Bad states: fmi2Error (not OK), the instance unchanged; a reused state does not
    leak; lastSuccessfulTime and fmi2Terminated."""
    other = run_py(PRELUDE.format(fmu=str(fmu5)) + r'''
c = new(); init(c); lib.fmi2DoStep(c, 0.0, 1e-3, 1)
st = C.c_void_p(); lib.fmi2GetFMUstate(c, C.byref(st))
n = C.c_size_t(); lib.fmi2SerializedFMUstateSize(c, st, C.byref(n))
buf = C.create_string_buffer(n.value); lib.fmi2SerializeFMUstate(c, st, buf, n.value)
emit(buf.raw.hex())
''')
    r = child(fmu, r'''
import resource, random
r = {}
c = new(); init(c, [("vessel.K_v", 1e6)])
for k in range(5):
    lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1)
before = get(c, "tip.x", "tip.y")
st = C.c_void_p(); lib.fmi2GetFMUstate(c, C.byref(st))
n = C.c_size_t(); r["size"] = lib.fmi2SerializedFMUstateSize(c, st, C.byref(n))
r["bytes"] = n.value
good = C.create_string_buffer(n.value); lib.fmi2SerializeFMUstate(c, st, good, n.value)
good = good.raw
r["small_buffer"] = lib.fmi2SerializeFMUstate(c, st, C.create_string_buffer(10), 10)
random.seed(1)
blobs = {"empty": b"", "truncated": good[: len(good) // 2], "random": bytes(random.randrange(256) for _ in range(4000)),
         "five_links": bytes.fromhex(OTHER), "big": good + b"\0" * 1000,
         "flipped_magic": b"X" + good[1:], "huge": b"\0" * (65 << 20)}
tail = good.rfind(b"t")
r["deser"] = {}
for k, b in blobs.items():
    out = C.c_void_p()
    r["deser"][k] = lib.fmi2DeSerializeFMUstate(c, b, len(b), C.byref(out))
r["unchanged"] = get(c, "tip.x", "tip.y") == before
# a state with a non-finite value: the time field replaced by NaN in the JSON head
nan_blob = good.replace(b'"time": ', b'"time": NaN, "x": ', 1)
out = C.c_void_p()
r["deser_nan"] = lib.fmi2DeSerializeFMUstate(c, nan_blob, len(nan_blob), C.byref(out))
r["set_foreign_pointer"] = lib.fmi2SetFMUstate(c, C.c_void_p(12345))
r["free_foreign_pointer"] = lib.fmi2FreeFMUstate(c, C.byref(C.c_void_p(12345)))
# good round trip
out = C.c_void_p()
r["deser_good"] = lib.fmi2DeSerializeFMUstate(c, good, len(good), C.byref(out))
lib.fmi2DoStep(c, 5e-3, 1e-3, 1)
r["set_good"] = lib.fmi2SetFMUstate(c, out)
r["restored"] = get(c, "tip.x", "tip.y") == before
t = C.c_double(); r["last_time"] = (lib.fmi2GetRealStatus(c, 2, C.byref(t)), t.value)
# reusing one state: no growth
rss = []
for k in range(3000):
    lib.fmi2GetFMUstate(c, C.byref(st))
    if k in (500, 2999):
        rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
r["rss_growth_kb"] = rss[1] - rss[0]
# discard is recoverable: fmi2Terminated false; lastSuccessfulTime after reset
set_(c, "vessel.K_v", -1.0)
r["discard"] = lib.fmi2DoStep(c, 5e-3, 1e-3, 1)
term = C.c_int(7); r["terminated"] = (lib.fmi2GetBooleanStatus(c, 3, C.byref(term)), term.value)
set_(c, "vessel.K_v", 1e6)
r["after_discard"] = lib.fmi2DoStep(c, 5e-3, 1e-3, 1)
lib.fmi2Reset(c); init(c)
t = C.c_double(5.0); r["last_time_reset"] = (lib.fmi2GetRealStatus(c, 2, C.byref(t)), t.value)
lib.fmi2FreeInstance(c)
emit(r)
'''.replace("OTHER", repr(other)))
    assert r["size"] == OK and 0 < r["bytes"] < 20_000
    assert r["small_buffer"] == ERROR
    assert r["deser"] == dict.fromkeys(r["deser"], ERROR), r["deser"]
    assert r["deser_nan"] == ERROR and r["unchanged"]
    assert r["set_foreign_pointer"] == ERROR and r["free_foreign_pointer"] == ERROR
    assert r["deser_good"] == OK and r["set_good"] == OK and r["restored"]
    assert r["last_time"] == [OK, pytest.approx(5e-3)]
    assert r["rss_growth_kb"] < 500, r["rss_growth_kb"]      # was ~1.1 KB per call
    assert r["discard"] == DISCARD and r["terminated"] == [OK, 0]
    assert r["after_discard"] == OK
    assert r["last_time_reset"] == [OK, 0.0]
    record("adversarial:FMU state", {
        **{f"deserialize {k.replace('_', ' ')}": v for k, v in r["deser"].items()},
        "deserialize a NaN time": r["deser_nan"], "setFMUstate of a foreign pointer":
        r["set_foreign_pointer"], "freeFMUstate of a foreign pointer": r["free_foreign_pointer"],
        "serialize into a too small buffer": r["small_buffer"],
        f"round trip ({r['bytes']} bytes, 20 links)": r["set_good"],
        f"getFMUstate reusing one state 2500 times (RSS growth {r['rss_growth_kb']} KB)": OK,
        "doStep with a bad input": r["discard"],
        "fmi2Terminated after that Discard (false)": r["terminated"][0],
        "lastSuccessfulTime after reset (0)": r["last_time_reset"][0]})


def test_two_builds_run_their_own_code(fmu, fmu5):
    """Two builds in one process: each its own modules (names unique per build)."""
    r = run_py(f'''
from fmu_util import Slave, emit
import sys
a, b = Slave({str(fmu)!r}, instance_name="a"), Slave({str(fmu5)!r}, instance_name="b")
for k in range(3):
    a.step(k * 1e-3, 1e-3); b.step(k * 1e-3, 1e-3)
mods = sorted(m for m in sys.modules if m.startswith("catheter_physics_") and "." not in m)
emit({{"n": [a.get(["catheter.n_links"])["catheter.n_links"], b.get(["catheter.n_links"])["catheter.n_links"]],
       "mods": mods, "files": sorted({{sys.modules[m].__file__.split("/resources/")[0] for m in mods}})}})
''')
    assert r["n"] == [20, 5]
    assert len(r["mods"]) == 2 and len(r["files"]) == 2, r


def test_python_discovery_in_a_bare_host(fmu, tmp_path):
    """The C master under env -i with the recorded Python made unusable: with no python3
    on PATH, and with CATHETER_FMU_PYTHON pointing nowhere, fmi2Instantiate returns NULL
    with a message that says what to do (no crash); CATHETER_FMU_PYTHON pointing at this
    interpreter runs the FMU."""
    import subprocess
    import sys
    from fmpy import read_model_description
    from test_hosts import c_host, unzipped
    exe = c_host(tmp_path)
    unz = unzipped(fmu, tmp_path / "fmu")
    rt = unz / "resources" / "python_runtime.txt"
    rt.write_text("\n".join("libpython=/nonexistent/libpython.so" if ln.startswith("libpython=")
                            else ln for ln in rt.read_text().splitlines()) + "\n")
    guid = read_model_description(str(fmu)).guid
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}

    def host(*env):
        return subprocess.run(["env", "-i", *env, str(exe), str(unz), "CatheterVessel", guid,
                               "3", "0.001", "--", str(vr["tip.x"])],
                              capture_output=True, text=True, timeout=300)
    gone = host("PATH=/nonexistent")
    assert gone.returncode == 3, gone.stderr                # fmi2Instantiate returned NULL
    assert "is gone and python3 on PATH failed" in gone.stderr
    assert "CATHETER_FMU_PYTHON" in gone.stderr
    bad = host("PATH=/nonexistent", "CATHETER_FMU_PYTHON=/nonexistent/python3")
    assert bad.returncode == 3 and "CATHETER_FMU_PYTHON=/nonexistent/python3" in bad.stderr
    # interpreters that answer the FMU's question like another Python would: of another
    # minor version, and without a shared libpython (a shell script stands in for each)
    for name, answer in (("py39", "version=3.9\nlibpython=/usr/lib/libpython3.9.so.1.0\n"),
                         ("static", f"version=3.{sys.version_info.minor}\nlibpython=\n")):
        fake = tmp_path / name
        fake.write_text(f"#!/bin/sh\nprintf '{answer}'\n")
        fake.chmod(0o755)
        r = host("PATH=/nonexistent", f"CATHETER_FMU_PYTHON={fake}")
        assert r.returncode == 3, r.stderr                   # NULL with a message, no crash
        want = ("built for Python 3.%d" % sys.version_info.minor if name == "py39"
                else "has no shared libpython")
        assert want in r.stderr and "CATHETER_FMU_PYTHON" in r.stderr, r.stderr
    ok = host("PATH=/nonexistent", f"CATHETER_FMU_PYTHON={sys.executable}")
    assert ok.returncode == 0, ok.stderr
    assert '"status": [0, 0, 0, 0]' in ok.stdout
    record("adversarial:finding Python", {
        "recorded Python gone, no python3 on PATH (NULL, message)": None,
        "CATHETER_FMU_PYTHON pointing nowhere (NULL, message)": None,
        "CATHETER_FMU_PYTHON pointing at a Python of another minor version (NULL, message)": None,
        "CATHETER_FMU_PYTHON pointing at a Python without a shared libpython (NULL, message)": None,
        "CATHETER_FMU_PYTHON pointing at a Python with the requirements (runs)": OK})


# ---- crafted FMU states, states around initialization and termination, build settings,
# ranges (issue 22 items 5-8, 11, 12; docs/reliability.md "The face"). A crafted state is
# a good serialized state with its JSON head (or its bytes) edited and the lengths
# rewritten, so that only the edited field is wrong.
CRAFT = r'''
import struct
def parse(b):
    n = struct.unpack("<Q", b[8:16])[0]
    return json.loads(b[16:16 + n]), bytearray(b[16 + n:])
def pack(head, body):
    h = json.dumps(head, sort_keys=True).encode()
    return GOOD[:8] + struct.pack("<Q", len(h)) + h + bytes(body)
def state_of(c):
    st = C.c_void_p(); lib.fmi2GetFMUstate(c, C.byref(st))
    n = C.c_size_t(); lib.fmi2SerializedFMUstateSize(c, st, C.byref(n))
    buf = C.create_string_buffer(n.value); lib.fmi2SerializeFMUstate(c, st, buf, n.value)
    lib.fmi2FreeFMUstate(c, C.byref(st))
    return buf.raw
def set_bytes(c, blob):
    """(deserialize status, set status or None, the last error message)"""
    out = C.c_void_p()
    d = lib.fmi2DeSerializeFMUstate(c, blob, len(blob), C.byref(out))
    if d != 0:
        return d, None, last()
    s = lib.fmi2SetFMUstate(c, out)
    lib.fmi2FreeFMUstate(c, C.byref(out))
    return d, s, last()
'''


def test_crafted_states_are_refused_whole(fmu):
    """Items 6 and 7: each crafted state fails on one field; fmi2Error naming the field,
    and the instance truly unchanged: time, inputs, outputs and the stepper's own inputs
    (its next step is bitwise the one it would have taken)."""
    r = child(fmu, CRAFT + r'''
r = {}
c = new(); init(c, [("vessel.K_v", 1e6)])
for k in range(5):
    lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1)
GOOD = state_of(c)
names = ("tip.x", "tip.y", "v_proximal", "vessel.K_v", "joint.q[7]")
before = get(c, *names)
lib.fmi2DoStep(c, 5e-3, 1e-3, 1)
after_step = get(c, *names)
r["back"] = set_bytes(c, GOOD)[:2]    # at 5 ms again: the cases start from here
def craft(edit):
    h, b = parse(GOOD)
    # every crafted state also carries a new time and new inputs: none may stick
    h["time"] = 42.0
    h["values"]["v_proximal"] = 0.0123
    h["values"]["vessel.K_v"] = 7.0
    edit(h, b)
    return pack(h, b)
def put(where, key, x):
    return lambda h, b: h[where].__setitem__(key, x)
def arr_q(fn):
    def edit(h, b):
        o, ln = h["outputs"]["joint.q"]["array"]
        fn(h, b, o, ln)
    return edit
ITEM = {"<f8": 8, "<i8": 8, "<i4": 4, "|i1": 1, "|u1": 1, "|b1": 1}
def model_q_one(h, b):
    # the model state's own joint angles q: 1 element (its codec's head and bytes)
    o, ln = h["model"]
    blob = bytes(b[o:o + ln])
    n = struct.unpack("<I", blob[:4])[0]
    mh = json.loads(blob[4:4 + n])
    pos, parts = 4 + n, []
    for f in mh:
        size = ITEM[f[1]] * math.prod(f[2])
        raw = blob[pos:pos + size]
        pos += size
        if f[0] == "q":
            f[2], raw = [1], raw[:8]
        parts.append(raw)
    mhb = json.dumps(mh).encode()
    new = struct.pack("<I", len(mhb)) + mhb + b"".join(parts)
    b[o:o + ln] = new
    h["model"] = [o, len(new)]
cases = {
    "contact.count": put("outputs", "contact.count", 2 ** 40),
    "tip.x": lambda h, b: h["outputs"].__setitem__("tip.x", {"array": h["outputs"]["joint.q"]["array"]}),
    "friction.law": put("values", "friction.law", 1e300),
    "time nan": lambda h, b: h.__setitem__("time", float("nan")),
    "time inf": lambda h, b: h.__setitem__("time", float("inf")),
    "time -5": lambda h, b: h.__setitem__("time", -5.0),
    "time 1e308": lambda h, b: h.__setitem__("time", 1e308),
    "tip.x nan": put("outputs", "tip.x", float("nan")),
    "tip.x 1e300": put("outputs", "tip.x", 1e300),
    "joint.q nan bytes": arr_q(lambda h, b, o, ln: b.__setitem__(slice(o, o + 8), struct.pack("<d", float("nan")))),
    "joint.q 1 element": arr_q(lambda h, b, o, ln: h["outputs"]["joint.q"].__setitem__("array", [o, 8])),
    "model q 1 element": model_q_one,
}
r["cases"] = {}
for k, edit in cases.items():
    st = set_bytes(c, craft(edit))
    r["cases"][k] = [st[0], st[1], st[2]]
    r.setdefault("unchanged", {})[k] = get(c, *names) == before
r["time_status"] = (lambda t: (lib.fmi2GetRealStatus(c, 2, C.byref(t)), t.value))(C.c_double())
r["step"] = lib.fmi2DoStep(c, 5e-3, 1e-3, 1)
r["step_same"] = get(c, *names) == after_step
# a value past its declared range restores as a set value would be taken: its next step
# is refused naming it (a state the FMU saved with a bad input pending restores as it was)
h, b = parse(GOOD); h["values"]["v_proximal"] = 1e10
r["v_1e10"] = set_bytes(c, pack(h, b))[:2]
r["v_1e10_step"] = (lib.fmi2DoStep(c, 5e-3, 1e-3, 1), last())
r["good"] = set_bytes(c, GOOD)[:2]
r["restored"] = get(c, *names) == before
lib.fmi2FreeInstance(c)
emit(r)
''')
    expect = {"contact.count": "contact.count", "tip.x": "tip.x", "friction.law": "friction.law",
              "time nan": "time", "time inf": "time", "time -5": "time",
              "time 1e308": "time", "tip.x nan": "tip.x", "tip.x 1e300": "tip.x",
              "joint.q nan bytes": "joint.q", "joint.q 1 element": "joint.q",
              "model q 1 element": "q"}
    for k, field in expect.items():
        deser, st, msg = r["cases"][k]
        status = deser if st is None else st
        assert status == ERROR, (k, r["cases"][k])
        assert field in msg, (k, msg)
        assert r["unchanged"][k], k
    assert r["back"] == [OK, OK]
    assert r["time_status"] == [OK, pytest.approx(5e-3)]
    assert r["step"] == OK and r["step_same"]       # the stepper kept its own inputs
    assert r["v_1e10"] == [OK, OK]
    assert r["v_1e10_step"][0] == DISCARD and "v_proximal" in r["v_1e10_step"][1]
    assert r["good"] == [OK, OK] and r["restored"]
    record("adversarial:crafted FMU states", {
        f"setFMUstate of a state with a bad {k} (+ time 42 s, v_proximal, K_v)":
        (v[0] if v[1] is None else v[1]) for k, v in r["cases"].items()} | {
        "doStep after them (bitwise the step before them)": r["step"],
        "doStep after restoring a state whose v_proximal is 1e10": r["v_1e10_step"][0]})


def test_states_around_initialization_and_termination(fmu):
    """Item 8: a running state set after a reset (Instantiated) puts the instance where the
    state was taken (StepComplete, as Reference-FMUs do and fmpy's simulate_fmu(fmu_state=)
    expects): setup/enter/exit are then refused (fmi2Error), never a silent return to
    startTime, and doStep goes on from it, bitwise as the run it came from. After
    fmi2Terminate, setFMUstate is refused (fmi2Error) and the instance stays terminated."""
    r = child(fmu, CRAFT + r'''
r = {}
c = new(); init(c, [("v_proximal", 2e-3)])
for k in range(10):
    lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1)
GOOD = state_of(c)
names = ("tip.x", "tip.y", "joint.q[7]", "v_proximal")
at_10 = get(c, *names)
lib.fmi2DoStep(c, 10e-3, 1e-3, 1)
at_11 = get(c, *names)
r["reset"] = lib.fmi2Reset(c)
r["set_instantiated"] = set_bytes(c, GOOD)[:2]
r["setup"] = lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0)
r["setup_said"] = [s for s, m in LOG if "not allowed in state StepComplete" in m]
r["enter"] = lib.fmi2EnterInitializationMode(c)
r["exit"] = lib.fmi2ExitInitializationMode(c)
r["kept"] = get(c, *names) == at_10
t = C.c_double(); r["time"] = (lib.fmi2GetRealStatus(c, 2, C.byref(t)), t.value)
r["step"] = lib.fmi2DoStep(c, 10e-3, 1e-3, 1)
r["continues"] = get(c, *names) == at_11
r["terminate"] = lib.fmi2Terminate(c)
r["set_terminated"] = set_bytes(c, GOOD)
r["step_terminated"] = lib.fmi2DoStep(c, 11e-3, 1e-3, 1)
r["still_terminated"] = get(c, *names) == at_11
r["reset_again"] = lib.fmi2Reset(c)
r["set_after_reset"] = set_bytes(c, GOOD)[:2]
lib.fmi2FreeInstance(c)
emit(r)
''')
    assert r["reset"] == OK and r["set_instantiated"] == [OK, OK]
    assert r["setup"] == ERROR and r["setup_said"] == [ERROR]
    assert r["enter"] == ERROR and r["exit"] == ERROR and r["kept"]
    assert r["time"] == [OK, pytest.approx(10e-3)]
    assert r["step"] == OK and r["continues"]
    assert r["terminate"] == OK
    assert r["set_terminated"][1] == ERROR and "terminated" in r["set_terminated"][2]
    assert r["step_terminated"] == ERROR and r["still_terminated"]
    assert r["reset_again"] == OK and r["set_after_reset"] == [OK, OK]
    record("adversarial:FMU state and the state machine", {
        "reset, setFMUstate(t = 10 ms): StepComplete, the state kept": r["set_instantiated"][1],
        "setupExperiment / enterInitializationMode over it": r["setup"],
        "doStep from it (bitwise the original run)": r["step"],
        "setFMUstate after fmi2Terminate": r["set_terminated"][1],
        "doStep after that (still terminated)": r["step_terminated"]})


def test_fmpy_simulate_from_a_state(fmu):
    """fmpy's simulate_fmu(fmu_state=...): instantiate, setFMUstate, doStep with no
    initialization calls; the run goes on from the state as the original did."""
    r = run_py(f"""
import fmpy
from fmpy import read_model_description, extract, instantiate_fmu
from fmu_util import emit
FMU = {str(fmu)!r}
md = read_model_description(FMU)
d = extract(FMU)
f = instantiate_fmu(d, md)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
f.setupExperiment(startTime=0.0); f.enterInitializationMode(); f.exitInitializationMode()
for k in range(10):
    f.doStep(k * 1e-3, 1e-3)
blob = f.serializeFMUState(f.getFMUState())
f.doStep(10e-3, 1e-3)
want = f.getReal([vr["tip.x"]])[0]
f.terminate(); f.freeInstance()
res = fmpy.simulate_fmu(FMU, start_time=10e-3, stop_time=11e-3, output_interval=1e-3,
                        fmu_state=blob, output=["tip.x"])
emit([want, float(res["tip.x"][-1])])
""")
    assert r[0] == r[1]


def test_build_settings_missing_or_of_another_build(fmu):
    """Item 11 (the face's side): an instance or a reset whose resources folder has lost
    its build settings, or holds settings that make another variable table than the
    modelDescription beside it, is refused (NULL / fmi2Error) with a message naming the
    folder; a refused reset leaves the old instance running."""
    r = child(fmu, r'''
r = {}
cfg = os.path.join(DIR, "resources", "catheter_vessel_build.json")
c = new(); init(c)
r["step"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
os.rename(cfg, cfg + ".gone")
r["reset_missing"] = lib.fmi2Reset(c)
r["msg_missing"] = last()
r["new_missing"] = new(b"m") is None
r["step_old"] = lib.fmi2DoStep(c, 1e-3, 1e-3, 1)
with open(cfg, "w") as f:
    json.dump({"n_links": 5}, f)
r["reset_other"] = lib.fmi2Reset(c)
r["msg_other"] = last()
r["new_other"] = new(b"o") is None
os.replace(cfg + ".gone", cfg)
r["reset_back"] = lib.fmi2Reset(c)
r["init_back"] = init(c)
lib.fmi2FreeInstance(c)
emit(r)
''')
    res = "resources"
    assert r["step"] == OK
    assert r["reset_missing"] == ERROR and res in r["msg_missing"] \
        and "catheter_vessel_build.json" in r["msg_missing"], r["msg_missing"]
    assert r["new_missing"] and r["step_old"] == OK
    assert r["reset_other"] == ERROR and "modelDescription.xml" in r["msg_other"] \
        and "another build" in r["msg_other"], r["msg_other"]
    assert r["new_other"]
    assert r["reset_back"] == OK and r["init_back"] == [OK] * 3
    record("adversarial:build settings", {
        "fmi2Reset after the build settings are gone": r["reset_missing"],
        "doStep of the old instance after that refused reset": r["step_old"],
        "fmi2Reset with the settings of another build (5 links, a 20-link table)":
        r["reset_other"]})


def test_declared_ranges_are_the_accepted_ones(fmu):
    """Item 12 and issue 24 item 4: a declared bound is the last accepted value and the
    value past it is refused naming the variable (vessel.alpha at the largest double
    below pi/2 and at pi/2; link length at its 1e-6 m minimum and below; v_proximal at
    its 0.1 m/s bound and past it)."""
    r = child(fmu, r'''
r = {}
decl = {v.name: (v.min, v.max) for v in md.modelVariables if v.type == "Real"}
r["alpha"] = decl["vessel.alpha"]
r["link"] = decl["catheter.link_length"]
r["v"] = decl["v_proximal"]
def exit_with(name, x):
    c = new()
    st = init(c, [(name, x)])[-1]
    msg = last()
    lib.fmi2FreeInstance(c)
    return st, msg
a_max = float(decl["vessel.alpha"][1])
r["alpha_max"] = exit_with("vessel.alpha", a_max)[0]
r["alpha_pi2"] = exit_with("vessel.alpha", math.pi / 2)
r["link_min"] = exit_with("catheter.link_length", float(decl["catheter.link_length"][0]))[0]
r["link_below"] = exit_with("catheter.link_length", 0.9e-6)
c = new(); init(c)
set_(c, "v_proximal", 0.1)
r["v_max"] = lib.fmi2DoStep(c, 0.0, 1e-3, 1)
set_(c, "v_proximal", 0.1000001)
r["v_over"] = (lib.fmi2DoStep(c, 1e-3, 1e-3, 1), last())
lib.fmi2FreeInstance(c)
emit(r)
''')
    assert float(r["alpha"][1]) == math.nextafter(math.pi / 2, 0) == -float(r["alpha"][0])
    assert float(r["link"][0]) == 1e-6 and [float(x) for x in r["v"]] == [-0.1, 0.1]
    assert r["alpha_max"] == OK
    assert r["alpha_pi2"][0] == ERROR and "vessel.alpha" in r["alpha_pi2"][1]
    assert r["link_min"] == OK
    assert r["link_below"][0] == ERROR and "catheter.link_length" in r["link_below"][1]
    assert r["v_max"] == OK
    assert r["v_over"][0] == DISCARD and "v_proximal" in r["v_over"][1]
    record("adversarial:declared ranges", {
        "vessel.alpha = its declared max (the double below pi/2)": r["alpha_max"],
        "vessel.alpha = pi/2": r["alpha_pi2"][0],
        "catheter.link_length = its declared min 1e-6 m": r["link_min"],
        "catheter.link_length = 0.9e-6 m": r["link_below"][0],
        "v_proximal = 0.1 m/s (its max)": r["v_max"],
        "v_proximal = 0.1000001 m/s": r["v_over"][0]})


def test_drive_refuses_out_of_range_and_non_finite(drive_fmu):
    """Item 5 and 12 on CatheterDrive: F_load = 1e308 is past its declared max: doStep
    Discard naming F_load, the outputs finite; the drive at its extreme load steps with
    finite outputs; drive.ratio = 1e-300 and motor.R = 0 are refused at
    exitInitializationMode by their declared minimum (no ZeroDivisionError text)."""
    r = child(drive_fmu, r'''
r = {}
c = new(); init(c)
r["set"] = set_(c, "F_load", 1e308)
r["step"] = (lib.fmi2DoStep(c, 0.0, 1e-3, 1), last())
r["w"] = get(c, "motor.w", "v_stage")[1]
set_(c, "F_load", 1e3)
r["step_max"] = [lib.fmi2DoStep(c, k * 1e-3, 1e-3, 1) for k in range(50)]
r["w_max"] = get(c, "motor.w", "v_stage", "F_motor")[1]
lib.fmi2FreeInstance(c)
for name, x in (("drive.ratio", 1e-300), ("motor.R", 0.0), ("motor.L", -1.0), ("stage.mass", 0.0)):
    c = new(b"p")
    r[name] = (init(c, [(name, x)])[-1], last())
    lib.fmi2FreeInstance(c)
emit(r)
''')
    assert r["set"] == OK
    assert r["step"][0] == DISCARD and "F_load" in r["step"][1], r["step"]
    assert all(math.isfinite(x) for x in r["w"])
    assert r["step_max"] == [OK] * 50 and all(math.isfinite(x) for x in r["w_max"])
    for name in ("drive.ratio", "motor.R", "motor.L", "stage.mass"):
        st, msg = r[name]
        assert st == ERROR and name in msg and "below its min" in msg, (name, msg)
        assert "ZeroDivision" not in msg
    record("adversarial:CatheterDrive ranges", {
        "doStep with F_load = 1e308": r["step"][0],
        "50 steps at F_load = 1e3 N (its max): finite outputs": r["step_max"][-1],
        **{f"exitInitializationMode with {n} = {x}": r[n][0] for n, x in (
            ("drive.ratio", "1e-300"), ("motor.R", "0"), ("motor.L", "-1"), ("stage.mass", "0"))}})
