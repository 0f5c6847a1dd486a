"""Build the CatheterVessel FMU (docs/model.md §1, §7, §8).

    python build_fmu.py                    # -> build/CatheterVessel.fmu, 20 links
    python build_fmu.py --links 50         # -> build/CatheterVessel_n50.fmu
    python build_fmu.py --links 50 --out /tmp/cv50.fmu
    python build_fmu.py --vessel models/vessels/tortuous.csv   # -> build/CatheterVessel_tortuous.fmu
    python build_fmu.py --doc              # build, then regenerate the variables table
                                           # in docs/using_fmu.md from its modelDescription
    python build_fmu.py --dim 3 [--doc]    # -> build/CatheterVessel3D.fmu (3D, torsion)

`build()` is generic: a slave script, the project files it imports and the build
settings; another FMU of this repo (e.g. CatheterDrive) adds a `Target` to TARGETS and a
command-line switch, and is built the same way.

Without --out, a build whose options differ from the defaults gets a file name of its
own: each option of OPTIONS with a value other than its default adds its tag
(`CatheterVessel_n50_tortuous.fmu`), so no build overwrites another. Every FMU records
what it was built from in resources/build_info.json (`built_from`): its options, the
command and a digest of its sources; the harness rebuilds its default FMU when they do
not match (harness/simulate.py).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent
FMU_SRC = ROOT / "fmu_src"
BINARY_SRC = FMU_SRC / "binary"
DOC = ROOT / "docs" / "using_fmu.md"
DOC_BEGIN = "<!-- BEGIN GENERATED: variables (python build_fmu.py --doc) -->"
DOC_END = "<!-- END GENERATED: variables -->"
DOC3D_BEGIN = "<!-- BEGIN GENERATED: variables3d (python build_fmu.py --dim 3 --doc) -->"
DOC3D_END = "<!-- END GENERATED: variables3d -->"
# the generic FMI face every slave imports; its build-time part, fmi_build.py (the
# modelDescription's finishing, the docs table), is imported here and not shipped
FACE = [FMU_SRC / "fmi_face.py", FMU_SRC / "fmi_variables.py", FMU_SRC / "fmi_state.py",
        FMU_SRC / "fmi_bootstrap.py"]
sys.path.insert(0, str(FMU_SRC))
import fmi_build  # noqa: E402  (the face's to_xml imports it by this name at build time)
sys.path.remove(str(FMU_SRC))
BUILD = ROOT / "build"
BUILD_INFO = "build_info.json"   # resources/: what the FMU was built from (built_from)


@dataclass
class Target:
    """One FMU of the repo: its slave script, what it imports, how settings are named."""
    script: Path
    project_files: list
    config_file: str                 # resources/<config_file>: the build settings (JSON)
    requirements: list = field(default_factory=list)  # resources/requirements.txt
    default_out: Path = None
    numba_cache: bool = False        # ship the numba kernel's cache (kernel_cache)


TARGETS = {
    "CatheterVessel": Target(
        script=FMU_SRC / "catheter_vessel_fmu.py",
        project_files=[FMU_SRC / "catheter_physics", *FACE],
        config_file="catheter_vessel_build.json",
        # what the compiled runtime imports; scipy (its banded solver) only on the numpy
        # reference path: numba missing, CATHETER_VESSEL_KERNEL=numpy, a model the kernel
        # does not implement (tests/test_runtime_deps.py runs the FMU with scipy blocked)
        requirements=["numpy", "numba", "# scipy: only for the numpy reference path (no numba, "
                      "CATHETER_VESSEL_KERNEL=numpy, or a model the kernel does not implement)"],
        default_out=BUILD / "CatheterVessel.fmu",
        numba_cache=True,
    ),
    "CatheterVessel3D": Target(  # issue 21: the 3D rod (python build_fmu.py --dim 3)
        script=FMU_SRC / "catheter_vessel3d_fmu.py",
        # the planar slave: its variable table is the 3D table's first part
        project_files=[FMU_SRC / "catheter_physics", FMU_SRC / "catheter_vessel_fmu.py", *FACE],
        config_file="catheter_vessel3d_build.json",
        requirements=["numpy", "numba"],
        default_out=BUILD / "CatheterVessel3D.fmu",
    ),
    "CatheterDrive": Target(  # issue 7: the insertion stage (python build_fmu.py --drive)
        script=FMU_SRC / "catheter_drive_fmu.py",
        project_files=[FMU_SRC / "drive_physics", *FACE],
        config_file="catheter_drive_build.json",
        requirements=["numpy", "scipy"],
        default_out=BUILD / "CatheterDrive.fmu",
    ),
    "InsertionProfile": Target(  # issue 7: the speed command source (--profile)
        script=FMU_SRC / "insertion_profile_fmu.py",
        project_files=[FMU_SRC / "drive_physics", *FACE],
        config_file="insertion_profile_build.json",
        requirements=["numpy", "scipy"],
        default_out=BUILD / "InsertionProfile.fmu",
    ),
}


def build(script, project_files, out, extra_resources: dict | None = None,
          numba_cache: bool = False) -> Path:
    """Build an FMU with pythonfmu from `script` (the slave module), `project_files`
    (modules/packages it imports; packages are copied without caches) and
    `extra_resources` ({file name in resources/: text}, e.g. build settings and
    requirements.txt); with `numba_cache`, the kernel's compiled cache (kernel_cache).
    Returns the path
    written, with the project's binary layer (binary_layer)."""
    from pythonfmu.builder import FmuBuilder

    script, out = Path(script), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".*")
    with tempfile.TemporaryDirectory(prefix="build_fmu_") as tmp:
        stage = Path(tmp)
        files = []
        for f in map(Path, project_files):
            dst = stage / f.name
            if f.is_dir():
                shutil.copytree(f, dst, ignore=ignore)
            else:
                shutil.copy2(f, dst)
            files.append(dst)
        for name, text in (extra_resources or {}).items():
            (stage / name).write_text(text)
            files.append(stage / name)
        # pythonfmu imports the script by its module name: don't let a stale import of
        # the same name (an earlier build in this process) stand in for it
        sys.modules.pop(script.stem, None)
        written = Path(FmuBuilder.build_FMU(script, dest=out, project_files=files))
    binary_layer(written)
    if numba_cache:
        kernel_cache(written)
    return written


