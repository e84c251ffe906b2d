"""Speed against error: stalkdem, YADE and PyElastica on the same problems, same run.

    python benchmarks/speed_vs_error.py            # the full map (about 15 min here)
    python benchmarks/speed_vs_error.py --quick    # a small version (the tests run it)

Problems (L = 0.3 m, EI = 1.7991e-3 N*m^2, mu = 1.4e-3 kg/m, clamped, no gravity):
  1a static tip load 0.01 N against the elastica (large deflection, exact);
  1b static tip load 1e-4 N against P L^3 / (3 EI);
  2  free vibration: f1 and f2 against the analytic cantilever (error: the larger);
  3  the default cut scene: peak contact force, energy per cut and mean segment length
     against the finest setting of the same model (its convergence shown by the two
     finest agreeing), and the model error against the source's per-joint model (seed).
stalkdem is swept over elements (5 -> 320, doubling), joint models ('spring', the
source's joints; 'rigid', exact constraints) and steps (auto and fractions of it); the
peers over the same element counts at their own largest stable step. Every setting's
wall time is the median of repeats of the stepping alone, per simulated second (compile
and start-up reported apart). Settings whose estimated wall time exceeds the budget are
listed as skipped, not run. Writes benchmarks/results/speed_vs_error.md and .png.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import stalkdem  # noqa: E402
from stalkdem import PointLoad, Scene  # noqa: E402
from stalkdem.layout import A_KINETIC  # noqa: E402
from peers.common import SAFETY as PEER_SAFETY, bisect_stable_dt  # noqa: E402
from stalkdem.analytic import (cantilever_frequencies, cantilever_tip_deflection_linear,  # noqa: E402
                               elastica_tip_load)

LENGTH, EI, MU = 0.3, Scene().stalk.bending_stiffness, Scene().stalk.mass_per_length
LOADS = {"1a": 0.01, "1b": 1e-4}
#: simulated time of the dynamic relaxation to the static shape (mode 1 critically damped)
RELAX_TIME = 0.3
#: simulated time of the undamped run that times the static problems' stepping ...
STATIC_TIMED_TIME = 0.1
#: ... and at least this many steps (the peers time segments of at least 1000 steps)
MIN_TIMED_STEPS = 2000
#: the step family run by the peers' own rule: this many times the largest stable step
#: found by bisection (peers.common: SAFETY times bisect_stable_dt)
PEER_RULE = "peer"
#: periods of f1 (mode-1 run) and of f2 (mode-2 run) in the vibration problem
PERIODS = 6
#: initial tip amplitude of the vibration runs (small: linear)
VIB_AMPLITUDE = 1e-4
BETA_L = (1.8751040687, 4.6940911330)


def bending_scene(n, joint_model, dt_factor, duration):
    s = Scene()
    s.rotor.enabled = False
    s.simulation.gravity = 0.0
    s.simulation.duration = duration
    s.simulation.record_interval = duration / 4000
    s.simulation.frame_interval = duration
    s.stalk.elements = n
    s.stalk.joint_model = joint_model
    if dt_factor == PEER_RULE:
        s.simulation.dt = peer_rule_dt(n, joint_model)
        s.simulation.allow_unstable = True   # it may exceed the (conservative) bound
    elif dt_factor != 1.0:
        model = stalkdem.build_model(s)
        s.simulation.dt = dt_factor * s.simulation.step_safety * \
            stalkdem.stability_bound(model).dt_max
    return s


_STABLE_DT = {}


def _is_stable(n, joint_model, dt, steps=3000, seed=1):
    """The peers' stability test (peers/pyelastica_rod.py, peers/yade_chain.py): an
    undamped run of `steps` steps from small random node velocities is unstable when
    its kinetic energy grows 1000-fold or stalkdem stops it."""
    s = bending_scene(n, joint_model, 1.0, steps * dt)
    s.simulation.dt = dt
    s.simulation.allow_unstable = True
    s.simulation.energy_tolerance = 1e6   # the test is the peers' one, not stalkdem's
    s.simulation.record_interval = steps * dt / 20
    s.stalk.bending_damping = 0.0
    nv = np.random.default_rng(seed).uniform(-1e-6, 1e-6, (n + 1, 3))
    nv[0] = 0.0
    s.initial_velocity = nv
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            r = stalkdem.simulate(s, progress=False)
    except stalkdem.InstabilityError:
        return False
    ke = r.acc[:, A_KINETIC]
    return bool(np.all(np.isfinite(ke)) and ke.max() < 1e3 * ke[0])


def peer_rule_dt(n, joint_model):
    """The step by the rule the peers run at: SAFETY times the largest stable step
    found by the same bisection and test (cached per setting)."""
    key = (n, joint_model)
    if key not in _STABLE_DT:
        guess = stalkdem.stability_bound(stalkdem.build_model(
            bending_scene(n, joint_model, 1.0, 0.1))).dt_max
        dt, _ = bisect_stable_dt(lambda d: _is_stable(n, joint_model, d), guess)
        _STABLE_DT[key] = PEER_SAFETY * dt
    return _STABLE_DT[key]


def cantilever_mode(y, beta):
    bl = beta * LENGTH
    s = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))
    return np.cosh(beta * y) - np.cos(beta * y) - s * (np.sinh(beta * y) - np.sin(beta * y))


def zero_crossing_frequency(t, x):
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def estimated_wall(scene, per_element_step=1.5e-7, per_step=1.5e-6):
    """A rough cost estimate (s) from the step count, to skip settings over budget
    (the defaults are above what was measured here: 1.2e-7 s per element and step on
    the cut scene at N = 160)."""
    model = stalkdem.build_model(scene)
    dt = scene.simulation.dt if scene.simulation.dt != "auto" else \
        scene.simulation.step_safety * stalkdem.stability_bound(model).dt_max
    steps = scene.simulation.duration / dt
    return steps * (per_step + per_element_step * model.elements * (
        3 if model.rigid_joints else 1))


def timed(scene, repeats):
    """Run repeats times; (last result, median stepping wall time, compile time)."""
    walls, r = [], None
    for _ in range(repeats):
        r = stalkdem.simulate(scene, progress=False)
        walls.append(r.wall_time)
        if r.wall_time > SINGLE_RUN_SECONDS:
            break   # long enough to be timed once
    return r, statistics.median(walls), r.compile_time


def stalkdem_static(n, joint_model, dt_factor, problem, repeats):
    P = LOADS[problem]
    s = bending_scene(n, joint_model, dt_factor, RELAX_TIME)
    s.simulation.global_damping = 2 * BETA_L[0] ** 2 / LENGTH ** 2 * math.sqrt(EI / MU)
    s.point_loads = [PointLoad(n, (0.0, 0.0, P))]
    est = estimated_wall(s)
    if est > BUDGET:
        return {"skipped": f"estimated {est:.0f} s > budget {BUDGET:.0f} s"}
    r = stalkdem.simulate(s, progress=False)
    ref = elastica_tip_load(P, LENGTH, EI)[0] if problem == "1a" else \
        cantilever_tip_deflection_linear(P, LENGTH, EI)
    tip = float(r.tip[-1, 2])
    # the cost: the undamped stepping of the same scene (no global, no bending
    # damping), over at least MIN_TIMED_STEPS steps, timed as the peers time theirs
    s.simulation.global_damping = 0.0
    s.stalk.bending_damping = 0.0
    s.simulation.duration = max(STATIC_TIMED_TIME, MIN_TIMED_STEPS * r.dt)
    s.simulation.record_interval = s.simulation.duration / 4000
    u, wall, comp = timed(s, repeats)
    return {"dt": r.dt, "wall_per_sim_s": wall / s.simulation.duration, "compile_s": comp,
            "value": tip, "error": abs(tip / ref - 1)}


def stalkdem_vibration(n, joint_model, dt_factor, repeats):
    f_ref = cantilever_frequencies(LENGTH, EI, MU, 2)
    out, wall_total, sim_total = {}, 0.0, 0.0
    for mode in (0, 1):
        beta = BETA_L[mode] / LENGTH
        duration = PERIODS / f_ref[mode]
        s = bending_scene(n, joint_model, dt_factor, duration)
        s.stalk.bending_damping = 0.0
        y = np.linspace(0.0, LENGTH, n + 1)
        disp = np.zeros((n + 1, 3))
        disp[:, 2] = VIB_AMPLITUDE * cantilever_mode(y, beta) / cantilever_mode(LENGTH, beta)
        s.initial_displacement = disp
        est = estimated_wall(s)
        if est > BUDGET:
            return {"skipped": f"estimated {est:.0f} s > budget {BUDGET:.0f} s"}
        r, wall, comp = timed(s, repeats)
        f = zero_crossing_frequency(r.time, r.tip[:, 2])
        out[f"f{mode + 1}"] = f
        out[f"error_f{mode + 1}"] = abs(f / f_ref[mode] - 1)
        wall_total += wall
        sim_total += duration
        out["dt"] = r.dt
        out["compile_s"] = comp
    out["wall_per_sim_s"] = wall_total / sim_total
    out["error"] = max(out["error_f1"], out["error_f2"])
    return out


def cut_scene(n, joint_model, dt_factor, seed=False):
    s = stalkdem.presets.seed() if seed else Scene()
    if not seed:
        s.stalk.elements = n
    s.stalk.joint_model = joint_model
    if dt_factor != 1.0:
        s.simulation.dt = dt_factor * s.simulation.step_safety * \
            stalkdem.stability_bound(stalkdem.build_model(s)).dt_max
    return s


def cut_numbers(r):
    s = r.summary()
    segs = [g["length_m"] for g in s["segments"]]
    return {"peak_N": s["peak_contact_force_N"], "energy_per_cut_J": s["energy_per_cut_J"],
            "mean_segment_m": float(np.mean(segs)) if segs else float("nan"),
            "cuts": s["cuts"], "balance": s["energy_balance_rel_error"]}


def stalkdem_cut(n, joint_model, dt_factor, repeats):
    s = cut_scene(n, joint_model, dt_factor)
    est = estimated_wall(s)
    if est > BUDGET:
        return {"skipped": f"estimated {est:.0f} s > budget {BUDGET:.0f} s"}
    r, wall, comp = timed(s, repeats)
    out = cut_numbers(r)
    out.update(dt=r.dt, wall_per_sim_s=wall / s.simulation.duration, compile_s=comp)
    return out


#: the contact step's settings measured against each other (simulation.contact_resolution
#: and the fraction of dt = 'auto'): the default, the fixed step of the code before the
#: contact step, and the reference with a quarter of both steps
CONTACT_STEP_SETTINGS = (("contact step (default)", "auto", 1.0),
                         ("fixed step (contact step off)", 0.0, 1.0),
                         ("reference: dt/4, contact step/4", 0.25, 0.25))


def contact_step_cost(repeats):
    """The contact step's cost against the fixed step, on the default scene and with the
    cut disabled: steps, stepping wall time, drive work and energy per cut against the
    reference with a quarter of both steps, and the knife-side balance."""
    from stalkdem import defaults
    rows = {}
    for case, cut in (("default scene", True), ("cut disabled", False)):
        for label, res, frac in CONTACT_STEP_SETTINGS:
            s = Scene()
            s.cut.enabled = cut
            s.simulation.contact_resolution = res if res in ("auto", 0.0) else \
                res * defaults.CONTACT_RESOLUTION
            if frac != 1.0:
                s.simulation.dt = frac * s.simulation.step_safety * \
                    stalkdem.stability_bound(stalkdem.build_model(s)).dt_max
            r, wall, _ = timed(s, repeats)
            sm = r.summary()
            rows[f"{case}|{label}"] = {
                "steps": sm["steps"], "wall_per_sim_s": wall / s.simulation.duration,
                "knife_work_J": sm["knife_work_J"], "cuts": sm["cuts"],
                "energy_per_cut_J": sm["energy_per_cut_J"],
                "knife_side": sm["knife_side_balance_rel_error"],
                "stalk_side": sm["energy_balance_rel_error"]}
            print(f"contact step: {case}, {label}: {sm['steps']} steps, "
                  f"wall/sim-s={rows[f'{case}|{label}']['wall_per_sim_s']:.4g}", flush=True)
    return rows


def contact_step_lines(rows):
    """The report's section on the contact step (rows of :func:`contact_step_cost`)."""
    lines = ["## The contact step: its cost against the fixed step", "",
             "`dt = 'auto'` with the contact step (the default: while a blade is near the "
             "stalk it moves at most `contact_resolution` = 0.02 of the stalk's radius per "
             "step) against the fixed step of the code before it (`contact_resolution = "
             "0`), each against a reference run at a quarter of both steps. Cost ratio: "
             "the stepping wall time over the fixed step's.", "",
             "| scene | setting | steps | wall / sim s [s] | cost ratio | drive work [J] | "
             "vs reference | energy per cut [mJ] | vs reference | knife-side balance |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for case in ("default scene", "cut disabled"):
        ref = rows.get(f"{case}|{CONTACT_STEP_SETTINGS[2][0]}")
        fixed = rows.get(f"{case}|{CONTACT_STEP_SETTINGS[1][0]}")
        for label, _, _ in CONTACT_STEP_SETTINGS:
            r = rows.get(f"{case}|{label}")
            if r is None:
                continue
            epc = r["energy_per_cut_J"]
            rel = lambda k: (f"{r[k] / ref[k] - 1:+.2%}" if ref and ref.get(k) and r.get(k)  # noqa: E731
                             else "-")
            lines.append(
                f"| {case} | {label} | {r['steps']} | {fmt(r['wall_per_sim_s'])} | "
                f"{r['wall_per_sim_s'] / fixed['wall_per_sim_s']:.2f} | "
                f"{r['knife_work_J']:.4f} | {rel('knife_work_J')} | "
                + (f"{epc * 1e3:.2f} | {rel('energy_per_cut_J')}" if epc else "- | -")
                + f" | {r['knife_side']:+.2%} |")
    lines.append("")
    return lines


def cut_errors(row, ref):
    errs = {k: abs(row[k] / ref[k] - 1) for k in ("peak_N", "energy_per_cut_J",
                                                   "mean_segment_m")}
    return errs, max(errs.values())


# ------------------------------------------------------------------ peers
def run_peers(elements, quick):
    try:
        import peers
    except Exception as exc:  # pragma: no cover - reported in the table
        return {}, {"error": f"peers unavailable: {exc}"}
    rows, versions = {}, {}
    try:
        versions = peers.versions()
    except Exception as exc:
        versions = {"error": str(exc)}
    for code, fn in (("YADE", peers.run_yade), ("PyElastica", peers.run_pyelastica)):
        for problem in ("1a", "1b", "2"):
            name = {"1a": "static", "1b": "static_small", "2": "vibration"}[problem]
            for n in elements:
                key = (code, problem, n)
                try:
                    res = fn(name, n, repeats=1 if quick or n > 40 else 3)
                except Exception as exc:
                    rows[key] = {"skipped": f"{type(exc).__name__}: {str(exc)[:120]}"}
                    continue
                errs = res.get("errors", {})
                err = max(abs(v) for v in errs.values()) if errs else float("nan")
                rows[key] = {"dt": res.get("dt"), "wall_per_sim_s": res.get("wall_per_sim_s"),
                             "error": err, "startup_s": res.get("startup_s"),
                             "errors": errs}
                print(f"  {code:10s} {problem} N={n:4d} dt={res.get('dt'):.3g} "
                      f"wall/sim-s={res.get('wall_per_sim_s'):.4g} err={err:.3e}", flush=True)
                if rows[key]["wall_per_sim_s"] and rows[key]["wall_per_sim_s"] * \
                        (8 if code == "YADE" else 4) > BUDGET * 4:
                    break   # the next (finer) setting would be over budget
    return rows, versions


# ------------------------------------------------------------------ analysis
def pareto(points):
    """Points (cost, error) on the Pareto front, by increasing cost."""
    pts = sorted((c, e) for c, e in points if c and e and math.isfinite(e) and e > 0)
    front, best = [], math.inf
    for c, e in pts:
        if e < best:
            front.append((c, e))
            best = e
    return front


def family_cost_at(points, target):
    """Cost at which one family of settings (one code, joint model and step factor,
    swept over N, points in N order) reaches error <= target: the first point that
    does, interpolated log-log from the point before it; None if none does."""
    prev = None
    for c, e in points:
        if not (c and e and math.isfinite(e) and e > 0):
            continue
        if e <= target:
            if prev is None or prev[1] <= e:
                return c
            (c0, e0), (c1, e1) = prev, (c, e)
            f = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(c0) + f * (math.log(c1) - math.log(c0)))
        prev = (c, e)
    return None


