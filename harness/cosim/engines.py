"""Run the co-simulation SSP (models/cosim) in one engine, in a child process.

A process that loaded a numpy-using pythonfmu FMU often aborts at exit, so each run is a
child process (harness.child.call): `run(engine, ssp, variant, dt, t_end)`. The result is
{"time": [...], "<component>.<variable>": [...], ...} at the communication points t_k = k dt, k = 1..N (after each step), for every connector of
the variant's SSD, plus "wall_s".

Engines (both use the SSP as it is, both are Jacobi masters: every component steps from
the outputs of the others at t_k):
- "libcosim": libcosimpy `CosimExecution.from_ssp_file` on the variant's .ssd inside the
  extracted .ssp (fixed-step algorithm, step in integer ns), last-value observer read
  after each step.
- "fmpy": `fmpy.ssp.simulation.simulate_ssp`. It reads only SystemStructure.ssd and
  ignores ParameterBindings, so the variant's bindings are read here (the project's SSV
  reader, catheter_physics.read_ssv) and passed as its `parameter_set`, prefixed with the
  component names.
"""
from __future__ import annotations

import tempfile
import time
import zipfile
from pathlib import Path
import xml.etree.ElementTree as ET

from .. import child

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}


class EngineFailed(RuntimeError):
    pass


# ---- parent side -----------------------------------------------------------------------
def _in_child(what: str, target: str, timeout: float, **kw) -> dict:
    try:
        return child.call(f"harness.cosim.engines:{target}", timeout=timeout, **kw)
    except child.ChildFailed as e:
        raise EngineFailed(f"{what}: {e}") from None


