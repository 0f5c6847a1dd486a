"""The 3D step is one source: compiled by numba and run as plain Python (the fallback where
numba is missing, here forced with CATHETER_VESSEL_KERNEL=numpy in a child process), it
gives the same states and outputs."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from catheter_physics.spatial import jit

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = r"""
import json, logging, sys
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
import numpy as np
from catheter_physics import spatial
rod = spatial.Rod(spatial.Params(n_links=6, link_length=2e-4, EI=1e-8, EI2=1.5e-8, damping=3e-8,
                                 tip_curvature=900.0, tip_length=7e-4, tip_plane=0.4, max_substep=5e-4))
rows = []
for k in range(8):
    rod.set_inputs(spatial.Inputs(v_proximal=1e-3, omega_proximal=3.0 * (k % 3 - 1),
                                  F_ext=(-1e-4, 2e-4 * k, -1e-4), M_ext=(2e-8, 0.0, 1e-8 * k)))
    rod.step(1e-3)
    out = spatial.outputs(rod)
    rows.append([float(x) for x in rod.state()] + [out["tip.roll"], out["proximal.M_x"], out["energy.joints"]]
                + [float(x) for x in out["joint.twist"]])
print(json.dumps({"compiled": spatial.jit.COMPILED, "rows": rows}))
"""


def run(env_extra):
    env = {**os.environ, **env_extra,
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "fmu_src")])}
    res = subprocess.run([sys.executable, "-c", SCENARIO], env=env, capture_output=True, text=True,
                         timeout=900, check=True)
    return json.loads(res.stdout), res.stderr


@pytest.mark.skipif(not jit.COMPILED, reason="numba does not run here: nothing compiled to compare")
def test_compiled_and_uncompiled_runs_agree():
    py, log = run({"CATHETER_VESSEL_KERNEL": "numpy"})
    nb, _ = run({"CATHETER_VESSEL_KERNEL": "numba"})
    assert not py["compiled"] and nb["compiled"]
    assert log.count("3D physics runs uncompiled") == 1           # logged once
    a, b = np.array(py["rows"]), np.array(nb["rows"])
    d = np.abs(a - b)
    # not bit for bit: an ulp apart after the first step (measured: quaternions 1.1e-16,
    # angles 4e-17 rad, M_x and energy 9e-16 of their largest), so to 1e-14 in their units
    assert np.all(d[:, :3] == 0)                                  # t, x_b, psi_b
    assert d[:, 3:27].max() <= 1e-14                               # unit quaternions
    assert d[:, 27].max() <= 1e-14 and d[:, 30:].max() <= 1e-14    # tip.roll, joint.twist, rad
    for col in (28, 29):                                          # proximal.M_x, energy.joints
        assert d[:, col].max() <= 1e-14 * np.abs(a[:, col]).max()
    assert np.ptp(a[:, 27]) > 5e-3 and np.ptp(a[:, 28]) > 0       # the roll and the torque moved
