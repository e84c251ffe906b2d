"""exporters.handoff (the segments as rigid bodies of spheres) and exporters.liggghts:
LIGGGHTS (serial and mpirun -np 2) creates the bodies by its own insertion at their
times, and what it reads back matches stalkdem's segments."""
import copy
import json
import math
import os
import re
import shutil

import numpy as np
import pytest

import stalkdem
from stalkdem import layout as L
from stalkdem.rotor import blade_edge
from exporters import ExportError, handoff, liggghts, meshes
from conftest import default_run, housing_plate_ahead, require_program, run_program
from conftest import (CROP_PLANE_Z, assert_crop_bodies, crop_segments,
                      crop_stream_segments, no_segment_crop, no_segment_run)

#: LIGGGHTS's Monte-Carlo tries per template in the tests (the template's mass and
#: inertia are given, the Monte-Carlo result is not used; fewer tries start faster and
#: print a harmless warning)
TRIES = "1000"
# Tolerances [measured in brackets]: at entry, each body's mass (LIGGGHTS's body mass)
# 1e-12 relative [exact], momentum sum(m_i v_i) and spin 1e-10 relative [4e-14], centre
# of mass within the insertion region (2e-9 m) [1e-9 m]; thermo energies (printed to 15
# digits) 1e-9 relative [1e-14]; the knives in LIGGGHTS's mesh dump (printed to 6
# digits) on stalkdem's blade edges to 2e-6 m [6e-7 m]; a 2-rank run equal to the serial
# run to 1e-12 relative [bit-identical].
REL = 1e-10


def _stdbuf():
    return [shutil.which("stdbuf"), "-o0", "-e0"] if shutil.which("stdbuf") else []


