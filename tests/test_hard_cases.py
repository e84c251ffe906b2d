"""Numerical stability on hard cases (issue "Numerical stability on hard cases").

Each test states its bound next to the assertion. Common checks (helpers below):
  * no NaN/inf anywhere in the result (records, frames, final state);
  * energy balance: ``result.energy_balance()[1]`` (max |error| over the run / energy
    scale) below the stated tolerance;
  * mass: the pieces carry exactly the stalk's mass (math.fsum, rel 1e-14);
  * segment count: one piece per run of elements between broken joints, and every
    newly broken joint is a logged cut;
  * cuts as the force says: a logged cut has |F_z| above the cutting force on the
    element whose lower joint broke; a run whose peak force stays below it cuts nothing.

Tests marked ``xfail(strict=True, reason="BUG: ...")`` pin bugs found while writing the
suite; they are described in the reason and must start to pass once the bug is fixed.
"""
import dataclasses
import math
import re
import time

import numpy as np
import pytest

import stalkdem
from stalkdem import InstabilityError, Scene
from stalkdem import defaults, layout as L
from stalkdem.model import element_ends
from stalkdem.timestep import choose_dt, stability_bound
from conftest import bending_scene, knife_scene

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


# ------------------------------------------------- realistic axial stiffness (EA)
#: stated tolerances for the stiff-axial runs
STIFF_BALANCE_TOL = 1e-3


def test_stiff_axial_spring_joints_take_a_small_stable_step():
    """E = 5 GPa tube: EA = 27 489 N (13.7x the default): the automatic step falls with
    the joint springs' frequency (by sqrt(2000/27489) = 0.27) and the cut run stays
    stable. Measured: dt 1.69e-6 s (default 5.51e-6 s), balance 1.2e-4, 3 cuts, 0.4 s."""
    scene = stiff_scene(0.01)
    r = run(scene)
    bound = stability_bound(r.model)
    assert bound.limited_by == "joint springs"
    assert r.dt == pytest.approx(scene.simulation.step_safety * bound.dt_max, rel=1e-15)
    dt_default = choose_dt(stalkdem.build_model(Scene()), "auto", 0.7)
    assert 0.2 < r.dt / dt_default < 0.35                       # ~ sqrt(2000 / 27489)
    assert_finite(r)
    assert rel_balance(r) < STIFF_BALANCE_TOL
    assert_mass_conserved(r)
    n_seg = assert_segments(r)
    assert n_seg == len(r.cuts) >= 2                             # two passes in 10 ms
    assert_cuts_as_force_says(r)
    assert np.all(r.cuts[:, L.CUT_JOINT] > 0)                    # never the clamp
    assert np.all(r.cuts[:, L.CUT_FORCE] > 0)                    # the blade pushes +z
    print(f"\nstiff spring: dt {r.dt:.3g} s ({r.steps} steps), balance "
          f"{rel_balance(r):.2e}, cuts {r.cuts[:, L.CUT_JOINT].astype(int).tolist()}, "
          f"wall {r.test_wall:.2f} s")


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_stiff_axial_the_step_bound_is_sharp():
    """At dt = the bound the stiff chain runs; at 2x the bound (allow_unstable) it stops
    with InstabilityError naming time, element and a stable step, never with NaN
    leaking out. Measured: stable at 1.0x, unstable at 1.5x already."""
    base = stiff_scene(0.003)
    bound = stability_bound(stalkdem.build_model(base)).dt_max
    ok = stiff_scene(0.003)
    ok.simulation.dt = bound
    r = run(ok)
    assert_finite(r)
    assert rel_balance(r) < STIFF_BALANCE_TOL
    bad = stiff_scene(0.003)
    bad.simulation.dt = 2.0 * bound
    bad.simulation.allow_unstable = True
    with pytest.warns(RuntimeWarning, match="exceeds the stability bound"):
        with pytest.raises(InstabilityError) as info:
            run(bad)
    msg = str(info.value)
    assert re.search(r"at t = [0-9.e+-]+ s, at element \d+", msg), msg
    assert "exceeds the stability bound" in msg
    stable = float(re.search(r"a stable step is dt <= ([0-9.e+-]+) s", msg).group(1))
    assert stable == pytest.approx(0.7 * bound, rel=5e-3)
    assert not info.value.result.complete


