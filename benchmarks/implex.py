"""IMPL-EX against Newton on the bar_tension demo: time, solves and distance of the curves.

    docker/run python3 benchmarks/implex.py [--increments 0.01 0.005 0.0025]

For every load increment it runs the bar through its peak with ``solver.tangent =
consistent`` and with ``implex`` at ``solver.implex_rho_max`` 0 and 1 (fixed increments,
in-process, no output files) and prints the run time, steps, Newton iterations (IMPL-EX: one
solve per step), the peak, and the largest distance of the IMPL-EX reactions on the
softening branch (load factors 0.2 ... 1.0) from those of the Newton run at the smallest
increment, relative to its peak. On the RC wall IMPL-EX is not usable (README): this
measures the scheme where it converges.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fem"))

from conftest import bar_case  # noqa: E402

from qfwall.cases.run import build_driver  # noqa: E402


def run(inc: float, tangent: str, rho: float = 0.0):
    sets = ["output.png=false", "output.fields=false", f"loading.increment={inc}",
            f"loading.max_increment={inc}", "loading.stop_fraction=0",
            "loading.max_damage_increment=0", "solver.rtol=1e-9", f"solver.tangent={tangent}",
            f"solver.implex_rho_max={rho}"]
    d = build_driver(bar_case(sets), None)
    d.log.stream = open(os.devnull, "w")  # noqa: SIM115  (the step lines: not printed)
    t0 = time.perf_counter()
    d.run()
    return d, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--increments", type=float, nargs="+", default=[0.01, 0.005, 0.0025])
    args = ap.parse_args()
    soft = np.round(np.arange(0.2, 1.0001, 0.1), 9)
    lines = []
    ref = None
    for inc in sorted(args.increments):
        dn, tn = run(inc, "consistent")
        rn = {round(r["load_factor"], 9): r["reaction"] for r in dn.rows}
        ref = ref or (inc, rn, max(rn.values()))
        its = sum(r["newton_iterations"] for r in dn.rows)
        lines.append(f"inc {inc:g}: newton {tn:6.2f} s, {len(dn.rows)} steps, {its} "
                     f"iterations, peak {max(rn.values()):.1f} N")
        for rho in (0.0, 1.0):
            di, ti = run(inc, "implex", rho)
            ri = {round(r["load_factor"], 9): r["reaction"] for r in di.rows}
            err = max(abs(ri[x] - ref[1][x]) for x in soft) / ref[2]
            its = sum(r["newton_iterations"] for r in di.rows)
            lines.append(f"inc {inc:g}: implex rho_max {rho:g} {ti:6.2f} s, {len(di.rows)} "
                         f"steps, {its} solves, peak {max(ri.values()):.1f} N, softening-branch "
                         f"distance {err:.2e} of the peak (Newton at inc {ref[0]:g})")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
