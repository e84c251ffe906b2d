"""exporters.yade: YADE builds the exported clumps (or flexible chains) at their hand-off
times and what it reads back matches stalkdem's segments; clumps stay stable for 1e6
steps and come to rest on a dissipative contact of the stated restitution; flexible
chains carry the true angular momentum and spring back at stalkdem's frequency."""
import dataclasses
import json
import math
import re

import numpy as np
import pytest
from scipy.optimize import brentq

import stalkdem
from stalkdem import layout as L
from stalkdem.rotor import blade_edge
from exporters import ExportError, handoff, meshes, yade
from conftest import default_run, housing_plate_ahead, require_program, run_program
from conftest import (CROP_PLANE_Z, assert_crop_bodies, crop_segments,
                      crop_stream_segments, no_segment_crop, no_segment_run)

STEPS = 200
# Tolerances [measured]: clump mass and centre = the segment's (members carry the
# hand-off masses) 1e-12 relative [1e-16]; velocity (YADE keeps it half a step back:
# v - g dt/2) and spin as written 1e-10 [exact]; after STEPS steps momentum p0 + M g t
# 1e-10 of |p| [1e-16], angular momentum conserved (no torque in free flight) 1e-9
# relative [1e-13], clump members rigid 1e-12 m [1e-17 m].
#
# Flexible chain: free-free bending frequency of the whole stalk (15 elements) in YADE
# vs stalkdem within FREQ_RTOL (two bonds and a centre node per element).
FREQ_RTOL = 0.02
#: the 1e6-step run: energy never above its start by more than this
ENERGY_RISE = 0.01


def _yade(folder, *args, timeout=120):
    exe = require_program("yade")
    p = run_program([exe, "-n", "-x", "stalkdem.py", *map(str, args)], cwd=folder,
                    timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return json.loads((folder / args[1]).read_text()) if len(args) > 1 else None


def _dt(folder):
    return float(re.search(r"^DT = (\S+)", (folder / "stalkdem.py").read_text(),
                           re.M).group(1))


def _check_clump(built, b, g, dt):
    """A clump as YADE built it against the hand-off body b."""
    assert built["members"] == b.spheres
    assert built["mass"] == pytest.approx(b.mass, rel=1e-12)
    assert sum(built["member_mass"]) == pytest.approx(b.mass, rel=1e-12)
    assert np.allclose(built["pos"], b.com, rtol=0, atol=1e-12)
    v = np.asarray(built["vel"]) + 0.5 * g * dt          # YADE: half a step back
    P = b.mass * b.velocity
    assert np.abs(b.mass * v - P).max() <= 1e-10 * np.linalg.norm(P)
    w = np.asarray(built["angVel"])
    assert np.abs(w - b.angular_velocity).max() <= 1e-10 * np.linalg.norm(
        b.angular_velocity) + 1e-300
    # the clump's moments: the sphere model's, the smallest raised to the middle one
    I = np.sort(np.linalg.eigvalsh(b.sphere_inertia))
    assert np.allclose(sorted(built["inertia"]), [I[1], I[1], I[2]], rtol=1e-6)
    # its angular momentum: the clump's inertia (the sphere model's, smallest moment
    # raised) times w, and that is stalkdem's I w (every segment here spins across its
    # axis) to the sphere model's joint-gap term: each shared joint sphere sits at the
    # mid-point of a joint gap (see test_handoff_sphere_rule_mass_com_and_orientation);
    # with the passive law's default run the 136 um gap of segment 8..9 makes that
    # 1.8e-6 of |L|, where the seed law's run asserted 1e-6 against I w directly
    L = b.inertia @ b.angular_velocity
    vals, vecs = np.linalg.eigh(b.sphere_inertia)
    vals[0] = vals[1]
    L_clump = vecs @ np.diag(vals) @ vecs.T @ b.angular_velocity
    assert np.abs(np.asarray(built["angMom"]) - L_clump).max() <= \
        1e-9 * np.linalg.norm(L)
    assert np.abs(L_clump - L).max() <= 1e-5 * np.linalg.norm(L)


def test_script_layout_and_errors(tmp_path):
    folder = yade.write(default_run(), tmp_path)
    assert folder == (tmp_path / "yade").absolute()
    assert sorted(p.name for p in folder.iterdir()) == ["bodies.json", "rotor.stl",
                                                        "stalkdem.py"]
    text = (folder / "stalkdem.py").read_text()
    for name in ("YOUNG", "POISSON", "FRICTION", "RESTITUTION", "CONTACT_TIME",
                 "DAMPING", "GRAVITY", "DT", "ROTOR"):
        assert re.search(rf"^{name} = ", text, re.M), name
    compile(text, "stalkdem.py", "exec")
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="plain_file"):
        yade.write(default_run(), blocker)
    with pytest.raises(ExportError, match="inflow"):
        yade.write(default_run(), tmp_path / "x", mode="inflow")
    with pytest.raises(ExportError, match="flexible"):
        yade.write(default_run(), tmp_path / "x", mode="stream", plane_z=0.1,
                   flexible=True)
    with pytest.raises(ExportError, match="housing"):
        yade.write(default_run(), tmp_path / "x", housing=tmp_path / "none.stl")
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


