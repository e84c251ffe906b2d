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
