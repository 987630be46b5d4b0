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
    a = inv.get("alpha0")
    clo = res.curves.get("closure") or []
    lo = [float(v["closed"][v["x"] > 0.2].mean()) for v in clo if (v["x"] > 0.2).any()]
    hi = [float(v["closed"][v["x"] < -0.2].mean()) for v in clo if (v["x"] < -0.2).any()]
    ex["alpha0"] = ("driver-based least squares along the same unloading, with the mu0 found"
                    + (f" (the plain sigmoid fit on the axial ratio gives "
                       f"{_g(a.extra.get('direct_sigmoid_fit'))})" if a else "")
                    + ". The lattice proportion (contacts / broken beams) is not a sigmoid from "
                    "0 to 1 here: "
                    + (f"{min(lo):.2f}-{max(lo):.2f} of the broken beams are in contact while the "
                       f"cracks are open and {min(hi):.2f}-{max(hi):.2f} once closed, with a jump "
                       "at zero crack strain; the fit then makes the sigmoid as steep as the "
                       "jump (large alpha0) and the residual stays ~0.1. " if lo and hi else "")
                    + "Few realizations on a small cycle specimen (one or two macro-cracks) give "
                    "an abrupt closure; the thesis averaged 50 realizations of the 0.1 m square "
                    "(many cracks closing at different strains: a smooth sigmoid).")
    m = inv.get("mu0")
    ex["mu0"] = ("Conventions differ: this project's cone is sqrt(J2) <= -mu0 tr(sigma_f) "
                 "(continuum spec §2); the thesis' 2.89 read as sqrt(3 J2) <= mu |I1/3| is "
                 f"{MU0_THESIS_ON_OUR_SCALE:.3f} on this scale. A near-uniaxial closed crack "
                 "never slides for mu0 > 1/sqrt(3) = 0.577, so E_mu(mu0) rises from 0 at mu0 = 0 "
                 "and drops to 0 near 0.58: two roots in general"
                 + (f" ({', '.join(_g(r) for r in m.roots)}); the '{res.options.mu0_pick}' one is "
                    "kept" if m and len(m.roots) > 1 else "")
                 + (". The lattice friction energy is out of the continuum's reach: the "
                    "closest value is reported (not bracketed)." if m and not m.bracketed
                    else ".")
                 + (f" {m.extra['rejected']} scanned mu0 value(s) gave a continuum friction "
                    "energy above the work put in (energy balance violated: a non-physical "
                    "material-kernel response at small mu0); they are excluded."
                    if m is not None and m.extra.get("rejected") else "")
                 + (f" The lattice target ({_g(m.target)} J) is "
                    f"{100 * m.target / max(np.nanmax(m.response), 1e-300):.2g} % of the "
                    "continuum's "
                    "largest cycle friction energy, so the root sits where the continuum's "
                    "E_mu vanishes, just below 1/sqrt(3): mu0 is then set by the cone geometry "
                    "more than by the lattice energy - as the thesis' own value read on this "
                    "scale (0.556)." if m is not None and m.response is not None
                    and m.target < 0.2 * np.nanmax(m.response) else ""))
    for form in ("consolidation", "dissipation"):
        if f"k0_{form}" in inv:
            r = inv[f"k0_{form}"]
            ex[f"k0_{form}"] = (f"{form} from the lattice {r.extra['test']} peak "
                                f"{r.target / 1e6:.3g} MPa; the continuum peak spans "
                                f"{r.response.min() / 1e6:.3g}-{r.response.max() / 1e6:.3g} MPa "
                                f"over k0 in [{r.grid[0]:.3g}, {r.grid[-1]:.3g}]"
                                + ("" if r.bracketed else " (not reached: closest k0)") + ".")
    k = inv.get("k0")
    ex["k0"] = ("In this project's reading the consolidation formulation leaves the peak at the "
                "damage threshold (it only slows the post-peak softening), so the simple-shear "
                "peak barely depends on k0 and the inverse analysis is weak; the dissipation "
                "formulation raises the compression peak with k0 and forbids compressive "
                "failure near k0 = 0.5 (continuum spec §1). The k0 runs use closure "
                f"{'on' if res.options.k0_closure else 'off'} (with closure on, the scalar theta "
                "restores the full stiffness in compression and half of it at zero crack trace, "
                "so neither test has a peak)."
                + ("" if k is None or k.bracketed else " Here the lattice peak is outside the "
                   "continuum's range over the scanned k0: the closest k0 is reported.")
                + ("" if k is None or k.response is None else
                   f" Over k0 in [{k.grid[0]:.3g}, {k.grid[-1]:.3g}] the continuum "
                   f"{k.extra.get('test', '')} peak spans {k.response.min() / 1e6:.3g}-"
                   f"{k.response.max() / 1e6:.3g} MPa against the lattice's "
                   f"{k.target / 1e6:.3g} MPa."))
    return ex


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
