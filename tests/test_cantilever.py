"""The stalk as a cantilever: static tip load and free vibration, against closed forms,
converging as the element count grows."""
import numpy as np
import pytest

import stalkdem
from stalkdem import PointLoad
from conftest import bending_scene, zero_crossing_frequency

EI = stalkdem.Scene().stalk.bending_stiffness
MU = stalkdem.Scene().stalk.mass_per_length
LEN = 0.3
BETA_L = (1.8751040687, 4.6940911330)


def static_tip(elements, load=1e-4):
    scene = bending_scene(elements, duration=0.4)
    scene.simulation.global_damping = 2 * (BETA_L[0] ** 2 / LEN ** 2 * np.sqrt(EI / MU))
    scene.point_loads = [PointLoad(elements, (0.0, 0.0, load))]
    r = stalkdem.simulate(scene, progress=False)
    return r.tip[-1, 2], r


@pytest.mark.parametrize("n", [5, 10, 20])
def test_static_tip_deflection_is_PL3_over_3EI_to_the_chain_error(n):
    """The chain with clamp spring 2EI/l_e deflects PL^3/(3EI) (1 + 1/(2N^2)) exactly
    (rigid elements); the 1e5 N/m joint springs add less than 1e-4 of it."""
    tip, _ = static_tip(n)
    exact = 1e-4 * LEN ** 3 / (3 * EI)
    assert tip / exact - 1 == pytest.approx(1 / (2 * n ** 2), abs=1e-4)


def test_static_tip_error_converges_as_one_over_n_squared():
    exact = 1e-4 * LEN ** 3 / (3 * EI)
    errs = [abs(static_tip(n)[0] / exact - 1) for n in (5, 10, 20)]
    rates = np.log2(np.array(errs[:-1]) / errs[1:])
    assert np.all(rates > 1.8), rates   # second order


def cantilever_mode(y, beta):
    s = (np.cosh(beta * LEN) + np.cos(beta * LEN)) / (np.sinh(beta * LEN) + np.sin(beta * LEN))
    return np.cosh(beta * y) - np.cos(beta * y) - s * (np.sinh(beta * y) - np.sin(beta * y))


def free_vibration_frequency(elements, mode, periods=8):
    beta = BETA_L[mode] / LEN
    f_exact = beta ** 2 / (2 * np.pi) * np.sqrt(EI / MU)
    scene = bending_scene(elements, duration=periods / f_exact, bending_damping=0.0)
    y = np.linspace(0, LEN, elements + 1)
    disp = np.zeros((elements + 1, 3))
    disp[:, 2] = 1e-4 * cantilever_mode(y, beta) / cantilever_mode(LEN, beta)
    scene.initial_displacement = disp
    r = stalkdem.simulate(scene, progress=False)
    return zero_crossing_frequency(r.time, r.tip[:, 2]), f_exact, r


@pytest.mark.parametrize("mode", [0, 1])
def test_natural_frequencies_converge_to_the_cantilever(mode):
    errs = []
    for n in (5, 10, 20):
        f, f_exact, _ = free_vibration_frequency(n, mode)
        errs.append(abs(f / f_exact - 1))
    assert errs[-1] < (0.01 if mode == 0 else 0.02)
    assert errs[0] > errs[1] > errs[2]


# --- rigid joints (exact constraints, RATTLE) -------------------------------------
def chain_frequency(n, mode):
    from stalkdem.analytic import chain_linearised_frequencies
    lengths = np.full(n, LEN / n)
    k = EI / lengths
    k[0] = 2 * EI / lengths[0]          # the 'continuum' clamp
    return chain_linearised_frequencies(lengths, MU, k, 2)[mode]


@pytest.mark.parametrize("n", [5, 10, 20])
def test_rigid_joints_static_tip_is_the_chain_exactly(n):
    """With the joints as constraints there is no joint compliance at all: the tip
    deflection is the rigid chain's PL^3/(3EI) (1 + 1/(2N^2)) to 1e-5."""
    scene = bending_scene(n, duration=0.4)
    scene.stalk.joint_model = "rigid"
    scene.simulation.global_damping = 2 * (BETA_L[0] ** 2 / LEN ** 2 * np.sqrt(EI / MU))
    scene.point_loads = [PointLoad(n, (0.0, 0.0, 1e-4))]
    r = stalkdem.simulate(scene, progress=False)
    exact = 1e-4 * LEN ** 3 / (3 * EI)
    assert r.tip[-1, 2] / exact - 1 == pytest.approx(1 / (2 * n ** 2), abs=1e-5)
    assert r.energy_balance()[1] < 1e-3


@pytest.mark.parametrize("n", [5, 10, 20])
def test_rigid_joints_frequencies_are_the_linearised_chain(n):
    """The N-link chain's exact linearised eigenfrequencies (mass and stiffness
    matrices): the simulated f1 and f2 within 0.15 % at the automatic step, which is
    at the bending limit (25x the spring model's at 10 elements)."""
    for mode in (0, 1):
        beta = BETA_L[mode] / LEN
        f_exact = beta ** 2 / (2 * np.pi) * np.sqrt(EI / MU)
        scene = bending_scene(n, duration=8 / f_exact, bending_damping=0.0)
        scene.stalk.joint_model = "rigid"
        y = np.linspace(0, LEN, n + 1)
        disp = np.zeros((n + 1, 3))
        disp[:, 2] = 1e-4 * cantilever_mode(y, beta) / cantilever_mode(LEN, beta)
        scene.initial_displacement = disp
        r = stalkdem.simulate(scene, progress=False)
        f = zero_crossing_frequency(r.time, r.tip[:, 2])
        assert f / chain_frequency(n, mode) - 1 == pytest.approx(0.0, abs=1.5e-3)
