"""YADE 2023.02a input: the chopped segments as clumps, or as flexible GridNode chains.

``write(result, outdir, mode=..., plane_z=..., housing=...)`` makes ``outdir/yade/``:

  stalkdem.py        a self-contained script:
                     cd outdir/yade && OMP_NUM_THREADS=1 yade -n -x stalkdem.py \\
                         [STEPS [OUT.json [EVERY]]]
                     it builds the scene and runs STEPS steps; with OUT.json it writes
                     what it built (each body as it entered) and the state after STEPS
                     steps there, with EVERY also positions and energies every EVERY
                     steps. Every material and run number is a named constant at the top
  rotor.stl          the knives at YADE's time 0 (facets of the script)
  housing.stl        the user's housing (ASCII copy), facets fixed to the machine
  bodies.json        the bodies, read by stalkdem.py (every state, sphere and bond
                     number as written, json keeping floats exactly), and totals
  NOTHING_TO_HAND_ON.txt   instead of the script when the run has no segment to hand on
                     (bodies.json then lists zero bodies and says why)

Rigid (default): every segment is a clump of the hand-off spheres
(:mod:`exporters.handoff`): each member sphere gets its hand-off mass (so the clump has
the segment's exact mass and centre of mass) and its own inertia 2/5 m r^2; the clump
gets the segment's velocity and angular velocity, and its angular momentum
R diag(I) R^T w as well (YADE drops a clump's angVel after one step otherwise). YADE's
time 0 is the first body's hand-off time; a body that enters later (mode stream: at its
crossing of z = plane_z; a crop's stalks end at different crop times) is created at the
start of its entry step by a PyRunner (whose period is set to the next entry), its state
carried there in free flight (exact at the written step). YADE keeps velocities half a
step back (leapfrog), so a body is given v - g dt/2: on its entry step it moves with the
hand-off's velocity.

Contact (rigid): a dissipative viscoelastic law (``ViscElMat``: normal and tangential
restitution RESTITUTION, contact time CONTACT_TIME, Coulomb friction), so the segments
come to rest. YADE derives each contact's spring and dashpot from the two members'
masses; the walls and knives are given WALL_MASS (effectively immovable) so that a member
hitting them sees its own mass: a segment falling flat onto the floor rebounds with a
little more than RESTITUTION, as the law pulls no tension (for 0.5: 0.550 from the
law's spring and dashpot, 0.565 in YADE at the written step, converging to 0.550 at
first order in the step). The step is CONTACT_TIME /
STEPS_PER_CONTACT; CONTACT_TIME is that of a linear spring E r (E the stalk's bending
modulus, r its radius) on the lightest member sphere.

Flexible (``flexible=True``, mode at_end only): every segment is a chain of GridNodes
joined by GridConnections, two per element: nodes at the element ends (shared at a
joint, at the mass-weighted mean of the two ends) and at the element centre. Each
element's mass m is split alpha m, (1 - 2 alpha) m, alpha m over its lower end, centre
and upper end, and its rotational inertia m l^2/12 between the three point masses
(alpha m l^2/2) and the nodes' own isotropic inertia (the rest, shared like the mass):
alpha = max(0, 1/6 - 0.8 r^2/l^2), so that every node's own inertia is 2/5 of its mass
times r^2 when the element is longer than 2.2 r. The chain has the segment's mass,
centre of mass, momentum and angular momentum (a joint node's spin takes the two
elements' spin shares and the small remainder of merging the two ends): to round-off.
Each bond is a ``CohFrictPhys`` written after creation for its length l_b = l/2:
stretching kn = EA / l_b, bending kr = EI / l_b, shear ks = 12 EI / l_b^3 (with
``avoidGranularRatcheting=False`` this pairs with kr into the Euler-Bernoulli element),
twist ktw = EI / ((1 + nu) l_b) (a solid section; stalkdem has no twist). The bonds are
made in the segment's rest shape (straight, joints closed) and the nodes then put where
stalkdem has them, so the chain keeps stalkdem's bending. stalkdem's bending damper has
no counterpart (the cohesive law is elastic); the chains' contacts with the walls and
each other are frictional (CundallStrack), without restitution.

The machine: the knives (:mod:`exporters.meshes`) are facets moved by a
``TranslationEngine`` (the shaft's advance) combined with a ``RotationEngine`` about the
shaft, whose centre a PyRunner moves with the advance every ROTOR_UPDATE steps (to its
mid-interval place: the knives stay on stalkdem's blades to well under a micrometre); a
housing is facets (``ymport.stl``) advancing with the shaft. Six walls box the run's
region (floor: the soil plane y = 0 unless a body lies below it).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ._common import ExportError, atomic_dir, prepare_outdir, wrap_os_errors
from . import handoff as ho
from . import meshes
from .handoff import (_check_finite, at_end, min_rotation, quat_mul, segment_ranges,
                      sources)
from .liggghts import youngs_modulus

FOLDER = "yade"
SCRIPT = "stalkdem.py"
MANIFEST = "bodies.json"
ROTOR_STL = "rotor.stl"
HOUSING_STL = "housing.stl"
POISSON = 0.3
FRICTION = 0.5
#: normal and tangential restitution of the viscoelastic contact (assumed)
RESTITUTION = 0.5
#: steps per contact time (rigid)
STEPS_PER_CONTACT = 20
#: mass given to walls, knives and housing in the contact law, kg (immovable)
WALL_MASS = 1e6
#: clumps: raise the smallest principal moment (a rod's axial 2/5 m r^2) to the middle
#: one (see the module doc)
RAISE_AXIAL_MOMENT = True
#: steps between two moves of the rotation centre with the advance
ROTOR_UPDATE = 100
#: fraction of the critical step used (flexible chains)
DT_SAFETY = 0.3
MARGIN_MIN = 0.05
MARGIN_FRACTION = 0.1
#: simulated time the walls' box allows the bodies to fly on, s (for its extent)
FLIGHT_TIME = 0.02


def _lit(x) -> str:
    """A Python literal of nested lists of floats/ints at full precision."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_lit(v) for v in x) + "]"
    if isinstance(x, (bool, np.bool_)):
        return "True" if x else "False"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if x is None:
        return "None"
    if isinstance(x, str):
        return repr(x)
    return repr(float(x))


