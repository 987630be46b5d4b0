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
"""

from __future__ import annotations

import numba
import numpy as np

from qfwall.material import layout as L

TANGENTS = ("consistent", "secant", "auto")


@numba.njit(cache=True)
def secant_tangent(trial, props, theta, tangent):  # pragma: no cover - numba
    """``tangent[p] = (1 - D + theta D) C(E, nu)`` (Mandel, isotropic) for every point."""
    for p in range(trial.shape[0]):
        E = props[p, L.P_E]
        nu = props[p, L.P_NU]
        D = trial[p, L.D]
        f = 1.0 - D + theta[p] * D
        lam = f * E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        two_g = f * E / (1.0 + nu)
        for i in range(6):
            for j in range(6):
                tangent[p, i, j] = ((two_g if i == j else 0.0)
                                    + (lam if (i < 3 and j < 3) else 0.0))


@numba.njit(cache=True)
def secant_lame(trial, props, theta, elastic, lam, mu):  # pragma: no cover - numba
    """Lame coefficients of ``(1 - D + theta D) C(E, nu)`` per point (elastic points: f = 1),
    for the scalar-coefficient secant form of :class:`qfwall.fem.system.System`."""
    for p in range(trial.shape[0]):
        E = props[p, L.P_E]
        nu = props[p, L.P_NU]
        f = 1.0
        if not elastic[p]:
            D = trial[p, L.D]
            f = 1.0 - D + theta[p] * D
        lam[p] = f * E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        mu[p] = f * E / (2.0 * (1.0 + nu))


def secant_lame_of_trial(trial: np.ndarray, props: np.ndarray, elastic: np.ndarray,
                         lam: np.ndarray, mu: np.ndarray) -> None:
    """Fill ``lam``, ``mu`` (points,) with the secant Lame coefficients of the trial states."""
    from qfwall.material.kernel import theta_of_state

    theta = np.zeros(trial.shape[0])
    theta_of_state(trial, props, theta)
    theta[elastic] = 0.0
    secant_lame(trial, props, theta, elastic, lam, mu)


def secant_of_trial(trial: np.ndarray, props: np.ndarray) -> np.ndarray:
    """Secant tangents (points, 6, 6) of trial states ``trial`` with ``props``."""
    from qfwall.material.kernel import theta_of_state

    theta = np.zeros(trial.shape[0])
    theta_of_state(trial, props, theta)
    out = np.empty((trial.shape[0], 6, 6))
    secant_tangent(trial, props, theta, out)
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
