"""Biaxial failure envelope of the law (thesis §4.4.3, figure 4.14).

Plane stress (``sigma_zz`` and shear stresses zero), proportional in-plane stress
``(sigma_xx, sigma_yy) = s (cos a, sin a)``: the control is the conjugate strain
``u = eps : n`` along the stress direction ``n`` (rotated Mandel basis), the orthogonal
in-plane stress is held at zero. The failure point of a ray is the stress at the peak of
``s`` versus ``u``. The thesis applies the loads in stress and takes the last converged state;
the peak of the conjugate-strain-driven ray is that point without a diverging solver.
"""

from __future__ import annotations

import numpy as np

from qfwall.material.drivers import mixed_mandel
from qfwall.material.params import MaterialParams


def ray_basis(a: float) -> np.ndarray:
    """Orthogonal Mandel basis whose first vector is ``(cos a, sin a, 0, 0, 0, 0)``."""
    Q = np.eye(6)
    Q[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return Q


def biaxial_envelope(params: MaterialParams | np.ndarray, angles: np.ndarray, u_max: float,
                     steps: int) -> dict[str, np.ndarray]:
    """Peak stresses along proportional biaxial stress rays at ``angles`` (rad).

    ``u_max``: largest conjugate strain ``eps : n`` of each ray, reached in ``steps`` steps.
    Returns ``"angle"`` (m,), ``"sig_peak"`` and ``"eps_peak"`` (m, 2) (xx, yy components at
    the peak), and ``"reached"`` (m,): False where ``s`` still grows at ``u_max`` (those rows
    are NaN: increase ``u_max``).
    """
    angles = np.asarray(angles, dtype=float)
    if not (u_max > 0 and steps >= 2):
        raise ValueError(f"biaxial_envelope: u_max = {u_max!r} must be > 0 and steps = "
                         f"{steps!r} >= 2")
    t = np.linspace(0.0, u_max, steps + 1)[1:]
    m = angles.size
    sig = np.full((m, 2), np.nan)
    eps = np.full((m, 2), np.nan)
    reached = np.zeros(m, dtype=bool)
    mask = np.zeros(6, dtype=bool)
    mask[0] = True
    for k, a in enumerate(angles):
        u = np.zeros((steps, 6))
        u[:, 0] = t
        r = mixed_mandel(params, u, np.zeros((steps, 6)), mask, ray_basis(a))
        load = r["stress"][:, 0, 0] * np.cos(a) + r["stress"][:, 1, 1] * np.sin(a)
        i = int(np.argmax(load))
        if i < steps - 1:
            reached[k] = True
            sig[k] = [r["stress"][i, 0, 0], r["stress"][i, 1, 1]]
            eps[k] = [r["strain"][i, 0, 0], r["strain"][i, 1, 1]]
    return {"angle": angles, "sig_peak": sig, "eps_peak": eps, "reached": reached}
