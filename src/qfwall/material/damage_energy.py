"""Damage dissipation of one step, ``Delta w_D = int Y dD`` along the step's strain path (Numba).

Spec §3 / eq. 4.62: ``w_D = sum 1/2 eps:C:eps dD`` by the trapezoid. One trapezoid per load
step, ``1/2 (Y_n + Y_{n+1})(D_{n+1} - D_n)``, is only first order along the path: a step that
takes a point from D ~ 0 to D ~ 1 (a crack snapping through under force control) weights the
whole jump by the end-of-step ``Y`` and overestimates ``int Y dD`` about 12 times (uniaxial,
spec §5 values). Steps with ``D_{n+1} - D_n > DELTA_D`` therefore integrate along the straight
strain path ``eps(s) = eps_n + s (eps_{n+1} - eps_n)``, ``s`` in [0, 1], with

* ``Y(s) = 1/2 eps(s):C:eps(s)``, exactly (a quadratic in ``s``);
* the irreversible damage ``D(s) = min(max(D(s-), D_tr(eps(s))), D_{n+1})`` (running max,
  capped by the committed ``D_{n+1} <= D_max``, so the increments add up to
  ``D_{n+1} - D_n`` exactly), ``D_tr`` of any of the three formulations;
* the onset of loading located (grid, then bisection): ``D(s)`` has a kink there;
* on ``[s_on, 1]``, ``m = 2 ceil(dD / (2 DELTA_M))`` sub-intervals taken in pairs: ``Y``
  exact, ``D`` the quadratic through the pair's three nodes (the trapezoid of the spec,
  refined and made 4th order where ``D(s)`` is smooth, Simpson-like); a pair whose value
  leaves the bounds ``[0, max(Y) dD]`` of the exact integral falls back to its two
  trapezoids, so ``w_D`` never decreases;
* if ``D_tr`` exceeds ``D_{n+1}`` at a node before the end (``D_tr`` not monotone on the
  step: ``D_{n+1}`` only sees the end point), the integral stops at that second kink.

Measured (tests/material/test_damage_energy.py; uniaxial stress, one step 0 -> 1e-3,
D = 0.99955): relative error 5e-5 against the analytic ``int Y dD`` (1 trapezoid: +1070 %).
Limit: a coarse step whose ``D_tr`` rises and falls between grid nodes is not resolved (the
benchmark's "sliding" steps: ~20 % total error left, from +120 %). ``D_{n+1}``, stress and
tangent do not depend on it.
"""

from __future__ import annotations

import math

import numba

from qfwall.material import jitcache  # noqa: F401  (cache stamp over this package: first)
from qfwall.material.spectral import FASTMATH, eigvals

