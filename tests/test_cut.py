"""The cut rule: only above the cutting force, only at the joint below the contact,
and the pieces carry exactly the stalk's mass."""
import math

import numpy as np
import pytest

import stalkdem
from stalkdem import layout as L
from conftest import knife_scene


def knife_into_standing_stalk(v0, y_hit=0.105, cut_force=10.0):
    # 15 elements of 2 cm standing on the clamp; the one-point knife meets element 5
    # (y in [0.10, 0.12]) at its first step, where the force is about k*v0 = 0.5*v0
    scene = knife_scene(v0=v0, y_hit=y_hit, elements=15, broken=(), duration=2e-4)
    scene.cut.force = cut_force
    return stalkdem.simulate(scene, progress=False)


def test_no_cut_below_the_cutting_force():
    r = knife_into_standing_stalk(v0=15.0)            # k v0 = 7.5 N < 10 N
    assert 0 < r.peak_force.max() < 10.0
    assert r.final.intact.all() and len(r.cuts) == 0 and r.segments == []


def test_cut_above_the_cutting_force_breaks_the_joint_below_the_contact():
    r = knife_into_standing_stalk(v0=30.0)            # k v0 = 15 N > 10 N
    assert len(r.cuts) >= 1
    first = r.cuts[0]
    assert first[L.CUT_JOINT] == 5                     # joint 5 is below element 5
    assert abs(first[L.CUT_FORCE]) > 10.0
    # the contact that cut was on element 5, and before the cut it was below 10 N never
    assert not r.final.intact[5]
    # the segment is element 5 and all above it, until something else breaks
    segs = r.segments
    assert segs and segs[-1].last == 14 and segs[0].first >= 5


def test_a_cut_breaks_only_that_joint_at_that_step():
    r = knife_into_standing_stalk(v0=30.0)
    t_first = r.cuts[0][L.CUT_TIME]
    same_step = r.cuts[np.isclose(r.cuts[:, L.CUT_TIME], t_first)]
    assert len(same_step) == 1


def test_pieces_carry_exactly_the_stalk_mass(default_result):
    r = default_result
    pieces = r.pieces()
    assert len(pieces) == r.summary()["cuts"] + 1
    total = math.fsum(p.mass for p in pieces)
    assert total == pytest.approx(math.fsum(r.model.mass), rel=1e-15, abs=0)
    assert math.fsum(p.length for p in pieces) == pytest.approx(0.3, rel=1e-14)
    # momentum of the pieces is the momentum of the elements
    p_el = (r.model.mass[:, None] * r.final.v).sum(0)
    p_pc = sum(p.mass * p.velocity for p in pieces)
    np.testing.assert_allclose(p_pc, p_el, rtol=1e-12, atol=1e-18)


def test_each_blade_cuts_at_most_once_per_pass(default_result):
    """The default rule: after its cut a blade cuts again only half a revolution later,
    and in the default scene every pass after the first few cuts once."""
    r = default_result
    omega = abs(r.model.rotor[L.R_OMEGA])
    assert len(r.cuts) >= 6
    for b in range(r.model.blades):
        t = np.sort(r.cuts[r.cuts[:, L.CUT_BLADE] == b, L.CUT_TIME])
        assert np.all(np.diff(t) >= math.pi / omega), (b, t)


def test_cutting_at_every_contact_cuts_the_freed_piece_again():
    """cut.once_per_pass = false: the blade goes on cutting the piece it pushes."""
    s = stalkdem.Scene()
    s.stalk.elements, s.stalk.joint_model = 60, "rigid"
    s.simulation.duration = 0.02
    s.cut.once_per_pass = False
    r = stalkdem.simulate(s, progress=False)
    omega = abs(r.model.rotor[L.R_OMEGA])
    again = [b for b in range(r.model.blades)
             if np.any(np.diff(np.sort(r.cuts[r.cuts[:, L.CUT_BLADE] == b, L.CUT_TIME]))
                       < math.pi / omega)]
    assert again, r.cuts


def test_cuts_converge_under_refinement():
    """Cutting once per pass, halving the element length leaves every pass's cut where
    it was: the same passes (within a step), heights within the coarser element length
    (the cut is at the joint below the contact), forces within 2 %. Measured at 40 and
    80 elements: heights within 0.3 mm, forces within 0.4 %."""
    runs = {}
    for n in (40, 80):
        s = stalkdem.Scene()
        s.stalk.elements, s.stalk.joint_model = n, "rigid"
        runs[n] = stalkdem.simulate(s, progress=False)
    a, b = runs[40].cuts, runs[80].cuts
    assert len(a) >= 10 and len(b) >= len(a)
    k = len(a)
    np.testing.assert_allclose(a[:, L.CUT_TIME], b[:k, L.CUT_TIME], rtol=0,
                               atol=2 * runs[40].dt)
    np.testing.assert_allclose(a[:, L.CUT_Y], b[:k, L.CUT_Y], rtol=0, atol=0.3 / 40)
    np.testing.assert_allclose(a[:, L.CUT_FORCE], b[:k, L.CUT_FORCE], rtol=0.02)
