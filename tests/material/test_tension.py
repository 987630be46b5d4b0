"""Uniaxial tension (spec §1, §5): peak, softening curve, g_F (eq. 4.62), reference values."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make

from qfwall.material import segments, strain_history, uniaxial_stress


def softening(p, e):
    """Spec §1: sigma = E e (e <= eps0), E eps0 exp(-1/2 B0 E eps0 (e - eps0)) after,
    i.e. D = 1 - (eps0/e) exp(...), capped at D_max."""
    D = np.where(e <= p.eps0, 0.0,
                 1 - (p.eps0 / e) * np.exp(-0.5 * p.B0 * p.E * p.eps0 * (e - p.eps0)))
    return (1 - np.minimum(D, p.D_max)) * p.E * e


@pytest.mark.parametrize("formulation,k0", [("mazars", 0.0), ("dissipation", 0.3),
                                            ("dissipation", 1.0), ("consolidation", 4.5),
                                            ("consolidation", 10.0)])
@pytest.mark.parametrize("nu", [0.0, 0.2, 0.3])
def test_tension_peak_softening_gF(formulation, k0, nu):
    p = make(formulation=formulation, k0=k0, nu=nu, closure=False)
    e = np.linspace(0, 4e-3, 8001)[1:]  # to sigma/sigma_peak ~ exp(-24)
    r = uniaxial_stress(p, e)
    s = r["stress"][:, 0, 0]
    # uniaxial stress state: other components vanish
    assert np.max(np.abs(r["stress"][:, 1:, :])) < 1e-6 * p.E * p.eps0
    i_peak = np.argmax(s)
    assert e[i_peak] == pytest.approx(p.eps0, rel=1e-9)
    assert s[i_peak] == pytest.approx(p.E * p.eps0, rel=1e-9)
    assert np.allclose(s, softening(p, e), rtol=1e-9, atol=1e-9 * p.E * p.eps0)
    assert r["w_ext"][-1] == pytest.approx(0.5 * p.E * p.eps0**2 + 2 / p.B0, rel=5e-3)
    # nearly all of it dissipated by damage at failure
    assert r["w_D"][-1] == pytest.approx(r["w_ext"][-1], rel=5e-3)


def test_energy_balance_without_closure():
    """w_ext = 1/2 (1-D) eps:C:eps + w_D on any strain path (trapezoid, to O(step^2))."""
    p = make(formulation="mazars", closure=False)
    rng = np.random.default_rng(3)
    pts = np.concatenate([np.zeros((1, 3, 3)), rng.normal(size=(6, 3, 3)) * 2e-4])
    pts = 0.5 * (pts + pts.transpose(0, 2, 1))
    r = strain_history(p, segments(pts, 400))
    eps, sig = r["strain"], r["stress"]
    w_el = 0.5 * np.einsum("nij,nij->n", sig, eps)
    scale = r["w_ext"].max()
    assert np.max(np.abs(r["w_ext"] - w_el - r["w_D"])) < 2e-3 * scale
    assert np.all(np.diff(r["w_D"]) >= 0)


def test_reference_monotonic_tension_spec5():
    """Spec §5: D ~ 0.9587, sigma ~ 0.513 MPa with closure, 0.496 MPa without."""
    e = np.linspace(0, 4e-4, 401)[1:]
    r = uniaxial_stress(make(closure=True), e)
    r0 = uniaxial_stress(make(closure=False), e)
    # analytic D at 4e-4: 1 - (eps0/e) exp(-1/2 B0 E eps0 (e - eps0))
    D_exact = 1 - 0.25 * np.exp(-0.5 * 4e-3 * 30e9 * 1e-4 * 3e-4)
    assert D_exact == pytest.approx(0.9587, abs=1e-4)
    assert r["D"][-1] == pytest.approx(D_exact, rel=1e-9)
    assert r0["stress"][-1, 0, 0] == pytest.approx(0.496e6, rel=1e-3)
    assert r["stress"][-1, 0, 0] == pytest.approx(0.513e6, rel=2e-3)
    # open cracks: theta = 1/(1+exp(6.5)) = 0.0015 (spec §2)
    assert r["theta"][-1] == pytest.approx(1 / (1 + np.exp(6.5)), rel=1e-9)
