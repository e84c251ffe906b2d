"""The passive contact law (the default): the blade-stalk force derived from a
penetration potential, so that a contact stores, returns and dissipates energy but
never makes it, and pushes from whichever side the blade comes.

In the cutting plane (y-z) a blade's cutting edge H-T and a stalk piece (a run of
elements held by intact joints, as the chain of its nodes P_j) interpenetrate where they
cross. How deep they are is the smaller of the two ways to undo the crossing:
  p_B  how far the edge sticks past the stalk's line: the depth of the edge's deepest
       end X past the line of the element e that X lies beside (s, X's fraction along
       e, in [0, 1]; extrapolated beyond the piece's two end elements), along e's unit
       normal n_e on the contact's side sigma: p_B = sigma n_e . (X - P1_e);
  p_A  how far the piece sticks across the edge's line: the largest distance of a node
       of the piece past the edge's line, along the edge's unit normal m on the side
       varsigma the piece was met from: p_A = max_j varsigma m . (P_j - H);
  f    = min(p_B, p_A) > 0 while they cross (for a one-point knife, hub = tip, the
       edge has no line: p_A is instead the distance of X's foot along the piece to a
       free end of the piece, so that the point can slide off it);
and the contact's potential is U = c f^2 / 2 (c the partners' springs in series, as the
source). For an upright stalk struck tip-first (the source's case) p_B is the source's
dz (Eq. 1, condition 3) and the force below is its Eq. 2 with the lever rule. Both sides
are remembered from the contact's start, so the contact holds at any depth until f is
back to zero: the edge cannot pass through the stalk, nor the stalk through the edge.

Forces: the gradient of U. On p_B, -c f df/dP gives the element's nodes
sigma (1 - s) n_e and sigma s n_e times c f: the lever rule, perpendicular to the
element; on p_A the node P* is pushed along -varsigma m, across the edge (a piece's end
sliding off the edge, a short piece thrown by it). The damper, with k the partners'
dampers in series, acts along the same direction on the rate df/dt (the relative
velocity along the contact's normal: the source's dv_z for an upright element), so its
power is -k (df/dt)^2. The source's sliding force along the element, y_fraction |F_z|
in the direction the knife slides, is kept at the contact point; it dissipates. A force
on a mid-gap node (an intact joint) goes half to each of its two element ends. The
knife's power is the blade's motion's share of dU/dt plus the damper's and the sliding
force's, so that W_knife = W_stalk + U + D_damper + D_sliding to the integrator's order.

The step: the time-step bound (:mod:`stalkdem.timestep`) takes the contact's spring and
damper at an element end (inverse effective mass 4/m). A contact acts on its element's
nodes through the depth's gradient, whose inverse effective mass can be larger
(:func:`lever_ratio`): an edge end beside the extension of a piece's end element, at
fraction s outside [0, 1], through the lever rule's factors 1 - s and s,
(1 + 3 (2s - 1)^2)/m; a one-point knife near a short element's free end through the
rotation its distance gradient has. :func:`lever_step` shortens the step by that ratio,
so that the explicit damper stays stable. The step is
chosen before its forces are known, so a contact that begins on such a lever (or slides
further out along it) gets its first kick at a step up to that ratio too long: for that
kick its damper constant is lowered by the same ratio (k dt / (ratio step)): still a
damper (it only dissipates), never stiffer than the step can integrate.

Where the deeper edge end X is beyond the piece's end element (s outside [0, 1]),
there is no contact farther than ``defaults.CONTACT_END_REACH`` element lengths out,
and within that p_A is taken over that element's two nodes only (the two segments' overlap), so that a
contact ends when the edge slides off the piece's end; where this p_A is below the
piece's, f steps down and the contact spring gives up that energy (the one place the
law loses energy; the knife-side balance counts it).

A blade not in contact starts one where the edge and a piece have just begun to cross
(f within the onset depth, and increasing), each side being the one its overlap is the
shallower on.
"""
import math

