"""LAMMPS (PyPI ``lammps``, BPM and RIGID packages): the chopped segments as flexible
bonded-sphere chains or as rigid bodies.

``write(run, outdir, flexible=False)`` makes ``outdir/lammps/`` with

  in.stalkdem          the input script; run it from that folder with
                       ``lmp -in in.stalkdem -log none`` (the PyPI wheel needs its MPI
                       library found: ``LD_LIBRARY_PATH=<python prefix>/lib``)
  data.stalkdem        the spheres (``atom_style bpm/sphere``: one molecule per segment),
                       their velocities and spins, and (flexible) the bonds
  data.stalkdem.G      the same for entry group G >= 1 of a crop (see below)
  handoff.stalkdem[.G] flexible only: ``set`` commands that bend the chains into shape
  bodies.json          what was written, per segment and in total

``run`` is a :class:`stalkdem.Result` or a crop result (``.results``, each with
``origin`` and ``time_origin``: :mod:`exporters.crop`); every segment of every stalk is
one molecule, with ids running over the crop, placed in the world frame.

Rigid (the default): each segment is a ``fix rigid/small molecule`` body of the
hand-off's sphere model (:mod:`exporters.handoff`: spheres of the stalk's radius at most
one radius apart, masses with the segment's exact mass, centre of mass and inertia
across the stalk); intra-body pairs are excluded. Each sphere starts with
v = v_cm + w_b x (x - x_cm) and omega = w_b, where w_b = I_s^-1 L solves the sphere
model's inertia I_s for stalkdem's angular momentum L, so the body LAMMPS builds from
its spheres has stalkdem's mass, momentum and angular momentum to round-off.

Flexible (``flexible=True``): each segment is a chain of N spheres bonded by
``bond_style bpm/rotational`` (stretching, shear, bending and twisting). The chain
discretises the stalk as a continuum, not stalkdem's rod elements:

  * spheres of the stalk's radius r at the centres of N equal cells of the segment's
    material length L, N = max(1, round(L / (sqrt(4.8) r))): at that spacing h = L/N
    equal point masses plus their own 2/5 m r^2 have a thin rod's inertia m L^2/12; each
    sphere has the mass of its cell (the stalk's mass per length), so they add up to
    the segment's mass;
  * bond constants of a bond of rest length h: Kr = EA/h, Ks = GA/h, Kb = EI/h,
    Kt = GJ/h, rolling damping gamma_r = 2 C/h^2 (C: bending damping per curvature
    rate; LAMMPS's rolling damping torque is gamma_r h/2 times the relative spin), no
    other damping, unbreakable (``break no``). C is the variable ``bendingDamping``,
    0 by default: the scene's C on spheres this small (rotational inertia 2/5 m r^2)
    needs a step some 40 times below the undamped chain's (the script's comment and
    bodies.json give it), so the chains bend undamped unless asked
    (``-var bendingDamping C -var dt DT``);
  * EI, EA and GA are the scene's ``bending_stiffness``, ``stretch_rigidity`` and
    ``shear_rigidity`` (the same rigidities stalkdem's joints have); GJ of a thin-walled
    tube: J = 2 I (polar moment twice the area moment) and G = E / (2 (1 + nu)) give
    GJ = EI / (1 + nu), with the assumed :data:`POISSON` (stalkdem has no twist);
  * shape: the chain lies on a smooth curve whose tangent turns at a constant rate
    from each element's axis (at the element's centre) to the next one's, so the bend
    of a joint is spread over the joint's share of the stalk as a beam carries it (its
    bending energy is stalkdem's k_b theta^2 / 2); positions are within about
    theta l / 8 of stalkdem's rods;
  * motion: each sphere gets the rigid velocity of the rod point at its arc length and
    the rod's angular velocity, then one uniform velocity and one rigid-body spin are
    added (at most round-off plus the difference between the chain's and the rod
    chain's inertia) so that the chain's centre of mass, momentum and angular momentum
    (orbital plus the spheres' own spin) equal stalkdem's to round-off;
  * the bonds take their rest state when first computed, so the data file holds each
    chain straight (the rest state) and the script runs ``run 0`` before bending the
    chains into shape (``set ... x y z quat``, the sphere orientations by parallel
    transport along the chain, no twist).

Crops: a segment enters at its stalk's crop time of the end of its run (time_origin +
final time). LAMMPS's time 0 is the earliest; the segments of a later time (entry group
G) are read in with ``read_data data.stalkdem.G add merge`` when the run reaches
``round(t_G / dt)`` (``run N upto``), in simulated time: ``-var dt`` keeps the schedule to
half a step. After every entry the script writes ``entry.G.stalkdem`` (all atoms, full
precision). Contacts (spheres, walls): Hertz from a solid section with the stalk's EI,
with the assumed restitution, Poisson ratio and friction, as in the LIGGGHTS export.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from ._common import ExportError, atomic_dir, prepare_outdir, wrap_os_errors
from .crop import segment_numbers, stalks
from .handoff import (_check_finite, make_body, min_rotation, quat_mul, segment_ranges,
                      sphere_inertia)

FOLDER = "lammps"
SCRIPT = "in.stalkdem"
DATA = "data.stalkdem"
SHAPE = "handoff.stalkdem"
DUMP = "dump.stalkdem"
ENTRY_DUMP = "entry.{}.stalkdem"
MANIFEST = "bodies.json"

#: assumed numbers (stalkdem has no stalk-stalk contact and no twist)
POISSON = 0.3           # -, contacts and G = E / (2 (1 + nu)) for GJ
RESTITUTION = 0.5       # -, normal coefficient of restitution of a contact
FRICTION = 0.5          # -, sliding friction coefficient
#: chain spacing in sphere radii at which equal point masses with their own 2/5 m r^2
#: have a thin rod's inertia: h^2 / 12 = 2/5 r^2
CHAIN_SPACING = math.sqrt(4.8)
#: fraction of the chain's critical step (a Gershgorin bound, with damping) used
CHAIN_DT_SAFETY = 0.5
#: fraction of the Rayleigh time of the lightest sphere used as the contact step
RAYLEIGH_SAFETY = 0.2
DEFAULT_STEPS = 20000
DUMP_EVERY = 1000
#: wall margin around the segments: max(MARGIN_MIN, MARGIN_FRACTION * largest extent)
MARGIN_MIN = 0.05
MARGIN_FRACTION = 0.1
#: hand-off times closer than this are one entry group, s
SAME_TIME = 1e-12
DUMP_COLUMNS = ("id mol type mass radius x y z vx vy vz omegax omegay omegaz "
                "c_q[1] c_q[2] c_q[3] c_q[4]")


def _g(x) -> str:
    """A float at full precision (round-trips)."""
    return repr(float(x))


# ------------------------------------------------------------------ material
def rigidities(scene) -> dict:
    """EA, GA, EI, GJ (N, N, N*m^2, N*m^2) and the bending damping C (N*m^2*s) of the
    stalk, as the module doc derives them."""
    st = scene.stalk
    EI = float(st.bending_stiffness)
    return {"EA": float(st.stretch_rigidity), "GA": float(st.shear_rigidity), "EI": EI,
            "GJ": EI / (1.0 + POISSON), "C": float(st.bending_damping)}


def youngs_modulus(scene) -> float:
    """Contact E: a solid circular section with the stalk's EI, Pa."""
    st = scene.stalk
    return st.bending_stiffness / (math.pi * st.outer_radius ** 4 / 4.0)