def run(engine: str, ssp, variant: str = "SystemStructure", dt: float = 1e-3,
        t_end: float = 1.0, timeout: float = 900) -> dict:
    """Run `variant` (an .ssd name in the .ssp, without extension) of `ssp` in `engine`
    ('libcosim' | 'fmpy') with communication step dt up to t_end, in a child process."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (known: {', '.join(ENGINES)})")
    return _in_child(f"{engine} {variant} dt={dt}", "run_engine", timeout, engine=engine,
                     ssp=str(ssp), variant=variant, dt=dt, t_end=t_end)


def drive_alone(fmu, start: dict, steps: list, timeout: float = 600) -> dict:
    """run_drive_alone in a child process."""
    return _in_child(f"drive alone {fmu}", "run_drive_alone", timeout, fmu=str(fmu),
                     start=start, steps=steps)


# ---- child side ------------------------------------------------------------------------
def connectors(ssd_text: str) -> list:
    """[(component, connector, kind, type)] of an SSD."""
    root = ET.fromstring(ssd_text)
    out = []
    for comp in root.iter(f"{{{NS['ssd']}}}Component"):
        for c in comp.iter(f"{{{NS['ssd']}}}Connector"):
            typ = "Real"
            for el in c:
                typ = el.tag.split("}")[1]
            out.append((comp.get("name"), c.get("name"), c.get("kind"), typ))
    return out


def bindings(ssd_text: str) -> list:
    """[(component, source)] of the ParameterBindings of an SSD."""
    root = ET.fromstring(ssd_text)
    return [(comp.get("name"), b.get("source"))
            for comp in root.iter(f"{{{NS['ssd']}}}Component")
            for b in comp.iter(f"{{{NS['ssd']}}}ParameterBinding") if b.get("source")]


def _steps(dt, t_end) -> int:
    n = int(round(t_end / dt))
    if n < 1 or abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"t_end = {t_end} is not a multiple of dt = {dt}")
    return n


def run_libcosim(ssp: str, variant: str, dt: float, t_end: float) -> dict:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    n = _steps(dt, t_end)
    step_ns = int(round(dt * 1e9))
    if abs(step_ns - dt * 1e9) > 1e-6:
        raise ValueError(f"dt = {dt} s is not a whole number of ns")
    tmp = tempfile.mkdtemp(prefix="cosim_ssp_")
    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp)
    ssd = Path(tmp) / f"{variant}.ssd"
    conns = connectors(ssd.read_text())
    ex = CosimExecution.from_ssp_file(str(ssd), step_size=step_ns)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    plan = {}   # slave index -> (real [(key, vr)], integer [(key, vr)])
    for comp, name, kind, typ in conns:
        idx = ex.slave_index_from_instance_name(comp)
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        reals, ints = plan.setdefault(idx, ([], []))
        (ints if typ == "Integer" else reals).append((f"{comp}.{name}", refs[name]))
    out = {"time": []}
    for reals, ints in plan.values():
        for key, _ in reals + ints:
            out[key] = []
    t0 = time.time()
    for k in range(n):
        if not ex.step():
            raise RuntimeError(f"libcosim step {k + 1} failed (t = {k * dt})")
        out["time"].append(ex.status().current_time * 1e-9)
        for idx, (reals, ints) in plan.items():
            if reals:
                vals = obs.last_real_values(idx, [vr for _, vr in reals])
                for (key, _), v in zip(reals, vals):
                    out[key].append(float(v))
            if ints:
                vals = obs.last_integer_values(idx, [vr for _, vr in ints])
                for (key, _), v in zip(ints, vals):
                    out[key].append(int(v))
    out["wall_s"] = time.time() - t0
    return out


def run_fmpy(ssp: str, variant: str, dt: float, t_end: float) -> dict:
    from catheter_physics import read_ssv
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    n = _steps(dt, t_end)
    with zipfile.ZipFile(ssp) as z:
        text = z.read(f"{variant}.ssd").decode()
        default = z.read("SystemStructure.ssd").decode()
    # simulate_ssp runs SystemStructure.ssd: a variant may differ only in its bindings
    if connectors(text) != connectors(default):
        raise ValueError(f"variant {variant} differs from SystemStructure.ssd in more than "
                         "its parameter bindings: fmpy.ssp cannot run it")
    ps = ParameterSet(name=variant)
    with zipfile.ZipFile(ssp) as z:
        for comp, source in bindings(text):
            for name, v in read_ssv(z.open(source)).items():  # values as fmpy's reader gives
                ps.parameters.append(Parameter(
                    name=f"{comp}.{name}", type="Integer" if isinstance(v, int) else "Real",
                    value=str(v) if isinstance(v, int) else repr(v)))
    t0 = time.time()
    # simulate_ssp steps while time < stop_time with time += dt: stop half a step early
    res = simulate_ssp(ssp, start_time=0.0, stop_time=(n - 0.5) * dt, step_size=dt,
                       parameter_set=ps)
    wall = time.time() - t0
    if len(res) != n:
        raise RuntimeError(f"fmpy made {len(res)} steps, expected {n}")
    # its rows are labelled with the time at the start of the step they end
    out = {"time": [float(t) + dt for t in res["time"]]}
    for comp, name, kind, typ in connectors(text):
        key = f"{comp}.{name}"
        out[key] = [int(x) if typ == "Integer" else float(x) for x in res[key]]
    out["wall_s"] = wall
    return out


def run_drive_alone(fmu: str, start: dict, steps: list) -> dict:
    """The CatheterDrive FMU alone in fmpy (FMU2Slave): `start` values, then `steps` =
    [(dt, v_command, F_load), ...]; returns the outputs after each step."""
    s = child.Slave(fmu, start=start, instance_name="drive")
    outs = s.outputs()
    res = {"time": []}
    res.update({n: [] for n in outs})
    t = 0.0
    for dt, v, F in steps:
        s.set({"v_command": v, "F_load": F})
        s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        t += dt
        res["time"].append(t)
        for n, x in s.get(outs).items():
            res[n].append(x)
    return res


def run_engine(engine: str, ssp: str, variant: str, dt: float, t_end: float) -> dict:
    res = ENGINES[engine](ssp, variant, float(dt), float(t_end))
    res.update(engine=engine, variant=variant, dt=dt)
    return res


ENGINES = {"libcosim": run_libcosim, "fmpy": run_fmpy}
