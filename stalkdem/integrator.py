"""The integrator: one explicit, symplectic step (velocity Verlet) of a model's state.

Each rigid element has a centre c, a unit axis t, a velocity v and an angular velocity
w perpendicular to t (a thin rod: no spin about its own axis). One step is
  dampers for dt/2 (implicit, :mod:`stalkdem.damping`),
  kick (dt/2), drift, forces at the new positions (joint springs, gravity, point loads,
  blade contact), cut rule, kick (dt/2),
  dampers for dt/2.
The drift is the joint model's: with spring joints c += v dt and t rotated by w dt,
exactly (the free rigid rod's flow, so the step is the symplectic Stoermer-Verlet
scheme); with rigid joints RATTLE's position stage (:mod:`stalkdem.constraints`) adds the
constraint impulses to the half-step velocities first, and its velocity stage ends the
step. The Strang splitting with the damper sub-steps keeps it second order. The blade
contact's damper is explicit and uses the half-step velocities.

The kernel takes the two structs as they are, ``(model, state, dt)``
(:class:`stalkdem.model.Model`, :class:`stalkdem.model.State`); it writes only into the
state. :func:`_advance` is the one step loop; the joint model chooses its drift when
it is compiled (a marker argument), so that a run compiles only what its model uses.

The kernel is compiled with numba's numpy error model: a division by zero gives inf or
NaN (which the run loop reports as an instability, with when and where) instead of
raising inside the compiled loop, and divisions need no Python-style checks.

Work of the non-conservative forces over a step is dt/2 (F_n + F_n+1) . V_n+1/2 for
each class of force, and the dampers' dissipation is the kinetic energy their sub-steps
remove, so that the energy balance closes to the scheme's order.
"""
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .bonds import joint_forces
from .constraints import position_stage, project_velocities
from .contact import contact_forces, contact_step, onset_depth
from .passive_contact import lever_step, passive_contact_forces
from .proximity import blades_near, stalk_speed
from .cut import apply_cuts
from .damping import damping_substep
from .geometry import add_force_at
from .layout import (C_LAW, A_D_CDAMP, A_D_CSLIDE, A_D_DAMPERS, A_KINETIC, A_STEPS, A_TIME,
                     A_U_BONDS, A_U_CONTACT, A_U_GRAVITY, A_W_DRIVE, A_W_KNIFE,
                     A_W_LOADS, A_W_PENDING, A_W_STALK, CT_FZ, CT_PDAMP, CT_PDRIVE, CT_PKNIFE,
                     CT_PSLIDE)
from .recording import append_record
from .vec import remove_spin, rotated

#: force classes in G[k]: 0 springs and gravity (conservative), 1 blade contact,
#: 2 point loads
K_SPRING, K_CONTACT, K_LOAD = 0, 1, 2
N_CLASSES = 3


class Work(NamedTuple):
    """Scratch arrays of one call of the kernel (their contents do not outlive a step)."""
    damp: np.ndarray   # (E, 2) the dampers' tridiagonal solve
    tmp: np.ndarray    # (2, 3, 3) the constraint factorisation's blocks
    r: np.ndarray      # (E, 3) constraint right-hand sides
    x: np.ndarray      # (E, 3) constraint impulses of one solve
    c1: np.ndarray     # (E, 3) RATTLE's drifted centres
    t1: np.ndarray     # (E, 3) RATTLE's drifted axes


@njit(cache=True, error_model="numpy")
def make_work(n):
    return Work(np.empty((n, 2)), np.empty((2, 3, 3)), np.empty((n, 3)),
                np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)))


# Inside the kernel the structs' arrays are taken once per call, before the step loop,
# and the functions of each concept (bonds, contact, cut, dampers, constraints) take the
# arrays they need: a struct's field taken inside the loop costs a reference count (an
# atomic increment and decrement) every step, and a compiled call that takes a whole
# struct one per array.
@njit(cache=True, error_model="numpy")
def _zero_forces(G):
    """Zero every force class of G."""
    for c in range(G.shape[0]):
        for e in range(G.shape[1]):
            for d in range(6):
                G[c, e, d] = 0.0