def rayleigh_time(radius: float, density: float, E: float, nu: float) -> float:
    G = E / (2.0 * (1.0 + nu))
    return math.pi * radius * math.sqrt(density / G) / (0.1631 * nu + 0.8766)


def _round_down(x: float) -> float:
    """x rounded down to two significant digits (a readable step)."""
    e = math.floor(math.log10(x)) - 1
    return math.floor(x / 10 ** e) * 10 ** e


# ------------------------------------------------------------------ small geometry
def _unit(a):
    return a / np.linalg.norm(a)


def _slerp(a, b, u):
    """Unit vector a fraction u of the way from unit a to unit b (constant rate)."""
    s = np.linalg.norm(np.cross(a, b))
    phi = math.atan2(s, float(np.dot(a, b)))
    if phi < 1e-12:
        return _unit(a + u * (b - a))
    return (math.sin((1.0 - u) * phi) * a + math.sin(u * phi) * b) / math.sin(phi)


def quat_rotate(q, x):
    """x (3,) rotated by the unit quaternion q (w, x, y, z)."""
    w, u = q[0], np.asarray(q[1:])
    return x + 2.0 * w * np.cross(u, x) + 2.0 * np.cross(u, np.cross(u, x))


def _inertia(d, m, r):
    """Inertia tensor of spheres at offsets d from the centre of mass (point masses plus
    their own 2/5 m r^2)."""
    return sphere_inertia(d, m, r, np.zeros(3))


