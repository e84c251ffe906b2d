"""exporters.yade: YADE builds the exported clumps (or flexible chains) and what it reads
back matches what was written; a flexible segment springs back from a bend at
stalkdem's own frequency."""
import json
import math
import re

import numpy as np
import pytest

import stalkdem
from exporters import ExportError, handoff, yade
from exporter_fixtures import default_run, require_program, run_program

STEPS = 200
# Tolerances [measured]: clump mass and centre = the segment's (members carry the
# hand-off masses) 1e-12 relative [1e-16]; velocity and spin as written 1e-12 [exact];
# after STEPS steps momentum p0 + M g t 1e-10 of |p| [1e-16], angular momentum
# conserved (no torque in free flight) 1e-9 relative [1e-13], clump members rigid
# 1e-12 m [1e-17 m].
#
# Flexible chain: free-free bending frequency of the whole stalk (15 elements) in YADE
# vs stalkdem. Measured: stalkdem 44.845 Hz (beam theory 44.851 Hz), YADE 44.22 Hz,
# -1.4 %. That is the discretisation error of YADE's lumped-mass GridNode chain (point
# masses at the 16 nodes): with 30 elements it falls to -0.39 % (~1/N^2), while
# stalkdem's rigid-rod chain is within 0.013 % of beam theory at 15 elements.
FREQ_RTOL = 0.02


def _yade(folder, *args, timeout=120):
    exe = require_program("yade")
    p = run_program([exe, "-n", "-x", "stalkdem.py", *map(str, args)], cwd=folder,
                    timeout=timeout)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return json.loads((folder / args[1]).read_text()) if len(args) > 1 else None


def test_script_layout_and_errors(tmp_path):
    folder = yade.write(default_run(), tmp_path)
    assert folder == (tmp_path / "yade").absolute()
    assert [p.name for p in folder.iterdir()] == ["stalkdem.py"]
    text = (folder / "stalkdem.py").read_text()
    for name in ("YOUNG", "POISSON", "FRICTION", "DAMPING", "GRAVITY", "DT"):
        assert re.search(rf"^{name} = ", text, re.M), name
    compile(text, "stalkdem.py", "exec")
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    with pytest.raises(ExportError, match="plain_file"):
        yade.write(default_run(), blocker)
    scene = stalkdem.Scene()
    scene.rotor.enabled = False
    scene.simulation.duration = 1e-4
    none = stalkdem.simulate(scene, progress=False)
    for flexible in (False, True):
        with pytest.raises(ExportError, match="no chopped segments"):
            yade.write(none, tmp_path / "none", flexible=flexible)
    assert not (tmp_path / "none" / "yade").exists()


def test_yade_clumps_read_back(tmp_path):
    r = default_run()
    h = handoff.at_end(r)
    folder = yade.write(r, tmp_path)
    out = _yade(folder, STEPS, "out.json")
    assert out["bodies"] == len(h.bodies) == len(r.segments)
    dt = out["dt"]
    t = out["time"]
    assert out["iter"] == STEPS and t == pytest.approx(STEPS * dt, rel=1e-12)
    g = np.asarray(r.model.gravity)
    P = np.zeros(3)
    P1 = np.zeros(3)
    for b, built, after in zip(h.bodies, out["built"], out["after"]):
        assert built["members"] == b.spheres
        assert built["mass"] == pytest.approx(b.mass, rel=1e-12)
        assert sum(built["member_mass"]) == pytest.approx(b.mass, rel=1e-12)
        assert np.allclose(built["pos"], b.com, rtol=0, atol=1e-12)
        assert np.allclose(built["vel"], b.velocity, rtol=1e-12, atol=0)
        assert np.allclose(built["angVel"], b.angular_velocity, rtol=1e-12, atol=1e-12)
        # the clump's inertia is the sphere model's (principal moments)
        assert np.allclose(sorted(built["inertia"]),
                           np.linalg.eigvalsh(b.sphere_inertia), rtol=1e-6)
        P += b.mass * np.asarray(built["vel"])
        P1 += after["mass"] * np.asarray(after["vel"])
        # free flight: parabola, angular momentum kept, members rigid
        assert np.allclose(after["pos"], b.com + b.velocity * t + 0.5 * g * t * t,
                           rtol=0, atol=1e-9)
        L0, L1 = np.asarray(built["angMom"]), np.asarray(after["angMom"])
        assert np.abs(L1 - L0).max() <= 1e-9 * np.linalg.norm(L0) + 1e-20
        x0, x1 = np.asarray(built["member_pos"]), np.asarray(after["member_pos"])
        assert np.abs(x0 - b.centres).max() < 1e-12
        D0 = np.linalg.norm(x0[:, None] - x0[None], axis=-1)
        D1 = np.linalg.norm(x1[:, None] - x1[None], axis=-1)
        assert np.abs(D1 - D0).max() <= 1e-12
    assert np.allclose(P, h.momentum, rtol=1e-12, atol=0)
    assert np.abs(P1 - (P + h.mass * g * t)).max() <= 1e-10 * np.linalg.norm(P)


# ------------------------------------------------------------------ flexible chain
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
    folder = yade.write(start, tmp_path, flexible=True)
    dt = float(re.search(r"^DT = (\S+)", (folder / "stalkdem.py").read_text(),
                         re.M).group(1))
    steps = int(duration / dt)
    every = max(1, int(1e-4 / dt))
    out = _yade(folder, steps, "out.json", every, timeout=180)
    built = out["built"][0]
    E = start.model.elements
    assert out["bodies"] == 1 and built["nodes"] == E + 1 and built["connections"] == E
    assert built["mass"] == pytest.approx(start.model.mass.sum(), rel=1e-12)
    assert np.allclose(built["pos"], _bend_nodes(start), rtol=0, atol=1e-12)
    series = out["series"]
    ts = np.array([s["time"] for s in series])
    pos = np.array([s["pos"][0] for s in series])
    b = _bend(pos)
    # it keeps bending: the bend swings through zero to the other side and back
    amp = abs(b[0])
    assert amp > 1e-3 and b.min() < -0.8 * amp and b.max() > 0.8 * amp
    f_yade = _frequency(ts, b)
    assert f_yade == pytest.approx(f_stalkdem, rel=FREQ_RTOL), (f_yade, f_stalkdem)
    # free-free: the chain's momentum stays zero
    after = out["after"][0]
    assert np.abs(after["momentum"]).max() < 1e-12


def _bend_nodes(result):
    return stalkdem.node_positions(result.model, result.final)
