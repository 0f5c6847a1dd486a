"""build_fmu.py and the modelDescription of the built FMU (docs/model.md §7, §8). Reading the
FMU's XML does not load its binary, so these run in-process."""
import filecmp
import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from fmu_util import ROOT, built_fmu

sys.path.insert(0, str(ROOT))
import build_fmu  # noqa: E402

INTERFACE = {  # name: (causality, variability, type, unit)
    "v_proximal": ("input", "continuous", "Real", "m/s"),
    "vessel.K_v": ("input", "continuous", "Real", "N/m1.5"),
    "vessel.mu_s0": ("input", "continuous", "Real", "1"),
    "vessel.mu_d0": ("input", "continuous", "Real", "1"),
    "vessel.mu_s_slope": ("input", "continuous", "Real", "1/rad"),
    "vessel.mu_d_slope": ("input", "continuous", "Real", "1/rad"),
    "vessel.R_v": ("parameter", "fixed", "Real", "m"),
    "vessel.alpha": ("parameter", "fixed", "Real", "rad"),
    "vessel.x_bend": ("parameter", "fixed", "Real", "m"),
    "catheter.K_c": ("parameter", "fixed", "Real", "N.m/rad"),
    "catheter.R_c": ("parameter", "fixed", "Real", "m"),
    "catheter.link_length": ("parameter", "fixed", "Real", "m"),
    "catheter.density": ("parameter", "fixed", "Real", "kg/m3"),
    "catheter.damping": ("parameter", "fixed", "Real", "N.m.s/rad"),
    "catheter.n_links": ("local", "constant", "Integer", None),
    "friction.law": ("parameter", "fixed", "Integer", None),
    "friction.k_t": ("parameter", "fixed", "Real", "N/m"),
    "tip.x": ("output", "continuous", "Real", "m"),
    "tip.y": ("output", "continuous", "Real", "m"),
    "tip.angle": ("output", "continuous", "Real", "rad"),
    "proximal.x": ("output", "continuous", "Real", "m"),
    "proximal.F_x": ("output", "continuous", "Real", "N"),
    "contact.F_n": ("output", "continuous", "Real", "N"),
    "contact.F_t": ("output", "continuous", "Real", "N"),
    "contact.count": ("output", "discrete", "Integer", None),
    "contact.max_penetration": ("output", "continuous", "Real", "m"),
}
STARTS = {"v_proximal": 1e-3, "vessel.K_v": 0.5 * 1e3 ** 1.5, "vessel.mu_s0": 0.08,
          "vessel.mu_d0": 0.04, "vessel.mu_s_slope": 0.0, "vessel.mu_d_slope": 0.0,
          "vessel.R_v": 5e-4, "vessel.alpha": math.radians(5), "vessel.x_bend": 2e-3,
          "catheter.K_c": 8.9e-3, "catheter.R_c": 5e-4, "catheter.link_length": 1e-4,
          "catheter.density": 6.5e3, "catheter.damping": 1e-8, "catheter.n_links": 20,
          "friction.law": 1, "friction.k_t": 1e5}


@pytest.fixture(scope="module")
def md(fmu):
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def variables(md):
    return {sv.get("name"): sv for sv in md.iter("ScalarVariable")}


def test_cli_builds_where_asked_and_says_so(tmp_path):
    out = tmp_path / "sub" / "CV4.fmu"
    p = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--links", "4",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert out.is_file() and str(out) in p.stdout
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
        assert json.loads(z.read("resources/catheter_vessel_build.json")) == {"n_links": 4}
        module = z.read("resources/slavemodule.txt").decode().strip()
        root = ET.fromstring(z.read("modelDescription.xml"))
        runtime = z.read("resources/python_runtime.txt").decode()
    # module names unique to the build: catheter_vessel_fmu_<12 hex of the content>
    assert module.startswith("catheter_vessel_fmu_") and len(module) == 32
    tag = module[-12:]
    assert {f"resources/{module}.py", "resources/fmi_face.py",
            f"resources/fmi_variables_{tag}.py", f"resources/fmi_state_{tag}.py",
            f"resources/catheter_physics_{tag}/__init__.py",
            f"resources/catheter_physics_{tag}/model.py", f"resources/fmi_bootstrap_{tag}.py",
            "resources/requirements.txt", "binaries/linux64/CatheterVessel.so",
            # the kernel's cache, where kernel/cache.SHIPPED looks (build_fmu.kernel_cache)
            f"resources/numba_cache_{tag}/catheter_kernel_cache.json",
            "binaries/linux64/CatheterVessel_py.so", "binaries/win64/CatheterVessel.dll",
            "modelDescription.xml"} <= names
    assert not [n for n in names if n.startswith("resources/catheter_physics/")]
    # the face's build-time code (modelDescription finishing, docs) stays out of the FMU
    assert not [n for n in names if "fmi_build" in n]
    assert f"version={sys.version_info[0]}.{sys.version_info[1]}\n" in runtime
    assert "\nlibpython=/" in runtime and "\nhome=" in runtime
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    v = variables(root)
    assert [n for n in v if n.startswith("joint.q[")] == [f"joint.q[{i}]" for i in (1, 2, 3, 4)]
    assert v["catheter.n_links"][0].get("start") == "4"
    assert float(v["vessel.x_bend"][0].get("start")) == pytest.approx(4e-4)
    assert build_fmu.TARGETS["CatheterVessel"].default_out == ROOT / "build" / "CatheterVessel.fmu"
    p = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--links", "0",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode != 0 and "--links" in p.stderr


