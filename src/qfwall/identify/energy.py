"""Energy equivalences between the lattice specimen and one continuum element (thesis §5.2.1).

* ``eps0 = sqrt(2 E_E0 / (V_d E))`` (eq. 5.3-5.4): elastic-energy equivalence at the peak.
* ``B0 = 2 h_c S_d / (E_F0 - (h_c/h_d) E_E0)`` (eq. 5.5-5.6): fracture-energy equivalence,
  i.e. the crack-band formula ``B0 = 2h/(G_F - Y0 h)`` (eq. 4.63-4.64) with
  ``G_F = E_F0/S_d`` and ``Y0 = E_E0/V_d``.

``E_E0`` is read on an energy history (lattice or continuum) by :func:`peak_energies`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: rules for reading E_E0 on a tension history
E_E0_RULES = ("peak_stress", "peak_energy")


@dataclass(frozen=True)
class Specimen:
    """Geometry of the identification specimen (thesis: 0.1 x 0.1 x 1 m square, §5.2.1).

    ``length`` along the load (= ``h_d``, across the crack), ``width`` across it (the
    cracked section is ``S_d = width * thickness``)."""

    length: float = 0.1
    width: float = 0.1
    thickness: float = 1.0

    def __post_init__(self) -> None:
        for k in ("length", "width", "thickness"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"specimen.{k} = {v!r}: must be a finite length > 0 (m)")

    @property
    def V_d(self) -> float:
        return self.length * self.width * self.thickness

    @property
    def S_d(self) -> float:
        return self.width * self.thickness

    @property
    def h_d(self) -> float:
        return self.length


def peak_energies(stress: np.ndarray, E_E: np.ndarray, E_F: np.ndarray,
                  rule: str = "peak_stress") -> tuple[float, float, int]:
    """``(E_E0, E_F0, i0)`` of one tension history (arrays per step).

    ``E_F0`` = fracture energy at the last step (end of the test, eps = 3e-3: crack bridging
    keeps the lattice from failing completely, §5.2.1). ``E_E0`` (eq. 5.3, "the peak of
    elastic energy reached before the crack propagates"):

    * ``"peak_stress"``: ``E_E`` at the step of maximum stress. For the continuum law the
      stress peaks exactly at ``eps0`` where ``E_E = Y0 V``, so this rule is exact there.
    * ``"peak_energy"``: the largest ``E_E`` before the stress has fallen below half its
      peak (the thesis' dotted line of fig. 5.1; excludes the late regain of elastic energy
      by crack bridging).
    """
    stress = np.asarray(stress, dtype=float)
    E_E = np.asarray(E_E, dtype=float)
    E_F = np.asarray(E_F, dtype=float)
    if not (stress.shape == E_E.shape == E_F.shape) or stress.ndim != 1 or stress.size < 3:
        raise ValueError(f"peak_energies: stress, E_E, E_F must be 1D of equal length >= 3, "
                         f"got {stress.shape}, {E_E.shape}, {E_F.shape}")
    if rule not in E_E0_RULES:
        raise ValueError(f"E_E0 rule = {rule!r}: valid values are {', '.join(E_E0_RULES)}")
    ip = int(np.argmax(stress))
    if rule == "peak_stress":
        i0 = ip
    else:
        after = np.flatnonzero(stress[ip:] < 0.5 * stress[ip])
        end = ip + int(after[0]) if after.size else stress.size
        i0 = int(np.argmax(E_E[:end]))
    return float(E_E[i0]), float(E_F[-1]), i0


def eps0_from_energy(E_E0: np.ndarray | float, E: float, V_d: float) -> np.ndarray:
    """``eps0 = sqrt(2 E_E0 / (V_d E))`` (eq. 5.4)."""
    E_E0 = np.asarray(E_E0, dtype=float)
    if np.any(~(E_E0 > 0)):
        raise ValueError(f"E_E0 = {float(E_E0[~(E_E0 > 0)].ravel()[0])!r} J: must be > 0 "
                         "(no elastic energy peak found in the tension test)")
    if not E > 0 or not V_d > 0:
        raise ValueError(f"E = {E!r} Pa, V_d = {V_d!r} m^3: both must be > 0")
    return np.sqrt(2.0 * E_E0 / (V_d * E))


def B0_from_energies(E_E0: np.ndarray | float, E_F0: np.ndarray | float, spec: Specimen,
                     h_c: float) -> np.ndarray:
    """``B0 = 2 h_c S_d / (E_F0 - (h_c/h_d) E_E0)`` (eq. 5.6), m^3/J.

    Needs ``E_F0 > (h_c/h_d) E_E0`` (the crack-band limit ``G_F > Y0 h_c`` of eq. 4.64):
    otherwise ``ValueError`` naming the realization, ``h_c`` and the largest admissible size.
    """
    E_E0 = np.atleast_1d(np.asarray(E_E0, dtype=float))
    E_F0 = np.atleast_1d(np.asarray(E_F0, dtype=float))
    if not h_c > 0:
        raise ValueError(f"damage.h_c = {h_c!r} m: must be > 0")
    denom = E_F0 - (h_c / spec.h_d) * E_E0
    bad = np.flatnonzero(~(denom > 0))
    if bad.size:
        i = int(bad[0])
        h_max = float(spec.h_d * E_F0[i] / E_E0[i])
        raise ValueError(f"realization {i}: damage.h_c = {float(h_c)!r} m too large for "
                         f"E_F0 = {float(E_F0[i])!r} J, E_E0 = {float(E_E0[i])!r} J (eq. 5.6 "
                         f"needs h_c < h_d E_F0/E_E0 = {h_max!r} m)")
    return 2.0 * h_c * spec.S_d / denom


def G_F_from_energy(E_F0: np.ndarray | float, spec: Specimen) -> np.ndarray:
    """Fracture energy ``G_F = E_F0 / S_d`` (J/m^2), for per-element regularisation."""
    return np.asarray(E_F0, dtype=float) / spec.S_d
