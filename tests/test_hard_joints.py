"""Hard cases of the joints: a realistic axial stiffness (stiff springs against rigid
joints), undamped vibration for a second, a very short element beside long ones, the
source's scatter of the joint spring and damper, and energy conservation of isotropic
and anisotropic joint springs.

Each test states its bound next to the assertion; the common checks (conftest.py:
no NaN/inf, the energy balance, the mass, the segments, cuts as the force says) are
described there."""
import math
import re

import numpy as np
import pytest

import stalkdem
from stalkdem import InstabilityError, Scene
from stalkdem.model import element_ends
from stalkdem.timestep import choose_dt, stability_bound
from stalkdem import defaults, layout as L

from conftest import (
    run, assert_finite, assert_mass_conserved, assert_segments,
    assert_cuts_as_force_says, rel_balance, stiff_scene, bending_scene,
    SHORT_LENGTHS)


# ------------------------------------------------- realistic axial stiffness (EA)
#: stated tolerances for the stiff-axial runs
STIFF_BALANCE_TOL = 1e-3


def test_stiff_axial_spring_joints_take_a_small_stable_step():
    """E = 5 GPa tube: EA = 27 489 N (13.7x the default): the automatic step falls with
    the joint springs' frequency (by sqrt(2000/27489) = 0.27) and the cut run stays
    stable. Measured: dt 1.69e-6 s (default 5.51e-6 s), balance 1.2e-4, 3 cuts, 0.4 s."""
    scene = stiff_scene(0.01)
    r = run(scene)
    bound = stability_bound(r.model)
    assert bound.limited_by == "joint springs"
    assert r.dt == pytest.approx(scene.simulation.step_safety * bound.dt_max, rel=1e-15)
    dt_default = choose_dt(stalkdem.build_model(Scene()), "auto", 0.7)
    assert 0.2 < r.dt / dt_default < 0.35                       # ~ sqrt(2000 / 27489)
    assert_finite(r)
    assert rel_balance(r) < STIFF_BALANCE_TOL
    assert_mass_conserved(r)
    n_seg = assert_segments(r)
    assert n_seg == len(r.cuts) >= 2                             # two passes in 10 ms
    assert_cuts_as_force_says(r)
    assert np.all(r.cuts[:, L.CUT_JOINT] > 0)                    # never the clamp
    assert np.all(r.cuts[:, L.CUT_FORCE] > 0)                    # the blade pushes +z
    print(f"\nstiff spring: dt {r.dt:.3g} s ({r.steps} steps), balance "
          f"{rel_balance(r):.2e}, cuts {r.cuts[:, L.CUT_JOINT].astype(int).tolist()}, "
          f"wall {r.test_wall:.2f} s")


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_stiff_axial_the_step_bound_is_sharp():
    """At dt = the bound the stiff chain runs; at 2x the bound (allow_unstable) it stops
    with InstabilityError naming time, element and a stable step, never with NaN
    leaking out. Measured: stable at 1.0x, unstable at 1.5x already."""
    base = stiff_scene(0.003)
    bound = stability_bound(stalkdem.build_model(base)).dt_max
    ok = stiff_scene(0.003)
    ok.simulation.dt = bound
    r = run(ok)
    assert_finite(r)
    assert rel_balance(r) < STIFF_BALANCE_TOL
    bad = stiff_scene(0.003)
    bad.simulation.dt = 2.0 * bound
    bad.simulation.allow_unstable = True
    with pytest.warns(RuntimeWarning, match="exceeds the stability bound"):
        with pytest.raises(InstabilityError) as info:
            run(bad)
    msg = str(info.value)
    assert re.search(r"at t = [0-9.e+-]+ s, at element \d+", msg), msg
    assert "exceeds the stability bound" in msg
    stable = float(re.search(r"a stable step is dt <= ([0-9.e+-]+) s", msg).group(1))
    assert stable == pytest.approx(0.7 * bound, rel=5e-3)
    assert not info.value.result.complete


