"""What a run would cost before it starts: steps, run time and memory, against limits.

A scene can be valid key by key and still not be able to run: ``duration = 1e4`` keeps
hundreds of GiB of records, ``elements = 100000`` on a 0.3 m stalk needs steps of a few
picoseconds. :func:`check_feasible` (called by :func:`stalkdem.simulate` once the step
and the step count are known, before anything is allocated) refuses such a run with a
:class:`~stalkdem.scene.SceneError` that says what it would cost and which key lowers
that. The limits are module constants; an API user who really means it may raise them
(``stalkdem.limits.MAX_ELEMENT_STEPS = 1e12``).
"""
from __future__ import annotations

import math
import os
from typing import NamedTuple

from . import defaults
from . import layout as L
from .scene import Scene, SceneError, shown

#: Cost of a run, for the estimate in messages: seconds per step and per element and
#: step (benchmarks/speed_vs_error.py's estimate on this 2-core machine, a little above
#: the measured 1.2e-7 s per element and step at 160 elements); rigid joints cost about
#: this factor more per element (the constraint iterations).
SECONDS_PER_STEP = 1.5e-6
SECONDS_PER_ELEMENT_STEP = 1.5e-7
RIGID_COST_FACTOR = 3.0
#: Largest run stalkdem starts, in element-steps (steps x elements x the rigid factor):
#: about 12 minutes at the cost above, so that a scene that would keep the machine busy
#: for hours is refused with its cost instead of starting in silence. The benchmarks'
#: largest runs are below 1e9; an API user who means it may raise it.
MAX_ELEMENT_STEPS = 5e9
#: Fraction of the machine's memory (physical, or the container's limit if lower) that
#: a run's records and saved frames may take.
MEMORY_FRACTION = 0.5
#: The recorded series and frames are held while the run goes and copied once into the
#: Result at its end: peak memory is about this many times the buffers.
MEMORY_COPIES = 2
#: Memory assumed when the machine's cannot be found out, bytes.
FALLBACK_MEMORY = 8 << 30
_FLOAT = 8   # bytes


def record_bytes(model) -> int:
    """Bytes of one record of the time series (time, contact table, accumulators, tip)."""
    return _FLOAT * (1 + model.blades * L.CT_SIZE + L.ACC_SIZE + 3)


def frame_bytes(model) -> int:
    """Bytes of one saved frame: a whole state of the model."""
    from .model import empty_state
    return sum(a.nbytes for a in empty_state(model))


def machine_memory() -> int:
    """Physical memory, or the cgroup (container) limit when that is lower, bytes."""
    total = FALLBACK_MEMORY
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        pass
    for path in ("/sys/fs/cgroup/memory.max",
                 "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def _hours(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.2g} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.2g} h"
    if seconds < 3e9:
        return f"{seconds / 86400:.2g} days"
    return f"{seconds / 3.15e7:.2g} years"


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2 ** 30:.3g} GiB"


def _refuse(scene: Scene, key: str, reason: str):
    section, name = key.split(".")
    value = getattr(getattr(scene, section), name)
    raise SceneError(key, value, reason, message=(
        f"scene key '{key}' = {shown(value)} cannot run: {reason}"))


def _costly_key(scene: Scene, model, work: float) -> str:
    """The key to name for a run with too many element-steps: the duration when it is
    the larger factor over the default scene's cost, else what makes the steps short
    or many (dt, step_safety, elements, or the stiffest spring)."""
    sim, st = scene.simulation, scene.stalk
    from .timestep import stability_bound
    bound = stability_bound(model)
    r_duration = sim.duration / defaults.DURATION
    default_steps = defaults.DURATION / (defaults.STEP_SAFETY * _default_bound())
    r_rest = work / (default_steps * defaults.STALK_ELEMENTS) / max(r_duration, 1e-300)
    if r_duration >= r_rest:
        return "simulation.duration"
    if sim.dt != "auto":
        return "simulation.dt"
    if sim.step_safety < defaults.STEP_SAFETY / 10:
        return "simulation.step_safety"
    if st.elements > defaults.STALK_ELEMENTS:
        return "stalk.elements"
    if bound.limited_by == "joint springs":
        return "stalk.stretch_rigidity" if st.stretch_rigidity >= st.shear_rigidity \
            else "stalk.shear_rigidity"
    if bound.limited_by == "blade contact spring":
        return "rotor.material_spring"
    return "stalk.bending_stiffness"


_DEFAULT_BOUND = []


def _default_bound() -> float:
    """The stability bound of the default scene's model, s (computed once)."""
    if not _DEFAULT_BOUND:
        from .model import build_model
        from .timestep import stability_bound
        _DEFAULT_BOUND.append(stability_bound(build_model(Scene())).dt_max)
    return _DEFAULT_BOUND[0]


_HINTS = {
    "simulation.duration": "shorten simulation.duration",
    "simulation.dt": "give a longer simulation.dt (or 'auto') or a shorter "
                     "simulation.duration",
    "simulation.step_safety": "raise simulation.step_safety (default 0.7) or shorten "
                              "simulation.duration",
    "stalk.elements": "use fewer stalk.elements (with bending springs the stable step "
                      "shrinks as 1/elements^2) or a shorter simulation.duration",
}