# ------------------------------------------------------------------ hand-off bodies
@dataclasses.dataclass
class Body:
    """One segment as LAMMPS gets it (world frame, crop time)."""
    stalk: int
    segment: int                  # id over the crop (summary.json order for one run)
    first: int
    last: int
    time: float                   # crop time of this state, s
    mass: float                   # kg (stalkdem's)
    com: np.ndarray               # (3,) m
    velocity: np.ndarray          # (3,) m/s of the centre of mass
    angular_momentum: np.ndarray  # (3,) kg*m^2/s about the centre of mass (stalkdem's)
    angular_velocity: np.ndarray  # (3,) rad/s (stalkdem's rigid-body omega)
    x: np.ndarray                 # (n, 3) sphere centres at hand-off
    x_rest: np.ndarray            # (n, 3) sphere centres of the rest state (flexible)
    v: np.ndarray                 # (n, 3)
    omega: np.ndarray             # (n, 3)
    quat: np.ndarray              # (n, 4) w, x, y, z (flexible: rest -> hand-off)
    masses: np.ndarray            # (n,)
    radii: np.ndarray             # (n,)
    bond_length: float | None     # m, rest length of the chain's bonds (flexible)
    corrections: dict             # flexible: the uniform velocity and spin added

    @property
    def spheres(self) -> int:
        return self.radii.shape[0]


def _segment_momenta(model, c, v, w, a, b):
    """Mass, centre of mass, velocity and angular momentum about the centre of mass of
    elements a..b (each a thin rod with its exact mass and inertia)."""
    sl = slice(a, b + 1)
    m = model.mass[sl]
    M = float(m.sum())
    com = (m[:, None] * c[sl]).sum(0) / M
    vel = (m[:, None] * v[sl]).sum(0) / M
    L = (m[:, None] * np.cross(c[sl] - com, v[sl] - vel)).sum(0) \
        + (model.inertia[sl, None] * w[sl]).sum(0)
    return M, com, vel, L


def rigid_body(stalk, c, t, v, w, a, b, segment, time) -> Body:
    """Elements a..b as a rigid body of the hand-off's spheres (see the module doc)."""
    model = stalk.result.model
    hb = make_body(model, c, t, v, w, a, b, segment, time)
    M, com, vel, L = _segment_momenta(model, c, v, w, a, b)
    d = hb.centres - hb.com
    Is = _inertia(d, hb.masses, hb.radii)
    wb = np.linalg.solve(Is, L)
    n = hb.spheres
    return Body(stalk=stalk.index, segment=segment, first=a, last=b,
                time=stalk.time_origin + float(time), mass=M, com=stalk.world(com),
                velocity=vel, angular_momentum=L, angular_velocity=hb.angular_velocity,
                x=stalk.world(hb.centres), x_rest=stalk.world(hb.centres),
                v=vel + np.cross(wb, d), omega=np.tile(wb, (n, 1)),
                quat=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), masses=hb.masses.copy(),
                radii=hb.radii.copy(), bond_length=None, corrections={})


_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)


