"""A crop: many independent stalks across a strip, struck by a rotor of knife rows.

This module owns what the ``[crop]`` scene section means (its keys are declared in
:class:`stalkdem.scene.Crop`), the draws of a crop, the runs of its stalks, and the
crop's answers (:class:`CropResult`) with their files.

**Independent stalks.** Stalks do not touch each other (the source's assumption for its
one stalk), so a crop is many single-stalk runs of :func:`stalkdem.simulate`. Each stalk
is simulated in its OWN frame: its clamp at the origin, its local time 0 at the start of
its window; its :class:`~stalkdem.result.Result` carries ``origin`` (the clamp's world
position) and ``time_origin`` (the crop time of local t = 0). World frame: the strip
spans x in [-width/2, width/2] and z in [0, length]; crop time 0 is the rotor's shaft at
``rotor.shaft_z0``, advancing in +z at ``rotor.advance_speed``.

**The rotor across the width.** ``knife_rows`` rows along the shaft, ``knife_row_spacing``
apart and centred on ``rotor.shaft_x``; each is the [rotor] section's row of ``blades``
knives, row k turned by k * ``knife_row_phase`` from row 0. Row k strikes the stalks in
its band, x in [x_k - spacing/2, x_k + spacing/2) (the knife is taken as wide as its
band: where in the band a stalk stands does not change how it is struck). In a stalk's
frame its row's plane is x = 0, and the shaft starts ``START_CLEARANCE`` before the
blade circle reaches the standing stalk (shaft z = -(radius + clearance)), with the
row's blade phase at that crop time.

**Windows.** A stalk is simulated from then until no piece of it can be reached by the
rotor again: the stub (the piece held by the clamp, within its length of the clamp) once
the shaft axis can no longer come within radius + stub length of the clamp, and every
free segment once its free flight (a parabola under gravity: no other force acts on a
segment's centre of mass between blade contacts) keeps its centre of mass more than
radius + its length from the advancing shaft axis for all later times (exact for the
quartic distance). The check is made first at the earliest time the stalk could be
chopped out of reach, then after every blade pass while the stub is in reach, or when
the last segment in reach will have flown out of it (:func:`stalkdem.simulate` resumed
from its state); a window that reaches ``rotor passes the stalk + MAX_FLIGHT_TIME`` is
ended there and counted in ``stalks_in_reach_at_end``.

**Scatter.** Per stalk: length, outer radius and mass per length, lognormal about the
[stalk] values with the crop's CoVs. Per joint: the bending spring and damper factors
(``bending_scale``, ``damping_scale`` of :func:`stalkdem.build_model`), lognormal with
mean 1 and the source's CoVs 41 % / 21 %: sigma^2 = ln(1 + c^2), mu = -sigma^2/2, so
that the mean is exactly 1 and the CoV exactly c. The log of a joint factor is
sqrt(rho) Z_stalk + sqrt(1 - rho) Z_joint (rho = ``joint_correlation``); stalks are
independent. Every draw comes from ``seed`` through its own stream (positions, stalk
properties, stiffness, damping), so changing one CoV or the layout leaves the other
draws as they were.

**What a crop stalk keeps.** Its Result in its frame with the records (time series)
every ``power_interval`` (about 0.2 MB per stalk at the default 0.2 ms) and full states
only at its start and at each reach check (the end state is the last).

**Parallel.** Stalks run in chunks on a pool of worker processes (forked after the
kernel is loaded, so no worker compiles); each stalk's run depends only on the scene and
its draws, so the results are identical whatever the number of workers.
"""
from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import datetime as _dt
import json
import math
import multiprocessing
import os
from pathlib import Path
from typing import Any

import numpy as np

from . import layout as L
from .atomic import replace_file
from .scene import Crop, Scene, SceneError, to_dict
from .limits import check_crop_feasible
from .units import deg_to_rad, rad_to_deg, rpm_to_rad_per_s

#: The shaft of each stalk's window starts this far (m) beyond the blade circle's reach
#: of the standing stalk (shaft z = -(radius + START_CLEARANCE)): no contact before.
START_CLEARANCE = 1e-3  # m
#: Longest flight (s) after the rotor has passed a stalk (its shaft a radius plus the
#: stalk length beyond the clamp) before its window is ended as still in reach.
MAX_FLIGHT_TIME = 1.0  # s
#: The blade phase at a stalk's window start is rounded to this many decimals of a
#: degree (1e-9 deg: the blade tip moves 3.5e-12 m, the time 4e-14 s), so that stalks
#: at the same position relative to their knife row get exactly the same local scene
#: (the round-off of their crop times would otherwise differ in the last digits).
PHASE_DECIMALS = 9
#: Stalks per task handed to a worker process: at most this many, and at least eight
#: tasks per worker, so that the last tasks balance the load.
CHUNK_STALKS = 16
TASKS_PER_WORKER = 8
#: Seconds before the progress bar over stalks appears.
PROGRESS_DELAY = 2.0
#: Format of a crop's result.h5 (see :func:`write_h5`).
H5_FORMAT = "stalkdem-crop"
H5_FORMAT_VERSION = 1
#: Quantiles reported in the summary.
CHOP_QUANTILES = (0.1, 0.5, 0.9)
STUBBLE_QUANTILES = (0.1, 0.9)
#: Plot layout and resolution (as stalkdem.plotting).
FIGURE_DPI = 120
HIST_BINS = 40


# ---------------------------------------------------------------- the scene's meaning
@dataclasses.dataclass(frozen=True)
class Strip:
    """The crop's geometry with every 'auto' resolved."""
    stalks: int
    width: float          # m (x)
    length: float         # m (z)
    density: float        # 1/m^2
    knife_rows: int
    row_spacing: float    # m
    row_phase: float      # deg


