"""Energy: the balance of the default scene closes, and free vibration conserves."""
import numpy as np

import stalkdem
from conftest import bending_scene

#: stated tolerance of the default scene's energy balance (relative to the energy scale)
DEFAULT_SCENE_TOLERANCE = 5e-3


def test_default_scene_energy_balance_closes(default_result):
    err, rel = default_result.energy_balance()
    assert np.all(np.isfinite(err))
    assert rel < DEFAULT_SCENE_TOLERANCE
    s = default_result.summary()
    assert s["energy_balance_rel_error"] == rel
    assert s["knife_work_J"] > 0 and s["cuts"] >= 3


def test_energy_balance_error_falls_with_the_step():
    """Second-order integrator: halving dt cuts the balance error by about 4 on a
    smooth problem (an undamped cantilever released from a bend, with gravity)."""
    errs = []
    for dt in (4e-6, 2e-6):
        scene = bending_scene(10, duration=0.05, bending_damping=0.0)
        scene.simulation.gravity = 9.81
        scene.simulation.dt = dt
        disp = np.zeros((11, 3))
        disp[:, 2] = 0.02 * (np.linspace(0, 1, 11) ** 2)
        scene.initial_displacement = disp
        errs.append(stalkdem.simulate(scene, progress=False).energy_balance()[1])
    assert errs[1] < errs[0] / 3.0, errs


def test_undamped_free_vibration_conserves_energy():
    scene = bending_scene(10, duration=0.5, bending_damping=0.0)
    disp = np.zeros((11, 3))
    disp[:, 2] = 0.01 * np.linspace(0, 1, 11) ** 2
    scene.initial_displacement = disp
    r = stalkdem.simulate(scene, progress=False)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    assert np.ptp(e) / e[0] < 1e-3
