"""The run loop: scene -> model + initial state -> steps (recorded) -> result.

The compiled kernel :func:`stalkdem.integrator.advance` takes the steps between two
records; this loop only copies the recorded arrays, checks that the state is finite,
and shows progress (tqdm, after two seconds) for long runs.
"""
from __future__ import annotations

import math
import time as _time

import numpy as np
from tqdm import tqdm

from . import layout as L
from .integrator import advance
from .model import Model, State, build_model, initial_state
from .result import Frames, Result
from .scene import Scene
from .timestep import choose_dt, stability_bound

#: seconds before the progress bar appears
PROGRESS_DELAY = 2.0


class InstabilityError(RuntimeError):
    """The run went unstable; ``result`` holds what was recorded up to then."""

    def __init__(self, message: str, result: Result):
        super().__init__(message)
        self.result = result


def _kernel_args(model: Model, s: State):
    return (s.c, s.t, s.v, s.w, model.mass, model.inertia, model.length, s.intact,
            *model.joint_args(), s.G, s.U_joint, s.table, s.acc, s.cuts, s.peak)


def _instability_message(model: Model, state: State, dt: float) -> str:
    bad = ~(np.isfinite(state.c).all(1) & np.isfinite(state.v).all(1)
            & np.isfinite(state.w).all(1))
    e = int(np.flatnonzero(bad)[0]) if bad.any() else -1
    bound = stability_bound(model)
    return (f"the state became non-finite at t = {state.time:.6g} s, first at element "
            f"{e}; likely cause: the step dt = {dt:.3g} s exceeds the stability bound "
            f"{bound.dt_max:.3g} s (limited by the {bound.limited_by}); a stable step is "
            f"dt <= {0.7 * bound.dt_max:.3g} s")


def simulate(scene: Scene, progress: bool | None = None, state: State | None = None,
             model: Model | None = None) -> Result:
    """Run a scene and return its :class:`~stalkdem.result.Result`.

    ``progress``: None shows a bar for runs longer than a few seconds, False never.
    ``state`` (with its ``model``) resumes a run from a saved state: the run goes on from
    the state's time to ``scene.simulation.duration``.
    """
    from . import __version__
    scene.validated()
    sim = scene.simulation
    model = model or build_model(scene)
    state = initial_state(scene, model) if state is None else state.copy()
    dt = choose_dt(model, sim.dt, sim.step_safety)
    t0 = state.time
    nsteps = max(0, int(math.ceil((sim.duration - t0) / dt - 1e-9)))
    rec_every = max(1, int(round(sim.record_interval / dt)))
    frame_every = max(1, int(round(sim.frame_interval / dt)))
    nrec = nsteps // rec_every + 1 + (1 if nsteps % rec_every else 0)
    n, nb = model.elements, model.blades
    times = np.empty(nrec)
    contact = np.empty((nrec, nb, L.CT_SIZE))
    acc = np.empty((nrec, L.ACC_SIZE))
    tip = np.empty((nrec, 3))
    f_time, f_c, f_t, f_v, f_w, f_i = [], [], [], [], [], []

    def record(i):
        times[i] = state.time
        contact[i] = state.table
        acc[i] = state.acc
        tip[i] = state.c[-1] + 0.5 * model.length[-1] * state.t[-1]

    def frame():
        f_time.append(state.time)
        for lst, arr in ((f_c, state.c), (f_t, state.t), (f_v, state.v), (f_w, state.w),
                         (f_i, state.intact)):
            lst.append(arr.copy())

    args = _kernel_args(model, state)
    tc = _time.perf_counter()
    advance(*args, dt, 0)  # compiles the kernel, or loads it from the cache
    compile_time = _time.perf_counter() - tc
    record(0)
    frame()
    irec, done, message, complete = 1, 0, "", True
    tw = _time.perf_counter()
    bar = tqdm(total=nsteps, unit="step", delay=PROGRESS_DELAY, leave=False,
               disable=progress is False)
    try:
        while done < nsteps:
            chunk = min(rec_every, nsteps - done)
            taken = advance(*args, dt, chunk)
            done += taken
            bar.update(taken)
            if taken < chunk or not (np.isfinite(state.c).all() and
                                     np.isfinite(state.v).all()):
                complete, message = False, _instability_message(model, state, dt)
                break
            record(irec)
            irec += 1
            if done % frame_every < chunk or done == nsteps:
                frame()
    finally:
        bar.close()
    wall = _time.perf_counter() - tw
    ncut = int(state.acc[L.A_NCUTS])
    result = Result(scene=scene, model=model, dt=dt, time=times[:irec].copy(),
                    contact=contact[:irec].copy(), acc=acc[:irec].copy(),
                    tip=tip[:irec].copy(), cuts=state.cuts[:ncut].copy(),
                    peak_force=state.peak.copy(),
                    frames=Frames(np.array(f_time), np.array(f_c), np.array(f_t),
                                  np.array(f_v), np.array(f_w), np.array(f_i)),
                    final=state, wall_time=wall, compile_time=compile_time,
                    complete=complete, message=message, version=__version__)
    if not complete:
        raise InstabilityError(message, result)
    return result
