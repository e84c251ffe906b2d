"""The scene file: template round trip and refusal of bad keys."""
import tomllib

import pytest

import stalkdem
from stalkdem import Scene, SceneError, presets
from stalkdem.scene import from_dict, to_toml


def test_template_round_trips_to_the_default_scene():
    text = to_toml(Scene())
    assert from_dict(tomllib.loads(text)) == Scene()
    # every key is commented with a unit in brackets
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if " = " in line and not line.startswith("#"):
            assert lines[i - 1].startswith("# ") and lines[i - 1].endswith("]"), line


def test_seed_preset_has_the_source_joint_constants():
    scene = presets.seed()
    assert scene.stalk.elements == 15 and scene.stalk.base_joint == "per_joint"
    from stalkdem import build_model
    m = build_model(scene)
    assert m.k_b == pytest.approx(0.0899544, rel=1e-5)          # 1.57e-3 N*m/deg
    assert m.c_b == pytest.approx(1.20093e-5, rel=1e-5)         # 20.96e-8 N*m/(deg/s)
    assert m.k_n == pytest.approx(1e5) and m.k_s == pytest.approx(1e5)


@pytest.mark.parametrize("doc, key, allowed", [
    ({"stalk": {"elementz": 3}}, "stalk.elementz", "a key of [stalk]"),
    ({"stalk": {"elements": 2.5}}, "stalk.elements", "an integer"),
    ({"stalk": {"elements": 0}}, "stalk.elements", "[1, 100000]"),
    ({"rotor": {"rpm": "fast"}}, "rotor.rpm", "a number"),
    ({"rotor": {"rotation": "left"}}, "rotor.rotation", "one of"),
    ({"simulation": {"dt": -1.0}}, "simulation.dt", "[1e-15, 1] s"),
    ({"simulation": {"dt": "soon"}}, "simulation.dt", "'auto'"),
    ({"cut": {"enabled": 1}}, "cut.enabled", "true or false"),
    ({"blades": {"n": 3}}, "blades", "a section among"),
    ({"rotor": {"hub_radius": 0.5}}, "rotor.hub_radius", "rotor.radius"),
])
def test_bad_keys_are_refused_with_key_value_and_allowed(doc, key, allowed):
    with pytest.raises(SceneError) as err:
        from_dict(doc)
    msg = str(err.value)
    assert err.value.key == key and f"'{key}'" in msg and allowed in msg


def test_numpy_scalars_are_numbers():
    import numpy as np
    scene = Scene()
    scene.stalk.elements = np.int64(12)
    scene.rotor.rpm = np.float32(3000.0)
    scene.rotor.blades = np.int32(2)
    scene.cut.enabled = np.bool_(False)
    scene.validated()
    assert type(scene.stalk.elements) is int and scene.stalk.elements == 12
    assert type(scene.rotor.rpm) is float and scene.rotor.rpm == 3000.0
    assert scene.cut.enabled is False
    scene.stalk.elements = np.float64(12.0)      # a real where an integer is wanted
    with pytest.raises(SceneError, match="an integer in"):
        scene.validated()


def test_sections_refuse_unknown_attributes():
    scene = Scene()
    with pytest.raises(AttributeError, match="did you mean 'length'"):
        scene.stalk.lenght = 0.5
    with pytest.raises(AttributeError, match="no key 'durtion'"):
        scene.simulation.durtion = 1.0
    with pytest.raises(AttributeError):
        scene.stalks = None
    assert scene == Scene()


