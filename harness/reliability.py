"""`python -m harness reliability`: docs/reliability.json (written by
tests/test_robustness.py) -> docs/reliability.md, the README "Reliability" section."""


def render(doc: dict) -> str:
    lines = ["## Reliability", "",
             "Figures from the last run of `pytest tests/test_robustness.py` (built FMU in fmpy).", ""]
    b = doc.get("bad_values")
    if b:
        lines.append(f"- Bad values tried: {b['cases']} ({b['while_stepping']} while stepping, "
                     f"{b['at_initialization']} at initialization) over {len(b['variables'])} "
                     "variables; each refused (discard/error) with a message naming variable and value.")
    r = doc.get("refused_initialization")
    if r:
        lines.append(f"- Outputs after a refused initialization: finite in {r['finite_outputs']} of "
                     f"{r['cases']} cases (before initialization too): the start-value outputs at "
                     f"t = 0, while doStep keeps refusing ({r['refused_at_doStep']} cases refused "
                     "at doStep); never a NaN.")
    s = doc.get("step_sizes")
    if s:
        lines.append(f"- Communication steps accepted: {', '.join(f'{h:g} s' for h in s['accepted'])}, "
                     f"and a variable-step master ({s['mixed_master_steps']} mixed steps); refused: "
                     f"{', '.join(s['refused'])}. Tip deviation 0.1 s vs 1 ms steps: "
                     f"{s['tip_dev_0.1s_vs_1ms_m']:.3g} m (tolerance {s['tip_dev_tolerance_m']:g} m).")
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
