"""The run loop: scene -> model + initial state -> steps (recorded) -> result.

:func:`step` advances a state by n steps with the compiled kernel, so that a user can own
the loop (as MuJoCo's ``mj_step(m, d)`` or pymunk's ``space.step(dt)``). :func:`simulate`
is plan -> loop over chunks of steps -> assemble: :func:`plan_run` chooses the step, the
step count and the record and frame intervals; the kernel
(:func:`stalkdem.integrator.advance`) takes the steps in chunks of a fixed number of steps
(never of wall time, so a run is a pure function of its scene and initial state) and
records into buffers (:mod:`stalkdem.recording`); between chunks the loop shows progress
and checks the energy; then it builds the :class:`~stalkdem.result.Result`.
"""
from __future__ import annotations

import copy
import math
import sys
import threading
import time as _time
import warnings
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from . import defaults
from . import layout as L
from .compiling import compile_kernels
from .integrator import advance
from .limits import check_feasible
from .model import Model, State, build_model, initial_state
from .recording import Records, save_frame
from .structs import Frames
from .result import Result, balance_terms
from .scene import Scene, SceneError
from .timestep import choose_dt, stability_bound

#: seconds before the progress bar appears
PROGRESS_DELAY = 2.0
#: element-steps per chunk of the run loop (between two looks at the state: progress,
#: finiteness, energy): about 0.1-0.5 s of stepping
CHUNK_ELEMENT_STEPS = 1_000_000
#: energy rise (J) below which the energy check never stops a run: far below any real
#: instability, far above the round-off of a stalk at rest (about 1e-26 J)
ENERGY_CHECK_FLOOR = 1e-15
#: ... and, relative to the absolute energies in the balance (the gravitational
#: potential is about 1e-2 J at any height, and enters as a difference), the round-off
#: the check never stops a run for
ENERGY_CHECK_ROUNDOFF = 1e-10
#: seconds a first kernel call may take before the run says that it is compiling
COMPILE_NOTICE_DELAY = 1.0


class InstabilityError(RuntimeError):
    """The run went unstable; ``result`` holds what was recorded up to then (None when
    raised by :func:`step`)."""

    def __init__(self, message: str, result: Result | None = None):
        super().__init__(message)
        self.result = result


class Plan(NamedTuple):
    """How a run is taken: its step, step count and record and frame intervals."""
    dt: float             # s
    steps: int            # steps of dt to the duration (more where contact steps are taken)
    record_every: int     # steps between records of the time series
    records: int          # room for records (grown if the run takes more steps)
    frame_interval: float  # s between saved full states
    frames: int           # room for frames
    notes: tuple          # what the plan changed from the scene's settings, and why


def record_every(record_interval: float, dt: float) -> int:
    """Steps between two records of the time series (at least one)."""
    return max(1, int(round(record_interval / dt)))


