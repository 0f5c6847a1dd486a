"""How an FMU script of this project loads the generic FMI face (fmi_face.py) shipped
beside it in resources/.

Module names are global in the host process and another FMU may ship another fmi_face
version, so the face is imported under a name derived from its content. pythonfmu
re-executes the script's code in the already imported module at every instantiation, with
__file__ still naming the first FMU's (maybe deleted) unzip folder, so a script keeps the
face it loaded first:

    _face = globals().get("_face") or fmi_bootstrap.load_face(__file__)

This file is imported under its plain name: keep it this small and its one function's
signature stable.
"""
import hashlib
import importlib.util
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
