"""The continuum side of the identification: one material point (the thesis' single cubic
element, §5.2) driven by :mod:`qfwall.material`'s point drivers along the lattice tests.

Every function returns plain arrays; energies are per unit volume times the specimen volume
``V_d`` (J), the lattice's units, so both sides plot on the same axes. Axis ``xx`` is the
loading axis whatever the lattice axis is.
"""

from __future__ import annotations

import numpy as np

from qfwall.identify.energy import Specimen
from qfwall.material import MaterialParams, mixed_control, segments, uniaxial_stress

#: mixed-control masks (order xx, yy, zz, yz, xz, xy; True = strain prescribed)
_UNIAXIAL = np.array([True, False, False, False, False, False])
#: simple shear of the square (fig. 4.11b): eps_xy prescribed, eps_yy = 0 (top and bottom held
#: vertically), free lateral faces sigma_xx = 0, plane stress sigma_zz = 0 (2D lattice)
_SIMPLE_SHEAR = np.array([False, True, False, False, False, True])


def with_params(params: MaterialParams, **changes) -> MaterialParams:
    """A copy of ``params`` with some fields replaced (validated again)."""
    return MaterialParams.from_mapping({**params.as_mapping(), **changes})


def crack_strain(strain: np.ndarray, stress: np.ndarray, E: float) -> np.ndarray:
    """Axial crack (inelastic) strain ``eps_f = eps - sigma/E`` of a uniaxial history, the
    observable both models share (lattice: mean strain minus mean stress over E; §4.5.2)."""
    return np.asarray(strain, float) - np.asarray(stress, float) / E


def tension(params: MaterialParams, spec: Specimen, strain_max: float = 3e-3,
            steps: int = 3000) -> dict[str, np.ndarray]:
    """Uniaxial tension to ``strain_max`` (fig. 5.3): ``strain``, ``stress``, ``lateral``
    strain, and the lattice-like energies ``E_tot``, ``E_F`` (damage dissipation), ``E_mu``,
    ``E_E = E_tot - E_F - E_mu`` (eq. 5.1), in J for the volume ``V_d``. Uniform steps."""
    exx = np.linspace(0.0, strain_max, steps + 1)[1:]
    out = uniaxial_stress(params, exx)
    V = spec.V_d
    E_tot = V * out["w_ext"]
    E_F = V * out["w_D"]
    E_mu = V * out["w_mu"]
    return {"strain": exx, "stress": out["stress"][:, 0, 0], "lateral": out["strain"][:, 1, 1],
            "D": out["D"], "E_tot": E_tot, "E_F": E_F, "E_mu": E_mu, "E_E": E_tot - E_F - E_mu}


def strain_at_crack_strain(params: MaterialParams, eps_f_max: float,
                           strain_max: float = 3e-3, steps: int = 3000) -> float:
    """Total axial strain at which the tension crack strain ``eps - sigma/E`` reaches
    ``eps_f_max`` (interpolated on a monotonic tension run)."""
    exx = np.linspace(0.0, strain_max, steps + 1)[1:]
    out = uniaxial_stress(params, exx)
    ef = crack_strain(exx, out["stress"][:, 0, 0], params.E)
    if not ef[-1] > eps_f_max:
        raise ValueError(f"cracks.eps_f_max = {eps_f_max!r}: not reached by tension to "
                         f"{strain_max!r} (largest crack strain {ef[-1]!r})")
    ef = np.maximum.accumulate(ef)
    return float(np.interp(eps_f_max, ef, exx))


def cycle(params: MaterialParams, turning: np.ndarray, steps_per_unit: float = 2e6,
          shear_ratio: float = 0.0) -> dict[str, np.ndarray]:
    """Axial strain through the turning points ``turning`` (e.g. load to eps_max, unload to
    eps_min, reload), lateral stresses free. ``shear_ratio`` adds a shear ``gamma_xy`` growing
    by ``shear_ratio * d eps_xx`` during loading phases (the continuum analogue of the
    rotation perturbation of eq. 3.4; 0 = pure uniaxial). Returns the driver dict plus
    ``"exx"``, ``"sxx"``, ``"crack"`` (= eps - sigma/E), ``"phase"`` (segment index)."""
    turning = np.concatenate([[0.0], np.asarray(turning, float)])
    n_seg = np.maximum(1, np.ceil(np.abs(np.diff(turning)) * steps_per_unit)).astype(int)
    exx = segments(turning, n_seg)
    phase = np.repeat(np.arange(n_seg.size), n_seg)
    dexx = np.diff(np.concatenate([[0.0], exx]))
    gamma = np.cumsum(shear_ratio * np.maximum(dexx, 0.0))
    strain = np.zeros((exx.size, 3, 3))
    strain[:, 0, 0] = exx
    strain[:, 0, 1] = strain[:, 1, 0] = 0.5 * gamma
    mask = _UNIAXIAL.copy()
    if shear_ratio != 0.0:
        mask[5] = True
    out = mixed_control(params, strain=strain, stress=np.zeros_like(strain), strain_given=mask)
    sxx = out["stress"][:, 0, 0]
    out.update(exx=exx, sxx=sxx, crack=crack_strain(exx, sxx, params.E), phase=phase)
    return out


