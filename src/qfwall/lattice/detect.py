"""Contact detection for one lattice: Verlet candidate list + narrow phase (§2.3.2.2)."""

from __future__ import annotations

import numba
import numpy as np

from qfwall.lattice.contact import ContactSet
from qfwall.lattice.geometry import (
    _BUF,
    _geometry,
    _keep_pair,
    _pair_buffers,
    _placed,
    broad_phase,
)


@numba.njit(cache=True)
def _sat_gap(P, nP, Q, nQ) -> float:
    """Largest gap between the convex CCW polygons P, Q along their edge normals
    (separating axis); a lower bound of their distance, <= 0 when they touch or overlap."""
    best = -np.inf
    for side in range(2):
        A, nA, B, nB = (P, nP, Q, nQ) if side == 0 else (Q, nQ, P, nP)
        for e in range(nA):
            ax = A[e, 0]
            ay = A[e, 1]
            ex = A[(e + 1) % nA, 0] - ax
            ey = A[(e + 1) % nA, 1] - ay
            le = np.sqrt(ex * ex + ey * ey)
            if le == 0.0:
                continue
            nx_ = ey / le  # outward normal of a CCW polygon
            ny_ = -ex / le
            g = np.inf
            for k in range(nB):
                g = min(g, (B[k, 0] - ax) * nx_ + (B[k, 1] - ay) * ny_)
            best = max(best, g)
    return best


@numba.njit(cache=True)
def _near_pairs(X, u, verts, nverts, pi, pj, skin) -> np.ndarray:
    """Candidate pairs whose placed polygons may be closer than ``skin``: separating-axis
    gap (:func:`_sat_gap`, a lower bound of the distance) below ``skin``. A superset of
    the pairs closer than ``skin`` (the Verlet condition); it replaced 7500 shapely
    polygons and ``shapely.distance`` (1.0 s of the 2500-particle tension test)."""
    near = np.empty(len(pi), np.bool_)
    P = np.empty((_BUF, 2))
    Q = np.empty((_BUF, 2))
    for q in range(len(pi)):
        nP = _placed(X, u, verts, nverts, pi[q], pi[q], P)
        nQ = _placed(X, u, verts, nverts, pj[q], pi[q], Q)
        near[q] = _sat_gap(P, nP, Q, nQ) < skin
    return near


@numba.njit(cache=True)
def _max_move(u, u_ref, radius, active) -> float:
    """Largest vertex motion bound ``|dt| + |dtheta| R`` of the active particles."""
    best = 0.0
    for i in range(len(u)):
        if active[i]:
            dx = u[i, 0] - u_ref[i, 0]
            dy = u[i, 1] - u_ref[i, 1]
            best = max(best, np.sqrt(dx * dx + dy * dy) + abs(u[i, 2] - u_ref[i, 2]) * radius[i])
    return best


@numba.njit(cache=True)
def narrow_phase_cached(X, u, verts, nverts, radius, pi, pj, beam, active, bonded, gap, u_gap,
                        area_tol, D, sub, move_ref, thr):
    """:func:`qfwall.lattice.geometry.narrow_phase` over the candidates that may touch
    (both particles ``active``, ``beam`` index -1 or not ``bonded``), skipping the pairs that
    provably stay apart.

    For a pair found apart, ``gap[q]`` stores a lower bound of the distance of the two
    polygons (:func:`_sat_gap`) and ``u_gap[q]`` the dofs of i and j at that moment. The
    distance can shrink by at most the motion of each polygon relative to the other,
    ``|dt_i - dt_j| + |dth_i| R_i + |dth_j| R_j`` (R: bounding radius); while that is
    below ``gap[q]`` the pair is not clipped (same result, measured: ~2000 candidate pairs
    against ~160 contacts per call on the 2500-particle tension test). Updates ``gap`` and
    ``u_gap`` in place; returns (i, j, S_r - area_tol, L_c, n, C, l_c) of the overlapping
    pairs, ``1/l_c = (1/D_i + 1/D_j)/2`` (eq. 2.3; D: particle diameters). Only the
    candidates ``sub`` (increasing indices) are visited: :class:`ContactDetector` passes those
    that may touch for the current ``active`` and ``bonded`` (~2200 of ~8800 on the
    2500-particle tension test: 25 us of ~125 us per call).

    ``move_ref``: the largest vertex motion ``M`` of the active particles since the
    candidate list was built (:func:`_max_move`). Each particle's motion since the gap was
    recorded is below ``M(now) + M(then)``, the pair's below twice that: with
    ``thr[q] = gap / 2 - M(then)`` (1e-9 relative margin) the test ``M(now) < thr[q]``
    proves the per-pair test true without reading the pair's dofs (one load instead of
    ~15 and a square root for ~2000 pairs per call; same pairs skipped, bitwise unchanged).
    """
    keep, S, Lc, nrm, C, P, Q, R = _pair_buffers(len(sub))
    k = 0
    for q in sub:
        i = pi[q]
        j = pj[q]
        if not (active[i] and active[j]) or (beam[q] >= 0 and bonded[beam[q]]):
            continue
        if gap[q] > 0.0:
            if move_ref < thr[q]:
                continue
            dx = (u[i, 0] - u_gap[q, 0]) - (u[j, 0] - u_gap[q, 3])
            dy = (u[i, 1] - u_gap[q, 1]) - (u[j, 1] - u_gap[q, 4])
            move = (np.sqrt(dx * dx + dy * dy) + abs(u[i, 2] - u_gap[q, 2]) * radius[i]
                    + abs(u[j, 2] - u_gap[q, 5]) * radius[j])
            if move < gap[q]:
                continue
        a, L, nx_, ny_, cx, cy = _geometry(X, u, verts, nverts, i, j, P, Q, R)
        if a <= area_tol:
            nP = _placed(X, u, verts, nverts, i, i, P)
            nQ = _placed(X, u, verts, nverts, j, i, Q)
            g = _sat_gap(P, nP, Q, nQ)
            gap[q] = g if g > 0.0 else 0.0
            thr[q] = 0.5 * gap[q] * (1.0 - 1e-9) - move_ref
            for c in range(3):
                u_gap[q, c] = u[i, c]
                u_gap[q, 3 + c] = u[j, c]
            continue
        gap[q] = 0.0
        _keep_pair(k, q, a, L, nx_, ny_, cx, cy, keep, S, Lc, nrm, C)
        k += 1
    keep = keep[:k]
    ci = pi[keep]
    cj = pj[keep]
    lc = np.empty(k)
    for q in range(k):
        lc[q] = 2.0 / (1.0 / D[ci[q]] + 1.0 / D[cj[q]])
    return ci, cj, S[:k] - area_tol, Lc[:k], nrm[:k], C[:k], lc


