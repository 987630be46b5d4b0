"""Lattice benchmarks (issue 5): one tension test and a campaign, figures printed.

    docker/run python3 benchmarks/lattice.py [--lp 0.002] [--eps 3e-3] [--increment 2e-6]
        [--campaign N] [--campaign-lp 0.002] [--workers 2]

1. one uniaxial tension test of the 0.1 m square (Grégoire set, 50 x 50 = 2500 particles
   at l_p = 2 mm) to eps = 3e-3 (goal <= 20 s);
2. a campaign of N realizations on ``--workers`` processes, timed, and the time of the
   thesis' 200 realizations extrapolated linearly from it (goal <= 1 h on 2 cores).

The load increment stays 2e-6 (session 6). With contacts (from eps ~ 6e-6 on) a beam breaks
at the end of the increment where P > 1, so the increment moves the figures a little
(E and nu come from the first, event-driven step and do not move). Seeds 0 / 100 / 101,
relative change against 2e-6:
  3e-6: peak 0 / +0.53 / -0.73 %, E_E0 -0.44 / +0.54 / +0.58 %, E_F0 +0.47 / +0.71 / +0.91 %,
        broken beams unchanged, unconverged equilibria 0 / 4 / 5 (2e-6: 1 / 4 / 9);
  4e-6: peak -0.67 / -0.42 / -0.59 %, E_E0 +0.06 / 0.00 / 0.00 %, E_F0 +1.24 / +0.73 / +1.46 %,
        broken 886 / 768 / 963 (888 / 768 / 963), unconverged 0 / 4 / 451 (seed 101 then
        fails after the separation: ~50 s CPU).
Far below the seed-to-seed scatter (CV of the campaign of seeds 100-103: peak 7.8 %, E_E0
23 %, E_F0 14 %, E 0.3 %, nu 3.4 %; of seeds 0 / 100 / 101: peak 6.7 %, E_E0 18 %, E_F0 11 %),
but above the 0.5 % asked of peak and E_E0 before the default may change, and 3e-6 saved
7-10 % of the triangular solves only (the ~880 re-solves after removals do not depend on it).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from qfwall.lattice.campaign import run_campaign
from qfwall.lattice.run import elastic_properties, run_test


def tension(lp: float, eps: float, inc: float) -> dict:
    return {"specimen": {"l_p": lp}, "loading": {"path": [0.0, eps], "increment": inc}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lp", type=float, default=0.002)
    ap.add_argument("--eps", type=float, default=3e-3)
    ap.add_argument("--increment", type=float, default=2e-6,
                    help="strain increment (2e-6; 3e-6 moves peak and E_E0 by up to 0.7 %%, "
                         "E_F0 by up to 0.9 %%: see the module docstring)")
    ap.add_argument("--campaign", type=int, default=4)
    ap.add_argument("--campaign-lp", type=float, default=0.002)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--folder", default=None, help="keep the campaign's realizations here")
    ap.add_argument("--elastic-seeds", type=int, default=0,
                    help="also print E, nu of the intact lattice averaged over this many seeds")
    a = ap.parse_args()
    # compile (or load from the cache) every Numba kernel before timing: 400 particles with
    # contacts and anti-cycling tangents. The former warm-up (25 particles, eps = 1e-4) had no
    # contact: with a cold cache (fresh clone, CI, any edit of a kernel's module) the timed
    # run compiled contact_forces, contact_jacobians (2 signatures), _flip_counts, _arnoldi
    # and element_matvec_free, 3.1 s (measured, NUMBA_CACHE_DIR empty).
    run_test(tension(0.005, 3e-4, 2e-6), 0)
    if a.elastic_seeds:
        # the test's glued platens (k_p = 1) along y and x; sliding platens (k_p = 0: uniform
        # stress, the material's nu); less random centres (a = 0.5, 0: regular grid)
        for label, extra in (("k_p=1, axis y", {}), ("k_p=1, axis x", {"test": {"axis": "x"}}),
                             ("k_p=0, axis y", {"test": {"k_p": 0.0}}),
                             ("k_p=0, a=0.5", {"test": {"k_p": 0.0},
                                               "specimen": {"randomness": 0.5}}),
                             ("k_p=0, a=0", {"test": {"k_p": 0.0},
                                             "specimen": {"randomness": 0.0}})):
            r = []
            for s in range(a.elastic_seeds):
                spec = {"specimen": {"l_p": a.lp, **extra.get("specimen", {})},
                        "test": extra.get("test", {})}
                r.append(elastic_properties(spec, s))
            E = [x["E"] for x in r]
            nu = [x["nu"] for x in r]
            En = [x["E_nominal"] for x in r]
            print(f"elastic, {label}, {a.elastic_seeds} seeds: E = {np.mean(E) / 1e9:.2f} GPa "
                  f"(sd {np.std(E) / 1e9:.2f}), nu = {np.mean(nu):.3f} (sd {np.std(nu):.3f}), "
                  f"E_nominal = {np.mean(En) / 1e9:.2f} GPa; thesis: 37 GPa, 0.21", flush=True)
    if not a.skip_single:
        t0, c0 = time.perf_counter(), time.process_time()
        r = run_test(tension(a.lp, a.eps, a.increment), 0)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sc = r.scalars
        print(f"single tension (l_p = {a.lp}): {sc['n_particles']} particles, "
              f"{sc['n_beams']} beams, "
              f"{len(r.curves['step']) - 1} steps to eps = {a.eps:g}: {wall:.1f} s wall, "
              f"{cpu:.1f} s CPU (goal <= 20 s); load average {os.getloadavg()[0]:.1f}")
        print("  timers (wall): " + ", ".join(f"{k} {v:.1f} s" for k, v in r.timers.items())
              + f"; {sc['lu_solves']} triangular solves "
              f"({1e3 * r.timers['lu_solve'] / max(sc['lu_solves'], 1):.2f} ms each)")
        print(f"  broken beams {sc['n_broken']}, max contacts {r.curves['n_contacts'].max()}, "
              f"not converged equilibria {sc['not_converged']}")
        print(f"  event-driven removals {sc['n_events']}, increments with contacts "
              f"{sc['n_nonlinear_steps']}, predictor-corrector iterations {sc['iterations']}, "
              f"GMRES iterations {sc['gmres_iterations']}, factorizations "
              f"{sc['factorizations']}, relaxation take-backs {sc['backtracks']}, "
              f"anti-cycling tangents {sc['anti_cycling_tangents']}")
        print(f"  E = {sc['E'] / 1e9:.2f} GPa, nu = {sc['nu']:.3f} (thesis 37 GPa, 0.21), "
              f"E_nominal = {sc['E_nominal'] / 1e9:.2f} GPa")
        print(f"  peak {sc['peak'] / 1e6:.3f} MPa at eps {sc['x_at_peak']:.3g}, "
              f"E_E0 = {sc['E_E0']:.3f} J (thesis 2.023), E_F0 = {sc['E_F0']:.3f} J "
              f"(thesis 5.683)")
    if a.campaign > 0:
        t0 = time.perf_counter()
        c = run_campaign(tension(a.campaign_lp, a.eps, a.increment), a.campaign, 100,
                         a.workers, a.folder, "process", log=lambda s: print("  " + s))
        wall = time.perf_counter() - t0
        print(f"campaign (l_p = {a.campaign_lp}, {c.mean['n_particles']:.0f} particles): "
              f"{a.campaign} realizations on {a.workers} workers: {wall:.1f} s wall; "
              f"extrapolated 200 realizations: {200 * wall / a.campaign / 60:.1f} min "
              f"(goal <= 60 min); load average {os.getloadavg()[0]:.1f}")
        cpu = np.array([p["cpu"] for p in c.per_realization])
        print(f"  CPU per realization: mean {cpu.mean():.1f} s, max {cpu.max():.1f} s; "
              f"200 realizations at the mean CPU on {a.workers} cores: "
              f"{200 * cpu.mean() / a.workers / 60:.1f} min")
        for k in ("cpu", "not_converged", "iterations", "gmres_iterations"):
            print(f"  {k} per realization: "
                  + ", ".join(f"{p[k]:.4g}" for p in c.per_realization))
        for k in ("E", "nu", "E_E0", "E_F0", "peak"):
            print(f"  {k}: mean {c.mean[k]:.4g}, cv {c.cv[k]:.3g}")


if __name__ == "__main__":
    main()