@pytest.mark.parametrize("doc, text", [
    ({"stalk": {"length": float("nan")}}, "= nan is not allowed: a finite number in "
                                          "[0.001, 10] m"),
    ({"simulation": {"step_safety": float("inf")}},
     "= inf is not allowed: a finite dimensionless number in [0.001, 1]"),
    ({"contact": {"y_fraction": "a"}}, 'a dimensionless number in [0, 10]'),
    ({"cut": {"enabled": "True"}}, '= "True" is not allowed: true or false'),
    ({"rotor": {"blades": True}}, "= true is not allowed: an integer in [1, 64]"),
    ({"stalk": {"length": 1e-300}}, "(a shorter stalk's elements would need steps too "
                                    "short for any run)"),
    ({"simulation": {"dt": 1e-300}}, "(a shorter step cannot finish a run)"),
    ({"stalk": {"outer_radius": 1e-300}}, "a number in [0.0001, 0.1] m"),
    ({"stalk": {"mass_per_length": 1e-300}}, "[1e-06, 100] kg/m"),
])
def test_messages_give_the_range_in_toml_form(doc, text):
    with pytest.raises(SceneError) as err:
        from_dict(doc)
    assert text in str(err.value)
    assert "a number in -" not in str(err.value) and "True" not in text[:0]


def test_long_and_odd_values_are_shown_cut_and_in_toml_form():
    import datetime
    from stalkdem.scene import MAX_SHOWN_CHARS
    with pytest.raises(SceneError) as err:
        from_dict({"rotor": {"rotation": "x" * 1_000_000}})
    msg = str(err.value)
    assert len(msg) < 300 and "(1000002 characters)" in msg
    when = datetime.datetime(1979, 5, 27, 7, 32, tzinfo=datetime.timezone.utc)
    with pytest.raises(SceneError) as err:
        from_dict({"stalk": {"length": when}})
    assert "= 1979-05-27T07:32:00+00:00 is not allowed" in str(err.value)
    with pytest.raises(SceneError) as err:
        from_dict({"stalk": {"length": list(range(10 ** 6))}})
    assert len(str(err.value)) < 100 + 2 * MAX_SHOWN_CHARS


@pytest.mark.parametrize("data, key, text", [
    (b"[stalk\nelements = 3\n", None, "not valid TOML: line 1, column 7: expected ']'"),
    (b"[stalk]\nelements = 3\n  elements = 4\n", "stalk.elements",
     "not valid TOML: line 3, column 15: key 'stalk.elements' is given twice"),
    (b"[rotor]\nrpm = 1.0\n[stalk]\n[rotor]\n", "rotor",
     "line 4, column 7: table [rotor] is declared twice"),
    (b"[cut]\nforce = 1.0\n[[cut]]\nforce = 2.0\n", "cut",
     "line 3, column 6: [[cut]] makes an array of tables; [cut] is one table"),
    (b"[stalk]\nelements = = 3\n", "stalk.elements", "invalid value (key "
                                                     "'stalk.elements')"),
    (b"[stalk]\nelements = [1,\n", None, "not valid TOML: at the end of the file"),
    (b"# r\xe9glage\n", None, "is not UTF-8 text: byte 0xe9 at line 1, column 4"),
    (b"\x00\x01\x02", None, "is not a text file (a NUL byte at line 1, column 1)"),
])
def test_unreadable_scene_files_are_refused_saying_where(tmp_path, data, key, text):
    from stalkdem.scene import load_scene
    path = tmp_path / "scene.toml"
    path.write_bytes(data)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert text in str(err.value) and str(path) in str(err.value)
    assert err.value.key == (key or str(path))


def test_array_of_tables_alone_and_missing_file(tmp_path):
    from stalkdem.scene import load_scene
    path = tmp_path / "scene.toml"
    path.write_bytes(b"[[cut]]\nforce = 3.0\n")
    with pytest.raises(SceneError, match=r"not an array of tables \[\[cut\]\]"):
        load_scene(path)
    with pytest.raises(SceneError, match="cannot read scene file .*: No such file"):
        load_scene(tmp_path / "missing.toml")
    path.write_bytes(b"\xef\xbb\xbf[stalk]\nelements = 4\n")    # UTF-8 with a BOM
    assert load_scene(path).stalk.elements == 4


# ---------------------------------------------------------------- stalkdem/limits.py
MACHINE_GIB = 2


def _short(**changes):
    scene = Scene()
    scene.simulation.duration = 2e-3
    for key, value in changes.items():
        section, name = key.split("__")
        setattr(getattr(scene, section), name, value)
    return scene


