"""IMPL-EX integration (qfwall.material.implex): the extrapolated stress is linear with the
isotropic tangent it reports, a zero increment without extrapolation gives back the
committed stress, the implicit part is the kernel itself, and along a tension-compression
path with damage, closure and sliding the IMPL-EX stress converges to the implicit one at
first order in the step."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import call, make

from qfwall.material import implex
from qfwall.material import layout as L


def _implex(eps, state, props, ex):
    n = eps.shape[0]
    sig, lame, tan = np.zeros((n, 6)), np.zeros((n, 2)), np.zeros((n, 6, 6))
    new, c = np.zeros((n, L.NSTATE)), np.zeros(n)
    status = np.zeros(n, dtype=np.int32)
    nfail = implex.update(np.ascontiguousarray(eps), state, props, ex, sig, tan, lame, new, c,
                          status)
    assert nfail == 0
    np.testing.assert_array_equal(tan, _iso(lame))  # the tangent is the Lame pair's
    return sig, lame, new, c


def _states(rng, n, **kw):
    """Committed states after two implicit steps (damage, crack strain, some sliding)."""
    p = make(friction=True, mu0=0.3, **kw)
    props = p.props(n)
    e1 = rng.normal(size=(n, 6)) * 1e-4
    e1[:, :3] += 3e-4
    _, _, s1, _, _ = call(e1, np.zeros((n, L.NSTATE)), props)
    e2 = e1 + rng.normal(size=(n, 6)) * 2e-4
    e2[:, :3] -= 4e-4  # closing, in shear: slides
    e2[:, 3:] += np.sign(rng.normal(size=(n, 3))) * 4e-4
    _, _, s2, _, _ = call(e2, s1, props)
    return props, s1, s2, e2


def _iso(lame):
    lam, mu = lame[:, 0], lame[:, 1]
    K = np.zeros((lame.shape[0], 6, 6))
    for i in range(6):
        K[:, i, i] = 2.0 * mu
    K[:, :3, :3] += lam[:, None, None]
    return K


def test_extrapolated_stress_is_linear_with_its_isotropic_tangent():
    rng = np.random.default_rng(3)
    props, s1, s2, e2 = _states(rng, 20)
    c = rng.uniform(0.2, 1.0, 20)
    ex = implex.extrapolate(s2, s1[:, L.D], c, props, 1.3)
    assert np.all(ex[:, 0] >= s2[:, L.D]) and np.all(ex[:, 0] < 1.0)
    assert np.ptp(ex[:, 1]) > 0.1  # open and closed cracks among the points
    eps = e2 + rng.normal(size=(20, 6)) * 1e-4
    sig, lame, _, _ = _implex(eps, s2, props, ex)
    h = 1e-6
    for j in range(6):
        d = np.zeros(6)
        d[j] = h
        sp = _implex(eps + d, s2, props, ex)[0]
        sm = _implex(eps - d, s2, props, ex)[0]
        col = (sp - sm) / (2 * h)
        np.testing.assert_allclose(col, _iso(lame)[:, :, j], rtol=1e-6,
                                   atol=1e-6 * np.abs(col).max())
    # linear: sig(eps + a) - sig(eps) = K a exactly for a large increment too
    a = rng.normal(size=(20, 6)) * 5e-4
    big = _implex(eps + a, s2, props, ex)[0] - sig
    np.testing.assert_allclose(big, np.einsum("pij,pj->pi", _iso(lame), a), rtol=1e-9,
                               atol=1e-9 * np.abs(big).max())
    # symmetric positive definite (D~ < 1)
    assert np.all(lame[:, 1] > 0.0) and np.all(lame[:, 0] + 2.0 * lame[:, 1] / 3.0 > 0.0)


def test_zero_increment_gives_the_committed_stress_and_the_kernel_state():
    rng = np.random.default_rng(4)
    props, s1, s2, e2 = _states(rng, 20)
    ex = implex.extrapolate(s2, s1[:, L.D], np.ones(20), props, 0.0)
    assert np.array_equal(ex[:, 0], s2[:, L.D]) and np.all(ex[:, 2] == 1.0)
    sig, _, new, c = _implex(e2, s2, props, ex)
    np.testing.assert_allclose(sig, s2[:, L.SIG], rtol=1e-12, atol=1e-6)
    # the implicit part is the kernel's update; only sig and w_ext are those of sig~
    eps = e2 + rng.normal(size=(20, 6)) * 2e-4
    ref = call(eps, s2, props)[2]
    sig, _, new, c = _implex(eps, s2, props, ex)
    keep = np.ones(L.NSTATE, dtype=bool)
    keep[L.SIG] = False
    keep[L.W_EXT] = False
    np.testing.assert_array_equal(new[:, keep], ref[:, keep])
    np.testing.assert_array_equal(new[:, L.SIG], sig)
    dw = 0.5 * np.einsum("pi,pi->p", s2[:, L.SIG] + sig, eps - s2[:, L.EPS])
    np.testing.assert_allclose(new[:, L.W_EXT], s2[:, L.W_EXT] + dw, rtol=1e-12)
    assert np.all((c > 0.0) & (c <= 1.0)) and np.any(c < 0.999)  # some points slid


def test_return_factor_rebuilds_the_kernels_return():
    """c = |s| / |s_trial|: the kernel's s (after the return) is c times its trial s."""
    rng = np.random.default_rng(5)
    props, s1, s2, e2 = _states(rng, 30)
    ex = implex.extrapolate(s1, np.zeros(30), np.ones(30), props, 0.0)
    _, _, new, c = _implex(e2, s1, props, ex)
    slid = new[:, L.W_MU] > s1[:, L.W_MU]
    assert slid.sum() >= 5 and np.all(c[~slid] == 1.0)
    sf = new[:, L.SIG_F]
    dev = sf.copy()
    dev[:, :3] -= sf[:, :3].mean(axis=1, keepdims=True)
    q = np.sqrt(0.5 * (dev**2).sum(axis=1))
    p = sf[:, :3].sum(axis=1)
    # on the cone after the return (open_cap off: closed cracks, p < 0)
    np.testing.assert_allclose(q[slid], -props[slid, L.P_MU0] * p[slid], rtol=1e-9)
    assert np.all(c[slid] < 1.0)


