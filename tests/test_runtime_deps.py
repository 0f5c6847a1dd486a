"""The compiled runtime needs numpy and numba, not scipy (issue 12): in a child process
where scipy cannot be imported, the library's step and the built FMU run on the numba
kernel and give the numpy reference's numbers; the FMU's requirements.txt says so.

A Python that lacks what the FMU's path needs (issue 25: a venv with fmpy and numpy but
neither numba nor scipy; one without numpy) is refused at instantiation with one message
naming that Python, what is missing and the pip line, and no doStep is ever taken."""
import importlib.util
import math
import os
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

import catheter_physics as cp
from fmu_util import ROOT, run_py

pytestmark = pytest.mark.fmu   # child processes loading the kernel

# the meta-path finder that refuses scipy, as in a Python where it is not installed: the
# one benchmarks/cold_start.py measures its no-scipy start with
_spec = importlib.util.spec_from_file_location("_cold_start", ROOT / "benchmarks" / "cold_start.py")
_cold_start = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_cold_start)
NO_SCIPY = _cold_start.NO_SCIPY
VALUES = {"vessel.alpha": math.radians(12.0), "vessel.x_bend": 2e-3, "vessel.K_v": 32 * cp.N_PER_MM15}
STEPS = 60


def reference():
    """The numpy reference (model.Reference, scipy's banded solver) over STEPS steps."""
    p, u = cp.apply(cp.Params(n_links=20), cp.Inputs(), VALUES)
    st = cp.model.Reference(cp.build_model(p))
    st.set_inputs(u)
    for _ in range(STEPS):
        st.step(1e-3)
    return st.outputs_dict()


def test_library_step_runs_compiled_without_scipy():
    res = run_py(NO_SCIPY + textwrap.dedent(f"""
        import catheter_physics as cp
        from catheter_physics import kernel
        from fmu_util import emit
        p, u = cp.apply(cp.Params(n_links=20), cp.Inputs(), {VALUES!r})
        model = cp.build_model(p)
        s = cp.initial_state(model)
        for _ in range({STEPS}):
            s, out = cp.step(model, s, u, 1e-3)
        emit({{"backend": kernel.BACKEND, "compiled": kernel.compiled_for(model) is not None,
              "scipy": sorted(m for m in sys.modules if m.split(".")[0] == "scipy"),
              "out": {{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in out.items()}}}})
    """))
    assert res["backend"] == "numba" and res["compiled"] and res["scipy"] == []
    ref = reference()
    assert ref["contact.F_n"] > 0
    for k, v in ref.items():   # 1e-12 of each output's magnitude (tests/test_kernel_step.py)
        v = np.asarray(v, float)
        assert np.max(np.abs(np.asarray(res["out"][k]) - v)) <= 1e-12 * np.max(np.abs(v)), k


def test_fmu_runs_compiled_without_scipy(fmu):
    res = run_py(NO_SCIPY + textwrap.dedent(f"""
        from fmu_util import simulate, emit
        r = simulate({str(fmu)!r}, start={VALUES!r}, stop_time={STEPS * 1e-3!r}, dt=1e-3,
                     output=["tip.x", "tip.y", "proximal.F_x", "contact.F_n"])
        emit({{"final": {{k: v[-1] for k, v in r.items()}},
              "scipy": sorted(m for m in sys.modules if m.split(".")[0] == "scipy"),
              "kernels": sorted(m for m in sys.modules if m.endswith(".kernel.compiled"))}})
    """))
    assert res["scipy"] == [] and res["kernels"], res   # the FMU's compiled stepper ran
    ref = reference()
    for k in ("tip.x", "tip.y", "proximal.F_x", "contact.F_n"):
        assert res["final"][k] == pytest.approx(ref[k], rel=1e-12), k


def test_requirements_name_numpy_and_numba_only(fmu):
    """scipy is only for the numpy reference path: named in a comment, not installed."""
    with zipfile.ZipFile(fmu) as z:
        req = z.read("resources/requirements.txt").decode().splitlines()
    assert [r.split("#")[0].strip() for r in req if r.split("#")[0].strip()] == ["numpy", "numba"]
    assert any("scipy" in r and r.lstrip().startswith("#") for r in req)


