"""Model and state apart: an immutable model, a complete state, one step.

Every run is a pure function of (scene, initial state): two runs of one scene with one
model give bit-identical results, spring or rigid joints; the model is never written;
a result does not change after it is returned; a run resumed from any saved frame ends
in exactly the uninterrupted run's state; the chunking of the run loop does not matter;
a loop the user owns over ``stalkdem.step`` gives the state ``simulate`` gives.
"""
import functools
import itertools

import numpy as np
import pytest

import stalkdem
from stalkdem import layout as L
from stalkdem import run as run_module


def eighty(joint_model, duration=0.02):
    scene = stalkdem.Scene()
    scene.stalk.elements = 80
    scene.stalk.joint_model = joint_model
    scene.simulation.duration = duration
    scene.simulation.frame_interval = 5e-4
    return scene


@functools.lru_cache(maxsize=None)
def reference(joint_model):
    scene = eighty(joint_model)
    return scene, stalkdem.simulate(scene, progress=False)


def snapshot(result):
    """Every array of a result (records, cut log, frames, model), copied."""
    arrays = {n: np.array(getattr(result, n)) for n in
              ("time", "contact", "acc", "tip", "cuts", "peak_force")}
    arrays.update({f"frames.{n}": np.array(a) for n, a in result.frames._asdict().items()})
    arrays.update({f"model.{n}": np.array(a) for n, a in result.model._asdict().items()})
    return arrays


def assert_same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
        assert a[name].tobytes() == b[name].tobytes(), name


@pytest.mark.parametrize("joint_model", ["spring", "rigid"])
def test_two_runs_with_one_model_are_bit_identical_and_leave_it_unchanged(joint_model):
    scene = eighty(joint_model)
    model = stalkdem.build_model(scene)
    before = {n: np.array(a) for n, a in model._asdict().items()}
    first = stalkdem.simulate(scene, progress=False, model=model)
    kept = snapshot(first)
    second = stalkdem.simulate(scene, progress=False, model=model)
    # the model is unchanged (and cannot be written: its arrays are read-only)
    for name, a in model._asdict().items():
        assert np.asarray(a).tobytes() == before[name].tobytes(), name
        if isinstance(a, np.ndarray):
            assert not a.flags.writeable, name
    with pytest.raises(ValueError):
        model.contact[L.C_MAXPEN] = 1.0
    # the two results are identical, and the first did not change under the second
    assert_same(snapshot(second), kept)
    assert_same(snapshot(first), kept)
    assert first.summary()["cuts"] >= 1   # the scene cuts: contact is exercised


@pytest.mark.parametrize("joint_model", ["spring", "rigid"])
def test_resume_from_frames_is_the_uninterrupted_run(joint_model):
    """From a frame with a blade in contact and two without, every field of the end
    state bit for bit (rigid joints included: the constraint solver's warm start and
    factorisation are part of the state)."""
    scene, r = reference(joint_model)
    touching = [k for k in range(1, r.frames.count - 1)
                if np.any(r.frames.table[k, :, L.CT_ELEMENT] >= 0)]
    others = [k for k in range(1, r.frames.count - 1) if k not in touching]
    assert touching, "the test wants a frame with a blade in contact"
    for k in (touching[0], others[0], others[-1]):
        resumed = stalkdem.simulate(scene, state=r.state_at(k), model=r.model,
                                    progress=False)
        for name in r.final._fields:
            assert np.array_equal(getattr(resumed.final, name),
                                  getattr(r.final, name)), (k, name)
        # after its first record (the frame) it records on the uninterrupted run's steps
        tail = r.time > r.frames.time[k]
        assert np.array_equal(resumed.time[1:], r.time[tail]), k
        assert np.array_equal(resumed.acc[1:], r.acc[tail]), k


def test_chunks_of_the_run_loop_do_not_change_the_run(monkeypatch):
    scene, r = reference("rigid")
    monkeypatch.setattr(run_module, "CHUNK_ELEMENT_STEPS", 7 * 80)   # 7 steps a chunk
    again = stalkdem.simulate(scene, progress=False)
    assert_same(snapshot(again), snapshot(r))


@pytest.mark.parametrize("joint_model", ["spring", "rigid"])
def test_a_user_owned_loop_over_step_is_simulate(joint_model):
    """The README's loop: initial state, then stalkdem.step in pieces up to a time; the
    same state as simulate to that time, bit for bit (contact steps and the last,
    shortened step included)."""
    scene = stalkdem.Scene()
    scene.stalk.joint_model = joint_model
    model = stalkdem.build_model(scene)
    dt = 0.7 * stalkdem.stability_bound(model).dt_max
    scene.simulation.dt = dt
    end = scene.simulation.duration = 800 * dt          # into the first cuts
    state = stalkdem.initial_state(scene, model)
    pieces = itertools.cycle((1, 99, 300, 400))
    while state.time < end:
        stalkdem.step(model, state, dt, next(pieces), until=end)
    r = stalkdem.simulate(scene, progress=False, model=model)
    assert state.time == end
    assert r.steps == state.acc[L.A_STEPS] > 800     # contact steps are shorter than dt
    assert r.summary()["cuts"] >= 1
    for name in state._fields:
        assert np.array_equal(getattr(state, name), getattr(r.final, name)), name


def test_step_reports_a_non_finite_state():
    scene = stalkdem.Scene()
    model = stalkdem.build_model(scene)
    state = stalkdem.initial_state(scene, model)
    state.v[3, 2] = np.inf
    with pytest.raises(stalkdem.InstabilityError, match="non-finite"):
        stalkdem.step(model, state, 1e-6, 5)


def test_frames_are_whole_states_and_the_last_is_the_end():
    _, r = reference("spring")
    assert r.frames._fields == r.final._fields
    assert r.frames.acc[-1, L.A_STEPS] == r.steps
    last = r.state_at(-1)
    for name in last._fields:
        assert np.array_equal(getattr(last, name), getattr(r.final, name)), name
    with pytest.raises(IndexError, match="out of range"):
        r.state_at(r.frames.count)
