"""Whether a blade is near the stalk: where the run takes its contact-resolving step.

A blade is near when it is in contact, or when its cutting edge comes within a given
distance of the stalk's node chain in the cutting plane (and within the contact's x
tolerance of it): the distance between two segments, the edge H-T and an element's
node span P1-P2, in y-z. The distance and the step near the stalk follow from the
relative speed, the blade's fastest point's plus the stalk's fastest point's
(:func:`stalkdem.contact.contact_step`). The stalk's bounding box, widened by the distance, is tested
first, then each piece's, so a blade away from the stalk costs a few comparisons.
"""
import math

from numba import njit

from .contact import node_span, piece_of
from .geometry import element_end, point_velocity, stalk_box
from .layout import C_XTOL, CT_ELEMENT, R_BLADES
from .rotor import blade_edge


@njit(cache=True, error_model="numpy")
def _point_segment(py, pz, ay, az, by, bz):
    """Distance from point P to segment A-B (y-z)."""
    dy, dz = by - ay, bz - az
    ll = dy * dy + dz * dz
    u = 0.0 if ll == 0.0 else max(0.0, min(1.0, ((py - ay) * dy + (pz - az) * dz) / ll))
    ey, ez = ay + u * dy - py, az + u * dz - pz
    return math.sqrt(ey * ey + ez * ez)


@njit(cache=True, error_model="numpy")
def edge_meets_box(hy, hz, ty, tz, c, t, length, lo, hi, margin):
    """Whether the edge H-T meets, in y-z, the bounding box of the element ends of
    elements lo..hi widened by ``margin`` (the slab test). Whatever comes within
    ``margin`` of those elements, or crosses them, meets it: an edge that misses the box
    is neither near them nor can it start a contact with them."""
    ylo = zlo = math.inf
    yhi = zhi = -math.inf
    for e in range(lo, hi + 1):
        for side in (-1.0, 1.0):
            px, py, pz = element_end(length, c, t, e, side)
            ylo, yhi = min(ylo, py), max(yhi, py)
            zlo, zhi = min(zlo, pz), max(zhi, pz)
    u0, u1 = _clip(hy, ty - hy, ylo - margin, yhi + margin, 0.0, 1.0)
    if u0 > u1:
        return False
    u0, u1 = _clip(hz, tz - hz, zlo - margin, zhi + margin, u0, u1)
    return u0 <= u1


@njit(cache=True, error_model="numpy")
def _clip(a, d, lo, hi, u0, u1):
    """The part [u0, u1] of the parameter range where a + u d lies in [lo, hi] (empty:
    u0 > u1): one slab of the slab test."""
    if d == 0.0:
        return (u0, u1) if lo <= a <= hi else (1.0, 0.0)
    ua, ub = (lo - a) / d, (hi - a) / d
    if ua > ub:
        ua, ub = ub, ua
    return max(u0, ua), min(u1, ub)


@njit(cache=True, error_model="numpy")
def segment_distance(ay, az, by, bz, cy, cz, dy, dz):
    """Distance between segments A-B and C-D in the y-z plane (0 where they cross)."""
    d1y, d1z, d2y, d2z = by - ay, bz - az, dy - cy, dz - cz
    den = d1y * d2z - d1z * d2y
    if den != 0.0:
        u = ((cy - ay) * d2z - (cz - az) * d2y) / den
        v = ((cy - ay) * d1z - (cz - az) * d1y) / den
        if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0:
            return 0.0
    return min(min(_point_segment(ay, az, cy, cz, dy, dz),
                   _point_segment(by, bz, cy, cz, dy, dz)),
               min(_point_segment(cy, cz, ay, az, by, bz),
                   _point_segment(dy, dz, ay, az, by, bz)))


@njit(cache=True, error_model="numpy")
def stalk_speed(c, t, v, w, length):
    """The largest speed of an element end (m/s)."""
    top = 0.0
    for e in range(c.shape[0]):
        for side in (-1.0, 1.0):
            h = 0.5 * side * length[e]
            ux, uy, uz = point_velocity(v, w, e, h * t[e, 0], h * t[e, 1], h * t[e, 2])
            top = max(top, ux * ux + uy * uy + uz * uz)
    return math.sqrt(top)


@njit(cache=True, error_model="numpy")
def blades_near(rotor, contact, time, c, t, length, intact, table, distance):
    """Whether any blade is in contact or its edge is within ``distance`` of the stalk
    (and within the x tolerance plus ``distance`` of it)."""
    nb = int(rotor[R_BLADES])
    if nb == 0:
        return False
    for b in range(nb):
        if table[b, CT_ELEMENT] >= 0.0:
            return True
    n = c.shape[0]
    xlo, xhi, ylo, yhi, zlo, zhi = stalk_box(length, c, t)
    reach = distance + contact[C_XTOL]
    for b in range(nb):
        hx, hy, hz, tx, ty, tz = blade_edge(rotor, b, time)
        if max(hy, ty) < ylo - distance or min(hy, ty) > yhi + distance \
                or max(hz, tz) < zlo - distance or min(hz, tz) > zhi + distance \
                or max(hx, tx) < xlo - reach or min(hx, tx) > xhi + reach:
            continue
        for k in range(n):
            if k > 0 and intact[k]:
                continue          # not a piece's first element
            lo, hi = piece_of(intact, k)
            if not edge_meets_box(hy, hz, ty, tz, c, t, length, lo, hi, distance):
                continue
            for e in range(lo, hi + 1):
                p1x, p1y, p1z, p2x, p2y, p2z = node_span(c, t, length, intact, e)
                if segment_distance(hy, hz, ty, tz, p1y, p1z, p2y, p2z) <= distance:
                    return True
    return False
