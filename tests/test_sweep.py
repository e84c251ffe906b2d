"""Design studies (`stalkdem sweep`): the same table serially and on Dask workers, a killed
sweep resumed computing only the missing cases, failed cases recorded, bad study files
refused. Cases are short (5 ms of the default scene) except those the kill needs."""
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import stalkdem
from stalkdem import Scene
from stalkdem.sweep import (TIMING_COLUMNS, case_figures, dask_client, load_study,
                            make_cases, replicate_scene, run_case, scene_key,
                            study_from_dict)

#: the 6-case study: 4 cases run, 2 go unstable on purpose (dt far above the bound,
#: allowed); replicates without a crop seed are one run each
STUDY = """
combine = "grid"
replicates = 2
[scene.simulation]
duration = 0.005
allow_unstable = true
[axes]
"rotor.rpm" = [3000, 4500]
"simulation.dt" = ["auto", 2e-6, 1e-4]
"""
#: launches the command line as the installed `stalkdem` script does (no runpy of a
#: module that the package has already imported)
CLI = ["-c", "import sys; from stalkdem.cli import main; sys.exit(main())"]


def stalkdem_cli(*args, **kw):
    return subprocess.run([sys.executable, *CLI, *args], capture_output=True, text=True,
                          timeout=300, **kw)


def write_study(folder: Path, text: str = STUDY) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "study.toml"
    path.write_text(text)
    return path


def figures_only(table):
    return table.drop(columns=list(TIMING_COLUMNS))


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The 6-case study run one case after another in this process."""
    root = tmp_path_factory.mktemp("serial")
    study = write_study(root)
    table = stalkdem.sweep(study, out=root / "out", progress=False)
    return study, root / "out", table


def test_two_workers_give_the_serial_table_to_the_last_bit(serial, client, tmp_path):
    study, _, ref = serial
    assert len(client.scheduler_info()["workers"]) == 2
    table = stalkdem.sweep(study, client=client, out=tmp_path / "out", progress=False)
    assert table.attrs["computed"] == 6 and table.attrs["reused"] == 0
    # rows: case by case, replicates in order; two identical replicates (no crop seed)
    assert list(zip(table["case"], table["replicate"])) == \
        [(c, r) for c in range(6) for r in range(2)]
    assert table["seed"].isna().all()
    # exactly the same figures (only the timings differ between two runs)
    assert set(table.columns) - set(figures_only(table).columns) == set(TIMING_COLUMNS)
    pd.testing.assert_frame_equal(figures_only(table), figures_only(ref),
                                  check_exact=True)
    # the files hold the table
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "out" / "results.parquet"),
                                  table, check_exact=True)
    csv = pd.read_csv(tmp_path / "out" / "results.csv", keep_default_na=False,
                      na_values=[""])
    assert np.array_equal(csv["mean_power_W"].to_numpy(float),
                          table["mean_power_W"].to_numpy(float), equal_nan=True)
    # the axis values, columns named by their keys, in grid order (first axis slowest)
    assert table["rotor.rpm"].tolist() == [3000.0] * 6 + [4500.0] * 6
    assert table["simulation.dt"].tolist() == ["auto"] * 2 + ["2e-06"] * 2 + \
        ["0.0001"] * 2 + ["auto"] * 2 + ["2e-06"] * 2 + ["0.0001"] * 2


def test_failed_cases_carry_their_error_and_the_others_finish(serial):
    _, out, table = serial
    bad = table["simulation.dt"] == "0.0001"
    assert (table.loc[bad, "error"].str.startswith("InstabilityError: ")).all()
    assert table.loc[bad, "mean_power_W"].isna().all()
    assert table.loc[bad, "warnings"].str.contains("exceeds the stability bound").all()
    ok = table[~bad]
    assert (ok["error"] == "").all() and ok["complete"].all()
    # each figure as the case's own run gives it
    scene = Scene()
    scene.simulation.duration = 0.005
    scene.rotor.rpm = 4500.0
    s = stalkdem.simulate(scene, progress=False).summary()
    row = ok[(ok["rotor.rpm"] == 4500.0) & (ok["simulation.dt"] == "auto")].iloc[0]
    assert row["mean_power_W"] == s["mean_power_W"]
    assert row["specific_energy_J_kg"] == s["knife_work_J"] / s["stalk_mass_kg"]
    assert row["segment_count"] == len(s["segments"]) >= 1
    # more power at the higher speed, at every step
    for dt in ("auto", "2e-06"):
        p = ok[ok["simulation.dt"] == dt].groupby("rotor.rpm")["mean_power_W"].mean()
        assert p[4500.0] > p[3000.0]
    # one plot per axis, and the failed cases stored too (they are the scene's)
    for name in ("rotor.rpm.png", "simulation.dt.png"):
        assert (out / name).stat().st_size > 20_000
    assert len(list((out / "cases").glob("*.json"))) == 6


def test_the_scheduler_option_gives_the_same_table(serial, client, tmp_path):
    study, _, ref = serial
    out = tmp_path / "out"
    p = stalkdem_cli("sweep", str(study), "-o", str(out), "--scheduler",
                     client.scheduler.address)
    assert p.returncode == 0, p.stderr
    assert "6 runs computed, 0 reused" in p.stdout
    table = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(figures_only(table), figures_only(ref),
                                  check_exact=True)


def test_other_failures_are_recorded_and_run_again_next_time(tmp_path, monkeypatch):
    """A combination the scene refuses is a failed row (never run); an exception that is
    not the scene's (here a patched runner that raises) is recorded but not stored, so a
    rerun tries it again, and only it."""
    # the module (the package's attribute `stalkdem.sweep` is the function)
    sweep_module = importlib.import_module("stalkdem.sweep")
    study = write_study(tmp_path, """