def _run(folder, *var, mpi=False, timeout=120):
    """Run in.stalkdem in ``folder`` with ``-var`` pairs; its stdout."""
    exe = require_program("liggghts")
    args = [*_stdbuf()]   # unbuffered: an error message survives MPI_Abort
    if mpi:
        args += [_openmpi(), "--allow-run-as-root", "--oversubscribe", "-np", "2"]
    args += [exe, "-in", "in.stalkdem", "-log", "none", "-var", "templateTries", TRIES]
    for k, v in zip(var[::2], var[1::2]):
        args += ["-var", k, str(v)]
    p = run_program(args, cwd=folder, timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    return p.stdout


def _openmpi():
    """OpenMPI's launcher (LIGGGHTS is built with it; a pip mpich's mpirun may come
    first in PATH)."""
    for name in ("mpirun.openmpi", "orterun"):
        if shutil.which(name):
            return shutil.which(name)
    return require_program("mpirun.openmpi")


def _manifest(folder):
    return json.loads((folder / "bodies.json").read_text())


def _thermo(stdout):
    """{step: (atoms, keBodies, erotBodies, energy)} from LIGGGHTS's thermo lines."""
    rows = {}
    for line in stdout.split("\n"):
        f = line.split()
        if len(f) == 7 and re.fullmatch(r"\d+", f[0]):
            rows[int(f[0])] = (int(f[2]), float(f[3]), float(f[4]), float(f[5]))
    return rows


def _energy(row, template=True):
    """Kinetic energy (translation, rotation) of a manifest body, J: its rotation with
    the inertia of the body LIGGGHTS has (the template's principal moments in the frame
    of its quaternion: the sphere model), or with ``template=False`` with the segment's
    own inertia. The two differ by the sphere model's joint-gap and 2/5 m r^2 terms (see
    test_handoff_sphere_rule_mass_com_and_orientation): with the passive law's default
    run 5.7e-9 of the total energy [the template's: 1e-15 measured]."""
    v, w = np.array(row["velocity_m_s"]), np.array(row["angular_velocity_rad_s"])
    if template:
        R = handoff.quat_to_matrix(row["quaternion_wxyz"])
        inertia = R @ np.diag(row["template_moments_kg_m2"]) @ R.T
    else:
        inertia = np.array(row["inertia_kg_m2"])
    return 0.5 * row["mass_kg"] * v @ v, 0.5 * w @ inertia @ w


def _check_entries(folder, m, dt=None):
    """Every body at the end of its entry step (entries dump) against bodies.json:
    count, mass, momentum and spin to REL; returns {body: readback}."""
    dt = m["dt_s"] if dt is None else dt
    g = np.array(m["gravity_m_s2"])
    entries = liggghts.read_dump(folder / "entries.stalkdem")
    seen = {}
    for r in m["bodies"]:
        step = 1 + round(r["entry_time_s"] / dt)
        d = (step - 1) * dt - r["entry_time_s"]       # 0 at the written dt
        assert abs(d) <= 0.5 * dt * (1 + 1e-9)
        got = liggghts.read_bodies(entries[step], m)[r["body"]]
        assert got["spheres"] == r["spheres"]
        assert got["mass"] == pytest.approx(r["mass_kg"], rel=1e-12)
        assert got["mass_spread"] == 0.0
        P = r["mass_kg"] * (np.array(r["velocity_m_s"]) + g * d)
        assert np.abs(got["momentum"] - P).max() <= REL * np.linalg.norm(P)
        w = np.array(r["angular_velocity_rad_s"])
        assert np.abs(got["omega"] - w).max() <= REL * np.linalg.norm(w) + 1e-300
        com = np.array(r["com_m"]) + np.array(r["velocity_m_s"]) * d + 0.5 * g * d * d
        assert np.abs(got["com"] - com).max() <= 2 * liggghts.REGION_HALF + 1e-12
        if d == 0.0:     # every sphere where the hand-off has it (a shared template too)
            x = np.asarray(r["sphere_centres_m"])
            assert np.abs(got["positions"] - x).max() <= 2 * liggghts.REGION_HALF + 1e-12
        seen[r["body"]] = got
    assert len(seen) == len(m["bodies"])
    return seen


def _check_against_segments(m, pieces):
    """bodies.json rows against stalkdem's own segments [(piece, origin)] at entry."""
    assert len(m["bodies"]) == len(pieces)
    for row, (p, origin) in zip(m["bodies"], pieces):
        assert row["mass_kg"] == pytest.approx(p.mass, rel=1e-14)
        assert np.allclose(row["velocity_m_s"], p.velocity, rtol=1e-13, atol=1e-13)
        assert np.allclose(row["angular_velocity_rad_s"], p.angular_velocity,
                           rtol=1e-13, atol=1e-9)
        assert np.allclose(row["com_m"], p.com + origin, rtol=0, atol=1e-15)
        assert sum(row["sphere_masses_kg"]) == pytest.approx(p.mass, rel=1e-14)


# ------------------------------------------------------------------ the hand-off state
def test_handoff_sphere_rule_mass_com_and_orientation():
    r = default_run()
    h = handoff.at_end(r)
    segs = r.segments
    assert len(h.bodies) == len(segs) > 3
    for b, p in zip(h.bodies, segs):
        assert (b.first, b.last) == (p.first, p.last)
        assert b.masses.sum() == pytest.approx(p.mass, rel=1e-14)
        com = (b.masses[:, None] * b.centres).sum(0) / b.masses.sum()
        assert np.abs(com - p.com).max() < 1e-15
        assert np.all(b.masses > 0)
        # spheres at most one radius apart, every element end covered
        assert b.bond_lengths.max() <= b.radii.min() * (1 + 1e-9)
        assert b.spheres >= 3 * (b.last - b.first + 1)
        half = 0.5 * r.model.length[b.first] * r.final.t[b.first]
        assert np.abs(b.centres[0] - (r.final.c[b.first] - half)).max() < 1e-5
        # unit quaternion (scalar first) of the principal axes of the inertia tensor
        assert abs(np.linalg.norm(b.quaternion) - 1.0) < 1e-12
        R = b.rotation
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
        D = R.T @ p.inertia @ R
        scale = np.abs(p.inertia).max()
        assert np.abs(D - np.diag(np.diag(D))).max() < 1e-12 * scale
        assert np.allclose(np.diag(D), b.principal_moments, rtol=0, atol=1e-12 * scale)
        # the sphere model has the segment's inertia across its elements: exactly for
        # one element, to the spheres' own 2/5 m r^2 about the tilted element axes of a
        # bent segment otherwise [1e-8 relative measured], and to the shared joint
        # spheres: each sits at the mid-point of a joint gap g, so its mass, split
        # equally between the two element ends, is g/2 off both: m_joint (g/2)^2 per
        # joint [measured: 0.497 of the bound m_max sum(g^2)/2 used here; the passive
        # law's default run leaves a 136 um gap in segment 8..9: 1.8e-6 relative]
        Rs = R.T @ b.sphere_inertia @ R
        rtol = 1e-12 if b.first == b.last else 1e-6
        c, t, ln = r.final.c, r.final.t, r.model.length
        ends = 0.5 * ln[b.first:b.last + 1, None] * t[b.first:b.last + 1]
        gaps = np.linalg.norm((c[b.first + 1:b.last + 1] - ends[1:])
                              - (c[b.first:b.last] + ends[:-1]), axis=1)
        joint = b.masses.max() * (gaps ** 2).sum() / 2
        assert np.allclose(Rs[1:, 1:], D[1:, 1:], rtol=rtol,
                           atol=1e-12 * scale + joint)
        # rigid velocities of the spheres
        v = b.sphere_velocities
        assert np.allclose((b.masses[:, None] * v).sum(0) / b.mass, p.velocity,
                           rtol=1e-12, atol=1e-12)
    assert h.mass == pytest.approx(sum(p.mass for p in segs), rel=1e-14)


def test_handoff_stream_crossing():
    r = default_run()
    plane = 0.1
    h = handoff.stream(r, plane)
    assert h.mode == "stream" and len(h.bodies) + len(h.missing) == len(r.segments)
    times = [b.time for b in h.bodies]
    assert times == sorted(times)
    fr = r.frames
    for b in h.bodies:
        assert b.crossed
        # the centre of mass is on the plane (z is linear in time in free flight)
        assert b.com[2] == pytest.approx(plane, abs=1e-12)
        k = int(np.searchsorted(fr.time, b.time))
        assert fr.time[k - 1] <= b.time <= fr.time[k]
        m = r.model.mass[b.first:b.last + 1]
        zs = [(m * fr.c[j, b.first:b.last + 1, 2]).sum() / m.sum() for j in (k - 1, k)]
        assert zs[0] < plane <= zs[1]
        # the velocity at the crossing: the earlier frame's plus gravity since
        p0 = stalkdem.find_pieces(r.model, fr.state(k - 1))
        p0 = [p for p in p0 if p.first == b.first][0]
        assert np.allclose(b.velocity, p0.velocity + r.model.gravity * (b.time
                                                                         - fr.time[k - 1]),
                           rtol=1e-12, atol=1e-12)


def _states(bodies):
    """Hand-off bodies keyed (stalk, segment), as assert_crop_bodies takes them."""
    return {(b.stalk, b.segment): dict(time=b.time, mass=b.mass, momentum=b.momentum,
                                       com=b.com,
                                       angular_momentum=b.inertia @ b.angular_velocity)
            for b in bodies}


def test_handoff_crop_translated_shifted_and_numbered(crop_run):
    """A real crop's bodies: every segment of every stalk, placed by its stalk's origin
    and on the crop's clock by its time origin, numbered in one sequence by time; in
    stream mode the plane is in the world and each stalk's bodies are those of its own
    stream hand-off."""
    cr = crop_run
    segs = crop_segments(cr)
    h = handoff.at_end(cr)
    assert h.stalks == len(cr.results) and h.segments == len(h.bodies) == len(segs)
    assert [b.index for b in h.bodies] == list(range(len(h.bodies)))
    times = [b.time for b in h.bodies]
    assert times == sorted(times) and h.time == min(s.time for s in segs.values())
    assert sorted((b.stalk, b.segment) for b in h.bodies) == sorted(segs)   # unique ids
    for b in h.bodies:
        s = segs[(b.stalk, b.segment)]
        assert (b.first, b.last) == (s.first, s.last)
        assert b.time == pytest.approx(s.time, rel=0, abs=1e-15)
        assert np.allclose(b.com, s.com, rtol=0, atol=1e-15)
        assert np.array_equal(b.velocity, s.velocity)
        assert b.mass == pytest.approx(s.mass, rel=1e-14)
    assert_crop_bodies(_states(h.bodies), segs, h.gravity, "at-end hand-off")
    hs = handoff.stream(cr, CROP_PLANE_Z)
    crossed = {(b.stalk, b.segment) for b in hs.bodies}
    assert hs.stalks == len(cr.results) and hs.segments == len(segs)
    assert crossed.isdisjoint(hs.missing) and crossed | set(hs.missing) == set(segs)
    assert sum(b.crossed for b in hs.bodies) >= 50      # crossings interpolated
    assert_crop_bodies(_states(hs.bodies), crop_stream_segments(cr, hs.bodies),
                       hs.gravity, "stream hand-off")
    for k, r in enumerate(cr.results):
        one = handoff.stream(r, CROP_PLANE_Z)   # the stalk alone, placed as in the crop
        mine = [b for b in hs.bodies if b.stalk == k]
        assert [b.segment for b in mine] == [b.segment for b in one.bodies]
        assert [s for _, s in one.missing] == [s for st, s in hs.missing if st == k]
        for b, o in zip(mine, one.bodies):
            assert b.time == o.time and b.crossed == o.crossed
            assert np.array_equal(b.com, o.com) and np.array_equal(b.velocity, o.velocity)
            if b.crossed:
                assert b.com[2] == pytest.approx(CROP_PLANE_Z, abs=1e-12)
            assert b.time > r.time_origin


def test_handoff_errors_and_nothing_to_hand_on():
    none = no_segment_run()
    assert none.handoff_note() == ("the scene has no rotor (rotor.enabled = false), so "
                                   "nothing cut the stalk")
    assert default_run().handoff_note() is None
    h = handoff.at_end(none)
    assert h.empty and h.note == none.handoff_note()
    bad = copy.deepcopy(default_run())
    seg = bad.segments[1]
    bad.final.v[seg.first, 2] = np.nan
    with pytest.raises(ExportError, match="segment 1 .*non-finite"):
        handoff.at_end(bad)
    with pytest.raises(ExportError, match="plane"):
        handoff.stream(default_run(), float("nan"))
    far = handoff.stream(default_run(), 1e3)
    assert far.empty and "crosses the plane z = 1000.0 m" in far.note
    with pytest.raises(ExportError, match="no bending bonds"):
        liggghts.write(default_run(), "/nonexistent-never-created", flexible=True)
    with pytest.raises(ExportError, match="mode 'sideways'"):
        liggghts.write(default_run(), "/nonexistent-never-created", mode="sideways")


def test_no_segment_writes_a_note_and_an_empty_manifest(tmp_path):
    none = no_segment_run()
    folder = liggghts.write(none, tmp_path, mode="at-end")
    assert sorted(p.name for p in folder.iterdir()) == ["NOTHING_TO_HAND_ON.txt",
                                                        "bodies.json"]
    assert "no rotor" in (folder / "NOTHING_TO_HAND_ON.txt").read_text()
    m = _manifest(folder)
    assert m["bodies"] == [] and m["total_mass_kg"] == 0.0
    assert m["nothing_to_hand_on"] == none.handoff_note()
    # a stream plane nobody crosses and a crop of stalks with no segment: the same
    folder = liggghts.write(default_run(), tmp_path / "far", mode="stream", plane_z=1e3)
    assert "crosses the plane" in (folder / "NOTHING_TO_HAND_ON.txt").read_text()
    folder = liggghts.write(no_segment_crop(), tmp_path / "crop", mode="inflow")
    note = (folder / "NOTHING_TO_HAND_ON.txt").read_text()
    assert "none of the crop's 3 stalks" in note and "cut" in note


def test_unwritable_path_and_bad_housing(tmp_path):
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="plain_file"):
        liggghts.write(default_run(), blocker / "x")
    with pytest.raises(ExportError, match="housing .*not a file"):
        liggghts.write(default_run(), tmp_path, housing=tmp_path / "missing.stl")
    junk = tmp_path / "junk.stl"
    junk.write_text("not a mesh\n")
    with pytest.raises(ExportError, match="housing .*junk.stl"):
        liggghts.write(default_run(), tmp_path, housing=junk)
    assert not (tmp_path / "liggghts").exists()