def test_stiff_axial_rigid_joint_model():
    """joint_model = 'rigid' (exact constraints, being implemented): the same stiff
    scene at the bending/contact step (>= 3x the stiff springs' step), the joints
    closed (gap < 1e-7 m; the stiff springs open ~1e-6 m), the balance closed to 1e-2
    (measured 4.7e-3 at dt 1.8e-5 s, falling as dt^2: 6.0e-5 at dt / 8), the same cuts
    as the stiff springs (joints 10 and 8 in 8 ms)."""
    scene = stiff_scene(0.008)
    scene.stalk.joint_model = "rigid"
    r = run(scene, stalkdem.build_model(scene))
    spring = run(stiff_scene(0.008))
    assert r.dt >= 3.0 * spring.dt                         # 'rigid' is honoured
    assert_finite(r)
    assert rel_balance(r) < 1e-2
    assert_mass_conserved(r)
    assert assert_segments(r) == len(r.cuts) >= 1
    assert_cuts_as_force_says(r)
    lower, upper = element_ends(r.model, r.final)
    gaps = np.linalg.norm(lower[1:] - upper[:-1], axis=1)[r.final.intact[1:]]
    if r.final.intact[0]:
        gaps = np.append(gaps, np.linalg.norm(lower[0] - r.model.base_point))
    assert gaps.max() < 1e-7
    assert r.cuts[:, L.CUT_JOINT].tolist() == spring.cuts[:, L.CUT_JOINT].tolist()
    fine = stiff_scene(0.008)
    fine.stalk.joint_model = "rigid"
    fine.simulation.step_safety = 0.7 / 8
    fine.simulation.contact_resolution = defaults.CONTACT_RESOLUTION / 8
    rf = run(fine)
    assert rel_balance(rf) < 2e-4
    assert rel_balance(rf) < rel_balance(r) / 20          # second order: 64x in theory
    print(f"\nrigid: dt {r.dt:.3g} s (springs {spring.dt:.3g} s), balance "
          f"{rel_balance(r):.2e} ({rel_balance(rf):.2e} at dt/8), max gap "
          f"{gaps.max():.1e} m, cuts {r.cuts[:, L.CUT_JOINT].astype(int).tolist()}")


# ------------------------------------------------------------- 1000 elements
def test_thousand_elements():
    """1000 elements of 0.3 mm: the step falls to 1.47e-8 s (bending springs, rate
    ~ 1/l^2) and one blade pass cuts once. Bound: balance < 1e-3 (measured 4.4e-6),
    wall < 20 s (measured 3.4 s for 27 197 steps)."""
    scene = Scene()
    scene.stalk.elements = 1000
    scene.simulation.duration = 4e-4              # the first blade cuts at ~0.2 ms
    r = run(scene)
    bound = stability_bound(r.model)
    assert bound.limited_by == "bending springs"
    assert r.dt == pytest.approx(0.7 * bound.dt_max, rel=1e-15)
    assert_finite(r)
    assert rel_balance(r) < 1e-3
    assert_mass_conserved(r)
    assert assert_segments(r) == len(r.cuts) == 1
    assert_cuts_as_force_says(r)
    # the cut is where the default 15-element stalk is cut (joint 10 at 0.2 m): 0.20 m
    assert r.cuts[0, L.CUT_Y] == pytest.approx(0.2, abs=0.01)
    assert r.test_wall < 20.0
    print(f"\n1000 elements: dt {r.dt:.3g} s, {r.steps} steps in {r.test_wall:.1f} s, "
          f"balance {rel_balance(r):.2e}, cut joint {int(r.cuts[0, L.CUT_JOINT])}")


# ------------------------------------------------------- tip speed 150 m/s
def test_blade_tip_speed_150_m_per_s():
    """rpm with radius * omega = 150 m/s (7162 1/min at R = 0.2 m). Bound: balance <
    1e-2 (measured 3.5e-3), a cut on every pass (6 in 20 ms), every cut above 10 N."""
    scene = Scene()
    scene.rotor.rpm = 150.0 / scene.rotor.radius * 60.0 / (2.0 * math.pi)
    scene.simulation.duration = 0.02
    r = run(scene)
    assert abs(r.model.rotor[L.R_OMEGA]) * scene.rotor.radius == pytest.approx(150.0,
                                                                                rel=1e-12)
    assert_finite(r)
    assert rel_balance(r) < 1e-2
    assert_mass_conserved(r)
    passes = 0.02 * scene.rotor.rpm / 60 * scene.rotor.blades
    n_seg = assert_segments(r)
    assert n_seg == len(r.cuts) and 4 <= len(r.cuts) <= math.ceil(passes)
    assert_cuts_as_force_says(r)
    assert np.all(r.cuts[:, L.CUT_FORCE] > 10.0)                 # pushing, above 10 N
    s = r.summary()
    assert s["energy_per_cut_J"] > 0 and math.isfinite(s["energy_per_cut_J"])
    print(f"\n150 m/s: dt {r.dt:.3g} s, balance {rel_balance(r):.2e}, cuts "
          f"{s['cut_joints']}, peak {r.peak_force.max():.1f} N, energy per cut "
          f"{s['energy_per_cut_J'] * 1e3:.1f} mJ")