def plan_run(scene: Scene, model: Model, state: State) -> Plan:
    """The step (the scene's, checked against the stability bound, or 'auto'), the
    steps from the state's time to the duration, and the record and frame intervals,
    widened where the scene's would need more than defaults.MAX_RECORDS records or
    defaults.MAX_FRAME_BYTES of frames."""
    sim = scene.simulation
    dt = float(choose_dt(model, sim.dt, sim.step_safety))
    if sim.dt != "auto":
        bound = stability_bound(model).dt_max
        if dt > bound and not sim.allow_unstable:
            raise SceneError("simulation.dt", sim.dt,
                             f"at most the stability bound {bound:.4g} s of this model "
                             f"('auto' takes {sim.step_safety} of it), or set "
                             "simulation.allow_unstable = true to run it anyway")
        if dt > bound:
            warnings.warn(f"simulation.dt = {dt:.4g} s exceeds the stability bound "
                          f"{bound:.4g} s; the run may go unstable", RuntimeWarning,
                          stacklevel=3)
    nsteps = max(0, int(math.ceil((sim.duration - state.time) / dt - 1e-9)))
    notes = []
    every = record_every(sim.record_interval, dt)
    if nsteps // every > defaults.MAX_RECORDS:
        wide = -(-nsteps // defaults.MAX_RECORDS)
        notes.append(f"the time series is recorded every {wide * dt:.3g} s (every {wide} "
                     f"steps), not every {every * dt:.3g} s, to stay within "
                     f"{defaults.MAX_RECORDS} records; raise "
                     "simulation.record_interval to choose the interval yourself")
        every = wide
    fi = max(sim.frame_interval, dt)
    span = max(sim.duration - state.time, 0.0)
    frame_bytes = sum(a.nbytes for a in state)
    max_frames = max(2, defaults.MAX_FRAME_BYTES // max(frame_bytes, 1) - 3)
    if span / fi > max_frames:
        wide = span / max_frames
        notes.append(f"full states are saved every {wide:.3g} s, not every {fi:.3g} s, "
                     f"to stay within {defaults.MAX_FRAME_BYTES / 2**20:.0f} MiB of "
                     "frames; raise simulation.frame_interval to choose the interval "
                     "yourself")
        fi = wide
    return Plan(dt=dt, steps=nsteps, record_every=every, records=nsteps // every + 3,
                frame_interval=fi, frames=int(span / fi) + 3,
                notes=tuple(notes))


def _instability_message(model: Model, state: State, dt: float, safety: float,
                         what: str) -> str:
    """When, where and why: the element that is non-finite, or else the element with
    the most kinetic energy, and the step against the stability bound."""
    bad = ~(np.isfinite(state.c).all(1) & np.isfinite(state.v).all(1)
            & np.isfinite(state.w).all(1))
    if bad.any():
        e = int(np.flatnonzero(bad)[0])
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            ke = model.mass * (state.v ** 2).sum(1) + model.inertia * (state.w ** 2).sum(1)
        e = int(np.argmax(ke))
    bound = stability_bound(model)
    cause = (f"the step dt = {dt:.3g} s exceeds the stability bound {bound.dt_max:.3g} s"
             if dt > bound.dt_max else
             f"the step dt = {dt:.3g} s is within the linear stability bound "
             f"{bound.dt_max:.3g} s, so a large deformation or a violent contact there")
    # above the bound: what 'auto' takes; within it: half the failing step, and no more
    # than 'auto' would take
    stable = safety * bound.dt_max if dt > bound.dt_max else \
        min(0.5 * dt, safety * bound.dt_max)
    return (f"{what} at t = {state.time:.6g} s, at element {e} (joint {e} below it); "
            f"likely cause: {cause} (limited by the {bound.limited_by}); a stable step "
            f"is dt <= {stable:.3g} s")


_noticed = False


class _CompileNotice:
    """Says once per process, on stderr, that the kernels are compiling when a first
    call takes longer than COMPILE_NOTICE_DELAY (a fresh numba cache)."""

    def __init__(self, enabled: bool):
        self._timer = None
        if enabled and not _noticed:
            self._timer = threading.Timer(COMPILE_NOTICE_DELAY, self._say)
            self._timer.daemon = True

    @staticmethod
    def _say():
        global _noticed
        _noticed = True
        print("stalkdem: compiling the kernels for this machine (once; they are cached "
              "for later runs) ...", file=sys.stderr, flush=True)

    def __enter__(self):
        if self._timer is not None:
            self._timer.start()
        return self

    def __exit__(self, *exc):
        if self._timer is not None:
            self._timer.cancel()
        return False


def step(model: Model, state: State, dt: float, n: int = 1,
         until: float = math.inf) -> int:
    """Advance ``state`` in place by up to n steps of dt (s), the kernel of
    :func:`simulate`, for a loop the caller owns; returns the steps taken. A step near a
    blade is the model's contact step (shorter than dt, :func:`stalkdem.contact.
    contact_step`), as in :func:`simulate`; no step goes past the time ``until`` (the
    step that reaches it is shortened to end on it: the loop ``while state.time < t:
    step(model, state, dt, until=t)`` ends exactly at t). ``state`` must hold its forces
    (as :func:`stalkdem.initial_state`, a previous step and a saved frame do). Raises
    :class:`InstabilityError` when the state becomes non-finite or rigid joints cannot
    be held (the state is then left as the failing step made it)."""
    taken, status = advance(model, state, dt, n, Records.none(state), until)
    if status:
        what = ("the rigid joints could not be held (RATTLE did not converge)"
                if status == 2 else "the state became non-finite")
        raise InstabilityError(_instability_message(model, state, dt, 0.7, what))
    return taken


def simulate(scene: Scene, progress: bool | None = None, state: State | None = None,
             model: Model | None = None, land_on_end: bool = True) -> Result:
    """Run a scene and return its :class:`~stalkdem.result.Result`.

    ``progress``: None shows a bar for runs longer than a few seconds, False never.
    ``state`` (with its ``model``) resumes a run from a saved state (for instance
    ``result.state_at(i)``): the run goes on from the state's time to
    ``scene.simulation.duration``, exactly as the uninterrupted run. Neither the scene,
    the model nor the state passed in is changed.
    ``land_on_end``: True, the last step is shortened to end exactly at the duration;
    False, the run stops after the first whole step that reaches it, so that a run
    continued from its end (a crop stalk's window, :mod:`stalkdem.crop`) takes the
    steps of one uninterrupted run.
    """
    from . import __version__
    scene.validated()
    sim = scene.simulation
    with _CompileNotice(progress is not False):
        model = model or build_model(scene)
        tc = _time.perf_counter()
        compile_kernels(model)           # compiles the kernels, or loads them from cache
        compile_time = _time.perf_counter() - tc
        state = initial_state(scene, model) if state is None else state.copy()
        plan = plan_run(scene, model, state)
        check_feasible(scene, model, plan.dt, plan.steps, plan.records, plan.frames)
        dt = plan.dt
        rec = Records.allocate(state, plan.record_every, plan.records)
        frames, nframes = Frames.allocate(state, plan.frames), [0]
        rec.record(model, state)         # record 0 and frame 0: the state at the start
        save_frame(frames, nframes, state)
        acc0 = state.acc.copy()
    end = sim.duration
    record_cap = max(plan.records, defaults.MAX_RECORDS)
    # frames at every frame interval of the run's own time (the first step reaching it)
    t0, fi = state.time, plan.frame_interval
    next_frame = t0 + fi
    chunk = max(1, CHUNK_ELEMENT_STEPS // model.elements)
    complete, message = True, ""
    tw = _time.perf_counter()
    bar = tqdm(total=round((end - t0) * 1e3, 6), unit="ms", delay=PROGRESS_DELAY,
               leave=False, disable=progress is False, bar_format="{l_bar}{bar}| "
               "{n:.3g}/{total:.3g} ms simulated [{elapsed}<{remaining}]")
    try:
        while state.time < end:
            before = state.time
            if land_on_end:
                taken, status = advance(model, state, dt, chunk, rec, end, next_frame)
            else:
                taken, status = advance(model, state, dt, chunk, rec, math.inf,
                                        min(next_frame, end))
            bar.update(round((state.time - before) * 1e3, 6))
            if status == 2:
                complete = False
                message = _instability_message(
                    model, state, dt, sim.step_safety,
                    "the rigid joints could not be held (RATTLE did not converge)")
                break
            if status == 1 or not (np.isfinite(state.c).all()
                                   and np.isfinite(state.v).all()):
                complete = False
                message = _instability_message(model, state, dt, sim.step_safety,
                                               "the state became non-finite")
                break
            if rec.count[0] >= rec.time.shape[0]:
                # more steps than planned (contact steps): more room, up to the bound
                rec = rec.grown(record_cap) if rec.time.shape[0] < record_cap \
                    else rec.thinned()
            if state.time >= next_frame:
                save_frame(frames, nframes, state)
                while next_frame <= state.time:
                    next_frame += fi
            err, scale = balance_terms(acc0, state.acc)
            floor = max(ENERGY_CHECK_FLOOR, ENERGY_CHECK_ROUNDOFF * (
                abs(acc0[L.A_U_GRAVITY]) + abs(state.acc[L.A_U_GRAVITY]) + scale))
            if -err > max(sim.energy_tolerance * scale, floor):
                complete = False
                message = _instability_message(
                    model, state, dt, sim.step_safety,
                    f"the energy rose {-err:.3g} J above the work put in "
                    f"({-err / scale:.2%} of the energy scale, tolerance "
                    f"{sim.energy_tolerance:.0%})")
                break
    finally:
        bar.close()
    wall = _time.perf_counter() - tw
    # the end state is always the last record and the last frame
    ir = int(rec.count[0])
    if rec.acc[ir - 1, L.A_STEPS] != state.acc[L.A_STEPS]:
        if ir >= rec.time.shape[0]:
            rec = rec.grown()
        rec.record(model, state)
    if frames.acc[nframes[0] - 1, L.A_STEPS] != state.acc[L.A_STEPS]:
        save_frame(frames, nframes, state)
    ir, jf = int(rec.count[0]), nframes[0]
    ncut = int(state.acc[L.A_NCUTS])
    result = Result(scene=copy.deepcopy(scene), model=model, dt=dt,
                    time=rec.time[:ir].copy(), contact=rec.table[:ir].copy(),
                    acc=rec.acc[:ir].copy(), tip=rec.tip[:ir].copy(),
                    cuts=state.cuts[:ncut].copy(), peak_force=state.peak.copy(),
                    frames=frames.head(jf), wall_time=wall,
                    compile_time=compile_time, complete=complete, message=message,
                    version=__version__, notes=list(plan.notes) + ([
                            f"the run took more steps than planned (its contact steps): "
                            f"its records were thinned to every {rec.every} steps, to "
                            f"stay within {record_cap} records"]
                            if rec.every != plan.record_every else []))
    if not complete:
        raise InstabilityError(message, result)
    return result