def test_export_folder_layout_and_variables(tmp_path):
    folder = liggghts.write(default_run(), tmp_path)
    assert folder == (tmp_path / "liggghts").absolute()
    assert sorted(p.name for p in folder.iterdir()) == ["bodies.json", "in.stalkdem",
                                                        "post", "rotor.stl", "templates"]
    text = (folder / "in.stalkdem").read_text()
    for var in ("youngsModulus", "poissonsRatio", "restitution", "friction", "gravity",
                "dt", "runTime", "rotorPeriod", "advanceSpeed"):
        assert re.search(rf"^variable {var} +index ", text, re.M), var
    head = text[:text.index("atom_style")]
    assert "pair_style" not in head       # the variables come first
    for needed in ("fix ms all multisphere", "particletemplate/multisphere",
                   "insert/pack", "processors * * *", "move/mesh mesh rotor rotate",
                   "move/mesh mesh rotor linear", "ke/multisphere"):
        assert needed in text, needed
    # no step count is written as a literal: every run and start step comes from a time
    assert not re.search(r"^run \d", text, re.M)
    assert not re.search(r"start \d", text)
    assert [p.name for p in tmp_path.iterdir()] == ["liggghts"]


# ------------------------------------------------------------------ LIGGGHTS runs
@pytest.fixture(scope="module")
def at_end_run(tmp_path_factory):
    r = default_run()
    folder = liggghts.write(r, tmp_path_factory.mktemp("lig"), mode="at-end")
    out = _run(folder, "runTime", 0.003, "thermoInterval", 1e-6)
    return r, folder, out


