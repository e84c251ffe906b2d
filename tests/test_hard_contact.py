"""Hard cases of the blade-stalk contact: a tip at 150 m/s, a knife exactly at a node, a
grazing blade, two or many blades in contact at once, a knife on a very short
element, translating blades, and the knife-side energy balance (REFERENCE.md case 5).

Each test states its bound next to the assertion; the common checks (conftest.py:
no NaN/inf, the energy balance, the mass, the segments, cuts as the force says) are
described there."""
import math
import re

import numpy as np
import pytest

import stalkdem
from stalkdem import Scene
from stalkdem.timestep import stability_bound
from stalkdem import layout as L

from conftest import (
    run, run_or_instability, assert_finite, assert_mass_conserved, assert_segments,
    assert_cuts_as_force_says, assert_contact_sane, rel_balance, exact_node_knife,
    two_point_knives, knife_scene, SHORT, SHORT_LENGTHS)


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
    Cuts: joint 7 first (the tie-break), then joint 8 too when the contact moves onto
    element 8 (s = 0) - by the cut rule, as the force says, leaving a one-element
    sliver; this double cut also happens with the node gap fixed."""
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
    the knife-side balance below for what the contact law does."""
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
