"""Long run: a long insertion through a tortuous polyline vessel, with the built FMU.

    python benchmarks/long_run.py [--links 200] [--vessel models/vessels/tortuous.csv]
                                  [--insert 0.05] [--retract 0.01] [--speed 5e-3] [--dt 1e-3]

Builds CatheterVessel with `build_fmu.py --links N --vessel CSV` (temp dir), then runs it in
fmpy in a child process (docs/model.md §8: FMU processes may abort at exit): insertion of `--insert`
m at `--speed` m/s, then retraction of `--retract` m at the same speed, communication step
`--dt` (the FMU sub-steps at <= 1 ms). Every step checks the outputs for NaN/inf and
collects: max forces, contact count and penetration, the elastic energy
E = 0.5 K_c sum(q_i^2), the base work W = sum(F_x v dt), and the tip's position against the
vessel's last point and end ray (escape: the vessel's end segments continue as straight
rays, vessel.py). Writes benchmarks/long_run.md (and long_run.json) with the measured figures.
Too slow for CI at 200 links (minutes); tests/test_robustness.py runs a short version.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

# The run, executed in a child (tests/fmu_util.run_py); also used by tests/test_robustness.py.
CHILD = """
import math, time
from fmu_util import Slave, emit
fmu, insert, retract, v, h, K_c = {fmu!r}, {insert!r}, {retract!r}, {speed!r}, {dt!r}, {K_c!r}
end_pt, end_dir, clearance = {end_pt!r}, {end_dir!r}, {clearance!r}
start = {start!r}
s = Slave(fmu, start=start, instance_name="long")
names = s.outputs()
n = sum(1 for x in names if x.startswith("joint.q["))
qn = ["joint.q[%d]" % i for i in range(1, n + 1)]
scal = ["tip.x", "tip.y", "proximal.x", "proximal.F_x", "contact.F_n", "contact.F_t",
        "contact.count", "contact.max_penetration", "contact.jammed"]
vr = [s.vr(x) for x in scal + qn]
n_in, n_out = round(insert / (v * h)), round(retract / (v * h))
t, bad, nan_at, W = 0.0, [], None, 0.0
m = dict(F_x=0.0, F_n=0.0, F_t=0.0, count=0, pen=0.0, E=0.0, jammed=0, lat=0.0, W_minus_E=0.0)
rows, past = [], None
every = max(1, round(1e-3 / (v * h)))          # a row per mm of base travel
t0 = time.perf_counter()
for k in range(n_in + n_out):
    u = v if k < n_in else -v
    s.fmu.setReal([s.vr("v_proximal")], [u])
    rc = s.step(t, h)
    if rc:
        bad.append((t, rc)); break
    t += h
    vals = s.fmu.getReal(vr[:6] + vr[7:8] + vr[9:])
    ints = s.fmu.getInteger([vr[6], vr[8]])
    tx, ty, xb, Fx, Fn, Ft, pen = vals[:7]
    q = vals[7:]
    if not all(map(math.isfinite, vals)):
        nan_at = t; break
    E = 0.5 * K_c * sum(x * x for x in q)
    W += Fx * u * h
    # tip against the end ray: along-ray distance past the last point, lateral offset
    dx, dy = tx - end_pt[0], ty - end_pt[1]
    along = dx * end_dir[0] + dy * end_dir[1]
    lat = abs(-dx * end_dir[1] + dy * end_dir[0])
    if along > 0:
        past = max(past or 0.0, along); m["lat"] = max(m["lat"], lat)
    m.update(F_x=max(m["F_x"], abs(Fx)), F_n=max(m["F_n"], Fn), F_t=max(m["F_t"], Ft),
             count=max(m["count"], ints[0]), pen=max(m["pen"], pen), E=max(m["E"], E),
             jammed=max(m["jammed"], ints[1]), W_minus_E=min(m["W_minus_E"], W - E))
    if (k + 1) % every == 0:
        rows.append(dict(t=t, x_b=xb, tip_x=tx, tip_y=ty, F_x=Fx, F_n=Fn, count=ints[0],
                         E=E, W=W, along=along, lat=lat))
