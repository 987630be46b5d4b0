"""Steel law vs the hardening law of table 5.2 (analytic stress-strain points)."""

from __future__ import annotations

import numpy as np
import pytest

from qfwall.rebar.family import BarElements, BarFamily
from qfwall.rebar.steel import Steel, return_map, stress_path


def analytic_cycle(eps_turns, st: Steel, n: int = 40):
    """Strain path through ``eps_turns`` and its stress by piecewise lines (not by a return
    map): elastic slope E until |sigma| = fy + H p, then slope Et = E H / (E + H)."""
    E, Et = st.E, st.Et
    eps_path, sig_path = [0.0], [0.0]
    sig, eps, p = 0.0, 0.0, 0.0
    for target in eps_turns:
        for e_new in np.linspace(eps, target, n)[1:]:
            d = np.sign(e_new - eps)
            sy = st.fy + st.H * p
            sig_el = sig + E * (e_new - eps)
            if abs(sig_el) <= sy or np.sign(sig_el) != d:
                sig_new = sig_el
            else:  # reach the yield surface, then follow the hardening line
                eps_y = eps + (d * sy - sig) / E
                sig_new = d * sy + Et * (e_new - eps_y)
                p += abs(sig_new - d * sy) / st.H
            sig, eps = sig_new, e_new
            eps_path.append(eps)
            sig_path.append(sig)
    return np.array(eps_path), np.array(sig_path)


def test_table_5_2_points():
    st = Steel()
    assert np.isclose(stress_path(np.array([0.5 * st.fy / st.E]), st.E, st.fy, st.H)[0],
                      0.5 * st.fy)
    sig = stress_path(np.linspace(0.0, 0.10, 101), st.E, st.fy, st.H)
    assert np.isclose(sig[-1], 641.8e6, rtol=1e-12)  # fu at eps_u = 10 %
    sig_y = stress_path(np.array([st.fy / st.E, 0.05]), st.E, st.fy, st.H)
    assert np.isclose(sig_y[0], st.fy, rtol=1e-12)
    assert np.isclose(sig_y[1], st.fy + (st.fu - st.fy) * (0.05 - st.fy / st.E)
                      / (0.10 - st.fy / st.E), rtol=1e-12)  # on the line to (eps_u, fu)


def test_cyclic_path_vs_hardening_law():
    st = Steel()
    turns = [0.01, -0.015, 0.02, -0.002, 0.03]
    eps, sig_ref = analytic_cycle(turns, st)
    sig = stress_path(eps, st.E, st.fy, st.H)
    assert np.allclose(sig, sig_ref, rtol=1e-10, atol=1e-6)
    assert sig.max() > st.fy + st.H * 0.01  # isotropic hardening really accumulated


@pytest.mark.parametrize("element", ["timoshenko", "euler_bernoulli", "truss"])
def test_bar_under_cyclic_axial_strain(element):
    """Elements driven by a uniform axial strain follow the law: N = A sigma(eps); the
    plastic work equals fy p + H p^2 / 2 and is consistent with the N-eps loop area."""
    st = Steel()
    fam = BarFamily("b", 0.012, steel=st, element=element)
    axis = np.array([0.0, 0.6, 0.8])
    L = 0.1
    bars = BarElements(fam, np.array([[[0, 0, 0], axis * L]]))
    eps, sig_ref = analytic_cycle([0.012, -0.01, 0.015], st, n=30)
    A = np.pi * 0.012**2 / 4
    work = 0.0
    N_prev = 0.0
    for i, e in enumerate(eps[1:], 1):
        q = np.zeros((1, fam.ndofs))
        q[0, 3:6] = e * L * axis
        F, _ = bars.evaluate(q, want_K=False)
        bars.commit()
        N = F[0, 3:6] @ axis
        assert np.isclose(N, A * sig_ref[i], rtol=1e-10, atol=1e-6)
        work += 0.5 * (N + N_prev) * (eps[i] - eps[i - 1]) * L
        N_prev = N
    en = bars.energies()
    assert np.isclose(en["steel_elastic"], (N**2 / (2 * st.E * A)) * L, rtol=1e-10)
    # external work = elastic + plastic work (trapezoid on a piecewise-linear loop)
    assert np.isclose(work, en["steel_elastic"] + en["steel_plastic_work"], rtol=2e-3)
    assert en["steel_dissipation"] > 0.9 * en["steel_plastic_work"]


