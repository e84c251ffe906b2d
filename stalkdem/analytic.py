"""Closed-form reference solutions for the stalkdem test problems.

Everything here is pure numpy/scipy and in SI units (m, kg, s, N, rad, Hz).
These functions are the references that the simulation tests and the
speed-vs-error benchmarks compare against:

* :func:`cantilever_tip_deflection_linear` -- small-deflection beam theory.
* :func:`elastica_tip_load` -- exact large-deflection elastica of a clamped
  cantilever under a dead tip load perpendicular to the undeformed axis.
* :func:`cantilever_frequencies` -- Euler-Bernoulli clamped-free natural
  frequencies (characteristic equation solved numerically).
* :func:`knife_point_mass_contact` -- knife at constant speed hitting a free
  point mass through a spring-damper (REFERENCE.md, analytic case 1).
* :func:`chain_linearised_frequencies` -- exact linearised eigenfrequencies
  of a planar chain of rigid rods joined by rotational springs
  (REFERENCE.md, analytic case 3).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import integrate, linalg, optimize, special

__all__ = [
    "cantilever_tip_deflection_linear",
    "elastica_tip_load",
    "cantilever_beta_L",
    "cantilever_frequencies",
    "knife_point_mass_contact",
    "chain_linearised_frequencies",
]


# ---------------------------------------------------------------------------
# Static cantilever
# ---------------------------------------------------------------------------
def cantilever_tip_deflection_linear(P, L, EI):
    """Small-deflection tip deflection of a clamped cantilever, delta = P L^3 / (3 EI).

    P: tip load perpendicular to the axis [N]; L: length [m];
    EI: bending stiffness [N m^2]. Returns the transverse tip deflection [m].
    """
    return P * L**3 / (3.0 * EI)


def _elastica_elliptic(P, L, EI):
    """Elliptic-integral solution; see :func:`elastica_tip_load`."""
    alpha = L * math.sqrt(P / EI)  # dimensionless load, sqrt(P L^2 / EI)

    def parts(theta_L):
        s = math.sin(theta_L)
        m = 0.5 * (1.0 + s)  # k^2
        phi0 = math.asin(min(1.0, 1.0 / math.sqrt(1.0 + s)))
        return m, phi0

    def residual(theta_L):
        m, phi0 = parts(theta_L)
        return special.ellipk(m) - special.ellipkinc(phi0, m) - alpha

    # residual(0) = -alpha < 0, residual -> +inf as theta_L -> pi/2.
    hi = 0.5 * math.pi * (1.0 - 1e-15)
    while residual(hi) <= 0.0:  # pragma: no cover - only for absurd loads
        hi = 0.5 * (hi + 0.5 * math.pi)
        if hi >= 0.5 * math.pi:
            raise ValueError("load too large for the elliptic solution")
    theta_L = optimize.brentq(residual, 0.0, hi, xtol=1e-16, rtol=1e-15, maxiter=500)
    m, phi0 = parts(theta_L)
    root = math.sqrt(EI / P)
    # x (transverse, along the load) = L - 2 sqrt(EI/P) [E(k) - E(phi0, k)]
    # Written as an integral of a small integrand to avoid cancellation:
    # x = sqrt(EI/P) * int_{phi0}^{pi/2} (2 m sin^2 phi - 1) / sqrt(1 - m sin^2 phi) dphi
    dx = special.ellipe(m) - special.ellipeinc(phi0, m)
    delta_closed = L - 2.0 * root * dx
    if alpha < 0.3:
        # small loads: the closed form cancels; integrate the small integrand.
        val, _ = integrate.quad(
            lambda ph: (2.0 * m * math.sin(ph) ** 2 - 1.0) / math.sqrt(1.0 - m * math.sin(ph) ** 2),
            phi0,
            0.5 * math.pi,
            epsabs=0.0,
            epsrel=2e-14,
            limit=200,
        )
        delta = root * val
    else:
        delta = delta_closed
    # axial projection of the tip: y_L = EI theta'(0) / P = sqrt(2 EI sin(theta_L) / P)
    y_tip = math.sqrt(2.0 * EI * math.sin(theta_L) / P)
    shortening = L - y_tip
    if alpha < 0.3:
        # L - y_L = int (1 - cos theta) ds, also small: integrate directly, with
        # sin(theta) = 2 m sin^2 phi - 1, cos(theta) = 2 k sin(phi) sqrt(1 - m sin^2 phi),
        # ds = sqrt(EI/P) dphi / sqrt(1 - m sin^2 phi).
        k = math.sqrt(m)

        def f(ph):
            sp = math.sin(ph)
            q = math.sqrt(1.0 - m * sp * sp)
            sin_th = 2.0 * m * sp * sp - 1.0
            cos_th = 2.0 * k * sp * q
            return sin_th * sin_th / (1.0 + cos_th) / q  # (1 - cos) without cancellation

        val, _ = integrate.quad(f, phi0, 0.5 * math.pi, epsabs=0.0, epsrel=2e-14, limit=200)
        shortening = root * val
    return float(delta), float(shortening), float(theta_L)


def _elastica_shooting(P, L, EI, tol=1e-12):
    """Shooting solution of theta'' = -(P/EI) cos(theta), theta(0)=0, theta'(L)=0."""
    lam = P / EI

    def rhs(s, y):
        th, dth, x, yy = y
        return [dth, -lam * math.cos(th), math.sin(th), math.cos(th)]

    def shoot(kappa0):
        sol = integrate.solve_ivp(rhs, (0.0, L), [0.0, kappa0, 0.0, 0.0], method="DOP853",
                                  rtol=tol, atol=tol * 1e-3)
        return sol.y[:, -1]

    # theta'(0) = P y_L / EI lies in (0, P L / EI]; theta'(L) >= 0 at the upper end.
    # Walk down from it to the first sign change: that is the unbuckled, physical branch
    # (at large loads smaller kappa0 give pendulum-like solutions that also meet theta'(L)=0).
    kap_hi = lam * L
    kap_lo = 0.9 * kap_hi
    while shoot(kap_lo)[1] > 0.0:
        kap_hi, kap_lo = kap_lo, 0.9 * kap_lo
    kappa0 = optimize.brentq(lambda k0: shoot(k0)[1], kap_lo, kap_hi, xtol=1e-15 * kap_hi, rtol=1e-15)
    th, dth, x, yy = shoot(kappa0)
    return float(x), float(L - yy), float(th)


