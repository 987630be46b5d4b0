"""``qfwall point CASE.toml --out DIR``: drive the continuum law at one material point.

A case gives a material, optional variants (material overrides, one curve each) and either a
load path made of segments (strain and/or stress per component) or a biaxial envelope
(thesis fig. 4.14). Output: ``case.toml`` (resolved), ``log.txt``, ``curves.csv`` (one row
per step and variant; ``envelope.csv`` for envelopes) and PNG plots (stress-strain, D,
theta, energies, sliding strain; ``envelope.png``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from qfwall.cases.config import (
    REQUIRED,
    CaseError,
    Key,
    ListOf,
    add_case_arguments,
    case_from_args,
    document,
    in_range,
    non_negative,
    positive,
    resolve,
)
from qfwall.cases.output import CurveWriter, RunLog, prepare_out
from qfwall.material import layout as L
from qfwall.material.drivers import mixed_mandel
from qfwall.material.envelope import biaxial_envelope
from qfwall.material.params import D_MAX_DEFAULT, MaterialParams
from qfwall.material.tensors import NAMES, SQRT2

CONTROL_DOC = ("6 letters e/s for xx yy zz yz xz xy (e: strain given, s: stress given), "
               "or 'uniaxial' (= esssss)")


def _control(x: str) -> str | None:
    if x == "uniaxial" or (len(x) == 6 and set(x) <= {"e", "s"}):
        return None
    return "expected " + CONTROL_DOC


def _six(x: list) -> str | None:
    if len(x) <= 6 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        return None
    return "expected a list of up to 6 numbers (xx yy zz yz xz xy; missing ones are 0)"


MATERIAL = {
    "E": Key(30e9, "Young's modulus (Pa)", float, check=positive),
    "nu": Key(0.2, "Poisson's ratio", float, check=in_range(-1, 0.5, True, True)),
    "eps0": Key(1e-4, "damage threshold strain (Y0 = E eps0^2 / 2)", float, check=positive),
    "B0": Key(4e-3, "softening parameter (m^3/J); ignored if G_F > 0", float, check=positive),
    "G_F": Key(0.0, "fracture energy (J/m^2); > 0: B0 from G_F and h (eq. 4.63)", float,
               check=non_negative),
    "h": Key(0.0, "element size for B0 from G_F (m)", float, check=non_negative),
    "k0": Key(4.5, "multiaxial parameter of dissipation/consolidation", float,
              check=non_negative),
    "formulation": Key("consolidation", "damage formulation", str, choices=L.FORMULATIONS),
    "alpha0": Key(6.5, "closure parameter (eq. 4.70)", float, check=positive),
    "mu0": Key(2.89, "friction coefficient (eq. 4.75)", float, check=non_negative),
    "closure": Key(True, "progressive crack closure on/off", bool),
    "friction": Key(True, "crack friction on/off", bool),
    "D_max": Key(D_MAX_DEFAULT, "damage cap", float, check=in_range(0, 1, True, True)),
    "closure_floor": Key(1e-3, "floor of the closure reference r = max(I_max, closure_floor "
                         "eps0) (eq. 4.70); spec 1e-3", float, check=positive),
    "open_crack_cap": Key(False, "friction cone also on open cracks, q <= mu0 |tr sig_f| "
                          "(beyond the spec: sigma continuous at tr sig_f = 0)", bool),
}
VARIANT = {"label": Key(REQUIRED, "name of the curve", str)}
VARIANT.update({k: Key(None, f"overrides material.{k}", v.type, v.choices, v.check)
                for k, v in MATERIAL.items()})

SEGMENT = {
    "strain": Key([], "strain at the end of the segment (tensor components)", list, check=_six),
    "stress": Key([], "stress at the end of the segment (Pa)", list, check=_six),
    "steps": Key(0, "steps of this segment (0: loading.steps)", int, check=non_negative),
    "control": Key("", "control of this segment ('' : loading.control)", str,
                   check=lambda x: None if x == "" else _control(x)),
}

SCHEMA = {
    "title": Key("", "free text shown in plots", str),
    "material": MATERIAL,
    "variants": ListOf(VARIANT, "curves with material overrides (default: one, the material)"),
    "loading": {
        "kind": Key("path", "path (segments) or envelope (biaxial, fig. 4.14)", str,
                    choices=("path", "envelope")),
        "control": Key("uniaxial", CONTROL_DOC, str, check=_control),
        "steps": Key(100, "steps per segment / per envelope ray", int, check=positive),
        "segments": ListOf(SEGMENT, "piecewise-linear load path from the virgin state"),
        "angles": Key(24, "envelope: number of stress-ray directions", int, check=positive),
        "u_max": Key(1e-2, "envelope: largest conjugate strain of a ray", float,
                     check=positive),
    },
    "output": {
        "plots": Key(True, "write PNG plots", bool),
        "x": Key("exx", "abscissa of the stress-strain plot (e.. or s.. column)", str),
        "y": Key("sxx", "ordinate of the stress-strain plot", str),
    },
}

COLUMNS = (["variant", "step"] + [f"e{c}" for c in NAMES] + [f"s{c}" for c in NAMES]
           + ["D", "theta", "I_max", "w_ext", "w_D", "w_mu", "efp_norm", "iterations"])


def configure(parser: argparse.ArgumentParser) -> None:
    add_case_arguments(parser)


def _material_params(mat: dict, raw: dict) -> MaterialParams:
    m = {k: v for k, v in mat.items() if k not in ("G_F", "h")}
    if mat["G_F"] > 0 or mat["h"] > 0:
        if "B0" in raw:
            raise CaseError(f"material.B0 = {raw['B0']!r} given with G_F/h: give one of them")
        del m["B0"]
        m["G_F"], m["h"] = mat["G_F"], mat["h"]
    try:
        return MaterialParams.from_mapping(m)
    except ValueError as exc:
        raise CaseError(f"material: {exc}") from exc


def variants(case: dict, raw: dict) -> list[tuple[str, MaterialParams]]:
    """(label, params) per variant; material keys of a variant override ``[material]``."""
    raw_mat = raw.get("material", {})
    if not case["variants"]:
        return [("material", _material_params(case["material"], raw_mat))]
    out = []
    for i, v in enumerate(case["variants"]):
        over = {k: x for k, x in v.items() if k != "label" and x is not None}
        raw_v = {**raw_mat, **raw["variants"][i]}
        if ("G_F" in over or "h" in over) and "B0" not in over:
            raw_v.pop("B0", None)
        try:
            out.append((v["label"], _material_params({**case["material"], **over}, raw_v)))
        except CaseError as exc:
            raise CaseError(f"variants[{i}] ({v['label']}): {exc}") from exc
    return out


def path_targets(loading: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mandel targets (n, 6) of strain and stress and the strain-given mask (n, 6)."""
    segs = loading["segments"]
    if not segs:
        raise CaseError("loading.segments: give at least one [[loading.segments]] table")
    w = np.array([1, 1, 1, SQRT2, SQRT2, SQRT2])
    e_prev = np.zeros(6)
    s_prev = np.zeros(6)
    es, ss, ms = [], [], []
    for i, seg in enumerate(segs):
        ctrl = seg["control"] or loading["control"]
        ctrl = "esssss" if ctrl == "uniaxial" else ctrl
        mask = np.array([c == "e" for c in ctrl])
        e_end = np.zeros(6)
        s_end = np.zeros(6)
        e_end[:len(seg["strain"])] = seg["strain"]
        s_end[:len(seg["stress"])] = seg["stress"]
        e_end *= w
        s_end *= w
        n = seg["steps"] or loading["steps"]
        t = (np.arange(1, n + 1) / n)[:, None]
        es.append(e_prev + t * (e_end - e_prev))
        ss.append(s_prev + t * (s_end - s_prev))
        ms.append(np.tile(mask, (n, 1)))
        if np.any(mask & (np.abs(e_end) > 0.1)):
            raise CaseError(f"loading.segments[{i}].strain = {seg['strain']}: |strain| > 0.1 "
                            "is outside small strains")
        e_prev, s_prev = e_end, s_end
    return np.concatenate(es), np.concatenate(ss), np.concatenate(ms)