def test_no_segment_writes_a_note_and_an_empty_manifest(tmp_path):
    none = no_segment_run()
    for flexible in (False, True):
        folder = yade.write(none, tmp_path / str(flexible), flexible=flexible)
        assert sorted(p.name for p in folder.iterdir()) == ["NOTHING_TO_HAND_ON.txt",
                                                            "bodies.json"]
        assert none.handoff_note() in (folder / "NOTHING_TO_HAND_ON.txt").read_text()
        m = json.loads((folder / "bodies.json").read_text())
        assert m["bodies"] == [] and m["total_mass_kg"] == 0.0
    folder = yade.write(no_segment_crop(), tmp_path / "crop")
    note = (folder / "NOTHING_TO_HAND_ON.txt").read_text()
    assert "none of the crop's 3 stalks" in note and "cut" in note


def test_yade_clumps_read_back(tmp_path):
    r = default_run()
    h = handoff.at_end(r)
    folder = yade.write(r, tmp_path)
    out = _yade(folder, STEPS, "out.json")
    dt = out["dt"]
    assert out["bodies"] == len(h.bodies) == len(r.segments) == len(out["built"])
    t = out["time"]
    assert out["iter"] == STEPS and t == pytest.approx(STEPS * dt, rel=1e-12)
    g = np.asarray(r.model.gravity)
    P1 = np.zeros(3)
    for b, p, built, after in zip(h.bodies, r.segments, out["built"], out["after"]):
        assert built["iter"] == 0 and (b.first, b.last) == (p.first, p.last)
        _check_clump(built, b, g, dt)
        assert np.allclose(b.velocity, p.velocity, rtol=1e-14, atol=1e-14)
        P1 += after["mass"] * np.asarray(after["vel"])
        # free flight (no wall or knife within reach in STEPS steps): parabola,
        # angular momentum kept, members rigid
        assert np.allclose(after["pos"], b.com + b.velocity * t + 0.5 * g * t * t,
                           rtol=0, atol=1e-9)
        L0, L1 = np.asarray(built["angMom"]), np.asarray(after["angMom"])
        assert np.abs(L1 - L0).max() <= 1e-9 * np.linalg.norm(L0) + 1e-20
        x0, x1 = np.asarray(built["member_pos"]), np.asarray(after["member_pos"])
        assert np.abs(x0 - b.centres).max() < 1e-12
        D0 = np.linalg.norm(x0[:, None] - x0[None], axis=-1)
        D1 = np.linalg.norm(x1[:, None] - x1[None], axis=-1)
        assert np.abs(D1 - D0).max() <= 1e-12
    P = h.momentum
    # after t the leapfrog velocity is v(t - dt/2)
    assert np.abs(P1 - (P + h.mass * g * (t - 0.5 * dt))).max() <= 1e-10 * np.linalg.norm(P)


def _written(m):
    """bodies.json's rows (rigid), keyed (stalk, segment), for assert_crop_bodies."""
    return {(r["stalk"], r["segment"]): dict(
        time=r["time"], mass=r["mass"], com=r["com"],
        momentum=r["mass"] * np.asarray(r["vel"]),
        angular_momentum=np.asarray(r["inertia"]) @ np.asarray(r["angvel"]))
        for r in m["bodies"]}