def _walls(boxes, floor_free):
    lo = np.min([b[0] for b in boxes], 0)
    hi = np.max([b[1] for b in boxes], 0)
    margin = max(MARGIN_MIN, MARGIN_FRACTION * float((hi - lo).max()))
    wlo, whi = lo - margin, hi + margin
    if floor_free:
        wlo[1] = 0.0   # the soil is the floor
    return wlo, whi


def contact_time(E: float, bodies) -> float:
    """Contact time of a linear spring E r on the lightest member sphere, s (for the
    restitution RESTITUTION: k = m (pi^2 + ln^2 e) / tc^2)."""
    r = max(float(b.radii.max()) for b in bodies)
    m = min(float(b.masses.min()) for b in bodies)
    return math.sqrt(m * (math.pi ** 2 + math.log(RESTITUTION) ** 2) / (E * r))


# ------------------------------------------------------------------ rigid bodies
def _rigid_rows(h, E, dt_override=None):
    tc = contact_time(E, h.bodies)
    dt = tc / STEPS_PER_CONTACT if dt_override is None else float(dt_override)
    t0 = h.time
    rows = []
    for b in h.bodies:
        n = int(round((b.time - t0) / dt))
        tau = t0 + n * dt - b.time
        bb = ho.propagate(b, tau, h.gravity) if tau != 0.0 else b
        rows.append({"body": b.index + 1, "stalk": b.stalk, "segment": b.segment,
                     "first": b.first, "last": b.last, "entry_iter": n,
                     "time": bb.time, "mass": bb.mass, "com": bb.com, "vel": bb.velocity,
                     "angvel": bb.angular_velocity, "inertia": bb.inertia,
                     "centres": bb.centres, "radii": bb.radii, "masses": bb.masses})
    return rows, tc, dt


# ------------------------------------------------------------------ flexible chains
def end_weight(length: float, radius: float) -> float:
    """alpha: the share of an element's mass at each of its end nodes (module doc)."""
    return max(0.0, 1.0 / 6.0 - 0.8 * (radius / length) ** 2)


