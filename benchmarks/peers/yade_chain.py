"""YADE peer: clamped cantilever as a chain of GridNodes and GridConnections.

Run headless, single thread:

    OMP_NUM_THREADS=1 yade -n -x benchmarks/peers/yade_chain.py PROBLEM N OUTJSON [key=value ...]

PROBLEM is ``static`` (problem 1, P = 0.01 N), ``static_small`` (P = 1e-4 N) or
``vibration`` (problem 2); N is the number of GridConnections (N + 1 GridNodes);
OUTJSON is the result file. Optional ``key=value`` settings:

* ``repeats=3``      timed undamped segments (the median is reported)
* ``segment=0.3``    target wall seconds of one timed segment
* ``safety=0.9``     dt = safety * largest stable dt of the stability search
* ``dt=...``         fixed dt (skips the search)
* ``record=1.0``     simulated seconds of free vibration recorded (problem 2)
* ``ratchet=0``      Ig2_GridNode_GridNode_GridNodeGeom6D.avoidGranularRatcheting
* ``collider=1``     keep an InsertionSortCollider (as a real scene needs)
* ``relax_tol=``     relaxation stop: relative tip change per 0.05 T1 check, four
                     times in a row (default 1e-8 static, 1e-6 before the release;
                     the round-off jitter of the tip is ~2e-9 relative)
* ``drag=2``         relaxation drag in units of omega_1 * node mass (2 = mode 1
                     critically damped), via LinearDragEngine

Model (stated choices):

* solid circular section, radius 2 mm: E = EI / (pi r^4 / 4) = 1.432e8 Pa,
  EA = 1799 N, G = E / (2 (1 + 0.5)), J = 2 I;
* node masses from mu: CohFrictMat density = mu / (pi r^2), so gridConnection()
  lumps mu*l on interior nodes and mu*l/2 on the end nodes; node rotational
  inertia is YADE's own, 2/5 m r^2;
* bond stiffnesses are written into each CohFrictPhys after creation:
  kn = EA/l, ks = 12 EI/l^3, kr = EI/l, ktw = GJ/l. With
  avoidGranularRatcheting=False the shear displacement is taken at the bond's
  mid point (lever l/2, the same lever YADE uses for the shear force torque),
  so shear + bending springs reproduce the exact Euler-Bernoulli element
  stiffness matrix; with True (YADE's default) the shear kinematics uses the
  node radius as lever while the shear-force torque still uses l/2 (an
  unsymmetric coupling): at N = 15 that gives tip error +0.43 %, f1 -0.55 %,
  f2 -3.0 % and a 1.37x larger stable dt, against +0.004 %, -0.21 %, -0.73 %
  with False;
* clamp: base node blockedDOFs = 'xyzXYZ'; the tip load is a permanent force
  (O.forces.setPermF: dead load, +z); gravity off.

Problem 1: relax to rest under the load (LinearDragEngine, see ``relax``),
report the tip deflection, then time undamped stepping (drag removed, load
kept) from rest. Problem 2: relax under a 1e-4 N tip load, remove load and
drag, record the tip z at >= 2.5 kHz for ``record`` simulated seconds, and
measure f1, f2 (FFT peak + least-squares fit, common.measure_frequencies);
the timed segments follow the recording. Wall times per simulated second are
time-stamped inside the loop by a PyRunner (O.wait() polls at ~40 ms here).

dt: the largest stable step is found by a bisection on short undamped runs
(3000 steps from small random node velocities; unstable = kinetic energy grows
1000-fold), then multiplied by ``safety``. YADE's GlobalStiffnessTimeStepper
estimate (safety coefficient 1) and PWaveTimeStep() are reported next to it
(PWaveTimeStep uses the 2 mm node radius, not the spacing, so it is far too
small for long elements; GSTS misses the shear-rotation coupling and is too
large for the beam-constant bonds at small N).
"""

import json
import math
import os
import random
import statistics
import sys
import time

T_SCRIPT0 = time.perf_counter()

HERE = os.path.dirname(os.path.abspath(sys.argv[0] if sys.argv and sys.argv[0].endswith(".py") else __file__))
sys.path.insert(0, HERE)
import common as C  # noqa: E402

from yade import *  # noqa: E402,F401,F403
from yade import O, Vector3, config  # noqa: E402
from yade.gridpfacet import gridConnection, gridNode  # noqa: E402


