"""Beam and truss elements vs beam theory, rigid motions, FD tangents (NumPy only)."""

from __future__ import annotations

import numpy as np
import pytest
from rebar_helpers import assemble, line_dofs

from qfwall.rebar.family import BarElements, BarFamily
from qfwall.rebar.section import circular_section, shear_factor_circle
from qfwall.rebar.steel import Steel

D12 = 0.012
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0  # an inclined bar, to exercise the local frames


def chain(n_el: int, length: float, family: BarFamily, axis=AXIS) -> BarElements:
    x = np.linspace(0.0, length, n_el + 1)[:, None] * axis[None, :] + np.array([0.3, -0.1, 2.0])
    X = np.stack([x[:-1], x[1:]], axis=1)
    return BarElements(family, X)


def solve_cantilever(bars: BarElements, load: np.ndarray) -> np.ndarray:
    """Linear solve K q = f_ext, node 0 clamped, ``load`` (6,) at the last node."""
    n_el = bars.n
    nd = bars.family.ndofs
    dofs = line_dofs(n_el, nd)
    n = 6 * (n_el + 1)
    F, K = bars.evaluate(np.zeros((n_el, nd)))
    _, A = assemble(F, K, dofs, n)
    f = np.zeros(n)
    f[-6:] = load
    free = np.setdiff1d(np.unique(dofs), np.arange(6))
    q = np.zeros(n)
    q[free] = np.linalg.solve(A[np.ix_(free, free)], f[free])
    # equilibrium of the solution with the nonlinear internal force (elastic: same)
    Fq, _ = bars.evaluate(q[dofs], want_K=False)
    r, _ = assemble(Fq, K, dofs, n)
    assert np.allclose(r[free], f[free], rtol=0, atol=1e-9 * np.abs(load).max())
    return q


def test_section_exact_moments():
    sec = circular_section(D12, 3, 8)
    assert np.isclose(sec.A.sum(), np.pi * D12**2 / 4, rtol=1e-14)
    assert np.isclose(sec.A @ sec.y**2, np.pi * D12**4 / 64, rtol=1e-13)
    assert np.isclose(sec.A @ sec.z**2, np.pi * D12**4 / 64, rtol=1e-13)
    assert abs(sec.A @ sec.y) < 1e-20 and abs(sec.A @ (sec.y * sec.z)) < 1e-22


@pytest.mark.parametrize("element", ["timoshenko", "euler_bernoulli", "truss"])
def test_axial_bar_EA_over_L(element):
    fam = BarFamily("b", D12, element=element)
    L, P = 1.7, 2.0e3  # elastic: P/A = 17.7 MPa
    bars = chain(4, L, fam)
    load = np.zeros(6)
    load[:3] = P * AXIS
    if element == "truss":
        # a truss chain is a mechanism transversally: solve the axial problem directly
        q = np.zeros((4, 6))
        F, K = bars.evaluate(q)
        k_el = K[0, 3:6, 3:6] @ AXIS @ AXIS
        assert np.isclose(k_el, fam.steel.E * np.pi * D12**2 / 4 / (L / 4), rtol=1e-12)
        return
    q = solve_cantilever(bars, load)
    u_tip = q[-6:-3] @ AXIS
    assert np.isclose(u_tip, P * L / (fam.steel.E * np.pi * D12**2 / 4), rtol=1e-10)