def cost_at(families, target):
    """Cheapest cost over families (lists of (cost, error) in N order) reaching the
    target error; None if none does."""
    costs = [c for c in (family_cost_at(f, target) for f in families) if c is not None]
    return min(costs) if costs else None


def observed_order(rows, key="error"):
    """log2 of the error ratio between successive element counts."""
    out = {}
    ns = sorted(rows)
    for a, b in zip(ns, ns[1:]):
        ea, eb = rows[a].get(key), rows[b].get(key)
        if ea and eb and b == 2 * a:
            out[b] = math.log2(ea / eb)
    return out


def factor_label(f):
    """The step family: a fraction of dt = 'auto', or the peers' rule."""
    return f"{PEER_SAFETY:g}x stable" if f == PEER_RULE else f"{f:g} auto"


def ratio_cell(peer_cost, best):
    """Peer cost over stalkdem's (best = (cost, label) or None) for the headline."""
    if best is None:
        return "-" if peer_cost is None else "peer only"
    return "n/r" if peer_cost is None else f"{peer_cost / best[0]:.3g}"


def fmt(x, spec=".3g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        format(x, spec)


def main(argv=None):
    global BUDGET
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="small version (smoke test)")
    p.add_argument("--out", default=str(HERE / "results"), help="output folder")
    p.add_argument("--no-peers", action="store_true")
    p.add_argument("--readme-only", action="store_true",
                   help="only write the last full run's headline into the README")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the table, chart and headline from the last run's "
                        "measurements (results/speed_vs_error_raw.json), measuring nothing")
    p.add_argument("--budget", type=float, default=30.0,
                   help="skip a setting whose estimated wall time exceeds this (s)")
    args = p.parse_args(argv)
    # the peers' step rule may exceed stalkdem's (conservative) bound: expected here
    warnings.filterwarnings("ignore", message="simulation.dt = .* exceeds the stability",
                            category=RuntimeWarning)
    if args.readme_only:
        update_readme()
        return
    if args.report_only:
        out = Path(args.out)
        raw = load_raw(out / "speed_vs_error_raw.json")
        write_report(out, **report_args(raw))
        if not raw["quick"] and out == HERE / "results":
            update_readme()
        return
    BUDGET = args.budget if not args.quick else 5.0
    elements = [5, 10] if args.quick else [5, 10, 20, 40, 80, 160, 320]
    factors = [1.0, PEER_RULE] if args.quick else [1.0, 0.5, 0.25, PEER_RULE]
    models = ["spring", "rigid"]
    repeats = 1 if args.quick else 3
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    ours = {}   # (problem, model, factor) -> {n: row}
    for problem in ("1a", "1b", "2", "3"):
        for model in models:
            for f in factors:
                if f == PEER_RULE and problem == "3":
                    continue   # the peers' step rule is for the peer problems
                rows = {}
                for n in elements:
                    if problem in ("1a", "1b"):
                        row = stalkdem_static(n, model, f, problem, repeats)
                    elif problem == "2":
                        row = stalkdem_vibration(n, model, f, repeats)
                    else:
                        row = stalkdem_cut(n, model, f, repeats)
                    rows[n] = row
                    print(f"stalkdem {problem} {model:6s} dt {factor_label(f):10s} N={n:4d} "
                          + ("skipped " + row["skipped"] if "skipped" in row else
                             f"dt={row['dt']:.3g} wall/sim-s={row['wall_per_sim_s']:.4g}"
                             + (f" err={row['error']:.3e}" if "error" in row else "")),
                          flush=True)
                ours[(problem, model, f)] = rows
    # problem 3: errors against the finest setting of the same model (the largest N
    # that ran, at the smallest step it ran at), its convergence the difference from
    # the next N at that step
    ref3, conv3, seed3 = {}, {}, None
    for model in models:
        ran = [(n, -f, r) for (pb, m, f), rows in ours.items() if pb == "3" and m == model
               for n, r in rows.items() if "skipped" not in r]
        if not ran:
            continue
        n, mf, r = max(ran, key=lambda x: (x[0], x[1]))
        ref3[model] = (n, r, -mf)
        prev = ours[("3", model, -mf)].get(n // 2)
        if prev is not None and "skipped" not in prev:
            conv3[model] = cut_errors(prev, r)[1]
        for (pb, m, f), rows in ours.items():
            if pb == "3" and m == model and model in ref3:
                for n, r in rows.items():
                    if "skipped" not in r:
                        r["errors"], r["error"] = cut_errors(r, ref3[model][1])
    contact_rows = contact_step_cost(repeats)
    seed_run = stalkdem.simulate(cut_scene(0, "spring", 1.0, seed=True), progress=False)
    seed3 = cut_numbers(seed_run)
    peers_rows, versions = ({}, {"peers": "not run"}) if args.no_peers else \
        run_peers(elements if not args.quick else [5], args.quick)
    raw = {"ours": ours, "peers": peers_rows, "versions": versions, "ref3": ref3,
           "conv3": conv3, "seed3": seed3, "factors": factors, "elements": elements,
           "models": models, "quick": args.quick, "elapsed": time.time() - t_start,
           "contact_step": contact_rows,
           "written": time.time()}
    save_raw(out / "speed_vs_error_raw.json", raw)
    write_report(out, **report_args(raw))
    if not args.quick and out == HERE / "results":
        update_readme()


def save_raw(path, raw):
    """Every measured row, so that the report can be rewritten (--report-only) without
    measuring again; tuple keys are joined with '|'."""
    def keyed(d):
        return {"|".join(map(str, k)) if isinstance(k, tuple) else str(k):
                keyed(v) if isinstance(v, dict) and k not in ("errors",) else v
                for k, v in d.items()}
    data = dict(raw, ours={k: keyed(v) for k, v in keyed(raw["ours"]).items()},
                peers=keyed(raw["peers"]))
    path.write_text(json.dumps(data, indent=1, default=float))


def load_raw(path):
    data = json.loads(Path(path).read_text())

    def factor(f):
        return f if f == PEER_RULE else float(f)
    ours = {}
    for k, rows in data["ours"].items():
        pb, m, f = k.split("|")
        ours[(pb, m, factor(f))] = {int(n): r for n, r in rows.items()}
    peers = {}
    for k, r in data["peers"].items():
        code, pb, n = k.split("|")
        peers[(code, pb, int(n))] = r
    ref3 = {m: (int(v[0]), v[1], factor(v[2])) for m, v in data["ref3"].items()}
    return dict(data, ours=ours, peers=peers, ref3=ref3,
                factors=[factor(f) for f in data["factors"]])


def report_args(raw):
    return {k: raw[k] for k in ("ours", "versions", "ref3", "conv3", "seed3", "factors",
                                 "elements", "models", "quick", "elapsed")} | \
        {"peers_rows": raw["peers"], "written": raw.get("written"),
         "contact_step": raw.get("contact_step")}


def write_report(out, ours, peers_rows, versions, ref3, conv3, seed3, factors, elements,
                 models, quick, elapsed, written=None, contact_step=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    titles = {"1a": "Problem 1a: static tip load 0.01 N vs the elastica",
              "1b": "Problem 1b: static tip load 1e-4 N vs P L^3/(3 EI)",
              "2": "Problem 2: free vibration, f1 and f2 vs the analytic cantilever "
                   "(error = the larger)",
              "3": "Problem 3: the default cut scene vs the finest setting of the same "
                   "model (error = the largest of peak force, energy per cut, mean "
                   "segment length)"}
    fronts, families = {}, {}
    for problem in titles:
        for model in models:
            fam = [[(r["wall_per_sim_s"], r.get("error")) for n, r in sorted(rows.items())
                    if "skipped" not in r]
                   for (pb, m, f), rows in ours.items() if pb == problem and m == model]
            families[("stalkdem " + model, problem)] = fam
            fronts[("stalkdem " + model, problem)] = pareto([p for f in fam for p in f])
        for code in ("YADE", "PyElastica"):
            pts = [(r["wall_per_sim_s"], r["error"]) for (c, pb, n), r in
                   sorted(peers_rows.items()) if c == code and pb == problem
                   and "skipped" not in r]
            if pts:
                families[(code, problem)] = [pts]
                fronts[(code, problem)] = pareto(pts)
    now = datetime.datetime.fromtimestamp(written or time.time()).astimezone()
    lines = [f"# Speed against error{' (quick)' if quick else ''}", "",
             f"Written by `benchmarks/speed_vs_error.py{' --quick' if quick else ''}` on "
             f"{now:%Y-%m-%d %H:%M %Z}, {elapsed / 60:.1f} min. Machine: "
             f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} "
             f"{platform.release()}; Python {platform.python_version()}, stalkdem "
             f"{stalkdem.__version__}, numpy {np.__version__}; peers: "
             + ", ".join(f"{k} {v}" for k, v in versions.items()) + ".", "",
             "Wall time is per simulated second, the median of repeats of the stepping "
             "alone (stalkdem's numba compilation and YADE's start-up are reported "
             "apart). Every number below was measured by the run that wrote this file.",
             ""]
    # headline
    lines += ["## Headline", "",
              "Wall time per simulated second that stalkdem needs for a given error (the "
              "cheapest of its setting families, each a sweep over N interpolated "
              "log-log), and how many times slower each peer is at the same error "
              "(`n/r`: the peer never reaches it in the sweep; a ratio below 1 means "
              "stalkdem is SLOWER than that peer). The peers run at "
              f"{PEER_SAFETY:g} x their largest stable step (bisection); stalkdem's "
              "families are its dt = 'auto' (and fractions) and the same rule as the "
              f"peers (`{factor_label(PEER_RULE)}`); the last two columns are "
              "stalkdem's best at dt = 'auto' alone. For the static problems the error "
              "is that of the relaxed shape and the wall time that of the undamped "
              "stepping of the same scene, as for the peers.", "",
              "| problem | error | stalkdem [s] | setting | YADE / stalkdem | "
              "PyElastica / stalkdem | stalkdem, dt auto [s] | YADE / stalkdem, dt auto |",
              "|---|---|---|---|---|---|---|---|"]
    headline = {}
    for problem in titles:
        for target in HEADLINE_ERRORS.get(problem, HEADLINE_ERRORS["*"]):
            best = best_auto = None
            for (pb, m, f), rows in ours.items():
                if pb != problem:
                    continue
                if problem == "3" and not (conv3.get(m) is not None
                                           and conv3[m] <= target):
                    continue   # that error is below what its reference is sure of
                fam = [(r["wall_per_sim_s"], r.get("error")) for n, r in
                       sorted(rows.items()) if "skipped" not in r]
                c = family_cost_at(fam, target)
                if c is None:
                    continue
                label = f"{m}, dt {factor_label(f)}"
                if best is None or c < best[0]:
                    best = (c, label)
                if f != PEER_RULE and (best_auto is None or c < best_auto[0]):
                    best_auto = (c, label)
            cells = [problem, f"{target:.1%}", fmt(best[0]) if best else "n/r",
                     best[1] if best else ("-" if problem != "3" else
                                           "below what its references are converged "
                                           "to (" + ", ".join(f"{m} {v:.1%}" for m, v in
                                                             conv3.items()) + ")")]
            pcs = {}
            for code in ("YADE", "PyElastica"):
                if problem == "3":
                    cells.append("(not a peer problem)")
                    continue
                pc = pcs[code] = cost_at(families.get((code, problem), []), target)
                cells.append(ratio_cell(pc, best))
            cells.append(fmt(best_auto[0]) if best_auto else "n/r")
            cells.append("(not a peer problem)" if problem == "3" else
                         ratio_cell(pcs["YADE"], best_auto))
            headline[(problem, target)] = cells
            lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for problem, title in titles.items():
        lines += [f"## {title}", "",
                  "| code | joints | dt factor | N | dt [s] | wall / sim s [s] | error | "
                  "order | YADE / this | PyElastica / this |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for model in models:
            for f in factors:
                if (problem, model, f) not in ours:
                    continue
                rows = ours[(problem, model, f)]
                order = observed_order({n: r for n, r in rows.items() if "skipped" not in r})
                for n, r in rows.items():
                    if "skipped" in r:
                        lines.append(f"| stalkdem | {model} | {factor_label(f)} | {n} | - | - | - | - | "
                                     f"skipped: {r['skipped']} | |")
                        continue
                    ratios = []
                    for code in ("YADE", "PyElastica"):
                        if problem == "3":
                            ratios.append("-")
                            continue
                        pc = cost_at(families.get((code, problem), []), r["error"])
                        ratios.append("n/r" if pc is None else
                                      (f"{pc / r['wall_per_sim_s']:.3g}"
                                       + (" (slower)" if pc < r["wall_per_sim_s"] else "")))
                    lines.append(f"| stalkdem | {model} | {factor_label(f)} | {n} | {fmt(r['dt'])} | "
                                 f"{fmt(r['wall_per_sim_s'])} | {fmt(r.get('error'))} | "
                                 f"{fmt(order.get(n), '.2f')} | {ratios[0]} | {ratios[1]} |")
        for (code, pb, n), r in sorted(peers_rows.items()):
            if pb != problem:
                continue
            if "skipped" in r:
                lines.append(f"| {code} | - | own | {n} | - | - | - | - | skipped: "
                             f"{r['skipped']} | |")
            else:
                lines.append(f"| {code} | - | own | {n} | {fmt(r['dt'])} | "
                             f"{fmt(r['wall_per_sim_s'])} | {fmt(r['error'])} | - | | |")
        lines.append("")
        if problem == "3":
            lines.append("Reference (the largest N that ran, at the smallest step it "
                         "ran at) and its convergence (the largest relative difference of "
                         "the three numbers from N/2 at the same step; at first order "
                         "this is also about the reference's own error): " + "; ".join(
                             f"{m}: N = {ref3[m][0]} at dt {factor_label(ref3[m][2])}, "
                             f"difference {fmt(conv3.get(m))}" for m in ref3) + ".")
            for m in ref3:
                rr = ref3[m][1]
                lines.append(f"The finest {m} setting (N = {ref3[m][0]}): peak {rr['peak_N']:.3f} N, "
                             f"energy per cut {rr['energy_per_cut_J'] * 1e3:.3f} mJ, mean "
                             f"segment {rr['mean_segment_m'] * 1e3:.2f} mm, {rr['cuts']} "
                             "cuts.")
            if seed3 and "spring" in ref3:
                e, _ = cut_errors(seed3, ref3["spring"][1])
                lines.append("Model error no refinement removes: the source's per-joint "
                             f"model (`seed` preset, 15 elements) gives peak "
                             f"{seed3['peak_N']:.3f} N, energy per cut "
                             f"{seed3['energy_per_cut_J'] * 1e3:.3f} mJ, mean segment "
                             f"{seed3['mean_segment_m'] * 1e3:.2f} mm: "
                             + ", ".join(f"{k} {v:.2%}" for k, v in e.items())
                             + " from the finest continuum setting (itself "
                             + f"{fmt(conv3.get('spring'))} from the next finest).")
            lines.append("")
    if contact_step:
        lines += contact_step_lines(contact_step)
    lines += ["## Convergence", "",
              "Rigid-element chain with joint springs EI/l (clamp 2EI/l): the static and "
              "frequency errors fall as 1/N^2 (the `order` column: log2 of the error "
              "ratio per doubling, 2 expected) until the time-step error O(dt^2) or the "
              "measurement floor takes over. The cut scene (each blade cutting once per "
              "pass) converges at first order in the element length: the cut is at the "
              "joint below the contact, so each piece's length is a whole number of "
              "elements.", ""]
    (out / "speed_vs_error.md").write_text("\n".join(lines))
    fig, axes = plt.subplots(2, 2, figsize=(11, 9), constrained_layout=True)
    colors = {"stalkdem spring": "C0", "stalkdem rigid": "C1", "YADE": "C2",
              "PyElastica": "C3"}
    for ax, problem in zip(axes.flat, titles):
        for (code, pb), front in fronts.items():
            if pb != problem:
                continue
            if code.startswith("stalkdem"):
                model = code.split()[1]
                pts = [(r["wall_per_sim_s"], r.get("error")) for (p2, m, f), rows in
                       ours.items() if p2 == problem and m == model
                       for r in rows.values() if "skipped" not in r]
            else:
                pts = [(r["wall_per_sim_s"], r["error"]) for (c, p2, n), r in
                       peers_rows.items() if c == code and p2 == problem
                       and "skipped" not in r]
            pts = [(c, e) for c, e in pts if c and e and e > 0]
            if pts:
                ax.scatter([e for c, e in pts], [c for c, e in pts], s=12, alpha=0.4,
                           color=colors[code])
            if front:
                ax.plot([e for c, e in front], [c for c, e in front], "-o", ms=4,
                        color=colors[code], label=f"{code} (Pareto front)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("relative error")
        ax.set_ylabel("wall time per simulated second [s]")
        ax.set_title(titles[problem].split(":")[0] + ": " +
                     titles[problem].split(":")[1].split(" (")[0].strip(), fontsize=9)
        ax.axvline(1e-2, color="0.7", lw=0.6, ls=":")
        ax.axvline(1e-3, color="0.7", lw=0.6, ls=":")
        ax.legend(fontsize=7)
    fig.savefig(out / "speed_vs_error.png", dpi=110)
    plt.close(fig)
    (out / "speed_vs_error.json").write_text(json.dumps(
        {"headline": {f"{k[0]}@{k[1]}": v for k, v in headline.items()}}, indent=1))
    print(f"written {out / 'speed_vs_error.md'} and .png")


README = HERE.parent / "README.md"
README_BEGIN = "<!-- speed-vs-error headline: written by benchmarks/speed_vs_error.py -->"
README_END = "<!-- end of speed-vs-error headline -->"
PROBLEM_NAMES = {"1a": "1 static tip load 0.01 N (elastica)",
                 "1b": "1 static tip load 1e-4 N (P L^3/3EI)",
                 "2": "2 free vibration, f1 and f2",
                 "3": "3 default cut scene (vs its finest setting)"}


def update_readme(json_path=None):
    """Write the headline of the last full run (results/speed_vs_error.json) into the
    README between its markers, so that no number there is typed by hand."""
    data = json.loads(Path(json_path or HERE / "results" / "speed_vs_error.json")
                      .read_text())
    rows = ["| problem | error | stalkdem [s per simulated s] | setting | YADE / stalkdem "
            "| PyElastica / stalkdem | stalkdem, dt auto [s] | YADE / stalkdem, dt auto |",
            "|---|---|---|---|---|---|---|---|"]
    for key, cells in data["headline"].items():
        problem = cells[0]
        if problem == "3":
            continue
        rows.append("| " + " | ".join([PROBLEM_NAMES[problem]] + cells[1:]) + " |")
    text = README.read_text()
    a, b = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    README.write_text(text[:a] + "\n" + "\n".join(rows) + "\n" + text[b:])


BUDGET = 60.0
#: the errors the headline reports, per problem ("*": the others); problem 3 is
#: measured against a reference converged only to about a percent
HEADLINE_ERRORS = {"*": (1e-2, 1e-3), "3": (5e-2, 2e-2)}
#: a run longer than this (s) is timed once, not repeated
SINGLE_RUN_SECONDS = 5.0

if __name__ == "__main__":
    main()
