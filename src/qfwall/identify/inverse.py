"""Inverse analyses of the identification chain (thesis §5.2), each with its residual.

* :func:`fit_elastic` - E and nu: least squares (scipy.optimize.least_squares) of the
  continuum elastic response to the lattice tension curve (§5.2.1);
* :func:`fit_alpha0` - alpha0: least squares of ``theta = 1 - 1/(1 + exp(-alpha0 x))``
  (eq. 4.70, ``x = tr eps_f / I_max``) to the lattice closed-crack proportion on unloading
  (§5.2.2.1);
* :func:`solve_scalar` - the root of ``f(p) = target`` for a scalar parameter, used for
  mu0 (friction energy of a cycle, §5.2.2.2) and k0 (shear or compression peak, §5.2.1.3):
  the response is scanned on a grid (the sensitivity curves of figs. 5.10, 4.12-4.13; NaN =
  a response the caller rejected, skipped), every sign change is refined with
  scipy.optimize.brentq; when the target is out of the scanned range the closest grid point
  is refined with minimize_scalar and the result is flagged.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from qfwall.identify.continuum import elastic_response


@dataclass
class Inverse:
    """Result of one inverse analysis: ``value``, its ``residual`` (relative, dimensionless,
    defined in ``residual_def``), whether the target was reached (``bracketed``), the other
    roots if several, and the scanned sensitivity curve (``grid``, ``response``)."""

    name: str
    value: float
    residual: float
    residual_def: str
    bracketed: bool = True
    roots: list = field(default_factory=list)
    grid: np.ndarray | None = None
    response: np.ndarray | None = None
    target: float | None = None
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        out = {"value": self.value, "residual": self.residual,
               "residual_definition": self.residual_def, "bracketed": self.bracketed}
        if self.target is not None:
            out["target"] = self.target
        if len(self.roots) > 1:
            out["roots"] = [float(r) for r in self.roots]
        out.update(self.extra)
        return out


def fit_elastic(strain: np.ndarray, stress: np.ndarray, lateral: np.ndarray | None = None,
                nu_measured: float | None = None, fraction: float = 0.3) -> Inverse:
    """``E`` (and ``nu`` from the lateral strain if given) so that the continuum elastic
    response matches the lattice tension curve on its initial part (stress below
    ``fraction`` of the peak, before the first beams break in number). Residual: RMS of the
    stress (and lateral strain) misfit over the RMS of the data. Without ``lateral``, ``nu``
    is ``nu_measured`` (the lattice's own measure, §3.2.2)."""
    strain, stress = np.asarray(strain, float), np.asarray(stress, float)
    ip = int(np.argmax(stress))
    sel = np.flatnonzero((stress[: ip + 1] <= fraction * stress[ip]) & (strain[: ip + 1] > 0))
    if sel.size == 0:  # coarse increments: the first loaded step (as the lattice's own E, nu)
        sel = np.flatnonzero(strain > 0)[:1]
    if sel.size == 0:
        raise ValueError("fit_elastic: no loaded step in the tension curve")
    e, s = strain[sel], stress[sel]
    lat = None if lateral is None else np.asarray(lateral, float)[sel]
    E_guess = float(np.dot(e, s) / np.dot(e, e))
    nu_guess = 0.2 if lat is None else float(-np.dot(e, lat) / np.dot(e, e))
    if lat is None and nu_measured is None:
        raise ValueError("fit_elastic: give the lateral strain or the measured nu")
    scale_s = float(np.sqrt(np.mean(s**2)))
    scale_l = None if lat is None else float(np.sqrt(np.mean(lat**2))) or 1.0

    def residuals(x):
        E, nu = x[0] * E_guess, (x[1] if lat is not None else nu_measured)
        sc, lc = elastic_response(E, nu, e)
        r = [(sc - s) / scale_s]
        if lat is not None:
            r.append((lc - lat) / scale_l)
        return np.concatenate(r)

    x0 = [1.0, nu_guess] if lat is not None else [1.0]
    lo = [1e-3, -0.99] if lat is not None else [1e-3]
    hi = [1e3, 0.49] if lat is not None else [1e3]
    sol = optimize.least_squares(residuals, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
    E = float(sol.x[0] * E_guess)
    nu = float(sol.x[1]) if lat is not None else float(nu_measured)
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return Inverse("E", E, rms, "RMS of (continuum - lattice)/RMS(lattice) over the elastic "
                   f"part ({sel.size} points, stress <= {fraction} peak)",
                   extra={"nu": nu, "points": int(sel.size),
                          "nu_from": "lateral strain" if lat is not None else "lattice"})


def theta_of_ratio(x: np.ndarray, alpha0: float) -> np.ndarray:
    """``theta = 1 - 1/(1 + exp(-alpha0 x))`` (eq. 4.70), stable (= expit(-alpha0 x))."""
    from scipy.special import expit

    return expit(-alpha0 * np.asarray(x, float))


def fit_alpha0(x: np.ndarray, proportion: np.ndarray, bounds: tuple[float, float] = (0.05, 100.0),
               ) -> Inverse:
    """Least squares of eq. 4.70 to the closed-crack proportion ``proportion`` at the crack
    strain ratios ``x`` (unloading at one eps_f_max). Residual: RMS of theta - proportion
    (both are fractions in [0, 1])."""
    x, p = np.asarray(x, float), np.asarray(proportion, float)
    ok = np.isfinite(x) & np.isfinite(p)
    if ok.sum() < 2:
        raise ValueError("fit_alpha0: need >= 2 finite (ratio, proportion) points")
    x, p = x[ok], p[ok]
    sol = optimize.least_squares(lambda a: theta_of_ratio(x, a[0]) - p, [6.5], bounds=bounds,
                                 xtol=1e-12, ftol=1e-12)
    a = float(sol.x[0])
    return Inverse("alpha0", a, float(np.sqrt(np.mean(sol.fun**2))),
                   "RMS of theta(alpha0 x) - closed-crack proportion",
                   bracketed=bool(bounds[0] < a < bounds[1]), extra={"points": int(x.size)})


def fit_alpha0_driver(x: np.ndarray, proportion: np.ndarray,
                      theta_along: Callable[[float], tuple[np.ndarray, np.ndarray]],
                      x0: float = 6.5, bounds: tuple[float, float] = (0.05, 100.0)) -> Inverse:
    """alpha0 by least squares of the continuum closed-crack proportion, computed by the
    point driver along the same unloading (``theta_along(alpha0) -> (ratio, theta)``, ratio
    decreasing), to the lattice ``proportion`` at the shared abscissa ``x = eps/eps_u``.

    Unlike :func:`fit_alpha0`, this accounts for friction: without it the uniaxial path
    stays proportional and ``tr eps_f / I_max = eps/eps_u``; once closed cracks slide
    (eq. 4.75-4.80) the crack-stress deviator is scaled, the lateral strains change and the
    sigmoid fitted on the axial ratio is not the law's alpha0. Residual: RMS of the misfit."""
    x, p = np.asarray(x, float), np.asarray(proportion, float)
    ok = np.isfinite(x) & np.isfinite(p)
    x, p = x[ok], p[ok]
    if x.size < 2:
        raise ValueError("fit_alpha0_driver: need >= 2 finite (ratio, proportion) points")

    def residuals(a):
        ratio, theta = theta_along(float(a[0]))
        return np.interp(x, ratio[::-1], theta[::-1]) - p

    x0 = min(max(x0, bounds[0] * 1.01), bounds[1] * 0.99)
    sol = optimize.least_squares(residuals, [x0], bounds=bounds, diff_step=1e-3, xtol=1e-8)
    a = float(sol.x[0])
    return Inverse("alpha0", a, float(np.sqrt(np.mean(sol.fun**2))),
                   "RMS of continuum theta - lattice closed-crack proportion along the "
                   "unloading (point driver)", bracketed=bool(bounds[0] < a < bounds[1]),
                   extra={"points": int(x.size), "evaluations": int(sol.nfev)})


def solve_scalar(name: str, f: Callable[[float], float], target: float, grid: np.ndarray,
                 pick: str = "largest", xtol: float = 1e-6) -> Inverse:
    """Solve ``f(p) = target`` over ``grid`` (see module docstring). ``pick``: which root
    when several (``"largest"`` or ``"smallest"``). Residual: ``|f(p) - target| / |target|``."""
    if pick not in ("largest", "smallest"):
        raise ValueError(f"pick = {pick!r}: valid values are 'largest', 'smallest'")
    if not np.isfinite(target) or target == 0:
        raise ValueError(f"{name}: target = {target!r} must be finite and non-zero")
    grid = np.asarray(grid, float)
    resp = np.array([f(float(p)) for p in grid])
    g = resp - target
    ok = np.isfinite(g)  # NaN = a response rejected by the caller (e.g. energy balance)
    if not ok.any():
        raise ValueError(f"{name}: no admissible response over the scanned grid")
    roots = []
    for i in range(grid.size - 1):
        if not (ok[i] and ok[i + 1]):
            continue
        if g[i] == 0:
            roots.append(float(grid[i]))
        elif g[i] * g[i + 1] < 0:
            roots.append(float(optimize.brentq(lambda p: f(p) - target, grid[i], grid[i + 1],
                                               xtol=xtol * max(1.0, abs(grid[i + 1])))))
    if g[-1] == 0:
        roots.append(float(grid[-1]))
    if roots:
        value = max(roots) if pick == "largest" else min(roots)
        bracketed = True
    else:
        i = int(np.nanargmin(np.abs(g)))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        sol = optimize.minimize_scalar(lambda p: abs(f(p) - target), bounds=(lo, hi),
                                       method="bounded", options={"xatol": xtol})
        value = float(sol.x) if abs(sol.fun) < abs(g[i]) else float(grid[i])
        bracketed = False
    res = abs(f(value) - target) / abs(target)
    return Inverse(name, value, float(res), f"abs(continuum - lattice) / abs(lattice) at {name}",
                   bracketed=bracketed, roots=roots, grid=grid, response=resp, target=target,
                   extra={"rejected": int((~ok).sum())} if (~ok).any() else {})