def _row(label: str, k: int, r: dict) -> dict:
    row = {"variant": label, "step": k + 1}
    for c, (i, j) in zip(NAMES, ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)), strict=True):
        row[f"e{c}"] = float(r["strain"][k, i, j])
        row[f"s{c}"] = float(r["stress"][k, i, j])
    for c in ("D", "theta", "I_max", "w_ext", "w_D", "w_mu"):
        row[c] = float(r[c][k])
    row["efp_norm"] = float(np.linalg.norm(r["eps_fp"][k]))
    row["iterations"] = int(r["iterations"][k])
    return row


def run_path(case, params, out, log) -> dict[str, dict]:
    u, s, mask = path_targets(case["loading"])
    writer = CurveWriter(out / "curves.csv", COLUMNS)
    results = {}
    for label, p in params:
        r = mixed_mandel(p, u, s, mask)
        for k in range(u.shape[0]):
            writer.write(_row(label, k, r))
        results[label] = r
        log(f"{label}: {u.shape[0]} steps, D = {r['D'][-1]:.4f}, w_ext = {r['w_ext'][-1]:.4g} "
            f"J/m3, w_D = {r['w_D'][-1]:.4g}, w_mu = {r['w_mu'][-1]:.4g}, "
            f"Newton iterations {int(r['iterations'].sum())}")
    writer.close()
    return results