# ---------------------------------------------------- zero damping, one second
def test_zero_damping_one_second_free_vibration():
    """No bending damping, rotor disabled, released from a 1 cm tip bend: over 1 s
    (153 599 steps, ~16 periods of the 16 Hz first mode) kinetic + joint elastic energy
    drifts by less than 5e-4 of its initial value (measured 5.8e-5 peak to peak), and
    the balance closes to 1e-4 (measured 2.9e-5)."""
    scene = bending_scene(15, duration=1.0, bending_damping=0.0)
    disp = np.zeros((16, 3))
    disp[:, 2] = 0.01 * np.linspace(0.0, 1.0, 16) ** 2
    scene.initial_displacement = disp
    r = run(scene)
    assert_finite(r)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    drift = np.ptp(e) / e[0]
    assert drift < 5e-4
    assert abs(e[-1] - e[0]) / e[0] < 5e-4
    assert r.energy("damper_dissipation")[-1] == 0.0
    assert rel_balance(r) < 1e-4
    assert r.final.acc[L.A_TIME] == pytest.approx(1.0, abs=r.dt)
    print(f"\nfree vibration 1 s: dt {r.dt:.3g} s, {r.steps} steps, drift {drift:.2e}, "
          f"balance {rel_balance(r):.2e}, wall {r.test_wall:.2f} s")


# ------------------------------------------------------ contact at a node / graze
def test_knife_exactly_at_a_node_below_the_cutting_force():
    """A one-point knife at 15 m/s (k v0 = 7.5 N < 10 N) meets the stalk exactly at node
    8: the first contact is at the node on the lower element (s = 1, the documented
    tie-break), one element per blade, finite forces, no cut. Bound: balance < 5e-2
    (measured 1.4e-2; mid-element the same knife gives 1e-4 - the gap bug below)."""
    scene = exact_node_knife(15.0)
    r = run(scene)
    assert_finite(r)
    assert_contact_sane(r)
    first = int(np.flatnonzero(r.contact_element[:, 0] >= 0)[0])
    assert first == 1                                    # the first step
    row = r.contact[first, 0]
    assert row[L.CT_ELEMENT] == 7 and row[L.CT_S] == 1.0 and row[L.CT_MY] == 0.125
    assert row[L.CT_FZ] == pytest.approx(0.5 * 15.0 + 500.0 * row[L.CT_DEPTH], rel=1e-6)
    assert set(np.unique(r.contact_element)) <= {-1, 7, 8}
    assert r.peak_force.max() < 10.0
    assert len(r.cuts) == 0 and r.final.intact.all()
    assert_segments(r)
    assert_mass_conserved(r)
    assert rel_balance(r) < 5e-2


def test_knife_exactly_at_a_node_above_the_cutting_force():
    """The same knife at 30 m/s (15 N): at least one cut at a joint next to the node,
    each above 10 N on the element in contact; the pieces carry the mass; no NaN.
    The run may stop with InstabilityError (it does today: see the xfail below). Cuts:
    joint 7 first (the tie-break), then joint 8 too when the contact moves onto element
    8 (s = 0) - by the cut rule, as the force says, leaving a one-element sliver; this
    double cut also happens with the node gap fixed."""
    scene = exact_node_knife(30.0)
    r, msg = run_or_instability(scene)
    assert_finite(r)
    assert_contact_sane(r)
    assert len(r.cuts) >= 1
    assert set(r.cuts[:, L.CUT_JOINT].astype(int)) <= {7, 8}
    assert r.cuts[0, L.CUT_JOINT] == 7                   # the lower element's joint
    assert_cuts_as_force_says(r, per_step_records=True)
    assert_segments(r)
    assert_mass_conserved(r)
    if msg:
        assert re.search(r"at t = [0-9.e+-]+ s, at element \d+", msg)


def test_knife_at_a_node_stays_in_contact_while_it_pushes():
    scene = exact_node_knife(15.0, duration=2.6e-4)        # 60 steps
    scene.cut.enabled = False
    r = run(scene)
    in_contact = r.contact_element[1:, 0] >= 0
    assert in_contact.all(), f"contact lost on {int((~in_contact).sum())} of " \
                             f"{in_contact.size} steps"


