"""Shared definitions of the peer benchmarks (problems 1 and 2).

Imported both by the PyElastica peer (project Python) and by the YADE script
(which runs under Debian's /usr/bin/python3 with numpy 1.24 / scipy 1.10), so
it only uses numpy and scipy and loads ``stalkdem/analytic.py`` by file path
(without importing the ``stalkdem`` package and whatever its ``__init__``
pulls in).

Problems (SI units, gravity off, stalk along +y, clamped at y = 0, load in +z):

* ``static``       -- problem 1: dead tip load P = 0.01 N perpendicular to the axis,
                      reference = exact elastica (stalkdem.analytic.elastica_tip_load).
* ``static_small`` -- problem 1, small load P = 1e-4 N (elastica; equals
                      P L^3 / (3 EI) to 2.9e-6 relative).
* ``vibration``    -- problem 2: free vibration released from the static shape
                      under a small tip load (1e-4 N); f1 and f2 from the tip
                      signal vs the analytic cantilever frequencies.
"""

from __future__ import annotations

import importlib.util
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))

# ---------------------------------------------------------------- physical data
L = 0.3  # m
EI = 1.7991e-3  # N m^2
MU = 1.4e-3  # kg/m
RADIUS = 2e-3  # m, outer radius; a solid circular section is assumed for E, A, rho
AREA = math.pi * RADIUS**2
I_AREA = math.pi * RADIUS**4 / 4.0
E_MOD = EI / I_AREA  # 1.4317e8 Pa
RHO = MU / AREA  # 111.4 kg/m^3
POISSON = 0.5  # stated choice (PyElastica's default for soft rods); G = E / (2 (1 + nu))
G_MOD = E_MOD / (2.0 * (1.0 + POISSON))
EA = E_MOD * AREA
GJ = G_MOD * 2.0 * I_AREA

LOADS = {"static": 0.01, "static_small": 1e-4, "vibration": 1e-4}
ALIASES = {"1": "static", "p1": "static", "2": "vibration", "p2": "vibration",
           "static_large": "static", "vib": "vibration", "free_vibration": "vibration"}
SAFETY = 0.9  # dt = SAFETY * (largest stable dt found by the stability search)
ELEMENTS_SWEEP = (5, 10, 20, 40, 80, 160, 320)


def canonical_problem(problem):
    p = str(problem).strip().lower()
    p = ALIASES.get(p, p)
    if p not in LOADS:
        raise ValueError(f"unknown problem {problem!r}; use static, static_small or vibration")
    return p


def _load_analytic():
    path = os.path.join(REPO, "stalkdem", "analytic.py")
    spec = importlib.util.spec_from_file_location("_stalkdem_analytic_ref", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


analytic = _load_analytic()


def references(problem):
    """Reference values of one problem, as a dict."""
    p = canonical_problem(problem)
    P = LOADS[p]
    if p.startswith("static"):
        d, s, th = analytic.elastica_tip_load(P, L, EI)
        return {"load": P, "tip_deflection": d, "axial_shortening": s, "tip_rotation": th,
                "tip_deflection_linear": analytic.cantilever_tip_deflection_linear(P, L, EI)}
    f = analytic.cantilever_frequencies(L, EI, MU, 3)
    return {"initial_tip_load": P, "f1": float(f[0]), "f2": float(f[1]), "f3": float(f[2])}


# ---------------------------------------------------------------- signal analysis
def _fft_peak(t, x, f_lo, f_hi, pad=16):
    """Frequency of the largest Hann-windowed FFT peak in [f_lo, f_hi] (parabolic on log |X|)."""
    n = len(x)
    dt = (t[-1] - t[0]) / (n - 1)
    w = np.hanning(n)
    nfft = int(2 ** math.ceil(math.log2(n * pad)))
    X = np.abs(np.fft.rfft((x - x.mean()) * w, nfft))
    f = np.fft.rfftfreq(nfft, dt)
    sel = np.nonzero((f >= f_lo) & (f <= f_hi))[0]
    if sel.size < 3:
        return float("nan")
    i = sel[np.argmax(X[sel])]
    if 0 < i < len(X) - 1 and X[i - 1] > 0 and X[i + 1] > 0:
        a, b, c = np.log(X[i - 1]), np.log(X[i]), np.log(X[i + 1])
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den != 0 else 0.0
    else:
        shift = 0.0
    return float(f[i] + shift * (f[1] - f[0]))


def measure_frequencies(t, x, f_expected, n_fit=3):
    """Natural frequencies [Hz] in a free-vibration signal x(t).

    FFT (Hann window, zero padding, parabolic peak interpolation) near each
    expected frequency gives starting values; they are then refined by a
    variable-projection least-squares fit of
    x = c0 + sum_i (a_i cos 2 pi f_i t + b_i sin 2 pi f_i t) over the f_i.
    Returns (f_fft, f_fit, relative rms residual of the fit).
    """
    from scipy.optimize import least_squares

    t = np.asarray(t, float)
    x = np.asarray(x, float)
    t = t - t[0]
    fe = list(f_expected)[:n_fit]
    f_fft = np.array([_fft_peak(t, x, 0.6 * f, 1.4 * f) for f in fe])
    f0 = np.where(np.isfinite(f_fft), f_fft, fe)

    def basis(fr):
        cols = [np.ones_like(t)]
        for fi in fr:
            cols += [np.cos(2 * math.pi * fi * t), np.sin(2 * math.pi * fi * t)]
        return np.stack(cols, axis=1)

    def resid(fr):
        B = basis(fr)
        coef, *_ = np.linalg.lstsq(B, x, rcond=None)
        return B @ coef - x

    sol = least_squares(resid, f0, x_scale=f0, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    rel = float(np.sqrt(np.mean(sol.fun**2)) / (np.std(x) + 1e-300))
    return f_fft, sol.x, rel


def rel_err(value, ref):
    return float(value / ref - 1.0)


def static_errors(tip, shortening, rotation, ref):
    """Relative errors of a relaxed static shape against the problem's references."""
    return {"error_tip": rel_err(tip, ref["tip_deflection"]),
            "error_shortening": rel_err(shortening, ref["axial_shortening"]),
            "error_rotation": rel_err(rotation, ref["tip_rotation"]),
            "error_tip_vs_linear": rel_err(tip, ref["tip_deflection_linear"])}


def bisect_stable_dt(is_stable, dt_guess, rel_tol=2e-3, max_iter=40):
    """Largest dt for which ``is_stable(dt)`` is True, by bracketing and bisection.

    Starts from ``dt_guess`` and moves by factors of 2 until it brackets the
    limit, then bisects (geometric mean) to a relative width ``rel_tol``.
    Returns (dt_stable, number_of_trials).
    """
    trials = 0
    lo, hi = None, None
    dt = dt_guess
    while lo is None or hi is None:
        trials += 1
        if is_stable(dt):
            lo = dt
            if hi is None:
                dt *= 2.0
        else:
            hi = dt
            if lo is None:
                dt *= 0.5
        if trials > max_iter:
            raise RuntimeError("could not bracket the stability limit")
    while hi / lo - 1.0 > rel_tol:
        mid = math.sqrt(lo * hi)
        trials += 1
        if is_stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, trials
