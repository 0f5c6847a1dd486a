"""The co-simulation system's sources and its SSP package.

The system (models/cosim/SystemStructure.ssd): InsertionProfile.v_command ->
CatheterDrive.v_command; CatheterDrive.v_stage -> CatheterVessel.v_proximal;
CatheterVessel.proximal.F_x -> CatheterDrive.F_load (force feedback).

Sources (committed, models/cosim/): SystemStructure.ssd (default variant, TT) and the
.ssv bindings, which `build_ssp` (re)writes from their origins: drive.ssv from
drive_physics' defaults, profile.ssv from drive_physics.profile.SCENARIO, catheter_XX.ssv
from models/parameters/XX.ssv (Table 2) plus CATHETER_OVERRIDES. The .ssp itself holds
built FMUs (~0.8 MB each) and is not committed.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
import xml.etree.ElementTree as ET

from .. import paths
from ..child import child_env

COSIM = paths.COSIM
PARAMETERS = paths.PARAMETERS
SSP = paths.BUILD / "CatheterCosim.ssp"
SETS = ("TT", "TE", "ET", "EE")
FMUS = {"CatheterVessel": [], "CatheterDrive": ["--drive"], "InsertionProfile": ["--profile"]}
T_END = 1.0

# Catheter settings of the co-simulation on top of each Table 2 set. friction.law = 2
# (coulomb): with the "ikuta" law, catheter_physics as of f078b49 broke the friction cone
# when the base came to rest (coupled TT run: sum |f_t| up to 6.8 x mu_s sum |f_n| in
# libcosim, ~300 x in fmpy). The physics now keeps the forces in the cone (report: cone
# ratio 0.50 with ikuta), but near rest its modes are decided by ~1e-15 m displacements and
# the two engines differ there by up to 0.2 mN, so the coupled scenario, which stops and
# reverses, keeps coulomb. In the sliding phases both laws agree to 1e-12 N
# (docs/cosim/report.md). The report runs ikuta too, through build_ssp(overrides={"friction.law": 1}).
CATHETER_OVERRIDES: dict = {"friction.law": 2}

_SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
_SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
_BINDING = 'source="resources/catheter_TT.ssv"'


def fmu_src() -> None:
    """Make the FMU sources (drive_physics, fmi_face) importable: they ship as the FMUs'
    files (fmu_src/), in a checkout and installed alike."""
    p = str(paths.FMU_SRC)
    if p not in sys.path:
        sys.path.insert(0, p)


# ---- sources ---------------------------------------------------------------------------
def ssv_values(path) -> dict:
    """{parameter: value} of an SSP 1.0 parameter set (the project's one reader,
    catheter_physics.read_ssv)."""
    from catheter_physics import read_ssv

    return read_ssv(path)


def ssv_units(path) -> dict:
    """{parameter: unit} of the Real values of an SSP 1.0 parameter set that carry one."""
    units = {}
    for par in ET.parse(path).getroot().iter(f"{{{_SSV}}}Parameter"):
        real = par.find(f"{{{_SSV}}}Real")
        if real is not None and real.get("unit"):
            units[par.get("name")] = real.get("unit")
    return units


def ssv_text(name: str, rows: list, description: str = "") -> str:
    """An SSP 1.0 parameter set (prefix ssv:, as libcosim's parser needs) of rows
    [(name, type, value, unit)]."""
    ET.register_namespace("ssv", _SSV)
    ET.register_namespace("ssc", _SSC)
    attrs = {"version": "1.0", "name": name}
    if description:
        attrs["description"] = description
    root = ET.Element(f"{{{_SSV}}}ParameterSet", attrs)
    pars = ET.SubElement(root, f"{{{_SSV}}}Parameters")
    for pname, typ, value, unit in rows:
        par = ET.SubElement(pars, f"{{{_SSV}}}Parameter", {"name": pname})
        a = {"value": str(int(value)) if typ == "Integer" else repr(float(value))}
        if unit and typ == "Real":
            a["unit"] = unit
        ET.SubElement(par, f"{{{_SSV}}}{typ}", a)
    ET.indent(root)
    return ("<?xml version='1.0' encoding='UTF-8'?>\n"
            + ET.tostring(root, encoding="unicode") + "\n")


def drive_defaults() -> list:
    """[(FMI name, value, unit)] of the drive's defaults with the designed gains."""
    fmu_src()
    import drive_physics as dp
    p = dp.resolve(dp.Params())
    return [(name, float(getattr(p, fld)), unit) for name, (fld, unit, _) in dp.FIELDS.items()]


def source_texts(overrides: dict | None = None) -> dict:
    """{file name in models/cosim and the .ssp's resources/: text} of the .ssv bindings:
    drive.ssv, profile.ssv, and catheter_XX.ssv = the Table 2 set models/parameters/XX.ssv
    with `overrides` (default CATHETER_OVERRIDES) of the catheter's settings merged in."""
    overrides = CATHETER_OVERRIDES if overrides is None else overrides
    fmu_src()
    from drive_physics import profile
    texts = {"drive.ssv": ssv_text("drive", [(n, "Real", v, u) for n, v, u in drive_defaults()],
                                   "CatheterDrive defaults, PI gains from design_pi "
                                   "(tau_cl = 2 ms)")}
    rows = []
    for k, (t, v) in enumerate(profile.SCENARIO, start=1):
        rows.append((f"profile.t[{k}]", "Real", t, "s"))
    for k, (t, v) in enumerate(profile.SCENARIO, start=1):
        rows.append((f"profile.v[{k}]", "Real", v, "m/s"))
    texts["profile.ssv"] = ssv_text("profile", rows, "Ramp to 1 mm/s, hold, stop, "
                                    "standstill, retraction at 1 mm/s, stop")
    for s in SETS:
        values = {**ssv_values(PARAMETERS / f"{s}.ssv"), **overrides}
        units = ssv_units(PARAMETERS / f"{s}.ssv")
        rows = [(n, "Integer" if isinstance(v, int) else "Real", v, units.get(n))
                for n, v in values.items()]
        texts[f"catheter_{s}.ssv"] = ssv_text(
            s, rows, f"Table 2 set {s} (models/parameters/{s}.ssv) with the "
            f"co-simulation settings {overrides}")
    return texts


def write_sources() -> list:
    """(Re)write the generated .ssv sources in models/cosim; returns the changed files."""
    changed = []
    for name, text in source_texts().items():
        path = COSIM / name
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
            changed.append(path)
    return changed


def variant_ssd(s: str) -> str:
    """The SSD of variant s: SystemStructure.ssd with the catheter bound to set s."""
    text = (COSIM / "SystemStructure.ssd").read_text()
    if text.count(_BINDING) != 1:
        raise SystemExit(f"SystemStructure.ssd: expected one {_BINDING}")
    return text.replace(_BINDING, f'source="resources/catheter_{s}.ssv"')


def build_fmus(dest: Path) -> dict:
    """Build the three FMUs (build_fmu.py, child processes) into dest."""
    out = {}
    for name, flags in FMUS.items():
        path = dest / f"{name}.fmu"
        p = subprocess.run([sys.executable, "-c", "import sys, build_fmu; "
                            "sys.exit(build_fmu.main(sys.argv[1:]))", *flags, "--out",
                            str(path)], cwd=paths.ROOT, capture_output=True, text=True,
                           timeout=600, env=child_env())
        if p.returncode != 0 or not path.is_file():
            raise SystemExit(f"building {name} failed (rc {p.returncode})\n{p.stdout}\n{p.stderr}")
        out[name] = path
    return out


def build_ssp(out: Path = SSP, fmus: dict | None = None, overrides: dict | None = None) -> Path:
    """Write the sources, build the FMUs (unless given: {name: path}) and pack the .ssp.
    With `overrides` (catheter settings instead of CATHETER_OVERRIDES) the bindings are
    packed as generated and models/cosim is left alone."""
    if overrides is None:
        write_sources()
        texts = {n: (COSIM / n).read_text() for n in source_texts()}
    else:
        texts = source_texts(overrides)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cosim_fmus_") as tmp:
        fmus = fmus or build_fmus(Path(tmp))
        def put(z, arcname, data):  # fixed time stamps: same content, same bytes
            z.writestr(zipfile.ZipInfo(arcname, (1980, 1, 1, 0, 0, 0)), data,
                       compress_type=zipfile.ZIP_DEFLATED)

        with zipfile.ZipFile(out, "w") as z:
            put(z, "SystemStructure.ssd", (COSIM / "SystemStructure.ssd").read_text())
            for s in SETS:
                put(z, f"{s}.ssd", variant_ssd(s))
            for name, path in fmus.items():
                put(z, f"resources/{name}.fmu", Path(path).read_bytes())
            for name in sorted(texts):
                put(z, f"resources/{name}", texts[name])
    return out


def extract_fmu(ssp, name: str, dest) -> Path:
    with zipfile.ZipFile(ssp) as z:
        z.extract(f"resources/{name}.fmu", dest)
    return Path(dest) / "resources" / f"{name}.fmu"
