"""The lattice campaigns that feed the chain (thesis §5.2): tension, load-unload cycles at
several crack-strain levels, simple shear and compression, N realizations each.

Each realization is one :func:`qfwall.lattice.run.run_test` call with its own seed (mesh and
thresholds drawn from independent streams of it); realizations run in parallel processes
(:class:`concurrent.futures.ProcessPoolExecutor`). Results are converted to the chain's
records (:mod:`qfwall.identify.chain`).
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from qfwall.identify.chain import CycleRun, LatticeData, PeakRun, TensionRun
from qfwall.identify.energy import Specimen


@dataclass
class Campaign:
    """Lattice inputs shared by every test: ``material``/``specimen``/``solver`` sections of
    a :func:`qfwall.lattice.spec.from_dict` mapping, seeds and parallel workers."""

    material: dict
    specimen: dict
    solver: dict
    seed: int = 1
    workers: int = 1

    def spec(self, kind: str, path: list, increment: float, contact: bool | None = None,
             size: float = 0.0, **test) -> dict:
        """``size`` > 0: a ``size`` x ``size`` specimen instead of the campaign's."""
        solver = dict(self.solver)
        if contact is not None:
            solver["contact"] = bool(contact)
        specimen = dict(self.specimen)
        if size > 0:
            specimen.update(width=float(size), height=float(size))
        return {"material": dict(self.material), "specimen": specimen,
                "solver": solver, "test": {"kind": kind, **test},
                "loading": {"path": [float(x) for x in path], "increment": float(increment)}}

    def geometry(self) -> Specimen:
        s = self.specimen
        return Specimen(length=float(s.get("height", 0.1)), width=float(s.get("width", 0.1)),
                        thickness=float(self.material.get("thickness", 1.0)))


def _one(args: tuple[dict, int]) -> dict:
    from qfwall.lattice.run import run_test

    spec, seed = args
    r = run_test(spec, seed, keep_lattice=False)
    return {"curves": {k: np.asarray(v) for k, v in r.curves.items()}, "scalars": r.scalars,
            "info": r.info, "seed": r.seed}


def run_many(camp: Campaign, spec: dict, n: int, offset: int = 0) -> list[dict]:
    """``n`` realizations of ``spec`` with seeds ``seed + offset + i`` (parallel)."""
    jobs = [(spec, camp.seed + offset + i) for i in range(n)]
    if camp.workers <= 1 or n == 1:
        return [_one(j) for j in jobs]
    # spawn, as qfwall.lattice.campaign: forking a process that holds threads (MPI, BLAS)
    # may deadlock the children (Python 3.13 warns about it)
    with ProcessPoolExecutor(max_workers=min(camp.workers, n),
                             mp_context=multiprocessing.get_context("spawn")) as ex:
        return list(ex.map(_one, jobs))


def tension_runs(results: list[dict]) -> list[TensionRun]:
    out = []
    for r in results:
        c, info, sc = r["curves"], r["info"], r["scalars"]
        ax, la = info.get("axis", "y"), info.get("lateral", "x")
        out.append(TensionRun(c["strain"], c["stress"], c["E_tot"], c["E_F"], c["E_mu"],
                              c["E_E"], gauge_axial=c.get(f"eps_{ax}{ax}_c"),
                              gauge_lateral=c.get(f"eps_{la}{la}_c"),
                              E=float(sc.get("E", np.nan)), nu=float(sc.get("nu", np.nan))))
    return out


def cycle_run(results: list[dict], turning: list, volume: float | None = None) -> CycleRun:
    """Mean over realizations (same path, so same steps) of one load-unload-reload.

    Closed-crack proportion (§4.5.2: "le nombre de contacts détectés est normalisé par
    rapport au nombre de fissures"): the contacts between particles whose beam is broken
    (the lattice's ``closed_ratio * n_broken``), summed over the realizations, over the
    broken beams summed likewise (a ratio of sums: realizations weigh by their cracks).
    Contacts between particles that never shared a beam (Voronoi cells touching at a
    corner, particles rotated against a non-neighbour) are not cracks closing; the ratio
    with every contact is kept in ``closed_all`` for the report."""
    n = min(len(r["curves"]["strain"]) for r in results)

    def col(r, key):
        return np.asarray(r["curves"][key][:n], float)

    def mean(key):
        return np.mean([col(r, key) for r in results], axis=0)

    broken = mean("n_broken")
    closed_pairs = np.mean([col(r, "closed_ratio") * col(r, "n_broken") for r in results],
                           axis=0)
    safe = np.maximum(broken, 1e-300)
    closed = np.where(broken > 0, closed_pairs / safe, 0.0)
    closed_all = np.where(broken > 0, mean("n_contacts") / safe, 0.0)
    keep = ("strain", "stress", "n_broken", "n_contacts", "closed_ratio", "E_mu", "E_F",
            "E_tot", "eps_xx_c", "eps_yy_c", "theta")
    reals = [{k: col(r, k) for k in keep if k in r["curves"]} | {"seed": r.get("seed")}
             for r in results]
    return CycleRun(list(turning), mean("strain"), mean("stress"), closed, mean("E_mu"),
                    volume=volume, realizations=reals, closed_all=closed_all,
                    broken=broken)


