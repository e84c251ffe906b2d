"""Realistic axial stiffness: stiff joint springs against rigid joints, same cases.

    python benchmarks/stiff_axial.py [--quick] [--out DIR]

Straw is far stiffer axially than the source's 1e5 N/m joint spring: E = 5 GPa on a 4 mm
tube with a 0.5 mm wall gives EA = 27.5 kN, a joint spring of 1.4e6 N/m per 2 cm element.
Two treatments of the same stalk:
  * 'spring': those stiffness values as explicit springs (the step falls with them);
  * 'rigid': the joints as exact constraints (RATTLE), the step at the bending and
    contact scale.
Case A: free vibration of the clamped stalk (f1, f2 against the analytic cantilever);
case B: the default cut scene (peak force, energy per cut, cuts) at 15 elements, the
difference between the two treatments. Wall time per simulated second, median of three.
Writes benchmarks/results/stiff_axial.md.
"""
from __future__ import annotations

import argparse
import datetime
import math
import platform
import statistics
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import stalkdem  # noqa: E402
from stalkdem import Scene  # noqa: E402
from stalkdem.analytic import cantilever_frequencies  # noqa: E402

#: E = 5 GPa on a tube of 2 mm outer and 1.5 mm inner radius
YOUNG = 5e9
AREA = math.pi * (0.002 ** 2 - 0.0015 ** 2)
EA = YOUNG * AREA
BETA_L = (1.8751040687, 4.6940911330)


def stiff(scene, joint_model):
    scene.stalk.stretch_rigidity = scene.stalk.shear_rigidity = EA
    scene.stalk.joint_model = joint_model
    return scene


def timed(scene, repeats=3):
    walls = []
    for _ in range(repeats):
        r = stalkdem.simulate(scene, progress=False)
        walls.append(r.wall_time)
    return r, statistics.median(walls)


def vibration(n, joint_model, repeats):
    L, EI, mu = 0.3, Scene().stalk.bending_stiffness, Scene().stalk.mass_per_length
    f_ref = cantilever_frequencies(L, EI, mu, 2)
    errs, wall, sim, dt = [], 0.0, 0.0, None
    for mode in (0, 1):
        beta = BETA_L[mode] / L
        s = stiff(Scene(), joint_model)
        s.rotor.enabled = False
        s.simulation.gravity = 0.0
        s.stalk.elements = n
        s.stalk.bending_damping = 0.0
        s.simulation.duration = 6 / f_ref[mode]
        s.simulation.record_interval = s.simulation.duration / 4000
        bl = beta * L
        sig = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
        y = np.linspace(0, L, n + 1)
        shape = np.cosh(beta * y) - np.cos(beta * y) - sig * (np.sinh(beta * y)
                                                               - np.sin(beta * y))
        disp = np.zeros((n + 1, 3))
        disp[:, 2] = 1e-4 * shape / shape[-1]
        s.initial_displacement = disp
        r, w = timed(s, repeats)
        x = r.tip[:, 2]
        up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
        tc = r.time[up] - x[up] * (r.time[up + 1] - r.time[up]) / (x[up + 1] - x[up])
        f = (len(tc) - 1) / (tc[-1] - tc[0])
        errs.append(abs(f / f_ref[mode] - 1))
        wall += w
        sim += s.simulation.duration
        dt = r.dt
    return dt, wall / sim, max(errs)


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ns = [5, 10] if args.quick else [5, 10, 20, 40]
    repeats = 1 if args.quick else 3
    lines = ["# Realistic axial stiffness: stiff springs against rigid joints", "",
             f"Written by `benchmarks/stiff_axial.py{' --quick' if args.quick else ''}` "
             f"on {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}; "
             f"{platform.machine()}, Python {platform.python_version()}, stalkdem "
             f"{stalkdem.__version__}. E = {YOUNG:.3g} Pa on a 4 mm tube with a 0.5 mm "
             f"wall: EA = GA = {EA:.4g} N (joint spring {EA / 0.02:.3g} N/m at 2 cm).",
             "", "## Case A: free vibration (error = the larger of f1, f2 against the "
             "analytic cantilever)", "",
             "| N | joints | dt [s] | wall / sim s [s] | error | speed-up of rigid |",
             "|---|---|---|---|---|---|"]
    for n in ns:
        rows = {m: vibration(n, m, repeats) for m in ("spring", "rigid")}
        for m, (dt, w, e) in rows.items():
            su = f"{rows['spring'][1] / rows['rigid'][1]:.3g}x" if m == "rigid" else ""
            lines.append(f"| {n} | {m} | {dt:.3g} | {w:.4g} | {e:.3e} | {su} |")
            print(n, m, dt, w, e, flush=True)
    lines += ["", "## Case B: the default cut scene, 15 elements", "",
              "| joints | dt [s] | steps | wall [s] | peak force [N] | energy per cut "
              "[mJ] | cuts | energy balance |", "|---|---|---|---|---|---|---|---|"]
    res = {}
    for m in ("spring", "rigid"):
        s = stiff(Scene(), m)
        if args.quick:
            s.simulation.duration = 0.02
        r, w = timed(s, repeats)
        sm = r.summary()
        res[m] = sm
        lines.append(f"| {m} | {r.dt:.3g} | {r.steps} | {w:.3g} | "
                     f"{sm['peak_contact_force_N']:.3f} | "
                     f"{(sm['energy_per_cut_J'] or 0) * 1e3:.3f} | {sm['cuts']} | "
                     f"{sm['energy_balance_rel_error']:.2e} |")
        print(m, r.dt, w, sm["cuts"], flush=True)
    a, b = res["spring"], res["rigid"]
    if a["energy_per_cut_J"] and b["energy_per_cut_J"]:
        lines += ["", "Rigid against stiff springs: peak force "
                  f"{b['peak_contact_force_N'] / a['peak_contact_force_N'] - 1:+.2%}, "
                  f"energy per cut {b['energy_per_cut_J'] / a['energy_per_cut_J'] - 1:+.2%}"
                  "; most of it is the rigid run's larger step, which resolves the blade "
                  "contact less finely (compare the energy balance column), the rest the "
                  "joint springs' own compliance."]
    (out / "stiff_axial.md").write_text("\n".join(lines) + "\n")
    print(f"written {out / 'stiff_axial.md'}")


if __name__ == "__main__":
    main()