def _path(n_seg: int) -> np.ndarray:
    """Strain path: tension with shear, closing in compression (sliding), reloading."""
    d = np.array([1.0, -0.2, -0.2, 0.0, 0.0, 0.8])
    ends = [0.0, 3e-4, -3e-4, 2e-4]
    pts = [np.linspace(a, b, n_seg + 1)[1:] for a, b in zip(ends[:-1], ends[1:], strict=True)]
    return np.concatenate(pts)[:, None] * d[None, :]


def _drive(n_seg: int, scheme: str, props, rho_max: float = 1.0):
    """sigma_xx along the path, with the implicit kernel or IMPL-EX (rho from the path's
    own step ratio: the control is the strain, so the 'load factor' is the arc length)."""
    path = _path(n_seg)
    st = np.zeros((1, L.NSTATE))
    D_prev, c_prev = np.zeros(1), np.ones(1)
    out = []
    started = False
    prev_e = np.zeros(6)
    sgn_prev = 0.0
    for e in path:
        if scheme == "implicit":
            new = call(e[None, :], st, props)[2]
        else:
            sgn = np.sign(e[0] - prev_e[0])
            rho = rho_max if (started and sgn == sgn_prev) else 0.0
            ex = implex.extrapolate(st, D_prev, c_prev, props, rho)
            _, _, new, c = _implex(e[None, :], st, props, ex)
            D_prev, c_prev = st[:, L.D].copy(), c
            started, sgn_prev = True, sgn
        prev_e = e
        st = new
        out.append(st[0, L.SIG.start])
    return np.array(out), st


@pytest.mark.parametrize("rho_max,order", [(1.0, 2.0), (0.0, 1.0)])
def test_implex_converges_to_the_implicit_stress(rho_max, order):
    """Linear extrapolation (rho = 1 on equal steps) and lagged variables (rho = 0)."""
    props = make(friction=True, mu0=0.3).props(1)
    errs = []
    for n in (100, 200, 400, 800):
        s_ex, _ = _drive(n, "implex", props, rho_max)
        s_im, st_im = _drive(n, "implicit", props)
        assert st_im[0, L.D] > 0.5 and st_im[0, L.W_MU] > 0.0  # damage and sliding happened
        # compared at the segment ends and a few points between
        k = np.arange(n // 4 - 1, 3 * n, n // 4)
        errs.append(np.abs(s_ex[k] - s_im[k]).max() / np.abs(s_im).max())
    errs = np.array(errs)
    rates = errs[:-1] / errs[1:]
    assert errs[-1] < 0.02, errs
    # halving the step divides the error by ~2^order (measured: 3.8-3.9 with rho = 1: linear
    # extrapolation of a smooth D; ~2 with the lagged variables)
    assert np.all(rates > 0.85 * 2.0**order), (errs, rates)


def test_bad_ratio_is_refused():
    props = make().props(2)
    s = np.zeros((2, L.NSTATE))
    with pytest.raises(ValueError, match="rho"):
        implex.extrapolate(s, np.zeros(2), np.ones(2), props, -1.0)
    assert implex.step_ratio(None, 0.0, 1.0) == 0.0
    assert implex.step_ratio(None, None, 1.0) == 0.0  # after a restart
    assert implex.step_ratio(0.0, 1.0, 1.5) == pytest.approx(0.5)
    assert implex.step_ratio(1.0, 2.0, 1.5) == 0.0  # reversal
    assert implex.step_ratio(0.0, 1e-3, 1.0) == implex.RHO_MAX
