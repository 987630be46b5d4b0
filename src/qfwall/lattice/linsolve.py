"""Linear solves of the saw-tooth: one sparse LU plus low-rank (Woodbury) updates.

The saw-tooth re-solves after every beam removal. Refactorizing the lattice matrix each
time dominated the run time (measured: 180 s of a 2500-particle tension test to
eps = 3e-4 were 157 s of ``splu``), so the factorization ``K0 = LU`` of a base matrix is
kept and the current matrix is written ``K = K0 + U C U^T``:

* a removed beam contributes its element matrix with a minus sign, of rank 3 (its
  eigen-decomposition, 3 columns of U);
* the active contacts contribute their predictor matrices (eq. 2.19), assembled densely on
  the set D of their dofs (columns ``K0^{-1} e_d`` cached per dof: contacts persist over
  many iterations and steps while their matrices change).

Solve (Woodbury, form without ``C^{-1}``): ``x = y - Z (I + C U^T Z)^{-1} C U^T y`` with
``y = K0^{-1} r``, ``Z = K0^{-1} U``. The base is refactorized when the removed-beam rank exceeds
``max_rank`` or the free-dof set changes; with many contacts (rank > ``max_rank``) the
whole matrix ``K`` is factorized directly instead.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def _lowrank(ke: np.ndarray, sign: float):
    """Columns V (6, r) and coefficients c (r,) with ``sign * ke = V diag(c) V^T``."""
    lam, vec = np.linalg.eigh(ke)
    keep = np.abs(lam) > 1e-10 * np.abs(lam).max()
    return vec[:, keep], sign * lam[keep]


def _factor(K: sp.spmatrix):
    return spla.splu(K.tocsc(), permc_spec="MMD_ATA")


class LowRankSolver:
    """Solves with the free-dof block of ``K0 + removed-beam and contact updates``."""

    def __init__(self, max_rank: int = 150):
        self.max_rank = max_rank
        self.free_key = None
        self.lu = None
        self.n_factor = 0
        self.t_factor = 0.0
        self._reset_updates()

    def _reset_updates(self):
        self._zcache: dict[int, np.ndarray] = {}
        self.Ub = None  # (nf, mb) removed-beam columns
        self.Zb = None
        self.cb = np.zeros(0)

    def refactor(self, K: sp.csr_matrix, free_idx: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.idx = free_idx
        self.pos = -np.ones(K.shape[0], np.int64)
        self.pos[free_idx] = np.arange(len(free_idx))
        self.lu = _factor(K[free_idx][:, free_idx])
        self.free_key = (len(free_idx), int(free_idx.sum()))
        self._reset_updates()
        self.n_factor += 1
        self.t_factor += time.perf_counter() - t0

    def _columns(self, dofs: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Rows of V at free dofs, scattered into (nf, r) dense columns."""
        nf = len(self.idx)
        U = np.zeros((nf, V.shape[-1]))
        p = self.pos[dofs]
        ok = p >= 0
        U[p[ok]] = V[ok]
        return U

    def remove_beam(self, dofs: np.ndarray, ke: np.ndarray) -> bool:
        """Record the removal of a beam (global dofs, element matrix); False = refactor needed."""
        V, c = _lowrank(ke, -1.0)
        U = self._columns(dofs, V)
        nz = np.abs(U).sum(axis=0) > 0
        U, c = U[:, nz], c[nz]
        if len(c) == 0:
            return True
        if len(self.cb) + len(c) > self.max_rank:
            return False
        Z = self.lu.solve(U)
        self.Ub = U if self.Ub is None else np.hstack((self.Ub, U))
        self.Zb = Z if self.Zb is None else np.hstack((self.Zb, Z))
        self.cb = np.concatenate((self.cb, c))
        return True

    def _dof_columns(self, fdofs: np.ndarray) -> np.ndarray:
        """Cached ``K0^{-1} e_d`` for free-dof positions ``fdofs`` (nf, k)."""
        new = [d for d in fdofs.tolist() if d not in self._zcache]
        if new:
            E = np.zeros((len(self.idx), len(new)))
            E[new, np.arange(len(new))] = 1.0
            Z = self.lu.solve(E)
            for k, d in enumerate(new):
                self._zcache[d] = Z[:, k]
        return np.column_stack([self._zcache[d] for d in fdofs.tolist()])

    def solve(self, r_free: np.ndarray, contacts=None) -> np.ndarray | None:
        """Solve with the current matrix; ``contacts`` = (dofs (k, 6), ke (k, 6, 6)) or None.

        Returns None when the contact dof set is too large (caller factorizes K directly).
        """
        y = self.lu.solve(r_free)
        has_b = self.Ub is not None
        has_c = contacts is not None and len(contacts[0]) > 0
        if not (has_b or has_c):
            return y
        blocks_U, blocks_Z, mb = [], [], 0
        if has_b:
            blocks_U.append(self.Ub)
            blocks_Z.append(self.Zb)
            mb = len(self.cb)
        if has_c:
            dofs, ke = contacts
            p = self.pos[dofs]  # (k, 6) free positions, -1 = prescribed
            D = np.unique(p[p >= 0])
            if len(D) > 2 * self.max_rank:
                return None
            loc = np.searchsorted(D, np.where(p >= 0, p, D[0]))
            M = np.zeros((len(D), len(D)))
            ok = p >= 0
            for q in range(len(dofs)):
                o = ok[q]
                li = loc[q][o]
                M[np.ix_(li, li)] += ke[q][np.ix_(o, o)]
            ZD = self._dof_columns(D)
            UD = np.zeros((len(self.idx), len(D)))
            UD[D, np.arange(len(D))] = 1.0
            blocks_U.append(UD)
            blocks_Z.append(ZD)
        U = np.hstack(blocks_U)
        Z = np.hstack(blocks_Z)
        m = U.shape[1]
        C = np.zeros((m, m))
        if has_b:
            C[:mb, :mb] = np.diag(self.cb)
        if has_c:
            C[mb:, mb:] = M
        UtZ = U.T @ Z
        Uty = U.T @ y
        w = np.linalg.solve(np.eye(m) + C @ UtZ, C @ Uty)
        return y - Z @ w