# ---- the FMU's own binary layer (fmu_src/binary/README.md) -------------------------------
# What the C layer asks a Python for when the process has none (the same question, asked
# here of the build interpreter, is recorded in resources/python_runtime.txt).
PY_QUERY = (
    "import os, sys, sysconfig as c\n"
    "v = c.get_config_var\n"
    "lib = os.path.join(v('LIBDIR') or '', v('INSTSONAME') or '')\n"
    "print('version=%d.%d' % sys.version_info[:2])\n"
    "print('libpython=' + (lib if v('INSTSONAME') and os.path.isfile(lib) else ''))\n"
    "print('home=' + sys.base_prefix)\n"
    "print('executable=' + sys.executable)\n"
    "[print('path=' + p) for p in sys.path if p and '\\n' not in p]\n"
)
CAUSALITY = {"parameter": "C_PARAMETER", "input": "C_INPUT", "output": "C_OUTPUT",
             "local": "C_LOCAL"}
VARIABILITY = {"constant": "V_CONSTANT", "fixed": "V_FIXED", "tunable": "V_TUNABLE",
               "discrete": "V_DISCRETE", "continuous": "V_CONTINUOUS"}
KINDS = {"Real": "K_REAL", "Integer": "K_INTEGER", "Boolean": "K_BOOLEAN", "String": "K_STRING"}


def c_string(text: str) -> str:
    return json.dumps(text, ensure_ascii=True)  # JSON's escapes are C's for ASCII


