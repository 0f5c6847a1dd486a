"""The compiled runtime needs numpy and numba, not scipy (issue 12): in a child process
where scipy cannot be imported, the library's step and the built FMU run on the numba
kernel and give the numpy reference's numbers; the FMU's requirements.txt says so."""
import importlib.util
import math
import textwrap
import zipfile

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