def chain(model, c, t, v, w, a, b):
    """The GridNode chain of elements a..b (module doc): positions, velocities, spins,
    masses, isotropic inertias, radii, bond rest lengths and node tangents."""
    sl = slice(a, b + 1)
    c, t, v, w = c[sl], t[sl], v[sl], w[sl]
    l = np.asarray(model.length[sl], float)
    m = np.asarray(model.mass[sl], float)
    rad = np.asarray(model.radius[sl], float)
    n = b - a + 1
    N = 2 * n + 1
    half = 0.5 * l[:, None] * t
    lower, upper = c - half, c + half
    vlo, vhi = v - np.cross(w, half), v + np.cross(w, half)
    alpha = np.array([end_weight(li, ri) for li, ri in zip(l, rad)])
    m_end, m_mid = alpha * m, (1.0 - 2.0 * alpha) * m
    j = m * l ** 2 / 12.0 - alpha * m * l ** 2 / 2.0        # own inertia per element
    # the element's own inertia shared like its mass (all at the centre if alpha = 0)
    j_end = np.where(alpha > 0, j * alpha, 0.0)
    j_mid = j - 2.0 * j_end
    pos, vel = np.empty((N, 3)), np.empty((N, 3))
    spin_L = np.zeros((N, 3))
    mass, inertia = np.zeros(N), np.zeros(N)
    radius = np.empty(N)
    tan = np.empty((N, 3))
    for e in range(n):
        k = 2 * e + 1
        pos[k], vel[k], mass[k], inertia[k] = c[e], v[e], m_mid[e], j_mid[e]
        spin_L[k] = j_mid[e] * w[e]
        radius[k], tan[k] = rad[e], t[e]
    for i in range(n + 1):          # end and joint nodes
        k = 2 * i
        parts = []
        if i > 0:
            parts.append((m_end[i - 1], j_end[i - 1], upper[i - 1], vhi[i - 1], w[i - 1]))
        if i < n:
            parts.append((m_end[i], j_end[i], lower[i], vlo[i], w[i]))
        M = sum(p[0] for p in parts)
        mass[k] = M
        inertia[k] = sum(p[1] for p in parts)
        if M > 0:
            pos[k] = sum(p[0] * p[2] for p in parts) / M
            vel[k] = sum(p[0] * p[3] for p in parts) / M
        else:
            pos[k] = np.mean([p[2] for p in parts], 0)
            vel[k] = np.mean([p[3] for p in parts], 0)
        L = sum(p[1] * p[4] for p in parts)
        if len(parts) == 2:         # what merging the two ends takes off the orbit
            (ma, _, xa, va, _), (mb, _, xb, vb, _) = parts
            if ma + mb > 0:
                L = L + ma * mb / (ma + mb) * np.cross(xa - xb, va - vb)
        spin_L[k] = L
        radius[k] = max(p for p in ([rad[i - 1]] if i > 0 else []) +
                        ([rad[i]] if i < n else []))
        if 0 < i < n:
            bis = t[i - 1] + t[i]
            tan[k] = bis / np.linalg.norm(bis)
        else:
            tan[k] = t[0] if i == 0 else t[-1]
    if np.any(inertia <= 0):
        raise ExportError("a flexible chain node would get no rotational inertia")
    angvel = spin_L / inertia[:, None]
    blen = np.repeat(0.5 * l, 2)                    # bond rest lengths
    return dict(pos=pos, vel=vel, angvel=angvel, mass=mass, inertia=inertia,
                radius=radius, tan=tan, blen=blen, brad=np.repeat(rad, 2))


def _flexible_rows(obj, h_time):
    EI = ho.first_result(obj).scene.stalk.bending_stiffness
    EA = ho.first_result(obj).scene.stalk.stretch_rigidity
    nu = POISSON
    rows, omega2 = [], 0.0
    index = 0
    srcs = sources(obj)
    items = []
    for src in srcs:
        r = src.result
        f, model = r.final, r.model
        for si, (a, b) in enumerate(segment_ranges(f.intact)):
            items.append((src, r, f, model, si, a, b))
    items.sort(key=lambda it: (it[0].time_origin + float(it[2].time), it[0].index, it[5]))
    for src, r, f, model, si, a, b in items:
        _check_finite((f.c, f.t, f.v, f.w), a, b, si, f.time)
        ch = chain(model, f.c, f.t, f.v, f.w, a, b)
        blen = ch["blen"]
        kn, ks, kr = EA / blen, 12.0 * EI / blen ** 3, EI / blen
        ktw = EI / ((1.0 + nu) * blen)
        N = len(ch["mass"])
        ori = [np.array([1.0, 0.0, 0.0, 0.0])]
        for i in range(N - 1):
            ori.append(quat_mul(min_rotation(ch["tan"][i], ch["tan"][i + 1]), ori[-1]))
        pos = ch["pos"] + src.origin
        rest = pos[0] + np.concatenate([[0.0], np.cumsum(blen)])[:, None] * ch["tan"][0]
        for i in range(N):
            cs = [k for k in (i - 1, i) if 0 <= k < N - 1]
            tr = sum(2.0 * max(kn[k], ks[k]) for k in cs) / ch["mass"][i]
            rot = sum(2.0 * kr[k] + 2.0 * ks[k] * (0.5 * blen[k]) ** 2 for k in cs) \
                / ch["inertia"][i]
            omega2 = max(omega2, 2.0 * (tr + rot))
        index += 1
        rows.append({"body": index, "stalk": src.index, "segment": si, "first": a,
                     "last": b, "time": src.time_origin + float(f.time),
                     "pos": pos, "rest": rest, "ori_wxyz": np.array(ori),
                     "vel": ch["vel"], "angvel": ch["angvel"], "mass": ch["mass"],
                     "radius": ch["radius"], "inertia": ch["inertia"], "kn": kn,
                     "ks": ks, "kr": kr, "ktw": ktw, "brad": ch["brad"],
                     "total_mass": float(model.mass[a:b + 1].sum())})
    dt = DT_SAFETY * 2.0 / math.sqrt(omega2)
    for row in rows:
        row["entry_iter"] = int(round((row["time"] - h_time) / dt))
    return rows, dt