def test_liggghts_at_end_reads_back(at_end_run):
    r, folder, out = at_end_run
    m = _manifest(folder)
    _check_against_segments(m, [(p, np.zeros(3)) for p in r.segments])
    assert all(b["entry_step"] == 1 for b in m["bodies"])
    _check_entries(folder, m)
    # energies: exactly the inserted bodies' (LIGGGHTS's ke/multisphere, erotate)
    th = _thermo(out)
    assert th[0][0] == 0 and th[0][3] == 0.0
    ke = sum(_energy(b)[0] for b in m["bodies"])
    er = sum(_energy(b)[1] for b in m["bodies"])
    atoms, k1, e1, tot = th[1]
    assert atoms == m["spheres"]
    assert k1 == pytest.approx(ke, rel=1e-9) and tot == pytest.approx(ke + er, rel=1e-9)
    # and the template's rotational energy is the segments' to the sphere model's terms
    er_seg = sum(_energy(b, template=False)[1] for b in m["bodies"])
    assert er == pytest.approx(er_seg, rel=1e-6)
    # the knives in LIGGGHTS where stalkdem has the blades, at every dump
    t1, dt = m["stalkdem_time_of_step1_s"], m["dt_s"]
    checked = 0
    for stl in sorted((folder / "post").glob("rotor_*.stl")):
        step = int(stl.stem.split("_")[1])
        pts = meshes.read_triangles(stl).reshape(-1, 3)
        for b in range(r.scene.rotor.blades):
            e = np.array(blade_edge(r.model.rotor, b, t1 + (step - 1) * dt))
            for p in (e[:3], e[3:]):        # hub and tip of the cutting edge (x = 0)
                assert np.linalg.norm(pts[:, 1:] - p[1:], axis=1).min() < 2e-6, step
        checked += 1
    assert checked >= 3