from numba import njit

from .contact import node_span, piece_of
from .defaults import CONTACT_END_REACH
from .geometry import add_force_at, point_velocity, stalk_box
from .proximity import edge_meets_box
from .layout import (C_DAMPER, C_MAXPEN, C_SPRING, C_VSLIDE, C_XTOL, C_YFRAC, CT_DEPTH,
                     CT_ELEMENT, CT_FDAMPER, CT_FSPRING, CT_FT, CT_FZ, CT_MX, CT_MY,
                     CT_MZ, CT_PDAMP, CT_PDRIVE, CT_PKNIFE, CT_PSLIDE, CT_PSTALK, CT_S,
                     CT_KIND, CT_LEVER, CT_SIDE, CT_SIDE_EDGE, CT_TORQUE, R_BLADES, R_OMEGA,
                     R_SHAFT_X)
from .rotor import blade_edge, knife_velocity

#: which overlap the contact's depth is: the edge past the stalk (p_B), the stalk
#: across the edge (p_A), or a one-point knife's distance to a free end
BY_EDGE_END, BY_NODE, BY_FREE_END = 0, 1, 2


@njit(cache=True, error_model="numpy")
def _normal(p1y, p1z, p2y, p2z):
    """Unit axis (a_y, a_z), unit normal n = (-a_z, a_y) (+z for an upright element)
    and length of the segment P1-P2 in the y-z plane."""
    dy, dz = p2y - p1y, p2z - p1z
    ln = math.sqrt(dy * dy + dz * dz)
    ay, az = dy / ln, dz / ln
    return ay, az, -az, ay, ln


@njit(cache=True, error_model="numpy")
def edge_past_stalk(xy, xz, c, t, length, intact, lo, hi, sigma):
    """p_B of one edge end X on side sigma against the piece lo..hi: (depth, element,
    s), X beside element e (s in [0, 1], beyond the piece's two end elements
    extrapolated); in the gap outside a kink of the node chain, beside the node, along
    the mean of its two elements' normals."""
    best, be, bs = -math.inf, lo, 0.0
    prev_s, prev_ny, prev_nz = -math.inf, 0.0, 0.0
    for e in range(lo, hi + 1):
        p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
        ay, az, ny, nz, ln = _normal(p1y, p1z, p2y, p2z)
        ry, rz = xy - p1y, xz - p1z
        s = (ay * ry + az * rz) / ln
        if e > lo and prev_s > 1.0 and s < 0.0:
            # beyond the element below's end and before this one's start: the node
            gy, gz = prev_ny + ny, prev_nz + nz
            gn = math.sqrt(gy * gy + gz * gz)
            d = sigma * (gy * ry + gz * rz) / gn
            if d > best:
                best, be, bs = d, e, 0.0
        prev_s, prev_ny, prev_nz = s, ny, nz
        if (s < 0.0 and e > lo) or (s > 1.0 and e < hi):
            continue
        d = sigma * (ny * ry + nz * rz)
        if d > best:
            best, be, bs = d, e, s
    return best, be, bs


@njit(cache=True, error_model="numpy")
def stalk_across_edge(hy, hz, my, mz, c, t, length, intact, lo, hi, vsig):
    """p_A on side vsig: the largest vsig m . (P_j - H) over the piece's nodes P_j, and
    that node as (element, end: -1 lower / +1 upper)."""
    best, be, bside = -math.inf, lo, -1.0
    for e in range(lo, hi + 1):
        p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
        if e == lo:
            d = vsig * (my * (p1y - hy) + mz * (p1z - hz))
            if d > best:
                best, be, bside = d, e, -1.0
        d = vsig * (my * (p2y - hy) + mz * (p2z - hz))
        if d > best:
            best, be, bside = d, e, 1.0
    return best, be, bside