@njit(cache=True, error_model="numpy")
def _zero_springs(G):
    """Zero the conservative class G[K_SPRING]."""
    for e in range(G.shape[1]):
        for d in range(6):
            G[K_SPRING, e, d] = 0.0


@njit(cache=True, error_model="numpy")
def spring_forces(c, t, length, intact, k_n, k_s, k_b, base_point, base_tangent, mass,
                  gravity, G, U_joint, acc):
    """The conservative class G[K_SPRING] (joint springs and gravity; it must be zero on
    entry); the joints' elastic energy and the gravitational energy into acc."""
    acc[A_U_BONDS] = joint_forces(c, t, length, intact, k_n, k_s, k_b, base_point,
                                  base_tangent, G, U_joint)
    ug = 0.0
    for e in range(c.shape[0]):
        for d in range(3):
            G[K_SPRING, e, d] += mass[e] * gravity[d]
            ug -= mass[e] * gravity[d] * c[e, d]
    acc[A_U_GRAVITY] = ug


@njit(cache=True, error_model="numpy")
def load_forces(load_elem, load_force, length, t, G):
    """The point loads (class G[K_LOAD]): each acts on its element's top end."""
    for i in range(load_elem.shape[0]):
        e = load_elem[i]
        lh = 0.5 * length[e]
        add_force_at(G, K_LOAD, e, lh * t[e, 0], lh * t[e, 1], lh * t[e, 2],
                     load_force[i, 0], load_force[i, 1], load_force[i, 2])


#: markers of the joint model and of the contact law for the compiled functions: their
#: number of dimensions is known when a function is compiled, so each model compiles
#: only its own drift and contact law
SPRING_JOINTS = np.zeros(0, dtype=np.int8)
RIGID_JOINTS = np.zeros((0, 0), dtype=np.int8)
SEED_LAW = np.zeros(0, dtype=np.int8)
PASSIVE_LAW = np.zeros((0, 0), dtype=np.int8)


def markers(m):
    """(joints, law) markers of model m."""
    return (RIGID_JOINTS if m.rigid_joints else SPRING_JOINTS,
            PASSIVE_LAW if m.contact[C_LAW] == 1.0 else SEED_LAW)


@njit(cache=True, error_model="numpy")
def _compute_forces(m, s, onset, law):
    _zero_forces(s.G)
    spring_forces(s.c, s.t, m.length, s.intact, m.k_n, m.k_s, m.k_b, m.base_point,
                  m.base_tangent, m.mass, m.gravity, s.G, s.U_joint, s.acc)
    load_forces(m.load_elem, m.load_force, m.length, s.t, s.G)
    # (the marker's test is written here, not in a helper: numba folds it, and compiles
    # only the law it names, for a function's own arguments)
    if law.ndim == 2:
        s.acc[A_U_CONTACT] = passive_contact_forces(
            m.rotor, m.contact, s.acc[A_TIME], s.c, s.t, s.v, s.w, m.length, s.intact, s.G,
            s.table, onset, 0.0, 0.0)
    else:
        s.acc[A_U_CONTACT] = contact_forces(
            m.rotor, m.contact, s.acc[A_TIME], s.c, s.t, s.v, s.w, m.length, s.intact, s.G,
            s.table, onset)


def compute_forces(m, s, onset):
    """All forces and torques of model m at state s's positions into s.G, the energies
    into s.acc, as a step evaluates them (``onset``: the depth within which a new blade
    contact may start)."""
    _compute_forces(m, s, float(onset), markers(m)[1])


@njit(cache=True, error_model="numpy")
def start_constraints(m, s):
    """Factor K at the state's axes and project its velocities onto the constraints
    (the start of a run with rigid joints)."""
    wk = make_work(s.c.shape[0])
    project_velocities(s.v, s.w, s.t, m.mass, m.inertia, m.length, s.intact, s.Dinv,
                       s.Lm, wk.tmp, s.Off, wk.r, wk.x, True)


