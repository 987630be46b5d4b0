"""Crack-band regularisation of the softening parameter B0 (continuum spec §1, eq. 4.63-4.64)."""

from __future__ import annotations

import numpy as np


def B0_from_GF(G_F: float | np.ndarray, h: float | np.ndarray, E: float | np.ndarray,
               eps0: float | np.ndarray) -> np.ndarray:
    """``B0 = 2 h / (G_F - 1/2 E eps0^2 h)`` per cell (eq. 4.63-4.64), vectorised.

    ``G_F`` fracture energy (J/m^2), ``h`` element size (m), ``E`` (Pa), ``eps0`` (-); each may
    be a scalar or an array (broadcast together, e.g. one ``h`` and one ``eps0`` per cell).
    Needs ``G_F > Y0 h`` with ``Y0 = 1/2 E eps0^2``: otherwise ``ValueError`` naming the
    first offending element index, its ``h`` and the largest admissible size ``G_F / Y0``.
    """
    G_F, h, E, eps0 = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (G_F, h, E, eps0)))
    for name, x in (("G_F", G_F), ("h", h), ("E", E), ("eps0", eps0)):
        bad = np.flatnonzero(~(np.isfinite(x) & (x > 0)))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name} = {x.flat[i]!r} at element {i}: must be finite and > 0")
    Y0 = 0.5 * E * eps0**2
    denom = G_F - Y0 * h
    bad = np.flatnonzero(~(denom > 0))
    if bad.size:
        i = int(bad[0])
        h_max = G_F.flat[i] / Y0.flat[i]
        raise ValueError(
            f"element {i}: h = {h.flat[i]!r} m is too large for the crack band "
            f"(G_F = {G_F.flat[i]!r} J/m^2 <= Y0*h with Y0 = {Y0.flat[i]!r} J/m^3); "
            f"the largest admissible size is G_F/Y0 = {h_max!r} m "
            f"({bad.size} element(s) too large)"
        )
    return 2.0 * h / denom