def run_envelope(case, params, out, log) -> dict[str, dict]:
    ld = case["loading"]
    angles = np.linspace(0, 2 * np.pi, ld["angles"], endpoint=False)
    writer = CurveWriter(out / "envelope.csv", ["variant", "angle_deg", "sxx", "syy", "exx",
                                                  "eyy", "reached"])
    results = {}
    for label, p in params:
        r = biaxial_envelope(p, angles, ld["u_max"], ld["steps"])
        for k, a in enumerate(angles):
            writer.write({"variant": label, "angle_deg": float(np.degrees(a)),
                          "sxx": float(r["sig_peak"][k, 0]), "syy": float(r["sig_peak"][k, 1]),
                          "exx": float(r["eps_peak"][k, 0]), "eyy": float(r["eps_peak"][k, 1]),
                          "reached": int(r["reached"][k])})
        if not r["reached"].all():
            log(f"{label}: WARNING no peak before u_max on {int((~r['reached']).sum())} rays "
                "(increase loading.u_max)")
        i0 = 0
        i180 = int(np.argmin(np.abs(angles - np.pi)))
        log(f"{label}: uniaxial tension peak {r['sig_peak'][i0, 0] / 1e6:.3f} MPa, "
            f"compression peak {r['sig_peak'][i180, 0] / 1e6:.3f} MPa")
        results[label] = r
    writer.close()
    return results


def main(args: argparse.Namespace) -> int:
    got = case_from_args(args, lambda raw: resolve(raw, SCHEMA),
                         lambda: document(SCHEMA))
    if got is None:
        return 0
    raw, case = got
    params = variants(case, raw)
    out = prepare_out(args.out, _without_none(case))
    log = RunLog(out)
    log(f"qfwall point {args.case}: {case['loading']['kind']}, {len(params)} variant(s)")
    try:
        if case["loading"]["kind"] == "path":
            results = run_path(case, params, out, log)
            if case["output"]["plots"]:
                for f in plot_path(results, case, out):
                    log(f"wrote {f.name}")
        else:
            results = run_envelope(case, params, out, log)
            if case["output"]["plots"]:
                log(f"wrote {plot_envelope(results, case, out).name}")
    finally:
        log.close()
    return 0


def _without_none(x):
    if isinstance(x, dict):
        return {k: _without_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_without_none(v) for v in x]
    return x


