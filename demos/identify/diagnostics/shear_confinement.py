"""Is the lattice simple shear the continuum driver's stress state? One lattice simple-shear
test (bottom layers fixed, top layers moved along x and held vertically, free lateral faces)
with the vertical reaction of the top platen recorded, against the continuum point (eps_yy
= 0, sigma_xx = sigma_zz = 0) whose damage threshold is E eps0 / (1 + nu).

    docker/run python3 demos/identify/diagnostics/shear_confinement.py [--size 0.05]
        [--seed 1] [--contact 1] [--gamma 3e-3] [--increment 2e-5]

Prints the shear peak, the mean vertical stress of the top platen at the peak (negative =
compression: the blocked dilatancy), the first beam failure and the end of the test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qfwall.lattice.run import make_lattice, realization_seeds
from qfwall.lattice.solver import Solver
from qfwall.lattice.spec import from_dict
from qfwall.lattice.virtual import build


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--contact", type=int, default=1)
    ap.add_argument("--gamma", type=float, default=3e-3)
    ap.add_argument("--increment", type=float, default=2e-5)
    a = ap.parse_args()
    spec = from_dict({"specimen": {"width": a.size, "height": a.size, "l_p": 0.002},
                      "solver": {"contact": bool(a.contact)}, "test": {"kind": "shear"},
                      "loading": {"path": [0.0, a.gamma], "increment": a.increment}})
    lat = make_lattice(spec, a.seed)
    pb = build(lat, spec)
    p = np.arange(lat.n)
    top = np.r_[p[lat.row == lat.ny - 1], p[lat.row == lat.ny - 2]]
    area = lat.width * spec.material.thickness
    measure0 = pb.measure

    def measure(solver, u, f_ext, lam):  # the test's columns + the top vertical reaction
        out = measure0(solver, u, f_ext, lam)
        out["stress_yy"] = float(np.sum(f_ext[3 * top + 1])) / area
        return out

    pb.measure = measure
    _, thr = realization_seeds(a.seed)
    t0 = time.perf_counter()
    c = Solver(lat, spec.material, pb, thr, spec.solver).run(None)
    g, tau, syy = (np.asarray(c[k], float) for k in ("strain", "stress", "stress_yy"))
    nb = np.asarray(c["n_broken"])
    i, f = int(np.argmax(tau)), int(np.argmax(nb > 0))
    print(f"lattice simple shear, {a.size} m square, seed {a.seed}, contact {bool(a.contact)}"
          f" ({time.perf_counter() - t0:.0f} s)")
    print(f"  first beam failure at gamma {g[f]:.3g}, tau {tau[f] / 1e6:.3f} MPa")
    print(f"  peak tau {tau[i] / 1e6:.3f} MPa at gamma {g[i]:.3g}; top platen sigma_yy there "
          f"{syy[i] / 1e6:.3f} MPa; {nb[i]} broken beams")
    print(f"  end gamma {g[-1]:.3g}: tau {tau[-1] / 1e6:.3f} MPa, sigma_yy "
          f"{syy[-1] / 1e6:.3f} MPa, {nb[-1]} broken beams")
    print(f"  secant shear modulus at the first step: {tau[1] / g[1] / 1e9:.2f} GPa")


if __name__ == "__main__":
    main()
