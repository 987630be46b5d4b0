"""Newton matrix options (solver.tangent): secant and auto reach the consistent equilibria."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bar_case

from qfwall.fem.secant import secant_of_trial
from qfwall.material import layout as L

# fixed increments (grow = 1) so every option visits the same load factors
OPTS = ["output.png=false", "output.fields=false", "loading.max_steps=14", "loading.grow=1.0",
        "solver.rtol=1e-9", "loading.max_damage_increment=0.0"]


def _curve(d) -> dict[float, float]:
    return {round(r["load_factor"], 12): r["reaction"] for r in d.rows}


def test_auto_reaches_the_consistent_equilibria(run):
    """bar_tension through the peak (lambda ~ 0.076) into softening: the residual is the same,
    only the matrix differs, so the converged curves agree to the tolerance. (Pure secant is
    not usable past the peak under displacement control: its rate 1 - K_t/K_s tends to 1 at
    the peak and the fixed point is unstable beyond; ``auto`` switches only on stagnation.)"""
    ref = run(bar_case(OPTS))
    other = run(bar_case(OPTS + ["solver.tangent=auto"]))
    a, b = _curve(ref), _curve(other)
    common = sorted(set(a) & set(b))  # cuts may differ; the equilibria may not
    assert len(common) >= 8 and max(common) > 0.08  # past the peak
    assert ref.rows[-1]["w_D_total"] > 0.0
    peak = max(a.values())
    for lam in common:
        assert b[lam] == pytest.approx(a[lam], abs=1e-6 * peak)


def test_secant_unloading_is_exact_in_one_iteration(run):
    """After softening (auto), unloading without closure is (1 - D) C: the secant matrix is
    the exact tangent there, so each unloading step converges in one iteration and reaches
    the consistent equilibria (back to zero force at zero displacement)."""
    hist = ["loading.history=[0.0, 0.12, 0.0]", "loading.max_steps=0",
            "loading.increment=0.01", "loading.max_increment=0.01"]
    ref = run(bar_case(OPTS + hist))
    sec = run(bar_case(OPTS + hist + ["solver.tangent=auto"]))
    lam = [r["load_factor"] for r in sec.rows]
    a, b = _curve(ref), _curve(sec)
    common = sorted(set(a) & set(b))
    peak = max(a.values())
    assert lam[-1] == 0.0 and max(common) > 0.08
    for x in common:
        assert b[x] == pytest.approx(a[x], abs=1e-6 * peak)
    k = int(np.argmax(lam))
    assert abs(sec.rows[-1]["reaction"]) < 1e-6 * peak
    assert all(r["newton_iterations"] == 1 for r in sec.rows[k + 1:])


def test_secant_matrix_is_damaged_elasticity():
    """(1 - D + theta D) C: elastic for D = 0; (1 - D) C without closure; symmetric."""
    E, nu = 30e9, 0.2
    props = np.zeros((3, L.NPROPS))
    props[:, L.P_E], props[:, L.P_NU], props[:, L.P_EPS0], props[:, L.P_ALPHA0] = E, nu, 1e-4, 6.5
    props[:, L.P_CLOSURE] = [1.0, 0.0, 1.0]
    trial = np.zeros((3, L.NSTATE))
    trial[:, L.D] = [0.0, 0.6, 0.6]
    trial[2, 2:5] = -1e-4  # closed crack (negative crack strain): theta -> close to 1
    trial[2, L.I_MAX] = 1e-4
    C = secant_of_trial(trial, props)
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    G2 = E / (1 + nu)
    C0 = np.diag([G2] * 6) + np.pad(np.full((3, 3), lam), ((0, 3), (0, 3)))
    np.testing.assert_allclose(C[0], C0)
    np.testing.assert_allclose(C[1], 0.4 * C0)
    assert 0.4 * C0[0, 0] < C[2, 0, 0] < C0[0, 0]  # closure restores part of the stiffness
    np.testing.assert_allclose(C[2], C[2].T)


def test_bad_tangent_names_the_key():
    from qfwall.cases.config import CaseError

    with pytest.raises(CaseError, match="solver.tangent"):
        bar_case(["solver.tangent=newton"])


def _law_props(n: int, floor: float) -> np.ndarray:
    props = np.zeros((n, L.NPROPS))
    props[:, L.P_E], props[:, L.P_NU], props[:, L.P_EPS0] = 30e9, 0.2, 1e-4
    props[:, L.P_B0], props[:, L.P_ALPHA0], props[:, L.P_DMAX] = 5e-4, 6.5, 0.9999
    props[:, L.P_FORMULATION], props[:, L.P_CLOSURE] = 0.0, 1.0
    props[:, L.P_CLOSURE_FLOOR] = floor
    return props


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_secant_bulk_is_the_closing_crack_slope(floor):
    """secant_bulk = closure: for a crack closing within the step (fixed D, friction off)
    the secant bulk modulus is the law's own volumetric slope 1.K.1/9 (eq. 4.66-4.70,
    incremental sig_f with theta of the trial strain), stiffer than the theta-only one;
    for an opening crack it stays 1 - D + theta D; shear is 1 - D + theta D in both."""
    from qfwall.material.kernel import update

    props = _law_props(1, floor)
    one = np.array([1.0, 1, 1, 0, 0, 0])

    def kernel(eps, state):
        sig, tan, new = np.empty((1, 6)), np.empty((1, 6, 6)), np.empty((1, L.NSTATE))
        st = np.zeros(1, dtype=np.int32)
        update(eps[None], state, props, sig, tan, new, st)
        assert st[0] == L.OK
        return tan[0], new

    # crack opened in uniaxial tension to 5 eps0, unloaded to 4, then volumetric steps
    state = np.zeros((1, L.NSTATE))
    for e in np.linspace(0.0, 5e-4, 21)[1:]:
        _, state = kernel(np.array([e, 0, 0, 0, 0, 0]), state)
    _, state = kernel(np.array([4e-4, 0, 0, 0, 0, 0]), state)  # partial unloading
    assert 0.5 < state[0, L.D] < 0.9999
    checked = 0
    for d_tr in (-1.5e-4, -7.5e-5, 3e-5):  # closing a lot, closing, opening (D constant)
        eps = np.array([4e-4, 0, 0, 0, 0, 0]) + d_tr / 3.0 * one
        K_t, trial = kernel(eps, state)
        assert trial[0, L.D] == state[0, L.D]
        K_s = secant_of_trial(trial, props, state)[0]
        K_theta = secant_of_trial(trial, props)[0]
        bulk_t, bulk_s, bulk_th = (one @ M @ one / 9.0 for M in (K_t, K_s, K_theta))
        np.testing.assert_allclose(K_s[3:, 3:], K_theta[3:, 3:], rtol=1e-14)  # shear
        np.testing.assert_allclose(K_s, K_s.T)
        if d_tr < 0:
            assert bulk_s == pytest.approx(bulk_t, rel=1e-9)
            K0 = 30e9 / (3 * (1 - 2 * 0.2)) * (1.0 - trial[0, L.D])  # matrix part (1 - D) K
            assert bulk_s - K0 > 1.5 * (bulk_th - K0)  # the crack part: stiffer than theta
            checked += 1
        else:
            assert bulk_s == pytest.approx(bulk_th, rel=1e-14)
    assert checked == 2