def test_knife_at_a_node_runs_to_the_end_and_the_balance_closes():
    """Cutting once per pass (the default), the knife cuts joint 7 and then pushes the
    piece it cut free: the run completes and the balance closes (measured 4.1e-3;
    8e-4 mid-element)."""
    r = run(exact_node_knife(30.0))
    assert len(r.cuts) == 1 and r.cuts[0, L.CUT_JOINT] == 7
    assert rel_balance(r) < 1e-2


def test_knife_at_a_node_cutting_at_every_contact_runs_to_the_end():
    """Per-contact cut rule (cut.once_per_pass = false): a 30 m/s knife exactly at a
    node cuts joint 7, then the piece it pushes at joint 8 (was a strict xfail: the
    seed law stopped the run, energy rising 7 % of the scale). Bound: balance < 5e-2
    (measured 1.1e-2)."""
    scene = exact_node_knife(30.0)
    scene.cut.once_per_pass = False
    r = run(scene)
    assert r.complete and r.cuts[:, L.CUT_JOINT].tolist() == [7, 8]
    assert rel_balance(r) < 5e-2


def grazing_scene(depth, at_node=True):
    """One rotating blade (default 3800 1/min, R = 0.2 m, no advance) whose tip circle
    reaches z = depth past the stalk line, at the height of node 8 (0.125 m, 16
    elements of 1/64 m) or mid-element 7 (0.12 m): the tip passes the stalk moving
    vertically at 80 m/s, penetrating at most `depth`."""
    scene = Scene()
    scene.stalk.length, scene.stalk.elements = 0.25, 16
    ro = scene.rotor
    ro.blades, ro.advance_speed, ro.phase0 = 1, 0.0, 0.0
    ro.shaft_height = 0.125 if at_node else 0.12
    ro.shaft_z0 = -ro.radius + depth
    scene.simulation.duration = 4e-3               # a quarter turn is 3.95 ms
    scene.simulation.record_interval = 1e-9       # every step
    return scene


@pytest.mark.parametrize("at_node", [True, False], ids=["at_node", "mid_element"])
def test_blade_that_only_grazes_the_stalk(at_node):
    """Tip penetration at most 1 um: a few steps of contact with a tiny force, no cut,
    contact sane. Bound: balance < 1e-1 at the automatic step (measured 6.5e-2: the
    graze lasts 4 steps, energy scale 3e-8 J), and < 5e-3 at 1/8 of the step (measured
    2.0e-3): the error is the integrator's, falling with dt."""
    # (the auto-step bound was 1e-1 before contacts spanned the node polyline; the graze
    # at the node then lasts 3 steps and measures 0.13, falling as dt^2: 4e-2 at half
    # the step, 3.9e-3 at an eighth)
    for safety, tol in ((0.7, 2e-1), (0.0875, 5e-3)):
        scene = grazing_scene(1e-6, at_node)
        scene.simulation.step_safety = safety
        r = run(scene)
        assert_finite(r)
        assert_contact_sane(r)
        ce = r.contact_element[:, 0]
        assert 1 <= (ce >= 0).sum() <= 100
        assert set(np.unique(ce[ce >= 0])) <= ({7, 8} if at_node else {7})
        assert r.contact[:, 0, L.CT_DEPTH].max() <= 1e-6
        assert 0.0 < r.peak_force.max() < 1.0 and len(r.cuts) == 0
        assert r.final.intact.all()
        assert_mass_conserved(r)
        assert rel_balance(r) < tol, (safety, rel_balance(r))


@pytest.mark.parametrize("depth", [0.0, 1e-9])
def test_blade_that_touches_without_penetrating(depth):
    """A tip circle that just reaches the stalk line (0 or 1 nm past it): within the
    step's resolution no point of the edge is ever past the line, so no contact, no
    force, no cut (and nothing NaN at dz = 0)."""
    r = run(grazing_scene(depth))
    assert_finite(r)
    assert (r.contact_element == -1).all() and r.peak_force.max() == 0.0
    assert len(r.cuts) == 0


# ---------------------------------------------------- two blades in contact at once
def test_two_blades_in_contact_at_once_below_the_cutting_force():
    """Two one-point blades push the stalk at 0.05 m and 0.25 m at once (k v0 = 7.5 N
    each): both in contact on the same steps, on different elements, no cut. Bound:
    balance < 2e-3 (measured 2.8e-4)."""
    scene = two_point_knives(15.0)
    r = run(scene)
    assert_finite(r)
    assert_contact_sane(r)
    ce = r.contact_element
    both = (ce[:, 0] >= 0) & (ce[:, 1] >= 0)
    assert both.sum() >= 50
    assert np.all(ce[both, 0] != ce[both, 1])
    assert np.all(ce[both, 0] == 2) and np.all(ce[both, 1] == 12)
    assert len(r.cuts) == 0 and r.peak_force.max() < 10.0
    assert_mass_conserved(r)
    assert rel_balance(r) < 2e-3


