"""Frictional contact between unbonded particles (thesis §2.3.2.2, eq. 2.2–2.7, 2.16–2.19).

Geometry of the overlap (area ``S_r``, width ``L_c``, normal ``n``, application point ``C``):
:mod:`qfwall.lattice.geometry`.

Forces (on particle i; opposite on j): normal ``-F_n n`` with ``F_n = E S_r / l_c``,
``1/l_c = (1/D_i + 1/D_j)/2`` (eq. 2.2–2.3); tangential ``-F_t t`` with
``F_t = E I_c / l_c^3 (u_t - du_s)``, ``I_c = L_c^3/12``, ``|F_t| <= mu F_n``, where
``u_t`` is the relative tangential displacement of the contact point accumulated since
the contact began and ``du_s`` the slip (eq. 2.4–2.7); moments from the lever arms
``C - x_i``, ``C - x_j``. No sums of Python objects: all loops are Numba.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from qfwall.lattice.geometry import (  # noqa: F401 - narrow_phase, broad_phase re-exported
    _BUF,
    _geometry_cs,
    broad_phase,
    narrow_phase,
)


@numba.njit(cache=True)
def _lever_vector(v6, dx, dy, rix, riy, rjx, rjy):
    """``v6 = (d, r_i x d, -d, -r_j x d)``: a vector d acting at the contact point, on the
    dofs (u_i, v_i, theta_i, u_j, v_j, theta_j) with lever arms r = C - x."""
    v6[0] = dx
    v6[1] = dy
    v6[2] = rix * dy - riy * dx
    v6[3] = -dx
    v6[4] = -dy
    v6[5] = -(rjx * dy - rjy * dx)


@numba.njit(cache=True)
def _pair_force(X, u, du, i, j, S, Lc, nx_, ny_, cx, cy, lc, ut0, dus0, E, mu, f6, mode=-1):
    """Force of one contact on the dofs (i, j) into ``f6``; returns (F_n, F_t, u_t, du_s).

    ``mode``: -1 the return mapping of eq. 2.5-2.7 decides stick or slip; 0 stick, 1 slip
    with F_t = +mu F_n, 2 slip with F_t = -mu F_n (the status frozen, for the tangent)."""
    tx = -ny_
    ty = nx_
    rix = cx - (X[i, 0] + u[i, 0])
    riy = cy - (X[i, 1] + u[i, 1])
    rjx = cx - (X[j, 0] + u[j, 0])
    rjy = cy - (X[j, 1] + u[j, 1])
    # increment of the contact point of each particle: du + dtheta z x r
    dix = du[i, 0] - du[i, 2] * riy
    diy = du[i, 1] + du[i, 2] * rix
    djx = du[j, 0] - du[j, 2] * rjy
    djy = du[j, 1] + du[j, 2] * rjx
    ut = ut0 + (dix - djx) * tx + (diy - djy) * ty
    Fn = E * S / lc
    kt = E * Lc**3 / 12.0 / lc**3
    trial = kt * (ut - dus0)
    lim = mu * Fn
    if (mode < 0 and abs(trial) > lim) or mode > 0:
        if mode < 0:
            Ft = lim if trial > 0 else -lim
        else:
            Ft = lim if mode == 1 else -lim
        dus = ut - Ft / kt
    else:
        Ft = trial
        dus = dus0
    fx = -Fn * nx_ - Ft * tx
    fy = -Fn * ny_ - Ft * ty
    _lever_vector(f6, fx, fy, rix, riy, rjx, rjy)
    return Fn, Ft, ut, dus


@numba.njit(cache=True)
def contact_forces(X, u, du, ci, cj, S, Lc, nrm, C, lc, ut0, dus0, E, mu, ndof):
    """Contact force vector (global dofs) and trial history of each contact.

    ``du`` (n, 3) is the displacement increment since the last committed step; ``ut0``,
    ``dus0`` the committed accumulated tangential displacement and slip of each contact
    (0 for a new contact). Returns (f (ndof,), F_n, F_t, ut, dus).
    """
    m = len(ci)
    f = np.zeros(ndof)
    Fn = np.empty(m)
    Ft = np.empty(m)
    ut = np.empty(m)
    dus = np.empty(m)
    f6 = np.empty(6)
    for q in range(m):
        i = ci[q]
        j = cj[q]
        Fn[q], Ft[q], ut[q], dus[q] = _pair_force(
            X, u, du, i, j, S[q], Lc[q], nrm[q, 0], nrm[q, 1], C[q, 0], C[q, 1], lc[q],
            ut0[q], dus0[q], E, mu, f6)
        for a in range(3):
            f[3 * i + a] += f6[a]
            f[3 * j + a] += f6[3 + a]
    return f, Fn, Ft, ut, dus


@numba.njit(cache=True)
def contact_jacobians(X, u, du, verts, nverts, ci, cj, lc, ut0, dus0, E, mu, h, h_theta,
                      area_tol=0.0, status=None, h_scale=None):
    """Consistent linearisation ``-d f_c / d u`` of each contact on its 6 dofs (k, 6, 6).

    Central differences of the whole contact law of eq. 2.2-2.7 (intersection polygon,
    normal, application point, stick/slip return) around ``u``, steps ``h`` (m) on the
    translations and ``h_theta`` on the rotations; areas are counted beyond ``area_tol``
    (the effective area of :class:`qfwall.lattice.detect.ContactDetector`). The polygon
    intersection has no convenient closed-form derivative; 12 evaluations of a 6-gon clip
    per contact cost microseconds; the columns of j's translations are those of i's with
    the sign changed (translation invariance). Not symmetric in general (slip, rotating
    normal).

    ``status`` (k,) int: the stick (0) / slip (1: F_t = +mu F_n, 2: -mu F_n) status of each
    contact at ``u``, kept at the perturbed states (``None``: the return mapping decides).
    Without it a contact lying at the stick/slip boundary gets the average of the two
    branches' tangents - measured on the cyclic demo (l_p = 10 mm, step 390): one such
    slipping contact made the directional derivative of the residual 45 % wrong along the
    Newton step, for steps from 1e-4 to 0.1 of it, and the equilibrium cycled for 200
    iterations. The tangent of the current status is the consistent one (radial return);
    it is the solver's option ``frozen_status`` and off by default: on the whole cyclic demo
    it left more equilibria unconverged (l_p = 5 mm: 75 against 41; l_p = 10 mm: 10 and 10),
    as Newton with one-sided tangents alternates across the slip limit while the averaged
    tangent acts as a regularised slip limit there.

    ``h_scale`` (k,) multiplies both steps per contact (None: 1); the solver passes
    ``min(1, 1e-2 d / h)`` with ``d = S_r / L_c`` the mean overlap depth, see
    :meth:`qfwall.lattice.newton.PredictorCorrector._jacobian`.
    """
    m = len(ci)
    out = np.zeros((m, 6, 6))
    P = np.empty((_BUF, 2))
    Q = np.empty((_BUF, 2))
    R = np.empty((_BUF, 2))
    fp = np.empty(6)
    fm = np.empty(6)
    up = u.copy()
    dup = du.copy()
    for q in range(m):
        i = ci[q]
        j = cj[q]
        # cos, sin of the rotations: recomputed only for the perturbed rotation
        c_i, s_i = np.cos(u[i, 2]), np.sin(u[i, 2])
        c_j, s_j = np.cos(u[j, 2]), np.sin(u[j, 2])
        for a in (0, 1, 2, 5):
            p = i if a < 3 else j
            c = a % 3
            hc = h if c < 2 else h_theta
            if h_scale is not None:
                hc *= h_scale[q]
            for sgn in (1.0, -1.0):
                up[p, c] = u[p, c] + sgn * hc
                dup[p, c] = du[p, c] + sgn * hc
                ci_, si_, cj_, sj_ = c_i, s_i, c_j, s_j
                if a == 2:
                    ci_, si_ = np.cos(up[i, 2]), np.sin(up[i, 2])
                elif a == 5:
                    cj_, sj_ = np.cos(up[j, 2]), np.sin(up[j, 2])
                S, L, nx_, ny_, cx, cy = _geometry_cs(X, up, verts, nverts, i, j, P, Q, R,
                                                      ci_, si_, cj_, sj_)
                S -= area_tol
                f6 = fp if sgn > 0 else fm
                if S > 0.0:
                    _pair_force(X, up, dup, i, j, S, L, nx_, ny_, cx, cy, lc[q], ut0[q],
                                dus0[q], E, mu, f6, -1 if status is None else status[q])
                else:
                    f6[:] = 0.0
            up[p, c] = u[p, c]
            dup[p, c] = du[p, c]
            for b in range(6):
                out[q, b, a] = -(fp[b] - fm[b]) / (2.0 * hc)
        # the contact law depends on the relative position of the two particles only: moving
        # j by d is moving i by -d (4 of the 12 evaluations saved)
        for b in range(6):
            out[q, b, 3] = -out[q, b, 0]
            out[q, b, 4] = -out[q, b, 1]
    return out


@numba.njit(cache=True)
def predictor_matrices(nrm, Lc, lc, C, xi, xj, E, tfac):
    """Linearised contact/friction stiffness of each contact, global dofs (eq. 2.15–2.19).

    Normal ``k_n = E L_c / l_c`` (eq. 2.16) and tangential ``k_t = E I_c / l_c^3``
    (eq. 2.17) springs act at the contact point ``C``, rigidly attached to both centres:
    ``K = k_n b_n b_n^T + k_t b_t b_t^T`` with ``b = (d, r_i x d, -d, -r_j x d)``, plus the
    rotational term ``E I_c / l_c [[4, -2], [-2, 4]]`` of eq. 2.18 (measured: the softer
    ``[[1, -1], [-1, 1]]`` bed stiffness saves 20 % of the iterations in tension but leaves
    half of the steps unconverged in compression; the thesis' term is kept). ``tfac``
    scales ``k_t`` per contact (``solver.slip_kt`` for slipping contacts). Eq. 2.19 writes the
    same springs at the centres, without the lever arms ``r = C - x``: that omission made
    the predictor–corrector diverge as soon as the moment of the contact force mattered
    (measured on a 20 x 20 tension test), so the lever arms are kept here.
    """
    m = len(Lc)
    out = np.zeros((m, 6, 6))
    b = np.empty(6)
    for q in range(m):
        kn = E * Lc[q] / lc[q]
        Ic = Lc[q] ** 3 / 12.0
        kt = E * Ic / lc[q] ** 3
        kr = E * Ic / lc[q]
        rix = C[q, 0] - xi[q, 0]
        riy = C[q, 1] - xi[q, 1]
        rjx = C[q, 0] - xj[q, 0]
        rjy = C[q, 1] - xj[q, 1]
        for dirn in range(2):
            if dirn == 0:
                dx = nrm[q, 0]
                dy = nrm[q, 1]
                k = kn
            else:
                dx = -nrm[q, 1]
                dy = nrm[q, 0]
                k = kt * tfac[q]
            _lever_vector(b, dx, dy, rix, riy, rjx, rjy)
            for a in range(6):
                for c in range(6):
                    out[q, a, c] += k * b[a] * b[c]
        out[q, 2, 2] += 4 * kr
        out[q, 5, 5] += 4 * kr
        out[q, 2, 5] -= 2 * kr
        out[q, 5, 2] -= 2 * kr
    return out


class ContactSet:
    """The active contacts found at one configuration (arrays over contacts)."""

    def __init__(self, ci, cj, S, Lc, nrm, C, lc):
        self.ci, self.cj, self.S, self.Lc, self.nrm, self.C, self.lc = ci, cj, S, Lc, nrm, C, lc

    def __len__(self) -> int:
        return len(self.ci)

    def keys(self, n: int) -> np.ndarray:
        return self.ci * n + self.cj

    def element_matrices(self, E: float, x: np.ndarray):
        """(dofs (k, 6), predictor matrices (k, 6, 6)); ``x`` current centres (n, 2), used by
        the springs only (may be None when a consistent linearisation is set).

        The consistent linearisation set by the solver (``ke``, or ``jacobian``: a callable
        evaluated once, when a predictor solve needs it) takes precedence over the springs
        of eq. 2.16-2.18."""
        dofs = getattr(self, "dofs", None)  # set by the solver (newton._contact_state)
        if dofs is None:
            d = np.arange(3)
            dofs = np.hstack((3 * self.ci[:, None] + d, 3 * self.cj[:, None] + d))
        if getattr(self, "ke", None) is None and getattr(self, "jacobian", None) is not None:
            self.ke = self.jacobian()
        if getattr(self, "ke", None) is not None:  # consistent linearisation (Solver)
            return dofs, self.ke
        tfac = getattr(self, "tfac", None)
        if tfac is None:
            tfac = np.ones(len(self.ci))
        ke = predictor_matrices(self.nrm, self.Lc, self.lc, self.C, x[self.ci], x[self.cj], E,
                                tfac)
        return dofs, ke

    def matrix(self, E: float, ndof: int, x: np.ndarray) -> sp.csr_matrix:
        """Predictor stiffness of the contacts (eq. 2.15, second sum)."""
        dofs, ke = self.element_matrices(E, x)
        rows = np.repeat(dofs, 6, axis=1).ravel()
        cols = np.tile(dofs, (1, 6)).ravel()
        return sp.csr_matrix((ke.ravel(), (rows, cols)), shape=(ndof, ndof))