def test_liggghts_mpi_equals_serial(at_end_run, tmp_path):
    r, serial, _ = at_end_run
    folder = liggghts.write(r, tmp_path, mode="at-end")
    out = _run(folder, "runTime", 0.003, "thermoInterval", 1e-6, mpi=True)
    assert "1 by 1 by 2 MPI processor grid" in out or "2 by 1 by 1" in out \
        or "1 by 2 by 1" in out
    m = _manifest(folder)
    _check_entries(folder, m)
    a = liggghts.read_dump(serial / "dump.stalkdem")
    b = liggghts.read_dump(folder / "dump.stalkdem")
    assert sorted(a) == sorted(b) and len(a) >= 3
    for step in a:
        A, B = liggghts.read_bodies(a[step], m), liggghts.read_bodies(b[step], m)
        every = [row["body"] for row in m["bodies"]] if step >= 1 else []
        assert sorted(A) == sorted(B) == every
        for k in A:
            assert A[k]["spheres"] == B[k]["spheres"]
            assert A[k]["mass"] == B[k]["mass"]
            p = np.linalg.norm(A[k]["momentum"])
            assert np.abs(A[k]["momentum"] - B[k]["momentum"]).max() <= 1e-12 * p
            assert np.abs(A[k]["omega"] - B[k]["omega"]).max() <= \
                1e-12 * np.linalg.norm(A[k]["omega"]) + 1e-300