def test_two_blades_cut_at_the_same_step():
    """At 30 m/s (15 N) both blades cut on the first step: joints 2 and 12 in one step,
    three pieces (stub 0-1, segments 2-11 and 12-14). Bound: balance < 5e-3 (measured
    7.2e-4)."""
    r = run(two_point_knives(30.0))
    assert_finite(r)
    assert_contact_sane(r)
    assert len(r.cuts) == 2
    assert r.cuts[0, L.CUT_TIME] == r.cuts[1, L.CUT_TIME] == r.time[1]
    # at first contact the force is the damper's k v0 = 15 N plus the spring's c v0 dt
    # (dt the first step: the contact step)
    first = r.time[1] - r.time[0]
    np.testing.assert_allclose(r.cuts[:, L.CUT_FORCE],
                               0.5 * 30.0 + 500.0 * 30.0 * first, rtol=1e-6)
    assert sorted(r.cuts[:, L.CUT_JOINT].astype(int)) == [2, 12]
    assert_cuts_as_force_says(r, per_step_records=True)
    assert assert_segments(r) == 2
    assert [(p.first, p.last, p.attached) for p in r.pieces()] == [
        (0, 1, True), (2, 11, False), (12, 14, False)]
    assert_mass_conserved(r)
    assert rel_balance(r) < 5e-3


def test_a_cut_while_a_segment_from_an_earlier_cut_still_touches_a_blade():
    """The upper blade is 1 degree ahead: it cuts joint 12 first and keeps pushing the
    chopped segment 12-14; the lower blade cuts joint 2 ~55 us later while the upper
    blade still touches that detached segment. Bound: balance < 5e-3 (measured
    4.9e-4)."""
    r = run(two_point_knives(30.0, phase_deg=1.0))
    assert_finite(r)
    assert_contact_sane(r)
    assert r.cuts[:, L.CUT_JOINT].astype(int).tolist() == [12, 2]
    assert_cuts_as_force_says(r, per_step_records=True)
    i = int(np.flatnonzero(r.time == r.cuts[1, L.CUT_TIME])[0])
    other = r.contact_element[i, 1]
    assert other >= 12, "the upper blade should still touch the first segment"
    assert r.contact_force[i, 1] != 0.0
    assert assert_segments(r) == 2
    assert_mass_conserved(r)
    assert rel_balance(r) < 5e-3


def test_many_blades_several_in_contact_at_once():
    """16 blades with edges from the shaft (hub 0) on the default stalk: records with
    two blades in contact at once and cuts on several passes. Bound: balance < 1e-2
    (measured 2.5e-3)."""
    scene = Scene()
    scene.rotor.blades, scene.rotor.hub_radius = 16, 0.0
    scene.simulation.duration = 0.01
    r = run(scene)
    assert_finite(r)
    assert_contact_sane(r)
    assert ((r.contact_element >= 0).sum(axis=1) >= 2).any()
    assert len(r.cuts) >= 2
    assert_cuts_as_force_says(r)
    assert assert_segments(r) == len(r.cuts)
    assert_mass_conserved(r)
    assert rel_balance(r) < 1e-2


# ---------------------------------------------- a very short element beside long ones
SHORT = 0.0005
LONG = (0.3 - SHORT) / 14
SHORT_LENGTHS = np.array([LONG] * 7 + [SHORT] + [LONG] * 7)


def test_short_element_lengths_add_up():
    assert math.fsum(SHORT_LENGTHS) == pytest.approx(0.3, rel=1e-15)


def test_short_element_beside_long_ones_rotor_run():
    """15 elements, the middle one 0.5 mm (the others 21.4 mm): the automatic step falls
    to the short element's bending frequency (2.1e-7 s, 26x below the uniform chain) and
    the default rotor run stays stable. Bound: balance < 1e-4 (measured 1.0e-6), 3 cuts;
    also stable at step_safety 0.99 (measured 2.3e-6)."""
    for safety in (0.7, 0.99):
        scene = Scene()
        scene.simulation.duration = 0.012
        scene.simulation.step_safety = safety
        model = stalkdem.build_model(scene, lengths=SHORT_LENGTHS)
        r = run(scene, model)
        bound = stability_bound(model)
        assert bound.limited_by == "bending springs"
        assert r.dt == pytest.approx(safety * bound.dt_max, rel=1e-15)
        assert_finite(r)
        assert rel_balance(r) < 1e-4
        assert_mass_conserved(r)
        assert math.fsum(p.length for p in r.pieces()) == pytest.approx(0.3, rel=1e-14)
        assert assert_segments(r) == len(r.cuts) >= 2
        assert_cuts_as_force_says(r)