@pytest.mark.parametrize("n_el", [1, 3, 10])
@pytest.mark.parametrize("element", ["timoshenko", "euler_bernoulli"])
def test_cantilever_tip_deflection_with_shear(n_el, element):
    st = Steel()
    fam = BarFamily("b", D12, steel=st, element=element)
    L, P = 0.03, 200.0  # stocky bar (L = 2.5 d): shear is ~8 % of the deflection
    bars = chain(n_el, L, fam)
    t = np.cross(AXIS, [0.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    load = np.zeros(6)
    load[:3] = P * t
    q = solve_cantilever(bars, load)
    EI = st.E * np.pi * D12**4 / 64
    kGA = shear_factor_circle(st.nu) * st.G * np.pi * D12**2 / 4
    w_theory = P * L**3 / (3 * EI) + (P * L / kGA if element == "timoshenko" else 0.0)
    assert np.isclose(q[-6:-3] @ t, w_theory, rtol=1e-9)
    # tip rotation P L^2 / 2EI about AXIS x t, no axial motion
    assert np.isclose(q[-3:] @ np.cross(AXIS, t), P * L**2 / (2 * EI), rtol=1e-9)
    assert abs(q[-6:-3] @ AXIS) < 1e-12 * w_theory
    if element == "timoshenko":
        assert P * L / kGA > 0.05 * w_theory  # the shear term is really tested


def test_tip_moment_and_torsion():
    st = Steel()
    fam = BarFamily("b", D12, steel=st)
    L, M = 0.8, 5.0
    bars = chain(5, L, fam)
    t = np.cross(AXIS, [1.0, 0.0, 0.0])
    t /= np.linalg.norm(t)
    EI = st.E * np.pi * D12**4 / 64
    GJ = st.G * np.pi * D12**4 / 32
    load = np.zeros(6)
    load[3:] = M * t + 2 * M * AXIS
    q = solve_cantilever(bars, load)
    assert np.isclose(q[-3:] @ t, M * L / EI, rtol=1e-10)
    assert np.isclose(q[-3:] @ AXIS, 2 * M * L / GJ, rtol=1e-10)
    assert np.isclose(q[-6:-3] @ np.cross(t, AXIS), M * L**2 / (2 * EI), rtol=1e-9)


@pytest.mark.parametrize("element", ["timoshenko", "euler_bernoulli", "truss"])
def test_rigid_motions_give_no_force(element):
    fam = BarFamily("b", D12, element=element)
    bars = chain(3, 0.5, fam)
    rng = np.random.default_rng(1)
    c, w = rng.normal(size=3), 1e-3 * rng.normal(size=3)
    q = []
    for xa, xb in bars.X:
        ua, ub = c + np.cross(w, xa), c + np.cross(w, xb)
        q.append(np.concatenate([ua, ub, w, w])[: fam.ndofs])
    F, K = bars.evaluate(np.array(q))
    assert np.abs(F).max() < 1e-9 * np.abs(K).max() * 1e-3


def _plastic_state(element: str, seed: int):
    fam = BarFamily("b", 0.016, element=element)
    bars = chain(2, 0.2, fam)
    rng = np.random.default_rng(seed)
    nd = fam.ndofs
    q0 = 5e-4 * rng.normal(size=(2, nd))
    q0[:, 3:6] += 0.01 * 0.1 * AXIS  # axial stretch of 1 %: every fibre yields
    bars.evaluate(q0)
    bars.commit()  # a committed plastic state
    q1 = q0 + 1e-5 * rng.normal(size=(2, nd))
    q1[:, 3:6] += 0.005 * 0.1 * AXIS  # keep stretching: plastic loading in the step
    return bars, q1


@pytest.mark.parametrize("element", ["timoshenko", "euler_bernoulli", "truss"])
def test_tangent_finite_differences_plastic(element):
    bars, q = _plastic_state(element, 3)
    F, K = bars.evaluate(q)
    assert np.all(bars.p_t > bars.p)  # plastic flow in this step at every fibre
    h = 1e-9
    Kfd = np.zeros_like(K)
    for j in range(q.shape[1]):
        dq = np.zeros_like(q)
        dq[:, j] = h
        Fp, _ = bars.evaluate(q + dq, want_K=False)
        Fm, _ = bars.evaluate(q - dq, want_K=False)
        Kfd[:, :, j] = (Fp - Fm) / (2 * h)
    scale = np.abs(K).max()
    assert np.abs(Kfd - K).max() < 1e-6 * scale
    # the plastic tangent is really softer than the elastic one
    _, K_el = BarElements(bars.family, bars.X).evaluate(0 * q)
    k_ax = K[0, 0:3, 0:3] @ AXIS @ AXIS
    st = bars.family.steel
    assert np.isclose(K_el[0, 0:3, 0:3] @ AXIS @ AXIS / k_ax, st.E / (st.E * st.H / (st.E + st.H)),
                      rtol=1e-6)


def test_evaluate_does_not_touch_committed_state():
    bars, q = _plastic_state("timoshenko", 4)
    eps_p, p = bars.eps_p.copy(), bars.p.copy()
    bars.evaluate(3 * q)
    assert np.array_equal(bars.eps_p, eps_p) and np.array_equal(bars.p, p)
    bars.revert()
    assert np.array_equal(bars.p_t, p)


def _pure_bending_moment(fam: BarFamily, kappa: float) -> float:
    """End moment of one element under uniform curvature kappa about its local e3."""
    bars = chain(1, 0.1, fam)
    from qfwall.rebar.element import frame

    R, L = frame(bars.X[0, 0], bars.X[0, 1])
    q = np.zeros((1, 12))
    q[0, 6:9] = -0.5 * kappa * L * R[2]
    q[0, 9:12] = 0.5 * kappa * L * R[2]
    F, _ = bars.evaluate(q, want_K=False)
    return float(F[0, 9:12] @ R[2])


def test_bending_from_fibres_elastic_and_plastic_moment():
    """M = EI kappa while elastic; the fully plastic moment of a circle fy d^3/6 (no
    hardening, fu = fy) at large curvature, within the fibre-quadrature error."""
    d = 0.016
    st = Steel(fu=555e6)  # perfectly plastic
    fam = BarFamily("b", d, steel=st, n_r=8, n_theta=32)
    kappa_y = st.fy / (st.E * d / 2)
    M = _pure_bending_moment(fam, 0.5 * kappa_y)
    assert np.isclose(M, st.E * np.pi * d**4 / 64 * 0.5 * kappa_y, rtol=1e-12)
    Mp = st.fy * d**3 / 6
    M = _pure_bending_moment(fam, 2000 * kappa_y)
    assert abs(M / Mp - 1) < 5e-3, M / Mp
    assert _pure_bending_moment(BarFamily("b", d, steel=st), 2000 * kappa_y) / Mp > 0.95
