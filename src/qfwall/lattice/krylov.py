"""Contact solves ``(K + K_c) x = r``: GMRES preconditioned by a frozen factorization
(:mod:`qfwall.lattice.linsolve`).

* :func:`gmres` - right-preconditioned GMRES without restart; the Arnoldi step (modified
  Gram-Schmidt, Givens rotations) is Numba, only the preconditioner (SuperLU) and the
  contact products are called from Python.
* :class:`ContactSolver` - ``K_c`` (consistent contact linearisation) changes at every
  predictor iteration; a :class:`~qfwall.lattice.linsolve.LowRankSolver` whose base is
  ``K + K_c`` frozen at one iteration (then updated exactly for the beams removed since)
  preconditions GMRES on the current matrix; the base is refactorized when GMRES needs
  more than ``maxit`` preconditioner solves. Measured on the 2500-particle tension test
  (seed 0, session 3): a base refactorized at the previous iteration needs as many GMRES
  iterations as an old one - the mismatch comes from a few contacts per iteration (mostly
  slivers, S_r < 1e-4 l_p^2) whose linearisation changes by > 10 %, not from a slow
  drift. A Woodbury correction for those contacts was estimated and not built: it needs
  ~5 new columns ``M^-1 e_d`` per solve (1.8 new particles per solve against the base),
  and a 6-column SuperLU solve costs 3.1 single ones (2.1 against 0.68 ms, session 4).

Session 5, what limits GMRES (3 iterations per solve even at a tolerance of 0.1): dumped
solves show the residual on one or two particles, and ``(A - M) M^-1 r`` ~ 0.25 |r| coming
from one contact that is new since the base or changed by 50 %. Measured and rejected: a
two-level preconditioner ``z = z1 + E_S A_SS^-1 E_S^T (v - A z1)`` on the dofs of the up
to 30 (150) particles of the contacts changed by > 10 % (12187 (12209) against 13681 GMRES
iterations, no time saved): a local correction moves bonded particles against their
neighbours, the coupling needs the global response ``M^-1 E_S``. Low-rank updates of the
base for the contacts changed by > 30 % would need ~1 update (1.9 columns) per solve
(3925 over 3962 solves, counted), as many column solves as the GMRES iterations saved.

Session 5: the base holds at most ``solver.contact_rank`` = 60 removed-beam columns (was
150): refactorized more often it is also fresher for the contacts - seed 0 / 101: 13863 /
14878 against 14885 / 15864 triangular solves, 110 / 164 against 87 / 144 factorizations,
smaller Woodbury products; 45 left 13 against 9 unconverged equilibria on seed 101.

Session 5, measured and rejected: the base factorized in float32 (``splu`` of
``K0.astype(float32)``, Woodbury in float64). Its forward error is ~1e-4 but its residual
``|K0 z - v| / |v|`` ~3e-2 (stiffness contrast), so ``A M^-1 v = v + D M^-1 v`` no longer
holds: with it the true residual was 6e-3 at a GMRES tolerance of 1e-10 (synthetic
matrix, contrast 1e5), so the products need ``K0 z`` in full (float64, 0.09 ms per
iteration). Tension seed 0, 5 + 5 runs alternated: 20.87 against 20.67 s CPU mean
(triangular-solve timer 8.62 against 9.17 s, factorizations 2.16 against 2.37 s, the full
products ~1.1 s for 12 220 iterations; 4141 against 4106 predictor iterations, physics
within 5e-5): not kept.

Session 6 (tension seed 0; counters, and the SuperLU timers ``lu_solve`` + ``lu_factor``
because the CPU time of one unchanged run varied 19.4-23.1 s beside the other jobs):
11 259 GMRES preconditioner solves (0.68 ms) and 848 removed-beam column solves (3 columns
in one call, 1.45 ms against 3 x 0.68 ms single calls) are the triangular solves; a
removal's re-solve already starts from ``M^-1 ke u_e`` and returns after the residual check
of that direction without a triangular solve (502 of 840). Measured and rejected:
unpreconditioned directions (flexible GMRES: ``z = v``, ``A z`` = base product + Woodbury
terms + contacts, no triangular solve) at iteration 1 (1-2, 1-3) with the budget of 8
preconditioned iterations kept: 13 287 (13 286, 13 380) against 13 794 triangular solves but
14 570 (17 505, 20 541) against 12 099 GMRES iterations at ~0.2 ms a product, triangular-solve
timer 8.8 (9.1, 9.0) against 9.0-9.2 s; counted within the 8 they only refactorize earlier
(132 / 147 factorizations). The base refactorized at a removal when the last GMRES needed
>= 6 (4) iterations: 128 (168) factorizations, timers 11.90 -> 12.24 (13.25) s.

Session 7: each iteration is one triangular solve and one Numba call
(:func:`_contact_step`), bitwise the former NumPy sequence. Measured and reverted: the
Woodbury correction ``Z w`` (the ``dgemv``, 35 of the ~90 us of the step) deferred to the
GMRES solution (``z_k`` formed on the ~900 contact dofs only, for the products): step 92 ->
72 us, but the solution 15 -> 58 us (the product once per solve, 2.7 iterations a solve)
and the row gather from the column-major ``Z`` 12 us a solve: no time saved, and the
rounding moved the iterates (seed 0 / 101: 4111 / 3976 against 4106 / 3922 predictor
iterations). A row-major copy of ``Z`` would save ~0.1 s at most.

Measured and rejected in session 4: recycling the last 8 preconditioned directions ``z``
of the previous solves (kept with their lattice images ``K z``, so that their images under
the current matrix need contact elements only, no triangular solve). First in the search
space they made the residual small with solution errors up to 1000 x the tolerance on soft
modes (loose particles held by contacts); after ``M^-1 b`` the 2500-particle tension test
(seed 0) took 39.4 s CPU against 29.9 s: 13879 against 14047 GMRES iterations (the few
changing contacts differ from one solve to the next after all), 4794 against 4530 predictor
iterations, 258 against 151 factorizations.
"""