def unloading_closure(params: MaterialParams, eps_f_max: float, unload_to: float,
                      steps_per_unit: float = 2e6) -> dict[str, np.ndarray]:
    """Load in tension until the crack strain is ``eps_f_max``, then unload to the axial
    strain ``unload_to`` (fig. 4.15). On the unloading branch the damage is constant, so the
    crack strain ``eps_f = D eps`` (eq. 4.65) over its maximum is ``ratio = eps / eps_u``
    (``eps_u`` the strain where unloading starts): the abscissa both models share (the
    lattice's damage is not a state, but its ratio is measured the same way). Returns
    ``ratio``, ``theta`` (the continuum closed-crack proportion), ``exx``, ``sxx``."""
    e_max = strain_at_crack_strain(params, eps_f_max)
    out = cycle(params, [e_max, unload_to], steps_per_unit)
    un = out["phase"] == 1
    return {"ratio": out["exx"][un] / e_max, "theta": out["theta"][un],
            "exx": out["exx"][un], "sxx": out["sxx"][un],
            "eps_f_max": float(out["crack"][~un][-1])}


def friction_energy(params: MaterialParams, turning: np.ndarray, spec: Specimen,
                    shear_ratio: float = 0.0, steps_per_unit: float = 2e6) -> dict:
    """Friction energy of a load-unload-reload cycle through ``turning`` (eq. 5.8):
    ``E_mu`` per step (J for ``V_d``), its final value ``E_mu_end``, its value where the
    first loading ends ``E_mu_turn`` and the difference ``E_mu_cycle`` (the unload-reload at
    constant damage of §5.2.2.2), the history, and
    ``balance_ok``: whether ``w_D + w_mu <= w_ext`` at the end (a violation flags a
    non-physical material response, e.g. a sliding strain divided by a vanishing theta)."""
    out = cycle(params, turning, steps_per_unit, shear_ratio)
    E_mu = spec.V_d * out["w_mu"]
    # energy balance: what is dissipated cannot exceed the work put in (elastic energy >= 0)
    w_ext, w_D, w_mu = out["w_ext"][-1], out["w_D"][-1], out["w_mu"][-1]
    ok = bool(np.all(np.isfinite(out["w_mu"])) and w_D + w_mu <= w_ext * (1 + 1e-6) + 1e-12)
    turn = int(np.flatnonzero(out["phase"] == 0)[-1])  # end of the first loading
    return {"E_mu": E_mu, "E_mu_end": float(E_mu[-1]), "E_mu_turn": float(E_mu[turn]),
            "E_mu_cycle": float(E_mu[-1] - E_mu[turn]), "turn": turn,
            "exx": out["exx"], "sxx": out["sxx"],
            "D": out["D"], "balance_ok": ok, "W_ext": spec.V_d * float(w_ext)}


def simple_shear_peak(params: MaterialParams, gamma_max: float = 3e-3,
                      steps: int = 600) -> tuple[float, dict]:
    """Peak shear stress ``max sigma_xy`` of simple shear to ``gamma_max`` (fig. 4.13)."""
    g = np.linspace(0.0, gamma_max, steps + 1)[1:]
    strain = np.zeros((g.size, 3, 3))
    strain[:, 0, 1] = strain[:, 1, 0] = 0.5 * g
    out = mixed_control(params, strain=strain, stress=np.zeros_like(strain),
                        strain_given=_SIMPLE_SHEAR)
    tau = out["stress"][:, 0, 1]
    return float(tau.max()), {"gamma": g, "tau": tau}


def compression_peak(params: MaterialParams, strain_min: float = -6e-3,
                     steps: int = 600) -> tuple[float, dict]:
    """Peak compressive stress ``max(-sigma_xx)`` of uniaxial compression to ``strain_min``
    (fig. 4.12), returned as a positive number."""
    e = np.linspace(0.0, strain_min, steps + 1)[1:]
    out = uniaxial_stress(params, e)
    s = -out["stress"][:, 0, 0]
    return float(s.max()), {"strain": e, "stress": -s}


def elastic_response(E: float, nu: float, strain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axial stress and lateral strain of uniaxial tension of an undamageable point
    (eps0 huge) with ``E``, ``nu``: the continuum side of the elastic inverse analysis."""
    p = MaterialParams(E=E, nu=nu, eps0=1.0, B0=1.0, k0=0.0, formulation="mazars",
                       alpha0=6.5, mu0=0.0, closure=False, friction=False)
    out = uniaxial_stress(p, np.asarray(strain, float))
    return out["stress"][:, 0, 0], out["strain"][:, 1, 1]


__all__ = ["with_params", "crack_strain", "tension", "cycle", "unloading_closure",
           "friction_energy", "simple_shear_peak", "compression_peak", "elastic_response",
           "strain_at_crack_strain"]
