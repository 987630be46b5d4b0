"""Contact (eq. 2.2-2.7) and the predictor on a two-particle case (fig. 2.9)."""

import numpy as np
import pytest

from qfwall.lattice.contact import contact_forces, contact_jacobians, narrow_phase
from qfwall.lattice.mesh import MAXV, Lattice
from qfwall.lattice.solver import Problem, Solver, SolverOptions
from qfwall.lattice.spec import Material

SQ = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * 0.002


def _verts(n):
    v = np.zeros((n, MAXV, 2))
    v[:, :4] = SQ
    return v, np.full(n, 4)


def _contact(X, u, du, ut0=0.0, dus0=0.0, E=46e9, mu=0.7, lc=0.002):
    verts, nv = _verts(len(X))
    keep, S, Lc, n, C = narrow_phase(X, u, verts, nv, np.array([0]), np.array([1]), 0.0)
    assert len(keep) == 1
    out = contact_forces(X, u, du, np.array([0]), np.array([1]), S, Lc, n, C,
                         np.array([lc]), np.array([ut0]), np.array([dus0]), E, mu, 3 * len(X))
    return (S[0], Lc[0], n[0], C[0]), out


def test_two_overlapping_squares_normal_force():
    X = np.array([[0.0, 0.0], [0.0019, 0.0]])  # 0.1 mm overlap along x
    u = np.zeros((2, 3))
    (S, Lc, n, C), (f, Fn, Ft, ut, dus) = _contact(X, u, u)
    assert S == pytest.approx(0.0001 * 0.002, rel=1e-9)
    # longest segment in the 0.1 x 2 mm overlap is its diagonal (spec: "L_c = longest segment")
    assert Lc == pytest.approx(np.hypot(0.0001, 0.002), rel=1e-9)
    d = np.array([0.0001, 0.002]) / Lc
    assert abs(n @ d) < 1e-12 and n[0] > 0
    assert Fn[0] == pytest.approx(46e9 * S / 0.002, rel=1e-12)
    np.testing.assert_allclose(f[:2], -Fn[0] * n, rtol=1e-12)  # pushes particle 0 away
    np.testing.assert_allclose(f[:3] + f[3:], [0, 0, f[2] + f[5]], atol=1e-9)
    # total moment about the origin vanishes (forces act at the common point C)
    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    Mz = f[2] + f[5] + cross(X[0], f[:2]) + cross(X[1], f[3:5])
    assert abs(Mz) < 1e-9 * Fn[0] * 0.002


def test_stick_then_slip_at_mu_Fn():
    """Fixed contact geometry, particle 0 driven along t in committed steps: F_t = k_t u_t
    (stick) up to mu F_n, then F_t = mu F_n with growing slip (eq. 2.4-2.7)."""
    X = np.array([[0.0, 0.0], [0.0019, 0.0]])
    S, Lc, lc, E, mu = np.array([2e-7]), np.array([0.002]), np.array([0.002]), 46e9, 0.7
    n = np.array([[1.0, 0.0]])
    C = np.array([[0.00095, 0.0]])
    kt = E * Lc[0] ** 3 / 12 / lc[0] ** 3
    Fn = E * S[0] / lc[0]
    ut0 = dus0 = np.zeros(1)
    u = np.zeros((2, 3))
    states = []
    for _ in range(30):
        du = np.zeros((2, 3))
        du[0, 1] = 5e-5  # +t = (0, 1) for n = (1, 0)
        u = u + du
        f, Fn_, Ft, ut, dus = contact_forces(X, u, du, np.array([0]), np.array([1]), S, Lc, n,
                                             C, lc, ut0, dus0, E, mu, 6)
        assert Fn_[0] == pytest.approx(Fn, rel=1e-14)
        trial = kt * (ut[0] - dus0[0])
        if trial <= mu * Fn:
            assert Ft[0] == pytest.approx(trial, rel=1e-12) and dus[0] == dus0[0]
        else:
            assert Ft[0] == pytest.approx(mu * Fn, rel=1e-12) and dus[0] > dus0[0]
        assert f[1] == pytest.approx(-Ft[0], rel=1e-12)  # friction opposes the sliding
        states.append(Ft[0] / (mu * Fn))
        ut0, dus0 = ut, dus
    assert states[0] < 1.0 and states[-1] == pytest.approx(1.0, rel=1e-12)


def test_tangent_at_the_slip_limit_is_the_slip_branch():
    """A contact just past mu F_n: the consistent tangent (status frozen) is the derivative
    of the slip branch (one-sided difference into slip), not the average of the stick and
    slip branches that central differences across the limit give."""
    X = np.array([[0.0, 0.0], [0.002 - 1e-6, 0.0]])  # 1 um overlap along x: n = x, t = y
    verts, nv = _verts(2)
    E, mu, lc = 46e9, 0.7, 0.002
    u = np.zeros((2, 3))
    u[0, 1] = 1e-6
    for _ in range(20):  # u_y of particle 0 with F_t = mu F_n (F_n, k_t, t depend on it)
        _, (f, Fn, Ft, ut, dus) = _contact(X, u, u, E=E, mu=mu, lc=lc)
        u[0, 1] *= mu * Fn[0] / Ft[0]
    u[0, 1] *= 1 + 1e-9
    _, (f0, Fn, Ft, ut, dus) = _contact(X, u, u, E=E, mu=mu, lc=lc)
    assert dus[0] > 0 and Ft[0] == pytest.approx(mu * Fn[0], rel=1e-12)  # slipping
    h = 1e-8 * lc
    args = (X, u, u, verts, nv, np.array([0]), np.array([1]), np.array([lc]), np.zeros(1),
            np.zeros(1), E, mu, h, h / lc, 0.0)
    frozen = contact_jacobians(*args, np.array([1]))[0]
    free = contact_jacobians(*args)[0]
    d = 1e-4 * u[0, 1]  # one-sided, further into slip
    up = u.copy()
    up[0, 1] += d
    _, (f1, *_) = _contact(X, up, up, E=E, mu=mu, lc=lc)
    col = -(f1 - f0) / d  # -d f_c / d u_0y
    scale = np.abs(col).max()
    np.testing.assert_allclose(frozen[:, 1], col, atol=1e-3 * scale)
    assert np.abs(free[:, 1] - col).max() > 0.1 * scale