def test_liggghts_stream_inserts_in_simulated_time(tmp_path):
    r = default_run()
    plane = 0.1
    folder = liggghts.write(r, tmp_path / "a", mode="stream", plane_z=plane)
    m = _manifest(folder)
    h = handoff.stream(r, plane)
    assert [b["segment"] for b in m["bodies"]] == [b.segment for b in h.bodies]
    steps = [b["entry_step"] for b in m["bodies"]]
    assert steps[0] == 1 and steps == sorted(steps) and len(set(steps)) > 3
    out = _run(folder, "runTime", 0.0005, "thermoInterval", 1e-6)
    _check_entries(folder, m)
    th = _thermo(out)
    # only the bodies that have entered exist and count in the energy (the old export
    # had every body from step 0 and counted them all in the thermo ke)
    for step in sorted({1, *steps, *(s - 1 for s in steps if s > 1)}):
        inside = [b for b in m["bodies"] if b["entry_step"] <= step]
        atoms, ke, er, tot = th[step]
        assert atoms == sum(b["spheres"] for b in inside), step
        if step == 1:
            e = sum(sum(_energy(b)) for b in inside)
            assert tot == pytest.approx(e, rel=1e-9)
        if step > 1 and step in steps:          # an entry adds its body's energy
            new = sum(sum(_energy(b)) for b in m["bodies"] if b["entry_step"] == step)
            # and gravity works on the bodies already inside over that step, m g.v dt
            # (v at mid-step): with the passive law's run up to 4.5e-6 of the entering
            # energy, where the seed law's test allowed 1e-6 without it [1e-15 with it]
            dt, g = m["dt_s"], np.array(m["gravity_m_s2"])
            work = sum(b["mass_kg"] * dt * g @ (np.array(b["velocity_m_s"]) + g * (
                (step - 1.5) * dt - b["entry_time_s"]))
                for b in m["bodies"] if b["entry_step"] < step)
            assert tot - th[step - 1][3] == pytest.approx(new + work, rel=1e-9,
                                                          abs=1e-12 * tot)
    # every body entered within half a step of its crossing, carried there in free
    # flight (its centre of mass a half step's flight from the plane at most)
    for b, x in zip(m["bodies"], h.bodies):
        assert abs(b["time_s"] - x.time) <= 0.5 * m["dt_s"] * (1 + 1e-9)
        assert abs(b["com_m"][2] - plane) <= np.linalg.norm(x.velocity) * m["dt_s"]
    # -var dt keeps the schedule in simulated time: each body enters within half a
    # step of its time, carried there in free flight, its momentum and spin exact
    dt2 = 1.7e-6
    other = liggghts.write(r, tmp_path / "b", mode="stream", plane_z=plane)
    _run(other, "runTime", 0.0005, "dt", dt2)
    _check_entries(other, m, dt=dt2)


def _readback(m, seen):
    """What LIGGGHTS has of every body at the end of its entry step (_check_entries's
    ``seen``), keyed (stalk, segment), for assert_crop_bodies: its mass, momentum,
    centre of mass, and its spin as stalkdem's angular momentum (the segment's inertia
    at entry from bodies.json times LIGGGHTS's omega), at the step's time."""
    t1, dt = m["stalkdem_time_of_step1_s"], m["dt_s"]
    return {(r["stalk"], r["segment"]): dict(
        time=t1 + (r["entry_step"] - 1) * dt, mass=seen[r["body"]]["mass"],
        momentum=seen[r["body"]]["momentum"], com=seen[r["body"]]["com"],
        angular_momentum=np.array(r["inertia_kg_m2"]) @ seen[r["body"]]["omega"])
        for r in m["bodies"]}


def _written(m):
    """bodies.json's rows, keyed (stalk, segment), for assert_crop_bodies."""
    return {(r["stalk"], r["segment"]): dict(
        time=r["time_s"], mass=r["mass_kg"], com=r["com_m"],
        momentum=r["mass_kg"] * np.array(r["velocity_m_s"]),
        angular_momentum=r["angular_momentum_kg_m2_s"]) for r in m["bodies"]}


#: LIGGGHTS's centre of mass of an inserted body: anywhere in its insertion region
ENTRY_COM_TOL = 2 * liggghts.REGION_HALF + 1e-12


