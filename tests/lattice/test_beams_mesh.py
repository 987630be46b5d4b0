"""Beam element (eq. 2.12-2.14) and mesh generation (§2.3.1)."""

import numpy as np
import pytest
import shapely

from qfwall.lattice.beams import criterion, global_stiffness, most_critical
from qfwall.lattice.mesh import generate


def _one_beam(angle, L=0.003, h=0.002, E=46e9, alpha=0.83, t=1.0):
    X = np.array([[0.0, 0.0], [L * np.cos(angle), L * np.sin(angle)]])
    A = np.array([h * t])
    I = np.array([alpha * t * h**3 / 12])
    return X, global_stiffness(X, np.array([0]), np.array([1]), E, A, I)[0], A[0], I[0]


@pytest.mark.parametrize("angle", [0.0, 0.4, 2.0, -1.1])
def test_rigid_body_motions_give_no_force(angle):
    X, ke, _, _ = _one_beam(angle)
    w, x0, y0 = 1e-3, 0.37, -0.2  # rotation about an arbitrary point + translation
    u = np.concatenate([[0.1 - w * (X[k, 1] - y0), -0.3 + w * (X[k, 0] - x0), w] for k in (0, 1)])
    f = ke @ u
    assert np.abs(f).max() <= 1e-12 * np.abs(ke).max() * np.abs(u).max()


@pytest.mark.parametrize("angle", [0.0, 0.7, -2.5])
def test_cantilever_closed_form(angle):
    """End i clamped, force P at end j: axial P L/(EA), deflection P L^3/(3EI),
    slope P L^2/(2EI)."""
    L, E = 0.003, 46e9
    X, ke, A, I = _one_beam(angle, L=L, E=E)
    c, s = np.cos(angle), np.sin(angle)
    Kjj = ke[3:, 3:]
    for P_ax, P_tr in ((1e3, 0.0), (0.0, 1e3)):
        F = np.array([P_ax * c - P_tr * s, P_ax * s + P_tr * c, 0.0])
        u = np.linalg.solve(Kjj, F)
        ax = u[0] * c + u[1] * s
        tr = -u[0] * s + u[1] * c
        tol = 1e-10 * 1e3 * (L / (E * A) + L**3 / (E * I))
        np.testing.assert_allclose(ax, P_ax * L / (E * A), rtol=1e-10, atol=tol)
        np.testing.assert_allclose(tr, P_tr * L**3 / (3 * E * I), rtol=1e-10, atol=tol)
        np.testing.assert_allclose(u[2], P_tr * L**2 / (2 * E * I), rtol=1e-10, atol=tol / L)


def test_mesh_tiles_the_outline_and_is_reproducible():
    notch = [[0.0, 0.016, 0.008, 0.024]]  # on grid lines: cells removed, none clipped
    a = generate(0.04, 0.04, 0.004, 7, notches=notch)
    b = generate(0.04, 0.04, 0.004, 7, notches=notch)
    c = generate(0.04, 0.04, 0.004, 8, notches=notch)
    outline = shapely.box(0, 0, 0.04, 0.04).difference(shapely.box(*notch[0]))
    # cells cut by a notch corner are replaced by their convex hull (documented in mesh.py)
    assert a.area.sum() == pytest.approx(outline.area, rel=5e-3)
    plain = generate(0.04, 0.04, 0.004, 7)
    assert plain.area.sum() == pytest.approx(0.04 * 0.04, rel=1e-12)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(a.bi, b.bi)
    assert not np.allclose(a.centres, c.centres)
    # every beam joins two particles whose polygons share an edge of length h_b
    polys = [shapely.Polygon(p) for p in a.polygons()]
    for k in range(0, a.nb, 7):
        shared = polys[a.bi[k]].intersection(polys[a.bj[k]])
        assert shared.length == pytest.approx(a.h_b[k], rel=1e-6, abs=1e-12)
    # no beam crosses the notch
    seg = shapely.linestrings(np.stack((a.centres[a.bi], a.centres[a.bj]), axis=1))
    assert not shapely.intersects(seg, shapely.box(0.0, 0.0165, 0.0075, 0.0235)).any()


def test_bad_mesh_input_names_the_key():
    with pytest.raises(ValueError, match="randomness"):
        generate(0.1, 0.1, 0.01, 0, randomness=1.5)
    with pytest.raises(ValueError, match="l_p"):
        generate(0.1, 0.1, -0.01, 0)
    with pytest.raises(ValueError, match=r"notches\[0\]"):
        generate(0.1, 0.1, 0.01, 0, notches=[[0.05, 0.0, 0.01, 0.02]])


def test_most_critical_beam_is_the_largest_criterion_among_candidates():
    """The saw-tooth choice (§2.4.1): the intact breakable beam with the largest P of
    eq. 2.24 if P > 1, else -1 - against the criterion of every beam."""
    rng = np.random.default_rng(7)
    n, nb = 30, 80
    X = rng.random((n, 2))
    bi = rng.integers(0, n - 1, nb)
    bj = bi + 1 + rng.integers(0, n - 1 - bi)
    eps_cr, theta_cr = 1e-4 * (1 + rng.random(nb)), 1e-3 * (1 + rng.random(nb))
    for scale in (1e-6, 1e-4, 1e-3):
        u = scale * rng.standard_normal((n, 3))
        intact, breakable = rng.random(nb) < 0.8, rng.random(nb) < 0.9
        P = criterion(X, u, bi, bj, eps_cr, theta_cr, 0.2)
        P = np.where(intact & breakable, P, -np.inf)
        want = int(np.argmax(P)) if P.max() > 1.0 else -1
        assert most_critical(X, u, bi, bj, eps_cr, theta_cr, 0.2, intact, breakable) == want
    assert want >= 0  # the largest displacements break something