def test_return_map_tangent_and_bad_input():
    st = Steel()
    s0, _, ep, p = return_map(0.01, 0.0, 0.0, st.E, st.fy, st.H)
    s1, Et, _, _ = return_map(0.01 + 1e-7, 0.0, 0.0, st.E, st.fy, st.H)
    assert np.isclose((s1 - s0) / 1e-7, Et, rtol=1e-6) and np.isclose(Et, st.Et, rtol=1e-12)
    with pytest.raises(ValueError, match="fu"):
        Steel(fu=500e6)
    with pytest.raises(ValueError, match="eps_u"):
        Steel(eps_u=1e-3)
    with pytest.raises(ValueError, match="element"):
        BarFamily("web", 0.012, element="beam")


@pytest.mark.parametrize("element", ["timoshenko", "truss"])
def test_elastic_matrix_option_of_a_yielding_bar(element):
    """evaluate(steel_K="elastic"): same internal forces; in the matrix a yielding bar keeps the
    elastic axial stiffness E A / L instead of Et A / L (initial-stiffness matrix)."""
    st = Steel()
    fam = BarFamily("b", 0.012, steel=st, element=element)
    axis = np.array([0.0, 0.6, 0.8])
    L = 0.1
    bars = BarElements(fam, np.array([[[0, 0, 0], axis * L]]))
    q = np.zeros((1, fam.ndofs))
    q[0, 3:6] = 0.01 * L * axis  # 1 % strain: yielding
    F, K = bars.evaluate(q)
    Fe, Ke = bars.evaluate(q, steel_K="elastic")
    np.testing.assert_array_equal(F, Fe)
    A = np.pi * 0.012**2 / 4
    d = np.zeros(fam.ndofs)
    d[3:6] = axis  # axial stretch mode
    assert d @ K @ d == pytest.approx(st.Et * A / L, rel=1e-3)
    assert d @ Ke @ d == pytest.approx(st.E * A / L, rel=1e-3)


@pytest.mark.parametrize("element", ["timoshenko", "truss"])
def test_secant_matrix_option_is_the_incremental_secant_of_the_step(element):
    """evaluate(steel_K="secant"): same internal forces; the fibre modulus in the matrix is
    (sigma - sigma_n) / (eps - eps_n) from the committed state (element.fibre_modulus): from
    the virgin state to 1 % the secant sigma(1 %) / 1 %, from the committed 1 % on to 1.2 %
    the hardening slope Et, back to 0.9 % the elastic E (hardening law of steel.py)."""
    st = Steel()
    fam = BarFamily("b", 0.012, steel=st, element=element)
    axis = np.array([0.0, 0.6, 0.8])
    L = 0.1
    A = np.pi * 0.012**2 / 4
    bars = BarElements(fam, np.array([[[0, 0, 0], axis * L]]))
    d = np.zeros(fam.ndofs)
    d[3:6] = axis  # axial stretch mode

    def stretch(eps):
        q = np.zeros((1, fam.ndofs))
        q[0, 3:6] = eps * L * axis
        F, K = bars.evaluate(q)
        Fs, Ks = bars.evaluate(q, steel_K="secant")
        np.testing.assert_array_equal(F, Fs)
        return d @ Ks @ d * L / A

    sig1 = st.fy + st.Et * (0.01 - st.fy / st.E)
    assert stretch(0.01) == pytest.approx(sig1 / 0.01, rel=1e-3)
    bars.commit()
    assert stretch(0.012) == pytest.approx(st.Et, rel=1e-3)
    assert stretch(0.009) == pytest.approx(st.E, rel=1e-3)
    assert stretch(0.01) == pytest.approx(st.E, rel=1e-3)  # no increment: E
    with pytest.raises(ValueError, match="steel_K"):
        bars.evaluate(np.zeros((1, fam.ndofs)), steel_K="initial")
