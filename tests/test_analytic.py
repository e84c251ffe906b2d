"""Tests of the closed-form references in stalkdem.analytic."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stalkdem.analytic import (
    cantilever_beta_L,
    cantilever_frequencies,
    cantilever_tip_deflection_linear,
    chain_linearised_frequencies,
    elastica_tip_load,
    knife_point_mass_contact,
)

L, EI, MU = 0.3, 1.7991e-3, 1.4e-3


# --------------------------------------------------------------------------- elastica
def test_linear_formula():
    assert cantilever_tip_deflection_linear(0.01, L, EI) == pytest.approx(0.01 * L**3 / (3 * EI), rel=1e-15)


@pytest.mark.parametrize("P", [1e-6, 1e-5, 2e-5])
def test_elastica_matches_linear_at_small_load(P):
    d, _, _ = elastica_tip_load(P, L, EI)
    assert d == pytest.approx(cantilever_tip_deflection_linear(P, L, EI), rel=1e-6)


def test_elastica_small_load_1e4_second_order_term():
    # At P = 1e-4 N the geometric nonlinearity is already 2.86e-6 relative
    # (delta = delta_lin (1 - 4/35 a^2 + ...), a = P L^2 / EI), i.e. larger than 1e-6,
    # so compare with linear theory plus the leading correction.
    P = 1e-4
    d, s, th = elastica_tip_load(P, L, EI)
    lin = cantilever_tip_deflection_linear(P, L, EI)
    a = P * L**2 / EI
    assert d == pytest.approx(lin, rel=5e-6)
    assert d == pytest.approx(lin * (1 - 4.0 / 35.0 * a**2), rel=1e-8)
    # small-load limits: tip angle P L^2 / (2 EI) = a/2; shortening int w'^2/2 dy = a^2 L / 15
    assert th == pytest.approx(a / 2, rel=1e-5)
    assert s == pytest.approx(a**2 * L / 15.0, rel=1e-4)


def test_elastica_large_load_2p7_percent_short():
    P = 0.01
    d, s, th = elastica_tip_load(P, L, EI)
    lin = cantilever_tip_deflection_linear(P, L, EI)
    short = 100.0 * (1.0 - d / lin)
    assert abs(short - 2.7) < 0.1, short
    assert 0 < s < d and 0 < th < math.pi / 2


@pytest.mark.parametrize("P", [1e-4, 1e-3, 0.01, 0.1, 1.0])
def test_elastica_elliptic_vs_shooting(P):
    e = elastica_tip_load(P, L, EI, method="elliptic")
    sh = elastica_tip_load(P, L, EI, method="shooting")
    assert e[0] == pytest.approx(sh[0], rel=1e-9)
    assert e[1] == pytest.approx(sh[1], rel=1e-6)
    assert e[2] == pytest.approx(sh[2], rel=1e-9)


def test_elastica_sign_symmetry():
    d, s, th = elastica_tip_load(-0.01, L, EI)
    d2, s2, th2 = elastica_tip_load(0.01, L, EI)
    assert (d, s, th) == (-d2, s2, -th2)


# --------------------------------------------------------------------------- frequencies
def test_frequency_constants():
    bl = cantilever_beta_L(3)
    assert bl == pytest.approx([1.8751, 4.6941, 7.8548], abs=6e-5)
    assert np.all(np.abs(np.cos(bl) * np.cosh(bl) + 1.0) < 1e-9 * np.cosh(bl))


def test_cantilever_frequencies():
    f = cantilever_frequencies(L, EI, MU, n=3)
    ref = np.array([1.8751, 4.6941, 7.8548]) ** 2 / (2 * math.pi * L**2) * math.sqrt(EI / MU)
    assert f == pytest.approx(ref, rel=2e-5)
    assert f[0] == pytest.approx(7.048, abs=1e-3)
    assert len(cantilever_frequencies(L, EI, MU, n=6)) == 6


# --------------------------------------------------------------------------- knife contact
CASES = {
    # m [kg], c [N/m], k [N s/m], v0 [m/s]
    "under": (1e-3, 500.0, 0.5, 2.7),
    "critical": (1e-3, 500.0, 2.0 * math.sqrt(500.0 * 1e-3), 2.7),
    "over": (2.8e-5, 500.0, 0.5, 80.0),  # one element of the stalk, knife tip speed
}


def _ivp(m, c, k, v0, t_end):
    def rhs(t, y):
        x, v = y
        return [v, (c * (v0 * t - x) + k * (v0 - v)) / m]

    def ev(t, y):
        return c * (v0 * t - y[0]) + k * (v0 - y[1]) if t > 0 else 1.0

    ev.terminal = True
    ev.direction = -1
    return solve_ivp(rhs, (0, t_end), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15,
                     dense_output=True, events=ev)


@pytest.mark.parametrize("name", list(CASES))
def test_contact_closed_form_vs_ivp(name):
    m, c, k, v0 = CASES[name]
    r0 = knife_point_mass_contact(m, c, k, v0, [0.0])
    ts = r0["t_separation"]
    assert r0["regime"] == name
    sol = _ivp(m, c, k, v0, 3 * ts)
    assert sol.t_events[0].size == 1
    assert ts == pytest.approx(sol.t_events[0][0], rel=1e-6)
    t = np.linspace(0, ts, 801)[1:-1]
    r = knife_point_mass_contact(m, c, k, v0, t)
    x, v = sol.sol(t)
    f = c * (v0 * t - x) + k * (v0 - v)
    np.testing.assert_allclose(r["x"], x, rtol=1e-6, atol=1e-6 * np.abs(x).max())
    np.testing.assert_allclose(r["xdot"], v, rtol=1e-6, atol=1e-6 * np.abs(v).max())
    np.testing.assert_allclose(r["force"], f, rtol=1e-6, atol=1e-6 * np.abs(f).max())
    np.testing.assert_allclose(r["spring"] + r["damper"], r["force"], rtol=1e-14)


@pytest.mark.parametrize("name", list(CASES))
def test_contact_force_shape(name):
    m, c, k, v0 = CASES[name]
    ts = knife_point_mass_contact(m, c, k, v0, [0.0])["t_separation"]
    r = knife_point_mass_contact(m, c, k, v0, [0.0])
    assert r["force"][0] == pytest.approx(k * v0, rel=1e-12)  # damper-dominated jump
    t = np.linspace(0, ts, 20001)
    r = knife_point_mass_contact(m, c, k, v0, t)
    assert np.all(r["force"][:-1] > 0)  # pushes until separation
    assert abs(r["force"][-1]) < 1e-9 * k * v0
    neg = np.nonzero(r["damper"] < 0)[0]
    assert neg.size > 0 and t[neg[0]] < ts  # mass rebounds faster than the knife
    assert r["spring"][-1] > 0 and r["damper"][-1] == pytest.approx(-r["spring"][-1], rel=1e-6)
    # after separation: free flight, faster than the knife, no force
    r2 = knife_point_mass_contact(m, c, k, v0, [ts * 1.5, ts * 3])
    assert np.all(r2["force"] == 0) and not r2["in_contact"].any()
    assert r2["xdot"][0] > v0 and r2["xdot"][0] == r2["xdot"][1]


def test_contact_limits():
    m, c, v0 = 1e-3, 500.0, 1.0
    r = knife_point_mass_contact(m, c, 0.0, v0, [0.0])
    assert r["t_separation"] == pytest.approx(math.pi * math.sqrt(m / c), rel=1e-12)
    r = knife_point_mass_contact(m, 0.0, 0.1, v0, [0.0])
    assert math.isinf(r["t_separation"])


# --------------------------------------------------------------------------- rigid chain
def _chain(N):
    le = L / N
    k = np.full(N, EI / le)
    k[0] = 2 * EI / le
    return chain_linearised_frequencies(np.full(N, le), MU, k, 3)


def test_chain_single_rod():
    # one rod pinned at the ground with spring k: I_pivot = m l^2 / 3
    k = 0.08995
    f = chain_linearised_frequencies([L], MU, [k], 1)
    assert f[0] == pytest.approx(math.sqrt(k / (MU * L * L**2 / 3)) / (2 * math.pi), rel=1e-12)


def test_chain_converges_to_cantilever():
    fc = cantilever_frequencies(L, EI, MU, 3)
    Ns = [5, 10, 20, 40]
    errs = np.array([np.abs(_chain(N) / fc - 1) for N in Ns])
    assert np.all(np.diff(errs, axis=0) < 0)  # monotone
    rates = np.log2(errs[:-1] / errs[1:])
    # observed: f1 rates 1.980, 1.995, 1.999; f2 1.916, 1.980, 1.995 -> second order
    assert np.all(rates[-1] > 1.98)
    assert np.all(rates > 1.85)
    assert errs[-1, 0] < 3e-4 and errs[-1, 1] < 1.1e-3