@njit(cache=True, error_model="numpy")
def free_end_distance(c, t, length, intact, lo, hi, e, s):
    """A one-point knife at fraction s of element e: its distance along the piece to
    the piece's nearest free end (inf if neither end is free), and that end (-1 / +1)."""
    n = c.shape[0]
    below, above = 0.0, 0.0
    for k in range(lo, hi + 1):
        if k < e:
            below += length[k]
        elif k > e:
            above += length[k]
    below += s * length[e]
    above += (1.0 - s) * length[e]
    lower_free = not intact[lo]
    upper_free = hi + 1 >= n or not intact[hi + 1]
    dist, side = math.inf, 0.0
    if lower_free:
        dist, side = below, -1.0
    if upper_free and above < dist:
        dist, side = above, 1.0
    return dist, side


@njit(cache=True, error_model="numpy")
def overlap_b(hy, hz, ty, tz, c, t, length, intact, lo, hi, sigma):
    """p_B on side sigma: (depth, element, s, X_y, X_z) of the deeper edge end X."""
    dh, eh, sh = edge_past_stalk(hy, hz, c, t, length, intact, lo, hi, sigma)
    if ty == hy and tz == hz:
        return dh, eh, sh, hy, hz
    dt_, et, st = edge_past_stalk(ty, tz, c, t, length, intact, lo, hi, sigma)
    if dt_ >= dh:
        return dt_, et, st, ty, tz
    return dh, eh, sh, hy, hz


@njit(cache=True, error_model="numpy")
def overlap_a(hy, hz, ty, tz, c, t, length, intact, lo, hi, vsig, e, s):
    """p_A on side vsig: (depth, element, end) of the node farthest across the edge's
    line; for a one-point knife (at fraction s of element e) its distance along the
    piece to a free end instead (vsig unused)."""
    ey, ez = ty - hy, tz - hz
    el = math.sqrt(ey * ey + ez * ez)
    if el > 0.0:
        return stalk_across_edge(hy, hz, -ez / el, ey / el, c, t, length, intact, lo,
                                 hi, vsig)
    d, side = free_end_distance(c, t, length, intact, lo, hi, e, min(1.0, max(0.0, s)))
    return d, e, side


@njit(cache=True, error_model="numpy")
def contact_depth(hx, hy, hz, tx, ty, tz, c, t, length, intact, lo, hi, sigma, vsig):
    """The depth f = min(p_B, p_A) of the edge against piece lo..hi on sides
    (sigma, vsig), and where it is: (f, kind, element, s, end, X_y, X_z); X the edge end
    (BY_EDGE_END, BY_FREE_END), or element and end of the node (BY_NODE)."""
    pb, e, s, xy, xz = overlap_b(hy, hz, ty, tz, c, t, length, intact, lo, hi, sigma)
    pa, ea, side = overlap_a(hy, hz, ty, tz, c, t, length, intact, lo, hi, vsig, e, s)
    if (s < 0.0 or s > 1.0) and not (ty == hy and tz == hz):
        # X beyond the piece's end: no contact farther than CONTACT_END_REACH element
        # lengths out (the edge has left the piece) ...
        if s < -CONTACT_END_REACH or s > 1.0 + CONTACT_END_REACH:
            return 0.0, BY_EDGE_END, e, s, 0.0, xy, xz
        # ... and within it the edge against the end element alone (two segments
        # overlap by the smaller of the two depths), so that the contact ends when the
        # edge has slid off the end
        ey, ez = ty - hy, tz - hz
        el = math.sqrt(ey * ey + ez * ez)
        pe, ee, se = stalk_across_edge(hy, hz, -ez / el, ey / el, c, t, length, intact,
                                       e, e, vsig)
        if pe < pa:
            pa, ea, side = pe, ee, se
    if pa < pb:
        if ty == hy and tz == hz:
            return pa, BY_FREE_END, e, s, side, xy, xz
        return pa, BY_NODE, ea, 0.0 if side < 0.0 else 1.0, side, xy, xz
    return pb, BY_EDGE_END, e, s, 0.0, xy, xz


