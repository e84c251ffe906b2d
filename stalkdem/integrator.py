"""The integrator: one explicit, symplectic step (velocity Verlet) over plain arrays.

Each rigid element has a centre c, a unit axis t, a velocity v and an angular velocity
w perpendicular to t (a thin rod: no spin about its own axis). One step is
  dampers for dt/2 (implicit, :mod:`stalkdem.damping`),
  kick (dt/2), drift (c += v dt; t rotated by w dt, exactly), forces at the new
  positions (joint springs, gravity, point loads, blade contact), cut rule, kick (dt/2),
  dampers for dt/2.
For the conservative part this is the symplectic Stoermer-Verlet scheme on each
element's configuration space (the rotation drift is the exact flow of the free rigid
rod); the Strang splitting with the damper sub-steps keeps it second order. The blade
contact's damper is explicit and uses the half-step velocities.

The kernel is compiled with numba's numpy error model: a division by zero gives inf or
NaN (which the run loop reports as an instability, with when and where) instead of
raising inside the compiled loop, and divisions need no Python-style checks.

Work of the non-conservative forces over a step is dt/2 (F_n + F_n+1) . V_n+1/2 for
each class of force, and the dampers' dissipation is the kinetic energy their sub-steps
remove, so that the energy balance closes to the scheme's order.
"""
import math

import numpy as np
from numba import njit

from .bonds import joint_forces
from .contact import contact_forces
from .cut import apply_cuts
from .constraints import position_stage, project_velocities
from .damping import damping_substep
from .layout import (A_D_CDAMP, A_D_CSLIDE, A_D_DAMPERS, A_KINETIC, A_STEPS, A_TIME,
                     A_U_BONDS, A_U_CONTACT, A_U_GRAVITY, A_W_DRIVE, A_W_KNIFE,
                     A_W_LOADS, A_W_STALK, CT_FZ, CT_PDAMP, CT_PDRIVE, CT_PKNIFE,
                     CT_PSLIDE)
from .vec import cross, remove_spin, rotated

#: force classes in G[k]: 0 springs and gravity (conservative), 1 blade contact,
#: 2 point loads
K_SPRING, K_CONTACT, K_LOAD = 0, 1, 2
N_CLASSES = 3


@njit(cache=True, error_model="numpy")
def spring_forces(c, t, mass, length, intact, k_n, k_s, k_b, base_point, base_tangent,
                  gravity, G, U_joint, acc):
    """The conservative class G[K_SPRING] (joint springs and gravity, G[0] must be zero
    on entry) and its energies."""
    acc[A_U_BONDS] = joint_forces(c, t, length, intact, k_n, k_s, k_b, base_point,
                                  base_tangent, G, U_joint)
    ug = 0.0
    for e in range(c.shape[0]):
        for d in range(3):
            G[K_SPRING, e, d] += mass[e] * gravity[d]
            ug -= mass[e] * gravity[d] * c[e, d]
    acc[A_U_GRAVITY] = ug


@njit(cache=True, error_model="numpy")
def compute_forces(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b,
                   base_point, base_tangent, gravity, global_damping, load_elem,
                   load_force, rotor, contact, G, U_joint, table, acc):
    """All forces and torques at the current positions into G; energies into acc."""
    G[:] = 0.0
    spring_forces(c, t, mass, length, intact, k_n, k_s, k_b, base_point, base_tangent,
                  gravity, G, U_joint, acc)
    for i in range(load_elem.shape[0]):
        e = load_elem[i]
        lh = 0.5 * length[e]
        f0, f1, f2 = load_force[i, 0], load_force[i, 1], load_force[i, 2]
        r0, r1, r2 = cross(lh * t[e, 0], lh * t[e, 1], lh * t[e, 2], f0, f1, f2)
        G[K_LOAD, e, 0] += f0
        G[K_LOAD, e, 1] += f1
        G[K_LOAD, e, 2] += f2
        G[K_LOAD, e, 3] += r0
        G[K_LOAD, e, 4] += r1
        G[K_LOAD, e, 5] += r2
    acc[A_U_CONTACT] = contact_forces(rotor, contact, acc[A_TIME], c, t, v, w, length,
                                      intact, G, table)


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
    """Drift of element e: c += v dt, t rotated by w dt, w kept perpendicular to t."""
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


@njit(cache=True, error_model="numpy", inline="always")
def _forces_and_cuts(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b,
                     base_point, base_tangent, gravity, global_damping, load_elem,
                     load_force, rotor, contact, G, U_joint, table, acc, cuts, peak, dt):
    """The middle of a step, after the drift: time advanced by dt, the forces at the new
    positions, the cut rule, the blades' peak forces. Returns (joints broken now?, the
    blades' powers with the old forces, with the new)."""
    old = _table_powers(table)
    acc[A_TIME] += dt
    compute_forces(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b,
                   base_point, base_tangent, gravity, global_damping, load_elem,
                   load_force, rotor, contact, G, U_joint, table, acc)
    cut_now = apply_cuts(contact, table, intact, U_joint, acc, cuts) > 0
    new = _table_powers(table)
    for b in range(table.shape[0]):
        peak[b] = max(peak[b], abs(table[b, CT_FZ]))
    return cut_now, old, new


