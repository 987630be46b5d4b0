"""Benchmark of the wall's nonlinear solve (issue 6): iterations, time per phase, factors.

    docker/run python3 benchmarks/wall.py [--case demos/wall/monotonic.toml] [--size 0.10]
        [--history 0.0,1.0] [--tangent secant] [--ranks 1] [--levels 1.0 2.0]
        [--out tmp-w2/bench] [--set solver.acceleration=anderson ...]

Runs the case in-process (under ``mpirun -n N`` for ``--ranks N > 1``: the script relaunches
itself), fields output off, and prints on rank 0:
- steps, cuts, Newton iterations per step (converged attempts) and in all (failed attempts
  included), the load reached;
- time per phase (strain interpolation, kernel, assembly, linear solve split into
  factorisations / preconditioner set-ups and back-solves), s per iteration;
- factorisations vs back-substitutions, and PETSc's symbolic vs numeric LU counts (is the
  symbolic analysis reused?);
- wall-clock time to reach each ``--levels`` load factor (|lambda|, first time reached);
  the loop's CPU time of rank 0 too (less sensitive to a shared machine than wall time).
The residual norms of every Newton attempt go to ``OUT/residuals.json``.
The last line is a JSON record of the same figures (for tables).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def options() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=Path, default=ROOT / "demos" / "wall" / "monotonic.toml")
    ap.add_argument("--size", type=float, default=0.10, help="mesh.size (web element size, m)")
    ap.add_argument("--history", default="0.0,1.0", help="loading.history, comma separated")
    ap.add_argument("--tangent", default="secant", help="solver.tangent")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--levels", type=float, nargs="*", default=[1.0, 2.0],
                    help="report the time to reach these |load factors|")
    ap.add_argument("--out", type=Path, default=ROOT / "tmp-w2" / "bench")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="further case overrides (repeatable)")
    ap.add_argument("--newton", action="append", default=[], metavar="FIELD=VALUE",
                    help="set a NewtonOptions field directly (options the case schema lacks), "
                    "e.g. acceleration=anderson")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    return ap


def worker(args: argparse.Namespace) -> None:
    from mpi4py import MPI
    from petsc4py import PETSc

    import qfwall.cases.wall  # noqa: F401  (registers the wall mesh and [wall])
    import qfwall.rebar.case  # noqa: F401  (registers [rebar])
    from qfwall.cases.config import load_case
    from qfwall.cases.run import build_driver, resolve_case

    comm = MPI.COMM_WORLD
    sets = [f"mesh.size={args.size}", f"loading.history=[{args.history}]",
            f"solver.tangent={args.tangent}", "output.fields=false", "output.png=false",
            "output.checkpoint_every=0", *args.set]
    case = resolve_case(load_case(args.case, sets))
    t_build = time.perf_counter()
    driver = build_driver(case, args.out, comm, base_dir=args.case.parent)
    t_build = time.perf_counter() - t_build
    newton = driver.newton
    for item in args.newton:
        key, value = item.split("=", 1)
        old = getattr(newton.opt, key)  # AttributeError: no such option
        setattr(newton.opt, key, type(old)(value) if not isinstance(old, bool)
                else value.lower() in ("1", "true", "yes"))
    attempts: list[tuple[int, bool]] = []
    residuals: list[list[float]] = []
    step0 = newton.step

    def step(*a, **k):
        res = step0(*a, **k)
        attempts.append((res.iterations, res.converged))
        residuals.append([float(r) for r in res.residuals])
        return res

    newton.step = step
    commits: list[float] = []
    commit0 = driver._commit

    def commit():
        commit0()
        commits.append(time.perf_counter())

    driver._commit = commit
    ev = {name: PETSc.Log.Event(name) for name in ("MatLUFactorSym", "MatLUFactorNum",
                                                   "MatCholFctrSym", "MatCholFctrNum")}
    PETSc.Log.begin()
    t0, cpu0 = time.perf_counter(), time.process_time()
    failed = ""
    try:
        driver.run()
    except Exception as exc:  # report what was reached (RunFailed, ...)
        failed = f"{type(exc).__name__}: {exc}"
    finally:
        driver.log.close()
    total = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    rows = driver.rows
    t = driver._timers() if not hasattr(driver, "timers") else driver.timers
    sol = newton.solver
    lu = {k: e.getPerfInfo().get("count", 0) for k, e in ev.items()}
    lams = [abs(r["load_factor"]) for r in rows]
    reach = {}
    for level in args.levels:
        k = next((i for i, x in enumerate(lams) if x >= level - 1e-9), None)
        reach[f"{level:g}"] = None if k is None else round(commits[k] - t0, 2)
    its = [r["newton_iterations"] for r in rows[1:]]
    n_it = sum(a for a, _ in attempts)
    rec = {"size": args.size, "ranks": comm.size, "tangent": args.tangent,
           "sets": args.set + args.newton,
           "steps": len(rows) - 1, "cuts": driver.cuts_total, "iterations_converged": its,
           "iterations_total": n_it, "failed_attempts": sum(1 for _, ok in attempts if not ok),
           "final_load": rows[-1]["load_factor"] if rows else None,
           "max_load": max(lams) if lams else None, "build_s": round(t_build, 2),
           "total_s": round(total, 2), "cpu_s": round(cpu, 2), "time_to_level_s": reach,
           "phases_s": {k: round(float(t[k]), 2) for k in ("strain", "kernel", "assembly",
                                                            "solve")},
           "setups": sol.counts["setups"], "backsolves": sol.counts["backsolves"],
           "setup_s": round(sol.times["setup"], 2), "backsolve_s": round(sol.times["backsolve"], 2),
           "reuses": sol.counts["reuses"], "reuse_failures": sol.counts["reuse_failures"],
           "reuse_iterations": sol.counts["reuse_iterations"],
           "reuse_s": round(sol.times["reuse"], 2),
           "lu_symbolic": int(comm.allreduce(lu["MatLUFactorSym"] + lu["MatCholFctrSym"],
                                             op=MPI.MAX)),
           "lu_numeric": int(comm.allreduce(lu["MatLUFactorNum"] + lu["MatCholFctrNum"],
                                            op=MPI.MAX)),
           "s_per_iteration": round(total / max(n_it, 1), 3), "stopped": failed}
    if comm.rank != 0:
        return
    (args.out / "residuals.json").write_text(json.dumps(residuals))
    print(f"\nwall h = {args.size:g}, {comm.size} rank(s), tangent {args.tangent}, "
          f"history [{args.history}], {' '.join(args.set + args.newton)}")
    print(f"  steps {rec['steps']} (cuts {rec['cuts']}, failed attempts "
          f"{rec['failed_attempts']}), load reached {rec['max_load']:.4g} "
          f"(final {rec['final_load']:.4g}){'; stopped: ' + failed if failed else ''}")
    print(f"  Newton iterations per step: {its}")
    print(f"  iterations: {n_it} in all, {rec['s_per_iteration']} s per iteration")
    ph = rec["phases_s"]
    print("  time (s): " + ", ".join(f"{k} {v}" for k, v in ph.items())
          + f" [solve = set-up {rec['setup_s']} + back-solves {rec['backsolve_s']} + reuse "
          f"GMRES {rec['reuse_s']}], loop "
          f"{rec['total_s']} (CPU {rec['cpu_s']} on rank 0), build {rec['build_s']}")
    print(f"  linear: {rec['setups']} factorisations / set-ups, {rec['backsolves']} back-solves;"
          f" PETSc LU/Cholesky symbolic {rec['lu_symbolic']}, numeric {rec['lu_numeric']}")
    print(f"  factor reuse: {rec['reuses']} matrices solved by GMRES on old factors "
          f"({rec['reuse_iterations']} GMRES iterations), {rec['reuse_failures']} fell back "
          "to a factorisation")
    print("  time to reach |lambda| >= " + ", ".join(
        f"{k}: {'-' if v is None else f'{v} s'}" for k, v in reach.items()))
    print("JSON " + json.dumps(rec))


def main() -> None:
    args = options().parse_args()
    if args.worker or args.ranks == 1:
        if args.out.exists() and not args.worker:
            shutil.rmtree(args.out)
        worker(args)
        return
    if args.out.exists():
        shutil.rmtree(args.out)
    cmd = [shutil.which("mpirun") or "mpirun", "-n", str(args.ranks), sys.executable,
           str(Path(__file__).resolve()), "--worker", *sys.argv[1:]]
    raise SystemExit(subprocess.run(cmd, cwd=ROOT).returncode)


if __name__ == "__main__":
    main()
