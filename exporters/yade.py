"""YADE 2023.02a input: the chopped segments as clumps, or as flexible GridNode chains.

``write(result, outdir)`` makes ``outdir/yade/stalkdem.py``, a self-contained script:

    cd outdir/yade && OMP_NUM_THREADS=1 yade -n -x stalkdem.py [STEPS [OUT.json [EVERY]]]

It builds the scene and, given STEPS, runs that many steps; given OUT.json it writes what
it built and its state after STEPS steps (and, with EVERY, the body/node positions every
EVERY steps) to that file. Every material number is a named constant at the top.

Rigid (default): every segment is a clump of the hand-off spheres
(:mod:`exporters.handoff`): each member sphere gets its hand-off mass (so the clump has
the segment's exact mass and centre of mass) and its own inertia 2/5 m r^2; the clump
gets the segment's velocity and angular velocity, and its angular momentum
R diag(I) R^T w as well (YADE drops a clump's angVel after one step otherwise). Spheres
touch each other and six walls boxing the segments' region by a linear frictional
contact (``FrictMat``, kn = E r).

Flexible (``flexible=True``): every segment is a chain of GridNodes at stalkdem's nodes
(element ends; mass lumped half an element to each end node) joined by GridConnections
(the elements). Each bond is a ``CohFrictPhys`` written after creation from the stalk's
properties for the bond length l: stretching kn = EA / l (EA the stalk's
stretch_rigidity, which is stalkdem's joint spring k_n times its length share),
bending kr = EI / l (EI = scene.stalk.bending_stiffness, as stalkdem's k_b), shear
ks = 12 EI / l^3 (with ``avoidGranularRatcheting=False`` this pairs with kr into the
exact Euler-Bernoulli element stiffness), twist ktw = EI / ((1 + nu) l) (a solid
section; stalkdem has no twist). Nodes start at stalkdem's node positions with the
velocities of the element ends (mean of both ends at a joint). The bending damper of
stalkdem has no counterpart here (the cohesive law is elastic). Nodes touch the walls;
GridConnections of different chains touch each other.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ._common import ExportError, atomic_dir, prepare_outdir, wrap_os_errors
from .handoff import at_end, segment_ranges, _check_finite
from .liggghts import youngs_modulus

FOLDER = "yade"
SCRIPT = "stalkdem.py"
POISSON = 0.3
FRICTION = 0.5
#: fraction of the critical step used
DT_SAFETY = 0.3
MARGIN_MIN = 0.05
MARGIN_FRACTION = 0.1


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


def _walls(points_lo, points_hi):
    lo, hi = np.asarray(points_lo), np.asarray(points_hi)
    margin = max(MARGIN_MIN, MARGIN_FRACTION * float((hi - lo).max()))
    wlo, whi = lo - margin, hi + margin
    if lo[1] >= 0.0:
        wlo[1] = 0.0   # the soil is the floor
    return wlo, whi


def _rigid_data(result):
    h = at_end(result)
    E = youngs_modulus(result)
    bodies = []
    for b in h.bodies:
        bodies.append({"segment": b.segment, "first": b.first, "last": b.last,
                       "mass": b.mass, "com": b.com, "vel": b.velocity,
                       "angvel": b.angular_velocity, "inertia": b.inertia,
                       "quat_wxyz": b.quaternion, "centres": b.centres,
                       "radii": b.radii, "masses": b.masses})
    lo, hi = h.bounds()
    # step: linear contact kn = E r against the smallest effective mass of a member
    # (>= half its own mass); critical dt = 2 / omega = 2 sqrt(m / k) / ... taken as
    # sqrt(m_eff / kn) times DT_SAFETY
    kn = E * max(float(b.radii.max()) for b in h.bodies)
    m_min = min(float(b.masses.min()) for b in h.bodies)
    dt = DT_SAFETY * math.sqrt(0.5 * m_min / kn)
    return h, bodies, lo, hi, E, dt


def _qmul(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _min_rotation(a, b):
    """Unit quaternion (w, x, y, z) of the smallest rotation taking unit a to unit b."""
    c = float(np.dot(a, b))
    axis = np.cross(a, b)
    if c < -1.0 + 1e-12:     # opposite: any perpendicular axis
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return np.array([0.0, *perp])
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def _flexible_data(result):
    r = result
    f, model, st = r.final, r.model, r.scene.stalk
    ranges = segment_ranges(f.intact)
    if not ranges:
        raise ExportError("the result has no chopped segments (no piece of the stalk is "
                          f"free of the clamp at t = {f.time:.6g} s): nothing to hand on")
    EI, EA = st.bending_stiffness, st.stretch_rigidity
    nu = POISSON
    chains, lo, hi = [], [], []
    omega2 = 0.0
    for si, (a, b) in enumerate(ranges):
        _check_finite((f.c, f.t, f.v, f.w), a, b, si, f.time)
        sl = slice(a, b + 1)
        c, t, v, w = f.c[sl], f.t[sl], f.v[sl], f.w[sl]
        l = model.length[sl]
        half = 0.5 * l[:, None] * t
        lower, upper = c - half, c + half
        vlo = v - np.cross(w, half)
        vhi = v + np.cross(w, half)
        n = b - a + 1
        pos = np.empty((n + 1, 3))
        vel = np.empty((n + 1, 3))
        angvel = np.empty((n + 1, 3))
        pos[0], pos[-1] = lower[0], upper[-1]
        pos[1:-1] = 0.5 * (upper[:-1] + lower[1:])
        vel[0], vel[-1] = vlo[0], vhi[-1]
        vel[1:-1] = 0.5 * (vhi[:-1] + vlo[1:])
        angvel[0], angvel[-1] = w[0], w[-1]
        angvel[1:-1] = 0.5 * (w[:-1] + w[1:])
        mass = np.zeros(n + 1)
        mass[:-1] += 0.5 * model.mass[sl]
        mass[1:] += 0.5 * model.mass[sl]
        radius = np.empty(n + 1)
        radius[:-1] = model.radius[sl]
        radius[-1] = model.radius[b]
        radius[1:-1] = np.maximum(model.radius[a:b], model.radius[a + 1:b + 1])
        blen = l.astype(float)               # rest lengths: joints closed
        kn, ks, kr = EA / blen, 12.0 * EI / blen ** 3, EI / blen
        # node tangents (an interior node: the bisector of its two elements) and node
        # orientations by parallel transport from node 0 (no twist between nodes)
        tan = np.empty((n + 1, 3))
        tan[0], tan[-1] = t[0], t[-1]
        bis = t[:-1] + t[1:]
        tan[1:-1] = bis / np.linalg.norm(bis, axis=1)[:, None]
        ori = [np.array([1.0, 0.0, 0.0, 0.0])]
        for i in range(n):
            ori.append(_qmul(_min_rotation(tan[i], tan[i + 1]), ori[-1]))
        rest = pos[0] + np.concatenate([[0.0], np.cumsum(blen)])[:, None] * tan[0]
        ktw = EI / ((1.0 + nu) * blen)
        inertia = 0.4 * mass * radius ** 2
        for i in range(n + 1):
            cs = [k for k in (i - 1, i) if 0 <= k < n]
            tr = sum(2.0 * max(kn[k], ks[k]) for k in cs) / mass[i]
            rot = sum(2.0 * kr[k] + 2.0 * ks[k] * (0.5 * blen[k]) ** 2 for k in cs) \
                / inertia[i]
            omega2 = max(omega2, 2.0 * (tr + rot))
        chains.append({"segment": si, "first": a, "last": b, "pos": pos, "rest": rest,
                       "ori_wxyz": np.array(ori), "vel": vel,
                       "angvel": angvel, "mass": mass, "radius": radius,
                       "inertia": inertia, "kn": kn, "ks": ks, "kr": kr, "ktw": ktw,
                       "total_mass": float(model.mass[sl].sum())})
        lo.append((pos - radius[:, None]).min(0))
        hi.append((pos + radius[:, None]).max(0))
    dt = DT_SAFETY * 2.0 / math.sqrt(omega2)
    return chains, np.min(lo, 0), np.max(hi, 0), dt


def write(result, outdir, flexible: bool = False) -> Path:
    """Write ``outdir/yade/stalkdem.py`` (see the module doc); returns the folder."""
    E = youngs_modulus(result)
    if flexible:
        chains, lo, hi, dt = _flexible_data(result)
        data = chains
    else:
        _, data, lo, hi, E, dt = _rigid_data(result)
    wlo, whi = _walls(lo, hi)
    g = np.asarray(result.model.gravity, float)
    out = prepare_outdir(outdir)
    target = out / FOLDER
    header = _header(result, flexible, len(data), E, g, dt, wlo, whi)
    body = "BODIES = [\n" + ",\n".join(
        "    {" + ", ".join(f"{k!r}: {_lit(v)}" for k, v in d.items()) + "}"
        for d in data) + "]\n"
    with atomic_dir(target) as tmp, wrap_os_errors(target):
        (tmp / SCRIPT).write_text(header + body + _SCRIPT_BODY)
    return target


def _header(result, flexible, n, E, g, dt, wlo, whi) -> str:
    kind = "flexible GridNode chains" if flexible else "clumps"
    return f'''"""stalkdem hand-off to YADE 2023.02a: {n} chopped segments as {kind}.