# --------------------------------------------------------------------- arguments
def parse_args(argv):
    if len(argv) < 4:
        raise SystemExit("usage: yade -n -x yade_chain.py PROBLEM N OUTJSON [key=value ...]")
    opts = {"repeats": 3, "segment": 0.3, "safety": C.SAFETY, "dt": None, "record": 1.0,
            "ratchet": 0, "collider": 1, "drag": 2.0, "relax_tol": None}
    for kv in argv[4:]:
        k, v = kv.split("=", 1)
        if k not in opts:
            raise SystemExit(f"unknown option {k}")
        opts[k] = float(v)
    return C.canonical_problem(argv[1]), int(argv[2]), argv[3], opts


_MON = {"fn": None}


def _monitor():
    """Called by a PyRunner inside the simulation loop; pauses when fn() is true."""
    fn = _MON["fn"]
    if fn is not None and fn():
        O.pause()


def run_steps(n, every=None, fn=None):
    """Run n steps (O.run + O.wait), calling fn() every `every` steps from a PyRunner.

    O.wait() polls at ~40 ms on this machine (O.run(n, True) the same), so any
    timing or sampling is done by the PyRunner inside the loop, never by
    timing O.run calls; fn() returning True stops the run early (O.pause()).
    """
    if fn is not None:
        pr = PyRunner(iterPeriod=int(every), command="_monitor()")
        O.engines = O.engines + [pr]
        pr.iterLast = O.iter
        _MON["fn"] = fn
    try:
        O.run(int(n))
        O.wait()
    finally:
        if fn is not None:
            O.engines = O.engines[:-1]
            _MON["fn"] = None


# --------------------------------------------------------------------- scene
class Chain:
    def __init__(self, N, ratchet=False, collider=True):
        self.N = N
        self.l = C.L / N
        O.reset()
        mat = O.materials.append(CohFrictMat(
            young=C.E_MOD, poisson=0.3, density=C.RHO, frictionAngle=0.0,
            normalCohesion=1e30, shearCohesion=1e30, momentRotationLaw=True,
            isCohesive=True, fragile=False, label="stalk"))
        engines = [ForceResetter()]
        if collider:
            engines.append(InsertionSortCollider([Bo1_GridConnection_Aabb()]))
        engines += [
            InteractionLoop(
                [Ig2_GridNode_GridNode_GridNodeGeom6D(avoidGranularRatcheting=bool(ratchet))],
                [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True, setCohesionOnNewContacts=False)],
                [Law2_ScGeom6D_CohFrictPhys_CohesionMoment()],
            ),
            NewtonIntegrator(damping=0.0, gravity=(0, 0, 0), label="newton"),
        ]
        O.engines = engines  # before gridConnection(): it creates the bonds through these functors
        l = self.l
        self.nodes = [O.bodies.append(gridNode((0, i * l, 0), C.RADIUS, wire=False, fixed=False, material=mat))
                      for i in range(N + 1)]
        self.conns = [O.bodies.append(gridConnection(self.nodes[i], self.nodes[i + 1], C.RADIUS, material=mat))
                      for i in range(N)]
        O.bodies[self.nodes[0]].state.blockedDOFs = "xyzXYZ"
        n_int = 0
        for I in O.interactions:
            I.phys.kn = C.EA / l
            I.phys.ks = 12.0 * C.EI / l**3
            I.phys.kr = C.EI / l
            I.phys.ktw = C.GJ / l
            n_int += 1
        assert n_int == N, n_int
        self.tip = self.nodes[-1]
        self.newton = [e for e in O.engines if isinstance(e, NewtonIntegrator)][0]

    def tip_state(self):
        s = O.bodies[self.tip].state
        axis, ang = s.ori.toAxisAngle()
        return s.pos[2], C.L - s.pos[1], ang * (1.0 if axis[0] >= 0 else -1.0)

    def kinetic(self):
        ek = 0.0
        for i in self.nodes[1:]:
            s = O.bodies[i].state
            ek += 0.5 * s.mass * s.vel.squaredNorm() + 0.5 * s.inertia[0] * s.angVel.squaredNorm()
        return ek

    def zero_velocities(self):
        for i in self.nodes:
            O.bodies[i].state.vel = Vector3(0, 0, 0)
            O.bodies[i].state.angVel = Vector3(0, 0, 0)


def gsts_estimate(N, ratchet, collider):
    """YADE's own GlobalStiffnessTimeStepper estimate (safety coefficient 1)."""
    ch = Chain(N, ratchet, collider)
    O.dt = 1e-12
    O.engines = O.engines[:-1] + [GlobalStiffnessTimeStepper(active=True, timeStepUpdateInterval=1,
                                                             timestepSafetyCoefficient=1.0),
                                  O.engines[-1]]
    run_steps(3)
    return float(O.dt)