class ContactDetector:
    """Contacts between particles not linked by an intact beam (broad + narrow phase).

    Broad phase (a Verlet neighbour list, written here because scipy/shapely have no
    incremental one): the candidate pairs are built once from the bounding circles on the
    grid of cell ``2 l_p`` (:func:`broad_phase`, radii grown by the skin ``s``), kept only if
    their placed polygons may be closer than ``s`` (:func:`_near_pairs`). Each pair keeps
    the index of its beam (-1: none). The list stays valid while every polygon vertex has
    moved less than ``s/2`` since it was built (translation + |rotation| x bounding
    radius): two polygons farther apart than ``s`` then cannot overlap. At each detection
    only the candidates that are unbonded (no beam, or a broken / zero-stiffness one) and
    active go to the narrow phase: before any beam breaks that is a few pairs, not every
    particle.
    """

    def __init__(self, lattice, area_tol_rel: float = 1e-10, skin_rel: float = 0.25):
        self.L = lattice
        self.X = lattice.centres
        self.verts = lattice.verts
        self.nverts = lattice.nverts
        self.radius = lattice.radius
        self.D = lattice.diameter
        self.n = lattice.n
        self.cell = 2.0 * lattice.l_p
        self.area_tol = area_tol_rel * lattice.l_p**2
        self.skin = skin_rel * lattice.l_p
        self.beam_keys = lattice.bi * self.n + lattice.bj  # sorted (mesh.generate)
        self.u_ref = None
        self.n_builds = 0
        self._sub = None  # candidates that may touch (narrow_phase_cached), for self._sub_key

    def _build(self, u: np.ndarray, active: np.ndarray) -> None:
        Xc = self.X + u[:, :2]
        cell = max(self.cell, 2.0 * float(self.radius.max()) + self.skin)
        pi, pj = broad_phase(Xc, self.radius + 0.5 * self.skin, active, cell)
        near = _near_pairs(self.X, u, self.verts, self.nverts, pi, pj, self.skin)
        self.pi, self.pj = pi[near], pj[near]
        keys = self.pi * self.n + self.pj
        pos = np.minimum(np.searchsorted(self.beam_keys, keys), max(len(self.beam_keys) - 1, 0))
        hit = (self.beam_keys[pos] == keys) if len(self.beam_keys) else np.zeros(len(keys), bool)
        self.beam = np.where(hit, pos, -1)
        self.gap = np.zeros(len(self.pi))  # distance lower bounds (narrow_phase_cached)
        self.u_gap = np.zeros((len(self.pi), 6))
        self.thr = np.zeros(len(self.pi))  # motion thresholds (narrow_phase_cached)
        self.u_ref = u.copy()
        self.n_builds += 1
        self._sub = None

    def _move(self, u: np.ndarray, active: np.ndarray) -> float:
        """Largest vertex motion since the candidate list was built (inf: no list)."""
        if self.u_ref is None:
            return np.inf
        return _max_move(u, self.u_ref, self.radius, active)

    def detect(self, u: np.ndarray, active: np.ndarray, bonded: np.ndarray,
               key=None) -> ContactSet:
        """Contacts at ``u`` (n, 3); ``bonded`` (nb,) bool: beams that exclude contact.

        ``key``: any value that changes whenever ``active`` or ``bonded`` change (the
        solver's removal counters); with it the candidates that may touch are kept from one
        call to the next, without it they are selected again."""
        move = self._move(u, active)
        if not move < 0.5 * self.skin:
            self._build(u, active)
            move = 0.0
        if key is None or self._sub is None or key != self._sub_key:
            b = self.beam
            may = active[self.pi] & active[self.pj] & ~((b >= 0) & bonded[np.maximum(b, 0)])
            self._sub = np.flatnonzero(may)
            self._sub_key = key
        # effective area S_r - S_tol: the normal force E S / l_c then starts from 0 at the
        # detection threshold instead of jumping by E S_tol / l_c (that jump made touching
        # faces of broken beams flip in and out of contact between iterations: equilibria
        # stuck at a residual of ~1e-5 N, measured); S_tol = 1e-10 l_p^2 is negligible
        return ContactSet(*narrow_phase_cached(
            self.X, u, self.verts, self.nverts, self.radius, self.pi, self.pj, self.beam,
            active, bonded, self.gap, self.u_gap, self.area_tol, self.D, self._sub, move,
            self.thr))
