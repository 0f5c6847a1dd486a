"""benchmarks/fmu_overhead.py, shortened (n = 20, one round, 30 steps): it builds its FMUs
(the product and a no-op floor with as many outputs), runs numpy and numba child
processes, and writes its table with the machine and its load."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_fmu_overhead_benchmark_runs(tmp_path):
    out = tmp_path / "fmu_overhead.md"
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fmu_overhead.py"),
                        "--ns", "20", "--rounds", "1", "--window", "30", "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    md = out.read_text()
    for row in ("| 20 | no-op |", "| 20 | stubbed |", "| 20 | numpy |", "| 20 | numba |"):
        assert row in md and row in p.stdout
    assert "Load average" in md and "Machine:" in md and "n = 20:" in md
