"""Updated-normal-plane arc length (``loading.monitor = "arc_length"``).

Riks (1979) and Ramm (1981) in the linear form of the normal plane: a step advances the
projection of the displacement increment on the direction of the last committed
increment, ``s(u) = s_n + t . (u - u_n)`` with ``t = (u_n - u_{n-1}) / (|u_n - u_{n-1}|
sqrt(N))`` over the N displacement dofs of the whole mesh (rotations of the rebar left out:
other units), so ``s`` is in m, the root mean square of the nodal increments along the
path. No load-factor term (the cylindrical variant). Unlike one relative displacement
(u9 - u10) it sees every crack that opens, so it follows the snaps that a crack away from the
monitored points drives; it is linear in ``u``, the :class:`qfwall.fem.newton.Control` of an
indirect-control step. Without a last increment (step 1 of a run, the first step after a
restart from a checkpoint without one) the constraint is empty: such a step needs load
control (``loading.load_first``). At a reversal of the load-level history (the first step of
a segment whose last committed increment moved ``lambda`` the other way) the direction is
that increment reversed (:meth:`ArcLengthPath.reverse`): along it the step would load on
(h = 0.03 m alternated wall, session 25: after a failed load-controlled unloading from
-1.5 MN the arc-length steps loaded on to -2.17 MN).
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from qfwall.fem.newton import Control
from qfwall.fem.system import System


class ArcLengthPath:
    """The path parameter ``s`` and its :class:`Control` (re-based at every commit)."""

    name = "arc_length"

    def __init__(self, system: System):
        self.sys = system
        n0 = int(system.n_owned[0])
        self.n_u = system.comm.allreduce(n0, op=MPI.SUM)
        self.control = Control(np.arange(n0), np.zeros(n0), 0.0)
        #: the direction is the last committed increment reversed (:meth:`reverse`)
        self.reversed = False

    def rebase(self, u_sys: np.ndarray, lam: float, s: float,
               u_prev: np.ndarray | None) -> None:
        """Start the step at the committed ``u_sys``, where ``s`` holds; direction from the
        last committed increment ``u_sys - u_prev`` (owned field-0 values; None: none)."""
        c = self.control
        n0 = c.rows.size
        self.reversed = False
        if u_prev is None:
            c.weights[:] = 0.0
        else:
            du = u_sys[:n0] - u_prev[:n0]
            norm = self.sys.norm(du)
            c.weights[:] = du / (norm * np.sqrt(self.n_u)) if norm > 0.0 else 0.0
        c.anchor(self.sys.comm, u_sys, lam, s)

    def reverse(self, u_sys: np.ndarray, lam: float, s: float) -> None:
        """Advance against the last committed increment from the committed ``u_sys`` (where
        ``s`` holds) until the next :meth:`rebase`; once: a second call changes nothing."""
        if self.reversed:
            return
        self.reversed = True
        c = self.control
        c.weights *= -1.0
        c.anchor(self.sys.comm, u_sys, lam, s)
