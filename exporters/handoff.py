"""The hand-off state: every chopped segment as a rigid body made of spheres.

This is what the LIGGGHTS and YADE writers hand on. Each segment (a run of elements
between broken joints, not held by the clamp) becomes a :class:`Body`: its exact
rigid-body state from stalkdem (mass, centre of mass, velocity of the centre of mass,
angular velocity = angular momentum over inertia, inertia tensor about the centre of
mass, and the orientation of the tensor's principal axes as a unit quaternion,
scalar first) and a sphere model of its shape.

Sphere rule (per element e of length l and radius r, axis t, centre c):
  * n = max(2, ceil((l + g/2) / r)) intervals (g: the joint gaps at the element's two
    ends inside the segment, zero for a closed joint); spheres of radius r at c + s t
    with s = -l/2 + k l/n, k = 0..n: both element ends and in-between spheres, at most
    one radius apart (to round-off, 1e-9 r) even across a stretched joint;
  * the element's mass is shared among its spheres with weights proportional to
    1 - beta (2 s / l)^2, beta in [0, 0.9] chosen so that the spheres (point masses plus
    their own 2/5 m r^2) have exactly the thin rod's inertia m l^2/12 about the axes
    across the element (possible when l > 2.2 r; shorter elements use beta = 0.9);
  * consecutive elements of a segment share the sphere at their joint: one sphere at
    the joint (the mid-point of the two element ends) with the sum of both end masses;
  * the sphere masses are scaled to sum to the segment's exact mass, and all centres are
    shifted by the (sub-micrometre, at most half a joint gap) difference between their
    mass centre and the segment's, so the spheres' centre of mass is the segment's;
  * bonds join consecutive spheres (for a flexible hand-off; the rigid ones ignore them).
The sphere model's own inertia (``sphere_inertia``) equals the segment's inertia tensor
across the elements and adds the spheres' own 2/5 m r^2 about each element's axis (a thin
rod has none): that is the inertia a consumer that builds the body from the spheres
(LIGGGHTS fix rigid, YADE clumps) uses.

Modes:
  * :func:`at_end`: every segment at the end of the run (the default);
  * :func:`stream`: each segment once, when its centre of mass first crosses the plane
    z = plane_z as a free body, found in the saved frames: the crossing time is
    interpolated between the two frames around it (z of the centre of mass is linear in
    time in free flight: gravity acts in -y), and the body is carried from the earlier
    frame to that time as a rigid body in free flight (centre of mass ballistic, exact;
    rotation torque-free with constant angular momentum, integrated). A segment already
    past the plane when it comes free is taken at the first frame where it is free
    (``crossed`` False); one that never gets there is listed in ``missing``;
  * :func:`inflow`: the statistics of the at-end or stream hand-off (:class:`Inflow`):
    segment classes (length bins, each with a representative segment as its template
    and its share of the mass), the run's mean segment mass flow and the mass-weighted
    mean and standard deviation of the segments' velocities, for a flow code that
    inserts segments statistically (not the run's exact bodies).

Crops: every function takes a :class:`stalkdem.Result` or a crop result (an object with
``.results``, a list of Results, each in its stalk's local frame with attributes
``origin``, the world position of its local origin, m, and ``time_origin``, the crop
time of its local t = 0, s; a single Result counts as origin 0, time 0). The bodies of
all stalks are handed on together, translated by their ``origin`` and shifted by their
``time_origin`` (the world frame and the crop's clock), numbered in one sequence, each
with ``stalk`` (which result) and ``segment`` (its index among that stalk's segments).

Nothing to hand on is a valid outcome: a hand-off with no body carries ``note``, one
sentence saying why (:meth:`stalkdem.Result.handoff_note`, or the plane that no segment
crossed); the writers then write their folder with ``NOTHING_TO_HAND_ON.txt``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from stalkdem.segments import piece_ranges, rigid_body

from ._common import ExportError

#: largest weight curvature of the sphere masses (keeps the end spheres' masses > 0)
BETA_MAX = 0.9


@dataclasses.dataclass
class Body:
    index: int                    # position in the hand-off (0-based)
    segment: int                  # which of the run's segments (0-based, along the stalk)
    first: int                    # first element of the segment
    last: int                     # last element (inclusive)
    time: float                   # s, time of this state
    mass: float                   # kg
    length: float                 # m, material length
    com: np.ndarray               # (3,) m
    velocity: np.ndarray          # (3,) m/s, of the centre of mass
    angular_velocity: np.ndarray  # (3,) rad/s
    inertia: np.ndarray           # (3, 3) kg*m^2 about the centre of mass (stalkdem's)
    principal_moments: np.ndarray  # (3,) kg*m^2, ascending
    quaternion: np.ndarray        # (4,) scalar first: principal frame -> world
    centres: np.ndarray           # (n, 3) m, sphere centres
    radii: np.ndarray             # (n,) m
    masses: np.ndarray            # (n,) kg
    bonds: np.ndarray             # (k, 2) sphere indices (local), consecutive spheres
    bond_lengths: np.ndarray      # (k,) m
    crossed: bool = True          # stream: crossed the plane as a free body
    stalk: int = 0                # crop: which stalk (result) it comes from

    @property
    def spheres(self) -> int:
        return self.radii.shape[0]

    @property
    def sphere_velocities(self) -> np.ndarray:
        """v_cm + w x (x - x_cm) of every sphere, m/s."""
        return self.velocity + np.cross(self.angular_velocity, self.centres - self.com)

    @property
    def momentum(self) -> np.ndarray:
        return self.mass * self.velocity

    @property
    def sphere_inertia(self) -> np.ndarray:
        """Inertia tensor of the sphere model about the centre of mass (point masses
        plus each sphere's own 2/5 m r^2), kg*m^2."""
        return sphere_inertia(self.centres, self.masses, self.radii, self.com)

    @property
    def rotation(self) -> np.ndarray:
        """The rotation matrix of :attr:`quaternion` (columns: principal axes)."""
        return quat_to_matrix(self.quaternion)


@dataclasses.dataclass
class Handoff:
    mode: str                     # "at_end" or "stream"
    plane_z: float | None         # m, stream only
    time: float                   # s: the earliest body's time (crop time)
    gravity: np.ndarray           # (3,) m/s^2
    bodies: list                  # [Body], by time
    missing: list                 # stream: (stalk, segment) of segments that never crossed
    segments: int                 # segments of the run(s)
    note: str | None = None       # why there is no body (None when there are bodies)
    stalks: int = 1               # results handed on (1, or the crop's stalks)

    @property
    def mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    @property
    def momentum(self) -> np.ndarray:
        return np.sum([b.momentum for b in self.bodies], axis=0)

    @property
    def spheres(self) -> int:
        return int(sum(b.spheres for b in self.bodies))

    @property
    def empty(self) -> bool:
        return not self.bodies

    def bounds(self):
        """(lo, hi) corners of the box holding every sphere, m."""
        return bounds(self.bodies)


def bounds(bodies):
    """(lo, hi) corners of the box holding every sphere of ``bodies``, m."""
    lo = np.min([(b.centres - b.radii[:, None]).min(0) for b in bodies], 0)
    hi = np.max([(b.centres + b.radii[:, None]).max(0) for b in bodies], 0)
    return lo, hi


# ------------------------------------------------------------------ results and crops
@dataclasses.dataclass
class Source:
    """One stalk's result with where and when its local frame sits in the world."""
    index: int
    result: object
    origin: np.ndarray            # (3,) m
    time_origin: float            # s


def sources(obj) -> list:
    """The :class:`Source` list of a Result (one, at origin 0 and time 0) or a crop
    result (``.results``, each with ``origin`` and ``time_origin``)."""
    results = getattr(obj, "results", None)
    if results is None:
        results = [obj]
    out = []
    for i, r in enumerate(results):
        origin = np.asarray(getattr(r, "origin", None) if getattr(r, "origin", None)
                            is not None else np.zeros(3), float).reshape(3)
        t0 = float(getattr(r, "time_origin", 0.0) or 0.0)
        if not (np.all(np.isfinite(origin)) and math.isfinite(t0)):
            raise ExportError(f"stalk {i} has a non-finite origin {origin.tolist()} or "
                              f"time_origin {t0!r}")
        out.append(Source(index=i, result=r, origin=origin, time_origin=t0))
    if not out:
        raise ExportError("the crop result holds no stalk results")
    return out


def first_result(obj):
    """The first stalk's Result of a Result or a crop result (scene, model, rotor)."""
    return sources(obj)[0].result


def note_of(obj) -> str:
    """Why ``obj`` (Result or crop) has nothing to hand on, in one sentence."""
    srcs = sources(obj)
    notes = []
    for s in srcs:
        fn = getattr(s.result, "handoff_note", None)
        n = fn() if callable(fn) else None
        notes.append(n or f"no piece of the stalk is free of the clamp at t = "
                     f"{s.result.final.time:.6g} s")
    if len(srcs) == 1:
        return notes[0]
    distinct = sorted(set(notes), key=notes.index)
    return (f"none of the crop's {len(srcs)} stalks has a chopped segment: "
            + "; ".join(distinct[:3]) + ("; ..." if len(distinct) > 3 else ""))


def duration_of(obj) -> float:
    """The time the run (or the crop) spans, s: first stalk's start to last stalk's end."""
    srcs = sources(obj)
    start = min(s.time_origin for s in srcs)
    end = max(s.time_origin + float(s.result.final.time) for s in srcs)
    return end - start


def _placed(body: Body, src: Source) -> Body:
    """``body`` (local frame and time) in the world frame and on the crop's clock."""
    if not np.any(src.origin) and src.time_origin == 0.0 and src.index == 0:
        return body
    return dataclasses.replace(body, com=body.com + src.origin,
                               centres=body.centres + src.origin,
                               time=body.time + src.time_origin, stalk=src.index)


def _numbered(bodies):
    bodies.sort(key=lambda bd: (bd.time, bd.stalk, bd.first))
    for i, bd in enumerate(bodies):
        bd.index = i
    return bodies


# ------------------------------------------------------------------ small geometry
def sphere_inertia(centres, masses, radii, com) -> np.ndarray:
    d = centres - com
    eye = np.eye(3)
    dd = np.einsum("ij,ij->i", d, d)
    point = (masses[:, None, None] * (dd[:, None, None] * eye
                                      - d[:, :, None] * d[:, None, :])).sum(0)
    return point + (0.4 * masses * radii ** 2).sum() * eye


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a proper rotation matrix."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    cand = np.array([1.0 + tr, 1.0 + m[0, 0] - m[1, 1] - m[2, 2],
                     1.0 - m[0, 0] + m[1, 1] - m[2, 2], 1.0 - m[0, 0] - m[1, 1] + m[2, 2]])
    i = int(np.argmax(cand))
    s = 2.0 * math.sqrt(max(cand[i], 0.0))
    if i == 0:
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
             (m[1, 0] - m[0, 1]) / s]
    elif i == 1:
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s,
             (m[0, 2] + m[2, 0]) / s]
    elif i == 2:
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s,
             (m[1, 2] + m[2, 1]) / s]
    else:
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s,
             0.25 * s]
    q = np.array(q)
    if q[0] < 0:
        q = -q
    return q / np.linalg.norm(q)


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quat_mul(p, q) -> np.ndarray:
    """Hamilton product p q of quaternions (w, x, y, z)."""
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def min_rotation(a, b) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the smallest rotation taking unit a to unit b."""
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:     # opposite: any perpendicular axis
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return np.array([0.0, *(perp / np.linalg.norm(perp))])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def principal_frame(inertia: np.ndarray):
    """(moments ascending, right-handed rotation matrix whose columns are the principal
    axes, unit quaternion of it)."""
    sym = 0.5 * (inertia + inertia.T)
    vals, vecs = np.linalg.eigh(sym)
    # a deterministic sign for each axis: its largest component positive
    for k in range(3):
        j = int(np.argmax(np.abs(vecs[:, k])))
        if vecs[j, k] < 0:
            vecs[:, k] = -vecs[:, k]
    if np.linalg.det(vecs) < 0:
        vecs[:, 2] = -vecs[:, 2]
    # orthonormalise to round-off (eigh already is, this makes the quaternion exact)
    u, _, vt = np.linalg.svd(vecs)
    R = u @ vt
    scale = max(float(np.abs(vals).max()), 1e-300)
    vals = np.where(np.abs(vals) < 1e-12 * scale, 0.0, vals)   # a rod's zero moment
    return vals, R, matrix_to_quat(R)


# ------------------------------------------------------------------ sphere model
def _weights(n: int, length: float, radius: float) -> np.ndarray:
    """Mass weights (sum 1) of the n + 1 spheres along one element (see module doc)."""
    x = np.linspace(-1.0, 1.0, n + 1)
    target = 1.0 / 3.0 - 1.6 * (radius / length) ** 2   # mean of x^2 = (2s/l)^2
    s0, s2, s4 = len(x), (x ** 2).sum(), (x ** 4).sum()
    # mean x^2 under weights 1 - beta x^2 is (s2 - beta s4) / (s0 - beta s2)
    beta = (s2 - target * s0) / (s4 - target * s2)
    beta = min(max(beta, 0.0), BETA_MAX)
    w = 1.0 - beta * x ** 2
    return w / w.sum()


def sphere_model(model, c, t, first: int, last: int, mass: float, com: np.ndarray):
    """(centres, radii, masses, bonds, bond_lengths) of elements first..last."""
    pos, rad, ms = [], [], []
    half = 0.5 * model.length[first:last + 1, None] * t[first:last + 1]
    lower, upper = c[first:last + 1] - half, c[first:last + 1] + half
    gaps = np.zeros(last - first + 2)    # joint gaps inside the segment, m
    gaps[1:-1] = np.linalg.norm(lower[1:] - upper[:-1], axis=1)
    for e in range(first, last + 1):
        le, re = float(model.length[e]), float(model.radius[e])
        # spacing l/n, and at a shared joint sphere l/n + gap/2: at most r
        reach = le + 0.5 * (gaps[e - first] + gaps[e - first + 1])
        n = max(2, int(math.ceil(reach / re - 1e-9)))
        s = np.linspace(-0.5 * le, 0.5 * le, n + 1)
        p = c[e] + s[:, None] * t[e]
        m = float(model.mass[e]) * _weights(n, le, re)
        if pos:   # share the joint sphere with the element below
            pos[-1] = 0.5 * (pos[-1] + p[0])
            rad[-1] = max(rad[-1], re)
            ms[-1] += m[0]
            p, m = p[1:], m[1:]
        pos.extend(p)
        rad.extend([re] * len(p))
        ms.extend(m)
    centres = np.array(pos)
    radii = np.array(rad)
    masses = np.array(ms)
    masses *= mass / masses.sum()
    centres += com - (masses[:, None] * centres).sum(0) / masses.sum()
    bonds = np.column_stack([np.arange(len(radii) - 1), np.arange(1, len(radii))])
    blen = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    return centres, radii, masses, bonds.astype(np.int64), blen


# ------------------------------------------------------------------ bodies
class _Arrays:
    """What :func:`stalkdem.segments.rigid_body` reads of a state."""

    def __init__(self, c, t, v, w):
        self.c, self.t, self.v, self.w = c, t, v, w


def _check_finite(arrs, first, last, index, time):
    sl = slice(first, last + 1)
    for name, a in zip("ctvw", arrs):
        if not np.all(np.isfinite(a[sl])):
            raise ExportError(f"segment {index} (elements {first}..{last}) has a "
                              f"non-finite state ({name}) at t = {time:.6g} s")


def make_body(model, c, t, v, w, first, last, index, time) -> Body:
    """The hand-off body of elements first..last of a state given as arrays."""
    _check_finite((c, t, v, w), first, last, index, time)
    M, com, vel, omega, inertia = rigid_body(model, _Arrays(c, t, v, w), first, last)
    for name, val in (("centre of mass", com), ("velocity", vel),
                      ("angular velocity", omega), ("inertia", inertia)):
        if not np.all(np.isfinite(val)):
            raise ExportError(f"segment {index} (elements {first}..{last}) has a "
                              f"non-finite {name} at t = {time:.6g} s")
    centres, radii, masses, bonds, blen = sphere_model(model, c, t, first, last, M, com)
    moments, _, q = principal_frame(inertia)
    return Body(index=index, segment=index, first=first, last=last, time=float(time),
                mass=M,
                length=float(model.length[first:last + 1].sum()), com=com,
                velocity=vel, angular_velocity=omega, inertia=inertia,
                principal_moments=moments, quaternion=q, centres=centres, radii=radii,
                masses=masses, bonds=bonds, bond_lengths=blen)


def segment_ranges(intact) -> list:
    """(first, last) of every piece not held by the clamp."""
    return [(a, b) for a, b, attached in piece_ranges(np.asarray(intact)) if not attached]


def _gravity(obj) -> np.ndarray:
    return np.asarray(first_result(obj).model.gravity, float).copy()


def at_end(obj) -> Handoff:
    """Every segment at the end of its stalk's run (a crop's stalks end at different
    crop times: each body carries its own)."""
    srcs = sources(obj)
    bodies, nseg = [], 0
    for src in srcs:
        r = src.result
        f = r.final
        ranges = segment_ranges(f.intact)
        nseg += len(ranges)
        for i, (a, b) in enumerate(ranges):
            bodies.append(_placed(make_body(r.model, f.c, f.t, f.v, f.w, a, b, i,
                                            f.time), src))
    bodies = _numbered(bodies)
    return Handoff(mode="at_end", plane_z=None,
                   time=min((b.time for b in bodies), default=min(
                       s.time_origin + float(s.result.final.time) for s in srcs)),
                   gravity=_gravity(obj), bodies=bodies, missing=[], segments=nseg,
                   note=None if bodies else note_of(obj), stalks=len(srcs))


# ------------------------------------------------------------------ free flight
def _hat(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def free_flight_rotation(inertia, omega, tau):
    """Rotation R(tau) of a torque-free rigid body (inertia tensor in the world frame
    at tau = 0, angular velocity omega): dR/dt = [w] R, w = (R I R^T)^+ L, L = I omega
    constant. A body spinning about a principal axis turns at a constant rate."""
    L = inertia @ omega
    wn = float(np.linalg.norm(omega))
    if tau == 0.0 or wn == 0.0:
        return np.eye(3)
    if np.allclose(np.cross(omega, L), 0.0, atol=1e-14 * max(np.abs(L).max(), 1e-300)):
        # principal-axis spin: exact rotation about a fixed axis
        k = omega / wn
        K = _hat(k)
        ang = wn * tau
        return np.eye(3) + math.sin(ang) * K + (1.0 - math.cos(ang)) * K @ K
    from scipy.integrate import solve_ivp

    def rhs(_, y):
        R = y.reshape(3, 3)
        w = np.linalg.pinv(R @ inertia @ R.T, rcond=1e-10) @ L
        return (_hat(w) @ R).ravel()

    sol = solve_ivp(rhs, (0.0, tau), np.eye(3).ravel(), method="DOP853", rtol=1e-11,
                    atol=1e-13)
    u, _, vt = np.linalg.svd(sol.y[:, -1].reshape(3, 3))
    return u @ vt


def propagate(body: Body, tau: float, gravity) -> Body:
    """The body carried by ``tau`` seconds of free flight (centre of mass ballistic,
    rotation by :func:`free_flight_rotation`)."""
    g = np.asarray(gravity, float)
    R = free_flight_rotation(body.inertia, body.angular_velocity, tau)
    com = body.com + body.velocity * tau + 0.5 * g * tau * tau
    inertia = R @ body.inertia @ R.T
    L = body.inertia @ body.angular_velocity
    omega = np.linalg.lstsq(inertia, L, rcond=1e-12)[0]
    centres = com + (body.centres - body.com) @ R.T
    moments, _, q = principal_frame(inertia)
    return dataclasses.replace(body, time=body.time + tau, com=com,
                               velocity=body.velocity + g * tau, angular_velocity=omega,
                               inertia=inertia, principal_moments=moments, quaternion=q,
                               centres=centres)


def _stream_one(src: Source, plane_z: float):
    """(bodies, missing segment indices, segments) of one stalk, plane z in the world."""
    result = src.result
    model, fr = result.model, result.frames
    local_plane = plane_z - float(src.origin[2])
    ranges = segment_ranges(result.final.intact)
    E = model.elements
    g = np.asarray(model.gravity, float)
    bodies, missing = [], []
    for si, (a, b) in enumerate(ranges):
        free = ~fr.intact[:, a] & ((b + 1 == E) | ~fr.intact[:, min(b + 1, E - 1)])
        hit = None
        prev_z = None
        for k in range(fr.time.shape[0]):
            if not free[k]:
                prev_z = None
                continue
            arrs = (fr.c[k], fr.t[k], fr.v[k], fr.w[k])
            _check_finite(arrs, a, b, si, fr.time[k])
            m = model.mass[a:b + 1]
            z = float((m * fr.c[k, a:b + 1, 2]).sum() / m.sum())
            if z >= local_plane:
                hit = (k, z, prev_z)
                break
            prev_z = z
        if hit is None:
            missing.append((src.index, si))
            continue
        k, z1, z0 = hit
        if z0 is None:      # came free already past the plane
            body = make_body(model, fr.c[k], fr.t[k], fr.v[k], fr.w[k], a, b, si,
                             fr.time[k])
            body.crossed = False
        else:
            t0, t1 = float(fr.time[k - 1]), float(fr.time[k])
            tc = t0 + (local_plane - z0) / (z1 - z0) * (t1 - t0)
            body = make_body(model, fr.c[k - 1], fr.t[k - 1], fr.v[k - 1], fr.w[k - 1],
                             a, b, si, t0)
            body = propagate(body, tc - t0, g)
        bodies.append(_placed(body, src))
    return bodies, missing, len(ranges)


def stream(obj, plane_z: float) -> Handoff:
    """Each segment once, when its centre of mass first crosses z = plane_z (world)."""
    if plane_z is None or isinstance(plane_z, bool) or \
            not math.isfinite(float(plane_z)):
        raise ExportError(f"stream mode needs a finite plane_z in m, not {plane_z!r}")
    plane_z = float(plane_z)
    srcs = sources(obj)
    bodies, missing, nseg = [], [], 0
    for src in srcs:
        b, m, n = _stream_one(src, plane_z)
        bodies += b
        missing += m
        nseg += n
    note = None
    if not bodies:
        if nseg == 0:
            note = note_of(obj)
        else:
            last = max(s.time_origin + float(s.result.frames.time[-1]) for s in srcs)
            note = (f"no segment's centre of mass crosses the plane z = {plane_z!r} m "
                    f"within the saved frames (up to t = {last:.6g} s): {nseg} "
                    "segments, none handed on")
    bodies = _numbered(bodies)
    return Handoff(mode="stream", plane_z=plane_z,
                   time=min((bd.time for bd in bodies), default=0.0), gravity=_gravity(obj),
                   bodies=bodies, missing=missing, segments=nseg, note=note,
                   stalks=len(srcs))


# ------------------------------------------------------------------ inflow statistics
#: most segment classes (length bins) of an inflow
INFLOW_MAX_CLASSES = 8
#: lengths closer than this are one class, m
LENGTH_RESOLUTION = 1e-6


@dataclasses.dataclass
class SegmentClass:
    index: int
    length_lo: float              # m, shortest member's length
    length_hi: float              # m, longest member's length
    count: int                    # segments in the class
    mass: float                   # kg, all members
    mass_fraction: float          # share of the hand-off's segment mass
    template: Body                # the member closest to the class's mean length


@dataclasses.dataclass
class Inflow:
    """Statistics of a hand-off for statistical insertion (not the exact bodies)."""
    source: Handoff               # the hand-off the statistics come from
    classes: list                 # [SegmentClass], by length
    mass_flow: float              # kg/s: segment mass / duration of the run (or crop)
    duration: float               # s, the run's (crop's) time span
    velocity_mean: np.ndarray     # (3,) m/s, mass-weighted
    velocity_std: np.ndarray      # (3,) m/s, mass-weighted standard deviation
    omega_mean: np.ndarray        # (3,) rad/s, mass-weighted mean angular velocity
    region_lo: np.ndarray         # (3,) m: box of the bodies' centres of mass, padded
    region_hi: np.ndarray         # (3,) m
    note: str | None = None

    @property
    def empty(self) -> bool:
        return not self.classes

    @property
    def mean_body_mass(self) -> float:
        """Number mean of the templates' masses under the classes' mass fractions, kg
        (what a flow code inserting by mass fraction inserts per body on average)."""
        return 1.0 / sum(c.mass_fraction / c.template.mass for c in self.classes)


def length_classes(lengths, max_classes: int = INFLOW_MAX_CLASSES):
    """Class index of every length: one class per distinct length (to
    LENGTH_RESOLUTION) when there are at most ``max_classes`` of them, else
    ``max_classes`` bins of equal width between the shortest and the longest."""
    L = np.asarray(lengths, float)
    keys = np.round(L / LENGTH_RESOLUTION).astype(np.int64)
    distinct = np.unique(keys)
    if len(distinct) <= max_classes:
        return np.searchsorted(distinct, keys)
    edges = np.linspace(L.min(), L.max(), max_classes + 1)
    idx = np.clip(np.searchsorted(edges, L, side="right") - 1, 0, max_classes - 1)
    used = np.unique(idx)
    return np.searchsorted(used, idx)


def inflow(obj, plane_z: float | None = None,
           max_classes: int = INFLOW_MAX_CLASSES) -> Inflow:
    """The inflow statistics of the stream hand-off at ``plane_z`` (or, with None,
    of the at-end hand-off)."""
    h = at_end(obj) if plane_z is None else stream(obj, plane_z)
    duration = duration_of(obj)
    if h.empty:
        z = np.zeros(3)
        return Inflow(source=h, classes=[], mass_flow=0.0, duration=duration,
                      velocity_mean=z, velocity_std=z.copy(), omega_mean=z.copy(),
                      region_lo=z.copy(), region_hi=z.copy(), note=h.note)
    m = np.array([b.mass for b in h.bodies])
    M = float(m.sum())
    cls = length_classes([b.length for b in h.bodies], max_classes)
    classes = []
    for k in range(int(cls.max()) + 1):
        members = [b for b, c in zip(h.bodies, cls) if c == k]
        lens = np.array([b.length for b in members])
        rep = members[int(np.argmin(np.abs(lens - lens.mean())))]
        mk = float(sum(b.mass for b in members))
        classes.append(SegmentClass(index=k, length_lo=float(lens.min()),
                                    length_hi=float(lens.max()), count=len(members),
                                    mass=mk, mass_fraction=mk / M, template=rep))
    V = np.array([b.velocity for b in h.bodies])
    W = np.array([b.angular_velocity for b in h.bodies])
    vmean = (m[:, None] * V).sum(0) / M
    vstd = np.sqrt((m[:, None] * (V - vmean) ** 2).sum(0) / M)
    wmean = (m[:, None] * W).sum(0) / M
    coms = np.array([b.com for b in h.bodies])
    reach = max(float(np.linalg.norm(b.centres - b.com, axis=1).max() + b.radii.max())
                for b in h.bodies)
    lo, hi = coms.min(0), coms.max(0)
    pad = np.maximum(reach - 0.5 * (hi - lo), 0.0)   # at least a body's size across
    return Inflow(source=h, classes=classes,
                  mass_flow=M / duration if duration > 0 else 0.0, duration=duration,
                  velocity_mean=vmean, velocity_std=vstd, omega_mean=wmean,
                  region_lo=lo - pad, region_hi=hi + pad)


def normalise_mode(mode) -> str:
    """'at_end' / 'at-end', 'stream' or 'inflow' -> the canonical name."""
    name = str(mode).strip().lower().replace("-", "_")
    if name not in MODES:
        raise ExportError(f"mode {mode!r} is not one of 'at-end', 'stream', 'inflow'")
    return name


MODES = ("at_end", "stream", "inflow")


def handoff(obj, mode: str = "at_end", plane_z: float | None = None) -> Handoff:
    """The hand-off state of a result (or crop) in ``mode`` 'at_end' or 'stream'."""
    mode = normalise_mode(mode)
    if mode == "at_end":
        return at_end(obj)
    if mode == "stream":
        return stream(obj, plane_z)
    raise ExportError("inflow mode gives statistics, not bodies: use handoff.inflow")


def nothing_to_hand_on(folder, note: str, what: str) -> None:
    """Write ``folder/NOTHING_TO_HAND_ON.txt``: why there is nothing to hand on."""
    from pathlib import Path
    (Path(folder) / NOTHING_FILE).write_text(
        f"Nothing to hand on to {what}: {note.rstrip('.')}.\n"
        "This folder holds the manifest of the (empty) hand-off only; a run with no "
        "chopped segment is a valid run.\n")


NOTHING_FILE = "NOTHING_TO_HAND_ON.txt"