def elastica_tip_load(P, L, EI, method="elliptic"):
    """Exact large-deflection tip response of a clamped cantilever with a dead tip load.

    The load P [N] stays perpendicular to the *undeformed* axis (dead load);
    L [m] length, EI [N m^2] bending stiffness; inextensible, unshearable
    Euler elastica, EI theta'' = -P cos(theta), theta(0) = 0, theta'(L) = 0,
    theta measured from the undeformed axis.

    Returns ``(delta, shortening, theta_tip)``: transverse tip deflection in the
    load direction [m], axial shortening L - (axial tip coordinate) [m], and
    tip rotation angle [rad].

    ``method="elliptic"`` (default) uses the closed form with incomplete
    elliptic integrals (scipy.special), with the tip angle found to machine
    precision by brentq; ``method="shooting"`` integrates the ODE with DOP853
    (tolerance 1e-12) as an independent check (agrees to ~1e-14 up to
    P L^2 / EI = 50; it fails for far larger loads, where the elliptic form holds).
    """
    if P < 0:
        d, s, t = elastica_tip_load(-P, L, EI, method)
        return -d, s, -t
    if P == 0:
        return 0.0, 0.0, 0.0
    if method == "elliptic":
        return _elastica_elliptic(float(P), float(L), float(EI))
    if method == "shooting":
        return _elastica_shooting(float(P), float(L), float(EI))
    raise ValueError("method must be 'elliptic' or 'shooting'")


