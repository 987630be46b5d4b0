"""Saw-tooth solver: energy balance, increment independence, independent groups."""

import numpy as np
import pytest

from qfwall.lattice.beams import criterion, first_crossing
from qfwall.lattice.run import make_lattice, realization_seeds, run_test
from qfwall.lattice.solver import Solver
from qfwall.lattice.spec import from_dict
from qfwall.lattice.virtual import build


def _spec(**kw):
    base = {"specimen": {"l_p": 0.005, "width": 0.06, "height": 0.06},
            "loading": {"path": [0.0, 3e-4], "increment": 1e-5}}
    for k, v in kw.items():
        base.setdefault(k, {}).update(v)
    return base


def test_energy_balance_every_step_without_contact():
    """E_tot - E_F - E_mu equals the elastic energy stored in the beams, 1/2 u.K.u, computed
    independently (eq. 3.1 for E_F, trapezoid of the reactions for E_tot)."""
    r = run_test(_spec(solver={"contact": False}), 3)
    c = r.curves
    assert c["n_broken"][-1] > 20 and c["stress"][-1] < 0.7 * c["stress"].max()  # post-peak
    scale = np.abs(c["E_tot"]).max()
    np.testing.assert_allclose(c["E_E"], c["E_beams"], rtol=0, atol=1e-6 * scale)
    assert np.all(np.diff(c["E_F"]) >= -1e-9 * scale)  # dissipation never decreases


def test_energies_with_contact_are_consistent():
    r = run_test(_spec(loading={"path": [0.0, 4e-4, -2e-4], "increment": 1e-5}), 5)
    c = r.curves
    assert c["n_contacts"].max() > 0
    assert np.all(np.diff(c["E_mu"]) >= -1e-12) and np.all(c["E_mu"] >= 0)
    # the predictor-corrector converges (residual < 1e-7) on most steps; the few open/close
    # oscillations left are counted in scalars["not_converged"] (a known weakness)
    assert np.mean(c["residual"] < 1e-7) > 0.9
    assert r.scalars["not_converged"] >= np.sum(c["residual"] >= 1e-7)
    np.testing.assert_allclose(c["E_E"], c["E_tot"] - c["E_F"] - c["E_mu"], rtol=1e-12)


def test_sawtooth_independent_of_increment():
    """Without contact the sequence of broken beams, the curve at shared load levels and
    the dissipated energy do not depend on the increment (§2.4.1): the event-driven
    saw-tooth removes each beam at the load where it reaches P = 1."""
    coarse = run_test(_spec(solver={"contact": False}, loading={"increment": 2e-5}), 11)
    fine = run_test(_spec(solver={"contact": False}, loading={"increment": 5e-6}), 11)
    assert len(coarse.broken) > 20
    np.testing.assert_array_equal(coarse.broken, fine.broken)
    s_c = coarse.curves["stress"]
    s_f = fine.curves["stress"][::4]
    np.testing.assert_allclose(s_f, s_c, rtol=1e-7, atol=1e-7 * s_c.max())
    np.testing.assert_allclose(fine.curves["E_F"][::4], coarse.curves["E_F"], rtol=1e-9,
                               atol=1e-12 * coarse.curves["E_F"].max())


def test_increment_driven_sawtooth_converges_to_event_driven():
    """The classic rule (equilibrium at each increment end, then removals) dissipates more
    (a beam removed beyond P = 1 releases more energy, eq. 3.1) and tends to the
    event-driven result as the increment shrinks."""
    ev = run_test(_spec(solver={"contact": False}), 11).curves["E_F"][-1]
    err = []
    for inc in (2e-5, 5e-6, 1.25e-6):
        r = run_test(_spec(solver={"contact": False, "event_driven": False},
                           loading={"increment": inc}), 11)
        err.append(r.curves["E_F"][-1] - ev)
    assert err[0] > err[1] > err[2] > -1e-9 * ev
    assert err[2] < 0.02 * ev


def test_first_crossing_closed_form_against_sampling():
    """P(s) along u(s) = ua + s (ub - ua) (eq. 2.24, 2.26): the closed-form first crossing
    of P = 1 agrees with a fine sampling of P, with sign changes of the rotation."""
    rng = np.random.default_rng(0)
    n, nb = 40, 60
    X = rng.random((n, 2)) * 0.02
    bi = rng.integers(0, n, nb)
    bj = (bi + 1 + rng.integers(0, n - 1, nb)) % n
    eps_cr = 1e-4 * (0.5 + rng.random(nb))
    th_cr = 4e-4 * (0.5 + rng.random(nb))
    s = np.linspace(0.0, 1.0, 20001)
    hits = 0
    for _ in range(30):
        ua = rng.normal(size=(n, 3)) * [1e-7, 1e-7, 2e-5]
        ub = ua + rng.normal(size=(n, 3)) * [2e-6, 2e-6, 6e-4]
        cand = rng.random(nb) > 0.2
        P0 = criterion(X, ua, bi, bj, eps_cr, th_cr, 0.1)
        cand &= P0 <= 1.0
        s_hit, b = first_crossing(X, ua, ub, bi, bj, eps_cr, th_cr, 0.1, cand)
        best, arg = 2.0, -1
        for k in np.flatnonzero(cand):
            ui = ua[bi[k]] + s[:, None] * (ub - ua)[bi[k]]
            uj = ua[bj[k]] + s[:, None] * (ub - ua)[bj[k]]
            d = X[bj[k]] - X[bi[k]]
            eps = (uj[:, :2] - ui[:, :2]) @ d / (d @ d)
            P = 1.1 * eps / eps_cr[k] + np.abs(ui[:, 2] - uj[:, 2]) / th_cr[k]
            over = np.flatnonzero(P > 1.0)
            if len(over) and s[over[0]] < best:
                best, arg = s[over[0]], k
        if arg < 0:
            assert b == -1
            continue
        hits += 1
        assert b == arg
        assert s_hit == pytest.approx(best, abs=1e-4)
        us = ua + s_hit * (ub - ua)
        assert criterion(X, us, bi, bj, eps_cr, th_cr, 0.1)[b] == pytest.approx(1.0, rel=1e-9)
    assert hits > 10