combine = "zip"
[scene.simulation]
duration = 0.005
[axes]
"rotor.rpm" = [3000, 3800, 4500]
"rotor.hub_radius" = [0.1, 0.25, 0.1]
""")
    real = sweep_module.run_case

    def flaky(scene):
        if scene.rotor.rpm == 4500.0:
            raise OSError("disk gone")
        return real(scene)

    monkeypatch.setattr(sweep_module, "run_case", flaky)
    first = stalkdem.sweep(study, out=tmp_path / "out", progress=False)
    assert first["error"].tolist()[0] == ""
    assert first["error"][1].startswith("SceneError: scene key 'rotor.hub_radius' = 0.25")
    assert first["error"][2] == "OSError: disk gone"
    assert first.attrs == dict(computed=2, reused=0, failed=2)
    monkeypatch.setattr(sweep_module, "run_case", real)
    again = stalkdem.sweep(study, out=tmp_path / "out", progress=False)
    assert again.attrs == dict(computed=1, reused=1, failed=1)
    assert again["error"][2] == "" and again["mean_power_W"][2] > 0


def stored_cases(out: Path) -> list:
    """The finished cases' files (not a temporary file a kill may have left)."""
    return [f for f in (out / "cases").glob("*.json") if not f.name.startswith(".")]


def _process_group_gone(pgid: int) -> bool:
    """No process of the group is alive (a killed worker waiting to be reaped by init,
    a zombie, is gone)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue                      # ended meanwhile
        if int(fields[2]) == pgid and fields[0] != "Z":
            return False
    return True


def test_a_killed_sweep_resumes_with_only_the_missing_cases(tmp_path):
    """`stalkdem sweep` on a 1-worker LocalCluster, killed (SIGKILL, the client and its
    workers) once two of its six cases are stored; every file it left is whole, and the
    rerun computes only the others and gives the table of an uninterrupted run."""
    text = """
