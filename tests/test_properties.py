"""Property-based tests: any physically meaningful scene either runs to the end with its
energy balance closed and its mass conserved, or stops with an InstabilityError that
says when, where and which step would be stable. Never a NaN in a finished result, never
any other exception.

Ranges (every scene key; physically meaningful, not the validator's full range):
  stalk: length 0.05-1.5 m, 1-60 elements, outer radius 0.5-5 mm, mass per length
    1e-4-0.1 kg/m, EI 1e-5-1 N m^2, bending damping 0 or 1e-9-1e-4 N m^2 s, stretch
    rigidity 1e2-1e5 N, shear rigidity 0.3-1 of it, reference element length 5-50 mm, both
    joint models and base joints;
  rotor: on/off, 1-8 blades, 0-8000 1/min, radius 0.05-0.4 m, hub 0-radius, shaft
    z0 so that the blade circle reaches -1 cm .. +2 cm past the stalk line and shaft
    height so that it crosses that line at -0.1..1.1 stalk lengths, shaft x within
    +-3 mm, advance -1..5 m/s, phase -360..360 deg,
    both rotations, material spring 10-1e5 N/m, damper 0 or 1e-3-10 N s/m;
  contact: stalk spring 10-1e5 N/m, damper 0 or 1e-3-10 N s/m, y fraction 0-0.5,
    x tolerance 0-5 mm, max penetration 1-50 mm, sliding scale 1e-4-0.1 m/s;
  cut: on/off, force 0-50 N;
  simulation: duration 1-20 ms but at most MAX_STEPS automatic steps, step safety
    0.1-0.7, gravity 9.81 (80 %) or 0, global damping 0 or 0.01-100 1/s, record interval
    1e-6-1e-4 s, frame interval 1e-4-1e-2 s;
  extras: 0-2 point loads up to 0.1 N, an initial bend up to 1 cm, an initial swing
    up to 1 m/s, broken joints.

Balance (checked on runs of at least MIN_STEPS steps in which the blade travels at most
a tenth of the contact window per step, see contact_resolved): at every record
  |error| <= balance_tolerance(step_safety) * energy scale + allowance + floor.
The allowance (dt^2/2) (4/m_min) (F_n^2 + F_0^2), F = sum over blades of |(F_z, F_t)|,
covers velocity Verlet's boundary term: the kinetic energy at a full step differs from
the trapezoidal work by (dt^2/8) F.M^-1.F (|M^-1| <= 4/m_min at an element end; the
allowance is 4x that), which for an impulsive contact (one or two steps long) is the
whole kinetic energy at that instant; it telescopes away once the force is gone. The
floor is round-off: 1e-15 J plus 1e-10 of the energies present (a stalk at rest has
energies ~1e-26 J; with rigid joints under gravity it sinks by the constraint tolerance,
1e-11 of its potential).

Profiles (env STALKDEM_HYPOTHESIS_PROFILE): "ci" (default: derandomized, 300 examples
per test, deadline None: the file runs in ~25 s) and "dev" (random, 600 per test).
"""
import math
import os
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

import stalkdem
from stalkdem import InstabilityError, PointLoad, Scene, SceneError
from stalkdem import layout as L
from stalkdem.result import balance_terms
from stalkdem.timestep import stability_bound

