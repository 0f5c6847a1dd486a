"""The 3D FMU (python build_fmu.py --dim 3; docs/model.md §10.8) against closed forms and
the planar chain: one build and one unzipped copy per module (the 3D stages compile once
into it), one fmpy child for the physics, the C master under env -i on the same copy.

- the interface: every planar variable keeps its name, value reference, type and unit;
  fmpy validate finds no problems; the docs' 3D table is the build's; no native step;
- torsion (design-3d V2): tip.M_ext = (M, 0, 0) rolls the tip by M (L - l/2)/GJ, tip unmoved;
- spin: omega_proximal = w for t gives proximal.roll = w t, the free rod turning rigidly;
- planar reduction: a cantilever under an in-plane tip force is the planar chain's
  equilibrium (an independent planar Newton on catheter_physics.kinematics);
- FMU state get/set and serialize round trips are bitwise; a non-finite input is refused
  with its name and the state kept."""
import json
import math
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmu_util import ROOT, built_target, run_py

sys.path.insert(0, str(ROOT / "fmu_src"))
import build_fmu  # noqa: E402
import catheter_vessel3d_fmu as cv3  # noqa: E402
import catheter_vessel_fmu as cvf  # noqa: E402
from catheter_physics import Params as PlanarParams  # noqa: E402
from catheter_physics.model import joint_stiffness  # noqa: E402
from test_hosts import c_host  # noqa: E402
from test_spatial_rod import planar_equilibrium  # noqa: E402

pytestmark = pytest.mark.fmu

N, L_LINK = 20, 1e-4
EI, GJ, M = 1e-8, 7e-9, 2e-7                         # torsion case: N.m2, N.m2, N.m
W, SPIN_STEPS = 2.5, 200                             # rad/s, 1 ms steps
F_TIP = (-1e-3, 2e-3)                                # N: ~25 deg at the tip (EI = 1e-8)
RAMPS = 4                                            # the tip force over 4 steps
FREE = {"catheter.EI": EI, "catheter.damping": 0.0, "v_proximal": 0.0}


@pytest.fixture(scope="module")
def fmu3d():
    return built_target("--dim", "3")


@pytest.fixture(scope="module")
def unz(fmu3d, tmp_path_factory):
    d = tmp_path_factory.mktemp("fmu3d")
    with zipfile.ZipFile(fmu3d) as z:
        z.extractall(d)
    return d


CHILD = """
import json, math
from fmu_util import Slave, emit
fmu, unz, free = {fmu!r}, {unz!r}, {free!r}
res = {{}}

def run(start, steps, setter=None):
    s = Slave(fmu, unzip_dir=unz, start=start)
    names = [n for n in s.outputs() if s.vars[n].type == "Real"]
    first = s.get(names)
    for k in range(steps):
        if setter:
            s.set(setter(k))
        assert s.step(k * 1e-3, 1e-3) == 0, s.log
    return s, first, s.get(names)

# torsion: one static step (no damping) under the tip moment
s, t0, t1 = run({{**free, "catheter.GJ": {gj!r}, "tip.M_ext[1]": {m!r}}}, 1)
res["torsion"] = [t0, t1]
# spin of the free straight rod
s, _, out = run({{**free, "omega_proximal": {w!r}}}, {spin_steps})
res["spin"] = out
# planar reduction: the in-plane tip force ramped over {ramps} steps
F = {f_tip!r}
s, _, out = run(free, {ramps}, lambda k: {{"tip.F_ext[1]": F[0] * (k + 1) / {ramps},
                                           "tip.F_ext[2]": F[1] * (k + 1) / {ramps}}})
res["planar"] = out
# FMU state: get/set and serialize, then the same 5 steps twice, with spin and a load
s = Slave(fmu, unzip_dir=unz, start={{"omega_proximal": 1.5, "tip.F_ext[3]": 2e-6,
                                      "tip.M_ext[2]": 1e-9}})
names = [n for n in s.outputs() if s.vars[n].type == "Real"]
for k in range(3):
    s.step(k * 1e-3, 1e-3)
st = s.fmu.getFMUstate()
blob = s.fmu.serializeFMUstate(st)
def five(t):
    for k in range(5):
        assert s.step(t + k * 1e-3, 1e-3) == 0, s.log
    return s.get(names)
a = five(3e-3)
s.fmu.setFMUstate(st)
b = five(3e-3)
s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(blob))
c = five(3e-3)
res["state"] = [a, b, c, len(blob)]
# a non-finite input: refused (discard), named, the state kept; then the step goes on
before = s.get(names)
s.set({{"tip.F_ext[2]": float("nan")}})
status = s.step(8e-3, 1e-3)
res["bad"] = [status, s.messages(3), before, s.get(names)]
s.set({{"tip.F_ext[2]": 0.0}})
res["bad"].append(s.step(8e-3, 1e-3))
emit(res)
"""


