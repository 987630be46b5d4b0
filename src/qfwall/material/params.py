"""Validated parameters of the continuum law (continuum spec §1-§2)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qfwall.material import layout as L
from qfwall.material.regularisation import B0_from_GF

D_MAX_DEFAULT = 1.0 - 1e-6

# key -> (admissible-range text, check)
_RANGES: dict[str, tuple[str, Any]] = {
    "E": ("(0, inf) Pa", lambda x: x > 0),
    "nu": ("(-1, 0.5)", lambda x: -1.0 < x < 0.5),
    "eps0": ("(0, inf)", lambda x: x > 0),
    "B0": ("(0, inf) m^3/J", lambda x: x > 0),
    "k0": ("[0, inf)", lambda x: x >= 0),
    "alpha0": ("(0, inf)", lambda x: x > 0),
    "mu0": ("[0, inf)", lambda x: x >= 0),
    "D_max": ("(0, 1)", lambda x: 0.0 < x < 1.0),
    "G_F": ("(0, inf) J/m^2", lambda x: x > 0),
    "h": ("(0, inf) m", lambda x: x > 0),
    "closure_floor": ("(0, inf) (units of eps0)", lambda x: x > 0),
}
_BOOLS = ("closure", "friction", "open_crack_cap")
REQUIRED_KEYS = ("E", "nu", "eps0", "k0", "formulation", "alpha0", "mu0", "closure", "friction")
#: options with defaults = the spec (continuum-law.md §2)
OPTION_KEYS = ("D_max", "closure_floor", "open_crack_cap")
VALID_KEYS = (*REQUIRED_KEYS, "B0", "G_F", "h", *OPTION_KEYS)
#: spec floor of the closure reference, r = max(I_max, 1e-3 eps0) (continuum-law.md §2)
CLOSURE_FLOOR_DEFAULT = 1e-3


@dataclass(frozen=True)
class MaterialParams:
    """One material of the law: elasticity, damage (eq. 4.53-4.61), closure (eq. 4.70),
    friction (eq. 4.75-4.80). ``B0`` in m^3/J (or from ``G_F`` and ``h``, eq. 4.63).

    Friction acts on the crack stress, which exists only with closure: ``friction=True`` with
    ``closure=False`` is accepted and has no effect (sigma_f = 0, w_mu = 0).

    Two options beyond the spec, defaults = the spec (bitwise the same results), both meant
    to make sigma(eps) continuous for Newton solvers (RC wall shear cracks, W1 2026-12-12):

    - ``closure_floor``: reference of eq. 4.70 ``r = max(I_max, closure_floor * eps0)``
      (spec: 1e-3). For a crack that never opened (I_max ~ 0) the spec's floor makes theta
      drop from >= 0.5 to 0.0015 over tr eps_f ~ 1e-3 eps0, a step at Newton scale; a floor
      ~1 spreads the transition over tr eps_f ~ eps0. No effect once I_max > floor * eps0.
    - ``open_crack_cap``: with friction, the Drucker-Prager cone of eq. 4.75-4.80 is also
      applied to open cracks (tr sig_f_trial >= 0) mirrored, ``q <= mu0 |tr sig_f|`` (same
      deviatoric radial return, sliding and w_mu counted). The spec keeps sigma_f_trial on
      open cracks, so the crack shear jumps at tr sig_f = 0; with the cap the deviator of
      sigma_f -> 0 from both sides. Uniaxial tension is unchanged for mu0 > 1/sqrt(3) (its
      q/|tr sig_f| = 1/sqrt(3)), so spec §5 holds with mu0 = 2.89.
    """

    E: float
    nu: float
    eps0: float
    B0: float
    k0: float
    formulation: str
    alpha0: float
    mu0: float
    closure: bool
    friction: bool
    D_max: float = D_MAX_DEFAULT
    closure_floor: float = CLOSURE_FLOOR_DEFAULT
    open_crack_cap: bool = False

    @property
    def Y0(self) -> float:
        """Damage threshold ``Y0 = 1/2 E eps0^2`` (J/m^3)."""
        return 0.5 * self.E * self.eps0**2

    @property
    def g_F(self) -> float:
        """Energy per volume to failure in uniaxial tension ``1/2 E eps0^2 + 2/B0`` (eq. 4.62)."""
        return self.Y0 + 2.0 / self.B0

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> MaterialParams:
        """Build from a mapping; ``ValueError`` naming key, value and admissible range."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f"material parameters = {mapping!r}: expected a mapping")
        unknown = sorted(set(mapping) - set(VALID_KEYS))
        if unknown:
            k = unknown[0]
            raise ValueError(f"unknown material key {k!r} (value {mapping[k]!r}); "
                             f"valid keys: {', '.join(VALID_KEYS)}")
        missing = [k for k in REQUIRED_KEYS if k not in mapping]
        if missing:
            raise ValueError(f"missing material key {missing[0]!r}; "
                             f"required: {', '.join(REQUIRED_KEYS)}")
        vals: dict[str, Any] = {}
        for k, v in mapping.items():
            if k == "formulation":
                if v not in L.FORMULATIONS:
                    raise ValueError(f"formulation = {v!r}: admissible values are "
                                     f"{', '.join(map(repr, L.FORMULATIONS))}")
                vals[k] = v
            elif k in _BOOLS:
                if not isinstance(v, (bool, np.bool_)):
                    raise ValueError(f"{k} = {v!r}: admissible values are true or false")
                vals[k] = bool(v)
            else:
                text, ok = _RANGES[k]
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                    raise ValueError(f"{k} = {v!r}: expected a number in {text}")
                x = float(v)
                if not math.isfinite(x) or not ok(x):
                    raise ValueError(f"{k} = {v!r}: admissible range is {text}")
                vals[k] = x
        has_B0 = "B0" in vals
        has_GF = "G_F" in vals or "h" in vals
        if has_B0 and has_GF:
            raise ValueError(f"B0 = {vals['B0']!r} given together with G_F/h: give either B0 "
                             "or both G_F and h (B0 = 2h/(G_F - Y0 h), eq. 4.63)")
        if not has_B0:
            if "G_F" not in vals or "h" not in vals:
                raise ValueError("missing material key 'B0' (or both 'G_F' and 'h' to compute it)")
            vals["B0"] = float(B0_from_GF(vals.pop("G_F"), vals.pop("h"), vals["E"], vals["eps0"]))
        return cls(**vals)

    def as_mapping(self) -> dict[str, Any]:
        """The keys of :meth:`from_mapping` (``B0`` form)."""
        return {k: getattr(self, k) for k in (*REQUIRED_KEYS, "B0", *OPTION_KEYS)}

    def props_row(self) -> np.ndarray:
        """The kernel's per-point property row, shape ``(NPROPS,)`` (columns ``layout.P_*``)."""
        row = np.zeros(L.NPROPS)
        row[L.P_E] = self.E
        row[L.P_NU] = self.nu
        row[L.P_EPS0] = self.eps0
        row[L.P_B0] = self.B0
        row[L.P_K0] = self.k0
        row[L.P_ALPHA0] = self.alpha0
        row[L.P_MU0] = self.mu0
        row[L.P_DMAX] = self.D_max
        row[L.P_FORMULATION] = float(L.FORMULATIONS.index(self.formulation))
        row[L.P_CLOSURE] = 1.0 if self.closure else 0.0
        row[L.P_FRICTION] = 1.0 if self.friction else 0.0
        row[L.P_CLOSURE_FLOOR] = self.closure_floor
        row[L.P_OPEN_CAP] = 1.0 if self.open_crack_cap else 0.0
        return row

    def props(self, n: int, eps0: np.ndarray | None = None,
              B0: np.ndarray | None = None) -> np.ndarray:
        """``(n, NPROPS)`` rows, optionally per-point ``eps0`` / ``B0`` (spec §1 randomness)."""
        out = np.tile(self.props_row(), (n, 1))
        for col, name, x in ((L.P_EPS0, "eps0", eps0), (L.P_B0, "B0", B0)):
            if x is None:
                continue
            x = np.broadcast_to(np.asarray(x, dtype=float), (n,))
            bad = np.flatnonzero(~(np.isfinite(x) & (x > 0)))
            if bad.size:
                raise ValueError(f"{name}[{bad[0]}] = {x[bad[0]]!r}: admissible range is (0, inf)")
            out[:, col] = x
        return out