settings.register_profile(
    "ci", max_examples=300, deadline=None, derandomize=True, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "dev", max_examples=600, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PROFILE = settings.get_profile(os.environ.get("STALKDEM_HYPOTHESIS_PROFILE", "ci"))

def balance_tolerance(safety):
    """Stated tolerance of the energy balance (relative to the energy scale) for a step
    of `safety` times the stability bound: 2e-2 + 0.25 safety^2 (2.3e-2 at 0.1, 5.1e-2
    at 0.35, 0.14 at 0.7). The explicit scheme's energy error grows as (omega dt)^2, i.e.
    as safety^2: measured worst 6.5e-2 at 0.625 (1.3e-2, 2.3e-3, 7e-4 at 1/2, 1/4, 1/8
    of that step). The constant covers the O(dt) error of cuts (the stale broken-joint
    force, fixed since: tests/test_hard_cut.py): 1.6e-2 in a run where every contact cuts (cut
    force 0), 0.92e-2 and 0.48e-2 at 1/2 and 1/4 of its step, and 0 with that bug fixed."""
    return 2e-2 + 0.25 * safety ** 2


#: round-off floor of the energy balance: ENERGY_FLOOR J plus ROUNDOFF times the size
#: of the energies present. A resting stalk's energy scale (|dU_g|, kinetic) is itself
#: round-off; a rigid-joint stalk at rest under gravity sinks by its constraint tolerance
#: (1e-10 of the element length per joint): 9e-13 J of a 0.087 J potential, 1e-11.
ENERGY_FLOOR = 1e-15
ROUNDOFF = 1e-10
#: at most this many automatic steps per example (the duration is cut to fit)
MAX_STEPS = 3000
#: the balance is checked on runs of at least this many steps (a one-element rigid stalk
#: can take a 0.5 s step: one step at omega dt ~ 1 is no measure of the balance; and a
#: step longer than the duration overruns it, see test_a_run_ends_at_its_duration)
MIN_STEPS = 20

MESSAGE = re.compile(r"at t = (?P<t>[-0-9.e+]+) s, at element (?P<e>\d+) \(joint \d+ "
                     r"below it\).*a stable step is dt <= (?P<dt>[-0-9.e+]+) s")


# ------------------------------------------------------------------ strategies
def log_uniform(lo, hi):
    return st.floats(math.log(lo), math.log(hi)).map(math.exp)


def zero_or(lo, hi):
    return st.one_of(st.just(0.0), log_uniform(lo, hi))


@st.composite
def scenes(draw, step_safety=st.floats(0.1, 0.7), extras=True):
    s = Scene()
    k = s.stalk
    k.length = draw(st.floats(0.05, 1.5))
    k.elements = draw(st.integers(1, 60))
    k.outer_radius = draw(st.floats(5e-4, 5e-3))
    k.mass_per_length = draw(log_uniform(1e-4, 0.1))
    k.bending_stiffness = draw(log_uniform(1e-5, 1.0))
    k.bending_damping = draw(zero_or(1e-9, 1e-4))
    k.stretch_rigidity = draw(log_uniform(1e2, 1e5))
    # G/E = 1/(2 (1 + nu)) ~ 0.33-0.5, up to 1 (the source's equal springs); a much
    # softer shear exposes the non-conservative joint split (tests/test_hard_joints.py)
    k.shear_rigidity = k.stretch_rigidity * draw(st.one_of(st.just(1.0),
                                                           st.floats(0.3, 1.0)))
    k.reference_element_length = draw(st.floats(5e-3, 5e-2))
    k.joint_model = draw(st.sampled_from(["spring", "rigid"]))
    k.base_joint = draw(st.sampled_from(["continuum", "per_joint"]))
    r = s.rotor
    r.enabled = draw(st.integers(0, 9)) > 0                     # 90 % with a rotor
    r.blades = draw(st.integers(1, 8))
    r.rpm = draw(st.floats(0.0, 8000.0))
    r.radius = draw(st.floats(0.05, 0.4))
    r.hub_radius = draw(st.floats(0.0, 1.0)) * r.radius
    # the blade circle reaches `overlap` past the stalk line (z = 0) at t = 0, and its
    # lower crossing of that line is at y_hit (mostly on the stalk)
    overlap = draw(st.floats(-0.01, 0.02))
    r.shaft_z0 = -r.radius + overlap
    y_hit = draw(st.floats(-0.1, 1.1)) * k.length
    r.shaft_height = y_hit + math.sqrt(max(r.radius ** 2 - r.shaft_z0 ** 2, 0.0))
    r.shaft_x = draw(st.floats(-3e-3, 3e-3))
    r.advance_speed = draw(st.floats(-1.0, 5.0))
    r.phase0 = draw(st.floats(-360.0, 360.0))
    r.rotation = draw(st.sampled_from(["bottom_forward", "bottom_backward"]))
    r.material_spring = draw(log_uniform(10.0, 1e5))
    r.material_damper = draw(zero_or(1e-3, 10.0))
    c = s.contact
    c.stalk_material_spring = draw(log_uniform(10.0, 1e5))
    c.stalk_material_damper = draw(zero_or(1e-3, 10.0))
    c.y_fraction = draw(st.floats(0.0, 0.5))
    c.x_tolerance = draw(st.floats(0.0, 5e-3))
    c.max_penetration = draw(log_uniform(1e-3, 0.05))
    c.sliding_velocity_scale = draw(log_uniform(1e-4, 0.1))
    s.cut.enabled = draw(st.integers(0, 9)) > 0
    s.cut.force = draw(st.floats(0.0, 50.0))
    sim = s.simulation
    sim.step_safety = draw(step_safety)
    sim.gravity = 9.81 if draw(st.integers(0, 4)) > 0 else 0.0
    sim.global_damping = draw(zero_or(1e-2, 1e2))
    sim.record_interval = draw(log_uniform(1e-6, 1e-4))
    sim.frame_interval = draw(log_uniform(1e-4, 1e-2))
    sim.duration = draw(log_uniform(1e-3, 2e-2))
    n = k.elements
    if extras and draw(st.booleans()):
        nloads = draw(st.integers(0, 2))
        s.point_loads = [PointLoad(draw(st.integers(1, n)),
                                   tuple(draw(st.floats(-0.1, 0.1)) for _ in range(3)))
                         for _ in range(nloads)]
        y = np.linspace(0.0, 1.0, n + 1)
        if draw(st.booleans()):
            disp = np.zeros((n + 1, 3))
            disp[:, 2] = draw(st.floats(-0.01, 0.01)) * y ** 2
            disp[:, 0] = draw(st.floats(-0.002, 0.002)) * y ** 2
            s.initial_displacement = disp
        if draw(st.booleans()):
            vel = np.zeros((n + 1, 3))
            vel[:, 2] = draw(st.floats(-1.0, 1.0)) * y ** 2
            s.initial_velocity = vel
        s.broken_joints = sorted(draw(st.sets(st.integers(0, n - 1), max_size=2)))
    return s


def cap_duration(scene, model):
    """At most MAX_STEPS automatic steps (the duration stays within its range)."""
    dt = scene.simulation.step_safety * stability_bound(model).dt_max
    scene.simulation.duration = max(min(scene.simulation.duration, MAX_STEPS * dt), 1e-7)


# ------------------------------------------------------------------ checks
def balance_residual(r):
    """max over the records of (|error| - Verlet's contact boundary term - floor) over
    the energy scale (see the module docstring)."""
    err, scale = balance_terms(r.acc[0], r.acc)
    f = np.hypot(r.contact[:, :, L.CT_FZ], r.contact[:, :, L.CT_FT]).sum(axis=1)
    inv_m = 4.0 / r.model.mass.min()
    allowance = 0.5 * r.dt ** 2 * inv_m * (f ** 2 + f[0] ** 2)
    top = float(scale.max())
    # round-off of the energies themselves (the gravity potential is not a difference)
    size = np.abs(r.acc[:, [L.A_U_GRAVITY, L.A_KINETIC, L.A_U_BONDS, L.A_W_STALK,
                            L.A_W_LOADS, L.A_D_DAMPERS, L.A_E_RELEASED]]).sum(axis=1)
    floor = ENERGY_FLOOR + ROUNDOFF * float(size.max())
    if r.model.rigid_joints:
        # rigid joints under gravity: the stalk may sink by the constraint tolerance at
        # each joint; for a one-element stalk that is 2e-10 of its potential, above
        # ROUNDOFF (seen once the contact step takes short first steps), so it is
        # counted as round-off in full (twice, for the joints' signs)
        from stalkdem.constraints import CONSTRAINT_TOLERANCE
        floor += 2.0 * CONSTRAINT_TOLERANCE * float(r.model.length.sum()) \
            * float(r.model.mass.sum()) * float(np.abs(r.model.gravity).max())
    excess = np.maximum(np.abs(err) - allowance - floor, 0.0)
    return float(excess.max() / top) if top > 0 else 0.0


def check_complete(r, safety):
    assert r.complete and r.message == ""
    for name in ("time", "acc", "contact", "tip", "peak_force"):
        assert np.all(np.isfinite(getattr(r, name))), name
    for name in ("time", "c", "t", "v", "w"):
        assert np.all(np.isfinite(getattr(r.frames, name))), name
    for name in ("c", "t", "v", "w", "G", "U_joint", "table", "acc"):
        assert np.all(np.isfinite(getattr(r.final, name))), name
    assert r.time[-1] == pytest.approx(r.scene.simulation.duration, abs=1.01 * r.dt)
    s = r.summary()
    assert all(math.isfinite(x) for x in (s["knife_work_J"], s["mean_power_W"],
                                          s["energy_balance_rel_error"]))
    # mass and length of the pieces, and the pieces are the runs between broken joints
    pieces = r.pieces()
    assert math.fsum(p.mass for p in pieces) == pytest.approx(
        math.fsum(r.model.mass), rel=1e-14, abs=0)
    assert math.fsum(p.length for p in pieces) == pytest.approx(
        r.scene.stalk.length, rel=1e-12)
    assert len(pieces) == 1 + int((~r.final.intact[1:]).sum())
    assert len(r.segments) == len(pieces) - int(r.final.intact[0])
    newly = set(np.flatnonzero(~r.final.intact)) - set(r.scene.broken_joints)
    assert newly == set(r.cuts[:, L.CUT_JOINT].astype(int))
    if r.scene.cut.enabled:
        assert np.all(np.abs(r.cuts[:, L.CUT_FORCE]) > r.scene.cut.force)
    else:
        assert len(r.cuts) == 0
    residual = balance_residual(r)
    note(f"balance residual {residual:.3e} (raw {r.energy_balance()[1]:.3e}), "
         f"dt {r.dt:.3g}")
    event(f"complete, cuts: {min(len(r.cuts), 3)}{'+' if len(r.cuts) > 3 else ''}")
    # k blades on one element stiffen its contact k times: the step is then effectively
    # sqrt(k) times larger relative to that oscillator (the bound counts one blade)
    tol = balance_tolerance(safety * math.sqrt(max_blades_on_one_element(r)))
    if r.steps < MIN_STEPS:
        event(f"complete in fewer than {MIN_STEPS} steps: balance not checked")
    elif contact_resolved(r):
        assert residual < tol
    else:
        event("complete, blade travel per step > max_penetration / 10: balance not checked")


def max_blades_on_one_element(r):
    ce = r.contact_element
    most = 1
    for row in ce:
        on = row[row >= 0]
        if on.size > 1:
            most = max(most, int(np.bincount(on).max()))
    return most


def contact_resolved(r):
    """The blade moves at most a tenth of the contact window (max_penetration) per step.
    Otherwise a contact lasts a few steps (or is skipped) and the balance error is the
    explicit scheme's O(1) error on an unresolved impact (measured: 0.11 for a knife
    moving 15 mm per step against an 18 mm window, 1.7e-2 for 20 mm against 50 mm at
    1/16 of the bound; both falling as dt^2 with the step)."""
    if r.model.blades == 0:
        return True
    ro = r.scene.rotor
    v_knife = abs(r.model.rotor[L.R_OMEGA]) * ro.radius + abs(ro.advance_speed)
    return v_knife * r.dt <= 0.1 * r.scene.contact.max_penetration


def check_instability(exc, scene, model):
    msg = str(exc)
    m = MESSAGE.search(msg)
    assert m, msg
    t, e, dt_ok = float(m["t"]), int(m["e"]), float(m["dt"])
    dt = exc.result.dt
    assert 0.0 <= t <= scene.simulation.duration + 2 * dt
    assert 0 <= e < model.elements
    assert math.isfinite(dt_ok) and dt_ok > 0.0
    bound = stability_bound(model).dt_max
    assert dt_ok <= scene.simulation.step_safety * bound * (1 + 5e-3)
    assert not exc.result.complete and exc.result.message == msg
    # what was recorded before the last record (the state that went bad) is finite
    assert np.all(np.isfinite(exc.result.acc[:-1]))
    assert np.all(np.isfinite(exc.result.time))
    rose = re.search(r"the energy rose ([-0-9.e+]+) J", msg)
    event("InstabilityError: " + ("energy rise at round-off level"
                                  if rose and float(rose.group(1)) < ENERGY_FLOOR
                                  else msg.split(" at t =")[0][:50]))


def run_checked(scene, model=None):
    model = model if model is not None else stalkdem.build_model(scene)
    try:
        r = stalkdem.simulate(scene, progress=False, model=model)
    except InstabilityError as exc:
        check_instability(exc, scene, model)
        return None
    check_complete(r, scene.simulation.step_safety)
    return r


# ------------------------------------------------------------------ properties
@PROFILE
@given(scene=scenes())
def test_any_scene_completes_with_balance_and_mass_or_raises_instability(scene):
    model = stalkdem.build_model(scene)
    cap_duration(scene, model)
    note(repr(scene))
    run_checked(scene, model)


@PROFILE
@given(scene=scenes(extras=False), frac=st.floats(0.05, 2.0),
       allow=st.booleans())
def test_a_given_step_is_refused_run_or_reported(scene, frac, allow):
    """simulation.dt = frac * bound: above the bound without allow_unstable it is
    refused (SceneError naming simulation.dt); with it, a warning and then a complete
    run or an InstabilityError; at or below the bound, as any run (balance checked up
    to 0.7 of the bound)."""
    model = stalkdem.build_model(scene)
    bound = stability_bound(model).dt_max
    scene.simulation.dt = frac * bound
    scene.simulation.allow_unstable = allow
    # at most MAX_STEPS steps, counting the contact step's (the blade near the stalk)
    from stalkdem.contact import contact_step
    step = min(frac * bound, float(contact_step(model, frac * bound, 0.0)[0]))
    scene.simulation.duration = min(scene.simulation.duration, MAX_STEPS * step)
    note(repr(scene))
    if frac * bound > bound and not allow:
        with pytest.raises(SceneError, match=r"simulation\.dt"):
            stalkdem.simulate(scene, progress=False, model=model)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            r = stalkdem.simulate(scene, progress=False, model=model)
        except InstabilityError as exc:
            check_instability(exc, scene, model)
            return
    if frac <= 0.7:
        check_complete(r, frac)
    else:
        assert r.complete and np.all(np.isfinite(r.acc)) and np.all(np.isfinite(r.final.c))
        assert math.fsum(p.mass for p in r.pieces()) == pytest.approx(
            math.fsum(model.mass), rel=1e-14, abs=0)


@PROFILE
@given(scene=scenes(extras=False),
       weights=st.lists(st.floats(0.01, 1.0), min_size=1, max_size=30))
def test_uneven_element_lengths(scene, weights):
    """Explicit element lengths with ratios up to 100:1 (summing to the stalk length):
    the automatic step follows the shortest element and the run stays as well behaved."""
    w = np.asarray(weights)
    lengths = scene.stalk.length * w / math.fsum(w)
    lengths[-1] = scene.stalk.length - math.fsum(lengths[:-1])
    if lengths[-1] <= 0.0:
        lengths = np.full(len(w), scene.stalk.length / len(w))
    scene.stalk.elements = len(lengths)
    model = stalkdem.build_model(scene, lengths=lengths)
    cap_duration(scene, model)
    note(repr(scene) + f"\nlengths={lengths.tolist()}")
    run_checked(scene, model)
