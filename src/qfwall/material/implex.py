"""IMPL-EX integration of the continuum law (Oliver, Huespe & Cante 2008, CMAME 197:1865).

The implicit update of :mod:`qfwall.material.kernel` makes the stress a nonlinear,
non-smooth function of the strain; on the wall, Newton's iterations spend most of their
time at the residual floor of snapping cracks. IMPL-EX splits one load step in two:

1. **Extrapolated stress** (this module, :func:`update`): the internal variables that make
   the law nonlinear are frozen at values extrapolated from the last committed steps,
   ``D~ = D_n + rho (D_n - D_{n-1})`` (``rho`` = ratio of the new to the last increment of
   the load factor; 0 across a reversal), ``theta~ = theta_n`` of the committed state
   and the friction return factor ``c~ = 1 - rho (1 - c_n)`` (``s = c s_trial``, eq.
   4.75-4.80; ``c_n`` that of the last implicit update: ``1 - c`` grows with the step). The
   stress is then *linear* in the strain (eq. 4.37, 4.53, 4.66-4.67 with those values)::

       sig~ = (1 - D~) C:eps + vol(sf_tr) + c~ dev(sf_tr),
       sf_tr = sf_n + theta~ C:(D~ eps - eps_f_n)

   and its tangent is isotropic and symmetric positive definite for ``D~ < 1``:
   bulk ``K (1 - D~ + theta~ D~)``, shear ``G (1 - D~ + c~ theta~ D~)``. Equilibrium with
   ``sig~`` is a linear problem: one solve per step, no convergence failure.
2. **Implicit update** at the equilibrium strain, with the kernel itself: ``D``, ``I_max``,
   ``eps_f``, ``sig_f``, ``eps_f'p``, ``w_D``, ``w_mu`` of the law (spec §1-§3). These are
   what is committed and extrapolated next; the committed stress is ``sig~`` (the one in
   equilibrium), so ``w_ext`` integrates ``sig~`` and the work of the loads equals the
   stress work.

The error is that of the extrapolation, not a tolerance: the curve converges to the
implicit one as the load increment shrinks (tests/material/test_implex.py: second order with
rho = 1, first with rho = 0; tests/fem/test_implex_bar.py). On the RC wall it is not usable at
affordable steps (README, session 10): with lagged damage a crack front advances about one
cell per step, with linear extrapolation the cells that snapped are extrapolated to D ~ 1 and
the wall runs away. Written by hand: no library offers IMPL-EX for a user law.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qfwall.material import jitcache  # noqa: F401  (cache stamp over this package: first)
from qfwall.material import layout as L
from qfwall.material.damage_energy import DELTA_D
from qfwall.material.kernel import closure_floor_of, sigmoid
from qfwall.material.kernel import update as kernel_update
from qfwall.material.spectral import FASTMATH

#: columns of the extrapolated-variable array ``ex`` (points, 3)
EX_D, EX_THETA, EX_C = 0, 1, 2
NEX = 3
#: largest ratio of the new to the last load increment used to extrapolate the damage
RHO_MAX = 4.0

_EF = L.EPS_F.start
_SF = L.SIG_F.start
_S = L.SIG.start
_E = L.EPS.start


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _return_factor(sn, snew, pr, p, d) -> float:
    """Friction return factor ``c = |s| / |s_trial|`` (<= 1; 1 without sliding) of the
    implicit update ``sn -> snew`` of point ``p``, rebuilt from the two states:
    ``sf_trial = sf_n + theta C:(eps_f - eps_f_n)`` with the theta of the update (eq. 4.70)
    and the return ``s = c s_trial`` that keeps the trace (spec §2). ``d``: scratch (6,)."""
    if pr[p, L.P_CLOSURE] == 0.0 or pr[p, L.P_FRICTION] == 0.0:
        return 1.0
    slid = False
    for a in range(6):
        if snew[p, L.EPS_FP.start + a] != sn[p, L.EPS_FP.start + a]:
            slid = True
    if not slid:  # no return in this update
        return 1.0
    E = pr[p, L.P_E]
    nu = pr[p, L.P_NU]
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    G2 = E / (1.0 + nu)
    x = snew[p, _EF] + snew[p, _EF + 1] + snew[p, _EF + 2]
    r = max(snew[p, L.I_MAX], closure_floor_of(pr, p) * pr[p, L.P_EPS0])
    theta = sigmoid(-pr[p, L.P_ALPHA0] * x / r)
    tr_d = 0.0
    for a in range(3):
        tr_d += snew[p, _EF + a] - sn[p, _EF + a]
    for a in range(6):
        d[a] = sn[p, _SF + a] + theta * G2 * (snew[p, _EF + a] - sn[p, _EF + a])
    for a in range(3):
        d[a] += theta * lam * tr_d
    ptr = (d[0] + d[1] + d[2]) / 3.0
    pnew = (snew[p, _SF] + snew[p, _SF + 1] + snew[p, _SF + 2]) / 3.0
    nt = 0.0
    nn = 0.0
    for a in range(6):
        vt = d[a] - (ptr if a < 3 else 0.0)
        vn = snew[p, _SF + a] - (pnew if a < 3 else 0.0)
        nt += vt * vt
        nn += vn * vn
    if nt <= 0.0 or nn >= nt:
        return 1.0
    return math.sqrt(nn / nt)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _extrapolate(state, D_prev, c_prev, props, rho, ex):  # pragma: no cover - numba
    for p in range(state.shape[0]):
        Dn = state[p, L.D]
        D = Dn + rho * (Dn - D_prev[p])
        ex[p, EX_D] = min(max(D, Dn), props[p, L.P_DMAX])
        if props[p, L.P_CLOSURE] == 0.0:
            ex[p, EX_THETA] = 0.0
        else:
            x = state[p, _EF] + state[p, _EF + 1] + state[p, _EF + 2]
            r = max(state[p, L.I_MAX], closure_floor_of(props, p) * props[p, L.P_EPS0])
            ex[p, EX_THETA] = sigmoid(-props[p, L.P_ALPHA0] * x / r)
        ex[p, EX_C] = min(max(1.0 - rho * (1.0 - c_prev[p]), 0.0), 1.0)


def extrapolate(state: np.ndarray, D_prev: np.ndarray, c_prev: np.ndarray,
                props: np.ndarray, rho: float) -> np.ndarray:
    """Extrapolated variables ``ex`` (points, 3) of a step: ``D~ = D_n + rho (D_n -
    D_prev)`` within ``[D_n, D_max]`` (irreversible; ``rho`` in ``[0, RHO_MAX]``), the
    ``theta`` of the committed state (eq. 4.70) and the return factor ``1 - rho (1 -
    c_prev)`` within [0, 1] (``c_prev``: that of the last implicit update)."""
    if not 0.0 <= rho <= RHO_MAX:
        raise ValueError(f"IMPL-EX: rho = {rho!r}: valid is 0 <= rho <= {RHO_MAX}")
    ex = np.empty((state.shape[0], NEX))
    _extrapolate(state, D_prev, c_prev, props, float(rho), ex)
    return ex


def step_ratio(lam_prev: float | None, lam_n: float | None, lam: float) -> float:
    """``rho`` of a step ``lam_n -> lam`` after ``lam_prev -> lam_n``: the ratio of the
    increments, 0 when the load reverses or nothing came before (None), at most RHO_MAX."""
    if lam_prev is None or lam_n is None:
        return 0.0
    d_old, d_new = lam_n - lam_prev, lam - lam_n
    if d_old == 0.0 or d_old * d_new <= 0.0:
        return 0.0
    return min(d_new / d_old, RHO_MAX)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _extrapolated(eps, state_n, props, ex, status, sig, tangent, lame, state_new,
                  c_new):  # pragma: no cover - numba
    """Step 1 at the points the kernel updated (``state_new``: their implicit state): the
    extrapolated stress into ``sig``, its isotropic tangent into ``tangent`` and ``lame``,
    the return factors of the implicit update into ``c_new``."""
    st = np.empty(6)
    sf = np.empty(6)
    tmp = np.empty(6)
    for p in range(eps.shape[0]):
        if status[p] != L.OK:  # (the kernel set NaN stress and tangent, state_new = state_n)
            lame[p, 0] = np.nan
            lame[p, 1] = np.nan
            c_new[p] = 1.0
            continue
        c_new[p] = _return_factor(state_n, state_new, props, p, tmp)
        E = props[p, L.P_E]
        nu = props[p, L.P_NU]
        lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        G2 = E / (1.0 + nu)
        Kb = E / (3.0 * (1.0 - 2.0 * nu))
        D = ex[p, EX_D]
        th = ex[p, EX_THETA]
        cr = ex[p, EX_C]
        tr = eps[p, 0] + eps[p, 1] + eps[p, 2]
        for a in range(6):
            st[a] = G2 * eps[p, a] + (lam * tr if a < 3 else 0.0)
        fK = 1.0 - D
        fG = 1.0 - D
        if props[p, L.P_CLOSURE] == 0.0:
            for a in range(6):
                sf[a] = 0.0
        elif D == 0.0 and state_n[p, L.D] == 0.0:  # never damaged: no crack (as the kernel)
            for a in range(6):
                sf[a] = state_n[p, _SF + a]
        else:
            for a in range(6):
                tmp[a] = D * eps[p, a] - state_n[p, _EF + a]
            trd = tmp[0] + tmp[1] + tmp[2]
            for a in range(6):
                sf[a] = state_n[p, _SF + a] + th * (G2 * tmp[a] + (lam * trd if a < 3 else 0.0))
            m = (sf[0] + sf[1] + sf[2]) / 3.0
            for a in range(6):
                sf[a] = cr * (sf[a] - (m if a < 3 else 0.0)) + (m if a < 3 else 0.0)
            fK += th * D
            fG += cr * th * D
        for a in range(6):
            sig[p, a] = (1.0 - D) * st[a] + sf[a]
        mu = fG * 0.5 * G2
        lame[p, 1] = mu
        lame[p, 0] = fK * Kb - 2.0 * mu / 3.0
        for i in range(6):
            for j in range(6):
                tangent[p, i, j] = ((2.0 * mu if i == j else 0.0)
                                    + (lame[p, 0] if (i < 3 and j < 3) else 0.0))
        # committed stress and external work: those of the equilibrium (sig~)
        dw = 0.0
        for a in range(6):
            dw += 0.5 * (state_n[p, _S + a] + sig[p, a]) * (eps[p, a] - state_n[p, _E + a])
            state_new[p, _S + a] = sig[p, a]
        state_new[p, L.W_EXT] = state_n[p, L.W_EXT] + dw


def update(eps: np.ndarray, state_n: np.ndarray, props: np.ndarray, ex: np.ndarray,
           sig: np.ndarray, tangent: np.ndarray, lame: np.ndarray, state_new: np.ndarray,
           c_new: np.ndarray, status: np.ndarray, delta_D: float = DELTA_D) -> int:
    """IMPL-EX update of ``n`` points (see the module docstring): step 2 is the law's kernel
    (:func:`qfwall.material.kernel.update`, its failure handling included), step 1 follows.

    Inputs: eps (n,6) Mandel strain, state_n (n,NSTATE) committed, props (n,NPROPS),
    ex (n,3) extrapolated ``D~, theta~, c~`` (:func:`extrapolate`). Outputs: sig (n,6) the
    extrapolated stress, tangent (n,6,6) its isotropic tangent, lame (n,2) the tangent's
    Lame coefficients ``(lambda, mu)``, state_new (n,NSTATE) the implicit state with ``sig~``
    and its ``w_ext``, c_new (n,) the implicit return factors, status (n,). Returns the
    number of failed points (NaN stress).
    """
    nfail = kernel_update(eps, state_n, props, sig, tangent, state_new, status, delta_D)
    _extrapolated(eps, state_n, props, ex, status, sig, tangent, lame, state_new, c_new)
    return nfail
