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

pytestmark = pytest.mark.slow    # two child processes, each compiling or running the 3D step (~20-60 s)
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
    rows.append([float(x) for x in rod.hdr[:3]] + [float(x) for x in rod.q.ravel()] + [out["tip.roll"], out["proximal.M_x"], out["energy.joints"]]
                + [float(x) for x in out["joint.twist"]])
import math
from catheter_physics.spatial import vessel
rod = spatial.Rod(spatial.Params(n_links=6, link_length=2e-4, K_c=2e-3, damping=1e-8),
                  vessel.bend(1.0e-3, math.radians(25), 0.0, 0.5, R_v=5.05e-4))
wall = []
for k in range(40):
    rod.set_inputs(spatial.Inputs(v_proximal=2e-3, omega_proximal=1.0, K_v=3e5))
    rod.step(1e-3)
    out = spatial.outputs(rod)
    wall.append([float(x) for x in rod.q.ravel()] + [out["proximal.F_x"]] + [float(x) for x in out["contact.f_n"]])
rod = spatial.Rod(spatial.Params(n_links=6, link_length=2e-4, K_c=2e-3, damping=1e-8),
                  vessel.bend(1.0e-3, math.radians(25), 0.0, 0.5, R_v=5.05e-4))
fric = []
for k in range(40):
    rod.set_inputs(spatial.Inputs(v_proximal=2e-3 if k < 30 else -1e-3, omega_proximal=1.0, K_v=3e5,
                                  mu_s0=0.08, mu_d0=0.04, mu_s_slope=0.1))
    rod.step(1e-3)
    out = spatial.outputs(rod)
    fric.append([float(x) for x in rod.q.ravel()] + [out["proximal.F_x"], out["proximal.M_x"], out["work.friction"]]
                + [float(x) for x in out["contact.f_t"]] + [float(x) for x in out["contact.f_c"]]
                + [float(x) for x in out["contact.mode"]])
print(json.dumps({"compiled": spatial.jit.COMPILED, "rows": rows, "wall": wall, "fric": fric}))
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
    # in a vessel (frictionless contact, bend turned by 0.5 rad, spinning)
    a, b = np.array(py["wall"]), np.array(nb["wall"])
    d = np.abs(a - b)
    assert d[:, :24].max() <= 1e-14                                # unit quaternions
    for col in range(24, a.shape[1]):                             # proximal.F_x, contact.f_n, N
        assert d[:, col].max() <= 1e-14 * np.abs(a[:, 24:]).max()   # measured 3.5e-15
    assert np.abs(a[:, 25:]).max() > 0 and np.abs(a[:, 24]).max() > 0
    # with friction (ET's mu and a slope; pushed, then pulled back; static and kinetic points):
    # the same modes and forces (measured: bit for bit)
    a, b = np.array(py["fric"]), np.array(nb["fric"])
    d = np.abs(a - b)
    assert np.array_equal(a[:, -6:], b[:, -6:]) and len(set(a[:, -6:].ravel())) >= 2   # modes
    assert d[:, :24].max() <= 1e-14                                # unit quaternions
    for col in (24, 25, 26):                                      # F_x, M_x, work.friction
        assert d[:, col].max() <= 1e-12 * np.abs(a[:, col]).max()
    assert d[:, 27:-6].max() <= 1e-12 * np.abs(a[:, 27:-6]).max() and np.abs(a[:, 27:-6]).max() > 0
