"""Event-driven saw-tooth of the lattice while no contact is active (see :mod:`solver`, A).

Mixed into :class:`qfwall.lattice.solver.Solver`: between removals the lattice is linear,
``u(lam) = U lam``; :func:`qfwall.lattice.beams.first_crossing` gives the load at which the
next beam reaches ``P = 1`` on the current increment in closed form.
"""

from __future__ import annotations

import time

import numpy as np

from qfwall.lattice.beams import first_crossing


class EventDriven:
    """Methods of :class:`~qfwall.lattice.solver.Solver` for the contact-free increments."""

    def _unit(self) -> np.ndarray:
        """Displacements ``U`` (ndof, nch) of the current lattice under unit load channels:
        without contact ``u(lam) = U lam`` (+ the frozen displacements of removed particles).
        One solve per channel used by the path, recomputed after each removal."""
        if self._U_version == self.version:
            return self._U
        t0 = time.perf_counter()
        free = self.free()
        idx = np.flatnonzero(free)
        ls = self._lattice_solver(idx)
        nch = self.pb.path.shape[1]
        U = np.zeros((self.ndof, nch))
        U[self.fixed_index] = self.R
        used = np.flatnonzero(np.any(self.pb.path != 0.0, axis=0))
        rhs = self.pb.F[idx][:, used] - (self._K @ U[:, used])[idx]
        U[np.ix_(idx, used)] = ls.solve(rhs)
        self._U, self._U_version = U, self.version
        self.timers["solve"] += time.perf_counter() - t0
        return U

    def _state(self, lam: np.ndarray) -> np.ndarray:
        act = np.repeat(self.active, 3)
        return np.where(act, self._unit() @ lam, self.u)

    def _linear_increment(self, lam_a: np.ndarray, lam_b: np.ndarray) -> bool:
        """Event-driven saw-tooth from ``lam_a`` to ``lam_b`` while no contact is active.

        Between removals the lattice is linear: ``u = U lam``, so the load at which the next
        beam reaches ``P = 1`` follows in closed form (:func:`first_crossing`); the state jumps
        there, the beam is removed, the cascade at that load follows the saw-tooth rule
        (largest ``P > 1`` first), and the path goes on. The result does not depend on the
        load increment, which only sets where curves are recorded. Returns False (state and
        energies committed up to the current load) as soon as a contact is detected.
        """
        lam = np.asarray(lam_a, float)
        u = self.u
        X = self.L.centres
        while True:
            ub = self._state(lam_b)
            t0 = time.perf_counter()
            s, b = first_crossing(X, u.reshape(-1, 3), ub.reshape(-1, 3), self.L.bi, self.L.bj,
                                  self.eps_cr, self.theta_cr, self.mat.nu_criterion,
                                  self._candidates())
            self.timers["criterion"] += time.perf_counter() - t0
            if b < 0:
                self._account(ub, lam_b)
                self.u = ub
                return not (self.opt.contact and self._contacts_at(ub))
            lam = lam + s * (lam_b - lam)
            u = self._state(lam)
            self._account(u, lam)
            while b >= 0:  # cascade at the same load
                self._break(b)
                u = self._state(lam)
                self._account(u, lam)
                b = self._most_critical(u)
            self.n_events += 1
            self.u = u
            if self.opt.contact and self._contacts_at(u):
                return False

    def _contacts_at(self, u: np.ndarray) -> bool:
        t0 = time.perf_counter()
        cs = self.detector.detect(u.reshape(-1, 3), self.active, self._bonded(),
                                  (self.version, self._n_groups))
        self.timers["contact"] += time.perf_counter() - t0
        return len(cs) > 0

