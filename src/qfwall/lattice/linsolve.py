"""Linear solves of the saw-tooth: sparse LU, Woodbury updates for removed beams, GMRES
for the contacts.

* :class:`LowRankSolver` - the saw-tooth re-solves after every beam removal; refactorizing
  the lattice matrix each time dominated the run time in session 1 (180 s of a
  2500-particle tension test to eps = 3e-4 were 157 s of ``splu``). The factorization
  ``K0 = LU`` of a base matrix is kept and the current matrix is ``K = K0 + U C U^T``, a
  removed beam contributing its element matrix with a minus sign (rank 3: its
  eigen-decomposition). Solve (Woodbury): ``x = y - Z (I + C U^T Z)^{-1} C U^T y`` with
  ``y = K0^{-1} r``, ``Z = K0^{-1} U`` (stored in a preallocated buffer). The base is
  refactorized when the rank exceeds ``max_rank`` or the free-dof set changes.
* :func:`gmres` / :class:`ContactSolver` - with active contacts the matrix is
  ``K + K_c`` and ``K_c`` (consistent contact linearisation) changes at every
  predictor iteration. A :class:`LowRankSolver` whose base is ``K + K_c`` frozen at one
  iteration (then updated exactly for the beams removed since) preconditions GMRES on the
  current matrix; the base is refactorized when GMRES needs more than ``maxit``. Measured
  on the 2500-particle tension test (seed 0, session 3): a base refactorized at the
  previous iteration needs as many GMRES iterations (4.7 at GMRES tolerance 1e-4) as an
  old one - the mismatch comes from a few contacts per iteration (mostly slivers,
  S_r < 1e-4 l_p^2) whose linearisation changes by > 10 %, not from a slow drift. A
  Woodbury correction for those contacts was estimated and not built: it needs ~5 new
  columns ``K0^{-1} e_d`` per solve (1.8 new particles per solve against the base), as
  many triangular solves as the GMRES iterations it would save.

Triangular solves of SuperLU (0.78 ms for 7100 dofs, 0.65 M entries in L + U) are the
floor per iteration: measured and rejected for that matrix - COLAMD / MMD_ATA orderings
(1.1-1.2 M entries), a geometric nested dissection (0.96 M), ``spilu`` (drop 1e-5: 6
GMRES iterations on the exact matrix), float32 factors (residual 3e-2), the ``relax`` and
``panel_size`` options (no change); in the run, reusing the first minimum-degree ordering
(matrix permuted, NATURAL order: 25.6 against 21.4 ms per refactorization with the
permutation) and the Woodbury correction in one Numba loop (no measurable change).
"""

from __future__ import annotations

import time

import numba
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def _lowrank(ke: np.ndarray, sign: float):
    """Columns V (6, r) and coefficients c (r,) with ``sign * ke = V diag(c) V^T``."""
    lam, vec = np.linalg.eigh(ke)
    keep = np.abs(lam) > 1e-10 * np.abs(lam).max()
    return vec[:, keep], sign * lam[keep]


def _factor(K: sp.spmatrix):
    """LU of a symmetric positive definite block without pivoting, ordering on A^T + A.

    SuperLU is a general LU; told the matrix is symmetric (SymmetricMode, no row pivoting)
    it factorizes the 7500-dof lattice of 2500 particles in 46 ms with 0.65 M entries and
    solves in 1.6 ms (measured), against 137 ms / 1.5 M / 2.8 ms with MMD_ATA. (With the
    slightly non-symmetric contact linearisation the diagonal stays dominant.)"""
    return spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