def _crop_clumps(folder, h):
    """Run a crop's clump export until its last body has entered; check every clump as
    YADE built it against its hand-off body carried to its entry step (_check_clump)
    and return what YADE has at entry, keyed (stalk, segment), for assert_crop_bodies:
    mass, momentum (YADE's velocity is half a step back), centre of mass, and its spin
    as stalkdem's angular momentum (the segment's inertia at entry, from bodies.json,
    times YADE's angVel)."""
    m = json.loads((folder / "bodies.json").read_text())
    dt = m["dt_s"]
    out = _yade(folder, max(row["entry_iter"] for row in m["bodies"]) + 1, "out.json")
    assert len(out["built"]) == len(h.bodies) == len(m["bodies"])
    rows = {row["body"]: row for row in m["bodies"]}
    g = np.asarray(h.gravity)
    got = {}
    for built in out["built"]:
        row = rows[built["body"]]
        b = h.bodies[built["body"] - 1]
        assert (row["stalk"], row["segment"]) == (b.stalk, b.segment)
        assert built["iter"] == row["entry_iter"] == round((b.time - h.time) / dt)
        # the body carried to its entry step's time, then built exactly
        t = h.time + row["entry_iter"] * dt
        _check_clump(built, handoff.propagate(b, t - b.time, g), g, dt)
        got[(b.stalk, b.segment)] = dict(
            time=t, mass=built["mass"], com=built["pos"],
            momentum=built["mass"] * (np.asarray(built["vel"]) + 0.5 * g * dt),
            angular_momentum=np.asarray(row["inertia"]) @ np.asarray(built["angVel"]))
    return got


def test_yade_crop_clumps_enter_at_their_stalks_end_times(crop_run, tmp_path):
    """The real crop (50 stalks, 257 segments) at the end of each stalk's window, with
    the knives: every clump enters at its stalk's end time (crop time, to half a step)
    and YADE has, at each body's entry, the crop's segments: count, mass, momentum and
    spin to 1e-10 (each body and the totals)."""
    cr = crop_run
    segs = crop_segments(cr)
    h = handoff.at_end(cr)
    folder = yade.write(cr, tmp_path)
    m = json.loads((folder / "bodies.json").read_text())
    assert m["stalks"] == len(cr.results) and m["segments_of_run"] == len(segs)
    g = m["gravity_m_s2"]
    assert_crop_bodies(_written(m), segs, g, "bodies.json")
    dt, t0 = m["dt_s"], m["stalkdem_time_of_yade_time0_s"]
    for row in m["bodies"]:
        end = segs[(row["stalk"], row["segment"])].time
        assert row["entry_iter"] == round((end - t0) / dt)
    assert len({row["entry_iter"] for row in m["bodies"]}) > 10
    assert_crop_bodies(_crop_clumps(folder, h), segs, g, "YADE at entry")


def test_yade_crop_stream_enters_at_crossing_times(crop_run, tmp_path):
    """The real crop in stream mode (z = 0.5 m, world frame): each clump enters at its
    crossing time (crop time), every crop segment either entered or listed as missing;
    YADE has, at each body's entry, stalkdem's segment as it flies there from its
    stalk's last saved frame before: count, mass, momentum and spin to 1e-10."""
    cr = crop_run
    segs = crop_segments(cr)
    h = handoff.stream(cr, CROP_PLANE_Z)
    folder = yade.write(cr, tmp_path, mode="stream", plane_z=CROP_PLANE_Z)
    m = json.loads((folder / "bodies.json").read_text())
    keys = {(row["stalk"], row["segment"]) for row in m["bodies"]}
    assert len(keys) == len(m["bodies"]) > len(segs) // 2        # unique ids
    assert keys | {tuple(k) for k in m["missing_segments"]} == set(segs)
    assert len({row["stalk"] for row in m["bodies"]}) == len(cr.results)
    want = crop_stream_segments(cr, h.bodies)
    g = m["gravity_m_s2"]
    assert_crop_bodies(_written(m), want, g, "bodies.json")
    assert_crop_bodies(_crop_clumps(folder, h), want, g, "YADE at entry")


def test_yade_clumps_stable_for_1e6_steps_and_come_to_rest(tmp_path):
    """The default scene's clumps for 1e6 steps of the written step (0.36 s), walls
    only: the old export (frictional law, no dissipation) spun a clump up to 3e6 rad/s
    and gained 2800 times its energy; this one never rises and dissipates [measured
    with the seed law's run: the energy falls monotonically to 4 % of its start, the
    kinetic energy to 3.6 %, the fastest body from 65 to 11 m/s; with the passive law's
    run (slower bodies, less to lose at each wall hit) the kinetic energy to 5.5 %]."""
    r = default_run()
    folder = yade.write(r, tmp_path, rotor=False)
    out = _yade(folder, 1000000, "out.json", 10000, timeout=300)
    E = np.array([s["kinetic"] + s["potential"] for s in out["series"]])
    assert out["series"][0]["iter"] == 0 and len(E) >= 100
    assert E.max() <= (1 + ENERGY_RISE) * E[0]
    assert E[-1] < 0.1 * E[0]
    K = [s["kinetic"] for s in out["series"]]
    assert K[-1] < 0.1 * K[0]
    v0 = max(np.linalg.norm(b["vel"]) for b in out["built"])
    assert max(np.linalg.norm(a["vel"]) for a in out["after"]) < 0.25 * v0


