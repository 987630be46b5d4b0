"""Kernel contract and consistent tangent vs central finite differences (spec §4)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import call, make

from qfwall.material import layout as L

FORMS = [("mazars", 0.0), ("dissipation", 0.2), ("consolidation", 4.5)]


def fd_tangent(eps, state, props, rel=1e-6):
    """Central finite differences of the kernel stress, step rel*|eps| (round-off ~1e-10)."""
    h = rel * np.linalg.norm(eps)
    n = eps.shape[0]
    Kfd = np.zeros((n, 6, 6))
    for j in range(6):
        ep = eps.copy()
        em = eps.copy()
        ep[:, j] += h
        em[:, j] -= h
        Kfd[:, :, j] = (call(ep, state, props)[0] - call(em, state, props)[0]) / (2 * h)
    return Kfd


def damaged_state(p, rng, n, amp=3e-4):
    """States after one tensile-dominated step (D > 0)."""
    props = p.props(n)
    e = rng.normal(size=(n, 6)) * amp * 0.3
    e[:, :3] += amp
    _, _, st, status, _ = call(e, np.zeros((n, L.NSTATE)), props)
    assert np.all(status == L.OK) and np.all(st[:, L.D] > 0.1)
    return st, props


def check(eps, state, props, what):
    sig, K, new, status, nfail = call(eps, state, props)
    assert nfail == 0
    for p in range(eps.shape[0]):
        Kfd = fd_tangent(eps[p:p + 1], state[p:p + 1], props[p:p + 1])[0]
        err = np.linalg.norm(K[p] - Kfd) / np.linalg.norm(Kfd)
        assert err < 1e-6, f"{what}: point {p}, relative tangent error {err:.2e}"
    return sig, K, new


@pytest.mark.parametrize("form,k0", FORMS)
def test_tangent_elastic_and_loading(form, k0):
    rng = np.random.default_rng(1)
    p = make(formulation=form, k0=k0, closure=True, friction=True, mu0=0.3)
    props = p.props(8)
    zero = np.zeros((8, L.NSTATE))
    e = rng.normal(size=(8, 6)) * 0.2 * p.eps0  # below threshold
    _, _, new = check(e, zero, props, "elastic")
    assert np.all(new[:, L.D] == 0)
    # loading from virgin and from a damaged state (tension and multiaxial compression)
    e = rng.normal(size=(8, 6)) * 1e-4
    e[:4, :3] += 2e-4
    e[4:, 0] -= 1.2e-3  # compression with lateral expansion: tr < 0, sig~ has a negative part
    e[4:, 1:3] += 3e-4
    _, _, new = check(e, zero, props, "loading from virgin")
    assert np.all(new[:, L.D] > 0)
    st, props = damaged_state(p, rng, 8)
    e = st[:, L.EPS] * 1.3 + rng.normal(size=(8, 6)) * 2e-5
    _, _, new = check(e, st, props, "loading from damaged")
    assert np.all(new[:, L.D] > st[:, L.D])


@pytest.mark.parametrize("form,k0", FORMS)
def test_tangent_unloading_closure_sliding(form, k0):
    rng = np.random.default_rng(2)
    # unloading, cracks open, closure on: D frozen
    p = make(formulation=form, k0=k0, closure=True, friction=False)
    st, props = damaged_state(p, rng, 8)
    e = st[:, L.EPS] * 0.6 + rng.normal(size=(8, 6)) * 1e-5
    _, _, new = check(e, st, props, "unloading")
    assert np.allclose(new[:, L.D], st[:, L.D])
    # partial closure (theta between 0.05 and 0.95) without friction
    e = st[:, L.EPS] * 0.02 + rng.normal(size=(8, 6)) * 2e-6
    e[:, :3] -= 1e-6
    _, _, new = check(e, st, props, "closing")
    tr = new[:, L.EPS_F][:, :3].sum(1)
    theta = 1 / (1 + np.exp(6.5 * tr / new[:, L.I_MAX]))
    assert np.all((theta > 0.05) & (theta < 0.95))
    # sliding: friction on, cracks partly closing (trace reduced) under a large shear
    p = make(formulation=form, k0=k0, closure=True, friction=True, mu0=0.1)
    st, props = damaged_state(p, rng, 8)
    e = st[:, L.EPS].copy()
    e[:, :3] *= 0.3
    e[:, 3:] += rng.choice([-1.0, 1.0], size=(8, 3)) * rng.uniform(3e-4, 5e-4, size=(8, 3))
    _, _, new = check(e, st, props, "sliding")
    assert np.all(np.linalg.norm(new[:, L.EPS_FP], axis=1) > 0)
    assert np.all(new[:, L.W_MU] > 0)


def test_closure_off_tangent_and_D_max():
    rng = np.random.default_rng(4)
    p = make(formulation="consolidation", closure=False, D_max=0.5)
    props = p.props(6)
    e = rng.normal(size=(6, 6)) * 1e-4
    e[:, :3] += 1.5e-4  # D_tr < 0.5 for some, capped for others
    _, _, new = check(e, np.zeros((6, L.NSTATE)), props, "closure off")
    assert np.all(new[:, L.D] <= 0.5)


def test_pure_vectorised_and_failure_flag():
    rng = np.random.default_rng(5)
    p = make(friction=True, mu0=0.3)
    n = 20
    props = p.props(n, eps0=rng.uniform(0.8e-4, 1.2e-4, n), B0=rng.uniform(2e-3, 6e-3, n))
    st = np.zeros((n, L.NSTATE))
    e = rng.normal(size=(n, 6)) * 3e-4
    state0 = st.copy()
    sig, K, new, status, nfail = call(e, st, props)
    assert nfail == 0 and np.all(status == L.OK)
    assert np.array_equal(st, state0)  # committed state untouched
    for i in range(0, n, 5):  # per-point properties: same as one point at a time
        s1, K1, n1, _, _ = call(e[i:i + 1], st[i:i + 1], props[i:i + 1])
        assert np.array_equal(s1[0], sig[i]) and np.array_equal(K1[0], K[i])
    # higher eps0 -> less damage at the same strain
    e2 = np.tile([2e-4, 0, 0, 0, 0, 0.0], (2, 1))
    pr = p.props(2, eps0=[1e-4, 1.5e-4])
    D = call(e2, np.zeros((2, L.NSTATE)), pr)[2][:, L.D]
    assert D[0] > D[1] > 0
    # non-finite input: flagged, NaN output, state copied
    e[3, 2] = np.nan
    sig, K, new, status, nfail = call(e, st, props)
    assert nfail == 1 and status[3] == L.FAILED and np.all(np.isnan(sig[3]))
    assert np.array_equal(new[3], st[3])
    assert np.all(status[np.arange(n) != 3] == L.OK)


def test_friction_without_closure_is_inert():
    rng = np.random.default_rng(6)
    e = rng.normal(size=(10, 6)) * 3e-4
    a = call(e, np.zeros((10, L.NSTATE)), make(closure=False, friction=True, mu0=0.1).props(10))
    b = call(e, np.zeros((10, L.NSTATE)), make(closure=False, friction=False).props(10))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert np.all(a[2][:, L.W_MU] == 0) and np.all(a[2][:, L.SIG_F] == 0)