def chain_body(stalk, c, t, v, w, a, b, segment, time) -> Body:
    """Elements a..b as a flexible chain of spheres (see the module doc)."""
    model = stalk.result.model
    _check_finite((c, t, v, w), a, b, segment, time)
    M, com, vel, L = _segment_momenta(model, c, v, w, a, b)
    sl = slice(a, b + 1)
    le = model.length[sl].astype(float)
    me = model.mass[sl].astype(float)
    te = t[sl] / np.linalg.norm(t[sl], axis=1)[:, None]
    S = np.concatenate([[0.0], np.cumsum(le)])          # element starts (arc length)
    Lm = float(S[-1])
    mid = S[:-1] + 0.5 * le                             # element centres
    r_max = float(model.radius[sl].max())
    N = max(1, int(round(Lm / (CHAIN_SPACING * r_max))))
    h = Lm / N
    sig = (np.arange(N) + 0.5) * h
    cum = np.concatenate([[0.0], np.cumsum(me)])
    edges = np.arange(N + 1) * h
    edges[-1] = Lm
    masses = np.diff(np.interp(edges, S, cum))
    elem = np.clip(np.searchsorted(S, sig, side="right") - 1, 0, b - a)
    radii = model.radius[sl][elem].astype(float)

    def tangent(s):
        if s <= mid[0]:
            return te[0]
        if s >= mid[-1]:
            return te[-1]
        i = int(np.searchsorted(mid, s, side="right") - 1)
        return _slerp(te[i], te[i + 1], (s - mid[i]) / (mid[i + 1] - mid[i]))

    # positions: the integral of the tangent, piece by piece between breakpoints
    pts = np.unique(np.concatenate([sig, mid[(mid > sig[0]) & (mid < sig[-1])]]))
    x_at = {float(pts[0]): np.zeros(3)}
    pos = np.zeros(3)
    for s0, s1 in zip(pts[:-1], pts[1:]):
        half = 0.5 * (s1 - s0)
        seg = sum(wq * tangent(s0 + half * (1.0 + xq))
                  for xq, wq in zip(_GAUSS_X, _GAUSS_W)) * half
        pos = pos + seg
        x_at[float(s1)] = pos
    x = np.array([x_at[float(s)] for s in sig])
    tau = np.array([tangent(s) for s in sig])
    x += com - (masses[:, None] * x).sum(0) / masses.sum()
    # motion: the rod point at each sphere's arc length
    arm = (sig - mid[elem])[:, None] * te[elem]
    vv = v[sl][elem] + np.cross(w[sl][elem], arm)
    om = w[sl][elem].astype(float)
    dv = vel - (masses[:, None] * vv).sum(0) / M
    vv = vv + dv
    d = x - com
    Lc = (masses[:, None] * np.cross(d, vv)).sum(0) \
        + ((0.4 * masses * radii ** 2)[:, None] * om).sum(0)
    dw = np.linalg.solve(_inertia(d, masses, radii), L - Lc)
    vv = vv + np.cross(dw, d)
    om = om + dw
    # orientations by parallel transport; the rest state: straight along tau[0]
    quat = np.empty((N, 4))
    quat[0] = (1.0, 0.0, 0.0, 0.0)
    for k in range(1, N):
        quat[k] = quat_mul(min_rotation(tau[k - 1], tau[k]), quat[k - 1])
        quat[k] /= np.linalg.norm(quat[k])
    x_rest = x[0] + (np.arange(N) * h)[:, None] * tau[0]
    scale_v = max(float(np.linalg.norm(vel)), 1e-300)
    return Body(stalk=stalk.index, segment=segment, first=a, last=b,
                time=stalk.time_origin + float(time), mass=M, com=stalk.world(com),
                velocity=vel, angular_momentum=L,
                angular_velocity=np.linalg.lstsq(_inertia(d, masses, radii), L,
                                                 rcond=None)[0],
                x=stalk.world(x), x_rest=stalk.world(x_rest), v=vv, omega=om,
                quat=quat, masses=masses, radii=radii,
                bond_length=h if N > 1 else None,
                corrections={"velocity_m_s": float(np.linalg.norm(dv)),
                             "velocity_rel": float(np.linalg.norm(dv)) / scale_v,
                             "spin_rad_s": float(np.linalg.norm(dw))})


def bodies(run, flexible: bool = False) -> list[Body]:
    """Every segment of every stalk at the end of its run, as LAMMPS gets it."""
    sl = stalks(run)
    firsts = segment_numbers(sl)
    out = []
    make = chain_body if flexible else rigid_body
    for stalk, first_id in zip(sl, firsts):
        f = stalk.result.final
        for k, (a, b) in enumerate(segment_ranges(f.intact)):
            out.append(make(stalk, f.c, f.t, f.v, f.w, a, b, first_id + k, f.time))
    if not out:
        raise ExportError("the result has no chopped segments (no piece of the stalk is "
                          "free of the clamp at the end of the run): nothing to hand on")
    return out


# ------------------------------------------------------------------ writing
def write(run, outdir, flexible: bool = False, dt: float | None = None,
          nsteps: int = DEFAULT_STEPS) -> Path:
    """Write ``outdir/lammps/`` (see the module doc); returns that folder."""
    stalk_list = stalks(run)
    scene = stalk_list[0].result.scene
    bl = bodies(run, flexible)
    out = prepare_outdir(outdir)
    target = out / FOLDER
    E = youngs_modulus(scene)
    rig = rigidities(scene)
    dens = [b.masses / (4.0 / 3.0 * math.pi * b.radii ** 3) for b in bl]
    k_min = int(np.argmin([d.min() for d in dens]))
    t_r = rayleigh_time(float(bl[k_min].radii.min()), float(dens[k_min].min()), E,
                        POISSON)
    dt_contact = RAYLEIGH_SAFETY * t_r
    dt_chain = chain_step(bl, rig) if flexible else math.inf
    if dt is None:
        dt = _round_down(min(dt_contact, dt_chain))
    dt = float(dt)
    if not (dt > 0 and math.isfinite(dt)):
        raise ExportError(f"time step {dt!r} is not a positive number")
    t0 = min(b.time for b in bl)
    times = sorted({round((b.time - t0) / SAME_TIME) for b in bl})
    group_of = {tk: g for g, tk in enumerate(times)}
    groups = [[] for _ in times]
    for b in sorted(bl, key=lambda b: (b.time, b.stalk, b.first)):
        groups[group_of[round((b.time - t0) / SAME_TIME)]].append(b)
    with atomic_dir(target) as tmp, wrap_os_errors(target):
        info = _write_data(tmp, groups, flexible)
        _write_script(tmp / SCRIPT, stalk_list, groups, info, flexible, rig, E, dt,
                      dt_contact, dt_chain, nsteps, t0)
        _write_manifest(tmp / MANIFEST, groups, info, flexible, rig, E, dt, dt_contact,
                        dt_chain, nsteps, t0)
    return target