[scene.stalk]
elements = 60
[axes]
"rotor.rpm" = [3000, 3400, 3800, 4200, 4600, 5000]
"""
    study = write_study(tmp_path, text)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, *CLI, "sweep", str(study), "-o", str(out),
                          "--workers", "1"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(stored_cases(out)) < 2:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no two cases in 120 s"
            time.sleep(0.01)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        _, err = p.communicate()
    for _ in range(100):
        if _process_group_gone(p.pid):
            break
        time.sleep(0.05)
    assert _process_group_gone(p.pid), "a process of the killed sweep is still alive"
    # the workers printed nothing: only the progress bar is on stderr
    noise = [line for line in err.replace("\r", "\n").splitlines()
             if line.strip() and not line.startswith("stalkdem sweep:")]
    assert not noise, noise
    stored = {f.name: f.stat().st_mtime_ns for f in stored_cases(out)}
    assert 2 <= len(stored) < 6, stored
    for f in out.rglob("*"):            # whatever is there is whole
        if f.is_file() and not f.name.startswith("."):
            if f.suffix == ".json":
                json.loads(f.read_text())
            elif f.suffix == ".parquet":
                pd.read_parquet(f)
    resumed = stalkdem.sweep(study, out=out, progress=False)
    assert resumed.attrs["computed"] == 6 - len(stored), (resumed.attrs, stored)
    assert resumed.attrs["reused"] == len(stored) and len(stored_cases(out)) == 6
    assert {f.name: f.stat().st_mtime_ns for f in stored_cases(out)
            if f.name in stored} == stored
    assert not [f for f in out.rglob(".*")]        # no temporary file left
    fresh = stalkdem.sweep(study, out=tmp_path / "fresh", progress=False)
    pd.testing.assert_frame_equal(figures_only(resumed), figures_only(fresh),
                                  check_exact=True)
    assert (resumed["error"] == "").all() and len(resumed) == 6


@pytest.mark.parametrize("text, key, allowed", [
    ('[axes]\n"rotor.rpmm" = [3000]\n', "axes.rotor.rpmm", "a key of [rotor]"),
    ('[axes]\n"blade.count" = [3]\n', "axes.blade.count", "section among stalk"),
    ('[axes]\n"rotor.rpm" = [3000, -5]\n', "axes.rotor.rpm[1]", "a number in [0, "),
    ('[axes]\n"rotor.rpm" = []\n', "axes.rotor.rpm", "a non-empty list"),
    ('[axes]\n"rotor.blades" = [2, 2.5]\n', "axes.rotor.blades[1]", "an integer"),
    ('combine = "zip"\n[axes]\n"rotor.rpm" = [3000, 3800]\n"rotor.blades" = [2]\n',
     "axes", "equal length"),
    ('combine = "cross"\n[axes]\n"rotor.rpm" = [3000]\n', "combine", "'grid', 'zip'"),
    ('replicates = 0\n[axes]\n"rotor.rpm" = [3000]\n', "replicates", "an integer in"),
    ('replicate = 3\n[axes]\n"rotor.rpm" = [3000]\n', "replicate", "a key among"),
    ('[scene.stalk]\nelementz = 3\n[axes]\n"rotor.rpm" = [3000]\n', "stalk.elementz",
     "a key of [stalk]"),
    ('scene = "missing.toml"\n[axes]\n"rotor.rpm" = [3000]\n', "scene", "readable"),
    ('combine = "grid"\n', "axes", "at least one scene key"),
])
def test_bad_study_is_refused_naming_the_key(tmp_path, capsys, text, key, allowed):
    from stalkdem.cli import main
    study = write_study(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(study), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"key '{key}'" in err and "not allowed" in err and allowed in err, err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.toml"]


def test_bad_study_exit_status_from_the_command(tmp_path):
    study = write_study(tmp_path, '[axes]\n"rotor.rpm" = [3000, -5]\n')
    p = stalkdem_cli("sweep", str(study), "-o", str(tmp_path / "out"))
    assert p.returncode == 2 and "rotor.rpm" in p.stderr and "-5" in p.stderr
    assert not (tmp_path / "out").exists()


def test_study_forms_scene_path_nested_axes_and_zip(tmp_path):
    (tmp_path / "my.toml").write_text("[stalk]\nelements = 20\n")
    study = write_study(tmp_path, 'scene = "my.toml"\ncombine = "zip"\nreplicates = 3\n'
                        '[axes]\nrotor.rpm = [3000, 3800]\n"rotor.blades" = [2, 4]\n')
    s = load_study(study)
    assert s.scene.stalk.elements == 20 and s.replicates == 3
    assert s.axes == {"rotor.rpm": [3000.0, 3800.0], "rotor.blades": [2, 4]}
    cases = make_cases(s)
    assert [(c.index, c.replicate) for c in cases] == [(i, k) for i in range(2)
                                                        for k in range(3)]
    assert [(c.scene.rotor.rpm, c.scene.rotor.blades) for c in cases[::3]] == \
        [(3000.0, 2), (3800.0, 4)]
    # no crop section: the replicates are one scene, one key
    assert len({c.key for c in cases}) == 2 and all(c.seed is None for c in cases)
    grid = make_cases(study_from_dict({"axes": {"rotor.rpm": [1, 2], "rotor.blades":
                                                [2, 3, 4]}}))
    assert [(c.scene.rotor.rpm, c.scene.rotor.blades) for c in grid] == \
        [(1.0, 2), (1.0, 3), (1.0, 4), (2.0, 2), (2.0, 3), (2.0, 4)]


def test_replicates_are_crop_seeds():
    """Replicate k of a crop case has crop seed base + k (the scene itself untouched);
    a single stalk (crop.stalks = 1) draws nothing: its replicates are the same scene."""
    scene = Scene()
    assert replicate_scene(scene, 3) is scene
    scene.crop.stalks, scene.crop.seed = 4, 7
    reps = [replicate_scene(scene, k) for k in range(3)]
    assert [r.crop.seed for r in reps] == [7, 8, 9] and scene.crop.seed == 7
    assert len({scene_key(r) for r in reps}) == 3


def test_a_crop_case_runs_the_crop_and_its_seeds_differ():
    """run_case sends a crop scene to the crop runner: its summary has the crop's
    figures, and two seeds give different draws (so different figures)."""
    scene = Scene()
    scene.crop.stalks, scene.crop.seed = 3, 1
    scene.simulation.duration = 0.02
    a = case_figures(run_case(scene))
    b = case_figures(run_case(replicate_scene(scene, 1)))
    assert a["stalks"] == b["stalks"] == 3
    assert {"specific_energy_J_kg", "throughput_kg_s", "chop_length_m.p50"} <= set(a)
    assert a["specific_energy_J_kg"] != b["specific_energy_J_kg"]


def test_figures_of_a_crop_summary_and_of_a_single_stalk():
    crop = {"mean_power_W": 1.5e3, "specific_energy_J_kg": 2.0e3, "stalks": 100,
            "chop_length_m": {"mean": 0.06, "p10": 0.02, "p50": 0.05, "p90": 0.1},
            "cuts_per_stalk": {"mean": 3.2, "min": 1, "max": 5}, "version": "x",
            "scene": {"stalk": {}}}
    f = case_figures(crop)
    assert f == {"mean_power_W": 1.5e3, "specific_energy_J_kg": 2.0e3, "stalks": 100,
                 "chop_length_m.mean": 0.06, "chop_length_m.p10": 0.02,
                 "chop_length_m.p50": 0.05, "chop_length_m.p90": 0.1,
                 "cuts_per_stalk.mean": 3.2, "cuts_per_stalk.min": 1,
                 "cuts_per_stalk.max": 5}
    # a single stalk: two segments of 2 and 6 cm, masses 1 : 3 (uniform stalk);
    # the mass-weighted median lies at cumulative mass 0.5, between the segments'
    # mid-points 0.125 and 0.625: 0.02 + (0.5 - 0.125) / 0.5 * 0.04 = 0.05 m
    single = {"knife_work_J": 0.02, "stalk_mass_kg": 4e-4, "mean_power_W": 0.4,
              "cut_times_s": [1e-3, 2e-3],
              "segments": [{"length_m": 0.06, "mass_kg": 3e-5},
                           {"length_m": 0.02, "mass_kg": 1e-5}]}
    f = case_figures(single)
    assert f["specific_energy_J_kg"] == pytest.approx(50.0, rel=1e-15)
    assert f["chop_length_m.p50"] == pytest.approx(0.05, rel=1e-12)
    assert f["chop_length_m.mean"] == pytest.approx(0.05, rel=1e-12)
    assert f["segment_count"] == 2 and "cut_times_s" not in f


def test_a_lost_worker_s_case_is_run_again(client, tmp_path):
    """One of the two workers is killed (SIGKILL) while the sweep runs: its nanny starts
    a new one, the scheduler hands the lost case on, and every case finishes. The cases
    are the stalk alone (no rotor: a steady cost of about 2 s each, long enough for the
    kill to find both workers busy, and no contact to make one case run long)."""
    import threading
    study = write_study(tmp_path, """
