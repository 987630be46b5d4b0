"""Factor reuse of the MUMPS solver: GMRES preconditioned by an earlier matrix's factors
solves the new matrix (not the old one), and falls back to a factorisation when it cannot."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bar_case
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.cases.run import build_driver
from qfwall.fem.linsolve import LinearSolver

N = 120


def _matrix(shift: np.ndarray) -> PETSc.Mat:
    """Serial tridiagonal ``tridiag(-1, 2 + shift_i, -1)`` (a 1D Laplacian, shifted)."""
    A = PETSc.Mat().createAIJ([N, N], nnz=3, comm=MPI.COMM_SELF)
    for i in range(N):
        A.setValue(i, i, 2.0 + shift[i])
        if i:
            A.setValue(i, i - 1, -1.0)
        if i < N - 1:
            A.setValue(i, i + 1, -1.0)
    A.assemble()
    return A


def _refill(A: PETSc.Mat, shift: np.ndarray) -> None:
    """New values, same matrix object and pattern (as the Newton matrix between iterations)."""
    A.zeroEntries()
    B = _matrix(shift)
    A.axpy(1.0, B, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)


def _true_residual(A: PETSc.Mat, x: PETSc.Vec, b: PETSc.Vec) -> float:
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    return r.norm() / b.norm()


def test_reuse_solves_the_new_matrix_and_factorises_only_when_gmres_cannot():
    rng = np.random.default_rng(3)
    sol = LinearSolver(MPI.COMM_SELF, "mumps", prefix="reuse_", reuse_maxit=10,
                       reuse_rtol=1e-9)
    A = _matrix(np.full(N, 0.5))
    b = A.createVecLeft()
    b.array[:] = rng.standard_normal(N)
    x = b.duplicate()
    assert sol.solve(A, [b], [x])
    assert sol.counts["setups"] == 1 and _true_residual(A, x, b) < 1e-12
    # a mild change: GMRES with the old factors, no factorisation, the NEW system solved
    _refill(A, np.full(N, 0.5) + 0.05 * rng.random(N))
    assert sol.solve(A, [b], [x])
    assert sol.counts["setups"] == 1 and sol.counts["reuses"] == 1
    assert sol.counts["reuse_iterations"] >= 2  # the old factors are not exact any more
    assert _true_residual(A, x, b) <= 1e-9
    # resolve() after a reuse: still the current matrix, still no factorisation
    b2 = b.copy()
    b2.scale(-2.0)
    assert sol.resolve([b2], [x])
    assert sol.counts["setups"] == 1 and _true_residual(A, x, b2) <= 1e-9
    # a large change: GMRES does not converge in 10 iterations -> factorised after all
    _refill(A, 40.0 * rng.random(N) + 0.01)
    assert sol.solve(A, [b], [x])
    assert sol.counts["reuse_failures"] == 1 and sol.counts["setups"] == 2
    assert _true_residual(A, x, b) < 1e-12


def test_reuse_needs_mumps_and_a_sane_tolerance():
    with pytest.raises(ValueError, match="reuse_maxit"):
        LinearSolver(MPI.COMM_SELF, "gmres-gamg", reuse_maxit=5)
    with pytest.raises(ValueError, match="reuse_maxit"):
        LinearSolver(MPI.COMM_SELF, "mumps", reuse_maxit=-1)
    with pytest.raises(ValueError, match="reuse_rtol"):
        LinearSolver(MPI.COMM_SELF, "mumps", reuse_maxit=5, reuse_rtol=0.0)


FAST = ["output.fields=false", "output.png=false", "output.checkpoint_every=0"]


@pytest.mark.parametrize("tangent", ["consistent", "auto"])
def test_reuse_reaches_the_same_equilibria_with_fewer_factorisations(tangent):
    """The softening bar through its peak under displacement control: the equilibria do not
    depend on how the linear systems are solved (Newton tolerance 1e-9), and the factor
    reuse needs fewer factorisations."""
    sets = FAST + ["loading.history=[0.0, 0.2]", "loading.increment=0.01",
                   "loading.max_increment=0.01", "loading.grow=1.0", "solver.rtol=1e-9",
                   f"solver.tangent={tangent}", "solver.max_iterations=40"]
    runs = []
    for reuse in (0, 15):
        d = build_driver(bar_case(sets + [f"solver.reuse_maxit={reuse}",
                                          "solver.reuse_rtol=1e-10"]), None)
        d.run()
        runs.append(d)
    plain, reused = runs
    R0 = np.array([r["reaction"] for r in plain.rows])
    assert np.abs(R0).max() > 0 and len(reused.rows) == len(plain.rows)
    peak = np.argmax(np.abs(R0))
    assert 0 < peak < len(R0) - 1  # the history goes through the peak
    np.testing.assert_allclose([r["reaction"] for r in reused.rows], R0, rtol=0,
                               atol=1e-6 * np.abs(R0).max())
    c0, c1 = plain.newton.solver.counts, reused.newton.solver.counts
    assert c1["reuses"] > 0 and c1["setups"] < c0["setups"]