def strip(scene: Scene) -> Strip:
    """The crop's strip and knife rows, the 'auto' keys resolved."""
    c = scene.crop
    if c.length == "auto":
        density = float(c.density)
        length = c.stalks / (density * c.width)
    else:
        length = float(c.length)
        density = c.stalks / (c.width * length) if c.density == "auto" else float(c.density)
    spacing = c.width / c.knife_rows if c.knife_row_spacing == "auto" \
        else float(c.knife_row_spacing)
    phase = 360.0 / (scene.rotor.blades * c.knife_rows) if c.knife_row_phase == "auto" \
        else float(c.knife_row_phase)
    return Strip(stalks=c.stalks, width=float(c.width), length=length, density=density,
                 knife_rows=c.knife_rows, row_spacing=spacing, row_phase=phase)


def validate_crop(scene: Scene) -> None:
    """The cross-key rules of a crop (crop.stalks > 1); SceneError naming the key."""
    c, r = scene.crop, scene.rotor
    if (c.length == "auto") == (c.density == "auto"):
        raise SceneError("crop.length", c.length,
                         "a number in m with crop.density = 'auto', or 'auto' with a "
                         f"number for crop.density (now {c.density!r}): give one of them")
    if not r.enabled or r.rpm <= 0.0:
        raise SceneError("rotor.rpm" if r.enabled else "rotor.enabled",
                         r.rpm if r.enabled else r.enabled,
                         "a turning rotor (rotor.enabled = true, rpm > 0) for a crop")
    if r.advance_speed <= 0.0:
        raise SceneError("rotor.advance_speed", r.advance_speed,
                         "a speed > 0 m/s for a crop: the rotor travels through the strip")
    if scene.simulation.global_damping != 0.0:
        raise SceneError("simulation.global_damping", scene.simulation.global_damping,
                         "0 for a crop: a crop stalk's window ends by the free flight of "
                         "its segments, which global damping would change")
    s = strip(scene)
    half_rotor = 0.5 * s.knife_rows * s.row_spacing
    if abs(r.shaft_x) + 0.5 * s.width > half_rotor * (1.0 + 1e-12):
        raise SceneError("crop.knife_row_spacing", c.knife_row_spacing,
                         f"knife rows that cover the strip: {s.knife_rows} rows of "
                         f"{s.row_spacing:g} m centred on rotor.shaft_x = {r.shaft_x:g} m "
                         f"must span x in [-{s.width / 2:g}, {s.width / 2:g}] m")


def theoretical_length_of_cut(scene: Scene) -> float:
    """Advance of the shaft per knife pass of one row, v / (rpm/60 * blades), m."""
    r = scene.rotor
    return r.advance_speed / (r.rpm / 60.0 * r.blades)


def pass_period(scene: Scene) -> float:
    """Time between two blade passes of one knife row, s."""
    return 60.0 / (scene.rotor.rpm * scene.rotor.blades)


# ---------------------------------------------------------------- draws
@dataclasses.dataclass
class CropDraw:
    """Every drawn (and placed) value of a crop, per stalk (world frame)."""
    seed: int
    x: np.ndarray                 # (S,) clamp x, m
    z: np.ndarray                 # (S,) clamp z, m
    row: np.ndarray               # (S,) knife row that strikes the stalk
    length: np.ndarray            # (S,) m
    outer_radius: np.ndarray      # (S,) m
    mass_per_length: np.ndarray   # (S,) kg/m
    bending_scale: np.ndarray     # (S, E) factor on each joint's bending spring
    damping_scale: np.ndarray     # (S, E) factor on each joint's bending damper
    time_origin: np.ndarray       # (S,) crop time of the stalk's local t = 0, s
    phase0: np.ndarray            # (S,) the row's blade-0 angle at that time, deg
    shaft_z0: float               # the shaft's z at local t = 0 in each stalk's frame, m

    @property
    def origin(self) -> np.ndarray:
        """(S, 3) world position of each stalk's clamp (its frame's origin), m."""
        return np.stack([self.x, np.zeros_like(self.x), self.z], axis=1)

    @property
    def stalks(self) -> int:
        return self.x.shape[0]


def lognormal_factor(z: np.ndarray, cov: float) -> np.ndarray:
    """exp(mu + sigma z) with sigma^2 = ln(1 + cov^2), mu = -sigma^2/2: mean 1 and
    coefficient of variation ``cov`` for standard normal z (exactly 1 for cov = 0)."""
    s2 = math.log1p(cov * cov)
    return np.exp(-0.5 * s2 + math.sqrt(s2) * z)


def _positions(scene: Scene, s: Strip, rng) -> tuple[np.ndarray, np.ndarray]:
    n = s.stalks
    if scene.crop.layout == "random":
        u = rng.random((n, 2))
        return (u[:, 0] - 0.5) * s.width, u[:, 1] * s.length
    # drill rows along z, as square a grid as the strip allows
    nx = int(min(n, max(1, round(math.sqrt(n * s.width / s.length)))))
    i = np.arange(n)
    r, j = i % nx, i // nx
    per_row = n // nx + (r < n % nx)
    return (r + 0.5) * s.width / nx - 0.5 * s.width, (j + 0.5) * s.length / per_row


