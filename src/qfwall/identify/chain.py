"""The identification chain (thesis §5.2, identification spec steps 1-7) on lattice records.

Input: :class:`LatticeData` (tension realizations, load-unload cycles at several eps_f_max,
optional shear/compression peaks), produced by :mod:`qfwall.identify.lattice_runs` or by
any other virtual-test source (the synthetic round-trip test feeds continuum responses).
Output: :class:`Identification` with the identified values, every inverse analysis and its
residual, the statistics, and the curves the report plots.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qfwall.identify import continuum as C
from qfwall.identify.energy import (
    B0_from_energies,
    G_F_from_energy,
    Specimen,
    eps0_from_energy,
    peak_energies,
)
from qfwall.identify.inverse import (
    Inverse,
    fit_alpha0,
    fit_alpha0_driver,
    fit_elastic,
    solve_scalar,
    theta_of_ratio,
)
from qfwall.identify.statistics import correlation, fit_law, summarize
from qfwall.material import MaterialParams


@dataclass
class TensionRun:
    """One lattice tension realization: nominal ``strain``/``stress`` and the energies
    (J) per step; optional central-zone gauge strains for the elastic inverse analysis."""

    strain: np.ndarray
    stress: np.ndarray
    E_tot: np.ndarray
    E_F: np.ndarray
    E_mu: np.ndarray
    E_E: np.ndarray
    gauge_axial: np.ndarray | None = None
    gauge_lateral: np.ndarray | None = None
    E: float = float("nan")
    nu: float = float("nan")


@dataclass
class CycleRun:
    """A lattice load-unload-reload through the axial strain ``turning`` points (mean over
    realizations): per step ``strain``, ``stress``, ``closed`` (closed-crack proportion =
    contacts / broken beams, §4.5.2) and ``E_mu`` (J) of a specimen of ``volume``."""

    turning: list
    strain: np.ndarray
    stress: np.ndarray
    closed: np.ndarray
    E_mu: np.ndarray
    volume: float | None = None  #: specimen volume of the cycle (m^3); None = the tension's
    #: per-realization curves (strain, stress, n_broken, n_contacts, n_closed, E_mu, ...)
    realizations: list = field(default_factory=list)
    #: the other proportion definition, all contacts / broken beams (for the report)
    closed_all: np.ndarray | None = None
    broken: np.ndarray | None = None  #: mean broken beams per step

    def eps_f_max(self, E: float) -> float:
        """Crack strain ``eps - sigma/E`` where unloading starts."""
        i = self.first_turn()
        return float(self.strain[i] - self.stress[i] / E)

    def first_turn(self) -> int:
        return int(np.argmin(np.abs(self.strain - self.turning[0])))

    def unloading(self, proportion: str = "opened") -> tuple[np.ndarray, np.ndarray]:
        """``(x, p)`` on the unloading branch, ``x = eps / eps_u`` (see
        :func:`qfwall.identify.continuum.unloading_closure`: at constant damage it is the
        continuum's ``tr eps_f / I_max``; the lattice's ``eps - sigma/E`` is not monotonic
        once cracks close and cannot serve as abscissa).

        ``proportion``: ``"broken"`` = closed-crack pairs / broken beams (``closed``);
        ``"opened"`` = the fraction of the cracks open where unloading starts that have
        closed since: ``(C - C_u) / (B - C_u)`` with ``C`` the closed pairs, ``B`` the
        broken beams, ``C_u`` the closed pairs at the turning point. The lattice keeps
        ~20 % of its broken beams in contact at the tensile peak (beams broken in shear or
        rotation, pressed by the redistribution), while the continuum's theta is ~0 there
        (eq. 4.70 at ratio 1): ``"opened"`` compares like with like."""
        i = self.first_turn()
        j = i + int(np.argmin(np.abs(self.strain[i:] - self.turning[1])))
        x = self.strain[i:j + 1] / self.strain[i]
        p = self.closed[i:j + 1]
        if proportion == "broken":
            return x, p
        if proportion != "opened":
            raise ValueError(f"cracks.proportion = {proportion!r}: valid values are "
                             "'opened', 'broken'")
        B = self.broken
        if B is None and self.realizations:
            n = self.strain.size
            B = np.mean([np.asarray(r["n_broken"][:n], float) for r in self.realizations], axis=0)
        if B is None:  # records without broken counts (synthetic): rescale the ratio
            return x, (p - p[0]) / max(1.0 - p[0], 1e-300)
        B = B[i:j + 1]
        C = p * B
        return x, (C - C[0]) / np.maximum(B - C[0], 1e-300)


@dataclass
class PeakRun:
    """Peak stress (Pa, positive) of a lattice simple-shear or compression test, with its
    mean curve (``x`` strain, ``y`` stress)."""

    peak: float
    x: np.ndarray | None = None
    y: np.ndarray | None = None

    def at_end(self) -> bool:
        """Whether the mean curve's maximum sits in the last 2 % of the test: no peak was
        reached, the 'peak' is then the stress at the end of the test (a lower bound)."""
        if self.y is None or len(self.y) < 2:
            return False
        return int(np.argmax(self.y)) >= int(0.98 * (len(self.y) - 1))


@dataclass
class LatticeData:
    specimen: Specimen
    tension: list[TensionRun]
    cycles: list[CycleRun] = field(default_factory=list)
    shear: PeakRun | None = None
    compression: PeakRun | None = None
    meta: dict = field(default_factory=dict)


@dataclass
class ChainOptions:
    formulation: str = "consolidation"
    h_c: float = 0.1
    E_E0_rule: str = "peak_stress"
    B0_law: str = "weibull"
    alpha0_level: float = 2e-4
    closure_proportion: str = "opened"
    mu0_window: str = "cycle"
    closure_in_tension: bool = False
    mu0_grid: tuple = tuple(np.round(np.linspace(0.02, 1.0, 50), 4))
    mu0_pick: str = "largest"
    mu0_shear_ratio: float = 0.0
    k0_grid: tuple | None = None
    k0_closure: bool = False
    tension_steps: int = 3000
    steps_per_unit: float = 1e6
    crack_passes: int = 2
    shear_gamma_max: float = 3e-3
    compression_strain_min: float = -6e-3


K0_GRIDS = {"consolidation": tuple(np.round(np.linspace(0.0, 12.0, 25), 3)),
            "dissipation": tuple(np.round(np.linspace(0.0, 0.5, 26), 3))}


@dataclass
class Identification:
    values: dict
    inverses: dict
    stats: dict
    fits: dict
    per_realization: dict
    curves: dict
    options: ChainOptions

    def params(self, **changes) -> MaterialParams:
        v = self.values
        m = dict(E=v["E"], nu=v["nu"], eps0=v["eps0"], B0=v["B0"], k0=v["k0"],
                 formulation=v["formulation"], alpha0=v["alpha0"], mu0=v["mu0"],
                 closure=True, friction=True)
        m.update(changes)
        return MaterialParams.from_mapping(m)


def mean_curve(runs: list[TensionRun], key: str, grid: np.ndarray) -> np.ndarray:
    """Mean over realizations of ``key`` interpolated on the strain ``grid``."""
    return np.mean([np.interp(grid, r.strain, getattr(r, key)) for r in runs], axis=0)


def _elastic(data: LatticeData) -> Inverse:
    runs = data.tension
    r0 = runs[0]
    if r0.gauge_axial is not None and r0.gauge_lateral is not None:
        grid = np.asarray(r0.strain)
        ax = mean_curve(runs, "gauge_axial", grid)
        la = mean_curve(runs, "gauge_lateral", grid)
        s = mean_curve(runs, "stress", grid)
        return fit_elastic(ax, s, la)
    nu = float(np.nanmean([r.nu for r in runs]))
    if not np.isfinite(nu):
        raise ValueError("lattice tension runs carry neither gauge strains nor nu")
    grid = np.asarray(r0.strain)
    return fit_elastic(grid, mean_curve(runs, "stress", grid), nu_measured=nu)


def identify_damage(data: LatticeData, E: float, opt: ChainOptions) -> dict:
    """eps0, B0, G_F per realization (eq. 5.4, 5.6), statistics (table 5.1), law fits."""
    sp = data.specimen
    E_E0, E_F0 = [], []
    for r in data.tension:
        a, b, _ = peak_energies(r.stress, r.E_E, r.E_F, opt.E_E0_rule)
        E_E0.append(a)
        E_F0.append(b)
    E_E0, E_F0 = np.array(E_E0), np.array(E_F0)
    eps0 = eps0_from_energy(E_E0, E, sp.V_d)
    B0 = B0_from_energies(E_E0, E_F0, sp, opt.h_c)
    G_F = G_F_from_energy(E_F0, sp)
    per = {"E_E0": E_E0, "E_F0": E_F0, "eps0": eps0, "B0": B0, "G_F": G_F}
    stats = summarize(per)
    cov, rho = correlation(E_E0, E_F0)
    stats["correlation"] = {"cov_E_E0_E_F0": cov, "rho_E_E0_E_F0": rho}
    stats["B0_of_means"] = float(B0_from_energies(E_E0.mean(), E_F0.mean(), sp, opt.h_c)[0])
    stats["eps0_of_mean"] = float(eps0_from_energy(E_E0.mean(), E, sp.V_d))
    fits = {}
    if len(E_E0) >= 3:
        for name, laws in (("eps0", ("normal",)), ("E_E0", ("normal",)),
                           ("B0", ("weibull", "lognormal")), ("E_F0", ("weibull", "lognormal"))):
            for law in laws:
                try:
                    fits[f"{name}:{law}"] = fit_law(per[name], law)
                except ValueError:
                    pass
    return {"per": per, "stats": stats, "fits": fits}


def identify(data: LatticeData, opt: ChainOptions | None = None, log=print) -> Identification:
    """Run steps 1-7 of the identification spec on ``data``."""
    opt = opt or ChainOptions()
    if not data.tension:
        raise ValueError("identify: no lattice tension realization")
    sp = data.specimen
    inv: dict[str, Inverse] = {}
    curves: dict = {}
    # 1. elasticity
    inv["elastic"] = _elastic(data)
    E, nu = inv["elastic"].value, inv["elastic"].extra["nu"]
    log(f"elastic: E = {E:.4g} Pa, nu = {nu:.4f} (residual {inv['elastic'].residual:.2e})")
    # 2-4. damage by energy equivalence, statistics
    dmg = identify_damage(data, E, opt)
    st = dmg["stats"]
    eps0, B0 = st["eps0"]["mean"], st["B0"]["mean"]
    log(f"damage: eps0 = {eps0:.4g} (cv {st['eps0']['cv']:.3f}), B0 = {B0:.4g} m3/J at "
        f"h_c = {opt.h_c} m (cv {st['B0']['cv']:.3f}), G_F = {st['G_F']['mean']:.4g} J/m2")
    values = dict(E=E, nu=nu, eps0=eps0, B0=B0, G_F=st["G_F"]["mean"], h_c=opt.h_c, h_d=sp.h_d,
                  formulation=opt.formulation, k0=0.0, alpha0=6.5, mu0=0.0)
    base = MaterialParams.from_mapping(dict(E=E, nu=nu, eps0=eps0, B0=B0, k0=0.0,
                                            formulation=opt.formulation, alpha0=6.5, mu0=0.0,
                                            closure=False, friction=False))
    # fig. 5.3: lattice mean vs continuum tension (h_c = h_d: same volume)
    strain_max = float(min(r.strain[-1] for r in data.tension))
    grid = np.linspace(0.0, strain_max, 301)
    B0_d = float(np.mean(B0_from_energies(dmg["per"]["E_E0"], dmg["per"]["E_F0"], sp, sp.h_d)))
    base = C.with_params(base, B0=B0_d)  # one element of the specimen's size (§5.2)
    cont = C.tension(C.with_params(base, closure=opt.closure_in_tension),
                     sp, strain_max, opt.tension_steps)
    curves["tension"] = {"strain": grid, "lattice": mean_curve(data.tension, "stress", grid),
                         "continuum_strain": cont["strain"], "continuum": cont["stress"],
                         "lattice_E_E": mean_curve(data.tension, "E_E", grid),
                         "lattice_E_F": mean_curve(data.tension, "E_F", grid),
                         "continuum_E_E": cont["E_E"], "continuum_E_F": cont["E_F"],
                         "B0_specimen": B0_d}
    a, b = np.trapezoid(curves["tension"]["lattice"], grid), np.trapezoid(cont["stress"],
                                                                          cont["strain"])
    inv["tension_energy"] = Inverse("tension_energy", float(b), abs(b - a) / a,
                                    "abs(W_continuum - W_lattice) / W_lattice, work to the end "
                                    "of the tension test (energy equivalence check)")
    # 5-6. alpha0 and mu0 on the cycle closest to the reference level
    if data.cycles:
        _cracks(data, base, E, values, opt, inv, curves, log)
    # 7. k0
    values["k0"] = _identify_k0(data, base, values, opt, inv, curves, log)
    return Identification(values, inv, st, dmg["fits"], dmg["per"], curves, opt)


def _identify_k0(data, base, values, opt, inv, curves, log) -> float:
    """k0 by inverse analysis on the lattice simple-shear peak (``consolidation``) and on the
    compression peak (``dissipation``), §4.4 / §5.2.1.3. The case's formulation gives
    ``inv["k0"]``; the other one, when its lattice test was run, ``inv["k0_<formulation>"]``
    (reported for comparison with the thesis' 4.5 / 0.28)."""
    p = C.with_params(base, alpha0=values["alpha0"], mu0=values["mu0"], closure=opt.k0_closure,
                      friction=opt.k0_closure)
    tests = {"consolidation": ("shear", data.shear), "dissipation": ("compression",
                                                                     data.compression)}
    curves["k0"] = {}
    for form, (test, run) in tests.items():
        main = form == opt.formulation
        if run is None:
            if main:
                log(f"k0: no lattice {test} test; k0 = 0")
            continue
        pf = C.with_params(p, formulation=form)
        grid = np.asarray(opt.k0_grid if (main and opt.k0_grid) else K0_GRIDS[form])

        def f(k0, pf=pf, test=test):
            q = C.with_params(pf, k0=k0)
            if test == "shear":
                return C.simple_shear_peak(q, opt.shear_gamma_max)[0]
            return C.compression_peak(q, opt.compression_strain_min)[0]

        r = solve_scalar("k0", f, run.peak, grid, "smallest")
        r.extra.update(test=test, formulation=form, lattice_peak_at_end=run.at_end(),
                       lattice_test_end=float(run.x[-1]) if run.x is not None else None,
                       lattice_tension_peak=float(np.mean([np.max(t.stress)
                                                           for t in data.tension])),
                       # uniaxial / simple-shear damage thresholds of the continuum
                       # (Mazars eps_eq: principal strains +-gamma/2 in simple shear)
                       continuum_tension_threshold=float(p.E * p.eps0),
                       continuum_shear_threshold=float(p.E * p.eps0 / (1.0 + p.nu)))
        key = "k0" if main else f"k0_{form}"
        inv[key] = r
        curves["k0"][form] = {"test": test, "grid": grid, "peaks": r.response,
                              "target": run.peak, "value": r.value, "main": main}
        log(f"{key} = {r.value:.4g} ({form}) from the lattice {test} peak {run.peak:.4g} Pa "
            f"(residual {r.residual:.3g}, bracketed {r.bracketed})")
    if not curves["k0"]:
        del curves["k0"]
    return inv["k0"].value if "k0" in inv else 0.0


def _cracks(data, base, E, values, opt, inv, curves, log) -> None:
    """alpha0 (closure along the unloading) then mu0 (friction energy of the cycle), repeated
    ``opt.crack_passes`` times: friction changes the continuum's lateral strains and thus its
    closure along the same axial path, so alpha0 is refitted with the mu0 found."""
    sp = data.specimen
    levels = np.array([c.eps_f_max(E) for c in data.cycles])
    ref = int(np.argmin(np.abs(levels - opt.alpha0_level)))
    cyc = data.cycles[ref]
    lev = float(levels[ref])
    x, p = cyc.unloading(opt.closure_proportion)
    direct = fit_alpha0(x, p)
    xb, pb = cyc.unloading("broken")
    other = fit_alpha0(xb, pb) if opt.closure_proportion != "broken" else direct
    jump = float(np.max(np.abs(np.diff(p)))) if p.size > 1 else float("nan")
    half = float(x[int(np.argmax(p >= 0.5))]) if p.size and p.max() >= 0.5 else float("nan")
    diag = {"proportion": opt.closure_proportion, "broken_at_turn": float(pb[0]),
            "broken_at_end": float(pb[-1]), "opened_at_end": float(p[-1]),
            "largest_step_change": jump, "x_at_half": half,
            "sigmoid_fit_broken": other.value, "sigmoid_fit_broken_residual": other.residual,
            "realizations": len(cyc.realizations)}
    # §5.2.2.2: the friction energy "sur un cycle de charge-décharge-recharge à endommagement
    # constant": from the start of unloading ("cycle") on both sides; the lattice also
    # dissipates friction while its cracks form during the first loading, which the
    # continuum (no friction on open cracks) cannot, so "path" compares unlike things
    i_u = cyc.first_turn() if opt.mu0_window == "cycle" else 0
    target = float(cyc.E_mu[-1] - cyc.E_mu[i_u])
    key = "E_mu_cycle" if opt.mu0_window == "cycle" else "E_mu_end"
    if cyc.volume is not None:  # the continuum point stands for the cycle's specimen
        sp = Specimen(length=sp.length, width=cyc.volume / (sp.length * sp.thickness),
                      thickness=sp.thickness)
    friction, mu0 = False, 0.0
    for k in range(opt.crack_passes):
        p_cl = C.with_params(base, closure=True, friction=friction, mu0=mu0)
        e_c = C.strain_at_crack_strain(p_cl, lev)
        unload_to = e_c * cyc.turning[1] / cyc.turning[0]

        def theta_along(a: float, p_cl=p_cl, unload_to=unload_to):
            cl = C.unloading_closure(C.with_params(p_cl, alpha0=a), lev, unload_to,
                                     opt.steps_per_unit)
            return cl["ratio"], cl["theta"]

        x0 = values["alpha0"] if k else direct.value
        inv["alpha0"] = fit_alpha0_driver(x, p, theta_along, x0)
        inv["alpha0"].extra.update(diag)
        inv["alpha0"].extra.update(eps_f_max=lev, direct_sigmoid_fit=direct.value,
                                   direct_sigmoid_residual=direct.residual,
                                   friction_in_fit=friction, mu0_in_fit=mu0, pass_=k + 1)
        values["alpha0"] = alpha0 = inv["alpha0"].value
        log(f"pass {k + 1}: alpha0 = {alpha0:.4g} at eps_f_max = {lev:.3g} "
            f"(residual {inv['alpha0'].residual:.3g}; direct sigmoid fit {direct.value:.4g})")
        if not target > 0:
            log("mu0: the lattice cycle dissipated no friction energy; mu0 not identified")
            break
        p_mu = C.with_params(base, alpha0=alpha0, closure=True, friction=True)
        e_c = C.strain_at_crack_strain(p_mu, lev)
        turning = [e_c * t / cyc.turning[0] for t in cyc.turning]

        def f_mu(m: float, p_mu=p_mu, turning=turning) -> float:
            r = C.friction_energy(C.with_params(p_mu, mu0=m), turning, sp,
                                  opt.mu0_shear_ratio, opt.steps_per_unit)
            return r[key] if r["balance_ok"] else float("nan")

        inv["mu0"] = solve_scalar("mu0", f_mu, target, np.asarray(opt.mu0_grid), opt.mu0_pick)
        inv["mu0"].extra.update(window=opt.mu0_window, lattice_E_mu_turn=float(cyc.E_mu[i_u]),
                                lattice_E_mu_path=float(cyc.E_mu[-1]),
                                lattice_E_mu_first_loading=float(cyc.E_mu[cyc.first_turn()]),
                                volume=sp.V_d)
        values["mu0"] = mu0 = inv["mu0"].value
        friction = True
        log(f"pass {k + 1}: mu0 = {mu0:.4g} (target E_mu = {target:.4g} J, residual "
            f"{inv['mu0'].residual:.3g}, bracketed {inv['mu0'].bracketed}, roots "
            f"{[round(r, 4) for r in inv['mu0'].roots]})")
        curves["friction"] = {"lattice_strain": cyc.strain, "lattice_E_mu": cyc.E_mu,
                              "lattice_turn": cyc.first_turn(), "window": opt.mu0_window,
                              "lattice_E_mu_turn": float(cyc.E_mu[cyc.first_turn()]),
                              "turning": turning, "eps_f_max": lev,
                              "continuum": C.friction_energy(
                                  C.with_params(p_mu, mu0=mu0), turning, sp,
                                  opt.mu0_shear_ratio, opt.steps_per_unit)}
    # fig. 5.9: validation at every level with the final alpha0, mu0
    val = []
    p_fin = C.with_params(base, alpha0=values["alpha0"], mu0=values["mu0"], closure=True,
                          friction=values["mu0"] > 0)
    for c, lv in zip(data.cycles, levels, strict=True):
        xc, pc = c.unloading(opt.closure_proportion)
        e_c = C.strain_at_crack_strain(p_fin, float(lv))
        cl = C.unloading_closure(p_fin, float(lv), e_c * c.turning[1] / c.turning[0],
                                 opt.steps_per_unit)
        th = np.interp(xc, cl["ratio"][::-1], cl["theta"][::-1])
        val.append({"eps_f_max": float(lv), "x": xc, "closed": pc,
                    "rms": float(np.sqrt(np.mean((th - pc) ** 2))),
                    "rms_sigmoid": float(np.sqrt(np.mean((theta_of_ratio(xc, values["alpha0"])
                                                          - pc) ** 2))),
                    "continuum_ratio": cl["ratio"], "continuum_theta": cl["theta"]})
    curves["closure"] = val
