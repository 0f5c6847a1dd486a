"""The reliability report: `python -m harness reliability --run-tests` runs the
reliability tests (tests/test_robustness.py, tests/test_fmi_adversarial.py,
tests/test_hosts.py) with CATHETER_RELIABILITY_JSON pointing at --json (default
docs/reliability.json), where they record their counts and figures (`record`), and renders
--out (default docs/reliability.md) from it (`render`; without --run-tests it renders only). A
plain test run records nothing, so it never writes the repository."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = "CATHETER_RELIABILITY_JSON"
TESTS = ["tests/test_robustness.py", "tests/test_fmi_adversarial.py", "tests/test_hosts.py"]
STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", None: "NULL"}


def record(section: str, data: dict) -> None:
    """Merge one test's counts/figures into $CATHETER_RELIABILITY_JSON (if set)."""
    path = os.environ.get(ENV)
    if not path:
        return
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        doc = {}
    doc[section] = data
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")


def run_tests(json_path: Path) -> int:
    """Run the reliability tests recording into json_path (written afresh); pytest's
    exit status."""
    json_path = Path(json_path).resolve()
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.unlink(missing_ok=True)
    env = {**os.environ, ENV: str(json_path)}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           *TESTS], cwd=ROOT, env=env).returncode


def render(doc: dict, previous: str = "") -> str:
    """The generated "## Reliability" section, followed by the hand-written sections of
    `previous` (the file it replaces: every "## " section but the generated one)."""
    kept = [sec for sec in ("\n" + previous).split("\n## ")[1:]
            if not sec.startswith("Reliability\n")]
    return _generated(doc) + "".join("\n## " + sec.rstrip("\n") + "\n" for sec in kept)


def _generated(doc: dict) -> str:
    lines = ["## Reliability", "",
             "Figures recorded by `python -m harness reliability --run-tests` (it runs "
             + ", ".join(f"`{t}`" for t in TESTS) + " on a fresh build).", ""]
    hosts = {k.split(":", 1)[1]: v for k, v in doc.items() if k.startswith("hosts:")}
    if hosts:
        lines.append("- FMI hosts, no environment set-up (no LD_PRELOAD, PYTHONPATH or "
                     "PYTHONHOME): " + "; ".join(
                         f"{name}: exit status 0 in {h['exit_0']}/{h['runs']} fresh processes, "
                         f"largest deviation from fmpy {h['max_abs_dev']:.2g} "
                         f"({h['compared']})" for name, h in sorted(hosts.items())) + ".")
    adv = {f"{k.split(':', 1)[1]}: {case}": st for k, v in doc.items()
           if k.startswith("adversarial:") for case, st in v.items()}
    if adv:
        lines.append(f"- Adversarial host calls ({len(adv)} cases, each with the status FMI 2.0 "
                     "asks for, the instance usable afterwards):")
        lines += [f"  - {case}: {STATUS.get(st, st)}" for case, st in sorted(adv.items())]
    b = doc.get("bad_values")
    if b:
        lines.append(f"- Bad values tried: {b['cases']} ({b['while_stepping']} while stepping, "
                     f"{b['at_initialization']} at initialization) over {len(b['variables'])} "
                     "variables; each refused with a message naming variable and value: while "
                     "stepping by doStep (fmi2Discard, state unchanged), at initialization by "
                     "exitInitializationMode (fmi2Error, the instance stays in Initialization "
                     "Mode).")
    r = doc.get("refused_initialization")
    if r:
        lines.append(f"- Outputs after a refused initialization: finite in {r['finite_outputs']} of "
                     f"{r['cases']} cases: the start-value outputs at t = 0, while doStep is "
                     f"refused ({r['refused_at_doStep']} cases); never a NaN. Before "
                     "initialization a get is an fmi2Error (FMI 2.0 allows it from "
                     "Initialization Mode on).")
    s = doc.get("step_sizes")
    if s:
        lines.append(f"- Communication steps accepted: {', '.join(f'{h:g} s' for h in s['accepted'])}, "
                     f"and a variable-step master ({s['mixed_master_steps']} mixed steps); refused: "
                     f"{', '.join(s['refused'])}. Tip deviation 0.1 s vs 1 ms steps: "
                     f"{s['tip_dev_0.1s_vs_1ms_m']:.3g} m (tolerance {s['tip_dev_tolerance_m']:g} m; 0 by "
                     "construction: the physics sub-steps at 1 ms whatever the communication "
                     "step, tests/test_solvers.py measures the solver's own step order).")
    d = doc.get("determinism")
    if d:
        lines.append(f"- Determinism: {d['processes']} processes, {d['steps_compared']} steps x "
                     f"{d['outputs_per_step']} outputs bitwise equal; serialized state "
                     f"({d['state_bytes']} bytes) continues bitwise in another process.")
    i = doc.get("instances")
    if i:
        lines.append(f"- {i['interleaved']} instances ({i['links']} links) stepped interleaved, "
                     "each bitwise equal to its solo run.")
    m = doc.get("instantiate_free")
    if m:
        lines.append(f"- Instantiate/free {m['cycles']} times: RSS growth "
                     f"{m['rss_growth_MB_50_to_500']} MB (bound {m['bound_MB']} MB).")
    h = doc.get("hard_runs")
    if h:
        lines.append("- Hard runs, no NaN, finite forces: " + "; ".join(
            f"{k} (max force {v['max_force_N']:.3g} N)" for k, v in sorted(h.items())) + ".")
    p = doc.get("polyline_run")
    if p:
        lines.append(f"- Polyline vessel `{p['vessel']}` ({p['links']} links, {p['dt_s'] * 1e3:g} ms "
                     f"steps): {p['insert_mm']:g} mm insertion, {p['retract_mm']:g} mm retraction, "
                     f"{p['steps']} steps, no NaN, max force {p['max_force_N']:.3g} N; elastic "
                     f"energy (max {p['max_elastic_energy_J'] * 1e6:.3g} uJ) never above the base "
                     f"work done so far ({p['base_work_J'] * 1e6:.3g} uJ at the end). The long run (200 links, "
                     "50 mm through `tortuous.csv`) is in benchmarks/long_run.md.")
    e = doc.get("escape")
    if e:
        lines.append(f"- Escape: pushed {e['past_end_mm']:.2g} mm past the polyline's last point, "
                     f"the catheter follows the end ray (lateral offset {e['max_lateral_offset_mm']:.2g} "
                     f"mm, clearance {e['clearance_mm']:g} mm), max force {e['max_force_N']:.3g} N, "
                     "no NaN.")
    f = doc.get("fuzz")
    if f:
        lines.append(f"- Hypothesis fuzz: {f['examples']} input sequences ({f['ops']} operations, "
                     f"{f['refused_steps']} refused steps) through {f['instances']} instance.")
    return "\n".join(lines) + "\n"