def draw(scene: Scene) -> CropDraw:
    """Place and draw every stalk of a validated crop scene (reproducible from its
    seed)."""
    scene.validated()
    c, st, ro = scene.crop, scene.stalk, scene.rotor
    s = strip(scene)
    n, e = s.stalks, st.elements
    pos, props, stiff, damp = (np.random.default_rng(q) for q in
                               np.random.SeedSequence(c.seed).spawn(4))
    x, z = _positions(scene, s, pos)
    zp = props.standard_normal((3, n))
    length = st.length * lognormal_factor(zp[0], c.length_cov)
    radius = st.outer_radius * lognormal_factor(zp[1], c.outer_radius_cov)
    mpl = st.mass_per_length * lognormal_factor(zp[2], c.mass_per_length_cov)
    a, b = math.sqrt(c.joint_correlation), math.sqrt(1.0 - c.joint_correlation)

    def joints(rng, cov):
        zs, zj = rng.standard_normal(n), rng.standard_normal((n, e))
        return lognormal_factor(a * zs[:, None] + b * zj, cov)

    bending, damping = joints(stiff, c.bending_stiffness_cov), \
        joints(damp, c.bending_damping_cov)
    left = ro.shaft_x - 0.5 * s.knife_rows * s.row_spacing
    row = np.clip(np.floor((x - left) / s.row_spacing), 0, s.knife_rows - 1).astype(np.int64)
    shaft_z0 = -(ro.radius + START_CLEARANCE)
    time_origin = (z + shaft_z0 - ro.shaft_z0) / ro.advance_speed
    sign = -1.0 if ro.rotation == "bottom_forward" else 1.0
    omega = sign * rpm_to_rad_per_s(ro.rpm)
    phase = np.mod(ro.phase0 + row * s.row_phase + rad_to_deg(omega * time_origin), 360.0)
    phase = np.mod(np.round(phase, PHASE_DECIMALS), 360.0)
    return CropDraw(seed=c.seed, x=x, z=z, row=row, length=length, outer_radius=radius,
                    mass_per_length=mpl, bending_scale=bending, damping_scale=damping,
                    time_origin=time_origin, phase0=phase, shaft_z0=shaft_z0)


def stalk_scene(scene: Scene, d: CropDraw, i: int) -> Scene:
    """The single-stalk scene of stalk i in its own frame: its drawn properties, its
    knife row's plane at x = 0 and the shaft and blade phase at its window's start; the
    records every power_interval, full states only at the start and the reach checks.
    ``simulation.duration`` is set by the window (:func:`run_stalk`)."""
    rep = dataclasses.replace
    return Scene(
        stalk=rep(scene.stalk, length=float(d.length[i]),
                  outer_radius=float(d.outer_radius[i]),
                  mass_per_length=float(d.mass_per_length[i])),
        rotor=rep(scene.rotor, shaft_x=0.0, shaft_z0=float(d.shaft_z0),
                  phase0=float(d.phase0[i])),
        contact=rep(scene.contact), cut=rep(scene.cut),
        simulation=rep(scene.simulation, record_interval=scene.crop.power_interval,
                       frame_interval=_NO_FRAMES),
        crop=Crop(), point_loads=list(scene.point_loads),
        initial_displacement=scene.initial_displacement,
        initial_velocity=scene.initial_velocity,
        broken_joints=list(scene.broken_joints))


#: frame interval of a crop stalk: none between its start and its reach checks
_NO_FRAMES = 1e4


def stalk_model(scene: Scene, d: CropDraw, i: int, local: Scene | None = None):
    """The model of stalk i: its scene's, with its drawn joint factors."""
    from .model import build_model
    return build_model(local or stalk_scene(scene, d, i),
                       bending_scale=d.bending_scale[i], damping_scale=d.damping_scale[i])


# ---------------------------------------------------------------- one stalk's window
def _step(model, sim) -> float:
    """The run's step, as stalkdem.simulate chooses it (step_safety times the stability
    bound for 'auto')."""
    from .timestep import stability_bound
    if sim.dt == "auto":
        return float(sim.step_safety * stability_bound(model).dt_max)
    return float(sim.dt)


def _first_check(scene: Scene, length: float, radius: float, max_element: float) -> float:
    """Earliest local time at which the stalk could be out of reach: the standing
    stalk's crossing with the blade circle has come down to where the stub left by a cut
    (a joint below it) can lie below the circle's lowest point; or the shaft above the
    clamp if the circle reaches the soil."""
    ro = scene.rotor
    h, R = ro.shaft_height, ro.radius
    z0 = -(R + START_CLEARANCE)
    low = h - R - radius
    if low > 0.0:
        y = min(length, low + max_element)
        z = -math.sqrt(max(0.0, R * R - (h - y) ** 2)) if abs(h - y) <= R else z0
    else:
        z = 0.0
    return max(z - z0, 0.0) / ro.advance_speed


def _flight_clear(d0y, d0z, uy, uz, gy, reach) -> bool:
    """Whether |d(t)| > reach for every t >= 0, d(t) = d0 + u t + g t^2 / 2 (in the y-z
    plane, relative to the shaft axis): the minimum of the quartic |d|^2 over t = 0 and
    its critical points."""
    a2 = 0.25 * gy * gy
    a3 = gy * uy
    a4 = uy * uy + uz * uz + gy * d0y
    a5 = 2.0 * (uy * d0y + uz * d0z)
    a6 = d0y * d0y + d0z * d0z
    ts = [0.0]
    deriv = np.array([4.0 * a2, 3.0 * a3, 2.0 * a4, a5])
    if np.any(deriv != 0.0):
        roots = np.roots(deriv)
        # every real critical point, and the real parts of the complex ones too (extra
        # points can only raise the minimum found above the true one, never miss it)
        ts += [t.real for t in roots if t.real > 0.0]
    f = min(a2 * t ** 4 + a3 * t ** 3 + a4 * t ** 2 + a5 * t + a6 for t in ts)
    return f > reach * reach


