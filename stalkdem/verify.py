"""How much a run's headline figures depend on its step: the same scene at half the step.

:func:`verify` reruns a scene with the far step and the contact step both halved
(``simulation.dt`` = dt / 2, ``simulation.contact_resolution`` halved) and gives each
headline figure at dt and at dt / 2 with its relative change: the discretisation error
of the numbers a user quotes, to the first order of the scheme (``stalkdem run
--verify`` writes it as verification.json).
"""
from __future__ import annotations

import copy
import math

import numpy as np

from . import layout as L

#: the figures of Result.summary() that verification.json compares
HEADLINE = ("knife_work_J", "energy_per_cut_J", "mean_power_W", "peak_contact_force_N",
            "cuts", "stub_length_m", "energy_balance_rel_error",
            "knife_side_balance_rel_error")


def _segment_figures(summary: dict) -> dict:
    segs = summary["segments"]
    lengths = np.array([s["length_m"] for s in segs], float)
    speeds = np.array([np.linalg.norm(s["com_velocity_m_s"]) for s in segs], float)
    return {"segments": len(segs),
            "mean_segment_length_m": float(lengths.mean()) if segs else None,
            "mean_segment_speed_m_s": float(speeds.mean()) if segs else None}


def _change(a, b):
    if a is None or b is None:
        return None
    a, b = float(a), float(b)
    if a == b:
        return 0.0
    return (a - b) / abs(b) if b != 0.0 else math.inf


def verify(scene, result, progress: bool | None = False) -> dict:
    """The headline figures of ``result`` (a run of ``scene``) against the same scene at
    half the step: {"dt_s": ..., "dt_half_s": ..., "figures": {name: {"dt": value,
    "dt_half": value, "relative_change": (value - value_half) / |value_half|}},
    "cut_heights_max_change_m": ...}."""
    from .run import simulate
    half = copy.deepcopy(scene)
    half.simulation.dt = result.dt / 2.0
    half.simulation.contact_resolution = float(result.model.contact[L.C_RESOLVE]) / 2.0
    r2 = simulate(half, progress=progress)
    s1, s2 = result.summary(), r2.summary()
    f1 = {k: s1[k] for k in HEADLINE}
    f2 = {k: s2[k] for k in HEADLINE}
    f1.update(_segment_figures(s1))
    f2.update(_segment_figures(s2))
    h1, h2 = np.array(s1["cut_heights_m"]), np.array(s2["cut_heights_m"])
    heights = float(np.abs(h1 - h2).max()) if h1.size and h1.shape == h2.shape else None
    return {"dt_s": result.dt, "dt_half_s": r2.dt,
            "contact_resolution": float(result.model.contact[L.C_RESOLVE]),
            "contact_resolution_half": float(r2.model.contact[L.C_RESOLVE]),
            "steps": result.steps, "steps_half": r2.steps,
            "figures": {k: {"dt": f1[k], "dt_half": f2[k],
                            "relative_change": _change(f1[k], f2[k])} for k in f1},
            "same_cut_joints": s1["cut_joints"] == s2["cut_joints"],
            "cut_heights_max_change_m": heights}