def test_fmpy_validate_no_problems(fmu):
    p = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(fmu)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "No problems found" in p.stdout


def test_fmu_carries_the_physics_package_as_in_the_tree(fmu, tmp_path):
    """resources/catheter_physics is fmu_src/catheter_physics (if this fails after an
    edit of the physics, rebuild: the build of this test session is older)."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path)
    src = ROOT / "fmu_src" / "catheter_physics"
    ours = sorted(p.name for p in src.glob("*.py"))
    (shipped,) = (tmp_path / "resources").glob("catheter_physics_*")
    assert sorted(p.name for p in shipped.glob("*.py")) == ours
    match, mismatch, errors = filecmp.cmpfiles(src, shipped, ours, shallow=False)
    assert mismatch == [] and errors == []
    reqs = (tmp_path / "resources" / "requirements.txt").read_text().splitlines()
    # scipy only in a comment: the numpy reference path's (tests/test_runtime_deps.py)
    assert [r.split("#")[0].strip() for r in reqs] == ["numpy", "numba", ""]


def test_documented_variables(md):
    v = variables(md)
    for name, (caus, var, typ, unit) in INTERFACE.items():
        sv = v[name]
        assert (sv.get("causality"), sv.get("variability")) == (caus, var), name
        assert sv[0].tag == typ and sv[0].get("unit") == unit, name
        if name in STARTS:
            assert float(sv[0].get("start")) == STARTS[name], name
    for base, unit in (("joint.q", "rad"), ("contact.f_n", "N"), ("contact.f_t", "N")):
        names = [n for n in v if n.startswith(base + "[")]
        assert names == [f"{base}[{i}]" for i in range(1, 21)]
        assert {v[n].get("causality") for n in names} == {"output"}
        assert {v[n][0].get("unit") for n in names} == {unit}
    for name, sv in v.items():
        assert sv.get("description"), name
        if sv[0].tag == "Real":
            assert sv[0].get("unit"), name
        # explicit causality/variability everywhere; initial wherever FMI 2 allows it
        assert sv.get("causality") and sv.get("variability"), name
        if sv.get("causality") == "input":
            assert sv.get("initial") is None
        else:
            assert sv.get("initial") in ("exact", "calculated"), name
    # physical bounds
    b = {n: (v[n][0].get("min"), v[n][0].get("max")) for n in v}
    assert b["vessel.K_v"] == ("0.0", None) and b["vessel.mu_s0"][0] == "0.0"
    # |alpha| < pi/2 is what the physics accepts: the declared max is the double below it
    a = math.nextafter(math.pi / 2, 0.0)
    assert [float(x) for x in b["vessel.alpha"]] == [-a, a]
    assert [float(x) for x in b["v_proximal"]] == [-0.1, 0.1]
    assert b["friction.law"] == ("1", "2") and b["contact.count"] == ("0", "20")
    for n in ("catheter.K_c", "catheter.density", "contact.F_n", "contact.f_n[3]"):
        assert b[n][0] == "0.0", n
    # the geometric ranges are the physics' own (catheter_physics.params.RANGES, issue 11)
    assert float(b["vessel.x_bend"][1]) == 10.0 and float(b["catheter.R_c"][0]) == 1e-6
    for n in ("catheter.R_c", "catheter.link_length", "vessel.R_v", "vessel.x_bend"):
        assert None not in b[n], n


def test_units_structure_experiment_capabilities(md):
    v = variables(md)
    used = {sv[0].get("unit") for sv in v.values() if sv[0].get("unit")}
    units = {u.get("name"): u for u in md.find("UnitDefinitions")}
    assert set(units) == used
    assert units["N/m1.5"].find("BaseUnit") is None
    assert units["N.m/rad"].find("BaseUnit").attrib == {"kg": "1", "m": "2", "s": "-2", "rad": "-1"}
    assert all(units[u].find("BaseUnit") is not None for u in used - {"N/m1.5"})
    order = list(v)
    outputs = [i + 1 for i, n in enumerate(order) if v[n].get("causality") == "output"]
    ms = md.find("ModelStructure")
    outs = ms.find("Outputs")
    assert [int(u.get("index")) for u in outs] == outputs
    assert {u.get("dependencies") for u in outs} == {""}
    assert [int(u.get("index")) for u in ms.find("InitialUnknowns")] == outputs
    de = md.find("DefaultExperiment").attrib
    assert (float(de["startTime"]), float(de["stopTime"]), float(de["stepSize"])) == (0, 0.4, 1e-3)
    cs = md.find("CoSimulation").attrib
    assert cs["modelIdentifier"] == "CatheterVessel" == md.get("modelName")
    for flag in ("canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate",
                 "canSerializeFMUstate"):
        assert cs[flag] == "true", flag
    assert cs["needsExecutionTool"] == "false"


def test_guid_follows_the_interface(fmu, tmp_path):
    again = build_fmu.build_catheter_vessel(20, tmp_path / "a.fmu")
    other = build_fmu.build_catheter_vessel(21, tmp_path / "b.fmu")
    guid = lambda f: ET.fromstring(build_fmu.model_description(f)).get("guid")
    assert guid(again) == guid(fmu) != guid(other)


def test_doc_table_is_generated_from_the_build(fmu):
    doc = (ROOT / "docs" / "using_fmu.md").read_text()
    block = doc.split(build_fmu.DOC_BEGIN)[1].split(build_fmu.DOC_END)[0]
    assert block.strip() == build_fmu.variables_markdown(fmu).strip(), \
        "docs/using_fmu.md is stale: run python build_fmu.py --doc"
    assert "`contact.f_t[i], i = 1..20`" in block


def test_imports_renamed_per_build():
    """The scripts' imports of the FMU's own modules get the build's names; the rest stays."""
    text = ("import catheter_physics as cp\nimport fmi_bootstrap\n"
            "from drive_physics import profile as prof\nimport catheter_physicsx\n"
            "    from catheter_physics.model import State\n# catheter_physics in a comment\n")
    out = build_fmu.rename_imports(text, {"catheter_physics": "catheter_physics_t",
                                          "fmi_bootstrap": "fmi_bootstrap_t",
                                          "drive_physics": "drive_physics_t"})
    assert out == ("import catheter_physics_t as cp\nimport fmi_bootstrap_t as fmi_bootstrap\n"
                   "from drive_physics_t import profile as prof\nimport catheter_physicsx\n"
                   "    from catheter_physics_t.model import State\n"
                   "# catheter_physics in a comment\n")


