"""Peer codes for the speed-vs-error benchmark (problems 1 and 2).

* :func:`run_yade` -- YADE 2023.02a GridNode/GridConnection chain, run as a
  subprocess ``OMP_NUM_THREADS=1 yade -n -x benchmarks/peers/yade_chain.py ...``.
* :func:`run_pyelastica` -- PyElastica Cosserat rod, in this process.
* :func:`versions` -- versions of the peer codes and of the Python stack.

Both runners take ``problem`` in {"static" (P = 0.01 N), "static_small"
(P = 1e-4 N), "vibration"} (aliases "1", "2") and ``elements`` N, and return
a dict with at least: code, version, problem, elements, dt, dt_method, steps,
sim_time, wall_time, wall_per_sim_s (median over ``repeats`` undamped timed
segments), errors (relative, signed: {"tip": ...} or {"f1": ..., "f2": ...}),
the measured values, the references, and start-up times reported apart
(``startup_s``: YADE boot before the script / PyElastica warm start; the
one-off numba compilation of PyElastica on an empty cache is not included).
References come from :mod:`stalkdem.analytic` (see ``common.references``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

from . import common  # noqa: F401

HERE = os.path.dirname(os.path.abspath(__file__))
YADE_SCRIPT = os.path.join(HERE, "yade_chain.py")
ELEMENTS_SWEEP = common.ELEMENTS_SWEEP

__all__ = ["run_yade", "run_pyelastica", "versions", "ELEMENTS_SWEEP"]


def run_yade(problem, elements, repeats=3, timeout=1800, **options):
    """Run the YADE chain peer in a subprocess; returns the script's JSON as a dict.

    Extra keyword options are passed to the script as ``key=value`` (see
    yade_chain.py: safety, dt, record, ratchet, collider, damping, segment).
    Adds ``process_wall`` (whole subprocess) and ``startup_s`` (process wall
    minus the script's own wall: YADE's boot).
    """
    exe = shutil.which("yade")
    if exe is None:
        raise RuntimeError("yade is not installed (apt-get install yade)")
    problem = common.canonical_problem(problem)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory(prefix="yade_peer_") as tmp:
        out = os.path.join(tmp, "out.json")
        cmd = [exe, "-n", "-x", YADE_SCRIPT, problem, str(int(elements)), out, f"repeats={int(repeats)}"]
        cmd += [f"{k}={v}" for k, v in options.items()]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=timeout,
                              stdin=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        if proc.returncode != 0 or not os.path.exists(out):
            raise RuntimeError(f"yade failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
        with open(out) as fh:
            res = json.load(fh)
    res["process_wall"] = wall
    res["startup_s"] = wall - res.get("script_wall", 0.0)
    res["command"] = " ".join(["OMP_NUM_THREADS=1"] + cmd[:3] + ["PROBLEM", "N", "OUT"] + cmd[6:])
    return res


def run_pyelastica(problem, elements, repeats=3, **options):
    """Run the PyElastica Cosserat-rod peer in this process (see pyelastica_rod.run)."""
    from . import pyelastica_rod

    return pyelastica_rod.run(problem, elements, repeats=repeats, **options)


def versions():
    """Versions of the peer codes and of the Python stack, as a dict of strings."""
    from importlib import metadata

    v = {"python": sys.version.split()[0]}
    for name in ("pyelastica", "numba", "numpy", "scipy"):
        try:
            v[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            v[name] = None
    try:
        v["yade"] = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "yade"], capture_output=True,
                                   text=True, timeout=30).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        v["yade"] = None
    v["yade_executable"] = shutil.which("yade")
    return v
