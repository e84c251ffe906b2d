"""Segment finding: the connected pieces of the stalk and their rigid-body state.

Joint j joins element j to element j-1 (to the clamp for j = 0), so the pieces are the
runs of elements between broken joints. The piece that still holds to the clamp is the
stub; every other piece is a chopped **segment**. Masses, centres of mass, momenta and
inertias are sums over the pieces' elements (each a thin rigid rod), so the pieces
together carry exactly the stalk's mass.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .model import Model, State


@dataclasses.dataclass
class Piece:
    first: int                  # first element
    last: int                   # last element (inclusive)
    attached: bool              # True for the stub still held by the clamp
    mass: float                 # kg
    length: float               # material length, m
    com: np.ndarray             # centre of mass, m
    velocity: np.ndarray        # velocity of the centre of mass, m/s
    angular_velocity: np.ndarray  # rad/s (about the centre of mass)
    inertia: np.ndarray         # (3, 3) inertia tensor about the centre of mass, kg*m^2

    @property
    def elements(self) -> np.ndarray:
        return np.arange(self.first, self.last + 1)

    @property
    def nodes(self) -> np.ndarray:
        """Node indices spanned: first .. last + 1."""
        return np.arange(self.first, self.last + 2)

    def as_dict(self) -> dict:
        return {"first_element": self.first, "elements": self.last - self.first + 1,
                "length_m": self.length, "mass_kg": self.mass,
                "com_m": self.com.tolist(), "com_velocity_m_s": self.velocity.tolist(),
                "angular_velocity_rad_s": self.angular_velocity.tolist()}


def piece_ranges(intact: np.ndarray):
    """(first, last, attached) of every run of elements joined by intact joints."""
    starts = [0] + [int(j) for j in np.flatnonzero(~intact[1:]) + 1]
    ends = starts[1:] + [intact.shape[0]]
    return [(a, b - 1, a == 0 and bool(intact[0])) for a, b in zip(starts, ends)]


def rigid_body(model: Model, state: State, first: int, last: int):
    """Mass, centre of mass, velocity, angular velocity and inertia tensor of elements
    first..last taken as one rigid body (its angular momentum over its inertia; a
    straight piece has no inertia about its axis, and gets no spin about it)."""
    sl = slice(first, last + 1)
    m, c, v, w, t = model.mass[sl], state.c[sl], state.v[sl], state.w[sl], state.t[sl]
    J = model.inertia[sl]
    M = float(m.sum())
    com = (m[:, None] * c).sum(0) / M
    vel = (m[:, None] * v).sum(0) / M
    d = c - com
    eye = np.eye(3)
    inertia = (m[:, None, None] * (np.einsum("ij,ij->i", d, d)[:, None, None] * eye
                                   - d[:, :, None] * d[:, None, :])).sum(0) \
        + (J[:, None, None] * (eye - t[:, :, None] * t[:, None, :])).sum(0)
    ang_mom = (m[:, None] * np.cross(d, v - vel)).sum(0) + (J[:, None] * w).sum(0)
    omega = np.linalg.lstsq(inertia, ang_mom, rcond=1e-12)[0]
    return M, com, vel, omega, inertia


def find_pieces(model: Model, state: State) -> list[Piece]:
    """All connected pieces, the stub (if any) first."""
    pieces = []
    for a, b, attached in piece_ranges(state.intact):
        M, com, vel, omega, inertia = rigid_body(model, state, a, b)
        pieces.append(Piece(first=a, last=b, attached=attached, mass=M,
                            length=float(model.length[a:b + 1].sum()), com=com,
                            velocity=vel, angular_velocity=omega, inertia=inertia))
    return pieces


def find_segments(model: Model, state: State) -> list[Piece]:
    """The chopped segments: the pieces that no longer hold to the clamp."""
    return [p for p in find_pieces(model, state) if not p.attached]
