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

Linear solves (:mod:`qfwall.lattice.linsolve`): ``LowRankSolver`` (one LU of the lattice
matrix, beam removals as rank-3 Woodbury updates) without contact; ``ContactSolver``
(GMRES preconditioned by a frozen LU of lattice + contacts, contacts applied element by
element, inexact-Newton tolerance, see :meth:`Solver._solve`) with contacts.

Where the time goes (2500-particle tension to eps = 3e-3, seed 0, session 3, cProfile):
1498 increments with contacts, 2378 equilibria, 4530 predictor iterations, 14044 GMRES
iterations = SuperLU triangular solves (0.74 ms each: 11.0 s), 151 refactorizations
(18 ms: 2.7 s), Woodbury/GMRES bookkeeping ~3 s, beam-removal updates 1.6 s, contact
linearisation (central differences) 1.9 s, detection 2.2 s; 28 s CPU without the profiler
(49 s with the code at the start of session 3, same machine and load).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from qfwall.lattice.beams import BeamNetwork, criterion
from qfwall.lattice.contact import ContactSet, contact_forces, contact_jacobians
from qfwall.lattice.detect import ContactDetector
from qfwall.lattice.events import EventDriven
from qfwall.lattice.krylov import ContactSolver
from qfwall.lattice.linsolve import LowRankSolver
from qfwall.lattice.mesh import Lattice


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
    gmres_forcing: float = 0.5
    gmres_maxit: int = 8


COLUMNS = (
    "step", "E_tot", "E_F", "E_mu", "E_E", "n_broken", "n_contacts", "closed_ratio",
    "n_removed_particles", "iterations", "residual", "E_beams",
)


def _lookup(sorted_keys: np.ndarray, keys: np.ndarray, *values: np.ndarray):
    """Values of ``keys`` in the committed history (0 for keys not present)."""
    if len(sorted_keys) == 0 or len(keys) == 0:
        return tuple(np.zeros(len(keys)) for _ in values)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    old = sorted_keys[pos] == keys
    return tuple(np.where(old, v[pos], 0.0) for v in values)


def _status(Ft: np.ndarray, dus: np.ndarray, dus0: np.ndarray) -> np.ndarray:
    """Stick (0) / slip (1: F_t > 0, 2: F_t < 0) of each contact from its return mapping
    (a slipping contact has updated its slip)."""
    return np.where(dus != dus0, np.where(Ft > 0, 1, 2), 0).astype(np.int64)


