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
lib = C.CDLL(os.path.join(DIR, "binaries", "linux64", "CatheterVessel.so"))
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