# ------------------------------------------------------------------ writing
def write(result, outdir, mode: str = "at_end", plane_z: float | None = None,
          housing=None, flexible: bool = False, rotor: bool = True,
          dt: float | None = None) -> Path:
    """Write ``outdir/yade/`` (see the module doc) for a Result or a crop result;
    returns the folder. ``mode`` 'at_end' (or 'at-end') or 'stream' (with ``plane_z``,
    m; rigid only); ``housing``: an STL handed on as facets; ``flexible``: GridNode
    chains instead of clumps; ``rotor``: False leaves the knives out; ``dt``: the step
    (default: from the contacts, or the chains' bonds)."""
    mode = ho.normalise_mode(mode)
    if mode == "inflow":
        raise ExportError("mode 'inflow' (statistical insertion) is LIGGGHTS only; "
                          "YADE takes 'at-end' or 'stream'")
    if flexible and mode != "at_end":
        raise ExportError("flexible chains are handed on at the end of the run only "
                          f"(mode 'at-end'), not in mode {mode!r}")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, (int, float))
                           or not (dt > 0 and math.isfinite(dt))):
        raise ExportError(f"time step dt = {dt!r} is not a positive number of s")
    h = ho.handoff(result, mode, plane_z)
    return write_handoff(result, h, outdir, housing=housing, flexible=flexible,
                         rotor=rotor, dt=dt)


def write_handoff(result, h, outdir, housing=None, flexible: bool = False,
                  rotor: bool = True, dt: float | None = None) -> Path:
    """Write ``outdir/yade/`` for the hand-off ``h`` of ``result`` (what :func:`write`
    does after building it; flexible chains come from ``result`` itself)."""
    mode = h.mode
    out = prepare_outdir(outdir)
    target = out / FOLDER
    if h.empty:
        with atomic_dir(target) as tmp, wrap_os_errors(target):
            ho.nothing_to_hand_on(tmp, h.note, "YADE")
            (tmp / MANIFEST).write_text(json.dumps(
                {"format": "stalkdem-yade-handoff", "mode": mode, "flexible": flexible,
                 "plane_z_m": h.plane_z, "bodies": [], "total_mass_kg": 0.0,
                 "total_momentum_kg_m_s": [0.0] * 3, "segments_of_run": h.segments,
                 "stalks": h.stalks, "nothing_to_hand_on": h.note}, indent=1))
        return target
    housing_path = None if housing is None else Path(housing).expanduser()
    if housing_path is not None:
        meshes.read_triangles(housing_path)
    E = youngs_modulus(result)
    tc = None
    if flexible:
        rows, auto_dt = _flexible_rows(result, h.time)
        step = auto_dt if dt is None else float(dt)
        for row in rows:
            row["entry_iter"] = int(round((row["time"] - h.time) / step))
    else:
        rows, tc, step = _rigid_rows(h, E, dt)
    g = np.asarray(h.gravity, float)
    machine = meshes.rotor_at(result, h.time)   # None for a scene without a rotor
    pose = machine if rotor else None
    advance = machine.advance if machine is not None else np.zeros(3)
    # walls: the bodies where they enter and where stalkdem has them at the end (and a
    # little flight beyond), the rotor, the housing
    boxes = [h.bounds(), at_end(result).bounds()]
    floor_free = min(b[0][1] for b in boxes) >= 0.0
    if pose is not None:
        for t in (0.0, FLIGHT_TIME):
            s = pose.shaft + pose.advance * t
            half = np.array([0.5 * pose.width, pose.radius, pose.radius])
            boxes.append((s - half, s + half))
    with atomic_dir(target) as tmp, wrap_os_errors(target):
        housing_tris = None
        if housing_path is not None:
            housing_tris = meshes.copy_housing(housing_path, tmp / HOUSING_STL)
            pts = housing_tris.reshape(-1, 3)
            boxes.append((pts.min(0), pts.max(0)))
        if pose is not None:
            meshes.write_rotor_stl(tmp / ROTOR_STL, pose)
        wlo, whi = _walls(boxes, floor_free)
        header = _header(result, h, flexible, len(rows), E, g, step, tc, wlo, whi, pose,
                         housing_tris is not None, advance)
        (tmp / SCRIPT).write_text(header + _SCRIPT_BODY)
        _write_manifest(tmp / MANIFEST, h, rows, flexible, step, tc, mode, pose)
    return target