def test_independent_groups_removed_as_specified():
    spec = from_dict(_spec())
    lat = make_lattice(spec, 2)
    s = Solver(lat, spec.material, build(lat, spec), realization_seeds(2)[1], spec.solver)
    X = lat.centres
    # 1) an interior particle loses all its beams: removed
    p = int(np.argmin(np.linalg.norm(X - [0.03, 0.03], axis=1)))
    s.net.intact[(lat.bi == p) | (lat.bj == p)] = False
    # 2) a band between y = 0.02 and 0.04 is cut off from both supports: removed
    band = (X[:, 1] > 0.02) & (X[:, 1] < 0.04)
    cut = band[lat.bi] != band[lat.bj]
    s.net.intact[cut] = False
    # 3) the top part (y > 0.04) keeps its support (>= 3 dofs incl. x and y): kept
    s._remove_groups()
    assert not s.active[p]
    assert not s.active[band].any()
    assert s.active[~band].all()
    # removed particles lost their prescribed dofs and beams
    assert not s.net.intact[band[lat.bi] | band[lat.bj]].any()


def test_group_with_only_vertical_supports_is_removed():
    """A group fixed in y only (no x displacement) would slide: removed (§2.4.3)."""
    spec = from_dict(_spec())
    lat = make_lattice(spec, 4)
    s = Solver(lat, spec.material, build(lat, spec), realization_seeds(4)[1], spec.solver)
    # cut the first (x, y, theta fixed) layer at the bottom from the rest
    lo1 = lat.row == 0
    s.net.intact[lo1[lat.bi] != lo1[lat.bj]] = False
    # cut everything above row 3 from rows 1-3: rows 1-3 are fixed in y only (layer 2)
    low = (lat.row >= 1) & (lat.row <= 3)
    s.net.intact[low[lat.bi] != low[lat.bj]] = False
    s._remove_groups()
    assert s.active[lo1].all() and not s.active[low].any()


def test_initial_guess_extrapolates_exactly():
    """The increment's initial guess (Solver._extrapolate): exact for a quadratic path after
    smooth increments (order 2), the previous increment repeated after one smooth increment
    or a removal, zero when the increment changed; prescribed dofs untouched."""
    spec = from_dict(_spec())
    lat = make_lattice(spec, 2)
    s = Solver(lat, spec.material, build(lat, spec), 0, spec.solver)
    rng = np.random.default_rng(1)
    a, b, c = (rng.standard_normal(s.ndof) for _ in range(3))
    path = lambda t: a + b * t + c * t**2  # noqa: E731
    hist = [path(t) for t in (0.1, 0.2, 0.3)]
    free = s.free()
    g, = s._extrapolate(hist, 5)
    np.testing.assert_allclose(g[free], (path(0.4) - path(0.3))[free], atol=1e-12)
    assert not np.any(g[~free])
    for n_smooth in (0, 1):
        np.testing.assert_allclose(s._extrapolate(hist, n_smooth)[0][free],
                                   (hist[-1] - hist[-2])[free], atol=1e-12)
    # after a removal on a proportional path, also the secant (exact for u = U lam)
    U = rng.standard_normal(s.ndof)
    rep, sec = s._extrapolate([U * 0.2, U * 0.3], 0, np.array([0.3]), np.array([0.4]))
    np.testing.assert_allclose(sec[free], (U * 0.4 - U * 0.3)[free], atol=1e-12)
    assert len(s._extrapolate([U * 0.2, U * 0.3], 1, np.array([0.3]), np.array([0.4]))) == 1
    assert not np.any(s._extrapolate(hist, -1)[0])
    with pytest.raises(ValueError, match="solver.extrapolation"):
        from_dict({"solver": {"extrapolation": 0}})


def test_bad_input_names_key():
    with pytest.raises(ValueError, match="test.k_p"):
        from_dict({"test": {"k_p": 1.5}})
    with pytest.raises(ValueError, match="unknown key material.E"):
        from_dict({"material": {"E": 1.0}})
    with pytest.raises(ValueError, match="test.kind"):
        from_dict({"test": {"kind": "torsion"}})
