"""Shared helpers for the tests: scenes for bending and contact checks, and signal
measurement."""
import numpy as np
import pytest

import stalkdem
from stalkdem import Scene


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
