"""``report/report.md``: identified values next to the thesis', residuals, statistics,
figures, run time (identification spec "Deliverable")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from qfwall.identify import figures
from qfwall.identify.chain import Identification

#: thesis values (Grégoire set, chapter 5 §2: §5.2.1, table 5.1, §5.2.1.3, §5.2.2)
THESIS = {"E": 37e9, "nu": 0.21, "eps0": 1.042e-4, "eps0_cv": 0.076, "B0": 4.483e-3,
          "B0_cv": 0.455, "E_E0": 2.023, "E_E0_cv": 0.151, "E_F0": 5.683, "E_F0_cv": 0.278,
          "rho": 0.103, "alpha0": 6.5, "mu0": 2.89,
          "k0": {"consolidation": 4.5, "dissipation": 0.28, "mazars": 0.0}}
#: 2.89 read as sqrt(3 J2) <= mu |I1/3|, expressed on this project's sqrt(J2)/tr scale
MU0_THESIS_ON_OUR_SCALE = 2.89 / (3.0 * math.sqrt(3.0))


def _g(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.4g}"


def _explain(res: Identification, meta: dict) -> dict[str, str]:
    st, inv = res.stats, res.inverses
    n = st["eps0"]["n"]
    lat = meta.get("lattice", {})
    size = lat.get("particles_across", "?")
    ex = {}
    el = inv["elastic"]
    E_lat = meta.get("E_lattice", float("nan"))
    ex["E"] = (f"least squares of the continuum elastic response on the first "
               f"{el.extra.get('points', '?')} point(s) of the mean central-zone stress-strain "
               f"curve (residual above); the lattice's own measure (mean over realizations of "
               f"the first-step E) is {_g(E_lat / 1e9)} GPa - a mean of ratios vs the ratio of "
               f"mean curves. Lattice of {size} particles across (thesis: >= 50); the beam "
               "inertia is read as rectangular (lattice spec: E = 37.6 GPa, nu = 0.18 on 50 x 50 "
               "with this set); the thesis' printed inertia cannot be used (negative nu).")
    ex["nu"] = ("the lattice's own lateral contraction (no recalibration of the beam inertia "
                "factor alpha on nu = 0.21 is done here); the rectangular-inertia reading gives "
                "a lower nu than the thesis' (lattice spec: 0.18 on 50 x 50; lower still on "
                "this campaign's central gauge).")
    ex["eps0"] = (f"eq. 5.4 on {n} realizations (thesis: 200) with E_E0 read by the "
                  f"'{res.options.E_E0_rule}' rule (E_E0 = {_g(st['E_E0']['mean'])} J vs the "
                  f"thesis' 2.023 J) and E = {_g(res.values['E'] / 1e9)} GPa; eps0 scales as "
                  "sqrt(E_E0/E), so the lower E_E0 and lower E compensate here.")
    dd = st["E_F0"]["mean"] - st["E_E0"]["mean"] * res.values["h_c"] / res.values["h_d"]
    ex["B0"] = (f"eq. 5.6 per realization at h_c, then the mean. E_F0 = "
                f"{_g(st['E_F0']['mean'])} J (thesis 5.683 J): B0 ~ 1/(E_F0 - (h_c/h_d) E_E0) "
                f"and that difference is {_g(dd)} J here vs 3.66 J from the thesis' means; "
                "B0 is convex in it (Jensen), so the mean of B0 exceeds B0 of the mean energies "
                f"({_g(st['B0_of_means'])}). The thesis' own table 5.1 is not consistent with "
                "eq. 5.6: its mean energies (2.023 J, 5.683 J) give 5.46e-3, not 4.483e-3. "
                "E_F0 is the fracture energy at the last step of each realization.")
    ex["alpha0"] = "no lattice load-unload cycle in the campaign: alpha0 not identified"
    ex["mu0"] = ("not identified: no lattice cycle, or the lattice cycle dissipated no friction "
                 "energy over the compared window (mu0.window)")
    ex.update(_explain_cracks(res, meta))
    ex.update(_explain_k0(res, meta))
    return ex


def _explain_cracks(res: Identification, meta: dict) -> dict[str, str]:
    inv, ex = res.inverses, {}
    a = inv.get("alpha0")
    cr = meta.get("cracks", {})
    rot = cr.get("rotation_alpha")
    if a is not None:
        e = a.extra
        ex["alpha0"] = (
            f"driver-based least squares along the same unloading at eps_f_max = "
            f"{_g(e.get('eps_f_max'))} (plain sigmoid fit of eq. 4.70: "
            f"{_g(e.get('direct_sigmoid_fit'))}), on the mean of {e.get('realizations', '?')} "
            f"lattice cycle(s) with the top-support rotation alpha = {_g(rot)} of eq. 3.4. "
            "Abscissa on both sides: eps / eps_u (= tr eps_f / I_max of the continuum at "
            "constant damage). Proportion compared: "
            + ("the fraction of the cracks open at the start of unloading that have closed "
               f"('opened'); {_g(e.get('broken_at_turn'))} of the broken beams are already "
               "in contact at the tensile turning point (the continuum's theta is ~0 there), "
               f"{_g(e.get('broken_at_end'))} at the end of unloading; with the raw ratio "
               f"closed pairs / broken beams the sigmoid fit gives "
               f"{_g(e.get('sigmoid_fit_broken'))}. "
               if e.get("proportion") == "opened" else
               "closed pairs / broken beams ('broken'). ")
            + f"Largest change of the proportion between two steps: "
            f"{_g(e.get('largest_step_change'))}; it crosses 0.5 at eps/eps_u = "
            f"{_g(e.get('x_at_half'))} (eq. 4.70: 0). "
            "Without the rotation (alpha = 0) the lattice's crack faces fit back exactly and "
            "nearly all cracks close in one step at zero strain (session-1 alpha0 = 92, and "
            "demos/identify/diagnostics/closure_rotation.py, 0.1 m square: 0.18 -> 0.89 between "
            "eps/eps_u = +0.019 and -0.019, two 5e-6 steps), "
            "as the thesis reports without perturbation (fig. 3.36a); the thesis keeps the "
            "rotation for every reference cycle (end of §3.6.1). The rotation amplitude is "
            "not printed in the thesis (it follows Nouailletas' measurement, fig. 3.43), so "
            "alpha0 depends on this choice.")
    m = inv.get("mu0")
    if m is not None:
        e = m.extra
        frac = (100 * m.target / np.nanmax(m.response)
                if m.response is not None and np.isfinite(m.response).any() else float("nan"))
        ex["mu0"] = (
            "Conventions differ: this project's cone is sqrt(J2) <= -mu0 tr(sigma_f) "
            "(continuum spec §2); the thesis' 2.89 read as sqrt(3 J2) <= mu |I1/3| is "
            f"{MU0_THESIS_ON_OUR_SCALE:.3f} on this scale. Target: the lattice friction energy "
            + ("from the start of unloading to the end of the reload (§5.2.2.2, 'at constant "
               f"damage'): {_g(m.target)} J of the {_g(e.get('lattice_E_mu_path'))} J of the "
               f"whole path, {_g(e.get('lattice_E_mu_first_loading'))} J being dissipated "
               "during the first loading, while cracks form (the continuum has no friction on "
               "open cracks); "
               if e.get("window") == "cycle" else
               f"over the whole path: {_g(m.target)} J; ")
            + f"same path ratios and same volume ({_g(e.get('volume'))} m3) on both sides. "
            "A near-uniaxial closed crack never slides for mu0 > 1/sqrt(3) = 0.577, so "
            "E_mu(mu0) rises from 0 at mu0 = 0 and drops to 0 near 0.58"
            + (f"; roots {', '.join(_g(r) for r in m.roots)}, the "
               f"'{res.options.mu0_pick}' one kept" if len(m.roots) > 1 else "")
            + ("; the lattice energy is out of the continuum's reach (closest value, not "
               "bracketed)" if not m.bracketed else "")
            + (f"; {e['rejected']} scanned value(s) violated the energy balance and were "
               "excluded" if e.get("rejected") else "")
            + f". The target is {frac:.2g} % of the continuum's largest cycle friction energy: "
            "the lattice's cracks slide little in a uniaxial cycle compared with the "
            "continuum's, whose deviatoric crack stress at small mu0 slides freely; the root "
            "then sits where E_mu vanishes, just below 1/sqrt(3), set by the cone geometry "
            "more than by the energy - as the thesis' value read on this scale (0.556).")
    return ex


def _explain_k0(res: Identification, meta: dict) -> dict[str, str]:
    inv, ex = res.inverses, {}
    for form in ("consolidation", "dissipation"):
        if f"k0_{form}" in inv:
            r = inv[f"k0_{form}"]
            ex[f"k0_{form}"] = (f"{form} from the lattice {r.extra['test']} peak "
                                f"{r.target / 1e6:.3g} MPa; the continuum peak spans "
                                f"{np.nanmin(r.response) / 1e6:.3g}-"
                                f"{np.nanmax(r.response) / 1e6:.3g} MPa "
                                f"over k0 in [{r.grid[0]:.3g}, {r.grid[-1]:.3g}]"
                                + ("" if r.bracketed else " (not reached: closest k0)") + "."
                                + _no_peak(r))
    k = inv.get("k0")
    if k is None:
        ex["k0"] = "no lattice test for this formulation"
        return ex
    e = k.extra
    kc = meta.get("k0_case", {})
    if e.get("test") == "shear":
        ex["k0"] = (
            "Not identifiable from the shear peak in this project's reading: with "
            "D = 1 - (Y0/Y) exp(-(B0/kappa)(Y - Y0)) the stress after the threshold is the "
            "threshold stress times exp(-(B0/kappa)(Y - Y0)) <= 1, so kappa (k0) only slows "
            "the softening and the simple-shear peak is the threshold E eps0/(1 + nu) = "
            f"{_g(e.get('continuum_shear_threshold', float('nan')) / 1e6)} MPa for every k0 "
            f"(scan: {np.nanmin(k.response) / 1e6:.3g}-{np.nanmax(k.response) / 1e6:.3g} MPa "
            f"over k0 in [{k.grid[0]:.3g}, {k.grid[-1]:.3g}]). The thesis' eq. 4.61 instead "
            "'retarde l'apparition du pic' (§4.4.3): a difference of model reading, not of "
            f"data. The lattice simple-shear peak is {_g(k.target / 1e6)} MPa, "
            f"{_g(k.target / e.get('lattice_tension_peak', float('nan')))} x its tension peak "
            f"({_g(e.get('lattice_tension_peak', float('nan')) / 1e6)} MPa; continuum ratio "
            "1/(1 + nu)): the same macroscopic conditions (eps_yy = 0 by the held top "
            "platen, free lateral faces) but rigid platens on two particle layers and a "
            f"{_g(kc.get('size') or meta.get('lattice', {}).get('width'))} m square: once the "
            "inclined cracks open, the blocked dilatancy puts the struts between them in "
            "compression and they keep carrying shear, which a scalar isotropic damage at "
            "eps_yy = 0 cannot (see demos/identify/diagnostics for the vertical reaction). "
            "The closest k0 of the scan is reported." + _no_peak(k))
    else:
        ex["k0"] = (f"from the lattice compression peak {_g(k.target / 1e6)} MPa; the "
                    f"continuum peak spans {np.nanmin(k.response) / 1e6:.3g}-"
                    f"{np.nanmax(k.response) / 1e6:.3g} MPa over k0 in "
                    f"[{k.grid[0]:.3g}, {k.grid[-1]:.3g}]." + _no_peak(k))
    return ex


def _no_peak(r) -> str:
    if not r.extra.get("lattice_peak_at_end"):
        return ""
    return (f" Caution: the mean lattice {r.extra.get('test')} curve has no peak before the end "
            f"of the test ({_g(r.extra.get('lattice_test_end'))}): its 'peak' is the stress at "
            "the end, a lower bound, and this k0 only says where the continuum reaches that "
            "stress.")


def write_report(res: Identification, out: Path, meta: dict) -> Path:
    """Figures and ``report.md`` in ``out`` (created)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = [figures.tension(res, out)]
    if res.stats["eps0"]["n"] >= 3:
        figs.append(figures.histograms(res, out))
    for f in (figures.closure, figures.friction, figures.k0):
        name = f(res, out)
        if name:
            figs.append(name)
    v, st, inv = res.values, res.stats, res.inverses
    ex = _explain(res, meta)
    k0_t = THESIS["k0"][v["formulation"]]
    rows = [("E (GPa)", v["E"] / 1e9, THESIS["E"] / 1e9, "elastic", ex["E"]),
            ("nu", v["nu"], THESIS["nu"], "elastic", ex["nu"]),
            ("eps0 (mean)", v["eps0"], THESIS["eps0"], None, ex["eps0"]),
            (f"B0 at h_c = {v['h_c']} m (m3/J)", v["B0"], THESIS["B0"], None, ex["B0"]),
            ("alpha0", v["alpha0"], THESIS["alpha0"], "alpha0", ex["alpha0"]),
            ("mu0 (sqrt(J2)/tr scale)", v["mu0"], THESIS["mu0"], "mu0", ex["mu0"]),
            (f"k0 ({v['formulation']})", v["k0"], k0_t, "k0", ex["k0"])]
    for form in ("consolidation", "dissipation"):
        if f"k0_{form}" in inv:
            rows.append((f"k0 ({form}, for comparison)", inv[f"k0_{form}"].value,
                         THESIS["k0"][form], f"k0_{form}", ex[f"k0_{form}"]))
    L = ["# Identification of the continuum parameters from the lattice", ""]
    meta_l = meta.get("lattice", {})
    L += [f"Lattice set: **{meta_l.get('set', '?')}**; campaign: "
          f"**{meta.get('realizations', '?')} realizations** of the tension test on a "
          f"{meta_l.get('width', '?')} x {meta_l.get('height', '?')} m specimen "
          f"(l_p = {meta_l.get('l_p', '?')} m, {meta_l.get('particles_across', '?')} particles "
          f"across; thesis: 200 realizations, 50 particles across); "
          f"{meta.get('cycle_realizations', '?')} realization(s) per load-unload cycle on a "
          f"{meta_l.get('cycle_size', '?')} m square, {meta.get('peak_realizations', '?')} per "
          f"shear / compression test on a {meta_l.get('peak_size', '?')} m square. "
          f"Run time of the chain: **{meta.get('elapsed', float('nan')):.1f} s** "
          f"(lattice {meta.get('elapsed_lattice', float('nan')):.1f} s, identification "
          f"{meta.get('elapsed_identify', float('nan')):.1f} s)"
          + (f"; lattice records reused from `{meta['lattice_reused_from']}` (their run time "
             "counted)" if meta.get("lattice_reused_from") else "") + ".", ""]
    L += ["## Identified values next to the thesis'", "",
          "| parameter | identified | thesis | residual of its inverse analysis "
          "| why they differ |",
          "|---|---|---|---|---|"]
    for name, val, th, key, why in rows:
        r = inv.get(key) if key else None
        rtxt = f"{r.residual:.3g}" + ("" if r.bracketed else " (not bracketed)") if r else \
            "energy equivalence (exact)"
        L.append(f"| {name} | {_g(val)} | {_g(th)} | {rtxt} | {why} |")
    L += ["", f"The thesis' mu0 = 2.89, if it meant sqrt(3 J2) and I1/3, is "
          f"{MU0_THESIS_ON_OUR_SCALE:.3f} on this project's scale.", ""]
    L += ["## Inverse analyses", "", "| analysis | value | residual | definition | reached |",
          "|---|---|---|---|---|"]
    for k, r in inv.items():
        L.append(f"| {k} | {_g(r.value)} | {r.residual:.3g} | {r.residual_def} | "
                 f"{'yes' if r.bracketed else 'no'} |")
    L += ["", "## Statistics over the realizations (table 5.1)", "",
          "| quantity | mean | cv | thesis mean | thesis cv |", "|---|---|---|---|---|"]
    for q, tm, tc in (("E_E0", THESIS["E_E0"], THESIS["E_E0_cv"]),
                      ("E_F0", THESIS["E_F0"], THESIS["E_F0_cv"]),
                      ("eps0", THESIS["eps0"], THESIS["eps0_cv"]),
                      ("B0", THESIS["B0"], THESIS["B0_cv"]), ("G_F", None, None)):
        L.append(f"| {q} | {_g(st[q]['mean'])} | {_g(st[q]['cv'])} | {_g(tm)} | {_g(tc)} |")
    c = st["correlation"]
    L += ["", f"Correlation of E_E0 and E_F0: cov = {_g(c['cov_E_E0_E_F0'])} J^2, rho = "
          f"{_g(c['rho_E_E0_E_F0'])} (thesis: 0.047, 0.103).", ""]
    if res.fits:
        L += ["Fitted laws (maximum likelihood, Kolmogorov-Smirnov goodness of fit):", "",
              "| quantity:law | parameters (scipy) | KS | p-value |", "|---|---|---|---|"]
        for k, f in res.fits.items():
            L.append(f"| {k} | {', '.join(_g(p) for p in f.params)} | {f.ks:.3f} | "
                     f"{f.p_value:.3f} |")
        L.append("")
    if res.curves.get("closure"):
        L += ["Closure validation at every eps_f_max (fig. 5.9): RMS of continuum theta - "
              "lattice proportion: " + ", ".join(f"{x['eps_f_max']:.2e}: {x['rms']:.3f}"
                                                 for x in res.curves["closure"]), ""]
    L += ["## Figures", ""] + [f"![{f}]({f})" for f in figs] + [""]
    (out / "report.md").write_text("\n".join(L))
    return out / "report.md"