# ---------------------------------------------------------------------------
# Free vibration of the cantilever
# ---------------------------------------------------------------------------
def cantilever_beta_L(n=3):
    """First n roots beta_n L of the clamped-free equation cos(x) cosh(x) = -1.

    Solved with brentq on cos(x) + 1/cosh(x) = 0; root n lies in
    ((n-1) pi, n pi). Returns an array [-] (1.8751, 4.6941, 7.8548, ...).
    """
    roots = []
    for i in range(1, n + 1):
        f = lambda x: math.cos(x) + 1.0 / math.cosh(x)  # noqa: E731
        a, b = (i - 1) * math.pi, i * math.pi
        if i == 1:
            a = 1e-9
        roots.append(optimize.brentq(f, a, b, xtol=1e-15, rtol=1e-15))
    return np.array(roots)


def cantilever_frequencies(L, EI, mu, n=3):
    """First n natural frequencies [Hz] of a clamped-free Euler-Bernoulli beam.

    f_n = (beta_n L)^2 / (2 pi L^2) sqrt(EI / mu); L [m], EI [N m^2],
    mu mass per length [kg/m]. The beta_n L are the numerical roots of
    cos(bL) cosh(bL) = -1 (see :func:`cantilever_beta_L`).
    """
    bl = cantilever_beta_L(n)
    return bl**2 / (2.0 * math.pi * L**2) * math.sqrt(EI / mu)


# ---------------------------------------------------------------------------
# Knife hitting a free point mass (REFERENCE.md case 1)
# ---------------------------------------------------------------------------
def knife_point_mass_contact(m, c, k, v0, t):
    """Knife at constant speed v0 hitting a point mass m at rest through spring c and damper k.

    While in contact: m x'' = c (v0 t - x) + k (v0 - x'), x(0) = x'(0) = 0,
    with m [kg], c [N/m], k [N s/m] (already series-combined), v0 [m/s],
    t times [s] (array, t >= 0). With u = v0 t - x (penetration),
    m u'' + k u' + c u = 0, u(0) = 0, u'(0) = v0, and the force is
    F = c u + k u' = -m u''. F(0+) = k v0. Contact ends at the first t_s > 0
    where F returns to zero (the inflection of u); afterwards the mass moves
    freely at x'(t_s) > v0, so the knife never catches it again.

    Separation time, with sigma = k / (2m), w0^2 = c/m:
      under-damped  (w_d = sqrt(w0^2 - sigma^2)): t_s = 2 atan2(w_d, sigma) / w_d
      critical:                                  t_s = 2 / sigma
      over-damped   (g = sqrt(sigma^2 - w0^2)):   t_s = 2 atanh(g / sigma) / g
      (c = 0: t_s = inf; k = 0: t_s = pi / w0, half a period.)

    Returns a dict of arrays (same shape as t): ``x`` [m], ``xdot`` [m/s],
    ``force`` (total contact force on the mass, zero after separation) [N],
    ``spring`` c (v0 t - x) and ``damper`` k (v0 - xdot) [N] (both zero after
    separation), ``in_contact`` (bool), ``penetration`` u [m] (while in
    contact); and ``t_separation`` [s] (float) and ``regime``
    ("under", "critical", "over").
    """
    t = np.asarray(t, dtype=float)
    if m <= 0 or c < 0 or k < 0:
        raise ValueError("need m > 0, c >= 0, k >= 0")
    sigma = k / (2.0 * m)
    w0sq = c / m
    disc = w0sq - sigma * sigma
    scale = max(w0sq, sigma * sigma, 1e-300)
    if abs(disc) <= 1e-12 * scale:
        regime = "critical"
    elif disc > 0:
        regime = "under"
    else:
        regime = "over"

    def uv(tt):
        """Penetration u and its rate u' at times tt (contact phase formulas)."""
        tt = np.asarray(tt, dtype=float)
        if regime == "under":
            wd = math.sqrt(disc)
            e = np.exp(-sigma * tt)
            s, co = np.sin(wd * tt), np.cos(wd * tt)
            u = v0 * e * s / wd
            ud = v0 * e * (co - sigma * s / wd)
        elif regime == "critical":
            e = np.exp(-sigma * tt)
            u = v0 * tt * e
            ud = v0 * e * (1.0 - sigma * tt)
        else:
            g = math.sqrt(-disc)
            # e^{-sigma t} sinh(g t) and cosh, written without overflow
            ep = np.exp((g - sigma) * tt)
            em = np.exp(-(g + sigma) * tt)
            sh = 0.5 * (ep - em)
            ch = 0.5 * (ep + em)
            u = v0 * sh / g
            ud = v0 * (ch - sigma * sh / g)
        return u, ud

    # separation time
    if c == 0.0:
        ts = math.inf
    elif regime == "under":
        wd = math.sqrt(disc)
        ts = 2.0 * math.atan2(wd, sigma) / wd
    elif regime == "critical":
        ts = 2.0 / sigma
    else:
        g = math.sqrt(-disc)
        ts = 2.0 * math.atanh(g / sigma) / g

    tc = np.minimum(t, ts)
    u, ud = uv(tc)
    x = v0 * tc - u
    xdot = v0 - ud
    in_contact = t <= ts
    spring = np.where(in_contact, c * u, 0.0)
    damper = np.where(in_contact, k * ud, 0.0)
    if math.isfinite(ts):
        us, uds = uv(ts)
        xs, vs = v0 * ts - float(us), v0 - float(uds)
        after = ~in_contact
        x = np.where(after, xs + vs * (t - ts), x)
        xdot = np.where(after, vs, xdot)
    return {
        "x": x,
        "xdot": xdot,
        "force": spring + damper,
        "spring": spring,
        "damper": damper,
        "in_contact": in_contact,
        "penetration": np.where(in_contact, u, 0.0),
        "t_separation": float(ts),
        "regime": regime,
    }


