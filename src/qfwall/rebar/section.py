"""Fibre section of a circular bar (solid disc of diameter d).

Fibres are the points of a polar product quadrature of the disc: Gauss-Legendre in the
radius (weight r dr) times the uniform rule in the angle. With ``n_r >= 2`` and
``n_theta >= 3`` it integrates exactly the area pi R^2 and the second moments
``sum A_f y^2 = sum A_f z^2 = pi R^4 / 4`` (so the elastic fibre section has exactly the
bar's EI); more fibres only refine the spread of plasticity over the section.

Elastic terms that are not fibre-integrated: shear with the correction factor of a solid
circle (Cowper 1966) ``kappa = 6 (1 + nu) / (7 + 6 nu)``, torsion ``G J``, ``J = pi R^4/2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FibreSection:
    """Fibre coordinates ``y, z`` (m, local section axes e2, e3) and areas ``A`` (m^2)."""

    diameter: float
    y: np.ndarray
    z: np.ndarray
    A: np.ndarray

    @property
    def area(self) -> float:
        return float(np.pi * self.diameter**2 / 4.0)

    @property
    def I(self) -> float:  # noqa: E743 (second moment, the field's name)
        """Second moment of area pi d^4 / 64."""
        return float(np.pi * self.diameter**4 / 64.0)

    @property
    def J(self) -> float:
        """Polar moment pi d^4 / 32 (torsion constant of the solid circle)."""
        return float(np.pi * self.diameter**4 / 32.0)


def shear_factor_circle(nu: float) -> float:
    """Cowper's shear correction factor of a solid circular section, 6(1+nu)/(7+6nu)."""
    return 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)


def circular_section(diameter: float, n_r: int = 4, n_theta: int = 12) -> FibreSection:
    """Fibres of a disc (polar Gauss x uniform quadrature, see module docstring)."""
    if not (np.isfinite(diameter) and diameter > 0):
        raise ValueError(f"diameter = {diameter!r}: must be a finite number > 0 (m)")
    if int(n_r) != n_r or n_r < 2:
        raise ValueError(f"n_r = {n_r!r}: must be an integer >= 2 (exact second moments)")
    if int(n_theta) != n_theta or n_theta < 3:
        raise ValueError(f"n_theta = {n_theta!r}: must be an integer >= 3")
    R = 0.5 * diameter
    x, w = np.polynomial.legendre.leggauss(int(n_r))
    r = 0.5 * R * (x + 1.0)
    wr = 0.5 * R * w * r  # int_0^R f(r) r dr
    th = (np.arange(n_theta) + 0.5) * 2.0 * np.pi / n_theta
    rr, tt = np.meshgrid(r, th, indexing="ij")
    A = np.repeat(wr, n_theta) * (2.0 * np.pi / n_theta)
    return FibreSection(float(diameter), (rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel(),
                        A.ravel())


def truss_section(diameter: float) -> FibreSection:
    """A single fibre at the centroid carrying the whole area (bars: axial force only)."""
    if not (np.isfinite(diameter) and diameter > 0):
        raise ValueError(f"diameter = {diameter!r}: must be a finite number > 0 (m)")
    return FibreSection(float(diameter), np.zeros(1), np.zeros(1),
                        np.array([np.pi * diameter**2 / 4.0]))
