"""Geometry of the chain of rigid elements, at array level: the one place where element
ends, node positions, point velocities and a force applied at a point are computed.

Element e has centre c[e], unit axis t[e] (pointing from node e to node e+1) and length
length[e]; its lower end (P1) is c - (l/2) t, its upper end (P2) c + (l/2) t. A node is
the clamp (node 0, the lower end of element 0), a joint (node j, 1 <= j < E: the
mid-point of the gap between the upper end of element j-1 and the lower end of element
j; while a joint holds the gap is tiny) or the tip (node E, the upper end of the last
element). The compiled kernel, the segments, the exporters and the VTK writer all use
these functions (they are compiled, and callable from Python with NumPy arrays).
"""
import numpy as np
from numba import njit

from .vec import cross


@njit(cache=True, error_model="numpy", inline="always")
def element_end(length, c, t, e, side):
    """The end of element e at ``side`` = -1 (lower, P1) or +1 (upper, P2)."""
    h = 0.5 * side * length[e]
    return c[e, 0] + h * t[e, 0], c[e, 1] + h * t[e, 1], c[e, 2] + h * t[e, 2]


@njit(cache=True, error_model="numpy", inline="always")
def point_velocity(v, w, e, rx, ry, rz):
    """Velocity of the point of element e at offset r from its centre: v + w x r."""
    ax, ay, az = cross(w[e, 0], w[e, 1], w[e, 2], rx, ry, rz)
    return v[e, 0] + ax, v[e, 1] + ay, v[e, 2] + az


@njit(cache=True, error_model="numpy", inline="always")
def add_force_at(G, k, e, rx, ry, rz, fx, fy, fz):
    """Add force f acting at offset r from the centre of element e to class k of the
    force-and-torque array G: G[k, e, :3] += f, G[k, e, 3:] += r x f."""
    qx, qy, qz = cross(rx, ry, rz, fx, fy, fz)
    G[k, e, 0] += fx
    G[k, e, 1] += fy
    G[k, e, 2] += fz
    G[k, e, 3] += qx
    G[k, e, 4] += qy
    G[k, e, 5] += qz


@njit(cache=True, error_model="numpy")
def stalk_box(length, c, t):
    """Bounding box of every element end: (xlo, xhi, ylo, yhi, zlo, zhi)."""
    ylo = zlo = xlo = np.inf
    yhi = zhi = xhi = -np.inf
    for e in range(c.shape[0]):
        for side in (-1.0, 1.0):
            px, py, pz = element_end(length, c, t, e, side)
            xlo, xhi = min(xlo, px), max(xhi, px)
            ylo, yhi = min(ylo, py), max(yhi, py)
            zlo, zhi = min(zlo, pz), max(zhi, pz)
    return xlo, xhi, ylo, yhi, zlo, zhi


@njit(cache=True, error_model="numpy")
def element_ends(length, c, t):
    """Lower (P1) and upper (P2) end of every element: two (E, 3) arrays."""
    n = c.shape[0]
    lower = np.empty((n, 3))
    upper = np.empty((n, 3))
    for e in range(n):
        lower[e, 0], lower[e, 1], lower[e, 2] = element_end(length, c, t, e, -1.0)
        upper[e, 0], upper[e, 1], upper[e, 2] = element_end(length, c, t, e, 1.0)
    return lower, upper


@njit(cache=True, error_model="numpy")
def node_positions(length, c, t):
    """Node positions (E+1, 3): the clamp, each joint (mid-gap of its two element
    ends), the tip."""
    n = c.shape[0]
    lower, upper = element_ends(length, c, t)
    nodes = np.empty((n + 1, 3))
    for d in range(3):
        nodes[0, d] = lower[0, d]
        nodes[n, d] = upper[n - 1, d]
        for j in range(1, n):
            nodes[j, d] = 0.5 * (upper[j - 1, d] + lower[j, d])
    return nodes
