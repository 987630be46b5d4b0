"""Implicit predictor–corrector with the sequentially linear ("saw-tooth") rule (§2.4).

Per load step ``t`` (thesis §2.4.4, fig. 2.14):

1. prescribed dofs set to ``R @ lam_t``, applied forces ``F @ lam_t``;
2. equilibrium by the predictor–corrector (§2.4.2): the secant matrix is the lattice matrix
   plus the linearised stiffness of every active contact (eq. 2.15–2.19), rebuilt at each
   iteration; the update is relaxed, ``u += h du``, with ``h`` halved whenever the relative
   residual grows by more than ``relax_tol`` (eq. 2.20: a *decrease* is progress, only the
   growth of the residual signals the open/close oscillation). Addition to eq. 2.20: after
   ``relax_recover`` successive decreases ``h`` doubles again (up to 1) - without it a
   single oscillation left h at 1/64 for the rest of the equilibrium (measured: 80
   iterations per step on average in a 2500-particle tension test); converged when
   ``|r_free| / |f_ext| < tol`` (1e-7);
3. saw-tooth (§2.4.1): if some breakable beam has ``P > 1``, remove the one with the largest
   ``P``, remove the independent groups it creates (§2.4.3: connected components of the
   beam graph without boundary conditions on >= 3 dofs including an x and a y
   displacement), and go back to 2 at the same load;
4. commit the contact history and the energies.

Energies (eq. 3.1, 3.2, 5.1): ``E_tot`` trapezoid of external forces (reactions at the
prescribed dofs, applied forces elsewhere) times displacement increments between
consecutive equilibrium states; ``E_F`` by Rinaldi & Lai (eq. 3.1) between the same states;
``E_mu`` = sum over contacts of ½(F_t^{n+1} + F_t^n) Δδu_s (eq. 3.2);
``E_E = E_tot - E_F - E_mu``.

Linear solves: :class:`qfwall.lattice.linsolve.LowRankSolver` (one ``splu`` of the
free-dof block, beam removals and contacts as low-rank Woodbury updates).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from qfwall.lattice.beams import BeamNetwork, criterion
from qfwall.lattice.contact import ContactDetector, ContactSet, contact_forces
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
    h_min: float = 1.0 / 64
    relax_recover: int = 3
    slip_kt: float = 1.0
    max_iter: int = 200
    max_removals: int = 1_000_000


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


class Solver:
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
        self.ls = LowRankSolver()
        self._refactor = True
        self.n_direct = 0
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
        self._f_ext = np.zeros(self.ndof)

    # ------------------------------------------------------------------ helpers
    def free(self) -> np.ndarray:
        return ~self.fixed & np.repeat(self.active, 3)

    def bonded_keys(self) -> np.ndarray:
        on = self.net.intact & (self.net.scale > 0)
        return np.sort(self.L.bi[on] * self.n + self.L.bj[on])

    def _solve(self, r: np.ndarray, free: np.ndarray, u: np.ndarray, cs: ContactSet | None):
        """Predictor solve ``K~ du = r`` on the free dofs (lattice + contact predictor)."""
        t0 = time.perf_counter()
        idx = np.flatnonzero(free)
        ls = self.ls
        small = len(idx) < ls.direct_below
        if ls.lu is None or self._refactor or len(idx) != len(ls.idx):
            ls.refactor(self._K, idx)
            self._refactor = False
        x = None
        if cs is not None and len(cs):
            xc = self.L.centres + u.reshape(-1, 3)[:, :2]
            if not small:
                x = ls.solve(r[idx], cs.element_matrices(self.mat.E_bar, xc))
            if x is None:  # small system or many contacts: factorize K + K_c directly
                K = self._K + cs.matrix(self.mat.E_bar, self.ndof, xc)
                x = spla.splu(K[idx][:, idx].tocsc(), permc_spec="MMD_ATA").solve(r[idx])
                self.n_direct += 1
        else:
            x = ls.solve(r[idx])
        self.timers["solve"] += time.perf_counter() - t0
        return idx, x

    def _forces(self, u: np.ndarray, u_commit: np.ndarray):
        """Internal forces (beams + contacts) and the contact trial state at ``u``."""
        f = self._K @ u
        if not self.opt.contact:
            return f, None
        t0 = time.perf_counter()
        cs = self.detector.detect(u.reshape(-1, 3), self.active, self.bonded_keys())
        keys = cs.keys(self.n)
        ut0, dus0 = _lookup(self.c_keys, keys, self.c_ut, self.c_dus)
        du = (u - u_commit).reshape(-1, 3)
        fc, Fn, Ft, ut, dus = contact_forces(
            self.L.centres, u.reshape(-1, 3), du, cs.ci, cs.cj, cs.S, cs.Lc, cs.nrm, cs.C,
            cs.lc, ut0, dus0, self.mat.E_bar, self.mat.mu, self.ndof,
        )
        # slipping contacts: no tangential stiffness in the predictor (their F_t = mu F_n)
        cs.tfac = np.where(np.abs(Ft) >= self.mat.mu * Fn * (1 - 1e-9), self.opt.slip_kt, 1.0)
        self.timers["contact"] += time.perf_counter() - t0
        # fc is the force exerted ON the particles: it enters the internal forces with "-"
        return f - fc, (cs, keys, Fn, Ft, ut, dus)

    def equilibrium(self, u: np.ndarray, u_commit: np.ndarray, F_ext: np.ndarray):
        """Predictor–corrector at fixed load (eq. 2.10–2.20); returns (u, f_int, trial, it, res)."""
        free = self.free()
        h = 1.0
        res_prev = None
        n_down = 0
        floor = self.mat.E_bar * self.mat.thickness * self.L.l_p * 1e-12
        for it in range(self.opt.max_iter + 1):
            f_int, trial = self._forces(u, u_commit)
            r = np.where(free, F_ext - f_int, 0.0)
            f_ext = np.where(free, F_ext, f_int)
            ref = max(np.linalg.norm(f_ext), floor)
            res = np.linalg.norm(r) / ref
            if self.debug:
                nc = len(trial[0]) if trial is not None else 0
                print(f"    it {it} res {res:.3e} h {h} contacts {nc} |u| {np.abs(u).max():.3e}")
            if res < self.opt.tol or it == self.opt.max_iter:
                if res >= self.opt.tol:
                    self.not_converged += 1
                return u, f_int, trial, it, res
            if res_prev is not None and res - res_prev > self.opt.relax_tol:
                h = max(0.5 * h, self.opt.h_min)
                n_down = 0
            elif res_prev is not None and res < res_prev:
                n_down += 1
                if n_down >= self.opt.relax_recover and h < 1.0:
                    h = min(2.0 * h, 1.0)
                    n_down = 0
            res_prev = res
            idx, x = self._solve(r, free, u, trial[0] if trial is not None else None)
            u = u.copy()
            u[idx] += h * x
        raise AssertionError("unreachable")

    def remove_beam(self, b: int) -> None:
        self._dropped += self.net.drop(np.array([b]))
        self.broken.append(int(b))
        n_active = int(self.active.sum())
        self._remove_groups()
        self.version += 1
        if self.active.sum() != n_active or self.ls.lu is None:
            self._refactor = True
        elif len(self.ls.idx) < self.ls.direct_below:  # small: refactorizing is cheaper
            self._refactor = True
        elif not self._refactor:
            ke = self.net.ke[b] * self.net.scale[b]
            self._refactor = not self.ls.remove_beam(self.net.dofs[b], ke)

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
        """Run the whole load path; returns per-step arrays (``COLUMNS`` + the test's columns)."""
        self._remove_groups()  # e.g. particles cut off by a notch
        self._K = self.net.matrix()
        pb = self.pb
        rows = []
        u_prev = self.u.copy()
        f_prev = np.zeros(self.ndof)
        self._dropped = []
        rows.append(self._record(0, pb.path[0], 0, 0.0, np.zeros(self.ndof)))
        for step in range(1, len(pb.path)):
            lam = pb.path[step]
            F_ext = pb.F @ lam
            u = self.u.copy()
            u[self.fixed_index] = self.R @ lam
            u_commit = self.u
            iters = 0
            while True:
                u, f_int, trial, it, res = self.equilibrium(u, u_commit, F_ext)
                iters += it
                free = self.free()
                f_ext = np.where(free, F_ext, f_int)
                du = np.where(np.repeat(self.active, 3), u - u_prev, 0.0)
                self.E_tot += 0.5 * float((f_prev + f_ext) @ du)
                # eq. 3.1: 1/2 (u K_prev u_prev - u_prev K u) = 1/2 u (K_prev - K) u_prev, as
                # K is symmetric: only the beams dropped since the previous state contribute
                self.E_F += 0.5 * self.net.pair_energy(self._dropped, u, u_prev)
                self._dropped = []
                u_prev, f_prev = u, f_ext
                if self.elastic is None:  # first equilibrium, intact lattice: E and nu
                    self.elastic = self.pb.measure(self, u, f_ext, lam)
                t0 = time.perf_counter()
                cand = self.net.intact & self.net.breakable
                P = criterion(self.L.centres, u.reshape(-1, 3), self.L.bi, self.L.bj,
                              self.eps_cr, self.theta_cr, self.mat.nu_criterion)
                P = np.where(cand, P, -np.inf)
                b = int(np.argmax(P)) if len(P) else -1
                self.timers["criterion"] += time.perf_counter() - t0
                if b < 0 or P[b] <= 1.0 or len(self.broken) >= self.opt.max_removals:
                    break
                self.remove_beam(b)
                # released groups: their external force no longer acts
                f_prev = np.where(np.repeat(self.active, 3), f_prev, 0.0)
            self.u = u
            self._commit(trial)
            self._f_ext = f_ext
            rows.append(self._record(step, lam, iters, res, f_ext))
            if callback is not None:
                callback(rows[-1])
        return {k: np.array([r[k] for r in rows]) for k in rows[0]}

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