def chain_step(bl, rig, damped: bool = False) -> float:
    """Critical step of the chains (per-sphere Gershgorin bound on the bonds' stiffness,
    translation plus rotation; with ``damped``, reduced for the rolling damping of the
    stalk's bending damping) times the safety."""
    best = math.inf
    for b in bl:
        if b.bond_length is None:
            continue
        h = b.bond_length
        kr, ks, kb, kt = rig["EA"] / h, rig["GA"] / h, rig["EI"] / h, rig["GJ"] / h
        c_rot = rig["C"] / h if damped else 0.0   # gamma_r h / 2 per relative spin
        nb = np.full(b.spheres, 2.0)
        nb[0] = nb[-1] = 1.0
        inertia = 0.4 * b.masses * b.radii ** 2
        om2 = nb * (2.0 * max(kr, ks) / b.masses
                    + 2.0 * (kb + kt + 0.25 * ks * h * h) / inertia)
        om = np.sqrt(om2)
        zeta = nb * 2.0 * c_rot / inertia / (2.0 * om)
        crit = 2.0 / om * (np.sqrt(1.0 + zeta ** 2) - zeta)
        best = min(best, float(crit.min()))
    return CHAIN_DT_SAFETY * best


def _walls(groups):
    allx = np.concatenate([b.x for g in groups for b in g])
    allr = np.concatenate([b.radii for g in groups for b in g])
    lo = (allx - allr[:, None]).min(0)
    hi = (allx + allr[:, None]).max(0)
    margin = max(MARGIN_MIN, MARGIN_FRACTION * float((hi - lo).max()))
    wlo, whi = lo - margin, hi + margin
    if lo[1] >= 0.0:
        wlo[1] = 0.0   # the soil is the floor
    return wlo, whi, margin


def _write_data(folder: Path, groups, flexible: bool) -> dict:
    wlo, whi, margin = _walls(groups)
    allb = [b for g in groups for b in g]
    rmax = max(float(b.radii.max()) for b in allb)
    rest = np.concatenate([b.x_rest for b in allb])
    blo = np.minimum(wlo, rest.min(0)) - 3 * rmax
    bhi = np.maximum(whi, rest.max(0)) + 3 * rmax
    aid, mol, btype = 1, 1, 0
    types = sum(1 for b in allb if b.bond_length is not None) if flexible else 0
    rows, files = [], []
    for g, members in enumerate(groups):
        atoms, vels, bonds = [], [], []
        for b in members:
            first = aid
            # flexible: the rest state in the file; rigid: the hand-off itself
            xs = b.x_rest if flexible else b.x
            for k in range(b.spheres):
                rho = b.masses[k] / (4.0 / 3.0 * math.pi * b.radii[k] ** 3)
                p, u, om = xs[k], b.v[k], b.omega[k]
                atoms.append(f"{aid} {mol} 1 {_g(2 * b.radii[k])} {_g(rho)} "
                             f"{_g(p[0])} {_g(p[1])} {_g(p[2])}")
                vels.append(f"{aid} {_g(u[0])} {_g(u[1])} {_g(u[2])} {_g(om[0])} "
                            f"{_g(om[1])} {_g(om[2])}")
                aid += 1
            bt = None
            if flexible and b.bond_length is not None:
                btype += 1
                bt = btype
                for k in range(first, aid - 1):
                    bonds.append(f"{len(bonds) + 1} {bt} {k} {k + 1}")
            rows.append({"body": b, "mol": mol, "atoms": (first, aid - 1), "group": g,
                         "bond_type": bt})
            mol += 1
        name = DATA if g == 0 else f"{DATA}.{g}"
        head = [f"stalkdem hand-off to LAMMPS: entry group {g}, {len(members)} "
                f"segments, {len(atoms)} spheres", "",
                f"{len(atoms)} atoms", "1 atom types"]
        if flexible:
            head += [f"{len(bonds)} bonds", f"{max(types, 1)} bond types"]
        head += [f"{_g(blo[0])} {_g(bhi[0])} xlo xhi", f"{_g(blo[1])} {_g(bhi[1])} ylo yhi",
                 f"{_g(blo[2])} {_g(bhi[2])} zlo zhi", "",
                 "Atoms # bpm/sphere", "", *atoms, "", "Velocities", "", *vels, ""]
        if bonds:
            head += ["Bonds", "", *bonds, ""]
        (folder / name).write_text("\n".join(head))
        files.append(name)
        if flexible:
            (folder / (SHAPE if g == 0 else f"{SHAPE}.{g}")).write_text(
                _shape_commands(rows, g))
    return dict(walls_lo=wlo, walls_hi=whi, box_lo=blo, box_hi=bhi, margin=margin,
                rows=rows, files=files, natoms=aid - 1, rmax=rmax, bond_types=btype)