@pytest.mark.parametrize("changes, key, text", [
    # (a long run's records and frames are thinned to defaults.MAX_RECORDS and
    # MAX_FRAME_BYTES: 1000 s keeps about 0.6 GB, more than half of a 2 GiB machine)
    (dict(simulation__duration=1e3), "simulation.record_interval",
     "GiB of memory, more than"),
    (dict(stalk__elements=100_000), "stalk.elements", "use fewer stalk.elements"),
    (dict(simulation__dt=1e-15), "simulation.dt", "give a longer simulation.dt"),
    (dict(stalk__elements=60, simulation__duration=1e4), "simulation.duration",
     "shorten simulation.duration (the step is set by the joint springs)"),
    (dict(stalk__stretch_rigidity=1e12, simulation__duration=10.0),
     "stalk.stretch_rigidity", "set by the joint springs"),
])
def test_runs_that_cannot_work_are_refused_before_running(changes, key, text,
                                                         monkeypatch):
    """The step count, run time and memory of a run are checked before anything is
    allocated; the refusal names the key that lowers the cost and says how much (on a
    machine of MACHINE_GIB, so that the answer does not depend on this one's)."""
    import stalkdem
    from stalkdem import limits
    monkeypatch.setattr(limits, "machine_memory", lambda: MACHINE_GIB * 2 ** 30)
    with pytest.raises(SceneError) as err:
        stalkdem.simulate(_short(**changes), progress=False)
    msg = str(err.value)
    assert err.value.key == key and f"'{key}'" in msg and text in msg, msg
    assert "cannot run" in msg
    if "memory" in text:
        need = float(msg.split("about ")[1].split(" GiB")[0])
        assert need > limits.MEMORY_FRACTION * limits.machine_memory() / 2 ** 30
    if "elements" in key:
        assert "element-steps" in msg and "stalkdem.limits.MAX_ELEMENT_STEPS" in msg


def test_long_runs_keep_their_records_and_frames_bounded():
    """A run whose record or frame interval would keep more than defaults.MAX_RECORDS
    records or MAX_FRAME_BYTES of frames records and saves at a wider interval, and
    says so in its notes (the figures are the same: records and frames do not touch the
    state)."""
    from stalkdem import defaults, run
    scene = _short(simulation__frame_interval=1e-9, simulation__record_interval=1e-12)
    model = stalkdem.build_model(scene)
    state = stalkdem.initial_state(scene, model)
    old = defaults.MAX_RECORDS
    defaults.MAX_RECORDS = 50
    try:
        plan = run.plan_run(scene, model, state)
        r = stalkdem.simulate(scene, progress=False, model=model)
    finally:
        defaults.MAX_RECORDS = old
    assert plan.records <= 53 and plan.record_every > 1
    assert any("simulation.record_interval" in n for n in plan.notes)
    # the contact steps make more steps than planned: the records are thinned further
    assert r.notes[:len(plan.notes)] == list(plan.notes)
    assert r.time.size <= max(plan.records, 50) + 1
    assert len(r.notes) == len(plan.notes) + 1 and "thinned" in r.notes[-1]
    thin = _short()
    full = stalkdem.simulate(thin, progress=False)
    assert r.final.c.tobytes() == full.final.c.tobytes()


def test_limits_count_what_simulate_allocates():
    """check_feasible's memory estimate is the records and frames a run allocates."""
    import numpy as np
    import stalkdem
    from stalkdem import layout as L, limits
    r = stalkdem.simulate(_short(), progress=False)
    m = r.model
    rec = r.time.nbytes + r.contact.nbytes + r.acc.nbytes + r.tip.nbytes
    fr = sum(a.nbytes for a in r.frames)        # frames are whole states
    assert rec == r.time.size * limits.record_bytes(m)
    assert fr == r.frames.count * limits.frame_bytes(m)
    assert limits.record_bytes(m) == 8 * (1 + m.blades * L.CT_SIZE + L.ACC_SIZE + 3)
    assert np.isfinite(limits.machine_memory()) and limits.machine_memory() > 2 ** 28
