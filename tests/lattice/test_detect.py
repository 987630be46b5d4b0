"""Contact detection: the pair-gap shortcut gives the full narrow phase's result, and the
contact geometry does not depend on where the specimen sits (no roundoff floor)."""

import numpy as np

from qfwall.lattice.detect import ContactDetector
from qfwall.lattice.geometry import narrow_phase
from qfwall.lattice.run import make_lattice
from qfwall.lattice.spec import from_dict


def _lattice(l_p=0.005, size=0.05, seed=4):
    spec = from_dict({"specimen": {"l_p": l_p, "width": size, "height": size}})
    return make_lattice(spec, seed)


def test_gap_shortcut_equals_full_narrow_phase():
    """Random walk of every particle (all beams broken): at each configuration the cached
    detector returns exactly the contacts of the narrow phase run on every candidate."""
    L = _lattice()
    det = ContactDetector(L)
    rng = np.random.default_rng(0)
    active = np.ones(L.n, bool)
    bonded = np.zeros(L.nb, bool)
    u = np.zeros((L.n, 3))
    skipped = 0
    for step in range(200):
        scale = 1e-3 if step % 50 else 2e-2  # mostly small moves, sometimes jumps
        u = u + scale * L.l_p * rng.standard_normal((L.n, 3)) * [1.0, 1.0, 1.0 / L.l_p]
        cs = det.detect(u, active, bonded)
        keep, S, Lc, nrm, C = narrow_phase(L.centres, u, L.verts, L.nverts, det.pi, det.pj,
                                           det.area_tol)
        np.testing.assert_array_equal(cs.ci, det.pi[keep])
        np.testing.assert_array_equal(cs.cj, det.pj[keep])
        np.testing.assert_array_equal(cs.S, S - det.area_tol)
        np.testing.assert_array_equal(cs.nrm, nrm)
        skipped += int(np.sum(det.gap > 0))
    assert skipped > 0  # the shortcut was used


def test_overlap_area_is_translation_invariant():
    """Moving the whole specimen by 0.37 m changes the overlap areas only by the rounding
    of the centres themselves (~1e-19 m^2 here), not by the ~1e-17 m^2 of a shoelace sum
    in absolute coordinates (1e-4 N of normal force at E = 46 GPa, l_p = 2 mm)."""
    L = _lattice(l_p=0.002, size=0.04)
    rng = np.random.default_rng(1)
    u = 2e-3 * L.l_p * rng.standard_normal((L.n, 3)) * [1.0, 1.0, 1.0 / L.l_p]
    det = ContactDetector(L)
    det.detect(u, np.ones(L.n, bool), np.zeros(L.nb, bool))  # builds the candidate list
    pi, pj = det.pi, det.pj
    keep, S, *_ = narrow_phase(L.centres, u, L.verts, L.nverts, pi, pj, 0.0)
    keep2, S2, *_ = narrow_phase(L.centres + 0.37, u, L.verts, L.nverts, pi, pj, 0.0)
    np.testing.assert_array_equal(keep, keep2)
    assert len(keep) > 20
    assert np.max(np.abs(S2 - S)) < 1e-18  # absolute coordinates: 4e-17 (measured)


def test_candidates_kept_per_key_follow_bonds_and_active_particles():
    """With a ``key`` the candidates that may touch are kept between calls: breaking beams
    and removing particles (new key each time) gives the contacts of the full narrow phase
    restricted to unbonded pairs of active particles, at every configuration."""
    L = _lattice()
    det = ContactDetector(L)
    rng = np.random.default_rng(3)
    active = np.ones(L.n, bool)
    bonded = rng.random(L.nb) < 0.5
    u = np.zeros((L.n, 3))
    key = 0
    for step in range(120):
        u = u + 1e-3 * L.l_p * rng.standard_normal((L.n, 3)) * [1.0, 1.0, 1.0 / L.l_p]
        if step % 20 == 10:  # break beams, drop a particle: the caller changes its key
            bonded = bonded & (rng.random(L.nb) < 0.8)
            active[rng.integers(L.n)] = False
            key += 1
        cs = det.detect(u, active, bonded, key)
        keep, S, Lc, nrm, C = narrow_phase(L.centres, u, L.verts, L.nverts, det.pi, det.pj,
                                           det.area_tol)
        b = det.beam[keep]
        ok = (active[det.pi[keep]] & active[det.pj[keep]]
              & ~((b >= 0) & bonded[np.maximum(b, 0)]))
        np.testing.assert_array_equal(cs.ci, det.pi[keep][ok])
        np.testing.assert_array_equal(cs.cj, det.pj[keep][ok])
        np.testing.assert_array_equal(cs.S, S[ok] - det.area_tol)
        np.testing.assert_array_equal(cs.nrm, nrm[ok])
    assert key == 6 and len(cs) > 0