class Solver(EventDriven):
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
        self.version = 0
        self.ls = LowRankSolver()  # lattice matrix (no contact)
        self.cls = ContactSolver(maxit=self.opt.gmres_maxit)  # lattice + contacts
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

    # ------------------------------------------------------------------ helpers
    def free(self) -> np.ndarray:
        return ~self.fixed & np.repeat(self.active, 3)

    def _bonded(self) -> np.ndarray:
        """Beams that exclude contact between their particles (intact, stiffness > 0)."""
        return self.net.intact & (self.net.scale > 0)

    def _solve(self, r: np.ndarray, free: np.ndarray, u: np.ndarray, cs: ContactSet | None,
               res: float = 0.0):
        """Predictor solve ``K~ du = r`` on the free dofs (lattice + contact predictor).

        With contacts the solve is iterative (GMRES); its relative tolerance is the
        inexact-Newton forcing term ``clip(gmres_forcing tol / res, gmres_rtol, 0.1)``: a
        step has to reduce the residual by ``tol / res`` at most to converge, so a linear
        solve far more accurate than that is wasted (the equilibrium test is unchanged).
        Measured on the 2500-particle tension test (seed 0): gmres_rtol 1e-4 / 1e-3 / 3e-3 /
        1e-2: 33.7 / 31.0 / 29.7 / 29.9 s CPU, 4314 / 4388 / 4531 / 4741 predictor
        iterations, 227 / 172 / 151 / 127 refactorizations (fewer GMRES failures). A
        failed GMRES (more than ``gmres_maxit`` iterations) refactorizes the base: at
        gmres_rtol 3e-3, gmres_maxit 3 / 4 / 5 / 8 / 12 gave 31.0 / 30.3 / 29.6 / 32.0 /
        31.9 s CPU (458 / 332 / 265 / 151 / 86 refactorizations; 3 left one equilibrium
        unconverged), but 5 instead of 8 made the cyclic demo (l_p = 5 mm) slower, 56 s
        against 52 s (984 against 567 refactorizations), and the 4-realization campaign
        37.0 s against 34.4 s per realization (CPU times on a shared machine, +-3 s): 8 kept.
        """
        t0 = time.perf_counter()
        idx = np.flatnonzero(free)
        if cs is not None and len(cs):
            xc = self.L.centres + u.reshape(-1, 3)[:, :2]
            dofs, ke = cs.element_matrices(self.mat.E_bar, xc)
            rtol = self.opt.gmres_rtol
            if res > 0.0:
                rtol = min(max(self.opt.gmres_forcing * self.opt.tol / res, rtol), 0.1)
            x = self.cls.solve(self._K, dofs, ke, idx, r[idx], rtol)
        else:
            x = self._lattice_solver(idx).solve(r[idx])
        self.timers["solve"] += time.perf_counter() - t0
        return idx, x

    def _lattice_solver(self, idx: np.ndarray) -> LowRankSolver:
        """The lattice-only solver, up to date: refactorized if needed, else the beams
        removed since its last use recorded in one batch (while contacts are active it is
        not used and the removals wait, saving one 3-column solve per removal)."""
        ls = self.ls
        if ls.lu is None or self._refactor or len(idx) != len(ls.idx) \
                or (self._ls_pending and not ls.remove_beams(self._ls_pending)):
            ls.refactor(self._K, idx)
            self._refactor = False
        self._ls_pending = []
        return ls

    def _forces(self, u: np.ndarray, u_commit: np.ndarray):
        """Internal forces (beams + contacts) and the contact trial state at ``u``."""
        f = self._K @ u
        self._fc_norm = 0.0
        if not self.opt.contact:
            return f, None
        t0 = time.perf_counter()
        cs = self.detector.detect(u.reshape(-1, 3), self.active, self._bonded())
        keys = cs.keys(self.n)
        ut0, dus0 = _lookup(self.c_keys, keys, self.c_ut, self.c_dus)
        du = (u - u_commit).reshape(-1, 3)
        fc, Fn, Ft, ut, dus = contact_forces(
            self.L.centres, u.reshape(-1, 3), du, cs.ci, cs.cj, cs.S, cs.Lc, cs.nrm, cs.C,
            cs.lc, ut0, dus0, self.mat.E_bar, self.mat.mu, self.ndof,
        )
        # slipping contacts: no tangential stiffness in the predictor (their F_t = mu F_n)
        cs.tfac = np.where(np.abs(Ft) >= self.mat.mu * Fn * (1 - 1e-9), self.opt.slip_kt, 1.0)
        if self.opt.predictor == "consistent" and len(cs):
            # evaluated only if a predictor solve follows (not at the converged iterate)
            h = 1e-8 * self.L.l_p
            status = _status(Ft, dus, dus0) if self.opt.frozen_status else None
            cs.jacobian = lambda: contact_jacobians(
                self.L.centres, u.reshape(-1, 3), du, self.L.verts, self.L.nverts, cs.ci,
                cs.cj, cs.lc, ut0, dus0, self.mat.E_bar, self.mat.mu, h, h / self.L.l_p,
                self.detector.area_tol, status)
        self._fc_norm = float(np.linalg.norm(fc))
        self.timers["contact"] += time.perf_counter() - t0
        # fc is the force exerted ON the particles: it enters the internal forces with "-"
        return f - fc, (cs, keys, Fn, Ft, ut, dus)

    def equilibrium(self, u: np.ndarray, u_commit: np.ndarray, F_ext: np.ndarray):
        """Predictor–corrector at fixed load (eq. 2.10–2.20); returns (u, f_int, trial, it, res).

        Relaxation (eq. 2.20): ``h`` is halved for the next step when the relative residual
        grows by more than ``relax_tol``, or (below that level, where eq. 2.20 never acts) by
        the relative margin ``relax_rel``; a step that multiplies the residual by more than
        ``relax_back`` is taken back (restart from the last accepted iterate along the same
        predicted direction with ``h / 2``, no new linear solve). ``h`` doubles again after
        ``relax_recover`` successive decreases. Measured on the cyclic demo at l_p = 10 mm
        (seed 0): no contact changed status (open/closed, stick/slip) in the unconverged
        equilibria; the residual cycled with a fixed status - below 1e-4 a 2-cycle
        8e-6 <-> 1.1e-5 at h = 1 went on unchecked for 200 iterations, and a full step on
        sliver contacts between nearly parallel crack faces (S_r x7.5 in one step) threw
        the residual from 4e-4 to 5e-2. Unconverged equilibria 24 -> 10 (12 with every
        growing step taken back, which also changed E_mu: rejected). An equilibrium without
        a new smallest residual for ``stall_iter`` iterations stops (not converged).
        """
        free = self.free()
        h = 1.0
        floor = self.mat.E_bar * self.mat.thickness * self.L.l_p * 1e-12
        acc = None  # last accepted iterate: (u, res, idx, x)
        best, it_best = np.inf, 0
        n_down = 0
        for it in range(self.opt.max_iter + 1):
            f_int, trial = self._forces(u, u_commit)
            r = np.where(free, F_ext - f_int, 0.0)
            f_ext = np.where(free, F_ext, f_int)
            # reference: the external forces (spec), or the contact forces when larger - once
            # the specimen has separated the reactions vanish while wedged particles keep
            # self-equilibrated contact forces, and 1e-7 of a vanishing reaction is below
            # the float64 resolution of those forces (measured: equilibria stuck at 1e-6)
            ref = max(np.linalg.norm(f_ext), self._fc_norm, floor)
            res = np.linalg.norm(r) / ref
            if self.debug:
                nc = len(trial[0]) if trial is not None else 0
                print(f"    it {it} res {res:.3e} h {h} contacts {nc} |u| {np.abs(u).max():.3e}")
            if res < best:
                best, it_best = res, it
            # stagnation: no new best residual for stall_iter iterations - stop there (the
            # equilibrium is counted as not converged, as at max_iter). Session 2 measured
            # (seed 100, 2500-particle tension) every increment after separation stalled at
            # 7e-7 .. 1e-6: that floor was roundoff in the contact areas, removed in session
            # 3 (contact._geometry); the stalls left come from contacts opening/closing.
            stalled = it - it_best >= self.opt.stall_iter
            if res < self.opt.tol or it == self.opt.max_iter or stalled:
                if res >= self.opt.tol:
                    self.not_converged += 1
                return u, f_int, trial, it, res
            if acc is not None:
                res_acc = acc[1]
                if res > self.opt.relax_back * res_acc and h > self.opt.h_min:
                    # blow-up: take the step back, retry with h / 2 along the same direction
                    h = max(0.5 * h, self.opt.h_min)
                    n_down = 0
                    u = acc[0].copy()
                    u[acc[2]] += h * acc[3]
                    self.n_backtracks += 1
                    continue
                if (res - res_acc > self.opt.relax_tol
                        or res > res_acc * (1.0 + self.opt.relax_rel)):
                    h = max(0.5 * h, self.opt.h_min)
                    n_down = 0
                elif res < res_acc:
                    n_down += 1
                    if n_down >= self.opt.relax_recover and h < 1.0:
                        h = min(2.0 * h, 1.0)
                        n_down = 0
            idx, x = self._solve(r, free, u, trial[0] if trial is not None else None, res)
            acc = (u, res, idx, x)
            u = u.copy()
            u[idx] += h * x
        raise AssertionError("unreachable")

    def _still_linked(self, b: int) -> bool:
        """True if the ends of the removed beam ``b`` keep a common bonded neighbour: the
        beam was then no bridge of the beam graph and no new group can appear (§2.4.3)."""
        on = self._bonded()

        def linked(p: int) -> np.ndarray:
            sl = slice(self._nptr[p], self._nptr[p + 1])
            return self._nbr[sl][on[self._nbeam[sl]]]

        ni, nj = linked(self.L.bi[b]), linked(self.L.bj[b])
        return bool(np.intersect1d(ni, nj, assume_unique=True).size)

    def remove_beam(self, b: int) -> None:
        self._dropped += self.net.drop(np.array([b]))
        self.broken.append(int(b))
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
            self.cls.remove_beam(self.net.dofs[b], ke)

    def _remove_groups(self) -> None:
        """Remove the independent groups that lack sufficient supports (§2.4.3)."""
        t0 = time.perf_counter()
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
        du_last, dlam_last = np.zeros(self.ndof), np.zeros(pb.path.shape[1])
        for step in range(1, len(pb.path)):
            self._iters, self._res = 0, 0.0
            u_before = self.u
            dlam = pb.path[step] - pb.path[step - 1]
            # initial guess of the predictor-corrector: the previous increment repeated when
            # the load increment is the same (residual 1e-3 instead of 1 at the first
            # iteration, measured), else prescribed dofs only
            same = np.allclose(dlam, dlam_last, rtol=1e-9, atol=0.0) and np.any(dlam != 0)
            self._guess = np.where(self.free(), du_last, 0.0) if same else np.zeros(self.ndof)
            done = False
            if self.opt.event_driven and not (self.opt.contact and len(self.c_keys)):
                done = self._linear_increment(pb.path[step - 1], pb.path[step])
                trial = self._empty_trial()
            if not done:
                self.n_nonlinear += 1
                trial = self._nonlinear_increment(pb.path[step])
            self._commit(trial)
            du_last, dlam_last = self.u - u_before, dlam
            rows.append(self._record(step, pb.path[step], self._iters, self._res, self._f_prev))
            if callback is not None:
                callback(rows[-1])
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}

    def _account(self, u: np.ndarray, lam: np.ndarray, f_int: np.ndarray | None = None) -> None:
        """Energies between the previous equilibrium state and ``u`` at load ``lam``."""
        if f_int is None:
            f_int = self._K @ u
        f_ext = np.where(self.free(), self.pb.F @ lam, f_int)
        du = np.where(np.repeat(self.active, 3), u - self._u_prev, 0.0)
        self.E_tot += 0.5 * float((self._f_prev + f_ext) @ du)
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
        cand = self._candidates()
        P = criterion(self.L.centres, u.reshape(-1, 3), self.L.bi, self.L.bj,
                      self.eps_cr, self.theta_cr, self.mat.nu_criterion)
        P = np.where(cand, P, -np.inf)
        b = int(np.argmax(P)) if len(P) else -1
        self.timers["criterion"] += time.perf_counter() - t0
        return b if b >= 0 and P[b] > 1.0 else -1

    def _break(self, b: int) -> None:
        self.remove_beam(b)
        # released groups: their external force no longer acts
        self._f_prev = np.where(np.repeat(self.active, 3), self._f_prev, 0.0)

    def _nonlinear_increment(self, lam: np.ndarray):
        """Equilibrium with contacts at ``lam`` by the predictor–corrector, then the
        saw-tooth removals at that load (one beam, re-equilibrate, repeat)."""
        F_ext = self.pb.F @ lam
        u = self.u + self._guess
        u[self.fixed_index] = self.R @ lam
        while True:
            u, f_int, trial, it, res = self.equilibrium(u, self.u_commit, F_ext)
            self._iters += it
            self._res = res
            self._account(u, lam, f_int)
            b = self._most_critical(u)
            if b < 0:
                break
            self._break(b)
        self.u = u
        return trial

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

    def _record(self, step, lam, iters, res, f_ext) -> dict:
        nb = len(self.broken)
        nc = len(self.c_keys)
        if nb and nc:
            bk = self.L.bi[self.broken] * self.n + self.L.bj[self.broken]
            closed = int(np.isin(self.c_keys, bk).sum())
        else:
            closed = 0
        row = {
            "step": step, "E_tot": self.E_tot, "E_F": self.E_F, "E_mu": self.E_mu,
            "E_E": self.E_tot - self.E_F - self.E_mu, "n_broken": nb, "n_contacts": nc,
            "closed_ratio": closed / nb if nb else 0.0,
            "n_removed_particles": int((~self.active).sum()),
            "iterations": iters, "residual": res,
            "E_beams": self.net.energy(self.u),
        }
        row.update(self.pb.measure(self, self.u, f_ext, lam))
        return row