def reach_wait(scene: Scene, model, state) -> float:
    """0 if the rotor can no longer reach any piece of the stalk (local frame; see the
    module's docstring); else how long to wait before looking again: until the last
    free segment in reach has flown out of it (if no blade touches it meanwhile), or
    inf while the stub is in reach (the next blade pass may cut it lower). Only the
    pieces' masses, lengths, centres of mass and velocities are needed."""
    from .segments import piece_ranges
    ro = scene.rotor
    R, h, v = ro.radius, ro.shaft_height, ro.advance_speed
    zs = ro.shaft_z0 + v * state.time
    r_max = float(model.radius.max())
    g = float(model.gravity[1])
    ranges = piece_ranges(state.intact)
    starts = [a for a, _, _ in ranges]
    m = model.mass
    M = np.add.reduceat(m, starts)
    com = np.add.reduceat(m[:, None] * state.c, starts, axis=0) / M[:, None]
    vel = np.add.reduceat(m[:, None] * state.v, starts, axis=0) / M[:, None]
    length = np.add.reduceat(model.length, starts)
    wait = 0.0
    for k, (_, _, attached) in enumerate(ranges):
        reach = R + length[k] + r_max
        if attached:   # within its length of the clamp (the origin)
            if math.hypot(h, max(zs, 0.0)) <= reach:
                return math.inf
            continue
        flight = (com[k, 1] - h, com[k, 2] - zs, vel[k, 1], vel[k, 2] - v, g, reach)
        if not _flight_clear(*flight):
            wait = max(wait, _flight_exit(*flight))
    return wait


def in_reach(scene: Scene, model, state) -> bool:
    """Whether the rotor can still reach any piece of the stalk (see
    :func:`reach_wait`)."""
    return reach_wait(scene, model, state) > 0.0


def _flight_exit(d0y, d0z, uy, uz, gy, reach) -> float:
    """The last time t >= 0 at which |d(t)| <= reach on the flight of _flight_clear (a
    scheduling estimate: inf if it never leaves)."""
    if gy == 0.0 and uy == 0.0 and uz == 0.0:
        return math.inf
    c = [0.25 * gy * gy, gy * uy, uy * uy + uz * uz + gy * d0y,
         2.0 * (uy * d0y + uz * d0z), d0y * d0y + d0z * d0z - reach * reach]
    roots = np.roots(c)
    real = [t.real for t in roots if abs(t.imag) <= 1e-9 * (1.0 + abs(t))]
    return max([0.0] + real)


def _joined(a, b):
    """Result b resumed from a's end state, as one Result (b's first record and frame
    are a's last)."""
    from .structs import Frames
    cat = lambda x, y: np.concatenate([x, y[1:]])   # noqa: E731
    frames = Frames(*(cat(x, y) for x, y in zip(a.frames, b.frames)))
    return dataclasses.replace(b, time=cat(a.time, b.time),
                               contact=cat(a.contact, b.contact), acc=cat(a.acc, b.acc),
                               tip=cat(a.tip, b.tip), frames=frames,
                               wall_time=a.wall_time + b.wall_time,
                               compile_time=a.compile_time)


@dataclasses.dataclass
class StalkOutcome:
    """What the crop's answers need of one stalk (computed where it ran)."""
    drive_work: float          # J
    mass: float                # kg
    cuts: np.ndarray           # (k, CUT_SIZE) cut log, local times
    stub_length: float         # m (0 if the clamp joint was cut)
    segments: np.ndarray       # (s, SEG_SIZE) see SEGMENT_COLUMNS (local frame)
    work_time: np.ndarray      # (n,) record times, local s
    work: np.ndarray           # (n,) drive work up to then, J
    window: float              # simulated time, s
    steps: int
    dt: float
    complete: bool
    message: str
    in_reach_at_end: bool


#: columns of a stalk's segment table (local frame; the crop's table is world frame)
SEGMENT_COLUMNS = ("first_element", "elements", "release_time_s", "length_m", "mass_kg",
                   "com_x_m", "com_y_m", "com_z_m", "velocity_x_m_s", "velocity_y_m_s",
                   "velocity_z_m_s", "spin_x_rad_s", "spin_y_rad_s", "spin_z_rad_s")


def _outcome(result, reach: bool) -> StalkOutcome:
    from .segments import find_pieces
    model, final = result.model, result.final
    cut_time = {int(j): float(t) for t, j in result.cuts[:, [L.CUT_TIME, L.CUT_JOINT]]}
    stub, rows = 0.0, []
    for p in find_pieces(model, final):
        if p.attached:
            stub = p.length
            continue
        above = cut_time.get(p.last + 1, 0.0) if p.last + 1 < model.elements else 0.0
        release = max(cut_time.get(p.first, 0.0), above)
        rows.append([p.first, p.last - p.first + 1, release, p.length, p.mass, *p.com,
                     *p.velocity, *p.angular_velocity])
    return StalkOutcome(
        drive_work=float(final.acc[L.A_W_DRIVE]), mass=float(model.mass.sum()),
        cuts=result.cuts, stub_length=stub,
        segments=np.array(rows, float).reshape(-1, len(SEGMENT_COLUMNS)),
        work_time=result.time, work=result.acc[:, L.A_W_DRIVE].copy(),
        window=float(final.time), steps=result.steps, dt=float(result.dt),
        complete=result.complete, message=result.message, in_reach_at_end=reach)


