"""harness.sweep: dask sweeps agree with serial runs, resume, record failures, and check
the sweep file before running. Short runs (0.02 s) on a 2-worker LocalCluster; this process
never loads the FMU (the dask workers and harness.simulate's subprocesses do)."""
import csv
import json
import math

import numpy as np
import pytest

from harness import paths, scenario, simulate, sweep

SCN = str(scenario.SCENARIO_DIR / "paper_TT_a05.json")
KV = 15811.388300841896


def _write(tmp_path, axes, name="s", **extra):
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps({"scenario": SCN, "stop_time": 0.02, "axes": axes,
                             "outputs": ["tip.x", "tip.y", "proximal.F_x"],
                             "times": [0.01, 0.02], **extra}))
    return sweep.load(p)


@pytest.fixture(scope="module")
def client():
    c = sweep.client_for(workers=2)
    yield c
    sweep.close(c)


@pytest.fixture(scope="module")
def small(tmp_path_factory, fmu, client):
    """A 12-point factorial sweep (with one baseline point per alpha that is a point)."""
    tmp = tmp_path_factory.mktemp("small")
    sw = _write(tmp, {"vessel.K_v": {"values": [0.5, 4, 32], "unit": "N/mm1.5"},
                      "vessel.alpha": {"values": [5, 25], "unit": "deg"},
                      "vessel.mu_d0": {"values": [0.03, 0.06]}},
                baseline={"vessel.K_v": KV})
    summary = sweep.run(sw, tmp / "out", client=client, fmu=fmu, progress=False)
    return sw, tmp, summary


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_dask_matches_serial(small, fmu, tmp_path):
    sw, _, summary = small
    assert summary["ran"] == 12 and summary["failed"] == 0
    rows = {r["id"]: r for r in _rows(summary["table"])}
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows.values())
    # serial: harness.simulate, a fresh FMU instance per run (no reset)
    jobs = []
    for p in sweep.points(sw):
        j = simulate.job(sw.scenario, tmp_path / f"{p['id']}.csv",
                         start_values=sweep.start_values(sw, p["point"]))
        j.update(name=p["id"], outputs=list(sw.outputs))
        jobs.append(j)
    reports = simulate.simulate(fmu, jobs, workers=1, progress=False)
    for pid, rep in reports.items():
        assert rep["ok"], rep
        res = simulate.read_result(rep["csv"])
        for name in sw.outputs:
            for t in sw.times:
                serial = float(np.interp(t, res["time"], res[name]))
                assert float(rows[pid][f"{name}@{t:g}"]) == pytest.approx(serial, rel=1e-12,
                                                                          abs=1e-18)
    # tip_dev: distance from the K_v = 0.5 point at the same alpha and mu_d0
    for r in rows.values():
        b = rows[r["base"]]
        d = math.hypot(float(r["tip.x@0.02"]) - float(b["tip.x@0.02"]),
                       float(r["tip.y@0.02"]) - float(b["tip.y@0.02"]))
        assert float(r["tip_dev@0.02"]) == pytest.approx(d, abs=1e-18)
    assert max(float(r["tip_dev@0.02"]) for r in rows.values()) > 0


def test_resume_runs_only_missing(small, fmu, client):
    sw, tmp, summary = small
    table = summary["table"]
    rows = _rows(table)
    before = {r["id"]: dict(r) for r in rows}
    # an interrupted sweep: the table lost its last 5 results (rows without a status)
    for r in rows[-5:]:
        for k in r:
            if k not in ("id", "role", "index", "base", *[a.name for a in sw.axes]):
                r[k] = ""
    with open(table, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    again = sweep.run(sw, tmp / "out", client=client, fmu=fmu, progress=False)
    assert (again["ran"], again["skipped"]) == (5, 7)
    after = {r["id"]: r for r in _rows(table)}
    assert after.keys() == before.keys()
    for pid, r in after.items():
        assert r["status"] == "ok"
        assert r["tip.y@0.02"] == before[pid]["tip.y@0.02"]
    assert sweep.run(sw, tmp / "out", client=client, fmu=fmu, progress=False)["ran"] == 0


def test_invalid_point_recorded_as_failed(tmp_path, fmu, client):
    sw = _write(tmp_path, {"vessel.K_v": {"values": [-1.0, KV, -2.0, 2 * KV]}})
    # through --scheduler ADDRESS: a Client of its own on the running cluster
    summary = sweep.run(sw, tmp_path / "out", scheduler=client.scheduler.address, fmu=fmu,
                        progress=False)
    assert summary["ran"] == 4 and summary["failed"] == 2
    rows = _rows(summary["table"])
    for r in rows:
        if float(r["vessel.K_v"]) < 0:
            assert r["status"] == "failed"
            assert "K_v" in r["message"], r["message"]
        else:  # the sweep went on, and an instance reset after a failure runs fine
            assert r["status"] == "ok" and float(r["tip.x@0.02"]) > 0


def test_unknown_variable_fails_before_running(tmp_path, fmu):
    sw = _write(tmp_path, {"vessel.Kv": {"values": [1e4, 2e4]}})
    with pytest.raises(scenario.ScenarioError, match=r"vessel\.Kv.*did you mean 'vessel\.K_v'"):
        sweep.run(sw, tmp_path / "out", fmu=fmu, progress=False)  # no client: none started
    assert not (tmp_path / "out" / "results.csv").exists()
    with pytest.raises(sweep.SweepError, match="unknown unit"):
        _write(tmp_path, {"vessel.K_v": {"values": [1], "unit": "psi"}}, name="u")
    with pytest.raises(sweep.SweepError, match="factorial design needs values"):
        _write(tmp_path, {"vessel.K_v": {"distribution": "uniform", "low": 1, "high": 2}},
               name="d")


def test_designs(tmp_path):
    axes = {"vessel.K_v": {"distribution": "loguniform", "low": 0.5, "high": 32,
                           "unit": "N/mm1.5"},
            "vessel.mu_s0": {"distribution": "normal", "mean": 0.1, "std": 0.01},
            "parameter_set": {"values": [str(paths.PARAMETERS / "TT.ssv"),
                                         str(paths.PARAMETERS / "TE.ssv")]}}
    lhs = sweep.design(_write(tmp_path, axes, design="lhs", samples=20, seed=3))
    assert len(lhs) == 20
    kv = np.log(sorted(p["vessel.K_v"] for p in lhs) / np.float64(0.5 * 1e3 ** 1.5))
    # Latin hypercube: one sample in each of the 20 equal strata of log K_v
    assert np.all(np.floor(kv / np.log(64) * 20) == np.arange(20))
    assert {p["parameter_set"] for p in lhs} == set(axes["parameter_set"]["values"])
    mc = sweep.design(_write(tmp_path, axes, design="monte_carlo", samples=50, seed=3))
    assert len(mc) == 50 and 0.09 < np.mean([p["vessel.mu_s0"] for p in mc]) < 0.11