_TENSOR = dict(zip(NAMES, ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)), strict=True))
_LABELS = {"e": "strain $\\varepsilon_{%s}$", "s": "stress $\\sigma_{%s}$ (MPa)"}


def _column(r: dict, name: str) -> np.ndarray:
    if len(name) == 3 and name[0] in "es" and name[1:] in _TENSOR:
        i, j = _TENSOR[name[1:]]
        x = r["strain" if name[0] == "e" else "stress"][:, i, j]
        return x / 1e6 if name[0] == "s" else x
    raise CaseError(f"output.x/y = {name!r}: expected e or s followed by one of "
                    f"{', '.join(NAMES)} (e.g. exx, sxy)")


def plot_path(results: dict, case: dict, out: Path) -> list[Path]:
    """stress_strain.png, damage.png, theta.png, energies.png (+ sliding.png with friction)."""
    import matplotlib.pyplot as plt

    xn, yn = case["output"]["x"], case["output"]["y"]
    xl = _LABELS[xn[0]] % xn[1:]
    files = []

    def save(fig, ax, name, title):
        ax.set_title(f"{case['title']} {title}".strip(), fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
        files.append(out / name)

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for label, r in results.items():
        ax.plot(_column(r, xn), _column(r, yn), lw=1.2, label=label)
    ax.set_xlabel(xl)
    ax.set_ylabel(_LABELS[yn[0]] % yn[1:])
    save(fig, ax, "stress_strain.png", "stress-strain")
    for key, name, ylabel in (("D", "damage.png", "damage D"),
                              ("theta", "theta.png", "closure function $\\vartheta$")):
        fig, ax = plt.subplots(figsize=(6, 4))
        for label, r in results.items():
            ax.plot(_column(r, xn), r[key], lw=1.2, label=label)
        ax.set_xlabel(xl)
        ax.set_ylabel(ylabel)
        save(fig, ax, name, ylabel)
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, (label, r) in enumerate(results.items()):
        step = np.arange(1, r["D"].size + 1)
        c = f"C{k % 10}"
        ax.plot(step, r["w_ext"], "-", color=c, lw=1.2, label=f"{label}: $w_{{ext}}$")
        ax.plot(step, r["w_D"], "--", color=c, lw=1.2, label=f"{label}: $w_D$")
        ax.plot(step, r["w_mu"], ":", color=c, lw=1.5, label=f"{label}: $w_\\mu$")
    ax.set_xlabel("step")
    ax.set_ylabel("energy per volume (J/m$^3$)")
    save(fig, ax, "energies.png", "energies")
    if any(np.any(r["w_mu"] > 0) for r in results.values()):
        fig, ax = plt.subplots(figsize=(6, 4))
        for label, r in results.items():
            ax.plot(np.arange(1, r["D"].size + 1), r["eps_fp"][:, 0, 0], lw=1.2, label=label)
        ax.set_xlabel("step")
        ax.set_ylabel("sliding strain $\\varepsilon^{f,p}_{xx}$")
        save(fig, ax, "sliding.png", "sliding strain")
    return files


def plot_envelope(results: dict, case: dict, out: Path) -> Path:
    """envelope.png: peak (sigma_xx, sigma_yy) of every ray, closed polygon per variant."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for label, r in results.items():
        s = r["sig_peak"][r["reached"]] / 1e6
        s = np.vstack([s, s[:1]])
        ax.plot(s[:, 0], s[:, 1], "o-", ms=3, lw=1.2, label=label)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("$\\sigma_{xx}$ (MPa)")
    ax.set_ylabel("$\\sigma_{yy}$ (MPa)")
    ax.set_title(f"{case['title']} biaxial failure envelope".strip(), fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "envelope.png", dpi=120)
    plt.close(fig)
    return out / "envelope.png"


def run_case(path: str | Path, out: str | Path, overrides: list[str] | None = None) -> int:
    """Programmatic entry (tests, demos): same as the command line."""
    ns = argparse.Namespace(case=str(path), out=str(out), set=list(overrides or []),
                            keys=False)
    return main(ns)
