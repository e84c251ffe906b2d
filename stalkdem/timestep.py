"""Time-step selection: the stability bound of the explicit step, from the model.

For velocity Verlet, an oscillator of angular frequency omega with damping rate gamma is
stable for dt < (2/omega) (sqrt(1 + zeta^2) - zeta), zeta = gamma / (2 omega) (for
gamma = 0 this is 2/omega; for omega = 0 it is 2/gamma, the explicit damper's 2m/k).
omega^2 and gamma are bounded from above, rigorously, by the largest eigenvalue of the
mass-normalised stiffness and damping matrices of the linearised chain, each bounded by
its Gershgorin row sums and added by Weyl's inequality:
  * joint springs (stretching and shear, with the element ends' effective masses: an end
    moves by 1/m along the axis and 1/m + (l/2)^2/J = 4/m across it),
  * bending springs (on the elements' rotational inertias J),
  * the blade contact spring at the lightest element end (4/m),
  * the blade contact's damper (explicit).
The joints' bending dampers and the global damping are applied implicitly
(:mod:`stalkdem.damping`) and do not bound the step.
The automatic step is ``step_safety`` times this bound.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import layout as L
from .model import Model


@dataclasses.dataclass(frozen=True)
class StepBound:
    dt_max: float          # stability bound, s
    omega_max: float       # bound on the highest angular frequency, rad/s
    gamma_max: float       # bound on the highest damping rate, 1/s
    limited_by: str        # which term dominates omega_max


def _chain_row_bound(k: np.ndarray, end_inv_mass: np.ndarray, coupling: np.ndarray):
    """Largest Gershgorin row sum of sum_j k_j b_j b_j^T in joint space, where joint j
    couples element j-1 (absent for j = 0) and element j: diagonal k_j * (a_{j-1} + a_j),
    off-diagonal sqrt(k_j k_{j+1}) * coupling_j through element j."""
    a = end_inv_mass
    diag = k * (a + np.concatenate(([0.0], a[:-1])))
    off = np.sqrt(k[:-1] * k[1:]) * coupling[:-1]
    row = diag.copy()
    row[:-1] += off
    row[1:] += off
    return float(row.max()) if row.size else 0.0


def stability_bound(model: Model) -> StepBound:
    m, J, l = model.mass, model.inertia, model.length
    ends = 1.0 / m + (0.5 * l) ** 2 / J           # across the axis: 4/m for a rod
    cross_couple = np.abs(1.0 / m - (0.5 * l) ** 2 / J)
    k_t = np.maximum(model.k_n, model.k_s)
    terms = {
        "joint springs": _chain_row_bound(k_t, ends, cross_couple),
        "bending springs": _chain_row_bound(model.k_b, 1.0 / J, 1.0 / J),
    }
    gamma = 0.0
    if model.blades > 0:
        terms["blade contact spring"] = model.contact[L.C_SPRING] * ends.max()
        gamma += model.contact[L.C_DAMPER] * ends.max()
    omega2 = sum(terms.values())
    omega = math.sqrt(omega2)
    if omega == 0.0:
        dt = 2.0 / gamma if gamma > 0 else math.inf
    else:
        zeta = gamma / (2.0 * omega)
        dt = 2.0 / omega * (math.sqrt(1.0 + zeta * zeta) - zeta)
    return StepBound(dt_max=dt, omega_max=omega, gamma_max=gamma,
                     limited_by=max(terms, key=terms.get))


def choose_dt(model: Model, dt_setting, safety: float) -> float:
    """The step to use: ``safety`` times the bound for 'auto', else the given step."""
    if dt_setting == "auto":
        return safety * stability_bound(model).dt_max
    return float(dt_setting)