def _write_manifest(path, h, rows, flexible, dt, tc, mode, pose):
    out = []
    for r in rows:
        M = float(np.sum(r["mass"])) if flexible else r["mass"]
        out.append({k: (v.tolist() if isinstance(v, np.ndarray) else v)
                    for k, v in r.items()} | {"total_mass_kg": M})
    doc = {"format": "stalkdem-yade-handoff", "mode": mode, "flexible": flexible,
           "plane_z_m": h.plane_z, "stalkdem_time_of_yade_time0_s": h.time, "dt_s": dt,
           "contact_time_s": tc, "restitution": None if flexible else RESTITUTION,
           "gravity_m_s2": h.gravity.tolist(), "bodies": out,
           "total_mass_kg": float(h.mass), "total_momentum_kg_m_s": h.momentum.tolist(),
           "segments_of_run": h.segments, "stalks": h.stalks,
           "missing_segments": [list(m) for m in h.missing], "nothing_to_hand_on": None}
    if pose is not None:
        doc["rotor"] = {"stl": ROTOR_STL, "shaft_at_time0_m": pose.shaft.tolist(),
                        "omega_rad_s_about_x": pose.omega,
                        "advance_m_s": pose.advance.tolist()}
    path.write_text(json.dumps(doc, indent=1))


def _header(result, h, flexible, n, E, g, dt, tc, wlo, whi, pose, housing,
            advance) -> str:
    kind = "flexible GridNode chains" if flexible else "clumps"
    rotor = "None" if pose is None else "{" + ", ".join([
        f"'shaft': {_lit(pose.shaft)}", f"'omega': {_lit(pose.omega)}",
        f"'advance': {_lit(pose.advance)}", f"'stl': {ROTOR_STL!r}"]) + "}"
    contact = ("" if flexible else
               f"RESTITUTION = {RESTITUTION!r}    # - normal and tangential restitution "
               "of the viscoelastic contact (assumed)\n"
               f"CONTACT_TIME = {tc!r}   # s: a linear spring E r on the lightest member\n"
               f"WALL_MASS = {WALL_MASS!r}    # kg: walls, knives and housing in the "
               "contact law (immovable)\n"
               f"RAISE_AXIAL_MOMENT = {RAISE_AXIAL_MOMENT!r}   # clumps: smallest "
               "principal moment raised to the middle one (stability)\n")
    plane = f", plane z = {h.plane_z!r} m" if h.plane_z is not None else ""
    crop = " (crop time)" if h.stalks > 1 else ""
    dt_why = (f"CONTACT_TIME / {STEPS_PER_CONTACT}" if not flexible else
              f"{DT_SAFETY} of a critical-step bound of the bonds")
    housing_lit = repr(HOUSING_STL) if housing else "None"
    version = ho.first_result(result).version or "?"
    return f'''"""stalkdem hand-off to YADE 2023.02a: {n} chopped segments as {kind}.

Written by stalkdem {version}, mode {h.mode!r}{plane}. YADE's O.time 0 is
stalkdem time {h.time!r} s{crop}; a body enters at the start of its step entry_iter.

    OMP_NUM_THREADS=1 yade -n -x stalkdem.py [STEPS [OUT.json [EVERY]]]

STEPS: steps to run after building (default 0); OUT.json: write what was built (each body
as it entered) and the state after STEPS steps there; EVERY: also record positions and
energies every EVERY steps.
"""
import json
import math
import sys

# ---- material and run settings (SI units)
YOUNG = {E!r}        # Pa: EI / (pi r^4 / 4), a solid section with the stalk's EI
POISSON = {POISSON!r}          # - (assumed)
FRICTION = {FRICTION!r}          # - sliding friction coefficient (assumed)
DENSITY = 1000.0       # kg/m^3: walls only; the segments' masses are exact (below)
{contact}DAMPING = 0.0          # NewtonIntegrator (local) damping: none (contacts dissipate)
GRAVITY = {_lit(g)}   # m/s^2
DT = {dt!r}     # s: {dt_why}
WALLS_LO = {_lit(wlo)}   # m, the walls boxing the run's region
WALLS_HI = {_lit(whi)}
FLEXIBLE = {bool(flexible)!r}
ROTOR = {rotor}   # the knives (rotor.stl at O.time 0) turn about +x at omega rad/s
ROTOR_UPDATE = {ROTOR_UPDATE}   # steps between moves of the rotation centre
HOUSING = {housing_lit}   # facets fixed to the machine
MANIFEST = {MANIFEST!r}   # the bodies (read below; json keeps every float exactly)
ADVANCE = {_lit(advance)}   # m/s, the machine's (shaft's, housing's) velocity

'''