@njit(cache=True, error_model="numpy")
def new_contact(hx, hy, hz, tx, ty, tz, c, t, length, intact, lo, hi):
    """Whether the edge and piece lo..hi cross (the edge crosses the piece's line and
    the piece the edge's line), and then the sides on which each overlap is the
    shallower: (crossing, sigma, vsig)."""
    pbp = overlap_b(hy, hz, ty, tz, c, t, length, intact, lo, hi, 1.0)[0]
    pbm = overlap_b(hy, hz, ty, tz, c, t, length, intact, lo, hi, -1.0)[0]
    point = ty == hy and tz == hz
    if point:      # a one-point knife: past the line on one side, within the piece
        if pbp <= 0.0 and pbm <= 0.0:
            return False, 0.0, 0.0
        return True, 1.0 if pbp > 0.0 else -1.0, 1.0
    if pbp <= 0.0 or pbm <= 0.0:
        return False, 0.0, 0.0
    pap = overlap_a(hy, hz, ty, tz, c, t, length, intact, lo, hi, 1.0, lo, 0.0)[0]
    pam = overlap_a(hy, hz, ty, tz, c, t, length, intact, lo, hi, -1.0, lo, 0.0)[0]
    if pap <= 0.0 or pam <= 0.0:
        return False, 0.0, 0.0
    return True, 1.0 if pbp <= pbm else -1.0, 1.0 if pap <= pam else -1.0


@njit(cache=True, error_model="numpy")
def _node_velocity(c, t, v, w, length, intact, e, side):
    """Velocity of element e's node at ``side`` (-1 lower, +1 upper): the mean of the
    two element ends at an intact joint (mid-gap), else the element's own end; and
    whether it is such a shared node."""
    n = c.shape[0]
    h = 0.5 * side * length[e]
    vx, vy, vz = point_velocity(v, w, e, h * t[e, 0], h * t[e, 1], h * t[e, 2])
    o = e - 1 if side < 0.0 else e + 1
    shared = (e > 0 and intact[e]) if side < 0.0 else (o < n and intact[o])
    if shared:
        g = -0.5 * side * length[o]
        ux, uy, uz = point_velocity(v, w, o, g * t[o, 0], g * t[o, 1], g * t[o, 2])
        vx, vy, vz = 0.5 * (vx + ux), 0.5 * (vy + uy), 0.5 * (vz + uz)
    return vx, vy, vz, shared


@njit(cache=True, error_model="numpy")
def _push_node(G, t, length, e, side, shared, fy, fz):
    """Force (0, fy, fz) on element e's node at ``side``: half to each of the two
    element ends at a shared (mid-gap) node."""
    h = 0.5 * side * length[e]
    if shared:
        o = e - 1 if side < 0.0 else e + 1
        g = -0.5 * side * length[o]
        add_force_at(G, 1, e, h * t[e, 0], h * t[e, 1], h * t[e, 2], 0.0, 0.5 * fy,
                     0.5 * fz)
        add_force_at(G, 1, o, g * t[o, 0], g * t[o, 1], g * t[o, 2], 0.0, 0.5 * fy,
                     0.5 * fz)
    else:
        add_force_at(G, 1, e, h * t[e, 0], h * t[e, 1], h * t[e, 2], 0.0, fy, fz)


