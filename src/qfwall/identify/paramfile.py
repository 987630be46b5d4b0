"""``parameters.toml``: the identified continuum parameters, readable by ``qfwall run``.

Layout:

* ``[material]`` - usable verbatim as a ``[materials.NAME]`` table of a ``qfwall run`` case
  (keys of :data:`qfwall.cases.run.MATERIAL`, hence of ``MaterialParams.from_mapping``):
  ``E, nu, eps0, k0, formulation, alpha0, mu0, closure, friction``, softening either as
  ``G_F`` (regularised per element, eq. 4.63-4.64; default, as the thesis re-evaluates B0
  with the mesh size, §5.3.2) or as ``B0`` at ``h_c``, and the random laws
  ``eps0_law/eps0_cv``, ``B0_law/B0_cv`` (§5.2.1.4).
* ``[elasticity]``, ``[damage]``, ``[damage.eps0]``, ``[damage.B0]``, ``[cracks]`` - every
  value with its statistics and the residual of the inverse analysis behind it.
* ``[provenance]`` - lattice set, campaign size, seeds, run time.
"""

from __future__ import annotations

from pathlib import Path

from qfwall.cases.config import dump_toml
from qfwall.identify.chain import Identification

SOFTENING = ("G_F", "B0")


def _clean(d: dict) -> dict:
    """Drop None / non-TOML values, cast numpy scalars."""
    out = {}
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            out[k] = _clean(v)
        elif isinstance(v, (list, tuple)):
            out[k] = [float(x) if hasattr(x, "__float__") and not isinstance(x, bool) else x
                      for x in v]
        elif isinstance(v, (bool, str, int)):
            out[k] = v
        else:
            out[k] = float(v)
    return out


def material_table(res: Identification, softening: str = "G_F") -> dict:
    """The ``[material]`` table (a ``qfwall run`` material)."""
    if softening not in SOFTENING:
        raise ValueError(f"output.softening = {softening!r}: valid values are "
                         f"{', '.join(SOFTENING)}")
    v, st = res.values, res.stats
    m = {"E": v["E"], "nu": v["nu"], "eps0": v["eps0"], "k0": v["k0"],
         "formulation": v["formulation"], "alpha0": v["alpha0"], "mu0": v["mu0"],
         "closure": True, "friction": v["mu0"] > 0}
    if softening == "G_F":
        m["G_F"] = v["G_F"]
        m["B0"] = 0.0
    else:
        m["B0"] = v["B0"]
    cv_e, cv_b = st["eps0"]["cv"], st["B0"]["cv"]
    if st["eps0"]["n"] >= 3 and 0 < cv_e < 1:
        m["eps0_law"], m["eps0_cv"] = "normal", cv_e
    if st["B0"]["n"] >= 3 and 0 < cv_b < 1:
        m["B0_law"], m["B0_cv"] = res.options.B0_law, cv_b
    return _clean(m)


def parameter_document(res: Identification, provenance: dict, softening: str = "G_F") -> dict:
    v, st, inv = res.values, res.stats, res.inverses
    el = inv["elastic"]
    doc = {
        "material": material_table(res, softening),
        "elasticity": {"E": v["E"], "nu": v["nu"], "residual": el.residual,
                       "residual_definition": el.residual_def},
        "damage": {
            "formulation": v["formulation"], "k0": v["k0"], "G_F": v["G_F"],
            "G_F_cv": st["G_F"]["cv"], "h_c": v["h_c"], "B0_at_h_c": v["B0"],
            "B0_of_mean_energies": st["B0_of_means"], "E_E0_rule": res.options.E_E0_rule,
            "E_E0_mean": st["E_E0"]["mean"], "E_E0_cv": st["E_E0"]["cv"],
            "E_F0_mean": st["E_F0"]["mean"], "E_F0_cv": st["E_F0"]["cv"],
            "rho_E_E0_E_F0": st["correlation"]["rho_E_E0_E_F0"],
            "eps0": {"mean": st["eps0"]["mean"], "cv": st["eps0"]["cv"],
                     "distribution": "normal", "n": st["eps0"]["n"]},
            "B0": {"mean": st["B0"]["mean"], "cv": st["B0"]["cv"],
                   "distribution": res.options.B0_law, "h_c": v["h_c"], "n": st["B0"]["n"]},
        },
        "cracks": {"alpha0": v["alpha0"], "mu0": v["mu0"],
                   "mu0_scale": "sqrt(J2)/tr (continuum spec §2)"},
    }
    for key in ("eps0:normal", f"B0:{res.options.B0_law}"):
        if key in res.fits:
            name = key.split(":")[0]
            f = res.fits[key]
            doc["damage"][name].update(fit_params=list(f.params), ks=f.ks, ks_p_value=f.p_value)
    for name in ("alpha0", "mu0", "k0"):
        if name in inv:
            r = inv[name]
            sec = doc["damage"] if name == "k0" else doc["cracks"]
            sec[f"{name}_residual"] = r.residual
            sec[f"{name}_bracketed"] = r.bracketed
            if name == "k0":
                sec["k0_test"] = r.extra.get("test", "")
    for form in ("consolidation", "dissipation"):
        if f"k0_{form}" in inv:
            r = inv[f"k0_{form}"]
            doc["damage"][f"k0_if_{form}"] = r.value
            doc["damage"][f"k0_if_{form}_residual"] = r.residual
            doc["damage"][f"k0_if_{form}_bracketed"] = r.bracketed
    doc["provenance"] = provenance
    return _clean(doc)


def write_parameters(path: Path, res: Identification, provenance: dict,
                     softening: str = "G_F") -> dict:
    doc = parameter_document(res, provenance, softening)
    head = ("# Continuum parameters identified from the lattice (qfwall identify).\n"
            "# [material] is a qfwall-run material: copy it as [materials.NAME] in a case.\n")
    Path(path).write_text(head + dump_toml(doc))
    return doc
