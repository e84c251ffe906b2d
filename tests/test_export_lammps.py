"""exporters.lammps: LAMMPS (PyPI wheel, the ``lmp`` it installs) runs the exports; what
it reads back has stalkdem's masses, momenta and angular momenta, a flexible segment
springs back at stalkdem's frequency, and a crop enters stalk by stalk in time."""
import copy
import json
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import stalkdem
from exporters import ExportError, lammps
from conftest import (assert_crop_bodies, crop_segments, default_run, real_crop,
                      run_program)

STEPS = 400
# Tolerances [measured, default scene]: masses are sums of the written sphere masses,
# 1e-12 relative [1e-16]; momentum at entry and after STEPS steps of free flight
# (p0 + M g t) 1e-10 of |p| [rigid 5e-14, flexible 1.5e-15]; angular momentum about the
# centre of mass (orbital + the spheres' own 2/5 m r^2 spin) 1e-10 of |L| [rigid 4e-13,
# flexible 2e-13]; centres of mass on the free-flight parabola 1e-9 m [4e-14 m].
#
# Free vibration: a free-free 0.1 m segment (5 elements) bent into its first mode,
# bending damping off. Measured: stalkdem 402.91 Hz, beam theory 403.66 Hz, the LAMMPS
# chain (23 spheres, dt 8.1e-7 s) 403.38 Hz, +0.12 % (the whole 0.3 m stalk: 44.845
# against 44.845 Hz, 5e-6); the bound is 2 %.
FREQ_RTOL = 0.02
G = np.array([0.0, -9.81, 0.0])


def _lmp():
    """(lmp executable, environment): the PyPI wheel's ``lmp`` beside this Python,
    finding the ``mpich`` wheel's libmpi in <prefix>/lib (HANDOFF.md). Missing: skip,
    or fail with CI=true."""
    exe = Path(sys.executable).parent / "lmp"
    path = str(exe) if exe.is_file() else shutil.which("lmp")
    if path is None:
        msg = "LAMMPS 'lmp' is not installed (pip install lammps mpich)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + " and CI=true requires it")
        pytest.skip(msg)
    lib = os.path.join(sys.prefix, "lib")
    env = {"LD_LIBRARY_PATH": lib + os.pathsep + os.environ.get("LD_LIBRARY_PATH", "")}
    return path, env


def _run(folder, **var):
    exe, env = _lmp()
    args = [exe, "-in", "in.stalkdem", "-log", "none"]
    for k, v in var.items():
        args += ["-var", k, str(v)]
    p = run_program(args, cwd=folder, env=env, timeout=180)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    return json.loads((folder / "bodies.json").read_text())


def _body_state(frame, mol):
    """Mass, centre of mass, momentum and angular momentum about the centre of mass
    (orbital plus the spheres' own spin 2/5 m r^2 omega) of molecule mol."""
    s = frame["mol"] == mol
    m = frame["mass"][s]
    x = np.column_stack([frame[k][s] for k in "xyz"])
    v = np.column_stack([frame[k][s] for k in ("vx", "vy", "vz")])
    w = np.column_stack([frame[k][s] for k in ("omegax", "omegay", "omegaz")])
    r = frame["radius"][s]
    M = m.sum()
    com = (m[:, None] * x).sum(0) / M
    P = (m[:, None] * v).sum(0)
    L = (m[:, None] * np.cross(x - com, v)).sum(0) + ((0.4 * m * r ** 2)[:, None]
                                                        * w).sum(0)
    return M, com, P, L, x


def _check_free_flight(man, frame, t):
    """Every body's mass, momentum, angular momentum and centre of mass against
    stalkdem's, carried t seconds in free flight."""
    assert set(np.unique(frame["mol"]).astype(int)) == {b["mol"] for b in man["bodies"]}
    for b in man["bodies"]:
        M, com, P, L, _ = _body_state(frame, b["mol"])
        assert (frame["mol"] == b["mol"]).sum() == b["spheres"]
        assert M == pytest.approx(b["mass_kg"], rel=1e-12)
        p0 = b["mass_kg"] * np.asarray(b["velocity_m_s"])
        L0 = np.asarray(b["angular_momentum_kg_m2_s"])
        assert np.abs(P - (p0 + b["mass_kg"] * G * t)).max() <= 1e-10 * np.linalg.norm(p0)
        assert np.abs(L - L0).max() <= 1e-10 * np.linalg.norm(L0), b["mol"]
        com0 = np.asarray(b["com_m"])
        v0 = np.asarray(b["velocity_m_s"])
        assert np.abs(com - (com0 + v0 * t + 0.5 * G * t * t)).max() < 1e-9


