"""The speed-vs-error benchmark runs (its quick version) and writes its table and chart.
Speed itself is measured by the benchmark, never asserted here."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmark_writes_table_and_chart(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "speed_vs_error.py"),
                        "--quick", "--out", str(tmp_path)], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    md = (tmp_path / "speed_vs_error.md").read_text()
    assert "## Headline" in md
    for problem in ("Problem 1a", "Problem 1b", "Problem 2", "Problem 3"):
        assert problem in md
    rows = [line for line in md.splitlines() if line.startswith("| stalkdem | rigid")]
    assert rows and all("skipped" not in r for r in rows[:2])
    png = tmp_path / "speed_vs_error.png"
    assert png.is_file() and png.stat().st_size > 10_000
