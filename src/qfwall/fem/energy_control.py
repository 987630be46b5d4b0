"""Dissipation-based path following (``loading.monitor = "dissipation"``).

The path parameter is the energy released, after Gutiérrez (2004, Commun. Numer. Meth.
Engng 20) and Verhoosel, Remmers & Gutiérrez (2009, IJNME 77): for a material whose
unloading is secant (``f_int = K(D) u``), the dissipation rate is ``-1/2 u . dK u``, and
with ``K u = f_ext = f_fixed + lambda f_ref`` that equals
``1/2 f_ext . du - 1/2 dlambda f_ref . u``. Integrated over a step from the committed state
``(u_n, lambda_n, tau_n)`` with ``f_ext`` and ``u`` frozen at the start (their eq. 29, with the
held prestress ``f_fixed`` added)::

    tau(u, lambda) = tau_n + 1/2 f_ext(lambda_n) . (u - u_n) - 1/2 (lambda - lambda_n) f_ref . u_n

which is linear in ``(u, lambda)``: a :class:`qfwall.fem.newton.Control` with weights
``1/2 f_ext(lambda_n)`` on every owned row, ``lam_weight = -1/2 f_ref . u_n`` and an offset
so that the value at the committed state is ``tau_n``. A step prescribes ``d tau > 0``,
however the load and the displacements move: it follows snap-backs that no single
displacement sees (a crack opening away from the monitored points). In an elastic state the
constraint is singular (``d tau = 0`` for every proportional increment): use it after load
control has failed (``loading.load_first``), as Verhoosel et al. switch from force control.

With crack closure, friction and steel plasticity the law is not secant, so ``tau`` is a
path parameter that grows with the dissipation (not equal to ``w_D + w_mu + steel``); only
its growth along the path matters. Force loading only: a prescribed non-zero displacement
would need its reaction's work (refused).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from qfwall.fem.newton import Control
from qfwall.fem.system import System


class DissipationPath:
    """The path parameter ``tau`` and its :class:`Control` (re-based at every commit)."""

    name = "dissipation"

    def __init__(self, system: System):
        for bc in system.dirichlet:
            if np.any(bc.ref != 0.0):
                raise ValueError("loading.monitor = 'dissipation': the path parameter needs "
                                 "force loading, but a Dirichlet condition has a non-zero "
                                 "value per load factor (a prescribed displacement); use a "
                                 "point or relative monitor there")
        self.sys = system
        n = int(system.own_off[-1])
        self.control = Control(np.arange(n), np.zeros(n), 0.0)

    def rebase(self, u_sys: np.ndarray, lam: float, tau: float,
               u_prev: np.ndarray | None = None) -> None:
        """Make the committed state ``(u_sys, lam)`` the step's start, where ``tau`` holds."""
        s, c = self.sys, self.control
        n = u_sys.size
        f_dir = s.load_direction(lam).array_r[:n]  # d f_ext / d lambda (one-sided loads too)
        c.weights[:] = 0.5 * (s.f_fixed.array_r[:n] + lam * f_dir)  # 1/2 f_ext(lambda_n)
        c.lam_weight = -0.5 * s.comm.allreduce(float(np.dot(f_dir, u_sys)), op=MPI.SUM)
        c.anchor(s.comm, u_sys, lam, tau)