def model_table_h(md_xml: str, module: str, cls: str) -> str:
    """model_table.h of a build: GUID, the Python module and class, the build Python's
    minor version and the variable table by value reference."""
    root = ET.fromstring(md_xml)
    rows = {}
    for sv in root.iter("ScalarVariable"):
        rows[int(sv.get("valueReference"))] = (
            sv.get("name"), KINDS[sv[0].tag], CAUSALITY.get(sv.get("causality", "local"), "C_OTHER"),
            VARIABILITY[sv.get("variability", "continuous")])
    n = max(rows) + 1 if rows else 1
    body = ",\n".join(
        "    {%s, %s, %s, %s}" % ((c_string(rows[i][0]),) + rows[i][1:]) if i in rows
        else '    {"", -1, C_OTHER, V_CONSTANT}' for i in range(n))
    return (f"/* Written by build_fmu.py from the modelDescription: do not edit. */\n"
            f"#define MODEL_GUID {c_string(root.get('guid'))}\n"
            f"#define PY_MODULE {c_string(module)}\n"
            f"#define PY_CLASS {c_string(cls)}\n"
            f"#define PY_MINOR {sys.version_info[1]}\n"
            f"#define PY_QUERY {c_string(PY_QUERY)}\n"
            f"#define N_VR {n}\n"
            f"static const Var VARS[N_VR] = {{\n{body}\n}};\n")


def c_compiler() -> list:
    """The system cc, else ziglang's (pip install 'catheter-vessel[zig]')."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc:
        return [cc]
    try:
        import ziglang  # noqa: F401
    except ImportError:
        raise SystemExit("error: no C compiler: install one (cc), or pip install "
                         "'catheter-vessel[zig]' (ziglang, used when no cc is found)")
    return [sys.executable, "-m", "ziglang", "cc"]


def compile_layer(table_h: str, dest: Path, model_identifier: str) -> list:
    """Compile fmu_src/binary into dest/<id>.so (FMI functions) and dest/<id>_py.so
    (the Python side, against this interpreter's headers, not linked to libpython)."""
    import fmpy
    fmi_headers = Path(fmpy.__file__).parent / "c-code"
    gen = dest / "gen"
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "model_table.h").write_text(table_h)
    cc = c_compiler()
    flags = ["-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall", f"-I{gen}",
             f"-I{BINARY_SRC}", f"-I{fmi_headers}"]
    outs = [dest / f"{model_identifier}.so", dest / f"{model_identifier}_py.so"]
    jobs = [[*cc, *flags, "-o", str(outs[0]), str(BINARY_SRC / "fmi2_layer.c"),
             str(BINARY_SRC / "python_start.c"), "-ldl", "-lpthread", "-lm"],
            [*cc, *flags, f"-I{sysconfig.get_paths()['include']}", "-o", str(outs[1]),
             str(BINARY_SRC / "python_bridge.c")]]
    for cmd in jobs:
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"error: compiling the binary layer failed:\n{' '.join(cmd)}\n"
                             f"{p.stderr}")
    return outs


def python_runtime() -> str:
    """resources/python_runtime.txt: this interpreter's libpython, home and sys.path, as
    it answers PY_QUERY in isolated mode (-I: no PYTHONPATH, no script folder)."""
    p = subprocess.run([sys.executable, "-I", "-c", PY_QUERY], capture_output=True,
                       text=True, check=True)
    return p.stdout


def rename_imports(text: str, rename: dict) -> str:
    """Import statements of the modules in `rename` (old -> new name) rewritten:
    `import a` -> `import a_x as a`, `import a as b` -> `import a_x as b`,
    `from a[.m] import ...` -> `from a_x[.m] import ...`."""
    for old, new in rename.items():
        text = re.sub(rf"^(\s*import\s+){old}\b(?!\.)(\s+as\b)?",
                      lambda m: f"{m.group(1)}{new}" + (m.group(2) or f" as {old}"),
                      text, flags=re.M)
        text = re.sub(rf"^(\s*from\s+){old}\b", lambda m: m.group(1) + new, text, flags=re.M)
    return text


