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
    """LU of a symmetric positive definite block without pivoting, ordering on A^T + A.

    SuperLU is a general LU; told the matrix is symmetric (SymmetricMode, no row pivoting)
    it factorizes the 7500-dof lattice of 2500 particles in 46 ms with 0.65 M entries and
    solves in 1.6 ms (measured), against 137 ms / 1.5 M / 2.8 ms with MMD_ATA."""
    return spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


class LowRankSolver:
    """Solves with the free-dof block of ``K0 + removed-beam and contact updates``."""

    def __init__(self, max_rank: int = 150, direct_below: int = 3000):
        self.max_rank = max_rank
        self.direct_below = direct_below  # small systems: factorize K (+ K_c) directly
        self.free_key = None
        self.lu = None
        self.n_factor = 0
        self.t_factor = 0.0
        self._reset_updates()

    def _reset_updates(self):
        self._slot = -np.ones(len(getattr(self, "idx", ())) or 1, np.int64)
        self._zbuf = None
        self._nz = 0
        self.Ub = None  # removed-beam columns, sparse: rows (mb, 6) free positions, vals (mb, 6)
        self.Ub_rows = np.zeros((0, 6), np.int64)
        self.Ub_vals = np.zeros((0, 6))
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
        p = self.pos[dofs]
        V = np.where((p >= 0)[:, None], V, 0.0)
        nz = np.abs(V).sum(axis=0) > 0
        V, c = V[:, nz], c[nz]
        if len(c) == 0:
            return True
        if len(self.cb) + len(c) > self.max_rank:
            return False
        rows = np.where(p >= 0, p, 0)
        U = np.zeros((len(self.idx), len(c)))
        np.add.at(U, rows, V)
        Z = self.lu.solve(U)
        self.Ub = True
        self.Ub_rows = np.vstack((self.Ub_rows, np.repeat(rows[None, :], len(c), axis=0)))
        self.Ub_vals = np.vstack((self.Ub_vals, V.T))
        self.Zb = Z if self.Zb is None else np.hstack((self.Zb, Z))
        self.cb = np.concatenate((self.cb, c))
        return True

    def _dof_columns(self, fdofs: np.ndarray) -> np.ndarray:
        """``K0^{-1} e_d`` for free-dof positions ``fdofs`` (nf, k), cached in one array."""
        slot = self._slot[fdofs]
        new = fdofs[slot < 0]
        if len(new):
            nf = len(self.idx)
            if self._zbuf is None or self._nz + len(new) > self._zbuf.shape[1]:
                cap = max(2 * (self._nz + len(new)), 64)
                buf = np.empty((nf, cap))
                if self._zbuf is not None:
                    buf[:, : self._nz] = self._zbuf[:, : self._nz]
                self._zbuf = buf
            E = np.zeros((nf, len(new)))
            E[new, np.arange(len(new))] = 1.0
            self._zbuf[:, self._nz : self._nz + len(new)] = self.lu.solve(E)
            self._slot[new] = np.arange(self._nz, self._nz + len(new))
            self._nz += len(new)
            slot = self._slot[fdofs]
        return self._zbuf[:, slot]

    def solve(self, r_free: np.ndarray, contacts=None) -> np.ndarray | None:
        """Solve with the current matrix; ``contacts`` = (dofs (k, 6), ke (k, 6, 6)) or None.

        Returns None when the contact dof set is too large (caller factorizes K directly).
        ``r_free`` may be (nf,) or (nf, k) (k right-hand sides, solved one by one).
        """
        if r_free.ndim == 2:
            cols = [self.solve(r_free[:, c], contacts) for c in range(r_free.shape[1])]
            return None if any(c is None for c in cols) else np.column_stack(cols)
        y = self.lu.solve(r_free)
        has_b = self.Ub is not None
        has_c = contacts is not None and len(contacts[0]) > 0
        if not (has_b or has_c):
            return y
        mb = len(self.cb) if has_b else 0
        D = np.zeros(0, np.int64)
        if has_c:
            dofs, ke = contacts
            p = self.pos[dofs]  # (k, 6) free positions, -1 = prescribed
            D = np.unique(p[p >= 0])
            if len(D) > 2 * self.max_rank:
                return None
            ok = p >= 0
            loc = np.searchsorted(D, np.where(ok, p, D[0]))
            M = np.zeros((len(D), len(D)))
            w = ke * (ok[:, :, None] & ok[:, None, :])
            np.add.at(M, (loc[:, :, None], loc[:, None, :]), w)
            ZD = self._dof_columns(D)
        blocks = ([self.Zb] if has_b else []) + ([ZD] if has_c else [])
        m = sum(z.shape[1] for z in blocks)
        # U^T Z and U^T y by gathering rows (U is sparse: 6 entries per beam column, unit
        # columns for the contact dofs); Z stays in blocks (no copies of nf x m arrays)
        UtZ = np.empty((m, m))
        Uty = np.empty(m)
        cols = np.cumsum([0] + [z.shape[1] for z in blocks])
        for k, z in enumerate(blocks):
            sl = slice(cols[k], cols[k + 1])
            if has_b:
                UtZ[:mb, sl] = np.einsum("ak,akm->am", self.Ub_vals, z[self.Ub_rows])
            if has_c:
                UtZ[mb:, sl] = z[D]
        if has_b:
            Uty[:mb] = np.einsum("ak,ak->a", self.Ub_vals, y[self.Ub_rows])
        if has_c:
            Uty[mb:] = y[D]
        C = np.zeros((m, m))
        if has_b:
            C[np.arange(mb), np.arange(mb)] = self.cb
        if has_c:
            C[mb:, mb:] = M
        w = np.linalg.solve(np.eye(m) + C @ UtZ, C @ Uty)
        for k, z in enumerate(blocks):
            y = y - z @ w[cols[k] : cols[k + 1]]
        return y
