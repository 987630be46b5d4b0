"""The symmetric (secant) matrices in a KSP of their own: the symbolic analyses survive the
switches, the equilibria are bit for bit those of one switched KSP. solver.secant_factor =
"cholmod": the symmetric matrices are solved by CHOLMOD (same solutions as MUMPS LDL^T), the
LU ones still by MUMPS, a matrix that is not positive definite falls back to MUMPS, and what
CHOLMOD cannot do is refused with the key named."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bar_case
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.cases.run import build_driver
from qfwall.fem.linsolve import LinearSolver

N = 150
#: the softening bar through its peak, auto tangent (LU, then LDL^T, in every step)
BAR = ["output.fields=false", "output.png=false", "output.checkpoint_every=0",
       "loading.history=[0.0, 0.2]", "loading.increment=0.01", "loading.max_increment=0.01",
       "loading.grow=1.0", "solver.rtol=1e-9", "solver.tangent=auto",
       "solver.max_iterations=40"]
needs_cholmod = pytest.mark.skipif(not PETSc.Sys.hasExternalPackage("cholmod"),
                                   reason="PETSc without CHOLMOD")


def _matrix(diag: np.ndarray, upper: float = -1.0) -> PETSc.Mat:
    """Serial tridiagonal ``tridiag(-1, diag_i, upper)``: symmetric when ``upper = -1``."""
    A = PETSc.Mat().createAIJ([N, N], nnz=3, comm=MPI.COMM_SELF)
    for i in range(N):
        A.setValue(i, i, diag[i])
        if i:
            A.setValue(i, i - 1, -1.0)
        if i < N - 1:
            A.setValue(i, i + 1, upper)
    A.assemble()
    return A


def _solve(sol: LinearSolver, A: PETSc.Mat, b: PETSc.Vec, symmetric: bool) -> np.ndarray:
    x = b.duplicate()
    assert sol.solve(A, [b], [x], symmetric=symmetric)
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    assert r.norm() < 1e-12 * b.norm()
    return x.array.copy()


@needs_cholmod
def test_cholmod_solves_the_symmetric_matrices_and_mumps_the_others():
    rng = np.random.default_rng(7)
    chol = LinearSolver(MPI.COMM_SELF, "mumps", prefix="chol_test_", secant_factor="cholmod")
    ref = LinearSolver(MPI.COMM_SELF, "mumps", prefix="ldlt_test_")
    S = _matrix(2.0 + rng.random(N))  # symmetric positive definite
    G = _matrix(2.5 + rng.random(N), upper=-0.5)  # non-symmetric
    b = S.createVecLeft()
    b.array[:] = rng.standard_normal(N)
    factors = {}
    for A, symmetric in ((S, True), (G, False), (S, True), (G, False)):  # both ways
        x = _solve(chol, A, b, symmetric)
        # each factorisation keeps its factor matrix (symbolic analysis) across the switches
        F = chol.ksp.getPC().getFactorMatrix().handle
        assert factors.setdefault(symmetric, F) == F
        assert np.allclose(x, _solve(ref, A, b, symmetric), rtol=1e-10, atol=1e-12)
        assert chol.ksp.getPC().getFactorSolverType() == ("cholmod" if symmetric else "mumps")
    # resolve() uses the factors of the last matrix (the symmetric one, CHOLMOD's)
    b2 = b.copy()
    b2.scale(3.0)
    x2 = b.duplicate()
    _solve(chol, S, b, True)
    assert chol.resolve([b2], [x2])
    assert np.allclose(x2.array, 3.0 * _solve(ref, S, b, True), rtol=1e-10)
    assert chol.counts["setups"] == 5 and chol.counts["cholmod"] == 3
    assert chol.counts["cholmod_fallbacks"] == 0


@needs_cholmod
def test_a_matrix_that_is_not_positive_definite_falls_back_to_mumps():
    sol = LinearSolver(MPI.COMM_SELF, "mumps", prefix="chol_indef_", secant_factor="cholmod")
    d = np.full(N, 3.0)
    d[0] = 0.0  # symmetric, indefinite, regular: a zero first pivot without pivoting
    A = _matrix(d)
    b = A.createVecLeft()
    b.array[:] = 1.0
    _solve(sol, A, b, symmetric=True)
    assert sol.counts["cholmod_fallbacks"] == 1
    assert sol.ksp.getPC().getFactorSolverType() == "mumps"


@needs_cholmod
def test_what_cholmod_cannot_do_is_refused_naming_the_key():
    with pytest.raises(ValueError, match="secant_factor = 'umfpack'.*mumps, cholmod"):
        LinearSolver(MPI.COMM_SELF, "mumps", secant_factor="umfpack")
    with pytest.raises(ValueError, match="secant_factor = 'cholmod' needs solver.linear"):
        LinearSolver(MPI.COMM_SELF, "gmres-gamg", secant_factor="cholmod")
    with pytest.raises(ValueError, match="secant_factor = 'cholmod' cannot be combined"):
        LinearSolver(MPI.COMM_SELF, "mumps", reuse_maxit=5, secant_factor="cholmod")
    with pytest.raises(ValueError, match="cannot be combined with solver.mumps_blr"):
        LinearSolver(MPI.COMM_SELF, "mumps", mumps_blr=1e-8, secant_factor="cholmod")
    if MPI.COMM_WORLD.size > 1:
        with pytest.raises(ValueError, match="secant_factor = 'cholmod' is serial"):
            LinearSolver(MPI.COMM_WORLD, "mumps", secant_factor="cholmod")


@needs_cholmod
def test_the_softening_bar_reaches_the_same_equilibria_with_cholmod():
    """Through the peak with the auto tangent (consistent LU, then secant): the equilibria
    do not depend on which package factorised the secant matrices (Newton tolerance 1e-9)."""
    runs = []
    for package in ("mumps", "cholmod"):
        d = build_driver(bar_case(BAR + [f"solver.secant_factor={package}"]), None)
        d.run()
        runs.append(d)
    R0 = np.array([r["reaction"] for r in runs[0].rows])
    peak = np.argmax(np.abs(R0))
    assert 0 < peak < len(R0) - 1 and len(runs[1].rows) == len(R0)
    np.testing.assert_allclose([r["reaction"] for r in runs[1].rows], R0, rtol=0,
                               atol=1e-6 * np.abs(R0).max())
    counts = runs[1].newton.solver.counts
    assert counts["cholmod"] > 0 and counts["cholmod_fallbacks"] == 0
    assert runs[0].newton.solver.counts["cholmod"] == 0


def test_the_symmetric_ksp_changes_no_bit_of_the_equilibria():
    """The softening bar through its peak with the auto tangent (LU, then LDL^T, in every
    step): the symmetric matrices in their own KSP (the default) against one KSP switched
    between LU and LDL^T (as before): the same reactions, bit for bit."""
    rows = []
    for separate in (True, False):
        d = build_driver(bar_case(BAR), None)
        assert d.newton.solver._ksp_sym is not None
        if not separate:
            d.newton.solver._ksp_sym = None  # the switched KSP of before
        d.run()
        rows.append(np.array([[r["reaction"], r["newton_iterations"]] for r in d.rows]))
    assert rows[0].shape == rows[1].shape and np.array_equal(rows[0], rows[1])