def binary_layer(fmu: Path) -> None:
    """Post-process the zip that pythonfmu wrote: module names unique to this build (two
    builds in one process each run their own code), the recorded Python, and the
    project's C layer as binaries/linux64/<id>.so (pythonfmu's binaries for other
    platforms stay)."""
    with zipfile.ZipFile(fmu) as z:
        entries = {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}
    root = ET.fromstring(entries["modelDescription.xml"])
    model_id = root.find("CoSimulation").get("modelIdentifier")
    req = [r for r in (ln.split("#")[0].strip() for ln in
                       entries.get("resources/requirements.txt", b"").decode().splitlines()) if r]
    root.set("description", (root.get("description", "") + (
        f". Runtime: Python {sys.version_info[0]}.{sys.version_info[1]} as a shared library "
        f"(libpython: the FMU finds and starts it; CATHETER_FMU_PYTHON=/path/to/python3 "
        f"overrides) with "
        f"{', '.join(req) if req else 'no extra packages'} (resources/requirements.txt)")).lstrip(". "))
    md = ET.tostring(root, encoding="unicode")
    entries["modelDescription.xml"] = ('<?xml version="1.0" encoding="UTF-8"?>\n' + md).encode()
    script = entries["resources/slavemodule.txt"].decode().strip()
    digest = hashlib.sha256()
    for name in sorted(entries):
        if name.startswith("resources/"):
            digest.update(name.encode() + b"\0" + entries[name] + b"\0")
    tag = digest.hexdigest()[:12]
    # top-level modules the scripts import by name (fmi_face.py is loaded by its path;
    # pythonfmu, which its builder bundles, is the authoring framework: shared)
    tops = {n.split("/")[1].removesuffix(".py") for n in entries
            if n.startswith("resources/") and (n.endswith(".py") or n.count("/") > 1)}
    tops = {t for t in tops if t.isidentifier() and t not in ("fmi_face", "pythonfmu")}
    rename = {t: f"{t}_{tag}" for t in tops}
    out = {}
    for name, data in entries.items():
        parts = name.split("/")
        if parts[0] == "resources" and len(parts) > 1:
            top = parts[1].removesuffix(".py")
            if top in rename:
                parts[1] = rename[top] + (".py" if parts[1].endswith(".py") else "")
            if len(parts) == 2 and name.endswith(".py"):
                text = data.decode("utf-8")
                data = rename_imports(text, rename).encode("utf-8")
        if parts[0] == "binaries" and parts[1] == "linux64":
            continue
        out["/".join(parts)] = data
    module = rename[script]
    out["resources/slavemodule.txt"] = module.encode()
    out["resources/python_runtime.txt"] = python_runtime().encode()
    # the C layer refuses a resources folder of another build (the GUID it was built for)
    out["resources/fmu_guid.txt"] = root.get("guid").encode()
    with tempfile.TemporaryDirectory(prefix="fmu_binary_") as tmp:
        libs = compile_layer(model_table_h(md, module, model_id), Path(tmp), model_id)
        for lib in libs:
            out[f"binaries/linux64/{lib.name}"] = lib.read_bytes()
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(out, key=lambda n: (n != "modelDescription.xml", n)):
            z.writestr(name, out[name])


def kernel_cache(fmu: Path) -> None:
    """Add the numba kernel's cache to the built `fmu`, compiled in a fresh process from
    the FMU's own copy of the physics under the name binary_layer gave it
    (catheter_physics_<tag>): numba's cache entries name the module they were compiled
    in, and loading them imports it; into resources/numba_cache_<tag>, where
    kernel/cache.py looks (SHIPPED). Where it cannot be built (numba missing, a kernel
    error) a warning, and the FMU compiles at its first model, or runs numpy."""
    with tempfile.TemporaryDirectory(prefix="fmu_cache_") as tmp:
        res = Path(tmp) / "resources"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(tmp, [n for n in z.namelist() if n.startswith("resources/")])
        pkg = next(p.name for p in res.iterdir() if p.is_dir() and p.name.startswith("catheter_physics"))
        dest = res / ("numba_cache" + pkg.removeprefix("catheter_physics"))
        code = ("import importlib, sys; sys.path.insert(0, sys.argv[1]); "
                "importlib.import_module(sys.argv[2] + '.kernel').build_cache(sys.argv[3])")
        p = subprocess.run([sys.executable, "-c", code, str(res), pkg, str(dest)], cwd=tmp,
                           capture_output=True, text=True)
        if p.returncode != 0:   # the FMU still runs: compiled at its first model, or numpy
            print(f"warning: no numba kernel cache in the FMU:\n{p.stderr[-2000:]}", file=sys.stderr)
            return
        with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(dest.iterdir()):
                z.write(f, f"resources/{dest.name}/{f.name}")


