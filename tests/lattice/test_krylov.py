"""GMRES of the contact solves: true residual at the tolerance, exact preconditioner in one
iteration, element products against assembled matrices."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from qfwall.lattice.krylov import element_matrix, element_matvec_free, gmres


def _system(n=60, seed=0):
    rng = np.random.default_rng(seed)
    A = sp.random(n, n, density=0.1, random_state=seed) + 4.0 * sp.eye(n)
    D = sp.random(n, n, density=0.02, random_state=seed + 1)  # A - M: a few entries
    return A.tocsc(), D.tocsc(), rng.standard_normal(n)


def test_gmres_reaches_the_true_residual():
    A, D, b = _system()
    M = spla.splu((A - D).tocsc())
    for rtol in (1e-2, 1e-6, 1e-10):
        x, it = gmres(M.solve, lambda z: D @ z, b, rtol, 40)
        assert x is not None and 1 <= it <= 40
        assert np.linalg.norm(b - A @ x) <= 1.01 * rtol * np.linalg.norm(b)


def test_gmres_exact_preconditioner_one_iteration_and_failure_flag():
    A, D, b = _system(seed=3)
    exact = spla.splu(A)
    x, it = gmres(exact.solve, lambda z: np.zeros_like(z), b, 1e-12, 5)
    assert it == 1
    np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-10 * np.linalg.norm(b))
    poor = lambda v: v  # noqa: E731 - no preconditioner, far too few iterations
    x, it = gmres(poor, lambda z: A @ z - z, b, 1e-12, 2)
    assert x is None and it == 2


def test_element_products_match_the_assembled_matrix():
    """``element_matvec_free`` = the assembled ``sum P ke P^T`` restricted to free dofs."""
    rng = np.random.default_rng(2)
    ndof = 30
    dofs = np.array([rng.choice(ndof, 6, replace=False) for _ in range(8)])
    ke = rng.standard_normal((8, 6, 6))
    free = np.ones(ndof, bool)
    free[[0, 7, 12]] = False
    idx = np.flatnonzero(free)
    pos = -np.ones(ndof, np.int64)
    pos[idx] = np.arange(len(idx))
    x = rng.standard_normal(len(idx))
    out = np.zeros(len(idx))
    element_matvec_free(pos[dofs], ke, x, out, 1.0)
    K = element_matrix(dofs, ke, ndof)[idx][:, idx]
    np.testing.assert_allclose(out, K @ x, rtol=1e-13, atol=1e-13)


def test_gmres_with_another_first_direction_reaches_the_true_residual():
    """Flexible first direction ``first = (z, M z)``: the residual test stays the true one."""
    A, D, b = _system(seed=5)
    M = spla.splu((A - D).tocsc())
    z0 = np.random.default_rng(4).standard_normal(len(b))
    x, it = gmres(M.solve, lambda z: D @ z, b, 1e-8, 40, first=(z0, (A - D) @ z0))
    assert x is not None
    assert np.linalg.norm(b - A @ x) <= 1.01e-8 * np.linalg.norm(b)


def test_removed_beam_force_solved_from_the_woodbury_columns():
    """``ke u_e`` of a removed beam = ``U[:, last] alpha`` on the free dofs, and
    ``solve_span`` = the Woodbury solve of it (no triangular solve)."""
    from qfwall.lattice.linsolve import LowRankSolver

    rng = np.random.default_rng(6)
    n = 40
    B = rng.standard_normal((n, n))
    K = sp.csr_matrix(B @ B.T + n * np.eye(n))
    idx = np.setdiff1d(np.arange(n), [3, 17])
    ls = LowRankSolver(30)
    ls.refactor(K, idx)
    for dofs in (np.array([0, 1, 2, 5, 6, 7]), np.array([3, 4, 8, 9, 10, 11])):
        C = rng.standard_normal((6, 3))
        ke = C @ C.T  # rank 3, like a beam
        u = rng.standard_normal(n)
        assert ls.remove_beams([(dofs, ke)], u[dofs])
        sl, alpha = ls.last
        f = np.zeros(n)
        f[dofs] = ke @ u[dofs]
        np.testing.assert_allclose(ls.span_vector(sl, alpha), f[idx], atol=1e-12)
        np.testing.assert_allclose(ls.solve_span(sl, alpha), ls.solve(f[idx]), rtol=1e-10,
                                   atol=1e-12)
        K = K.tolil()
        K[np.ix_(dofs, dofs)] -= ke
        K = K.tocsr()
        np.testing.assert_allclose(ls.solve(f[idx]),
                                   spla.spsolve(K[idx][:, idx].tocsc(), f[idx]), rtol=1e-8)
