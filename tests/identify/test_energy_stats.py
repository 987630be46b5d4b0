"""Energy equivalences (eq. 5.3-5.6) and the statistics of a campaign (table 5.1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from qfwall.identify import continuum as C
from qfwall.identify.energy import (
    B0_from_energies,
    G_F_from_energy,
    Specimen,
    eps0_from_energy,
    peak_energies,
)
from qfwall.identify.statistics import correlation, fit_law, mean_cv
from qfwall.material import B0_from_GF, MaterialParams


def test_eps0_from_thesis_energy():
    # eq. 5.4 with the thesis' E_E0 = 2.023 J, E = 37 GPa, V_d = 0.1 x 0.1 x 1 m^3
    eps0 = eps0_from_energy(2.023, 37e9, Specimen().V_d)
    assert float(eps0) == pytest.approx(np.sqrt(2 * 2.023 / (0.01 * 37e9)), rel=1e-14)
    assert float(eps0) == pytest.approx(1.042e-4, rel=0.01)  # thesis: 1.042e-4


@pytest.mark.parametrize("h_c", [0.02, 0.1, 0.15])
def test_B0_equivalence_is_the_crack_band_formula(h_c):
    """eq. 5.6 equals eq. 4.64 with G_F = E_F0/S_d and Y0 = E_E0/V_d, for any h_c."""
    sp = Specimen(length=0.1, width=0.08, thickness=1.0)
    E_E0, E_F0, E = 2.0, 5.7, 37e9
    eps0 = eps0_from_energy(E_E0, E, sp.V_d)
    ref = B0_from_GF(G_F_from_energy(E_F0, sp), h_c, E, eps0)
    assert B0_from_energies(E_E0, E_F0, sp, h_c)[0] == pytest.approx(float(ref), rel=1e-12)


def test_B0_too_large_h_c_names_realization():
    with pytest.raises(ValueError, match=r"realization 1: damage.h_c = 0.2 m"):
        B0_from_energies([1.0, 3.0], [5.0, 5.0], Specimen(), 0.2)
    with pytest.raises(ValueError, match="E_E0"):
        eps0_from_energy([1.0, 0.0], 37e9, 0.01)
    with pytest.raises(ValueError, match="specimen.width"):
        Specimen(width=-1.0)


def test_peak_energies_on_continuum_tension():
    """On the continuum law the stress peaks at eps0 where E_E = Y0 V (eq. 5.3), and the
    energy at failure is g_F V = (Y0 + 2/B0) V (eq. 4.62)."""
    p = MaterialParams.from_mapping(dict(E=37e9, nu=0.21, eps0=1e-4, B0=5e-3, k0=0.0,
                                         formulation="mazars", alpha0=6.5, mu0=0.0,
                                         closure=False, friction=False))
    sp = Specimen()
    out = C.tension(p, sp, 3e-3, 3000)  # the grid hits eps0 = 1e-4 exactly
    E_E0, E_F0, i0 = peak_energies(out["stress"], out["E_E"], out["E_F"], "peak_stress")
    assert out["strain"][i0] == pytest.approx(1e-4)
    assert E_E0 == pytest.approx(p.Y0 * sp.V_d, rel=1e-9)
    assert E_F0 == pytest.approx(p.g_F * sp.V_d, rel=2e-3)
    # the elastic-energy maximum lies after the stress peak, at eps = 2/(B0 E eps0)
    E_E1, _, i1 = peak_energies(out["stress"], out["E_E"], out["E_F"], "peak_energy")
    assert out["strain"][i1] == pytest.approx(2 / (p.B0 * p.E * p.eps0), abs=2e-6)
    assert E_E1 > E_E0
    with pytest.raises(ValueError, match="E_E0 rule"):
        peak_energies(out["stress"], out["E_E"], out["E_F"], "max")


def test_fits_recover_known_laws():
    rng = np.random.default_rng(0)
    x = stats.weibull_min(2.5, scale=4e-3).rvs(3000, random_state=rng)
    w = fit_law(x, "weibull")
    assert w.params[0] == pytest.approx(2.5, rel=0.05)
    assert w.params[2] == pytest.approx(4e-3, rel=0.03)
    assert w.p_value > 0.01
    n = fit_law(x, "normal")
    assert n.ks > w.ks  # the right law fits better
    y = rng.normal(1e-4, 8e-6, 3000)
    m, cv = mean_cv(y)
    g = fit_law(y, "normal")
    assert g.mean == pytest.approx(m, rel=1e-12) and g.cv == pytest.approx(cv, rel=0.01)
    assert cv == pytest.approx(0.08, rel=0.05)
    ln = fit_law(np.exp(rng.normal(0.0, 0.4, 3000)), "lognormal")
    assert ln.params[0] == pytest.approx(0.4, rel=0.05)


def test_correlation_and_bad_input():
    rng = np.random.default_rng(1)
    a = rng.normal(size=5000)
    b = 0.3 * a + np.sqrt(1 - 0.09) * rng.normal(size=5000)
    assert correlation(a, b)[1] == pytest.approx(0.3, abs=0.03)
    with pytest.raises(ValueError, match="law = 'gamma'"):
        fit_law(a, "gamma")
    with pytest.raises(ValueError, match=">= 3 distinct"):
        fit_law([1.0, 1.0, 1.0], "normal")