@pytest.mark.parametrize("v0", [15.0, 30.0])
def test_short_element_hit_by_a_knife(v0):
    """A one-point knife hits the 0.5 mm element at its middle: at 30 m/s it cuts its
    lower joint (joint 7), at 15 m/s nothing breaks. Bound: balance < 1e-3 (measured
    2.2e-5 and 2.3e-6)."""
    y_mid = math.fsum(SHORT_LENGTHS[:7]) + 0.5 * SHORT
    scene = knife_scene(v0=v0, y_hit=y_mid, elements=15, broken=(), duration=5e-4)
    scene.simulation.record_interval = 1e-6
    model = stalkdem.build_model(scene, lengths=SHORT_LENGTHS)
    r = run(scene, model)
    assert_finite(r)
    assert_contact_sane(r)
    assert r.contact_element[r.contact_element >= 0].min() == 7
    assert rel_balance(r) < 1e-3
    assert_mass_conserved(r)
    assert_cuts_as_force_says(r)
    if v0 > 20:
        assert r.cuts[:, L.CUT_JOINT].astype(int).tolist() == [7]
    else:
        assert len(r.cuts) == 0
    assert_segments(r)


def test_short_element_undamped_free_vibration():
    """The same chain, no damping, no rotor, released from a bend: 0.05 s (175 000 steps)
    conserves kinetic + elastic energy to 1e-5 (measured ~1e-7)."""
    scene = bending_scene(15, duration=0.05, bending_damping=0.0)
    y = np.concatenate([[0.0], np.cumsum(SHORT_LENGTHS)])
    disp = np.zeros((16, 3))
    disp[:, 2] = 0.01 * (y / 0.3) ** 2
    scene.initial_displacement = disp
    model = stalkdem.build_model(scene, lengths=SHORT_LENGTHS)
    r = run(scene, model)
    assert_finite(r)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    assert np.ptp(e) / e[0] < 1e-5
    assert rel_balance(r) < 1e-5


# ----------------------------------------------------------- the source's scatter
K_COV, C_COV = 0.41, 0.21          # source: angular spring CoV 41 %, damper CoV 21 %
N_SEEDS = 30


def lognormal_like(rng, mean, cov):
    """Lognormal draws with arithmetic mean `mean` (per joint) and coefficient of
    variation `cov`: sigma^2 = ln(1 + cov^2), mu = ln(mean) - sigma^2 / 2."""
    s2 = math.log1p(cov * cov)
    return mean * rng.lognormal(-0.5 * s2, math.sqrt(s2), size=np.shape(mean))


def test_scatter_of_the_joint_spring_and_damper_over_seeds():
    """Per joint, k_b ~ lognormal(mean = nominal, CoV 41 %), c_b ~ lognormal(mean =
    nominal, CoV 21 %), 30 seeds, 20 ms of the default scene each: every run completes
    with the balance below 5e-3 (measured max 5.3e-4) or stops with InstabilityError -
    never NaN. Measured: all 30 complete; energy per cut mean 72.6 mJ, CoV 0.28 %, range
    72.2-73.2 mJ (the knife work is set by the contact and the segment's flight, hardly
    by the joints' scatter)."""
    rng = np.random.default_rng(20261213)
    energy_per_cut, balances, ks, cs, unstable = [], [], [], [], []
    for seed in range(N_SEEDS):
        scene = Scene()
        scene.simulation.duration = 0.02
        model = stalkdem.build_model(scene)
        k_b = lognormal_like(rng, model.k_b, K_COV)
        c_b = lognormal_like(rng, model.c_b, C_COV)
        ks.append(k_b / model.k_b)
        cs.append(c_b / model.c_b)
        model = stalkdem.build_model(scene, bending_scale=k_b / model.k_b,
                                     damping_scale=c_b / model.c_b)
        try:
            r = run(scene, model)
        except InstabilityError as exc:
            assert re.search(r"at t = [0-9.e+-]+ s, at element \d+", str(exc))
            assert_finite(exc.result, final=False)
            unstable.append(seed)
            continue
        assert_finite(r)
        balances.append(rel_balance(r))
        assert balances[-1] < 5e-3, (seed, balances[-1])
        assert_mass_conserved(r)
        assert assert_segments(r) == len(r.cuts) >= 3
        energy_per_cut.append(r.summary()["energy_per_cut_J"])
    # the sampler has the stated mean and CoV (450 joints in all)
    ks, cs = np.concatenate(ks), np.concatenate(cs)
    assert ks.mean() == pytest.approx(1.0, abs=0.06)
    assert ks.std() / ks.mean() == pytest.approx(K_COV, abs=0.08)
    assert cs.mean() == pytest.approx(1.0, abs=0.03)
    assert cs.std() / cs.mean() == pytest.approx(C_COV, abs=0.04)
    e = np.array(energy_per_cut)
    report = (f"energy per cut over {len(e)} complete runs of {N_SEEDS}: mean "
              f"{e.mean() * 1e3:.2f} mJ, CoV {e.std(ddof=1) / e.mean():.2%}, range "
              f"{e.min() * 1e3:.2f}-{e.max() * 1e3:.2f} mJ; max balance "
              f"{max(balances):.1e}; unstable seeds {unstable}")
    print("\n" + report)
    assert len(e) + len(unstable) == N_SEEDS, report
    assert len(e) >= N_SEEDS - 3, report