_SCRIPT_BODY = r'''

from yade import O, utils, ymport, Vector3, Quaternion
from yade import *  # noqa: F401,F403  (engines, functors, materials)
if FLEXIBLE:
    from yade.gridpfacet import gridNode, gridConnection

with open(MANIFEST) as _fh:
    BODIES = json.load(_fh)["bodies"]
G = Vector3(*GRAVITY)
STATE = {"pending": [], "built": [], "report": None, "rot": None, "shaft0": None}


def _v(x):
    return [float(x[0]), float(x[1]), float(x[2])]


def _heavy(ids):
    for i in ids:
        O.bodies[i].state.mass = WALL_MASS if not FLEXIBLE else 0.0


def _walls(mat, mask):
    ids = []
    for axis in range(3):
        for pos, sense in ((WALLS_LO[axis], 1), (WALLS_HI[axis], -1)):
            ids.append(O.bodies.append(utils.wall(pos, axis, sense=sense, material=mat,
                                                  mask=mask)))
    return ids


def _machine(mat, mask):
    """Knives and housing as facets; their engines."""
    engines, knives, housing = [], [], []
    if ROTOR is not None:
        knives = [O.bodies.append(f) for f in ymport.stl(ROTOR["stl"], material=mat,
                                                         fixed=True)]
        for i in knives:
            O.bodies[i].mask = mask
        STATE["knives"] = knives
    if HOUSING is not None:
        housing = [O.bodies.append(f) for f in ymport.stl(HOUSING, material=mat,
                                                          fixed=True)]
        for i in housing:
            O.bodies[i].mask = mask
    adv = Vector3(*ADVANCE)
    if knives:
        rot = RotationEngine(ids=knives, rotationAxis=Vector3(1, 0, 0),
                             rotateAroundZero=True, zeroPoint=Vector3(*ROTOR["shaft"]),
                             angularVelocity=ROTOR["omega"], label="knivesTurn")
        STATE["rot"] = rot
        STATE["shaft0"] = Vector3(*ROTOR["shaft"])
        if adv.norm() > 0:
            engines.append(TranslationEngine(ids=knives, translationAxis=adv.normalized(),
                                             velocity=adv.norm()) + rot)
            engines.append(PyRunner(iterPeriod=ROTOR_UPDATE, command="_ROTOR()",
                                    initRun=True))
        else:
            engines.append(rot)
    if housing and adv.norm() > 0:
        engines.append(TranslationEngine(ids=housing, translationAxis=adv.normalized(),
                                         velocity=adv.norm()))
    return engines, knives, housing


def _rotor_centre():
    # the rotation centre with the advance, at the middle of the coming interval
    t = O.time + 0.5 * ROTOR_UPDATE * O.dt
    STATE["rot"].zeroPoint = STATE["shaft0"] + Vector3(*ADVANCE) * t


def _engines(collider_bounds, geoms, phys, laws, machine):
    return ([PyRunner(iterPeriod=1, command="_ENTER()", initRun=True, label="entry")]
            + [ForceResetter(), InsertionSortCollider(collider_bounds),
               InteractionLoop(geoms, phys, laws)] + machine
            + [NewtonIntegrator(damping=DAMPING, gravity=G, label="newton")])


def setup_rigid():
    mat = O.materials.append(ViscElMat(
        en=RESTITUTION, et=RESTITUTION, tc=CONTACT_TIME, density=DENSITY,
        frictionAngle=math.atan(FRICTION), label="stalk"))
    walls = _walls(mat, 1)
    machine, knives, housing = _machine(mat, 1)
    _heavy(walls + knives + housing)
    O.engines = _engines([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb(), Bo1_Facet_Aabb()],
                         [Ig2_Sphere_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom(),
                          Ig2_Facet_Sphere_ScGeom()],
                         [Ip2_ViscElMat_ViscElMat_ViscElPhys()],
                         [Law2_ScGeom_ViscElPhys_Basic()], machine)
    STATE["mats"] = {}
    return walls, knives + housing


def enter_rigid(d):
    """Create body d as a clump, in its hand-off state at the start of this step."""
    # YADE computes a clump's mass, centre and inertia from its members' volumes and
    # densities (overlaps counted twice with discretization=0): one material per
    # distinct member density makes each member's mass the hand-off mass
    members = []
    for x, r, m in zip(d["centres"], d["radii"], d["masses"]):
        rho = m / (4.0 / 3.0 * math.pi * r ** 3)
        if rho not in STATE["mats"]:
            STATE["mats"][rho] = O.materials.append(ViscElMat(
                en=RESTITUTION, et=RESTITUTION, tc=CONTACT_TIME, density=rho,
                frictionAngle=math.atan(FRICTION)))
        members.append(utils.sphere(Vector3(*x), r, material=STATE["mats"][rho]))
    cid, mids = O.bodies.appendClumped(members, discretization=0)
    st = O.bodies[cid].state
    if RAISE_AXIAL_MOMENT:
        # YADE's aspherical rotation pumps a rod's tumbling spin into its small axial
        # moment (see the module doc): the smallest moment is raised to the middle one
        I = Vector3(st.inertia)
        k = min(range(3), key=lambda i: I[i])
        I[k] = sorted([I[0], I[1], I[2]])[1]
        st.inertia = I
    w = Vector3(*d["angvel"])
    st.vel = Vector3(*d["vel"]) - G * (0.5 * O.dt)     # leapfrog: half a step back
    st.angVel = w
    R = st.ori.toRotationMatrix()
    I = st.inertia
    wl = R.transpose() * w
    st.angMom = R * Vector3(I[0] * wl[0], I[1] * wl[1], I[2] * wl[2])
    return cid, mids


def setup_flexible():
    mat = O.materials.append(CohFrictMat(
        young=YOUNG, poisson=POISSON, density=DENSITY, frictionAngle=math.atan(FRICTION),
        normalCohesion=1e30, shearCohesion=1e30, momentRotationLaw=True,
        isCohesive=True, fragile=False, label="stalk"))
    wmat = O.materials.append(CohFrictMat(
        young=YOUNG, poisson=POISSON, density=DENSITY, frictionAngle=math.atan(FRICTION),
        isCohesive=False, momentRotationLaw=False, label="walls"))
    walls = _walls(wmat, 2)
    machine, knives, housing = _machine(wmat, 2)
    # engines first: gridConnection() creates the bonds through them
    O.engines = _engines(
        [Bo1_GridConnection_Aabb(), Bo1_Sphere_Aabb(), Bo1_Wall_Aabb(), Bo1_Facet_Aabb()],
        [Ig2_GridNode_GridNode_GridNodeGeom6D(avoidGranularRatcheting=False),
         Ig2_GridConnection_GridConnection_GridCoGridCoGeom(),
         Ig2_Wall_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom()],
        [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True,
                                                  setCohesionOnNewContacts=False)],
        [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(),
         Law2_GridCoGridCoGeom_FrictPhys_CundallStrack(),
         Law2_ScGeom_FrictPhys_CundallStrack()], machine)
    # every chain is made now, in its rest shape (straight, joints closed): the bonds
    # take the configuration they are made in as their rest state. It sits out of the
    # scene (not dynamic, no contacts) until it enters.
    chains = []
    for d in BODIES:
        nodes = [O.bodies.append(gridNode(Vector3(*x), r, wire=False, fixed=False,
                                          material=mat))
                 for x, r in zip(d["rest"], d["radius"])]
        conns = []
        for k in range(len(nodes) - 1):
            conns.append(O.bodies.append(gridConnection(nodes[k], nodes[k + 1],
                                                        d["brad"][k], material=mat)))
            i = O.interactions[nodes[k], nodes[k + 1]]
            i.phys.kn = d["kn"][k]
            i.phys.ks = d["ks"][k]
            i.phys.kr = d["kr"][k]
            i.phys.ktw = d["ktw"][k]
        for b in nodes + conns:
            O.bodies[b].bounded = False
        for b in nodes:
            O.bodies[b].dynamic = False
        chains.append((nodes, conns))
    # one step at rest, of negligible length, so that the bonds record the rest shape
    # as their reference (YADE takes the first step's node orientations for it)
    entry = O.engines[0]
    entry.dead = True
    O.dt = 1e-30
    O.run(1, True)
    entry.dead = False
    STATE["chains"] = chains
    return walls, knives + housing


def enter_flexible(d):
    nodes, conns = STATE["chains"][d["body"] - 1]
    for k, nid in enumerate(nodes):
        b = O.bodies[nid]
        b.dynamic = True
        b.state.mass = d["mass"][k]
        i = d["inertia"][k]
        b.state.inertia = Vector3(i, i, i)
        b.state.pos = Vector3(*d["pos"][k])
        qw, qx, qy, qz = d["ori_wxyz"][k]
        b.state.ori = Quaternion(qw, qx, qy, qz)
        b.state.vel = Vector3(*d["vel"][k])
        b.state.angVel = Vector3(*d["angvel"][k])
        b.bounded = True     # let nodes touch the walls (mask 2) ...
        b.mask = 2           # ... and other chains' nodes
    for c in conns:
        O.bodies[c].bounded = True
    return nodes, conns


def snapshot_one(d, handle):
    if FLEXIBLE:
        nodes, conns = handle
        st = [O.bodies[i].state for i in nodes]
        L = Vector3(0, 0, 0)
        for s in st:
            L += s.mass * s.pos.cross(s.vel) + Vector3(s.inertia[0] * s.angVel[0],
                                                       s.inertia[1] * s.angVel[1],
                                                       s.inertia[2] * s.angVel[2])
        return {"body": d["body"], "nodes": len(nodes), "connections": len(conns),
                "iter": O.iter - STATE["iter0"], "mass": sum(s.mass for s in st),
                "momentum": [sum(s.mass * s.vel[k] for s in st) for k in range(3)],
                "angMom_origin": _v(L),
                "pos": [_v(s.pos) for s in st], "vel": [_v(s.vel) for s in st]}
    cid, mids = handle
    st = O.bodies[cid].state
    return {"body": d["body"], "members": len(mids), "iter": O.iter - STATE["iter0"],
            "mass": st.mass, "pos": _v(st.pos), "vel": _v(st.vel),
            "angVel": _v(st.angVel), "angMom": _v(st.angMom), "inertia": _v(st.inertia),
            "ori_wxyz": [st.ori[3], st.ori[0], st.ori[1], st.ori[2]],
            "member_pos": [_v(O.bodies[i].state.pos) for i in mids],
            "member_mass": [O.bodies[i].state.mass for i in mids]}


def enter_due():
    """Create every body whose entry step this is; set the runner to the next one."""
    now = O.iter - STATE["iter0"]
    pending = STATE["pending"]
    while pending and pending[0]["entry_iter"] <= now:
        d = pending.pop(0)
        handle = enter_flexible(d) if FLEXIBLE else enter_rigid(d)
        STATE["built"].append((d, handle))
        STATE["report"]["built"].append(snapshot_one(d, handle))
    runner = O.engines[0]
    if pending:
        runner.iterPeriod = max(1, pending[0]["entry_iter"] - now)
    else:
        runner.dead = True


def energies():
    """(kinetic, gravity potential) of every body in the scene, J."""
    ke = pe = 0.0
    for d, handle in STATE["built"]:
        if FLEXIBLE:
            states = [O.bodies[i].state for i in handle[0]]
        else:
            states = [O.bodies[handle[0]].state]
        for st in states:
            I = st.inertia
            wl = st.ori.conjugate() * st.angVel
            ke += 0.5 * st.mass * st.vel.squaredNorm() + 0.5 * (
                I[0] * wl[0] ** 2 + I[1] * wl[1] ** 2 + I[2] * wl[2] ** 2)
            pe -= st.mass * G.dot(st.pos)
    return ke, pe


def main(argv):
    steps = int(argv[1]) if len(argv) > 1 else 0
    outfile = argv[2] if len(argv) > 2 else None
    every = int(argv[3]) if len(argv) > 3 else 0
    O.reset()
    globals()["_ENTER"] = enter_due
    globals()["_ROTOR"] = _rotor_centre
    walls, machine = setup_flexible() if FLEXIBLE else setup_rigid()
    O.dt = DT
    STATE["iter0"], time0 = O.iter, O.time
    STATE["pending"] = sorted(BODIES, key=lambda d: (d["entry_iter"], d["body"]))
    STATE["report"] = report = {"flexible": FLEXIBLE, "dt": O.dt, "bodies": len(BODIES),
                                "walls": len(walls), "machine": len(machine),
                                "built": [], "series": []}
    if every > 0:
        def sample():
            if FLEXIBLE:
                pos = [[_v(O.bodies[i].state.pos) for i in h[0]] for _, h in
                       STATE["built"]]
            else:
                pos = [_v(O.bodies[h[0]].state.pos) for _, h in STATE["built"]]
            ke, pe = energies()
            report["series"].append({"iter": O.iter - STATE["iter0"],
                                     "time": O.time - time0, "bodies": len(pos),
                                     "pos": pos, "kinetic": ke, "potential": pe})
        O.engines = O.engines + [PyRunner(iterPeriod=every, command="_SAMPLE()",
                                          initRun=True)]
        globals()["_SAMPLE"] = sample
    enter_due()          # the bodies of step 0 (the runner does the later ones)
    if steps > 0:
        O.run(steps, True)
    knives = []
    for i in STATE.get("knives", []):
        b = O.bodies[i]
        knives.append([_v(b.state.pos + b.state.ori * b.shape.vertices[k])
                       for k in range(3)])
    report.update(iter=O.iter - STATE["iter0"], time=O.time - time0,
                  after=[snapshot_one(d, h) for d, h in STATE["built"]],
                  knives_after=knives)
    if outfile:
        with open(outfile, "w") as fh:
            json.dump(report, fh)
    print("stalkdem: built %d of %d %s, ran %d steps of %.3g s" % (
        len(STATE["built"]), len(BODIES), "chains" if FLEXIBLE else "clumps",
        O.iter - STATE["iter0"], O.dt))


main(sys.argv)
'''
