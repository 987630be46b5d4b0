"""Equilibrium at fixed load with contacts: the predictor-corrector of thesis §2.4.2.

Mixed into :class:`qfwall.lattice.solver.Solver` (see its module docstring, B): predictor
solves (:meth:`PredictorCorrector._solve`), internal forces with the contact trial state
(:meth:`PredictorCorrector._forces`) and the relaxed iteration
(:meth:`PredictorCorrector.equilibrium`, eq. 2.10-2.20).
"""

from __future__ import annotations

import time

import numba
import numpy as np

from qfwall.lattice.contact import ContactSet, contact_forces, contact_jacobians
from qfwall.lattice.linsolve import LowRankSolver


@numba.njit(cache=True)
def _lookup2(sorted_keys, keys, a, b):
    """:func:`_lookup` of two value arrays in one pass."""
    m = len(keys)
    oa = np.zeros(m)
    ob = np.zeros(m)
    n = len(sorted_keys)
    if n == 0:
        return oa, ob
    pos = np.searchsorted(sorted_keys, keys)
    for q in range(m):
        p = min(pos[q], n - 1)
        if sorted_keys[p] == keys[q]:
            oa[q] = a[p]
            ob[q] = b[p]
    return oa, ob


def _lookup(sorted_keys: np.ndarray, keys: np.ndarray, *values: np.ndarray):
    """Values of ``keys`` in the committed history (0 for keys not present)."""
    if len(values) == 2:  # the solver's case, ~8000 calls a test: Numba
        return _lookup2(sorted_keys, keys, values[0], values[1])
    if len(sorted_keys) == 0 or len(keys) == 0:
        return tuple(np.zeros(len(keys)) for _ in values)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    old = sorted_keys[pos] == keys
    return tuple(np.where(old, v[pos], 0.0) for v in values)


@numba.njit(cache=True)
def _flip_counts(keys, st, keys0, st0, nflip0):
    """Status-change counts of the contacts ``keys`` (status ``st``) continuing those of the
    previous iterate (``keys0``, ``st0``, ``nflip0``; unique keys); 0 for new contacts."""
    nflip = np.zeros(len(keys), np.int64)
    n0 = len(keys0)
    if n0 == 0:
        return nflip
    order = np.argsort(keys0)
    sk = keys0[order]
    pos = np.searchsorted(sk, keys)
    for q in range(len(keys)):
        p = min(pos[q], n0 - 1)
        if sk[p] == keys[q]:
            b = order[p]
            nflip[q] = nflip0[b] + ((st[q] > 0) != (st0[b] > 0))
    return nflip


@numba.njit(cache=True)
def _contact_state(X, u, u_commit, f, ci, cj, S, Lc, nrm, C, lc, n, c_keys, c_ut, c_dus, E, mu,
                   slip_kt, last_keys, last_st, last_nflip, count_flips):
    """Contact part of :meth:`PredictorCorrector._forces` in one call: history lookup of the
    contacts (keys ``ci n + cj``), forces and trial state (:func:`contact_forces`), the
    predictor's tangential factor of slipping contacts, the stick/slip status (0 stick;
    1 / 2 slip with F_t > 0 / < 0: the return mapping updated the slip), ``|f_c|`` and
    ``f - f_c``, the status-change counts (:func:`_flip_counts` against the previous
    iterate's ``last_*`` if ``count_flips``, else 0) and the contact dofs (k, 6). Same
    operations as the former NumPy sequence (norm: the same BLAS ``ddot``): bitwise
    unchanged. Returns (f - f_c, keys, ut0, dus0, du, F_n, F_t, u_t, du_s, tfac, status,
    |f_c|, flip counts, dofs)."""
    keys = ci * n + cj
    ut0, dus0 = _lookup2(c_keys, keys, c_ut, c_dus)
    du = (u - u_commit).reshape(-1, 3)
    fc, Fn, Ft, ut, dus = contact_forces(X, u.reshape(-1, 3), du, ci, cj, S, Lc, nrm, C, lc,
                                         ut0, dus0, E, mu, len(u))
    m = len(ci)
    tfac = np.empty(m)
    st = np.empty(m, np.int64)
    for q in range(m):
        # slipping contacts: no tangential stiffness in the predictor (their F_t = mu F_n)
        tfac[q] = slip_kt if abs(Ft[q]) >= mu * Fn[q] * (1 - 1e-9) else 1.0
        st[q] = (1 if Ft[q] > 0 else 2) if dus[q] != dus0[q] else 0
    fc_norm = np.sqrt(np.dot(fc, fc))
    if count_flips and m > 0:
        nflip = _flip_counts(keys, st, last_keys, last_st, last_nflip)
    else:
        nflip = np.zeros(m, np.int64)
    dofs = np.empty((m, 6), np.int64)
    for q in range(m):
        for a in range(3):
            dofs[q, a] = 3 * ci[q] + a
            dofs[q, 3 + a] = 3 * cj[q] + a
    return f - fc, keys, ut0, dus0, du, Fn, Ft, ut, dus, tfac, st, fc_norm, nflip, dofs