def is_stable(N, dt, ratchet, collider, steps=3000, seed=1):
    ch = Chain(N, ratchet, collider)
    O.dt = dt
    rnd = random.Random(seed)
    v = 1e-6
    for i in ch.nodes[1:]:
        s = O.bodies[i].state
        s.vel = Vector3(*[rnd.uniform(-v, v) for _ in range(3)])
        s.angVel = Vector3(*[rnd.uniform(-v, v) / C.RADIUS for _ in range(3)])
    e0 = ch.kinetic()
    flag = {"unstable": False}

    def check():
        e = ch.kinetic()
        if not math.isfinite(e) or e > 1e3 * e0:
            flag["unstable"] = True
            return True
        return False

    run_steps(steps, 100, check)
    return not (flag["unstable"] or check())


def relax(ch, P, drag, tol, max_sim):
    """Dynamic relaxation under the tip load P with viscous drag on the nodes.

    A LinearDragEngine (before NewtonIntegrator) applies F = -b v to the free
    nodes with b = drag * omega_1 * m (m = interior node mass), i.e. mode 1 is
    critically damped for drag = 2. (NewtonIntegrator's local damping was
    tried first: at 0.7 it destabilises the step near the critical dt and its
    quasi-static creep takes ~3 s of simulated time at N = 40.) Converged when
    the tip deflection changes by less than tol (relative) over four
    consecutive checks, 0.05 T1 apart.
    """
    O.forces.setPermF(ch.tip, Vector3(0, 0, P))
    f1 = C.references("vibration")["f1"]
    m = O.bodies[ch.nodes[1]].state.mass
    b = drag * 2.0 * math.pi * f1 * m
    eng = LinearDragEngine(ids=list(ch.nodes[1:]), nu=b / (6.0 * math.pi * C.RADIUS))
    O.engines = O.engines[:-1] + [eng, O.engines[-1]]
    chunk = max(50, int(0.05 / f1 / O.dt))
    st = {"prev": None, "quiet": 0}

    def check():
        z = ch.tip_state()[0]
        if st["prev"] is not None and abs(z - st["prev"]) < tol * abs(z):
            st["quiet"] += 1
        else:
            st["quiet"] = 0
        st["prev"] = z
        return st["quiet"] >= 4

    t0 = time.perf_counter()
    it0 = O.iter
    try:
        run_steps(int(max_sim / O.dt), chunk, check)
    finally:
        O.engines = [e for e in O.engines if not isinstance(e, LinearDragEngine)]
    return {"relax_sim_time": O.time, "relax_drag_b": b, "relax_steps": O.iter - it0,
            "relax_wall": time.perf_counter() - t0, "relax_converged": st["quiet"] >= 4}


def timed_segments(ch, repeats, segment_wall):
    """Wall time per simulated second of undamped stepping: median of `repeats` segments.

    Segment boundaries are time-stamped by a PyRunner inside the loop; the
    segment length is calibrated so one segment takes about segment_wall seconds.
    """
    marks = []

    def mark():
        marks.append((O.iter, time.perf_counter()))
        return False

    run_steps(2001, 1000, mark)
    per_step = (marks[-1][1] - marks[0][1]) / (marks[-1][0] - marks[0][0])
    nseg = max(1000, int(segment_wall / max(per_step, 1e-9)))
    marks.clear()
    repeats = int(repeats)
    run_steps(nseg * (repeats + 1) + 1, nseg, mark)
    seg = [(marks[i + 1][1] - marks[i][1], marks[i + 1][0] - marks[i][0]) for i in range(len(marks) - 1)]
    seg = seg[-repeats:]
    rates = [w / (n * O.dt) for w, n in seg]
    walls = [w for w, n in seg]
    steps = sum(n for w, n in seg)
    return {"steps": steps, "steps_per_repeat": nseg, "repeats": len(seg), "sim_time": steps * O.dt,
            "wall_time": sum(walls), "wall_per_sim_s": statistics.median(rates),
            "wall_per_sim_s_all": rates, "wall_per_step": statistics.median(walls) / nseg}


