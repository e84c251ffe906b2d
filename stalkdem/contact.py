"""The contact law: a blade's cutting edge against the stalk's elements.

For each blade, its contact point M is the point of its cutting edge that has
penetrated deepest past a stalk element's line, among the points that satisfy the
source's three conditions for that element (P1 its lower, P2 its upper node: the
joint positions, mid-gap of the two element ends while the joint holds, else the
element's own end, so that consecutive spans meet and a point at a node is never
between two elements):
  1. |x_M - x_s| <= epsilon,
  2. y_P1 <= y_M <= y_P2 (the end points of the element's span; a point exactly at a
     node belongs to the lower element),
  3. M has passed the element's line in +z (the knife's direction of motion):
     dz = z_M - z_s > 0, with z_s (and x_s) from Eq. 1, z_s = z_P1 + s (z_P2 - z_P1),
     s = (y_M - y_P1) / (y_P2 - y_P1); and dz <= max_penetration. A blade that was not
     in contact at the previous evaluation starts a contact only within the onset
     depth (about what its edge travels in two steps), so that a point that reappears
     on the far side of an element never starts a contact at depth
     (:func:`onset_depth`, from the step).
Penetration along the straight edge is linear, so the deepest point over an element's
span is at one end of the part of the edge inside that span. With hub radius equal to tip
radius the edge is one point and this is exactly the source's one-knife-point model.

Force on the stalk (Eq. 2, 3): F_z = c dz + k dv_z with c and k the partners' springs and
dampers in series, dv_z = v_knife,z(M) - v_sz, v_sz = (1 - s) v_P1z + s v_P2z; plus a
force along the element axis of y_fraction |F_z|, in the direction the knife slides
relative to the stalk (smoothed sign). It goes to P1 and P2 by the lever rule
F_P1 = (1 - s) F, F_P2 = s F; its reaction on the knife at M gives the drive torque
((M - shaft) x F) . omega_hat.
"""
import math

from numba import njit

from .defaults import CONTACT_NEAR_STEPS, CONTACT_ONSET_STEPS
from .geometry import element_end, point_velocity, stalk_box
from .layout import (C_DAMPER, C_MAXPEN, C_RESOLVE, C_SPRING, C_VSLIDE, C_XTOL, C_YFRAC,
                     CT_DEPTH, CT_ELEMENT, CT_FDAMPER, CT_FSPRING, CT_FT, CT_FZ, CT_MX,
                     CT_MY, CT_MZ, CT_PDAMP, CT_PDRIVE, CT_PKNIFE, CT_PSLIDE, CT_PSTALK,
                     CT_S, CT_TORQUE, R_ADVANCE, R_BLADES, R_OMEGA, R_RADIUS)
from .rotor import blade_edge, knife_velocity, shaft_position
from .vec import cross


@njit(cache=True, error_model="numpy")
def lever_rule(s, f0, f1, f2):
    """Split a force F acting at fraction s along P1->P2 onto P1 and P2 so that the sum
    of forces and of moments about any point is unchanged: F_P1 = (1-s) F, F_P2 = s F."""
    a = 1.0 - s
    return a * f0, a * f1, a * f2, s * f0, s * f1, s * f2


@njit(cache=True, error_model="numpy")
def penetration_at(px, py, pz, q1x, q1y, q1z, q2x, q2y, q2z, xtol):
    """The source's conditions for knife point P against the element Q1 (lower) - Q2
    (upper). Returns (in_contact_geometry, s, dz): s from Eq. 1 along y, dz = z_P - z_s.
    in_contact requires conditions 1 and 2; condition 3 is dz > 0 (checked by the
    caller with its depth bound)."""
    dy = q2y - q1y
    if dy == 0.0:
        return False, 0.0, 0.0
    s = (py - q1y) / dy
    if s < 0.0 or s > 1.0:
        return False, s, 0.0
    xs = q1x + s * (q2x - q1x)
    if abs(px - xs) > xtol:
        return False, s, 0.0
    zs = q1z + s * (q2z - q1z)
    return True, s, pz - zs


