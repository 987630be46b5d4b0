"""Benchmark of the dolfinx solver on the bar_tension demo (issue 4).

    docker/run python3 benchmarks/fem.py [--sizes 0.02 0.01] [--ranks 1 2] [--out out/fem]

For every mesh size and number of ranks it runs ``qfwall run demos/bar_tension.toml`` (under
``mpirun -n N`` for N > 1) into ``OUT/bar_h<size>_np<N>`` and prints:
- the timers per phase (strain interpolation, kernel, assembly, solve; rank 0) and the wall
  time of the run, the number of cells, steps, cuts and Newton iterations;
- the Newton iterations per step of each run;
- the energy-objectivity figure: damage energy at the end for each size and the relative
  difference between consecutive sizes (crack band regularisation, eq. 4.63);
and writes ``OUT/bar_curves.png`` (reaction vs end displacement for every size) and
``OUT/energy_objectivity.png`` (damage energy vs end displacement). Each run folder is
ParaView-ready (``fields.xdmf``).
"""

from __future__ import annotations

import argparse
import csv
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "demos" / "bar_tension.toml"


def run(size: float, ranks: int, out: Path) -> dict:
    folder = out / f"bar_h{size:g}_np{ranks}"
    if folder.exists():
        shutil.rmtree(folder)
    cmd = [sys.executable, "-m", "qfwall", "run", str(DEMO), "--out", str(folder),
           "--set", f"mesh.size={size}"]
    if ranks > 1:
        cmd = [shutil.which("mpirun"), "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"run failed: {' '.join(cmd)}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    log = (folder / "log.txt").read_text()
    timers = re.search(r"timers \(s, this rank\): (.*?) total ([0-9.]+); steps (\d+), cuts (\d+)",
                       log)
    phases = dict(zip(timers.group(1).split()[::2], map(float, timers.group(1).split()[1::2]),
                      strict=True))
    cells = int(re.search(r"qfwall run: (\d+) cells", log).group(1))
    with open(folder / "curves.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {"size": size, "ranks": ranks, "cells": cells, "wall": wall,
            "solve_total": float(timers.group(2)), "steps": int(timers.group(3)),
            "cuts": int(timers.group(4)), **phases,
            "iterations": [int(r["newton_iterations"]) for r in rows[1:]],
            "u_end": [float(r["u_end"]) for r in rows], "reaction": [float(r["reaction"])
                                                                     for r in rows],
            "w_D": [float(r["w_D_total"]) for r in rows], "folder": folder}


def figures(results: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    serial = [r for r in results if r["ranks"] == 1]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in serial:
        ax.plot([1e6 * u for u in r["u_end"]], r["reaction"], "o-", ms=2,
                label=f"h = {r['size']:g} m")
    ax.set_xlabel("end displacement (µm)")
    ax.set_ylabel("reaction (N)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "bar_curves.png", dpi=130)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in serial:
        ax.plot([1e6 * u for u in r["u_end"]], r["w_D"], "o-", ms=2, label=f"h = {r['size']:g} m")
    ax.axhline(100.0 * 0.04**2, color="k", ls="--", lw=1, label="G_F x cross-section")
    ax.set_xlabel("end displacement (µm)")
    ax.set_ylabel("damage energy w_D (J)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "energy_objectivity.png", dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.02, 0.01])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "fem")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = [run(s, n, args.out) for s in args.sizes for n in args.ranks]
    print("\n| h (m) | ranks | cells | steps | cuts | Newton its | strain (s) | kernel (s) | "
          "assembly (s) | solve (s) | loop total (s) | wall incl. startup (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['size']:g} | {r['ranks']} | {r['cells']} | {r['steps']} | {r['cuts']} | "
              f"{sum(r['iterations'])} | {r['strain']:.3f} | {r['kernel']:.3f} | "
              f"{r['assembly']:.3f} | {r['solve']:.3f} | {r['solve_total']:.2f} | "
              f"{r['wall']:.1f} |")
    print("\nNewton iterations per step (step 1, 2, ...):")
    for r in results:
        print(f"  h = {r['size']:g}, {r['ranks']} rank(s): {r['iterations']}")
    print("\nEnergy objectivity (damage energy at the end of the run, J; G_F x A = 0.16 J):")
    serial = [r for r in results if r["ranks"] == results[0]["ranks"]]
    for a, b in zip(serial, serial[1:], strict=False):
        d = abs(a["w_D"][-1] - b["w_D"][-1]) / b["w_D"][-1]
        print(f"  h = {a['size']:g}: {a['w_D'][-1]:.5f}   h = {b['size']:g}: {b['w_D'][-1]:.5f}"
              f"   relative difference {100 * d:.2f} %")
    for r in results:
        peak = max(r["reaction"])
        print(f"  h = {r['size']:g}, {r['ranks']} rank(s): peak {peak:.2f} N, final w_D "
              f"{r['w_D'][-1]:.5f} J")
    figures(results, args.out)
    print(f"\nfigures: {args.out / 'bar_curves.png'}, {args.out / 'energy_objectivity.png'}")
    print(f"ParaView: {results[0]['folder'] / 'fields.xdmf'} (and one per run)")


if __name__ == "__main__":
    main()