def test_liggghts_crop_serial_and_mpi(crop_run, tmp_path):
    """The real crop (50 stalks, 257 segments) at the end of each stalk's window: every
    stalk's bodies enter at its end time (crop time), with the knives; serial and on two
    ranks LIGGGHTS has, at each body's entry, the crop's segments: count, mass, momentum
    and spin to 1e-10 (each body and the totals), and the two runs agree."""
    cr = crop_run
    segs = crop_segments(cr)
    folder = liggghts.write(cr, tmp_path / "serial", mode="at-end")
    m = _manifest(folder)
    g = m["gravity_m_s2"]
    assert m["stalks"] == len(cr.results) and len(m["bodies"]) == len(segs)
    assert_crop_bodies(_written(m), segs, g, "bodies.json")
    # the stalks' bodies enter at their stalks' end times (crop time), to half a step
    dt, t1 = m["dt_s"], m["stalkdem_time_of_step1_s"]
    for row in m["bodies"]:
        end = segs[(row["stalk"], row["segment"])].time
        assert row["entry_step"] == 1 + round((end - t1) / dt)
        assert abs(row["time_s"] - end) <= 0.5 * dt * (1 + 1e-9)
        assert sum(row["sphere_masses_kg"]) == pytest.approx(row["mass_kg"], rel=1e-14)
    assert len({row["entry_step"] for row in m["bodies"]}) > 10
    # alike bodies share a template (here the many single elements)
    assert len({row["template"] for row in m["bodies"]}) < len(m["bodies"])
    _run(folder, "runTime", 1e-5)
    serial = _check_entries(folder, m)
    assert_crop_bodies(_readback(m, serial), segs, g, "LIGGGHTS at entry",
                       com_tol=ENTRY_COM_TOL)
    par = liggghts.write(cr, tmp_path / "mpi", mode="at-end")
    _run(par, "runTime", 1e-5, mpi=True)
    mpi = _check_entries(par, m)
    assert_crop_bodies(_readback(m, mpi), segs, g, "LIGGGHTS on 2 ranks at entry",
                       com_tol=ENTRY_COM_TOL)
    for k in serial:
        assert serial[k]["spheres"] == mpi[k]["spheres"]
        assert serial[k]["mass"] == mpi[k]["mass"]
        assert np.abs(serial[k]["momentum"] - mpi[k]["momentum"]).max() <= \
            1e-12 * np.linalg.norm(serial[k]["momentum"])


def test_liggghts_crop_stream(crop_run, tmp_path):
    """The real crop in stream mode: each segment enters at its crossing of z = 0.5 m
    (world frame, crop time; three quarters of them cross it within their stalks'
    windows), every crop segment either entered or listed as missing; LIGGGHTS has, at
    each body's entry, stalkdem's segment as it flies there from its stalk's last saved
    frame before: count, mass, momentum and spin to 1e-10."""
    cr = crop_run
    segs = crop_segments(cr)
    h = handoff.stream(cr, CROP_PLANE_Z)
    folder = liggghts.write(cr, tmp_path, mode="stream", plane_z=CROP_PLANE_Z)
    m = _manifest(folder)
    assert m["segments_of_run"] == len(segs)
    keys = {(r["stalk"], r["segment"]) for r in m["bodies"]}
    assert keys | {tuple(k) for k in m["missing_segments"]} == set(segs)
    assert len(keys) == len(m["bodies"]) > len(segs) // 2
    assert len({row["entry_step"] for row in m["bodies"]}) > 50
    want = crop_stream_segments(cr, h.bodies)
    g = m["gravity_m_s2"]
    assert_crop_bodies(_written(m), want, g, "bodies.json")
    _run(folder, "runTime", 1e-5)
    assert_crop_bodies(_readback(m, _check_entries(folder, m)), want, g,
                       "LIGGGHTS at entry", com_tol=ENTRY_COM_TOL)