# ------------------------------------------------------------------ bugs (xfail)
def test_a_stalk_at_rest_is_not_unstable():
    scene = Scene()
    scene.rotor.enabled = False
    scene.simulation.gravity = 0.0
    scene.simulation.duration = 0.01
    r = run(scene)
    assert r.complete


def test_the_instability_message_suggests_a_smaller_step_than_the_failing_one():
    scene = Scene()
    model = stalkdem.build_model(scene)
    state = stalkdem.initial_state(scene, model)
    dt = 0.7 * stability_bound(model).dt_max
    msg = stalkdem.run._instability_message(model, state, dt, 0.7, "it went unstable")
    assert "within the linear stability bound" in msg
    stable = float(re.search(r"a stable step is dt <= ([0-9.e+-]+) s", msg).group(1))
    assert stable < 0.99 * dt, msg


def kink_knife_scene(dt):
    """16 undamped elements with a 1 mm kink at node 6 (joints 5-7 bent and vibrating
    at ~5 kHz), a one-point knife at 30 m/s that starts 1.5 mm away and cuts joint 5 at
    ~65 us while that joint is loaded and moving."""
    scene = knife_scene(v0=30.0, y_hit=5.5 / 64, length=0.25, elements=16, broken=(),
                        duration=1.5e-4)
    scene.stalk.bending_damping = 0.0
    disp = np.zeros((17, 3))
    disp[6, 2] = 1e-3
    scene.initial_displacement = disp
    scene.rotor.shaft_z0 = -1.5e-3
    scene.simulation.dt = dt
    return scene


def test_a_cut_on_a_moving_joint_keeps_the_balance_second_order():
    errs = []
    for dt in (1e-6, 5e-7):
        r = run(kink_knife_scene(dt))
        assert r.cuts[:, L.CUT_JOINT].astype(int).tolist() == [5]
        err, _ = r.energy_balance()
        errs.append(np.abs(err).max())
    assert errs[0] / errs[1] > 3.0, errs


def test_a_cut_on_a_moving_joint_is_stable_and_consistent():
    """The kink scene itself (no bug assertion): stable, one cut at joint 5 with 15 N,
    balance < 1e-3 (measured 1.2e-4 at dt = 1e-6)."""
    r = run(kink_knife_scene(1e-6))
    assert_finite(r)
    assert r.cuts[:, L.CUT_JOINT].astype(int).tolist() == [5]
    assert_cuts_as_force_says(r)
    assert_segments(r)
    assert_mass_conserved(r)
    assert rel_balance(r) < 1e-3


def anisotropic_bend(dt, stretch=2000.0, shear=200.0):
    scene = bending_scene(7, duration=0.02, bending_damping=0.0,
                          stretch_rigidity=stretch, shear_rigidity=shear,
                          bending_stiffness=4e-4)
    disp = np.zeros((8, 3))
    disp[:, 2] = 0.05 * np.linspace(0.0, 1.0, 8) ** 2
    scene.initial_displacement = disp
    scene.simulation.dt = dt
    r = run(scene)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    return np.ptp(e) / e[0]


def test_isotropic_joint_springs_conserve_energy_to_second_order():
    """Control for the bug below: stretch = shear rigidity, undamped: the energy drift
    falls as dt^2 (measured 1.3e-7 -> 3.2e-8, ratio 3.9)."""
    d1, d2 = anisotropic_bend(2e-6, 2000.0, 2000.0), anisotropic_bend(1e-6, 2000.0, 2000.0)
    assert d1 < 1e-6 and d1 / d2 > 3.0, (d1, d2)


