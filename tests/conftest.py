"""Shared helpers for the tests: scenes for bending and contact checks, signal
measurement, the runs and programs the hand-off tests share, and a real crop.

Runs are cached per test session (functools.lru_cache or session fixtures), so every
test module shares them."""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import stalkdem
from stalkdem import InstabilityError, Scene
from stalkdem import layout as L
from stalkdem.model import element_ends


def bending_scene(elements=15, duration=0.1, **stalk) -> Scene:
    """A clamped stalk with no rotor and no gravity (a cantilever test rig)."""
    scene = Scene()
    scene.rotor.enabled = False
    scene.simulation.gravity = 0.0
    scene.simulation.duration = duration
    scene.stalk.elements = elements
    for k, v in stalk.items():
        setattr(scene.stalk, k, v)
    return scene


def knife_scene(v0=10.0, y_hit=0.15, length=0.3, elements=1, broken=(0,),
                duration=2e-3) -> Scene:
    """A one-point knife (hub = tip) moving at constant speed v0 in +z, no rotation,
    whose point starts exactly on the stalk's line at height y_hit; no gravity, no
    along-axis force. With broken=(0,) the stalk is a free body."""
    scene = Scene()
    r = scene.rotor
    r.rpm = 0.0
    r.advance_speed = v0
    r.blades = 1
    r.phase0 = 0.0          # pointing down
    r.radius = r.hub_radius = 0.1
    r.shaft_height = y_hit + r.radius
    r.shaft_z0 = 0.0
    scene.contact.y_fraction = 0.0
    scene.stalk.length = length
    scene.stalk.elements = elements
    scene.simulation.gravity = 0.0
    scene.simulation.duration = duration
    scene.simulation.record_interval = 1e-9  # every step
    scene.broken_joints = list(broken)
    return scene


def zero_crossing_frequency(t, x):
    """Frequency (Hz) of an oscillating signal from its mean period between the first
    and the last upward zero crossing (linear interpolation between samples)."""
    x = np.asarray(x) - 0.0
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    if len(tc) < 2:
        raise AssertionError("fewer than two upward zero crossings")
    return (len(tc) - 1) / (tc[-1] - tc[0])


@pytest.fixture(scope="session")
def default_result():
    """The default scene, run once per test session."""
    return stalkdem.simulate(Scene(), progress=False)


# ------------------------------------------------ the hand-off tests: programs, runs
def require_program(name: str) -> str:
    """The path of program ``name``; skip the test when it is missing, except with
    CI=true in the environment, where a missing program fails the test."""
    path = shutil.which(name)
    if path is None:
        msg = f"program '{name}' is not installed (apt-get install {name})"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + " and CI=true requires it")
        pytest.skip(msg)
    return path


def run_program(args, cwd, timeout=120, env=None) -> subprocess.CompletedProcess:
    full_env = dict(os.environ)
    full_env.update({"OMP_NUM_THREADS": "1"})
    if env:
        full_env.update(env)
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=full_env)


@functools.lru_cache(maxsize=None)
def default_run(duration: float | None = None):
    """The default scene (optionally shortened), run once per session."""
    scene = stalkdem.Scene()
    if duration is not None:
        scene.simulation.duration = duration
    return stalkdem.simulate(scene, progress=False)


def housing_plate_ahead(run, folder):
    """A housing plate across the path of the at-end hand-off's first body (least z),
    1 ms of its approach plus its reach ahead of it, written as ``folder/plate.stl``.
    The housing advances with the machine, so the approach is the body's vz less the
    advance. Returns (stl path, first body, approach speed m/s, advance speed m/s)."""
    from exporters import handoff, meshes
    hand = handoff.at_end(run)
    advance = meshes.rotor_at(run, hand.time).advance[2]
    first_body = min(hand.bodies, key=lambda b: b.com[2])
    approach = first_body.velocity[2] - advance
    assert approach > 1.0
    z = first_body.com[2] + 1e-3 * approach + \
        np.abs(first_body.centres[:, 2] - first_body.com[2]).max() + \
        first_body.radii.max()
    plate = np.array([[[-0.5, -0.1, z], [0.5, -0.1, z], [0.5, 1.0, z]],
                      [[-0.5, -0.1, z], [0.5, 1.0, z], [-0.5, 1.0, z]]])
    stl = Path(folder) / "plate.stl"
    meshes.write_stl(stl, plate)
    return stl, first_body, approach, advance