@njit(cache=True, error_model="numpy")
def contact_rates(kind, e, s, end, xy, xz, hy, hz, ty, tz, rotor, time, c, t, v, w,
                  length, intact, sigma, vsig):
    """At the contact's point: the direction (g1y, g1z, g2y, g2z) of df/dP for the two
    nodes of element e, the knife's rates df/dt|_stalk with the blade's whole velocity
    and with its rotation alone, the relative rate df/dt, the stalk's velocity at the
    contact point, the knife's contact point M and the knife's velocity there."""
    p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
    v1x, v1y, v1z, sh1 = _node_velocity(c, t, v, w, length, intact, e, -1.0)
    v2x, v2y, v2z, sh2 = _node_velocity(c, t, v, w, length, intact, e, 1.0)
    if kind == BY_NODE:
        # node P* (end of e) past the edge's line: df/dP* = vsig m; the blade's rate
        # is the line's normal velocity at P*'s foot M
        ey, ez = ty - hy, tz - hz
        el = math.sqrt(ey * ey + ez * ez)
        my, mz = -ez / el, ey / el
        py, pz = (p1y, p1z) if end < 0.0 else (p2y, p2z)
        u = ((py - hy) * ey + (pz - hz) * ez) / (el * el)
        mx_, my_, mz_ = rotor[R_SHAFT_X], hy + u * ey, hz + u * ez
        vkx, vky, vkz, vrx, vry, vrz = knife_velocity(rotor, time, mx_, my_, mz_)
        gy, gz = vsig * my, vsig * mz
        g1y, g1z, g2y, g2z = (gy, gz, 0.0, 0.0) if end < 0.0 else (0.0, 0.0, gy, gz)
        kdot = -(gy * vky + gz * vkz)
        kdot_rot = -(gy * vry + gz * vrz)
        vsy, vsz = (v1y, v1z) if end < 0.0 else (v2y, v2z)
        vsx = v1x if end < 0.0 else v2x
    else:
        ay, az, ny, nz, ln = _normal(p1y, p1z, p2y, p2z)
        mx_, my_, mz_ = rotor[R_SHAFT_X], xy, xz
        vkx, vky, vkz, vrx, vry, vrz = knife_velocity(rotor, time, mx_, my_, mz_)
        if kind == BY_EDGE_END:
            # the edge end X past e's line: df/dX = sigma n, df/dP1 = -sigma (1 - s) n,
            # df/dP2 = -sigma s n (the lever rule)
            g1y, g1z = -sigma * (1.0 - s) * ny, -sigma * (1.0 - s) * nz
            g2y, g2z = -sigma * s * ny, -sigma * s * nz
            kdot = sigma * (ny * vky + nz * vkz)
            kdot_rot = sigma * (ny * vry + nz * vrz)
        else:
            # a one-point knife's distance along the piece to the free end at q = end
            # (-1 lower, +1 upper): df/dX = -q a, df/dP1 = q ((1 - s) a + (n.r) n / l),
            # df/dP2 = q (s a - (n.r) n / l), r = X - P1
            q = end
            nr = ny * (xy - p1y) + nz * (xz - p1z)
            g1y, g1z = q * ((1.0 - s) * ay + nr * ny / ln), q * ((1.0 - s) * az
                                                               + nr * nz / ln)
            g2y, g2z = q * (s * ay - nr * ny / ln), q * (s * az - nr * nz / ln)
            kdot = -q * (ay * vky + az * vkz)
            kdot_rot = -q * (ay * vry + az * vrz)
        vsx = (1.0 - s) * v1x + s * v2x
        vsy = (1.0 - s) * v1y + s * v2y
        vsz = (1.0 - s) * v1z + s * v2z
    fdot = kdot + g1y * v1y + g1z * v1z + g2y * v2y + g2z * v2z
    return (g1y, g1z, g2y, g2z, sh1, sh2, kdot, kdot_rot, fdot, vsx, vsy, vsz, mx_, my_,
            mz_, vkx, vky, vkz, v1y, v1z, v2y, v2z)


@njit(cache=True, error_model="numpy")
def lever_ratio(g1y, g1z, g2y, g2z):
    """The contact's inverse effective mass over that of an element end (4/m), for
    the depth's gradient (g1, g2) on an element's two nodes, the element a rigid rod
    (mass m, inertia m l^2/12): (|g1 + g2|^2 + 3 |g2 - g1|^2) / 4; for the lever rule
    at fraction s, (1 + 3 (2s - 1)^2) / 4."""
    sy, sz, dy, dz = g1y + g2y, g1z + g2z, g2y - g1y, g2z - g1z
    return 0.25 * (sy * sy + sz * sz + 3.0 * (dy * dy + dz * dz))