def bare_venv(root: Path, packages) -> Path:
    """A venv (no pip) whose only packages are `packages` of this environment (links to
    their folders, on a .pth): a Python as a user has it. Its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root / "venv")],
                   check=True, timeout=120)
    deps = root / "deps"
    deps.mkdir()
    site = Path(sysconfig.get_paths()["purelib"])
    for name in packages:
        for p in site.glob(name):
            (deps / p.name).symlink_to(p)
    py = root / "venv" / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                              "['purelib'])"], capture_output=True, text=True, check=True).stdout
    Path(purelib.strip(), "deps.pth").write_text(f"{deps}\n")
    return py


FMPY = ["fmpy", "lxml", "attr", "attrs", "jinja2", "markupsafe", "msgpack", "numpy", "numpy.libs"]
INSTANTIATE = """
import sys
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmu_util import emit
log = []
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: log.append(msg.decode()))
cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
md = read_model_description(FMU)
s = FMU2Slave(guid=md.guid, unzipDirectory=extract(FMU),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bare")
try:
    s.instantiate(callbacks=cb, loggingOn=True)
    refused = False
except Exception:
    refused = True
try:   # fmpy's own loop: refused at once, not retried for ever
    simulate_fmu(FMU, stop_time=0.01, output_interval=1e-3, logger=lambda *a: None)
    simulated = True
except Exception as e:
    simulated = str(e)
emit({"refused": refused, "log": "\\n".join(log), "simulated": simulated,
      "python": sys.executable})
"""


def test_fmu_refuses_at_instantiation_what_it_lacks(fmu, tmp_path):
    """fmpy and numpy, neither numba nor scipy: the numpy reference path would need
    scipy at the first doStep; the FMU refuses to instantiate instead, naming it."""
    py = bare_venv(tmp_path, FMPY)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    res = run_py(f"FMU = {str(fmu)!r}\n" + INSTANTIATE, python=str(py), env=env, timeout=120)
    assert res["refused"] and res["simulated"] is not True, res
    msg = res["log"]
    assert f"runs on Python {sys.version_info[0]}.{sys.version_info[1]}." in msg, msg
    assert f"`{res['python']} -m pip install scipy`" in msg and "numba" in msg, msg
    # a Python host: the variable that picks the C layer's Python would do nothing here
    assert "the host's own Python" in msg and "CATHETER_FMU_PYTHON" not in msg, msg


def test_fmu_started_by_its_c_layer_names_the_python_it_started(fmu, tmp_path):
    """A host without Python (the C master of tests/c_host, env -i) and
    CATHETER_FMU_PYTHON at a Python without numpy: refused at fmi2Instantiate, the
    message naming that Python, the pip line, and the variable (it works in this host)."""
    from fmpy import read_model_description
    from test_hosts import c_host, unzipped
    py = bare_venv(tmp_path, [])
    exe = c_host(tmp_path)
    unz = unzipped(fmu, tmp_path / "fmu")
    md = read_model_description(str(fmu))
    p = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", f"CATHETER_FMU_PYTHON={py}", str(exe),
                        str(unz), "CatheterVessel", md.guid, "1", "0.001", "--"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 3 and "fmi2Instantiate failed" in p.stderr, p.stderr[-2000:]
    (msg,) = [ln for ln in p.stderr.splitlines() if "lacks numpy" in ln]
    assert "started by the FMU in this host without Python" in msg, msg
    assert f"-m pip install numpy`" in msg and "CATHETER_FMU_PYTHON" in msg, msg


@pytest.mark.parametrize("reason, level", [
    ("numba is not importable (ModuleNotFoundError: No module named 'numba')", "WARNING"),
    ("CATHETER_VESSEL_KERNEL=numpy", "INFO")])
def test_numpy_path_is_said_per_model_where_an_fmu_logger_hears_it(monkeypatch, caplog, reason,
                                                                    level):
    """Issue 22 item 12: where numba does not run, each model says it runs on the numpy
    reference when its stepper is made (the FMU wraps that in its FMI logger; the line at
    import time goes to stderr only): a warning, an info where numpy was asked for; once."""
    from catheter_physics import kernel
    monkeypatch.setattr(kernel, "BACKEND", "numpy")
    monkeypatch.setattr(kernel, "REASON", reason)
    model = cp.build_model(cp.Params(n_links=5))
    with caplog.at_level("INFO", logger="catheter_physics.kernel"):
        assert kernel.compiled_for(model) is None and kernel.compiled_for(model) is None
    said = [(r.levelname, r.getMessage()) for r in caplog.records]
    assert said == [(level, f"physics kernel: this model runs on the numpy reference: {reason}")]
