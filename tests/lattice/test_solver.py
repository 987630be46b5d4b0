"""Saw-tooth solver: energy balance, increment independence, independent groups."""

import numpy as np
import pytest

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
    """Without contact the sequence of broken beams and the curve at shared load levels do
    not depend on the increment (§2.4.1)."""
    coarse = run_test(_spec(solver={"contact": False}, loading={"increment": 2e-5}), 11)
    fine = run_test(_spec(solver={"contact": False}, loading={"increment": 5e-6}), 11)
    np.testing.assert_array_equal(coarse.broken, fine.broken)
    s_c = coarse.curves["stress"]
    s_f = fine.curves["stress"][::4]
    np.testing.assert_allclose(s_f, s_c, rtol=1e-7, atol=1e-7 * s_c.max())
    # (E_F is not increment independent: a beam removed at a larger load than its critical
    # one releases more energy, eq. 3.1; it decreases towards the fine-increment value)
    assert fine.curves["E_F"][-1] <= coarse.curves["E_F"][-1]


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


def test_bad_input_names_key():
    with pytest.raises(ValueError, match="test.k_p"):
        from_dict({"test": {"k_p": 1.5}})
    with pytest.raises(ValueError, match="unknown key material.E"):
        from_dict({"material": {"E": 1.0}})
    with pytest.raises(ValueError, match="test.kind"):
        from_dict({"test": {"kind": "torsion"}})