def test_stiff_axial_rigid_joint_model():
    """joint_model = 'rigid' (exact constraints, being implemented): the same stiff
    scene at the bending/contact step (>= 3x the stiff springs' step), the joints
    closed (gap < 1e-7 m; the stiff springs open ~1e-6 m), the balance closed to 1e-2
    (measured 4.7e-3 at dt 1.8e-5 s, falling as dt^2: 6.0e-5 at dt / 8), the same cuts
    as the stiff springs (joints 10 and 8 in 8 ms)."""
    scene = stiff_scene(0.008)
    scene.stalk.joint_model = "rigid"
    r = run(scene, stalkdem.build_model(scene))
    spring = run(stiff_scene(0.008))
    assert r.dt >= 3.0 * spring.dt                         # 'rigid' is honoured
    assert_finite(r)
    assert rel_balance(r) < 1e-2
    assert_mass_conserved(r)
    assert assert_segments(r) == len(r.cuts) >= 1
    assert_cuts_as_force_says(r)
    lower, upper = element_ends(r.model, r.final)
    gaps = np.linalg.norm(lower[1:] - upper[:-1], axis=1)[r.final.intact[1:]]
    if r.final.intact[0]:
        gaps = np.append(gaps, np.linalg.norm(lower[0] - r.model.base_point))
    assert gaps.max() < 1e-7
    assert r.cuts[:, L.CUT_JOINT].tolist() == spring.cuts[:, L.CUT_JOINT].tolist()
    fine = stiff_scene(0.008)
    fine.stalk.joint_model = "rigid"
    fine.simulation.step_safety = 0.7 / 8
    fine.simulation.contact_resolution = defaults.CONTACT_RESOLUTION / 8
    rf = run(fine)
    assert rel_balance(rf) < 2e-4
    assert rel_balance(rf) < rel_balance(r) / 20          # second order: 64x in theory
    print(f"\nrigid: dt {r.dt:.3g} s (springs {spring.dt:.3g} s), balance "
          f"{rel_balance(r):.2e} ({rel_balance(rf):.2e} at dt/8), max gap "
          f"{gaps.max():.1e} m, cuts {r.cuts[:, L.CUT_JOINT].astype(int).tolist()}")

# ---------------------------------------------------- zero damping, one second
def test_zero_damping_one_second_free_vibration():
    """No bending damping, rotor disabled, released from a 1 cm tip bend: over 1 s
    (153 599 steps, ~16 periods of the 16 Hz first mode) kinetic + joint elastic energy
    drifts by less than 5e-4 of its initial value (measured 5.8e-5 peak to peak), and
    the balance closes to 1e-4 (measured 2.9e-5)."""
    scene = bending_scene(15, duration=1.0, bending_damping=0.0)
    disp = np.zeros((16, 3))
    disp[:, 2] = 0.01 * np.linspace(0.0, 1.0, 16) ** 2
    scene.initial_displacement = disp
    r = run(scene)
    assert_finite(r)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    drift = np.ptp(e) / e[0]
    assert drift < 5e-4
    assert abs(e[-1] - e[0]) / e[0] < 5e-4
    assert r.energy("damper_dissipation")[-1] == 0.0
    assert rel_balance(r) < 1e-4
    assert r.final.acc[L.A_TIME] == pytest.approx(1.0, abs=r.dt)
    print(f"\nfree vibration 1 s: dt {r.dt:.3g} s, {r.steps} steps, drift {drift:.2e}, "
          f"balance {rel_balance(r):.2e}, wall {r.test_wall:.2f} s")

# ---------------------------------------------- a very short element beside long ones


def test_short_element_lengths_add_up():
    assert math.fsum(SHORT_LENGTHS) == pytest.approx(0.3, rel=1e-15)

def test_short_element_undamped_free_vibration():
    """The same chain, no damping, no rotor, released from a bend: 0.05 s (175 000 steps)
    conserves kinetic + elastic energy to 1e-5 (measured ~1e-7)."""
    scene = bending_scene(15, duration=0.05, bending_damping=0.0)
    y = np.concatenate([[0.0], np.cumsum(SHORT_LENGTHS)])
    disp = np.zeros((16, 3))
    disp[:, 2] = 0.01 * (y / 0.3) ** 2
    scene.initial_displacement = disp
    model = stalkdem.build_model(scene, lengths=SHORT_LENGTHS)
    r = run(scene, model)
    assert_finite(r)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    assert np.ptp(e) / e[0] < 1e-5
    assert rel_balance(r) < 1e-5


# ----------------------------------------------------------- the source's scatter
K_COV, C_COV = 0.41, 0.21          # source: angular spring CoV 41 %, damper CoV 21 %
N_SEEDS = 30


