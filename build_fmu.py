"""Build the CatheterVessel FMU (SPEC 1, 7, 8).

    python build_fmu.py                    # -> build/CatheterVessel.fmu, 20 links
    python build_fmu.py --links 50 --out /tmp/cv50.fmu
    python build_fmu.py --vessel models/vessels/tortuous.csv   # polyline vessel
    python build_fmu.py --doc              # build, then regenerate the variables table
                                           # in docs/using_fmu.md from its modelDescription

`build()` is generic: a slave script, the project files it imports and the build
settings; another FMU of this repo (e.g. CatheterDrive) adds a `Target` to TARGETS and a
command-line switch, and is built the same way.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent
FMU_SRC = ROOT / "fmu_src"
DOC = ROOT / "docs" / "using_fmu.md"
DOC_BEGIN = "<!-- BEGIN GENERATED: variables (python build_fmu.py --doc) -->"
DOC_END = "<!-- END GENERATED: variables -->"


@dataclass
class Target:
    """One FMU of the repo: its slave script, what it imports, how settings are named."""
    script: Path
    project_files: list
    config_file: str                 # resources/<config_file>: the build settings (JSON)
    requirements: list = field(default_factory=list)  # resources/requirements.txt
    default_out: Path = None


TARGETS = {
    "CatheterVessel": Target(
        script=FMU_SRC / "catheter_vessel_fmu.py",
        project_files=[FMU_SRC / "catheter_physics", FMU_SRC / "fmi_face.py", FMU_SRC / "fmi_bootstrap.py"],
        config_file="catheter_vessel_build.json",
        requirements=["numpy", "numba", "scipy  # only for the numpy reference path (no numba, or CATHETER_VESSEL_KERNEL=numpy)"],
        default_out=ROOT / "build" / "CatheterVessel.fmu",
    ),
    "CatheterDrive": Target(  # issue 7: the insertion stage (python build_fmu.py --drive)
        script=FMU_SRC / "catheter_drive_fmu.py",
        project_files=[FMU_SRC / "drive_physics", FMU_SRC / "fmi_face.py", FMU_SRC / "fmi_bootstrap.py"],
        config_file="catheter_drive_build.json",
        requirements=["numpy", "scipy"],
        default_out=ROOT / "build" / "CatheterDrive.fmu",
    ),
    "InsertionProfile": Target(  # issue 7: the speed command source (--profile)
        script=FMU_SRC / "insertion_profile_fmu.py",
        project_files=[FMU_SRC / "drive_physics", FMU_SRC / "fmi_face.py", FMU_SRC / "fmi_bootstrap.py"],
        config_file="insertion_profile_build.json",
        requirements=["numpy", "scipy"],
        default_out=ROOT / "build" / "InsertionProfile.fmu",
    ),
}


def build(script, project_files, out, extra_resources: dict | None = None) -> Path:
    """Build an FMU with pythonfmu from `script` (the slave module), `project_files`
    (modules/packages it imports; packages are copied without caches) and
    `extra_resources` ({file name in resources/: text}, e.g. build settings and
    requirements.txt). Returns the path written."""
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
        written = FmuBuilder.build_FMU(script, dest=out, project_files=files)
    return Path(written)


def build_target(name: str, out=None, config: dict | None = None,
                 resources: dict | None = None) -> Path:
    t = TARGETS[name]
    extra = {t.config_file: json.dumps(config or {}, indent=1, sort_keys=True) + "\n"}
    if t.requirements:
        extra["requirements.txt"] = "\n".join(t.requirements) + "\n"
    return build(t.script, t.project_files, out or t.default_out, {**extra, **(resources or {})})


def build_catheter_vessel(n_links: int = 20, out=None, vessel=None) -> Path:
    """vessel: a polyline vessel CSV (x_m, y_m[, R_v_m]; docs/using_fmu.md), shipped in
    resources/ as vessel_<name>.csv."""
    if n_links < 1:
        raise SystemExit(f"--links must be >= 1, got {n_links}")
    config, res = {"n_links": int(n_links)}, {}
    if vessel is not None:
        vessel = Path(vessel)
        if not vessel.is_file():
            raise SystemExit(f"--vessel {vessel}: no such file")
        config["vessel"] = f"vessel_{vessel.stem}.csv"
        res[config["vessel"]] = vessel.read_text()
    return build_target("CatheterVessel", out, config, res)


def model_description(fmu) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("modelDescription.xml").decode("utf-8")


def variables_markdown(fmu) -> str:
    """The variables table (markdown) generated from the FMU's modelDescription."""
    sys.path.insert(0, str(FMU_SRC))
    try:
        import fmi_face
    finally:
        sys.path.remove(str(FMU_SRC))
    return fmi_face.variables_markdown(model_description(fmu))


def update_doc(fmu, doc: Path = DOC) -> bool:
    """Replace the generated block of `doc` by the table of `fmu`. True if it changed."""
    text = doc.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise SystemExit(f"{doc}: markers {DOC_BEGIN!r} ... {DOC_END!r} not found")
    block = f"{DOC_BEGIN}\n{variables_markdown(fmu)}{DOC_END}"
    new = re.sub(re.escape(DOC_BEGIN) + r".*?" + re.escape(DOC_END), lambda m: block, text,
                 flags=re.S)
    if new != text:
        doc.write_text(new)
    return new != text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--links", type=int, default=20, help="number of rigid links n (20)")
    ap.add_argument("--out", type=Path, default=None,
                    help="FMU file to write (build/CatheterVessel.fmu)")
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
    a = ap.parse_args(argv)
    if a.drive or a.profile:
        fmu = build_target("CatheterDrive" if a.drive else "InsertionProfile", a.out)
        print(f"wrote {fmu}")
        return 0
    fmu = build_catheter_vessel(a.links, a.out, a.vessel)
    print(f"wrote {fmu}")
    if a.doc:
        changed = update_doc(fmu)
        print(f"{'updated' if changed else 'unchanged'}: {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
