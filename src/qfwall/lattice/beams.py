"""Cohesive Euler–Bernoulli beams (thesis §2.3.2.1, eq. 2.1, 2.12–2.14) and the criterion.

Each beam i–j is a standard 2D frame element between the particle centres (3 dofs per
particle: ux, uy, theta), with ``A_b = h_b t`` and ``I_b = alpha t h_b^3 / 12`` (the
rectangular reading of the spec, "Cohesion"). Local stiffness (eq. 2.14, standard sign
convention, theta counter-clockwise), rotated to global axes by ``T`` (eq. 2.13):
``K_e = T^T K_loc T``.

Failure (§2.3.3, eq. 2.24/2.26): ``P = eps/eps_cr + |theta_i - theta_j|/theta_cr
(+ nu_c eps/eps_cr)`` with ``eps`` the signed axial strain (elongation positive).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp


@numba.njit(cache=True)
def local_stiffness(E: float, A: float, I: float, L: float) -> np.ndarray:
    """6x6 local frame stiffness (eq. 2.14), dofs (u1, v1, th1, u2, v2, th2)."""
    k = np.zeros((6, 6))
    a = E * A / L
    b = 12.0 * E * I / L**3
    c = 6.0 * E * I / L**2
    d = 4.0 * E * I / L
    e = 2.0 * E * I / L
    k[0, 0] = a
    k[0, 3] = -a
    k[3, 0] = -a
    k[3, 3] = a
    k[1, 1] = b
    k[1, 2] = c
    k[1, 4] = -b
    k[1, 5] = c
    k[2, 1] = c
    k[2, 2] = d
    k[2, 4] = -c
    k[2, 5] = e
    k[4, 1] = -b
    k[4, 2] = -c
    k[4, 4] = b
    k[4, 5] = -c
    k[5, 1] = c
    k[5, 2] = e
    k[5, 4] = -c
    k[5, 5] = d
    return k


@numba.njit(cache=True)
def rotation(c: float, s: float) -> np.ndarray:
    """Transfer matrix T from global to local axes (eq. 2.13), angle beta of the axis."""
    T = np.zeros((6, 6))
    for o in (0, 3):
        T[o, o] = c
        T[o, o + 1] = s
        T[o + 1, o] = -s
        T[o + 1, o + 1] = c
        T[o + 2, o + 2] = 1.0
    return T


@numba.njit(cache=True)
def global_stiffness(
    X: np.ndarray, bi: np.ndarray, bj: np.ndarray, E: float, A: np.ndarray, I: np.ndarray
) -> np.ndarray:
    """Element matrices ``T^T K_loc T`` of every beam, shape (nb, 6, 6) (eq. 2.12)."""
    nb = len(bi)
    out = np.empty((nb, 6, 6))
    for b in range(nb):
        dx = X[bj[b], 0] - X[bi[b], 0]
        dy = X[bj[b], 1] - X[bi[b], 1]
        L = np.sqrt(dx * dx + dy * dy)
        T = rotation(dx / L, dy / L)
        out[b] = T.T @ local_stiffness(E, A[b], I[b], L) @ T
    return out


@numba.njit(cache=True)
def axial_strain(X: np.ndarray, u: np.ndarray, i: int, j: int) -> float:
    """Signed axial strain of the beam axis i -> j for the displacements ``u`` (n, 3)."""
    dx = X[j, 0] - X[i, 0]
    dy = X[j, 1] - X[i, 1]
    return ((u[j, 0] - u[i, 0]) * dx + (u[j, 1] - u[i, 1]) * dy) / (dx * dx + dy * dy)


@numba.njit(cache=True)
def criterion(
    X: np.ndarray,
    u: np.ndarray,
    bi: np.ndarray,
    bj: np.ndarray,
    eps_cr: np.ndarray,
    theta_cr: np.ndarray,
    nu_c: float,
) -> np.ndarray:
    """Failure index P of every beam (eq. 2.24, with the optional eq. 2.26 term).

    ``u`` is (n, 3). ``eps`` is the signed axial strain of the beam axis.
    """
    nb = len(bi)
    P = np.empty(nb)
    for b in range(nb):
        i = bi[b]
        j = bj[b]
        eps = axial_strain(X, u, i, j)
        P[b] = (1.0 + nu_c) * eps / eps_cr[b] + abs(u[i, 2] - u[j, 2]) / theta_cr[b]
    return P


@numba.njit(cache=True)
def most_critical(X, u, bi, bj, eps_cr, theta_cr, nu_c, intact, breakable) -> int:
    """Beam with the largest :func:`criterion` P among the intact breakable ones if that P
    exceeds 1, else -1 (the saw-tooth rule, §2.4.1); the first one on ties, and as
    ``np.argmax`` a NaN first (then -1): one pass, no (nb,) arrays."""
    best = -np.inf
    b_best = -1
    for b in range(len(bi)):
        if not (intact[b] and breakable[b]):
            continue
        i = bi[b]
        j = bj[b]
        eps = axial_strain(X, u, i, j)
        P = (1.0 + nu_c) * eps / eps_cr[b] + abs(u[i, 2] - u[j, 2]) / theta_cr[b]
        if P != P:
            return -1
        if P > best:
            best = P
            b_best = b
    return b_best if best > 1.0 else -1


@numba.njit(cache=True)
def first_crossing(
    X: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    bi: np.ndarray,
    bj: np.ndarray,
    eps_cr: np.ndarray,
    theta_cr: np.ndarray,
    nu_c: float,
    cand: np.ndarray,
) -> tuple[float, int]:
    """First beam to reach ``P = 1`` on the straight path ``u(s) = ua + s (ub - ua)``, s in [0, 1].

    The lattice is linear between removals, so along a linear load path every beam's
    ``P(s) = (1 + nu_c) eps(s)/eps_cr + |dtheta(s)|/theta_cr`` (eq. 2.24/2.26) is convex and
    piecewise linear in ``s`` (one kink where ``dtheta`` changes sign). With ``P(0) <= 1``
    it crosses 1 in [0, 1] iff ``P(1) > 1``, once, on the piece that holds the crossing;
    the crossing is solved in closed form on that piece. Returns ``(s, beam)`` of the
    smallest crossing (ties: lowest beam index) or ``(2.0, -1)`` if none. ``ua``/``ub`` (n, 3).
    """
    best_s = 2.0
    best_b = -1
    for b in range(len(bi)):
        if not cand[b]:
            continue
        i = bi[b]
        j = bj[b]
        e0 = axial_strain(X, ua, i, j)
        e1 = axial_strain(X, ub, i, j)
        t0 = ua[i, 2] - ua[j, 2]
        t1 = ub[i, 2] - ub[j, 2]
        a0 = (1.0 + nu_c) * e0 / eps_cr[b]
        a1 = (1.0 + nu_c) * e1 / eps_cr[b]
        p1 = a1 + abs(t1) / theta_cr[b]
        if p1 <= 1.0:
            continue
        p0 = a0 + abs(t0) / theta_cr[b]
        if p0 >= 1.0:
            s = 0.0
        else:
            # piece [lo, hi] of s on which dtheta keeps the sign it has at its end hi
            lo = 0.0
            if t0 * t1 < 0.0:
                sk = t0 / (t0 - t1)
                pk = a0 + sk * (a1 - a0)  # |dtheta| = 0 at the kink
                if pk > 1.0:  # crossing on [0, sk], with dtheta of the sign of t0
                    sg = 1.0 if t0 > 0.0 else -1.0
                    g0 = a0 + sg * t0 / theta_cr[b]
                    g1 = a1 + sg * t1 / theta_cr[b]
                    s = (1.0 - g0) / (g1 - g0)
                    if s < best_s:
                        best_s = s
                        best_b = b
                    continue
                lo = sk
            sg = 1.0 if (t1 > 0.0 or (t1 == 0.0 and t0 > 0.0)) else -1.0
            g0 = a0 + sg * t0 / theta_cr[b]
            g1 = a1 + sg * t1 / theta_cr[b]
            s = (1.0 - g0) / (g1 - g0)
            if s < lo:
                s = lo
        if s < best_s:
            best_s = s
            best_b = b
    if best_s > 1.0:
        best_s = 1.0 if best_b >= 0 else 2.0
    return best_s, best_b


def beam_dofs(bi: np.ndarray, bj: np.ndarray) -> np.ndarray:
    """Global dof numbers of each beam (nb, 6): 3*i + (0, 1, 2), 3*j + (0, 1, 2)."""
    d = np.arange(3)
    return np.hstack((3 * bi[:, None] + d, 3 * bj[:, None] + d))


class BeamNetwork:
    """Beams of one realization with their element matrices, scale and intact flags.

    ``scale`` multiplies the stiffness (k_p for support beams, 1 otherwise, 0 removed);
    ``breakable`` is False for support beams. :meth:`matrix` assembles the lattice matrix
    of the intact beams (eq. 2.12) with scipy.sparse.
    """

    def __init__(self, X, bi, bj, h_b, E, alpha, t):
        self.X, self.bi, self.bj = X, bi, bj
        self.A = h_b * t
        self.I = alpha * t * h_b**3 / 12.0
        self.E = E
        self.ke = global_stiffness(X, bi, bj, E, self.A, self.I)
        self.dofs = beam_dofs(bi, bj)
        self.rows = np.repeat(self.dofs, 6, axis=1).ravel()
        self.cols = np.tile(self.dofs, (1, 6)).ravel()
        self.scale = np.ones(len(bi))
        self.intact = np.ones(len(bi), bool)
        self.breakable = np.ones(len(bi), bool)
        self.ndof = 3 * len(X)

    def weights(self) -> np.ndarray:
        return np.where(self.intact, self.scale, 0.0)

    def matrix(self) -> sp.csr_matrix:
        """Lattice matrix of the intact beams; built once, then updated in place by
        :meth:`drop` (O(36) per beam instead of a re-assembly)."""
        if getattr(self, "_K", None) is None:
            w = self.weights()
            data = (self.ke * w[:, None, None]).ravel()
            K = sp.csr_matrix((data, (self.rows, self.cols)), shape=(self.ndof, self.ndof))
            K.sum_duplicates()
            K.sort_indices()
            row_of = np.repeat(np.arange(self.ndof), np.diff(K.indptr))
            keys = row_of * self.ndof + K.indices
            self._pos = np.searchsorted(keys, self.rows * self.ndof + self.cols).reshape(-1, 36)
            self._K = K
        return self._K

    def drop(self, beams: np.ndarray) -> list[tuple[int, float]]:
        """Remove intact beams from the matrix; returns the (beam, weight) pairs removed."""
        K = self.matrix()
        out = []
        for b in np.asarray(beams, np.int64).tolist():
            if not self.intact[b]:
                continue
            w = self.scale[b]
            self.intact[b] = False
            if w != 0.0:
                K.data[self._pos[b]] -= w * self.ke[b].ravel()
            out.append((b, w))
        return out

    def pair_energy(self, dropped: list, u_new: np.ndarray, u_old: np.ndarray) -> float:
        """``sum_b w_b u_new_b . ke_b . u_old_b`` over dropped beams (eq. 3.1 increment)."""
        if not dropped:
            return 0.0
        b = np.array([d[0] for d in dropped])
        w = np.array([d[1] for d in dropped])
        d = self.dofs[b]
        return float(np.einsum("b,bi,bij,bj->", w, u_new[d], self.ke[b], u_old[d]))

    def element_forces(self, u: np.ndarray, which: np.ndarray) -> np.ndarray:
        """Global end forces of beams ``which`` (k, 6) for displacements ``u`` (ndof,)."""
        return np.einsum("bij,bj->bi", self.ke[which], u[self.dofs[which]])

    def energy(self, u: np.ndarray) -> float:
        """Elastic energy ½ uᵀ K u of the intact beams (K of :meth:`matrix`)."""
        return 0.5 * float(u @ (self.matrix() @ u))