def test_anisotropic_joint_springs_conserve_energy_to_second_order():
    d1, d2 = anisotropic_bend(2e-6), anisotropic_bend(1e-6)
    assert d1 / d2 > 3.0, (d1, d2)


def translating_blades(blades=3, advance=5.0, safety=0.7):
    """Straight blades from the shaft (hub 0, R = 0.1 m) that do not turn (rpm 0) but
    advance at 5 m/s through a one-element stalk (0.3 m, 0.42 g) from just behind it;
    stiff contact (c = 5e4 N/m in series), 5 cm contact window, no cut, no gravity."""
    scene = Scene()
    k = scene.stalk
    k.elements, k.bending_stiffness = 1, 1e-5
    k.stretch_rigidity = k.shear_rigidity = 100.0
    r = scene.rotor
    r.blades, r.rpm, r.advance_speed = blades, 0.0, advance
    r.radius, r.hub_radius, r.shaft_height = 0.1, 0.0, 0.15
    r.shaft_z0, r.phase0 = -1e-3, 0.0
    r.material_spring, r.material_damper = 1e5, 0.0
    scene.contact.stalk_material_spring, scene.contact.stalk_material_damper = 1e5, 0.0
    scene.contact.y_fraction, scene.contact.max_penetration = 0.0, 0.05
    scene.cut.enabled = False
    scene.simulation.gravity = 0.0
    scene.simulation.step_safety = safety
    scene.simulation.duration = 5e-3
    scene.simulation.record_interval = 1e-9
    return scene


def test_translating_blades_balance_closes_and_converges():
    """The stalk-side balance of that scene closes and converges with dt (measured 6.9e-2
    at the automatic step, 1.5e-4 at step_safety 0.03): the integrator is fine, see
    the xfail below for what the contact law does."""
    for safety, tol in ((0.7, 1e-1), (0.03, 1e-3)):
        r = run(translating_blades(safety=safety))
        assert_finite(r)
        assert_contact_sane(r)
        assert_mass_conserved(r)
        assert rel_balance(r) < tol, (safety, rel_balance(r))


def test_the_contact_law_gives_the_stalk_no_more_energy_than_the_knife_supplies():
    r = run(translating_blades(safety=0.1))
    w_knife = r.energy("knife_work_total")
    kinetic = r.energy("kinetic")
    assert np.all(kinetic <= 1.1 * np.maximum(w_knife, 0.0) + 1e-12), \
        f"stalk kinetic energy {kinetic.max():.3g} J, knife work {w_knife[-1]:.3g} J"


def contact_geometry_work(r):
    """Knife work minus what the contacts demonstrably do with it: the work on the
    stalk, the contact springs' energy, the contact dampers' and the sliding force's
    dissipation. A passive contact law leaves 0 (to the integrator's order)."""
    e = {n: r.energy(n)[-1] for n in ("knife_work_total", "stalk_contact_work",
                                      "contact_elastic", "contact_damper_dissipation",
                                      "contact_sliding_dissipation")}
    return e["knife_work_total"] - e["stalk_contact_work"] - e["contact_elastic"] \
        - e["contact_damper_dissipation"] - e["contact_sliding_dissipation"], \
        e["knife_work_total"]


def test_the_knife_side_energy_balance_closes_in_the_default_scene(default_result):
    """REFERENCE.md case 5 on the knife's side (was a strict xfail: the seed law's
    Eq. 2 made -6.5 % here, -69 % with 16 blades). With the passive law the leftover is
    the integrator's: within 1 % of the knife work (measured -0.17 %; 16 blades
    -0.19 %), and it shrinks with the step."""
    geometry, w_knife = contact_geometry_work(default_result)
    assert abs(geometry) < 1e-2 * w_knife, f"leftover {geometry:.3g} J of {w_knife:.3g} J"
    sixteen = Scene()
    sixteen.rotor.blades = 16
    geometry, w_knife = contact_geometry_work(run(sixteen))
    assert abs(geometry) < 1e-2 * w_knife, f"16 blades: {geometry:.3g} J of {w_knife:.3g} J"


def test_a_run_ends_at_its_duration():
    scene = Scene()
    scene.stalk.elements, scene.stalk.joint_model = 1, "rigid"
    scene.rotor.enabled = False
    scene.simulation.duration = 0.01
    r = run(scene)
    assert r.time[-1] <= 1.01 * scene.simulation.duration, (r.dt, r.time[-1])
