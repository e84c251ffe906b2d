"""The crop (stalkdem.crop): independent stalks in their own frames, their draws, the
crop's answers and files. Small crops of default stalks (about 0.1 s a stalk)."""
import copy
import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stalkdem
from stalkdem import Scene, SceneError, crop
from stalkdem import layout as L
from stalkdem.units import rad_to_deg, rpm_to_rad_per_s

ROOT = Path(__file__).resolve().parents[1]


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b)) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))


# ------------------------------------------------------------------ identical stalks
def identical_scene() -> Scene:
    """Four identical stalks (no scatter) in two drill rows, each row under its own knife
    row, one blade revolution's advance apart along z: every stalk meets its knife row
    at the same blade phase."""
    s = Scene()
    rev = s.rotor.advance_speed * 60.0 / s.rotor.rpm      # advance per revolution
    c = s.crop
    c.stalks, c.width, c.length, c.density = 4, 2 * rev, 2 * rev, "auto"
    c.knife_rows, c.knife_row_phase = 2, 360.0
    c.bending_stiffness_cov = c.bending_damping_cov = 0.0
    return s


@pytest.fixture(scope="module")
def identical():
    s = identical_scene()
    return s, crop.run_crop(s, progress=False, workers=1)


@pytest.fixture(scope="module")
def single(identical):
    """The single-stalk run the crop's stalks should each give, built from the crop's
    geometry by hand: the shaft START_CLEARANCE beyond the blade circle's reach, the
    blade phase the rotor has at that crop time (rounded as documented), run to the time
    the stalks' windows ended (on a whole step of theirs)."""
    s, cr = identical
    ro = s.rotor
    ref = Scene()
    ref.rotor.shaft_z0 = -(ro.radius + crop.START_CLEARANCE)
    rev = ro.advance_speed * 60.0 / ro.rpm
    z0 = 0.5 * rev                           # the first stalk of a drill row: half a gap
    t0 = (z0 + ref.rotor.shaft_z0 - ro.shaft_z0) / ro.advance_speed
    ref.rotor.phase0 = round((ro.phase0 + rad_to_deg(-rpm_to_rad_per_s(ro.rpm) * t0))
                             % 360.0, crop.PHASE_DECIMALS)
    r0 = cr.results[0]
    ref.simulation.duration = float(r0.final.time)
    ref.simulation.record_interval = s.crop.power_interval
    return stalkdem.simulate(ref, progress=False)


def test_identical_stalks_each_give_the_single_stalk_result(identical, single):
    s, cr = identical
    assert cr.draw.row.tolist() == [0, 1, 0, 1]       # each drill row under its knife row
    assert single.cuts.shape[0] >= 5                  # the stalk is chopped
    for i, r in enumerate(cr.results):
        assert r.steps == single.steps
        for k in ("c", "t", "v", "w"):
            assert rel_err(getattr(r.final, k), getattr(single.final, k)) <= 1e-12, (i, k)
        assert np.array_equal(r.final.intact, single.final.intact)
        assert rel_err(r.cuts, single.cuts) <= 1e-12, i
        assert r.knife_work == pytest.approx(single.knife_work, rel=1e-12)
        assert rel_err(r.peak_force, single.peak_force) <= 1e-12
        got, want = cr.outcomes[i].segments, [p for p in single.segments]
        assert got.shape[0] == len(want)
        for row, p in zip(got, want):
            assert rel_err(row[5:8], p.com) <= 1e-12 and rel_err(row[8:11], p.velocity) <= 1e-12
    summ = cr.summary()
    mass = float(single.model.mass.sum())
    assert summ["specific_energy_J_kg"] == pytest.approx(single.knife_work / mass, rel=1e-12)
    assert summ["cuts_per_stalk"]["min"] == summ["cuts_per_stalk"]["max"] == single.cuts.shape[0]


def test_stalk_frames_origins_and_times(identical):
    """Each stalk's Result says where its frame is: origin at its clamp, time_origin the
    crop time of its window's start (the shaft then START_CLEARANCE before the blade
    circle reaches the stalk); the segments table is in the world frame."""
    s, cr = identical
    ro = s.rotor
    cols, rows = cr.segment_table()
    for i, r in enumerate(cr.results):
        x, z = cr.draw.x[i], cr.draw.z[i]
        assert r.origin.tolist() == [x, 0.0, z]
        shaft_world = ro.shaft_z0 + ro.advance_speed * r.time_origin
        assert shaft_world == pytest.approx(z - ro.radius - crop.START_CLEARANCE, abs=1e-15)
        mine = rows[rows[:, 0] == i]
        local = cr.outcomes[i].segments
        assert np.allclose(mine[:, cols.index("com_x_m")], local[:, 5] + x, rtol=0, atol=1e-15)
        assert np.allclose(mine[:, cols.index("com_z_m")], local[:, 7] + z, rtol=0, atol=1e-15)
        assert np.all(mine[:, cols.index("release_time_s")]
                      <= mine[:, cols.index("state_time_s")])


