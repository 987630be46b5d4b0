"""Implicit predictor–corrector with the sequentially linear ("saw-tooth") rule (§2.4).

Each load increment ``lam_a -> lam_b`` (thesis §2.4.4, fig. 2.14) is solved one of two ways.

A. No active contact (``solver.event_driven``, default): the lattice is linear between
   removals, ``u(lam) = U lam`` with ``U`` the response to unit load channels (one solve per
   channel after each removal). Along the increment every beam's ``P`` is piecewise linear,
   so the load at which the next beam reaches ``P = 1`` is known in closed form
   (:func:`qfwall.lattice.beams.first_crossing`): the state jumps there, the beam is removed,
   the cascade at that load follows the saw-tooth rule (largest ``P > 1`` first, re-solve,
   repeat), and the path goes on. The curve and the crack pattern are then exactly
   independent of the increment. Contacts are looked for after each cascade and at
   ``lam_b``; the first contact hands the increment over to B.
B. With contacts: prescribed dofs set to ``R lam_b`` and the previous increment repeated as
   the initial guess; equilibrium by the predictor–corrector (§2.4.2): the matrix is the
   lattice matrix plus the linearised stiffness of every active contact (eq. 2.15–2.19),
   rebuilt at each iteration - by default the consistent linearisation of the contact law
   (``solver.predictor = "consistent"``, central differences, :func:`contact_jacobians`),
   or the springs of eq. 2.16–2.18 (``"secant"``). The secant springs miss the normal
   rotation of corner overlaps and the ``mu dF_n`` coupling of slipping contacts: the
   iteration then only converged linearly (rate ~0.8 measured at 400 particles, 9121
   iterations and 22 unconverged equilibria for 100 steps, against 567 and 0 with the
   consistent matrix). The update is relaxed, ``u += h du``, with ``h`` halved whenever
   the relative residual grows by more than ``relax_tol`` (eq. 2.20); after
   ``relax_recover`` successive decreases ``h`` doubles again (up to 1); converged when
   ``|r_free| / max(|f_ext|, |f_c|) < tol`` (1e-7; ``f_c`` the contact forces, which take
   over as the force scale when the reactions vanish). Then the saw-tooth (§2.4.1): if
   some breakable beam has ``P > 1``, remove the one with the largest ``P`` and
   re-equilibrate at ``lam_b``.

After each removal the independent groups (§2.4.3: connected components of the beam graph
without boundary conditions on >= 3 dofs including an x and a y displacement) are removed;
the component search is skipped when the ends of the removed beam keep a common bonded
neighbour (the beam was no bridge). Finally the contact history and energies are committed.

Energies (eq. 3.1, 3.2, 5.1): ``E_tot`` trapezoid of external forces (reactions at the
prescribed dofs, applied forces elsewhere) times displacement increments between
consecutive equilibrium states; ``E_F`` by Rinaldi & Lai (eq. 3.1) between the same states;
``E_mu`` = sum over contacts of ½(F_t^{n+1} + F_t^n) Δδu_s (eq. 3.2);
``E_E = E_tot - E_F - E_mu``.

Linear solves (:mod:`~qfwall.lattice.linsolve`, :mod:`~qfwall.lattice.krylov`):
``LowRankSolver`` (one LU of the lattice matrix, beam removals as rank-3 Woodbury updates)
without contact; ``ContactSolver`` (GMRES preconditioned by a frozen LU of lattice +
contacts, contacts applied element by element, inexact-Newton tolerance, see
:meth:`~qfwall.lattice.newton.PredictorCorrector._solve`) with contacts.

Where the time goes (2500-particle tension to eps = 3e-3, seed 0, session 4, machine load
~6): 28.2 s CPU (the session-3 code 30.9 s in the same conditions): 1498 increments with
contacts, 2378 equilibria, 4749 predictor iterations, 14883 GMRES iterations; 17485
SuperLU triangular solves (0.71 ms each: 12.4 s) and 154 factorizations (3.4 s) are 56 %;
contact linearisation ~2.4 s, detection ~1.8 s, Woodbury corrections ~2 s, sparse
products K u ~1.2 s, GMRES bookkeeping ~1.1 s. Session 4 removed shapely from the Verlet
rebuild (1.0 s) and from the mesh (0.9 s).

Session 5 (same test, cProfile, machine load ~4): 25.1 s CPU; 4109 predictor iterations
(extrapolated initial guesses, :meth:`Solver._extrapolate`), 12168 GMRES iterations, 110
factorizations: 13863 triangular solves 10.4 s, factorizations 2.4 s, contact
linearisation 1.9 s, detection 1.4 s, K u 1.0 s, Woodbury corrections ~1 s, GMRES
bookkeeping ~0.9 s, removed-beam columns of the contact preconditioner 1.6 s. 2378
equilibria: 1497 first equilibria of an increment (1319 predictor iterations) and 881
re-solves after a removal (2735 iterations, ~3.1 each: residual ~0.1 -> 1e-4 -> 1e-7,
each step limited by the GMRES tolerance floor or by contacts appearing).
Session 5, second pass (cProfile, same counters): the ~4 s outside the timers were K u in
:meth:`_forces` (6750 sparse products, 0.9 s), the Woodbury columns of removed beams (1.4 s)
and per-iteration NumPy bookkeeping; the polygon clip allocated a buffer and copied the
polygon per edge (contact linearisation 1.86 -> 1.42 s, detection 1.20 -> 1.14 s under
cProfile). With the clip, GMRES bases, masks, lookups and gauge fits made allocation-free
or cached (results bitwise unchanged): 21.3 -> 19.8 s CPU at 0.64 ms per triangular solve.

Session 7 (same test, seed 0; results bitwise unchanged, curves and final u hashed, seed 101
too): one Numba call per GMRES iteration (Woodbury correction with LAPACK ``dgetrs`` as an
external symbol, contact products, Arnoldi; :mod:`~qfwall.lattice.krylov`), one per
``_forces`` for the contact state (lookup, forces, slip factor, status, change counts,
``|f_c|``, dofs) and one for the residual and its norms, the narrow phase over the
candidates that may touch with a motion bound proving the apart pairs apart
(:mod:`~qfwall.lattice.detect`), the most critical beam, the work increment and the relaxed
update in one pass each. cProfile outside SuperLU (solve + gstrf): 10.3 -> 9.0 s (SuperLU
8.9 + 2.1 s before, 9.1 + 2.1 s after: the machine's speed varies by +-10 %); alternated
idle runs against the session-6 code (94290d2), CPU s: 19.66 / 19.63 / 20.15 / 19.80 / 20.39
/ 20.34 against 19.11 / 19.54 / 18.68 / 18.87 / 18.89 / 19.44 at the intermediate commits.
Left per run: contact linearisation 1.27 s (240 ns per contact-law evaluation, ~100 of them
the clip), GMRES step kernel 1.0 s (35 of its ~90 us the Woodbury ``dgemv``), narrow phase
0.7 s (the ~300 touching pairs), ``K u`` 0.75 s (SciPy's CSR product: a Numba one took
198 us against 97 us, BSR 117 us).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from math import comb

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from qfwall.lattice.beams import BeamNetwork, most_critical
from qfwall.lattice.contact import ContactSet
from qfwall.lattice.detect import ContactDetector
from qfwall.lattice.events import EventDriven
from qfwall.lattice.krylov import ContactSolver
from qfwall.lattice.linsolve import LowRankSolver
from qfwall.lattice.mesh import Lattice
from qfwall.lattice.newton import PredictorCorrector, _lookup


@numba.njit(cache=True)
def _work_increment(free, F_lam, f_int, active, u, u_prev, f_prev):
    """External forces ``f_ext`` (applied on free dofs, reactions ``f_int`` on prescribed
    ones) and ``(f_prev + f_ext) . du`` over the active particles' dofs (trapezoid of
    E_tot, eq. 5.1) in one pass; the dot product by the BLAS ``ddot`` of NumPy's ``@``."""
    n = len(u)
    f_ext = np.empty(n)
    s = np.empty(n)
    du = np.empty(n)
    for k in range(n):
        f_ext[k] = F_lam[k] if free[k] else f_int[k]
        du[k] = u[k] - u_prev[k] if active[k // 3] else 0.0
        s[k] = f_prev[k] + f_ext[k]
    return f_ext, np.dot(s, du)


@dataclass
class Problem:
    """Boundary conditions and loading of one virtual test on one lattice.

    ``fixed`` (k,) prescribed dofs with values ``R @ lam`` (R: (k, nch)); ``F`` (ndof, nch)
    applied forces ``F @ lam``; ``path`` (nsteps + 1, nch) channel amplitudes, starting at 0.
    ``scale``/``breakable`` per beam (support beams: k_p, unbreakable).
    ``measure(solver, u, f_ext, lam) -> dict`` gives the test's curve columns.
    """

    fixed: np.ndarray
    R: np.ndarray
    F: np.ndarray
    path: np.ndarray
    scale: np.ndarray
    breakable: np.ndarray
    measure: object
    info: dict = field(default_factory=dict)


@dataclass
class SolverOptions:
    contact: bool = True
    tol: float = 1e-7
    relax_tol: float = 1e-4
    relax_rel: float = 1e-2
    relax_back: float = 10.0
    stall_iter: int = 30
    frozen_status: bool = False
    h_min: float = 1.0 / 64
    relax_recover: int = 3
    slip_kt: float = 1.0
    max_iter: int = 200
    max_removals: int = 1_000_000
    event_driven: bool = True
    predictor: str = "consistent"
    gmres_rtol: float = 3e-3
    gmres_rtol_max: float = 0.25
    gmres_forcing: float = 0.5
    gmres_maxit: int = 8
    contact_rank: int = 60
    flip_average: bool = True
    depth_step: bool = True
    extrapolation: int = 2


COLUMNS = (
    "step", "E_tot", "E_F", "E_mu", "E_E", "n_broken", "n_contacts", "closed_ratio",
    "n_removed_particles", "iterations", "residual", "E_beams",
)


class Solver(EventDriven, PredictorCorrector):
    """State and algorithm of one realization (see module docstring)."""

    def __init__(self, lattice: Lattice, material, problem: Problem, seed, options=None):
        self.L = lattice
        self.mat = material
        self.pb = problem
        self.opt = options or SolverOptions()
        n = lattice.n
        self.n = n
        self.ndof = 3 * n
        self.net = BeamNetwork(
            lattice.centres, lattice.bi, lattice.bj, lattice.h_b,
            material.E_bar, material.alpha, material.thickness,
        )
        self.net.scale = problem.scale.astype(float).copy()
        self.net.breakable = problem.breakable.astype(bool).copy()
        self.net.intact = self.net.scale > 0
        self._dropped: list = []
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        w = rng.weibull(material.k, lattice.nb)
        self.eps_cr = material.lambda_eps * w
        self.theta_cr = material.lambda_theta * w
        self.active = np.ones(n, bool)
        self.fixed = np.zeros(self.ndof, bool)
        self.fixed[problem.fixed] = True
        self.fixed_index = problem.fixed.copy()
        self.R = problem.R.copy()
        self.detector = ContactDetector(lattice)
        self.u = np.zeros(self.ndof)
        self.broken: list[int] = []  # beam indices in the order they broke
        self._is_broken = np.zeros(lattice.nb, bool)
        self._n_groups = 0  # calls of _remove_groups (cache key of free(), _bonded())
        self.version = 0
        self.ls = LowRankSolver()  # lattice matrix (no contact)
        # lattice + contacts
        self.cls = ContactSolver(maxit=self.opt.gmres_maxit, max_rank=self.opt.contact_rank)
        self.direct_below = 3000  # dofs: below, refactorize after each removal
        self._refactor = True
        self._ls_pending: list = []  # beam removals not yet recorded in self.ls
        self._K = self.net.matrix()
        # committed contact history (sorted keys)
        self.c_keys = np.zeros(0, np.int64)
        self.c_ut = np.zeros(0)
        self.c_dus = np.zeros(0)
        self.c_Ft = np.zeros(0)
        self.contacts = ContactSet(*(np.zeros(0, np.int64),) * 2, *(np.zeros(0),) * 2,
                                   np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
        self.E_tot = self.E_F = self.E_mu = 0.0
        self.not_converged = 0
        self.debug = False
        self.elastic: dict | None = None
        self.timers = {"solve": 0.0, "contact": 0.0, "criterion": 0.0, "groups": 0.0}
        self._U, self._U_version = None, -1
        # particle -> (neighbour, beam) lists, CSR layout (independent-group shortcut)
        ends = np.r_[lattice.bi, lattice.bj]
        order = np.argsort(ends, kind="stable")
        self._nbr = np.r_[lattice.bj, lattice.bi][order]
        self._nbeam = np.r_[np.arange(lattice.nb), np.arange(lattice.nb)][order]
        self._nptr = np.r_[0, np.cumsum(np.bincount(ends, minlength=n))]
        self.n_events = self.n_states = self.n_nonlinear = 0
        self.n_backtracks = 0
        self.n_flips = 0
        self._p_pref = self.opt.extrapolation  # extrapolation order of the next guess
        self._orders: list = []

    # ------------------------------------------------------------------ helpers
    def free(self) -> np.ndarray:
        """Free dofs (bool, read-only: cached until the next removal, ~9000 calls a test)."""
        key = (self.version, self._n_groups)
        if getattr(self, "_free_key", None) != key:
            self._free = ~self.fixed & np.repeat(self.active, 3)
            self._free.flags.writeable = False
            self._free_key = key
        return self._free

    def free_index(self) -> np.ndarray:
        """``np.flatnonzero(self.free())``, cached like :meth:`free` (read-only)."""
        free = self.free()
        if getattr(self, "_free_index_of", None) is not free:
            self._free_index = np.flatnonzero(free)
            self._free_index.flags.writeable = False
            self._free_index_of = free
        return self._free_index

    def _bonded(self) -> np.ndarray:
        """Beams that exclude contact between their particles (intact, stiffness > 0);
        read-only, cached like :meth:`free`."""
        key = (self.version, self._n_groups)
        if getattr(self, "_bonded_key", None) != key:
            self._bonded_mask = self.net.intact & (self.net.scale > 0)
            self._bonded_mask.flags.writeable = False
            self._bonded_key = key
        return self._bonded_mask

    def _still_linked(self, b: int) -> bool:
        """True if the ends of the removed beam ``b`` keep a common bonded neighbour: the
        beam was then no bridge of the beam graph and no new group can appear (§2.4.3)."""
        on = self._bonded()

        def linked(p: int) -> np.ndarray:
            sl = slice(self._nptr[p], self._nptr[p + 1])
            return self._nbr[sl][on[self._nbeam[sl]]]

        ni, nj = linked(self.L.bi[b]), linked(self.L.bj[b])
        return bool(np.intersect1d(ni, nj, assume_unique=True).size)

    def remove_beam(self, b: int, u: np.ndarray | None = None) -> None:
        self._dropped += self.net.drop(np.array([b]))
        self._bonded_key = None
        self.broken.append(int(b))
        self._is_broken[b] = True
        n_active = int(self.active.sum())
        if not self._still_linked(b):
            self._remove_groups()
        self.version += 1
        ke = self.net.ke[b] * self.net.scale[b]
        if self.active.sum() != n_active or self.ls.lu is None:
            self._refactor = True
            self.cls.invalidate()
        elif len(self.ls.idx) < self.direct_below:  # small: refactorizing is cheaper
            self._refactor = True
            self.cls.invalidate()
        else:
            if not self._refactor:
                self._ls_pending.append((self.net.dofs[b], ke))
            self.cls.remove_beam(self.net.dofs[b], ke, None if u is None else u[self.net.dofs[b]])

    def _remove_groups(self) -> None:
        """Remove the independent groups that lack sufficient supports (§2.4.3)."""
        t0 = time.perf_counter()
        self._n_groups += 1  # invalidates free() and _bonded()
        on = self.net.intact & (self.net.scale > 0)
        bi, bj = self.L.bi[on], self.L.bj[on]
        g = sp.coo_matrix((np.ones(len(bi)), (bi, bj)), shape=(self.n, self.n))
        ng, lab = connected_components(g, directed=False)
        fx = self.fixed.reshape(-1, 3)
        nfix = np.bincount(lab, weights=fx.sum(axis=1), minlength=ng)
        hasx = np.bincount(lab, weights=fx[:, 0], minlength=ng) > 0
        hasy = np.bincount(lab, weights=fx[:, 1], minlength=ng) > 0
        ok = (nfix >= 3) & hasx & hasy
        drop = ~ok[lab] & self.active
        if drop.any():
            self.active[drop] = False
            self._dropped += self.net.drop(
                np.flatnonzero(self.net.intact & (drop[self.L.bi] | drop[self.L.bj])))
            dofs = np.repeat(drop, 3)
            keep = ~dofs[self.fixed_index]
            self.fixed[dofs] = False
            self.fixed_index = self.fixed_index[keep]
            self.R = self.R[keep]
        self.timers["groups"] += time.perf_counter() - t0

    # ------------------------------------------------------------------ driver
    def run(self, callback=None) -> dict:
        """Run the whole load path; returns per-step arrays (``COLUMNS`` + the test's columns).

        Each increment ``lam_a -> lam_b`` is event-driven while no contact is active
        (:meth:`_linear_increment`), otherwise the predictor–corrector of
        :meth:`_nonlinear_increment` equilibrates at ``lam_b``.
        """
        self._remove_groups()  # e.g. particles cut off by a notch
        self._K = self.net.matrix()
        pb = self.pb
        rows = []
        self._u_prev = self.u.copy()
        self._f_prev = np.zeros(self.ndof)
        self.u_commit = self.u.copy()
        self._dropped = []
        rows.append(self._record(0, pb.path[0], 0, 0.0, np.zeros(self.ndof)))
        dlam_last = np.zeros(pb.path.shape[1])
        hist = [self.u.copy()]  # states after the last increments (most recent last)
        n_smooth = 0  # consecutive increments with the same dlam and no removal
        for step in range(1, len(pb.path)):
            self._iters, self._res = 0, 0.0
            n_broken = len(self.broken)
            dlam = pb.path[step] - pb.path[step - 1]
            same = np.allclose(dlam, dlam_last, rtol=1e-9, atol=0.0) and np.any(dlam != 0)
            self._guess = self._extrapolate(hist, n_smooth if same else -1, pb.path[step - 1],
                                            pb.path[step])
            done = False
            if self.opt.event_driven and not (self.opt.contact and len(self.c_keys)):
                done = self._linear_increment(pb.path[step - 1], pb.path[step])
                trial = self._empty_trial()
            if not done:
                self.n_nonlinear += 1
                trial = self._nonlinear_increment(pb.path[step])
            self._commit(trial)
            if len(self.broken) != n_broken:
                n_smooth = 0
            else:
                n_smooth = n_smooth + 1 if same else 1
                self._rank_orders(hist[-1])
            hist = (hist + [self.u.copy()])[-(self.opt.extrapolation + 1):]
            dlam_last = dlam
            rows.append(self._record(step, pb.path[step], self._iters, self._res, self._f_prev))
            if callback is not None:
                callback(rows[-1])
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}

    def _extrapolate(self, hist: list, n_smooth: int, lam_a: np.ndarray | None = None,
                     lam_b: np.ndarray | None = None) -> list:
        """Initial guess of the predictor-corrector (displacement increment on the free dofs)
        from the states ``hist`` after the last equal load increments.

        ``n_smooth`` >= 1 increments of the same size without removal: the polynomial through
        the last ``p + 1`` states, ``p = min(n_smooth, solver.extrapolation)`` (p = 1: the
        previous increment repeated; p = 2: ``3 u_n - 3 u_{n-1} + u_{n-2} - u_n``). After an
        increment with removals (``n_smooth = 0``): the previous increment repeated, jumps
        included (session 4). Otherwise (the increment changed, e.g. at a turning point):
        zero.

        Measured (2500-particle tension, seed 0, first residual of the 1497 increments with
        contacts): previous increment repeated: median 2.1e-6 (no increment below the 1e-7
        tolerance); quadratic: median 2e-7 (319 increments without predictor solve); order 3
        gave 4326 against 4054 predictor iterations (25.9 against 24.5 s CPU). After a removal
        (118 increments) the secant ``u_n (lam_b / lam_a - 1)`` (exact without contact) had a
        first residual of 3.2e-4 against 0.25 for the increment repeated, but on seed 101
        the equilibria after the separation failed with it alone (897 unconverged against
        7). So after removals on a proportional path both are returned and
        :meth:`_nonlinear_increment` starts from the one with the smaller residual.
        The order used is chosen at the last increment without removal
        (:meth:`_rank_orders`): the quadratic alone helped the tension test but not the
        cyclic demo (l_p = 5 mm: 9542 against 7721 predictor iterations for the increment
        repeated, 49 against 38 unconverged equilibria); the order closest to the equilibrium
        reached: 8047, 41; the higher order only if it halves the error: 7566, 35 (tension,
        seed 0: 4106 against 4110). Returns a list of candidate increments.
        """
        free = self.free()
        out = []
        self._orders = []
        if n_smooth >= 0 and len(hist) >= 2:
            p_max = min(max(n_smooth, 1), self.opt.extrapolation, len(hist) - 1)
            for p in range(1, p_max + 1):
                # forward difference of order p + 1 set to zero: u_{n+1} = sum_j c_j u_{n-j}
                coef = [(-1) ** j * comb(p + 1, j + 1) for j in range(p + 1)]
                guess = sum(c * hist[-1 - j] for j, c in enumerate(coef)) - hist[-1]
                self._orders.append(np.where(free, guess, 0.0))
            out.append(self._orders[min(self._p_pref, p_max) - 1])
        if n_smooth == 0 and lam_a is not None:
            k = int(np.argmax(np.abs(lam_a)))
            q = lam_b[k] / lam_a[k] if lam_a[k] != 0 else 0.0
            if q > 0 and np.allclose(lam_b, q * lam_a, rtol=1e-9, atol=0.0):
                out.append(np.where(free, (q - 1.0) * hist[-1], 0.0))
        return out or [np.zeros(self.ndof)]

    def _rank_orders(self, u_n: np.ndarray) -> None:
        """After an increment without removal: the extrapolation order whose guess was
        closest to the equilibrium reached is used at the next increment."""
        if len(self._orders) >= 2:
            du = np.where(self.free(), self.u - u_n, 0.0)
            err = [np.linalg.norm(du - g) for g in self._orders]
            # a higher order has to halve the error of the lower one to be chosen
            p = 1
            for q in range(1, len(err)):
                if err[q] < 0.5 * err[p - 1]:
                    p = q + 1
            self._p_pref = p

    def _account(self, u: np.ndarray, lam: np.ndarray, f_int: np.ndarray | None = None) -> None:
        """Energies between the previous equilibrium state and ``u`` at load ``lam``."""
        if f_int is None:
            f_int = self._K @ u
        f_ext, work = _work_increment(self.free(), self.pb.F @ lam, f_int, self.active, u,
                                      self._u_prev, self._f_prev)
        self.E_tot += 0.5 * work
        # eq. 3.1: 1/2 (u K_prev u_prev - u_prev K u) = 1/2 u (K_prev - K) u_prev, as
        # K is symmetric: only the beams dropped since the previous state contribute
        self.E_F += 0.5 * self.net.pair_energy(self._dropped, u, self._u_prev)
        self._dropped = []
        self._u_prev, self._f_prev = u, f_ext
        self.n_states += 1
        if self.elastic is None:  # first equilibrium, intact lattice: E and nu
            self.elastic = self.pb.measure(self, u, f_ext, lam)

    def _candidates(self) -> np.ndarray:
        if len(self.broken) >= self.opt.max_removals:
            return np.zeros(self.L.nb, bool)
        return self.net.intact & self.net.breakable

    def _most_critical(self, u: np.ndarray) -> int:
        """Beam with the largest P > 1 at ``u`` (-1 if none), the saw-tooth rule (§2.4.1)."""
        t0 = time.perf_counter()
        b = -1
        if len(self.broken) < self.opt.max_removals:
            b = most_critical(self.L.centres, u.reshape(-1, 3), self.L.bi, self.L.bj,
                              self.eps_cr, self.theta_cr, self.mat.nu_criterion,
                              self.net.intact, self.net.breakable)
        self.timers["criterion"] += time.perf_counter() - t0
        return b

    def _break(self, b: int, u: np.ndarray | None = None) -> None:
        self.remove_beam(b, u)
        # released groups: their external force no longer acts
        self._f_prev = np.where(np.repeat(self.active, 3), self._f_prev, 0.0)

    def _nonlinear_increment(self, lam: np.ndarray):
        """Equilibrium with contacts at ``lam`` by the predictor–corrector, then the
        saw-tooth removals at that load (one beam, re-equilibrate, repeat)."""
        F_ext = self.pb.F @ lam
        u = self._start(self._guess, lam, F_ext)
        while True:
            u, f_int, trial, it, res = self.equilibrium(u, self.u_commit, F_ext)
            self._iters += it
            self._res = res
            self._account(u, lam, f_int)
            b = self._most_critical(u)
            if b < 0:
                break
            self._break(b, u)
        self.u = u
        return trial

    def _start(self, guesses: list, lam: np.ndarray, F_ext: np.ndarray) -> np.ndarray:
        """Initial iterate at ``lam``: the candidate increment with the smallest residual."""
        best, u_best = np.inf, None
        free = self.free()
        for g in guesses:
            u = self.u + g
            u[self.fixed_index] = self.R @ lam
            if len(guesses) == 1:
                return u
            f_int, _ = self._forces(u, self.u_commit)
            ref = max(np.linalg.norm(np.where(free, F_ext, f_int)), self._fc_norm, 1e-300)
            res = np.linalg.norm(np.where(free, F_ext - f_int, 0.0)) / ref
            if res < best:
                best, u_best = res, u
        return u_best

    def _empty_trial(self):
        z = np.zeros(0)
        return (self.contacts.__class__(*(np.zeros(0, np.int64),) * 2, z, z, np.zeros((0, 2)),
                                        np.zeros((0, 2)), z), np.zeros(0, np.int64), z, z, z, z)

    def _commit(self, trial) -> None:
        if trial is None:
            return
        cs, keys, Fn, Ft, ut, dus = trial
        order = np.argsort(keys)
        keys, Ft, ut, dus = keys[order], Ft[order], ut[order], dus[order]
        Ft0, dus0 = _lookup(self.c_keys, keys, self.c_Ft, self.c_dus)
        self.E_mu += float(np.sum(0.5 * (Ft + Ft0) * (dus - dus0)))
        self.c_keys, self.c_Ft, self.c_ut, self.c_dus = keys, Ft, ut, dus
        self.contacts = cs
        self.u_commit = self.u.copy()

    def _beam_energy(self, u: np.ndarray) -> float:
        """½ uᵀ K u, with ``K u`` of the last internal-force evaluation when it was at this
        ``u`` and this lattice (one sparse product per step saved)."""
        last = getattr(self, "_Ku", None)
        if last is not None and last[0] is u and last[1] == self.version:
            return 0.5 * float(u @ last[2])
        return self.net.energy(u)

    def _record(self, step, lam, iters, res, f_ext) -> dict:
        nb = len(self.broken)
        nc = len(self.c_keys)
        if nb and nc:  # contacts on broken beams (the beam keys are sorted, mesh.generate)
            bkeys = self.detector.beam_keys
            pos = np.minimum(np.searchsorted(bkeys, self.c_keys), len(bkeys) - 1)
            closed = int(np.count_nonzero((bkeys[pos] == self.c_keys) & self._is_broken[pos]))
        else:
            closed = 0
        row = {
            "step": step, "E_tot": self.E_tot, "E_F": self.E_F, "E_mu": self.E_mu,
            "E_E": self.E_tot - self.E_F - self.E_mu, "n_broken": nb, "n_contacts": nc,
            "closed_ratio": closed / nb if nb else 0.0,
            "n_removed_particles": int((~self.active).sum()),
            "iterations": iters, "residual": res,
            "E_beams": self._beam_energy(self.u),
        }
        row.update(self.pb.measure(self, self.u, f_ext, lam))
        return row