wall = time.perf_counter() - t0
emit(dict(steps=k + 1, planned=n_in + n_out, bad=bad, nan_at=nan_at, wall_s=wall, n=n,
          max=m, W=W, E_end=rows[-1]["E"] if rows else None, past_end=past, rows=rows,
          errors=s.messages(2)[:5]))
"""


def vessel_geometry(csv_path: Path, n_links: int, link_length: float = 1e-4):
    """End point and unit direction of the last segment, the clearance R_v - R_c, R_v,
    the polyline's length and its first segment's end x (the base must stay before it)."""
    import csv
    rows = list(csv.DictReader(open(csv_path)))
    P = [(float(r["x_m"]), float(r["y_m"])) for r in rows]
    (ax, ay), (bx, by) = P[-2], P[-1]
    L = math.hypot(bx - ax, by - ay)
    R_v = min(float(r["R_v_m"]) for r in rows) if "R_v_m" in rows[0] else 5e-4
    s = sum(math.hypot(P[i + 1][0] - P[i][0], P[i + 1][1] - P[i][1]) for i in range(len(P) - 1))
    return P[-1], ((bx - ax) / L, (by - ay) / L), R_v - 5e-4, R_v, s, P[1][0]


def kinks(csv_path: Path) -> list:
    """The polyline's turning angles at its inner points, deg."""
    import csv
    P = [(float(r["x_m"]), float(r["y_m"])) for r in csv.DictReader(open(csv_path))]
    h = [math.atan2(P[i + 1][1] - P[i][1], P[i + 1][0] - P[i][0]) for i in range(len(P) - 1)]
    return [math.degrees(b - a) for a, b in zip(h, h[1:])]


def child_code(fmu, n_links, vessel, insert, retract, speed, dt, start=None):
    end_pt, end_dir, clearance, *_ = vessel_geometry(Path(vessel), n_links)
    return CHILD.format(fmu=str(fmu), insert=insert, retract=retract, speed=speed, dt=dt,
                        K_c=8.9e-3, end_pt=end_pt, end_dir=end_dir, clearance=clearance,
                        start=start or {})


def build(n_links: int, vessel: Path, out: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--links", str(n_links),
                    "--vessel", str(vessel), "--out", str(out)], check=True,
                   capture_output=True)
    return time.perf_counter() - t0


