"""Why the lattice closed-crack proportion jumps: one load-unload cycle of the 0.1 m square
(Grégoire set) with and without the top-support rotation of eq. 3.4 (thesis §3.6.1).

    docker/run python3 demos/identify/diagnostics/closure_rotation.py [--alpha 0 0.5]
        [--eps 2.7e-4] [--seed 1]

Prints, along the unloading, eps/eps_u, the broken beams B, the contacts between particles
of a broken beam C (= closed_ratio * B), all contacts, C/B and the fraction of the cracks
open at the turn that have closed, (C - C_u)/(B - C_u); then the friction energy at the
turn and at the end, and the sigmoid (eq. 4.70) fitted to both proportions.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qfwall.identify.inverse import fit_alpha0
from qfwall.lattice.run import run_test


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--alpha", type=float, nargs="+", default=[0.0, 0.5])
    ap.add_argument("--eps", type=float, default=2.7e-4, help="unloading strain eps_u")
    ap.add_argument("--size", type=float, default=0.1)
    ap.add_argument("--increment", type=float, default=5e-6)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    for alpha in a.alpha:
        t0 = time.perf_counter()
        r = run_test({"specimen": {"l_p": 0.002, "width": a.size, "height": a.size},
                      "solver": {"contact": True},
                      "test": {"kind": "cyclic", "rotation_alpha": alpha},
                      "loading": {"path": [0.0, a.eps, -a.eps, a.eps],
                                  "increment": a.increment}}, a.seed, keep_lattice=False)
        c = r.curves
        e, B, nc = c["strain"], c["n_broken"].astype(float), c["n_contacts"]
        C = c["closed_ratio"] * B
        i = int(np.argmax(e))
        j = i + int(np.argmin(e[i:]))
        x = e[i:j + 1] / e[i]
        pb = C[i:j + 1] / B[i:j + 1]
        po = (C[i:j + 1] - C[i]) / (B[i:j + 1] - C[i])
        print(f"rotation alpha = {alpha}: {time.perf_counter() - t0:.0f} s, turn at eps "
              f"{e[i]:.3g}, stress {c['stress'][i] / 1e6:.3f} MPa")
        print("   eps/eps_u      B      C  all    C/B  opened")
        for k in range(0, x.size, max(1, x.size // 27)):
            print(f"  {x[k]:+8.3f} {B[i + k]:6.0f} {C[i + k]:6.0f} {nc[i + k]:4d} "
                  f"{pb[k]:6.3f} {po[k]:7.3f}")
        fb, fo = fit_alpha0(x, pb), fit_alpha0(x, po)
        print(f"  largest one-step change of C/B: {np.max(np.abs(np.diff(pb))):.3f}; "
              f"E_mu at the turn {c['E_mu'][i]:.4g} J, at the end {c['E_mu'][-1]:.4g} J")
        print(f"  eq. 4.70 fit: C/B alpha0 = {fb.value:.3g} (RMS {fb.residual:.3f}); opened "
              f"alpha0 = {fo.value:.3g} (RMS {fo.residual:.3f})")


if __name__ == "__main__":
    main()
