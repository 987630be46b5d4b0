"""Damage dissipation per step = int Y dD along the step's strain path (issue 6, eq. 4.62)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import call, make

from qfwall.material import jitcache, kernel, update
from qfwall.material import layout as L

FORMS = [("mazars", 0.0), ("dissipation", 0.3), ("consolidation", 4.5)]


def walk(path: np.ndarray, props: np.ndarray, state=None, delta_D=None) -> np.ndarray:
    """Committed state after the strain steps ``path[1:]`` (points along axis 1)."""
    n = path.shape[1]
    st = np.zeros((n, L.NSTATE)) if state is None else state
    for k in range(1, path.shape[0]):
        sig, K, new, status = (np.zeros((n, 6)), np.zeros((n, 6, 6)), np.zeros((n, L.NSTATE)),
                               np.zeros(n, dtype=np.int32))
        e = np.ascontiguousarray(path[k])
        if delta_D is None:
            assert update(e, st, props, sig, K, new, status) == 0
        else:
            assert update(e, st, props, sig, K, new, status, delta_D) == 0
        st = new
    return st


def line(a: np.ndarray, b: np.ndarray, steps: int) -> np.ndarray:
    """Straight strain path from ``a`` to ``b`` (each (n, 6)) in ``steps`` steps."""
    s = np.linspace(0.0, 1.0, steps + 1)[:, None, None]
    return a[None] + s * (b - a)[None]


def uniaxial_int_Y_dD(E: float, eps0: float, B0: float, e: float) -> float:
    """Analytic ``int Y dD`` in uniaxial stress (kappa = 1, no closure) from 0 to strain ``e``.

    ``Y = 1/2 E e^2 = 2 Ybar^2/(E eps0^2)`` and ``D = 1 - (Y0/Ybar) exp(-B0 (Ybar - Y0))`` give
    ``int Y dD = (Y0 + 2/B0)(1 - x) - U x`` with ``U = Ybar - Y0``, ``x = exp(-B0 U)``; it tends
    to ``g_F = Y0 + 2/B0`` (eq. 4.62) as ``e -> inf``.
    """
    Y0 = 0.5 * E * eps0**2
    U = 0.5 * E * eps0 * e - Y0
    x = np.exp(-B0 * U)
    return (Y0 + 2.0 / B0) * (1.0 - x) - U * x


@pytest.mark.parametrize("form,k0", FORMS)
@pytest.mark.parametrize("e_end", [2e-4, 1e-3])
def test_one_step_uniaxial_tension_matches_analytic_and_fine_steps(form, k0, e_end):
    """(a) One step from 0 to far past the peak (uniaxial stress direction, closure off): w_D
    = analytic int Y dD and = the 10 000-step reference within 1e-3 (the old one-trapezoid
    value is 3 % to 12x off)."""
    p = make(formulation=form, k0=k0, closure=False)
    props = p.props(1)
    d = np.array([[1.0, -p.nu, -p.nu, 0.0, 0.0, 0.0]]) * e_end
    one = walk(line(np.zeros((1, 6)), d, 1), props)
    ref = walk(line(np.zeros((1, 6)), d, 10_000), props)
    exact = uniaxial_int_Y_dD(p.E, p.eps0, p.B0, e_end)
    assert one[0, L.D] == pytest.approx(ref[0, L.D], rel=1e-12)  # monotone path: same D
    assert ref[0, L.W_D] == pytest.approx(exact, rel=1e-5)
    assert one[0, L.W_D] == pytest.approx(exact, rel=1e-3)
    assert one[0, L.W_D] == pytest.approx(ref[0, L.W_D], rel=1e-3)
    old = walk(line(np.zeros((1, 6)), d, 1), props, delta_D=np.inf)[0, L.W_D]
    assert abs(old / exact - 1) > 0.02  # the refinement is what makes the test pass


def test_one_step_to_the_D_max_cap():
    """The cap ``D_max`` stops the integral where ``D_tr`` reaches it (analytic, uniaxial)."""
    from scipy.optimize import brentq

    p = make(formulation="mazars", k0=0.0, closure=False, D_max=0.9)
    Y0 = 0.5 * p.E * p.eps0**2
    D_of_e = lambda e: 1 - Y0 / (0.5 * p.E * p.eps0 * e) * np.exp(  # noqa: E731
        -p.B0 * (0.5 * p.E * p.eps0 * e - Y0))
    e_cap = brentq(lambda e: D_of_e(e) - 0.9, p.eps0, 1e-2)
    d = np.array([[1.0, -p.nu, -p.nu, 0.0, 0.0, 0.0]]) * 8e-4
    one = walk(line(np.zeros((1, 6)), d, 1), p.props(1))
    assert one[0, L.D] == 0.9
    assert one[0, L.W_D] == pytest.approx(uniaxial_int_Y_dD(p.E, p.eps0, p.B0, e_cap), rel=1e-3)


def multiaxial_paths():
    """(start, end) strain pairs: tension-dominated from 0, compression with lateral expansion
    (tr < 0, <sig~>_- != 0: kappa > 1 and the dissipation term act), shear + tension."""
    z = np.zeros(6)
    return [
        (z, np.array([4e-4, -1e-4, -0.5e-4, 1e-4, 0.0, 0.5e-4])),
        (z, np.array([-1.5e-3, 4e-4, 4e-4, 0.0, 1e-4, 0.0])),
        (np.array([1.2e-4, 0.0, 0.0, 0.0, 0.0, 0.0]), np.array([3e-4, 0.0, 0.0, 0.0, 0.0, 3e-4])),
    ]


@pytest.mark.parametrize("form,k0", FORMS)
def test_one_step_multiaxial_matches_fine_steps(form, k0):
    """(b) Multiaxial straight paths (also from a damaged start), each formulation: one step
    gives the w_D increment of 5 000 steps along the same path within 1e-3."""
    p = make(formulation=form, k0=k0, closure=False)
    pairs = multiaxial_paths()
    a = np.array([s for s, _ in pairs])
    b = np.array([e for _, e in pairs])
    props = p.props(len(pairs))
    start = walk(line(np.zeros_like(a), a, 200), props)  # committed start states
    one = walk(line(a, b, 1), props, state=start)
    ref = walk(line(a, b, 5000), props, state=start)
    dref = ref[:, L.W_D] - start[:, L.W_D]
    assert np.all(one[:, L.D] - start[:, L.D] > 0.3)  # large one-step damage increments
    np.testing.assert_allclose(one[:, L.D], ref[:, L.D], rtol=1e-9)  # D_tr monotone on them
    np.testing.assert_allclose(one[:, L.W_D] - start[:, L.W_D], dref, rtol=1e-3)
    old = walk(line(a, b, 1), props, state=start, delta_D=np.inf)
    assert np.max(np.abs((old[:, L.W_D] - start[:, L.W_D]) / dref - 1)) > 0.05


def random_steps(rng, form, k0, closure, friction, n=200, steps=15):
    """(eps, state_n, props) of random-walk steps in every regime (as the fuzz test)."""
    p = make(formulation=form, k0=k0, closure=closure, friction=friction, mu0=0.3)
    props = p.props(n, eps0=rng.uniform(0.7e-4, 1.3e-4, n))
    state = np.zeros((n, L.NSTATE))
    eps = np.zeros((n, 6))
    scale = rng.uniform(1e-5, 2e-3, size=(n, 1))
    for _ in range(steps):
        eps = eps + rng.normal(size=(n, 6)) * scale * 0.3
        yield eps.copy(), state, props
        state = call(eps, state, props)[2]


@pytest.mark.parametrize("form,k0", FORMS)
def test_only_w_D_changes_and_stays_bounded(form, k0):
    """(c) On random states in every regime (elastic, loading, unloading, closure, sliding):
    stress, tangent, status and every state column but w_D are bitwise those of the one-
    trapezoid code path (``delta_D = inf``, itself the old formula); the new w_D increment
    lies in the bounds of the exact path integral, ``0 <= dw_D <= max(Y_n, Y_n+1) dD``."""
    rng = np.random.default_rng(11)
    others = [c for c in range(L.NSTATE) if c != L.W_D]
    nload = 0
    for closure, friction in [(False, False), (True, False), (True, True)]:
        for eps, st, props in random_steps(rng, form, k0, closure, friction):
            n = eps.shape[0]
            new_out = [np.zeros((n, 6)), np.zeros((n, 6, 6)), np.zeros((n, L.NSTATE)),
                       np.zeros(n, dtype=np.int32)]
            old_out = [np.zeros_like(a) for a in new_out]
            update(eps, st, props, *new_out)
            update(eps, st, props, *old_out, np.inf)
            for a, b in zip(new_out[:2] + new_out[3:], old_out[:2] + old_out[3:], strict=True):
                assert np.array_equal(a, b)
            assert np.array_equal(new_out[2][:, others], old_out[2][:, others])
            E, nu = props[:, L.P_E], props[:, L.P_NU]
            lam = E * nu / ((1 + nu) * (1 - 2 * nu))
            G2 = E / (1 + nu)

            def Y(e, lam=lam, G2=G2):
                return 0.5 * (lam * e[:, :3].sum(1) ** 2 + G2 * (e**2).sum(1))

            Yn, Yc = Y(st[:, L.EPS]), Y(eps)
            dD = old_out[2][:, L.D] - st[:, L.D]
            dw_old = old_out[2][:, L.W_D] - st[:, L.W_D]
            np.testing.assert_allclose(dw_old, 0.5 * (Yn + Yc) * dD, rtol=1e-12, atol=1e-9)
            dw = new_out[2][:, L.W_D] - st[:, L.W_D]
            assert np.all(dw >= 0.0)
            assert np.all(dw <= np.maximum(Yn, Yc) * dD * (1 + 1e-12) + 1e-9)
            nload += np.sum(dD > kernel.DELTA_D)
    assert nload > 100  # the refined branch was exercised


def test_package_cache_stamp(tmp_path):
    """Numba cache entries of the package are stamped with a hash of all its modules, so an
    edit of an inlined helper (spectral.py) recompiles the kernel (numba's own per-file stamp
    did not)."""
    assert jitcache.INSTALLED
    loc = kernel._update._cache._impl.locator
    assert getattr(type(loc), "_qfwall_package_stamp", False)
    assert loc.get_source_stamp() == ("qfwall.material", jitcache.package_stamp())
    # end to end on a copy of the package: unchanged -> cache hit, spectral.py edited -> miss
    src = Path(jitcache.PACKAGE_DIR)
    root = tmp_path / "src"
    shutil.copytree(src.parent, root / "qfwall", ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    probe = ("from qfwall.material import kernel as k; k.closure_theta(0.1, 1.0, 1e-4, 6.5); "
             "s = k.closure_theta.stats; print(sum(s.cache_hits.values()), "
             "sum(s.cache_misses.values()))")

    def run() -> tuple[int, int]:
        out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
        return int(out[0]), int(out[1])

    assert run() == (0, 1)  # compiled
    assert run() == (1, 0)  # loaded
    with open(root / "qfwall" / "material" / "spectral.py", "a") as f:
        f.write("\n# edited\n")
    assert run() == (0, 1)  # another module changed: recompiled