def report(a, res, build_s, dt) -> str:
    _, _, clearance, R_v, length, straight = vessel_geometry(Path(a.vessel), a.links)
    m = res["max"]
    ok = not res["bad"] and res["nan_at"] is None and res["steps"] == res["planned"]
    sim = res["steps"] * dt
    L = [f"### Communication step {dt * 1e3:g} ms", "",
         f"- Scenario: insertion of {a.insert * 1e3:g} mm at {a.speed * 1e3:g} mm/s, then "
         f"retraction of {a.retract * 1e3:g} mm; communication step {dt * 1e3:g} ms "
         f"(the FMU sub-steps at <= 1 ms); {res['n']} links of 0.1 mm (catheter "
         f"{res['n'] * 0.1:g} mm); vessel: {length * 1e3:.1f} mm polyline from the base's start, "
         f"straight for the first {straight * 1e3:g} mm (the base is driven along x), then "
         f"{len(kinks(Path(a.vessel)))} bends of "
         f"{', '.join(f'{k:+.0f}' for k in kinks(Path(a.vessel)))} deg, "
         f"R_v = {R_v * 1e3:g} mm (clearance {clearance * 1e3:g} mm), K_v = 0.5 N/mm^1.5 "
         "(default), mu_s0/mu_d0 = 0.08/0.04.",
         f"- Result: {'completed' if ok else 'FAILED'}: {res['steps']} of {res['planned']} "
         f"steps ({sim:g} s simulated), refused steps {res['bad'] or 'none'}, first NaN/inf "
         f"output: {res['nan_at'] or 'none'}.",
         f"- Wall time: {res['wall_s']:.1f} s ({res['wall_s'] / res['steps'] * 1e3:.2f} ms per "
         f"communication step; {pace(res['wall_s'], sim)}: {res['wall_s']:.1f} s of wall "
         f"time for {sim:g} s simulated).",
         f"- Forces: max |proximal.F_x| {m['F_x'] * 1e3:.3g} mN, max contact.F_n "
         f"{m['F_n'] * 1e3:.3g} mN, max contact.F_t {m['F_t'] * 1e3:.3g} mN; up to "
         f"{m['count']} points in contact, max penetration {m['pen'] * 1e6:.3g} µm, "
         f"jammed points (max) {m['jammed']}.",
         f"- Energy: elastic energy 0.5 K_c sum(q^2) max {m['E'] * 1e6:.4g} µJ, at the end "
         f"{(res['E_end'] or 0) * 1e6:.4g} µJ; base work sum(F_x v dt) {res['W'] * 1e6:.4g} µJ "
         f"({'>' if res['W'] > 0 else '<='} 0); min over the run of W - E (the dissipated "
         f"energy, >= 0 for a passive model): {m['W_minus_E'] * 1e6:.3g} µJ.",
         ("- Escape: the tip went up to "
          f"{res['past_end'] * 1e3:.3g} mm past the vessel's last point, along the end ray "
          f"(max lateral offset {m['lat'] * 1e3:.3g} mm, clearance {clearance * 1e3:g} mm): "
          "beyond the polyline the vessel continues as a straight ray (vessel.py, 1 m), so "
          "the catheter simply follows it; no crash, no NaN."
          if res["past_end"] else "- Escape: the tip stayed inside the polyline."), "",
         f"Every {max(1, len(res['rows']) // 30)} mm of base travel:", "",
         "| t s | x_b mm | tip x mm | tip y mm | F_x mN | F_n mN | contacts | E µJ | W µJ |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"][::max(1, len(res["rows"]) // 30)]:
        L.append(f"| {r['t']:.3f} | {r['x_b'] * 1e3:.2f} | {r['tip_x'] * 1e3:.3f} | "
                 f"{r['tip_y'] * 1e3:.3f} | {r['F_x'] * 1e3:.3g} | {r['F_n'] * 1e3:.3g} | "
                 f"{r['count']} | {r['E'] * 1e6:.4g} | {r['W'] * 1e6:.4g} |")
    if res["errors"]:
        L += ["", "FMU errors: " + "; ".join(res["errors"])]
    return "\n".join(L) + "\n"


def pace(wall: float, sim: float) -> str:
    """'7.3 x slower than real time' (wall > simulated) or '2 x faster than real time'."""
    return (f"{wall / sim:.1f} x slower than real time" if wall >= sim
            else f"{sim / wall:.1f} x faster than real time")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--links", type=int, default=200)
    ap.add_argument("--vessel", default="models/vessels/tortuous.csv")
    ap.add_argument("--insert", type=float, default=0.05, help="m (0.05)")
    ap.add_argument("--retract", type=float, default=0.01, help="m (0.01)")
    ap.add_argument("--speed", type=float, default=5e-3, help="m/s (5e-3)")
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3, 1e-2],
                    help="communication steps, s, one run each (1e-3 1e-2)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "long_run.md"))
    a = ap.parse_args(argv)
    from fmu_util import run_py
    parts, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(tmp) / "CatheterVessel_long.fmu"
        build_s = build(a.links, ROOT / a.vessel, fmu)
        for dt in a.dt:
            res = run_py(child_code(fmu, a.links, ROOT / a.vessel, a.insert, a.retract,
                                    a.speed, dt), timeout=6 * 3600)
            parts.append(report(a, res, build_s, dt))
            results[f"{dt:g}"] = res
    head = [f"## Long run: {a.insert * 1e3:g} mm insertion through `{Path(a.vessel).name}`", "",
            f"Measured by `python benchmarks/long_run.py` on {datetime.date.today()} "
            f"({platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
            f"load average {os.getloadavg()[0]:.2f} at the end: other jobs were running); "
            f"CatheterVessel FMU built with `--links {a.links} --vessel {a.vessel}` "
            f"({build_s:.1f} s), run in fmpy, one run per communication step.", ""]
    text = "\n".join(head) + "\n" + "\n".join(parts)
    Path(a.out).write_text(text)
    Path(a.out).with_suffix(".json").write_text(json.dumps(results, indent=1) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