def _segments_match(man, r):
    """The bodies are the run's segments, with summary.json's ids, masses and
    velocities."""
    summary = r.summary()["segments"]
    assert sorted(b["segment"] for b in man["bodies"]) == list(range(len(summary)))
    for b in man["bodies"]:
        s = summary[b["segment"]]
        assert b["first_element"] == s["first_element"]
        assert b["mass_kg"] == pytest.approx(s["mass_kg"], rel=1e-14)
        assert np.allclose(b["velocity_m_s"], s["com_velocity_m_s"], rtol=1e-14,
                           atol=1e-14)
        assert np.allclose(b["com_m"], s["com_m"], rtol=0, atol=1e-15)


@pytest.fixture(scope="module", params=[False, True], ids=["rigid", "flexible"])
def ran(request, tmp_path_factory):
    r = default_run()
    folder = lammps.write(r, tmp_path_factory.mktemp("lmp"), flexible=request.param)
    man = _run(folder, nsteps=STEPS, dumpEvery=STEPS, thermoEvery=STEPS)
    return r, folder, man, request.param


def test_reads_back_mass_momentum_and_spin(ran):
    r, folder, man, flexible = ran
    assert man["flexible"] is flexible
    _segments_match(man, r)
    entry = lammps.read_dump(folder / "entry.0.stalkdem")[0]
    dump = lammps.read_dump(folder / "dump.stalkdem")
    assert sorted(dump) == [0, STEPS]
    assert len(entry["id"]) == man["spheres"]
    assert entry["mass"].sum() == pytest.approx(man["total_mass_kg"], rel=1e-12)
    assert man["total_mass_kg"] == pytest.approx(sum(p.mass for p in r.segments),
                                                 rel=1e-14)
    _check_free_flight(man, entry, 0.0)
    _check_free_flight(man, dump[0], 0.0)
    # nothing within reach of a wall: STEPS steps of free flight (gravity only)
    x = np.column_stack([dump[STEPS][k] for k in "xyz"])
    rad = dump[STEPS]["radius"][:, None]
    assert np.all(x - rad > man["walls_lo_m"]) and np.all(x + rad < man["walls_hi_m"])
    _check_free_flight(man, dump[STEPS], STEPS * man["dt_s"])


def test_rigid_bodies_stay_rigid_and_flexible_chains_are_bonded(ran):
    r, folder, man, flexible = ran
    dump = lammps.read_dump(folder / "dump.stalkdem")
    text = (folder / "in.stalkdem").read_text()
    for b in man["bodies"]:
        *_, x0 = _body_state(dump[0], b["mol"])
        *_, x1 = _body_state(dump[STEPS], b["mol"])
        D0 = np.linalg.norm(x0[:, None] - x0[None], axis=-1)
        D1 = np.linalg.norm(x1[:, None] - x1[None], axis=-1)
        if not flexible:
            assert np.abs(D1 - D0).max() <= 1e-12
            continue
        if b["spheres"] == 1:
            assert b["bond_length_m"] is None
            continue
        # a chain: consecutive spheres one rest length apart (a stiff bond, little
        # stretched in flight), spheres of the stalk's radius
        h = b["bond_length_m"]
        near = np.diagonal(D1, 1)
        assert np.abs(near / h - 1.0).max() < 1e-2
        assert h == pytest.approx(r.model.length[b["first_element"]:
                                                 b["last_element"] + 1].sum()
                                  / b["spheres"], rel=1e-12)
        assert np.allclose(dump[0]["radius"][dump[0]["mol"] == b["mol"]],
                           r.scene.stalk.outer_radius)
        # its bond constants from the stalk's rigidities
        line = [ln for ln in text.split("\n")
                if ln.startswith(f"bond_coeff {b['bond_type']} ")][0]
        assert f"$(v_EI/{h!r})" in line and f"$(v_EA/{h!r})" in line
        assert f"$(v_GJ/{h!r})" in line and f"$(v_GA/{h!r})" in line
    if flexible:
        rig = man["rigidities"]
        st = r.scene.stalk
        assert rig["GJ"] == pytest.approx(st.bending_stiffness / (1 + lammps.POISSON))
        assert (rig["EA"], rig["GA"], rig["EI"]) == (st.stretch_rigidity,
                                                    st.shear_rigidity,
                                                    st.bending_stiffness)
        assert "bpm/rotational" in text and "nve/bpm/sphere" in text
    else:
        assert "rigid/small molecule" in text and "exclude molecule/intra" in text