#: eq. 4.58 prints k0/K <I1(C:eps)>_-; the spec reads the mean stress: <tr sig~>_- / (3 K)
#: (the one definition; ``qfwall.material.kernel`` re-exports it)
DISSIPATION_TRACE_FACTOR = 3.0
#: steps whose damage increment exceeds DELTA_D get the path integral (the others keep one
#: trapezoid); accuracy vs cost measured by ``benchmarks/kernel.py``
DELTA_D = 2e-2
#: damage increment per sub-interval of the path integral: m = 2 ceil(dD / (2 DELTA_M))
DELTA_M = 5e-2
#: most sub-intervals per step (reached only for dD > M_MAX * DELTA_D, i.e. never)
M_MAX = 200
#: bisection steps locating a kink of D(s) (loading onset, early cap) to 2^-N of a sub-interval
N_BISECT = 6
#: D_tr(eps_n) >= D_n - ONSET_TOL: the step continues loading from s = 0 (no bisection)
ONSET_TOL = 1e-12


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def damage_trial(v, E, lam, G2, eps0, B0, k0, form) -> float:
    """Trial damage ``D_tr = 1 - (Y0/Ybar) exp(-(B0/kappa)(Ybar - Y0))`` of the strain ``v``
    (Mandel; spec §1, eq. 4.53-4.61) from the principal values only (no projectors: no tangent
    needed). Not clamped: negative below the threshold (``-inf`` for ``Ybar <= 0``), so that
    ``D_tr - D_n`` changes sign where loading starts, also from a virgin state."""
    e1, e2, e3 = eigvals(v)
    p1 = max(e1, 0.0)
    p2 = max(e2, 0.0)
    p3 = max(e3, 0.0)
    eps_eq = math.sqrt(p1 * p1 + p2 * p2 + p3 * p3)
    tr = v[0] + v[1] + v[2]
    kappa = 1.0
    if form == 1 and tr < 0.0:  # dissipation, eq. 4.58: k0 <tr sig~>_- / (F 3K/3), tr sig~ = 3K tr
        eps_eq += k0 * (3.0 / DISSIPATION_TRACE_FACTOR) * tr
    elif form == 2 and k0 != 0.0:  # consolidation, eq. 4.59-4.61
        s1 = lam * tr + G2 * e1
        s2 = lam * tr + G2 * e2
        s3 = lam * tr + G2 * e3
        nst2 = s1 * s1 + s2 * s2 + s3 * s3
        if nst2 > 0.0:
            n1 = min(s1, 0.0)
            n2 = min(s2, 0.0)
            n3 = min(s3, 0.0)
            kappa = 1.0 + k0 * math.sqrt((n1 * n1 + n2 * n2 + n3 * n3) / nst2)
    Y0 = 0.5 * E * eps0 * eps0
    Ybar = 0.5 * E * eps0 * eps_eq
    if Ybar <= 0.0:
        return -math.inf
    return 1.0 - (Y0 / Ybar) * math.exp(-(B0 / kappa) * (Ybar - Y0))


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _D_at(sn, p, col, eps, v, mat, s) -> float:
    """``D_tr`` at ``eps(s) = eps_n + s (eps - eps_n)``, ``eps_n = sn[p, col:col+6]``
    (``v``: scratch, ``mat = (E, lam, 2G, eps0, B0, k0, form)``)."""
    for a in range(6):
        ea = sn[p, col + a]
        v[a] = ea + s * (eps[a] - ea)
    return damage_trial(v, mat[0], mat[1], mat[2], mat[3], mat[4], mat[5], mat[6])


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _crossing(sn, p, col, eps, v, mat, lo, hi, g_lo, g_hi, level, strict) -> float:
    """Where ``D_tr(eps(s))`` first exceeds ``level`` in ``[lo, hi]`` (``> level`` if
    ``strict`` else ``>= level``; false at ``lo``, true at ``hi``): N_BISECT halvings, then
    linear interpolation of ``D_tr - level`` in the last bracket when both ends are known
    and finite (``g_lo``, ``g_hi``: ``D_tr`` at the ends, NaN if unknown)."""
    for _ in range(N_BISECT):
        mid = 0.5 * (lo + hi)
        g = _D_at(sn, p, col, eps, v, mat, mid)
        if g > level or (not strict and g >= level):
            hi = mid
            g_hi = g
        else:
            lo = mid
            g_lo = g
    a = level - g_lo
    d = g_hi - g_lo
    if math.isfinite(a) and math.isfinite(d) and d > 0.0 and 0.0 <= a <= d:
        return lo + (hi - lo) * (a / d)
    return 0.5 * (lo + hi)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _pairs(sn, p, col, eps, v, mat, D_n, D, Yn, b, c, s_a, s_b, m, g_first):
    """``int Y dD`` on ``[s_a, s_b]`` (D from ``D_n`` to ``D``) by ``m/2`` pairs of
    sub-intervals: ``Y(s) = Yn + b s + c s^2`` exact, ``D`` the quadratic through the pair's
    three nodes (Simpson-type, 4th order where D(s) is smooth). A pair whose value leaves the
    bounds of the exact integral, ``[0, max(Y) dD]`` (``Y`` is convex), is replaced by its two
    trapezoids. ``g_first``: ``D_tr`` at the first node if already known, else NaN.
    Returns ``(w, s_hit)``: the first node before ``s_b`` where ``D_tr >= D`` (the
    running max reached the committed damage early: a kink), or -1."""
    h = (s_b - s_a) / m
    w = 0.0
    s_hit = -1.0
    Dm = D_n
    Ym = Yn + s_a * (b + s_a * c)
    for j in range(m // 2):
        s0 = s_a + (2 * j + 1) * h
        g = g_first if j == 0 and g_first == g_first else _D_at(sn, p, col, eps, v, mat, s0)
        if g >= D and s_hit < 0.0:
            s_hit = s0
        D0 = min(max(Dm, g), D)
        if j < m // 2 - 1:
            s1 = s0 + h
            g = _D_at(sn, p, col, eps, v, mat, s1)
            if g >= D and s_hit < 0.0:
                s_hit = s1
            D1 = min(max(D0, g), D)
        else:
            s1 = s_b
            D1 = D
        Y1 = Yn + s1 * (b + s1 * c)
        Y0 = Yn + s0 * (b + s0 * c)
        dY0 = b + 2.0 * c * s0
        wp = (Y0 + c * h * h / 3.0) * (D1 - Dm) + (2.0 * h / 3.0) * dY0 * (D1 - 2.0 * D0 + Dm)
        if not (0.0 <= wp <= max(Ym, Y1) * (D1 - Dm)):
            wp = 0.5 * (Ym + Y0) * (D0 - Dm) + 0.5 * (Y0 + Y1) * (D1 - D0)
        w += wp
        Dm = D1
        Ym = Y1
    return w, s_hit


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def damage_work(sn, p, col, eps, D_n, D, Yn, Yc, E, lam, G2, eps0, B0, k0, form, v) -> float:
    """``int Y dD`` over the step from ``eps_n = sn[p, col:col+6]`` (damage ``D_n``, ``Yn``)
    to ``eps`` (``D``, ``Yc``) along the straight strain path (eq. 4.62, spec §3, refined: see
    the module docstring). ``m = 2 ceil(dD/(2 DELTA_M))`` sub-intervals (at most ``M_MAX``);
    ``v`` is (6,) scratch."""
    dD = D - D_n
    if not dD > 0.0:
        return 0.5 * (Yn + Yc) * dD
    mf = math.ceil(0.5 * dD / DELTA_M)
    m = M_MAX if mf >= M_MAX // 2 else 2 * max(int(mf), 1)
    mat = (E, lam, G2, eps0, B0, k0, form)
    # Y(s) = Yn + s b + s^2 c, a:C:b = lam tr(a) tr(b) + 2G a.b
    tr_n = sn[p, col] + sn[p, col + 1] + sn[p, col + 2]
    tr_d = eps[0] + eps[1] + eps[2] - tr_n
    nd = 0.0
    dd = 0.0
    for a in range(6):
        da = eps[a] - sn[p, col + a]
        nd += sn[p, col + a] * da
        dd += da * da
    b = lam * tr_n * tr_d + G2 * nd
    c = 0.5 * (lam * tr_d * tr_d + G2 * dd)
    # onset s_on (a kink of D(s)): first node of the uniform grid where D_tr > D_n, then
    # bisection in the interval before it; s_on = 0 when the step continues a loading step
    # (D_tr(eps_n) = D_n to round-off and D_tr > D_n at the first node)
    inv_m = 1.0 / m
    k = 1
    g = math.nan  # D_tr at node k (unknown at s = 1)
    g_prev = math.nan  # D_tr at node k - 1
    while k < m:
        g = _D_at(sn, p, col, eps, v, mat, k * inv_m)
        if g > D_n:
            break
        g_prev = g
        k += 1
    s_on = 0.0
    g_first = g  # D_tr at the first node of the grid on [0, 1]: reused
    if k == 1:
        g_prev = _D_at(sn, p, col, eps, v, mat, 0.0)
    if k > 1 or g_prev < D_n - ONSET_TOL:
        s_on = _crossing(sn, p, col, eps, v, mat, (k - 1) * inv_m, k * inv_m, g_prev, g, D_n,
                         True)
        g_first = math.nan
    w, s_hit = _pairs(sn, p, col, eps, v, mat, D_n, D, Yn, b, c, s_on, 1.0, m, g_first)
    if s_hit >= 0.0:
        # D_tr rose above D_{n+1} inside the step and fell back (D_{n+1} only sees the end):
        # D(s) is capped from s_sat on, integrate up to that kink
        h = (1.0 - s_on) / m
        s_sat = _crossing(sn, p, col, eps, v, mat, max(s_hit - h, s_on), s_hit, math.nan,
                          math.nan, D, False)
        w, s_hit = _pairs(sn, p, col, eps, v, mat, D_n, D, Yn, b, c, s_on, s_sat, m, math.nan)
    return w
