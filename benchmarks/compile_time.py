"""First-run compile time and end-to-end time of `stalkdem run` on the default scene.

    python benchmarks/compile_time.py      # about a minute; writes results/compile_time.md

The kernels are compiled by numba on first use and cached on disk. This runs
`stalkdem run` (the default scene, all writers) in fresh processes: first with an empty
numba cache (what a new install pays once), then with that cache filled (every later
run; the median of REPEATS). Reported: the process's wall time end to end, and of it the
time the run spent compiling or loading the kernels (Result.compile_time: the step and
force kernels and everything they call, :func:`stalkdem.compiling.compile_kernels`, on
a fresh cache with its fork compiling the contact law on the second core).
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: warm runs timed (the median is reported)
REPEATS = 5


def one_run(cache_dir: str, out_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "stalkdem.cli", "run", "-q", "-o", out_dir],
                       env=env, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"stalkdem run failed ({p.returncode}): {p.stderr[-2000:]}")
    summary = json.loads((Path(out_dir) / "summary.json").read_text())
    return {"wall_s": wall, "compile_s": summary.get("compile_time_s"),
            "stepping_s": summary.get("wall_time_s")}


def main() -> None:
    import stalkdem
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="stalkdem-numba-cache-") as cache, \
            tempfile.TemporaryDirectory(prefix="stalkdem-out-") as out:
        cold = one_run(cache, str(Path(out) / "cold"))
        warm = [one_run(cache, str(Path(out) / f"warm{i}")) for i in range(REPEATS)]
    med = {k: statistics.median(w[k] for w in warm if w[k] is not None)
           for k in ("wall_s", "compile_s", "stepping_s") if warm[0][k] is not None}
    now = datetime.datetime.now().astimezone()
    lines = ["# First-run compile time and `stalkdem run` end to end", "",
             f"Written by `benchmarks/compile_time.py` on {now:%Y-%m-%d %H:%M %Z}; "
             f"{platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}, stalkdem {stalkdem.__version__}. The default "
             "scene with every writer, in fresh processes. Load average (1/5/15 min) "
             "before: " + "/".join(f"{x:.2f}" for x in load_before) + ", after: "
             + "/".join(f"{x:.2f}" for x in os.getloadavg()) + " (the first run's "
             "compile uses both cores: a busy machine lengthens it).", "",
             "| run | end to end [s] | compiling the kernels, or loading them [s] | stepping [s] |",
             "|---|---|---|---|",
             f"| first (empty numba cache) | {cold['wall_s']:.2f} | "
             f"{cold['compile_s']:.2f} | {cold['stepping_s']:.3f} |",
             f"| later (cache filled; median of {REPEATS}) | {med['wall_s']:.2f} | "
             f"{med['compile_s']:.3f} | {med['stepping_s']:.3f} |",
             "", "Later runs, each: " + ", ".join(f"{w['wall_s']:.2f} s" for w in warm)
             + ".", ""]
    target = HERE / "results" / "compile_time.md"
    target.parent.mkdir(exist_ok=True)
    tmp = target.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, target)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