def run_stalk(scene: Scene, d: CropDraw, i: int):
    """Simulate stalk i of the crop over its window; (Result in its frame with origin and
    time_origin set, StalkOutcome)."""
    from .run import InstabilityError, record_every, simulate
    local = stalk_scene(scene, d, i)
    model = stalk_model(scene, d, i, local)
    sim = local.simulation
    dt = _step(model, sim)
    every = record_every(sim.record_interval, dt)

    def span(seconds):    # whole record intervals of the base step, at least one
        return every * dt * max(1, math.ceil(seconds / (dt * every)))

    ro = local.rotor
    cap = (2.0 * ro.radius + START_CLEARANCE + float(d.length[i])
           + float(d.outer_radius[i])) / ro.advance_speed + MAX_FLIGHT_TIME
    first = _first_check(local, float(d.length[i]), float(d.outer_radius[i]),
                         float(model.length.max()))
    sim.duration = span(max(first, pass_period(local)))
    result, reach = None, True
    while True:
        try:
            # each window ends on the first whole step past its end, so that a window
            # resumed after a reach check goes on as one uninterrupted run would
            part = simulate(local, progress=False, model=model,
                            state=None if result is None else result.final,
                            land_on_end=False)
        except InstabilityError as exc:
            part = exc.result
        result = part if result is None else _joined(result, part)
        if not result.complete:
            break
        wait = reach_wait(local, model, result.final)
        reach = wait > 0.0
        if not reach or result.final.time >= cap:
            break
        # look again at the next blade pass, or when the last segment in reach is out
        wait = min(wait, pass_period(local))
        sim.duration = result.final.time + span(wait)
    result.origin = np.array([d.x[i], 0.0, d.z[i]])
    result.time_origin = float(d.time_origin[i])
    return result, _outcome(result, reach)


# ---------------------------------------------------------------- the crop's run
_WORK: dict = {}


def _init_worker(scene, d):
    _WORK["scene"], _WORK["draw"] = scene, d


def _run_task(indices):
    return [run_stalk(_WORK["scene"], _WORK["draw"], i) for i in indices]


def _warm_up():
    """Load the compiled kernel in this process (before forking the workers)."""
    from .run import simulate
    s = Scene()
    s.simulation.duration = 1e-6
    simulate(s, progress=False)


def run_crop(scene: Scene, progress: bool | None = None, workers: int | None = None):
    """Run every stalk of a crop scene (crop.stalks > 1, or 1 for a one-stalk crop) and
    return its :class:`CropResult`. ``workers``: processes (default: the machine's
    cores); ``progress``: None shows a bar over stalks for runs longer than a few
    seconds, False never."""
    import time as _time

    from tqdm import tqdm
    from . import __version__
    tw = _time.perf_counter()
    scene.validated()
    d = draw(scene)
    n = d.stalks
    local = stalk_scene(scene, d, 0)
    model = stalk_model(scene, d, 0, local)
    ro = local.rotor
    check_crop_feasible(scene, model, _step(model, local.simulation),
                        (2.0 * ro.radius + START_CLEARANCE)
                        / max(abs(ro.advance_speed), 1e-300))
    workers = max(1, min(int(workers or os.cpu_count() or 1), n))
    chunk = max(1, min(CHUNK_STALKS, math.ceil(n / (workers * TASKS_PER_WORKER))))
    tasks = [list(range(k, min(k + chunk, n))) for k in range(0, n, chunk)]
    bar = tqdm(total=n, unit="stalk", delay=PROGRESS_DELAY, leave=False,
               disable=progress is False)
    done = []
    try:
        if workers == 1:
            _init_worker(scene, d)
            for t in tasks:
                done += _run_task(t)
                bar.update(len(t))
        else:
            _warm_up()
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("fork" if "fork" in methods else None)
            with concurrent.futures.ProcessPoolExecutor(
                    workers, mp_context=ctx, initializer=_init_worker,
                    initargs=(scene, d)) as pool:
                for out in pool.map(_run_task, tasks):
                    done += out
                    bar.update(len(out))
    finally:
        bar.close()
    results = [r for r, _ in done]
    outcomes = [o for _, o in done]
    return CropResult(scene=scene, draw=d, results=results, outcomes=outcomes,
                      workers=workers, wall_time=_time.perf_counter() - tw,
                      version=__version__)


# ---------------------------------------------------------------- the answers
def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    """The smallest value below or at which a fraction q of the total weight lies."""
    if values.size == 0:
        return float("nan")
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    k = int(np.searchsorted(cum, q * cum[-1], side="left"))
    return float(values[order][min(k, values.size - 1)])