# The per-element helpers below take arrays, unpacked from the structs once per step:
# a struct's field taken inside an element loop costs a reference count each time.
@njit(cache=True, error_model="numpy", inline="always")
def _kick_element(G, mass, inertia, t, v, w, h, e):
    """Half kick of element e by h; returns the powers of the contact and load forces
    with the velocities after the kick."""
    fx = G[0, e, 0] + G[1, e, 0] + G[2, e, 0]
    fy = G[0, e, 1] + G[1, e, 1] + G[2, e, 1]
    fz = G[0, e, 2] + G[1, e, 2] + G[2, e, 2]
    qx = G[0, e, 3] + G[1, e, 3] + G[2, e, 3]
    qy = G[0, e, 4] + G[1, e, 4] + G[2, e, 4]
    qz = G[0, e, 5] + G[1, e, 5] + G[2, e, 5]
    # only the torque perpendicular to the axis turns a thin rod
    qt = qx * t[e, 0] + qy * t[e, 1] + qz * t[e, 2]
    qx, qy, qz = qx - qt * t[e, 0], qy - qt * t[e, 1], qz - qt * t[e, 2]
    a = h / mass[e]
    b = h / inertia[e]
    v[e, 0] += a * fx
    v[e, 1] += a * fy
    v[e, 2] += a * fz
    w[e, 0] += b * qx
    w[e, 1] += b * qy
    w[e, 2] += b * qz
    return _powers(G, v, w, e)


@njit(cache=True, error_model="numpy", inline="always")
def _powers(G, v, w, e):
    """Powers of the contact and of the load forces on element e with its velocities."""
    pc = G[K_CONTACT, e, 0] * v[e, 0] + G[K_CONTACT, e, 1] * v[e, 1] \
        + G[K_CONTACT, e, 2] * v[e, 2] + G[K_CONTACT, e, 3] * w[e, 0] \
        + G[K_CONTACT, e, 4] * w[e, 1] + G[K_CONTACT, e, 5] * w[e, 2]
    pl = G[K_LOAD, e, 0] * v[e, 0] + G[K_LOAD, e, 1] * v[e, 1] \
        + G[K_LOAD, e, 2] * v[e, 2] + G[K_LOAD, e, 3] * w[e, 0] \
        + G[K_LOAD, e, 4] * w[e, 1] + G[K_LOAD, e, 5] * w[e, 2]
    return pc, pl


@njit(cache=True, error_model="numpy", inline="always")
def _drift_element(c, t, v, w, dt, e):
    """Free drift of element e: c += v dt, t rotated by w dt, w kept perpendicular to t."""
    c[e, 0] += dt * v[e, 0]
    c[e, 1] += dt * v[e, 1]
    c[e, 2] += dt * v[e, 2]
    t[e, 0], t[e, 1], t[e, 2] = rotated(t[e, 0], t[e, 1], t[e, 2], w[e, 0], w[e, 1],
                                        w[e, 2], dt)
    remove_spin(t, w, e)


@njit(cache=True, error_model="numpy", inline="always")
def _table_powers(table):
    """Knife, drive, contact-damper and sliding powers summed over the blades."""
    p_knife = p_drive = p_cdamp = p_cslide = 0.0
    for b in range(table.shape[0]):
        p_knife += table[b, CT_PKNIFE]
        p_drive += table[b, CT_PDRIVE]
        p_cdamp += table[b, CT_PDAMP]
        p_cslide += table[b, CT_PSLIDE]
    return p_knife, p_drive, p_cdamp, p_cslide


@njit(cache=True, error_model="numpy")
def kinetic_energy(mass, inertia, v, w):
    """Kinetic energy of the elements (J)."""
    k = 0.0
    for e in range(v.shape[0]):
        k += 0.5 * mass[e] * (v[e, 0] ** 2 + v[e, 1] ** 2 + v[e, 2] ** 2) \
            + 0.5 * inertia[e] * (w[e, 0] ** 2 + w[e, 1] ** 2 + w[e, 2] ** 2)
    return k


