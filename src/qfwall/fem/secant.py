"""Secant (damaged-elastic) tangent of the damage law, for a robust fixed-point iteration.

At a damaged point the Newton matrix is replaced by the secant operator of the trial state

    C_s = (1 - D + theta D) C                       (eq. 4.37 with sigma_f = theta D C eps)

i.e. the undamaged-matrix stiffness ``(1 - D) C`` (eq. 4.53) plus the closed-crack stiffness
``theta D C`` of progressive closure (eq. 4.65-4.70; ``theta`` from the trial crack strain,
``qfwall.material.kernel.theta_of_state``, 0 where closure is off). Friction sliding and
the damage-evolution terms (``sig~ (x) dD``) are left out on purpose: ``C_s`` is symmetric
positive definite for ``D < 1``, so the iteration ``C_s du = -R`` cannot flip-flop between
loading and unloading the way the consistent (indefinite) tangent does under force control;
it converges linearly to the same equilibrium (the residual is the exact one).

Closing cracks (``secant_bulk = "closure"``, the default): the crack stress is incremental,
so its volumetric slope is ``3K (theta + (x - x_n) dtheta/dx)`` (``x = tr eps_f``), up to ~5x
``theta`` where a crack closes within the step; the bulk factor then takes that slope
(:func:`_closure_bulk`), the shear factor stays ``1 - D + theta D``. Measured on the wall
(h = 0.15): with ``theta`` alone ``I - C_s^-1 K`` had eigenvalues down to -3.9 at the crack
snaps, so the fixed point needed 60-130 iterations there.
"""

from __future__ import annotations

import numba
import numpy as np

from qfwall.material import layout as L
from qfwall.material.kernel import closure_floor_of, theta_of_state

TANGENTS = ("consistent", "secant", "auto", "implex")
#: bulk factor of the secant matrix: theta (1 - D + theta D) or the closing-crack slope
SECANT_BULK = ("closure", "theta")


@numba.njit(cache=True)
def isotropic_tangent(lam, mu, tangent):  # pragma: no cover - numba
    """``tangent[p] = lam 1 (x) 1 + 2 mu I`` (Mandel) for every point."""
    for p in range(lam.shape[0]):
        for i in range(6):
            for j in range(6):
                tangent[p, i, j] = ((2.0 * mu[p] if i == j else 0.0)
                                    + (lam[p] if (i < 3 and j < 3) else 0.0))


@numba.njit(cache=True)
def _closure_bulk(trial, state, props, theta, p):  # pragma: no cover - numba
    """Bulk factor ``theta + max(0, (x - x_n) dtheta/dx)`` of the closing crack of point p.

    The crack stress is incremental, ``sig_f = sig_f_n + theta C (eps_f - eps_f_n)``
    (eq. 4.66-4.67), with ``theta`` of the trial ``x = tr eps_f`` (eq. 4.70). Its volumetric
    slope is ``3K (theta + (x - x_n) dtheta/dx)``, ``dtheta/dx = -theta (1 - theta) alpha0 / r``
    (0 when ``r = x``: a new maximum fixes the ratio): for a closing crack (``x < x_n``) the
    second term stiffens it, up to several times ``theta``. The secant matrix keeps the
    larger of the two (never softer than ``theta``: symmetric positive definite)."""
    th = theta[p]
    x = trial[p, L.EPS_F.start] + trial[p, L.EPS_F.start + 1] + trial[p, L.EPS_F.start + 2]
    x_n = state[p, L.EPS_F.start] + state[p, L.EPS_F.start + 1] + state[p, L.EPS_F.start + 2]
    r = max(trial[p, L.I_MAX], closure_floor_of(props, p) * props[p, L.P_EPS0])
    if r == x or r <= 0.0:
        return th
    extra = (x - x_n) * (-th * (1.0 - th) * props[p, L.P_ALPHA0] / r)
    return th + max(extra, 0.0)


@numba.njit(cache=True)
def secant_lame(trial, state, props, theta, elastic, closure_bulk, lam, mu):  # pragma: no cover
    """Lame coefficients of the secant operator per point (elastic points: the elastic ones),
    for the scalar-coefficient secant form of :class:`qfwall.fem.system.System`:
    shear ``mu = (1 - D + theta D) G``; bulk ``K (1 - D + theta_K D)`` with ``theta_K = theta``
    or, with ``closure_bulk``, the closing-crack slope of :func:`_closure_bulk`;
    ``lam = K_s - 2 mu / 3``."""
    for p in range(trial.shape[0]):
        E = props[p, L.P_E]
        nu = props[p, L.P_NU]
        fG = 1.0
        fK = 1.0
        if not elastic[p]:
            D = trial[p, L.D]
            fG = 1.0 - D + theta[p] * D
            fK = fG
            if closure_bulk and props[p, L.P_CLOSURE] != 0.0 and D > 0.0:
                fK = 1.0 - D + _closure_bulk(trial, state, props, theta, p) * D
        mu[p] = fG * E / (2.0 * (1.0 + nu))
        lam[p] = fK * E / (3.0 * (1.0 - 2.0 * nu)) - 2.0 * mu[p] / 3.0


