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


def secant_of_trial(trial: np.ndarray, props: np.ndarray) -> np.ndarray:
    """Secant tangents (points, 6, 6) of trial states ``trial`` with ``props``."""
    from qfwall.material.kernel import theta_of_state

    theta = np.zeros(trial.shape[0])
    theta_of_state(trial, props, theta)
    out = np.empty((trial.shape[0], 6, 6))
    secant_tangent(trial, props, theta, out)
    return out