def extras_scene() -> stalkdem.Scene:
    """A short default-like scene that uses every API-only scene extra."""
    scene = stalkdem.Scene()
    scene.simulation.duration = 0.004
    n = scene.stalk.elements
    disp = np.zeros((n + 1, 3))
    disp[1:, 2] = 1e-4 * np.arange(1, n + 1) ** 2 / n ** 2
    vel = np.zeros((n + 1, 3))
    vel[1:, 0] = 1e-3 * np.arange(1, n + 1) / n
    scene.initial_displacement = disp
    scene.initial_velocity = vel
    scene.point_loads = [stalkdem.PointLoad(node=n, force=(0.0, 0.0, 1e-3)),
                         stalkdem.PointLoad(node=3, force=(1e-4, 0.0, 0.0))]
    scene.broken_joints = [n - 2]
    return scene


def assert_arrays_identical(a, b, name):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype, f"{name}: dtype {a.dtype} != {b.dtype}"
    assert a.shape == b.shape, f"{name}: shape {a.shape} != {b.shape}"
    # bit for bit (NaNs, signed zeros included)
    assert a.tobytes() == b.tobytes(), f"{name}: values differ"


def assert_scenes_equal(a: stalkdem.Scene, b: stalkdem.Scene):
    from stalkdem.scene import SECTIONS
    for f in dataclasses.fields(stalkdem.Scene):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in SECTIONS:
            assert x == y, f"scene.{f.name}: {x} != {y}"
        elif x is None or y is None:
            assert x is None and y is None, f"scene.{f.name}: {x!r} != {y!r}"
        elif f.name == "point_loads":
            assert len(x) == len(y)
            for p, q in zip(x, y):
                assert p.node == q.node and tuple(p.force) == tuple(q.force)
        else:
            assert np.array_equal(np.asarray(x), np.asarray(y)), f"scene.{f.name}"


def assert_results_equal(a, b):
    """Every array of two Results identical bit for bit; scalars and scene equal."""
    assert_scenes_equal(a.scene, b.scene)
    for name in ("time", "contact", "acc", "tip", "cuts", "peak_force"):
        assert_arrays_identical(getattr(a, name), getattr(b, name), name)
    for x, y, where in ((a.frames, b.frames, "frames"), (a.final, b.final, "final"),
                        (a.model, b.model, "model")):
        for name in x._fields:
            u, v = getattr(x, name), getattr(y, name)
            if isinstance(u, np.ndarray):
                assert_arrays_identical(u, v, f"{where}.{name}")
            else:
                assert u == v and type(u) is type(v), f"{where}.{name}: {u!r} {v!r}"
    assert a.notes == b.notes
    for name in ("dt", "wall_time", "compile_time", "complete", "message", "version"):
        x, y = getattr(a, name), getattr(b, name)
        assert x == y, name
        for kind in (bool, float, str):   # np.float64 counts as float
            assert isinstance(x, kind) == isinstance(y, kind), name


# ------------------------------------------------------------------ a real crop
#: stalks of the hand-off tests' crop (the issue asks for a crop of at least 50)
CROP_STALKS = 50
#: the stream plane of the crop's hand-off tests, m (world z): the strip is z in
#: [0, 0.02] m; 196 of the crop's 257 segments cross it, 95 of them between two of
#: their stalk's saved states (the others are past it when first seen free)
CROP_PLANE_Z = 0.5


def crop_scene(stalks: int = CROP_STALKS) -> Scene:
    """The hand-off tests' crop: ``stalks`` stalks with the source's scatter (the [crop]
    defaults: each joint's bending spring and damper lognormal with CoVs 41 % and 21 %),
    at random places (layout 'random') on a strip 2 m wide and 0.02 m long, under 40
    knife rows of 0.05 m, each turned 3 degrees from the last. Stalks do not touch in
    stalkdem, and a segment moves in its stalk's plane x = const, so stalks closer
    than a stalk diameter in x would throw segments through each other (in a flow code
    two such bodies can enter overlapping, and are pushed apart in their entry step):
    seed 477 is the first whose 50 stalks are all more than 5 mm apart in x. The stalks
    are shorter than the default (0.2 m of 10 elements of the default's 20 mm) and the
    rotor advances faster (6 m/s), so that each stalk's window is short and all of them
    end within 11 ms of crop time: the flow codes then run some 10 000 steps for the
    whole crop. Measured: 3 s for the crop; 257 segments of 1 to 3 elements, 5 or 6 a
    stalk."""
    s = Scene()
    c = s.crop
    c.stalks = stalks
    c.layout, c.seed = "random", 477
    c.width, c.length, c.density = 2.0, 0.02, "auto"
    c.knife_rows = 40
    s.rotor.advance_speed = 6.0
    s.stalk.length, s.stalk.elements = 0.2, 10
    return s


