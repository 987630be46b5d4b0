"""``qfwall identify CASE.toml --out DIR [--set section.key=value ...]``.

Runs the lattice virtual tests (tension campaign, load-unload cycles, simple shear /
compression), identifies the continuum parameters (thesis chapter 5 §2, identification
spec) and writes ``DIR/parameters.toml`` (its ``[material]`` table is a ``qfwall run``
material), ``DIR/report/report.md`` with its figures, ``DIR/identification.json`` (every
number of the report), ``DIR/case.toml`` (resolved) and ``DIR/log.txt``.
``qfwall identify --keys`` prints every key with its default and doc.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np

from qfwall.cases.config import (
    CaseError,
    Key,
    add_case_arguments,
    case_from_args,
    document,
    in_range,
    non_negative,
    positive,
    resolve,
)
from qfwall.cases.output import RunLog, prepare_out


def _positive_int(x: int) -> str | None:
    return None if x >= 1 else "must be >= 1"


def _levels(x: list) -> str | None:
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in x):
        return "must be a list of positive crack strains"
    return None


_SETS = ("gregoire", "schlangen", "fenwick", "vonk", "nouailletas")

SCHEMA = {
    "title": Key("", "free text", str),
    "lattice": {
        "set": Key("gregoire", "lattice parameter set (tables 3.1-3.5)", str, choices=_SETS),
        "E_bar": Key(0.0, "beam Young's modulus (Pa); 0 = the set's value", float,
                     check=non_negative),
        "lambda_eps": Key(0.0, "Weibull scale of the extension threshold; 0 = the set's",
                          float, check=non_negative),
        "alpha": Key(0.83, "beam inertia factor alpha", float, check=positive),
        "lambda_theta": Key(1.85e-3, "Weibull scale of the rotation threshold", float,
                            check=positive),
        "k": Key(1.4, "Weibull shape k", float, check=positive),
        "mu": Key(0.7, "Coulomb friction between particles", float, check=non_negative),
        "l_p": Key(0.002, "particle size (m)", float, check=positive),
        "width": Key(0.1, "specimen width (m), across the load", float, check=positive),
        "height": Key(0.1, "specimen height (m), along the load (= h_d)", float, check=positive),
        "randomness": Key(1.0, "randomness of the particle centres", float,
                          check=in_range(0.0, 1.0)),
        "contact": Key(True, "frictional contact in the lattice (needed by alpha0, mu0)", bool),
    },
    "campaign": {
        "realizations": Key(50, "tension realizations (thesis: 200)", int, check=_positive_int),
        "cycle_realizations": Key(10, "realizations of each load-unload cycle", int,
                                  check=_positive_int),
        "peak_realizations": Key(10, "realizations of the shear / compression test", int,
                                 check=_positive_int),
        "seed": Key(1, "first seed (realization i uses seed + i)", int, check=non_negative),
        "workers": Key(2, "parallel processes", int, check=_positive_int),
    },
    "tension": {
        "strain_max": Key(3e-3, "end of the tension test (thesis: 3e-3, §5.2.1)", float,
                          check=positive),
        "increment": Key(2e-6, "strain increment of the lattice tension test", float,
                         check=positive),
        "steps": Key(3000, "steps of the continuum tension (fig. 5.3)", int, check=_positive_int),
        "contact": Key(True, "lattice contact in the tension test (friction is negligible "
                       "there, §5.2.1; false is faster)", bool),
    },
    "damage": {
        "formulation": Key("consolidation", "damage formulation", str,
                           choices=("mazars", "dissipation", "consolidation")),
        "h_c": Key(0.1, "element size h_c at which B0 is stated (m), eq. 5.6", float,
                   check=positive),
        "E_E0_rule": Key("peak_stress", "how E_E0 is read: at the stress peak or the elastic "
                         "energy peak", str, choices=("peak_stress", "peak_energy")),
        "B0_law": Key("weibull", "law of B0 written to the parameter file", str,
                      choices=("weibull", "lognormal")),
    },
    "cracks": {
        "levels": Key([1e-4, 2e-4, 4e-4], "crack strains eps_f_max of the load-unload cycles "
                      "(figs. 5.8-5.9); [] = no alpha0/mu0", list, check=_levels),
        "reference": Key(2e-4, "eps_f_max at which alpha0 and mu0 are identified (§5.2.2)",
                         float, check=positive),
        "proportion": Key("opened", "lattice closed-crack proportion compared with theta: "
                          "'opened' = fraction of the cracks open at the start of unloading "
                          "that have closed; 'broken' = closed pairs / all broken beams",
                          str, choices=("opened", "broken")),
        "unload_ratio": Key(-1.0, "unloading end / unloading start strain", float,
                            check=in_range(-5.0, 1.0, hi_open=True)),
        "increment": Key(5e-6, "strain increment of the lattice cycles", float, check=positive),
        "size": Key(0.0, "side (m) of the square specimen of the cycles; 0 = the lattice's "
                    "(a smaller one is cheaper; E_mu is compared per its volume)", float,
                    check=non_negative),
        "rotation_alpha": Key(0.0, "rotation perturbation alpha of eq. 3.4 in the lattice cycle",
                              float, check=non_negative),
        "passes": Key(2, "alpha0 <-> mu0 passes (friction changes the continuum closure)", int,
                      check=_positive_int),
        "steps_per_unit": Key(1e6, "continuum steps per unit axial strain along the cycles",
                              float, check=positive),
    },
    "mu0": {
        "min": Key(0.02, "smallest mu0 scanned", float, check=positive),
        "max": Key(1.0, "largest mu0 scanned", float, check=positive),
        "points": Key(30, "mu0 values scanned (fig. 5.10)", int, check=_positive_int),
        "pick": Key("largest", "root kept when E_mu(mu0) = target has several", str,
                    choices=("largest", "smallest")),
        "window": Key("cycle", "friction energy compared from the start of unloading "
                      "('cycle', §5.2.2.2: at constant damage) or over the whole path "
                      "('path', with the first loading)", str, choices=("cycle", "path")),
        "shear_ratio": Key(0.0, "continuum cycle: shear gamma_xy per unit loading strain", float,
                           check=non_negative),
    },
    "k0": {
        "max": Key(0.0, "largest k0 scanned; 0 = 12 (consolidation) / 0.5 (dissipation)",
                   float, check=non_negative),
        "points": Key(25, "k0 values scanned", int, check=_positive_int),
        "closure": Key(False, "closure and friction on in the continuum k0 runs", bool),
        "both_tests": Key(True, "run both lattice shear and compression (report figure)", bool),
        "shear_gamma_max": Key(3e-3, "end of the simple-shear test (gamma)", float,
                               check=positive),
        "compression_strain_min": Key(-6e-3, "end of the compression test", float,
                                      check=lambda x: None if x < 0 else "must be < 0"),
        "increment": Key(1e-5, "strain increment of the lattice shear / compression tests",
                         float, check=positive),
        "contact": Key(True, "lattice contact in the shear / compression tests", bool),
        "size": Key(0.0, "side (m) of the square specimen of the shear / compression tests; "
                    "0 = the lattice's", float, check=non_negative),
        "k_p": Key(0.0, "support adhesion of the compression test (§4.4.1: 0)", float,
                   check=in_range(0.0, 1.0)),
    },
    "output": {
        "softening": Key("G_F", "softening in [material]: G_F (per element) or B0 (at h_c)",
                         str, choices=("G_F", "B0")),
    },
}


def configure(parser: argparse.ArgumentParser) -> None:
    add_case_arguments(parser)
    parser.add_argument("--lattice-from", metavar="DIR",
                        help="reuse the lattice records (lattice_data.pkl) of an earlier run "
                        "in DIR instead of running the campaigns")


def campaign_of(case: dict):
    from qfwall.identify.lattice_runs import Campaign
    from qfwall.lattice.spec import PARAMETER_SETS

    lat = case["lattice"]
    ps = PARAMETER_SETS[lat["set"]]
    material = {"E_bar": lat["E_bar"] or ps["E_bar"],
                "lambda_eps": lat["lambda_eps"] or ps["lambda_eps"],
                "alpha": lat["alpha"], "lambda_theta": lat["lambda_theta"], "k": lat["k"],
                "mu": lat["mu"]}
    specimen = {"width": lat["width"], "height": lat["height"], "l_p": lat["l_p"],
                "randomness": lat["randomness"]}
    return Campaign(material, specimen, {"contact": lat["contact"]},
                    seed=case["campaign"]["seed"], workers=case["campaign"]["workers"])


def chain_options(case: dict):
    from qfwall.identify.chain import K0_GRIDS, ChainOptions

    d, c, m, k = case["damage"], case["cracks"], case["mu0"], case["k0"]
    if m["max"] <= m["min"]:
        raise CaseError(f"mu0.max = {m['max']!r}: must exceed mu0.min = {m['min']!r}")
    k_max = k["max"] or K0_GRIDS.get(d["formulation"], (0.0, 1.0))[-1]
    return ChainOptions(
        formulation=d["formulation"], h_c=d["h_c"], E_E0_rule=d["E_E0_rule"],
        B0_law=d["B0_law"], alpha0_level=c["reference"], closure_proportion=c["proportion"],
        mu0_grid=tuple(np.linspace(m["min"], m["max"], m["points"])), mu0_pick=m["pick"],
        mu0_shear_ratio=m["shear_ratio"], mu0_window=m["window"],
        k0_grid=tuple(np.linspace(0.0, k_max, k["points"])),
        k0_closure=k["closure"], tension_steps=case["tension"]["steps"],
        shear_gamma_max=k["shear_gamma_max"], compression_strain_min=k["compression_strain_min"],
        steps_per_unit=c["steps_per_unit"], crack_passes=c["passes"])


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def run_identify(case: dict, out: Path, log=print, lattice_from: Path | None = None) -> dict:
    """The whole chain on a resolved case; returns the parameter document. The lattice
    records are saved as ``out/lattice_data.pkl``; ``lattice_from`` reuses such a file."""
    from qfwall.identify.chain import identify
    from qfwall.identify.lattice_runs import collect
    from qfwall.identify.paramfile import write_parameters
    from qfwall.identify.report import write_report

    t0 = time.perf_counter()
    camp = campaign_of(case)
    opt = chain_options(case)
    if lattice_from is not None:
        src = Path(lattice_from) / "lattice_data.pkl"
        if not src.is_file():
            raise CaseError(f"--lattice-from {str(lattice_from)!r}: no lattice_data.pkl there")
        with open(src, "rb") as fh:
            data = pickle.load(fh)
        log(f"lattice records read from {src} (campaign settings of that run apply)")
        reused = sum(data.meta.get("timers", {}).values())
    else:
        data = collect(camp, case, opt.formulation, log)
        reused = None
    with open(out / "lattice_data.pkl", "wb") as fh:
        pickle.dump(data, fh)
    t1 = time.perf_counter()
    res = identify(data, opt, log)
    t2 = time.perf_counter()
    lat = case["lattice"]
    meta = {"realizations": case["campaign"]["realizations"],
            "cycle_realizations": case["campaign"]["cycle_realizations"] if data.cycles else 0,
            "peak_realizations": case["campaign"]["peak_realizations"],
            "lattice": {"set": lat["set"], "width": lat["width"], "height": lat["height"],
                        "l_p": lat["l_p"],
                        "particles_across": int(round(min(lat["width"], lat["height"])
                                                      / lat["l_p"])),
                        "cycle_size": case["cracks"]["size"] or lat["width"],
                        "peak_size": case["k0"]["size"] or lat["width"]},
            "cracks": {k: case["cracks"][k] for k in ("rotation_alpha", "proportion",
                                                       "unload_ratio", "levels")},
            "k0_case": {k: case["k0"][k] for k in ("contact", "size", "k_p")},
            "elapsed_lattice": t1 - t0 if reused is None else reused,
            "elapsed_identify": t2 - t1, "lattice_reused_from": str(lattice_from or ""),
            "lattice_timers": data.meta.get("timers", {}), "E_lattice": data.meta["E_lattice"]}
    report_dir = out / "report"
    offset = 0.0 if reused is None else reused  # reused lattice: count its original run time
    meta["elapsed"] = time.perf_counter() - t0 + offset
    write_report(res, report_dir, meta)
    meta["elapsed"] = time.perf_counter() - t0 + offset
    prov = {"lattice_set": lat["set"], "realizations": meta["realizations"],
            "cycle_realizations": meta["cycle_realizations"],
            "peak_realizations": meta["peak_realizations"], "seed": case["campaign"]["seed"],
            "l_p": lat["l_p"], "width": lat["width"], "height": lat["height"],
            "elapsed_s": meta["elapsed"]}
    doc = write_parameters(out / "parameters.toml", res, prov, case["output"]["softening"])
    summary = {"values": res.values, "inverses": {k: r.summary() for k, r in res.inverses.items()},
               "stats": res.stats, "fits": {k: f.as_dict() for k, f in res.fits.items()},
               "per_realization": res.per_realization, "meta": meta}
    (out / "identification.json").write_text(json.dumps(_jsonable(summary), indent=1))
    log(f"wrote {out / 'parameters.toml'} and {report_dir / 'report.md'} "
        f"(chain {meta['elapsed']:.1f} s)")
    return doc


def main(args: argparse.Namespace) -> int:
    got = case_from_args(args, lambda raw: resolve(raw, SCHEMA),
                         lambda: document(SCHEMA))
    if got is None:
        return 0
    case = got[1]
    out = prepare_out(args.out, case)
    log = RunLog(out)
    try:
        run_identify(case, out, log, args.lattice_from)
    except CaseError as exc:
        raise SystemExit(f"qfwall identify: {exc}") from exc
    finally:
        log.close()
    return 0
