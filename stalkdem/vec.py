"""Small compiled 3-vector helpers for the kernel (numba, no allocation)."""
import math

from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def dot(a0, a1, a2, b0, b1, b2):
    return a0 * b0 + a1 * b1 + a2 * b2


@njit(cache=True, error_model="numpy", inline="always")
def cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy", inline="always")
def norm(a0, a1, a2):
    return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