# ------------------------------------------------------------------ draws
def _lognormal_cov_se(c, n):
    """Standard error of the sample CoV of n lognormal values with CoV c (delta method
    on the sample mean and variance, with the lognormal's central moments)."""
    w = 1.0 + c * c
    mu3 = c ** 4 * (w + 2.0)
    mu4 = c ** 4 * (w ** 4 + 2 * w ** 3 + 3 * w ** 2 - 3.0)
    return math.sqrt((c ** 4 + (mu4 - c ** 4) / (4 * c * c) - mu3) / n)


@pytest.mark.parametrize("field, cov_key", [("bending_scale", "bending_stiffness_cov"),
                                            ("damping_scale", "bending_damping_cov")])
def test_ten_thousand_drawn_joint_factors_have_the_requested_mean_and_cov(field, cov_key):
    s = Scene()
    s.stalk.elements = 10
    s.crop.stalks = 1000
    d = crop.draw(s)
    x = getattr(d, field).ravel()
    assert x.size == 10_000 and np.all(x > 0)
    c = getattr(s.crop, cov_key)
    assert c in (0.41, 0.21)                      # the source's CoVs are the defaults
    n = x.size
    assert abs(x.mean() - 1.0) <= 3 * c / math.sqrt(n)
    assert abs(x.std(ddof=1) / x.mean() - c) <= 3 * _lognormal_cov_se(c, n)
    # the model carries them: each joint's spring / damper is the nominal one times its
    # factor
    nominal = stalkdem.build_model(crop.stalk_scene(s, d, 7))
    m = crop.stalk_model(s, d, 7)
    k, nom = (m.k_b, nominal.k_b) if field == "bending_scale" else (m.c_b, nominal.c_b)
    assert np.allclose(k, nom * getattr(d, field)[7], rtol=1e-15, atol=0)


def test_joint_correlation_and_stalk_properties():
    s = Scene()
    s.crop.stalks = 2000
    s.crop.length_cov = 0.1
    s.crop.joint_correlation = 0.5
    d = crop.draw(s)
    lg = np.log(d.bending_scale)
    r = np.corrcoef(lg[:, 3], lg[:, 4])[0, 1]
    n = s.crop.stalks
    assert abs(r - 0.5) <= 3 * (1 - 0.25) / math.sqrt(n)
    assert abs(d.length.mean() / s.stalk.length - 1.0) <= 3 * 0.1 / math.sqrt(n)
    s.crop.joint_correlation = 1.0
    one = crop.draw(s).bending_scale
    assert np.all(one == one[:, :1])              # one factor per stalk
    # draws come from separate streams: the length scatter leaves the joints as they were
    s.crop.joint_correlation = 0.5
    s.crop.length_cov = 0.3
    assert np.array_equal(crop.draw(s).bending_scale, d.bending_scale)


def test_knife_rows_phases_and_regular_layout():
    """Three knife rows with the default helical offset 360 / (blades * rows) = 40 deg:
    a stalk is struck by the row whose band holds its x, with that row's blade phase at
    its window's start."""
    s = Scene()
    c = s.crop
    c.stalks, c.width, c.knife_rows = 30, 0.3, 3
    d = crop.draw(s)
    st = crop.strip(s)
    assert st.row_phase == 40.0 and st.row_spacing == pytest.approx(0.1)
    assert st.length == pytest.approx(30 / (500.0 * 0.3), rel=1e-15)
    bands = np.floor((d.x + 0.15) / 0.1)
    assert np.array_equal(d.row, bands.astype(int))
    assert set(d.row.tolist()) == {0, 1, 2}
    ro = s.rotor
    omega_deg = -ro.rpm * 6.0                       # bottom_forward: negative about +x
    want = np.mod(np.round(np.mod(ro.phase0 + 40.0 * d.row + omega_deg * d.time_origin,
                                  360.0), 9), 360.0)
    assert np.allclose(d.phase0, want, rtol=0, atol=1e-8)
    # regular: equal spacing along each drill row, the strip filled
    for x in np.unique(d.x):
        zz = np.sort(d.z[d.x == x])
        assert np.allclose(np.diff(zz), zz[0] * 2, rtol=1e-12)
    assert np.all((d.z > 0) & (d.z < st.length)) and np.all(np.abs(d.x) < 0.15)


