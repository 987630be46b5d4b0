"""Linear solves of the saw-tooth: sparse LU and Woodbury updates for removed beams.

* :class:`LowRankSolver` - the saw-tooth re-solves after every beam removal; refactorizing
  the lattice matrix each time dominated the run time in session 1 (180 s of a
  2500-particle tension test to eps = 3e-4 were 157 s of ``splu``). The factorization
  ``K0 = LU`` of a base matrix is kept and the current matrix is ``K = K0 + U C U^T``, a
  removed beam contributing its element matrix with a minus sign (rank 3: its
  eigen-decomposition). Solve (Woodbury): ``x = y - Z (I + C U^T Z)^{-1} C U^T y`` with
  ``y = K0^{-1} r``, ``Z = K0^{-1} U`` (stored in a preallocated buffer). The base is
  refactorized when the rank exceeds ``max_rank`` or the free-dof set changes.
* With active contacts: :class:`qfwall.lattice.krylov.ContactSolver` (GMRES preconditioned
  by a :class:`LowRankSolver` of lattice + contacts frozen at one iteration).

Triangular solves of SuperLU (0.78 ms for 7100 dofs, 0.65 M entries in L + U) are the
floor per iteration: measured and rejected for that matrix - COLAMD / MMD_ATA orderings
(1.1-1.2 M entries), a geometric nested dissection (0.96 M), ``spilu`` (drop 1e-5: 6
GMRES iterations on the exact matrix), float32 factors (residual 3e-2), the ``relax`` and
``panel_size`` options (no change); in the run, reusing the first minimum-degree ordering
(matrix permuted, NATURAL order: 25.6 against 21.4 ms per refactorization with the
permutation) and the Woodbury correction in one Numba loop (no measurable change).
Session 5, own triangular solves in Numba on SuperLU's factors (7100 dofs, 0.24 M entries in
L, symmetric pattern, perm_r = perm_c): column sweeps over L and U 0.64 ms, supernodal
panels 0.56 ms, the same over L alone (``U = D L^T`` of a symmetrized preconditioner)
0.57 ms, relaxed supernodes (width 16-128, explicit zeros) 0.67-1.9 ms, against 0.6-0.8 ms
for ``SuperLU.solve`` on the same (shared) machine: the solves are bound by the short
columns (mean supernode width 4), not by memory; not worth a second factor format.
Session 7, measured and not kept: the free-dof block ``K[idx][:, idx]`` extracted by one
Numba pass (same CSR arrays) 0.46 against 0.77 ms, i.e. 0.03 s for 110 factorizations.
"""

from __future__ import annotations

import time

import llvmlite.binding as ll
import numba
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import types
from numba.extending import get_cython_function_address

# LAPACK dgetrs (the solve of scipy.linalg.lu_solve, same library) callable from Numba: an
# external symbol resolved by name at link time, so the kernels calling it stay cacheable
# (a ctypes function pointer is a "dynamic global" that disables Numba's cache)
ll.add_symbol("qfwall_dgetrs", get_cython_function_address("scipy.linalg.cython_lapack",
                                                           "dgetrs"))
_P32, _PD = types.CPointer(types.int32), types.CPointer(types.float64)
_dgetrs = types.ExternalFunction(
    "qfwall_dgetrs",
    types.void(types.CPointer(types.int8), _P32, _P32, _PD, _P32, _P32, _PD, _P32, _P32))