def _shape_commands(rows, g) -> str:
    """``set`` commands putting entry group g's spheres into their hand-off shape."""
    L = [f"# stalkdem hand-off, entry group {g}: every sphere at its hand-off position"
         " and orientation (the bonds took the straight rest state at the run 0 before)"]
    for row in rows:
        if row["group"] != g:
            continue
        b = row["body"]
        a = row["atoms"][0]
        for k in range(b.spheres):
            q = b.quat[k]
            s = math.sqrt(max(0.0, 1.0 - q[0] * q[0]))
            theta = math.degrees(2.0 * math.atan2(np.linalg.norm(q[1:]), q[0]))
            axis = q[1:] / np.linalg.norm(q[1:]) if s > 0 and theta != 0.0 \
                else np.array([0.0, 0.0, 1.0])
            p = b.x[k]
            L.append(f"set atom {a + k} x {_g(p[0])} y {_g(p[1])} z {_g(p[2])} quat "
                     f"{_g(axis[0])} {_g(axis[1])} {_g(axis[2])} {_g(theta)}")
    return "\n".join(L) + "\n"


def _write_script(path, stalk_list, groups, info, flexible, rig, E, dt, dt_contact,
                  dt_chain, nsteps, t0):
    dt_damped = chain_step([b for gr in groups for b in gr], rig, damped=True)
    scene = stalk_list[0].result.scene
    g = np.asarray(stalk_list[0].result.model.gravity, float)
    gmag = float(np.linalg.norm(g))
    gdir = g / gmag if gmag > 0 else np.array([0.0, -1.0, 0.0])
    wlo, whi = info["walls_lo"], info["walls_hi"]
    rmax = info["rmax"]
    skin = rmax
    bond_max = max([b.bond_length or 0.0 for gr in groups for b in gr] + [0.0])
    # ghost cutoff: a contact, a bond, and (rigid/small) the largest body extent
    extent_max = max(float(np.linalg.norm(b.x - b.x[0], axis=1).max())
                     for gr in groups for b in gr)
    comm = 1.5 * max(2 * rmax + skin, bond_max + skin,
                     0.0 if flexible else extent_max + skin)
    extent = info["box_hi"] - info["box_lo"]
    nbins = max(1000, 8 * info["natoms"])
    binsize = max(2 * rmax + skin, float(np.prod(extent) / nbins) ** (1.0 / 3.0))
    version = getattr(stalk_list[0].result, "version", "") or "?"
    kind = "flexible bonded-sphere chains (bond_style bpm/rotational)" if flexible \
        else "rigid bodies (fix rigid/small molecule)"
    L = [
        f"# stalkdem hand-off to LAMMPS: {sum(len(x) for x in groups)} chopped segments "
        f"of {len(stalk_list)} stalk(s) as",
        f"# {kind}, {info['natoms']} spheres. LAMMPS time 0 is crop time {t0!r} s.",
        f"# Written by stalkdem {version}. Run from this folder:",
        "#   lmp -in in.stalkdem -log none",
        "# Every number below is an index variable: override with -var NAME VALUE.",
        "",
        "# ---- stalk rigidities (flexible chains), SI units",
        f"variable EA index {_g(rig['EA'])}   # N: stretch_rigidity of the scene",
        f"variable GA index {_g(rig['GA'])}   # N: shear_rigidity of the scene",
        f"variable EI index {_g(rig['EI'])}   # N*m^2: bending_stiffness of the scene",
        f"variable GJ index {_g(rig['GJ'])}   # N*m^2: thin tube, J = 2I, "
        f"G = E/(2(1+nu)), nu = {POISSON}",
        "variable bendingDamping index 0.0   # N*m^2*s: bending damping per curvature "
        f"rate; the scene's is {_g(rig['C'])}",
        ("#   (0 by default: on these small spheres it needs a step of about "
         f"{dt_damped:.2g} s, see the exporter's notes)" if flexible else
         "#   (flexible chains only)"),
        "",
        "# ---- contact material (spheres and walls)",
        f"variable youngsModulus index {_g(E)}   # Pa: EI / (pi r^4 / 4), a solid "
        "section with the stalk's EI",
        f"variable poissonsRatio index {_g(POISSON)}   # - (assumed)",
        f"variable restitution index {_g(RESTITUTION)}   # - (assumed)",
        f"variable friction index {_g(FRICTION)}   # - (assumed)",
        "",
        "# ---- gravity (stalkdem: -y)",
        f"variable gravity index {_g(gmag)}   # m/s^2",
        f"variable gx index {_g(gdir[0])}",
        f"variable gy index {_g(gdir[1])}",
        f"variable gz index {_g(gdir[2])}",
        "",
        "# ---- walls boxing the segments' region, m (inside the data file's box:",
        f"#      x {_g(info['box_lo'][0])}..{_g(info['box_hi'][0])}, "
        f"y {_g(info['box_lo'][1])}..{_g(info['box_hi'][1])}, "
        f"z {_g(info['box_lo'][2])}..{_g(info['box_hi'][2])})",
        f"variable xlo index {_g(wlo[0])}",
        f"variable xhi index {_g(whi[0])}",
        f"variable ylo index {_g(wlo[1])}",
        f"variable yhi index {_g(whi[1])}",
        f"variable zlo index {_g(wlo[2])}",
        f"variable zhi index {_g(whi[2])}",
        "",
        "# ---- run",
        f"variable dt index {_g(dt)}   # s: the smaller of {RAYLEIGH_SAFETY} x the "
        f"Rayleigh time ({dt_contact:.3g} s)"
        + (f" and the chains' bound ({dt_chain:.3g} s)" if flexible else "")
        + ", rounded down",
        f"variable nsteps index {int(nsteps)}   # steps after the last entry",
        f"variable dumpEvery index {DUMP_EVERY}",
        f"variable thermoEvery index {DUMP_EVERY}",
        "",
        "units si",
        "atom_style bpm/sphere",
        "atom_modify map array sort 0 0.0",
        "boundary f f f",
        "newton on off",
        f"comm_modify vel yes cutoff {_g(comm)}",
        "special_bonds lj 0 1 1 coul 0 1 1",
        f"read_data {DATA}" + (" extra/bond/per/atom 2 extra/special/per/atom 2"
                               if flexible else ""),
        f"neighbor {_g(skin)} bin",
        f"neigh_modify delay 0 binsize {_g(binsize)}"
        + ("" if flexible else " exclude molecule/intra all"),
        "",
    ]
    if flexible:
        L.append("bond_style bpm/rotational break no smooth no")
        L.append("# Kr Ks Kt Kb (EA/h GA/h GJ/h EI/h), critical Fcr Fcs Tct Tcb (unused: "
                 "break no), damping gamma_n gamma_s gamma_r gamma_t")
        for row in info["rows"]:
            b, bt = row["body"], row["bond_type"]
            if bt is None:
                continue
            h = _g(b.bond_length)
            L.append(f"bond_coeff {bt} $(v_EA/{h}) $(v_GA/{h}) $(v_GJ/{h}) $(v_EI/{h}) "
                     f"1.0 1.0 1.0 1.0 0.0 0.0 $(2.0*v_bendingDamping/{h}^2) 0.0"
                     f"   # segment {b.segment}, h = {h} m")
        if info["bond_types"] == 0:
            L.append("bond_coeff 1 1.0 1.0 1.0 1.0 1.0 1.0 1.0 1.0 0.0 0.0 0.0 0.0"
                     "   # unused: no chain has a bond")
    gran = ("granular hertz/material ${youngsModulus} ${restitution} ${poissonsRatio} "
            "tangential mindlin NULL 1.0 ${friction} damping coeff_restitution")
    L += [
        "pair_style granular",
        "pair_coeff * * " + gran.split(" ", 1)[1],
        "timestep ${dt}",
        "",
        "fix grav all gravity ${gravity} vector ${gx} ${gy} ${gz}",
        f"fix wx all wall/gran {gran} xplane ${{xlo}} ${{xhi}}",
        f"fix wy all wall/gran {gran} yplane ${{ylo}} ${{yhi}}",
        f"fix wz all wall/gran {gran} zplane ${{zlo}} ${{zhi}}",
        "compute q all property/atom quatw quati quatj quatk",
        "compute ke all ke",
        "compute erot all erotate/sphere",
        "thermo_style custom step time atoms c_ke c_erot   # J: translational, "
        "rotational kinetic energy of the spheres in the scene",
        "thermo ${thermoEvery}",
        "thermo_modify lost error",
        "",
    ]
    dump = (f"{DUMP_COLUMNS} modify format float %.17g sort id")
    for gi, members in enumerate(groups):
        name = DATA if gi == 0 else f"{DATA}.{gi}"
        tg = members[0].time - t0
        ids = ", ".join(f"{b.segment}" for b in members)
        if gi == 0:
            L.append(f"# ---- entry group 0 at LAMMPS time 0 (crop time {t0!r} s): "
                     f"segments {ids}")
            L.append("fix integ all nve/bpm/sphere" if flexible
                     else "fix rig all rigid/small molecule")
        else:
            L += [f"# ---- entry group {gi} at LAMMPS time {tg!r} s (crop time "
                  f"{members[0].time!r} s): segments {ids}",
                  f"run $(round({_g(tg)}/v_dt)) upto",
                  f"read_data {name} add merge"]
            if not flexible:
                L += ["unfix rig", "fix rig all rigid/small molecule"]
        if flexible:
            L += ["run 0 post no   # the new bonds take their (straight) rest state",
                  f"include {SHAPE if gi == 0 else f'{SHAPE}.{gi}'}"]
        L += ["run 0 post no",
              f"write_dump all custom {ENTRY_DUMP.format(gi)} {dump}"]
        if gi == 0:
            L += [f"dump dmp all custom ${{dumpEvery}} {DUMP} {DUMP_COLUMNS}",
                  'dump_modify dmp format float %.17g sort id']
        L.append("")
    L += ["run ${nsteps}", ""]
    path.write_text("\n".join(L))