def test_yade_restitution(tmp_path):
    """One segment laid flat 1 mm above the floor, falling at 1 m/s with no spin and no
    gravity: it rebounds with the restitution of YADE's viscoelastic contact with no
    tension, computed here from the law's spring and dashpot (k/m = (pi^2 + ln^2 e) /
    tc^2, c/m = -2 ln e / tc): 0.550 for e = 0.5."""
    r = default_run()
    b = handoff.at_end(r).bodies[0]
    assert b.first == b.last
    axis = b.centres[-1] - b.centres[0]
    axis /= np.linalg.norm(axis)
    # turn the body so its axis lies along x, on the floor
    v = np.cross(axis, [1.0, 0.0, 0.0])
    s, c = np.linalg.norm(v), float(axis @ [1.0, 0.0, 0.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    R = np.eye(3) + K + K @ K * ((1 - c) / s ** 2)
    com = np.array([0.0, b.radii.max() + 1e-3, 0.0])
    flat = dataclasses.replace(b, time=0.0, com=com,
                               centres=(b.centres - b.com) @ R.T + com,
                               velocity=np.array([0.0, -1.0, 0.0]),
                               angular_velocity=np.zeros(3), inertia=R @ b.inertia @ R.T)
    h = handoff.Handoff(mode="at_end", plane_z=None, time=0.0, gravity=np.zeros(3),
                        bodies=[flat], missing=[], segments=1)
    folder = yade.write_handoff(r, h, tmp_path, rotor=False)
    steps = int(2e-3 / _dt(folder))
    out = _yade(folder, steps, "out.json")
    e_yade = out["after"][0]["vel"][1] / 1.0
    L = math.log(yade.RESTITUTION)
    tc = json.loads((folder / "bodies.json").read_text())["contact_time_s"]
    k, cdamp = (math.pi ** 2 + L ** 2) / tc ** 2, -2 * L / tc
    w0 = math.sqrt(k)
    z = cdamp / (2 * w0)
    wd = w0 * math.sqrt(1 - z * z)

    def x(t):      # penetration of a unit-speed impact
        return math.exp(-z * w0 * t) * math.sin(wd * t) / wd

    def xd(t):
        return math.exp(-z * w0 * t) * (math.cos(wd * t) - z * w0 / wd * math.sin(wd * t))

    t_sep = brentq(lambda t: k * x(t) + cdamp * xd(t), 0.5 * math.pi / wd, math.pi / wd)
    e_expected = -xd(t_sep)
    # at the written step YADE's rebound lies 2.6 % above the oscillator's; it converges
    # at first order in dt [measured 0.5646, 0.5566, 0.5528, 0.5510 at dt/1, /2, /4, /8
    # against 0.5503]
    assert e_yade == pytest.approx(e_expected, rel=0.04), (e_yade, e_expected)
    assert yade.RESTITUTION < e_yade < 0.6


#: after the first cut, the knife pushing the segment it has just released: hand-off
#: then, and YADE runs this long (no wall reached)
ROTOR_HANDOFF_AFTER_CUT = 2e-5
ROTOR_RUN_TIME = 0.001


def test_yade_rotor_goes_on_throwing_and_housing_is_a_wall(tmp_path):
    """Handed off while the knife still pushes the segment it has just cut free (the
    default scene 20 us after its first cut), YADE's knife facets, turning where
    stalkdem has the blades, keep throwing it: after 1 ms its momentum is far from that
    of the same body without the rotor. And a housing plate across the first body's
    path turns it back in the machine's frame (the housing advances at 2.7 m/s with the
    shaft), while without it the body flies on; the plate is placed from the body's
    position and speed (it was a fixed z = 0.23 m for the seed law's body at 20 m/s; the
    passive law's first body flies at 5.1 m/s from z = 0.05 m)."""
    scene = stalkdem.Scene()
    scene.simulation.duration = float(default_run().cuts[0, L.CUT_TIME]) \
        + ROTOR_HANDOFF_AFTER_CUT
    r = stalkdem.simulate(scene, progress=False)
    pushed = int(r.contact[-1, 0, L.CT_ELEMENT])
    assert pushed >= 0, "the hand-off wants the knife on a segment"
    got = {}
    for rotor in (True, False):
        folder = yade.write(r, tmp_path / str(rotor), rotor=rotor)
        steps = int(ROTOR_RUN_TIME / _dt(folder))
        out = _yade(folder, steps, "out.json")
        m = json.loads((folder / "bodies.json").read_text())
        k = next(i for i, row in enumerate(m["bodies"])
                 if row["first"] <= pushed <= row["last"])
        a = out["after"][k]
        got[rotor] = a["mass"] * np.asarray(a["vel"])
        if rotor:   # the knives where stalkdem has the blades after the run
            t = m["stalkdem_time_of_yade_time0_s"] + out["time"]
            pts = np.array(out["knives_after"]).reshape(-1, 3)
            for blade in range(r.scene.rotor.blades):
                e = np.array(blade_edge(r.model.rotor, blade, t))
                for p in (e[:3], e[3:]):
                    assert np.linalg.norm(pts[:, 1:] - p[1:], axis=1).min() < 1e-6
    assert np.linalg.norm(got[True] - got[False]) > 0.5 * np.linalg.norm(got[False])
    # a housing plate across the first body's path turns it back
    d = default_run()
    stl, first_body, approach, advance = housing_plate_ahead(d, tmp_path)
    vz = {}
    for name, housing in (("with", stl), ("without", None)):
        folder = yade.write(d, tmp_path / f"housing-{name}", rotor=False, housing=housing)
        assert (folder / "housing.stl").exists() == (housing is not None)
        out = _yade(folder, int(0.004 / _dt(folder)), "out.json")
        first = int(np.argmin([b["pos"][2] for b in out["built"]]))
        assert out["built"][first]["pos"][2] == pytest.approx(first_body.com[2], abs=1e-9)
        vz[name] = out["after"][first]["vel"][2] - advance
    assert vz["without"] > 0.5 * approach and vz["with"] < -0.1 * approach


# ------------------------------------------------------------------ flexible chain
def test_flexible_chain_mass_and_angular_momentum(tmp_path):
    """1-, 2- and 5-element segments of the default scene: the chain's mass, momentum
    and angular momentum equal stalkdem's (the old chains had 3.00x, 1.45x and 1.08x
    its I w: the element mass lumped on the end nodes)."""
    r = default_run()
    folder = yade.write(r, tmp_path, flexible=True)
    out = _yade(folder, 0, "out.json")
    sizes = set()
    for p, built in zip(r.segments, out["built"]):
        n = p.last - p.first + 1
        sizes.add(n)
        assert built["nodes"] == 2 * n + 1 and built["connections"] == 2 * n
        assert built["mass"] == pytest.approx(p.mass, rel=1e-13)
        P = p.mass * p.velocity
        assert np.abs(np.asarray(built["momentum"]) - P).max() <= 1e-12 * np.linalg.norm(P)
        Iw = p.inertia @ p.angular_velocity
        L = p.mass * np.cross(p.com, p.velocity) + Iw
        assert np.abs(np.asarray(built["angMom_origin"]) - L).max() <= \
            1e-9 * np.linalg.norm(Iw)
    assert {1, 2, 5} <= sizes


def test_flexible_crop_chains_enter_at_their_stalks_end_times(crop_run, tmp_path):
    """The real crop's chains are made at YADE's start in their rest shapes, out of the
    scene, and placed where stalkdem has them at their stalks' end times (crop time):
    each chain, as it enters, has its segment's mass, momentum and angular momentum to
    1e-10 (about its centre of mass; about the origin to 1e-9 of its spin's share).
    The chain enters on the step nearest its time with the state of that time."""
    cr = crop_run
    segs = crop_segments(cr)
    folder = yade.write(cr, tmp_path, flexible=True, rotor=False)
    m = json.loads((folder / "bodies.json").read_text())
    dt, t0 = m["dt_s"], m["stalkdem_time_of_yade_time0_s"]
    assert len(m["bodies"]) == len(segs)
    out = _yade(folder, max(row["entry_iter"] for row in m["bodies"]) + 1, "out.json")
    assert len(out["built"]) == len(m["bodies"])
    got = {}
    for built in out["built"]:
        row = m["bodies"][built["body"] - 1]
        s = segs[(row["stalk"], row["segment"])]
        assert built["iter"] == row["entry_iter"] == round((s.time - t0) / dt)
        assert built["nodes"] == 2 * (s.last - s.first + 1) + 1
        L = s.mass * np.cross(s.com, s.velocity) + s.angular_momentum
        assert np.abs(np.asarray(built["angMom_origin"]) - L).max() <= \
            1e-9 * np.linalg.norm(s.angular_momentum)
        masses = np.asarray(row["mass"])
        com = masses @ np.asarray(built["pos"]) / masses.sum()
        P = np.asarray(built["momentum"])
        got[(row["stalk"], row["segment"])] = dict(
            time=row["time"], mass=built["mass"], momentum=P, com=com,
            angular_momentum=np.asarray(built["angMom_origin"]) - np.cross(com, P))
    assert_crop_bodies(got, segs, m["gravity_m_s2"], "YADE chains at entry")


def _freefree_scene(duration, elements=15, amplitude=1e-3):
    """The whole stalk free (joint 0 broken), no rotor, no gravity, no damping, bent
    into the first free-free bending mode of a beam (in z)."""
    s = stalkdem.Scene()
    s.rotor.enabled = False
    s.cut.enabled = False
    s.simulation.gravity = 0.0
    s.stalk.elements = elements
    s.stalk.bending_damping = 0.0
    s.broken_joints = [0]
    s.simulation.duration = duration
    s.simulation.frame_interval = 1e-4
    bl = 4.730040744862704                     # free-free beta*L, mode 1
    sig = (math.cosh(bl) - math.cos(bl)) / (math.sinh(bl) - math.sin(bl))
    u = bl * np.linspace(0.0, 1.0, elements + 1)
    phi = np.cosh(u) + np.cos(u) - sig * (np.sinh(u) + np.sin(u))
    disp = np.zeros((elements + 1, 3))
    disp[:, 2] = amplitude * (phi - phi[0]) / np.abs(phi).max()
    s.initial_displacement = disp
    return s


def _bend(nodes):
    """Mid-node displacement in z from the chord of the two ends."""
    nodes = np.asarray(nodes)
    m = nodes.shape[-2] // 2
    return nodes[..., m, 2] - 0.5 * (nodes[..., 0, 2] + nodes[..., -1, 2])


def _frequency(t, x):
    """Mean frequency between the first and last upward zero crossings (Hz)."""
    x = np.asarray(x) - np.mean(x)
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    assert len(up) >= 2, "fewer than two upward zero crossings"
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def test_flexible_chain_springs_back_at_stalkdems_frequency(tmp_path):
    require_program("yade")
    duration = 0.07                      # about three periods
    ref = stalkdem.simulate(_freefree_scene(duration), progress=False)
    fr = ref.frames

    class _S:
        def __init__(self, i):
            self.c, self.t = fr.c[i], fr.t[i]

    nodes = np.array([stalkdem.node_positions(ref.model, _S(i))
                      for i in range(fr.time.shape[0])])
    f_stalkdem = _frequency(fr.time, _bend(nodes))
    # the same segment, bent and at rest (one step taken), handed to YADE as a chain
    start = stalkdem.simulate(_freefree_scene(1e-9), progress=False)
    assert len(start.segments) == 1 and start.segments[0].first == 0
    folder = yade.write(start, tmp_path, flexible=True, rotor=False)
    dt = _dt(folder)
    steps = int(duration / dt)
    every = max(1, int(1e-4 / dt))
    out = _yade(folder, steps, "out.json", every, timeout=180)
    built = out["built"][0]
    E = start.model.elements
    assert out["bodies"] == 1 and built["nodes"] == 2 * E + 1
    assert built["mass"] == pytest.approx(start.model.mass.sum(), rel=1e-12)
    ends = stalkdem.node_positions(start.model, start.final)
    assert np.allclose(np.asarray(built["pos"])[::2], ends, rtol=0, atol=1e-12)
    series = out["series"]
    ts = np.array([s["time"] for s in series])
    pos = np.array([np.asarray(s["pos"][0])[::2] for s in series])   # element ends
    b = _bend(pos)
    # it keeps bending: the bend swings through zero to the other side and back
    amp = abs(b[0])
    assert amp > 1e-3 and b.min() < -0.8 * amp and b.max() > 0.8 * amp
    f_yade = _frequency(ts, b)
    assert f_yade == pytest.approx(f_stalkdem, rel=FREQ_RTOL), (f_yade, f_stalkdem)
    # free-free: the chain's momentum stays zero
    after = out["after"][0]
    assert np.abs(after["momentum"]).max() < 1e-12