@numba.njit(cache=True)
def _residual(F_ext, f_int, free, fc_norm, floor):
    """Residual on the free dofs and its norm relative to
    ``max(|f_ext|, |f_c|, floor)`` (:meth:`PredictorCorrector.equilibrium`), in one call
    (norms: the BLAS ``ddot`` of ``np.linalg.norm``, bitwise unchanged)."""
    r = np.where(free, F_ext - f_int, 0.0)
    f_ext = np.where(free, F_ext, f_int)
    ref = max(np.sqrt(np.dot(f_ext, f_ext)), fc_norm, floor)
    return r, np.sqrt(np.dot(r, r)) / ref


@numba.njit(cache=True)
def _relaxed_step(u, idx, h, x):
    """``u + h x`` on the free dofs ``idx`` (a new array; ``u[idx] += h * x`` of a copy)."""
    out = u.copy()
    for a in range(len(idx)):
        out[idx[a]] += h * x[a]
    return out


class PredictorCorrector:
    """Methods of :class:`~qfwall.lattice.solver.Solver` for the equilibria with contacts."""

    def _solve(self, r: np.ndarray, free: np.ndarray, u: np.ndarray, cs: ContactSet | None,
               res: float = 0.0):
        """Predictor solve ``K~ du = r`` on the free dofs (lattice + contact predictor).

        With contacts the solve is iterative (GMRES); its relative tolerance is the
        inexact-Newton forcing term ``clip(gmres_forcing tol / res, gmres_rtol,
        gmres_rtol_max)``: a step has to reduce the residual by ``tol / res`` at most to
        converge, so a linear solve far more accurate than that is wasted (the equilibrium
        test is unchanged).
        Measured on the 2500-particle tension test (seed 0): gmres_rtol 1e-4 / 1e-3 / 3e-3 /
        1e-2: 33.7 / 31.0 / 29.7 / 29.9 s CPU, 4314 / 4388 / 4531 / 4741 predictor
        iterations, 227 / 172 / 151 / 127 refactorizations (fewer GMRES failures). A
        failed GMRES (more than ``gmres_maxit`` iterations) refactorizes the base: at
        gmres_rtol 3e-3, gmres_maxit 3 / 4 / 5 / 8 / 12 gave 31.0 / 30.3 / 29.6 / 32.0 /
        31.9 s CPU (458 / 332 / 265 / 151 / 86 refactorizations; 3 left one equilibrium
        unconverged), but 5 instead of 8 made the cyclic demo (l_p = 5 mm) slower, 56 s
        against 52 s (984 against 567 refactorizations), and the 4-realization campaign
        37.0 s against 34.4 s per realization (CPU times on a shared machine, +-3 s): 8 kept.
        Session 5: gmres_rtol_max 0.1 / 0.25 / 0.5 (the first residuals are now ~2e-7, where
        the cap decides): seed 0 4054 / 4140 / 4214 predictor iterations, 16283 / 15689 /
        15622 triangular solves; seed 101 4105 / 4046 predictor iterations, 17620 / 17018
        triangular solves, 11 / 8 unconverged: 0.25. gmres_rtol 1e-3 / 3e-4 (seed 0):
        3870 / 3798 iterations, 16140 / 16166 triangular solves, 100 / 126 factorizations:
        3e-3 kept.
        Session 6 (seed 0; lu_solve + lu_factor timers, the CPU time being noisier):
        a tighter floor near convergence, 1e-4 below a residual of 1e-3 (where the step
        could end the equilibrium if the linear solve allowed it): 4001 against 4106
        predictor iterations, 11 384 against 12 099 GMRES iterations, 125 against 110
        factorizations, timers 11.19 against 11.28 s; seed 101 13.41 against 13.25 s;
        with that floor relaxed back to gmres_rtol when GMRES reaches gmres_maxit (no
        refactorization): 12 279 GMRES iterations. A tighter tolerance for the first solve
        after a removal (3e-4 / 3e-5 / 3e-6): 4043 / 3946 / 3858 predictor iterations but
        12 744 / 12 537 / 12 507 GMRES iterations and 123 / 135 / 149 factorizations: the
        second iteration of a re-solve comes from the contacts, not from the linear
        tolerance. All rejected.
        """
        t0 = time.perf_counter()
        idx = self.free_index() if free is self.free() else np.flatnonzero(free)
        if cs is not None and len(cs):
            # current centres: for the secant springs only (not the consistent linearisation)
            xc = self.L.centres + u.reshape(-1, 3)[:, :2] \
                if getattr(cs, "jacobian", None) is None else None
            dofs, ke = cs.element_matrices(self.mat.E_bar, xc)
            rtol = self.opt.gmres_rtol
            if res > 0.0:
                rtol = min(max(self.opt.gmres_forcing * self.opt.tol / res, rtol),
                           self.opt.gmres_rtol_max)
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
        self._Ku = (u, self.version, f)
        self._fc_norm = 0.0
        if not self.opt.contact:
            return f, None
        t0 = time.perf_counter()
        cs = self.detector.detect(u.reshape(-1, 3), self.active, self._bonded(),
                                  (self.version, self._n_groups))
        # stick/slip cycles: status changed at least twice over the iterates of this
        # equilibrium (self._last_status: the previous iterate's, reset per equilibrium)
        last = getattr(self, "_last_status", None)
        count = last is not None and self.opt.flip_average
        if not count:
            last = (self.c_keys, self.c_keys, self.c_keys)  # unused placeholders (int64)
        (f, keys, ut0, dus0, du, Fn, Ft, ut, dus, cs.tfac, st, self._fc_norm, nflip,
         cs.dofs) = _contact_state(
            self.L.centres, u, u_commit, f, cs.ci, cs.cj, cs.S, cs.Lc, cs.nrm, cs.C, cs.lc,
            self.n, self.c_keys, self.c_ut, self.c_dus, self.mat.E_bar, self.mat.mu,
            self.opt.slip_kt, last[0], last[1], last[2], count)
        self._last_status = (keys, st, nflip)
        flip = nflip >= 2
        if self.opt.predictor == "consistent" and len(cs):
            # evaluated only if a predictor solve follows (not at the converged iterate)
            frozen = st if self.opt.frozen_status else None
            cs.jacobian = lambda: self._jacobian(u, du, cs, ut0, dus0, frozen, flip, Ft)
        self.timers["contact"] += time.perf_counter() - t0
        # fc is the force exerted ON the particles: it enters the internal forces with "-"
        return f, (cs, keys, Fn, Ft, ut, dus)

    def _jacobian(self, u, du, cs, ut0, dus0, frozen, flip, Ft) -> np.ndarray:
        """Consistent contact linearisation (:func:`contact_jacobians`); contacts cycling
        between stick and slip (two status changes, :func:`_contact_state`) get the mean of
        the stick and the slip tangents (``solver.flip_average``).

        Measured on the cyclic demo (l_p = 10 mm, seed 0): the unconverged equilibria were
        one contact alternating stick -> slip -> stick at every iteration with the contact
        set fixed (residual cycling at ~2e-3 while the relaxation halved h to 1/32): each
        one-sided tangent throws the iterate across the slip limit. The mean tangent (a
        generalized Jacobian of the piecewise-smooth return mapping, eq. 2.5-2.7) does not
        depend on the side. Given after the first change already, it cost 12-34 % more
        GMRES iterations on the tension test (seeds 100, 101): a single stick -> slip
        transition is no cycle.

        Steps: ``h = 1e-8 l_p``, reduced per contact to ``1e-2 S_r / L_c`` (a hundredth of
        the mean overlap depth) when that is smaller. Measured on the cyclic demo
        (l_p = 10 mm): sliver contacts with S_r ~ 1e-13 m^2, L_c ~ 1e-2 m are ~1e-11 m deep,
        below h = 1e-10 m, so the "-h" evaluations lost the overlap and the tangent was off
        by ~2; the equilibria then stalled at residuals ~2e-3 with a fixed contact set and
        status. 8 tension realizations (l_p = 4 mm, seeds 1000-1007): unconverged equilibria
        335 / 1170 / 968 / 41 with neither / the mean tangent only / the depth step only /
        both (one realization: 294 / 1120 / 908 / 6). Forward instead of central
        differences (5 instead of 8 evaluations per contact) gave 690: rejected. Reusing
        a contact's tangent while its particles moved by less than 1e-3 (1e-2) of its
        overlap depth (20 % (57 %) of the evaluations on the tension test, seed 0) saved no
        measurable time (4752 (5256) against 4749 predictor iterations): rejected. Session 5:
        the previous increment's last tangent reused at the first iteration of an increment
        when the contact set is unchanged: seed 0 / 101 4287 / 4123 against 4106 / 3922
        predictor iterations, 14072 / 15311 against 13794 / 14726 triangular solves, CPU
        within the noise (22.4 / 22.9 against 21.4 / 24.5 s): rejected. Session 6: the
        mean tangent only while the contact's status still changes (one-sided again after
        1 / 2 / 6 iterations without change): seed 0 3937 / 3957 / - against 4106
        predictor iterations, 0 against 1 unconverged; seed 101 896 unconverged equilibria
        for all three against 9 (85 s CPU): a contact settled at the stick/slip limit
        cycles again as soon as a one-sided tangent returns. Rejected."""
        X, verts, nv = self.L.centres, self.L.verts, self.L.nverts
        E, mu = self.mat.E_bar, self.mat.mu
        h = 1e-8 * self.L.l_p
        uu = u.reshape(-1, 3)
        hs = np.minimum(1.0, 1e-2 * cs.S / np.maximum(cs.Lc, 1e-300) / h) \
            if self.opt.depth_step else None
        J = contact_jacobians(X, uu, du, verts, nv, cs.ci, cs.cj, cs.lc, ut0, dus0, E, mu, h,
                              h / self.L.l_p, self.detector.area_tol, frozen, hs)
        q = np.flatnonzero(flip)
        if len(q):
            self.n_flips += len(q)
            args = (X, uu, du, verts, nv, cs.ci[q], cs.cj[q], cs.lc[q], ut0[q], dus0[q], E, mu,
                    h, h / self.L.l_p, self.detector.area_tol)
            hq = None if hs is None else hs[q]
            J_stick = contact_jacobians(*args, np.zeros(len(q), np.int64), hq)
            J_slip = contact_jacobians(*args, np.where(Ft[q] > 0, 1, 2).astype(np.int64), hq)
            J[q] = 0.5 * (J_stick + J_slip)
        return J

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

        Session 4, 8 tension realizations (l_p = 4 mm, seeds 1000-1007, 41 unconverged
        equilibria with the defaults): taking back every step that grows the residual while
        new contacts appear 47, relax_back 1.5 68, relax_back 2 with relax_recover 5 53,
        stall_iter 15 339 (one realization lost its way: 291), max_iter 60 52 - all
        rejected. The equilibria left unconverged are mostly after the specimen separated:
        the full step proposed after the relaxation recovers creates ~10 new contacts at
        once (the linearisation does not see them) and the residual jumps x50.
        Session 6, 2500-particle tension: relax_recover 2 / 1 gave seed 0 4009 / 4004
        against 4106 predictor iterations (0 against 1 unconverged), but seed 101 898 / 897
        unconverged equilibria against 9 (every increment after the separation; the same
        collapse as with the one-sided tangents of :meth:`_jacobian`): rejected.
        """
        free = self.free()
        self._last_status = None
        h = 1.0
        floor = self.mat.E_bar * self.mat.thickness * self.L.l_p * 1e-12
        acc = None  # last accepted iterate: (u, res, idx, x)
        best, it_best = np.inf, 0
        n_down = 0
        for it in range(self.opt.max_iter + 1):
            f_int, trial = self._forces(u, u_commit)
            # reference: the external forces (spec), or the contact forces when larger - once
            # the specimen has separated the reactions vanish while wedged particles keep
            # self-equilibrated contact forces, and 1e-7 of a vanishing reaction is below
            # the float64 resolution of those forces (measured: equilibria stuck at 1e-6)
            r, res = _residual(F_ext, f_int, free, self._fc_norm, floor)
            if self.debug:
                nc = len(trial[0]) if trial is not None else 0
                print(f"    it {it} res {res:.3e} h {h} contacts {nc} |u| {np.abs(u).max():.3e}")
            if res < best:
                best, it_best = res, it
            # stagnation: no new best residual for stall_iter iterations - stop there (the
            # equilibrium is counted as not converged, as at max_iter). Session 2 measured
            # (seed 100, 2500-particle tension) every increment after separation stalled at
            # 7e-7 .. 1e-6: that floor was roundoff in the contact areas, removed in session
            # 3 (geometry._geometry); the stalls left come from contacts opening/closing.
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
                    u = _relaxed_step(acc[0], acc[2], h, acc[3])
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
            u = _relaxed_step(u, idx, h, x)
        raise AssertionError("unreachable")

