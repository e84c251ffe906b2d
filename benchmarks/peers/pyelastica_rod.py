"""PyElastica peer: clamped cantilever as a Cosserat rod (problems 1 and 2).

    python benchmarks/peers/pyelastica_rod.py PROBLEM N [OUTJSON] [--repeats R]

or ``run(problem, elements, repeats=3) -> dict`` from Python.

Model (stated choices):

* ``CosseratRod.straight_rod`` along +y from the origin, normal +z, N elements,
  radius 2 mm, density mu / (pi r^2) (so the nodal masses are PyElastica's
  lumped mu*dx, mu*dx/2 at the ends), E = EI / (pi r^4 / 4) = 1.432e8 Pa,
  shear modulus G = E / (2 (1 + nu)) with Poisson ratio nu = 0.5 (PyElastica's
  default for soft rods);
* clamp: ``OneEndFixedBC`` on node 0 and the directors of element 0 (as in
  PyElastica's Timoshenko example) -- so the first element is rigidly clamped
  and bending starts at the first interior Voronoi node (x = dx): the rod
  behaves about dx/2 shorter, an O(1/N) error (tip deflection ~ -1.5 dx/L,
  frequencies ~ +dx/L);
* tip load: a dead force (0, 0, P) on the last node, applied by a small
  ``NoForces`` subclass (constant, no ramp);
* integrator: ``PositionVerlet``, stepped in a plain Python loop
  (``stepper.step(sim, t, dt)``);
* static solution: dynamic relaxation with a switchable uniform viscous damper
  (v, omega *= exp(-nu_d dt), nu_d = 2 omega_1, i.e. mode 1 critically damped);
  the reported speed is that of undamped stepping;
* dt: bisection for the largest stable step on 3000-step undamped runs from
  small random nodal velocities (unstable = kinetic energy grows 1000-fold),
  times the safety factor 0.9.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time

import numpy as np

try:  # as a package module, or run as a script
    from . import common as C
except ImportError:  # pragma: no cover
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import common as C  # type: ignore

_T_IMPORT0 = time.perf_counter()
import elastica as ea  # noqa: E402
from elastica.dissipation import DamperBase  # noqa: E402
from elastica.external_forces import NoForces  # noqa: E402

_T_IMPORT = time.perf_counter() - _T_IMPORT0


def version():
    try:
        from importlib.metadata import version as _v

        return _v("pyelastica")
    except Exception:  # pragma: no cover
        return "unknown"


class TipLoad(NoForces):
    """Dead force on the last node; ``force`` is a shared array the caller may change."""

    def __init__(self, force):
        super().__init__()
        self.force = force  # not copied: Rod.set_load writes into it

    def apply_forces(self, system, time=np.float64(0.0)):
        system.external_forces[:, -1] += self.force


class SwitchableDamper(DamperBase):
    """Uniform viscous damping v, omega *= control["factor"] each step (1.0 = off)."""

    def __init__(self, control, **kwargs):
        super().__init__(**kwargs)
        self.control = control

    def dampen_rates(self, system, time):
        f = self.control["factor"]
        if f != 1.0:
            system.velocity_collection *= f
            system.omega_collection *= f


class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping, ea.CallBacks):
    pass


class Rod:
    """One finalized PyElastica simulator holding the cantilever."""

    def __init__(self, N, dt, damping_rate=0.0, load=0.0):
        self.N = N
        self.dt = float(dt)
        self.sim = _Sim()
        self.rod = ea.CosseratRod.straight_rod(
            n_elements=N, start=np.zeros(3), direction=np.array([0.0, 1.0, 0.0]),
            normal=np.array([0.0, 0.0, 1.0]), base_length=C.L, base_radius=C.RADIUS,
            density=C.RHO, youngs_modulus=C.E_MOD, shear_modulus=C.G_MOD)
        self.sim.append(self.rod)
        self.sim.constrain(self.rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,),
                                           constrained_director_idx=(0,))
        self.force = np.array([0.0, 0.0, load])
        self.sim.add_forcing_to(self.rod).using(TipLoad, self.force)
        self.control = {"factor": 1.0}
        self.sim.dampen(self.rod).using(SwitchableDamper, self.control)
        self.set_damping(damping_rate)
        self.sim.finalize()
        self.stepper = ea.PositionVerlet()
        self.time = np.float64(0.0)

    def set_damping(self, rate):
        """Viscous damping rate [1/s] (0 = undamped): v, omega *= exp(-rate dt) per step."""
        self.control["factor"] = math.exp(-float(rate) * self.dt)

    def set_load(self, P):
        self.force[:] = (0.0, 0.0, P)

    def step(self, n):
        st, sim, dt, t = self.stepper, self.sim, self.dt, self.time
        for _ in range(int(n)):
            t = st.step(sim, t, dt)
        self.time = t

    def tip(self):
        p = self.rod.position_collection[:, -1]
        d3 = self.rod.director_collection[2, :, -1]  # tangent of the last element
        return float(p[2]), float(C.L - p[1]), float(math.atan2(d3[2], d3[1]))

    def kinetic(self):
        r = self.rod
        ek = 0.5 * np.sum(r.mass * np.sum(r.velocity_collection**2, axis=0))
        J = np.diagonal(r.mass_second_moment_of_inertia).T  # (3, n_elem)
        ek += 0.5 * np.sum(J * r.omega_collection**2)
        return float(ek)

    def zero_velocities(self):
        self.rod.velocity_collection[...] = 0.0
        self.rod.omega_collection[...] = 0.0


def _is_stable(N, dt, steps=3000, seed=1):
    r = Rod(N, dt)
    rng = np.random.default_rng(seed)
    v = 1e-6
    r.rod.velocity_collection[...] = rng.uniform(-v, v, r.rod.velocity_collection.shape)
    r.rod.omega_collection[...] = rng.uniform(-v, v, r.rod.omega_collection.shape) / C.RADIUS
    e0 = r.kinetic()
    for _ in range(steps // 250):
        r.step(250)
        e = r.kinetic()
        if not math.isfinite(e) or e > 1e3 * e0:
            return False
    return True


_DT_CACHE = {}
_STARTUP = {}


def stable_dt(N):
    """Largest stable dt (bisection), cached per N. Returns (dt, trials, wall)."""
    if N not in _DT_CACHE:
        t0 = time.perf_counter()
        guess = 0.5 * C.RADIUS / math.sqrt(C.E_MOD / C.RHO)
        dt, trials = C.bisect_stable_dt(lambda d: _is_stable(N, d), guess)
        _DT_CACHE[N] = (dt, trials, time.perf_counter() - t0)
    return _DT_CACHE[N]


def _relax(r, P, tol, max_sim):
    r.set_load(P)
    f1 = C.references("vibration")["f1"]
    r.set_damping(2.0 * 2.0 * math.pi * f1)
    chunk = max(50, int(0.05 / f1 / r.dt))
    prev, quiet, t0, steps = None, 0, time.perf_counter(), 0
    while r.time < max_sim:
        r.step(chunk)
        steps += chunk
        z = r.tip()[0]
        if prev is not None and abs(z - prev) < tol * abs(z):
            quiet += 1
            if quiet >= 4:
                break
        else:
            quiet = 0
        prev = z
    r.set_damping(0.0)
    return {"relax_sim_time": float(r.time), "relax_steps": steps,
            "relax_wall": time.perf_counter() - t0, "relax_converged": quiet >= 4,
            "relax_damping_rate": 4.0 * math.pi * f1}


def _timed(r, repeats, segment_wall=0.5):
    r.set_damping(0.0)
    t0 = time.perf_counter()
    r.step(200)
    per_step = (time.perf_counter() - t0) / 200
    nseg = max(500, int(segment_wall / per_step))
    rates, walls = [], []
    for _ in range(int(repeats)):
        t0 = time.perf_counter()
        r.step(nseg)
        w = time.perf_counter() - t0
        walls.append(w)
        rates.append(w / (nseg * r.dt))
    return {"steps": nseg * int(repeats), "steps_per_repeat": nseg, "repeats": int(repeats),
            "sim_time": nseg * r.dt * int(repeats), "wall_time": sum(walls),
            "wall_per_sim_s": statistics.median(rates), "wall_per_sim_s_all": rates,
            "wall_per_step": statistics.median(walls) / nseg}


def run(problem, elements, repeats=3, safety=C.SAFETY, dt=None, record=1.0, segment_wall=0.5):
    """Run one peer case; returns a result dict (see benchmarks/peers/__init__.py)."""
    t_call = time.perf_counter()
    problem = C.canonical_problem(problem)
    N = int(elements)
    ref = C.references(problem)
    res = {"code": "pyelastica", "version": version(), "problem": problem, "elements": N,
           "nodes": N + 1, "model": "CosseratRod.straight_rod, OneEndFixedBC, PositionVerlet",
           "E": C.E_MOD, "G": C.G_MOD, "poisson": C.POISSON, "radius": C.RADIUS,
           "reference": ref, "import_s": _T_IMPORT}
    # start-up: import + the first finalize and steps in this process (numba loads its
    # on-disk cache then; on an empty cache the one-off compilation adds ~25 s)
    t0 = time.perf_counter()
    warm = Rod(N, 1e-7)
    warm.step(3)
    res["build_s"] = time.perf_counter() - t0
    if "first" not in _STARTUP:
        _STARTUP["first"] = _T_IMPORT + res["build_s"]
    res["startup_s"] = _STARTUP["first"]
    if dt is None:
        dt_stable, trials, wall = stable_dt(N)
        res.update({"dt_stable": dt_stable, "dt_search_trials": trials, "dt_search_wall": wall,
                    "dt_method": f"bisection on 3000-step undamped runs from random velocities "
                                 f"(unstable = KE x1000); dt = {safety} x largest stable"})
        dt = safety * dt_stable
    else:
        res["dt_method"] = "fixed by caller"
    res["safety"] = safety
    res["dt"] = dt
    r = Rod(N, dt)
    if problem.startswith("static"):
        res.update(_relax(r, ref["load"], 1e-8, max_sim=5.0))
        z, s, th = r.tip()
        res.update({"tip_deflection": z, "axial_shortening": s, "tip_rotation_last_element": th,
                    **C.static_errors(z, s, th, ref)})
        r.zero_velocities()
        res.update(_timed(r, repeats, segment_wall))
        res["errors"] = {"tip": res["error_tip"]}
    else:
        # the released shape only has to excite modes 1 and 2: a loose tolerance is enough
        res.update(_relax(r, ref["initial_tip_load"], 1e-6, max_sim=5.0))
        res["initial_tip_deflection"] = r.tip()[0]
        r.set_load(0.0)
        r.zero_velocities()
        every = max(1, int(4e-4 / dt))
        n_samples = int(record / (every * dt)) + 1
        t0_sim = float(r.time)
        ts, zs = [0.0], [r.tip()[0]]
        pos = r.rod.position_collection
        t0 = time.perf_counter()
        for k in range(1, n_samples):
            r.step(every)
            ts.append(float(r.time) - t0_sim)
            zs.append(float(pos[2, -1]))
        rec_wall = time.perf_counter() - t0
        f_fft, f_fit, resid = C.measure_frequencies(ts, zs, [ref["f1"], ref["f2"], ref["f3"]], n_fit=3)
        res.update({"record_sim_time": ts[-1], "record_samples": len(zs), "record_every": every,
                    "record_wall": rec_wall, "record_wall_per_sim_s": rec_wall / ts[-1],
                    "f_fft": [float(v) for v in f_fft], "f_fit": [float(v) for v in f_fit],
                    "fit_rel_residual": resid, "f1": float(f_fit[0]), "f2": float(f_fit[1]),
                    "error_f1": C.rel_err(f_fit[0], ref["f1"]), "error_f2": C.rel_err(f_fit[1], ref["f2"]),
                    "error_f1_fft": C.rel_err(f_fft[0], ref["f1"]),
                    "error_f2_fft": C.rel_err(f_fft[1], ref["f2"])})
        res.update(_timed(r, repeats, segment_wall))
        res["errors"] = {"f1": res["error_f1"], "f2": res["error_f2"]}
    res["call_wall"] = time.perf_counter() - t_call
    return res


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("elements", type=int)
    ap.add_argument("outjson", nargs="?")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--record", type=float, default=1.0)
    a = ap.parse_args(argv)
    res = run(a.problem, a.elements, repeats=a.repeats, record=a.record)
    txt = json.dumps(res, indent=1)
    if a.outjson:
        with open(a.outjson, "w") as fh:
            fh.write(txt)
    print(json.dumps({k: res[k] for k in ("problem", "elements", "dt", "wall_per_sim_s", "errors")}))


if __name__ == "__main__":
    main()
