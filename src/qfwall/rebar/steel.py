"""Steel of the rebars: 1D elastoplasticity with linear isotropic hardening.

Thesis ch. 5 §3.2: "modèle plastique à écrouissage isotrope, dont les paramètres
correspondent directement aux propriétés du matériau (tab. 5.2b)", failure strain 10 %.

Law (per fibre, small strain, tension positive)::

    sigma = E (eps - eps_p)
    f = |sigma| - (fy + H p) <= 0,   d eps_p = dp sign(sigma),  dp >= 0
    H = E Et / (E - Et),  Et = (fu - fy) / (eps_u - fy / E)

``Et`` is the slope of the monotonic stress-strain line through the yield point
``(fy/E, fy)`` and the ultimate point ``(eps_u, fu)``; ``H`` the plastic hardening
modulus (d sigma_y / d p). Beyond ``eps_u`` the line is continued (no rupture): the
outputs report the largest fibre strain so a run can be checked against ``eps_u``.

Energies per unit volume: elastic ``sigma^2 / 2E``; plastic work
``int sigma d eps_p = fy p + H p^2 / 2`` (exact for the radial return of a linear law),
of which ``fy p`` is dissipated and ``H p^2 / 2`` is stored (blocked) hardening energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: relative yield tolerance of the return map (round-off of E eps is ~1e-15 sigma_y)
YIELD_TOL = 1e-10
#: table 5.2b of the thesis (Rivillon & Gabs 2011); nu and eps_u assumed (standard values)
TABLE_5_2 = {"E": 169.7e9, "fy": 555.0e6, "fu": 641.8e6, "eps_u": 0.10, "nu": 0.3}


@dataclass(frozen=True)
class Steel:
    """Steel parameters (Pa, -). ``H`` (plastic hardening modulus) derived from fu at eps_u."""

    E: float = TABLE_5_2["E"]
    fy: float = TABLE_5_2["fy"]
    fu: float = TABLE_5_2["fu"]
    eps_u: float = TABLE_5_2["eps_u"]
    nu: float = TABLE_5_2["nu"]

    def __post_init__(self) -> None:
        for name in ("E", "fy", "fu", "eps_u"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"steel.{name} = {v!r}: must be a finite number > 0")
        if not (-1.0 < self.nu < 0.5):
            raise ValueError(f"steel.nu = {self.nu!r}: valid range is (-1, 0.5)")
        if self.fu < self.fy:
            raise ValueError(f"steel.fu = {self.fu!r}: must be >= fy = {self.fy!r}")
        if self.eps_u <= self.fy / self.E:
            raise ValueError(
                f"steel.eps_u = {self.eps_u!r}: must exceed the yield strain fy/E = "
                f"{self.fy / self.E!r}")

    @property
    def G(self) -> float:
        """Shear modulus E / (2 (1 + nu))."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def Et(self) -> float:
        """Elastoplastic tangent modulus (fu - fy) / (eps_u - fy/E)."""
        return (self.fu - self.fy) / (self.eps_u - self.fy / self.E)

    @property
    def H(self) -> float:
        """Plastic hardening modulus E Et / (E - Et)."""
        Et = self.Et
        return self.E * Et / (self.E - Et)


# NOTE: element.py's cached kernels compile this function in; Numba's cache does not track
# that dependency, so touch element.py after changing return_map (or clear NUMBA_CACHE_DIR).
@numba.njit(cache=True)
def return_map(eps: float, eps_p: float, p: float, E: float, fy: float, H: float):
    """Radial return of the 1D linear isotropic hardening law (backward Euler).

    Returns ``(sigma, Et, eps_p_new, p_new)`` with ``Et = d sigma / d eps`` the consistent
    tangent: ``E`` if elastic, ``E H / (E + H)`` if plastic. A state on the yield surface
    up to round-off (``f <= YIELD_TOL sigma_y``, e.g. the committed state itself) is
    elastic, so a Newton step starting there uses the elastic tangent (no plastic/elastic
    cycling on unloading).
    """
    sig_tr = E * (eps - eps_p)
    sy = fy + H * p
    f = abs(sig_tr) - sy
    if f <= YIELD_TOL * sy:
        return sig_tr, E, eps_p, p
    dp = f / (E + H)
    s = 1.0 if sig_tr > 0.0 else -1.0
    return sig_tr - E * dp * s, E * H / (E + H), eps_p + dp * s, p + dp


@numba.njit(cache=True)
def stress_path(eps: np.ndarray, E: float, fy: float, H: float) -> np.ndarray:
    """Stress along a strain path (point driver, one fibre, committed at every point)."""
    out = np.empty_like(eps)
    eps_p = 0.0
    p = 0.0
    for i in range(eps.size):
        sig, _, eps_p, p = return_map(eps[i], eps_p, p, E, fy, H)
        out[i] = sig
    return out
