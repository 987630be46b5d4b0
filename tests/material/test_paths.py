"""Point responses along paths: fuzzing, closure, friction, compression, Newton, step size."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import call, make

from qfwall.material import layout as L
from qfwall.material import mixed_control, segments, strain_history, uniaxial_stress

CYCLE = np.array([0, 1.5e-4, -2e-4, 2e-4, -2e-4, 2.5e-4])  # spec §5


@pytest.mark.parametrize("form,k0", [("mazars", 0.0), ("dissipation", 0.3),
                                     ("consolidation", 4.5)])
def test_fuzz_random_paths(form, k0):
    """Many points on random strain paths in one kernel call: no NaN, status ok, w_D and
    w_mu >= 0 and non-decreasing, D non-decreasing in [0, D_max]."""
    rng = np.random.default_rng(7)
    n, steps = 400, 60
    p = make(formulation=form, k0=k0, friction=True, mu0=0.3)
    props = p.props(n, eps0=rng.uniform(0.7e-4, 1.3e-4, n))
    state = np.zeros((n, L.NSTATE))
    eps = np.zeros((n, 6))
    scale = rng.uniform(1e-5, 2e-3, size=(n, 1))
    for _ in range(steps):
        eps = eps + rng.normal(size=(n, 6)) * scale * 0.3
        sig, K, new, status, nfail = call(eps, state, props)
        assert nfail == 0 and np.all(status == L.OK)
        assert np.all(np.isfinite(sig)) and np.all(np.isfinite(K))
        for col in (L.D, L.W_D, L.W_MU):
            assert np.all(new[:, col] >= state[:, col])
        assert np.all(new[:, L.W_D] >= 0) and np.all(new[:, L.W_MU] >= 0)
        assert np.all(new[:, L.D] <= p.D_max)
        state = new
    assert np.mean(state[:, L.D] > 0.5) > 0.5 and np.mean(state[:, L.W_MU] > 0) > 0.3


def test_closure_residual_strain_and_compressive_stiffness():
    """Figure 4.16: residual strain at zero stress after unloading from tension; full
    stiffness (within 1 % of E) in deep compression, no friction."""
    p = make(closure=True, friction=False)
    ex = segments(np.array([0, 1.5e-4, -2e-4]), [150, 700])
    r = uniaxial_stress(p, ex)
    s = r["stress"][:, 0, 0]
    D = r["D"][149]
    assert D > 0.4
    unload = slice(150, None)
    i = np.flatnonzero(np.diff(np.sign(s[unload])) != 0)[0]
    e_res = ex[unload][i]
    # residual strain: well above zero (the secant damage model would give 0)
    assert 0.05 * 1.5e-4 < e_res < 1.5e-4
    slope = (s[-1] - s[-11]) / (ex[-1] - ex[-11])
    assert slope == pytest.approx(p.E, rel=1e-2)
    assert r["theta"][-1] > 0.99
    # without closure: secant to the origin, no residual strain, stiffness (1-D)E
    r0 = uniaxial_stress(make(closure=False), ex)
    s0 = r0["stress"][:, 0, 0]
    assert np.allclose(s0[unload], (1 - D) * p.E * ex[unload], rtol=1e-9, atol=1e-6)


def _loop(p, e_max, n=400):
    """Tension to e_max, then one closed compression-tension cycle back to e_max."""
    path = segments(np.array([0, e_max, -3e-4, e_max]), n)
    r = uniaxial_stress(p, path)
    s = r["stress"][:, 0, 0]
    cyc = slice(n - 1, None)
    area = np.trapezoid(s[cyc], path[cyc])  # = closed-loop work, = Delta w_ext
    return r, area, r["w_mu"][-1] - r["w_mu"][n - 1]


def test_friction_hysteresis_grows_with_damage():
    """Figs 4.17-4.18: with mu0 = 0.3, loops of positive area and w_mu > 0, larger after
    more damage; friction adds area to the frictionless loop."""
    pf = make(closure=True, friction=True, mu0=0.3)
    p0 = make(closure=True, friction=False)
    r1, a1, wmu1 = _loop(pf, 1.5e-4)
    r2, a2, wmu2 = _loop(pf, 3e-4)
    assert r2["D"][-1] > r1["D"][-1] > 0.3
    assert a1 > 0 and wmu1 > 0
    assert a2 > a1 and wmu2 > wmu1
    _, a0, w0 = _loop(p0, 1.5e-4)
    assert w0 == 0 and a1 > a0
    # the frictionless closed loop has ~zero work: only a first-order backward-Euler residue
    # (it is slightly negative and shrinks 10x with a 10x smaller step)
    assert abs(a0) < 0.03 * a1
    assert abs(_loop(p0, 1.5e-4, 4000)[1]) < 0.2 * abs(a0)
    # no friction work without damage or with friction off
    assert _loop(pf, 0.5e-4)[2] == 0.0


def test_compression_k0_effects():
    """§4.4: the compressive peak grows with k0 (dissipation); the post-peak ductility grows
    with k0 (consolidation). Uniaxial compression, closure off."""
    e = -np.linspace(0, 6e-3, 1201)[1:]

    def peak(form, k0):
        r = uniaxial_stress(make(formulation=form, k0=k0, closure=False), e)
        s = -r["stress"][:, 0, 0]
        i = np.argmax(s)
        half = i + np.flatnonzero(s[i:] < 0.5 * s[i])[0]  # post-peak strain at half the peak
        return s[i], -e[half] + e[i]

    peaks = [peak("dissipation", k0)[0] for k0 in (0.0, 0.1, 0.2, 0.3)]
    assert np.all(np.diff(peaks) > 0)
    # k0 = 0 reduces to mazars: peak where sqrt(2) nu |e| = eps0 (lateral strains)
    assert peaks[0] == pytest.approx(peak("mazars", 0.0)[0], rel=1e-9)
    duct = [peak("consolidation", k0)[1] for k0 in (0.0, 2.0, 4.5, 8.0)]
    assert np.all(np.diff(duct) > 0)


def test_newton_quadratic_convergence():
    """Residuals of the uniaxial-stress Newton: r_{k+1} <= C r_k^2 (relative to E eps0)."""
    p = make(closure=True, friction=True, mu0=0.3)
    r = uniaxial_stress(p, segments(CYCLE, 10), return_residuals=True, tol=1e-14)
    S = p.E * p.eps0
    pairs = 0
    for hist in r["residuals"]:
        h = np.array(hist) / S
        for a, b in zip(h[:-1], h[1:], strict=False):
            if 1e-13 < b and a < 1e-3:
                assert b <= 20.0 * a * a, f"not quadratic: {h}"
                pairs += 1
    assert pairs >= 5
    # and a compressive consolidation path (kappa varies) also converges in few iterations
    r = uniaxial_stress(make(formulation="consolidation", closure=False),
                        -np.linspace(0, 2e-3, 21)[1:])
    assert r["iterations"].max() <= 8


def test_mixed_control_simple_shear_biaxial_confined():
    p = make(closure=True, friction=True, mu0=0.3)
    n = 50
    # pure shear strain path (strain control, all components)
    g = np.zeros((n, 3, 3))
    g[:, 0, 1] = g[:, 1, 0] = np.linspace(0, 4e-4, n + 1)[1:]
    rs = strain_history(p, g)
    assert rs["D"][-1] > 0.5 and np.all(np.isfinite(rs["stress"]))
    # equibiaxial compression in strain, sigma_zz = 0 and zero shear stresses
    st = np.zeros((n, 3, 3))
    e = np.zeros((n, 3, 3))
    e[:, 0, 0] = e[:, 1, 1] = -np.linspace(0, 3e-3, n + 1)[1:]
    mask = np.array([True, True, False, False, False, False])
    rb = mixed_control(make(closure=False, formulation="dissipation", k0=0.2), strain=e,
                       stress=st, strain_given=mask)
    assert np.max(np.abs(rb["stress"][:, 2, 2])) < 1e-6 * p.E * p.eps0
    assert rb["strain"][-1, 2, 2] > 0  # Poisson expansion out of plane
    # confined compression: eps_xx given, eps_yy = eps_zz = 0: no positive strain, no damage
    e = np.zeros((n, 3, 3))
    e[:, 0, 0] = -np.linspace(0, 3e-3, n + 1)[1:]
    rc = strain_history(make(closure=False, formulation="mazars"), e)
    assert np.all(rc["D"] == 0)
    lam_2G = p.E * (1 - p.nu) / ((1 + p.nu) * (1 - 2 * p.nu))
    assert rc["stress"][-1, 0, 0] == pytest.approx(lam_2G * e[-1, 0, 0], rel=1e-12)


def test_step_size_study():
    """Monotonic tension without closure is exact at any step (D depends on the current
    strain only; the trapezoid work converges to second order); the cyclic path with
    incremental closure (backward Euler on theta) and friction converges to first order."""
    p = make(closure=False, formulation="mazars")
    e_end = 1e-3
    c = 0.5 * p.B0 * p.E * p.eps0
    w_exact = 0.5 * p.E * p.eps0**2 + p.E * p.eps0 / c * (1 - np.exp(-c * (e_end - p.eps0)))
    err = []
    for n in (100, 1000):
        e = np.linspace(0, e_end, n + 1)[1:]
        r = uniaxial_stress(p, e)
        D_exact = 1 - p.eps0 / e_end * np.exp(-c * (e_end - p.eps0))
        assert r["D"][-1] == pytest.approx(D_exact, rel=1e-12)
        err.append(abs(r["w_ext"][-1] - w_exact))
    assert err[0] / err[1] > 50  # second order (the kink at eps0 lies on a step)
    # cyclic, closure + friction: errors against a 10000-steps-per-segment reference
    pf = make(closure=True, friction=True, mu0=0.3)
    pc = make(closure=True, friction=False)
    ref_f = uniaxial_stress(pf, segments(CYCLE, 10000))
    ref_c = uniaxial_stress(pc, segments(CYCLE, 10000))
    e_wmu, e_sig = [], []
    for n in (100, 1000):
        rf = uniaxial_stress(pf, segments(CYCLE, n))
        rc = uniaxial_stress(pc, segments(CYCLE, n))
        e_wmu.append(abs(rf["w_mu"][-1] - ref_f["w_mu"][-1]) / ref_f["w_mu"][-1])
        e_sig.append(abs(rc["stress"][-1, 0, 0] - ref_c["stress"][-1, 0, 0])
                     / abs(ref_c["stress"][-1, 0, 0]))
    # first order: a 10x smaller step divides the error by ~10 (10000 is not exact: ~11 % off)
    for e100, e1000 in (e_wmu, e_sig):
        assert 5 < e100 / e1000 < 25
        assert e1000 < 0.02