@njit(cache=True, error_model="numpy", inline="always")
def _book_works(acc, h, p_stalk, p_load, old, new):
    """Add the step's works (trapezoidal in the forces, with the half-step velocities)
    to the accumulators."""
    acc[A_W_LOADS] += h * p_load
    acc[A_W_STALK] += h * p_stalk
    acc[A_W_KNIFE] += h * (old[0] + new[0])
    acc[A_W_DRIVE] += h * (old[1] + new[1])
    acc[A_D_CDAMP] += h * (old[2] + new[2])
    acc[A_D_CSLIDE] += h * (old[3] + new[3])


@njit(cache=True, error_model="numpy", inline="always")
def _drop_broken_joints(c, t, mass, length, intact, k_n, k_s, k_b, base_point,
                        base_tangent, gravity, G, U_joint, acc, cut_now):
    """A joint broken at this step's end pushed over this whole step (it held at
    t_n+1); from the next step on it pushes no more."""
    if cut_now:
        G[K_SPRING] = 0.0
        spring_forces(c, t, mass, length, intact, k_n, k_s, k_b, base_point,
                      base_tangent, gravity, G, U_joint, acc)


@njit(cache=True, error_model="numpy")
def step(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b, base_point,
         base_tangent, gravity, global_damping, load_elem, load_force, rotor, contact,
         G, U_joint, table, acc, cuts, peak, scratch, damped, dt):
    """Advance the state (c, t, v, w, intact, G, table, acc, cuts, peak) by one step dt.
    G, table and acc must hold the forces of the current state on entry; ``scratch``
    is a work array of shape (E, 2); ``damped`` False skips the damping sub-steps (a
    model with no damper at all)."""
    h = 0.5 * dt
    n = c.shape[0]
    if damped and damping_substep(w, v, t, inertia, mass, c_b, intact, global_damping,
                                  h, scratch):
        ke = kinetic_energy(mass, inertia, v, w)
        acc[A_D_DAMPERS] += acc[A_KINETIC] - ke
    # kick, powers of the old forces with the half-step velocities, drift
    p_stalk = p_load = 0.0
    for e in range(n):
        pc, pl = _kick_element(G, mass, inertia, t, v, w, h, e)
        p_stalk += pc
        p_load += pl
        _drift_element(c, t, v, w, dt, e)
    cut_now, old, new = _forces_and_cuts(
        c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b, base_point,
        base_tangent, gravity, global_damping, load_elem, load_force, rotor, contact, G,
        U_joint, table, acc, cuts, peak, dt)
    # kick with the new forces; their powers with the same half-step velocities
    ke = 0.0
    for e in range(n):
        pc, pl = _powers(G, v, w, e)
        p_stalk += pc
        p_load += pl
        _kick_element(G, mass, inertia, t, v, w, h, e)
        ke += 0.5 * mass[e] * (v[e, 0] ** 2 + v[e, 1] ** 2 + v[e, 2] ** 2) \
            + 0.5 * inertia[e] * (w[e, 0] ** 2 + w[e, 1] ** 2 + w[e, 2] ** 2)
    _book_works(acc, h, p_stalk, p_load, old, new)
    _drop_broken_joints(c, t, mass, length, intact, k_n, k_s, k_b, base_point,
                        base_tangent, gravity, G, U_joint, acc, cut_now)
    if damped and damping_substep(w, v, t, inertia, mass, c_b, intact, global_damping,
                                  h, scratch):
        ke3 = kinetic_energy(mass, inertia, v, w)
        acc[A_D_DAMPERS] += ke - ke3
        ke = ke3
    acc[A_KINETIC] = ke
    acc[A_STEPS] += 1.0