@njit(cache=True, error_model="numpy")
def lever_step(table, dt):
    """The step (<= dt) that each blade's contact of the step before allows (module doc:
    dt over the lever's effective-mass ratio, when it is above 1)."""
    step = dt
    for b in range(table.shape[0]):
        if table[b, CT_ELEMENT] >= 0.0 and table[b, CT_LEVER] > 1.0:
            step = min(step, dt / table[b, CT_LEVER])
    return step


@njit(cache=True, error_model="numpy")
def passive_contact_forces(rotor, contact, time, c, t, v, w, length, intact, G, table,
                           onset, dt, step):
    """The passive law (module doc): each blade's contact into its row of ``table``
    (layout.CT_*), the forces on the stalk into G[1], for the kick of the step ``step``
    (0: no step yet) in a run whose stable step at an element end is ``dt``. Returns
    the elastic energy in the contact springs (J)."""
    energy = 0.0
    nb = int(rotor[R_BLADES])
    if nb == 0:
        return energy
    n = c.shape[0]
    cs, kd, xtol = contact[C_SPRING], contact[C_DAMPER], contact[C_XTOL]
    cap = min(contact[C_MAXPEN], onset)
    om = rotor[R_OMEGA]
    # bounding box of the stalk, for the new contacts only
    xlo, xhi, ylo, yhi, zlo, zhi = stalk_box(length, c, t)
    for b in range(nb):
        row = table[b]
        prev_e, sigma, vsig = int(row[CT_ELEMENT]), row[CT_SIDE], row[CT_SIDE_EDGE]
        for k in range(row.shape[0]):
            row[k] = 0.0
        row[CT_ELEMENT] = -1.0
        hx, hy, hz, tx, ty, tz = blade_edge(rotor, b, time)
        found, new = False, False
        f, kind, e, s, end, xy, xz = 0.0, BY_EDGE_END, 0, 0.0, 0.0, 0.0, 0.0
        if prev_e >= 0 and sigma != 0.0:
            # the contact goes on: its piece, its sides, any depth
            lo, hi = piece_of(intact, prev_e)
            f, kind, e, s, end, xy, xz = contact_depth(hx, hy, hz, tx, ty, tz, c, t,
                                                       length, intact, lo, hi, sigma,
                                                       vsig)
            found = f > 0.0
        if not found:
            if max(hy, ty) < ylo - cap or min(hy, ty) > yhi + cap \
                    or max(hz, tz) < zlo - cap or min(hz, tz) > zhi + cap \
                    or max(hx, tx) < xlo - xtol or min(hx, tx) > xhi + xtol:
                continue
            # a new contact: the edge and a piece have just begun to cross; each side
            # is the one its overlap is the shallower on
            best = 0.0
            point = ty == hy and tz == hz
            for k in range(n):
                if k > 0 and intact[k]:
                    continue      # not a piece's first element
                lo, hi = piece_of(intact, k)
                if not point and not edge_meets_box(hy, hz, ty, tz, c, t, length, lo,
                                                    hi, cap):
                    continue
                crossing, sg, vs = new_contact(hx, hy, hz, tx, ty, tz, c, t, length,
                                               intact, lo, hi)
                if not crossing:
                    continue
                r = contact_depth(hx, hy, hz, tx, ty, tz, c, t, length, intact, lo, hi,
                                  sg, vs)
                if 0.0 < r[0] <= cap and r[0] > best:
                    best, sigma, vsig = r[0], sg, vs
                    f, kind, e, s, end, xy, xz = r
                    found, new = True, True
            if not found:
                continue
        # condition 1: the blade's plane within epsilon of the stalk there
        p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
        sc = min(1.0, max(0.0, s))
        if abs(hx - (p1x + sc * (p2x - p1x))) > xtol:
            continue
        (g1y, g1z, g2y, g2z, sh1, sh2, kdot, kdot_rot, fdot, vsx, vsy, vsz, mx, my, mz,
         vkx, vky, vkz, v1y, v1z, v2y, v2z) = contact_rates(
            kind, e, s, end, xy, xz, hy, hz, ty, tz, rotor, time, c, t, v, w, length,
            intact, sigma, vsig)
        if new and fdot <= 0.0:
            continue   # a new contact must be deepening (the edge coming at the stalk)
        # spring and damper along -df/dP on the nodes (power of the damper -k fdot^2);
        # the damper no stiffer than the step allows on this lever (module doc)
        kdl = kd
        ratio = lever_ratio(g1y, g1z, g2y, g2z)
        if step > 0.0 and ratio * step > dt:
            kdl = kd * dt / (ratio * step)
        fn = cs * f + kdl * fdot
        f1y, f1z, f2y, f2z = -fn * g1y, -fn * g1z, -fn * g2y, -fn * g2z
        _push_node(G, t, length, e, -1.0, sh1, f1y, f1z)
        _push_node(G, t, length, e, 1.0, sh2, f2y, f2z)
        fz = f1z + f2z
        # the source's sliding force along the element at the contact point
        lh = 0.5 * length[e]
        ax, ay, az = (sc - 0.5) * 2.0 * lh * t[e, 0], (sc - 0.5) * 2.0 * lh * t[e, 1], \
            (sc - 0.5) * 2.0 * lh * t[e, 2]
        ux, uy, uz = point_velocity(v, w, e, ax, ay, az)
        vt = (vkx - ux) * t[e, 0] + (vky - uy) * t[e, 1] + (vkz - uz) * t[e, 2]
        vscale = contact[C_VSLIDE]
        ft = contact[C_YFRAC] * abs(fz) * vt / math.sqrt(vt * vt + vscale * vscale)
        add_force_at(G, 1, e, ax, ay, az, ft * t[e, 0], ft * t[e, 1], ft * t[e, 2])
        # knife power (the blade's motion's share of dU/dt, the damper's and the
        # sliding force's), its rotation's share (the drive's), the drive torque
        tvk = t[e, 0] * vkx + t[e, 1] * vky + t[e, 2] * vkz
        p_knife = fn * kdot + ft * tvk
        vrx_, vry_, vrz_ = knife_velocity(rotor, time, mx, my, mz)[3:]
        p_drive = fn * kdot_rot + ft * (t[e, 0] * vrx_ + t[e, 1] * vry_
                                        + t[e, 2] * vrz_)
        row[CT_ELEMENT] = e
        row[CT_S] = s
        row[CT_DEPTH] = f
        row[CT_SIDE] = sigma
        row[CT_SIDE_EDGE] = vsig
        row[CT_KIND] = kind
        row[CT_LEVER] = ratio
        row[CT_FZ] = fz
        row[CT_FSPRING] = -cs * f * (g1z + g2z)
        row[CT_FDAMPER] = -kdl * fdot * (g1z + g2z)
        row[CT_FT] = ft
        row[CT_TORQUE] = p_drive / abs(om) if om != 0.0 else 0.0
        row[CT_MX], row[CT_MY], row[CT_MZ] = mx, my, mz
        row[CT_PKNIFE] = p_knife
        row[CT_PDRIVE] = p_drive
        row[CT_PSTALK] = f1y * v1y + f1z * v1z + f2y * v2y + f2z * v2z \
            + ft * (t[e, 0] * ux + t[e, 1] * uy + t[e, 2] * uz)
        row[CT_PDAMP] = kdl * fdot * fdot
        row[CT_PSLIDE] = ft * vt
        energy += 0.5 * cs * f * f
    return energy
