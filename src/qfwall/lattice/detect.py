"""Contact detection for one lattice: Verlet candidate list + narrow phase (§2.3.2.2)."""

from __future__ import annotations

import numpy as np
import shapely

from qfwall.lattice.contact import ContactSet, broad_phase, narrow_phase


class ContactDetector:
    """Contacts between particles not linked by an intact beam (broad + narrow phase).

    Broad phase (a Verlet neighbour list, written here because scipy/shapely have no
    incremental one): the candidate pairs are built once from the bounding circles on the
    grid of cell ``2 l_p`` (:func:`broad_phase`, radii grown by the skin ``s``), kept only if
    their placed polygons are closer than ``s`` (shapely). Each pair keeps the index of its
    beam (-1: none). The list stays valid while every polygon vertex has moved less than
    ``s/2`` since it was built (translation + |rotation| x bounding radius): two polygons
    farther apart than ``s`` then cannot overlap. At each detection only the candidates that
    are unbonded (no beam, or a broken / zero-stiffness one) and active go to the narrow
    phase: before any beam breaks that is a few pairs, not every particle.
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

    def _build(self, u: np.ndarray, active: np.ndarray) -> None:
        Xc = self.X + u[:, :2]
        cell = max(self.cell, 2.0 * float(self.radius.max()) + self.skin)
        pi, pj = broad_phase(Xc, self.radius + 0.5 * self.skin, active, cell)
        polys = np.array([shapely.Polygon(p) for p in self.L.polygons(u)], dtype=object)
        near = shapely.distance(polys[pi], polys[pj]) < self.skin
        self.pi, self.pj = pi[near], pj[near]
        keys = self.pi * self.n + self.pj
        pos = np.minimum(np.searchsorted(self.beam_keys, keys), max(len(self.beam_keys) - 1, 0))
        hit = (self.beam_keys[pos] == keys) if len(self.beam_keys) else np.zeros(len(keys), bool)
        self.beam = np.where(hit, pos, -1)
        self.u_ref = u.copy()
        self.n_builds += 1

    def _valid(self, u: np.ndarray, active: np.ndarray) -> bool:
        if self.u_ref is None:
            return False
        d = u - self.u_ref
        move = np.hypot(d[:, 0], d[:, 1]) + np.abs(d[:, 2]) * self.radius
        return float(np.max(np.where(active, move, 0.0), initial=0.0)) < 0.5 * self.skin

    def detect(self, u: np.ndarray, active: np.ndarray, bonded: np.ndarray) -> ContactSet:
        """Contacts at ``u`` (n, 3); ``bonded`` (nb,) bool: beams that exclude contact."""
        if not self._valid(u, active):
            self._build(u, active)
        b = self.beam
        free = active[self.pi] & active[self.pj]
        free &= (b < 0) | ~bonded[np.maximum(b, 0)]
        pi, pj = self.pi[free], self.pj[free]
        keep, S, Lc, nrm, C = narrow_phase(
            self.X, u, self.verts, self.nverts, pi, pj, self.area_tol
        )
        ci, cj = pi[keep], pj[keep]
        lc = 2.0 / (1.0 / self.D[ci] + 1.0 / self.D[cj])
        # effective area S_r - S_tol: the normal force E S / l_c then starts from 0 at the
        # detection threshold instead of jumping by E S_tol / l_c (that jump made touching
        # faces of broken beams flip in and out of contact between iterations: equilibria
        # stuck at a residual of ~1e-5 N, measured); S_tol = 1e-10 l_p^2 is negligible
        return ContactSet(ci, cj, S - self.area_tol, Lc, nrm, C, lc)