# The build options of a CatheterVessel FMU: name -> (default, the tag a value other than
# the default adds to the file name). A new option (e.g. --dim) adds its row here and its
# argument to main(); build_catheter_vessel passes every option on to built_from.
OPTIONS = {
    "links": (20, lambda n: f"n{n}"),
    "vessel": (None, lambda csv: Path(csv).stem),
}


def variant_name(options: dict, target: str = "CatheterVessel") -> str:
    """The default file name of a build with `options` (OPTIONS' names): the target's
    name, then the tag of each option that differs from its default."""
    tags = [tag(options[k]) for k, (default, tag) in OPTIONS.items()
            if options.get(k, default) != default]
    return "_".join([target, *tags]) + ".fmu"


def sources_digest(target: str = "CatheterVessel") -> str:
    """sha256 of everything a build of `target` is made from: this file, the slave
    script, its project files and the C layer."""
    t = TARGETS[target]
    files = [Path(__file__).resolve(), Path(t.script)]
    for f in map(Path, [*t.project_files, BINARY_SRC]):
        files += sorted(p for p in f.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                        and p.suffix != ".pyc") if f.is_dir() else [f]
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def command_line(options: dict, target: str = "CatheterVessel") -> str:
    """The build_fmu.py command that builds `options` (default options left out)."""
    if target in ("CatheterDrive", "InsertionProfile"):
        return f"python build_fmu.py --{'drive' if target == 'CatheterDrive' else 'profile'}"
    if target == "CatheterVessel3D":
        links = options.get("links", OPTIONS["links"][0])
        return "python build_fmu.py --dim 3" + (f" --links {links}" if links != OPTIONS["links"][0] else "")
    args = [f"--{k} {options[k]}" for k, (default, _) in OPTIONS.items()
            if options.get(k, default) != default]
    return " ".join(["python build_fmu.py", *args])


def built_from(target: str, options: dict) -> dict:
    """What resources/build_info.json records: the target, its options (every OPTIONS
    entry, defaults included), the command that builds them and the sources' digest."""
    full = {k: options.get(k, default) for k, (default, _) in OPTIONS.items()} \
        if target == "CatheterVessel" else dict(options)
    return {"target": target, "options": {k: (str(v) if isinstance(v, Path) else v)
                                          for k, v in full.items()},
            "command": command_line(full, target), "sources": sources_digest(target)}


def read_built_from(fmu) -> dict | None:
    """An FMU's resources/build_info.json, or None (an FMU built before it existed)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return json.loads(z.read(f"resources/{BUILD_INFO}"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def build_target(name: str, out=None, config: dict | None = None,
                 resources: dict | None = None, options: dict | None = None) -> Path:
    t = TARGETS[name]
    options = options or {}
    extra = {t.config_file: json.dumps(config or {}, indent=1, sort_keys=True) + "\n",
             BUILD_INFO: json.dumps(built_from(name, options), indent=1, sort_keys=True) + "\n"}
    if t.requirements:
        extra["requirements.txt"] = "\n".join(t.requirements) + "\n"
    out = out or (t.default_out.parent / variant_name(options, name))
    return build(t.script, t.project_files, out, {**extra, **(resources or {})},
                 t.numba_cache)


def build_catheter_vessel(n_links: int = 20, out=None, vessel=None) -> Path:
    """vessel: a polyline vessel CSV (x_m, y_m[, R_v_m]; docs/using_fmu.md), shipped in
    resources/ as vessel_<name>.csv. Without `out`: build/ and variant_name's file name."""
    if n_links < 1:
        raise SystemExit(f"--links must be >= 1, got {n_links}")
    config, res = {"n_links": int(n_links)}, {}
    if vessel is not None:
        vessel = Path(vessel)
        if not vessel.is_file():
            raise SystemExit(f"--vessel {vessel}: no such file")
        config["vessel"] = f"vessel_{vessel.stem}.csv"
        res[config["vessel"]] = vessel.read_text()
    return build_target("CatheterVessel", out, config, res,
                        {"links": int(n_links), "vessel": vessel})


