"""``qfwall lattice CASE.toml --out DIR [--set section.key=value ...]``: virtual tests.

Runs a campaign of lattice realizations (:mod:`qfwall.lattice`) and writes into ``DIR``:
``case.toml`` (resolved), ``log.txt``, ``curves.csv`` (mean over realizations of every
per-step column, plus ``<col>_std``), ``summary.json`` = ``{"realizations": N, "mean",
"cv", "per_realization"}`` (keys ``E``, ``nu``, ``E_E0``, ``E_F0``, ``peak``, ...),
``realizations/`` (one npz + json per realization; a rerun resumes), and the figures
``response.png`` (mean response with a ±1 std band and every realization),
``energies.png``, ``cracks.png`` (realization 0: particles, broken beams over them,
active contacts) and ``closure.png`` (closed-crack proportion and E_mu per step).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from qfwall.cases.config import (
    CaseError,
    Key,
    add_case_arguments,
    case_from_args,
    document,
    resolve,
)
from qfwall.cases.output import CurveWriter, RunLog, prepare_out
from qfwall.lattice.spec import DOCS, KINDS, TestSpec, from_dict

_TYPES = {float: float, int: int, bool: bool, str: str, list: list}


def _schema() -> dict:
    """TOML schema built from the defaults of :class:`qfwall.lattice.spec.TestSpec`."""
    spec = TestSpec()
    out: dict = {}
    for section, docs in DOCS.items():
        obj = getattr(spec, section)
        tab = {}
        for f in fields(obj):
            v = getattr(obj, f.name)
            t = float if isinstance(v, float) else type(v)
            choices = KINDS if (section, f.name) == ("test", "kind") else None
            tab[f.name] = Key(v, docs.get(f.name, ""), _TYPES.get(t, t), choices=choices)
        out[section] = tab
    out["campaign"] = {
        "realizations": Key(1, "number of realizations N (independent seeds)", int,
                            check=lambda n: None if n >= 1 else "must be >= 1"),
        "seed": Key(0, "seed of realization 0 (realization k uses seed + k)", int),
        "workers": Key(1, "parallel worker processes", int,
                       check=lambda n: None if n >= 1 else "must be >= 1"),
        "executor": Key("process", "'process' pool, 'mpi' (mpi4py.futures) or 'serial'", str,
                        choices=("process", "mpi", "serial")),
    }
    return out


SCHEMA = _schema()


def configure(parser: argparse.ArgumentParser) -> None:
    add_case_arguments(parser, "lattice case file (TOML)")


def main(args) -> int:
    got = case_from_args(args, lambda raw: resolve(raw, SCHEMA),
                         lambda: document(SCHEMA))
    if got is None:
        return 0
    resolved = got[1]
    camp = resolved["campaign"]
    try:
        spec = from_dict({k: v for k, v in resolved.items() if k != "campaign"})
    except ValueError as exc:
        raise CaseError(str(exc)) from exc
    out = prepare_out(args.out, resolved)
    log = RunLog(out)
    from qfwall.lattice.campaign import load_result, run_campaign

    log(f"lattice {spec.test.kind}: {camp['realizations']} realization(s), "
        f"{camp['workers']} worker(s), l_p = {spec.specimen.l_p}")
    c = run_campaign(spec, camp["realizations"], camp["seed"], camp["workers"],
                     out / "realizations", camp["executor"], log=log)
    cols = list(c.curves_mean)
    w = CurveWriter(out / "curves.csv", cols + [f"{k}_std" for k in cols])
    for i in range(len(c.curves_mean[cols[0]])):
        row = {k: float(c.curves_mean[k][i]) for k in cols}
        row.update({f"{k}_std": float(c.curves_std[k][i]) for k in cols})
        w.write(row)
    w.close()
    (out / "summary.json").write_text(json.dumps(c.summary(), indent=1, default=float))
    for k in ("E", "nu", "E_E0", "E_F0", "peak", "elapsed"):
        if k in c.mean:
            log(f"  {k:8s} mean {c.mean[k]:.6g}  cv {c.cv[k]:.3g}")
    first = load_result(out / "realizations", 0)
    _figures(out, spec, c, [load_result(out / "realizations", k)
                            for k in range(min(camp["realizations"], 50))], first)
    log("figures written: response.png, energies.png, cracks.png, closure.png")
    log.close()
    return 0


def _figures(out: Path, spec: TestSpec, c, runs: list, first: dict | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xk, yk = c.info["x"], c.info["y"]
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in runs:
        if r is not None:
            ax.plot(r["curves"][xk], r["curves"][yk], color="0.75", lw=0.6)
    m, s = c.curves_mean[yk], c.curves_std[yk]
    x = c.curves_mean[xk]
    ax.fill_between(x, m - s, m + s, color="C0", alpha=0.3, label="mean ± std")
    ax.plot(x, m, color="C0", label=f"mean of {len(c.seeds)}")
    ax.set_xlabel(xk)
    ax.set_ylabel(yk)
    ax.legend()
    ax.set_title(f"lattice {spec.test.kind}")
    fig.tight_layout()
    fig.savefig(out / "response.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for k in ("E_tot", "E_E", "E_F", "E_mu"):
        ax.plot(x, c.curves_mean[k], label=k)
    ax.set_xlabel(xk)
    ax.set_ylabel("energy (J)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "energies.png", dpi=120)
    plt.close(fig)

    # closure through the cycles: load path, closed-crack proportion and E_mu per step
    steps = c.curves_mean["step"]
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True,
                                   gridspec_kw={"height_ratios": [1, 2]})
    ax0.plot(steps, x, color="0.3", lw=0.9)
    ax0.set_ylabel(xk)
    ax0.set_title("load path, closed-crack proportion and friction energy")
    ax1.plot(steps, c.curves_mean["closed_ratio"], color="C3")
    ax1.set_xlabel("load step")
    ax1.set_ylabel("closed-crack proportion", color="C3")
    ax2 = ax1.twinx()
    ax2.plot(steps, c.curves_mean["E_mu"], color="C2")
    ax2.set_ylabel("E_mu (J)", color="C2")
    fig.tight_layout()
    fig.savefig(out / "closure.png", dpi=120)
    plt.close(fig)
    if first is not None:
        crack_picture(out / "cracks.png", spec, first)


def crack_picture(path: Path, spec: TestSpec, rec: dict) -> None:
    """Particles of a realization with its broken beams (red) and active contacts (blue)."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    from qfwall.lattice.run import make_lattice

    lat = make_lattice(spec, rec["seed"])
    act = rec["active"]
    polys = [p for p, a in zip(lat.polygons(), act, strict=True) if a]
    fig, ax = plt.subplots(figsize=(6, 6 * lat.height / lat.width))
    ax.add_collection(PolyCollection(polys, facecolor="0.92", edgecolor="0.7", lw=0.2))
    X = lat.centres
    b = rec["broken"]
    if len(b):
        seg = np.stack((X[lat.bi[b]], X[lat.bj[b]]), axis=1)
        ax.add_collection(LineCollection(seg, colors="red", lw=0.8))
    cp = rec["contact_pairs"]
    if len(cp):
        ax.add_collection(LineCollection(np.stack((X[cp[:, 0]], X[cp[:, 1]]), axis=1),
                                         colors="C0", lw=0.8))
    ax.set_xlim(0, lat.width)
    ax.set_ylim(0, lat.height)
    ax.set_aspect("equal")
    ax.set_title(f"seed {rec['seed']}: {len(b)} broken beams (red), {len(cp)} contacts (blue)")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


__all__ = ["SCHEMA", "configure", "main", "crack_picture", "CaseError"]