# ---------------------------------------------------------------------------
# Planar chain of rigid rods with joint springs (REFERENCE.md case 3)
# ---------------------------------------------------------------------------
def chain_linearised_frequencies(lengths, mu, joint_stiffness, n=None):
    """Exact linearised eigenfrequencies [Hz] of a planar chain of rigid uniform rods.

    Rod i has length lengths[i] [m], mass mu*lengths[i] (mu [kg/m]) and
    rotational inertia m l^2 / 12 about its centre. The rods are pinned end to
    end, the lower end of rod 0 is pinned to the ground, and joint j carries a
    rotational spring joint_stiffness[j] [N m/rad] (j = 0: ground joint,
    j = i: between rod i-1 and rod i). The top end is free; no gravity.

    Coordinates are the absolute rod angles phi_i from the straight
    configuration. Linearised about it, the transverse position of the centre
    of rod i is sum_{j<i} l_j phi_j + l_i/2 phi_i, so
    M = sum_i m_i a_i a_i^T + diag(m_i l_i^2 / 12) and
    K = D^T diag(k) D with (D phi)_j = phi_j - phi_{j-1} (phi_{-1} = 0).
    K v = w^2 M v is solved with scipy.linalg.eigh.

    Returns the first n frequencies (all if n is None), ascending.
    """
    lengths = np.asarray(lengths, dtype=float)
    kj = np.asarray(joint_stiffness, dtype=float)
    N = lengths.size
    if kj.size != N:
        raise ValueError("need one joint stiffness per rod (joint 0 = ground)")
    masses = mu * lengths
    A = np.zeros((N, N))
    for i in range(N):
        A[i, :i] = lengths[:i]
        A[i, i] = 0.5 * lengths[i]
    M = (A.T * masses) @ A + np.diag(masses * lengths**2 / 12.0)
    D = np.eye(N) - np.eye(N, k=-1)
    K = D.T @ (kj[:, None] * D)
    w2 = linalg.eigh(K, M, eigvals_only=True)
    w2 = np.clip(w2, 0.0, None)
    f = np.sqrt(w2) / (2.0 * math.pi)
    return f if n is None else f[:n]
