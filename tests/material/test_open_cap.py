"""Options beyond the spec: ``closure_floor`` (r floor of eq. 4.70) and ``open_crack_cap``
(mirrored friction cone on open cracks, eq. 4.75-4.80): validation, default = spec,
consistent tangent in the new regime, continuity of theta and sigma at tr sigma_f = 0."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import BASE, call, make
from test_kernel import check, damaged_state

from qfwall.material import MaterialParams, segments, strain_history, uniaxial_stress
from qfwall.material import layout as L
from qfwall.material.tensors import to_mandel


def T(xx=0.0, yy=0.0, xy=0.0) -> np.ndarray:
    return np.array([[xx, xy, 0.0], [xy, yy, 0.0], [0.0, 0.0, 0.0]])


def mandel(r: dict) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([to_mandel(x) for x in r["stress"]]),
            np.array([to_mandel(x) for x in r["strain"]]))


def test_option_defaults_validation_and_props():
    p = make()
    assert p.closure_floor == 1e-3 and p.open_crack_cap is False
    row = make(closure_floor=0.5, open_crack_cap=True).props_row()
    assert row[L.P_CLOSURE_FLOOR] == 0.5 and row[L.P_OPEN_CAP] == 1.0
    assert p.props_row()[L.P_CLOSURE_FLOOR] == 1e-3 and p.props_row()[L.P_OPEN_CAP] == 0.0
    q = make(closure_floor=2.0, open_crack_cap=True)
    assert MaterialParams.from_mapping(q.as_mapping()) == q
    for key, value, text in [("closure_floor", 0.0, r"closure_floor = 0.0.*\(0, inf\)"),
                             ("closure_floor", -1.0, "closure_floor = -1.0"),
                             ("closure_floor", "1", "closure_floor = '1'"),
                             ("open_crack_cap", 1, "open_crack_cap = 1.*true or false")]:
        with pytest.raises(ValueError, match=text):
            MaterialParams.from_mapping({**BASE, key: value})


def test_zero_floor_column_is_spec_floor():
    """A zero-initialised props column (callers building props by hand) means the spec 1e-3."""
    rng = np.random.default_rng(11)
    p = make(friction=True, mu0=0.3)
    st, props = damaged_state(p, rng, 6)
    e = st[:, L.EPS] * 0.05 + rng.normal(size=(6, 6)) * 3e-6
    zero = props.copy()
    zero[:, L.P_CLOSURE_FLOOR] = 0.0
    a, b = call(e, st, props), call(e, st, zero)
    for x, y in zip(a[:3], b[:3], strict=True):
        assert np.array_equal(x, y)


def _open_sliding(p, rng, n=8):
    """Damaged (opened) states, then a strain with the crack still open under a large shear."""
    st, props = damaged_state(p, rng, n)
    e = st[:, L.EPS].copy()
    e[:, :3] *= rng.uniform(0.97, 1.05, size=(n, 1))  # open: unloading a little or loading
    e[:, 3:] += rng.choice([-1.0, 1.0], size=(n, 3)) * rng.uniform(2e-4, 4e-4, size=(n, 3))
    return e, st, props


@pytest.mark.parametrize("form,k0", [("mazars", 0.0), ("dissipation", 0.2),
                                     ("consolidation", 4.5)])
@pytest.mark.parametrize("floor", [1e-3, 30.0])
def test_tangent_open_side_return(form, k0, floor):
    """FD tangent (rel < 1e-6) where the mirrored cone acts (tr sig_f >= 0, sliding); floor
    30 eps0 > I_max puts the points on the branch where theta depends on eps through D."""
    rng = np.random.default_rng(12)
    p = make(formulation=form, k0=k0, friction=True, mu0=0.05, open_crack_cap=True,
             closure_floor=floor)
    e, st, props = _open_sliding(p, rng)
    _, _, new = check(e, st, props, "open-side sliding")
    tr_sf = new[:, L.SIG_F][:, :3].sum(1)
    assert np.all(tr_sf >= 0), "points not on the open side"
    d_efp = np.linalg.norm(new[:, L.EPS_FP] - st[:, L.EPS_FP], axis=1)
    assert np.all(d_efp > 0) and np.all(new[:, L.W_MU] > st[:, L.W_MU])
    # on the cone: q = mu0 tr sig_f
    s = new[:, L.SIG_F].copy()
    s[:, :3] -= tr_sf[:, None] / 3
    q = np.linalg.norm(s, axis=1) / np.sqrt(2)
    assert np.allclose(q, 0.05 * tr_sf, rtol=1e-10)
    if floor > 1.0:
        assert np.all(new[:, L.I_MAX] < floor * p.eps0)
    # without the cap the same points keep the trial crack stress (spec): no sliding
    p0 = make(formulation=form, k0=k0, friction=True, mu0=0.05, closure_floor=floor)
    _, _, new0, _, _ = call(e, st, p0.props(e.shape[0]))
    assert np.array_equal(new0[:, L.EPS_FP], st[:, L.EPS_FP])


def test_friction_increments_nonnegative_cyclic_shear():
    """w_mu non-decreasing (Delta w_mu = cr (1 - cr) |s_trial|^2 / (2G theta) >= 0) on a
    cyclic path with open and closed cracks, cap on."""
    p = make(friction=True, mu0=0.3, open_crack_cap=True, closure_floor=1.0)
    pts = np.array([T(), T(xx=2e-4), T(xx=1e-4, xy=3e-4), T(xx=-1e-4, xy=-3e-4),
                    T(xx=2e-4, xy=3e-4), T(xx=-5e-5, yy=-5e-5, xy=-2e-4)])
    r = strain_history(p, segments(pts, 200))
    dw = np.diff(r["w_mu"])
    assert np.all(dw >= 0) and r["w_mu"][-1] > 0
    trf = np.trace(r["sig_f"], axis1=1, axis2=2)
    assert np.any(dw[trf[1:] > 0] > 0) and np.any(dw[trf[1:] < 0] > 0)  # both sides slide


def test_theta_continuous_with_floor_virgin_shear_crack():
    """Crack opened by shear (tr eps = 0: I_max = 0), then tr eps crossing 0 in 2000 steps.
    Spec floor: theta jumps ~0.4 in one step; floor 1: |dtheta| <= alpha0 |dx| / (4 eps0)
    (Lipschitz bound of the sigmoid, x = D tr eps, D frozen)."""
    pts = np.array([T(), T(xy=4e-4), T(xx=-2e-5, yy=-2e-5, xy=4e-4),
                    T(xx=2e-5, yy=2e-5, xy=4e-4)])
    path = segments(pts, np.array([300, 300, 2000]))
    jumps = {}
    for floor in (1e-3, 1.0):
        p = make(friction=True, closure_floor=floor)
        r = strain_history(p, path)
        assert r["I_max"][299] == 0.0 and r["D"][299] > 0.5
        th = r["theta"][600:]
        jumps[floor] = np.abs(np.diff(th)).max()
        x = r["D"][600:] * np.trace(r["strain"][600:], axis1=1, axis2=2)
        bound = p.alpha0 * np.abs(np.diff(x)).max() / (4 * p.eps0)
        if floor == 1.0:
            assert jumps[floor] <= bound * (1 + 1e-9)
            assert th[0] > 0.85 and th[-1] < 0.15  # the transition happens, spread out
    assert jumps[1e-3] > 0.3 and jumps[1.0] < 1e-3


def test_sigma_continuous_at_zero_crack_trace_with_cap():
    """Opened crack (tension), then shear while tr sig_f crosses 0 (floor 1, the wall's set),
    3000 steps: without the cap one step jumps > 50x the median step (the crack shear
    theta C : d eps_f is lost at once); with the cap max |dsig| stays < 2x the median."""
    pts = np.array([T(), T(xx=3e-4), T(xx=1e-4, xy=4e-4), T(xx=-1e-4, yy=-1e-4, xy=4e-4)])
    path = segments(pts, np.array([300, 300, 3000]))
    ratio = {}
    for cap in (False, True):
        r = strain_history(make(friction=True, closure_floor=1.0, open_crack_cap=cap), path)
        trf = np.trace(r["sig_f"], axis1=1, axis2=2)[600:]
        assert trf.max() > 0 > trf.min()  # the path crosses tr sig_f = 0
        sig, _ = mandel(r)
        ds = np.linalg.norm(np.diff(sig[600:], axis=0), axis=1)
        ratio[cap] = ds.max() / np.median(ds)
    assert ratio[False] > 50 and ratio[True] < 2


def test_cap_leaves_spec5_tension_unchanged():
    """Spec §5 monotonic tension, friction on, mu0 = 2.89 > 1/sqrt(3): identical with the cap
    (the open-side cone is never reached; w_mu = 0)."""
    e = np.linspace(0, 4e-4, 401)[1:]
    ref = uniaxial_stress(make(friction=True), e)
    cap = uniaxial_stress(make(friction=True, open_crack_cap=True), e)
    assert np.array_equal(cap["stress"], ref["stress"]) and np.all(cap["w_mu"] == 0)
    assert cap["stress"][-1, 0, 0] == pytest.approx(0.513e6, rel=2e-3)


def test_floor_in_tension_locks_crack_stress():
    """The floor changes monotonic tension only while I_max < floor eps0: with 400 steps to
    4e-4, floors <= 1e-2 give the spec curve to < 1e-4 (observed 4.3e-5: the first damaged
    steps already have I_max > 1e-2 eps0); floor 1 locks in the crack stress built with
    theta ~ 0.5 -> 0.0015 while I_max < eps0: sigma(4e-4) = 1.026 MPa vs 0.513 MPa (spec)."""
    e = np.linspace(0, 4e-4, 401)[1:]
    ref = uniaxial_stress(make(friction=True), e)["stress"][:, 0, 0]
    s2 = uniaxial_stress(make(friction=True, closure_floor=1e-2), e)["stress"][:, 0, 0]
    assert np.allclose(s2, ref, rtol=1e-4)  # observed max rel. difference 4e-5
    r1 = uniaxial_stress(make(friction=True, closure_floor=1.0), e)
    s1 = r1["stress"][:, 0, 0]
    # same damage (D does not depend on closure), same peak E eps0 within 1 %
    assert np.allclose(r1["D"], uniaxial_stress(make(friction=True), e)["D"], rtol=1e-12)
    assert s1.max() == pytest.approx(ref.max(), rel=1e-2)
    assert s1[-1] > ref[-1]  # locked crack stress (measured 1.026 vs 0.513 MPa, docstring)