from __future__ import annotations

import time

import numba
import numpy as np
import scipy.sparse as sp

from qfwall.lattice.linsolve import LowRankSolver, woodbury


@numba.njit(cache=True)
def _arnoldi(V, H, k, w, cs, sn, g, dep_tol) -> int:
    """Arnoldi step k of GMRES with ``w = A z_k``: modified Gram-Schmidt of ``w`` against
    ``V[:k+1]`` (in place), column k of ``H``, the previous Givens rotations and a new one;
    ``g`` is the rotated right-hand side, ``|g[k+1]|`` the residual norm. Returns 0
    (nothing stored) if ``w`` lies in ``span V[:k+1]`` within ``dep_tol |w|`` (a recycled
    direction that brings nothing new), 2 on an exact breakdown (``w`` in the span with
    ``dep_tol = 0``: the solution is in the search space), else 1."""
    # dot products by BLAS (np.dot), the updates as explicit loops: the same operations as
    # ``w -= h * V[j]`` and ``V[k+1] = w / hn`` without their temporaries
    n = len(w)
    w0 = np.sqrt(np.dot(w, w))
    for j in range(k + 1):
        vj = V[j]
        h = np.dot(w, vj)
        H[j, k] = h
        for i in range(n):
            w[i] -= h * vj[i]
    hn = np.sqrt(np.dot(w, w))
    if dep_tol > 0.0 and hn <= dep_tol * w0:
        return 0
    H[k + 1, k] = hn
    vk1 = V[k + 1]
    if hn > 0.0:
        for i in range(n):
            vk1[i] = w[i] / hn
    else:
        vk1[:] = 0.0
    for j in range(k):
        a = H[j, k]
        c = H[j + 1, k]
        H[j, k] = cs[j] * a + sn[j] * c
        H[j + 1, k] = -sn[j] * a + cs[j] * c
    d = np.hypot(H[k, k], H[k + 1, k])
    if d == 0.0:  # w = 0: no progress (cannot happen with a nonsingular A)
        cs[k] = 1.0
        sn[k] = 0.0
        return 2
    cs[k] = H[k, k] / d
    sn[k] = H[k + 1, k] / d
    H[k, k] = d
    H[k + 1, k] = 0.0
    g[k + 1] = -sn[k] * g[k]
    g[k] = cs[k] * g[k]
    return 1 if hn > 0.0 else 2


@numba.njit(cache=True)
def _contact_step(y, k, V, Z, H, cs, sn, g, rows, vals, c, ZmT, luT, piv, cpos, cke, bpos,
                  bke) -> int:
    """One GMRES iteration of :class:`ContactSolver` after the triangular solve
    ``y = K0^-1 v_k``: ``z_k`` = its Woodbury correction (:func:`woodbury`),
    ``w = v_k + (K_c - K_c(base)) z_k`` (:func:`element_matvec_free`) and the Arnoldi
    step; returns the status of :func:`_arnoldi`. One Numba call instead of ~10 NumPy /
    SciPy calls per iteration (same operations in the same order: bitwise unchanged)."""
    zk = Z[k]
    woodbury(y, rows, vals, c, ZmT, luT, piv, zk)
    w = np.zeros(len(zk))
    element_matvec_free(cpos, cke, zk, w, 1.0)
    element_matvec_free(bpos, bke, zk, w, -1.0)
    vk = V[k]
    for i in range(len(w)):
        w[i] = vk[i] + w[i]
    return _arnoldi(V, H, k, w, cs, sn, g, 0.0)


@numba.njit(cache=True)
def _combine(H, g, n, Zt):
    """GMRES solution ``Z^T y`` with ``H[:n, :n] y = g[:n]`` (upper triangular)."""
    y = np.linalg.solve(H[:n, :n], g[:n])
    return np.dot(Zt, y)