def test_flight_check_agrees_with_a_dense_sampling_of_the_flight():
    """The free-flight reach check (minimum of the quartic distance) against the
    distance sampled every 20 us over 6 s (a piece thrown up at 20 m/s is back after
    4.1 s; then gravity takes it far below), on random flights relative to the shaft:
    pieces flying off, falling through the blade circle, or thrown up and coming back."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 6.0, 2e-5)
    checked = 0
    for _ in range(300):
        d0 = rng.uniform(-0.6, 0.6, 2)
        u = rng.uniform(-20.0, 20.0, 2)
        g = -9.81 if rng.random() < 0.8 else 0.0
        reach = rng.uniform(0.15, 0.35)
        y = d0[0] + u[0] * t + 0.5 * g * t * t
        z = d0[1] + u[1] * t
        dmin = np.sqrt(y * y + z * z).min()
        if abs(dmin - reach) < 1e-3:
            continue                      # too close to call with the sampling
        assert crop._flight_clear(d0[0], d0[1], u[0], u[1], g, reach) == (dmin > reach)
        checked += 1
    assert checked > 250


@pytest.mark.parametrize("crop_keys, rotor_keys, key", [
    ({"length": 1.0}, {}, "crop.length"),                     # both length and density
    ({"density": "auto"}, {}, "crop.length"),                 # neither
    ({"knife_row_spacing": 0.01}, {}, "crop.knife_row_spacing"),
    ({}, {"advance_speed": 0.0}, "rotor.advance_speed"),
    ({"layout": "hexagonal"}, {}, "crop.layout"),
    ({"bending_stiffness_cov": -0.1}, {}, "crop.bending_stiffness_cov"),
    ({"knife_row_phase": "helix"}, {}, "crop.knife_row_phase"),
])
def test_bad_crop_keys_are_refused_naming_the_key(crop_keys, rotor_keys, key):
    from stalkdem.scene import from_dict
    doc = {"crop": {"stalks": 5, **crop_keys}}
    if rotor_keys:
        doc["rotor"] = rotor_keys
    with pytest.raises(SceneError) as exc:
        from_dict(doc)
    assert exc.value.key == key


# ------------------------------------------------------------------ a scattered crop
def scattered_scene(seed=0) -> Scene:
    s = Scene()
    c = s.crop
    c.stalks, c.seed = 6, seed
    c.length_cov, c.mass_per_length_cov = 0.1, 0.2    # the source's joint scatter too
    return s


@pytest.fixture(scope="module")
def scattered():
    return {"one": crop.run_crop(scattered_scene(0), progress=False, workers=1),
            "two": crop.run_crop(scattered_scene(0), progress=False, workers=2),
            "other": crop.run_crop(scattered_scene(1), progress=False, workers=2)}


def _summary_without_timing(cr):
    s = cr.summary()
    for k in ("wall_time_s", "workers"):
        s.pop(k)
    return s


def test_one_and_two_workers_and_the_same_seed_give_identical_runs(scattered):
    a, b = scattered["one"], scattered["two"]
    assert b.workers == 2
    for name in ("x", "z", "length", "mass_per_length", "bending_scale", "damping_scale",
                 "time_origin", "phase0"):
        assert np.array_equal(getattr(a.draw, name), getattr(b.draw, name)), name
    for ra, rb in zip(a.results, b.results):
        for k in ("c", "t", "v", "w", "intact", "acc", "cuts", "peak"):
            assert np.array_equal(getattr(ra.final, k), getattr(rb.final, k)), k
        assert np.array_equal(ra.acc, rb.acc) and np.array_equal(ra.time, rb.time)
    assert _summary_without_timing(a) == _summary_without_timing(b)


def test_another_seed_gives_another_crop(scattered):
    a, c = scattered["one"], scattered["other"]
    assert not np.array_equal(a.draw.bending_scale, c.draw.bending_scale)
    assert not np.array_equal(a.draw.length, c.draw.length)
    assert not np.array_equal(a.drive_work, c.drive_work)


def test_throughput_is_density_width_speed_mean_mass_for_a_regular_crop(scattered):
    cr = scattered["one"]
    s = cr.summary()
    sc = cr.scene
    mean_mass = float(np.mean([r.model.mass.sum() for r in cr.results]))
    assert mean_mass != pytest.approx(sc.stalk.mass_per_length * sc.stalk.length, rel=1e-3)
    want = sc.crop.density * sc.crop.width * sc.rotor.advance_speed * mean_mass
    assert s["throughput_kg_s"] == pytest.approx(want, rel=1e-14)
    assert s["throughput_t_h"] == pytest.approx(3.6 * want, rel=1e-14)
    assert s["mean_power_W"] == pytest.approx(s["specific_energy_J_kg"] * want, rel=1e-14)


def test_rotor_energy_is_the_sum_of_the_stalks_drive_works(scattered):
    cr = scattered["one"]
    s = cr.summary()
    works = sum(r.knife_work for r in cr.results)
    assert works > 0
    assert s["drive_work_J"] == pytest.approx(works, rel=1e-12)
    t, p = cr.power()
    assert float(p.sum() * cr.scene.crop.power_interval) == pytest.approx(works, rel=1e-12)
    assert s["peak_power_W"] == p.max() > s["mean_power_W"]
    # the power of each stalk sits at its crop time: no power before the first window
    assert np.all(p[t + cr.scene.crop.power_interval <= cr.draw.time_origin.min()] == 0)


def test_windows_end_out_of_the_rotors_reach(scattered):
    """Running a stalk on past its window changes nothing the rotor does: no cut, no
    drive work (the reach check was right)."""
    cr = scattered["one"]
    assert cr.summary()["stalks_in_reach_at_end"] == 0
    i = 2
    r = cr.results[i]
    assert r.cuts.shape[0] >= 3 and r.cuts[-1, L.CUT_TIME] < r.final.time
    scene = copy.deepcopy(r.scene)
    scene.simulation.duration = r.final.time + 0.03
    more = stalkdem.simulate(scene, state=r.final, model=r.model, progress=False)
    assert more.cuts.shape[0] == r.cuts.shape[0]
    assert more.knife_work == r.knife_work
    assert np.all(more.contact[:, :, L.CT_ELEMENT] < 0)


def test_result_origin_round_trips_through_hdf5(identical, tmp_path):
    from exporters import hdf5
    r = identical[1].results[3]
    back = hdf5.read_result(hdf5.write_result(r, tmp_path))
    assert back.origin.tolist() == r.origin.tolist() and back.time_origin == r.time_origin
    assert stalkdem.load(tmp_path / "result.h5").time_origin == r.time_origin


# ------------------------------------------------------------------ stalkdem run
def test_stalkdem_run_writes_the_crops_files(tmp_path):
    scene = tmp_path / "crop.toml"
    scene.write_text('[crop]\nstalks = 3\nlayout = "random"\nseed = 7\n'
                     "mass_per_length_cov = 0.1\n")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "stalkdem.cli", "run", str(scene), "-q",
                        "-o", str(out)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 0, p.stderr[-3000:]
    for name in ("summary.json", "segments.csv", "power.png", "chop_length.png",
                 "result.h5"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    for key in ("stalks", "throughput_kg_s", "throughput_t_h", "specific_energy_J_kg",
                "specific_energy_kWh_t", "mean_power_W", "peak_power_W",
                "theoretical_length_of_cut_m"):
        assert isinstance(s[key], (int, float)), key
    assert s["stalks"] == 3 and set(s["cuts_per_stalk"]) == {"mean", "min", "max"}
    assert set(s["chop_length_m"]) == {"mean", "p10", "p50", "p90"}
    assert set(s["stubble_height_m"]) == {"mean", "p10", "p90"}
    assert s["theoretical_length_of_cut_m"] == pytest.approx(2.7 / (3800 / 60 * 3))
    with open(out / "segments.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == s["segments"] > 0
    assert {int(r["stalk"]) for r in rows} <= {0, 1, 2}
    # the drawn values are in result.h5, as drawn
    f = crop.load_crop(out)
    d = crop.draw(stalkdem.load_scene(scene))
    for name in ("x", "z", "row", "length", "mass_per_length", "bending_scale",
                 "damping_scale", "time_origin", "phase0"):
        assert np.array_equal(getattr(f.draw, name), getattr(d, name)), name
    assert f.summary["drive_work_J"] == s["drive_work_J"]
    assert f.segments.shape == (len(rows), len(f.segment_columns))
    assert f.power.sum() * f.summary["power_interval_s"] == pytest.approx(
        s["drive_work_J"], rel=1e-12)
    with pytest.raises(Exception, match="stalkdem-crop"):
        stalkdem.load(out / "result.h5")
    # a crop's folder is a stalkdem run's: the same command replaces it, as a whole
    (out / "segments.csv").write_text("stale\n")
    p = subprocess.run([sys.executable, "-m", "stalkdem.cli", "run", str(scene), "-q",
                        "-o", str(out)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 0, p.stderr[-3000:]
    with open(out / "segments.csv") as fh:
        assert list(csv.DictReader(fh)) == rows     # the same run again, not "stale"


def test_quick_crop_benchmark_writes_its_table(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "crop.py"), "--quick",
                        "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    md = (tmp_path / "crop.md").read_text()
    assert "| 8 | 2 |" in md and "| 8 | 1 |" in md and "speed-up" in md
    assert "stepping (the kernel)" in md