def main():
    problem, N, out, opts = parse_args(sys.argv)
    ratchet, collider = bool(opts["ratchet"]), bool(opts["collider"])
    ref = C.references(problem)
    res = {"code": "yade", "version": str(config.version), "problem": problem, "elements": N,
           "nodes": N + 1, "model": "GridNode/GridConnection chain, CohFrictPhys kn=EA/l ks=12EI/l^3 "
                                    "kr=EI/l ktw=GJ/l, Law2_ScGeom6D_CohFrictPhys_CohesionMoment",
           "avoidGranularRatcheting": ratchet, "collider": collider,
           "E": C.E_MOD, "EA": C.EA, "GJ": C.GJ, "poisson": C.POISSON, "radius": C.RADIUS,
           "omp_threads": os.environ.get("OMP_NUM_THREADS"), "reference": ref}
    t_setup = time.perf_counter()
    res["script_import_s"] = t_setup - T_SCRIPT0

    # ---- time step
    t0 = time.perf_counter()
    res["dt_gsts"] = gsts_estimate(N, ratchet, collider)
    if opts["dt"]:
        dt = float(opts["dt"])
        res["dt_method"] = "fixed by caller"
    else:
        guess = res["dt_gsts"]
        dt_stable, trials = C.bisect_stable_dt(lambda d: is_stable(N, d, ratchet, collider), guess)
        res["dt_stable"] = dt_stable
        res["dt_search_trials"] = trials
        dt = opts["safety"] * dt_stable
        res["dt_method"] = (f"bisection on 3000-step undamped runs from random velocities "
                            f"(unstable = KE x1000); dt = {opts['safety']} x largest stable")
    res["safety"] = opts["safety"]
    res["dt"] = dt
    res["dt_search_wall"] = time.perf_counter() - t0

    # ---- problem
    t0 = time.perf_counter()
    ch = Chain(N, ratchet, collider)
    # YADE's p-wave estimate uses the node radius, not the node spacing: not used, reported only
    res["dt_pwave"] = float(PWaveTimeStep())
    O.dt = dt
    res["build_wall"] = time.perf_counter() - t0
    if problem.startswith("static"):
        P = ref["load"]
        tol = opts["relax_tol"] or 1e-8
        res.update(relax(ch, P, opts["drag"], tol, max_sim=10.0))
        z, s, th = ch.tip_state()
        res.update({"tip_deflection": z, "axial_shortening": s, "tip_rotation": th,
                    **C.static_errors(z, s, th, ref)})
        # undamped stepping from rest, load kept
        ch.zero_velocities()
        res.update(timed_segments(ch, opts["repeats"], opts["segment"]))
        res["errors"] = {"tip": res["error_tip"]}
    else:
        P0 = ref["initial_tip_load"]
        # the released shape only has to excite modes 1 and 2: a loose tolerance is enough
        tol = opts["relax_tol"] or 1e-6
        res.update(relax(ch, P0, opts["drag"], tol, max_sim=10.0))
        res["initial_tip_deflection"] = ch.tip_state()[0]
        O.forces.setPermF(ch.tip, Vector3(0, 0, 0))
        ch.zero_velocities()
        ch.newton.damping = 0.0
        # record the tip signal at >= 2.5 kHz (f3 = 124 Hz) from a PyRunner
        every = max(1, int(4e-4 / dt))
        tip = O.bodies[ch.tip].state
        t_start = O.time
        ts, zs = [O.time], [tip.pos[2]]

        def rec():
            # inside the step: positions are already at O.time + dt (O.time advances after the engines)
            ts.append(O.time + O.dt)
            zs.append(tip.pos[2])
            return False

        n_samples = int(opts["record"] / (every * dt)) + 1
        t0 = time.perf_counter()
        run_steps((n_samples - 1) * every, every, rec)
        rec_wall = time.perf_counter() - t0
        t_arr = [t - t_start for t in ts]
        f_ref = [ref["f1"], ref["f2"], ref["f3"]]
        f_fft, f_fit, resid = C.measure_frequencies(t_arr, zs, f_ref, n_fit=3)
        res.update({"record_sim_time": t_arr[-1], "record_samples": len(zs), "record_every": every,
                    "record_wall": rec_wall, "record_wall_per_sim_s": rec_wall / t_arr[-1],
                    "f_fft": [float(v) for v in f_fft], "f_fit": [float(v) for v in f_fit],
                    "fit_rel_residual": resid,
                    "f1": float(f_fit[0]), "f2": float(f_fit[1]),
                    "error_f1": C.rel_err(f_fit[0], ref["f1"]), "error_f2": C.rel_err(f_fit[1], ref["f2"]),
                    "error_f1_fft": C.rel_err(f_fft[0], ref["f1"]),
                    "error_f2_fft": C.rel_err(f_fft[1], ref["f2"])})
        res.update(timed_segments(ch, opts["repeats"], opts["segment"]))
        res["errors"] = {"f1": res["error_f1"], "f2": res["error_f2"]}
    res["script_wall"] = time.perf_counter() - T_SCRIPT0
    with open(out, "w") as fh:
        json.dump(res, fh, indent=1)
    print("YADE_CHAIN_DONE", json.dumps({k: res[k] for k in ("problem", "elements", "dt", "wall_per_sim_s")}))


main()
