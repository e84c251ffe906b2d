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
    # the contact step's cost against the fixed step, in the same run
    section = md.split("## The contact step")[1].split("## ")[0]
    fixed = [r for r in section.splitlines() if "| fixed step (contact step off) |" in r]
    assert len(fixed) == 2 and all("| 1.00 |" in r for r in fixed)
    png = tmp_path / "speed_vs_error.png"
    assert png.is_file() and png.stat().st_size > 10_000
    # the peers' step rule (0.9 x the bisected stable step) is above dt = auto, which is
    # 0.7 x a bound that lies below the stable step
    dts = {}
    for line in md.split("## Problem 2")[0].splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| stalkdem | rigid") and cells[4] != "-":
            dts[(cells[2], int(cells[3]))] = float(cells[4])
    for n in (5, 10):
        assert dts[("0.9x stable", n)] > dts[("1 auto", n)], dts
    # the report is rewritten from the saved measurements alone, identically
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "speed_vs_error.py"),
                        "--report-only", "--out", str(tmp_path)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    again = (tmp_path / "speed_vs_error.md").read_text()
    assert again.splitlines()[3:] == md.splitlines()[3:]
