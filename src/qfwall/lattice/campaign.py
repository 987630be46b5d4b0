"""Campaigns: N realizations with independent seeds, in parallel, resumable (thesis §5.2.2).

Realization ``k`` uses seed ``seed0 + k`` (mesh and thresholds from independent streams of
it, :func:`qfwall.lattice.run.realization_seeds`). Each finished realization is written to
``DIR/realizations/r<k>.npz`` (curves, broken beams, final state) and ``r<k>.json``
(scalars) at once, so an interrupted campaign keeps them and a rerun computes only the
missing ones. Workers: a process pool on one machine (``executor="process"``), or
``mpi4py.futures.MPIPoolExecutor`` (``executor="mpi"``, run under ``mpirun``).
"""

from __future__ import annotations

import json
import multiprocessing
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qfwall.lattice.run import Result, run_test
from qfwall.lattice.spec import TestSpec, from_dict


@dataclass
class Campaign:
    """Scalars per realization, their mean and coefficient of variation, mean curves."""

    seeds: list
    per_realization: list  # of scalar dicts (with "seed")
    mean: dict
    cv: dict
    curves_mean: dict  # column -> (nsteps,) mean over realizations
    curves_std: dict
    info: dict

    def summary(self) -> dict:
        return {"realizations": len(self.seeds), "mean": self.mean, "cv": self.cv,
                "per_realization": self.per_realization}


def _paths(folder: Path, k: int) -> tuple[Path, Path]:
    return folder / f"r{k:05d}.npz", folder / f"r{k:05d}.json"


def save_result(res: Result, folder: Path, k: int) -> None:
    """Write one realization (npz then json: the json marks it finished)."""
    folder.mkdir(parents=True, exist_ok=True)
    npz, js = _paths(folder, k)
    tmp = npz.with_suffix(".tmp.npz")
    np.savez(tmp, broken=res.broken, u=res.u, active=res.active,
             contact_pairs=res.contact_pairs,
             **{f"curve_{c}": v for c, v in res.curves.items()})
    tmp.replace(npz)
    data = {"seed": res.seed, "scalars": res.scalars, "info": res.info, "timers": res.timers}
    js.write_text(json.dumps(data, default=float))


def load_result(folder: Path, k: int) -> dict | None:
    """The saved realization ``k`` (dict with curves, scalars, ...) or None if unfinished."""
    npz, js = _paths(folder, k)
    if not (npz.is_file() and js.is_file()):
        return None
    meta = json.loads(js.read_text())
    with np.load(npz) as z:
        curves = {n[6:]: z[n] for n in z.files if n.startswith("curve_")}
        state = {n: z[n] for n in ("broken", "u", "active", "contact_pairs")}
    return {**meta, "curves": curves, **state}


def _worker(spec_dict: dict, seed: int, folder: str | None, k: int) -> dict:
    res = run_test(spec_dict, seed, keep_lattice=False)
    if folder is not None:
        save_result(res, Path(folder), k)
    return {"k": k, "seed": seed, "scalars": res.scalars, "info": res.info,
            "curves": res.curves}


def _executor(kind: str, workers: int) -> Executor:
    if kind == "process":
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    if kind == "mpi":
        try:
            from mpi4py.futures import MPIPoolExecutor
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ValueError("campaign.executor = 'mpi': mpi4py.futures is not available") from exc
        return MPIPoolExecutor(max_workers=workers or None)
    raise ValueError(f"campaign.executor = {kind!r}: valid values are 'process', 'mpi', 'serial'")


def run_campaign(
    spec: TestSpec | dict,
    realizations: int,
    seed0: int = 0,
    workers: int = 1,
    folder: str | Path | None = None,
    executor: str = "process",
    log=print,
) -> Campaign:
    """Run (or resume) ``realizations`` realizations of ``spec`` and gather statistics.

    ``folder``: where realizations are stored (None: nothing stored, no resume).
    ``executor``: "process" (pool of ``workers`` processes), "mpi" or "serial".
    """
    if realizations < 1:
        raise ValueError(f"campaign.realizations = {realizations!r}: must be >= 1")
    if workers < 1:
        raise ValueError(f"campaign.workers = {workers!r}: must be >= 1")
    spec = spec if isinstance(spec, TestSpec) else from_dict(spec)
    spec_dict = spec.to_dict()
    folder = Path(folder) if folder is not None else None
    done: dict[int, dict] = {}
    if folder is not None:
        for k in range(realizations):
            r = load_result(folder, k)
            if r is not None and r["seed"] == seed0 + k:
                done[k] = r
        if done:
            log(f"campaign: {len(done)} realization(s) already finished, resuming")
    todo = [k for k in range(realizations) if k not in done]
    fstr = str(folder) if folder is not None else None
    if todo and (executor == "serial" or workers == 1 or len(todo) == 1):
        for k in todo:
            done[k] = _worker(spec_dict, seed0 + k, fstr, k)
            log(f"campaign: realization {k} (seed {seed0 + k}) done in "
                f"{done[k]['scalars']['elapsed']:.1f} s")
    elif todo:
        with _executor(executor, workers) as pool:
            futs = {pool.submit(_worker, spec_dict, seed0 + k, fstr, k): k for k in todo}
            for f in as_completed(futs):
                k = futs[f]
                done[k] = f.result()
                log(f"campaign: realization {k} (seed {seed0 + k}) done in "
                    f"{done[k]['scalars']['elapsed']:.1f} s ({len(done)}/{realizations})")
    return gather([done[k] for k in range(realizations)])


def gather(results: list[dict]) -> Campaign:
    """Mean and cv (std with ddof=1 / |mean|) of every scalar; mean ± std curves per step."""
    per = [{"seed": r["seed"], **r["scalars"]} for r in results]
    keys = [k for k in per[0] if k != "seed" and isinstance(per[0][k], (int, float))]
    mean, cv = {}, {}
    for k in keys:
        v = np.array([p[k] for p in per], float)
        m = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
        s = float(np.nanstd(v, ddof=1)) if np.isfinite(v).sum() > 1 else 0.0
        mean[k] = m
        cv[k] = s / abs(m) if m not in (0.0,) and np.isfinite(m) else float("nan")
    cols = list(results[0]["curves"])
    nstep = min(len(r["curves"][cols[0]]) for r in results)
    cm = {c: np.mean([r["curves"][c][:nstep] for r in results], axis=0) for c in cols}
    cs = {c: np.std([r["curves"][c][:nstep] for r in results], axis=0) for c in cols}
    return Campaign([r["seed"] for r in results], per, mean, cv, cm, cs, results[0]["info"])
