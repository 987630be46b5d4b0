"""The quadrature-point kernel of the continuum law (continuum spec §1-§4), in Numba.

One call updates ``n`` points: damage (eq. 4.53-4.61), progressive closure (eq. 4.65-4.70),
friction on closed cracks (eq. 4.75-4.80), energies (spec §3) and the closed-form consistent
tangent (spec §4). Options beyond the spec (props ``P_CLOSURE_FLOOR``, ``P_OPEN_CAP``; see
:class:`qfwall.material.params.MaterialParams`): the floor of the closure reference and the
mirrored friction cone on open cracks (eq. 4.75-4.80 extended), both for a sigma(eps)
continuous at tr sigma_f = 0. Pure: the committed state is read only; the caller commits
``state_new`` when its load step converges (like MGIS's s0/s1).

Mandel notation ``[xx, yy, zz, sqrt2 yz, sqrt2 xz, sqrt2 xy]`` everywhere, so ``a:b = a.b``
and ``tangent[p, i, j] = dsig_i / deps_j`` is the Mandel matrix of the 4th-order tangent.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qfwall.material import jitcache  # noqa: F401  (cache stamp over this package: first)
from qfwall.material import layout as L
from qfwall.material.damage_energy import DELTA_D, DISSIPATION_TRACE_FACTOR, damage_work
from qfwall.material.spectral import (
    FASTMATH,
    eigvals,
    negative_part_iso,
    positive_part,
    square,
)

#: spec floor of the closure reference r = max(I_max, R_FLOOR * eps0) (spec §2); used where
#: the props column P_CLOSURE_FLOOR is 0 (zero-initialised props arrays)
R_FLOOR = 1e-3
#: smallest theta used to divide in the sliding strain (eq. 4.80); theta > 0 in exact arithmetic
THETA_TINY = 1e-300

_D = L.D
_IMAX = L.I_MAX
_EF = L.EPS_F.start
_SF = L.SIG_F.start
_EFP = L.EPS_FP.start
_S = L.SIG.start
_E = L.EPS.start
_WEXT = L.W_EXT
_WD = L.W_D
_WMU = L.W_MU


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sigmoid(z: float) -> float:
    """``1/(1+exp(-z))`` without overflow."""
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    ez = math.exp(z)
    return ez / (1.0 + ez)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def closure_theta(tr_eps_f: float, I_max: float, eps0: float, alpha0: float,
                  floor: float = R_FLOOR) -> float:
    """Closure function ``theta = 1 - 1/(1 + exp(-alpha0 tr eps_f / r))`` (eq. 4.70), stable,
    ``r = max(I_max, floor * eps0)``."""
    r = max(I_max, floor * eps0)
    return sigmoid(-alpha0 * tr_eps_f / r)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def closure_floor_of(props, p) -> float:
    """The r floor (units of eps0) of point ``p``: props column, 0 meaning the spec's R_FLOOR."""
    f = props[p, L.P_CLOSURE_FLOOR]
    return f if f > 0.0 else R_FLOOR


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def theta_of_state(state, props, out):
    """``out[p]`` = theta of committed states (0 where closure is off: no recovery)."""
    for p in range(state.shape[0]):
        if props[p, L.P_CLOSURE] == 0.0:
            out[p] = 0.0
        else:
            tr = state[p, _EF] + state[p, _EF + 1] + state[p, _EF + 2]
            out[p] = closure_theta(tr, state[p, _IMAX], props[p, L.P_EPS0], props[p, L.P_ALPHA0],
                                   closure_floor_of(props, p))


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _apply_C(lam, G2, v, out):
    """``out = C : v`` for isotropic C in Mandel: ``lam tr(v) 1 + 2G v``."""
    t = lam * (v[0] + v[1] + v[2])
    for a in range(6):
        out[a] = G2 * v[a]
    for a in range(3):
        out[a] += t


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _point(p, eps_all, sn, pr, sig, K, snew, eps, st, e2, ep, dD, tmp, sm, dk, ef, sf, efp_inc,
           dth, dCef, delta_D):
    """Update point ``p`` of the 2D/3D arrays. ``eps`` to ``dCef`` are 1D scratch of
    shape (6,): no array view is created per point (their reference counting costs as much
    as the law itself). ``delta_D``: damage increment above which w_D is integrated along
    the step's path (:mod:`qfwall.material.damage_energy`). Returns OK or FAILED."""
    for a in range(6):
        eps[a] = eps_all[p, a]
    E = pr[p, L.P_E]
    nu = pr[p, L.P_NU]
    eps0 = pr[p, L.P_EPS0]
    B0 = pr[p, L.P_B0]
    k0 = pr[p, L.P_K0]
    alpha0 = pr[p, L.P_ALPHA0]
    mu0 = pr[p, L.P_MU0]
    D_max = pr[p, L.P_DMAX]
    form = int(pr[p, L.P_FORMULATION])
    closure = pr[p, L.P_CLOSURE] != 0.0
    friction = pr[p, L.P_FRICTION] != 0.0
    open_cap = pr[p, L.P_OPEN_CAP] != 0.0
    r_floor = closure_floor_of(pr, p) * eps0
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    G2 = E / (1.0 + nu)
    Kb = E / (3.0 * (1.0 - 2.0 * nu))
    Y0 = 0.5 * E * eps0 * eps0

    _apply_C(lam, G2, eps, st)
    for a in range(6):
        dD[a] = 0.0

    # --- damage (eq. 4.53-4.61) -----------------------------------------------------
    tr_eps = eps[0] + eps[1] + eps[2]
    tr_st = 3.0 * Kb * tr_eps
    D_n = sn[p, _D]
    # Cheap exact shortcut: eps_eq <= |<eps>_+| <= |eps| and D_tr grows with Ybar and falls
    # with kappa >= 1, so if the bound (|eps|, kappa = 1) cannot load, nothing is loading and
    # neither the principal values nor kappa are needed (D = D_n, dD/deps = 0).
    nf2 = 0.0
    for a in range(6):
        nf2 += eps[a] * eps[a]
    Y_ub = 0.5 * E * eps0 * math.sqrt(nf2)
    maybe = Y_ub > Y0
    if maybe and D_n > 0.0:
        maybe = 1.0 - (Y0 / Y_ub) * math.exp(-B0 * (Y_ub - Y0)) > D_n
    npos = 0.0
    eps_eq = 0.0
    kappa = 1.0
    ratio = 0.0
    nneg = 0.0
    nst = 0.0
    if maybe:
        e1, e2v, e3 = eigvals(eps)
        square(eps, e2)
        npos2 = positive_part(eps, e2, e1, e2v, e3, 1.0, ep)
        npos = math.sqrt(npos2)
        eps_eq = npos
        if form == 1 and tr_st < 0.0:  # dissipation, eq. 4.58 (mean-stress reading)
            eps_eq += k0 * tr_st / (DISSIPATION_TRACE_FACTOR * Kb)
        if form == 2 and k0 != 0.0:  # consolidation, eq. 4.59-4.61
            nst2 = 0.0
            for a in range(6):
                nst2 += st[a] * st[a]
            if nst2 > 0.0:
                s1 = lam * tr_eps + G2 * e1  # principal effective stresses (same order as eps)
                s2 = lam * tr_eps + G2 * e2v
                s3 = lam * tr_eps + G2 * e3
                # <sig~>_- by projectors: sig~ = lam tr 1 + 2G eps is a polynomial of eps
                nneg2 = negative_part_iso(eps, e2, e1, e2v, e3, st, s1, s2, s3, sm)
                nneg = math.sqrt(nneg2)
                nst = math.sqrt(nst2)
                ratio = nneg / nst
                kappa = 1.0 + k0 * ratio
    Ybar = 0.5 * E * eps0 * eps_eq
    D = D_n
    if maybe and Ybar > Y0:
        ex = math.exp(-(B0 / kappa) * (Ybar - Y0))
        D_tr = 1.0 - (Y0 / Ybar) * ex
        if D_tr > D_n:  # loading
            if D_tr >= D_max:
                D = D_max
            else:
                D = D_tr
                dD_dY = (Y0 / Ybar) * ex * (1.0 / Ybar + B0 / kappa)
                c_eq = dD_dY * 0.5 * E * eps0
                # d eps_eq / d eps
                inv = 1.0 / npos
                for a in range(6):
                    dD[a] = c_eq * ep[a] * inv
                if form == 1 and tr_st < 0.0:
                    c_tr = c_eq * k0 * 3.0 / DISSIPATION_TRACE_FACTOR
                    for a in range(3):
                        dD[a] += c_tr
                if form == 2 and nneg > 0.0:
                    dD_dk = -(Y0 / Ybar) * ex * (B0 / (kappa * kappa)) * (Ybar - Y0)
                    # d kappa / d sig~ = k0 (<sig~>_-/(|<sig~>_-| |sig~|) - ratio sig~/|sig~|^2)
                    for a in range(6):
                        tmp[a] = k0 * (sm[a] / (nneg * nst) - ratio * st[a] / (nst * nst))
                    _apply_C(lam, G2, tmp, dk)  # chain through sig~ = C:eps (C symmetric)
                    for a in range(6):
                        dD[a] += dD_dk * dk[a]

    # --- cracks: closure (eq. 4.65-4.70) and friction (eq. 4.75-4.80) -----------------
    # The tangent is assembled once as
    #   K = cC C + a1 sig~ (x) dD + a2 dCef (x) dth + s_tr (x) dc + 1 (x) g
    # matrix part (1-D) C - sig~ (x) dD; closure adds T = theta D C + theta sig~ (x) dD
    # + dCef (x) dth (d sig_f_trial / d eps); a radial return replaces T by
    # cr T + s_tr (x) dc + (1 - cr)/3 1 (x) dp (closed forms below).
    cC = 1.0 - D
    a1 = -1.0
    a2 = 0.0
    slid = False
    for a in range(6):
        ef[a] = D * eps[a]
        dth[a] = 0.0
        dCef[a] = 0.0
    x = D * tr_eps
    I_max = max(sn[p, _IMAX], x)
    dwmu = 0.0
    for a in range(6):
        sf[a] = 0.0
        efp_inc[a] = 0.0
    if closure and D == 0.0 and D_n == 0.0:  # never damaged: no cracks, nothing to close
        for a in range(6):
            sf[a] = sn[p, _SF + a]
    elif closure:
        r = max(I_max, r_floor)
        theta = sigmoid(-alpha0 * x / r)
        # d theta / d eps: zero when r = x (new maximum, ratio fixed at 1)
        if r != x:
            c = -theta * (1.0 - theta) * alpha0 / r
            for a in range(6):
                dth[a] = c * tr_eps * dD[a]
            for a in range(3):
                dth[a] += c * D
        for a in range(6):
            tmp[a] = ef[a] - sn[p, _EF + a]
        _apply_C(lam, G2, tmp, dCef)  # C : (eps_f - eps_f_n)
        for a in range(6):
            sf[a] = sn[p, _SF + a] + theta * dCef[a]
        ptr = sf[0] + sf[1] + sf[2]
        cr = 1.0
        # Cone q <= mu0 |ptr|: closed cracks (ptr < 0, spec); open ones only with open_cap
        # (mirrored cone, beyond the spec: q -> 0 from both sides, sigma continuous at ptr = 0)
        sgn = 1.0 if ptr >= 0.0 else -1.0
        if friction and (ptr < 0.0 or open_cap):
            ps3 = ptr / 3.0
            for a in range(6):
                tmp[a] = sf[a]
            for a in range(3):
                tmp[a] -= ps3  # s_trial
            ns2 = 0.0
            for a in range(6):
                ns2 += tmp[a] * tmp[a]
            q = math.sqrt(0.5 * ns2)
            if q > sgn * mu0 * ptr:  # outside the Drucker-Prager cone: deviatoric radial return
                slid = True
                cr = sgn * mu0 * ptr / q
                th_div = max(theta, THETA_TINY)
                for a in range(6):
                    s_new = cr * tmp[a]
                    efp_inc[a] = (tmp[a] - s_new) / (G2 * th_div)
                    dwmu += s_new * efp_inc[a]
                    sf[a] = s_new
                for a in range(3):
                    sf[a] += ps3
                # dp = 1.T = theta D (3 lam + 2G) 1 + theta tr(sig~) dD + tr(dCef) dth
                # dq = s.T / (2q) = (theta D 2G s + theta (s.sig~) dD + (s.dCef) dth) / (2q)
                # dc = mu0 (sgn dp / q - |ptr| dq / q^2) (d|ptr| = sgn dp); g = (1 - cr)/3 dp
                # (dk holds dc)
                trst = st[0] + st[1] + st[2]
                trdc = dCef[0] + dCef[1] + dCef[2]
                s_st = 0.0
                s_dc = 0.0
                for a in range(6):
                    s_st += tmp[a] * st[a]
                    s_dc += tmp[a] * dCef[a]
                c3 = theta * D * (3.0 * lam + G2)
                smu = sgn * mu0
                for j in range(6):
                    dpj = theta * trst * dD[j] + trdc * dth[j] + (c3 if j < 3 else 0.0)
                    dqj = (theta * D * G2 * tmp[j] + theta * s_st * dD[j] + s_dc * dth[j]) / (2 * q)
                    dk[j] = smu * dpj / q - smu * ptr * dqj / (q * q)
                    e2[j] = (1.0 - cr) / 3.0 * dpj  # g (e2 no longer needed)
        cC += cr * theta * D
        a1 += cr * theta
        a2 = cr
    for a in range(6):  # sf = 0 without closure
        sig[p, a] = (1.0 - D) * st[a] + sf[a]
    for i in range(6):
        ai = a1 * st[i]
        bi = a2 * dCef[i]
        for j in range(6):
            K[p, i, j] = ai * dD[j] + bi * dth[j]
        K[p, i, i] += cC * G2
    for i in range(3):
        for j in range(3):
            K[p, i, j] += cC * lam
    if slid:
        for i in range(6):
            for j in range(6):
                K[p, i, j] += tmp[i] * dk[j] + (e2[j] if i < 3 else 0.0)

    # --- state and energies (spec §3) ----------------------------------------------
    # Y = 1/2 eps:C:eps = 1/2 (lam tr^2 + 2G eps.eps)
    dwext = 0.0
    trn = sn[p, _E] + sn[p, _E + 1] + sn[p, _E + 2]
    en2 = 0.0
    for a in range(6):
        dwext += 0.5 * (sn[p, _S + a] + sig[p, a]) * (eps[a] - sn[p, _E + a])
        en2 += sn[p, _E + a] * sn[p, _E + a]
    Yn = 0.5 * (lam * trn * trn + G2 * en2)
    Yc = 0.5 * (lam * tr_eps * tr_eps + G2 * nf2)
    snew[p, _D] = D
    snew[p, _IMAX] = I_max
    for a in range(6):
        snew[p, _EF + a] = ef[a]
        snew[p, _SF + a] = sf[a]
        snew[p, _EFP + a] = sn[p, _EFP + a] + efp_inc[a]
        snew[p, _S + a] = sig[p, a]
        snew[p, _E + a] = eps[a]
    snew[p, _WEXT] = sn[p, _WEXT] + dwext
    # int Y dD along the step's strain path (eq. 4.62): one trapezoid (spec §3) when the
    # increment is at most delta_D, else the refined path integral (damage_energy; tmp free)
    dwD = 0.5 * (Yn + Yc) * (D - D_n)
    if D - D_n > delta_D:
        dwD = damage_work(sn, p, _E, eps, D_n, D, Yn, Yc, E, lam, G2, eps0, B0, k0, form, tmp)
    snew[p, _WD] = sn[p, _WD] + dwD
    snew[p, _WMU] = sn[p, _WMU] + dwmu

    # any NaN/inf makes the sum non-finite
    acc = 0.0
    for a in range(6):
        acc += sig[p, a]
        for b in range(6):
            acc += K[p, a, b]
    for c in range(snew.shape[1]):
        acc += snew[p, c]
    ok = math.isfinite(acc)
    return L.OK if ok else L.FAILED


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _update(eps, state_n, props, sig, tangent, state_new, status, delta_D):  # pragma: no cover
    """Compiled body of :func:`update` (``delta_D`` always a runtime float: one specialisation)."""
    n = eps.shape[0]
    e_l = np.empty(6)
    st = np.empty(6)
    e2 = np.empty(6)
    ep = np.empty(6)
    dD = np.empty(6)
    tmp = np.empty(6)
    sm = np.empty(6)
    dk = np.empty(6)
    ef = np.empty(6)
    sf = np.empty(6)
    efp_inc = np.empty(6)
    dth = np.empty(6)
    dCef = np.empty(6)
    nfail = 0
    for p in range(n):
        good = True
        for a in range(6):
            if not math.isfinite(eps[p, a]):
                good = False
        if good:
            st_p = _point(p, eps, state_n, props, sig, tangent, state_new, e_l, st, e2, ep, dD,
                          tmp, sm, dk, ef, sf, efp_inc, dth, dCef, delta_D)
            good = st_p == L.OK
        if good:
            status[p] = L.OK
        else:
            status[p] = L.FAILED
            nfail += 1
            for a in range(6):
                sig[p, a] = np.nan
                for b in range(6):
                    tangent[p, a, b] = np.nan
            for c in range(state_n.shape[1]):
                state_new[p, c] = state_n[p, c]
    return nfail


