"""Rotor kinematics: where the blades' cutting edges are and how fast they move.

The shaft lies along x at (shaft_x, shaft_y), starts at z = shaft_z0 and advances in +z
at the driving speed. It turns at the signed rate omega about +x. Blade b points along
d = (0, -cos phi, -sin phi), phi = phase0 + 2*pi*b/blades + omega*t (phi = 0 points
down), and its cutting edge is the radial segment from hub to tip radius. The rotor is
driven kinematically: its speed is imposed, and what the stalk does to it shows up as the
shaft torque.
"""
import math

from numba import njit

from .layout import (R_ADVANCE, R_BLADES, R_HUB, R_OMEGA, R_PHASE0, R_RADIUS, R_SHAFT_X,
                     R_SHAFT_Y, R_SHAFT_Z)


@njit(cache=True, error_model="numpy")
def shaft_position(rotor, time):
    """Shaft centre in the blades' plane at ``time`` (m)."""
    return rotor[R_SHAFT_X], rotor[R_SHAFT_Y], rotor[R_SHAFT_Z] + rotor[R_ADVANCE] * time


@njit(cache=True, error_model="numpy")
def blade_edge(rotor, b, time):
    """Inner (hub) and outer (tip) end of blade b's cutting edge: (hx, hy, hz, tx, ty, tz)."""
    sx, sy, sz = shaft_position(rotor, time)
    phi = rotor[R_PHASE0] + 2.0 * math.pi * b / rotor[R_BLADES] + rotor[R_OMEGA] * time
    dy, dz = -math.cos(phi), -math.sin(phi)
    h, r = rotor[R_HUB], rotor[R_RADIUS]
    return sx, sy + h * dy, sz + h * dz, sx, sy + r * dy, sz + r * dz


@njit(cache=True, error_model="numpy")
def knife_velocity(rotor, time, px, py, pz):
    """Velocity of the blade point at (px, py, pz): omega x r + advance (m/s), and the
    rotational part alone (the drive's share)."""
    sx, sy, sz = shaft_position(rotor, time)
    om = rotor[R_OMEGA]
    ry, rz = py - sy, pz - sz
    vry, vrz = -om * rz, om * ry
    return 0.0, vry, vrz + rotor[R_ADVANCE], 0.0, vry, vrz