# ------------------------------------------------------------------ free vibration
def _freefree(duration, elements=5, length=0.1, amplitude=1e-3):
    """A free segment (joint 0 broken), no rotor, gravity or damping, bent into the
    first free-free bending mode of a beam (in z)."""
    s = stalkdem.Scene()
    s.rotor.enabled = False
    s.cut.enabled = False
    s.simulation.gravity = 0.0
    s.stalk.elements = elements
    s.stalk.length = length
    s.stalk.bending_damping = 0.0
    s.broken_joints = [0]
    s.simulation.duration = duration
    s.simulation.frame_interval = 2e-5
    bl = 4.730040744862704
    sig = (math.cosh(bl) - math.cos(bl)) / (math.sinh(bl) - math.sin(bl))
    u = bl * np.linspace(0.0, 1.0, elements + 1)
    phi = np.cosh(u) + np.cos(u) - sig * (np.sinh(u) + np.sin(u))
    disp = np.zeros((elements + 1, 3))
    disp[:, 2] = amplitude * (phi - phi[0]) / np.abs(phi).max()
    s.initial_displacement = disp
    return s


def _frequency(t, x):
    x = np.asarray(x) - np.mean(x)
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    assert len(up) >= 2, "fewer than two upward zero crossings"
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def _bend(z):
    """Displacement (z) of the middle from the chord of the two ends; z (..., n)."""
    n = z.shape[-1]
    mid = z[..., n // 2] if n % 2 else 0.5 * (z[..., n // 2 - 1] + z[..., n // 2])
    return mid - 0.5 * (z[..., 0] + z[..., -1])


def test_flexible_segment_springs_back_at_stalkdems_frequency(tmp_path):
    duration = 0.008                     # about three periods
    ref = stalkdem.simulate(_freefree(duration), progress=False)
    fr = ref.frames

    class _S:
        def __init__(self, i):
            self.c, self.t = fr.c[i], fr.t[i]

    nodes = np.array([stalkdem.node_positions(ref.model, _S(i))
                      for i in range(fr.time.shape[0])])
    f_stalkdem = _frequency(fr.time, _bend(nodes[..., 2]))
    start = stalkdem.simulate(_freefree(1e-9), progress=False)
    assert len(start.segments) == 1
    folder = lammps.write(start, tmp_path, flexible=True)
    man = json.loads((folder / "bodies.json").read_text())
    dt = man["dt_s"]
    every = max(1, int(2e-5 / dt))
    man = _run(folder, nsteps=int(duration / dt), dumpEvery=every,
               thermoEvery=int(duration / dt))
    dump = lammps.read_dump(folder / "dump.stalkdem")
    steps = sorted(dump)
    z = np.array([dump[k]["z"] for k in steps])
    b = _bend(z)
    amp = abs(b[0])
    # the chain starts in stalkdem's bent shape: each sphere within theta l / 8 of the
    # rod point at its arc length (theta: the largest joint angle), and it keeps
    # swinging through it
    f, model = start.final, start.model
    sig = (np.arange(man["spheres"]) + 0.5) * model.length.sum() / man["spheres"]
    S = np.concatenate([[0.0], np.cumsum(model.length)])
    e = np.clip(np.searchsorted(S, sig, side="right") - 1, 0, model.elements - 1)
    rod = f.c[e] + (sig - S[e] - 0.5 * model.length[e])[:, None] * f.t[e]
    x0 = np.column_stack([dump[0][k] for k in "xyz"])
    theta = np.arccos(np.clip((f.t[1:] * f.t[:-1]).sum(1), -1, 1)).max()
    assert np.abs(x0 - rod).max() <= theta * model.length.max() / 8
    assert amp > 1e-3 and b.min() < -0.9 * amp and b.max() > 0.9 * amp
    f_lammps = _frequency(np.array(steps) * dt, b)
    assert f_lammps == pytest.approx(f_stalkdem, rel=FREQ_RTOL), (f_lammps, f_stalkdem)
    # free-free: momentum stays zero
    m = dump[steps[-1]]["mass"][:, None]
    v = np.column_stack([dump[steps[-1]][k] for k in ("vx", "vy", "vz")])
    assert np.abs((m * v).sum(0)).max() < 1e-12


# ------------------------------------------------------------------ a crop
def _crop_key(crop):
    """(stalk, segment within its stalk) of a bodies.json row: LAMMPS numbers the
    segments over the crop, stalk by stalk."""
    first = np.cumsum([0] + [len(r.segments) for r in crop.results])
    return lambda b: (b["stalk"], b["segment"] - int(first[b["stalk"]]))


@pytest.mark.parametrize("flexible", [False, True], ids=["rigid", "flexible"])
def test_real_crop_enters_stalk_by_stalk(crop_run, tmp_path, flexible):
    """The real crop (50 stalks, 257 segments): the segments of each stalk end time
    (crop time) are one entry group, read in when the run reaches it (on the step
    nearest its time, with the state of that time); at each entry LAMMPS has exactly
    the bodies of the groups so far, and the entering ones are the crop's segments:
    count, mass, momentum and angular momentum to 1e-10 (each body and the totals)."""
    cr = crop_run
    segs = crop_segments(cr)
    key = _crop_key(cr)
    folder = lammps.write(cr, tmp_path, flexible=flexible)
    man = _run(folder, nsteps=1, dumpEvery=10 ** 6, thermoEvery=10 ** 6)
    bodies, dt = man["bodies"], man["dt_s"]
    assert sorted(b["segment"] for b in bodies) == list(range(len(segs)))
    assert sorted(b["mol"] for b in bodies) == list(range(1, len(segs) + 1))
    assert man["crop_time_of_lammps_time0_s"] == min(s.time for s in segs.values())
    assert_crop_bodies({key(b): dict(
        time=b["time_s"], mass=b["mass_kg"], com=b["com_m"],
        momentum=b["mass_kg"] * np.asarray(b["velocity_m_s"]),
        angular_momentum=b["angular_momentum_kg_m2_s"]) for b in bodies},
        segs, G, "bodies.json")
    assert man["groups"] > 10
    got = {}
    for g in range(man["groups"]):
        own = [b for b in bodies if b["group"] == g]
        assert own and max(b["time_s"] for b in own) - min(b["time_s"] for b in own) \
            <= lammps.SAME_TIME
        assert {b["time_s"] == segs[key(b)].time for b in own} == {True}
        step = int(round(own[0]["lammps_time_s"] / dt))
        frame = lammps.read_dump(folder / f"entry.{g}.stalkdem")[step]
        inside = [b for b in bodies if b["group"] <= g]
        assert len(frame["id"]) == sum(b["spheres"] for b in inside)
        mine = np.isin(frame["mol"], [b["mol"] for b in own])
        sub = {c: a[mine] for c, a in frame.items()}
        _check_free_flight(dict(man, bodies=own), sub, 0.0)
        for b in own:
            M, com, P, L, _ = _body_state(sub, b["mol"])
            got[key(b)] = dict(time=b["time_s"], mass=M, momentum=P, com=com,
                               angular_momentum=L)
    assert_crop_bodies(got, segs, G, "LAMMPS at entry")


# Kept beside the real crop: the stalks of this crop are copies of one short run whose
# segments stay clear of the walls between the entries (0.2 ms apart), so the earlier
# stalks' bodies can be checked in free flight across each later entry (read_data add
# merge, fix rigid/small made again); the real crop's segments, thrown at up to 80 m/s
# over its 11 ms of entries, hit the walls in between (measured: a stalk's momentum
# then changes by some 15 m/s times its mass), so it cannot be checked so.
def fake_crop(n=3):
    """A crop result as the crop writer hands it on: ``.results``, each a Result in its
    stalk's local frame with ``origin`` and ``time_origin`` (here copies of one short
    default-like run, the stalks 0.05 m apart in x and 0.2 ms apart in time)."""
    base = default_run(0.012)
    results = []
    for k in range(n):
        r = copy.copy(base)
        r.origin = np.array([0.05 * k, 0.0, 0.01 * k])
        r.time_origin = 2e-4 * k
        results.append(r)

    class Crop:
        pass

    crop = Crop()
    crop.results = results
    return crop


@pytest.mark.parametrize("flexible", [False, True], ids=["rigid", "flexible"])
def test_crop_enters_stalk_by_stalk(tmp_path, flexible):
    crop = fake_crop()
    base = crop.results[0]
    nseg = len(base.segments)
    assert nseg >= 2
    folder = lammps.write(crop, tmp_path, flexible=flexible)
    man = _run(folder, nsteps=50, dumpEvery=10 ** 6, thermoEvery=10 ** 6)
    dt = man["dt_s"]
    assert man["groups"] == 3
    assert man["crop_time_of_lammps_time0_s"] == pytest.approx(base.final.time)
    bodies = man["bodies"]
    # unique ids over the crop: stalk k's segments are k * nseg + 0 .. nseg - 1
    assert sorted(b["segment"] for b in bodies) == list(range(3 * nseg))
    assert sorted(b["mol"] for b in bodies) == list(range(1, 3 * nseg + 1))
    ids = [i for b in bodies for i in range(b["atoms"][0], b["atoms"][1] + 1)]
    assert sorted(ids) == list(range(1, man["spheres"] + 1))
    segs = base.segments
    for b in bodies:
        k = b["stalk"]
        p = segs[b["segment"] - k * nseg]
        assert b["group"] == k and b["time_s"] == pytest.approx(base.final.time
                                                                 + 2e-4 * k)
        assert np.allclose(b["com_m"], p.com + crop.results[k].origin, rtol=0,
                           atol=1e-15)
        assert b["mass_kg"] == pytest.approx(p.mass, rel=1e-14)
    # entry k: exactly the bodies of stalks 0..k; stalk k's as handed on; the earlier
    # stalks' in flight since their own entry (at the step nearest its time): their
    # segments may touch one another (freshly cut neighbours), so each stalk's total
    # momentum (p0 + M g t) and angular momentum about its centre of mass are checked
    for g in range(3):
        step = int(round(2e-4 * g / dt))
        frame = lammps.read_dump(folder / f"entry.{g}.stalkdem")[step]
        inside = [b for b in bodies if b["group"] <= g]
        assert len(frame["id"]) == sum(b["spheres"] for b in inside)
        x = np.column_stack([frame[c] for c in "xyz"])
        rad = frame["radius"][:, None]
        assert np.all(x - rad > man["walls_lo_m"]) and np.all(x + rad < man["walls_hi_m"])
        for k in range(g + 1):
            own = [b for b in inside if b["stalk"] == k]
            if k == g:
                _check_free_flight(dict(man, bodies=own),
                                   {c: a[np.isin(frame["mol"], [b["mol"] for b in own])]
                                    for c, a in frame.items()}, 0.0)
                continue
            t = (step - own[0]["entry_step"]) * dt
            m0 = np.array([b["mass_kg"] for b in own])
            c0 = np.array([b["com_m"] for b in own])
            v0 = np.array([b["velocity_m_s"] for b in own])
            M, C, V = m0.sum(), (m0[:, None] * c0).sum(0) / m0.sum(), \
                (m0[:, None] * v0).sum(0) / m0.sum()
            L0 = sum(np.asarray(b["angular_momentum_kg_m2_s"]) for b in own) \
                + (m0[:, None] * np.cross(c0 - C, v0 - V)).sum(0)
            s = np.isin(frame["mol"], [b["mol"] for b in own])
            sub = {c: a[s] for c, a in frame.items()}
            sub["mol"] = np.zeros(s.sum())
            Mf, com, P, L, _ = _body_state(sub, 0)
            assert Mf == pytest.approx(M, rel=1e-12)
            assert np.abs(P - M * (V + G * t)).max() <= 1e-10 * M * np.linalg.norm(V)
            assert np.abs(com - (C + V * t + 0.5 * G * t * t)).max() < 1e-9
            assert np.abs(L - L0).max() <= 1e-9 * np.linalg.norm(L0)


def test_errors(tmp_path):
    scene = stalkdem.Scene()
    scene.rotor.enabled = False
    scene.simulation.duration = 1e-4
    none = stalkdem.simulate(scene, progress=False)
    for flexible in (False, True):
        with pytest.raises(ExportError, match="no chopped segments"):
            lammps.write(none, tmp_path / "none", flexible=flexible)
    assert not (tmp_path / "none" / "lammps").exists()
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="plain_file"):
        lammps.write(default_run(), blocker)
    crop = copy.copy(real_crop())
    crop.results = [copy.copy(r) for r in crop.results[:2]]
    crop.results[1].origin = np.array([0.0, np.nan, 0.0])
    with pytest.raises(ExportError, match="stalk 1: origin"):
        lammps.write(crop, tmp_path)
    with pytest.raises(ExportError, match="time step"):
        lammps.write(default_run(), tmp_path, dt=-1.0)