def update(eps, state_n, props, sig, tangent, state_new, status, delta_D: float = DELTA_D) -> int:
    """Update ``n`` points (continuum spec §1-§4).

    eps (n,6) total strain at end of step, Mandel; state_n (n,NSTATE) committed state (read
    only); props (n,NPROPS) per-point properties (layout.P_*); outputs: sig (n,6) Mandel stress,
    tangent (n,6,6) consistent tangent in Mandel, tangent[p,i,j] = dsig_i/deps_j (row-major,
    non-symmetric), state_new (n,NSTATE) trial state, status (n,) int32 (layout.OK/FAILED).
    ``delta_D``: damage increment above which the step's ``int Y dD`` is integrated along its
    strain path (default ``damage_energy.DELTA_D``; ``inf``: one trapezoid per step, the
    spec's first-order formula). Only ``w_D`` depends on it.
    Returns the number of failed points. A failed point (non-finite input or result) gets NaN
    stress and tangent and ``state_new = state_n``: never NaN without FAILED.
    """
    # A Python wrapper, not a default argument of the jitted function: an omitted argument
    # compiles a second specialisation with delta_D a constant, and under fastmath its
    # tangent can differ from the runtime-float one in the last bits.
    return _update(eps, state_n, props, sig, tangent, state_new, status, float(delta_D))
