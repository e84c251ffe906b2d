"""Hard cases of the time stepping: a thousand elements, a stalk at rest that must not
count as unstable, the instability message's suggested step, and a run that ends at
its duration.

Each test states its bound next to the assertion; the common checks (conftest.py:
no NaN/inf, the energy balance, the mass, the segments, cuts as the force says) are
described there."""
import re

import pytest

import stalkdem
from stalkdem import Scene
from stalkdem.timestep import stability_bound
from stalkdem import layout as L

from conftest import (
    run, assert_finite, assert_mass_conserved, assert_segments,
    assert_cuts_as_force_says, rel_balance)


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

# ------------------------------------------------- stability check and its message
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

def test_a_run_ends_at_its_duration():
    scene = Scene()
    scene.stalk.elements, scene.stalk.joint_model = 1, "rigid"
    scene.rotor.enabled = False
    scene.simulation.duration = 0.01
    r = run(scene)
    assert r.time[-1] <= 1.01 * scene.simulation.duration, (r.dt, r.time[-1])