@pytest.fixture(scope="module")
def runs(fmu3d, unz):
    return run_py(CHILD.format(fmu=str(fmu3d), unz=str(unz), free=FREE, gj=GJ, m=M, w=W,
                               spin_steps=SPIN_STEPS, f_tip=F_TIP, ramps=RAMPS), timeout=600)


def test_fmpy_validate_finds_no_problems(fmu3d):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu3d)) == []


def test_planar_variables_keep_name_value_reference_and_unit(fmu3d):
    from fmpy import read_model_description
    md = read_model_description(str(fmu3d))
    got = [(v.valueReference, v.name, v.type, v.causality, v.unit) for v in md.modelVariables]
    planar = [s for r in cvf.variable_table(N) for s in r.expand()]
    assert got[:len(planar)] == [(vr, s.name, s.type, s.causality, s.unit)
                                 for vr, s in enumerate(planar)]
    names = {v.name: v for v in md.modelVariables}
    for name in ("omega_proximal", "tip.F_ext[3]", "tip.M_ext[1]", "catheter.EI2", "catheter.GJ",
                 "catheter.poisson", "catheter.K_t", "catheter.tip_curvature",
                 "catheter.tip_length", "catheter.tip_plane", "tip.z", "tip.dir[3]",
                 "tip.quat[4]", "tip.roll", "proximal.roll", "proximal.M_x", "proximal.F_y",
                 "proximal.F_z", f"joint.twist[{N}]", "energy.joints"):
        assert names[name].valueReference >= len(planar)
    # no wall yet: the wall stiffness accepts only 0, the contact outputs say they are 0
    kv = names["vessel.K_v"]
    assert (kv.start, kv.min, kv.max) == ("0.0", "0.0", "0.0")
    for name in ("contact.F_n", "contact.count", "contact.f_t[1]", "vessel.beyond_end"):
        assert "wall contact is not in the 3D physics yet" in names[name].description


def test_docs_3d_table_is_the_build(fmu3d):
    doc = build_fmu.DOC.read_text()
    block = doc.split(build_fmu.DOC3D_BEGIN)[1].split(build_fmu.DOC3D_END)[0]
    assert block.strip() == build_fmu.variables_markdown(fmu3d).strip(), \
        "docs/using_fmu.md: run python build_fmu.py --dim 3 --doc"


def test_the_3d_slave_declares_no_native_step(tmp_path):
    """The C layer's native function is the planar kernel's: the 3D slave takes the Python
    path (no switch buffer for the C layer), where the planar slave has one."""
    for cls, cfg in ((cv3.CatheterVessel3D, cv3.CatheterVessel3D.CONFIG_FILE),
                     (cvf.CatheterVessel, cvf.CatheterVessel.CONFIG_FILE)):
        res = tmp_path / cls.__name__
        res.mkdir()
        (res / cfg).write_text(json.dumps({"n_links": 3}))
        s = cls(instance_name="t", resources=str(res))
        assert ("Native" in s._fmi_buffers()) == (cls is cvf.CatheterVessel)


def test_a_crafted_state_is_refused_and_the_instance_kept(tmp_path):
    """In-process: a state whose tip.roll output or link quaternion its model state
    contradicts is refused (setFMUstate: error), the instance unchanged."""
    import dataclasses
    res = tmp_path / "res"
    res.mkdir()
    (res / cv3.CatheterVessel3D.CONFIG_FILE).write_text(json.dumps({"n_links": 4}))
    s = cv3.CatheterVessel3D(instance_name="t", resources=str(res))
    vr = {v.name: k for k, v in s.vars.items()}
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_real([vr["omega_proximal"], vr["tip.M_ext[1]"]], [2.0, 1e-6])
    assert s.exit_initialization_mode() and s.do_step(0.0, 1e-3)
    good = s._get_fmu_state()
    before = s.get_real(sorted(vr.values()))
    crafted = dataclasses.replace(good, outputs={**good.outputs, "tip.roll": 1.0})
    rod = good.model.rod.copy()
    rod[cv3.spatial.solver.H_SIZE] *= 1.01                    # link 1's w: |q| != 1
    unnormed = dataclasses.replace(good, model=dataclasses.replace(good.model, rod=rod))
    errors = []
    s.log_msg = lambda status, msg: errors.append(msg)
    assert s._set_fmu_state(crafted) is False and "state output tip.roll" in errors[-1]
    assert s._set_fmu_state(unnormed) is False and "quaternion of link 1" in errors[-1]
    assert s.get_real(sorted(vr.values())) == before
    assert s._set_fmu_state(good) == "stepping"