def peak_run(results: list[dict], sign: float = 1.0) -> PeakRun:
    """Mean over realizations of the peak of ``sign * stress`` (``sign = -1`` for
    compression), read on the curves: the lattice's ``scalars["peak"]`` takes the largest
    positive stress whenever one exists, so round-off tension (1e-7 Pa) in a compression
    test would be read as its peak."""
    curves = [sign * np.asarray(r["curves"]["stress"], float) for r in results]
    peaks = [float(np.max(c)) for c in curves]
    n = min(len(c) for c in curves)
    x = np.mean([np.asarray(r["curves"]["strain"][:n], float) for r in results], axis=0)
    y = np.mean([c[:n] for c in curves], axis=0)
    return PeakRun(float(np.mean(peaks)), x, y)


def strains_at_levels(tension: list[TensionRun], E: float, levels: list[float]) -> list[float]:
    """Total strain where the mean tension curve's crack strain ``eps - sigma/E`` first
    reaches each level (the unloading points of the cycles)."""
    grid = np.asarray(tension[0].strain)
    s = np.mean([np.interp(grid, r.strain, r.stress) for r in tension], axis=0)
    ef = np.maximum.accumulate(grid - s / E)
    out = []
    for lev in levels:
        if not ef[-1] > lev:
            raise ValueError(f"cracks.levels: {lev!r} not reached by the lattice tension test "
                             f"(largest crack strain {ef[-1]!r}); lower it or raise "
                             "tension.strain_max")
        out.append(float(np.interp(lev, ef, grid)))
    return out


def collect(camp: Campaign, cfg: dict, formulation: str, log: Callable = print) -> LatticeData:
    """Run every lattice test of the chain as configured by the resolved case ``cfg``
    (sections ``campaign``, ``tension``, ``cracks``, ``k0``)."""
    t0 = time.perf_counter()
    cc, ct, ck, cr = cfg["campaign"], cfg["tension"], cfg["k0"], cfg["cracks"]
    tspec = camp.spec("tension", [0.0, ct["strain_max"]], ct["increment"],
                      contact=camp.solver.get("contact", True) and ct["contact"])
    res = run_many(camp, tspec, cc["realizations"])
    tension = tension_runs(res)
    E_l = float(np.nanmean([r.E for r in tension]))
    log(f"lattice tension: {len(res)} realizations, E = {E_l:.4g} Pa, nu = "
        f"{np.nanmean([r.nu for r in tension]):.4f} ({time.perf_counter() - t0:.1f} s)")
    data = LatticeData(camp.geometry(), tension, meta={"timers": {}})
    data.meta["timers"]["tension"] = time.perf_counter() - t0
    if cr["levels"]:
        t1 = time.perf_counter()
        e_u = strains_at_levels(tension, E_l, cr["levels"])
        for k, e in enumerate(e_u):
            turning = [e, cr["unload_ratio"] * e, e]
            spec = camp.spec("cyclic", [0.0, *turning], cr["increment"], size=cr["size"],
                             rotation_alpha=cr["rotation_alpha"])
            runs = run_many(camp, spec, cc["cycle_realizations"], offset=1000 * (k + 1))
            sp = spec["specimen"]
            vol = sp["width"] * sp["height"] * camp.geometry().thickness
            data.cycles.append(cycle_run(runs, turning, vol))
            log(f"lattice cycle {k + 1}: unloading at strain {e:.3g} "
                f"(level {cr['levels'][k]:.3g}), E_mu = {data.cycles[-1].E_mu[-1]:.4g} J")
        data.meta["timers"]["cycles"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    if formulation == "consolidation" or ck["both_tests"]:
        spec = camp.spec("shear", [0.0, ck["shear_gamma_max"]], ck["increment"], size=ck["size"],
                         contact=camp.solver.get("contact", True) and ck["contact"])
        data.shear = peak_run(run_many(camp, spec, cc["peak_realizations"], offset=10_000))
        log(f"lattice simple shear: peak {data.shear.peak:.4g} Pa")
    if formulation == "dissipation" or ck["both_tests"]:
        spec = camp.spec("compression", [0.0, ck["compression_strain_min"]], ck["increment"],
                         size=ck["size"],
                         contact=camp.solver.get("contact", True) and ck["contact"], k_p=ck["k_p"])
        data.compression = peak_run(run_many(camp, spec, cc["peak_realizations"],
                                             offset=20_000), sign=-1.0)
        log(f"lattice compression (k_p = {ck['k_p']}): peak {data.compression.peak:.4g} Pa")
    data.meta["timers"]["peaks"] = time.perf_counter() - t2
    data.meta["E_lattice"] = E_l
    return data