@dataclasses.dataclass
class CropResult:
    """A crop run: per-stalk Results (each in its own frame, with origin and
    time_origin), the drawn values and the crop's answers."""
    scene: Scene
    draw: CropDraw
    results: list
    outcomes: list
    workers: int
    wall_time: float
    version: str = ""

    # ------------------------------------------------------------ tables
    @property
    def stalk_mass(self) -> np.ndarray:
        return np.array([o.mass for o in self.outcomes])

    @property
    def drive_work(self) -> np.ndarray:
        """(S,) the drive's work on each stalk, J."""
        return np.array([o.drive_work for o in self.outcomes])

    @property
    def cuts_per_stalk(self) -> np.ndarray:
        return np.array([o.cuts.shape[0] for o in self.outcomes], dtype=np.int64)

    @property
    def stub_length(self) -> np.ndarray:
        return np.array([o.stub_length for o in self.outcomes])

    def segment_table(self) -> tuple[list[str], np.ndarray]:
        """(columns, rows): every segment of every stalk in the world frame: stalk,
        segment, its elements, release time (crop time of the cut that freed it),
        state time (crop time of the state given: the stalk's window end), length, mass,
        centre of mass, velocity, spin."""
        cols = ["stalk", "segment", "first_element", "elements", "release_time_s",
                "state_time_s", *SEGMENT_COLUMNS[3:]]
        rows = []
        for i, o in enumerate(self.outcomes):
            seg = o.segments.copy()
            if not seg.shape[0]:
                continue
            t0, org = self.draw.time_origin[i], self.draw.origin[i]
            seg[:, 2] += t0
            seg[:, 5:8] += org
            k = seg.shape[0]
            rows.append(np.column_stack([np.full(k, i), np.arange(k), seg[:, :3],
                                         np.full(k, t0 + o.window), seg[:, 3:]]))
        return cols, (np.concatenate(rows) if rows else np.zeros((0, len(cols))))

    def power(self) -> tuple[np.ndarray, np.ndarray]:
        """(bin start times, rotor power W): the sum of the stalks' drive powers at
        their crop times, averaged over bins of crop.power_interval (each stalk's drive
        work, recorded at its records, linear between them: the bins' energies add up
        to the stalks' drive works)."""
        dt = self.scene.crop.power_interval
        t0 = self.draw.time_origin
        ends = t0 + np.array([o.window for o in self.outcomes])
        k0 = math.floor(t0.min() / dt)
        nb = max(1, math.ceil(ends.max() / dt) - k0)
        edges = (k0 + np.arange(nb + 1)) * dt
        p = np.zeros(nb)
        for o, ti, te in zip(self.outcomes, t0, ends):
            a = max(0, int(math.floor(ti / dt)) - k0 - 1)
            b = min(nb, int(math.ceil(te / dt)) - k0 + 1)
            w = np.interp(edges[a:b + 1] - ti, o.work_time, o.work)
            p[a:b] += np.diff(w)
        return edges[:-1], p / dt

    # ------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        sc, s = self.scene, strip(self.scene)
        v = sc.rotor.advance_speed
        mass, work = self.stalk_mass, self.drive_work
        crop_mass, total_work = float(mass.sum()), float(work.sum())
        throughput = crop_mass / (s.length / v)       # crop mass brought per second
        specific = total_work / crop_mass
        t, p = self.power()
        cuts = self.cuts_per_stalk
        _, seg = self.segment_table()
        seg_len, seg_mass = seg[:, 6], seg[:, 7]
        stub = self.stub_length
        chop = {"mean": float((seg_len * seg_mass).sum() / seg_mass.sum())
                if seg.shape[0] else float("nan")}
        chop.update({f"p{round(q * 100)}": weighted_quantile(seg_len, seg_mass, q)
                     for q in CHOP_QUANTILES})
        stubble = {"mean": float(stub.mean())}
        stubble.update({f"p{round(q * 100)}": float(np.percentile(stub, q * 100))
                        for q in STUBBLE_QUANTILES})
        incomplete = [i for i, o in enumerate(self.outcomes) if not o.complete]
        in_reach = int(sum(o.in_reach_at_end for o in self.outcomes))
        return {
            "complete": not incomplete,
            "message": "" if not incomplete else
            f"{len(incomplete)} stalks went unstable (first: stalk {incomplete[0]}: "
            f"{self.outcomes[incomplete[0]].message})",
            "stalks": s.stalks,
            "layout": sc.crop.layout,
            "width_m": s.width,
            "length_m": s.length,
            "density_1_m2": s.density,
            "knife_rows": s.knife_rows,
            "knife_row_spacing_m": s.row_spacing,
            "knife_row_phase_deg": s.row_phase,
            "crop_mass_kg": crop_mass,
            "throughput_kg_s": throughput,
            "throughput_t_h": 3.6 * throughput,
            "drive_work_J": total_work,
            "rotor_energy_J": float(p.sum() * sc.crop.power_interval),
            "specific_energy_J_kg": specific,
            "specific_energy_kWh_t": specific / 3600.0,
            "mean_power_W": specific * throughput,
            "peak_power_W": float(p.max()),
            "power_interval_s": sc.crop.power_interval,
            "drive_work_per_stalk_J": {"mean": float(work.mean()),
                                       "min": float(work.min()),
                                       "max": float(work.max())},
            "cuts_per_stalk": {"mean": float(cuts.mean()), "min": int(cuts.min()),
                               "max": int(cuts.max())},
            "segments": int(seg.shape[0]),
            "chop_length_m": chop,
            "theoretical_length_of_cut_m": theoretical_length_of_cut(sc),
            "stubble_height_m": stubble,
            "uncut_stalks": int((cuts == 0).sum()),
            "stalks_in_reach_at_end": in_reach,
            "simulated_time_s": float(sum(o.window for o in self.outcomes)),
            "crop_time_s": [float(t[0]), float(t[-1] + sc.crop.power_interval)],
            "steps": int(sum(o.steps for o in self.outcomes)),
            "wall_time_s": self.wall_time,
            "workers": self.workers,
            "seed": sc.crop.seed,
            "version": self.version,
            "scene": to_dict(sc),
        }

    def __str__(self) -> str:
        s = self.summary()
        c = s["chop_length_m"]
        return "\n".join([
            f"stalkdem crop: {s['stalks']} stalks, {s['simulated_time_s']:.3g} s "
            f"simulated in {s['steps']} steps, {s['wall_time_s']:.1f} s wall on "
            f"{s['workers']} workers" + ("" if s["complete"] else
                                         f"  INCOMPLETE: {s['message']}"),
            f"  throughput {s['throughput_kg_s']:.4g} kg/s ({s['throughput_t_h']:.4g} t/h),"
            f" specific energy {s['specific_energy_J_kg']:.4g} J/kg "
            f"({s['specific_energy_kWh_t']:.3g} kWh/t)",
            f"  rotor power mean {s['mean_power_W']:.4g} W, peak {s['peak_power_W']:.4g} W"
            f" (over {s['power_interval_s'] * 1e3:.2g} ms)",
            f"  cuts per stalk {s['cuts_per_stalk']['mean']:.2f} "
            f"({s['cuts_per_stalk']['min']}-{s['cuts_per_stalk']['max']}), chop length "
            f"{c['mean'] * 1e3:.1f} mm mass-weighted (p10 {c['p10'] * 1e3:.1f}, p50 "
            f"{c['p50'] * 1e3:.1f}, p90 {c['p90'] * 1e3:.1f}; theoretical "
            f"{s['theoretical_length_of_cut_m'] * 1e3:.1f}), stubble "
            f"{s['stubble_height_m']['mean'] * 1e3:.1f} mm"])


