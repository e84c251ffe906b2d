"""The passive contact law, contact from both sides, the contact step, both balances.

Each test states its tolerance. The balances:
  stalk side: Result.energy_balance()[1] (W_stalk + W_loads = dKE + dU + D + E_released,
              worst over the run, relative to the energy scale);
  knife side: Result.knife_side_balance()[1] (W_knife minus the work on the stalk, the
              contact springs' energy and the contact dampers' and sliding force's
              dissipation, over W_knife: REFERENCE.md case 5).
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

import stalkdem
from stalkdem import Scene
from stalkdem import defaults, layout as L
from conftest import knife_scene

#: both balances must close to this on the corpus (issue 10)
BALANCE_TOL = 0.01
#: the contact step's accuracy: figures at dt = 'auto' against a quarter of the step
STEP_TOL = 0.01

SEED_REFERENCE = Path(__file__).with_name("data") / "seed_default_summary.json"


def run(scene):
    return stalkdem.simulate(scene, progress=False)


# ------------------------------------------------------------------ the corpus
def _scene(duration, **changes):
    scene = Scene()
    scene.simulation.duration = duration
    for key, value in changes.items():
        section, name = key.split("__")
        setattr(getattr(scene, section), name, value)
    return scene


def exact_node_knife(v0=30.0):
    """A one-point knife at 30 m/s (15 N at first contact) meeting 16 elements of 1/64 m
    exactly at node 8 (y = 0.125, exact in binary), as in the hard cases."""
    scene = knife_scene(v0=v0, y_hit=0.125, length=0.25, elements=16, broken=(),
                        duration=3e-4)
    scene.rotor.radius = scene.rotor.hub_radius = 0.125
    scene.rotor.shaft_height = 0.25
    return scene


def grazing(depth=1e-4):
    """One blade whose tip circle reaches `depth` past the stalk line at node 8, no
    advance: the tip passes the stalk at 80 m/s."""
    scene = _scene(4e-3, stalk__length=0.25, stalk__elements=16, rotor__blades=1,
                   rotor__advance_speed=0.0, rotor__phase0=0.0, rotor__shaft_height=0.125)
    scene.rotor.shaft_z0 = -scene.rotor.radius + depth
    return scene


CORPUS = {
    "default": lambda: _scene(0.03),
    "1000 rpm": lambda: _scene(0.03, rotor__rpm=1000.0),
    "8000 rpm, 2 blades": lambda: _scene(0.012, rotor__rpm=8000.0, rotor__blades=2),
    "1 blade, 8 elements": lambda: _scene(0.03, rotor__blades=1, stalk__elements=8),
    "6 blades": lambda: _scene(0.02, rotor__blades=6),
    "120 elements": lambda: _scene(0.004, stalk__elements=120),
    "cut force 5 N": lambda: _scene(0.02, cut__force=5.0),
    "cut force 30 N": lambda: _scene(0.02, cut__force=30.0),
    "cut disabled": lambda: _scene(0.03, cut__enabled=False),
    "no advance": lambda: _scene(0.02, rotor__advance_speed=0.0, rotor__shaft_z0=-0.19),
    "advance 6 m/s": lambda: _scene(0.02, rotor__advance_speed=6.0),
    "rigid joints, 40 elements": lambda: _scene(0.02, stalk__joint_model="rigid",
                                                stalk__elements=40),
    "knife at a node": exact_node_knife,
    "grazing": grazing,
}


@pytest.fixture(scope="module")
def corpus():
    return {name: run(make()) for name, make in CORPUS.items()}


@pytest.mark.parametrize("name", list(CORPUS))
def test_both_balances_close_to_one_percent_on_the_corpus(corpus, name):
    r = corpus[name]
    assert r.complete
    stalk = r.energy_balance()[1]
    knife = r.knife_side_balance()[1]
    assert stalk < BALANCE_TOL, (name, stalk)
    assert abs(knife) < BALANCE_TOL, (name, knife)
    s = r.summary()
    assert s["knife_side_balance_rel_error"] == knife
    assert math.isclose(math.fsum(p.mass for p in r.pieces()), math.fsum(r.model.mass),
                        rel_tol=1e-14)


def test_the_corpus_cuts_and_contacts(corpus):
    """The corpus is not idle: most scenes cut, every scene has a contact."""
    assert all(np.any(r.contact_element >= 0) for r in corpus.values())
    assert sum(len(r.cuts) > 0 for r in corpus.values()) >= 9
    assert len(corpus["cut disabled"].cuts) == 0


def test_the_seed_law_misses_the_knife_side_balance_as_issue_10_measured():
    """The source's Eq. 2 exactly as written is kept (contact.law = 'seed'): its spring
    acts at the deepest edge point, which slides, so it is not an energy gradient and
    the knife side of the default scene misses by about -6.5 % (measured -6.45 %)."""
    scene = Scene()
    scene.contact.law = "seed"
    knife = run(scene).knife_side_balance()[1]
    assert -0.07 < knife < -0.06


# ------------------------------------------------------------------ the seed law kept
def test_the_seed_law_reproduces_the_source_model_run_before_the_passive_law():
    """contact.law = 'seed' gives the default scene's summary figures of the code before
    the passive law (tests/data/seed_default_summary.json), to 1e-12."""
    ref = json.loads(SEED_REFERENCE.read_text())
    scene = Scene()
    scene.contact.law = "seed"
    s = run(scene).summary()
    for key, want in ref.items():
        if key.startswith("_"):
            continue
        got = s[key]
        if key == "segments":
            assert len(got) == len(want)
            for a, b in zip(got, want):
                for k in b:
                    np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-15,
                                               err_msg=k)
        elif isinstance(want, list):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=0, err_msg=key)
        elif isinstance(want, float):
            assert got == pytest.approx(want, rel=1e-12), key
        else:
            assert got == want, key


def test_the_seed_preset_uses_the_seed_law_and_no_contact_step():
    scene = stalkdem.presets.seed()
    assert scene.contact.law == "seed"
    model = stalkdem.build_model(scene)
    assert model.contact[L.C_LAW] == 0.0 and model.contact[L.C_RESOLVE] == 0.0


# ------------------------------------------------------------------ the contact step
def _at(scene, frac):
    """The scene run at frac times the automatic step and frac times its contact step."""
    if frac != 1.0:
        model = stalkdem.build_model(scene)
        scene.simulation.dt = frac * scene.simulation.step_safety \
            * stalkdem.stability_bound(model).dt_max
        scene.simulation.contact_resolution = frac * defaults.CONTACT_RESOLUTION
    return run(scene)


@pytest.mark.parametrize("cut", [True, False], ids=["default", "cut disabled"])
def test_the_automatic_step_resolves_the_contact(cut):
    """Drive work (and for the default scene the energy per cut and the cut heights) at
    dt = 'auto' within 1 % of their values at a quarter of the step and of the contact
    step (measured: default -0.07 %, heights within 0.39 mm, 0.3 %; cut disabled
    -0.74 %)."""
    def scene():
        s = Scene()
        s.cut.enabled = cut
        return s
    auto, quarter = _at(scene(), 1.0), _at(scene(), 0.25)
    a, q = auto.summary(), quarter.summary()
    assert a["knife_work_J"] == pytest.approx(q["knife_work_J"], rel=STEP_TOL)
    if cut:
        assert a["cut_joints"] == q["cut_joints"]
        assert a["energy_per_cut_J"] == pytest.approx(q["energy_per_cut_J"], rel=STEP_TOL)
        np.testing.assert_allclose(a["cut_heights_m"], q["cut_heights_m"], rtol=STEP_TOL)
    # the contact step is the stated fraction of the radius at the relative speed
    step = np.diff(auto.time)
    v = abs(auto.model.rotor[L.R_OMEGA]) * auto.model.rotor[L.R_RADIUS] \
        + abs(auto.model.rotor[L.R_ADVANCE])
    assert step.min() <= 0.02 * auto.model.radius.min() / v * (1 + 1e-9)
    assert step.max() == pytest.approx(auto.dt, rel=1e-12)


def test_a_fixed_step_loop_is_the_run_with_the_contact_step():
    """stalkdem.step takes the model's contact step near a blade too: a loop to the
    duration is simulate bit for bit."""
    scene = Scene()
    scene.simulation.duration = 2e-3
    model = stalkdem.build_model(scene)
    r = stalkdem.simulate(scene, progress=False, model=model)
    state = stalkdem.initial_state(scene, model)
    while state.time < scene.simulation.duration:
        stalkdem.step(model, state, r.dt, 500, until=scene.simulation.duration)
    assert state.acc[L.A_STEPS] == r.steps
    for name in state._fields:
        assert np.array_equal(getattr(state, name), getattr(r.final, name)), name


# ------------------------------------------------------------------ both sides
KNIFE_TILT_DEG = 45.0       # the translating blade's angle from straight down (degrees)
KNIFE_TILT = math.radians(KNIFE_TILT_DEG)


def _translating_knife(direction):
    """A straight blade (hub 0.1, tip 0.2 m from a shaft 0.3 m up) tilted 45 degrees
    that does not turn and moves at 5 m/s in z toward a 15-element stalk, its hub end
    5 mm away, from -z (direction +1) or +z (-1); no cut, no gravity: a z-mirror pair."""
    scene = Scene()
    ro = scene.rotor
    ro.blades, ro.rpm = 1, 0.0
    ro.phase0 = direction * KNIFE_TILT_DEG      # the scene's unit; the edge leans back
    ro.radius, ro.hub_radius, ro.shaft_height = 0.2, 0.1, 0.3
    ro.advance_speed = 5.0 * direction
    ro.shaft_z0 = -direction * (5e-3 - ro.hub_radius * math.sin(KNIFE_TILT))
    scene.cut.enabled = False
    scene.simulation.gravity = 0.0
    scene.simulation.duration = 0.02
    scene.simulation.frame_interval = 1e-4
    return scene


def _behind_the_edge(r, direction):
    """For each node within the edge's height range, how far it is behind the edge's
    line in the direction of travel (m; negative: ahead of it, as it should be)."""
    nodes = stalkdem.node_positions(r.model, r.final)
    ro = r.scene.rotor
    shaft_z = r.model.rotor[L.R_SHAFT_Z] + r.model.rotor[L.R_ADVANCE] * r.final.time
    lo = ro.shaft_height - ro.radius * math.cos(KNIFE_TILT)
    hi = ro.shaft_height - ro.hub_radius * math.cos(KNIFE_TILT)
    covered = (nodes[:, 1] >= lo) & (nodes[:, 1] <= hi)
    edge_z = shaft_z - direction * (ro.shaft_height - nodes[covered, 1])
    return direction * (edge_z - nodes[covered, 2]), nodes[covered]


def test_a_knife_pushes_the_stalk_alike_from_either_side():
    """The z-mirror image of the scene gives the z-mirror image of the node paths (to
    1e-9 m) and the knife never passes through the stalk: no node the edge covers gets
    behind it by more than the stalk's radius (the contact spring's give)."""
    plus, minus = run(_translating_knife(+1)), run(_translating_knife(-1))
    for k in range(plus.frames.count):
        p = stalkdem.node_positions(plus.model, plus.state_at(k))
        m = stalkdem.node_positions(minus.model, minus.state_at(k))
        np.testing.assert_allclose(p[:, 1], m[:, 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(p[:, 2], -m[:, 2], rtol=0, atol=1e-9)
    for r, direction in ((plus, 1.0), (minus, -1.0)):
        behind, nodes = _behind_the_edge(r, direction)
        assert nodes.shape[0] > 0
        assert behind.max() <= r.model.radius.min()
        assert direction * nodes[:, 2].mean() > 0.02   # it was pushed


def test_the_seed_law_lets_a_knife_from_plus_z_pass_through():
    """What the passive law fixes (issue 10): with the source's one-sided condition 3
    the knife coming from +z passes through the stalk."""
    scene = _translating_knife(-1)
    scene.contact.law = "seed"
    r = run(scene)
    behind, nodes = _behind_the_edge(r, -1.0)
    assert behind.max() > 10 * r.model.radius.min()


# ------------------------------------------------------------------ the summary
def test_the_summary_reports_both_balances_and_the_forces_at_each_cut(corpus):
    r = corpus["default"]
    s = r.summary()
    assert len(s["cut_forces_N"]) == len(s["cut_damper_forces_N"]) == s["cuts"] > 0
    for f, d in zip(s["cut_forces_N"], s["cut_damper_forces_N"]):
        assert abs(f) > r.scene.cut.force
        # the cut-force cliff: the damper alone passes the cutting force at the cut
        assert abs(d) > r.scene.cut.force
    assert s["knife_side_balance_rel_error"] == r.knife_side_balance()[1]


def test_verification_halves_the_step_and_the_contact_step():
    from stalkdem.verify import verify
    scene = Scene()
    scene.simulation.duration = 0.006
    r = run(scene)
    v = verify(scene, r)
    assert v["dt_half_s"] == pytest.approx(r.dt / 2, rel=1e-12)
    assert v["contact_resolution_half"] == pytest.approx(
        v["contact_resolution"] / 2, rel=1e-12)
    f = v["figures"]["knife_work_J"]
    assert f["dt"] == r.summary()["knife_work_J"]
    assert f["relative_change"] == pytest.approx((f["dt"] - f["dt_half"]) / f["dt_half"])
    assert abs(f["relative_change"]) < 0.02