@functools.lru_cache(maxsize=None)
def real_crop():
    """The crop of :func:`crop_scene`, run once per session (one worker: no process
    pool inside the test run)."""
    from stalkdem import crop
    return crop.run_crop(crop_scene(), progress=False, workers=1)


@dataclasses.dataclass
class CropSegment:
    """A chopped segment of a crop as stalkdem has it at the end of its stalk's window:
    world frame, crop time."""
    stalk: int
    segment: int                  # index among its stalk's segments (along the stalk)
    first: int
    last: int
    time: float                   # crop time of the state, s
    mass: float                   # kg
    com: np.ndarray               # (3,) m
    velocity: np.ndarray          # (3,) m/s
    angular_velocity: np.ndarray  # (3,) rad/s
    angular_momentum: np.ndarray  # (3,) kg m^2/s about the centre of mass (I w)


def crop_segments(cr) -> dict:
    """{(stalk, segment): CropSegment} of every chopped segment of crop result ``cr``,
    from each stalk's own Result placed by its origin and time origin."""
    out = {}
    for i, r in enumerate(cr.results):
        for k, p in enumerate(r.segments):
            out[(i, k)] = CropSegment(
                stalk=i, segment=k, first=p.first, last=p.last,
                time=float(r.time_origin + r.final.time), mass=p.mass,
                com=p.com + r.origin, velocity=p.velocity,
                angular_velocity=p.angular_velocity,
                angular_momentum=p.inertia @ p.angular_velocity)
    return out


@pytest.fixture(scope="session")
def crop_run():
    """The real crop (:func:`real_crop`), checked to be one: every stalk complete and
    out of the rotor's reach at its end, chopped into several segments (at least 4 a
    stalk, some of them bent bodies of 3 elements), its stalks more than a diameter
    apart in x and their segments in their planes, its stalks at different crop times,
    and stalkdem's own segment table (world frame, segments.csv) the one
    :func:`crop_segments` gives."""
    cr = real_crop()
    n = len(cr.results)
    assert n == CROP_STALKS
    assert all(o.complete and not o.in_reach_at_end for o in cr.outcomes)
    x = np.sort(cr.draw.x)
    assert np.diff(x).min() > 2 * cr.draw.outer_radius.max() + 1e-3
    segs = crop_segments(cr)
    assert all(s.com[0] == cr.draw.x[s.stalk] and s.velocity[0] == 0.0
               for s in segs.values())          # in its stalk's plane
    per_stalk = np.bincount([k[0] for k in segs], minlength=n)
    assert per_stalk.min() >= 4 and len(segs) > 4 * n
    assert max(s.last - s.first for s in segs.values()) >= 2
    ends = [s.time for s in segs.values()]
    assert len({r.time_origin for r in cr.results}) > 1 and max(ends) > min(ends)
    cols, table = cr.segment_table()
    assert table.shape[0] == len(segs)
    c = {name: i for i, name in enumerate(cols)}
    for row in table:
        s = segs[(int(row[c["stalk"]]), int(row[c["segment"]]))]
        assert row[c["state_time_s"]] == s.time and row[c["mass_kg"]] == s.mass
        assert np.allclose(row[c["com_x_m"]:c["com_z_m"] + 1], s.com, rtol=0, atol=1e-15)
        assert np.array_equal(row[c["velocity_x_m_s"]:c["velocity_z_m_s"] + 1],
                              s.velocity)
        assert np.array_equal(row[c["spin_x_rad_s"]:c["spin_z_rad_s"] + 1],
                              s.angular_velocity)
    return cr


def crop_stream_segments(cr, bodies) -> dict:
    """{(stalk, segment): CropSegment} for the stream hand-off's ``bodies`` of crop
    result ``cr``: each body's segment as stalkdem has it in its stalk's latest saved
    frame at or before the body's time (a crossing is found between two saved frames,
    and the segment flies free from the earlier one; a segment first seen free already
    past the plane is taken at that frame), world frame and crop time: the reference
    :func:`assert_crop_bodies` carries to the body's time in free flight."""
    out = {}
    for bd in bodies:
        r = cr.results[bd.stalk]
        fr = r.frames
        local = bd.time - r.time_origin
        k = int(np.searchsorted(fr.time, local + 1e-12, side="right")) - 1
        p = [p for p in stalkdem.find_pieces(r.model, fr.state(k)) if p.first == bd.first]
        assert len(p) == 1 and not p[0].attached and p[0].last == bd.last, (bd.stalk, k)
        p = p[0]
        out[(bd.stalk, bd.segment)] = CropSegment(
            stalk=bd.stalk, segment=bd.segment, first=p.first, last=p.last,
            time=float(r.time_origin + fr.time[k]), mass=p.mass, com=p.com + r.origin,
            velocity=p.velocity, angular_velocity=p.angular_velocity,
            angular_momentum=p.inertia @ p.angular_velocity)
    return out