@njit(cache=True, error_model="numpy")
def node_span(c, t, length, intact, e):
    """Lower and upper node of element e: mid-gap of the joint below/above while it
    holds (the clamp's own point for joint 0), else the element's own end."""
    p1x, p1y, p1z = element_end(length, c, t, e, -1.0)
    p2x, p2y, p2z = element_end(length, c, t, e, 1.0)
    if e > 0 and intact[e]:
        la = 0.5 * length[e - 1]
        p1x = 0.5 * (p1x + c[e - 1, 0] + la * t[e - 1, 0])
        p1y = 0.5 * (p1y + c[e - 1, 1] + la * t[e - 1, 1])
        p1z = 0.5 * (p1z + c[e - 1, 2] + la * t[e - 1, 2])
    if e + 1 < c.shape[0] and intact[e + 1]:
        lb = 0.5 * length[e + 1]
        p2x = 0.5 * (p2x + c[e + 1, 0] - lb * t[e + 1, 0])
        p2y = 0.5 * (p2y + c[e + 1, 1] - lb * t[e + 1, 1])
        p2z = 0.5 * (p2z + c[e + 1, 2] - lb * t[e + 1, 2])
    return p1x, p1y, p1z, p2x, p2y, p2z


@njit(cache=True, error_model="numpy")
def piece_of(intact, e):
    """First and last element of the piece (run of elements held by intact joints)
    that holds element e."""
    lo, hi = e, e
    while lo > 0 and intact[lo]:
        lo -= 1
    while hi + 1 < intact.shape[0] and intact[hi + 1]:
        hi += 1
    return lo, hi


@njit(cache=True, error_model="numpy")
def onset_depth(m, dt):
    """The depth within which a new contact may start in a run with step dt: the
    travel of the fastest blade point in CONTACT_ONSET_STEPS steps (at most the
    max_penetration)."""
    r = m.rotor
    speed = abs(r[R_OMEGA]) * r[R_RADIUS] + abs(r[R_ADVANCE])
    return min(m.contact[C_MAXPEN], CONTACT_ONSET_STEPS * speed * dt)


@njit(cache=True, error_model="numpy")
def contact_step(m, dt, stalk_speed):
    """The step a run takes while a blade is near the stalk, and the distance within
    which a blade counts as near (:mod:`stalkdem.proximity`), for the stalk's fastest
    point moving at ``stalk_speed``: the relative speed of the blade's fastest point
    and the stalk's is at most v = |omega| R + |advance| + stalk_speed; near the stalk a
    step moves by at most contact[C_RESOLVE] times the stalk's thinnest radius at v
    (never more than dt), and a blade is near within CONTACT_NEAR_STEPS steps of dt at
    v. (dt, 0) when the model resolves no contact (C_RESOLVE = 0, no rotor)."""
    r = m.rotor
    speed = abs(r[R_OMEGA]) * r[R_RADIUS] + abs(r[R_ADVANCE])
    res = m.contact[C_RESOLVE]
    if res <= 0.0 or speed == 0.0 or r[R_BLADES] == 0.0:
        return dt, 0.0
    v = speed + stalk_speed
    thinnest = math.inf     # (a loop: numpy's min costs a second of compiling)
    for e in range(m.radius.shape[0]):
        thinnest = min(thinnest, m.radius[e])
    return min(dt, res * thinnest / v), CONTACT_NEAR_STEPS * v * dt


@njit(cache=True, error_model="numpy")
def blade_contact_point(hx, hy, hz, tx, ty, tz, c, t, length, intact, xtol, maxpen):
    """Deepest admissible contact of the edge H-T with any element: (element, s, dz,
    Mx, My, Mz); element = -1 when there is none."""
    best_e, best_s, best_dz = -1, 0.0, 0.0
    bx = by = bz = 0.0
    ey = ty - hy
    for e in range(c.shape[0]):
        p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
        lo, hi = min(p1y, p2y), max(p1y, p2y)
        if ey == 0.0:
            if hy < lo or hy > hi:
                continue
            u0, u1 = 0.0, 1.0
        else:
            ua, ub = (lo - hy) / ey, (hi - hy) / ey
            u0, u1 = max(0.0, min(ua, ub)), min(1.0, max(ua, ub))
            if u0 > u1:
                continue
        for k in range(2):
            u = u0 if k == 0 else u1
            mx, my, mz = hx + u * (tx - hx), hy + u * ey, hz + u * (tz - hz)
            ok, s, dz = penetration_at(mx, my, mz, p1x, p1y, p1z, p2x, p2y, p2z, xtol)
            if ok and dz > best_dz and dz <= maxpen:
                best_e, best_s, best_dz = e, s, dz
                bx, by, bz = mx, my, mz
            if u1 == u0:
                break
    return best_e, best_s, best_dz, bx, by, bz