def test_liggghts_inflow_is_statistical(tmp_path):
    r = default_run()
    inf = handoff.inflow(r, 0.1)
    assert sum(c.mass_fraction for c in inf.classes) == pytest.approx(1.0, rel=1e-14)
    assert sum(c.count for c in inf.classes) == len(inf.source.bodies)
    assert inf.mass_flow == pytest.approx(inf.source.mass / r.final.time, rel=1e-14)
    folder = liggghts.write(r, tmp_path, mode="inflow", plane_z=0.1)
    m = _manifest(folder)
    assert m["inflow"]["statistical"] is True
    run_time = 0.04
    out = _run(folder, "runTime", run_time)
    done = re.findall(r"a total of (\d+) particle templates \(mass (\S+)\) inserted", out)
    n, mass = int(done[-1][0]), float(done[-1][1])
    dt = m["dt_s"]
    per = liggghts.per_insertion(inf)
    every = round(per * inf.mean_body_mass / inf.mass_flow * (1 + liggghts.INTERVAL_SLACK)
                  / dt)
    total_steps = 1 + round(run_time / dt)
    assert n == per * (1 + (total_steps - 1) // every)
    masses = [c.template.mass for c in inf.classes]
    assert min(masses) * n <= mass <= max(masses) * n


#: after the first cut, the knife pushing the segment it has just released: hand-off
#: then, and LIGGGHTS runs this long (the segment flies a few cm: no wall is reached)
ROTOR_HANDOFF_AFTER_CUT = 2e-5
ROTOR_RUN_TIME = 0.001


def test_liggghts_rotor_goes_on_throwing(tmp_path):
    """Handed off while the knife still pushes the segment it has just cut free (the
    default scene 20 us after its first cut: blade 0 on element 10, the bottom of
    segment 10-14, at 1.1 m/s), the knife mesh keeps throwing it in LIGGGHTS: after
    1 ms its momentum and kinetic energy are far above those of the same body run
    without the rotor (which only falls)."""
    scene = stalkdem.Scene()
    first_cut = float(default_run().cuts[0, L.CUT_TIME])
    scene.simulation.duration = first_cut + ROTOR_HANDOFF_AFTER_CUT
    r = stalkdem.simulate(scene, progress=False)
    pushed = int(r.contact[-1, 0, L.CT_ELEMENT])
    assert pushed >= 0, "the hand-off wants the knife on a segment"
    got = {}
    for rotor in (True, False):
        folder = liggghts.write(r, tmp_path / str(rotor), rotor=rotor)
        out = _run(folder, "runTime", ROTOR_RUN_TIME)
        m = _manifest(folder)
        dump = liggghts.read_dump(folder / "dump.stalkdem")
        got[rotor] = (liggghts.read_bodies(dump[max(dump)], m), _thermo(out), m)
    (with_r, th_r, m), (without, th_n, _) = got[True], got[False]
    k = next(row["body"] for row in m["bodies"]
             if row["first_element"] <= pushed <= row["last_element"])
    p_free = without[k]["momentum"]
    assert np.linalg.norm(with_r[k]["momentum"] - p_free) > 0.5 * np.linalg.norm(p_free)
    last = max(th_r)
    assert th_r[last][3] > 2 * th_n[last][3]        # the knife put energy in


HOUSING_RUN_TIME = 0.004


def test_liggghts_housing_is_a_wall(tmp_path):
    """A housing plate across the first body's path turns it back; without the housing
    it flies on. The housing advances with the machine (2.7 m/s in +z), so "back" is in
    the machine's frame: the body's vz - 2.7 m/s. The first body is the one of least z:
    with the passive law's default run element 2 at z = 0.05 m, flying at 5.1 m/s in +z
    (2.4 m/s towards the plate), so the plate is put 1 ms of that approach plus the
    body's reach ahead of it (it was at a fixed z = 0.23 m for the seed law's body at
    20 m/s, which also bounced back in the ground's frame: at 5.1 m/s with restitution
    0.5 this one, measured, leaves the plate at +1.5 m/s, still forward)."""
    r = default_run()
    stl, first_body, approach, advance = housing_plate_ahead(r, tmp_path)
    vz = {}
    for name, housing in (("with", stl), ("without", None)):
        folder = liggghts.write(r, tmp_path / name, rotor=False, housing=housing)
        _run(folder, "runTime", HOUSING_RUN_TIME)
        m = _manifest(folder)
        assert (folder / "housing.stl").exists() == (housing is not None)
        dump = liggghts.read_dump(folder / "dump.stalkdem")
        b = liggghts.read_bodies(dump[max(dump)], m)
        first = min(m["bodies"], key=lambda row: row["com_m"][2])["body"]
        assert m["bodies"][first - 1]["com_m"] == first_body.com.tolist()
        vz[name] = b[first]["momentum"][2] / m["bodies"][first - 1]["mass_kg"] - advance
    assert vz["without"] > 0.5 * approach and vz["with"] < -0.1 * approach