def lognormal_like(rng, mean, cov):
    """Lognormal draws with arithmetic mean `mean` (per joint) and coefficient of
    variation `cov`: sigma^2 = ln(1 + cov^2), mu = ln(mean) - sigma^2 / 2."""
    s2 = math.log1p(cov * cov)
    return mean * rng.lognormal(-0.5 * s2, math.sqrt(s2), size=np.shape(mean))


def test_scatter_of_the_joint_spring_and_damper_over_seeds():
    """Per joint, k_b ~ lognormal(mean = nominal, CoV 41 %), c_b ~ lognormal(mean =
    nominal, CoV 21 %), 30 seeds, 20 ms of the default scene each: every run completes
    with the balance below 5e-3 (measured max 5.3e-4) or stops with InstabilityError -
    never NaN. Measured: all 30 complete; energy per cut mean 72.6 mJ, CoV 0.28 %, range
    72.2-73.2 mJ (the knife work is set by the contact and the segment's flight, hardly
    by the joints' scatter)."""
    rng = np.random.default_rng(20261213)
    energy_per_cut, balances, ks, cs, unstable = [], [], [], [], []
    for seed in range(N_SEEDS):
        scene = Scene()
        scene.simulation.duration = 0.02
        model = stalkdem.build_model(scene)
        k_b = lognormal_like(rng, model.k_b, K_COV)
        c_b = lognormal_like(rng, model.c_b, C_COV)
        ks.append(k_b / model.k_b)
        cs.append(c_b / model.c_b)
        model = stalkdem.build_model(scene, bending_scale=k_b / model.k_b,
                                     damping_scale=c_b / model.c_b)
        try:
            r = run(scene, model)
        except InstabilityError as exc:
            assert re.search(r"at t = [0-9.e+-]+ s, at element \d+", str(exc))
            assert_finite(exc.result, final=False)
            unstable.append(seed)
            continue
        assert_finite(r)
        balances.append(rel_balance(r))
        assert balances[-1] < 5e-3, (seed, balances[-1])
        assert_mass_conserved(r)
        assert assert_segments(r) == len(r.cuts) >= 3
        energy_per_cut.append(r.summary()["energy_per_cut_J"])
    # the sampler has the stated mean and CoV (450 joints in all)
    ks, cs = np.concatenate(ks), np.concatenate(cs)
    assert ks.mean() == pytest.approx(1.0, abs=0.06)
    assert ks.std() / ks.mean() == pytest.approx(K_COV, abs=0.08)
    assert cs.mean() == pytest.approx(1.0, abs=0.03)
    assert cs.std() / cs.mean() == pytest.approx(C_COV, abs=0.04)
    e = np.array(energy_per_cut)
    report = (f"energy per cut over {len(e)} complete runs of {N_SEEDS}: mean "
              f"{e.mean() * 1e3:.2f} mJ, CoV {e.std(ddof=1) / e.mean():.2%}, range "
              f"{e.min() * 1e3:.2f}-{e.max() * 1e3:.2f} mJ; max balance "
              f"{max(balances):.1e}; unstable seeds {unstable}")
    print("\n" + report)
    assert len(e) + len(unstable) == N_SEEDS, report
    assert len(e) >= N_SEEDS - 3, report

def anisotropic_bend(dt, stretch=2000.0, shear=200.0):
    scene = bending_scene(7, duration=0.02, bending_damping=0.0,
                          stretch_rigidity=stretch, shear_rigidity=shear,
                          bending_stiffness=4e-4)
    disp = np.zeros((8, 3))
    disp[:, 2] = 0.05 * np.linspace(0.0, 1.0, 8) ** 2
    scene.initial_displacement = disp
    scene.simulation.dt = dt
    r = run(scene)
    e = r.energy("kinetic") + r.energy("joint_elastic")
    return np.ptp(e) / e[0]


def test_isotropic_joint_springs_conserve_energy_to_second_order():
    """Control for the bug below: stretch = shear rigidity, undamped: the energy drift
    falls as dt^2 (measured 1.3e-7 -> 3.2e-8, ratio 3.9)."""
    d1, d2 = anisotropic_bend(2e-6, 2000.0, 2000.0), anisotropic_bend(1e-6, 2000.0, 2000.0)
    assert d1 < 1e-6 and d1 / d2 > 3.0, (d1, d2)


def test_anisotropic_joint_springs_conserve_energy_to_second_order():
    d1, d2 = anisotropic_bend(2e-6), anisotropic_bend(1e-6)
    assert d1 / d2 > 3.0, (d1, d2)