Written by stalkdem {result.version or "?"} from the end of a run (stalkdem t =
{result.final.time!r} s; YADE's O.time 0 is that instant).

    OMP_NUM_THREADS=1 yade -n -x stalkdem.py [STEPS [OUT.json [EVERY]]]

STEPS: steps to run after building (default 0); OUT.json: write what was built and the
state after STEPS steps there; EVERY: also record positions every EVERY steps.
"""
import json
import math
import sys

# ---- material and run settings (SI units)
YOUNG = {E!r}        # Pa: EI / (pi r^4 / 4), a solid section with the stalk's EI
POISSON = {POISSON!r}          # - (assumed)
FRICTION = {FRICTION!r}          # - sliding friction coefficient (assumed)
DENSITY = 1000.0       # kg/m^3: walls only; the segments' masses are exact (below)
DAMPING = 0.0          # NewtonIntegrator (local) damping; 0 keeps the motion undamped
GRAVITY = {_lit(g)}   # m/s^2
DT = {dt!r}     # s: {DT_SAFETY} of a critical-step bound of the contacts/bonds
WALLS_LO = {_lit(wlo)}   # m, the walls boxing the segments' region
WALLS_HI = {_lit(whi)}
FLEXIBLE = {bool(flexible)!r}

'''


_SCRIPT_BODY = r'''

from yade import O, utils, Vector3, Quaternion
from yade import *  # noqa: F401,F403  (engines, functors, materials)
if FLEXIBLE:
    from yade.gridpfacet import gridNode, gridConnection


def _walls(mat, mask):
    ids = []
    for axis in range(3):
        for pos, sense in ((WALLS_LO[axis], 1), (WALLS_HI[axis], -1)):
            w = utils.wall(pos, axis, sense=sense, material=mat, mask=mask)
            ids.append(O.bodies.append(w))
    return ids


def build_rigid():
    mat = O.materials.append(FrictMat(young=YOUNG, poisson=POISSON, density=DENSITY,
                                      frictionAngle=math.atan(FRICTION), label="stalk"))
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom()],
                        [Ip2_FrictMat_FrictMat_FrictPhys()],
                        [Law2_ScGeom_FrictPhys_CundallStrack()]),
        NewtonIntegrator(damping=DAMPING, gravity=Vector3(*GRAVITY), label="newton"),
    ]
    walls = _walls(mat, 1)
    # YADE computes a clump's mass, centre and inertia from its members' volumes and
    # material densities (overlaps counted twice with discretization=0): one material
    # per distinct member density makes each member's mass the hand-off mass, so the
    # clump gets the segment's mass and centre of mass exactly.
    mats = {}
    built = []
    for d in BODIES:
        members = []
        for x, r, m in zip(d["centres"], d["radii"], d["masses"]):
            rho = m / (4.0 / 3.0 * math.pi * r ** 3)
            if rho not in mats:
                mats[rho] = O.materials.append(FrictMat(
                    young=YOUNG, poisson=POISSON, density=rho,
                    frictionAngle=math.atan(FRICTION)))
            members.append(utils.sphere(Vector3(*x), r, material=mats[rho]))
        cid, mids = O.bodies.appendClumped(members, discretization=0)
        st = O.bodies[cid].state
        w = Vector3(*d["angvel"])
        st.vel = Vector3(*d["vel"])
        st.angVel = w
        R = st.ori.toRotationMatrix()
        I = st.inertia
        wl = R.transpose() * w
        st.angMom = R * Vector3(I[0] * wl[0], I[1] * wl[1], I[2] * wl[2])
        built.append((cid, mids))
    return built, walls


def build_flexible():
    mat = O.materials.append(CohFrictMat(
        young=YOUNG, poisson=POISSON, density=DENSITY, frictionAngle=math.atan(FRICTION),
        normalCohesion=1e30, shearCohesion=1e30, momentRotationLaw=True,
        isCohesive=True, fragile=False, label="stalk"))
    wmat = O.materials.append(CohFrictMat(
        young=YOUNG, poisson=POISSON, density=DENSITY, frictionAngle=math.atan(FRICTION),
        isCohesive=False, momentRotationLaw=False, label="walls"))
    # engines first: gridConnection() creates the bonds through them
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_GridConnection_Aabb(), Bo1_Sphere_Aabb(),
                               Bo1_Wall_Aabb()]),
        InteractionLoop(
            [Ig2_GridNode_GridNode_GridNodeGeom6D(avoidGranularRatcheting=False),
             Ig2_GridConnection_GridConnection_GridCoGridCoGeom(),
             Ig2_Wall_Sphere_ScGeom()],
            [Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True,
                                                      setCohesionOnNewContacts=False)],
            [Law2_ScGeom6D_CohFrictPhys_CohesionMoment(),
             Law2_GridCoGridCoGeom_FrictPhys_CundallStrack(),
             Law2_ScGeom_FrictPhys_CundallStrack()]),
        NewtonIntegrator(damping=DAMPING, gravity=Vector3(*GRAVITY), label="newton"),
    ]
    walls = _walls(wmat, 2)
    built = []
    for d in BODIES:
        # the bonds take the configuration they are made in as their rest state: make
        # them in the segment's rest shape (straight, joints closed), then put the nodes
        # where stalkdem has them, turned with the chain (no twist), so the chain holds
        # stalkdem's bending and springs back from it
        nodes = []
        for x, r in zip(d["rest"], d["radius"]):
            nodes.append(O.bodies.append(gridNode(Vector3(*x), r, wire=False,
                                                  fixed=False, material=mat)))
        conns = []
        for k in range(len(nodes) - 1):
            r = min(d["radius"][k], d["radius"][k + 1])
            conns.append(O.bodies.append(gridConnection(nodes[k], nodes[k + 1], r,
                                                        material=mat)))
            i = O.interactions[nodes[k], nodes[k + 1]]
            i.phys.kn = d["kn"][k]
            i.phys.ks = d["ks"][k]
            i.phys.kr = d["kr"][k]
            i.phys.ktw = d["ktw"][k]
        built.append((nodes, conns))
    # one step at rest, of negligible length, so that the bonds record the rest shape
    # as their reference (YADE takes the first step's node orientations for it)
    O.dt = 1e-30
    O.run(1, True)
    for d, (nodes, conns) in zip(BODIES, built):
        for k, nid in enumerate(nodes):
            b = O.bodies[nid]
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
    return built, walls


def _v(x):
    return [float(x[0]), float(x[1]), float(x[2])]


def snapshot(built):
    out = []
    if FLEXIBLE:
        for nodes, conns in built:
            st = [O.bodies[i].state for i in nodes]
            out.append({"nodes": len(nodes), "connections": len(conns),
                        "mass": sum(s.mass for s in st),
                        "momentum": [sum(s.mass * s.vel[k] for s in st) for k in range(3)],
                        "pos": [_v(s.pos) for s in st], "vel": [_v(s.vel) for s in st]})
    else:
        for cid, mids in built:
            st = O.bodies[cid].state
            out.append({"members": len(mids), "mass": st.mass, "pos": _v(st.pos),
                        "vel": _v(st.vel), "angVel": _v(st.angVel),
                        "angMom": _v(st.angMom), "inertia": _v(st.inertia),
                        "ori_wxyz": [st.ori[3], st.ori[0], st.ori[1], st.ori[2]],
                        "member_pos": [_v(O.bodies[i].state.pos) for i in mids],
                        "member_mass": [O.bodies[i].state.mass for i in mids]})
    return out


def main(argv):
    steps = int(argv[1]) if len(argv) > 1 else 0
    outfile = argv[2] if len(argv) > 2 else None
    every = int(argv[3]) if len(argv) > 3 else 0
    O.reset()
    built, walls = build_flexible() if FLEXIBLE else build_rigid()
    O.dt = DT
    iter0, time0 = O.iter, O.time
    report = {"flexible": FLEXIBLE, "dt": O.dt, "bodies": len(built),
              "walls": len(walls), "built": snapshot(built), "series": []}
    if every > 0:
        def sample():
            if FLEXIBLE:
                pos = [[_v(O.bodies[i].state.pos) for i in nodes] for nodes, _ in built]
            else:
                pos = [_v(O.bodies[cid].state.pos) for cid, _ in built]
            report["series"].append({"iter": O.iter - iter0, "time": O.time - time0,
                                     "pos": pos})
        sample()
        O.engines = O.engines + [PyRunner(iterPeriod=every, command="_SAMPLE()",
                                          initRun=False)]
        globals()["_SAMPLE"] = sample
    if steps > 0:
        O.run(steps, True)
    report.update(iter=O.iter - iter0, time=O.time - time0, after=snapshot(built))
    if outfile:
        with open(outfile, "w") as fh:
            json.dump(report, fh)
    print("stalkdem: built %d %s, ran %d steps of %.3g s" % (
        len(built), "chains" if FLEXIBLE else "clumps", O.iter - iter0, O.dt))


main(sys.argv)
'''