# ---------------------------------------------------------------- files
def write_segments_csv(cr: CropResult, path) -> Path:
    cols, rows = cr.segment_table()

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in rows:
                w.writerow([int(x) if k < 4 else repr(float(x)) for k, x in enumerate(r)])
    return replace_file(path, write)


def _figure(path, draw_fn, size):
    from matplotlib.figure import Figure   # no pyplot: no GUI backend, no global state
    fig = Figure(figsize=size)
    draw_fn(fig)
    return replace_file(Path(path), lambda tmp: fig.savefig(tmp, dpi=FIGURE_DPI))


def power_plot(cr: CropResult, path, summary: dict | None = None) -> Path:
    """Rotor power over crop time with its mean (top); the per-stalk drive work
    distribution (bottom). ``summary``: cr.summary() if already computed."""
    s = summary or cr.summary()
    t, p = cr.power()

    def draw_fn(fig):
        ax1, ax2 = fig.subplots(2, 1)
        fig.subplots_adjust(left=0.1, right=0.97, top=0.94, bottom=0.08, hspace=0.35)
        ax1.plot(t, p, lw=0.6, color="C0",
                 label=f"rotor power (over {s['power_interval_s'] * 1e3:.2g} ms)")
        ax1.axhline(s["mean_power_W"], color="k", ls="--", lw=1.0,
                    label=f"mean {s['mean_power_W']:.3g} W (specific energy x "
                          "throughput)")
        ax1.set_xlabel("crop time [s]")
        ax1.set_ylabel("drive power [W]")
        ax1.set_title(f"Rotor power, {s['stalks']} stalks, throughput "
                      f"{s['throughput_kg_s']:.3g} kg/s (peak {s['peak_power_W']:.3g} W)")
        ax1.legend(fontsize=8)
        w = cr.drive_work * 1e3
        ax2.hist(w, bins=min(HIST_BINS, max(5, w.size // 5)), color="C1")
        ax2.axvline(w.mean(), color="k", ls="--", lw=1.0, label=f"mean {w.mean():.3g} mJ")
        ax2.set_xlabel("drive work on one stalk [mJ]")
        ax2.set_ylabel("stalks")
        ax2.set_title("Energy per stalk")
        ax2.legend(fontsize=8)
    return _figure(path, draw_fn, (8, 7))


def chop_length_plot(cr: CropResult, path, summary: dict | None = None) -> Path:
    """Mass-weighted histogram of the segments' lengths with the theoretical length of
    cut and the mass-weighted mean marked. ``summary``: cr.summary() if computed."""
    s = summary or cr.summary()
    _, seg = cr.segment_table()

    def draw_fn(fig):
        ax = fig.subplots()
        fig.subplots_adjust(left=0.1, right=0.97, top=0.92, bottom=0.11)
        if seg.shape[0]:
            ax.hist(seg[:, 6] * 1e3, bins=HIST_BINS, weights=seg[:, 7] / seg[:, 7].sum(),
                    color="C2")
            ax.axvline(s["chop_length_m"]["mean"] * 1e3, color="k", ls="--",
                       label=f"mass-weighted mean {s['chop_length_m']['mean'] * 1e3:.1f} mm")
        else:
            ax.text(0.5, 0.5, "no segments", ha="center", transform=ax.transAxes)
        ax.axvline(s["theoretical_length_of_cut_m"] * 1e3, color="r", ls=":",
                   label="theoretical length of cut "
                         f"{s['theoretical_length_of_cut_m'] * 1e3:.1f} mm")
        ax.set_xlabel("segment length [mm]")
        ax.set_ylabel("fraction of the chopped mass")
        ax.set_title(f"Chop length, {s['segments']} segments of {s['stalks']} stalks")
        ax.legend(fontsize=8)
    return _figure(path, draw_fn, (8, 4.5))


_DRAW_UNITS = {"x": "m", "z": "m", "row": "-", "length": "m", "outer_radius": "m",
               "mass_per_length": "kg/m", "bending_scale": "-", "damping_scale": "-",
               "time_origin": "s", "phase0": "deg", "origin": "m"}


def write_h5(cr: CropResult, path, summary: dict | None = None) -> Path:
    """A crop's result.h5:

      /           attributes format = 'stalkdem-crop', format_version, stalkdem_version,
                  created, scene (JSON), summary (JSON), seed, shaft_z0 (m, every
                  stalk's local shaft z at its t = 0)
      /draw/      x, z, row, length, outer_radius, mass_per_length (S,), bending_scale,
                  damping_scale (S, elements), time_origin, phase0 (S,), origin (S, 3)
      /stalks/    drive_work, mass, cuts, stub_length, window, steps, dt, complete,
                  in_reach_at_end (S,); final/c, t, v, w, intact (S, elements, ...) the
                  end states in each stalk's frame; model/length, mass, radius, k_b, c_b
      /cuts       (k, 6) stalk, crop time, joint, blade, force, height of every cut
      /segments   the segments.csv table (world frame), its columns as an attribute
      /power/time, /power/power   the rotor power series (bin starts, W)
    Every dataset has a ``unit`` attribute. A stalk's full record is not stored: run it
    again with ``run_stalk(scene, draw(scene), i)`` (deterministic). ``summary``:
    cr.summary() if already computed."""
    import h5py
    s = summary or cr.summary()
    d = cr.draw

    def put(g, name, a, unit):
        ds = g.create_dataset(name, data=np.asarray(a), compression="gzip",
                              compression_opts=4, shuffle=True) \
            if np.asarray(a).size > 4096 else g.create_dataset(name, data=np.asarray(a))
        ds.attrs["unit"] = unit
        return ds

    def write(tmp):
        with h5py.File(tmp, "w") as h5:
            a = h5.attrs
            a["format"], a["format_version"] = H5_FORMAT, H5_FORMAT_VERSION
            a["stalkdem_version"] = cr.version
            a["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            a["scene"] = json.dumps(to_dict(cr.scene))
            a["summary"] = json.dumps(s)
            a["seed"] = int(d.seed)
            a["shaft_z0"] = float(d.shaft_z0)
            g = h5.create_group("draw")
            for name, unit in _DRAW_UNITS.items():
                put(g, name, getattr(d, name), unit)
            g = h5.create_group("stalks")
            o = cr.outcomes
            for name, unit in (("drive_work", "J"), ("mass", "kg"), ("stub_length", "m"),
                               ("window", "s"), ("dt", "s")):
                put(g, name, [getattr(x, name) for x in o], unit)
            put(g, "cuts", cr.cuts_per_stalk, "-")
            put(g, "steps", [x.steps for x in o], "-")
            put(g, "complete", [x.complete for x in o], "bool")
            put(g, "in_reach_at_end", [x.in_reach_at_end for x in o], "bool")
            f = g.create_group("final")
            for name, unit in (("c", "m"), ("t", "1 (unit vector)"), ("v", "m/s"),
                               ("w", "rad/s"), ("intact", "bool")):
                put(f, name, np.stack([getattr(r.final, name) for r in cr.results]), unit)
            m = g.create_group("model")
            for name, unit in (("length", "m"), ("mass", "kg"), ("radius", "m"),
                               ("k_b", "N*m/rad"), ("c_b", "N*m*s/rad")):
                put(m, name, np.stack([getattr(r.model, name) for r in cr.results]), unit)
            cuts = [np.column_stack([np.full(x.cuts.shape[0], i),
                                     x.cuts[:, L.CUT_TIME] + d.time_origin[i],
                                     x.cuts[:, [L.CUT_JOINT, L.CUT_BLADE, L.CUT_FORCE,
                                                L.CUT_Y]]])
                    for i, x in enumerate(o)]
            ds = put(h5, "cuts", np.concatenate(cuts) if cuts else np.zeros((0, 6)),
                     "see columns")
            ds.attrs["columns"] = ["stalk", "time_s", "joint", "blade", "force_N", "y_m"]
            cols, rows = cr.segment_table()
            ds = put(h5, "segments", rows, "see columns (SI: m, kg, s, m/s, rad/s)")
            ds.attrs["columns"] = cols
            t, p = cr.power()
            g = h5.create_group("power")
            put(g, "time", t, "s")
            put(g, "power", p, "W")
    return replace_file(Path(path), write)


@dataclasses.dataclass
class CropFile:
    """What a crop's result.h5 holds (see :func:`write_h5`)."""
    scene: Scene
    summary: dict
    draw: CropDraw
    stalks: dict
    cuts: np.ndarray
    segment_columns: list
    segments: np.ndarray
    power_time: np.ndarray
    power: np.ndarray


def load_crop(path) -> CropFile:
    """Read a crop's result.h5 (or a folder holding it)."""
    import h5py

    from .scene import from_dict
    p = Path(path)
    p = p / "result.h5" if p.is_dir() else p
    with h5py.File(p, "r") as h5:
        if h5.attrs.get("format") != H5_FORMAT:
            raise ValueError(f"{p} is not a stalkdem crop result (format "
                             f"{h5.attrs.get('format')!r}); a single stalk's result is "
                             "read with stalkdem.load")
        g = h5["draw"]
        d = CropDraw(seed=int(h5.attrs["seed"]), shaft_z0=float(h5.attrs["shaft_z0"]),
                     **{k: g[k][()] for k in _DRAW_UNITS if k != "origin"})

        def tree(grp):
            return {k: tree(v) if isinstance(v, h5py.Group) else v[()]
                    for k, v in grp.items()}
        return CropFile(scene=from_dict(json.loads(h5.attrs["scene"])),
                        summary=json.loads(h5.attrs["summary"]), draw=d,
                        stalks=tree(h5["stalks"]), cuts=h5["cuts"][()],
                        segment_columns=[str(c) for c in h5["segments"].attrs["columns"]],
                        segments=h5["segments"][()], power_time=h5["power/time"][()],
                        power=h5["power/power"][()])


def write_crop(cr: CropResult, outdir) -> None:
    """Write summary.json, segments.csv, power.png, chop_length.png and result.h5 into
    ``outdir`` (each file written to a temporary, then renamed)."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    s = cr.summary()
    replace_file(out / "summary.json",
                 lambda tmp: tmp.write_text(json.dumps(s, indent=2)))
    write_segments_csv(cr, out / "segments.csv")
    power_plot(cr, out / "power.png", s)
    chop_length_plot(cr, out / "chop_length.png", s)
    write_h5(cr, out / "result.h5", s)
