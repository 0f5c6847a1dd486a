"""The results table of a sweep (out/results.csv, and .parquet with pyarrow): one row
per run, written as results come in, so that an interrupted sweep resumes."""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from .spec import PSET, STATUS_OK, Sweep

def columns(sw: Sweep) -> list[str]:
    outs = [f"{o}@{t:g}" for o in sw.outputs for t in sw.times]
    dev = [f"tip_dev@{t:g}" for t in sw.times] if sw.baseline else []
    return ["id", "role", "index", "base", *[a.name for a in sw.axes], "status", *outs, *dev,
            "message", "sim_s", "sim_cpu_s", "reset_s", "extract_s", "instantiate_s", "worker"]


def read_results(path) -> list[dict]:
    """The rows of a results CSV (strings; '' for missing)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def cell(axis_name, v, axes):
    if axis_name == PSET:
        return Path(v).stem
    return repr(axes[axis_name].display(v))


def finish(sw: Sweep, table: Path, rows: list[dict]) -> None:
    """Rewrite the table with tip_dev (the tip's distance from its base run's) filled in;
    also as parquet if pyarrow is installed."""
    by_id = {r["id"]: r for r in rows}
    for r in rows:
        b = by_id.get(r.get("base") or "")
        for t in sw.times:
            key = f"tip_dev@{t:g}"
            if not sw.baseline:
                continue
            r[key] = ""
            if b and r["status"] == STATUS_OK and b["status"] == STATUS_OK:
                d = math.hypot(float(r[f"tip.x@{t:g}"]) - float(b[f"tip.x@{t:g}"]),
                               float(r[f"tip.y@{t:g}"]) - float(b[f"tip.y@{t:g}"]))
                r[key] = repr(d)
    cols = columns(sw)
    tmp = table.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["role"] != "point", int(r["index"]), r["id"])))
    os.replace(tmp, table)
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ImportError:
        return
    opts = pacsv.ConvertOptions(strings_can_be_null=True,
                                column_types={"id": pa.string(), "base": pa.string(),
                                              "message": pa.string()})
    pq.write_table(pacsv.read_csv(table, convert_options=opts), table.with_suffix(".parquet"))
