"""Per-step cost of the kernel against an earlier revision of stalkdem, in the same run.

    python benchmarks/step_cost.py                  # about 2 min; writes results/step_cost.md
    python benchmarks/step_cost.py --against REV    # another git revision as the peer

The peer is the code as it was before the model/state/step refactor (issue 9), by
default: ``git archive REV`` unpacked into a temporary folder and imported from there in
its own processes (its numba cache in that folder). Both run the default scene, each
setting in a fresh process, the processes interleaved (peer, this code, peer, ...) so
that the machine's load falls on both alike; each process times ``REPEATS`` runs after
a first one (compile or cache load) and keeps the fastest (stepping wall time over
steps). Reported: microseconds per step and the ratio to the peer.

The peer has only the seed contact law and the fixed step; this code runs the seed law
(the same physics: the ratio is the refactor's cost per step) and its default, the
passive law with the contact step (other physics: more steps, each with more contact
work; its cost per simulated second is in speed_vs_error.md).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: the last commit before the model/state/step refactor (issue 9)
PEER_REVISION = "93628e8"
#: timed runs per process (the fastest is kept), and processes per setting
REPEATS = 12
ROUNDS = 3

_PROBE = """
import json, sys
import stalkdem
from stalkdem.scene import Scene
s = Scene()
if sys.argv[1] != "-":
    s.contact.law = sys.argv[1]
stalkdem.simulate(s, progress=False)
best = None
for _ in range(int(sys.argv[2])):
    r = stalkdem.simulate(s, progress=False)
    steps = r.steps() if callable(r.steps) else r.steps
    per = r.wall_time / steps
    best = per if best is None else min(best, per)
print(json.dumps({"us_per_step": best * 1e6, "steps": steps,
                  "knife_work_J": float(r.knife_work)}))
"""


def probe(path: Path, law: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(path))
    p = subprocess.run([sys.executable, "-c", _PROBE, law, str(REPEATS)], env=env,
                       cwd=path, capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"probe of {path} ({law}) failed: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def unpack(revision: str, into: Path) -> Path:
    archive = into / "peer.tar"
    with open(archive, "wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "archive", revision], stdout=f,
                       check=True)
    with tarfile.open(archive) as t:
        t.extractall(into / "peer", filter="data")
    return into / "peer"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--against", default=PEER_REVISION, help="the peer's git revision")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    settings = [("peer", "-"), ("this", "seed"), ("this", "passive")]
    rows = {k: [] for k in settings}
    with tempfile.TemporaryDirectory(prefix="stalkdem-peer-") as tmp:
        peer = unpack(args.against, Path(tmp))
        for _ in range(ROUNDS):
            for who, law in settings:
                rows[(who, law)].append(probe(peer if who == "peer" else ROOT, law))
    best = {k: min(v, key=lambda r: r["us_per_step"]) for k, v in rows.items()}
    base = best[("peer", "-")]["us_per_step"]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    now = datetime.datetime.now().astimezone()
    names = {("peer", "-"): f"peer ({args.against}): seed law, fixed step",
             ("this", "seed"): f"this code ({head}): seed law (`contact.law = \"seed\"`)",
             ("this", "passive"): f"this code ({head}): passive law and contact step "
                                  "(the default)"}
    lines = ["# Per-step cost of the kernel against the code before the refactor", "",
             f"Written by `benchmarks/step_cost.py` on {now:%Y-%m-%d %H:%M %Z}; "
             f"{platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}. The default scene (15 elements, 60 ms), each "
             f"setting in {ROUNDS} fresh processes interleaved with the others, the "
             f"fastest of {REPEATS} runs in each. Load average (1/5/15 min) before: "
             + "/".join(f"{x:.2f}" for x in load_before) + ", after: "
             + "/".join(f"{x:.2f}" for x in os.getloadavg()) + ".", "",
             "| code and setting | steps | us per step (best) | each process | "
             "ratio to the peer | knife work [J] |", "|---|---|---|---|---|---|"]
    for k in settings:
        b = best[k]
        each = ", ".join(f"{r['us_per_step']:.2f}" for r in rows[k])
        lines.append(f"| {names[k]} | {b['steps']} | {b['us_per_step']:.2f} | {each} | "
                     f"{b['us_per_step'] / base:.2f} | {b['knife_work_J']:.4f} |")
    spread = max(statistics.pstdev([r["us_per_step"] for r in v])
                 / statistics.mean([r["us_per_step"] for r in v]) for v in rows.values())
    lines += ["", "The seed law row is the same physics as the peer (same steps, same "
              "knife work): its ratio is what the refactor costs per step. The default "
              "row is other physics (the passive law's two-sided contact, and the "
              "contact step's shorter steps near a blade, most of which are in contact): "
              f"per step it does more. Largest spread between processes: {spread:.0%}.",
              ""]
    target = HERE / "results" / "step_cost.md"
    tmpf = target.with_suffix(".md.tmp")
    tmpf.write_text("\n".join(lines))
    os.replace(tmpf, target)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