def test_jacobian_matches_finite_differences_of_the_contact_law():
    """Rotated, sheared overlap in stick: every column of the linearisation (those of
    particle 1's translations come from translation invariance) against independent
    central differences of narrow phase + contact forces."""
    X = np.array([[0.0, 0.0], [0.0019, 0.0003]])
    u = np.array([[0.0, 0.0, 0.05], [0.0, 0.0, -0.03]])
    du = np.array([[0.0, 2e-6, 0.0], [0.0, 0.0, 0.0]])
    verts, nv = _verts(2)
    E, mu, lc = 46e9, 10.0, 0.002  # mu large: stick, the law is smooth here

    def force(uu, dd):
        _, (f, *_) = _contact(X, uu, dd, E=E, mu=mu, lc=lc)
        return f

    h = 1e-8 * lc
    J = contact_jacobians(X, u, du, verts, nv, np.array([0]), np.array([1]), np.array([lc]),
                          np.zeros(1), np.zeros(1), E, mu, h, h / lc, 0.0)[0]
    ref = np.zeros((6, 6))
    for a in range(6):
        p, c = divmod(a, 3)
        step = 1e-9 if c < 2 else 1e-9 / lc
        e = np.zeros((2, 3))
        e[p, c] = step
        ref[:, a] = -(force(u + e, du + e) - force(u - e, du - e)) / (2 * step)
    np.testing.assert_allclose(J, ref, atol=1e-5 * np.abs(ref).max())
    np.testing.assert_allclose(J[:, 3:5], -J[:, 0:2], rtol=0, atol=0)


def _two_particle_problem(F):
    """Particle 0 fixed; particle 1 (free in x) pushed by F against 0, held by a beam to
    particle 2 (fixed); 1 starts just touching 0 (fig. 2.9-like)."""
    lp = 0.002
    X = np.array([[0.0, 0.0], [lp, 0.0], [2 * lp, 0.0]])
    verts, nv = _verts(3)
    lat = Lattice(centres=X, verts=verts, nverts=nv, area=np.full(3, lp * lp),
                  row=np.zeros(3, int), col=np.arange(3), bi=np.array([1]), bj=np.array([2]),
                  l_b=np.array([lp]), h_b=np.array([0.2 * lp]), width=3 * lp, height=lp,
                  l_p=lp, nx=3, ny=1)
    fixed = np.array([0, 1, 2, 4, 5, 6, 7, 8])
    Fv = np.zeros((9, 1))
    Fv[3, 0] = -1.0
    pb = Problem(fixed, np.zeros((8, 1)), Fv, np.array([[0.0], [F]]), np.ones(1),
                 np.zeros(1, bool), lambda s, u, f, lam: {"x": float(u[3])}, {})
    return lat, pb


def test_predictor_converges_in_few_iterations_two_particles():
    F = 2e5
    lat, pb = _two_particle_problem(F)
    s = Solver(lat, Material(), pb, 0, SolverOptions())
    rows = s.run()
    assert rows["n_contacts"][-1] == 1
    assert rows["residual"][-1] < 1e-7
    assert rows["iterations"][-1] <= 4
    # x equilibrium of particle 1: contact push (+F_n n_x) - beam internal force = F
    cs = s.contacts
    beam = s.net.element_forces(s.u, np.array([0]))[0]  # internal force K u of the beam
    Fn = 46e9 * cs.S[0] / cs.lc[0]
    assert Fn * cs.nrm[0, 0] - beam[0] == pytest.approx(F, rel=1e-6)
    assert Fn > 0.5 * F  # the contact carries most of the load (beam is soft)


def test_sliver_tangent_with_the_depth_scaled_step():
    """A sliver overlap (1e-11 m deep, thinner than the default step 1e-8 l_p = 2e-11 m):
    with the step scaled to 1e-2 of the depth (the solver's ``depth_step``) the normal
    column of the linearisation is the analytic ``-dF/du = E L_c / l_c`` of eq. 2.2-2.3
    (the overlap widens by du over the full face L_c); the default step halves it
    (the "-h" evaluation loses the overlap)."""
    depth, lc, E = 1e-11, 0.002, 46e9
    X = np.array([[0.0, 0.0], [0.002 - depth, 0.0]])  # faces x = 0.001 overlap by depth
    u = np.zeros((2, 3))
    verts, nv = _verts(2)
    (S, Lc, n, C), _ = _contact(X, u, u, E=E, mu=10.0, lc=lc)
    assert S == pytest.approx(depth * 0.002, rel=1e-3)
    h = 1e-8 * lc
    args = (X, u, u, verts, nv, np.array([0]), np.array([1]), np.array([lc]), np.zeros(1),
            np.zeros(1), E, 10.0, h, h / lc, 0.0, None)
    exact = E * 0.002 / lc  # d(S)/d(u_0x) = face length, L_c ~ face length
    scaled = contact_jacobians(*args, np.array([1e-2 * S / Lc / h]))[0]
    assert scaled[0, 0] == pytest.approx(exact, rel=1e-3)
    plain = contact_jacobians(*args)[0]
    assert plain[0, 0] < 0.8 * exact