def secant_lame_of_trial(trial: np.ndarray, props: np.ndarray, elastic: np.ndarray,
                         lam: np.ndarray, mu: np.ndarray,
                         state: np.ndarray | None = None) -> None:
    """Fill ``lam``, ``mu`` (points,) with the secant Lame coefficients of the trial states;
    with the committed ``state`` of the step, the closing-crack bulk factor is used."""
    theta = np.zeros(trial.shape[0])
    theta_of_state(trial, props, theta)
    theta[elastic] = 0.0
    secant_lame(trial, trial if state is None else state, props, theta, elastic,
                state is not None, lam, mu)


def secant_of_trial(trial: np.ndarray, props: np.ndarray,
                    state: np.ndarray | None = None) -> np.ndarray:
    """Secant tangents (points, 6, 6) of trial states ``trial`` with ``props`` (the same
    operator as :func:`secant_lame_of_trial`, all points damageable)."""
    n = trial.shape[0]
    lam, mu = np.empty(n), np.empty(n)
    secant_lame_of_trial(trial, props, np.zeros(n, dtype=np.bool_), lam, mu, state)
    out = np.empty((n, 6, 6))
    isotropic_tangent(lam, mu, out)
    return out


class Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of the secant fixed point.

    The secant iteration ``x_{k+1} = x_k + f_k`` with ``f_k = -C_s^{-1} R(x_k)`` (the
    Newton increment with the secant or any stale matrix) is a fixed point ``x = g(x)``.
    With the last ``m`` differences ``dX_i = x_{i+1} - x_i``, ``dF_i = f_{i+1} - f_i``::

        gamma = argmin || f_k - dF gamma ||        (least squares on the free rows)
        x_{k+1} = x_k + f_k - (dX + dF) gamma

    i.e. the affine combination of the ``g(x_i) = x_i + f_i`` with the smallest combined
    increment: for a linear problem and a fixed matrix it is GMRES preconditioned by that
    matrix, for the damage fixed point it usually turns linear convergence superlinear.
    Constraints that every ``g(x_i)`` satisfies (Dirichlet rows after the first iteration,
    the indirect-control equation, which is linear) hold for the combination too (the
    weights sum to 1), so ``x`` may carry the load factor as its last entry (excluded from
    the least squares). Vector operations only; two small reductions per iteration (MPI).
    """

    def __init__(self, depth: int, comm, free: np.ndarray):
        if depth < 1:
            raise ValueError(f"solver.anderson_depth = {depth}: give >= 1")
        self.depth = depth
        self.comm = comm
        self.free = free  # bool mask of the least-squares rows (len(x) - 1 entries + lambda)
        self.reset()

    def reset(self) -> None:
        self.dX: list[np.ndarray] = []
        self.dF: list[np.ndarray] = []
        self._x: np.ndarray | None = None
        self._f: np.ndarray | None = None

    def __call__(self, x: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The accelerated increment for iterate ``x`` with plain increment ``f``."""
        if self._x is not None:
            self.dX.append(x - self._x)
            self.dF.append(f - self._f)
            if len(self.dX) > self.depth:
                self.dX.pop(0)
                self.dF.pop(0)
        self._x, self._f = x.copy(), f.copy()
        if not self.dF:
            return f
        F = np.stack(self.dF, axis=1)
        Ff = F[self.free]
        G = self.comm.allreduce(Ff.T @ Ff)
        h = self.comm.allreduce(Ff.T @ f[self.free])
        # normal equations (m <= ~10), scaled; drop the oldest column while ill-conditioned
        while True:
            d = np.sqrt(np.maximum(np.diag(G), 1e-300))
            Gs = G / np.outer(d, d)
            if G.shape[0] == 1 or np.linalg.cond(Gs) < 1e10:
                break
            G, h = G[1:, 1:], h[1:]
            self.dX.pop(0)
            self.dF.pop(0)
            F = F[:, 1:]
        gamma = np.linalg.solve(Gs + 1e-14 * np.eye(G.shape[0]), h / d) / d
        return f - (np.stack(self.dX, axis=1) + F) @ gamma