@njit(cache=True, error_model="numpy")
def _advance(m, s, dt, nsteps, rec, joints, law, until, stop_at):
    """Take up to nsteps steps (see the module doc), no step past the time ``until``
    (the step that reaches it is shortened to end on it) and none once the time has
    reached ``stop_at`` (a frame to save: no step is shortened for it), recording into ``rec``
    (:mod:`stalkdem.recording`) at its interval of the run's step count. A step is dt,
    or the model's contact step while a blade is near the stalk (contact_step). s.G,
    s.table and s.acc must hold the forces of the current state on entry. ``joints``
    and ``law`` (:func:`markers`) choose the drift and the contact law when the loop is
    compiled. Returns (steps taken, status): status 0 done (nsteps taken, ``until``
    reached, or the record buffer full: call again), 1 the state became non-finite,
    2 the rigid joints could not be held."""
    rigid = joints.ndim == 2
    # the structs' arrays, taken once (see above)
    c, t, v, w, intact, G, U_joint = s.c, s.t, s.v, s.w, s.intact, s.G, s.U_joint
    table, acc, cuts, peak, lam = s.table, s.acc, s.cuts, s.peak, s.lam
    Dinv, Lm, Off = s.Dinv, s.Lm, s.Off
    length, mass, inertia, c_b = m.length, m.mass, m.inertia, m.c_b
    k_n, k_s, k_b, base_point, base_tangent = m.k_n, m.k_s, m.k_b, m.base_point, \
        m.base_tangent
    gravity, global_damping, load_elem, load_force = m.gravity, m.global_damping, \
        m.load_elem, m.load_force
    rotor, contact = m.rotor, m.contact
    every, rtime, rtable, racc, rtip, rcount = rec.every, rec.time, rec.table, rec.acc, \
        rec.tip, rec.count
    n = c.shape[0]
    wk = make_work(n)
    damp, tmp, r, x, c1, t1 = wk.damp, wk.tmp, wk.r, wk.x, wk.c1, wk.t1
    resolve = contact_step(m, dt, 0.0)[0] < dt      # the model resolves contacts
    # no damper at all (global or bending): the damping sub-steps are skipped
    damped = global_damping > 0.0
    for j in range(c_b.shape[0]):
        damped = damped or c_b[j] > 0.0
    for i in range(nsteps):
        if every > 0 and rcount[0] >= rtime.shape[0]:
            return i, 0          # the record buffer is full: the caller makes room
        if acc[A_TIME] >= stop_at:
            return i, 0
        step = dt
        if resolve:
            near_dt, near_distance = contact_step(m, dt, stalk_speed(c, t, v, w, length))
            if blades_near(rotor, contact, acc[A_TIME], c, t, length, intact, table,
                           near_distance):
                step = near_dt
        if law.ndim == 2:
            step = min(step, lever_step(table, dt))   # a contact on a long lever
        remaining = until - acc[A_TIME]
        last = remaining <= step * (1.0 + 1e-9)
        if last:
            step = remaining     # the step that reaches ``until`` ends on it
            if step <= 0.0:
                return i, 0
        onset = onset_depth(m, step)
        h = 0.5 * step
        # the dampers for dt/2 (with rigid joints and their projection back onto the
        # constraints: together they are the dampers' effect)
        if damped and damping_substep(w, v, t, intact, inertia, c_b, global_damping, h,
                                      damp):
            if rigid:
                project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp,
                                   Off, r, x, False)
            acc[A_D_DAMPERS] += acc[A_KINETIC] - kinetic_energy(mass, inertia, v, w)
        # kick, drift, and the powers of the old forces with the half-step velocities
        p_stalk = p_load = 0.0
        if rigid:
            for e in range(n):
                _kick_element(G, mass, inertia, t, v, w, h, e)
            if position_stage(c, t, v, w, mass, inertia, length, intact, base_point, step,
                              Dinv, Lm, Off, lam, r, x, c1, t1) < 0:
                return i, 2
            for e in range(n):
                pc, pl = _powers(G, v, w, e)
                p_stalk += pc
                p_load += pl
                # the drift: the position stage's last drifted copy (c1, t1) is it
                for d in range(3):
                    c[e, d] = c1[e, d]
                    t[e, d] = t1[e, d]
                remove_spin(t, w, e)
        else:
            for e in range(n):
                pc, pl = _kick_element(G, mass, inertia, t, v, w, h, e)
                p_stalk += pc
                p_load += pl
                _drift_element(c, t, v, w, step, e)
        # the middle of the step: time advanced, the forces at the new positions, the
        # cut rule, the blades' peak forces
        old = _table_powers(table)
        if last:
            acc[A_TIME] = until   # (exactly: t + (until - t) may round off it)
        else:
            acc[A_TIME] += step
        _zero_forces(G)
        spring_forces(c, t, length, intact, k_n, k_s, k_b, base_point, base_tangent, mass,
                      gravity, G, U_joint, acc)
        load_forces(load_elem, load_force, length, t, G)
        if law.ndim == 2:
            acc[A_U_CONTACT] = passive_contact_forces(rotor, contact, acc[A_TIME], c, t, v,
                                                      w, length, intact, G, table, onset,
                                                      dt, step)
        else:
            acc[A_U_CONTACT] = contact_forces(rotor, contact, acc[A_TIME], c, t, v, w,
                                              length, intact, G, table, onset)
        cut_now = apply_cuts(contact, table, intact, U_joint, acc, cuts) > 0
        new = _table_powers(table)
        for b in range(table.shape[0]):
            peak[b] = max(peak[b], abs(table[b, CT_FZ]))
        # kick with the new forces; their powers with the same half-step velocities,
        # and with the velocities after the kick (the work still pending at the end)
        ke = p_end = 0.0
        for e in range(n):
            pc, pl = _powers(G, v, w, e)
            p_stalk += pc
            p_load += pl
            qc, ql = _kick_element(G, mass, inertia, t, v, w, h, e)
            p_end += (qc - pc) + (ql - pl)
            ke += 0.5 * mass[e] * (v[e, 0] ** 2 + v[e, 1] ** 2 + v[e, 2] ** 2) \
                + 0.5 * inertia[e] * (w[e, 0] ** 2 + w[e, 1] ** 2 + w[e, 2] ** 2)
        # the step's works (trapezoidal in the forces, with the half-step velocities)
        acc[A_W_LOADS] += h * p_load
        acc[A_W_STALK] += h * p_stalk
        acc[A_W_KNIFE] += h * (old[0] + new[0])
        acc[A_W_DRIVE] += h * (old[1] + new[1])
        acc[A_D_CDAMP] += h * (old[2] + new[2])
        acc[A_D_CSLIDE] += h * (old[3] + new[3])
        acc[A_W_PENDING] = 0.5 * h * p_end
        if cut_now:
            # a joint broken at this step's end pushed over this whole step (it held at
            # t_n+1); from the next step on it pushes no more
            _zero_springs(G)
            spring_forces(c, t, length, intact, k_n, k_s, k_b, base_point, base_tangent,
                          mass, gravity, G, U_joint, acc)
        if rigid:
            # RATTLE's velocity stage, with K refactored at the new axes (kept in the
            # state for the next step's position stage)
            project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp, Off,
                               r, x, True)
            ke = kinetic_energy(mass, inertia, v, w)
        if damped and damping_substep(w, v, t, intact, inertia, c_b, global_damping, h,
                                      damp):
            if rigid:
                project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp,
                                   Off, r, x, False)
            ke3 = kinetic_energy(mass, inertia, v, w)
            acc[A_D_DAMPERS] += ke - ke3
            ke = ke3
        acc[A_KINETIC] = ke
        acc[A_STEPS] += 1.0
        if not math.isfinite(ke):
            return i + 1, 1
        if every > 0 and int(acc[A_STEPS]) % every == 0:
            append_record(rtime, rtable, racc, rtip, rcount, length, c, t, table, acc)
        if last:
            return i + 1, 0
    return nsteps, 0


def advance(m, s, dt, nsteps, rec, until=math.inf, stop_at=math.inf):
    """Take up to nsteps steps of the model's own joint model and contact law (compiles
    only those), none past ``until`` and none once the time has reached ``stop_at``:
    (steps taken, status) as :func:`_advance`."""
    return _advance(m, s, float(dt), int(nsteps), rec, *markers(m), float(until),
                    float(stop_at))

