"""REFERENCE.md case 1: the knife at constant speed hitting a free mass through the
series spring and damper, against the closed-form damped oscillator."""
import numpy as np
import pytest

import stalkdem
from stalkdem.analytic import knife_point_mass_contact
from conftest import knife_scene

V0 = 10.0
#: stated tolerance: the force history within 0.5 % of the initial force k*v0
FORCE_TOLERANCE = 5e-3


@pytest.fixture(scope="module", params=["passive", "seed"])
def run(request):
    # one free 0.3 m element hit at its centre: a point mass for z-motion (no lever
    # arm); a step far below the stability bound, so that the contact is resolved;
    # the same closed form for both contact laws (on a flat contact they agree)
    scene = knife_scene(v0=V0, y_hit=0.15, duration=3e-3)
    scene.simulation.dt = 1e-6
    scene.contact.law = request.param
    return stalkdem.simulate(scene, progress=False)


def test_series_constants_are_the_source_partners(run):
    from stalkdem import layout as L
    assert run.model.contact[L.C_SPRING] == pytest.approx(500.0)   # 1000 and 1000 N/m
    assert run.model.contact[L.C_DAMPER] == pytest.approx(0.5)     # 1 and 1 N*s/m


def test_force_at_first_contact_is_k_v0(run):
    f = run.contact_force[:, 0]
    first = np.flatnonzero(run.contact_element[:, 0] >= 0)[0]
    # one step in: k v0 plus the spring's c v0 dt
    expected = 0.5 * V0 + 500.0 * V0 * run.dt
    assert f[first] == pytest.approx(expected, rel=1e-6)
    assert f[first] == pytest.approx(0.5 * V0, rel=2e-3)


def test_force_history_matches_the_closed_form(run):
    m = float(run.model.mass[0])
    ref = knife_point_mass_contact(m, 500.0, 0.5, V0, run.time)
    assert ref["regime"] == "under"
    inside = (run.time > 0) & (run.time < ref["t_separation"])
    err = np.abs(run.contact_force[inside, 0] - ref["force"][inside]).max()
    assert err < FORCE_TOLERANCE * 0.5 * V0
    err_d = np.abs(run.contact_damper_force[inside, 0] - ref["damper"][inside]).max()
    assert err_d < FORCE_TOLERANCE * 0.5 * V0
    # the impulse delivered up to separation is the mass's momentum there
    impulse = np.trapezoid(run.contact_force[inside, 0], run.time[inside])
    assert impulse == pytest.approx(m * ref["xdot"][inside][-1], rel=5e-3)


def test_damper_part_changes_sign_before_separation(run):
    m = float(run.model.mass[0])
    ts = knife_point_mass_contact(m, 500.0, 0.5, V0, np.array([0.0]))["t_separation"]
    inside = (run.time < ts) & (run.contact_element[:, 0] >= 0)
    damper = run.contact_damper_force[inside, 0]
    assert damper[0] > 0 and damper.min() < 0
    # and the total force is still positive where the damper part first turns negative
    k = np.flatnonzero(damper < 0)[0]
    assert run.contact_force[inside, 0][k] > 0
