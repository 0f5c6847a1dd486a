"""How an FMU script of this project loads the generic FMI face (fmi_face.py) shipped
beside it in resources/.

Module names are global in the host process and another FMU may ship another fmi_face
version, so the face is imported under a name derived from its content. pythonfmu
re-executes the script's code in the already imported module at every instantiation, with
__file__ still naming the first FMU's (maybe deleted) unzip folder, so a script keeps the
face it loaded first:

    _face = globals().get("_face") or fmi_bootstrap.load_face(__file__)

A script also checks here, before it imports them, the packages the path it will take
needs (`require`): a missing one refuses the instantiation (or the initialization) with
one message naming the Python, what is missing and the pip line, instead of a doStep
that fails at every retry.

This file is imported under its plain name: keep it this small and its functions'
signatures stable.
"""
import hashlib
import importlib.util
import os
import sys
import threading
import types
from pathlib import Path

# Two builds instantiated from two threads at once load the same face: one executes it,
# the other waits (else it sees the module half executed: "has no attribute 'FmiFace'").
# Each build imports this file under a name of its own, so the lock is kept where every
# copy finds the same one: a module of its own (setdefault is atomic under the GIL).
_holder = types.ModuleType("_fmi_face_load_lock")
_holder.lock = threading.Lock()
_lock = sys.modules.setdefault(_holder.__name__, _holder).lock


def load_face(script_file):
    path = Path(script_file).with_name("fmi_face.py")
    name = "fmi_face_" + hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    with _lock:
        if name not in sys.modules:
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]   # a later instantiation tries again
                raise
    return sys.modules[name]


def _importable(name):
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):   # a parent missing, or in sys.modules as None
        return False


def require(*modules, needed_by="the model", instead=None):
    """ImportError with one message when any of `modules` cannot be imported: the Python
    the FMU runs on, what is missing and what needs it, the pip line that installs it
    there (and `instead`, (module, why), another package that would do), and, where the
    FMU's own C layer started that Python (a host without Python), the variable that
    picks another one; in a Python host only that host's Python can run the FMU."""
    missing = [m for m in modules if not _importable(m)]
    if not missing:
        return
    exe = sys.executable or "python3"
    version = ".".join(map(str, sys.version_info[:3]))
    try:   # the process is not a Python: a host that loaded the FMU's C layer, which started it
        embedded = os.path.realpath("/proc/self/exe") != os.path.realpath(exe)
    except OSError:
        embedded = False
    where = ("started by the FMU in this host without Python" if embedded
             else "the host's own Python")
    them = "them" if len(missing) > 1 else "it"
    msg = (f"this FMU runs on Python {version} ({exe}, {where}), which lacks "
           f"{' and '.join(missing)}, needed by {needed_by}: install {them} with "
           f"`{exe} -m pip install {' '.join(missing)}`")
    if instead:
        msg += f", or {instead[0]} ({instead[1]}): `{exe} -m pip install {instead[0]}`"
    if embedded:
        msg += (f"; or set CATHETER_FMU_PYTHON=/path/to/python3 to a Python "
                f"{sys.version_info[0]}.{sys.version_info[1]} that has {them}")
    raise ImportError(msg, name=missing[0])
