"""Parameters and the regularisation helper (spec §1)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import BASE, make

from qfwall.material import B0_from_GF, MaterialParams
from qfwall.material import layout as L


def test_props_row_layout():
    p = make(formulation="dissipation", closure=False, friction=True)
    row = p.props_row()
    assert row.shape == (L.NPROPS,)
    assert row[L.P_E] == 30e9 and row[L.P_NU] == 0.2 and row[L.P_B0] == 4e-3
    assert row[L.P_FORMULATION] == 1.0 and row[L.P_CLOSURE] == 0.0 and row[L.P_FRICTION] == 1.0
    assert row[L.P_DMAX] == pytest.approx(1 - 1e-6)
    props = p.props(4, eps0=[1e-4, 2e-4, 3e-4, 4e-4])
    assert props.shape == (4, L.NPROPS)
    assert np.allclose(props[:, L.P_EPS0], [1e-4, 2e-4, 3e-4, 4e-4])
    with pytest.raises(ValueError, match=r"eps0\[1\]"):
        p.props(2, eps0=[1e-4, -1.0])


@pytest.mark.parametrize("key,value,text", [
    ("nu", 0.5, "nu = 0.5"), ("E", -1.0, "E = -1.0"), ("eps0", 0.0, "eps0"),
    ("B0", float("nan"), "B0"), ("k0", -0.1, r"\[0, inf\)"), ("D_max", 1.0, r"\(0, 1\)"),
    ("formulation", "mises", "mazars"), ("closure", 1, "true or false"),
    ("alpha0", "6.5", "alpha0"),
])
def test_bad_values(key, value, text):
    with pytest.raises(ValueError, match=text):
        MaterialParams.from_mapping({**BASE, key: value})


def test_unknown_and_missing_keys():
    with pytest.raises(ValueError, match="unknown material key 'Gf'.*valid keys"):
        MaterialParams.from_mapping({**BASE, "Gf": 100.0})
    m = dict(BASE)
    del m["mu0"]
    with pytest.raises(ValueError, match="'mu0'"):
        MaterialParams.from_mapping(m)
    m = dict(BASE)
    del m["B0"]
    with pytest.raises(ValueError, match="B0"):
        MaterialParams.from_mapping(m)
    with pytest.raises(ValueError, match="either B0"):
        MaterialParams.from_mapping({**BASE, "G_F": 100.0, "h": 0.1})


def test_GF_alternative_and_band_energy():
    """B0 from G_F, h gives the band energy g_F h = G_F (eq. 4.62-4.64)."""
    m = dict(BASE)
    del m["B0"]
    p = MaterialParams.from_mapping({**m, "G_F": 100.0, "h": 0.05})
    assert p.g_F * 0.05 == pytest.approx(100.0, rel=1e-12)
    B0 = B0_from_GF(100.0, np.array([0.01, 0.05, 0.1]), 30e9, np.array([1e-4, 1e-4, 2e-4]))
    Y0 = 0.5 * 30e9 * np.array([1e-4, 1e-4, 2e-4]) ** 2
    assert np.allclose((Y0 + 2 / B0) * np.array([0.01, 0.05, 0.1]), 100.0, rtol=1e-12)


def test_GF_too_large_element():
    h = np.array([0.1, 0.2, 0.9, 0.1])
    with pytest.raises(ValueError) as err:
        B0_from_GF(100.0, h, 30e9, 1e-4)  # Y0 = 150 J/m^3, h_max = 0.6667 m
    msg = str(err.value)
    assert "element 2" in msg and "0.9" in msg and "0.666" in msg