def test_c_variable_table_follows_the_model_description(md):
    """model_table.h: one row per value reference, with the modelDescription's type,
    causality and variability (the C layer checks every get/set against it)."""
    h = build_fmu.model_table_h(ET.tostring(md).decode(), "m_x", "CatheterVessel")
    rows = h.split("static const Var VARS[N_VR] = {\n")[1].split("\n};")[0].split(",\n")
    svs = sorted(md.iter("ScalarVariable"), key=lambda sv: int(sv.get("valueReference")))
    assert len(rows) == len(svs) == int(h.split("#define N_VR ")[1].split()[0])
    for row, sv in zip(rows, svs):
        assert row.strip() == "{%s, K_%s, C_%s, V_%s}" % (
            json.dumps(sv.get("name")), sv[0].tag.upper(), sv.get("causality", "local").upper(),
            sv.get("variability", "continuous").upper())
    assert f'#define MODEL_GUID "{md.get("guid")}"' in h and '#define PY_MODULE "m_x"' in h


def test_builds_with_ziglang_when_there_is_no_cc(tmp_path, monkeypatch):
    """No cc on the machine: the binary layer is compiled by `python -m ziglang cc` (the
    optional extra `zig`), and the FMU runs. Skipped where ziglang is not installed."""
    pytest.importorskip("ziglang")
    from fmu_util import run_py
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(build_fmu.shutil, "which", lambda name: None)
    assert build_fmu.c_compiler()[1:] == ["-m", "ziglang", "cc"]
    out = build_fmu.build_catheter_vessel(3, tmp_path / "zig.fmu")
    monkeypatch.undo()
    r = run_py(f"""
        from fmu_util import Slave, emit
        s = Slave({str(out)!r})
        emit([s.step(k * 1e-3, 1e-3) for k in range(3)] + [s.get(["tip.x"])["tip.x"]])
    """)
    assert r[:3] == [0, 0, 0] and r[3] == pytest.approx(3e-4 + 3e-6, rel=1e-6)