@njit(cache=True, error_model="numpy")
def contact_forces(rotor, contact, time, c, t, v, w, length, intact, G, table, onset):
    """Find each blade's contact, fill its row of ``table`` (layout.CT_*) and add the
    force and torque on the element to G[1]. A blade not in contact at the previous
    evaluation starts one only within the depth ``onset``. Returns the elastic energy in
    the contact springs (J)."""
    energy = 0.0
    nb = int(rotor[R_BLADES])
    if nb == 0:
        return energy
    cs, kd = contact[C_SPRING], contact[C_DAMPER]
    om = rotor[R_OMEGA]
    # bounding box of the stalk: a blade whose edge is outside it (widened by the
    # contact tolerances) cannot touch any element, and its element loop is skipped
    xlo, xhi, ylo, yhi, zlo, zhi = stalk_box(length, c, t)
    xtol, maxpen = contact[C_XTOL], contact[C_MAXPEN]
    for b in range(nb):
        row = table[b]
        was_in_contact = row[CT_DEPTH] > 0.0
        for k in range(row.shape[0]):
            row[k] = 0.0
        row[CT_ELEMENT] = -1.0
        hx, hy, hz, tx, ty, tz = blade_edge(rotor, b, time)
        if max(hy, ty) < ylo or min(hy, ty) > yhi or max(hz, tz) <= zlo \
                or min(hz, tz) > zhi + maxpen or max(hx, tx) < xlo - xtol \
                or min(hx, tx) > xhi + xtol:
            continue
        e, sc, dz, mx, my, mz = blade_contact_point(hx, hy, hz, tx, ty, tz, c, t,
                                                    length, intact, xtol,
                                                    maxpen if was_in_contact
                                                    else min(maxpen, onset))
        if e < 0:
            continue
        lh = 0.5 * length[e]
        # stalk-side contact point on the element axis and its velocity (Eq. 3)
        ax, ay, az = (sc - 0.5) * 2.0 * lh * t[e, 0], (sc - 0.5) * 2.0 * lh * t[e, 1], \
            (sc - 0.5) * 2.0 * lh * t[e, 2]
        vsx, vsy, vsz = point_velocity(v, w, e, ax, ay, az)
        vkx, vky, vkz, vrx, vry, vrz = knife_velocity(rotor, time, mx, my, mz)
        dvz = vkz - vsz
        fspring, fdamper = cs * dz, kd * dvz
        fz = fspring + fdamper
        # along-axis force, in the direction the knife slides relative to the stalk
        vt = (vkx - vsx) * t[e, 0] + (vky - vsy) * t[e, 1] + (vkz - vsz) * t[e, 2]
        vscale = contact[C_VSLIDE]
        ft = contact[C_YFRAC] * abs(fz) * vt / math.sqrt(vt * vt + vscale * vscale)
        f0, f1, f2 = ft * t[e, 0], ft * t[e, 1], fz + ft * t[e, 2]
        # lever rule onto P1, P2 -> force and torque on the rigid element
        a0, a1, a2, b0, b1, b2 = lever_rule(sc, f0, f1, f2)
        r10, r11, r12 = cross(-lh * t[e, 0], -lh * t[e, 1], -lh * t[e, 2], a0, a1, a2)
        r20, r21, r22 = cross(lh * t[e, 0], lh * t[e, 1], lh * t[e, 2], b0, b1, b2)
        G[1, e, 0] += f0
        G[1, e, 1] += f1
        G[1, e, 2] += f2
        G[1, e, 3] += r10 + r20
        G[1, e, 4] += r11 + r21
        G[1, e, 5] += r12 + r22
        # reaction on the knife: torque the drive must supply about the shaft axis
        sx, sy, sz = shaft_position(rotor, time)
        q0, q1, q2 = cross(mx - sx, my - sy, mz - sz, f0, f1, f2)
        sign = 1.0 if om >= 0.0 else -1.0
        torque = q0 * sign
        row[CT_ELEMENT] = e
        row[CT_S] = sc
        row[CT_DEPTH] = dz
        row[CT_FZ] = fz
        row[CT_FSPRING] = fspring
        row[CT_FDAMPER] = fdamper
        row[CT_FT] = ft
        row[CT_TORQUE] = torque
        row[CT_MX], row[CT_MY], row[CT_MZ] = mx, my, mz
        row[CT_PKNIFE] = f0 * vkx + f1 * vky + f2 * vkz
        row[CT_PDRIVE] = f0 * vrx + f1 * vry + f2 * vrz
        row[CT_PSTALK] = f0 * vsx + f1 * vsy + f2 * vsz
        row[CT_PDAMP] = fdamper * dvz
        row[CT_PSLIDE] = ft * vt
        energy += 0.5 * cs * dz * dz
    return energy