def model_description(fmu) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml").decode("utf-8")


def variables_markdown(fmu) -> str:
    """The variables table (markdown) generated from the FMU's modelDescription."""
    return fmi_build.variables_markdown(model_description(fmu))


def update_doc(fmu, doc: Path = DOC, begin=DOC_BEGIN, end=DOC_END) -> bool:
    """Replace the generated block of `doc` (between `begin` and `end`) by the table of
    `fmu`. True if it changed."""
    text = doc.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{doc}: markers {begin!r} ... {end!r} not found")
    block = f"{begin}\n{variables_markdown(fmu)}{end}"
    new = re.sub(re.escape(begin) + r".*?" + re.escape(end), lambda m: block, text,
                 flags=re.S)
    if new != text:
        doc.write_text(new)
    return new != text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--links", type=int, default=20, help="number of rigid links n (20)")
    ap.add_argument("--out", type=Path, default=None,
                    help="FMU file to write (default: build/ and a name of the options that "
                         "differ from the defaults: CatheterVessel.fmu, "
                         "CatheterVessel_n50.fmu, CatheterVessel_tortuous.fmu, ...)")
    ap.add_argument("--dir", type=Path, default=None,
                    help="folder of the default file name, instead of build/")
    ap.add_argument("--vessel", type=Path, default=None,
                    help="polyline vessel CSV (e.g. models/vessels/tortuous.csv) instead of "
                         "the bend (docs/using_fmu.md)")
    ap.add_argument("--doc", action="store_true",
                    help=f"regenerate the variables table in {DOC.relative_to(ROOT)} "
                         "(from a 20-link build unless --links is given)")
    ap.add_argument("--drive", action="store_true",
                    help="build the CatheterDrive FMU instead (build/CatheterDrive.fmu)")
    ap.add_argument("--profile", action="store_true",
                    help="build the InsertionProfile FMU instead (build/InsertionProfile.fmu)")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2,
                    help="3: the 3D catheter with torsion, free rod (build/CatheterVessel3D.fmu)")
    a = ap.parse_args(argv)
    name = ("CatheterDrive" if a.drive else "InsertionProfile" if a.profile
            else "CatheterVessel3D" if a.dim == 3 else "CatheterVessel")
    out = a.out
    if out is None and a.dir is not None:
        out = a.dir / variant_name({"links": a.links, "vessel": a.vessel}, name)
    if a.dim == 3:
        if a.vessel is not None or a.links < 1:
            raise SystemExit("--dim 3: no --vessel (no wall contact in 3D yet); --links >= 1")
        fmu = build_target(name, out, {"n_links": a.links}, options={"links": a.links})
        print(f"wrote {fmu}")
        if a.doc:
            changed = update_doc(fmu, begin=DOC3D_BEGIN, end=DOC3D_END)
            print(f"{'updated' if changed else 'unchanged'}: {DOC}")
        return 0
    if a.drive or a.profile:
        fmu = build_target(name, out)
        print(f"wrote {fmu}")
        return 0
    fmu = build_catheter_vessel(a.links, out, a.vessel)
    print(f"wrote {fmu}")
    if a.doc:
        changed = update_doc(fmu)
        print(f"{'updated' if changed else 'unchanged'}: {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