def _write_manifest(path, groups, info, flexible, rig, E, dt, dt_contact, dt_chain,
                    nsteps, t0):
    rows = []
    for row in info["rows"]:
        b = row["body"]
        rows.append({
            "mol": row["mol"], "atoms": list(row["atoms"]), "spheres": b.spheres,
            "group": row["group"], "stalk": b.stalk, "segment": b.segment,
            "first_element": b.first, "last_element": b.last,
            "time_s": b.time, "lammps_time_s": b.time - t0,
            "entry_step": int(round((b.time - t0) / dt)), "mass_kg": b.mass,
            "com_m": b.com.tolist(), "velocity_m_s": b.velocity.tolist(),
            "angular_momentum_kg_m2_s": b.angular_momentum.tolist(),
            "angular_velocity_rad_s": b.angular_velocity.tolist(),
            "bond_type": row["bond_type"], "bond_length_m": b.bond_length,
            "corrections": b.corrections})
    allb = [b for g in groups for b in g]
    doc = {"format": "stalkdem-lammps-handoff", "flexible": bool(flexible),
           "crop_time_of_lammps_time0_s": t0, "dt_s": dt,
           "contact_step_bound_s": dt_contact,
           "chain_step_bound_s": dt_chain if math.isfinite(dt_chain) else None,
           "chain_step_bound_with_bending_damping_s": chain_step(allb, rig, damped=True)
           if flexible else None,
           "nsteps_after_last_entry": int(nsteps), "rigidities": rig,
           "youngs_modulus_Pa": E, "poisson": POISSON, "restitution": RESTITUTION,
           "friction": FRICTION, "walls_lo_m": info["walls_lo"].tolist(),
           "walls_hi_m": info["walls_hi"].tolist(),
           "box_lo_m": info["box_lo"].tolist(), "box_hi_m": info["box_hi"].tolist(),
           "spheres": info["natoms"], "groups": len(groups),
           "data_files": info["files"],
           "entry_dumps": [ENTRY_DUMP.format(g) for g in range(len(groups))],
           "bodies": rows, "total_mass_kg": float(sum(b.mass for b in allb)),
           "total_momentum_kg_m_s": np.sum([b.mass * b.velocity for b in allb],
                                           0).tolist(),
           "dump": DUMP, "dump_columns": DUMP_COLUMNS.replace("c_q[", "q").replace("]", "")}
    path.write_text(json.dumps(doc, indent=1))


# ------------------------------------------------------------------ reading back
def read_dump(path) -> dict:
    """{step: {column: array}} of a LAMMPS custom dump (all snapshots, sorted by id)."""
    lines = Path(path).read_text().split("\n")
    out, i = {}, 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step = int(lines[i + 1])
            n = int(lines[i + 3])
            cols = lines[i + 8].split()[2:]
            data = np.array([[float(v) for v in lines[i + 9 + k].split()]
                             for k in range(n)]).reshape(n, len(cols))
            data = data[np.argsort(data[:, cols.index("id")])] if n else data
            out[step] = {c: data[:, j] for j, c in enumerate(cols)}
            i += 9 + n
        else:
            i += 1
    return out
