"""The benchmarks' committed tables (benchmarks/*.md), read as committed: each names the
command that writes it, the machine and its load; fmu_overhead.md has, for every n it
measured, the rows its text compares (no-op floor, stubbed, numpy, numba). That the
script still runs is the slow test, benchmarks/fmu_overhead.py shortened."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py"))


@pytest.mark.parametrize("name", SCRIPTS)
def test_benchmark_table_is_committed_with_its_command_machine_and_load(name):
    md = (BENCH / f"{name}.md").read_text()
    assert f"python benchmarks/{name}.py" in md
    assert re.search(r"load average", md, re.I), f"{name}.md does not give the load"
    assert re.search(r"Machine:|\d+ CPUs|\d+ cores", md), f"{name}.md does not name the machine"


def test_fmu_overhead_table_has_the_compared_rows_for_each_n():
    md = (BENCH / "fmu_overhead.md").read_text()
    ns = sorted({int(n) for n in re.findall(r"^\| (\d+) \| (?:no-op|numba) \|", md, re.M)})
    assert ns[0] == 20 and ns[-1] == 1000, ns
    for n in ns:
        for row in ("no-op", "stubbed", "numpy", "numba"):
            assert f"| {n} | {row} |" in md, (n, row)


@pytest.mark.slow
def test_fmu_overhead_benchmark_runs(tmp_path):
    """n = 20, one round, 30 steps: it builds its FMUs (the product and a no-op floor with
    as many outputs), runs numpy and numba child processes, and writes its table."""
    out = tmp_path / "fmu_overhead.md"
    p = subprocess.run([sys.executable, str(BENCH / "fmu_overhead.py"),
                        "--ns", "20", "--rounds", "1", "--window", "30", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    md = out.read_text()
    for row in ("| 20 | no-op |", "| 20 | stubbed |", "| 20 | numpy |", "| 20 | numba |"):
        assert row in md and row in p.stdout
    assert "Load average" in md and "Machine:" in md and "n = 20:" in md