def test_a_wall_is_refused_by_name(tmp_path):
    """No wall contact in 3D yet: vessel.K_v > 0 is refused at initialization, naming it
    (and the contact outputs are then never a silent 0 of a wall that is there)."""
    res = tmp_path / "res"
    res.mkdir()
    (res / cv3.CatheterVessel3D.CONFIG_FILE).write_text(json.dumps({"n_links": 4}))
    s = cv3.CatheterVessel3D(instance_name="t", resources=str(res))
    errors = []
    s.log_msg = lambda status, msg: errors.append(msg)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_real([next(k for k, v in s.vars.items() if v.name == "vessel.K_v")], [1e6])
    assert s.exit_initialization_mode() is False
    assert "vessel.K_v = 1000000.0: above its max 0.0" in errors[-1], errors


def test_torsion_tip_moment_rolls_the_tip_by_M_L_over_GJ(runs):
    t0, t1 = runs["torsion"]
    roll = t1["tip.roll"] - t1["proximal.roll"]
    want = M * (N * L_LINK - L_LINK / 2) / GJ
    assert abs(roll - want) <= 1e-9 * want, (roll, want)
    for name in ("tip.x", "tip.y", "tip.z", "tip.angle"):
        assert t1[name] == t0[name], name                  # the tip unmoved
    assert abs(t1["proximal.M_x"] + M) <= 1e-9 * M          # the drive holds -M


def test_spin_turns_the_base_by_omega_t(runs):
    out = runs["spin"]
    t = SPIN_STEPS * 1e-3
    assert abs(out["proximal.roll"] - W * t) <= 1e-12 * W * t
    assert abs(out["tip.roll"] - W * t) <= 1e-9 * W * t      # the free rod turns rigidly
    assert out["tip.y"] == out["tip.z"] == 0.0


def test_planar_reduction_cantilever_under_an_in_plane_tip_force(runs):
    out = runs["planar"]
    K = joint_stiffness(PlanarParams(n_links=N, link_length=L_LINK, EI=EI))
    q, p = planar_equilibrium(K, np.zeros(N), L_LINK, np.array(F_TIP))
    tip_angle = float(np.sum(q))
    assert tip_angle > 0.3                                  # a large deflection
    L = N * L_LINK
    assert abs(out["tip.x"] - p[-1, 0]) <= 1e-10 * L and abs(out["tip.y"] - p[-1, 1]) <= 1e-10 * L
    assert abs(out["tip.angle"] - tip_angle) <= 1e-10 * tip_angle
    qs = np.array([out[f"joint.q[{i + 1}]"] for i in range(N)])
    assert np.max(np.abs(qs - q)) <= 1e-10 * np.max(np.abs(q))
    assert out["tip.z"] == out["tip.quat[2]"] == out["tip.quat[3]"] == 0.0
    assert out["proximal.F_z"] == out["tip.dir[3]"] == 0.0
    assert out["contact.F_n"] == out["contact.max_penetration"] == 0.0


def test_fmu_state_round_trips_are_bitwise(runs):
    a, b, c, size = runs["state"]
    assert a == b == c and size > 0
    assert a["proximal.roll"] > 0 and a["tip.z"] != 0       # a 3D state, not a trivial one


def test_non_finite_input_is_refused_by_name_and_the_state_kept(runs):
    status, errors, before, after, then = runs["bad"]
    assert status == 2 and then == 0                        # fmi2Discard, then fmi2OK
    assert any("tip.F_ext[2]" in m and "nan" in m for m in errors), errors
    assert after == before


def test_c_master_under_env_i_gives_fmpys_numbers(fmu3d, unz, runs, tmp_path):
    """The 3D FMU loaded bare by tests/c_host/fmi2_host.c (no PYTHONPATH, PYTHONHOME), the
    torsion case: the numbers of the fmpy child, to 1e-12."""
    import subprocess
    from fmpy import read_model_description
    md = read_model_description(str(fmu3d))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    start = {**FREE, "catheter.GJ": GJ, "tip.M_ext[1]": M}
    names = ["tip.x", "tip.roll", "proximal.roll", "proximal.M_x", "energy.joints"]
    cmd = ["env", "-i", "PATH=/usr/bin:/bin", str(c_host(tmp_path)), str(unz), "CatheterVessel3D",
           md.guid, "1", "0.001", *(f"{vr[k]}={x!r}" for k, x in start.items()), "--",
           *(str(vr[n]) for n in names)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1])
    assert res["status"] == [0, 0, 0, 0]
    ref = runs["torsion"][1]
    for n in names:
        got = res["out"][str(vr[n])]
        assert abs(got - ref[n]) <= 1e-12 * max(abs(ref[n]), 1e-300), (n, got, ref[n])