@numba.njit(cache=True)
def woodbury(y, rows, vals, c, ZmT, luT, piv, out) -> None:
    """``out = y - Z (I + C U^T Z)^{-1} C U^T y`` (Woodbury, see :class:`LowRankSolver`):
    ``U`` by its rows (m, 6) and values (m, 6), ``Z`` by ``ZmT = Z.T`` (m, n; C-contiguous
    for every m, so one compiled signature: an (n, m) argument is typed C for m <= 1 and F
    above, and the second signature was loaded inside the timed run), the capacitance matrix
    by its LU (``luT``: the transpose of LAPACK's column-major factor, also C-contiguous for
    every m; ``piv`` 1-based int32). One call instead of
    five NumPy / SciPy ones per GMRES iteration. Bitwise the former NumPy expression:
    ``U^T y`` summed in the two-lane order of NumPy's ``einsum`` (SSE baseline), the
    capacitance solve by the same ``dgetrs``, ``Z w`` by the same BLAS ``dgemv``."""
    m = len(c)
    if m == 0:
        out[:] = y
        return
    w = np.empty(m)
    for a in range(m):
        s0 = 0.0
        s1 = 0.0
        for b in range(0, 6, 2):
            s0 += vals[a, b] * y[rows[a, b]]
            s1 += vals[a, b + 1] * y[rows[a, b + 1]]
        w[a] = c[a] * (0.0 + (s0 + s1))
    iv = np.empty(5, np.int32)  # n, nrhs, lda, ldb, info
    iv[0] = m
    iv[1] = 1
    iv[2] = m
    iv[3] = m
    trans = np.empty(1, np.int8)
    trans[0] = 78  # "N"
    _dgetrs(trans.ctypes, iv[0:1].ctypes, iv[1:2].ctypes, luT.ctypes, iv[2:3].ctypes,
            piv.ctypes, w.ctypes, iv[3:4].ctypes, iv[4:5].ctypes)
    t = np.dot(ZmT.T, w)
    for i in range(len(y)):
        out[i] = y[i] - t[i]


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
        self.n_lu_solve = 0  # triangular solves (columns) and their time
        self.t_lu_solve = 0.0
        self.m = 0
        self.last = None

    def refactor(self, K: sp.csr_matrix, free_idx: np.ndarray) -> None:
        t0 = time.perf_counter()
        self.idx = free_idx
        self.pos = -np.ones(K.shape[0], np.int64)
        self.pos[free_idx] = np.arange(len(free_idx))
        self.lu = _factor(K[free_idx][:, free_idx])
        self.m = 0  # removed-beam columns: rows (m, 6) free positions, vals (m, 6), Z, c
        self.U_rows = np.zeros((self.max_rank, 6), np.int64)
        self.U_vals = np.zeros((self.max_rank, 6))
        # column-major: Z[:, :m] @ w reads one contiguous block (m = 40: 62 against 127 us)
        self.Z = np.empty((len(free_idx), self.max_rank), order="F")
        self.c = np.zeros(self.max_rank)
        self._cap = None  # LU of the capacitance matrix for the current m
        self._wb = None  # arguments of woodbury() for the current m
        self.last = None
        self.n_factor += 1
        self.t_factor += time.perf_counter() - t0

    def remove_beam(self, dofs: np.ndarray, ke: np.ndarray) -> bool:
        """Record the removal of a beam (global dofs, element matrix); False = refactor needed."""
        return self.remove_beams([(dofs, ke)])

    def remove_beams(self, beams: list, u_e: np.ndarray | None = None) -> bool:
        """Record the removal of beams ``[(dofs, ke), ...]`` (one multi-RHS solve for all);
        False = refactor needed (nothing recorded).

        ``u_e`` (one beam only): its end displacements; ``self.last = (slice, alpha)`` then
        gives the force the beam exerted, ``ke u_e = U[:, slice] alpha`` on the free dofs,
        the residual of the re-solve (:meth:`solve_span`: its solution without triangular
        solve)."""
        cols = []
        self.last = None
        for dofs, ke in beams:
            V, c = _lowrank(ke, -1.0)
            alpha = -c * (V.T @ u_e) if u_e is not None else None  # ke = -V diag(c) V^T
            p = self.pos[dofs]
            V = np.where((p >= 0)[:, None], V, 0.0)
            nz = np.abs(V).sum(axis=0) > 0
            if nz.any():
                cols.append((np.where(p >= 0, p, 0), V[:, nz], c[nz]))
                if alpha is not None and len(beams) == 1:
                    self.last = (slice(self.m, self.m + int(nz.sum())), alpha[nz])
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
        t0 = time.perf_counter()
        self.Z[:, self.m:self.m + k] = self.lu.solve(U)
        self.t_lu_solve += time.perf_counter() - t0
        self.n_lu_solve += k
        self.m += k
        self._cap = self._wb = None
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

    def woodbury_args(self) -> tuple:
        """``(rows, vals, c, Z.T, lu.T, piv)`` of :func:`woodbury` for the current removals."""
        if self._wb is None:
            m = self.m
            if m == 0:
                self._wb = (np.zeros((0, 6), np.int64), np.zeros((0, 6)), np.zeros(0),
                            self.Z[:, :0].T, np.zeros((0, 0)), np.zeros(0, np.int32))
            else:
                lu, piv = self._capacitance()
                self._wb = (self.U_rows[:m], self.U_vals[:m], self.c[:m], self.Z[:, :m].T,
                            np.asfortranarray(lu).T, (piv + 1).astype(np.int32))
        return self._wb

    def solve(self, r_free: np.ndarray) -> np.ndarray:
        """``K^{-1} r`` on the free dofs; ``r_free`` (nf,) or (nf, k)."""
        t0 = time.perf_counter()
        y = self.lu.solve(r_free)
        self.t_lu_solve += time.perf_counter() - t0
        self.n_lu_solve += 1 if r_free.ndim == 1 else r_free.shape[1]
        return self._correct(y)

    def span_vector(self, sl: slice, alpha: np.ndarray) -> np.ndarray:
        """``U[:, sl] alpha`` on the free dofs (recorded removal columns)."""
        v = np.zeros(len(self.idx))
        np.add.at(v, self.U_rows[sl].ravel(), (self.U_vals[sl] * alpha[:, None]).ravel())
        return v

    def solve_span(self, sl: slice, alpha: np.ndarray) -> np.ndarray:
        """``K^{-1} U[:, sl] alpha`` without triangular solve: ``K0^{-1} U = Z``."""
        return self._correct(self.Z[:, sl] @ alpha)

    def _correct(self, y: np.ndarray) -> np.ndarray:
        """Woodbury: ``K^{-1} r`` from ``y = K0^{-1} r`` (NumPy: ~850 calls a test; the GMRES
        iterations use :func:`woodbury`, whose first call from Python would load a second
        compiled signature, 0.11 s, inside the timed run)."""
        m = self.m
        if m == 0:
            return y
        rows, vals, c = self.U_rows[:m], self.U_vals[:m], self.c[:m]
        Uty = np.einsum("ak,ak...->a...", vals, y[rows])
        w = sla.lu_solve(self._capacitance(), c.reshape((m,) + (1,) * (y.ndim - 1)) * Uty,
                         check_finite=False)
        return y - self.Z[:, :m] @ w
