"""Running a sweep on dask.distributed: the missing points of its table, on a
LocalCluster of single-threaded worker processes or a running scheduler."""
from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

from .. import simulate
from .design import points
from .spec import STATUS_FAILED, STATUS_OK, Sweep, check_variables
from .table import cell, columns, finish, read_results
from .worker import run_point

def client_for(scheduler=None, workers=None):
    """A dask Client: on the scheduler at `scheduler`, else on a new LocalCluster of
    `workers` (default: all cores) single-threaded worker processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers or simulate.default_workers(), processes=True,
                           threads_per_worker=1, dashboard_address=":0")
    return Client(cluster)


def run(sw: Sweep, out, scheduler=None, workers=None, retry_failed=False, progress=True,
        client=None, fmu=None, limit=None) -> dict:
    """Run the sweep's missing points into out/results.csv; returns a summary. `client`:
    an existing dask Client to use; `limit`: submit at most this many runs (tests)."""
    from dask.distributed import as_completed
    from fmpy import read_model_description
    from tqdm import tqdm

    fmu = Path(fmu or sw.fmu or simulate.fmu_path())
    check_variables(sw, read_model_description(str(fmu)))  # reads the XML, loads nothing
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "results.csv"
    pts = points(sw)
    old = {r["id"]: r for r in read_results(table)}
    ids = {p["id"] for p in pts}
    done = {i for i, r in old.items() if i in ids and (r["status"] == STATUS_OK or
                                                        (r["status"] and not retry_failed))}
    todo = [p for p in pts if p["id"] not in done]
    if limit is not None:
        todo = todo[:limit]
    axes = {a.name: a for a in sw.axes}
    rows = {}
    for p in pts:  # the table's rows: the design's, with results where there are
        r = {"id": p["id"], "role": p["role"], "index": str(p["index"]), "base": p["base"] or "",
             "status": "", **{k: cell(k, v, axes) for k, v in p["point"].items() if k in axes}}
        if p["id"] in done:
            r.update({k: v for k, v in old[p["id"]].items() if k not in r or k == "status"})
        rows[p["id"]] = r
    print(f"sweep {sw.name}: {len(pts)} runs ({len(done)} already in {table}), "
          f"{len(todo)} to run on {fmu.name}", file=sys.stderr)
    t0 = time.perf_counter()
    n_failed = 0
    if todo:
        own = client is None
        client = client or client_for(scheduler, workers)
        try:
            print(f"dask dashboard: {client.dashboard_link}"
                  + ("" if _has_bokeh() else " (served only with bokeh installed)"),
                  file=sys.stderr)
            cols = columns(sw)
            finish(sw, table, list(rows.values()))  # the table as it stands (resumable)
            fut = [client.submit(run_point, str(fmu.resolve()), p["job"], key=f"run-{p['id']}",
                                 pure=False) for p in todo]
            with open(table, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
                for fu in tqdm(as_completed(fut), total=len(fut), desc=f"sweep {sw.name}",
                               unit="run", disable=not progress, file=sys.stderr):
                    try:
                        res = fu.result()
                    except Exception as e:  # the worker died (e.g. a crash in the FMU)
                        res = {"id": fu.key[4:], "status": STATUS_FAILED,
                               "message": f"worker lost: {type(e).__name__}: {e}"}
                    n_failed += res["status"] != STATUS_OK
                    rows[res["id"]].update({k: (v if isinstance(v, str) else repr(v))
                                            for k, v in res.items()})
                    w.writerow(rows[res["id"]])
                    f.flush()
        finally:
            if own:
                close(client)
    elapsed = time.perf_counter() - t0
    finish(sw, table, list(rows.values()))
    return {"table": table, "runs": len(pts), "skipped": len(done), "ran": len(todo),
            "failed": n_failed, "seconds": elapsed}


def _has_bokeh() -> bool:
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


def close(client) -> None:
    """Close the client and its LocalCluster (errors while closing do not fail the sweep:
    its results are already written)."""
    cluster = client.cluster
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception as e:  # noqa: BLE001 - the results are written already
        print(f"warning: closing the dask cluster: {e}", file=sys.stderr)