@njit(cache=True, error_model="numpy")
def step_rigid(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b,
               base_point, base_tangent, gravity, global_damping, load_elem, load_force,
               rotor, contact, G, U_joint, table, acc, cuts, peak, scratch, cs, damped,
               dt):
    """One RATTLE step with the intact joints as exact constraints
    (:mod:`stalkdem.constraints`); otherwise as :func:`step`. ``cs`` holds the
    constraint work arrays (Dinv, Lm, tmp, Off, lam, r, x, c1, t1) and, on entry, the
    factorisation of K at the current axes. Returns False if the constraints could not
    be met."""
    Dinv, Lm, tmp, Off, lam, r, x, c1, t1 = cs
    h = 0.5 * dt
    n = c.shape[0]
    # dampers on the constrained chain: the damping sub-step and its projection back
    # onto the constraints together are the dampers' effect (booked as dissipated)
    if damped and damping_substep(w, v, t, inertia, mass, c_b, intact, global_damping,
                                  h, scratch):
        project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp, Off, r, x,
                           False)
        acc[A_D_DAMPERS] += acc[A_KINETIC] - kinetic_energy(mass, inertia, v, w)
    for e in range(n):
        _kick_element(G, mass, inertia, t, v, w, h, e)
    if position_stage(c, t, v, w, mass, inertia, length, intact, base_point, dt, Dinv,
                      Lm, tmp, Off, lam, r, x, c1, t1) < 0:
        return False
    p_stalk = p_load = 0.0
    for e in range(n):
        pc, pl = _powers(G, v, w, e)
        p_stalk += pc
        p_load += pl
        # the drift: the position stage's last drifted copy (c1, t1) is exactly it
        for d in range(3):
            c[e, d] = c1[e, d]
            t[e, d] = t1[e, d]
        remove_spin(t, w, e)
    cut_now, old, new = _forces_and_cuts(
        c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b, base_point,
        base_tangent, gravity, global_damping, load_elem, load_force, rotor, contact, G,
        U_joint, table, acc, cuts, peak, dt)
    for e in range(n):
        pc, pl = _powers(G, v, w, e)
        p_stalk += pc
        p_load += pl
        _kick_element(G, mass, inertia, t, v, w, h, e)
    _book_works(acc, h, p_stalk, p_load, old, new)
    _drop_broken_joints(c, t, mass, length, intact, k_n, k_s, k_b, base_point,
                        base_tangent, gravity, G, U_joint, acc, cut_now)
    # RATTLE's velocity stage, with K refactored at the new axes (kept for the next
    # step's position stage)
    project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp, Off, r, x,
                       True)
    ke = kinetic_energy(mass, inertia, v, w)
    if damped and damping_substep(w, v, t, inertia, mass, c_b, intact, global_damping,
                                  h, scratch):
        project_velocities(v, w, t, mass, inertia, length, intact, Dinv, Lm, tmp, Off, r, x,
                           False)
        ke3 = kinetic_energy(mass, inertia, v, w)
        acc[A_D_DAMPERS] += ke - ke3
        ke = ke3
    acc[A_KINETIC] = ke
    acc[A_STEPS] += 1.0
    return True


@njit(cache=True, error_model="numpy")
def advance(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b, base_point,
            base_tangent, gravity, global_damping, load_elem, load_force, rotor,
            contact, G, U_joint, table, acc, cuts, peak, rigid, dt, nsteps, rec_every,
            frame_every, rec_time, rec_contact, rec_acc, rec_tip, fr_time, fr_c, fr_t,
            fr_v, fr_w, fr_intact, counters):
    """Take nsteps steps, recording the time series every ``rec_every`` steps and the
    full state every ``frame_every`` steps (counted from the start of the run) into the
    preallocated buffers; ``counters`` = [steps since the start, records written,
    frames written]. With ``rigid`` the intact joints are exact constraints
    (:func:`step_rigid`). Stops early (returning the steps taken) at a non-finite state
    or, for rigid joints, constraints that cannot be met (returning -(steps taken) - 1).
    """
    n = c.shape[0]
    last = n - 1
    scratch = np.empty((n, 2))
    cs = (np.empty((n, 3, 3)), np.empty((n, 3, 3)), np.empty((2, 3, 3)),
          np.empty((n, 3, 3)), np.zeros((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
          np.empty((n, 3)), np.empty((n, 3)))
    # no damper at all (global or bending): the damping sub-steps are skipped
    damped = global_damping > 0.0 or (c_b.shape[0] > 0 and c_b.max() > 0.0)
    if rigid:
        project_velocities(v, w, t, mass, inertia, length, intact, cs[0], cs[1], cs[2],
                           cs[3], cs[5], cs[6], True)
        acc[A_KINETIC] = kinetic_energy(mass, inertia, v, w)
    for i in range(nsteps):
        if rigid:
            if not step_rigid(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b,
                              c_b, base_point, base_tangent, gravity, global_damping,
                              load_elem, load_force, rotor, contact, G, U_joint, table,
                              acc, cuts, peak, scratch, cs, damped, dt):
                return -(i + 1)
        else:
            step(c, t, v, w, mass, inertia, length, intact, k_n, k_s, k_b, c_b,
                 base_point, base_tangent, gravity, global_damping, load_elem,
                 load_force, rotor, contact, G, U_joint, table, acc, cuts, peak,
                 scratch, damped, dt)
        if not math.isfinite(acc[A_KINETIC]):
            return i + 1
        counters[0] += 1
        if counters[0] % rec_every == 0 and counters[1] < rec_time.shape[0]:
            k = counters[1]
            rec_time[k] = acc[A_TIME]
            rec_contact[k] = table
            rec_acc[k] = acc
            lh = 0.5 * length[last]
            for d in range(3):
                rec_tip[k, d] = c[last, d] + lh * t[last, d]
            counters[1] += 1
        if counters[0] % frame_every == 0 and counters[2] < fr_time.shape[0]:
            k = counters[2]
            fr_time[k] = acc[A_TIME]
            fr_c[k] = c
            fr_t[k] = t
            fr_v[k] = v
            fr_w[k] = w
            fr_intact[k] = intact
            counters[2] += 1
    return nsteps
