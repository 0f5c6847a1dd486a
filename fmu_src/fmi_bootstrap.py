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
from pathlib import Path


def load_face(script_file):
    path = Path(script_file).with_name("fmi_face.py")
    name = "fmi_face_" + hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