class LowRankSolver:
    """Solves with the free-dof block of ``K0`` updated for the beams removed since."""

    def __init__(self, max_rank: int = 150):
        self.max_rank = max_rank
        self.lu = None
        self.idx = np.zeros(0, np.int64)
        self.n_factor = 0
        self.t_factor = 0.0
        self.m = 0

    def refactor(self, K: sp.csr_matrix, free_idx: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.idx = free_idx
        self.pos = -np.ones(K.shape[0], np.int64)
        self.pos[free_idx] = np.arange(len(free_idx))
        self.lu = _factor(K[free_idx][:, free_idx])
        self.m = 0  # removed-beam columns: rows (m, 6) free positions, vals (m, 6), Z, c
        self.U_rows = np.zeros((self.max_rank, 6), np.int64)
        self.U_vals = np.zeros((self.max_rank, 6))
        self.Z = np.empty((len(free_idx), self.max_rank))
        self.c = np.zeros(self.max_rank)
        self._cap = None  # LU of the capacitance matrix for the current m
        self.n_factor += 1
        self.t_factor += time.perf_counter() - t0

    def remove_beam(self, dofs: np.ndarray, ke: np.ndarray) -> bool:
        """Record the removal of a beam (global dofs, element matrix); False = refactor needed."""
        return self.remove_beams([(dofs, ke)])

    def remove_beams(self, beams: list) -> bool:
        """Record the removal of beams ``[(dofs, ke), ...]`` (one multi-RHS solve for all);
        False = refactor needed (nothing recorded)."""
        cols = []
        for dofs, ke in beams:
            V, c = _lowrank(ke, -1.0)
            p = self.pos[dofs]
            V = np.where((p >= 0)[:, None], V, 0.0)
            nz = np.abs(V).sum(axis=0) > 0
            if nz.any():
                cols.append((np.where(p >= 0, p, 0), V[:, nz], c[nz]))
        k = sum(len(c) for _, _, c in cols)
        if k == 0:
            return True
        if self.m + k > self.max_rank:
            return False
        U = np.zeros((len(self.idx), k))
        a = 0
        for rows, V, c in cols:
            sl = slice(self.m + a, self.m + a + len(c))
            np.add.at(U[:, a:a + len(c)], rows, V)
            self.U_rows[sl] = rows[None, :]
            self.U_vals[sl] = V.T
            self.c[sl] = c
            a += len(c)
        self.Z[:, self.m:self.m + k] = self.lu.solve(U)
        self.m += k
        self._cap = None
        return True

    def _capacitance(self):
        """LU of ``I + C U^T Z`` (m x m), computed once per set of removed beams (it was
        rebuilt at every solve: 3.4 s of 52 s on the 2500-particle tension test)."""
        if self._cap is None:
            m = self.m
            Z, rows, vals, c = self.Z[:, :m], self.U_rows[:m], self.U_vals[:m], self.c[:m]
            UtZ = np.einsum("ak,akm->am", vals, Z[rows])
            self._cap = sla.lu_factor(np.eye(m) + c[:, None] * UtZ, check_finite=False)
        return self._cap

    def solve(self, r_free: np.ndarray) -> np.ndarray:
        """``K^{-1} r`` on the free dofs; ``r_free`` (nf,) or (nf, k)."""
        y = self.lu.solve(r_free)
        m = self.m
        if m == 0:
            return y
        rows, vals, c = self.U_rows[:m], self.U_vals[:m], self.c[:m]
        Uty = np.einsum("ak,ak...->a...", vals, y[rows])
        w = sla.lu_solve(self._capacitance(), c.reshape((m,) + (1,) * (y.ndim - 1)) * Uty,
                         check_finite=False)
        return y - self.Z[:, :m] @ w


def gmres(matvec, psolve, b: np.ndarray, rtol: float, maxit: int, delta=None):
    """Right-preconditioned GMRES without restart: ``A x = b`` as ``A M^-1 y = b``.

    Written here (30 lines) rather than scipy's ``gmres`` to control the stopping test on
    the true residual ``|b - A x| <= rtol |b|`` (right preconditioning) and to report the
    iteration count. Returns ``(x, iterations)``, ``x = None`` if not converged.
    ``delta(z) = (A - M) z`` if given: then ``A M^-1 v = v + delta(M^-1 v)`` replaces
    ``matvec`` (cheap when A and M differ in a few elements).
    """
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return np.zeros_like(b), 0
    n = len(b)
    V = np.empty((maxit + 1, n))
    Z = np.empty((maxit, n))
    H = np.zeros((maxit + 1, maxit))
    cs = np.zeros(maxit)
    sn = np.zeros(maxit)
    g = np.zeros(maxit + 1)
    g[0] = beta
    V[0] = b / beta
    for k in range(maxit):
        Z[k] = psolve(V[k])
        w = matvec(Z[k]) if delta is None else V[k] + delta(Z[k])
        for j in range(k + 1):  # modified Gram-Schmidt
            H[j, k] = w @ V[j]
            w -= H[j, k] * V[j]
        H[k + 1, k] = np.linalg.norm(w)
        if H[k + 1, k] > 0.0:
            V[k + 1] = w / H[k + 1, k]
        for j in range(k):  # previous Givens rotations
            a, c = H[j, k], H[j + 1, k]
            H[j, k], H[j + 1, k] = cs[j] * a + sn[j] * c, -sn[j] * a + cs[j] * c
        d = np.hypot(H[k, k], H[k + 1, k])
        cs[k], sn[k] = H[k, k] / d, H[k + 1, k] / d
        H[k, k], H[k + 1, k] = d, 0.0
        g[k + 1] = -sn[k] * g[k]
        g[k] = cs[k] * g[k]
        if abs(g[k + 1]) <= rtol * beta or H[k + 1, k] == 0.0 and d == 0.0:
            y = np.linalg.solve(np.triu(H[: k + 1, : k + 1]), g[: k + 1])
            return Z[: k + 1].T @ y, k + 1
    return None, maxit


@numba.njit(cache=True)
def element_matvec_free(pos: np.ndarray, ke: np.ndarray, x: np.ndarray, out: np.ndarray,
                        sign: float) -> None:
    """``out += sign sum_e ke_e x`` on free-dof positions ``pos`` (k, 6), -1 = prescribed
    dof (its row and column left out)."""
    for q in range(len(pos)):
        for a in range(6):
            ra = pos[q, a]
            if ra < 0:
                continue
            acc = 0.0
            for b in range(6):
                cb = pos[q, b]
                if cb >= 0:
                    acc += ke[q, a, b] * x[cb]
            out[ra] += sign * acc


def element_matrix(dofs: np.ndarray, ke: np.ndarray, ndof: int) -> sp.csr_matrix:
    """Assembled ``sum_e P_e ke_e P_e^T`` (ndof, ndof)."""
    rows = np.repeat(dofs, 6, axis=1).ravel()
    cols = np.tile(dofs, (1, 6)).ravel()
    return sp.csr_matrix((ke.ravel(), (rows, cols)), shape=(ndof, ndof))


class ContactSolver:
    """``(K + K_c) x = r`` on the free dofs: GMRES preconditioned by a frozen base.

    ``K_c`` is given by its element matrices (contact dofs, 6 x 6 blocks): GMRES applies it
    as the difference to the base's contacts (:func:`element_matvec_free`) and
    assembles ``K + K_c`` only to refactorize the base.
    The base (:class:`LowRankSolver`) holds ``K + K_c`` at its last factorization and is
    updated exactly for beams removed since (:meth:`remove_beam`); refactorized when GMRES
    needs more than ``maxit`` iterations or the free-dof set changes. Replaces the session-1
    rule (factorize ``K + K_c`` at every iteration with many contacts: 3233 factorizations
    = 130 s of a 190 s run at 2500 particles).
    """

    def __init__(self, rtol: float = 1e-4, maxit: int = 8, max_rank: int = 150):
        self.rtol, self.maxit = rtol, maxit
        self.base = LowRankSolver(max_rank)
        self.valid = False
        self.n_iter = 0
        self.n_solve = 0

    def remove_beam(self, dofs: np.ndarray, ke: np.ndarray) -> None:
        if self.valid:
            self.valid = self.base.remove_beam(dofs, ke)

    def invalidate(self) -> None:
        self.valid = False

    def solve(self, K: sp.csr_matrix, cdofs: np.ndarray, cke: np.ndarray, idx: np.ndarray,
              r_free: np.ndarray, rtol: float | None = None) -> np.ndarray:
        """``(K + K_c) x = r`` with ``K_c`` from the element matrices ``cke`` on ``cdofs``;
        ``idx`` free dofs; GMRES to ``rtol`` (default ``self.rtol``); returns x (nf,)."""
        rtol = self.rtol if rtol is None else rtol
        self.n_solve += 1
        for attempt in range(2):
            if not self.valid or attempt or len(idx) != len(self.base.idx) \
                    or np.any(idx != self.base.idx):
                self.base.refactor(K + element_matrix(cdofs, cke, K.shape[0]), idx)
                self.valid = True
                self._bpos, self._bke = self.base.pos[cdofs], cke.copy()
            # the base is K + K_c(base) exactly (its beam updates follow K), so
            # (K + K_c) M^-1 v = v + (K_c - K_c(base)) M^-1 v: the product needs the contact
            # elements only, not K (2500-particle tension, 14000 GMRES iterations: solve
            # timer 21.1 -> 20.2 s)
            cpos, bpos, bke = self.base.pos[cdofs], self._bpos, self._bke

            def delta(z, cpos=cpos, bpos=bpos, bke=bke):
                out = np.zeros(len(z))
                element_matvec_free(cpos, cke, z, out, 1.0)
                element_matvec_free(bpos, bke, z, out, -1.0)
                return out

            x, it = gmres(None, self.base.solve, r_free, rtol, self.maxit, delta)
            self.n_iter += it
            if x is not None:
                return x
        return self.base.solve(r_free)  # fresh base = current matrix: exact