def assert_crop_bodies(got: dict, want: dict, gravity, what: str, rel: float = 1e-10,
                       com_tol: float = 1e-9):
    """Bodies a flow code has at their entry (or was written), ``got``: {(stalk,
    segment): dict(time, mass, momentum, angular_momentum about the centre of mass,
    optional com)}, against the crop's segments ``want`` ({(stalk, segment):
    CropSegment}), each carried in free flight from its time to the body's (momentum
    m (v + g tau), centre of mass on its parabola, angular momentum kept): exactly the
    same bodies (none missing, none extra: the count), each body's mass, momentum and
    angular momentum to ``rel`` of its own size (its centre of mass, when given, to
    ``com_tol`` m), and the totals of mass and momentum to ``rel`` of their sums of
    sizes. ``what`` names the check in a failure's message."""
    g = np.asarray(gravity, float)
    missing, extra = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    assert not missing and not extra, \
        f"{what}: (stalk, segment) missing {missing[:5]}, not in the crop {extra[:5]}"
    M = P = P_want = 0.0
    scale = 0.0
    for key in sorted(want):
        w, b = want[key], got[key]
        tau = float(b["time"]) - w.time
        p = w.mass * (np.asarray(w.velocity) + g * tau)
        assert b["mass"] == pytest.approx(w.mass, rel=rel, abs=0), (what, key, "mass")
        assert np.abs(np.asarray(b["momentum"]) - p).max() <= rel * np.linalg.norm(p), \
            (what, key, "momentum", b["momentum"], p)
        L, Lw = np.asarray(b["angular_momentum"]), np.asarray(w.angular_momentum)
        assert np.abs(L - Lw).max() <= rel * np.linalg.norm(Lw) + 1e-300, \
            (what, key, "angular momentum", L, Lw)
        if b.get("com") is not None:
            com = w.com + np.asarray(w.velocity) * tau + 0.5 * g * tau * tau
            assert np.abs(np.asarray(b["com"]) - com).max() <= com_tol, (what, key, "com")
        M, P, P_want = M + b["mass"], P + np.asarray(b["momentum"]), P_want + p
        scale += np.linalg.norm(p)
    assert M == pytest.approx(math.fsum(w.mass for w in want.values()), rel=rel, abs=0)
    assert np.abs(P - P_want).max() <= rel * scale, (what, "total momentum")


@functools.lru_cache(maxsize=None)
def no_segment_crop():
    """A crop of three stalks of :func:`crop_scene` with cutting off: nothing to hand
    on."""
    from stalkdem import crop
    scene = crop_scene(3)
    scene.cut.enabled = False
    return crop.run_crop(scene, progress=False, workers=1)


@functools.lru_cache(maxsize=None)
def no_segment_run():
    """A run with nothing to hand on: the rotor is off."""
    scene = stalkdem.Scene()
    scene.rotor.enabled = False
    scene.simulation.duration = 1e-4
    return stalkdem.simulate(scene, progress=False)


# ------------------------------------------------------------- the hard cases
# Common checks of tests/test_hard_*.py:
#   * no NaN/inf anywhere in the result (records, frames, final state);
#   * energy balance: ``result.energy_balance()[1]`` (max |error| over the run / energy
#     scale) below the stated tolerance;
#   * mass: the pieces carry exactly the stalk's mass (math.fsum, rel 1e-14);
#   * segment count: one piece per run of elements between broken joints, and every
#     newly broken joint is a logged cut;
#   * cuts as the force says: a logged cut has |F_z| above the cutting force on the
#     element whose lower joint broke; a run whose peak force stays below it cuts nothing.
#: E = 5 GPa on a 4 mm tube with a 0.5 mm wall: A = pi (2^2 - 1.5^2) mm^2, EA in N
TUBE_AREA = math.pi * (2e-3 ** 2 - 1.5e-3 ** 2)
STIFF_EA = 5e9 * TUBE_AREA                       # 27 489 N (the default is 2 000 N)


# ----------------------------------------------------------------------- helpers
def run(scene, model=None):
    t0 = time.perf_counter()
    r = stalkdem.simulate(scene, progress=False, model=model)
    r.test_wall = time.perf_counter() - t0
    return r