class NearSteps(NamedTuple):
    """The contact step's share of a run (:func:`contact_steps`)."""
    step: float      # the contact step at the blade's own speed, s (dt when none)
    time: float      # the time the rotor can be near the stalk, at most, s
    extra: float     # steps the contact step adds to the plan's, at most


def contact_steps(scene: Scene, model, dt: float, nsteps: int) -> NearSteps:
    """How many steps the contact step (:func:`stalkdem.contact.contact_step`) can add
    to a plan of ``nsteps`` steps of ``dt`` ending at the duration: a blade is near the
    stalk only while the shaft is within the tip radius, the stalk's length and the
    nearness distance of the stalk's base in z (the stalk's elements lie within its
    length of the base), and every step in that time is taken at the contact step (the
    worst case: no share of it is spent away from the stalk). The contact step is the
    one at the blade's own speed (the stalk's speed only shortens it further)."""
    from .contact import contact_step
    cdt, distance = contact_step(model, float(dt), 0.0)
    cdt, distance = float(cdt), float(distance)
    if not (cdt < dt) or nsteps <= 0:
        return NearSteps(float(dt), 0.0, 0.0)
    r = model.rotor
    t1 = float(scene.simulation.duration)
    t0 = max(0.0, t1 - float(nsteps) * dt)
    reach = float(r[L.R_RADIUS]) + float(model.length.sum()) + distance \
        + float(model.radius.max())
    z0 = float(r[L.R_SHAFT_Z]) - float(model.base_point[2])
    a = float(r[L.R_ADVANCE])
    if a == 0.0:
        near_time = t1 - t0 if abs(z0) <= reach else 0.0
    else:
        lo, hi = sorted(((-reach - z0) / a, (reach - z0) / a))
        near_time = max(0.0, min(t1, hi) - max(t0, lo))
    if not cdt > 0.0:
        return NearSteps(cdt, near_time, math.inf if near_time > 0.0 else 0.0)
    return NearSteps(cdt, near_time, near_time / cdt * (1.0 - cdt / dt))


def _refuse_contact_step(scene, model, dt, nsteps, near, work, n, factor):
    """Refuse a run whose contact step makes it too costly, naming
    simulation.contact_resolution and the least value that it could run with."""
    res = float(model.contact[L.C_RESOLVE])
    room = MAX_ELEMENT_STEPS / (n * factor) - float(nsteps)
    least = res * near.extra / max(room, 1.0)
    seconds = (float(nsteps) + near.extra) * (SECONDS_PER_STEP
                                              + SECONDS_PER_ELEMENT_STEP * n * factor)
    _refuse(scene, "simulation.contact_resolution", (
        f"while a blade is near the stalk (up to {near.time:.3g} s of the run) it steps "
        f"{near.step:.3g} s (contact_resolution {res:.3g} x the stalk's radius per step "
        f"at the blade's speed), up to {near.extra:.3g} steps more than the "
        f"{float(nsteps):.3g} of {dt:.3g} s ({work:.3g} element-steps, roughly "
        f"{_hours(seconds)} here); stalkdem starts runs of at most "
        f"{MAX_ELEMENT_STEPS:.3g} element-steps (stalkdem.limits.MAX_ELEMENT_STEPS): "
        f"give simulation.contact_resolution at least {least:.3g} (the default 'auto' is "
        f"{defaults.CONTACT_RESOLUTION}), or 0 for no contact step, or shorten "
        "simulation.duration"))


def element_steps(model, nsteps: int, near: NearSteps) -> float:
    """A run's cost in element-steps: its steps, with the contact step's worst case
    (``near``, :func:`contact_steps`), times the elements (rigid joints weighted by
    RIGID_COST_FACTOR)."""
    factor = RIGID_COST_FACTOR if model.rigid_joints else 1.0
    return (float(nsteps) + near.extra) * model.elements * factor


def scene_cost(scene: Scene) -> float:
    """The element-steps a scene's run would take at most (a crop: its stalks each over
    the whole duration), from its model and step alone (no state built, no kernel
    run): what :func:`check_feasible` compares with MAX_ELEMENT_STEPS, for ordering
    runs by cost."""
    from .model import build_model
    from .timestep import choose_dt
    sim = scene.simulation
    model = build_model(scene)
    dt = float(choose_dt(model, sim.dt, sim.step_safety))
    nsteps = max(0, int(math.ceil(sim.duration / dt - 1e-9)))
    return element_steps(model, nsteps, contact_steps(scene, model, dt, nsteps)) \
        * max(1, scene.crop.stalks)


