"""Hard cases of the cut: a cut on a joint that is moving (the broken joint's force, the
balance's order).

Each test states its bound next to the assertion; the common checks (conftest.py:
no NaN/inf, the energy balance, the mass, the segments, cuts as the force says) are
described there."""
import numpy as np

from stalkdem import layout as L

from conftest import (
    run, assert_finite, assert_mass_conserved, assert_segments,
    assert_cuts_as_force_says, rel_balance, knife_scene)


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
