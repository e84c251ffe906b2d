"""Unit conversions at the edge: the source's units (degrees, g/cm, min^-1) to SI.

Everything inside stalkdem is SI (m, kg, s, N, rad). These named helpers are the only
place a non-SI number is turned into an SI one.
"""
import math

KG_PER_M_TO_G_PER_CM = 10.0  # 1 kg/m = 1e3 g / 1e2 cm


def deg_to_rad(angle_deg):
    """Angle in degrees -> radians."""
    return angle_deg * math.pi / 180.0


def rad_to_deg(angle_rad):
    """Angle in radians -> degrees."""
    return angle_rad * 180.0 / math.pi


def per_degree_to_per_radian(value_per_deg):
    """A constant given per degree (N·m/°, N·m/(°/s)) -> per radian (N·m/rad, N·m·s/rad)."""
    return value_per_deg * 180.0 / math.pi


def g_per_cm_to_kg_per_m(value_g_per_cm):
    """Mass per length in g/cm -> kg/m."""
    return value_g_per_cm / KG_PER_M_TO_G_PER_CM


def rpm_to_rad_per_s(rpm):
    """Rotational speed in min^-1 -> rad/s."""
    return rpm * 2.0 * math.pi / 60.0
