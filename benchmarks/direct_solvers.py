"""Benchmark of PETSc's sparse direct solvers on the wall's Newton matrices (issue 6).

    docker/run python3 benchmarks/direct_solvers.py [--load 2.0] [--size 0.10] [--repeat 3]
        [--packages mumps cholmod umfpack superlu klu] [--out tmp-w2/direct]

Runs ``demos/wall/monotonic.toml`` (serial, fields off) up to ``--load`` MN and keeps the last
matrix the Newton factorised with each tangent: the consistent one (non-symmetric, LU) and
the secant one (symmetric after the symmetric Dirichlet elimination, LDL^T / Cholesky). Then
it factorises each matrix with every package PETSc was built with: once with the symbolic
analysis, then ``--repeat`` times numerically only after new values were copied in (as in
the Newton, whose matrices keep their pattern), and prints, per package: the first
factorisation, the numeric ones and the back-substitutions (min-max of the repeats) and the
relative residual of the solve.

Why: the factorisations are about half of the wall clock of the cyclic and alternated runs
(RESULTS.md); this says what another package would change. PETSc's CHOLMOD, UMFPACK, KLU
and SuperLU are serial, so only MUMPS serves ``mpirun``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "demos" / "wall" / "monotonic.toml"
#: (PC type, package) tried on each matrix; Cholesky only on the symmetric one
SYMMETRIC = (("cholesky", "mumps"), ("cholesky", "cholmod"), ("lu", "mumps"),
             ("lu", "umfpack"), ("lu", "superlu"), ("lu", "klu"))
GENERAL = (("lu", "mumps"), ("lu", "umfpack"), ("lu", "superlu"), ("lu", "klu"))


def options() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--load", type=float, default=2.0, help="force reached first (MN)")
    ap.add_argument("--size", type=float, default=0.10, help="mesh.size (m)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--packages", nargs="*", default=["mumps", "cholmod", "umfpack",
                                                      "superlu", "klu"])
    ap.add_argument("--out", type=Path, default=ROOT / "tmp-w2" / "direct")
    return ap


def newton_matrices(load: float, size: float, out: Path) -> dict:
    """Run the monotonic wall to ``load`` MN; the last matrix and right-hand side the Newton
    factorised as LU (key False) and as LDL^T (key True)."""
    from mpi4py import MPI

    import qfwall.cases.wall  # noqa: F401  (registers the wall mesh and [wall])
    import qfwall.fem.linsolve as linsolve
    import qfwall.rebar.case  # noqa: F401  (registers [rebar])
    from qfwall.cases.config import load_case
    from qfwall.cases.run import build_driver, resolve_case

    sets = [f"mesh.size={size}", f"loading.history=[0.0,{load}]", "output.fields=false",
            "output.png=false", "output.checkpoint_every=0"]
    case = resolve_case(load_case(CASE, sets))
    driver = build_driver(case, out / "run", MPI.COMM_SELF, base_dir=CASE.parent)
    last: dict = {}
    factorise = linsolve.LinearSolver._factorise

    def keep(self, A, rhs, x, symmetric=False):
        last[symmetric] = (A.copy(), rhs[0].copy())
        return factorise(self, A, rhs, x, symmetric)

    linsolve.LinearSolver._factorise = keep
    try:
        driver.run()
    finally:
        linsolve.LinearSolver._factorise = factorise
        driver.log.close()
    return last


def time_package(A, b, pc_type: str, package: str,
                 repeat: int) -> tuple[list, list, float]:
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType(pc_type)
    pc.setFactorSolverType(package)
    if package == "mumps":  # as qfwall.fem.linsolve: workspace +200 % (damaged matrices)
        PETSc.Options()["mat_mumps_icntl_14"] = 200
    ksp.setFromOptions()
    x = b.duplicate()
    M = A.copy()
    fact, solve = [], []
    for _ in range(repeat + 1):  # the first with the symbolic analysis
        A.copy(M, PETSc.Mat.Structure.SAME_NONZERO_PATTERN)  # new values, same pattern
        ksp.setOperators(M)
        t0 = time.perf_counter()
        ksp.setUp()
        t1 = time.perf_counter()
        ksp.solve(b, x)
        fact.append(t1 - t0)
        solve.append(time.perf_counter() - t1)
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    ksp.destroy()
    return fact, solve, r.norm() / b.norm()


def main() -> None:
    args = options().parse_args()
    from petsc4py import PETSc

    t0 = time.perf_counter()
    mats = newton_matrices(args.load, args.size, args.out)
    print(f"wall h = {args.size:g} m run to {args.load:g} MN in {time.perf_counter() - t0:.0f} s")
    for symmetric, (A, b) in sorted(mats.items()):
        A.setOption(PETSc.Mat.Option.SYMMETRIC, symmetric)
        info = A.getInfo()
        name = "secant (symmetric)" if symmetric else "consistent (general)"
        print(f"\n{name} matrix: {A.getSize()[0]} unknowns, {int(info['nz_used'])} non-zeros")
        for pc_type, package in SYMMETRIC if symmetric else GENERAL:
            if package not in args.packages:
                continue
            if not PETSc.Sys.hasExternalPackage(package):
                print(f"  {pc_type:8s} {package:8s} not in this PETSc")
                continue
            try:
                fact, solve, res = time_package(A, b, pc_type, package, args.repeat)
            except PETSc.Error as exc:
                print(f"  {pc_type:8s} {package:8s} failed: {exc}")
                continue
            num, back = fact[1:], solve[1:]
            print(f"  {pc_type:8s} {package:8s} first {fact[0]:.3f} s, numeric "
                  f"{min(num):.3f}-{max(num):.3f} s, back-substitution "
                  f"{min(back):.4f}-{max(back):.4f} s, residual {res:.1e}")


if __name__ == "__main__":
    main()