[scene.stalk]
elements = 60
[scene.rotor]
enabled = false
[scene.simulation]
duration = 0.3
[axes]
"simulation.gravity" = [9.0, 9.2, 9.4, 9.6, 9.8, 10.0]
""")
    out = tmp_path / "out"
    pids = client.run(os.getpid)
    done = {}
    th = threading.Thread(target=lambda: done.update(
        table=stalkdem.sweep(study, client=client, out=out, progress=False)))
    th.start()
    deadline = time.monotonic() + 60
    while not stored_cases(out):
        assert time.monotonic() < deadline and th.is_alive()
        time.sleep(0.01)
    victim = sorted(pids)[0]
    os.kill(pids[victim], signal.SIGKILL)     # both workers are busy: a case is lost
    th.join(timeout=180)
    table = done["table"]
    assert (table["error"] == "").all() and table.attrs["computed"] == 6
    client.wait_for_workers(2, timeout=60)
    assert pids[victim] not in client.run(os.getpid).values()


def test_the_example_study_is_valid():
    root = Path(__file__).resolve().parents[1]
    study = load_study(root / "examples" / "rotor_speed_study.toml")
    cases = make_cases(study)
    assert list(study.axes) == ["rotor.rpm"] and study.replicates == 3
    assert all(c.error == "" for c in cases) and len(cases) == 3 * len(study.axes["rotor.rpm"])


def test_quick_benchmark_writes_its_table(tmp_path):
    """benchmarks/sweep.py --quick: the plain loop, 1 and 2 workers measured and the same
    figures from all three (speed itself is the benchmark's to measure, not asserted)."""
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, str(root / "benchmarks" / "sweep.py"), "--quick",
                        "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    md = (tmp_path / "sweep.md").read_text()
    for row in ("| plain loop over `simulate` |", "| sweep, 1 worker |",
                "| sweep, 2 workers |", "**Overhead per case**",
                "**Speed-up of 2 workers over 1**", "load average"):
        assert row in md, row
    assert "give the same figures: yes (failed cases: 0)" in md
    cost = [line for line in md.split("## How one case's cost grows")[1].splitlines()
            if line.startswith("| 15 |") or line.startswith("| 30 |")]
    assert len(cost) == 2


def test_a_worker_with_another_stalkdem_is_refused(tmp_path, monkeypatch):
    sweep_module = importlib.import_module("stalkdem.sweep")
    monkeypatch.setattr(sweep_module, "run_case_task", lambda scene: {
        "figures": {"mean_power_W": 1.0}, "error": "", "stored": True, "warnings": [],
        "stalkdem": "0.0.1"})
    table = stalkdem.sweep({"axes": {"rotor.rpm": [3000]}}, out=tmp_path / "out",
                           progress=False)
    assert table["error"][0] == f"the worker runs stalkdem 0.0.1, this client " \
        f"{stalkdem.__version__}"
    assert not table["complete"].any() and "mean_power_W" not in table
    assert not list((tmp_path / "out" / "cases").iterdir())


def test_cases_go_to_the_workers_costliest_first():
    # 60 elements cost more than 15 (4x the element-steps: the contact step does not
    # shrink with the elements, and its worst case is counted), a faster rotor
    # more than a slower one (a shorter contact step); a case whose cost cannot be
    # estimated counts as costliest
    from stalkdem.limits import scene_cost
    from stalkdem.sweep import by_cost
    scenes = {}
    for key, elements, rpm in (("a", 60, 3800.0), ("b", 15, 3800.0), ("c", 15, 5000.0),
                               ("d", 15, 3800.0)):
        s = Scene()
        s.stalk.elements, s.rotor.rpm = elements, rpm
        scenes[key] = s
    costs = {k: scene_cost(s) for k, s in scenes.items()}
    assert costs["a"] > 3 * costs["b"] and costs["c"] > costs["b"] == costs["d"]
    broken = Scene()
    object.__setattr__(broken.stalk, "elements", "many")   # past validation
    order = [k for k, _ in by_cost(list(scenes.items()) + [("e", broken)])]
    # cheapest first (the rank is the Dask priority: the last runs first); equal costs
    # keep the cases' order in priority (b before d)
    assert order == ["d", "b", "c", "a", "e"]