def check_feasible(scene: Scene, model, dt: float, nsteps: int, records: int,
                   frames: int) -> None:
    """Refuse (SceneError naming the key that lowers the cost) a run of ``nsteps`` steps
    of ``dt`` that would take more than :data:`MAX_ELEMENT_STEPS` element-steps, or
    whose ``records`` records and ``frames`` frames would need more than
    :data:`MEMORY_FRACTION` of the machine's memory (the element-steps count the
    contact step's worst case, :func:`contact_steps`; a run made too costly by it names
    simulation.contact_resolution); also a step that is not a positive
    finite number or a model whose element masses or inertias are not (both prevented
    by the scene's ranges; checked here so that nothing below divides by zero)."""
    sim = scene.simulation
    step_key = "simulation.dt" if sim.dt != "auto" else "simulation.step_safety"
    if not math.isfinite(dt) or dt <= 0.0:
        _refuse(scene, step_key, f"the time step comes out as {dt!r} s, not a positive "
                "finite number")
    for name in ("mass", "inertia", "length"):
        a = getattr(model, name)
        if a.size and not (a.min() > 0.0 and math.isfinite(a.max())):
            _refuse(scene, "stalk.length", f"the elements' {name} comes out as "
                    f"{a.min():.3g}..{a.max():.3g}: not positive finite numbers")
    n = model.elements
    factor = RIGID_COST_FACTOR if model.rigid_joints else 1.0
    near = contact_steps(scene, model, dt, nsteps)
    work = element_steps(model, nsteps, near)
    if work > MAX_ELEMENT_STEPS and near.extra > float(nsteps) \
            and float(nsteps) * n * factor <= MAX_ELEMENT_STEPS:
        _refuse_contact_step(scene, model, dt, nsteps, near, work, n, factor)
    if work > MAX_ELEMENT_STEPS:
        key = _costly_key(scene, model, work)
        seconds = (float(nsteps) + near.extra) * (SECONDS_PER_STEP
                                                  + SECONDS_PER_ELEMENT_STEP * n * factor)
        steps = f"{float(nsteps):.3g} steps of {dt:.3g} s"
        if near.extra >= 1.0:
            steps += (f" and up to {near.extra:.3g} more for the contact step of "
                      f"{near.step:.3g} s near the stalk")
        hint = _HINTS.get(key, f"lower {key} or shorten simulation.duration")
        if sim.dt == "auto" and key not in ("simulation.dt", "simulation.step_safety"):
            from .timestep import stability_bound
            hint += f" (the step is set by the {stability_bound(model).limited_by})"
        _refuse(scene, key, (
            f"the run would take {steps} for {n} "
            f"elements ({work:.3g} element-steps, roughly {_hours(seconds)} here); "
            f"stalkdem starts runs of at most {MAX_ELEMENT_STEPS:.3g} element-steps "
            f"(stalkdem.limits.MAX_ELEMENT_STEPS): {hint}"))
    rec_b = float(records) * record_bytes(model)
    frame_b = float(frames) * frame_bytes(model)
    need = MEMORY_COPIES * (rec_b + frame_b)
    have = MEMORY_FRACTION * machine_memory()
    if need > have:
        key = "simulation.record_interval" if rec_b >= frame_b else \
            "simulation.frame_interval"
        _refuse(scene, key, (
            f"the run would keep {float(records):.3g} records ({_gib(rec_b)}) and "
            f"{float(frames):.3g} frames ({_gib(frame_b)}), about {_gib(need)} of memory, "
            f"more than {_gib(have)} ({MEMORY_FRACTION:.0%} of this machine's, "
            f"stalkdem.limits.MEMORY_FRACTION): raise {key} (fewer "
            f"{'records' if key.endswith('record_interval') else 'frames'}) or shorten "
            "simulation.duration"))


#: What one stalk of a crop keeps in memory while the crop runs (its result with coarse
#: records and few states: about 0.2 MB measured at the default power_interval), bytes.
CROP_STALK_BYTES = 256 * 1024


def check_crop_feasible(scene: Scene, model, dt: float, window: float) -> None:
    """Refuse (SceneError naming crop.stalks) a crop whose stalks would take more than
    :data:`MAX_ELEMENT_STEPS` element-steps together, each over at least ``window``
    seconds of steps of ``dt`` (its shortest window: the rotor passing it), or keep more
    than :data:`MEMORY_FRACTION` of the machine's memory."""
    stalks = scene.crop.stalks
    n = model.elements
    factor = RIGID_COST_FACTOR if model.rigid_joints else 1.0
    steps = max(1.0, window / dt)
    work = stalks * steps * n * factor
    if work > MAX_ELEMENT_STEPS:
        seconds = stalks * steps * (SECONDS_PER_STEP + SECONDS_PER_ELEMENT_STEP * n
                                    * factor)
        _refuse(scene, "crop.stalks", (
            f"{stalks} stalks of at least {steps:.3g} steps each ({work:.3g} "
            f"element-steps, roughly {_hours(seconds)} here on one core) is more than the "
            f"{MAX_ELEMENT_STEPS:.3g} element-steps stalkdem starts "
            "(stalkdem.limits.MAX_ELEMENT_STEPS): fewer stalks, or fewer stalk.elements"))
    need = float(stalks) * CROP_STALK_BYTES
    have = MEMORY_FRACTION * machine_memory()
    if need > have:
        _refuse(scene, "crop.stalks", (
            f"{stalks} stalks would keep about {_gib(need)} of results, more than "
            f"{_gib(have)} ({MEMORY_FRACTION:.0%} of this machine's memory): fewer "
            "stalks per run (a design study runs several)"))