def run_or_instability(scene, model=None):
    """(result, message): message is '' for a complete run, the InstabilityError's
    message otherwise (its partial result is returned)."""
    try:
        return run(scene, model), ""
    except InstabilityError as exc:
        return exc.result, str(exc)


def assert_finite(r, final=True):
    for name in ("time", "acc", "contact", "tip", "peak_force"):
        a = getattr(r, name)
        assert np.all(np.isfinite(a)), f"non-finite values in result.{name}"
    for name in ("time", "c", "t", "v", "w"):
        assert np.all(np.isfinite(getattr(r.frames, name))), f"non-finite frames.{name}"
    if final:
        for name in ("c", "t", "v", "w", "G", "U_joint", "table", "acc"):
            assert np.all(np.isfinite(getattr(r.final, name))), f"non-finite final.{name}"


def assert_mass_conserved(r):
    pieces = r.pieces()
    total = math.fsum(p.mass for p in pieces)
    assert total == pytest.approx(math.fsum(r.model.mass), rel=1e-14, abs=0)
    assert math.fsum(p.length for p in pieces) == pytest.approx(
        math.fsum(r.model.length), rel=1e-14, abs=0)
    return pieces


def assert_segments(r, initially_broken=()):
    """Pieces = runs between broken joints; new breaks = logged cuts; returns the
    number of chopped segments."""
    intact = r.final.intact
    pieces = r.pieces()
    assert len(pieces) == 1 + int((~intact[1:]).sum())
    segments = r.segments
    assert len(segments) == len(pieces) - (1 if intact[0] else 0)
    newly = set(np.flatnonzero(~intact)) - set(initially_broken)
    assert newly == set(r.cuts[:, L.CUT_JOINT].astype(int))
    assert len(r.cuts) == int(r.final.acc[L.A_NCUTS]) == len(newly)
    return len(segments)


def assert_cuts_as_force_says(r, per_step_records=False):
    f_cut = r.scene.cut.force
    for cut in r.cuts:
        assert abs(cut[L.CUT_FORCE]) > f_cut, cut
        if per_step_records:
            i = int(np.flatnonzero(r.time == cut[L.CUT_TIME])[0])
            b = int(cut[L.CUT_BLADE])
            assert r.contact_element[i, b] == int(cut[L.CUT_JOINT])
            assert r.contact_force[i, b] == cut[L.CUT_FORCE]
    if r.peak_force.size and r.peak_force.max() <= f_cut:
        assert len(r.cuts) == 0


def assert_contact_sane(r):
    """One contact element per blade (or none), within the stalk; finite forces."""
    ce = r.contact_element
    assert ce.shape == (len(r.time), r.model.blades)
    assert np.all((ce >= -1) & (ce < r.model.elements))
    assert np.all(np.isfinite(r.contact_force))
    # no force without a contact
    assert np.all(r.contact_force[ce < 0] == 0.0)


def rel_balance(r):
    return r.energy_balance()[1]


def stiff_scene(duration=0.008):
    scene = Scene()
    scene.stalk.stretch_rigidity = scene.stalk.shear_rigidity = STIFF_EA
    scene.simulation.duration = duration
    return scene


def exact_node_knife(v0, y_hit=0.125, duration=3e-4):
    """A one-point knife against 16 elements of 1/64 m (exact in binary): node 8 is at
    y = 0.125 exactly, and so are the top end of element 7 and the bottom end of element
    8; the knife point y = shaft_height - radius = 0.25 - 0.125 is exact too."""
    scene = knife_scene(v0=v0, y_hit=y_hit, length=0.25, elements=16, broken=(),
                        duration=duration)
    scene.rotor.radius = scene.rotor.hub_radius = 0.125
    scene.rotor.shaft_height = y_hit + 0.125
    return scene


def two_point_knives(v0, phase_deg=0.0, y_lo=0.05, y_hi=0.25, duration=5e-4):
    """Two diametrically opposite one-point blades (hub = tip), no rotation: at phase 0
    both points sit on the stalk line at z = 0 (heights y_lo and y_hi) and move in +z
    at v0; at phase > 0 the upper one is ahead."""
    scene = knife_scene(v0=v0, y_hit=y_lo, elements=15, broken=(), duration=duration)
    r = scene.rotor
    r.blades = 2
    r.radius = r.hub_radius = 0.5 * (y_hi - y_lo)
    r.shaft_height = 0.5 * (y_hi + y_lo)
    r.phase0 = phase_deg
    return scene


#: a very short element (0.5 mm) beside 14 long ones, lengths in m
SHORT = 0.0005
LONG = (0.3 - SHORT) / 14
SHORT_LENGTHS = np.array([LONG] * 7 + [SHORT] + [LONG] * 7)
