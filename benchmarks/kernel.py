"""Benchmark of the material kernel (issue 3): point updates per second, JIT compile time.

    docker/run python3 benchmarks/kernel.py [--n 1000000] [--repeat 3] [--delta-D 0.02]

For each regime (elastic, damage loading, unloading with closure, sliding, open-side sliding
with the ``open_crack_cap`` option) it builds 10^6
committed states, checks that the points really are in that regime, and times one
``update`` call (stress + consistent tangent + trial state) after JIT warm-up, on one core
(the kernel is a serial loop). Then it measures the JIT compile time of ``update`` in a fresh
interpreter with an empty Numba cache, and with the cache it has just written.
Goal (issue 3): >= 3e6 updates/s on one core. ``--delta-D`` is the damage increment per
sub-interval of the step's ``int Y dD`` (``qfwall.material.damage_energy``; ``inf``: one
trapezoid per step, the cost before issue 6); the "damage loading" line also reports the
distribution of the points' damage increments (the sub-interval count grows with it), and a
"snap-through" line times steps that take virgin points from D = 0 to D > 0.99 in one step.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from qfwall.material import MaterialParams, update
from qfwall.material import layout as L
from qfwall.material.damage_energy import DELTA_D

BASE = dict(E=30e9, nu=0.2, eps0=1e-4, B0=4e-3, k0=4.5, formulation="consolidation",
            alpha0=6.5, mu0=2.89, closure=True, friction=False)


def arrays(n):
    return (np.zeros((n, 6)), np.zeros((n, 6, 6)), np.zeros((n, L.NSTATE)),
            np.zeros(n, dtype=np.int32))


def step(eps, state, props):
    sig, K, new, status = arrays(eps.shape[0])
    nfail = update(eps, state, props, sig, K, new, status)
    assert nfail == 0
    return new


def regimes(n, rng):
    """(name, eps, state, props, fraction of points in the regime)."""
    out = []
    p = MaterialParams.from_mapping(BASE)
    props = p.props(n)
    zero = np.zeros((n, L.NSTATE))
    e = rng.normal(size=(n, 6)) * 0.2e-4
    new = step(e, zero, props)
    out.append(("elastic", e, zero, props, np.mean(new[:, L.D] == 0)))
    e1 = rng.normal(size=(n, 6)) * 0.5e-4
    e1[:, :3] += 1.5e-4
    st = step(e1, zero, props)
    e2 = st[:, L.EPS] * 1.2
    new = step(e2, st, props)
    out.append(("damage loading", e2, st, props, np.mean(new[:, L.D] > st[:, L.D])))
    e3 = st[:, L.EPS] * -0.5  # unloading into closure
    new = step(e3, st, props)
    theta_moved = np.abs(new[:, L.SIG_F] - st[:, L.SIG_F]).sum(1) > 0
    out.append(("unloading with closure", e3, st, props,
                np.mean((new[:, L.D] == st[:, L.D]) & theta_moved)))
    pf = MaterialParams.from_mapping({**BASE, "friction": True, "mu0": 0.1})
    propsf = pf.props(n)
    stf = step(e1, zero, propsf)
    e4 = stf[:, L.EPS].copy()
    e4[:, :3] *= 0.3
    e4[:, 3:] += rng.choice([-1.0, 1.0], size=(n, 3)) * 4e-4
    new = step(e4, stf, propsf)
    out.append(("sliding", e4, stf, propsf, np.mean(new[:, L.W_MU] > stf[:, L.W_MU])))
    # open_crack_cap (option beyond the spec): open cracks sliding on the mirrored cone
    pc = MaterialParams.from_mapping({**BASE, "friction": True, "mu0": 0.05,
                                      "open_crack_cap": True})
    propsc = pc.props(n)
    stc = step(e1, zero, propsc)
    e6 = stc[:, L.EPS].copy()
    e6[:, 3:] += rng.choice([-1.0, 1.0], size=(n, 3)) * 4e-4
    new = step(e6, stc, propsc)
    open_slid = (new[:, L.W_MU] > stc[:, L.W_MU]) & (new[:, L.SIG_F][:, :3].sum(1) >= 0)
    out.append(("open-side sliding (cap)", e6, stc, propsc, np.mean(open_slid)))
    e5 = np.zeros((n, 6))
    e5[:, 0] = rng.uniform(5e-4, 2e-3, n)  # uniaxial stress strain, D -> 0.999 in one step
    e5[:, 1:3] = -0.2 * e5[:, :1]
    new = step(e5, zero, props)
    out.append(("snap-through", e5, zero, props, np.mean(new[:, L.D] > 0.99)))
    return out


COMPILE = """
import time
t = time.perf_counter()
import numpy as np
from qfwall.material import MaterialParams, update
from qfwall.material import layout as L
from qfwall.material.damage_energy import DELTA_D
t_import = time.perf_counter() - t
p = MaterialParams.from_mapping({base!r})
t = time.perf_counter()
update(np.full((1, 6), 1e-4), np.zeros((1, L.NSTATE)), p.props(1), np.zeros((1, 6)),
       np.zeros((1, 6, 6)), np.zeros((1, L.NSTATE)), np.zeros(1, dtype=np.int32))
print(t_import, time.perf_counter() - t)
"""


def compile_times() -> list[tuple[str, float, float]]:
    res = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("empty cache (compile)", "warm cache (load)"):
            out = subprocess.run([sys.executable, "-c", COMPILE.format(base=BASE)], env=env,
                                 capture_output=True, text=True, check=True).stdout.split()
            res.append((label, float(out[0]), float(out[1])))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--delta-D", type=float, default=DELTA_D,
                    help=f"damage increment per sub-interval of w_D (default {DELTA_D})")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"material kernel benchmark: n = {args.n} points, best of {args.repeat}, one thread; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (wall clock figures "
          f"are only meaningful on an idle machine); delta_D = {args.delta_D:g}")
    dD = args.delta_D
    for name, eps, state, props, frac in regimes(args.n, rng):
        sig, K, new, status = arrays(args.n)
        update(eps[:10], state[:10], props[:10], sig[:10], K[:10], new[:10], status[:10], dD)
        best_cpu = best_wall = np.inf
        for _ in range(args.repeat):
            c, t = time.thread_time(), time.perf_counter()
            update(eps, state, props, sig, K, new, status, dD)
            best_wall = min(best_wall, time.perf_counter() - t)
            best_cpu = min(best_cpu, time.thread_time() - c)
        print(f"  {name:24s} {args.n / best_cpu / 1e6:6.2f} e6 updates/s per CPU second "
              f"({args.n / best_wall / 1e6:5.2f} e6/s wall clock; {100 * frac:5.1f} % of points "
              "in this regime)")
        if name == "damage loading":
            inc = np.percentile(new[:, L.D] - state[:, L.D], [50, 90, 99])
            print(f"  {'':24s} damage increment per step: median {inc[0]:.3f}, 90 % {inc[1]:.3f},"
                  f" 99 % {inc[2]:.3f}")
    for label, t_import, t_first in compile_times():
        print(f"  JIT, {label:22s}: first update call {t_first:6.2f} s "
              f"(import {t_import:.2f} s)")


if __name__ == "__main__":
    main()