def gmres(psolve, delta, b: np.ndarray, rtol: float, maxit: int, first=None, work=None,
          step=None):
    """Right-preconditioned GMRES without restart for ``A x = b``, ``A = M + D``.

    ``psolve(v) = M^-1 v``; ``delta(z) = D z`` (cheap when A and M differ in a few
    elements: ``A M^-1 v = v + D M^-1 v``). ``first = (z, M z)``: another first
    direction than ``M^-1 b`` (flexible GMRES: only ``A z`` has to be exact). ``work``:
    a dict kept by the caller for the Krylov bases (two (maxit, n) blocks, 1 MB at 7100
    dofs: allocated at each call they were fresh pages to fault in). Written
    here rather than scipy's ``gmres`` to stop on ``|b - A x| <= rtol |b|`` (the Givens
    residual, equal to the true one in exact arithmetic with right preconditioning) and to
    count the iterations. Returns
    ``(x, iterations)``, ``x = None`` if not converged in ``maxit`` iterations.
    """
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return np.zeros_like(b), 0
    n = len(b)
    if work is None:
        work = {}
    V, Z = work.get("V"), work.get("Z")
    if V is None or V.shape != (maxit + 1, n):
        V = work["V"] = np.empty((maxit + 1, n))
        Z = work["Z"] = np.empty((maxit, n))
    H = np.zeros((maxit + 1, maxit))
    cs, sn, g = np.zeros(maxit), np.zeros(maxit), np.zeros(maxit + 1)
    g[0] = beta
    np.divide(b, beta, out=V[0])
    for k in range(maxit):
        if k == 0 and first is not None:
            Z[0] = first[0]
            status = _arnoldi(V, H, k, first[1] + delta(Z[0]), cs, sn, g, 0.0)
        elif step is not None:
            status = step(k, V, Z, H, cs, sn, g)
        else:
            Z[k] = psolve(V[k])
            status = _arnoldi(V, H, k, V[k] + delta(Z[k]), cs, sn, g, 0.0)
        if abs(g[k + 1]) <= rtol * beta or status == 2:
            # H[:k+1, :k+1] is upper triangular (the Givens rotations zero H[j+1, j])
            return _combine(H, g, k + 1, Z[: k + 1].T), k + 1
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
        self._hint = None
        self._work: dict = {}  # GMRES bases, reused

    def remove_beam(self, dofs: np.ndarray, ke: np.ndarray, u_e: np.ndarray | None = None):
        """Record a removed beam in the base; with its end displacements ``u_e`` the next
        solve (the re-solve at the same load, residual ``ke u_e`` + the previous one's
        below the tolerance) starts GMRES from ``M^-1 ke u_e``, known without triangular
        solve (:meth:`LowRankSolver.solve_span`): one solve less per removal."""
        self._hint = None
        if self.valid:
            self.valid = self.base.remove_beams([(dofs, ke)], u_e)
            if self.valid:
                self._hint = self.base.last

    def invalidate(self) -> None:
        self.valid = False
        self._hint = None

    def solve(self, K: sp.csr_matrix, cdofs: np.ndarray, cke: np.ndarray, idx: np.ndarray,
              r_free: np.ndarray, rtol: float | None = None) -> np.ndarray:
        """``(K + K_c) x = r`` with ``K_c`` from the element matrices ``cke`` on ``cdofs``;
        ``idx`` free dofs; GMRES to ``rtol`` (default ``self.rtol``); returns x (nf,)."""
        rtol = self.rtol if rtol is None else rtol
        self.n_solve += 1
        for attempt in range(2):
            if not self.valid or attempt or (idx is not self.base.idx and (
                    len(idx) != len(self.base.idx) or np.any(idx != self.base.idx))):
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

            base, wb = self.base, self.base.woodbury_args()

            def step(k, V, Z, H, cs, sn, g, cpos=cpos, bpos=bpos, bke=bke, base=base, wb=wb):
                t0 = time.perf_counter()
                y = base.lu.solve(V[k])
                base.t_lu_solve += time.perf_counter() - t0
                base.n_lu_solve += 1
                return _contact_step(y, k, V, Z, H, cs, sn, g, *wb, cpos, cke, bpos, bke)

            first = None
            if attempt == 0 and self._hint is not None and self.base.last is self._hint:
                beta = float(np.linalg.norm(r_free))
                if beta > 0.0:
                    sl, alpha = self._hint
                    first = (self.base.solve_span(sl, alpha) / beta,
                             self.base.span_vector(sl, alpha) / beta)
            self._hint = None
            x, it = gmres(self.base.solve, delta, r_free, rtol, self.maxit, first, self._work,
                          step)
            self.n_iter += it
            if x is not None:
                return x
        return self.base.solve(r_free)  # fresh base = current matrix: exact
